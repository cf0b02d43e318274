//! The control-rate functions allocate nothing: a counting global allocator proves it.
//! It counts per thread, so the test harness's own threads cannot disturb the count.

use scolio_studio::control::impedance::ImpedanceController;
use scolio_studio::control::kalman::{ImpedanceEstimator, KalmanForm, KalmanSettings};
use scolio_studio::control::mraic::MraicController;
use scolio_studio::control::{ControlInput, Controller, tracking_error};
use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::dynamics::inverse_dynamics;
use scolio_studio::model::integrator::{PlatformState, rk4_step};
use scolio_studio::model::kinematics::{FkOptions, forward_kinematics, inverse_kinematics};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::trajectory::{PAPER_Q0, run_a};
use scolio_studio::sim::plant::Plant;
use scolio_studio::sim::runs::{PaperRun, RunDReference, ic_gains, mraic_gains, scenario};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Allocations made by this thread (const-initialised: reading it never allocates).
    static THREAD_ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> usize {
    THREAD_ALLOCATIONS.with(|c| c.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_step_allocates_nothing() {
    // Model, torso and trajectory are built (and allocate) once, before counting.
    let sgp = paper_sgp2();
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    let torso = shipped_torso("six", rest).unwrap();
    let traj = run_a();
    let options = FkOptions::default();
    let mut state = PlatformState {
        pose: rest,
        twist: Default::default(),
    };
    let mut checksum = 0.0;
    // The closed loop: MRAIC, the plant with run B's contact plane, the Kalman estimate.
    let sc = scenario(PaperRun::B, 1);
    let mut mraic = MraicController::new(
        sc.sgp.clone(),
        mraic_gains(PaperRun::B, RunDReference::Paper),
    )
    .unwrap();
    let mut ic = ImpedanceController::new(sc.sgp.clone(), ic_gains(PaperRun::B)).unwrap();
    let mut pd = scolio_studio::control::joint_pd::JointPdController::new(
        sc.sgp.clone(),
        Default::default(),
    )
    .unwrap();
    let mut plant = Plant::new(
        sc.sgp.clone(),
        sc.environment.clone(),
        sc.trajectory.sample(0.0).pose,
        2,
    );
    let mut kalman = ImpedanceEstimator::new(KalmanSettings::default());
    let mut shared = ImpedanceEstimator::new(KalmanSettings {
        form: KalmanForm::Shared,
        ..Default::default()
    });

    // The rig link: a datagram encoded, decoded and accounted per tick.
    let mut link = scolio_studio::rig::link::LinkStats::default();
    let mut datagram = [0u8; scolio_studio::rig::protocol::MAX_DATAGRAM];
    let mut telemetry = scolio_studio::rig::protocol::Message {
        sequence: 0,
        timestamp_us: 0,
        payload: scolio_studio::rig::protocol::Payload::Heartbeat,
    };

    let before = allocations();
    for k in 0..200 {
        telemetry.sequence = k;
        let n = scolio_studio::rig::protocol::encode(&telemetry, &mut datagram);
        checksum += link
            .receive(&datagram[..n], true)
            .map_or(1.0, |m| m.sequence as f64);
        let p = traj.sample(k as f64 * 1e-3);
        let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
        let id = inverse_dynamics(&sgp, &p.pose, &p.twist, &p.accel, &fe).unwrap();
        state = rk4_step(&sgp, &torso, &state, &id.tau, &Vec6::zeros(), 1e-3).unwrap();
        let target = p.pose.retract(&Vec3::new(1e-5, 0.0, 0.0), &Vec3::zeros());
        let lengths = inverse_kinematics(&sgp, &target).length;
        let fk = forward_kinematics(&sgp, &lengths, &p.pose, &options).unwrap();
        checksum += id.tau[0] + state.pose.position.x + fk.pose.position.x;
        let d = sc.trajectory.sample(0.4 + k as f64 * 1e-3);
        let fm = plant.wrench(&[0.0; 6]).unwrap();
        let input = ControlInput {
            t: d.t,
            dt: 1e-3,
            desired: &d,
            pose: &plant.state.pose,
            twist: &plant.state.twist,
            wrench: &fm,
            planned_wrench: Vec6::zeros(),
        };
        let tau = mraic.step(&input).unwrap();
        let tau_ic = ic.step(&input).unwrap();
        let tau_pd = pd.step(&input).unwrap();
        let (e, e_d) = tracking_error(&d, &plant.state.pose, &plant.state.twist);
        kalman.update(&e, &e_d, &fm, 1e-3);
        shared.update(&e, &e_d, &fm, 1e-3);
        plant.step(&tau, 1e-3).unwrap();
        checksum += tau_ic[0] + tau_pd[0] + kalman.estimate().0[0] + shared.estimate().0[0];
    }
    let after = allocations();
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "heap allocations in 200 steps");
    // The counter does count: one boxed value is one allocation.
    let boxed = std::hint::black_box(Box::new(checksum));
    assert_eq!(allocations() - after, 1);
    drop(boxed);
}

#[test]
fn decoding_and_accounting_the_fuzz_corpus_allocates_nothing() {
    use scolio_studio::rig::link::check_datagram_and_sealed;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus/decode");
    let corpus: Vec<Vec<u8>> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    assert!(corpus.len() > 50);
    let before = allocations();
    let mut ok = 0usize;
    for bytes in &corpus {
        ok += check_datagram_and_sealed(bytes).is_ok() as usize;
    }
    let after = allocations();
    assert_eq!(ok, corpus.len());
    assert_eq!(after - before, 0, "allocations while decoding the corpus");
}

/// A machine tick allocates nothing: three controllers, three Kalman estimates, the coupled
/// RK4 plant with the coupled torso, 18 limits, strokes and pads (and the coupled computed
/// torque; and the rings' impedance, fixed and variable, in place of the three). The whole run's allocations
/// do not depend on its length (the samples are reserved once), so 200 more ticks add none.
#[test]
fn a_machine_tick_allocates_nothing() {
    use scolio_studio::io::machine_toml::{load_coupled_torso, load_machine};
    use scolio_studio::sim::machine_loop::simulate_machine;
    use scolio_studio::sim::machine_runs::{MachineRun, MachineRunRequest, prepare_machine};
    use scolio_studio::sim::request::ControllerKind;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let m = load_machine(&root.join("assets/exoskeleton/machine.toml")).unwrap();
    let ex = m.exoskeleton;
    let poses = ex.ring_poses(&ex.rest);
    let torso = load_coupled_torso(&m.torso_file.unwrap(), [poses[1], poses[2], poses[3]]).unwrap();
    // The rings' impedance too, fixed and variable (the variable part acts from 1 s on, with
    // the probe exciting the identification: the runs are 1.2 and 1.4 s).
    use scolio_studio::sim::machine_runs::MachineDesign;
    for (kind, design, start) in [
        (ControllerKind::IC, MachineDesign::PerSgp, 0.0),
        (ControllerKind::MRAIC, MachineDesign::PerSgp, 0.0),
        (ControllerKind::MRAIC, MachineDesign::PerSgpCoupled, 0.0),
        (ControllerKind::IC, MachineDesign::Rings, 0.0),
        (ControllerKind::VIC, MachineDesign::Rings, 1.0),
    ] {
        let mut req = MachineRunRequest::new(MachineRun::M, kind);
        req.settings.design = design;
        if kind == ControllerKind::VIC {
            req.probe = Some(scolio_studio::sim::machine_loop::machine_default_probe());
        }
        let (mut sc, mut controllers) = prepare_machine(&ex, Some(&torso), &req).unwrap();
        let count = |sc: &scolio_studio::sim::machine_loop::MachineScenario,
                     c: &mut scolio_studio::sim::machine_loop::MachineControl| {
            let before = allocations();
            let r = simulate_machine(sc, c);
            assert!(r.error.is_none(), "{:?}", r.error);
            (allocations() - before, r.samples.len())
        };
        sc.duration = start + 0.2;
        let (short, n1) = count(&sc, &mut controllers);
        sc.duration = start + 0.4;
        let (long, n2) = count(&sc, &mut controllers);
        assert_eq!(n2 - n1, 200);
        assert_eq!(
            long,
            short,
            "{kind:?} ({}): allocations grow with the ticks",
            controllers.name()
        );
    }
}

/// The software rig's tick (three controllers on the coupled machine and torso, sensors, the
/// telemetry) and the host's update of a telemetry message (FK of three SGPs, the pads' wrench,
/// three Kalman estimates) allocate nothing, enabled and moving or held unpowered, with the
/// coupled computed torque (set-point byte 3) off and on.
#[test]
fn a_rig_tick_and_a_host_update_allocate_nothing() {
    use scolio_studio::rig::emulator::RigSim;
    use scolio_studio::rig::live_state::LiveState;
    use scolio_studio::rig::protocol::{ControllerId, Message, Payload, SetPoint, Target};
    for coupled in [false, true] {
        let mut rig = RigSim::new(1);
        let mut host = LiveState::default();
        let target = |p: [f32; 6]| Target {
            pose: p,
            duration_s: 0.2,
        };
        let sp = Message {
            sequence: 1,
            timestamp_us: 0,
            payload: Payload::SetPoint(SetPoint {
                enable: true,
                probe: false,
                coupled,
                controller: ControllerId::Mraic,
                targets: [
                    target([0.0; 6]),
                    target([-0.005, -0.01, 0.0, 0.0, 0.0, 0.0]),
                    target([0.0, 0.0, 0.0, 0.0, 0.0, 0.05]),
                ],
            }),
        };
        rig.apply(&sp).unwrap();
        assert_eq!(rig.coupled, coupled);
        // The set-point's plan is made (and allocates) once; the ticks after it allocate
        // nothing, through the watchdog's trip at 50 ms and the unpowered hold after it.
        for _ in 0..3 {
            let t = rig.tick();
            host.update(rig.now_us, &t);
        }
        let before = allocations();
        let mut frames = 0;
        for _ in 0..120 {
            let t = rig.tick();
            frames += host.update(rig.now_us, &t).is_some() as usize;
        }
        assert_eq!(allocations() - before, 0, "coupled: {coupled}");
        assert_eq!(frames, 120);
    }
}

/// The torso's online identification (issue: torso identification) allocates nothing per tick,
/// nor does a changing torso's wrench.
#[test]
fn an_identification_tick_and_a_changing_torso_allocate_nothing() {
    use scolio_studio::control::identify::{IdentifySettings, TorsoIdentifier};
    use scolio_studio::model::torso::{Breathing, StiffnessStep, TorsoVariation};
    let mut id = TorsoIdentifier::new(IdentifySettings::default()).unwrap();
    let mut torso = shipped_torso("six", Pose::from_xyz_angles(&PAPER_Q0)).unwrap();
    torso.variation = TorsoVariation {
        step: Some(StiffnessStep {
            at_s: 0.5,
            fraction: 0.5,
            rise_s: 0.2,
        }),
        drift_per_min: 0.1,
        breathing: Some(Breathing {
            amplitude_m: 2e-3,
            frequency_hz: 0.25,
            direction: Vec3::x(),
        }),
    };
    let twist = Vec6::repeat(1e-3);
    let before = allocations();
    let mut sink = 0.0;
    for i in 0..2000 {
        let t = i as f64 * 1e-3;
        let mut chi = PAPER_Q0;
        chi[0] += 1e-3 * (8.0 * t).sin();
        torso.time = t;
        let f = torso
            .split(&Pose::from_xyz_angles(&chi), &Default::default())
            .force;
        id.update(&chi, &twist, &f, 1e-3);
        sink += id.estimate().stiffness[0];
    }
    assert_eq!(allocations() - before, 0);
    assert!(sink.is_finite());
}

/// The machine's identification of its three rings together (`RingsIdentifier`, on the
/// machine loop and the host's telemetry) allocates nothing per tick.
#[test]
fn the_three_rings_identification_allocates_nothing() {
    use scolio_studio::control::identify::{IdentifySettings, RingsIdentifier};
    let mut id = RingsIdentifier::new(IdentifySettings::default()).unwrap();
    let before = allocations();
    let mut sink = 0.0;
    for i in 0..2000 {
        let t = i as f64 * 1e-3;
        let chi: [[f64; 6]; 3] = std::array::from_fn(|k| {
            let mut c = [0.0; 6];
            c[0] = 1e-3 * ((6.0 + k as f64) * t).sin();
            c[1] = 1e-3 * ((9.0 + k as f64) * t).sin();
            c
        });
        let rate = [Vec6::repeat(1e-3); 3];
        let w: [Vec6; 3] = std::array::from_fn(|k| Vec6::repeat(3000.0 * chi[k][0]));
        id.update(&chi, &rate, &w, 1e-3);
        sink += id.estimate()[1].stiffness[0];
    }
    assert_eq!(allocations() - before, 0);
    assert!(sink.is_finite());
}
