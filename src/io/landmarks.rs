//! Landmark files (`*.landmarks.json`): the vertebra centres C7..S1 of a patient in the patient
//! frame, and the Cobb angle recorded with them.
//!
//! ```json
//! {"units": "m", "frame": "patient: x anterior, y left, z superior, origin S1",
//!  "vertebrae": {"C7": [x, y, z], "T1": [x, y, z], ..., "S1": [x, y, z]}, "cobb_deg": 35.0}
//! ```
//! Optional keys: "name", "synthetic" (true for generated patients), "generator".

use super::{FileError, read_text};
use crate::model::pose::Vec3;
use crate::patient::spine::{Spine, VERTEBRAE, vertebra_index};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    synthetic: Option<bool>,
    units: String,
    frame: String,
    vertebrae: BTreeMap<String, [f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cobb_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    generator: Option<serde_json::Value>,
}

#[derive(Clone, Debug)]
pub struct Landmarks {
    pub name: Option<String>,
    pub synthetic: bool,
    pub frame: String,
    /// The spine through the vertebra centres (metres).
    pub spine: Spine,
    /// The Cobb angle the file records (deg), if any.
    pub cobb_deg: Option<f64>,
}

fn error(path: &Path, key: Option<&str>, message: impl Into<String>) -> FileError {
    FileError {
        file: path.to_path_buf(),
        line: None,
        key: key.map(String::from),
        message: message.into(),
    }
}

pub fn parse_landmarks(text: &str, path: &Path) -> Result<Landmarks, FileError> {
    let f: File = serde_json::from_str(text).map_err(|e| FileError {
        file: path.to_path_buf(),
        line: Some(e.line()),
        key: None,
        message: e.to_string(),
    })?;
    let scale = match f.units.as_str() {
        "m" => 1.0,
        "mm" => 1e-3,
        other => {
            return Err(error(
                path,
                Some("units"),
                format!("unknown unit \"{other}\", expected \"m\" or \"mm\""),
            ));
        }
    };
    if let Some(unknown) = f.vertebrae.keys().find(|k| vertebra_index(k).is_none()) {
        return Err(error(
            path,
            Some(&format!("vertebrae.{unknown}")),
            "not a vertebra from C7 to S1",
        ));
    }
    let mut centres = Vec::with_capacity(VERTEBRAE.len());
    for v in VERTEBRAE {
        let key = format!("vertebrae.{v}");
        let c = f
            .vertebrae
            .get(v)
            .ok_or_else(|| error(path, Some(&key), "missing (C7 to S1 are all needed)"))?;
        if !c.iter().all(|x| x.is_finite()) {
            return Err(error(path, Some(&key), "has a non-finite coordinate"));
        }
        centres.push(Vec3::from(*c) * scale);
    }
    let spine = Spine::new(centres).map_err(|e| error(path, Some("vertebrae"), e.to_string()))?;
    Ok(Landmarks {
        name: f.name,
        synthetic: f.synthetic.unwrap_or(false),
        frame: f.frame,
        spine,
        cobb_deg: f.cobb_deg,
    })
}

pub fn load_landmarks(path: &Path) -> Result<Landmarks, FileError> {
    parse_landmarks(&read_text(path)?, path)
}

/// The patient frame every project file uses.
pub const PATIENT_FRAME: &str =
    "patient: x anterior, y to the patient's left, z superior; origin at S1";

/// Write a landmark file in metres.
pub fn write_landmarks(
    path: &Path,
    name: &str,
    synthetic: bool,
    vertebrae: &[(&str, Vec3)],
    cobb_deg: Option<f64>,
    generator: Option<serde_json::Value>,
) -> Result<(), FileError> {
    let f = File {
        name: Some(name.to_string()),
        synthetic: Some(synthetic),
        units: "m".into(),
        frame: PATIENT_FRAME.into(),
        vertebrae: vertebrae
            .iter()
            .map(|(n, c)| (n.to_string(), [c.x, c.y, c.z]))
            .collect(),
        cobb_deg,
        generator,
    };
    let text = serde_json::to_string_pretty(&f).map_err(|e| error(path, None, e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(|e| error(path, None, format!("cannot write: {e}")))
}
