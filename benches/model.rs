//! Speed of the model core, per call. Targets (issue "Foundation", on the 2-core CI machine):
//! - inverse_dynamics (one step: IK, M, C, G, J^T solve):  < 1 us
//! - forward_kinematics (warm start, 1 ms of motion away): < 3 us
//! - inverse_kinematics, dynamics_terms, rk4_step: reported, no target yet (the control issue
//!   sets the closed-loop budget).
//!
//! Run: `cargo bench --no-default-features --bench model`.

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::dynamics::{dynamics_terms, inverse_dynamics};
use scolio_studio::model::integrator::{PlatformState, rk4_step};
use scolio_studio::model::kinematics::{FkOptions, forward_kinematics, inverse_kinematics};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::trajectory::{PAPER_Q0, run_a};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let sgp = paper_sgp2();
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    let torso = shipped_torso("sagittal", rest).unwrap();
    let p = run_a().sample(0.3);
    let fe = torso.wrench(&p.pose, &p.twist, &p.accel);

    c.bench_function("inverse_kinematics", |b| {
        b.iter(|| inverse_kinematics(&sgp, black_box(&p.pose)))
    });
    c.bench_function("dynamics_terms (M, C, G)", |b| {
        let limbs = inverse_kinematics(&sgp, &p.pose);
        b.iter(|| dynamics_terms(&sgp, black_box(&p.pose), black_box(&p.twist), &limbs))
    });
    // Target < 1 us.
    c.bench_function("inverse_dynamics step", |b| {
        b.iter(|| {
            inverse_dynamics(
                &sgp,
                black_box(&p.pose),
                black_box(&p.twist),
                black_box(&p.accel),
                black_box(&fe),
            )
        })
    });
    // Target < 3 us: the live rig's case, the previous pose 1 ms (0.1 mm, 1 mrad) away.
    let options = FkOptions::default();
    let moved = p
        .pose
        .retract(&Vec3::new(1e-4, -5e-5, 2e-5), &Vec3::new(1e-3, 0.0, -5e-4));
    let lengths = inverse_kinematics(&sgp, &moved).length;
    c.bench_function("forward_kinematics warm start", |b| {
        b.iter(|| forward_kinematics(&sgp, black_box(&lengths), black_box(&p.pose), &options))
    });
    let state = PlatformState {
        pose: p.pose,
        twist: p.twist,
    };
    let tau = inverse_dynamics(&sgp, &p.pose, &p.twist, &p.accel, &fe)
        .unwrap()
        .tau;
    c.bench_function("rk4_step (sagittal torso)", |b| {
        b.iter(|| {
            rk4_step(
                &sgp,
                &torso,
                black_box(&state),
                black_box(&tau),
                &Vec6::zeros(),
                1e-3,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
