//! One treatment session on the rig, followed from the host: the set-point that ramps the SGPs
//! to their targets, the hold, the release back to rest, and what the rig's sensors read at the
//! end of the hold (averaged over its last [`HOLD_WINDOW_S`]), by the rig's own clock (the
//! telemetry's timestamps), so a slow host does not shorten the hold.

use super::host::LiveSession;
use super::live_state::LiveFrame;
use super::protocol::{CHANNELS, ControllerId, Target, status};
use crate::model::pose::Pose;
use std::time::{Duration, Instant};

/// The end of the hold the reading averages over (s of rig time): the pads' sensors are read
/// through a quantised curve, the strokes through a 12-bit converter.
pub const HOLD_WINDOW_S: f64 = 0.5;
/// With no telemetry for this long the session is abandoned (wall time).
pub const SILENCE_LIMIT: Duration = Duration::from_secs(1);

/// A session's times (s), and whether it probes the torso.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionTimes {
    pub ramp_s: f64,
    pub hold_s: f64,
    pub release_s: f64,
    /// The rings' probing motion (docs/protocol.md "Set-point") through the ramp and the hold,
    /// for the torso's identification at the hold: switched off [`PROBE_STOP_BEFORE_S`] before
    /// the hold's reading, so that the reading sees the rings at rest on their targets.
    pub probe: bool,
}

/// A probing session switches the probe off this long before the hold's reading starts (s of
/// rig time): its 0.5 s ramp-out, the set-point's restart ([`PROBE_SETTLE_S`]) and the rings'
/// settling.
pub const PROBE_STOP_BEFORE_S: f64 = 1.0;
/// The set-point that switches the probe off sends the rings to their targets from where they
/// are in this long (s): they are there but for the probe's 1 mm.
pub const PROBE_SETTLE_S: f64 = 0.25;
/// A probing session's hold probes at least this long (s).
pub const MIN_PROBE_S: f64 = 2.0;

/// What the rig read over the last [`HOLD_WINDOW_S`] of the hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldReading {
    /// The rig's timestamp of the window's last frame (us).
    pub rig_time_us: u64,
    /// Each SGP's pose ({B_k} in {A_k}, from the strokes), the window's mean.
    pub poses: [Pose; 3],
    /// Each pad's force (N, + pushing into the torso), the window's mean.
    pub pad_n: [f64; CHANNELS],
    pub frames: usize,
}

/// A session as the host followed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionOutcome {
    pub hold: HoldReading,
    /// The targets the envelope changed (status TARGET_CLAMPED, or the host's own clamp).
    pub clamped: bool,
    /// The largest pad force and actuator force over the session (N).
    pub peak_pad_n: f64,
    pub peak_actuator_n: f64,
    /// Telemetry messages with the rig's LIMIT_REACHED bit.
    pub limit_frames: u64,
    pub frames: u64,
}

/// The set-point targets that send `machine`'s SGPs to `poses` (each {B_k} in {A_k}): each an
/// offset from the SGP's rest, reached in `duration_s`.
pub fn targets_to(
    machine: &super::envelope::RigMachine,
    poses: &[Pose; 3],
    duration_s: f64,
) -> [Target; 3] {
    std::array::from_fn(|k| {
        let (to, rest) = (poses[k].to_xyz_angles(), machine.rest_chi(k));
        Target {
            pose: std::array::from_fn(|i| (to[i] - rest[i]) as f32),
            duration_s: duration_s as f32,
        }
    })
}

/// The hold's last HOLD_WINDOW_S: the sums of the rings' poses and the pads' forces.
#[derive(Default)]
struct Window {
    chi: [[f64; 6]; 3],
    pad: [f64; CHANNELS],
    n: usize,
    last_us: u64,
}

impl Window {
    fn add(&mut self, f: &LiveFrame) {
        for (sum, pose) in self.chi.iter_mut().zip(&f.poses) {
            for (s, c) in sum.iter_mut().zip(pose.to_xyz_angles()) {
                *s += c;
            }
        }
        for (s, p) in self.pad.iter_mut().zip(f.pad_n) {
            *s += p;
        }
        self.n += 1;
        self.last_us = f.rig_time_us;
    }

    /// The window's means; an error where no telemetry came in it.
    fn reading(&self) -> Result<HoldReading, String> {
        if self.n == 0 {
            return Err("no telemetry came in the hold's last half second".into());
        }
        let n = self.n as f64;
        Ok(HoldReading {
            rig_time_us: self.last_us,
            poses: std::array::from_fn(|k| Pose::from_xyz_angles(&self.chi[k].map(|v| v / n))),
            pad_n: self.pad.map(|v| v / n),
            frames: self.n,
        })
    }
}

impl SessionOutcome {
    /// A frame's share of the session's peaks and counts (`released`: the targets' clamp
    /// counts only before the release).
    fn count(&mut self, f: &LiveFrame, released: bool) {
        self.frames += 1;
        self.clamped |= f.status & status::TARGET_CLAMPED != 0 && !released;
        self.limit_frames += u64::from(f.status & status::LIMIT_REACHED != 0);
        self.peak_pad_n = f.pad_n.iter().fold(self.peak_pad_n, |m, v| m.max(v.abs()));
        self.peak_actuator_n = f
            .actuator_n
            .iter()
            .fold(self.peak_actuator_n, |m, v| m.max(v.abs()));
    }
}

impl SessionTimes {
    /// Every time positive, the hold at least the window its reading averages over, and, to
    /// probe, long enough for the probe and its stop before the reading: what
    /// [`run_session`] refuses before it sends anything.
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [
            ("ramp", self.ramp_s),
            ("hold", self.hold_s),
            ("release", self.release_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("the session's {name} time {v} s must be positive"));
            }
        }
        if self.hold_s < HOLD_WINDOW_S {
            return Err(format!(
                "the session's hold {} s is shorter than the {HOLD_WINDOW_S} s its reading averages over",
                self.hold_s
            ));
        }
        let probing = HOLD_WINDOW_S + PROBE_STOP_BEFORE_S + MIN_PROBE_S;
        if self.probe && self.hold_s < probing {
            return Err(format!(
                "the session's hold {} s is too short to probe the torso: it needs {probing} s ({MIN_PROBE_S} s probing, {PROBE_STOP_BEFORE_S} s for the probe to stop, the reading's {HOLD_WINDOW_S} s)",
                self.hold_s
            ));
        }
        Ok(())
    }
}

/// Send `targets` (each an offset from its SGP's rest, reached in `times.ramp_s`) with
/// `controller`, follow the hold, then send every SGP back to rest in `times.release_s` and
/// follow that; with `times.probe`, the rings probe the torso through the ramp and the hold
/// until [`PROBE_STOP_BEFORE_S`] before its reading. `on_frames` sees every frame as it comes (a recorder, a plot); its error ends
/// the session. An emergency stop (the rig's or the host's), a silent rig or a lost link ends
/// it with an error saying which; the caller's [`LiveSession::finish`] then disables the rig.
pub fn run_session(
    session: &LiveSession,
    controller: ControllerId,
    targets: &[Target; 3],
    times: SessionTimes,
    mut on_frames: impl FnMut(&[LiveFrame]) -> Result<(), String>,
) -> Result<SessionOutcome, String> {
    times.check()?;
    let to: [Target; 3] = std::array::from_fn(|k| Target {
        duration_s: times.ramp_s as f32,
        ..targets[k]
    });
    session.probe_from_next(times.probe);
    let sent = session.set_point(true, controller, &to)?;
    let mut out = SessionOutcome {
        hold: HoldReading {
            rig_time_us: 0,
            poses: [Pose::identity(); 3],
            pad_n: [0.0; CHANNELS],
            frames: 0,
        },
        clamped: (0..3).any(|k| sent.targets[k].pose != to[k].pose),
        peak_pad_n: 0.0,
        peak_actuator_n: 0.0,
        limit_frames: 0,
        frames: 0,
    };
    // The session's clock starts at the first telemetry after the set-point went.
    let _ = session.drain_frames();
    let mut start_us: Option<u64> = None;
    let hold_end = ((times.ramp_s + times.hold_s) * 1e6) as u64;
    let release_end = hold_end + (times.release_s * 1e6) as u64;
    let window_from = hold_end - (HOLD_WINDOW_S * 1e6) as u64;
    let probe_end = window_from - (PROBE_STOP_BEFORE_S * 1e6) as u64;
    let mut probing = times.probe;
    let mut window = Window::default();
    let mut released = false;
    let mut heard = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(5));
        let frames = session.drain_frames();
        let (error, guard) = session.with(|s| (s.error.clone(), s.contact_limit_at));
        if let Some(e) = error {
            return Err(format!("the link to the rig failed: {e}"));
        }
        // The host's contact guard acted (a pad at its limit): the rig was sent back to rest or
        // stopped, and what it holds now is not the session's.
        if let Some(t) = guard {
            return Err(format!(
                "a pad reached the contact limit at {t:.2} s of the link: the host's contact \
                 guard took the rig off the session (docs/protocol.md \"The host's duties\")"
            ));
        }
        if frames.is_empty() {
            if heard.elapsed() > SILENCE_LIMIT {
                return Err(format!(
                    "the rig at {} sent no telemetry for {:.1} s",
                    session.rig,
                    SILENCE_LIMIT.as_secs_f64()
                ));
            }
            continue;
        }
        heard = Instant::now();
        on_frames(&frames)?;
        for f in &frames {
            let t0 = *start_us.get_or_insert(f.rig_time_us);
            let t = f.rig_time_us.saturating_sub(t0);
            out.count(f, released);
            if f.status & status::EMERGENCY_STOP != 0 {
                return Err(format!(
                    "the rig reports an emergency stop {:.2} s into the session: it is stopped \
                     where it was (no release sent)",
                    t as f64 * 1e-6
                ));
            }
            if probing && t >= probe_end {
                session.probe_from_next(false);
                let settle = to.map(|x| Target {
                    duration_s: PROBE_SETTLE_S as f32,
                    ..x
                });
                session.set_point(true, controller, &settle)?;
                probing = false;
            }
            if (window_from..=hold_end).contains(&t) && !released {
                window.add(f);
            }
            if t >= hold_end && !released {
                out.hold = window.reading()?;
                session.set_point(true, controller, &[Target::rest(times.release_s as f32); 3])?;
                released = true;
            }
            if released && t >= release_end {
                return Ok(out);
            }
        }
    }
}
