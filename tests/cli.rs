//! The `scolio inverse-dynamics` command, run as a user runs it.

use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::bodies::inverse_dynamics_newton_euler;
use scolio_studio::model::trajectory::{PAPER_Q0, run_a};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scolio(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("scolio-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| {
            rec.unwrap()
                .iter()
                .map(|x| x.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn run_a_writes_the_documented_table() {
    let out = tmp("run_a.csv");
    let o = scolio(&[
        "inverse-dynamics",
        "--run",
        "A",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, rows) = read_csv(&out);
    let expected = "t px py pz alpha beta gamma vx vy vz wx wy wz l1 l2 l3 l4 l5 l6 tau1 tau2 tau3 tau4 tau5 tau6 fex fey fez fmx fmy fmz";
    assert_eq!(header.join(" "), expected);
    assert_eq!(rows.len(), 2001, "2 s at the default 1 ms");
    // At least 10 significant digits in every number.
    let text = std::fs::read_to_string(&out).unwrap();
    let field = text
        .lines()
        .nth(500)
        .unwrap()
        .split(',')
        .nth(20)
        .unwrap()
        .to_string();
    let mantissa = field.split('e').next().unwrap().replace(['-', '.'], "");
    assert!(mantissa.len() >= 10, "{field}");

    // Independent checks of sample t = 0.5 s: the pose of eq 47, the sagittal spring's wrench by
    // hand, and tau from the Newton-Euler formulation.
    let row = &rows[500];
    assert!((row[0] - 0.5).abs() < 1e-12);
    assert!((row[1] - (PAPER_Q0[0] - 0.01)).abs() < 1e-12);
    let (u, vx, ax) = (
        0.5f64,
        -0.02 * (6.0 * 0.5 - 6.0 * 0.25),
        -0.02 * (6.0 - 12.0 * 0.5),
    );
    assert!((row[7] - vx).abs() < 1e-12 && u > 0.0);
    let rest = scolio_studio::model::pose::Pose::from_xyz_angles(&PAPER_Q0);
    let n = rest.rotation * nalgebra::Vector3::x();
    let delta = n.x * -0.01;
    let f = 3866.5 * delta + 100.0 * n.x * vx + 0.27 * n.x * ax;
    for k in 0..3 {
        assert!(
            (row[25 + k] - f * n[k]).abs() < 1e-9,
            "fe {k}: {} vs {}",
            row[25 + k],
            f * n[k]
        );
        assert!(
            row[28 + k].abs() < 1e-12,
            "a spring at O_B exerts no moment"
        );
    }
    let sgp = paper_sgp2();
    let torso = shipped_torso("sagittal", rest).unwrap();
    let traj = run_a();
    for row in rows.iter().step_by(97) {
        let p = traj.sample(row[0]);
        let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
        let ne = inverse_dynamics_newton_euler(&sgp, &p.pose, &p.twist, &p.accel, &fe).unwrap();
        for i in 0..6 {
            assert!(
                (row[19 + i] - ne[i]).abs() < 1e-9,
                "t {} tau{}",
                row[0],
                i + 1
            );
        }
    }
}

#[test]
fn trajectory_file_with_options() {
    let out = tmp("sine.csv");
    let traj = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/trajectories/sine_fast.toml"
    );
    let o = scolio(&[
        "inverse-dynamics",
        "--trajectory",
        traj,
        "--torso",
        "six",
        "--dt",
        "0.005",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, rows) = read_csv(&out);
    assert_eq!(rows.len(), 351, "1.75 s at 5 ms");
    let o = scolio(&[
        "inverse-dynamics",
        "--trajectory",
        traj,
        "--torso",
        "none",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let (_, rows) = read_csv(&out);
    assert!(
        rows.iter().all(|r| r[25..31].iter().all(|f| *f == 0.0)),
        "no torso, no wrench"
    );
}

#[test]
fn bad_input_stops_with_a_clear_message() {
    let out = tmp("never.csv");
    let out_s = out.to_str().unwrap();
    let bad = tmp("bad.toml");
    std::fs::write(&bad, "start = [0, 0, 0.1, 0, 0, 0]\n[[segment]]\nkind = \"cubic\"\nduration = 1.0\nto = [0, 0, 0.1, 0, 0]\n").unwrap();
    let o = scolio(&[
        "inverse-dynamics",
        "--trajectory",
        bad.to_str().unwrap(),
        "--out",
        out_s,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("bad.toml:5"), "{err}");

    // 6 cm in -x leaves the 50 mm strokes.
    let far = tmp("far.toml");
    std::fs::write(&far, "start = [-0.0653, 0.0025, 0.1168, 0.0221, 0.1819, -0.0495]\n[[segment]]\nkind = \"quintic\"\nduration = 1.0\nto = [-0.1253, 0.0025, 0.1168, 0.0221, 0.1819, -0.0495]\n").unwrap();
    let o = scolio(&[
        "inverse-dynamics",
        "--trajectory",
        far.to_str().unwrap(),
        "--out",
        out_s,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("out of reach") && err.contains("limb"),
        "{err}"
    );

    let o = scolio(&[
        "inverse-dynamics",
        "--run",
        "A",
        "--dt",
        "0",
        "--out",
        out_s,
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sample period"));

    let o = scolio(&[
        "inverse-dynamics",
        "--trajectory",
        "/nonexistent/x.toml",
        "--out",
        out_s,
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/x.toml"));
    assert!(!o.status.success());
    assert!(!out.exists(), "no output file on failure");

    let o = scolio(&["inverse-dynamics", "--out", out_s]);
    assert!(!o.status.success(), "--run or --trajectory is required");
}

#[test]
fn simulate_writes_the_documented_table_and_summary() {
    let out = tmp("b_mraic.csv");
    let summary = tmp("b_mraic.json");
    let o = scolio(&[
        "simulate",
        "--run",
        "B",
        "--controller",
        "mraic",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--summary",
        summary.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, rows) = read_csv(&out);
    let ax = ["x", "y", "z", "alpha", "beta", "gamma"];
    let mut expected = vec!["t".to_string()];
    for a in ax {
        expected.push(format!("chi_d_{a}"));
        expected.push(format!("chi_{a}"));
    }
    expected.extend(["vx", "vy", "vz", "wx", "wy", "wz"].map(String::from));
    for g in ["e", "em", "fe"] {
        expected.extend(ax.map(|a| format!("{g}_{a}")));
    }
    expected.extend((1..=6).map(|i| format!("tau{i}")));
    for g in ["ahat", "bhat", "chat", "kal_md", "kal_cd", "kal_kd"] {
        expected.extend(ax.map(|a| format!("{g}_{a}")));
    }
    expected.push("contact".into());
    assert_eq!(header[..expected.len()], expected[..]);
    assert_eq!(rows.len(), 2001);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    // The summary's contact time is the CSV's first contact row.
    let c = header.iter().position(|h| h == "contact").unwrap();
    let first = rows.iter().find(|r| r[c] == 1.0).unwrap()[0];
    assert_eq!(json["contact_time_s"].as_f64().unwrap(), first);
    assert_eq!(json["steps"].as_u64().unwrap(), 2001);
    assert_eq!(json["am"][0].as_f64().unwrap(), 200.0);
    for key in [
        "error_before_contact",
        "error_after_contact",
        "max_abs_e_minus_em",
        "final_a_hat",
        "final_b_hat",
        "peak_actuator_force_n",
        "peak_contact_force_n",
        "saturations",
        "wall_time_s",
    ] {
        assert!(!json[key].is_null(), "{key}");
    }
    // Peak actuator force: the CSV's largest |tau|.
    let t0 = header.iter().position(|h| h == "tau1").unwrap();
    let peak = rows
        .iter()
        .flat_map(|r| r[t0..t0 + 6].iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    assert!((json["peak_actuator_force_n"].as_f64().unwrap() - peak).abs() < 1e-9 * peak);
}

#[test]
fn simulate_keeps_the_partial_data_of_a_run_that_stops() {
    // A trajectory 6 cm into the torso: by default the run stops when the contact force passes
    // the 70 N safety limit; told only to report it, it goes on until a limb reaches its stroke
    // end. Either way: exit 1, the message says when and why, and the CSV and the summary hold
    // every tick up to the stop.
    let far = tmp("far_sim.toml");
    std::fs::write(&far, "start = [-0.0653, 0.0025, 0.1168, 0.0221, 0.1819, -0.0495]\n[[segment]]\nkind = \"quintic\"\nduration = 1.0\nto = [-0.1253, 0.0025, 0.1168, 0.0221, 0.1819, -0.0495]\n").unwrap();
    let (out, summary) = (tmp("far.csv"), tmp("far.json"));
    let mut rows_at_stop = Vec::new();
    for (policy, cause) in [("stop", "safety limit"), ("report", "stroke")] {
        let o = scolio(&[
            "simulate",
            "--run",
            "D",
            "--trajectory",
            far.to_str().unwrap(),
            "--controller",
            "ic",
            "--dt",
            "0.001",
            "--contact-limit",
            policy,
            "--out",
            out.to_str().unwrap(),
            "--summary",
            summary.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(cause) && err.contains("t = "),
            "{policy}: {err}"
        );
        let (_, rows) = read_csv(&out);
        assert!(rows.len() > 10 && rows.len() < 1001, "{}", rows.len());
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        assert!(json["error"].as_str().unwrap().contains(cause));
        assert_eq!(json["steps"].as_u64().unwrap() as usize, rows.len());
        assert!(
            json["contact_limit_exceeded_at_s"].as_f64().unwrap() < rows.last().unwrap()[0] + 1e-12
        );
        rows_at_stop.push(rows.len());
    }
    assert!(
        rows_at_stop[0] < rows_at_stop[1],
        "the safety stop comes first: {rows_at_stop:?}"
    );
}

/// `scolio cobb` with a pose file: the Cobb angle after, and the whole output.
fn cobb_after(landmarks: &Path, moves: &Path) -> (f64, String) {
    let o = scolio(&[
        "cobb",
        "--landmarks",
        landmarks.to_str().unwrap(),
        "--pose-file",
        moves.to_str().unwrap(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let after = out
        .split("after: Cobb ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok());
    (after.unwrap_or_else(|| panic!("{out}")), out)
}

#[test]
fn synthesize_and_cobb() {
    let dir = tmp("synth");
    let o = scolio(&[
        "synthesize",
        "--cobb",
        "50",
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lm = dir.join("synthetic_right_thoracic_50deg.landmarks.json");
    assert!(dir.join("synthetic_right_thoracic_50deg.ply").exists() && lm.exists());
    let o = scolio(&["cobb", "--landmarks", lm.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("before: Cobb 50.0 deg, T4 to T11"),
        "{out}"
    );
    // Bring T7 (the apex's neighbour, 23 mm right) 12 mm towards the midline: the angle drops
    // by more than the Cobb method's 5 deg measurement error (to 42 deg).
    let moves = tmp("moves.toml");
    std::fs::write(&moves, "[T7]\ntranslation = [0.0, 0.012, 0.0]\n").unwrap();
    let (after, out) = cobb_after(&lm, &moves);
    assert!(after < 45.0, "{out}");
    // A ring turned about a centre 60 mm in front of T7 carries the vertebra sideways too:
    // rotating -0.2 rad about z moves T7 by 60 mm x sin(0.2) ~ 12 mm to the left, as above.
    let c7: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&lm).unwrap()).unwrap();
    let t7 = c7["vertebrae"]["T7"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect::<Vec<_>>();
    std::fs::write(&moves, format!("[T7]\ntranslation = [0.0, 0.0, 0.0]\nrotation = [0.0, 0.0, -0.2]\ncentre = [{}, {}, {}]\n", t7[0] + 0.06, t7[1], t7[2])).unwrap();
    let (turned, out) = cobb_after(&lm, &moves);
    assert!(turned < 45.0 && (turned - after).abs() < 3.0, "{out}");
    // A vertebra no ring drives is refused with its line.
    std::fs::write(
        &moves,
        "[T7]\ntranslation = [0.0, 0.012, 0.0]\n[L3]\ntranslation = [0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let o = scolio(&[
        "cobb",
        "--landmarks",
        lm.to_str().unwrap(),
        "--pose-file",
        moves.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("moves.toml:4") && err.contains("L3"),
        "{err}"
    );
    let o = scolio(&[
        "synthesize",
        "--cobb",
        "120",
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
}

/// `--gain NAME=VALUE` reaches the controller: the run with kd_x changed differs from the
/// preset one where the gain acts (x after contact) and equals the same run described by a
/// study file (the studio's format) with that gain; a refused value is named with the
/// controller's own message and writes nothing.
#[test]
fn simulate_takes_the_studios_gains_and_study_files() {
    let run = |extra: &[&str], name: &str| {
        let out = tmp(&format!("{name}.csv"));
        let summary = tmp(&format!("{name}.json"));
        let mut args = vec!["simulate"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&[
            "--out",
            out.to_str().unwrap(),
            "--summary",
            summary.to_str().unwrap(),
        ]);
        let o = scolio(&args);
        (o, out)
    };
    let (o, preset) = run(&["--run", "B", "--controller", "ic"], "gain_preset");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (o, soft) = run(
        &["--run", "B", "--controller", "ic", "--gain", "kd_x=10000"],
        "gain_soft",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let study = tmp("soft.study.toml");
    let mut s = scolio_studio::study::Study::default();
    s.run.run = "B".into();
    s.run.controller = "ic".into();
    s.gains.insert("kd_x".into(), 10000.0);
    s.save(&study).unwrap();
    let (o, from_study) = run(&["--study", study.to_str().unwrap()], "gain_study");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (h, a) = read_csv(&preset);
    let (_, b) = read_csv(&soft);
    let (_, c) = read_csv(&from_study);
    let x = h.iter().position(|n| n == "chi_x").unwrap();
    let gap = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p[x] - q[x]).abs())
        .fold(0.0, f64::max);
    assert!(gap > 1e-4, "kd_x changed x by only {gap} m");
    assert_eq!(b, c, "--gain and the study's [gains] give the same run");

    let (o, out) = run(
        &["--run", "B", "--controller", "ic", "--gain", "kd_x=-5"],
        "gain_bad",
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("kd_x"), "{err}");
    assert!(!out.exists());
    for bad in ["kd_x", "kd_x=abc", "nonsense=1"] {
        let (o, _) = run(
            &["--run", "B", "--controller", "ic", "--gain", bad],
            "gain_bad2",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{bad}: {err}");
        assert!(err.contains(bad.split('=').next().unwrap()), "{bad}: {err}");
    }
    // A study and --controller together: clap refuses.
    let (o, _) = run(
        &["--study", study.to_str().unwrap(), "--controller", "mraic"],
        "gain_conflict",
    );
    assert_eq!(o.status.code(), Some(2));
}

/// A control law added to the registry (`control::registry::CONTROLLERS`) is named by every
/// front end through that one line: `pd`, the joint-space PD, runs from the command line on one
/// SGP and on the machine, from a study file, varied in a sweep and in a plan's check; its
/// machine-only forms do not exist and the error lists the names there are. Checked once: with
/// its line removed from CONTROLLERS the command line refuses `pd` and this fails.
#[test]
fn a_controller_registered_once_is_named_by_every_front_end() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let machine = root.join("assets/exoskeleton/machine.toml");
    let ok = |args: &[&str]| {
        let o = scolio(args);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let out = tmp("pd.csv");
    let summary = tmp("pd.json");
    let (out_s, summary_s) = (out.to_str().unwrap(), summary.to_str().unwrap());
    let with_outputs = |extra: &[&'static str]| -> Vec<&str> {
        let mut a = vec!["simulate"];
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--out", out_s, "--summary", summary_s]);
        a
    };
    ok(&with_outputs(&["--run", "B", "--controller", "pd"]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(v["controller"], "pd", "{v}");
    let mut m = with_outputs(&["--run", "M", "--correction", "0.3", "--controller", "pd"]);
    m.splice(1..1, ["--machine", machine.to_str().unwrap()]);
    ok(&m);
    let study = tmp("pd.study.toml");
    let mut s = scolio_studio::study::Study::default();
    s.run.run = "B".into();
    s.run.controller = "pd".into();
    s.gains.insert("kp".into(), 30000.0);
    s.save(&study).unwrap();
    let mut st = with_outputs(&[]);
    st.splice(1..1, ["--study", study.to_str().unwrap()]);
    ok(&st);
    // A sweep over the controller.
    let spec = tmp("pd_sweep.toml");
    std::fs::write(
        &spec,
        "format = 1\nname = \"pd\"\n[base]\nrun = \"B\"\n[[vary]]\nparameter = \"controller\"\nvalues = [\"ic\", \"pd\"]\n",
    )
    .unwrap();
    let rows = tmp("pd_sweep.parquet");
    ok(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        rows.to_str().unwrap(),
        "--quiet",
    ]);
    let t = scolio_studio::sweep::table::read_table(&rows).unwrap();
    let c = t.column("controller").unwrap();
    assert_eq!((c.text(0), c.text(1)), (Some("ic"), Some("pd")));
    assert_eq!(t.column("stopped").unwrap().number(1), Some(0.0));
    // A plan checked with it (one short session of the shipped patient).
    let plan = tmp("pd_plan.toml");
    std::fs::write(
        &plan,
        format!(
            "format = 1\nname = \"pd\"\n[patient]\nlandmarks = \"{}\"\nmachine = \"{}\"\n[target]\ncobb_deg = 30.0\n[control]\ncontroller = \"pd\"\n[[session]]\nfraction = 0.3\nramp_s = 1.0\nhold_s = 1.0\nrelease_s = 1.0\n",
            root.join("scans/synthetic_right_thoracic_35deg.landmarks.json")
                .display(),
            machine.display()
        ),
    )
    .unwrap();
    let report = tmp("pd_plan_out");
    let o = scolio(&[
        "plan",
        "check",
        plan.to_str().unwrap(),
        "--out-dir",
        report.to_str().unwrap(),
    ]);
    assert!(
        matches!(o.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r = std::fs::read_to_string(report.join("report.json")).unwrap();
    assert!(r.contains("\"pd\""), "the report names its controller");
    // No coupled form: refused with the names there are.
    let o = scolio(&with_outputs(&["--run", "B", "--controller", "pd-coupled"]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("pd") && err.contains("mraic-coupled"), "{err}");
}
