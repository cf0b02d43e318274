//! Speed of the model core, per call. Targets (issue "Foundation", on the 2-core CI machine):
//! - inverse_dynamics (one step: IK, M, C, G, J^T solve):  < 1 us
//! - forward_kinematics (warm start, 1 ms of motion away): < 3 us
//! - one closed-loop MRAIC tick (controller + plant RK4 step + Kalman):  < 5 us
//! - run B, 2 s at 1 kHz (2001 ticks), MRAIC:                          < 20 ms
//! - load the shipped 200k-triangle scan (binary PLY, checks and hole report): < 300 ms
//! - the four rings from the scan (cuts, contours, solids, mass properties):   < 2 s
//! - inverse_kinematics, dynamics_terms, rk4_step: reported.
//! - rig link: decode and account one telemetry datagram: reported.
//! - rig link, version 2: seal (HMAC-SHA256 tag) and open (frame, key id, tag, fields, session,
//!   order) one telemetry datagram, together: < 2 us (issue "Nobody else at the controls").
//! - software rig tick (three MRAIC controllers on the coupled machine and torso, RK4, sensors,
//!   telemetry), enabled and moving: < 100 us (a tenth of its 1 ms real-time period); the same
//!   with the coupled computed torque (the machine's inverse dynamics added): < 100 us too.
//! - rig host: decode + forward kinematics (warm, all three SGPs) + pad forces + Kalman estimate
//!   per telemetry message: < 10 us (issue "The live rig").
//! - rig loopback at 1 kHz (the software rig on its real-time loop, the host's LiveSession on
//!   UDP loopback): the p99 of datagram arrival to updated frame over each sample's messages,
//!   reported as the time per message: < 500 us (issue "The live rig"). Flat sampling, 10
//!   samples of 2000 messages (2 s of stream each).
//!
//! - one tick of the torso's online identification at one ring: < 2 us (issue: torso
//!   identification).
//! - one tick of the variable-impedance controller (identification, the band's stiffness, the
//!   tank, IC's law), in contact: < 10 us, so three (one per SGP) fit thrice in the machine
//!   tick's 100 us budget (the software rig tick's target above) beside the plant.
//!
//! Run: `cargo bench --no-default-features --bench model`.

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::control::kalman::{ImpedanceEstimator, KalmanSettings};
use scolio_studio::control::mraic::MraicController;
use scolio_studio::control::{ControlInput, Controller};
use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::dynamics::{dynamics_terms, inverse_dynamics};
use scolio_studio::model::integrator::{PlatformState, rk4_step};
use scolio_studio::model::kinematics::{FkOptions, forward_kinematics, inverse_kinematics};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::trajectory::{PAPER_Q0, run_a};
use scolio_studio::sim::closed_loop::simulate;
use scolio_studio::sim::perturb::{Perturbation, perturb_model};
use scolio_studio::sim::plant::Plant;
use scolio_studio::sim::runs::{PaperRun, RunDReference, mraic_gains, scenario};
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

fn closed_loop(c: &mut Criterion) {
    let sc = scenario(PaperRun::B, 1);
    let model = perturb_model(
        &sc.sgp,
        &Perturbation {
            kinematic: 0.3,
            inertial: 0.3,
            seed: 1,
            form: Default::default(),
        },
    )
    .unwrap();
    let gains = mraic_gains(PaperRun::B, RunDReference::Paper);
    // Target < 5 us: one tick in contact (t = 0.6 s).
    let mut ctrl = MraicController::new(model.clone(), gains).unwrap();
    let mut plant = Plant::new(
        sc.sgp.clone(),
        sc.environment.clone(),
        sc.trajectory.sample(0.0).pose,
        1,
    );
    let mut kalman = ImpedanceEstimator::new(KalmanSettings::default());
    let desired = sc.trajectory.sample(0.6);
    plant.state.pose = desired.pose;
    plant.step(&[0.0; 6], 1e-3).unwrap();
    let start = plant.state;
    c.bench_function(
        "closed-loop MRAIC tick (controller + plant + Kalman)",
        |b| {
            b.iter(|| {
                plant.state = start;
                let fm = plant.wrench(&[0.0; 6]).unwrap();
                let input = ControlInput {
                    t: 0.6,
                    dt: 1e-3,
                    desired: &desired,
                    pose: &start.pose,
                    twist: &start.twist,
                    wrench: &fm,
                    planned_wrench: Vec6::zeros(),
                };
                let tau = ctrl.step(&input).unwrap();
                let (e, e_d) =
                    scolio_studio::control::tracking_error(&desired, &start.pose, &start.twist);
                kalman.update(&e, &e_d, &fm, 1e-3);
                black_box(plant.step(&tau, 1e-3).unwrap())
            })
        },
    );
    // Target < 20 ms: the whole of run B, as the studio re-runs it when a slider moves.
    let mut group = c.benchmark_group("run B");
    group.sample_size(20);
    group.bench_function("MRAIC, 2001 ticks", |b| {
        let mut ctrl = MraicController::new(model.clone(), gains).unwrap();
        b.iter(|| simulate(black_box(&sc), &mut ctrl))
    });
    group.finish();
}

fn patient(c: &mut Criterion) {
    let scan = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scans/synthetic_right_thoracic_35deg.ply");
    let mut group = c.benchmark_group("patient");
    group.sample_size(10);
    // Target < 300 ms.
    group.bench_function("load the 200k-triangle scan", |b| {
        b.iter(|| scolio_studio::io::mesh_io::load_mesh(black_box(&scan), None).unwrap())
    });
    let mesh = scolio_studio::io::mesh_io::load_mesh(&scan, None)
        .unwrap()
        .mesh;
    let lm = scolio_studio::io::landmarks::load_landmarks(
        &scan.with_file_name("synthetic_right_thoracic_35deg.landmarks.json"),
    )
    .unwrap();
    let settings = scolio_studio::patient::rings::RingSettings::default();
    // Target < 2 s.
    group.bench_function("four rings from the scan", |b| {
        b.iter(|| {
            scolio_studio::patient::rings::build_rings(black_box(&mesh), &lm.spine, &settings)
                .unwrap()
        })
    });
    group.finish();
}

fn rig(c: &mut Criterion) {
    use scolio_studio::rig::link::LinkStats;
    use scolio_studio::rig::protocol::{
        CHANNELS, ControllerId, MAX_DATAGRAM, Message, Payload, Telemetry, encode,
    };
    let msg = Message {
        sequence: 1,
        timestamp_us: 1000,
        payload: Payload::Telemetry(Telemetry {
            stroke_mm: [25.0; CHANNELS],
            adc_counts: [2048; CHANNELS],
            contact_n: [3.0; CHANNELS],
            duty_permille: [100; CHANNELS],
            controller: ControllerId::Mraic,
            status: 1,
            gains_applied: 0,
            gains_refused: 0,
        }),
    };
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = encode(&msg, &mut buf);
    let mut link = LinkStats::default();
    let mut seq = 0u32;
    c.bench_function("rig: decode and account one telemetry datagram", |b| {
        b.iter(|| {
            // A fresh sequence each time, so every datagram is accepted (CRC recomputed).
            seq = seq.wrapping_add(1);
            buf[8..12].copy_from_slice(&seq.to_le_bytes());
            let crc = crc32fast::hash(&buf[..n - 4]);
            buf[n - 4..n].copy_from_slice(&crc.to_le_bytes());
            link.receive(black_box(&buf[..n]), true).unwrap()
        })
    });
}

/// Version 2's cost per datagram: the sender's seal and the receiver's open of one telemetry
/// message (the largest the rig sends at 1 kHz), in one iteration.
fn rig_auth(c: &mut Criterion) {
    use scolio_studio::rig::auth::{PairingKey, Security};
    use scolio_studio::rig::link::paired_in_memory;
    use scolio_studio::rig::protocol::{MAX_DATAGRAM, Payload};
    let security = Security::Paired(PairingKey::from_bytes([0x5c; 32]));
    let mut rig = scolio_studio::rig::emulator::RigSim::new(1);
    let telemetry = Payload::Telemetry(rig.tick());
    // A host and a rig in session (in memory).
    let (mut host, _, _, mut rig_seal) = paired_in_memory(&security).unwrap();
    let sid = host.session().unwrap();
    let mut buf = [0u8; MAX_DATAGRAM];
    c.bench_function("rig link v2: seal + open one telemetry datagram", |b| {
        b.iter(|| {
            let n = rig_seal
                .seal(Some(sid), black_box(&telemetry), 1000, &mut buf)
                .unwrap();
            host.receive(black_box(&buf[..n]), true).unwrap()
        })
    });
}

fn rig_host(c: &mut Criterion) {
    use scolio_studio::rig::emulator::RigSim;
    use scolio_studio::rig::live_state::LiveState;
    use scolio_studio::rig::protocol::{MAX_DATAGRAM, Message, Payload, decode, encode};
    // Telemetry of the software rig moving SGP2, encoded as datagrams.
    let mut rig = RigSim::new(1);
    let mut out = [0u8; MAX_DATAGRAM];
    let datagrams: Vec<Vec<u8>> = (0..2000u32)
        .map(|k| {
            let t = rig.tick();
            let n = encode(
                &Message {
                    sequence: k + 1,
                    timestamp_us: rig.now_us,
                    payload: Payload::Telemetry(t),
                },
                &mut out,
            );
            out[..n].to_vec()
        })
        .collect();
    let mut state = LiveState::default();
    let mut k = 0;
    c.bench_function(
        "rig host: decode, FK of the three SGPs, pads and Kalman per telemetry",
        |b| {
            b.iter(|| {
                let msg = decode(black_box(&datagrams[k % datagrams.len()])).unwrap();
                k += 1;
                match msg.payload {
                    Payload::Telemetry(t) => state.update(msg.timestamp_us, &t),
                    _ => None,
                }
            })
        },
    );
}

fn rig_tick(c: &mut Criterion) {
    use scolio_studio::rig::emulator::RigSim;
    use scolio_studio::rig::protocol::{ControllerId, Message, Payload, SetPoint, Target};
    for (coupled, name) in [
        (
            false,
            "software rig tick: three controllers on the coupled machine and torso",
        ),
        (
            true,
            "software rig tick, coupled computed torque (set-point byte 3)",
        ),
    ] {
        let mut rig = RigSim::new(1);
        let target = |p: [f32; 6]| Target {
            pose: p,
            duration_s: 1.0,
        };
        let command = |sequence: u32| Message {
            sequence,
            timestamp_us: 0,
            payload: Payload::SetPoint(SetPoint {
                enable: true,
                probe: false,
                coupled,
                controller: ControllerId::Mraic,
                targets: [
                    target([0.0; 6]),
                    target([-0.01, -0.02, 0.01, 0.0, 0.0, 0.0]),
                    target([0.0, 0.0, 0.0, 0.0, 0.0, 0.05]),
                ],
            }),
        };
        let mut k = 0u32;
        c.bench_function(name, |b| {
            b.iter(|| {
                // A new set-point every 500 ticks keeps it moving and its watchdog quiet.
                if k.is_multiple_of(500) {
                    rig.apply(&command(k + 1)).unwrap();
                }
                k += 1;
                black_box(rig.tick())
            })
        });
    }
}

/// The p99 of arrival-to-frame latency over `messages` telemetry messages of the software rig
/// streaming at 1 kHz on loopback to a LiveSession.
fn loopback_p99(messages: u64) -> std::time::Duration {
    use scolio_studio::rig::emulator::{LinkFaults, RigSim, spawn};
    use scolio_studio::rig::host::LiveSession;
    use scolio_studio::rig::protocol::{ControllerId, Target};
    let rig_socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let host = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (rig_addr, host_addr) = (rig_socket.local_addr().unwrap(), host.local_addr().unwrap());
    let seconds = messages as f64 * 1e-3 + 0.3;
    let key = scolio_studio::rig::auth::Security::Paired(
        scolio_studio::rig::auth::PairingKey::from_bytes([0x5c; 32]),
    );
    let emulator = spawn(
        rig_socket,
        host_addr,
        key.clone(),
        RigSim::new(1),
        LinkFaults::default(),
        seconds,
    );
    let session = LiveSession::start(
        host,
        rig_addr,
        key,
        scolio_studio::rig::envelope::RigMachine::shipped(),
        || {},
    )
    .unwrap();
    session
        .wait_paired(std::time::Duration::from_secs(3))
        .unwrap();
    let sgp2 = Target {
        pose: [-0.01, -0.02, 0.01, 0.0, 0.0, 0.0],
        duration_s: 1.0,
    };
    let targets = [Target::rest(1.0), sgp2, Target::rest(1.0)];
    session.set_point(true, ControllerId::Ic, &targets).unwrap();
    let mut seen = 0u64;
    while seen < messages {
        std::thread::sleep(std::time::Duration::from_millis(20));
        seen += session.drain_frames().len() as u64;
        if session.with(|s| s.stream_stopped() && s.last_arrival.is_some()) {
            break;
        }
    }
    let run = session.finish();
    emulator.join().unwrap().unwrap();
    let mut p = run.processing_us;
    let n = p.len().min(messages as usize);
    let p = &mut p[..n];
    p.sort_by(f64::total_cmp);
    std::time::Duration::from_secs_f64(p[(n * 99) / 100] * 1e-6)
}

fn rig_loopback(c: &mut Criterion) {
    let mut group = c.benchmark_group("rig loopback at 1 kHz");
    group
        .sampling_mode(criterion::SamplingMode::Flat)
        .sample_size(10)
        .warm_up_time(std::time::Duration::from_millis(1))
        .measurement_time(std::time::Duration::from_millis(1));
    group.bench_function("p99 datagram arrival to updated frame", |b| {
        b.iter_custom(|iters| {
            // Each sample: 2000 messages (criterion's iteration count only scales the figure).
            let p99 = loopback_p99(2000);
            p99 * iters as u32
        })
    });
    group.finish();
}

/// Target < 2 us: one tick of the torso's online identification at one ring (issue: torso
/// identification), the estimate read back as the studio and the CSV do.
fn identification(c: &mut Criterion) {
    use scolio_studio::control::identify::{IdentifySettings, TorsoIdentifier};
    let mut id = TorsoIdentifier::new(IdentifySettings::default()).unwrap();
    let mut t = 0.0f64;
    c.bench_function("torso identification update (one ring)", |b| {
        b.iter(|| {
            t += 1e-3;
            let mut chi = PAPER_Q0;
            chi[0] += 1e-3 * (8.0 * t).sin();
            chi[1] += 1e-3 * (11.0 * t).sin();
            let rate = Vec6::new(
                8e-3 * (8.0 * t).cos(),
                11e-3 * (11.0 * t).cos(),
                0.0,
                0.0,
                0.0,
                0.0,
            );
            let f = Vec6::new(
                3.8 * (8.0 * t).sin(),
                3.9 * (11.0 * t).sin(),
                0.0,
                0.0,
                0.0,
                0.0,
            );
            id.update(&chi, &rate, &f, 1e-3);
            id.estimate()
        })
    });
}

/// Target < 10 us: one variable-impedance tick in contact (run D's six pads, t = 1 s).
fn variable_impedance(c: &mut Criterion) {
    use scolio_studio::control::identify::IdentifySettings;
    use scolio_studio::control::variable_impedance::{
        VariableImpedanceController, VariableImpedanceGains,
    };
    use scolio_studio::sim::runs::ic_gains;
    let sc = scenario(PaperRun::D, 1);
    let mut ctrl = VariableImpedanceController::new(
        sc.sgp.clone(),
        VariableImpedanceGains::default_for(ic_gains(PaperRun::B)),
        IdentifySettings::default(),
    )
    .unwrap();
    let desired = sc.trajectory.sample(1.0);
    let twist = Default::default();
    let mut t = 0.0f64;
    c.bench_function("variable-impedance controller tick", |b| {
        b.iter(|| {
            t += 1e-3;
            let mut pose = desired.pose;
            pose.position.x += 1e-3 * (8.0 * t).sin();
            let fm = Vec6::new(30.0 + 3.8 * (8.0 * t).sin(), 2.0, 0.0, 0.0, 0.0, 0.0);
            let input = ControlInput {
                t,
                dt: 1e-3,
                desired: &desired,
                pose: &pose,
                twist: &twist,
                wrench: &fm,
                planned_wrench: Vec6::zeros(),
            };
            black_box(ctrl.step(&input).unwrap())
        })
    });
}

criterion_group!(
    benches,
    variable_impedance,
    bench,
    closed_loop,
    patient,
    rig,
    rig_auth,
    rig_host,
    rig_tick,
    rig_loopback,
    identification
);
criterion_main!(benches);
