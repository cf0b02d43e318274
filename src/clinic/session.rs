//! A session log read back whole (docs/protocol.md "Session logs"): its manifest, then both
//! files streamed row by row, each command replayed into a [`LiveState`] at its host time before
//! the telemetry that followed it, so that the session is seen again exactly as the studio saw
//! it live: the poses by forward kinematics from the strokes, the plan towards each set-point,
//! the pads' forces, the torso identified at each ring. What the clinic files of a session
//! (docs/clinic.md "Sessions") is what this returns. Memory stays flat whatever the log's
//! length: one row of each file at a time.

use super::db::{DbError, Row, Tx};
use super::{ClinicError, Store, audit, patient_id, sql};
use crate::control::identify::TorsoEstimate;
use crate::model::pose::Pose;
use crate::rig::envelope::RigMachine;
use crate::rig::live_state::LiveState;
use crate::rig::protocol::{CHANNELS, ControllerId, Target, Telemetry};
use crate::rig::session_log::{MANIFEST, Manifest, command_columns, telemetry_columns};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::Path;

/// The rings at the session's last hold: where the plan had them and where they were.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Hold {
    /// Frame time of the hold (s of the rig's clock since the first telemetry).
    pub t_s: f64,
    /// Each moving ring (T11, T7, T4) in {H}, as the plan had it: x, y, z (mm), alpha, beta,
    /// gamma (deg).
    pub planned: [[f64; 6]; 3],
    /// ... and as the strokes put it.
    pub achieved: [[f64; 6]; 3],
    /// The vertebrae's major Cobb angle (deg) where the machine's torso puts them with the rings
    /// planned / achieved: the model's estimate of the spine (a rig measures no vertebra); `None`
    /// where the torso has no equilibrium there.
    pub cobb_planned_deg: Option<f64>,
    pub cobb_achieved_deg: Option<f64>,
}

/// An emergency stop in the session.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EmergencyStop {
    /// Host time (s since the session started).
    pub t_s: f64,
    /// "host" (an emergency-stop command sent) or "rig" (the rig's status bit set).
    pub by: &'static str,
    /// The command's reason code; `None` for the rig's.
    pub reason: Option<u8>,
}

/// What a session was, from its log.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionSummary {
    pub started_unix_ms: i64,
    /// `None`: the session did not end cleanly (a crash, a kill, a power loss); its log reads
    /// up to where it was cut.
    pub ended_unix_ms: Option<i64>,
    /// Host time of the last telemetry message (s).
    pub duration_s: f64,
    pub messages: u64,
    pub commands: u64,
    /// Rows cut by the end of a file (0, or 1 per file: what a crash leaves).
    pub cut_rows: u64,
    /// SHA-256 of `telemetry.csv` (lower-case hex): the session's identity in the store.
    pub telemetry_sha256: String,
    pub bytes: u64,
    pub hold: Option<Hold>,
    /// The largest pad force (N, + pushing) and its channel (1-18).
    pub peak_pad_n: f64,
    pub peak_pad: usize,
    /// The largest actuator force by its duty (N, either sign) and its channel (1-18).
    pub peak_actuator_n: f64,
    pub peak_actuator: usize,
    pub emergency_stops: Vec<EmergencyStop>,
    /// The torso identified at each ring (T11, T7, T4) at the session's hold (the last frame of
    /// `hold`: where the rings were when it was identified, and before the release's motion
    /// and the rest after it weigh in), else at the end of the session; an axis without contact
    /// or excitation is withheld, with its reason.
    #[serde(skip)]
    pub identified: [TorsoEstimate; 3],
    /// Messages whose strokes had no pose (forward kinematics failed): not in the figures.
    pub fk_failures: u64,
}

impl SessionSummary {
    pub fn interrupted(&self) -> bool {
        self.ended_unix_ms.is_none()
    }
}

/// A reader that hashes what passes through it.
struct Hashing<R> {
    inner: R,
    hash: Sha256,
    bytes: u64,
}

impl<R: Read> Read for Hashing<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hash.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }
}

/// One file of the log, its rows one at a time, the last one allowed to be cut.
struct Rows<R: Read> {
    reader: csv::Reader<R>,
    file: &'static str,
    width: usize,
    next: csv::ByteRecord,
    have_next: bool,
    row: u64,
    cut: u64,
}

impl<R: Read> Rows<R> {
    fn open(inner: R, file: &'static str, columns: &[String]) -> Result<Self, String> {
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .has_headers(true)
            .from_reader(inner);
        let header = reader
            .byte_headers()
            .map_err(|e| format!("{file}: {e}"))?
            .clone();
        let found: Vec<&[u8]> = header.iter().collect();
        let wanted: Vec<&[u8]> = columns.iter().map(|c| c.as_bytes()).collect();
        if found != wanted {
            return Err(format!(
                "{file}: not a session log's (its header is not the {} columns of docs/protocol.md \"Session logs\")",
                columns.len()
            ));
        }
        let mut rows = Self {
            reader,
            file,
            width: columns.len(),
            next: csv::ByteRecord::new(),
            have_next: false,
            row: 1,
            cut: 0,
        };
        rows.advance()?;
        Ok(rows)
    }

    fn advance(&mut self) -> Result<(), String> {
        self.have_next = self
            .reader
            .read_byte_record(&mut self.next)
            .map_err(|e| format!("{}: {e}", self.file))?;
        self.row += 1;
        Ok(())
    }

    /// The next whole row, parsed by `parse`; `None` at the end. A row that is short or does not
    /// parse is the file's cut end when nothing follows it, and refuses the file otherwise.
    fn take<T>(
        &mut self,
        parse: impl Fn(&csv::ByteRecord) -> Option<T>,
    ) -> Result<Option<T>, String> {
        if !self.have_next {
            return Ok(None);
        }
        let parsed = (self.next.len() == self.width)
            .then(|| parse(&self.next))
            .flatten();
        let row = self.row;
        let fields = self.next.len();
        self.advance()?;
        match parsed {
            Some(v) => Ok(Some(v)),
            None if !self.have_next => {
                self.cut += 1;
                Ok(None)
            }
            None => Err(format!(
                "{}: row {row} is not a whole row ({fields} fields of {}, or a value that does not read) and rows follow it: the file is damaged, not cut by a crash",
                self.file, self.width
            )),
        }
    }

    /// The next row's host time, without taking it.
    fn peek_time(&self) -> Option<u64> {
        self.have_next.then(|| field(&self.next, 0)).flatten()
    }
}

fn field<T: std::str::FromStr>(r: &csv::ByteRecord, i: usize) -> Option<T> {
    std::str::from_utf8(r.get(i)?).ok()?.parse().ok()
}

fn telemetry_row(r: &csv::ByteRecord) -> Option<(u64, u64, Telemetry)> {
    let host: u64 = field(r, 0)?;
    let rig: u64 = field(r, 2)?;
    let mut t = Telemetry {
        stroke_mm: [0.0; CHANNELS],
        adc_counts: [0; CHANNELS],
        contact_n: [0.0; CHANNELS],
        duty_permille: [0; CHANNELS],
        controller: ControllerId::from_byte(field(r, 4)?)?,
        status: field(r, 3)?,
        gains_applied: 0,
        gains_refused: 0,
    };
    for i in 0..CHANNELS {
        t.stroke_mm[i] = field(r, 5 + i)?;
        t.adc_counts[i] = field(r, 5 + CHANNELS + i)?;
        t.contact_n[i] = field(r, 5 + 2 * CHANNELS + i)?;
        t.duty_permille[i] = field(r, 5 + 3 * CHANNELS + i)?;
    }
    Some((host, rig, t))
}

enum Command {
    SetPoint([Target; 3]),
    EmergencyStop(u8),
    Other,
}

fn command_row(r: &csv::ByteRecord) -> Option<(u64, Command)> {
    let host: u64 = field(r, 0)?;
    let kind = std::str::from_utf8(r.get(2)?).ok()?;
    let c = match kind {
        "setpoint" => {
            let mut targets = [Target::rest(0.0); 3];
            for (k, target) in targets.iter_mut().enumerate() {
                for j in 0..6 {
                    target.pose[j] = field(r, 7 + 7 * k + j)?;
                }
                target.duration_s = field(r, 7 + 7 * k + 6)?;
            }
            Command::SetPoint(targets)
        }
        "emergency_stop" => Command::EmergencyStop(field(r, 6)?),
        "gains" => Command::Other,
        _ => return None,
    };
    Some((host, c))
}

/// What the log's reader hands the replay, in the order it happened.
enum Event {
    SetPoint([Target; 3]),
    /// An emergency stop the host sent: its host time (s) and reason.
    HostStop(f64, u8),
    /// The host's time of arrival and the rig's own timestamp (us), and the message.
    Telemetry(u64, u64, Telemetry),
}

/// What the reader learnt of the files as a whole.
struct ReadOut {
    commands: u64,
    cut_rows: u64,
    bytes: u64,
    sha256: String,
}

/// The events per batch sent from the reader to the replay.
const BATCH: usize = 512;

/// Both files row by row, merged by host time (the commands sent before a message arrived come
/// before it), in batches to `sent`; then the rest of the telemetry file through the hash.
fn read_events<C: Read>(
    mut tel: Rows<Hashing<std::io::BufReader<std::fs::File>>>,
    mut cmd: Rows<C>,
    sent: &std::sync::mpsc::SyncSender<Result<Vec<Event>, String>>,
) -> Result<ReadOut, String> {
    let mut batch = Vec::with_capacity(BATCH);
    let mut commands = 0;
    let send = |batch: &mut Vec<Event>| {
        // The replay stopped (an error of its own): nothing more to read for it.
        sent.send(Ok(std::mem::replace(batch, Vec::with_capacity(BATCH))))
            .map_err(|_| "the replay stopped".to_string())
    };
    let mut command = |cmd: &mut Rows<C>, batch: &mut Vec<Event>| -> Result<(), String> {
        match cmd.take(command_row)? {
            Some((_, Command::SetPoint(targets))) => batch.push(Event::SetPoint(targets)),
            Some((c_us, Command::EmergencyStop(reason))) => {
                batch.push(Event::HostStop(c_us as f64 * 1e-6, reason))
            }
            Some((_, Command::Other)) | None => {}
        }
        commands += 1;
        Ok(())
    };
    let result = (|| -> Result<(), String> {
        while let Some((host_us, rig_us, t)) = tel.take(telemetry_row)? {
            while cmd.peek_time().is_some_and(|c| c <= host_us) {
                command(&mut cmd, &mut batch)?;
            }
            batch.push(Event::Telemetry(host_us, rig_us, t));
            if batch.len() >= BATCH {
                send(&mut batch)?;
            }
        }
        // The commands after the last message (an emergency stop as the session ended).
        while cmd.peek_time().is_some() {
            command(&mut cmd, &mut batch)?;
        }
        send(&mut batch)
    })();
    if let Err(e) = result {
        let _ = sent.send(Err(e.clone()));
        return Err(e);
    }
    // The hash covers the whole file: read what the CSV reader left.
    let cut_rows = tel.cut + cmd.cut;
    let mut telemetry = tel.reader.into_inner();
    std::io::copy(&mut telemetry, &mut std::io::sink())
        .map_err(|e| format!("telemetry.csv: {e}"))?;
    Ok(ReadOut {
        commands,
        cut_rows,
        bytes: telemetry.bytes,
        sha256: crate::io::hash::hex(&telemetry.hash.finalize()),
    })
}

/// Read the session log in `dir` with the machine it ran on. Refused, naming the file: a folder
/// without the manifest or either file, a header that is not a session log's, a damaged row
/// with rows after it, a log without one whole telemetry row.
pub fn summarize(dir: &Path, machine: RigMachine) -> Result<SessionSummary, String> {
    let at = |name: &str| dir.join(name);
    let manifest = Manifest::read(&at(MANIFEST)).map_err(|e| {
        format!(
            "{}: not a live session's folder ({e}; the studio's live-sessions/live-*/ and \
             `scolio record --source`'s log folder have one)",
            dir.display()
        )
    })?;
    let open = |name: &str| {
        std::fs::File::open(at(name))
            .map(std::io::BufReader::new)
            .map_err(|e| {
                format!(
                    "{}: {e} (not a whole live session's folder)",
                    at(name).display()
                )
            })
    };
    let telemetry = Hashing {
        inner: open("telemetry.csv")?,
        hash: Sha256::new(),
        bytes: 0,
    };
    let named = |e: String| format!("{}/{e}", dir.display());
    let tel = Rows::open(telemetry, "telemetry.csv", &telemetry_columns()).map_err(named)?;
    let cmd =
        Rows::open(open("commands.csv")?, "commands.csv", &command_columns()).map_err(named)?;
    let mut state = LiveState::new(machine);
    let mut s = SessionSummary {
        started_unix_ms: manifest.started_unix_ms,
        ended_unix_ms: manifest.ended_unix_ms,
        duration_s: 0.0,
        messages: 0,
        commands: 0,
        cut_rows: 0,
        telemetry_sha256: String::new(),
        bytes: 0,
        hold: None,
        peak_pad_n: 0.0,
        peak_pad: 0,
        peak_actuator_n: 0.0,
        peak_actuator: 0,
        emergency_stops: Vec::new(),
        identified: Default::default(),
        fk_failures: 0,
    };
    // The last frame that held: its time, the SGPs' poses, where the plan had them and the
    // torso identified then; of the holds away from rest (a set-point with an offset) and, where
    // the session had none, of those at rest. (A plan's session holds at its targets and then
    // comes back to rest, where it holds again: its hold is the first.)
    type Held = (f64, [Pose; 3], [Pose; 3]);
    let (mut away_hold, mut rest_hold): (Option<Held>, Option<Held>) = (None, None);
    let mut away = false;
    // The torso identified at a hold's last frame, away from rest and at rest: taken when the
    // hold ends (at the next set-point, or the log's end), the identifier unchanged since that
    // frame (a hold lasts until a set-point), rather than at every frame of it.
    let mut identified_at: [Option<[TorsoEstimate; 3]>; 2] = [None; 2];
    let mut holding = false;
    let mut rig_stopped = false;
    // Two stages on two threads: this one replays; a reader parses both files (and hashes the
    // telemetry) into batches of events in the order they happened, a few batches ahead at
    // most (the channel's bound: memory stays flat).
    let (sent, got) = std::sync::mpsc::sync_channel::<Result<Vec<Event>, String>>(4);
    let read = std::thread::scope(|scope| {
        let reader = scope.spawn(move || read_events(tel, cmd, &sent));
        for batch in got {
            for event in batch.map_err(named)? {
                match event {
                    Event::SetPoint(targets) => {
                        if std::mem::take(&mut holding) {
                            identified_at[usize::from(away)] = Some(state.identified_now());
                        }
                        away = targets.iter().any(|t| t.pose.iter().any(|v| *v != 0.0));
                        state.set_targets(&targets)
                    }
                    Event::HostStop(t_s, reason) => s.emergency_stops.push(EmergencyStop {
                        t_s,
                        by: "host",
                        reason: Some(reason),
                    }),
                    Event::Telemetry(host_us, rig_us, t) => {
                        s.messages += 1;
                        s.duration_s = host_us as f64 * 1e-6;
                        let stopped = t.status & crate::rig::protocol::status::EMERGENCY_STOP != 0;
                        if stopped && !rig_stopped {
                            s.emergency_stops.push(EmergencyStop {
                                t_s: s.duration_s,
                                by: "rig",
                                reason: None,
                            });
                        }
                        rig_stopped = stopped;
                        // The rig's clock, as the live host's state took it: the torso's
                        // motion is in it (a rig run faster than real time, `--speed`, shows
                        // it in less of the host's).
                        let Some(frame) = state.update(rig_us, &t) else {
                            continue;
                        };
                        for i in 0..CHANNELS {
                            if frame.pad_n[i] > s.peak_pad_n {
                                (s.peak_pad_n, s.peak_pad) = (frame.pad_n[i], i + 1);
                            }
                            if frame.actuator_n[i].abs() > s.peak_actuator_n.abs() {
                                (s.peak_actuator_n, s.peak_actuator) = (frame.actuator_n[i], i + 1);
                            }
                        }
                        holding = state.holding(frame.t);
                        if holding {
                            let held = (frame.t, frame.poses, frame.desired);
                            *if away { &mut away_hold } else { &mut rest_hold } = Some(held);
                        }
                    }
                }
            }
        }
        reader
            .join()
            .map_err(|_| named("the log's reader stopped".into()))?
            .map_err(named)
    })?;
    s.commands = read.commands;
    s.cut_rows = read.cut_rows;
    s.bytes = read.bytes;
    s.telemetry_sha256 = read.sha256;
    s.fk_failures = state.fk_failures;
    if s.messages == 0 {
        return Err(format!(
            "{}: no whole telemetry row: a session that never ran, or a folder cut short",
            at("telemetry.csv").display()
        ));
    }
    if holding {
        identified_at[usize::from(away)] = Some(state.identified_now());
    }
    let (held, identified) = match away_hold {
        Some(h) => (Some(h), identified_at[1]),
        None => (rest_hold, identified_at[0]),
    };
    s.identified = identified.unwrap_or_else(|| state.identified_now());
    s.hold = held.map(|(t, poses, desired)| hold(state.machine(), t, &poses, &desired));
    Ok(s)
}

fn hold(machine: &RigMachine, t_s: f64, poses: &[Pose; 3], desired: &[Pose; 3]) -> Hold {
    let ex = &machine.exoskeleton;
    let (planned, achieved) = (ex.ring_poses(desired), ex.ring_poses(poses));
    let shown = |p: &Pose| -> [f64; 6] {
        let c = p.to_xyz_angles();
        [
            c[0] * 1e3,
            c[1] * 1e3,
            c[2] * 1e3,
            c[3].to_degrees(),
            c[4].to_degrees(),
            c[5].to_degrees(),
        ]
    };
    let cobb = |rings: &[Pose; 4]| {
        crate::plan::vertebrae_held(&machine.torso, &[rings[1], rings[2], rings[3]])
            .ok()
            .map(|(spine, _)| crate::plan::major_cobb(&spine))
    };
    Hold {
        t_s,
        planned: std::array::from_fn(|k| shown(&planned[k + 1])),
        achieved: std::array::from_fn(|k| shown(&achieved[k + 1])),
        cobb_planned_deg: cobb(&planned),
        cobb_achieved_deg: cobb(&achieved),
    }
}

/// The rings a session's figures are of, in order.
pub const RINGS: [&str; 3] = ["T11", "T7", "T4"];

/// One ring of a filed session.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionRing {
    pub ring: String,
    /// x, y, z (mm), alpha, beta, gamma (deg) in {H} at the hold; `None` without a hold.
    pub planned: Option<[f64; 6]>,
    pub achieved: Option<[f64; 6]>,
    /// Per axis (x, y, z: N/m; alpha, beta, gamma: N m/rad); `None` where withheld.
    pub stiffness: [Option<f64>; 6],
    /// Per axis (N s/m; N m s/rad); `None` where withheld.
    pub damping: [Option<f64>; 6],
    /// The excitation measure of each axis (dimensionless).
    pub excitation: [f64; 6],
    /// Per axis: `None` where identified, else why not ("no contact", "no excitation", ...).
    pub withheld: [Option<String>; 6],
}

/// A rig session as the store has it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionRecord {
    /// The store's number of the session.
    pub id: i64,
    pub telemetry_sha256: String,
    /// The plan it delivered (the store's number), where given.
    pub plan_id: Option<i64>,
    /// The plan's session it delivered (1-based), where given.
    pub plan_session: Option<i64>,
    pub started_unix_ms: i64,
    pub ended_unix_ms: Option<i64>,
    pub interrupted: bool,
    pub duration_s: f64,
    pub messages: i64,
    pub cut_rows: i64,
    pub log_dir: String,
    pub log_bytes: i64,
    pub recording: Option<String>,
    pub peak_pad_n: f64,
    pub peak_pad: i64,
    pub peak_actuator_n: f64,
    pub peak_actuator: i64,
    pub hold_t_s: Option<f64>,
    /// The vertebrae's major Cobb angle (deg), the model's estimate with the rings as planned
    /// and as achieved at the hold.
    pub cobb_planned_deg: Option<f64>,
    pub cobb_achieved_deg: Option<f64>,
    pub fk_failures: i64,
    pub imported_at: String,
    pub rings: Vec<SessionRing>,
    pub emergency_stops: Vec<EmergencyStop>,
}

const SESSION_COLUMNS: &str = "id, telemetry_sha256, plan_session, started_unix_ms, ended_unix_ms, \
     interrupted, duration_s, messages, cut_rows, log_dir, log_bytes, recording, peak_pad_n, \
     peak_pad, peak_actuator_n, peak_actuator, hold_t_s, cobb_planned_deg, cobb_achieved_deg, \
     fk_failures, imported_at, plan_id";

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("plain numbers and strings serialise")
}

fn unjson<T: serde::de::DeserializeOwned>(s: &str) -> Result<T, DbError> {
    serde_json::from_str(s).map_err(|e| DbError::other(format!("a stored figure: {e}")))
}

/// The recording beside a log folder: `FILE.rrd` for `record --source`'s `FILE.session/`.
fn recording_beside(dir: &Path) -> Option<String> {
    let rrd = dir.with_extension("rrd");
    (dir.extension().is_some_and(|e| e == "session") && rrd.is_file())
        .then(|| rrd.display().to_string())
}

impl Store {
    /// File the live session in `dir` (its log read whole first, outside any transaction) for
    /// the patient under `code`: the session, its rings and its emergency stops in one write
    /// transaction with the audit row, so that a kill leaves all of it or none. A session
    /// filed already (the same telemetry, by its SHA-256) is refused and nothing is written;
    /// so is a plan that is not the patient's. `plan`: the plan it delivered (its number in the
    /// store) and which of its sessions (1-based).
    pub fn import_session(
        &mut self,
        code: &str,
        dir: &Path,
        machine: RigMachine,
        plan: Option<i64>,
        plan_session: Option<i64>,
    ) -> Result<SessionRecord, ClinicError> {
        if plan_session.is_some_and(|n| n < 1) {
            return Err(ClinicError::Invalid {
                field: "session",
                why: "a plan's sessions count from 1".into(),
            });
        }
        self.patient(code)?;
        let dir = dir.canonicalize().map_err(|e| ClinicError::Invalid {
            field: "live session",
            why: format!("{}: {e}", dir.display()),
        })?;
        let machine = self.plan_machine(machine, plan)?;
        let s = summarize(&dir, machine).map_err(|why| ClinicError::Invalid {
            field: "live session",
            why,
        })?;
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to file a session"))?;
        let patient = patient_id(&mut tx, code)?;
        check_plan(&mut tx, code, patient, plan)?;
        let id = file_summary(&mut tx, patient, &dir, &s, plan, plan_session)?;
        let detail = format!(
            "session {id} from {}: {} messages, {:.1} s{}",
            dir.display(),
            s.messages,
            s.duration_s,
            if s.interrupted() { ", interrupted" } else { "" }
        );
        audit(&mut tx, &self.user, "insert", "sessions", code, &detail)?;
        tx.commit().map_err(sql("committing a session"))?;
        self.session(id)
    }

    /// The session filed under `id`, with its rings and stops.
    pub fn session(&mut self, id: i64) -> Result<SessionRecord, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("reading a session"))?;
        let row = tx
            .row(
                &format!("SELECT {SESSION_COLUMNS} FROM sessions WHERE id = $1"),
                &[id.into()],
            )
            .map_err(sql("reading a session"))?
            .ok_or_else(|| ClinicError::Invalid {
                field: "session",
                why: format!("no session {id}"),
            })?;
        session_in(&mut tx, &row).map_err(sql("reading a session"))
    }

    /// The patient's sessions, in the order they started.
    pub fn sessions(&mut self, code: &str) -> Result<Vec<SessionRecord>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing the sessions"))?;
        let patient = patient_id(&mut tx, code)?;
        let rows = tx
            .rows(
                &format!(
                    "SELECT {SESSION_COLUMNS} FROM sessions WHERE patient_id = $1 \
                     ORDER BY started_unix_ms, id"
                ),
                &[patient.into()],
            )
            .map_err(sql("listing the sessions"))?;
        rows.iter()
            .map(|r| session_in(&mut tx, r))
            .collect::<Result<_, _>>()
            .map_err(sql("reading a session"))
    }
}

impl Store {
    /// The machine a session of plan `plan` is read on: `machine`, its torso the plan's where
    /// its plan file scales it (`[torso]`: a plan version planned on a torso revision), so that
    /// the session's Cobb estimates at the hold are on the torso its plan was made on. The
    /// identification does not depend on it (the pads' stiffness is what it measures).
    pub fn plan_machine(
        &mut self,
        mut machine: RigMachine,
        plan: Option<i64>,
    ) -> Result<RigMachine, ClinicError> {
        let Some(plan) = plan else {
            return Ok(machine);
        };
        let sha = {
            let mut tx = self.conn.read().map_err(sql("reading a plan's torso"))?;
            tx.row(
                "SELECT plan_sha256 FROM plans WHERE id = $1",
                &[plan.into()],
            )
            .and_then(|r| r.map(|r| r.text(0)).transpose())
            .map_err(sql("reading a plan's torso"))?
        };
        // A plan not filed is refused by the filing's own check.
        let Some(sha) = sha else {
            return Ok(machine);
        };
        let bytes = self.file_content(&sha)?;
        let file = super::files::plan_file_of(&bytes, Path::new(&format!("plan {plan}")))?;
        if let Some(scales) = file.torso {
            machine.torso = scales.apply(&machine.torso);
        }
        Ok(machine)
    }
}

/// The plan `plan` (the store's number), where given, is the patient's.
pub(super) fn check_plan(
    tx: &mut Tx,
    code: &str,
    patient: i64,
    plan: Option<i64>,
) -> Result<(), ClinicError> {
    if let Some(plan) = plan {
        let theirs = tx
            .row(
                "SELECT 1 FROM plans WHERE id = $1 AND patient_id = $2",
                &[plan.into(), patient.into()],
            )
            .map_err(sql("looking the plan up"))?;
        if theirs.is_none() {
            return Err(ClinicError::Invalid {
                field: "plan",
                why: format!("{code} has no plan {plan} (scolio clinic plan list {code})"),
            });
        }
    }
    Ok(())
}

/// File the session `s` read from `dir` for the patient `patient` in the caller's transaction:
/// the session row, its three rings and its emergency stops (no audit row, no commit). The
/// same telemetry filed already (by its SHA-256) is refused.
pub(super) fn file_summary(
    tx: &mut Tx,
    patient: i64,
    dir: &Path,
    s: &SessionSummary,
    plan: Option<i64>,
    plan_session: Option<i64>,
) -> Result<i64, ClinicError> {
    let filed = tx
        .row(
            "SELECT s.id, p.code FROM sessions s JOIN patients p ON p.id = s.patient_id \
             WHERE s.telemetry_sha256 = $1",
            &[s.telemetry_sha256.as_str().into()],
        )
        .map_err(sql("looking the session up"))?;
    if let Some(r) = filed {
        return Err(ClinicError::Invalid {
            field: "live session",
            why: format!(
                "{}: filed already, as session {} of {} (its telemetry's SHA-256 {}); nothing was written",
                dir.display(),
                r.int(0).map_err(sql("reading a session"))?,
                r.text(1).map_err(sql("reading a session"))?,
                s.telemetry_sha256
            ),
        });
    }
    let hold = s.hold.as_ref();
    let row = tx
        .row(
            "INSERT INTO sessions (patient_id, telemetry_sha256, plan_session, started_unix_ms, \
             ended_unix_ms, interrupted, duration_s, messages, cut_rows, log_dir, log_bytes, \
             recording, peak_pad_n, peak_pad, peak_actuator_n, peak_actuator, hold_t_s, \
             cobb_planned_deg, cobb_achieved_deg, fk_failures, imported_at, plan_id) VALUES \
             ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, \
             $18, $19, $20, {now}, $21) RETURNING id",
            &[
                patient.into(),
                s.telemetry_sha256.as_str().into(),
                plan_session.into(),
                s.started_unix_ms.into(),
                s.ended_unix_ms.into(),
                s.interrupted().into(),
                s.duration_s.into(),
                (s.messages as i64).into(),
                (s.cut_rows as i64).into(),
                dir.display().to_string().into(),
                (s.bytes as i64).into(),
                recording_beside(dir).into(),
                s.peak_pad_n.into(),
                (s.peak_pad as i64).into(),
                s.peak_actuator_n.into(),
                (s.peak_actuator as i64).into(),
                hold.map(|h| h.t_s).into(),
                hold.and_then(|h| h.cobb_planned_deg).into(),
                hold.and_then(|h| h.cobb_achieved_deg).into(),
                (s.fk_failures as i64).into(),
                plan.into(),
            ],
        )
        .map_err(sql("filing a session"))?;
    let id = row
        .ok_or_else(|| ClinicError::Sql("filing a session", DbError::other("no id".into())))?
        .int(0)
        .map_err(sql("filing a session"))?;
    for (k, ring) in RINGS.iter().enumerate() {
        let est = &s.identified[k];
        let shown = |v: &crate::model::pose::Vec6| -> [Option<f64>; 6] {
            std::array::from_fn(|i| est.withheld[i].is_none().then_some(v[i]))
        };
        let withheld: [Option<&str>; 6] =
            std::array::from_fn(|i| est.withheld[i].map(|w| w.reason()));
        let excitation: [f64; 6] = std::array::from_fn(|i| est.excitation[i]);
        tx.exec(
            "INSERT INTO session_rings (session_id, ring, planned, achieved, stiffness, \
             damping, excitation, withheld) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
            &[
                id.into(),
                (*ring).into(),
                hold.map(|h| json(&h.planned[k])).into(),
                hold.map(|h| json(&h.achieved[k])).into(),
                json(&shown(&est.stiffness)).into(),
                json(&shown(&est.damping)).into(),
                json(&excitation).into(),
                json(&withheld).into(),
            ],
        )
        .map_err(sql("filing a session's rings"))?;
    }
    for stop in &s.emergency_stops {
        tx.exec(
            "INSERT INTO session_stops (session_id, t_s, stopped_by, reason) VALUES ($1, $2, $3, $4)",
            &[
                id.into(),
                stop.t_s.into(),
                stop.by.into(),
                stop.reason.map(i64::from).into(),
            ],
        )
        .map_err(sql("filing a session's emergency stops"))?;
    }
    Ok(id)
}

fn session_in(tx: &mut Tx, r: &Row) -> Result<SessionRecord, DbError> {
    let id = r.int(0)?;
    let rings = tx
        .rows(
            "SELECT ring, planned, achieved, stiffness, damping, excitation, withheld \
             FROM session_rings WHERE session_id = $1",
            &[id.into()],
        )?
        .iter()
        .map(|q| -> Result<SessionRing, DbError> {
            let opt = |i| -> Result<Option<[f64; 6]>, DbError> {
                q.opt_text(i)?.map(|s| unjson(&s)).transpose()
            };
            Ok(SessionRing {
                ring: q.text(0)?,
                planned: opt(1)?,
                achieved: opt(2)?,
                stiffness: unjson(&q.text(3)?)?,
                damping: unjson(&q.text(4)?)?,
                excitation: unjson(&q.text(5)?)?,
                withheld: unjson(&q.text(6)?)?,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut rings = rings;
    rings.sort_by_key(|g| RINGS.iter().position(|r| *r == g.ring));
    let emergency_stops = tx
        .rows(
            "SELECT t_s, stopped_by, reason FROM session_stops WHERE session_id = $1 ORDER BY t_s",
            &[id.into()],
        )?
        .iter()
        .map(|q| -> Result<EmergencyStop, DbError> {
            Ok(EmergencyStop {
                t_s: q.real(0)?,
                by: if q.text(1)? == "rig" { "rig" } else { "host" },
                reason: q.opt_int(2)?.map(|v| v as u8),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SessionRecord {
        id,
        telemetry_sha256: r.text(1)?,
        plan_session: r.opt_int(2)?,
        started_unix_ms: r.int(3)?,
        ended_unix_ms: r.opt_int(4)?,
        interrupted: r.int(5)? != 0,
        duration_s: r.real(6)?,
        messages: r.int(7)?,
        cut_rows: r.int(8)?,
        log_dir: r.text(9)?,
        log_bytes: r.int(10)?,
        recording: r.opt_text(11)?,
        peak_pad_n: r.real(12)?,
        peak_pad: r.int(13)?,
        peak_actuator_n: r.real(14)?,
        peak_actuator: r.int(15)?,
        hold_t_s: r.opt_real(16)?,
        cobb_planned_deg: r.opt_real(17)?,
        cobb_achieved_deg: r.opt_real(18)?,
        fk_failures: r.int(19)?,
        imported_at: r.text(20)?,
        plan_id: r.opt_int(21)?,
        rings,
        emergency_stops,
    })
}
