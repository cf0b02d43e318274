//! The clinic store on both back ends, the same tests on each: a SQLite file (0600, WAL) and a
//! real PostgreSQL server (tests/pg), the schema's version, the records and their audit trail,
//! bad input refused with nothing written, a newer schema refused, and two processes writing at
//! once losing nothing.
#![cfg(feature = "clinic")]

mod common;
mod pg;

use scolio_studio::clinic::live::{LiveState, STALE_AFTER_MS};
use scolio_studio::clinic::{Location, MIGRATIONS, Patient, Radiograph, SCHEMA_VERSION, Store};
use std::path::PathBuf;
use std::process::{Command, Output};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Backend {
    Sqlite,
    Postgres,
}

/// A store of its own for one test: what `--db` is given, and a second connection of the back
/// end's own to read what the store wrote without going through it.
struct Db {
    backend: Backend,
    /// The SQLite file's path or the PostgreSQL URL.
    at: String,
    dir: PathBuf,
}

impl Db {
    fn new(backend: Backend, name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "scolio-clinic-{}-{name}-{backend:?}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let at = match backend {
            Backend::Sqlite => dir.join("records/clinic.sqlite").display().to_string(),
            Backend::Postgres => pg::database(name),
        };
        Self { backend, at, dir }
    }

    fn location(&self) -> Location {
        Location::parse(&self.at).unwrap()
    }

    fn open(&self, user: &str) -> Store {
        Store::open(self.location(), user).unwrap_or_else(|e| panic!("{e}"))
    }

    fn scolio(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_scolio"))
            .arg("clinic")
            .arg("--db")
            .arg(&self.at)
            .args(args)
            .output()
            .unwrap()
    }

    /// One integer the back end's own connection reads.
    fn query_int(&self, sql: &str) -> i64 {
        match self.backend {
            Backend::Sqlite => rusqlite::Connection::open(&self.at)
                .unwrap()
                .query_row(sql, [], |r| r.get(0))
                .unwrap(),
            Backend::Postgres => {
                let mut c = ::postgres::Client::connect(&self.at, ::postgres::NoTls).unwrap();
                let row = c.query_one(sql, &[]).unwrap();
                row.try_get::<_, i64>(0)
                    .or_else(|_| row.try_get::<_, i32>(0).map(i64::from))
                    .unwrap()
            }
        }
    }

    fn count(&self, table: &str) -> i64 {
        self.query_int(&format!("SELECT COUNT(*) FROM {table}"))
    }

    /// One statement through the back end's own connection, around the store.
    fn raw_exec(&self, sql: &str) {
        match self.backend {
            Backend::Sqlite => {
                rusqlite::Connection::open(&self.at)
                    .unwrap()
                    .execute_batch(sql)
                    .unwrap();
            }
            Backend::Postgres => {
                ::postgres::Client::connect(&self.at, ::postgres::NoTls)
                    .unwrap()
                    .batch_execute(sql)
                    .unwrap();
            }
        }
    }
}

/// Each test below, once on SQLite and once on PostgreSQL: `sqlite::NAME`, `postgres::NAME`.
macro_rules! on_both_back_ends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(#[test]
            fn $name() {
                super::$name(super::Backend::Sqlite)
            })*
        }
        mod postgres {
            $(#[test]
            fn $name() {
                super::$name(super::Backend::Postgres)
            })*
        }
    };
}

on_both_back_ends!(
    init_makes_a_store_at_this_builds_schema,
    patients_and_radiographs_are_filed_with_who_and_when,
    bad_records_are_refused_naming_the_field_and_nothing_is_written,
    a_patient_is_exported_whole_then_deleted_with_the_deletion_audited,
    a_store_of_a_newer_schema_is_refused_unchanged,
    two_processes_writing_at_once_lose_nothing,
    a_live_session_is_filed_with_its_figures_once,
    a_folder_that_is_not_a_whole_session_is_refused_and_nothing_is_written,
    a_session_cut_by_a_crash_is_filed_as_interrupted,
    a_kill_during_an_import_leaves_the_whole_session_or_none,
    two_processes_importing_at_once_lose_no_session,
    a_course_report_shows_the_sessions_and_the_cobb_angle_over_time,
    a_plan_is_attached_only_to_the_patient_whose_scan_it_was_checked_on,
    a_live_session_is_filed_running_at_its_start_and_completed_at_its_end,
    a_recorder_killed_mid_session_leaves_it_interrupted_with_its_log_filed,
    the_torso_is_revised_from_each_session_that_identified_it,
);

fn patient(code: &str) -> Patient {
    Patient {
        code: code.into(),
        birth_year: 2011,
        sex: "F".into(),
        curve_type: "right thoracic (Lenke 1)".into(),
        risser: 2,
    }
}

fn radiograph(date: &str, cobb_deg: f64) -> Radiograph {
    Radiograph {
        date: date.into(),
        cobb_deg,
        measurer: "dr-c".into(),
    }
}

/// `init` makes the store at this build's schema, the migration audited; a SQLite file is
/// private (0600) and in WAL mode.
fn init_makes_a_store_at_this_builds_schema(backend: Backend) {
    let db = Db::new(backend, "init");
    let out = db.scolio(&["--user", "dr-a", "init"]);
    assert!(out.status.success(), "{out:?}");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(&format!("schema version {SCHEMA_VERSION}")),
        "{said}"
    );
    if backend == Backend::Sqlite {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&db.at).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "the store is readable by its owner only");
        let mode: String = rusqlite::Connection::open(&db.at)
            .unwrap()
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
    }
    assert_eq!(
        db.query_int("SELECT MAX(version) FROM schema_migrations"),
        SCHEMA_VERSION
    );
    // Each migration is itself audited, under the user given.
    let mut store = db.open("dr-b");
    let trail = store.audit_trail(None).unwrap();
    assert_eq!(trail.len(), MIGRATIONS.len());
    assert!(
        trail
            .iter()
            .all(|a| (a.action.as_str(), a.user.as_str()) == ("migrate", "dr-a")),
        "{trail:?}"
    );
    // Opening again applies nothing more.
    assert_eq!(store.version().unwrap(), SCHEMA_VERSION);
    assert_eq!(store.integrity_check().unwrap(), "ok");
}

fn patients_and_radiographs_are_filed_with_who_and_when(backend: Backend) {
    let db = Db::new(backend, "records");
    let add = db.scolio(&[
        "--user",
        "dr-a",
        "patient",
        "add",
        "P-0042",
        "--birth-year",
        "2011",
        "--sex",
        "F",
        "--curve",
        "right thoracic",
        "--risser",
        "2",
    ]);
    assert!(add.status.success(), "{add:?}");
    let r = db.scolio(&[
        "--user",
        "dr-b",
        "radiograph",
        "add",
        "P-0042",
        "--date",
        "2026-11-03",
        "--cobb",
        "31.5",
        "--measurer",
        "dr-c",
    ]);
    assert!(r.status.success(), "{r:?}");
    let list = String::from_utf8_lossy(&db.scolio(&["patient", "list"]).stdout).to_string();
    assert!(
        list.starts_with("P-0042\tborn 2011\tF\tright thoracic\tRisser 2"),
        "{list}"
    );
    let show = db.scolio(&["patient", "show", "P-0042"]);
    let v: serde_json::Value = serde_json::from_slice(&show.stdout).unwrap();
    assert_eq!(v["patient"]["risser"], 2);
    assert_eq!(v["radiographs"][0]["cobb_deg"], 31.5);
    assert_eq!(v["radiographs"][0]["measurer"], "dr-c");
    // The audit trail: each change under its own user, in order, with a UTC time.
    let mut store = db.open("dr-d");
    let trail = store.audit_trail(Some("P-0042")).unwrap();
    let who: Vec<(&str, &str, &str)> = trail
        .iter()
        .map(|a| (a.user.as_str(), a.action.as_str(), a.entity.as_str()))
        .collect();
    assert_eq!(
        who,
        [
            ("dr-a", "insert", "patients"),
            ("dr-b", "insert", "radiographs")
        ]
    );
    assert!(
        trail
            .iter()
            .all(|a| a.at.ends_with('Z') && a.at.len() >= 20),
        "{trail:?}"
    );
}

fn bad_records_are_refused_naming_the_field_and_nothing_is_written(backend: Backend) {
    let db = Db::new(backend, "bad");
    let mut store = db.open("dr-a");
    store.add_patient(&patient("P-1")).unwrap();
    let audit_before = db.count("audit");
    let cases: Vec<(Patient, &str)> = vec![
        (patient("P-1"), "exists already"),
        (patient("Jane Doe"), "pseudonymous code"),
        (patient(""), "pseudonymous code"),
        (
            Patient {
                risser: 6,
                ..patient("P-2")
            },
            "Risser grade",
        ),
        (
            Patient {
                sex: "female".into(),
                ..patient("P-2")
            },
            "sex",
        ),
        (
            Patient {
                birth_year: 20,
                ..patient("P-2")
            },
            "birth year",
        ),
    ];
    for (p, words) in cases {
        let e = store.add_patient(&p).unwrap_err().to_string();
        assert!(e.contains(words), "{p:?}: {e}");
    }
    for (code, r, words) in [
        ("P-9", radiograph("2026-01-02", 30.0), "no patient"),
        ("P-1", radiograph("2026-13-02", 30.0), "date"),
        ("P-1", radiograph("yesterday", 30.0), "date"),
        ("P-1", radiograph("2026-01-02", f64::NAN), "Cobb angle"),
        ("P-1", radiograph("2026-01-02", -4.0), "Cobb angle"),
    ] {
        let e = store.add_radiograph(code, &r).unwrap_err().to_string();
        assert!(e.contains(words), "{code} {r:?}: {e}");
    }
    assert_eq!(db.count("patients"), 1);
    assert_eq!(db.count("radiographs"), 0);
    assert_eq!(
        db.count("audit"),
        audit_before,
        "a refusal leaves no audit row"
    );
    // Through the CLI: exit 1 and the message.
    let out = db.scolio(&[
        "patient",
        "add",
        "P-1",
        "--birth-year",
        "2011",
        "--sex",
        "F",
        "--curve",
        "x",
        "--risser",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists already"));
    // A store that cannot be reached is named, without its password; another kind of URL is
    // refused by its scheme.
    for (at, words) in [
        (
            "postgres://dr:s3cr3t@127.0.0.1:1/records",
            "postgres://dr:***@127.0.0.1:1/records: cannot open the clinic store",
        ),
        ("mysql://dr:s3cr3t@host/records", "not mysql://"),
    ] {
        let out = Db {
            at: at.into(),
            ..Db::new(backend, "unreachable")
        }
        .scolio(&["init"]);
        let said = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{said}");
        assert!(said.contains(words) && !said.contains("s3cr3t"), "{said}");
    }
}

/// Export writes every record of the patient; delete removes the patient and, by the foreign
/// key's cascade, their radiographs, and audits it, keeping the trail. With `ON DELETE CASCADE`
/// taken off `radiographs.patient_id`, the deletion fails on the foreign key and so does this
/// (checked once). (Dropping `foreign_keys = ON` from `Store::open` does not: rusqlite's
/// bundled SQLite turns foreign keys on by default; the pragma keeps them on with any SQLite.)
fn a_patient_is_exported_whole_then_deleted_with_the_deletion_audited(backend: Backend) {
    let db = Db::new(backend, "export");
    let mut store = db.open("dr-a");
    store.add_patient(&patient("P-7")).unwrap();
    store.add_patient(&patient("P-8")).unwrap();
    for (date, cobb) in [("2026-09-01", 34.0), ("2026-12-01", 29.5)] {
        store
            .add_radiograph("P-7", &radiograph(date, cobb))
            .unwrap();
    }
    store
        .add_radiograph("P-8", &radiograph("2026-10-10", 40.0))
        .unwrap();
    drop(store);
    let out = db.dir.join("P-7");
    let to = out.to_str().unwrap();
    let e = db.scolio(&["patient", "export", "P-7", "--out-dir", to]);
    assert!(e.status.success(), "{e:?}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("patient.json")).unwrap()).unwrap();
    assert_eq!(p["patient"]["code"], "P-7");
    let cobbs: Vec<f64> = p["radiographs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["cobb_deg"].as_f64().unwrap())
        .collect();
    assert_eq!(cobbs, [34.0, 29.5]);
    let audit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    assert_eq!(audit.as_array().unwrap().len(), 3, "{audit}");
    let d = db.scolio(&["--user", "dr-b", "patient", "delete", "P-7"]);
    assert!(d.status.success(), "{d:?}");
    assert!(String::from_utf8_lossy(&d.stderr).contains("2 radiographs"));
    let gone = db.scolio(&["patient", "show", "P-7"]);
    assert_eq!(gone.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&gone.stderr).contains("no patient"));
    // Only P-8's radiograph is left; P-7's went with P-7.
    assert_eq!(db.count("radiographs"), 1);
    assert_eq!(db.count("patients"), 1);
    let mut store = db.open("dr-a");
    let trail = store.audit_trail(Some("P-7")).unwrap();
    let last = trail.last().unwrap();
    assert_eq!(
        (last.action.as_str(), last.user.as_str()),
        ("delete", "dr-b")
    );
    assert_eq!(trail.len(), 4, "filed, two radiographs, deleted: {trail:?}");
    assert_eq!(store.integrity_check().unwrap(), "ok");
}

/// The schema's version is the guard: a store one version ahead of this build (a newer scolio
/// migrated it) is refused unchanged. With the check in `Store::migrate` removed, the open
/// succeeds and this fails (checked once).
fn a_store_of_a_newer_schema_is_refused_unchanged(backend: Backend) {
    let db = Db::new(backend, "newer");
    db.open("dr-a");
    db.raw_exec(&format!(
        "INSERT INTO schema_migrations (version, name, applied_at) VALUES ({}, 'from the future', 'then')",
        SCHEMA_VERSION + 1
    ));
    let before = match backend {
        Backend::Sqlite => std::fs::read(&db.at).unwrap(),
        Backend::Postgres => Vec::new(),
    };
    let e = Store::open(db.location(), "dr-a")
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains(&format!("version {}", SCHEMA_VERSION + 1))
            && e.contains(&format!("this build's {SCHEMA_VERSION}")),
        "{e}"
    );
    if backend == Backend::Sqlite {
        assert_eq!(
            std::fs::read(&db.at).unwrap(),
            before,
            "nothing was changed"
        );
    }
    assert_eq!(
        db.count("audit"),
        SCHEMA_VERSION,
        "only the first open's migrations"
    );
    assert_eq!(
        db.count("schema_migrations"),
        SCHEMA_VERSION + 1,
        "nothing was changed"
    );
}

/// Two processes filing 40 patients each into the same new store at once: all 80 are there,
/// each once, with their 80 audit rows, the schema migrated once, and the store passes its
/// check. On SQLite the busy timeout and the immediate transactions are what make it so: with
/// the busy timeout at 0 the second writer fails with "database is locked" (checked once). On
/// PostgreSQL the write lock is: without it, two first opens both create the migrations table
/// and one fails (checked once).
fn two_processes_writing_at_once_lose_nothing(backend: Backend) {
    let db = std::sync::Arc::new(Db::new(backend, "concurrent"));
    let writers: Vec<_> = ["a", "b"]
        .iter()
        .map(|w| {
            let script = (0..40).map(|i| format!("P-{w}{i:02}")).collect::<Vec<_>>();
            let db = db.clone();
            let w = w.to_string();
            std::thread::spawn(move || {
                for code in script {
                    let out = db.scolio(&[
                        "--user",
                        &w,
                        "patient",
                        "add",
                        &code,
                        "--birth-year",
                        "2010",
                        "--sex",
                        "M",
                        "--curve",
                        "double major",
                        "--risser",
                        "3",
                    ]);
                    assert!(out.status.success(), "{code}: {out:?}");
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    assert_eq!(db.count("patients"), 80);
    let mut store = db.open("check");
    let trail = store.audit_trail(None).unwrap();
    assert_eq!(trail.iter().filter(|a| a.action == "insert").count(), 80);
    assert_eq!(
        trail.iter().filter(|a| a.action == "migrate").count(),
        MIGRATIONS.len()
    );
    assert_eq!(store.integrity_check().unwrap(), "ok");
}

/// A live session's log folder, recorded once per test process: the software rig (`scolio
/// rig-emulator`) and `scolio record --source` for 4 s (the set-points of the paper's run sent,
/// the rings moved and held), as a clinic would bring it to be filed.
/// The software rig (`scolio rig-emulator`, running `rig_s`) and `scolio record --source` on it
/// for `record_s`, both on loopback under a test key in `dir`, the recording `dir/live.rrd` (its
/// log `dir/live.session`); `extra`: more of the recorder's arguments. (rig, recorder)
fn rig_and_recorder(
    dir: &std::path::Path,
    rig_s: u32,
    record_s: u32,
    extra: &[&str],
) -> (std::process::Child, Command) {
    let key = common::test_key_file(&dir.join("key"));
    let port = || {
        std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    };
    let (rig, host) = (port(), port());
    let emulator = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["rig-emulator", "--duration", &rig_s.to_string()])
        .arg("--key")
        .arg(&key)
        .args(["--bind", &format!("127.0.0.1:{rig}")])
        .args(["--peer", &format!("127.0.0.1:{host}")])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut recorder = Command::new(env!("CARGO_BIN_EXE_scolio"));
    recorder
        .arg("record")
        .args(["--source", &format!("udp://127.0.0.1:{host}")])
        .args(["--rig", &format!("127.0.0.1:{rig}")])
        .args(["--duration", &record_s.to_string()])
        .args(["--controller", "mraic", "--frames", "0"])
        .arg("--key")
        .arg(&key)
        .arg("--rrd")
        .arg(dir.join("live.rrd"))
        .args(extra);
    (emulator, recorder)
}

fn recorded_session() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("scolio-clinic-{}-live", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (emulator, mut recorder) = rig_and_recorder(&dir, 6, 4, &[]);
        let out = recorder.output().unwrap();
        let _ = emulator.wait_with_output();
        assert!(out.status.success(), "{out:?}");
        dir.join("live.session")
    })
}

/// A copy of the recorded session to change, in the test's folder.
fn session_copy(db: &Db, name: &str) -> PathBuf {
    let to = db.dir.join(name);
    std::fs::create_dir_all(&to).unwrap();
    for f in ["telemetry.csv", "commands.csv", "session.json"] {
        std::fs::copy(recorded_session().join(f), to.join(f)).unwrap();
    }
    to
}

/// A copy of the recorded session that is a session of its own: one stroke of its first row
/// changed by `i + 1` um (its telemetry's SHA-256 differs).
fn distinct_copy(db: &Db, name: &str, i: usize) -> PathBuf {
    let dir = session_copy(db, name);
    let text = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    let (first, others) = rest.split_once('\n').unwrap();
    let mut f: Vec<String> = first.split(',').map(String::from).collect();
    f[5] = format!("{}", f[5].parse::<f32>().unwrap() + 0.001 * (i + 1) as f32);
    std::fs::write(
        dir.join("telemetry.csv"),
        format!("{header}\n{}\n{others}", f.join(",")),
    )
    .unwrap();
    dir
}

fn file_patient(db: &Db, code: &str) {
    db.open("dr-a").add_patient(&patient(code)).unwrap();
}

fn import(db: &Db, code: &str, dir: &std::path::Path) -> Output {
    db.scolio(&[
        "--user",
        "dr-r",
        "session",
        "import",
        code,
        dir.to_str().unwrap(),
        "--session",
        "1",
    ])
}

/// The telemetry rows' pad forces, read here with the csv crate alone: the largest and its
/// channel, and the number of rows.
fn pads_by_hand(dir: &std::path::Path) -> (f64, usize, usize) {
    let mut r = csv::Reader::from_path(dir.join("telemetry.csv")).unwrap();
    let header = r.headers().unwrap().clone();
    let pads: Vec<usize> = (1..=18)
        .map(|i| {
            header
                .iter()
                .position(|h| h == format!("pad_n_{i}"))
                .unwrap()
        })
        .collect();
    let (mut peak, mut channel, mut rows) = (0.0f64, 0, 0);
    for row in r.records() {
        let row = row.unwrap();
        rows += 1;
        for (c, i) in pads.iter().enumerate() {
            let f: f64 = row[*i].parse::<f32>().unwrap() as f64;
            if f > peak {
                (peak, channel) = (f, c + 1);
            }
        }
    }
    (peak, channel, rows)
}

/// A session is filed with the figures its log holds: the count of messages, the largest pad
/// force and its channel (both checked against the log read here by the csv crate alone), the
/// telemetry's SHA-256 (against sha2 over the file), the rings at the hold (the achieved
/// within a few mm of the planned: the software rig tracks its targets), the torso identified
/// or withheld with a reason, and an audit row. The same log again is refused, nothing written.
fn a_live_session_is_filed_with_its_figures_once(backend: Backend) {
    use sha2::Digest;
    let db = Db::new(backend, "sessions");
    file_patient(&db, "P-5");
    let dir = session_copy(&db, "live-1");
    let out = import(&db, "P-5", &dir);
    assert!(out.status.success(), "{out:?}");
    let mut store = db.open("dr-a");
    let sessions = store.sessions("P-5").unwrap();
    assert_eq!(sessions.len(), 1);
    let s = &sessions[0];
    let (peak, channel, rows) = pads_by_hand(&dir);
    assert_eq!(s.messages as usize, rows);
    assert!(rows > 2000, "{rows} messages in 4 s at 1 kHz");
    assert_eq!(
        (s.peak_pad_n as f32, s.peak_pad as usize),
        (peak as f32, channel)
    );
    let sha = sha2::Sha256::digest(std::fs::read(dir.join("telemetry.csv")).unwrap());
    let hex: String = sha.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(s.telemetry_sha256, hex);
    assert!(
        !s.interrupted && s.ended_unix_ms.is_some() && s.cut_rows == 0,
        "{s:?}"
    );
    assert_eq!(s.plan_session, Some(1));
    assert_eq!(s.rings.len(), 3);
    assert!(s.hold_t_s.is_some(), "the rings held: {s:?}");
    for g in &s.rings {
        let (p, a) = (g.planned.unwrap(), g.achieved.unwrap());
        for i in 0..3 {
            assert!(
                (p[i] - a[i]).abs() < 5.0,
                "{}: planned {p:?}, achieved {a:?}",
                g.ring
            );
        }
        // An axis is either identified (a positive stiffness) or withheld with its reason.
        for i in 0..6 {
            match (&g.stiffness[i], &g.withheld[i]) {
                (Some(k), None) => assert!(*k > 0.0, "{g:?}"),
                (None, Some(why)) => assert!(!why.is_empty()),
                other => panic!("{}: axis {i}: {other:?}", g.ring),
            }
        }
    }
    assert!(
        s.cobb_planned_deg.is_some() && s.cobb_achieved_deg.is_some(),
        "{s:?}"
    );
    let trail = store.audit_trail(Some("P-5")).unwrap();
    let last = trail.last().unwrap();
    assert_eq!(
        (last.user.as_str(), last.entity.as_str()),
        ("dr-r", "sessions")
    );
    // Again: refused, nothing written.
    let audit_before = db.count("audit");
    let again = import(&db, "P-5", &dir);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("filed already"),
        "{again:?}"
    );
    assert_eq!(db.count("sessions"), 1);
    assert_eq!(db.count("audit"), audit_before);
    // The patient's show and export carry it; the deletion takes it with the patient.
    let show: serde_json::Value =
        serde_json::from_slice(&db.scolio(&["patient", "show", "P-5"]).stdout).unwrap();
    assert_eq!(show["sessions"][0]["messages"], s.messages);
    let d = db.scolio(&["patient", "delete", "P-5"]);
    assert!(
        String::from_utf8_lossy(&d.stderr).contains("1 sessions"),
        "{d:?}"
    );
    assert_eq!(db.count("sessions") + db.count("session_rings"), 0);
}

/// What is not a whole live session is refused, naming the file, and nothing is written: a
/// folder without its manifest, without commands.csv, a header that is not a session log's, a
/// row damaged in the middle (rows follow it), a log without one whole row, a patient not
/// filed.
fn a_folder_that_is_not_a_whole_session_is_refused_and_nothing_is_written(backend: Backend) {
    let db = Db::new(backend, "bad_sessions");
    file_patient(&db, "P-6");
    let audit_before = db.count("audit");
    type Spoil = Box<dyn Fn(&std::path::Path)>;
    let cases: Vec<(&str, Spoil, &str)> = vec![
        (
            "no-manifest",
            Box::new(|d| std::fs::remove_file(d.join("session.json")).unwrap()),
            "session.json",
        ),
        (
            "no-commands",
            Box::new(|d| std::fs::remove_file(d.join("commands.csv")).unwrap()),
            "commands.csv",
        ),
        (
            "bad-header",
            Box::new(|d| std::fs::write(d.join("telemetry.csv"), "a,b,c\n1,2,3\n").unwrap()),
            "not a session log",
        ),
        (
            "damaged-row",
            Box::new(|d| {
                let text = std::fs::read_to_string(d.join("telemetry.csv")).unwrap();
                let mut lines: Vec<String> = text.lines().map(String::from).collect();
                lines[100] = lines[100].replacen(',', ",x", 3);
                std::fs::write(d.join("telemetry.csv"), lines.join("\n") + "\n").unwrap();
            }),
            "row 101 is not a whole row",
        ),
        (
            "header-only",
            Box::new(|d| {
                let text = std::fs::read_to_string(d.join("telemetry.csv")).unwrap();
                let header = text.lines().next().unwrap().to_string();
                std::fs::write(d.join("telemetry.csv"), header + "\n").unwrap();
            }),
            "no whole telemetry row",
        ),
    ];
    for (name, spoil, words) in cases {
        let dir = session_copy(&db, name);
        spoil(&dir);
        let out = import(&db, "P-6", &dir);
        let said = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {said}");
        assert!(said.contains(words), "{name}: {said}");
    }
    let out = import(&db, "P-404", &session_copy(&db, "whole"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no patient"));
    assert_eq!(db.count("sessions"), 0);
    assert_eq!(db.count("audit"), audit_before);
}

/// A session cut by a crash (its manifest without an end, the last row cut mid-number) is filed
/// as interrupted, its whole rows read and the cut one counted.
fn a_session_cut_by_a_crash_is_filed_as_interrupted(backend: Backend) {
    let db = Db::new(backend, "crashed");
    file_patient(&db, "P-7");
    let dir = session_copy(&db, "live-crashed");
    let manifest = std::fs::read_to_string(dir.join("session.json")).unwrap();
    let mut m: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    m["ended_unix_ms"] = serde_json::Value::Null;
    std::fs::write(dir.join("session.json"), m.to_string()).unwrap();
    let text = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let rows = text.lines().count() - 1;
    let cut = text.trim_end().rfind(',').unwrap() - 3;
    std::fs::write(dir.join("telemetry.csv"), &text[..cut]).unwrap();
    let out = import(&db, "P-7", &dir);
    assert!(out.status.success(), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("interrupted"));
    let s = &db.open("dr-a").sessions("P-7").unwrap()[0];
    assert!(s.interrupted && s.ended_unix_ms.is_none());
    assert_eq!((s.messages as usize, s.cut_rows), (rows - 1, 1));
}

/// A longer log (the recorded one, its rows written 6 times over at later times, about 24,000
/// messages), imported by a child process that is killed at 12 points of its import. After each
/// kill the store passes its check and holds no session, or the whole one: a session and its
/// three rings are filed in one transaction after the log is read. Then an import to the end
/// files it once. The rows of a session without its rings are what the check counts (removing
/// the transaction, filing the rings in their own, shows them: checked once).
fn a_kill_during_an_import_leaves_the_whole_session_or_none(backend: Backend) {
    let db = Db::new(backend, "killed");
    file_patient(&db, "P-8");
    let dir = session_copy(&db, "long");
    let text = std::fs::read_to_string(recorded_session().join("telemetry.csv")).unwrap();
    let mut lines = text.lines();
    let mut long = String::from(lines.next().unwrap());
    long.push('\n');
    let rows: Vec<&str> = lines.collect();
    let span: u64 = rows
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    for copy in 0..6u64 {
        for row in &rows {
            let (host, rest) = row.split_once(',').unwrap();
            let host: u64 = host.parse().unwrap();
            long.push_str(&format!("{},{rest}\n", host + copy * (span + 1000)));
        }
    }
    std::fs::write(dir.join("telemetry.csv"), long).unwrap();
    let started = std::time::Instant::now();
    assert!(import_killed_after(&db, &dir, None).success());
    let whole = started.elapsed();
    db.raw_exec("DELETE FROM sessions");
    let mut filed = 0;
    for i in 1..=12u32 {
        let at = whole.mul_f64(f64::from(i) / 12.0);
        import_killed_after(&db, &dir, Some(at));
        let mut store = db.open("dr-a");
        assert_eq!(store.integrity_check().unwrap(), "ok", "killed at {at:?}");
        let n = db.count("sessions");
        assert!(n <= 1, "{n}");
        if n == 1 {
            assert_eq!(db.count("session_rings"), 3);
            filed += 1;
            db.raw_exec("DELETE FROM sessions");
        }
    }
    eprintln!("{filed} of 12 killed imports had committed (a whole import: {whole:?})");
    assert!(import_killed_after(&db, &dir, None).success());
    assert_eq!(db.count("sessions"), 1);
}

/// Run `session import` of `dir` in a child, killed (SIGKILL) after `kill_at` where given.
fn import_killed_after(
    db: &Db,
    dir: &std::path::Path,
    kill_at: Option<std::time::Duration>,
) -> std::process::ExitStatus {
    let mut child = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["clinic", "--db", &db.at, "session", "import", "P-8"])
        .arg(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    if let Some(at) = kill_at {
        std::thread::sleep(at);
        let _ = child.kill();
    }
    child.wait().unwrap()
}

/// Two processes importing three sessions each into one store at once: all six are filed, each
/// once, with their rings.
fn two_processes_importing_at_once_lose_no_session(backend: Backend) {
    let db = std::sync::Arc::new(Db::new(backend, "imports"));
    file_patient(&db, "P-9");
    // Six different logs.
    let dirs: Vec<PathBuf> = (0..6)
        .map(|i| distinct_copy(&db, &format!("live-{i}"), i))
        .collect();
    let writers: Vec<_> = dirs
        .chunks(3)
        .map(|chunk| {
            let (db, chunk) = (db.clone(), chunk.to_vec());
            std::thread::spawn(move || {
                for dir in chunk {
                    let out = import(&db, "P-9", &dir);
                    assert!(out.status.success(), "{}: {out:?}", dir.display());
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    assert_eq!(db.count("sessions"), 6);
    assert_eq!(db.count("session_rings"), 18);
    assert_eq!(db.open("dr-a").integrity_check().unwrap(), "ok");
}

/// The course report of a patient with two sessions and two radiographs: the sessions in the
/// order they started, each with its rings; the Cobb angle over time holds both sessions'
/// estimates (the achieved ones, as filed) and both radiographs, in date order, days counted
/// from the first; the HTML page has the figure and every session.
fn a_course_report_shows_the_sessions_and_the_cobb_angle_over_time(backend: Backend) {
    let db = Db::new(backend, "course");
    file_patient(&db, "P-3");
    let mut store = db.open("dr-a");
    // One radiograph before the sessions, one long after (the sessions start today).
    store
        .add_radiograph("P-3", &radiograph("2020-01-15", 38.0))
        .unwrap();
    store
        .add_radiograph("P-3", &radiograph("2099-06-01", 22.5))
        .unwrap();
    for i in 0..2 {
        let dir = distinct_copy(&db, &format!("course-{i}"), i);
        assert!(import(&db, "P-3", &dir).status.success());
    }
    let out = db.dir.join("report");
    let r = db.scolio(&[
        "course",
        "report",
        "P-3",
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{r:?}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let filed = store.sessions("P-3").unwrap();
    let sessions = v["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    for (s, f) in sessions.iter().zip(&filed) {
        assert_eq!(s["id"], f.id);
        assert_eq!(s["rings"].as_array().unwrap().len(), 3);
        assert!(s["started_at"].as_str().unwrap().ends_with('Z'));
    }
    let points = v["cobb_over_time"].as_array().unwrap();
    let kinds: Vec<&str> = points.iter().map(|p| p["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["radiograph", "estimate", "estimate", "radiograph"]);
    assert_eq!(points[0]["day"], 0.0);
    assert_eq!(points[3]["cobb_deg"], 22.5);
    let estimates: Vec<f64> = points[1..3]
        .iter()
        .map(|p| p["cobb_deg"].as_f64().unwrap())
        .collect();
    // As filed (to the last digits serde_json's default float reader rounds).
    for (e, s) in estimates.iter().zip(&filed) {
        assert!(
            (e - s.cobb_achieved_deg.unwrap()).abs() < 1e-12,
            "{e} {s:?}"
        );
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("Course of P-3"),
        "{html}"
    );
    assert!(html.contains("radiographs (measured)"));
}

fn repo(path: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn sha_of(path: &std::path::Path) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(std::fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A plan checked on P-1's scan is attached to P-1 (its plan file, report and machine stored by
/// their SHA-256, as sha2 computes them here; the verdict and Cobb angles those of its
/// report.json), and refused for P-2, whose scan it is not, naming whose it is, with nothing
/// written; refused again once attached, and once its plan file has changed since the check. A
/// session names it; the export writes every file back byte for byte; the deletion removes the
/// files no other patient has.
fn a_plan_is_attached_only_to_the_patient_whose_scan_it_was_checked_on(backend: Backend) {
    let db = Db::new(backend, "plans");
    file_patient(&db, "P-1");
    file_patient(&db, "P-2");
    let rt = (
        "scans/synthetic_right_thoracic_35deg.ply",
        "scans/synthetic_right_thoracic_35deg.landmarks.json",
    );
    let dc = (
        "scans/synthetic_double_curve.ply",
        "scans/synthetic_double_curve.landmarks.json",
    );
    for (code, (scan, lm)) in [("P-1", rt), ("P-2", dc)] {
        let out = db.scolio(&[
            "scan",
            "add",
            code,
            "--scan",
            repo(scan).to_str().unwrap(),
            "--landmarks",
            repo(lm).to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{out:?}");
    }
    let plan = db.dir.join("plan.toml");
    std::fs::write(
        &plan,
        format!(
            "format = 1\nname = \"P-1 course\"\n[patient]\nlandmarks = \"{}\"\nmachine = \"{}\"\nscan = \"{}\"\n[target]\ncobb_deg = 30.0\n[[session]]\nfraction = 1.0\nramp_s = 0.5\nhold_s = 0.5\nrelease_s = 0.5\n",
            repo(rt.1).display(),
            repo("assets/exoskeleton/machine.toml").display(),
            repo(rt.0).display()
        ),
    )
    .unwrap();
    let check = db.dir.join("check");
    let out = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["plan", "check"])
        .arg(&plan)
        .arg("--out-dir")
        .arg(&check)
        .output()
        .unwrap();
    assert!(check.join("inputs.json").exists(), "{out:?}");
    let attach = |code: &str| db.scolio(&["plan", "attach", code, check.to_str().unwrap()]);
    let audit_before = db.count("audit");
    let other = attach("P-2");
    let said = String::from_utf8_lossy(&other.stderr);
    assert_eq!(other.status.code(), Some(1), "{said}");
    assert!(
        said.contains("a plan of another scan") && said.contains("P-1's"),
        "{said}"
    );
    assert_eq!(db.count("plans"), 0);
    assert_eq!(db.count("audit"), audit_before);
    let ours = attach("P-1");
    assert!(ours.status.success(), "{ours:?}");
    let mut store = db.open("dr-a");
    let plans = store.plans("P-1").unwrap();
    assert_eq!(plans.len(), 1);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(check.join("report.json")).unwrap()).unwrap();
    assert_eq!(plans[0].feasible, report["feasible"].as_bool().unwrap());
    assert_eq!(
        plans[0].cobb_after_deg,
        report["cobb_after_deg"].as_f64().unwrap()
    );
    assert_eq!(plans[0].plan_sha256, sha_of(&plan));
    assert_eq!(plans[0].report_sha256, sha_of(&check.join("report.json")));
    assert_eq!(
        plans[0].scan_sha256.as_deref(),
        Some(sha_of(&repo(rt.0)).as_str())
    );
    let files = store.files("P-1").unwrap();
    let kinds: Vec<&str> = files.iter().map(|f| f.kind.as_str()).collect();
    for kind in ["scan", "landmarks", "plan", "report", "machine"] {
        assert!(kinds.contains(&kind), "{kinds:?}");
    }
    let lm = files.iter().find(|f| f.kind == "landmarks").unwrap();
    assert!(
        lm.frame.as_deref().unwrap().starts_with("patient"),
        "{lm:?}"
    );
    let again = attach("P-1");
    assert!(String::from_utf8_lossy(&again.stderr).contains("attached already"));
    let text = std::fs::read_to_string(&plan).unwrap();
    std::fs::write(&plan, text + "# edited after the check\n").unwrap();
    let changed = attach("P-1");
    assert!(
        String::from_utf8_lossy(&changed.stderr).contains("changed since the check"),
        "{changed:?}"
    );
    assert_eq!(db.count("plans"), 1);
    // A session of the plan; a plan that is not the patient's is refused.
    let dir = session_copy(&db, "of-plan");
    let with = |plan: &str| {
        db.scolio(&[
            "session",
            "import",
            "P-1",
            dir.to_str().unwrap(),
            "--plan",
            plan,
            "--session",
            "1",
        ])
    };
    assert!(String::from_utf8_lossy(&with("99").stderr).contains("has no plan 99"));
    assert!(with(&plans[0].id.to_string()).status.success());
    assert_eq!(store.sessions("P-1").unwrap()[0].plan_id, Some(plans[0].id));
    // The export gives every file back as filed.
    let out = db.dir.join("export");
    let e = db.scolio(&[
        "patient",
        "export",
        "P-1",
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert!(e.status.success(), "{e:?}");
    let exported: Vec<PathBuf> = std::fs::read_dir(out.join("files"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(exported.len(), files.len());
    let scan = exported
        .iter()
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("scan-")
        })
        .unwrap();
    assert_eq!(
        std::fs::read(scan).unwrap(),
        std::fs::read(repo(rt.0)).unwrap()
    );
    // A new version of the plan (docs/clinic.md "Plan versions"): attached with --revises and
    // its reason, linked to the plan it revises, starting after the session filed of it; a
    // version that loosens a limit of the plan it revises is refused, naming the limit, and
    // nothing is written. (Without `check_revision`'s test of the limits the third attach
    // succeeds: checked once.)
    let version = |name: &str, limits: &str| {
        let path = db.dir.join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&plan)
            .unwrap()
            .replace("P-1 course", name);
        std::fs::write(&path, format!("{text}\n[limits]\n{limits}\n")).unwrap();
        let check = db.dir.join(format!("{name}-check"));
        let out = Command::new(env!("CARGO_BIN_EXE_scolio"))
            .args(["plan", "check"])
            .arg(&path)
            .arg("--out-dir")
            .arg(&check)
            .output()
            .unwrap();
        assert!(check.join("inputs.json").exists(), "{out:?}");
        check
    };
    let v2 = version("P-1 course v2", "contact_n = 60.0");
    let revise = |dir: &std::path::Path, of: i64| {
        db.scolio(&[
            "plan",
            "attach",
            "P-1",
            dir.to_str().unwrap(),
            "--revises",
            &of.to_string(),
            "--reason",
            "T7 tissue stiffer than planned",
        ])
    };
    let out = revise(&v2, plans[0].id);
    assert!(out.status.success(), "{out:?}");
    let versions = store.plans("P-1").unwrap();
    assert_eq!(versions.len(), 2);
    let v = &versions[1];
    assert_eq!(
        (v.revises, v.first_session, v.reason.as_deref()),
        (Some(plans[0].id), 2, Some("T7 tissue stiffer than planned"))
    );
    assert_eq!((versions[0].revises, versions[0].first_session), (None, 1));
    let listed = db.scolio(&["plan", "list", "P-1"]);
    assert!(
        String::from_utf8_lossy(&listed.stdout)
            .contains(&format!("revises plan {} from session 2", plans[0].id)),
        "{listed:?}"
    );
    let v3 = version("P-1 course v3", "contact_n = 65.0");
    let (audit, files_before) = (db.count("audit"), db.count("files"));
    let looser = revise(&v3, v.id);
    let said = String::from_utf8_lossy(&looser.stderr);
    assert_eq!(looser.status.code(), Some(1), "{said}");
    assert!(
        said.contains("may not loosen a limit")
            && said.contains("contact_n 65 against the old plan's 60"),
        "{said}"
    );
    assert_eq!(
        (db.count("plans"), db.count("audit"), db.count("files")),
        (2, audit, files_before)
    );
    let missing = revise(&v3, 99);
    assert!(String::from_utf8_lossy(&missing.stderr).contains("has no plan 99"));
    // Deleting P-1 leaves P-2's two files alone.
    assert!(db.scolio(&["patient", "delete", "P-1"]).status.success());
    assert_eq!(db.count("files"), 2);
    assert_eq!(db.count("plans"), 0);
}

/// A session of the software rig run in this process, faster than real time, logged into `dir`
/// as the studio logs one: one set-point (MRAIC, every SGP to `offset` from rest in 2 s; the
/// rings' probe where `probe`), heartbeats every 10 ms, `ticks` ms of telemetry.
fn in_process_session(dir: &std::path::Path, seed: u64, offset: [f32; 6], probe: bool, ticks: u32) {
    use scolio_studio::rig::emulator::RigSim;
    use scolio_studio::rig::protocol::{ControllerId, Message, Payload, SetPoint, Target};
    use scolio_studio::rig::session_log::SessionLog;
    use std::time::{Duration, Instant};
    let mut rig = RigSim::new(seed);
    let started = Instant::now();
    let mut log = SessionLog::create(dir, started).unwrap();
    let targets: [Target; 3] = [Target {
        // A set-point is an offset from rest (docs/protocol.md "Set-point").
        pose: offset,
        duration_s: 2.0,
    }; 3];
    let mut sequence = 0;
    let mut send = |rig: &mut RigSim, log: &mut SessionLog, at: Instant, payload: Payload| {
        sequence += 1;
        log.command(at, sequence, &payload).unwrap();
        rig.apply(&Message {
            sequence,
            timestamp_us: 0,
            payload,
        })
        .unwrap();
    };
    let set_point = SetPoint {
        enable: true,
        controller: ControllerId::Mraic,
        targets,
        probe,
        coupled: false,
    };
    send(&mut rig, &mut log, started, Payload::SetPoint(set_point));
    for i in 0..ticks {
        let at = started + Duration::from_millis(i.into());
        if i % 10 == 0 {
            send(&mut rig, &mut log, at, Payload::Heartbeat);
        }
        let t = rig.tick();
        log.telemetry(at, i, u64::from(i) * 1000, &t).unwrap();
    }
    drop(log);
}

/// A session that moves: the software rig logged in this process (`SessionLog`, as a live
/// session writes it) with a set-point 5 mm to the patient's left on every SGP in 2 s, then
/// held to 6 s. Its summary finds the hold after the move, the planned T11 ring 5 mm from its
/// rest as the set-point put it (the first SGP carries T11 alone), and the rings achieved within
/// 2 mm of planned: the rig's MRAIC holds its targets under the torso's load. (The session
/// recorded through `record --source` above holds at rest: its run's targets end where they
/// start.)
#[test]
fn the_hold_of_a_moving_session_is_where_its_set_point_put_the_rings() {
    use scolio_studio::rig::envelope::RigMachine;
    let dir = std::env::temp_dir().join(format!("scolio-clinic-{}-moving", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let machine = RigMachine::shipped();
    in_process_session(&dir, 3, [0.0, 0.005, 0.0, 0.0, 0.0, 0.0], false, 6000);
    let s = scolio_studio::clinic::session::summarize(&dir, machine.clone()).unwrap();
    assert!(!s.interrupted());
    let hold = s.hold.expect("the rings held after the move");
    assert!(
        hold.t_s > 2.0,
        "the hold is after the 2 s move: {}",
        hold.t_s
    );
    let rest = machine
        .exoskeleton
        .ring_poses(&machine.exoskeleton.rest)
        .map(|p| p.position * 1e3);
    // The set-point moved SGP1's platform 5 mm in its base frame; T11's ring, on that platform,
    // moves the same 5 mm in {H} (turned by the base's mount).
    let moved = ((hold.planned[0][0] - rest[1].x).powi(2)
        + (hold.planned[0][1] - rest[1].y).powi(2)
        + (hold.planned[0][2] - rest[1].z).powi(2))
    .sqrt();
    assert!(
        (moved - 5.0).abs() < 0.5,
        "T11 planned {moved} mm from rest"
    );
    for k in 0..3 {
        let d: f64 = (0..3)
            .map(|i| (hold.planned[k][i] - hold.achieved[k][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 2.0, "ring {k}: achieved {d} mm from planned: {hold:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A live session is filed at its start as a row marked running (this process its owner), its
/// log folder taken (a second row for it is refused); at its end the log is read and filed as a
/// session, the row completed and linked to it, once. A live session whose rig sent nothing
/// completes with a note saying so and files nothing; so does one whose log is not there.
fn a_live_session_is_filed_running_at_its_start_and_completed_at_its_end(backend: Backend) {
    let db = Db::new(backend, "live_row");
    file_patient(&db, "P-7");
    let mut store = db.open("dr-l");
    let dir = db.dir.join("live-sessions/live-1");
    let id = store
        .begin_live_session("P-7", &dir, None, None, None)
        .unwrap();
    let row = store.live_session(id).unwrap();
    assert_eq!(row.state, LiveState::Running);
    assert_eq!(row.pid, i64::from(std::process::id()));
    assert_eq!(row.log_dir, dir.display().to_string());
    assert_eq!((db.count("sessions"), row.session_id), (0, None));
    let again = store.begin_live_session("P-7", &dir, None, None, None);
    assert!(
        again.unwrap_err().to_string().contains("filed already"),
        "a log folder is one live session's"
    );
    assert_eq!(db.count("live_sessions"), 1);
    // This process is alive and beats: recovery leaves its row alone.
    assert_eq!(store.live_heartbeat(id).unwrap(), LiveState::Running);
    assert!(
        store
            .recover_live_sessions(STALE_AFTER_MS)
            .unwrap()
            .is_empty()
    );
    // The log as the session wrote it, then the end.
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["telemetry.csv", "commands.csv", "session.json"] {
        std::fs::copy(recorded_session().join(f), dir.join(f)).unwrap();
    }
    let done = store.complete_live_session(id, Some(2)).unwrap();
    assert_eq!(
        (done.state, done.note.as_deref()),
        (LiveState::Completed, None)
    );
    let s = store.session(done.session_id.unwrap()).unwrap();
    assert_eq!(s.telemetry_sha256, sha_of(&dir.join("telemetry.csv")));
    assert!(!s.interrupted && s.messages > 1000, "{s:?}");
    assert_eq!((s.plan_session, done.plan_session), (Some(2), Some(2)));
    assert!(store.complete_live_session(id, None).is_err());
    assert_eq!(store.live_heartbeat(id).unwrap(), LiveState::Completed);
    assert_eq!(db.count("sessions"), 1);
    let trail = store.audit_trail(Some("P-7")).unwrap();
    let live: Vec<_> = trail
        .iter()
        .filter(|a| a.entity == "live_sessions")
        .map(|a| (a.user.as_str(), a.action.as_str()))
        .collect();
    assert_eq!(live, [("dr-l", "insert"), ("dr-l", "update")]);
    // A rig that sent nothing: a log of headers only.
    let quiet = db.dir.join("live-sessions/live-2");
    let id = store
        .begin_live_session("P-7", &quiet, None, None, None)
        .unwrap();
    let mut log =
        scolio_studio::rig::session_log::SessionLog::create(&quiet, std::time::Instant::now())
            .unwrap();
    log.finish().unwrap();
    drop(log);
    let done = store.complete_live_session(id, None).unwrap();
    assert_eq!((done.state, done.session_id), (LiveState::Completed, None));
    assert!(
        done.note
            .as_deref()
            .unwrap()
            .contains("no telemetry arrived"),
        "{done:?}"
    );
    // A log folder that was never written.
    let missing = db.dir.join("live-sessions/live-3");
    let id = store
        .begin_live_session("P-7", &missing, None, None, None)
        .unwrap();
    let done = store.complete_live_session(id, None).unwrap();
    assert!(
        done.note.as_deref().unwrap().contains("could not be read"),
        "{done:?}"
    );
    assert_eq!(db.count("sessions"), 1);
    assert_eq!(store.integrity_check().unwrap(), "ok");
}

/// `scolio record --source --clinic-patient` files its live session running at its start; a
/// SIGKILL in the middle leaves the row running and its log cut on disk. `clinic session
/// recover` finds it (its process is gone: the mechanism; with the process check removed, a
/// recovery with an hour's stale window finds nothing and this fails), files what the log holds
/// as an interrupted session and marks the row interrupted with a note naming the log. A second
/// recovery settles nothing. A running row of a live owner is left alone; one whose heartbeat
/// stopped a minute ago on another workstation is taken (the heartbeat's staleness: the second
/// mechanism), its missing log noted and nothing filed.
fn a_recorder_killed_mid_session_leaves_it_interrupted_with_its_log_filed(backend: Backend) {
    let db = Db::new(backend, "live_kill");
    file_patient(&db, "P-7");
    let log = db.dir.join("live.session");
    let (mut emulator, mut recorder) = rig_and_recorder(
        &db.dir,
        40,
        30,
        &[
            "--clinic-patient",
            "P-7",
            "--clinic-db",
            &db.at,
            "--clinic-user",
            "dr-k",
        ],
    );
    let mut recorder = recorder
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Killed once the log holds about a second of telemetry (1 kHz).
    let t0 = std::time::Instant::now();
    let rows = || {
        std::fs::read(log.join("telemetry.csv"))
            .map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count())
    };
    while rows() < 1000 {
        assert!(
            t0.elapsed().as_secs() < 60 && recorder.try_wait().unwrap().is_none(),
            "the recorder logged no second of telemetry"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    recorder.kill().unwrap();
    recorder.wait().unwrap();
    let _ = emulator.kill();
    let _ = emulator.wait();
    let mut store = db.open("dr-r");
    let rows_before = store.live_sessions("P-7").unwrap();
    assert_eq!(rows_before.len(), 1);
    assert_eq!(rows_before[0].state, LiveState::Running);
    assert_eq!(db.count("sessions"), 0);
    let out = db.scolio(&["--user", "dr-r", "session", "recover", "--stale-s", "3600"]);
    assert!(out.status.success(), "{out:?}");
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(printed.starts_with("live 1\tinterrupted"), "{printed}");
    let row = &store.live_sessions("P-7").unwrap()[0];
    assert_eq!(row.state, LiveState::Interrupted);
    let note = row.note.as_deref().unwrap();
    assert!(
        note.contains("its process") && note.contains(&log.display().to_string()),
        "{note}"
    );
    let s = store.session(row.session_id.unwrap()).unwrap();
    assert!(
        s.interrupted && s.ended_unix_ms.is_none() && s.messages >= 900,
        "{s:?}"
    );
    assert_eq!(s.telemetry_sha256, sha_of(&log.join("telemetry.csv")));
    assert_eq!(store.integrity_check().unwrap(), "ok");
    assert!(store.recover_live_sessions(0).unwrap().is_empty());
    let mine = store
        .begin_live_session("P-7", &db.dir.join("elsewhere"), None, None, None)
        .unwrap();
    assert!(
        store
            .recover_live_sessions(STALE_AFTER_MS)
            .unwrap()
            .is_empty()
    );
    let silent = scolio_studio::rig::session_log::unix_ms_now() - STALE_AFTER_MS - 1000;
    db.raw_exec(&format!(
        "UPDATE live_sessions SET host = 'ws-2', heartbeat_unix_ms = {silent} WHERE id = {mine}"
    ));
    let settled = store.recover_live_sessions(STALE_AFTER_MS).unwrap();
    assert_eq!(settled.len(), 1);
    let note = settled[0].note.as_deref().unwrap();
    assert!(
        note.contains("not been heard from") && note.contains("nothing filed"),
        "{note}"
    );
    assert_eq!(
        (settled[0].state, settled[0].session_id),
        (LiveState::Interrupted, None)
    );
    assert_eq!(db.count("sessions"), 1);
}

/// The patient's torso learnt from their sessions (docs/clinic.md "Torso revisions"): a session
/// without the probe identifies nothing and is not used, saying why; a probed one (the software
/// rig in this process, its torso the shipped one) is a revision, kept with its session, whose
/// belief holds the truth (every scale 1) within 3 of its own sd and is narrower than the prior
/// where the data tell (the spine). A second update finds nothing new; revisions of one
/// machine are not continued on another. Without the probe the session identifies nothing
/// and no revision is made (the first session here shows it).
fn the_torso_is_revised_from_each_session_that_identified_it(backend: Backend) {
    use scolio_studio::plan::adapt::{AdaptSettings, TorsoBelief};
    let db = Db::new(backend, "torso_rev");
    file_patient(&db, "P-9");
    let flat = session_copy(&db, "flat");
    assert!(import(&db, "P-9", &flat).status.success());
    let probed = db.dir.join("probed");
    in_process_session(&probed, 4, [0.0; 6], true, 6000);
    assert!(import(&db, "P-9", &probed).status.success());
    let out = db.scolio(&["--user", "dr-t", "course", "update", "P-9"]);
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert!(
        lines[0].contains("not used") && lines[0].contains("nothing identified"),
        "{text}"
    );
    assert!(lines[1].contains("revision 1\t1 sessions"), "{text}");
    // The plan is re-checked after a revision; this patient has none.
    assert!(
        lines[2].contains("not re-checked") && lines[2].contains("no plan attached"),
        "{text}"
    );
    let mut store = db.open("t");
    let sessions = store.sessions("P-9").unwrap();
    let revs = store.torso_revisions("P-9").unwrap();
    assert_eq!(revs.len(), 1);
    assert_eq!(revs[0].session_id, Some(sessions[1].id));
    assert_eq!(revs[0].machine, "shipped");
    let prior = TorsoBelief::prior(&AdaptSettings::default());
    for i in 0..4 {
        let z = revs[0].belief.mean[i] / revs[0].belief.sd(i);
        assert!(z.abs() < 3.0, "scale {i}: {:?}", revs[0]);
    }
    assert!(revs[0].belief.sd(3) < 0.5 * prior.sd(3), "{:?}", revs[0]);
    assert!(revs[0].note.contains("after session"), "{}", revs[0].note);
    // The learnt torso's vertebrae at the session's hold: the rig's torso is the plan's, so
    // within a degree of the plan's torso's estimate (the scales are 1 within their sd).
    let (p, a) = (
        revs[0].cobb_predicted_deg.expect("the probed session held"),
        sessions[1].cobb_achieved_deg.unwrap(),
    );
    assert!((p - a).abs() < 1.0, "{p} against {a}");
    let audit = store.audit_trail(Some("P-9")).unwrap();
    assert!(
        audit
            .iter()
            .any(|a| a.entity == "torso_revisions" && a.user == "dr-t"),
        "{audit:?}"
    );
    // The course report shows the revision and its reason.
    let out_dir = db.dir.join("course");
    let r = db.scolio(&[
        "course",
        "report",
        "P-9",
        "--out-dir",
        out_dir.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{r:?}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    let revisions = json["torso_revisions"].as_array().unwrap();
    assert_eq!(revisions.len(), 1);
    assert_eq!(revisions[0]["session_id"], sessions[1].id);
    assert_eq!(revisions[0]["belief"]["mean"].as_array().unwrap().len(), 4);
    let html = std::fs::read_to_string(out_dir.join("report.html")).unwrap();
    assert!(html.contains("The torso learnt from the sessions"));
    assert!(html.contains(&format!("after session {}", sessions[1].id)));
    // Nothing new.
    let again = db.scolio(&["course", "update", "P-9"]);
    assert!(again.status.success());
    assert!(String::from_utf8(again.stdout).unwrap().is_empty());
    assert_eq!(store.torso_revisions("P-9").unwrap().len(), 1);
    // Another machine's torso is not the one these scales are of.
    let other = db.scolio(&[
        "course",
        "update",
        "P-9",
        "--machine",
        repo("assets/exoskeleton/machine.toml").to_str().unwrap(),
    ]);
    assert!(!other.status.success());
    assert!(
        String::from_utf8(other.stderr)
            .unwrap()
            .contains("revisions are of machine shipped"),
    );
}
