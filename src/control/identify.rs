//! The torso identified online (the paper's future work, docs/model.md "Torso identification").
//!
//! The Kalman filter of eqs 25-30 estimates the impedance the closed loop realises; this
//! estimates the torso's own. Per axis j of the ring's pose, from the measured wrench F_j, the
//! measured displacement d_j = chi_j - chi_j(0) and rate v_j:
//!
//!   F_j = k_j d_j + c_j v_j + b_j,
//!
//! the torso's stiffness k_j, damping c_j, and the force b_j it exerts at the start pose (its
//! rest pose is where F_j = 0: chi_j(0) - b_j / k_j). Recursive least squares with exponential
//! forgetting (memory T: lambda = exp(-dt / T) per tick; Ljung and Soderstrom 1983) on the
//! scaled regressor phi = [d / d_s, v / v_s, 1], so the information matrix is dimensionless.
//!
//! Persistence of excitation: the smallest eigenvalue of the normalised information matrix
//! R = sum lambda^(n-i) phi phi^T / sum lambda^(n-i) (1 for a regressor that explores every
//! direction at the scales, 0 for none). Below `min_excitation` the covariance is held (no
//! forgetting): without excitation, forgetting would blow the covariance up (windup) and the
//! next disturbance would throw the estimate anywhere. The axes are treated apart: the per-axis
//! model leaves out the cross-axis stiffness, which the pads of a ring in its plane do not have.
//! Nothing allocates: six 3 x 3 problems on the stack.

use crate::model::pose::{Pose, Vec6};
use nalgebra::{SMatrix, SVector};

/// How the identification runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentifySettings {
    /// The forgetting's memory T (s): data older than a few T no longer count.
    pub memory_s: f64,
    /// The regressor's scales: a displacement (m or rad) and a rate (m/s or rad/s) of order one.
    pub length_scale: f64,
    pub rate_scale: f64,
    /// Below this excitation the covariance is held.
    pub min_excitation: f64,
    /// Below this excitation of an axis given the others (the reported `excitation`) its
    /// estimate is withheld. From the distribution over run B's 40 seeds with the probe (2519
    /// samples after 1 s): every estimate more than 10 % off had 0.0052 or less; 0.01 leaves
    /// twice that (docs/results.md, "When an estimate is one").
    pub report_excitation: f64,
    /// The initial covariance (in the scaled parameters).
    pub p0: f64,
    /// The high-pass's corner (Hz): above the breathing, below the probe.
    pub highpass_hz: f64,
    /// The rest pose's running mean's memory (s): short, to follow the breathing (it lags by
    /// about this much).
    pub rest_memory_s: f64,
    /// Contact: the mean size of the measured force over the memory must reach this (N), and
    /// have reached it for a whole memory, before an estimate is given (before contact there is
    /// nothing to identify, and the first memory in contact still holds samples from before).
    pub contact_force_n: f64,
    /// The rings' fits corrected for the levels' inertia at the probe's frequencies
    /// ([`LevelInertia`]), where the identifier is given the torso's model and the probe.
    pub level_inertia: bool,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self {
            memory_s: 0.5,
            length_scale: 1e-3,
            rate_scale: 1e-2,
            min_excitation: 1e-3,
            report_excitation: 0.01,
            p0: 1e6,
            highpass_hz: 0.8,
            rest_memory_s: 0.1,
            contact_force_n: 0.5,
            level_inertia: true,
        }
    }
}

impl IdentifySettings {
    /// The machine's rings' identification ([`RingsIdentifier`]): the defaults with a 1 s
    /// memory. The rings' probe starts at 0.9 Hz and its nine frequencies, 0.5 Hz apart, are
    /// told apart over about 2 s (`sim::machine_loop::machine_default_probe`): a 0.5 s memory
    /// holds under half a period of the lowest, and the worst ring's estimate over 20 seeds was
    /// 5.6 % at 0.75 s and 4.6 % at 1 s (docs/results.md). The single SGP's probe is faster and
    /// keeps 0.5 s.
    pub fn rings() -> Self {
        Self {
            memory_s: 1.0,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("memory_s", self.memory_s),
            ("length_scale", self.length_scale),
            ("rate_scale", self.rate_scale),
            ("p0", self.p0),
            ("highpass_hz", self.highpass_hz),
            ("rest_memory_s", self.rest_memory_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "identification {name} must be finite and > 0, got {v}"
                ));
            }
        }
        if !(self.report_excitation.is_finite() && self.report_excitation >= 0.0) {
            return Err(format!(
                "identification report_excitation must be >= 0, got {}",
                self.report_excitation
            ));
        }
        if !(self.contact_force_n.is_finite() && self.contact_force_n >= 0.0) {
            return Err(format!(
                "identification contact_force_n must be >= 0 N, got {}",
                self.contact_force_n
            ));
        }
        if !(self.min_excitation.is_finite() && self.min_excitation >= 0.0) {
            return Err(format!(
                "identification min_excitation must be >= 0, got {}",
                self.min_excitation
            ));
        }
        Ok(())
    }
}

/// Ring k's pose as the identification takes it: its position in {H} and its rotation from
/// rest as a rotation vector in {H} (small for a ring).
pub fn ring_chi(ring: &Pose, rest: &Pose) -> [f64; 6] {
    let r = (ring.rotation * rest.rotation.inverse()).scaled_axis();
    let p = ring.position;
    [p.x, p.y, p.z, r.x, r.y, r.z]
}

/// Why an axis's estimate is withheld: the one rule (docs/model.md "Torso identification",
/// "When an estimate is one") that every user of an estimate follows (the CSV and JSON, the
/// VIC's band, the studio's plots, sweeps).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Withheld {
    /// No contact force (its mean size under `contact_force_n`), or contact for less than a
    /// memory: nothing to identify yet.
    NoContact,
    /// The axis's excitation given the others under `report_excitation`: the data do not tell its
    /// k from c and from the other axes' coefficients.
    NoExcitation,
    /// A stiffness not above zero: not a torso's (a passive body's stiffness is positive).
    NotPositive,
}

impl Withheld {
    /// The reason as the JSON and the studio give it.
    pub fn reason(self) -> &'static str {
        match self {
            Self::NoContact => "no contact",
            Self::NoExcitation => "no excitation",
            Self::NotPositive => "not positive",
        }
    }
}

/// The estimate per axis (x y z alpha beta gamma). The numbers are the fit's; an axis's
/// estimate is one only where `withheld[j]` is `None` ([`TorsoEstimate::identified`]), and a
/// user shows or uses `stiffness[j]` and `damping[j]` only then.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorsoEstimate {
    /// k_j: N/m, then N m/rad.
    pub stiffness: Vec6,
    /// c_j: N s/m, then N m s/rad.
    pub damping: Vec6,
    /// The rest pose: the running mean of chi_j - (F_j - c_j v_j) / k_j (m, rad); the start
    /// pose until k_j is positive.
    pub rest: Vec6,
    /// The excitation measure of each axis given the others (translations: the smaller
    /// eigenvalue of the Schur complement of the other regressors in the normalised information
    /// R; rotations, fitted alone: of R), dimensionless.
    pub excitation: Vec6,
    /// Per axis: `None` where the estimate is one, else why it is withheld.
    pub withheld: [Option<Withheld>; 6],
}

impl Default for TorsoEstimate {
    /// Nothing identified yet: every axis withheld for want of contact.
    fn default() -> Self {
        Self {
            stiffness: Vec6::zeros(),
            damping: Vec6::zeros(),
            rest: Vec6::zeros(),
            excitation: Vec6::zeros(),
            withheld: [Some(Withheld::NoContact); 6],
        }
    }
}

impl TorsoEstimate {
    /// The fit's numbers judged by the rule: in contact for a memory, excited, positive.
    pub fn judged(
        stiffness: Vec6,
        damping: Vec6,
        rest: Vec6,
        excitation: Vec6,
        in_contact: bool,
        report_excitation: f64,
    ) -> Self {
        let withheld = std::array::from_fn(|j| {
            if !in_contact {
                Some(Withheld::NoContact)
            } else if excitation[j].is_nan() || excitation[j] < report_excitation {
                Some(Withheld::NoExcitation)
            } else if !(stiffness[j] > 0.0 && damping[j].is_finite()) {
                // (NaN fails the comparison: withheld too.)
                Some(Withheld::NotPositive)
            } else {
                None
            }
        });
        Self {
            stiffness,
            damping,
            rest,
            excitation,
            withheld,
        }
    }

    /// Whether axis j's estimate is one.
    pub fn identified(&self, j: usize) -> bool {
        self.withheld[j].is_none()
    }

    /// Axis j's stiffness where it is identified.
    pub fn stiffness_of(&self, j: usize) -> Option<f64> {
        self.identified(j).then_some(self.stiffness[j])
    }

    /// Axis j's damping where it is identified and not negative (a passive body's damping is
    /// not; a torso with next to none, as run B's plane, fits to either side of zero, and the
    /// stiffness stands without it).
    pub fn damping_of(&self, j: usize) -> Option<f64> {
        (self.identified(j) && self.damping[j] >= 0.0).then_some(self.damping[j])
    }
}

/// One biquad section (transposed direct form II).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    s: [f64; 2],
}

impl Biquad {
    /// A 2nd-order high-pass at `fc` with quality `q`, sampled at `dt` (bilinear transform,
    /// prewarped).
    fn highpass(fc: f64, q: f64, dt: f64) -> Self {
        let k = (std::f64::consts::PI * fc * dt).tan();
        let norm = 1.0 / (1.0 + k / q + k * k);
        Self {
            b: [norm, -2.0 * norm, norm],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
            s: [0.0; 2],
        }
    }

    /// As if the input had been `x0` for ever (a high-pass then outputs 0).
    fn settle(&mut self, x0: f64) {
        self.s = [-self.b[0] * x0, self.b[2] * x0];
    }

    #[inline]
    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// A 4th-order Butterworth high-pass: two biquads (Q = 0.5412, 1.3066).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct HighPass([Biquad; 2]);

impl HighPass {
    fn new(fc: f64, dt: f64) -> Self {
        Self([
            Biquad::highpass(fc, 0.541_196_1, dt),
            Biquad::highpass(fc, 1.306_563, dt),
        ])
    }

    fn settle(&mut self, x0: f64) {
        self.0[0].settle(x0);
        self.0[1].settle(0.0);
    }

    #[inline]
    fn step(&mut self, x: f64) -> f64 {
        let y = self.0[0].step(x);
        self.0[1].step(y)
    }
}

/// Recursive least squares with forgetting on N scaled parameters, one output.
type Rls<const N: usize> = MultiRls<N, 1>;

/// Recursive least squares with forgetting on N scaled parameters for M outputs that share
/// one regressor (so one covariance): theta is N x M.
#[derive(Clone, Copy, Debug, PartialEq)]
struct MultiRls<const N: usize, const M: usize> {
    theta: SMatrix<f64, N, M>,
    p: SMatrix<f64, N, N>,
    info: SMatrix<f64, N, N>,
    weight: f64,
}

impl<const N: usize, const M: usize> MultiRls<N, M> {
    fn new(p0: f64) -> Self {
        Self {
            theta: SMatrix::zeros(),
            p: SMatrix::identity() * p0,
            info: SMatrix::zeros(),
            weight: 0.0,
        }
    }

    /// The smaller eigenvalue of the normalised information of regressors i and j (a symmetric
    /// 2 x 2, in closed form).
    fn excitation(&self, i: usize, j: usize) -> f64 {
        if self.weight <= 0.0 {
            return 0.0;
        }
        let (a, b, c) = (
            self.info[(i, i)] / self.weight,
            self.info[(i, j)] / self.weight,
            self.info[(j, j)] / self.weight,
        );
        let (m, d) = (0.5 * (a + c), 0.5 * (a - c));
        (m - (d * d + b * b).sqrt()).max(0.0)
    }

    /// The excitation of regressors i and j given all the others: the smaller eigenvalue of the
    /// Schur complement of the rest in the normalised information, ((R^-1)_pp)^-1 for p = {i,
    /// j}. Motions that move i and j only together with other regressors (a straight-line
    /// motion moves x, y and z at once) leave their own coefficients undetermined however much
    /// they move: this is then near 0 where [`MultiRls::excitation`] is not. On the stack.
    fn conditional_excitation(&self, i: usize, j: usize) -> f64 {
        self.conditional_excitations([(i, j)])[0]
    }

    /// [`MultiRls::conditional_excitation`] of several pairs, R inverted once.
    fn conditional_excitations<const P: usize>(&self, pairs: [(usize, usize); P]) -> [f64; P] {
        if self.weight <= 0.0 {
            return [0.0; P];
        }
        // A whisker of regularisation: a regressor that never moved makes R singular, and its
        // excitation is then ~0 rather than undefined.
        let r = self.info / self.weight + SMatrix::<f64, N, N>::identity() * 1e-12;
        let Some(inv) = r.try_inverse() else {
            return [0.0; P];
        };
        pairs.map(|(i, j)| schur_excitation(inv[(i, i)], inv[(i, j)], inv[(j, j)]))
    }

    fn observe(&mut self, phi: &SVector<f64, N>, lambda: f64) {
        self.info = self.info * lambda + phi * phi.transpose();
        self.weight = self.weight * lambda + 1.0;
    }

    /// One step; `excited` says whether to forget (else the covariance is held).
    fn update(&mut self, phi: &SVector<f64, N>, y: &SVector<f64, M>, lambda: f64, excited: bool) {
        let l = if excited { lambda } else { 1.0 };
        let p_phi = self.p * phi;
        let gain = p_phi / (l + phi.dot(&p_phi));
        let residual = y.transpose() - phi.transpose() * self.theta;
        self.theta += gain * residual;
        self.p = (self.p - gain * p_phi.transpose()) / l;
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

/// The smaller eigenvalue of the inverse of the symmetric 2 x 2 [[a, b], [b, c]] (a block of
/// R^-1: its inverse is the Schur complement), 0 where it is not positive-definite.
fn schur_excitation(a: f64, b: f64, c: f64) -> f64 {
    let det = a * c - b * b;
    if !(det.is_finite() && det > 0.0) {
        return 0.0;
    }
    // The inverse of [[a, b], [b, c]]: [[c, -b], [-b, a]] / det; its smaller eigenvalue.
    let (a2, b2, c2) = (c / det, -b / det, a / det);
    let (m, d) = (0.5 * (a2 + c2), 0.5 * (a2 - c2));
    (m - (d * d + b2 * b2).sqrt()).max(0.0)
}

/// The online identification of the torso at one ring.
///
/// Translations are fitted together: F_x, F_y, F_z each on the three high-passed
/// displacements and rates (the 3 x 3 stiffness and damping, whose off-diagonal terms a ring
/// tilted at rest has; fitting each axis alone leaves them as a bias that beats between the
/// probe's frequencies). Rotations are fitted axis by axis. The estimate reports the
/// diagonals: the stiffness of each axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorsoIdentifier {
    pub settings: IdentifySettings,
    started: bool,
    /// F_x, F_y, F_z on [d_x d_y d_z v_x v_y v_z] (scaled).
    translation: [Rls<6>; 3],
    /// M_j on [d_j v_j] (scaled), j = alpha, beta, gamma.
    rotation: [Rls<2>; 3],
    /// High-passes of F, chi and the rate, per axis.
    filters: [[HighPass; 3]; 6],
    rest: [f64; 6],
    /// The mean size of the measured force over the memory (N), and how long it has been at
    /// least `contact_force_n` (s).
    force_mean: f64,
    contact_s: f64,
}

impl TorsoIdentifier {
    pub fn new(settings: IdentifySettings) -> Result<Self, String> {
        settings.validate()?;
        Ok(Self::fresh(settings))
    }

    pub fn reset(&mut self) {
        *self = Self::fresh(self.settings);
    }

    /// A new identifier of checked `settings`.
    fn fresh(settings: IdentifySettings) -> Self {
        Self {
            settings,
            started: false,
            translation: [Rls::new(settings.p0); 3],
            rotation: [Rls::new(settings.p0); 3],
            filters: [[HighPass::default(); 3]; 6],
            rest: [0.0; 6],
            force_mean: 0.0,
            contact_s: 0.0,
        }
    }

    /// The contact's bookkeeping, each tick with a finite sample: the force's mean size over
    /// the memory, and the time it has been at least `contact_force_n`. Returns whether contact
    /// began at this tick.
    fn track_contact(&mut self, wrench: &Vec6, dt: f64) -> bool {
        let s = self.settings;
        let lambda = (-dt / s.memory_s).exp();
        let size = wrench.fixed_rows::<3>(0).norm();
        self.force_mean = lambda * self.force_mean + (1.0 - lambda) * size;
        if self.force_mean >= s.contact_force_n {
            self.contact_s += dt;
            self.contact_s == dt
        } else {
            self.contact_s = 0.0;
            false
        }
    }

    /// A new contact starts a new fit: the filters settle again on this sample and the fit
    /// forgets what came before (a one-sided contact is not the spring it is in contact, and
    /// the high-pass's transient of the force's step would bias the fit for a second).
    fn restart_fit(&mut self) {
        let p0 = self.settings.p0;
        self.started = false;
        self.translation = [Rls::new(p0); 3];
        self.rotation = [Rls::new(p0); 3];
    }

    /// In contact for at least a memory.
    fn in_contact(&self) -> bool {
        self.contact_s >= self.settings.memory_s
    }

    /// One tick: the measured pose (x y z and XYZ angles), its rate (linear velocity and, for
    /// the small rotations of a ring, the angular velocity), the measured wrench, the tick `dt`.
    /// A sample with a non-finite value is skipped. Nothing allocates.
    pub fn update(&mut self, chi: &[f64; 6], rate: &Vec6, wrench: &Vec6, dt: f64) {
        let all_finite = chi.iter().all(|v| v.is_finite())
            && rate.iter().all(|v| v.is_finite())
            && wrench.iter().all(|v| v.is_finite());
        if all_finite && dt > 0.0 && self.track_contact(wrench, dt) {
            self.restart_fit();
        }
        let Some(x) = self.filtered(chi, rate, wrench, dt) else {
            return;
        };
        let lambda = (-dt / self.settings.memory_s).exp();
        let (d, v) = (&x.d, &x.v);
        let phi = SVector::<f64, 6>::from([d[0], d[1], d[2], v[0], v[1], v[2]]);
        for (j, rls) in self.translation.iter_mut().enumerate() {
            fit(
                rls,
                &phi,
                x.f[j],
                lambda,
                (j, j + 3),
                self.settings.min_excitation,
            );
        }
        self.fit_rotations(&x, lambda);
        let (k, c) = self.estimate_impedance();
        self.update_rest(chi, rate, wrench, dt, &k, &c);
    }

    /// The high-passed wrench, and the displacement and rate scaled; `None` for a sample with a
    /// non-finite value (skipped). The filters start settled on the first sample.
    fn filtered(
        &mut self,
        chi: &[f64; 6],
        rate: &Vec6,
        wrench: &Vec6,
        dt: f64,
    ) -> Option<Filtered> {
        let s = self.settings;
        if !(chi.iter().all(|v| v.is_finite())
            && rate.iter().all(|v| v.is_finite())
            && wrench.iter().all(|v| v.is_finite())
            && dt > 0.0)
        {
            return None;
        }
        if !self.started {
            self.started = true;
            for j in 0..6 {
                self.filters[j] = [HighPass::new(s.highpass_hz, dt); 3];
                self.filters[j][0].settle(wrench[j]);
                self.filters[j][1].settle(chi[j]);
                self.filters[j][2].settle(rate[j]);
                self.rest[j] = chi[j];
            }
        }
        let mut x = Filtered::default();
        for j in 0..6 {
            x.f[j] = self.filters[j][0].step(wrench[j]);
            x.d[j] = self.filters[j][1].step(chi[j]) / s.length_scale;
            x.v[j] = self.filters[j][2].step(rate[j]) / s.rate_scale;
        }
        Some(x)
    }

    /// The rotations, axis by axis on their own displacement and rate.
    fn fit_rotations(&mut self, x: &Filtered, lambda: f64) {
        for (i, rls) in self.rotation.iter_mut().enumerate() {
            let j = i + 3;
            let phi = SVector::<f64, 2>::new(x.d[j], x.v[j]);
            fit(
                rls,
                &phi,
                x.f[j],
                lambda,
                (0, 1),
                self.settings.min_excitation,
            );
        }
    }

    /// The rest pose: where the torso's force, less its damping, would vanish (stiffness `k`
    /// and damping `c` per axis).
    fn update_rest(
        &mut self,
        chi: &[f64; 6],
        rate: &Vec6,
        wrench: &Vec6,
        dt: f64,
        k: &Vec6,
        c: &Vec6,
    ) {
        let rest_gain = 1.0 - (-dt / self.settings.rest_memory_s).exp();
        for j in 0..6 {
            if k[j] > 0.0 {
                let at_rest = chi[j] - (wrench[j] - c[j] * rate[j]) / k[j];
                self.rest[j] += rest_gain * (at_rest - self.rest[j]);
            }
        }
    }

    /// The diagonal stiffness and damping, in SI units.
    fn estimate_impedance(&self) -> (Vec6, Vec6) {
        let s = &self.settings;
        let (mut k, mut c) = (Vec6::zeros(), Vec6::zeros());
        for (j, rls) in self.translation.iter().enumerate() {
            k[j] = rls.theta[j] / s.length_scale;
            c[j] = rls.theta[j + 3] / s.rate_scale;
        }
        self.rotation_impedance(&mut k, &mut c);
        (k, c)
    }

    fn rotation_impedance(&self, k: &mut Vec6, c: &mut Vec6) {
        let s = &self.settings;
        for (i, rls) in self.rotation.iter().enumerate() {
            k[i + 3] = rls.theta[0] / s.length_scale;
            c[i + 3] = rls.theta[1] / s.rate_scale;
        }
    }

    pub fn estimate(&self) -> TorsoEstimate {
        let (stiffness, damping) = self.estimate_impedance();
        let mut excitation = Vec6::zeros();
        for (j, rls) in self.translation.iter().enumerate() {
            excitation[j] = rls.conditional_excitation(j, j + 3);
        }
        self.rotation_excitation(&mut excitation);
        TorsoEstimate::judged(
            stiffness,
            damping,
            Vec6::from(self.rest),
            excitation,
            self.in_contact(),
            self.settings.report_excitation,
        )
    }

    fn rotation_excitation(&self, excitation: &mut Vec6) {
        for (i, rls) in self.rotation.iter().enumerate() {
            excitation[i + 3] = rls.excitation(0, 1);
        }
    }
}

/// One tick's filtered data: the wrench, and the displacement and rate scaled.
#[derive(Clone, Copy, Debug, Default)]
struct Filtered {
    f: [f64; 6],
    d: [f64; 6],
    v: [f64; 6],
}

/// One RLS step on output y, forgetting only while the axis's own regressors `excited` (its
/// displacement's and its rate's indices in `phi`) are excited.
#[inline]
fn fit<const N: usize>(
    rls: &mut Rls<N>,
    phi: &SVector<f64, N>,
    y: f64,
    lambda: f64,
    excited: (usize, usize),
    min_excitation: f64,
) {
    rls.observe(phi, lambda);
    let ex = rls.excitation(excited.0, excited.1);
    rls.update(
        phi,
        &SVector::<f64, 1>::new(y),
        lambda,
        ex >= min_excitation,
    );
}

/// The torso at the machine's three rings (T11, T7, T4), identified together.
///
/// The rings press on levels the spine couples, so ring k's force also moves with the other
/// rings (F_k = K_kk x_k + sum K_kl x_l), and on the machine their motions are not independent:
/// ring k rides on the SGPs below it, each of which yields to the torso. Fitted on its own
/// motion alone, ring k's stiffness takes in its neighbours' (measured on the shipped patient:
/// T7's and T4's estimates near their pads' own stiffness, not the coupled one; mean +19 %).
/// So each ring's translations are fitted on its own displacement and rate and on the other two
/// rings' displacements and rates (18 regressors: the levels' damping couples them too), and
/// the estimate is K_kk: the ring's stiffness with the others held, which is what
/// `CoupledTorso::ring_impedance` gives. Rotations and the rest pose are each ring's own
/// ([`TorsoIdentifier`]). Every ring's pose, rate and wrench are in one frame ({H} on the
/// machine).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingsIdentifier {
    rings: [TorsoIdentifier; 3],
    /// Ring k's F_x, F_y, F_z on [d_k, v_k, d_others, v_others] (scaled), one covariance.
    translation: [MultiRls<18, 3>; 3],
    /// What the levels' inertia takes off each ring's fit at the probe's frequencies (zero
    /// unless given: [`RingsIdentifier::with_level_inertia`]).
    inertia: LevelInertia,
}

/// What the torso's levels' inertia takes off the impedance a ring's fit reads at the probe's
/// frequencies, per ring (T11, T7, T4) and axis: the static impedance (`ring_impedance`, the
/// truth an estimate is of) less the dynamic one at the axis's frequency
/// (`ring_dynamic_impedance`), from the host's model of the torso. A ring moving at f drags its
/// level's mass through the pads, and the force it reads is about K - m (2 pi f)^2 (on the
/// calibrated torso T4's y stiffness reads 28 % low at 3.25 Hz): the fit's coefficient of its
/// own motion, with the others held, is Re Z(i 2 pi f), which the model gives exactly. The
/// correction is the model's, so it is exact where the patient's levels are the model's, and
/// first order where the tissue's stiffness differs (the mass term it removes does not depend on
/// it); docs/model.md, "Torso identification".
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelInertia {
    /// Added to each ring's fitted stiffness on x, y, z (N/m); rotations 0.
    pub stiffness: [Vec6; 3],
    /// Added to each ring's fitted damping (N s/m).
    pub damping: [Vec6; 3],
}

impl LevelInertia {
    /// The correction for a probe moving ring k's axis j (x, y, z of {H}) at `frequency_hz[k][j]`
    /// (0: not probed, no correction), from `torso` (the host's model: its variation is left
    /// out) with the rings at rest. An error where the model has no impedance there.
    pub fn of_torso(
        torso: &crate::model::coupled_torso::CoupledTorso,
        frequency_hz: &[[f64; 3]; 3],
    ) -> Result<Self, String> {
        Self::of_torso_at(torso, &torso.ring_rest, frequency_hz)
    }

    /// [`LevelInertia::of_torso`] with the rings at `rings` (poses in {H}): the operating point
    /// the estimates are of (a hold's targets), where the pads in contact may not be the rest's.
    pub fn of_torso_at(
        torso: &crate::model::coupled_torso::CoupledTorso,
        rings: &[crate::model::pose::Pose; 3],
        frequency_hz: &[[f64; 3]; 3],
    ) -> Result<Self, String> {
        let mut nominal = torso.clone();
        nominal.variation = Default::default();
        nominal.time = 0.0;
        let rest = *rings;
        let mut out = Self::default();
        for (k, f) in frequency_hz.iter().enumerate() {
            if let Some(hz) = f.iter().find(|hz| !(hz.is_finite() && **hz >= 0.0)) {
                return Err(format!("probe frequency {hz} Hz must be finite and > 0"));
            }
            // One linearisation of the ring for its static and its three dynamic impedances.
            let ((ks, cs), at) = nominal.ring_impedances(k, &rest, f).ok_or_else(|| {
                format!("the torso has no impedance at ring {k}: its levels are not held there")
            })?;
            for (j, z) in at.iter().enumerate() {
                if f[j] == 0.0 {
                    continue;
                }
                let (kd, cd) = z.ok_or_else(|| {
                    format!("the torso has no impedance at ring {k} at {} Hz", f[j])
                })?;
                out.stiffness[k][j] = ks[(j, j)] - kd[(j, j)];
                out.damping[k][j] = cs[(j, j)] - cd[(j, j)];
            }
        }
        Ok(out)
    }
}

impl RingsIdentifier {
    pub fn new(settings: IdentifySettings) -> Result<Self, String> {
        Ok(Self {
            rings: [TorsoIdentifier::new(settings)?; 3],
            translation: [MultiRls::new(settings.p0); 3],
            inertia: LevelInertia::default(),
        })
    }

    /// This identifier with each ring's fit corrected by `inertia` (where the settings'
    /// `level_inertia` is on; otherwise unchanged).
    pub fn with_level_inertia(mut self, inertia: LevelInertia) -> Self {
        if self.settings().level_inertia {
            self.inertia = inertia;
        }
        self
    }

    pub fn settings(&self) -> IdentifySettings {
        self.rings[0].settings
    }

    /// Change the correction for the levels' inertia (where the settings' `level_inertia` is
    /// on): the rings' operating point moved. The fits are kept.
    pub fn set_level_inertia(&mut self, inertia: LevelInertia) {
        if self.settings().level_inertia {
            self.inertia = inertia;
        }
    }

    /// The correction for the levels' inertia this identifier applies (zero where none).
    pub fn level_inertia(&self) -> LevelInertia {
        self.inertia
    }

    /// One tick of the three rings (each ring's pose, rate and wrench as
    /// [`TorsoIdentifier::update`] takes them). A tick with a non-finite value anywhere is
    /// skipped. Nothing allocates.
    pub fn update(&mut self, chi: &[[f64; 6]; 3], rate: &[Vec6; 3], wrench: &[Vec6; 3], dt: f64) {
        let all_finite = (0..3).all(|k| {
            chi[k].iter().all(|v| v.is_finite())
                && rate[k].iter().all(|v| v.is_finite())
                && wrench[k].iter().all(|v| v.is_finite())
        });
        if !all_finite || dt.is_nan() || dt <= 0.0 {
            return;
        }
        // The rings' pads are strapped (their rest is the strapped pose): a ring's force rises
        // from zero with its motion, with no step for the high-pass to ring on, so contact only
        // gates the estimate here and starts no new fit. (Restarting it when the probe's force
        // first reached 0.5 N disturbed the band's stiffness: seed 18 of the band study's
        // breathing then ran a limb 0.17 mm into its stroke end at 1.37 s.)
        for (k, w) in wrench.iter().enumerate() {
            self.rings[k].track_contact(w, dt);
        }
        let mut x = [Filtered::default(); 3];
        for k in 0..3 {
            match self.rings[k].filtered(&chi[k], &rate[k], &wrench[k], dt) {
                Some(f) => x[k] = f,
                None => return,
            }
        }
        let s = self.settings();
        let lambda = (-dt / s.memory_s).exp();
        for k in 0..3 {
            // The other two rings: through the levels and the spine each moves ring k's force
            // (T4's with T11's too: leaving T11 out of T4's fit doubled its error).
            let (a, b) = (&x[(k + 1) % 3], &x[(k + 2) % 3]);
            let (d, v) = (&x[k].d, &x[k].v);
            let (da, va, db, vb) = (&a.d, &a.v, &b.d, &b.v);
            let phi = SVector::<f64, 18>::from([
                d[0], d[1], d[2], v[0], v[1], v[2], da[0], da[1], da[2], db[0], db[1], db[2],
                va[0], va[1], va[2], vb[0], vb[1], vb[2],
            ]);
            let rls = &mut self.translation[k];
            rls.observe(&phi, lambda);
            // Forget while every translation of the ring is excited (one covariance).
            let excited = (0..3).all(|j| rls.excitation(j, j + 3) >= s.min_excitation);
            let y = SVector::<f64, 3>::new(x[k].f[0], x[k].f[1], x[k].f[2]);
            rls.update(&phi, &y, lambda, excited);
            self.rings[k].fit_rotations(&x[k], lambda);
            let (kk, cc) = self.impedance(k);
            self.rings[k].update_rest(&chi[k], &rate[k], &wrench[k], dt, &kk, &cc);
        }
    }

    /// Ring k's diagonal stiffness and damping, in SI units.
    fn impedance(&self, k: usize) -> (Vec6, Vec6) {
        let s = self.settings();
        let (mut kk, mut cc) = (Vec6::zeros(), Vec6::zeros());
        let theta = &self.translation[k].theta;
        for j in 0..3 {
            kk[j] = theta[(j, j)] / s.length_scale + self.inertia.stiffness[k][j];
            cc[j] = theta[(j + 3, j)] / s.rate_scale + self.inertia.damping[k][j];
        }
        self.rings[k].rotation_impedance(&mut kk, &mut cc);
        (kk, cc)
    }

    /// Each ring's estimate (T11, T7, T4).
    pub fn estimate(&self) -> [TorsoEstimate; 3] {
        std::array::from_fn(|k| {
            let (stiffness, damping) = self.impedance(k);
            let mut excitation = Vec6::zeros();
            let given_others =
                self.translation[k].conditional_excitations([(0, 3), (1, 4), (2, 5)]);
            excitation
                .fixed_rows_mut::<3>(0)
                .copy_from_slice(&given_others);
            self.rings[k].rotation_excitation(&mut excitation);
            TorsoEstimate::judged(
                stiffness,
                damping,
                Vec6::from(self.rings[k].rest),
                excitation,
                self.rings[k].in_contact(),
                self.settings().report_excitation,
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    /// A torso of known k = 3000 N/m and c = 80 N s/m whose rest pose breathes 3 mm at 0.25 Hz,
    /// pressed by a probing motion, with uniform force noise of 1 N: the estimate recovers k
    /// and c, and the recursion equals the weighted least-squares solution on the same
    /// filtered data (the second formulation: the normal equations solved at once).
    #[test]
    fn rls_recovers_a_known_torso_and_equals_weighted_least_squares() {
        let (k, c, dt) = (3000.0, 80.0, 1e-3);
        let settings = IdentifySettings::default();
        let mut id = TorsoIdentifier::new(settings).unwrap();
        let mut state = 7u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let tau = std::f64::consts::TAU;
        let lambda = (-dt / settings.memory_s).exp();
        let mut filters = [HighPass::new(settings.highpass_hz, dt); 3];
        let (mut a, mut b) = (Matrix2::zeros(), Vector2::zeros());
        for i in 0..6000 {
            let t = i as f64 * dt;
            let x = 1e-3 * (tau * 1.5 * t).sin() + 0.5e-3 * (tau * 2.1 * t).sin() + 0.01;
            let v = 1e-3 * tau * 1.5 * (tau * 1.5 * t).cos()
                + 0.5e-3 * tau * 2.1 * (tau * 2.1 * t).cos();
            let rest = 3e-3 * (tau * 0.25 * t).sin();
            let f = k * (x - rest) + c * v + noise();
            let mut chi = [0.0; 6];
            chi[0] = x;
            let mut rate = Vec6::zeros();
            rate[0] = v;
            let mut w = Vec6::zeros();
            w[0] = f;
            id.update(&chi, &rate, &w, dt);
            if i == 0 {
                filters[0].settle(f);
                filters[1].settle(x);
                filters[2].settle(v);
            }
            let (fy, fx, fv) = (filters[0].step(f), filters[1].step(x), filters[2].step(v));
            let phi = Vector2::new(fx / settings.length_scale, fv / settings.rate_scale);
            a = a * lambda + phi * phi.transpose();
            b = b * lambda + phi * fy;
        }
        let e = id.estimate();
        assert!(
            (e.stiffness[0] / k - 1.0).abs() < 0.02,
            "k {}",
            e.stiffness[0]
        );
        assert!((e.damping[0] / c - 1.0).abs() < 0.1, "c {}", e.damping[0]);
        let wls = a.lu().solve(&b).unwrap();
        let k_wls = wls[0] / settings.length_scale;
        assert!(
            (e.stiffness[0] - k_wls).abs() < 1e-6 * k,
            "{} {k_wls}",
            e.stiffness[0]
        );
        // The excitation is that of a regressor of order one; an axis never moved has none
        // (given the others: the Schur complement's whisker of regularisation, 1e-12).
        assert!(
            e.excitation[0] > 0.05 && e.excitation[1] < 1e-9,
            "{:?}",
            e.excitation
        );
        // The rest pose follows the breathing (within a millimetre of where it is now).
        let now = 3e-3 * (tau * 0.25 * 5.999).sin();
        assert!(
            (e.rest[0] - now).abs() < 1e-3,
            "rest {} vs {now}",
            e.rest[0]
        );
    }
}
