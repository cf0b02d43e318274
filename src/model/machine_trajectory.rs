//! The desired motion of the machine: one single-SGP trajectory per SGP (the relative pose of
//! {B_k} in {A_k}), sampled into the machine's state and accelerations for the analyses and the
//! closed loops.

use super::machine::{Exoskeleton, MachineAccel, MachineState};
use super::pose::Accel;

/// The desired motion of the machine: one single-SGP trajectory per SGP (relative pose of {B_k}
/// in {A_k}); `None` holds that SGP at rest, and a shorter motion holds its end.
#[derive(Clone, Debug, PartialEq)]
pub struct MachineTrajectory {
    pub sgp: [Option<super::trajectory::Trajectory>; 3],
}

/// One sample of a machine trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachinePoint {
    /// chi = [x y z alpha beta gamma] of each SGP.
    pub chi: [[f64; 6]; 3],
    pub state: MachineState,
    pub accel: MachineAccel,
}

impl MachineTrajectory {
    /// The longest of the three motions (s); 0 when all three hold.
    pub fn duration(&self) -> f64 {
        self.sgp
            .iter()
            .flatten()
            .map(|t| t.duration())
            .fold(0.0, f64::max)
    }

    /// The desired state at time t; an SGP without a trajectory stays at `ex.rest`.
    pub fn sample(&self, ex: &Exoskeleton, t: f64) -> MachinePoint {
        let mut out = MachinePoint {
            chi: [[0.0; 6]; 3],
            state: ex.rest_state(),
            accel: [Accel::default(); 3],
        };
        for (k, traj) in self.sgp.iter().enumerate() {
            match traj {
                Some(traj) => {
                    let p = traj.sample(t);
                    out.chi[k] = p.chi;
                    out.state.pose[k] = p.pose;
                    out.state.twist[k] = p.twist;
                    out.accel[k] = p.accel;
                }
                // The rest's angles only where they are used (an analysis samples its
                // trajectory twice per step).
                None => out.chi[k] = ex.rest[k].to_xyz_angles(),
            }
        }
        out
    }
}

impl MachineTrajectory {
    /// A single-SGP motion (e.g. the paper's run A, which starts at Table 1's q0) as SGP2's
    /// displacement from the machine's SGP2 rest, SGP1 and SGP3 held at rest. Positions are
    /// offset; orientations are offset in the fixed-axis angles.
    pub fn sgp2_displaced(ex: &Exoskeleton, single: &super::trajectory::Trajectory) -> Self {
        use super::trajectory::{Segment, SegmentKind, Trajectory};
        let rest = ex.rest[1].to_xyz_angles();
        let q0 = single.start();
        let delta: [f64; 6] = std::array::from_fn(|i| rest[i] - q0[i]);
        let shift = |to: &[f64; 6]| -> [f64; 6] { std::array::from_fn(|i| to[i] + delta[i]) };
        let segments: Vec<Segment> = single
            .segments()
            .iter()
            .map(|s| Segment {
                kind: match &s.kind {
                    SegmentKind::Cubic { to } => SegmentKind::Cubic { to: shift(to) },
                    SegmentKind::Quintic { to } => SegmentKind::Quintic { to: shift(to) },
                    other => *other,
                },
                duration: s.duration,
            })
            .collect();
        let t = Trajectory::new(rest, segments).expect("a valid trajectory shifted stays valid");
        Self {
            sgp: [None, Some(t), None],
        }
    }
}
