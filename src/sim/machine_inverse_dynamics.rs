//! Inverse dynamics of the whole machine along a machine trajectory: at each sample the three
//! relative poses, the limbs of all 18 actuators (and whether their strokes reach), each SGP's
//! Jacobian condition, the coupled torso's wrench on each ring (its levels advanced by RK4 under
//! the prescribed ring motion) and the 18 forces of the coupled equations of motion.

use super::inverse_dynamics_run::{AnalysisError, AnalysisOptions, sample_count};
use crate::model::coupled_torso::{CoupledTorso, TorsoState};
use crate::model::kinematics::{condition_number, jacobian};
use crate::model::machine::{Exoskeleton, MachineState, MachineTrajectory, inverse_dynamics};
use crate::model::machine_integrator::{TORSO_SUBSTEP, ring_motion, torso_to_next};
use crate::model::pose::{Twist, Vec6};
use std::fmt;

/// One sample (SI units; poses and twists of {B_k} in {A_k}, wrenches in {H}).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineSample {
    pub t: f64,
    pub chi: [[f64; 6]; 3],
    pub twist: [Twist; 3],
    pub lengths: [[f64; 6]; 3],
    pub tau: [[f64; 6]; 3],
    /// The wrench ring k exerts on the torso, at O_Bk, in {H}: [force; moment].
    pub wrench: [Vec6; 3],
}

/// A machine analysis that stopped: which SGP (when one is to blame) and why.
#[derive(Clone, Debug, PartialEq)]
pub struct MachineAnalysisError {
    /// 0-based SGP index.
    pub sgp: Option<usize>,
    pub error: AnalysisError,
}

impl fmt::Display for MachineAnalysisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.sgp {
            Some(k) => write!(f, "SGP{}: {}", k + 1, self.error),
            None => write!(f, "{}", self.error),
        }
    }
}

impl std::error::Error for MachineAnalysisError {}

/// Inverse dynamics at every sample of `trajectory`, with the coupled torso at rest at t = 0
/// (or no torso).
pub fn run_machine_inverse_dynamics(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    trajectory: &MachineTrajectory,
    options: &AnalysisOptions,
) -> Result<Vec<MachineSample>, MachineAnalysisError> {
    let dt = options.dt;
    let whole = |error| MachineAnalysisError { sgp: None, error };
    if !(dt.is_finite() && dt > 0.0) {
        return Err(whole(AnalysisError::InvalidStep { dt }));
    }
    let n = sample_count(trajectory.duration(), dt);
    let mut out = Vec::with_capacity(n);
    let mut torso_state = TorsoState::default();
    // Each sample's rings and levels' forces give the torso's wrench and the first stage of the
    // levels' RK4 step; the next sample's rings end that step.
    let mut p = trajectory.sample(ex, 0.0);
    let at_pads = |st: &MachineState| torso.map(|tr| tr.at_pads(&ring_motion(ex, st)));
    let mut rings = at_pads(&p.state);
    for k in 0..n {
        let t = k as f64 * dt;
        let forces = torso
            .zip(rings.as_ref())
            .map(|(tr, at)| tr.forces_at(at, &torso_state));
        let wrench = forces.map_or([Vec6::zeros(); 3], |f| f.on_torso);
        let id = inverse_dynamics(ex, &p.state, &p.accel, &wrench)
            .map_err(|source| whole(AnalysisError::Dynamics { t, source }))?;
        for (j, sgp) in ex.sgps.iter().enumerate() {
            let at = |error| MachineAnalysisError {
                sgp: Some(j),
                error,
            };
            if options.check_stroke
                && let Some(e) = sgp.outside_stroke(&id.limbs[j].length, 1e-12)
            {
                return Err(at(AnalysisError::out_of_reach(t, e)));
            }
            let condition = condition_number(&jacobian(&id.limbs[j]));
            if condition > options.max_condition {
                return Err(at(AnalysisError::NearSingular {
                    t,
                    condition,
                    limit: options.max_condition,
                }));
            }
        }
        out.push(MachineSample {
            t,
            chi: p.chi,
            twist: p.state.twist,
            lengths: id.limbs.map(|l| l.length),
            tau: id.tau,
            wrench,
        });
        if k + 1 == n {
            break;
        }
        match (torso, &forces, &rings) {
            (Some(torso), Some(f), Some(here)) => {
                let (next, next_rings, levels) = torso_to_next(
                    ex,
                    torso,
                    trajectory,
                    (&p, here),
                    &torso_state,
                    &f.u_dd,
                    (k, dt, TORSO_SUBSTEP),
                );
                (p, rings, torso_state) = (next, Some(next_rings), levels);
            }
            _ => p = trajectory.sample(ex, (k + 1) as f64 * dt),
        }
    }
    Ok(out)
}
