//! The bottom panel of the studio: the transport (play, speed, the time slider) and the plot of
//! the run shown (the SGP chosen, the plot chosen), drawn with egui_plot from `plots`.

use super::plots::{PlotKind, plot_series_in, y_axis_label};
use super::{AXES, StudioApp, live};

impl StudioApp {
    pub(super) fn bottom_panel(&mut self, ui: &mut egui::Ui) {
        let duration = self.scene.as_ref().map_or(0.0, |s| s.duration());
        let dt = self.outcome.as_ref().map_or(1e-3, |o| o.scenario.dt);
        ui.horizontal(|ui| {
            let play = if self.transport.playing {
                "pause"
            } else {
                "play"
            };
            if ui.button(play).clicked() {
                self.transport.playing = !self.transport.playing;
                if self.transport.playing && self.transport.t >= duration {
                    self.transport.t = 0.0;
                }
            }
            if ui.button("step back").clicked() {
                self.transport.step(-1.0, dt, duration);
            }
            if ui.button("step").clicked() {
                self.transport.step(1.0, dt, duration);
            }
            ui.checkbox(&mut self.transport.looping, "loop");
            ui.add(
                egui::Slider::new(&mut self.transport.speed, 0.1..=10.0)
                    .logarithmic(true)
                    .text("speed x"),
            );
            ui.add(
                egui::Slider::new(&mut self.transport.t, 0.0..=duration.max(1e-6))
                    .text("time (s)")
                    .min_decimals(3),
            );
            if self.worker.busy() {
                ui.spinner();
                ui.label("re-running");
            } else if let Some(ms) = self.last_latency_ms {
                ui.label(format!("last run {ms:.0} ms"));
            }
        });
        if self.machine.is_some() || self.live.is_some() {
            self.sgp_selector(ui, "plots of");
        }
        // Wrapped: the plots' names are wider than the panel, and an unwrapped row would widen
        // the plot under the right panel, its legend with it.
        ui.horizontal_wrapped(|ui| {
            for k in PlotKind::all() {
                ui.selectable_value(&mut self.plot, k, k.label());
            }
            if self.plot.per_axis() {
                ui.separator();
                for (i, a) in AXES.iter().enumerate() {
                    ui.selectable_value(&mut self.plot_axis, i, *a);
                }
            }
        });
        let Some(outcome) = &self.outcome else {
            return;
        };
        let window = self
            .live
            .as_ref()
            .filter(|l| l.connected() && l.follow)
            .map(|_| (self.transport.t - live::PLOT_WINDOW_S, self.transport.t));
        let series = plot_series_in(outcome, self.plot, self.plot_axis, window);
        let y_label = y_axis_label(self.plot, &series);
        let t = self.transport.t;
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
        if response.response.clicked()
            && let Some(c) = response.inner
        {
            self.transport.t = c.x.clamp(0.0, duration);
        }
    }
}
