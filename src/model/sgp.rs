//! The immutable model of one Stewart-Gough platform (SGP): joint geometry, inertia, actuator
//! limits and the modelling choices the paper leaves open. Built once (from TOML by
//! `crate::io::sgp_toml`, or in code) and never changed during a run.

use super::pose::{Mat3, Vec3};
use std::fmt;

/// Which transverse inertia Ixx enters eqs 12 and 15.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransverseInertia {
    /// The paper's wording: "the moment of inertia of the cylinder".
    Cylinder,
    /// What the kinetic energy of the two limb bodies gives: cylinder plus piston (default).
    CylinderPlusPiston,
}

/// Which limb Coriolis matrix C_i enters eq 9.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoriolisForm {
    /// Eq 14 with m_co re-derived from the limb's Lagrangian (docs/model.md, "Coriolis"):
    /// m_co = m2 (l - c2) / l - (Ixx + l^2 m_ce) / l^2. Default.
    Derived,
    /// Eq 14 and eq 15 as printed: m_co = m1 c1 / l - (Ixx + l^2 m_ce) / l^2.
    PaperEq14,
}

/// Mass properties of one S-P-S limb (all six limbs are the same actuator model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limb {
    /// m1, cylinder mass (kg).
    pub cylinder_mass: f64,
    /// m2, piston mass (kg).
    pub piston_mass: f64,
    /// c1, distance of the cylinder's centre of mass from A_i (m).
    pub cylinder_com: f64,
    /// c2, distance of the piston's centre of mass from B_i (m).
    pub piston_com: f64,
    /// Cylinder principal inertia about its centre of mass, [transverse, transverse, axial] (kg m^2).
    pub cylinder_inertia: Vec3,
    /// Piston principal inertia about its centre of mass (kg m^2).
    pub piston_inertia: Vec3,
}

/// Linear actuator limits (Actuonix P16-50-64-12-P).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Actuator {
    /// Peak force (N).
    pub max_force: f64,
    /// Stroke (m).
    pub stroke: f64,
    /// Joint-to-joint length of each limb when fully retracted (m); limb i spans
    /// `[retracted_length[i], retracted_length[i] + stroke]`. Per limb, because the mounts of a
    /// ring fitted to a patient differ (docs/model.md, "Actuator stroke").
    pub retracted_length: [f64; 6],
}

impl Actuator {
    /// The forces the actuators can apply for a command: each clamped to +-max_force (a
    /// non-finite command gives 0), and which of them were limited. The one clamp of every
    /// commanded force (the single-SGP plant, the machine loop, the software rig).
    pub fn limit(&self, command: &[f64; 6]) -> ([f64; 6], [bool; 6]) {
        let max = self.max_force;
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

    /// How much of the stroke a limb `extension` (m) from full retraction uses: twice its
    /// distance from mid-stroke, so that it reaches `stroke` at either end. The one measure of
    /// stroke use of the plan's check, the studio's safety panel and the live limits.
    pub fn stroke_used_at(&self, extension: f64) -> f64 {
        2.0 * (extension - 0.5 * self.stroke).abs()
    }

    /// [`Self::stroke_used_at`] of limb `i` (0-based) at `length` (m, joint to joint).
    pub fn stroke_used(&self, i: usize, length: f64) -> f64 {
        self.stroke_used_at(length - self.retracted_length[i])
    }
}

/// A limb outside its actuator's stroke: which (0-based), its length and the stroke's range (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrokeExceeded {
    pub limb: usize,
    pub length: f64,
    pub min: f64,
    pub max: f64,
}

/// Where the geometry comes from: measured (paper's Table 1) or derived from a patient scan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Provenance {
    Measured(String),
    Derived(String),
}

/// One SGP. `a_i` in {A}, `b_i` in {B}; O_B is the platform's centre of mass.
#[derive(Clone, Debug, PartialEq)]
pub struct Sgp {
    pub name: String,
    pub provenance: Provenance,
    pub base_joints: [Vec3; 6],
    pub platform_joints: [Vec3; 6],
    /// m_p (kg).
    pub platform_mass: f64,
    /// I_p about O_B in {B} (kg m^2).
    pub platform_inertia: Mat3,
    pub limb: Limb,
    pub actuator: Actuator,
    /// Gravity in {A} (m/s^2).
    pub gravity: Vec3,
    pub transverse_inertia: TransverseInertia,
    pub coriolis: CoriolisForm,
}

/// A model value that cannot describe a physical SGP.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelError {
    pub what: String,
    pub why: String,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.what, self.why)
    }
}

impl std::error::Error for ModelError {}

impl Sgp {
    /// Ixx of eqs 12 and 15, following the chosen [`TransverseInertia`]. The limb's spin about
    /// its own axis is not defined by S-P-S joints, so the limb is treated as transversely
    /// isotropic with the first (x) principal moment of each body.
    pub fn ixx(&self) -> f64 {
        match self.transverse_inertia {
            TransverseInertia::Cylinder => self.limb.cylinder_inertia.x,
            TransverseInertia::CylinderPlusPiston => {
                self.limb.cylinder_inertia.x + self.limb.piston_inertia.x
            }
        }
    }

    /// Transverse inertia of the cylinder and the piston as the energy of the bodies uses them
    /// (consistent with [`Sgp::ixx`]).
    pub fn body_transverse_inertia(&self) -> (f64, f64) {
        match self.transverse_inertia {
            TransverseInertia::Cylinder => (self.limb.cylinder_inertia.x, 0.0),
            TransverseInertia::CylinderPlusPiston => {
                (self.limb.cylinder_inertia.x, self.limb.piston_inertia.x)
            }
        }
    }

    /// Check that every number is finite and physical. Called by every constructor path.
    pub fn validate(&self) -> Result<(), ModelError> {
        let err = |what: &str, why: &str| {
            Err(ModelError {
                what: format!("{} {what}", self.name),
                why: why.to_string(),
            })
        };
        for (i, (a, b)) in self
            .base_joints
            .iter()
            .zip(&self.platform_joints)
            .enumerate()
        {
            if !a.iter().chain(b.iter()).all(|v| v.is_finite()) {
                return err(&format!("joint {}", i + 1), "non-finite coordinate");
            }
        }
        let positive = [
            ("platform mass", self.platform_mass),
            ("cylinder mass", self.limb.cylinder_mass),
            ("piston mass", self.limb.piston_mass),
            ("actuator max_force", self.actuator.max_force),
            ("actuator stroke", self.actuator.stroke),
        ];
        for (what, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return err(what, &format!("must be finite and > 0, got {v}"));
            }
        }
        let non_negative = [
            ("cylinder_com", self.limb.cylinder_com),
            ("piston_com", self.limb.piston_com),
        ];
        for (what, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return err(what, &format!("must be finite and >= 0, got {v}"));
            }
        }
        let inertias = [
            ("platform inertia", self.platform_inertia.diagonal()),
            ("cylinder inertia", self.limb.cylinder_inertia),
            ("piston inertia", self.limb.piston_inertia),
        ];
        for (what, v) in inertias {
            if !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return err(what, "principal moments must be finite and >= 0");
            }
        }
        if !self.platform_inertia.iter().all(|x| x.is_finite())
            || (self.platform_inertia - self.platform_inertia.transpose()).norm() > 0.0
        {
            return err("platform inertia", "must be a finite symmetric matrix");
        }
        if !self
            .actuator
            .retracted_length
            .iter()
            .all(|l| l.is_finite() && *l > 0.0)
        {
            return err("actuator retracted_length", "must be finite and > 0");
        }
        if !self.gravity.iter().all(|v| v.is_finite()) {
            return err("gravity", "non-finite");
        }
        Ok(())
    }

    /// Length range [min, max] of limb i allowed by the actuator stroke.
    pub fn length_range(&self, i: usize) -> (f64, f64) {
        let r = self.actuator.retracted_length[i];
        (r, r + self.actuator.stroke)
    }

    /// The first limb of `lengths` (m) outside its stroke by more than `tolerance` (m), if any:
    /// the one stroke check (the plants, the machine loop, the software rig, the analyses). A
    /// non-finite length is outside.
    pub fn outside_stroke(&self, lengths: &[f64; 6], tolerance: f64) -> Option<StrokeExceeded> {
        (0..6).find_map(|limb| {
            let (min, max) = self.length_range(limb);
            let length = lengths[limb];
            (!(min - tolerance..=max + tolerance).contains(&length)).then_some(StrokeExceeded {
                limb,
                length,
                min,
                max,
            })
        })
    }
}
