//! The software rig: what the real rig's real-time controller does, tick by tick. The plant is
//! the whole machine (`RigMachine`: three SGPs in series, each with its own geometry, RK4 of the
//! coupled machine and the coupled torso its 18 pads press on), one controller per SGP (IC or
//! MRAIC, as commanded) seeing its SGP's pose and the wrench its pads measure; sensors quantised
//! as the rig's (12-bit potentiometer strokes, pad forces through the FSR curve); actuator
//! limits and strokes; the watchdog and the emergency stop. `RigSim::tick` is pure (no sockets,
//! no clock); `run` drives it at 1 kHz over UDP.

pub use super::auth::Security;
use super::auth::{Direction, Sealer};
use super::calibration::Calibration;
pub use super::envelope::{RigMachine, gain_names, preset_controllers};
use super::link::{Opener, Role};
use super::protocol::{CHANNELS, ControllerId, MAX_DATAGRAM, Message, Payload, Telemetry, status};
use crate::control::impedance::ImpedanceController;
use crate::control::mraic::MraicController;
use crate::control::{ControlInput, Controller};
use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::chain_motion;
use crate::model::machine_integrator::{MachineSimState, rk4_step, torso_step};
use crate::model::pose::{Accel, Pose, Twist, Vec6};
use crate::model::trajectory::Trajectory;
use crate::sim::noise::SplitMix64;

/// The watchdog: with no valid set-point or heartbeat for this long, the actuators ramp to zero.
pub const WATCHDOG_US: u64 = 50_000;
/// How long the ramp to zero force takes.
pub const RAMP_US: u64 = 8_000;
pub const TICK_US: u64 = 1_000;
/// A pad force the rig reports as over the contact limit (N): the status bit LIMIT_REACHED.
const PAD_LIMIT_N: f64 = crate::sim::closed_loop::CONTACT_FORCE_LIMIT_N;

/// Sensor faults on demand.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorFaults {
    /// This potentiometer channel keeps its last reading.
    pub frozen_stroke: Option<usize>,
    /// This channel gets uniform noise of this amplitude (mm).
    pub noisy_stroke: Option<(usize, f64)>,
}

/// One SGP's controllers and what it follows.
struct Unit {
    ic: ImpedanceController,
    mraic: MraicController,
    trajectory: Trajectory,
    /// When (rig time, s) the trajectory started.
    since: f64,
}

/// The rig's state and its real-time loop body.
pub struct RigSim {
    machine: RigMachine,
    /// The true state of the machine and the torso.
    state: MachineSimState,
    units: [Unit; 3],
    /// The forces the actuators apply (N), per SGP.
    tau: [[f64; 6]; 3],
    /// The pads' readings (N) the controllers take at the next tick (the last telemetry's).
    pad_reading: [f64; CHANNELS],
    pub calibration: Calibration,
    pub faults: SensorFaults,
    pub enabled: bool,
    pub controller: ControllerId,
    pub estop: bool,
    /// The watchdog's period in rig time (us): [`WATCHDOG_US`], or that many wall
    /// microseconds on an accelerated rig ([`run`] faster than real time).
    pub watchdog_us: u64,
    pub watchdog_tripped: bool,
    /// The last set-point's targets were changed by the envelope (status TARGET_CLAMPED).
    pub target_clamped: bool,
    /// Gains messages applied and refused (the telemetry's acknowledgement, wrapping).
    pub gains_applied: u8,
    pub gains_refused: u8,
    /// Rig time (us).
    pub now_us: u64,
    last_command_us: u64,
    /// Force scale while ramping down (1 = full).
    ramp: f64,
    frozen: [Option<u16>; CHANNELS],
    rng: SplitMix64,
    /// The rig's own record of the true platform poses (each {B_k} in {A_k}), for comparison
    /// with what a host sees.
    pub truth: [Pose; 3],
    /// True actuator strokes (mm) of the last tick.
    pub true_stroke_mm: [f64; CHANNELS],
    /// True pad forces (N, + pushing into the torso) of the last tick.
    pub true_pad_n: [f64; CHANNELS],
    /// The rings' probing motion (set-point byte 2), switched on and off by set-points; the
    /// probes it runs and each SGP's base at rest (built once).
    pub probe: crate::sim::machine_loop::ProbeSwitch,
    /// The coupled computed torque on (the last set-point's byte 3) and its model: the rig's
    /// own machine, each SGP's true model.
    pub coupled: bool,
    coupled_model: crate::sim::machine_loop::CoupledModel,
    probes: [crate::sim::closed_loop::Probe; 3],
    base_rest: [Pose; 3],
    /// The rig's own log of the three true platform poses at each telemetry timestamp (us), kept
    /// while it has room: reserve capacity to use it (the tick never grows it).
    pub log: Vec<(u64, [Pose; 3])>,
    /// The same for the torso's true state (where the vertebrae are), kept while it has room.
    pub torso_log: Vec<(u64, crate::model::coupled_torso::TorsoState)>,
}

impl RigSim {
    /// The software rig of the shipped patient's machine.
    pub fn new(seed: u64) -> Self {
        Self::with_machine(seed, RigMachine::shipped())
    }

    /// The software rig of `machine`, at rest, disabled.
    pub fn with_machine(seed: u64, machine: RigMachine) -> Self {
        let ex = &machine.exoskeleton;
        let base_rest = crate::sim::machine_loop::base_rest(ex);
        let coupled_model = crate::sim::machine_loop::CoupledModel {
            sgps: ex.sgps.clone(),
            machine: ex.clone(),
        };
        let units = std::array::from_fn(|k| {
            let (ic, mraic) = preset_controllers(&ex.sgps[k]);
            Unit {
                ic,
                mraic,
                trajectory: super::envelope::hold_at(machine.rest_chi(k)),
                since: 0.0,
            }
        });
        Self {
            state: MachineSimState {
                machine: ex.rest_state(),
                torso: Default::default(),
            },
            truth: ex.rest,
            units,
            machine,
            tau: [[0.0; 6]; 3],
            pad_reading: [0.0; CHANNELS],
            calibration: Calibration::shipped(),
            faults: SensorFaults::default(),
            enabled: false,
            controller: ControllerId::None,
            estop: false,
            watchdog_tripped: false,
            watchdog_us: WATCHDOG_US,
            target_clamped: false,
            gains_applied: 0,
            gains_refused: 0,
            now_us: 0,
            last_command_us: 0,
            ramp: 0.0,
            frozen: [None; CHANNELS],
            rng: SplitMix64::new(seed),
            true_stroke_mm: [0.0; CHANNELS],
            true_pad_n: [0.0; CHANNELS],
            probe: Default::default(),
            coupled: false,
            coupled_model,
            probes: crate::sim::machine_loop::machine_default_probe(),
            base_rest,
            log: Vec::new(),
            torso_log: Vec::new(),
        }
    }

    /// The machine this rig is.
    pub fn machine(&self) -> &RigMachine {
        &self.machine
    }

    /// Apply a command from the host (already validated by the link). Returns an error message
    /// for a command the rig refuses (gains out of range): it is not applied.
    pub fn apply(&mut self, msg: &Message) -> Result<(), String> {
        match &msg.payload {
            Payload::SetPoint(s) => {
                self.last_command_us = self.now_us;
                self.watchdog_tripped = false;
                if s.enable {
                    self.estop = false;
                }
                self.enabled = s.enable && !self.estop;
                self.controller = s.controller;
                let t = self.now_us as f64 * 1e-6;
                self.probe.set(s.probe, t);
                self.coupled = s.coupled;
                self.target_clamped = false;
                for (k, sent) in s.targets.iter().enumerate() {
                    let rest = self.machine.rest_chi(k);
                    let from = self.state.machine.pose[k].to_xyz_angles();
                    // The envelope again, on the rig's side, whatever was sent.
                    let sgp = &self.machine.exoskeleton.sgps[k];
                    let target = super::envelope::clamp_target_to_stroke(sgp, &rest, sent);
                    self.target_clamped |= target.pose != sent.pose;
                    let u = &mut self.units[k];
                    u.trajectory = super::envelope::setpoint_plan(&rest, from, &target)?;
                    u.since = t;
                }
                Ok(())
            }
            Payload::Heartbeat => {
                self.last_command_us = self.now_us;
                Ok(())
            }
            Payload::EmergencyStop { .. } => {
                self.estop = true;
                self.enabled = false;
                Ok(())
            }
            Payload::Gains(g) => {
                let r = self.apply_gains(g);
                match r {
                    Ok(()) => self.gains_applied = self.gains_applied.wrapping_add(1),
                    Err(_) => self.gains_refused = self.gains_refused.wrapping_add(1),
                }
                r
            }
            Payload::Telemetry(_) => Err("a rig does not take telemetry".into()),
            // The link answers the handshake; the rest is the rig's own to send.
            Payload::Hello { .. } | Payload::Welcome { .. } | Payload::LinkReport(_) => {
                Err("not a command".into())
            }
        }
    }

    /// A gains message, all or nothing.
    fn apply_gains(&mut self, g: &super::protocol::Gains) -> Result<(), String> {
        let u = &mut self.units[(g.sgp - 1) as usize];
        let c: &mut dyn Controller = match g.controller {
            ControllerId::Ic => &mut u.ic,
            ControllerId::Mraic => &mut u.mraic,
            ControllerId::None => return Err("gains for no controller".into()),
        };
        // All or nothing: the controller checks each value; on the first refusal the values
        // set before it are put back.
        let before = c.parameters();
        for (name, v) in gain_names(g.controller).iter().zip(g.values.iter()) {
            if !before.iter().any(|s| &s.name == name) {
                continue;
            }
            if let Err(e) = c.set_parameter(name, *v as f64) {
                for s in &before {
                    c.set_parameter(&s.name, s.value)
                        .expect("a value the controller held is valid");
                }
                return Err(e.to_string());
            }
        }
        Ok(())
    }

    /// Unpowered, the lead-screw actuators do not back-drive: every SGP holds where it is
    /// (disabled, stopped, at the end of the watchdog's ramp, or at a stroke end), while the
    /// torso's levels settle against the held rings.
    fn hold_machine(&mut self, dt: f64) {
        self.state.machine.twist = [Twist::default(); 3];
        self.tau = [[0.0; 6]; 3];
        let held = self.state.machine;
        self.state.torso = torso_step(
            &self.machine.exoskeleton,
            &self.machine.torso,
            &self.state.torso,
            |_| held,
            dt,
        );
    }

    /// One control tick: the watchdog and the ramp, **control** (each SGP's controller on what
    /// the rig senses, the coupled computed torque), **clamp** and **integrate** (with the
    /// stroke ends' limit switches), and the telemetry of the new state; returns the telemetry.
    pub fn tick(&mut self) -> Telemetry {
        let dt = TICK_US as f64 * 1e-6;
        let t = self.now_us as f64 * 1e-6;
        if self.now_us.saturating_sub(self.last_command_us) >= self.watchdog_us
            && !self.watchdog_tripped
        {
            self.watchdog_tripped = true;
        }
        let active = self.enabled && !self.estop && self.controller != ControllerId::None;
        // Ramp: an emergency stop cuts at once; the watchdog ramps down over RAMP_US.
        self.ramp = if self.estop || !active {
            0.0
        } else if self.watchdog_tripped {
            (self.ramp - TICK_US as f64 / RAMP_US as f64).max(0.0)
        } else {
            1.0
        };
        let command = self.control_stage(t, dt, active);
        let mut limit = self.act_stage(&command, dt);
        let mut telemetry = self.telemetry_stage(&mut limit);
        telemetry.status = (self.enabled as u8 * status::ENABLED)
            | (limit as u8 * status::LIMIT_REACHED)
            | (self.watchdog_tripped as u8 * status::WATCHDOG_TRIPPED)
            | (self.estop as u8 * status::EMERGENCY_STOP)
            | (self.target_clamped as u8 * status::TARGET_CLAMPED);
        self.now_us += TICK_US;
        if self.log.len() < self.log.capacity() {
            self.log.push((self.now_us, self.truth));
        }
        if self.torso_log.len() < self.torso_log.capacity() {
            self.torso_log.push((self.now_us, self.state.torso));
        }
        telemetry
    }

    /// **Control**: each SGP's controller on its pose and its ring's pads' wrench as the rig
    /// senses them (nothing where the rig is not enabled, and zero force from a step that
    /// fails), then the coupled computed torque where the set-point asks for it.
    fn control_stage(&mut self, t: f64, dt: f64, active: bool) -> [[f64; 6]; 3] {
        // The torso's clock (its variation: a step, a drift, breathing).
        self.machine.torso.time = t;
        let probe = self.probe.offsets(&self.probes, t);
        let base_rest = &self.base_rest;
        // Each controller sees its SGP's pose and the wrench its ring's pads read.
        let sensed = self
            .machine
            .pads_wrench(&self.state.machine.pose, &self.pad_reading);
        let mut command = [[0.0; 6]; 3];
        let mut desired_accel = [Accel::default(); 3];
        for (k, u) in self.units.iter_mut().enumerate() {
            let mut desired = u.trajectory.sample(t - u.since);
            if let Some(q) = &probe {
                crate::sim::machine_loop::add_ring_probe(&mut desired, k, q, &base_rest[k]);
            }
            desired_accel[k] = desired.accel;
            let input = ControlInput {
                t,
                dt,
                desired: &desired,
                pose: &self.state.machine.pose[k],
                twist: &self.state.machine.twist[k],
                wrench: &sensed[k],
                planned_wrench: Vec6::zeros(),
            };
            command[k] = match self.controller {
                ControllerId::Ic if active => u.ic.step(&input).unwrap_or([0.0; 6]),
                ControllerId::Mraic if active => u.mraic.step(&input).unwrap_or([0.0; 6]),
                _ => [0.0; 6],
            };
        }
        // The coupled computed torque (set-point byte 3): what the machine's model says each
        // SGP's own model leaves out (the SGPs above it and their pads' reaction).
        if self.coupled && active {
            let ex = &self.machine.exoskeleton;
            let base = chain_motion(ex, &self.state.machine, &[Accel::default(); 3]).base;
            command = crate::sim::machine_loop::coupled_torque(
                &self.coupled_model,
                &self.state.machine,
                &desired_accel,
                &sensed,
                &base,
                &command,
            )
            .unwrap_or([[0.0; 6]; 3]);
        }
        command
    }

    /// **Clamp** each command (scaled by the ramp) to the actuators' limit, then **integrate**
    /// the machine over the tick, an SGP at a stroke end held where it was with no force (the
    /// rig's limit switch); whether a limit was reached.
    fn act_stage(&mut self, command: &[[f64; 6]; 3], dt: f64) -> bool {
        let mut limit = false;
        let mut tau = [[0.0; 6]; 3];
        for k in 0..3 {
            let scaled = command[k].map(|c| c * self.ramp);
            let (applied, limited) = self.machine.exoskeleton.sgps[k].actuator.limit(&scaled);
            tau[k] = applied;
            limit |= limited.iter().any(|l| *l);
        }
        if self.ramp == 0.0 {
            self.hold_machine(dt);
        } else {
            let ex = &self.machine.exoskeleton;
            let before = self.state;
            match rk4_step(ex, Some(&self.machine.torso), &self.state, &tau, dt) {
                Ok(next) => {
                    self.state = next;
                    self.tau = tau;
                    // A stroke end: the rig's limit switch stops that SGP's limbs; it holds
                    // where it was, with no force.
                    let (_, outside) =
                        crate::sim::stages::stroke_check(ex, &self.state.machine.pose);
                    for (k, e) in outside.iter().enumerate() {
                        if e.is_some() {
                            limit = true;
                            self.state.machine.pose[k] = before.machine.pose[k];
                            self.state.machine.twist[k] = Twist::default();
                            self.tau[k] = [0.0; 6];
                        }
                    }
                }
                Err(_) => {
                    limit = true;
                    self.state = before;
                    self.hold_machine(dt);
                }
            }
        }
        limit
    }

    /// The telemetry of the state now: each limb's stroke through the potentiometer's
    /// calibration (its faults applied), each actuator's duty, each pad's force through the FSR
    /// curve; `limit` set where a pad is over its limit.
    fn telemetry_stage(&mut self, limit: &mut bool) -> Telemetry {
        self.truth = self.state.machine.pose;
        let ex = &self.machine.exoskeleton;
        let chain = chain_motion(ex, &self.state.machine, &[Accel::default(); 3]);
        let pads = self.machine.torso.forces(
            &[chain.rings[1], chain.rings[2], chain.rings[3]],
            &self.state.torso,
        );
        let mut telemetry = Telemetry {
            stroke_mm: [0.0; CHANNELS],
            adc_counts: [0; CHANNELS],
            contact_n: [0.0; CHANNELS],
            duty_permille: [0; CHANNELS],
            controller: self.controller,
            status: 0,
            gains_applied: self.gains_applied,
            gains_refused: self.gains_refused,
        };
        for (k, sgp) in ex.sgps.iter().enumerate() {
            let limbs = inverse_kinematics(sgp, &self.state.machine.pose[k]);
            let max = sgp.actuator.max_force;
            for i in 0..6 {
                let ch = 6 * k + i;
                telemetry.duty_permille[ch] = (1000.0 * self.tau[k][i] / max)
                    .round()
                    .clamp(-1000.0, 1000.0) as i16;
                let mut mm = (limbs.length[i] - sgp.actuator.retracted_length[i]) * 1e3;
                self.true_stroke_mm[ch] = mm;
                if let Some((c, a)) = self.faults.noisy_stroke
                    && c == ch
                {
                    mm += a * (2.0 * self.rng.unit() - 1.0);
                }
                let mut counts = self.calibration.stroke_counts(ch, mm);
                if self.faults.frozen_stroke == Some(ch) {
                    counts = *self.frozen[ch].get_or_insert(counts);
                }
                telemetry.adc_counts[ch] = counts;
                telemetry.stroke_mm[ch] = self.calibration.stroke_mm(ch, counts) as f32;
                // Each pad's force along its push direction, signed (the pads are strapped to
                // the torso: they pull as well as push), its magnitude read through the FSR
                // curve.
                let f = pads.pads[k][i];
                self.true_pad_n[ch] = f;
                let fsr = self.calibration.fsr_counts_of(f.abs());
                let read = self.calibration.fsr_n(fsr).unwrap_or(f64::MAX).copysign(f);
                telemetry.contact_n[ch] = read as f32;
                self.pad_reading[ch] = read;
                if f.abs() > PAD_LIMIT_N {
                    *limit = true;
                }
            }
        }
        telemetry
    }

    /// The forces the actuators apply now (N), SGP1..SGP3.
    pub fn actuator_forces(&self) -> [f64; CHANNELS] {
        std::array::from_fn(|ch| self.tau[ch / 6][ch % 6])
    }
}

/// Link faults on demand (applied to the telemetry the rig sends).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkFaults {
    /// Probability of dropping a datagram.
    pub loss: f64,
    /// Probability of holding one back and sending it after the next (reordering).
    pub reorder: f64,
    /// Probability of sending a datagram twice.
    pub duplicate: f64,
    /// Extra delay of every datagram (us).
    pub delay_us: u64,
}

/// What the emulator sent and injected, for comparison with what a host counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorReport {
    pub ticks: u64,
    pub sent: u64,
    pub dropped: u64,
    pub reordered: u64,
    pub duplicated: u64,
    pub commands: u64,
    pub refused: u64,
    /// Rig time (us) the watchdog tripped, the last time it did.
    pub watchdog_at_us: Option<u64>,
    /// What the rig's link did with every datagram that came (forged, replayed, another key,
    /// another version: each counted by its reason, none applied).
    pub link: super::link::LinkStats,
}

/// How often the rig reports its link counters to the host (version 2, kind 8): every 100 ticks.
pub const LINK_REPORT_TICKS: u64 = 100;

/// Run the rig at 1 kHz for `duration_s` of rig time, receiving commands on `socket` from
/// `peer` only (and on a version-2 link only those tagged under the pairing key in the session
/// the host opened) and sending telemetry to it. `speed` 1 is real time; above 1 a soak test (an
/// hour's telemetry in minutes): a tick every 1 ms / `speed` of wall time. The rig's clock (the
/// timestamps, the plans' durations) is rig time; the watchdog is scaled to stay 50 ms of wall
/// time, since the host's heartbeats come in wall time.
pub fn run(
    socket: &std::net::UdpSocket,
    peer: std::net::SocketAddr,
    security: &Security,
    rig: &mut RigSim,
    faults: LinkFaults,
    duration_s: f64,
    speed: f64,
) -> std::io::Result<EmulatorReport> {
    if !(speed.is_finite() && speed > 0.0) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("speed {speed} must be positive"),
        ));
    }
    rig.watchdog_us = (WATCHDOG_US as f64 * speed).round() as u64;
    let period_ns = TICK_US as f64 * 1e3 / speed;
    // The timestamps are the rig's clock: telemetry of tick k carries (k + 1) ms.
    socket.set_nonblocking(true)?;
    let mut report = EmulatorReport::default();
    let mut link = Opener::new(security, Role::Rig);
    let mut sealer = Sealer::new(security, Direction::RigToHost);
    let mut rng = SplitMix64::new(0x5c01);
    let mut inbox = [0u8; 2048];
    let mut out = [0u8; MAX_DATAGRAM];
    let mut held: Option<(usize, [u8; MAX_DATAGRAM])> = None;
    let mut delayed: std::collections::VecDeque<(std::time::Instant, usize, [u8; MAX_DATAGRAM])> =
        std::collections::VecDeque::with_capacity(1024);
    let start = std::time::Instant::now();
    let ticks = (duration_s * 1e6 / TICK_US as f64).round() as u64;
    for k in 0..ticks {
        // Commands: everything that arrived, each applied at this tick.
        loop {
            match socket.recv_from(&mut inbox) {
                Ok((n, from)) => {
                    let Ok(msg) = link.receive(&inbox[..n], from == peer) else {
                        continue;
                    };
                    if let Payload::Hello { .. } = msg.payload {
                        // The handshake's answer goes at once, past the injected faults.
                        if let Some((session, welcome)) = link.welcome()
                            && let Ok(n) =
                                sealer.seal(Some(session), &welcome, rig.now_us, &mut out)
                            && socket.send_to(&out[..n], peer).is_ok()
                        {
                            report.sent += 1;
                        }
                        continue;
                    }
                    report.commands += 1;
                    if rig.apply(&msg).is_err() {
                        report.refused += 1;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) => return Err(e),
            }
        }
        let was_tripped = rig.watchdog_tripped;
        let telemetry = rig.tick();
        if rig.watchdog_tripped && !was_tripped {
            report.watchdog_at_us = Some(rig.now_us - TICK_US);
        }
        report.ticks += 1;
        report.link = link.stats;
        if link.authenticated() && k % LINK_REPORT_TICKS == LINK_REPORT_TICKS - 1 {
            let counters = Payload::LinkReport(link.stats.report());
            if let Ok(n) = sealer.seal(link.session(), &counters, rig.now_us, &mut out)
                && socket.send_to(&out[..n], peer).is_ok()
            {
                report.sent += 1;
            }
        }
        // Telemetry only to the host of the session (version 2; version 1: to the peer).
        let Ok(n) = sealer.seal(
            link.session(),
            &Payload::Telemetry(telemetry),
            rig.now_us,
            &mut out,
        ) else {
            pace(start, k, period_ns);
            continue;
        };
        let due = std::time::Instant::now() + std::time::Duration::from_micros(faults.delay_us);
        let u = rng.unit();
        if u < faults.loss {
            report.dropped += 1;
        } else if u < faults.loss + faults.reorder && held.is_none() {
            held = Some((n, out));
            report.reordered += 1;
        } else {
            delayed.push_back((due, n, out));
            if u > 1.0 - faults.duplicate {
                delayed.push_back((due, n, out));
                report.duplicated += 1;
            }
            if let Some((hn, h)) = held.take() {
                delayed.push_back((due, hn, h));
            }
        }
        while let Some((at, n, bytes)) = delayed.front() {
            if *at > std::time::Instant::now() {
                break;
            }
            // A full socket buffer or an absent peer loses the datagram, as UDP does.
            if socket.send_to(&bytes[..*n], peer).is_ok() {
                report.sent += 1;
            }
            delayed.pop_front();
        }
        pace(start, k, period_ns);
    }
    report.link = link.stats;
    Ok(report)
}

/// Real time (or `speed` times it): sleep until the next tick, at start + (k + 1) periods.
fn pace(start: std::time::Instant, k: u64, period_ns: f64) {
    let next = start + std::time::Duration::from_nanos(((k + 1) as f64 * period_ns) as u64);
    let now = std::time::Instant::now();
    if next > now {
        std::thread::sleep(next - now);
    }
}

/// [`run`] on its own thread (a software rig beside a host in the same process: the tests, the
/// benches); the thread hands back the report and the rig (with its log).
pub fn spawn(
    socket: std::net::UdpSocket,
    peer: std::net::SocketAddr,
    security: Security,
    mut rig: RigSim,
    faults: LinkFaults,
    duration_s: f64,
) -> std::thread::JoinHandle<std::io::Result<(EmulatorReport, RigSim)>> {
    std::thread::spawn(move || {
        let report = run(&socket, peer, &security, &mut rig, faults, duration_s, 1.0)?;
        Ok((report, rig))
    })
}
