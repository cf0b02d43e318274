//! The spine chain's calibration figures on the shipped patient (docs/model.md "The spine
//! chain", "Calibration"): the ring-level stiffness at the thoracic ring (T7) beside the paper's
//! Ke, and the in-brace correction at a Boston brace's total pad force (Chase et al. 1989: 58 N,
//! 37 %) beside the published one. `cargo run --release --example spine_calibration [MACHINE]`:
//! the shipped patient's, or the machine file given (a synthesized patient's, from `scolio
//! rings` or `scolio plan new`).

use scolio_studio::io::machine_toml::shipped_machine;
use scolio_studio::model::coupled_torso::CoupledTorso;
use scolio_studio::model::machine::Exoskeleton;
use scolio_studio::model::pose::Pose;
use scolio_studio::patient::spine::Spine;

/// A brace's three-point load: the apex's ring (T7) moved coronally toward the body axis by `s`
/// of its vertebra's offset, the rings above and below (T4, T11) held where they are.
fn rings_at(ex: &Exoskeleton, torso: &CoupledTorso, s: f64) -> [Pose; 3] {
    let _ = ex;
    let mut rings = torso.ring_rest;
    rings[1].position.y -= torso.levels[1].centre.y * s;
    rings
}

fn cobb(torso: &CoupledTorso, rings: &[Pose; 3]) -> (f64, f64) {
    let e = torso.chain_equilibrium(rings).expect("an equilibrium");
    let centres = torso.chain().centres(&e.nodes).to_vec();
    let spine = Spine::new(centres).unwrap();
    // The corrective force: the apex ring's pads' push along the coronal axis (the counter
    // forces at T4 and T11 are the brace shell's, which Chase et al. did not measure).
    let total = torso.wrench_of_pads(1, &rings[1], &e.pads[1])[1].abs();
    (scolio_studio::plan::major_cobb(&spine), total)
}

fn main() {
    let (ex, mut torso) = match std::env::args().nth(1) {
        None => shipped_machine(),
        Some(path) => {
            match scolio_studio::io::machine_toml::load_machine_and_torso(path.as_ref()) {
                Ok((ex, Some(torso))) => (ex, torso),
                Ok((_, None)) => {
                    eprintln!("{path}: the machine names no coupled torso");
                    std::process::exit(1)
                }
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1)
                }
            }
        }
    };
    // Trial values (the fit): SCALE_AP and SCALE_LAT on the pads facing mostly front/back and
    // sideways, IN_VIVO the chain's factor, PRELOAD the straps'.
    let env = |n: &str| std::env::var(n).ok().and_then(|v| v.parse::<f64>().ok());
    for level in torso.levels.iter_mut() {
        for pad in level.pads.iter_mut() {
            let lateral = pad.direction.y.abs() > pad.direction.x.abs();
            let s = if lateral {
                env("SCALE_LAT")
            } else {
                env("SCALE_AP")
            };
            pad.stiffness *= s.unwrap_or(1.0);
        }
    }
    if let Some(p) = env("PRELOAD") {
        torso.strap_preload_n = p;
    }
    if let Some(f) = env("IN_VIVO") {
        let c = torso.chain();
        let chain = scolio_studio::model::spine_chain::SpineChain::new(
            *c.rest(),
            *c.base_segments(),
            c.factors().0,
            f,
            ["T11", "T7", "T4"],
        )
        .unwrap();
        torso = torso.with_chain(chain);
    }
    let rest = torso.ring_rest;
    let (k, _) = torso.ring_impedance(1, &rest).unwrap();
    println!(
        "T7 ring stiffness: x {:.1} y {:.1} z {:.1} N/m (paper's Ke 3866.5 / 3106.9 / 4961.3)",
        k[(0, 0)],
        k[(1, 1)],
        k[(2, 2)]
    );
    let spine0 = Spine::new(torso.chain().rest().to_vec()).unwrap();
    let c0 = scolio_studio::plan::major_cobb(&spine0);
    // The scale at which the total pad force is 58 N (bisection).
    let (mut lo, mut hi) = (0.0, 20.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if cobb(&torso, &rings_at(&ex, &torso, mid)).1 < 58.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (c, total) = cobb(&torso, &rings_at(&ex, &torso, lo));
    println!(
        "three-point push at T7: {total:.1} N (the T7 ring at {:.0} % of its offset): Cobb {c0:.1} -> {c:.1} deg, correction {:.1} % (Chase 1989: 58 N, 37 +- 21 %)",
        lo * 100.0,
        100.0 * (c0 - c) / c0
    );
}
