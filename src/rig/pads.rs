//! The six force-sensor pads of a ring as the rig measures them: evenly around the ring (every
//! 60 deg from anterior, +x of the SGP's base frame), each pressing inwards, towards the ring's
//! axis, in the ring's transverse plane. A pad reads only a push along its normal, so the pads
//! measure the transverse contact force; its axial part and the moments are not observable.

use crate::model::pose::Vec3;

/// Inward unit normals of the six pads in the SGP's base frame.
pub fn normals() -> [Vec3; 6] {
    std::array::from_fn(|i| {
        let a = std::f64::consts::FRAC_PI_3 * i as f64;
        -Vec3::new(a.cos(), a.sin(), 0.0)
    })
}

/// The pad readings (N, >= 0) of a contact force `f` on the torso: each pad takes its share of
/// the push along its normal, scaled so that the readings add back up to `f` along `f`'s
/// transverse direction.
pub fn distribute(f: &Vec3) -> [f64; 6] {
    let t = Vec3::new(f.x, f.y, 0.0);
    let m = t.norm();
    let n = normals();
    if !(m > 1e-12 && m.is_finite()) {
        return [0.0; 6];
    }
    let dir = t / m;
    let c: f64 = n.iter().map(|n| dir.dot(n).max(0.0) * dir.dot(n)).sum();
    n.map(|n| m * dir.dot(&n).max(0.0) / c)
}

/// The transverse contact force the pads measure: the sum of their pushes.
pub fn reconstruct(readings: &[f64]) -> Vec3 {
    normals()
        .iter()
        .zip(readings)
        .map(|(n, f)| n * f.max(0.0))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readings_add_back_to_the_transverse_force() {
        for deg in [0.0f64, 17.0, 30.0, 60.0, 95.0, 180.0, 251.0] {
            let a = deg.to_radians();
            let f = Vec3::new(20.0 * a.cos(), 20.0 * a.sin(), 7.0);
            let r = distribute(&f);
            assert!(r.iter().all(|x| *x >= 0.0));
            let back = reconstruct(&r);
            let t = Vec3::new(f.x, f.y, 0.0);
            // Exact along the force; the axial part is not measured.
            assert!(
                (back.dot(&t.normalize()) - 20.0).abs() < 1e-9,
                "{deg}: {back}"
            );
            assert!(back.z.abs() < 1e-12);
            // Along a pad's normal, one pad takes it all and the rest is exact too.
            if deg % 60.0 == 0.0 {
                assert!((back - t).norm() < 1e-9, "{deg}: {back}");
            }
        }
        assert_eq!(distribute(&Vec3::new(0.0, 0.0, 5.0)), [0.0; 6]);
    }
}
