//! One closed-loop run as every front end asks for it (the `simulate` and `record` commands, the
//! studio): a paper run, optionally another trajectory, a controller and its settings. Building
//! and running it lives here so the front ends stay thin and agree.

use crate::control::Controller;
use crate::control::impedance::ImpedanceGains;
use crate::model::pose::Vec6;
use crate::model::trajectory::Trajectory;
use crate::sim::closed_loop::{RunResult, Scenario, simulate};
use crate::sim::perturb::{Perturbation, perturb_model};
use crate::sim::runs::{PaperRun, RunDReference, ic_gains, mraic_gains, scenario};
pub use crate::sim::settings::RunSettings;

pub use crate::control::registry::ControllerKind;

#[derive(Clone, Debug, PartialEq)]
pub struct RunRequest {
    pub run: PaperRun,
    /// Replaces the run's motion (its duration becomes the run's).
    pub trajectory: Option<Trajectory>,
    /// The controller, seed, period, model error, noise, environment, limits.
    pub settings: RunSettings,
    pub reference: RunDReference,
    /// Controller parameters set after the preset gains, by the names of
    /// [`Controller::parameters`] (e.g. `kd_x`, `am_z`, `p1_alpha`); each is checked by the
    /// controller and a refused one fails the request.
    pub parameters: Vec<(String, f64)>,
    /// The small probing motion for the identification's excitation.
    pub probe: Option<crate::sim::closed_loop::Probe>,
    /// A torso to press on instead of the run's environment (rest pose: the motion's start).
    pub torso: Option<crate::model::torso::Torso>,
}

impl RunRequest {
    pub fn new(run: PaperRun, controller: ControllerKind) -> Self {
        Self {
            run,
            trajectory: None,
            settings: RunSettings::new(controller),
            reference: RunDReference::Paper,
            parameters: Vec::new(),
            probe: None,
            torso: None,
        }
    }
}

/// A finished run with what its plots need beside it.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    pub scenario: Scenario,
    pub result: RunResult,
    pub controller: String,
    /// MRAIC's reference model Am, Bm (None for IC).
    pub reference: Option<(Vec6, Vec6)>,
    /// The desired impedance the Kalman estimate is compared with.
    pub desired: ImpedanceGains,
    /// The band the controller keeps the corrective force in (N; the variable-impedance
    /// controller's `band_lo_n`, `band_hi_n`), for the plots.
    pub force_band: Option<(f64, f64)>,
}

/// The corrective force's band among a controller's parameters (`band_lo_n`, `band_hi_n`).
pub fn force_band(controller: &dyn Controller) -> Option<(f64, f64)> {
    let p = controller.parameters();
    let value = |name: &str| p.iter().find(|s| s.name == name).map(|s| s.value);
    Some((value("band_lo_n")?, value("band_hi_n")?))
}

/// The scenario and the controller of a request, ready to run.
pub struct Prepared {
    pub scenario: Scenario,
    pub controller: Box<dyn Controller>,
    pub reference: Option<(Vec6, Vec6)>,
    pub desired: ImpedanceGains,
}

/// Build the scenario and the controller of `req` and run it.
pub fn run_request(req: &RunRequest) -> Result<RunOutcome, String> {
    let Prepared {
        scenario,
        mut controller,
        reference,
        desired,
    } = prepare(req)?;
    let result = simulate(&scenario, controller.as_mut());
    Ok(RunOutcome {
        controller: controller.name().to_string(),
        force_band: force_band(controller.as_ref()),
        scenario,
        result,
        reference,
        desired,
    })
}

/// The controller's parameters (names, units, ranges, values) for a request, as set.
pub fn parameter_specs(req: &RunRequest) -> Result<Vec<crate::control::ParamSpec>, String> {
    Ok(prepare(req)?.controller.parameters())
}

/// Build the scenario and the controller of `req` (its parameters set and checked).
pub fn prepare(req: &RunRequest) -> Result<Prepared, String> {
    let set = &req.settings;
    set.check()?;
    if set.design.machine_only(set.controller) {
        return Err(format!(
            "{} with the {:?} design is a form of the whole machine: a single SGP's run takes its per-SGP form",
            set.controller, set.design
        ));
    }
    let mut sc = scenario(req.run, set.seed);
    if let Some(t) = &req.trajectory {
        sc.trajectory = t.clone();
        sc.duration = t.duration();
    }
    sc.dt = set.dt_or(sc.dt);
    sc.substeps = set.substeps;
    sc.noise.pose *= set.noise_scale;
    sc.noise.twist *= set.noise_scale;
    sc.noise.wrench *= set.noise_scale;
    sc.kalman.form = set.kalman;
    if let Some(t) = &req.torso {
        sc.environment = crate::sim::plant::EnvironmentModel::Torso(t.clone());
    }
    set.environment.apply(&mut sc.environment)?;
    sc.identify = set.identify;
    sc.probe = req.probe;
    sc.contact_limit.stop = set.stop_at_contact_limit;
    let model = perturb_model(
        &sc.sgp,
        &Perturbation {
            kinematic: set.perturbation,
            inertial: set.inertial(),
            seed: set.seed,
            form: set.perturbation_form,
        },
    )?;
    let mut desired = ic_gains(req.run);
    let presets = crate::control::registry::Presets {
        impedance: desired,
        mraic: mraic_gains(req.run, req.reference),
        identify: set.identify.unwrap_or_default(),
    };
    // MRAIC's reference model, for the plots of em (the preset's, before any parameter).
    let reference =
        (set.controller == ControllerKind::MRAIC).then_some((presets.mraic.am, presets.mraic.bm));
    let mut controller = set
        .controller
        .build(model, &presets)
        .map_err(|e| e.to_string())?;
    for (name, value) in &req.parameters {
        controller
            .set_parameter(name, *value)
            .map_err(|e| format!("{}: {e}", controller.name()))?;
    }
    if set.controller == ControllerKind::IC {
        // The desired impedance is IC's own gains, as set.
        for spec in controller.parameters() {
            for (prefix, slot) in [
                ("md", &mut desired.md),
                ("cd", &mut desired.cd),
                ("kd", &mut desired.kd),
            ] {
                if let Some(k) = crate::control::axis_of(&spec.name, prefix) {
                    slot[k] = spec.value;
                }
            }
        }
    }
    Ok(Prepared {
        scenario: sc,
        controller,
        reference,
        desired,
    })
}
