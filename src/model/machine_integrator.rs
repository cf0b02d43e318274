//! Fixed-step RK4 of the whole machine (three SGPs' relative poses and twists) together with the
//! coupled torso's levels. Each relative orientation is a unit quaternion, q_dot = 1/2 [0; omega] q
//! with omega in {A_k}, renormalised after the step. No heap allocation.

use super::block_solve::BlockTridiagonalCholesky;
use super::coupled_torso::{CoupledTorso, PadMotion, TorsoState};
use super::dynamics::DynamicsError;
use super::machine::{
    Exoskeleton, MachineAccel, MachineState, RingMotion, chain_motion, chain_velocities,
    forward_dynamics_with_mass,
};
use super::machine_trajectory::{MachinePoint, MachineTrajectory};
use super::pose::{Accel, Pose, Twist, Vec3, Vec6, all_finite};
use nalgebra::{Quaternion, UnitQuaternion};

/// Everything that is integrated: the machine and (when there is one) the torso.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineSimState {
    pub machine: MachineState,
    pub torso: TorsoState,
}

/// The wrench each ring exerts on the torso at a state (zero without a torso), and the levels'
/// accelerations and dissipation.
pub fn torso_wrenches(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    s: &MachineSimState,
) -> ([Vec6; 3], [Vec6; 3], f64) {
    let chain = chain_motion(ex, &s.machine, &[Accel::default(); 3]);
    torso_terms(torso, &chain, s)
}

/// [`torso_wrenches`] for the chain's motion at the state, already known.
fn torso_terms(
    torso: Option<&CoupledTorso>,
    chain: &super::machine::ChainMotion,
    s: &MachineSimState,
) -> ([Vec6; 3], [Vec6; 3], f64) {
    let Some(t) = torso else {
        return ([Vec6::zeros(); 3], [Vec6::zeros(); 3], 0.0);
    };
    let f = t.forces(&[chain.rings[1], chain.rings[2], chain.rings[3]], &s.torso);
    (f.on_torso, f.u_dd, f.dissipation)
}

#[derive(Clone, Copy)]
struct Derivative {
    v: [Vec3; 3],
    q_dot: [Quaternion<f64>; 3],
    accel: MachineAccel,
    u_d: [Vec6; 3],
    u_dd: [Vec6; 3],
}

/// The state's rates; the forward dynamics solves with `mass` where it holds M_V's factor, else
/// leaves the factor at this state there.
fn derivative(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    s: &MachineSimState,
    tau: &[[f64; 6]; 3],
    mass: &mut Option<BlockTridiagonalCholesky<3>>,
) -> Result<Derivative, DynamicsError> {
    let chain = chain_motion(ex, &s.machine, &[Accel::default(); 3]);
    let (on_torso, u_dd) = match torso {
        Some(t) => t.wrench_and_accel(&[chain.rings[1], chain.rings[2], chain.rings[3]], &s.torso),
        None => ([Vec6::zeros(); 3], [Vec6::zeros(); 3]),
    };
    derivative_at(
        ex,
        s,
        &StageStart {
            chain,
            on_torso,
            u_dd,
        },
        tau,
        mass,
    )
}

/// What a stage's rates take besides the forces: the chain's motion at the stage's state (zero
/// relative acceleration), the wrench each ring exerts on the torso there and the levels'
/// accelerations (zero without a torso).
#[derive(Clone, Copy, Debug)]
pub struct StageStart {
    pub chain: super::machine::ChainMotion,
    pub on_torso: [Vec6; 3],
    pub u_dd: [Vec6; 3],
}

/// [`derivative`] from the stage's chain and torso terms, already made.
fn derivative_at(
    ex: &Exoskeleton,
    s: &MachineSimState,
    start: &StageStart,
    tau: &[[f64; 6]; 3],
    mass: &mut Option<BlockTridiagonalCholesky<3>>,
) -> Result<Derivative, DynamicsError> {
    let StageStart {
        chain,
        on_torso,
        u_dd,
    } = start;
    let (on_torso, u_dd) = (*on_torso, *u_dd);
    let accel = forward_dynamics_with_mass(ex, &s.machine, chain, tau, &on_torso, mass)?;
    let m = &s.machine;
    Ok(Derivative {
        v: std::array::from_fn(|k| m.twist[k].linear),
        q_dot: std::array::from_fn(|k| {
            let w = m.twist[k].angular;
            Quaternion::new(0.0, w.x, w.y, w.z) * m.pose[k].rotation.into_inner() * 0.5
        }),
        accel,
        u_d: s.torso.u_dot,
        u_dd,
    })
}

fn advance(s: &MachineSimState, d: &Derivative, h: f64) -> MachineSimState {
    let mut out = *s;
    for k in 0..3 {
        let p = &s.machine.pose[k];
        out.machine.pose[k] = Pose {
            position: p.position + d.v[k] * h,
            rotation: UnitQuaternion::new_normalize(p.rotation.into_inner() + d.q_dot[k] * h),
        };
        let t = &s.machine.twist[k];
        out.machine.twist[k] = Twist::new(
            t.linear + d.accel[k].linear * h,
            t.angular + d.accel[k].angular * h,
        );
        out.torso.u[k] = s.torso.u[k] + d.u_d[k] * h;
        out.torso.u_dot[k] = s.torso.u_dot[k] + d.u_dd[k] * h;
    }
    out
}

fn combine(k1: &Derivative, k2: &Derivative, k3: &Derivative, k4: &Derivative) -> Derivative {
    let w = |a: f64, b: f64, c: f64, d: f64| (a + 2.0 * (b + c) + d) / 6.0;
    let mut out = *k1;
    for k in 0..3 {
        out.v[k] = (k1.v[k] + (k2.v[k] + k3.v[k]) * 2.0 + k4.v[k]) / 6.0;
        out.q_dot[k] = (k1.q_dot[k] + (k2.q_dot[k] + k3.q_dot[k]) * 2.0 + k4.q_dot[k]) / 6.0;
        let a = |f: fn(&Accel) -> Vec3| {
            Vec3::from_fn(|i, _| {
                w(
                    f(&k1.accel[k])[i],
                    f(&k2.accel[k])[i],
                    f(&k3.accel[k])[i],
                    f(&k4.accel[k])[i],
                )
            })
        };
        out.accel[k] = Accel::new(a(|x| x.linear), a(|x| x.angular));
        out.u_d[k] = (k1.u_d[k] + (k2.u_d[k] + k3.u_d[k]) * 2.0 + k4.u_d[k]) / 6.0;
        out.u_dd[k] = (k1.u_dd[k] + (k2.u_dd[k] + k3.u_dd[k]) * 2.0 + k4.u_dd[k]) / 6.0;
    }
    out
}

/// Where the machine's RK4 makes the mass matrix M_V and its factor (docs/model.md, "Choice: the
/// mass matrix in a step").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum MassMatrixUpdate {
    /// At each of the four stages' configurations: classical RK4, fourth order throughout.
    #[default]
    EveryStage,
    /// Once, at the step's start, for all four stages (the forces, the torso and the chain's
    /// kinematics still at each stage): stages 2 to 4 skip M_V's blocks and factor, about a
    /// fifth of a closed-loop tick at 1 kHz. The mass matrix is then held over the step: the
    /// step differs from classical RK4's by O(h^2), a first-order error over a run (the
    /// configuration moves micrometres in a 1 ms step).
    OncePerStep,
}

/// One classical RK4 step of length `dt` with the 18 forces held over the step.
pub fn rk4_step(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    s: &MachineSimState,
    tau: &[[f64; 6]; 3],
    dt: f64,
) -> Result<MachineSimState, DynamicsError> {
    rk4_step_with(ex, torso, s, tau, dt, MassMatrixUpdate::EveryStage)
}

/// [`rk4_step`] with the mass matrix made where `mass` says.
pub fn rk4_step_with(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    s: &MachineSimState,
    tau: &[[f64; 6]; 3],
    dt: f64,
    mass: MassMatrixUpdate,
) -> Result<MachineSimState, DynamicsError> {
    rk4_step_from(ex, torso, s, None, tau, dt, mass)
}

/// [`rk4_step_with`] whose first stage takes the chain's motion and the torso's terms at `s`
/// where the caller has them already (`first`, as a closed loop's tick does to sense and
/// control): the same step, without making them twice.
pub fn rk4_step_from(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    s: &MachineSimState,
    first: Option<&StageStart>,
    tau: &[[f64; 6]; 3],
    dt: f64,
    mass: MassMatrixUpdate,
) -> Result<MachineSimState, DynamicsError> {
    let mut factor = None;
    let k1 = match first {
        Some(start) => derivative_at(ex, s, start, tau, &mut factor)?,
        None => derivative(ex, torso, s, tau, &mut factor)?,
    };
    let mut stage = |state: &MachineSimState| {
        if mass == MassMatrixUpdate::EveryStage {
            factor = None;
        }
        derivative(ex, torso, state, tau, &mut factor)
    };
    let k2 = stage(&advance(s, &k1, 0.5 * dt))?;
    let k3 = stage(&advance(s, &k2, 0.5 * dt))?;
    let k4 = stage(&advance(s, &k3, dt))?;
    let next = advance(s, &combine(&k1, &k2, &k3, &k4), dt);
    let finite = next.machine.pose.iter().all(Pose::is_finite)
        && next.machine.twist.iter().all(Twist::is_finite)
        && next
            .torso
            .u
            .iter()
            .chain(&next.torso.u_dot)
            .all(|v| all_finite(v.as_slice()));
    if !finite {
        return Err(DynamicsError::NonFinite {
            what: "integrated state",
        });
    }
    Ok(next)
}

/// Longest RK4 sub-step of the torso's levels under a prescribed motion (s): the spine's axial
/// mode of the shipped levels is near 140 Hz, well inside RK4's stability at this step.
pub const TORSO_SUBSTEP: f64 = 2.5e-4;

/// Advance the torso's levels over `dt` while the rings follow a prescribed motion
/// (`machine_at(t)`: the machine's state at time t within the step, t in [0, dt]), by RK4 in
/// sub-steps of at most [`TORSO_SUBSTEP`].
pub fn torso_step(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    state: &TorsoState,
    machine_at: impl Fn(f64) -> MachineState,
    dt: f64,
) -> TorsoState {
    torso_step_within(ex, torso, state, machine_at, dt, TORSO_SUBSTEP)
}

/// [`torso_step`] in sub-steps of at most `substep` (s): RK4 is stable on the levels' stiffest
/// mode (near 140 Hz for the shipped torso) up to about 3 ms.
pub fn torso_step_within(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    state: &TorsoState,
    machine_at: impl Fn(f64) -> MachineState,
    dt: f64,
    substep: f64,
) -> TorsoState {
    let pads_at = |t: f64| torso.pad_motion(&ring_motion(ex, &machine_at(t)));
    let end = pads_at(dt);
    let start_u_dd = torso.levels_accel(&pads_at(0.0), state);
    torso_step_between(torso, state, &start_u_dd, &end, pads_at, dt, substep)
}

/// The rings' absolute motion (T11, T7, T4: pose and twist; the acceleration is left zero) at a
/// machine state: what the torso's forces take.
pub fn ring_motion(ex: &Exoskeleton, state: &MachineState) -> [RingMotion; 3] {
    let chain = chain_velocities(ex, state);
    [chain.rings[1], chain.rings[2], chain.rings[3]]
}

/// [`torso_step_within`] for a caller that already has the levels' accelerations at the step's
/// start (`start_u_dd`: RK4's first stage) and the rings' part of the pads' deflections at its
/// end (`end`), and gives them at any time within the step (`pads_at(t)`, t in [0, dt]:
/// [`CoupledTorso::pad_motion`] of [`ring_motion`], or the same pads throughout while the rings
/// hold still), as an analysis along a trajectory does at each sample. The same RK4: each
/// sub-step's two midpoint stages share the rings at its middle, and the rings at a sub-step's
/// end give the next one's first stage.
pub fn torso_step_between(
    torso: &CoupledTorso,
    state: &TorsoState,
    start_u_dd: &[Vec6; 3],
    end: &PadMotion,
    pads_at: impl Fn(f64) -> PadMotion,
    dt: f64,
    substep: f64,
) -> TorsoState {
    let n = (dt / substep).ceil().max(1.0) as usize;
    let h = dt / n as f64;
    let (mut s, mut k1) = (*state, *start_u_dd);
    for j in 0..n {
        let t0 = j as f64 * h;
        let mid = pads_at(t0 + 0.5 * h);
        let inner = (j + 1 < n).then(|| pads_at(t0 + h));
        let to = inner.as_ref().unwrap_or(end);
        s = torso_rk4(torso, &s, &k1, &mid, to, h);
        if inner.is_some() {
            k1 = torso.levels_accel(to, &s);
        }
    }
    s
}

/// An analysis's step along a prescribed machine trajectory, from its sample `here` (sample `k`,
/// at `k dt`) to the next: the next sample, its rings at the pads, and the torso's levels there
/// (advanced from `levels` by [`torso_step_between`] in sub-steps of at most `substep`, the
/// first stage's accelerations `u_dd` those already made at `here`). The one walk of the
/// machine's inverse-dynamics analysis and of a plan check's.
pub fn torso_to_next(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    trajectory: &MachineTrajectory,
    (here, here_rings): (&MachinePoint, &super::coupled_torso::RingsAtPads),
    levels: &TorsoState,
    u_dd: &[Vec6; 3],
    (k, dt, substep): (usize, f64, f64),
) -> (MachinePoint, super::coupled_torso::RingsAtPads, TorsoState) {
    let t = k as f64 * dt;
    let next = trajectory.sample(ex, (k + 1) as f64 * dt);
    let next_rings = torso.at_pads(&ring_motion(ex, &next.state));
    let levels = torso_step_between(
        torso,
        levels,
        u_dd,
        next_rings.pad_motion(),
        pads_along(ex, torso, &here.state, here_rings.pad_motion(), |h| {
            trajectory.sample(ex, t + h).state
        }),
        dt,
        substep,
    );
    (next, next_rings, levels)
}

/// The `pads_at` of [`torso_step_between`] along a motion (`machine_at(t)`, t within the step)
/// that starts at `start` with the pads `start_pads`: the rings' pads made again only where the
/// machine's state differs from the start's, so a hold (still rings) makes none. Exact: equal
/// states give equal pads.
pub fn pads_along<'a>(
    ex: &'a Exoskeleton,
    torso: &'a CoupledTorso,
    start: &'a MachineState,
    start_pads: &'a PadMotion,
    machine_at: impl Fn(f64) -> MachineState + 'a,
) -> impl Fn(f64) -> PadMotion + 'a {
    move |t| {
        let st = machine_at(t);
        if st == *start {
            *start_pads
        } else {
            torso.pad_motion(&ring_motion(ex, &st))
        }
    }
}

/// One RK4 step of the levels (u_dot, u_dd) from `state`, whose accelerations are `k1`, with
/// the rings at `mid` half-way through the step and at `end` at its end.
fn torso_rk4(
    torso: &CoupledTorso,
    state: &TorsoState,
    k1: &[Vec6; 3],
    mid: &PadMotion,
    end: &PadMotion,
    dt: f64,
) -> TorsoState {
    let rate = |at: &PadMotion, s: &TorsoState| (s.u_dot, torso.levels_accel(at, s));
    let step = |s: &TorsoState, d: &([Vec6; 3], [Vec6; 3]), h: f64| TorsoState {
        u: std::array::from_fn(|k| s.u[k] + d.0[k] * h),
        u_dot: std::array::from_fn(|k| s.u_dot[k] + d.1[k] * h),
    };
    let k1 = (state.u_dot, *k1);
    let k2 = rate(mid, &step(state, &k1, 0.5 * dt));
    let k3 = rate(mid, &step(state, &k2, 0.5 * dt));
    let k4 = rate(end, &step(state, &k3, dt));
    TorsoState {
        u: std::array::from_fn(|k| {
            state.u[k] + (k1.0[k] + (k2.0[k] + k3.0[k]) * 2.0 + k4.0[k]) * (dt / 6.0)
        }),
        u_dot: std::array::from_fn(|k| {
            state.u_dot[k] + (k1.1[k] + (k2.1[k] + k3.1[k]) * 2.0 + k4.1[k]) * (dt / 6.0)
        }),
    }
}
