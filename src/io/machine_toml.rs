//! The machine files: the exoskeleton (three SGP files, where each is mounted, their rest
//! poses), its coupled torso, and machine trajectories (docs/cli.md, "Machine files").
//!
//! ```toml
//! name = "shipped patient"
//! gravity = [0.0, 0.0, -9.81]          # m/s^2 in {H}
//! torso = "torso.toml"                 # optional: the coupled torso, relative to this file
//! [[sgp]]                              # SGP1, then SGP2, then SGP3
//! file = "sgp1.toml"                   # relative to this file, in the SGP format
//! mount = { position = [0.0, 0.0, 0.0], angles = [0.0, 0.0, 0.0] }  # {A_k} in {H} (SGP1) or {B_(k-1)}; m, rad
//! rest = { position = [0.0, 0.0, 0.1], angles = [0.0, 0.0, 0.0] }   # {B_k} in {A_k}
//! ```

use super::trajectory_toml::{File as TrajectoryFile, build_trajectory};
use super::{FileError, Source, read_text, write_error};
use crate::model::coupled_torso::{CoupledTorso, Pad, SpineSegment, TorsoLevel};
use crate::model::machine::{Exoskeleton, MachineTrajectory};
use crate::model::pose::{Pose, Vec3, Vec6};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// The shipped patient's machine (derived from its rings by `scolio rings`).
pub const SHIPPED_MACHINE: &str = "assets/exoskeleton/machine.toml";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MachineFileToml {
    name: String,
    gravity: Spanned<[f64; 3]>,
    #[serde(default)]
    torso: Option<Spanned<String>>,
    sgp: Vec<SgpEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SgpEntry {
    file: Spanned<String>,
    mount: PoseToml,
    rest: PoseToml,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseToml {
    position: Spanned<[f64; 3]>,
    angles: Spanned<[f64; 3]>,
}

/// A loaded machine file: the model and, where it names one, its coupled torso's file.
#[derive(Clone, Debug, PartialEq)]
pub struct MachineFile {
    pub exoskeleton: Exoskeleton,
    pub torso_file: Option<PathBuf>,
}

fn pose_of(src: &Source, p: &PoseToml, key: &str) -> Result<Pose, FileError> {
    let x = src.finite3(&p.position, &format!("{key}.position"))?;
    let a = src.finite3(&p.angles, &format!("{key}.angles"))?;
    Ok(Pose::from_xyz_angles(&[x[0], x[1], x[2], a[0], a[1], a[2]]))
}

/// Parse a machine file; the SGP files it names are read relative to `path`'s folder.
pub fn parse_machine(text: &str, path: &Path) -> Result<MachineFile, FileError> {
    parse_machine_with(text, path, &|file| super::sgp_toml::load_sgp(file))
}

/// [`parse_machine`] with the SGP files read by `sgp_file` (the path a file names, relative to
/// `path`'s folder): the embedded shipped machine reads them from the binary.
fn parse_machine_with(
    text: &str,
    path: &Path,
    sgp_file: &dyn Fn(&Path) -> Result<crate::model::sgp::Sgp, FileError>,
) -> Result<MachineFile, FileError> {
    let src = Source { path, text };
    let f: MachineFileToml = src.parse()?;
    if f.sgp.len() != 3 {
        return Err(src.error(
            None,
            "sgp",
            format!(
                "a machine has three [[sgp]] tables (SGP1, SGP2, SGP3), found {}",
                f.sgp.len()
            ),
        ));
    }
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut sgps = Vec::with_capacity(3);
    let (mut mounts, mut rest) = ([Pose::identity(); 3], [Pose::identity(); 3]);
    for (k, e) in f.sgp.iter().enumerate() {
        let key = format!("sgp[{k}]");
        let file = dir.join(e.file.get_ref());
        let sgp = sgp_file(&file).map_err(|err| {
            if err.line.is_none() && err.key.is_none() {
                src.error(Some(e.file.span()), &format!("{key}.file"), err.to_string())
            } else {
                err
            }
        })?;
        sgps.push(sgp);
        mounts[k] = pose_of(&src, &e.mount, &format!("{key}.mount"))?;
        rest[k] = pose_of(&src, &e.rest, &format!("{key}.rest"))?;
    }
    let exoskeleton = Exoskeleton {
        name: f.name.clone(),
        gravity: Vec3::from(src.finite3(&f.gravity, "gravity")?),
        sgps: sgps.try_into().expect("three SGPs"),
        mounts,
        rest,
    };
    exoskeleton
        .validate()
        .map_err(|e| src.error(None, "", e.to_string()))?;
    Ok(MachineFile {
        exoskeleton,
        torso_file: f.torso.as_ref().map(|t| dir.join(t.get_ref())),
    })
}

/// The shipped patient's machine and coupled torso ([`SHIPPED_MACHINE`] and the files it names),
/// as built into the program: what the software rig emulates and the host expects of it when
/// no machine file is given.
pub fn shipped_machine() -> (Exoskeleton, CoupledTorso) {
    const FILES: [(&str, &str); 3] = [
        (
            "assets/exoskeleton/patient_sgp1.toml",
            include_str!("../../assets/exoskeleton/patient_sgp1.toml"),
        ),
        (
            "assets/exoskeleton/patient_sgp2.toml",
            include_str!("../../assets/exoskeleton/patient_sgp2.toml"),
        ),
        (
            "assets/exoskeleton/patient_sgp3.toml",
            include_str!("../../assets/exoskeleton/patient_sgp3.toml"),
        ),
    ];
    let embedded = |file: &Path| {
        let (name, text) = FILES
            .iter()
            .find(|(name, _)| Path::new(name) == file)
            .expect("the shipped machine names its three shipped SGP files");
        super::sgp_toml::parse_sgp(text, Path::new(name))
    };
    let file = parse_machine_with(
        include_str!("../../assets/exoskeleton/machine.toml"),
        Path::new(SHIPPED_MACHINE),
        &embedded,
    )
    .expect("the shipped machine is valid (tested)");
    let torso_path = file
        .torso_file
        .expect("the shipped machine names its torso");
    assert_eq!(
        torso_path,
        Path::new("assets/exoskeleton/patient_torso.toml")
    );
    let ex = file.exoskeleton;
    let torso = parse_coupled_torso(
        include_str!("../../assets/exoskeleton/patient_torso.toml"),
        &torso_path,
        ex.moving_ring_rest(),
    )
    .expect("the shipped torso is valid (tested)");
    (ex, torso)
}

pub fn load_machine(path: &Path) -> Result<MachineFile, FileError> {
    parse_machine(&read_text(path)?, path)
}

/// A machine file and the coupled torso it names (relaxed at the machine's rest), if any.
pub fn load_machine_and_torso(
    path: &Path,
) -> Result<(Exoskeleton, Option<CoupledTorso>), FileError> {
    let file = load_machine(path)?;
    let ex = file.exoskeleton;
    let torso = match &file.torso_file {
        Some(t) => Some(load_coupled_torso(t, ex.moving_ring_rest())?),
        None => None,
    };
    Ok((ex, torso))
}

fn pose_toml(p: &Pose) -> String {
    let c = p.to_xyz_angles();
    format!(
        "{{ position = [{:.9}, {:.9}, {:.9}], angles = [{:.9}, {:.9}, {:.9}] }}",
        c[0], c[1], c[2], c[3], c[4], c[5]
    )
}

/// Write `machine.toml`, its three SGP files (`sgp1.toml`..) and, if given, its coupled torso
/// (`torso.toml`) into `dir`. Returns the machine file's path.
pub fn write_machine(
    dir: &Path,
    ex: &Exoskeleton,
    torso: Option<&CoupledTorso>,
) -> Result<PathBuf, FileError> {
    let mut t = format!(
        "# The exoskeleton of {}, written by scolio-studio (docs/cli.md, \"Machine files\").\nname = \"{}\"\ngravity = [{}, {}, {}]   # m/s^2 in {{H}}\n",
        ex.name,
        ex.name.replace('"', "'"),
        ex.gravity.x,
        ex.gravity.y,
        ex.gravity.z
    );
    if let Some(torso) = torso {
        let path = dir.join("torso.toml");
        std::fs::write(&path, torso_toml(torso)).map_err(|e| write_error(&path, e))?;
        t += "torso = \"torso.toml\"\n";
    }
    for k in 0..3 {
        let file = format!("sgp{}.toml", k + 1);
        super::sgp_toml::write_sgp(&dir.join(&file), &ex.sgps[k])?;
        t += &format!(
            "\n[[sgp]]   # SGP{}: {} -> {}\nfile = \"{file}\"\nmount = {}\nrest = {}\n",
            k + 1,
            crate::model::machine::RING_NAMES[k],
            crate::model::machine::RING_NAMES[k + 1],
            pose_toml(&ex.mounts[k]),
            pose_toml(&ex.rest[k])
        );
    }
    let path = dir.join("machine.toml");
    std::fs::write(&path, t).map_err(|e| write_error(&path, e))?;
    Ok(path)
}

// ---- The coupled torso ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TorsoFileToml {
    #[serde(default)]
    #[allow(dead_code)]
    description: String,
    level: Vec<LevelToml>,
    segment: Vec<SegmentToml>,
    /// How the pads change over a session (optional; constant without it): the single torso's
    /// `[variation]` (docs/cli.md "Torso files"), breathing along a direction of {H}.
    #[serde(default)]
    variation: Option<super::torso_toml::VariationToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LevelToml {
    name: String,
    centre: Spanned<[f64; 3]>,
    mass: Spanned<f64>,
    inertia: Spanned<[f64; 3]>,
    pad: Vec<PadToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PadToml {
    point: Spanned<[f64; 3]>,
    direction: Spanned<[f64; 3]>,
    stiffness: Spanned<f64>,
    damping: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentToml {
    #[allow(dead_code)]
    name: String,
    stiffness: Spanned<[f64; 6]>,
    damping: Spanned<[f64; 6]>,
}

fn at_least(src: &Source, v: &Spanned<f64>, key: &str, zero_ok: bool) -> Result<f64, FileError> {
    let x = src.finite(v, key)?;
    if x > 0.0 || (zero_ok && x == 0.0) {
        Ok(x)
    } else {
        let b = if zero_ok { ">= 0" } else { "> 0" };
        Err(src.error(Some(v.span()), key, format!("must be {b}, got {x}")))
    }
}

fn non_negative6(src: &Source, v: &Spanned<[f64; 6]>, key: &str) -> Result<Vec6, FileError> {
    let a = src.finite6(v, key)?;
    if let Some(i) = a.iter().position(|x| *x < 0.0) {
        return Err(src.error(Some(v.span()), &format!("{key}[{i}]"), "must be >= 0"));
    }
    Ok(Vec6::from(a))
}

/// Parse a coupled-torso file; `ring_rest` is each moving ring's rest pose in {H} (from the
/// machine, [`Exoskeleton::ring_poses`] of its rest).
pub fn parse_coupled_torso(
    text: &str,
    path: &Path,
    ring_rest: [Pose; 3],
) -> Result<CoupledTorso, FileError> {
    let src = Source { path, text };
    let f: TorsoFileToml = src.parse()?;
    for (what, n) in [("level", f.level.len()), ("segment", f.segment.len())] {
        if n != 3 {
            return Err(src.error(
                None,
                what,
                format!("a coupled torso has three [[{what}]] tables, found {n}"),
            ));
        }
    }
    let mut levels = Vec::with_capacity(3);
    for (k, l) in f.level.iter().enumerate() {
        let key = |n: &str| format!("level[{k}].{n}");
        let inertia = src.finite3(&l.inertia, &key("inertia"))?;
        if let Some(i) = inertia.iter().position(|x| *x <= 0.0) {
            return Err(src.error(
                Some(l.inertia.span()),
                &format!("{}[{i}]", key("inertia")),
                "must be > 0",
            ));
        }
        let mut pads = Vec::with_capacity(l.pad.len());
        for (j, p) in l.pad.iter().enumerate() {
            let pk = |n: &str| format!("level[{k}].pad[{j}].{n}");
            let d = Vec3::from(src.finite3(&p.direction, &pk("direction"))?);
            if d.norm() < 1e-9 {
                return Err(src.error(
                    Some(p.direction.span()),
                    &pk("direction"),
                    "must not be zero",
                ));
            }
            pads.push(Pad {
                point: Vec3::from(src.finite3(&p.point, &pk("point"))?),
                direction: d.normalize(),
                stiffness: at_least(&src, &p.stiffness, &pk("stiffness"), true)?,
                damping: at_least(&src, &p.damping, &pk("damping"), true)?,
                mass: 0.0,
            });
        }
        levels.push(TorsoLevel {
            name: l.name.clone(),
            centre: Vec3::from(src.finite3(&l.centre, &key("centre"))?),
            mass: at_least(&src, &l.mass, &key("mass"), false)?,
            inertia: Vec3::from(inertia),
            pads,
        });
    }
    let mut segments = [SpineSegment {
        stiffness: Vec6::zeros(),
        damping: Vec6::zeros(),
    }; 3];
    for (j, s) in f.segment.iter().enumerate() {
        segments[j] = SpineSegment {
            stiffness: non_negative6(&src, &s.stiffness, &format!("segment[{j}].stiffness"))?,
            damping: non_negative6(&src, &s.damping, &format!("segment[{j}].damping"))?,
        };
    }
    let levels: [TorsoLevel; 3] = levels.try_into().expect("three levels");
    let mut torso = CoupledTorso::new(levels, segments, ring_rest);
    torso.validate().map_err(|e| src.error(None, "level", e))?;
    if let Some(v) = &f.variation {
        torso.variation = super::torso_toml::variation(&src, v)?;
    }
    Ok(torso)
}

pub fn load_coupled_torso(path: &Path, ring_rest: [Pose; 3]) -> Result<CoupledTorso, FileError> {
    parse_coupled_torso(&read_text(path)?, path, ring_rest)
}

/// The coupled torso in the format [`parse_coupled_torso`] reads.
pub fn torso_toml(t: &CoupledTorso) -> String {
    let v3 = |v: &Vec3| format!("[{:.6}, {:.6}, {:.6}]", v.x, v.y, v.z);
    let v6 = |v: &Vec6| {
        let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        format!("[{}]", s.join(", "))
    };
    let mut s = String::from(
        "# The coupled torso of a machine (docs/model.md, \"The machine's torso\"): three levels\n# (T11, T7, T4), each pressed by its ring's pads, and the spine segments pelvis-T11, T11-T7,\n# T7-T4. SI units: m, kg, kg m^2, N/m, N s/m, N m/rad, N m s/rad; centres in {H}, pads in {B_k}.\ndescription = \"coupled torso\"\n",
    );
    for l in &t.levels {
        s += &format!(
            "\n[[level]]\nname = \"{}\"\ncentre = {}   # the vertebra at rest, m in {{H}}\nmass = {}\ninertia = {}\n",
            l.name,
            v3(&l.centre),
            l.mass,
            v3(&l.inertia)
        );
        for p in &l.pads {
            s += &format!(
                "[[level.pad]]\npoint = {}\ndirection = {}\nstiffness = {}\ndamping = {}\n",
                v3(&p.point),
                v3(&p.direction),
                p.stiffness,
                p.damping
            );
        }
    }
    let names = ["pelvis-T11", "T11-T7", "T7-T4"];
    for (seg, name) in t.segments.iter().zip(names) {
        s += &format!(
            "\n[[segment]]\nname = \"{name}\"\nstiffness = {}   # N/m x3, N m/rad x3\ndamping = {}     # N s/m x3, N m s/rad x3\n",
            v6(&seg.stiffness),
            v6(&seg.damping)
        );
    }
    s + &super::torso_toml::variation_toml(&t.variation)
}

// ---- Machine trajectories ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MachineTrajectoryToml {
    #[serde(default)]
    sgp1: Option<TrajectoryFile>,
    #[serde(default)]
    sgp2: Option<TrajectoryFile>,
    #[serde(default)]
    sgp3: Option<TrajectoryFile>,
}

/// Parse a machine trajectory: tables `[sgp1]`, `[sgp2]`, `[sgp3]`, each in the trajectory
/// format (`start`, `[[sgpk.segment]]`); an absent table holds that SGP at rest.
pub fn parse_machine_trajectory(text: &str, path: &Path) -> Result<MachineTrajectory, FileError> {
    let src = Source { path, text };
    let f: MachineTrajectoryToml = src.parse()?;
    let mut sgp = [None, None, None];
    for (k, t) in [&f.sgp1, &f.sgp2, &f.sgp3].into_iter().enumerate() {
        if let Some(t) = t {
            sgp[k] = Some(build_trajectory(&src, t, &format!("sgp{}.", k + 1))?);
        }
    }
    if sgp.iter().all(Option::is_none) {
        return Err(src.error(
            None,
            "",
            "a machine trajectory needs at least one of [sgp1], [sgp2], [sgp3]",
        ));
    }
    Ok(MachineTrajectory { sgp })
}

pub fn load_machine_trajectory(path: &Path) -> Result<MachineTrajectory, FileError> {
    parse_machine_trajectory(&read_text(path)?, path)
}

/// A machine trajectory in the format [`parse_machine_trajectory`] reads (metres and radians):
/// `comment` lines first, then `[sgpk]` for every SGP that has a trajectory.
pub fn machine_trajectory_toml(t: &MachineTrajectory, comment: &str) -> String {
    use crate::model::trajectory::SegmentKind;
    let v6 = |v: &[f64; 6]| {
        let s: Vec<String> = v.iter().map(|x| format!("{x:.9}")).collect();
        format!("[{}]", s.join(", "))
    };
    let mut s: String = comment.lines().map(|l| format!("# {l}\n")).collect();
    for (k, traj) in t.sgp.iter().enumerate() {
        let Some(traj) = traj else { continue };
        s += &format!("\n[sgp{}]\nstart = {}\n", k + 1, v6(&traj.start()));
        for seg in traj.segments() {
            s += &format!("[[sgp{}.segment]]\n", k + 1);
            s += &match seg.kind {
                SegmentKind::Cubic { to } => format!("kind = \"cubic\"\nto = {}\n", v6(&to)),
                SegmentKind::Quintic { to } => format!("kind = \"quintic\"\nto = {}\n", v6(&to)),
                SegmentKind::Hold => "kind = \"hold\"\n".to_string(),
                SegmentKind::Sine {
                    amplitude,
                    frequency,
                } => format!(
                    "kind = \"sine\"\namplitude = {}\nfrequency = {frequency}\n",
                    v6(&amplitude)
                ),
            };
            s += &format!("duration = {}\n", seg.duration);
        }
    }
    s
}
