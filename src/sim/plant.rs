//! The plant: the true SGP integrated by RK4 at a fixed step (with substeps), its environment,
//! a disturbance wrench, and the actuators' limits. Every saturation is counted.

use super::contact::PlaneContact;
use crate::model::dynamics::DynamicsError;
use crate::model::integrator::{PlatformState, acceleration, rk4_step};
use crate::model::kinematics::inverse_kinematics;
use crate::model::pose::{Pose, Twist, Vec6};
use crate::model::sgp::Sgp;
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
        if let Self::Plane(p) = self {
            p.reset();
        }
    }

    fn has_mass(&self) -> bool {
        matches!(self, Self::Torso(t) if t.elements.iter().any(|e| e.mass > 0.0))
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
        };
        p.reset();
        p
    }

    pub fn reset(&mut self) {
        self.state = self.initial;
        self.saturations = [0; 6];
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
        let max = self.sgp.actuator.max_force;
        let mut tau = [0.0; 6];
        let mut limited = [false; 6];
        for i in 0..6 {
            let c = if command[i].is_finite() {
                command[i]
            } else {
                0.0
            };
            tau[i] = c.clamp(-max, max);
            limited[i] = c != tau[i] || !command[i].is_finite();
        }
        (tau, limited)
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
        }
        self.contact = self.environment.update(&self.state.pose);
        let limbs = inverse_kinematics(&self.sgp, &self.state.pose);
        for (i, &l) in limbs.length.iter().enumerate() {
            let (min, max) = self.sgp.length_range(i);
            if l < min || l > max {
                return Err(PlantError::StrokeEnd {
                    limb: i,
                    length: l,
                    min,
                    max,
                });
            }
        }
        Ok(PlantStep { tau, saturated })
    }
}
