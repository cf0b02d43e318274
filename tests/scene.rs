//! The scene built from a simulation on the shipped patient.

use scolio_studio::control::mraic::MraicController;
use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::patient::rings::RingSettings;
use scolio_studio::scene::{PatientModel, from_sgp2_run, limb_lengths, rest_lengths};
use scolio_studio::sim::closed_loop::simulate;
use scolio_studio::sim::runs::{PaperRun, RunDReference, mraic_gains, scenario};

mod common;

fn patient() -> PatientModel {
    let (scan, spine) = common::shipped_patient();
    PatientModel::build(scan, spine, &RingSettings::default(), &paper_sgp2(), "test").unwrap()
}

#[test]
fn rings_in_series_follow_the_run_and_limbs_join_their_rings() {
    let p = patient();
    let sc = scenario(PaperRun::B, 1);
    let mut ctrl = MraicController::new(
        sc.sgp.clone(),
        mraic_gains(PaperRun::B, RunDReference::Paper),
    )
    .unwrap();
    let run = simulate(&sc, &mut ctrl);
    let start = sc.trajectory.sample(0.0).pose;
    let scene = from_sgp2_run(
        &p,
        &run,
        &start,
        "SGP2 drawn with the patient's derived geometry",
    );
    assert_eq!(scene.frames().len(), run.samples.len());
    assert!(
        scene
            .statics
            .labels
            .iter()
            .any(|l| l.contains("SGP1 and SGP3"))
    );
    // At t = 0 everything is where it was fitted.
    let f0 = scene.at(0.0);
    for k in 0..4 {
        assert!(
            (f0.rings[k].position - p.rings[k].origin).norm() < 1e-12,
            "ring {k}"
        );
    }
    let worst = f0
        .spine
        .iter()
        .zip(&p.spine.centres)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
    for f in scene.frames().iter().step_by(50) {
        // SGP1 and SGP3 stay at rest: their limb lengths are their rest lengths.
        for k in [0, 2] {
            let (now, rest) = (limb_lengths(f, k), rest_lengths(&p.sgps[k], &p.rest[k]));
            for i in 0..6 {
                assert!(
                    (now[i] - rest[i]).abs() < 1e-9,
                    "t {} SGP{} limb {}",
                    f.t,
                    k + 1,
                    i + 1
                );
            }
            assert!(f.limbs[k].iter().all(|l| l.force.is_none()));
        }
        // T4 rides on T7 rigidly.
        let rel = f.rings[2].rotation.inverse() * (f.rings[3].position - f.rings[2].position);
        assert!((rel - p.rest[2].position).norm() < 1e-12);
        // SGP2's limbs carry the run's forces.
        assert!(
            f.limbs[1]
                .iter()
                .all(|l| l.force.is_some() && l.utilisation.unwrap() <= 1.0)
        );
        assert!(f.pads.iter().flatten().all(|pad| pad.force.is_none()));
    }
    // At the end the T7 ring has moved by run B's displacement, 24.5 mm, relative to T11.
    let end = scene.at(scene.duration());
    let moved = (end.rings[2].position - end.rings[1].position) - p.rest[1].position;
    let expected = (run.samples.last().unwrap().chi[..3]
        .iter()
        .zip(&run.samples[0].chi[..3])
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>())
    .sqrt();
    assert!(
        (moved.norm() - expected).abs() < 1e-9 && expected > 0.02,
        "{} vs {}",
        moved.norm(),
        expected
    );
    // The contact wrench keeps its size when turned into the patient frame.
    let s = run.samples.last().unwrap();
    let w = end.wrenches[1].unwrap();
    assert!(
        (w.force.norm() - s.fe.fixed_rows::<3>(0).norm()).abs() < 1e-9 && w.force.norm() > 10.0
    );
    // T7 is carried sideways by its ring; S1 stays.
    let i7 = scolio_studio::patient::spine::vertebra_index("T7").unwrap();
    assert!((end.spine[i7] - p.spine.centres[i7]).norm() > 0.01);
    assert_eq!(end.spine.last(), p.spine.centres.last());
    // Sampling clamps to the run.
    assert_eq!(scene.at(-1.0).t, 0.0);
    assert_eq!(scene.at(99.0).t, scene.duration());
    assert_eq!(scene.at(0.5004).t, 0.5);
}

/// The scene of a machine run (run M on the shipped patient's machine): every frame's limbs join
/// the rings the machine's own kinematics places (limb lengths = inverse kinematics of each
/// SGP's simulated relative pose), all 18 limbs and 18 pads carry the run's forces, the three
/// moving rings move with T7 (the apex) moving most, and the drawn spine straightens (its Cobb
/// angle falls).
#[test]
fn a_machine_run_moves_all_three_rings_in_the_scene() {
    use scolio_studio::io::machine_toml::{load_coupled_torso, load_machine};
    use scolio_studio::model::kinematics::inverse_kinematics;
    use scolio_studio::model::pose::Pose;
    use scolio_studio::patient::spine::Spine;
    use scolio_studio::scene::scene_of_machine_run;
    use scolio_studio::sim::machine_runs::{MachineRun, MachineRunRequest, run_machine};
    use scolio_studio::sim::request::ControllerKind;
    let p = patient();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let m = load_machine(&root.join("assets/exoskeleton/machine.toml")).unwrap();
    let ex = m.exoskeleton;
    let poses = ex.ring_poses(&ex.rest);
    let torso = load_coupled_torso(&m.torso_file.unwrap(), [poses[1], poses[2], poses[3]]).unwrap();
    let out = run_machine(
        &ex,
        Some(&torso),
        &MachineRunRequest::new(MachineRun::M, ControllerKind::IC),
    )
    .unwrap();
    let scene = scene_of_machine_run(&p, &ex, Some(&torso), &out.result);
    assert_eq!(scene.frames().len(), out.result.samples.len());
    for (f, s) in scene.frames().iter().zip(&out.result.samples).step_by(250) {
        for k in 0..3 {
            let l = inverse_kinematics(&ex.sgps[k], &Pose::from_xyz_angles(&s.sgp[k].chi)).length;
            let drawn = limb_lengths(f, k);
            for i in 0..6 {
                assert!(
                    (drawn[i] - l[i]).abs() < 1e-6,
                    "SGP{} limb {}",
                    k + 1,
                    i + 1
                );
                assert_eq!(f.limbs[k][i].force, Some(s.sgp[k].tau[i]));
                assert_eq!(f.pads[k][i].force, Some(s.pads[k][i]));
            }
        }
    }
    let (first, last) = (&scene.frames()[0], scene.frames().last().unwrap());
    let moved: Vec<f64> = (1..4)
        .map(|k| (last.rings[k].position - first.rings[k].position).norm())
        .collect();
    assert!(moved.iter().all(|d| *d > 5e-3), "{moved:?}");
    assert!(moved[1] > moved[0] && moved[1] > moved[2], "{moved:?}");
    let cobb = |f: &scolio_studio::scene::SceneFrame| {
        Spine::new(f.spine.clone())
            .unwrap()
            .major_curve(1.0)
            .map_or(0.0, |c| c.cobb_deg)
    };
    assert!(
        cobb(last) < cobb(first) - 5.0,
        "{} -> {}",
        cobb(first),
        cobb(last)
    );
    // The spine is the vertebrae where the run's torso puts them (issue 28), not the rings'
    // curve. Independent check: the static equilibrium of the whole chain with the rings held
    // where the last sample has them (the run ends held; the levels' dynamics is far faster
    // than the rings' motion, so the run's state is at that equilibrium to within a fraction of
    // a millimetre, 0.3 mm being twice the largest gap measured over the run's last hold).
    // Mechanism: the same frame drawn with the driven vertebrae following their rings (the
    // scene without the torso) puts T7 millimetres away, so the first assertion fails there.
    use scolio_studio::scene::SpineSource;
    assert!(
        scene
            .frames()
            .iter()
            .all(|f| f.spine_is == SpineSource::Vertebrae)
    );
    let s = out.result.samples.last().unwrap();
    let rings = ex.ring_poses(&std::array::from_fn(|k| {
        Pose::from_xyz_angles(&s.sgp[k].chi)
    }));
    let eq = torso
        .chain_equilibrium(&[rings[1], rings[2], rings[3]])
        .unwrap();
    let statics = torso.chain().centres(&eq.nodes);
    let rest = torso.chain().rest();
    for (i, level) in ["T11", "T7", "T4"].into_iter().enumerate() {
        let v = scolio_studio::patient::spine::vertebra_index(level).unwrap();
        let drawn = last.spine[v] - p.spine.centres[v];
        let want = statics[v] - rest[v];
        assert!(
            (drawn - want).norm() < 3e-4,
            "{level}: drawn {:?} mm, static {:?} mm",
            drawn * 1e3,
            want * 1e3
        );
        let carried = scolio_studio::scene::rings_curve(&p, last)[v] - p.spine.centres[v];
        if i == 1 {
            assert!(
                (carried - drawn).norm() > 2e-3,
                "T7 yields to its ring: carried {:?} mm, at {:?} mm",
                carried * 1e3,
                drawn * 1e3
            );
        }
    }
    let without = scene_of_machine_run(&p, &ex, None, &out.result);
    assert!(
        without
            .frames()
            .iter()
            .all(|f| f.spine_is == SpineSource::RingsCurve)
    );
    assert_eq!(
        without.frames().last().unwrap().spine,
        scolio_studio::scene::rings_curve(&p, last)
    );
}
