//! How a run is run, whichever front end describes it: the one `RunSettings` that a single
//! SGP's request, a machine run's request, a sweep's base, a study and the command line embed
//! (what differs between them, the motion, the parameters per SGP, the probe, stays in each).

use super::perturb::PerturbationForm;
use super::plant::EnvironmentChange;
use crate::control::identify::IdentifySettings;
use crate::control::kalman::KalmanForm;
use crate::control::registry::{ControllerKind, MachineDesign};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunSettings {
    pub controller: ControllerKind,
    /// How the law is laid over the machine (a single SGP's run takes only the per-SGP forms).
    pub design: MachineDesign,
    /// Seed of the measurement noise and of the controllers' model error.
    pub seed: u64,
    /// Control period (s); `None`: the run's own (1 ms; 0.1 ms for the paper's run D on one
    /// SGP).
    pub dt: Option<f64>,
    /// Plant RK4 substeps per control period.
    pub substeps: usize,
    /// Relative perturbation of the controller's kinematic model, and of its inertial model
    /// unless `inertial_perturbation` is set.
    pub perturbation: f64,
    pub inertial_perturbation: Option<f64>,
    pub perturbation_form: PerturbationForm,
    /// The environment's stiffness and damping scaled (the plane's Ke, Ce, or the torso's
    /// springs and dampers: on the machine the pads and the spine's segments), and the plane
    /// moved along its normal (m, positive: met later).
    pub environment: EnvironmentChange,
    /// Scale of the run's measurement noise (1: the paper's, 0: none).
    pub noise_scale: f64,
    pub kalman: KalmanForm,
    /// Stop at the 70 N contact-force limit (else only count).
    pub stop_at_contact_limit: bool,
    /// Identify the torso online beside the controller (`control::identify`).
    pub identify: Option<IdentifySettings>,
}

impl RunSettings {
    /// The defaults of every front end: seed 1, the run's period, one substep, the paper's 30 %
    /// symmetric model error and noise, the per-axis Kalman form, a stop at the contact limit.
    pub fn new(controller: ControllerKind) -> Self {
        Self {
            controller,
            design: MachineDesign::PerSgp,
            seed: 1,
            dt: None,
            substeps: 1,
            perturbation: 0.3,
            inertial_perturbation: None,
            perturbation_form: PerturbationForm::Symmetric,
            environment: EnvironmentChange::NONE,
            noise_scale: 1.0,
            kalman: KalmanForm::PerAxis,
            stop_at_contact_limit: true,
            identify: None,
        }
    }

    /// The control period: the one given, else `default` (the run's own).
    pub fn dt_or(&self, default: f64) -> f64 {
        self.dt.unwrap_or(default)
    }

    /// The inertial model's perturbation (the kinematic one unless set apart).
    pub fn inertial(&self) -> f64 {
        self.inertial_perturbation.unwrap_or(self.perturbation)
    }

    /// Refuse what no run can take: a period that is not a positive number, no substep, a
    /// noise scale that is negative or not a number.
    pub fn check(&self) -> Result<(), String> {
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            return Err(format!("control period dt = {dt} s must be positive"));
        }
        if self.substeps == 0 {
            return Err("substeps must be at least 1".into());
        }
        if !(self.noise_scale.is_finite() && self.noise_scale >= 0.0) {
            return Err(format!(
                "noise scale {} must be finite and not negative",
                self.noise_scale
            ));
        }
        Ok(())
    }
}
