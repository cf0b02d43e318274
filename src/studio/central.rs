//! The central panel of the studio: the 3D view's toolbar (view presets, layers) over the
//! viewport (`viewport`).

use super::viewport::{self, GpuView, View3d};
use super::{StudioApp, live};
use crate::render::camera::ViewPreset;
use crate::scene::Scene;

/// What the 3D view shows, from the app: the scene at time `t`, or why there is none yet.
pub struct ViewInput<'a> {
    pub scene: Option<&'a Scene>,
    pub t: f64,
    /// Numbers what the scene shows: a frame is drawn again when it changes.
    pub generation: u64,
    /// Shown where there is no scene.
    pub waiting: String,
    /// A live stream's note (it stopped, it is slow), over the view; `stale` greys it out.
    pub note: Option<String>,
    pub stale: bool,
}

impl StudioApp {
    /// The central panel: the 3D view on the run shown, or the live stream.
    pub(super) fn view_3d(&mut self, ui: &mut egui::Ui) {
        let live = self.live.view.as_ref();
        let note = live.and_then(live::stream_note);
        let waiting = match live {
            Some(_) => note
                .clone()
                .unwrap_or_else(|| "waiting for telemetry".into()),
            None => self
                .shown
                .error
                .clone()
                .unwrap_or_else(|| "running the simulation ...".into()),
        };
        let input = ViewInput {
            scene: self.shown.scene.as_ref(),
            t: self.transport.t,
            generation: live.map_or(self.worker.shown, |l| l.generation),
            waiting,
            note,
            stale: live.is_some_and(|l| l.connected()),
        };
        self.view.ui(ui, &input);
    }
}

impl View3d {
    /// The toolbar (view presets, reset) over the viewport; a click picks what is under it.
    pub fn ui(&mut self, ui: &mut egui::Ui, input: &ViewInput) {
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
        let Some(scene) = input.scene else {
            ui.centered_and_justified(|ui| {
                ui.label(&input.waiting);
            });
            return;
        };
        let size = ui.available_size();
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        if let Some(click) = viewport::handle_input(ui, &response, &mut self.camera, &self.home) {
            let frame = scene.at(input.t);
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
        let frame = scene.at(input.t);
        match &mut self.gpu {
            Some(g) => {
                if let Some(id) = g.draw(
                    input.generation,
                    scene,
                    frame,
                    &self.layers,
                    &self.camera,
                    px,
                ) {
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
        if let Some(note) = &input.note {
            if input.stale {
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
                    egui::RichText::new(note.as_str())
                        .size(16.0)
                        .strong()
                        .color(egui::Color32::WHITE)
                        .background_color(egui::Color32::from_rgba_unmultiplied(40, 40, 40, 200)),
                ),
            );
        }
    }
}
