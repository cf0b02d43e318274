//! The study: what to run, on whom, with which gains, and where the live rig is, as a TOML file
//! (docs/studio.md "Study files"). The studio opens and saves it; `scolio simulate` and
//! `scolio record` take it with `--study`, so gains found in the studio rerun from a script.

use crate::sim::request::{ControllerKind, RunRequest};
use crate::sim::runs::PaperRun;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Everything that defines a study: the patient, the run and the gains. Saved as TOML.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Study {
    pub patient: PatientFiles,
    pub run: StudyRun,
    /// Controller parameters by name (e.g. `kd_x`, `am_z`); absent ones keep the run's preset.
    #[serde(default)]
    pub gains: BTreeMap<String, f64>,
    /// Where the live rig is.
    #[serde(default)]
    pub live: LiveSettings,
    /// The clinic store the study's patient is filed in (docs/clinic.md).
    #[serde(default, skip_serializing_if = "ClinicSettings::is_default")]
    pub clinic: ClinicSettings,
}

/// `[clinic]`: which clinic store, which patient in it, and who works in it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClinicSettings {
    /// The store, as `scolio clinic --db` takes it: a SQLite file's path or a PostgreSQL URL
    /// (postgres://USER@HOST/DATABASE; a password belongs in ~/.pgpass or PGPASSWORD, not
    /// here) [default: clinic.sqlite].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub db: Option<String>,
    /// The patient's code in the store: the studio picks them, their live sessions are filed
    /// for them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient: Option<String>,
    /// Who changes are audited under [default: the OS user].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub user: Option<String>,
}

/// The clinic store where none is named.
pub const DEFAULT_CLINIC_DB: &str = "clinic.sqlite";

impl ClinicSettings {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The store's location as given [default: clinic.sqlite].
    pub fn db(&self) -> &str {
        self.db.as_deref().unwrap_or(DEFAULT_CLINIC_DB)
    }
}

/// The live source's addresses (docs/protocol.md): the host binds `bind` and accepts telemetry
/// from `rig` only. Loopback by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveSettings {
    pub bind: String,
    pub rig: String,
    /// The shown history of a live session (the whole session goes to disk): the last
    /// `history_s` seconds at full rate...
    #[serde(default = "default_history_s")]
    pub history_s: f64,
    /// ...and at most this many older samples (the plots), thinned evenly; the 3D view keeps a
    /// tenth as many older frames (a frame per 10 ms where the plots have one per message).
    #[serde(default = "default_history_older")]
    pub history_older: usize,
    /// The pairing key shared with the rig (`scolio rig pair --out FILE`; protocol version 2),
    /// a path as given (relative to the working directory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
    /// Speak the unauthenticated version 1 instead (the rig must be started with it too).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub insecure_v1: bool,
}

/// The shown live history's defaults: seconds at full rate, older samples.
pub const DEFAULT_HISTORY_S: f64 = 30.0;
pub const DEFAULT_HISTORY_OLDER: usize = 30_000;

fn default_history_s() -> f64 {
    DEFAULT_HISTORY_S
}
fn default_history_older() -> usize {
    DEFAULT_HISTORY_OLDER
}

impl Default for LiveSettings {
    fn default() -> Self {
        Self {
            bind: "udp://127.0.0.1:9871".into(),
            rig: "udp://127.0.0.1:9870".into(),
            history_s: default_history_s(),
            history_older: default_history_older(),
            key: None,
            insecure_v1: false,
        }
    }
}

impl LiveSettings {
    /// How the link is secured: the key file (version 2) or version 1, as the study says.
    pub fn security(&self) -> Result<crate::rig::auth::Security, String> {
        crate::rig::auth::Security::resolve(
            self.key.as_deref().map(Path::new),
            self.insecure_v1,
            "[live]",
        )
    }

    /// Both addresses, or which one does not parse and why.
    pub fn addresses(&self) -> Result<(std::net::SocketAddr, std::net::SocketAddr), String> {
        // `udp://HOST:PORT`, as `scolio record --source` takes it, or `HOST:PORT`.
        let parse = |what: &str, v: &str| {
            let t = v.trim();
            t.strip_prefix("udp://")
                .unwrap_or(t)
                .parse::<std::net::SocketAddr>()
                .map_err(|e| format!("{what} \"{v}\" is not an address:port ({e})"))
        };
        Ok((parse("bind", &self.bind)?, parse("rig", &self.rig)?))
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatientFiles {
    pub scan: PathBuf,
    pub landmarks: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyRun {
    /// "M" (the whole machine's correction), "B", "C" or "D".
    pub run: String,
    /// The machine file of run M [default: the shipped patient's, assets/exoskeleton/machine.toml].
    #[serde(default)]
    pub machine: Option<PathBuf>,
    /// "ic" or "mraic".
    pub controller: String,
    #[serde(default)]
    pub trajectory: Option<PathBuf>,
    #[serde(default = "one")]
    pub seed: u64,
    #[serde(default = "default_perturbation")]
    pub perturbation: f64,
    #[serde(default = "one_f")]
    pub noise_scale: f64,
    /// The model error's inertial fraction when it differs from `perturbation` (kinematic).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertial_perturbation: Option<f64>,
    /// "symmetric" (the paper's) or "systematic" (docs/sweeps.md).
    #[serde(default = "symmetric", skip_serializing_if = "is_symmetric")]
    pub perturbation_form: String,
    /// The environment's stiffness and damping scaled, the run-B plane moved (mm).
    #[serde(default = "one_f", skip_serializing_if = "is_one")]
    pub torso_stiffness_scale: f64,
    #[serde(default = "one_f", skip_serializing_if = "is_one")]
    pub torso_damping_scale: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub contact_offset_mm: f64,
    /// The control period (s) [default: the run's].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// Stop at the 70 N contact limit (else only count).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub stop_at_contact_limit: bool,
    /// Identify the torso online (runs B-D; run M at each ring), with the probing motion or not.
    #[serde(default, skip_serializing_if = "is_false")]
    pub identify: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub probe: bool,
    /// A torso file to press on instead of the run's environment (runs B-D: a `[[pad]]` file;
    /// run M: a coupled-torso file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torso_file: Option<PathBuf>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn symmetric() -> String {
    "symmetric".into()
}
fn is_symmetric(s: &str) -> bool {
    s == "symmetric"
}
fn is_one(x: &f64) -> bool {
    *x == 1.0
}
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}
fn yes() -> bool {
    true
}
fn is_true(b: &bool) -> bool {
    *b
}

impl StudyRun {
    /// The engine's settings of this `[run]`: its controller (the rings' design for
    /// `ic-rings`), seed, model error, noise, environment, period and limit.
    pub fn settings(&self) -> Result<crate::sim::settings::RunSettings, String> {
        let mut s = crate::sim::settings::RunSettings::new(controller_kind(&self.controller)?);
        if self.controller == RINGS_CONTROLLER {
            s.design = crate::sim::machine_runs::MachineDesign::Rings;
        }
        s.seed = self.seed;
        s.perturbation = self.perturbation;
        s.inertial_perturbation = self.inertial_perturbation;
        s.perturbation_form = self.perturbation_form()?;
        s.environment = self.environment();
        s.noise_scale = self.noise_scale;
        s.stop_at_contact_limit = self.stop_at_contact_limit;
        s.dt = self.dt;
        Ok(s)
    }

    fn perturbation_form(&self) -> Result<crate::sim::perturb::PerturbationForm, String> {
        crate::sim::perturb::PERTURBATION_FORMS
            .iter()
            .find(|(n, _)| *n == self.perturbation_form)
            .map(|(_, f)| *f)
            .ok_or_else(|| {
                format!(
                    "perturbation_form \"{}\" is not symmetric or systematic",
                    self.perturbation_form
                )
            })
    }

    fn environment(&self) -> crate::sim::plant::EnvironmentChange {
        crate::sim::plant::EnvironmentChange {
            stiffness_scale: self.torso_stiffness_scale,
            damping_scale: self.torso_damping_scale,
            plane_offset_m: self.contact_offset_mm * 1e-3,
        }
    }
}

fn one() -> u64 {
    1
}
fn one_f() -> f64 {
    1.0
}
fn default_perturbation() -> f64 {
    0.3
}

impl Default for Study {
    fn default() -> Self {
        Self {
            patient: PatientFiles {
                scan: crate::io::shipped(crate::io::DEFAULT_SCAN),
                landmarks: crate::io::shipped(crate::io::DEFAULT_LANDMARKS),
            },
            run: StudyRun {
                run: "M".into(),
                machine: None,
                controller: "mraic".into(),
                trajectory: None,
                seed: 1,
                perturbation: 0.3,
                noise_scale: 1.0,
                inertial_perturbation: None,
                perturbation_form: symmetric(),
                torso_stiffness_scale: 1.0,
                torso_damping_scale: 1.0,
                contact_offset_mm: 0.0,
                dt: None,
                stop_at_contact_limit: true,
                identify: false,
                probe: false,
                torso_file: None,
            },
            gains: BTreeMap::new(),
            live: LiveSettings::default(),
            clinic: ClinicSettings::default(),
        }
    }
}

pub fn paper_run(name: &str) -> Result<PaperRun, String> {
    match name {
        "B" | "b" => Ok(PaperRun::B),
        "C" | "c" => Ok(PaperRun::C),
        "D" | "d" => Ok(PaperRun::D),
        "M" | "m" => Err("run M is the whole machine's (Study::machine_request)".into()),
        other => Err(format!("run \"{other}\" is not one of M, B, C, D")),
    }
}

/// The key of SGP k's (0-based) parameter `name` in a machine study's gains: `sgp2/kd_x`.
pub fn machine_gain_key(k: usize, name: &str) -> String {
    format!("sgp{}/{name}", k + 1)
}

/// The study's name of the rings' fixed impedance in {H} (run M only).
pub const RINGS_CONTROLLER: &str = "ic-rings";

pub fn controller_kind(name: &str) -> Result<ControllerKind, String> {
    crate::control::registry::choice(name)
        .ok()
        .filter(|c| !c.machine_only() || c.name == RINGS_CONTROLLER)
        .map(|c| c.kind)
        .ok_or_else(|| {
            format!(
                "controller \"{name}\" is not one of {}, {RINGS_CONTROLLER}",
                crate::control::registry::CONTROLLERS
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

impl Study {
    /// Run `i` of `sweep` as a study on `patient`, with its exact parameters: the run, the
    /// controller, the seed, the model error, the noise, the environment and the gains. The
    /// studio plays single-SGP runs and the machine's run M; a machine run of B-D, a plan's
    /// session or a coupled controller is refused with what runs it instead.
    pub fn of_sweep_run(
        sweep: &crate::sweep::Sweep,
        i: u64,
        patient: PatientFiles,
    ) -> Result<Self, String> {
        use crate::sim::machine_runs::MachineRun;
        use crate::sweep::Base;
        if i >= sweep.total_runs() {
            return Err(format!(
                "run {i} is not in the sweep ({} runs)",
                sweep.total_runs()
            ));
        }
        let p = crate::sweep::run::point_settings(sweep, i);
        let elsewhere = |what: &str| {
            format!(
                "run {i} ({what}) does not open in the studio: `scolio simulate` runs it (its parameters are in the table's row)"
            )
        };
        let set = &p.settings;
        if set.design == crate::sim::machine_runs::MachineDesign::PerSgpCoupled {
            return Err(elsewhere("a coupled controller"));
        }
        let (run, machine, trajectory) = match &sweep.base {
            Base::Paper {
                run,
                trajectory_file,
                ..
            } => (format!("{run:?}"), None, trajectory_file.clone()),
            Base::Machine {
                run: MachineRun::M,
                machine_file,
                ..
            } => ("M".to_string(), machine_file.clone(), None),
            Base::Machine { .. } => return Err(elsewhere("a paper run on the machine")),
            Base::Session { .. } => return Err(elsewhere("a plan's session")),
        };
        let mut gains = BTreeMap::new();
        for (name, v) in &p.gains {
            if run == "M" && !name.contains('/') {
                for k in 0..3 {
                    gains.insert(machine_gain_key(k, name), *v);
                }
            } else {
                gains.insert(name.clone(), *v);
            }
        }
        let form = crate::sim::perturb::PERTURBATION_FORMS
            .iter()
            .find(|(_, f)| *f == set.perturbation_form)
            .map(|(n, _)| n.to_string())
            .unwrap_or_else(symmetric);
        Ok(Self {
            patient,
            run: StudyRun {
                run,
                machine,
                controller: p.controller_name.clone(),
                trajectory,
                seed: set.seed,
                perturbation: set.perturbation,
                noise_scale: set.noise_scale,
                inertial_perturbation: (set.inertial() != set.perturbation)
                    .then_some(set.inertial()),
                perturbation_form: form,
                torso_stiffness_scale: set.environment.stiffness_scale,
                torso_damping_scale: set.environment.damping_scale,
                contact_offset_mm: set.environment.plane_offset_m * 1e3,
                dt: set.dt,
                stop_at_contact_limit: set.stop_at_contact_limit,
                identify: false,
                probe: false,
                torso_file: None,
            },
            gains,
            live: LiveSettings::default(),
            clinic: ClinicSettings::default(),
        })
    }

    /// Whether the study runs the whole machine (run M).
    pub fn is_machine(&self) -> bool {
        matches!(self.run.run.as_str(), "M" | "m")
    }

    /// The machine run this study asks for, with the machine and its coupled torso (files read
    /// here); gains `sgpK/name` go to SGP K's controller, a bare name to all three.
    pub fn machine_request(
        &self,
    ) -> Result<
        (
            crate::sim::machine_runs::MachineRunRequest,
            crate::model::machine::Exoskeleton,
            Option<crate::model::coupled_torso::CoupledTorso>,
        ),
        String,
    > {
        use crate::io::machine_toml::{SHIPPED_MACHINE, load_machine_and_torso};
        use crate::sim::machine_runs::{MachineRun, MachineRunRequest};
        let path = self
            .run
            .machine
            .clone()
            .unwrap_or_else(|| crate::io::shipped(SHIPPED_MACHINE));
        let (ex, torso) = load_machine_and_torso(&path).map_err(|e| e.to_string())?;
        let mut req = MachineRunRequest::new(MachineRun::M, controller_kind(&self.run.controller)?);
        req.settings = self.run.settings()?;
        let gains: Vec<(String, f64)> = self.gains.iter().map(|(k, v)| (k.clone(), *v)).collect();
        crate::sim::machine_runs::split_machine_parameters(&gains, &mut req.parameters)?;
        if self.run.identify {
            req.settings.identify = Some(crate::control::identify::IdentifySettings::rings());
        }
        if self.run.probe {
            req.probe = Some(crate::sim::machine_loop::machine_default_probe());
        }
        // A machine study's torso file is a coupled torso (its [variation] too).
        let torso = match &self.run.torso_file {
            Some(path) => Some(
                crate::io::machine_toml::load_coupled_torso(path, ex.moving_ring_rest())
                    .map_err(|e| e.to_string())?,
            ),
            None => torso,
        };
        Ok((req, ex, torso))
    }

    /// The run this study asks for (the trajectory file is read here).
    pub fn request(&self) -> Result<RunRequest, String> {
        if self.run.controller == RINGS_CONTROLLER {
            return Err(format!(
                "controller {RINGS_CONTROLLER} is the whole machine's: it needs run M"
            ));
        }
        let mut req = RunRequest::new(
            paper_run(&self.run.run)?,
            controller_kind(&self.run.controller)?,
        );
        if let Some(path) = &self.run.trajectory {
            req.trajectory =
                Some(crate::io::trajectory_toml::load_trajectory(path).map_err(|e| e.to_string())?);
        }
        req.settings = self.run.settings()?;
        if self.run.identify {
            req.settings.identify = Some(Default::default());
        }
        if self.run.probe {
            req.probe = Some(crate::sim::closed_loop::Probe::default_probe());
        }
        if let Some(path) = &self.run.torso_file {
            let start = match &req.trajectory {
                Some(t) => t.sample(0.0).pose,
                None => crate::sim::runs::trajectory(req.run).sample(0.0).pose,
            };
            req.torso =
                Some(crate::io::torso_toml::load_torso(path, start).map_err(|e| e.to_string())?);
        }
        req.parameters = self.gains.iter().map(|(k, v)| (k.clone(), *v)).collect();
        Ok(req)
    }

    pub fn to_toml(&self) -> String {
        format!(
            "# scolio-studio study: the patient, the run and the gains\n{}",
            toml::to_string_pretty(self).expect("a study serialises")
        )
    }

    pub fn parse(text: &str, source: &Path) -> Result<Self, String> {
        let study: Study =
            toml::from_str(text).map_err(|e| format!("{}: {e}", source.display()))?;
        if !study.is_machine() {
            paper_run(&study.run.run).map_err(|e| format!("{}: [run] {e}", source.display()))?;
        }
        controller_kind(&study.run.controller)
            .map_err(|e| format!("{}: [run] {e}", source.display()))?;
        study
            .live
            .addresses()
            .map_err(|e| format!("{}: [live] {e}", source.display()))?;
        if !(study.live.history_s.is_finite() && study.live.history_s > 0.0) {
            return Err(format!(
                "{}: [live] history_s = {} must be a positive number of seconds",
                source.display(),
                study.live.history_s
            ));
        }
        for (k, v) in &study.gains {
            if !v.is_finite() {
                return Err(format!(
                    "{}: [gains] {k} = {v} is not finite",
                    source.display()
                ));
            }
        }
        Ok(study)
    }

    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(&text, path)
    }

    pub fn save(&self, path: &Path) -> Result<(), String> {
        std::fs::write(path, self.to_toml())
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))
    }
}
