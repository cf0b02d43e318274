//! `scolio synthesize`, `scolio cobb` and `scolio rings`.

use crate::model::machine::DRIVEN_RING_NAMES;
use clap::ValueEnum;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RingsArgs {
    /// The torso scan (STL, OBJ or PLY).
    #[arg(long)]
    pub scan: PathBuf,
    /// Its `*.landmarks.json`.
    #[arg(long)]
    pub landmarks: PathBuf,
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Tissue clearance between the torso and the rings (mm).
    #[arg(long, default_value_t = 5.0)]
    pub clearance_mm: f64,
    /// The scan's units, instead of detecting them.
    #[arg(long, value_enum)]
    pub units: Option<UnitsChoice>,
    /// The scan and landmarks are in the scanner's frame: place them in the patient frame
    /// (origin S1, z towards C7, x anterior) before fitting.
    #[arg(long)]
    pub place: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UnitsChoice {
    M,
    Mm,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PatientChoice {
    /// A right thoracic single curve, T4-T11 (the shipped default).
    RightThoracic,
    /// A right thoracic curve over a left lumbar one.
    DoubleCurve,
}

#[derive(clap::Args, Debug)]
pub struct SynthesizeArgs {
    #[arg(long, value_enum, default_value = "right-thoracic")]
    pub patient: PatientChoice,
    /// The single curve's Cobb angle (deg) [default: 35].
    #[arg(long)]
    pub cobb: Option<f64>,
    #[arg(long, default_value = "scans")]
    pub out_dir: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct CobbArgs {
    /// A `*.landmarks.json` file.
    #[arg(long)]
    pub landmarks: PathBuf,
    /// A TOML file of ring moves: `[T7] translation = [x, y, z]` (m, patient frame), optionally
    /// `rotation = [a, b, g]` (rad) about `centre = [x, y, z]`; the vertebra follows its ring.
    #[arg(long)]
    pub pose_file: Option<PathBuf>,
}

pub(super) fn synthesize_command(args: &SynthesizeArgs) -> Result<(), String> {
    use crate::io::landmarks::write_landmarks;
    use crate::io::mesh_io::write_ply;
    use crate::patient::spine::Spine;
    use crate::patient::synthetic::{CurveShape, SyntheticPatient, generate};

    let mut patient = match args.patient {
        PatientChoice::RightThoracic => SyntheticPatient::right_thoracic(),
        PatientChoice::DoubleCurve => SyntheticPatient::double_curve(),
    };
    if let Some(cobb) = args.cobb {
        if !(cobb.is_finite() && (0.0..=90.0).contains(&cobb)) {
            return Err(format!("--cobb must be within 0..90 deg, got {cobb}"));
        }
        match &mut patient.curve {
            CurveShape::Single { cobb_deg, .. } => *cobb_deg = cobb,
            CurveShape::Double { .. } => return Err("--cobb sets a single curve's angle".into()),
        }
    }
    let stem = match patient.curve {
        CurveShape::Single { cobb_deg, .. } => format!("synthetic_right_thoracic_{cobb_deg:.0}deg"),
        CurveShape::Double { .. } => "synthetic_double_curve".to_string(),
    };
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: {e}", args.out_dir.display()))?;
    let mut g = generate(&patient);
    g.surface.compute_normals();
    let spine = Spine::new(g.vertebrae.iter().map(|v| v.1).collect()).map_err(|e| e.to_string())?;
    let measured = spine.major_curve(1.0).map(|c| c.cobb_deg);
    let ply = args.out_dir.join(format!("{stem}.ply"));
    let json = args.out_dir.join(format!("{stem}.landmarks.json"));
    write_ply(
        &ply,
        &g.surface,
        &[
            "SYNTHETIC patient made by scolio-studio (not a real scan)",
            &patient.name,
            "units m; frame: patient, x anterior, y left, z superior, origin S1",
        ],
    )
    .map_err(|e| e.to_string())?;
    let generator = serde_json::json!({
        "tool": "scolio synthesize",
        "curve": format!("{:?}", patient.curve),
        "spine_length_m": patient.spine_length,
        "rib_hump_m": patient.rib_hump,
        "shoulder_asymmetry_m": patient.shoulder_asymmetry,
        "waist_asymmetry_m": patient.waist_asymmetry,
        "rows": patient.rows,
        "columns": patient.columns,
    });
    write_landmarks(
        &json,
        &format!("SYNTHETIC: {}", patient.name),
        true,
        &g.vertebrae,
        measured,
        Some(generator),
    )
    .map_err(|e| e.to_string())?;
    eprintln!(
        "wrote {} ({} triangles) and {} (Cobb {:.2} deg)",
        ply.display(),
        g.surface.triangles.len(),
        json.display(),
        measured.unwrap_or(0.0)
    );
    Ok(())
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DrivenMove {
    /// The ring's translation (m, patient frame).
    translation: toml::Spanned<[f64; 3]>,
    /// The ring's rotation, fixed-axis X-Y-Z angles (rad), about `centre`.
    #[serde(default)]
    rotation: Option<toml::Spanned<[f64; 3]>>,
    /// The ring's centre (m, patient frame) [default: the vertebra, which then only translates].
    #[serde(default)]
    centre: Option<toml::Spanned<[f64; 3]>>,
}

pub(super) fn cobb_command(args: &CobbArgs) -> Result<(), String> {
    use crate::io::landmarks::load_landmarks;
    use crate::patient::spine::{Spine, VERTEBRAE};

    let lm = load_landmarks(&args.landmarks).map_err(|e| e.to_string())?;
    let describe = |label: &str, spine: &Spine| {
        match spine.major_curve(1.0) {
            Some(c) => println!(
                "{label}: Cobb {:.1} deg, {} to {}, apex {} ({:.1} mm to the {})",
                c.cobb_deg,
                c.upper_end,
                c.lower_end,
                c.apex,
                c.apex_offset.abs() * 1e3,
                if c.apex_offset < 0.0 { "right" } else { "left" }
            ),
            None => println!("{label}: no coronal curve of 1 deg or more"),
        }
        for c in spine.curves(1.0) {
            println!(
                "  curve {} to {}: {:.1} deg, apex {}",
                c.upper_end, c.lower_end, c.cobb_deg, c.apex
            );
        }
    };
    describe("before", &lm.spine);
    let Some(path) = &args.pose_file else {
        return Ok(());
    };
    let text = crate::io::read_text(path).map_err(|e| e.to_string())?;
    let src = crate::io::Source { path, text: &text };
    let moves: std::collections::BTreeMap<String, DrivenMove> =
        src.parse().map_err(|e| e.to_string())?;
    let mut driven = Vec::new();
    for (name, m) in &moves {
        let Some(i) = VERTEBRAE.iter().position(|v| v == name) else {
            return Err(src
                .error(
                    Some(m.translation.span()),
                    name,
                    "not a vertebra from C7 to S1",
                )
                .to_string());
        };
        if !DRIVEN_RING_NAMES.contains(&name.as_str()) {
            return Err(src
                .error(
                    Some(m.translation.span()),
                    name,
                    "only T11, T7 and T4 are driven by rings",
                )
                .to_string());
        }
        use crate::model::pose::{Pose, Vec3};
        let finite = |v: &toml::Spanned<[f64; 3]>, key: &str| {
            src.finite3(v, &format!("{name}.{key}"))
                .map(Vec3::from)
                .map_err(|e| e.to_string())
        };
        let t = finite(&m.translation, "translation")?;
        let r = m
            .rotation
            .as_ref()
            .map(|v| finite(v, "rotation"))
            .transpose()?
            .unwrap_or_default();
        let vertebra = lm.spine.centres[i];
        let c = m
            .centre
            .as_ref()
            .map(|v| finite(v, "centre"))
            .transpose()?
            .unwrap_or(vertebra);
        // The vertebra follows its ring: v' = c + t + R (v - c).
        let ring = Pose::from_xyz_angles(&[0.0, 0.0, 0.0, r.x, r.y, r.z]);
        driven.push((VERTEBRAE[i], c + t + ring.rotation * (vertebra - c)));
    }
    // Vertebrae not in the file stay where they are.
    for name in DRIVEN_RING_NAMES {
        if !driven.iter().any(|(n, _)| *n == name) {
            let i = VERTEBRAE.iter().position(|v| *v == name).unwrap();
            driven.push((VERTEBRAE[i], lm.spine.centres[i]));
        }
    }
    let after = lm.spine.corrected(&driven).map_err(|e| e.to_string())?;
    describe("after", &after);
    Ok(())
}

/// `path` relative to the folder `base` (both must exist): `../scan.ply` for a scan beside the
/// output folder.
fn relative_to(path: &std::path::Path, base: &std::path::Path) -> Option<std::path::PathBuf> {
    use std::path::Component;
    let (p, b) = (path.canonicalize().ok()?, base.canonicalize().ok()?);
    let (pc, bc): (Vec<Component>, Vec<Component>) =
        (p.components().collect(), b.components().collect());
    let common = pc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return None; // another drive
    }
    let mut out = std::path::PathBuf::new();
    for _ in common..bc.len() {
        out.push("..");
    }
    for c in &pc[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
}

/// The machine of a patient's rings (SGPs derived from Table 1's, the coupled torso on its
/// spine), written as `machine.toml` with its files into `out_dir`.
fn write_patient_machine(
    scan: &std::path::Path,
    rings: &[crate::patient::rings::Ring],
    spine: &crate::patient::spine::Spine,
    out_dir: &std::path::Path,
) -> Result<(crate::model::machine::Exoskeleton, std::path::PathBuf), String> {
    use crate::patient::rings::{coupled_torso_of_rings, machine_of_rings};
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    // The scan as seen from the files' folder, so that the same patient gives the same files
    // wherever the folders are (as given when there is no relative way).
    let seen = relative_to(scan, out_dir).unwrap_or_else(|| scan.to_path_buf());
    let source = format!(
        "rings fitted to {} by scolio rings",
        seen.display().to_string().replace('\\', "/")
    );
    let table1 = crate::io::sgp_toml::paper_sgp2();
    let name = scan
        .file_stem()
        .map_or("patient".to_string(), |s| s.to_string_lossy().into_owned());
    let machine = machine_of_rings(&name, rings, &table1, &source);
    machine.validate().map_err(|e| e.to_string())?;
    let torso = coupled_torso_of_rings(rings, spine, &machine)?;
    torso.validate()?;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let file = crate::io::machine_toml::write_machine(out_dir, &machine, Some(&torso))
        .map_err(|e| e.to_string())?;
    Ok((machine, file))
}

/// `scolio rings`' machine of a scan (in the patient frame) and its landmarks, written into
/// `out_dir`; the machine file's path.
pub(super) fn derive_machine(
    scan: &std::path::Path,
    landmarks: &std::path::Path,
    out_dir: &std::path::Path,
) -> Result<std::path::PathBuf, String> {
    use crate::patient::rings::{RingSettings, build_rings};
    let mesh = crate::io::mesh_io::load_mesh(scan, None).map_err(|e| e.to_string())?;
    let lm = crate::io::landmarks::load_landmarks(landmarks).map_err(|e| e.to_string())?;
    let rings =
        build_rings(&mesh.mesh, &lm.spine, &RingSettings::default()).map_err(|e| e.to_string())?;
    write_patient_machine(scan, &rings, &lm.spine, out_dir).map(|(_, f)| f)
}

pub(super) fn rings_command(args: &RingsArgs) -> Result<(), String> {
    use crate::io::landmarks::load_landmarks;
    use crate::io::mesh_io::{load_mesh, write_stl};
    use crate::patient::rings::{
        PAD_DAMPING, PAD_MASS, PAD_STIFFNESS, RingSettings, build_rings, pad_gaps, pads_torso_toml,
        parry_mesh, patient_frame, place_in_patient_frame,
    };

    use crate::io::mesh_io::Units;
    let units = args.units.map(|u| match u {
        UnitsChoice::M => Units::Metres,
        UnitsChoice::Mm => Units::Millimetres,
    });
    let mut scan = load_mesh(&args.scan, units).map_err(|e| e.to_string())?;
    for w in &scan.warnings {
        eprintln!("warning: {}: {w}", args.scan.display());
    }
    let mut lm = load_landmarks(&args.landmarks).map_err(|e| e.to_string())?;
    if args.place {
        let frame = patient_frame(&scan.mesh, &lm.spine).map_err(|e| e.to_string())?;
        lm.spine =
            place_in_patient_frame(&mut scan.mesh, &lm.spine, &frame).map_err(|e| e.to_string())?;
        eprintln!(
            "placed in the patient frame: origin (S1) at [{:.1}, {:.1}, {:.1}] mm of the scan's frame, turned by {:.2} deg",
            frame.position.x * 1e3,
            frame.position.y * 1e3,
            frame.position.z * 1e3,
            frame.rotation.angle().to_degrees()
        );
    }
    let settings = RingSettings {
        clearance: args.clearance_mm * 1e-3,
        ..RingSettings::default()
    };
    let rings = build_rings(&scan.mesh, &lm.spine, &settings).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: {e}", args.out_dir.display()))?;
    let parry = parry_mesh(&scan.mesh)?;
    println!("ring   z (mm)  width x depth (mm)  mass (g)  pad gaps (mm)            file");
    for r in &rings {
        let (lo, hi) = r.mesh.bounds();
        let file = args.out_dir.join(format!("ring_{}.stl", r.level));
        write_stl(&file, &r.mesh, 1000.0).map_err(|e| e.to_string())?;
        let gaps = pad_gaps(&parry, r)
            .map(|g| format!("{:.1}", g * 1e3))
            .join(" ");
        let pads = args.out_dir.join(format!("pads_{}.toml", r.level));
        // Per pad a third of the section 5.1 spring, as assets/torso/six_pads.toml.
        std::fs::write(
            &pads,
            pads_torso_toml(r, PAD_STIFFNESS, PAD_DAMPING, PAD_MASS),
        )
        .map_err(|e| format!("{}: {e}", pads.display()))?;
        println!(
            "{:<6} {:>6.1}  {:>7.1} x {:<7.1}   {:>7.1}  {:<24} {}",
            r.level,
            r.z * 1e3,
            (hi.y - lo.y) * 1e3,
            (hi.x - lo.x) * 1e3,
            r.mass * 1e3,
            gaps,
            file.display()
        );
    }
    let table1 = crate::io::sgp_toml::paper_sgp2();
    let (machine, machine_file) =
        write_patient_machine(&args.scan, &rings, &lm.spine, &args.out_dir)?;
    println!("\nSGP     rest limb lengths (mm)                    stroke window each (mm)   file");
    for (k, sgp) in machine.sgps.iter().enumerate() {
        let rest = machine.rest[k].position;
        let lengths: Vec<String> = (0..6)
            .map(|i| {
                format!(
                    "{:.1}",
                    (rest + sgp.platform_joints[i] - sgp.base_joints[i]).norm() * 1e3
                )
            })
            .collect();
        println!(
            "{:<7} {:<40} +-{:.0}                     {}",
            sgp.name,
            lengths.join(" "),
            sgp.actuator.stroke * 500.0,
            args.out_dir.join(format!("sgp{}.toml", k + 1)).display()
        );
        if k == 1 {
            let da: f64 = (0..6)
                .map(|i| (sgp.base_joints[i] - table1.base_joints[i]).norm())
                .fold(0.0, f64::max);
            let db: f64 = (0..6)
                .map(|i| (sgp.platform_joints[i] - table1.platform_joints[i]).norm())
                .fold(0.0, f64::max);
            println!(
                "  vs Table 1: largest joint difference a_i {:.1} mm, b_i {:.1} mm; platform mass {:.3} kg vs {:.3} kg (the paper's runs keep Table 1)",
                da * 1e3,
                db * 1e3,
                sgp.platform_mass,
                table1.platform_mass
            );
        }
    }
    println!(
        "machine: {} (the three SGPs in series) with its coupled torso {}",
        machine_file.display(),
        args.out_dir.join("torso.toml").display()
    );
    Ok(())
}
