//! The stages of a closed-loop tick, each a small function that the single SGP's loop
//! (`closed_loop::simulate`) and the machine's (`machine_loop::simulate_machine_with`) both run,
//! in this order: **sense** (the sensors' reading of each SGP: pose, twist and wrench with the
//! run's noise), **control** (the controller's step on what was sensed), **estimate** (the
//! Kalman estimate of the realised impedance), **record** (the tick's sample), **clamp** (each
//! force to the actuators' limit: `model::sgp::Actuator::limit`, the one clamp), **integrate**
//! (each plant's RK4) and **check** (the contact limit here, [`ContactWatch`]; the strokes by
//! `model::sgp::Sgp::outside_stroke`, the one stroke check, [`stroke_check`]). The software rig
//! (`rig::emulator`) takes the clamp and the stroke check.

use super::closed_loop::{ContactLimit, NoiseModel, RunError, Sample};
use super::noise::SplitMix64;
use crate::control::kalman::ImpedanceEstimator;
use crate::control::{ControlInput, Diagnostics, tracking_error};
use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::Exoskeleton;
use crate::model::pose::{Pose, Twist, Vec3, Vec6};
use crate::model::sgp::StrokeExceeded;
use crate::model::trajectory::TrajectoryPoint;
use nalgebra::UnitQuaternion;

/// One SGP's pose, twist and wrench: the truth, or what the sensors read of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    pub pose: Pose,
    pub twist: Twist,
    /// The wrench the platform exerts on the environment, at O_B, in {A}.
    pub wrench: Vec6,
}

impl Reading {
    /// The controller's input for this reading at `desired`.
    pub fn input<'a>(
        &'a self,
        t: f64,
        dt: f64,
        desired: &'a TrajectoryPoint,
        planned_wrench: Vec6,
    ) -> ControlInput<'a> {
        ControlInput {
            t,
            dt,
            desired,
            pose: &self.pose,
            twist: &self.twist,
            wrench: &self.wrench,
            planned_wrench,
        }
    }
}

/// **Sense**: the truth as the sensors read it, each value with the run's noise: the pose's
/// six (position, then a rotation vector applied on the left), the twist's six, the wrench's
/// six, drawn from `rng` in that order (every run's numbers depend on the order).
pub fn sense(truth: &Reading, noise: &NoiseModel, rng: &mut SplitMix64) -> Reading {
    Reading {
        pose: noisy_pose(&truth.pose, &noise.pose, rng, noise.centered),
        twist: Twist::from_vector(&noisy(
            &truth.twist.to_vector(),
            &noise.twist,
            rng,
            noise.centered,
        )),
        wrench: noisy(&truth.wrench, &noise.wrench, rng, noise.centered),
    }
}

fn draw(rng: &mut SplitMix64, centered: bool) -> f64 {
    if centered {
        rng.unit() - 0.5
    } else {
        rng.unit()
    }
}

fn noisy_pose(pose: &Pose, s: &Vec6, rng: &mut SplitMix64, centered: bool) -> Pose {
    let mut u = || draw(rng, centered);
    let dp = Vec3::new(s[0] * u(), s[1] * u(), s[2] * u());
    let dr = Vec3::new(s[3] * u(), s[4] * u(), s[5] * u());
    Pose {
        position: pose.position + dp,
        rotation: UnitQuaternion::from_scaled_axis(dr) * pose.rotation,
    }
}

fn noisy(v: &Vec6, s: &Vec6, rng: &mut SplitMix64, centered: bool) -> Vec6 {
    Vec6::from_fn(|k, _| v[k] + s[k] * draw(rng, centered))
}

/// One SGP's tick up to its record: when, what was wanted, the truth, what was sensed and the
/// reference model's error before the controller's step.
pub struct SgpTick<'a> {
    pub t: f64,
    pub desired: &'a TrajectoryPoint,
    pub truth: Reading,
    pub sensed: Reading,
    pub em: Vec6,
}

impl SgpTick<'_> {
    /// **Estimate**: the Kalman estimate of the realised impedance takes the sensed tracking
    /// error, its rate and the sensed wrench.
    pub fn estimate(&self, kalman: &mut ImpedanceEstimator, dt: f64) {
        let (e_m, e_d_m) = tracking_error(self.desired, &self.sensed.pose, &self.sensed.twist);
        kalman.update(&e_m, &e_d_m, &self.sensed.wrench, dt);
    }

    /// **Record**: the tick's sample, with the controller's state after its step, the
    /// estimate, whether in contact, and the forces applied.
    pub fn sample(
        &self,
        diag: &Diagnostics,
        kalman: &ImpedanceEstimator,
        contact: bool,
        tau: [f64; 6],
    ) -> Sample {
        let (e, _) = tracking_error(self.desired, &self.truth.pose, &self.truth.twist);
        let (kal_md, kal_cd, kal_kd) = kalman.estimate();
        Sample {
            t: self.t,
            chi_d: self.desired.chi,
            chi: self.truth.pose.to_xyz_angles(),
            twist: self.truth.twist,
            e,
            em: self.em,
            fe: self.truth.wrench,
            tau,
            a_hat: diag.a_hat,
            b_hat: diag.b_hat,
            c_hat: diag.c_hat,
            kal_md,
            kal_cd,
            kal_kd,
            contact,
            fm: self.sensed.wrench,
            kd: diag.kd,
            tank_j: diag.tank_j,
        }
    }
}

/// **Check**, the contact limit: the ticks over it, the first, and the stop where the run
/// stops at it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactWatch {
    pub limit: ContactLimit,
    pub ticks: u64,
    pub first: Option<f64>,
}

impl ContactWatch {
    pub fn new(limit: ContactLimit) -> Self {
        Self {
            limit,
            ticks: 0,
            first: None,
        }
    }

    /// A tick's largest contact force (N) at `t`: the stop, where it is over the limit and the
    /// run stops there.
    pub fn observe(&mut self, force: f64, t: f64) -> Option<RunError> {
        if force > self.limit.max_force {
            self.ticks += 1;
            self.first.get_or_insert(t);
            if self.limit.stop {
                return Some(RunError::ContactLimit {
                    t,
                    force,
                    limit: self.limit.max_force,
                });
            }
        }
        None
    }
}

/// **Check**, the strokes: each SGP's limb lengths at its pose in `poses`, and, per SGP, the
/// first of its limbs outside its stroke.
pub fn stroke_check(
    ex: &Exoskeleton,
    poses: &[Pose; 3],
) -> ([[f64; 6]; 3], [Option<StrokeExceeded>; 3]) {
    let lengths: [[f64; 6]; 3] =
        std::array::from_fn(|k| inverse_kinematics(&ex.sgps[k], &poses[k]).length);
    let outside = std::array::from_fn(|k| ex.sgps[k].outside_stroke(&lengths[k], 0.0));
    (lengths, outside)
}

/// The first SGP (0-based) of a [`stroke_check`] with a limb outside its stroke.
pub fn first_outside(outside: &[Option<StrokeExceeded>; 3]) -> Option<(usize, StrokeExceeded)> {
    outside
        .iter()
        .enumerate()
        .find_map(|(k, e)| e.map(|e| (k, e)))
}
