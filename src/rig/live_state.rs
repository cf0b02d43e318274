//! Telemetry to live frames, message by message: forward kinematics of all three SGPs from the
//! strokes (each SGP's own geometry, warm started), actuator forces from the duty cycles, each
//! ring's wrench from its six pads (their layout in the rig's machine), and each SGP as the same
//! sample a simulation gives, with its own Kalman estimate of the impedance it realises
//! (eqs 25-30) updated online, and the torso identified at each ring (`control::identify`, on
//! the ring's motion in {H} from the strokes and its wrench from its pads). No sockets.

use super::envelope::{RigMachine, hold_at, setpoint_plan};
use super::protocol::{CHANNELS, ControllerId, Target, Telemetry};
use crate::control::identify::{IdentifySettings, RingsIdentifier, TorsoEstimate};
use crate::control::kalman::{ImpedanceEstimator, KalmanSettings};
use crate::control::tracking_error;
use crate::model::kinematics::{FkOptions, forward_kinematics};
use crate::model::pose::{Pose, Vec6, twist_from_chi_rates};
use crate::model::trajectory::{Trajectory, TrajectoryPoint};
use crate::sim::closed_loop::Sample;

/// One telemetry message as the host sees it: the three SGPs, each also as a simulation sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiveFrame {
    /// Seconds since the session's first telemetry (the rig's clock).
    pub t: f64,
    /// The rig's timestamp of the message (us).
    pub rig_time_us: u64,
    /// Platform pose of each SGP in its base, by forward kinematics from the strokes.
    pub poses: [Pose; 3],
    /// Where each SGP is to be now: the rig's plan towards the last set-point's target (the
    /// ghost).
    pub desired: [Pose; 3],
    pub stroke_mm: [f64; CHANNELS],
    /// Actuator force from the duty cycle (N), + extending.
    pub actuator_n: [f64; CHANNELS],
    /// Each pad's force along its push direction (N, + pushing into the torso).
    pub pad_n: [f64; CHANNELS],
    /// The wrench each moving ring exerts on the torso, from its six pads, at O_Bk in {A_k}.
    pub wrench: [Vec6; 3],
    pub status: u8,
    pub controller: ControllerId,
    /// Each SGP as a simulation's sample (plots), with its own Kalman estimate.
    pub samples: [Sample; 3],
    /// The torso identified at each ring (T11, T7, T4), in {H}: stiffness, damping, rest pose
    /// and excitation per axis; as of the last of every [`ESTIMATE_EVERY`] messages (at most
    /// 9 ms old at 1 kHz), the identification having taken every message.
    pub identified: [TorsoEstimate; 3],
    /// The rings' probing motion is on (as the host last asked for it).
    pub probe: bool,
}

/// How often (in messages) a frame's identification estimate is computed again: every 10 ms at
/// the rig's 1 kHz, the rate of the recorder's plots and faster than the studio draws.
pub const ESTIMATE_EVERY: u32 = 10;

/// Telemetry to live frames, message by message.
pub struct LiveState {
    machine: RigMachine,
    guess: [Pose; 3],
    kalman: [ImpedanceEstimator; 3],
    prev: Option<(u64, [[f64; 6]; 3])>,
    /// The rig's timestamp of the first message (time zero of the frames).
    t0_us: Option<u64>,
    /// What each SGP is to follow, as the rig plans it: a quintic from the pose it has when a
    /// set-point arrives to the set-point's target in its time, then a hold (the software rig's
    /// plan, `RigSim::apply`); before any set-point, a hold at rest.
    plans: [Trajectory; 3],
    /// When (s, frame time) the plans started.
    since: f64,
    /// Targets of a set-point sent but not yet planned (planned at the next message, from the
    /// poses it reports).
    pending: Option<[Target; 3]>,
    pub fk_failures: u64,
    identifier: RingsIdentifier,
    /// The identification's estimate as the frames give it, and the messages since it was
    /// computed ([`ESTIMATE_EVERY`]).
    identified: [TorsoEstimate; 3],
    estimate_age: u32,
    /// Each ring's pose as identified (position, rotation from rest in {H}) at the previous
    /// message, for its rate.
    prev_rings: Option<[[f64; 6]; 3]>,
    /// The probing motion as the rig runs it (switched by the set-points sent), and the switch
    /// not yet applied (at the next message, as the targets).
    probe: crate::sim::machine_loop::ProbeSwitch,
    probe_pending: Option<bool>,
    /// Each SGP's base and each ring at the machine's rest, in {H}, and the rings' probes: the
    /// machine's, fixed for the session.
    base_rest: [Pose; 3],
    ring_rest: [Pose; 4],
    probes: [crate::sim::closed_loop::Probe; 3],
}

impl Default for LiveState {
    /// The shipped patient's machine (what the software rig emulates by default).
    fn default() -> Self {
        Self::new(RigMachine::shipped())
    }
}

impl LiveState {
    /// Telemetry of a rig that is `machine`.
    pub fn new(machine: RigMachine) -> Self {
        Self {
            guess: machine.exoskeleton.rest,
            kalman: std::array::from_fn(|_| ImpedanceEstimator::new(KalmanSettings::default())),
            prev: None,
            t0_us: None,
            plans: std::array::from_fn(|k| hold_at(machine.rest_chi(k))),
            since: 0.0,
            pending: None,
            fk_failures: 0,
            // Each ring's fit corrected for its level's inertia at the probe's frequencies, from
            // the machine's torso (a torso with no impedance at rest, whose levels are not held,
            // has no correction to give: its fits are left as they read).
            identifier: crate::sim::machine_loop::rings_identifier(
                IdentifySettings::rings(),
                Some(&machine.torso),
                Some(&crate::sim::machine_loop::machine_default_probe()),
                &machine.torso.ring_rest,
            )
            .or_else(|_| RingsIdentifier::new(IdentifySettings::rings()))
            .expect("the default identification settings are valid"),
            prev_rings: None,
            identified: Default::default(),
            estimate_age: 0,
            probe: Default::default(),
            probe_pending: None,
            base_rest: crate::sim::machine_loop::base_rest(&machine.exoskeleton),
            ring_rest: machine.exoskeleton.ring_poses(&machine.exoskeleton.rest),
            probes: crate::sim::machine_loop::machine_default_probe(),
            machine,
        }
    }

    /// The probing motion was switched on or off by the set-point just sent: from the next
    /// message on, the desired poses carry it as the rig adds it.
    pub fn set_probe(&mut self, on: bool) {
        self.probe_pending = Some(on);
    }

    pub fn machine(&self) -> &RigMachine {
        &self.machine
    }

    /// The identification's estimate for this message's frame: computed again every
    /// [`ESTIMATE_EVERY`] messages (its excitation measures invert a matrix per axis and ring,
    /// the largest part of a message's work), the one before in between. The identification
    /// itself takes every message.
    fn identified_every(&mut self) -> [TorsoEstimate; 3] {
        if self.estimate_age == 0 {
            self.identified = self.identifier.estimate();
        }
        self.estimate_age = (self.estimate_age + 1) % ESTIMATE_EVERY;
        self.identified
    }

    /// The identification's estimate after the last message, computed now.
    pub fn identified_now(&self) -> [TorsoEstimate; 3] {
        self.identifier.estimate()
    }

    /// Every SGP holds at the frame time `t` (s): the rig's plan towards the last set-point has
    /// reached its target (or no set-point has come yet), so the desired poses stand still.
    pub fn holding(&self, t: f64) -> bool {
        self.pending.is_none()
            && self
                .plans
                .iter()
                .all(|p| p.sample(t - self.since).chi_d.iter().all(|v| *v == 0.0))
    }

    /// A set-point was sent with these (clamped) targets: from the next message on, the desired
    /// poses follow the rig's plan towards them (the ghost, and SGP2's tracking error for the
    /// impedance estimate).
    pub fn set_targets(&mut self, targets: &[Target; 3]) {
        self.pending = Some(*targets);
    }

    fn plan(&mut self, poses: &[Pose; 3], t: f64) {
        let Some(targets) = self.pending.take() else {
            return;
        };
        for (k, target) in targets.iter().enumerate() {
            let from = poses[k].to_xyz_angles();
            self.plans[k] = setpoint_plan(&self.machine.rest_chi(k), from, target)
                .unwrap_or_else(|_| hold_at(from));
        }
        self.since = t;
        // The identification's correction for the levels' inertia, at where the rings will hold
        // (the pads in contact there may not be the rest's); kept as it was where the machine's
        // torso has no impedance there.
        let end: [Pose; 3] = std::array::from_fn(|k| {
            Pose::from_xyz_angles(&self.plans[k].sample(self.plans[k].duration()).chi)
        });
        let rings = self.machine.exoskeleton.ring_poses(&end);
        if self.identifier.settings().level_inertia
            && let Ok(inertia) = crate::sim::machine_loop::probe_level_inertia(
                &self.machine.torso,
                &self.probes,
                &[rings[1], rings[2], rings[3]],
            )
        {
            self.identifier.set_level_inertia(inertia);
        }
    }

    /// One telemetry message to one live frame; `None` (and counted) when a pose cannot be
    /// solved from the strokes.
    pub fn update(&mut self, timestamp_us: u64, t: &Telemetry) -> Option<LiveFrame> {
        let mut poses = self.guess;
        for (k, pose) in poses.iter_mut().enumerate() {
            let sgp = &self.machine.exoskeleton.sgps[k];
            let lengths: [f64; 6] = std::array::from_fn(|i| {
                sgp.actuator.retracted_length[i] + t.stroke_mm[6 * k + i] as f64 * 1e-3
            });
            match forward_kinematics(sgp, &lengths, &self.guess[k], &FkOptions::default()) {
                Ok(s) => *pose = s.pose,
                Err(_) => {
                    self.fk_failures += 1;
                    return None;
                }
            }
        }
        self.guess = poses;
        let chi: [[f64; 6]; 3] = poses.map(|p| p.to_xyz_angles());
        // Rates by the difference to the previous message (none for the first, or a clock that
        // did not advance).
        let (dt, rates) = match self.prev {
            Some((t0, c0)) if timestamp_us > t0 => {
                let dt = (timestamp_us - t0) as f64 * 1e-6;
                let r: [[f64; 6]; 3] =
                    std::array::from_fn(|k| std::array::from_fn(|i| (chi[k][i] - c0[k][i]) / dt));
                (dt, r)
            }
            _ => (1e-3, [[0.0; 6]; 3]),
        };
        self.prev = Some((timestamp_us, chi));
        let t0 = *self.t0_us.get_or_insert(timestamp_us);
        let t_s = timestamp_us.saturating_sub(t0) as f64 * 1e-6;
        self.plan(&poses, t_s);
        if let Some(on) = self.probe_pending.take() {
            self.probe.set(on, t_s);
        }
        let probe = self.probe.offsets(&self.probes, t_s);
        let desired: [TrajectoryPoint; 3] = std::array::from_fn(|k| {
            let mut d = self.plans[k].sample(t_s - self.since);
            if let Some(q) = &probe {
                crate::sim::machine_loop::add_ring_probe(&mut d, k, q, &self.base_rest[k]);
            }
            d
        });
        let pad_n: [f64; CHANNELS] = std::array::from_fn(|i| t.contact_n[i] as f64);
        let (rings, on_torso) = self.machine.rings_wrench(&poses, &pad_n);
        let wrench = super::envelope::in_base_frames(&self.machine.exoskeleton, &rings, &on_torso);
        self.identify(&rings, &on_torso, dt);
        let sgps = &self.machine.exoskeleton.sgps;
        let actuator_n: [f64; CHANNELS] = std::array::from_fn(|i| {
            t.duty_permille[i] as f64 * 1e-3 * sgps[i / 6].actuator.max_force
        });
        let mut samples = [None; 3];
        for k in 0..3 {
            let (twist, _) = twist_from_chi_rates(&chi[k], &rates[k], &[0.0; 6]);
            let fm = wrench[k];
            let (e, e_d) = tracking_error(&desired[k], &poses[k], &twist);
            self.kalman[k].update(&e, &e_d, &fm, dt);
            let (kal_md, kal_cd, kal_kd) = self.kalman[k].estimate();
            samples[k] = Some(Sample {
                t: t_s,
                chi_d: desired[k].chi,
                chi: chi[k],
                twist,
                e,
                em: Vec6::zeros(),
                fe: fm,
                tau: std::array::from_fn(|i| actuator_n[6 * k + i]),
                a_hat: Vec6::zeros(),
                b_hat: Vec6::zeros(),
                c_hat: Vec6::zeros(),
                kal_md,
                kal_cd,
                kal_kd,
                contact: pad_n[6 * k..6 * k + 6].iter().any(|f| f.abs() > 0.5),
                fm,
                // The rig's controllers' stiffness and tank are not in its telemetry.
                kd: Vec6::zeros(),
                tank_j: 0.0,
            });
        }
        let samples = samples.map(|s| s.expect("every SGP sampled"));
        Some(LiveFrame {
            t: t_s,
            rig_time_us: timestamp_us,
            poses,
            desired: desired.map(|d| d.pose),
            stroke_mm: std::array::from_fn(|i| t.stroke_mm[i] as f64),
            actuator_n,
            pad_n,
            wrench,
            status: t.status,
            controller: t.controller,
            samples,
            identified: self.identified_every(),
            probe: self.probe.is_on(),
        })
    }

    /// Each ring's identification: its pose in {H} from the three SGPs' (the strokes), its rate
    /// by the difference to the previous message, its pads' wrench `on_torso` in {H}.
    fn identify(&mut self, rings: &[Pose; 4], on_torso: &[Vec6; 3], dt: f64) {
        let chi: [[f64; 6]; 3] = std::array::from_fn(|k| {
            crate::sim::machine_loop::ring_chi(&rings[k + 1], &self.ring_rest[k + 1])
        });
        let rate: [Vec6; 3] = match self.prev_rings {
            Some(prev) => {
                std::array::from_fn(|k| Vec6::from_fn(|i, _| (chi[k][i] - prev[k][i]) / dt))
            }
            None => [Vec6::zeros(); 3],
        };
        self.prev_rings = Some(chi);
        self.identifier.update(&chi, &rate, on_torso, dt);
    }
}
