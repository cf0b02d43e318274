//! A closed-loop run: at each control tick the plant's state is measured (with seeded noise),
//! the controller maps it to actuator forces, the plant applies them (after the limits) for one
//! control period, and the Kalman estimate of the realised impedance is updated. The samples
//! are preallocated: a step allocates nothing.

use super::noise::SplitMix64;
use super::plant::{EnvironmentModel, Plant, PlantError};
use super::stages::{ContactWatch, Reading, SgpTick, sense};
use crate::control::identify::{IdentifySettings, TorsoEstimate, TorsoIdentifier};
use crate::control::kalman::{ImpedanceEstimator, KalmanSettings};
use crate::control::{ControlError, Controller};
use crate::model::pose::{Pose, Twist, Vec6};
use crate::model::sgp::Sgp;
use crate::model::trajectory::Trajectory;
use std::fmt;

/// Measurement noise: value + scale * u, u uniform in [0, 1) as in the paper (`centered` false)
/// or in [-1/2, 1/2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel {
    /// Position (m) and rotation (rad, as a rotation vector) noise scales.
    pub pose: Vec6,
    pub twist: Vec6,
    /// Wrench noise scales (N, N m).
    pub wrench: Vec6,
    pub centered: bool,
    pub seed: u64,
}

impl NoiseModel {
    pub fn none() -> Self {
        Self {
            pose: Vec6::zeros(),
            twist: Vec6::zeros(),
            wrench: Vec6::zeros(),
            centered: false,
            seed: 0,
        }
    }
}

/// Everything a run needs but the controller.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    /// The true plant model.
    pub sgp: Sgp,
    pub trajectory: Trajectory,
    pub environment: EnvironmentModel,
    pub noise: NoiseModel,
    /// Control period (s).
    pub dt: f64,
    /// Plant RK4 substeps per control period.
    pub substeps: usize,
    /// Total simulated time (s); defaults to the trajectory's duration.
    pub duration: f64,
    pub disturbance: Vec6,
    pub kalman: KalmanSettings,
    /// The safety limit on the contact force, 70 N, and what to do when it is exceeded.
    pub contact_limit: ContactLimit,
    /// The torso identified online beside the controller (`control::identify`), or not.
    pub identify: Option<IdentifySettings>,
    /// A small probing motion added to the desired one, for the identification's excitation.
    pub probe: Option<Probe>,
}

impl Scenario {
    /// One SGP on `trajectory` and nothing else: no torso (a `Torso::none` at `rest`), no noise,
    /// the 1 kHz period, the default limits. Each source changes what it has: the paper's runs
    /// their plane or torso and noise (`sim::runs::scenario`); one SGP's view of a machine run
    /// (its ring presses outside: its `fe` is what the ring exerts there) or of the live rig its
    /// period and limits.
    pub fn bare(name: String, sgp: Sgp, trajectory: Trajectory, rest: Pose) -> Self {
        Self {
            name,
            sgp,
            duration: trajectory.duration(),
            trajectory,
            environment: EnvironmentModel::Torso(crate::model::torso::Torso::none(rest)),
            noise: NoiseModel::none(),
            dt: 1e-3,
            substeps: 1,
            disturbance: Vec6::zeros(),
            kalman: KalmanSettings::default(),
            contact_limit: ContactLimit::default(),
            identify: None,
            probe: None,
        }
    }
}

/// A small probing motion on the translations: `amplitude_m[j] sin(2 pi frequency_hz[j] t)`, its
/// amplitude ramped in over `ramp_s` (smoothstep). Bounded by construction ([`Probe::check`]):
/// at most 2 mm and 5 Hz on an axis, so it stays well inside the stroke and the force limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Probe {
    pub amplitude_m: [f64; 3],
    pub frequency_hz: [f64; 3],
    /// Each axis's phase at t = 0 (rad).
    pub phase_rad: [f64; 3],
    pub ramp_s: f64,
}

/// The probing motion's bounds.
pub const PROBE_MAX_AMPLITUDE_M: f64 = 2e-3;
pub const PROBE_MAX_FREQUENCY_HZ: f64 = 5.0;

impl Probe {
    /// 1 mm on x, y and z at 1.3, 1.7 and 2.3 Hz (frequencies apart, so the axes do not
    /// excite each other's regressors alike), ramped in over 0.5 s.
    pub fn default_probe() -> Self {
        Self {
            amplitude_m: [1e-3; 3],
            frequency_hz: [1.3, 1.7, 2.3],
            phase_rad: [0.0; 3],
            ramp_s: 0.5,
        }
    }

    pub fn check(&self) -> Result<(), String> {
        for j in 0..3 {
            let (a, f) = (self.amplitude_m[j], self.frequency_hz[j]);
            if !(a.is_finite() && (0.0..=PROBE_MAX_AMPLITUDE_M).contains(&a)) {
                return Err(format!(
                    "probing amplitude {:.3} mm is outside 0..{} mm",
                    a * 1e3,
                    PROBE_MAX_AMPLITUDE_M * 1e3
                ));
            }
            if !(f.is_finite() && (0.0..=PROBE_MAX_FREQUENCY_HZ).contains(&f)) {
                return Err(format!(
                    "probing frequency {f} Hz is outside 0..{PROBE_MAX_FREQUENCY_HZ} Hz"
                ));
            }
        }
        if !(self.ramp_s.is_finite() && self.ramp_s >= 0.0) {
            return Err(format!("probing ramp {} s must be >= 0", self.ramp_s));
        }
        Ok(())
    }

    /// The probe's translation, velocity and acceleration at time t (m, m/s, m/s^2).
    pub fn offset(&self, t: f64) -> [[f64; 3]; 3] {
        self.offset_until(t, None)
    }

    /// The probe switched on at time 0 and, where `off_s` is given, off at `off_s`: ramped in
    /// over `ramp_s` from 0 and out over `ramp_s` from `off_s` (smoothsteps), so its position,
    /// velocity and acceleration stay continuous both ways. Zero after the ramp out.
    pub fn offset_until(&self, t: f64, off_s: Option<f64>) -> [[f64; 3]; 3] {
        let r = self.ramp_s;
        // A smoothstep from 0 at `from` to 1 at `from + r`, with its two derivatives.
        let rise = |from: f64| -> (f64, f64, f64) {
            if r <= 0.0 {
                return (f64::from(u8::from(t >= from)), 0.0, 0.0);
            }
            let u = (t - from) / r;
            if u <= 0.0 {
                (0.0, 0.0, 0.0)
            } else if u >= 1.0 {
                (1.0, 0.0, 0.0)
            } else {
                (
                    u * u * (3.0 - 2.0 * u),
                    6.0 * u * (1.0 - u) / r,
                    (6.0 - 12.0 * u) / (r * r),
                )
            }
        };
        let (mut g, mut g_d, mut g_dd) = rise(0.0);
        if t < 0.0 {
            (g, g_d, g_dd) = (0.0, 0.0, 0.0);
        }
        if let Some(off) = off_s {
            // g (1 - s): the product rule.
            let (s, s_d, s_dd) = rise(off);
            (g, g_d, g_dd) = (
                g * (1.0 - s),
                g_d * (1.0 - s) - g * s_d,
                g_dd * (1.0 - s) - 2.0 * g_d * s_d - g * s_dd,
            );
        }
        let mut out = [[0.0; 3]; 3];
        if g == 0.0 && g_d == 0.0 && g_dd == 0.0 {
            return out;
        }
        #[allow(clippy::needless_range_loop)] // j indexes the three axes of four arrays
        for j in 0..3 {
            let w = 2.0 * std::f64::consts::PI * self.frequency_hz[j];
            let a = self.amplitude_m[j];
            let (sn, cs) = (w * t + self.phase_rad[j]).sin_cos();
            let (x, x_d, x_dd) = (a * sn, a * w * cs, -a * w * w * sn);
            // (g x)' = g' x + g x', (g x)'' = g'' x + 2 g' x' + g x''.
            out[0][j] = g * x;
            out[1][j] = g_d * x + g * x_d;
            out[2][j] = g_dd * x + 2.0 * g_d * x_d + g * x_dd;
        }
        out
    }

    /// Add the probe to a desired point at time t (position, velocity, acceleration).
    pub fn apply(&self, p: &mut crate::model::trajectory::TrajectoryPoint, t: f64) {
        add_translation(p, &self.offset(t));
    }
}

/// Add a translation with its velocity and acceleration (`[q, q_d, q_dd]`) to a desired point.
pub fn add_translation(p: &mut crate::model::trajectory::TrajectoryPoint, q: &[[f64; 3]; 3]) {
    #[allow(clippy::needless_range_loop)] // j indexes the three axes of six fields
    for j in 0..3 {
        p.chi[j] += q[0][j];
        p.chi_d[j] += q[1][j];
        p.chi_dd[j] += q[2][j];
        p.pose.position[j] += q[0][j];
        p.twist.linear[j] += q[1][j];
        p.accel.linear[j] += q[2][j];
    }
}

/// The 70 N limit on the force the platform exerts on the torso (the force part of F_e).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactLimit {
    pub max_force: f64,
    /// Stop the run at the first tick over the limit (default), or only count and report.
    pub stop: bool,
}

/// The contact force the exoskeleton must never exceed on the torso (N).
pub const CONTACT_FORCE_LIMIT_N: f64 = 70.0;

impl Default for ContactLimit {
    fn default() -> Self {
        Self {
            max_force: CONTACT_FORCE_LIMIT_N,
            stop: true,
        }
    }
}

/// One control tick, at time t (state at t, forces applied over [t, t + dt]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub chi_d: [f64; 6],
    /// The plant's true pose and twist.
    pub chi: [f64; 6],
    pub twist: Twist,
    /// True tracking error e and the reference model's em.
    pub e: Vec6,
    pub em: Vec6,
    /// True wrench the platform exerts on the environment.
    pub fe: Vec6,
    /// Applied actuator forces.
    pub tau: [f64; 6],
    pub a_hat: Vec6,
    pub b_hat: Vec6,
    pub c_hat: Vec6,
    pub kal_md: Vec6,
    pub kal_cd: Vec6,
    pub kal_kd: Vec6,
    pub contact: bool,
    /// Measured wrench F_m.
    pub fm: Vec6,
    /// The desired stiffness in effect (Diagnostics::kd) and the variable-impedance
    /// controller's energy tank (J).
    pub kd: Vec6,
    pub tank_j: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum RunError {
    Plant {
        t: f64,
        source: PlantError,
    },
    Control {
        t: f64,
        source: ControlError,
    },
    /// The contact force exceeded the safety limit (and the scenario stops there).
    ContactLimit {
        t: f64,
        force: f64,
        limit: f64,
    },
    BadSettings(String),
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Plant { t, source } => write!(f, "run stopped at t = {t:.4} s: {source}"),
            Self::Control { t, source } => write!(f, "run stopped at t = {t:.4} s: {source}"),
            Self::ContactLimit { t, force, limit } => write!(
                f,
                "run stopped at t = {t:.4} s: contact force {force:.1} N exceeds the {limit:.0} N safety limit"
            ),
            Self::BadSettings(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for RunError {}

impl RunError {
    /// The controller's model could not be evaluated at `t` (a singular or unreachable pose).
    pub fn control_dynamics(t: f64, e: crate::model::dynamics::DynamicsError) -> Self {
        Self::Control {
            t,
            source: ControlError::Dynamics(e),
        }
    }
}

/// The samples of a run, and how it ended. A run that stops keeps the samples up to the stop.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub samples: Vec<Sample>,
    pub saturations: [u64; 6],
    pub error: Option<RunError>,
    pub wall_time_s: f64,
    /// Ticks with the contact force over the limit, and the first of them (s).
    pub contact_limit_ticks: u64,
    pub contact_limit_first_s: Option<f64>,
    /// The limit that applied (N).
    pub contact_force_limit: f64,
    /// The torso's online estimate at each sample (empty without identification).
    pub identified: Vec<TorsoEstimate>,
}

/// Number of control ticks of a scenario.
pub fn tick_count(s: &Scenario) -> usize {
    (s.duration / s.dt + 1e-9).floor() as usize + 1
}

/// Run `controller` on `scenario` from t = 0 to its duration.
pub fn simulate(scenario: &Scenario, controller: &mut dyn Controller) -> RunResult {
    let started = std::time::Instant::now();
    let fail = |e: String| RunResult {
        samples: Vec::new(),
        saturations: [0; 6],
        error: Some(RunError::BadSettings(e)),
        wall_time_s: 0.0,
        contact_limit_ticks: 0,
        contact_limit_first_s: None,
        contact_force_limit: scenario.contact_limit.max_force,
        identified: Vec::new(),
    };
    if !(scenario.dt.is_finite() && scenario.dt > 0.0) {
        return fail(format!(
            "control period must be finite and > 0 s, got {}",
            scenario.dt
        ));
    }
    if !(scenario.duration.is_finite() && scenario.duration >= 0.0) {
        return fail(format!(
            "duration must be finite and >= 0 s, got {}",
            scenario.duration
        ));
    }
    if let Some(p) = &scenario.probe
        && let Err(e) = p.check()
    {
        return fail(e);
    }
    let mut identifier = match scenario.identify.map(TorsoIdentifier::new).transpose() {
        Ok(i) => i,
        Err(e) => return fail(e),
    };
    let start = scenario.trajectory.sample(0.0).pose;
    let mut plant = Plant::new(
        scenario.sgp.clone(),
        scenario.environment.clone(),
        start,
        scenario.substeps,
    );
    plant.disturbance = scenario.disturbance;
    let mut kalman = ImpedanceEstimator::new(scenario.kalman);
    let mut rng = SplitMix64::new(scenario.noise.seed);
    controller.reset();
    let n = tick_count(scenario);
    let mut samples = Vec::with_capacity(n);
    let mut identified = Vec::with_capacity(if identifier.is_some() { n } else { 0 });
    let dt = scenario.dt;
    let mut error = None;
    let mut last_tau = [0.0; 6];
    let mut watch = ContactWatch::new(scenario.contact_limit);
    for k in 0..n {
        let t = k as f64 * dt;
        let mut desired = scenario.trajectory.sample(t);
        if let Some(p) = &scenario.probe {
            p.apply(&mut desired, t);
        }
        let truth = match plant.wrench(&last_tau) {
            Ok(wrench) => Reading {
                pose: plant.state.pose,
                twist: plant.state.twist,
                wrench,
            },
            Err(source) => {
                error = Some(RunError::Plant { t, source });
                break;
            }
        };
        let tick = SgpTick {
            t,
            desired: &desired,
            truth,
            sensed: sense(&truth, &scenario.noise, &mut rng),
            em: controller.diagnostics().em,
        };
        let command = match controller.step(&tick.sensed.input(t, dt, &desired, Vec6::zeros())) {
            Ok(c) => c,
            Err(source) => {
                error = Some(RunError::Control { t, source });
                break;
            }
        };
        tick.estimate(&mut kalman, dt);
        if let Some(idf) = identifier.as_mut() {
            let s = &tick.sensed;
            idf.update(&s.pose.to_xyz_angles(), &s.twist.to_vector(), &s.wrench, dt);
            identified.push(idf.estimate());
        }
        let contact = plant.in_contact();
        // The last tick records the state at the end; no force is applied after it.
        let applied = if k + 1 < n {
            match plant.step(&command, dt) {
                Ok(s) => s.tau,
                Err(source) => {
                    error = Some(RunError::Plant { t: t + dt, source });
                    plant.limit(&command).0
                }
            }
        } else {
            plant.limit(&command).0
        };
        last_tau = applied;
        samples.push(tick.sample(&controller.diagnostics(), &kalman, contact, applied));
        if let Some(stop) = watch.observe(truth.wrench.fixed_rows::<3>(0).norm(), t)
            && error.is_none()
        {
            error = Some(stop);
        }
        if error.is_some() {
            break;
        }
    }
    RunResult {
        samples,
        saturations: plant.saturations,
        error,
        wall_time_s: started.elapsed().as_secs_f64(),
        contact_limit_ticks: watch.ticks,
        contact_limit_first_s: watch.first,
        contact_force_limit: scenario.contact_limit.max_force,
        identified,
    }
}
