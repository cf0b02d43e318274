//! The clinic's records (feature `clinic`; docs/clinic.md): patients under a pseudonymous code
//! and the follow-up radiographs measured on them, each change written with who made it and when
//! in an audit table in the same transaction. One schema and one set of queries on two back
//! ends ([`db`]): a SQLite file (the default) or a PostgreSQL database (`postgres://...`, for
//! several workstations). The schema is versioned: the migrations run on open, in order, each in
//! its own transaction, and a store of a newer schema than this build's is refused, never read
//! as this one.

pub mod course;
pub mod db;
pub mod files;
pub mod live;
pub mod replan;
mod schema;
pub mod session;
pub mod torso;

use db::{Conn, DbError, DbErrorKind, Tx, Value};
use std::fmt;
use std::path::Path;

pub use db::{BUSY_TIMEOUT_MS, Location};
pub use schema::{MIGRATIONS, SCHEMA_VERSION};

/// What went wrong, and where.
#[derive(Debug)]
pub enum ClinicError {
    /// The store could not be opened or created.
    Open(Location, String),
    /// The store's schema is newer than this build's.
    NewerSchema {
        path: Location,
        found: i64,
        known: i64,
    },
    /// A value that cannot be stored: which field, and why.
    Invalid { field: &'static str, why: String },
    /// A patient code that is already taken.
    Exists(String),
    /// No patient under this code.
    NoPatient(String),
    /// The back end's own error, with what was being done.
    Sql(&'static str, DbError),
}

impl fmt::Display for ClinicError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Open(p, e) => write!(f, "{p}: cannot open the clinic store: {e}"),
            Self::NewerSchema { path, found, known } => write!(
                f,
                "{path}: the clinic store's schema is version {found}, newer than this build's \
                 {known}: open it with a newer scolio (nothing was changed)"
            ),
            Self::Invalid { field, why } => write!(f, "{field}: {why}"),
            Self::Exists(code) => write!(
                f,
                "a patient with the code {code} exists already (nothing was written)"
            ),
            Self::NoPatient(code) => write!(f, "no patient with the code {code}"),
            Self::Sql(what, e) => write!(f, "the clinic store, {what}: {e}"),
        }
    }
}

impl std::error::Error for ClinicError {}

fn sql<E: Into<DbError>>(what: &'static str) -> impl FnOnce(E) -> ClinicError {
    move |e| ClinicError::Sql(what, e.into())
}

/// A patient as the clinic knows them: a pseudonymous code, no name.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Patient {
    /// The clinic's pseudonym (letters, digits, '-' and '_'; 1 to 32 characters).
    pub code: String,
    pub birth_year: i32,
    /// "F", "M" or "X".
    pub sex: String,
    /// The curve's type as the clinic writes it (Lenke or King class, "right thoracic", ...).
    pub curve_type: String,
    /// Risser grade of skeletal maturity, 0 to 5.
    pub risser: u8,
}

impl Patient {
    /// Every field within its bounds; the error names the field.
    pub fn check(&self) -> Result<(), ClinicError> {
        let bad = |field, why: String| Err(ClinicError::Invalid { field, why });
        let code_ok = !self.code.is_empty()
            && self.code.len() <= 32
            && self
                .code
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !code_ok {
            return bad(
                "code",
                format!(
                    "\"{}\" is not a pseudonymous code (1 to 32 letters, digits, '-' or '_'; no names)",
                    self.code
                ),
            );
        }
        if !(1900..=2100).contains(&self.birth_year) {
            return bad("birth year", format!("{} is not a year", self.birth_year));
        }
        if !matches!(self.sex.as_str(), "F" | "M" | "X") {
            return bad("sex", format!("\"{}\" is not F, M or X", self.sex));
        }
        if self.risser > 5 {
            return bad(
                "Risser grade",
                format!("{} is not a grade (0 to 5)", self.risser),
            );
        }
        Ok(())
    }
}

/// A follow-up radiograph's measurement, entered by a clinician.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Radiograph {
    /// The day it was taken, YYYY-MM-DD.
    pub date: String,
    /// The major curve's Cobb angle (deg), as measured on the radiograph.
    pub cobb_deg: f64,
    /// Who measured it.
    pub measurer: String,
}

/// One row of the audit table: who did what, when, to which record.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AuditEntry {
    /// UTC, RFC 3339, as SQLite's clock gave it at the change.
    pub at: String,
    pub user: String,
    /// "insert", "delete", "migrate".
    pub action: String,
    /// The table changed.
    pub entity: String,
    /// The record's key (a patient's code, a migration's version).
    pub key: String,
    pub detail: String,
}

/// The clinic's store on either back end; `user` is who every change of this handle is
/// audited under.
pub struct Store {
    conn: Conn,
    location: Location,
    user: String,
}

/// What a patient's deletion removed with them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Deleted {
    pub radiographs: usize,
    pub sessions: usize,
    pub plans: usize,
    pub files: usize,
}

/// The user a change is audited under where none is given: the OS user.
pub fn os_user() -> String {
    ["USER", "LOGNAME", "USERNAME"]
        .iter()
        .find_map(|v| std::env::var(v).ok().filter(|s| !s.trim().is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

const PATIENT_COLUMNS: &str = "code, birth_year, sex, curve_type, risser";

impl Store {
    /// Open the store at `location` and bring its schema up to this build's. A SQLite file is
    /// created readable and writable by its owner only; a PostgreSQL database must exist (its
    /// tables are created on first open). A store of a newer schema is refused unchanged.
    pub fn open(location: impl Into<Location>, user: &str) -> Result<Self, ClinicError> {
        let location = location.into();
        if user.trim().is_empty() {
            return Err(ClinicError::Invalid {
                field: "user",
                why: "every change is audited under a user: give --user".into(),
            });
        }
        let opened = match &location {
            Location::Sqlite(path) => {
                create_private(&location, path)?;
                Conn::sqlite(path)
            }
            Location::Postgres(url) => Conn::postgres(url),
        };
        let conn = opened.map_err(|e| ClinicError::Open(location.clone(), e.message))?;
        let mut store = Self {
            conn,
            location,
            user: user.trim().to_string(),
        };
        store.migrate()?;
        Ok(store)
    }

    /// Where the store is (a PostgreSQL URL without its password).
    pub fn location(&self) -> &Location {
        &self.location
    }

    /// The schema version of the store: the last migration applied.
    pub fn version(&mut self) -> Result<i64, ClinicError> {
        let mut tx = self
            .conn
            .read()
            .map_err(sql("reading the schema version"))?;
        schema::applied_version(&mut tx).map_err(sql("reading the schema version"))
    }

    fn migrate(&mut self) -> Result<(), ClinicError> {
        // The check and each migration in one write transaction: two processes opening a new
        // store at once do not both apply a migration.
        loop {
            let mut tx = self.conn.write().map_err(sql("starting a migration"))?;
            schema::ensure_migrations_table(&mut tx)
                .map_err(sql("creating the migrations table"))?;
            let found =
                schema::applied_version(&mut tx).map_err(sql("reading the schema version"))?;
            if found > SCHEMA_VERSION {
                return Err(ClinicError::NewerSchema {
                    path: self.location.clone(),
                    found,
                    known: SCHEMA_VERSION,
                });
            }
            let Some(&(version, name, sql_text)) = MIGRATIONS.iter().find(|m| m.0 == found + 1)
            else {
                return Ok(());
            };
            tx.batch(sql_text).map_err(sql("applying a migration"))?;
            tx.exec(
                "INSERT INTO schema_migrations (version, name, applied_at) VALUES ($1, $2, {now})",
                &[version.into(), name.into()],
            )
            .map_err(sql("recording a migration"))?;
            audit(
                &mut tx,
                &self.user,
                "migrate",
                "schema_migrations",
                &version.to_string(),
                name,
            )?;
            tx.commit().map_err(sql("committing a migration"))?;
        }
    }

    /// File a new patient; a code that exists is refused and nothing is written.
    pub fn add_patient(&mut self, p: &Patient) -> Result<(), ClinicError> {
        p.check()?;
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to add a patient"))?;
        let exists = tx
            .row(
                "SELECT id FROM patients WHERE code = $1",
                &[p.code.as_str().into()],
            )
            .map_err(sql("looking the code up"))?;
        if exists.is_some() {
            return Err(ClinicError::Exists(p.code.clone()));
        }
        tx.exec(
            "INSERT INTO patients (code, birth_year, sex, curve_type, risser) VALUES ($1, $2, $3, $4, $5)",
            &[
                p.code.as_str().into(),
                p.birth_year.into(),
                p.sex.as_str().into(),
                p.curve_type.as_str().into(),
                p.risser.into(),
            ],
        )
        .map_err(|e| match e.kind {
            // Filed by another workstation between the look-up and here.
            DbErrorKind::Unique => ClinicError::Exists(p.code.clone()),
            _ => ClinicError::Sql("adding a patient", e),
        })?;
        let detail = format!(
            "born {}, sex {}, curve {}, Risser {}",
            p.birth_year, p.sex, p.curve_type, p.risser
        );
        audit(&mut tx, &self.user, "insert", "patients", &p.code, &detail)?;
        tx.commit().map_err(sql("committing a patient"))
    }

    /// Every patient, by code.
    pub fn patients(&mut self) -> Result<Vec<Patient>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing the patients"))?;
        tx.rows(
            &format!("SELECT {PATIENT_COLUMNS} FROM patients ORDER BY code"),
            &[],
        )
        .map_err(sql("listing the patients"))?
        .iter()
        .map(patient_row)
        .collect()
    }

    /// The patient under `code`.
    pub fn patient(&mut self, code: &str) -> Result<Patient, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("reading a patient"))?;
        patient_in(&mut tx, code)
    }

    /// Record a radiograph's measurement for the patient under `code`.
    pub fn add_radiograph(&mut self, code: &str, r: &Radiograph) -> Result<(), ClinicError> {
        check_date(&r.date)?;
        if !(r.cobb_deg.is_finite() && (0.0..=180.0).contains(&r.cobb_deg)) {
            return Err(ClinicError::Invalid {
                field: "Cobb angle",
                why: format!("{} deg is not a Cobb angle (0 to 180)", r.cobb_deg),
            });
        }
        if r.measurer.trim().is_empty() {
            return Err(ClinicError::Invalid {
                field: "measurer",
                why: "who measured the radiograph is recorded: give --measurer".into(),
            });
        }
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to add a radiograph"))?;
        let id = patient_id(&mut tx, code)?;
        tx.exec(
            "INSERT INTO radiographs (patient_id, taken_on, cobb_deg, measurer) VALUES ($1, $2, $3, $4)",
            &[
                id.into(),
                r.date.as_str().into(),
                r.cobb_deg.into(),
                r.measurer.trim().into(),
            ],
        )
        .map_err(sql("adding a radiograph"))?;
        let detail = format!(
            "{}: Cobb {} deg, measured by {}",
            r.date,
            r.cobb_deg,
            r.measurer.trim()
        );
        audit(&mut tx, &self.user, "insert", "radiographs", code, &detail)?;
        tx.commit().map_err(sql("committing a radiograph"))
    }

    /// The patient's radiographs, oldest first.
    pub fn radiographs(&mut self, code: &str) -> Result<Vec<Radiograph>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing the radiographs"))?;
        let id = patient_id(&mut tx, code)?;
        tx.rows(
            "SELECT taken_on, cobb_deg, measurer FROM radiographs \
             WHERE patient_id = $1 ORDER BY taken_on, id",
            &[id.into()],
        )
        .map_err(sql("listing the radiographs"))?
        .iter()
        .map(|r| -> Result<Radiograph, DbError> {
            Ok(Radiograph {
                date: r.text(0)?,
                cobb_deg: r.real(1)?,
                measurer: r.text(2)?,
            })
        })
        .collect::<Result<_, _>>()
        .map_err(sql("reading a radiograph"))
    }

    /// Remove the patient under `code` and every record of theirs (the radiographs and the
    /// sessions go with them, by the foreign keys' cascade), audited with what was removed. The audit trail keeps the
    /// patient's earlier rows: it records that they were filed and removed, and by whom.
    pub fn delete_patient(&mut self, code: &str) -> Result<Deleted, ClinicError> {
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to delete a patient"))?;
        let id = patient_id(&mut tx, code)?;
        let mut count = |table: &str| {
            tx.row(
                &format!("SELECT COUNT(*) FROM {table} WHERE patient_id = $1"),
                &[id.into()],
            )
            .and_then(|r| r.map_or(Ok(0), |r| r.int(0)))
            .map(|n| n as usize)
            .map_err(sql("counting the patient's records"))
        };
        let deleted = Deleted {
            radiographs: count("radiographs")?,
            sessions: count("sessions")?,
            plans: count("plans")?,
            files: count("patient_files")?,
        };
        tx.exec("DELETE FROM patients WHERE id = $1", &[id.into()])
            .map_err(sql("deleting a patient"))?;
        // Their files' contents, where no other patient has them.
        tx.exec(
            "DELETE FROM files WHERE NOT EXISTS \
             (SELECT 1 FROM patient_files f WHERE f.sha256 = files.sha256)",
            &[],
        )
        .map_err(sql("deleting a patient's files"))?;
        let detail = format!(
            "the patient, {} radiographs, {} sessions, {} plans and {} files",
            deleted.radiographs, deleted.sessions, deleted.plans, deleted.files
        );
        audit(&mut tx, &self.user, "delete", "patients", code, &detail)?;
        tx.commit().map_err(sql("committing a deletion"))?;
        Ok(deleted)
    }

    /// The audit trail, oldest first; of one record's key where given.
    pub fn audit_trail(&mut self, key: Option<&str>) -> Result<Vec<AuditEntry>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("reading the audit trail"))?;
        let select = "SELECT at, \"user\", action, entity, key, detail FROM audit";
        let rows = match key {
            Some(k) => tx.rows(&format!("{select} WHERE key = $1 ORDER BY id"), &[k.into()]),
            None => tx.rows(&format!("{select} ORDER BY id"), &[]),
        };
        rows.map_err(sql("reading the audit trail"))?
            .iter()
            .map(|r| -> Result<AuditEntry, DbError> {
                Ok(AuditEntry {
                    at: r.text(0)?,
                    user: r.text(1)?,
                    action: r.text(2)?,
                    entity: r.text(3)?,
                    key: r.text(4)?,
                    detail: r.text(5)?,
                })
            })
            .collect::<Result<_, _>>()
            .map_err(sql("reading an audit entry"))
    }

    /// The back end's own check of the store: for SQLite, `PRAGMA integrity_check` over the
    /// whole file ("ok", or what is wrong); PostgreSQL checks its pages as it reads them and
    /// has no such statement, so there the check is that every table can be read through
    /// ("ok"). Either way, every row's references are checked to point at a row.
    pub fn integrity_check(&mut self) -> Result<String, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("checking the store"))?;
        let mut verdict = match tx.dialect() {
            db::Dialect::Sqlite => tx
                .row("PRAGMA integrity_check", &[])
                .and_then(|r| r.map_or(Ok("no answer".into()), |r| r.text(0)))
                .map_err(sql("checking the file's integrity"))?,
            db::Dialect::Postgres => "ok".to_string(),
        };
        for table in [
            "patients",
            "radiographs",
            "sessions",
            "session_rings",
            "session_stops",
            "files",
            "patient_files",
            "plans",
            "live_sessions",
            "torso_revisions",
            "audit",
            "schema_migrations",
        ] {
            tx.rows(&format!("SELECT COUNT(*) FROM {table}"), &[])
                .map_err(sql("reading every table"))?;
        }
        // Every reference points at a row, and every session has its three rings (a session is
        // filed whole or not at all).
        for (what, query) in [
            (
                "radiographs of no patient",
                "SELECT COUNT(*) FROM radiographs r \
                 WHERE NOT EXISTS (SELECT 1 FROM patients p WHERE p.id = r.patient_id)",
            ),
            (
                "sessions of no patient",
                "SELECT COUNT(*) FROM sessions s \
                 WHERE NOT EXISTS (SELECT 1 FROM patients p WHERE p.id = s.patient_id)",
            ),
            (
                "sessions without their three rings",
                "SELECT COUNT(*) FROM sessions s \
                 WHERE (SELECT COUNT(*) FROM session_rings g WHERE g.session_id = s.id) <> 3",
            ),
        ] {
            let n = tx
                .row(query, &[])
                .and_then(|r| r.map_or(Ok(0), |r| r.int(0)))
                .map_err(sql("checking the references"))?;
            if n > 0 && verdict == "ok" {
                verdict = format!("{n} {what}");
            }
        }
        Ok(verdict)
    }
}

/// The row id of the patient under `code`, in the caller's transaction.
fn patient_id(tx: &mut Tx, code: &str) -> Result<i64, ClinicError> {
    tx.row("SELECT id FROM patients WHERE code = $1", &[code.into()])
        .and_then(|r| r.map(|r| r.int(0)).transpose())
        .map_err(sql("looking the patient up"))?
        .ok_or_else(|| ClinicError::NoPatient(code.to_string()))
}

fn patient_in(tx: &mut Tx, code: &str) -> Result<Patient, ClinicError> {
    let row = tx
        .row(
            &format!("SELECT {PATIENT_COLUMNS} FROM patients WHERE code = $1"),
            &[code.into()],
        )
        .map_err(sql("reading a patient"))?
        .ok_or_else(|| ClinicError::NoPatient(code.to_string()))?;
    patient_row(&row)
}

fn patient_row(r: &db::Row) -> Result<Patient, ClinicError> {
    let read = || -> Result<Patient, DbError> {
        Ok(Patient {
            code: r.text(0)?,
            birth_year: r.int(1)? as i32,
            sex: r.text(2)?,
            curve_type: r.text(3)?,
            risser: r.int(4)? as u8,
        })
    };
    read().map_err(sql("reading a patient"))
}

/// One audit row, in the caller's transaction: the change and its record commit together.
fn audit(
    tx: &mut Tx,
    user: &str,
    action: &str,
    entity: &str,
    key: &str,
    detail: &str,
) -> Result<(), ClinicError> {
    tx.exec(
        "INSERT INTO audit (at, \"user\", action, entity, key, detail) VALUES ({now}, $1, $2, $3, $4, $5)",
        &[
            user.into(),
            action.into(),
            entity.into(),
            key.into(),
            Value::from(detail),
        ],
    )
    .map(|_| ())
    .map_err(sql("writing the audit trail"))
}

/// A calendar date, YYYY-MM-DD (a day that exists: no 2026-02-30).
fn check_date(d: &str) -> Result<(), ClinicError> {
    let exact = chrono::NaiveDate::parse_from_str(d, "%Y-%m-%d")
        .is_ok_and(|day| day.format("%Y-%m-%d").to_string() == d);
    if exact {
        Ok(())
    } else {
        Err(ClinicError::Invalid {
            field: "date",
            why: format!("\"{d}\" is not a date YYYY-MM-DD"),
        })
    }
}

/// Create the file with mode 0600 before SQLite opens it (SQLite would create it 0644); an
/// existing file is left as it is. The WAL and shared-memory files SQLite makes beside it take
/// the database file's permissions.
fn create_private(location: &Location, path: &Path) -> Result<(), ClinicError> {
    if path.exists() {
        return Ok(());
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| ClinicError::Open(location.clone(), e.to_string()))?;
    }
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    match options.open(path) {
        Ok(_) => Ok(()),
        // Another process created it between the check and here: theirs stands.
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(ClinicError::Open(location.clone(), e.to_string())),
    }
}
