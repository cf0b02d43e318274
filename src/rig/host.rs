//! The host's side of the live rig: commands clamped to the safety envelope before they are
//! sent, and telemetry turned into live frames (`live_state`: forward kinematics of all three
//! SGPs, forces, pads, each SGP as the sample a simulation gives with its own impedance
//! estimate online), so the scene, the plots and the recorder work on live data unchanged.
//!
//! A [`LiveSession`] runs the link on its own thread: it receives and accounts every datagram,
//! keeps the rig alive with heartbeats, re-arms a tripped watchdog, retreats to rest when a pad
//! reaches the contact limit, and repeats an emergency stop until the rig reports it.

pub use super::auth::Security;
use super::auth::{Direction, SealError, Sealer};
use super::envelope::{RigMachine, gain_names, parameter_geometry, preset_controllers};
use super::link::{LinkStats, Opener, Role};
use super::live_state::{LiveFrame, LiveState};
use super::protocol::{
    ControllerId, GAIN_SLOTS, Gains, MAX_DATAGRAM, Payload, RigLinkReport, SetPoint, Target, status,
};
use super::session_log::SessionLog;
use crate::control::{Controller, ParamSpec};
use crate::sim::closed_loop::Sample;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Contact force of one pad the host never asks for (N): at it the host acts ([`ContactAction`]).
pub const CONTACT_LIMIT_N: f64 = crate::sim::closed_loop::CONTACT_FORCE_LIMIT_N;

/// What the host does when a pad reaches the contact limit. The paper gives the limit, not the
/// response (docs/model.md, "The live rig's contact guard"): a choice, shown in the studio.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactAction {
    /// Send every SGP back to rest in 1 s, still enabled (the default: the force falls as the
    /// ring leaves the torso, and the session goes on).
    Retreat,
    /// An emergency stop: zero force at once; the actuators hold where they are.
    EmergencyStop,
}

/// The host's safety settings for a session.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiveOptions {
    /// Pad force that triggers the guard (N); never above [`CONTACT_LIMIT_N`].
    pub contact_limit_n: f64,
    pub on_contact_limit: ContactAction,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            contact_limit_n: CONTACT_LIMIT_N,
            on_contact_limit: ContactAction::Retreat,
        }
    }
}
/// Emergency-stop reasons (docs/protocol.md): the operator, the contact limit.
pub const STOP_OPERATOR: u8 = 0;
pub const STOP_LIMIT: u8 = 2;

/// The host's heartbeat period; the rig's watchdog trips after 50 ms without one.
pub const HEARTBEAT: Duration = Duration::from_millis(10);
/// With no telemetry for this long the stream counts as stopped (and a version-2 host opens a
/// new session: the rig may have restarted).
pub const STREAM_TIMEOUT: Duration = Duration::from_millis(250);
/// A version-2 host sends its Hello again this often until the rig answers.
pub const HELLO_PERIOD: Duration = Duration::from_millis(100);

pub use super::envelope::{clamp_target, clamp_target_to_stroke};

/// The rig's preset parameters of one controller, with `values` set on them; each value is
/// checked by the controller itself (the error names it and the SGP). The message carries every
/// parameter in the documented order (docs/protocol.md), so the rig gets a complete set.
pub fn gains_message(
    sgp: u8,
    controller: ControllerId,
    values: &[(String, f64)],
) -> Result<Gains, String> {
    if !(1..=3).contains(&sgp) {
        return Err(format!("SGP{sgp}: the rig has SGP1, SGP2 and SGP3"));
    }
    if controller == ControllerId::None {
        return Err("gains need a controller (IC or MRAIC)".into());
    }
    let params = rig_parameter_specs(controller, values)
        .map_err(|e| format!("SGP{sgp} {controller:?}: {e}"))?;
    let mut out = [0f32; GAIN_SLOTS];
    for (slot, name) in out.iter_mut().zip(gain_names(controller)) {
        if let Some(p) = params.iter().find(|p| p.name == name) {
            *slot = p.value as f32;
        }
    }
    Ok(Gains {
        sgp,
        controller,
        values: out,
    })
}

/// The parameters the rig's controller declares, at its presets with `values` set (what the
/// studio's gains widgets show for the rig).
pub fn rig_parameter_specs(
    controller: ControllerId,
    values: &[(String, f64)],
) -> Result<Vec<ParamSpec>, String> {
    let (mut ic, mut mraic) = preset_controllers(&parameter_geometry());
    let c: &mut dyn Controller = match controller {
        ControllerId::Ic => &mut ic,
        ControllerId::Mraic => &mut mraic,
        ControllerId::None => return Ok(Vec::new()),
    };
    for (name, v) in values {
        c.set_parameter(name, *v).map_err(|e| e.to_string())?;
    }
    Ok(c.parameters())
}

/// The most frames a session holds for whoever takes them ([`LiveSession::drain_frames`]):
/// 100 s of telemetry.
pub const FRAME_BACKLOG: usize = 100_000;

/// The latencies a session keeps (a minute of telemetry at 1 kHz; at most twice as many).
pub const LATENCY_HISTORY: usize = 60_000;

/// Append one latency, dropping the oldest down to [`LATENCY_HISTORY`] when twice as many are
/// held (amortised: one move of the kept ones per [`LATENCY_HISTORY`] messages).
fn push_latency(v: &mut Vec<f64>, x: f64) {
    if v.len() >= 2 * LATENCY_HISTORY {
        v.drain(..v.len() - LATENCY_HISTORY);
    }
    v.push(x);
}

/// What the session knows, shared between its thread and whoever shows it.
#[derive(Clone, Debug)]
pub struct LiveShared {
    /// The live frames not yet taken (at most [`FRAME_BACKLOG`]).
    pub frames: Vec<LiveFrame>,
    /// Frames dropped because nobody took them in time (the oldest first).
    pub frames_dropped: u64,
    /// The rig's gains acknowledgement in its last telemetry: gains messages applied and
    /// refused (counters wrapping at 256; docs/protocol.md "Gains").
    pub rig_gains: Option<(u8, u8)>,
    pub stats: LinkStats,
    /// Version 2: the session agreed with the rig (None until it answers the Hello). Commands
    /// given before it are sent when it is agreed (the last set-point, an emergency stop).
    pub session: Option<u64>,
    /// Whether this link is version 1 (`--insecure-v1`: unauthenticated).
    pub insecure: bool,
    /// The rig's own link counters, as it last reported them (version 2, every 100 ms): what it
    /// refused of what reached it (forged, replayed, another key, version 1).
    pub rig_link: Option<RigLinkReport>,
    /// Datagram arrival to updated frame (us), per accepted telemetry: the latest
    /// [`LATENCY_HISTORY`] to 2 x [`LATENCY_HISTORY`] of them (bounded however long the session).
    pub processing_us: Vec<f64>,
    /// Arrival of the last accepted telemetry.
    pub last_arrival: Option<Instant>,
    /// Arrivals of the latest accepted telemetry (at most 2000), for the message rate.
    pub recent_arrivals: std::collections::VecDeque<Instant>,
    pub started: Instant,
    /// The last set-point sent, as sent (clamped).
    pub wanted: SetPoint,
    /// Set-points sent (each one restarts the rig's plan, so the host's too).
    pub setpoints: u64,
    /// Set-points sent again because the rig reported its watchdog tripped (the host was late).
    pub rearms: u64,
    pub fk_failures: u64,
    /// Datagrams sent, and sends that failed.
    pub sent: u64,
    pub send_errors: u64,
    /// An emergency stop the host asked for and repeats until the rig reports it, and why
    /// ([`STOP_OPERATOR`], [`STOP_LIMIT`]).
    pub estop_requested: bool,
    pub estop_reason: u8,
    /// Emergency stops that came from the rig, and the reason byte of the last one.
    pub rig_estops: u64,
    pub rig_estop_reason: Option<u8>,
    /// Rig time (s) the host last acted because a pad reached the contact limit.
    pub contact_limit_at: Option<f64>,
    /// The guard's settings (see [`LiveSession::set_options`]).
    pub options: LiveOptions,
    /// A socket error that ended the session.
    pub error: Option<String>,
}

impl LiveShared {
    /// Seconds since the last telemetry, or since the session started when none came yet.
    pub fn silence(&self) -> Duration {
        self.last_arrival.unwrap_or(self.started).elapsed()
    }

    /// Whether telemetry stopped coming ([`STREAM_TIMEOUT`]).
    pub fn stream_stopped(&self) -> bool {
        self.silence() > STREAM_TIMEOUT
    }

    /// Accepted telemetry per second over the last second (wall clock: it falls to zero when
    /// the stream stops).
    pub fn rate_hz(&self) -> f64 {
        let now = Instant::now();
        let window = Duration::from_secs(1);
        let n = self
            .recent_arrivals
            .iter()
            .rev()
            .take_while(|&&a| now.duration_since(a) <= window)
            .count();
        // Young sessions: over the time they have had.
        let span = now.duration_since(self.started).min(window).as_secs_f64();
        if span <= 0.0 { 0.0 } else { n as f64 / span }
    }

    /// Everything but the history (frames, all but the last 1000 latencies): what a display
    /// copies at each drawn frame.
    pub fn summary(&self) -> LiveShared {
        LiveShared {
            frames: Vec::new(),
            processing_us: self.processing_us[self.processing_us.len().saturating_sub(1000)..]
                .to_vec(),
            recent_arrivals: self.recent_arrivals.clone(),
            error: self.error.clone(),
            // Everything else is plain values.
            ..*self
        }
    }

    /// Percentiles of arrival-to-frame latency over the last 1000 messages (us).
    pub fn latency_us(&self, q: f64) -> Option<f64> {
        let from = self.processing_us.len().saturating_sub(1000);
        let mut v = self.processing_us[from..].to_vec();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(v[((v.len() - 1) as f64 * q).round() as usize])
    }
}

/// The sending half: one sequence for every message, sent in the order numbered (an emergency
/// stop from one thread can never be numbered before a heartbeat sent after it by another).
struct Outbox {
    socket: UdpSocket,
    rig: SocketAddr,
    /// The counter and the tag (version 2) or the CRC framing (version 1).
    sealer: Sealer,
    /// The session to seal in (version 2), once agreed.
    session: Option<u64>,
    buf: [u8; MAX_DATAGRAM],
    /// The session's start: time zero of the host's timestamps.
    started: Instant,
    /// The session log (what was received and sent), when asked for; a failed write ends the
    /// log (not the session) and is kept in `log_error`.
    log: Option<SessionLog>,
    log_error: Option<String>,
}

impl Outbox {
    /// Seal and send; not paired yet (version 2) is `ErrorKind::NotConnected`.
    fn send(&mut self, payload: Payload) -> std::io::Result<()> {
        let timestamp_us = self.started.elapsed().as_micros() as u64;
        let n = self
            .sealer
            .seal(self.session, &payload, timestamp_us, &mut self.buf)
            .map_err(|e| {
                let kind = match e {
                    SealError::NotPaired => std::io::ErrorKind::NotConnected,
                    SealError::CounterExhausted => std::io::ErrorKind::Other,
                };
                std::io::Error::new(kind, e.to_string())
            })?;
        let r = self.socket.send_to(&self.buf[..n], self.rig).map(|_| ());
        if r.is_ok() && !matches!(payload, Payload::Hello { .. }) {
            let seq = self.sealer.sequence();
            self.logged(|log| log.command(Instant::now(), seq, &payload));
        }
        r
    }

    /// Write to the log, if there is one; on failure close it and keep why.
    fn logged(&mut self, write: impl FnOnce(&mut SessionLog) -> Result<(), String>) {
        if let Some(log) = &mut self.log
            && let Err(e) = write(log)
        {
            self.log_error = Some(format!("the session log stopped: {e}"));
            self.log = None;
        }
    }
}

/// Send through the outbox and count it (sent, or a failed send) in the session's state.
fn send_counted(
    outbox: &Mutex<Outbox>,
    shared: &Mutex<LiveShared>,
    payload: Payload,
) -> std::io::Result<()> {
    let r = lock(outbox).send(payload);
    let mut s = lock(shared);
    match &r {
        Ok(()) => s.sent += 1,
        // Not paired yet: nothing went out, and what matters is sent on pairing.
        Err(e) if e.kind() == std::io::ErrorKind::NotConnected => {}
        Err(_) => s.send_errors += 1,
    }
    r
}

/// Whether a send failed only because the session is not agreed yet.
fn not_paired(r: &std::io::Result<()>) -> bool {
    matches!(r, Err(e) if e.kind() == std::io::ErrorKind::NotConnected)
}

/// A live link to a rig, run on its own thread until [`LiveSession::finish`] (or drop, which
/// disables the rig first).
pub struct LiveSession {
    shared: Arc<Mutex<LiveShared>>,
    outbox: Arc<Mutex<Outbox>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    machine: RigMachine,
    pub rig: SocketAddr,
    pub local: SocketAddr,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while holding the lock leaves the data as it was; keep using it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl LiveSession {
    /// Bind `bind` (loopback by default in the front ends) and talk to the rig at `rig`.
    pub fn connect(
        bind: SocketAddr,
        rig: SocketAddr,
        security: Security,
        machine: RigMachine,
        wake: impl Fn() + Send + 'static,
    ) -> Result<Self, String> {
        let socket = UdpSocket::bind(bind).map_err(|e| format!("cannot bind {bind}: {e}"))?;
        Self::start(socket, rig, security, machine, wake)
    }

    /// Start on a bound socket, talking to a rig that is `machine` (its SGPs' geometry and rest
    /// poses, its pads' layout). Telemetry is accepted from `rig` only, and on a version-2 link
    /// (`security` a pairing key) only tagged under the key in the session the session's thread
    /// opens at once (Hello, repeated every 100 ms until the rig's Welcome). `wake` is called
    /// when new frames arrived (at most every 15 ms), e.g. to repaint a window.
    pub fn start(
        socket: UdpSocket,
        rig: SocketAddr,
        security: Security,
        machine: RigMachine,
        wake: impl Fn() + Send + 'static,
    ) -> Result<Self, String> {
        Self::start_logged(socket, rig, security, machine, wake, None)
    }

    /// [`LiveSession::connect`], with the session logged into `log_dir` as it happens
    /// ([`SessionLog`]: every telemetry message and every command, flushed every 0.5 s).
    pub fn connect_logged(
        bind: SocketAddr,
        rig: SocketAddr,
        security: Security,
        machine: RigMachine,
        wake: impl Fn() + Send + 'static,
        log_dir: &std::path::Path,
    ) -> Result<Self, String> {
        let socket = UdpSocket::bind(bind).map_err(|e| format!("cannot bind {bind}: {e}"))?;
        Self::start_logged(socket, rig, security, machine, wake, Some(log_dir))
    }

    /// [`LiveSession::start`], logged into `log_dir` when given.
    pub fn start_logged(
        socket: UdpSocket,
        rig: SocketAddr,
        security: Security,
        machine: RigMachine,
        wake: impl Fn() + Send + 'static,
        log_dir: Option<&std::path::Path>,
    ) -> Result<Self, String> {
        let local = socket.local_addr().map_err(|e| e.to_string())?;
        socket
            .set_read_timeout(Some(Duration::from_millis(1)))
            .map_err(|e| e.to_string())?;
        let sender = socket.try_clone().map_err(|e| e.to_string())?;
        let started = Instant::now();
        let log = log_dir
            .map(|dir| SessionLog::create(dir, started))
            .transpose()?;
        let rest = Target {
            pose: [0.0; 6],
            duration_s: 1.0,
        };
        let shared = Arc::new(Mutex::new(LiveShared {
            frames: Vec::with_capacity(4096),
            frames_dropped: 0,
            rig_gains: None,
            stats: LinkStats::default(),
            session: None,
            insecure: security.is_insecure(),
            rig_link: None,
            processing_us: Vec::with_capacity(4096),
            last_arrival: None,
            recent_arrivals: std::collections::VecDeque::with_capacity(2000),
            started,
            wanted: SetPoint {
                enable: false,
                controller: ControllerId::None,
                targets: [rest; 3],
                probe: false,
                coupled: false,
            },
            setpoints: 0,
            rearms: 0,
            fk_failures: 0,
            sent: 0,
            send_errors: 0,
            estop_requested: false,
            estop_reason: STOP_OPERATOR,
            rig_estops: 0,
            rig_estop_reason: None,
            contact_limit_at: None,
            options: LiveOptions::default(),
            error: None,
        }));
        let outbox = Arc::new(Mutex::new(Outbox {
            socket: sender,
            rig,
            sealer: Sealer::new(&security, Direction::HostToRig),
            session: None,
            buf: [0; MAX_DATAGRAM],
            started,
            log,
            log_error: None,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, outbox, stop) = (shared.clone(), outbox.clone(), stop.clone());
            let state = LiveState::new(machine.clone());
            let opener = Opener::new(&security, Role::Host);
            std::thread::Builder::new()
                .name("scolio-live".into())
                .spawn(move || {
                    link_loop(&socket, rig, opener, state, &shared, &outbox, &stop, &wake)
                })
                .map_err(|e| e.to_string())?
        };
        Ok(Self {
            shared,
            outbox,
            stop,
            thread: Some(thread),
            machine,
            rig,
            local,
        })
    }

    /// The machine the rig is.
    pub fn machine(&self) -> &RigMachine {
        &self.machine
    }

    fn send(&self, payload: Payload) -> Result<(), String> {
        send_counted(&self.outbox, &self.shared, payload)
            .map_err(|e| format!("cannot send to the rig at {}: {e}", self.rig))
    }

    /// Wait until the rig has answered the handshake (version 2; at once on version 1), or
    /// fail after `timeout` naming what to check.
    pub fn wait_paired(&self, timeout: Duration) -> Result<(), String> {
        let end = Instant::now() + timeout;
        loop {
            let (paired, error, stats) = {
                let s = lock(&self.shared);
                (s.insecure || s.session.is_some(), s.error.clone(), s.stats)
            };
            if let Some(e) = error {
                return Err(e);
            }
            if paired {
                return Ok(());
            }
            if Instant::now() >= end {
                let why = if stats.wrong_key > 0 {
                    format!(
                        "{} datagram(s) came tagged under another pairing key: the rig was \
                         paired with another key file",
                        stats.wrong_key
                    )
                } else if stats.bad_version > 0 {
                    "the rig speaks another protocol version (a version-1 rig needs \
                     --insecure-v1 on both ends)"
                        .to_string()
                } else {
                    "is it running, at this address, and paired with the same key file (a rig \
                     given another key stays silent)?"
                        .to_string()
                };
                return Err(format!(
                    "the rig at {} did not answer the pairing handshake within {:.1} s: {why}",
                    self.rig,
                    timeout.as_secs_f64()
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Enable or disable the rig with `controller` and `targets`, each clamped to the envelope
    /// (+-50 mm, +-20 deg, every limb inside its stroke) before it is sent. Returns what was sent.
    /// Enabling clears an emergency stop (on the rig as well). The probing motion and the
    /// coupling stay as they were ([`LiveSession::set_probe`], [`LiveSession::set_coupling`]).
    pub fn set_point(
        &self,
        enable: bool,
        controller: ControllerId,
        targets: &[Target; 3],
    ) -> Result<SetPoint, String> {
        let (probe, coupled) = {
            let w = lock(&self.shared).wanted;
            (w.probe, w.coupled)
        };
        self.send_set_point(SetPoint {
            enable,
            controller,
            targets: std::array::from_fn(|k| {
                let sgp = &self.machine.exoskeleton.sgps[k];
                clamp_target_to_stroke(sgp, &self.machine.rest_chi(k), &targets[k])
            }),
            probe,
            coupled,
        })
    }

    /// The coupled computed torque (docs/protocol.md "Set-point", byte 3) on or off from the
    /// next set-point on: nothing is sent now (a set-point restarts the rig's plan). Every
    /// set-point after carries it, the session's retreat and its end included.
    pub fn set_coupling(&self, on: bool) {
        lock(&self.shared).wanted.coupled = on;
    }

    /// The rings' probing motion on or off from the next set-point on, as
    /// [`LiveSession::set_coupling`]: nothing is sent now.
    pub fn probe_from_next(&self, on: bool) {
        lock(&self.shared).wanted.probe = on;
    }

    /// Switch the rings' probing motion on or off (docs/protocol.md "Set-point": 1 mm per ring
    /// at its own frequencies, ramped in and out over 0.5 s), for the torso's identification:
    /// the last set-point sent again with the probe's flag. Like any set-point it restarts the
    /// rig's plan from where the platforms are, so switch it while they hold.
    pub fn set_probe(&self, on: bool) -> Result<SetPoint, String> {
        let wanted = lock(&self.shared).wanted;
        self.send_set_point(SetPoint {
            probe: on,
            ..wanted
        })
    }

    fn send_set_point(&self, sp: SetPoint) -> Result<SetPoint, String> {
        let enable = sp.enable;
        {
            let mut s = lock(&self.shared);
            s.wanted = sp;
            s.setpoints += 1;
            if enable {
                s.estop_requested = false;
            }
        }
        // Before the session is agreed the set-point waits as `wanted`: the session's thread
        // sends it on pairing.
        let r = send_counted(&self.outbox, &self.shared, Payload::SetPoint(sp));
        if !not_paired(&r) {
            r.map_err(|e| format!("cannot send to the rig at {}: {e}", self.rig))?;
        }
        Ok(sp)
    }

    /// Send one SGP's controller parameters (the presets with `values` set), each checked by the
    /// controller before anything is sent: a refused value sends nothing.
    pub fn gains(
        &self,
        sgp: u8,
        controller: ControllerId,
        values: &[(String, f64)],
    ) -> Result<(), String> {
        let g = gains_message(sgp, controller, values)?;
        self.send(Payload::Gains(g))
    }

    /// Stop the rig now: sent at once, and repeated by the session's thread every 5 ms until the
    /// rig's telemetry reports it (a datagram may be lost). Only an enabling set-point clears it.
    pub fn emergency_stop(&self) -> Result<(), String> {
        {
            let mut s = lock(&self.shared);
            s.estop_requested = true;
            s.estop_reason = STOP_OPERATOR;
        }
        // Not paired yet: the session's thread sends it on pairing, before anything else.
        let r = send_counted(
            &self.outbox,
            &self.shared,
            Payload::EmergencyStop {
                reason: STOP_OPERATOR,
            },
        );
        if not_paired(&r) {
            return Ok(());
        }
        r.map_err(|e| format!("cannot send to the rig at {}: {e}", self.rig))
    }

    /// Change the contact guard: the limit is kept within (0, 70] N (a value outside, or not a
    /// number, is refused with the reason).
    pub fn set_options(&self, options: LiveOptions) -> Result<(), String> {
        let l = options.contact_limit_n;
        if !(l.is_finite() && l > 0.0 && l <= CONTACT_LIMIT_N) {
            return Err(format!(
                "contact limit {l} N is outside (0, {CONTACT_LIMIT_N}] N"
            ));
        }
        lock(&self.shared).options = options;
        Ok(())
    }

    /// Look at the session's state.
    pub fn with<R>(&self, f: impl FnOnce(&LiveShared) -> R) -> R {
        f(&lock(&self.shared))
    }

    /// Take the frames that arrived since the last call (a display that keeps its own copy);
    /// [`LiveSession::finish`] then hands over only the frames not taken.
    pub fn drain_frames(&self) -> Vec<LiveFrame> {
        std::mem::take(&mut lock(&self.shared).frames)
    }

    /// Why the session log stopped, if it did (the session goes on without it).
    pub fn log_error(&self) -> Option<String> {
        lock(&self.outbox).log_error.clone()
    }

    /// Disable the rig, stop the thread and hand over what the session recorded.
    pub fn finish(mut self) -> LiveRun {
        self.shutdown();
        {
            let mut o = lock(&self.outbox);
            o.logged(SessionLog::flush);
        }
        // The thread has ended: the recording is moved out, not copied.
        let mut s = lock(&self.shared);
        LiveRun {
            frames: std::mem::take(&mut s.frames),
            stats: s.stats,
            rig_link: s.rig_link,
            fk_failures: s.fk_failures,
            processing_us: std::mem::take(&mut s.processing_us),
            rearms: s.rearms,
            error: s.error.take(),
        }
    }

    fn shutdown(&mut self) {
        let Some(thread) = self.thread.take() else {
            return;
        };
        let sp = SetPoint {
            enable: false,
            ..lock(&self.shared).wanted
        };
        let _ = self.send(Payload::SetPoint(sp));
        self.stop.store(true, Ordering::Relaxed);
        let _ = thread.join();
    }
}

impl Drop for LiveSession {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The host's side of the link on its own thread: keeps the link alive (hellos, heartbeats, the
/// log's flush), opens what the rig sends, turns telemetry into frames, guards the contact limit,
/// and insists on an emergency stop or a re-arm until the rig's status shows it.
struct LinkLoop<'a> {
    socket: &'a UdpSocket,
    rig: SocketAddr,
    link: Opener,
    state: LiveState,
    shared: &'a Mutex<LiveShared>,
    outbox: &'a Mutex<Outbox>,
    /// The set-points taken into `state` so far.
    planned: u64,
    next_hello: Instant,
    next_beat: Instant,
    next_log_flush: Instant,
    last_rearm: Option<Instant>,
    last_estop: Option<Instant>,
}

/// What the host wanted when a telemetry message came.
#[derive(Clone, Copy)]
struct Wanted {
    set_point: SetPoint,
    estop_requested: bool,
    setpoints: u64,
    options: LiveOptions,
}

/// The session's thread: the handshake (version 2), receive and account, heartbeats, re-arm,
/// contact guard, e-stop repeat, until `stop`; `wake` (the display's repaint) at most every 15 ms.
#[allow(clippy::too_many_arguments)]
fn link_loop(
    socket: &UdpSocket,
    rig: SocketAddr,
    link: Opener,
    state: LiveState,
    shared: &Mutex<LiveShared>,
    outbox: &Mutex<Outbox>,
    stop: &AtomicBool,
    wake: &dyn Fn(),
) {
    let now = Instant::now();
    let mut l = LinkLoop {
        socket,
        rig,
        link,
        state,
        shared,
        outbox,
        planned: 0,
        next_hello: now,
        next_beat: now,
        next_log_flush: now,
        last_rearm: None,
        last_estop: None,
    };
    let mut buf = [0u8; 2048];
    let mut last_wake = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        l.keep_alive(Instant::now());
        let Some((n, from)) = l.receive(&mut buf) else {
            break;
        };
        if n == 0 {
            continue;
        }
        l.take(&buf[..n], from);
        if last_wake.elapsed() > Duration::from_millis(15) {
            wake();
            last_wake = Instant::now();
        }
    }
    wake();
}

impl LinkLoop<'_> {
    /// A failed send is counted; the watchdog and the repeats are what cover it.
    fn send(&self, payload: Payload) {
        let _ = send_counted(self.outbox, self.shared, payload);
    }

    /// Hellos, heartbeats and the log's flush, each when it is due.
    fn keep_alive(&mut self, now: Instant) {
        // Version 2: open a session, and open a new one when the stream stops (the rig may have
        // restarted and forgotten it); the session so far is kept until the rig answers.
        if self.link.authenticated()
            && now >= self.next_hello
            && (!self.link.paired() || lock(self.shared).stream_stopped())
        {
            if let Some(hello) = self.link.hello() {
                self.send(hello);
            }
            self.next_hello = now
                + if self.link.paired() {
                    STREAM_TIMEOUT
                } else {
                    HELLO_PERIOD
                };
        }
        if now >= self.next_beat && self.link.paired() {
            // A lost heartbeat is what the rig's watchdog is for.
            self.send(Payload::Heartbeat);
            self.next_beat = now + HEARTBEAT;
        }
        if now >= self.next_log_flush {
            // The log flushes itself as rows come; this covers a stream that stopped.
            lock(self.outbox).logged(SessionLog::flush);
            self.next_log_flush = now + Duration::from_secs_f64(super::session_log::FLUSH_S);
        }
    }

    /// The next datagram: its length and sender (length 0 when none came in the socket's
    /// timeout), or None when the socket failed (said in the shared state).
    fn receive(&self, buf: &mut [u8]) -> Option<(usize, SocketAddr)> {
        match self.socket.recv_from(buf) {
            Ok(r) => Some(r),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::ConnectionRefused
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Some((0, self.rig))
            }
            Err(e) => {
                lock(self.shared).error =
                    Some(format!("the link to the rig at {} failed: {e}", self.rig));
                None
            }
        }
    }

    /// One datagram: opened by the link (refused ones only counted), then acted on.
    fn take(&mut self, datagram: &[u8], from: SocketAddr) {
        let arrived = Instant::now();
        let received = self.link.receive(datagram, from == self.rig);
        let stats = self.link.stats;
        let Ok(msg) = received else {
            lock(self.shared).stats = stats;
            return;
        };
        let telemetry = match &msg.payload {
            Payload::Welcome { .. } => return self.welcomed(stats),
            Payload::LinkReport(r) => {
                let mut s = lock(self.shared);
                s.rig_link = Some(*r);
                s.stats = stats;
                return;
            }
            Payload::Telemetry(t) => {
                lock(self.outbox)
                    .logged(|log| log.telemetry(arrived, msg.sequence, msg.timestamp_us, t));
                *t
            }
            Payload::EmergencyStop { reason } => {
                let mut s = lock(self.shared);
                s.rig_estops += 1;
                s.rig_estop_reason = Some(*reason);
                s.stats = stats;
                return;
            }
            _ => {
                lock(self.shared).stats = stats;
                return;
            }
        };
        let wanted = {
            let s = lock(self.shared);
            Wanted {
                set_point: s.wanted,
                estop_requested: s.estop_requested,
                setpoints: s.setpoints,
                options: s.options,
            }
        };
        if wanted.setpoints != self.planned {
            self.planned = wanted.setpoints;
            self.state.set_targets(&wanted.set_point.targets);
            self.state.set_probe(wanted.set_point.probe);
        }
        let frame = self.state.update(msg.timestamp_us, &telemetry);
        let guard = self.publish(frame, &telemetry, &wanted, stats, arrived);
        self.guard(guard, &wanted.set_point);
        self.insist(telemetry.status, &wanted);
    }

    /// Paired: seal in the session from now on, and send what waited for it (an emergency stop
    /// before anything else, or the last set-point).
    fn welcomed(&mut self, stats: LinkStats) {
        lock(self.outbox).session = self.link.session();
        let (estop, reason, wanted, setpoints) = {
            let mut s = lock(self.shared);
            s.session = self.link.session();
            s.stats = stats;
            (s.estop_requested, s.estop_reason, s.wanted, s.setpoints)
        };
        if estop {
            self.send(Payload::EmergencyStop { reason });
            self.last_estop = Some(Instant::now());
        } else if setpoints > 0 {
            self.send(Payload::SetPoint(wanted));
        }
        self.send(Payload::Heartbeat);
        self.next_beat = Instant::now() + HEARTBEAT;
        self.next_hello = Instant::now() + STREAM_TIMEOUT;
    }

    /// The frame and the link's figures into the shared state (the oldest half of the frames
    /// dropped when nobody takes them); the contact guard's action, if a pad is at the limit.
    fn publish(
        &self,
        frame: Option<LiveFrame>,
        telemetry: &super::protocol::Telemetry,
        wanted: &Wanted,
        stats: LinkStats,
        arrived: Instant,
    ) -> Option<ContactAction> {
        let mut s = lock(self.shared);
        s.stats = stats;
        s.fk_failures = self.state.fk_failures;
        s.rig_gains = Some((telemetry.gains_applied, telemetry.gains_refused));
        let f = frame?;
        if s.frames.len() >= FRAME_BACKLOG {
            // Nobody took them (a display that fell behind): the oldest half goes (the
            // session log has every message).
            s.frames.drain(..FRAME_BACKLOG / 2);
            s.frames_dropped += (FRAME_BACKLOG / 2) as u64;
        }
        s.frames.push(f);
        s.last_arrival = Some(arrived);
        if s.recent_arrivals.len() == 2000 {
            s.recent_arrivals.pop_front();
        }
        s.recent_arrivals.push_back(arrived);
        push_latency(&mut s.processing_us, arrived.elapsed().as_secs_f64() * 1e6);
        // The contact guard: a pad at the limit while the rig is enabled towards somewhere
        // other than rest (retreat), or at all (stop, once).
        let peak = f.pad_n.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let options = wanted.options;
        let act = match options.on_contact_limit {
            ContactAction::Retreat => {
                wanted.set_point.enable
                    && wanted.set_point.targets.iter().any(|t| t.pose != [0.0; 6])
            }
            ContactAction::EmergencyStop => !wanted.estop_requested,
        };
        if peak >= options.contact_limit_n && act {
            s.contact_limit_at = Some(f.t);
            return Some(options.on_contact_limit);
        }
        None
    }

    /// The contact guard acts: an emergency stop, or back to rest with the probing motion off.
    fn guard(&mut self, action: Option<ContactAction>, wanted: &SetPoint) {
        match action {
            Some(ContactAction::EmergencyStop) => {
                {
                    let mut s = lock(self.shared);
                    s.estop_requested = true;
                    s.estop_reason = STOP_LIMIT;
                }
                self.send(Payload::EmergencyStop { reason: STOP_LIMIT });
                self.last_estop = Some(Instant::now());
            }
            Some(ContactAction::Retreat) => {
                let sp = SetPoint {
                    targets: [Target {
                        pose: [0.0; 6],
                        duration_s: 1.0,
                    }; 3],
                    probe: false,
                    ..*wanted
                };
                {
                    let mut s = lock(self.shared);
                    s.wanted = sp;
                    s.setpoints += 1;
                }
                self.send(Payload::SetPoint(sp));
            }
            None => {}
        }
    }

    /// Until the rig's status shows it: the emergency stop asked for, sent again (at most every
    /// 5 ms); after a tripped watchdog (it latches on the rig until a set-point), the host that
    /// is alive again says once more what it wants (at most every 20 ms), and counts it.
    fn insist(&mut self, st: u8, wanted: &Wanted) {
        if wanted.estop_requested
            && st & status::EMERGENCY_STOP == 0
            && self
                .last_estop
                .is_none_or(|at| at.elapsed() > Duration::from_millis(5))
        {
            let reason = lock(self.shared).estop_reason;
            self.send(Payload::EmergencyStop { reason });
            self.last_estop = Some(Instant::now());
        }
        if wanted.set_point.enable
            && !wanted.estop_requested
            && st & status::WATCHDOG_TRIPPED != 0
            && st & status::EMERGENCY_STOP == 0
            && self
                .last_rearm
                .is_none_or(|at| at.elapsed() > Duration::from_millis(20))
        {
            self.send(Payload::SetPoint(wanted.set_point));
            {
                let mut s = lock(self.shared);
                s.rearms += 1;
                s.setpoints += 1;
            }
            self.last_rearm = Some(Instant::now());
        }
    }
}

/// What a live session gave.
#[derive(Clone, Debug)]
pub struct LiveRun {
    pub frames: Vec<LiveFrame>,
    pub stats: LinkStats,
    /// The rig's link counters as it last reported them (version 2).
    pub rig_link: Option<RigLinkReport>,
    pub fk_failures: u64,
    /// Datagram arrival to updated frame, per accepted telemetry (us): the latest ones, as
    /// [`LiveShared::processing_us`] keeps them.
    pub processing_us: Vec<f64>,
    /// Set-points sent again because the rig reported its watchdog tripped (the host was late).
    pub rearms: u64,
    pub error: Option<String>,
}

impl LiveRun {
    /// SGP2's samples (the frames' `samples[1]`).
    pub fn samples(&self) -> Vec<Sample> {
        self.sgp_samples(1)
    }

    /// SGP k's samples (0-based), each with its own online impedance estimate.
    pub fn sgp_samples(&self, k: usize) -> Vec<Sample> {
        self.frames.iter().map(|f| f.samples[k]).collect()
    }
}

/// SGP k's (0-based) live samples as the outcome of a run, so the plots, the safety panel and
/// the recorder take it like a simulation's: the scenario is the rig's SGP k (its geometry, a
/// hold at its rest for the session's length, the contact limit), the desired impedance the
/// rig's IC presets.
pub fn outcome_of_live(
    samples: Vec<Sample>,
    rig: &str,
    machine: &RigMachine,
    k: usize,
    controller: ControllerId,
) -> crate::sim::request::RunOutcome {
    use crate::model::trajectory::{Segment, SegmentKind, Trajectory};
    let duration = samples.last().map_or(0.0, |s| s.t).max(1e-3);
    let trajectory = Trajectory::new(
        machine.rest_chi(k),
        vec![Segment {
            kind: SegmentKind::Hold,
            duration,
        }],
    )
    .expect("a hold is a valid trajectory");
    let scenario = crate::sim::closed_loop::Scenario::bare(
        format!("live rig at {rig}: SGP{}", k + 1),
        machine.exoskeleton.sgps[k].clone(),
        trajectory,
        machine.exoskeleton.rest[k],
    );
    let limit = scenario.contact_limit.max_force;
    crate::sim::request::RunOutcome {
        controller: format!("{controller:?} on the rig (SGP{})", k + 1),
        result: crate::sim::closed_loop::RunResult {
            samples,
            saturations: [0; 6],
            error: None,
            wall_time_s: duration,
            contact_limit_ticks: 0,
            contact_limit_first_s: None,
            contact_force_limit: limit,
            identified: Vec::new(),
        },
        scenario,
        reference: None,
        force_band: None,
        desired: crate::sim::runs::machine_ic_gains(),
    }
}

/// How long a front end waits for the rig to answer the pairing handshake.
pub const PAIRING_TIMEOUT: Duration = Duration::from_secs(3);

/// Talk to a rig that is `machine`, over `socket`, for `duration_s`: enable `controller` with
/// `targets` (clamped), keep it alive with heartbeats every 10 ms, turn its telemetry into
/// frames, and disable it at the end.
pub fn run_live_on(
    socket: UdpSocket,
    rig: SocketAddr,
    security: Security,
    machine: RigMachine,
    controller: ControllerId,
    targets: [Target; 3],
    duration_s: f64,
) -> Result<LiveRun, String> {
    let session = LiveSession::start(socket, rig, security, machine, || {})?;
    session.wait_paired(PAIRING_TIMEOUT)?;
    session.set_point(true, controller, &targets)?;
    std::thread::sleep(Duration::from_secs_f64(duration_s.max(0.0)));
    let run = session.finish();
    match &run.error {
        Some(e) => Err(e.clone()),
        None => Ok(run),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_latency_history_stays_bounded_and_keeps_the_newest() {
        let mut v = Vec::new();
        for k in 0..(7 * super::LATENCY_HISTORY) {
            super::push_latency(&mut v, k as f64);
            assert!(v.len() <= 2 * super::LATENCY_HISTORY);
        }
        assert_eq!(*v.last().unwrap(), (7 * super::LATENCY_HISTORY - 1) as f64);
        assert!(v.len() >= super::LATENCY_HISTORY);
        assert!(v.windows(2).all(|w| w[1] == w[0] + 1.0));
    }
}
