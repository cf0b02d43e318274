//! Closed-form dynamics of one SGP, paper eqs 1-17:
//! M(chi) chi_dd + C(chi, chi_d) chi_d + G(chi) + F_e + F_d = J^T tau.
//! All quantities in {A}; chi_d is the twist [v; omega], chi_dd its time derivative.

use super::kinematics::{Limbs, inverse_kinematics, jacobian};
use super::pose::{Accel, Mat3, Mat6, Pose, Twist, Vec3, Vec6, blocks, skew};
use super::sgp::{CoriolisForm, Sgp};
use std::fmt;

/// M, C and G of eqs 2-4 at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicsTerms {
    pub mass: Mat6,
    pub coriolis: Mat6,
    pub gravity: Vec6,
}

/// The 3x3 terms of one limb in the coordinates x_i of its joint B_i (eqs 12-17).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimbTerms {
    /// M_i, eq 12.
    pub mass: Mat3,
    /// C_i, eq 14 (form chosen by [`CoriolisForm`]).
    pub coriolis: Mat3,
    /// G_i, eq 16.
    pub gravity: Vec3,
}

/// Why the dynamics could not be evaluated at a state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DynamicsError {
    /// A limb has zero or non-finite length (its joints coincide).
    DegenerateLimb { limb: usize, length: f64 },
    /// J^T tau = F cannot be solved: the pose is singular.
    SingularJacobian,
    /// M (+ the torso's mass) is not positive definite.
    MassNotPositiveDefinite,
    /// A state, force or acceleration is NaN or infinite.
    NonFinite { what: &'static str },
}

impl fmt::Display for DynamicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::DegenerateLimb { limb, length } => {
                write!(f, "limb {} has a degenerate length {length} m", limb + 1)
            }
            Self::SingularJacobian => write!(f, "the Jacobian is singular at this pose"),
            Self::MassNotPositiveDefinite => write!(f, "the mass matrix is not positive definite"),
            Self::NonFinite { what } => write!(f, "{what} is not finite"),
        }
    }
}

impl std::error::Error for DynamicsError {}

/// Eq 13: m_ce = (m1 c1^2 + m2 (l - c2)^2) / l^2.
#[inline]
pub fn m_ce(sgp: &Sgp, l: f64) -> f64 {
    let lb = &sgp.limb;
    (lb.cylinder_mass * lb.cylinder_com.powi(2) + lb.piston_mass * (l - lb.piston_com).powi(2))
        / (l * l)
}

/// Eq 15: m_co. [`CoriolisForm::Derived`] is d/dl of the transverse mass times l/2, from the
/// limb's Lagrangian; [`CoriolisForm::PaperEq14`] is the printed text.
#[inline]
pub fn m_co(sgp: &Sgp, l: f64) -> f64 {
    let lb = &sgp.limb;
    let inertial = (sgp.ixx() + l * l * m_ce(sgp, l)) / (l * l);
    match sgp.coriolis {
        CoriolisForm::Derived => lb.piston_mass * (l - lb.piston_com) / l - inertial,
        CoriolisForm::PaperEq14 => lb.cylinder_mass * lb.cylinder_com / l - inertial,
    }
}

/// Eq 17: m_ge = (m1 c1 + m2 (l - c2)) / l.
#[inline]
pub fn m_ge(sgp: &Sgp, l: f64) -> f64 {
    let lb = &sgp.limb;
    (lb.cylinder_mass * lb.cylinder_com + lb.piston_mass * (l - lb.piston_com)) / l
}

/// Eqs 12, 14, 16 for limb i, given x_dot_i (velocity of B_i in {A}).
pub fn limb_terms(sgp: &Sgp, l: f64, s: &Vec3, x_dot: &Vec3) -> LimbTerms {
    let m2 = sgp.limb.piston_mass;
    let c2 = sgp.limb.piston_com;
    let sx = skew(s);
    let sx2 = sx * sx;
    let l_dot = s.dot(x_dot);
    let mass = sx2 * (m2 - m_ce(sgp, l) - sgp.ixx() / (l * l)) + Mat3::identity() * m2; // (12)
    let coriolis = sx2 * (-(2.0 / l) * m_co(sgp, l) * l_dot)
        - (s * (x_dot.transpose() * sx2)) * (m2 * c2 / (l * l)); // (14)
    let gravity = (sx2 * m_ge(sgp, l) - s * s.transpose() * m2) * sgp.gravity; // (16)
    LimbTerms {
        mass,
        coriolis,
        gravity,
    }
}

/// J_bi^T A J_bi for J_bi = [I3, -(R b_i)x] (eqs 8-9), with rx = (R b_i)x.
#[inline]
fn congruence(a: &Mat3, rx: &Mat3) -> Mat6 {
    blocks(a, &(-a * rx), &(rx * a), &(-rx * a * rx))
}

/// M, C, G of the platform and the six limbs (eqs 2-17) at a pose and twist.
pub fn dynamics_terms(sgp: &Sgp, pose: &Pose, twist: &Twist, limbs: &Limbs) -> DynamicsTerms {
    let r = pose.rotation_matrix();
    let inertia_a = r * sgp.platform_inertia * r.transpose(); // I_A = R Ip R^T
    let omega = twist.angular;
    let zero = Mat3::zeros();
    // Platform, eqs 5-7.
    let mut mass = blocks(
        &(Mat3::identity() * sgp.platform_mass),
        &zero,
        &zero,
        &inertia_a,
    );
    let mut coriolis = blocks(&zero, &zero, &zero, &(skew(&omega) * inertia_a));
    let mut gravity = Vec6::zeros();
    gravity
        .fixed_rows_mut::<3>(0)
        .copy_from(&(-sgp.platform_mass * sgp.gravity));
    // Limbs, eqs 8-11.
    for i in 0..6 {
        let arm = limbs.arm[i];
        let rx = skew(&arm);
        let x_dot = twist.linear + omega.cross(&arm);
        let t = limb_terms(sgp, limbs.length[i], &limbs.unit[i], &x_dot);
        mass += congruence(&t.mass, &rx);
        // J_bi_dot = [0, -((omega x R b_i) x)]
        let wx = skew(&omega.cross(&arm));
        let mw = t.mass * wx;
        coriolis += blocks(&zero, &(-mw), &zero, &(-rx * mw)) + congruence(&t.coriolis, &rx);
        let gi = t.gravity;
        let mut g6 = Vec6::zeros();
        g6.fixed_rows_mut::<3>(0).copy_from(&gi);
        g6.fixed_rows_mut::<3>(3).copy_from(&arm.cross(&gi));
        gravity += g6;
    }
    DynamicsTerms {
        mass,
        coriolis,
        gravity,
    }
}

/// J_bi^T f = [f; (R b_i) x f].
#[inline]
fn wrench_at(arm: &Vec3, f: &Vec3) -> Vec6 {
    let m = arm.cross(f);
    Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z)
}

/// M chi_dd + C chi_d + G (eq 1's left side without the environment), evaluated limb by limb as
/// sum_i J_bi^T (M_i x_dd_i + C_i x_d_i + G_i) with x_dd_i = J_bi chi_dd + J_bi_dot chi_d
/// (eqs 8-17 applied to vectors, no 6x6 assembly). Equal to the matrix form of
/// [`dynamics_terms`] (tested); this is the form the control rate uses.
pub fn task_force(sgp: &Sgp, pose: &Pose, twist: &Twist, accel: &Accel, limbs: &Limbs) -> Vec6 {
    let r = pose.rotation_matrix();
    let inertia_a = r * sgp.platform_inertia * r.transpose();
    let (v_dot, w, w_dot) = (accel.linear, twist.angular, accel.angular);
    let g = sgp.gravity;
    let lb = &sgp.limb;
    let (m2, c2, ixx) = (lb.piston_mass, lb.piston_com, sgp.ixx());
    // Platform, eqs 5-7.
    let f = (v_dot - g) * sgp.platform_mass;
    let m = inertia_a * w_dot + w.cross(&(inertia_a * w));
    let mut out = Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z);
    for i in 0..6 {
        let (arm, s, l) = (limbs.arm[i], limbs.unit[i], limbs.length[i]);
        let x_d = twist.linear + w.cross(&arm);
        let x_dd = v_dot + w_dot.cross(&arm) + w.cross(&w.cross(&arm));
        let l_d = s.dot(&x_d);
        // (s x)^2 y = s (s . y) - y
        let sx2 = |y: &Vec3| s * s.dot(y) - y;
        let mu = m2 - m_ce(sgp, l) - ixx / (l * l);
        let inertial = x_dd * m2 + sx2(&x_dd) * mu; // (12)
        let coriolis = sx2(&x_d) * (-(2.0 / l) * m_co(sgp, l) * l_d)
            - s * (m2 * c2 / (l * l) * (l_d * l_d - x_d.norm_squared())); // (14)
        let s_g = s.dot(&g);
        let gravity = sx2(&g) * m_ge(sgp, l) - s * (m2 * s_g); // (16)
        out += wrench_at(&arm, &(inertial + coriolis + gravity));
    }
    out
}

/// M(chi) alone (eqs 2, 5, 8, 12), for the forward dynamics. With eq 12 written as
/// M_i = alpha_i I3 + mu_i s s^T (alpha_i = m2 - mu_i, mu_i = m2 - m_ce - Ixx / l^2), each limb adds
/// alpha_i J_bi^T J_bi + mu_i w_i w_i^T with w_i = J_bi^T s_i = [s_i; (R b_i) x s_i] (row i of J), and
/// J_bi^T J_bi = [I, -(r x); (r x), |r|^2 I - r r^T]: 3x3 sums and six rank-one updates.
pub fn mass_matrix(sgp: &Sgp, pose: &Pose, limbs: &Limbs) -> Mat6 {
    let r = pose.rotation_matrix();
    let m2 = sgp.limb.piston_mass;
    let ixx = sgp.ixx();
    let (mut sum_alpha, mut sum_alpha_r) = (0.0, Vec3::zeros());
    let mut sum_rot = r * sgp.platform_inertia * r.transpose();
    let mut mass = Mat6::zeros();
    for i in 0..6 {
        let (s, l, arm) = (limbs.unit[i], limbs.length[i], limbs.arm[i]);
        let mu = m2 - m_ce(sgp, l) - ixx / (l * l);
        let alpha = m2 - mu;
        sum_alpha += alpha;
        sum_alpha_r += arm * alpha;
        sum_rot += (Mat3::identity() * arm.norm_squared() - arm * arm.transpose()) * alpha;
        let m = arm.cross(&s);
        let w = Vec6::new(s.x, s.y, s.z, m.x, m.y, m.z);
        mass.ger(mu, &w, &w, 1.0);
    }
    let rx = skew(&sum_alpha_r);
    let lin = Mat3::identity() * (sgp.platform_mass + sum_alpha);
    mass + blocks(&lin, &(-rx), &rx, &sum_rot)
}

fn check_limbs(limbs: &Limbs) -> Result<(), DynamicsError> {
    for (i, &l) in limbs.length.iter().enumerate() {
        if !(l.is_finite() && l > 1e-9) {
            return Err(DynamicsError::DegenerateLimb { limb: i, length: l });
        }
    }
    Ok(())
}

fn check_finite(v: &Vec6, what: &'static str) -> Result<(), DynamicsError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DynamicsError::NonFinite { what })
    }
}

/// Result of one inverse-dynamics evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseDynamics {
    /// Actuator forces tau_i (N), positive extending.
    pub tau: [f64; 6],
    pub limbs: Limbs,
    /// F_tau = M chi_dd + C chi_d + G + F_ext, the task-space wrench.
    pub task_force: Vec6,
}

/// Inverse dynamics (eq 1 solved for tau): J^T tau = M chi_dd + C chi_d + G + external,
/// where `external` = F_e + F_d is the wrench the platform exerts on its surroundings at O_B.
pub fn inverse_dynamics(
    sgp: &Sgp,
    pose: &Pose,
    twist: &Twist,
    accel: &Accel,
    external: &Vec6,
) -> Result<InverseDynamics, DynamicsError> {
    check_finite(&twist.to_vector(), "twist")?;
    check_finite(&accel.to_vector(), "acceleration")?;
    check_finite(external, "external wrench")?;
    if !pose.is_finite() {
        return Err(DynamicsError::NonFinite { what: "pose" });
    }
    let limbs = inverse_kinematics(sgp, pose);
    check_limbs(&limbs)?;
    let task_force = task_force(sgp, pose, twist, accel, &limbs) + external;
    let jt = jacobian(&limbs).transpose();
    let tau = jt
        .lu()
        .solve(&task_force)
        .ok_or(DynamicsError::SingularJacobian)?;
    check_finite(&tau, "actuator force")?;
    Ok(InverseDynamics {
        tau: tau.into(),
        limbs,
        task_force,
    })
}

/// Forward dynamics: (M + M_e) chi_dd = J^T tau - C chi_d - G - f_ext, where the environment's
/// wrench is F_e = M_e chi_dd + f_ext (its acceleration-dependent part M_e moves to the left).
pub fn forward_dynamics(
    sgp: &Sgp,
    pose: &Pose,
    twist: &Twist,
    tau: &[f64; 6],
    env_mass: &Mat6,
    f_ext: &Vec6,
) -> Result<Accel, DynamicsError> {
    let limbs = inverse_kinematics(sgp, pose);
    check_limbs(&limbs)?;
    // C chi_d + G is the task force at zero acceleration.
    let bias = task_force(sgp, pose, twist, &Accel::default(), &limbs);
    let rhs = jacobian(&limbs).transpose() * Vec6::from(*tau) - bias - f_ext;
    check_finite(&rhs, "generalised force")?;
    let chol = (mass_matrix(sgp, pose, &limbs) + env_mass)
        .cholesky()
        .ok_or(DynamicsError::MassNotPositiveDefinite)?;
    let acc = chol.solve(&rhs);
    check_finite(&acc, "acceleration")?;
    Ok(Accel::from_vector(&acc))
}
