//! The corrective force's band on the machine: one closed-loop run judged by how long each
//! ring's force stays in the band, the peak pad force and each ring's tracking error in {H}
//! (docs/results.md, "The variable impedance on the machine"). The set-up: a fraction of run M's
//! correction (a quintic over 2 s) then held, the rings' probe, the paper's noise and 30 % model
//! error, the torso changing as `variation` says; judged from 2.5 s on.

use super::machine_loop::{machine_default_probe, simulate_machine};
use super::machine_runs::{
    MachineRun, MachineRunRequest, prepare_machine_on, run_m_trajectory_held,
};
use super::request::ControllerKind;
use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::{Exoskeleton, MachineTrajectory};
use crate::model::pose::Pose;
use crate::model::torso::TorsoVariation;

/// The controllers compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BandController {
    /// IC on each SGP (run B's gains), decentralised.
    Ic,
    /// MRAIC on each SGP (run B's), decentralised.
    Mraic,
    /// The rings' impedance in {H}, run B's IC gains on each ring, fixed.
    IcRings,
    /// The rings' variable impedance (`control::ring_impedance::RingVariable`).
    Vic,
}

impl BandController {
    pub const ALL: [Self; 4] = [Self::Ic, Self::Mraic, Self::IcRings, Self::Vic];

    pub fn name(self) -> &'static str {
        match self {
            Self::Ic => "ic",
            Self::Mraic => "mraic",
            Self::IcRings => "ic-rings",
            Self::Vic => "vic",
        }
    }
}

/// One run of the band study.
#[derive(Clone, Copy, Debug)]
pub struct BandStudy {
    /// How far toward the straight spine (run M's 1 = all the way).
    pub fraction: f64,
    /// The hold after the 2 s quintic (s).
    pub hold_s: f64,
    pub variation: TorsoVariation,
    /// The band (N) on every ring's force.
    pub band: (f64, f64),
    /// Judged from this time on (s).
    pub from_s: f64,
}

/// What a run is judged by, per ring (T11, T7, T4).
#[derive(Clone, Debug, PartialEq)]
pub struct BandMetrics {
    /// Share of the judged ticks with the ring's force (the size of its force on the torso) in
    /// the band; a run that stopped counts the ticks it did not reach as out of it.
    pub in_band: [f64; 3],
    /// The largest pad force of the run (N).
    pub peak_pad_n: f64,
    /// Root mean square of the ring's position error in {H} (mm).
    pub rms_error_mm: [f64; 3],
    /// The run's stop, if it stopped.
    pub stopped: Option<String>,
}

/// The band study's trajectory: `fraction` of run M's correction over 2 s, then held `hold_s`.
pub fn band_trajectory(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    fraction: f64,
    hold_s: f64,
) -> Result<MachineTrajectory, String> {
    run_m_trajectory_held(ex, torso, fraction, [0.0; 3], hold_s)
}

/// One run of `controller` on seed `seed`.
pub fn band_run(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    study: &BandStudy,
    controller: BandController,
    seed: u64,
) -> Result<BandMetrics, String> {
    band_run_with(ex, torso, study, controller, seed, |_| {})
}

/// [`band_run`] with the request changed by `adjust` after the study has made it (an
/// ablation: the stroke floor's calibration, a gain).
pub fn band_run_with(
    ex: &Exoskeleton,
    torso: &CoupledTorso,
    study: &BandStudy,
    controller: BandController,
    seed: u64,
    adjust: impl FnOnce(&mut MachineRunRequest),
) -> Result<BandMetrics, String> {
    let kind = match controller {
        BandController::Ic | BandController::IcRings => ControllerKind::IC,
        BandController::Mraic => ControllerKind::MRAIC,
        BandController::Vic => ControllerKind::VIC,
    };
    let mut req = MachineRunRequest::new(MachineRun::M, kind);
    if controller == BandController::IcRings {
        req.settings.design = super::machine_runs::MachineDesign::Rings;
    }
    req.settings.seed = seed;
    req.probe = Some(machine_default_probe());
    req.variation = Some(study.variation);
    req.settings.stop_at_contact_limit = false;
    let band_names = [("band_lo_n", study.band.0), ("band_hi_n", study.band.1)];
    if controller == BandController::Vic {
        for k in 0..3 {
            req.parameters[k] = band_names
                .iter()
                .map(|(n, v)| (n.to_string(), *v))
                .collect();
        }
    }
    adjust(&mut req);
    let trajectory = band_trajectory(ex, torso, study.fraction, study.hold_s)?;
    let (sc, mut control) = prepare_machine_on(ex, Some(torso), &req, "band".into(), trajectory)?;
    let r = simulate_machine(&sc, &mut control);
    let mut in_band = [0usize; 3];
    let mut sq = [0.0; 3];
    let mut n = 0usize;
    let mut peak = 0.0f64;
    for s in &r.samples {
        peak = s.pads.iter().flatten().fold(peak, |m, f| m.max(f.abs()));
        if s.t < study.from_s {
            continue;
        }
        n += 1;
        let at = |chi: fn(&super::closed_loop::Sample) -> [f64; 6]| {
            ex.ring_poses(&std::array::from_fn(|k| {
                Pose::from_xyz_angles(&chi(&s.sgp[k]))
            }))
        };
        let (rings, wanted) = (at(|x| x.chi), at(|x| x.chi_d));
        for k in 0..3 {
            let f = s.sgp[k].fe.fixed_rows::<3>(0).norm();
            if (study.band.0..=study.band.1).contains(&f) {
                in_band[k] += 1;
            }
            sq[k] += (rings[k + 1].position - wanted[k + 1].position).norm_squared();
        }
    }
    // A run that stopped (a stroke end: the machine holds, the session is over) is out of the
    // band for the judged ticks it did not reach.
    let judged = (0..super::machine_loop::machine_tick_count(&sc))
        .filter(|i| *i as f64 * sc.dt >= study.from_s)
        .count();
    let share_of = n.max(judged).max(1) as f64;
    let n = n.max(1) as f64;
    Ok(BandMetrics {
        in_band: in_band.map(|i| i as f64 / share_of),
        peak_pad_n: peak,
        rms_error_mm: sq.map(|x| (x / n).sqrt() * 1e3),
        stopped: r.error.map(|(k, e)| match k {
            Some(k) => format!("SGP{}: {e}", k + 1),
            None => e.to_string(),
        }),
    })
}
