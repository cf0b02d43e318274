//! The scene every view draws (the studio's window and the headless recorder): the patient's
//! scan, the four rings placed in series (ring k+1 = ring k composed with SGP k+1's pose; the hip
//! ring fixed), the 18 limbs with their forces against the 90 N limit, the pads, the contact
//! wrench of each moving ring, the spine (where the run's torso puts the vertebrae, or else the
//! rings' curve, labelled as such), and a ghost of the desired
//! ring poses. Built once from a source, then sampled at any time. Nothing here draws. The study
//! file a scene is made from (patient, run, gains, live rig) is `crate::study`.

use crate::model::kinematics::inverse_kinematics;
use crate::model::machine::RING_NAMES;
use crate::model::pose::{Pose, Vec3, Vec6};
use crate::model::sgp::Sgp;
use crate::patient::mesh::TriMesh;
use crate::patient::rings::Ring;
use crate::patient::spine::Spine;
use crate::sim::closed_loop::{CONTACT_FORCE_LIMIT_N, RunResult};
use std::sync::Arc;

/// What does not change over a run.
#[derive(Clone, Debug)]
pub struct SceneStatic {
    /// The torso scan in the patient frame {P}.
    pub scan: Arc<TriMesh>,
    /// Each ring's solid in its own frame (origin at its centre of mass), hip to T4.
    pub rings: [Arc<TriMesh>; 4],
    /// The three SGPs as drawn (SGP k joins ring k-1 to ring k).
    pub sgps: [Sgp; 3],
    /// What the viewer must be told about where the geometry and motion come from.
    pub labels: Vec<String>,
}

/// One limb as drawn: its two joint centres in {P} and its force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimbView {
    pub base: Vec3,
    pub platform: Vec3,
    /// Actuator force (N), positive extending; `None` when the source has none for this SGP.
    pub force: Option<f64>,
    /// |force| / 90 N.
    pub utilisation: Option<f64>,
}

/// A force-sensor pad as drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PadView {
    pub position: Vec3,
    /// Direction it pushes on the torso ({P}).
    pub normal: Vec3,
    /// Contact force (N) and force / 70 N, where the source measures it per pad.
    pub force: Option<f64>,
    pub utilisation: Option<f64>,
}

/// The wrench a moving ring exerts on the torso, at the ring's origin, in {P}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchView {
    pub origin: Vec3,
    pub force: Vec3,
    pub moment: Vec3,
}

/// The state at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneFrame {
    pub t: f64,
    /// Ring frames in {P}, hip to T4.
    pub rings: [Pose; 4],
    /// The desired ring frames (the ghost).
    pub ghost: [Pose; 4],
    pub limbs: [[LimbView; 6]; 3],
    /// The pads of the three moving rings (T11, T7, T4).
    pub pads: [[PadView; 6]; 3],
    /// Contact wrench of the moving rings, where the source has one.
    pub wrenches: [Option<WrenchView>; 3],
    /// Vertebra centres C7..S1 in {P}: where the source's torso puts them, or, where the source
    /// has no torso, the driven ones following their rings (`spine_is` says which).
    pub spine: Vec<Vec3>,
    pub spine_is: SpineSource,
}

/// What a frame's spine is: the two are different numbers and never shown as each other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpineSource {
    /// The vertebrae where the run's coupled torso puts them (its levels' state at the tick,
    /// every other vertebra recovered through the chain).
    Vertebrae,
    /// No torso in the source: T11, T7 and T4 carried rigidly by their rings, the others
    /// interpolated (the rings' curve, not the spine's).
    RingsCurve,
    /// A live rig (which measures no vertebrae): the model's estimate, the chain's static
    /// equilibrium with the rings where the measured strokes put them. An estimate, not a
    /// measurement.
    Estimate,
}

/// A time-indexed scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub statics: SceneStatic,
    frames: Vec<SceneFrame>,
}

impl Scene {
    pub fn frames(&self) -> &[SceneFrame] {
        &self.frames
    }

    /// Duration of the source (s).
    pub fn duration(&self) -> f64 {
        self.frames.last().map_or(0.0, |f| f.t)
    }

    /// A scene of `frames` in time order; `None` when there are none (a scene has a frame at
    /// every time) or they go back in time.
    pub fn new(statics: SceneStatic, frames: Vec<SceneFrame>) -> Option<Self> {
        let ordered = frames.windows(2).all(|w| w[0].t <= w[1].t);
        (!frames.is_empty() && ordered).then_some(Self { statics, frames })
    }

    /// Append a frame of a source that is still running (live); one older than the last is
    /// refused (returns false).
    pub fn push(&mut self, frame: SceneFrame) -> bool {
        if self.frames.last().is_some_and(|l| frame.t < l.t) {
            return false;
        }
        self.frames.push(frame);
        true
    }

    /// Keep a live scene bounded: the frames of the last `recent_s` all, the older ones thinned
    /// to at most `older` ([`bound_history`]).
    pub fn bound_history(&mut self, recent_s: f64, older: usize) {
        bound_history(&mut self.frames, |f| f.t, recent_s, older);
    }

    /// The frame at time `t`: the last one at or before it (clamped to the run).
    pub fn at(&self, t: f64) -> &SceneFrame {
        let k = self.frames.partition_point(|f| f.t <= t).max(1) - 1;
        &self.frames[k]
    }
}

/// Keep a time-ordered history bounded, however long the source runs: every item of the last
/// `recent_s` (by `time`) kept, the older ones thinned to at most `older` (every other older one
/// dropped, as often as needed, so the oldest is always kept and the older part spans the whole
/// history evenly). Amortised O(1) per item pushed when called after each batch.
pub fn bound_history<T>(items: &mut Vec<T>, time: impl Fn(&T) -> f64, recent_s: f64, older: usize) {
    bound_history_with(items, time, recent_s, older, &mut Vec::<()>::new());
}

/// [`bound_history`], keeping `companion` (one item per item, e.g. each sample's estimate)
/// aligned: the same ones kept of both. A companion of another length is left alone.
pub fn bound_history_with<T, U>(
    items: &mut Vec<T>,
    time: impl Fn(&T) -> f64,
    recent_s: f64,
    older: usize,
    companion: &mut Vec<U>,
) {
    let Some(last) = items.last().map(&time) else {
        return;
    };
    let split = items.partition_point(|x| time(x) < last - recent_s);
    if split <= older.max(1) {
        return;
    }
    let keep = |i: usize| i >= split || i.is_multiple_of(2);
    if companion.len() == items.len() {
        let mut i = 0;
        companion.retain(|_| {
            let k = keep(i);
            i += 1;
            k
        });
    }
    let mut i = 0;
    items.retain(|_| {
        let k = keep(i);
        i += 1;
        k
    });
}

/// The patient as the scene needs it: scan, rings, the derived SGPs and their rest poses.
#[derive(Clone, Debug)]
pub struct PatientModel {
    pub scan: TriMesh,
    pub rings: Vec<Ring>,
    pub spine: Spine,
    /// SGP1..SGP3 joining consecutive rings, and the rest pose of each upper ring in the lower.
    pub sgps: [Sgp; 3],
    pub rest: [Pose; 3],
}

impl PatientModel {
    /// Fit the four rings to the scan and derive SGP1..SGP3 between consecutive rings, each with
    /// the actuators and inertias of `template` (the paper's SGP2) and its upper ring at rest.
    pub fn build(
        scan: TriMesh,
        spine: Spine,
        settings: &crate::patient::rings::RingSettings,
        template: &Sgp,
        source: &str,
    ) -> Result<Self, String> {
        let rings = crate::patient::rings::build_rings(&scan, &spine, settings)
            .map_err(|e| format!("rings of {source}: {e}"))?;
        let mut sgps = Vec::with_capacity(3);
        let mut rest = Vec::with_capacity(3);
        for k in 0..3 {
            let (sgp, r) = crate::patient::rings::derive_sgp(
                &format!("SGP{}", k + 1),
                &rings[k],
                &rings[k + 1],
                template,
                source,
            );
            sgps.push(sgp);
            rest.push(Pose {
                position: r,
                rotation: Default::default(),
            });
        }
        Ok(Self {
            scan,
            rings,
            spine,
            sgps: sgps.try_into().expect("three SGPs"),
            rest: rest.try_into().expect("three rest poses"),
        })
    }
}

/// Load a patient (scan + landmarks, already in the patient frame) and fit its rings and SGPs.
pub fn load_patient(
    scan: &std::path::Path,
    landmarks: &std::path::Path,
) -> Result<PatientModel, String> {
    let mesh = crate::io::mesh_io::load_mesh(scan, None).map_err(|e| e.to_string())?;
    let lm = crate::io::landmarks::load_landmarks(landmarks).map_err(|e| e.to_string())?;
    PatientModel::build(
        mesh.mesh,
        lm.spine,
        &crate::patient::rings::RingSettings::default(),
        &crate::io::sgp_toml::paper_sgp2(),
        &scan.display().to_string(),
    )
}

/// The scene of a closed-loop run of SGP2 on `patient`.
pub fn scene_of_run(patient: &PatientModel, outcome: &crate::sim::request::RunOutcome) -> Scene {
    let start = outcome.scenario.trajectory.sample(0.0).pose;
    from_sgp2_run(
        patient,
        &outcome.result,
        &start,
        "the SGPs are drawn with the geometry derived from this patient's rings (joints at Table 1's angles); the run is simulated on the paper's SGP2 (Table 1)",
    )
}

/// Rotate a wrench given in a frame `f` into {P}.
fn wrench_in(f: &Pose, w: &Vec6) -> WrenchView {
    WrenchView {
        origin: f.position,
        force: f.rotation * Vec3::new(w[0], w[1], w[2]),
        moment: f.rotation * Vec3::new(w[3], w[4], w[5]),
    }
}

/// One frame's ingredients, whatever the source.
struct FrameInput {
    t: f64,
    /// Each SGP's motion from its rest pose, in its base: rest^-1 * pose.
    motion: [Pose; 3],
    ghost: [Pose; 3],
    /// Actuator forces of each SGP (N), where the source has them.
    limb_force: [Option<[f64; 6]>; 3],
    /// Each moving ring's pad forces (N), where the source measures them.
    pad_force: Option<[[f64; 6]; 3]>,
    /// Contact wrench of each moving ring in its SGP's base.
    wrench: [Option<Vec6>; 3],
    /// The vertebrae's displacements from their rest (m, in {P}), where the source has a torso,
    /// and what they are (the torso's state, or the model's estimate on a live rig).
    vertebrae: Option<([Vec3; 19], SpineSource)>,
}

/// The motion `pose` makes from `rest` (both in the same base): rest^-1 * pose.
fn motion_from(rest: &Pose, pose: &Pose) -> Pose {
    let inv = rest.rotation.inverse();
    Pose {
        position: inv * (pose.position - rest.position),
        rotation: inv * pose.rotation,
    }
}

/// The rings in series: the hip fixed, ring k+1 = ring k * rest_k * motion_k.
fn place(patient: &PatientModel, motion: &[Pose; 3]) -> [Pose; 4] {
    let hip = Pose {
        position: patient.rings[0].origin,
        rotation: Default::default(),
    };
    let t11 = hip.compose(&patient.rest[0].compose(&motion[0]));
    let t7 = t11.compose(&patient.rest[1].compose(&motion[1]));
    let t4 = t7.compose(&patient.rest[2].compose(&motion[2]));
    [hip, t11, t7, t4]
}

fn build_frame(patient: &PatientModel, input: &FrameInput) -> SceneFrame {
    let rings = &patient.rings;
    let ring_poses = place(patient, &input.motion);
    let ghost = place(patient, &input.ghost);
    let limbs: [[LimbView; 6]; 3] = std::array::from_fn(|k| {
        let (lower, upper) = (&ring_poses[k], &ring_poses[k + 1]);
        let sgp = &patient.sgps[k];
        let max_force = sgp.actuator.max_force;
        std::array::from_fn(|i| {
            let force = input.limb_force[k].map(|f| f[i]);
            LimbView {
                base: lower.transform_point(&sgp.base_joints[i]),
                platform: upper.transform_point(&sgp.platform_joints[i]),
                force,
                utilisation: force.map(|f| f.abs() / max_force),
            }
        })
    });
    let pads: [[PadView; 6]; 3] = std::array::from_fn(|k| {
        let ring = &rings[k + 1];
        let frame = &ring_poses[k + 1];
        std::array::from_fn(|i| {
            let p = &ring.pads[i];
            let force = input.pad_force.map(|f| f[k][i]);
            PadView {
                position: frame.transform_point(&(p.position - ring.origin)),
                normal: frame.rotation * p.normal,
                force,
                utilisation: force.map(|f| f / CONTACT_FORCE_LIMIT_N),
            }
        })
    });
    // SGP k's wrench is expressed in its base: the lower ring's frame; drawn at the upper ring.
    let wrenches: [Option<WrenchView>; 3] = std::array::from_fn(|k| {
        input.wrench[k].map(|w| WrenchView {
            origin: ring_poses[k + 1].position,
            ..wrench_in(&ring_poses[k], &w)
        })
    });
    let (spine, spine_is) = match &input.vertebrae {
        Some((d, source)) => (
            patient
                .spine
                .centres
                .iter()
                .zip(d)
                .map(|(c, d)| c + d)
                .collect(),
            *source,
        ),
        None => (
            follow(&patient.spine, rings, &ring_poses),
            SpineSource::RingsCurve,
        ),
    };
    SceneFrame {
        t: input.t,
        rings: ring_poses,
        ghost,
        limbs,
        pads,
        wrenches,
        spine,
        spine_is,
    }
}

fn statics(patient: &PatientModel, labels: Vec<String>) -> SceneStatic {
    let rings = &patient.rings;
    SceneStatic {
        scan: Arc::new(patient.scan.clone()),
        rings: std::array::from_fn(|k| {
            let mut m = rings[k].mesh.clone();
            for p in &mut m.positions {
                *p -= rings[k].origin;
            }
            Arc::new(m)
        }),
        sgps: patient.sgps.clone(),
        labels,
    }
}

/// Build the scene of a closed-loop run of SGP2 on the patient: the run's motion of the T7 ring
/// relative to the T11 ring, taken from its rest pose `run_rest` (the run's start), is applied to
/// the patient's SGP2 at its own rest pose; SGP1 and SGP3 stay at rest (T4 is carried by T7).
/// The run's actuator forces and contact wrench belong to SGP2; the other limbs have no force and
/// no pad has a per-pad force (the run's environment is not made of the pads), and the scene says so.
pub fn from_sgp2_run(
    patient: &PatientModel,
    run: &RunResult,
    run_rest: &Pose,
    geometry_note: &str,
) -> Scene {
    let still = Pose::identity();
    let frames = run
        .samples
        .iter()
        .map(|s| {
            build_frame(
                patient,
                &FrameInput {
                    t: s.t,
                    motion: [
                        still,
                        motion_from(run_rest, &Pose::from_xyz_angles(&s.chi)),
                        still,
                    ],
                    ghost: [
                        still,
                        motion_from(run_rest, &Pose::from_xyz_angles(&s.chi_d)),
                        still,
                    ],
                    limb_force: [None, Some(s.tau), None],
                    pad_force: None,
                    wrench: [None, Some(s.fe), None],
                    vertebrae: None,
                },
            )
        })
        .collect();
    let statics = statics(
        patient,
        vec![
            geometry_note.to_string(),
            "SGP2's motion, forces and contact wrench come from the run; SGP1 and SGP3 stay at rest and carry no force in this source".into(),
            "no per-pad forces in this source: the run's environment is not made of the pads".into(),
        ],
    );
    Scene { statics, frames }
}

/// The scene of a machine run on `patient`: every SGP's motion from the machine's rest (its
/// relative pose {B_k} in {A_k}) applied to the patient's SGP k at its rest, all 18 limbs with
/// their applied forces, the 18 pads with their forces, and each ring's wrench on the torso. The
/// same frame builder as the live rig's. With the run's `torso`, the spine is where its state
/// puts the vertebrae (their displacements from the chain's rest, applied to this patient's
/// spine); without one, the driven vertebrae follow their rings and the scene says so.
pub fn scene_of_machine_run(
    patient: &PatientModel,
    machine: &crate::model::machine::Exoskeleton,
    torso: Option<&crate::model::coupled_torso::CoupledTorso>,
    run: &crate::sim::machine_loop::MachineRunResult,
) -> Scene {
    let frames = run
        .samples
        .iter()
        .map(|s| {
            let vertebrae = torso.map(|t| {
                let (now, rest) = (t.vertebrae(&s.torso), t.chain().rest());
                (
                    std::array::from_fn(|i| now[i] - rest[i]),
                    SpineSource::Vertebrae,
                )
            });
            build_frame(
                patient,
                &FrameInput {
                    t: s.t,
                    motion: std::array::from_fn(|k| {
                        motion_from(&machine.rest[k], &Pose::from_xyz_angles(&s.sgp[k].chi))
                    }),
                    ghost: std::array::from_fn(|k| {
                        motion_from(&machine.rest[k], &Pose::from_xyz_angles(&s.sgp[k].chi_d))
                    }),
                    limb_force: std::array::from_fn(|k| Some(s.sgp[k].tau)),
                    pad_force: Some(s.pads),
                    wrench: std::array::from_fn(|k| Some(s.sgp[k].fe)),
                    vertebrae,
                },
            )
        })
        .collect();
    let same = same_rest(patient, machine);
    let mut labels = vec![format!(
        "the machine {}: all three SGPs simulated together on the coupled plant and torso, each with its own controller",
        machine.name
    )];
    if !same {
        labels.push(
            "the machine's SGPs are not this patient's: each SGP's motion from its rest is drawn on the patient's SGP at its rest"
                .into(),
        );
    }
    labels.push("pad forces from the coupled torso (pad i of a ring is its pad i)".into());
    labels.push(match torso {
        Some(_) => "the spine where the coupled torso's state puts the vertebrae (the chain's displacements on this patient's spine)".into(),
        None => "no torso in this run: the spine's driven vertebrae follow their rings (the rings' curve, not the spine's)".into(),
    });
    Scene {
        statics: statics(patient, labels),
        frames,
    }
}

/// Whether `machine`'s SGPs rest where `patient`'s do (the same patient's machine).
fn same_rest(patient: &PatientModel, machine: &crate::model::machine::Exoskeleton) -> bool {
    patient
        .rest
        .iter()
        .zip(&machine.rest)
        .all(|(a, b)| (a.position - b.position).norm() < 1e-6)
}

/// What a live scene tells the viewer about its source: the rig at `rig`, which is `machine`.
pub fn live_statics(
    patient: &PatientModel,
    machine: &crate::model::machine::Exoskeleton,
    rig: &str,
) -> SceneStatic {
    let mut labels = vec![
        format!("live telemetry from the rig at {rig} ({}): all three SGPs move by forward kinematics of their measured strokes", machine.name),
        "actuator forces from the duty cycles; pad forces from the force sensors (pad i of a ring is the rig's channel i of that ring); each ring's wrench from its six pads".into(),
        "a rig measures no vertebrae: the spine drawn is the model's estimate (the chain's static equilibrium with the rings where the measured strokes put them), not a measurement".into(),
    ];
    if !same_rest(patient, machine) {
        labels.push("the rig's SGPs are not this patient's: each SGP's motion from its rest on the rig is drawn on the patient's SGP at its rest".into());
    }
    statics(patient, labels)
}

/// One live frame of the rig (which is `machine`, pressing on `torso`) on `patient`: every
/// SGP's motion from its rest on the rig, every limb's force and every pad's force as measured;
/// the spine the model's estimate from the measured rings ([`SpineSource::Estimate`]), or, with
/// no torso model or no equilibrium there, the rings' curve.
pub fn live_frame(
    patient: &PatientModel,
    machine: &crate::model::machine::Exoskeleton,
    torso: Option<&crate::model::coupled_torso::CoupledTorso>,
    f: &crate::rig::live_state::LiveFrame,
) -> SceneFrame {
    let rest = &machine.rest;
    let vertebrae = torso.and_then(|t| {
        let rings = machine.ring_poses(&f.poses);
        let eq = t.chain_equilibrium(&[rings[1], rings[2], rings[3]])?;
        let (now, rest) = (t.chain().centres(&eq.nodes), t.chain().rest());
        Some((
            std::array::from_fn(|i| now[i] - rest[i]),
            SpineSource::Estimate,
        ))
    });
    build_frame(
        patient,
        &FrameInput {
            t: f.t,
            motion: std::array::from_fn(|k| motion_from(&rest[k], &f.poses[k])),
            ghost: std::array::from_fn(|k| motion_from(&rest[k], &f.desired[k])),
            limb_force: std::array::from_fn(|k| {
                Some(std::array::from_fn(|i| f.actuator_n[6 * k + i]))
            }),
            pad_force: Some(std::array::from_fn(|k| {
                std::array::from_fn(|i| f.pad_n[6 * k + i])
            })),
            wrench: f.wrench.map(Some),
            vertebrae,
        },
    )
}

/// The scene of a live session (recorded frames) on `patient`.
pub fn scene_of_live(
    patient: &PatientModel,
    machine: &crate::model::machine::Exoskeleton,
    torso: Option<&crate::model::coupled_torso::CoupledTorso>,
    frames: &[crate::rig::live_state::LiveFrame],
    rig: &str,
) -> Scene {
    Scene {
        statics: live_statics(patient, machine, rig),
        frames: frames
            .iter()
            .map(|f| live_frame(patient, machine, torso, f))
            .collect(),
    }
}

/// The rings' curve of `frame`: the patient's spine with T11, T7 and T4 carried by the frame's
/// rings (the old measure, shown beside the vertebrae's for comparison).
pub fn rings_curve(patient: &PatientModel, frame: &SceneFrame) -> Vec<Vec3> {
    follow(&patient.spine, &patient.rings, &frame.rings)
}

/// The spine with T11, T7 and T4 carried by their rings (rigidly about each ring's origin).
fn follow(spine: &Spine, rings: &[Ring], poses: &[Pose; 4]) -> Vec<Vec3> {
    let moves: Vec<(&str, Vec3)> = RING_NAMES[1..]
        .iter()
        .enumerate()
        .map(|(k, level)| {
            let i = crate::patient::spine::vertebra_index(level).expect("driven vertebra");
            let ring = &rings[k + 1];
            let local = spine.centres[i] - ring.origin;
            (*level, poses[k + 1].transform_point(&local))
        })
        .collect();
    match spine.corrected(&moves) {
        Ok(s) => s.centres,
        Err(_) => spine.centres.clone(),
    }
}

/// Limb lengths of a frame's SGP k, for checks against the model.
pub fn limb_lengths(frame: &SceneFrame, k: usize) -> [f64; 6] {
    frame.limbs[k].map(|l| (l.platform - l.base).norm())
}

/// The rest poses of the patient's SGPs agree with inverse kinematics at mid-stroke.
pub fn rest_lengths(sgp: &Sgp, rest: &Pose) -> [f64; 6] {
    inverse_kinematics(sgp, rest).length
}
