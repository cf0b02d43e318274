//! The numbers a run is judged by (the `--summary` JSON of `scolio simulate`).

use super::closed_loop::RunResult;
use serde::Serialize;

/// Per-axis values in the order x y z alpha beta gamma.
pub type Axes = [f64; 6];

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub rms: Axes,
    pub max_abs: Axes,
    pub samples: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub controller: String,
    pub seed: u64,
    /// Time of the first sample in contact (s); null when the platform never touched.
    pub contact_time_s: Option<f64>,
    /// |e| before the first contact and from it on (m, rad).
    pub error_before_contact: ErrorStats,
    pub error_after_contact: ErrorStats,
    /// max |e - em| per axis (m, rad).
    pub max_abs_e_minus_em: Axes,
    pub final_a_hat: Axes,
    pub final_b_hat: Axes,
    /// The reference model, for MRAIC (null for IC).
    pub am: Option<Axes>,
    pub bm: Option<Axes>,
    pub peak_actuator_force_n: f64,
    /// Largest |force part of F_e| (N).
    pub peak_contact_force_n: f64,
    /// Steps in which each actuator's command exceeded its limit.
    pub saturations: [u64; 6],
    /// The contact-force safety limit (N), the ticks over it and the first time (s) it was
    /// exceeded (null when never).
    pub contact_force_limit_n: f64,
    pub contact_limit_ticks: u64,
    pub contact_limit_exceeded_at_s: Option<f64>,
    pub steps: usize,
    pub wall_time_s: f64,
    /// Why the run stopped early; null when it ran to the end.
    pub error: Option<String>,
    /// The torso identified online (`--identify`): the last estimate beside the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torso_identified: Option<TorsoIdentified>,
}

/// The last online estimate of the torso per axis (x y z alpha beta gamma) beside the torso's
/// own values then (the diagonals of its stiffness and damping at rest; for the plane, Ke and
/// Ce); units N/m and N m/rad, N s/m and N m s/rad, m and rad.
///
/// An axis's stiffness, damping and rest are given only where its estimate is one
/// (`identified`: in contact, excited, a positive stiffness; docs/model.md); elsewhere they are
/// `null` and `withheld` says why ("no contact", "no excitation", "not positive"). A negative
/// damping is `null` too (where the stiffness is given).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TorsoIdentified {
    pub stiffness: [Option<f64>; 6],
    pub stiffness_truth: Axes,
    pub damping: [Option<f64>; 6],
    pub damping_truth: Axes,
    pub rest: [Option<f64>; 6],
    pub excitation: Axes,
    pub identified: [bool; 6],
    pub withheld: [Option<&'static str>; 6],
    pub t_s: f64,
}

impl TorsoIdentified {
    /// `e` judged, beside the truth `k`, `c` at time `t`.
    fn judged(e: &crate::control::identify::TorsoEstimate, k: Axes, c: Axes, t: f64) -> Self {
        Self {
            stiffness: std::array::from_fn(|j| e.stiffness_of(j)),
            stiffness_truth: k,
            damping: std::array::from_fn(|j| e.damping_of(j)),
            damping_truth: c,
            rest: std::array::from_fn(|j| e.identified(j).then_some(e.rest[j])),
            excitation: e.excitation.into(),
            identified: std::array::from_fn(|j| e.identified(j)),
            withheld: e.withheld.map(|w| w.map(|w| w.reason())),
            t_s: t,
        }
    }
}

impl TorsoIdentified {
    /// From the run's last estimate and its environment at the last sample's time.
    pub fn of(run: &RunResult, environment: &super::plant::EnvironmentModel) -> Option<Self> {
        let e = run.identified.last()?;
        let t = run.samples.last().map_or(0.0, |s| s.t);
        let (k, c) = match environment {
            super::plant::EnvironmentModel::Torso(torso) => {
                let mut at = torso.clone();
                at.time = t;
                at.axis_impedance()
            }
            super::plant::EnvironmentModel::Plane(p) => (p.stiffness, p.damping),
        };
        Some(Self::judged(e, k.into(), c.into(), t))
    }
}

impl TorsoIdentified {
    /// Each ring's (T11, T7, T4) last estimate beside the coupled torso's own impedance at that
    /// ring then ([`CoupledTorso::ring_impedance`]'s diagonals, in {H}: the ring's pads in series
    /// with the levels and the spine, the other rings held where they were), for the `sgpk`
    /// summaries of a machine run; none where the run did not identify or has no torso. The
    /// impedance is the one at the rings' operating point: each ring's position the mean over
    /// the run's last second ([`OPERATING_POINT_S`], the probe's slowest period), not the last
    /// tick's, which the probe has moved by up to its amplitude (where a pad leaves the skin at
    /// the probe's extreme, the tick's tangent stiffness is not what the fit is of).
    ///
    /// [`CoupledTorso::ring_impedance`]: crate::model::coupled_torso::CoupledTorso::ring_impedance
    pub fn of_machine(
        run: &super::machine_loop::MachineRunResult,
        scenario: &super::machine_loop::MachineScenario,
    ) -> [Option<Self>; 3] {
        let (Some(e), Some(last), Some(torso)) = (
            run.identified.last(),
            run.samples.last(),
            scenario.torso.as_ref(),
        ) else {
            return [None, None, None];
        };
        let ex = &scenario.machine;
        let rings_of = |s: &super::machine_loop::MachineRunSample| {
            ex.ring_poses(
                &s.sgp
                    .map(|s| crate::model::pose::Pose::from_xyz_angles(&s.chi)),
            )
        };
        let mut rings = rings_of(last);
        let n = ((OPERATING_POINT_S / scenario.dt).round() as usize).clamp(1, run.samples.len());
        let mut mean = [crate::model::pose::Vec3::zeros(); 4];
        for s in &run.samples[run.samples.len() - n..] {
            for (m, r) in mean.iter_mut().zip(rings_of(s)) {
                *m += r.position / n as f64;
            }
        }
        for (r, m) in rings.iter_mut().zip(mean) {
            r.position = m;
        }
        let mut at = torso.clone();
        at.time = last.t;
        let rings = [rings[1], rings[2], rings[3]];
        std::array::from_fn(|k| {
            let (kk, cc) = at.ring_impedance(k, &rings)?;
            Some(Self::judged(
                &e[k],
                kk.diagonal().into(),
                cc.diagonal().into(),
                last.t,
            ))
        })
    }
}

/// How long before a machine run's end the rings' operating point is averaged over (s): the
/// default probe's slowest period, rounded up ([`super::machine_loop::PROBE_LOWEST_HZ`]).
pub const OPERATING_POINT_S: f64 = 1.2;

/// The metrics of one SGP's loop, taken sample by sample as the loop makes them (nothing kept
/// but the last sample): the one accumulator of the summary's numbers and the sweep's rows. The
/// tracking error's rms and largest value before the first contact and from it on, max |e - em|,
/// the peak actuator force and the ticks at the actuators' limit, the peak contact force, and
/// with [`RunMetrics::add_limbs`] each limb's travel and the least margin to a stroke end.
#[derive(Clone, Debug)]
pub struct RunMetrics {
    contact_at: Option<f64>,
    /// Sums of e^2 and max |e| per axis, and the samples: [before contact, from it on].
    sq: [Axes; 2],
    max_abs: [Axes; 2],
    n: [usize; 2],
    xi: Axes,
    pub peak_tau: f64,
    pub peak_f: f64,
    /// Ticks with any actuator at its limit, and the first.
    pub limit_ticks: u64,
    pub limit_first: Option<f64>,
    length: [(f64, f64); 6],
    margin: f64,
    pub last: Option<super::closed_loop::Sample>,
}

impl Default for RunMetrics {
    fn default() -> Self {
        Self {
            contact_at: None,
            sq: [[0.0; 6]; 2],
            max_abs: [[0.0; 6]; 2],
            n: [0; 2],
            xi: [0.0; 6],
            peak_tau: 0.0,
            peak_f: 0.0,
            limit_ticks: 0,
            limit_first: None,
            length: [(f64::INFINITY, f64::NEG_INFINITY); 6],
            margin: f64::INFINITY,
            last: None,
        }
    }
}

impl RunMetrics {
    /// Take one sample; `max_force` is the actuators' limit (N).
    pub fn add(&mut self, s: &super::closed_loop::Sample, max_force: f64) {
        if s.contact {
            self.contact_at.get_or_insert(s.t);
        }
        let after = usize::from(self.contact_at.is_some());
        self.n[after] += 1;
        for k in 0..6 {
            self.sq[after][k] += s.e[k] * s.e[k];
            self.max_abs[after][k] = self.max_abs[after][k].max(s.e[k].abs());
            self.xi[k] = self.xi[k].max((s.e[k] - s.em[k]).abs());
        }
        let mut saturated = false;
        for t in s.tau {
            self.peak_tau = self.peak_tau.max(t.abs());
            saturated |= t.abs() >= max_force * (1.0 - 1e-12);
        }
        if saturated {
            self.limit_ticks += 1;
            self.limit_first.get_or_insert(s.t);
        }
        self.peak_f = self.peak_f.max(s.fe.fixed_rows::<3>(0).norm());
        self.last = Some(*s);
    }

    /// Take the sample's limbs on `sgp` (the true SGP): each limb's range of length and the
    /// least distance to either end of its stroke.
    pub fn add_limbs(&mut self, s: &super::closed_loop::Sample, sgp: &crate::model::sgp::Sgp) {
        use crate::model::pose::Pose;
        let limbs =
            crate::model::kinematics::inverse_kinematics(sgp, &Pose::from_xyz_angles(&s.chi));
        for (i, &l) in limbs.length.iter().enumerate() {
            let (lo, hi) = sgp.length_range(i);
            self.margin = self.margin.min(l - lo).min(hi - l);
            let r = &mut self.length[i];
            *r = (r.0.min(l), r.1.max(l));
        }
    }

    /// The first sample in contact (s).
    pub fn contact_time(&self) -> Option<f64> {
        self.contact_at
    }

    /// The error's statistics before the first contact (`after` false) or from it on.
    pub fn error(&self, after: bool) -> ErrorStats {
        let (h, n) = (usize::from(after), self.n[usize::from(after)]);
        ErrorStats {
            rms: self.sq[h].map(|v| if n > 0 { (v / n as f64).sqrt() } else { 0.0 }),
            max_abs: self.max_abs[h],
            samples: n,
        }
    }

    /// max |e - em| per axis.
    pub fn max_e_minus_em(&self) -> Axes {
        self.xi
    }

    /// The largest range of length any limb covered (m); None before a sample's limbs.
    pub fn travel(&self) -> Option<f64> {
        self.length
            .iter()
            .filter(|r| r.1 >= r.0)
            .map(|r| r.1 - r.0)
            .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
    }

    /// The least distance of any limb to either end of its stroke (m); None before a sample's
    /// limbs.
    pub fn stroke_margin(&self) -> Option<f64> {
        self.margin.is_finite().then_some(self.margin)
    }
}

impl Summary {
    pub fn of(
        run: &RunResult,
        scenario: &str,
        controller: &str,
        seed: u64,
        reference: Option<(Axes, Axes)>,
    ) -> Self {
        let s = &run.samples;
        let mut m = RunMetrics::default();
        for x in s {
            m.add(x, f64::INFINITY);
        }
        let last = s.last();
        Self {
            scenario: scenario.to_string(),
            controller: controller.to_string(),
            seed,
            contact_time_s: m.contact_time(),
            error_before_contact: m.error(false),
            error_after_contact: m.error(true),
            max_abs_e_minus_em: m.max_e_minus_em(),
            final_a_hat: last.map(|x| x.a_hat.into()).unwrap_or([0.0; 6]),
            final_b_hat: last.map(|x| x.b_hat.into()).unwrap_or([0.0; 6]),
            am: reference.map(|r| r.0),
            bm: reference.map(|r| r.1),
            peak_actuator_force_n: m.peak_tau,
            peak_contact_force_n: m.peak_f,
            saturations: run.saturations,
            contact_force_limit_n: run.contact_force_limit,
            contact_limit_ticks: run.contact_limit_ticks,
            contact_limit_exceeded_at_s: run.contact_limit_first_s,
            steps: s.len(),
            wall_time_s: run.wall_time_s,
            error: run.error.as_ref().map(|e| e.to_string()),
            torso_identified: None,
        }
    }
}

/// The largest |pad force| of a machine run's 18 pads seen so far, and where: the one peak-pad
/// rule of the machine summary and the sweep's rows (each tick observed as it is made).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PeakPad {
    /// N.
    pub force_n: f64,
    /// The ring (0 = T11, 1 = T7, 2 = T4) and the pad (0-based) where it was; `None` before a
    /// pad pressed.
    pub at: Option<(usize, usize)>,
}

impl PeakPad {
    /// Take one tick's 18 pad forces (N, per ring).
    pub fn observe(&mut self, pads: &[[f64; 6]; 3]) {
        for (k, ring) in pads.iter().enumerate() {
            for (j, f) in ring.iter().enumerate() {
                if f.abs() > self.force_n {
                    *self = Self {
                        force_n: f.abs(),
                        at: Some((k, j)),
                    };
                }
            }
        }
    }

    /// Where, as the reports name it: the ring's name and the pad (1-6).
    pub fn named(&self) -> Option<(&'static str, usize)> {
        self.at
            .map(|(k, j)| (crate::model::machine::DRIVEN_RING_NAMES[k], j + 1))
    }
}

/// The numbers a machine run is judged by: each SGP's summary (as a single-SGP run's; its
/// contact is its ring pressing on the torso from the start) and the 18 pads.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MachineSummary {
    pub scenario: String,
    pub controller: String,
    pub seed: u64,
    /// Each SGP's summary, SGP1 (T11) first.
    pub sgp: [Summary; 3],
    /// Largest |pad force| of the 18 (N), and where: ring (T11, T7, T4) and pad (1-6).
    pub peak_pad_force_n: f64,
    pub peak_pad: Option<(String, usize)>,
    pub pad_force_limit_n: f64,
    pub pad_limit_ticks: u64,
    pub pad_limit_exceeded_at_s: Option<f64>,
    pub steps: usize,
    pub wall_time_s: f64,
    /// Why the run stopped early (with the SGP where one is to blame); null when it ran to the end.
    pub error: Option<String>,
}

impl MachineSummary {
    pub fn of(
        run: &super::machine_loop::MachineRunResult,
        scenario: &str,
        controller: &str,
        seed: u64,
    ) -> Self {
        let error = run.error.as_ref().map(|(k, e)| match k {
            Some(k) => format!("SGP{}: {e}", k + 1),
            None => e.to_string(),
        });
        let per = |k: usize| {
            let single = RunResult {
                samples: run.samples.iter().map(|s| s.sgp[k]).collect(),
                saturations: run.saturations[k],
                error: None,
                wall_time_s: run.wall_time_s,
                contact_limit_ticks: 0,
                contact_limit_first_s: None,
                contact_force_limit: run.contact_force_limit,
                identified: Vec::new(),
            };
            let mut s = Summary::of(&single, scenario, controller, seed, None);
            s.error = error.clone();
            s
        };
        let mut peak = PeakPad::default();
        for s in &run.samples {
            peak.observe(&s.pads);
        }
        Self {
            scenario: scenario.to_string(),
            controller: controller.to_string(),
            seed,
            sgp: std::array::from_fn(per),
            peak_pad_force_n: peak.force_n,
            peak_pad: peak.named().map(|(ring, pad)| (ring.to_string(), pad)),
            pad_force_limit_n: run.contact_force_limit,
            pad_limit_ticks: run.contact_limit_ticks,
            pad_limit_exceeded_at_s: run.contact_limit_first_s,
            steps: run.samples.len(),
            wall_time_s: run.wall_time_s,
            error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::PeakPad;

    /// The peak over ticks is the largest magnitude of all 54 forces (a pulling, negative one
    /// included), found by a flat search here, and where it was; a later equal force does not
    /// move it.
    #[test]
    fn the_peak_pad_is_the_largest_magnitude_and_where_it_was() {
        let mut ticks = [[[0.0; 6]; 3]; 3];
        let mut x = 0.37_f64;
        for f in ticks.iter_mut().flatten().flatten() {
            x = (x * 7.31 + 0.13).fract();
            *f = 60.0 * x - 20.0;
        }
        ticks[1][2][4] = -75.0;
        ticks[2][0][0] = 75.0;
        let mut peak = PeakPad::default();
        assert_eq!(peak.named(), None);
        for t in &ticks {
            peak.observe(t);
        }
        let flat = ticks
            .iter()
            .flatten()
            .flatten()
            .fold(0.0_f64, |m, f| m.max(f.abs()));
        assert_eq!(peak.force_n, flat);
        assert_eq!(peak.at, Some((2, 4)));
        assert_eq!(peak.named(), Some(("T4", 5)));
    }
}
