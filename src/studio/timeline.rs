//! The bottom panel of the studio: the transport (play, speed, the time slider) and the plot of
//! the run shown (the SGP chosen, the plot chosen), drawn with egui_plot from `plots`.

use super::plots::{PlotKind, PlotsPanel, plot_series_in, y_axis_label};
use super::state::Transport;
use super::{AXES, StudioApp, live};
use crate::sim::request::RunOutcome;

impl StudioApp {
    pub(super) fn bottom_panel(&mut self, ui: &mut egui::Ui) {
        let duration = self.shown.scene.as_ref().map_or(0.0, |s| s.duration());
        let dt = self.shown.outcome.as_ref().map_or(1e-3, |o| o.scenario.dt);
        ui.horizontal(|ui| {
            self.transport.ui(ui, duration, dt);
            if self.worker.busy() {
                ui.spinner();
                ui.label("re-running");
            } else if let Some(ms) = self.shown.latency_ms {
                ui.label(format!("last run {ms:.0} ms"));
            }
        });
        if self.shown.machine.is_some() || self.live.view.is_some() {
            self.sgp_selector(ui, "plots of");
        }
        let window = self
            .live
            .view
            .as_ref()
            .filter(|l| l.connected() && l.follow)
            .map(|_| (self.transport.t - live::PLOT_WINDOW_S, self.transport.t));
        let seek = self
            .plots
            .ui(ui, self.shown.outcome.as_ref(), self.transport.t, window);
        if let Some(t) = seek {
            self.transport.t = t.clamp(0.0, duration);
        }
    }
}

impl Transport {
    /// Play or pause, step, loop, the speed and the time slider, over a run of `duration` s
    /// sampled every `dt`.
    pub fn ui(&mut self, ui: &mut egui::Ui, duration: f64, dt: f64) {
        let play = if self.playing { "pause" } else { "play" };
        if ui.button(play).clicked() {
            self.playing = !self.playing;
            if self.playing && self.t >= duration {
                self.t = 0.0;
            }
        }
        if ui.button("step back").clicked() {
            self.step(-1.0, dt, duration);
        }
        if ui.button("step").clicked() {
            self.step(1.0, dt, duration);
        }
        ui.checkbox(&mut self.looping, "loop");
        ui.add(
            egui::Slider::new(&mut self.speed, 0.1..=10.0)
                .logarithmic(true)
                .text("speed x"),
        );
        ui.add(
            egui::Slider::new(&mut self.t, 0.0..=duration.max(1e-6))
                .text("time (s)")
                .min_decimals(3),
        );
    }
}

impl PlotsPanel {
    /// The plot's choice (which plot, which axis) and the plot of `outcome` at time `t`, over
    /// `window` where given (a live stream followed); the time a click in the plot asks for.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        outcome: Option<&RunOutcome>,
        t: f64,
        window: Option<(f64, f64)>,
    ) -> Option<f64> {
        // Wrapped: the plots' names are wider than the panel, and an unwrapped row would widen
        // the plot under the right panel, its legend with it.
        ui.horizontal_wrapped(|ui| {
            for k in PlotKind::all() {
                ui.selectable_value(&mut self.kind, k, k.label());
            }
            if self.kind.per_axis() {
                ui.separator();
                for (i, a) in AXES.iter().enumerate() {
                    ui.selectable_value(&mut self.axis, i, *a);
                }
            }
        });
        let outcome = outcome?;
        let series = plot_series_in(outcome, self.kind, self.axis, window);
        let y_label = y_axis_label(self.kind, &series);
        let response = egui_plot::Plot::new("plot")
            .height(ui.available_height().max(140.0))
            .legend(egui_plot::Legend::default().position(egui_plot::Corner::LeftTop))
            .x_axis_label("t (s)")
            .y_axis_label(y_label)
            .show(ui, |p| {
                for (name, points) in series {
                    p.line(egui_plot::Line::new(name, points));
                }
                p.vline(egui_plot::VLine::new("now", t));
                p.pointer_coordinate()
            });
        // Clicking in the plot moves the time cursor there.
        if response.response.clicked() {
            return response.inner.map(|c| c.x);
        }
        None
    }
}
