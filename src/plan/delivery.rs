//! A session as the rig delivered it, against the plan: each ring's pose at the end of the
//! hold, the pads, and the vertebrae. A rig measures no vertebrae: what is given for them is
//! the model's estimate from the measured rings (the chain's static equilibrium with the rings
//! held where the rig's strokes put them), named as such, with the pads' disagreement with that
//! estimate as its check.

use super::{Plan, VertebraMove, major_cobb, vertebrae_held};
use crate::model::machine::RING_NAMES;
use crate::model::pose::Pose;

/// How far a ring may end from its planned position at the hold for the session to count as
/// delivered (mm): issue 28's bound for the software rig.
pub const RING_TOLERANCE_MM: f64 = 1.0;
/// How far the vertebrae's Cobb angle may end from the plan's (deg): issue 28's bound.
pub const COBB_TOLERANCE_DEG: f64 = 1.0;

/// One moving ring at the end of the hold.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RingDelivery {
    pub ring: &'static str,
    /// The ring's planned move from rest, in {H} (x anterior, y left, z cranial; mm).
    pub planned_mm: [f64; 3],
    /// The move the rig's strokes put it at (forward kinematics of the measured strokes; mm).
    pub achieved_mm: [f64; 3],
    /// |achieved - planned| (mm).
    pub error_mm: f64,
    /// The angle between the planned and the achieved orientation (deg).
    pub rotation_error_deg: f64,
}

/// A session delivered, against its plan.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Delivery {
    /// 1-based, as the CLI names it.
    pub session: usize,
    pub fraction: f64,
    pub rings: Vec<RingDelivery>,
    /// Each pad's force as its sensor reads it (N, + pushing into the torso; the strap's
    /// preload not included), T11 1-6, T7 1-6, T4 1-6: what the plan's statics give with the
    /// rings at their planned poses.
    pub pads_planned_n: Vec<f64>,
    /// As measured at the end of the hold.
    pub pads_measured_n: Vec<f64>,
    /// What the model gives with the rings where they were measured (the estimate's pads).
    pub pads_estimated_n: Vec<f64>,
    /// The RMS of measured less estimated pads (N): how far the measured pads disagree with
    /// the torso model the vertebrae's estimate comes from.
    pub pads_residual_rms_n: f64,
    /// The vertebrae's major Cobb angle before the correction (deg).
    pub cobb_before_deg: f64,
    /// The plan's, at the vertebrae (deg).
    pub cobb_planned_deg: f64,
    /// The model's estimate of the vertebrae's Cobb angle from the measured rings (deg): an
    /// estimate, not a measurement (a rig measures no vertebrae).
    pub cobb_estimate_deg: f64,
    /// Every ring within [`RING_TOLERANCE_MM`].
    pub rings_within_tolerance: bool,
    /// The estimate within [`COBB_TOLERANCE_DEG`] of the plan.
    pub cobb_estimate_within_tolerance: bool,
}

/// Session `index` (0-based) of `plan` at `moves`, delivered with the SGPs at `measured` (each
/// {B_k} in {A_k}, from the strokes) and the pads reading `pads_n` at the end of its hold.
pub fn delivery(
    plan: &Plan,
    moves: &[VertebraMove; 3],
    index: usize,
    measured: &[Pose; 3],
    pads_n: &[f64; 18],
) -> Result<Delivery, String> {
    let session = plan
        .sessions
        .get(index)
        .ok_or(format!("the plan has no session {}", index + 1))?;
    let ex = &plan.machine;
    let targets = super::sgp_targets(ex, &plan.torso, moves, session.fraction);
    let rest = ex.ring_poses(&ex.rest);
    let planned = ex.ring_poses(&targets);
    let achieved = ex.ring_poses(measured);
    let rings = (1..4)
        .map(|k| {
            let mm = |p: &Pose| {
                let d = (p.position - rest[k].position) * 1e3;
                [d.x, d.y, d.z]
            };
            RingDelivery {
                ring: RING_NAMES[k],
                planned_mm: mm(&planned[k]),
                achieved_mm: mm(&achieved[k]),
                error_mm: (achieved[k].position - planned[k].position).norm() * 1e3,
                rotation_error_deg: planned[k]
                    .rotation
                    .angle_to(&achieved[k].rotation)
                    .to_degrees(),
            }
        })
        .collect::<Vec<_>>();
    let held = |r: &[Pose; 4]| [r[1], r[2], r[3]];
    let (planned_spine, planned_eq) = vertebrae_held(&plan.torso, &held(&planned))?;
    let (estimate, estimate_eq) = vertebrae_held(&plan.torso, &held(&achieved))
        .map_err(|e| format!("the vertebrae cannot be estimated at the measured rings: {e}"))?;
    let flat = |p: &[[f64; 6]; 3]| p.iter().flatten().copied().collect::<Vec<f64>>();
    let pads_estimated_n = flat(&estimate_eq.pads);
    let residual = pads_n
        .iter()
        .zip(&pads_estimated_n)
        .map(|(m, e)| (m - e).powi(2))
        .sum::<f64>()
        / 18.0;
    let cobb_planned_deg = major_cobb(&planned_spine);
    let cobb_estimate_deg = major_cobb(&estimate);
    Ok(Delivery {
        session: index + 1,
        fraction: session.fraction,
        rings_within_tolerance: rings.iter().all(|r| r.error_mm <= RING_TOLERANCE_MM),
        rings,
        pads_planned_n: flat(&planned_eq.pads),
        pads_measured_n: pads_n.to_vec(),
        pads_estimated_n,
        pads_residual_rms_n: residual.sqrt(),
        cobb_before_deg: major_cobb(&plan.spine),
        cobb_planned_deg,
        cobb_estimate_deg,
        cobb_estimate_within_tolerance: (cobb_estimate_deg - cobb_planned_deg).abs()
            <= COBB_TOLERANCE_DEG,
    })
}

impl Delivery {
    /// The table `scolio plan run` prints.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "session {} ({:.0} %), at the end of its hold: planned against achieved",
            self.session,
            self.fraction * 100.0
        );
        let _ = writeln!(
            out,
            "  ring   planned x, y, z (mm)        achieved x, y, z (mm)       error (mm)  rotation (deg)"
        );
        for r in &self.rings {
            let v = |a: &[f64; 3]| format!("{:7.2} {:7.2} {:7.2}", a[0], a[1], a[2]);
            let _ = writeln!(
                out,
                "  {:<5}  {}     {}     {:6.2}      {:6.3}",
                r.ring,
                v(&r.planned_mm),
                v(&r.achieved_mm),
                r.error_mm,
                r.rotation_error_deg
            );
        }
        let _ = writeln!(
            out,
            "  pads (N, as the sensors read them, + pushing): planned / measured / the model at the measured rings"
        );
        for (k, name) in RING_NAMES[1..].iter().enumerate() {
            let row = |v: &[f64]| {
                v[6 * k..6 * k + 6]
                    .iter()
                    .map(|f| format!("{f:6.1}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let _ = writeln!(out, "  {name:<4} planned   {}", row(&self.pads_planned_n));
            let _ = writeln!(out, "       measured  {}", row(&self.pads_measured_n));
            let _ = writeln!(out, "       model     {}", row(&self.pads_estimated_n));
        }
        let _ = writeln!(
            out,
            "  vertebrae's Cobb angle: before {:.2} deg, planned {:.2} deg, estimated {:.2} deg (an estimate: the model's vertebrae at the measured rings; the pads disagree with it by {:.2} N RMS)",
            self.cobb_before_deg,
            self.cobb_planned_deg,
            self.cobb_estimate_deg,
            self.pads_residual_rms_n
        );
        let _ = writeln!(
            out,
            "  rings within {RING_TOLERANCE_MM} mm: {}; the estimate within {COBB_TOLERANCE_DEG} deg of the plan: {}",
            yes(self.rings_within_tolerance),
            yes(self.cobb_estimate_within_tolerance)
        );
        out
    }
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}
