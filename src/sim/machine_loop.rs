//! The closed loop of the whole machine: three decentralised controllers (one per SGP, each
//! with its own gains, its own perturbed single-SGP model and its own Kalman estimate, seeing
//! only its SGP's relative pose and twist and the wrench its ring exerts on the torso, as the
//! paper's design does) on the coupled plant (model::machine: RK4 of all 39 bodies and the
//! coupled torso, the true model). Every tick: measure with seeded noise, control, clamp each
//! of the 18 forces to the actuators' limit (counting), integrate, check the 18 strokes and the
//! 18 pads against the contact limit. Samples are preallocated; a tick allocates nothing.

use super::closed_loop::{
    ContactLimit, NoiseModel, PROBE_MAX_AMPLITUDE_M, Probe, RunError, Sample, add_translation,
};
use super::noise::SplitMix64;
use super::plant::PlantError;
use super::stages::{ContactWatch, Reading, SgpTick, first_outside, sense, stroke_check};
pub use crate::control::identify::ring_chi;
use crate::control::identify::{IdentifySettings, LevelInertia, RingsIdentifier, TorsoEstimate};
use crate::control::kalman::{ImpedanceEstimator, KalmanSettings};
use crate::control::ring_impedance::{MachineControlInput, MachineController};
use crate::control::{Controller, Diagnostics};
use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::{Exoskeleton, MachineTrajectory, chain_motion, chain_velocities};
use crate::model::machine_integrator::{
    MachineSimState, MassMatrixUpdate, StageStart, rk4_step_from,
};
use crate::model::pose::{Accel, Pose, Twist, Vec3, Vec6};
use crate::model::trajectory::{Segment, SegmentKind, Trajectory, TrajectoryPoint};

/// Everything a machine run needs but the three controllers.
#[derive(Clone, Debug)]
pub struct MachineScenario {
    pub name: String,
    /// The true machine.
    pub machine: Exoskeleton,
    /// The coupled torso (None: the rings press on nothing).
    pub torso: Option<CoupledTorso>,
    pub trajectory: MachineTrajectory,
    /// One noise model for the three SGPs' sensors (one seeded generator).
    pub noise: NoiseModel,
    /// Control period (s) and plant RK4 substeps per period.
    pub dt: f64,
    pub substeps: usize,
    /// Where the plant's RK4 makes the mass matrix (every stage: classical RK4).
    pub mass_update: MassMatrixUpdate,
    pub duration: f64,
    pub kalman: KalmanSettings,
    /// The limit on every pad's force (70 N).
    pub contact_limit: ContactLimit,
    /// The coupled computed torque (`ic-coupled`, `mraic-coupled`): the controllers' own models
    /// of the three SGPs (as in the controllers) and of the machine they form. `None`: the
    /// decentralised design, each controller's forces as it computes them.
    pub coupled: Option<CoupledModel>,
    /// The torso identified online at each ring (`control::identify`), or not: on ring k's
    /// motion in {H} (from the measured poses of the SGPs below it) and the measured wrench it
    /// exerts on the torso, in {H} (the patient frame).
    pub identify: Option<IdentifySettings>,
    /// A small probing motion of each ring (T11, T7, T4) in {H}. SGP k's desired pose gets its
    /// ring's probe less the probe of the ring below it (in {A_k} at rest), so each ring moves
    /// at its own frequencies and its identification is not fed its neighbours' motion alike.
    pub probe: Option<[Probe; 3]>,
    /// The torso's wrench on each SGP where the plan puts the rings, for IC's yield
    /// compensation (`ControlInput::planned_wrench`); None: no compensation.
    pub planned_wrench: Option<PlannedWrench>,
}

/// The interval of [`PlannedWrench`]'s knots (s): a 2 s quintic ramp's wrench is linear between
/// them to far below the pads' noise.
pub const PLANNED_WRENCH_KNOT_S: f64 = 0.01;

/// The wrench each SGP's ring is planned to exert on the torso along a trajectory (IC's yield
/// compensation, docs/model.md "Delivering the planned pose"): at knots every
/// [`PLANNED_WRENCH_KNOT_S`], the chain's static equilibrium with the rings at their desired
/// poses, each ring's pads' wrench turned into its SGP's base {A_k} as F_e is measured; linear
/// between knots. Made once before a run; sampling it allocates nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedWrench {
    knots: Vec<[Vec6; 3]>,
}

impl PlannedWrench {
    /// Along `trajectory` on `ex` against `torso` for `duration` s; an error names the time
    /// where the torso has no equilibrium with the rings there.
    pub fn along(
        ex: &Exoskeleton,
        torso: &CoupledTorso,
        trajectory: &MachineTrajectory,
        duration: f64,
    ) -> Result<Self, String> {
        let n = (duration / PLANNED_WRENCH_KNOT_S).ceil().max(0.0) as usize + 1;
        let mut knots = Vec::with_capacity(n);
        let mut last: Option<([Pose; 3], [Vec6; 3])> = None;
        for i in 0..n {
            let t = (i as f64 * PLANNED_WRENCH_KNOT_S).min(duration);
            let poses = trajectory.sample(ex, t).state.pose;
            // A hold repeats its knot (the equilibrium is a function of the poses alone).
            if let Some((p, w)) = &last
                && *p == poses
            {
                knots.push(*w);
                continue;
            }
            let rings = ex.ring_poses(&poses);
            let eq = torso
                .chain_equilibrium(&[rings[1], rings[2], rings[3]])
                .ok_or_else(|| {
                    format!("the planned wrench: the torso has no static equilibrium with the rings where the trajectory has them at t = {t:.3} s")
                })?;
            let w: [Vec6; 3] = std::array::from_fn(|k| {
                let on_torso = torso.wrench_of_pads(k, &rings[k + 1], &eq.pads[k]);
                let base = rings[k].rotation * ex.mounts[k].rotation;
                rotate_wrench(&base.inverse(), &on_torso)
            });
            knots.push(w);
            last = Some((poses, w));
        }
        Ok(Self { knots })
    }

    /// The planned wrench of each SGP at `t` (s), clamped to the trajectory.
    #[inline]
    pub fn at(&self, t: f64) -> [Vec6; 3] {
        let x = (t / PLANNED_WRENCH_KNOT_S).max(0.0);
        let i = (x.floor() as usize).min(self.knots.len() - 1);
        let j = (i + 1).min(self.knots.len() - 1);
        let s = (x - i as f64).clamp(0.0, 1.0);
        std::array::from_fn(|k| self.knots[i][k] * (1.0 - s) + self.knots[j][k] * s)
    }
}

/// The rings T11, T7 and T4 (poses in {H}) where a scenario's trajectory holds them at its end:
/// the operating point its identification is of.
pub fn held_rings(scenario: &MachineScenario) -> [Pose; 3] {
    let end: [Pose; 3] = std::array::from_fn(|k| {
        Pose::from_xyz_angles(&desired(scenario, k, scenario.duration).chi)
    });
    let r = scenario.machine.ring_poses(&end);
    [r[1], r[2], r[3]]
}

/// The identifier of the rings' torso in a run with `probe` on `torso` (the host's model of
/// it), the rings held at `rings` (poses in {H}: the operating point, a hold's targets): each
/// ring's fit corrected for its level's inertia at the probe's frequencies there
/// ([`LevelInertia`], where `settings.level_inertia` is on; an axis the probe does not move is
/// not corrected).
pub fn rings_identifier(
    settings: IdentifySettings,
    torso: Option<&crate::model::coupled_torso::CoupledTorso>,
    probe: Option<&[Probe; 3]>,
    rings: &[Pose; 3],
) -> Result<RingsIdentifier, String> {
    let id = RingsIdentifier::new(settings)?;
    match (torso, probe) {
        (Some(torso), Some(probe)) if settings.level_inertia => {
            Ok(id.with_level_inertia(probe_level_inertia(torso, probe, rings)?))
        }
        _ => Ok(id),
    }
}

/// [`LevelInertia`] of `torso` (the host's model) at `probe`'s frequencies with the rings at
/// `rings`; an axis the probe does not move is not corrected.
pub fn probe_level_inertia(
    torso: &crate::model::coupled_torso::CoupledTorso,
    probe: &[Probe; 3],
    rings: &[Pose; 3],
) -> Result<LevelInertia, String> {
    let hz = probe.map(|p| {
        std::array::from_fn(|j| {
            if p.amplitude_m[j] > 0.0 {
                p.frequency_hz[j]
            } else {
                0.0
            }
        })
    });
    LevelInertia::of_torso_at(torso, rings, &hz)
}

/// The machine's default probe: 2 mm on x, y, z of each ring (the bound: the T4 ring, at the
/// top of three yielding SGPs, moves about half of it), nine frequencies f_i = 0.9 + 0.5 i Hz
/// ([`PROBE_LOWEST_HZ`], [`PROBE_SPACING_HZ`]) so that each ring's axes differ from every
/// other's within the identification's memory, and phases by the golden angle (2.4 i rad) so
/// they do not all start together: started in phase, the nine sinusoids are nearly collinear
/// for the first second and the T4 ring's estimate was 13 to 17 % off at 2 s on 2 of 8 seeds
/// (docs/model.md). The pairs (ring, axis) take i in [`PROBE_ORDER`].
pub fn machine_default_probe() -> [Probe; 3] {
    const GOLDEN_ANGLE: f64 = 2.399_963_229_728_653;
    let f = |i: f64| PROBE_LOWEST_HZ + PROBE_SPACING_HZ * i;
    let p = |i: f64| (i * GOLDEN_ANGLE) % std::f64::consts::TAU;
    let index = |ring: usize, axis: usize| {
        PROBE_ORDER
            .iter()
            .position(|&x| x == (ring, axis))
            .expect("every ring's axis is in the order") as f64
    };
    std::array::from_fn(|ring| {
        let i: [f64; 3] = std::array::from_fn(|axis| index(ring, axis));
        Probe {
            amplitude_m: [PROBE_MAX_AMPLITUDE_M; 3],
            frequency_hz: i.map(f),
            phase_rad: i.map(p),
            ..Probe::default_probe()
        }
    })
}

/// The default probe's (ring, axis) pairs (ring 0..2: T11, T7, T4; axis 0..2: x, y, z of {H})
/// in the order of their frequency index i ([`machine_default_probe`]): T11 y 0.9 Hz, T11 x 1.4,
/// T4 y 1.9, T4 x 2.4, T7 y 2.9, T7 x 3.4, then z, which the pads do not hold (no stiffness to
/// identify): T11 3.9, T7 4.4, T4 4.9. The pads' plane comes first because a ring moving at f
/// drags its level's mass through the pads: its force reads about K - m (2 pi f)^2, which the
/// identification corrects from the torso's model ([`crate::control::identify::LevelInertia`]);
/// the lower f, the smaller that correction. T7's axes, the stiffest (`ring_impedance` at rest:
/// T7 5678 / 3106 N/m on x / y, T11 2665 / 1792, T4 1831 / 1122), read least of their mass and
/// take the highest; T11's the lowest, T4's between (at 0.9 and 1.4 Hz its slow start left T4's
/// estimate 27 % off at 2 s on seed 1). Uncorrected, each reads 1 to 9 % low at its frequency
/// (docs/model.md, "The probe is made for it").
/// The default probe's lowest frequency and the spacing of its nine (Hz): 0.9 to 4.9 Hz, above
/// the identification's high-pass (0.8 Hz, above the breathing) and under the probe's 5 Hz
/// bound. 0.5 Hz apart the nine are told apart within about 2 s of the probe's start (0.45 Hz
/// apart, 2.2 s: the T4 ring's estimate was then 27 % off at 2.0 s on seed 1, 5 % at 2.15 s).
pub const PROBE_LOWEST_HZ: f64 = 0.9;
pub const PROBE_SPACING_HZ: f64 = 0.5;

pub const PROBE_ORDER: [(usize, usize); 9] = [
    (0, 1),
    (0, 0),
    (2, 1),
    (2, 0),
    (1, 1),
    (1, 0),
    (0, 2),
    (1, 2),
    (2, 2),
];

/// The rings' probing motion switched on and off over a session (the rig's, and the host's
/// copy of it): on at a time, ramped in from then; off at a time, ramped out from then
/// ([`Probe::offset_until`]), so the motion stays smooth whenever it is switched.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProbeSwitch {
    /// When it was switched on, and, since then, when off (s, the caller's clock).
    on_since: Option<f64>,
    off_at: Option<f64>,
    /// Switched on again while ramping out: on again once the ramp out has ended.
    again: bool,
}

impl ProbeSwitch {
    /// Switch on or off at time t (no change when it already is).
    pub fn set(&mut self, on: bool, t: f64) {
        match (on, self.on_since, self.off_at) {
            (true, None, _) => (self.on_since, self.off_at) = (Some(t), None),
            // On again while ramping out: the ramp out ends first (a smooth restart from
            // amplitude zero), then it is on again.
            (true, Some(_), Some(_)) => self.again = true,
            (false, Some(_), None) => self.off_at = Some(t),
            (false, Some(_), Some(_)) => self.again = false,
            _ => {}
        }
    }

    /// Whether it is on, or will be once its ramp out ends.
    pub fn is_on(&self) -> bool {
        (self.on_since.is_some() && self.off_at.is_none()) || self.again
    }

    /// The rings' offsets at time t (none when off and ramped out).
    pub fn offsets(&mut self, probes: &[Probe; 3], t: f64) -> Option<[[[f64; 3]; 3]; 3]> {
        let since = self.on_since?;
        let off = self.off_at.map(|o| o - since);
        let ramp = probes.iter().fold(0.0f64, |m, p| m.max(p.ramp_s));
        if let Some(o) = off
            && t - since > o + ramp
        {
            let again = self.again;
            *self = Self::default();
            if again {
                self.on_since = Some(t);
            }
            return None;
        }
        Some(probes.map(|p| p.offset_until(t - since, off)))
    }
}

/// SGP k's share of the rings' probes: ring k's offset less ring k-1's (the hip's is none),
/// turned into {A_k} at rest (`base_rest`: SGP k's base frame at the machine's rest, in {H}).
pub fn sgp_probe(k: usize, rings: &[[[f64; 3]; 3]; 3], base_rest: &Pose) -> [[f64; 3]; 3] {
    let inv = base_rest.rotation.inverse();
    std::array::from_fn(|i| {
        let mut v = Vec3::from(rings[k][i]);
        if k > 0 {
            v -= Vec3::from(rings[k - 1][i]);
        }
        (inv * v).into()
    })
}

/// SGP k's desired point with its share of the rings' probe offsets added ([`sgp_probe`]): the
/// one way the machine loop, the software rig and the host's copy of the rig add the probe.
pub fn add_ring_probe(
    d: &mut TrajectoryPoint,
    k: usize,
    rings: &[[[f64; 3]; 3]; 3],
    base_rest: &Pose,
) {
    add_translation(d, &sgp_probe(k, rings, base_rest));
}

/// Each SGP's base frame {A_k} at the machine's rest, in {H}.
pub fn base_rest(ex: &Exoskeleton) -> [Pose; 3] {
    let rings = ex.ring_poses(&ex.rest);
    std::array::from_fn(|k| rings[k].compose(&ex.mounts[k]))
}

/// The controllers' model for the coupled computed torque: each SGP's (perturbed) model, the
/// same the controller holds (with gravity in its {A_k} at rest), and the machine of the three.
#[derive(Clone, Debug)]
pub struct CoupledModel {
    pub sgps: [crate::model::sgp::Sgp; 3],
    pub machine: Exoskeleton,
}

/// The coupled computed torque: each controller's forces plus what the machine model says the
/// fixed-base model leaves out along the plan: tau_k += tau_machine,k(measured state, desired
/// accelerations) - tau_fixed,k(the same, SGP k alone on a still base). The difference is the
/// coupling: SGP k's base motion and the reaction of the SGPs above (their weight, inertia and
/// torso loads). It is evaluated at the desired accelerations, not at the other controllers'
/// commands, so one SGP's corrections are not fed to its neighbours as if they were achieved.
pub(crate) fn coupled_torque(
    model: &CoupledModel,
    measured: &crate::model::machine::MachineState,
    desired_accel: &[Accel; 3],
    wrench_a: &[Vec6; 3],
    base: &[Pose; 3],
    command: &[[f64; 6]; 3],
) -> Result<[[f64; 6]; 3], crate::model::dynamics::DynamicsError> {
    // The wrenches back in {H}, where the machine's inverse dynamics takes them.
    let on_torso: [Vec6; 3] =
        std::array::from_fn(|k| rotate_wrench(&base[k].rotation, &wrench_a[k]));
    let machine = crate::model::machine::inverse_dynamics(
        &model.machine,
        measured,
        desired_accel,
        &on_torso,
    )?;
    let mut out = *command;
    for k in 0..3 {
        let alone = crate::model::dynamics::inverse_dynamics(
            &model.sgps[k],
            &measured.pose[k],
            &measured.twist[k],
            &desired_accel[k],
            &wrench_a[k],
        )?;
        for (i, o) in out[k].iter_mut().enumerate() {
            *o += machine.tau[k][i] - alone.tau[i];
        }
    }
    Ok(out)
}

/// One control tick of the machine: each SGP's sample (as a single-SGP run's, relative pose in
/// {A_k}, its ring's wrench on the torso in {A_k}) and the 18 pad forces (N, positive pushing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineRunSample {
    pub t: f64,
    pub sgp: [Sample; 3],
    pub pads: [[f64; 6]; 3],
    /// Each SGP's limbs' lengths at the tick (m): what the stroke check measured.
    pub lengths: [[f64; 6]; 3],
    /// The torso's levels at the tick (the true plant's: where its vertebrae are;
    /// `CoupledTorso::vertebrae` recovers every other one). At rest without a torso.
    pub torso: crate::model::coupled_torso::TorsoState,
}

/// The samples of a machine run and how it ended (a stop keeps the samples so far).
#[derive(Clone, Debug)]
pub struct MachineRunResult {
    pub samples: Vec<MachineRunSample>,
    /// Ticks each actuator's command exceeded its limit, per SGP.
    pub saturations: [[u64; 6]; 3],
    /// Which SGP the error belongs to (0-based), where one does.
    pub error: Option<(Option<usize>, RunError)>,
    pub wall_time_s: f64,
    pub contact_limit_ticks: u64,
    pub contact_limit_first_s: Option<f64>,
    pub contact_force_limit: f64,
    /// The torso's online estimate at each ring (T11, T7, T4) at each sample (empty without
    /// identification).
    pub identified: Vec<[TorsoEstimate; 3]>,
}

/// A trajectory point of a held pose (an SGP without a trajectory of its own).
fn still_point(t: f64, pose: &Pose) -> TrajectoryPoint {
    TrajectoryPoint {
        t,
        chi: pose.to_xyz_angles(),
        chi_d: [0.0; 6],
        chi_dd: [0.0; 6],
        pose: *pose,
        twist: Twist::default(),
        accel: Accel::default(),
    }
}

/// The desired point of SGP k at t.
fn desired(s: &MachineScenario, k: usize, t: f64) -> TrajectoryPoint {
    match &s.trajectory.sgp[k] {
        Some(traj) => traj.sample(t),
        None => still_point(t, &s.machine.rest[k]),
    }
}

/// A wrench (force, moment) turned by the rotation `to`: a wrench given in {H} expressed in the
/// frame whose rotation from {H} is `to`'s inverse, or back.
pub fn rotate_wrench(to: &nalgebra::UnitQuaternion<f64>, w: &Vec6) -> Vec6 {
    let f = to * Vec3::new(w[0], w[1], w[2]);
    let m = to * Vec3::new(w[3], w[4], w[5]);
    Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z)
}

/// Number of control ticks of a machine scenario.
pub fn machine_tick_count(s: &MachineScenario) -> usize {
    (s.duration / s.dt + 1e-9).floor() as usize + 1
}

/// Where a machine run's samples go.
pub enum Samples<'a> {
    /// Into the result, every tick's (a run for its tables, its recording or the scene).
    Keep,
    /// To an observer, one tick at a time, and not kept (a check or a sweep that needs only
    /// what it derives from them): the run's memory does not grow with its length. The result's
    /// `samples` stays empty.
    Observe(&'a mut dyn FnMut(&MachineRunSample)),
}

/// Run `controllers` (the three per-SGP controllers, or a [`MachineControl`]) on `scenario`
/// from rest, keeping every sample.
pub fn simulate_machine(
    scenario: &MachineScenario,
    controllers: &mut dyn Controls,
) -> MachineRunResult {
    simulate_machine_to(scenario, controllers, Samples::Keep)
}

/// [`simulate_machine`] with its samples sent where `samples` says.
pub fn simulate_machine_to(
    scenario: &MachineScenario,
    controllers: &mut dyn Controls,
    samples: Samples<'_>,
) -> MachineRunResult {
    simulate_machine_with(scenario, controllers.controls(), samples)
}

/// What a machine run's controllers lend the loop.
pub trait Controls {
    fn controls(&mut self) -> MachineControllers<'_>;
}

impl Controls for [Box<dyn Controller>; 3] {
    fn controls(&mut self) -> MachineControllers<'_> {
        MachineControllers::PerSgp(self)
    }
}

/// The controllers of a machine run, owned: one per SGP, or one of the whole machine.
pub enum MachineControl {
    PerSgp([Box<dyn Controller>; 3]),
    Rings(Box<dyn MachineController>),
}

impl Controls for MachineControl {
    fn controls(&mut self) -> MachineControllers<'_> {
        match self {
            Self::PerSgp(c) => MachineControllers::PerSgp(c),
            Self::Rings(c) => MachineControllers::Rings(c.as_mut()),
        }
    }
}

impl MachineControl {
    /// The controllers' law (`ic`, `mraic`, `ic-rings`, `vic-rings`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::PerSgp(c) => c[0].name(),
            Self::Rings(c) => c.name(),
        }
    }

    /// SGP k's controller's parameters, or ring k's (the ring SGP k carries).
    pub fn parameters(&self, k: usize) -> Vec<crate::control::ParamSpec> {
        match self {
            Self::PerSgp(c) => c.get(k).map_or_else(Vec::new, |c| c.parameters()),
            Self::Rings(c) => c.parameters(k),
        }
    }

    /// Set one of SGP k's (or ring k's) parameters.
    pub fn set_parameter(
        &mut self,
        k: usize,
        name: &str,
        value: f64,
    ) -> Result<(), crate::control::ControlError> {
        match self {
            Self::PerSgp(c) => match c.get_mut(k) {
                Some(c) => c.set_parameter(name, value),
                None => Err(crate::control::ControlError::BadParameter {
                    name: name.into(),
                    value,
                    why: format!("SGP{}: the machine has SGP1 to SGP3", k + 1),
                }),
            },
            Self::Rings(c) => c.set_parameter(k, name, value),
        }
    }
}

impl MachineRunResult {
    /// A run with nothing in it yet, under the contact limit `limit_n` (N).
    pub fn empty(limit_n: f64) -> Self {
        Self {
            samples: Vec::new(),
            saturations: [[0; 6]; 3],
            error: None,
            wall_time_s: 0.0,
            contact_limit_ticks: 0,
            contact_limit_first_s: None,
            contact_force_limit: limit_n,
            identified: Vec::new(),
        }
    }
}

impl MachineControllers<'_> {
    /// Every controller back to its state at t = 0.
    pub fn reset(&mut self) {
        match self {
            Self::PerSgp(controllers) => controllers.iter_mut().for_each(|c| c.reset()),
            Self::Rings(c) => c.reset(),
        }
    }
}

/// What controls the machine: one controller per SGP (the decentralised design, with the
/// scenario's coupled computed torque where it has one), or one controller of the whole machine
/// (the rings' impedance in {H}: `control::ring_impedance`).
pub enum MachineControllers<'a> {
    PerSgp(&'a mut [Box<dyn Controller>; 3]),
    Rings(&'a mut dyn MachineController),
}

/// What a scenario cannot run with: a period or duration that is not a number of the right
/// sign, a torso that is not one, a probe out of its bounds.
fn check_scenario(scenario: &MachineScenario) -> Result<(), String> {
    if !(scenario.dt.is_finite() && scenario.dt > 0.0) {
        return Err(format!("control period must be > 0 s, got {}", scenario.dt));
    }
    if !(scenario.duration.is_finite() && scenario.duration >= 0.0) {
        return Err(format!(
            "duration must be >= 0 s, got {}",
            scenario.duration
        ));
    }
    if let Some(t) = &scenario.torso {
        t.validate()?;
    }
    if let Some(e) = scenario
        .probe
        .iter()
        .flatten()
        .find_map(|p| p.check().err())
    {
        return Err(e);
    }
    Ok(())
}

/// A machine run's failure: the SGP it came from (None: the machine's) and what it was.
type MachineStop = (Option<usize>, RunError);

/// What one tick of the machine's loop knows before its controllers step: the chain, the
/// torso's forces, each SGP's desired point and planned wrench.
struct MachineTickStart {
    chain: crate::model::machine::ChainMotion,
    forces: Option<crate::model::coupled_torso::TorsoForces>,
    points: [TrajectoryPoint; 3],
    planned: [Vec6; 3],
}

impl MachineTickStart {
    /// At time `t` and `state`, each SGP's base `base_rest` (in {H}) turning the probe's offset.
    fn at(
        scenario: &MachineScenario,
        state: &MachineSimState,
        torso: Option<&CoupledTorso>,
        base_rest: &[Pose; 3],
        t: f64,
    ) -> Self {
        let ex = &scenario.machine;
        let chain = chain_motion(ex, &state.machine, &[Accel::default(); 3]);
        let rings = [chain.rings[1], chain.rings[2], chain.rings[3]];
        let forces = torso.map(|tr| tr.forces(&rings, &state.torso));
        let probe = scenario.probe.map(|p| p.map(|p| p.offset(t)));
        let points = std::array::from_fn(|k| {
            let mut d = desired(scenario, k, t);
            if let Some(q) = &probe {
                add_ring_probe(&mut d, k, q, &base_rest[k]);
            }
            d
        });
        let planned = scenario
            .planned_wrench
            .as_ref()
            .map_or([Vec6::zeros(); 3], |p| p.at(t));
        Self {
            chain,
            forces,
            points,
            planned,
        }
    }

    /// Each SGP's tick: its desired point, truth, reading and its reference model's error
    /// before the step (per-SGP controllers; none for the rings').
    fn ticks(
        &self,
        t: f64,
        truth: &[Reading; 3],
        sensed: &[Reading; 3],
        control: &MachineControllers<'_>,
    ) -> [SgpTick<'_>; 3] {
        std::array::from_fn(|k| SgpTick {
            t,
            desired: &self.points[k],
            truth: truth[k],
            sensed: sensed[k],
            em: match control {
                MachineControllers::PerSgp(c) => c[k].diagnostics().em,
                MachineControllers::Rings(_) => Vec6::zeros(),
            },
        })
    }

    fn on_torso(&self) -> [Vec6; 3] {
        self.forces.map_or([Vec6::zeros(); 3], |f| f.on_torso)
    }

    /// **Sense**: each SGP's truth (its pose, twist and the wrench its ring exerts on the torso,
    /// at O_Bk, in {A_k}) and its reading.
    fn sense(
        &self,
        state: &MachineSimState,
        noise: &NoiseModel,
        rng: &mut SplitMix64,
    ) -> ([Reading; 3], [Reading; 3]) {
        let on_torso = self.on_torso();
        let truth: [Reading; 3] = std::array::from_fn(|k| Reading {
            pose: state.machine.pose[k],
            twist: state.machine.twist[k],
            wrench: rotate_wrench(&self.chain.base[k].rotation.inverse(), &on_torso[k]),
        });
        // from_fn calls in order: SGP1's noise is drawn first, as the runs' numbers need.
        let sensed = std::array::from_fn(|k| sense(&truth[k], noise, rng));
        (truth, sensed)
    }
}

/// **Control**: the three SGPs' commanded forces from what was sensed, and the controllers'
/// state after the step: each SGP's controller, or the rings' controller of the whole machine
/// on the rings' motion and wrenches in {H} (`in_h`, made where it or the identification needs
/// them).
fn control_stage(
    control: &mut MachineControllers<'_>,
    ticks: &[SgpTick<'_>; 3],
    points: &[TrajectoryPoint; 3],
    planned: &[Vec6; 3],
    measured: &crate::model::machine::MachineState,
    in_h: Option<&[Vec6; 3]>,
    dt: f64,
) -> Result<([[f64; 6]; 3], [Diagnostics; 3]), MachineStop> {
    let t = ticks[0].t;
    let mut command = [[0.0; 6]; 3];
    let mut diag = [Diagnostics::default(); 3];
    match control {
        MachineControllers::PerSgp(controllers) => {
            for (k, c) in controllers.iter_mut().enumerate() {
                let input = ticks[k].sensed.input(t, dt, &points[k], planned[k]);
                command[k] = c
                    .step(&input)
                    .map_err(|source| (Some(k), RunError::Control { t, source }))?;
            }
            for (d, c) in diag.iter_mut().zip(controllers.iter()) {
                *d = c.diagnostics();
            }
        }
        MachineControllers::Rings(c) => {
            let input = MachineControlInput {
                t,
                dt,
                desired: points,
                measured,
                wrench: in_h.expect("made for the rings' controller"),
            };
            command = c
                .step(&input)
                .map_err(|source| (None, RunError::Control { t, source }))?;
            diag = c.diagnostics();
        }
    }
    Ok((command, diag))
}

/// The identification at each ring takes each ring's motion in {H} from the measured poses of
/// the SGPs below it, and its measured wrench in {H}: its estimate after.
fn identify_stage(
    id: &mut RingsIdentifier,
    measured: &crate::model::machine::ChainMotion,
    wrench_h: &[Vec6; 3],
    ring_rest: &[Pose; 4],
    dt: f64,
) -> [TorsoEstimate; 3] {
    let chi = std::array::from_fn(|k| ring_chi(&measured.rings[k + 1].pose, &ring_rest[k + 1]));
    let rate = std::array::from_fn(|k| measured.rings[k + 1].twist.to_vector());
    id.update(&chi, &rate, wrench_h, dt);
    id.estimate()
}

/// The machine's state as its sensors read it: each SGP's sensed pose and twist.
fn measured_state(
    truth: &crate::model::machine::MachineState,
    sensed: &[Reading; 3],
) -> crate::model::machine::MachineState {
    let mut m = *truth;
    for (k, s) in sensed.iter().enumerate() {
        m.pose[k] = s.pose;
        m.twist[k] = s.twist;
    }
    m
}

/// **Clamp**: each of the 18 forces to its actuator's +-max_force (a non-finite command gives
/// 0), each limited one counted.
fn clamp_stage(
    ex: &Exoskeleton,
    command: &[[f64; 6]; 3],
    saturations: &mut [[u64; 6]; 3],
) -> [[f64; 6]; 3] {
    std::array::from_fn(|k| {
        let (applied, limited) = ex.sgps[k].actuator.limit(&command[k]);
        for (count, l) in saturations[k].iter_mut().zip(limited) {
            *count += u64::from(l);
        }
        applied
    })
}

/// The identification at each ring a scenario asks for, made for its torso and probe.
fn scenario_identifier(scenario: &MachineScenario) -> Result<Option<RingsIdentifier>, String> {
    scenario
        .identify
        .map(|s| {
            let held = held_rings(scenario);
            rings_identifier(s, scenario.torso.as_ref(), scenario.probe.as_ref(), &held)
        })
        .transpose()
}

/// **Integrate**: the machine and its torso over one control period, in `substeps` RK4 steps,
/// the first from the chain and the torso's terms already made at the tick's state; then
/// **check** the strokes: the limbs' lengths after, or the first SGP with a limb past its end.
fn integrate_stage(
    scenario: &MachineScenario,
    torso: &mut Option<CoupledTorso>,
    state: &MachineSimState,
    start: &MachineTickStart,
    tau: &[[f64; 6]; 3],
    t: f64,
) -> Result<(MachineSimState, [[f64; 6]; 3]), MachineStop> {
    let first = &StageStart {
        chain: start.chain,
        on_torso: start.on_torso(),
        u_dd: start.forces.map_or([Vec6::zeros(); 3], |f| f.u_dd),
    };
    let substeps = scenario.substeps.max(1);
    let h = scenario.dt / substeps as f64;
    let mut state = *state;
    for i in 0..substeps {
        if let Some(tr) = torso.as_mut() {
            tr.time = t + i as f64 * h;
        }
        state = rk4_step_from(
            &scenario.machine,
            torso.as_ref(),
            &state,
            (i == 0).then_some(first),
            tau,
            h,
            scenario.mass_update,
        )
        .map_err(|e| {
            (
                None,
                RunError::Plant {
                    t: t + scenario.dt,
                    source: PlantError::Dynamics(e),
                },
            )
        })?;
    }
    let (lengths, outside) = stroke_check(&scenario.machine, &state.machine.pose);
    if let Some((k, e)) = first_outside(&outside) {
        let source = PlantError::stroke_end(e);
        let t = t + scenario.dt;
        return Err((Some(k), RunError::Plant { t, source }));
    }
    Ok((state, lengths))
}

/// The machine's closed loop under `control`, its samples sent where `samples` says: each tick
/// the stages of `sim::stages` (sense, control, estimate, record, clamp, integrate, check) over
/// the three SGPs and the torso.
pub fn simulate_machine_with(
    scenario: &MachineScenario,
    mut control: MachineControllers<'_>,
    mut samples: Samples<'_>,
) -> MachineRunResult {
    let started = std::time::Instant::now();
    let mut out = MachineRunResult::empty(scenario.contact_limit.max_force);
    let mut identifier = match check_scenario(scenario).and_then(|_| scenario_identifier(scenario))
    {
        Ok(i) => i,
        Err(e) => {
            out.error = Some((None, RunError::BadSettings(e)));
            return out;
        }
    };
    let ex = &scenario.machine;
    // The torso at the time of the tick (its variation); cloned once, before the loop.
    let mut torso_now = scenario.torso.clone();
    let ring_rest = ex.ring_poses(&ex.rest);
    // Each SGP's base {A_k} at rest, in {H}: the probe's difference is turned into it.
    let base_rest = base_rest(ex);
    let mut state = MachineSimState {
        machine: ex.rest_state(),
        torso: Default::default(),
    };
    let mut kalman: [ImpedanceEstimator; 3] =
        std::array::from_fn(|_| ImpedanceEstimator::new(scenario.kalman));
    control.reset();
    let mut rng = SplitMix64::new(scenario.noise.seed);
    let n = machine_tick_count(scenario);
    if matches!(samples, Samples::Keep) {
        out.samples.reserve_exact(n);
    }
    if identifier.is_some() {
        out.identified.reserve_exact(n);
    }
    let dt = scenario.dt;
    let mut watch = ContactWatch::new(scenario.contact_limit);
    // The limbs' lengths at the tick's state: the stroke check's after each step.
    let (mut lengths, _) = stroke_check(ex, &state.machine.pose);
    for tick in 0..n {
        let t = tick as f64 * dt;
        if let Some(tr) = torso_now.as_mut() {
            tr.time = t;
        }
        let start = MachineTickStart::at(scenario, &state, torso_now.as_ref(), &base_rest, t);
        let (truth, sensed) = start.sense(&state, &scenario.noise, &mut rng);
        let ticks = start.ticks(t, &truth, &sensed, &control);
        let measured = measured_state(&state.machine, &sensed);
        // The rings in {H} at the measured poses, and the measured wrenches turned from {A_k}
        // (as measured) into {H}: what the rings' controller and the identification take.
        let measured_chain = (matches!(control, MachineControllers::Rings(_))
            || identifier.is_some())
        .then(|| chain_velocities(ex, &measured));
        let wrench_h: Option<[Vec6; 3]> = measured_chain.as_ref().map(|m| {
            std::array::from_fn(|k| rotate_wrench(&m.base[k].rotation, &sensed[k].wrench))
        });
        let (mut command, diag) = match control_stage(
            &mut control,
            &ticks,
            &start.points,
            &start.planned,
            &measured,
            wrench_h.as_ref(),
            dt,
        ) {
            Ok(c) => c,
            Err(e) => {
                out.error = Some(e);
                break;
            }
        };
        for (tk, kal) in ticks.iter().zip(kalman.iter_mut()) {
            tk.estimate(kal, dt);
        }
        if let (Some(id), Some(m), Some(w)) = (identifier.as_mut(), &measured_chain, &wrench_h) {
            out.identified
                .push(identify_stage(id, m, w, &ring_rest, dt));
        }
        if let (Some(model), MachineControllers::PerSgp(_)) = (&scenario.coupled, &control) {
            let accel = start.points.map(|p| p.accel);
            let wrench = sensed.map(|s| s.wrench);
            let base = &start.chain.base;
            match coupled_torque(model, &measured, &accel, &wrench, base, &command) {
                Ok(c) => command = c,
                Err(e) => {
                    out.error = Some((None, RunError::control_dynamics(t, e)));
                    break;
                }
            }
        }
        let tau = clamp_stage(ex, &command, &mut out.saturations);
        let contact = torso_now.is_some();
        let pads = start.forces.map_or([[0.0; 6]; 3], |f| f.pads);
        let sample = MachineRunSample {
            t,
            sgp: std::array::from_fn(|k| ticks[k].sample(&diag[k], &kalman[k], contact, tau[k])),
            pads,
            lengths,
            torso: state.torso,
        };
        match &mut samples {
            Samples::Keep => out.samples.push(sample),
            Samples::Observe(f) => f(&sample),
        }
        let peak_pad = pads.iter().flatten().fold(0.0_f64, |m, f| m.max(f.abs()));
        if let Some(stop) = watch.observe(peak_pad, t) {
            out.error = Some((None, stop));
            break;
        }
        if tick + 1 == n {
            break; // the last tick records the state at the end
        }
        match integrate_stage(scenario, &mut torso_now, &state, &start, &tau, t) {
            Ok((s, l)) => (state, lengths) = (s, l),
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out.contact_limit_ticks = watch.ticks;
    out.contact_limit_first_s = watch.first;
    out.wall_time_s = started.elapsed().as_secs_f64();
    out
}

/// A held trajectory for every SGP that has none, as long as the longest (for front ends that
/// need a trajectory per SGP).
pub fn hold_others(ex: &Exoskeleton, t: &MachineTrajectory) -> [Trajectory; 3] {
    let duration = t.duration().max(1e-3);
    std::array::from_fn(|k| match &t.sgp[k] {
        Some(tr) => tr.clone(),
        None => Trajectory::new(
            ex.rest[k].to_xyz_angles(),
            vec![Segment {
                kind: SegmentKind::Hold,
                duration,
            }],
        )
        .expect("a hold of a finite pose is valid"),
    })
}
