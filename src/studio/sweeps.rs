//! The studio's sweep view (docs/studio.md "Sweeps"): a sweep's Parquet table opened in a
//! window, a scatter of any metric against any parameter or metric, or a histogram of one
//! (egui_plot), one colour per controller; clicking a point opens that run, with its exact
//! parameters (`Study::of_sweep_run`), in the studio.

use crate::sweep::Sweep;
use crate::sweep::table::{Kind, Table, read_table};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepPlot {
    Scatter,
    Histogram,
}

/// The sweep window's state.
pub struct SweepView {
    pub open: bool,
    pub path: String,
    pub table: Option<Arc<Table>>,
    /// The sweep the table came from (to reopen a run), or why it cannot be had.
    pub sweep: Option<Result<Sweep, String>>,
    pub plot: SweepPlot,
    /// Column names of the axes.
    pub x: String,
    pub y: String,
    /// The row last clicked.
    pub selected: Option<usize>,
    pub message: String,
    /// The scatter's plot-to-screen transform as last drawn (where each point is on screen).
    pub transform: Option<egui_plot::PlotTransform>,
}

impl Default for SweepView {
    fn default() -> Self {
        Self {
            open: false,
            path: "runs.parquet".into(),
            table: None,
            sweep: None,
            plot: SweepPlot::Scatter,
            x: String::new(),
            y: String::new(),
            selected: None,
            message: String::new(),
            transform: None,
        }
    }
}

/// One controller's points: its name and (row, x, y) of each run.
pub type Group = (String, Vec<(usize, f64, f64)>);

const COLOURS: [egui::Color32; 4] = [
    egui::Color32::from_rgb(31, 119, 180),
    egui::Color32::from_rgb(214, 39, 40),
    egui::Color32::from_rgb(44, 160, 44),
    egui::Color32::from_rgb(148, 103, 189),
];

impl SweepView {
    /// Open the table at `path`; the axes default to the first varied parameter and the first
    /// metric the report draws.
    pub fn load(&mut self, path: &std::path::Path) -> Result<(), String> {
        let t = read_table(path)?;
        let numeric: Vec<&str> = t
            .columns
            .iter()
            .filter(|c| c.kind != Kind::Str)
            .map(|c| c.name.as_str())
            .collect();
        let first_param = t
            .meta
            .parameters
            .iter()
            .find(|p| !matches!(p.as_str(), "run" | "controller") && numeric.contains(&p.as_str()))
            .cloned()
            .unwrap_or_else(|| "run".into());
        let metric = ["rms_after_x", "sgp2_rms_after_y", "peak_pad_force_n"]
            .into_iter()
            .find(|m| numeric.contains(m))
            .unwrap_or("ticks");
        self.x = first_param;
        self.y = metric.to_string();
        self.sweep = Some(crate::sweep::file::sweep_of_table(&t.meta));
        self.message = format!(
            "{}: {} of {} runs of \"{}\" ({})",
            path.display(),
            t.rows(),
            t.meta.total_runs,
            t.meta.name,
            t.meta.base
        );
        self.table = Some(Arc::new(t));
        self.selected = None;
        Ok(())
    }

    /// The (x, y) of every row with both, grouped by controller: (controller, [(row, x, y)]).
    pub fn points(&self) -> Vec<Group> {
        let Some(t) = &self.table else {
            return Vec::new();
        };
        let (Some(x), Some(y)) = (t.column(&self.x), t.column(&self.y)) else {
            return Vec::new();
        };
        let ctl = t.column("controller");
        let mut groups: Vec<Group> = Vec::new();
        for i in 0..t.rows() {
            let (Some(a), Some(b)) = (x.number(i), y.number(i)) else {
                continue;
            };
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            let name = ctl.and_then(|c| c.text(i)).unwrap_or("").to_string();
            match groups.iter_mut().find(|g| g.0 == name) {
                Some(g) => g.1.push((i, a, b)),
                None => groups.push((name, vec![(i, a, b)])),
            }
        }
        groups
    }

    /// The row nearest to the screen position `at` among `points`, within `radius` pixels.
    fn nearest(
        points: &[Group],
        transform: &egui_plot::PlotTransform,
        at: egui::Pos2,
        radius: f32,
    ) -> Option<usize> {
        let mut best = (radius, None);
        for (_, g) in points {
            for &(row, x, y) in g {
                let p = transform.position_from_point(&egui_plot::PlotPoint::new(x, y));
                let d = p.distance(at);
                if d < best.0 {
                    best = (d, Some(row));
                }
            }
        }
        best.1
    }

    /// The window's contents (its table's path with the desktop's dialog beside it); returns
    /// the row to open when a point was clicked.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        dialogs: &mut super::file_dialog::FileDialogs,
    ) -> Option<usize> {
        let mut open_row = None;
        ui.horizontal(|ui| {
            let l = ui.label("table");
            ui.add(egui::TextEdit::singleline(&mut self.path).desired_width(260.0))
                .labelled_by(l.id);
            dialogs.button(ui, super::file_dialog::PathField::SweepTable);
            let chosen = dialogs.take_for(super::file_dialog::PathField::SweepTable);
            if let Some(p) = &chosen {
                self.path = p.display().to_string();
            }
            if ui.button("Open table").clicked() || chosen.is_some() {
                let path = std::path::PathBuf::from(self.path.trim());
                if let Err(e) = self.load(&path) {
                    self.message = e;
                }
            }
        });
        if !self.message.is_empty() {
            ui.label(&self.message);
        }
        let Some(t) = self.table.clone() else {
            ui.label("Open a sweep's table (scolio sweep SPEC --out FILE.parquet).");
            return None;
        };
        let numeric: Vec<String> = t
            .columns
            .iter()
            .filter(|c| c.kind != Kind::Str)
            .map(|c| c.name.clone())
            .collect();
        ui.horizontal(|ui| {
            ui.selectable_value(&mut self.plot, SweepPlot::Scatter, "scatter");
            ui.selectable_value(&mut self.plot, SweepPlot::Histogram, "histogram");
            if self.plot == SweepPlot::Scatter {
                egui::ComboBox::from_label("x")
                    .selected_text(&self.x)
                    .show_ui(ui, |ui| {
                        for n in &numeric {
                            ui.selectable_value(&mut self.x, n.clone(), n);
                        }
                    });
            }
            egui::ComboBox::from_label(if self.plot == SweepPlot::Scatter {
                "y"
            } else {
                "metric"
            })
            .selected_text(&self.y)
            .show_ui(ui, |ui| {
                for n in &numeric {
                    ui.selectable_value(&mut self.y, n.clone(), n);
                }
            });
        });
        match self.plot {
            SweepPlot::Scatter => {
                ui.label("click a point: that run opens in the studio with its exact parameters");
                let groups = self.points();
                let selected = self.selected;
                // One plot per pair of axes: new axes fit their own data.
                let response = egui_plot::Plot::new(("sweep scatter", &self.x, &self.y))
                    .height(ui.available_height().max(200.0) - 30.0)
                    .legend(egui_plot::Legend::default())
                    .x_axis_label(self.x.clone())
                    .y_axis_label(self.y.clone())
                    .show(ui, |p| {
                        for (k, (name, g)) in groups.iter().enumerate() {
                            let pts: Vec<[f64; 2]> = g.iter().map(|&(_, x, y)| [x, y]).collect();
                            p.points(
                                egui_plot::Points::new(name.clone(), pts)
                                    .color(COLOURS[k % COLOURS.len()])
                                    .radius(2.5),
                            );
                        }
                        if let Some(row) = selected
                            && let Some(&(_, x, y)) =
                                groups.iter().flat_map(|g| &g.1).find(|q| q.0 == row)
                        {
                            p.points(
                                egui_plot::Points::new("selected", vec![[x, y]])
                                    .color(egui::Color32::YELLOW)
                                    .shape(egui_plot::MarkerShape::Diamond)
                                    .radius(7.0),
                            );
                        }
                    });
                self.transform = Some(response.transform);
                if response.response.clicked()
                    && let Some(at) = response.response.interact_pointer_pos()
                    && let Some(row) = Self::nearest(&groups, &response.transform, at, 12.0)
                {
                    self.selected = Some(row);
                    open_row = Some(row);
                }
            }
            SweepPlot::Histogram => {
                let groups = {
                    let saved = std::mem::replace(&mut self.x, self.y.clone());
                    let g = self.points();
                    self.x = saved;
                    g
                };
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for (_, g) in &groups {
                    for &(_, v, _) in g {
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
                if hi <= lo {
                    hi = lo + 1e-12_f64.max(lo.abs() * 1e-6);
                }
                let bins = 40;
                let w = (hi - lo) / bins as f64;
                egui_plot::Plot::new(("sweep histogram", &self.y))
                    .height(ui.available_height().max(200.0) - 30.0)
                    .legend(egui_plot::Legend::default())
                    .x_axis_label(self.y.clone())
                    .y_axis_label("runs")
                    .show(ui, |p| {
                        for (k, (name, g)) in groups.iter().enumerate() {
                            let mut counts = vec![0u32; bins];
                            for &(_, v, _) in g {
                                counts[(((v - lo) / w) as usize).min(bins - 1)] += 1;
                            }
                            let bars = counts
                                .iter()
                                .enumerate()
                                .map(|(b, &c)| {
                                    egui_plot::Bar::new(lo + (b as f64 + 0.5) * w, c as f64)
                                        .width(w)
                                })
                                .collect();
                            p.bar_chart(
                                egui_plot::BarChart::new(name.clone(), bars)
                                    .color(COLOURS[k % COLOURS.len()].gamma_multiply(0.6)),
                            );
                        }
                    });
            }
        }
        if let Some(row) = self.selected {
            ui.label(row_summary(&t, row));
        }
        open_row
    }
}

/// One row's parameters and key metrics, as a line.
pub fn row_summary(t: &Table, row: usize) -> String {
    let mut parts = Vec::new();
    for p in &t.meta.parameters {
        if let Some(v) = t.column(p) {
            match v.text(row) {
                Some(s) => parts.push(format!("{p} {s}")),
                None => {
                    if let Some(x) = v.number(row) {
                        parts.push(format!("{p} {x}"));
                    }
                }
            }
        }
    }
    if let Some(r) = t.column("stop_reason").and_then(|v| v.text(row)) {
        parts.push(format!("stopped: {r}"));
    }
    parts.join(", ")
}
