//! A deterministic generator of synthetic adolescent patients: the spine (C7..S1 landmarks with a
//! coronal curve of a chosen Cobb angle, thoracic kyphosis and lumbar lordosis) and the torso's
//! surface around it (elliptic sections of an adolescent's proportions, a rib hump on the convex
//! side, shoulder and waist asymmetry). Same parameters, same patient, bit for bit. Every
//! generated patient is named as synthetic.
//!
//! Frame {P}: x anterior, y to the patient's left, z superior, origin at S1. A right thoracic
//! curve is convex to the patient's right, i.e. towards -y.

use super::mesh::TriMesh;
use super::spine::{CubicSpline, VERTEBRAE, vertebra_index};
use crate::model::pose::Vec3;
use std::f64::consts::{PI, TAU};

/// The coronal deformity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CurveShape {
    /// One curve between two end vertebrae, convex to the right (`right = true`) or left.
    Single {
        cobb_deg: f64,
        upper_end: &'static str,
        lower_end: &'static str,
        right: bool,
    },
    /// A right thoracic curve (T4-T11) over a left lumbar one (T12-L4) of the given amplitudes.
    Double {
        thoracic_cobb_deg: f64,
        lumbar_cobb_deg: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticPatient {
    pub name: String,
    pub curve: CurveShape,
    /// Chord length of the spine from S1 to C7 (m).
    pub spine_length: f64,
    /// Posterior prominence of the ribs on the convex side at the apex (m).
    pub rib_hump: f64,
    /// Elevation of the convex-side shoulder (m).
    pub shoulder_asymmetry: f64,
    /// Extra depth of the waist crease on the concave side (m).
    pub waist_asymmetry: f64,
    /// Surface resolution: sections and points per section (2 (rows - 1) columns triangles).
    pub rows: usize,
    pub columns: usize,
}

impl SyntheticPatient {
    /// The shipped default: a 14-year-old's right thoracic curve of 35 deg (T4-T11), ~200k triangles.
    pub fn right_thoracic() -> Self {
        Self {
            name: "synthetic adolescent, right thoracic single curve".into(),
            curve: CurveShape::Single {
                cobb_deg: 35.0,
                upper_end: "T4",
                lower_end: "T11",
                right: true,
            },
            spine_length: 0.46,
            rib_hump: 0.018,
            shoulder_asymmetry: 0.012,
            waist_asymmetry: 0.010,
            rows: 251,
            columns: 400,
        }
    }

    /// The second shipped patient: right thoracic 30 deg over left lumbar 25 deg.
    pub fn double_curve() -> Self {
        Self {
            name: "synthetic adolescent, right thoracic and left lumbar double curve".into(),
            curve: CurveShape::Double {
                thoracic_cobb_deg: 30.0,
                lumbar_cobb_deg: 25.0,
            },
            ..Self::right_thoracic()
        }
    }
}

/// Relative segment lengths from S1 up to C7 (S1-L5, L5-L4, ..., T1-C7): lumbar vertebrae are the
/// tallest, thoracic shorten upwards.
const SEGMENTS: [f64; 18] = [
    0.040, 0.037, 0.036, 0.035, 0.034, 0.032, 0.030, 0.028, 0.027, 0.026, 0.025, 0.024, 0.023,
    0.022, 0.021, 0.020, 0.019, 0.018,
];

/// Height of every vertebra above S1 (m), in the order of [`VERTEBRAE`] (C7 first).
fn vertebra_heights(spine_length: f64) -> Vec<f64> {
    let total: f64 = SEGMENTS.iter().sum();
    let mut z = vec![0.0; VERTEBRAE.len()];
    // VERTEBRAE runs C7..S1; SEGMENTS runs from S1 upwards.
    let n = VERTEBRAE.len();
    for k in 0..SEGMENTS.len() {
        z[n - 2 - k] = z[n - 1 - k] + SEGMENTS[k] * spine_length / total;
    }
    z
}

/// The coronal tilt profile theta(z) of a curve shape: knots (z, theta) at which theta is
/// extreme (the end vertebrae), joined by cosine ease, so the end vertebrae are exactly the most
/// tilted ones and each curve's Cobb angle is exactly the difference of its end tilts. Beyond the
/// outermost end vertebrae the tilt eases back to 0 over half the adjacent span.
fn tilt_knots(curve: &CurveShape, heights: &[f64]) -> Vec<(f64, f64)> {
    let h = |name: &str| heights[vertebra_index(name).expect("known vertebra")];
    let mut knots = match *curve {
        CurveShape::Single {
            cobb_deg,
            upper_end,
            lower_end,
            right,
        } => {
            // Right (convex to -y): going up, y first decreases then returns: tilt - then +.
            let half = cobb_deg.to_radians() / 2.0 * if right { 1.0 } else { -1.0 };
            vec![(h(lower_end), -half), (h(upper_end), half)]
        }
        CurveShape::Double {
            thoracic_cobb_deg,
            lumbar_cobb_deg,
        } => {
            let (t, l) = (thoracic_cobb_deg.to_radians(), lumbar_cobb_deg.to_radians());
            let shared = t.min(l) / 2.0;
            vec![
                (h("L4"), l - shared),
                (h("T12"), -shared),
                (h("T4"), t - shared),
            ]
        }
    };
    let (z0, z1) = (knots[0].0, knots[1].0);
    let (zn1, zn) = (knots[knots.len() - 2].0, knots[knots.len() - 1].0);
    knots.insert(0, (z0 - (z1 - z0) / 2.0, 0.0));
    knots.push((zn + (zn - zn1) / 2.0, 0.0));
    knots
}

fn tilt_at(knots: &[(f64, f64)], z: f64) -> f64 {
    if z <= knots[0].0 || z >= knots[knots.len() - 1].0 {
        return 0.0;
    }
    let k = knots.partition_point(|(zk, _)| *zk <= z) - 1;
    let ((za, ta), (zb, tb)) = (knots[k], knots[k + 1]);
    let u = (z - za) / (zb - za);
    ta + (tb - ta) * (1.0 - (PI * u).cos()) / 2.0
}

/// The spine's lateral deviation y(z) = int tan(theta) dz from S1, tabulated finely.
struct Lateral {
    z0: f64,
    step: f64,
    y: Vec<f64>,
}

impl Lateral {
    fn new(curve: &CurveShape, heights: &[f64]) -> Self {
        let knots = tilt_knots(curve, heights);
        let (z0, z1) = (heights[heights.len() - 1] - 0.2, heights[0] + 0.2);
        let n = 20_000;
        let step = (z1 - z0) / n as f64;
        let mut y = vec![0.0; n + 1];
        for i in 0..n {
            // Midpoint rule on tan(theta(z)).
            let zm = z0 + (i as f64 + 0.5) * step;
            y[i + 1] = y[i] + step * tilt_at(&knots, zm).tan();
        }
        // Zero at S1.
        let lat = Self { z0, step, y };
        let y_s1 = lat.at(heights[heights.len() - 1]);
        Self {
            y: lat.y.iter().map(|v| v - y_s1).collect(),
            ..lat
        }
    }

    fn at(&self, z: f64) -> f64 {
        let f = ((z - self.z0) / self.step).clamp(0.0, (self.y.len() - 1) as f64);
        let i = (f.floor() as usize).min(self.y.len() - 2);
        let u = f - i as f64;
        self.y[i] * (1.0 - u) + self.y[i + 1] * u
    }
}

/// Thoracic kyphosis (posterior, -x, around T7) and lumbar lordosis (anterior, +x, around L3).
fn sagittal(heights: &[f64], z: f64) -> f64 {
    let h = |name: &str| heights[vertebra_index(name).expect("known vertebra")];
    let g = |c: f64, w: f64| (-((z - c) / w).powi(2)).exp();
    0.015 * g(h("L3"), 0.07) - 0.025 * g(h("T7"), 0.10)
}

/// The generated patient: vertebra centres (C7..S1) and the torso surface.
#[derive(Clone, Debug)]
pub struct Generated {
    pub vertebrae: Vec<(&'static str, Vec3)>,
    pub surface: TriMesh,
}

pub fn generate(p: &SyntheticPatient) -> Generated {
    let heights = vertebra_heights(p.spine_length);
    let lateral = Lateral::new(&p.curve, &heights);
    let vertebrae: Vec<(&'static str, Vec3)> = VERTEBRAE
        .iter()
        .zip(&heights)
        .map(|(name, &z)| (*name, Vec3::new(sagittal(&heights, z), lateral.at(z), z)))
        .collect();
    // Torso proportions along the height, as fractions of the spine length: hips, waist, lower
    // chest, chest, shoulders. Half-width a (lateral) and half-depth b (antero-posterior), m.
    let l = p.spine_length;
    let levels = [-0.12, 0.0, 0.30, 0.55, 0.80, 1.0, 1.06];
    let half_width = [0.150, 0.150, 0.118, 0.135, 0.150, 0.175, 0.165];
    let half_depth = [0.095, 0.100, 0.082, 0.095, 0.105, 0.090, 0.080];
    let zs: Vec<f64> = levels.iter().map(|f| f * l).collect();
    let a_of = CubicSpline::natural(&zs, &half_width);
    let b_of = CubicSpline::natural(&zs, &half_depth);
    let (z_bottom, z_top) = (zs[0], zs[zs.len() - 1]);
    // Where the curve is largest: the hump and the asymmetries scale with the lateral deviation.
    let max_dev = heights
        .iter()
        .map(|&z| lateral.at(z).abs())
        .fold(1e-12, f64::max);
    let convex_sign = match p.curve {
        CurveShape::Single { right, .. } => {
            if right {
                -1.0
            } else {
                1.0
            }
        }
        CurveShape::Double { .. } => -1.0,
    };
    let h = |name: &str| heights[vertebra_index(name).expect("known vertebra")];
    let (z_t1, z_t4) = (h("T1"), h("T4"));
    let (rows, cols) = (p.rows.max(2), p.columns.max(3));
    let mut positions = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        let z = z_bottom + (z_top - z_bottom) * r as f64 / (rows - 1) as f64;
        let zc = z.clamp(heights[VERTEBRAE.len() - 1], heights[0]);
        let (ys, xs) = (lateral.at(zc), sagittal(&heights, zc));
        let (a, b) = (a_of.eval(z).0, b_of.eval(z).0);
        // The spine lies posteriorly in the section: the section's centre is anterior of it.
        let (cx, cy) = (xs + 0.65 * b, 0.6 * ys);
        let curve_here = ys.abs() / max_dev;
        let waist = (-((z - 0.30 * l) / (0.08 * l)).powi(2)).exp();
        let shoulder = ((z - z_t4) / (z_t1 - z_t4)).clamp(0.0, 1.5);
        for c in 0..cols {
            let phi = TAU * c as f64 / cols as f64; // 0 = anterior (+x), pi/2 = left (+y)
            let (sp, cp) = phi.sin_cos();
            let mut px = cx + b * cp;
            let mut py = cy + a * sp;
            let mut pz = z;
            // Rib hump: posterior (cos < 0) on the convex side (sin with the convex sign > 0).
            let side = (convex_sign * sp).max(0.0);
            let back = (-cp).max(0.0);
            px -= p.rib_hump * curve_here * (side * back).powf(0.75) * 2.0;
            // Waist crease deeper on the concave side.
            let concave = (-convex_sign * sp).max(0.0);
            py -= sp.signum() * p.waist_asymmetry * waist * concave;
            // Convex-side shoulder raised.
            pz += p.shoulder_asymmetry * shoulder * side;
            positions.push(Vec3::new(px, py, pz));
        }
    }
    let mut triangles = Vec::with_capacity(2 * (rows - 1) * cols);
    for r in 0..rows - 1 {
        for c in 0..cols {
            let i = |rr: usize, cc: usize| (rr * cols + cc % cols) as u32;
            let (a, b, c2, d) = (i(r, c), i(r, c + 1), i(r + 1, c + 1), i(r + 1, c));
            // Outward normals: counter-clockwise seen from outside.
            triangles.push([a, b, c2]);
            triangles.push([a, c2, d]);
        }
    }
    Generated {
        vertebrae,
        surface: TriMesh::new(positions, triangles),
    }
}
