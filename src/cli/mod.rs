//! The `scolio` command line: thin wrappers that load files, call the library and report.
//! One file per responsibility: `engine` (inverse dynamics, simulate, figures), `patient`
//! (synthesize, cobb, rings), `live` (record, studio, rig-emulator); this file parses and
//! dispatches.

#[cfg(feature = "clinic")]
mod clinic;
mod engine;
mod live;
mod patient;
mod plan;
mod sweep;

pub use engine::*;
pub use live::*;
pub use patient::*;
pub use plan::*;
pub use sweep::*;

use engine::{figures_command, inverse_dynamics_command, simulate_command};
use live::{record_command, rig_command, rig_emulator_command, studio_command};
use patient::{cobb_command, rings_command, synthesize_command};

use clap::{Parser, Subcommand};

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
    /// Actuator forces for a desired motion (eq 1 solved for tau) of one SGP, or with --machine of
    /// the whole machine (18 forces, coupled), written as CSV.
    InverseDynamics(InverseDynamicsArgs),
    /// Closed-loop interaction control (IC or MRAIC) of one SGP on one of the paper's runs, or with
    /// --machine of the whole machine (run M, or B-D with SGP1 and SGP3 held).
    Simulate(Box<SimulateArgs>),
    /// The paper's figures 8-15 redrawn from our runs B and C, as PNG (feature `figures`).
    Figures(FiguresArgs),
    /// Generate a synthetic patient: the torso surface (binary PLY) and its landmarks (JSON).
    Synthesize(SynthesizeArgs),
    /// The coronal Cobb angle from a landmark file, before and, given driven-vertebra moves, after.
    Cobb(CobbArgs),
    /// Fit the four rings to a scan: ring STLs (mm) and the derived SGP TOMLs, with a summary.
    Rings(RingsArgs),
    /// A run on the patient as a Rerun recording (.rrd): meshes, motion, plots, rendered frames.
    Record(Box<RecordArgs>),
    /// The interactive studio: the patient, the correction, the gains (feature `studio`).
    Studio(StudioArgs),
    /// The software rig: the whole machine at 1 kHz in real time over UDP (docs/protocol.md).
    RigEmulator(RigEmulatorArgs),
    /// The rig link's pairing: `scolio rig pair --out FILE` makes the key both ends are given.
    Rig(RigArgs),
    /// Correction plans: from a target Cobb angle (or vertebra moves) to checked sessions
    /// (docs/plans.md).
    Plan(PlanArgs),
    /// A checked plan's folder in a browser: the report beside Rerun's web viewer playing each
    /// session (feature `web`; nothing to install, nothing downloaded).
    Serve(ServeArgs),
    /// Sweeps: thousands of runs across model error, noise, gains, torso and contact, one
    /// Parquet row each, on every core or as shards of a cluster job (docs/sweeps.md).
    Sweep(SweepArgs),
    /// The clinic's records: patients under pseudonymous codes, follow-up radiographs, the audit
    /// trail, in a SQLite file (feature `clinic`; docs/clinic.md).
    #[cfg(feature = "clinic")]
    Clinic(clinic::ClinicArgs),
}

/// Run the parsed command: the exit code (0, or 3 for a plan that is not feasible), or the
/// message printed before exit code 1.
pub fn run(cli: Cli) -> Result<u8, String> {
    match cli.command {
        Some(Command::Plan(args)) => plan::plan_command(&args),
        command => run_command(command).map(|()| 0),
    }
}

fn run_command(command: Option<Command>) -> Result<(), String> {
    let cli = Cli { command };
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
            sweep: None,
            link: LinkArgs::default(),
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
        Command::Rig(args) => rig_command(&args),
        Command::Plan(args) => plan::plan_command(&args).map(|_| ()),
        Command::Serve(args) => plan::serve_command(&args),
        Command::Sweep(args) => sweep::sweep_command(&args),
        #[cfg(feature = "clinic")]
        Command::Clinic(args) => clinic::clinic_command(&args),
    }
}

pub use crate::io::shipped;
