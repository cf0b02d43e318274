//! The plan file (TOML, docs/plans.md): format version, the patient's files, the target, the
//! sessions, the limits (only stricter than the exoskeleton's) and the controllers. A bad file
//! is refused with its file, line and key.

use super::{
    DRIVEN_RING_NAMES, Limits, Plan, PlanControl, Session, Target, TorsoScales, VertebraMove,
};
use crate::io::{FileError, Source, read_text};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// The plan format this build reads and writes.
pub const FORMAT: u32 = 1;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanToml {
    #[allow(dead_code)] // checked first, by Source::check_format
    format: u32,
    name: String,
    patient: PatientToml,
    target: TargetToml,
    session: Vec<SessionToml>,
    #[serde(default)]
    /// `[limits]`: each key one of `Limits::KEYS`.
    limits: Option<std::collections::BTreeMap<Spanned<String>, Spanned<f64>>>,
    #[serde(default)]
    control: Option<ControlToml>,
    #[serde(default)]
    torso: Option<TorsoToml>,
}

/// `[torso]`: the machine's torso scaled, each scale a key of `adapt::SCALE_KEYS` (1 where not
/// given), and the torso revision they are.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TorsoToml {
    #[serde(default)]
    revision: Option<Spanned<i64>>,
    #[serde(default)]
    t11_tissue: Option<Spanned<f64>>,
    #[serde(default)]
    t7_tissue: Option<Spanned<f64>>,
    #[serde(default)]
    t4_tissue: Option<Spanned<f64>>,
    #[serde(default)]
    spine: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PatientToml {
    landmarks: Spanned<String>,
    machine: Spanned<String>,
    #[serde(default)]
    scan: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetToml {
    #[serde(default)]
    cobb_deg: Option<Spanned<f64>>,
    #[serde(default, rename = "move")]
    moves: Vec<MoveToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MoveToml {
    vertebra: Spanned<String>,
    #[serde(default)]
    coronal_mm: Option<Spanned<f64>>,
    #[serde(default)]
    sagittal_mm: Option<Spanned<f64>>,
    #[serde(default)]
    axial_mm: Option<Spanned<f64>>,
    #[serde(default)]
    derotation_deg: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionToml {
    fraction: Spanned<f64>,
    ramp_s: Spanned<f64>,
    hold_s: Spanned<f64>,
    release_s: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ControlToml {
    controller: Option<Spanned<String>>,
    seed: Option<u64>,
    mass_matrix: Option<Spanned<String>>,
    yield_compensation: Option<bool>,
}

/// A plan file as read: the patient's files (resolved against the plan's folder) and the rest.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanFile {
    pub name: String,
    pub landmarks: PathBuf,
    pub machine: PathBuf,
    pub scan: Option<PathBuf>,
    pub target: Target,
    pub sessions: Vec<Session>,
    pub limits: Limits,
    pub control: PlanControl,
    /// The machine's torso scaled as learnt over the course (`[torso]`); `None`: as it is.
    pub torso: Option<TorsoScales>,
}

/// Parse a plan; its paths are relative to `path`'s folder.
pub fn parse_plan(text: &str, path: &Path) -> Result<PlanFile, FileError> {
    let src = Source { path, text };
    // The version first: a later format may change everything else.
    src.check_format("plan", FORMAT)?;
    let f: PlanToml = src.parse()?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let resolve = |p: &Spanned<String>| dir.join(p.get_ref());
    Ok(PlanFile {
        name: f.name,
        landmarks: resolve(&f.patient.landmarks),
        machine: resolve(&f.patient.machine),
        scan: f.patient.scan.as_ref().map(resolve),
        target: target(&src, &f.target)?,
        sessions: sessions(&src, &f.session)?,
        limits: limits(&src, f.limits.as_ref())?,
        control: control(&src, f.control.as_ref())?,
        torso: f.torso.as_ref().map(|t| torso(&src, t)).transpose()?,
    })
}

/// `[torso]`: every scale finite and within [`TorsoScales::RANGE`], the revision >= 1.
fn torso(src: &Source, t: &TorsoToml) -> Result<TorsoScales, FileError> {
    let given = [&t.t11_tissue, &t.t7_tissue, &t.t4_tissue, &t.spine];
    let mut scales = [1.0; super::adapt::SCALES];
    let (lo, hi) = TorsoScales::RANGE;
    for ((v, scale), name) in given.iter().zip(&mut scales).zip(super::adapt::SCALE_KEYS) {
        let Some(v) = v else { continue };
        let key = format!("torso.{name}");
        let x = src.finite(v, &key)?;
        if !(lo..=hi).contains(&x) {
            return Err(src.error(
                Some(v.span()),
                &key,
                format!("{x} is not a scale within [{lo}, {hi}] of the machine's torso"),
            ));
        }
        *scale = x;
    }
    let revision = match &t.revision {
        Some(r) if *r.get_ref() < 1 => {
            return Err(src.error(Some(r.span()), "torso.revision", "must be >= 1"));
        }
        r => r.as_ref().map(|r| *r.get_ref()),
    };
    Ok(TorsoScales { revision, scales })
}

/// `[target]`: a Cobb angle, or moves of the driven vertebrae (not both).
fn target(src: &Source, t: &TargetToml) -> Result<Target, FileError> {
    Ok(match (&t.cobb_deg, t.moves.is_empty()) {
        (Some(_), false) => {
            return Err(src.error(
                None,
                "target",
                "a target is a Cobb angle (cobb_deg) or moves ([[target.move]]), not both",
            ));
        }
        (None, true) => {
            return Err(src.error(
                None,
                "target",
                "a target needs cobb_deg or at least one [[target.move]]",
            ));
        }
        (Some(c), true) => {
            let v = src.finite(c, "target.cobb_deg")?;
            if v < 0.0 {
                return Err(src.error(Some(c.span()), "target.cobb_deg", "must be >= 0"));
            }
            Target::Cobb(v)
        }
        (None, false) => return target_moves(src, t),
    })
}

/// `[[target.move]]`: each driven vertebra moved once at most; what is not given is 0.
fn target_moves(src: &Source, t: &TargetToml) -> Result<Target, FileError> {
    let mut moves = [VertebraMove::default(); 3];
    let mut seen = [false; 3];
    for (j, m) in t.moves.iter().enumerate() {
        let key = |n: &str| format!("target.move[{j}].{n}");
        let name = m.vertebra.get_ref().as_str();
        let Some(k) = DRIVEN_RING_NAMES.iter().position(|v| *v == name) else {
            return Err(src.error(
                Some(m.vertebra.span()),
                &key("vertebra"),
                format!("\"{name}\" is not a driven vertebra: the rings move T11, T7 and T4"),
            ));
        };
        if seen[k] {
            return Err(src.error(
                Some(m.vertebra.span()),
                &key("vertebra"),
                format!("{name} is moved twice"),
            ));
        }
        seen[k] = true;
        let value = |v: &Option<Spanned<f64>>, n: &str| -> Result<f64, FileError> {
            v.as_ref().map_or(Ok(0.0), |v| src.finite(v, &key(n)))
        };
        moves[k] = VertebraMove {
            coronal_mm: value(&m.coronal_mm, "coronal_mm")?,
            sagittal_mm: value(&m.sagittal_mm, "sagittal_mm")?,
            axial_mm: value(&m.axial_mm, "axial_mm")?,
            derotation_deg: value(&m.derotation_deg, "derotation_deg")?,
        };
    }
    Ok(Target::Moves(moves))
}

/// `[[session]]`: at least one; a fraction of the correction in [0, 1], times in seconds.
fn sessions(src: &Source, sessions_toml: &[SessionToml]) -> Result<Vec<Session>, FileError> {
    if sessions_toml.is_empty() {
        return Err(src.error(None, "session", "a plan needs at least one [[session]]"));
    }
    let mut sessions = Vec::with_capacity(sessions_toml.len());
    for (i, s) in sessions_toml.iter().enumerate() {
        let key = |n: &str| format!("session[{i}].{n}");
        let fraction = src.finite(&s.fraction, &key("fraction"))?;
        if !(0.0..=1.0).contains(&fraction) {
            return Err(src.error(
                Some(s.fraction.span()),
                &key("fraction"),
                format!("{fraction} is not a fraction of the correction in [0, 1]"),
            ));
        }
        let time = |v: &Spanned<f64>, n: &str, min: f64| -> Result<f64, FileError> {
            let x = src.finite(v, &key(n))?;
            if x < min {
                return Err(src.error(Some(v.span()), &key(n), format!("must be >= {min} s")));
            }
            Ok(x)
        };
        sessions.push(Session {
            fraction,
            ramp_s: time(&s.ramp_s, "ramp_s", 0.1)?,
            hold_s: time(&s.hold_s, "hold_s", 0.0)?,
            release_s: time(&s.release_s, "release_s", 0.1)?,
        });
    }
    Ok(sessions)
}

/// `[limits]`: each only stricter than the exoskeleton's (the default where not given).
fn limits(
    src: &Source,
    table: Option<&std::collections::BTreeMap<Spanned<String>, Spanned<f64>>>,
) -> Result<Limits, FileError> {
    let default = Limits::default();
    let mut limits = default;
    for (name, v) in table.into_iter().flatten() {
        let key = format!("limits.{}", name.get_ref());
        let Some((_, field, _)) = Limits::KEYS.iter().find(|(k, _, _)| k == name.get_ref()) else {
            let known: Vec<&str> = Limits::KEYS.iter().map(|(k, _, _)| *k).collect();
            return Err(src.error(
                Some(name.span()),
                &key,
                format!("not a limit: the limits are {}", known.join(", ")),
            ));
        };
        let max = *field(&mut default.clone());
        let x = src.finite(v, &key)?;
        if !(x > 0.0 && x <= max) {
            return Err(src.error(
                Some(v.span()),
                &key,
                format!("{x} is not within (0, {max}]: a plan may only make the exoskeleton's limits stricter"),
            ));
        }
        *field(&mut limits) = x;
    }
    Ok(limits)
}

/// `[control]`: the controller, its seed, the mass-matrix update and the yield compensation.
fn control(src: &Source, c: Option<&ControlToml>) -> Result<PlanControl, FileError> {
    let mut control = PlanControl::default();
    if let Some(c) = c {
        if let Some(name) = &c.controller {
            let (kind, coupled) = src.choice(
                name,
                "control.controller",
                "controller",
                &crate::control::registry::per_sgp_table(),
            )?;
            control.run.controller = kind;
            control.run.design = crate::sim::machine_runs::MachineDesign::per_sgp(coupled);
        }
        if let Some(seed) = c.seed {
            control.run.seed = seed;
        }
        if let Some(m) = &c.mass_matrix {
            control.mass_update = src.choice(
                m,
                "control.mass_matrix",
                "mass-matrix update",
                &super::MASS_MATRIX_UPDATES,
            )?;
        }
        if let Some(y) = c.yield_compensation {
            control.yield_compensation = y;
        }
    }
    Ok(control)
}

/// Read a plan and load its patient: the landmarks' spine and the machine with its coupled torso
/// (which a plan needs: its pads are what the torso load and the contact limit are about).
pub fn load_plan(path: &Path) -> Result<(PlanFile, Plan), FileError> {
    let file = parse_plan(&read_text(path)?, path)?;
    let plan = open_plan(&file)?;
    Ok((file, plan))
}

/// The plan of a plan file: its patient's files loaded.
pub fn open_plan(file: &PlanFile) -> Result<Plan, FileError> {
    let landmarks = crate::io::landmarks::load_landmarks(&file.landmarks)?;
    let (machine, torso) = crate::io::machine_toml::load_machine_and_torso(&file.machine)?;
    let torso = torso.ok_or_else(|| FileError {
        file: file.machine.clone(),
        line: None,
        key: Some("torso".into()),
        message: "a plan's machine names its coupled torso (scolio rings writes it)".into(),
    })?;
    // The torso learnt over the course, where the plan has it (`[torso]`).
    let torso = match file.torso {
        Some(scales) => scales.apply(&torso),
        None => torso,
    };
    Ok(Plan {
        name: file.name.clone(),
        spine: landmarks.spine,
        machine,
        torso,
        target: file.target.clone(),
        sessions: file.sessions.clone(),
        limits: file.limits,
        control: file.control,
    })
}

/// `to` relative to `dir` where it lies under it, else as given (absolute or as typed).
fn relative(to: &Path, dir: &Path) -> String {
    let shown = match (std::path::absolute(to), std::path::absolute(dir)) {
        (Ok(t), Ok(d)) => pathdiff(&t, &d).unwrap_or(t),
        _ => to.to_path_buf(),
    };
    shown.to_string_lossy().replace('\\', "/")
}

/// `path` relative to `base` (both absolute), with `..` where it must climb.
fn pathdiff(path: &Path, base: &Path) -> Option<PathBuf> {
    use std::path::Component;
    let (p, b): (Vec<Component>, Vec<Component>) =
        (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    // Sharing only the root (or a drive): the absolute path says more than a climb to it.
    if common <= 1 {
        return None;
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
}

/// The plan file's text, its paths written relative to `dir` (the folder it is written to).
pub fn plan_toml(f: &PlanFile, dir: &Path) -> String {
    let mut t = format!(
        "# A correction plan for scolio-studio (docs/plans.md). Check it with\n#   scolio plan check THIS_FILE --out-dir DIR\nformat = {FORMAT}\nname = {}\n\n[patient]\nlandmarks = {}\nmachine = {}\n",
        toml_string(&f.name),
        toml_string(&relative(&f.landmarks, dir)),
        toml_string(&relative(&f.machine, dir)),
    );
    if let Some(scan) = &f.scan {
        t += &format!("scan = {}\n", toml_string(&relative(scan, dir)));
    }
    t += "\n[target]\n";
    match &f.target {
        Target::Cobb(c) => {
            t += &format!("cobb_deg = {c}   # the major curve's Cobb angle to reach\n")
        }
        Target::Moves(moves) => {
            for (v, m) in DRIVEN_RING_NAMES.iter().zip(moves) {
                if *m == VertebraMove::default() {
                    continue;
                }
                t += &format!(
                    "[[target.move]]   # patient frame: coronal + to the left, sagittal + anterior, axial + cranial\nvertebra = \"{v}\"\ncoronal_mm = {}\nsagittal_mm = {}\naxial_mm = {}\nderotation_deg = {}\n",
                    m.coronal_mm, m.sagittal_mm, m.axial_mm, m.derotation_deg
                );
            }
        }
    }
    t +=
        "\n[limits]   # at most the exoskeleton's: 70 N per pad, 90 N per actuator, 50 mm stroke\n";
    let mut limits = f.limits;
    for (key, field, what) in Limits::KEYS {
        t += &format!("{key} = {}   # {what}\n", field(&mut limits));
    }
    t += &format!(
        "\n[control]   # the closed loop of the check: ic, mraic, ic-coupled, mraic-coupled\ncontroller = \"{}\"\nseed = {}\nmass_matrix = \"{}\"   # the plant's, in an RK4 step: once-per-step or every-stage\nyield_compensation = {}   # IC yields by the torso's departure from its planned wrench only\n",
        f.control.name(),
        f.control.run.seed,
        f.control.mass_matrix_name(),
        f.control.yield_compensation
    );
    if let Some(torso) = &f.torso {
        t += "\n[torso]   # the machine's torso scaled as learnt from the patient's sessions\n";
        if let Some(r) = torso.revision {
            t += &format!(
                "revision = {r}   # the patient's torso revision (scolio clinic course update)\n"
            );
        }
        for (key, scale) in super::adapt::SCALE_KEYS.iter().zip(torso.scales) {
            t += &format!("{key} = {scale}\n");
        }
    }
    for s in &f.sessions {
        t += &format!(
            "\n[[session]]\nfraction = {}\nramp_s = {}\nhold_s = {}\nrelease_s = {}\n",
            s.fraction, s.ramp_s, s.hold_s, s.release_s
        );
    }
    t
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan written and read back is the same plan, whichever mass-matrix update it names
    /// (the file has no other way to carry it: dropped from `plan_toml`, the every-stage plan
    /// reads back as once-per-step and this fails).
    #[test]
    fn a_written_plan_reads_back_the_same() {
        let dir = Path::new("/plans");
        for (_, mass) in super::super::MASS_MATRIX_UPDATES {
            let f = PlanFile {
                name: "round trip".into(),
                landmarks: dir.join("p.landmarks.json"),
                machine: dir.join("m/machine.toml"),
                scan: Some(dir.join("p.ply")),
                target: Target::Cobb(22.5),
                sessions: super::super::rising_sessions(3, 0.3, 1.0, 2.0, 5.0, 2.0),
                limits: Limits::default(),
                control: PlanControl {
                    mass_update: mass,
                    yield_compensation: mass == super::super::MassMatrixUpdate::EveryStage,
                    ..PlanControl::default()
                },
                torso: (mass == super::super::MassMatrixUpdate::EveryStage).then_some(
                    TorsoScales {
                        revision: Some(3),
                        scales: [1.06, 1.3, 0.8, 0.975],
                    },
                ),
            };
            let text = plan_toml(&f, dir);
            let back = parse_plan(&text, &dir.join("plan.toml")).unwrap();
            assert_eq!(back, f, "{text}");
        }
    }
}

/// `inputs.json`, written by `plan check` beside its report (docs/plans.md): the files the check
/// read, each by its path and SHA-256, so that the report can be tied to the patient's files
/// (`scolio clinic plan attach` checks them against the patient's scans).
pub const INPUTS: &str = "inputs.json";

/// The format of `inputs.json` this build writes and reads.
pub const INPUTS_FORMAT: u32 = 1;

/// One file a check read.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputFile {
    /// Absolute, as the check read it.
    pub path: PathBuf,
    /// Its SHA-256, lower-case hex.
    pub sha256: String,
}

impl InputFile {
    pub fn of(path: &Path) -> Result<Self, String> {
        let path = path
            .canonicalize()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self {
            sha256: crate::io::hash::sha256_file(&path)?,
            path,
        })
    }
}

/// What `inputs.json` holds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanInputs {
    pub format: u32,
    pub plan: InputFile,
    pub landmarks: InputFile,
    pub machine: InputFile,
    /// The plan's scan, where it names one.
    pub scan: Option<InputFile>,
}

impl PlanInputs {
    /// The inputs of the plan file at `plan_path` (parsed as `file`).
    pub fn of(plan_path: &Path, file: &PlanFile) -> Result<Self, String> {
        Ok(Self {
            format: INPUTS_FORMAT,
            plan: InputFile::of(plan_path)?,
            landmarks: InputFile::of(&file.landmarks)?,
            machine: InputFile::of(&file.machine)?,
            scan: file.scan.as_deref().map(InputFile::of).transpose()?,
        })
    }

    pub fn write(&self, dir: &Path) -> Result<PathBuf, String> {
        let path = dir.join(INPUTS);
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())? + "\n";
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(path)
    }

    pub fn read(dir: &Path) -> Result<Self, String> {
        let path = dir.join(INPUTS);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let inputs: Self =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if inputs.format != INPUTS_FORMAT {
            return Err(format!(
                "{}: format {}, this build reads {INPUTS_FORMAT}",
                path.display(),
                inputs.format
            ));
        }
        Ok(inputs)
    }
}
