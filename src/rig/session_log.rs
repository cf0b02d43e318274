//! The session log: everything a live session received and sent, written by the session's own
//! thread as it happens (docs/protocol.md "Session logs"). Two CSV files in one folder:
//! `telemetry.csv`, every accepted telemetry message exactly as it arrived (the values as the
//! datagram carried them: f32 written in their shortest exact form, integers as integers), and
//! `commands.csv`, every command the host sent but heartbeats. Both are flushed at least every
//! [`FLUSH_S`], so that a crash or `kill -9` loses at most that, and both read up to there
//! (the last row may be cut). At 1 kHz the telemetry log is about 0.4 kB a message, 1.5 GB an
//! hour: what a session must keep, at full rate and lossless, with nothing derived.

use super::protocol::{CHANNELS, ControllerId, GAIN_SLOTS, Payload, Telemetry};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The longest either file goes unflushed (s of wall time).
pub const FLUSH_S: f64 = 0.5;

/// The session's manifest in its folder: when it started, and when it ended cleanly.
pub const MANIFEST: &str = "session.json";

/// `session.json`: written when the log is created, and again when the session ends cleanly
/// (each time whole, to a temporary file renamed over it). A session whose manifest has no
/// end did not end cleanly: a crash, a kill or a power loss cut it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The manifest's format: 1.
    pub format: u32,
    /// When the session started (ms since 1970-01-01 UTC): `host_time_us` 0 of both files.
    pub started_unix_ms: i64,
    /// When it ended cleanly; `null` while it runs, and for ever after a crash.
    pub ended_unix_ms: Option<i64>,
}

/// The manifest format this build writes and reads.
pub const MANIFEST_FORMAT: u32 = 1;

/// Now, in ms since 1970 (UTC), as the manifest and the clinic's heartbeats write it.
pub fn unix_ms_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

impl Manifest {
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let m: Self =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if m.format != MANIFEST_FORMAT {
            return Err(format!(
                "{}: manifest format {}, this build reads {MANIFEST_FORMAT}",
                path.display(),
                m.format
            ));
        }
        Ok(m)
    }

    fn write(&self, dir: &Path) -> Result<(), String> {
        let path = dir.join(MANIFEST);
        let tmp = dir.join(format!("{MANIFEST}.tmp"));
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())? + "\n";
        let written = std::fs::File::create(&tmp).and_then(|mut f| {
            use std::io::Write;
            f.write_all(text.as_bytes())?;
            f.sync_all()
        });
        written
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))
    }
}

/// The columns of `telemetry.csv`, in order.
pub fn telemetry_columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "host_time_us",
        "sequence",
        "rig_time_us",
        "status",
        "controller",
    ]
    .map(String::from)
    .to_vec();
    for (name, _) in TELEMETRY_GROUPS {
        c.extend((1..=CHANNELS).map(|i| format!("{name}_{i}")));
    }
    c
}

/// The per-channel groups of a telemetry row: name and meaning.
pub const TELEMETRY_GROUPS: [(&str, &str); 4] = [
    ("stroke_mm", "actuator stroke from the potentiometer (mm)"),
    ("adc", "the raw 12-bit ADC count of that stroke"),
    ("pad_n", "force-sensor pad force (N), T11 pads 1-6, T7, T4"),
    ("duty_permille", "actuator duty cycle (permille, + extends)"),
];

/// The columns of `commands.csv`, in order: what was sent when, and its fields (the unused ones
/// empty). A set-point's values are SGP1's x, y, z (m), alpha, beta, gamma (rad) and duration
/// (s), then SGP2's, then SGP3's (21 values); a gains message's are its 60 slots.
pub fn command_columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "host_time_us",
        "sequence",
        "kind",
        "enable",
        "controller",
        "sgp",
        "reason",
    ]
    .map(String::from)
    .to_vec();
    c.extend((1..=GAIN_SLOTS).map(|i| format!("v{i}")));
    c
}

/// The log of one session, written as it goes.
pub struct SessionLog {
    telemetry: csv::Writer<std::fs::File>,
    commands: csv::Writer<std::fs::File>,
    dir: PathBuf,
    started: Instant,
    last_flush: Instant,
    row: Vec<String>,
    pub messages: u64,
    pub sent: u64,
    manifest: Manifest,
}

fn controller_code(c: ControllerId) -> &'static str {
    match c {
        ControllerId::None => "0",
        ControllerId::Ic => "1",
        ControllerId::Mraic => "2",
    }
}

impl SessionLog {
    /// Create `dir` (if needed) and both files in it, with their headers, and the manifest;
    /// `started` is time zero of `host_time_us` (the session's start).
    pub fn create(dir: &Path, started: Instant) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let manifest = Manifest {
            format: MANIFEST_FORMAT,
            started_unix_ms: unix_ms_now()
                - started.elapsed().as_millis().min(i64::MAX as u128) as i64,
            ended_unix_ms: None,
        };
        manifest.write(dir)?;
        let open = |name: &str, columns: Vec<String>| -> Result<_, String> {
            let path = dir.join(name);
            let mut w = csv::Writer::from_path(&path)
                .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
            w.write_record(&columns)
                .and_then(|()| w.flush().map_err(csv::Error::from))
                .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
            Ok(w)
        };
        Ok(Self {
            telemetry: open("telemetry.csv", telemetry_columns())?,
            commands: open("commands.csv", command_columns())?,
            dir: dir.to_path_buf(),
            started,
            last_flush: Instant::now(),
            row: Vec::with_capacity(5 + 4 * CHANNELS),
            messages: 0,
            sent: 0,
            manifest,
        })
    }

    /// The session ended cleanly: both files to disk, and the manifest's end written.
    pub fn finish(&mut self) -> Result<(), String> {
        self.flush()?;
        if self.manifest.ended_unix_ms.is_none() {
            self.manifest.ended_unix_ms = Some(unix_ms_now());
            self.manifest.write(&self.dir)?;
        }
        Ok(())
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn host_us(&self, at: Instant) -> String {
        at.saturating_duration_since(self.started)
            .as_micros()
            .to_string()
    }

    /// One accepted telemetry message, as it arrived at `arrived`.
    pub fn telemetry(
        &mut self,
        arrived: Instant,
        sequence: u32,
        rig_time_us: u64,
        t: &Telemetry,
    ) -> Result<(), String> {
        self.row.clear();
        self.row.push(self.host_us(arrived));
        self.row.push(sequence.to_string());
        self.row.push(rig_time_us.to_string());
        self.row.push(t.status.to_string());
        self.row.push(controller_code(t.controller).into());
        // f32 in their shortest form that reads back to the same f32.
        self.row.extend(t.stroke_mm.iter().map(|x| x.to_string()));
        self.row.extend(t.adc_counts.iter().map(|x| x.to_string()));
        self.row.extend(t.contact_n.iter().map(|x| x.to_string()));
        self.row
            .extend(t.duty_permille.iter().map(|x| x.to_string()));
        self.telemetry
            .write_record(&self.row)
            .map_err(|e| self.error("telemetry.csv", e))?;
        self.messages += 1;
        self.flush_due()
    }

    /// One command sent (heartbeats are not logged).
    pub fn command(&mut self, at: Instant, sequence: u32, payload: &Payload) -> Result<(), String> {
        let empty = String::new;
        let mut row: Vec<String> = vec![self.host_us(at), sequence.to_string()];
        let (kind, enable, controller, sgp, reason, values): (_, _, _, _, _, Vec<String>) =
            match payload {
                Payload::SetPoint(sp) => (
                    "setpoint",
                    (sp.enable as u8).to_string(),
                    controller_code(sp.controller).to_string(),
                    empty(),
                    empty(),
                    sp.targets
                        .iter()
                        .flat_map(|t| {
                            t.pose
                                .iter()
                                .chain(std::iter::once(&t.duration_s))
                                .map(|x| x.to_string())
                        })
                        .collect(),
                ),
                Payload::Gains(g) => (
                    "gains",
                    empty(),
                    controller_code(g.controller).to_string(),
                    g.sgp.to_string(),
                    empty(),
                    g.values.iter().map(|x| x.to_string()).collect(),
                ),
                Payload::EmergencyStop { reason } => (
                    "emergency_stop",
                    empty(),
                    empty(),
                    empty(),
                    reason.to_string(),
                    Vec::new(),
                ),
                Payload::Heartbeat
                | Payload::Telemetry(_)
                | Payload::Hello { .. }
                | Payload::Welcome { .. }
                | Payload::LinkReport(_) => return Ok(()),
            };
        row.extend([kind.to_string(), enable, controller, sgp, reason]);
        row.extend(values);
        row.resize(7 + GAIN_SLOTS, String::new());
        self.commands
            .write_record(&row)
            .map_err(|e| self.error("commands.csv", e))?;
        self.sent += 1;
        self.flush_due()
    }

    fn error(&self, file: &str, e: impl std::fmt::Display) -> String {
        format!("{}: {e}", self.dir.join(file).display())
    }

    fn flush_due(&mut self) -> Result<(), String> {
        if self.last_flush.elapsed().as_secs_f64() >= FLUSH_S {
            self.flush()?;
        }
        Ok(())
    }

    /// Both files to disk now.
    pub fn flush(&mut self) -> Result<(), String> {
        self.telemetry
            .flush()
            .map_err(|e| self.error("telemetry.csv", e))?;
        self.commands
            .flush()
            .map_err(|e| self.error("commands.csv", e))?;
        self.last_flush = Instant::now();
        Ok(())
    }
}

impl Drop for SessionLog {
    /// A log dropped as its session ends is finished; one dropped by a panic is not (its
    /// manifest keeps no end: the session did not end cleanly).
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = self.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The manifest has no end while the session runs, and after a panic; a session that ends
    /// (the log dropped) has one. Without the `panicking` check in `Drop`, the panicked
    /// session reads as ended cleanly and this fails (checked once).
    #[test]
    fn only_a_session_that_ends_cleanly_has_an_end() {
        let base = std::env::temp_dir().join(format!("scolio-manifest-{}", std::process::id()));
        let (clean, crashed) = (base.join("clean"), base.join("crashed"));
        let log = SessionLog::create(&clean, Instant::now()).unwrap();
        let running = Manifest::read(&clean.join(MANIFEST)).unwrap();
        assert_eq!(running.ended_unix_ms, None);
        drop(log);
        let ended = Manifest::read(&clean.join(MANIFEST)).unwrap();
        assert!(ended.ended_unix_ms.unwrap() >= running.started_unix_ms);
        let dir = crashed.clone();
        let panicked = std::thread::spawn(move || {
            let _log = SessionLog::create(&dir, Instant::now()).unwrap();
            panic!("the host crashed");
        })
        .join();
        assert!(panicked.is_err());
        assert_eq!(
            Manifest::read(&crashed.join(MANIFEST))
                .unwrap()
                .ended_unix_ms,
            None
        );
        std::fs::remove_dir_all(&base).unwrap();
    }
}
