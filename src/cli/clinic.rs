//! `scolio clinic`: the clinic's records (docs/clinic.md), a thin layer over `clinic::Store`.

use crate::clinic::live::LiveState;
use crate::clinic::{Patient, Radiograph, Store, os_user};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ClinicArgs {
    /// The clinic store: a SQLite file, created (mode 0600) where it does not exist, or a
    /// PostgreSQL database, postgres://USER[:PASSWORD]@HOST[:PORT]/DATABASE (it must exist;
    /// its tables are created on first use).
    /// [default: the study's `[clinic] db` with --study, else clinic.sqlite]
    #[arg(long, global = true)]
    pub db: Option<String>,
    /// Who the changes are audited under (default: the study's `[clinic] user` with --study,
    /// else the OS user).
    #[arg(long, global = true)]
    pub user: Option<String>,
    /// A study file (docs/studio.md) whose `[clinic]` section names the store and the user.
    #[arg(long, global = true)]
    pub study: Option<PathBuf>,
    #[command(subcommand)]
    pub command: ClinicCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum ClinicCommand {
    /// Create the store (or bring an older one up to this build's schema) and print its version.
    Init,
    /// The patients: add, list, show.
    Patient {
        #[command(subcommand)]
        command: PatientCommand,
    },
    /// The patient's torso scans and their landmarks, stored by their SHA-256.
    Scan {
        #[command(subcommand)]
        command: ScanCommand,
    },
    /// The patient's plans: attach a checked plan, list them.
    Plan {
        #[command(subcommand)]
        command: PlanCommand,
    },
    /// The patient's rig sessions: import a live session's log folder, list them.
    Session {
        #[command(subcommand)]
        command: SessionCommand,
    },
    /// The patient's course: report.json and report.html.
    Course {
        #[command(subcommand)]
        command: CourseCommand,
    },
    /// A follow-up radiograph's measurement.
    Radiograph {
        #[command(subcommand)]
        command: RadiographCommand,
    },
    /// The audit trail: every change with who made it and when (of one record with --key).
    Audit {
        #[arg(long)]
        key: Option<String>,
    },
}

#[derive(clap::Subcommand, Debug)]
pub enum PatientCommand {
    /// File a patient under a pseudonymous code (no name is stored).
    Add {
        code: String,
        #[arg(long)]
        birth_year: i32,
        /// F, M or X.
        #[arg(long)]
        sex: String,
        /// The curve's type (Lenke or King class, "right thoracic", ...).
        #[arg(long)]
        curve: String,
        /// Risser grade, 0 to 5.
        #[arg(long)]
        risser: u8,
    },
    /// Every patient, one line each.
    List,
    /// One patient and their radiographs, as JSON.
    Show { code: String },
    /// Every record and file of a patient into one folder: patient.json (as `show` prints it),
    /// audit.json (every audit row of theirs) and files/ (each file as it was filed,
    /// KIND-HASH12-NAME).
    Export {
        code: String,
        #[arg(long)]
        out_dir: PathBuf,
    },
    /// Remove a patient and every record of theirs; the removal is audited.
    Delete { code: String },
}

#[derive(clap::Subcommand, Debug)]
pub enum ScanCommand {
    /// File a scan and its landmarks for a patient (each read first as the planner reads it).
    Add {
        code: String,
        #[arg(long)]
        scan: PathBuf,
        #[arg(long)]
        landmarks: PathBuf,
    },
}

#[derive(clap::Subcommand, Debug)]
pub enum PlanCommand {
    /// Attach the plan checked into DIR (`scolio plan check --out-dir DIR`) to a patient: the
    /// plan file, its report and machine stored by their SHA-256, its scan and landmarks
    /// checked to be the patient's.
    Attach {
        code: String,
        dir: PathBuf,
        /// Attach it as a new version of the patient's plan N (its remaining sessions planned
        /// again): refused where it loosens one of plan N's limits.
        #[arg(long, value_name = "N", requires = "reason")]
        revises: Option<i64>,
        /// Why it revises plan N (with --revises).
        #[arg(long, requires = "revises")]
        reason: Option<String>,
        /// The course's session its session 1 is (with --revises) [default: the one after the
        /// last filed session of plan N].
        #[arg(long, requires = "revises")]
        first_session: Option<i64>,
    },
    /// The patient's plans, one line each.
    List { code: String },
}

#[derive(clap::Subcommand, Debug)]
pub enum SessionCommand {
    /// File a live session for a patient: the studio's live-sessions/live-*/ folder or
    /// `scolio record --source`'s log folder (FILE.session/), read whole and filed at once.
    Import {
        code: String,
        dir: PathBuf,
        /// The machine file the session ran on (`scolio rings`; default: the shipped machine).
        #[arg(long)]
        machine: Option<PathBuf>,
        /// The plan it delivered (its number: `scolio clinic plan list`).
        #[arg(long)]
        plan: Option<i64>,
        /// Which of the plan's sessions it delivered (1-based).
        #[arg(long)]
        session: Option<i64>,
    },
    /// The patient's sessions, one line each, in the order they started; then their live
    /// sessions that are running, were interrupted or filed nothing, one line each.
    List { code: String },
    /// Settle the live sessions whose studio or recorder stopped without ending them (its
    /// process gone on this host, or silent longer than --stale-s on any): what each log holds
    /// is filed and the live session marked interrupted, with a note.
    Recover {
        /// A running live session silent this long (s) is taken for dead.
        #[arg(long, default_value_t = crate::clinic::live::STALE_AFTER_MS as f64 / 1000.0)]
        stale_s: f64,
    },
    /// One session with its rings and emergency stops, as JSON.
    Show { id: i64 },
}

#[derive(clap::Subcommand, Debug)]
pub enum CourseCommand {
    /// The sessions in order, each planned against achieved, and the Cobb angle over the course
    /// (the sessions' estimates and the radiographs), into DIR: report.json and report.html.
    Report {
        code: String,
        #[arg(long)]
        out_dir: PathBuf,
    },
    /// Update the patient's torso from their sessions filed since the last revision
    /// (docs/clinic.md "Torso revisions"): one revision per session that teaches something,
    /// each kept with the session it came from; a session that does not is said, with why.
    Update {
        code: String,
        /// The machine file the sessions ran on (its torso is the plan's) [default: the
        /// shipped machine].
        #[arg(long)]
        machine: Option<PathBuf>,
        /// The plan under treatment is revised where the vertebrae's Cobb angle at a remaining
        /// session's hold, on the learnt torso, departs from its plan's by more than this (deg).
        #[arg(long, default_value_t = crate::plan::revise::COBB_TOLERANCE_DEG)]
        tolerance_deg: f64,
        /// Where a revised plan is written (DIR/CODE-plan-N-torso-R/: plan.toml, the landmarks,
        /// check/ with its report).
        #[arg(long, default_value = "revised-plans")]
        plans_dir: PathBuf,
    },
}

#[derive(clap::Subcommand, Debug)]
pub enum RadiographCommand {
    /// Record a radiograph's Cobb angle for a patient.
    Add {
        code: String,
        /// The day it was taken, YYYY-MM-DD.
        #[arg(long)]
        date: String,
        /// The major curve's Cobb angle (deg).
        #[arg(long)]
        cobb: f64,
        /// Who measured it (default: the user).
        #[arg(long)]
        measurer: Option<String>,
    },
}

/// The store `--db` names (or the study's `[clinic] db`): a PostgreSQL URL, or a SQLite file's
/// path; and who changes are audited under.
fn open(args: &ClinicArgs) -> Result<(Store, String), String> {
    let settings = match &args.study {
        Some(path) => crate::study::Study::load(path)?.clinic,
        None => crate::study::ClinicSettings::default(),
    };
    let db = args.db.as_deref().unwrap_or(settings.db());
    let user = args
        .user
        .clone()
        .or(settings.user.clone())
        .unwrap_or_else(os_user);
    let location = crate::clinic::Location::parse(db).map_err(|e| format!("--db {e}"))?;
    let store = Store::open(location, &user).map_err(|e| e.to_string())?;
    Ok((store, user))
}

/// A patient, their radiographs and their sessions, as `patient show` prints them.
fn patient_json(store: &mut Store, code: &str) -> Result<String, String> {
    let json = serde_json::json!({
        "patient": store.patient(code).map_err(|e| e.to_string())?,
        "radiographs": store.radiographs(code).map_err(|e| e.to_string())?,
        "sessions": store.sessions(code).map_err(|e| e.to_string())?,
        "live_sessions": store.live_sessions(code).map_err(|e| e.to_string())?,
        "torso_revisions": store.torso_revisions(code).map_err(|e| e.to_string())?,
        "plans": store.plans(code).map_err(|e| e.to_string())?,
        "files": store.files(code).map_err(|e| e.to_string())?,
    });
    serde_json::to_string_pretty(&json).map_err(|e| e.to_string())
}

pub fn clinic_command(args: &ClinicArgs) -> Result<(), String> {
    let (mut store, user) = open(args)?;
    let e = |e: crate::clinic::ClinicError| e.to_string();
    match &args.command {
        ClinicCommand::Init => {
            let v = store.version().map_err(e)?;
            println!(
                "{}: schema version {v} (this build's: {})",
                store.location(),
                crate::clinic::SCHEMA_VERSION
            );
        }
        ClinicCommand::Patient { command } => match command {
            PatientCommand::Add {
                code,
                birth_year,
                sex,
                curve,
                risser,
            } => {
                store
                    .add_patient(&Patient {
                        code: code.clone(),
                        birth_year: *birth_year,
                        sex: sex.clone(),
                        curve_type: curve.clone(),
                        risser: *risser,
                    })
                    .map_err(e)?;
                eprintln!("patient {code} filed by {user}");
            }
            PatientCommand::List => {
                for p in store.patients().map_err(e)? {
                    println!(
                        "{}\tborn {}\t{}\t{}\tRisser {}",
                        p.code, p.birth_year, p.sex, p.curve_type, p.risser
                    );
                }
            }
            PatientCommand::Show { code } => {
                println!("{}", patient_json(&mut store, code)?);
            }
            PatientCommand::Export { code, out_dir } => {
                let patient = patient_json(&mut store, code)?;
                let trail = store.audit_trail(Some(code)).map_err(e)?;
                let audit = serde_json::to_string_pretty(&trail).map_err(|e| e.to_string())?;
                std::fs::create_dir_all(out_dir)
                    .map_err(|e| format!("{}: {e}", out_dir.display()))?;
                for (name, text) in [("patient.json", patient), ("audit.json", audit)] {
                    let path = out_dir.join(name);
                    std::fs::write(&path, text + "\n")
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                }
                // Every file of theirs, under its kind and hash, as it was filed.
                let files = store.files(code).map_err(e)?;
                if !files.is_empty() {
                    let dir = out_dir.join("files");
                    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
                    for f in files {
                        let path = dir.join(format!("{}-{}-{}", f.kind, &f.sha256[..12], f.name));
                        let bytes = store.file_content(&f.sha256).map_err(e)?;
                        std::fs::write(&path, bytes)
                            .map_err(|e| format!("{}: {e}", path.display()))?;
                    }
                }
                eprintln!("patient {code} exported to {}", out_dir.display());
            }
            PatientCommand::Delete { code } => {
                let d = store.delete_patient(code).map_err(e)?;
                eprintln!(
                    "patient {code}, {} radiographs, {} sessions, {} plans and {} files deleted by {user}",
                    d.radiographs, d.sessions, d.plans, d.files
                );
            }
        },
        ClinicCommand::Session { command } => session_command(&mut store, &user, command)?,
        ClinicCommand::Scan {
            command:
                ScanCommand::Add {
                    code,
                    scan,
                    landmarks,
                },
        } => {
            let (s, l) = store.add_scan(code, scan, landmarks).map_err(e)?;
            eprintln!("scan {s} and landmarks {l} of {code} filed by {user}");
        }
        ClinicCommand::Plan { command } => match command {
            PlanCommand::Attach {
                code,
                dir,
                revises,
                reason,
                first_session,
            } => {
                let p = match (revises, reason) {
                    (Some(revises), Some(reason)) => {
                        let first_session = match first_session {
                            Some(n) => *n,
                            None => store.next_session_of(code, *revises).map_err(e)?,
                        };
                        let version = crate::clinic::files::PlanVersion {
                            revises: *revises,
                            reason: reason.clone(),
                            first_session,
                        };
                        store.attach_revision(code, dir, &version).map_err(e)?
                    }
                    _ => store.attach_plan(code, dir).map_err(e)?,
                };
                eprintln!(
                    "plan {} \"{}\" attached to {code} by {user}: {}, Cobb {:.1} -> {:.1} deg",
                    p.id,
                    p.name,
                    p.verdict(),
                    p.cobb_before_deg,
                    p.cobb_after_deg
                );
                println!("{}", p.id);
            }
            PlanCommand::List { code } => {
                for p in store.plans(code).map_err(e)? {
                    println!(
                        "{}\t{}\t{}\tCobb {:.1} -> {:.1} deg\tchecked {}\tplan {}{}",
                        p.id,
                        p.name,
                        p.verdict(),
                        p.cobb_before_deg,
                        p.cobb_after_deg,
                        p.checked_at,
                        p.plan_sha256,
                        p.revises.map_or(String::new(), |r| format!(
                            "\trevises plan {r} from session {}: {}",
                            p.first_session,
                            p.reason.as_deref().unwrap_or("")
                        ))
                    );
                }
            }
        },
        ClinicCommand::Course {
            command:
                CourseCommand::Update {
                    code,
                    machine,
                    tolerance_deg,
                    plans_dir,
                },
        } => {
            let replan = crate::clinic::replan::ReplanSettings {
                tolerance_deg: *tolerance_deg,
                plans_dir: plans_dir.clone(),
            };
            let lines = crate::clinic::replan::course_update(
                &mut store,
                code,
                machine.as_deref(),
                &Default::default(),
                &replan,
            )?;
            if lines.is_empty() {
                eprintln!("{code}: no session filed since the last torso revision");
            }
            for line in &lines {
                println!("{line}");
            }
        }
        ClinicCommand::Course {
            command: CourseCommand::Report { code, out_dir },
        } => {
            let report = store.course(code).map_err(e)?;
            for path in crate::clinic::course::write_course_report(out_dir, &report)? {
                println!("{}", path.display());
            }
        }
        ClinicCommand::Radiograph { command } => match command {
            RadiographCommand::Add {
                code,
                date,
                cobb,
                measurer,
            } => {
                let r = Radiograph {
                    date: date.clone(),
                    cobb_deg: *cobb,
                    measurer: measurer.clone().unwrap_or_else(|| user.clone()),
                };
                store.add_radiograph(code, &r).map_err(e)?;
                eprintln!("radiograph of {code} on {date} filed by {user}");
            }
        },
        ClinicCommand::Audit { key } => {
            for a in store.audit_trail(key.as_deref()).map_err(e)? {
                println!(
                    "{}\t{}\t{}\t{}\t{}\t{}",
                    a.at, a.user, a.action, a.entity, a.key, a.detail
                );
            }
        }
    }
    Ok(())
}

/// A live session as `session list` and `session recover` print it.
fn live_line(l: &crate::clinic::live::LiveSessionRow) -> String {
    format!(
        "live {}\t{}\tfiled {}\t{}\tsession {}\t{}",
        l.id,
        l.state.as_str(),
        l.started_at,
        l.log_dir,
        l.session_id.map_or("-".into(), |s| s.to_string()),
        l.note.as_deref().unwrap_or("")
    )
}

fn session_command(store: &mut Store, user: &str, command: &SessionCommand) -> Result<(), String> {
    let e = |e: crate::clinic::ClinicError| e.to_string();
    match command {
        SessionCommand::Import {
            code,
            dir,
            machine,
            plan,
            session,
        } => {
            let machine = match machine {
                Some(path) => crate::rig::envelope::RigMachine::load(path)?,
                None => crate::rig::envelope::RigMachine::shipped(),
            };
            let s = store
                .import_session(code, dir, machine, *plan, *session)
                .map_err(e)?;
            eprintln!(
                "session {} of {code} filed by {user}: {} messages, {:.1} s{}",
                s.id,
                s.messages,
                s.duration_s,
                if s.interrupted {
                    " (interrupted: the session did not end cleanly)"
                } else {
                    ""
                }
            );
            println!("{}", s.id);
        }
        SessionCommand::List { code } => {
            for s in store.sessions(code).map_err(e)? {
                let cobb = |c: Option<f64>| c.map_or("-".to_string(), |c| format!("{c:.1}"));
                println!(
                    "{}\tstarted {}\t{:.1} s\t{}\tpeak pad {:.1} N\tCobb planned {} achieved {} deg\t{}",
                    s.id,
                    s.started_unix_ms,
                    s.duration_s,
                    if s.interrupted {
                        "interrupted"
                    } else {
                        "ended"
                    },
                    s.peak_pad_n,
                    cobb(s.cobb_planned_deg),
                    cobb(s.cobb_achieved_deg),
                    s.log_dir
                );
            }
            for l in store.live_sessions(code).map_err(e)? {
                if l.state == LiveState::Completed && l.session_id.is_some() {
                    continue;
                }
                println!("{}", live_line(&l));
            }
        }
        SessionCommand::Recover { stale_s } => {
            if !(stale_s.is_finite() && *stale_s >= 0.0) {
                return Err(format!("--stale-s {stale_s} must be a duration (s)"));
            }
            let settled = store
                .recover_live_sessions((stale_s * 1000.0) as i64)
                .map_err(e)?;
            for l in &settled {
                println!("{}", live_line(l));
            }
            eprintln!("{} live sessions recovered by {user}", settled.len());
        }
        SessionCommand::Show { id } => {
            let s = store.session(*id).map_err(e)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&s).map_err(|e| e.to_string())?
            );
        }
    }
    Ok(())
}
