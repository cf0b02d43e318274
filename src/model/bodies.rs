//! The 13 bodies one by one (platform, six cylinders, six pistons): their energy and a
//! Newton-Euler inverse dynamics. This is the second, independent formulation against which the
//! closed form of `dynamics` (eqs 1-17) is checked; it never uses M, C or G.

use super::dynamics::DynamicsError;
use super::kinematics::{Limbs, inverse_kinematics, jacobian};
use super::pose::{Accel, Mat3, Pose, Twist, Vec3, Vec6};
use super::sgp::{Limb, Sgp};

/// What both body-by-body formulations read at a pose: the limbs, the platform's inertia about
/// its centre of mass in {A} (R I R^T), the limb's bodies, their summed transverse inertia, and
/// gravity.
struct BodiesAt<'a> {
    limbs: Limbs,
    inertia_a: Mat3,
    limb: &'a Limb,
    transverse: f64,
    g: Vec3,
}

impl<'a> BodiesAt<'a> {
    fn new(sgp: &'a Sgp, pose: &Pose) -> Self {
        let r = pose.rotation_matrix();
        let (it1, it2) = sgp.body_transverse_inertia();
        Self {
            limbs: inverse_kinematics(sgp, pose),
            inertia_a: r * sgp.platform_inertia * r.transpose(),
            limb: &sgp.limb,
            transverse: it1 + it2,
            g: sgp.gravity,
        }
    }
}

/// Velocities of one limb's bodies.
#[derive(Clone, Copy, Debug)]
struct LimbMotion {
    l: f64,
    s: Vec3,
    /// B_i velocity.
    x_dot: Vec3,
    l_dot: f64,
    s_dot: Vec3,
}

fn limb_motion(l: f64, s: Vec3, arm: &Vec3, twist: &Twist) -> LimbMotion {
    let x_dot = twist.linear + twist.angular.cross(arm);
    let l_dot = s.dot(&x_dot);
    let s_dot = (x_dot - s * l_dot) / l;
    LimbMotion {
        l,
        s,
        x_dot,
        l_dot,
        s_dot,
    }
}

/// Kinetic and potential energy of the 13 bodies (J), potential relative to the origin of {A}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Energy {
    pub kinetic: f64,
    pub potential: f64,
}

impl Energy {
    pub fn total(&self) -> f64 {
        self.kinetic + self.potential
    }
}

/// Energy of each body from its own velocity: platform 1/2 m v^2 + 1/2 w.I_A w; cylinder (centre
/// a_i + c1 s_i) and piston (centre x_i - c2 s_i) translate and turn at the limb's rate s x s_dot.
pub fn mechanical_energy(sgp: &Sgp, pose: &Pose, twist: &Twist) -> Energy {
    let at = BodiesAt::new(sgp, pose);
    let (limbs, inertia_a, lb, transverse, g) =
        (&at.limbs, at.inertia_a, at.limb, at.transverse, at.g);
    let mut kinetic = 0.5 * sgp.platform_mass * twist.linear.norm_squared()
        + 0.5 * twist.angular.dot(&(inertia_a * twist.angular));
    let mut potential = -sgp.platform_mass * g.dot(&pose.position);
    for i in 0..6 {
        let m = limb_motion(limbs.length[i], limbs.unit[i], &limbs.arm[i], twist);
        let omega_limb = m.s.cross(&m.s_dot);
        let v1 = m.s_dot * lb.cylinder_com;
        let v2 = m.x_dot - m.s_dot * lb.piston_com;
        kinetic += 0.5 * lb.cylinder_mass * v1.norm_squared()
            + 0.5 * lb.piston_mass * v2.norm_squared()
            + 0.5 * transverse * omega_limb.norm_squared();
        let r1 = sgp.base_joints[i] + m.s * lb.cylinder_com;
        let r2 = limbs.joint[i] - m.s * lb.piston_com;
        potential -= lb.cylinder_mass * g.dot(&r1) + lb.piston_mass * g.dot(&r2);
    }
    Energy { kinetic, potential }
}

/// Newton-Euler inverse dynamics, body by body. For each limb: the moment balance of cylinder
/// plus piston about A_i gives the transverse force at B_i; the piston's balance along s_i gives
/// the axial force less tau_i. The platform's Newton-Euler equations then give J^T tau.
/// `external` is the wrench the platform exerts on its surroundings at O_B (F_e + F_d).
pub fn inverse_dynamics_newton_euler(
    sgp: &Sgp,
    pose: &Pose,
    twist: &Twist,
    accel: &Accel,
    external: &Vec6,
) -> Result<[f64; 6], DynamicsError> {
    let at = BodiesAt::new(sgp, pose);
    let (limbs, inertia_a, lb, transverse, g) =
        (&at.limbs, at.inertia_a, at.limb, at.transverse, at.g);
    let (w, w_dot, v_dot) = (twist.angular, accel.angular, accel.linear);
    // Platform: what the limbs and the surroundings must supply.
    let force = sgp.platform_mass * (v_dot - g);
    let moment = inertia_a * w_dot + w.cross(&(inertia_a * w));
    let mut rhs = Vec6::new(force.x, force.y, force.z, moment.x, moment.y, moment.z) + external;
    for i in 0..6 {
        let arm = limbs.arm[i];
        let m = limb_motion(limbs.length[i], limbs.unit[i], &arm, twist);
        let (l, s) = (m.l, m.s);
        let x_dd = v_dot + w_dot.cross(&arm) + w.cross(&w.cross(&arm));
        let l_dd = s.dot(&x_dd) + l * m.s_dot.norm_squared();
        let s_dd = (x_dd - s * l_dd - m.s_dot * (2.0 * m.l_dot)) / l;
        let alpha_limb = s.cross(&s_dd);
        let a1 = s_dd * lb.cylinder_com;
        let a2 = x_dd - s_dd * lb.piston_com;
        // Moment about A_i of the limb's inertia and weight: l s x f = h.
        let h = (s * lb.cylinder_com).cross(&(lb.cylinder_mass * (a1 - g)))
            + (s * (l - lb.piston_com)).cross(&(lb.piston_mass * (a2 - g)))
            + alpha_limb * transverse;
        let f_perp = -s.cross(&h) / l;
        let f_axial = lb.piston_mass * (a2 - g).dot(&s);
        // Force of the platform on the limb, without the actuator's share: f_i = f0_i - tau_i s_i.
        let f0 = f_perp + s * f_axial;
        let m0 = arm.cross(&f0);
        rhs += Vec6::new(f0.x, f0.y, f0.z, m0.x, m0.y, m0.z);
    }
    let tau = jacobian(limbs)
        .transpose()
        .lu()
        .solve(&rhs)
        .ok_or(DynamicsError::SingularJacobian)?;
    Ok(tau.into())
}
