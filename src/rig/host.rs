//! The host's side of the live rig: commands clamped to the safety envelope before they are
//! sent, and telemetry turned into the same samples a simulation gives (forward kinematics from
//! the strokes, warm started; the transverse contact force from the pads; the Kalman impedance
//! estimate online), so the scene, the plots and the recorder work on live data unchanged.

use super::link::LinkStats;
use super::protocol::{
    ControllerId, MAX_DATAGRAM, Message, Payload, SetPoint, Target, Telemetry, encode,
};
use crate::control::kalman::{ImpedanceEstimator, KalmanSettings};
use crate::control::tracking_error;
use crate::model::kinematics::{FkOptions, forward_kinematics};
use crate::model::pose::{Pose, Vec6, twist_from_chi_rates};
use crate::model::sgp::Sgp;
use crate::model::trajectory::{PAPER_Q0, TrajectoryPoint};
use crate::sim::closed_loop::Sample;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// The host's envelope for targets: +-50 mm and +-20 deg about rest, a duration of at least 50 ms.
pub fn clamp_target(t: &Target) -> Target {
    let lim = |i: usize| if i < 3 { 0.05 } else { 20f32.to_radians() };
    Target {
        pose: std::array::from_fn(|i| {
            let v = t.pose[i];
            if v.is_finite() {
                v.clamp(-lim(i), lim(i))
            } else {
                0.0
            }
        }),
        duration_s: if t.duration_s.is_finite() {
            t.duration_s.max(0.05)
        } else {
            1.0
        },
    }
}

/// Telemetry to SGP2's state, tick by tick.
pub struct LiveState {
    sgp: Sgp,
    guess: Pose,
    kalman: ImpedanceEstimator,
    prev: Option<(u64, [f64; 6])>,
    /// The pose the rig holds SGP2 at when it has no other target (the samples' chi_d).
    pub target: Pose,
    pub fk_failures: u64,
}

impl Default for LiveState {
    fn default() -> Self {
        let rest = Pose::from_xyz_angles(&PAPER_Q0);
        Self {
            sgp: crate::io::sgp_toml::paper_sgp2(),
            guess: rest,
            kalman: ImpedanceEstimator::new(KalmanSettings::default()),
            prev: None,
            target: rest,
            fk_failures: 0,
        }
    }
}

impl LiveState {
    /// One telemetry message of the rig to one sample of SGP2 (the second six channels).
    pub fn update(&mut self, timestamp_us: u64, t: &Telemetry) -> Option<Sample> {
        let a = &self.sgp.actuator;
        let lengths: [f64; 6] =
            std::array::from_fn(|i| a.retracted_length[i] + t.stroke_mm[6 + i] as f64 * 1e-3);
        let pose = match forward_kinematics(&self.sgp, &lengths, &self.guess, &FkOptions::default())
        {
            Ok(s) => s.pose,
            Err(_) => {
                self.fk_failures += 1;
                return None;
            }
        };
        self.guess = pose;
        let chi = pose.to_xyz_angles();
        // Rates by the difference to the previous message (none for the first, or a clock that
        // did not advance).
        let (dt, rates) = match self.prev {
            Some((t0, c0)) if timestamp_us > t0 => {
                let dt = (timestamp_us - t0) as f64 * 1e-6;
                (dt, std::array::from_fn(|i| (chi[i] - c0[i]) / dt))
            }
            _ => (1e-3, [0.0; 6]),
        };
        self.prev = Some((timestamp_us, chi));
        let (twist, _) = twist_from_chi_rates(&chi, &rates, &[0.0; 6]);
        let pads: [f64; 6] = std::array::from_fn(|i| t.contact_n[6 + i] as f64);
        let f = super::pads::reconstruct(&pads);
        let fm = Vec6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
        let desired = TrajectoryPoint {
            t: timestamp_us as f64 * 1e-6,
            pose: self.target,
            twist: Default::default(),
            accel: Default::default(),
            chi: self.target.to_xyz_angles(),
            chi_d: [0.0; 6],
            chi_dd: [0.0; 6],
        };
        let (e, e_d) = tracking_error(&desired, &pose, &twist);
        self.kalman.update(&e, &e_d, &fm, dt);
        let (kal_md, kal_cd, kal_kd) = self.kalman.estimate();
        let max = a.max_force;
        Some(Sample {
            t: timestamp_us as f64 * 1e-6,
            chi_d: desired.chi,
            chi,
            twist,
            e,
            em: Vec6::zeros(),
            fe: fm,
            tau: std::array::from_fn(|i| t.duty_permille[6 + i] as f64 * 1e-3 * max),
            a_hat: Vec6::zeros(),
            b_hat: Vec6::zeros(),
            c_hat: Vec6::zeros(),
            kal_md,
            kal_cd,
            kal_kd,
            contact: f.norm() > 0.5,
            fm,
        })
    }
}

/// What a live session gave.
#[derive(Clone, Debug)]
pub struct LiveRun {
    pub samples: Vec<Sample>,
    pub stats: LinkStats,
    pub fk_failures: u64,
    /// Datagram arrival to updated state, per accepted telemetry (us).
    pub processing_us: Vec<f64>,
    pub last_status: Option<u8>,
    /// Set-points sent again because the rig reported its watchdog tripped (the host was late).
    pub rearms: u64,
}

/// Talk to a rig for `duration_s`: enable `controller` with `targets` (clamped), keep it alive
/// with heartbeats every 10 ms, turn its telemetry into samples, and disable it at the end.
pub fn run_live(
    bind: SocketAddr,
    rig: SocketAddr,
    controller: ControllerId,
    targets: [Target; 3],
    duration_s: f64,
) -> Result<LiveRun, String> {
    let socket = UdpSocket::bind(bind).map_err(|e| format!("cannot bind {bind}: {e}"))?;
    run_live_on(&socket, rig, controller, targets, duration_s)
}

/// [`run_live`] on a bound socket.
pub fn run_live_on(
    socket: &UdpSocket,
    rig: SocketAddr,
    controller: ControllerId,
    targets: [Target; 3],
    duration_s: f64,
) -> Result<LiveRun, String> {
    socket
        .set_read_timeout(Some(Duration::from_millis(1)))
        .map_err(|e| e.to_string())?;
    let mut out = [0u8; MAX_DATAGRAM];
    let mut seq = 0u32;
    let mut send = |payload: Payload, socket: &UdpSocket| {
        seq = seq.wrapping_add(1);
        let n = encode(
            &Message {
                sequence: seq,
                timestamp_us: 0,
                payload,
            },
            &mut out,
        );
        socket.send_to(&out[..n], rig).map(|_| ())
    };
    let setpoint = |enable| {
        Payload::SetPoint(SetPoint {
            enable,
            controller,
            targets: targets.map(|t| clamp_target(&t)),
        })
    };
    send(setpoint(true), socket).map_err(|e| format!("cannot send to the rig at {rig}: {e}"))?;
    let mut state = LiveState::default();
    let mut run = LiveRun {
        samples: Vec::with_capacity((duration_s * 1000.0) as usize + 100),
        stats: LinkStats::default(),
        fk_failures: 0,
        processing_us: Vec::with_capacity((duration_s * 1000.0) as usize + 100),
        last_status: None,
        rearms: 0,
    };
    let mut last_rearm: Option<Instant> = None;
    let mut buf = [0u8; 2048];
    let start = Instant::now();
    let mut next_beat = start + Duration::from_millis(10);
    while start.elapsed().as_secs_f64() < duration_s {
        if Instant::now() >= next_beat {
            // A lost heartbeat is what the rig's watchdog is for.
            let _ = send(Payload::Heartbeat, socket);
            next_beat += Duration::from_millis(10);
        }
        let Ok((n, from)) = socket.recv_from(&mut buf) else {
            continue;
        };
        let arrived = Instant::now();
        let Ok(msg) = run.stats.receive(&buf[..n], from == rig) else {
            continue;
        };
        if let Payload::Telemetry(t) = &msg.payload
            && let Some(s) = state.update(msg.timestamp_us, t)
        {
            run.samples.push(s);
            run.processing_us
                .push(arrived.elapsed().as_secs_f64() * 1e6);
            run.last_status = Some(t.status);
            // A tripped watchdog latches on the rig until a set-point: the host that is alive
            // again says once more what it wants (at most every 20 ms), and counts it.
            if t.status & super::protocol::status::WATCHDOG_TRIPPED != 0
                && t.status & super::protocol::status::EMERGENCY_STOP == 0
                && last_rearm.is_none_or(|at| at.elapsed() > Duration::from_millis(20))
            {
                let _ = send(setpoint(true), socket);
                run.rearms += 1;
                last_rearm = Some(Instant::now());
            }
        }
    }
    let _ = send(setpoint(false), socket);
    run.fk_failures = state.fk_failures;
    Ok(run)
}
