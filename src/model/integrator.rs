//! Fixed-step RK4 integration of the forward dynamics (eq 1 solved for chi_dd), the
//! environment (the torso of eq 18, a contact plane) included. The orientation is integrated as
//! a unit quaternion, q_dot = 1/2 [0; omega] q
//! with omega in {A}, and renormalised after each step. No heap allocation.

use super::dynamics::{DynamicsError, forward_dynamics};
use super::pose::{Accel, Pose, Twist, Vec6};
use super::sgp::Sgp;
use super::torso::Environment;
use nalgebra::{Quaternion, UnitQuaternion};

/// The mutable state of one SGP's platform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlatformState {
    pub pose: Pose,
    pub twist: Twist,
}

/// chi_dd at a state for actuator forces `tau` and disturbance wrench `f_d` (at O_B, in {A}).
pub fn acceleration<E: Environment + ?Sized>(
    sgp: &Sgp,
    env: &E,
    state: &PlatformState,
    tau: &[f64; 6],
    f_d: &Vec6,
) -> Result<Accel, DynamicsError> {
    let terms = env.terms(&state.pose, &state.twist);
    forward_dynamics(
        sgp,
        &state.pose,
        &state.twist,
        tau,
        &terms.mass,
        &(terms.force + f_d),
    )
}

#[derive(Clone, Copy)]
struct Derivative {
    v: nalgebra::Vector3<f64>,
    q_dot: Quaternion<f64>,
    accel: Accel,
}

fn derivative<E: Environment + ?Sized>(
    sgp: &Sgp,
    env: &E,
    state: &PlatformState,
    tau: &[f64; 6],
    f_d: &Vec6,
) -> Result<Derivative, DynamicsError> {
    let accel = acceleration(sgp, env, state, tau, f_d)?;
    let w = state.twist.angular;
    let q_dot = Quaternion::new(0.0, w.x, w.y, w.z) * state.pose.rotation.into_inner() * 0.5;
    Ok(Derivative {
        v: state.twist.linear,
        q_dot,
        accel,
    })
}

fn advance(state: &PlatformState, d: &Derivative, h: f64) -> PlatformState {
    let q = state.pose.rotation.into_inner() + d.q_dot * h;
    PlatformState {
        pose: Pose {
            position: state.pose.position + d.v * h,
            rotation: UnitQuaternion::new_normalize(q),
        },
        twist: Twist::new(
            state.twist.linear + d.accel.linear * h,
            state.twist.angular + d.accel.angular * h,
        ),
    }
}

/// One classical RK4 step of length `dt` with `tau` and `f_d` held constant over the step.
pub fn rk4_step<E: Environment + ?Sized>(
    sgp: &Sgp,
    env: &E,
    state: &PlatformState,
    tau: &[f64; 6],
    f_d: &Vec6,
    dt: f64,
) -> Result<PlatformState, DynamicsError> {
    let k1 = derivative(sgp, env, state, tau, f_d)?;
    let k2 = derivative(sgp, env, &advance(state, &k1, 0.5 * dt), tau, f_d)?;
    let k3 = derivative(sgp, env, &advance(state, &k2, 0.5 * dt), tau, f_d)?;
    let k4 = derivative(sgp, env, &advance(state, &k3, dt), tau, f_d)?;
    let sum = Derivative {
        v: (k1.v + (k2.v + k3.v) * 2.0 + k4.v) / 6.0,
        q_dot: (k1.q_dot + (k2.q_dot + k3.q_dot) * 2.0 + k4.q_dot) / 6.0,
        accel: Accel::new(
            (k1.accel.linear + (k2.accel.linear + k3.accel.linear) * 2.0 + k4.accel.linear) / 6.0,
            (k1.accel.angular + (k2.accel.angular + k3.accel.angular) * 2.0 + k4.accel.angular)
                / 6.0,
        ),
    };
    let next = advance(state, &sum, dt);
    if !(next.pose.is_finite() && next.twist.to_vector().iter().all(|v| v.is_finite())) {
        return Err(DynamicsError::NonFinite {
            what: "integrated state",
        });
    }
    Ok(next)
}
