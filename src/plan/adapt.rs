//! The patient's torso learnt over a course (issue 32, docs/model.md "The torso over a course"):
//! each session's identified stiffness at the rings updates a belief on the patient's torso, a
//! Gaussian on the logarithms of four scales of the plan's torso: the tissue under each ring's
//! pads (T11, T7, T4) and the spine's stiffness. The update is Bayesian (a Gauss-Newton
//! iteration on the posterior's mode: the iterated extended Kalman filter, one step per session)
//! with a stated prior and a measurement variance set by each axis's excitation. Only what was
//! identified is used; a session with nothing identified updates nothing and says why.
//!
//! The measurement model is the torso's own: ring k's stiffness with the other rings held
//! ([`CoupledTorso::ring_impedance`], K_kk) at the rings' poses of the session's hold, on the
//! scaled torso. The logarithm makes a scale's error relative, as the identification's is.

use crate::model::coupled_torso::CoupledTorso;
use crate::model::pose::Pose;
use nalgebra::{DMatrix, DVector};

/// The belief's size: the tissue under the pads of T11, T7 and T4, then the spine.
pub const SCALES: usize = 4;
/// What each scale is of.
pub const SCALE_NAMES: [&str; SCALES] = ["T11 tissue", "T7 tissue", "T4 tissue", "spine"];
/// Each scale's key in a plan file's `[torso]` (docs/plans.md).
pub const SCALE_KEYS: [&str; SCALES] = ["t11_tissue", "t7_tissue", "t4_tissue", "spine"];

/// The update's parameters (docs/model.md "The torso over a course": where each comes from).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptSettings {
    /// The prior's standard deviation of each scale's logarithm. Tissue: ln 1.5 (a patient's
    /// stiffness within a factor of 1.5 of the plan's at one sigma: RoSE's in-vivo spread);
    /// spine: ln 2 (no published in-vivo figure per patient).
    pub prior_sd: [f64; SCALES],
    /// The identification's relative error (sd of ln K) at `reference_excitation`: 0.05, the
    /// worst of 20 seeds on the machine with the rings' probe (4.6 %, docs/results.md).
    pub sd_at_reference: f64,
    /// The excitation that error was measured at: 0.024, the lowest of those runs after 2 s.
    pub reference_excitation: f64,
    /// A persistent error of each ring's axis (sd of ln K), the same in every session: the
    /// identification's own bias at that ring, which repeating sessions does not average
    /// away. 0.02: on the software rig over a twelve-session course the identified stiffness
    /// stayed within 0.4 % of its own mean from session to session while that mean was off the
    /// rig's truth by up to 1.3 % (T4's x; docs/results.md "The adaptive course"), rounded up.
    /// Without it twelve sessions claim twelve times the information one has, and the tissue
    /// scales, which the rings' stiffness barely tells, were reported up to 2.9 sd off.
    pub sd_persistent: f64,
    /// The axes of a ring's stiffness used (x, y, z, alpha, beta, gamma): the pads' plane, x and
    /// y (the pads do not hold z; rotations are not identified on the rings).
    pub axes: [bool; 6],
    /// Gauss-Newton iterations per update.
    pub iterations: usize,
}

impl Default for AdaptSettings {
    fn default() -> Self {
        Self {
            prior_sd: [1.5f64.ln(), 1.5f64.ln(), 1.5f64.ln(), 2f64.ln()],
            sd_at_reference: 0.05,
            reference_excitation: 0.024,
            sd_persistent: 0.02,
            axes: [true, true, false, false, false, false],
            iterations: 6,
        }
    }
}

/// What is believed of the patient's torso: the mean and covariance of the scales' logarithms.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TorsoBelief {
    pub mean: [f64; SCALES],
    pub covariance: [[f64; SCALES]; SCALES],
}

impl TorsoBelief {
    /// Before any session: the plan's torso (every scale 1), with the prior's spread.
    pub fn prior(s: &AdaptSettings) -> Self {
        let mut covariance = [[0.0; SCALES]; SCALES];
        for (i, row) in covariance.iter_mut().enumerate() {
            row[i] = s.prior_sd[i].powi(2);
        }
        Self {
            mean: [0.0; SCALES],
            covariance,
        }
    }

    /// Scale i (1: the plan's).
    pub fn scale(&self, i: usize) -> f64 {
        self.mean[i].exp()
    }

    /// The relative standard deviation of scale i (of its logarithm).
    pub fn sd(&self, i: usize) -> f64 {
        self.covariance[i][i].max(0.0).sqrt()
    }

    /// The plan's torso with these scales.
    pub fn torso(&self, base: &CoupledTorso) -> CoupledTorso {
        scaled(base, &self.mean)
    }
}

/// `base` with the scales `exp(log_scales)`: each ring's pads' stiffness, and the spine's.
pub fn scaled(base: &CoupledTorso, log_scales: &[f64; SCALES]) -> CoupledTorso {
    let mut t = base.clone();
    for (level, s) in t.levels.iter_mut().zip(log_scales) {
        for pad in &mut level.pads {
            pad.stiffness *= s.exp();
        }
    }
    t.spine_scale *= log_scales[3].exp();
    t
}

/// One identified axis of one ring.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingStiffness {
    /// 0, 1, 2: T11, T7, T4.
    pub ring: usize,
    /// 0..6: x, y, z, alpha, beta, gamma in {H}.
    pub axis: usize,
    /// The identified stiffness (N/m; N m/rad).
    pub stiffness: f64,
    /// The axis's excitation given the others (dimensionless).
    pub excitation: f64,
}

/// What one session tells: where the rings held (in {H}) and what was identified there.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionEvidence {
    pub rings: [Pose; 3],
    pub identified: Vec<RingStiffness>,
}

/// An update: the belief after it, and what it used.
#[derive(Clone, Debug, PartialEq)]
pub struct Update {
    pub belief: TorsoBelief,
    /// The axes used, and each one's measurement sd (of ln K).
    pub used: Vec<(RingStiffness, f64)>,
    /// The model's stiffness of each used axis before and after (N/m), in `used`'s order.
    pub predicted_before: Vec<f64>,
    pub predicted_after: Vec<f64>,
}

/// The measurement sd of ln K for an axis identified at `excitation`: the information grows
/// with the excitation, so the variance falls as its inverse, from `sd_at_reference`.
pub fn measurement_sd(s: &AdaptSettings, excitation: f64) -> f64 {
    s.sd_at_reference * (s.reference_excitation / excitation.max(1e-12)).sqrt()
}

/// The model's ln K of each axis of `axes` (ring, axis) on the torso scaled by `log_scales`.
fn predicted(
    base: &CoupledTorso,
    rings: &[Pose; 3],
    axes: &[(usize, usize)],
    log_scales: &[f64; SCALES],
) -> Result<Vec<f64>, String> {
    let torso = scaled(base, log_scales);
    let mut by_ring: [Option<nalgebra::Matrix6<f64>>; 3] = [None; 3];
    let mut out = Vec::with_capacity(axes.len());
    for &(k, a) in axes {
        if by_ring[k].is_none() {
            by_ring[k] = Some(
                torso
                    .ring_impedance(k, rings)
                    .ok_or_else(|| {
                        format!(
                            "the torso holds no equilibrium at the session's hold ({} scales {:?})",
                            SCALE_NAMES[k],
                            log_scales.map(f64::exp)
                        )
                    })?
                    .0,
            );
        }
        let kk = by_ring[k].expect("set above")[(a, a)];
        if !(kk.is_finite() && kk > 0.0) {
            return Err(format!(
                "the model's {} stiffness on axis {a} is not positive ({kk})",
                ["T11", "T7", "T4"][k]
            ));
        }
        out.push(kk.ln());
    }
    Ok(out)
}

/// The belief after one session: [`course_posterior`] of that session alone from `prior`.
pub fn update(
    base: &CoupledTorso,
    prior: &TorsoBelief,
    evidence: &SessionEvidence,
    s: &AdaptSettings,
) -> Result<Update, String> {
    course_posterior(base, prior, std::slice::from_ref(evidence), s)
}

/// The belief given every session of `sessions` at once (Bayes' rule with all their
/// measurements stacked, the model linearised about the estimate and iterated to the
/// posterior's mode: [`posterior`]). Taken at once, not one session after another, so that an
/// early session's linearisation far from the truth is not frozen into the belief (on the
/// shipped torso one after another left one seed of eight 3.6 sd off; at once none is 3 sd
/// off). `Err` where nothing can be learnt, saying why.
pub fn course_posterior(
    base: &CoupledTorso,
    prior: &TorsoBelief,
    sessions: &[SessionEvidence],
    s: &AdaptSettings,
) -> Result<Update, String> {
    let mut used: Vec<(RingStiffness, f64)> = Vec::new();
    let mut of_session: Vec<Vec<(usize, usize)>> = Vec::new();
    for ev in sessions {
        let mine: Vec<(RingStiffness, f64)> = ev
            .identified
            .iter()
            .filter(|m| s.axes[m.axis])
            .map(|m| (*m, measurement_sd(s, m.excitation)))
            .collect();
        for (m, sd) in &mine {
            if !(m.stiffness.is_finite() && m.stiffness > 0.0 && sd.is_finite()) {
                return Err(format!(
                    "ring {} axis {}: an identified stiffness of {} at excitation {} is no \
                     measurement",
                    m.ring, m.axis, m.stiffness, m.excitation
                ));
            }
        }
        of_session.push(mine.iter().map(|(m, _)| (m.ring, m.axis)).collect());
        used.extend(mine);
    }
    if used.is_empty() {
        return Err(
            "nothing identified on the axes used (x and y of the rings): the torso is not updated"
                .into(),
        );
    }
    let z = DVector::from_iterator(used.len(), used.iter().map(|(m, _)| m.stiffness.ln()));
    // Each measurement's own variance, and the persistent error that every session's
    // measurement of the same ring and axis shares.
    let r = DMatrix::from_fn(used.len(), used.len(), |i, j| {
        let (a, b) = (&used[i].0, &used[j].0);
        let own = if i == j { used[i].1.powi(2) } else { 0.0 };
        let shared = if (a.ring, a.axis) == (b.ring, b.axis) {
            s.sd_persistent.powi(2)
        } else {
            0.0
        };
        own + shared
    });
    let m0 = DVector::from_row_slice(&prior.mean);
    let p0 = DMatrix::from_fn(SCALES, SCALES, |i, j| prior.covariance[i][j]);
    let h = |x: &DVector<f64>| -> Result<DVector<f64>, String> {
        let a: [f64; SCALES] = std::array::from_fn(|i| x[i]);
        let mut out = Vec::with_capacity(used.len());
        for (ev, axes) in sessions.iter().zip(&of_session) {
            if !axes.is_empty() {
                out.extend(predicted(base, &ev.rings, axes, &a)?);
            }
        }
        Ok(DVector::from_vec(out))
    };
    let before = h(&m0)?;
    let (x, p) = posterior(&m0, &p0, &z, &r, h, s.iterations)?;
    let after = h(&x)?;
    Ok(Update {
        belief: TorsoBelief {
            mean: std::array::from_fn(|i| x[i]),
            covariance: std::array::from_fn(|i| std::array::from_fn(|j| p[(i, j)])),
        },
        used,
        predicted_before: before.iter().map(|v| v.exp()).collect(),
        predicted_after: after.iter().map(|v| v.exp()).collect(),
    })
}

/// The Gaussian posterior of `x ~ N(m0, p0)` given `z = h(x) + e`, `e ~ N(0, r)`: `h`
/// linearised about the estimate (central differences, 1e-3) and iterated to the posterior's
/// mode (Gauss-Newton; for a linear `h` one iteration is exact):
/// x = m0 + K (z - h(x) - H (m0 - x)), K = P0 H' (H P0 H' + R)^-1, P = (I - K H) P0.
pub fn posterior(
    m0: &DVector<f64>,
    p0: &DMatrix<f64>,
    z: &DVector<f64>,
    r: &DMatrix<f64>,
    h: impl Fn(&DVector<f64>) -> Result<DVector<f64>, String>,
    iterations: usize,
) -> Result<(DVector<f64>, DMatrix<f64>), String> {
    let n = m0.len();
    let mut x = m0.clone();
    let mut gain_h = DMatrix::zeros(n, n);
    for _ in 0..iterations.max(1) {
        let hx = h(&x)?;
        let step = 1e-3;
        let mut jac = DMatrix::zeros(z.len(), n);
        for i in 0..n {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[i] += step;
            down[i] -= step;
            let d = (h(&up)? - h(&down)?) / (2.0 * step);
            jac.set_column(i, &d);
        }
        let innovation = &jac * p0 * jac.transpose() + r;
        let inv = innovation
            .try_inverse()
            .ok_or("the innovation covariance is singular")?;
        let gain = p0 * jac.transpose() * inv;
        let next = m0 + &gain * (z - &hx - &jac * (m0 - &x));
        let moved = (&next - &x).amax();
        x = next;
        gain_h = gain * jac;
        if moved < 1e-9 {
            break;
        }
    }
    let p = (DMatrix::identity(n, n) - gain_h) * p0;
    // Symmetric, as a covariance is (the product's rounding is not).
    Ok((x, (&p + p.transpose()) * 0.5))
}
