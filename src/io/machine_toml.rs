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
use crate::model::coupled_torso::{CoupledTorso, Pad, TorsoLevel};
use crate::model::machine::{Exoskeleton, MachineTrajectory};
use crate::model::pose::Mat6;
use crate::model::pose::{Pose, Vec3, Vec6};
use crate::model::spine_chain::{self, SEGMENTS, SpineChain, VERTEBRAE};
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
    spine: Option<Spanned<SpineToml>>,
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
    name: Spanned<String>,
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
    area_cm2: Spanned<f64>,
}

/// The vertebral chain's rest and the factors on its segments (docs/cli.md "Torso files").
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpineToml {
    vertebrae: Spanned<Vec<[f64; 3]>>,
    rib_cage_factor: Spanned<f64>,
    in_vivo_factor: Spanned<f64>,
    damping_s: Spanned<f64>,
    #[serde(default)]
    strap_preload_n: Option<Spanned<f64>>,
    /// A factor on the whole chain's stiffness (1 where not given): a patient's spine stiffer
    /// or softer than the published segments and factors give.
    #[serde(default)]
    scale: Option<Spanned<f64>>,
}

/// One motion segment: its published diagonal stiffness, or a whole 6 x 6 matrix.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentToml {
    name: Spanned<String>,
    #[serde(default)]
    stiffness: Option<Spanned<[f64; 6]>>,
    #[serde(default)]
    matrix: Option<Spanned<[[f64; 6]; 6]>>,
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
    // The format before the chain (three segments, no [spine]) is named, not read as this one.
    #[derive(Deserialize)]
    struct HasSpine {
        spine: Option<toml::Value>,
    }
    if src.parse::<HasSpine>()?.spine.is_none() {
        return Err(src.error(
            None,
            "spine",
            "a coupled torso has a [spine] table (the vertebral chain: docs/cli.md \"Torso files\"); a file of the three-segment format before it is refused: regenerate it with `scolio rings`",
        ));
    }
    let f: TorsoFileToml = src.parse()?;
    let Some(spine) = &f.spine else {
        return Err(src.error(
            None,
            "spine",
            "a coupled torso has a [spine] table (the vertebral chain: docs/cli.md \"Torso files\"; \
             a file of the three-segment format before it is refused: regenerate it with `scolio rings`)",
        ));
    };
    let (span, spine) = (spine.span(), spine.get_ref());
    if f.level.len() != 3 {
        return Err(src.error(
            None,
            "level",
            format!(
                "a coupled torso has three [[level]] tables, found {}",
                f.level.len()
            ),
        ));
    }
    if f.segment.len() != SEGMENTS {
        return Err(src.error(
            Some(span),
            "segment",
            format!(
                "the chain has {SEGMENTS} motion segments (T1-T2 .. L5-S1), found {} [[segment]] tables",
                f.segment.len()
            ),
        ));
    }
    let rest = rest_centres(&src, spine)?;
    let rib = at_least(&src, &spine.rib_cage_factor, "spine.rib_cage_factor", false)?;
    let in_vivo = at_least(&src, &spine.in_vivo_factor, "spine.in_vivo_factor", false)?;
    let segments = segment_stiffness(&src, &f.segment)?;
    let driven: Vec<&str> = f.level.iter().map(|l| l.name.get_ref().as_str()).collect();
    let chain = SpineChain::new(
        rest,
        segments,
        rib,
        in_vivo,
        [driven[0], driven[1], driven[2]],
    )
    .map_err(|e| {
        let (span, key) = match &e {
            spine_chain::ChainError::Segment(j, _) => {
                (Some(f.segment[*j].name.span()), format!("segment[{j}]"))
            }
            spine_chain::ChainError::Rest(_) => {
                (Some(spine.vertebrae.span()), "spine.vertebrae".into())
            }
            spine_chain::ChainError::Driven(_) => (None, "level".into()),
        };
        src.error(span, &key, e.to_string())
    })?;
    let levels = f
        .level
        .iter()
        .enumerate()
        .map(|(k, l)| torso_level(&src, k, l))
        .collect::<Result<Vec<_>, _>>()?;
    let levels: [TorsoLevel; 3] = levels.try_into().expect("three levels");
    let mut torso = CoupledTorso::new(levels, chain, ring_rest);
    torso.spine_damping_s = at_least(&src, &spine.damping_s, "spine.damping_s", true)?;
    if let Some(scale) = &spine.scale {
        torso.spine_scale = at_least(&src, scale, "spine.scale", false)?;
    }
    if let Some(p) = &spine.strap_preload_n {
        torso.strap_preload_n = at_least(&src, p, "spine.strap_preload_n", true)?;
    }
    torso.validate().map_err(|e| src.error(None, "level", e))?;
    if let Some(v) = &f.variation {
        torso.variation = super::torso_toml::variation(&src, v)?;
    }
    Ok(torso)
}

/// `[spine] vertebrae`: the rest centres of C7..S1 in {H}, all finite.
fn rest_centres(src: &Source, spine: &SpineToml) -> Result<[Vec3; 19], FileError> {
    let rest_list = spine.vertebrae.get_ref();
    if rest_list.len() != VERTEBRAE.len() {
        return Err(src.error(
            Some(spine.vertebrae.span()),
            "spine.vertebrae",
            format!(
                "the rest centres of C7..S1: {} vertebrae, found {}",
                VERTEBRAE.len(),
                rest_list.len()
            ),
        ));
    }
    let mut rest = [Vec3::zeros(); 19];
    for (i, c) in rest_list.iter().enumerate() {
        if !c.iter().all(|x| x.is_finite()) {
            return Err(src.error(
                Some(spine.vertebrae.span()),
                &format!("spine.vertebrae[{i}]"),
                format!("{}'s centre is not finite", VERTEBRAE[i]),
            ));
        }
        rest[i] = Vec3::from(*c);
    }
    Ok(rest)
}

/// The `[[segment]]` tables in the chain's order (T1-T2 first): each a diagonal `stiffness` or a
/// full `matrix`.
fn segment_stiffness(src: &Source, segment: &[SegmentToml]) -> Result<[Mat6; SEGMENTS], FileError> {
    let mut segments = [Mat6::zeros(); SEGMENTS];
    for (j, seg) in segment.iter().enumerate() {
        let key = |n: &str| format!("segment[{j}].{n}");
        let name = spine_chain::segment_name(j);
        if seg.name.get_ref() != &name {
            return Err(src.error(
                Some(seg.name.span()),
                &key("name"),
                format!(
                    "segment {} is {name} (the chain's order, T1-T2 first)",
                    j + 1
                ),
            ));
        }
        segments[j] = match (&seg.stiffness, &seg.matrix) {
            (Some(d), None) => Mat6::from_diagonal(&non_negative6(src, d, &key("stiffness"))?),
            (None, Some(m)) => {
                let rows = m.get_ref();
                if let Some((r, _)) = rows
                    .iter()
                    .enumerate()
                    .find(|(_, row)| !row.iter().all(|x| x.is_finite()))
                {
                    return Err(src.error(
                        Some(m.span()),
                        &format!("{}[{r}]", key("matrix")),
                        "is not finite",
                    ));
                }
                Mat6::from_fn(|r, c| rows[r][c])
            }
            _ => {
                return Err(src.error(
                    Some(seg.name.span()),
                    &format!("segment[{j}]"),
                    "give its stiffness: `stiffness` (6, diagonal) or `matrix` (6 x 6), one of them",
                ));
            }
        };
    }
    Ok(segments)
}

/// One `[[level]]` table (a driven vertebra's ring: mass, inertia, pads).
fn torso_level(src: &Source, k: usize, l: &LevelToml) -> Result<TorsoLevel, FileError> {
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
    let mut areas = Vec::with_capacity(l.pad.len());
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
            stiffness: at_least(src, &p.stiffness, &pk("stiffness"), true)?,
            damping: at_least(src, &p.damping, &pk("damping"), true)?,
            mass: 0.0,
        });
        areas.push(at_least(src, &p.area_cm2, &pk("area_cm2"), false)? * 1e-4);
    }
    Ok(TorsoLevel {
        name: l.name.get_ref().clone(),
        centre: Vec3::zeros(),
        mass: at_least(src, &l.mass, &key("mass"), false)?,
        inertia: Vec3::from(inertia),
        pads,
        pad_area_m2: areas,
    })
}

pub fn load_coupled_torso(path: &Path, ring_rest: [Pose; 3]) -> Result<CoupledTorso, FileError> {
    parse_coupled_torso(&read_text(path)?, path, ring_rest)
}

/// The coupled torso in the format [`parse_coupled_torso`] reads: each segment's published
/// stiffness (`stiffness` where it is diagonal, else `matrix`) and the factors on it.
pub fn torso_toml(t: &CoupledTorso) -> String {
    let v3 = |v: &Vec3| format!("[{:.6}, {:.6}, {:.6}]", v.x, v.y, v.z);
    let list = |v: &[f64]| {
        let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        format!("[{}]", s.join(", "))
    };
    let mut s = String::from(
        "# The coupled torso of a machine (docs/model.md, \"The spine chain\"; docs/cli.md, \"Torso\n# files\"): the vertebral chain T1..L5 (S1 fixed, C7 carried by T1), its 17 motion segments,\n# and three levels (T11, T7, T4), each pressed by its ring's pads. SI units: m, kg, kg m^2, N/m,\n# N s/m, N m/rad; cm^2 for the pads' areas; centres in {H}, pads in {B_k}.\ndescription = \"coupled torso\"\n",
    );
    let chain = t.chain();
    let (rib, in_vivo) = chain.factors();
    s += "\n[spine]\nvertebrae = [   # C7..S1 at rest, m in {H}\n";
    for (name, c) in VERTEBRAE.iter().zip(chain.rest()) {
        s += &format!("  {},   # {name}\n", v3(c));
    }
    s += &format!(
        "]\nrib_cage_factor = {rib}     # on T1-T2 .. T10-T11's bending and axial rotation\nin_vivo_factor = {in_vivo}     # on every segment's bending and axial rotation (the calibration)\ndamping_s = {}     # the spine's damping, beta K\nstrap_preload_n = {}     # each pad's; 0: compression-only from rest\nscale = {}     # a factor on the whole chain's stiffness (1: as the segments and factors give it)\n",
        t.spine_damping_s, t.strap_preload_n, t.spine_scale
    );
    for j in 0..SEGMENTS {
        s += &format!(
            "\n[[segment]]\nname = \"{}\"\n",
            spine_chain::segment_name(j)
        );
        let k = &chain.base_segments()[j];
        if Mat6::from_diagonal(&k.diagonal()) == *k {
            s += &format!(
                "stiffness = {}   # N/m x3, N m/rad x3, before the factors\n",
                list(k.diagonal().as_slice())
            );
        } else {
            let rows: Vec<String> = (0..6)
                .map(|r| list(&(0..6).map(|c| k[(r, c)]).collect::<Vec<_>>()))
                .collect();
            s += &format!("matrix = [{}]   # before the factors\n", rows.join(", "));
        }
    }
    for l in &t.levels {
        s += &format!(
            "\n[[level]]\nname = \"{}\"\nmass = {}\ninertia = {}\n",
            l.name,
            l.mass,
            v3(&l.inertia)
        );
        for (p, a) in l.pads.iter().zip(&l.pad_area_m2) {
            s += &format!(
                "[[level.pad]]\npoint = {}\ndirection = {}\nstiffness = {}\ndamping = {}\narea_cm2 = {}\n",
                v3(&p.point),
                v3(&p.direction),
                p.stiffness,
                p.damping,
                a * 1e4
            );
        }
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
