//! `scolio inverse-dynamics`, `scolio simulate` and `scolio figures`.

use crate::io::sgp_toml::{load_sgp, paper_sgp2};
use crate::io::torso_toml::{load_torso, shipped_torso};
use crate::io::trajectory_toml::load_trajectory;
use crate::model::trajectory::run_a;
use crate::sim::inverse_dynamics_run::{AnalysisOptions, run_inverse_dynamics};
use crate::sim::machine_runs::split_machine_parameters;
use crate::tables::write_inverse_dynamics;
use clap::ValueEnum;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct FiguresArgs {
    /// Where to write fig08_*.png ... fig15_*.png.
    #[arg(long, default_value = "docs/figures")]
    pub out_dir: PathBuf,
    /// Seed of the noise and of the model perturbation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ClosedLoopRun {
    /// Figs 8-14: 10/20/10 mm towards a contact plane, contact at ~0.46 s, hold.
    #[value(name = "B", alias = "b")]
    B,
    /// Fig 15: 20/30/15 mm and back.
    #[value(name = "C", alias = "c")]
    C,
    /// Section 5.2.2: quintic -10 mm in y against the sagittal torso spring.
    #[value(name = "D", alias = "d")]
    D,
    /// With --machine: the correction, T11, T7 and T4 moved toward the straight spine together
    /// (quintic over 2 s, hold 1 s) against the coupled torso.
    #[value(name = "M", alias = "m")]
    M,
}

/// A controller as the command line names it: a law of the registry
/// (`control::registry`) and how it is laid over the machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerChoice(pub crate::control::registry::Choice);

/// `--controller`'s values, each with its help: the registry's choices.
fn controller_parser() -> impl clap::builder::TypedValueParser<Value = ControllerChoice> {
    use crate::control::registry::{MachineDesign, choice, choices};
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(choices().into_iter().map(|c| {
        let e = c.kind.entry();
        let help = match c.design {
            MachineDesign::PerSgpCoupled => format!(
                "with --machine: {} whose computed torque uses the machine model (each SGP's base motion and the reaction of the SGP above fed forward)",
                e.label
            ),
            MachineDesign::Rings if !e.machine_rings_only => format!(
                "with --machine: each ring's own {} in {{H}} (T11, T7, T4), one controller of the whole machine through its model's inverse dynamics",
                e.about
            ),
            MachineDesign::Rings => format!(
                "{}; with --machine it is the rings' form in {{H}}, each ring's stiffness following the torso identified at it",
                e.about
            ),
            MachineDesign::PerSgp => e.about.to_string(),
        };
        PossibleValue::new(c.name).help(help)
    }))
    .map(|name| ControllerChoice(choice(&name).expect("a name the registry lists")))
}

impl ControllerChoice {
    /// How it is laid over the machine (`vic` on the machine is the rings').
    pub fn design(self) -> crate::sim::machine_runs::MachineDesign {
        self.0.design
    }

    /// The law of a single-SGP run (a coupled computed torque or the rings' impedance needs
    /// the machine).
    pub fn single(self) -> Result<crate::sim::request::ControllerKind, String> {
        if self.0.machine_only() {
            return Err(format!(
                "{} is a form of the whole machine: give --machine FILE",
                self.0.name
            ));
        }
        Ok(self.0.kind)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KalmanChoice {
    /// One [Md Cd Kd] for all axes (the paper's form).
    Shared,
    /// One [Md Cd Kd] per axis.
    PerAxis,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ReferenceChoice {
    /// Run D's printed Am = 50, Bm = 100.
    Paper,
    /// Am = Cd / Md, Bm = (Kd + Ke) / Md (eq 34).
    Eq34,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactLimitChoice {
    Stop,
    Report,
}

/// What to run: shared by `simulate` and `record`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// The paper's run: environment, gains, noise and (unless --trajectory) the motion.
    #[arg(long, value_enum, default_value = "B")]
    pub run: ClosedLoopRun,
    /// Replace the run's motion by a trajectory file.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// The controller [required unless --study names one; with `record --source`, the rig's
    /// own unless given].
    #[arg(long, value_parser = controller_parser())]
    pub controller: Option<ControllerChoice>,
    /// A controller parameter set after the run's presets, NAME=VALUE (repeatable), by the
    /// names of the studio's gains panel (e.g. kd_x, am_z, p1_alpha); each is checked by the
    /// controller. On a machine run, sgpK/NAME sets it on SGP K only, NAME on all three.
    #[arg(long = "gain", value_name = "NAME=VALUE")]
    pub gains: Vec<String>,
    /// A study file as the studio saves it: its run, controller, trajectory, seed, perturbation,
    /// noise and gains (a run-M study runs the whole machine, its own machine file or the
    /// shipped one); --gain values go on top of its gains.
    #[arg(long, conflicts_with_all = ["run", "controller", "trajectory", "seed", "perturbation"])]
    pub study: Option<PathBuf>,
    /// The study file as read, once per command (`RunArgs::study`).
    #[arg(skip)]
    loaded_study: std::sync::OnceLock<Result<Option<crate::study::Study>, String>>,
    /// Seed of the measurement noise and of the controller's model perturbation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Control period (s) [default: the run's, 1 ms for B and C, 0.1 ms for D].
    #[arg(long)]
    pub dt: Option<f64>,
    /// Plant RK4 substeps per control period.
    #[arg(long, default_value_t = 1)]
    pub substeps: usize,
    /// Perturbation of every kinematic and inertial parameter of the controller's model.
    #[arg(long, default_value_t = 0.3)]
    pub perturbation: f64,
    #[arg(long, value_enum, default_value = "per-axis")]
    pub kalman: KalmanChoice,
    /// Run D's reference model.
    #[arg(long, value_enum, default_value = "paper")]
    pub reference: ReferenceChoice,
    /// At the 70 N contact-force safety limit: stop the run (default) or only count and report.
    #[arg(long, value_enum, default_value = "stop")]
    pub contact_limit: ContactLimitChoice,
}

impl RunArgs {
    /// The controller asked for: `--controller`, else the study's.
    pub fn controller_choice(&self) -> Result<Option<ControllerChoice>, String> {
        if self.controller.is_some() {
            return Ok(self.controller);
        }
        Ok(match self.study()? {
            Some(study) => Some(ControllerChoice(crate::control::registry::choice(
                &study.run.controller,
            )?)),
            None => None,
        })
    }

    fn required_controller(&self) -> Result<ControllerChoice, String> {
        self.controller_choice()?.ok_or_else(|| {
            "give --controller NAME (ic, mraic, pd, ...; or --study FILE that names one)".into()
        })
    }

    /// The study file, read and checked (once), when --study is given.
    pub fn study(&self) -> Result<Option<crate::study::Study>, String> {
        self.loaded_study
            .get_or_init(|| {
                self.study
                    .as_deref()
                    .map(crate::study::Study::load)
                    .transpose()
            })
            .clone()
    }

    /// The `--gain` values, in order.
    pub fn gain_values(&self) -> Result<Vec<(String, f64)>, String> {
        parse_gains(&self.gains)
    }

    /// What the command line sets on any run's settings, the study's or its own: the period
    /// (where given), the substeps, the Kalman form, what the contact limit does.
    pub fn apply_to(&self, s: &mut crate::sim::settings::RunSettings) {
        use crate::control::kalman::KalmanForm;
        s.dt = self.dt.or(s.dt);
        s.substeps = self.substeps;
        s.kalman = match self.kalman {
            KalmanChoice::Shared => KalmanForm::Shared,
            KalmanChoice::PerAxis => KalmanForm::PerAxis,
        };
        s.stop_at_contact_limit = self.contact_limit == ContactLimitChoice::Stop;
    }

    pub fn request(&self) -> Result<crate::sim::request::RunRequest, String> {
        use crate::sim::runs::RunDReference;
        let mut req = match self.study()? {
            Some(study) if study.is_machine() => {
                return Err(format!(
                    "{}: a run-M study moves the whole machine (`scolio simulate --study` and `scolio record --study` run it so)",
                    self.study.as_ref().expect("a study").display()
                ));
            }
            Some(study) => study.request()?,
            None => self.paper_request()?,
        };
        self.apply_to(&mut req.settings);
        req.reference = match self.reference {
            ReferenceChoice::Paper => RunDReference::Paper,
            ReferenceChoice::Eq34 => RunDReference::Eq34,
        };
        // Checked by the controller, with its own message, when the run is prepared.
        req.parameters.extend(self.gain_values()?);
        Ok(req)
    }

    /// The paper's run asked for (the study's, or --run), for its motion.
    pub fn paper_run(&self) -> Result<crate::sim::runs::PaperRun, String> {
        use crate::sim::runs::PaperRun;
        if let Some(study) = self.study()? {
            return crate::study::paper_run(&study.run.run);
        }
        Ok(match self.run {
            ClosedLoopRun::B => PaperRun::B,
            ClosedLoopRun::C => PaperRun::C,
            ClosedLoopRun::D => PaperRun::D,
            ClosedLoopRun::M => {
                return Err(
                    "run M moves the whole machine: give --machine FILE (e.g. assets/exoskeleton/machine.toml)"
                        .into(),
                );
            }
        })
    }

    /// The run, controller, trajectory, seed and perturbation of the command line.
    fn paper_request(&self) -> Result<crate::sim::request::RunRequest, String> {
        use crate::sim::request::RunRequest;
        // Without a study: the command line's run.
        let run = self.paper_run()?;
        let controller = self.required_controller()?.single()?;
        let mut req = RunRequest::new(run, controller);
        if let Some(path) = &self.trajectory {
            req.trajectory = Some(load_trajectory(path).map_err(|e| e.to_string())?);
        }
        req.settings.seed = self.seed;
        req.settings.perturbation = self.perturbation;
        Ok(req)
    }
}

/// `--gain NAME=VALUE` values: each a name and a finite number.
pub fn parse_gains(given: &[String]) -> Result<Vec<(String, f64)>, String> {
    given
        .iter()
        .map(|g| {
            let (name, value) = g
                .split_once('=')
                .ok_or_else(|| format!("--gain {g}: expected NAME=VALUE (e.g. kd_x=40000)"))?;
            let v: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("--gain {g}: \"{value}\" is not a number"))?;
            if !v.is_finite() {
                return Err(format!("--gain {g}: the value is not finite"));
            }
            Ok((name.trim().to_string(), v))
        })
        .collect()
}

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub spec: RunArgs,
    /// Simulate the whole machine (three SGPs, one controller each, on the coupled plant and
    /// the machine's coupled torso): run M, or run B, C, D as SGP2's motion with SGP1 and SGP3
    /// held; the CSV then has the `sgpk_` columns (docs/cli.md).
    #[arg(long)]
    pub machine: Option<PathBuf>,
    /// Run M: the fraction of the way to the straight spine (1 = all the way).
    #[arg(long, default_value_t = 1.0)]
    pub correction: f64,
    /// The CSV of every control tick.
    #[arg(long)]
    pub out: PathBuf,
    /// The JSON summary.
    #[arg(long)]
    pub summary: PathBuf,
    /// Identify the torso online (docs/model.md "Torso identification"): the CSV gains
    /// ke_hat_*, ce_hat_*, rest_hat_*, excitation_*, the summary `torso_identified`; on the
    /// machine per ring, as sgpk_ke_hat_* (in {H}) and each sgpk summary's `torso_identified`.
    #[arg(long)]
    pub identify: bool,
    /// The small probing motion (1 mm at 1.3, 1.7, 2.3 Hz on x, y, z) that excites the torso
    /// where the motion does not (for --identify and for the vic controller); on the machine
    /// each ring at its own three frequencies.
    #[arg(long)]
    pub probe: bool,
    /// Press on this torso file instead of the run's environment (its `[variation]`: a
    /// stiffness step, a drift, breathing); the rest pose is the motion's start. With
    /// --machine, a coupled-torso file in place of the one the machine file names.
    #[arg(long, value_name = "FILE")]
    pub torso_file: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Run {
    /// Run A of the paper (fig 7): 2 cm in -x and back over 2 s, sagittal torso spring.
    #[value(name = "A", alias = "a")]
    A,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TorsoChoice {
    /// No environment.
    None,
    /// The section 5.1 sagittal spring (k 3866.5 N/m, c 100 N s/m, m 0.27 kg).
    Sagittal,
    /// Six pads (assets/torso/six_pads.toml).
    Six,
    /// With --machine: the coupled torso the machine file names (pads on every ring, the spine
    /// between the levels).
    Coupled,
}

#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("motion").required(true).args(["run", "trajectory"])))]
pub struct InverseDynamicsArgs {
    /// One of the paper's runs.
    #[arg(long, value_enum)]
    pub run: Option<Run>,
    /// A trajectory file (see assets/trajectories/).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// The SGP model file [default: the shipped SGP2 of the paper's Table 1].
    #[arg(long, conflicts_with = "machine")]
    pub sgp: Option<PathBuf>,
    /// The whole machine (three SGPs in series, docs/cli.md "Machine files"): the trajectory is
    /// then a machine trajectory (`[sgp1]`, `[sgp2]`, `[sgp3]`); `--run A` moves SGP2 by run A's
    /// displacement from its rest with SGP1 and SGP3 at rest.
    #[arg(long)]
    pub machine: Option<PathBuf>,
    /// The torso model [default: sagittal].
    #[arg(long, value_enum, conflicts_with = "torso_file")]
    pub torso: Option<TorsoChoice>,
    /// A torso file of mass-spring-damper pads instead of a shipped one.
    #[arg(long)]
    pub torso_file: Option<PathBuf>,
    /// Sample period (s).
    #[arg(long, default_value_t = 1e-3)]
    pub dt: f64,
    /// Skip the check of limb lengths against the actuator strokes.
    #[arg(long)]
    pub no_stroke_check: bool,
    /// The CSV file to write.
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn inverse_dynamics_command(args: &InverseDynamicsArgs) -> Result<(), String> {
    if let Some(machine) = &args.machine {
        return machine_inverse_dynamics_command(args, machine);
    }
    if args.torso == Some(TorsoChoice::Coupled) {
        return Err(
            "--torso coupled needs --machine (the coupled torso joins the three rings)".into(),
        );
    }
    let sgp = match &args.sgp {
        Some(path) => load_sgp(path).map_err(|e| e.to_string())?,
        None => paper_sgp2(),
    };
    let trajectory = match (&args.run, &args.trajectory) {
        (Some(Run::A), _) => run_a(),
        (None, Some(path)) => load_trajectory(path).map_err(|e| e.to_string())?,
        (None, None) => unreachable!("clap requires --run or --trajectory"),
    };
    let rest = trajectory.sample(0.0).pose;
    let torso = match (
        &args.torso_file,
        args.torso.unwrap_or(TorsoChoice::Sagittal),
    ) {
        (Some(path), _) => load_torso(path, rest).map_err(|e| e.to_string())?,
        (None, choice) => {
            let name = match choice {
                TorsoChoice::None => "none",
                TorsoChoice::Sagittal => "sagittal",
                TorsoChoice::Six => "six",
                TorsoChoice::Coupled => unreachable!("refused above without --machine"),
            };
            shipped_torso(name, rest).expect("every single-SGP TorsoChoice names a shipped torso")
        }
    };
    let options = AnalysisOptions {
        dt: args.dt,
        check_stroke: !args.no_stroke_check,
        ..AnalysisOptions::default()
    };
    let samples =
        run_inverse_dynamics(&sgp, &torso, &trajectory, &options).map_err(|e| e.to_string())?;
    write_inverse_dynamics(&args.out, &samples).map_err(|e| e.to_string())?;
    let peak = samples
        .iter()
        .flat_map(|s| {
            s.tau
                .iter()
                .enumerate()
                .map(move |(i, f)| (f.abs(), i, s.t))
        })
        .fold((0.0, 0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
    eprintln!(
        "{}: {} samples over {:.3} s written to {}; peak |tau| {:.3} N (limb {} at t = {:.3} s, limit {:.0} N)",
        sgp.name,
        samples.len(),
        trajectory.duration(),
        args.out.display(),
        peak.0,
        peak.1 + 1,
        peak.2,
        sgp.actuator.max_force
    );
    if peak.0 > sgp.actuator.max_force {
        eprintln!(
            "warning: the motion needs more than the actuators' {:.0} N peak force",
            sgp.actuator.max_force
        );
    }
    Ok(())
}

/// The machine a run is on: --machine, or a run-M study's (its own machine file or the
/// shipped one); `None` for a single-SGP run.
pub(super) fn machine_of(
    spec: &RunArgs,
    machine: Option<&PathBuf>,
) -> Result<Option<PathBuf>, String> {
    if let Some(m) = machine {
        return Ok(Some(m.clone()));
    }
    Ok(spec.study()?.filter(|s| s.is_machine()).map(|s| {
        s.run
            .machine
            .unwrap_or_else(|| crate::io::shipped(crate::io::machine_toml::SHIPPED_MACHINE))
    }))
}

pub(super) fn simulate_command(args: &SimulateArgs) -> Result<(), String> {
    if let Some(machine) = machine_of(&args.spec, args.machine.as_ref())? {
        return machine_simulate_command(args, &machine);
    }
    use crate::sim::request::run_request;
    use crate::sim::summary::Summary;
    use crate::tables::write_closed_loop;

    let mut req = args.spec.request()?;
    if args.identify {
        req.settings.identify = Some(Default::default());
    }
    if args.probe {
        req.probe = Some(crate::sim::closed_loop::Probe::default_probe());
    }
    if req.settings.controller.entry().identifies && req.probe.is_none() {
        eprintln!("{VIC_WITHOUT_PROBE}");
    }
    if let Some(path) = &args.torso_file {
        let run = crate::sim::runs::trajectory(req.run);
        let start = req.trajectory.as_ref().unwrap_or(&run).sample(0.0).pose;
        req.torso = Some(load_torso(path, start).map_err(|e| e.to_string())?);
    }
    let outcome = run_request(&req)?;
    let (sc, result) = (&outcome.scenario, &outcome.result);
    if args.identify {
        crate::tables::write_closed_loop_identified(&args.out, &result.samples, &result.identified)
    } else {
        write_closed_loop(&args.out, &result.samples)
    }
    .map_err(|e| e.to_string())?;
    let mut summary = Summary::of(
        result,
        &sc.name,
        &outcome.controller,
        args.spec.seed,
        outcome.reference.map(|(a, b)| (a.into(), b.into())),
    );
    summary.torso_identified = crate::sim::summary::TorsoIdentified::of(result, &sc.environment);
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(&args.summary, json + "\n")
        .map_err(|e| format!("{}: cannot write: {e}", args.summary.display()))?;
    eprintln!(
        "{} with {}: {} steps in {:.1} ms; contact at {}; peak |tau| {:.2} N; saturations {:?}",
        sc.name,
        outcome.controller,
        summary.steps,
        summary.wall_time_s * 1e3,
        summary
            .contact_time_s
            .map_or("never".to_string(), |t| format!("{t:.3} s")),
        summary.peak_actuator_force_n,
        summary.saturations
    );
    if let Some(t) = summary.contact_limit_exceeded_at_s {
        eprintln!(
            "warning: the contact force exceeded the {:.0} N safety limit from t = {t:.3} s ({} ticks, peak {:.1} N)",
            summary.contact_force_limit_n,
            summary.contact_limit_ticks,
            summary.peak_contact_force_n
        );
    }
    match &result.error {
        Some(e) => Err(format!(
            "{e} (the samples up to the stop are in {})",
            args.out.display()
        )),
        None => Ok(()),
    }
}

#[cfg(feature = "figures")]
pub(super) fn figures_command(args: &FiguresArgs) -> Result<(), String> {
    for path in crate::figures::write_figures(&args.out_dir, args.seed)? {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(not(feature = "figures"))]
pub(super) fn figures_command(_: &FiguresArgs) -> Result<(), String> {
    Err("this build has no plotting: build with the `figures` feature (on by default)".into())
}

/// `scolio inverse-dynamics --machine FILE`: the 18 forces of the coupled machine.
fn machine_inverse_dynamics_command(
    args: &InverseDynamicsArgs,
    machine: &std::path::Path,
) -> Result<(), String> {
    use crate::io::machine_toml::{load_coupled_torso, load_machine, load_machine_trajectory};
    use crate::model::machine::MachineTrajectory;
    use crate::sim::machine_inverse_dynamics::run_machine_inverse_dynamics;
    use crate::tables::write_machine_inverse_dynamics;

    let file = load_machine(machine).map_err(|e| e.to_string())?;
    let ex = &file.exoskeleton;
    let trajectory = match (&args.run, &args.trajectory) {
        (Some(Run::A), _) => MachineTrajectory::sgp2_displaced(ex, &run_a()),
        (None, Some(path)) => load_machine_trajectory(path).map_err(|e| e.to_string())?,
        (None, None) => unreachable!("clap requires --run or --trajectory"),
    };
    let poses = ex.ring_poses(&ex.rest);
    let ring_rest = [poses[1], poses[2], poses[3]];
    let torso = match (&args.torso_file, args.torso) {
        (Some(path), _) => Some(load_coupled_torso(path, ring_rest).map_err(|e| e.to_string())?),
        (None, Some(TorsoChoice::None)) => None,
        (None, Some(TorsoChoice::Sagittal | TorsoChoice::Six)) => {
            return Err("with --machine the torso is `none` or `coupled` (the single-SGP springs act on one ring)".into());
        }
        (None, choice) => match (&file.torso_file, choice) {
            (Some(path), _) => {
                Some(load_coupled_torso(path, ring_rest).map_err(|e| e.to_string())?)
            }
            (None, Some(TorsoChoice::Coupled)) => {
                return Err(format!(
                    "{}: names no coupled torso (`torso = \"torso.toml\"`); give --torso-file or --torso none",
                    machine.display()
                ));
            }
            (None, _) => None,
        },
    };
    if let Some(t) = &torso {
        t.validate()?;
    }
    let options = AnalysisOptions {
        dt: args.dt,
        check_stroke: !args.no_stroke_check,
        ..AnalysisOptions::default()
    };
    let samples = run_machine_inverse_dynamics(ex, torso.as_ref(), &trajectory, &options)
        .map_err(|e| e.to_string())?;
    write_machine_inverse_dynamics(&args.out, &samples).map_err(|e| e.to_string())?;
    let mut peak = (0.0, 0, 0, 0.0);
    for s in &samples {
        for (k, tau) in s.tau.iter().enumerate() {
            for (i, f) in tau.iter().enumerate() {
                if f.abs() > peak.0 {
                    peak = (f.abs(), k, i, s.t);
                }
            }
        }
    }
    let limit = ex.sgps[peak.1].actuator.max_force;
    eprintln!(
        "{}: {} samples over {:.3} s written to {} (torso: {}); peak |tau| {:.3} N (SGP{} limb {} at t = {:.3} s, limit {:.0} N)",
        ex.name,
        samples.len(),
        trajectory.duration(),
        args.out.display(),
        if torso.is_some() { "coupled" } else { "none" },
        peak.0,
        peak.1 + 1,
        peak.2 + 1,
        peak.3,
        limit
    );
    if peak.0 > limit {
        eprintln!("warning: the motion needs more than the actuators' {limit:.0} N peak force");
    }
    Ok(())
}

/// Said when vic runs without the probing motion its identification needs.
const VIC_WITHOUT_PROBE: &str = "warning: vic follows the torso it identifies on the probing motion; without it (--probe, or probe = true in the study) the torso is not excited and the stiffness does not follow it";

/// What `simulate` adds to a machine run: the identification at each ring, the rings' probing
/// motion, a coupled-torso file in place of the one the machine file names.
#[derive(Default)]
pub(super) struct MachineTorsoOptions<'a> {
    pub identify: bool,
    pub probe: bool,
    pub torso_file: Option<&'a std::path::Path>,
}

/// A machine run as `simulate` and `record` ask for it: the machine file (and the coupled torso
/// it names), the run and the controller of `spec`, run M's correction.
pub(super) fn machine_outcome(
    spec: &RunArgs,
    machine: &std::path::Path,
    correction: f64,
    torso_options: &MachineTorsoOptions,
) -> Result<
    (
        crate::model::machine::Exoskeleton,
        Option<crate::model::coupled_torso::CoupledTorso>,
        crate::sim::machine_runs::MachineRunOutcome,
    ),
    String,
> {
    use crate::io::machine_toml::load_machine_and_torso;
    use crate::sim::machine_runs::{MachineRun, MachineRunRequest, run_machine};
    use crate::sim::runs::PaperRun;
    if spec.trajectory.is_some() {
        return Err("--trajectory with --machine: give a machine run (--run M|B|C|D); machine trajectories go to `scolio inverse-dynamics --machine`".into());
    }
    let (ex, mut torso) = load_machine_and_torso(machine).map_err(|e| e.to_string())?;
    if let Some(path) = torso_options.torso_file {
        let rest = ex.moving_ring_rest();
        torso = Some(
            crate::io::machine_toml::load_coupled_torso(path, rest).map_err(|e| e.to_string())?,
        );
    }
    let mut req = match spec.study()? {
        Some(study) if study.is_machine() => study.machine_request()?.0,
        Some(study) => {
            // A single-SGP study on the machine: its run as SGP2's motion, its gains on all
            // three SGPs.
            let single = study.request()?;
            let mut req =
                MachineRunRequest::new(MachineRun::Paper(single.run), single.settings.controller);
            req.settings.seed = single.settings.seed;
            req.settings.perturbation = single.settings.perturbation;
            req.settings.noise_scale = single.settings.noise_scale;
            split_machine_parameters(&single.parameters, &mut req.parameters)?;
            req
        }
        None => {
            let run = match spec.run {
                ClosedLoopRun::M => MachineRun::M,
                ClosedLoopRun::B => MachineRun::Paper(PaperRun::B),
                ClosedLoopRun::C => MachineRun::Paper(PaperRun::C),
                ClosedLoopRun::D => MachineRun::Paper(PaperRun::D),
            };
            let choice = spec.required_controller()?;
            let mut req = MachineRunRequest::new(run, choice.0.kind);
            req.settings.design = choice.design();
            req.settings.seed = spec.seed;
            req.settings.perturbation = spec.perturbation;
            req
        }
    };
    split_machine_parameters(&spec.gain_values()?, &mut req.parameters)?;
    spec.apply_to(&mut req.settings);
    req.correction = correction;
    if torso_options.identify {
        req.settings.identify = Some(crate::control::identify::IdentifySettings::rings());
    }
    if torso_options.probe {
        req.probe = Some(crate::sim::machine_loop::machine_default_probe());
    }
    if req.settings.controller.entry().identifies && req.probe.is_none() {
        eprintln!("{VIC_WITHOUT_PROBE}");
    }
    let outcome = run_machine(&ex, torso.as_ref(), &req)?;
    Ok((ex, torso, outcome))
}

/// `scolio simulate --machine FILE`: a closed-loop run of the whole machine.
fn machine_simulate_command(args: &SimulateArgs, machine: &std::path::Path) -> Result<(), String> {
    use crate::sim::summary::{MachineSummary, TorsoIdentified};
    use crate::tables::write_machine_closed_loop_identified;
    let spec = &args.spec;
    let options = MachineTorsoOptions {
        identify: args.identify,
        probe: args.probe,
        torso_file: args.torso_file.as_deref(),
    };
    let (ex, _torso, outcome) = machine_outcome(spec, machine, args.correction, &options)?;
    let ex = &ex;
    let result = &outcome.result;
    write_machine_closed_loop_identified(&args.out, &result.samples, &result.identified)
        .map_err(|e| e.to_string())?;
    let mut summary = MachineSummary::of(
        result,
        &outcome.scenario.name,
        &outcome.controller,
        spec.seed,
    );
    for (s, i) in summary
        .sgp
        .iter_mut()
        .zip(TorsoIdentified::of_machine(result, &outcome.scenario))
    {
        s.torso_identified = i;
    }
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(&args.summary, json + "\n")
        .map_err(|e| format!("{}: cannot write: {e}", args.summary.display()))?;
    let peak_tau = summary
        .sgp
        .each_ref()
        .map(|s| format!("{:.2}", s.peak_actuator_force_n))
        .join(" / ");
    eprintln!(
        "{} with {} on {}: {} steps in {:.1} ms; peak |tau| SGP1/2/3 {peak_tau} N; peak pad {:.2} N{}",
        outcome.scenario.name,
        outcome.controller,
        ex.name,
        summary.steps,
        summary.wall_time_s * 1e3,
        summary.peak_pad_force_n,
        summary
            .peak_pad
            .as_ref()
            .map_or(String::new(), |(r, j)| format!(" ({r} pad {j})"))
    );
    match &summary.error {
        Some(e) => Err(format!(
            "{e} (the samples up to the stop are in {})",
            args.out.display()
        )),
        None => Ok(()),
    }
}
