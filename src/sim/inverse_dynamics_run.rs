//! Inverse dynamics along a trajectory: at each sample, the pose from the trajectory, the limbs
//! (and whether the actuators can reach them), the torso's wrench (eq 18) and the actuator forces
//! (eq 1). Any sample that is out of reach or near a singularity stops the run with its time.

use crate::model::dynamics::{DynamicsError, inverse_dynamics};
use crate::model::kinematics::{DEFAULT_MAX_CONDITION, condition_number, jacobian};
use crate::model::pose::{Twist, Vec6};
use crate::model::sgp::{Sgp, StrokeExceeded};
use crate::model::torso::Torso;
use crate::model::trajectory::Trajectory;
use std::fmt;

/// One sample of the analysis (SI units, {A}).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseDynamicsSample {
    pub t: f64,
    /// chi = [x y z alpha beta gamma].
    pub chi: [f64; 6],
    pub twist: Twist,
    pub lengths: [f64; 6],
    pub tau: [f64; 6],
    /// F_e: the wrench the platform exerts on the torso at O_B, [force; moment].
    pub wrench: Vec6,
}

/// Settings of the analysis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnalysisOptions {
    /// Sample period (s).
    pub dt: f64,
    /// Poses whose Jacobian has a larger 1-norm condition number stop the run.
    pub max_condition: f64,
    /// Check the limb lengths against the actuator strokes.
    pub check_stroke: bool,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            max_condition: DEFAULT_MAX_CONDITION,
            check_stroke: true,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum AnalysisError {
    InvalidStep {
        dt: f64,
    },
    OutOfReach {
        t: f64,
        limb: usize,
        length: f64,
        min: f64,
        max: f64,
    },
    NearSingular {
        t: f64,
        condition: f64,
        limit: f64,
    },
    Dynamics {
        t: f64,
        source: DynamicsError,
    },
}

impl AnalysisError {
    /// The pose at `t` needs a limb outside its stroke, as `Sgp::outside_stroke` found it.
    pub fn out_of_reach(t: f64, e: StrokeExceeded) -> Self {
        Self::OutOfReach {
            t,
            limb: e.limb,
            length: e.length,
            min: e.min,
            max: e.max,
        }
    }
}

impl fmt::Display for AnalysisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidStep { dt } => {
                write!(f, "sample period must be finite and > 0 s, got {dt}")
            }
            Self::OutOfReach {
                t,
                limb,
                length,
                min,
                max,
            } => write!(
                f,
                "pose out of reach at t = {t:.4} s: limb {} needs {:.2} mm, its actuator spans {:.2}..{:.2} mm",
                limb + 1,
                length * 1e3,
                min * 1e3,
                max * 1e3
            ),
            Self::NearSingular {
                t,
                condition,
                limit,
            } => write!(
                f,
                "pose near a singularity at t = {t:.4} s: cond(J) = {condition:.3e} exceeds {limit:.1e}"
            ),
            Self::Dynamics { t, source } => write!(f, "at t = {t:.4} s: {source}"),
        }
    }
}

impl std::error::Error for AnalysisError {}

/// Sample times 0, dt, 2 dt, ... up to and including the trajectory's end.
pub fn sample_count(duration: f64, dt: f64) -> usize {
    (duration / dt + 1e-9).floor() as usize + 1
}

/// Inverse dynamics at every sample of `trajectory`. The torso's rest pose is its own
/// (normally the trajectory's start).
pub fn run_inverse_dynamics(
    sgp: &Sgp,
    torso: &Torso,
    trajectory: &Trajectory,
    options: &AnalysisOptions,
) -> Result<Vec<InverseDynamicsSample>, AnalysisError> {
    let dt = options.dt;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(AnalysisError::InvalidStep { dt });
    }
    let n = sample_count(trajectory.duration(), dt);
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * dt;
        let p = trajectory.sample(t);
        let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
        let id = inverse_dynamics(sgp, &p.pose, &p.twist, &p.accel, &fe)
            .map_err(|source| AnalysisError::Dynamics { t, source })?;
        if options.check_stroke
            && let Some(e) = sgp.outside_stroke(&id.limbs.length, 1e-12)
        {
            return Err(AnalysisError::out_of_reach(t, e));
        }
        let condition = condition_number(&jacobian(&id.limbs));
        if condition > options.max_condition {
            return Err(AnalysisError::NearSingular {
                t,
                condition,
                limit: options.max_condition,
            });
        }
        out.push(InverseDynamicsSample {
            t,
            chi: p.chi,
            twist: p.twist,
            lengths: id.limbs.length,
            tau: id.tau,
            wrench: fe,
        });
    }
    Ok(out)
}
