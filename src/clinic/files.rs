//! Files by content (docs/clinic.md "Files and plans"): a patient's scans, landmarks, machine
//! files, plans and plan reports, each stored once by its SHA-256 (the same bytes are one file,
//! whoever files them, as Orthanc stores its instances), with the kind, name and declared frame
//! under which the patient has it; and the plans attached to a patient, tied to the patient's
//! scan by the hashes the plan's check recorded.

use super::db::{DbError, Row, Tx};
use super::{ClinicError, Store, audit, patient_id, sql};
use crate::io::hash::sha256;
use crate::plan::file::PlanInputs;
use std::path::Path;

/// A file as a patient has it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PatientFile {
    pub sha256: String,
    /// "scan", "landmarks", "machine", "plan" or "report".
    pub kind: String,
    /// The file's name when it was filed.
    pub name: String,
    /// The frame it declares (landmarks: as written in the file; scans: the patient frame, in
    /// the units detected), where it declares one.
    pub frame: Option<String>,
    pub bytes: i64,
    pub filed_at: String,
}

/// A plan attached to a patient.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlanRecord {
    pub id: i64,
    pub name: String,
    pub plan_sha256: String,
    pub report_sha256: String,
    pub machine_sha256: String,
    pub landmarks_sha256: String,
    pub scan_sha256: Option<String>,
    /// The check's verdict: every session within every limit.
    pub feasible: bool,
    /// The vertebrae's major Cobb angle before, and with all of the correction (deg).
    pub cobb_before_deg: f64,
    pub cobb_after_deg: f64,
    /// When the check wrote its report (UTC, RFC 3339).
    pub checked_at: String,
    pub attached_at: String,
    /// The plan this one revises (a new version of it: its remaining sessions planned again),
    /// and why; `None` for a plan of its own.
    pub revises: Option<i64>,
    pub reason: Option<String>,
    /// The course's session its session 1 is (1 for the plan that starts the course; a
    /// revision after session 4 of its plan starts at 5).
    pub first_session: i64,
    /// The patient's torso revision it was planned on (its plan file's `[torso]`), if any.
    pub torso_revision: Option<i64>,
}

/// What makes an attached plan a version of another: [`Store::attach_revision`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlanVersion {
    /// The plan it revises (the patient's).
    pub revises: i64,
    /// Why, in words.
    pub reason: String,
    /// The course's session its session 1 is.
    pub first_session: i64,
}

impl PlanRecord {
    /// The check's verdict in words.
    pub fn verdict(&self) -> &'static str {
        if self.feasible {
            "feasible"
        } else {
            "not feasible"
        }
    }
}

fn invalid(field: &'static str, why: String) -> ClinicError {
    ClinicError::Invalid { field, why }
}

fn read(path: &Path, field: &'static str) -> Result<Vec<u8>, ClinicError> {
    std::fs::read(path).map_err(|e| invalid(field, format!("{}: {e}", path.display())))
}

fn name_of(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into(),
    )
}

/// Store `content` once by its hash, and the patient's row for it under `kind`, in the caller's
/// transaction; its hash.
fn file_in(
    tx: &mut Tx,
    patient: i64,
    content: &[u8],
    kind: &str,
    name: &str,
    frame: Option<&str>,
) -> Result<String, DbError> {
    let sha = sha256(content);
    if tx
        .row(
            "SELECT 1 FROM files WHERE sha256 = $1",
            &[sha.as_str().into()],
        )?
        .is_none()
    {
        tx.exec(
            "INSERT INTO files (sha256, bytes, content) VALUES ($1, $2, $3)",
            &[
                sha.as_str().into(),
                (content.len() as i64).into(),
                content.into(),
            ],
        )?;
    }
    if tx
        .row(
            "SELECT 1 FROM patient_files WHERE patient_id = $1 AND sha256 = $2 AND kind = $3",
            &[patient.into(), sha.as_str().into(), kind.into()],
        )?
        .is_none()
    {
        tx.exec(
            "INSERT INTO patient_files (patient_id, sha256, kind, name, frame, filed_at) \
             VALUES ($1, $2, $3, $4, $5, {now})",
            &[
                patient.into(),
                sha.as_str().into(),
                kind.into(),
                name.into(),
                frame.into(),
            ],
        )?;
    }
    Ok(sha)
}

/// The codes of the patients who have the file `sha` as `kind`.
fn holders(tx: &mut Tx, sha: &str, kind: &str) -> Result<Vec<String>, DbError> {
    tx.rows(
        "SELECT p.code FROM patient_files f JOIN patients p ON p.id = f.patient_id \
         WHERE f.sha256 = $1 AND f.kind = $2 ORDER BY p.code",
        &[sha.into(), kind.into()],
    )?
    .iter()
    .map(|r| r.text(0))
    .collect()
}

impl Store {
    /// File the patient's torso scan and its landmarks, each by its SHA-256 with the frame it
    /// declares. Both are read first as the planner reads them (a mesh; landmarks in a declared
    /// frame and unit with every vertebra): a file that does not load is refused, nothing
    /// written. Their hashes.
    pub fn add_scan(
        &mut self,
        code: &str,
        scan: &Path,
        landmarks: &Path,
    ) -> Result<(String, String), ClinicError> {
        let mesh = crate::io::mesh_io::load_mesh(scan, None)
            .map_err(|e| invalid("scan", e.to_string()))?;
        let lm = crate::io::landmarks::load_landmarks(landmarks)
            .map_err(|e| invalid("landmarks", e.to_string()))?;
        let (scan_bytes, lm_bytes) = (read(scan, "scan")?, read(landmarks, "landmarks")?);
        let scan_frame = format!(
            "patient (a mesh declares no frame), units {:?}{}",
            mesh.units,
            if mesh.units_detected {
                " (detected)"
            } else {
                ""
            }
        );
        let mut tx = self.conn.write().map_err(sql("starting to file a scan"))?;
        let patient = patient_id(&mut tx, code)?;
        let s = file_in(
            &mut tx,
            patient,
            &scan_bytes,
            "scan",
            &name_of(scan),
            Some(&scan_frame),
        )
        .map_err(sql("filing a scan"))?;
        let l = file_in(
            &mut tx,
            patient,
            &lm_bytes,
            "landmarks",
            &name_of(landmarks),
            Some(&lm.frame),
        )
        .map_err(sql("filing landmarks"))?;
        let detail = format!(
            "scan {} ({s}), landmarks {} ({l}, frame {})",
            name_of(scan),
            name_of(landmarks),
            lm.frame
        );
        audit(
            &mut tx,
            &self.user,
            "insert",
            "patient_files",
            code,
            &detail,
        )?;
        tx.commit().map_err(sql("committing a scan"))?;
        Ok((s, l))
    }

    /// Attach the plan checked into `dir` (`scolio plan check --out-dir DIR`: its report.json
    /// and inputs.json) to the patient under `code`. Refused, nothing written: a folder that is
    /// not a check's; a plan, machine or landmarks file changed since the check (their hashes
    /// differ from inputs.json); a plan of a scan or landmarks that are not this patient's
    /// (their hashes are not among the patient's files); a plan attached already.
    pub fn attach_plan(&mut self, code: &str, dir: &Path) -> Result<PlanRecord, ClinicError> {
        self.attach(code, dir, None)
    }

    /// Attach the plan checked into `dir` as a new version of the patient's plan
    /// `version.revises` (`scolio clinic plan attach --revises`, and `course update`'s
    /// revisions), refused as [`Store::attach_plan`] refuses, and where it loosens a limit of
    /// the plan it revises (a revision may keep or tighten each, never loosen one).
    pub fn attach_revision(
        &mut self,
        code: &str,
        dir: &Path,
        version: &PlanVersion,
    ) -> Result<PlanRecord, ClinicError> {
        self.attach(code, dir, Some(version))
    }

    fn attach(
        &mut self,
        code: &str,
        dir: &Path,
        version: Option<&PlanVersion>,
    ) -> Result<PlanRecord, ClinicError> {
        let not_a_check = |e: String| {
            invalid(
                "plan",
                format!("{}: not a plan check's folder ({e})", dir.display()),
            )
        };
        let inputs = PlanInputs::read(dir).map_err(not_a_check)?;
        let report_path = dir.join("report.json");
        let report_bytes = read(&report_path, "plan")?;
        let report: serde_json::Value = serde_json::from_slice(&report_bytes)
            .map_err(|e| not_a_check(format!("report.json: {e}")))?;
        let figure = |key: &str| -> Result<f64, ClinicError> {
            report[key]
                .as_f64()
                .ok_or_else(|| not_a_check(format!("report.json has no {key}")))
        };
        let (before, after) = (figure("cobb_before_deg")?, figure("cobb_after_deg")?);
        let feasible = report["feasible"]
            .as_bool()
            .ok_or_else(|| not_a_check("report.json has no verdict".into()))?;
        let name = report["name"].as_str().unwrap_or("plan").to_string();
        let checked_at = std::fs::metadata(&report_path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or_else(
                || "unknown".to_string(),
                |d| super::course::rfc3339_ms(d.as_millis() as i64),
            );
        // The plan and its machine as they were checked.
        let unchanged = |f: &crate::plan::file::InputFile| -> Result<Vec<u8>, ClinicError> {
            let bytes = read(&f.path, "plan")?;
            if sha256(&bytes) != f.sha256 {
                return Err(invalid(
                    "plan",
                    format!(
                        "{}: changed since the check (its SHA-256 is not the {} inputs.json recorded): check the plan again",
                        f.path.display(),
                        f.sha256
                    ),
                ));
            }
            Ok(bytes)
        };
        let plan_bytes = unchanged(&inputs.plan)?;
        let machine_bytes = unchanged(&inputs.machine)?;
        let plan_file = plan_file_of(&plan_bytes, &inputs.plan.path)?;
        if let Some(v) = version {
            self.check_revision(code, v, &plan_file, dir)?;
        }
        let torso_revision = plan_file.torso.and_then(|t| t.revision);
        let mut tx = self
            .conn
            .write()
            .map_err(sql("starting to attach a plan"))?;
        let patient = patient_id(&mut tx, code)?;
        // The plan's spine and scan are the patient's.
        let mut of_patient = |sha: &str, kind: &str| -> Result<(), ClinicError> {
            let who = holders(&mut tx, sha, kind).map_err(sql("looking the scan up"))?;
            if who.iter().any(|c| c == code) {
                return Ok(());
            }
            let whose = if who.is_empty() {
                "no patient's".to_string()
            } else {
                format!("{}'s", who.join(", "))
            };
            Err(invalid(
                "plan",
                format!(
                    "{}: a plan of another scan: its {kind} (SHA-256 {sha}) are not among {code}'s files but {whose} (file the patient's with `scolio clinic scan add`); nothing was written",
                    dir.display()
                ),
            ))
        };
        of_patient(&inputs.landmarks.sha256, "landmarks")?;
        if let Some(scan) = &inputs.scan {
            of_patient(&scan.sha256, "scan")?;
        }
        let attached = tx
            .row(
                "SELECT id FROM plans WHERE patient_id = $1 AND report_sha256 = $2",
                &[patient.into(), sha256(&report_bytes).into()],
            )
            .map_err(sql("looking the plan up"))?;
        if let Some(r) = attached {
            return Err(invalid(
                "plan",
                format!(
                    "{}: attached already, as plan {} of {code}; nothing was written",
                    dir.display(),
                    r.int(0).map_err(sql("reading a plan"))?
                ),
            ));
        }
        let put = |tx: &mut Tx, bytes: &[u8], kind: &str, path: &Path| {
            file_in(tx, patient, bytes, kind, &name_of(path), None).map_err(sql("filing a plan"))
        };
        let plan_sha = put(&mut tx, &plan_bytes, "plan", &inputs.plan.path)?;
        let report_sha = put(&mut tx, &report_bytes, "report", &report_path)?;
        let machine_sha = put(&mut tx, &machine_bytes, "machine", &inputs.machine.path)?;
        let id = tx
            .row(
                "INSERT INTO plans (patient_id, name, plan_sha256, report_sha256, machine_sha256, \
                 landmarks_sha256, scan_sha256, feasible, cobb_before_deg, cobb_after_deg, \
                 checked_at, attached_at, revises, first_session, torso_revision, reason) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, {now}, $12, $13, $14, \
                 $15) RETURNING id",
                &[
                    patient.into(),
                    name.as_str().into(),
                    plan_sha.as_str().into(),
                    report_sha.as_str().into(),
                    machine_sha.as_str().into(),
                    inputs.landmarks.sha256.as_str().into(),
                    inputs.scan.as_ref().map(|s| s.sha256.as_str()).into(),
                    feasible.into(),
                    before.into(),
                    after.into(),
                    checked_at.as_str().into(),
                    version.map(|v| v.revises).into(),
                    version.map_or(1, |v| v.first_session).into(),
                    torso_revision.into(),
                    version.map(|v| v.reason.as_str()).into(),
                ],
            )
            .and_then(|r| r.map_or(Err(DbError::other("no id".into())), |r| r.int(0)))
            .map_err(sql("attaching a plan"))?;
        let mut detail = format!(
            "plan {id} \"{name}\" from {}: {}, Cobb {before:.1} -> {after:.1} deg",
            dir.display(),
            if feasible { "feasible" } else { "not feasible" }
        );
        if let Some(v) = version {
            detail += &format!(
                ", revising plan {} from the course's session {}: {}",
                v.revises, v.first_session, v.reason
            );
        }
        audit(&mut tx, &self.user, "insert", "plans", code, &detail)?;
        tx.commit().map_err(sql("committing a plan"))?;
        self.plans(code)?
            .into_iter()
            .find(|p| p.id == id)
            .ok_or_else(|| ClinicError::Sql("reading a plan", DbError::other("gone".into())))
    }

    /// A revision's plan against the plan it revises: the patient's, and no limit loosened.
    fn check_revision(
        &mut self,
        code: &str,
        v: &PlanVersion,
        new: &crate::plan::file::PlanFile,
        dir: &Path,
    ) -> Result<(), ClinicError> {
        if v.first_session < 1 {
            return Err(invalid(
                "plan",
                format!("a first session {}: sessions count from 1", v.first_session),
            ));
        }
        let old = self
            .plans(code)?
            .into_iter()
            .find(|p| p.id == v.revises)
            .ok_or_else(|| {
                invalid(
                    "plan",
                    format!(
                        "{code} has no plan {} to revise; nothing was written",
                        v.revises
                    ),
                )
            })?;
        let old_bytes = self.file_content(&old.plan_sha256)?;
        let old_file = plan_file_of(&old_bytes, Path::new(&old.name))?;
        let looser = crate::plan::revise::loosened(&old_file.limits, &new.limits);
        if !looser.is_empty() {
            return Err(invalid(
                "plan",
                format!(
                    "{}: a revision of plan {} may not loosen a limit ({}); nothing was written",
                    dir.display(),
                    v.revises,
                    looser.join(", ")
                ),
            ));
        }
        Ok(())
    }

    /// The patient's plans, in the order they were attached.
    pub fn plans(&mut self, code: &str) -> Result<Vec<PlanRecord>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing the plans"))?;
        let patient = patient_id(&mut tx, code)?;
        tx.rows(
            "SELECT id, name, plan_sha256, report_sha256, machine_sha256, landmarks_sha256, \
             scan_sha256, feasible, cobb_before_deg, cobb_after_deg, checked_at, attached_at, \
             revises, first_session, torso_revision, reason \
             FROM plans WHERE patient_id = $1 ORDER BY id",
            &[patient.into()],
        )
        .map_err(sql("listing the plans"))?
        .iter()
        .map(plan_row)
        .collect::<Result<_, _>>()
        .map_err(sql("reading a plan"))
    }

    /// The patient's files (without their content), in the order they were filed.
    pub fn files(&mut self, code: &str) -> Result<Vec<PatientFile>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("listing the files"))?;
        let patient = patient_id(&mut tx, code)?;
        tx.rows(
            "SELECT f.sha256, f.kind, f.name, f.frame, c.bytes, f.filed_at FROM patient_files f \
             JOIN files c ON c.sha256 = f.sha256 WHERE f.patient_id = $1 \
             ORDER BY f.filed_at, f.kind, f.sha256",
            &[patient.into()],
        )
        .map_err(sql("listing the files"))?
        .iter()
        .map(|r| -> Result<PatientFile, DbError> {
            Ok(PatientFile {
                sha256: r.text(0)?,
                kind: r.text(1)?,
                name: r.text(2)?,
                frame: r.opt_text(3)?,
                bytes: r.int(4)?,
                filed_at: r.text(5)?,
            })
        })
        .collect::<Result<_, _>>()
        .map_err(sql("reading a file"))
    }

    /// A stored file's bytes, checked against their hash as they are read.
    pub fn file_content(&mut self, sha: &str) -> Result<Vec<u8>, ClinicError> {
        let mut tx = self.conn.read().map_err(sql("reading a file"))?;
        let bytes = tx
            .row("SELECT content FROM files WHERE sha256 = $1", &[sha.into()])
            .and_then(|r| r.map(|r| r.opt_blob(0)).transpose())
            .map_err(sql("reading a file"))?
            .flatten()
            .ok_or_else(|| invalid("file", format!("no file {sha}")))?;
        if sha256(&bytes) != sha {
            return Err(invalid(
                "file",
                format!(
                    "{sha}: the stored bytes do not hash to their address: the store is damaged"
                ),
            ));
        }
        Ok(bytes)
    }
}

/// A stored or checked plan file's bytes read as a plan file (its paths are not used).
pub(super) fn plan_file_of(
    bytes: &[u8],
    path: &Path,
) -> Result<crate::plan::file::PlanFile, ClinicError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| invalid("plan", format!("{}: not UTF-8 ({e})", path.display())))?;
    crate::plan::file::parse_plan(text, path).map_err(|e| invalid("plan", e.to_string()))
}

fn plan_row(r: &Row) -> Result<PlanRecord, DbError> {
    Ok(PlanRecord {
        id: r.int(0)?,
        name: r.text(1)?,
        plan_sha256: r.text(2)?,
        report_sha256: r.text(3)?,
        machine_sha256: r.text(4)?,
        landmarks_sha256: r.text(5)?,
        scan_sha256: r.opt_text(6)?,
        feasible: r.int(7)? != 0,
        cobb_before_deg: r.real(8)?,
        cobb_after_deg: r.real(9)?,
        checked_at: r.text(10)?,
        attached_at: r.text(11)?,
        revises: r.opt_int(12)?,
        first_session: r.int(13)?,
        torso_revision: r.opt_int(14)?,
        reason: r.opt_text(15)?,
    })
}
