//! Interaction controllers of one SGP behind one small trait, and the Kalman estimate of the
//! realised impedance (paper section 4). Each controller owns its (perturbed) model of the SGP
//! and its gains; a step maps the measured state, the desired trajectory point and the measured
//! wrench to actuator forces. No heap allocation in a step.

pub mod identify;
pub mod impedance;
pub mod joint_pd;
pub mod kalman;
pub mod lyapunov;
pub mod mraic;
pub mod registry;
pub mod ring_impedance;
pub mod variable_impedance;

use crate::model::dynamics::{DynamicsError, inverse_dynamics};
use crate::model::pose::{Accel, Pose, Twist, Vec3, Vec6};
use crate::model::sgp::Sgp;
use crate::model::trajectory::TrajectoryPoint;
use std::fmt;

/// What a controller sees at one control tick.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    pub t: f64,
    /// Control period (s).
    pub dt: f64,
    pub desired: &'a TrajectoryPoint,
    /// Measured pose and twist.
    pub pose: &'a Pose,
    pub twist: &'a Twist,
    /// F_m: the measured wrench the platform exerts on the environment, at O_B, in {A}.
    pub wrench: &'a Vec6,
    /// The wrench the plan expects F_m to be with the platform at `desired` (the torso's static
    /// equilibrium there; zero where no plan says): IC's yield compensation takes F_m less it
    /// as the interaction force of its impedance (docs/model.md, "Delivering the planned
    /// pose"). The other controllers do not use it.
    pub planned_wrench: Vec6,
}

/// One named, bounded parameter a GUI can list and set.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub unit: &'static str,
    pub value: f64,
    pub min: f64,
    pub max: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ControlError {
    Dynamics(DynamicsError),
    /// A gain or parameter outside its valid range.
    BadParameter {
        name: String,
        value: f64,
        why: String,
    },
    /// An internal state left the finite numbers (the loop diverged).
    Diverged {
        what: &'static str,
    },
}

impl fmt::Display for ControlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Dynamics(e) => write!(f, "{e}"),
            Self::BadParameter { name, value, why } => {
                write!(f, "parameter {name} = {value}: {why}")
            }
            Self::Diverged { what } => write!(f, "controller diverged: {what} is not finite"),
        }
    }
}

impl std::error::Error for ControlError {}

impl From<DynamicsError> for ControlError {
    fn from(e: DynamicsError) -> Self {
        Self::Dynamics(e)
    }
}

/// The adaptation state a controller exposes for plots and tables (zeros where it has none).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Reference-model error em (MRAIC).
    pub em: Vec6,
    /// Diagonals of A^ and B^, and c^.
    pub a_hat: Vec6,
    pub b_hat: Vec6,
    pub c_hat: Vec6,
    /// The desired stiffness Kd in effect, per axis (IC's; the variable-impedance controller's
    /// as it varies; 0 for MRAIC, whose reference model stands in for it).
    pub kd: Vec6,
    /// The variable-impedance controller's energy tank (J; 0 for the others).
    pub tank_j: f64,
}

/// The interface every interaction controller implements.
pub trait Controller: Send {
    fn name(&self) -> &'static str;
    /// Back to the state at t = 0 (gains kept).
    fn reset(&mut self);
    /// Actuator forces tau (N) for this tick, before actuator limits.
    fn step(&mut self, input: &ControlInput) -> Result<[f64; 6], ControlError>;
    fn diagnostics(&self) -> Diagnostics;
    /// The tunable parameters, with units and valid ranges.
    fn parameters(&self) -> Vec<ParamSpec>;
    /// Set one parameter by name; out-of-range and non-finite values are refused.
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), ControlError>;
}

/// Tracking error e = chi_d - chi and its rate: position difference and the rotation vector of
/// R_d R^T (in {A}); e_d = twist_d - twist. For small errors the rotation vector's components
/// are the errors about {A}'s x, y, z axes.
pub fn tracking_error(desired: &TrajectoryPoint, pose: &Pose, twist: &Twist) -> (Vec6, Vec6) {
    let dp = desired.pose.position - pose.position;
    let dr: Vec3 = (desired.pose.rotation * pose.rotation.inverse()).scaled_axis();
    let e = Vec6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
    let e_d = desired.twist.to_vector() - twist.to_vector();
    (e, e_d)
}

/// F_tau = M^ a + C^ chi_d + G^ + F_m, mapped to actuator forces with the model's J^:
/// the common last stage of eqs 24 and 37. This is the model's inverse dynamics with the
/// measured wrench as the external one; a non-finite result means the loop diverged.
pub fn computed_torque(
    model: &Sgp,
    pose: &Pose,
    twist: &Twist,
    accel: &Vec6,
    wrench: &Vec6,
) -> Result<[f64; 6], ControlError> {
    match inverse_dynamics(model, pose, twist, &Accel::from_vector(accel), wrench) {
        Ok(id) => Ok(id.tau),
        Err(DynamicsError::NonFinite { what }) => Err(ControlError::Diverged { what }),
        Err(e) => Err(ControlError::Dynamics(e)),
    }
}

/// Shared parameter plumbing: a diagonal gain vector exposed as `name_x ... name_gamma`.
pub const AXES: [&str; 6] = ["x", "y", "z", "alpha", "beta", "gamma"];

pub(crate) fn diag_specs(
    out: &mut Vec<ParamSpec>,
    name: &str,
    unit: &'static str,
    v: &Vec6,
    min: f64,
    max: f64,
) {
    for (k, axis) in AXES.iter().enumerate() {
        out.push(ParamSpec {
            name: format!("{name}_{axis}"),
            unit,
            value: v[k],
            min,
            max,
        });
    }
}

/// Parse `name_axis` against `prefix`; returns the axis index.
pub(crate) fn axis_of(name: &str, prefix: &str) -> Option<usize> {
    let rest = name.strip_prefix(prefix)?.strip_prefix('_')?;
    AXES.iter().position(|a| *a == rest)
}

pub(crate) fn check_range(name: &str, value: f64, min: f64, max: f64) -> Result<(), ControlError> {
    if !value.is_finite() || value < min || value > max {
        return Err(ControlError::BadParameter {
            name: name.to_string(),
            value,
            why: format!("must be finite and within [{min}, {max}]"),
        });
    }
    Ok(())
}
