//! Closed-loop control of the whole machine: three decentralised controllers on the coupled
//! plant and torso (sim::machine_loop), run M and the paper's runs on the machine, the limits on
//! every actuator and pad, and `scolio simulate --machine`.

use scolio_studio::io::machine_toml::{SHIPPED_MACHINE, load_coupled_torso, load_machine};
use scolio_studio::model::coupled_torso::CoupledTorso;
use scolio_studio::model::machine::Exoskeleton;
use scolio_studio::sim::closed_loop::RunError;
use scolio_studio::sim::machine_runs::{MachineRun, MachineRunRequest, run_machine};
use scolio_studio::sim::request::ControllerKind;
use scolio_studio::sim::runs::PaperRun;
use std::path::Path;

fn shipped() -> (Exoskeleton, CoupledTorso) {
    let m = load_machine(&Path::new(env!("CARGO_MANIFEST_DIR")).join(SHIPPED_MACHINE)).unwrap();
    let ex = m.exoskeleton;
    let poses = ex.ring_poses(&ex.rest);
    let torso = load_coupled_torso(&m.torso_file.unwrap(), [poses[1], poses[2], poses[3]]).unwrap();
    (ex, torso)
}

/// Run M moves all three rings toward the straight spine at once: with either controller the
/// run ends without a limit, every ring is within 5 mm of its target at the end (the three
/// controllers each hold their own SGP against the torso and the SGPs around it), T7 (the apex)
/// has moved most, and the pads carry load. 5 mm: the impedance controllers yield to the torso
/// by design (e = F / Kd with Kd = 40000 N/m and tens of newtons on a ring).
#[test]
fn run_m_moves_the_three_vertebrae_together_within_the_limits() {
    let (ex, torso) = shipped();
    for kind in [ControllerKind::IC, ControllerKind::MRAIC] {
        let out = run_machine(
            &ex,
            Some(&torso),
            &MachineRunRequest::new(MachineRun::M, kind),
        )
        .unwrap();
        let r = &out.result;
        assert!(r.error.is_none(), "{kind:?}: {:?}", r.error);
        let last = r.samples.last().unwrap();
        let first = &r.samples[0];
        for k in 0..3 {
            let s = &last.sgp[k];
            let err = (0..3).map(|i| s.e[i] * s.e[i]).sum::<f64>().sqrt();
            assert!(err < 5e-3, "{kind:?} SGP{}: {err} m from its target", k + 1);
            let moved = (0..3)
                .map(|i| (s.chi[i] - first.sgp[k].chi[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(moved > 5e-3, "{kind:?} SGP{} moved only {moved} m", k + 1);
            for tau in s.tau {
                assert!(tau.abs() <= ex.sgps[k].actuator.max_force);
            }
        }
        let ring_moved = |k: usize| {
            let rest = ex.ring_poses(&ex.rest);
            let pose: [_; 3] = std::array::from_fn(|j| {
                scolio_studio::model::pose::Pose::from_xyz_angles(&last.sgp[j].chi)
            });
            (ex.ring_poses(&pose)[k].position - rest[k].position).norm()
        };
        assert!(ring_moved(2) > ring_moved(1) && ring_moved(2) > ring_moved(3));
        let peak = r
            .samples
            .iter()
            .flat_map(|s| s.pads.iter().flatten())
            .fold(0.0_f64, |m, f| m.max(f.abs()));
        assert!(peak > 1.0 && peak < 70.0, "{kind:?}: peak pad {peak} N");
    }
}

/// The paper's run B on the machine: SGP2 moves by run B's displacement while SGP1 and SGP3
/// are held by their controllers against SGP2's reaction. SGP2's motion reaches them through
/// the coupled plant and torso (they leave rest by more than 0.1 mm: a fixed-base plant, the
/// coupling dropped, would leave them still), and they hold: within 5 mm, the yield e = F / Kd
/// of Kd = 40000 N/m under the < 200 N that SGP2's reaction and the torso put on a ring here.
/// SGP2 follows its motion (its final error under 3 mm).
#[test]
fn run_b_on_the_machine_moves_sgp2_with_its_neighbours_held() {
    let (ex, torso) = shipped();
    let out = run_machine(
        &ex,
        Some(&torso),
        &MachineRunRequest::new(MachineRun::Paper(PaperRun::B), ControllerKind::MRAIC),
    )
    .unwrap();
    let r = &out.result;
    assert!(r.error.is_none(), "{:?}", r.error);
    let last = r.samples.last().unwrap();
    let mut worst = [0.0_f64; 3];
    for k in [0, 2] {
        let rest = ex.rest[k].to_xyz_angles();
        for s in &r.samples {
            let d = (0..3)
                .map(|i| (s.sgp[k].chi[i] - rest[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst[k] = worst[k].max(d);
        }
    }
    eprintln!(
        "SGP1 and SGP3 left their rest by up to {:.3} and {:.3} mm",
        worst[0] * 1e3,
        worst[2] * 1e3
    );
    assert!(worst[0] < 5e-3 && worst[2] < 5e-3, "{worst:?}");
    assert!(
        worst[0] > 1e-4 && worst[2] > 1e-4,
        "the coupling must reach them: {worst:?}"
    );
    let e = &last.sgp[1].e;
    assert!((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt() < 3e-3);
    let moved = last.sgp[1].chi_d[1] - r.samples[0].sgp[1].chi_d[1];
    assert!((moved + 0.020).abs() < 1e-9, "run B's -20 mm in y: {moved}");
}

/// Every commanded force passes the actuators' 90 N limit: gains that demand more (Kd at its
/// maximum on SGP2, a 30 mm correction) are clamped, counted, and the applied forces never
/// exceed 90 N. Checked once: with the clamp removed (the command applied as it is) nothing is
/// counted and the test fails.
#[test]
fn every_actuator_force_is_clamped_to_90_n_and_counted() {
    let (ex, torso) = shipped();
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::IC);
    req.correction = 1.4;
    req.settings.stop_at_contact_limit = false;
    for axis in ["x", "y", "z"] {
        req.parameters[1].push((format!("md_{axis}"), 0.1));
    }
    let out = run_machine(&ex, Some(&torso), &req).unwrap();
    let r = &out.result;
    let saturated: u64 = r.saturations.iter().flatten().sum();
    assert!(
        saturated > 0,
        "the commands must reach the limit: {:?}",
        r.saturations
    );
    for s in &r.samples {
        for k in 0..3 {
            for t in s.sgp[k].tau {
                assert!(t.abs() <= 90.0 + 1e-12, "{t} N applied at {}", s.t);
            }
        }
    }
}

/// The 70 N limit holds on every pad: a correction that presses too hard stops the run at the
/// first tick a pad exceeds it, with the force, the limit and the time, and the samples up to
/// there are kept. With the stop off the ticks over it are counted instead.
#[test]
fn a_pad_over_70_n_stops_the_run_with_its_time() {
    let (ex, mut torso) = shipped();
    for l in &mut torso.levels {
        for p in &mut l.pads {
            p.stiffness *= 6.0; // a stiff torso: the same correction now needs far more force
        }
    }
    let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::IC);
    req.correction = 1.5;
    let out = run_machine(&ex, Some(&torso), &req).unwrap();
    let r = &out.result;
    match &r.error {
        Some((None, RunError::ContactLimit { t, force, limit })) => {
            assert_eq!(*limit, 70.0);
            assert!(*force > 70.0);
            assert!((r.samples.last().unwrap().t - t).abs() < 1e-12);
            assert_eq!(r.contact_limit_first_s, Some(*t));
        }
        other => panic!("expected the pad limit, got {other:?}"),
    }
    req.settings.stop_at_contact_limit = false;
    let out = run_machine(&ex, Some(&torso), &req).unwrap();
    assert!(out.result.contact_limit_ticks > 0);
}

#[test]
fn simulate_machine_command_writes_the_sgpk_table_and_summary() {
    let dir = std::env::temp_dir().join(format!("scolio-machine-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["simulate", "--run", "M", "--controller", "ic", "--machine"])
        .arg(root.join(SHIPPED_MACHINE))
        .arg("--out")
        .arg(dir.join("m.csv"))
        .arg("--summary")
        .arg(dir.join("m.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.join("m.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header,
        scolio_studio::tables::machine_closed_loop_columns(false)
    );
    assert!(header.contains(&"sgp3_tau6") && header.contains(&"sgp2_pad1"));
    assert_eq!(header.len(), 295, "docs/cli.md: 1 + 3 x (92 + 6) columns");
    assert_eq!(csv.lines().count(), 1 + 3001);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("m.json")).unwrap()).unwrap();
    assert!(json["sgp"][1]["peak_actuator_force_n"].as_f64().unwrap() > 0.0);
    assert!(json["error"].is_null());
    // Run M without --machine is refused with a message naming the flag.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["simulate", "--run", "M", "--controller", "ic", "--out"])
        .arg(dir.join("x.csv"))
        .arg("--summary")
        .arg(dir.join("x.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--machine"));
    // The machine's inverse dynamics on the shipped fast motion.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["inverse-dynamics", "--machine"])
        .arg(root.join(SHIPPED_MACHINE))
        .arg("--trajectory")
        .arg(root.join("assets/trajectories/machine_sines.toml"))
        .arg("--out")
        .arg(dir.join("id.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.join("id.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 3 * 30);
    assert_eq!(header[1], "sgp1_px");
    assert_eq!(*header.last().unwrap(), "sgp3_fmz");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The coupled computed torque (`ic-coupled`) feeds the machine model's base motion and the
/// reaction of the SGPs above forward. On run M its SGP1, which carries SGP2, SGP3, two rings
/// and their torso loads, yields far less to them: over seeds 1-8 the median of its rms position
/// error against the decentralised IC's is below 0.5, and no seed is worse. On the spine chain's
/// calibrated torso (issue 28) the 8 ratios are 0.17-0.42 but for seed 5 (0.86), whose perturbed
/// model rings the softer torso (its peak pad 53 N against 24): the median bound sits above the
/// others' 0.29 and the worst below 1. (On the three-segment torso before it every seed was
/// below 0.75; over 100 seeds there, scripts/coupling-study: median 3.75 -> 1.23 mm.) The
/// mechanism is the coupling alone: the same controllers, seeds and models with `coupled` off
/// give the decentralised numbers this compares against.
#[test]
fn the_coupled_computed_torque_removes_sgp1_s_yield_to_the_load_above() {
    let (ex, torso) = shipped();
    let rms = |out: &scolio_studio::sim::machine_runs::MachineRunOutcome, k: usize| {
        let s = &out.result.samples;
        (s.iter()
            .map(|x| (0..3).map(|i| x.sgp[k].e[i].powi(2)).sum::<f64>())
            .sum::<f64>()
            / s.len() as f64)
            .sqrt()
    };
    let mut ratios = Vec::new();
    for seed in 1..=8 {
        let mut req = MachineRunRequest::new(MachineRun::M, ControllerKind::IC);
        req.settings.seed = seed;
        let alone = run_machine(&ex, Some(&torso), &req).unwrap();
        req.settings.design = scolio_studio::sim::machine_runs::MachineDesign::PerSgpCoupled;
        let coupled = run_machine(&ex, Some(&torso), &req).unwrap();
        assert!(
            alone.result.error.is_none() && coupled.result.error.is_none(),
            "seed {seed}: {:?} {:?}",
            alone.result.error,
            coupled.result.error
        );
        assert!(coupled.controller.ends_with("-coupled"));
        let (a, c) = (rms(&alone, 0), rms(&coupled, 0));
        assert!(
            c < a,
            "seed {seed}: SGP1 rms {c} m coupled vs {a} m decentralised"
        );
        ratios.push(c / a);
    }
    ratios.sort_by(f64::total_cmp);
    let median = 0.5 * (ratios[3] + ratios[4]);
    eprintln!("SGP1 rms coupled / decentralised over seeds 1-8: {ratios:.2?}");
    assert!(median < 0.5, "{ratios:?}");
}

/// A run whose samples go to an observer (`Samples::Observe`: a plan's check and a sweep take
/// their metrics as the run goes and keep nothing) sees every tick the kept run keeps, equal,
/// in order, and ends the same way; its result holds no samples.
#[test]
fn an_observed_machine_run_sees_every_sample_a_kept_run_keeps() {
    use scolio_studio::sim::machine_loop::{
        MachineRunSample, Samples, simulate_machine, simulate_machine_to,
    };
    use scolio_studio::sim::machine_runs::prepare_machine;
    let (ex, torso) = shipped();
    let req = MachineRunRequest::new(MachineRun::M, ControllerKind::MRAIC);
    let (mut scenario, mut controllers) = prepare_machine(&ex, Some(&torso), &req).unwrap();
    scenario.duration = 1.0;
    let kept = simulate_machine(&scenario, &mut controllers);
    let mut seen: Vec<MachineRunSample> = Vec::new();
    let mut observe = |s: &MachineRunSample| seen.push(*s);
    let observed = simulate_machine_to(&scenario, &mut controllers, Samples::Observe(&mut observe));
    assert!(kept.samples.len() > 900, "{}", kept.samples.len());
    assert!(observed.samples.is_empty());
    assert_eq!(seen, kept.samples);
    assert_eq!(observed.saturations, kept.saturations);
    assert_eq!(observed.error.is_some(), kept.error.is_some());
}
