//! Inverse kinematics, the Jacobian and forward kinematics of one SGP (MODEL.md section 2).

use super::pose::{Mat6, Pose, Twist, Vec3};
use super::sgp::Sgp;
use std::fmt;

/// The six limbs at one pose: everything later stages reuse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limbs {
    /// x_i = p + R b_i, the platform joints B_i in {A}.
    pub joint: [Vec3; 6],
    /// R b_i, the lever arm of B_i about O_B in {A}.
    pub arm: [Vec3; 6],
    /// l_i = |d_i|.
    pub length: [f64; 6],
    /// s_i = d_i / l_i.
    pub unit: [Vec3; 6],
}

/// Inverse kinematics: d_i = p + R b_i - a_i, l_i = |d_i|, s_i = d_i / l_i.
pub fn inverse_kinematics(sgp: &Sgp, pose: &Pose) -> Limbs {
    let r = pose.rotation.to_rotation_matrix();
    let mut out = Limbs {
        joint: [Vec3::zeros(); 6],
        arm: [Vec3::zeros(); 6],
        length: [0.0; 6],
        unit: [Vec3::zeros(); 6],
    };
    for i in 0..6 {
        let arm = r * sgp.platform_joints[i];
        let joint = pose.position + arm;
        let d = joint - sgp.base_joints[i];
        let l = d.norm();
        out.arm[i] = arm;
        out.joint[i] = joint;
        out.length[i] = l;
        out.unit[i] = d / l;
    }
    out
}

/// Jacobian: l_dot = J [v; omega], row i = [s_i^T, ((R b_i) x s_i)^T]. F_tau = J^T tau.
pub fn jacobian(limbs: &Limbs) -> Mat6 {
    let mut j = Mat6::zeros();
    for i in 0..6 {
        let s = limbs.unit[i];
        let m = limbs.arm[i].cross(&s);
        for k in 0..3 {
            j[(i, k)] = s[k];
            j[(i, k + 3)] = m[k];
        }
    }
    j
}

/// Limb rates l_dot = J twist.
pub fn limb_rates(limbs: &Limbs, twist: &Twist) -> [f64; 6] {
    let mut l_dot = [0.0; 6];
    for (i, ld) in l_dot.iter_mut().enumerate() {
        let xdot = twist.linear + twist.angular.cross(&limbs.arm[i]);
        *ld = limbs.unit[i].dot(&xdot);
    }
    l_dot
}

/// 1-norm condition number of J, ||J||_1 ||J^-1||_1 (infinite when J is singular).
/// J mixes metres and radians; the number is for the units of the twist (m/s, rad/s).
pub fn condition_number(j: &Mat6) -> f64 {
    let norm1 = |m: &Mat6| {
        (0..6)
            .map(|c| m.column(c).iter().map(|v| v.abs()).sum::<f64>())
            .fold(0.0_f64, f64::max)
    };
    match j.try_inverse() {
        Some(inv) => norm1(j) * norm1(&inv),
        None => f64::INFINITY,
    }
}

/// Largest 1-norm condition number of J accepted by default. SGP2's J has cond 25 at q0; the
/// corners of the +-50 mm, +-20 deg box come close to a singularity (docs/model.md, "Forward
/// kinematics"), where assembly modes meet and forces grow without bound.
pub const DEFAULT_MAX_CONDITION: f64 = 250.0;

/// Settings of the Newton-Raphson forward kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FkOptions {
    /// Largest |l_i(chi) - l_meas,i| accepted (m).
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Poses whose Jacobian has a larger 1-norm condition number are refused as near-singular.
    pub max_condition: f64,
}

impl Default for FkOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            max_iterations: 30,
            max_condition: DEFAULT_MAX_CONDITION,
        }
    }
}

/// A converged forward-kinematics solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FkSolution {
    pub pose: Pose,
    pub iterations: usize,
    /// max_i |l_i(pose) - l_meas,i| (m).
    pub residual: f64,
    /// 1-norm condition number of J at the solution.
    pub condition: f64,
}

/// Why a pose could not be computed. Never a wrong pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KinematicsError {
    /// A limb length or the warm start is not finite, or a length is not positive.
    InvalidInput { limb: Option<usize>, value: f64 },
    /// Newton-Raphson did not reach the tolerance.
    NoConvergence { iterations: usize, residual: f64 },
    /// The Jacobian is singular or its condition number exceeds the limit.
    NearSingular { condition: f64, limit: f64 },
}

impl fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidInput {
                limb: Some(i),
                value,
            } => write!(
                f,
                "limb {} length {value} m is not a finite positive number",
                i + 1
            ),
            Self::InvalidInput { limb: None, .. } => write!(f, "the warm-start pose is not finite"),
            Self::NoConvergence {
                iterations,
                residual,
            } => write!(
                f,
                "forward kinematics did not converge in {iterations} iterations (residual {residual:.3e} m)"
            ),
            Self::NearSingular { condition, limit } => write!(
                f,
                "pose is at or near a singularity: cond(J) = {condition:.3e} exceeds {limit:.1e}"
            ),
        }
    }
}

impl std::error::Error for KinematicsError {}

/// Forward kinematics: solve l(chi) = lengths by Newton-Raphson from the warm start `guess`.
/// Each step solves J [dp; dphi] = l_meas - l(chi) and retracts the pose along it.
pub fn forward_kinematics(
    sgp: &Sgp,
    lengths: &[f64; 6],
    guess: &Pose,
    options: &FkOptions,
) -> Result<FkSolution, KinematicsError> {
    for (i, &l) in lengths.iter().enumerate() {
        if !(l.is_finite() && l > 0.0) {
            return Err(KinematicsError::InvalidInput {
                limb: Some(i),
                value: l,
            });
        }
    }
    if !guess.is_finite() {
        return Err(KinematicsError::InvalidInput {
            limb: None,
            value: f64::NAN,
        });
    }
    let mut pose = *guess;
    let mut residual = f64::INFINITY;
    for iteration in 0..=options.max_iterations {
        let limbs = inverse_kinematics(sgp, &pose);
        let mut r = super::pose::Vec6::zeros();
        residual = 0.0;
        for i in 0..6 {
            r[i] = lengths[i] - limbs.length[i];
            residual = f64::max(residual, r[i].abs());
        }
        let j = jacobian(&limbs);
        if residual <= options.tolerance {
            let condition = condition_number(&j);
            if condition > options.max_condition {
                return Err(KinematicsError::NearSingular {
                    condition,
                    limit: options.max_condition,
                });
            }
            return Ok(FkSolution {
                pose,
                iterations: iteration,
                residual,
                condition,
            });
        }
        if iteration == options.max_iterations || !residual.is_finite() {
            break;
        }
        let Some(step) = j.lu().solve(&r) else {
            return Err(KinematicsError::NearSingular {
                condition: f64::INFINITY,
                limit: options.max_condition,
            });
        };
        pose = pose.retract(
            &Vec3::new(step[0], step[1], step[2]),
            &Vec3::new(step[3], step[4], step[5]),
        );
    }
    Err(KinematicsError::NoConvergence {
        iterations: options.max_iterations,
        residual,
    })
}
