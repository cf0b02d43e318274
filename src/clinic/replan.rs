//! The plan under treatment re-checked on the patient's newest torso revision and, where it no
//! longer holds, revised into a new plan version linked to it (`scolio clinic course update`,
//! docs/clinic.md "Plan versions"). The check and the planner are `plan::revise`'s; this is
//! where they meet the store: which plan, which sessions remain, its files, the new version
//! written to disk as `plan check` writes a plan and attached with its reason.

use super::files::{PlanRecord, PlanVersion};
use super::{ClinicError, Store};
use crate::plan::file::{PlanInputs, open_plan, plan_toml};
use crate::plan::revise::{self, Recheck};
use crate::rig::envelope::RigMachine;
use std::path::{Path, PathBuf};

/// How the plan under treatment is re-checked and where a revision goes.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplanSettings {
    /// The vertebrae's Cobb angle at a hold may depart from the plan's by this much (deg).
    pub tolerance_deg: f64,
    /// A revised plan is written into DIR/CODE-plan-OLD-torso-R/ (plan.toml, the patient's
    /// landmarks, and the check's folder check/).
    pub plans_dir: PathBuf,
}

impl Default for ReplanSettings {
    fn default() -> Self {
        Self {
            tolerance_deg: revise::COBB_TOLERANCE_DEG,
            plans_dir: PathBuf::from("revised-plans"),
        }
    }
}

/// What the re-check of the plan under treatment came to.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanOutcome {
    /// The remaining sessions hold on the learnt torso.
    Stands {
        plan: i64,
        torso_revision: i64,
        recheck: Recheck,
    },
    /// They did not: the new plan version, attached.
    Revised {
        old: i64,
        torso_revision: i64,
        recheck: Recheck,
        new: Box<PlanRecord>,
        dir: PathBuf,
    },
    /// No re-check, and why (no plan, no revision, another machine, every session delivered).
    NotChecked(String),
}

/// The outcome in lines, as `course update` prints them.
pub fn plan_lines(o: &PlanOutcome) -> Vec<String> {
    let sessions = |r: &Recheck| -> Vec<String> {
        r.sessions
            .iter()
            .map(|s| {
                format!(
                    "  session {}\t{:.0} %\tCobb planned {:.2}, predicted {:.2} deg ({:+.2}){}",
                    s.session,
                    s.fraction * 100.0,
                    s.planned_cobb_deg,
                    s.predicted_cobb_deg,
                    s.shortfall_deg(),
                    s.violation.as_ref().map_or(String::new(), |v| format!(
                        "\tpasses {} ({:.1} against {:.1})",
                        v.limit, v.value, v.allowed
                    ))
                )
            })
            .collect()
    };
    match o {
        PlanOutcome::Stands {
            plan,
            torso_revision,
            recheck,
        } => {
            let mut out = vec![format!(
                "plan {plan}\tstands on torso revision {torso_revision}: every remaining session within every limit and within {} deg of its planned Cobb angle",
                recheck.tolerance_deg
            )];
            out.extend(sessions(recheck));
            out
        }
        PlanOutcome::Revised {
            old,
            torso_revision,
            recheck,
            new,
            dir,
        } => {
            let mut out = vec![format!(
                "plan {old}\trevised on torso revision {torso_revision} as plan {} ({}, {}): {}",
                new.id,
                new.verdict(),
                dir.display(),
                new.reason.as_deref().unwrap_or("")
            )];
            out.extend(sessions(recheck));
            out
        }
        PlanOutcome::NotChecked(why) => vec![format!("plan\tnot re-checked: {why}")],
    }
}

/// A folder removed when it goes out of scope (the re-check's copy of a stored plan).
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The machine file the sessions ran on: the one given, else the shipped machine's.
fn machine_file(given: Option<&Path>) -> PathBuf {
    given.map_or_else(
        || crate::io::shipped("assets/exoskeleton/machine.toml"),
        Path::to_path_buf,
    )
}

impl Store {
    /// Re-check the patient's plan under treatment (their newest plan) from its first session
    /// not yet filed, on their newest torso revision, and where it no longer holds attach the
    /// revised plan as its new version. `machine` is the machine the sessions ran on, from
    /// `machine_path` (`None`: the shipped machine): the plan must have been checked on that
    /// file. A plan already on the newest revision is not re-checked.
    pub fn recheck_plan(
        &mut self,
        code: &str,
        machine: &RigMachine,
        machine_path: Option<&Path>,
        settings: &ReplanSettings,
    ) -> Result<PlanOutcome, ClinicError> {
        let not = |why: String| Ok(PlanOutcome::NotChecked(why));
        let Some(revision) = self.torso_revisions(code)?.pop() else {
            return not("no torso revision yet".into());
        };
        let Some(record) = self.plans(code)?.pop() else {
            return not(format!("{code} has no plan attached"));
        };
        if record.torso_revision == Some(revision.revision) {
            return not(format!(
                "plan {} is planned on torso revision {} already",
                record.id, revision.revision
            ));
        }
        let path = machine_file(machine_path);
        let sha = crate::io::hash::sha256_file(&path).map_err(|why| ClinicError::Invalid {
            field: "machine",
            why,
        })?;
        if sha != record.machine_sha256 {
            return not(format!(
                "plan {} was checked on machine {}, the sessions ran on {} ({sha}): give the plan's machine file (--machine)",
                record.id,
                record.machine_sha256,
                path.display()
            ));
        }
        let done = self.sessions_done(code, record.id)?;
        let dir = settings.plans_dir.join(format!(
            "{code}-plan-{}-torso-{}",
            record.id, revision.revision
        ));
        // The stored plan is opened from a folder of its own for the re-check, and only a
        // revision is written under `plans_dir`.
        let work = std::env::temp_dir().join(format!(
            "scolio-recheck-{}-{code}-plan-{}",
            std::process::id(),
            record.id
        ));
        let _cleanup = Scratch(work.clone());
        let (file, plan) = self.plan_on_disk(code, &record, &path, &work)?;
        let first = done as usize + 1;
        if first > plan.sessions.len() {
            return not(format!(
                "every session of plan {} ({}) is filed",
                record.id,
                plan.sessions.len()
            ));
        }
        let invalid = |why: String| ClinicError::Invalid {
            field: "plan",
            why: format!("plan {}: {why}", record.id),
        };
        let learnt = revision.belief.torso(&machine.torso);
        let recheck =
            revise::recheck(&plan, &learnt, first, settings.tolerance_deg).map_err(invalid)?;
        if recheck.revise_because.is_none() {
            return Ok(PlanOutcome::Stands {
                plan: record.id,
                torso_revision: revision.revision,
                recheck,
            });
        };
        let scales = crate::plan::TorsoScales {
            revision: Some(revision.revision),
            scales: std::array::from_fn(|i| revision.belief.scale(i)),
        };
        let learnt_note = revision.note.split(" after session").next().unwrap_or("");
        // The course's number of the plan's first session not yet filed.
        let course_session = record.first_session + done;
        let inputs = revise::RevisionInputs {
            scales,
            recheck: &recheck,
            course_session: course_session as usize,
            learnt_note,
        };
        let mut revised = revise::revise(&file, &plan, &machine.torso, &inputs).map_err(invalid)?;
        // The new version as `plan new` and `plan check` would leave it, its landmarks beside it.
        let io = |why: String| ClinicError::Invalid { field: "plan", why };
        std::fs::create_dir_all(&dir).map_err(|e| io(format!("{}: {e}", dir.display())))?;
        let landmarks = dir.join(file.landmarks.file_name().unwrap_or_default());
        std::fs::copy(&file.landmarks, &landmarks)
            .map_err(|e| io(format!("{}: {e}", landmarks.display())))?;
        revised.file.landmarks = landmarks;
        let plan_path = dir.join("plan.toml");
        let check_dir = dir.join("check");
        std::fs::write(&plan_path, plan_toml(&revised.file, &dir))
            .map_err(|e| io(format!("{}: {e}", plan_path.display())))?;
        crate::plan::report::write_report(&check_dir, &revised.plan, &revised.check).map_err(io)?;
        PlanInputs::of(&plan_path, &revised.file)
            .and_then(|i| i.write(&check_dir))
            .map_err(io)?;
        let version = PlanVersion {
            revises: record.id,
            reason: revised.reason.clone(),
            first_session: course_session,
        };
        let new = self.attach_revision(code, &check_dir, &version)?;
        Ok(PlanOutcome::Revised {
            old: record.id,
            torso_revision: revision.revision,
            recheck,
            new: Box::new(new),
            dir,
        })
    }

    /// How many of plan `plan`'s sessions are filed: the highest plan session filed with it
    /// (0 for none).
    pub fn sessions_done(&mut self, code: &str, plan: i64) -> Result<i64, ClinicError> {
        Ok(self
            .sessions(code)?
            .iter()
            .filter(|s| s.plan_id == Some(plan))
            .filter_map(|s| s.plan_session)
            .max()
            .unwrap_or(0))
    }

    /// The course's session after the last filed session of plan `plan`: where a revision of
    /// it starts.
    pub fn next_session_of(&mut self, code: &str, plan: i64) -> Result<i64, ClinicError> {
        let first = self
            .plans(code)?
            .into_iter()
            .find(|p| p.id == plan)
            .map(|p| p.first_session)
            .ok_or_else(|| ClinicError::Invalid {
                field: "plan",
                why: format!("{code} has no plan {plan}"),
            })?;
        Ok(first + self.sessions_done(code, plan)?)
    }

    /// A stored plan as a plan file in `dir`: its text from the store, its landmarks written
    /// there from the store, its machine the file at `machine` (its scan left out: a check
    /// does not read it). The plan file read back and opened.
    fn plan_on_disk(
        &mut self,
        code: &str,
        record: &PlanRecord,
        machine: &Path,
        dir: &Path,
    ) -> Result<(crate::plan::file::PlanFile, crate::plan::Plan), ClinicError> {
        let invalid = |why: String| ClinicError::Invalid {
            field: "plan",
            why: format!("plan {}: {why}", record.id),
        };
        std::fs::create_dir_all(dir).map_err(|e| invalid(format!("{}: {e}", dir.display())))?;
        let name = self
            .files(code)?
            .into_iter()
            .find(|f| f.sha256 == record.landmarks_sha256 && f.kind == "landmarks")
            .map(|f| f.name)
            .ok_or_else(|| invalid("its landmarks are not among the patient's files".into()))?;
        // A stored name is a file name; nothing of a path is taken from it.
        let name = Path::new(&name)
            .file_name()
            .map_or("patient.landmarks.json".into(), |n| n.to_os_string());
        let landmarks = dir.join(name);
        let bytes = self.file_content(&record.landmarks_sha256)?;
        std::fs::write(&landmarks, bytes)
            .map_err(|e| invalid(format!("{}: {e}", landmarks.display())))?;
        let stored = dir.join(format!("plan-{}.toml", record.id));
        let mut file =
            super::files::plan_file_of(&self.file_content(&record.plan_sha256)?, &stored)?;
        file.landmarks = landmarks;
        file.machine = std::path::absolute(machine).unwrap_or_else(|_| machine.to_path_buf());
        file.scan = None;
        let plan = open_plan(&file).map_err(|e| invalid(e.to_string()))?;
        Ok((file, plan))
    }
}

/// `scolio clinic course update CODE` (and the studio's button): the torso updated from the
/// sessions filed since the last revision, then, where that made a revision, the plan under
/// treatment re-checked on it and revised where it no longer holds. Its lines, as printed: one
/// per session, then the plan's; nothing where no session was filed since.
pub fn course_update(
    store: &mut Store,
    code: &str,
    machine_path: Option<&Path>,
    adapt: &crate::plan::adapt::AdaptSettings,
    replan: &ReplanSettings,
) -> Result<Vec<String>, String> {
    let (rig, name) = super::torso::machine_named(machine_path)?;
    let outcomes = store
        .course_update(code, &rig, &name, adapt)
        .map_err(|e| e.to_string())?;
    let mut lines: Vec<String> = outcomes.iter().map(super::torso::outcome_line).collect();
    if outcomes
        .iter()
        .any(|o| matches!(o, super::torso::SessionOutcome::Revised(_)))
    {
        let plan = store
            .recheck_plan(code, &rig, machine_path, replan)
            .map_err(|e| e.to_string())?;
        lines.extend(plan_lines(&plan));
    }
    Ok(lines)
}
