//! A treatment course on the software rig, as a clinic runs it (issue 32): the shipped patient
//! filed in a clinic store with the shipped plan attached; each session sent with
//! `scolio plan run --probe` to `scolio rig-emulator --torso-file TRUTH` (a patient whose torso
//! is not the plan's), filed with `scolio clinic session import`, and, with the update, followed
//! by `scolio clinic course update`, whose revised plan (where it makes one) delivers the
//! sessions after it. Shared by tests/course.rs and examples/adaptive_course.rs (which writes
//! docs/results.md's table).
#![allow(dead_code)]

use scolio_studio::clinic::Store;
use scolio_studio::model::pose::Pose;
use scolio_studio::plan::adapt::{SCALES, TorsoBelief};
use scolio_studio::rig::envelope::RigMachine;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What a course is run with.
#[derive(Clone, Debug)]
pub struct CourseSpec {
    /// The patient's true torso: the shipped machine's with these scales (T11, T7, T4 tissue,
    /// spine).
    pub truth: [f64; SCALES],
    /// Whether each session is followed by `course update` (false: the ablation).
    pub update: bool,
    pub sessions: usize,
    /// The software rig's speed (`--speed`).
    pub speed: f64,
}

/// One session of the course.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionRow {
    /// The course's session, 1-based.
    pub session: usize,
    /// The plan it delivered (the store's number) and which of its sessions.
    pub plan: i64,
    pub plan_session: i64,
    pub fraction: f64,
    /// The vertebrae's major Cobb angle at the hold (deg): as its plan has it (the plan's
    /// check, on the plan's torso) ...
    pub planned_deg: f64,
    /// ... the clinic's estimate from the rings achieved, on the torso of the plan it delivered
    /// (the machine file's, or the learnt torso a plan version was made on) ...
    pub estimate_plan_torso_deg: f64,
    /// ... on the torso learnt from the sessions up to it (the course update's revision) ...
    pub predicted_deg: Option<f64>,
    /// ... and where the rig's true torso puts them with the rings achieved.
    pub truth_deg: f64,
    pub peak_pad_n: f64,
    pub peak_actuator_n: f64,
    pub emergency_stops: usize,
    /// `plan run`'s exit code (0: every ring within 1 mm of its plan).
    pub run_exit: i32,
    /// The belief after the session (with the update).
    #[serde(skip)]
    pub belief: Option<TorsoBelief>,
}

/// A course run: its sessions, the update's lines and the plan revisions made.
#[derive(Clone, Debug)]
pub struct Course {
    pub rows: Vec<SessionRow>,
    pub update_lines: Vec<String>,
    /// (course session after which it was made, the new plan's number, its reason).
    pub revisions: Vec<(usize, i64, String)>,
    pub truth: scolio_studio::model::coupled_torso::CoupledTorso,
    pub wall_s: f64,
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `bin ARGS` in `dir`; its stdout, or an error with its stderr where it failed.
fn run(bin: &Path, dir: &Path, args: &[&str]) -> Result<(i32, String, String), String> {
    let out = Command::new(bin)
        .args(args)
        .current_dir(dir)
        .output()
        .map_err(|e| format!("{}: {e}", bin.display()))?;
    Ok((
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    ))
}

fn ok(bin: &Path, dir: &Path, args: &[&str]) -> Result<String, String> {
    let (code, stdout, stderr) = run(bin, dir, args)?;
    if code != 0 {
        return Err(format!(
            "scolio {} exited {code}:\n{stdout}\n{stderr}",
            args.join(" ")
        ));
    }
    Ok(stdout)
}

/// The vertebrae's major Cobb angle where `torso` puts them with the rings at `rings` (deg).
pub fn cobb_on(
    torso: &scolio_studio::model::coupled_torso::CoupledTorso,
    rings: &[Pose; 3],
) -> f64 {
    let (spine, _) = scolio_studio::plan::vertebrae_held(torso, rings).unwrap();
    scolio_studio::plan::major_cobb(&spine)
}

/// Run the course in `dir` (emptied first) with the `scolio` binary `bin` from the project at
/// `root`.
pub fn run_course(
    bin: &Path,
    root: &Path,
    dir: &Path,
    spec: &CourseSpec,
) -> Result<Course, String> {
    let t0 = std::time::Instant::now();
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
    let at = |p: &str| root.join(p).to_string_lossy().into_owned();
    let machine = at("assets/exoskeleton/machine.toml");
    let key = dir.join("rig.key");
    scolio_studio::rig::auth::PairingKey::from_bytes([0x5c; 32])
        .write_new(&key)
        .map_err(|e| e.to_string())?;
    let key = key.to_string_lossy().into_owned();
    let truth =
        scolio_studio::plan::adapt::scaled(&RigMachine::shipped().torso, &spec.truth.map(f64::ln));
    let truth_file = dir.join("truth_torso.toml");
    std::fs::write(
        &truth_file,
        scolio_studio::io::machine_toml::torso_toml(&truth),
    )
    .map_err(|e| e.to_string())?;
    let db = ["--db", "clinic.sqlite", "--user", "course"];
    let clinic = |args: &[&str]| -> Result<String, String> {
        let all: Vec<&str> = ["clinic"].iter().chain(&db).chain(args).copied().collect();
        ok(bin, dir, &all)
    };
    clinic(&["init"])?;
    clinic(&[
        "patient",
        "add",
        "P1",
        "--birth-year",
        "2012",
        "--sex",
        "F",
        "--curve",
        "right thoracic",
        "--risser",
        "2",
    ])?;
    clinic(&[
        "scan",
        "add",
        "P1",
        "--scan",
        &at("scans/synthetic_right_thoracic_35deg.ply"),
        "--landmarks",
        &at("scans/synthetic_right_thoracic_35deg.landmarks.json"),
    ])?;
    let shipped_plan = at("assets/plans/shipped_25deg.toml");
    ok(
        bin,
        dir,
        &["plan", "check", &shipped_plan, "--out-dir", "check"],
    )?;
    let mut plan: i64 = clinic(&["plan", "attach", "P1", "check"])?
        .trim()
        .parse()
        .map_err(|e| format!("plan attach: {e}"))?;
    let mut plan_file = PathBuf::from(&shipped_plan);
    let mut plan_session = 1i64;
    let mut update_lines = Vec::new();
    let mut revisions = Vec::new();
    let mut exits = Vec::new();
    for c in 1..=spec.sessions {
        let (rig, host) = (free_port(), free_port());
        let mut emulator = Command::new(bin)
            .args(["rig-emulator", "--duration", "600", "--speed"])
            .arg(spec.speed.to_string())
            .args(["--key", &key, "--seed", &c.to_string()])
            .args(["--bind", &format!("127.0.0.1:{rig}")])
            .args(["--peer", &format!("127.0.0.1:{host}")])
            .args(["--torso-file", &truth_file.to_string_lossy()])
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| e.to_string())?;
        let log = format!("session_{c:02}");
        let result = run(
            bin,
            dir,
            &[
                "plan",
                "run",
                &plan_file.to_string_lossy(),
                "--session",
                &plan_session.to_string(),
                "--probe",
                "--rig",
                &format!("udp://127.0.0.1:{rig}"),
                "--bind",
                &format!("127.0.0.1:{host}"),
                "--key",
                &key,
                "--log-dir",
                &log,
            ],
        );
        let _ = emulator.kill();
        let _ = emulator.wait();
        let (code, stdout, stderr) = result?;
        if code != 0 && code != 4 {
            return Err(format!(
                "session {c}: plan run exited {code}:\n{stdout}\n{stderr}"
            ));
        }
        exits.push(code);
        clinic(&[
            "session",
            "import",
            "P1",
            &log,
            "--machine",
            &machine,
            "--plan",
            &plan.to_string(),
            "--session",
            &plan_session.to_string(),
        ])?;
        plan_session += 1;
        if spec.update {
            let out = clinic(&["course", "update", "P1", "--machine", &machine])?;
            let revised = out.lines().find_map(|l| {
                let rest = l.split(" as plan ").nth(1)?;
                l.contains("\trevised on torso revision").then_some(())?;
                let id: i64 = rest.split(' ').next()?.parse().ok()?;
                Some((id, l.to_string()))
            });
            update_lines.extend(out.lines().map(|l| format!("after session {c}: {l}")));
            if let Some((id, line)) = revised {
                let dir_of = line
                    .split(", ")
                    .nth(1)
                    .and_then(|s| s.split("):").next())
                    .ok_or(format!("no folder in: {line}"))?;
                plan = id;
                plan_file = dir.join(dir_of).join("plan.toml");
                plan_session = 1;
                revisions.push((c, id, line));
            }
        }
    }
    // The course as the store has it.
    let mut store = Store::open(dir.join("clinic.sqlite"), "course").map_err(|e| e.to_string())?;
    let sessions = store.sessions("P1").map_err(|e| e.to_string())?;
    let torso_revisions = store.torso_revisions("P1").map_err(|e| e.to_string())?;
    let plans = store.plans("P1").map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for (i, s) in sessions.iter().enumerate() {
        let achieved =
            scolio_studio::clinic::torso::held_rings(s).ok_or("a session without a hold")?;
        let record = plans.iter().find(|p| Some(p.id) == s.plan_id).unwrap();
        let report: serde_json::Value = serde_json::from_slice(
            &store
                .file_content(&record.report_sha256)
                .map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())?;
        let ps = s.plan_session.unwrap();
        let planned = &report["sessions"][(ps - 1) as usize];
        let revision = torso_revisions.iter().find(|r| r.session_id == Some(s.id));
        rows.push(SessionRow {
            session: i + 1,
            plan: record.id,
            plan_session: ps,
            fraction: planned["fraction"].as_f64().unwrap(),
            planned_deg: planned["cobb_deg"].as_f64().unwrap(),
            estimate_plan_torso_deg: s.cobb_achieved_deg.unwrap(),
            predicted_deg: revision.and_then(|r| r.cobb_predicted_deg),
            truth_deg: cobb_on(&truth, &achieved),
            peak_pad_n: s.peak_pad_n,
            peak_actuator_n: s.peak_actuator_n.abs(),
            emergency_stops: s.emergency_stops.len(),
            run_exit: exits[i],
            belief: revision.map(|r| r.belief),
        });
    }
    Ok(Course {
        rows,
        update_lines,
        revisions,
        truth,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}
