//! The course report (`scolio clinic course report`, docs/clinic.md "The course report"): a
//! patient's sessions in the order they started, each planned against achieved (the rings at
//! the hold, the forces, the vertebrae's Cobb estimate) with the torso identified at each ring,
//! and across the course the Cobb angle over time: the sessions' estimates and the
//! radiographs' measurements on one figure. `report.json` holds it all; `report.html` shows it.

use super::session::{RINGS, SessionRecord};
use super::{ClinicError, Patient, Radiograph, Store};
use crate::plan::report::esc;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One point of the Cobb angle over the course.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CobbPoint {
    /// The day, YYYY-MM-DD (UTC for a session: the day it started).
    pub date: String,
    /// Days since the course's first point, fractional: a session at its start, a radiograph
    /// (a date without a time) at noon UTC of its day.
    pub day: f64,
    /// "estimate" (a session's, the model's vertebrae at the hold with the rings as achieved)
    /// or "radiograph" (a clinician's measurement).
    pub kind: &'static str,
    pub cobb_deg: f64,
    /// The session's number, for an estimate.
    pub session: Option<i64>,
}

/// A session as the report shows it: the record, and when it started, in words.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CourseSession {
    /// UTC, RFC 3339.
    pub started_at: String,
    #[serde(flatten)]
    pub record: SessionRecord,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CourseReport {
    pub patient: Patient,
    pub sessions: Vec<CourseSession>,
    pub radiographs: Vec<Radiograph>,
    /// Estimates and measurements together, in time order.
    pub cobb_over_time: Vec<CobbPoint>,
    /// The patient's torso learnt from the sessions, each revision with its session and reason
    /// (`course update`), oldest first.
    pub torso_revisions: Vec<super::torso::TorsoRevision>,
    /// The patient's plans in the order they were attached, each version with the plan it
    /// revises and why (docs/clinic.md "Plan versions").
    pub plans: Vec<super::files::PlanRecord>,
}

impl CourseReport {
    /// Session `session`'s vertebral Cobb angle at its hold on the torso learnt up to it (its
    /// torso revision's), where it made one.
    pub fn predicted_deg(&self, session: i64) -> Option<f64> {
        self.torso_revisions
            .iter()
            .find(|v| v.session_id == Some(session))
            .and_then(|v| v.cobb_predicted_deg)
    }
}

/// UTC, RFC 3339 with milliseconds, of a time in ms since 1970.
pub fn rfc3339_ms(unix_ms: i64) -> String {
    chrono::DateTime::from_timestamp_millis(unix_ms).map_or_else(
        || format!("{unix_ms} ms since 1970"),
        |t| t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
    )
}

fn day_of(date: &str) -> Option<chrono::NaiveDate> {
    chrono::NaiveDate::parse_from_str(date, "%Y-%m-%d").ok()
}

impl Store {
    /// The patient's course: the patient, their radiographs and their sessions, each read in
    /// a read transaction of its own.
    pub fn course(&mut self, code: &str) -> Result<CourseReport, ClinicError> {
        let patient = self.patient(code)?;
        let radiographs = self.radiographs(code)?;
        let sessions: Vec<CourseSession> = self
            .sessions(code)?
            .into_iter()
            .map(|record| CourseSession {
                started_at: rfc3339_ms(record.started_unix_ms),
                record,
            })
            .collect();
        // Each point at its time (ms since 1970): a session's start; a radiograph, which has a
        // date and no time, at noon UTC of its day.
        let mut points: Vec<(i64, CobbPoint)> = Vec::new();
        for s in &sessions {
            let (Some(cobb), Some(start)) = (
                s.record.cobb_achieved_deg,
                chrono::DateTime::from_timestamp_millis(s.record.started_unix_ms),
            ) else {
                continue;
            };
            points.push((
                s.record.started_unix_ms,
                CobbPoint {
                    date: start.date_naive().format("%Y-%m-%d").to_string(),
                    day: 0.0,
                    kind: "estimate",
                    cobb_deg: cobb,
                    session: Some(s.record.id),
                },
            ));
        }
        for r in &radiographs {
            if let Some(noon) = day_of(&r.date).and_then(|d| d.and_hms_opt(12, 0, 0)) {
                points.push((
                    noon.and_utc().timestamp_millis(),
                    CobbPoint {
                        date: r.date.clone(),
                        day: 0.0,
                        kind: "radiograph",
                        cobb_deg: r.cobb_deg,
                        session: None,
                    },
                ));
            }
        }
        points.sort_by_key(|(ms, p)| (*ms, p.kind));
        let first = points.first().map(|(ms, _)| *ms);
        let cobb_over_time = points
            .into_iter()
            .map(|(ms, mut p)| {
                p.day = first.map_or(0.0, |f| (ms - f) as f64 / 86_400_000.0);
                p
            })
            .collect();
        let torso_revisions = self.torso_revisions(code)?;
        let plans = self.plans(code)?;
        Ok(CourseReport {
            patient,
            sessions,
            radiographs,
            cobb_over_time,
            torso_revisions,
            plans,
        })
    }
}

/// Write `report.json` and `report.html` of the patient's course into `dir`.
pub fn write_course_report(dir: &Path, report: &CourseReport) -> Result<Vec<PathBuf>, String> {
    let at = |p: &Path, e: &dyn std::fmt::Display| format!("{}: {e}", p.display());
    std::fs::create_dir_all(dir).map_err(|e| at(dir, &e))?;
    let json = dir.join("report.json");
    let text = serde_json::to_string_pretty(report).map_err(|e| at(&json, &e))?;
    std::fs::write(&json, text + "\n").map_err(|e| at(&json, &e))?;
    let html = dir.join("report.html");
    std::fs::write(&html, course_html(report)?).map_err(|e| at(&html, &e))?;
    Ok(vec![json, html])
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "&ndash;".to_string(), |v| format!("{v:.digits$}"))
}

/// The report as one HTML page, its figure inline as SVG.
pub fn course_html(r: &CourseReport) -> Result<String, String> {
    let p = &r.patient;
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html><head><meta charset=utf-8><title>Course of {code}</title><style>
body{{font-family:sans-serif;margin:2em;max-width:80em}} table{{border-collapse:collapse;margin-bottom:1em}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}} .bad{{color:#a11;font-weight:bold}}
figure{{display:inline-block;margin:0 1em 1em 0}}
</style></head><body><h1>Course of {code}</h1>
<p>Born {born}, sex {sex}, curve {curve}, Risser {risser}. {n} sessions, {m} radiographs.</p>
<p>The Cobb estimates are the model's: the vertebrae where the machine's torso puts them with the
rings held as planned or as achieved at each session's hold. A rig measures no vertebra; the
radiographs are the measurements.</p>",
        code = esc(&p.code),
        born = p.birth_year,
        sex = esc(&p.sex),
        curve = esc(&p.curve_type),
        risser = p.risser,
        n = r.sessions.len(),
        m = r.radiographs.len(),
    );
    h += "<h2>Cobb angle over the course</h2>";
    h += &cobb_figure(r)?;
    h += "<h2>Sessions</h2><p>The vertebrae's Cobb angle at each hold: planned and achieved on the \
          torso of the plan it delivered (the machine file's, or the learnt torso a plan version \
          was made on), predicted on the torso learnt up to that session.</p>\
          <table><tr><th>#</th><th>started (UTC)</th><th>plan: its session</th>\
          <th>duration (s)</th><th>ended</th><th>peak pad (N)</th><th>peak actuator (N)</th>\
          <th>emergency stops</th><th>Cobb planned (deg)</th><th>Cobb achieved (deg)</th>\
          <th>Cobb predicted, learnt torso (deg)</th></tr>";
    for s in &r.sessions {
        let x = &s.record;
        let predicted = r.predicted_deg(x.id);
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{:.1} (pad {})</td>\
             <td>{:.1} (actuator {})</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            x.id,
            esc(&s.started_at),
            match (x.plan_id, x.plan_session) {
                (Some(p), Some(n)) => format!("{p}: {n}"),
                (None, Some(n)) => format!("&ndash;: {n}"),
                (Some(p), None) => format!("{p}: &ndash;"),
                (None, None) => "&ndash;".into(),
            },
            x.duration_s,
            if x.interrupted {
                "<span class=bad>interrupted</span>"
            } else {
                "cleanly"
            },
            x.peak_pad_n,
            x.peak_pad,
            x.peak_actuator_n,
            x.peak_actuator,
            x.emergency_stops.len(),
            opt(x.cobb_planned_deg, 1),
            opt(x.cobb_achieved_deg, 1),
            opt(predicted, 1),
        );
    }
    h += "</table><h2>Each ring at the hold, planned against achieved</h2>\
          <p>Position in {H} (mm); the torso's stiffness identified at the ring at the session's hold \
          (N/mm for x, y, z), &ndash; where it is withheld (no contact or no excitation: no estimate).</p>\
          <table><tr><th>#</th><th>ring</th><th>planned x, y, z</th><th>achieved x, y, z</th>\
          <th>error (mm)</th><th>k_x</th><th>k_y</th><th>k_z</th></tr>";
    for s in &r.sessions {
        for g in &s.record.rings {
            let xyz = |v: &Option<[f64; 6]>| {
                v.map_or("&ndash;".into(), |v| {
                    format!("{:.1}, {:.1}, {:.1}", v[0], v[1], v[2])
                })
            };
            let err = match (g.planned, g.achieved) {
                (Some(a), Some(b)) => format!(
                    "{:.2}",
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                ),
                _ => "&ndash;".into(),
            };
            let k = |i: usize| opt(g.stiffness[i].map(|k| k * 1e-3), 2);
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{err}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                s.record.id,
                esc(&g.ring),
                xyz(&g.planned),
                xyz(&g.achieved),
                k(0),
                k(1),
                k(2)
            );
        }
    }
    h += "</table><h2>The torso learnt from the sessions</h2>\
          <p>Each revision is the belief on the patient's torso given every session used up to it \
          (<code>scolio clinic course update</code>): a scale on the plan's torso for the tissue \
          under each ring's pads and for the spine, with its relative standard deviation.</p>";
    if r.torso_revisions.is_empty() {
        h += "<p>No revision yet: the plan's torso stands.</p>";
    } else {
        h += "<table><tr><th>revision</th><th>session</th><th>sessions used</th>";
        for name in crate::plan::adapt::SCALE_NAMES {
            let _ = write!(h, "<th>{name}</th>");
        }
        h += "<th>Cobb at its hold, learnt torso (deg)</th><th>reason</th></tr>";
        for v in &r.torso_revisions {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td>",
                v.revision,
                v.session_id.map_or("&ndash;".into(), |s| s.to_string()),
                v.sessions_used
            );
            for i in 0..crate::plan::adapt::SCALES {
                let _ = write!(
                    h,
                    "<td>&times;{:.3} &plusmn; {:.0} %</td>",
                    v.belief.scale(i),
                    v.belief.sd(i) * 100.0
                );
            }
            let _ = write!(
                h,
                "<td>{}</td><td style=\"text-align:left\">{}</td></tr>",
                opt(v.cobb_predicted_deg, 1),
                esc(&v.note)
            );
        }
        h += "</table>";
    }
    h += "<h2>Plans</h2>";
    if r.plans.is_empty() {
        h += "<p>No plan attached.</p>";
    } else {
        h += "<table><tr><th>plan</th><th>name</th><th>verdict</th><th>Cobb before, after (deg)</th>\
              <th>revises</th><th>from the course's session</th><th>torso revision</th>\
              <th>reason</th></tr>";
        for p in &r.plans {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.1}, {:.1}</td><td>{}</td><td>{}</td>\
                 <td>{}</td><td style=\"text-align:left\">{}</td></tr>",
                p.id,
                esc(&p.name),
                p.verdict(),
                p.cobb_before_deg,
                p.cobb_after_deg,
                p.revises.map_or("&ndash;".into(), |x| format!("plan {x}")),
                p.first_session,
                p.torso_revision.map_or("&ndash;".into(), |x| x.to_string()),
                esc(p.reason.as_deref().unwrap_or(""))
            );
        }
        h += "</table>";
    }
    h += "<h2>Radiographs</h2><table><tr><th>date</th><th>Cobb (deg)</th><th>measured by</th></tr>";
    for x in &r.radiographs {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{:.1}</td><td>{}</td></tr>",
            esc(&x.date),
            x.cobb_deg,
            esc(&x.measurer)
        );
    }
    h += "</table><p><code>report.json</code> holds all of the above.</p></body></html>\n";
    debug_assert_eq!(RINGS.len(), 3);
    Ok(h)
}

#[cfg(feature = "figures")]
fn cobb_figure(r: &CourseReport) -> Result<String, String> {
    let line = |kind: &str, color| -> crate::plan::report::Line {
        let label = if kind == "estimate" {
            "sessions' estimates (model)"
        } else {
            "radiographs (measured)"
        };
        (
            label.into(),
            color,
            r.cobb_over_time
                .iter()
                .filter(|p| p.kind == kind)
                .map(|p| (p.day, p.cobb_deg))
                .collect(),
        )
    };
    crate::plan::report::chart_with_points(
        "Cobb angle over the course",
        "days since the first",
        "major Cobb angle (deg)",
        &[
            line("estimate", plotters::style::RGBColor(31, 119, 180)),
            line("radiograph", plotters::style::RGBColor(214, 39, 40)),
        ],
    )
}

#[cfg(not(feature = "figures"))]
fn cobb_figure(_: &CourseReport) -> Result<String, String> {
    Ok("<p>(This build has no figures: feature <code>figures</code>.)</p>".into())
}
