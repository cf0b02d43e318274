//! The clinic store on SQLite: its file (0600, WAL, foreign keys, the schema's version), its
//! records and their audit trail, bad input refused with nothing written, a newer schema
//! refused, and two processes writing at once losing nothing.
#![cfg(feature = "clinic")]

use scolio_studio::clinic::{Patient, Radiograph, SCHEMA_VERSION, Store};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scolio-clinic-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scolio(db: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scolio"))
        .arg("clinic")
        .arg("--db")
        .arg(db)
        .args(args)
        .output()
        .unwrap()
}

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

/// A second connection of SQLite's own, to read what the store wrote without going through it.
fn raw(db: &Path) -> rusqlite::Connection {
    rusqlite::Connection::open(db).unwrap()
}

fn count(db: &Path, table: &str) -> i64 {
    raw(db)
        .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))
        .unwrap()
}

#[test]
fn init_makes_a_private_wal_file_at_this_builds_schema() {
    let dir = scratch("init");
    let db = dir.join("records/clinic.sqlite");
    let out = scolio(&db, &["--user", "dr-a", "init"]);
    assert!(out.status.success(), "{out:?}");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(&format!("schema version {SCHEMA_VERSION}")),
        "{said}"
    );
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&db).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "the store is readable by its owner only");
    }
    let c = raw(&db);
    let mode: String = c
        .query_row("PRAGMA journal_mode", [], |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    let version: i64 = c
        .query_row("SELECT MAX(version) FROM schema_migrations", [], |r| {
            r.get(0)
        })
        .unwrap();
    assert_eq!(version, SCHEMA_VERSION);
    // The migration is itself audited, under the user given.
    let store = Store::open(&db, "dr-b").unwrap();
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

#[test]
fn patients_and_radiographs_are_filed_with_who_and_when() {
    let dir = scratch("records");
    let db = dir.join("clinic.sqlite");
    let add = scolio(
        &db,
        &[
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
        ],
    );
    assert!(add.status.success(), "{add:?}");
    let r = scolio(
        &db,
        &[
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
        ],
    );
    assert!(r.status.success(), "{r:?}");
    let list = String::from_utf8_lossy(&scolio(&db, &["patient", "list"]).stdout).to_string();
    assert!(
        list.starts_with("P-0042\tborn 2011\tF\tright thoracic\tRisser 2"),
        "{list}"
    );
    let show = scolio(&db, &["patient", "show", "P-0042"]);
    let v: serde_json::Value = serde_json::from_slice(&show.stdout).unwrap();
    assert_eq!(v["patient"]["risser"], 2);
    assert_eq!(v["radiographs"][0]["cobb_deg"], 31.5);
    assert_eq!(v["radiographs"][0]["measurer"], "dr-c");
    // The audit trail: each change under its own user, in order, with a UTC time.
    let store = Store::open(&db, "dr-d").unwrap();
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

#[test]
fn bad_records_are_refused_naming_the_field_and_nothing_is_written() {
    let dir = scratch("bad");
    let db = dir.join("clinic.sqlite");
    let mut store = Store::open(&db, "dr-a").unwrap();
    store.add_patient(&patient("P-1")).unwrap();
    let audit_before = count(&db, "audit");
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
    assert_eq!(count(&db, "patients"), 1);
    assert_eq!(count(&db, "radiographs"), 0);
    assert_eq!(
        count(&db, "audit"),
        audit_before,
        "a refusal leaves no audit row"
    );
    // Through the CLI: exit 1 and the message.
    let out = scolio(
        &db,
        &[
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
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists already"));
    let url = scolio(Path::new("postgres://clinic/db"), &["init"]);
    assert_eq!(url.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&url.stderr).contains("SQLite file"));
}

/// Export writes every record of the patient; delete removes the patient and, by the foreign
/// key's cascade, their radiographs, and audits it, keeping the trail. With `ON DELETE CASCADE`
/// taken off `radiographs.patient_id`, the deletion fails on the foreign key and so does this
/// (checked once). (Dropping `foreign_keys = ON` from `Store::open` does not: rusqlite's
/// bundled SQLite turns foreign keys on by default; the pragma keeps them on with any SQLite.)
#[test]
fn a_patient_is_exported_whole_then_deleted_with_the_deletion_audited() {
    let dir = scratch("export");
    let db = dir.join("clinic.sqlite");
    let mut store = Store::open(&db, "dr-a").unwrap();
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
    let out = dir.join("P-7");
    let to = out.to_str().unwrap();
    let e = scolio(&db, &["patient", "export", "P-7", "--out-dir", to]);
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
    let d = scolio(&db, &["--user", "dr-b", "patient", "delete", "P-7"]);
    assert!(d.status.success(), "{d:?}");
    assert!(String::from_utf8_lossy(&d.stderr).contains("2 radiographs"));
    let gone = scolio(&db, &["patient", "show", "P-7"]);
    assert_eq!(gone.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&gone.stderr).contains("no patient"));
    // Only P-8's radiograph is left; P-7's went with P-7.
    assert_eq!(count(&db, "radiographs"), 1);
    assert_eq!(count(&db, "patients"), 1);
    let store = Store::open(&db, "dr-a").unwrap();
    let trail = store.audit_trail(Some("P-7")).unwrap();
    let last = trail.last().unwrap();
    assert_eq!(
        (last.action.as_str(), last.user.as_str()),
        ("delete", "dr-b")
    );
    assert_eq!(trail.len(), 4, "filed, two radiographs, deleted: {trail:?}");
    assert_eq!(store.integrity_check().unwrap(), "ok");
}

/// The schema's version is the guard: a file one version ahead of this build (a newer scolio
/// migrated it) is refused unchanged. With the check in `Store::migrate` removed, the open
/// succeeds and this fails (checked once).
#[test]
fn a_store_of_a_newer_schema_is_refused_unchanged() {
    let dir = scratch("newer");
    let db = dir.join("clinic.sqlite");
    Store::open(&db, "dr-a").unwrap();
    raw(&db)
        .execute(
            "INSERT INTO schema_migrations (version, name, applied_at) VALUES (?1, 'from the future', 'then')",
            [SCHEMA_VERSION + 1],
        )
        .unwrap();
    let before = std::fs::read(&db).unwrap();
    let e = Store::open(&db, "dr-a").err().expect("refused").to_string();
    assert!(
        e.contains(&format!("version {}", SCHEMA_VERSION + 1))
            && e.contains(&format!("this build's {SCHEMA_VERSION}")),
        "{e}"
    );
    assert_eq!(std::fs::read(&db).unwrap(), before, "nothing was changed");
    assert_eq!(count(&db, "audit"), 1, "only the first open's migration");
}

/// Two processes filing 40 patients each into the same new file at once: all 80 are there, each
/// once, with their 80 audit rows, and the file passes SQLite's integrity check. The busy
/// timeout and the immediate transactions are what make it so: with the busy timeout at 0 the
/// second writer fails with "database is locked" (checked once).
#[test]
fn two_processes_writing_at_once_lose_nothing() {
    let dir = scratch("concurrent");
    let db = dir.join("clinic.sqlite");
    let writers: Vec<_> = ["a", "b"]
        .iter()
        .map(|w| {
            let script = (0..40).map(|i| format!("P-{w}{i:02}")).collect::<Vec<_>>();
            let db = db.clone();
            let w = w.to_string();
            std::thread::spawn(move || {
                for code in script {
                    let out = scolio(
                        &db,
                        &[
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
                        ],
                    );
                    assert!(out.status.success(), "{code}: {out:?}");
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    assert_eq!(count(&db, "patients"), 80);
    let store = Store::open(&db, "check").unwrap();
    let trail = store.audit_trail(None).unwrap();
    assert_eq!(trail.iter().filter(|a| a.action == "insert").count(), 80);
    assert_eq!(trail.iter().filter(|a| a.action == "migrate").count(), 1);
    assert_eq!(store.integrity_check().unwrap(), "ok");
}
