//! The studio's state that is not drawing: the study (what to run, on whom, with which gains) as
//! a TOML file, the transport, and the clinician's plan numbers and safety indicators of a run.
//! No egui here, so the tests can hold it to the model.

use crate::model::kinematics::inverse_kinematics;
use crate::model::pose::Pose;
use crate::patient::rings::LEVELS;
use crate::patient::spine::{Spine, vertebra_index};
use crate::scene::{PatientModel, SceneFrame};
use crate::sim::request::{ControllerKind, RunOutcome, RunRequest};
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
}

impl Default for LiveSettings {
    fn default() -> Self {
        Self {
            bind: "udp://127.0.0.1:9871".into(),
            rig: "udp://127.0.0.1:9870".into(),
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

/// Play, pause, speed and loop over a run of `duration` seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transport {
    pub t: f64,
    pub playing: bool,
    /// Simulated seconds per wall second, 0.1 to 10.
    pub speed: f64,
    pub looping: bool,
}

pub const SPEED_RANGE: (f64, f64) = (0.1, 10.0);

impl Default for Transport {
    fn default() -> Self {
        Self {
            t: 0.0,
            playing: false,
            speed: 1.0,
            looping: true,
        }
    }
}

impl Transport {
    /// Advance by `wall` seconds of wall time.
    pub fn advance(&mut self, wall: f64, duration: f64) {
        if !(self.playing && wall.is_finite() && wall > 0.0) {
            return;
        }
        self.t += wall * self.speed.clamp(SPEED_RANGE.0, SPEED_RANGE.1);
        if self.t > duration {
            if self.looping && duration > 0.0 {
                self.t %= duration;
            } else {
                self.t = duration;
                self.playing = false;
            }
        }
    }

    /// One control period forward (or back with `dir` < 0), pausing.
    pub fn step(&mut self, dir: f64, dt: f64, duration: f64) {
        self.playing = false;
        self.t = (self.t + dir.signum() * dt).clamp(0.0, duration);
    }
}

/// How far the driven vertebrae moved, in anatomical terms (patient frame, mm and deg).
#[derive(Clone, Debug, PartialEq)]
pub struct VertebraMove {
    pub level: &'static str,
    /// Towards the patient's left (+) or right, in the coronal plane (mm).
    pub coronal_mm: f64,
    /// Anterior (+) or posterior, in the sagittal plane (mm).
    pub sagittal_mm: f64,
    /// Cranial (+) or caudal, along the body axis (mm).
    pub axial_mm: f64,
    /// The ring's rotation about the body axis (axial rotation, deg), and its tilts in the coronal
    /// (about x) and sagittal (about y) planes.
    pub axial_rotation_deg: f64,
    pub coronal_tilt_deg: f64,
    pub sagittal_tilt_deg: f64,
}

/// The clinician's numbers at one time of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub cobb_before_deg: Option<f64>,
    pub cobb_after_deg: Option<f64>,
    pub moves: Vec<VertebraMove>,
}

pub fn major_cobb(spine: &Spine) -> Option<f64> {
    spine.major_curve(1.0).map(|c| c.cobb_deg)
}

pub fn plan_at(patient: &PatientModel, rest: &SceneFrame, frame: &SceneFrame) -> Plan {
    let after = Spine::new(frame.spine.clone()).ok();
    let moves = LEVELS[1..]
        .iter()
        .enumerate()
        .filter_map(|(k, level)| {
            let i = vertebra_index(level)?;
            let d = frame.spine.get(i)? - rest.spine.get(i)?;
            // Ring rotation relative to its rest, in {P}.
            let r = frame.rings[k + 1].rotation * rest.rings[k + 1].rotation.inverse();
            let (roll, pitch, yaw) = r.euler_angles();
            Some(VertebraMove {
                level,
                coronal_mm: d.y * 1e3,
                sagittal_mm: d.x * 1e3,
                axial_mm: d.z * 1e3,
                axial_rotation_deg: yaw.to_degrees(),
                coronal_tilt_deg: roll.to_degrees(),
                sagittal_tilt_deg: pitch.to_degrees(),
            })
        })
        .collect();
    Plan {
        cobb_before_deg: major_cobb(&patient.spine),
        cobb_after_deg: after.as_ref().and_then(major_cobb),
        moves,
    }
}

/// One safety limit over a whole run: the worst use of it, and when it was first reached.
#[derive(Clone, Debug, PartialEq)]
pub struct Limit {
    pub name: &'static str,
    pub limit: f64,
    pub unit: &'static str,
    pub peak: f64,
    /// First time (s) the limit was reached; `None` if never.
    pub reached_at: Option<f64>,
}

impl Limit {
    pub fn utilisation(&self) -> f64 {
        self.peak / self.limit
    }

    /// One value at time `t`: the peak, and the first time the limit was reached.
    pub fn observe(&mut self, v: f64, t: f64) {
        self.peak = self.peak.max(v);
        if v >= self.limit - 1e-9 && self.reached_at.is_none() {
            self.reached_at = Some(t);
        }
    }

    /// A stroke limit's use of a limb `extension_mm` from full retraction: the distance from
    /// mid-stroke, doubled, so that it reaches the stroke at either end.
    pub fn stroke_used(&self, extension_mm: f64) -> f64 {
        (2.0 * (extension_mm - 0.5 * self.limit)).abs()
    }
}

/// Stroke, actuator force and contact force of a run against their limits.
pub fn safety(outcome: &RunOutcome) -> [Limit; 3] {
    let sgp = &outcome.scenario.sgp;
    let a = &sgp.actuator;
    let samples = &outcome.result.samples;
    // Stroke: how far each limb is from the nearer end of its travel, in mm of the 50 mm.
    let mut stroke = Limit {
        name: "stroke",
        limit: a.stroke * 1e3,
        unit: "mm",
        peak: 0.0,
        reached_at: None,
    };
    for s in samples {
        let limbs = inverse_kinematics(sgp, &Pose::from_xyz_angles(&s.chi));
        for i in 0..6 {
            let ext = (limbs.length[i] - a.retracted_length[i]) * 1e3;
            stroke.observe(stroke.stroke_used(ext), s.t);
        }
    }
    let mut force = Limit {
        name: "actuator force",
        limit: a.max_force,
        unit: "N",
        peak: 0.0,
        reached_at: None,
    };
    for s in samples {
        for f in s.tau {
            force.observe(f.abs(), s.t);
        }
    }
    let r = &outcome.result;
    let contact = Limit {
        name: "contact force",
        limit: r.contact_force_limit,
        unit: "N",
        peak: samples
            .iter()
            .map(|s| (s.fe[0].powi(2) + s.fe[1].powi(2) + s.fe[2].powi(2)).sqrt())
            .fold(0.0, f64::max),
        reached_at: r.contact_limit_first_s,
    };
    [stroke, force, contact]
}

/// The safety limits of a live session, kept up to date frame by frame from what the rig
/// measures: stroke of all 18 limbs (potentiometers), actuator force of all 18 (duty cycles)
/// against 90 N, and each pad's contact force against 70 N.
pub fn live_limits_start(machine: &crate::model::machine::Exoskeleton) -> [Limit; 3] {
    machine_limits(&machine.sgps[0].actuator, crate::rig::host::CONTACT_LIMIT_N)
}

/// The three limits of the whole machine, none reached yet: the 18 strokes, the 18 actuator
/// forces and each pad against `contact_limit`.
fn machine_limits(a: &crate::model::sgp::Actuator, contact_limit: f64) -> [Limit; 3] {
    [
        Limit {
            name: "stroke (18 limbs)",
            limit: a.stroke * 1e3,
            unit: "mm",
            peak: 0.0,
            reached_at: None,
        },
        Limit {
            name: "actuator force (18)",
            limit: a.max_force,
            unit: "N",
            peak: 0.0,
            reached_at: None,
        },
        Limit {
            name: "contact force (per pad)",
            limit: contact_limit,
            unit: "N",
            peak: 0.0,
            reached_at: None,
        },
    ]
}

pub fn live_limits_update(limits: &mut [Limit; 3], f: &crate::rig::host::LiveFrame) {
    let [stroke, force, contact] = limits;
    for mm in f.stroke_mm {
        stroke.observe(stroke.stroke_used(mm), f.t);
    }
    for n in f.actuator_n {
        force.observe(n.abs(), f.t);
    }
    for n in f.pad_n {
        contact.observe(n.abs(), f.t);
    }
}

/// Stroke, actuator force and pad force of a machine run against their limits: all 18 limbs
/// (each SGP's own geometry), all 18 actuators, each of the 18 pads.
pub fn machine_safety(m: &crate::sim::machine_runs::MachineRunOutcome) -> [Limit; 3] {
    let ex = &m.scenario.machine;
    let [mut stroke, mut force, mut pads] =
        machine_limits(&ex.sgps[0].actuator, m.result.contact_force_limit);
    for s in &m.result.samples {
        for (k, sgp) in ex.sgps.iter().enumerate() {
            let limbs = inverse_kinematics(sgp, &Pose::from_xyz_angles(&s.sgp[k].chi));
            for i in 0..6 {
                let ext = (limbs.length[i] - sgp.actuator.retracted_length[i]) * 1e3;
                stroke.observe(stroke.stroke_used(ext), s.t);
            }
            for f in s.sgp[k].tau {
                force.observe(f.abs(), s.t);
            }
            for f in s.pads[k] {
                pads.observe(f.abs(), s.t);
            }
        }
    }
    [stroke, force, pads]
}
