//! What `scolio plan check` writes (docs/plans.md): `report.json` (the whole check), `report.html`
//! (the verdict, the moves, each session's margins, and the figures a clinician reads: the spine
//! before and after in coronal and sagittal view, the Cobb angle per session, each limit's margin
//! per session), each session's machine trajectory (`session_NN.toml`, the machine trajectory
//! format, ready for the rig) and the corrected landmarks (`corrected.landmarks.json`).

use super::check::{LIMIT_NAMES, PlanCheck};
use super::{DRIVEN_RING_NAMES, Plan};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Write the check's files into `dir`; returns their paths.
pub fn write_report(dir: &Path, plan: &Plan, check: &PlanCheck) -> Result<Vec<PathBuf>, String> {
    let at = |p: &Path, e: &dyn std::fmt::Display| format!("{}: {e}", p.display());
    std::fs::create_dir_all(dir).map_err(|e| at(dir, &e))?;
    let mut out = Vec::new();
    let json = dir.join("report.json");
    let text = serde_json::to_string_pretty(check).map_err(|e| at(&json, &e))?;
    std::fs::write(&json, text + "\n").map_err(|e| at(&json, &e))?;
    out.push(json);
    for (i, s) in plan.sessions.iter().enumerate() {
        let path = dir.join(format!("session_{:02}.toml", i + 1));
        let t = super::check::trajectory_of(plan, &check.moves, s)?;
        let comment = format!(
            "{}: session {} of {}, {:.0} % of the correction (ramp {} s, hold {} s, release {} s).\nA machine trajectory of {{B_k}} in {{A_k}} for each SGP (docs/cli.md, \"Machine files\"), written by scolio plan check.",
            plan.name,
            i + 1,
            plan.sessions.len(),
            s.fraction * 100.0,
            s.ramp_s,
            s.hold_s,
            s.release_s
        );
        std::fs::write(
            &path,
            crate::io::machine_toml::machine_trajectory_toml(&t, &comment),
        )
        .map_err(|e| at(&path, &e))?;
        out.push(path);
    }
    // The last session's vertebrae, where the torso puts them (not the rings' curve).
    let last = plan.sessions.last().map_or(1.0, |s| s.fraction);
    let (corrected, _, _) = super::vertebrae_at(&plan.machine, &plan.torso, &check.moves, last)?;
    let landmarks = dir.join("corrected.landmarks.json");
    let named: Vec<(&str, crate::model::pose::Vec3)> = crate::patient::spine::VERTEBRAE
        .iter()
        .zip(&corrected.centres)
        .map(|(n, c)| (*n, *c))
        .collect();
    crate::io::landmarks::write_landmarks(
        &landmarks,
        &format!(
            "{}: the vertebrae at the last session's hold, where the torso puts them",
            plan.name
        ),
        false,
        &named,
        check.sessions.last().map(|s| s.cobb_deg),
        Some(serde_json::json!({
            "by": "scolio plan check",
            "vertebrae": "the spine chain's static equilibrium with the rings at the last session's targets",
            "ring_moves": check.moves,
        })),
    )
    .map_err(|e| e.to_string())?;
    out.push(landmarks);
    let html = dir.join("report.html");
    std::fs::write(&html, report_html(plan, check)?).map_err(|e| at(&html, &e))?;
    out.push(html);
    Ok(out)
}

/// Text as HTML shows it (`&`, `<`, `>` escaped).
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The HTML report, figures inline as SVG.
pub fn report_html(plan: &Plan, c: &PlanCheck) -> Result<String, String> {
    let mut h = summary_html(c);
    moves_table(&mut h, c);
    sessions_table(&mut h, c);
    h += "</table><h2>Figures</h2>";
    h += &figures(plan, c)?;
    h += "<h2>Files</h2><p><code>report.json</code> (all of the above), <code>session_NN.toml</code> (each session's machine trajectory, ready for the rig), <code>corrected.landmarks.json</code> (the spine with all of the correction).</p></body></html>\n";
    Ok(h)
}

/// The verdict: feasible, or the first limit passed (or the target out of reach).
fn verdict_html(c: &PlanCheck) -> String {
    if c.feasible {
        "<p class=ok>Feasible: every session stays within every limit.</p>".to_string()
    } else {
        let v = c.first_violation.as_ref();
        format!(
        "<p class=bad>Not feasible. {}</p>",
        v.map_or(String::new(), |v| esc(&if v.by == "planner" {
            format!(
                "The target of {:.1} deg is out of reach ({}): the moves reach {:.1} deg.",
                v.allowed, v.at, v.value
            )
        } else {
            format!(
                "First limit passed: {} at {} in session {} at t = {:.2} s ({}: {:.1} against {:.1}).",
                v.limit, v.at, v.session, v.t_s, v.by, v.value, v.allowed
            )
        }))
    )
    }
}

/// The document's head, the verdict and the summary of the correction.
fn summary_html(c: &PlanCheck) -> String {
    let mut h = String::new();
    let verdict = verdict_html(c);
    let _ = write!(
        h,
        "<!doctype html><html><head><meta charset=utf-8><title>{name}</title><style>
body{{font-family:sans-serif;margin:2em;max-width:70em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}} .ok{{color:#186a1e;font-weight:bold}}
.bad{{color:#a11;font-weight:bold}} .neg{{background:#f6d0d0}} figure{{display:inline-block;margin:0 1em 1em 0}}
</style></head><body><h1>{name}</h1>{verdict}
<p>Major curve of the vertebrae (where the torso puts them, the rings held at their moves): {before:.1} deg
before; {after:.1} deg with all of the correction{target}, a correction of {pct:.0} % ({grade}). Largest
fraction of the correction within every limit: {frac:.1} % (Cobb angle {cobb_f:.1} deg). Controllers
of the closed loop: {ctrl} (its plant's mass matrix: {mass}). Static torso load at the full correction: peak pad {pad:.1} N.</p>
<p>In-brace correction is judged against published thresholds: at least 40 % is often cited as a good
in-brace correction, under 20 % as poor (bracing cohorts; a cut-off of 28.8 % predicted outcome in one cohort
of 207). The model's calibration reproduces a Boston brace's 37 % at 58 N (Chase et al., Spine 14 (1989) 636).</p>",
        name = esc(&c.name),
        before = c.cobb_before_deg,
        after = c.cobb_after_deg,
        pct = 100.0 * (c.cobb_before_deg - c.cobb_after_deg) / c.cobb_before_deg.max(1e-9),
        grade = {
            let p = 100.0 * (c.cobb_before_deg - c.cobb_after_deg) / c.cobb_before_deg.max(1e-9);
            if p >= 40.0 {
                "good: at least 40 %"
            } else if p < 20.0 {
                "poor: under 20 %"
            } else {
                "fair: 20 to 40 %"
            }
        },
        target = c
            .target_cobb_deg
            .map_or(String::new(), |t| format!(" (target {t:.1} deg)")),
        frac = c.feasible_fraction * 100.0,
        cobb_f = c.cobb_at_feasible_fraction_deg,
        ctrl = esc(&c.controller),
        mass = c.mass_matrix,
        pad = c.peak_static_pad_n,
    );
    h
}

/// The rings' moves in the patient's frame.
fn moves_table(h: &mut String, c: &PlanCheck) {
    *h += "<h2>The rings' moves (patient frame)</h2><table><tr><th>ring at</th><th>coronal (mm, + left)</th><th>sagittal (mm, + anterior)</th><th>axial (mm, + cranial)</th><th>derotation (deg)</th></tr>";
    for (v, m) in DRIVEN_RING_NAMES.iter().zip(&c.moves) {
        let _ = write!(
            *h,
            "<tr><td>{v}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td></tr>",
            m.coronal_mm, m.sagittal_mm, m.axial_mm, m.derotation_deg
        );
    }
}

/// Every session's row: its limits by the inverse dynamics and the closed loop, the hold's.
fn sessions_table(h: &mut String, c: &PlanCheck) {
    *h += "</table><h2>Sessions</h2><p>Margin = limit less peak; the inverse dynamics (ID) is what the motion needs, the closed loop (CL) what the exoskeleton with its controllers does. Red: passed.</p><table><tr><th>session</th><th>fraction</th><th>Cobb (deg)</th>";
    for name in LIMIT_NAMES {
        let _ = write!(*h, "<th>{name} ID</th>");
    }
    for name in &LIMIT_NAMES[..3] {
        let _ = write!(*h, "<th>{name} CL</th>");
    }
    *h += "<th>CL rms error (mm)</th><th>stopped</th><th>CL at the hold: Cobb (deg), rings' error T11 / T7 / T4 (mm)</th>";
    for name in super::check::HOLD_LIMIT_NAMES {
        let _ = write!(*h, "<th>{name} at the hold</th>");
    }
    *h += "<th>peak pressure-time (kPa s)</th></tr>";
    for s in &c.sessions {
        session_row(h, s);
    }
}

/// One session's row of the sessions' table.
fn session_row(h: &mut String, s: &super::check::SessionCheck) {
    let _ = write!(
        *h,
        "<tr><td>{}</td><td>{:.0} %</td><td>{:.1}</td>",
        s.session,
        s.times.fraction * 100.0,
        s.cobb_deg
    );
    let cell = |p: &crate::sim::limits::LimitWatch| {
        format!(
            "<td{} title=\"{} at t = {:.2} s\">{:.1} of {:.0} {}</td>",
            if p.passed() { " class=neg" } else { "" },
            esc(&p.at),
            p.t_s,
            p.peak,
            p.allowed,
            p.unit
        )
    };
    if s.inverse_dynamics.is_empty() {
        let _ = write!(
            *h,
            "<td colspan=4 class=neg>{}</td>",
            esc(s.inverse_dynamics_error.as_deref().unwrap_or(""))
        );
    }
    for p in &s.inverse_dynamics {
        *h += &cell(p);
    }
    match &s.closed_loop {
        Some(cl) => {
            for p in &cl.limits {
                *h += &cell(p);
            }
            let e = cl.rms_error_mm;
            let _ = write!(
                h,
                "<td>{:.2} / {:.2} / {:.2}</td><td>{}</td>",
                e[0],
                e[1],
                e[2],
                esc(cl.stopped.as_deref().unwrap_or(""))
            );
            match &cl.at_hold {
                Some(a) => {
                    let _ = write!(
                        h,
                        "<td>{:.1}; {:.1} / {:.1} / {:.1}</td>",
                        a.cobb_deg, a.ring_error_mm[0], a.ring_error_mm[1], a.ring_error_mm[2]
                    );
                }
                None => *h += "<td>the run stopped before the hold's end</td>",
            }
        }
        None => *h += "<td colspan=6>closed loop not run (a preview)</td>",
    }
    for p in &s.hold_limits {
        *h += &cell(p);
    }
    let _ = write!(
        *h,
        "<td>{:.0}</td></tr>",
        s.pressure_time_kpa_s.iter().fold(0.0f64, |a, b| a.max(*b))
    );
}

/// A chart's line: its legend, colour and points.
#[cfg(feature = "figures")]
pub(crate) type Line = (String, plotters::style::RGBColor, Vec<(f64, f64)>);

/// The bundled font as the charts' sans-serif (once is enough; again is harmless).
#[cfg(feature = "figures")]
fn register_font() -> Result<(), String> {
    plotters::style::register_font(
        "sans-serif",
        plotters::style::FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    )
    .map_err(|_| "the bundled font cannot be read".to_string())
}

#[cfg(feature = "figures")]
fn figures(plan: &Plan, c: &PlanCheck) -> Result<String, String> {
    use plotters::prelude::*;
    register_font()?;
    let [coronal, sagittal] = spine_lines(plan, c)?;
    let mut h = chart(
        "Coronal plane",
        "y (mm, + to the patient's left; scale enlarged)",
        "z (mm)",
        &coronal,
    )?;
    h += &chart(
        "Sagittal plane",
        "x (mm, + anterior; scale enlarged)",
        "z (mm)",
        &sagittal,
    )?;
    h += &chart(
        "Cobb angle per session",
        "session",
        "Cobb angle (deg)",
        &[(
            "major curve at the hold".into(),
            RGBColor(31, 119, 180),
            per_session(c, &|s| s.cobb_deg),
        )],
    )?;
    h += &chart(
        "Margin of each limit per session",
        "session",
        "margin (% of the limit)",
        &margin_lines(c),
    )?;
    Ok(h)
}

/// One line chart as an inline SVG figure, with a legend.
#[cfg(feature = "figures")]
fn chart(title: &str, x: &str, y: &str, lines: &[Line]) -> Result<String, String> {
    line_chart(title, x, y, lines, false)
}

/// The same with a marker at every point (a series of few, uneven points: a course's Cobb
/// angles).
#[cfg(feature = "figures")]
pub(crate) fn chart_with_points(
    title: &str,
    x: &str,
    y: &str,
    lines: &[Line],
) -> Result<String, String> {
    register_font()?;
    line_chart(title, x, y, lines, true)
}

#[cfg(feature = "figures")]
fn line_chart(
    title: &str,
    x: &str,
    y: &str,
    lines: &[Line],
    markers: bool,
) -> Result<String, String> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (420, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let pts = lines.iter().flat_map(|l| l.2.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (a, b) in pts {
            x0 = x0.min(*a);
            x1 = x1.max(*a);
            y0 = y0.min(*b);
            y1 = y1.max(*b);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = |lo: f64, hi: f64| {
            let d = (hi - lo).max(1e-6) * 0.08;
            (lo - d, hi + d)
        };
        let (xr, yr) = (pad(x0, x1), pad(y0, y1));
        let mut ch = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(46)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|e| e.to_string())?;
        ch.configure_mesh()
            .x_desc(x)
            .y_desc(y)
            .draw()
            .map_err(|e| e.to_string())?;
        for (name, color, points) in lines {
            let color = *color;
            ch.draw_series(LineSeries::new(
                points.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
            if markers {
                ch.draw_series(points.iter().map(|p| Circle::new(*p, 4, color.filled())))
                    .map_err(|e| e.to_string())?;
            }
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(format!("<figure>{svg}</figure>"))
}

/// The spine's centres before, the rings' curve, and the vertebrae with all of the correction
/// (and within the limits, where that is less), coronal then sagittal.
#[cfg(feature = "figures")]
fn spine_lines(plan: &Plan, c: &PlanCheck) -> Result<[Vec<Line>; 2], String> {
    use plotters::style::RGBColor;
    let before = &plan.spine;
    let at =
        |f: f64| super::vertebrae_at(&plan.machine, &plan.torso, &c.moves, f).map(|(s, _, _)| s);
    let after = at(1.0)?;
    let reach = at(c.feasible_fraction)?;
    // The rings' curve, ghosted: the driven vertebrae taken where their rings are.
    let rings = super::corrected_spine(&plan.spine, &c.moves, 1.0)?;
    let view = |s: &crate::patient::spine::Spine, axis: usize| -> Vec<(f64, f64)> {
        s.centres
            .iter()
            .map(|p| (p[axis] * 1e3, p.z * 1e3))
            .collect()
    };
    let spines = |axis: usize| -> Vec<Line> {
        let mut v = vec![
            (
                format!("before ({:.1} deg)", c.cobb_before_deg),
                RGBColor(90, 90, 90),
                view(before, axis),
            ),
            (
                "the rings' curve (not the spine's)".to_string(),
                RGBColor(200, 200, 200),
                view(&rings, axis),
            ),
            (
                format!(
                    "vertebrae, all of the correction ({:.1} deg)",
                    c.cobb_after_deg
                ),
                RGBColor(31, 119, 180),
                view(&after, axis),
            ),
        ];
        if c.feasible_fraction < 1.0 {
            v.push((
                format!(
                    "within the limits, {:.0} % ({:.1} deg)",
                    c.feasible_fraction * 100.0,
                    c.cobb_at_feasible_fraction_deg
                ),
                RGBColor(214, 39, 40),
                view(&reach, axis),
            ));
        }
        v
    };
    Ok([spines(1), spines(0)])
}

/// A value per session, against the session's number.
#[cfg(feature = "figures")]
fn per_session(c: &PlanCheck, f: &dyn Fn(&super::check::SessionCheck) -> f64) -> Vec<(f64, f64)> {
    c.sessions
        .iter()
        .map(|s| (s.session as f64, f(s)))
        .collect()
}

/// Each limit's margin per session, by the inverse dynamics and (lighter) the closed loop.
#[cfg(feature = "figures")]
fn margin_lines(c: &PlanCheck) -> Vec<Line> {
    use plotters::style::RGBColor;
    let colours = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
    ];
    let light = [
        RGBColor(158, 198, 228),
        RGBColor(255, 190, 134),
        RGBColor(152, 214, 152),
    ];
    let mut margins: Vec<Line> = Vec::new();
    for (j, name) in LIMIT_NAMES.iter().enumerate() {
        margins.push((
            format!("{name} (ID)"),
            colours[j],
            per_session(c, &|s| {
                s.inverse_dynamics
                    .get(j)
                    .map_or(f64::NAN, |p| 100.0 * p.margin / p.allowed)
            }),
        ));
    }
    for (j, name) in LIMIT_NAMES[..3].iter().enumerate() {
        margins.push((
            format!("{name} (CL)"),
            light[j],
            per_session(c, &|s| {
                s.closed_loop.as_ref().map_or(f64::NAN, |c| {
                    100.0 * c.limits[j].margin / c.limits[j].allowed
                })
            }),
        ));
    }
    for m in &mut margins {
        m.2.retain(|p| p.1.is_finite());
    }
    margins
}

#[cfg(not(feature = "figures"))]
fn figures(_: &Plan, _: &PlanCheck) -> Result<String, String> {
    Ok("<p>This build has no figures (feature <code>figures</code>).</p>".into())
}
