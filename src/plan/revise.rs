//! A plan re-checked on the patient's learnt torso and, where it no longer holds, revised
//! (issue 32, docs/plans.md "Revising a plan over a course"). The remaining sessions of the plan
//! under treatment are checked with the plan's own ring moves on the torso the course has learnt
//! (`plan::adapt`): against every limit (the inverse dynamics and the hold, as `plan run` checks
//! a session before it sends it), and for the vertebrae's correction at each hold against the
//! plan's. Where a limit would be passed, or the vertebrae's major Cobb angle at a hold departs
//! from the plan's by more than the tolerance, the remaining sessions are planned again on the
//! learnt torso: the clinician's target and limits kept, the ring moves the planner's on that
//! torso, the schedule kept but where a limit forces a session's fraction down.

use super::check::{self, CheckCache, Depth, PlanCheck, Violation};
use super::file::PlanFile;
use super::{Limits, Plan, Session, TorsoScales, VertebraMove, vertebrae_cobb};
use crate::model::coupled_torso::CoupledTorso;

/// How far the vertebrae's major Cobb angle at a hold may depart from the plan's on the learnt
/// torso before the plan is revised (deg): the default, the tolerance the delivery of a
/// session is judged by (`delivery::COBB_TOLERANCE_DEG`).
pub const COBB_TOLERANCE_DEG: f64 = super::delivery::COBB_TOLERANCE_DEG;

/// One remaining session re-checked.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionRecheck {
    /// The session's number in the plan (1-based).
    pub session: usize,
    pub fraction: f64,
    /// The vertebrae's major Cobb angle at the hold as the plan has it: its torso, its moves.
    pub planned_cobb_deg: f64,
    /// ... on the learnt torso with the plan's moves: what the session will do.
    pub predicted_cobb_deg: f64,
    /// The first limit the session would pass on the learnt torso (the inverse dynamics and the
    /// hold), numbered as in the plan.
    pub violation: Option<Violation>,
}

impl SessionRecheck {
    /// How much less correction than planned the session gives (deg; negative: more).
    pub fn shortfall_deg(&self) -> f64 {
        self.predicted_cobb_deg - self.planned_cobb_deg
    }
}

/// The plan's remaining sessions on the learnt torso.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Recheck {
    /// The plan's rings' moves (mm), as its check finds them on its own torso.
    pub moves: [VertebraMove; 3],
    pub sessions: Vec<SessionRecheck>,
    pub tolerance_deg: f64,
    /// Why the remaining sessions need planning again; `None`: they stand.
    pub revise_because: Option<String>,
}

/// Re-check `plan`'s sessions from `first_session` (1-based) on `learnt`: the plan's moves (its
/// planner's on its own torso, or its explicit ones), each session's limits and its vertebrae.
pub fn recheck(
    plan: &Plan,
    learnt: &CoupledTorso,
    first_session: usize,
    tolerance_deg: f64,
) -> Result<Recheck, String> {
    if !(tolerance_deg.is_finite() && tolerance_deg > 0.0) {
        return Err(format!(
            "a Cobb tolerance of {tolerance_deg} deg: it must be > 0"
        ));
    }
    let remaining = remaining(plan, first_session)?;
    let moves = check::resolve_moves(plan)?;
    let on_learnt = Plan {
        torso: learnt.clone(),
        sessions: remaining.to_vec(),
        ..plan.clone()
    };
    let mut cache = CheckCache::with_moves(&on_learnt, moves);
    let c = check::check_with(&on_learnt, Depth::Preview, &|| true, &mut cache)?;
    let offset = first_session - 1;
    let sessions = c
        .sessions
        .iter()
        .map(|s| {
            Ok(SessionRecheck {
                session: s.session + offset,
                fraction: s.times.fraction,
                planned_cobb_deg: vertebrae_cobb(
                    &plan.machine,
                    &plan.torso,
                    &moves,
                    s.times.fraction,
                )?,
                predicted_cobb_deg: s.cobb_deg,
                violation: s.first_violation().map(|v| Violation {
                    session: v.session + offset,
                    ..v
                }),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let revise_because = reason_to_revise(&sessions, tolerance_deg);
    Ok(Recheck {
        moves,
        sessions,
        tolerance_deg,
        revise_because,
    })
}

/// The plan's sessions from `first_session` (1-based) on.
fn remaining(plan: &Plan, first_session: usize) -> Result<&[Session], String> {
    if first_session == 0 || first_session > plan.sessions.len() {
        return Err(format!(
            "session {first_session}: the plan has sessions 1 to {}, and none remains after the last",
            plan.sessions.len()
        ));
    }
    Ok(&plan.sessions[first_session - 1..])
}

/// The first session that would pass a limit; else the one whose vertebrae depart furthest
/// from the plan's, where that is beyond the tolerance.
fn reason_to_revise(sessions: &[SessionRecheck], tolerance_deg: f64) -> Option<String> {
    if let Some(v) = sessions.iter().find_map(|s| s.violation.as_ref()) {
        return Some(format!(
            "session {} would pass the {} limit on the learnt torso ({}, {:.1} against {:.1}, at {})",
            v.session, v.limit, v.by, v.value, v.allowed, v.at
        ));
    }
    let worst = sessions
        .iter()
        .max_by(|a, b| a.shortfall_deg().abs().total_cmp(&b.shortfall_deg().abs()))?;
    let d = worst.shortfall_deg();
    (d.abs() > tolerance_deg).then(|| {
        format!(
            "session {}'s vertebrae would reach Cobb {:.1} deg on the learnt torso against {:.1} planned: {:.1} deg {} (tolerance {tolerance_deg} deg)",
            worst.session,
            worst.predicted_cobb_deg,
            worst.planned_cobb_deg,
            d.abs(),
            if d > 0.0 { "short" } else { "over" }
        )
    })
}

/// A plan revised on the learnt torso.
#[derive(Clone, Debug)]
pub struct Revised {
    /// The new plan file: the old one's target, limits and controllers; the learnt torso
    /// (`[torso]`); the remaining sessions, a fraction lowered where a limit forced it.
    pub file: PlanFile,
    pub plan: Plan,
    /// Its full check (what `plan check` writes of it).
    pub check: PlanCheck,
    /// The old plan's moves and the new plan's (mm).
    pub old_moves: [VertebraMove; 3],
    pub new_moves: [VertebraMove; 3],
    /// Sessions (numbered as in the old plan) whose fraction a limit forced down: (session,
    /// old fraction, new fraction).
    pub lowered: Vec<(usize, f64, f64)>,
    /// Why and what changed, in words.
    pub reason: String,
}

/// What a revision is made with.
#[derive(Clone, Copy, Debug)]
pub struct RevisionInputs<'a> {
    /// The learnt torso: scales of the machine file's own torso.
    pub scales: TorsoScales,
    /// The re-check the revision follows, on that torso: its sessions are the ones revised
    /// (from its first), its moves the plan's, its reason to revise the revision's trigger.
    pub recheck: &'a Recheck,
    /// The course's number of the first session revised (the plan's own, for a plan that
    /// starts the course), for the revision's name.
    pub course_session: usize,
    /// What the torso revision says of the torso (its note's finding).
    pub learnt_note: &'a str,
}

/// Plan `file`'s sessions from the re-check's first again on the learnt torso (`r.scales` of
/// `machine_torso`, the machine file's own torso): the target, limits and controllers kept, the
/// moves the planner's (or, for explicit vertebral moves, the rings' that put the vertebrae
/// there) on that torso. Where its check finds a remaining session past a limit, the
/// remaining sessions' fractions are capped at the largest within every limit and it is checked
/// again. The reason says what the torso revision found, why, and what changed.
pub fn revise(
    file: &PlanFile,
    plan: &Plan,
    machine_torso: &CoupledTorso,
    r: &RevisionInputs,
) -> Result<Revised, String> {
    let scales = r.scales;
    let first_session = r.recheck.sessions.first().map_or(0, |s| s.session);
    let remaining = remaining(plan, first_session)?.to_vec();
    let last_in_course = r.course_session + remaining.len() - 1;
    let old_moves = r.recheck.moves;
    let because = r
        .recheck
        .revise_because
        .as_deref()
        .ok_or("the re-check found no reason to revise the plan")?;
    let mut new_file = PlanFile {
        name: format!(
            "{}, sessions {}-{last_in_course} on torso revision {}",
            base_name(&file.name),
            r.course_session,
            scales.revision.map_or("-".into(), |r| r.to_string())
        ),
        sessions: remaining,
        torso: Some(scales),
        ..file.clone()
    };
    let mut new_plan = Plan {
        name: new_file.name.clone(),
        torso: scales.apply(machine_torso),
        sessions: new_file.sessions.clone(),
        ..plan.clone()
    };
    let mut c = check::check(&new_plan)?;
    // A session past a limit: every remaining session capped at the largest fraction within
    // every limit by inverse dynamics (`feasible_fraction`), and where the closed loop still
    // passes one, lower by the ratio of the limit to the peak it reached, until the check
    // finds none (the load grows with the fraction; a few rounds at most).
    let original: Vec<f64> = new_file.sessions.iter().map(|s| s.fraction).collect();
    let mut cap: Option<f64> = None;
    for _ in 0..LOWERING_ROUNDS {
        let Some(v) = c.first_violation.as_ref().filter(|v| v.session > 0) else {
            break;
        };
        let ratio = if v.value > 0.0 && v.allowed > 0.0 {
            (v.allowed / v.value).min(1.0) * LOWERING_MARGIN
        } else {
            LOWERING_MARGIN
        };
        let next = match cap {
            None if c.feasible_fraction < 1.0 => c.feasible_fraction,
            None => ratio,
            Some(f) => f * ratio,
        };
        cap = Some(next);
        for s in &mut new_file.sessions {
            s.fraction = s.fraction.min(next);
        }
        new_plan.sessions = new_file.sessions.clone();
        c = check::check(&new_plan)?;
    }
    let lowered: Vec<(usize, f64, f64)> = original
        .iter()
        .zip(&new_file.sessions)
        .enumerate()
        .filter(|(_, (a, s))| s.fraction < **a)
        .map(|(i, (a, s))| (first_session + i, *a, s.fraction))
        .collect();
    let new_moves = c.moves;
    let reason = reason_of(because, r.learnt_note, &old_moves, &new_moves, &lowered, &c);
    Ok(Revised {
        file: new_file,
        plan: new_plan,
        check: c,
        old_moves,
        new_moves,
        lowered,
        reason,
    })
}

/// How many times a revision lowers its fractions for a limit before it gives up (and is
/// attached not feasible, which `plan run` refuses to send).
const LOWERING_ROUNDS: usize = 6;
/// Each lowering below the limit's ratio by this much more: the load is not quite linear in the
/// fraction (the pads' preload, their contact).
const LOWERING_MARGIN: f64 = 0.98;

/// A plan's name without what an earlier revision added to it.
fn base_name(name: &str) -> &str {
    name.split(", sessions ").next().unwrap_or(name)
}

/// The revision's reason: the torso, the trigger, each ring move that changed (by 0.05 mm or
/// more), the fractions lowered, and the new plan's verdict.
fn reason_of(
    because: &str,
    learnt_note: &str,
    old: &[VertebraMove; 3],
    new: &[VertebraMove; 3],
    lowered: &[(usize, f64, f64)],
    c: &PlanCheck,
) -> String {
    let mut changes: Vec<String> = (0..3)
        .filter_map(|k| {
            let (a, b) = (old[k].coronal_mm, new[k].coronal_mm);
            ((b - a).abs() >= 0.05).then(|| {
                format!(
                    "{}'s ring move {} {:.1} mm ({:.1} to {:.1} mm coronal)",
                    super::DRIVEN_RING_NAMES[k],
                    if b.abs() > a.abs() {
                        "raised"
                    } else {
                        "lowered"
                    },
                    (b - a).abs(),
                    a,
                    b
                )
            })
        })
        .collect();
    if changes.is_empty() {
        changes.push("the ring moves within 0.05 mm of the old".into());
    }
    for (s, from, to) in lowered {
        changes.push(format!(
            "session {s}'s fraction lowered from {:.0} % to {:.0} % (a limit)",
            from * 100.0,
            to * 100.0
        ));
    }
    let verdict = match &c.first_violation {
        None => format!("feasible, Cobb {:.1} deg at the last session", cobb_last(c)),
        Some(v) => format!(
            "not feasible: session {} passes the {} limit",
            v.session, v.limit
        ),
    };
    format!(
        "{learnt_note}: {because}; so {}; the revised plan is {verdict}",
        changes.join(", ")
    )
}

fn cobb_last(c: &PlanCheck) -> f64 {
    c.sessions.last().map_or(f64::NAN, |s| s.cobb_deg)
}

/// The limits of `new` looser than `old`'s, in words (none: `new` keeps every limit or makes it
/// stricter). A revision of a plan may not loosen one.
pub fn loosened(old: &Limits, new: &Limits) -> Vec<String> {
    Limits::KEYS
        .iter()
        .filter_map(|(key, field, _)| {
            let (a, b) = (*field(&mut old.clone()), *field(&mut new.clone()));
            (b > a).then(|| format!("{key} {b} against the old plan's {a}"))
        })
        .collect()
}
