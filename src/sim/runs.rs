//! The paper's closed-loop runs B, C and D (MODEL.md section 5) as presets: scenario, IC gains
//! and MRAIC gains. The controller's model is the true SGP2 perturbed by 30 % (seeded).

use super::closed_loop::{NoiseModel, Scenario};
use super::contact::PlaneContact;
use super::plant::EnvironmentModel;
use crate::control::impedance::ImpedanceGains;
use crate::control::mraic::{AdaptationWeights, MraicGains};
use crate::io::sgp_toml::paper_sgp2;
use crate::io::torso_toml::shipped_torso;
use crate::model::pose::{Pose, Vec3, Vec6};
use crate::model::trajectory::{PAPER_Q0, Segment, SegmentKind, Trajectory};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperRun {
    /// Figs 8-14: cubic to q0 + [-10 -20 10] mm over 1 s, hold 1 s, planar contact at ~0.46 s.
    B,
    /// Fig 15: as B with [-20 -30 15] mm, out over 1 s and back over 1 s.
    C,
    /// Section 5.2.2, the rig: quintic -10 mm in y against the torso.
    D,
}

/// Run B's environment stiffness Ke (N/m, N m/rad).
pub const RUN_B_KE: [f64; 6] = [3866.5, 3106.9, 4961.3, 44.15, 81.44, 50.66];

fn offset(d: [f64; 3]) -> [f64; 6] {
    let mut q = PAPER_Q0;
    for k in 0..3 {
        q[k] += d[k];
    }
    q
}

pub fn trajectory(run: PaperRun) -> Trajectory {
    let seg = |kind, duration| Segment { kind, duration };
    let segments = match run {
        PaperRun::B => vec![
            seg(
                SegmentKind::Cubic {
                    to: offset([-0.010, -0.020, 0.010]),
                },
                1.0,
            ),
            seg(SegmentKind::Hold, 1.0),
        ],
        PaperRun::C => vec![
            seg(
                SegmentKind::Cubic {
                    to: offset([-0.020, -0.030, 0.015]),
                },
                1.0,
            ),
            seg(SegmentKind::Cubic { to: PAPER_Q0 }, 1.0),
        ],
        // The paper gives no duration for run D: 2 s out, 1 s hold (docs/results.md).
        PaperRun::D => vec![
            seg(
                SegmentKind::Quintic {
                    to: offset([0.0, -0.010, 0.0]),
                },
                2.0,
            ),
            seg(SegmentKind::Hold, 1.0),
        ],
    };
    Trajectory::new(PAPER_Q0, segments).expect("preset trajectories are valid")
}

/// The paper's noise of run B (MATLAB rand, uniform in [0, 1)).
pub fn paper_noise(seed: u64) -> NoiseModel {
    let r = 0.0175;
    NoiseModel {
        pose: Vec6::new(1e-6, 1e-6, 1e-6, 1e-6 * r, 1e-6 * r, 1e-6 * r),
        twist: Vec6::repeat(1e-6),
        wrench: Vec6::new(1.0, 1.0, 0.0, 1.0, 1.0, 1.0),
        centered: false,
        seed,
    }
}

/// The planar contact of runs B and C.
pub fn run_b_plane() -> PlaneContact {
    PlaneContact::new(
        Vec3::new(-0.0693, -0.0065, 0.1208),
        Vec3::new(-0.001, -0.002, 0.001),
        Vec6::from(RUN_B_KE),
        Vec6::zeros(),
    )
    .expect("run B's plane is valid")
}

pub fn scenario(run: PaperRun, seed: u64) -> Scenario {
    let trajectory = trajectory(run);
    let environment = match run {
        PaperRun::B | PaperRun::C => EnvironmentModel::Plane(run_b_plane()),
        PaperRun::D => EnvironmentModel::Torso(
            shipped_torso("sagittal", Pose::from_xyz_angles(&PAPER_Q0)).expect("shipped"),
        ),
    };
    Scenario {
        environment,
        noise: paper_noise(seed),
        // Run D's A^(0) = 9000 1/s needs A^ dt < 2: at 1 kHz the loop is unstable (docs/results.md).
        dt: if run == PaperRun::D { 1e-4 } else { 1e-3 },
        ..Scenario::bare(
            format!("run {run:?}"),
            paper_sgp2(),
            trajectory,
            Pose::from_xyz_angles(&PAPER_Q0),
        )
    }
}

/// The paper's run whose gains are the machine's and the live rig's defaults: run B's (a ring
/// pressing on the torso, Table 3), on every SGP and every ring.
pub const MACHINE_PRESET_RUN: PaperRun = PaperRun::B;

/// The machine's and the live rig's default IC gains: [`MACHINE_PRESET_RUN`]'s.
pub fn machine_ic_gains() -> ImpedanceGains {
    ic_gains(MACHINE_PRESET_RUN)
}

/// The machine's and the live rig's default MRAIC gains: [`MACHINE_PRESET_RUN`]'s.
pub fn machine_mraic_gains() -> MraicGains {
    mraic_gains(MACHINE_PRESET_RUN, RunDReference::Paper)
}

pub fn ic_gains(run: PaperRun) -> ImpedanceGains {
    match run {
        PaperRun::B | PaperRun::C => ImpedanceGains::uniform(2.0, 400.0, 40000.0),
        PaperRun::D => ImpedanceGains::uniform(2.0, 1000.0, 10000.0),
    }
}

/// Which reference model run D uses: the paper's printed Am = 50, Bm = 100, or eq 34's
/// Am = Cd / Md, Bm = (Kd + Ke) / Md.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunDReference {
    Paper,
    Eq34,
}

pub fn mraic_gains(run: PaperRun, d_reference: RunDReference) -> MraicGains {
    let direct = AdaptationWeights::Direct {
        p1: Vec6::repeat(0.001),
        p2: Vec6::repeat(0.001),
    };
    match run {
        PaperRun::B | PaperRun::C => {
            let ic = ic_gains(run);
            let ke = Vec6::from(RUN_B_KE);
            MraicGains {
                am: ic.cd.component_div(&ic.md),        // 200
                bm: (ic.kd + ke).component_div(&ic.md), // 21933 ...
                a0: Vec6::repeat(400.0),
                b0: Vec6::repeat(40000.0),
                c0: Vec6::new(-0.5, -0.2, 0.2, 0.0, 0.0, 0.0),
                qa: Vec6::repeat(1.0),
                qb: Vec6::repeat(1.0),
                qc: Vec6::repeat(1.0),
                weights: direct,
                em0: Vec6::repeat(5e-5),
                em_d0: Vec6::zeros(),
            }
        }
        PaperRun::D => {
            let ic = ic_gains(run);
            let (am, bm) = match d_reference {
                RunDReference::Paper => (Vec6::repeat(50.0), Vec6::repeat(100.0)),
                RunDReference::Eq34 => {
                    let ke = Vec6::new(3866.5, 0.0, 0.0, 0.0, 0.0, 0.0);
                    (
                        ic.cd.component_div(&ic.md),
                        (ic.kd + ke).component_div(&ic.md),
                    )
                }
            };
            MraicGains {
                am,
                bm,
                a0: Vec6::repeat(9000.0),
                b0: Vec6::repeat(8000.0),
                c0: Vec6::new(0.05, 0.02, 0.05, 0.0, 0.0, 0.0),
                qa: Vec6::repeat(100.0),
                qb: Vec6::repeat(100.0),
                qc: Vec6::repeat(100.0),
                weights: direct,
                em0: Vec6::repeat(5e-5),
                em_d0: Vec6::zeros(),
            }
        }
    }
}
