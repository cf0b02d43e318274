//! Correction plans (docs/plans.md): from the patient's curve to a checked treatment. A plan is
//! the patient (landmarks and the machine `scolio rings` made for them), the target (a Cobb
//! angle of the major curve, or explicit moves of T11, T7 and T4 in anatomical terms), the
//! sessions (each a fraction of the correction, ramped in, held and released) and the limits.
//! The planner (`planner`) finds the moves that reach a target Cobb angle with the least torso
//! load; the check (`check`) runs every session through the machine, its inverse dynamics and its
//! closed loop, against every limit. No I/O here but in `file` (the plan file) and `report`.

pub mod adapt;
pub mod check;
pub mod delivery;
pub mod file;
pub mod planner;
pub mod report;
pub mod revise;

use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::{Exoskeleton, MachineTrajectory};
pub use crate::model::machine_integrator::MassMatrixUpdate;
use crate::model::pose::{Pose, Vec3};
use crate::model::trajectory::{Segment, SegmentKind, Trajectory};
use crate::patient::spine::Spine;
use crate::sim::machine_runs::{LevelMove, targets_of_level_moves};
use crate::sim::request::ControllerKind;
use crate::sim::settings::RunSettings;

/// The vertebrae the rings drive, in the order of the moving rings and of a plan's moves.
pub use crate::model::machine::DRIVEN_RING_NAMES;

/// A driven vertebra's move in anatomical terms, in the patient frame {P} (x anterior, y to the
/// patient's left, z cranial): coronal = lateral translation (+ to the left), sagittal =
/// antero-posterior (+ anterior), axial (+ cranial), all mm; derotation about the vertical axis
/// through the vertebra's centre (deg, + counter-clockwise seen from above).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct VertebraMove {
    pub coronal_mm: f64,
    pub sagittal_mm: f64,
    pub axial_mm: f64,
    pub derotation_deg: f64,
}

impl VertebraMove {
    /// `fraction` of this move as the machine's level move (m, rad).
    pub fn level_move(&self, fraction: f64) -> LevelMove {
        LevelMove {
            shift: Vec3::new(self.sagittal_mm, self.coronal_mm, self.axial_mm) * (1e-3 * fraction),
            turn_rad: (self.derotation_deg * fraction).to_radians(),
        }
    }

    pub fn is_finite(&self) -> bool {
        [
            self.coronal_mm,
            self.sagittal_mm,
            self.axial_mm,
            self.derotation_deg,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// What the plan is to reach.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    /// The Cobb angle of the major curve (deg): the planner finds the moves.
    Cobb(f64),
    /// The moves of T11, T7 and T4 (in [`DRIVEN_RING_NAMES`]'s order; a vertebra not named stays).
    Moves([VertebraMove; 3]),
}

/// One treatment session: `fraction` of the correction, reached by a quintic in `ramp_s`, held
/// for `hold_s`, and released back to rest by a quintic in `release_s`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Session {
    pub fraction: f64,
    pub ramp_s: f64,
    pub hold_s: f64,
    pub release_s: f64,
}

impl Session {
    pub fn duration(&self) -> f64 {
        self.ramp_s + self.hold_s + self.release_s
    }
}

/// `n` sessions, the correction rising linearly from `from` to `to`, each with these times.
pub fn rising_sessions(
    n: usize,
    from: f64,
    to: f64,
    ramp_s: f64,
    hold_s: f64,
    release_s: f64,
) -> Vec<Session> {
    (0..n)
        .map(|i| Session {
            fraction: if n > 1 {
                from + (to - from) * i as f64 / (n - 1) as f64
            } else {
                to
            },
            ramp_s,
            hold_s,
            release_s,
        })
        .collect()
}

/// The limits a plan is checked against. The exoskeleton's are the defaults; a plan may only
/// make them stricter (`file` refuses a looser one).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Limits {
    /// Each pad's force, |f| (N).
    pub contact_n: f64,
    /// Each actuator's force, |tau| (N).
    pub actuator_n: f64,
    /// Each limb's stroke used: twice its travel from mid-stroke (mm; 50 reaches either end).
    pub stroke_mm: f64,
    /// Each SGP's Jacobian 1-norm condition number.
    pub condition: f64,
    /// Each pad's pressure on the skin at a session's hold, its force over its contact area
    /// (kPa).
    pub pressure_kpa: f64,
    /// The thoracic kyphosis T4-T12 at a session's hold, its change from the patient's,
    /// |after - before| (deg).
    pub kyphosis_change_deg: f64,
    /// C7's coronal offset from the line through S1 at a session's hold, |offset| (mm).
    pub c7_offset_mm: f64,
}

/// A limit's field in [`Limits`].
pub type LimitField = fn(&mut Limits) -> &mut f64;

impl Limits {
    /// Every limit by its key in a plan's `[limits]` table, in the table's order, with what it
    /// bounds: a limit added to `Limits` is read from plan files and written to them once it is
    /// named here.
    pub const KEYS: [(&'static str, LimitField, &'static str); 7] = [
        (
            "contact_n",
            |l| &mut l.contact_n,
            "|force| of each of the 18 pads (N)",
        ),
        (
            "actuator_n",
            |l| &mut l.actuator_n,
            "|force| of each of the 18 actuators (N)",
        ),
        (
            "stroke_mm",
            |l| &mut l.stroke_mm,
            "each limb's stroke used (mm)",
        ),
        (
            "condition",
            |l| &mut l.condition,
            "each SGP's Jacobian condition number",
        ),
        (
            "pressure_kpa",
            |l| &mut l.pressure_kpa,
            "each pad's pressure at a hold (kPa)",
        ),
        (
            "kyphosis_change_deg",
            |l| &mut l.kyphosis_change_deg,
            "the change of the kyphosis T4-T12 at a hold (deg)",
        ),
        (
            "c7_offset_mm",
            |l| &mut l.c7_offset_mm,
            "C7's offset from S1's line at a hold (mm)",
        ),
    ];
}

/// The pads' pressure limit by default (kPa): the highest interface pressure measured inside
/// a TLSO in wear (14 to 124 kPa; docs/plans.md "Limits" gives the sources).
pub const PAD_PRESSURE_LIMIT_KPA: f64 = 124.0;
/// The largest change of the thoracic kyphosis T4-T12 at a hold by default (deg): a brace that
/// corrects the coronal curve tends to flatten the sagittal one (hypokyphosis); 10 deg is this
/// project's choice, about the spread of the kyphosis changes that trunk models report in
/// braces (docs/plans.md "Limits").
pub const KYPHOSIS_CHANGE_LIMIT_DEG: f64 = 10.0;
/// The largest coronal offset of C7 from the line through S1 at a hold by default (mm): 20 mm,
/// the common radiographic definition of coronal imbalance (decompensation).
pub const C7_OFFSET_LIMIT_MM: f64 = 20.0;

impl Default for Limits {
    fn default() -> Self {
        Self {
            contact_n: crate::sim::closed_loop::CONTACT_FORCE_LIMIT_N,
            actuator_n: 90.0,
            stroke_mm: 50.0,
            condition: crate::model::kinematics::DEFAULT_MAX_CONDITION,
            pressure_kpa: PAD_PRESSURE_LIMIT_KPA,
            kyphosis_change_deg: KYPHOSIS_CHANGE_LIMIT_DEG,
            c7_offset_mm: C7_OFFSET_LIMIT_MM,
        }
    }
}

/// How the closed loop of the check is run: the controllers (the decentralised design, or the
/// coupled computed torque) and the seed of their perturbed models and the noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanControl {
    /// The controller and its design (one per SGP, or with the coupled computed torque), the
    /// seed; the check reports a pad over the limit rather than stopping (it wants every peak).
    pub run: RunSettings,
    /// Where the closed loop's plant makes its mass matrix in an RK4 step: once per step by
    /// default (docs/plans.md, "The check"; its peaks agree with every stage's within 1e-5 of
    /// each limit, tests/plan.rs).
    pub mass_update: MassMatrixUpdate,
    /// IC's yield compensation: each SGP's IC takes the torso's wrench at the planned ring poses
    /// as its planned wrench, so that it holds the planned pose rather than yielding F_e / Kd
    /// (docs/model.md, "Delivering the planned pose"). Off by default (on the shipped patient
    /// IC's error is its perturbed model's, not the yield); MRAIC's adaptation does not use it.
    pub yield_compensation: bool,
}

impl Default for PlanControl {
    fn default() -> Self {
        let mut run = RunSettings::new(ControllerKind::MRAIC);
        run.stop_at_contact_limit = false;
        Self {
            run,
            mass_update: MassMatrixUpdate::OncePerStep,
            yield_compensation: false,
        }
    }
}

/// The names a plan file gives [`MassMatrixUpdate`] (`control.mass_matrix`).
pub const MASS_MATRIX_UPDATES: [(&str, MassMatrixUpdate); 2] = [
    ("once-per-step", MassMatrixUpdate::OncePerStep),
    ("every-stage", MassMatrixUpdate::EveryStage),
];

impl PlanControl {
    /// The mass-matrix update as a plan file names it ([`MASS_MATRIX_UPDATES`]; the round trip
    /// in plan::file's tests holds the two together).
    pub fn mass_matrix_name(&self) -> &'static str {
        match self.mass_update {
            MassMatrixUpdate::OncePerStep => "once-per-step",
            MassMatrixUpdate::EveryStage => "every-stage",
        }
    }

    /// The controller's name as the CLI spells it.
    pub fn name(&self) -> String {
        let base = self.run.controller.name();
        if self.run.design == crate::sim::machine_runs::MachineDesign::PerSgpCoupled {
            format!("{base}-coupled")
        } else {
            base.to_string()
        }
    }
}

/// A plan's torso as learnt over the patient's course: the machine's torso with each of
/// [`adapt::SCALE_NAMES`] scaled (`adapt::scaled`), as a torso revision of the clinic's store has
/// it (`scolio clinic course update` writes it into the plans it revises; docs/plans.md
/// "`[torso]`").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TorsoScales {
    /// The patient's torso revision the scales are, where they are one.
    pub revision: Option<i64>,
    /// Each scale (1: the machine's torso), in [`adapt::SCALE_NAMES`]' order.
    pub scales: [f64; adapt::SCALES],
}

impl TorsoScales {
    /// The range a scale may take: beyond a factor of ten either way no torso is that far from
    /// its scan's.
    pub const RANGE: (f64, f64) = (0.1, 10.0);

    /// `base` scaled.
    pub fn apply(&self, base: &CoupledTorso) -> CoupledTorso {
        adapt::scaled(base, &self.scales.map(f64::ln))
    }
}

/// A plan with its patient loaded: what the planner and the check work on.
#[derive(Clone, Debug)]
pub struct Plan {
    pub name: String,
    pub spine: Spine,
    pub machine: Exoskeleton,
    pub torso: CoupledTorso,
    pub target: Target,
    pub sessions: Vec<Session>,
    pub limits: Limits,
    pub control: PlanControl,
}

/// The Cobb angle of the major curve (deg; 0 for a straight spine).
pub fn major_cobb(spine: &Spine) -> f64 {
    spine
        .curves(0.0)
        .iter()
        .map(|c| c.cobb_deg)
        .fold(0.0, f64::max)
}

/// The spine with `fraction` of `moves` applied to T11, T7 and T4 (the other vertebrae follow as
/// `Spine::corrected` interpolates them).
pub fn corrected_spine(
    spine: &Spine,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> Result<Spine, String> {
    let moved: Vec<(&str, Vec3)> = DRIVEN_RING_NAMES
        .iter()
        .zip(moves)
        .map(|(v, m)| {
            let i = crate::patient::spine::vertebra_index(v).expect("driven vertebrae exist");
            (*v, spine.centres[i] + m.level_move(fraction).shift)
        })
        .collect();
    spine.corrected(&moved).map_err(|e| e.to_string())
}

/// The spine where the torso puts it with the rings held at `fraction` of `moves`: the vertebral
/// chain's static equilibrium under the pads (each pushing, never pulling), every vertebra
/// C7..S1, its curve and balance, the pads' forces and pressures. This is the patient's
/// correction; the rings' own curve (`rings_cobb_deg`, [`corrected_spine`]) is not.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SpineAtHold {
    /// Every vertebra's centre C7..S1 (m, in the patient frame).
    pub vertebrae: Vec<[f64; 3]>,
    /// The major coronal curve's Cobb angle of the vertebrae (deg).
    pub cobb_deg: f64,
    /// The rings' curve, the driven vertebrae taken where their rings are (deg): the old measure,
    /// for comparison only.
    pub rings_cobb_deg: f64,
    /// The thoracic kyphosis T4-T12 (deg).
    pub kyphosis_t4_t12_deg: f64,
    /// C7's coronal offset from the line through S1 (mm, + to the left).
    pub c7_offset_mm: f64,
    /// The correction of the major curve, 100 (before - after) / before (%).
    pub correction_percent: f64,
    /// Each pad's force (N, compression positive; its strap preload included), six per ring
    /// (T11, T7, T4).
    pub pad_force_n: Vec<f64>,
    /// Each pad's pressure on the skin, its force over its contact area (kPa).
    pub pad_pressure_kpa: Vec<f64>,
    pub total_pad_force_n: f64,
}

/// The vertebrae and the rings' poses in {H} with the rings held at `fraction` of `moves`, the
/// chain at its static equilibrium.
pub fn vertebrae_at(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> Result<
    (
        Spine,
        crate::model::coupled_torso::ChainEquilibrium,
        [Pose; 3],
    ),
    String,
> {
    let targets = sgp_targets(ex, torso, moves, fraction);
    let rings = ex.ring_poses(&targets);
    let held = [rings[1], rings[2], rings[3]];
    let (spine, eq) = vertebrae_held(torso, &held)?;
    Ok((spine, eq, held))
}

/// The vertebrae where the torso puts them with its rings (T11, T7, T4) held at `held` (in
/// {H}): the chain's static equilibrium. On the rig, with the rings measured, this is the
/// model's estimate of the vertebrae (a rig measures none).
pub fn vertebrae_held(
    torso: &CoupledTorso,
    held: &[Pose; 3],
) -> Result<(Spine, crate::model::coupled_torso::ChainEquilibrium), String> {
    let eq = torso
        .chain_equilibrium(held)
        .ok_or("the torso has no static equilibrium with the rings there")?;
    let centres = torso.chain().centres(&eq.nodes).to_vec();
    let spine = Spine::new(centres).map_err(|e| e.to_string())?;
    Ok((spine, eq))
}

/// The major Cobb angle of the vertebrae with the rings at `fraction` of `moves` (deg).
pub fn vertebrae_cobb(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> Result<f64, String> {
    vertebrae_at(ex, torso, moves, fraction).map(|(s, _, _)| major_cobb(&s))
}

/// The driven vertebrae's moves (coronal, sagittal, axial mm; derotation deg) where the torso
/// puts them with the rings at `ring_moves`.
pub fn vertebrae_moves(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    ring_moves: &[VertebraMove; 3],
) -> Result<[VertebraMove; 3], String> {
    let (_, eq, _) = vertebrae_at(ex, torso, ring_moves, 1.0)?;
    let driven = torso.chain().driven();
    Ok(std::array::from_fn(|k| {
        let u = eq.nodes[driven[k]];
        VertebraMove {
            coronal_mm: u[1] * 1e3,
            sagittal_mm: u[0] * 1e3,
            axial_mm: u[2] * 1e3,
            derotation_deg: u[5].to_degrees(),
        }
    }))
}

/// The rings' moves that put the driven vertebrae at `targets`' coronal moves (the Cobb
/// angle's plane; the torso at equilibrium), by Newton's method on the three rings' coronal
/// moves with the Jacobian by differences (the map is piecewise affine: affine while no pad
/// leaves or touches the skin). A sagittal move or a derotation is the ring's, as given (the
/// vertebrae then go where the chain puts them, reported beside). An axial move is refused:
/// the pads push in the rings' plane, so no ring move carries a vertebra along the spine.
pub fn rings_for_vertebrae(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    targets: &[VertebraMove; 3],
) -> Result<[VertebraMove; 3], String> {
    use nalgebra::{Matrix3, Vector3};
    if let Some(k) = (0..3).find(|k| targets[*k].axial_mm != 0.0) {
        return Err(format!(
            "{}'s axial move: the pads push in the ring's plane, so no ring move carries a vertebra along the spine",
            DRIVEN_RING_NAMES[k]
        ));
    }
    let with = |c: &Vector3<f64>| -> [VertebraMove; 3] {
        std::array::from_fn(|k| VertebraMove {
            coronal_mm: c[k],
            ..targets[k]
        })
    };
    let goal = Vector3::from_fn(|k, _| targets[k].coronal_mm);
    let reached = |c: &Vector3<f64>| {
        vertebrae_moves(ex, torso, &with(c)).map(|v| Vector3::from_fn(|k, _| v[k].coronal_mm))
    };
    let mut x = goal;
    for _ in 0..RING_NEWTON_ITERATIONS {
        let r = reached(&x)? - goal;
        if r.amax() < 1e-6 {
            return Ok(with(&x));
        }
        let mut j = Matrix3::zeros();
        let h = 1e-3;
        for c in 0..3 {
            let mut xp = x;
            xp[c] += h;
            j.set_column(c, &((reached(&xp)? - goal - r) / h));
        }
        let step = j
            .lu()
            .solve(&(-r))
            .ok_or("the vertebrae do not follow the rings (a singular Jacobian)")?;
        x += step;
    }
    Err(format!(
        "no ring moves put the vertebrae's coronal moves at {:.2} / {:.2} / {:.2} mm (Newton's method did not converge in {RING_NEWTON_ITERATIONS} steps)",
        goal[0], goal[1], goal[2]
    ))
}

/// Newton's steps [`rings_for_vertebrae`] allows (it takes 2 to 4 where no pad changes contact).
const RING_NEWTON_ITERATIONS: usize = 40;

/// [`SpineAtHold`] of a plan's patient with the rings at `fraction` of `moves`.
pub fn spine_at_hold(
    plan: &Plan,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> Result<SpineAtHold, String> {
    let (spine, eq, _) = vertebrae_at(&plan.machine, &plan.torso, moves, fraction)?;
    let before = major_cobb(&plan.spine);
    let cobb = major_cobb(&spine);
    let rings_cobb = major_cobb(&corrected_spine(&plan.spine, moves, fraction)?);
    let preload = plan.torso.strap_preload_n;
    let mut force = Vec::with_capacity(18);
    let mut pressure = Vec::with_capacity(18);
    for (k, level) in plan.torso.levels.iter().enumerate() {
        for (j, area) in level.pad_area_m2.iter().enumerate().take(6) {
            let f = (eq.pads[k][j] + preload).max(0.0);
            force.push(f);
            pressure.push(f / area * 1e-3);
        }
    }
    Ok(SpineAtHold {
        vertebrae: spine.centres.iter().map(|c| [c.x, c.y, c.z]).collect(),
        cobb_deg: cobb,
        rings_cobb_deg: rings_cobb,
        kyphosis_t4_t12_deg: spine.sagittal_angle_deg("T4", "T12").unwrap_or(f64::NAN),
        c7_offset_mm: spine.c7_offset() * 1e3,
        correction_percent: if before > 0.0 {
            100.0 * (before - cobb) / before
        } else {
            0.0
        },
        total_pad_force_n: force.iter().sum(),
        pad_force_n: force,
        pad_pressure_kpa: pressure,
    })
}

/// The three SGPs' target poses ({B_k} in {A_k}) for `fraction` of `moves`.
pub fn sgp_targets(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    moves: &[VertebraMove; 3],
    fraction: f64,
) -> [Pose; 3] {
    let level = std::array::from_fn(|k| moves[k].level_move(fraction));
    targets_of_level_moves(ex, torso, &level)
}

/// A session's machine trajectory: every SGP from rest to its target by a quintic in the ramp,
/// held, and back to rest by a quintic in the release.
pub fn session_trajectory(
    ex: &Exoskeleton,
    targets: &[Pose; 3],
    session: &Session,
) -> Result<MachineTrajectory, String> {
    let mut sgp: [Option<Trajectory>; 3] = Default::default();
    for k in 0..3 {
        let rest = ex.rest[k].to_xyz_angles();
        let seg = |kind, duration| Segment { kind, duration };
        sgp[k] = Some(
            Trajectory::new(
                rest,
                vec![
                    seg(
                        SegmentKind::Quintic {
                            to: targets[k].to_xyz_angles(),
                        },
                        session.ramp_s,
                    ),
                    seg(SegmentKind::Hold, session.hold_s),
                    seg(SegmentKind::Quintic { to: rest }, session.release_s),
                ],
            )
            .map_err(|e| format!("SGP{}: {e}", k + 1))?,
        );
    }
    Ok(MachineTrajectory { sgp })
}
