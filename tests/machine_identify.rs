//! The torso identified online at each ring of the machine (issue: torso identification, the
//! three-SGP version): the coupled torso's impedance at a ring (the truth) against two
//! independent computations, and the estimate against it over many seeds with the paper's
//! noise, under a stiffness step and under breathing; `scolio simulate --machine --identify`.

use scolio_studio::control::identify::IdentifySettings;
use scolio_studio::io::machine_toml::shipped_machine;
use scolio_studio::model::coupled_torso::{CoupledTorso, TorsoState};
use scolio_studio::model::machine::{Exoskeleton, MachineTrajectory, RingMotion};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::torso::{Breathing, StiffnessStep, TorsoVariation};
use scolio_studio::model::trajectory::{Segment, SegmentKind, Trajectory};
use scolio_studio::sim::closed_loop::Probe;
use scolio_studio::sim::machine_loop::{MachineRunResult, MachineScenario, machine_default_probe};
use scolio_studio::sim::machine_runs::{
    LevelMove, MachineRun, MachineRunRequest, prepare_machine_on, targets_of_level_moves,
};
use scolio_studio::sim::request::ControllerKind;

/// The pads' own stiffness and damping at ring k at rest, per axis of {H} (at O_Bk): the
/// diagonals of sum k w w^T and sum c w w^T, w = [n; r x n], summed here pad by pad.
fn pads_alone(torso: &CoupledTorso, k: usize) -> (Vec6, Vec6) {
    let rest = &torso.ring_rest[k];
    let (mut kk, mut cc) = (Vec6::zeros(), Vec6::zeros());
    for pad in &torso.levels[k].pads {
        let n = rest.rotation * pad.direction;
        let m = (rest.rotation * pad.point).cross(&n);
        let w = Vec6::new(n.x, n.y, n.z, m.x, m.y, m.z);
        kk += w.component_mul(&w) * pad.stiffness;
        cc += w.component_mul(&w) * pad.damping;
    }
    (kk, cc)
}

fn still(p: &Pose) -> RingMotion {
    RingMotion {
        pose: *p,
        twist: Default::default(),
        accel: Default::default(),
    }
}

/// The levels simulated (RK4, 0.1 ms) with ring k moved 1 mm along axis j (of {H}) at `hz`,
/// the other rings still: its force on that axis fitted as F = a x + b v + d by least squares
/// from `from_s` to `to_s`; [a, b, d].
fn driven_fit(
    torso: &CoupledTorso,
    k: usize,
    j: usize,
    hz: f64,
    from_s: f64,
    to_s: f64,
) -> nalgebra::Vector3<f64> {
    let rest = torso.ring_rest;
    let (w, amp, h) = (std::f64::consts::TAU * hz, 1e-3, 1e-4);
    let ring_at = |t: f64| {
        let mut m = [still(&rest[0]), still(&rest[1]), still(&rest[2])];
        m[k].pose.position[j] += amp * (w * t).sin();
        m[k].twist.linear[j] = amp * w * (w * t).cos();
        m
    };
    let deriv = |t: f64, s: &TorsoState| TorsoState {
        u: s.u_dot,
        u_dot: torso.forces(&ring_at(t), s).u_dd,
    };
    let add = |s: &TorsoState, d: &TorsoState, c: f64| TorsoState {
        u: std::array::from_fn(|i| s.u[i] + d.u[i] * c),
        u_dot: std::array::from_fn(|i| s.u_dot[i] + d.u_dot[i] * c),
    };
    let mut s = TorsoState::default();
    let mut normal = nalgebra::Matrix3::<f64>::zeros();
    let mut rhs = nalgebra::Vector3::<f64>::zeros();
    for i in 0..(to_s / h) as usize {
        let t = i as f64 * h;
        if t >= from_s {
            let m = ring_at(t);
            let f = torso.forces(&m, &s).on_torso[k][j];
            let phi = nalgebra::Vector3::new(
                m[k].pose.position[j] - rest[k].position[j],
                m[k].twist.linear[j],
                1.0,
            );
            normal += phi * phi.transpose();
            rhs += phi * f;
        }
        let k1 = deriv(t, &s);
        let k2 = deriv(t + h / 2.0, &add(&s, &k1, h / 2.0));
        let k3 = deriv(t + h / 2.0, &add(&s, &k2, h / 2.0));
        let k4 = deriv(t + h, &add(&s, &k3, h));
        s = add(&s, &k1, h / 6.0);
        s = add(&s, &k2, h / 3.0);
        s = add(&s, &k3, h / 3.0);
        s = add(&s, &k4, h / 6.0);
    }
    normal.lu().solve(&rhs).unwrap()
}

/// The torso's impedance at a ring, against (a) the pads alone when the spine is made rigid,
/// (b) the static equilibrium of the levels with the ring displaced (a second solve, by
/// `equilibrium`), and (c) a simulation of the levels with the ring moved at 1 Hz, whose force
/// is fitted on its displacement and rate (the damping the identification sees). The spine's
/// compliance matters: the ring's x stiffness is well below its pads' (asserted), so a truth
/// that left the spine out would be wrong.
#[test]
fn the_torso_impedance_at_a_ring_is_its_pads_in_series_with_the_spine() {
    let (_, torso) = shipped_machine();
    let rest = torso.ring_rest;
    // (a) A rigid spine: the pads alone.
    let mut rigid = torso.clone();
    // Stiffer by 1e8, its damping as it was (the spine's damping is beta times its stiffness).
    rigid.spine_scale = 1e8;
    rigid.spine_damping_s /= 1e8;
    for k in 0..3 {
        let (kk, cc) = rigid.ring_impedance(k, &rest).unwrap();
        let (kp, cp) = pads_alone(&torso, k);
        for j in [0, 1, 5] {
            assert!(
                (kk[(j, j)] - kp[j]).abs() < 1e-3 * kp[j],
                "ring {k} axis {j}: {} vs the pads' {}",
                kk[(j, j)],
                kp[j]
            );
            assert!(
                (cc[(j, j)] - cp[j]).abs() < 1e-3 * cp[j],
                "ring {k} axis {j}: damping {} vs {}",
                cc[(j, j)],
                cp[j]
            );
        }
        let (soft, _) = torso.ring_impedance(k, &rest).unwrap();
        assert!(
            soft[(0, 0)] < 0.97 * kp[0],
            "ring {k}: {} vs {}",
            soft[(0, 0)],
            kp[0]
        );
    }
    // (b) The static equilibrium with ring T7 displaced 0.1 mm along x, then y, in {H}.
    let (kk, cc) = torso.ring_impedance(1, &rest).unwrap();
    let wrench_at = |shift: Vec3| {
        let mut rings = rest;
        rings[1].position += shift;
        let eq = torso.equilibrium(&rings).unwrap();
        let motion = [still(&rings[0]), still(&rings[1]), still(&rings[2])];
        torso.forces(&motion, &eq).on_torso[1]
    };
    for j in 0..2 {
        let mut e = Vec3::zeros();
        e[j] = 1e-4;
        let column = (wrench_at(e) - wrench_at(-e)) / 2e-4;
        let expected = kk.column(j).into_owned();
        assert!(
            (column - expected).norm() < 5e-3 * expected.norm(),
            "axis {j}: {column} vs {expected}"
        );
    }
    // (c) The levels simulated (RK4, 0.1 ms) with ring T7 moved 1 mm along x at 1 Hz; after
    // 1 s, F_x = a x + b v + d fitted by least squares over 2 s.
    let fit = driven_fit(&torso, 1, 0, 1.0, 1.0, 3.0);
    assert!(
        (fit[0] - kk[(0, 0)]).abs() < 0.02 * kk[(0, 0)],
        "stiffness: simulated {} vs {}",
        fit[0],
        kk[(0, 0)]
    );
    assert!(
        (fit[1] - cc[(0, 0)]).abs() < 0.05 * cc[(0, 0)],
        "damping: simulated {} vs {}",
        fit[1],
        cc[(0, 0)]
    );
}

/// The torso's impedance at a ring at a frequency (`ring_dynamic_impedance`, the transfer with
/// the levels' inertia) is what a sinusoid of that frequency reads: the levels simulated (RK4,
/// 0.1 ms) with ring T4 moved 1 mm on x, then y, at 1.9 and 4.9 Hz, its force fitted on its
/// displacement and rate over four periods after 4 s; and at 0.01 Hz it is `ring_impedance`'s
/// static one. The levels' mass is what it adds: at 4.9 Hz T4's y reads well under its static
/// stiffness (asserted), and a torso whose levels weigh a thousandth as much reads the static one.
#[test]
fn the_ring_dynamic_impedance_is_what_a_sinusoid_reads() {
    let (_, torso) = shipped_machine();
    let rest = torso.ring_rest;
    let k = 2;
    let (ks, cs) = torso.ring_impedance(k, &rest).unwrap();
    let (k0, c0) = torso.ring_dynamic_impedance(k, &rest, 0.01).unwrap();
    assert!((k0 - ks).amax() < 1e-3 * ks.amax(), "{k0} vs {ks}");
    assert!((c0 - cs).amax() < 1e-3 * cs.amax(), "{c0} vs {cs}");
    for j in 0..2 {
        for hz in [1.9, 4.9] {
            let (kd, cd) = torso.ring_dynamic_impedance(k, &rest, hz).unwrap();
            let fit = driven_fit(&torso, k, j, hz, 4.0, 4.0 + 4.0 / hz);
            assert!(
                (fit[0] - kd[(j, j)]).abs() < 5e-3 * ks[(j, j)],
                "axis {j} at {hz} Hz: simulated {} vs {}",
                fit[0],
                kd[(j, j)]
            );
            assert!(
                (fit[1] - cd[(j, j)]).abs() < 2e-2 * cs[(j, j)],
                "axis {j} at {hz} Hz: damping simulated {} vs {}",
                fit[1],
                cd[(j, j)]
            );
        }
    }
    let (kd, _) = torso.ring_dynamic_impedance(k, &rest, 4.9).unwrap();
    assert!(
        kd[(1, 1)] < 0.7 * ks[(1, 1)],
        "{} vs {}",
        kd[(1, 1)],
        ks[(1, 1)]
    );
    let mut light = torso.clone();
    for level in &mut light.levels {
        level.mass *= 1e-3;
        level.inertia *= 1e-3;
    }
    let (kl, _) = light.ring_dynamic_impedance(k, &rest, 4.9).unwrap();
    let (kls, _) = light.ring_impedance(k, &rest).unwrap();
    assert!(
        (kl[(1, 1)] - kls[(1, 1)]).abs() < 1e-2 * kls[(1, 1)],
        "{} vs {}",
        kl[(1, 1)],
        kls[(1, 1)]
    );
}

/// The identification's machine run: 30 % of run M's correction (a quintic over 2 s), then
/// held for `hold` s, on the shipped patient's coupled torso with `variation`, IC on every SGP
/// with the paper's run-B gains and 30 % model error, the paper's noise of `seed`, the rings'
/// probe or none.
fn machine_scenario(
    seed: u64,
    variation: TorsoVariation,
    hold: f64,
    identify: IdentifySettings,
    probe: Option<[Probe; 3]>,
) -> (Exoskeleton, MachineScenario, MachineRunResult) {
    let (ex, mut torso) = shipped_machine();
    torso.variation = variation;
    let moves = std::array::from_fn(|k| LevelMove {
        shift: Vec3::new(0.0, -0.3 * torso.levels[k].centre.y, 0.0),
        turn_rad: 0.0,
    });
    let targets = targets_of_level_moves(&ex, &torso, &moves);
    let trajectory = MachineTrajectory {
        sgp: std::array::from_fn(|k| {
            Some(
                Trajectory::new(
                    ex.rest[k].to_xyz_angles(),
                    vec![
                        Segment {
                            kind: SegmentKind::Quintic {
                                to: targets[k].to_xyz_angles(),
                            },
                            duration: 2.0,
                        },
                        Segment {
                            kind: SegmentKind::Hold,
                            duration: hold,
                        },
                    ],
                )
                .unwrap(),
            )
        }),
    };
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::IC);
    req.settings.seed = seed;
    req.settings.identify = Some(identify);
    req.probe = probe;
    let (sc, mut controllers) =
        prepare_machine_on(&ex, Some(&torso), &req, "identify".into(), trajectory).unwrap();
    let r = scolio_studio::sim::machine_loop::simulate_machine(&sc, &mut controllers);
    assert!(r.error.is_none(), "seed {seed}: {:?}", r.error);
    (ex, sc, r)
}

/// The worst relative error of each ring's x and y stiffness estimate from `from_s` on, and the
/// mean, against the torso's impedance at that ring (every 50 ms, the torso's time), at the
/// rings' operating point: their true poses, each ring's position the mean over the last 1.2 s
/// (the probe's slowest period, 1.1 s; its motion about the mean averages out). At the instant's poses
/// the truth is the tangent stiffness of the instant, which jumps where a pad leaves the skin
/// at the probe's extreme (T7's y from 3736 to 3276 N/m for the one sample at 5.65 s on seed 1,
/// the pads +50 %), while the fit is of the motion about the operating point.
fn errors(ex: &Exoskeleton, sc: &MachineScenario, r: &MachineRunResult, from_s: f64) -> (f64, f64) {
    let torso = sc.torso.as_ref().unwrap();
    let rings_at = |s: &scolio_studio::sim::machine_loop::MachineRunSample| {
        ex.ring_poses(&s.sgp.map(|x| Pose::from_xyz_angles(&x.chi)))
    };
    let window = (1.2 / sc.dt).round() as usize;
    let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0);
    for (i, (s, e)) in r.samples.iter().zip(&r.identified).enumerate() {
        if s.t < from_s || i % 50 != 0 {
            continue;
        }
        let mut rings = rings_at(s);
        let from = i.saturating_sub(window);
        let mut mean = [Vec3::zeros(); 4];
        for past in &r.samples[from..=i] {
            for (m, p) in mean.iter_mut().zip(rings_at(past)) {
                *m += p.position / (i - from + 1) as f64;
            }
        }
        for (p, m) in rings.iter_mut().zip(mean) {
            p.position = m;
        }
        let mut at = torso.clone();
        at.time = s.t;
        for (k, ek) in e.iter().enumerate() {
            let (kk, _) = at
                .ring_impedance(k, &[rings[1], rings[2], rings[3]])
                .unwrap();
            for j in 0..2 {
                let rel = (ek.stiffness[j] - kk[(j, j)]) / kk[(j, j)];

                worst = worst.max(rel.abs());
                sum += rel;
                n += 1;
            }
        }
    }
    (worst, sum / n as f64)
}

const SEEDS: std::ops::RangeInclusive<u64> = 1..=20;

fn tensing() -> TorsoVariation {
    TorsoVariation {
        step: Some(StiffnessStep {
            at_s: 3.0,
            fraction: 0.5,
            rise_s: 0.2,
        }),
        ..Default::default()
    }
}

/// The claim on the machine: every ring's stiffness on x and y (the pads' plane) within
/// 10 % of the torso's impedance at that ring within 2 s of contact (the pads touch from t = 0),
/// on every seed, while the rings make 30 % of run M's correction. Two mechanisms, each
/// asserted: the rings' probe (without it the bound fails on every seed), and the levels'
/// inertia taken off each fit (`LevelInertia`, `level_inertia: false`: each ring's force then
/// reads its level's mass at the probe's frequency, and the bound fails on every seed, 12.7 to
/// 15.2 % on the calibrated torso). Checked once, by hand: fitting each ring on its own motion
/// alone (a `TorsoIdentifier` per ring in place of the `RingsIdentifier`) fails it on every seed
/// tried (worst 60 to 78 %, mean +19 %), and so does the probe with its nine sinusoids in phase
/// at the start (13 to 17 % at 2 s on 2 of 8).
#[test]
fn every_rings_stiffness_is_identified_within_10_percent_within_2_s_of_contact() {
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (ex, sc, r) = machine_scenario(
            seed,
            TorsoVariation::default(),
            3.0,
            IdentifySettings::rings(),
            Some(machine_default_probe()),
        );
        let (w, _) = errors(&ex, &sc, &r, 2.0);
        assert!(w < 0.10, "seed {seed}: {:.1} % off", 100.0 * w);
        worst = worst.max(w);
    }
    eprintln!(
        "machine, constant torso, from 2 s: worst {:.1} % over {} seeds",
        100.0 * worst,
        SEEDS.count()
    );
    for seed in 1..=3 {
        let (ex, sc, r) = machine_scenario(
            seed,
            TorsoVariation::default(),
            3.0,
            IdentifySettings::rings(),
            None,
        );
        let (w, _) = errors(&ex, &sc, &r, 2.0);
        assert!(
            w > 0.10,
            "seed {seed}: without the probe {:.1} %",
            100.0 * w
        );
        let (ex, sc, r) = machine_scenario(
            seed,
            TorsoVariation::default(),
            3.0,
            IdentifySettings {
                level_inertia: false,
                ..IdentifySettings::rings()
            },
            Some(machine_default_probe()),
        );
        let (w, _) = errors(&ex, &sc, &r, 2.0);
        assert!(
            w > 0.10,
            "seed {seed}: without the levels' inertia {:.1} %",
            100.0 * w
        );
    }
}

/// The patient tenses (every pad +50 % within 0.2 s at 3 s): every ring's estimate is within
/// 10 % of its new impedance 2 s after the step, on every seed. The mechanism is the
/// forgetting: with a memory of 1000 s the bound fails (asserted over the same seeds).
#[test]
fn a_stiffness_step_is_followed_at_every_ring_within_2_s() {
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (ex, sc, r) = machine_scenario(
            seed,
            tensing(),
            4.0,
            IdentifySettings::rings(),
            Some(machine_default_probe()),
        );
        let (w, _) = errors(&ex, &sc, &r, 5.0);
        assert!(
            w < 0.10,
            "seed {seed}: {:.1} % off after the step",
            100.0 * w
        );
        worst = worst.max(w);
    }
    eprintln!(
        "machine, after the step, from 2 s on: worst {:.1} %",
        100.0 * worst
    );
    let frozen = IdentifySettings {
        memory_s: 1000.0,
        ..IdentifySettings::rings()
    };
    // Without it the claim fails: over the same seeds the worst passes 10 % (10.7 %, seed 9;
    // the chain in series with the pads makes the rings' step smaller than the pads', about
    // +17 % at T4's y, so an estimate that mixes the two torsos is near the bound).
    let frozen_worst = SEEDS
        .map(|seed| {
            let (ex, sc, r) =
                machine_scenario(seed, tensing(), 4.0, frozen, Some(machine_default_probe()));
            errors(&ex, &sc, &r, 5.0).0
        })
        .fold(0.0f64, f64::max);
    assert!(
        frozen_worst > 0.10,
        "without forgetting: worst {:.1} %",
        100.0 * frozen_worst
    );
}

/// Breathing (the tissue under every pad 3 mm along {H}'s x at 0.25 Hz) biases no ring's
/// stiffness by more than 10 % (mean over the run from 2 s), on every seed. The mechanism is
/// the high-pass: with its corner at 0.001 Hz the worst passes 10 % (asserted over the same
/// seeds).
#[test]
fn breathing_does_not_bias_any_rings_stiffness_by_more_than_10_percent() {
    let breathing = TorsoVariation {
        breathing: Some(Breathing {
            amplitude_m: 3e-3,
            frequency_hz: 0.25,
            direction: Vec3::x(),
        }),
        ..Default::default()
    };
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (ex, sc, r) = machine_scenario(
            seed,
            breathing,
            6.0,
            IdentifySettings::rings(),
            Some(machine_default_probe()),
        );
        let (_, bias) = errors(&ex, &sc, &r, 2.0);
        assert!(bias.abs() < 0.10, "seed {seed}: bias {:.1} %", 100.0 * bias);
        worst = worst.max(bias.abs());
    }
    eprintln!("machine, breathing: worst mean bias {:.1} %", 100.0 * worst);
    let no_highpass = IdentifySettings {
        highpass_hz: 1e-3,
        ..IdentifySettings::rings()
    };
    // Without it the claim fails: over the same seeds the worst passes 10 % (11.7 %, seed 18).
    let unfiltered_worst = SEEDS
        .map(|seed| {
            let (ex, sc, r) = machine_scenario(
                seed,
                breathing,
                6.0,
                no_highpass,
                Some(machine_default_probe()),
            );
            errors(&ex, &sc, &r, 2.0).0
        })
        .fold(0.0f64, f64::max);
    assert!(
        unfiltered_worst > 0.10,
        "without the high-pass: worst {:.1} %",
        100.0 * unfiltered_worst
    );
}

/// The software rig pressing on the shipped patient's torso that tenses at 3 s (+50 % within
/// 0.2 s), held at rest by IC with the probing motion switched on by the set-point's probe
/// byte; the host identifies each ring's torso from the telemetry alone (strokes through the
/// 12-bit ADC and forward kinematics, pads through the FSR curve). Returns the worst relative
/// error on x and y over the rings in [2 s, 3 s) (2 s after the probe starts) and from 5.5 s
/// (2.5 s after the step) to 8 s, against the rig's own torso at its true ring poses.
fn rig_identification(seed: u64, probe: bool) -> (f64, f64) {
    use scolio_studio::rig::emulator::RigSim;
    use scolio_studio::rig::envelope::RigMachine;
    use scolio_studio::rig::live_state::LiveState;
    use scolio_studio::rig::protocol::{ControllerId, Message, Payload, SetPoint, Target};
    let mut machine = RigMachine::shipped();
    let mut torso = machine.torso.clone();
    torso.variation = tensing();
    machine.set_torso(torso.clone()).unwrap();
    let ex = machine.exoskeleton.clone();
    let mut rig = RigSim::with_machine(seed, machine);
    let mut host = LiveState::new(RigMachine::shipped());
    let rest = Target {
        pose: [0.0; 6],
        duration_s: 1.0,
    };
    let sp = SetPoint {
        enable: true,
        controller: ControllerId::Ic,
        targets: [rest; 3],
        probe,
        coupled: false,
    };
    let message = |sequence, payload| Message {
        sequence,
        timestamp_us: 0,
        payload,
    };
    rig.apply(&message(1, Payload::SetPoint(sp))).unwrap();
    host.set_targets(&sp.targets);
    host.set_probe(probe);
    let (mut before, mut after) = (0.0f64, 0.0f64);
    for tick in 0..8000u32 {
        if tick % 20 == 0 {
            rig.apply(&message(2 + tick, Payload::Heartbeat)).unwrap();
        }
        let telemetry = rig.tick();
        let frame = host.update(rig.now_us, &telemetry).unwrap();
        assert_eq!(frame.probe, probe);
        let t = frame.t;
        let window = (2.0..3.0).contains(&t) || t >= 5.5;
        if !window || tick % 50 != 0 {
            continue;
        }
        let rings = ex.ring_poses(&rig.truth);
        let mut at = torso.clone();
        at.time = rig.now_us as f64 * 1e-6;
        for k in 0..3 {
            let (kk, _) = at
                .ring_impedance(k, &[rings[1], rings[2], rings[3]])
                .unwrap();
            for j in 0..2 {
                let rel = ((frame.identified[k].stiffness[j] - kk[(j, j)]) / kk[(j, j)]).abs();
                if t < 3.0 {
                    before = before.max(rel);
                } else {
                    after = after.max(rel);
                }
            }
        }
    }
    (before, after)
}

/// The identification on the software rig's telemetry (issue: "in the software rig and on live
/// telemetry"): within 10 % 2 s after the probe starts (1.6 %) and 2.5 s after the patient
/// tenses (1.8 %; on the calibrated torso, each ring's fit corrected for its level's inertia).
/// The software rig is deterministic without injected sensor faults (its sensors are quantised,
/// not noisy), so one run says it. The mechanism is the probe the set-point's byte switches on:
/// without it the bound fails (asserted).
#[test]
fn the_host_identifies_the_rigs_torso_from_telemetry() {
    let (before, after) = rig_identification(1, true);
    eprintln!(
        "rig: {:.1} % before the step, {:.1} % after",
        100.0 * before,
        100.0 * after
    );
    assert!(before < 0.10 && after < 0.10, "{before} {after}");
    let (before, after) = rig_identification(1, false);
    assert!(
        before.max(after) > 0.10,
        "without the probe: {before} {after}"
    );
}

/// The shipped tensing and breathing torsos are the shipped patient's torso with a
/// `[variation]`: the same levels, pads and spine (the files repeat them; this keeps them
/// from drifting apart), and the variation each says.
#[test]
fn the_shipped_varying_torsos_are_the_shipped_torso_with_a_variation() {
    use scolio_studio::io::machine_toml::load_coupled_torso;
    let (ex, base) = shipped_machine();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/exoskeleton");
    let rest = ex.moving_ring_rest();
    let tensing_file = load_coupled_torso(&root.join("patient_torso_tensing.toml"), rest).unwrap();
    let breathing_file =
        load_coupled_torso(&root.join("patient_torso_breathing.toml"), rest).unwrap();
    for (file, variation) in [
        (&tensing_file, tensing()),
        (
            &breathing_file,
            TorsoVariation {
                breathing: Some(Breathing {
                    amplitude_m: 3e-3,
                    frequency_hz: 0.25,
                    direction: Vec3::x(),
                }),
                ..Default::default()
            },
        ),
    ] {
        let mut expected = base.clone();
        expected.variation = variation;
        assert_eq!(*file, expected);
    }
    // Written and read back, the variation survives.
    let text = scolio_studio::io::machine_toml::torso_toml(&tensing_file);
    let back = scolio_studio::io::machine_toml::parse_coupled_torso(
        &text,
        std::path::Path::new("back.toml"),
        rest,
    )
    .unwrap();
    assert_eq!(back.variation, tensing_file.variation);
}

/// `scolio simulate --machine --identify --probe --torso-file`: the sgpk_ estimate columns and
/// each SGP summary's `torso_identified` beside the torso's impedance at its ring (within 10 %
/// on x and y), at 30 % of run M's correction, as the identification's runs above. (At the
/// whole correction some of T7's pads are off the skin at the rings' operating point and touch
/// it at the probe's extremes: the fit reads the secant of the two contact states, 1.5 to 12 %
/// above the tangent stiffness there, T7's y 2698 against 2411 N/m; docs/results.md.)
#[test]
fn simulate_machine_identify_writes_each_rings_estimate_and_truth() {
    let dir = std::env::temp_dir().join(format!("scolio-machine-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["simulate", "--run", "M", "--controller", "ic", "--machine"])
        .arg(root.join("assets/exoskeleton/machine.toml"))
        .arg("--torso-file")
        .arg(root.join("assets/exoskeleton/patient_torso_breathing.toml"))
        .args([
            "--identify",
            "--probe",
            "--correction",
            "0.3",
            "--out",
            "m.csv",
            "--summary",
            "m.json",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("m.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header,
        scolio_studio::tables::machine_closed_loop_columns(true)
    );
    for c in ["sgp1_ke_hat_x", "sgp2_ce_hat_y", "sgp3_excitation_gamma"] {
        assert!(header.contains(&c), "{c}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("m.json")).unwrap()).unwrap();
    for sgp in 0..3 {
        let t = &json["sgp"][sgp]["torso_identified"];
        for j in 0..2 {
            let (k, truth) = (
                t["stiffness"][j].as_f64().unwrap(),
                t["stiffness_truth"][j].as_f64().unwrap(),
            );
            assert!(
                (k - truth).abs() < 0.1 * truth,
                "{sgp} axis {j}: {k} vs {truth}"
            );
        }
    }
}
