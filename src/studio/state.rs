//! The studio's state that is not drawing: the study (scene::study, re-exported here), the
//! transport, and the clinician's plan numbers and safety indicators of a run.
//! No egui here, so the tests can hold it to the model.

use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::RING_NAMES;
use crate::model::pose::Pose;
use crate::patient::spine::{Spine, vertebra_index};
use crate::scene::{PatientModel, SceneFrame};
use crate::sim::request::RunOutcome;

pub use crate::study::*;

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
    /// The major Cobb angle of the frame's spine: the vertebrae's where `spine_is` says so.
    pub cobb_after_deg: Option<f64>,
    /// The rings' curve at the frame (T11, T7 and T4 carried by their rings): the old measure,
    /// beside the vertebrae's for comparison.
    pub rings_cobb_deg: Option<f64>,
    pub spine_is: crate::scene::SpineSource,
    /// The driven vertebrae's moves (where the frame's spine puts them).
    pub moves: Vec<VertebraMove>,
}

pub fn major_cobb(spine: &Spine) -> Option<f64> {
    spine.major_curve(1.0).map(|c| c.cobb_deg)
}

pub fn plan_at(patient: &PatientModel, rest: &SceneFrame, frame: &SceneFrame) -> Plan {
    let after = Spine::new(frame.spine.clone()).ok();
    let moves = RING_NAMES[1..]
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
    let cobb_after_deg = after.as_ref().and_then(major_cobb);
    // A frame without a torso is drawn at the rings' curve already.
    let rings_cobb_deg = match frame.spine_is {
        crate::scene::SpineSource::RingsCurve => cobb_after_deg,
        crate::scene::SpineSource::Vertebrae | crate::scene::SpineSource::Estimate => {
            Spine::new(crate::scene::rings_curve(patient, frame))
                .ok()
                .as_ref()
                .and_then(major_cobb)
        }
    };
    Plan {
        cobb_before_deg: major_cobb(&patient.spine),
        cobb_after_deg,
        rings_cobb_deg,
        spine_is: frame.spine_is,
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

pub fn live_limits_update(limits: &mut [Limit; 3], f: &crate::rig::live_state::LiveFrame) {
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
