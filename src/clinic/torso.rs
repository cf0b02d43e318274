//! The patient's torso learnt from their sessions (`scolio clinic course update`, docs/clinic.md
//! "Torso revisions"): each filed session's identified ring stiffness updates the belief on the
//! patient's torso (`plan::adapt`), and each new belief is kept as a revision with the session
//! it came from. A session that cannot teach anything (nothing identified, an emergency stop) is
//! not used, and the update says why.

use super::session::{RINGS, SessionRecord};
use super::{ClinicError, Store, audit, patient_id, sql};
use crate::model::pose::Pose;
use crate::plan::adapt::{
    self, AdaptSettings, RingStiffness, SCALE_NAMES, SCALES, SessionEvidence, TorsoBelief,
};
use crate::rig::envelope::RigMachine;

/// The machine a course update's sessions ran on and its name in the revisions: the file's
/// (its SHA-256), or the shipped machine (`shipped`) where none is given.
pub fn machine_named(path: Option<&std::path::Path>) -> Result<(RigMachine, String), String> {
    match path {
        Some(p) => Ok((RigMachine::load(p)?, crate::io::hash::sha256_file(p)?)),
        None => Ok((RigMachine::shipped(), "shipped".into())),
    }
}

/// An update's outcome for one session, one line as `scolio clinic course update` prints it.
pub fn outcome_line(o: &SessionOutcome) -> String {
    match o {
        SessionOutcome::Revised(r) => format!(
            "session {}\trevision {}\t{} sessions\t{}\t{}",
            r.session_id.map_or("-".into(), |s| s.to_string()),
            r.revision,
            r.sessions_used,
            r.scales_text(),
            r.note
        ),
        SessionOutcome::NotUsed { session, why } => format!("session {session}\tnot used\t{why}"),
    }
}

/// One revision of a patient's torso.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TorsoRevision {
    /// 1, 2, ... for the patient.
    pub revision: i64,
    /// The newest session it takes in (NULL once that session is deleted).
    pub session_id: Option<i64>,
    /// How many sessions it takes in.
    pub sessions_used: i64,
    /// The machine whose torso it scales: `shipped`, or its file's SHA-256.
    pub machine: String,
    /// The belief: its mean and covariance of the scales' logarithms ([`SCALE_NAMES`]).
    pub belief: TorsoBelief,
    /// What changed, in words.
    pub note: String,
    /// The vertebrae's major Cobb angle (deg) at the session's hold with the rings as achieved,
    /// on this revision's torso: the learnt torso's estimate of the spine (the session's own
    /// `cobb_achieved_deg` is the plan's torso's). `None` without a hold or an equilibrium.
    pub cobb_predicted_deg: Option<f64>,
    pub created_at: String,
}

impl TorsoRevision {
    /// Each scale with its relative sd, in words.
    pub fn scales_text(&self) -> String {
        (0..SCALES)
            .map(|i| {
                format!(
                    "{} x{:.3} (sd {:.0} %)",
                    SCALE_NAMES[i],
                    self.belief.scale(i),
                    self.belief.sd(i) * 100.0
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// What an update did with one session.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionOutcome {
    Revised(Box<TorsoRevision>),
    NotUsed { session: i64, why: String },
}

/// What a filed session tells of the torso: the rings where they held (their rest where it held
/// none) and every axis identified, with its excitation. `Err`: why it tells nothing.
/// Only the axes `settings` uses count: a session with none of them identified tells nothing.
pub fn evidence(
    record: &SessionRecord,
    machine: &RigMachine,
    settings: &AdaptSettings,
) -> Result<SessionEvidence, String> {
    if !record.emergency_stops.is_empty() {
        return Err(format!(
            "{} emergency stop(s): what was identified before a stop is not taken",
            record.emergency_stops.len()
        ));
    }
    let rings = held_rings(record).unwrap_or(machine.torso.ring_rest);
    let used = settings.axes;
    let mut identified = Vec::new();
    let mut withheld: Vec<String> = Vec::new();
    for (k, ring) in record.rings.iter().enumerate().take(3) {
        for (axis, counts) in used.iter().enumerate() {
            match ring.stiffness[axis] {
                Some(v) => identified.push(RingStiffness {
                    ring: k,
                    axis,
                    stiffness: v,
                    excitation: ring.excitation[axis],
                }),
                None => {
                    if let Some(why) = &ring.withheld[axis]
                        && *counts
                        && !withheld.contains(why)
                    {
                        withheld.push(why.clone());
                    }
                }
            }
        }
    }
    if !identified.iter().any(|m| used[m.axis]) {
        return Err(format!(
            "nothing identified on x and y of the rings ({}): no probe, or no contact",
            if withheld.is_empty() {
                "no estimate filed".to_string()
            } else {
                withheld.join(", ")
            }
        ));
    }
    Ok(SessionEvidence { rings, identified })
}

/// The rings in {H} at the session's hold, as achieved; `None` without a hold.
pub fn held_rings(s: &SessionRecord) -> Option<[Pose; 3]> {
    let mut rings = [Pose::identity(); 3];
    for (k, ring) in s.rings.iter().enumerate().take(3) {
        let a = ring.achieved?;
        rings[k] = Pose::from_xyz_angles(&[
            a[0] * 1e-3,
            a[1] * 1e-3,
            a[2] * 1e-3,
            a[3].to_radians(),
            a[4].to_radians(),
            a[5].to_radians(),
        ]);
    }
    (s.rings.len() == 3).then_some(rings)
}

fn revision_row(r: &super::db::Row) -> Result<TorsoRevision, super::DbError> {
    let parse = |s: String| -> Result<Vec<f64>, super::DbError> {
        serde_json::from_str(&s).map_err(|e| super::DbError::other(format!("a revision: {e}")))
    };
    let mean = parse(r.text(4)?)?;
    let cov = parse(r.text(5)?)?;
    if mean.len() != SCALES || cov.len() != SCALES * SCALES {
        return Err(super::DbError::other(
            "a revision of another size than this build's belief".into(),
        ));
    }
    Ok(TorsoRevision {
        revision: r.int(0)?,
        session_id: r.opt_int(1)?,
        sessions_used: r.int(2)?,
        machine: r.text(3)?,
        belief: TorsoBelief {
            mean: std::array::from_fn(|i| mean[i]),
            covariance: std::array::from_fn(|i| std::array::from_fn(|j| cov[i * SCALES + j])),
        },
        note: r.text(6)?,
        cobb_predicted_deg: r.opt_real(7)?,
        created_at: r.text(8)?,
    })
}

impl Store {
    /// The patient's torso revisions, oldest first.
    pub fn torso_revisions(&mut self, code: &str) -> Result<Vec<TorsoRevision>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing torso revisions"))?;
        let patient = patient_id(&mut tx, code)?;
        tx.rows(
            "SELECT revision, session_id, sessions_used, machine, log_scales, covariance, note, \
             cobb_predicted_deg, created_at FROM torso_revisions WHERE patient_id = $1 \
             ORDER BY revision",
            &[patient.into()],
        )
        .map_err(sql("listing torso revisions"))?
        .iter()
        .map(revision_row)
        .collect::<Result<_, _>>()
        .map_err(sql("reading a torso revision"))
    }

    /// Update the patient's torso from their sessions filed since the last revision, one
    /// revision per session that teaches something (the belief given every such session up to
    /// it, from the prior: `plan::adapt::course_posterior`), each filed with the session it
    /// came from. `machine` is the machine the sessions ran on (its torso is the plan's, which
    /// the scales are of), named `machine_name` (`shipped` or its file's SHA-256); revisions of
    /// another machine are refused.
    pub fn course_update(
        &mut self,
        code: &str,
        machine: &RigMachine,
        machine_name: &str,
        settings: &AdaptSettings,
    ) -> Result<Vec<SessionOutcome>, ClinicError> {
        let invalid = |field: &'static str, why: String| ClinicError::Invalid { field, why };
        let revisions = self.torso_revisions(code)?;
        if let Some(last) = revisions.last()
            && last.machine != machine_name
        {
            return Err(invalid(
                "machine",
                format!(
                    "{code}'s torso revisions are of machine {}, not {machine_name}: give the \
                     machine file the sessions ran on (--machine)",
                    last.machine
                ),
            ));
        }
        let sessions = self.sessions(code)?;
        // The sessions after the last revision's are new; those before it are in it already.
        let start = revisions
            .last()
            .and_then(|r| r.session_id)
            .and_then(|id| sessions.iter().position(|s| s.id == id))
            .map_or(0, |i| i + 1);
        let mut taken: Vec<SessionEvidence> = sessions[..start]
            .iter()
            .filter_map(|s| evidence(s, machine, settings).ok())
            .collect();
        let mut revision = revisions.last().map_or(0, |r| r.revision);
        let prior = TorsoBelief::prior(settings);
        let mut previous = revisions.last().map_or(prior, |r| r.belief);
        let mut out = Vec::new();
        for s in &sessions[start..] {
            let ev = match evidence(s, machine, settings) {
                Ok(ev) => ev,
                Err(why) => {
                    out.push(SessionOutcome::NotUsed { session: s.id, why });
                    continue;
                }
            };
            let own = ev
                .identified
                .iter()
                .filter(|m| settings.axes[m.axis])
                .count();
            taken.push(ev);
            let u = match adapt::course_posterior(&machine.torso, &prior, &taken, settings) {
                Ok(u) => u,
                Err(why) => {
                    taken.pop();
                    out.push(SessionOutcome::NotUsed { session: s.id, why });
                    continue;
                }
            };
            revision += 1;
            let mut note = change_note(&previous, &u, s.id, own);
            previous = u.belief;
            let cobb_predicted_deg = held_rings(s).and_then(|rings| {
                crate::plan::vertebrae_held(&u.belief.torso(&machine.torso), &rings)
                    .ok()
                    .map(|(spine, _)| crate::plan::major_cobb(&spine))
            });
            if let (Some(p), Some(a)) = (cobb_predicted_deg, s.cobb_achieved_deg) {
                note += &format!(
                    "; its vertebrae at the hold: Cobb {p:.1} deg on the learnt torso, {a:.1} on \
                     the plan's"
                );
            }
            let rev = TorsoRevision {
                revision,
                session_id: Some(s.id),
                sessions_used: taken.len() as i64,
                machine: machine_name.to_string(),
                belief: u.belief,
                note,
                cobb_predicted_deg,
                created_at: String::new(),
            };
            let filed = self.file_revision(code, rev, settings)?;
            out.push(SessionOutcome::Revised(Box::new(filed)));
        }
        Ok(out)
    }

    /// File `rev` with its audit row; it comes back with the time it was filed.
    fn file_revision(
        &mut self,
        code: &str,
        mut rev: TorsoRevision,
        settings: &AdaptSettings,
    ) -> Result<TorsoRevision, ClinicError> {
        let mean: Vec<f64> = rev.belief.mean.to_vec();
        let cov: Vec<f64> = rev.belief.covariance.iter().flatten().copied().collect();
        let mut tx = self.conn.write().map_err(sql("filing a torso revision"))?;
        let patient = patient_id(&mut tx, code)?;
        let filed = tx
            .row(
                "INSERT INTO torso_revisions (patient_id, revision, session_id, sessions_used, \
             machine, log_scales, covariance, settings, note, cobb_predicted_deg, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, {now}) RETURNING created_at",
                &[
                    patient.into(),
                    rev.revision.into(),
                    rev.session_id.into(),
                    rev.sessions_used.into(),
                    rev.machine.as_str().into(),
                    json(&mean).into(),
                    json(&cov).into(),
                    json(settings).into(),
                    rev.note.as_str().into(),
                    rev.cobb_predicted_deg.into(),
                ],
            )
            .map_err(sql("filing a torso revision"))?
            .ok_or_else(|| {
                ClinicError::Sql(
                    "filing a torso revision",
                    super::DbError::other("no row".into()),
                )
            })?;
        rev.created_at = filed.text(0).map_err(sql("filing a torso revision"))?;
        let detail = format!(
            "torso revision {} from session {}: {}",
            rev.revision,
            rev.session_id.map_or("-".into(), |s| s.to_string()),
            rev.scales_text()
        );
        audit(
            &mut tx,
            &self.user,
            "insert",
            "torso_revisions",
            code,
            &detail,
        )?;
        tx.commit().map_err(sql("committing a torso revision"))?;
        Ok(rev)
    }
}

/// The revision's reason in words: the scale furthest from the plan's torso (and how far the
/// session moved it), and the session's axis (of its `own` measurements, the last of those
/// used) that the plan's torso predicted worst.
fn change_note(before: &TorsoBelief, u: &adapt::Update, session: i64, own: usize) -> String {
    let after = &u.belief;
    let (i, _) = (0..SCALES)
        .map(|i| (i, after.mean[i].abs()))
        .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
    let moved = (after.scale(i) / before.scale(i) - 1.0) * 100.0;
    let pct = (after.scale(i) - 1.0) * 100.0;
    let mut note = format!(
        "{} {:.0} % {} than planned (sd {:.0} %) after session {session}, which moved it {:+.1} %",
        SCALE_NAMES[i],
        pct.abs(),
        if pct >= 0.0 { "stiffer" } else { "softer" },
        after.sd(i) * 100.0,
        moved
    );
    let first = u.used.len().saturating_sub(own);
    let worst = u.used[first..]
        .iter()
        .zip(&u.predicted_before[first..])
        .map(|((m, _), p)| ((m.stiffness / p - 1.0).abs(), m, p))
        .fold(None, |w: Option<(f64, &RingStiffness, &f64)>, x| match w {
            Some(w) if w.0 >= x.0 => Some(w),
            _ => Some(x),
        });
    if let Some((_, m, p)) = worst {
        note += &format!(
            "; its {} {} identified {:.0}, the plan's torso {:.0}",
            RINGS[m.ring],
            ["x", "y", "z", "alpha", "beta", "gamma"][m.axis],
            m.stiffness,
            p
        );
    }
    note
}

/// A value as JSON (plain numbers).
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("plain numbers serialise")
}
