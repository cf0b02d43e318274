//! Joint-space PD position control, the baseline of interaction-control papers: each limb's
//! force from its own length error and rate error,
//!
//!   tau_i = Kp (l_d,i - l_i) + Kv (l_d,i' - l_i') + g tau_G,i,
//!
//! with l_d and l_d' the limb lengths and rates of the desired pose and twist (inverse
//! kinematics, l' = J twist), l and l' the measured ones, and tau_G the actuator forces that
//! hold the model's own weight at the measured pose (the model's inverse dynamics at rest, with
//! no external wrench), scaled by g in [0, 1]. It has no torso model, no force feedback and no
//! computed torque: the torso is a disturbance it rejects with its stiffness, which in the task
//! space is J^T Kp J (eq 5's J). docs/model.md, "Joint-space PD".

use super::registry::ControllerEntry;
use super::{
    ControlError, ControlInput, Controller, Diagnostics, ParamSpec, check_range, computed_torque,
};
use crate::model::kinematics::{inverse_kinematics, limb_rates};
use crate::model::pose::{Twist, Vec6};
use crate::model::sgp::Sgp;

/// The gains, the same on every limb.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointPdGains {
    /// Position gain Kp (N/m of limb length).
    pub kp: f64,
    /// Rate gain Kv (N s/m).
    pub kv: f64,
    /// Share of the model's gravity load fed forward (0: none, 1: all).
    pub gravity: f64,
}

/// Kp's range (N/m): up to a 90 N actuator at 0.5 mm of error.
pub const KP_RANGE: (f64, f64) = (0.0, 2.0e5);
pub const KV_RANGE: (f64, f64) = (0.0, 5.0e3);
pub const GRAVITY_RANGE: (f64, f64) = (0.0, 1.0);

impl Default for JointPdGains {
    /// Kp = 20,000 N/m per limb: in the task space about the 40,000 N/m of run B's IC stiffness
    /// on each translational axis (J^T J has trace 6 over the six limbs, about 2 an axis).
    /// Kv = 50 N s/m: damping ratio 0.7 on SGP2's lightest mode in the limbs' space (0.071 kg,
    /// the least eigenvalue of J^-T M J^-1 at rest), whose discrete loop at 1 kHz needs
    /// Kv dt / m < 2 (Kv = 200 chatters at the actuators' limits). The whole gravity load fed
    /// forward.
    fn default() -> Self {
        Self {
            kp: 20_000.0,
            kv: 50.0,
            gravity: 1.0,
        }
    }
}

impl JointPdGains {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_range("kp", self.kp, KP_RANGE.0, KP_RANGE.1)?;
        check_range("kv", self.kv, KV_RANGE.0, KV_RANGE.1)?;
        check_range("gravity", self.gravity, GRAVITY_RANGE.0, GRAVITY_RANGE.1)
    }
}

pub struct JointPdController {
    model: Sgp,
    pub gains: JointPdGains,
}

impl JointPdController {
    /// `model` is the controller's own (possibly perturbed) SGP model: its kinematics for the
    /// lengths, its inertia for the gravity load.
    pub fn new(model: Sgp, gains: JointPdGains) -> Result<Self, ControlError> {
        gains.validate()?;
        Ok(Self { model, gains })
    }
}

/// PD in the registry: its own gains (it takes nothing of the run's impedance presets).
pub const ENTRY: ControllerEntry = ControllerEntry {
    name: "pd",
    label: "PD",
    about: "joint-space PD position control of each limb's length (no torso model)",
    build: |model, _| {
        Ok(Box::new(JointPdController::new(
            model,
            JointPdGains::default(),
        )?))
    },
    coupled_form: None,
    rings_form: None,
    machine_rings_only: false,
    identifies: false,
};

impl Controller for JointPdController {
    fn name(&self) -> &'static str {
        "pd"
    }

    fn reset(&mut self) {}

    fn step(&mut self, input: &ControlInput) -> Result<[f64; 6], ControlError> {
        let g = &self.gains;
        let desired = inverse_kinematics(&self.model, &input.desired.pose);
        let measured = inverse_kinematics(&self.model, input.pose);
        let rate_d = limb_rates(&desired, &input.desired.twist);
        let rate = limb_rates(&measured, input.twist);
        // The model's weight at the measured pose, at rest and with no external wrench.
        let weight = if g.gravity > 0.0 {
            computed_torque(
                &self.model,
                input.pose,
                &Twist::default(),
                &Vec6::zeros(),
                &Vec6::zeros(),
            )?
        } else {
            [0.0; 6]
        };
        let mut tau = [0.0; 6];
        for i in 0..6 {
            tau[i] = g.kp * (desired.length[i] - measured.length[i])
                + g.kv * (rate_d[i] - rate[i])
                + g.gravity * weight[i];
        }
        if tau.iter().any(|t| !t.is_finite()) {
            return Err(ControlError::Diverged { what: "pd tau" });
        }
        Ok(tau)
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics::default()
    }

    fn parameters(&self) -> Vec<ParamSpec> {
        let spec = |name: &str, unit, value, (min, max): (f64, f64)| ParamSpec {
            name: name.into(),
            unit,
            value,
            min,
            max,
        };
        vec![
            spec("kp", "N/m", self.gains.kp, KP_RANGE),
            spec("kv", "N s/m", self.gains.kv, KV_RANGE),
            spec("gravity", "share", self.gains.gravity, GRAVITY_RANGE),
        ]
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), ControlError> {
        let mut g = self.gains;
        match name {
            "kp" => g.kp = value,
            "kv" => g.kv = value,
            "gravity" => g.gravity = value,
            _ => {
                return Err(ControlError::BadParameter {
                    name: name.into(),
                    value,
                    why: "pd has kp, kv and gravity".into(),
                });
            }
        }
        g.validate()?;
        self.gains = g;
        Ok(())
    }
}
