//! The clinic store on both back ends, the same tests on each: a SQLite file (0600, WAL) and a
//! real PostgreSQL server (tests/pg), the schema's version, the records and their audit trail,
//! bad input refused with nothing written, a newer schema refused, and two processes writing at
//! once losing nothing.
#![cfg(feature = "clinic")]

mod pg;

use scolio_studio::clinic::{Location, Patient, Radiograph, SCHEMA_VERSION, Store};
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
    // The migration is itself audited, under the user given.
    let mut store = db.open("dr-b");
    let trail = store.audit_trail(None).unwrap();
    assert_eq!(trail.len(), 1);
    assert_eq!(
        (trail[0].action.as_str(), trail[0].user.as_str()),
        ("migrate", "dr-a")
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
    assert_eq!(db.count("audit"), 1, "only the first open's migration");
    assert_eq!(db.count("schema_migrations"), 2, "nothing was changed");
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
    assert_eq!(trail.iter().filter(|a| a.action == "migrate").count(), 1);
    assert_eq!(store.integrity_check().unwrap(), "ok");
}
