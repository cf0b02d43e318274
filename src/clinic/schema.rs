//! The clinic store's schema as its migrations: each a version, a name and the SQL that takes
//! the schema from the version before to it. A migration once released is never edited; a
//! change is a new one (docs/clinic.md "Migrations"). The SQL is the one both back ends read,
//! with the tokens of [`Dialect::sql`](super::db::Dialect::sql) where they differ.

use super::db::{DbError, Tx};

/// The schema this build writes and reads: the last migration's version.
pub const SCHEMA_VERSION: i64 = 6;

/// (version, name, SQL), in order from 1.
pub const MIGRATIONS: &[(i64, &str, &str)] = &[
    (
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
    ),
    (
        2,
        "rig sessions: each ring at the hold, the torso identified, the emergency stops",
        "CREATE TABLE sessions (
        id {id},
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        telemetry_sha256 TEXT NOT NULL UNIQUE,
        plan_session INTEGER CHECK (plan_session >= 1),
        started_unix_ms BIGINT NOT NULL,
        ended_unix_ms BIGINT,
        interrupted INTEGER NOT NULL CHECK (interrupted IN (0, 1)),
        duration_s {real} NOT NULL,
        messages BIGINT NOT NULL,
        cut_rows INTEGER NOT NULL,
        log_dir TEXT NOT NULL,
        log_bytes BIGINT NOT NULL,
        recording TEXT,
        peak_pad_n {real} NOT NULL,
        peak_pad INTEGER NOT NULL,
        peak_actuator_n {real} NOT NULL,
        peak_actuator INTEGER NOT NULL,
        hold_t_s {real},
        cobb_planned_deg {real},
        cobb_achieved_deg {real},
        fk_failures BIGINT NOT NULL,
        imported_at TEXT NOT NULL
    );
    CREATE INDEX sessions_by_patient ON sessions (patient_id, started_unix_ms);
    CREATE TABLE session_rings (
        session_id BIGINT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
        ring TEXT NOT NULL CHECK (ring IN ('T11', 'T7', 'T4')),
        planned TEXT,
        achieved TEXT,
        stiffness TEXT NOT NULL,
        damping TEXT NOT NULL,
        excitation TEXT NOT NULL,
        withheld TEXT NOT NULL,
        PRIMARY KEY (session_id, ring)
    );
    CREATE TABLE session_stops (
        session_id BIGINT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
        t_s {real} NOT NULL,
        stopped_by TEXT NOT NULL CHECK (stopped_by IN ('host', 'rig')),
        reason INTEGER
    );
    CREATE INDEX session_stops_by_session ON session_stops (session_id);",
    ),
    (
        3,
        "files by content (scans, landmarks, machine files, plans, reports) and the plans",
        "CREATE TABLE files (
        sha256 TEXT PRIMARY KEY,
        bytes BIGINT NOT NULL,
        content {blob} NOT NULL
    );
    CREATE TABLE patient_files (
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        sha256 TEXT NOT NULL REFERENCES files (sha256),
        kind TEXT NOT NULL CHECK (kind IN ('scan', 'landmarks', 'machine', 'plan', 'report')),
        name TEXT NOT NULL,
        frame TEXT,
        filed_at TEXT NOT NULL,
        PRIMARY KEY (patient_id, sha256, kind)
    );
    CREATE TABLE plans (
        id {id},
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        name TEXT NOT NULL,
        plan_sha256 TEXT NOT NULL REFERENCES files (sha256),
        report_sha256 TEXT NOT NULL REFERENCES files (sha256),
        machine_sha256 TEXT NOT NULL REFERENCES files (sha256),
        landmarks_sha256 TEXT NOT NULL,
        scan_sha256 TEXT,
        feasible INTEGER NOT NULL CHECK (feasible IN (0, 1)),
        cobb_before_deg {real} NOT NULL,
        cobb_after_deg {real} NOT NULL,
        checked_at TEXT NOT NULL,
        attached_at TEXT NOT NULL,
        UNIQUE (patient_id, report_sha256)
    );
    ALTER TABLE sessions ADD COLUMN plan_id BIGINT REFERENCES plans (id) ON DELETE SET NULL;",
    ),
    (
        4,
        "live sessions: filed running at their start, completed or interrupted",
        "CREATE TABLE live_sessions (
        id {id},
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        log_dir TEXT NOT NULL UNIQUE,
        machine TEXT,
        plan_id BIGINT REFERENCES plans (id) ON DELETE SET NULL,
        plan_session INTEGER CHECK (plan_session >= 1),
        started_at TEXT NOT NULL,
        host TEXT NOT NULL,
        pid BIGINT NOT NULL,
        heartbeat_unix_ms BIGINT NOT NULL,
        state TEXT NOT NULL CHECK (state IN ('running', 'completed', 'interrupted')),
        ended_at TEXT,
        session_id BIGINT REFERENCES sessions (id) ON DELETE SET NULL,
        note TEXT
    );
    CREATE INDEX live_sessions_by_state ON live_sessions (state);
    CREATE INDEX live_sessions_by_patient ON live_sessions (patient_id, id);",
    ),
    (
        5,
        "torso revisions: the patient's torso learnt from their sessions",
        "CREATE TABLE torso_revisions (
        id {id},
        patient_id BIGINT NOT NULL REFERENCES patients (id) ON DELETE CASCADE,
        revision INTEGER NOT NULL CHECK (revision >= 1),
        session_id BIGINT REFERENCES sessions (id) ON DELETE SET NULL,
        sessions_used INTEGER NOT NULL CHECK (sessions_used >= 1),
        machine TEXT NOT NULL,
        log_scales TEXT NOT NULL,
        covariance TEXT NOT NULL,
        settings TEXT NOT NULL,
        note TEXT NOT NULL,
        cobb_predicted_deg {real},
        created_at TEXT NOT NULL,
        UNIQUE (patient_id, revision)
    );",
    ),
    (
        6,
        "plan versions: a plan revised on the learnt torso, linked to the plan it revises",
        "ALTER TABLE plans ADD COLUMN revises BIGINT REFERENCES plans (id) ON DELETE SET NULL;
    ALTER TABLE plans ADD COLUMN first_session INTEGER NOT NULL DEFAULT 1 CHECK (first_session >= 1);
    ALTER TABLE plans ADD COLUMN torso_revision INTEGER;
    ALTER TABLE plans ADD COLUMN reason TEXT;",
    ),
];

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
