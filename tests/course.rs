//! The adaptive course end to end (issue 32): twelve sessions of the shipped plan on the
//! software rig, whose patient is not the plan's, each filed and followed by
//! `scolio clinic course update` (tests/common/course.rs). Every figure is held against the
//! software rig's own torso, which the clinic never sees.
#![cfg(feature = "clinic")]

#[path = "common/course.rs"]
mod course;

use course::{CourseSpec, cobb_on, run_course};
use scolio_studio::plan::adapt::SCALE_NAMES;

/// The patient: T7's tissue 30 % stiffer and T4's 20 % softer than the plan assumed (the issue's
/// figures), and the spine 80 % stiffer (a stiff curve; the spine's stiffness is what the
/// vertebrae's correction depends on in this torso: with the tissue alone the plan's torso is
/// within 0.2 deg of the truth at every hold, docs/results.md, and a course has nothing to
/// correct).
const TRUTH: [f64; 4] = [1.0, 1.3, 0.8, 1.8];
const TARGET_DEG: f64 = 25.0;

/// The course with the update. The mechanism is the course update's re-check and re-plan on
/// the learnt torso: without it (the ablation below, and the docs' course run with
/// `update: false`, checked once) the rings stay at the plan's moves and the vertebrae at the
/// last session end 1.1 deg short of the target on the rig's torso, failing the 1 deg bound
/// asserted here.
///
/// Asserted: from session 4 on, the learnt torso's vertebrae at each hold within 1 deg of the
/// rig's truth (the figure); the spine's scale within 10 % of the truth and the rings'
/// stiffness on the learnt torso within 10 % of the truth's at every ring, on x and y (the
/// tissue scales are reported with their sd, not held to 10 %: the rings' stiffness is mostly
/// the spine's, docs/model.md "The torso over a course"); each tissue scale within 3 sd of the
/// truth; the plan revised once, early, with its reason; every session within every limit, no
/// emergency stop, every ring delivered within 1 mm; and the last session's vertebrae within
/// 1 deg of the target on the rig's truth.
#[test]
fn a_course_on_a_patient_stiffer_than_planned_is_revised_and_reaches_the_target() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("scolio-course-{}", std::process::id()));
    let spec = CourseSpec {
        truth: TRUTH,
        update: true,
        sessions: 12,
        speed: 10.0,
    };
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_scolio"));
    let c = run_course(bin, root, &dir, &spec).unwrap();
    let lines = c.update_lines.join("\n");
    assert_eq!(c.rows.len(), 12, "{lines}");
    // Every session within every limit, delivered, without a stop; and the clinic's estimate of
    // its vertebrae, on the torso of the plan it delivered, where that plan has them (the rings
    // within 1 mm). The mechanism is `Store::plan_machine`: without it the revised plan's
    // sessions are read on the machine file's torso, 1.3 deg below their plan at session 12
    // (checked once).
    for r in &c.rows {
        assert!(r.peak_pad_n <= 70.0 && r.peak_actuator_n <= 90.0, "{r:?}");
        assert_eq!((r.emergency_stops, r.run_exit), (0, 0), "{r:?}");
        assert!(
            (r.estimate_plan_torso_deg - r.planned_deg).abs() < 0.3,
            "{r:?}"
        );
    }
    // One revision of the plan, made after the first session, that raises T7's move.
    assert_eq!(c.revisions.len(), 1, "{lines}");
    let (after, _, reason) = &c.revisions[0];
    assert!(*after <= 2, "{lines}");
    assert!(
        reason.contains("spine") && reason.contains("T7's ring move raised"),
        "{reason}"
    );
    // The learnt torso's vertebrae against the truth's, from session 4 on.
    for r in &c.rows[3..] {
        let p = r
            .predicted_deg
            .expect("every probed session revises the torso");
        assert!((p - r.truth_deg).abs() < 1.0, "{r:?}");
    }
    // The learnt torso against the truth: its scales, and the rings' stiffness with them at
    // the plan's whole correction.
    let (_, plan) =
        scolio_studio::plan::file::load_plan(&root.join("assets/plans/shipped_25deg.toml"))
            .unwrap();
    let moves = scolio_studio::plan::check::resolve_moves(&plan).unwrap();
    let (_, _, held) =
        scolio_studio::plan::vertebrae_at(&plan.machine, &plan.torso, &moves, 1.0).unwrap();
    let belief = c.rows.last().unwrap().belief.unwrap();
    let spine = belief.scale(3);
    assert!((spine / TRUTH[3] - 1.0).abs() < 0.10, "spine x{spine}");
    for i in 0..3 {
        let z = (belief.mean[i] - TRUTH[i].ln()) / belief.sd(i);
        assert!(z.abs() < 3.0, "{}: z = {z}", SCALE_NAMES[i]);
    }
    let learnt = belief.torso(&plan.torso);
    for k in 0..3 {
        let (a, b) = (
            learnt.ring_impedance(k, &held).unwrap().0,
            c.truth.ring_impedance(k, &held).unwrap().0,
        );
        for axis in 0..2 {
            let e = a[(axis, axis)] / b[(axis, axis)] - 1.0;
            assert!(e.abs() < 0.10, "ring {k} axis {axis}: {e}");
        }
    }
    // The last session reaches the target on the rig's torso.
    let last = c.rows.last().unwrap();
    assert!((last.fraction - 1.0).abs() < 1e-9);
    assert!((last.truth_deg - TARGET_DEG).abs() < 1.0, "{last:?}");
    // The ablation: the old plan's rings at the last session, on the rig's torso, miss it by
    // more than the bound (the rings are delivered within 1 mm, so this is what the
    // un-updated course gives; docs/results.md runs it on the rig).
    let without = cobb_on(&c.truth, &held);
    assert!(without - TARGET_DEG > 1.0, "without the update: {without}");
    // What the clinician reads: the course report's plans, the version linked to the plan it
    // revises with its reason, and each session's prediction on the learnt torso.
    let mut store = scolio_studio::clinic::Store::open(dir.join("clinic.sqlite"), "t").unwrap();
    let report = store.course("P1").unwrap();
    let out = dir.join("report");
    scolio_studio::clinic::course::write_course_report(&out, &report).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let plans = json["plans"].as_array().unwrap();
    assert_eq!(plans.len(), 2);
    assert_eq!(plans[1]["revises"], plans[0]["id"]);
    assert_eq!(plans[1]["first_session"], *after as i64 + 1);
    let name = plans[1]["name"].as_str().unwrap();
    assert!(
        name.contains(&format!("sessions {}-12", after + 1)),
        "{name}"
    );
    // Only the revision is written to disk: the re-checks where the plan stood leave nothing.
    assert_eq!(
        std::fs::read_dir(dir.join("revised-plans"))
            .unwrap()
            .count(),
        1
    );
    let reason = plans[1]["reason"].as_str().unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<h2>Plans</h2>") && html.contains("Cobb predicted, learnt torso"));
    assert!(html.contains(&reason[..40]), "{reason}");
    let _ = std::fs::remove_dir_all(&dir);
}
