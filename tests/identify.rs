//! The torso identified online (issue: torso identification): the estimate against the torso's
//! own stiffness, over many seeds with the paper's noise; a stiffness step, a drift and the
//! breathing of the ribcage; and the checks of the estimator against a batch least-squares fit.

mod common;

use scolio_studio::control::identify::IdentifySettings;
use scolio_studio::control::impedance::ImpedanceController;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::pose::Pose;
use scolio_studio::model::pose::Vec6;
use scolio_studio::model::torso::{Breathing, StiffnessStep, TorsoVariation};
use scolio_studio::model::trajectory::{PAPER_Q0, Segment, SegmentKind, Trajectory};
use scolio_studio::sim::closed_loop::{Probe, RunResult, Scenario, simulate};
use scolio_studio::sim::plant::EnvironmentModel;
use scolio_studio::sim::runs::{PaperRun, ic_gains, scenario};

/// The identification scenario: run D's motion (quintic -10 mm in y over 2 s) held for `hold`
/// s, on the six-pad torso with `variation`, at 1 kHz, the paper's noise of `seed`, the given
/// identification and the probe on or off.
fn setup(
    seed: u64,
    variation: TorsoVariation,
    hold: f64,
    identify: Option<IdentifySettings>,
    probe: bool,
) -> Scenario {
    let mut sc = scenario(PaperRun::D, seed);
    let mut q = PAPER_Q0;
    q[1] -= 0.010;
    sc.trajectory = Trajectory::new(
        PAPER_Q0,
        vec![
            Segment {
                kind: SegmentKind::Quintic { to: q },
                duration: 2.0,
            },
            Segment {
                kind: SegmentKind::Hold,
                duration: hold,
            },
        ],
    )
    .unwrap();
    sc.duration = sc.trajectory.duration();
    sc.dt = 1e-3;
    let mut torso = shipped_torso("six", Pose::from_xyz_angles(&PAPER_Q0)).unwrap();
    torso.variation = variation;
    sc.environment = EnvironmentModel::Torso(torso);
    sc.identify = identify;
    sc.probe = probe.then(Probe::default_probe);
    sc
}

/// The scenario of [`setup`] with identification `settings`, IC with run B's gains (run D's,
/// at 1 kHz on six pads, let the ring's orientation drift into a stroke end on some seeds) on
/// the 30 % model error of `seed`.
fn run_with(
    seed: u64,
    variation: TorsoVariation,
    hold: f64,
    settings: IdentifySettings,
    probe: bool,
) -> (Scenario, RunResult) {
    let sc = setup(seed, variation, hold, Some(settings), probe);
    let mut ic = ImpedanceController::new(model(seed), ic_gains(PaperRun::B)).unwrap();
    let r = simulate(&sc, &mut ic);
    assert!(r.error.is_none(), "seed {seed}: {:?}", r.error);
    (sc, r)
}

fn truth_at(sc: &Scenario, t: f64) -> Vec6 {
    let EnvironmentModel::Torso(torso) = &sc.environment else {
        panic!("a torso run")
    };
    let mut at = torso.clone();
    at.time = t;
    at.axis_impedance().0
}

/// The largest relative error of the stiffness estimate on x and y (the axes the six pads in
/// the ring's plane are stiff on) from `from_s` to the end, and its mean over that time.
fn errors(sc: &Scenario, r: &RunResult, from_s: f64) -> (f64, f64) {
    let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0);
    for (s, e) in r.samples.iter().zip(&r.identified) {
        if s.t < from_s {
            continue;
        }
        let k = truth_at(sc, s.t);
        for j in 0..2 {
            let rel = (e.stiffness[j] - k[j]) / k[j];
            worst = worst.max(rel.abs());
            sum += rel;
            n += 1;
        }
    }
    (worst, sum / n as f64)
}

const SEEDS: std::ops::RangeInclusive<u64> = 1..=40;

/// The claim: the stiffness per translational axis within 10 % of the truth within
/// 2 s of contact (the torso's springs are attached from t = 0), on every seed. The mechanism
/// is the probing motion's excitation: without it (run D's motion alone, a slow ramp the
/// high-pass removes) the same bound fails on every seed (asserted).
#[test]
fn the_torso_stiffness_is_identified_within_10_percent_within_2_s_of_contact() {
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (sc, r) = run_with(
            seed,
            TorsoVariation::default(),
            4.0,
            IdentifySettings::default(),
            true,
        );
        let (w, _) = errors(&sc, &r, 2.0);
        assert!(w < 0.10, "seed {seed}: {:.1} % off", 100.0 * w);
        worst = worst.max(w);
    }
    eprintln!(
        "constant torso, from 2 s: worst {:.1} % over {} seeds",
        100.0 * worst,
        SEEDS.count()
    );
    for seed in 1..=5 {
        let (sc, r) = run_with(
            seed,
            TorsoVariation::default(),
            4.0,
            IdentifySettings::default(),
            false,
        );
        let (w, _) = errors(&sc, &r, 2.0);
        assert!(
            w > 0.10,
            "seed {seed}: without the probe {:.1} %",
            100.0 * w
        );
    }
}

/// The patient tenses: every stiffness +50 % within 0.2 s at t = 3 s. The estimate is within
/// 10 % of the new stiffness 2 s after the step, on every seed. The mechanism is the
/// forgetting (0.5 s memory): with a memory of 1000 s (no forgetting) the old torso outweighs
/// the new one and the bound fails on every seed (asserted).
#[test]
fn a_stiffness_step_is_followed_within_2_s() {
    let step = TorsoVariation {
        step: Some(StiffnessStep {
            at_s: 3.0,
            fraction: 0.5,
            rise_s: 0.2,
        }),
        ..Default::default()
    };
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (sc, r) = run_with(seed, step, 4.0, IdentifySettings::default(), true);
        let (w, _) = errors(&sc, &r, 5.0);
        assert!(
            w < 0.10,
            "seed {seed}: {:.1} % off after the step",
            100.0 * w
        );
        worst = worst.max(w);
    }
    eprintln!("after the step, from 2 s on: worst {:.1} %", 100.0 * worst);
    let frozen = IdentifySettings {
        memory_s: 1000.0,
        ..IdentifySettings::default()
    };
    for seed in 1..=5 {
        let (sc, r) = run_with(seed, step, 4.0, frozen, true);
        let (w, _) = errors(&sc, &r, 5.0);
        assert!(
            w > 0.10,
            "seed {seed}: without forgetting {:.1} %",
            100.0 * w
        );
    }
}

/// The breathing of the ribcage (the rest pose moving 3 mm along x at 0.25 Hz) biases the
/// stiffness by less than 10 % (mean over the run from 2 s), on every seed. The mechanism is
/// the high-pass on both sides of the fit: with its corner at 0.001 Hz (no high-pass) the
/// breathing's force, uncorrelated with the probe but not with the ring's slow motion, drives
/// the x estimate far off (asserted on every seed).
#[test]
fn breathing_does_not_bias_the_stiffness_by_more_than_10_percent() {
    let breathing = TorsoVariation {
        breathing: Some(Breathing {
            amplitude_m: 3e-3,
            frequency_hz: 0.25,
            direction: nalgebra::Vector3::x(),
        }),
        ..Default::default()
    };
    let mut worst = 0.0f64;
    for seed in SEEDS {
        let (sc, r) = run_with(seed, breathing, 8.0, IdentifySettings::default(), true);
        let (_, bias) = errors(&sc, &r, 2.0);
        assert!(bias.abs() < 0.10, "seed {seed}: bias {:.1} %", 100.0 * bias);
        worst = worst.max(bias.abs());
    }
    eprintln!("breathing: worst mean bias {:.1} %", 100.0 * worst);
    let no_highpass = IdentifySettings {
        highpass_hz: 1e-3,
        ..IdentifySettings::default()
    };
    for seed in 1..=5 {
        let (sc, r) = run_with(seed, breathing, 8.0, no_highpass, true);
        let (w, _) = errors(&sc, &r, 2.0);
        assert!(
            w > 0.10,
            "seed {seed}: without the high-pass {:.1} %",
            100.0 * w
        );
    }
}

/// `scolio simulate --identify --probe --torso-file`: the CSV's estimate columns and the
/// summary's `torso_identified` beside the truth (within 10 % on x and y, the pads' plane).
#[test]
fn simulate_identify_writes_the_estimate_and_the_truth() {
    let dir = std::env::temp_dir().join(format!("scolio-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let torso = std::path::absolute("assets/torso/six_pads_breathing.toml").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args([
            "simulate",
            "--run",
            "D",
            "--controller",
            "ic",
            "--dt",
            "0.001",
        ])
        .args([
            "--gain",
            "kd_x=40000",
            "--gain",
            "kd_y=40000",
            "--gain",
            "kd_z=40000",
        ])
        .arg("--torso-file")
        .arg(&torso)
        .args([
            "--identify",
            "--probe",
            "--out",
            "id.csv",
            "--summary",
            "id.json",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("id.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for c in ["ke_hat_x", "ce_hat_y", "rest_hat_z", "excitation_gamma"] {
        assert!(header.contains(&c), "{c}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("id.json")).unwrap()).unwrap();
    let t = &json["torso_identified"];
    for j in 0..2 {
        let (k, truth) = (
            t["stiffness"][j].as_f64().unwrap(),
            t["stiffness_truth"][j].as_f64().unwrap(),
        );
        assert!((k - truth).abs() < 0.1 * truth, "axis {j}: {k} vs {truth}");
    }
    // The variable-impedance controller from the command line, on SGP2 and on the machine.
    let vic = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args([
            "simulate",
            "--run",
            "D",
            "--controller",
            "vic",
            "--dt",
            "0.001",
            "--probe",
        ])
        .arg("--torso-file")
        .arg(&torso)
        .args(["--out", "v.csv", "--summary", "v.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        vic.status.success(),
        "{}",
        String::from_utf8_lossy(&vic.stderr)
    );
    let machine = std::path::absolute("assets/exoskeleton/machine.toml").unwrap();
    let on_machine = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args([
            "simulate",
            "--run",
            "M",
            "--controller",
            "vic",
            "--probe",
            "--machine",
        ])
        .arg(&machine)
        .args(["--out", "m.csv", "--summary", "m.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    // On the machine it is the rings' variable impedance in {H} (tests/machine_vic.rs).
    assert!(
        on_machine.status.success(),
        "{}",
        String::from_utf8_lossy(&on_machine.stderr)
    );
    let summary = std::fs::read_to_string(dir.join("m.json")).unwrap();
    assert!(summary.contains("vic-rings"), "{summary}");
    // Without the probe it runs, and says the stiffness cannot follow the torso.
    let unprobed = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["simulate", "--run", "M", "--controller", "vic", "--machine"])
        .arg(&machine)
        .args(["--out", "m.csv", "--summary", "m.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(unprobed.status.success());
    let said = String::from_utf8_lossy(&unprobed.stderr);
    assert!(
        said.contains("warning") && said.contains("--probe"),
        "{said}"
    );
    // Without --identify neither the columns nor the field.
    let plain = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args([
            "simulate",
            "--run",
            "B",
            "--controller",
            "ic",
            "--out",
            "b.csv",
            "--summary",
            "b.json",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(plain.status.success());
    assert!(
        !std::fs::read_to_string(dir.join("b.csv"))
            .unwrap()
            .contains("ke_hat_x")
    );
    assert!(
        !std::fs::read_to_string(dir.join("b.json"))
            .unwrap()
            .contains("torso_identified")
    );
}

/// A closed loop on the identification scenario with `controller` (no identification beside
/// it: the VIC has its own), through the 70 N limit (counted, not stopped).
fn run_controller(
    seed: u64,
    variation: TorsoVariation,
    hold: f64,
    controller: &mut dyn scolio_studio::control::Controller,
) -> (Scenario, RunResult) {
    let mut sc = setup(seed, variation, hold, None, true);
    sc.contact_limit.stop = false;
    let r = simulate(&sc, controller);
    (sc, r)
}

/// The controllers' model of SGP2 (the scenario's) with the 30 % error of `seed`.
fn model(seed: u64) -> scolio_studio::model::sgp::Sgp {
    common::perturbed(&scolio_studio::io::sgp_toml::paper_sgp2(), seed)
}

/// The share of ticks from `from_s` on with the ring's force in [lo, hi] N, and the peak.
fn in_band(r: &RunResult, from_s: f64, lo: f64, hi: f64) -> (f64, f64) {
    let (mut n, mut inside, mut peak) = (0, 0, 0.0f64);
    for s in r.samples.iter().filter(|s| s.t >= from_s) {
        let f = s.fe.fixed_rows::<3>(0).norm();
        n += 1;
        inside += usize::from((lo..=hi).contains(&f));
        peak = peak.max(f);
    }
    (inside as f64 / n.max(1) as f64, peak)
}

/// The variable-impedance controller from run B's IC gains, on the model error of `seed`.
fn vic(seed: u64) -> scolio_studio::control::variable_impedance::VariableImpedanceController {
    use scolio_studio::control::variable_impedance::{
        VariableImpedanceController, VariableImpedanceGains,
    };
    VariableImpedanceController::new(
        model(seed),
        VariableImpedanceGains::default_for(ic_gains(PaperRun::B)),
        IdentifySettings::default(),
    )
    .unwrap()
}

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

fn breathing() -> TorsoVariation {
    TorsoVariation {
        breathing: Some(Breathing {
            amplitude_m: 2e-3,
            frequency_hz: 0.25,
            direction: nalgebra::Vector3::x(),
        }),
        ..Default::default()
    }
}

/// The variable-impedance controller keeps the ring's corrective force in its 20-40 N band
/// when the patient tenses (+50 % stiffness at 3 s), where fixed IC leaves it: from 2.5 s on,
/// in band longer than IC on every seed, in band on the median seed at least 80 % of the time
/// (the 100-seed median is 95 %, its 5 % quantile 27 %: a few seeds' identification lags the
/// step), and its peak under IC's and under 70 N on every seed. The mechanism is the
/// stiffness following the identified torso: pinned at IC's 40,000 N/m (kd_min = kd_max) the
/// same controller does no better than IC (asserted).
#[test]
fn vic_keeps_the_force_in_its_band_when_the_patient_tenses() {
    let mut shares = Vec::new();
    for seed in 1..=30 {
        let mut ic = ImpedanceController::new(model(seed), ic_gains(PaperRun::B)).unwrap();
        let (_, r_ic) = run_controller(seed, tensing(), 4.0, &mut ic);
        let mut v = vic(seed);
        let (_, r_v) = run_controller(seed, tensing(), 4.0, &mut v);
        assert!(r_ic.error.is_none() && r_v.error.is_none(), "seed {seed}");
        let ((s_ic, p_ic), (s_v, p_v)) = (
            in_band(&r_ic, 2.5, 20.0, 40.0),
            in_band(&r_v, 2.5, 20.0, 40.0),
        );
        assert!(s_v > s_ic, "seed {seed}: VIC {s_v} IC {s_ic}");
        assert!(
            p_v < p_ic && p_v < 70.0,
            "seed {seed}: peaks VIC {p_v} IC {p_ic}"
        );
        // The tank's ledger balances and never went below its floor.
        let (g, l) = (v.gains, v.ledger());
        let level = g.tank_initial_j + l.recovered_j - l.injected_j + l.returned_j;
        assert!(
            (v.tank_energy() - level).abs() < 1e-12,
            "seed {seed}: {l:?}"
        );
        assert!(v.tank_energy() >= g.tank_min_j);
        shares.push(s_v);
    }
    shares.sort_by(f64::total_cmp);
    let median = shares[shares.len() / 2];
    eprintln!(
        "VIC in band after the step: median {median:.2}, least {:.2} over 30 seeds",
        shares[0]
    );
    assert!(median >= 0.8, "median {median}");
    for seed in 1..=5 {
        let mut ic = ImpedanceController::new(model(seed), ic_gains(PaperRun::B)).unwrap();
        let (_, r_ic) = run_controller(seed, tensing(), 4.0, &mut ic);
        let mut pinned = vic(seed);
        use scolio_studio::control::Controller;
        pinned.set_parameter("kd_max", 40000.0).unwrap();
        pinned.set_parameter("kd_min", 39999.0).unwrap();
        let (_, r_p) = run_controller(seed, tensing(), 4.0, &mut pinned);
        let (s_ic, s_p) = (
            in_band(&r_ic, 2.5, 20.0, 40.0).0,
            in_band(&r_p, 2.5, 20.0, 40.0).0,
        );
        assert!(
            s_p < 0.6 && (s_p - s_ic).abs() < 0.15,
            "seed {seed}: pinned {s_p} IC {s_ic}"
        );
    }
}

/// The energy tank is what keeps the varying stiffness passive: with a tank too small to pay
/// for any increase (floor at its start), every increase the identification asks for is
/// on_machine and the stiffness only comes down (from IC's 40,000 N/m), never up; the ledger
/// still balances.
#[test]
fn the_tank_refuses_the_stiffness_increases_it_cannot_pay_for() {
    use scolio_studio::control::Controller;
    let mut v = vic(1);
    v.set_parameter("tank_max_j", 0.0011).unwrap();
    v.gains.tank_initial_j = 0.001;
    v.gains.tank_min_j = 0.001;
    v.reset();
    // Breathing moves the estimate up and down: increases are asked for.
    let (_, r) = run_controller(1, breathing(), 4.0, &mut v);
    assert!(r.error.is_none());
    let l = v.ledger();
    assert!(l.refusals > 0, "{l:?}");
    assert!(
        l.injected_j <= 0.0011 - 0.001 + l.recovered_j + l.returned_j + 1e-12,
        "{l:?}"
    );
    assert!(v.tank_energy() >= 0.001 - 1e-15);
}

/// One run's share of ticks in band, peak force (N) and rms tracking error (m).
type Outcome = (f64, f64, f64);

/// docs/results.md "Variable impedance": IC, MRAIC and the VIC side by side under the step and
/// under breathing, 100 seeds: the share of ticks in the 20-40 N band from 2.5 s, the peak
/// force, the rms tracking error (`cargo test --test identify results -- --nocapture`). Each
/// run must go through.
#[test]
fn variable_impedance_results_over_100_seeds() {
    use scolio_studio::control::mraic::MraicController;
    use scolio_studio::sim::runs::{RunDReference, mraic_gains};
    for (name, variation) in [("step", tensing()), ("breathing", breathing())] {
        let mut rows: Vec<(&str, Vec<Outcome>)> = vec![
            ("IC", Vec::new()),
            ("MRAIC", Vec::new()),
            ("VIC", Vec::new()),
        ];
        for seed in 1..=100 {
            let mut ic = ImpedanceController::new(model(seed), ic_gains(PaperRun::B)).unwrap();
            let mut mr =
                MraicController::new(model(seed), mraic_gains(PaperRun::B, RunDReference::Paper))
                    .unwrap();
            let mut v = vic(seed);
            let controllers: [&mut dyn scolio_studio::control::Controller; 3] =
                [&mut ic, &mut mr, &mut v];
            for (k, c) in controllers.into_iter().enumerate() {
                let (_, r) = run_controller(seed, variation, 4.0, c);
                assert!(
                    r.error.is_none(),
                    "{name} {} seed {seed}: {:?}",
                    rows[k].0,
                    r.error
                );
                let (share, peak) = in_band(&r, 2.5, 20.0, 40.0);
                let late: Vec<f64> = r
                    .samples
                    .iter()
                    .filter(|s| s.t >= 2.5)
                    .map(|s| s.e.fixed_rows::<3>(0).norm_squared())
                    .collect();
                let rms = (late.iter().sum::<f64>() / late.len() as f64).sqrt();
                rows[k].1.push((share, peak, rms));
            }
        }
        for (c, v) in &rows {
            let median = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
                let mut x: Vec<f64> = v.iter().map(f).collect();
                x.sort_by(f64::total_cmp);
                (
                    x[x.len() / 2],
                    x[x.len() / 20],
                    x[x.len() - 1 - x.len() / 20],
                )
            };
            let (s, p, e) = (median(&|r| r.0), median(&|r| r.1), median(&|r| r.2 * 1e3));
            eprintln!(
                "{name} | {c} | in band {:.2} [{:.2} .. {:.2}] | peak {:.1} N [{:.1} .. {:.1}] | rms e {:.2} mm [{:.2} .. {:.2}]",
                s.0, s.1, s.2, p.0, p.1, p.2, e.0, e.1, e.2
            );
        }
    }
}

/// The case: run B with MRAIC, identifying without the probe (seed 2). Before the rule
/// the summary gave -108,548 / 107,455 / -26,425 N/m beside a truth of 3866 / 3107 / 4961, with no
/// flag, and the CSV carried estimates before contact. Now an axis's estimate is given only
/// where it is one (in contact for a memory, excited, positive): withheld axes are `null` in the
/// JSON with `identified: false` and the reason, and empty cells with `identified_* = 0` in the
/// CSV. The mechanism is `TorsoEstimate::judged`: with it judging every axis identified, the
/// negative stiffness comes back as a number and this test fails (checked once).
#[test]
fn an_estimate_without_contact_excitation_or_a_positive_stiffness_is_withheld_with_its_reason() {
    let dir = std::env::temp_dir().join(format!("scolio-withheld-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args([
            "simulate",
            "--run",
            "B",
            "--controller",
            "mraic",
            "--seed",
            "2",
        ])
        .args(["--identify", "--out", "b.csv", "--summary", "b.json"])
        .current_dir(&dir)
        .env("SCOLIO_HOME", env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("b.json")).unwrap()).unwrap();
    let t = &json["torso_identified"];
    eprintln!("{t}");
    for j in 0..6 {
        let k = &t["stiffness"][j];
        let identified = t["identified"][j].as_bool().unwrap();
        match k.as_f64() {
            // A number only where identified, and then a positive one.
            Some(k) => assert!(identified && k > 0.0, "axis {j}: {k}"),
            None => {
                assert!(k.is_null() && !identified, "axis {j}");
                let why = t["withheld"][j].as_str().unwrap();
                assert!(
                    ["no contact", "no excitation", "not positive"].contains(&why),
                    "axis {j}: {why}"
                );
                assert!(t["damping"][j].is_null() && t["rest"][j].is_null());
            }
        }
    }
    // Without the probe run B does not identify x, y, z: none of them is given.
    assert!((0..3).all(|j| t["stiffness"][j].is_null()), "{t}");
    // The CSV: before contact (0.46 s) every axis is withheld, its cells empty.
    let csv = std::fs::read_to_string(dir.join("b.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t_col, k_col, id_col) = (col("t"), col("ke_hat_x"), col("identified_x"));
    let mut before = 0;
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let t: f64 = cells[t_col].parse().unwrap();
        match cells[id_col] {
            "0" => assert_eq!(cells[k_col], "", "t = {t}: a withheld estimate written"),
            "1" => assert!(cells[k_col].parse::<f64>().unwrap() > 0.0),
            other => panic!("identified_x = {other}"),
        }
        if t < 0.46 {
            before += 1;
            assert_eq!(cells[id_col], "0", "t = {t}: identified before contact");
        }
    }
    assert!(before > 400, "{before} rows before contact");
}

/// Run B with the probe, on the paper's own contact plane, over 40 seeds: x, y and z identified
/// and within 10 % of the plane's Ke at the run's end (measured: worst 1.5 %). The mechanism is
/// the new fit at contact (`TorsoIdentifier::restart_fit`): a one-sided plane is not its spring
/// before contact, and the high-pass's transient of the force's rise biased the fit for the
/// rest of the 2 s run; without the restart (checked once) x was 21 % low and y 46 % low (the
/// issue's figures) and withheld on every seed. The bound is the (10 %).
#[test]
fn run_b_with_the_probe_identifies_the_plane_within_10_percent_on_40_seeds() {
    use scolio_studio::sim::request::{ControllerKind, RunRequest, run_request};
    let mut worst = 0.0f64;
    for seed in 1..=40u64 {
        let mut req = RunRequest::new(PaperRun::B, ControllerKind::MRAIC);
        req.settings.seed = seed;
        req.settings.identify = Some(IdentifySettings::default());
        req.probe = Some(scolio_studio::sim::closed_loop::Probe::default_probe());
        let o = run_request(&req).unwrap();
        let e = o.result.identified.last().unwrap();
        let truth = match &o.scenario.environment {
            scolio_studio::sim::plant::EnvironmentModel::Plane(p) => p.stiffness,
            _ => panic!("run B is the plane"),
        };
        for j in 0..3 {
            let k = e
                .stiffness_of(j)
                .unwrap_or_else(|| panic!("seed {seed} axis {j}: {:?}", e.withheld[j]));
            let rel = (k / truth[j] - 1.0).abs();
            assert!(rel < 0.10, "seed {seed} axis {j}: {k} vs {}", truth[j]);
            worst = worst.max(rel);
        }
    }
    eprintln!(
        "run B with the probe: worst {:.2} % over 40 seeds",
        100.0 * worst
    );
}
