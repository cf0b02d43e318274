//! The plant: the true SGP integrated by RK4 at a fixed step (with substeps), its environment,
//! a disturbance wrench, and the actuators' limits. Every saturation is counted.

use super::contact::PlaneContact;
use crate::model::dynamics::DynamicsError;
use crate::model::integrator::{PlatformState, acceleration, rk4_step};
use crate::model::kinematics::inverse_kinematics;
use crate::model::pose::{Pose, Twist, Vec6};
use crate::model::sgp::{Sgp, StrokeExceeded};
use crate::model::torso::{Environment, EnvironmentTerms, Torso};
use std::fmt;

/// What the platform pushes on.
#[derive(Clone, Debug, PartialEq)]
pub enum EnvironmentModel {
    /// The torso of eq 18 (always in contact: its springs are attached).
    Torso(Torso),
    /// The one-sided planar contact of run B.
    Plane(PlaneContact),
}

impl Environment for EnvironmentModel {
    fn terms(&self, pose: &Pose, twist: &Twist) -> EnvironmentTerms {
        match self {
            Self::Torso(t) => t.terms(pose, twist),
            Self::Plane(p) => p.terms(pose, twist),
        }
    }
}

impl EnvironmentModel {
    /// Update contact state at the start of a step; returns whether the platform is in contact.
    fn update(&mut self, pose: &Pose) -> bool {
        match self {
            Self::Torso(t) => !t.elements.is_empty(),
            Self::Plane(p) => p.update(pose),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Plane(p) => p.reset(),
            Self::Torso(t) => t.time = 0.0,
        }
    }

    /// The time a changing torso is at (a plane does not change).
    fn set_time(&mut self, t: f64) {
        if let Self::Torso(torso) = self {
            torso.time = t;
        }
    }

    fn has_mass(&self) -> bool {
        matches!(self, Self::Torso(t) if t.elements.iter().any(|e| e.mass > 0.0))
    }
}

/// A change of the environment a run presses on (a sweep's torso and contact parameters):
/// stiffness and damping scaled, and the run-B plane moved along its normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvironmentChange {
    /// Factor on every stiffness (the plane's Ke, the torso's pads and spine segments).
    pub stiffness_scale: f64,
    /// Factor on every damping.
    pub damping_scale: f64,
    /// The plane moved along its normal (m; positive: the platform meets it later). Only a plane
    /// has an offset: a torso's springs are attached at rest.
    pub plane_offset_m: f64,
}

impl EnvironmentChange {
    pub const NONE: Self = Self {
        stiffness_scale: 1.0,
        damping_scale: 1.0,
        plane_offset_m: 0.0,
    };

    fn check_scales(&self) -> Result<(), String> {
        for (name, v) in [
            ("stiffness scale", self.stiffness_scale),
            ("damping scale", self.damping_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "the environment's {name} {v} must be finite and >= 0"
                ));
            }
        }
        if !self.plane_offset_m.is_finite() {
            return Err(format!(
                "the contact plane's offset {} m is not finite",
                self.plane_offset_m
            ));
        }
        Ok(())
    }

    /// Apply to a single SGP's environment.
    pub fn apply(&self, env: &mut EnvironmentModel) -> Result<(), String> {
        self.check_scales()?;
        match env {
            EnvironmentModel::Plane(p) => {
                p.stiffness *= self.stiffness_scale;
                p.damping *= self.damping_scale;
                p.point += p.normal * self.plane_offset_m;
            }
            EnvironmentModel::Torso(t) => {
                if self.plane_offset_m != 0.0 {
                    return Err(
                        "a contact-plane offset needs a run with the plane (runs B and C); this run presses on a torso".into(),
                    );
                }
                for e in &mut t.elements {
                    e.stiffness *= self.stiffness_scale;
                    e.damping *= self.damping_scale;
                }
            }
        }
        Ok(())
    }

    /// Apply to the machine's coupled torso: its pads and its spine segments.
    pub fn apply_torso(
        &self,
        torso: &mut crate::model::coupled_torso::CoupledTorso,
    ) -> Result<(), String> {
        self.check_scales()?;
        if self.plane_offset_m != 0.0 {
            return Err(
                "a contact-plane offset needs a run with the plane (runs B and C); the machine presses on its coupled torso".into(),
            );
        }
        for level in &mut torso.levels {
            for pad in &mut level.pads {
                pad.stiffness *= self.stiffness_scale;
                pad.damping *= self.damping_scale;
            }
        }
        // The spine's stiffness and its damping (beta K) scaled as the pads'.
        torso.spine_scale *= self.stiffness_scale;
        if self.stiffness_scale > 0.0 {
            torso.spine_damping_s *= self.damping_scale / self.stiffness_scale;
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum PlantError {
    Dynamics(DynamicsError),
    /// A limb left its actuator's stroke.
    StrokeEnd {
        limb: usize,
        length: f64,
        min: f64,
        max: f64,
    },
}

impl PlantError {
    /// A limb left its stroke, as `Sgp::outside_stroke` found it.
    pub fn stroke_end(e: StrokeExceeded) -> Self {
        Self::StrokeEnd {
            limb: e.limb,
            length: e.length,
            min: e.min,
            max: e.max,
        }
    }
}

impl fmt::Display for PlantError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Dynamics(e) => write!(f, "plant: {e}"),
            Self::StrokeEnd {
                limb,
                length,
                min,
                max,
            } => write!(
                f,
                "limb {} reached the end of its stroke: {:.2} mm outside {:.2}..{:.2} mm",
                limb + 1,
                length * 1e3,
                min * 1e3,
                max * 1e3
            ),
        }
    }
}

/// What one plant step applied and found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantStep {
    /// Actuator forces applied (after the limit).
    pub tau: [f64; 6],
    /// Whether any actuator saturated in this step.
    pub saturated: bool,
}

pub struct Plant {
    pub sgp: Sgp,
    pub environment: EnvironmentModel,
    pub state: PlatformState,
    initial: PlatformState,
    pub disturbance: Vec6,
    pub substeps: usize,
    /// Steps in which each actuator's command exceeded its limit.
    pub saturations: [u64; 6],
    contact: bool,
    /// Time since the start (s): a changing torso's clock. Within an RK4 sub-step the torso
    /// is held at the sub-step's start (its changes take 0.2 s and more; a sub-step is 1 ms).
    pub time: f64,
}

impl Plant {
    pub fn new(sgp: Sgp, environment: EnvironmentModel, start: Pose, substeps: usize) -> Self {
        let state = PlatformState {
            pose: start,
            twist: Twist::default(),
        };
        let mut p = Self {
            sgp,
            environment,
            state,
            initial: state,
            disturbance: Vec6::zeros(),
            substeps: substeps.max(1),
            saturations: [0; 6],
            contact: false,
            time: 0.0,
        };
        p.reset();
        p
    }

    pub fn reset(&mut self) {
        self.state = self.initial;
        self.saturations = [0; 6];
        self.time = 0.0;
        self.environment.reset();
        self.contact = self.environment.update(&self.state.pose);
    }

    pub fn in_contact(&self) -> bool {
        self.contact
    }

    /// The true wrench the platform exerts on the environment now, for the applied forces `tau`
    /// (needed when the environment has mass, whose force depends on the acceleration).
    pub fn wrench(&self, tau: &[f64; 6]) -> Result<Vec6, PlantError> {
        let terms = self.environment.terms(&self.state.pose, &self.state.twist);
        if self.environment.has_mass() {
            let acc = acceleration(
                &self.sgp,
                &self.environment,
                &self.state,
                tau,
                &self.disturbance,
            )
            .map_err(PlantError::Dynamics)?;
            Ok(terms.mass * acc.to_vector() + terms.force)
        } else {
            Ok(terms.force)
        }
    }

    /// The forces the actuators can apply for a command: each clamped to +-max_force (a
    /// non-finite command gives 0), and which of them were limited.
    pub fn limit(&self, command: &[f64; 6]) -> ([f64; 6], [bool; 6]) {
        self.sgp.actuator.limit(command)
    }

    /// Apply the limited forces (counting saturations) and advance by dt.
    pub fn step(&mut self, command: &[f64; 6], dt: f64) -> Result<PlantStep, PlantError> {
        let (tau, limited) = self.limit(command);
        for (count, l) in self.saturations.iter_mut().zip(limited) {
            *count += u64::from(l);
        }
        let saturated = limited.iter().any(|l| *l);
        let h = dt / self.substeps as f64;
        for _ in 0..self.substeps {
            self.environment.set_time(self.time);
            self.contact = self.environment.update(&self.state.pose);
            self.state = rk4_step(
                &self.sgp,
                &self.environment,
                &self.state,
                &tau,
                &self.disturbance,
                h,
            )
            .map_err(PlantError::Dynamics)?;
            self.time += h;
        }
        self.environment.set_time(self.time);
        self.contact = self.environment.update(&self.state.pose);
        let limbs = inverse_kinematics(&self.sgp, &self.state.pose);
        if let Some(e) = self.sgp.outside_stroke(&limbs.length, 0.0) {
            return Err(PlantError::stroke_end(e));
        }
        Ok(PlantStep { tau, saturated })
    }
}
