//! The gain widgets: one slider and typed field per controller parameter, with its unit, range
//! and the reason beside a refused value; the same widgets for a simulation and for the rig.

use crate::control::ParamSpec;
use std::collections::BTreeMap;

const AXES: [&str; 6] = crate::control::AXES;

/// The gains panel's own state: the controller's parameters (each SGP's on a machine), and what
/// is typed in each field.
#[derive(Default)]
pub struct GainsPanel {
    /// The controller's parameters for the current study (names, units, ranges, values): on a
    /// machine, the shown SGP's.
    pub specs: Vec<ParamSpec>,
    /// Each SGP's controller parameters, for a machine study.
    pub machine_specs: [Vec<ParamSpec>; 3],
    /// Set one value for all six axes of a gain.
    pub shared_axes: bool,
    /// What is typed in each gain's field, and why a typed value was refused.
    pub typed: BTreeMap<String, String>,
    pub refused: BTreeMap<String, String>,
}

/// What the gains panel asks of the app.
#[derive(Clone, Debug, PartialEq)]
pub enum GainAction {
    /// Set a parameter (the six axes of it with `shared_axes`) and re-run.
    Set(String, f64),
    /// Back to the run's presets.
    Reset,
    /// Show and tune SGP k (0-based) of a machine run.
    ShowSgp(usize),
}

impl GainsPanel {
    /// The panel: on a machine (`sgp` the SGP shown) the SGP's buttons, the shared-axes box, the
    /// reset, a widget per parameter; what the user did.
    pub fn ui(&mut self, ui: &mut egui::Ui, sgp: Option<usize>) -> Option<GainAction> {
        ui.heading("Gains");
        let mut action = sgp
            .and_then(|k| sgp_selector(ui, "gains of", k))
            .map(GainAction::ShowSgp);
        ui.checkbox(&mut self.shared_axes, "one value for all six axes");
        if ui.button("reset to the run's presets").clicked() {
            self.typed.clear();
            self.refused.clear();
            action = Some(GainAction::Reset);
        }
        let set = gain_widgets(
            ui,
            &self.specs,
            self.shared_axes,
            &mut self.typed,
            &mut self.refused,
        );
        set.map(|(name, value)| GainAction::Set(name, value))
            .or(action)
    }

    /// What became of a value set: shown as typed, or refused with the reason.
    pub fn settled(&mut self, name: String, value: f64, result: Result<(), String>) {
        settle(&mut self.typed, &mut self.refused, name, value, result);
    }
}

/// What became of a value a gain widget set (the simulation's and the rig's alike): shown as
/// typed, or refused with the reason beside it.
pub(crate) fn settle(
    typed: &mut BTreeMap<String, String>,
    refused: &mut BTreeMap<String, String>,
    name: String,
    value: f64,
    result: Result<(), String>,
) {
    match result {
        Ok(()) => {
            refused.remove(&name);
            typed.insert(name, format!("{value}"));
        }
        Err(why) => {
            refused.insert(name, why);
        }
    }
}

/// Which SGP (0-based) of a machine run to show: `k` now, the one clicked if another.
pub(crate) fn sgp_selector(ui: &mut egui::Ui, label: &str, k: usize) -> Option<usize> {
    let mut j = k;
    ui.horizontal(|ui| {
        ui.label(label);
        for i in 0..3 {
            ui.selectable_value(&mut j, i, format!("SGP{}", i + 1));
        }
    });
    (j != k).then_some(j)
}

/// The parameters a gain widget sets: `name`, or with `shared_axes` the six axes of its group
/// (`kd_x` -> `kd_x` .. `kd_gamma`).
pub(crate) fn gain_targets(name: &str, shared_axes: bool) -> Vec<String> {
    if shared_axes {
        let prefix = name.split('_').next().unwrap_or(name);
        AXES.iter().map(|a| format!("{prefix}_{a}")).collect()
    } else {
        vec![name.to_string()]
    }
}

/// The widgets of a controller's parameters (slider + typed field per parameter, unit and range
/// shown, the reason beside a refused value), for a simulation and for the rig alike. Returns
/// the parameter set and its value; the caller applies it and records a refusal in `refused`.
pub(crate) fn gain_widgets(
    ui: &mut egui::Ui,
    specs: &[ParamSpec],
    shared_axes: bool,
    typed: &mut BTreeMap<String, String>,
    refused: &mut BTreeMap<String, String>,
) -> Option<(String, f64)> {
    let mut set: Option<(String, f64)> = None;
    let mut group = "";
    for spec in specs {
        let prefix = spec.name.split('_').next().unwrap_or("");
        if shared_axes && !spec.name.ends_with("_x") {
            continue;
        }
        if prefix != group {
            group = prefix;
            ui.add_space(4.0);
            let unit = if spec.unit.is_empty() {
                String::new()
            } else {
                format!(", {}", spec.unit)
            };
            ui.label(
                egui::RichText::new(format!("{prefix} [{} .. {}{unit}]", spec.min, spec.max))
                    .strong(),
            );
        }
        let label = if shared_axes {
            prefix.to_string()
        } else {
            spec.name.clone()
        };
        let mut v = spec.value;
        let log = spec.min > 0.0 && spec.max / spec.min > 100.0;
        // One row per gain: the slider (with its name) and the typed field beside it, which
        // takes any value and says why the controller refuses one (the slider stays in range).
        ui.horizontal(|ui| {
            let slider = egui::Slider::new(&mut v, spec.min..=spec.max)
                .logarithmic(log)
                .show_value(false)
                .text(label.clone());
            if ui.add(slider).changed() {
                set = Some((spec.name.clone(), v));
            }
            let text = typed
                .entry(spec.name.clone())
                .or_insert_with(|| format!("{}", spec.value));
            let r = ui
                .add(egui::TextEdit::singleline(text).desired_width(90.0))
                .accessible_name(format!("{label} value"));
            if r.lost_focus() || (r.changed() && ui.input(|i| i.key_pressed(egui::Key::Enter))) {
                match text.trim().parse::<f64>() {
                    Ok(x) => set = Some((spec.name.clone(), x)),
                    Err(_) => {
                        refused.insert(
                            spec.name.clone(),
                            format!("\"{}\" is not a number", text.trim()),
                        );
                    }
                }
            }
        });
        if let Some(why) = refused.get(&spec.name) {
            ui.colored_label(egui::Color32::LIGHT_RED, why);
        }
    }
    set
}
