//! The closed-form dynamics (eqs 1-17) and the torso (eq 18) against independent checks:
//! symmetry and definiteness of M, the Coriolis identity, energy of the 13 bodies in free motion,
//! power balance on a fast trajectory, and a Newton-Euler formulation body by body.

mod common;
use common::*;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::bodies::{inverse_dynamics_newton_euler, mechanical_energy};
use scolio_studio::model::dynamics::{
    dynamics_terms, forward_dynamics, inverse_dynamics, mass_matrix, task_force,
};
use scolio_studio::model::integrator::{PlatformState, rk4_step};
use scolio_studio::model::kinematics::{inverse_kinematics, limb_rates};
use scolio_studio::model::pose::{Mat6, Pose, Twist, Vec3, Vec6};
use scolio_studio::model::sgp::{CoriolisForm, Sgp, TransverseInertia};
use scolio_studio::model::torso::Torso;
use scolio_studio::model::trajectory::PAPER_Q0;

const VARIANTS: [TransverseInertia; 2] = [
    TransverseInertia::CylinderPlusPiston,
    TransverseInertia::Cylinder,
];

fn mass_at(sgp: &Sgp, pose: &Pose) -> Mat6 {
    dynamics_terms(sgp, pose, &Twist::default(), &inverse_kinematics(sgp, pose)).mass
}

/// The vector form used at the control rate equals the matrix form M chi_dd + C chi_d + G.
#[test]
fn vector_form_equals_matrix_form() {
    let mut rng = Rng::new(13);
    for ti in VARIANTS {
        for cf in [CoriolisForm::Derived, CoriolisForm::PaperEq14] {
            let sgp = sgp2_with(cf, ti);
            for _ in 0..50 {
                let pose = workspace_pose(&mut rng);
                let tw = random_twist(&mut rng);
                let acc = Twist::new(rng.vec3(2.0), rng.vec3(20.0));
                let limbs = inverse_kinematics(&sgp, &pose);
                let t = dynamics_terms(&sgp, &pose, &tw, &limbs);
                let matrix = t.mass * acc.to_vector() + t.coriolis * tw.to_vector() + t.gravity;
                let vector = task_force(&sgp, &pose, &tw, &acc, &limbs);
                assert!(
                    (matrix - vector).norm() < 1e-12 * matrix.norm().max(1.0),
                    "{matrix} vs {vector}"
                );
                assert!((mass_matrix(&sgp, &pose, &limbs) - t.mass).norm() < 1e-15);
            }
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let mut rng = Rng::new(3);
    for ti in VARIANTS {
        let sgp = sgp2_with(CoriolisForm::Derived, ti);
        for _ in 0..100 {
            let pose = workspace_pose(&mut rng);
            let m = mass_at(&sgp, &pose);
            assert!((m - m.transpose()).norm() < 1e-15 * m.norm());
            let eig = m.symmetric_eigen().eigenvalues;
            assert!(eig.min() > 0.0, "{eig}");
            // Kinetic energy 1/2 v^T M v equals the bodies' energy, for any twist.
            let tw = random_twist(&mut rng);
            let t_m = 0.5 * tw.to_vector().dot(&(m * tw.to_vector()));
            let t_b = mechanical_energy(&sgp, &pose, &tw).kinetic;
            assert!((t_m - t_b).abs() < 1e-12 * t_b.max(1e-3), "{t_m} vs {t_b}");
        }
    }
}

/// Gravity G against the gradient of the bodies' potential energy, along every twist direction.
#[test]
fn gravity_is_the_gradient_of_the_potential_energy() {
    let sgp = sgp2();
    let mut rng = Rng::new(4);
    let h = 1e-6;
    for _ in 0..30 {
        let pose = workspace_pose(&mut rng);
        let g = dynamics_terms(
            &sgp,
            &pose,
            &Twist::default(),
            &inverse_kinematics(&sgp, &pose),
        )
        .gravity;
        for k in 0..6 {
            let mut e = Vec6::zeros();
            e[k] = h;
            let step = |s: f64| {
                let p = pose.retract(
                    &(Vec3::new(e[0], e[1], e[2]) * s),
                    &(Vec3::new(e[3], e[4], e[5]) * s),
                );
                mechanical_energy(&sgp, &p, &Twist::default()).potential
            };
            let fd = (step(1.0) - step(-1.0)) / (2.0 * h);
            assert!((fd - g[k]).abs() < 1e-7, "k {k}: {fd} vs {}", g[k]);
        }
    }
}

/// chi_d^T (M_dot - 2 C) chi_d, with M_dot by central differences along the twist.
fn coriolis_identity_residual(sgp: &Sgp, pose: &Pose, tw: &Twist) -> (f64, f64) {
    let h = 1e-6;
    let (v, w) = (tw.linear, tw.angular);
    let m_plus = mass_at(sgp, &pose.retract(&(v * h), &(w * h)));
    let m_minus = mass_at(sgp, &pose.retract(&(-v * h), &(-w * h)));
    let m_dot = (m_plus - m_minus) / (2.0 * h);
    let c = dynamics_terms(sgp, pose, tw, &inverse_kinematics(sgp, pose)).coriolis;
    let x = tw.to_vector();
    let scale = x.dot(&(m_dot * x)).abs() + x.dot(&(c * x)).abs();
    (x.dot(&((m_dot - 2.0 * c) * x)), scale)
}

#[test]
fn coriolis_satisfies_the_energy_identity() {
    let mut rng = Rng::new(9);
    for ti in VARIANTS {
        let sgp = sgp2_with(CoriolisForm::Derived, ti);
        for _ in 0..100 {
            let pose = workspace_pose(&mut rng);
            let tw = random_twist(&mut rng);
            let (r, scale) = coriolis_identity_residual(&sgp, &pose, &tw);
            assert!(r.abs() < 1e-7 * scale.max(1e-6), "residual {r} of {scale}");
        }
    }
}

/// The paper's eq 14 as printed (m_co with m1 c1 / l) breaks the identity: kept as a variant only.
#[test]
fn paper_eq14_as_printed_fails_the_energy_identity() {
    let sgp = sgp2_with(
        CoriolisForm::PaperEq14,
        TransverseInertia::CylinderPlusPiston,
    );
    let mut rng = Rng::new(9);
    let mut worst: f64 = 0.0;
    for _ in 0..50 {
        let pose = workspace_pose(&mut rng);
        let tw = random_twist(&mut rng);
        let (r, scale) = coriolis_identity_residual(&sgp, &pose, &tw);
        worst = worst.max(r.abs() / scale);
    }
    assert!(
        worst > 1e-3,
        "the printed eq 14 unexpectedly passes ({worst})"
    );
}

fn free_motion_energy_drift(sgp: &Sgp, seconds: f64, dt: f64) -> f64 {
    let torso = Torso::none(Pose::from_xyz_angles(&PAPER_Q0));
    let mut state = PlatformState {
        pose: Pose::from_xyz_angles(&PAPER_Q0),
        twist: Twist::new(Vec3::new(0.05, -0.1, 0.5), Vec3::new(0.6, -0.4, 0.9)),
    };
    let e0 = mechanical_energy(sgp, &state.pose, &state.twist).total();
    let mut worst: f64 = 0.0;
    let steps = (seconds / dt).round() as usize;
    for _ in 0..steps {
        state = rk4_step(sgp, &torso, &state, &[0.0; 6], &Vec6::zeros(), dt).unwrap();
        let e = mechanical_energy(sgp, &state.pose, &state.twist).total();
        worst = worst.max((e - e0).abs());
    }
    worst
}

#[test]
fn free_motion_under_gravity_conserves_the_energy_of_the_13_bodies() {
    for ti in VARIANTS {
        let sgp = sgp2_with(CoriolisForm::Derived, ti);
        // 0.1 s of free flight: the platform rises, turns and falls back (about 1 J in play).
        let drift = free_motion_energy_drift(&sgp, 0.1, 1e-4);
        eprintln!("free motion, {ti:?}: max |E - E0| = {drift:.3e} J");
        assert!(drift < 1e-9, "{ti:?}: energy drifts by {drift} J");
    }
    let paper = sgp2_with(
        CoriolisForm::PaperEq14,
        TransverseInertia::CylinderPlusPiston,
    );
    let drift = free_motion_energy_drift(&paper, 0.1, 1e-4);
    eprintln!("free motion, printed eq 14: max |E - E0| = {drift:.3e} J");
    assert!(
        drift > 1e-6,
        "printed eq 14 should not conserve energy: {drift} J"
    );
}

#[test]
fn rk4_converges_at_fourth_order() {
    let sgp = sgp2();
    let torso = shipped_torso("six", Pose::from_xyz_angles(&PAPER_Q0)).unwrap();
    let start = PlatformState {
        pose: Pose::from_xyz_angles(&PAPER_Q0),
        twist: Twist::new(Vec3::new(0.05, -0.1, 0.2), Vec3::new(0.6, -0.4, 0.9)),
    };
    let tau = [3.0, -2.0, 1.0, 4.0, -1.0, 2.0];
    let run = |dt: f64| {
        let mut s = start;
        for _ in 0..(0.05 / dt).round() as usize {
            s = rk4_step(&sgp, &torso, &s, &tau, &Vec6::zeros(), dt).unwrap();
        }
        s
    };
    let (a, b, c) = (run(2e-3), run(1e-3), run(5e-4));
    let e1 = (a.pose.position - b.pose.position).norm();
    let e2 = (b.pose.position - c.pose.position).norm();
    let ratio = e1 / e2;
    assert!(
        ratio > 12.0 && ratio < 20.0,
        "error ratio {ratio} (16 expected)"
    );
}

fn torsos() -> Vec<(&'static str, Torso)> {
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    ["none", "sagittal", "six"]
        .iter()
        .map(|n| (*n, shipped_torso(n, rest).unwrap()))
        .collect()
}

/// sum tau_i l_dot_i = dE/dt + F_e . twist on the fast rotating sine, with E the bodies' energy.
#[test]
fn power_balance_on_the_fast_rotating_sine() {
    let traj = issue_sine();
    let h = 1e-5;
    for ti in VARIANTS {
        let sgp = sgp2_with(CoriolisForm::Derived, ti);
        for (name, torso) in torsos() {
            let mut worst: f64 = 0.0;
            let mut peak: f64 = 0.0;
            for k in 1..100 {
                let t = k as f64 * 0.01;
                let p = traj.sample(t);
                let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
                let id = inverse_dynamics(&sgp, &p.pose, &p.twist, &p.accel, &fe).unwrap();
                let l_dot = limb_rates(&id.limbs, &p.twist);
                let actuator_power: f64 = (0..6).map(|i| id.tau[i] * l_dot[i]).sum();
                let energy = |t: f64| {
                    let q = traj.sample(t);
                    mechanical_energy(&sgp, &q.pose, &q.twist).total()
                };
                let de_dt = (energy(t + h) - energy(t - h)) / (2.0 * h);
                let env_power = fe.dot(&p.twist.to_vector());
                worst = worst.max((actuator_power - de_dt - env_power).abs());
                peak = peak.max(actuator_power.abs());
            }
            eprintln!(
                "power balance {name} {ti:?}: worst {worst:.3e} W, peak actuator power {peak:.3} W"
            );
            assert!(
                peak > 0.1,
                "{name}: the test motion must do real work ({peak} W)"
            );
            assert!(
                worst < 1e-5,
                "{name} {ti:?}: power balance off by {worst} W (peak {peak} W)"
            );
        }
    }
}

/// The torso's own power: F_e . twist = d/dt(elastic + tissue kinetic energy) + damping losses.
#[test]
fn torso_wrench_is_consistent_with_its_energy() {
    let traj = issue_sine();
    let h = 1e-6;
    for (name, torso) in torsos() {
        for k in 1..50 {
            let t = k as f64 * 0.02;
            let p = traj.sample(t);
            let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
            let energy = |t: f64| {
                let q = traj.sample(t);
                torso.potential_energy(&q.pose) + torso.kinetic_energy(&q.pose, &q.twist)
            };
            let de_dt = (energy(t + h) - energy(t - h)) / (2.0 * h);
            let losses: f64 = torso
                .elements
                .iter()
                .enumerate()
                .map(|(j, e)| {
                    e.damping
                        * torso
                            .element_state(j, &p.pose, &p.twist, &p.accel)
                            .rate
                            .powi(2)
                })
                .sum();
            let power = fe.dot(&p.twist.to_vector());
            assert!((power - de_dt - losses).abs() < 1e-6, "{name} t {t}");
        }
    }
}

#[test]
fn six_pads_are_as_stiff_in_x_as_the_sagittal_spring() {
    // K_e = dF_e/dchi by central differences at rest: both files give 3866.5 N/m along {B}'s x.
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    let x_axis = rest.rotation * Vec3::x();
    for name in ["sagittal", "six"] {
        let torso = shipped_torso(name, rest).unwrap();
        let h = 1e-6;
        let f = |s: f64| {
            torso.wrench(
                &rest.retract(&(x_axis * s), &Vec3::zeros()),
                &Twist::default(),
                &Twist::default(),
            )
        };
        let k = (f(h) - f(-h)).fixed_rows::<3>(0).dot(&x_axis) / (2.0 * h);
        assert!((k - 3866.5).abs() < 1e-4, "{name}: {k}");
    }
}

/// The closed form against Newton-Euler body by body, to 1e-6 N, on the fast sine with each torso.
#[test]
fn closed_form_agrees_with_newton_euler() {
    let traj = issue_sine();
    for ti in VARIANTS {
        let sgp = sgp2_with(CoriolisForm::Derived, ti);
        for (name, torso) in torsos() {
            let mut worst: f64 = 0.0;
            for k in 0..=200 {
                let p = traj.sample(k as f64 * 0.005);
                let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
                let cf = inverse_dynamics(&sgp, &p.pose, &p.twist, &p.accel, &fe)
                    .unwrap()
                    .tau;
                let ne =
                    inverse_dynamics_newton_euler(&sgp, &p.pose, &p.twist, &p.accel, &fe).unwrap();
                for i in 0..6 {
                    worst = worst.max((cf[i] - ne[i]).abs());
                }
            }
            eprintln!("Newton-Euler vs closed form, {name} {ti:?}: {worst:.3e} N");
            assert!(worst < 1e-6, "{name} {ti:?}: {worst} N");
        }
    }
    // The printed eq 14 differs from Newton-Euler by far more.
    let paper = sgp2_with(
        CoriolisForm::PaperEq14,
        TransverseInertia::CylinderPlusPiston,
    );
    let mut worst: f64 = 0.0;
    for k in 0..=200 {
        let p = traj.sample(k as f64 * 0.005);
        let cf = inverse_dynamics(&paper, &p.pose, &p.twist, &p.accel, &Vec6::zeros())
            .unwrap()
            .tau;
        let ne = inverse_dynamics_newton_euler(&paper, &p.pose, &p.twist, &p.accel, &Vec6::zeros())
            .unwrap();
        for i in 0..6 {
            worst = worst.max((cf[i] - ne[i]).abs());
        }
    }
    eprintln!("Newton-Euler vs printed eq 14: {worst:.3e} N");
    assert!(worst > 1e-4, "{worst}");
}

/// Forward dynamics inverts inverse dynamics, the torso's mass term included.
#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    let sgp = sgp2();
    let mut rng = Rng::new(21);
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    let torso = shipped_torso("six", rest).unwrap();
    for _ in 0..50 {
        let pose = workspace_pose(&mut rng);
        let tw = random_twist(&mut rng);
        let acc = Twist::new(rng.vec3(2.0), rng.vec3(20.0));
        let fe = torso.wrench(&pose, &tw, &acc);
        let id = inverse_dynamics(&sgp, &pose, &tw, &acc, &fe).unwrap();
        let env = torso.split(&pose, &tw);
        let back = forward_dynamics(&sgp, &pose, &tw, &id.tau, &env.mass, &env.force).unwrap();
        assert!((back.to_vector() - acc.to_vector()).norm() < 1e-9 * acc.to_vector().norm());
    }
}

#[test]
fn bad_states_are_errors_not_panics() {
    let sgp = sgp2();
    let pose = Pose::from_xyz_angles(&PAPER_Q0);
    let nan = Twist::new(Vec3::new(f64::NAN, 0.0, 0.0), Vec3::zeros());
    assert!(inverse_dynamics(&sgp, &pose, &nan, &Twist::default(), &Vec6::zeros()).is_err());
    assert!(
        inverse_dynamics(
            &sgp,
            &pose,
            &Twist::default(),
            &Twist::default(),
            &Vec6::repeat(f64::INFINITY)
        )
        .is_err()
    );
    // A pose that puts B_1 on A_1.
    let mut degenerate = pose;
    degenerate.position = sgp.base_joints[0] - pose.rotation * sgp.platform_joints[0];
    let err = inverse_dynamics(
        &sgp,
        &degenerate,
        &Twist::default(),
        &Twist::default(),
        &Vec6::zeros(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("limb 1"), "{err}");
    let state = PlatformState { pose, twist: nan };
    let torso = Torso::none(pose);
    assert!(rk4_step(&sgp, &torso, &state, &[0.0; 6], &Vec6::zeros(), 1e-3).is_err());
}
