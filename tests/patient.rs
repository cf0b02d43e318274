//! The spine, its Cobb angle and the synthetic patients.

use scolio_studio::model::pose::Vec3;
use scolio_studio::patient::spine::{Spine, VERTEBRAE};
use scolio_studio::patient::synthetic::{CurveShape, SyntheticPatient, generate};

fn spine_of(p: &SyntheticPatient) -> Spine {
    Spine::new(generate(p).vertebrae.iter().map(|v| v.1).collect()).unwrap()
}

fn single(cobb_deg: f64) -> SyntheticPatient {
    SyntheticPatient {
        curve: CurveShape::Single {
            cobb_deg,
            upper_end: "T4",
            lower_end: "T11",
            right: true,
        },
        rows: 20,
        columns: 24,
        ..SyntheticPatient::right_thoracic()
    }
}

#[test]
fn cobb_angle_of_the_generator_matches_its_parameter() {
    for cobb in [10.0, 20.0, 35.0, 50.0, 70.0] {
        let spine = spine_of(&single(cobb));
        let major = spine.major_curve(1.0).expect("a curve");
        assert!(
            (major.cobb_deg - cobb).abs() < 0.5,
            "{cobb}: measured {}",
            major.cobb_deg
        );
        assert_eq!(
            (major.upper_end, major.lower_end),
            ("T4", "T11"),
            "{major:?}"
        );
        assert!(["T7", "T8"].contains(&major.apex), "{major:?}");
        assert!(major.apex_offset < 0.0, "a right curve is convex to -y");
        eprintln!(
            "Cobb {cobb}: measured {:.3} deg, apex {} {:.1} mm",
            major.cobb_deg,
            major.apex,
            major.apex_offset * 1e3
        );
    }
    // A straight spine has no curve.
    assert!(spine_of(&single(0.0)).major_curve(1.0).is_none());
}

#[test]
fn cobb_angle_is_the_angle_between_the_end_vertebrae_by_hand() {
    // An independent check on a spine built by hand: straight below T11 leaning -15 deg, a
    // circular arc from T11 to T4 (tilt rising linearly with arc length), straight above T4
    // leaning +15 deg. The tilts of T11 and T4 are -15 and +15 deg: the Cobb angle is 30 deg.
    let n = VERTEBRAE.len();
    let d = 0.025; // chord between vertebrae
    let (i4, i11) = (4, 11);
    let tilt = |s: f64| {
        // s: arc length from S1 upwards
        let (s11, s4) = ((n - 1 - i11) as f64 * d, (n - 1 - i4) as f64 * d);
        let t = ((s - s11) / (s4 - s11)).clamp(0.0, 1.0);
        (-15.0 + 30.0 * t).to_radians()
    };
    let mut centres = vec![Vec3::zeros(); n];
    let (mut y, mut z) = (0.0, 0.0);
    let sub = 2000;
    for i in (0..n - 1).rev() {
        // integrate from vertebra i + 1 up to vertebra i
        let s0 = (n - 2 - i) as f64 * d;
        for k in 0..sub {
            let s = s0 + (k as f64 + 0.5) * d / sub as f64;
            y += tilt(s).sin() * d / sub as f64;
            z += tilt(s).cos() * d / sub as f64;
        }
        centres[i] = Vec3::new(0.0, y, z);
    }
    let spine = Spine::new(centres).unwrap();
    let major = spine.major_curve(1.0).unwrap();
    assert!((major.cobb_deg - 30.0).abs() < 0.5, "{}", major.cobb_deg);
    // Above T4 and below T11 the spine is straight, so the tilt is flat there and the end
    // vertebra may be any one of the straight run: the angle is what is defined.
    let idx = |v: &str| VERTEBRAE.iter().position(|x| *x == v).unwrap();
    assert!(
        idx(major.upper_end) <= 4 && idx(major.lower_end) >= 11,
        "{major:?}"
    );
}

#[test]
fn double_curve_has_two_curves_of_opposite_sides() {
    let p = SyntheticPatient {
        rows: 20,
        columns: 24,
        ..SyntheticPatient::double_curve()
    };
    let curves = spine_of(&p).curves(5.0);
    let find = |hi: &str, lo: &str| {
        curves
            .iter()
            .find(|c| c.upper_end == hi && c.lower_end == lo)
            .unwrap_or_else(|| panic!("{curves:?}"))
    };
    let (thoracic, lumbar) = (find("T4", "T12"), find("T12", "L4"));
    assert!(
        (thoracic.cobb_deg - 30.0).abs() < 0.5 && (lumbar.cobb_deg - 25.0).abs() < 0.5,
        "{curves:?}"
    );
    assert!(
        thoracic.apex_offset < 0.0 && lumbar.apex_offset > 0.0,
        "{curves:?}"
    );
    for c in &curves {
        eprintln!(
            "double curve: {} to {} apex {} Cobb {:.2} deg",
            c.upper_end, c.lower_end, c.apex, c.cobb_deg
        );
    }
}

#[test]
fn moving_the_driven_vertebrae_towards_the_midline_reduces_the_cobb_angle() {
    let spine = spine_of(&single(35.0));
    let before = spine.major_curve(1.0).unwrap().cobb_deg;
    let c = |name: &str| spine.centres[VERTEBRAE.iter().position(|v| *v == name).unwrap()];
    // Bring T7 halfway to the line through T4 and T11.
    let (t4, t7, t11) = (c("T4"), c("T7"), c("T11"));
    let mid = t11 + (t4 - t11) * ((t7.z - t11.z) / (t4.z - t11.z));
    let target = Vec3::new(t7.x, 0.5 * (t7.y + mid.y), t7.z);
    let after = spine
        .corrected(&[("T11", t11), ("T7", target), ("T4", t4)])
        .unwrap();
    let cobb_after = after.major_curve(1.0).map_or(0.0, |m| m.cobb_deg);
    assert!(cobb_after < before - 5.0, "{before} -> {cobb_after}");
    // Undriven vertebrae follow smoothly: S1 stays, T7's neighbours move less than T7.
    assert_eq!(
        after.centres[VERTEBRAE.len() - 1],
        spine.centres[VERTEBRAE.len() - 1]
    );
    let moved = |name: &str| {
        let i = VERTEBRAE.iter().position(|v| *v == name).unwrap();
        (after.centres[i] - spine.centres[i]).norm()
    };
    assert!(moved("T6") < moved("T7") && moved("T8") < moved("T7") && moved("T6") > 0.0);
    // No move, no change.
    let same = spine
        .corrected(&[("T11", t11), ("T7", t7), ("T4", t4)])
        .unwrap();
    assert!((same.major_curve(1.0).unwrap().cobb_deg - before).abs() < 1e-9);
    eprintln!("T7 halfway to the T4-T11 line: Cobb {before:.2} -> {cobb_after:.2} deg");
}

#[test]
fn bad_landmarks_are_refused() {
    let spine = spine_of(&single(20.0));
    let mut c = spine.centres.clone();
    c[3].x = f64::NAN;
    assert_eq!(
        Spine::new(c).unwrap_err().to_string(),
        "landmark T3 has a non-finite coordinate"
    );
    let mut c = spine.centres.clone();
    c[5] = c[4];
    assert!(Spine::new(c).unwrap_err().to_string().contains("coincide"));
    assert!(Spine::new(spine.centres[..10].to_vec()).is_err());
    assert!(spine.corrected(&[("T99", Vec3::zeros())]).is_err());
}

#[test]
fn the_shipped_torso_is_about_200k_triangles_and_open_only_at_its_ends() {
    let g = generate(&SyntheticPatient::right_thoracic());
    let m = &g.surface;
    m.validate().unwrap();
    assert!(
        (190_000..=210_000).contains(&m.triangles.len()),
        "{}",
        m.triangles.len()
    );
    let r = m.report();
    assert_eq!(r.holes, 2, "open at the neck and the hips only: {r:?}");
    assert_eq!((r.non_manifold_edges, r.degenerate_faces), (0, 0));
    let (lo, hi) = m.bounds();
    let size = hi - lo;
    assert!(
        size.z > 0.45 && size.z < 0.6 && size.y > 0.25 && size.y < 0.4,
        "{size}"
    );
    // Deterministic.
    assert_eq!(
        generate(&SyntheticPatient::right_thoracic()).surface,
        g.surface
    );
    // The rib hump: on the convex (right, -y) side the back stands out further than on the left.
    let thoracic: Vec<_> = m
        .positions
        .iter()
        .filter(|p| (p.z - 0.30).abs() < 0.01)
        .collect();
    let back = |sign: f64| {
        thoracic
            .iter()
            .filter(|p| p.y * sign > 0.03)
            .map(|p| -p.x)
            .fold(f64::MIN, f64::max)
    };
    assert!(
        back(-1.0) > back(1.0) + 0.005,
        "hump {} vs {}",
        back(-1.0),
        back(1.0)
    );
}

mod files {
    use scolio_studio::io::landmarks::{load_landmarks, parse_landmarks};
    use scolio_studio::io::mesh_io::load_mesh;
    use std::path::Path;

    fn scans() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scans")
    }

    /// The shipped scans are what the generator makes today (regenerate with `scolio synthesize`).
    #[test]
    fn shipped_scans_load_and_match_the_generator() {
        use scolio_studio::patient::synthetic::{SyntheticPatient, generate};
        let scan = load_mesh(&scans().join("synthetic_right_thoracic_35deg.ply"), None).unwrap();
        assert_eq!(scan.mesh.triangles.len(), 200_000);
        assert!(scan.normals_from_file && scan.warnings.iter().any(|w| w.starts_with("2 hole")));
        let g = generate(&SyntheticPatient::right_thoracic());
        let worst = scan
            .mesh
            .positions
            .iter()
            .zip(&g.surface.positions)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-6,
            "the file is the generator's output to f32 precision: {worst}"
        );
        let lm =
            load_landmarks(&scans().join("synthetic_right_thoracic_35deg.landmarks.json")).unwrap();
        assert!(lm.synthetic && lm.name.unwrap().starts_with("SYNTHETIC"));
        let major = lm.spine.major_curve(1.0).unwrap();
        assert!(
            (major.cobb_deg - 35.0).abs() < 0.5
                && (lm.cobb_deg.unwrap() - major.cobb_deg).abs() < 1e-9
        );
        let dbl = load_landmarks(&scans().join("synthetic_double_curve.landmarks.json")).unwrap();
        assert!(dbl.spine.curves(5.0).len() >= 2);
        assert!(load_mesh(&scans().join("synthetic_double_curve.ply"), None).is_ok());
    }

    #[test]
    fn bad_landmark_files_are_refused_with_the_key() {
        let text =
            std::fs::read_to_string(scans().join("synthetic_right_thoracic_35deg.landmarks.json"))
                .unwrap();
        let p = Path::new("lm.json");
        let e = parse_landmarks(&text.replace("\"T7\"", "\"T77\""), p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("vertebrae.T77"), "{e}");
        let e =
            parse_landmarks(&text.replace("\"units\": \"m\"", "\"units\": \"cm\""), p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("units"), "{e}");
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["vertebrae"].as_object_mut().unwrap().remove("T4");
        let e = parse_landmarks(&v.to_string(), p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("vertebrae.T4"), "{e}");
        let e = parse_landmarks("{\"units\": \"m\",\n \"frame\": 3}", p).unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        // JSON has no NaN; a huge exponent overflows to infinity and is refused by serde or by us.
        assert!(parse_landmarks(&text.replacen("0.45999999999999985", "1e999", 1), p).is_err());
    }
}
