//! Live sessions in the store (docs/clinic.md "Live sessions"): a session with the rig is filed
//! at its start, as a row marked running with where its log goes, who runs it (host and process)
//! and a heartbeat; at its end the log is read and filed as a session ([`Store::import_session`]'s
//! rows) and the row marked completed. A studio or recorder that dies leaves the row running;
//! [`Store::recover_live_sessions`] finds it (its process gone, or its heartbeat stale), files
//! what its log holds (cut where the crash cut it) and marks it interrupted, with a note saying
//! so and where the log is. Nothing here is lost: the log on disk is the session.

use super::session::{check_plan, file_summary, summarize};
use super::{ClinicError, Store, audit, patient_id, sql};
use crate::rig::envelope::RigMachine;
use crate::rig::session_log::unix_ms_now;
use std::path::{Path, PathBuf};

/// A running row whose heartbeat is older than this (ms) is taken for dead by recovery even
/// where its process cannot be checked (another workstation): twelve heartbeats missed.
pub const STALE_AFTER_MS: i64 = 60_000;
/// How often a live session's owner beats (ms).
pub const HEARTBEAT_MS: i64 = 5_000;

/// Where a live session stands in the store.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LiveState {
    /// Filed at its start; its owner beats.
    Running,
    /// Ended by its owner and filed.
    Completed,
    /// Its owner stopped without ending it (a crash, a kill, a power loss): found by recovery.
    Interrupted,
}

impl LiveState {
    /// As the store and the CLI write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Completed => "completed",
            Self::Interrupted => "interrupted",
        }
    }

    fn parse(s: &str) -> Result<Self, super::DbError> {
        match s {
            "running" => Ok(Self::Running),
            "completed" => Ok(Self::Completed),
            "interrupted" => Ok(Self::Interrupted),
            other => Err(super::DbError::other(format!(
                "a live session's state \"{other}\""
            ))),
        }
    }
}

/// A live session's row.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LiveSessionRow {
    /// The store's number of the live session (not of the session it files).
    pub id: i64,
    pub patient: String,
    /// The session log's folder (absolute).
    pub log_dir: String,
    /// The machine file it ran on; `None`: the shipped machine.
    pub machine: Option<String>,
    pub plan_id: Option<i64>,
    pub plan_session: Option<i64>,
    /// UTC, RFC 3339, when it was filed.
    pub started_at: String,
    /// Who runs it: the host name and process id.
    pub host: String,
    pub pid: i64,
    /// The owner's last heartbeat (ms since the Unix epoch).
    pub heartbeat_unix_ms: i64,
    pub state: LiveState,
    /// UTC, RFC 3339, when it was completed or found interrupted.
    pub ended_at: Option<String>,
    /// The session filed from its log, where one was.
    pub session_id: Option<i64>,
    /// What happened, where it is not plain: why nothing was filed, that recovery filed it.
    pub note: Option<String>,
}

const LIVE_COLUMNS: &str = "l.id, p.code, l.log_dir, l.machine, l.plan_id, l.plan_session, \
     l.started_at, l.host, l.pid, l.heartbeat_unix_ms, l.state, l.ended_at, l.session_id, l.note";

fn live_row(r: &super::db::Row) -> Result<LiveSessionRow, super::DbError> {
    Ok(LiveSessionRow {
        id: r.int(0)?,
        patient: r.text(1)?,
        log_dir: r.text(2)?,
        machine: r.opt_text(3)?,
        plan_id: r.opt_int(4)?,
        plan_session: r.opt_int(5)?,
        started_at: r.text(6)?,
        host: r.text(7)?,
        pid: r.int(8)?,
        heartbeat_unix_ms: r.int(9)?,
        state: LiveState::parse(&r.text(10)?)?,
        ended_at: r.opt_text(11)?,
        session_id: r.opt_int(12)?,
        note: r.opt_text(13)?,
    })
}

/// This machine's name, as recovery compares it with a row's host.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Whether the process `pid` of this host is gone, where that can be told (Linux's /proc);
/// `None` where it cannot.
fn process_gone(pid: i64) -> Option<bool> {
    let proc = Path::new("/proc");
    proc.join("self")
        .exists()
        .then(|| !proc.join(pid.to_string()).exists())
}

/// The live session's state and the session filed from it, read in the caller's transaction.
fn live_state(tx: &mut super::db::Tx, id: i64) -> Result<(LiveState, Option<i64>), ClinicError> {
    let row = tx
        .row(
            "SELECT state, session_id FROM live_sessions WHERE id = $1",
            &[id.into()],
        )
        .map_err(sql("reading a live session"))?
        .ok_or_else(|| ClinicError::Invalid {
            field: "live session",
            why: format!("no live session {id}"),
        })?;
    let read =
        || -> Result<_, super::DbError> { Ok((LiveState::parse(&row.text(0)?)?, row.opt_int(1)?)) };
    read().map_err(sql("reading a live session"))
}

/// What a finished log gives the store: a summary to file, or why there is none.
enum Filing {
    Summary(Box<super::session::SessionSummary>),
    Nothing(String),
}

/// The log in `dir` read on its machine (its file, or the shipped machine), its torso its
/// plan's (`Store::plan_machine`).
fn read_log(store: &mut Store, dir: &Path, machine: Option<&str>, plan: Option<i64>) -> Filing {
    let machine = match machine {
        Some(path) => match RigMachine::load(Path::new(path)) {
            Ok(m) => m,
            Err(e) => return Filing::Nothing(format!("its machine file: {e}")),
        },
        None => RigMachine::shipped(),
    };
    let machine = match store.plan_machine(machine, plan) {
        Ok(m) => m,
        Err(e) => return Filing::Nothing(format!("its plan's torso: {e}")),
    };
    const NONE_ARRIVED: &str = "no telemetry arrived from the rig: nothing to file";
    match summarize(dir, machine) {
        Ok(s) if s.messages == 0 => Filing::Nothing(NONE_ARRIVED.into()),
        Ok(s) => Filing::Summary(Box::new(s)),
        // A log with its header and no whole row: the session never heard from the rig.
        Err(_) if header_only(&dir.join("telemetry.csv")) => Filing::Nothing(NONE_ARRIVED.into()),
        Err(e) => Filing::Nothing(format!("its log could not be read: {e}")),
    }
}

/// Whether the CSV file holds at most its header line (and a row cut before its end).
fn header_only(path: &Path) -> bool {
    use std::io::Read;
    let Ok(file) = std::fs::File::open(path) else {
        return false;
    };
    let mut newlines = 0;
    for byte in std::io::BufReader::new(file).bytes() {
        match byte {
            Ok(b'\n') => newlines += 1,
            Ok(_) => {}
            Err(_) => return false,
        }
        if newlines > 1 {
            return false;
        }
    }
    newlines == 1
}

impl Store {
    /// File a live session at its start: a row marked running, for the patient under `code`,
    /// with its log folder `log_dir` (made absolute; it need not hold anything yet), the machine
    /// file it runs on (`None`: the shipped one), the plan and plan session it delivers where
    /// known, and this process as its owner. Returns the row's number.
    pub fn begin_live_session(
        &mut self,
        code: &str,
        log_dir: &Path,
        machine: Option<&Path>,
        plan: Option<i64>,
        plan_session: Option<i64>,
    ) -> Result<i64, ClinicError> {
        if plan_session.is_some_and(|n| n < 1) {
            return Err(ClinicError::Invalid {
                field: "session",
                why: "a plan's sessions count from 1".into(),
            });
        }
        let absolute = |p: &Path| -> Result<PathBuf, ClinicError> {
            std::path::absolute(p).map_err(|e| ClinicError::Invalid {
                field: "live session",
                why: format!("{}: {e}", p.display()),
            })
        };
        let dir = absolute(log_dir)?;
        let machine = machine.map(absolute).transpose()?;
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to file a live session"))?;
        let patient = patient_id(&mut tx, code)?;
        check_plan(&mut tx, code, patient, plan)?;
        let taken = tx
            .row(
                "SELECT id FROM live_sessions WHERE log_dir = $1",
                &[dir.display().to_string().into()],
            )
            .map_err(sql("looking the live session up"))?;
        if taken.is_some() {
            return Err(ClinicError::Invalid {
                field: "live session",
                why: format!(
                    "{}: a live session with this log folder is filed already (nothing was written)",
                    dir.display()
                ),
            });
        }
        let id = tx
            .row(
                "INSERT INTO live_sessions (patient_id, log_dir, machine, plan_id, plan_session, \
                 started_at, host, pid, heartbeat_unix_ms, state) VALUES \
                 ($1, $2, $3, $4, $5, {now}, $6, $7, $8, 'running') RETURNING id",
                &[
                    patient.into(),
                    dir.display().to_string().into(),
                    machine.map(|m| m.display().to_string()).into(),
                    plan.into(),
                    plan_session.into(),
                    host_name().into(),
                    i64::from(std::process::id()).into(),
                    unix_ms_now().into(),
                ],
            )
            .map_err(sql("filing a live session"))?
            .ok_or_else(|| {
                ClinicError::Sql(
                    "filing a live session",
                    super::DbError::other("no id".into()),
                )
            })?
            .int(0)
            .map_err(sql("filing a live session"))?;
        let detail = format!("live session {id} running, its log at {}", dir.display());
        audit(
            &mut tx,
            &self.user,
            "insert",
            "live_sessions",
            code,
            &detail,
        )?;
        tx.commit().map_err(sql("committing a live session"))?;
        Ok(id)
    }

    /// The owner of the running live session `id` is alive (every [`HEARTBEAT_MS`]). A row no
    /// longer running (recovery took it for dead) is said, so its owner can complete it anew.
    pub fn live_heartbeat(&mut self, id: i64) -> Result<LiveState, ClinicError> {
        let mut tx = self
            .conn
            .write()
            .map_err(sql("a live session's heartbeat"))?;
        let (state, _) = live_state(&mut tx, id)?;
        if state == LiveState::Running {
            tx.exec(
                "UPDATE live_sessions SET heartbeat_unix_ms = $1 WHERE id = $2",
                &[unix_ms_now().into(), id.into()],
            )
            .map_err(sql("a live session's heartbeat"))?;
            tx.commit().map_err(sql("a live session's heartbeat"))?;
        }
        Ok(state)
    }

    /// The live session `id` ended (its log closed): its log read whole (outside any
    /// transaction) and filed as a session with the row marked completed, in one transaction.
    /// `plan_session`, where given, is the plan session it delivered (known only at its end).
    /// A log with nothing to file (no telemetry arrived) completes the row with a note saying
    /// so. A row recovery had taken for dead is completed all the same: the prefix it filed is
    /// replaced by the whole session.
    pub fn complete_live_session(
        &mut self,
        id: i64,
        plan_session: Option<i64>,
    ) -> Result<LiveSessionRow, ClinicError> {
        let row = self.live_session(id)?;
        if row.state == LiveState::Completed {
            return Err(ClinicError::Invalid {
                field: "live session",
                why: format!("live session {id} is completed already"),
            });
        }
        let filing = read_log(
            self,
            Path::new(&row.log_dir),
            row.machine.as_deref(),
            row.plan_id,
        );
        let plan_session = plan_session.or(row.plan_session);
        self.settle(&row, filing, LiveState::Completed, None, plan_session)?;
        self.live_session(id)
    }

    /// Find the live sessions whose owner stopped without ending them and settle each: a row
    /// running whose process is gone (same host) or whose heartbeat is older than `stale_ms`
    /// (any host). What its log holds is filed (interrupted where the log was cut) and the row
    /// marked interrupted, with a note saying so and where the log is; a log that cannot be read
    /// files nothing and the note says why. Returns the rows settled.
    pub fn recover_live_sessions(
        &mut self,
        stale_ms: i64,
    ) -> Result<Vec<LiveSessionRow>, ClinicError> {
        let here = host_name();
        let now = unix_ms_now();
        let running: Vec<LiveSessionRow> = {
            let mut tx = self.conn.read().map_err(sql("listing live sessions"))?;
            tx.rows(
                &format!(
                    "SELECT {LIVE_COLUMNS} FROM live_sessions l JOIN patients p ON p.id = l.patient_id \
                     WHERE l.state = 'running' ORDER BY l.id"
                ),
                &[],
            )
            .map_err(sql("listing live sessions"))?
            .iter()
            .map(live_row)
            .collect::<Result<_, _>>()
            .map_err(sql("reading a live session"))?
        };
        let mut settled = Vec::new();
        for row in running {
            let silent_ms = now - row.heartbeat_unix_ms;
            let why = if row.host == here && process_gone(row.pid) == Some(true) {
                format!("its process ({} on {}) is gone", row.pid, row.host)
            } else if silent_ms > stale_ms {
                format!(
                    "its owner ({} on {}) has not been heard from for {} s",
                    row.pid,
                    row.host,
                    silent_ms / 1000
                )
            } else {
                continue;
            };
            let filing = read_log(
                self,
                Path::new(&row.log_dir),
                row.machine.as_deref(),
                row.plan_id,
            );
            let note = format!(
                "interrupted: its studio or recorder stopped without ending it ({why}); its log \
                 is on disk at {}",
                row.log_dir
            );
            if self.settle(
                &row,
                filing,
                LiveState::Interrupted,
                Some(note),
                row.plan_session,
            )? {
                settled.push(self.live_session(row.id)?);
            }
        }
        Ok(settled)
    }

    /// File what `filing` holds for `row` and set the row's state, in one transaction; the row
    /// re-read inside it so that two settlers (a recovery and the owner) do not both file.
    /// Returns whether this call settled it.
    fn settle(
        &mut self,
        row: &LiveSessionRow,
        filing: Filing,
        state: LiveState,
        note: Option<String>,
        plan_session: Option<i64>,
    ) -> Result<bool, ClinicError> {
        let mut tx = self.conn.write().map_err(sql("settling a live session"))?;
        // `earlier`: a prefix recovery filed before its owner came back, replaced below by
        // the whole session.
        let (now_state, earlier) = live_state(&mut tx, row.id)?;
        let takes = match state {
            LiveState::Interrupted => now_state == LiveState::Running,
            _ => now_state != LiveState::Completed,
        };
        if !takes {
            return Ok(false);
        }
        let patient = patient_id(&mut tx, &row.patient)?;
        let dir = Path::new(&row.log_dir);
        let (session, said) = match filing {
            Filing::Summary(s) => {
                if let Some(old) = earlier {
                    tx.exec("DELETE FROM sessions WHERE id = $1", &[old.into()])
                        .map_err(sql("replacing a recovered session"))?;
                }
                let filed = tx
                    .row(
                        "SELECT id FROM sessions WHERE telemetry_sha256 = $1",
                        &[s.telemetry_sha256.as_str().into()],
                    )
                    .map_err(sql("looking the session up"))?;
                match filed {
                    // Imported by hand already (`session import`): linked, not filed twice.
                    Some(r) => (
                        Some(r.int(0).map_err(sql("reading a session"))?),
                        Some("its log was filed already (session import)".to_string()),
                    ),
                    None => {
                        let id =
                            file_summary(&mut tx, patient, dir, &s, row.plan_id, plan_session)?;
                        let cut = s.interrupted().then(|| {
                            format!(
                                "filed from its log as it was cut: {} messages, {:.1} s",
                                s.messages, s.duration_s
                            )
                        });
                        (Some(id), cut)
                    }
                }
            }
            Filing::Nothing(why) => (earlier, Some(format!("nothing filed: {why}"))),
        };
        let note = match (note, said) {
            (Some(a), Some(b)) => Some(format!("{a}; {b}")),
            (a, b) => a.or(b),
        };
        tx.exec(
            "UPDATE live_sessions SET state = $1, ended_at = {now}, session_id = $2, note = $3, \
             plan_session = $4 WHERE id = $5",
            &[
                state.as_str().into(),
                session.into(),
                note.clone().into(),
                plan_session.into(),
                row.id.into(),
            ],
        )
        .map_err(sql("settling a live session"))?;
        let detail = format!(
            "live session {} {}{}{}",
            row.id,
            state.as_str(),
            session.map_or(String::new(), |s| format!(", filed as session {s}")),
            note.map_or(String::new(), |n| format!(": {n}"))
        );
        audit(
            &mut tx,
            &self.user,
            "update",
            "live_sessions",
            &row.patient,
            &detail,
        )?;
        tx.commit().map_err(sql("committing a live session"))?;
        Ok(true)
    }

    /// The live session `id`.
    pub fn live_session(&mut self, id: i64) -> Result<LiveSessionRow, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("reading a live session"))?;
        let row = tx
            .row(
                &format!(
                    "SELECT {LIVE_COLUMNS} FROM live_sessions l JOIN patients p ON p.id = l.patient_id \
                     WHERE l.id = $1"
                ),
                &[id.into()],
            )
            .map_err(sql("reading a live session"))?
            .ok_or_else(|| ClinicError::Invalid {
                field: "live session",
                why: format!("no live session {id}"),
            })?;
        live_row(&row).map_err(sql("reading a live session"))
    }

    /// The patient's live sessions, in the order they were filed.
    pub fn live_sessions(&mut self, code: &str) -> Result<Vec<LiveSessionRow>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing live sessions"))?;
        let patient = patient_id(&mut tx, code)?;
        tx.rows(
            &format!(
                "SELECT {LIVE_COLUMNS} FROM live_sessions l JOIN patients p ON p.id = l.patient_id \
                 WHERE l.patient_id = $1 ORDER BY l.id"
            ),
            &[patient.into()],
        )
        .map_err(sql("listing live sessions"))?
        .iter()
        .map(live_row)
        .collect::<Result<_, _>>()
        .map_err(sql("reading a live session"))
    }
}
