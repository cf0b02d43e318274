//! Correction plans (docs/plans.md): the planner meets its target (the Cobb angle of the
//! landmarks it writes, recomputed here by an independent method), with less torso load than
//! the plain straightening; the check finds the limit an impossible plan passes; bad plan files
//! are refused with file, line and key; `scolio plan check` on the shipped patients and on a
//! synthesized one, with its exit codes.

use scolio_studio::plan::file::{load_plan, parse_plan};
use scolio_studio::plan::planner::{plan_for_cobb, torso_load};
use scolio_studio::plan::{VertebraMove, major_cobb};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scolio-plan-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

mod common;
use common::scolio_in as scolio;

/// The coronal Cobb angle by a second formulation of its definition: a natural cubic spline of
/// y and z over the chord length, built here by a dense solve of its moment equations (not the
/// library's spline), each vertebra's tilt its tangent's angle going up, and the largest change
/// of the tilt along the spine that does not turn back by 5 deg (the library merges reversals
/// under 5 deg into their curve; this walks with hysteresis).
fn cobb_by_second_spline(centres: &[[f64; 3]]) -> f64 {
    let n = centres.len();
    let mut s = vec![0.0];
    for i in 1..n {
        let d: f64 = (0..3)
            .map(|k| (centres[i][k] - centres[i - 1][k]).powi(2))
            .sum();
        s.push(s[i - 1] + d.sqrt());
    }
    let h: Vec<f64> = (0..n - 1).map(|i| s[i + 1] - s[i]).collect();
    let slopes = |y: &[f64]| -> Vec<f64> {
        let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut b = nalgebra::DVector::<f64>::zeros(n);
        a[(0, 0)] = 1.0;
        a[(n - 1, n - 1)] = 1.0;
        for i in 1..n - 1 {
            a[(i, i - 1)] = h[i - 1];
            a[(i, i)] = 2.0 * (h[i - 1] + h[i]);
            a[(i, i + 1)] = h[i];
            b[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
        }
        let m = a.lu().solve(&b).unwrap();
        (0..n)
            .map(|i| {
                if i < n - 1 {
                    (y[i + 1] - y[i]) / h[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0
                } else {
                    let j = n - 2;
                    (y[j + 1] - y[j]) / h[j] + h[j] * (m[j] + 2.0 * m[j + 1]) / 6.0
                }
            })
            .collect()
    };
    let y: Vec<f64> = centres.iter().map(|c| c[1]).collect();
    let z: Vec<f64> = centres.iter().map(|c| c[2]).collect();
    let (dy, dz) = (slopes(&y), slopes(&z));
    // s runs down the spine (C7 first): going up is the negative tangent.
    let tilt: Vec<f64> = (0..n).map(|i| (-dy[i]).atan2(-dz[i])).collect();
    // The curves by a walk with hysteresis (not the library's merging of extrema): from each
    // vertebra down, in either direction, as far as the tilt goes on without turning back by
    // the 5 deg of MIN_REVERSAL_DEG from its furthest point; the largest change so reached.
    let reversal = scolio_studio::patient::spine::MIN_REVERSAL_DEG.to_radians();
    let mut best = 0.0f64;
    for i in 0..n {
        for sign in [1.0, -1.0] {
            let mut far = 0.0f64;
            for t in &tilt[i + 1..] {
                let d = sign * (t - tilt[i]);
                if d < far - reversal {
                    break;
                }
                far = far.max(d);
            }
            best = best.max(far);
        }
    }
    best.to_degrees()
}

fn centres_of(landmarks: &Path) -> Vec<[f64; 3]> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(landmarks).unwrap()).unwrap();
    scolio_studio::patient::spine::VERTEBRAE
        .iter()
        .map(|name| {
            let c = &v["vertebrae"][*name];
            [0, 1, 2].map(|i| c[i].as_f64().unwrap())
        })
        .collect()
}

/// `scolio plan check PLAN --out-dir out` in `dir`, asserting its exit code; its output.
fn check_exits(plan: &Path, dir: &Path, code: i32) -> String {
    let out = scolio(
        &["plan", "check", plan.to_str().unwrap(), "--out-dir", "out"],
        dir,
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(
        out.status.code(),
        Some(code),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// A plan file for the shipped patient with its shipped machine; `target` and `extra` are TOML.
fn shipped_plan(dir: &Path, target: &str, extra: &str) -> PathBuf {
    let r = root();
    let text = format!(
        "format = 1\nname = \"test\"\n[patient]\nlandmarks = \"{}\"\nmachine = \"{}\"\n{target}\n{extra}\n[[session]]\nfraction = 0.5\nramp_s = 1.0\nhold_s = 1.0\nrelease_s = 1.0\n[[session]]\nfraction = 1.0\nramp_s = 1.0\nhold_s = 1.0\nrelease_s = 1.0\n",
        r.join("scans/synthetic_right_thoracic_35deg.landmarks.json")
            .display(),
        r.join("assets/exoskeleton/machine.toml").display()
    );
    let p = dir.join("plan.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn the_planner_meets_its_target_cobb_angle_by_an_independent_measure() {
    let dir = scratch("target");
    let plan = shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "");
    check_exits(&plan, &dir, 0);
    // The independent measure agrees with the spline's on the patient as it is (35 deg)...
    let before = centres_of(&root().join("scans/synthetic_right_thoracic_35deg.landmarks.json"));
    let b = cobb_by_second_spline(&before);
    assert!(
        (b - 35.0).abs() < 0.1,
        "the second spline gives {b} deg before, the generator made 35"
    );
    // ...and on the corrected landmarks the check wrote, it finds the target.
    let after = cobb_by_second_spline(&centres_of(&dir.join("out/corrected.landmarks.json")));
    eprintln!("Cobb by the second spline: {b:.2} deg before, {after:.2} deg after (target 25)");
    assert!((after - 25.0).abs() < 0.5, "{after} deg");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["feasible"], true);
    assert_eq!(report["feasible_fraction"], 1.0);
    assert!((report["cobb_after_deg"].as_f64().unwrap() - 25.0).abs() < 0.05);
    // Every session's trajectory is a machine trajectory the project reads back.
    for i in 1..=2 {
        let t = scolio_studio::io::machine_toml::load_machine_trajectory(
            &dir.join(format!("out/session_{i:02}.toml")),
        )
        .unwrap();
        assert!((t.duration() - 3.0).abs() < 1e-9);
    }
    let html = std::fs::read_to_string(dir.join("out/report.html")).unwrap();
    assert!(html.contains("Feasible"));
    // Four figures where the build draws them (feature `figures`, plotters' SVG).
    let figures = if cfg!(feature = "figures") { 4 } else { 0 };
    assert_eq!(html.matches("<svg").count(), figures);
}

#[test]
fn the_planner_loads_the_torso_less_than_plain_straightening() {
    // The least-load search is the mechanism: the straightening direction (where the search
    // starts), scaled to the same Cobb angle, loads the torso more. Without the search the two
    // would be the same moves.
    let dir = scratch("load");
    let (_, plan) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "")).unwrap();
    let planned = plan_for_cobb(&plan.spine, &plan.machine, &plan.torso, 25.0).unwrap();
    let y =
        |v: &str| plan.spine.centres[scolio_studio::patient::spine::vertebra_index(v).unwrap()].y;
    let straight = |s: f64| -> [VertebraMove; 3] {
        ["T11", "T7", "T4"].map(|v| VertebraMove {
            coronal_mm: -y(v) * s * 1e3,
            ..Default::default()
        })
    };
    // The scale of the straightening that reaches 25 deg, by bisection here.
    let cobb = |s: f64| {
        major_cobb(&scolio_studio::plan::corrected_spine(&plan.spine, &straight(s), 1.0).unwrap())
    };
    let (mut lo, mut hi) = (0.0, 1.5);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if cobb(mid) > 25.0 { lo = mid } else { hi = mid }
    }
    let (plain, _) = torso_load(&plan.machine, &plan.torso, &straight(lo), 1.0).unwrap();
    eprintln!(
        "torso load at 25 deg: planner {:.1} N^2 (moves {:.1?} mm), straightening {plain:.1} N^2",
        planned.load_n2,
        planned.moves.map(|m| m.coronal_mm)
    );
    assert!((planned.cobb_deg - 25.0).abs() < 0.01);
    assert!(
        planned.load_n2 < 0.9 * plain,
        "{} vs {plain}",
        planned.load_n2
    );
}

#[test]
fn an_impossible_move_exits_3_naming_the_limit_and_a_fraction_below_one() {
    let dir = scratch("impossible");
    let plan = shipped_plan(
        &dir,
        "[target]\n[[target.move]]\nvertebra = \"T7\"\ncoronal_mm = 80.0",
        "",
    );
    let text = check_exits(&plan, &dir, 3);
    assert!(text.contains("not feasible"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    let v = &report["first_violation"];
    eprintln!("{v}");
    // 80 mm of the vertebra is beyond every stroke: the strokes go first, in the first session.
    assert_eq!(v["limit"], "stroke");
    assert_eq!(v["session"], 1);
    let f = report["feasible_fraction"].as_f64().unwrap();
    assert!(f > 0.0 && f < 0.5, "{f}");
    // The fraction found is within the limits, and a little more is not (the bisection's
    // claim), by the check's own inverse dynamics on the last session's times.
    let (_, p) = load_plan(&plan).unwrap();
    let m = scolio_studio::plan::check::resolve_moves(&p).unwrap();
    let times = *p.sessions.last().unwrap();
    let peaks = |fr: f64| {
        let s = scolio_studio::plan::Session {
            fraction: fr,
            ..times
        };
        let t = scolio_studio::plan::check::trajectory_of(&p, &m, &s).unwrap();
        scolio_studio::plan::check::inverse_dynamics_peaks(&p, &t).unwrap()
    };
    assert!(peaks(f).iter().all(|l| !l.passed()));
    assert!(peaks(f + 0.01).iter().any(|l| l.passed()));
}

/// A target the Cobb angle jumps over toward the body axis (23 deg on the shipped patient: the
/// thoracic curve reads 26.2 deg, then 18.8 once the reversal inside it reaches 5 deg) exits 3
/// with the planner's limit, naming the jump on either side of the target, and checks the whole
/// straightening (its Cobb angle the value given).
/// A target the rings' curve jumped over is met on the vertebrae. On the rings' curve (the
/// driven vertebrae where their rings are, the others splined between them) the straightening
/// split the thoracic curve and 22 to 24 deg could not be asked (26.1 jumped to 18.8 deg); the
/// chain bends the spine smoothly, so 23 deg is met, and the rings' curve at the same moves is
/// not 23 (the measure before was wrong there too).
#[test]
fn a_target_the_rings_curve_jumped_over_is_met_on_the_vertebrae() {
    let dir = scratch("gap");
    let plan = shipped_plan(&dir, "[target]\ncobb_deg = 23.0", "");
    check_exits(&plan, &dir, 0);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    assert!((report["cobb_after_deg"].as_f64().unwrap() - 23.0).abs() < 0.05);
    let last = &report["sessions"][1]["spine_at_hold"];
    assert!(
        (last["cobb_deg"].as_f64().unwrap() - 23.0).abs() < 0.05,
        "{last}"
    );
    let rings = last["rings_cobb_deg"].as_f64().unwrap();
    assert!((rings - 23.0).abs() > 1.0, "{rings}");
}

/// The check advances the torso in RK4 steps of 2 ms where the torso's fastest mode allows it
/// (`torso_substep`: |h lambda| <= 2), the simulations in 0.25 ms. On a session of the shipped
/// plan the peaks agree to 1 % (they do to 0.01 %). On a torso ten times as stiff (its fastest
/// mode about 3.2 times as fast) the step is shortened and the peaks still agree; the mechanism
/// is that shortening: kept at 2 ms, RK4 is unstable there and the peaks are far off (asserted).
#[test]
fn the_checks_coarser_torso_steps_give_the_simulations_peaks() {
    use scolio_studio::plan::check::{
        TORSO_SUBSTEP, inverse_dynamics_peaks, inverse_dynamics_peaks_within, resolve_moves,
        torso_substep, trajectory_of,
    };
    let dir = scratch("substep");
    let (_, mut p) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 20.0", "")).unwrap();
    let agree = |p: &scolio_studio::plan::Plan| {
        let m = resolve_moves(p).unwrap();
        let s = *p.sessions.last().unwrap();
        let t = trajectory_of(p, &m, &s).unwrap();
        let fine = inverse_dynamics_peaks_within(p, &t, 2.5e-4).unwrap();
        let coarse = inverse_dynamics_peaks(p, &t).unwrap();
        for (a, b) in fine.iter().zip(&coarse) {
            eprintln!("{}: {:.4} vs {:.4} {}", a.name, a.peak, b.peak, a.unit);
            assert!((a.peak - b.peak).abs() <= 0.01 * a.peak, "{}", a.name);
        }
        (t, fine)
    };
    assert_eq!(torso_substep(&p.torso), TORSO_SUBSTEP);
    agree(&p);
    for level in p.torso.levels.iter_mut() {
        for pad in level.pads.iter_mut() {
            pad.stiffness *= 10.0;
        }
    }
    p.torso.spine_scale *= 10.0;
    p.torso.spine_damping_s /= 10.0;
    let h = torso_substep(&p.torso);
    eprintln!("stiffer torso: {h:e} s");
    assert!(h < 0.8 * TORSO_SUBSTEP, "{h}");
    let (t, fine) = agree(&p);
    let kept = inverse_dynamics_peaks_within(&p, &t, TORSO_SUBSTEP);
    let off = kept.map_or(true, |k| {
        k.iter()
            .zip(&fine)
            .any(|(a, b)| (a.peak - b.peak).abs() > 0.01 * b.peak || !a.peak.is_finite())
    });
    assert!(
        off,
        "2 ms steps on the stiff torso agree: the shortening is not what keeps them"
    );
}

/// The check's inverse dynamics reuses what a sample shares with its neighbours: a hold's
/// motion pass (chain, limbs, J^T factorised) while only the torso's wrench changes, each
/// sample's rings at the pads for the torso's wrench, the pads observed and the first stage of
/// the levels' RK4 step, the next sample's rings for its last. A plain analysis that computes
/// everything afresh at every sample (`inverse_dynamics`, `CoupledTorso::forces`,
/// `torso_step_within` at the same sub-step) gives the same peaks to 1e-9. Checked once: with
/// the pass never made again after the first sample, the actuator force's peak is 0.15 % off
/// (34.609 against 34.559 N) and this fails; with the pass made again in place but its limbs'
/// kinematics left from the first sample, the stroke's peak is wrong and this fails.
#[test]
fn the_checks_reused_inverse_dynamics_is_the_plain_analysis() {
    use scolio_studio::model::kinematics::{condition_number, inverse_kinematics, jacobian};
    use scolio_studio::model::machine::inverse_dynamics;
    use scolio_studio::model::machine_integrator::{ring_motion, torso_step_within};
    use scolio_studio::plan::check::{
        ANALYSIS_DT, inverse_dynamics_peaks_within, resolve_moves, trajectory_of,
    };
    let dir = scratch("reuse");
    let (_, p) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "")).unwrap();
    let m = resolve_moves(&p).unwrap();
    let session = *p.sessions.last().unwrap();
    let t = trajectory_of(&p, &m, &session).unwrap();
    let h = 5e-4;
    let peaks = inverse_dynamics_peaks_within(&p, &t, h).unwrap();
    let (ex, torso) = (&p.machine, &p.torso);
    let n = (t.duration() / ANALYSIS_DT).round() as usize + 1;
    let (mut levels, mut tau_peak, mut pad_peak) = (Default::default(), 0.0_f64, 0.0_f64);
    let (mut stroke_peak, mut condition_peak) = (0.0_f64, 0.0_f64);
    for k in 0..n {
        let at = k as f64 * ANALYSIS_DT;
        let s = t.sample(ex, at);
        let f = torso.forces(&ring_motion(ex, &s.state), &levels);
        let id = inverse_dynamics(ex, &s.state, &s.accel, &f.on_torso).unwrap();
        // Stroke: twice the travel from mid-stroke (mm), from each SGP's own inverse kinematics.
        for (sgp, pose) in ex.sgps.iter().zip(&s.state.pose) {
            let limbs = inverse_kinematics(sgp, pose);
            let a = &sgp.actuator;
            for (l, r) in limbs.length.iter().zip(&a.retracted_length) {
                stroke_peak = stroke_peak.max(2.0 * (l - r - 0.5 * a.stroke).abs() * 1e3);
            }
            condition_peak = condition_peak.max(condition_number(&jacobian(&limbs)));
        }
        tau_peak = id
            .tau
            .iter()
            .flatten()
            .fold(tau_peak, |m, x| m.max(x.abs()));
        pad_peak = f
            .pads
            .iter()
            .flatten()
            .fold(pad_peak, |m, x| m.max(x.abs()));
        levels = torso_step_within(
            ex,
            torso,
            &levels,
            |dt| t.sample(ex, at + dt).state,
            ANALYSIS_DT,
            h,
        );
    }
    let [stroke, force, pad, condition] = &peaks;
    eprintln!(
        "actuator {:.6} vs {tau_peak:.6} N, pad {:.6} vs {pad_peak:.6} N, stroke {:.6} vs {stroke_peak:.6} mm, condition {:.6} vs {condition_peak:.6}",
        force.peak, pad.peak, stroke.peak, condition.peak
    );
    assert!(
        (stroke.peak - stroke_peak).abs() <= 1e-9 * stroke_peak,
        "stroke"
    );
    assert!(
        (condition.peak - condition_peak).abs() <= 1e-9 * condition_peak,
        "condition"
    );
    assert!(stroke_peak > 1.0 && condition_peak > 1.0);
    assert!(
        (force.peak - tau_peak).abs() <= 1e-9 * tau_peak,
        "actuator force"
    );
    assert!((pad.peak - pad_peak).abs() <= 1e-9 * pad_peak, "pad force");
    assert!(pad_peak > 1.0 && tau_peak > 1.0);
}

#[test]
fn bad_plan_files_are_refused_with_the_line_and_key() {
    let dir = scratch("bad");
    let cases = [
        (
            "[target]\ncobb_deg = 20.0",
            "[limits]\ncontact_n = 80.0",
            "limits.contact_n",
            "stricter",
        ),
        (
            "[target]\n[[target.move]]\nvertebra = \"T9\"\ncoronal_mm = 5.0",
            "",
            "target.move[0].vertebra",
            "driven",
        ),
        ("[target]\ncobb_deg = -3.0", "", "target.cobb_deg", ">= 0"),
        (
            "[target]\ncobb_deg = 20.0",
            "[limits]\ncontact_newtons = 50.0",
            "limits.contact_newtons",
            "the limits are contact_n, actuator_n",
        ),
        (
            "[target]\ncobb_deg = 20.0",
            "[control]\ncontroller = \"pid\"",
            "control.controller",
            "pid",
        ),
        (
            "[target]\ncobb_deg = 20.0",
            "[control]\nmass_matrix = \"sometimes\"",
            "control.mass_matrix",
            "once-per-step",
        ),
    ];
    for (target, extra, key, words) in cases {
        let p = shipped_plan(&dir, target, extra);
        let text = std::fs::read_to_string(&p).unwrap();
        let e = parse_plan(&text, &p).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.key.as_deref(), Some(key), "{shown}");
        assert!(e.line.is_some(), "{shown}");
        assert!(shown.contains(words), "{shown}");
        // The CLI says the same and exits 1.
        let out = scolio(
            &["plan", "check", p.to_str().unwrap(), "--out-dir", "o"],
            &dir,
        );
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains(key));
    }
    let text = "format = 2\nname = \"x\"\n";
    let e = parse_plan(text, Path::new("p.toml")).unwrap_err();
    assert!(e.to_string().contains("format"), "{e}");
    let both = shipped_plan(
        &dir,
        "[target]\ncobb_deg = 20.0\n[[target.move]]\nvertebra = \"T7\"",
        "",
    );
    let e = parse_plan(&std::fs::read_to_string(&both).unwrap(), &both).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("target"));
}

/// Each key of `[limits]` sets its own limit and no other: every key at a distinct fraction of
/// its default reads back as that fraction, field by field, and a plan written and read again
/// keeps them. The mechanism is the table `Limits::KEYS`: with stroke_mm's entry pointed at
/// the condition's field this fails on stroke_mm (checked once).
#[test]
fn every_limit_key_sets_its_own_limit() {
    use scolio_studio::plan::Limits;
    let dir = scratch("limit-keys");
    let default = Limits::default();
    let fraction = |j: usize| 0.5 + 0.05 * j as f64;
    let mut table = String::from("[limits]\n");
    let names = [
        "contact_n",
        "actuator_n",
        "stroke_mm",
        "condition",
        "pressure_kpa",
        "kyphosis_change_deg",
        "c7_offset_mm",
    ];
    let defaults = [
        default.contact_n,
        default.actuator_n,
        default.stroke_mm,
        default.condition,
        default.pressure_kpa,
        default.kyphosis_change_deg,
        default.c7_offset_mm,
    ];
    for (j, (name, d)) in names.iter().zip(defaults).enumerate() {
        table += &format!("{name} = {}\n", d * fraction(j));
    }
    let p = shipped_plan(&dir, "[target]\ncobb_deg = 20.0", &table);
    let l = parse_plan(&std::fs::read_to_string(&p).unwrap(), &p)
        .unwrap()
        .limits;
    let read = [
        l.contact_n,
        l.actuator_n,
        l.stroke_mm,
        l.condition,
        l.pressure_kpa,
        l.kyphosis_change_deg,
        l.c7_offset_mm,
    ];
    for (j, (name, d)) in names.iter().zip(defaults).enumerate() {
        assert_eq!(read[j], d * fraction(j), "{name}");
    }
    let file = parse_plan(&std::fs::read_to_string(&p).unwrap(), &p).unwrap();
    let again = dir.join("again.toml");
    std::fs::write(&again, scolio_studio::plan::file::plan_toml(&file, &dir)).unwrap();
    let back = parse_plan(&std::fs::read_to_string(&again).unwrap(), &again).unwrap();
    assert_eq!(back.limits, l);
    // The table names every key the plan format documents, once.
    let keys: Vec<&str> = Limits::KEYS.iter().map(|(k, _, _)| *k).collect();
    assert_eq!(keys, names);
}

/// `scolio plan new` then `scolio plan check` for a patient (its machine derived from the scan
/// by `scolio rings`): the plan's target is met or the report says what it can reach.
fn plan_patient(name: &str, scan: &Path, landmarks: &Path, target: f64) -> serde_json::Value {
    let dir = scratch(name);
    let out = scolio(
        &[
            "plan",
            "new",
            "--scan",
            scan.to_str().unwrap(),
            "--landmarks",
            landmarks.to_str().unwrap(),
            "--target-cobb",
            &target.to_string(),
            "--sessions",
            "4",
            "--hold",
            "1",
            "--out",
            "plan.toml",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("plan.machine/machine.toml").exists());
    let out = scolio(&["plan", "check", "plan.toml", "--out-dir", "out"], &dir);
    let code = out.status.code();
    eprintln!("{name}: {}", String::from_utf8_lossy(&out.stdout));
    assert!(
        code == Some(0) || code == Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    assert_eq!(r["feasible"], code == Some(0));
    if code == Some(0) {
        assert!((r["cobb_after_deg"].as_f64().unwrap() - target).abs() < 0.05);
    } else if r["first_violation"]["limit"] == "target Cobb angle" {
        // No moves toward the body axis reach the target: the Cobb angle they can reach.
        let reached = r["first_violation"]["value"].as_f64().unwrap();
        assert!(reached > target && reached < r["cobb_before_deg"].as_f64().unwrap());
    } else if r["first_violation"]["by"] == "closed loop" {
        // The motion is within the limits (inverse dynamics), the exoskeleton's closed loop
        // with its controllers is not: the fraction is the motion's.
        let f = r["feasible_fraction"].as_f64().unwrap();
        assert!(f > 0.0 && f <= 1.0, "{f}");
    } else {
        // Not all of it within the limits: what the limits allow, above the target.
        assert!(r["feasible_fraction"].as_f64().unwrap() < 1.0);
        assert!(r["cobb_at_feasible_fraction_deg"].as_f64().unwrap() > target);
    }
    r
}

#[test]
fn the_shipped_patients_and_a_synthesized_one_are_planned_and_checked() {
    let scans = root().join("scans");
    for stem in ["synthetic_right_thoracic_35deg", "synthetic_double_curve"] {
        plan_patient(
            stem,
            &scans.join(format!("{stem}.ply")),
            &scans.join(format!("{stem}.landmarks.json")),
            20.0,
        );
    }
    let dir = scratch("synth");
    let synthesize = |cobb: u32| {
        let out = scolio(
            &["synthesize", "--cobb", &cobb.to_string(), "--out-dir", "."],
            &dir,
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stem = format!("synthetic_right_thoracic_{cobb}deg");
        (
            dir.join(format!("{stem}.ply")),
            dir.join(format!("{stem}.landmarks.json")),
        )
    };
    let (scan, landmarks) = synthesize(45);
    let r = plan_patient("synth45", &scan, &landmarks, 25.0);
    assert!((r["cobb_before_deg"].as_f64().unwrap() - 45.0).abs() < 1.0);
    assert!(matches!(
        r["target_cobb_deg"].as_f64(),
        Some(t) if (t - 25.0).abs() < 1e-12
    ));
    // 0 deg on a 50 deg curve: met, or reported with the Cobb angle the limits allow.
    let (scan, landmarks) = synthesize(50);
    let r = plan_patient("synth50", &scan, &landmarks, 0.0);
    eprintln!(
        "0 deg on 50 deg: feasible {}, {:.0} % within the limits, {:.1} deg there",
        r["feasible"],
        r["feasible_fraction"].as_f64().unwrap() * 100.0,
        r["cobb_at_feasible_fraction_deg"].as_f64().unwrap()
    );
}

#[cfg(feature = "record")]
#[test]
fn plan_check_rrd_writes_each_session_as_a_recording_of_the_checked_run() {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    use scolio_studio::record::rerun;
    let dir = scratch("rrd");
    let scan = root().join("scans/synthetic_right_thoracic_35deg.ply");
    let plan = shipped_plan(
        &dir,
        "[target]\ncobb_deg = 25.0",
        "[control]\ncontroller = \"ic\"",
    );
    // The plan names its scan (the recordings are drawn on it).
    let text = std::fs::read_to_string(&plan).unwrap().replace(
        "[patient]\n",
        &format!("[patient]\nscan = \"{}\"\n", scan.display()),
    );
    std::fs::write(&plan, text).unwrap();
    let out = scolio(
        &[
            "plan",
            "check",
            plan.to_str().unwrap(),
            "--out-dir",
            "out",
            "--rrd",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    for i in 1..=2 {
        let path = dir.join(format!("out/session_{i:02}.rrd"));
        let mut rows = 0;
        let mut peak_tau = 0.0f64;
        let file = std::fs::File::open(&path).unwrap();
        for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
            if let LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                let p = chunk.entity_path().to_string();
                if p.starts_with("/plots/sgp") && p.ends_with("/tau") && !chunk.is_static() {
                    // One entity per SGP, a row of its six actuator forces per tick.
                    let id = rerun::Scalars::descriptor_scalars().component;
                    for row in chunk.iter_component::<rerun::components::Scalar>(id) {
                        rows += row.len();
                        for f in row.iter() {
                            peak_tau = peak_tau.max(f.0.0.abs());
                        }
                    }
                }
            }
        }
        // 18 actuators over the session's 3 s at 1 kHz.
        assert_eq!(rows, 18 * 3001, "session {i}");
        // The recording is the run the check judged: the same peak applied force.
        let checked = report["sessions"][i - 1]["closed_loop"]["limits"][1]["peak"]
            .as_f64()
            .unwrap();
        assert!((peak_tau - checked).abs() < 1e-9, "{peak_tau} vs {checked}");
    }
}

/// The planner meets every target it says it meets, by the vertebrae's own measure (the chain
/// at its equilibrium with the rings at the planner's moves), to 0.05 deg, and refuses the
/// others. The major Cobb angle can jump where the curve it measures changes (a reversal of the
/// tilt grows past 5 deg and splits it); a root finder lands on such a jump, and the mechanism
/// under test is the planner's check of what it found (without it, targets of 25 and 28 deg
/// were "met" at 21.4 and 30.0 deg on the rings' curve, checked once).
#[test]
fn the_planner_meets_the_targets_it_says_it_meets_and_refuses_the_others() {
    let dir = scratch("met");
    let (_, plan) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "")).unwrap();
    let y =
        |v: &str| plan.spine.centres[scolio_studio::patient::spine::vertebra_index(v).unwrap()].y;
    let cobb = |s: f64| {
        let moves = ["T11", "T7", "T4"].map(|v| VertebraMove {
            coronal_mm: -y(v) * s * 1e3,
            ..Default::default()
        });
        scolio_studio::plan::vertebrae_cobb(&plan.machine, &plan.torso, &moves, 1.0).unwrap()
    };
    let prev = cobb(1.0);
    let whole = prev;
    let before = cobb(0.0);
    for target in [22.0, 23.0, 24.0, 26.0, 28.0, 30.0, 32.0, 34.0] {
        let p = plan_for_cobb(&plan.spine, &plan.machine, &plan.torso, target).unwrap();
        let after =
            scolio_studio::plan::vertebrae_cobb(&plan.machine, &plan.torso, &p.moves, 1.0).unwrap();
        // What the planner says it reaches is what the vertebrae measure.
        assert!((p.cobb_deg - after).abs() < 1e-9, "{target}");
        if p.meets_target {
            assert!((after - target).abs() <= 0.05, "{target}: {after}");
        } else {
            // Refused: what it gives instead is the whole straightening, which misses it.
            assert!((after - target).abs() > 0.05, "{target} refused at {after}");
            assert!((after - whole).abs() < 1e-6, "{target}: {after} vs {whole}");
            // Between the angles the straightening passes through, it names the jump across
            // the target; and it is a jump: no step of the straightening 10 times finer than
            // the planner's (the angle moves by about 0.002 deg per step between jumps) meets it
            // to the planner's 0.05 deg.
            if whole < target && target < before {
                let (a, b) = p.gap.unwrap_or_else(|| panic!("{target}: no gap named"));
                assert!(a > target && target > b, "{target}: gap {a} .. {b}");
                let near = (0..=4000)
                    .map(|i| cobb(i as f64 / 4000.0))
                    .any(|c| (c - target).abs() <= 0.05);
                assert!(!near, "{target}: the straightening does come near it");
            }
        }
        eprintln!("target {target}: {after:.2} deg, met {}", p.meets_target);
    }
}

/// The studio's preview of an edit (`Depth::Preview`): everything of the full check but the
/// closed loops, so its inverse dynamics, Cobb angles, moves and feasible fraction are the full
/// check's exactly, no session has a closed loop, and its verdict is never stricter than the
/// full one (the closed loops only add limits). A check asked to stop (a newer edit) runs no
/// closed loop either.
#[test]
fn a_preview_is_the_full_check_without_the_closed_loops() {
    use scolio_studio::plan::check::{Depth, check, check_at};
    let dir = scratch("preview");
    let (_, plan) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 28.0", "")).unwrap();
    let full = check(&plan).unwrap();
    let preview = check_at(&plan, Depth::Preview, &|| true).unwrap();
    let stopped = check_at(&plan, Depth::Full, &|| false).unwrap();
    assert_eq!(full.depth, Depth::Full);
    for p in [&preview, &stopped] {
        assert_eq!(p.depth, Depth::Preview);
        assert_eq!(p.moves, full.moves);
        assert_eq!(p.feasible_fraction, full.feasible_fraction);
        assert!(
            !full.feasible || p.feasible,
            "a preview stricter than the full check"
        );
        for (a, b) in p.sessions.iter().zip(&full.sessions) {
            assert!(a.closed_loop.is_none() && b.closed_loop.is_some());
            assert_eq!(a.cobb_deg, b.cobb_deg);
            assert_eq!(a.inverse_dynamics, b.inverse_dynamics);
        }
    }
    // Where the full check fails on the inverse dynamics, so does the preview, at the same place.
    if full
        .first_violation
        .as_ref()
        .is_some_and(|v| v.by == "inverse dynamics")
    {
        assert_eq!(preview.first_violation, full.first_violation);
    }
}

/// The studio's checker keeps what an edit did not change (`CheckCache`): each edit's check,
/// reusing the one before, is the check of the edited plan made from nothing (the same JSON),
/// and computes only what the edit touched: the same plan nothing; one session's hold that
/// session's inverse dynamics and closed loop; a limit neither (a peak does not depend on its
/// limit); the controllers' seed every closed loop and no inverse dynamics; another target the
/// planner and everything. Checked once: with the kept analyses never looked up, the same plan
/// checked again re-runs all three and this fails.
#[test]
fn a_check_reusing_the_last_one_is_the_plain_check_and_runs_only_what_changed() {
    use scolio_studio::plan::check::{CheckCache, Computed, Depth, check, check_with};
    let dir = scratch("cache");
    let (_, mut plan) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 28.0", "")).unwrap();
    plan.sessions.insert(
        0,
        scolio_studio::plan::Session {
            fraction: 0.3,
            ..plan.sessions[0]
        },
    );
    let mut cache = CheckCache::default();
    let mut step = |plan: &scolio_studio::plan::Plan, what: &str| {
        let kept = check_with(plan, Depth::Full, &|| true, &mut cache).unwrap();
        let fresh = check(plan).unwrap();
        assert_eq!(kept.depth, Depth::Full, "{what}");
        assert_eq!(
            serde_json::to_value(&kept).unwrap(),
            serde_json::to_value(&fresh).unwrap(),
            "{what}: the kept check differs from the plain one"
        );
        let c = cache.computed();
        eprintln!("{what}: {c:?}");
        (c, fresh)
    };
    let all = |fraction| Computed {
        planner: true,
        analyses: 3,
        closed_loops: 3,
        fraction,
    };
    let (first, fresh) = step(&plan, "first");
    let bisects = fresh.feasible_fraction < 1.0;
    assert_eq!(first, all(bisects));
    let (again, _) = step(&plan, "again");
    assert_eq!(again, Computed::default());
    plan.sessions[1].hold_s += 0.5;
    let (c, _) = step(&plan, "one session's hold");
    assert_eq!((c.planner, c.analyses, c.closed_loops), (false, 1, 1));
    plan.limits.contact_n = 40.0;
    let (c, fresh) = step(&plan, "the pad limit");
    assert_eq!((c.planner, c.analyses, c.closed_loops), (false, 0, 0));
    assert!(
        fresh
            .sessions
            .iter()
            .all(|s| s.inverse_dynamics[2].allowed == 40.0)
    );
    plan.control.run.seed += 1;
    let (c, _) = step(&plan, "the seed");
    assert_eq!((c.planner, c.analyses, c.closed_loops), (false, 0, 3));
    plan.target = scolio_studio::plan::Target::Cobb(27.0);
    let (c, _) = step(&plan, "the target");
    assert_eq!((c.planner, c.analyses, c.closed_loops), (true, 3, 3));
}

/// A plan's closed loops hold the plant's mass matrix over each 1 ms RK4 step (the default,
/// `control.mass_matrix = "once-per-step"`: a quarter less work per tick). Against the classical
/// RK4 that makes it at every stage, on the shipped patient's first and last sessions, every
/// closed-loop peak agrees to 1e-5 of its limit (0.9 mN of 90 N, 0.7 mN of 70 N, 0.5 um of
/// 50 mm: under a hundredth of the 0.1 N or 0.1 mm the report prints; seen: 4e-5 N, 1e-5 mm)
/// and the tracking error to 1e-5 mm. It is not the same run: some peak differs, so the setting
/// reaches the plant. Checked once each: with the setting not passed to the plan's run request,
/// the runs are the same and this fails; with the held factor made 1 mm away from the step's
/// start (a stale one), the actuator force is 2.2 mN off and this fails.
#[test]
fn the_checks_held_mass_matrix_gives_the_classical_closed_loops_peaks() {
    use scolio_studio::plan::MassMatrixUpdate;
    use scolio_studio::plan::check::{closed_loop, resolve_moves, trajectory_of};
    let dir = scratch("mass");
    let (_, p) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "")).unwrap();
    assert_eq!(p.control.mass_update, MassMatrixUpdate::OncePerStep);
    let m = resolve_moves(&p).unwrap();
    let mut classical = p.clone();
    classical.control.mass_update = MassMatrixUpdate::EveryStage;
    let mut differs = false;
    for i in [0, p.sessions.len() - 1] {
        let t = trajectory_of(&p, &m, &p.sessions[i]).unwrap();
        let s = &p.sessions[i];
        let (held, every) = (closed_loop(&p, &t, s, i), closed_loop(&classical, &t, s, i));
        assert!(held.stopped.is_none() && every.stopped.is_none());
        for (a, b) in held.limits.iter().zip(&every.limits) {
            eprintln!(
                "session {}: {} {:.6} vs {:.6} {}",
                i + 1,
                a.name,
                a.peak,
                b.peak,
                a.unit
            );
            assert!(b.peak > 0.0);
            assert!(
                (a.peak - b.peak).abs() <= 1e-5 * b.allowed,
                "session {}: {}",
                i + 1,
                a.name
            );
            differs |= a.peak != b.peak;
        }
        for (a, b) in held.rms_error_mm.iter().zip(&every.rms_error_mm) {
            assert!((a - b).abs() <= 1e-5, "tracking {a} vs {b} mm");
        }
    }
    assert!(differs, "the held mass matrix gave the same run");
}

/// A plan's check can run its closed loops under the rings' variable impedance (`vic`): the
/// plan file names it, the check runs both sessions to their end (the stroke floor keeps the
/// yield inside the strokes, the probe is part of the session) and the report names it. (On
/// this plan every pad stays under the band's 20 N, so the band cannot be reached and VIC holds
/// the pose at its stiffest: its peaks are above MRAIC's, 9.5 and 14.8 N on the pads against
/// 6.6 and 12.7; docs/plans.md.)
#[test]
fn a_plans_closed_loop_runs_under_the_rings_variable_impedance() {
    use scolio_studio::plan::check::{closed_loop, resolve_moves, trajectory_of};
    let dir = scratch("vic");
    let (_, p) = load_plan(&shipped_plan(
        &dir,
        "[target]\ncobb_deg = 25.0",
        "[control]\ncontroller = \"vic\"",
    ))
    .unwrap();
    assert_eq!(p.control.name(), "vic");
    let m = resolve_moves(&p).unwrap();
    let mut mraic = p.clone();
    mraic.control.run.controller = scolio_studio::sim::request::ControllerKind::MRAIC;
    for i in 0..p.sessions.len() {
        let t = trajectory_of(&p, &m, &p.sessions[i]).unwrap();
        let s = &p.sessions[i];
        let (v, a) = (closed_loop(&p, &t, s, i), closed_loop(&mraic, &t, s, i));
        eprintln!(
            "session {}: vic {:?} rms {:?} | mraic {:?} rms {:?}",
            i + 1,
            v.limits.each_ref().map(|l| l.peak),
            v.rms_error_mm,
            a.limits.each_ref().map(|l| l.peak),
            a.rms_error_mm
        );
        assert!(v.stopped.is_none(), "session {}: {:?}", i + 1, v.stopped);
        assert!(v.limits.iter().all(|l| l.peak > 0.0 && l.peak < l.allowed));
    }
}

/// The limits at the hold (issue 28): each pad's pressure, the kyphosis' change and C7's offset
/// are checked limits, stricter per plan and never looser. Independent check of the pressure:
/// the report's pad forces over the torso file's pad area (40 cm^2), unit by unit (N / m^2 /
/// 1000 = kPa), and the pressure-time as pressure times the hold (1 s here). Mechanism: with
/// the hold's limits left out of the verdict (`first_in` not consulting `hold_limits`), the plan
/// with half the pressure limit is feasible and the second part fails (checked once).
#[test]
fn the_pads_pressure_at_the_hold_is_a_checked_limit_naming_the_pad() {
    let json = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap()
    };
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let dir = scratch("pressure");
    let plan = shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "");
    check_exits(&plan, &dir, 0);
    let report = json(&dir);
    let s = &report["sessions"][1];
    let hold = &s["spine_at_hold"];
    let force = floats(&hold["pad_force_n"]);
    let pressure = floats(&hold["pad_pressure_kpa"]);
    let time = floats(&s["pressure_time_kpa_s"]);
    assert_eq!((force.len(), pressure.len(), time.len()), (18, 18, 18));
    for i in 0..18 {
        assert!(
            (force[i] / 40e-4 / 1e3 - pressure[i]).abs() < 1e-9,
            "pad {i}"
        );
        assert!((time[i] - pressure[i] * 1.0).abs() < 1e-9, "pad {i}");
    }
    let peak = pressure.iter().cloned().fold(0.0, f64::max);
    let hold_limits = s["hold_limits"].as_array().unwrap();
    let names: Vec<&str> = hold_limits
        .iter()
        .map(|l| l["limit"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["pad pressure", "kyphosis change", "C7 offset"]);
    assert!((hold_limits[0]["peak"].as_f64().unwrap() - peak).abs() < 1e-9);
    assert_eq!(hold_limits[0]["allowed"], 124.0);
    assert!(
        (hold_limits[2]["peak"].as_f64().unwrap() - hold["c7_offset_mm"].as_f64().unwrap().abs())
            .abs()
            < 1e-9
    );
    assert!(peak > 1.0, "the pads press at the hold: {peak} kPa");

    // Half the peak: the plan passes the pressure limit at the hold, at a named pad.
    let strict = scratch("pressure-strict");
    let plan = shipped_plan(
        &strict,
        "[target]\ncobb_deg = 25.0",
        &format!("[limits]\npressure_kpa = {}", peak / 2.0),
    );
    let text = check_exits(&plan, &strict, 3);
    let v = &json(&strict)["first_violation"];
    assert_eq!(v["limit"], "pad pressure", "{text}");
    assert_eq!(v["by"], "at the hold");
    assert!(v["at"].as_str().unwrap().contains(" pad "), "{v}");
    assert!(v["value"].as_f64().unwrap() > peak / 2.0);

    // A looser limit than the default is refused with its key.
    let loose = scratch("pressure-loose");
    let plan = shipped_plan(
        &loose,
        "[target]\ncobb_deg = 25.0",
        "[limits]\npressure_kpa = 200",
    );
    let out = scolio(
        &["plan", "check", plan.to_str().unwrap(), "--out-dir", "out"],
        &loose,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("limits.pressure_kpa"), "{err}");
}

/// Each session's closed loop reports where it has the rings and the vertebrae at the end of
/// the hold, from the run's own torso state (issue 28: the vertebrae where the closed loop's
/// torso puts them). Independent check: the static equilibrium of the whole chain with the
/// rings held where that tick of the same run has them (the levels settle far faster than the
/// hold: 0.3 mm is about twice the largest gap measured). And the plan's claim at the hold:
/// MRAIC's adaptation keeps the rings near their targets (its c^ integrates the error; 1.7 mm
/// at T7 after a 1 s hold), so its vertebrae's Cobb angle is within 0.5 deg of the static one
/// at the planned poses (0.22 measured). Mechanism: `at_hold` from the levels at rest (the
/// torso state dropped) reads 35.0 deg and puts the driven vertebrae 2-12 mm from the
/// equilibrium: the test fails (checked once).
#[test]
fn the_closed_loop_reports_the_vertebrae_where_its_torso_is_at_the_hold() {
    use scolio_studio::model::pose::Pose;
    use scolio_studio::plan::check::{closed_loop, resolve_moves, session_request, trajectory_of};
    let dir = scratch("closed-hold");
    let (_, p) = load_plan(&shipped_plan(&dir, "[target]\ncobb_deg = 25.0", "")).unwrap();
    let m = resolve_moves(&p).unwrap();
    let s = *p.sessions.last().unwrap();
    let t = trajectory_of(&p, &m, &s).unwrap();
    let statics = scolio_studio::plan::spine_at_hold(&p, &m, s.fraction).unwrap();
    let h = closed_loop(&p, &t, &s, 1)
        .at_hold
        .expect("the run reaches its hold");
    eprintln!("at the hold: {h:?}; static Cobb {:.2}", statics.cobb_deg);
    assert!((h.t_s - (s.ramp_s + s.hold_s)).abs() < 1.5e-3);
    assert!((h.cobb_deg - statics.cobb_deg).abs() < 0.5, "{h:?}");
    // The same run, kept: its tick at the hold, and the chain's equilibrium there.
    let run = scolio_studio::sim::machine_runs::run_machine_on(
        &p.machine,
        Some(&p.torso),
        &session_request(&p),
        "again".into(),
        t,
    )
    .unwrap();
    let tick = run
        .result
        .samples
        .iter()
        .find(|x| (x.t - h.t_s).abs() < 1e-9)
        .unwrap();
    let rings = p.machine.ring_poses(&std::array::from_fn(|k| {
        Pose::from_xyz_angles(&tick.sgp[k].chi)
    }));
    let eq = p
        .torso
        .chain_equilibrium(&[rings[1], rings[2], rings[3]])
        .unwrap();
    let driven = p.torso.chain().driven();
    for (k, (node, at)) in driven.iter().zip(h.vertebrae_coronal_mm).enumerate() {
        let statics_mm = eq.nodes[*node][1] * 1e3;
        assert!(
            (at - statics_mm).abs() < 0.3,
            "level {k}: closed loop {at:.2} mm, static {statics_mm:.2} mm"
        );
    }
}

/// IC's yield compensation (issue 28: the exoskeleton delivers the planned ring poses against
/// the torso's load). IC realises Kd e = F_e at rest (eq 22, the model exact): it yields by
/// F_e / Kd. With the planned wrench F_p (the torso's static equilibrium at the planned poses,
/// `PlannedWrench`) it realises Kd e = F_e - F_p. Independent check: the change of SGP2's
/// steady error between the two runs (same seed, same noise) is the change eq 22 predicts from
/// each run's own wrench and F_p: de = (dF_e - F_p) / Kd on x and y (the pads' plane), to 30 %
/// of the coronal yield F_p,y / Kd,y (the rest: the controllers' 30 % perturbed models, the same
/// in both runs, coupling the axes). Mechanism: with F_p dropped from IC's law the two runs are
/// the same and de = 0, 0.47 mm from the prediction on y: the test fails (checked once). What
/// it does not do on the shipped patient: bring the rings within 1 mm, since IC's error there is
/// its perturbed model's (2.6 mm axial sag at T7, docs/model.md "Delivering the planned pose").
#[test]
fn ic_with_the_planned_wrench_yields_by_the_departure_from_the_plan_only() {
    use scolio_studio::plan::check::{resolve_moves, session_request, trajectory_of};
    use scolio_studio::sim::machine_loop::PlannedWrench;
    use scolio_studio::sim::machine_runs::run_machine_on;
    let dir = scratch("yield");
    let (_, mut p) = load_plan(&shipped_plan(
        &dir,
        "[target]\ncobb_deg = 25.0",
        "[control]\ncontroller = \"ic\"",
    ))
    .unwrap();
    let m = resolve_moves(&p).unwrap();
    let s = *p.sessions.last().unwrap();
    let t = trajectory_of(&p, &m, &s).unwrap();
    let hold_end = s.ramp_s + s.hold_s;
    // The mean over the hold's last 0.3 s of SGP2's error, true wrench and gain.
    let steady = |p: &scolio_studio::plan::Plan| {
        let run = run_machine_on(
            &p.machine,
            Some(&p.torso),
            &session_request(p),
            "yield".into(),
            t.clone(),
        )
        .unwrap();
        let tail: Vec<_> = run
            .result
            .samples
            .iter()
            .filter(|x| x.t > hold_end - 0.3 && x.t <= hold_end)
            .map(|x| x.sgp[1])
            .collect();
        let n = tail.len() as f64;
        let mean = |f: &dyn Fn(&scolio_studio::sim::closed_loop::Sample) -> f64| {
            tail.iter().map(f).sum::<f64>() / n
        };
        (
            [mean(&|x| x.e[0]), mean(&|x| x.e[1])],
            [mean(&|x| x.fe[0]), mean(&|x| x.fe[1])],
            [tail[0].kd[0], tail[0].kd[1]],
        )
    };
    p.control.yield_compensation = false;
    let (e0, f0, kd) = steady(&p);
    p.control.yield_compensation = true;
    let (e1, f1, _) = steady(&p);
    let planned = PlannedWrench::along(&p.machine, &p.torso, &t, t.duration())
        .unwrap()
        .at(hold_end)[1];
    let mut gaps = Vec::new();
    for j in 0..2 {
        let predicted = (f1[j] - f0[j] - planned[j]) / kd[j];
        let shift = e1[j] - e0[j];
        eprintln!(
            "axis {j}: F_p {:.2} N, Kd {:.0} N/m, de {:.3} mm, predicted {:.3} mm",
            planned[j],
            kd[j],
            shift * 1e3,
            predicted * 1e3
        );
        gaps.push((shift - predicted).abs());
    }
    // The bound: 30 % of the coronal yield removed, F_p,y / Kd,y (0.47 mm); the perturbed models
    // couple the axes by 0.04 (x) and 0.11 mm (y) on this seed.
    let bound = 0.3 * planned[1].abs() / kd[1];
    assert!(gaps.iter().all(|g| *g < bound), "{gaps:?} against {bound}");
    assert!(
        planned[1].abs() > 10.0,
        "the T7 ring pushes coronally: {planned:?}"
    );
}

/// A patient who starts decompensated (the double-curve synthetic patient: C7 30.0 mm from
/// S1's line before any correction) is held to their own C7 offset, not refused for where they
/// start: the plan to 25 deg improves the balance to 19.5 mm and is feasible. The mechanism is
/// the allowed offset, the larger of the limit and the patient's own: with the plain 20 mm the
/// same plan is not feasible at session 1 (26.9 mm against 20, checked once).
#[test]
fn a_decompensated_patient_is_held_to_their_own_c7_offset_not_refused_for_it() {
    let dir = scratch("c7-decompensated");
    let scans = Path::new(env!("CARGO_MANIFEST_DIR")).join("scans");
    let plan = dir.join("double.toml");
    let out = scolio(
        &[
            "plan",
            "new",
            "--scan",
            scans.join("synthetic_double_curve.ply").to_str().unwrap(),
            "--landmarks",
            scans
                .join("synthetic_double_curve.landmarks.json")
                .to_str()
                .unwrap(),
            "--target-cobb",
            "25",
            "--out",
            plan.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let check = dir.join("check");
    let out = scolio(
        &[
            "plan",
            "check",
            plan.to_str().unwrap(),
            "--out-dir",
            check.to_str().unwrap(),
        ],
        &dir,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(check.join("report.json")).unwrap()).unwrap();
    let before = scolio_studio::io::landmarks::load_landmarks(
        &scans.join("synthetic_double_curve.landmarks.json"),
    )
    .unwrap()
    .spine
    .c7_offset()
        * 1e3;
    assert!(before.abs() > 25.0, "the patient starts at {before} mm");
    let sessions = report["sessions"].as_array().unwrap();
    for s in sessions {
        let c7 = &s["hold_limits"][2];
        assert_eq!(c7["limit"], "C7 offset");
        assert!((c7["allowed"].as_f64().unwrap() - before.abs()).abs() < 1e-9);
        assert!(c7["peak"].as_f64().unwrap() < before.abs());
    }
    let last = sessions.last().unwrap()["spine_at_hold"]["c7_offset_mm"]
        .as_f64()
        .unwrap();
    assert!(
        last.abs() < 20.0,
        "the correction rebalances C7 to {last} mm"
    );
}
