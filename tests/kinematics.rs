//! Inverse kinematics, the Jacobian and forward kinematics against independent checks.

mod common;
use common::*;
use scolio_studio::model::kinematics::{
    FkOptions, KinematicsError, condition_number, forward_kinematics, inverse_kinematics, jacobian,
    limb_rates,
};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::trajectory::PAPER_Q0;

#[test]
fn inverse_kinematics_matches_table_1_by_hand() {
    // Limb 1 at q0 computed from d = p + R b - a with an explicit rotation product.
    let sgp = sgp2();
    let q0 = Pose::from_xyz_angles(&PAPER_Q0);
    let r = scolio_studio::model::pose::rotation_from_angles(PAPER_Q0[3], PAPER_Q0[4], PAPER_Q0[5]);
    let limbs = inverse_kinematics(&sgp, &q0);
    for i in 0..6 {
        let d = q0.position + r * sgp.platform_joints[i] - sgp.base_joints[i];
        assert!((limbs.length[i] - d.norm()).abs() < 1e-15);
        assert!((limbs.unit[i] - d / d.norm()).norm() < 1e-15);
    }
    // The actuators are mounted so that the paper's runs fit their strokes (sgp2.toml): q0
    // itself is at least 5 mm inside every stroke.
    for i in 0..6 {
        let (lo, hi) = sgp.length_range(i);
        assert!(
            limbs.length[i] > lo + 0.005 && limbs.length[i] < hi - 0.005,
            "limb {i}"
        );
    }
}

#[test]
fn jacobian_matches_finite_differences_of_inverse_kinematics() {
    let sgp = sgp2();
    let mut rng = Rng::new(7);
    let h = 1e-7;
    for _ in 0..50 {
        let pose = workspace_pose(&mut rng);
        let limbs = inverse_kinematics(&sgp, &pose);
        let j = jacobian(&limbs);
        for k in 0..6 {
            let mut e = Vec6::zeros();
            e[k] = 1.0;
            let (dp, dphi) = (Vec3::new(e[0], e[1], e[2]), Vec3::new(e[3], e[4], e[5]));
            let plus = inverse_kinematics(&sgp, &pose.retract(&(dp * h), &(dphi * h)));
            let minus = inverse_kinematics(&sgp, &pose.retract(&(-dp * h), &(-dphi * h)));
            for i in 0..6 {
                let fd = (plus.length[i] - minus.length[i]) / (2.0 * h);
                assert!(
                    (fd - j[(i, k)]).abs() < 1e-7,
                    "row {i} col {k}: {fd} vs {}",
                    j[(i, k)]
                );
            }
        }
        let twist = random_twist(&mut rng);
        let rates = limb_rates(&limbs, &twist);
        let jt = j * twist.to_vector();
        for i in 0..6 {
            assert!((rates[i] - jt[i]).abs() < 1e-14);
        }
    }
}

/// FK(IK(chi)) = chi across the workspace (+-50 mm, +-20 deg around q0), as the live rig uses it:
/// the stream moves the platform from q0 to the target, and each solve is warm-started from the
/// previous solution. (An SGP has several assembly modes with the same limb lengths: from a
/// start far off, Newton-Raphson may find a different valid pose, tested below.)
#[test]
fn forward_kinematics_inverts_inverse_kinematics_across_the_workspace() {
    let sgp = sgp2();
    let mut rng = Rng::new(11);
    let options = FkOptions::default();
    let mut worst_iterations = 0;
    let mut refused = 0;
    for _ in 0..300 {
        let target = workspace_pose(&mut rng).to_xyz_angles();
        let mut pose = Pose::from_xyz_angles(&PAPER_Q0);
        let steps = 25;
        for k in 1..=steps {
            let u = k as f64 / steps as f64;
            let chi: [f64; 6] =
                std::array::from_fn(|c| PAPER_Q0[c] + u * (target[c] - PAPER_Q0[c]));
            let truth = Pose::from_xyz_angles(&chi);
            let lengths = inverse_kinematics(&sgp, &truth).length;
            let sol = match forward_kinematics(&sgp, &lengths, &pose, &options) {
                Ok(sol) => sol,
                Err(KinematicsError::NearSingular { .. }) => {
                    // Refused near a singularity: only where the true pose is close to one.
                    let c = condition_number(&jacobian(&inverse_kinematics(&sgp, &truth)));
                    assert!(c > 0.5 * options.max_condition, "refused at cond {c}");
                    refused += 1;
                    break;
                }
                Err(e) => panic!("{chi:?}: {e}"),
            };
            assert!(sol.residual <= 1e-12);
            let back = inverse_kinematics(&sgp, &sol.pose).length;
            for i in 0..6 {
                assert!((back[i] - lengths[i]).abs() <= 1e-12);
            }
            assert!(
                (sol.pose.position - truth.position).norm() < 1e-9,
                "{chi:?}"
            );
            assert!(
                sol.pose.rotation.angle_to(&truth.rotation) < 1e-9,
                "{chi:?}"
            );
            worst_iterations = worst_iterations.max(sol.iterations);
            pose = sol.pose;
        }
    }
    assert!(
        worst_iterations <= 6,
        "Newton-Raphson should converge quadratically: {worst_iterations}"
    );
    // The near-singular corners of the box are a few per cent of it.
    assert!(refused < 30, "{refused} of 300 paths refused");
    eprintln!("{refused} of 300 paths reached a near-singular pose");
}

/// From q0 in one solve: the pose is recovered within a moderate range, and any answer FK gives
/// anywhere satisfies the lengths (a valid assembly mode, never a wrong pose).
#[test]
fn forward_kinematics_from_q0_recovers_nearby_poses_and_never_returns_a_wrong_one() {
    let sgp = sgp2();
    let mut rng = Rng::new(5);
    let q0 = Pose::from_xyz_angles(&PAPER_Q0);
    for _ in 0..300 {
        let mut chi = PAPER_Q0;
        for (k, c) in chi.iter_mut().enumerate() {
            *c += if k < 3 {
                rng.uniform(-0.02, 0.02)
            } else {
                rng.uniform(-0.14, 0.14)
            };
        }
        let truth = Pose::from_xyz_angles(&chi);
        let lengths = inverse_kinematics(&sgp, &truth).length;
        let sol = forward_kinematics(&sgp, &lengths, &q0, &FkOptions::default()).unwrap();
        assert!(
            (sol.pose.position - truth.position).norm() < 1e-9,
            "{chi:?}"
        );
        assert!(sol.pose.rotation.angle_to(&truth.rotation) < 1e-9);
    }
    for _ in 0..300 {
        let truth = workspace_pose(&mut rng);
        let lengths = inverse_kinematics(&sgp, &truth).length;
        if let Ok(sol) = forward_kinematics(&sgp, &lengths, &q0, &FkOptions::default()) {
            let back = inverse_kinematics(&sgp, &sol.pose).length;
            for i in 0..6 {
                assert!((back[i] - lengths[i]).abs() <= 1e-12);
            }
        }
    }
}

#[test]
fn forward_kinematics_warm_start_converges_in_few_iterations() {
    let sgp = sgp2();
    let start = Pose::from_xyz_angles(&PAPER_Q0);
    let next = start.retract(&Vec3::new(1e-4, -5e-5, 2e-5), &Vec3::new(1e-3, 0.0, -5e-4));
    let lengths = inverse_kinematics(&sgp, &next).length;
    let sol = forward_kinematics(&sgp, &lengths, &start, &FkOptions::default()).unwrap();
    assert!(sol.iterations <= 3, "{}", sol.iterations);
    assert!((sol.pose.position - next.position).norm() < 1e-12);
}

#[test]
fn forward_kinematics_reports_failure_instead_of_a_wrong_pose() {
    let sgp = sgp2();
    let q0 = Pose::from_xyz_angles(&PAPER_Q0);
    // Lengths no pose can have: every limb 1 mm while the joints are ~20 cm apart.
    let err = forward_kinematics(&sgp, &[0.001; 6], &q0, &FkOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            KinematicsError::NoConvergence { .. } | KinematicsError::NearSingular { .. }
        ),
        "{err:?}"
    );
    let err = forward_kinematics(
        &sgp,
        &[f64::NAN, 0.2, 0.2, 0.2, 0.2, 0.2],
        &q0,
        &FkOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, KinematicsError::InvalidInput { limb: Some(0), .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("limb 1"));
}

#[test]
fn near_singular_pose_is_refused() {
    // A platform lying in the plane of its base joints: every s_i has no z component, so J loses
    // the z row and FK must refuse the pose.
    let mut sgp = sgp2();
    for i in 0..6 {
        sgp.base_joints[i].z = 0.0;
        sgp.platform_joints[i].z = 0.0;
    }
    let flat = Pose::from_xyz_angles(&[0.01, 0.0, 0.0, 0.0, 0.0, 0.1]);
    let limbs = inverse_kinematics(&sgp, &flat);
    assert!(condition_number(&jacobian(&limbs)) > 1e12);
    let guess = flat.retract(&Vec3::new(0.0, 0.0, 1e-6), &Vec3::zeros());
    let err = forward_kinematics(&sgp, &limbs.length, &guess, &FkOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            KinematicsError::NearSingular { .. } | KinematicsError::NoConvergence { .. }
        ),
        "{err:?}"
    );
    // The same SGP lifted off its base plane is fine.
    let lifted = Pose::from_xyz_angles(&[0.01, 0.0, 0.12, 0.0, 0.0, 0.1]);
    let l = inverse_kinematics(&sgp, &lifted).length;
    assert!(
        forward_kinematics(
            &sgp,
            &l,
            &lifted.retract(&Vec3::new(0.003, 0.0, 0.0), &Vec3::zeros()),
            &FkOptions::default()
        )
        .is_ok()
    );
}
