//! The planner: from a target Cobb angle of the vertebrae to the rings' moves at T11, T7 and T4
//! that reach it with the least torso load.
//!
//! The target is the vertebrae's: every candidate is judged where the torso puts the spine,
//! the rings held at their moves and the vertebral chain at its static equilibrium under the
//! pads (`CoupledTorso::chain_equilibrium`), never where the rings are. The Cobb angle is a
//! coronal measure, so the planner moves the rings coronally (sagittal, axial and derotation
//! stay 0; a plan with explicit moves sets them), each toward the body axis, no vertebra past
//! it: a brace corrects the curve. (Without that rule the least load meets the Cobb angle by
//! re-tilting the end vertebrae, leaving the apex where it is: the angle's number, not the
//! spine, corrected.) The rings' coronal moves d = s u are a scale s >= 0 along a unit
//! direction u in R^3 whose components point toward the axis (two angles, folded into that
//! octant). For each u, Brent's root finder (argmin's `BrentRoot`) finds the s at which the
//! vertebrae's major Cobb angle equals the target, so every candidate meets the target
//! exactly; Nelder-Mead (argmin's `NelderMead`) then searches the two angles for the least
//! torso load: the sum of the squared pad forces at that equilibrium. It starts from the
//! straightening direction (each ring toward the body axis in proportion to its vertebra's
//! offset, as run M).

use super::{
    DRIVEN_RING_NAMES, VertebraMove, major_cobb, sgp_targets, vertebrae_at, vertebrae_cobb,
};
use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::Exoskeleton;
use crate::patient::spine::Spine;
use argmin::core::{CostFunction, Error, Executor, State};
use argmin::solver::brent::BrentRoot;
use argmin::solver::neldermead::NelderMead;

/// The longest coronal move the planner considers for one vertebra (m): beyond every stroke.
pub const MAX_MOVE_M: f64 = 0.08;

/// What the planner found.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Planned {
    pub moves: [VertebraMove; 3],
    /// The major curve's Cobb angle after the moves (deg).
    pub cobb_deg: f64,
    /// Sum of the 18 pads' squared forces at the targets, the torso at equilibrium (N^2).
    pub load_n2: f64,
    /// The largest pad force there (N).
    pub peak_pad_n: f64,
    /// Whether the moves reach the target. Where no moves toward the body axis do, the planner
    /// gives the whole straightening (every driven vertebra on the axis) and says so here.
    pub meets_target: bool,
    /// Where the target is not met but lies between the Cobb angles the straightening passes
    /// through: the major Cobb angle just before and just after the jump across it (deg).
    pub gap: Option<(f64, f64)>,
}

/// The straightening's steps the gap is looked for at (fractions of the way to the axis).
const GAP_STEPS: usize = 400;

/// The jump of the major Cobb angle across `target` along the straightening (each driven
/// vertebra toward the axis in proportion to its offset, by `offset`): the angle just before
/// and just after it, where the angle passes the target by more than 1 deg in one step of
/// 1/400 of the way (a reversal of the tilt inside the curve reaching
/// `patient::spine::MIN_REVERSAL_DEG` splits it).
fn gap_across(along: &AlongDirection, offset: &[f64; 3], target: f64) -> Option<(f64, f64)> {
    let cobb =
        |f: f64| vertebrae_cobb(along.ex, along.torso, &coronal(offset.map(|y| -y * f)), 1.0).ok();
    let mut prev = cobb(0.0)?;
    for i in 1..=GAP_STEPS {
        let c = cobb(i as f64 / GAP_STEPS as f64)?;
        if (prev - target) * (c - target) < 0.0 && (prev - c).abs() > 1.0 {
            return Some((prev, c));
        }
        prev = c;
    }
    None
}

/// The torso's load with the rings at `fraction` of `moves`: the sum of the pads' squared forces
/// and the largest, the levels at their static equilibrium. `None` where the torso has none.
pub fn torso_load(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> Option<(f64, f64)> {
    use crate::model::machine::RingMotion;
    let targets = sgp_targets(ex, torso, moves, fraction);
    let rings = ex.ring_poses(&targets);
    let held = [rings[1], rings[2], rings[3]];
    let state = torso.equilibrium(&held)?;
    let motion = held.map(|pose| RingMotion {
        pose,
        twist: Default::default(),
        accel: Default::default(),
    });
    let pads = torso.forces(&motion, &state).pads;
    let all = pads.iter().flatten();
    Some((
        all.clone().map(|f| f * f).sum(),
        all.fold(0.0, |m, f| m.max(f.abs())),
    ))
}

fn coronal(d: [f64; 3]) -> [VertebraMove; 3] {
    d.map(|x| VertebraMove {
        coronal_mm: x * 1e3,
        ..Default::default()
    })
}

/// The unit direction of two angles, each component turned toward the body axis (`toward`:
/// the sign of each vertebra's way back to y = 0).
fn direction(angles: &[f64], toward: &[f64; 3]) -> [f64; 3] {
    let (a, b) = (angles[0], angles[1]);
    let u = [a.cos() * b.cos(), a.sin() * b.cos(), b.sin()];
    std::array::from_fn(|k| u[k].abs() * toward[k])
}

/// The vertebrae's Cobb angle less the target along one direction of the rings' coronal moves,
/// as a function of the scale (m): the rings there, the chain at its equilibrium.
#[derive(Clone, Copy)]
struct AlongDirection<'a> {
    ex: &'a Exoskeleton,
    torso: &'a CoupledTorso,
    u: [f64; 3],
    target: f64,
}

impl AlongDirection<'_> {
    fn cobb(&self, s: f64) -> f64 {
        let moves = coronal(self.u.map(|x| x * s));
        vertebrae_cobb(self.ex, self.torso, &moves, 1.0).unwrap_or(f64::NAN)
    }
}

impl CostFunction for AlongDirection<'_> {
    type Param = f64;
    type Output = f64;
    fn cost(&self, s: &f64) -> Result<f64, Error> {
        Ok(self.cobb(*s) - self.target)
    }
}

/// The step of the scan for the first crossing of the target along a direction (m).
const SCAN_STEP_M: f64 = 0.002;

/// The least scale along `u` that meets the target: the first step of a scan outward at which
/// the Cobb angle reaches the target brackets it, and Brent's method finds it there. (Further
/// out the spine is over-corrected into a curve the other way, whose Cobb angle rises again.)
fn scale_to_target(along: AlongDirection, u: [f64; 3], target: f64) -> Option<f64> {
    let f = AlongDirection { u, target, ..along };
    let f0 = f.cobb(0.0) - target;
    if !f0.is_finite() {
        return None;
    }
    if f0 <= 0.0 {
        return Some(0.0);
    }
    let steps = (MAX_MOVE_M / SCAN_STEP_M).round() as usize;
    let mut lo = 0.0;
    let hi = (1..=steps).map(|i| i as f64 * SCAN_STEP_M).find(|&s| {
        let below = f.cobb(s) - target <= 0.0;
        if !below {
            lo = s;
        }
        below
    })?;
    let res = Executor::new(f, BrentRoot::new(lo, hi, 1e-8))
        .configure(|s| s.max_iters(100))
        .run()
        .ok()?;
    let s = res.state().get_best_param().copied()?;
    // The major Cobb angle jumps where the curve it measures changes (another pair of end
    // vertebrae takes over): a root finder then lands on the jump, not on the target. Such a
    // direction does not meet the target.
    let f = AlongDirection { u, target, ..along };
    ((f.cobb(s) - target).abs() <= COBB_TOLERANCE_DEG).then_some(s)
}

/// How close to the target the planner's moves bring the Cobb angle (deg).
pub const COBB_TOLERANCE_DEG: f64 = 0.05;

/// Nelder-Mead's cost: the torso load of the direction's moves, or a penalty where the target
/// cannot be met along it.
#[derive(Clone, Copy)]
struct LoadOfDirection<'a> {
    ex: &'a Exoskeleton,
    torso: &'a CoupledTorso,
    target: f64,
    /// Each driven vertebra's offset from the body axis (m, y).
    offset: [f64; 3],
}

const UNREACHABLE: f64 = 1e12;

/// The coarse grid of directions the planner starts from when the straightening direction does
/// not meet the target: GRID + 1 angles of each of the two, over the octant.
const GRID: usize = 12;

impl LoadOfDirection<'_> {
    fn moves(&self, angles: &[f64]) -> Option<[VertebraMove; 3]> {
        let toward = self.offset.map(|y| if y > 0.0 { -1.0 } else { 1.0 });
        let u = direction(angles, &toward);
        let along = AlongDirection {
            ex: self.ex,
            torso: self.torso,
            u,
            target: self.target,
        };
        let s = scale_to_target(along, u, self.target)?;
        let moves = coronal(u.map(|x| x * s));
        // No vertebra past the body axis (its ring may go further: the tissue yields).
        let (spine, _, _) = vertebrae_at(self.ex, self.torso, &moves, 1.0).ok()?;
        (0..3)
            .all(|k| {
                let i =
                    crate::patient::spine::vertebra_index(DRIVEN_RING_NAMES[k]).expect("driven");
                let y = spine.centres[i].y;
                y * self.offset[k] >= -1e-9 && y.abs() <= self.offset[k].abs() + 1e-9
            })
            .then_some(moves)
    }
}

impl CostFunction for LoadOfDirection<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, angles: &Vec<f64>) -> Result<f64, Error> {
        Ok(self
            .moves(angles)
            .and_then(|m| torso_load(self.ex, self.torso, &m, 1.0))
            .map_or(UNREACHABLE, |(load, _)| load))
    }
}

/// The moves of T11, T7 and T4 that bring the major curve to `target_deg` with the least torso
/// load. A target at or above the spine's Cobb angle needs no move. An error says why no move
/// reaches it (a target beyond what moves of up to [`MAX_MOVE_M`] give).
pub fn plan_for_cobb(
    spine: &Spine,
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    target_deg: f64,
) -> Result<Planned, String> {
    if !(target_deg.is_finite() && target_deg >= 0.0) {
        return Err(format!("target Cobb angle {target_deg} deg must be >= 0"));
    }
    let before = major_cobb(spine);
    let offset: [f64; 3] = std::array::from_fn(|k| {
        let i = crate::patient::spine::vertebra_index(DRIVEN_RING_NAMES[k])
            .expect("driven vertebrae exist");
        spine.centres[i].y
    });
    let along = AlongDirection {
        ex,
        torso,
        u: [0.0; 3],
        target: target_deg,
    };
    let done = |moves: [VertebraMove; 3], meets_target: bool| -> Result<Planned, String> {
        let cobb_deg = vertebrae_cobb(ex, torso, &moves, 1.0)?;
        // Met is what the corrected spine measures, not what the search believed: the target,
        // or (nothing to correct) at most the target.
        let meets_target = meets_target
            && ((cobb_deg - target_deg).abs() <= COBB_TOLERANCE_DEG
                || (target_deg >= before && cobb_deg <= target_deg));
        let (load_n2, peak_pad_n) = torso_load(ex, torso, &moves, 1.0)
            .ok_or("the coupled torso has no static equilibrium (a level is not held)")?;
        Ok(Planned {
            moves,
            cobb_deg,
            load_n2,
            peak_pad_n,
            meets_target,
            gap: if meets_target {
                None
            } else {
                gap_across(&along, &offset, target_deg)
            },
        })
    };
    if target_deg >= before {
        return done([VertebraMove::default(); 3], true);
    }
    // The straightening direction: each driven vertebra back to the body axis (y = 0).
    let n = offset.iter().map(|x| x * x).sum::<f64>().sqrt();
    let u0 = if n > 1e-9 {
        offset.map(|x| x.abs() / n)
    } else {
        [0.0, 1.0, 0.0]
    };
    let a0 = u0[1].atan2(u0[0]);
    let b0 = u0[2].clamp(-1.0, 1.0).asin();
    let problem = LoadOfDirection {
        ex,
        torso,
        target: target_deg,
        offset,
    };
    // The start: the straightening direction, or where it does not meet the target (the
    // Cobb angle jumps across it along that direction) the least-load direction of a coarse
    // grid over the octant that does.
    let cost = |a: &[f64]| problem.cost(&a.to_vec()).unwrap_or(UNREACHABLE);
    let mut best0 = (cost(&[a0, b0]), a0, b0);
    if best0.0 >= UNREACHABLE {
        let n = GRID;
        for i in 0..=n {
            for j in 0..=n {
                let (a, b) = (
                    std::f64::consts::FRAC_PI_2 * i as f64 / n as f64,
                    std::f64::consts::FRAC_PI_2 * j as f64 / n as f64,
                );
                let c = cost(&[a, b]);
                if c < best0.0 {
                    best0 = (c, a, b);
                }
            }
        }
    }
    let (_, a0, b0) = best0;
    let step = if best0.0 < UNREACHABLE { 0.25 } else { 0.1 };
    let simplex = vec![vec![a0, b0], vec![a0 + step, b0], vec![a0, b0 + step]];
    let start = problem.moves(&simplex[0]);
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-6)
        .map_err(|e| e.to_string())?;
    let res = Executor::new(problem, solver)
        .configure(|s| s.max_iters(120))
        .run()
        .map_err(|e| format!("the planner's search failed: {e}"))?;
    let best = res.state().get_best_param().cloned();
    match best.and_then(|a| problem.moves(&a)).or(start) {
        Some(moves) => done(moves, true),
        // No moves toward the axis reach it: the whole straightening, and what it reaches.
        None => done(coronal(offset.map(|y| -y)), false),
    }
}
