//! The joint-space PD position controller (`control::joint_pd`), the interaction-control
//! baseline: its closed loop on the true SGP settles where the statics of a parallel robot say,
//! the task-space stiffness J^T Kp J against a wrench and the weight fed forward, each checked
//! against the full nonlinear dynamics (RK4 of eqs 1-17 with the noise off and the model exact);
//! and the registry builds it by its one line.

mod common;

use scolio_studio::control::Controller;
use scolio_studio::control::joint_pd::{JointPdController, JointPdGains};
use scolio_studio::control::registry::{ControllerKind, choice};
use scolio_studio::model::dynamics::task_force;
use scolio_studio::model::kinematics::{inverse_kinematics, jacobian};
use scolio_studio::model::pose::{Accel, Mat6, Pose, Twist, Vec6};
use scolio_studio::model::trajectory::{PAPER_Q0, Segment, SegmentKind, Trajectory};
use scolio_studio::sim::closed_loop::{Scenario, simulate};

/// SGP2 held at the paper's rest pose for 3 s with nothing touching it but `disturbance` (the
/// wrench the platform exerts outward, as the plant takes F_e), the model exact, no noise.
fn held(disturbance: Vec6, gains: JointPdGains) -> (Vec6, Pose) {
    let sgp = common::sgp2();
    let t = Trajectory::new(
        PAPER_Q0,
        vec![Segment {
            kind: SegmentKind::Hold,
            duration: 3.0,
        }],
    )
    .unwrap();
    let rest = t.sample(0.0).pose;
    let mut sc = Scenario::bare("held".into(), sgp.clone(), t, rest);
    sc.disturbance = disturbance;
    let mut pd = JointPdController::new(sgp, gains).unwrap();
    let r = simulate(&sc, &mut pd);
    assert!(r.error.is_none(), "{:?}", r.error);
    let n = r.samples.len();
    let last = &r.samples[n - 1];
    // Settled: neither the last tick nor the last 0.2 s move the error by 1e-9 (a loop that
    // chatters from tick to tick would repeat itself every two ticks); no actuator at its limit.
    for before in [&r.samples[n - 2], &r.samples[n - 200]] {
        assert!(
            (last.e - before.e).norm() < 1e-9,
            "not settled: {:?} then {:?}",
            before.e,
            last.e
        );
    }
    assert!(r.saturations.iter().all(|&c| c == 0), "{:?}", r.saturations);
    (last.e, rest)
}

/// Kp J^T J at `pose`: the task-space stiffness of six limbs, each a spring Kp along its axis.
fn task_stiffness(pose: &Pose, kp: f64) -> Mat6 {
    let j = jacobian(&inverse_kinematics(&common::sgp2(), pose));
    j.transpose() * j * kp
}

/// Against a constant wrench F the loop settles at e = (Kp J^T J)^-1 F (the statics of the
/// limbs as springs, linear in e), to 1 % of the size of its translation and of its rotation. The mechanism is the position gain
/// through the limb lengths, with the weight fed forward: checked once, with the feedforward off
/// (`gravity = 0`) the settled translation is off by the weight's share, 0.32 mm of 1.23 mm, and
/// this fails.
#[test]
fn against_a_wrench_pd_yields_by_the_task_stiffness_of_its_limbs() {
    let f = Vec6::new(20.0, -15.0, 10.0, 0.5, -0.3, 0.2);
    let gains = JointPdGains::default();
    let (e, rest) = held(f, gains);
    let k = task_stiffness(&rest, gains.kp);
    let want = k.lu().solve(&f).unwrap();
    eprintln!("settled {:?}\nstatics {:?}", e.as_slice(), want.as_slice());
    // To 1 % of the size of each of its translation and rotation parts.
    for (part, at) in [("translation", 0), ("rotation", 3)] {
        let miss = (e.fixed_rows::<3>(at) - want.fixed_rows::<3>(at)).norm();
        let size = want.fixed_rows::<3>(at).norm();
        assert!(
            miss < 0.01 * size,
            "{part}: off by {miss:.3e} of {size:.3e}"
        );
    }
    // And the yield is real: a millimetre, not a rounding.
    assert!(want.fixed_rows::<3>(0).norm() > 5e-4, "{want:?}");
}

/// Without the weight fed forward the platform sags by (Kp J^T J)^-1 G, G the model's gravity
/// force in the task space (eqs 9-17 at rest, task_force with no motion): a second formulation,
/// in the task space, of what the controller feeds forward in the actuators' space. With it
/// there is no sag at all (under 1 um).
#[test]
fn without_its_gravity_feedforward_pd_sags_by_the_weight_over_its_stiffness() {
    let off = JointPdGains {
        gravity: 0.0,
        ..JointPdGains::default()
    };
    let (sag, rest) = held(Vec6::zeros(), off);
    let sgp = common::sgp2();
    let g = task_force(
        &sgp,
        &rest,
        &Twist::default(),
        &Accel::default(),
        &inverse_kinematics(&sgp, &rest),
    );
    let want = task_stiffness(&rest, off.kp).lu().solve(&g).unwrap();
    assert!(
        (sag - want).norm() < 0.01 * want.norm(),
        "sag {sag:?}, statics {want:?}"
    );
    assert!(want.norm() > 1e-4, "the weight makes a real sag: {want:?}");
    let (fed, _) = held(Vec6::zeros(), JointPdGains::default());
    assert!(fed.norm() < 1e-6, "with the weight fed forward: {fed:?}");
}

/// Bad gains are refused by name, and nothing is changed.
#[test]
fn pd_refuses_gains_outside_their_range() {
    let mut pd = JointPdController::new(common::sgp2(), JointPdGains::default()).unwrap();
    for (name, v) in [
        ("kp", f64::NAN),
        ("kp", -1.0),
        ("kv", 1e9),
        ("gravity", 1.5),
        ("kd_x", 1.0),
    ] {
        let e = pd.set_parameter(name, v).unwrap_err().to_string();
        assert!(e.contains(name), "{name} = {v}: {e}");
    }
    assert_eq!(pd.gains, JointPdGains::default());
    pd.set_parameter("kp", 30_000.0).unwrap();
    assert_eq!(pd.gains.kp, 30_000.0);
}

/// The registry's one line: `pd` by its name and its label, built on a model, listed once, with
/// no coupled or rings' form, and not taken by the rig.
#[test]
fn the_registry_builds_pd_by_its_name() {
    let c = choice("pd").unwrap();
    assert_eq!(c.kind, ControllerKind::by_name("PD").unwrap());
    assert!(!c.machine_only());
    assert!(choice("pd-coupled").is_err());
    let presets = scolio_studio::control::registry::Presets {
        impedance: scolio_studio::sim::runs::machine_ic_gains(),
        mraic: scolio_studio::sim::runs::machine_mraic_gains(),
        identify: Default::default(),
    };
    let built = c.kind.build(common::sgp2(), &presets).unwrap();
    assert_eq!(built.name(), "pd");
    assert_eq!(
        scolio_studio::control::registry::choices()
            .iter()
            .filter(|c| c.name == "pd")
            .count(),
        1
    );
    let e = scolio_studio::rig::envelope::rig_controller(c.kind).unwrap_err();
    assert!(e.contains("pd"), "{e}");
}
