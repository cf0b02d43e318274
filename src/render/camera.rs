//! The orbit camera shared by the studio and the recorder, in the patient frame {P} (x anterior,
//! y to the patient's left, z cranial; metres). Pure math: usable without a GPU (picking, tests).

use glam::{Mat4, Vec3};

/// A camera orbiting a target point: yaw about {P}'s z axis (0 looks from anterior, +x), pitch
/// above the transverse plane, distance from the target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    pub target: Vec3,
    /// Azimuth of the eye about z from +x (rad).
    pub yaw: f32,
    /// Elevation of the eye (rad), kept inside (-89 deg, 89 deg).
    pub pitch: f32,
    pub distance: f32,
    /// Vertical field of view (rad).
    pub fov_y: f32,
}

/// The standard views a clinician asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewPreset {
    /// From the front (+x).
    Anterior,
    /// From the back (-x), as a scoliosis radiograph is read.
    Posterior,
    /// From the patient's left (+y).
    LateralLeft,
    /// From the patient's right (-y).
    LateralRight,
    /// From above (+z).
    Top,
    /// Posterior-left, slightly above: the default, where rings, limbs and torso all show.
    Oblique,
}

const MAX_PITCH: f32 = 89.0 * std::f32::consts::PI / 180.0;

impl OrbitCamera {
    /// A camera that frames the axis-aligned box `[lo, hi]` from `preset`.
    pub fn framing(lo: Vec3, hi: Vec3, preset: ViewPreset) -> Self {
        let target = 0.5 * (lo + hi);
        let radius = 0.5 * (hi - lo).length().max(1e-3);
        let fov_y = 35f32.to_radians();
        let mut c = Self {
            target,
            yaw: 0.0,
            pitch: 0.0,
            distance: 0.95 * radius / (0.5 * fov_y).sin(),
            fov_y,
        };
        c.set_preset(preset);
        c
    }

    pub fn set_preset(&mut self, preset: ViewPreset) {
        use std::f32::consts::PI;
        let (yaw, pitch) = match preset {
            ViewPreset::Anterior => (0.0, 0.0),
            ViewPreset::Posterior => (PI, 0.0),
            ViewPreset::LateralLeft => (0.5 * PI, 0.0),
            ViewPreset::LateralRight => (-0.5 * PI, 0.0),
            ViewPreset::Top => (PI, MAX_PITCH),
            ViewPreset::Oblique => (PI - 0.6, 0.25),
        };
        self.yaw = yaw;
        self.pitch = pitch;
    }

    /// Unit vector from the target to the eye.
    pub fn back(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        Vec3::new(cp * cy, cp * sy, sp)
    }

    pub fn eye(&self) -> Vec3 {
        self.target + self.distance * self.back()
    }

    /// Screen-right and screen-up unit vectors in {P}.
    pub fn basis(&self) -> (Vec3, Vec3) {
        let back = self.back();
        let right = Vec3::Z.cross(back).try_normalize().unwrap_or(Vec3::Y);
        (right, back.cross(right))
    }

    pub fn view(&self) -> Mat4 {
        let (_, up) = self.basis();
        Mat4::look_at_rh(self.eye(), self.target, up)
    }

    /// Right-handed perspective with wgpu's depth range [0, 1].
    pub fn projection(&self, aspect: f32) -> Mat4 {
        let near = (0.01 * self.distance).max(1e-3);
        Mat4::perspective_rh(self.fov_y, aspect.max(1e-3), near, 100.0 * self.distance)
    }

    pub fn view_projection(&self, aspect: f32) -> Mat4 {
        self.projection(aspect) * self.view()
    }

    /// Orbit by a drag of (dx, dy) in radians.
    pub fn orbit(&mut self, d_yaw: f32, d_pitch: f32) {
        self.yaw += d_yaw;
        self.pitch = (self.pitch + d_pitch).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// Move the target in the screen plane by a drag given as a fraction of the view height.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let (right, up) = self.basis();
        let height = 2.0 * self.distance * (0.5 * self.fov_y).tan();
        self.target += height * (-dx * right + dy * up);
    }

    /// Zoom by a factor (> 1 moves closer).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance / factor).clamp(1e-3, 1e3);
        }
    }

    /// The ray through pixel centre (px, py) of a `width` x `height` image (origin top left):
    /// its origin (the eye) and unit direction, for picking and for coverage checks.
    pub fn ray(&self, px: f32, py: f32, width: u32, height: u32) -> (Vec3, Vec3) {
        let (right, up) = self.basis();
        let aspect = width as f32 / height as f32;
        let half_h = (0.5 * self.fov_y).tan();
        let ndc_x = 2.0 * px / width as f32 - 1.0;
        let ndc_y = 1.0 - 2.0 * py / height as f32;
        let dir = -self.back() + ndc_x * half_h * aspect * right + ndc_y * half_h * up;
        (self.eye(), dir.normalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_through_a_projected_point_hits_it() {
        let c = OrbitCamera::framing(
            Vec3::new(-0.2, -0.2, 0.0),
            Vec3::new(0.2, 0.2, 0.6),
            ViewPreset::Oblique,
        );
        let (w, h) = (640, 480);
        let p = Vec3::new(0.05, -0.1, 0.4);
        let clip = c.view_projection(w as f32 / h as f32) * p.extend(1.0);
        let ndc = clip.truncate() / clip.w;
        let px = (ndc.x + 1.0) * 0.5 * w as f32;
        let py = (1.0 - ndc.y) * 0.5 * h as f32;
        let (o, d) = c.ray(px, py, w, h);
        let to_p = (p - o).normalize();
        assert!(to_p.dot(d) > 1.0 - 1e-6, "{to_p} vs {d}");
    }

    #[test]
    fn anterior_view_looks_along_minus_x_with_z_up() {
        let c = OrbitCamera::framing(Vec3::ZERO, Vec3::ONE, ViewPreset::Anterior);
        let (right, up) = c.basis();
        assert!((c.back() - Vec3::X).length() < 1e-6);
        assert!((up - Vec3::Z).length() < 1e-6);
        // Seen from the front, the patient's left (+y) is on the viewer's right.
        assert!((right - Vec3::Y).length() < 1e-6);
    }
}
