//! Variable impedance from the identified torso (the paper's future work; docs/model.md
//! "Variable impedance").
//!
//! IC's law (eq 24), whose desired stiffness Kd on each translational axis follows the torso
//! identified online ([`super::identify`]) so that the corrective force stays in a band: with
//! the ring's impedance Kd in series with the torso's k^, a desired penetration D (the desired
//! pose less the identified rest pose) carries F = Kd k^ / (Kd + k^) D at rest, so the band's
//! middle F* asks for Kd = F* k^ / (k^ |D| - F*), clamped to [kd_min, kd_max], on the axes
//! that press (|D| > 1 mm; F* shared among them by |D_j| / |D|). Cd keeps its damping ratio,
//! Cd = 2 zeta sqrt(Kd Md).
//!
//! Passivity while Kd varies: an energy tank (Ferraguti, Secchi and Fantuzzi, "A tank-based
//! approach to impedance control with variable stiffness", ICRA 2013). Raising the stiffness
//! by dK with a tracking error e injects dK e^2 / 2 into the virtual spring: it is drawn from
//! the tank, and refused (Kd held) when the tank would fall below its floor. Lowering it gives
//! the energy back. The damping's dissipation Cd e_d^2 dt refills the tank up to its cap. So
//! the virtual spring's energy never comes from nothing: the tank's level plus what was
//! injected always equals its start plus what the damping dissipated into it (less what the cap
//! threw away), whatever the identification does.

use super::identify::{IdentifySettings, TorsoEstimate, TorsoIdentifier};
use super::impedance::{ImpedanceController, ImpedanceGains};
use super::{ControlError, ControlInput, Controller, Diagnostics, ParamSpec, axis_of};
use crate::model::sgp::Sgp;

/// The band, the stiffness range and the tank.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VariableImpedanceGains {
    /// Md, and Cd, Kd to start from.
    pub base: ImpedanceGains,
    /// The corrective force's band on the ring (N).
    pub band_lo_n: f64,
    pub band_hi_n: f64,
    /// The stiffness Kd may take on a translational axis (N/m).
    pub kd_min: f64,
    pub kd_max: f64,
    /// The damping ratio Cd keeps while Kd varies.
    pub zeta: f64,
    /// The tank (J): its start, its floor and its cap.
    pub tank_initial_j: f64,
    pub tank_min_j: f64,
    pub tank_max_j: f64,
}

impl VariableImpedanceGains {
    /// Run B's IC gains to start from, the band 20 to 40 N, Kd in [2000, 80000] N/m.
    pub fn default_for(base: ImpedanceGains) -> Self {
        Self {
            base,
            band_lo_n: 20.0,
            band_hi_n: 40.0,
            kd_min: 2000.0,
            kd_max: 80000.0,
            zeta: 1.0,
            tank_initial_j: 0.05,
            tank_min_j: 0.001,
            tank_max_j: 0.1,
        }
    }

    /// The band's, the stiffness range's and the tank's parameters (the starting impedance's
    /// are [`ImpedanceGains::specs`]).
    pub fn band_specs(&self) -> Vec<ParamSpec> {
        [
            ("band_lo_n", "N", self.band_lo_n, 0.0, 70.0),
            ("band_hi_n", "N", self.band_hi_n, 0.0, 70.0),
            ("kd_min", "N/m", self.kd_min, 1.0, 1e6),
            ("kd_max", "N/m", self.kd_max, 1.0, 1e6),
            ("zeta", "", self.zeta, 0.0, 10.0),
            ("tank_max_j", "J", self.tank_max_j, 0.0, 10.0),
        ]
        .into_iter()
        .map(|(name, unit, value, min, max)| ParamSpec {
            name: name.into(),
            unit,
            value,
            min,
            max,
        })
        .collect()
    }

    /// Set one of [`Self::band_specs`] by name, the whole checked (the tank's start and floor
    /// kept under its cap); None where the name is not one of them.
    pub fn set_band(&mut self, name: &str, value: f64) -> Option<Result<(), ControlError>> {
        let mut g = *self;
        let slot = match name {
            "band_lo_n" => &mut g.band_lo_n,
            "band_hi_n" => &mut g.band_hi_n,
            "kd_min" => &mut g.kd_min,
            "kd_max" => &mut g.kd_max,
            "zeta" => &mut g.zeta,
            "tank_max_j" => &mut g.tank_max_j,
            _ => return None,
        };
        *slot = value;
        g.tank_initial_j = g.tank_initial_j.min(g.tank_max_j);
        g.tank_min_j = g.tank_min_j.min(g.tank_initial_j);
        Some(g.validate().map(|()| *self = g))
    }

    pub fn validate(&self) -> Result<(), ControlError> {
        self.base.validate()?;
        let bad = |name: &'static str, value: f64, why: &'static str| ControlError::BadParameter {
            name: name.into(),
            value,
            why: why.into(),
        };
        let all = [
            ("band_lo_n", self.band_lo_n),
            ("band_hi_n", self.band_hi_n),
            ("kd_min", self.kd_min),
            ("kd_max", self.kd_max),
            ("zeta", self.zeta),
            ("tank_initial_j", self.tank_initial_j),
            ("tank_min_j", self.tank_min_j),
            ("tank_max_j", self.tank_max_j),
        ];
        for (n, v) in all {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(n, v, "must be finite and >= 0"));
            }
        }
        if !(self.band_lo_n < self.band_hi_n && self.band_hi_n <= 70.0) {
            return Err(bad(
                "band_hi_n",
                self.band_hi_n,
                "the band needs lo < hi <= 70 N (the pad limit)",
            ));
        }
        if !(self.kd_min > 0.0 && self.kd_min < self.kd_max) {
            return Err(bad("kd_max", self.kd_max, "needs 0 < kd_min < kd_max"));
        }
        if !(self.tank_min_j <= self.tank_initial_j && self.tank_initial_j <= self.tank_max_j) {
            return Err(bad(
                "tank_initial_j",
                self.tank_initial_j,
                "needs tank_min_j <= tank_initial_j <= tank_max_j",
            ));
        }
        Ok(())
    }
}

/// The identification's settings refused, as a controller's parameter error.
pub(crate) fn identification_error(why: String) -> ControlError {
    ControlError::BadParameter {
        name: "identification".into(),
        value: f64::NAN,
        why,
    }
}

/// The tank's ledger, for the passivity check.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TankLedger {
    /// Energy injected into the virtual spring by raising Kd (J), and given back by lowering.
    pub injected_j: f64,
    pub returned_j: f64,
    /// Energy the damping dissipated into the tank, and what the cap threw away (J).
    pub recovered_j: f64,
    pub spilled_j: f64,
    /// Stiffness increases refused for want of energy.
    pub refusals: u64,
    /// Energy a safety floor's rise put into the virtual spring beyond what the tank could pay
    /// (J; the machine's stroke floor, `Tank::force`): where this is above 0 the controller was
    /// not passive, and by this much. 0 on SGP2's controller, which has no such floor.
    pub forced_j: f64,
    /// Rises forced so.
    pub forced: u64,
}

/// The energy tank (Ferraguti, Secchi and Fantuzzi 2013): its level and its ledger.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tank {
    pub level_j: f64,
    pub ledger: TankLedger,
}

impl Tank {
    pub fn new(gains: &VariableImpedanceGains) -> Self {
        Self {
            level_j: gains.tank_initial_j,
            ledger: TankLedger::default(),
        }
    }

    /// The damping's dissipation (J) into the tank, up to its cap.
    pub fn refill(&mut self, dissipated_j: f64, gains: &VariableImpedanceGains) {
        let room = (gains.tank_max_j - self.level_j).max(0.0);
        self.level_j += dissipated_j.min(room);
        self.ledger.recovered_j += dissipated_j.min(room);
        self.ledger.spilled_j += (dissipated_j - room).max(0.0);
    }

    /// Pay for a change of one axis's stiffness from `kd` to `want` with tracking error `e`
    /// (the virtual spring's energy changes by (want - kd) e^2 / 2): a rise is drawn from the
    /// tank, or refused (false) where the tank would fall below its floor; a fall gives the
    /// energy back (what the cap cannot hold is spilled).
    pub fn pay(&mut self, kd: f64, want: f64, e: f64, gains: &VariableImpedanceGains) -> bool {
        let cost = 0.5 * (want - kd) * e * e;
        if cost > 0.0 {
            if self.level_j - cost < gains.tank_min_j {
                self.ledger.refusals += 1;
                return false;
            }
            self.level_j -= cost;
            self.ledger.injected_j += cost;
        } else {
            let back = (-cost).min((gains.tank_max_j - self.level_j).max(0.0));
            self.level_j += back;
            self.ledger.returned_j += back;
            self.ledger.spilled_j += -cost - back;
        }
        true
    }
}

impl Tank {
    /// A rise of one axis's stiffness from `kd` to `want` that safety requires (it is not
    /// refused): paid from the tank down to its floor, and what the tank could not pay booked
    /// as forced.
    pub fn force(&mut self, kd: f64, want: f64, e: f64, gains: &VariableImpedanceGains) {
        let cost = (0.5 * (want - kd) * e * e).max(0.0);
        let paid = cost.min((self.level_j - gains.tank_min_j).max(0.0));
        self.level_j -= paid;
        self.ledger.injected_j += paid;
        self.ledger.forced_j += cost - paid;
        self.ledger.forced += u64::from(cost > paid);
    }
}

/// The band's stiffness on each translational axis (None: keep it): with the ring's Kd in
/// series with the torso's k^, a desired penetration D = desired - rest carries
/// F = Kd k^ / (Kd + k^) D at rest, so the band's middle F* (shared among the pressing axes by
/// |D_j| / |D|) asks for Kd = F* k^ / (k^ |D_j| - F*), clamped to [kd_min, kd_max]. An axis
/// shares the band where |D_j| > 1 mm and its k^ reaches `min_axis_stiffness` (where that is
/// above 0: an axis along which the torso gives next to nothing, as the spine's on
/// a machine ring, would take the band's whole share); it gets a stiffness only where its
/// estimate is one (`TorsoEstimate::identified`: in contact, excited, positive).
pub fn band_stiffness(
    gains: &VariableImpedanceGains,
    estimate: &TorsoEstimate,
    desired: &[f64; 3],
    min_axis_stiffness: f64,
) -> [Option<f64>; 3] {
    let e = estimate;
    let d: [f64; 3] = std::array::from_fn(|j| desired[j] - e.rest[j]);
    // The axes that share the band: they press, and (where a floor is given) the torso is
    // stiff enough along them to count.
    let pressing: [bool; 3] = std::array::from_fn(|j| {
        d[j].abs() > 1e-3
            && (min_axis_stiffness <= 0.0
                || e.stiffness_of(j).is_some_and(|k| k >= min_axis_stiffness))
    });
    let norm = (0..3)
        .filter(|&j| pressing[j])
        .map(|j| d[j] * d[j])
        .sum::<f64>()
        .sqrt();
    let target = 0.5 * (gains.band_lo_n + gains.band_hi_n);
    std::array::from_fn(|j| {
        let k = e.stiffness[j];
        if !pressing[j] || !e.identified(j) || norm <= 0.0 {
            return None;
        }
        let f = target * d[j].abs() / norm;
        let need = k * d[j].abs() - f;
        let kd = if need > 0.0 {
            f * k / need
        } else {
            gains.kd_max
        };
        Some(kd.clamp(gains.kd_min, gains.kd_max))
    })
}

pub struct VariableImpedanceController {
    inner: ImpedanceController,
    pub gains: VariableImpedanceGains,
    identifier: TorsoIdentifier,
    tank: Tank,
    estimate: TorsoEstimate,
}

impl VariableImpedanceController {
    pub fn new(
        model: Sgp,
        gains: VariableImpedanceGains,
        identify: IdentifySettings,
    ) -> Result<Self, ControlError> {
        gains.validate()?;
        let identifier = TorsoIdentifier::new(identify).map_err(identification_error)?;
        Ok(Self {
            inner: ImpedanceController::new(model, gains.base)?,
            gains,
            identifier,
            tank: Tank::new(&gains),
            estimate: TorsoEstimate::default(),
        })
    }

    /// The tank's level (J).
    pub fn tank_energy(&self) -> f64 {
        self.tank.level_j
    }

    pub fn ledger(&self) -> TankLedger {
        self.tank.ledger
    }

    /// The stiffness and damping in use.
    pub fn impedance(&self) -> ImpedanceGains {
        self.inner.gains
    }

    pub fn estimate(&self) -> TorsoEstimate {
        self.estimate
    }

    /// The stiffness the band asks for on each translational axis (None: keep it).
    fn wanted(&self, input: &ControlInput) -> [Option<f64>; 3] {
        let chi = &input.desired.chi;
        band_stiffness(&self.gains, &self.estimate, &[chi[0], chi[1], chi[2]], 0.0)
    }
}

/// VIC in the registry: starts from the run's desired impedance, identifies with the run's
/// settings. On the machine it is the rings' variable impedance (`ring_impedance`).
pub const ENTRY: super::registry::ControllerEntry = super::registry::ControllerEntry {
    name: "vic",
    label: "VIC",
    about: "variable impedance from the identified torso, with an energy tank (give the probe)",
    build: |model, presets| {
        Ok(Box::new(VariableImpedanceController::new(
            model,
            VariableImpedanceGains::default_for(presets.impedance),
            presets.identify,
        )?))
    },
    coupled_form: None,
    rings_form: None,
    machine_rings_only: true,
    identifies: true,
};

impl Controller for VariableImpedanceController {
    fn name(&self) -> &'static str {
        "vic"
    }

    fn reset(&mut self) {
        self.inner.gains = self.gains.base;
        self.identifier.reset();
        self.tank = Tank::new(&self.gains);
        self.estimate = TorsoEstimate::default();
        self.inner.reset();
    }

    fn step(&mut self, input: &ControlInput) -> Result<[f64; 6], ControlError> {
        let g = self.gains;
        self.identifier.update(
            &input.pose.to_xyz_angles(),
            &input.twist.to_vector(),
            input.wrench,
            input.dt,
        );
        self.estimate = self.identifier.estimate();
        let (e, e_d) = super::tracking_error(input.desired, input.pose, input.twist);
        let wanted = self.wanted(input);
        for (j, want) in wanted.iter().enumerate() {
            let kd = &mut self.inner.gains.kd[j];
            // The damping's dissipation refills the tank, up to its cap.
            self.tank
                .refill(self.inner.gains.cd[j] * e_d[j] * e_d[j] * input.dt, &g);
            let Some(want) = *want else { continue };
            if !self.tank.pay(*kd, want, e[j], &g) {
                continue;
            }
            *kd = want;
            let md = self.inner.gains.md[j];
            self.inner.gains.cd[j] = 2.0 * g.zeta * (want * md).sqrt();
        }
        self.inner.step(input)
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            tank_j: self.tank.level_j,
            ..self.inner.diagnostics()
        }
    }

    fn parameters(&self) -> Vec<ParamSpec> {
        let mut out = self.inner.parameters();
        out.extend(self.gains.band_specs());
        out
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), ControlError> {
        match self.gains.set_band(name, value) {
            Some(r) => r,
            None => {
                // md, cd, kd: the starting impedance.
                self.inner.set_parameter(name, value)?;
                for (prefix, v) in [
                    ("md", &mut self.gains.base.md),
                    ("cd", &mut self.gains.base.cd),
                    ("kd", &mut self.gains.base.kd),
                ] {
                    if let Some(k) = axis_of(name, prefix) {
                        v[k] = value;
                    }
                }
                Ok(())
            }
        }
    }
}
