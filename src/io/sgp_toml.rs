//! The SGP description file (assets/exoskeleton/sgp2.toml holds the paper's Table 1).
//! Lengths in m or mm, masses in kg or g, inertias in kg m^2, kg mm^2 or g mm^2, forces in N,
//! gravity in m/s^2; the `[units]` table says which. Unknown keys are refused.

use super::{FileError, Source, read_text};
use crate::model::pose::{Mat3, Vec3};
use crate::model::sgp::{Actuator, CoriolisForm, Limb, Provenance, Sgp, TransverseInertia};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// The paper's SGP2 (Table 1), shipped in the binary.
pub const SGP2_TOML: &str = include_str!("../../assets/exoskeleton/sgp2.toml");

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    provenance: Spanned<String>,
    source: String,
    units: Units,
    base_joints: Columns,
    platform_joints: Columns,
    platform: Platform,
    limb: LimbFile,
    actuator: ActuatorFile,
    model: ModelFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Units {
    length: Spanned<String>,
    mass: Spanned<String>,
    inertia: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Columns {
    x: Spanned<[f64; 6]>,
    y: Spanned<[f64; 6]>,
    z: Spanned<[f64; 6]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Platform {
    mass: Spanned<f64>,
    inertia: Spanned<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimbFile {
    cylinder_mass: Spanned<f64>,
    piston_mass: Spanned<f64>,
    cylinder_com: Spanned<f64>,
    piston_com: Spanned<f64>,
    cylinder_inertia: Spanned<[f64; 3]>,
    piston_inertia: Spanned<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatorFile {
    max_force: Spanned<f64>,
    stroke: Spanned<f64>,
    retracted_length: Spanned<[f64; 6]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    transverse_inertia: Spanned<String>,
    coriolis: Spanned<String>,
    gravity: Spanned<[f64; 3]>,
}

fn points(src: &Source, c: &Columns, table: &str, scale: f64) -> Result<[Vec3; 6], FileError> {
    let x = src.finite6(&c.x, &format!("{table}.x"))?;
    let y = src.finite6(&c.y, &format!("{table}.y"))?;
    let z = src.finite6(&c.z, &format!("{table}.z"))?;
    Ok(std::array::from_fn(|i| Vec3::new(x[i], y[i], z[i]) * scale))
}

/// A number that must be finite and > 0 (or >= 0 when `allow_zero`).
fn positive(src: &Source, v: &Spanned<f64>, key: &str, allow_zero: bool) -> Result<f64, FileError> {
    let x = src.finite(v, key)?;
    if x > 0.0 || (allow_zero && x == 0.0) {
        Ok(x)
    } else {
        let bound = if allow_zero { ">= 0" } else { "> 0" };
        Err(src.error(Some(v.span()), key, format!("must be {bound}, got {x}")))
    }
}

fn moments(src: &Source, v: &Spanned<[f64; 3]>, key: &str, scale: f64) -> Result<Vec3, FileError> {
    let m = src.finite3(v, key)?;
    if let Some(k) = m.iter().position(|x| *x < 0.0) {
        return Err(src.error(
            Some(v.span()),
            &format!("{key}[{k}]"),
            "an inertia cannot be negative",
        ));
    }
    Ok(Vec3::from(m) * scale)
}

/// Parse an SGP from TOML text; `path` names the source in errors.
pub fn parse_sgp(text: &str, path: &Path) -> Result<Sgp, FileError> {
    let src = Source { path, text };
    let f: File = src.parse()?;
    let length = src.choice(
        &f.units.length,
        "units.length",
        "unit",
        &[("m", 1.0), ("mm", 1e-3)],
    )?;
    let mass = src.choice(
        &f.units.mass,
        "units.mass",
        "unit",
        &[("kg", 1.0), ("g", 1e-3)],
    )?;
    let inertia = src.choice(
        &f.units.inertia,
        "units.inertia",
        "unit",
        &[("kg m^2", 1.0), ("kg mm^2", 1e-6), ("g mm^2", 1e-9)],
    )?;
    let provenance = match f.provenance.get_ref().as_str() {
        "measured" => Provenance::Measured(f.source.clone()),
        "derived" => Provenance::Derived(f.source.clone()),
        other => {
            return Err(src.error(
                Some(f.provenance.span()),
                "provenance",
                format!("unknown value \"{other}\", expected \"measured\" or \"derived\""),
            ));
        }
    };
    let retracted = src.finite6(&f.actuator.retracted_length, "actuator.retracted_length")?;
    if let Some(k) = retracted.iter().position(|x| *x <= 0.0) {
        return Err(src.error(
            Some(f.actuator.retracted_length.span()),
            &format!("actuator.retracted_length[{k}]"),
            "must be > 0",
        ));
    }
    let sgp = Sgp {
        name: f.name.clone(),
        provenance,
        base_joints: points(&src, &f.base_joints, "base_joints", length)?,
        platform_joints: points(&src, &f.platform_joints, "platform_joints", length)?,
        platform_mass: positive(&src, &f.platform.mass, "platform.mass", false)? * mass,
        platform_inertia: Mat3::from_diagonal(&moments(
            &src,
            &f.platform.inertia,
            "platform.inertia",
            inertia,
        )?),
        limb: Limb {
            cylinder_mass: positive(&src, &f.limb.cylinder_mass, "limb.cylinder_mass", false)?
                * mass,
            piston_mass: positive(&src, &f.limb.piston_mass, "limb.piston_mass", false)? * mass,
            cylinder_com: positive(&src, &f.limb.cylinder_com, "limb.cylinder_com", true)? * length,
            piston_com: positive(&src, &f.limb.piston_com, "limb.piston_com", true)? * length,
            cylinder_inertia: moments(
                &src,
                &f.limb.cylinder_inertia,
                "limb.cylinder_inertia",
                inertia,
            )?,
            piston_inertia: moments(&src, &f.limb.piston_inertia, "limb.piston_inertia", inertia)?,
        },
        actuator: Actuator {
            max_force: positive(&src, &f.actuator.max_force, "actuator.max_force", false)?,
            stroke: positive(&src, &f.actuator.stroke, "actuator.stroke", false)? * length,
            retracted_length: retracted.map(|x| x * length),
        },
        gravity: Vec3::from(src.finite3(&f.model.gravity, "model.gravity")?),
        transverse_inertia: src.choice(
            &f.model.transverse_inertia,
            "model.transverse_inertia",
            "value",
            &[
                ("cylinder", TransverseInertia::Cylinder),
                (
                    "cylinder_plus_piston",
                    TransverseInertia::CylinderPlusPiston,
                ),
            ],
        )?,
        coriolis: src.choice(
            &f.model.coriolis,
            "model.coriolis",
            "value",
            &[
                ("derived", CoriolisForm::Derived),
                ("paper_eq14", CoriolisForm::PaperEq14),
            ],
        )?,
    };
    sgp.validate()
        .map_err(|e| src.error(None, "", e.to_string()))?;
    Ok(sgp)
}

/// Load an SGP file.
pub fn load_sgp(path: &Path) -> Result<Sgp, FileError> {
    parse_sgp(&read_text(path)?, path)
}

/// The shipped SGP2 of the paper's Table 1.
pub fn paper_sgp2() -> Sgp {
    parse_sgp(SGP2_TOML, Path::new("assets/exoskeleton/sgp2.toml"))
        .expect("the shipped sgp2.toml is valid (tested)")
}
