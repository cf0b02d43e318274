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
    pub run: RunSettings,
    /// Controller parameters by name (e.g. `kd_x`, `am_z`); absent ones keep the run's preset.
    #[serde(default)]
    pub gains: BTreeMap<String, f64>,
    /// Where the live rig is.
    #[serde(default)]
    pub live: LiveSettings,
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
        }
    }
}

impl LiveSettings {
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
pub struct RunSettings {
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
                scan: crate::io::shipped(crate::scene::DEFAULT_SCAN),
                landmarks: crate::io::shipped(crate::scene::DEFAULT_LANDMARKS),
            },
            run: RunSettings {
                run: "M".into(),
                machine: None,
                controller: "mraic".into(),
                trajectory: None,
                seed: 1,
                perturbation: 0.3,
                noise_scale: 1.0,
            },
            gains: BTreeMap::new(),
            live: LiveSettings::default(),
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

pub fn controller_kind(name: &str) -> Result<ControllerKind, String> {
    match name {
        "ic" | "IC" => Ok(ControllerKind::Ic),
        "mraic" | "MRAIC" => Ok(ControllerKind::Mraic),
        other => Err(format!("controller \"{other}\" is not one of ic, mraic")),
    }
}

impl Study {
    /// Whether the study runs the whole machine (run M).
    pub fn is_machine(&self) -> bool {
        matches!(self.run.run.as_str(), "M" | "m")
    }

    /// The machine run this study asks for, with the machine and its coupled torso (files read
    /// here); gains `sgpK/name` go to SGP K's controller.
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
        req.seed = self.run.seed;
        req.perturbation = self.run.perturbation;
        req.noise_scale = self.run.noise_scale;
        for (key, v) in &self.gains {
            let Some((sgp, name)) = key.split_once('/') else {
                return Err(format!(
                    "gain {key}: a machine study's gains are sgp1/NAME, sgp2/NAME or sgp3/NAME"
                ));
            };
            let k = match sgp {
                "sgp1" => 0,
                "sgp2" => 1,
                "sgp3" => 2,
                _ => return Err(format!("gain {key}: {sgp} is not sgp1, sgp2 or sgp3")),
            };
            req.parameters[k].push((name.to_string(), *v));
        }
        Ok((req, ex, torso))
    }

    /// The run this study asks for (the trajectory file is read here).
    pub fn request(&self) -> Result<RunRequest, String> {
        let mut req = RunRequest::new(
            paper_run(&self.run.run)?,
            controller_kind(&self.run.controller)?,
        );
        if let Some(path) = &self.run.trajectory {
            req.trajectory =
                Some(crate::io::trajectory_toml::load_trajectory(path).map_err(|e| e.to_string())?);
        }
        req.seed = self.run.seed;
        req.perturbation = self.run.perturbation;
        req.noise_scale = self.run.noise_scale;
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
