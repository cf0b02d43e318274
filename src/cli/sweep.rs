//! `scolio sweep` (docs/sweeps.md): run a sweep spec into a Parquet table (one shard of it, on
//! every core), merge the shards, and report on a table.

use crate::sweep::{Shard, file::load_sweep, report, table};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep spec (TOML, docs/sweeps.md), e.g. assets/sweeps/run_b_seeds.toml.
    #[arg(required = true)]
    pub spec: Option<PathBuf>,
    /// The Parquet table to write (one row per run).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Run only the K-th of N disjoint parts (1 <= K <= N), e.g. a Slurm array task's
    /// $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT; join them with `scolio sweep merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Worker threads [default: every core].
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(clap::Subcommand, Debug)]
pub enum SweepCommand {
    /// Join the shards of one sweep into one table, in run order.
    Merge(SweepMergeArgs),
    /// The distribution of each metric, the shares over the limits, the parameters that
    /// matter (rank correlation), the paper's claims per seed: report.json and PNG figures.
    Report(SweepReportArgs),
}

#[derive(clap::Args, Debug)]
pub struct SweepMergeArgs {
    /// The parts (any order).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    /// Accept missing runs (the table then says how many it holds of how many).
    #[arg(long)]
    pub partial: bool,
}

#[derive(clap::Args, Debug)]
pub struct SweepReportArgs {
    pub table: PathBuf,
    #[arg(long)]
    pub out_dir: PathBuf,
}

pub(super) fn sweep_command(args: &SweepArgs) -> Result<(), String> {
    match &args.command {
        Some(SweepCommand::Merge(m)) => {
            let meta = table::merge(&m.parts, &m.out, m.partial)?;
            println!(
                "{}: {} of {} runs of \"{}\" from {} parts",
                m.out.display(),
                meta.rows,
                meta.total_runs,
                meta.name,
                m.parts.len()
            );
            Ok(())
        }
        Some(SweepCommand::Report(r)) => {
            let written = report::write_report(&r.table, &r.out_dir)?;
            for p in written {
                println!("{}", p.display());
            }
            Ok(())
        }
        None => {
            let (Some(spec), Some(out)) = (&args.spec, &args.out) else {
                unreachable!("clap requires SPEC and --out without a subcommand")
            };
            let sweep = load_sweep(spec).map_err(|e| e.to_string())?;
            let shard = match &args.shard {
                Some(s) => Shard::parse(s)?,
                None => Shard::ALL,
            };
            let total = sweep.total_runs();
            let range = shard.range(total);
            if !args.quiet {
                eprintln!(
                    "{}: {} of {} runs ({}), {}",
                    sweep.name,
                    range.end - range.start,
                    total,
                    sweep.base.label(),
                    if shard == Shard::ALL {
                        "the whole sweep".to_string()
                    } else {
                        format!("shard {}/{}", shard.k, shard.n)
                    }
                );
            }
            let started = std::time::Instant::now();
            let mut last = started;
            let quiet = args.quiet;
            let mut progress = |done: u64, of: u64| {
                if !quiet && (last.elapsed().as_secs_f64() > 2.0 || done == of) {
                    last = std::time::Instant::now();
                    eprintln!(
                        "  {done}/{of} runs, {:.1} s",
                        started.elapsed().as_secs_f64()
                    );
                }
            };
            let outcome = crate::sweep::run(&sweep, out, shard, args.threads, &mut progress)?;
            println!(
                "{}: {} runs in {:.1} s ({:.2} ms a run), {} stopped early",
                out.display(),
                outcome.meta.rows,
                outcome.wall_time_s,
                outcome.wall_time_s * 1e3 / outcome.meta.rows.max(1) as f64,
                outcome.stopped
            );
            Ok(())
        }
    }
}
