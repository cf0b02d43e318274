//! The studio's plots: which signals each plot shows, read from a run's samples (positions in
//! mm, angles in deg, forces in N), thinned for drawing. No egui here.

use crate::sim::channels::{self, Channel};
use crate::sim::closed_loop::Sample;
use crate::sim::request::RunOutcome;

/// Which plot the bottom panel shows: the paper's plots, then every other group of the run's
/// channel table (`sim::channels`), so that every CSV column can be plotted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotKind {
    ErrorAndReference,
    ErrorMinusReference,
    Wrench,
    ActuatorForces,
    AHat,
    BHat,
    Kalman,
    /// Desired and actual pose, one axis.
    Pose,
    /// All values of one channel group (`twist`, `chat`, `fm`, `contact`).
    Channels(&'static str),
    /// The torso identified online (the study's "identify the torso"): the stiffness estimate
    /// of one axis beside the torso's own, and the damping's.
    TorsoIdentified,
    /// The identification's excitation measure, every axis.
    Excitation,
}

/// The bottom panel's plot: which one, and which axis of a per-axis plot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlotsPanel {
    pub kind: PlotKind,
    pub axis: usize,
}

impl Default for PlotsPanel {
    fn default() -> Self {
        Self {
            kind: PlotKind::ErrorAndReference,
            axis: 0,
        }
    }
}

/// The groups the paper's plots (and [`PlotKind::Pose`]) show.
const SHOWN: [&str; 12] = [
    "e",
    "em",
    "e_minus_em",
    "fe",
    "tau",
    "ahat",
    "bhat",
    "kal_md",
    "kal_cd",
    "kal_kd",
    "chi_d",
    "chi",
];

impl PlotKind {
    /// Every plot, in the order the panel lists them.
    pub fn all() -> Vec<PlotKind> {
        let mut out = vec![
            Self::ErrorAndReference,
            Self::ErrorMinusReference,
            Self::Wrench,
            Self::ActuatorForces,
            Self::AHat,
            Self::BHat,
            Self::Kalman,
            Self::Pose,
            Self::TorsoIdentified,
            Self::Excitation,
        ];
        out.extend(
            channels::group_names()
                .into_iter()
                .filter(|g| !SHOWN.contains(g))
                .map(Self::Channels),
        );
        out
    }

    pub fn label(self) -> String {
        match self {
            Self::ErrorAndReference => "e and em".into(),
            Self::ErrorMinusReference => "e - em".into(),
            Self::Wrench => "contact wrench".into(),
            Self::ActuatorForces => "actuator forces".into(),
            Self::AHat => "A^ and Am".into(),
            Self::BHat => "B^ and Bm".into(),
            Self::Kalman => "Kalman vs desired".into(),
            Self::Pose => "pose".into(),
            Self::Channels(g) => g.into(),
            Self::TorsoIdentified => "torso identified".into(),
            Self::Excitation => "excitation".into(),
        }
    }

    /// Whether the plot shows one axis at a time (chosen beside it).
    pub fn per_axis(self) -> bool {
        matches!(
            self,
            Self::AHat | Self::BHat | Self::Kalman | Self::Pose | Self::TorsoIdentified
        )
    }
}

/// One plotted series: name and (t, value) points.
pub type Series = (String, Vec<[f64; 2]>);

/// The unit a series' name carries (`e x (mm)` gives `mm`; `kal_cd x (N s/m) / 1e2` gives
/// `N s/m / 1e2`; `k^ x (N/m; where identified)` gives `N/m`); None for a line without one (a
/// limit, a band).
fn unit_of(name: &str) -> Option<String> {
    let open = name.rfind('(')?;
    let close = open + name[open..].find(')')?;
    let unit = name[open + 1..close].split(';').next()?.trim();
    Some(format!("{unit}{}", &name[close + 1..]).trim().to_string())
}

/// The y axis's label of a plot: the units of its series, each once, in their order (`mm`;
/// `kg | N s/m / 1e2 | N/m / 1e4`), or the plot's name where its series carry none.
pub fn y_axis_label(kind: PlotKind, series: &[Series]) -> String {
    let mut units: Vec<String> = Vec::new();
    for (name, _) in series {
        if let Some(u) = unit_of(name)
            && !units.contains(&u)
        {
            units.push(u);
        }
    }
    if units.is_empty() {
        kind.label()
    } else {
        units.join(" | ")
    }
}

const AXES: [&str; 6] = crate::control::AXES;

/// The series of a plot over a run (positions in mm, angles in deg, forces in N).
pub fn plot_series(outcome: &RunOutcome, kind: PlotKind, axis: usize) -> Vec<Series> {
    plot_series_in(outcome, kind, axis, None)
}

/// At most this many points per plotted series (every k-th sample beyond it).
pub const MAX_PLOT_POINTS: usize = 8000;

/// [`plot_series`] over the samples in `window` (t from, t to), thinned to [`MAX_PLOT_POINTS`].
/// Every value plotted is a channel of the table (or one derived from them) in its plot unit.
pub fn plot_series_in(
    outcome: &RunOutcome,
    kind: PlotKind,
    axis: usize,
    window: Option<(f64, f64)>,
) -> Vec<Series> {
    let all = &outcome.result.samples;
    let s = match window {
        Some((a, b)) => &all[all.partition_point(|x| x.t < a)..all.partition_point(|x| x.t <= b)],
        None => &all[..],
    };
    let stride = s.len().div_ceil(MAX_PLOT_POINTS).max(1);
    let points = |f: &dyn Fn(&Sample) -> f64| -> Vec<[f64; 2]> {
        s.iter().step_by(stride).map(|x| [x.t, f(x)]).collect()
    };
    // A channel's series, its values divided by `per` (the Kalman plot's scaling).
    let line = |c: &Channel, per: f64| -> Series {
        let name = if per == 1.0 {
            c.label()
        } else {
            format!("{} / {per:e}", c.label())
        };
        (name, points(&|x| c.plot_value(x) / per))
    };
    let constant = |name: String, v: f64| -> Series { (name, points(&|_| v)) };
    let groups = |names: &[&str], take: usize| -> Vec<Series> {
        (0..take)
            .flat_map(|i| {
                names
                    .iter()
                    .filter_map(move |g| channels::group(g).nth(i))
                    .map(|c| line(c, 1.0))
            })
            .collect()
    };
    let at_axis = |g: &str| channels::group(g).nth(axis);
    match kind {
        PlotKind::ErrorAndReference => groups(&["e", "em"], 3),
        PlotKind::ErrorMinusReference => groups(&["e_minus_em"], 6),
        PlotKind::Wrench => {
            let mut v = groups(&["fe"], 3);
            // The variable-impedance controller's band, on the force's magnitude.
            if let Some((lo, hi)) = outcome.force_band {
                let fe = channels::group("fe").take(3).collect::<Vec<_>>();
                let norm = |x: &Sample| fe.iter().map(|c| c.value(x).powi(2)).sum::<f64>().sqrt();
                v.push(("|fe| (N)".into(), points(&norm)));
                v.push(constant(format!("band {lo:.0} N"), lo));
                v.push(constant(format!("band {hi:.0} N"), hi));
            }
            v
        }
        PlotKind::ActuatorForces => {
            let limit = outcome.scenario.sgp.actuator.max_force;
            let mut v = groups(&["tau"], 6);
            v.push(constant(format!("+{limit:.0} N limit"), limit));
            v.push(constant(format!("-{limit:.0} N limit"), -limit));
            v
        }
        PlotKind::AHat | PlotKind::BHat => {
            let a = kind == PlotKind::AHat;
            let mut v: Vec<Series> = at_axis(if a { "ahat" } else { "bhat" })
                .map(|c| line(c, 1.0))
                .into_iter()
                .collect();
            if let Some((am, bm)) = outcome.reference {
                let r = if a { am[axis] } else { bm[axis] };
                v.push(constant(
                    format!("{} {}", if a { "Am" } else { "Bm" }, AXES[axis]),
                    r,
                ));
            }
            v
        }
        PlotKind::Kalman => {
            let d = outcome.desired;
            let mut v = Vec::new();
            for (g, desired, per) in [
                ("kal_md", d.md[axis], 1.0),
                ("kal_cd", d.cd[axis], 100.0),
                ("kal_kd", d.kd[axis], 1e4),
            ] {
                if let Some(c) = at_axis(g) {
                    v.push(line(c, per));
                    let name = format!("desired {} {} / {per:e}", &g[4..], AXES[axis]);
                    v.push(constant(name, desired / per));
                }
            }
            v
        }
        PlotKind::Pose => ["chi_d", "chi"]
            .iter()
            .filter_map(|g| at_axis(g))
            .map(|c| line(c, 1.0))
            .collect(),
        PlotKind::Channels(g) => channels::group(g).map(|c| line(c, 1.0)).collect(),
        PlotKind::TorsoIdentified | PlotKind::Excitation => {
            identification_series(outcome, kind, axis, window)
        }
    }
}

/// The identification's series: its estimate (one per sample) beside the truth of the
/// scenario's environment at each time (a torso's variation included), or the excitation.
/// Empty for a run without identification.
fn identification_series(
    outcome: &RunOutcome,
    kind: PlotKind,
    axis: usize,
    window: Option<(f64, f64)>,
) -> Vec<Series> {
    use crate::sim::plant::EnvironmentModel;
    let r = &outcome.result;
    let n = r.identified.len().min(r.samples.len());
    let (a, b) = window.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let rows: Vec<usize> = (0..n)
        .filter(|&i| (a..=b).contains(&r.samples[i].t))
        .collect();
    let stride = rows.len().div_ceil(MAX_PLOT_POINTS).max(1);
    let pick = |f: &dyn Fn(usize) -> f64| -> Vec<[f64; 2]> {
        rows.iter()
            .step_by(stride)
            .map(|&i| [r.samples[i].t, f(i)])
            .collect()
    };
    if kind == PlotKind::Excitation {
        return (0..6)
            .map(|j| {
                (
                    format!("excitation {}", AXES[j]),
                    pick(&|i| r.identified[i].excitation[j]),
                )
            })
            .collect();
    }
    let unit = if axis < 3 { "N/m" } else { "N m/rad" };
    let damping_unit = if axis < 3 { "N s/m" } else { "N m s/rad" };
    let truth = |t: f64| -> (f64, f64) {
        match &outcome.scenario.environment {
            EnvironmentModel::Torso(torso) => {
                let mut at = torso.clone();
                at.time = t;
                let (k, c) = at.axis_impedance();
                (k[axis], c[axis])
            }
            EnvironmentModel::Plane(p) => (p.stiffness[axis], p.damping[axis]),
        }
    };
    // The truth where the scenario knows it (a simulation's torso or plane); alone on the live
    // rig and on a machine run's SGP view, whose scenario holds no torso.
    let known = match &outcome.scenario.environment {
        EnvironmentModel::Torso(torso) => !torso.elements.is_empty(),
        EnvironmentModel::Plane(_) => true,
    };
    // The estimate only where it is one (in contact, excited, positive): no point elsewhere.
    let pick_identified = |f: &dyn Fn(usize) -> f64| -> Vec<[f64; 2]> {
        rows.iter()
            .step_by(stride)
            .filter(|&&i| r.identified[i].identified(axis))
            .map(|&i| [r.samples[i].t, f(i)])
            .filter(|p| p[1].is_finite())
            .collect()
    };
    let mut out = vec![(
        format!("k^ {} ({unit}; where identified)", AXES[axis]),
        pick_identified(&|i| r.identified[i].stiffness[axis]),
    )];
    if known {
        out.push((
            format!("k {} truth ({unit})", AXES[axis]),
            pick(&|i| truth(r.samples[i].t).0),
        ));
    }
    out.push((
        format!("c^ {} x 10 ({damping_unit}; where identified)", AXES[axis]),
        pick_identified(&|i| {
            r.identified[i]
                .damping_of(axis)
                .map_or(f64::NAN, |c| 10.0 * c)
        }),
    ));
    if known {
        out.push((
            format!("c {} truth x 10 ({damping_unit})", AXES[axis]),
            pick(&|i| 10.0 * truth(r.samples[i].t).1),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_are_read_from_the_series_names() {
        assert_eq!(unit_of("e x (mm)").as_deref(), Some("mm"));
        assert_eq!(
            unit_of("kal_cd x (N s/m) / 1e2").as_deref(),
            Some("N s/m / 1e2")
        );
        assert_eq!(
            unit_of("k^ x (N/m; where identified)").as_deref(),
            Some("N/m")
        );
        assert_eq!(unit_of("+90 N limit"), None);
    }

    /// Every plot of a run has a legend entry for each line (a name, each once) and a y axis
    /// with its units, the units of every line's channel among them.
    #[test]
    fn every_plot_names_its_lines_and_its_axis_units() {
        use crate::sim::request::{ControllerKind, RunRequest, run_request};
        use crate::sim::runs::PaperRun;
        let o = run_request(&RunRequest::new(PaperRun::B, ControllerKind::MRAIC)).unwrap();
        for kind in PlotKind::all() {
            let series = plot_series(&o, kind, 0);
            let label = y_axis_label(kind, &series);
            assert!(!label.is_empty(), "{kind:?}");
            let mut names: Vec<&str> = series.iter().map(|(n, _)| n.as_str()).collect();
            assert!(names.iter().all(|n| !n.is_empty()), "{kind:?}: {names:?}");
            let n = names.len();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), n, "{kind:?}: a name twice");
            for (name, _) in &series {
                if let Some(u) = unit_of(name) {
                    assert!(label.contains(&u), "{kind:?}: {label} lacks {u}");
                }
            }
        }
        let e = plot_series(&o, PlotKind::ErrorAndReference, 0);
        assert_eq!(y_axis_label(PlotKind::ErrorAndReference, &e), "mm");
        assert_eq!(e.len(), 6, "e and em on x, y, z");
    }
}
