//! The adaptive course on the software rig, three times (issue 32; docs/results.md "The
//! adaptive course"): twelve sessions of the shipped plan, each sent with `scolio plan run
//! --probe` to `scolio rig-emulator --speed 10 --torso-file TRUTH`, filed, and followed by
//! `scolio clinic course update`:
//!
//! - A: the patient, T7's tissue 30 % stiffer and T4's 20 % softer than planned;
//! - B: the same with the spine 80 % stiffer;
//! - B without the update (the ablation).
//!
//! It prints docs/results.md's section (per session: planned, the estimates on the plan's and
//! on the learnt torso, the rig's truth) and, with `--write`, puts it there between the
//! `<!-- course -->` markers. It drives the `scolio` binary beside it (build it first in the
//! same profile), or `$SCOLIO_BIN`:
//!
//!   cargo build --release --bin scolio
//!   cargo run --release --example adaptive_course -- --write

#[path = "../tests/common/course.rs"]
mod course;

use course::{Course, CourseSpec, run_course};
use scolio_studio::plan::adapt::{SCALE_NAMES, SCALES};
use std::fmt::Write;
use std::path::{Path, PathBuf};

fn binary() -> Result<PathBuf, String> {
    if let Some(b) = std::env::var_os("SCOLIO_BIN") {
        return Ok(PathBuf::from(b));
    }
    // target/PROFILE/examples/adaptive_course -> target/PROFILE/scolio
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join(format!("scolio{}", std::env::consts::EXE_SUFFIX)))
        .ok_or("no folder above the example")?;
    if !bin.exists() {
        return Err(format!(
            "{}: not built (cargo build --bin scolio in this profile first, or set SCOLIO_BIN)",
            bin.display()
        ));
    }
    Ok(bin)
}

fn scales_text(s: &[f64; SCALES]) -> String {
    (0..SCALES)
        .map(|i| format!("{} x{}", SCALE_NAMES[i], s[i]))
        .collect::<Vec<_>>()
        .join(", ")
}

fn table(out: &mut String, title: &str, spec: &CourseSpec, c: &Course) {
    let _ = writeln!(
        out,
        "\n#### {title}\n\nThe rig's torso: {}. {} Twelve sessions in {:.0} s of wall time.\n",
        scales_text(&spec.truth),
        if spec.update {
            "Each session followed by `course update`."
        } else {
            "No `course update` (the ablation): every session is the first plan's."
        },
        c.wall_s
    );
    let _ = writeln!(
        out,
        "| session | plan: its session | fraction | planned (deg) | estimate, plan's torso | predicted, learnt torso | truth, rig's torso | predicted - truth | peak pad (N) |\n|---|---|---|---|---|---|---|---|---|"
    );
    for r in &c.rows {
        let (p, d) = match r.predicted_deg {
            Some(p) => (format!("{p:.2}"), format!("{:+.2}", p - r.truth_deg)),
            None => ("-".into(), "-".into()),
        };
        let _ = writeln!(
            out,
            "| {} | {}: {} | {:.0} % | {:.2} | {:.2} | {p} | {:.2} | {d} | {:.1} |",
            r.session,
            r.plan,
            r.plan_session,
            r.fraction * 100.0,
            r.planned_deg,
            r.estimate_plan_torso_deg,
            r.truth_deg,
            r.peak_pad_n
        );
    }
    if let Some(b) = c.rows.last().and_then(|r| r.belief) {
        let learnt: Vec<String> = (0..SCALES)
            .map(|i| {
                format!(
                    "{} x{:.3} (sd {:.0} %, truth x{})",
                    SCALE_NAMES[i],
                    b.scale(i),
                    b.sd(i) * 100.0,
                    spec.truth[i]
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "\nThe torso learnt after session 12: {}.",
            learnt.join(", ")
        );
    }
    for (after, id, line) in &c.revisions {
        let reason = line.split_once("): ").map_or(line.as_str(), |(_, r)| r);
        let _ = writeln!(out, "\nAfter session {after}, plan {id}: {reason}.");
    }
    if spec.update && c.revisions.is_empty() {
        let _ = writeln!(
            out,
            "\nNo plan revision: every re-check found the remaining sessions within every limit and within 1 deg of their planned Cobb angle."
        );
    }
    let last = c.rows.last().expect("twelve sessions");
    let _ = writeln!(
        out,
        "\nAt the last session the rig's vertebrae are at Cobb {:.2} deg against the target's 25.0: {:.2} deg {}.",
        last.truth_deg,
        (last.truth_deg - 25.0).abs(),
        if last.truth_deg > 25.0 {
            "short"
        } else {
            "over"
        }
    );
}

fn main() -> Result<(), String> {
    let write = std::env::args().any(|a| a == "--write");
    let bin = binary()?;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = std::env::temp_dir().join(format!("scolio-adaptive-course-{}", std::process::id()));
    let courses = [
        (
            "A: T7 tissue 30 % stiffer, T4 20 % softer",
            [1.0, 1.3, 0.8, 1.0],
            true,
        ),
        (
            "B: the same, and the spine 80 % stiffer",
            [1.0, 1.3, 0.8, 1.8],
            true,
        ),
        (
            "B without the update (the ablation)",
            [1.0, 1.3, 0.8, 1.8],
            false,
        ),
    ];
    let mut out = String::from(
        "<!-- course -->\nWritten by `cargo run --release --example adaptive_course -- --write` (the rig at `--speed 10`, 2 cores).\n",
    );
    for (i, (title, truth, update)) in courses.into_iter().enumerate() {
        let spec = CourseSpec {
            truth,
            update,
            sessions: 12,
            speed: 10.0,
        };
        eprintln!("course {title} ...");
        let c = run_course(&bin, root, &work.join(format!("course_{i}")), &spec)?;
        table(&mut out, title, &spec, &c);
    }
    out += "<!-- /course -->\n";
    print!("{out}");
    if write {
        let path = root.join("docs/results.md");
        let text = std::fs::read_to_string(&path).map_err(|e| e.to_string())?;
        let (Some(a), Some(b)) = (text.find("<!-- course -->"), text.find("<!-- /course -->"))
        else {
            return Err(format!(
                "{}: no <!-- course --> ... <!-- /course --> markers",
                path.display()
            ));
        };
        let end = b + "<!-- /course -->\n".len();
        let new = format!("{}{out}{}", &text[..a], &text[end.min(text.len())..]);
        std::fs::write(&path, new).map_err(|e| e.to_string())?;
        eprintln!("{} written", path.display());
    }
    let _ = std::fs::remove_dir_all(&work);
    Ok(())
}
