//! The clinic's records (feature `clinic`; docs/clinic.md): patients under a pseudonymous code
//! and the follow-up radiographs measured on them, in one SQLite file, each change written with
//! who made it and when in an audit table in the same transaction. The schema is versioned: the
//! migrations below run on open, in order, each in its own transaction, and a file of a newer
//! schema than this build's is refused, never read as this one.

mod schema;

use rusqlite::{Connection, OptionalExtension, TransactionBehavior, params};
use std::fmt;
use std::path::{Path, PathBuf};

pub use schema::{MIGRATIONS, SCHEMA_VERSION};

/// How long a writer waits for another one (the studio and the CLI side by side) before it
/// gives up with "database is locked" (ms).
pub const BUSY_TIMEOUT_MS: u32 = 10_000;

/// What went wrong, and where.
#[derive(Debug)]
pub enum ClinicError {
    /// The database file could not be opened or created.
    Open(PathBuf, String),
    /// The file's schema is newer than this build's.
    NewerSchema {
        path: PathBuf,
        found: i64,
        known: i64,
    },
    /// A value that cannot be stored: which field, and why.
    Invalid { field: &'static str, why: String },
    /// A patient code that is already taken.
    Exists(String),
    /// No patient under this code.
    NoPatient(String),
    /// SQLite's own error, with what was being done.
    Sql(&'static str, rusqlite::Error),
}

impl fmt::Display for ClinicError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Open(p, e) => write!(f, "{}: cannot open the clinic store: {e}", p.display()),
            Self::NewerSchema { path, found, known } => write!(
                f,
                "{}: the clinic store's schema is version {found}, newer than this build's {known}: \
                 open it with a newer scolio (nothing was changed)",
                path.display()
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

fn sql(what: &'static str) -> impl FnOnce(rusqlite::Error) -> ClinicError {
    move |e| ClinicError::Sql(what, e)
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

/// The clinic's store: one SQLite file, opened with WAL, foreign keys on and a busy timeout;
/// `user` is who every change of this handle is audited under.
pub struct Store {
    conn: Connection,
    path: PathBuf,
    user: String,
}

/// The user a change is audited under where none is given: the OS user.
pub fn os_user() -> String {
    ["USER", "LOGNAME", "USERNAME"]
        .iter()
        .find_map(|v| std::env::var(v).ok().filter(|s| !s.trim().is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

impl Store {
    /// Open (creating it, readable and writable by its owner only) the store at `path` and bring
    /// its schema up to this build's. A store of a newer schema is refused unchanged.
    pub fn open(path: &Path, user: &str) -> Result<Self, ClinicError> {
        if user.trim().is_empty() {
            return Err(ClinicError::Invalid {
                field: "user",
                why: "every change is audited under a user: give --user".into(),
            });
        }
        create_private(path)?;
        let conn = Connection::open(path)
            .map_err(|e| ClinicError::Open(path.to_path_buf(), e.to_string()))?;
        conn.busy_timeout(std::time::Duration::from_millis(BUSY_TIMEOUT_MS.into()))
            .map_err(sql("setting the busy timeout"))?;
        // WAL: readers beside a writer, and a commit survives a kill of the process. FULL: and
        // a power loss.
        let mode: String = conn
            .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
            .map_err(sql("switching to WAL"))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(ClinicError::Open(
                path.to_path_buf(),
                format!("the journal stays {mode}, not WAL (a file system without shared memory?)"),
            ));
        }
        conn.execute_batch("PRAGMA synchronous = FULL; PRAGMA foreign_keys = ON;")
            .map_err(sql("setting the pragmas"))?;
        let mut store = Self {
            conn,
            path: path.to_path_buf(),
            user: user.trim().to_string(),
        };
        store.migrate()?;
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The schema version of the file: the last migration applied.
    pub fn version(&self) -> Result<i64, ClinicError> {
        schema::applied_version(&self.conn).map_err(sql("reading the schema version"))
    }

    fn migrate(&mut self) -> Result<(), ClinicError> {
        // The check and the migrations in one immediate transaction each: two processes opening
        // a new file at once do not both apply a migration.
        loop {
            let tx = self
                .conn
                .transaction_with_behavior(TransactionBehavior::Immediate)
                .map_err(sql("starting a migration"))?;
            schema::ensure_migrations_table(&tx).map_err(sql("creating the migrations table"))?;
            let found = schema::applied_version(&tx).map_err(sql("reading the schema version"))?;
            if found > SCHEMA_VERSION {
                return Err(ClinicError::NewerSchema {
                    path: self.path.clone(),
                    found,
                    known: SCHEMA_VERSION,
                });
            }
            let Some(&(version, name, sql_text)) = MIGRATIONS.iter().find(|m| m.0 == found + 1)
            else {
                return Ok(());
            };
            tx.execute_batch(sql_text)
                .map_err(sql("applying a migration"))?;
            tx.execute(
                "INSERT INTO schema_migrations (version, name, applied_at) VALUES (?1, ?2, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))",
                params![version, name],
            )
            .map_err(sql("recording a migration"))?;
            audit(
                &tx,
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
        let tx = write(&mut self.conn, "starting to add a patient")?;
        let exists: Option<i64> = tx
            .query_row(
                "SELECT id FROM patients WHERE code = ?1",
                params![p.code],
                |r| r.get(0),
            )
            .optional()
            .map_err(sql("looking the code up"))?;
        if exists.is_some() {
            return Err(ClinicError::Exists(p.code.clone()));
        }
        tx.execute(
            "INSERT INTO patients (code, birth_year, sex, curve_type, risser) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![p.code, p.birth_year, p.sex, p.curve_type, p.risser],
        )
        .map_err(sql("adding a patient"))?;
        let detail = format!(
            "born {}, sex {}, curve {}, Risser {}",
            p.birth_year, p.sex, p.curve_type, p.risser
        );
        audit(&tx, &self.user, "insert", "patients", &p.code, &detail)?;
        tx.commit().map_err(sql("committing a patient"))
    }

    /// Every patient, by code.
    pub fn patients(&self) -> Result<Vec<Patient>, ClinicError> {
        let mut st = self
            .conn
            .prepare("SELECT code, birth_year, sex, curve_type, risser FROM patients ORDER BY code")
            .map_err(sql("listing the patients"))?;
        let rows = st
            .query_map([], patient_row)
            .map_err(sql("listing the patients"))?;
        rows.collect::<Result<_, _>>()
            .map_err(sql("reading a patient"))
    }

    /// The patient under `code`.
    pub fn patient(&self, code: &str) -> Result<Patient, ClinicError> {
        self.conn
            .query_row(
                "SELECT code, birth_year, sex, curve_type, risser FROM patients WHERE code = ?1",
                params![code],
                patient_row,
            )
            .optional()
            .map_err(sql("reading a patient"))?
            .ok_or_else(|| ClinicError::NoPatient(code.to_string()))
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
        let tx = write(&mut self.conn, "starting to add a radiograph")?;
        let id = patient_id(&tx, code)?;
        tx.execute(
            "INSERT INTO radiographs (patient_id, taken_on, cobb_deg, measurer) VALUES (?1, ?2, ?3, ?4)",
            params![id, r.date, r.cobb_deg, r.measurer.trim()],
        )
        .map_err(sql("adding a radiograph"))?;
        let detail = format!(
            "{}: Cobb {} deg, measured by {}",
            r.date,
            r.cobb_deg,
            r.measurer.trim()
        );
        audit(&tx, &self.user, "insert", "radiographs", code, &detail)?;
        tx.commit().map_err(sql("committing a radiograph"))
    }

    /// The patient's radiographs, oldest first.
    pub fn radiographs(&self, code: &str) -> Result<Vec<Radiograph>, ClinicError> {
        self.patient(code)?;
        let mut st = self
            .conn
            .prepare(
                "SELECT r.taken_on, r.cobb_deg, r.measurer FROM radiographs r \
                 JOIN patients p ON p.id = r.patient_id WHERE p.code = ?1 ORDER BY r.taken_on, r.id",
            )
            .map_err(sql("listing the radiographs"))?;
        let rows = st
            .query_map(params![code], |r| {
                Ok(Radiograph {
                    date: r.get(0)?,
                    cobb_deg: r.get(1)?,
                    measurer: r.get(2)?,
                })
            })
            .map_err(sql("listing the radiographs"))?;
        rows.collect::<Result<_, _>>()
            .map_err(sql("reading a radiograph"))
    }

    /// Remove the patient under `code` and every record of theirs (the radiographs go with them,
    /// by the foreign key's cascade), audited with what was removed. The audit trail keeps the
    /// patient's earlier rows: it records that they were filed and removed, and by whom.
    pub fn delete_patient(&mut self, code: &str) -> Result<usize, ClinicError> {
        let tx = write(&mut self.conn, "starting to delete a patient")?;
        let id = patient_id(&tx, code)?;
        let radiographs: i64 = tx
            .query_row(
                "SELECT COUNT(*) FROM radiographs WHERE patient_id = ?1",
                params![id],
                |row| row.get(0),
            )
            .map_err(sql("counting the radiographs"))?;
        tx.execute("DELETE FROM patients WHERE id = ?1", params![id])
            .map_err(sql("deleting a patient"))?;
        let detail = format!("the patient and {radiographs} radiographs");
        audit(&tx, &self.user, "delete", "patients", code, &detail)?;
        tx.commit().map_err(sql("committing a deletion"))?;
        Ok(radiographs as usize)
    }

    /// The audit trail, oldest first; of one record's key where given.
    pub fn audit_trail(&self, key: Option<&str>) -> Result<Vec<AuditEntry>, ClinicError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT at, user, action, entity, key, detail FROM audit \
                 WHERE ?1 IS NULL OR key = ?1 ORDER BY id",
            )
            .map_err(sql("reading the audit trail"))?;
        let rows = st
            .query_map(params![key], |r| {
                Ok(AuditEntry {
                    at: r.get(0)?,
                    user: r.get(1)?,
                    action: r.get(2)?,
                    entity: r.get(3)?,
                    key: r.get(4)?,
                    detail: r.get(5)?,
                })
            })
            .map_err(sql("reading the audit trail"))?;
        rows.collect::<Result<_, _>>()
            .map_err(sql("reading an audit entry"))
    }

    /// SQLite's own check of the whole file: "ok", or what is wrong.
    pub fn integrity_check(&self) -> Result<String, ClinicError> {
        self.conn
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))
            .map_err(sql("checking the file's integrity"))
    }
}

/// A write: an immediate transaction (the write lock taken at its start, waiting up to the busy
/// timeout for another writer).
fn write<'c>(
    conn: &'c mut Connection,
    what: &'static str,
) -> Result<rusqlite::Transaction<'c>, ClinicError> {
    conn.transaction_with_behavior(TransactionBehavior::Immediate)
        .map_err(sql(what))
}

/// The row id of the patient under `code`, in the caller's transaction.
fn patient_id(tx: &rusqlite::Transaction, code: &str) -> Result<i64, ClinicError> {
    tx.query_row(
        "SELECT id FROM patients WHERE code = ?1",
        params![code],
        |row| row.get(0),
    )
    .optional()
    .map_err(sql("looking the patient up"))?
    .ok_or_else(|| ClinicError::NoPatient(code.to_string()))
}

fn patient_row(r: &rusqlite::Row) -> rusqlite::Result<Patient> {
    Ok(Patient {
        code: r.get(0)?,
        birth_year: r.get(1)?,
        sex: r.get(2)?,
        curve_type: r.get(3)?,
        risser: r.get(4)?,
    })
}

/// One audit row, in the caller's transaction: the change and its record commit together.
fn audit(
    tx: &rusqlite::Transaction,
    user: &str,
    action: &str,
    entity: &str,
    key: &str,
    detail: &str,
) -> Result<(), ClinicError> {
    tx.execute(
        "INSERT INTO audit (at, user, action, entity, key, detail) VALUES (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), ?1, ?2, ?3, ?4, ?5)",
        params![user, action, entity, key, detail],
    )
    .map(|_| ())
    .map_err(sql("writing the audit trail"))
}

/// A calendar date, YYYY-MM-DD.
fn check_date(d: &str) -> Result<(), ClinicError> {
    let parts: Vec<&str> = d.split('-').collect();
    let num = |s: &str, n: usize| s.len() == n && s.chars().all(|c| c.is_ascii_digit());
    let ok = parts.len() == 3
        && num(parts[0], 4)
        && num(parts[1], 2)
        && num(parts[2], 2)
        && (1..=12).contains(&parts[1].parse::<u32>().unwrap_or(0))
        && (1..=31).contains(&parts[2].parse::<u32>().unwrap_or(0));
    if ok {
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
fn create_private(path: &Path) -> Result<(), ClinicError> {
    if path.exists() {
        return Ok(());
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| ClinicError::Open(path.to_path_buf(), e.to_string()))?;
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
        Err(e) => Err(ClinicError::Open(path.to_path_buf(), e.to_string())),
    }
}
