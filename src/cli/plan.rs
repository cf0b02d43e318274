//! `scolio plan new` and `scolio plan check` (docs/plans.md).

use crate::plan::file::{PlanFile, load_plan, open_plan, plan_toml};
use crate::plan::{DRIVEN_RING_NAMES, Limits, PlanControl, Target, VertebraMove, rising_sessions};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    #[command(subcommand)]
    pub command: PlanCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum PlanCommand {
    /// Write a plan: the patient, the target (a Cobb angle, or moves of T11, T7, T4), the sessions.
    New(PlanNewArgs),
    /// Check a plan: every session through the machine against every limit; report.json,
    /// report.html, each session's machine trajectory. Exit 0 feasible, 3 not, 1 bad input.
    Check(PlanCheckArgs),
    /// Run one session of a plan on the rig: send it, follow its ramp, hold and release, and
    /// print planned against achieved at the end of the hold (each ring, the pads, the
    /// vertebrae's Cobb angle as the model estimates it from the measured rings). Exit 0
    /// delivered (every ring within 1 mm), 4 not, 1 an error (the link, a stop, bad input).
    Run(PlanRunArgs),
}

#[derive(clap::Args, Debug)]
pub struct PlanRunArgs {
    pub plan: PathBuf,
    /// The session to run, 1-based (as `plan check` numbers them).
    #[arg(long)]
    pub session: usize,
    /// The rig, udp://ADDRESS:PORT (the rig must be the plan's machine: `scolio rig-emulator
    /// --machine` with the plan's machine file, or the real rig fitted to this patient).
    #[arg(long, value_name = "udp://ADDRESS:PORT")]
    pub rig: String,
    /// The host's address (where the rig sends its telemetry).
    #[arg(long, default_value = "127.0.0.1:9871")]
    pub bind: std::net::SocketAddr,
    /// Where the session's log goes (telemetry.csv, commands.csv, written as the session goes,
    /// and delivery.json at its end) [default: plan-runs/PLAN_STEM-session_NN-MILLIS/].
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// The rig's controllers without the coupled computed torque (set-point byte 3): each SGP
    /// on its own model, as the paper's design has it (the rings then sag under the machine's
    /// own weight and yield to the torso by about 1 to 2 mm).
    #[arg(long)]
    pub uncoupled: bool,
    /// Probe the torso through the ramp and the hold (the rings' 1 mm probing motion,
    /// docs/protocol.md "Set-point"), switched off 1 s before the hold's reading: the session
    /// then identifies the torso's stiffness at every ring (what `scolio clinic course update`
    /// learns the patient's torso from). The hold must be at least 3.5 s.
    #[arg(long)]
    pub probe: bool,
    #[command(flatten)]
    pub link: super::live::LinkArgs,
}

#[derive(clap::Args, Debug)]
pub struct PlanNewArgs {
    /// The torso scan, in the patient frame (for `scolio rings`, when no --machine is given).
    #[arg(long)]
    pub scan: PathBuf,
    /// Its `*.landmarks.json` (the spine the Cobb angle is measured on).
    #[arg(long)]
    pub landmarks: PathBuf,
    /// The patient's machine (from `scolio rings`) [default: derived from the scan now, written
    /// beside the plan in PLAN_STEM.machine/].
    #[arg(long)]
    pub machine: Option<PathBuf>,
    /// The major curve's Cobb angle to reach (deg): the planner finds the moves.
    #[arg(long, conflicts_with = "moves")]
    pub target_cobb: Option<f64>,
    /// A move of a driven vertebra, VERTEBRA:CORONAL_MM,SAGITTAL_MM,AXIAL_MM,DEROTATION_DEG in
    /// the patient frame (coronal + to the left, sagittal + anterior, axial + cranial), e.g.
    /// T7:-12,0,0,5. Repeat for T11 and T4.
    #[arg(long = "move", value_name = "VERTEBRA:C,S,A,D")]
    pub moves: Vec<String>,
    /// Number of sessions.
    #[arg(long, default_value_t = 12)]
    pub sessions: usize,
    /// The first session's fraction of the correction.
    #[arg(long, default_value_t = 0.3)]
    pub from: f64,
    /// The last session's fraction.
    #[arg(long, default_value_t = 1.0)]
    pub to: f64,
    /// Each session's ramp, hold and release times (s).
    #[arg(long, default_value_t = 2.0)]
    pub ramp: f64,
    #[arg(long, default_value_t = 5.0)]
    pub hold: f64,
    #[arg(long, default_value_t = 2.0)]
    pub release: f64,
    /// The closed loop's controllers: ic, mraic, ic-coupled, mraic-coupled, vic.
    #[arg(long, default_value = "mraic")]
    pub controller: String,
    /// The plan's name [default: the scan's name].
    #[arg(long)]
    pub name: Option<String>,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct PlanCheckArgs {
    pub plan: PathBuf,
    /// Where the report and the sessions' trajectories go.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Also write each session's closed loop as a Rerun recording, session_NN.rrd, on the
    /// plan's scan (the plan must name one; feature `record`).
    #[arg(long)]
    pub rrd: bool,
    /// Then serve the folder with Rerun's web viewer (as `scolio serve`; implies --rrd) on this
    /// address, e.g. 127.0.0.1:9090, until interrupted.
    #[arg(long, value_name = "ADDRESS", num_args = 0..=1, default_missing_value = "127.0.0.1:9090")]
    pub web: Option<String>,
}

#[derive(clap::Args, Debug)]
pub struct ServeArgs {
    /// A folder written by `scolio plan check --rrd` (report.html, session_NN.rrd).
    pub dir: PathBuf,
    /// The address to serve on (loopback by default; 0.0.0.0 to let colleagues on the network
    /// in; port 0 for any free one).
    #[arg(long, default_value = "127.0.0.1:9090")]
    pub bind: String,
}

/// `scolio serve DIR`: the report and the recordings with Rerun's web viewer, until interrupted.
#[cfg(feature = "web")]
pub(super) fn serve_command(args: &ServeArgs) -> Result<(), String> {
    let server = crate::serve::serve(&args.dir, &args.bind)?;
    let sessions = crate::serve::recordings(&args.dir);
    eprintln!(
        "serving {} ({} recordings) at {} (Ctrl-C to stop)",
        args.dir.display(),
        sessions.len(),
        server.url
    );
    server.block();
    Ok(())
}

#[cfg(not(feature = "web"))]
pub(super) fn serve_command(_: &ServeArgs) -> Result<(), String> {
    Err("this build has no web viewer: build with the `web` feature (on by default)".into())
}

/// The exit code of a check that ran but found the plan not feasible.
pub const NOT_FEASIBLE: u8 = 3;

pub(super) fn plan_command(args: &PlanArgs) -> Result<u8, String> {
    match &args.command {
        PlanCommand::New(a) => plan_new(a).map(|()| 0),
        PlanCommand::Check(a) => plan_check(a),
        PlanCommand::Run(a) => plan_run(a),
    }
}

/// The exit code of a session that ran but left a ring further than the tolerance from its plan.
pub const NOT_DELIVERED: u8 = 4;

/// `scolio plan run PLAN --session N --rig udp://..`.
fn plan_run(a: &PlanRunArgs) -> Result<u8, String> {
    use crate::rig::session_run::{SessionTimes, run_session};
    let rig = super::live::udp_address("--rig", &a.rig)?;
    let (_, plan) = load_plan(&a.plan).map_err(|e| e.to_string())?;
    let controller = crate::rig::envelope::rig_controller(plan.control.run.controller)
        .map_err(|e| format!("the plan's controller: {e}"))?;
    let (index, moves) = checked_session(a, &plan)?;
    let session = plan.sessions[index];
    let ex = &plan.machine;
    let targets = crate::plan::sgp_targets(ex, &plan.torso, &moves, session.fraction);
    let machine = crate::rig::envelope::RigMachine {
        exoskeleton: ex.clone(),
        torso: plan.torso.clone(),
    };
    let offsets = crate::rig::session_run::targets_to(&machine, &targets, session.ramp_s);
    let times = SessionTimes {
        ramp_s: session.ramp_s,
        hold_s: session.hold_s,
        release_s: session.release_s,
        probe: a.probe,
    };
    times
        .check()
        .map_err(|e| format!("session {}: {e}: not sent to the rig", a.session))?;
    let log_dir = plan_log_dir(a);
    let security = a.link.security()?;
    let live = crate::rig::host::LiveSession::connect_logged(
        a.bind,
        rig,
        security,
        machine,
        || {},
        &log_dir,
    )?;
    live.wait_paired(crate::rig::host::PAIRING_TIMEOUT)?;
    let coupled = !a.uncoupled;
    live.set_coupling(coupled);
    eprintln!(
        "plan run: session {} of {} ({:.0} %: {} s ramp, {} s hold, {} s release) on the rig at {rig} with {controller:?}{}{}; log in {}",
        a.session,
        plan.sessions.len(),
        session.fraction * 100.0,
        session.ramp_s,
        session.hold_s,
        session.release_s,
        if coupled {
            ", coupled computed torque"
        } else {
            ", uncoupled"
        },
        if a.probe { ", probing the torso" } else { "" },
        log_dir.display()
    );
    let outcome = run_session(&live, controller, &offsets, times, |_| Ok(()));
    let log_error = live.log_error();
    let run = live.finish();
    let outcome = outcome.map_err(|e| {
        format!(
            "{e} (the log in {} holds it up to there)",
            log_dir.display()
        )
    })?;
    if let Some(e) = log_error.or(run.error) {
        return Err(format!(
            "{e} (the log in {} holds it up to there)",
            log_dir.display()
        ));
    }
    let delivery = crate::plan::delivery::delivery(
        &plan,
        &moves,
        index,
        &outcome.hold.poses,
        &outcome.hold.pad_n,
    )?;
    write_delivery(a, &plan, controller, coupled, &outcome, &delivery, &log_dir)?;
    Ok(if delivery.rings_within_tolerance {
        0
    } else {
        NOT_DELIVERED
    })
}

/// The session `--session` names, its index and the plan's moves, where the plan's check
/// (its inverse dynamics and its hold, as `plan check` judges them; the closed loop is the
/// rig's own here) finds it within every limit: nothing else goes to the rig.
fn checked_session(
    a: &PlanRunArgs,
    plan: &crate::plan::Plan,
) -> Result<(usize, [VertebraMove; 3]), String> {
    let index = a
        .session
        .checked_sub(1)
        .filter(|i| *i < plan.sessions.len())
        .ok_or(format!(
            "--session {}: the plan has sessions 1 to {}",
            a.session,
            plan.sessions.len()
        ))?;
    let check = crate::plan::check::check_at(plan, crate::plan::check::Depth::Preview, &|| true)?;
    let moves = check.moves;
    if let Some(v) = check.sessions[index].first_violation() {
        return Err(format!(
            "session {}: {} passed at {} at t = {:.2} s ({}: {:.1} against {:.1}), as `scolio plan check` finds it: not sent to the rig",
            v.session, v.limit, v.at, v.t_s, v.by, v.value, v.allowed
        ));
    }
    Ok((index, moves))
}

/// `--log-dir`, else plan-runs/STEM-session_NN-MILLIS.
fn plan_log_dir(a: &PlanRunArgs) -> PathBuf {
    a.log_dir.clone().unwrap_or_else(|| {
        let stem = a
            .plan
            .file_stem()
            .map_or("plan".into(), |s| s.to_string_lossy());
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis());
        PathBuf::from("plan-runs").join(format!("{stem}-session_{:02}-{stamp}", a.session))
    })
}

/// The delivery's table and the session's peaks on stdout, and all of it in
/// LOG_DIR/delivery.json.
fn write_delivery(
    a: &PlanRunArgs,
    plan: &crate::plan::Plan,
    controller: crate::rig::protocol::ControllerId,
    coupled: bool,
    outcome: &crate::rig::session_run::SessionOutcome,
    delivery: &crate::plan::delivery::Delivery,
    log_dir: &std::path::Path,
) -> Result<(), String> {
    print!("{}", delivery.table());
    println!(
        "  over the session: largest pad {:.1} N (limit {:.0}), largest actuator {:.1} N (limit {:.0}); {} telemetry messages with a limit reached{}",
        outcome.peak_pad_n,
        plan.limits.contact_n,
        outcome.peak_actuator_n,
        plan.limits.actuator_n,
        outcome.limit_frames,
        if outcome.clamped {
            "; the envelope clamped the targets"
        } else {
            ""
        }
    );
    let json = serde_json::json!({
        "plan": a.plan,
        "rig": a.rig,
        "controller": format!("{controller:?}"),
        "coupled": coupled,
        "probe": a.probe,
        "hold_reading": {
            "rig_time_us": outcome.hold.rig_time_us,
            "frames": outcome.hold.frames,
            "window_s": crate::rig::session_run::HOLD_WINDOW_S,
        },
        "peak_pad_n": outcome.peak_pad_n,
        "peak_actuator_n": outcome.peak_actuator_n,
        "limit_frames": outcome.limit_frames,
        "clamped": outcome.clamped,
        "delivery": delivery,
    });
    let path = log_dir.join("delivery.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?,
    )
    .map_err(|e| format!("{}: {e}", path.display()))?;
    eprintln!("plan run: {} written", path.display());
    Ok(())
}

/// A `--move` value.
fn parse_move(s: &str) -> Result<(usize, VertebraMove), String> {
    let bad = |why: &str| {
        format!(
            "--move {s}: {why} (expected VERTEBRA:CORONAL_MM,SAGITTAL_MM,AXIAL_MM,DEROTATION_DEG, e.g. T7:-12,0,0,5)"
        )
    };
    let (v, rest) = s.split_once(':').ok_or_else(|| bad("no ':'"))?;
    let k = DRIVEN_RING_NAMES
        .iter()
        .position(|d| d.eq_ignore_ascii_case(v.trim()))
        .ok_or_else(|| bad(&format!("{v} is not a driven vertebra (T11, T7, T4)")))?;
    let x: Vec<f64> = rest
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad("a number is not one"))?;
    if x.len() != 4 || !x.iter().all(|v| v.is_finite()) {
        return Err(bad("four finite numbers"));
    }
    Ok((
        k,
        VertebraMove {
            coronal_mm: x[0],
            sagittal_mm: x[1],
            axial_mm: x[2],
            derotation_deg: x[3],
        },
    ))
}

fn plan_new(a: &PlanNewArgs) -> Result<(), String> {
    let target = match (a.target_cobb, a.moves.is_empty()) {
        (Some(c), _) => Target::Cobb(c),
        (None, false) => {
            let mut moves = [VertebraMove::default(); 3];
            let mut seen = [false; 3];
            for m in &a.moves {
                let (k, mv) = parse_move(m)?;
                if std::mem::replace(&mut seen[k], true) {
                    return Err(format!(
                        "--move {m}: {} is moved twice",
                        DRIVEN_RING_NAMES[k]
                    ));
                }
                moves[k] = mv;
            }
            Target::Moves(moves)
        }
        (None, true) => return Err("a plan needs --target-cobb DEG or --move ...".into()),
    };
    if !(1..=200).contains(&a.sessions) {
        return Err(format!("--sessions {} is not within 1..=200", a.sessions));
    }
    for (name, v) in [("from", a.from), ("to", a.to)] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("--{name} {v} is not a fraction in [0, 1]"));
        }
    }
    let table = crate::control::registry::per_sgp_table();
    let (kind, coupled) = table
        .iter()
        .find(|(n, _)| *n == a.controller)
        .map(|(_, c)| *c)
        .ok_or(format!(
            "--controller {}: expected one of {}",
            a.controller,
            table.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
        ))?;
    let dir = a.out.parent().unwrap_or(Path::new("")).to_path_buf();
    std::fs::create_dir_all(if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        &dir
    })
    .map_err(|e| format!("{}: {e}", dir.display()))?;
    let machine = match &a.machine {
        Some(m) => m.clone(),
        None => {
            let stem = a
                .out
                .file_stem()
                .map_or("plan".into(), |s| s.to_string_lossy().into_owned());
            let out_dir = dir.join(format!("{stem}.machine"));
            let m = super::patient::derive_machine(&a.scan, &a.landmarks, &out_dir)?;
            eprintln!("the patient's machine (scolio rings): {}", m.display());
            m
        }
    };
    let name = a.name.clone().unwrap_or_else(|| {
        a.scan
            .file_stem()
            .map_or("patient".into(), |s| s.to_string_lossy().into_owned())
    });
    let file = PlanFile {
        name,
        landmarks: a.landmarks.clone(),
        machine,
        scan: Some(a.scan.clone()),
        target,
        sessions: rising_sessions(a.sessions, a.from, a.to, a.ramp, a.hold, a.release),
        limits: Limits::default(),
        control: {
            let mut c = PlanControl::default();
            c.run.controller = kind;
            c.run.design = crate::sim::machine_runs::MachineDesign::per_sgp(coupled);
            c
        },
        torso: None,
    };
    // Refuse now what the check would: a sessions' time out of range, a patient that cannot be
    // opened.
    for s in &file.sessions {
        if !(s.ramp_s >= 0.1 && s.release_s >= 0.1 && s.hold_s >= 0.0) {
            return Err("--ramp and --release must be >= 0.1 s, --hold >= 0 s".into());
        }
    }
    let plan = open_plan(&file).map_err(|e| e.to_string())?;
    let text = plan_toml(&file, &dir);
    std::fs::write(&a.out, &text).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let before = crate::plan::major_cobb(&plan.spine);
    eprintln!(
        "plan {} written: major curve {before:.1} deg, {} sessions; check it with scolio plan check {} --out-dir DIR",
        a.out.display(),
        file.sessions.len(),
        a.out.display()
    );
    Ok(())
}

fn plan_check(a: &PlanCheckArgs) -> Result<u8, String> {
    let t0 = std::time::Instant::now();
    let (file, plan) = load_plan(&a.plan).map_err(|e| e.to_string())?;
    let check = crate::plan::check::check(&plan)?;
    let mut files = crate::plan::report::write_report(&a.out_dir, &plan, &check)?;
    files.push(crate::plan::file::PlanInputs::of(&a.plan, &file)?.write(&a.out_dir)?);
    if a.rrd || a.web.is_some() {
        files.extend(record_sessions(&file, &plan, &check, &a.out_dir)?);
    }
    println!(
        "{}: major curve {:.1} -> {:.1} deg{}; {} sessions, controllers {}",
        check.name,
        check.cobb_before_deg,
        check.cobb_after_deg,
        check
            .target_cobb_deg
            .map_or(String::new(), |t| format!(" (target {t:.1})")),
        check.sessions.len(),
        check.controller
    );
    println!("moves (mm, deg: coronal, sagittal, axial, derotation):");
    for (v, m) in DRIVEN_RING_NAMES.iter().zip(&check.moves) {
        println!(
            "  {v:<4} {:>7.2} {:>7.2} {:>7.2} {:>6.2}",
            m.coronal_mm, m.sagittal_mm, m.axial_mm, m.derotation_deg
        );
    }
    println!(
        "largest fraction within every limit: {:.1} % (Cobb {:.1} deg); report in {} ({} files, {:.2} s)",
        check.feasible_fraction * 100.0,
        check.cobb_at_feasible_fraction_deg,
        a.out_dir.display(),
        files.len(),
        t0.elapsed().as_secs_f64()
    );
    let code = verdict(&check);
    if let Some(bind) = &a.web {
        serve_command(&ServeArgs {
            dir: a.out_dir.clone(),
            bind: bind.clone(),
        })?;
    }
    Ok(code)
}

/// Print the verdict; the exit code (0 feasible, 3 not).
fn verdict(check: &crate::plan::check::PlanCheck) -> u8 {
    match &check.first_violation {
        None => {
            println!("feasible");
            0
        }
        Some(v) if v.by == "planner" => {
            println!(
                "not feasible: the target of {:.1} deg is out of reach ({}): the moves reach {:.1} deg",
                v.allowed, v.at, v.value
            );
            NOT_FEASIBLE
        }
        Some(v) => {
            println!(
                "not feasible: {} passed at {} in session {} at t = {:.2} s ({}: {:.1} against {:.1})",
                v.limit, v.at, v.session, v.t_s, v.by, v.value, v.allowed
            );
            NOT_FEASIBLE
        }
    }
}

/// Each session's closed loop (the check's controllers on the session's trajectory) as a Rerun
/// recording on the plan's scan: `session_NN.rrd` in `dir`.
#[cfg(feature = "record")]
fn record_sessions(
    file: &PlanFile,
    plan: &crate::plan::Plan,
    check: &crate::plan::check::PlanCheck,
    dir: &Path,
) -> Result<Vec<PathBuf>, String> {
    let scan = file.scan.as_ref().ok_or(
        "--rrd records each session on the patient's scan: the plan names none ([patient] scan)",
    )?;
    let patient = crate::scene::load_patient(scan, &file.landmarks)?;
    let req = crate::plan::check::session_request(plan);
    let options = crate::record::RecordOptions {
        frames: 0,
        ..crate::record::RecordOptions::default()
    };
    let mut out = Vec::new();
    for (i, s) in plan.sessions.iter().enumerate() {
        let t = crate::plan::check::trajectory_of(plan, &check.moves, s)?;
        let name = format!("{}: session {}", plan.name, i + 1);
        let m = crate::sim::machine_runs::run_machine_on(
            &plan.machine,
            Some(&plan.torso),
            &req,
            name,
            t,
        )?;
        let scene = crate::scene::scene_of_machine_run(
            &patient,
            &plan.machine,
            Some(&plan.torso),
            &m.result,
        );
        let path = dir.join(format!("session_{:02}.rrd", i + 1));
        crate::record::record_machine_run(&path, &scene, &m, &options)?;
        out.push(path);
    }
    Ok(out)
}

#[cfg(not(feature = "record"))]
fn record_sessions(
    _: &PlanFile,
    _: &crate::plan::Plan,
    _: &crate::plan::check::PlanCheck,
    _: &Path,
) -> Result<Vec<PathBuf>, String> {
    Err("this build has no recorder: build with the `record` feature (on by default)".into())
}
