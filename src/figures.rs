//! The paper's figures 8 to 15 redrawn from our runs B and C (seed given), as PNG with
//! plotters; `scolio figures --out-dir DIR` writes them (docs/results.md shows them).

use crate::control::impedance::ImpedanceController;
use crate::control::mraic::MraicController;
use crate::sim::closed_loop::{RunResult, Sample, simulate};
use crate::sim::perturb::{Perturbation, perturb_model};
use crate::sim::runs::{PaperRun, RunDReference, ic_gains, mraic_gains, scenario};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const AXES: [&str; 6] = [
    "x (mm)",
    "y (mm)",
    "z (mm)",
    "alpha (deg)",
    "beta (deg)",
    "gamma (deg)",
];

/// One line of a panel.
struct Series {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

struct Panel {
    title: String,
    series: Vec<Series>,
}

fn draw(path: &Path, title: &str, panels: &[Panel]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = BitMapBackend::new(path, (1500, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (top, body) = root.split_vertically(44);
    top.titled(title, ("sans-serif", 26)).map_err(|e| err(&e))?;
    let cols = if panels.len() > 3 { 3 } else { panels.len() };
    let rows = panels.len().div_ceil(cols);
    for (area, panel) in body.split_evenly((rows, cols)).iter().zip(panels) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut t_max: f64 = 0.0;
        for s in &panel.series {
            for &(t, v) in &s.points {
                lo = lo.min(v);
                hi = hi.max(v);
                t_max = t_max.max(t);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            continue;
        }
        let pad = ((hi - lo) * 0.08).max(1e-12 + hi.abs() * 1e-9);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_max.max(1e-9), (lo - pad)..(hi + pad))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .label_style(("sans-serif", 13))
            .y_label_formatter(&|v| {
                if v.abs() < 1e-12 {
                    "0".to_string()
                } else if (100.0..1e6).contains(&v.abs()) {
                    format!("{v:.0}")
                } else if (1e-2..100.0).contains(&v.abs()) {
                    format!("{v:.3}")
                } else {
                    format!("{v:.2e}")
                }
            })
            .draw()
            .map_err(|e| err(&e))?;
        for s in &panel.series {
            let color = s.color;
            // Width 1: plotters joins thicker polylines with mitres, which spike on noisy data.
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.stroke_width(1),
                ))
                .map_err(|e| err(&e))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// Scale to the axis units of the plots: mm and degrees.
fn unit(k: usize) -> f64 {
    if k < 3 {
        1e3
    } else {
        180.0 / std::f64::consts::PI
    }
}

fn line(label: &str, color: RGBColor, samples: &[Sample], f: impl Fn(&Sample) -> f64) -> Series {
    Series {
        label: label.into(),
        color,
        points: samples.iter().step_by(2).map(|s| (s.t, f(s))).collect(),
    }
}

const IC: RGBColor = RGBColor(200, 60, 40);
const MRAIC: RGBColor = RGBColor(30, 90, 200);
const REF: RGBColor = RGBColor(40, 40, 40);

fn runs(run: PaperRun, seed: u64) -> Result<(RunResult, RunResult), String> {
    let mut sc = scenario(run, seed);
    // The paper's run C exceeds the 70 N contact limit (docs/results.md); it is drawn as published.
    sc.contact_limit.stop = false;
    let p = Perturbation {
        kinematic: 0.3,
        inertial: 0.3,
        seed,
        form: Default::default(),
    };
    let mut ic = ImpedanceController::new(perturb_model(&sc.sgp, &p)?, ic_gains(run))
        .map_err(|e| e.to_string())?;
    let g = mraic_gains(run, RunDReference::Paper);
    let mut mr = MraicController::new(perturb_model(&sc.sgp, &p)?, g).map_err(|e| e.to_string())?;
    let (a, b) = (simulate(&sc, &mut ic), simulate(&sc, &mut mr));
    for r in [&a, &b] {
        if let Some(e) = &r.error {
            return Err(format!("{run:?}: {e}"));
        }
    }
    Ok((a, b))
}

fn tracking(ic: &RunResult, mr: &RunResult) -> Vec<Panel> {
    (0..6)
        .map(|k| Panel {
            title: AXES[k].into(),
            series: vec![
                line("desired", REF, &ic.samples, |s| s.chi_d[k] * unit(k)),
                line("IC", IC, &ic.samples, |s| s.chi[k] * unit(k)),
                line("MRAIC", MRAIC, &mr.samples, |s| s.chi[k] * unit(k)),
            ],
        })
        .collect()
}

/// Fig 9: the six actuator forces.
fn actuator_forces(ic: &RunResult, mr: &RunResult) -> Vec<Panel> {
    (0..6)
        .map(|i| Panel {
            title: format!("tau{} (N)", i + 1),
            series: vec![
                line("IC", IC, &ic.samples, |s| s.tau[i]),
                line("MRAIC", MRAIC, &mr.samples, |s| s.tau[i]),
            ],
        })
        .collect()
}

/// Fig 10: the contact wrench's six components.
fn contact_wrench(ic: &RunResult, mr: &RunResult) -> Vec<Panel> {
    let wrench = [
        "fx (N)", "fy (N)", "fz (N)", "mx (N m)", "my (N m)", "mz (N m)",
    ];
    (0..6)
        .map(|k| Panel {
            title: wrench[k].into(),
            series: vec![
                line("IC", IC, &ic.samples, |s| s.fe[k]),
                line("MRAIC", MRAIC, &mr.samples, |s| s.fe[k]),
            ],
        })
        .collect()
}

/// Fig 11: the Kalman estimate of the impedance IC realises on x and y, beside the desired one.
fn kalman_ic(ic: &RunResult) -> Vec<Panel> {
    let icg = ic_gains(PaperRun::B);
    let mut panels = Vec::with_capacity(6);
    for (axis, name) in ["x", "y"].iter().enumerate() {
        let desired = [icg.md[axis], icg.cd[axis], icg.kd[axis]];
        for (which, what) in ["Md", "Cd", "Kd"].iter().enumerate() {
            panels.push(Panel {
                title: format!("{what} ({name})"),
                series: vec![
                    line("estimate", IC, &ic.samples, |s| {
                        [s.kal_md, s.kal_cd, s.kal_kd][which][axis]
                    }),
                    line("desired", REF, &ic.samples, |_| desired[which]),
                ],
            });
        }
    }
    panels
}

/// Fig 12: MRAIC's error e and its reference model's em.
fn e_and_em(mr: &RunResult) -> Vec<Panel> {
    (0..6)
        .map(|k| Panel {
            title: format!("e {}", AXES[k]),
            series: vec![
                line("e", MRAIC, &mr.samples, |s| s.e[k] * unit(k)),
                line("em", REF, &mr.samples, |s| s.em[k] * unit(k)),
            ],
        })
        .collect()
}

/// Figs 13 and 14: MRAIC's adapted A^ (`b_hat` false) or B^ diagonal beside Am or Bm.
fn adapted(mr: &RunResult, b_hat: bool, reference: crate::model::pose::Vec6) -> Vec<Panel> {
    (0..6)
        .map(|k| Panel {
            title: format!(
                "{} {}",
                if b_hat { "B" } else { "A" },
                &AXES[k][..AXES[k].find(' ').unwrap_or(AXES[k].len())]
            ),
            series: vec![
                line("estimate", MRAIC, &mr.samples, |s| {
                    if b_hat { s.b_hat[k] } else { s.a_hat[k] }
                }),
                line("reference", REF, &mr.samples, |_| reference[k]),
            ],
        })
        .collect()
}

/// Write figures 8-15 into `dir`; returns their paths.
pub fn write_figures(dir: &Path, seed: u64) -> Result<Vec<PathBuf>, String> {
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    )
    .map_err(|_| "the bundled font cannot be read".to_string())?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let (ic, mr) = runs(PaperRun::B, seed)?;
    let (ic_c, mr_c) = runs(PaperRun::C, seed)?;
    let gains = mraic_gains(PaperRun::B, RunDReference::Paper);
    let figures = [
        (
            "fig08_tracking_run_b.png",
            format!("Fig 8: run B, pose tracking, IC and MRAIC (seed {seed})"),
            tracking(&ic, &mr),
        ),
        (
            "fig09_actuator_forces.png",
            "Fig 9: run B, actuator forces (N); limit 90 N".into(),
            actuator_forces(&ic, &mr),
        ),
        (
            "fig10_contact_wrench.png",
            "Fig 10: run B, contact wrench F_e the platform exerts on the environment".into(),
            contact_wrench(&ic, &mr),
        ),
        (
            "fig11_kalman_ic.png",
            "Fig 11: run B, Kalman estimate of the impedance realised by IC (per axis), and the desired one".into(),
            kalman_ic(&ic),
        ),
        (
            "fig12_e_and_em.png",
            "Fig 12: run B, MRAIC error e and reference-model error em".into(),
            e_and_em(&mr),
        ),
        (
            "fig13_a_hat.png",
            "Fig 13: run B, A^ diagonal beside Am (printed gains)".into(),
            adapted(&mr, false, gains.am),
        ),
        (
            "fig14_b_hat.png",
            "Fig 14: run B, B^ diagonal beside Bm (printed gains)".into(),
            adapted(&mr, true, gains.bm),
        ),
        (
            "fig15_tracking_run_c.png",
            format!("Fig 15: run C, pose tracking, IC and MRAIC (seed {seed})"),
            tracking(&ic_c, &mr_c),
        ),
    ];
    let mut out = Vec::with_capacity(figures.len());
    for (name, title, panels) in figures {
        let path = dir.join(name);
        draw(&path, &title, &panels)?;
        out.push(path);
    }
    Ok(out)
}
