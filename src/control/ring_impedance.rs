//! The rings' impedance in {H}: a task-space impedance of the three SGPs together (docs/model.md
//! "The rings' impedance in {H}").
//!
//! The decentralised design gives each SGP its own impedance in its own {A_k}, so ring k's
//! impedance in {H} is the k SGPs below it in series, and softening one SGP moves every ring
//! above it (the variable impedance tried that way on the machine: docs/results.md). Here each
//! moving ring (T11, T7, T4) gets its own impedance in {H}, eq 24's law written for the ring:
//!
//!   alpha_k = a_d,k + Md^-1 (Cd e_d,k + Kd e_k - F_k),
//!
//! with e_k the ring's pose error in {H} (position, rotation vector of R_d R^T), e_d,k its twist
//! error, a_d,k the desired ring acceleration (the desired relative motions through the chain)
//! and F_k the measured wrench ring k exerts on the torso, in {H} at the ring's origin. The
//! relative accelerations that give the rings these (`machine::relative_accels`) go through the
//! controller's own machine model's inverse dynamics with the measured wrenches: 18 forces. With
//! an exact model every ring realises Md e_dd + Cd e_d + Kd e = F in {H}, whatever the others do.
//!
//! [`RingVariable`] makes it the machine's variable impedance: each ring's Kd follows the torso
//! identified at that ring ([`RingsIdentifier`], in {H}) by the band rule
//! ([`band_stiffness`]), paid for by the ring's energy tank ([`Tank`]), and never below the
//! stiffness that keeps the ring's yield inside the strokes (the stroke floor, below).

use super::identify::{IdentifySettings, LevelInertia, RingsIdentifier, TorsoEstimate, ring_chi};
use super::impedance::ImpedanceGains;
use super::variable_impedance::{
    Tank, VariableImpedanceGains, band_stiffness, identification_error,
};
use super::{ControlError, Diagnostics, ParamSpec, axis_of};
use crate::model::dynamics::DynamicsError;
use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::{
    Exoskeleton, MachineState, chain_motion, chain_velocities, inverse_dynamics, relative_accels,
};
use crate::model::pose::{Accel, Pose, Twist, Vec3, Vec6};
use crate::model::trajectory::TrajectoryPoint;

/// What a controller of the whole machine sees at one control tick.
#[derive(Clone, Copy, Debug)]
pub struct MachineControlInput<'a> {
    pub t: f64,
    /// Control period (s).
    pub dt: f64,
    /// Each SGP's desired point, relative ({B_k} in {A_k}), as the per-SGP controllers get it.
    pub desired: &'a [TrajectoryPoint; 3],
    /// The measured relative poses and twists.
    pub measured: &'a MachineState,
    /// The measured wrench each ring (T11, T7, T4) exerts on the torso, at its origin, in {H}.
    pub wrench: &'a [Vec6; 3],
}

/// A controller of the whole machine: one step gives all 18 forces. Its parameters are per
/// ring (0: T11, carried by SGP1; 1: T7; 2: T4), as the per-SGP controllers' are per SGP.
pub trait MachineController: Send {
    fn name(&self) -> &'static str;
    /// Back to the state at t = 0 (gains kept).
    fn reset(&mut self);
    /// The 18 actuator forces (N, per SGP), before actuator limits.
    fn step(&mut self, input: &MachineControlInput) -> Result<[[f64; 6]; 3], ControlError>;
    /// Per ring: the stiffness in effect (in {H}) and the tank.
    fn diagnostics(&self) -> [Diagnostics; 3];
    /// Ring `ring`'s tunable parameters, with units and valid ranges.
    fn parameters(&self, ring: usize) -> Vec<ParamSpec>;
    /// Set one of ring `ring`'s parameters; out-of-range and non-finite values are refused.
    fn set_parameter(&mut self, ring: usize, name: &str, value: f64) -> Result<(), ControlError>;
}

/// The variable part: the band, the identification, the tanks and the stroke floor.
#[derive(Clone, Debug)]
pub struct RingVariable {
    /// Per ring: the band, the stiffness range and the tank (`base`: the impedance it starts
    /// from).
    pub gains: [VariableImpedanceGains; 3],
    /// The stroke kept in reserve when the floor is worked out (m).
    pub stroke_reserve_m: f64,
    /// An axis shares the band only where the torso's identified stiffness reaches this (N/m).
    pub min_axis_stiffness: f64,
    /// The identified rest pose is taken at most this far from the ring's measured position
    /// (m): in the first second the estimate of k is a few N/m and the rest it implies is
    /// far off.
    pub max_rest_offset_m: f64,
    /// How far each limb may shorten and lengthen from its length at the machine's rest (m,
    /// per SGP and limb): the rig's calibration (the potentiometers read the rest lengths), not
    /// the controller's perturbed model, whose limb lengths at a pose are off by its error.
    pub stroke_at_rest: [[(f64, f64); 6]; 3],
    /// The fraction by which the model's change of a limb's length from rest may be wrong (its
    /// kinematic error; the paper's runs perturb the model by 30 %): that much of each change is
    /// kept in reserve too.
    pub length_error: f64,
    /// The stiffness starts to vary this long after the start (s): before, the identification
    /// has under two memories of data and its estimates can be far off (four of 200 runs ran a
    /// limb into its stroke end in the first half second without it).
    pub start_after_s: f64,
    /// The band's stiffness is followed through a first-order filter of this time constant (s),
    /// in log space (a ratio per second, the same up and down): the band's
    /// Kd = F* k^ / (k^ |D| - F*) swings by factors of ten within 0.1 s as the probe moves D and
    /// the estimate moves k^, and a stiffness switching that fast against a 30 % wrong model went unstable on the
    /// calibrated torso (seed 54 of the band study: T7's force to 112 N, then a stroke end).
    /// 0 follows it unfiltered.
    pub kd_smoothing_s: f64,
    /// The stroke guard: an SGP within the reserve of a stroke end at its measured pose stiffens
    /// both its rings to kd_max (the floor foresees the yield from the desired pose; the guard
    /// sees where the limbs are). Without it, seed 54 of the band study ran SGP2's limb 5 into
    /// its stroke end at 3.5 s, the stiffness smoothed or not.
    pub stroke_guard: bool,
    identifier: RingsIdentifier,
    smoothed: [[Option<f64>; 3]; 3],
    tanks: [Tank; 3],
    estimate: [TorsoEstimate; 3],
}

impl RingVariable {
    /// `base` to start from on every ring, the band 20 to 40 N, a 3 mm reserve, axes with at
    /// least 500 N/m, the rest within one stroke (50 mm); `stroke_at_rest` the calibration's.
    pub fn new(
        base: ImpedanceGains,
        identify: IdentifySettings,
        stroke_at_rest: [[(f64, f64); 6]; 3],
    ) -> Result<Self, ControlError> {
        if stroke_at_rest
            .iter()
            .flatten()
            .any(|&(lo, hi)| !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi >= 0.0))
        {
            return Err(ControlError::BadParameter {
                name: "stroke_at_rest".into(),
                value: f64::NAN,
                why: "every limb's stroke from rest must be finite and >= 0 (the rest inside the stroke)".into(),
            });
        }
        let gains = VariableImpedanceGains::default_for(base);
        gains.validate()?;
        let identifier = RingsIdentifier::new(identify).map_err(identification_error)?;
        Ok(Self {
            gains: [gains; 3],
            stroke_reserve_m: 3e-3,
            min_axis_stiffness: 500.0,
            max_rest_offset_m: 0.05,
            stroke_at_rest,
            length_error: 0.3,
            start_after_s: 2.0 * identify.memory_s,
            kd_smoothing_s: 0.25,
            stroke_guard: true,
            identifier,
            smoothed: [[None; 3]; 3],
            tanks: [Tank::new(&gains); 3],
            estimate: [TorsoEstimate::default(); 3],
        })
    }

    /// This controller with its identification corrected for the levels' inertia
    /// ([`RingsIdentifier::with_level_inertia`]), kept across resets.
    pub fn with_level_inertia(mut self, inertia: LevelInertia) -> Self {
        self.identifier = self.identifier.with_level_inertia(inertia);
        self
    }

    /// The torso identified at each ring, as the controller last saw it.
    pub fn estimate(&self) -> [TorsoEstimate; 3] {
        self.estimate
    }

    pub fn tanks(&self) -> [Tank; 3] {
        self.tanks
    }
}

/// The rings' impedance in {H} on the controller's own machine model, fixed or variable.
pub struct RingImpedanceController {
    model: Exoskeleton,
    /// Each ring's impedance in {H} now (the variable part changes Kd and Cd).
    pub gains: [ImpedanceGains; 3],
    /// What `reset` goes back to.
    pub base: [ImpedanceGains; 3],
    pub variable: Option<RingVariable>,
    ring_rest: [Pose; 3],
    /// Each limb's length at the machine's rest in the model (the stroke floor's origin).
    rest_lengths: [[f64; 6]; 3],
}

impl RingImpedanceController {
    /// `model` is the controller's own (possibly perturbed) machine; `gains` each ring's.
    pub fn new(
        model: Exoskeleton,
        gains: [ImpedanceGains; 3],
        variable: Option<RingVariable>,
    ) -> Result<Self, ControlError> {
        for g in &gains {
            g.validate()?;
        }
        if let Some(v) = &variable
            && !(v.kd_smoothing_s.is_finite() && v.kd_smoothing_s >= 0.0)
        {
            return Err(ControlError::BadParameter {
                name: "kd_smoothing_s".into(),
                value: v.kd_smoothing_s,
                why: "the band stiffness's time constant must be finite and >= 0 s".into(),
            });
        }
        let rings = model.ring_poses(&model.rest);
        let rest_lengths =
            std::array::from_fn(|k| inverse_kinematics(&model.sgps[k], &model.rest[k]).length);
        Ok(Self {
            ring_rest: [rings[1], rings[2], rings[3]],
            rest_lengths,
            model,
            gains,
            base: gains,
            variable,
        })
    }

    /// The stroke each SGP has left at its pose in `poses` (the desired, or the measured),
    /// less the reserve (m; 0 where none is left): the most its limbs may lengthen or shorten
    /// from there. Each limb's change from rest is the model's (l(pose) - l(rest)), trusted to
    /// within `length_error` of itself; its stroke from rest the calibration's.
    fn stroke_left(&self, poses: [&Pose; 3], v: &RingVariable) -> [f64; 3] {
        std::array::from_fn(|k| {
            let sgp = &self.model.sgps[k];
            let at = inverse_kinematics(sgp, poses[k]);
            let mut left = f64::INFINITY;
            for i in 0..6 {
                let change = at.length[i] - self.rest_lengths[k][i];
                let (lo, hi) = v.stroke_at_rest[k][i];
                let doubt = v.length_error * change.abs();
                left = left.min(lo + change - doubt).min(hi - change - doubt);
            }
            (left - v.stroke_reserve_m).max(0.0)
        })
    }

    /// The variable part: each ring's Kd from the band, the floor and the tank.
    fn vary(
        &mut self,
        input: &MachineControlInput,
        desired_rings: &[Pose; 3],
        rings: &[(Pose, Twist); 3],
        errors: &[(Vec6, Vec6); 3],
    ) {
        // The stroke left is needed once the stiffness varies.
        let (stroke, stroke_now) = match &self.variable {
            Some(v) if input.t >= v.start_after_s => (
                self.stroke_left(input.desired.each_ref().map(|d| &d.pose), v),
                // The guard's margins, only where the guard is on (three inverse kinematics).
                if v.stroke_guard {
                    self.stroke_left(input.measured.pose.each_ref(), v)
                } else {
                    [f64::INFINITY; 3]
                },
            ),
            Some(_) => ([0.0; 3], [0.0; 3]),
            None => return,
        };
        let Some(v) = self.variable.as_mut() else {
            return;
        };
        let chi: [[f64; 6]; 3] = std::array::from_fn(|k| ring_chi(&rings[k].0, &self.ring_rest[k]));
        let rate: [Vec6; 3] = std::array::from_fn(|k| rings[k].1.to_vector());
        v.identifier.update(&chi, &rate, input.wrench, input.dt);
        v.estimate = v.identifier.estimate();
        if input.t < v.start_after_s {
            return;
        }
        let (wanted, force) = v.band(&chi, desired_rings, input);
        // The yield each ring may take: the stroke shared in proportion to the yield each ring
        // would take at the band's stiffness (`shared_yield`).
        let wish: [f64; 3] = std::array::from_fn(|k| {
            (0..3)
                .map(|j| force[k] / wanted[k][j].unwrap_or(self.gains[k].kd[j]).max(1.0))
                .fold(0.0, f64::max)
        });
        let yield_max = shared_yield(&stroke, &wish);
        // The guard on what is measured: an SGP already within the reserve of a stroke end at
        // its measured pose (the yield larger than the floor foresaw: the model's error, the
        // torso's own motion) stiffens both its rings to kd_max, whatever the floor says.
        let guarded: [bool; 3] = std::array::from_fn(|k| {
            v.stroke_guard && (stroke_now[k] <= 0.0 || (k + 1 < 3 && stroke_now[k + 1] <= 0.0))
        });
        for k in 0..3 {
            let g = v.gains[k];
            // The floor: Kd_j >= |F| / y_k on every axis keeps the yield's size
            // sqrt(sum (F_j / Kd_j)^2) within y_k.
            let floor = if yield_max[k] > 0.0 && !guarded[k] {
                (force[k] / yield_max[k]).min(g.kd_max)
            } else {
                g.kd_max
            };
            v.stiffen(
                k,
                &mut self.gains[k],
                &wanted[k],
                floor,
                &errors[k],
                input.dt,
            );
        }
    }
}

impl RingVariable {
    /// The band's stiffness per ring (smoothed), and the force its floor is worked out for (the
    /// larger of the measured force's size and the band's top).
    fn band(
        &mut self,
        chi: &[[f64; 6]; 3],
        desired_rings: &[Pose; 3],
        input: &MachineControlInput,
    ) -> ([[Option<f64>; 3]; 3], [f64; 3]) {
        let mut wanted = [[None; 3]; 3];
        let mut force = [0.0; 3];
        for k in 0..3 {
            let g = self.gains[k];
            let mut est = self.estimate[k];
            for (j, &x) in chi[k].iter().take(3).enumerate() {
                // max/min, not clamp: a non-finite measurement must not panic here (the law's
                // non-finite forces report it as a divergence).
                est.rest[j] = est.rest[j]
                    .max(x - self.max_rest_offset_m)
                    .min(x + self.max_rest_offset_m);
            }
            let p = desired_rings[k].position;
            wanted[k] = band_stiffness(&g, &est, &[p.x, p.y, p.z], self.min_axis_stiffness);
            let a = input.dt / (self.kd_smoothing_s + input.dt);
            for (w, s) in wanted[k].iter_mut().zip(&mut self.smoothed[k]) {
                *s = match (*w, *s) {
                    (Some(w), Some(s)) => Some(s * (w / s).powf(a)),
                    (w, _) => w,
                };
                *w = *s;
            }
            force[k] = input.wrench[k].fixed_rows::<3>(0).norm().max(g.band_hi_n);
        }
        (wanted, force)
    }

    /// Ring k's stiffness moved to the band's (at least `floor`) on each translation, each rise
    /// paid from its tank; a rise the tank cannot pay is refused, but never below the floor.
    fn stiffen(
        &mut self,
        k: usize,
        gk: &mut ImpedanceGains,
        wanted: &[Option<f64>; 3],
        floor: f64,
        (e, e_d): &(Vec6, Vec6),
        dt: f64,
    ) {
        let g = self.gains[k];
        let tank = &mut self.tanks[k];
        for j in 0..3 {
            tank.refill(gk.cd[j] * e_d[j] * e_d[j] * dt, &g);
            let want = match wanted[j] {
                Some(w) => w.max(floor),
                // No band's stiffness: at least the floor (a rise to it paid for as any).
                None if gk.kd[j] < floor => floor,
                None => continue,
            };
            if want == gk.kd[j] {
                continue;
            }
            if !tank.pay(gk.kd[j], want, e[j], &g) {
                // A rise the tank cannot pay: refused, but never below the stroke floor
                // (safety over passivity; the ledger books the energy forced).
                if gk.kd[j] >= floor {
                    continue;
                }
                tank.force(gk.kd[j], floor, e[j], &g);
                gk.kd[j] = floor;
                gk.cd[j] = 2.0 * g.zeta * (floor * gk.md[j]).sqrt();
                continue;
            }
            gk.kd[j] = want;
            gk.cd[j] = 2.0 * g.zeta * (want * gk.md[j]).sqrt();
        }
    }
}

/// The yield each ring may take. A translation of ring k by y moves the platform points of SGP k
/// (ring k on top) and the base points of SGP k+1, and so their limb lengths, by at most y; SGP
/// j's limbs move with both its rings (j-1 below, the hip for SGP1, and j), so SGP j's stroke
/// left is shared between them, in proportion to the yield each would take at the band's
/// stiffness (`wish`): y_(j-1) + y_j <= left_j on every SGP, whichever yields.
fn shared_yield(stroke: &[f64; 3], wish: &[f64; 3]) -> [f64; 3] {
    let share = |j: usize, ring: usize| {
        if j == 0 {
            return stroke[0];
        }
        let (lo, hi) = (wish[j - 1], wish[j]);
        let w = if lo + hi > 0.0 {
            (if ring == j { hi } else { lo }) / (lo + hi)
        } else {
            0.5
        };
        stroke[j] * w
    };
    [
        share(0, 0).min(share(1, 0)),
        share(1, 1).min(share(2, 1)),
        share(2, 2),
    ]
}

/// Ring pose error in {H}: position and the rotation vector of R_d R^T; the twist's error.
fn ring_error(desired: &(Pose, Twist), actual: &(Pose, Twist)) -> (Vec6, Vec6) {
    let dp = desired.0.position - actual.0.position;
    let dr: Vec3 = (desired.0.rotation * actual.0.rotation.inverse()).scaled_axis();
    (
        Vec6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z),
        desired.1.to_vector() - actual.1.to_vector(),
    )
}

impl MachineController for RingImpedanceController {
    fn name(&self) -> &'static str {
        if self.variable.is_some() {
            "vic-rings"
        } else {
            "ic-rings"
        }
    }

    fn reset(&mut self) {
        self.gains = self.base;
        if let Some(v) = self.variable.as_mut() {
            let inertia = v.identifier.level_inertia();
            v.identifier = RingsIdentifier::new(v.identifier.settings())
                .expect("settings checked when it was made")
                .with_level_inertia(inertia);
            v.tanks = v.gains.map(|g| Tank::new(&g));
            v.smoothed = [[None; 3]; 3];
            v.estimate = [TorsoEstimate::default(); 3];
        }
    }

    fn step(&mut self, input: &MachineControlInput) -> Result<[[f64; 6]; 3], ControlError> {
        let d = input.desired;
        let desired_state = MachineState {
            pose: [d[0].pose, d[1].pose, d[2].pose],
            twist: [d[0].twist, d[1].twist, d[2].twist],
        };
        let wanted = chain_motion(
            &self.model,
            &desired_state,
            &[d[0].accel, d[1].accel, d[2].accel],
        );
        let now = chain_velocities(&self.model, input.measured);
        let desired_rings: [(Pose, Twist); 3] =
            std::array::from_fn(|k| (wanted.rings[k + 1].pose, wanted.rings[k + 1].twist));
        let rings: [(Pose, Twist); 3] =
            std::array::from_fn(|k| (now.rings[k + 1].pose, now.rings[k + 1].twist));
        let errors: [(Vec6, Vec6); 3] =
            std::array::from_fn(|k| ring_error(&desired_rings[k], &rings[k]));
        self.vary(input, &desired_rings.map(|r| r.0), &rings, &errors);
        // Each ring's acceleration from its impedance in {H} (eq 24 for the ring).
        let alpha: [Accel; 3] = std::array::from_fn(|k| {
            let g = &self.gains[k];
            let (e, e_d) = &errors[k];
            Accel::from_vector(
                &(wanted.rings[k + 1].accel.to_vector()
                    + (g.cd.component_mul(e_d) + g.kd.component_mul(e) - input.wrench[k])
                        .component_div(&g.md)),
            )
        });
        let accel = relative_accels(&self.model, input.measured, &alpha);
        match inverse_dynamics(&self.model, input.measured, &accel, input.wrench) {
            Ok(id) => Ok(id.tau),
            Err(DynamicsError::NonFinite { what }) => Err(ControlError::Diverged { what }),
            Err(e) => Err(ControlError::Dynamics(e)),
        }
    }

    fn diagnostics(&self) -> [Diagnostics; 3] {
        std::array::from_fn(|k| Diagnostics {
            kd: self.gains[k].kd,
            tank_j: self.variable.as_ref().map_or(0.0, |v| v.tanks[k].level_j),
            ..Diagnostics::default()
        })
    }

    fn parameters(&self, ring: usize) -> Vec<ParamSpec> {
        let Some(base) = self.base.get(ring) else {
            return Vec::new();
        };
        let mut out = base.specs();
        if let Some(v) = &self.variable {
            out.extend(v.gains[ring].band_specs());
        }
        out
    }

    fn set_parameter(&mut self, ring: usize, name: &str, value: f64) -> Result<(), ControlError> {
        if ring >= 3 {
            return Err(ControlError::BadParameter {
                name: name.into(),
                value,
                why: format!("ring {ring}: the machine's moving rings are 0, 1, 2"),
            });
        }
        let owner = self.name();
        if let Some(v) = self.variable.as_mut()
            && let Some(r) = v.gains[ring].set_band(name, value)
        {
            return r;
        }
        // md, cd, kd: the impedance (the variable part's starting one too).
        self.base[ring].set(name, value, owner)?;
        self.gains[ring].set(name, value, owner)?;
        if let Some(v) = self.variable.as_mut() {
            for (prefix, g) in [
                ("md", &mut v.gains[ring].base.md),
                ("cd", &mut v.gains[ring].base.cd),
                ("kd", &mut v.gains[ring].base.kd),
            ] {
                if let Some(j) = axis_of(name, prefix) {
                    g[j] = value;
                }
            }
        }
        Ok(())
    }
}
