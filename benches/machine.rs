//! Speed of the whole machine (issue "The whole exoskeleton as one machine"), on the 2-core
//! CI machine, targets beside each:
//! - machine inverse dynamics, 18 forces (recursive Newton-Euler over 3 rings, 36 limb bodies): < 3 us
//! - mass matrix 18 x 18 and forward dynamics (bias by Newton-Euler, Cholesky): reported
//! - one machine RK4 step with the coupled torso (4 forward dynamics): reported
//! - one machine closed-loop tick (three MRAIC controllers, the coupled RK4 plant and torso,
//!   three Kalman updates, 18 limits, strokes and pads), as run M's time over its 3001 ticks: < 20 us
//! - run M re-simulated (what a studio slider triggers), 3 s at 1 kHz, MRAIC: < 100 ms
//! - one tick of the rings' variable impedance (the identification at three rings, the band,
//!   the stroke floor, the tanks, the rings' law through the machine model's inverse dynamics),
//!   the controller alone: reported; and run M under it, whose tick has the same target as
//!   MRAIC's above (< 20 us a tick, < 100 ms the run)
//!
//! Run: `cargo bench --no-default-features --bench machine`.

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::io::machine_toml::{load_coupled_torso, load_machine};
use scolio_studio::model::coupled_torso::{CoupledTorso, TorsoState};
use scolio_studio::model::machine::{
    Exoskeleton, chain_motion, forward_dynamics, inverse_dynamics, mass_matrix,
};
use scolio_studio::model::machine_integrator::{MachineSimState, rk4_step};
use scolio_studio::model::pose::{Accel, Twist, Vec3, Vec6};
use scolio_studio::sim::machine_loop::simulate_machine;
use scolio_studio::sim::machine_runs::{MachineRun, MachineRunRequest, prepare_machine};
use scolio_studio::sim::request::ControllerKind;
use std::hint::black_box;

fn shipped() -> (Exoskeleton, CoupledTorso) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let m = load_machine(&root.join("assets/exoskeleton/machine.toml")).unwrap();
    let ex = m.exoskeleton;
    let poses = ex.ring_poses(&ex.rest);
    let torso = load_coupled_torso(&m.torso_file.unwrap(), [poses[1], poses[2], poses[3]]).unwrap();
    (ex, torso)
}

fn machine(c: &mut Criterion) {
    let (ex, torso) = shipped();
    let mut s = ex.rest_state();
    let mut a = [Accel::default(); 3];
    for (k, acc) in a.iter_mut().enumerate() {
        s.pose[k] = s.pose[k].retract(
            &Vec3::new(0.002, -0.001, 0.001),
            &Vec3::new(0.01, 0.02, -0.01),
        );
        s.twist[k] = Twist::new(Vec3::new(0.01, 0.02, -0.01), Vec3::new(0.1, -0.2, 0.1));
        *acc = Accel::new(Vec3::new(0.3, -0.2, 0.1), Vec3::new(1.0, 2.0, -1.0));
    }
    let wrench = [Vec6::repeat(0.5); 3];
    // Target < 3 us.
    c.bench_function("machine inverse_dynamics (18 forces)", |b| {
        b.iter(|| inverse_dynamics(&ex, black_box(&s), black_box(&a), &wrench).unwrap())
    });
    c.bench_function("machine mass_matrix (18 x 18)", |b| {
        let chain = chain_motion(&ex, &s, &[Accel::default(); 3]);
        b.iter(|| mass_matrix(&ex, black_box(&chain)))
    });
    let tau = inverse_dynamics(&ex, &s, &a, &wrench).unwrap().tau;
    c.bench_function("machine forward_dynamics", |b| {
        b.iter(|| forward_dynamics(&ex, black_box(&s), black_box(&tau), &wrench).unwrap())
    });
    let state = MachineSimState {
        machine: s,
        torso: TorsoState::default(),
    };
    c.bench_function("machine rk4_step with the coupled torso", |b| {
        b.iter(|| rk4_step(&ex, Some(&torso), black_box(&state), &tau, 1e-3).unwrap())
    });
    // Target < 50 us (issue 28): the whole chain's static equilibrium (102 dof, the pads'
    // contact set by Newton, each solve through the condensed spine), at a three-point push
    // where some pads leave the skin. Beside it, reported: the same through the banded solve
    // of the whole chain (the tests' second formulation).
    let mut pushed = torso.ring_rest;
    pushed[1].position.y -= torso.levels[1].centre.y * 0.8;
    c.bench_function("spine chain equilibrium (102 dof, pads on and off)", |b| {
        b.iter(|| torso.chain_equilibrium(black_box(&pushed)).unwrap())
    });
    c.bench_function(
        "spine chain equilibrium, banded solve of the whole chain",
        |b| b.iter(|| torso.banded_equilibrium(black_box(&pushed)).unwrap()),
    );
    // Target: < 100 ms for the run, < 20 us per tick (3001 ticks).
    let req = MachineRunRequest::new(MachineRun::M, ControllerKind::MRAIC);
    let (sc, mut controllers) = prepare_machine(&ex, Some(&torso), &req).unwrap();
    let mut group = c.benchmark_group("machine closed loop");
    group.sample_size(10);
    group.bench_function("run M, 3001 ticks, MRAIC x3", |b| {
        b.iter(|| {
            let r = simulate_machine(&sc, &mut controllers);
            assert!(r.error.is_none());
            r.samples.len()
        })
    });
    // The same run under the rings' variable impedance (with the probe it needs), beside it.
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::VIC);
    req.probe = Some(scolio_studio::sim::machine_loop::machine_default_probe());
    let (sc_vic, mut vic) = prepare_machine(&ex, Some(&torso), &req).unwrap();
    group.bench_function("run M, 3001 ticks, the rings' VIC", |b| {
        b.iter(|| {
            let r = simulate_machine(&sc_vic, &mut vic);
            assert!(r.error.is_none());
            r.samples.len()
        })
    });
    group.finish();
    rings_tick(c, &ex, &torso);
}

/// One tick of the rings' variable impedance, the controller alone, at a moving state past its
/// start (the identification running, the stiffness varying).
fn rings_tick(c: &mut Criterion, ex: &Exoskeleton, torso: &CoupledTorso) {
    use scolio_studio::control::ring_impedance::MachineControlInput;
    use scolio_studio::sim::machine_loop::{MachineControl, machine_default_probe};
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::VIC);
    req.probe = Some(machine_default_probe());
    let (sc, control) = prepare_machine(ex, Some(torso), &req).unwrap();
    let MachineControl::Rings(mut ring) = control else {
        panic!("vic on the machine is the rings' controller");
    };
    let desired: [_; 3] =
        std::array::from_fn(|k| sc.trajectory.sgp[k].as_ref().unwrap().sample(1.5));
    let mut state = ex.rest_state();
    for (k, d) in desired.iter().enumerate() {
        state.pose[k] = d.pose;
        state.twist[k] = Twist::new(
            Vec3::new(0.001, -0.002, 0.0005),
            Vec3::new(0.01, 0.0, -0.01),
        );
    }
    let wrench = [Vec6::new(2.0, 30.0, 0.5, 0.1, 0.0, 0.05); 3];
    let mut t = 1.5;
    c.bench_function("rings' variable impedance tick", |b| {
        b.iter(|| {
            t += 1e-3;
            let input = MachineControlInput {
                t,
                dt: 1e-3,
                desired: &desired,
                measured: black_box(&state),
                wrench: &wrench,
            };
            ring.step(&input).unwrap()
        })
    });
}

criterion_group!(benches, machine);
criterion_main!(benches);
