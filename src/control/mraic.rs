//! Model reference adaptive impedance control (MRAIC), eqs 31-46.
//!
//! Control law (37): F_tau = M^ (chi_d_dd + A^ e_d + B^ e - c^) + C^ chi_d + G^ + F_m.
//! Reference model (35): em_dd + Am em_d + Bm em = 0, integrated by the controller from em(0).
//! Adaptation (41-44), with xi = e - em and omega = P1^T xi + P2^T xi_d:
//!   A^ = A^(0) + Qa (int omega e_d^T dt + omega e_d^T)
//!   B^ = B^(0) + Qb (int omega e^T dt + omega e^T)
//!   c^ = c^(0) - Qc (int omega dt + omega)
//! P1, P2 are set directly (as in the paper's runs) or taken from the solution P of the Lyapunov
//! equation P Ax + Ax^T P = -Q (eq 46, Ax of eq 40): P1 = P[0..6, 6..12], P2 = P[6..12, 6..12].

use super::lyapunov::solve_lyapunov;
use super::{
    ControlError, ControlInput, Controller, Diagnostics, ParamSpec, axis_of, check_range,
    computed_torque, diag_specs, tracking_error,
};
use crate::model::pose::{Mat6, Vec6};
use crate::model::sgp::Sgp;
use nalgebra::DMatrix;

/// How P1 and P2 of eq 44 are chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AdaptationWeights {
    /// P1 = diag(p1), P2 = diag(p2), as the paper sets them (0.001 I).
    Direct { p1: Vec6, p2: Vec6 },
    /// From eq 46 with Q = diag(q_xi, q_xi_d) (12x12).
    Lyapunov { q_xi: Vec6, q_xi_d: Vec6 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MraicGains {
    /// Reference model Am, Bm (diagonal).
    pub am: Vec6,
    pub bm: Vec6,
    /// A^(0), B^(0) (diagonal) and c^(0).
    pub a0: Vec6,
    pub b0: Vec6,
    pub c0: Vec6,
    /// Qa, Qb, Qc (diagonal).
    pub qa: Vec6,
    pub qb: Vec6,
    pub qc: Vec6,
    pub weights: AdaptationWeights,
    /// em(0), em_d(0).
    pub em0: Vec6,
    pub em_d0: Vec6,
}

const AM_RANGE: (f64, f64) = (1e-6, 1e6);
const BM_RANGE: (f64, f64) = (1e-6, 1e8);
const HAT_RANGE: (f64, f64) = (-1e8, 1e8);
const Q_RANGE: (f64, f64) = (0.0, 1e12);
const P_RANGE: (f64, f64) = (0.0, 1e6);
const EM_RANGE: (f64, f64) = (-1.0, 1.0);

impl MraicGains {
    /// The reference model must be stable (Am, Bm > 0 gives em -> 0), the adaptation gains
    /// non-negative, everything finite.
    pub fn validate(&self) -> Result<(), ControlError> {
        for k in 0..6 {
            check_range("am", self.am[k], AM_RANGE.0, AM_RANGE.1)?;
            check_range("bm", self.bm[k], BM_RANGE.0, BM_RANGE.1)?;
            check_range("a0", self.a0[k], HAT_RANGE.0, HAT_RANGE.1)?;
            check_range("b0", self.b0[k], HAT_RANGE.0, HAT_RANGE.1)?;
            check_range("c0", self.c0[k], HAT_RANGE.0, HAT_RANGE.1)?;
            check_range("qa", self.qa[k], Q_RANGE.0, Q_RANGE.1)?;
            check_range("qb", self.qb[k], Q_RANGE.0, Q_RANGE.1)?;
            check_range("qc", self.qc[k], Q_RANGE.0, Q_RANGE.1)?;
            check_range("em0", self.em0[k], EM_RANGE.0, EM_RANGE.1)?;
            check_range("em_d0", self.em_d0[k], -100.0, 100.0)?;
            match &self.weights {
                AdaptationWeights::Direct { p1, p2 } => {
                    check_range("p1", p1[k], P_RANGE.0, P_RANGE.1)?;
                    check_range("p2", p2[k], P_RANGE.0, P_RANGE.1)?;
                }
                AdaptationWeights::Lyapunov { q_xi, q_xi_d } => {
                    // Q must be positive definite.
                    check_range("q_xi", q_xi[k], 1e-12, 1e12)?;
                    check_range("q_xi_d", q_xi_d[k], 1e-12, 1e12)?;
                }
            }
        }
        Ok(())
    }

    /// P1 and P2 of eq 44.
    pub fn p1_p2(&self) -> Result<(Mat6, Mat6), ControlError> {
        match &self.weights {
            AdaptationWeights::Direct { p1, p2 } => {
                Ok((Mat6::from_diagonal(p1), Mat6::from_diagonal(p2)))
            }
            AdaptationWeights::Lyapunov { q_xi, q_xi_d } => {
                // Ax = [0 I; -Bm -Am]  (40)
                let mut ax = DMatrix::<f64>::zeros(12, 12);
                let mut q = DMatrix::<f64>::zeros(12, 12);
                for k in 0..6 {
                    ax[(k, 6 + k)] = 1.0;
                    ax[(6 + k, k)] = -self.bm[k];
                    ax[(6 + k, 6 + k)] = -self.am[k];
                    q[(k, k)] = q_xi[k];
                    q[(6 + k, 6 + k)] = q_xi_d[k];
                }
                let p = solve_lyapunov(&ax, &q).ok_or(ControlError::BadParameter {
                    name: "q".into(),
                    value: f64::NAN,
                    why: "the Lyapunov equation of eq 46 has no solution for this Am, Bm".into(),
                })?;
                let p1 = Mat6::from_fn(|i, j| p[(i, 6 + j)]);
                let p2 = Mat6::from_fn(|i, j| p[(6 + i, 6 + j)]);
                Ok((p1, p2))
            }
        }
    }
}

/// The controller's adaptation state.
#[derive(Clone, Copy, Debug, PartialEq)]
struct State {
    em: Vec6,
    em_d: Vec6,
    int_a: Mat6,
    int_b: Mat6,
    int_c: Vec6,
    a_hat: Mat6,
    b_hat: Mat6,
    c_hat: Vec6,
}

pub struct MraicController {
    model: Sgp,
    gains: MraicGains,
    p1t: Mat6,
    p2t: Mat6,
    state: State,
}

impl MraicController {
    pub fn new(model: Sgp, gains: MraicGains) -> Result<Self, ControlError> {
        gains.validate()?;
        let (p1, p2) = gains.p1_p2()?;
        let mut c = Self {
            model,
            gains,
            p1t: p1.transpose(),
            p2t: p2.transpose(),
            state: initial_state(&gains),
        };
        c.reset();
        Ok(c)
    }

    pub fn gains(&self) -> &MraicGains {
        &self.gains
    }

    /// The full A^ and B^ matrices.
    pub fn a_hat(&self) -> &Mat6 {
        &self.state.a_hat
    }
    pub fn b_hat(&self) -> &Mat6 {
        &self.state.b_hat
    }

    fn set_gains(&mut self, gains: MraicGains) -> Result<(), ControlError> {
        gains.validate()?;
        let (p1, p2) = gains.p1_p2()?;
        self.gains = gains;
        self.p1t = p1.transpose();
        self.p2t = p2.transpose();
        self.reset();
        Ok(())
    }
}

fn initial_state(g: &MraicGains) -> State {
    State {
        em: g.em0,
        em_d: g.em_d0,
        int_a: Mat6::zeros(),
        int_b: Mat6::zeros(),
        int_c: Vec6::zeros(),
        a_hat: Mat6::from_diagonal(&g.a0),
        b_hat: Mat6::from_diagonal(&g.b0),
        c_hat: g.c0,
    }
}

/// diag(d) + diag(q) m, without forming the diagonal matrices.
#[inline]
fn diag_plus_scaled_rows(d: &Vec6, q: &Vec6, m: &Mat6) -> Mat6 {
    let mut out = *m;
    for i in 0..6 {
        for j in 0..6 {
            out[(i, j)] *= q[i];
        }
        out[(i, i)] += d[i];
    }
    out
}

/// One RK4 step of the reference model em_dd = -Am em_d - Bm em (35), per axis.
fn reference_step(am: &Vec6, bm: &Vec6, em: &Vec6, em_d: &Vec6, h: f64) -> (Vec6, Vec6) {
    let f = |x: &Vec6, v: &Vec6| -> Vec6 { -am.component_mul(v) - bm.component_mul(x) };
    let (k1x, k1v) = (*em_d, f(em, em_d));
    let (x2, v2) = (em + k1x * (0.5 * h), em_d + k1v * (0.5 * h));
    let (k2x, k2v) = (v2, f(&x2, &v2));
    let (x3, v3) = (em + k2x * (0.5 * h), em_d + k2v * (0.5 * h));
    let (k3x, k3v) = (v3, f(&x3, &v3));
    let (x4, v4) = (em + k3x * h, em_d + k3v * h);
    let (k4x, k4v) = (v4, f(&x4, &v4));
    (
        em + (k1x + (k2x + k3x) * 2.0 + k4x) * (h / 6.0),
        em_d + (k1v + (k2v + k3v) * 2.0 + k4v) * (h / 6.0),
    )
}

/// MRAIC in the registry: the run's reference model and adaptation gains.
pub const ENTRY: super::registry::ControllerEntry = super::registry::ControllerEntry {
    name: "mraic",
    label: "MRAIC",
    about: "model reference adaptive impedance control, eqs 31-46",
    build: |model, presets| Ok(Box::new(MraicController::new(model, presets.mraic)?)),
    coupled_form: Some("mraic-coupled"),
    rings_form: None,
    machine_rings_only: false,
    identifies: false,
};

impl Controller for MraicController {
    fn name(&self) -> &'static str {
        "mraic"
    }

    fn reset(&mut self) {
        self.state = initial_state(&self.gains);
    }

    fn step(&mut self, input: &ControlInput) -> Result<[f64; 6], ControlError> {
        let (e, e_d) = tracking_error(input.desired, input.pose, input.twist);
        let g = &self.gains;
        let s = &mut self.state;
        let xi = e - s.em;
        let xi_d = e_d - s.em_d;
        let omega = self.p1t * xi + self.p2t * xi_d; // (44)
        let (w_ed, w_e) = (omega * e_d.transpose(), omega * e.transpose());
        s.int_a += w_ed * input.dt;
        s.int_b += w_e * input.dt;
        s.int_c += omega * input.dt;
        s.a_hat = diag_plus_scaled_rows(&g.a0, &g.qa, &(s.int_a + w_ed)); // (41)
        s.b_hat = diag_plus_scaled_rows(&g.b0, &g.qb, &(s.int_b + w_e)); // (42)
        s.c_hat = g.c0 - g.qc.component_mul(&(s.int_c + omega)); // (43)
        if !(s
            .a_hat
            .iter()
            .chain(s.b_hat.iter())
            .chain(s.c_hat.iter())
            .all(|v| v.is_finite()))
        {
            return Err(ControlError::Diverged {
                what: "A^, B^ or c^",
            });
        }
        // chi_d_dd + A^ e_d + B^ e - c^  (37)
        let a = input.desired.accel.to_vector() + s.a_hat * e_d + s.b_hat * e - s.c_hat;
        let tau = computed_torque(&self.model, input.pose, input.twist, &a, input.wrench)?;
        let (em, em_d) = reference_step(&g.am, &g.bm, &s.em, &s.em_d, input.dt);
        s.em = em;
        s.em_d = em_d;
        Ok(tau)
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            em: self.state.em,
            a_hat: self.state.a_hat.diagonal(),
            b_hat: self.state.b_hat.diagonal(),
            c_hat: self.state.c_hat,
            ..Diagnostics::default()
        }
    }

    fn parameters(&self) -> Vec<ParamSpec> {
        let g = &self.gains;
        let mut out = Vec::new();
        diag_specs(&mut out, "am", "1/s", &g.am, AM_RANGE.0, AM_RANGE.1);
        diag_specs(&mut out, "bm", "1/s^2", &g.bm, BM_RANGE.0, BM_RANGE.1);
        diag_specs(&mut out, "a0", "1/s", &g.a0, HAT_RANGE.0, HAT_RANGE.1);
        diag_specs(&mut out, "b0", "1/s^2", &g.b0, HAT_RANGE.0, HAT_RANGE.1);
        diag_specs(
            &mut out,
            "c0",
            "m/s^2 | rad/s^2",
            &g.c0,
            HAT_RANGE.0,
            HAT_RANGE.1,
        );
        diag_specs(&mut out, "qa", "", &g.qa, Q_RANGE.0, Q_RANGE.1);
        diag_specs(&mut out, "qb", "", &g.qb, Q_RANGE.0, Q_RANGE.1);
        diag_specs(&mut out, "qc", "", &g.qc, Q_RANGE.0, Q_RANGE.1);
        if let AdaptationWeights::Direct { p1, p2 } = &g.weights {
            diag_specs(&mut out, "p1", "", p1, P_RANGE.0, P_RANGE.1);
            diag_specs(&mut out, "p2", "", p2, P_RANGE.0, P_RANGE.1);
        }
        out
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), ControlError> {
        let mut g = self.gains;
        let slot: Option<&mut f64> = [
            ("am", &mut g.am),
            ("bm", &mut g.bm),
            ("a0", &mut g.a0),
            ("b0", &mut g.b0),
            ("c0", &mut g.c0),
            ("qa", &mut g.qa),
            ("qb", &mut g.qb),
            ("qc", &mut g.qc),
        ]
        .into_iter()
        .find_map(|(prefix, v)| axis_of(name, prefix).map(|k| &mut v[k]));
        let slot = match (slot, &mut g.weights) {
            (Some(s), _) => s,
            (None, AdaptationWeights::Direct { p1, p2 }) => {
                if let Some(k) = axis_of(name, "p1") {
                    &mut p1[k]
                } else if let Some(k) = axis_of(name, "p2") {
                    &mut p2[k]
                } else {
                    return Err(unknown(name, value));
                }
            }
            (None, _) => return Err(unknown(name, value)),
        };
        *slot = value;
        self.set_gains(g)
    }
}

fn unknown(name: &str, value: f64) -> ControlError {
    ControlError::BadParameter {
        name: name.into(),
        value,
        why: "unknown parameter of mraic".into(),
    }
}
