//! The clinic store's schema as its migrations: each a version, a name and the SQL that takes
//! the schema from the version before to it. A migration once released is never edited; a
//! change is a new one (docs/clinic.md "Migrations"). The SQL is the one both back ends read,
//! with the tokens of [`Dialect::sql`](super::db::Dialect::sql) where they differ.

use super::db::{DbError, Tx};

/// The schema this build writes and reads: the last migration's version.
pub const SCHEMA_VERSION: i64 = 1;

/// (version, name, SQL), in order from 1.
pub const MIGRATIONS: &[(i64, &str, &str)] = &[(
    1,
    "patients, radiographs and the audit trail",
    "CREATE TABLE patients (
        id {id},
        code TEXT NOT NULL UNIQUE,
        birth_year INTEGER NOT NULL CHECK (birth_year BETWEEN 1900 AND 2100),
        sex TEXT NOT NULL CHECK (sex IN ('F', 'M', 'X')),
        curve_type TEXT NOT NULL,
        risser INTEGER NOT NULL CHECK (risser BETWEEN 0 AND 5)
    );
    CREATE TABLE radiographs (
        id {id},
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        taken_on TEXT NOT NULL,
        cobb_deg {real} NOT NULL CHECK (cobb_deg BETWEEN 0 AND 180),
        measurer TEXT NOT NULL
    );
    CREATE INDEX radiographs_by_patient ON radiographs (patient_id, taken_on);
    CREATE TABLE audit (
        id {id},
        at TEXT NOT NULL,
        \"user\" TEXT NOT NULL,
        action TEXT NOT NULL,
        entity TEXT NOT NULL,
        key TEXT NOT NULL,
        detail TEXT NOT NULL
    );
    CREATE INDEX audit_by_key ON audit (key);",
)];

pub(super) fn ensure_migrations_table(tx: &mut Tx) -> Result<(), DbError> {
    tx.batch(
        "CREATE TABLE IF NOT EXISTS schema_migrations (
            version INTEGER PRIMARY KEY,
            name TEXT NOT NULL,
            applied_at TEXT NOT NULL
        );",
    )
}

/// The last migration applied (0 for a new store); the migrations table must exist.
pub(super) fn applied_version(tx: &mut Tx) -> Result<i64, DbError> {
    tx.row(
        "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
        &[],
    )?
    .map_or(Ok(0), |r| r.int(0))
}
