//! Runs of the whole machine, as every front end asks for them: run M (the shipped patient's
//! correction: T11, T7 and T4 moved toward the straight spine together) and the paper's runs
//! B, C, D as SGP2's motion with SGP1 and SGP3 held by their controllers; each SGP with its own
//! controller (IC or MRAIC, the paper's run-B gains), its own 30 % perturbed model and Kalman
//! estimate, on the coupled plant and torso.

use super::closed_loop::ContactLimit;
use super::machine_loop::{MachineControl, MachineRunResult, MachineScenario, simulate_machine};
use super::perturb::{Perturbation, perturb_model};
use super::plant::EnvironmentChange;
use super::request::ControllerKind;
use super::runs::{PaperRun, machine_ic_gains, machine_mraic_gains, paper_noise, trajectory};
use super::settings::RunSettings;
use crate::control::Controller;
use crate::control::kalman::KalmanSettings;
use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::{Exoskeleton, MachineTrajectory};
use crate::model::trajectory::{Segment, SegmentKind, Trajectory};

/// Which machine run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MachineRun {
    /// The correction: T11, T7 and T4 moved toward the spine's straight line (quintic over 2 s,
    /// hold 1 s), all three SGPs at once, against the coupled torso.
    M,
    /// A paper run as SGP2's displacement from its rest (SGP1, SGP3 held).
    Paper(PaperRun),
}

/// A driven vertebra's move (T11, T7 or T4, the moving rings' levels) in the hip frame {H} (the
/// patient frame): a translation of its centre and a turn about {H}'s z axis through it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelMove {
    pub shift: crate::model::pose::Vec3,
    pub turn_rad: f64,
}

/// The three SGPs' relative poses ({B_k} in {A_k}) that carry each ring with its vertebra: ring
/// k (T11, T7, T4) shifts with its level's centre and turns about it, and each SGP's pose
/// follows from the rings': pose_k = (ring_(k-1) mount_k)^-1 ring_k.
pub fn targets_of_level_moves(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    moves: &[LevelMove; 3],
) -> [crate::model::pose::Pose; 3] {
    use crate::model::pose::{Pose, Vec3};
    let rest = ex.ring_poses(&ex.rest);
    let mut target = rest;
    for k in 0..3 {
        let c = torso.levels[k].centre;
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), moves[k].turn_rad);
        // The ring turns about its vertebra and shifts with it.
        let r = &rest[k + 1];
        target[k + 1] = Pose {
            position: c + moves[k].shift + turn * (r.position - c),
            rotation: turn * r.rotation,
        };
    }
    std::array::from_fn(|k| {
        let base = target[k].compose(&ex.mounts[k]);
        Pose {
            position: base.rotation.inverse() * (target[k + 1].position - base.position),
            rotation: base.rotation.inverse() * target[k + 1].rotation,
        }
    })
}

/// Run M's motion: ring k (T11, T7, T4) moves in {H} by `fraction` of the way from its
/// vertebra's coronal offset to the body axis. {H} is the patient frame {P} (origin S1, z
/// towards C7), so the coronal offset of a vertebra is its y, and the straight spine is the
/// z axis. The landmarks carry no vertebral rotation, so the axial derotation is a parameter
/// (`derotation_rad` per ring, about {H}'s z; 0 by default). Quintic over 2 s, hold 1 s.
pub fn run_m_trajectory(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    fraction: f64,
    derotation_rad: [f64; 3],
) -> Result<MachineTrajectory, String> {
    run_m_trajectory_held(ex, torso, fraction, derotation_rad, 1.0)
}

/// [`run_m_trajectory`] with its hold `hold_s` long in place of 1 s.
pub fn run_m_trajectory_held(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    fraction: f64,
    derotation_rad: [f64; 3],
    hold_s: f64,
) -> Result<MachineTrajectory, String> {
    if !(fraction.is_finite() && (0.0..=1.5).contains(&fraction)) {
        return Err(format!(
            "run M's correction fraction must be within [0, 1.5], got {fraction}"
        ));
    }
    let moves = std::array::from_fn(|k| LevelMove {
        shift: crate::model::pose::Vec3::new(0.0, -fraction * torso.levels[k].centre.y, 0.0),
        turn_rad: derotation_rad[k],
    });
    let targets = targets_of_level_moves(ex, torso, &moves);
    let sgp: [_; 3] = std::array::from_fn(|k| {
        let seg = |kind, duration| Segment { kind, duration };
        Trajectory::new(
            ex.rest[k].to_xyz_angles(),
            vec![
                seg(
                    SegmentKind::Quintic {
                        to: targets[k].to_xyz_angles(),
                    },
                    2.0,
                ),
                seg(SegmentKind::Hold, hold_s),
            ],
        )
    });
    let mut out = [None, None, None];
    for (k, t) in sgp.into_iter().enumerate() {
        out[k] = Some(t.map_err(|e| format!("run M's trajectory of SGP{}: {e}", k + 1))?);
    }
    Ok(MachineTrajectory { sgp: out })
}

/// Machine parameters from `NAME=VALUE` pairs: `sgpK/NAME` for SGP K, `NAME` for all three.
pub fn split_machine_parameters(
    values: &[(String, f64)],
    into: &mut [Vec<(String, f64)>; 3],
) -> Result<(), String> {
    for (key, v) in values {
        match key.split_once('/') {
            None => into.iter_mut().for_each(|p| p.push((key.clone(), *v))),
            Some((sgp, name)) => {
                let k = match sgp {
                    "sgp1" => 0,
                    "sgp2" => 1,
                    "sgp3" => 2,
                    _ => return Err(format!("gain {key}: {sgp} is not sgp1, sgp2 or sgp3")),
                };
                into[k].push((name.to_string(), *v));
            }
        }
    }
    Ok(())
}

/// The machine's control period unless a run gives one (s): the rig's 1 kHz.
pub const MACHINE_DT: f64 = 1e-3;

/// One machine run as the front ends ask for it.
#[derive(Clone, Debug, PartialEq)]
pub struct MachineRunRequest {
    pub run: MachineRun,
    /// The controller and its design over the machine (one per SGP, alone or with the coupled
    /// computed torque, or the rings' in {H}; `vic` on the machine is always the rings'), seed,
    /// period ([`MACHINE_DT`] unless given), model error, noise, the coupled torso's change
    /// (pads and spine segments), limits, the identification at each ring.
    pub settings: RunSettings,
    /// Where the plant's RK4 makes the mass matrix (every stage unless a plan's check asks for
    /// once per step).
    pub mass_update: crate::model::machine_integrator::MassMatrixUpdate,
    /// Run M: how far toward the straight spine (1 = all the way).
    pub correction: f64,
    /// Controller parameters per SGP (names of `Controller::parameters`), set after the presets.
    pub parameters: [Vec<(String, f64)>; 3],
    /// A small probing motion of each ring in {H} ([`super::machine_loop::machine_default_probe`]).
    pub probe: Option<[super::closed_loop::Probe; 3]>,
    /// The coupled torso changes over the run (a stiffness step, a drift, breathing), in
    /// place of the torso file's own `[variation]`.
    pub variation: Option<crate::model::torso::TorsoVariation>,
    /// IC's yield compensation: each SGP's controller takes the torso's wrench where the
    /// trajectory puts the rings as its planned wrench (`machine_loop::PlannedWrench`). Needs
    /// the torso; used by IC's law alone.
    pub yield_compensation: bool,
    /// The strokes the rings' variable impedance keeps its yield within (its stroke floor), per
    /// SGP and limb: how far each may shorten and lengthen (m), as the rig's calibration reads
    /// them. `None`: each limb's travel from its length at rest ([`stroke_at_rest`]).
    pub stroke_calibration: Option<[[(f64, f64); 6]; 3]>,
}

impl MachineRunRequest {
    pub fn new(run: MachineRun, controller: ControllerKind) -> Self {
        Self {
            run,
            settings: RunSettings::new(controller),
            mass_update: Default::default(),
            correction: 1.0,
            parameters: Default::default(),
            probe: None,
            yield_compensation: false,
            variation: None,
            stroke_calibration: None,
        }
    }
}

pub use crate::control::registry::MachineDesign;

/// A finished machine run.
#[derive(Clone, Debug)]
pub struct MachineRunOutcome {
    pub scenario: MachineScenario,
    pub result: MachineRunResult,
    /// The controllers' name (`ic`, `mraic`, `ic-coupled`, `mraic-coupled`, `ic-rings`,
    /// `vic-rings`) and law.
    pub controller: String,
    pub kind: ControllerKind,
    /// The band each ring's force is kept in (N), where the controller has one (the rings'
    /// variable impedance), for the plots.
    pub force_band: [Option<(f64, f64)>; 3],
}

/// The scenario and the three controllers of a request.
pub fn prepare_machine(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    req: &MachineRunRequest,
) -> Result<(MachineScenario, MachineControl), String> {
    let (name, trajectory) = match req.run {
        MachineRun::M => {
            let t = torso.ok_or("run M presses on the coupled torso: the machine needs one")?;
            (
                "run M".to_string(),
                run_m_trajectory(ex, t, req.correction, [0.0; 3])?,
            )
        }
        MachineRun::Paper(run) => (
            format!("run {run:?} on the machine"),
            MachineTrajectory::sgp2_displaced(ex, &trajectory(run)),
        ),
    };
    prepare_machine_on(ex, torso, req, name, trajectory)
}

/// The scenario and the three controllers of `req` (everything but its run) on `trajectory`:
/// a correction plan's session, or any machine trajectory.
pub fn prepare_machine_on(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    req: &MachineRunRequest,
    name: String,
    trajectory: MachineTrajectory,
) -> Result<(MachineScenario, MachineControl), String> {
    let set = &req.settings;
    set.check()?;
    let mut noise = paper_noise(set.seed);
    noise.pose *= set.noise_scale;
    noise.twist *= set.noise_scale;
    noise.wrench *= set.noise_scale;
    let scenario = MachineScenario {
        name,
        machine: ex.clone(),
        torso: match torso {
            Some(t) => {
                let mut t = t.clone();
                set.environment.apply_torso(&mut t)?;
                if let Some(v) = req.variation {
                    t.variation = v;
                }
                Some(t)
            }
            None if set.environment != EnvironmentChange::NONE || req.variation.is_some() => {
                return Err("a torso change needs a machine with its coupled torso".into());
            }
            None => None,
        },
        duration: trajectory.duration(),
        trajectory,
        noise,
        dt: set.dt_or(MACHINE_DT),
        substeps: set.substeps,
        mass_update: req.mass_update,
        kalman: KalmanSettings {
            form: set.kalman,
            ..KalmanSettings::default()
        },
        contact_limit: ContactLimit {
            stop: set.stop_at_contact_limit,
            ..ContactLimit::default()
        },
        coupled: None,
        identify: set.identify,
        probe: req.probe,
        planned_wrench: None,
    };
    let mut scenario = scenario;
    if req.yield_compensation {
        // From the torso given (the plan's), not the changed one the run presses on.
        let planned = torso.ok_or("IC's yield compensation needs the machine's coupled torso")?;
        scenario.planned_wrench = Some(super::machine_loop::PlannedWrench::along(
            ex,
            planned,
            &scenario.trajectory,
            scenario.duration,
        )?);
    }
    let rings = set.design == MachineDesign::Rings || set.controller.entry().machine_rings_only;
    if rings && set.design == MachineDesign::PerSgpCoupled {
        return Err(
            "the rings' impedance is already the machine's computed torque: no -coupled with it"
                .into(),
        );
    }
    // Each SGP's (perturbed) model, the controllers' own.
    let sgps = controllers_models(ex, req)?;
    let model_machine = || Exoskeleton {
        name: format!("{} (the controllers' model)", ex.name),
        sgps: sgps.clone(),
        ..ex.clone()
    };
    if rings {
        let held = super::machine_loop::held_rings(&scenario);
        let control = rings_controller(req, model_machine(), ex, torso, &held)?;
        scenario.name += " (the rings' impedance in {H})";
        return Ok((scenario, MachineControl::Rings(control)));
    }
    // The paper's run-B gains on every SGP (the decentralised design: the same controller law,
    // each on its own SGP).
    let presets = crate::control::registry::Presets {
        impedance: machine_ic_gains(),
        mraic: machine_mraic_gains(),
        identify: set.identify.unwrap_or_default(),
    };
    let mut controllers = Vec::with_capacity(3);
    for (k, model) in sgps.iter().enumerate() {
        let model = model.clone();
        let mut c = set
            .controller
            .build(model, &presets)
            .map_err(|e| e.to_string())?;
        for (name, value) in &req.parameters[k] {
            c.set_parameter(name, *value)
                .map_err(|e| format!("SGP{} {}: {e}", k + 1, c.name()))?;
        }
        controllers.push(c);
    }
    let controllers: [Box<dyn Controller>; 3] = match controllers.try_into() {
        Ok(c) => c,
        Err(_) => unreachable!("three controllers"),
    };
    if set.design == MachineDesign::PerSgpCoupled {
        scenario.coupled = Some(super::machine_loop::CoupledModel {
            machine: model_machine(),
            sgps,
        });
        scenario.name += " (coupled computed torque)";
    }
    Ok((scenario, MachineControl::PerSgp(controllers)))
}

/// The controllers' own models of the three SGPs for `req`: each perturbed by its fraction, in
/// its form, with its seed (seed, seed + 0x9E37, seed + 2 x 0x9E37).
pub fn controllers_models(
    ex: &Exoskeleton,
    req: &MachineRunRequest,
) -> Result<[crate::model::sgp::Sgp; 3], String> {
    let mut models = Vec::with_capacity(3);
    for (k, sgp) in ex.sgps.iter().enumerate() {
        models.push(perturb_model(
            sgp,
            &Perturbation {
                kinematic: req.settings.perturbation,
                inertial: req.settings.inertial(),
                seed: req.settings.seed.wrapping_add(k as u64 * 0x9E37),
                form: req.settings.perturbation_form,
            },
        )?);
    }
    match models.try_into() {
        Ok(m) => Ok(m),
        Err(_) => unreachable!("three models"),
    }
}

/// How far each limb of the machine `ex` may shorten and lengthen from its length at rest (m):
/// what the rig's calibration reads (the potentiometers at rest), which the rings' variable
/// impedance keeps its yield within.
pub fn stroke_at_rest(ex: &Exoskeleton) -> [[(f64, f64); 6]; 3] {
    std::array::from_fn(|k| {
        let sgp = &ex.sgps[k];
        let l = crate::model::kinematics::inverse_kinematics(sgp, &ex.rest[k]);
        std::array::from_fn(|i| {
            let (min, max) = sgp.length_range(i);
            ((l.length[i] - min).max(0.0), (max - l.length[i]).max(0.0))
        })
    })
}

/// The rings' impedance in {H} of `req` on the controllers' machine `model`: run B's IC gains on
/// every ring, variable (the band, the identification at each ring, the tanks, the stroke
/// floor) for `vic`; each ring's parameters from `req.parameters[k]`.
fn rings_controller(
    req: &MachineRunRequest,
    model: Exoskeleton,
    truth: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    held: &[crate::model::pose::Pose; 3],
) -> Result<Box<dyn crate::control::ring_impedance::MachineController>, String> {
    use crate::control::ring_impedance::{
        MachineController, RingImpedanceController, RingVariable,
    };
    let base = machine_ic_gains();
    let variable = if req.settings.controller == ControllerKind::IC {
        None
    } else if req.settings.controller == ControllerKind::VIC {
        let identify = req
            .settings
            .identify
            .unwrap_or_else(crate::control::identify::IdentifySettings::rings);
        let stroke = req
            .stroke_calibration
            .unwrap_or_else(|| stroke_at_rest(truth));
        let v = RingVariable::new(base, identify, stroke).map_err(|e| e.to_string())?;
        // The identification at each ring corrected for its level's inertia at the probe's
        // frequencies, from the torso given (the model's, as the host has it), the rings
        // where the trajectory holds them.
        Some(match (torso, &req.probe) {
            (Some(t), Some(p)) if identify.level_inertia => {
                v.with_level_inertia(super::machine_loop::probe_level_inertia(t, p, held)?)
            }
            _ => v,
        })
    } else {
        return Err(format!(
            "{} has no rings' form: the rings' impedance is ic-rings or vic",
            req.settings.controller
        ));
    };
    let mut c =
        RingImpedanceController::new(model, [base; 3], variable).map_err(|e| e.to_string())?;
    for k in 0..3 {
        for (name, value) in &req.parameters[k] {
            c.set_parameter(k, name, *value).map_err(|e| {
                format!(
                    "{} ring {}: {e}",
                    c.name(),
                    crate::model::machine::RING_NAMES[k + 1]
                )
            })?;
        }
    }
    Ok(Box::new(c))
}

/// Build and run a machine request.
pub fn run_machine(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    req: &MachineRunRequest,
) -> Result<MachineRunOutcome, String> {
    let prepared = prepare_machine(ex, torso, req)?;
    Ok(finish_machine(req, prepared))
}

/// Run `req`'s controllers on `trajectory` (a plan's session), named `name`.
pub fn run_machine_on(
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
    req: &MachineRunRequest,
    name: String,
    trajectory: MachineTrajectory,
) -> Result<MachineRunOutcome, String> {
    let prepared = prepare_machine_on(ex, torso, req, name, trajectory)?;
    Ok(finish_machine(req, prepared))
}

fn finish_machine(
    req: &MachineRunRequest,
    (scenario, mut controllers): (MachineScenario, MachineControl),
) -> MachineRunOutcome {
    let result = simulate_machine(&scenario, &mut controllers);
    let suffix = if req.settings.design == MachineDesign::PerSgpCoupled {
        "-coupled"
    } else {
        ""
    };
    let band = |k: usize| {
        let p = controllers.parameters(k);
        let get = |n: &str| p.iter().find(|s| s.name == n).map(|s| s.value);
        Some((get("band_lo_n")?, get("band_hi_n")?))
    };
    MachineRunOutcome {
        force_band: std::array::from_fn(band),
        kind: req.settings.controller,
        controller: format!("{}{suffix}", controllers.name()),
        scenario,
        result,
    }
}

impl MachineRunOutcome {
    /// SGP k's loop (0-based) as a single-SGP outcome, for the views that show one SGP at a time
    /// (the studio's plots and CSV export): its own samples, trajectory, model, forces and
    /// Kalman estimate. Its environment is given as none: what SGP k pushes on is the coupled
    /// torso and the SGPs around it, which a single-SGP scenario cannot hold; its samples' `fe`
    /// are the wrench its ring exerts on the coupled torso.
    pub fn sgp_outcome(&self, k: usize) -> super::request::RunOutcome {
        use super::closed_loop::{RunResult, Scenario};
        let sc = &self.scenario;
        let r = &self.result;
        let ex = &sc.machine;
        let trajectories = super::machine_loop::hold_others(ex, &sc.trajectory);
        let reference = (self.kind == ControllerKind::MRAIC).then(|| {
            let g = machine_mraic_gains();
            (g.am, g.bm)
        });
        super::request::RunOutcome {
            scenario: Scenario {
                noise: sc.noise,
                dt: sc.dt,
                substeps: sc.substeps,
                duration: sc.duration,
                kalman: sc.kalman,
                contact_limit: sc.contact_limit,
                ..Scenario::bare(
                    format!("{}: SGP{}", sc.name, k + 1),
                    ex.sgps[k].clone(),
                    trajectories[k].clone(),
                    ex.rest[k],
                )
            },
            result: RunResult {
                samples: r.samples.iter().map(|s| s.sgp[k]).collect(),
                saturations: r.saturations[k],
                error: r.error.as_ref().map(|(_, e)| e.clone()),
                wall_time_s: r.wall_time_s,
                contact_limit_ticks: r.contact_limit_ticks,
                contact_limit_first_s: r.contact_limit_first_s,
                contact_force_limit: r.contact_force_limit,
                // Ring k's identification (in {H}; shown alone: this view has no torso).
                identified: r.identified.iter().map(|e| e[k]).collect(),
            },
            controller: format!("{} (SGP{})", self.controller, k + 1),
            reference,
            force_band: self.force_band[k],
            desired: machine_ic_gains(),
        }
    }
}
