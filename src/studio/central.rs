//! The central panel of the studio: the 3D view's toolbar (view presets, layers) over the
//! viewport (`viewport`).

use super::viewport::{self, GpuView};
use super::{StudioApp, live};
use crate::render::camera::ViewPreset;

impl StudioApp {
    pub(super) fn view_3d(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            for (p, label) in [
                (ViewPreset::Anterior, "anterior"),
                (ViewPreset::Posterior, "posterior"),
                (ViewPreset::LateralLeft, "left"),
                (ViewPreset::LateralRight, "right"),
                (ViewPreset::Top, "top"),
                (ViewPreset::Oblique, "oblique"),
            ] {
                if ui.button(label).clicked() {
                    self.camera.set_preset(p);
                }
            }
            if ui.button("reset").clicked() {
                self.camera = self.home;
            }
            if let Some(g) = &self.gpu {
                ui.small(g.describe());
            }
        });
        let live_note = self.live.as_ref().and_then(live::stream_note);
        let Some(scene) = &self.scene else {
            let waiting = match &self.live {
                Some(_) => live_note
                    .clone()
                    .unwrap_or_else(|| "waiting for telemetry".into()),
                None => self
                    .run_error
                    .clone()
                    .unwrap_or_else(|| "running the simulation ...".into()),
            };
            ui.centered_and_justified(|ui| {
                ui.label(waiting);
            });
            return;
        };
        let size = ui.available_size();
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        if let Some(click) = viewport::handle_input(ui, &response, &mut self.camera, &self.home) {
            let frame = scene.at(self.transport.t);
            self.picked =
                viewport::pick(&self.pick_meshes, frame, &self.camera, click, rect.size());
        }
        if self.gpu.is_none()
            && let Some(rs) = &self.wgpu
        {
            self.gpu = Some(GpuView::new(rs, scene));
        }
        let ppp = ui.ctx().pixels_per_point();
        let px = [
            (rect.width() * ppp).round() as u32,
            (rect.height() * ppp).round() as u32,
        ];
        let frame = scene.at(self.transport.t);
        match &mut self.gpu {
            Some(g) => {
                let generation = self
                    .live
                    .as_ref()
                    .map_or(self.worker.shown, |l| l.generation);
                if let Some(id) = g.draw(generation, scene, frame, &self.layers, &self.camera, px) {
                    egui::Image::new(egui::load::SizedTexture::new(id, rect.size()))
                        .paint_at(ui, rect);
                }
            }
            None => {
                ui.painter().text(
                    rect.center(),
                    egui::Align2::CENTER_CENTER,
                    "no GPU renderer in this context",
                    egui::FontId::proportional(16.0),
                    egui::Color32::GRAY,
                );
            }
        }
        // A live stream that stopped: the view greys out and says so.
        if let Some(note) = live_note {
            let stale = self.live.as_ref().is_some_and(|l| l.connected());
            if stale {
                ui.painter().rect_filled(
                    rect,
                    0.0,
                    egui::Color32::from_rgba_unmultiplied(90, 90, 90, 170),
                );
            }
            let r = egui::Rect::from_center_size(
                egui::pos2(rect.center().x, rect.top() + 40.0),
                egui::vec2(rect.width().min(720.0), 44.0),
            );
            ui.put(
                r,
                egui::Label::new(
                    egui::RichText::new(note)
                        .size(16.0)
                        .strong()
                        .color(egui::Color32::WHITE)
                        .background_color(egui::Color32::from_rgba_unmultiplied(40, 40, 40, 200)),
                ),
            );
        }
    }
}
