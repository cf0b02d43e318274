//! Rings fitted to the patient: watertight, printable, at the clearance from the scan.

use parry3d::query::PointQuery;
use scolio_studio::io::mesh_io::load_mesh;
use scolio_studio::patient::rings::{RingSettings, build_rings, pad_gaps, parry_mesh};
use std::path::Path;

mod common;

fn shipped() -> (
    scolio_studio::patient::mesh::TriMesh,
    scolio_studio::patient::spine::Spine,
) {
    common::shipped_patient()
}

#[test]
fn rings_are_watertight_solids_at_the_clearance_from_the_scan() {
    let (scan, spine) = shipped();
    let settings = RingSettings::default();
    let rings = build_rings(&scan, &spine, &settings).unwrap();
    assert_eq!(
        rings.iter().map(|r| r.level).collect::<Vec<_>>(),
        ["hip", "T11", "T7", "T4"]
    );
    let parry = parry_mesh(&scan).unwrap();
    for r in &rings {
        r.mesh.validate().unwrap();
        let rep = r.mesh.report();
        assert!(
            rep.is_watertight() && rep.degenerate_faces == 0,
            "{}: {rep:?}",
            r.level
        );
        let vol = r.mesh.signed_volume();
        assert!(vol > 0.0, "{}: volume {vol}", r.level);
        // Every point of the inner contour is the clearance away from the torso, +-1 mm.
        let mut worst: f64 = 0.0;
        for p in &r.inner {
            let d = parry.distance_to_local_point(
                parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32),
                false,
            ) as f64;
            worst = worst.max((d - settings.clearance).abs());
        }
        assert!(
            worst < 1e-3,
            "{}: inner contour off the clearance by {:.2} mm",
            r.level,
            worst * 1e3
        );
        for g in pad_gaps(&parry, r) {
            assert!(
                (g - settings.clearance).abs() < 1e-3,
                "{}: pad gap {g}",
                r.level
            );
        }
        assert!(r.mass > 0.01 && r.mass < 1.0, "{}: {} kg", r.level, r.mass);
        let eig = r.inertia.symmetric_eigen().eigenvalues;
        assert!(eig.min() > 0.0);
        eprintln!(
            "ring {}: z {:.1} mm, {} triangles, volume {:.1} cm^3, mass {:.3} kg, inner contour within {:.2} mm of the clearance",
            r.level,
            r.z * 1e3,
            r.mesh.triangles.len(),
            vol * 1e6,
            r.mass,
            worst * 1e3
        );
    }
}

#[test]
fn mass_properties_of_a_box_by_hand() {
    use scolio_studio::model::pose::Vec3;
    use scolio_studio::patient::mesh::TriMesh;
    use scolio_studio::patient::rings::mass_properties;
    // A 2 x 1 x 0.5 box centred at (1, 2, 3): mass rho V, inertia m (b^2 + c^2) / 12 etc.
    let (a, b, c) = (2.0, 1.0, 0.5);
    let o = Vec3::new(1.0, 2.0, 3.0);
    let p = |x: f64, y: f64, z: f64| o + Vec3::new(x * a / 2.0, y * b / 2.0, z * c / 2.0);
    let positions = vec![
        p(-1., -1., -1.),
        p(1., -1., -1.),
        p(1., 1., -1.),
        p(-1., 1., -1.),
        p(-1., -1., 1.),
        p(1., -1., 1.),
        p(1., 1., 1.),
        p(-1., 1., 1.),
    ];
    let faces = vec![
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let m = TriMesh::new(positions, faces);
    let (mass, com, inertia) = mass_properties(&m, 1000.0);
    assert!((mass - 1000.0).abs() < 1e-9 && (com - o).norm() < 1e-12);
    let ix = mass * (b * b + c * c) / 12.0;
    assert!(
        (inertia[(0, 0)] - ix).abs() < 1e-9 && inertia[(0, 1)].abs() < 1e-9,
        "{inertia}"
    );
}

#[test]
fn derived_sgps_round_trip_and_solve_their_kinematics() {
    use scolio_studio::io::sgp_toml::{load_sgp, paper_sgp2, write_sgp};
    use scolio_studio::model::kinematics::{FkOptions, forward_kinematics, inverse_kinematics};
    use scolio_studio::model::pose::{Pose, Vec3};
    use scolio_studio::model::sgp::Provenance;
    use scolio_studio::patient::rings::derive_sgp;
    let (scan, spine) = shipped();
    let rings = build_rings(&scan, &spine, &RingSettings::default()).unwrap();
    for k in 0..3 {
        let (sgp, rest) = derive_sgp(
            &format!("SGP{}", k + 1),
            &rings[k],
            &rings[k + 1],
            &paper_sgp2(),
            "test",
        );
        assert!(matches!(sgp.provenance, Provenance::Derived(_)));
        let path = std::env::temp_dir().join(format!("scolio-sgp-{}-{k}.toml", std::process::id()));
        write_sgp(&path, &sgp).unwrap();
        let back = load_sgp(&path).unwrap();
        for i in 0..6 {
            assert!((back.base_joints[i] - sgp.base_joints[i]).norm() < 1e-6);
            assert!((back.platform_joints[i] - sgp.platform_joints[i]).norm() < 1e-6);
        }
        assert!((back.platform_mass - sgp.platform_mass).abs() < 1e-6);
        // The rest pose is at mid-stroke and forward kinematics recovers it from 5 mm away.
        let pose = Pose {
            position: rest,
            rotation: Default::default(),
        };
        let l = inverse_kinematics(&back, &pose).length;
        for (i, li) in l.iter().enumerate() {
            let (lo, hi) = back.length_range(i);
            assert!((li - 0.5 * (lo + hi)).abs() < 1e-6);
        }
        let guess = pose.retract(&Vec3::new(0.005, 0.0, 0.0), &Vec3::zeros());
        let fk = forward_kinematics(&back, &l, &guess, &FkOptions::default()).unwrap();
        assert!((fk.pose.position - rest).norm() < 1e-9);
    }
}

#[test]
fn the_rings_command_writes_stls_in_millimetres_and_sgp_files() {
    // A patient's folder: the scan and its landmarks, the rings written beside them.
    let patient = std::env::temp_dir().join(format!("scolio-rings-{}", std::process::id()));
    let dir = patient.join("rings");
    std::fs::create_dir_all(&patient).unwrap();
    let scans = Path::new(env!("CARGO_MANIFEST_DIR")).join("scans");
    for f in [
        "synthetic_right_thoracic_35deg.ply",
        "synthetic_right_thoracic_35deg.landmarks.json",
    ] {
        std::fs::copy(scans.join(f), patient.join(f)).unwrap();
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["rings", "--scan"])
        .arg(patient.join("synthetic_right_thoracic_35deg.ply"))
        .arg("--landmarks")
        .arg(patient.join("synthetic_right_thoracic_35deg.landmarks.json"))
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("vs Table 1"), "{out}");
    for level in ["hip", "T11", "T7", "T4"] {
        let stl = load_mesh(&dir.join(format!("ring_{level}.stl")), None).unwrap();
        assert_eq!(
            stl.units,
            scolio_studio::io::mesh_io::Units::Millimetres,
            "{level}"
        );
        assert!(
            stl.mesh.report().is_watertight() && stl.mesh.signed_volume() > 0.0,
            "{level}"
        );
    }
    for f in ["sgp1.toml", "sgp2.toml", "sgp3.toml"] {
        scolio_studio::io::sgp_toml::load_sgp(&dir.join(f)).unwrap();
        // The scan is named from the files' folder, not by an absolute path: the same patient
        // gives the same files on every machine.
        let text = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(
            text.contains("source = \"rings fitted to ../synthetic_right_thoracic_35deg.ply"),
            "{f}: {}",
            text.lines().find(|l| l.starts_with("source")).unwrap_or("")
        );
    }
    // The machine file names the three and the coupled torso; it loads as one machine whose
    // rings at rest sit where the rings were fitted.
    let m = scolio_studio::io::machine_toml::load_machine(&dir.join("machine.toml")).unwrap();
    let ex = &m.exoskeleton;
    let torso_file = m.torso_file.expect("rings writes the coupled torso");
    let poses = ex.ring_poses(&ex.rest);
    scolio_studio::io::machine_toml::load_coupled_torso(
        &torso_file,
        [poses[1], poses[2], poses[3]],
    )
    .unwrap();
    assert_eq!(ex.sgps[1].name, "SGP2");
}

/// The patient frame follows the scan: a scan moved and turned by any rigid motion is placed
/// back exactly where the unmoved one is placed, and its Cobb angle is unchanged.
#[test]
fn placing_a_moved_scan_in_the_patient_frame_undoes_the_motion() {
    use scolio_studio::model::pose::{Pose, Vec3};
    use scolio_studio::patient::rings::{patient_frame, place_in_patient_frame};
    use scolio_studio::patient::spine::Spine;
    let (scan, spine) = shipped();
    let motion = Pose::from_xyz_angles(&[0.31, -1.2, 0.8, 0.4, -0.9, 2.1]);
    let mut moved = scan.clone();
    for p in &mut moved.positions {
        *p = motion.transform_point(p);
    }
    let moved_spine = Spine::new(
        spine
            .centres
            .iter()
            .map(|c| motion.transform_point(c))
            .collect(),
    )
    .unwrap();
    let (mut a, mut b) = (scan.clone(), moved);
    let fa = patient_frame(&a, &spine).unwrap();
    let fb = patient_frame(&b, &moved_spine).unwrap();
    let sa = place_in_patient_frame(&mut a, &spine, &fa).unwrap();
    let sb = place_in_patient_frame(&mut b, &moved_spine, &fb).unwrap();
    let worst = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "{worst}");
    // The shipped scan is already in the patient frame, up to the lean of C7 over S1 (< 1 deg).
    assert!(
        fa.rotation.angle() < 1f64.to_radians(),
        "{} deg",
        fa.rotation.angle().to_degrees()
    );
    assert_eq!(fa.position, *spine.centres.last().unwrap(), "origin at S1");
    let (ca, cb) = (
        sa.major_curve(1.0).unwrap().cobb_deg,
        sb.major_curve(1.0).unwrap().cobb_deg,
    );
    assert!(
        (ca - cb).abs() < 1e-4 && (ca - 35.0).abs() < 0.5,
        "{ca} {cb}"
    );
    let _ = Vec3::zeros();
}

#[test]
fn pads_become_the_six_spring_torso_of_their_ring() {
    use scolio_studio::io::torso_toml::parse_torso;
    use scolio_studio::model::pose::Pose;
    use scolio_studio::patient::rings::pads_torso_toml;
    let (scan, spine) = shipped();
    let rings = build_rings(&scan, &spine, &RingSettings::default()).unwrap();
    let t7 = &rings[2];
    let text = pads_torso_toml(t7, 1288.8, 33.3, 0.09);
    let torso = parse_torso(&text, Path::new("pads_T7.toml"), Pose::identity()).unwrap();
    assert_eq!(torso.elements.len(), 6);
    for (e, p) in torso.elements.iter().zip(&t7.pads) {
        assert!((e.point - (p.position - t7.origin)).norm() < 1e-6);
        assert!((e.direction - p.normal).norm() < 1e-5);
        // The pads push inwards: towards the ring's centre, roughly.
        assert!(e.direction.dot(&(-e.point)) > 0.0);
    }
}
