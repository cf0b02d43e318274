//! Landmark files: the vertebra centres C7..S1 of a patient, in a declared frame converted to the
//! patient frame on load (docs/cli.md, "Landmark files"): the project's `*.landmarks.json`, and
//! 3D Slicer's markups JSON (`*.mrk.json`) and fiducial CSV (`*.fcsv`), labels mapped to
//! vertebrae. A missing or unknown frame is refused, never read as the patient frame.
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

/// Where each axis of a frame points, by its anatomical letter (the code medical imaging uses:
/// each letter names the direction its axis increases toward), as a unit vector of the patient
/// frame {P} (x anterior, y left, z superior).
fn letter_axis(c: char) -> Option<Vec3> {
    Some(match c {
        'A' => Vec3::new(1.0, 0.0, 0.0),
        'P' => Vec3::new(-1.0, 0.0, 0.0),
        'L' => Vec3::new(0.0, 1.0, 0.0),
        'R' => Vec3::new(0.0, -1.0, 0.0),
        'S' => Vec3::new(0.0, 0.0, 1.0),
        'I' => Vec3::new(0.0, 0.0, -1.0),
        _ => return None,
    })
}

/// The project's patient frame as a code: x anterior, y left, z superior.
pub const PATIENT_FRAME_CODE: &str = "ALS";

/// The rotation from a frame's coordinates to the patient frame's, for its declared name: a
/// three-letter anatomical code (`LPS` as DICOM and 3D Slicer's files, `RAS` as Slicer's world,
/// `ALS` the project's own), case-insensitive, one letter of each pair R/L, A/P, S/I; or the
/// project's patient frame by its description (`PATIENT_FRAME`). Any other name is refused.
pub fn frame_rotation(frame: &str) -> Result<crate::model::pose::Mat3, String> {
    let f = frame.trim();
    if f == PATIENT_FRAME || f.eq_ignore_ascii_case("patient") {
        return Ok(crate::model::pose::Mat3::identity());
    }
    let code: Vec<char> = f.to_ascii_uppercase().chars().collect();
    let axes: Option<Vec<Vec3>> = code.iter().map(|c| letter_axis(*c)).collect();
    let refuse = || {
        format!(
            "unknown frame \"{frame}\": expected a three-letter anatomical code such as \"LPS\", \"RAS\" or \"{PATIENT_FRAME_CODE}\" (the patient frame: x anterior, y left, z superior), one letter of each pair R/L, A/P, S/I"
        )
    };
    match axes {
        Some(a) if a.len() == 3 => {
            let m = crate::model::pose::Mat3::from_columns(&[a[0], a[1], a[2]]);
            // One letter of each pair: the axes are orthogonal.
            if (m.transpose() * m - crate::model::pose::Mat3::identity()).norm() > 1e-12 {
                return Err(refuse());
            }
            Ok(m)
        }
        _ => Err(refuse()),
    }
}

/// The vertebra a landmark's label names: `T7`, `t7`, `T07`, `T7 centre`, `T7-body` name T7;
/// `None` for a label that names none.
pub fn vertebra_of_label(label: &str) -> Option<&'static str> {
    let l = label.trim().to_ascii_uppercase();
    let mut chars = l.chars();
    let region = chars.next()?;
    let digits: String = chars.take_while(|c| c.is_ascii_digit()).collect();
    let rest = &l[1 + digits.len()..];
    // After the number only a separator and words may follow (not "T7A").
    if digits.is_empty()
        || rest
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphanumeric())
    {
        return None;
    }
    let n: u32 = digits.parse().ok()?;
    let name = format!("{region}{n}");
    VERTEBRAE.iter().copied().find(|v| *v == name)
}

/// Landmarks from named points in a declared frame and unit (`scale` to metres): each point
/// converted to the patient frame; every vertebra C7..S1 needed, each once.
fn from_points<'a>(
    path: &Path,
    points: impl Iterator<Item = (&'a str, [f64; 3], String)>,
    rotation: &crate::model::pose::Mat3,
    scale: f64,
    name: Option<String>,
    frame: String,
) -> Result<Landmarks, FileError> {
    let mut found: BTreeMap<&'static str, Vec3> = BTreeMap::new();
    for (label, c, key) in points {
        let Some(v) = vertebra_of_label(label) else {
            continue;
        };
        if !c.iter().all(|x| x.is_finite()) {
            return Err(error(path, Some(&key), "has a non-finite coordinate"));
        }
        if found.insert(v, rotation * Vec3::from(c) * scale).is_some() {
            return Err(error(path, Some(&key), format!("{v} is given twice")));
        }
    }
    let missing: Vec<&str> = VERTEBRAE
        .iter()
        .copied()
        .filter(|v| !found.contains_key(v))
        .collect();
    if !missing.is_empty() {
        let key = match missing.as_slice() {
            [one] => format!("vertebrae.{one}"),
            _ => "vertebrae".to_string(),
        };
        return Err(error(
            path,
            Some(&key),
            format!(
                "missing {} (the spine needs every vertebra from C7 to S1, labelled by name)",
                missing.join(", ")
            ),
        ));
    }
    let centres = VERTEBRAE.iter().map(|v| found[v]).collect();
    let spine = Spine::new(centres).map_err(|e| error(path, Some("vertebrae"), e.to_string()))?;
    Ok(Landmarks {
        name,
        synthetic: false,
        frame,
        spine,
        cobb_deg: None,
    })
}

/// A landmark file by its name: 3D Slicer's markups JSON (`*.mrk.json`), its older fiducial CSV
/// (`*.fcsv`), or the project's `*.landmarks.json`.
pub fn parse_landmarks(text: &str, path: &Path) -> Result<Landmarks, FileError> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".mrk.json") {
        return parse_slicer_markups(text, path);
    }
    if name.ends_with(".fcsv") {
        return parse_fcsv(text, path);
    }
    parse_project_landmarks(text, path)
}

/// The project's `*.landmarks.json`.
pub fn parse_project_landmarks(text: &str, path: &Path) -> Result<Landmarks, FileError> {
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
    let rotation = frame_rotation(&f.frame).map_err(|e| error(path, Some("frame"), e))?;
    if let Some(unknown) = f.vertebrae.keys().find(|k| vertebra_index(k).is_none()) {
        return Err(error(
            path,
            Some(&format!("vertebrae.{unknown}")),
            "not a vertebra from C7 to S1",
        ));
    }
    let mut l = from_points(
        path,
        f.vertebrae
            .iter()
            .map(|(k, c)| (k.as_str(), *c, format!("vertebrae.{k}"))),
        &rotation,
        scale,
        f.name,
        f.frame,
    )?;
    l.synthetic = f.synthetic.unwrap_or(false);
    l.cobb_deg = f.cobb_deg;
    Ok(l)
}

#[derive(Deserialize)]
struct SlicerFile {
    markups: Vec<SlicerMarkup>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct SlicerMarkup {
    #[serde(default)]
    coordinate_system: Option<String>,
    #[serde(default)]
    coordinate_units: Option<String>,
    #[serde(default)]
    control_points: Vec<SlicerPoint>,
}

#[derive(Deserialize)]
struct SlicerPoint {
    #[serde(default)]
    label: String,
    #[serde(default)]
    position: Option<[f64; 3]>,
}

/// 3D Slicer's markups JSON (`*.mrk.json`): the control points of its first markup, labelled by
/// vertebra, in its `coordinateSystem` (`LPS` or `RAS`; Slicer writes LPS) and
/// `coordinateUnits` (`mm`, Slicer's only unit; `m` is read too).
pub fn parse_slicer_markups(text: &str, path: &Path) -> Result<Landmarks, FileError> {
    let f: SlicerFile = serde_json::from_str(text).map_err(|e| FileError {
        file: path.to_path_buf(),
        line: Some(e.line()),
        key: None,
        message: e.to_string(),
    })?;
    let m = f
        .markups
        .first()
        .ok_or_else(|| error(path, Some("markups"), "no markup in the file"))?;
    let frame = m.coordinate_system.clone().ok_or_else(|| {
        error(
            path,
            Some("markups[0].coordinateSystem"),
            "missing: the points' frame must be declared (LPS or RAS)",
        )
    })?;
    let rotation =
        frame_rotation(&frame).map_err(|e| error(path, Some("markups[0].coordinateSystem"), e))?;
    let scale = match m.coordinate_units.as_deref().unwrap_or("mm") {
        "mm" => 1e-3,
        "m" => 1.0,
        other => {
            return Err(error(
                path,
                Some("markups[0].coordinateUnits"),
                format!("unknown unit \"{other}\", expected \"mm\""),
            ));
        }
    };
    let mut points = Vec::with_capacity(m.control_points.len());
    for (i, p) in m.control_points.iter().enumerate() {
        let key = format!("markups[0].controlPoints[{i}].position");
        // A point Slicer has not placed has no position: it cannot be a vertebra's.
        let Some(c) = p.position else {
            if vertebra_of_label(&p.label).is_some() {
                return Err(error(
                    path,
                    Some(&key),
                    format!("{} is not placed", p.label),
                ));
            }
            continue;
        };
        points.push((p.label.as_str(), c, key));
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    from_points(path, points.into_iter(), &rotation, scale, name, frame)
}

/// 3D Slicer's older fiducial list (`*.fcsv`): `#` header lines (one says `CoordinateSystem =
/// LPS`, `RAS`, or Slicer 4's `0` for RAS and `1` for LPS), then `id,x,y,z,ow,ox,oy,oz,vis,sel,
/// lock,label,...` rows in mm.
pub fn parse_fcsv(text: &str, path: &Path) -> Result<Landmarks, FileError> {
    let mut frame: Option<String> = None;
    for line in text.lines().take_while(|l| l.starts_with('#')) {
        if let Some((k, v)) = line.trim_start_matches('#').split_once('=')
            && k.trim().eq_ignore_ascii_case("CoordinateSystem")
        {
            frame = Some(match v.trim() {
                "0" => "RAS".to_string(),
                "1" => "LPS".to_string(),
                other => other.to_string(),
            });
        }
    }
    let frame = frame.ok_or_else(|| {
        error(
            path,
            Some("CoordinateSystem"),
            "missing: the header must declare the points' frame (# CoordinateSystem = LPS)",
        )
    })?;
    let rotation = frame_rotation(&frame).map_err(|e| error(path, Some("CoordinateSystem"), e))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    // The file's line of each row: after the header's comment lines (csv skips them).
    let header_lines = text.lines().take_while(|l| l.starts_with('#')).count();
    for (i, r) in reader.records().enumerate() {
        let r = r.map_err(|e| error(path, None, e.to_string()))?;
        let at = header_lines + i + 1;
        let bad = |what: &str| FileError {
            file: path.to_path_buf(),
            line: Some(at),
            key: Some(what.into()),
            message: "not a number".into(),
        };
        let num = |k: usize, what: &str| -> Result<f64, FileError> {
            r.get(k)
                .and_then(|v| v.trim().parse::<f64>().ok())
                .ok_or_else(|| bad(what))
        };
        let c = [num(1, "x")?, num(2, "y")?, num(3, "z")?];
        let label = r.get(11).unwrap_or("").to_string();
        rows.push((label, c, format!("line {at}")));
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    from_points(
        path,
        rows.iter().map(|(l, c, k)| (l.as_str(), *c, k.clone())),
        &rotation,
        1e-3,
        name,
        frame,
    )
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
