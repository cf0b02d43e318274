//! The check of a plan: every session through the machine, against every limit.
//!
//! For each session: the machine's inverse dynamics with the coupled torso along the session's
//! trajectory (the forces the plan needs: 18 strokes, 18 actuator forces, 18 pad forces, each
//! SGP's Jacobian condition), and the closed loop with the plan's controllers on the coupled
//! plant (what the exoskeleton would do: the applied forces after the 90 N clamp, the pads, the
//! strokes, the tracking). The verdict is feasible when no limit is passed in any session; else
//! the first limit passed, where and when. The largest fraction of the requested correction
//! within all limits is found by bisection on the inverse dynamics of a session with the last
//! session's times.

use super::{Limits, Plan, Session, VertebraMove, major_cobb, session_trajectory};
use crate::model::coupled_torso::CoupledTorso;
use crate::model::kinematics::{condition_number, jacobian};
use crate::model::machine::{
    DRIVEN_RING_NAMES, Exoskeleton, MachineAccel, MachineState, MachineTrajectory, MotionPass,
    motion_pass,
};
use crate::model::machine_integrator::{ring_motion, torso_to_next};
use crate::model::pose::{Pose, Vec3};
use crate::sim::limits::LimitWatch;
use crate::sim::machine_runs::{MachineRun, MachineRunRequest, prepare_machine_on};

/// The sample period of the check's inverse dynamics (s): the session's quintics are smooth.
pub const ANALYSIS_DT: f64 = 2e-3;
/// The longest RK4 sub-step of the torso's levels in the check's inverse dynamics (s): one step
/// per sample. It is shortened where the torso's fastest mode needs it ([`torso_substep`]); on
/// the shipped patient (fastest eigenvalue about -1290 1/s, a damped mode: h lambda = -2.6,
/// inside RK4's -2.79) it stands, and the peaks agree with the simulations' 0.25 ms sub-steps
/// to 0.01 % (`tests/plan.rs`) at an eighth of their cost.
pub const TORSO_SUBSTEP: f64 = 2e-3;

/// The torso's RK4 sub-step for the check: [`TORSO_SUBSTEP`] where it keeps every mode of the
/// levels' motion, linearised at the rings' rest (x' = A x, x = (u, u_dot), A by central
/// differences of the levels' accelerations), inside RK4's region of absolute stability
/// (|R(h lambda)| <= 1 for each eigenvalue lambda, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24);
/// else 0.8 of the longest step that does (found by bisection).
pub fn torso_substep(torso: &crate::model::coupled_torso::CoupledTorso) -> f64 {
    use crate::model::coupled_torso::TorsoState;
    use crate::model::machine::RingMotion;
    use nalgebra::SMatrix;
    let rings = torso.ring_rest;
    let base = torso.equilibrium(&rings).unwrap_or_default();
    let motion = rings.map(|pose| RingMotion {
        pose,
        twist: Default::default(),
        accel: Default::default(),
    });
    let accel = |s: &TorsoState| torso.forces(&motion, s).u_dd;
    let mut a = SMatrix::<f64, 36, 36>::zeros();
    let eps = 1e-7;
    for j in 0..36 {
        let (mut plus, mut minus) = (base, base);
        let (l, i) = ((j % 18) / 6, j % 6);
        if j < 18 {
            plus.u[l][i] += eps;
            minus.u[l][i] -= eps;
            // Row j of A: u_j' = u_dot_j.
            a[(j, j + 18)] = 1.0;
        } else {
            plus.u_dot[l][i] += eps;
            minus.u_dot[l][i] -= eps;
        }
        let (p, m) = (accel(&plus), accel(&minus));
        for r in 0..18 {
            a[(18 + r, j)] = (p[r / 6][r % 6] - m[r / 6][r % 6]) / (2.0 * eps);
        }
    }
    let lambda = a.complex_eigenvalues();
    if lambda
        .iter()
        .any(|l| !(l.re.is_finite() && l.im.is_finite()))
    {
        return TORSO_SUBSTEP;
    }
    let stable = |h: f64| {
        lambda.iter().all(|l| {
            let z = l * h;
            (1.0 + z + z * z / 2.0 + z * z * z / 6.0 + z * z * z * z / 24.0).norm() <= 1.0
        })
    };
    if stable(TORSO_SUBSTEP) {
        return TORSO_SUBSTEP;
    }
    let (mut lo, mut hi) = (0.0, TORSO_SUBSTEP);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.8 * lo
}

/// The names of the limits, in the order of the [`LimitWatch`] lists (each limit over one
/// session: the largest value, where and when, and the margin left).
pub const LIMIT_NAMES: [&str; 4] = ["stroke", "actuator force", "pad force", "condition"];

fn limit_peaks(limits: &Limits) -> [LimitWatch; 4] {
    [
        LimitWatch::new(LIMIT_NAMES[0], "mm", limits.stroke_mm),
        LimitWatch::new(LIMIT_NAMES[1], "N", limits.actuator_n),
        LimitWatch::new(LIMIT_NAMES[2], "N", limits.contact_n),
        LimitWatch::new(LIMIT_NAMES[3], "", limits.condition),
    ]
}

/// Observe the strokes (twice the travel from mid-stroke, mm) of the three SGPs at their limbs'
/// lengths (m).
fn observe_lengths(plan: &Plan, peak: &mut LimitWatch, lengths: &[[f64; 6]; 3], t: f64) {
    for (k, (sgp, l)) in plan.machine.sgps.iter().zip(lengths).enumerate() {
        for (i, l) in l.iter().enumerate() {
            let used = sgp.actuator.stroke_used(i, *l) * 1e3;
            peak.observe(used, || format!("SGP{} limb {}", k + 1, i + 1), t);
        }
    }
}

fn observe_pads(peak: &mut LimitWatch, pads: &[[f64; 6]; 3], t: f64) {
    for (k, ring) in pads.iter().enumerate() {
        for (j, f) in ring.iter().enumerate() {
            peak.observe(
                f.abs(),
                || format!("{} pad {}", DRIVEN_RING_NAMES[k], j + 1),
                t,
            );
        }
    }
}

fn observe_forces(peak: &mut LimitWatch, tau: &[[f64; 6]; 3], t: f64) {
    for (k, sgp) in tau.iter().enumerate() {
        for (i, f) in sgp.iter().enumerate() {
            peak.observe(f.abs(), || format!("SGP{} actuator {}", k + 1, i + 1), t);
        }
    }
}

/// The forces a session's motion needs, by the machine's inverse dynamics with the coupled
/// torso: the four limits' peaks. An analysis that cannot go on (a singular pose) is an error.
pub fn inverse_dynamics_peaks(
    plan: &Plan,
    trajectory: &MachineTrajectory,
) -> Result<[LimitWatch; 4], String> {
    inverse_dynamics_peaks_within(plan, trajectory, torso_substep(&plan.torso))
}

/// [`inverse_dynamics_peaks`] with the torso's levels advanced in RK4 sub-steps of at most
/// `torso_substep` (s).
pub fn inverse_dynamics_peaks_within(
    plan: &Plan,
    trajectory: &MachineTrajectory,
    torso_substep: f64,
) -> Result<[LimitWatch; 4], String> {
    let ex = &plan.machine;
    let torso = &plan.torso;
    let mut peaks = limit_peaks(&plan.limits);
    let n = (trajectory.duration() / ANALYSIS_DT).round() as usize + 1;
    let mut levels = Default::default();
    // Each sample's rings and levels' forces serve three things: the torso's wrench in the
    // inverse dynamics, the pad forces observed, and the first stage of the levels' RK4 step;
    // the next sample's rings end that step. The motion's part of the inverse dynamics and the
    // Jacobians' condition are made again only where the motion changed: through a hold (about
    // half of a session) only the torso's wrench does.
    let mut p = trajectory.sample(ex, 0.0);
    let mut rings = torso.at_pads(&ring_motion(ex, &p.state));
    type Kept = ((MachineState, MachineAccel), MotionPass, [f64; 3]);
    let mut kept: Option<Kept> = None;
    for k in 0..n {
        let t = k as f64 * ANALYSIS_DT;
        let at = |e| format!("inverse dynamics at t = {t:.3} s: {e}");
        let motion = (p.state, p.accel);
        let condition_of = |pass: &MotionPass| {
            std::array::from_fn(|j| condition_number(&jacobian(&pass.limbs()[j])))
        };
        let (_, pass, cond) = match &mut kept {
            Some(x) if x.0 == motion => x,
            // Made again in place: the pass is a few kB, and a ramp makes one per sample.
            Some(x) => {
                x.1.remake(ex, &p.state, &p.accel).map_err(at)?;
                x.0 = motion;
                x.2 = condition_of(&x.1);
                x
            }
            slot => {
                let pass = motion_pass(ex, &p.state, &p.accel).map_err(at)?;
                let cond = condition_of(&pass);
                slot.insert((motion, pass, cond))
            }
        };
        let f = torso.forces_at(&rings, &levels);
        let (tau, _) = pass.forces(ex, &f.on_torso).map_err(at)?;
        let [stroke, force, pad, condition] = &mut peaks;
        observe_lengths(plan, stroke, &pass.limbs().each_ref().map(|l| l.length), t);
        observe_forces(force, &tau, t);
        observe_pads(pad, &f.pads, t);
        for (j, c) in cond.iter().enumerate() {
            condition.observe(*c, || format!("SGP{}", j + 1), t);
        }
        if k + 1 == n {
            break;
        }
        (p, rings, levels) = torso_to_next(
            ex,
            torso,
            trajectory,
            (&p, &rings),
            &levels,
            &f.u_dd,
            (k, ANALYSIS_DT, torso_substep),
        );
    }
    Ok(peaks)
}

/// What the closed loop of one session did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClosedLoopCheck {
    /// Stroke, applied actuator force (after the clamp), pad force.
    pub limits: [LimitWatch; 3],
    /// Ticks any actuator's command was clamped to its limit.
    pub saturated_ticks: u64,
    /// RMS tracking error over the session, per SGP (mm, position).
    pub rms_error_mm: [f64; 3],
    /// Why the run stopped early, if it did.
    pub stopped: Option<String>,
    /// Where the closed loop has the rings and the vertebrae at the end of the hold; None where
    /// the run stopped before it.
    pub at_hold: Option<ClosedLoopHold>,
}

/// The closed loop at the end of a session's hold (the last tick at or before ramp_s + hold_s):
/// what the exoskeleton achieves against what the plan put there.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClosedLoopHold {
    pub t_s: f64,
    /// Each moving ring's (T11, T7, T4) distance from its planned position, in {H} (mm).
    pub ring_error_mm: [f64; 3],
    /// The same, achieved less planned, along {H}'s x (anterior), y (left), z (cranial) (mm).
    pub ring_error_xyz_mm: [[f64; 3]; 3],
    /// The driven vertebrae's (T11, T7, T4) coronal moves from rest where the torso's state
    /// puts them (mm, + to the left).
    pub vertebrae_coronal_mm: [f64; 3],
    /// The vertebrae's major Cobb angle from the torso's state (deg): the closed loop's
    /// counterpart of `spine_at_hold.cobb_deg`.
    pub cobb_deg: f64,
}

/// The machine run request of a plan's closed loop: its controllers and seed (and, for `vic`,
/// the rings' probe); a pad over the contact limit is reported, not a stop (the check wants
/// every peak).
pub fn session_request(plan: &Plan) -> MachineRunRequest {
    let mut req = MachineRunRequest::new(MachineRun::M, plan.control.run.controller);
    req.settings = plan.control.run;
    req.mass_update = plan.control.mass_update;
    req.settings.stop_at_contact_limit = false;
    req.yield_compensation = plan.control.yield_compensation;
    // The rings' variable impedance follows the torso it identifies, on the rings' probe (part
    // of the session then, as on the rig).
    if plan.control.run.controller == crate::sim::request::ControllerKind::VIC {
        req.probe = Some(crate::sim::machine_loop::machine_default_probe());
    }
    req
}

/// The session's closed loop with the plan's controllers on the coupled plant and torso.
pub fn closed_loop(
    plan: &Plan,
    trajectory: &MachineTrajectory,
    session: &Session,
    index: usize,
) -> ClosedLoopCheck {
    let req = session_request(plan);
    let [stroke, force, pad, _] = limit_peaks(&plan.limits);
    let mut out = ClosedLoopCheck {
        limits: [stroke, force, pad],
        saturated_ticks: 0,
        rms_error_mm: [0.0; 3],
        stopped: None,
        at_hold: None,
    };
    let name = format!("{}: session {}", plan.name, index + 1);
    let (scenario, mut controllers) = match prepare_machine_on(
        &plan.machine,
        Some(&plan.torso),
        &req,
        name,
        trajectory.clone(),
    ) {
        Ok(x) => x,
        Err(e) => {
            out.stopped = Some(e);
            return out;
        }
    };
    // Each tick observed as it is made, none kept.
    let (mut sq, mut ticks) = ([0.0; 3], 0usize);
    let hold_end = session.ramp_s + session.hold_s;
    let mut at_hold: Option<crate::sim::machine_loop::MachineRunSample> = None;
    let mut observe = |s: &crate::sim::machine_loop::MachineRunSample| {
        // The hold's last tick (a run that stops earlier does not reach the hold's end: below).
        if s.t <= hold_end + 1e-9 && s.t >= hold_end - HOLD_END_S {
            at_hold = Some(*s);
        }
        let [stroke, force, pad] = &mut out.limits;
        observe_lengths(plan, stroke, &s.lengths, s.t);
        observe_forces(force, &s.sgp.map(|x| x.tau), s.t);
        observe_pads(pad, &s.pads, s.t);
        for (q, x) in sq.iter_mut().zip(&s.sgp) {
            *q += x.e.fixed_rows::<3>(0).norm_squared();
        }
        ticks += 1;
    };
    let r = crate::sim::machine_loop::simulate_machine_to(
        &scenario,
        &mut controllers,
        crate::sim::machine_loop::Samples::Observe(&mut observe),
    );
    let n = ticks.max(1) as f64;
    out.rms_error_mm = sq.map(|x| (x / n).sqrt() * 1e3);
    let reached = r.error.is_none() || at_hold.is_some();
    out.at_hold = at_hold
        .filter(|_| reached)
        .and_then(|s| closed_loop_hold(plan, &s));
    out.saturated_ticks = r.saturations.iter().flatten().sum();
    out.stopped = r.error.map(|(k, e)| match k {
        Some(k) => format!("SGP{}: {e}", k + 1),
        None => e.to_string(),
    });
    out
}

/// How close to the hold's end a closed loop's sample must be to be its hold (s): a tick.
const HOLD_END_S: f64 = 1e-3;

/// [`ClosedLoopHold`] of one sample of a session's closed loop.
fn closed_loop_hold(
    plan: &Plan,
    s: &crate::sim::machine_loop::MachineRunSample,
) -> Option<ClosedLoopHold> {
    let ex = &plan.machine;
    let at = ex.ring_poses(&std::array::from_fn(|k| {
        Pose::from_xyz_angles(&s.sgp[k].chi)
    }));
    let planned = ex.ring_poses(&std::array::from_fn(|k| {
        Pose::from_xyz_angles(&s.sgp[k].chi_d)
    }));
    let spine = crate::patient::spine::Spine::new(plan.torso.vertebrae(&s.torso).to_vec()).ok()?;
    let error: [Vec3; 3] =
        std::array::from_fn(|k| (at[k + 1].position - planned[k + 1].position) * 1e3);
    Some(ClosedLoopHold {
        t_s: s.t,
        ring_error_mm: error.map(|d| d.norm()),
        ring_error_xyz_mm: error.map(|d| [d.x, d.y, d.z]),
        // The torso's levels are the driven vertebrae's displacements.
        vertebrae_coronal_mm: s.torso.u.map(|u| u[1] * 1e3),
        cobb_deg: major_cobb(&spine),
    })
}

/// One session's check.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionCheck {
    /// 1-based.
    pub session: usize,
    #[serde(flatten)]
    pub times: Session,
    /// The vertebrae's major Cobb angle at the session's hold (deg): `spine_at_hold.cobb_deg`.
    pub cobb_deg: f64,
    /// The spine where the torso puts it at the session's hold, the rings at their targets.
    pub spine_at_hold: super::SpineAtHold,
    /// The limits on the spine and the skin at the hold (statics, at `spine_at_hold`): each
    /// pad's pressure, the kyphosis' change, C7's offset. `t_s` is the hold's start.
    pub hold_limits: Vec<LimitWatch>,
    /// Each pad's pressure-time over the hold: its pressure there times `hold_s` (kPa s, six per
    /// ring T11, T7, T4). The ramp and the release add at most (ramp_s + release_s) times the
    /// pressure, the pads loading no faster than the rings move.
    pub pressure_time_kpa_s: Vec<f64>,
    /// Stroke, actuator force, pad force, condition: what the motion needs.
    pub inverse_dynamics: Vec<LimitWatch>,
    /// An inverse dynamics that could not be completed, and why.
    pub inverse_dynamics_error: Option<String>,
    /// What the closed loop did; None in a preview ([`Depth::Preview`]), which does not run it.
    pub closed_loop: Option<ClosedLoopCheck>,
}

/// How much of a plan a check runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Depth {
    /// Everything: the planner, every session's inverse dynamics and closed loop, the feasible
    /// fraction. What `scolio plan check` writes.
    Full,
    /// All but the closed loops: the verdict and margins of what the plan needs of the machine
    /// (the inverse dynamics), in a fraction of the time, for the studio to show while an edit's
    /// full check runs. Its verdict can only be the full one's or more lenient (the closed loops
    /// add limits, never remove one).
    Preview,
}

/// The first limit a plan passes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Violation {
    pub session: usize,
    /// "inverse dynamics" (the forces the plan needs), "closed loop" (what the exoskeleton
    /// would do), "at the hold" (the spine and the skin at the session's hold) or "planner".
    pub by: &'static str,
    pub limit: String,
    pub at: String,
    pub t_s: f64,
    pub value: f64,
    pub allowed: f64,
}

/// The check of a whole plan.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PlanCheck {
    pub name: String,
    pub controller: String,
    /// The closed loops' plant: where its RK4 made the mass matrix (`once-per-step` or
    /// `every-stage`, the plan file's `control.mass_matrix`).
    pub mass_matrix: &'static str,
    pub cobb_before_deg: f64,
    /// The target as asked: a Cobb angle, or none for explicit moves.
    pub target_cobb_deg: Option<f64>,
    /// The rings' moves at T11, T7 and T4 checked (the planner's for a Cobb target, the ones
    /// that put the vertebrae at explicit moves).
    pub moves: [VertebraMove; 3],
    /// The vertebrae's major Cobb angle with all of the moves, the torso at equilibrium (deg).
    pub cobb_after_deg: f64,
    pub limits: Limits,
    pub feasible: bool,
    pub first_violation: Option<Violation>,
    pub sessions: Vec<SessionCheck>,
    /// The largest fraction of the moves within every limit (inverse dynamics, the last
    /// session's times; 1 when all of it), and the Cobb angle there.
    pub feasible_fraction: f64,
    pub cobb_at_feasible_fraction_deg: f64,
    /// Torso load at the full moves, the torso at equilibrium: the sum of the pads' squared
    /// forces (N^2) and the largest (N).
    pub torso_load_n2: f64,
    pub peak_static_pad_n: f64,
    /// How much of the plan was checked (not in report.json, which is always a full check).
    #[serde(skip)]
    pub depth: Depth,
}

/// The moves a plan checks, whether they reach its target, and where they do not, the jump of
/// the Cobb angle across it ([`super::planner::Planned::gap`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolved {
    pub moves: [VertebraMove; 3],
    pub meets_target: bool,
    pub gap: Option<(f64, f64)>,
}

/// The moves a plan checks: its own, or the planner's for its target Cobb angle.
pub fn resolve(plan: &Plan) -> Result<Resolved, String> {
    match &plan.target {
        // The vertebrae's moves: the rings' that put them there.
        super::Target::Moves(m) => Ok(Resolved {
            moves: super::rings_for_vertebrae(&plan.machine, &plan.torso, m)?,
            meets_target: true,
            gap: None,
        }),
        super::Target::Cobb(c) => {
            super::planner::plan_for_cobb(&plan.spine, &plan.machine, &plan.torso, *c).map(|p| {
                Resolved {
                    moves: p.moves,
                    meets_target: p.meets_target,
                    gap: p.gap,
                }
            })
        }
    }
}

/// The moves a plan checks.
pub fn resolve_moves(plan: &Plan) -> Result<[VertebraMove; 3], String> {
    resolve(plan).map(|r| r.moves)
}

/// A session at `fraction` of `moves`: its trajectory.
pub fn trajectory_of(
    plan: &Plan,
    moves: &[VertebraMove; 3],
    session: &Session,
) -> Result<MachineTrajectory, String> {
    let targets = super::sgp_targets(&plan.machine, &plan.torso, moves, session.fraction);
    session_trajectory(&plan.machine, &targets, session)
}

fn within(peaks: &[LimitWatch]) -> bool {
    peaks.iter().all(|p| !p.passed())
}

/// The largest fraction of `moves` whose session (with `times`' ramp, hold and release) stays
/// within every limit by inverse dynamics, to 1e-3 by bisection.
pub fn feasible_fraction(plan: &Plan, moves: &[VertebraMove; 3], times: &Session) -> f64 {
    let ok = |f: f64| {
        let s = Session {
            fraction: f,
            ..*times
        };
        trajectory_of(plan, moves, &s)
            .and_then(|t| inverse_dynamics_peaks(plan, &t))
            .is_ok_and(|p| within(&p))
    };
    if ok(1.0) {
        return 1.0;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    if !ok(lo) {
        return 0.0;
    }
    while hi - lo > 1e-3 {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Check every session of `plan` (the sessions on the machine's cores, two at a time on two).
pub fn check(plan: &Plan) -> Result<PlanCheck, String> {
    check_at(plan, Depth::Full, &|| true)
}

/// Check `plan` to `depth`. `wanted` is asked before each session's closed loop: once it says
/// no (a newer edit supersedes this one), the closed loops left are not run and the check
/// returns what it has as a preview.
pub fn check_at(
    plan: &Plan,
    depth: Depth,
    wanted: &(dyn Fn() -> bool + Sync),
) -> Result<PlanCheck, String> {
    check_with(plan, depth, wanted, &mut CheckCache::default())
}

/// The moves and a session's times: what a session's inverse dynamics depends on besides the
/// patient.
type SessionKey = ([VertebraMove; 3], Session);

/// What one check of a plan leaves for the next (the studio's checker keeps one across the
/// edits of a plan), each part under everything it depends on: the planner's moves under the
/// target; each session's inverse dynamics under the moves and its times; its closed loop
/// under those, its place, the plan's name and the controllers; the feasible fraction under the
/// moves, the last session's times and the limits. All of it under the patient (spine, machine,
/// torso): another patient empties it. A limit's peaks do not depend on the limit (only its
/// margin does): they are kept as observed and set against the plan's limits on use. It keeps
/// what the latest check used and nothing older, so its memory is bounded by one plan's.
#[derive(Debug, Default)]
pub struct CheckCache {
    patient: Option<(
        crate::patient::spine::Spine,
        Box<Exoskeleton>,
        Box<CoupledTorso>,
    )>,
    resolved: Option<(super::Target, Resolved)>,
    analyses: Vec<(SessionKey, Result<[LimitWatch; 4], String>)>,
    closed_loops: Vec<(
        (SessionKey, usize, String, super::PlanControl),
        ClosedLoopCheck,
    )>,
    fraction: Option<((SessionKey, Limits), f64)>,
    computed: Computed,
}

/// What the latest check with a [`CheckCache`] computed, rather than took from it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Computed {
    /// The planner ran (a Cobb target that changed).
    pub planner: bool,
    /// Sessions whose inverse dynamics ran, and whose closed loop ran.
    pub analyses: usize,
    pub closed_loops: usize,
    /// The feasible fraction's bisection ran.
    pub fraction: bool,
}

impl CheckCache {
    /// What the latest check computed.
    pub fn computed(&self) -> Computed {
        self.computed
    }

    /// A cache whose moves for `plan`'s target are `moves`: a check with it checks `plan`'s
    /// sessions with those moves, not its planner's (another plan's moves re-checked on this
    /// plan's torso: `plan::revise`).
    pub fn with_moves(plan: &Plan, moves: [VertebraMove; 3]) -> Self {
        let mut cache = Self::default();
        cache.for_patient(plan);
        cache.resolved = Some((
            plan.target.clone(),
            Resolved {
                moves,
                meets_target: true,
                gap: None,
            },
        ));
        cache
    }

    /// Keep what was computed for `plan`'s patient; empty it for another.
    fn for_patient(&mut self, plan: &Plan) {
        let same = self
            .patient
            .as_ref()
            .is_some_and(|(spine, machine, torso)| {
                *spine == plan.spine && **machine == plan.machine && **torso == plan.torso
            });
        if !same {
            *self = Self {
                patient: Some((
                    plan.spine.clone(),
                    Box::new(plan.machine.clone()),
                    Box::new(plan.torso.clone()),
                )),
                ..Self::default()
            };
        }
    }
}

/// A limit's peak set against `allowed`: its margin is allowed - peak, whatever it was checked
/// against.
fn against(mut p: LimitWatch, allowed: f64) -> LimitWatch {
    p.allowed = allowed;
    p.margin = allowed - p.peak;
    // When the old limit was first reached says nothing of the new one.
    p.reached_at = None;
    p
}

/// [`check_at`] reusing what `cache` kept from an earlier check of the same patient, and
/// leaving this check's parts there: an edit of one session re-runs that session, an edit of
/// the limits re-runs nothing but the feasible fraction, an edit of the controllers only the
/// closed loops. A check that reuses everything is the same check: the results do not depend
/// on what was kept.
pub fn check_with(
    plan: &Plan,
    depth: Depth,
    wanted: &(dyn Fn() -> bool + Sync),
    cache: &mut CheckCache,
) -> Result<PlanCheck, String> {
    if plan.sessions.is_empty() {
        return Err("a plan needs at least one session".into());
    }
    cache.for_patient(plan);
    cache.computed = Computed::default();
    let resolved = match &cache.resolved {
        Some((target, r)) if *target == plan.target => *r,
        _ => {
            cache.computed.planner = matches!(plan.target, super::Target::Cobb(_));
            let r = resolve(plan)?;
            cache.resolved = Some((plan.target.clone(), r));
            r
        }
    };
    let moves = resolved.moves;
    let cobb_before = major_cobb(&plan.spine);
    // The vertebrae's Cobb angle, where the torso puts them with the rings at f of the moves.
    let cobb_at = |f: f64| super::vertebrae_cobb(&plan.machine, &plan.torso, &moves, f);
    let allowed = limit_peaks(&plan.limits).map(|p| p.allowed);
    let kept: &CheckCache = cache;
    let inputs = SessionInputs {
        plan,
        moves,
        depth,
        wanted,
        kept,
        allowed,
    };
    // The sessions on the machine's cores (rayon's pool), in the plan's order.
    let n = plan.sessions.len();
    let results: Vec<_> = {
        use rayon::prelude::*;
        (0..n)
            .into_par_iter()
            .map(|i| check_session(&inputs, i))
            .collect::<Result<_, _>>()?
    };
    let mut sessions = Vec::with_capacity(n);
    let (mut analyses, mut closed_loops) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (i, (s, analysis, analysed, looped)) in results.into_iter().enumerate() {
        cache.computed.analyses += usize::from(analysed);
        cache.computed.closed_loops += usize::from(looped);
        if let Some(c) = &s.closed_loop {
            closed_loops.push((loop_key(plan, moves, i), c.clone()));
        }
        analyses.push(analysis);
        sessions.push(s);
    }
    cache.analyses = analyses;
    cache.closed_loops = closed_loops;
    let cobb_after = cobb_at(1.0)?;
    let unreachable = unreachable_target(plan, &resolved, cobb_after);
    let first_violation =
        unreachable.or_else(|| sessions.iter().find_map(SessionCheck::first_violation));
    let fraction = cached_fraction(plan, &moves, &sessions, cache);
    let (load, peak_pad) = super::planner::torso_load(&plan.machine, &plan.torso, &moves, 1.0)
        .unwrap_or((f64::NAN, f64::NAN));
    let depth = if sessions.iter().all(|s| s.closed_loop.is_some()) {
        Depth::Full
    } else {
        Depth::Preview
    };
    Ok(PlanCheck {
        name: plan.name.clone(),
        controller: plan.control.name(),
        mass_matrix: plan.control.mass_matrix_name(),
        cobb_before_deg: cobb_before,
        target_cobb_deg: match plan.target {
            super::Target::Cobb(c) => Some(c),
            super::Target::Moves(_) => None,
        },
        moves,
        cobb_after_deg: cobb_after,
        limits: plan.limits,
        feasible: first_violation.is_none(),
        first_violation,
        sessions,
        feasible_fraction: fraction,
        cobb_at_feasible_fraction_deg: cobb_at(fraction)?,
        torso_load_n2: load,
        peak_static_pad_n: peak_pad,
        depth,
    })
}

/// What every session's check reads.
#[derive(Clone, Copy)]
struct SessionInputs<'a> {
    plan: &'a Plan,
    moves: [VertebraMove; 3],
    depth: Depth,
    wanted: &'a (dyn Fn() -> bool + Sync),
    kept: &'a CheckCache,
    allowed: [f64; 4],
}

/// A session's inverse-dynamics peaks under its key (the moves and the session's times).
type Analysis = (SessionKey, Result<[LimitWatch; 4], String>);

/// What a session's closed loop is kept under: its key, its place, the plan's name and control.
fn loop_key(
    plan: &Plan,
    moves: [VertebraMove; 3],
    i: usize,
) -> (SessionKey, usize, String, super::PlanControl) {
    (
        (moves, plan.sessions[i]),
        i,
        plan.name.clone(),
        plan.control,
    )
}

/// Session `i` checked: its inverse dynamics and closed loop (each reused from what was kept,
/// where it was), its hold. With the analysis to keep, and whether each part ran.
fn check_session(
    inputs: &SessionInputs,
    i: usize,
) -> Result<(SessionCheck, Analysis, bool, bool), String> {
    let (plan, moves, kept, allowed) = (inputs.plan, inputs.moves, inputs.kept, inputs.allowed);
    let session = plan.sessions[i];
    let key = (moves, session);
    let loop_key = loop_key(plan, moves, i);
    let analysis = kept.analyses.iter().find(|(k, _)| *k == key).map(|x| &x.1);
    let kept_loop = kept.closed_loops.iter().find(|(k, _)| *k == loop_key);
    let run_loop = inputs.depth == Depth::Full && kept_loop.is_none() && (inputs.wanted)();
    let trajectory = if analysis.is_none() || run_loop {
        Some(trajectory_of(plan, &moves, &session)?)
    } else {
        None
    };
    let analyse = analysis.is_none();
    let analysis = match (analysis, &trajectory) {
        (Some(a), _) => a.clone(),
        (None, Some(t)) => inverse_dynamics_peaks(plan, t),
        (None, None) => unreachable!("a trajectory is made where no analysis is kept"),
    };
    let closed_loop = match (kept_loop, &trajectory) {
        (Some((_, c)), _) => Some(c.clone()),
        (None, Some(t)) if run_loop => Some(closed_loop(plan, t, &session, i)),
        _ => None,
    };
    let (inverse_dynamics, inverse_dynamics_error) = match &analysis {
        Ok(p) => (
            p.iter()
                .zip(allowed)
                .map(|(p, a)| against(p.clone(), a))
                .collect(),
            None,
        ),
        Err(e) => (Vec::new(), Some(e.clone())),
    };
    let spine_at_hold = super::spine_at_hold(plan, &moves, session.fraction)?;
    Ok(SessionCheck {
        session: i + 1,
        times: session,
        cobb_deg: spine_at_hold.cobb_deg,
        hold_limits: hold_limits(plan, &spine_at_hold, session.ramp_s),
        pressure_time_kpa_s: spine_at_hold
            .pad_pressure_kpa
            .iter()
            .map(|p| p * session.hold_s)
            .collect(),
        spine_at_hold,
        inverse_dynamics,
        inverse_dynamics_error,
        closed_loop: closed_loop.map(|mut c| {
            c.limits = std::array::from_fn(|j| against(c.limits[j].clone(), allowed[j]));
            c
        }),
    })
    .map(|s| (s, (key, analysis), analyse, run_loop))
}

/// A target no moves toward the body axis reach: the first thing the plan fails.
fn unreachable_target(plan: &Plan, resolved: &Resolved, cobb_after: f64) -> Option<Violation> {
    let Resolved {
        meets_target, gap, ..
    } = *resolved;
    match plan.target {
        super::Target::Cobb(target) if !meets_target => Some(Violation {
            session: 0,
            by: "planner",
            limit: "target Cobb angle".into(),
            at: match gap {
                Some((before, after)) => format!(
                    "no moves of T11, T7 and T4 toward the body axis reach it: toward the axis the major Cobb angle jumps from {before:.1} to {after:.1} deg, where a reversal of the tilt inside the curve reaches {:.0} deg and splits it; the whole straightening is checked",
                    crate::patient::spine::MIN_REVERSAL_DEG
                ),
                None => "no moves of T11, T7 and T4 toward the body axis reach it; the whole straightening is checked".into(),
            },
            t_s: 0.0,
            value: cobb_after,
            allowed: target,
        }),
        _ => None,
    }
}

/// The feasible fraction of the last session: 1 where its full correction is within every
/// limit, else the bisection's, reused from `cache` where the moves, the session and the limits
/// are the same.
fn cached_fraction(
    plan: &Plan,
    moves: &[VertebraMove; 3],
    sessions: &[SessionCheck],
    cache: &mut CheckCache,
) -> f64 {
    let last = *plan.sessions.last().expect("at least one session");
    // A last session at the full correction already had the analysis the bisection starts
    // with: within every limit there, the fraction is 1 without running it again.
    let full_within = sessions.last().is_some_and(|s| {
        last.fraction == 1.0 && s.inverse_dynamics_error.is_none() && within(&s.inverse_dynamics)
    });
    let fraction_key = ((*moves, last), plan.limits);
    if full_within {
        1.0
    } else {
        match &cache.fraction {
            Some((k, f)) if *k == fraction_key => *f,
            _ => {
                cache.computed.fraction = true;
                let f = feasible_fraction(plan, moves, &last);
                cache.fraction = Some((fraction_key, f));
                f
            }
        }
    }
}

/// The names of the limits checked at a session's hold, in the order of
/// [`SessionCheck::hold_limits`].
pub const HOLD_LIMIT_NAMES: [&str; 3] = ["pad pressure", "kyphosis change", "C7 offset"];

/// The limits on the spine and the skin at a hold (`t_s` its start): each pad's pressure
/// against `pressure_kpa`, the kyphosis T4-T12's change from the patient's, C7's offset from the
/// line through S1.
fn hold_limits(plan: &Plan, hold: &super::SpineAtHold, t_s: f64) -> Vec<LimitWatch> {
    let l = &plan.limits;
    let mut pressure = LimitWatch::new(HOLD_LIMIT_NAMES[0], "kPa", l.pressure_kpa);
    for (i, p) in hold.pad_pressure_kpa.iter().enumerate() {
        pressure.observe(
            *p,
            || format!("{} pad {}", DRIVEN_RING_NAMES[i / 6], i % 6 + 1),
            t_s,
        );
    }
    let before = plan
        .spine
        .sagittal_angle_deg("T4", "T12")
        .unwrap_or(f64::NAN);
    let mut kyphosis = LimitWatch::new(HOLD_LIMIT_NAMES[1], "deg", l.kyphosis_change_deg);
    kyphosis.observe(
        (hold.kyphosis_t4_t12_deg - before).abs(),
        || format!("T4-T12 {before:.1} -> {:.1} deg", hold.kyphosis_t4_t12_deg),
        t_s,
    );
    // A patient who starts decompensated (C7 beyond the limit before any correction) may not
    // be made worse: the allowed offset is the limit or the patient's own, the larger.
    let c7_before = plan.spine.c7_offset() * 1e3;
    let mut c7 = LimitWatch::new(
        HOLD_LIMIT_NAMES[2],
        "mm",
        l.c7_offset_mm.max(c7_before.abs()),
    );
    c7.observe(
        hold.c7_offset_mm.abs(),
        || {
            format!(
                "C7 {:+.1} mm from S1's line ({c7_before:+.1} before)",
                hold.c7_offset_mm
            )
        },
        t_s,
    );
    vec![pressure, kyphosis, c7]
}

impl SessionCheck {
    /// The earliest limit passed in the session: the inverse dynamics', the closed loop's or
    /// the hold's, or the analysis' failure or the closed loop's stop (what `plan check` and
    /// `plan run` refuse a session for).
    pub fn first_violation(&self) -> Option<Violation> {
        let s = self;
        let mut found: Option<Violation> = None;
        let mut consider = |by: &'static str, p: &LimitWatch| {
            if p.passed() && found.as_ref().is_none_or(|f| p.t_s < f.t_s) {
                found = Some(Violation {
                    session: s.session,
                    by,
                    limit: p.name.to_string(),
                    at: p.at.clone(),
                    t_s: p.t_s,
                    value: p.peak,
                    allowed: p.allowed,
                });
            }
        };
        for p in &s.inverse_dynamics {
            consider("inverse dynamics", p);
        }
        for p in s.closed_loop.iter().flat_map(|c| &c.limits) {
            consider("closed loop", p);
        }
        for p in &s.hold_limits {
            consider("at the hold", p);
        }
        if found.is_none() {
            if let Some(e) = &s.inverse_dynamics_error {
                found = Some(Violation {
                    session: s.session,
                    by: "inverse dynamics",
                    limit: "analysis".into(),
                    at: e.clone(),
                    t_s: 0.0,
                    value: f64::NAN,
                    allowed: f64::NAN,
                });
            } else if let Some(cl) = &s.closed_loop
                && let Some(e) = &cl.stopped
            {
                found = Some(Violation {
                    session: s.session,
                    by: "closed loop",
                    limit: "run stopped".into(),
                    at: e.clone(),
                    t_s: cl.limits[0].t_s,
                    value: f64::NAN,
                    allowed: f64::NAN,
                });
            }
        }
        found
    }
}
