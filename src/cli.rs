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
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Actuator forces for a desired motion of one SGP (eq 1 solved for tau), written as CSV.
    InverseDynamics(InverseDynamicsArgs),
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
    match cli.command {
        Command::InverseDynamics(args) => inverse_dynamics_command(&args),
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
