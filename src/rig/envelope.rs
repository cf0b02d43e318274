//! What the rig's two sides share: the rig's machine (its three SGPs, their rest poses and the
//! torso its pads press on), the safety envelope every target is clamped to (the host before
//! sending, the software rig again on receipt), the pads' wrench, and the controller presets and
//! gain names of a complete gains message. Both `host` and `emulator` stand on it; neither
//! depends on the other.

use super::protocol::{ControllerId, GAIN_SLOTS, Target};
use crate::control::impedance::ImpedanceController;
use crate::control::mraic::MraicController;
use crate::model::coupled_torso::CoupledTorso;
use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::Exoskeleton;
use crate::model::pose::Pose;
use crate::model::pose::Vec6;
use crate::model::sgp::Sgp;
use crate::model::trajectory::{Segment, SegmentKind, Trajectory};
use crate::sim::runs::{machine_ic_gains, machine_mraic_gains};

/// The machine a rig is: the exoskeleton (each SGP's own geometry, mount and rest pose) and the
/// coupled torso its 18 pads press on (their points and push directions; the software rig also
/// simulates the torso's tissue and spine). Rig and host must be given the same one: set-points
/// are offsets from each SGP's rest pose, strokes are lengths less each SGP's retracted lengths.
#[derive(Clone, Debug, PartialEq)]
pub struct RigMachine {
    pub exoskeleton: Exoskeleton,
    pub torso: CoupledTorso,
}

impl RigMachine {
    /// The shipped patient's machine (`assets/exoskeleton/machine.toml`, built in).
    pub fn shipped() -> Self {
        let (exoskeleton, torso) = crate::io::machine_toml::shipped_machine();
        Self { exoskeleton, torso }
    }

    /// A machine file with its coupled torso (a rig presses on a torso: a machine file without
    /// one is refused).
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let (exoskeleton, torso) =
            crate::io::machine_toml::load_machine_and_torso(path).map_err(|e| e.to_string())?;
        let torso = torso.ok_or_else(|| {
            format!(
                "{}: a rig's machine names its coupled torso (key `torso`): its pads' layout",
                path.display()
            )
        })?;
        Ok(Self { exoskeleton, torso })
    }

    /// Press on `torso` instead: its tissue, spine and variation; refused unless its pads sit
    /// where this machine's do (the host reads their layout from the machine file).
    pub fn set_torso(&mut self, torso: CoupledTorso) -> Result<(), String> {
        for (k, (a, b)) in self.torso.levels.iter().zip(&torso.levels).enumerate() {
            let same = a.pads.len() == b.pads.len()
                && a.pads.iter().zip(&b.pads).all(|(p, q)| {
                    (p.point - q.point).norm() < 1e-9 && (p.direction - q.direction).norm() < 1e-9
                });
            if !same {
                return Err(format!(
                    "ring {} ({}): its pads are not where the machine's are",
                    k + 1,
                    a.name
                ));
            }
        }
        self.torso = torso;
        Ok(())
    }

    /// Rest pose of SGP k (0-based) as the six coordinates of its set-points' zero.
    pub fn rest_chi(&self, k: usize) -> [f64; 6] {
        self.exoskeleton.rest[k].to_xyz_angles()
    }

    /// The rings' poses in {H} (hip, T11, T7, T4) and the wrench each moving ring exerts on the
    /// torso, at its origin, in {H}, from its six pads' readings (N, signed, + pushing) and the
    /// three SGPs' poses: the force sensors are the only contact measurement.
    pub fn rings_wrench(&self, poses: &[Pose; 3], pad_n: &[f64; 18]) -> ([Pose; 4], [Vec6; 3]) {
        let rings = self.exoskeleton.ring_poses(poses);
        let w = std::array::from_fn(|k| {
            self.torso
                .wrench_of_pads(k, &rings[k + 1], &pad_n[6 * k..6 * k + 6])
        });
        (rings, w)
    }

    /// The wrench ring k+1 exerts on the torso, at O_Bk in SGP k's base frame {A_k} (the F_e its
    /// controller and its impedance estimate take): [`Self::rings_wrench`] turned into {A_k}.
    pub fn pads_wrench(&self, poses: &[Pose; 3], pad_n: &[f64; 18]) -> [Vec6; 3] {
        let (rings, w) = self.rings_wrench(poses, pad_n);
        in_base_frames(&self.exoskeleton, &rings, &w)
    }
}

/// Wrenches given in {H} at each moving ring, expressed in each SGP's base frame {A_k}.
pub fn in_base_frames(ex: &Exoskeleton, rings: &[Pose; 4], w: &[Vec6; 3]) -> [Vec6; 3] {
    std::array::from_fn(|k| {
        let to_a = rings[k].compose(&ex.mounts[k]).rotation.inverse();
        crate::sim::machine_loop::rotate_wrench(&to_a, &w[k])
    })
}

/// A trajectory that holds `chi` (longer than any session).
pub fn hold_at(chi: [f64; 6]) -> Trajectory {
    Trajectory::new(
        chi,
        vec![Segment {
            kind: SegmentKind::Hold,
            duration: 1e9,
        }],
    )
    .expect("a hold at a finite pose is a valid trajectory")
}

/// What a set-point's target makes an SGP follow on the rig (docs/protocol.md, "Set-point"): a
/// quintic from the pose it has (`from`) to its rest (`rest`) plus the target's offset in the
/// target's duration, then a hold. The rig follows it; the host reproduces it for the ghost and
/// the tracking error.
pub fn setpoint_plan(
    rest: &[f64; 6],
    from: [f64; 6],
    target: &Target,
) -> Result<Trajectory, String> {
    let to: [f64; 6] = std::array::from_fn(|i| rest[i] + target.pose[i] as f64);
    Trajectory::new(
        from,
        vec![
            Segment {
                kind: SegmentKind::Quintic { to },
                duration: target.duration_s as f64,
            },
            Segment {
                kind: SegmentKind::Hold,
                duration: 1e9,
            },
        ],
    )
    .map_err(|e| e.to_string())
}

/// The geometry the controllers' parameter lists are read from (their names and ranges do not
/// depend on it): the paper's SGP2.
pub fn parameter_geometry() -> Sgp {
    crate::io::sgp_toml::paper_sgp2()
}

/// The host's envelope for targets: +-50 mm and +-20 deg about rest, a duration of at least 50 ms;
/// a value that is not a number becomes rest (0) and a duration that is not one, 1 s.
pub fn clamp_target(t: &Target) -> Target {
    let lim = |i: usize| if i < 3 { 0.05 } else { 20f32.to_radians() };
    Target {
        pose: std::array::from_fn(|i| {
            let v = t.pose[i];
            if v.is_finite() {
                v.clamp(-lim(i), lim(i))
            } else {
                0.0
            }
        }),
        duration_s: if t.duration_s.is_finite() {
            t.duration_s.max(0.05)
        } else {
            1.0
        },
    }
}

/// Whether every limb of `sgp` is inside its stroke with the platform at `rest` + `offset`.
fn within_stroke(sgp: &Sgp, rest: &[f64; 6], offset: &[f32; 6], scale: f32) -> bool {
    let chi: [f64; 6] = std::array::from_fn(|i| rest[i] + (scale * offset[i]) as f64);
    let l = inverse_kinematics(sgp, &Pose::from_xyz_angles(&chi)).length;
    sgp.outside_stroke(&l, 0.0).is_none()
}

/// The whole envelope: [`clamp_target`], then the offset from `rest` (the SGP's rest pose as
/// six coordinates) scaled back (bisection, to 1e-6 of it) until every limb of `sgp` is inside
/// its 50 mm stroke at the target.
pub fn clamp_target_to_stroke(sgp: &Sgp, rest: &[f64; 6], t: &Target) -> Target {
    let t = clamp_target(t);
    if within_stroke(sgp, rest, &t.pose, 1.0) {
        return t;
    }
    if !within_stroke(sgp, rest, &t.pose, 0.0) {
        return Target {
            pose: [0.0; 6],
            duration_s: t.duration_s,
        };
    }
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    for _ in 0..20 {
        let mid = 0.5 * (lo + hi);
        if within_stroke(sgp, rest, &t.pose, mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Target {
        pose: t.pose.map(|v| v * lo),
        duration_s: t.duration_s,
    }
}

/// The controllers the rig starts with on each SGP: the presets of the paper's run B
/// ([`machine_ic_gains`], [`machine_mraic_gains`]).
pub fn preset_controllers(sgp: &crate::model::sgp::Sgp) -> (ImpedanceController, MraicController) {
    (
        ImpedanceController::new(sgp.clone(), machine_ic_gains())
            .expect("the paper's IC gains are valid"),
        MraicController::new(sgp.clone(), machine_mraic_gains())
            .expect("the paper's MRAIC gains are valid"),
    )
}

/// The rig's controller for a run's: IC or MRAIC (the protocol's controller ids); the other
/// laws of the registry are a simulation's, which the rig does not run.
pub fn rig_controller(kind: crate::sim::request::ControllerKind) -> Result<ControllerId, String> {
    match kind.name() {
        "ic" => Ok(ControllerId::Ic),
        "mraic" => Ok(ControllerId::Mraic),
        other => Err(format!(
            "the rig runs ic or mraic; {other} is a simulation's"
        )),
    }
}

/// The parameter names of a gains message's slots, in the documented order.
pub fn gain_names(controller: ControllerId) -> Vec<String> {
    let groups: &[&str] = match controller {
        ControllerId::Ic => &["md", "cd", "kd"],
        ControllerId::Mraic => &["am", "bm", "a0", "b0", "c0", "qa", "qb", "qc", "p1", "p2"],
        ControllerId::None => &[],
    };
    let mut out: Vec<String> = groups
        .iter()
        .flat_map(|g| crate::control::AXES.iter().map(move |a| format!("{g}_{a}")))
        .collect();
    out.truncate(GAIN_SLOTS);
    out
}
