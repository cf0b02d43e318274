//! What to draw for one scene frame: mesh instances (scan, rings, limbs as cylinders, pads as
//! discs, arrows, vertebrae) and line segments (grid, axes, spine). CPU only, so the studio, the
//! recorder and the tests all see the same list; the GPU part only uploads and draws it.

use super::camera::OrbitCamera;
use crate::model::pose::{Pose, Vec3 as DVec3};
use crate::scene::{SceneFrame, SceneStatic};
use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Mat4, Quat, Vec3, Vec4};

/// Which layers are on, and how the torso is shown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layers {
    pub scan: bool,
    pub rings: bool,
    pub limbs: bool,
    pub pads: bool,
    pub wrenches: bool,
    pub spine: bool,
    pub ghost: bool,
    pub grid: bool,
    /// Opacity of the torso scan, 0 (invisible) to 1.
    pub torso_opacity: f32,
}

impl Default for Layers {
    fn default() -> Self {
        Self {
            scan: true,
            rings: true,
            limbs: true,
            pads: true,
            wrenches: true,
            spine: true,
            ghost: true,
            grid: true,
            torso_opacity: 0.35,
        }
    }
}

/// The meshes the renderer holds: the patient's (uploaded once per patient) and unit primitives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MeshId {
    Scan,
    Ring(usize),
    /// Radius 1, from z = 0 to z = 1.
    Cylinder,
    /// Base radius 1 at z = 0, apex at z = 1.
    Cone,
    /// Radius 1.
    Sphere,
}

/// One drawn copy of a mesh: model matrix, normal matrix (inverse transpose, columns padded to
/// vec4) and linear RGBA colour. The layout matches `shaders/mesh.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Instance {
    pub model: [[f32; 4]; 4],
    pub normal: [[f32; 4]; 3],
    pub color: [f32; 4],
}

impl Instance {
    pub fn new(model: Mat4, color: Vec4) -> Self {
        let n = Mat3::from_mat4(model).inverse().transpose();
        Self {
            model: model.to_cols_array_2d(),
            normal: [
                n.x_axis.extend(0.0).to_array(),
                n.y_axis.extend(0.0).to_array(),
                n.z_axis.extend(0.0).to_array(),
            ],
            color: color.to_array(),
        }
    }
}

/// A line vertex (position, linear RGBA), as `shaders/lines.wgsl` reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct LineVertex {
    pub position: [f32; 3],
    pub color: [f32; 4],
}

/// Consecutive instances of one mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub mesh: MeshId,
    pub first: u32,
    pub count: u32,
    /// Drawn after every opaque batch, blended, without depth writes.
    pub transparent: bool,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct DrawList {
    pub instances: Vec<Instance>,
    pub batches: Vec<Batch>,
    /// Pairs of vertices (a line list).
    pub lines: Vec<LineVertex>,
}

/// Colours (linear RGB).
pub mod palette {
    use glam::Vec3;
    pub const SKIN: Vec3 = Vec3::new(0.80, 0.55, 0.42);
    pub const RING: Vec3 = Vec3::new(0.16, 0.32, 0.62);
    pub const GHOST: Vec3 = Vec3::new(0.20, 0.75, 0.35);
    pub const NO_DATA: Vec3 = Vec3::new(0.45, 0.45, 0.48);
    pub const FORCE: Vec3 = Vec3::new(0.95, 0.45, 0.05);
    pub const MOMENT: Vec3 = Vec3::new(0.55, 0.20, 0.80);
    pub const SPINE: Vec3 = Vec3::new(0.92, 0.90, 0.80);
    pub const DRIVEN: Vec3 = Vec3::new(0.95, 0.15, 0.55);
    pub const GRID: Vec3 = Vec3::new(0.06, 0.065, 0.075);
    pub const BACKGROUND: [f64; 4] = [0.012, 0.014, 0.020, 1.0];
}

/// Utilisation of a limit (0 = none, 1 = at the limit) as green -> yellow -> red; past the limit
/// stays red. `None` (the source has no value) is grey.
pub fn utilisation_color(u: Option<f64>) -> Vec3 {
    match u {
        None => palette::NO_DATA,
        Some(u) if !u.is_finite() => Vec3::new(1.0, 0.0, 1.0),
        Some(u) => {
            let u = u.clamp(0.0, 1.0) as f32;
            let green = Vec3::new(0.10, 0.70, 0.20);
            let yellow = Vec3::new(0.95, 0.80, 0.05);
            let red = Vec3::new(0.90, 0.05, 0.05);
            if u < 0.5 {
                green.lerp(yellow, 2.0 * u)
            } else {
                yellow.lerp(red, 2.0 * u - 1.0)
            }
        }
    }
}

/// How long the wrench arrows are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArrowScale {
    /// m per N.
    pub force: f64,
    /// m per N m.
    pub moment: f64,
}

impl Default for ArrowScale {
    fn default() -> Self {
        Self {
            force: 0.004,
            moment: 0.1,
        }
    }
}

pub fn v3(v: &DVec3) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

pub fn pose_matrix(p: &Pose) -> Mat4 {
    let q = p.rotation.quaternion();
    Mat4::from_rotation_translation(
        Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
        v3(&p.position),
    )
}

/// A unit primitive along the segment a -> b with the given radius.
fn along(a: Vec3, b: Vec3, radius: f32) -> Option<Mat4> {
    let d = b - a;
    let len = d.length();
    if !(len > 1e-9 && len.is_finite() && a.is_finite()) {
        return None;
    }
    let rot = Quat::from_rotation_arc(Vec3::Z, d / len);
    Some(Mat4::from_scale_rotation_translation(
        Vec3::new(radius, radius, len),
        rot,
        a,
    ))
}

/// Axis-aligned bounds of the scan in {P} (the camera frames these).
pub fn scan_bounds(statics: &SceneStatic) -> (Vec3, Vec3) {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in &statics.scan.positions {
        let p = v3(p);
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (Vec3::splat(-0.5), Vec3::splat(0.5))
    }
}

struct Builder {
    list: DrawList,
}

impl Builder {
    fn push(&mut self, mesh: MeshId, transparent: bool, instance: Instance) {
        let n = self.list.instances.len() as u32;
        self.list.instances.push(instance);
        match self.list.batches.last_mut() {
            Some(b) if b.mesh == mesh && b.transparent == transparent && b.first + b.count == n => {
                b.count += 1;
            }
            _ => self.list.batches.push(Batch {
                mesh,
                first: n,
                count: 1,
                transparent,
            }),
        }
    }

    fn line(&mut self, a: Vec3, b: Vec3, color: Vec3) {
        let c = color.extend(1.0).to_array();
        self.list.lines.push(LineVertex {
            position: a.to_array(),
            color: c,
        });
        self.list.lines.push(LineVertex {
            position: b.to_array(),
            color: c,
        });
    }

    /// Shaft and head from `a` along `v`.
    fn arrow(&mut self, a: Vec3, v: Vec3, radius: f32, color: Vec3) {
        let len = v.length();
        if !(len > 1e-6 && len.is_finite()) {
            return;
        }
        let dir = v / len;
        let head = (6.0 * radius).min(0.4 * len);
        let c = color.extend(1.0);
        if let Some(m) = along(a, a + dir * (len - head), radius) {
            self.push(MeshId::Cylinder, false, Instance::new(m, c));
        }
        if let Some(m) = along(a + dir * (len - head), a + v, 2.5 * radius) {
            self.push(MeshId::Cone, false, Instance::new(m, c));
        }
    }

    /// The rings at their poses.
    fn rings(&mut self, frame: &SceneFrame) {
        for (k, pose) in frame.rings.iter().enumerate() {
            let m = pose_matrix(pose);
            self.push(
                MeshId::Ring(k),
                false,
                Instance::new(m, palette::RING.extend(1.0)),
            );
        }
    }

    /// Each limb a cylinder coloured by its utilisation, its joints spheres.
    fn limbs(&mut self, frame: &SceneFrame) {
        for sgp in &frame.limbs {
            for limb in sgp {
                if let Some(m) = along(v3(&limb.base), v3(&limb.platform), 0.006) {
                    let c = utilisation_color(limb.utilisation).extend(1.0);
                    self.push(MeshId::Cylinder, false, Instance::new(m, c));
                }
            }
        }
        for sgp in &frame.limbs {
            for limb in sgp {
                for p in [limb.base, limb.platform] {
                    let m = Mat4::from_scale_rotation_translation(
                        Vec3::splat(0.008),
                        Quat::IDENTITY,
                        v3(&p),
                    );
                    self.push(
                        MeshId::Sphere,
                        false,
                        Instance::new(m, Vec4::new(0.7, 0.7, 0.72, 1.0)),
                    );
                }
            }
        }
    }

    /// Each pad a disc 30 mm across, 5 mm thick, coloured by its utilisation.
    fn pads(&mut self, frame: &SceneFrame) {
        for ring in &frame.pads {
            for pad in ring {
                let n = v3(&pad.normal).normalize_or_zero();
                let p = v3(&pad.position);
                // A disc 30 mm across, 5 mm thick, its face on the skin side.
                if let Some(m) = along(p - 0.005 * n, p, 0.015) {
                    let c = utilisation_color(pad.utilisation).extend(1.0);
                    self.push(MeshId::Cylinder, false, Instance::new(m, c));
                }
            }
        }
    }

    /// Each contact wrench: its force and its moment as arrows.
    fn wrenches(&mut self, frame: &SceneFrame, scale: &ArrowScale) {
        for w in frame.wrenches.iter().flatten() {
            let o = v3(&w.origin);
            self.arrow(o, v3(&w.force) * scale.force as f32, 0.004, palette::FORCE);
            self.arrow(
                o,
                v3(&w.moment) * scale.moment as f32,
                0.003,
                palette::MOMENT,
            );
        }
    }

    /// The vertebrae (the driven ones larger) and the line through them.
    fn spine(&mut self, frame: &SceneFrame) {
        let driven: Vec<usize> = crate::model::machine::RING_NAMES[1..]
            .iter()
            .filter_map(|l| crate::patient::spine::vertebra_index(l))
            .collect();
        for (i, c) in frame.spine.iter().enumerate() {
            let is_driven = driven.contains(&i);
            let r = if is_driven { 0.011 } else { 0.007 };
            let color = if is_driven {
                palette::DRIVEN
            } else {
                palette::SPINE
            };
            let m = Mat4::from_scale_rotation_translation(Vec3::splat(r), Quat::IDENTITY, v3(c));
            self.push(MeshId::Sphere, false, Instance::new(m, color.extend(1.0)));
        }
        for w in frame.spine.windows(2) {
            self.line(v3(&w[0]), v3(&w[1]), palette::SPINE);
        }
    }

    /// A floor grid under the scan, 50 mm a square, and the axes of {P} at S1.
    fn grid(&mut self, lo: Vec3, hi: Vec3) {
        let z = lo.z - 0.02;
        let step = 0.05;
        let half = 10;
        let c = 0.5 * (lo + hi);
        let (cx, cy) = ((c.x / step).round() * step, (c.y / step).round() * step);
        for i in -half..=half {
            let o = i as f32 * step;
            let e = half as f32 * step;
            let color = if i % 2 == 0 {
                palette::GRID
            } else {
                palette::GRID * 0.6
            };
            self.line(
                Vec3::new(cx + o, cy - e, z),
                Vec3::new(cx + o, cy + e, z),
                color,
            );
            self.line(
                Vec3::new(cx - e, cy + o, z),
                Vec3::new(cx + e, cy + o, z),
                color,
            );
        }
        // {P}'s axes at S1: x anterior red, y left green, z cranial blue, 100 mm.
        self.line(Vec3::ZERO, Vec3::X * 0.1, Vec3::new(0.9, 0.1, 0.1));
        self.line(Vec3::ZERO, Vec3::Y * 0.1, Vec3::new(0.1, 0.8, 0.1));
        self.line(Vec3::ZERO, Vec3::Z * 0.1, Vec3::new(0.2, 0.3, 1.0));
    }

    /// The planned rings, ghosted (the hip has none).
    fn ghost(&mut self, frame: &SceneFrame) {
        for (k, pose) in frame.ghost.iter().enumerate().skip(1) {
            let m = pose_matrix(pose);
            self.push(
                MeshId::Ring(k),
                true,
                Instance::new(m, palette::GHOST.extend(0.25)),
            );
        }
    }
}

/// The draw list of one frame.
pub fn build(
    statics: &SceneStatic,
    frame: &SceneFrame,
    layers: &Layers,
    scale: &ArrowScale,
) -> DrawList {
    let mut b = Builder {
        list: DrawList::default(),
    };
    let (lo, hi) = scan_bounds(statics);
    if layers.rings {
        b.rings(frame);
    }
    if layers.limbs {
        b.limbs(frame);
    }
    if layers.pads {
        b.pads(frame);
    }
    if layers.wrenches {
        b.wrenches(frame, scale);
    }
    if layers.spine {
        b.spine(frame);
    }
    if layers.grid {
        b.grid(lo, hi);
    }
    // Transparent layers last: the ghost rings, then the torso.
    if layers.ghost {
        b.ghost(frame);
    }
    if layers.scan && layers.torso_opacity > 0.0 {
        let a = layers.torso_opacity.clamp(0.0, 1.0);
        b.push(
            MeshId::Scan,
            a < 1.0,
            Instance::new(Mat4::IDENTITY, palette::SKIN.extend(a)),
        );
    }
    b.list
}

/// The default camera for a scene: the scan framed from posterior-left.
pub fn default_camera(statics: &SceneStatic) -> OrbitCamera {
    let (lo, hi) = scan_bounds(statics);
    OrbitCamera::framing(lo, hi, super::camera::ViewPreset::Oblique)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_runs_green_to_red_and_marks_missing_data() {
        let g = utilisation_color(Some(0.0));
        let r = utilisation_color(Some(1.0));
        assert!(g.y > g.x && r.x > r.y);
        assert_eq!(utilisation_color(Some(3.0)), r);
        assert_eq!(utilisation_color(None), palette::NO_DATA);
    }

    #[test]
    fn a_unit_cylinder_placed_along_a_segment_reaches_both_ends() {
        let (a, b) = (Vec3::new(0.1, 0.2, 0.3), Vec3::new(-0.2, 0.4, 0.9));
        let m = along(a, b, 0.01).unwrap();
        assert!((m.transform_point3(Vec3::ZERO) - a).length() < 1e-6);
        assert!((m.transform_point3(Vec3::Z) - b).length() < 1e-6);
        // A point on the unit rim is `radius` away from the axis.
        let rim = m.transform_point3(Vec3::X);
        let axis = (b - a).normalize();
        let off = (rim - a) - axis * (rim - a).dot(axis);
        assert!((off.length() - 0.01).abs() < 1e-6);
        assert!(along(a, a, 0.01).is_none());
    }
}
