//! Impedance control (IC), eq 24:
//! F_tau = M^ Md^-1 (Md chi_d_dd + Cd e_d + Kd e - F_m) + C^ chi_d + G^ + F_m,
//! with e = chi_d - chi. The closed loop realises Md e_dd + Cd e_d + Kd e = F_m (eq 22) when the
//! model is exact: the platform yields to the environment by e = F_e / Kd. With a planned
//! wrench F_p (`ControlInput::planned_wrench`), F_m - F_p takes F_m's place in the impedance:
//! the platform yields by (F_e - F_p) / Kd, none where the environment is where the plan put it.

use super::{
    ControlError, ControlInput, Controller, Diagnostics, ParamSpec, axis_of, check_range,
    computed_torque, diag_specs, tracking_error,
};
use crate::model::pose::Vec6;
use crate::model::sgp::Sgp;

/// Desired impedance Md, Cd, Kd (diagonal, per axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImpedanceGains {
    pub md: Vec6,
    pub cd: Vec6,
    pub kd: Vec6,
}

impl ImpedanceGains {
    pub fn uniform(md: f64, cd: f64, kd: f64) -> Self {
        Self {
            md: Vec6::repeat(md),
            cd: Vec6::repeat(cd),
            kd: Vec6::repeat(kd),
        }
    }

    /// Md > 0, Cd >= 0, Kd >= 0, all finite.
    pub fn validate(&self) -> Result<(), ControlError> {
        for k in 0..6 {
            check_range("md", self.md[k], MD_RANGE.0, MD_RANGE.1)?;
            check_range("cd", self.cd[k], CD_RANGE.0, CD_RANGE.1)?;
            check_range("kd", self.kd[k], KD_RANGE.0, KD_RANGE.1)?;
        }
        Ok(())
    }
}

impl ImpedanceGains {
    /// The gains as named, bounded parameters: md_x .. md_gamma, cd_.., kd_...
    pub fn specs(&self) -> Vec<ParamSpec> {
        let mut out = Vec::new();
        diag_specs(
            &mut out,
            "md",
            "kg | kg m^2",
            &self.md,
            MD_RANGE.0,
            MD_RANGE.1,
        );
        diag_specs(
            &mut out,
            "cd",
            "N s/m | N m s/rad",
            &self.cd,
            CD_RANGE.0,
            CD_RANGE.1,
        );
        diag_specs(
            &mut out,
            "kd",
            "N/m | N m/rad",
            &self.kd,
            KD_RANGE.0,
            KD_RANGE.1,
        );
        out
    }

    /// Set one gain by its name (`md_x`, `kd_gamma`, ..); `owner` names the controller in the
    /// error for a name it does not have. Out-of-range and non-finite values are refused.
    pub fn set(&mut self, name: &str, value: f64, owner: &str) -> Result<(), ControlError> {
        let (target, range) = if let Some(k) = axis_of(name, "md") {
            (&mut self.md[k], MD_RANGE)
        } else if let Some(k) = axis_of(name, "cd") {
            (&mut self.cd[k], CD_RANGE)
        } else if let Some(k) = axis_of(name, "kd") {
            (&mut self.kd[k], KD_RANGE)
        } else {
            return Err(ControlError::BadParameter {
                name: name.into(),
                value,
                why: format!("unknown parameter of {owner}"),
            });
        };
        check_range(name, value, range.0, range.1)?;
        *target = value;
        Ok(())
    }
}

pub(crate) const MD_RANGE: (f64, f64) = (1e-3, 1e3);
pub(crate) const CD_RANGE: (f64, f64) = (0.0, 1e6);
pub(crate) const KD_RANGE: (f64, f64) = (0.0, 1e8);

pub struct ImpedanceController {
    model: Sgp,
    pub gains: ImpedanceGains,
}

impl ImpedanceController {
    /// `model` is the controller's own (possibly perturbed) SGP model.
    pub fn new(model: Sgp, gains: ImpedanceGains) -> Result<Self, ControlError> {
        gains.validate()?;
        Ok(Self { model, gains })
    }
}

/// IC in the registry: the run's desired impedance.
pub const ENTRY: super::registry::ControllerEntry = super::registry::ControllerEntry {
    name: "ic",
    label: "IC",
    about: "impedance control, eq 24",
    build: |model, presets| {
        Ok(Box::new(ImpedanceController::new(
            model,
            presets.impedance,
        )?))
    },
    coupled_form: Some("ic-coupled"),
    rings_form: Some("ic-rings"),
    machine_rings_only: false,
    identifies: false,
};

impl Controller for ImpedanceController {
    fn name(&self) -> &'static str {
        "ic"
    }

    fn reset(&mut self) {}

    fn step(&mut self, input: &ControlInput) -> Result<[f64; 6], ControlError> {
        let (e, e_d) = tracking_error(input.desired, input.pose, input.twist);
        let g = &self.gains;
        // Md^-1 (Md chi_d_dd + Cd e_d + Kd e - (F_m - F_p)), Md diagonal  (24)
        let interaction = input.wrench - input.planned_wrench;
        let a = input.desired.accel.to_vector()
            + (g.cd.component_mul(&e_d) + g.kd.component_mul(&e) - interaction)
                .component_div(&g.md);
        computed_torque(&self.model, input.pose, input.twist, &a, input.wrench)
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            kd: self.gains.kd,
            ..Diagnostics::default()
        }
    }

    fn parameters(&self) -> Vec<ParamSpec> {
        self.gains.specs()
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), ControlError> {
        self.gains.set(name, value, "ic")
    }
}
