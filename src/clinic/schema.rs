//! The clinic store's schema as its migrations: each a version, a name and the SQL that takes
//! the schema from the version before to it. A migration once released is never edited; a
//! change is a new one (docs/clinic.md "Migrations").

use rusqlite::Connection;

/// The schema this build writes and reads: the last migration's version.
pub const SCHEMA_VERSION: i64 = 1;

/// (version, name, SQL), in order from 1.
pub const MIGRATIONS: &[(i64, &str, &str)] = &[(
    1,
    "patients, radiographs and the audit trail",
    "CREATE TABLE patients (
        id INTEGER PRIMARY KEY,
        code TEXT NOT NULL UNIQUE,
        birth_year INTEGER NOT NULL CHECK (birth_year BETWEEN 1900 AND 2100),
        sex TEXT NOT NULL CHECK (sex IN ('F', 'M', 'X')),
        curve_type TEXT NOT NULL,
        risser INTEGER NOT NULL CHECK (risser BETWEEN 0 AND 5)
    );
    CREATE TABLE radiographs (
        id INTEGER PRIMARY KEY,
        patient_id INTEGER NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        taken_on TEXT NOT NULL,
        cobb_deg REAL NOT NULL CHECK (cobb_deg BETWEEN 0 AND 180),
        measurer TEXT NOT NULL
    );
    CREATE INDEX radiographs_by_patient ON radiographs (patient_id, taken_on);
    CREATE TABLE audit (
        id INTEGER PRIMARY KEY,
        at TEXT NOT NULL,
        user TEXT NOT NULL,
        action TEXT NOT NULL,
        entity TEXT NOT NULL,
        key TEXT NOT NULL,
        detail TEXT NOT NULL
    );
    CREATE INDEX audit_by_key ON audit (key);",
)];

pub(super) fn ensure_migrations_table(conn: &Connection) -> rusqlite::Result<()> {
    conn.execute_batch(
        "CREATE TABLE IF NOT EXISTS schema_migrations (
            version INTEGER PRIMARY KEY,
            name TEXT NOT NULL,
            applied_at TEXT NOT NULL
        );",
    )
}

/// The last migration applied (0 for a new file).
pub(super) fn applied_version(conn: &Connection) -> rusqlite::Result<i64> {
    let has_table: bool = conn.query_row(
        "SELECT EXISTS (SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations')",
        [],
        |r| r.get(0),
    )?;
    if !has_table {
        return Ok(0);
    }
    conn.query_row(
        "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
        [],
        |r| r.get(0),
    )
}
