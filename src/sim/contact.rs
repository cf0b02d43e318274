//! The planar contact of the paper's run B: a plane through x_l with normal n_l (pointing the
//! way the platform moves into it). One-sided: the platform touches it while O_B is past the
//! plane, (p - x_l) . n > 0. At first touch the contact anchors at the point of the plane under
//! O_B and the platform's orientation there; while in contact the wrench the platform exerts on
//! the environment is F_e = Ke (chi - chi_anchor) + Ce chi_d (eq 32 with damping), with
//! chi - chi_anchor = [p - p_anchor; rotation vector of R R_anchor^T]. Leaving the plane releases
//! the anchor.

use crate::model::pose::{Mat6, Pose, Twist, Vec3, Vec6};
use crate::model::torso::{Environment, EnvironmentTerms};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneContact {
    pub point: Vec3,
    /// Unit normal.
    pub normal: Vec3,
    /// Ke (diagonal): N/m for x y z, N m/rad for the rotations.
    pub stiffness: Vec6,
    /// Ce (diagonal).
    pub damping: Vec6,
    anchor: Option<Pose>,
}

impl PlaneContact {
    /// `normal` need not be unit (the paper's n_l is [-0.001 -0.002 0.001]).
    pub fn new(point: Vec3, normal: Vec3, stiffness: Vec6, damping: Vec6) -> Result<Self, String> {
        let n = normal.norm();
        if !n.is_finite() || n <= 0.0 || !point.iter().all(|v| v.is_finite()) {
            return Err("contact plane needs a finite point and a non-zero normal".into());
        }
        if !stiffness
            .iter()
            .chain(damping.iter())
            .all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err("contact stiffness and damping must be finite and >= 0".into());
        }
        Ok(Self {
            point,
            normal: normal / n,
            stiffness,
            damping,
            anchor: None,
        })
    }

    /// Signed distance of O_B past the plane (m); positive in contact.
    pub fn penetration(&self, pose: &Pose) -> f64 {
        (pose.position - self.point).dot(&self.normal)
    }

    /// Update the contact state for the pose at the start of a step; returns whether in contact.
    pub fn update(&mut self, pose: &Pose) -> bool {
        let depth = self.penetration(pose);
        if depth > 0.0 {
            if self.anchor.is_none() {
                self.anchor = Some(Pose {
                    position: pose.position - self.normal * depth,
                    rotation: pose.rotation,
                });
            }
            true
        } else {
            self.anchor = None;
            false
        }
    }

    pub fn reset(&mut self) {
        self.anchor = None;
    }

    pub fn in_contact(&self) -> bool {
        self.anchor.is_some()
    }
}

impl Environment for PlaneContact {
    fn terms(&self, pose: &Pose, twist: &Twist) -> EnvironmentTerms {
        let force = match &self.anchor {
            None => Vec6::zeros(),
            Some(a) => {
                let dp = pose.position - a.position;
                let dr = (pose.rotation * a.rotation.inverse()).scaled_axis();
                let d = Vec6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
                self.stiffness.component_mul(&d) + self.damping.component_mul(&twist.to_vector())
            }
        };
        EnvironmentTerms {
            mass: Mat6::zeros(),
            force,
        }
    }
}
