//! Sweeps (docs/sweeps.md): thousands of closed-loop runs across the model error, the noise, the
//! gains, the torso and the contact, each one a row of a Parquet table.
//!
//! A sweep is a base run (a paper run on SGP2, a machine run, or a correction plan's session),
//! its settings, and the dimensions that vary. Run `i` of a sweep is a pure function of the
//! spec and `i` ([`Sweep::point`]): grid points by mixed radix, random and Latin-hypercube
//! points from a counter-based generator and a keyed permutation, so that no design is held in
//! memory, any subset of the runs can be computed anywhere, and the same spec gives the same
//! rows however it is sharded or threaded.
//!
//! - `file.rs`: the sweep TOML (format version, file/line/key errors)
//! - `run.rs`: one run of a point and the metrics of its row
//! - `table.rs`: the row schema, the streaming Parquet writer, the reader, shards and merge
//! - `report.rs`: the distribution of each metric, the shares over the limits, rank
//!   correlations, the paper's claims per seed, as JSON and PNG figures

pub mod file;
pub mod report;
pub mod run;
pub mod table;

use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::{Exoskeleton, MachineTrajectory};
use crate::model::trajectory::Trajectory;
use crate::sim::machine_runs::MachineRun;
use crate::sim::noise::SplitMix64;
use crate::sim::runs::PaperRun;

/// The sweep format this build reads.
pub const FORMAT: u32 = 1;

/// What every run of a sweep starts from.
#[derive(Clone, Debug)]
pub enum Base {
    /// A paper run on SGP2 alone (B, C, D), optionally on another trajectory.
    Paper {
        run: PaperRun,
        trajectory: Option<Trajectory>,
        /// The trajectory's file, as the spec names it (resolved).
        trajectory_file: Option<std::path::PathBuf>,
    },
    /// A machine run (M, or B-D as SGP2's motion) on a machine and its coupled torso.
    Machine {
        run: MachineRun,
        machine: Box<Exoskeleton>,
        torso: Option<Box<CoupledTorso>>,
        /// Run M's correction fraction.
        correction: f64,
        /// The machine's file (resolved); `None`: the shipped machine.
        machine_file: Option<std::path::PathBuf>,
    },
    /// Session `session` (0-based) of a correction plan, on the plan's machine and torso.
    Session {
        plan: String,
        session: usize,
        machine: Box<Exoskeleton>,
        torso: Box<CoupledTorso>,
        trajectory: Box<MachineTrajectory>,
    },
}

impl Base {
    pub fn is_machine(&self) -> bool {
        !matches!(self, Self::Paper { .. })
    }

    /// The base as the report and the row metadata name it (`run B`, `machine run M`, ...).
    pub fn label(&self) -> String {
        match self {
            Self::Paper {
                run, trajectory, ..
            } => format!(
                "run {run:?}{}",
                if trajectory.is_some() {
                    " (own trajectory)"
                } else {
                    ""
                }
            ),
            Self::Machine { run, .. } => match run {
                MachineRun::M => "machine run M".into(),
                MachineRun::Paper(r) => format!("machine run {r:?}"),
            },
            Self::Session { plan, session, .. } => {
                format!("plan {plan}, session {}", session + 1)
            }
        }
    }
}

/// The settings every run shares unless a dimension varies them.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The controller and its design (the machine's coupled computed torque for `ic-coupled`,
    /// `mraic-coupled`), seed, period (`None` keeps the base's), model error, noise and limit of
    /// every run, before a dimension varies them.
    pub run: crate::sim::settings::RunSettings,
    /// Gains set on every run before the varied ones (by the controller's names).
    pub gains: Vec<(String, f64)>,
}

/// What a dimension varies.
#[derive(Clone, Debug, PartialEq)]
pub enum Parameter {
    /// The run's seed: noise and model perturbation.
    Seed,
    /// Both fractions of the model error (kinematic and inertial).
    Perturbation,
    KinematicPerturbation,
    InertialPerturbation,
    NoiseScale,
    /// Factor on the environment's stiffness (the plane's Ke, the torso's pads and spine).
    TorsoStiffnessScale,
    TorsoDampingScale,
    /// The run-B plane moved along its normal (mm).
    ContactOffsetMm,
    /// The control law by name (`ic`, `mraic`, and on the machine `ic-coupled`,
    /// `mraic-coupled`).
    Controller,
    /// A controller gain by its name (`kd_x`; on the machine `sgp2/kd_x` for one SGP, `kd_x`
    /// for all three).
    Gain(String),
}

/// The named parameters (gains are any other name).
pub const PARAMETERS: [(&str, Parameter); 9] = [
    ("seed", Parameter::Seed),
    ("perturbation", Parameter::Perturbation),
    ("kinematic_perturbation", Parameter::KinematicPerturbation),
    ("inertial_perturbation", Parameter::InertialPerturbation),
    ("noise_scale", Parameter::NoiseScale),
    ("torso_stiffness_scale", Parameter::TorsoStiffnessScale),
    ("torso_damping_scale", Parameter::TorsoDampingScale),
    ("contact_offset_mm", Parameter::ContactOffsetMm),
    ("controller", Parameter::Controller),
];

/// The values a dimension takes.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// These numbers.
    List(Vec<f64>),
    /// These names (the controller).
    Labels(Vec<String>),
    /// From `lo` to `hi`, uniformly or in log scale; a grid takes `steps` values across it
    /// (ends included), random and Latin-hypercube sampling any value in it.
    Range {
        lo: f64,
        hi: f64,
        log: bool,
        steps: Option<u64>,
    },
    /// Seeds `from`, `from + 1`, ... (`count` of them); crossed with every design point.
    Seeds { from: u64, count: u64 },
}

impl Values {
    /// How many discrete values (a range without steps has none).
    fn discrete(&self) -> Option<u64> {
        match self {
            Self::List(v) => Some(v.len() as u64),
            Self::Labels(v) => Some(v.len() as u64),
            Self::Range { steps, .. } => *steps,
            Self::Seeds { count, .. } => Some(*count),
        }
    }

    /// The j-th discrete value.
    fn at(&self, j: u64) -> Value {
        match self {
            Self::List(v) => Value::Number(v[j as usize]),
            Self::Labels(_) => Value::Label(j as usize),
            Self::Range { lo, hi, log, steps } => {
                let n = steps.unwrap_or(1).max(1);
                let u = if n == 1 {
                    0.0
                } else {
                    j as f64 / (n - 1) as f64
                };
                Value::Number(interpolate(*lo, *hi, *log, u))
            }
            Self::Seeds { from, .. } => Value::Seed(from + j),
        }
    }
}

fn interpolate(lo: f64, hi: f64, log: bool, u: f64) -> f64 {
    if log {
        (lo.ln() + u * (hi.ln() - lo.ln())).exp()
    } else {
        lo + u * (hi - lo)
    }
}

/// One varied parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Dimension {
    /// Its name in the file and its column in the table.
    pub name: String,
    pub parameter: Parameter,
    pub values: Values,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Every combination of every dimension's values (the last dimension varies fastest).
    Grid,
    /// `points` design points, each value drawn uniformly.
    Random,
    /// `points` design points, each dimension's range cut into `points` equal strata and each
    /// stratum used once (McKay, Beckman and Conover 1979), a random point in it.
    LatinHypercube,
}

pub const METHODS: [(&str, Method); 3] = [
    ("grid", Method::Grid),
    ("random", Method::Random),
    ("latin-hypercube", Method::LatinHypercube),
];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sampling {
    pub method: Method,
    /// Design points (random and Latin hypercube).
    pub points: u64,
    /// The sampling's own seed (not the runs').
    pub seed: u64,
}

/// A value of one dimension at one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    Number(f64),
    Seed(u64),
    /// Index into the dimension's labels.
    Label(usize),
}

/// A sweep as read and checked.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub name: String,
    pub base: Base,
    pub settings: Settings,
    pub dimensions: Vec<Dimension>,
    pub sampling: Sampling,
    /// The spec's text, kept in every table it writes, and where it was read (its relative
    /// paths resolve from there).
    pub spec_text: String,
    pub spec_path: std::path::PathBuf,
}

impl Sweep {
    /// Dimensions crossed with every design point: seeds (and, in a grid, all of them).
    fn crossed(&self, d: &Dimension) -> bool {
        self.sampling.method == Method::Grid || matches!(d.values, Values::Seeds { .. })
    }

    /// The number of crossed combinations.
    fn crossed_count(&self) -> u64 {
        self.dimensions
            .iter()
            .filter(|d| self.crossed(d))
            .map(|d| d.values.discrete().unwrap_or(1))
            .product()
    }

    /// How many runs: the grid's product, or design points x seeds.
    pub fn total_runs(&self) -> u64 {
        match self.sampling.method {
            Method::Grid => self.crossed_count(),
            Method::Random | Method::LatinHypercube => self.sampling.points * self.crossed_count(),
        }
    }

    /// The values of run `i` (< `total_runs`), one per dimension.
    pub fn point(&self, i: u64) -> Vec<Value> {
        let crossed = self.crossed_count().max(1);
        let (design, mut rest) = match self.sampling.method {
            Method::Grid => (0, i),
            _ => (i / crossed, i % crossed),
        };
        let mut out = vec![Value::Number(0.0); self.dimensions.len()];
        // Mixed radix over the crossed dimensions, the last fastest.
        for (j, d) in self.dimensions.iter().enumerate().rev() {
            if self.crossed(d) {
                let n = d.values.discrete().unwrap_or(1).max(1);
                out[j] = d.values.at(rest % n);
                rest /= n;
            }
        }
        for (j, d) in self.dimensions.iter().enumerate() {
            if self.crossed(d) {
                continue;
            }
            let u = self.unit(design, j as u64);
            out[j] = match (&d.values, d.values.discrete()) {
                (Values::Range { lo, hi, log, .. }, _) => {
                    Value::Number(interpolate(*lo, *hi, *log, u))
                }
                (v, Some(n)) => v.at(((u * n as f64) as u64).min(n - 1)),
                (_, None) => unreachable!("only ranges have no discrete values"),
            };
        }
        out
    }

    /// Design point `p`'s coordinate on dimension `j`, in [0, 1): uniform (random), or a
    /// random point of the stratum the dimension's permutation gives it (Latin hypercube).
    fn unit(&self, p: u64, j: u64) -> f64 {
        let key = self.sampling.seed ^ (j + 1).wrapping_mul(0xA24B_AED4_963E_E407);
        let jitter = hash_unit(key, p);
        match self.sampling.method {
            Method::LatinHypercube => {
                let n = self.sampling.points;
                (permute(p, n, key) as f64 + jitter) / n as f64
            }
            _ => jitter,
        }
    }
}

/// A uniform number in [0, 1) from (key, counter): SplitMix64 of both.
fn hash_unit(key: u64, counter: u64) -> f64 {
    let mut g = SplitMix64::new(key ^ counter.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    g.next_u64();
    g.unit()
}

/// A permutation of 0..n keyed by `key`, evaluated at `x` without storing it: a balanced
/// Feistel network on the smallest even power of two >= n, with cycle walking back into
/// 0..n (Black and Rogaway 2002). O(1) memory whatever n.
pub fn permute(x: u64, n: u64, key: u64) -> u64 {
    debug_assert!(x < n);
    if n <= 1 {
        return 0;
    }
    let bits = (64 - (n - 1).leading_zeros()).div_ceil(2).max(1);
    let half = (1u64 << bits) - 1;
    let round = |r: u64, k: u64| {
        let mut g = SplitMix64::new(key ^ k.wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ r);
        g.next_u64() & half
    };
    let mut y = x;
    loop {
        let (mut l, mut r) = (y >> bits, y & half);
        for k in 0..4 {
            let f = round(r, k);
            (l, r) = (r, l ^ f);
        }
        y = (l << bits) | r;
        if y < n {
            return y;
        }
    }
}

/// The part of a sweep one process runs: the K-th (1-based) of N contiguous, disjoint ranges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub k: u64,
    pub n: u64,
}

impl Shard {
    pub const ALL: Self = Self { k: 1, n: 1 };

    /// `K/N` with 1 <= K <= N.
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard {s}: expected K/N with 1 <= K <= N (e.g. 3/16)");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (u64, u64) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Self { k, n })
    }

    /// The runs of this shard among `total`: [floor((K-1) total / N), floor(K total / N)).
    pub fn range(&self, total: u64) -> std::ops::Range<u64> {
        let at = |k: u64| ((k as u128 * total as u128) / self.n as u128) as u64;
        at(self.k - 1)..at(self.k)
    }
}

/// How a sweep went.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub meta: table::Meta,
    /// Runs that stopped early (any reason), and those that could not start.
    pub stopped: u64,
    pub wall_time_s: f64,
}

/// Run `sweep`'s `shard` on `threads` threads (0: every core) into the Parquet table `out`.
/// Runs go in chunks of a few batches: each chunk is computed in parallel (rayon), in order,
/// then written, so memory holds one chunk whatever the run count. `progress` hears (done,
/// of) after each chunk.
pub fn run(
    sweep: &Sweep,
    out: &std::path::Path,
    shard: Shard,
    threads: usize,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Outcome, String> {
    use rayon::prelude::*;
    let started = std::time::Instant::now();
    let total = sweep.total_runs();
    let range = shard.range(total);
    let columns = run::columns(sweep);
    let parameters = run::parameter_columns(sweep)
        .into_iter()
        .map(|c| c.name)
        .collect();
    let meta = table::Meta {
        name: sweep.name.clone(),
        base: sweep.base.label(),
        spec: sweep.spec_text.clone(),
        spec_path: std::path::absolute(&sweep.spec_path)
            .unwrap_or_else(|_| sweep.spec_path.clone())
            .display()
            .to_string(),
        fingerprint: table::fingerprint(&sweep.spec_text),
        total_runs: total,
        first_run: range.start,
        end_run: range.end,
        rows: 0,
        parameters,
        part: if shard == Shard::ALL {
            "all".into()
        } else {
            format!("{}/{}", shard.k, shard.n)
        },
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| format!("cannot start {threads} threads: {e}"))?;
    let stopped_at = columns
        .iter()
        .position(|c| c.name == "stopped")
        .expect("every table has a stopped column");
    let mut writer = table::TableWriter::create(out, columns, meta)?;
    let chunk = table::BATCH_ROWS as u64;
    let mut stopped = 0;
    let mut at = range.start;
    progress(0, range.end - range.start);
    while at < range.end {
        let end = (at + chunk).min(range.end);
        let rows: Vec<Vec<table::Cell>> = pool.install(|| {
            (at..end)
                .into_par_iter()
                .map(|i| run::run_row(sweep, i))
                .collect()
        });
        for row in &rows {
            if row[stopped_at] == table::Cell::Bool(true) {
                stopped += 1;
            }
            writer.push(row)?;
        }
        at = end;
        progress(at - range.start, range.end - range.start);
    }
    let meta = writer.finish()?;
    Ok(Outcome {
        meta,
        stopped,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_runs_once() {
        for total in [0u64, 1, 7, 1000, 10_001] {
            for n in [1u64, 2, 3, 16] {
                let mut next = 0;
                for k in 1..=n {
                    let r = Shard { k, n }.range(total);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, total);
            }
        }
        assert!(Shard::parse("0/3").is_err() && Shard::parse("4/3").is_err());
        assert_eq!(Shard::parse("2/3"), Ok(Shard { k: 2, n: 3 }));
    }

    #[test]
    fn the_keyed_permutation_is_a_bijection() {
        for n in [1u64, 2, 3, 7, 64, 100, 1000, 4097] {
            let mut seen = vec![false; n as usize];
            for x in 0..n {
                let y = permute(x, n, 42) as usize;
                assert!(!seen[y], "n {n}: {y} twice");
                seen[y] = true;
            }
        }
        // Another key, another permutation.
        let a: Vec<u64> = (0..100).map(|x| permute(x, 100, 1)).collect();
        let b: Vec<u64> = (0..100).map(|x| permute(x, 100, 2)).collect();
        assert_ne!(a, b);
    }
}
