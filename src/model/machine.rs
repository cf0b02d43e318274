//! The exoskeleton as one machine: three SGPs in series on four rings (hip, T11, T7, T4).
//!
//! MuJoCo's split, as for one SGP: [`Exoskeleton`] is the immutable model (three [`Sgp`]s, where
//! each is mounted, their rest poses, gravity in the hip frame {H}); [`MachineState`] is the
//! mutable state the caller owns (the relative pose and twist of each SGP, {B_k} in {A_k}).
//!
//! Ring k (k = 1, 2, 3) is one rigid body: the moving platform of SGP k (its mass and inertia are
//! SGP k's platform values) and the base of SGP k+1. The hip ring (ring 0) is fixed in {H}.
//! {A_k} is fixed to ring k-1 at `mounts[k-1]` (given in {H} for SGP1, in {B_(k-1)} otherwise).
//!
//! Generalised coordinates: the 18 relative poses; velocities: the 18 relative twists
//! nu_k = [v; omega] of {B_k} in {A_k}, expressed in {A_k} (the single SGP's twist). A limb's
//! length depends only on its SGP's relative pose, so l_dot_k = J_k nu_k with the single-SGP
//! Jacobian and the actuators' generalised force is blockdiag(J_k^T) tau (eq 1's right side).
//!
//! The equations of motion M(q) nu_dot + h(q, nu) = blockdiag(J_k^T) tau:
//! - [`inverse_dynamics`]: recursive Newton-Euler over the chain. Outward: the rings' absolute
//!   twists and accelerations in {H} (a moving base: the base's twist and acceleration enter the
//!   limbs and the ring above). Per limb: the S-P-S limb of eqs 8-17 with both joints moving,
//!   solved body by body (moment balance of cylinder plus piston about A_i, axial balance of the
//!   piston). Inward (T4, then T7, then T11): each ring's Newton-Euler equations, with the torso's
//!   wrench and the limbs of the SGP above pushing back on it, give that SGP's six forces.
//! - [`mass_matrix`]: the 18 x 18 M from each body's kinetic energy (the quadratic form of every
//!   limb in its two joint velocities), mapped through the chain's velocity map.
//! - [`forward_dynamics`]: nu_dot = M^-1 (blockdiag(J^T) (tau - tau_bias)), where tau_bias is the
//!   inverse dynamics at zero relative acceleration (Coriolis, gravity, torso), solved through the
//!   block-tridiagonal M_V and the triangular velocity map without forming M.
//!
//! The second, independent formulation (energy of all 39 bodies and Lagrange's equations) is in
//! `machine_bodies`; the tests hold this module against it and against the single-SGP closed form.
//! Nothing here allocates.

// Loops over the three SGPs index several arrays at once (state, chain, limbs, forces), as the
// equations do.
#![allow(clippy::needless_range_loop)]

use super::block_solve::BlockTridiagonalCholesky;
use super::dynamics::DynamicsError;
use super::kinematics::{Limbs, inverse_kinematics, jacobian};
use super::pose::{Accel, Mat6, Pose, Twist, Vec3, Vec6, all_finite, skew};
use super::sgp::{ModelError, Sgp};
use nalgebra::{SMatrix, SVector};

pub use super::machine_trajectory::{MachinePoint, MachineTrajectory};

/// 18 x 18 and 18-vectors of the machine's generalised coordinates (SGP1, SGP2, SGP3).
pub type Mat18 = SMatrix<f64, 18, 18>;
pub type Vec18 = SVector<f64, 18>;

/// Names of the four rings, hip first.
pub const RING_NAMES: [&str; 4] = ["hip", "T11", "T7", "T4"];

/// Names of the three driven rings (each SGP's upper ring, SGP1 first): the vertebrae their pads
/// carry.
pub const DRIVEN_RING_NAMES: [&str; 3] = [RING_NAMES[1], RING_NAMES[2], RING_NAMES[3]];

/// The immutable model of the exoskeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Exoskeleton {
    pub name: String,
    /// Gravity in {H} (m/s^2). Each SGP's own `gravity` (in its {A}) is not used by the machine:
    /// in a moving base frame gravity turns with the base.
    pub gravity: Vec3,
    /// SGP1 (hip -> T11), SGP2 (T11 -> T7), SGP3 (T7 -> T4).
    pub sgps: [Sgp; 3],
    /// {A_k} in the frame of the ring below: {H} for SGP1, {B_(k-1)} otherwise.
    pub mounts: [Pose; 3],
    /// Rest pose of {B_k} in {A_k}.
    pub rest: [Pose; 3],
}

/// The mutable state: each SGP's relative pose and twist ({B_k} in {A_k}, twist in {A_k}).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineState {
    pub pose: [Pose; 3],
    pub twist: [Twist; 3],
}

/// Relative accelerations nu_dot_k (time derivatives of the relative twists' {A_k} components).
pub type MachineAccel = [Accel; 3];

/// Absolute motion of one ring in {H}: pose, twist and acceleration at its origin O_B (its
/// centre of mass).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingMotion {
    pub pose: Pose,
    pub twist: Twist,
    pub accel: Accel,
}

/// The chain's kinematics: the four rings (hip first) and each SGP's base frame {A_k} in {H}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainMotion {
    pub rings: [RingMotion; 4],
    pub base: [Pose; 3],
}

impl Exoskeleton {
    /// Check the three SGPs, the mounts, the rest poses and gravity.
    pub fn validate(&self) -> Result<(), ModelError> {
        for s in &self.sgps {
            s.validate()?;
        }
        let bad = |what: String, why: &str| {
            Err(ModelError {
                what,
                why: why.into(),
            })
        };
        for k in 0..3 {
            if !self.mounts[k].is_finite() {
                return bad(format!("{} mount of SGP{}", self.name, k + 1), "non-finite");
            }
            if !self.rest[k].is_finite() {
                return bad(format!("{} rest of SGP{}", self.name, k + 1), "non-finite");
            }
        }
        if !self.gravity.iter().all(|g| g.is_finite()) {
            return bad(format!("{} gravity", self.name), "non-finite");
        }
        Ok(())
    }

    /// The machine at rest, still.
    pub fn rest_state(&self) -> MachineState {
        MachineState {
            pose: self.rest,
            twist: [Twist::default(); 3],
        }
    }

    /// Rest pose in {H} of the three moving rings (T11, T7, T4): where the coupled torso's pads
    /// are relaxed.
    pub fn moving_ring_rest(&self) -> [Pose; 3] {
        let p = self.ring_poses(&self.rest);
        [p[1], p[2], p[3]]
    }

    /// Pose in {H} of each ring (hip first) for the given relative poses: ring k = ring k-1 composed
    /// with mount k and SGP k's pose.
    pub fn ring_poses(&self, pose: &[Pose; 3]) -> [Pose; 4] {
        let mut out = [Pose::identity(); 4];
        for k in 0..3 {
            out[k + 1] = out[k].compose(&self.mounts[k]).compose(&pose[k]);
        }
        out
    }
}

/// Outward recursion: the absolute motion of every ring. With r = o_k - o_(k-1) and R = R_(A_k):
/// omega_k = omega_(k-1) + R omega_r, v_k = v_(k-1) + omega_(k-1) x r + R v_r,
/// alpha_k = alpha_(k-1) + omega_(k-1) x R omega_r + R omega_r_dot,
/// a_k = a_(k-1) + alpha_(k-1) x r + omega_(k-1) x (omega_(k-1) x r) + 2 omega_(k-1) x R v_r + R v_r_dot.
pub fn chain_motion(ex: &Exoskeleton, state: &MachineState, accel: &MachineAccel) -> ChainMotion {
    outward(ex, state, Some(accel))
}

/// [`chain_motion`]'s poses and twists alone, the accelerations left zero (what the torso's
/// pads take).
pub fn chain_velocities(ex: &Exoskeleton, state: &MachineState) -> ChainMotion {
    outward(ex, state, None)
}

/// One SGP's step of the outward recursion, from the motion of the ring below it: {A_k} in {H},
/// ring k+1's pose and twist, and what its acceleration needs besides nu_dot_k.
struct OutwardLink {
    frame_a: Pose,
    pose: Pose,
    twist: Twist,
    r: Vec3,
    w_rel: Vec3,
    v_rel: Vec3,
}

impl OutwardLink {
    #[inline(always)]
    fn new(ex: &Exoskeleton, state: &MachineState, k: usize, below: &RingMotion) -> Self {
        let frame_a = below.pose.compose(&ex.mounts[k]);
        let pose = frame_a.compose(&state.pose[k]);
        let rot = frame_a.rotation;
        let r = pose.position - below.pose.position;
        let (w0, v0) = (below.twist.angular, below.twist.linear);
        let w_rel = rot * state.twist[k].angular;
        let v_rel = rot * state.twist[k].linear;
        Self {
            frame_a,
            pose,
            twist: Twist::new(v0 + w0.cross(&r) + v_rel, w0 + w_rel),
            r,
            w_rel,
            v_rel,
        }
    }

    /// Ring k+1's acceleration with nu_dot_k = 0 (the rings below and the velocities); nu_dot_k
    /// adds R_(A_k) nu_dot_k to both parts.
    #[inline(always)]
    fn bias(&self, below: &RingMotion) -> Accel {
        let (w0, r) = (below.twist.angular, &self.r);
        let (al0, a0) = (below.accel.angular, below.accel.linear);
        Accel::new(
            a0 + al0.cross(r) + w0.cross(&w0.cross(r)) + w0.cross(&self.v_rel) * 2.0,
            al0 + w0.cross(&self.w_rel),
        )
    }
}

/// The outward recursion, with the accelerations where `accel` is given.
#[inline(always)]
fn outward(ex: &Exoskeleton, state: &MachineState, accel: Option<&MachineAccel>) -> ChainMotion {
    let still = RingMotion {
        pose: Pose::identity(),
        twist: Twist::default(),
        accel: Accel::default(),
    };
    let mut rings = [still; 4];
    let mut base = [Pose::identity(); 3];
    for k in 0..3 {
        let below = rings[k];
        let link = OutwardLink::new(ex, state, k, &below);
        let rot = link.frame_a.rotation;
        let acc = match accel {
            Some(accel) => {
                let b = link.bias(&below);
                Accel::new(
                    b.linear + rot * accel[k].linear,
                    b.angular + rot * accel[k].angular,
                )
            }
            None => Accel::default(),
        };
        base[k] = link.frame_a;
        rings[k + 1] = RingMotion {
            pose: link.pose,
            twist: link.twist,
            accel: acc,
        };
    }
    ChainMotion { rings, base }
}

/// The outward recursion inverted for the accelerations: the relative accelerations that give
/// the three moving rings (T11, T7, T4) the absolute accelerations `rings` (in {H}, at their
/// origins) at `state`. Ring k's acceleration is affine in SGP k's: what the rings below and
/// the velocities give, plus R_(A_k) nu_dot_k on both parts, so nu_dot_k = R^T (alpha_k - that),
/// outward one SGP at a time (what a task-space impedance of the rings asks of the chain).
pub fn relative_accels(ex: &Exoskeleton, state: &MachineState, rings: &[Accel; 3]) -> MachineAccel {
    let mut out = [Accel::default(); 3];
    let mut below = RingMotion {
        pose: Pose::identity(),
        twist: Twist::default(),
        accel: Accel::default(),
    };
    for k in 0..3 {
        let link = OutwardLink::new(ex, state, k, &below);
        let b = link.bias(&below);
        let inv = link.frame_a.rotation.inverse();
        out[k] = Accel::new(
            inv * (rings[k].linear - b.linear),
            inv * (rings[k].angular - b.angular),
        );
        below = RingMotion {
            pose: link.pose,
            twist: link.twist,
            accel: rings[k],
        };
    }
    out
}

/// Velocity and acceleration of a point fixed to a ring, at arm r from its origin, in {H}.
#[inline]
fn point_motion(m: &RingMotion, r: &Vec3) -> (Vec3, Vec3) {
    let (w, al) = (m.twist.angular, m.accel.angular);
    (
        m.twist.linear + w.cross(r),
        m.accel.linear + al.cross(r) + w.cross(&w.cross(r)),
    )
}

/// One limb solved body by body with both joints moving (eqs 8-17 generalised to a moving
/// base). Everything in {H}.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct LimbForces {
    /// s_i, unit from A_i to B_i, and the limb's length l_i.
    s: Vec3,
    l: f64,
    /// B_i - o_k (arm on the upper ring) and A_i - o_(k-1) (arm on the lower ring).
    arm_b: Vec3,
    arm_a: Vec3,
    /// Force of the upper ring on the piston at B_i, less the actuator's share: f_B = f0_B - tau s.
    f0_b: Vec3,
    /// Force of the lower ring on the cylinder at A_i, less the actuator's share: f_A = f0_A + tau s.
    f0_a: Vec3,
}

#[allow(clippy::too_many_arguments)]
fn limb_forces(
    sgp: &Sgp,
    g: &Vec3,
    a: &Vec3,
    a_d: &Vec3,
    a_dd: &Vec3,
    x: &Vec3,
    x_d: &Vec3,
    x_dd: &Vec3,
) -> Result<(Vec3, f64, Vec3, Vec3), f64> {
    let lb = &sgp.limb;
    let (it1, it2) = sgp.body_transverse_inertia();
    let d = x - a;
    let l = d.norm();
    if !(l.is_finite() && l > 1e-9) {
        return Err(l);
    }
    let inv_l = 1.0 / l;
    let s = d * inv_l;
    let (u, w) = (x_d - a_d, x_dd - a_dd);
    let l_d = s.dot(&u);
    let s_d = (u - s * l_d) * inv_l;
    let l_dd = s.dot(&w) + l * s_d.norm_squared();
    let s_dd = (w - s * l_dd - s_d * (2.0 * l_d)) * inv_l;
    let alpha_limb = s.cross(&s_dd);
    let a1 = a_dd + s_dd * lb.cylinder_com;
    let a2 = x_dd - s_dd * lb.piston_com;
    // Moment about A_i of the limb's inertia and weight: l s x f_B = h.
    let h = (s * lb.cylinder_com).cross(&(lb.cylinder_mass * (a1 - g)))
        + (s * (l - lb.piston_com)).cross(&(lb.piston_mass * (a2 - g)))
        + alpha_limb * (it1 + it2);
    let f_perp = -s.cross(&h) * inv_l;
    // Piston along s: f_B . s + tau = m2 (a2 - g) . s.
    let f0_b = f_perp + s * (lb.piston_mass * (a2 - g).dot(&s));
    // Whole limb: f_A + f_B = m1 (a1 - g) + m2 (a2 - g).
    let f0_a = lb.cylinder_mass * (a1 - g) + lb.piston_mass * (a2 - g) - f0_b;
    Ok((s, l, f0_b, f0_a))
}

#[inline]
fn wrench(f: &Vec3, arm: &Vec3) -> Vec6 {
    let m = arm.cross(f);
    Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z)
}

/// Result of the machine's inverse dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineInverseDynamics {
    /// tau of SGP1, SGP2, SGP3 (N, positive extending).
    pub tau: [[f64; 6]; 3],
    /// Each SGP's limbs in its own {A_k} (the single-SGP quantities).
    pub limbs: [Limbs; 3],
    /// The wrench SGP k+1's limbs exert on ring k (at O_Bk, in {H}); zero for ring T4.
    pub load_from_above: [Vec6; 3],
    pub chain: ChainMotion,
}

/// Inverse dynamics of the machine: the 18 forces that give the three relative motions while
/// ring k exerts `torso[k]` on the torso (at O_Bk, in {H}).
pub fn inverse_dynamics(
    ex: &Exoskeleton,
    state: &MachineState,
    accel: &MachineAccel,
    torso: &[Vec6; 3],
) -> Result<MachineInverseDynamics, DynamicsError> {
    motion_pass(ex, state, accel)?.inverse_dynamics(ex, torso)
}

/// The part of the machine's inverse dynamics that depends on the motion alone: the chain,
/// every limb solved body by body, each SGP's limbs and its J^T factorised. Made once for a
/// state and acceleration, it gives the forces for any torso wrench
/// ([`MotionPass::inverse_dynamics`]), as a hold does sample after sample while the torso's
/// levels settle under still rings.
#[derive(Clone, Debug)]
pub struct MotionPass {
    chain: ChainMotion,
    limbs: [[LimbForces; 6]; 3],
    /// Each SGP's J^T (columns [s_i; arm_b x s_i], in {H}), factorised.
    jt: [nalgebra::LU<f64, nalgebra::U6, nalgebra::U6>; 3],
    kinematics: [Limbs; 3],
}

/// The motion's part of [`inverse_dynamics`] at a state and acceleration.
pub fn motion_pass(
    ex: &Exoskeleton,
    state: &MachineState,
    accel: &MachineAccel,
) -> Result<MotionPass, DynamicsError> {
    check_motion(state, accel)?;
    let mut pass = MotionPass {
        chain: chain_motion(ex, state, accel),
        limbs: [[LimbForces::default(); 6]; 3],
        jt: std::array::from_fn(|_| Mat6::identity().lu()),
        kinematics: std::array::from_fn(|k| inverse_kinematics(&ex.sgps[k], &state.pose[k])),
    };
    pass.limbs_and_jt(ex)?;
    Ok(pass)
}

impl MotionPass {
    /// This pass made again, in place, for another state and acceleration: what
    /// [`motion_pass`] gives, without moving a new pass (a few kB) into the caller's. On an
    /// error the pass is left part made and must not be used.
    pub fn remake(
        &mut self,
        ex: &Exoskeleton,
        state: &MachineState,
        accel: &MachineAccel,
    ) -> Result<(), DynamicsError> {
        check_motion(state, accel)?;
        self.chain = chain_motion(ex, state, accel);
        for k in 0..3 {
            self.kinematics[k] = inverse_kinematics(&ex.sgps[k], &state.pose[k]);
        }
        self.limbs_and_jt(ex)
    }

    /// The limbs along the pass's chain and each SGP's J^T factorised.
    fn limbs_and_jt(&mut self, ex: &Exoskeleton) -> Result<(), DynamicsError> {
        limb_pass(ex, &self.chain, &mut self.limbs)?;
        for k in 0..3 {
            let mut jt = Mat6::zeros();
            for (i, lf) in self.limbs[k].iter().enumerate() {
                jt.set_column(i, &wrench(&lf.s, &lf.arm_b));
            }
            self.jt[k] = jt.lu();
        }
        Ok(())
    }
}

impl MotionPass {
    /// The 18 forces of this motion while ring k exerts `torso[k]` on the torso: the inward
    /// recursion, ring T4, then T7, then T11, each ring's Newton-Euler equations solved for
    /// what its SGP's limbs supply.
    pub fn inverse_dynamics(
        &self,
        ex: &Exoskeleton,
        torso: &[Vec6; 3],
    ) -> Result<MachineInverseDynamics, DynamicsError> {
        let (tau, load_from_above) = self.forces(ex, torso)?;
        Ok(MachineInverseDynamics {
            tau,
            limbs: self.kinematics,
            load_from_above,
            chain: self.chain,
        })
    }

    /// Each SGP's limbs at this motion's poses.
    pub fn limbs(&self) -> &[Limbs; 3] {
        &self.kinematics
    }

    /// [`MotionPass::inverse_dynamics`]'s forces alone: tau of the three SGPs and the load from
    /// above on each ring.
    #[allow(clippy::type_complexity)]
    pub fn forces(
        &self,
        ex: &Exoskeleton,
        torso: &[Vec6; 3],
    ) -> Result<([[f64; 6]; 3], [Vec6; 3]), DynamicsError> {
        check_torso(torso)?;
        let mut tau = [[0.0; 6]; 3];
        let mut load_from_above = [Vec6::zeros(); 3];
        for k in (0..3).rev() {
            let above = if k < 2 { tau[k + 1] } else { [0.0; 6] };
            let (rhs, load) = ring_demand(ex, &self.chain, &self.limbs, torso, k, &above);
            load_from_above[k] = load;
            let t = self.jt[k]
                .solve(&rhs)
                .ok_or(DynamicsError::SingularJacobian)?;
            if !t.iter().all(|x| x.is_finite()) {
                return Err(DynamicsError::NonFinite {
                    what: "actuator force",
                });
            }
            tau[k] = t.into();
        }
        Ok((tau, load_from_above))
    }
}

fn check_torso(torso: &[Vec6; 3]) -> Result<(), DynamicsError> {
    if torso.iter().all(|w| all_finite(w.as_slice())) {
        Ok(())
    } else {
        Err(DynamicsError::NonFinite {
            what: "torso wrench",
        })
    }
}

/// The state and acceleration are finite (what every pass over the chain checks first).
fn check_motion(state: &MachineState, accel: &MachineAccel) -> Result<(), DynamicsError> {
    for k in 0..3 {
        if !state.pose[k].is_finite() {
            return Err(DynamicsError::NonFinite { what: "pose" });
        }
        if !state.twist[k].is_finite() {
            return Err(DynamicsError::NonFinite { what: "twist" });
        }
        if !accel[k].is_finite() {
            return Err(DynamicsError::NonFinite {
                what: "acceleration",
            });
        }
    }
    Ok(())
}

/// Every limb solved body by body along the chain's motion, into `limbs` (the caller's, so the
/// pass is not copied out).
fn limb_pass(
    ex: &Exoskeleton,
    chain: &ChainMotion,
    limbs: &mut [[LimbForces; 6]; 3],
) -> Result<(), DynamicsError> {
    let g = ex.gravity;
    for k in 0..3 {
        let sgp = &ex.sgps[k];
        let (lower, upper) = (&chain.rings[k], &chain.rings[k + 1]);
        // The two frames' rotations as matrices, once for the six limbs.
        let (base_rot, upper_rot) = (
            chain.base[k].rotation_matrix(),
            upper.pose.rotation_matrix(),
        );
        for (i, (aj, bj)) in sgp.base_joints.iter().zip(&sgp.platform_joints).enumerate() {
            let a = chain.base[k].position + base_rot * aj;
            let x = upper.pose.position + upper_rot * bj;
            let arm_a = a - lower.pose.position;
            let arm_b = x - upper.pose.position;
            let (a_d, a_dd) = point_motion(lower, &arm_a);
            let (x_d, x_dd) = point_motion(upper, &arm_b);
            let (s, l, f0_b, f0_a) = limb_forces(sgp, &g, &a, &a_d, &a_dd, &x, &x_d, &x_dd)
                .map_err(|length| DynamicsError::DegenerateLimb { limb: i, length })?;
            limbs[k][i] = LimbForces {
                s,
                l,
                arm_b,
                arm_a,
                f0_b,
                f0_a,
            };
        }
    }
    Ok(())
}

/// Ring k's Newton-Euler equations solved for what SGP k's limbs must supply:
/// sum_i tau_i [s_i; arm_b x s_i] = rhs, with the limbs of SGP k+1 (forces `above`) pushing on
/// the ring at their A_j with -f_A = -(f0_A + tau s) (that push is also returned, the load from
/// above).
fn ring_demand(
    ex: &Exoskeleton,
    chain: &ChainMotion,
    limbs: &[[LimbForces; 6]; 3],
    torso: &[Vec6; 3],
    k: usize,
    above: &[f64; 6],
) -> (Vec6, Vec6) {
    let g = ex.gravity;
    let sgp = &ex.sgps[k];
    let ring = &chain.rings[k + 1];
    let r = ring.pose.rotation_matrix();
    let inertia = r * sgp.platform_inertia * r.transpose();
    let (w, al) = (ring.twist.angular, ring.accel.angular);
    let f = sgp.platform_mass * (ring.accel.linear - g);
    let m = inertia * al + w.cross(&(inertia * w));
    let mut rhs = Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z) + torso[k];
    let mut load = Vec6::zeros();
    if k < 2 {
        for (j, lf) in limbs[k + 1].iter().enumerate() {
            load -= wrench(&(lf.f0_a + lf.s * above[j]), &lf.arm_a);
        }
        rhs -= load;
    }
    for lf in &limbs[k] {
        rhs += wrench(&lf.f0_b, &lf.arm_b);
    }
    (rhs, load)
}

/// The actuators' generalised force blockdiag(J_k^T) tau in the 18 relative-twist coordinates.
pub fn generalised_force(limbs: &[Limbs; 3], tau: &[[f64; 6]; 3]) -> Vec18 {
    let mut q = Vec18::zeros();
    for k in 0..3 {
        let f = jacobian(&limbs[k]).transpose() * Vec6::from(tau[k]);
        q.fixed_rows_mut::<6>(6 * k).copy_from(&f);
    }
    q
}

/// Phi: the absolute ring twists V = [V_1; V_2; V_3] (at O_Bk, in {H}) from the relative twists,
/// V = Phi nu; block (k, j) = [R, -(o_k - o_j)x R; 0, R] with R = R_(A_j), for j <= k.
pub fn velocity_map(chain: &ChainMotion) -> Mat18 {
    let mut phi = Mat18::zeros();
    for j in 0..3 {
        let rot = chain.base[j].rotation_matrix();
        let o_j = chain.rings[j + 1].pose.position;
        for k in j..3 {
            let d = chain.rings[k + 1].pose.position - o_j;
            let (r0, c0) = (6 * k, 6 * j);
            phi.fixed_view_mut::<3, 3>(r0, c0).copy_from(&rot);
            phi.fixed_view_mut::<3, 3>(r0, c0 + 3)
                .copy_from(&(-skew(&d) * rot));
            phi.fixed_view_mut::<3, 3>(r0 + 3, c0 + 3).copy_from(&rot);
        }
    }
    phi
}

/// The 18 x 18 mass matrix in the relative twists: M = Phi^T M_V Phi, where M_V (in the absolute
/// ring twists) sums each ring's spatial inertia and each limb's kinetic energy. A limb's energy
/// in its joint velocities z = (a_dot, x_dot), with P = I - s s^T, beta1 = c1 / l, beta2 = c2 / l:
/// v1 = (I - beta1 P) a_dot + beta1 P x_dot, v2 = beta2 P a_dot + (I - beta2 P) x_dot,
/// |omega_limb|^2 = |P (x_dot - a_dot)|^2 / l^2; every block is alpha I + mu P (eq 12 is the
/// x_dot x_dot block).
pub fn mass_matrix(ex: &Exoskeleton, chain: &ChainMotion) -> Mat18 {
    let phi = velocity_map(chain);
    phi.transpose() * absolute_mass_matrix(ex, chain) * phi
}

/// M_V: the machine's kinetic energy as a quadratic form in the absolute ring twists (block
/// tridiagonal: ring k's own inertia and the limbs that join it to its neighbours).
pub fn absolute_mass_matrix(ex: &Exoskeleton, chain: &ChainMotion) -> Mat18 {
    let mut limbs = [[LimbForces::default(); 6]; 3];
    for k in 0..3 {
        let sgp = &ex.sgps[k];
        for (i, (aj, bj)) in sgp.base_joints.iter().zip(&sgp.platform_joints).enumerate() {
            let a = chain.base[k].transform_point(aj);
            let x = chain.rings[k + 1].pose.transform_point(bj);
            let d = x - a;
            let l = d.norm();
            limbs[k][i] = LimbForces {
                s: d / l,
                l,
                arm_a: a - chain.rings[k].pose.position,
                arm_b: x - chain.rings[k + 1].pose.position,
                ..Default::default()
            };
        }
    }
    absolute_mass_of(ex, chain, &limbs)
}

/// M_V from the limbs' geometry (each limb's s, l and arms on its two rings).
fn absolute_mass_of(ex: &Exoskeleton, chain: &ChainMotion, limbs: &[[LimbForces; 6]; 3]) -> Mat18 {
    let (diag, off) = absolute_mass_blocks(ex, chain, limbs);
    let mut mv = Mat18::zeros();
    for k in 0..3 {
        mv.fixed_view_mut::<6, 6>(6 * k, 6 * k).copy_from(&diag[k]);
        if k > 0 {
            mv.fixed_view_mut::<6, 6>(6 * (k - 1), 6 * k)
                .copy_from(&off[k]);
            mv.fixed_view_mut::<6, 6>(6 * k, 6 * (k - 1))
                .copy_from(&off[k].transpose());
        }
    }
    mv
}

/// M_V's blocks: `diag[k]` (ring k+1 with itself) and `off[k]` (ring k with ring k+1, the
/// block above the diagonal; `off[0]` is unused).
fn absolute_mass_blocks(
    ex: &Exoskeleton,
    chain: &ChainMotion,
    limbs: &[[LimbForces; 6]; 3],
) -> ([Mat6; 3], [Mat6; 3]) {
    // The limbs' -mu w_a w_b^T terms go straight into the blocks (the diagonal blocks' lower
    // triangles only: they are symmetric); the terms linear in c are summed and added once.
    let mut diag = [Mat6::zeros(); 3];
    let mut off = [Mat6::zeros(); 3];
    let mut diag_c: [CSum; 3] = Default::default();
    let mut off_c: [CSum; 3] = Default::default();
    for k in 0..3 {
        let sgp = &ex.sgps[k];
        let lb = &sgp.limb;
        let (it1, it2) = sgp.body_transverse_inertia();
        let (m1, m2) = (lb.cylinder_mass, lb.piston_mass);
        for lf in &limbs[k] {
            let (s, l, arm_a, arm_b) = (lf.s, lf.l, lf.arm_a, lf.arm_b);
            let inv_l = 1.0 / l;
            let (b1, b2) = (lb.cylinder_com * inv_l, lb.piston_com * inv_l);
            let rot = (it1 + it2) * inv_l * inv_l;
            let wb = wrench(&s, &arm_b);
            // Each block is alpha I + mu P = (alpha + mu) I - mu s s^T (P = I - s s^T).
            let mu_bb = m1 * b1 * b1 + m2 * (b2 * b2 - 2.0 * b2) + rot;
            diag_c[k].add(m2 + mu_bb, &arm_b, &arm_b);
            sub_outer_lower(&mut diag[k], mu_bb, &wb);
            if k > 0 {
                let wa = wrench(&s, &arm_a);
                let mu_aa = m1 * (b1 * b1 - 2.0 * b1) + m2 * b2 * b2 + rot;
                diag_c[k - 1].add(m1 + mu_aa, &arm_a, &arm_a);
                sub_outer_lower(&mut diag[k - 1], mu_aa, &wa);
                let mu_ab = m1 * (b1 - b1 * b1) + m2 * (b2 - b2 * b2) - rot;
                off_c[k].add(mu_ab, &arm_a, &arm_b);
                let mwa = wa * mu_ab;
                for j in 0..6 {
                    for i in 0..6 {
                        off[k][(i, j)] -= mwa[i] * wb[j];
                    }
                }
            }
        }
    }
    for k in 0..3 {
        let sgp = &ex.sgps[k];
        let d = &mut diag[k];
        d.fill_upper_triangle_with_lower_triangle();
        diag_c[k].add_to(d);
        // Ring k+1's own spatial inertia at its centre of mass.
        let r = chain.rings[k + 1].pose.rotation_matrix();
        let inertia = r * sgp.platform_inertia * r.transpose();
        for i in 0..3 {
            d[(i, i)] += sgp.platform_mass;
            for j in 0..3 {
                d[(i + 3, j + 3)] += inertia[(i, j)];
            }
        }
        if k > 0 {
            off_c[k].add_to(&mut off[k]);
        }
    }
    (diag, off)
}

/// -mu w w^T added to the lower triangle of `m`.
#[inline(always)]
fn sub_outer_lower(m: &mut Mat6, mu: f64, w: &Vec6) {
    let mw = w * mu;
    for j in 0..6 {
        for i in j..6 {
            m[(i, j)] -= mw[i] * w[j];
        }
    }
}

/// The limbs' terms of one 6 x 6 block of M_V that are linear in c, summed limb by limb: each
/// limb's block is c G_a^T G_b - mu w_a w_b^T with G = [I, -(r)x], and
/// c G_a^T G_b = c [I, -(r_b)x; (r_a)x, (r_a . r_b) I - r_b r_a^T], where w = G^T s = [s; r x s].
/// The skew matrices of sums are the sums of the skew matrices, so the block is formed once.
#[derive(Default)]
struct CSum {
    c: f64,
    c_ra: Vec3,
    c_rb: Vec3,
    c_dot: f64,
    /// -sum c r_b r_a^T.
    c_outer: nalgebra::Matrix3<f64>,
}

impl CSum {
    #[inline(always)]
    fn add(&mut self, c: f64, ra: &Vec3, rb: &Vec3) {
        self.c += c;
        self.c_ra += ra * c;
        self.c_rb += rb * c;
        self.c_dot += c * ra.dot(rb);
        // Written out: nalgebra's ger goes column by column through a general axpy, several
        // times slower at this size.
        let crb = rb * c;
        for j in 0..3 {
            for i in 0..3 {
                self.c_outer[(i, j)] -= crb[i] * ra[j];
            }
        }
    }

    /// The summed terms added to the block `b`.
    #[inline(always)]
    fn add_to(&self, b: &mut Mat6) {
        let (xa, xb) = (skew(&self.c_ra), skew(&self.c_rb));
        for i in 0..3 {
            b[(i, i)] += self.c;
            b[(i + 3, i + 3)] += self.c_dot;
            for j in 0..3 {
                b[(i, j + 3)] -= xb[(i, j)];
                b[(i + 3, j)] += xa[(i, j)];
                b[(i + 3, j + 3)] += self.c_outer[(i, j)];
            }
        }
    }
}

/// Phi_kj nu: SGP j's relative twist nu (in {A_j}) as the twist it gives ring k at o_k in {H}.
#[inline]
fn phi_apply(chain: &ChainMotion, k: usize, j: usize, nu: &Vec6) -> Vec6 {
    let rot = chain.base[j].rotation;
    let d = chain.rings[k + 1].pose.position - chain.rings[j + 1].pose.position;
    let w = rot * Vec3::new(nu[3], nu[4], nu[5]);
    let v = rot * Vec3::new(nu[0], nu[1], nu[2]) + w.cross(&d);
    Vec6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// nu_dot = Phi^-1 y by forward substitution (Phi is block lower triangular, rotations on its
/// diagonal): y = Phi nu_dot, the rings' absolute accelerations less the velocity terms.
fn relative_from_absolute(chain: &ChainMotion, y: &[Vec6; 3]) -> [Vec6; 3] {
    let mut nu = [Vec6::zeros(); 3];
    for k in 0..3 {
        let mut rhs = y[k];
        for j in 0..k {
            rhs -= phi_apply(chain, k, j, &nu[j]);
        }
        let rt = chain.base[k].rotation.inverse();
        let v = rt * Vec3::new(rhs[0], rhs[1], rhs[2]);
        let w = rt * Vec3::new(rhs[3], rhs[4], rhs[5]);
        nu[k] = Vec6::new(v.x, v.y, v.z, w.x, w.y, w.z);
    }
    nu
}

/// Forward dynamics: the relative accelerations for actuator forces `tau` while the rings exert
/// `torso` on the torso (a wrench that depends on the state only, not on the accelerations).
pub fn forward_dynamics(
    ex: &Exoskeleton,
    state: &MachineState,
    tau: &[[f64; 6]; 3],
    torso: &[Vec6; 3],
) -> Result<MachineAccel, DynamicsError> {
    forward_dynamics_on(ex, state, None, tau, torso, &mut None)
}

/// [`forward_dynamics`] with the chain's motion at this state already known
/// (`chain_motion(ex, state, &[Accel::default(); 3])`, as the integrator has it for the torso).
pub fn forward_dynamics_with_chain(
    ex: &Exoskeleton,
    state: &MachineState,
    chain: &ChainMotion,
    tau: &[[f64; 6]; 3],
    torso: &[Vec6; 3],
) -> Result<MachineAccel, DynamicsError> {
    forward_dynamics_on(ex, state, Some(chain), tau, torso, &mut None)
}

/// [`forward_dynamics_with_chain`] solving with `mass`, M_V's factor, where it holds one (made at
/// another configuration: the integrator's choice, [`super::machine_integrator::MassMatrixUpdate`]),
/// else with M_V's factor at this state, left in `mass` for the next call.
pub fn forward_dynamics_with_mass(
    ex: &Exoskeleton,
    state: &MachineState,
    chain: &ChainMotion,
    tau: &[[f64; 6]; 3],
    torso: &[Vec6; 3],
    mass: &mut Option<BlockTridiagonalCholesky<3>>,
) -> Result<MachineAccel, DynamicsError> {
    forward_dynamics_on(ex, state, Some(chain), tau, torso, mass)
}

fn forward_dynamics_on(
    ex: &Exoskeleton,
    state: &MachineState,
    chain: Option<&ChainMotion>,
    tau: &[[f64; 6]; 3],
    torso: &[Vec6; 3],
    mass: &mut Option<BlockTridiagonalCholesky<3>>,
) -> Result<MachineAccel, DynamicsError> {
    if !all_finite(tau.as_flattened()) {
        return Err(DynamicsError::NonFinite {
            what: "actuator force",
        });
    }
    // M nu_dot + h = blockdiag(J^T) tau, M = Phi^T M_V Phi: M_V (Phi nu_dot) = q_V, where q_V,k
    // is what ring k's Newton-Euler equations leave over at zero relative acceleration with these
    // forces applied (the actuators' wrenches on the ring less its demand: inertia, gravity, the
    // torso, the limbs' own dynamics). No 6 x 6 solve: the forces are given.
    let zero = [Accel::default(); 3];
    check_torso(torso)?;
    check_motion(state, &zero)?;
    let own;
    let chain = match chain {
        Some(c) => c,
        None => {
            own = chain_motion(ex, state, &zero);
            &own
        }
    };
    let mut limbs = [[LimbForces::default(); 6]; 3];
    limb_pass(ex, chain, &mut limbs)?;
    let q: [Vec6; 3] = std::array::from_fn(|k| {
        let above = if k < 2 { tau[k + 1] } else { [0.0; 6] };
        // The demand is what SGP k's limbs would have to supply to balance the ring (the SGP
        // above pushing with its forces `above`); the residual accelerates it.
        let (demand, _) = ring_demand(ex, chain, &limbs, torso, k, &above);
        let mut applied = Vec6::zeros();
        for (i, lf) in limbs[k].iter().enumerate() {
            applied += wrench(&(lf.s * tau[k][i]), &lf.arm_b);
        }
        applied - demand
    });
    let factor = match mass {
        Some(f) => f,
        None => {
            let (diag, off) = absolute_mass_blocks(ex, chain, &limbs);
            mass.insert(
                BlockTridiagonalCholesky::<3>::new(&diag, &off)
                    .ok_or(DynamicsError::MassNotPositiveDefinite)?,
            )
        }
    };
    let y = factor.solve(&q);
    let acc = relative_from_absolute(chain, &y);
    if !acc.iter().all(|a| all_finite(a.as_slice())) {
        return Err(DynamicsError::NonFinite {
            what: "acceleration",
        });
    }
    Ok(acc.map(|a| Accel::from_vector(&a)))
}
