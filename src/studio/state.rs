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

pub use crate::sim::limits::LimitWatch;

/// Stroke, actuator force and contact force of a run against their limits.
pub fn safety(outcome: &RunOutcome) -> [LimitWatch; 3] {
    let sgp = &outcome.scenario.sgp;
    let a = &sgp.actuator;
    let samples = &outcome.result.samples;
    // Stroke: how far each limb is from the nearer end of its travel, in mm of the 50 mm.
    let mut stroke = LimitWatch::new("stroke", "mm", a.stroke * 1e3);
    for s in samples {
        let limbs = inverse_kinematics(sgp, &Pose::from_xyz_angles(&s.chi));
        for i in 0..6 {
            stroke.observe_value(a.stroke_used(i, limbs.length[i]) * 1e3, s.t);
        }
    }
    let mut force = LimitWatch::new("actuator force", "N", a.max_force);
    for s in samples {
        for f in s.tau {
            force.observe_value(f.abs(), s.t);
        }
    }
    let r = &outcome.result;
    let mut contact = LimitWatch::new("contact force", "N", r.contact_force_limit);
    for s in samples {
        contact.observe_value(s.fe.fixed_rows::<3>(0).norm(), s.t);
    }
    // The first time over the limit as the loop counted it (its ticks over 70 N).
    contact.reached_at = r.contact_limit_first_s;
    [stroke, force, contact]
}

/// The safety limits of a live session, kept up to date frame by frame from what the rig
/// measures: stroke of all 18 limbs (potentiometers), actuator force of all 18 (duty cycles)
/// against 90 N, and each pad's contact force against 70 N.
pub fn live_limits_start(machine: &crate::model::machine::Exoskeleton) -> [LimitWatch; 3] {
    machine_limits(&machine.sgps[0].actuator, crate::rig::host::CONTACT_LIMIT_N)
}

/// The three limits of the whole machine, none reached yet: the 18 strokes, the 18 actuator
/// forces and each pad against `contact_limit`.
fn machine_limits(a: &crate::model::sgp::Actuator, contact_limit: f64) -> [LimitWatch; 3] {
    [
        LimitWatch::new("stroke (18 limbs)", "mm", a.stroke * 1e3),
        LimitWatch::new("actuator force (18)", "N", a.max_force),
        LimitWatch::new("contact force (per pad)", "N", contact_limit),
    ]
}

/// Take one live frame into the limits: each limb's extension (mm, the potentiometers) by the
/// actuator's stroke use, each duty cycle's force, each pad.
pub fn live_limits_update(
    limits: &mut [LimitWatch; 3],
    machine: &crate::model::machine::Exoskeleton,
    f: &crate::rig::live_state::LiveFrame,
) {
    let [stroke, force, contact] = limits;
    for (i, mm) in f.stroke_mm.iter().enumerate() {
        let a = &machine.sgps[i / 6].actuator;
        stroke.observe_value(a.stroke_used_at(mm * 1e-3) * 1e3, f.t);
    }
    for n in f.actuator_n {
        force.observe_value(n.abs(), f.t);
    }
    for n in f.pad_n {
        contact.observe_value(n.abs(), f.t);
    }
}

/// Stroke, actuator force and pad force of a machine run against their limits: all 18 limbs
/// (each SGP's own geometry), all 18 actuators, each of the 18 pads.
pub fn machine_safety(m: &crate::sim::machine_runs::MachineRunOutcome) -> [LimitWatch; 3] {
    let ex = &m.scenario.machine;
    let [mut stroke, mut force, mut pads] =
        machine_limits(&ex.sgps[0].actuator, m.result.contact_force_limit);
    for s in &m.result.samples {
        for (k, sgp) in ex.sgps.iter().enumerate() {
            let limbs = inverse_kinematics(sgp, &Pose::from_xyz_angles(&s.sgp[k].chi));
            for i in 0..6 {
                stroke.observe_value(sgp.actuator.stroke_used(i, limbs.length[i]) * 1e3, s.t);
            }
            for f in s.sgp[k].tau {
                force.observe_value(f.abs(), s.t);
            }
            for f in s.pads[k] {
                pads.observe_value(f.abs(), s.t);
            }
        }
    }
    [stroke, force, pads]
}
