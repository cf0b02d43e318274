//! Pose chi = [p; alpha beta gamma] and twist [v; omega] of the moving ring {B} in the base ring {A}.
//!
//! The angles are fixed-axis X-Y-Z rotations of {A}: R = Rz(gamma) Ry(beta) Rx(alpha) (MODEL.md section 2).
//! Inside the engine the orientation is a unit quaternion; the angles exist only at the edges
//! (trajectory files, CSV). The dynamics use the twist, never the angle rates.

use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector6};

pub type Vec3 = Vector3<f64>;
pub type Vec6 = Vector6<f64>;
pub type Mat3 = Matrix3<f64>;
pub type Mat6 = Matrix6<f64>;

/// Position of O_B and orientation of {B}, both in {A}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position: Vec3,
    pub rotation: UnitQuaternion<f64>,
}

/// Twist [v; omega]: velocity of O_B and angular velocity of {B}, both in {A}.
/// The same type carries its time derivative [v_dot; omega_dot] (see [`Accel`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Twist {
    pub linear: Vec3,
    pub angular: Vec3,
}

/// Time derivative of the twist in {A}: [v_dot; omega_dot].
pub type Accel = Twist;

/// The skew-symmetric cross-product matrix: `skew(a) * b == a.cross(&b)`.
#[inline]
pub fn skew(a: &Vec3) -> Mat3 {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

impl Pose {
    pub fn identity() -> Self {
        Self {
            position: Vec3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }

    /// From chi = [x y z alpha beta gamma] (m, rad), R = Rz(gamma) Ry(beta) Rx(alpha).
    pub fn from_xyz_angles(chi: &[f64; 6]) -> Self {
        Self {
            position: Vec3::new(chi[0], chi[1], chi[2]),
            // nalgebra's roll-pitch-yaw is exactly Rz(yaw) Ry(pitch) Rx(roll).
            rotation: UnitQuaternion::from_euler_angles(chi[3], chi[4], chi[5]),
        }
    }

    /// Back to chi = [x y z alpha beta gamma], beta in [-pi/2, pi/2].
    pub fn to_xyz_angles(&self) -> [f64; 6] {
        let (a, b, g) = self.rotation.euler_angles();
        [self.position.x, self.position.y, self.position.z, a, b, g]
    }

    #[inline]
    pub fn rotation_matrix(&self) -> Mat3 {
        *self.rotation.to_rotation_matrix().matrix()
    }

    /// A point given in {B}, expressed in {A}: p + R b.
    #[inline]
    pub fn transform_point(&self, b: &Vec3) -> Vec3 {
        self.position + self.rotation * b
    }

    /// `self * other`: the pose of a frame given in {B} by `other`, expressed in {A}.
    /// Used for the rings in series (ring k+1 = ring k composed with SGP k+1's pose).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            position: self.transform_point(&other.position),
            rotation: self.rotation * other.rotation,
        }
    }

    /// Move along a twist-like increment [dp; dphi] (dphi a rotation vector in {A}):
    /// p + dp, exp(dphi) R. Newton-Raphson (FK) and the integrator step with it.
    pub fn retract(&self, dp: &Vec3, dphi: &Vec3) -> Pose {
        Pose {
            position: self.position + dp,
            rotation: UnitQuaternion::from_scaled_axis(*dphi) * self.rotation,
        }
    }

    pub fn is_finite(&self) -> bool {
        all_finite(self.position.as_slice()) && all_finite(self.rotation.coords.as_slice())
    }
}

/// Whether every number is finite: x * 0 is 0 for a finite x and NaN for an infinite or NaN
/// one, and one NaN makes the sum NaN. A plain fold over a slice, which the compiler turns into
/// a few vector instructions; nalgebra's element iterators cost several times more in the
/// machine's step, which checks its state, forces and accelerations every time.
#[inline]
pub fn all_finite(xs: &[f64]) -> bool {
    xs.iter().fold(0.0, |s, &x| s + x * 0.0) == 0.0
}

impl Twist {
    /// Whether all six components are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        all_finite(self.linear.as_slice()) && all_finite(self.angular.as_slice())
    }

    pub fn new(linear: Vec3, angular: Vec3) -> Self {
        Self { linear, angular }
    }

    pub fn to_vector(&self) -> Vec6 {
        Vec6::new(
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        )
    }

    pub fn from_vector(v: &Vec6) -> Self {
        Self {
            linear: Vec3::new(v[0], v[1], v[2]),
            angular: Vec3::new(v[3], v[4], v[5]),
        }
    }
}

/// E(alpha, beta, gamma): omega = E [alpha_dot; beta_dot; gamma_dot] for R = Rz Ry Rx,
/// omega in {A}. Columns: Rz Ry e_x, Rz e_y, e_z.
pub fn angle_rate_matrix(angles: &Vec3) -> Mat3 {
    let (sb, cb) = angles.y.sin_cos();
    let (sg, cg) = angles.z.sin_cos();
    Matrix3::new(cg * cb, -sg, 0.0, sg * cb, cg, 0.0, -sb, 0.0, 1.0)
}

/// dE/dt for the given angle rates, so omega_dot = E angles_dd + E_dot angles_d.
pub fn angle_rate_matrix_dot(angles: &Vec3, rates: &Vec3) -> Mat3 {
    let (sb, cb) = angles.y.sin_cos();
    let (sg, cg) = angles.z.sin_cos();
    let (bd, gd) = (rates.y, rates.z);
    Matrix3::new(
        -cg * sb * bd - sg * cb * gd,
        -cg * gd,
        0.0,
        -sg * sb * bd + cg * cb * gd,
        -sg * gd,
        0.0,
        -cb * bd,
        0.0,
        0.0,
    )
}

/// Twist and its derivative from the pose, angle rates and angle accelerations of a
/// trajectory in chi coordinates (positions are already Cartesian: v = p_dot).
pub fn twist_from_chi_rates(chi: &[f64; 6], chi_d: &[f64; 6], chi_dd: &[f64; 6]) -> (Twist, Accel) {
    let angles = Vec3::new(chi[3], chi[4], chi[5]);
    let rates = Vec3::new(chi_d[3], chi_d[4], chi_d[5]);
    let accels = Vec3::new(chi_dd[3], chi_dd[4], chi_dd[5]);
    let e = angle_rate_matrix(&angles);
    let e_dot = angle_rate_matrix_dot(&angles, &rates);
    let twist = Twist::new(Vec3::new(chi_d[0], chi_d[1], chi_d[2]), e * rates);
    let accel = Twist::new(
        Vec3::new(chi_dd[0], chi_dd[1], chi_dd[2]),
        e * accels + e_dot * rates,
    );
    (twist, accel)
}

/// The inverse conversion: angle rates from the twist, [alpha_d beta_d gamma_d] = E^-1 omega.
/// `None` at the gimbal lock of the angles (cos beta = 0), where the rates are undefined.
pub fn chi_rates_from_twist(chi: &[f64; 6], twist: &Twist) -> Option<[f64; 6]> {
    let angles = Vec3::new(chi[3], chi[4], chi[5]);
    if angles.y.cos().abs() < 1e-9 {
        return None;
    }
    let rates = angle_rate_matrix(&angles).try_inverse()? * twist.angular;
    let v = twist.linear;
    Some([v.x, v.y, v.z, rates.x, rates.y, rates.z])
}

/// Rotation matrix from the angles, without going through a quaternion (used by tests as a
/// second construction).
pub fn rotation_from_angles(alpha: f64, beta: f64, gamma: f64) -> Mat3 {
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), alpha);
    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), beta);
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), gamma);
    *(rz * ry * rx).matrix()
}

/// Block matrix [a, b; c, d] of 3x3 blocks.
pub fn blocks(a: &Mat3, b: &Mat3, c: &Mat3, d: &Mat3) -> Mat6 {
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(b);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(c);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(d);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_round_trip_and_match_explicit_product() {
        let chi = [0.1, -0.2, 0.3, 0.0221, 0.1819, -0.0495];
        let pose = Pose::from_xyz_angles(&chi);
        let back = pose.to_xyz_angles();
        for k in 0..6 {
            assert!((back[k] - chi[k]).abs() < 1e-14, "component {k}");
        }
        let r = rotation_from_angles(chi[3], chi[4], chi[5]);
        assert!((pose.rotation_matrix() - r).norm() < 1e-14);
    }

    #[test]
    fn angle_rate_matrix_matches_finite_difference_of_rotation() {
        // omega_x = (R_dot R^T) recovered by central differences along a path of angles.
        let a0 = Vec3::new(0.3, -0.4, 0.7);
        let rates = Vec3::new(0.9, -1.3, 0.5);
        let h = 1e-6;
        let r = |t: f64| {
            let a = a0 + rates * t;
            rotation_from_angles(a.x, a.y, a.z)
        };
        let rdot = (r(h) - r(-h)) / (2.0 * h);
        let w = rdot * r(0.0).transpose();
        let omega_fd = Vec3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
        let omega = angle_rate_matrix(&a0) * rates;
        assert!((omega - omega_fd).norm() < 1e-8, "{omega} vs {omega_fd}");

        let accel = Vec3::new(0.2, 0.1, -0.3);
        let om = |t: f64| {
            let a = a0 + rates * t + 0.5 * accel * t * t;
            let ad = rates + accel * t;
            angle_rate_matrix(&a) * ad
        };
        let omega_dot_fd = (om(h) - om(-h)) / (2.0 * h);
        let omega_dot = angle_rate_matrix(&a0) * accel + angle_rate_matrix_dot(&a0, &rates) * rates;
        assert!((omega_dot - omega_dot_fd).norm() < 1e-7);
    }

    #[test]
    fn twist_and_angle_rates_convert_both_ways() {
        let chi = [0.1, -0.2, 0.3, 0.0221, 0.1819, -0.0495];
        let rates = [0.01, -0.02, 0.03, 0.4, -0.5, 0.6];
        let (tw, _) = twist_from_chi_rates(&chi, &rates, &[0.0; 6]);
        let back = chi_rates_from_twist(&chi, &tw).unwrap();
        for k in 0..6 {
            assert!((back[k] - rates[k]).abs() < 1e-14);
        }
        let lock = [0.0, 0.0, 0.0, 0.3, std::f64::consts::FRAC_PI_2, 0.1];
        assert!(chi_rates_from_twist(&lock, &tw).is_none());
    }

    #[test]
    fn compose_and_retract() {
        let a = Pose::from_xyz_angles(&[0.1, 0.2, 0.3, 0.1, 0.2, 0.3]);
        let b = Pose::from_xyz_angles(&[-0.1, 0.05, 0.1, -0.2, 0.1, 0.4]);
        let ab = a.compose(&b);
        let pt = Vec3::new(0.3, -0.2, 0.1);
        assert!(
            (ab.transform_point(&pt) - a.transform_point(&b.transform_point(&pt))).norm() < 1e-14
        );
        let r = a.retract(&Vec3::zeros(), &Vec3::new(0.0, 0.0, 0.5));
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5) * a.rotation;
        assert!(r.rotation.angle_to(&expected) < 1e-14);
        assert!(skew(&pt) * b.position == pt.cross(&b.position));
    }
}
