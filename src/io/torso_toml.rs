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
    /// How the torso changes over a session (optional; constant without it).
    #[serde(default)]
    variation: Option<VariationToml>,
}

/// A torso file's `[variation]` table (also a coupled-torso file's, `crate::io::machine_toml`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct VariationToml {
    /// The patient tenses: stiffness x (1 + step_fraction) from step_at_s over step_rise_s.
    step_at_s: Option<Spanned<f64>>,
    step_fraction: Option<Spanned<f64>>,
    step_rise_s: Option<Spanned<f64>>,
    /// Every stiffness x (1 + drift_per_min t / 60 s): a slow linear drift, at least -1.
    drift_per_min: Option<Spanned<f64>>,
    /// Breathing: the rest pose moves along a direction of {A}.
    breathing_amplitude_mm: Option<Spanned<f64>>,
    breathing_frequency_hz: Option<Spanned<f64>>,
    breathing_direction: Option<Spanned<[f64; 3]>>,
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
    let mut torso = Torso::new(elements, rest);
    if let Some(v) = &f.variation {
        torso.variation = variation(&src, v)?;
    }
    Ok(torso)
}

pub(super) fn variation(
    src: &Source,
    v: &VariationToml,
) -> Result<crate::model::torso::TorsoVariation, FileError> {
    use crate::model::torso::{Breathing, StiffnessStep, TorsoVariation};
    let num = |x: &Option<Spanned<f64>>, key: &str, min: f64| -> Result<Option<f64>, FileError> {
        let Some(x) = x else { return Ok(None) };
        let k = format!("variation.{key}");
        let value = src.finite(x, &k)?;
        if value < min {
            return Err(src.error(Some(x.span()), &k, format!("must be >= {min}, got {value}")));
        }
        Ok(Some(value))
    };
    let step = match (
        num(&v.step_at_s, "step_at_s", 0.0)?,
        num(&v.step_fraction, "step_fraction", -0.9)?,
    ) {
        (Some(at_s), Some(fraction)) => Some(StiffnessStep {
            at_s,
            fraction,
            rise_s: num(&v.step_rise_s, "step_rise_s", 0.0)?.unwrap_or(0.2),
        }),
        (None, None) if v.step_rise_s.is_none() => None,
        _ => {
            return Err(src.error(
                None,
                "variation.step_at_s",
                "a stiffness step needs step_at_s and step_fraction (step_rise_s optional, 0.2 s)",
            ));
        }
    };
    let breathing = match (
        num(&v.breathing_amplitude_mm, "breathing_amplitude_mm", 0.0)?,
        num(&v.breathing_frequency_hz, "breathing_frequency_hz", 0.0)?,
    ) {
        (Some(a), Some(f)) => {
            let d = match &v.breathing_direction {
                Some(d) => Vec3::from(src.finite3(d, "variation.breathing_direction")?),
                None => Vec3::x(),
            };
            if d.norm() < 1e-9 {
                return Err(src.error(
                    v.breathing_direction.as_ref().map(|d| d.span()),
                    "variation.breathing_direction",
                    "must not be zero",
                ));
            }
            Some(Breathing {
                amplitude_m: a * 1e-3,
                frequency_hz: f,
                direction: d.normalize(),
            })
        }
        (None, None) if v.breathing_direction.is_none() => None,
        _ => {
            return Err(src.error(
                None,
                "variation.breathing_amplitude_mm",
                "breathing needs breathing_amplitude_mm and breathing_frequency_hz (breathing_direction optional, {A}'s x)",
            ));
        }
    };
    Ok(TorsoVariation {
        step,
        drift_per_min: num(&v.drift_per_min, "drift_per_min", -1.0)?.unwrap_or(0.0),
        breathing,
    })
}

/// A torso's variation as a file's `[variation]` table (empty for a constant torso), the
/// inverse of the parser.
pub fn variation_toml(v: &crate::model::torso::TorsoVariation) -> String {
    if v.is_constant() {
        return String::new();
    }
    let mut s = String::from("\n[variation]\n");
    if let Some(step) = &v.step {
        s += &format!(
            "step_at_s = {}\nstep_fraction = {}\nstep_rise_s = {}\n",
            step.at_s, step.fraction, step.rise_s
        );
    }
    if v.drift_per_min != 0.0 {
        s += &format!("drift_per_min = {}\n", v.drift_per_min);
    }
    if let Some(b) = &v.breathing {
        let d = b.direction;
        s += &format!(
            "breathing_amplitude_mm = {}\nbreathing_frequency_hz = {}\nbreathing_direction = [{}, {}, {}]\n",
            b.amplitude_m * 1e3,
            b.frequency_hz,
            d.x,
            d.y,
            d.z
        );
    }
    s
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
