//! Torso files: the tissue mass-spring-dampers of eq 18, one `[[pad]]` each.
//! assets/torso/sagittal.toml is the paper's section 5.1 spring; six_pads.toml six pads.

use super::{FileError, Source, read_text};
use crate::model::pose::{Pose, Vec3};
use crate::model::torso::{ContactElement, Torso};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

pub const SAGITTAL_TOML: &str = include_str!("../../assets/torso/sagittal.toml");
pub const SIX_PADS_TOML: &str = include_str!("../../assets/torso/six_pads.toml");

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    /// Free text for the reader of the file; the engine does not use it.
    #[serde(default)]
    #[allow(dead_code)]
    description: String,
    pad: Vec<Pad>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Pad {
    point: Spanned<[f64; 3]>,
    direction: Spanned<[f64; 3]>,
    stiffness: Spanned<f64>,
    damping: Spanned<f64>,
    mass: Spanned<f64>,
}

/// Parse a torso description; the rest pose chi_e is the platform's start pose.
pub fn parse_torso(text: &str, path: &Path, rest: Pose) -> Result<Torso, FileError> {
    let src = Source { path, text };
    let f: File = src.parse()?;
    let mut elements = Vec::with_capacity(f.pad.len());
    for (k, pad) in f.pad.iter().enumerate() {
        let key = |name: &str| format!("pad[{k}].{name}");
        let non_negative = |v: &Spanned<f64>, name: &str| -> Result<f64, FileError> {
            let x = src.finite(v, &key(name))?;
            if x < 0.0 {
                return Err(src.error(
                    Some(v.span()),
                    &key(name),
                    format!("must be >= 0, got {x}"),
                ));
            }
            Ok(x)
        };
        let direction = Vec3::from(src.finite3(&pad.direction, &key("direction"))?);
        let norm = direction.norm();
        if norm < 1e-9 {
            return Err(src.error(
                Some(pad.direction.span()),
                &key("direction"),
                "must not be zero",
            ));
        }
        elements.push(ContactElement {
            point: Vec3::from(src.finite3(&pad.point, &key("point"))?),
            direction: direction / norm,
            stiffness: non_negative(&pad.stiffness, "stiffness")?,
            damping: non_negative(&pad.damping, "damping")?,
            mass: non_negative(&pad.mass, "mass")?,
        });
    }
    Ok(Torso { elements, rest })
}

pub fn load_torso(path: &Path, rest: Pose) -> Result<Torso, FileError> {
    parse_torso(&read_text(path)?, path, rest)
}

/// The shipped torso models: "sagittal" (section 5.1) or "six" (six pads).
pub fn shipped_torso(name: &str, rest: Pose) -> Option<Torso> {
    let (text, file) = match name {
        "sagittal" => (SAGITTAL_TOML, "assets/torso/sagittal.toml"),
        "six" => (SIX_PADS_TOML, "assets/torso/six_pads.toml"),
        "none" => return Some(Torso::none(rest)),
        _ => return None,
    };
    Some(parse_torso(text, Path::new(file), rest).expect("shipped torso files are valid (tested)"))
}
