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
