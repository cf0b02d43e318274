//! Sweeps (docs/sweeps.md): the same spec gives the same rows however it is sharded or
//! threaded; merge refuses what is not one sweep; a bad file names its line and key; a run
//! that diverges is a row with its reason; Latin-hypercube strata are each used once; the
//! varied parameters reach the runs; and the paper's run-B claims on 64 seeds, judged against
//! the shares the 1000-seed sweep gives (docs/results.md, "The claims over 1000 seeds").

mod common;

use scolio_studio::sweep::file::parse_sweep;
use scolio_studio::sweep::report::report;
use scolio_studio::sweep::table::{Table, merge, read_table};
use scolio_studio::sweep::{Shard, Sweep, Value, run};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("scolio-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn sweep(text: &str) -> Sweep {
    parse_sweep(text, Path::new("test.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn run_to(s: &Sweep, name: &str, shard: Shard, threads: usize) -> PathBuf {
    let out = tmp(name);
    run(s, &out, shard, threads, &mut |_, _| {}).unwrap();
    out
}

const LHS: &str = r#"
format = 1
name = "lhs"
[base]
run = "B"
controller = "mraic"
stop_at_contact_limit = false
[sampling]
method = "latin-hypercube"
points = 10
seed = 3
[[vary]]
parameter = "seed"
from = 5
count = 2
[[vary]]
parameter = "b0_x"
range = [20000.0, 60000.0]
log = true
[[vary]]
parameter = "noise_scale"
range = [0.0, 2.0]
[[vary]]
parameter = "controller"
values = ["ic", "mraic"]
"#;

fn same_rows(a: &Table, b: &Table) {
    assert_eq!(a.columns, b.columns);
    assert_eq!(a.rows(), b.rows());
    assert_eq!(a.values, b.values, "the rows differ");
}

#[test]
fn the_same_spec_gives_the_same_rows_however_it_is_sharded_or_threaded() {
    let s = sweep(LHS);
    assert_eq!(s.total_runs(), 20);
    let whole = run_to(&s, "whole.parquet", Shard::ALL, 1);
    let parts: Vec<PathBuf> = (1..=3)
        .map(|k| run_to(&s, &format!("part{k}.parquet"), Shard { k, n: 3 }, 2))
        .collect();
    // Any order of the parts.
    let merged = tmp("merged.parquet");
    let reversed: Vec<PathBuf> = parts.iter().rev().cloned().collect();
    let meta = merge(&reversed, &merged, false).unwrap();
    assert!(meta.complete(), "{meta:?}");
    let (a, b) = (read_table(&whole).unwrap(), read_table(&merged).unwrap());
    same_rows(&a, &b);
    // The rows are the runs in order, with the parameters of Sweep::point.
    let run = a.column("run").unwrap();
    for i in 0..a.rows() {
        assert_eq!(run.number(i), Some(i as f64));
        let p = s.point(i as u64);
        let Value::Number(b0) = p[1] else { panic!() };
        assert_eq!(a.column("b0_x").unwrap().number(i), Some(b0));
    }
    // A part twice, a part missing, a part of another spec: refused, naming why.
    let dup = merge(
        &[parts[0].clone(), parts[0].clone()],
        &tmp("dup.parquet"),
        false,
    );
    assert!(dup.unwrap_err().contains("both hold runs"));
    let gap = merge(&parts[..2], &tmp("gap.parquet"), false).unwrap_err();
    assert!(gap.contains("in none of the parts"), "{gap}");
    let partial = merge(&parts[..2], &tmp("partial.parquet"), true).unwrap();
    assert!(!partial.complete() && partial.rows < 20);
    let other = sweep(&LHS.replace("seed = 3", "seed = 4"));
    let foreign = run_to(&other, "foreign.parquet", Shard { k: 3, n: 3 }, 2);
    let e = merge(
        &[parts[0].clone(), parts[1].clone(), foreign],
        &tmp("f.parquet"),
        false,
    )
    .unwrap_err();
    assert!(e.contains("another sweep spec"), "{e}");
}

#[test]
fn latin_hypercube_uses_each_stratum_of_each_dimension_once() {
    let s = sweep(&LHS.replace("points = 10", "points = 97"));
    let n = 97u64;
    for (j, (lo, hi)) in [(1usize, (20000f64, 60000f64)), (2, (0.0, 2.0))] {
        let mut seen = vec![false; n as usize];
        for p in 0..n {
            // Seeds are crossed with the design (2 runs a design point; the controller is
            // sampled like the numbers): take the first.
            let Value::Number(x) = s.point(p * 2)[j] else {
                panic!()
            };
            let u = if j == 1 {
                (x.ln() - lo.ln()) / (hi.ln() - lo.ln())
            } else {
                (x - lo) / (hi - lo)
            };
            let stratum = (u * n as f64).floor() as usize;
            assert!(!seen[stratum], "dimension {j}: stratum {stratum} twice");
            seen[stratum] = true;
        }
    }
}

#[test]
fn a_sweep_file_with_a_mistake_names_its_line_and_key() {
    let cases: [(&str, &str, &str); 9] = [
        ("format = 1", "format = 2", "format"),
        (
            "parameter = \"b0_x\"",
            "parameter = \"b0_q\"",
            "vary[1].parameter",
        ),
        (
            "range = [20000.0, 60000.0]",
            "range = [60000.0, 20000.0]",
            "vary[1].range",
        ),
        (
            "method = \"latin-hypercube\"",
            "method = \"sobol\"",
            "sampling.method",
        ),
        ("points = 10", "points = 0", "sampling.points"),
        (
            "values = [\"ic\", \"mraic\"]",
            "values = [\"pid\"]",
            "vary[3].values[0]",
        ),
        ("run = \"B\"", "run = \"B\"\nmachine = \"M\"", "base"),
        ("from = 5", "from = -1", "vary[0].from"),
        ("run = \"B\"", "run = \"B\"\nsession = 2", "base.session"),
    ];
    for (from, to, key) in cases {
        let text = LHS.replacen(from, to, 1);
        assert_ne!(text, LHS, "{from}");
        let e = parse_sweep(&text, Path::new("bad.toml")).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.key.as_deref(), Some(key), "{shown}");
        assert!(shown.starts_with("bad.toml"), "{shown}");
        if key != "base" {
            assert!(e.line.is_some(), "{shown}");
        }
    }
    // A grid range needs its steps; an offset needs the plane.
    let grid = "format = 1\nname = \"g\"\n[base]\nrun = \"B\"\n[[vary]]\nparameter = \"kd_x\"\nrange = [1.0, 2.0]\n";
    let e = parse_sweep(grid, Path::new("g.toml")).unwrap_err();
    assert_eq!((e.key.as_deref(), e.line), (Some("vary[0].steps"), Some(7)));
    let offset = "format = 1\nname = \"o\"\n[base]\nrun = \"D\"\n[[vary]]\nparameter = \"contact_offset_mm\"\nvalues = [1.0]\n";
    let e = parse_sweep(offset, Path::new("o.toml")).unwrap_err();
    assert!(e.message.contains("plane"), "{e}");
    assert_eq!(e.line, Some(6));
}

#[test]
fn a_run_that_diverges_is_a_row_with_its_reason_and_the_others_run_on() {
    // b0 = -40000 1/s^2 on x: MRAIC's feedback pushes the error away; the platform leaves
    // its workspace and the run stops (stroke end or the model's singularity).
    let s = sweep(
        "format = 1\nname = \"d\"\n[base]\nrun = \"B\"\ncontroller = \"mraic\"\n[[vary]]\nparameter = \"b0_x\"\nvalues = [40000.0, -40000.0]\n",
    );
    let t = read_table(&run_to(&s, "diverge.parquet", Shard::ALL, 2)).unwrap();
    let stopped = t.column("stopped").unwrap();
    assert_eq!(stopped.number(0), Some(0.0));
    assert_eq!(stopped.number(1), Some(1.0));
    let kind = t.column("stop_kind").unwrap().text(1).unwrap();
    assert!(
        ["stroke_end", "dynamics", "control"].contains(&kind),
        "{kind}"
    );
    let reason = t.column("stop_reason").unwrap().text(1).unwrap();
    assert!(reason.contains("t = "), "{reason}");
    let at = t.column("stop_time_s").unwrap().number(1).unwrap();
    assert!(at > 0.0 && at < 2.0);
    // The stopped run keeps the metrics of its samples up to the stop.
    assert!(t.column("ticks").unwrap().number(1).unwrap() < 2001.0);
    assert!(
        t.column("peak_actuator_force_n")
            .unwrap()
            .number(1)
            .is_some()
    );
    // A value the controller refuses at run time is a row too, not a failed sweep: Am has
    // its range (checked at load, so it cannot reach a run here; the load names it).
    let e = parse_sweep(
        "format = 1\nname = \"r\"\n[base]\nrun = \"B\"\n[[vary]]\nparameter = \"am_x\"\nvalues = [200.0, -1.0]\n",
        Path::new("r.toml"),
    )
    .unwrap_err();
    assert!(e.message.contains("am_x = -1"), "{e}");
}

#[test]
fn the_varied_torso_contact_and_model_error_reach_the_runs() {
    // Each parameter moves what physics says it must: a plane 2 mm farther is met later; a
    // stiffer contact pushes back harder; no noise and no model error track better.
    let s = sweep(
        r#"format = 1
name = "reach"
[base]
run = "B"
controller = "ic"
stop_at_contact_limit = false
[[vary]]
parameter = "contact_offset_mm"
values = [0.0, 2.0]
[[vary]]
parameter = "torso_stiffness_scale"
values = [1.0, 2.0]
[[vary]]
parameter = "perturbation"
values = [0.3, 0.0]
"#,
    );
    let t = read_table(&run_to(&s, "reach.parquet", Shard::ALL, 2)).unwrap();
    let v = |name: &str, i: usize| t.column(name).unwrap().number(i).unwrap();
    // Rows: offset (slowest), stiffness, perturbation (fastest).
    assert!(v("contact_time_s", 4) > v("contact_time_s", 0) + 0.02);
    assert!(v("peak_contact_force_n", 2) > 1.3 * v("peak_contact_force_n", 0));
    let rms = |i: usize| v("rms_before_x", i).hypot(v("rms_before_z", i));
    assert!(rms(1) < rms(0), "exact model {} vs 30 % {}", rms(1), rms(0));
    // The systematic form: every mass of the controller's model 30 % heavier.
    use scolio_studio::io::sgp_toml::paper_sgp2;
    use scolio_studio::sim::perturb::{Perturbation, PerturbationForm, perturb_model};
    let truth = paper_sgp2();
    let m = perturb_model(
        &truth,
        &Perturbation {
            kinematic: 0.0,
            inertial: 0.3,
            seed: 9,
            form: PerturbationForm::Systematic,
        },
    )
    .unwrap();
    assert!((m.platform_mass / truth.platform_mass - 1.3).abs() < 1e-12);
    assert!((m.limb.piston_mass / truth.limb.piston_mass - 1.3).abs() < 1e-12);
    assert_eq!(m.base_joints, truth.base_joints);
}

/// The share of the 1000 seeds of `assets/sweeps/run_b_claims.toml` on which each claim holds
/// (docs/results.md, from `scolio sweep report`): the thresholds of the 64-seed test below.
const RUN_B_1000: [(&str, f64); 5] = [
    ("contact starts at 0.46 +- 0.02 s (both controllers)", 0.999),
    (
        "after contact MRAIC tracks better than IC on x (rms)",
        0.968,
    ),
    (
        "after contact MRAIC tracks better than IC on z (rms)",
        0.998,
    ),
    (
        "after contact MRAIC's position rms under half of IC's",
        0.986,
    ),
    ("A^ ends within 5 % of Am on every axis (figs 13-14)", 0.0),
];

/// P(X <= k) for X ~ Binomial(n, p).
fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    let mut term = (1.0 - p).powi(n as i32);
    let mut sum = term;
    for i in 0..k {
        term *= (n - i) as f64 / (i + 1) as f64 * p / (1.0 - p);
        sum += term;
    }
    sum
}

/// The paper's run-B claims on 64 seeds through the sweep and its report: each claim must
/// hold on at least as many seeds as a 64-seed draw from the 1000-seed share would give with
/// probability 0.999 (its 0.1 % binomial quantile), and never where the 1000 seeds say never.
/// The mechanism of "better after contact" is MRAIC's stiffer feedback (docs/results.md): with
/// IC 20 times stiffer (`kd x 20`, `cd x sqrt 20`, the same damping ratio) the claim on x
/// falls far below its floor (asserted here), so this test is about the controllers, not the
/// sweep's plumbing alone.
#[test]
fn run_b_claims_on_64_seeds_hold_as_often_as_the_1000_seed_sweep_says() {
    let text = std::fs::read_to_string("assets/sweeps/run_b_claims.toml")
        .unwrap()
        .replace("count = 1000", "count = 64");
    let s = parse_sweep(&text, Path::new("assets/sweeps/run_b_claims.toml")).unwrap();
    let t = read_table(&run_to(&s, "claims64.parquet", Shard::ALL, 0)).unwrap();
    let r = report(&t);
    assert_eq!(r.claims_pairs, 64);
    for (what, p) in RUN_B_1000 {
        let c = r.claims.iter().find(|c| c.what == what).expect(what);
        let n = c.of;
        if p == 0.0 {
            assert_eq!(c.count, 0, "{what}");
            continue;
        }
        let mut floor = 0;
        while binomial_cdf(floor, n, p) < 1e-3 {
            floor += 1;
        }
        assert!(
            c.count >= floor,
            "{what}: {}/{n} seeds, the 1000-seed share {p} gives at least {floor}",
            c.count
        );
        eprintln!("{what}: {}/{n} (at least {floor})", c.count);
    }
    // The mutation: IC 20 times stiffer, on the same seeds, against the same MRAIC rows.
    let mut stiff = String::from(
        "format = 1\nname = \"stiff IC\"\n[base]\nrun = \"B\"\ncontroller = \"ic\"\nstop_at_contact_limit = false\n[base.gains]\n",
    );
    for a in ["x", "y", "z"] {
        stiff += &format!(
            "kd_{a} = {}\ncd_{a} = {}\n",
            40000.0 * 20.0,
            400.0 * 20f64.sqrt()
        );
    }
    stiff += "[[vary]]\nparameter = \"seed\"\nfrom = 1\ncount = 64\n";
    let st = read_table(&run_to(&sweep(&stiff), "stiff64.parquet", Shard::ALL, 0)).unwrap();
    let rms_x = |t: &Table, i: usize| t.column("rms_after_x").unwrap().number(i).unwrap();
    let (seed, ctl) = (t.column("seed").unwrap(), t.column("controller").unwrap());
    let better = (0..t.rows())
        .filter(|&i| ctl.text(i) == Some("mraic"))
        .filter(|&i| {
            let k = seed.number(i).unwrap() as usize - 1;
            rms_x(&t, i) < rms_x(&st, k)
        })
        .count();
    assert!(
        better < 32,
        "MRAIC better on x than a 20x stiffer IC on {better}/64 seeds"
    );
    eprintln!("against a 20x stiffer IC, MRAIC better on x on {better}/64 seeds");
}

/// The command line as a cluster uses it: docs/slurm/sweep.sbatch run as Slurm runs an array
/// task (its environment), three tasks, then `scolio sweep merge` and `scolio sweep report`;
/// the merged table is the one-machine table.
#[test]
fn the_slurm_script_shards_and_the_command_line_merges_and_reports() {
    let dir = tmp("cluster");
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("spec.toml");
    std::fs::write(&spec, LHS.replace("points = 10", "points = 4")).unwrap();
    let root = std::env::current_dir().unwrap();
    for k in 1..=3 {
        let out = std::process::Command::new("bash")
            .arg(root.join("docs/slurm/sweep.sbatch"))
            .arg("spec.toml")
            .current_dir(&dir)
            .env("SCOLIO", env!("CARGO_BIN_EXE_scolio"))
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_ARRAY_TASK_MIN", "1")
            .env("SLURM_ARRAY_TASK_MAX", "3")
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let mut parts: Vec<String> = std::fs::read_dir(dir.join("parts"))
        .unwrap()
        .map(|e| e.unwrap().path().to_string_lossy().into_owned())
        .filter(|p| p.ends_with(".parquet"))
        .collect();
    parts.sort();
    assert_eq!(parts.len(), 3);
    let mut args = vec!["sweep", "merge"];
    args.extend(parts.iter().map(String::as_str));
    args.extend(["--out", "all.parquet"]);
    let out = common::scolio_in(&args, &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let whole = common::scolio_in(
        &["sweep", "spec.toml", "--out", "one.parquet", "--quiet"],
        &dir,
    );
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    same_rows(
        &read_table(&dir.join("all.parquet")).unwrap(),
        &read_table(&dir.join("one.parquet")).unwrap(),
    );
    let rep = common::scolio_in(
        &["sweep", "report", "all.parquet", "--out-dir", "rep"],
        &dir,
    );
    assert!(
        rep.status.success(),
        "{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rep/report.json")).unwrap())
            .unwrap();
    assert_eq!(json["runs"], 8);
    assert_eq!(json["complete"], true);
    // b0_x and noise_scale vary: each metric ranks them.
    assert!(json["importance"].as_array().unwrap().len() > 10);
    // A bad spec through the command line: exit 1, the file and line named, no table.
    std::fs::write(
        dir.join("bad.toml"),
        LHS.replace("points = 10", "points = -3"),
    )
    .unwrap();
    let bad = common::scolio_in(&["sweep", "bad.toml", "--out", "bad.parquet"], &dir);
    assert_eq!(bad.status.code(), Some(1));
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(
        msg.contains("bad.toml:") && msg.contains("sampling.points"),
        "{msg}"
    );
    assert!(!dir.join("bad.parquet").exists());
}

#[test]
fn every_shipped_sweep_reads_and_counts_its_runs() {
    let expected = [
        ("run_b_seeds.toml", 1000),
        ("run_b_10k.toml", 10_000),
        ("run_b_claims.toml", 2000),
        ("run_c_claims.toml", 2000),
        ("run_b_robustness.toml", 1024),
        ("run_m_torso.toml", 200),
        ("plan_session_torso.toml", 36),
    ];
    let mut seen = 0;
    for e in std::fs::read_dir("assets/sweeps").unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let s = scolio_studio::sweep::file::load_sweep(&path).unwrap_or_else(|e| panic!("{e}"));
        let want = expected
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("{name}: add it to this test"))
            .1;
        assert_eq!(s.total_runs(), want, "{name}");
        seen += 1;
    }
    assert_eq!(seen, expected.len());
}

/// A plan's session and a machine run as bases: the machine's columns (per SGP, the pads), and
/// the torso's stiffness reaching the coupled torso: a stiffer torso pushes back harder on the
/// pads for the same planned motion.
#[test]
fn a_plan_session_and_a_machine_run_sweep_into_machine_rows() {
    let plan = r#"format = 1
name = "plan"
[base]
plan = "../plans/shipped_25deg.toml"
session = 1
controller = "ic"
stop_at_contact_limit = false
[[vary]]
parameter = "torso_stiffness_scale"
values = [0.7, 1.3]
"#;
    let s = parse_sweep(plan, Path::new("assets/sweeps/inline.toml")).unwrap();
    assert!(s.base.label().contains("session 1"));
    let t = read_table(&run_to(&s, "plan.parquet", Shard::ALL, 2)).unwrap();
    let v = |name: &str, i: usize| t.column(name).unwrap().number(i).unwrap();
    assert_eq!(t.column("stopped").unwrap().number(0), Some(0.0));
    assert!(v("peak_pad_force_n", 1) > 1.2 * v("peak_pad_force_n", 0));
    for k in 1..=3 {
        assert!(v(&format!("sgp{k}_peak_actuator_force_n"), 0) > 0.0);
    }
    assert!(
        t.column("peak_pad")
            .unwrap()
            .text(0)
            .unwrap()
            .contains("pad")
    );
    let m = parse_sweep(
        "format = 1\nname = \"m\"\n[base]\nmachine = \"M\"\ncorrection = 0.5\n[[vary]]\nparameter = \"sgp2/kd_x\"\nvalues = [40000.0]\n",
        Path::new("m.toml"),
    );
    // MRAIC (the default) has no kd_x: refused at load, naming the value and the SGP.
    let e = m.unwrap_err();
    assert!(
        e.message.contains("SGP2") && e.message.contains("kd_x"),
        "{e}"
    );
    let m = parse_sweep(
        "format = 1\nname = \"m\"\n[base]\nmachine = \"M\"\ncorrection = 0.5\ncontroller = \"ic\"\n[[vary]]\nparameter = \"sgp2/kd_x\"\nvalues = [40000.0]\n",
        Path::new("m.toml"),
    )
    .unwrap();
    let t = read_table(&run_to(&m, "m.parquet", Shard::ALL, 1)).unwrap();
    assert_eq!(t.rows(), 1);
    assert!(t.column("sgp2_rms_after_x").unwrap().number(0).is_some());
    // The rings' variable impedance on the machine, its T7 band swept (a ring's parameter by
    // its SGP's prefix): both rows run to the end.
    let v = parse_sweep(
        "format = 1\nname = \"v\"\n[base]\nmachine = \"M\"\ncorrection = 0.8\ncontroller = \"vic\"\n[[vary]]\nparameter = \"sgp2/band_lo_n\"\nvalues = [15.0, 25.0]\n",
        Path::new("v.toml"),
    )
    .unwrap();
    let t = read_table(&run_to(&v, "v.parquet", Shard::ALL, 2)).unwrap();
    assert_eq!(t.rows(), 2);
    for i in 0..2 {
        assert_eq!(t.column("stopped").unwrap().number(i), Some(0.0));
    }
}
