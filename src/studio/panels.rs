//! The right-hand panels of the studio: the clinician's plan (Cobb angle, vertebra moves, the
//! safety limits of the run shown) and the selection (what was picked in the 3D view).

use super::StudioApp;
use super::state::plan_at;
use super::viewport::Picked;

impl StudioApp {
    pub(super) fn plan_panel(&mut self, ui: &mut egui::Ui) {
        let live = self
            .live
            .view
            .as_ref()
            .is_some_and(super::live::LiveView::connected);
        match self.plan_editor.ui(ui, &mut self.dialogs, live) {
            Some(super::plan_editor::PlanAction::Play(k)) => self.play_session(k),
            Some(super::plan_editor::PlanAction::ToRig(k)) => {
                if let Err(err) = self.send_session_to_rig(k) {
                    self.top.message = err;
                }
            }
            None => {}
        }
        ui.separator();
        ui.heading("At the time shown");
        match (&self.patient, &self.shown.scene) {
            (Some(p), Some(scene)) => {
                let plan = plan_at(p, scene.at(0.0), scene.at(self.transport.t));
                let f = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.1} deg"));
                ui.label(format!("Cobb angle before: {}", f(plan.cobb_before_deg)));
                match plan.spine_is {
                    crate::scene::SpineSource::Vertebrae => {
                        ui.label(format!(
                            "Cobb angle of the vertebrae at t = {:.3} s: {}",
                            self.transport.t,
                            f(plan.cobb_after_deg)
                        ));
                        ui.label(format!(
                            "the rings' curve (not the spine's): {}",
                            f(plan.rings_cobb_deg)
                        ));
                    }
                    crate::scene::SpineSource::Estimate => {
                        ui.label(format!(
                            "Cobb angle of the vertebrae at t = {:.3} s, estimated: {}",
                            self.transport.t,
                            f(plan.cobb_after_deg)
                        ));
                        ui.label("an estimate: the model's vertebrae at the measured rings (a rig measures none)");
                        ui.label(format!(
                            "the rings' curve (not the spine's): {}",
                            f(plan.rings_cobb_deg)
                        ));
                    }
                    crate::scene::SpineSource::RingsCurve => {
                        ui.label(format!(
                            "the rings' curve at t = {:.3} s: {}",
                            self.transport.t,
                            f(plan.rings_cobb_deg)
                        ));
                        ui.label("vertebrae: n/a (no torso in this source)");
                    }
                }
                egui::Grid::new("moves").striped(true).show(ui, |ui| {
                    ui.label("vertebra");
                    ui.label("coronal");
                    ui.label("sagittal");
                    ui.label("axial");
                    ui.label("axial rot");
                    ui.end_row();
                    for m in &plan.moves {
                        ui.label(m.level);
                        ui.label(format!("{:+.2} mm", m.coronal_mm));
                        ui.label(format!("{:+.2} mm", m.sagittal_mm));
                        ui.label(format!("{:+.2} mm", m.axial_mm));
                        ui.label(format!("{:+.2} deg", m.axial_rotation_deg));
                        ui.end_row();
                    }
                });
                ui.small(match plan.spine_is {
                    crate::scene::SpineSource::Vertebrae => "the driven vertebrae where the torso puts them; coronal + to the patient's left, sagittal + anterior, axial + cranial; rotations are the rings'",
                    crate::scene::SpineSource::Estimate => "the driven vertebrae where the model puts them at the measured rings (an estimate); coronal + to the patient's left, sagittal + anterior, axial + cranial; rotations are the rings'",
                    crate::scene::SpineSource::RingsCurve => "the driven vertebrae following their rings; coronal + to the patient's left, sagittal + anterior, axial + cranial",
                });
            }
            _ => {
                ui.label("waiting for the first run");
            }
        }
        ui.separator();
        ui.heading("Safety");
        if let Some(limits) = &self.shown.limits {
            for l in limits {
                let reached = l.reached_at.is_some();
                let color = if reached {
                    egui::Color32::from_rgb(230, 60, 50)
                } else if l.utilisation() > 0.8 {
                    egui::Color32::from_rgb(230, 180, 40)
                } else {
                    egui::Color32::from_rgb(80, 190, 90)
                };
                let when = l
                    .reached_at
                    .map(|t| format!(" - reached at t = {t:.3} s"))
                    .unwrap_or_default();
                ui.colored_label(
                    color,
                    format!(
                        "{}: peak {:.1} of {:.0} {}{when}",
                        l.name, l.peak, l.allowed, l.unit
                    ),
                );
            }
            ui.small("stroke: travel from mid-stroke, doubled (50 mm at either end)");
        }
        if let Some(e) = &self.shown.error {
            ui.colored_label(egui::Color32::LIGHT_RED, e);
        }
        ui.separator();
        ui.heading("Selection");
        self.selection(ui);
        ui.separator();
        ui.heading("Layers");
        let l = &mut self.view.layers;
        ui.checkbox(&mut l.scan, "scan");
        ui.checkbox(&mut l.rings, "rings");
        ui.checkbox(&mut l.limbs, "limbs");
        ui.checkbox(&mut l.pads, "pads");
        ui.checkbox(&mut l.wrenches, "wrenches");
        ui.checkbox(&mut l.spine, "spine");
        ui.checkbox(&mut l.ghost, "ghost (desired)");
        ui.checkbox(&mut l.grid, "grid");
        ui.add(egui::Slider::new(&mut l.torso_opacity, 0.0..=1.0).text("torso opacity"));
        if let Some(scene) = &self.shown.scene {
            ui.separator();
            for label in &scene.statics.labels {
                ui.small(label);
            }
        }
    }

    pub(super) fn selection(&self, ui: &mut egui::Ui) {
        let (Some(scene), Some(p)) = (&self.shown.scene, self.view.picked) else {
            ui.label("click a ring, limb or pad");
            return;
        };
        let f = scene.at(self.transport.t);
        match p {
            Picked::Ring(k) => {
                let [x, y, z, a, b, g] = f.rings[k].to_xyz_angles();
                ui.label(format!("ring {}", crate::model::machine::RING_NAMES[k]));
                ui.label(format!(
                    "position {:.1}, {:.1}, {:.1} mm",
                    x * 1e3,
                    y * 1e3,
                    z * 1e3
                ));
                ui.label(format!(
                    "angles {:.2}, {:.2}, {:.2} deg",
                    a.to_degrees(),
                    b.to_degrees(),
                    g.to_degrees()
                ));
            }
            Picked::Limb(k, i) => {
                let l = &f.limbs[k][i];
                ui.label(format!("SGP{} limb {}", k + 1, i + 1));
                ui.label(format!(
                    "length {:.1} mm",
                    (l.platform - l.base).norm() * 1e3
                ));
                match (l.force, l.utilisation) {
                    (Some(f), Some(u)) => {
                        ui.label(format!("force {f:+.2} N ({:.0} % of 90 N)", 100.0 * u));
                    }
                    _ => {
                        ui.label("no force in this source");
                    }
                }
            }
            Picked::Pad(k, i) => {
                let pad = &f.pads[k][i];
                ui.label(format!(
                    "pad {} of ring {}",
                    i + 1,
                    crate::model::machine::RING_NAMES[k + 1]
                ));
                match pad.force {
                    Some(force) => ui.label(format!("contact force {force:.2} N")),
                    None => ui.label("no per-pad force in this source"),
                };
            }
        }
    }
}
