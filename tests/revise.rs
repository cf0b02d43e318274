//! A plan re-checked on a learnt torso and revised (issue 32, `plan::revise`): the remaining
//! sessions with the plan's moves on the learnt torso, against every limit and against the
//! plan's own vertebral correction; the revision's moves, schedule and reason; the limits a
//! revision may not loosen; a plan file's `[torso]`.

mod common;

use scolio_studio::plan::adapt::scaled;
use scolio_studio::plan::file::{load_plan, parse_plan};
use scolio_studio::plan::revise::{COBB_TOLERANCE_DEG, RevisionInputs, loosened, recheck, revise};
use scolio_studio::plan::{Limits, Plan, TorsoScales, vertebrae_cobb};
use std::path::Path;

fn shipped() -> (scolio_studio::plan::file::PlanFile, Plan) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    load_plan(&root.join("assets/plans/shipped_25deg.toml")).unwrap()
}

fn spine_times(s: f64) -> TorsoScales {
    TorsoScales {
        revision: Some(2),
        scales: [1.0, 1.0, 1.0, s],
    }
}

/// On the plan's own torso every remaining session is as planned: the check's vertebrae at each
/// hold (its preview, `spine_at_hold`) equal the plan's Cobb angle there (`vertebrae_cobb`, the
/// planner's measure), numbered as in the plan, within every limit, and the plan stands.
#[test]
fn a_plan_rechecked_on_its_own_torso_stands_with_every_session_as_planned() {
    let (_, plan) = shipped();
    let r = recheck(&plan, &plan.torso, 5, COBB_TOLERANCE_DEG).unwrap();
    assert_eq!(r.sessions.len(), 8);
    assert_eq!(r.sessions[0].session, 5);
    assert_eq!(r.sessions[7].session, 12);
    for s in &r.sessions {
        assert!(s.shortfall_deg().abs() < 1e-9, "{s:?}");
        assert!(s.violation.is_none(), "{s:?}");
    }
    assert!((r.sessions[7].planned_cobb_deg - 25.0).abs() < 0.05);
    assert_eq!(r.revise_because, None);
    assert!(recheck(&plan, &plan.torso, 13, 1.0).is_err());
    assert!(recheck(&plan, &plan.torso, 0, 1.0).is_err());
    assert!(recheck(&plan, &plan.torso, 1, f64::NAN).is_err());
}

/// A spine 80 % stiffer than planned holds the vertebrae back: with the plan's moves the last
/// session ends more than the tolerance short of the target, and the plan is to be revised.
/// The revision keeps the target, limits and controllers, plans the remaining sessions on the
/// learnt torso (`[torso]`), raises T7's ring move, and its vertebrae reach the target there:
/// checked independently of its check by `vertebrae_cobb` on the learnt torso with the new
/// moves. The mechanism is the re-plan: the old moves there give the shortfall asserted first.
#[test]
fn a_stiffer_spine_falls_short_and_the_revision_reaches_the_target_on_it() {
    let (file, plan) = shipped();
    let scales = spine_times(1.8);
    let learnt = scales.apply(&plan.torso);
    let r = recheck(&plan, &learnt, 5, COBB_TOLERANCE_DEG).unwrap();
    let last = r.sessions.last().unwrap();
    assert!(last.shortfall_deg() > 1.0, "{last:?}");
    let because = r.revise_because.clone().unwrap();
    assert!(
        because.contains("short") && because.contains("session 12"),
        "{because}"
    );
    let v = revise(
        &file,
        &plan,
        &plan.torso,
        &RevisionInputs {
            scales,
            recheck: &r,
            course_session: 5,
            learnt_note: "spine 80 % stiffer",
        },
    )
    .unwrap();
    assert_eq!(v.file.sessions.len(), 8);
    assert_eq!(v.file.sessions[..], plan.sessions[4..]);
    assert_eq!(
        (v.file.target.clone(), v.file.limits),
        (plan.target.clone(), plan.limits)
    );
    assert_eq!(v.file.torso, Some(scales));
    assert!(v.lowered.is_empty());
    assert!(
        v.new_moves[1].coronal_mm > v.old_moves[1].coronal_mm + 1.0,
        "{v:?}"
    );
    let reached = vertebrae_cobb(&plan.machine, &learnt, &v.new_moves, 1.0).unwrap();
    assert!((reached - 25.0).abs() < 0.1, "{reached}");
    assert!(v.check.feasible, "{:?}", v.check.first_violation);
    assert!(
        v.reason
            .starts_with("spine 80 % stiffer: session 12's vertebrae")
            && v.reason.contains("T7's ring move raised"),
        "{}",
        v.reason
    );
    // The revision's plan file, written and read back, is the revision's plan: its torso the
    // learnt one.
    let dir = std::env::temp_dir();
    let text = scolio_studio::plan::file::plan_toml(&v.file, &dir);
    let back = parse_plan(&text, &dir.join("revised.toml")).unwrap();
    assert_eq!(back, v.file);
    let opened = scolio_studio::plan::file::open_plan(&back).unwrap();
    assert_eq!(opened.torso, learnt);
}

/// A limit the learnt torso passes forces the schedule: with the pads held to 12 N (the plan's
/// last session presses about 10 N on its own torso) and a spine twice as stiff (its whole
/// correction needs about 19 N), the revision lowers the remaining sessions' fractions to the
/// largest within every limit, and is feasible there. Without the lowering its check finds the
/// pad-force limit passed (asserted first).
#[test]
fn a_limit_the_learnt_torso_passes_lowers_the_remaining_fractions() {
    let (mut file, mut plan) = shipped();
    file.limits.contact_n = 12.0;
    plan.limits.contact_n = 12.0;
    let scales = spine_times(2.0);
    let learnt = scales.apply(&plan.torso);
    let r = recheck(&plan, &learnt, 9, COBB_TOLERANCE_DEG).unwrap();
    assert!(r.revise_because.is_some(), "{r:?}");
    let on_learnt = Plan {
        torso: learnt.clone(),
        sessions: plan.sessions[8..].to_vec(),
        ..plan.clone()
    };
    let unlowered = scolio_studio::plan::check::check(&on_learnt).unwrap();
    assert_eq!(
        unlowered.first_violation.as_ref().map(|v| v.limit.as_str()),
        Some("pad force"),
        "{:?}",
        unlowered.first_violation
    );
    let v = revise(
        &file,
        &plan,
        &plan.torso,
        &RevisionInputs {
            scales,
            recheck: &r,
            course_session: 9,
            learnt_note: "spine 100 % stiffer",
        },
    )
    .unwrap();
    assert!(!v.lowered.is_empty(), "{v:?}");
    for (session, from, to) in &v.lowered {
        assert!(*session >= 9 && to < from, "{:?}", v.lowered);
    }
    assert!(v.check.feasible, "{:?}", v.check.first_violation);
    assert!(v.reason.contains("fraction lowered"), "{}", v.reason);
    assert_eq!(v.file.limits.contact_n, 12.0);
}

/// A revision may keep or tighten a limit, never loosen one: each looser limit is named.
#[test]
fn a_looser_limit_is_named_and_a_stricter_one_is_not() {
    let old = Limits {
        contact_n: 50.0,
        ..Limits::default()
    };
    let mut new = old;
    new.stroke_mm = 40.0;
    assert!(loosened(&old, &new).is_empty());
    new.contact_n = 60.0;
    let l = loosened(&old, &new);
    assert_eq!(
        l,
        vec!["contact_n 60 against the old plan's 50".to_string()]
    );
}

/// A plan file's `[torso]` scales the machine's torso (each ring's pads, the spine) as
/// `plan::adapt::scaled` does; a scale out of range is refused with the file, line and key.
#[test]
fn a_plan_files_torso_scales_the_machines_torso_and_a_bad_scale_is_refused() {
    let text = common::shipped_plan_text();
    let with = |t: &str| format!("{text}\n[torso]\nrevision = 4\nt7_tissue = {t}\nspine = 1.5\n");
    let path = std::env::temp_dir().join(format!("scolio-learnt-{}.toml", std::process::id()));
    std::fs::write(&path, with("1.3")).unwrap();
    let opened = load_plan(&path);
    let _ = std::fs::remove_file(&path);
    let (file, plan) = opened.unwrap();
    let (_, base) = shipped();
    let expected = scaled(&base.torso, &[0.0, 1.3f64.ln(), 0.0, 1.5f64.ln()]);
    assert_eq!(plan.torso, expected);
    assert_eq!(file.torso.unwrap().revision, Some(4));
    let e = parse_plan(&with("0"), &path).unwrap_err().to_string();
    assert!(e.contains("torso.t7_tissue") && e.contains(".toml:"), "{e}");
    let e = parse_plan(&with("1.1").replace("revision = 4", "revision = 0"), &path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("torso.revision"), "{e}");
}
