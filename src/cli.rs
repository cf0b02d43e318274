//! The `scolio` command line: thin wrappers that load files, call the library and report.

use crate::io::csv_table::write_inverse_dynamics;
use crate::io::sgp_toml::{load_sgp, paper_sgp2};
use crate::io::torso_toml::{load_torso, shipped_torso};
use crate::io::trajectory_toml::load_trajectory;
use crate::model::trajectory::run_a;
use crate::sim::inverse_dynamics_run::{AnalysisOptions, run_inverse_dynamics};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "scolio",
    version,
    about = "Engine and studio of a robotic spine exoskeleton"
)]
pub struct Cli {
    /// Without a command: the studio (where there is a display).
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Actuator forces for a desired motion of one SGP (eq 1 solved for tau), written as CSV.
    InverseDynamics(InverseDynamicsArgs),
    /// Closed-loop interaction control of one SGP (IC or MRAIC) on one of the paper's runs.
    Simulate(SimulateArgs),
    /// The paper's figures 8-15 redrawn from our runs B and C, as PNG (feature `figures`).
    Figures(FiguresArgs),
    /// Generate a synthetic patient: the torso surface (binary PLY) and its landmarks (JSON).
    Synthesize(SynthesizeArgs),
    /// The coronal Cobb angle from a landmark file, before and, given driven-vertebra moves, after.
    Cobb(CobbArgs),
    /// Fit the four rings to a scan: ring STLs (mm) and the derived SGP TOMLs, with a summary.
    Rings(RingsArgs),
    /// A run on the patient as a Rerun recording (.rrd): meshes, motion, plots, rendered frames.
    Record(RecordArgs),
    /// The interactive studio: the patient, the correction, the gains (feature `studio`).
    Studio(StudioArgs),
    /// The software rig: three SGPs at 1 kHz in real time over UDP (docs/protocol.md).
    RigEmulator(RigEmulatorArgs),
}

#[derive(clap::Args, Debug)]
pub struct RigEmulatorArgs {
    /// Address to receive commands on (loopback by default).
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub bind: std::net::SocketAddr,
    /// The host: telemetry goes there, and commands are taken only from there.
    #[arg(long, default_value = "127.0.0.1:9871")]
    pub peer: std::net::SocketAddr,
    /// Seconds to run (real time).
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Probability of dropping a telemetry datagram.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Probability of sending one after the next (reordering).
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// Probability of sending one twice.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Extra delay of every datagram (microseconds).
    #[arg(long, default_value_t = 0)]
    pub delay_us: u64,
    /// A potentiometer channel (0-17) that keeps its first reading.
    #[arg(long)]
    pub frozen_stroke: Option<usize>,
    /// A potentiometer channel with uniform noise, as CHANNEL:MM.
    #[arg(long)]
    pub noisy_stroke: Option<String>,
    /// A calibration file instead of assets/rig/calibration.toml.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(clap::Args, Debug)]
pub struct StudioArgs {
    /// A study file (patient, run, gains) to open [default: run B, MRAIC, the shipped patient].
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// Save a screenshot of the window to this PNG and exit.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// With --screenshot: frames drawn after the first run arrived before the screenshot.
    #[arg(long, default_value_t = 3)]
    pub exit_after_frames: u64,
    #[arg(long, default_value_t = 1600.0)]
    pub width: f32,
    #[arg(long, default_value_t = 1000.0)]
    pub height: f32,
    /// Start on the live rig: connect at once (the study's addresses, or --bind / --rig).
    #[arg(long)]
    pub live: bool,
    /// With --live: the host's address, udp://HOST:PORT or HOST:PORT [default: the study's,
    /// udp://127.0.0.1:9871].
    #[arg(long)]
    pub bind: Option<String>,
    /// With --live: the rig's address [default: the study's, udp://127.0.0.1:9870].
    #[arg(long)]
    pub rig: Option<String>,
}

#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    #[command(flatten)]
    pub spec: RunArgs,
    /// The recording to write.
    #[arg(long)]
    pub rrd: PathBuf,
    /// Frames rendered offscreen by the project's renderer, spread over the run (0: none).
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// The torso scan, in the patient frame [default: the shipped synthetic patient].
    #[arg(long, requires = "landmarks")]
    pub scan: Option<PathBuf>,
    /// Its `*.landmarks.json`.
    #[arg(long, requires = "scan")]
    pub landmarks: Option<PathBuf>,
    /// Also write the rendered frames as PNG files into this folder.
    #[arg(long)]
    pub png_dir: Option<PathBuf>,
    /// Record the live rig instead of a simulation: `udp://ADDR` is the host's address
    /// (loopback by default, e.g. udp://127.0.0.1:9871).
    #[arg(long)]
    pub source: Option<String>,
    /// The rig's address: commands go there and telemetry is taken only from there.
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub rig: std::net::SocketAddr,
    /// Seconds of live data to record.
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
}

#[derive(clap::Args, Debug)]
pub struct RingsArgs {
    /// The torso scan (STL, OBJ or PLY).
    #[arg(long)]
    pub scan: PathBuf,
    /// Its `*.landmarks.json`.
    #[arg(long)]
    pub landmarks: PathBuf,
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Tissue clearance between the torso and the rings (mm).
    #[arg(long, default_value_t = 5.0)]
    pub clearance_mm: f64,
    /// The scan's units, instead of detecting them.
    #[arg(long, value_enum)]
    pub units: Option<UnitsChoice>,
    /// The scan and landmarks are in the scanner's frame: place them in the patient frame
    /// (origin S1, z towards C7, x anterior) before fitting.
    #[arg(long)]
    pub place: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UnitsChoice {
    M,
    Mm,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PatientChoice {
    /// A right thoracic single curve, T4-T11 (the shipped default).
    RightThoracic,
    /// A right thoracic curve over a left lumbar one.
    DoubleCurve,
}

#[derive(clap::Args, Debug)]
pub struct SynthesizeArgs {
    #[arg(long, value_enum, default_value = "right-thoracic")]
    pub patient: PatientChoice,
    /// The single curve's Cobb angle (deg) [default: 35].
    #[arg(long)]
    pub cobb: Option<f64>,
    #[arg(long, default_value = "scans")]
    pub out_dir: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct CobbArgs {
    /// A `*.landmarks.json` file.
    #[arg(long)]
    pub landmarks: PathBuf,
    /// A TOML file of ring moves: `[T7] translation = [x, y, z]` (m, patient frame), optionally
    /// `rotation = [a, b, g]` (rad) about `centre = [x, y, z]`; the vertebra follows its ring.
    #[arg(long)]
    pub pose_file: Option<PathBuf>,
}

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
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerChoice {
    /// Impedance control, eq 24.
    Ic,
    /// Model reference adaptive impedance control, eqs 31-46.
    Mraic,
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
    #[arg(long, value_enum)]
    pub controller: ControllerChoice,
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
    pub fn request(&self) -> Result<crate::sim::request::RunRequest, String> {
        use crate::control::kalman::KalmanForm;
        use crate::sim::request::{ControllerKind, RunRequest};
        use crate::sim::runs::{PaperRun, RunDReference};
        let run = match self.run {
            ClosedLoopRun::B => PaperRun::B,
            ClosedLoopRun::C => PaperRun::C,
            ClosedLoopRun::D => PaperRun::D,
        };
        let controller = match self.controller {
            ControllerChoice::Ic => ControllerKind::Ic,
            ControllerChoice::Mraic => ControllerKind::Mraic,
        };
        let mut req = RunRequest::new(run, controller);
        if let Some(path) = &self.trajectory {
            req.trajectory = Some(load_trajectory(path).map_err(|e| e.to_string())?);
        }
        req.seed = self.seed;
        req.dt = self.dt;
        req.substeps = self.substeps;
        req.perturbation = self.perturbation;
        req.kalman = match self.kalman {
            KalmanChoice::Shared => KalmanForm::Shared,
            KalmanChoice::PerAxis => KalmanForm::PerAxis,
        };
        req.reference = match self.reference {
            ReferenceChoice::Paper => RunDReference::Paper,
            ReferenceChoice::Eq34 => RunDReference::Eq34,
        };
        req.stop_at_contact_limit = self.contact_limit == ContactLimitChoice::Stop;
        Ok(req)
    }
}

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub spec: RunArgs,
    /// The CSV of every control tick.
    #[arg(long)]
    pub out: PathBuf,
    /// The JSON summary.
    #[arg(long)]
    pub summary: PathBuf,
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
    #[arg(long)]
    pub sgp: Option<PathBuf>,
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

/// Run the parsed command; the error is the message printed before a non-zero exit.
pub fn run(cli: Cli) -> Result<(), String> {
    let Some(command) = cli.command else {
        if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
            return Err(
                "no display for the studio; the headless mode is `scolio record --run B --controller mraic --rrd FILE.rrd` (see --help)"
                    .into(),
            );
        }
        return studio_command(&StudioArgs {
            study: None,
            screenshot: None,
            exit_after_frames: 3,
            width: 1600.0,
            height: 1000.0,
            live: false,
            bind: None,
            rig: None,
        });
    };
    match command {
        Command::InverseDynamics(args) => inverse_dynamics_command(&args),
        Command::Simulate(args) => simulate_command(&args),
        Command::Figures(args) => figures_command(&args),
        Command::Synthesize(args) => synthesize_command(&args),
        Command::Cobb(args) => cobb_command(&args),
        Command::Rings(args) => rings_command(&args),
        Command::Record(args) => record_command(&args),
        Command::Studio(args) => studio_command(&args),
        Command::RigEmulator(args) => rig_emulator_command(&args),
    }
}

fn inverse_dynamics_command(args: &InverseDynamicsArgs) -> Result<(), String> {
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
            };
            shipped_torso(name, rest).expect("every TorsoChoice names a shipped torso")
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

fn simulate_command(args: &SimulateArgs) -> Result<(), String> {
    use crate::io::csv_table::write_closed_loop;
    use crate::sim::request::run_request;
    use crate::sim::summary::Summary;

    let outcome = run_request(&args.spec.request()?)?;
    let (sc, result) = (&outcome.scenario, &outcome.result);
    write_closed_loop(&args.out, &result.samples).map_err(|e| e.to_string())?;
    let summary = Summary::of(
        result,
        &sc.name,
        &outcome.controller,
        args.spec.seed,
        outcome.reference.map(|(a, b)| (a.into(), b.into())),
    );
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
fn figures_command(args: &FiguresArgs) -> Result<(), String> {
    for path in crate::figures::write_figures(&args.out_dir, args.seed)? {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(not(feature = "figures"))]
fn figures_command(_: &FiguresArgs) -> Result<(), String> {
    Err("this build has no plotting: build with the `figures` feature (on by default)".into())
}

fn synthesize_command(args: &SynthesizeArgs) -> Result<(), String> {
    use crate::io::landmarks::write_landmarks;
    use crate::io::mesh_io::write_ply;
    use crate::patient::spine::Spine;
    use crate::patient::synthetic::{CurveShape, SyntheticPatient, generate};

    let mut patient = match args.patient {
        PatientChoice::RightThoracic => SyntheticPatient::right_thoracic(),
        PatientChoice::DoubleCurve => SyntheticPatient::double_curve(),
    };
    if let Some(cobb) = args.cobb {
        if !(cobb.is_finite() && (0.0..=90.0).contains(&cobb)) {
            return Err(format!("--cobb must be within 0..90 deg, got {cobb}"));
        }
        match &mut patient.curve {
            CurveShape::Single { cobb_deg, .. } => *cobb_deg = cobb,
            CurveShape::Double { .. } => return Err("--cobb sets a single curve's angle".into()),
        }
    }
    let stem = match patient.curve {
        CurveShape::Single { cobb_deg, .. } => format!("synthetic_right_thoracic_{cobb_deg:.0}deg"),
        CurveShape::Double { .. } => "synthetic_double_curve".to_string(),
    };
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: {e}", args.out_dir.display()))?;
    let mut g = generate(&patient);
    g.surface.compute_normals();
    let spine = Spine::new(g.vertebrae.iter().map(|v| v.1).collect()).map_err(|e| e.to_string())?;
    let measured = spine.major_curve(1.0).map(|c| c.cobb_deg);
    let ply = args.out_dir.join(format!("{stem}.ply"));
    let json = args.out_dir.join(format!("{stem}.landmarks.json"));
    write_ply(
        &ply,
        &g.surface,
        &[
            "SYNTHETIC patient made by scolio-studio (not a real scan)",
            &patient.name,
            "units m; frame: patient, x anterior, y left, z superior, origin S1",
        ],
    )
    .map_err(|e| e.to_string())?;
    let generator = serde_json::json!({
        "tool": "scolio synthesize",
        "curve": format!("{:?}", patient.curve),
        "spine_length_m": patient.spine_length,
        "rib_hump_m": patient.rib_hump,
        "shoulder_asymmetry_m": patient.shoulder_asymmetry,
        "waist_asymmetry_m": patient.waist_asymmetry,
        "rows": patient.rows,
        "columns": patient.columns,
    });
    write_landmarks(
        &json,
        &format!("SYNTHETIC: {}", patient.name),
        true,
        &g.vertebrae,
        measured,
        Some(generator),
    )
    .map_err(|e| e.to_string())?;
    eprintln!(
        "wrote {} ({} triangles) and {} (Cobb {:.2} deg)",
        ply.display(),
        g.surface.triangles.len(),
        json.display(),
        measured.unwrap_or(0.0)
    );
    Ok(())
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DrivenMove {
    /// The ring's translation (m, patient frame).
    translation: toml::Spanned<[f64; 3]>,
    /// The ring's rotation, fixed-axis X-Y-Z angles (rad), about `centre`.
    #[serde(default)]
    rotation: Option<toml::Spanned<[f64; 3]>>,
    /// The ring's centre (m, patient frame) [default: the vertebra, which then only translates].
    #[serde(default)]
    centre: Option<toml::Spanned<[f64; 3]>>,
}

fn cobb_command(args: &CobbArgs) -> Result<(), String> {
    use crate::io::landmarks::load_landmarks;
    use crate::patient::spine::{Spine, VERTEBRAE};

    let lm = load_landmarks(&args.landmarks).map_err(|e| e.to_string())?;
    let describe = |label: &str, spine: &Spine| {
        match spine.major_curve(1.0) {
            Some(c) => println!(
                "{label}: Cobb {:.1} deg, {} to {}, apex {} ({:.1} mm to the {})",
                c.cobb_deg,
                c.upper_end,
                c.lower_end,
                c.apex,
                c.apex_offset.abs() * 1e3,
                if c.apex_offset < 0.0 { "right" } else { "left" }
            ),
            None => println!("{label}: no coronal curve of 1 deg or more"),
        }
        for c in spine.curves(1.0) {
            println!(
                "  curve {} to {}: {:.1} deg, apex {}",
                c.upper_end, c.lower_end, c.cobb_deg, c.apex
            );
        }
    };
    describe("before", &lm.spine);
    let Some(path) = &args.pose_file else {
        return Ok(());
    };
    let text = crate::io::read_text(path).map_err(|e| e.to_string())?;
    let src = crate::io::Source { path, text: &text };
    let moves: std::collections::BTreeMap<String, DrivenMove> =
        src.parse().map_err(|e| e.to_string())?;
    let mut driven = Vec::new();
    for (name, m) in &moves {
        let Some(i) = VERTEBRAE.iter().position(|v| v == name) else {
            return Err(src
                .error(
                    Some(m.translation.span()),
                    name,
                    "not a vertebra from C7 to S1",
                )
                .to_string());
        };
        if !["T11", "T7", "T4"].contains(&name.as_str()) {
            return Err(src
                .error(
                    Some(m.translation.span()),
                    name,
                    "only T11, T7 and T4 are driven by rings",
                )
                .to_string());
        }
        use crate::model::pose::{Pose, Vec3};
        let finite = |v: &toml::Spanned<[f64; 3]>, key: &str| {
            src.finite3(v, &format!("{name}.{key}"))
                .map(Vec3::from)
                .map_err(|e| e.to_string())
        };
        let t = finite(&m.translation, "translation")?;
        let r = m
            .rotation
            .as_ref()
            .map(|v| finite(v, "rotation"))
            .transpose()?
            .unwrap_or_default();
        let vertebra = lm.spine.centres[i];
        let c = m
            .centre
            .as_ref()
            .map(|v| finite(v, "centre"))
            .transpose()?
            .unwrap_or(vertebra);
        // The vertebra follows its ring: v' = c + t + R (v - c).
        let ring = Pose::from_xyz_angles(&[0.0, 0.0, 0.0, r.x, r.y, r.z]);
        driven.push((VERTEBRAE[i], c + t + ring.rotation * (vertebra - c)));
    }
    // Vertebrae not in the file stay where they are.
    for name in ["T11", "T7", "T4"] {
        if !driven.iter().any(|(n, _)| *n == name) {
            let i = VERTEBRAE.iter().position(|v| *v == name).unwrap();
            driven.push((VERTEBRAE[i], lm.spine.centres[i]));
        }
    }
    let after = lm.spine.corrected(&driven).map_err(|e| e.to_string())?;
    describe("after", &after);
    Ok(())
}

fn rings_command(args: &RingsArgs) -> Result<(), String> {
    use crate::io::landmarks::load_landmarks;
    use crate::io::mesh_io::{load_mesh, write_stl};
    use crate::io::sgp_toml::write_sgp;
    use crate::patient::rings::{
        RingSettings, build_rings, derive_sgp, pad_gaps, pads_torso_toml, parry_mesh,
        patient_frame, place_in_patient_frame,
    };

    use crate::io::mesh_io::Units;
    let units = args.units.map(|u| match u {
        UnitsChoice::M => Units::Metres,
        UnitsChoice::Mm => Units::Millimetres,
    });
    let mut scan = load_mesh(&args.scan, units).map_err(|e| e.to_string())?;
    for w in &scan.warnings {
        eprintln!("warning: {}: {w}", args.scan.display());
    }
    let mut lm = load_landmarks(&args.landmarks).map_err(|e| e.to_string())?;
    if args.place {
        let frame = patient_frame(&scan.mesh, &lm.spine).map_err(|e| e.to_string())?;
        lm.spine =
            place_in_patient_frame(&mut scan.mesh, &lm.spine, &frame).map_err(|e| e.to_string())?;
        eprintln!(
            "placed in the patient frame: origin (S1) at [{:.1}, {:.1}, {:.1}] mm of the scan's frame, turned by {:.2} deg",
            frame.position.x * 1e3,
            frame.position.y * 1e3,
            frame.position.z * 1e3,
            frame.rotation.angle().to_degrees()
        );
    }
    let settings = RingSettings {
        clearance: args.clearance_mm * 1e-3,
        ..RingSettings::default()
    };
    let rings = build_rings(&scan.mesh, &lm.spine, &settings).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: {e}", args.out_dir.display()))?;
    let parry = parry_mesh(&scan.mesh)?;
    println!("ring   z (mm)  width x depth (mm)  mass (g)  pad gaps (mm)            file");
    for r in &rings {
        let (lo, hi) = r.mesh.bounds();
        let file = args.out_dir.join(format!("ring_{}.stl", r.level));
        write_stl(&file, &r.mesh, 1000.0).map_err(|e| e.to_string())?;
        let gaps = pad_gaps(&parry, r)
            .map(|g| format!("{:.1}", g * 1e3))
            .join(" ");
        let pads = args.out_dir.join(format!("pads_{}.toml", r.level));
        // Per pad a third of the section 5.1 spring, as assets/torso/six_pads.toml.
        std::fs::write(&pads, pads_torso_toml(r, 3866.5 / 3.0, 100.0 / 3.0, 0.09))
            .map_err(|e| format!("{}: {e}", pads.display()))?;
        println!(
            "{:<6} {:>6.1}  {:>7.1} x {:<7.1}   {:>7.1}  {:<24} {}",
            r.level,
            r.z * 1e3,
            (hi.y - lo.y) * 1e3,
            (hi.x - lo.x) * 1e3,
            r.mass * 1e3,
            gaps,
            file.display()
        );
    }
    let source = format!("rings fitted to {} by scolio rings", args.scan.display());
    let table1 = crate::io::sgp_toml::paper_sgp2();
    println!("\nSGP     rest limb lengths (mm)                    stroke window each (mm)   file");
    for (k, name) in [(0, "SGP1"), (1, "SGP2 (derived)"), (2, "SGP3")] {
        let (sgp, rest) = derive_sgp(name, &rings[k], &rings[k + 1], &table1, &source);
        sgp.validate().map_err(|e| e.to_string())?;
        let file = args.out_dir.join(format!(
            "{}.toml",
            name.to_lowercase().replace(" (derived)", "_derived")
        ));
        write_sgp(&file, &sgp).map_err(|e| e.to_string())?;
        let lengths: Vec<String> = (0..6)
            .map(|i| {
                format!(
                    "{:.1}",
                    (rest + sgp.platform_joints[i] - sgp.base_joints[i]).norm() * 1e3
                )
            })
            .collect();
        println!(
            "{:<15} {:<40} +-{:.0}                     {}",
            name,
            lengths.join(" "),
            sgp.actuator.stroke * 500.0,
            file.display()
        );
        if k == 1 {
            let da: f64 = (0..6)
                .map(|i| (sgp.base_joints[i] - table1.base_joints[i]).norm())
                .fold(0.0, f64::max);
            let db: f64 = (0..6)
                .map(|i| (sgp.platform_joints[i] - table1.platform_joints[i]).norm())
                .fold(0.0, f64::max);
            println!(
                "  vs Table 1: largest joint difference a_i {:.1} mm, b_i {:.1} mm; platform mass {:.3} kg vs {:.3} kg (the paper's runs keep Table 1)",
                da * 1e3,
                db * 1e3,
                sgp.platform_mass,
                table1.platform_mass
            );
        }
    }
    Ok(())
}

/// The shipped file `rel` (relative to the repository), found from the working directory or
/// from the source tree the binary was built from.
pub fn shipped(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        here
    } else {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
    }
}

#[cfg(feature = "record")]
fn record_command(args: &RecordArgs) -> Result<(), String> {
    use crate::record::{RecordOptions, record};
    use crate::scene::{DEFAULT_LANDMARKS, DEFAULT_SCAN, load_patient, scene_of_run};
    let t0 = std::time::Instant::now();
    let (scan, landmarks) = match (&args.scan, &args.landmarks) {
        (Some(s), Some(l)) => (s.clone(), l.clone()),
        _ => (shipped(DEFAULT_SCAN), shipped(DEFAULT_LANDMARKS)),
    };
    let patient = load_patient(&scan, &landmarks)?;
    let (outcome, scene) = match &args.source {
        None => {
            let outcome = crate::sim::request::run_request(&args.spec.request()?)?;
            let scene = scene_of_run(&patient, &outcome);
            (outcome, scene)
        }
        Some(source) => {
            let (outcome, frames) = live_outcome(source, args)?;
            let scene = crate::scene::scene_of_live(&patient, &frames, &args.rig.to_string());
            (outcome, scene)
        }
    };
    let options = RecordOptions {
        frames: args.frames,
        width: args.width,
        height: args.height,
        png_dir: args.png_dir.clone(),
        ..RecordOptions::default()
    };
    let report = record(&args.rrd, &scene, &outcome, &options)?;
    match (&report.adapter, &report.no_images) {
        (Some(a), _) => eprintln!("renderer: {a}"),
        (None, Some(why)) => eprintln!("warning: no rendered frames in the recording: {why}"),
        _ => {}
    }
    eprintln!(
        "{} with {}: {} samples and {} frames ({}x{}) written to {} in {:.2} s (data {:.2} s, frames {:.2} s)",
        outcome.scenario.name,
        outcome.controller,
        report.samples,
        report.frames_rendered,
        args.width,
        args.height,
        args.rrd.display(),
        t0.elapsed().as_secs_f64(),
        report.data_s,
        report.render_s,
    );
    if let Some(e) = &outcome.result.error {
        eprintln!("note: the run stopped early: {e}");
    }
    Ok(())
}

#[cfg(not(feature = "record"))]
fn record_command(_: &RecordArgs) -> Result<(), String> {
    Err("this build has no recorder: build with the `record` feature (on by default)".into())
}

#[cfg(feature = "studio")]
fn studio_command(args: &StudioArgs) -> Result<(), String> {
    crate::studio::run(crate::studio::StudioOptions {
        study: args.study.clone(),
        screenshot: args.screenshot.clone(),
        exit_after_frames: args.exit_after_frames,
        width: args.width,
        height: args.height,
        live: args.live.then(|| (args.bind.clone(), args.rig.clone())),
    })
}

#[cfg(not(feature = "studio"))]
fn studio_command(_: &StudioArgs) -> Result<(), String> {
    Err("this build has no studio: build with the `studio` feature (on by default)".into())
}

fn rig_emulator_command(args: &RigEmulatorArgs) -> Result<(), String> {
    use crate::rig::emulator::{LinkFaults, RigSim, SensorFaults, run};
    let p = |name: &str, v: f64| {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(format!("--{name} {v} is not a probability in [0, 1]"))
        }
    };
    let faults = LinkFaults {
        loss: p("loss", args.loss)?,
        reorder: p("reorder", args.reorder)?,
        duplicate: p("duplicate", args.duplicate)?,
        delay_us: args.delay_us,
    };
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {} must be positive", args.duration));
    }
    let channel = |c: usize| {
        if c < crate::rig::protocol::CHANNELS {
            Ok(c)
        } else {
            Err(format!("channel {c} is not 0..17"))
        }
    };
    let noisy = match &args.noisy_stroke {
        None => None,
        Some(s) => {
            let (c, a) = s
                .split_once(':')
                .ok_or(format!("--noisy-stroke {s}: expected CHANNEL:MM"))?;
            let c = c
                .parse()
                .map_err(|_| format!("--noisy-stroke {s}: bad channel"))?;
            let a: f64 = a
                .parse()
                .map_err(|_| format!("--noisy-stroke {s}: bad amplitude"))?;
            Some((channel(c)?, a))
        }
    };
    let mut rig = RigSim::new(args.seed);
    if let Some(path) = &args.calibration {
        rig.calibration = crate::rig::calibration::Calibration::load(path)?;
    }
    rig.faults = SensorFaults {
        frozen_stroke: args.frozen_stroke.map(channel).transpose()?,
        noisy_stroke: noisy,
    };
    let socket = std::net::UdpSocket::bind(args.bind)
        .map_err(|e| format!("cannot bind {}: {e}", args.bind))?;
    eprintln!(
        "rig emulator on {} for {} s, telemetry to {} at 1 kHz",
        args.bind, args.duration, args.peer
    );
    let report = run(&socket, args.peer, &mut rig, faults, args.duration)
        .map_err(|e| format!("rig emulator: {e}"))?;
    eprintln!(
        "{} ticks; {} datagrams sent, {} dropped, {} reordered, {} duplicated; {} commands applied, {} refused{}",
        report.ticks,
        report.sent,
        report.dropped,
        report.reordered,
        report.duplicated,
        report.commands,
        report.refused,
        report
            .watchdog_at_us
            .map(|t| format!("; watchdog tripped at {:.3} s", t as f64 * 1e-6))
            .unwrap_or_default()
    );
    Ok(())
}

/// A live session with the rig, as the outcome of a run (so the plots and the recorder take it)
/// and its frames (the scene of all three SGPs).
#[cfg(feature = "record")]
fn live_outcome(
    source: &str,
    args: &RecordArgs,
) -> Result<
    (
        crate::sim::request::RunOutcome,
        Vec<crate::rig::host::LiveFrame>,
    ),
    String,
> {
    use crate::rig::protocol::{ControllerId, Target};
    let bind: std::net::SocketAddr = source
        .strip_prefix("udp://")
        .ok_or(format!("--source {source}: expected udp://ADDRESS:PORT"))?
        .parse()
        .map_err(|e| format!("--source {source}: {e}"))?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!("--duration {} must be positive", args.duration));
    }
    let controller = match args.spec.controller {
        ControllerChoice::Ic => ControllerId::Ic,
        ControllerChoice::Mraic => ControllerId::Mraic,
    };
    // The run's motion for SGP2 (its end point relative to rest), SGP1 and SGP3 held at rest.
    let req = args.spec.request()?;
    let run = crate::sim::runs::trajectory(req.run);
    let end = run.sample(run.duration()).chi;
    let q0 = crate::model::trajectory::PAPER_Q0;
    let rest = Target {
        pose: [0.0; 6],
        duration_s: 1.0,
    };
    let sgp2 = Target {
        pose: std::array::from_fn(|i| (end[i] - q0[i]) as f32),
        duration_s: 1.0,
    };
    eprintln!(
        "live: {} s from the rig at {} (host {bind})",
        args.duration, args.rig
    );
    let live = crate::rig::host::run_live(
        bind,
        args.rig,
        controller,
        [rest, sgp2, rest],
        args.duration,
    )?;
    let s = &live.stats;
    eprintln!(
        "live: {} telemetry messages, {} lost, {} reordered, {} duplicates, {} malformed, {} from other addresses; {} poses not solved",
        s.accepted,
        s.lost,
        s.reordered,
        s.duplicates,
        s.malformed(),
        s.from_other_peer,
        live.fk_failures
    );
    if live.frames.is_empty() {
        return Err(format!(
            "no telemetry from the rig at {} in {} s",
            args.rig, args.duration
        ));
    }
    let outcome =
        crate::rig::host::outcome_of_live(live.samples(), &args.rig.to_string(), controller);
    Ok((outcome, live.frames))
}
