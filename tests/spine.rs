//! The spine as the thing that moves (issue 28): the vertebral chain, its condensation onto the
//! rings' levels, the compression-only pads' equilibrium and the shipped calibration.

use scolio_studio::io::machine_toml::{parse_coupled_torso, shipped_machine};
use scolio_studio::model::coupled_torso::{CoupledTorso, TorsoState};
use scolio_studio::model::machine::RingMotion;
use scolio_studio::model::pose::Pose;
use scolio_studio::model::spine_chain::SpineChain;
use scolio_studio::patient::spine::Spine;
use scolio_studio::plan::major_cobb;

fn still(rings: &[Pose; 3]) -> [RingMotion; 3] {
    rings.map(|pose| RingMotion {
        pose,
        twist: Default::default(),
        accel: Default::default(),
    })
}

/// A brace's three-point load: the apex's ring (T7) moved coronally toward the body axis by
/// `s` of its vertebra's offset, the rings at T4 and T11 held.
fn three_point(torso: &CoupledTorso, s: f64) -> [Pose; 3] {
    let mut rings = torso.ring_rest;
    rings[1].position.y -= torso.levels[1].centre.y * s;
    rings
}

/// The vertebrae's Cobb angle and the apex ring's corrective push (its pads' coronal force).
fn cobb_and_push(torso: &CoupledTorso, rings: &[Pose; 3]) -> (f64, f64) {
    let e = torso.chain_equilibrium(rings).unwrap();
    let spine = Spine::new(torso.chain().centres(&e.nodes).to_vec()).unwrap();
    let push = torso.wrench_of_pads(1, &rings[1], &e.pads[1])[1].abs();
    (major_cobb(&spine), push)
}

/// The in-brace correction at a 58 N push (%), by bisection on the push.
fn correction_at_58_n(torso: &CoupledTorso) -> f64 {
    let before = major_cobb(&Spine::new(torso.chain().rest().to_vec()).unwrap());
    let (mut lo, mut hi) = (0.0, 20.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if cobb_and_push(torso, &three_point(torso, mid)).1 < 58.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (after, _) = cobb_and_push(torso, &three_point(torso, lo));
    100.0 * (before - after) / before
}

/// The shipped torso on the published segments with the in-vivo factor 1.
fn uncalibrated(torso: &CoupledTorso) -> CoupledTorso {
    let c = torso.chain();
    let chain = SpineChain::new(
        *c.rest(),
        *c.base_segments(),
        c.factors().0,
        1.0,
        ["T11", "T7", "T4"],
    )
    .unwrap();
    torso.with_chain(chain)
}

/// The static stiffness at ring k along axis j by the equilibrium of the whole chain (the banded
/// solve: the levels and every vertebra re-solved at each side of a 1 um move), against
/// `ring_impedance`'s linearisation of the condensed spine.
#[test]
fn the_ring_impedance_is_the_equilibriums_stiffness() {
    let (_, torso) = shipped_machine();
    let rest = torso.ring_rest;
    for k in 0..3 {
        let (kk, _) = torso.ring_impedance(k, &rest).unwrap();
        for j in 0..2 {
            let h = 1e-6;
            let force = |sign: f64| {
                let mut rings = rest;
                rings[k].position[j] += sign * h;
                let e = torso.banded_equilibrium(&rings).unwrap();
                torso.wrench_of_pads(k, &rings[k], &e.pads[k])[j]
            };
            let fd = (force(1.0) - force(-1.0)) / (2.0 * h);
            assert!(
                (fd - kk[(j, j)]).abs() < 1e-4 * fd.abs(),
                "ring {k} axis {j}: {fd} vs {}",
                kk[(j, j)]
            );
        }
    }
}

/// The shipped calibration reproduces both published figures in the correction's plane: the T7
/// ring's lateral stiffness is the paper's Ke (RoSE, in vivo) to 0.1 %, and a three-point push
/// of 58 N at T7 corrects the curve by 37 % (Chase et al. 1989, 58 +- 18 N, 37 +- 21 %) to 0.5
/// points; the AP stiffness gives way (docs/model.md "Calibration": within 50 % of Ke's). The
/// mechanism is the split between tissue and spine: on the published (cadaver) segments the
/// same push corrects under 10 % (asserted), as the issue measured on the torso before.
#[test]
fn the_shipped_torso_reproduces_the_ring_stiffness_and_the_in_brace_correction() {
    let (_, torso) = shipped_machine();
    let (k, _) = torso.ring_impedance(1, &torso.ring_rest).unwrap();
    assert!(
        (k[(1, 1)] - 3106.9).abs() < 1e-3 * 3106.9,
        "y: {}",
        k[(1, 1)]
    );
    assert!(
        (k[(0, 0)] - 3866.5).abs() < 0.5 * 3866.5,
        "x: {}",
        k[(0, 0)]
    );
    let c = correction_at_58_n(&torso);
    assert!((c - 37.0).abs() < 0.5, "{c} %");
    let cadaver = correction_at_58_n(&uncalibrated(&torso));
    eprintln!("correction at 58 N: {c:.1} % (published segments: {cadaver:.1} %)");
    assert!(cadaver < 10.0, "{cadaver}");
}

/// The condensed spine (Guyan, 18 dof, the closed loop's) is the whole chain (102 dof) in
/// statics, pads in and out of contact: the same vertebrae to 1e-9 m at the shipped plan's
/// kind of load, by a dense solve on the levels against the banded solve of the chain.
#[test]
fn the_condensed_spine_is_the_whole_chain_in_statics() {
    let (_, torso) = shipped_machine();
    for s in [0.2, 0.6, 1.0] {
        let rings = three_point(&torso, s);
        let full = torso.banded_equilibrium(&rings).unwrap();
        let cond = torso.chain_equilibrium(&rings).unwrap();
        let lifted = full
            .pads
            .iter()
            .flatten()
            .filter(|f| **f <= -torso.strap_preload_n)
            .count();
        for (a, b) in full.nodes.iter().zip(&cond.nodes) {
            assert!((a - b).amax() < 1e-9, "{s}: {a} vs {b}");
        }
        for (a, b) in full.pads.iter().flatten().zip(cond.pads.iter().flatten()) {
            assert!((a - b).abs() < 1e-6, "{s}: pad {a} vs {b} N");
        }
        eprintln!("push {s}: {lifted} pads off the skin");
    }
    // At the full push some pad has left the skin: the contact set was exercised.
    let full = torso.banded_equilibrium(&three_point(&torso, 1.0)).unwrap();
    assert!(
        full.pads
            .iter()
            .flatten()
            .any(|f| *f <= -torso.strap_preload_n)
    );
}

/// The equilibrium is where a damped run of the levels settles (the condensed spine's
/// dynamics, the pads compression-only, the rings held): a second formulation, by time
/// integration instead of a solve.
#[test]
fn the_equilibrium_is_where_a_damped_run_settles() {
    let (_, torso) = shipped_machine();
    let rings = three_point(&torso, 0.8);
    let motion = still(&rings);
    let mut s = TorsoState::default();
    let dt = 2e-5;
    for _ in 0..(3.0 / dt) as usize {
        let a = torso.forces(&motion, &s).u_dd;
        for (k, ak) in a.iter().enumerate() {
            s.u_dot[k] += ak * dt;
            let v = s.u_dot[k];
            s.u[k] += v * dt;
        }
    }
    let e = torso.equilibrium(&rings).unwrap();
    for k in 0..3 {
        assert!(
            (s.u[k] - e.u[k]).amax() < 1e-7,
            "level {k}: {} vs {}",
            s.u[k],
            e.u[k]
        );
    }
}

/// A pad pushes and never pulls: at the three-point load every pad's force is at least -P
/// (its strap's preload: compression P + f >= 0), and the pads that left the skin stand off
/// it. With the contact rule removed (a preload no force reaches: the pads glued on) the same
/// load has pads pulling on the skin (asserted), and the vertebrae go elsewhere.
#[test]
fn a_pad_pushes_and_never_pulls() {
    let (_, torso) = shipped_machine();
    let rings = three_point(&torso, 1.0);
    let e = torso.chain_equilibrium(&rings).unwrap();
    let p = torso.strap_preload_n;
    assert!(e.pads.iter().flatten().all(|f| *f >= -p - 1e-9));
    let mut glued = torso.clone();
    glued.strap_preload_n = 1e9;
    let g = glued.chain_equilibrium(&rings).unwrap();
    let pulling = g.pads.iter().flatten().filter(|f| **f < -p).count();
    assert!(pulling > 0);
    let moved = (0..17)
        .map(|n| (g.nodes[n] - e.nodes[n]).amax())
        .fold(0.0, f64::max);
    assert!(moved > 1e-5, "{moved}");
}

fn shipped_torso_text() -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(root.join("assets/exoskeleton/patient_torso.toml")).unwrap()
}

/// A torso file with a segment that is not positive definite, a pad area of 0, or a wrong
/// segment name is refused with the file, the line and the key.
#[test]
fn a_bad_spine_in_a_torso_file_names_the_file_line_and_key() {
    let (_, torso) = shipped_machine();
    let text = shipped_torso_text();
    let path = std::path::Path::new("bad_torso.toml");
    let parse = |t: &str| {
        parse_coupled_torso(t, path, torso.ring_rest)
            .unwrap_err()
            .to_string()
    };
    // T7-T8's stiffness with a zero lateral bending: the chain leaves it free to bend.
    let at = text.find("name = \"T7-T8\"").unwrap();
    let line_end = at + text[at..].find("stiffness = [").unwrap();
    let close = line_end + text[line_end..].find(']').unwrap();
    let values: Vec<&str> = text[line_end + 13..close].split(", ").collect();
    let mut bent = values.clone();
    bent[3] = "0";
    let bad = format!(
        "{}stiffness = [{}{}",
        &text[..line_end],
        bent.join(", "),
        &text[close..]
    );
    let e = parse(&bad);
    assert!(
        e.contains("bad_torso.toml") && e.contains("segment[6]"),
        "{e}"
    );
    assert!(
        e.contains("T7-T8") && e.contains("positive definite"),
        "{e}"
    );
    assert!(
        e.contains("bad_torso.toml:") && e.contains(": `segment[6]`"),
        "{e}"
    );
    let e = parse(&text.replacen("area_cm2 = 40", "area_cm2 = 0", 1));
    assert!(
        e.contains("level[0].pad[0].area_cm2") && e.contains("> 0"),
        "{e}"
    );
    let e = parse(&text.replacen("name = \"T1-T2\"", "name = \"T2-T1\"", 1));
    assert!(e.contains("segment[0].name") && e.contains("T1-T2"), "{e}");
    // The three-segment format before the chain is refused by name, not read as something else.
    let e = parse("description = \"old\"\n[[level]]\nname = \"T11\"\n");
    assert!(e.contains("[spine]"), "{e}");
}

/// A torso scaled as a course learns it (each ring's tissue and the spine, `plan::adapt::scaled`)
/// written as a torso file and read back is the same torso: the spine's factor (`[spine] scale`)
/// included. (Without the key the file reads back with the spine as published, and a software
/// rig given it presses on another patient than the one meant: this fails.)
#[test]
fn a_scaled_torso_written_and_read_back_is_the_same_torso() {
    let (_, torso) = shipped_machine();
    let scaled =
        scolio_studio::plan::adapt::scaled(&torso, &[0.1, 1.3f64.ln(), 0.8f64.ln(), 1.8f64.ln()]);
    assert!((scaled.spine_scale - 1.8).abs() < 1e-12);
    let text = scolio_studio::io::machine_toml::torso_toml(&scaled);
    let back =
        parse_coupled_torso(&text, std::path::Path::new("scaled.toml"), torso.ring_rest).unwrap();
    assert!((back.spine_scale - scaled.spine_scale).abs() < 1e-12);
    for (a, b) in back.levels.iter().zip(&scaled.levels) {
        for (p, q) in a.pads.iter().zip(&b.pads) {
            assert!((p.stiffness / q.stiffness - 1.0).abs() < 1e-9);
        }
    }
    let bad = text.replace("scale = 1.8", "scale = -1");
    let e = parse_coupled_torso(&bad, std::path::Path::new("scaled.toml"), torso.ring_rest)
        .unwrap_err()
        .to_string();
    assert!(e.contains("spine.scale"), "{e}");
}
