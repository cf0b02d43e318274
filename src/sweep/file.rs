//! The sweep file (TOML, docs/sweeps.md): format version, name, `[base]`, `[sampling]` and the
//! `[[vary]]` dimensions. A bad file is refused with its file, line and key; a gain is checked
//! against the controller's own parameter names before any run starts.

use super::{
    Base, Dimension, FORMAT, METHODS, Method, PARAMETERS, Parameter, Sampling, Settings, Sweep,
    Values,
};
use crate::io::{FileError, Source, read_text};
use crate::sim::machine_runs::MachineRun;
use crate::sim::perturb::PERTURBATION_FORMS;
use crate::sim::request::ControllerKind;
use crate::sim::runs::PaperRun;
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepToml {
    #[allow(dead_code)] // checked first, by Source::check_format
    format: u32,
    name: String,
    base: BaseToml,
    #[serde(default)]
    sampling: Option<SamplingToml>,
    #[serde(default)]
    vary: Vec<VaryToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BaseToml {
    run: Option<Spanned<String>>,
    machine: Option<Spanned<String>>,
    machine_file: Option<Spanned<String>>,
    correction: Option<Spanned<f64>>,
    plan: Option<Spanned<String>>,
    session: Option<Spanned<i64>>,
    trajectory: Option<Spanned<String>>,
    controller: Option<Spanned<String>>,
    seed: Option<u64>,
    dt: Option<Spanned<f64>>,
    stop_at_contact_limit: Option<bool>,
    perturbation: Option<Spanned<f64>>,
    inertial_perturbation: Option<Spanned<f64>>,
    perturbation_form: Option<Spanned<String>>,
    noise_scale: Option<Spanned<f64>>,
    /// Gains every run starts from (a dimension of the same name overrides).
    #[serde(default)]
    gains: std::collections::BTreeMap<String, Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SamplingToml {
    method: Spanned<String>,
    points: Option<Spanned<i64>>,
    seed: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct VaryToml {
    parameter: Spanned<String>,
    values: Option<Spanned<Vec<toml::Value>>>,
    range: Option<Spanned<[f64; 2]>>,
    log: Option<bool>,
    steps: Option<Spanned<i64>>,
    from: Option<Spanned<i64>>,
    count: Option<Spanned<i64>>,
}

const RUNS: [(&str, PaperRun); 3] = [("B", PaperRun::B), ("C", PaperRun::C), ("D", PaperRun::D)];
const MACHINE_RUNS: [(&str, MachineRun); 4] = [
    ("M", MachineRun::M),
    ("B", MachineRun::Paper(PaperRun::B)),
    ("C", MachineRun::Paper(PaperRun::C)),
    ("D", MachineRun::Paper(PaperRun::D)),
];

/// Read a sweep file; its paths are relative to its folder.
pub fn load_sweep(path: &Path) -> Result<Sweep, FileError> {
    parse_sweep(&read_text(path)?, path)
}

/// Parse a sweep; its paths are relative to `path`'s folder.
pub fn parse_sweep(text: &str, path: &Path) -> Result<Sweep, FileError> {
    let src = Source { path, text };
    src.check_format("sweep", FORMAT)?;
    let f: SweepToml = src.parse()?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let b = &f.base;
    let base = match (&b.run, &b.machine, &b.plan) {
        (Some(r), None, None) => paper_base(&src, b, r, dir)?,
        (None, Some(m), None) => machine_base(&src, b, m, dir)?,
        (None, None, Some(p)) => session_base(&src, b, p, dir)?,
        _ => {
            return Err(src.error(
                None,
                "base",
                "the base is one of run = \"B\" (SGP2 alone), machine = \"M\" (the machine) or plan = \"FILE\" with session = N",
            ));
        }
    };
    check_base_keys(&src, b, &base)?;
    let settings = base_settings(&src, b, &base)?;
    let sampling = sampling(&src, f.sampling.as_ref())?;
    let dimensions = dimensions(&src, &f.vary, sampling.method)?;
    let sweep = Sweep {
        name: f.name.clone(),
        base,
        settings,
        dimensions,
        sampling,
        spec_text: text.to_string(),
        spec_path: path.to_path_buf(),
    };
    // Every name and every value a controller must accept, checked now by the controllers
    // themselves: a sweep that fails does so before its first run, naming the line.
    for (j, v) in f.vary.iter().enumerate() {
        let span = v.parameter.span();
        super::run::check_dimension(&sweep, j)
            .map_err(|e| src.error(Some(span), &format!("vary[{j}].parameter"), e))?;
    }
    super::run::check_base(&sweep).map_err(|e| {
        let span = b.gains.values().next().map(|v| v.span());
        src.error(span, "base", e)
    })?;
    let total = sweep.total_runs();
    if total == 0 {
        return Err(src.error(None, "vary", "the sweep has no runs"));
    }
    Ok(sweep)
}

/// `[base] run = "B"`: one SGP on a paper run, or on a trajectory file.
fn paper_base(
    src: &Source,
    b: &BaseToml,
    r: &Spanned<String>,
    dir: &Path,
) -> Result<Base, FileError> {
    let run = src.choice(r, "base.run", "run", &RUNS)?;
    let trajectory = match &b.trajectory {
        Some(t) => Some(
            crate::io::trajectory_toml::load_trajectory(&dir.join(t.get_ref()))
                .map_err(|e| src.error(Some(t.span()), "base.trajectory", e.to_string()))?,
        ),
        None => None,
    };
    Ok(Base::Paper {
        run,
        trajectory,
        trajectory_file: b.trajectory.as_ref().map(|t| dir.join(t.get_ref())),
    })
}

/// `[base] machine = "M"`: the machine, shipped or from `machine_file`.
fn machine_base(
    src: &Source,
    b: &BaseToml,
    m: &Spanned<String>,
    dir: &Path,
) -> Result<Base, FileError> {
    let run = src.choice(m, "base.machine", "machine run", &MACHINE_RUNS)?;
    let (machine, torso) = match &b.machine_file {
        Some(p) => {
            let (ex, torso) =
                crate::io::machine_toml::load_machine_and_torso(&dir.join(p.get_ref()))
                    .map_err(|e| src.error(Some(p.span()), "base.machine_file", e.to_string()))?;
            (ex, torso)
        }
        None => {
            let (ex, torso) = crate::io::machine_toml::shipped_machine();
            (ex, Some(torso))
        }
    };
    let correction = match &b.correction {
        Some(c) => src.finite(c, "base.correction")?,
        None => 1.0,
    };
    Ok(Base::Machine {
        run,
        machine: Box::new(machine),
        torso: torso.map(Box::new),
        correction,
        machine_file: b.machine_file.as_ref().map(|p| dir.join(p.get_ref())),
    })
}

/// `[base] plan = "FILE"` with `session = N`: the machine on a plan's session.
fn session_base(
    src: &Source,
    b: &BaseToml,
    p: &Spanned<String>,
    dir: &Path,
) -> Result<Base, FileError> {
    let located = |span: std::ops::Range<usize>, key: &str| {
        let key = key.to_string();
        move |e: String| src.error(Some(span.clone()), &key, e)
    };
    let plan_path = dir.join(p.get_ref());
    let (_, plan) = crate::plan::file::load_plan(&plan_path)
        .map_err(|e| src.error(Some(p.span()), "base.plan", e.to_string()))?;
    let Some(s) = &b.session else {
        return Err(src.error(
            Some(p.span()),
            "base.session",
            format!(
                "a plan's sweep names its session (1 to {})",
                plan.sessions.len()
            ),
        ));
    };
    let n = plan.sessions.len() as i64;
    let k = *s.get_ref();
    if !(1..=n).contains(&k) {
        return Err(src.error(
            Some(s.span()),
            "base.session",
            format!("the plan has sessions 1 to {n}, not {k}"),
        ));
    }
    let session = (k - 1) as usize;
    let moves = crate::plan::check::resolve_moves(&plan).map_err(located(p.span(), "base.plan"))?;
    let trajectory = crate::plan::check::trajectory_of(&plan, &moves, &plan.sessions[session])
        .map_err(located(p.span(), "base.plan"))?;
    Ok(Base::Session {
        plan: plan.name.clone(),
        session,
        machine: Box::new(plan.machine),
        torso: Box::new(plan.torso),
        trajectory: Box::new(trajectory),
    })
}

/// The base's keys that go with one kind of base only.
fn check_base_keys(src: &Source, b: &BaseToml, base: &Base) -> Result<(), FileError> {
    if b.trajectory.is_some() && !matches!(base, Base::Paper { .. }) {
        return Err(src.error(
            b.trajectory.as_ref().map(|t| t.span()),
            "base.trajectory",
            "a trajectory replaces a single-SGP run's motion (base.run)",
        ));
    }
    if b.session.is_some() && !matches!(base, Base::Session { .. }) {
        return Err(src.error(
            b.session.as_ref().map(|t| t.span()),
            "base.session",
            "a session goes with a plan (base.plan)",
        ));
    }
    if b.correction.is_some() && !matches!(base, Base::Machine { .. }) {
        return Err(src.error(
            b.correction.as_ref().map(|t| t.span()),
            "base.correction",
            "a correction fraction goes with a machine run (base.machine)",
        ));
    }
    if b.machine_file.is_some() && !matches!(base, Base::Machine { .. }) {
        return Err(src.error(
            b.machine_file.as_ref().map(|t| t.span()),
            "base.machine_file",
            "a machine file goes with a machine run (base.machine)",
        ));
    }
    Ok(())
}

/// The run settings every run starts from: controller, seed, step, model error, noise, gains.
fn base_settings(src: &Source, b: &BaseToml, base: &Base) -> Result<Settings, FileError> {
    let (controller, coupled) = match &b.controller {
        Some(c) => src.choice(
            c,
            "base.controller",
            "controller",
            &crate::control::registry::per_sgp_table(),
        )?,
        None => (ControllerKind::MRAIC, false),
    };
    if coupled && !base.is_machine() {
        return Err(src.error(
            b.controller.as_ref().map(|c| c.span()),
            "base.controller",
            "a coupled controller uses the machine model: the base must be a machine run or a plan's session",
        ));
    }
    let positive = |v: &Option<Spanned<f64>>, key: &str| -> Result<Option<f64>, FileError> {
        let Some(v) = v else { return Ok(None) };
        let x = src.finite(v, key)?;
        if x <= 0.0 {
            return Err(src.error(Some(v.span()), key, format!("{x} must be > 0")));
        }
        Ok(Some(x))
    };
    let not_negative = |v: &Option<Spanned<f64>>, key: &str, d: f64| -> Result<f64, FileError> {
        let Some(v) = v else { return Ok(d) };
        let x = src.finite(v, key)?;
        if x < 0.0 {
            return Err(src.error(Some(v.span()), key, format!("{x} must be >= 0")));
        }
        Ok(x)
    };
    let perturbation_form = match &b.perturbation_form {
        Some(p) => src.choice(p, "base.perturbation_form", "form", &PERTURBATION_FORMS)?,
        None => Default::default(),
    };
    let mut run = crate::sim::settings::RunSettings::new(controller);
    run.design = crate::sim::machine_runs::MachineDesign::per_sgp(coupled);
    run.seed = b.seed.unwrap_or(1);
    run.dt = positive(&b.dt, "base.dt")?;
    run.stop_at_contact_limit = b.stop_at_contact_limit.unwrap_or(true);
    if let Some(v) = &b.perturbation {
        run.perturbation = src.finite(v, "base.perturbation")?;
    }
    if let Some(v) = &b.inertial_perturbation {
        run.inertial_perturbation = Some(src.finite(v, "base.inertial_perturbation")?);
    }
    run.perturbation_form = perturbation_form;
    run.noise_scale = not_negative(&b.noise_scale, "base.noise_scale", 1.0)?;
    Ok(Settings {
        run,
        gains: b
            .gains
            .iter()
            .map(|(k, v)| Ok((k.clone(), src.finite(v, &format!("base.gains.{k}"))?)))
            .collect::<Result<_, FileError>>()?,
    })
}

/// `[sampling]`: a grid (the default), or so many random or latin-hypercube points.
fn sampling(src: &Source, s: Option<&SamplingToml>) -> Result<Sampling, FileError> {
    Ok(match s {
        None => Sampling {
            method: Method::Grid,
            points: 0,
            seed: 1,
        },
        Some(s) => {
            let method = src.choice(&s.method, "sampling.method", "method", &METHODS)?;
            let points = match (&s.points, method) {
                (None, Method::Grid) => 0,
                (Some(p), Method::Grid) => {
                    return Err(src.error(
                        Some(p.span()),
                        "sampling.points",
                        "a grid's size is the product of its dimensions: points is for random and latin-hypercube sampling",
                    ));
                }
                (None, _) => {
                    return Err(src.error(
                        Some(s.method.span()),
                        "sampling.points",
                        "random and latin-hypercube sampling need points = N",
                    ));
                }
                (Some(p), _) => {
                    let n = *p.get_ref();
                    if n < 1 {
                        return Err(src.error(Some(p.span()), "sampling.points", "must be >= 1"));
                    }
                    n as u64
                }
            };
            Sampling {
                method,
                points,
                seed: s.seed.unwrap_or(1),
            }
        }
    })
}

/// The `[[vary]]` dimensions, each named once, with their values.
fn dimensions(
    src: &Source,
    vary: &[VaryToml],
    method: Method,
) -> Result<Vec<Dimension>, FileError> {
    let mut dimensions: Vec<Dimension> = Vec::with_capacity(vary.len());
    for (j, v) in vary.iter().enumerate() {
        let key = |n: &str| format!("vary[{j}].{n}");
        let name = v.parameter.get_ref().trim().to_string();
        let span = v.parameter.span();
        if dimensions.iter().any(|d| d.name == name) {
            return Err(src.error(
                Some(span),
                &key("parameter"),
                format!("{name} is varied twice"),
            ));
        }
        let parameter = PARAMETERS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, p)| p.clone())
            .unwrap_or_else(|| Parameter::Gain(name.clone()));
        let values = dimension_values(src, v, j, &parameter, method)?;
        dimensions.push(Dimension {
            name,
            parameter,
            values,
        });
    }
    Ok(dimensions)
}

fn dimension_values(
    src: &Source,
    v: &VaryToml,
    j: usize,
    parameter: &Parameter,
    method: Method,
) -> Result<Values, FileError> {
    let key = |n: &str| format!("vary[{j}].{n}");
    let count_of = |c: &Spanned<i64>, n: &str| -> Result<u64, FileError> {
        let x = *c.get_ref();
        if x < 1 {
            return Err(src.error(Some(c.span()), &key(n), "must be >= 1"));
        }
        Ok(x as u64)
    };
    let forms = [
        v.values.is_some(),
        v.range.is_some(),
        v.from.is_some() || v.count.is_some(),
    ];
    if forms.iter().filter(|x| **x).count() != 1 {
        return Err(src.error(
            Some(v.parameter.span()),
            &key("parameter"),
            "a dimension has one of values = [...], range = [lo, hi] or (seeds) from = N, count = M",
        ));
    }
    if (v.log.is_some() || v.steps.is_some()) && v.range.is_none() {
        return Err(src.error(
            Some(v.parameter.span()),
            &key("range"),
            "log and steps go with range = [lo, hi]",
        ));
    }
    if let (Some(from), Some(count)) = (&v.from, &v.count) {
        if *parameter != Parameter::Seed {
            return Err(src.error(
                Some(from.span()),
                &key("from"),
                "from and count give seeds: this parameter takes values or range",
            ));
        }
        let f = *from.get_ref();
        if f < 0 {
            return Err(src.error(Some(from.span()), &key("from"), "a seed is >= 0"));
        }
        return Ok(Values::Seeds {
            from: f as u64,
            count: count_of(count, "count")?,
        });
    }
    if v.from.is_some() || v.count.is_some() {
        return Err(src.error(
            Some(v.parameter.span()),
            &key("count"),
            "seeds need both from and count",
        ));
    }
    if let Some(values) = &v.values {
        return listed_values(src, values, j, parameter);
    }
    let r = v.range.as_ref().expect("one form is given");
    if matches!(parameter, Parameter::Seed | Parameter::Controller) {
        return Err(src.error(
            Some(r.span()),
            &key("range"),
            "seeds are from = N, count = M or values; controllers are values",
        ));
    }
    let [lo, hi] = src.finite_n(r, &key("range"))?;
    if lo > hi {
        return Err(src.error(Some(r.span()), &key("range"), format!("{lo} > {hi}")));
    }
    let log = v.log.unwrap_or(false);
    if log && lo <= 0.0 {
        return Err(src.error(Some(r.span()), &key("range"), "a log range needs lo > 0"));
    }
    let steps = match &v.steps {
        Some(s) => Some(count_of(s, "steps")?),
        None if method == Method::Grid => {
            return Err(src.error(
                Some(r.span()),
                &key("steps"),
                "a grid takes a range in steps = N values (or give values = [...])",
            ));
        }
        None => None,
    };
    Ok(Values::Range { lo, hi, log, steps })
}

/// `values = [...]`: controllers by name, else finite numbers (seeds whole and >= 0).
fn listed_values(
    src: &Source,
    values: &Spanned<Vec<toml::Value>>,
    j: usize,
    parameter: &Parameter,
) -> Result<Values, FileError> {
    let key = |n: &str| format!("vary[{j}].{n}");
    let list = values.get_ref();
    if list.is_empty() {
        return Err(src.error(Some(values.span()), &key("values"), "no values"));
    }
    if *parameter == Parameter::Controller {
        let mut names = Vec::with_capacity(list.len());
        for (i, x) in list.iter().enumerate() {
            let Some(s) = x.as_str() else {
                return Err(src.error(
                    Some(values.span()),
                    &format!("vary[{j}].values[{i}]"),
                    "a controller is named by a string (\"ic\", \"mraic\", ...)",
                ));
            };
            if !crate::control::registry::per_sgp_table()
                .iter()
                .any(|(n, _)| *n == s)
            {
                return Err(src.error(
                    Some(values.span()),
                    &format!("vary[{j}].values[{i}]"),
                    format!(
                        "unknown controller \"{s}\", expected one of {}",
                        crate::control::registry::per_sgp_table()
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            names.push(s.to_string());
        }
        return Ok(Values::Labels(names));
    }
    let mut nums = Vec::with_capacity(list.len());
    for (i, x) in list.iter().enumerate() {
        let n = x
            .as_float()
            .or_else(|| x.as_integer().map(|i| i as f64))
            .filter(|n| n.is_finite());
        let Some(n) = n else {
            return Err(src.error(
                Some(values.span()),
                &format!("vary[{j}].values[{i}]"),
                format!("{x} is not a finite number"),
            ));
        };
        if *parameter == Parameter::Seed && (n < 0.0 || n.fract() != 0.0) {
            return Err(src.error(
                Some(values.span()),
                &format!("vary[{j}].values[{i}]"),
                format!("{n} is not a seed (a whole number >= 0)"),
            ));
        }
        nums.push(n);
    }
    Ok(Values::List(nums))
}

/// The sweep a table came from, read back from its metadata: the spec's text parsed as if at
/// its path (so its relative paths resolve), and refused if the text is not the one the table's
/// fingerprint names.
pub fn sweep_of_table(meta: &super::table::Meta) -> Result<Sweep, String> {
    if super::table::fingerprint(&meta.spec) != meta.fingerprint {
        return Err(format!(
            "the table's spec does not match its fingerprint {}: the table was altered",
            meta.fingerprint
        ));
    }
    parse_sweep(&meta.spec, Path::new(&meta.spec_path)).map_err(|e| e.to_string())
}
