//! Landmarks from other tools, in other frames: a file's declared frame is converted (never read
//! as the patient frame), an unknown or missing one is refused naming the file and the key, and
//! 3D Slicer's markups JSON and fiducial CSV are read with their frames and labels. The files
//! here are written as those tools write them (Slicer's markups schema v1.0.3, its fcsv 4.x).

use scolio_studio::io::landmarks::{load_landmarks, parse_landmarks};
use scolio_studio::patient::spine::VERTEBRAE;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scolio-lm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The shipped 35 deg patient's vertebra centres in the patient frame (m).
fn shipped() -> Vec<[f64; 3]> {
    let l = load_landmarks(&root().join("scans/synthetic_right_thoracic_35deg.landmarks.json"))
        .unwrap();
    l.spine.centres.iter().map(|c| [c.x, c.y, c.z]).collect()
}

/// Patient-frame metres to LPS millimetres, as a scanner or Slicer writes them: x toward the
/// patient's left, y posterior, z superior.
fn to_lps_mm(c: &[f64; 3]) -> [f64; 3] {
    [c[1] * 1e3, -c[0] * 1e3, c[2] * 1e3]
}

fn cobb(l: &scolio_studio::io::landmarks::Landmarks) -> f64 {
    scolio_studio::plan::major_cobb(&l.spine)
}

/// The shipped patient's major Cobb angle as the project reads its own file (34.99 deg).
fn shipped_cobb() -> f64 {
    cobb(
        &load_landmarks(&root().join("scans/synthetic_right_thoracic_35deg.landmarks.json"))
            .unwrap(),
    )
}

fn project_file(frame: &str, centres: &[[f64; 3]], units: &str) -> String {
    let v: Vec<String> = VERTEBRAE
        .iter()
        .zip(centres)
        .map(|(n, c)| format!("\"{n}\": [{}, {}, {}]", c[0], c[1], c[2]))
        .collect();
    format!(
        "{{\"units\": \"{units}\", \"frame\": \"{frame}\", \"vertebrae\": {{{}}}}}",
        v.join(", ")
    )
}

#[test]
fn a_declared_lps_frame_is_converted_not_read_as_the_patient_frame() {
    let lps: Vec<[f64; 3]> = shipped().iter().map(to_lps_mm).collect();
    let p = Path::new("scan.landmarks.json");
    let converted = parse_landmarks(&project_file("LPS", &lps, "mm"), p).unwrap();
    assert!(
        (cobb(&converted) - shipped_cobb()).abs() < 1e-9,
        "{}",
        cobb(&converted)
    );
    for (a, b) in converted.spine.centres.iter().zip(shipped()) {
        assert!((a - nalgebra::Vector3::from(b)).norm() < 1e-12);
    }
    // RAS (x right, y anterior) too.
    let ras: Vec<[f64; 3]> = shipped().iter().map(|c| [-c[1], c[0], c[2]]).collect();
    let r = parse_landmarks(&project_file("ras", &ras, "m"), p).unwrap();
    assert!((cobb(&r) - shipped_cobb()).abs() < 1e-9);
    // The same numbers taken as the patient frame would be a quiet wrong angle: the frame is
    // what makes the difference.
    let wrong = parse_landmarks(&project_file("ALS", &lps, "mm"), p).unwrap();
    assert!(
        (cobb(&wrong) - shipped_cobb()).abs() > 5.0,
        "{}",
        cobb(&wrong)
    );
}

#[test]
fn an_unknown_or_missing_frame_is_refused_naming_the_key() {
    let p = Path::new("x.landmarks.json");
    for bad in ["XYZ", "LLS", "scanner", "LP"] {
        let e = parse_landmarks(&project_file(bad, &shipped(), "m"), p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("frame"), "{bad}: {e}");
        assert!(
            e.to_string().contains(bad) && e.to_string().contains("LPS"),
            "{e}"
        );
    }
    let no_frame = project_file("ALS", &shipped(), "m").replace("\"frame\": \"ALS\", ", "");
    let e = parse_landmarks(&no_frame, p).unwrap_err();
    assert!(e.to_string().contains("frame"), "{e}");
    assert_eq!(e.file, p);
}

/// A Slicer markups file of the shipped spine in LPS mm, labels as a user types them.
fn mrk_json(skip: Option<&str>) -> String {
    let points: Vec<String> = VERTEBRAE
        .iter()
        .zip(shipped())
        .enumerate()
        .filter(|(_, (n, _))| Some(**n) != skip)
        .map(|(i, (n, c))| {
            let p = to_lps_mm(&c);
            // "T07" and "T7 body" as well as "T7".
            let label = match i % 3 {
                0 => n.to_string(),
                1 => format!("{}{:02}", &n[..1], n[1..].parse::<u32>().unwrap()),
                _ => format!("{n} body"),
            };
            format!(
                r#"{{"id": "{}", "label": "{label}", "description": "", "associatedNodeID": "", "position": [{}, {}, {}], "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0], "selected": true, "locked": false, "visibility": true, "positionStatus": "defined"}}"#,
                i + 1,
                p[0],
                p[1],
                p[2]
            )
        })
        .collect();
    format!(
        r#"{{"@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
"markups": [{{"type": "Fiducial", "coordinateSystem": "LPS", "coordinateUnits": "mm", "locked": false, "fixedNumberOfControlPoints": false, "labelFormat": "%N-%d",
"lastUsedControlPointNumber": {n}, "controlPoints": [{points}], "measurements": [],
"display": {{"visibility": true, "opacity": 1.0, "color": [0.4, 1.0, 1.0]}}}}]}}"#,
        n = points.len(),
        points = points.join(",\n")
    )
}

#[test]
fn slicer_markups_json_is_read_in_its_coordinate_system() {
    let dir = scratch("mrk");
    let path = dir.join("spine.mrk.json");
    std::fs::write(&path, mrk_json(None)).unwrap();
    let l = load_landmarks(&path).unwrap();
    assert!((cobb(&l) - shipped_cobb()).abs() < 1e-9, "{}", cobb(&l));
    assert_eq!(l.frame, "LPS");
    // A missing vertebra is named.
    std::fs::write(&path, mrk_json(Some("L3"))).unwrap();
    let e = load_landmarks(&path).unwrap_err();
    assert!(e.to_string().contains("L3"), "{e}");
    // And `scolio cobb` reads it as the patient's spine.
    std::fs::write(&path, mrk_json(None)).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["cobb", "--landmarks"])
        .arg(&path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("35.0"), "{text}");
}

#[test]
fn slicer_fcsv_is_read_with_its_header_frame_and_labels() {
    let dir = scratch("fcsv");
    let rows = |skip: Option<&str>| -> String {
        VERTEBRAE
            .iter()
            .zip(shipped())
            .enumerate()
            .filter(|(_, (n, _))| Some(**n) != skip)
            .map(|(i, (n, c))| {
                // Slicer 4's fcsv holds RAS here (CoordinateSystem = 0).
                let p = [-c[1] * 1e3, c[0] * 1e3, c[2] * 1e3];
                format!(
                    "vtkMRMLMarkupsFiducialNode_{i},{},{},{},0,0,0,1,1,1,0,{n},,vtkMRMLScalarVolumeNode1\n",
                    p[0], p[1], p[2]
                )
            })
            .collect()
    };
    let header = "# Markups fiducial file version = 4.10\n# CoordinateSystem = 0\n# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n";
    let path = dir.join("spine.fcsv");
    std::fs::write(&path, format!("{header}{}", rows(None))).unwrap();
    let l = load_landmarks(&path).unwrap();
    assert!((cobb(&l) - shipped_cobb()).abs() < 1e-9, "{}", cobb(&l));
    assert_eq!(l.frame, "RAS");
    std::fs::write(&path, format!("{header}{}", rows(Some("T12")))).unwrap();
    assert!(
        load_landmarks(&path)
            .unwrap_err()
            .to_string()
            .contains("T12")
    );
    // No declared frame: refused, not guessed.
    let bare = header.replace("# CoordinateSystem = 0\n", "");
    std::fs::write(&path, format!("{bare}{}", rows(None))).unwrap();
    let e = load_landmarks(&path).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("CoordinateSystem"), "{e}");
    // A coordinate that is not a number names its line.
    let mut text = format!("{header}{}", rows(None));
    text = text.replacen(
        "vtkMRMLMarkupsFiducialNode_0,",
        "vtkMRMLMarkupsFiducialNode_0,abc",
        1,
    );
    std::fs::write(&path, &text).unwrap();
    let e = load_landmarks(&path).unwrap_err();
    assert_eq!(e.line, Some(4), "{e}");
}
