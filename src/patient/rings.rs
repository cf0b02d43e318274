//! Patient-specific rings: the torso cut at the hip, T11, T7 and T4 (parry3d's plane
//! intersection), each section offset outward by a tissue clearance to the ring's inner contour,
//! an outer band for the actuator mounts, a thickness and a posterior opening; the six force-sensor
//! pads on the inner contour and the six spherical-joint points on the band. The ring is a closed,
//! watertight solid, ready to print.
//!
//! Ring frame: origin at the ring's centre of mass, axes parallel to the patient frame {P}
//! (x anterior, y left, z superior). Angles are measured around z from the anterior direction.

use super::mesh::TriMesh;
use super::spine::{Spine, vertebra_index};
use crate::model::machine::RING_NAMES;
use crate::model::pose::{Mat3, Vec3};
use parry3d::math::Vector as PVec;
use parry3d::query::{IntersectResult, PointQuery};
use parry3d::shape::TriMesh as ParryMesh;
use std::f64::consts::{PI, TAU};
use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub struct RingSettings {
    /// Gap between the torso and the ring's inner contour (m).
    pub clearance: f64,
    /// Radial width of the ring, inner contour to outer band edge (m).
    pub band_width: f64,
    /// Height of the ring (m).
    pub thickness: f64,
    /// Width of the posterior opening, centred on the back (deg).
    pub opening_deg: f64,
    /// Samples along the contour.
    pub contour_points: usize,
    /// Force-sensor pads on the inner contour (deg from anterior, + to the left).
    pub pad_angles_deg: [f64; 6],
    /// Spherical joints on the top face (the base A_i of the SGP above) and the bottom face (the
    /// platform B_i of the SGP below), at mid-band. Default: the angles of the paper's Table 1.
    pub top_joint_angles_deg: [f64; 6],
    pub bottom_joint_angles_deg: [f64; 6],
    /// Effective density of the printed ring (kg/m^3; PLA at about 50 % infill).
    pub density: f64,
}

impl Default for RingSettings {
    fn default() -> Self {
        Self {
            clearance: 0.005,
            band_width: 0.030,
            thickness: 0.012,
            opening_deg: 40.0,
            contour_points: 240,
            pad_angles_deg: [30.0, 90.0, 140.0, -140.0, -90.0, -30.0],
            top_joint_angles_deg: [19.4, 105.2, 112.7, -112.7, -105.2, -19.4],
            bottom_joint_angles_deg: [51.2, 62.3, 143.3, -143.3, -62.3, -51.2],
            density: 620.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum RingError {
    /// The plane at this height does not cross the scan.
    NoSection {
        level: &'static str,
        z: f64,
    },
    /// A ray from the section's centre found no contour (the section is not star-shaped there).
    OpenSection {
        level: &'static str,
        angle_deg: f64,
    },
    BadSettings(String),
}

impl fmt::Display for RingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSection { level, z } => write!(
                f,
                "ring {level}: the scan has no section at z = {:.1} mm",
                z * 1e3
            ),
            Self::OpenSection { level, angle_deg } => {
                write!(
                    f,
                    "ring {level}: the torso section is open or not star-shaped at {angle_deg:.0} deg"
                )
            }
            Self::BadSettings(s) => write!(f, "ring settings: {s}"),
        }
    }
}

impl std::error::Error for RingError {}

/// A force-sensor pad: where it touches and the direction it pushes (towards the torso).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pad {
    pub position: Vec3,
    pub normal: Vec3,
}

#[derive(Clone, Debug)]
pub struct Ring {
    pub level: &'static str,
    /// Height of the ring's mid-plane in {P} (m).
    pub z: f64,
    /// Ring frame origin in {P}: the centre of mass.
    pub origin: Vec3,
    /// The torso's section and the ring's inner contour, in {P}, at the mid-plane (open at the back).
    pub section: Vec<Vec3>,
    pub inner: Vec<Vec3>,
    /// The printable solid, in {P}.
    pub mesh: TriMesh,
    pub pads: [Pad; 6],
    /// Joint centres in {P}: on the top face (A_i of the SGP above), on the bottom face (B_i below).
    pub top_joints: [Vec3; 6],
    pub bottom_joints: [Vec3; 6],
    pub mass: f64,
    /// Inertia about the centre of mass along the ring frame's axes (kg m^2).
    pub inertia: Mat3,
}

fn pv(v: &Vec3) -> PVec {
    PVec::new(v.x as f32, v.y as f32, v.z as f32)
}

/// The scan as parry3d's triangle mesh, for the cuts and the distance queries.
pub fn parry_mesh(scan: &TriMesh) -> Result<ParryMesh, String> {
    ParryMesh::new(
        scan.positions.iter().map(pv).collect(),
        scan.triangles.clone(),
    )
    .map_err(|e| e.to_string())
}

/// Heights of the four rings: the hip ring midway between S1 and L5, the others at their vertebrae.
pub fn ring_heights(spine: &Spine) -> [f64; 4] {
    let z = |v: &str| spine.centres[vertebra_index(v).expect("known vertebra")].z;
    [0.5 * (z("S1") + z("L5")), z("T11"), z("T7"), z("T4")]
}

/// The section's radius along each angle from `centre`: the farthest crossing of the ray with
/// the cut polyline.
fn polar_section(
    segments: &[(Vec3, Vec3)],
    centre: &Vec3,
    angles: &[f64],
    level: &'static str,
) -> Result<Vec<f64>, RingError> {
    angles
        .iter()
        .map(|&phi| {
            let d = Vec3::new(phi.cos(), phi.sin(), 0.0);
            let mut best: Option<f64> = None;
            for (a, b) in segments {
                // Solve centre + t d = a + u (b - a) in the plane.
                let (e, f) = (b - a, a - centre);
                let den = d.x * e.y - d.y * e.x;
                if den.abs() < 1e-15 {
                    continue;
                }
                let t = (f.x * e.y - f.y * e.x) / den;
                let u = (f.x * d.y - f.y * d.x) / den;
                if t > 0.0 && (-1e-9..=1.0 + 1e-9).contains(&u) {
                    best = Some(best.map_or(t, |bt: f64| bt.max(t)));
                }
            }
            best.ok_or(RingError::OpenSection {
                level,
                angle_deg: phi.to_degrees(),
            })
        })
        .collect()
}

/// Inside the posterior opening (centred on phi = pi)?
fn in_opening(phi: f64, opening: f64) -> bool {
    let from_back = (phi.rem_euclid(TAU) - PI).abs();
    from_back < opening / 2.0
}

/// Build the four rings from the scan and its spine.
pub fn build_rings(
    scan: &TriMesh,
    spine: &Spine,
    s: &RingSettings,
) -> Result<Vec<Ring>, RingError> {
    if !(s.clearance >= 0.0
        && s.band_width > 0.0
        && s.thickness > 0.0
        && (0.0..180.0).contains(&s.opening_deg)
        && s.contour_points >= 24)
    {
        return Err(RingError::BadSettings(format!("{s:?}")));
    }
    for a in s
        .pad_angles_deg
        .iter()
        .chain(&s.top_joint_angles_deg)
        .chain(&s.bottom_joint_angles_deg)
    {
        if in_opening(a.to_radians(), s.opening_deg.to_radians()) {
            return Err(RingError::BadSettings(format!(
                "a pad or joint at {a} deg lies in the posterior opening"
            )));
        }
    }
    let parry = parry_mesh(scan).map_err(RingError::BadSettings)?;
    let heights = ring_heights(spine);
    RING_NAMES
        .iter()
        .zip(heights)
        .map(|(level, z)| build_ring(&parry, level, z, s))
        .collect()
}

fn build_ring(
    parry: &ParryMesh,
    level: &'static str,
    z: f64,
    s: &RingSettings,
) -> Result<Ring, RingError> {
    let cut = parry.intersection_with_local_plane(PVec::Z, z as f32, 1e-7);
    let IntersectResult::Intersect(polyline) = cut else {
        return Err(RingError::NoSection { level, z });
    };
    let v = polyline.vertices();
    let segments: Vec<(Vec3, Vec3)> = polyline
        .indices()
        .iter()
        .map(|[a, b]| {
            let (p, q) = (v[*a as usize], v[*b as usize]);
            (
                Vec3::new(p.x as f64, p.y as f64, z),
                Vec3::new(q.x as f64, q.y as f64, z),
            )
        })
        .collect();
    // Centre: the section's vertex mean (the torso section is star-shaped about it).
    let centre = segments.iter().map(|(a, _)| a).sum::<Vec3>() / segments.len() as f64;
    let n = s.contour_points;
    let angles: Vec<f64> = (0..n).map(|k| TAU * k as f64 / n as f64).collect();
    let radii = polar_section(&segments, &centre, &angles, level)?;
    let section: Vec<Vec3> = angles
        .iter()
        .zip(&radii)
        .map(|(p, r)| centre + Vec3::new(p.cos(), p.sin(), 0.0) * *r)
        .collect();
    // Outward normals of the closed section, from its neighbours.
    let normals: Vec<Vec3> = (0..n)
        .map(|k| {
            let t = section[(k + 1) % n] - section[(k + n - 1) % n];
            let nrm = Vec3::new(t.y, -t.x, 0.0);
            nrm / nrm.norm()
        })
        .collect();
    let inner_all: Vec<Vec3> = (0..n)
        .map(|k| section[k] + normals[k] * s.clearance)
        .collect();
    let outer_all: Vec<Vec3> = (0..n)
        .map(|k| inner_all[k] + normals[k] * s.band_width)
        .collect();
    // Keep the samples outside the posterior opening, in order, starting just after it.
    let opening = s.opening_deg.to_radians();
    let start = (0..n)
        .find(|&k| in_opening(angles[k], opening) && !in_opening(angles[(k + 1) % n], opening))
        .map_or(0, |k| k + 1);
    let kept: Vec<usize> = (0..n)
        .map(|i| (start + i) % n)
        .filter(|&k| !in_opening(angles[k], opening))
        .collect();
    let (inner, outer): (Vec<Vec3>, Vec<Vec3>) =
        kept.iter().map(|&k| (inner_all[k], outer_all[k])).unzip();
    let mesh = c_ring_solid(&inner, &outer, s.thickness);
    let (mass, com, inertia) = mass_properties(&mesh, s.density);
    // Pads and joints by angle about the section centre.
    let at_angle = |deg: f64, pts: &[Vec3]| -> (Vec3, Vec3) {
        let phi = deg.to_radians().rem_euclid(TAU);
        let k = ((phi / TAU * n as f64).round() as usize) % n;
        (pts[k], normals[k])
    };
    let pads = s.pad_angles_deg.map(|a| {
        let (p, nrm) = at_angle(a, &inner_all);
        Pad {
            position: p,
            normal: -nrm,
        }
    });
    let mid_band: Vec<Vec3> = (0..n)
        .map(|k| (inner_all[k] + outer_all[k]) * 0.5)
        .collect();
    let up = Vec3::new(0.0, 0.0, s.thickness / 2.0);
    let top_joints = s
        .top_joint_angles_deg
        .map(|a| at_angle(a, &mid_band).0 + up);
    let bottom_joints = s
        .bottom_joint_angles_deg
        .map(|a| at_angle(a, &mid_band).0 - up);
    Ok(Ring {
        level,
        z,
        origin: com,
        section: kept.iter().map(|&k| section[k]).collect(),
        inner,
        mesh,
        pads,
        top_joints,
        bottom_joints,
        mass,
        inertia,
    })
}

/// The C-shaped solid between the inner and outer contours (open polylines of equal length at
/// the mid-plane), `thickness` high: inner and outer walls, top and bottom faces, two end caps.
fn c_ring_solid(inner: &[Vec3], outer: &[Vec3], thickness: f64) -> TriMesh {
    let m = inner.len();
    let h = Vec3::new(0.0, 0.0, thickness / 2.0);
    let mut positions = Vec::with_capacity(4 * m);
    for k in 0..m {
        positions.extend([inner[k] - h, inner[k] + h, outer[k] - h, outer[k] + h]);
    }
    // Vertex indices of sample k: inner-bottom, inner-top, outer-bottom, outer-top.
    let v = |k: usize, j: u32| (4 * k) as u32 + j;
    let mut tris = Vec::with_capacity(8 * m + 4);
    let quad = |tris: &mut Vec<[u32; 3]>, a: u32, b: u32, c: u32, d: u32| {
        tris.push([a, b, c]);
        tris.push([a, c, d]);
    };
    for k in 0..m - 1 {
        let l = k + 1;
        quad(&mut tris, v(k, 0), v(k, 1), v(l, 1), v(l, 0)); // inner wall
        quad(&mut tris, v(k, 2), v(l, 2), v(l, 3), v(k, 3)); // outer wall
        quad(&mut tris, v(k, 1), v(k, 3), v(l, 3), v(l, 1)); // top
        quad(&mut tris, v(k, 0), v(l, 0), v(l, 2), v(k, 2)); // bottom
    }
    quad(&mut tris, v(0, 0), v(0, 2), v(0, 3), v(0, 1)); // end cap at the first sample
    let e = m - 1;
    quad(&mut tris, v(e, 0), v(e, 1), v(e, 3), v(e, 2)); // end cap at the last sample
    let mut mesh = TriMesh::new(positions, tris);
    if mesh.signed_volume() < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    mesh
}

/// Mass, centre of mass and inertia about it (along {P}'s axes) of a closed mesh of uniform
/// density, by signed tetrahedra from the origin.
pub fn mass_properties(mesh: &TriMesh, density: f64) -> (f64, Vec3, Mat3) {
    let mut vol = 0.0;
    let mut first = Vec3::zeros();
    // Second moments int x_i x_j dV.
    let mut second = Mat3::zeros();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
        let dv = a.dot(&b.cross(&c)) / 6.0;
        vol += dv;
        first += (a + b + c) * (dv / 4.0);
        // For a tetrahedron with one vertex at the origin: int x x^T = dV/20 (sum v v^T + (sum v)(sum v)^T).
        let sum = a + b + c;
        second +=
            (a * a.transpose() + b * b.transpose() + c * c.transpose() + sum * sum.transpose())
                * (dv / 20.0);
    }
    let com = first / vol;
    let mass = density * vol;
    let second_com = second * density - com * com.transpose() * mass;
    let inertia = Mat3::identity() * second_com.trace() - second_com;
    (mass, com, inertia)
}

/// Distance from each pad to the torso surface (the tissue gap under it; negative would be
/// penetration, which these rings never start with).
pub fn pad_gaps(parry: &ParryMesh, ring: &Ring) -> [f64; 6] {
    ring.pads
        .map(|p| parry.distance_to_local_point(pv(&p.position), false) as f64)
}

/// The SGP between two consecutive rings: base joints A_i on the lower ring's top face in its
/// frame {A}, platform joints B_i on the upper ring's bottom face in {B}, the upper ring's mass
/// and inertia (diagonal along the frame's axes), the actuators and modelling choices of `like`
/// (the same P16-50 limbs), each actuator mounted with the rest pose at mid-stroke. Returns the
/// SGP and the rest pose of {B} in {A} (a pure translation: both frames are parallel to {P}).
pub fn derive_sgp(
    name: &str,
    lower: &Ring,
    upper: &Ring,
    like: &crate::model::sgp::Sgp,
    source: &str,
) -> (crate::model::sgp::Sgp, Vec3) {
    use crate::model::sgp::{Provenance, Sgp};
    let base_joints = lower.top_joints.map(|p| p - lower.origin);
    let platform_joints = upper.bottom_joints.map(|p| p - upper.origin);
    let rest = upper.origin - lower.origin;
    let lengths: [f64; 6] =
        std::array::from_fn(|i| (rest + platform_joints[i] - base_joints[i]).norm());
    let mut actuator = like.actuator;
    actuator.retracted_length = lengths.map(|l| l - actuator.stroke / 2.0);
    let sgp = Sgp {
        name: name.to_string(),
        provenance: Provenance::Derived(source.to_string()),
        base_joints,
        platform_joints,
        platform_mass: upper.mass,
        platform_inertia: Mat3::from_diagonal(&upper.inertia.diagonal()),
        limb: like.limb,
        actuator,
        gravity: like.gravity,
        transverse_inertia: like.transverse_inertia,
        coriolis: like.coriolis,
    };
    (sgp, rest)
}

/// The patient frame {P} from a scan and its landmarks (both in the scan's frame): origin at S1,
/// z from S1 towards C7, x anterior, taken as the direction from the spine to the centre of the
/// torso's section at the pelvis (midway S1-L5, where the spine lies at the back of the torso and
/// a scoliotic curve has not yet shifted it sideways), made perpendicular to z; y = z x x (the
/// patient's left). Returned as the pose of {P} in the scan's frame.
pub fn patient_frame(scan: &TriMesh, spine: &Spine) -> Result<crate::model::pose::Pose, RingError> {
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
    let c = |v: &str| spine.centres[vertebra_index(v).expect("known vertebra")];
    let (s1, c7) = (c("S1"), c("C7"));
    let pelvis = (c("S1") + c("L5")) * 0.5;
    let z = (c7 - s1).normalize();
    let parry = parry_mesh(scan).map_err(RingError::BadSettings)?;
    // Section through the pelvis perpendicular to the spine axis.
    let cut = parry.intersection_with_local_plane(pv(&z), z.dot(&pelvis) as f32, 1e-7);
    let IntersectResult::Intersect(polyline) = cut else {
        return Err(RingError::NoSection {
            level: "hip",
            z: z.dot(&pelvis),
        });
    };
    let v = polyline.vertices();
    let centre = v
        .iter()
        .map(|p| Vec3::new(p.x as f64, p.y as f64, p.z as f64))
        .sum::<Vec3>()
        / v.len() as f64;
    let forward = centre - pelvis;
    let x = (forward - z * forward.dot(&z)).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Ok(crate::model::pose::Pose {
        position: s1,
        rotation: UnitQuaternion::from_rotation_matrix(&r),
    })
}

/// Express a scan and its spine in the patient frame `frame` (the pose of {P} in the scan's frame).
pub fn place_in_patient_frame(
    scan: &mut TriMesh,
    spine: &Spine,
    frame: &crate::model::pose::Pose,
) -> Result<Spine, super::spine::SpineError> {
    let inv = frame.rotation.inverse();
    let to_p = |p: &Vec3| inv * (p - frame.position);
    for p in &mut scan.positions {
        *p = to_p(p);
    }
    if let Some(n) = &mut scan.normals {
        for v in n.iter_mut() {
            *v = inv * *v;
        }
    }
    Spine::new(spine.centres.iter().map(to_p).collect())
}

/// The six pads of a ring as a torso file for the six-spring model of eq 18 (`[[pad]]` tables,
/// points and directions in the ring's frame), with per-pad tissue values.
pub fn pads_torso_toml(ring: &Ring, stiffness: f64, damping: f64, mass: f64) -> String {
    let mut t = format!(
        "# Tissue under the six force-sensor pads of ring {}, placed by scolio rings.\n# Points and push directions in the ring's frame (origin at its centre of mass, axes of the patient frame).\ndescription = \"pads of ring {}\"\n",
        ring.level, ring.level
    );
    for p in &ring.pads {
        let q = p.position - ring.origin;
        t += &format!(
            "\n[[pad]]\npoint = [{:.6}, {:.6}, {:.6}]\ndirection = [{:.6}, {:.6}, {:.6}]\nstiffness = {stiffness}\ndamping = {damping}\nmass = {mass}\n",
            q.x, q.y, q.z, p.normal.x, p.normal.y, p.normal.z
        );
    }
    t
}

/// Tissue under one pad by default: a third of the paper's section 5.1 spring (k 3866.5 N/m,
/// c 100 N s/m, m 0.27 kg), as assets/torso/six_pads.toml.
pub const PAD_STIFFNESS: f64 = 3866.5 / 3.0;
pub const PAD_DAMPING: f64 = 100.0 / 3.0;
pub const PAD_MASS: f64 = 0.09;

/// The exoskeleton of a patient: SGP1..SGP3 derived between consecutive rings (`derive_sgp`),
/// the hip frame {H} = the patient frame {P}, {A_1} at the hip ring's centre, {A_k} = {B_(k-1)}
/// (both at the ring's centre, axes of {P}), gravity -9.81 m/s^2 along {P}'s z.
pub fn machine_of_rings(
    name: &str,
    rings: &[Ring],
    like: &crate::model::sgp::Sgp,
    source: &str,
) -> crate::model::machine::Exoskeleton {
    use crate::model::pose::Pose;
    let mut sgps = Vec::with_capacity(3);
    let mut rest = [Pose::identity(); 3];
    for k in 0..3 {
        let label = format!("SGP{}", k + 1);
        let (sgp, r) = derive_sgp(&label, &rings[k], &rings[k + 1], like, source);
        sgps.push(sgp);
        rest[k] = Pose {
            position: r,
            rotation: Default::default(),
        };
    }
    let mut mounts = [Pose::identity(); 3];
    mounts[0].position = rings[0].origin;
    crate::model::machine::Exoskeleton {
        name: name.to_string(),
        gravity: Vec3::new(0.0, 0.0, -9.81),
        sgps: sgps.try_into().expect("three SGPs"),
        mounts,
        rest,
    }
}

/// The shipped calibration (docs/model.md "The spine chain", "Calibration";
/// examples/spine_calibration.rs prints its figures): the in-vivo factor on every motion
/// segment's bending and axial rotation, and the tissue under every pad of the machine's rings.
/// Fitted together so that the T7 ring's lateral stiffness is the paper's Ke (3106.9 N/m along
/// y, the correction's plane) and a three-point push of 58 N at T7 corrects the curve by 37 %
/// (Chase et al. 1989); the ring's AP stiffness gives way (5679 N/m against Ke's 3866.5).
pub const IN_VIVO_FACTOR: f64 = 0.0993;
pub const COUPLED_PAD_STIFFNESS: f64 = 9873.0;

/// Each pad's contact area by default (cm^2).
pub const PAD_AREA_CM2: f64 = 40.0;
/// Each pad's strap preload by default (N).
pub const STRAP_PRELOAD_N: f64 = 20.0;

/// The spine chain's properties of a patient: the published segments with the shipped
/// calibration.
pub fn spine_properties() -> crate::model::spine_chain::SpineProperties {
    crate::model::spine_chain::SpineProperties {
        in_vivo_factor: IN_VIVO_FACTOR,
        ..crate::model::spine_chain::SpineProperties::published()
    }
}

/// The coupled torso of a patient: each moving ring's six pads pressing on its level (the
/// vertebra T11, T7 or T4 from the landmarks), the pads' tissue mass lumped into the level, on
/// the vertebral chain of the landmarks with the published segments ([`spine_properties`]).
pub fn coupled_torso_of_rings(
    rings: &[Ring],
    spine: &Spine,
    ex: &crate::model::machine::Exoskeleton,
) -> Result<crate::model::coupled_torso::CoupledTorso, String> {
    use crate::model::coupled_torso::{CoupledTorso, Pad, TorsoLevel};
    let poses = ex.ring_poses(&ex.rest);
    let rest: [Vec3; 19] = spine
        .centres
        .clone()
        .try_into()
        .map_err(|_| "a spine of C7..S1".to_string())?;
    let driven = [rings[1].level, rings[2].level, rings[3].level];
    let chain = spine_properties()
        .chain(rest, driven)
        .map_err(|e| format!("the spine chain: {e}"))?;
    let levels = std::array::from_fn(|k| {
        let ring = &rings[k + 1];
        let pads: Vec<Pad> = ring
            .pads
            .iter()
            .map(|p| Pad {
                point: poses[k + 1].rotation.inverse() * (p.position - poses[k + 1].position),
                direction: poses[k + 1].rotation.inverse() * p.normal,
                stiffness: COUPLED_PAD_STIFFNESS,
                damping: PAD_DAMPING,
                mass: 0.0,
            })
            .collect();
        let mass = PAD_MASS * pads.len() as f64;
        TorsoLevel {
            name: ring.level.to_string(),
            centre: Vec3::zeros(),
            mass,
            // The level as a slab of radius 0.1 m: m r^2 / 2 about z, m r^2 / 4 about x and y.
            inertia: Vec3::new(mass * 0.01 / 4.0, mass * 0.01 / 4.0, mass * 0.01 / 2.0),
            pad_area_m2: vec![PAD_AREA_CM2 * 1e-4; pads.len()],
            pads,
        }
    });
    let mut torso = CoupledTorso::new(levels, chain, [poses[1], poses[2], poses[3]]);
    torso.strap_preload_n = STRAP_PRELOAD_N;
    Ok(torso)
}
