//! `scolio sweep report`: what a sweep's table says, as report.json and PNG figures.
//!
//! - each metric's distribution: runs with a value, mean, quantiles (linear interpolation
//!   between order statistics, Hyndman and Fan type 7, as numpy's default);
//! - the share of runs over each safety limit and of runs stopped early, with a 95 % Wilson
//!   score interval;
//! - the parameters that matter: Spearman's rank correlation (average ranks for ties) of each
//!   varied number with each metric, ranked by its magnitude;
//! - per controller, when the sweep varies it;
//! - on runs B and C with both IC and MRAIC for the same seed and parameters: each of the
//!   paper's claims judged per seed (docs/results.md), with the share of seeds on which it holds.

use super::table::{Table, Values, read_table};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The quantiles reported.
pub const QUANTILES: [f64; 7] = [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0];

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricStats {
    pub name: String,
    pub unit: String,
    /// Runs with a value (a metric that does not apply to a run has none: no contact, no stop).
    pub count: usize,
    pub mean: Option<f64>,
    /// (p, value) for each of [`QUANTILES`].
    pub quantiles: Vec<(f64, f64)>,
}

/// A share of runs (or of seeds) and its 95 % Wilson score interval.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Share {
    pub what: String,
    pub count: u64,
    pub of: u64,
    pub share: f64,
    pub interval_95: (f64, f64),
}

impl Share {
    pub fn new(what: &str, count: u64, of: u64) -> Self {
        Self {
            what: what.to_string(),
            count,
            of,
            share: if of > 0 {
                count as f64 / of as f64
            } else {
                0.0
            },
            interval_95: wilson(count, of),
        }
    }
}

/// The 95 % Wilson score interval of `k` successes in `n` trials (Wilson 1927).
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / d;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Importance {
    pub metric: String,
    /// (parameter, Spearman's rho, pairs), by |rho|, largest first.
    pub parameters: Vec<(String, f64, usize)>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ControllerStats {
    pub controller: String,
    pub runs: usize,
    pub metrics: Vec<MetricStats>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub name: String,
    pub base: String,
    pub runs: usize,
    pub total_runs: u64,
    pub complete: bool,
    /// Runs that stopped early, by kind (stroke_end, contact_limit, dynamics, control,
    /// settings).
    pub stopped: BTreeMap<String, u64>,
    pub limits: Vec<Share>,
    pub metrics: Vec<MetricStats>,
    pub by_controller: Vec<ControllerStats>,
    pub importance: Vec<Importance>,
    /// The paper's claims per seed (runs B and C with IC and MRAIC), or none.
    pub claims: Vec<Share>,
    pub claims_pairs: usize,
}

/// Quantile p of sorted `xs` (type 7).
pub fn quantile(xs: &[f64], p: f64) -> f64 {
    let h = (xs.len() - 1) as f64 * p;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    xs[lo] + (h - lo as f64) * (xs[hi] - xs[lo])
}

fn stats(name: &str, unit: &str, v: &Values, rows: &[usize]) -> MetricStats {
    let mut xs: Vec<f64> = rows
        .iter()
        .filter_map(|&i| v.number(i))
        .filter(|x| x.is_finite())
        .collect();
    xs.sort_by(f64::total_cmp);
    MetricStats {
        name: name.to_string(),
        unit: unit.to_string(),
        count: xs.len(),
        mean: (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64),
        quantiles: if xs.is_empty() {
            Vec::new()
        } else {
            QUANTILES.iter().map(|&p| (p, quantile(&xs, p))).collect()
        },
    }
}

/// Average ranks (1-based), ties sharing their mean rank.
fn ranks(xs: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..xs.len()).collect();
    idx.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]));
    let mut r = vec![0.0; xs.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && xs[idx[j + 1]] == xs[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rho of the pairs (Pearson's correlation of their ranks); None when either side
/// is constant or fewer than 3 pairs.
pub fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    if pairs.len() < 3 {
        return None;
    }
    let a = ranks(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let b = ranks(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(&b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// Whether a column is a metric (not a parameter, not the run's index, a number).
fn metric_columns(t: &Table) -> Vec<usize> {
    t.columns
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            !t.meta.parameters.contains(&c.name)
                && c.kind != super::table::Kind::Str
                && c.name != "run"
        })
        .map(|(i, _)| i)
        .collect()
}

fn count_rows(t: &Table, pred: impl Fn(usize) -> bool) -> u64 {
    (0..t.rows()).filter(|&i| pred(i)).count() as u64
}

fn limit_shares(t: &Table) -> Vec<Share> {
    let n = t.rows() as u64;
    let positive =
        |name: &str, i: usize| t.column(name).and_then(|v| v.number(i)).unwrap_or(0.0) > 0.0;
    let machine = t.column("pad_limit_ticks").is_some();
    let actuator = |i: usize| {
        if machine {
            (1..=3).any(|k| positive(&format!("sgp{k}_actuator_limit_ticks"), i))
        } else {
            positive("actuator_limit_ticks", i)
        }
    };
    let contact = |i: usize| {
        positive(
            if machine {
                "pad_limit_ticks"
            } else {
                "contact_limit_ticks"
            },
            i,
        )
    };
    let kind = |i: usize| {
        t.column("stop_kind")
            .and_then(|v| v.text(i))
            .map(String::from)
    };
    vec![
        Share::new(
            "an actuator at its force limit (90 N) at least one tick",
            count_rows(t, actuator),
            n,
        ),
        Share::new(
            if machine {
                "a pad over the 70 N contact limit at least one tick"
            } else {
                "the contact force over the 70 N limit at least one tick"
            },
            count_rows(t, contact),
            n,
        ),
        Share::new(
            "a limb at the end of its stroke (the run stops)",
            count_rows(t, |i| kind(i).as_deref() == Some("stroke_end")),
            n,
        ),
        Share::new(
            "stopped early (any reason)",
            count_rows(t, |i| positive("stopped", i)),
            n,
        ),
    ]
}

fn importance(t: &Table, metrics: &[usize]) -> Vec<Importance> {
    let params: Vec<(String, &Values)> = t
        .meta
        .parameters
        .iter()
        .filter(|p| !matches!(p.as_str(), "run" | "seed" | "controller"))
        .filter_map(|p| t.column(p).map(|v| (p.clone(), v)))
        .collect();
    if params.is_empty() {
        return Vec::new();
    }
    metrics
        .iter()
        .map(|&m| {
            let mv = &t.values[m];
            let mut ranked: Vec<(String, f64, usize)> = params
                .iter()
                .filter_map(|(name, pv)| {
                    let pairs: Vec<(f64, f64)> = (0..t.rows())
                        .filter_map(|i| Some((pv.number(i)?, mv.number(i)?)))
                        .filter(|(a, b)| a.is_finite() && b.is_finite())
                        .collect();
                    spearman(&pairs).map(|r| (name.clone(), r, pairs.len()))
                })
                .collect();
            ranked.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
            Importance {
                metric: t.columns[m].name.clone(),
                parameters: ranked,
            }
        })
        .filter(|i| !i.parameters.is_empty())
        .collect()
}

/// The paper's run-B and run-C claims judged on each pair of an IC and an MRAIC run that share
/// every other parameter (the same seed: the same model error and noise), as in
/// tests/control.rs; a pair with a stopped run fails every claim.
fn claims(t: &Table) -> (Vec<Share>, usize) {
    let run_b = t.meta.base == "run B";
    let run_c = t.meta.base == "run C";
    if !(run_b || run_c) {
        return (Vec::new(), 0);
    }
    let Some(controller) = t.column("controller") else {
        return (Vec::new(), 0);
    };
    let pairs = ic_mraic_pairs(t, controller);
    if pairs.is_empty() {
        return (Vec::new(), 0);
    }
    let list = claim_list(t, run_b);
    let ran = |i: usize| t.column("stopped").and_then(|v| v.number(i)) == Some(0.0);
    let n = pairs.len() as u64;
    let shares = list
        .iter()
        .map(|(what, f)| {
            let holds = pairs
                .iter()
                .filter(|&&(ic, mr)| ran(ic) && ran(mr) && f(ic, mr) == Some(true))
                .count() as u64;
            Share::new(what, holds, n)
        })
        .collect();
    (shares, pairs.len())
}

/// The rows of IC and of MRAIC that share every other parameter, as (IC, MRAIC).
fn ic_mraic_pairs(t: &Table, controller: &Values) -> Vec<(usize, usize)> {
    let keys: Vec<&String> = t
        .meta
        .parameters
        .iter()
        .filter(|p| !matches!(p.as_str(), "run" | "controller"))
        .collect();
    let key = |i: usize| -> String {
        keys.iter()
            .map(|k| format!("{:?}", t.column(k).and_then(|v| v.number(i))))
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut pairs: BTreeMap<String, (Option<usize>, Option<usize>)> = BTreeMap::new();
    for i in 0..t.rows() {
        let e = pairs.entry(key(i)).or_default();
        match controller.text(i) {
            Some("ic") => e.0 = Some(i),
            Some("mraic") => e.1 = Some(i),
            _ => {}
        }
    }
    pairs
        .into_values()
        .filter_map(|(a, b)| Some((a?, b?)))
        .collect()
}

/// A claim: what it says, and whether it holds on a pair of rows (IC, MRAIC); None where a cell
/// it reads is empty.
type Claim<'a> = (&'static str, Box<dyn Fn(usize, usize) -> Option<bool> + 'a>);

/// Run B's claims (run C's where `run_b` is false), on the table's cells.
fn claim_list<'a>(t: &'a Table, run_b: bool) -> Vec<Claim<'a>> {
    let num = move |name: &str, i: usize| t.column(name).and_then(|v| v.number(i));
    let axis =
        move |group: &str, k: usize, i: usize| num(&format!("{group}_{}", super::run::AXES[k]), i);
    let pos_norm = move |group: &str, i: usize| -> Option<f64> {
        let mut s = 0.0;
        for k in 0..3 {
            s += axis(group, k, i)?.powi(2);
        }
        Some(s.sqrt())
    };
    let md = crate::sim::runs::ic_gains(crate::sim::runs::PaperRun::B).md;
    let am = crate::sim::runs::mraic_gains(
        crate::sim::runs::PaperRun::B,
        crate::sim::runs::RunDReference::Paper,
    )
    .am;
    let mut list: Vec<Claim<'a>> = Vec::new();
    if run_b {
        list.push((
            "contact starts at 0.46 +- 0.02 s (both controllers)",
            Box::new(move |ic, mr| {
                Some(
                    (num("contact_time_s", ic)? - 0.46).abs() <= 0.02
                        && (num("contact_time_s", mr)? - 0.46).abs() <= 0.02,
                )
            }),
        ));
        list.push((
            "alike before contact: position rms of both < 0.3 mm, within a factor 4 per axis",
            Box::new(move |ic, mr| {
                let mut ok = true;
                for k in 0..3 {
                    let (a, b) = (axis("rms_before", k, ic)?, axis("rms_before", k, mr)?);
                    ok &= a < 3e-4 && b < 3e-4 && a / b < 4.0 && b / a < 4.0;
                }
                Some(ok)
            }),
        ));
    } else {
        list.push((
            "contact before 0.46 s (both controllers)",
            Box::new(move |ic, mr| {
                Some(num("contact_time_s", ic)? < 0.46 && num("contact_time_s", mr)? < 0.46)
            }),
        ));
    }
    for (k, a) in ["x", "y", "z"].iter().enumerate() {
        let what: &'static str = match *a {
            "x" => "after contact MRAIC tracks better than IC on x (rms)",
            "y" => "after contact MRAIC tracks better than IC on y (rms)",
            _ => "after contact MRAIC tracks better than IC on z (rms)",
        };
        list.push((
            what,
            Box::new(move |ic, mr| Some(axis("rms_after", k, mr)? < axis("rms_after", k, ic)?)),
        ));
    }
    list.push((
        "after contact MRAIC's position rms under half of IC's",
        Box::new(move |ic, mr| Some(pos_norm("rms_after", mr)? < 0.5 * pos_norm("rms_after", ic)?)),
    ));
    if run_b {
        list.push((
            "MRAIC's z error after contact larger than its x and y (the paper's gravity reading)",
            Box::new(move |_, mr| {
                let (x, y, z) = (
                    axis("rms_after", 0, mr)?,
                    axis("rms_after", 1, mr)?,
                    axis("rms_after", 2, mr)?,
                );
                Some(z > x && z > y)
            }),
        ));
        list.push((
            "max |e - em| of MRAIC under 0.5 mm and 0.5 deg on every axis",
            Box::new(move |_, mr| {
                let mut ok = true;
                for k in 0..6 {
                    let x = axis("max_e_minus_em", k, mr)?;
                    ok &= if k < 3 {
                        x < 0.5e-3
                    } else {
                        x.to_degrees() < 0.5
                    };
                }
                Some(ok)
            }),
        ));
        list.push((
            "max |e - em| of MRAIC on z under the paper's 0.22 mm",
            Box::new(move |_, mr| Some(axis("max_e_minus_em", 2, mr)? < 0.22e-3)),
        ));
        list.push((
            "A^ ends within 5 % of Am on every axis (figs 13-14)",
            Box::new(move |_, mr| {
                let mut ok = true;
                for k in 0..6 {
                    ok &= ((axis("final_a_hat", k, mr)? - am[k]) / am[k]).abs() < 0.05;
                }
                Some(ok)
            }),
        ));
        list.push((
            "the Kalman estimate of IC's Md is more than 20 % off Md = 2 on x, y and z",
            Box::new(move |ic, _| {
                let mut ok = true;
                for k in 0..3 {
                    ok &= ((axis("final_kalman_md", k, ic)? - md[k]) / md[k]).abs() > 0.2;
                }
                Some(ok)
            }),
        ));
    }
    list
}

/// The report of a table.
pub fn report(t: &Table) -> Report {
    let all: Vec<usize> = (0..t.rows()).collect();
    let metrics = metric_columns(t);
    let stats_of = |rows: &[usize]| -> Vec<MetricStats> {
        metrics
            .iter()
            .map(|&m| stats(&t.columns[m].name, &t.columns[m].unit, &t.values[m], rows))
            .collect()
    };
    let mut by: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    if let Some(c) = t.column("controller") {
        for i in 0..t.rows() {
            by.entry(c.text(i).unwrap_or("").to_string())
                .or_default()
                .push(i);
        }
    }
    let by_controller = if by.len() > 1 {
        by.iter()
            .map(|(name, rows)| ControllerStats {
                controller: name.clone(),
                runs: rows.len(),
                metrics: stats_of(rows),
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut stopped = BTreeMap::new();
    if let Some(k) = t.column("stop_kind") {
        for i in 0..t.rows() {
            if let Some(kind) = k.text(i) {
                *stopped.entry(kind.to_string()).or_insert(0) += 1;
            }
        }
    }
    let (claims, claims_pairs) = claims(t);
    Report {
        name: t.meta.name.clone(),
        base: t.meta.base.clone(),
        runs: t.rows(),
        total_runs: t.meta.total_runs,
        complete: t.meta.complete(),
        stopped,
        limits: limit_shares(t),
        metrics: stats_of(&all),
        by_controller,
        importance: importance(t, &metrics),
        claims,
        claims_pairs,
    }
}

/// The claims as a Markdown table (docs/results.md pastes it).
pub fn claims_markdown(r: &Report) -> String {
    let mut s = format!(
        "| claim ({}, {} seeds) | holds on | share | 95 % interval |\n|---|---|---|---|\n",
        r.base, r.claims_pairs
    );
    for c in &r.claims {
        s += &format!(
            "| {} | {}/{} | {:.1} % | {:.1} .. {:.1} % |\n",
            c.what,
            c.count,
            c.of,
            100.0 * c.share,
            100.0 * c.interval_95.0,
            100.0 * c.interval_95.1
        );
    }
    s
}

/// Read `table`, write `report.json` (and `claims.md` when there are claims, and the figures
/// with feature `figures`) into `dir`; returns the files written.
pub fn write_report(table: &Path, dir: &Path) -> Result<Vec<PathBuf>, String> {
    let t = read_table(table)?;
    let r = report(&t);
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out = Vec::new();
    let json = dir.join("report.json");
    let text = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
    std::fs::write(&json, text).map_err(|e| format!("{}: cannot write: {e}", json.display()))?;
    out.push(json);
    if !r.claims.is_empty() {
        let md = dir.join("claims.md");
        std::fs::write(&md, claims_markdown(&r))
            .map_err(|e| format!("{}: cannot write: {e}", md.display()))?;
        out.push(md);
    }
    // A plotting library's panic on odd data must not take the report down with it.
    #[cfg(feature = "figures")]
    out.extend(
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| figures::write(&t, &r, dir)))
            .map_err(|_| {
            format!(
                "{}: report.json is written, but its figures could not be drawn",
                dir.display()
            )
        })??,
    );
    Ok(out)
}

#[cfg(feature = "figures")]
mod figures {
    //! Histograms of the metrics a run is judged by (one colour per controller) and the rank
    //! correlations of the parameters, with plotters.
    use super::{Report, Table};
    use plotters::prelude::*;
    use std::path::{Path, PathBuf};

    /// The metrics drawn, where the table has them (single SGP, then the machine's).
    const DRAWN: [&str; 12] = [
        "rms_after_x",
        "rms_after_y",
        "rms_after_z",
        "max_e_minus_em_z",
        "peak_actuator_force_n",
        "peak_contact_force_n",
        "stroke_margin_mm",
        "sgp1_rms_after_x",
        "sgp2_rms_after_y",
        "sgp3_rms_after_x",
        "peak_pad_force_n",
        "contact_time_s",
    ];

    const COLOURS: [RGBColor; 4] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
    ];

    pub fn write(t: &Table, r: &Report, dir: &Path) -> Result<Vec<PathBuf>, String> {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        )
        .map_err(|_| "the bundled font cannot be read".to_string())?;
        let mut out = Vec::new();
        let controller = t.column("controller");
        let mut groups: Vec<String> = (0..t.rows())
            .filter_map(|i| controller.and_then(|c| c.text(i)).map(String::from))
            .collect();
        groups.sort();
        groups.dedup();
        for name in DRAWN {
            let Some(v) = t.column(name) else { continue };
            let unit = t
                .columns
                .iter()
                .find(|c| c.name == name)
                .map(|c| c.unit.clone())
                .unwrap_or_default();
            let series: Vec<(String, Vec<f64>)> = groups
                .iter()
                .map(|g| {
                    let xs = (0..t.rows())
                        .filter(|&i| controller.and_then(|c| c.text(i)) == Some(g.as_str()))
                        .filter_map(|i| v.number(i))
                        .filter(|x| x.is_finite())
                        .collect();
                    (g.clone(), xs)
                })
                .filter(|(_, xs): &(String, Vec<f64>)| !xs.is_empty())
                .collect();
            if series.is_empty() {
                continue;
            }
            let path = dir.join(format!("hist_{name}.png"));
            histogram(
                &path,
                &format!("{name} ({unit}), {} runs", t.rows()),
                &series,
            )
            .map_err(|e| format!("{}: {e}", path.display()))?;
            out.push(path);
        }
        // The first drawn metric with correlations (rms after contact on x, where it has any).
        if let Some(first) = DRAWN.iter().find_map(|m| {
            r.importance
                .iter()
                .find(|i| i.metric == *m && !i.parameters.is_empty())
        }) {
            let path = dir.join("rank_correlation.png");
            bars(&path, r, &first.metric).map_err(|e| format!("{}: {e}", path.display()))?;
            out.push(path);
        }
        Ok(out)
    }

    fn histogram(
        path: &Path,
        title: &str,
        series: &[(String, Vec<f64>)],
    ) -> Result<(), Box<dyn std::error::Error>> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (_, xs) in series {
            for &x in xs {
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if hi <= lo {
            hi = lo + 1e-12_f64.max(lo.abs() * 1e-6);
        }
        let bins = 40usize;
        let w = (hi - lo) / bins as f64;
        let counts: Vec<Vec<u32>> = series
            .iter()
            .map(|(_, xs)| {
                let mut c = vec![0u32; bins];
                for &x in xs {
                    c[(((x - lo) / w) as usize).min(bins - 1)] += 1;
                }
                c
            })
            .collect();
        let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
        let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0u32..(top + top / 10 + 1))?;
        chart.configure_mesh().y_desc("runs").draw()?;
        for (k, ((name, _), c)) in series.iter().zip(&counts).enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(c.iter().enumerate().map(|(b, &n)| {
                    let x0 = lo + b as f64 * w;
                    Rectangle::new([(x0, 0), (x0 + w, n)], colour.mix(0.45).filled())
                }))?
                .label(format!("{name} ({} runs)", series[k].1.len()))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    }

    fn bars(path: &Path, r: &Report, metric: &str) -> Result<(), Box<dyn std::error::Error>> {
        let imp = r
            .importance
            .iter()
            .find(|i| i.metric == metric)
            .ok_or("no correlations")?;
        let n = imp.parameters.len() as f64;
        let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("Spearman's rho with {metric}"), ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(10)
            .build_cartesian_2d(-1.0f64..1.0, 0.0f64..n.max(1.0))?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_label_formatter(&|_| String::new())
            .x_desc("rank correlation")
            .draw()?;
        for (k, (name, rho, _)) in imp.parameters.iter().enumerate() {
            let c = COLOURS[usize::from(*rho < 0.0)];
            let y = k as f64;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(0.0, y + 0.15), (*rho, y + 0.85)],
                c.mix(0.6).filled(),
            )))?;
            chart.draw_series(std::iter::once(Text::new(
                format!("{name} {rho:+.2}"),
                (if *rho < 0.0 { 0.02 } else { -0.6 }, y + 0.7),
                ("sans-serif", 18),
            )))?;
        }
        root.present()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_ranks_and_intervals_against_known_values() {
        // numpy.quantile([1, 2, 3, 4], 0.25) = 1.75 (type 7).
        assert!((quantile(&[1.0, 2.0, 3.0, 4.0], 0.25) - 1.75).abs() < 1e-12);
        assert_eq!(ranks(&[10.0, 20.0, 20.0, 5.0]), vec![2.0, 3.5, 3.5, 1.0]);
        // A monotone relation has rho 1 whatever its shape; a reversed one -1.
        let up: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, (i as f64).exp())).collect();
        assert!((spearman(&up).unwrap() - 1.0).abs() < 1e-12);
        let down: Vec<(f64, f64)> = up.iter().map(|(a, b)| (*a, -b)).collect();
        assert!((spearman(&down).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&[(1.0, 1.0), (1.0, 2.0), (1.0, 3.0)]), None);
        // Wilson's interval for 8 of 10 (a textbook value: 0.490 .. 0.943).
        let (lo, hi) = wilson(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 1000);
        assert!(lo.abs() < 1e-12 && (hi - 0.00383).abs() < 1e-4, "{lo} {hi}");
    }
}
