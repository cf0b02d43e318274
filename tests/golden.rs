//! Golden outputs: the numbers a user gets from the front ends, held bit for bit while the
//! house is rebuilt (issue 30, "Must not change: every number").
//!
//! Each case runs the `scolio` binary as a user does and reduces what it writes to a canonical
//! text: the CSV as written; a summary's JSON without its wall time; a sweep's Parquet rows, every
//! number by its bits; a plan's report.json. The SHA-256 of that text must equal the one in
//! `tests/data/golden/NAME.sha256`, so that any change of arithmetic, however small, fails here.
//! Beside each hash is a sample of the text (`NAME.sample`, 12 lines spread over it), so that a failure
//! says which column moved and by how much: a change of arithmetic that is meant (a reordered sum)
//! is judged against the sample to 1e-12 and then re-blessed with its reason in the commit.
//!
//! `SCOLIO_BLESS_GOLDEN=1 cargo test --test golden` rewrites the files from this build; do it
//! only on main before a change, never to make a failing change pass.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

mod common;
use common::scolio_in as scolio;

/// Lines of a sample, evenly spread over the text.
const SAMPLE_LINES: usize = 12;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn golden_dir() -> PathBuf {
    root().join("tests/data/golden")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scolio-golden-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_ok(args: &[&str], dir: &Path) {
    let out = scolio(args, dir);
    assert!(
        out.status.success(),
        "scolio {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn sha256_hex(text: &str) -> String {
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn sample_of(text: &str) -> String {
    let every = (text.lines().count() / SAMPLE_LINES).max(1);
    text.lines()
        .enumerate()
        .filter(|(i, _)| i % every == 0)
        .map(|(i, l)| format!("{i}\t{l}\n"))
        .collect()
}

/// The largest relative deviation between two sample lines' numbers (fields split on commas,
/// colons, spaces and tabs), with the field's index; None when the lines have different shapes.
fn deviation(a: &str, b: &str) -> Option<(f64, usize)> {
    let split = |s: &str| -> Vec<String> {
        s.split([',', ':', ' ', '\t'])
            .filter(|f| !f.is_empty())
            .map(str::to_string)
            .collect()
    };
    let (fa, fb) = (split(a), split(b));
    if fa.len() != fb.len() {
        return None;
    }
    let mut worst = (0.0, 0);
    for (k, (x, y)) in fa.iter().zip(&fb).enumerate() {
        let parse = |s: &str| {
            s.trim_matches(|c| c == '"' || c == ']' || c == '[')
                .parse::<f64>()
        };
        match (parse(x), parse(y)) {
            (Ok(x), Ok(y)) => {
                let d = (x - y).abs() / x.abs().max(y.abs()).max(1e-300);
                let d = if x == y { 0.0 } else { d };
                if d > worst.0 {
                    worst = (d, k);
                }
            }
            _ if x != y => return None,
            _ => {}
        }
    }
    Some(worst)
}

/// Compare `text` with the golden `name`, or write it when blessing.
fn check_golden(name: &str, text: &str) {
    let dir = golden_dir();
    let (hash_path, sample_path) = (
        dir.join(format!("{name}.sha256")),
        dir.join(format!("{name}.sample")),
    );
    let hash = sha256_hex(text);
    if std::env::var_os("SCOLIO_BLESS_GOLDEN").is_some() {
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(&hash_path, format!("{hash}\n")).unwrap();
        std::fs::write(&sample_path, sample_of(text)).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&hash_path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; bless on main first (SCOLIO_BLESS_GOLDEN=1)",
            hash_path.display()
        )
    });
    if want.trim() == hash {
        return;
    }
    // Say where it moved, from the sample.
    let old = std::fs::read_to_string(&sample_path).unwrap_or_default();
    let new = sample_of(text);
    let mut report = String::new();
    let (old_lines, new_lines): (Vec<&str>, Vec<&str>) =
        (old.lines().collect(), new.lines().collect());
    if old_lines.len() != new_lines.len() {
        report += &format!(
            "sample has {} lines, was {}\n",
            new_lines.len(),
            old_lines.len()
        );
    }
    let mut worst = 0.0f64;
    for (o, n) in old_lines.iter().zip(&new_lines) {
        match deviation(o, n) {
            Some((d, k)) if d > 0.0 => {
                worst = worst.max(d);
                if report.len() < 4000 {
                    report +=
                        &format!("field {k} moved by {d:.3e} (relative):\n  was {o}\n  now {n}\n");
                }
            }
            Some(_) => {}
            None => report += &format!("shape changed:\n  was {o}\n  now {n}\n"),
        }
    }
    panic!(
        "{name}: the output changed (SHA-256 {hash}, golden {}); largest relative change in the sample {worst:.3e}\n{report}",
        want.trim()
    );
}

/// A summary's JSON without what changes from run to run (its wall time).
fn summary_canonical(path: &Path) -> String {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("wall_time_s");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    serde_json::to_string_pretty(&v).unwrap() + "\n"
}

fn simulate_case(name: &str, args: &[&str]) {
    let dir = scratch(name);
    let mut all: Vec<&str> = vec!["simulate"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", "run.csv", "--summary", "summary.json"]);
    run_ok(&all, &dir);
    check_golden(
        &format!("{name}.csv"),
        &std::fs::read_to_string(dir.join("run.csv")).unwrap(),
    );
    check_golden(
        &format!("{name}.summary"),
        &summary_canonical(&dir.join("summary.json")),
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_b_with_ic_is_unchanged() {
    simulate_case(
        "run_b_ic",
        &["--run", "B", "--controller", "ic", "--seed", "1"],
    );
}

#[test]
fn run_b_with_mraic_is_unchanged() {
    simulate_case(
        "run_b_mraic",
        &["--run", "B", "--controller", "mraic", "--seed", "1"],
    );
}

#[test]
fn run_c_with_mraic_is_unchanged() {
    simulate_case(
        "run_c_mraic",
        // Run C as published passes the 70 N contact limit: run through and reported.
        &[
            "--run",
            "C",
            "--controller",
            "mraic",
            "--seed",
            "2",
            "--contact-limit",
            "report",
        ],
    );
}

#[test]
fn run_d_with_mraic_is_unchanged() {
    simulate_case(
        "run_d_mraic",
        &["--run", "D", "--controller", "mraic", "--seed", "3"],
    );
}

#[test]
fn run_m_with_mraic_is_unchanged() {
    let machine = root().join("assets/exoskeleton/machine.toml");
    simulate_case(
        "run_m_mraic",
        &[
            "--machine",
            machine.to_str().unwrap(),
            "--run",
            "M",
            "--controller",
            "mraic",
            "--seed",
            "1",
        ],
    );
}

#[test]
fn run_m_with_the_rings_impedance_is_unchanged() {
    let machine = root().join("assets/exoskeleton/machine.toml");
    simulate_case(
        "run_m_ic_rings",
        &[
            "--machine",
            machine.to_str().unwrap(),
            "--run",
            "M",
            "--controller",
            "ic-rings",
            "--seed",
            "4",
        ],
    );
}

/// A sweep's rows, every cell by its exact value (numbers by their bits).
#[test]
fn a_sweeps_rows_are_unchanged() {
    let dir = scratch("sweep");
    let spec = "format = 1\nname = \"golden\"\n[base]\nrun = \"B\"\ncontroller = \"mraic\"\n[[vary]]\nparameter = \"seed\"\nfrom = 1\ncount = 3\n[[vary]]\nparameter = \"perturbation\"\nvalues = [0.0, 0.3]\n";
    std::fs::write(dir.join("spec.toml"), spec).unwrap();
    run_ok(
        &[
            "sweep",
            "spec.toml",
            "--out",
            "rows.parquet",
            "--threads",
            "1",
            "--quiet",
        ],
        &dir,
    );
    let plan = root().join("assets/plans/shipped_25deg.toml");
    std::fs::write(
        dir.join("machine.toml"),
        format!(
            "format = 1\nname = \"golden machine\"\n[base]\nplan = \"{}\"\nsession = 2\ncontroller = \"ic\"\nstop_at_contact_limit = false\n[[vary]]\nparameter = \"torso_stiffness_scale\"\nvalues = [0.8, 1.2]\n",
            plan.display()
        ),
    )
    .unwrap();
    run_ok(
        &[
            "sweep",
            "machine.toml",
            "--out",
            "machine.parquet",
            "--threads",
            "1",
            "--quiet",
        ],
        &dir,
    );
    for (name, file) in [
        ("sweep_run_b", "rows.parquet"),
        ("sweep_plan_session", "machine.parquet"),
    ] {
        let t = scolio_studio::sweep::table::read_table(&dir.join(file)).unwrap();
        let mut text = String::new();
        for (c, v) in t.columns.iter().zip(&t.values) {
            text += &format!("{}:", c.name);
            for i in 0..v.len() {
                match v {
                    scolio_studio::sweep::table::Values::F64(x) => match x[i] {
                        Some(x) => text += &format!(" {x:e}/{:016x}", x.to_bits()),
                        None => text += " null",
                    },
                    _ => match (v.number(i), v.text(i)) {
                        (Some(n), _) => text += &format!(" {n}"),
                        (None, Some(s)) => text += &format!(" {s:?}"),
                        (None, None) => text += " null",
                    },
                }
            }
            text += "\n";
        }
        check_golden(name, &text);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped plan's check: its report.json (the sessions' predicted vertebrae, limits and
/// verdict) and the corrected landmarks.
#[test]
fn the_shipped_plans_report_is_unchanged() {
    let dir = scratch("plan");
    let plan = root().join("assets/plans/shipped_25deg.toml");
    run_ok(
        &["plan", "check", plan.to_str().unwrap(), "--out-dir", "out"],
        &dir,
    );
    check_golden(
        "plan_shipped_report",
        &summary_canonical(&dir.join("out/report.json")),
    );
    check_golden(
        "plan_shipped_session_05",
        &std::fs::read_to_string(dir.join("out/session_05.toml")).unwrap(),
    );
    let _ = std::fs::remove_dir_all(&dir);
}
