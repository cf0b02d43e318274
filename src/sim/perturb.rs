//! The controller's model of the SGP: the true model with every kinematic and inertial
//! parameter scaled by (1 + f u), u uniform in [-1, 1) from a seeded generator (the paper
//! perturbs by 30 %), or, in the systematic form, every one by (1 + f): every mass 30 % heavier,
//! every joint coordinate 30 % farther out. Kinematic: the 36 joint coordinates of a_i and b_i. Inertial: m_p, the
//! three moments of I_p, m1, m2, c1, c2 and the six limb moments. Gravity, actuator limits and the
//! modelling choices are not perturbed.

use super::noise::SplitMix64;
use crate::model::sgp::Sgp;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    /// Fraction f for the joint coordinates (0.3 = 30 %).
    pub kinematic: f64,
    /// Fraction f for masses, centres of mass and inertias.
    pub inertial: f64,
    pub seed: u64,
    pub form: PerturbationForm,
}

/// How the fractions apply.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PerturbationForm {
    /// Each parameter by its own (1 + f u), u uniform in [-1, 1) (the paper's).
    #[default]
    Symmetric,
    /// Every parameter of a kind by the same (1 + f); f may be negative (every mass 30 %
    /// lighter).
    Systematic,
}

/// The forms by their names in files and on the command line.
pub const PERTURBATION_FORMS: [(&str, PerturbationForm); 2] = [
    ("symmetric", PerturbationForm::Symmetric),
    ("systematic", PerturbationForm::Systematic),
];

impl Perturbation {
    pub fn none() -> Self {
        Self {
            kinematic: 0.0,
            inertial: 0.0,
            seed: 0,
            form: PerturbationForm::Symmetric,
        }
    }
}

/// The perturbed model. Symmetric fractions must lie in [0, 1), systematic ones in (-1, 1), so
/// that no mass changes sign.
pub fn perturb_model(true_model: &Sgp, p: &Perturbation) -> Result<Sgp, String> {
    for (name, f) in [("kinematic", p.kinematic), ("inertial", p.inertial)] {
        let ok = match p.form {
            PerturbationForm::Symmetric => (0.0..1.0).contains(&f),
            PerturbationForm::Systematic => f > -1.0 && f < 1.0,
        };
        if !(f.is_finite() && ok) {
            let range = match p.form {
                PerturbationForm::Symmetric => "[0, 1)",
                PerturbationForm::Systematic => "(-1, 1) in the systematic form",
            };
            return Err(format!("{name} perturbation must be in {range}, got {f}"));
        }
    }
    let mut rng = SplitMix64::new(p.seed ^ 0x5EED_0F5C_0110_0000);
    let form = p.form;
    let mut scale = |x: &mut f64, f: f64| {
        *x *= match form {
            PerturbationForm::Symmetric => 1.0 + f * rng.symmetric(),
            PerturbationForm::Systematic => 1.0 + f,
        }
    };
    let mut m = true_model.clone();
    for i in 0..6 {
        for k in 0..3 {
            scale(&mut m.base_joints[i][k], p.kinematic);
            scale(&mut m.platform_joints[i][k], p.kinematic);
        }
    }
    let f = p.inertial;
    scale(&mut m.platform_mass, f);
    for k in 0..3 {
        scale(&mut m.platform_inertia[(k, k)], f);
        scale(&mut m.limb.cylinder_inertia[k], f);
        scale(&mut m.limb.piston_inertia[k], f);
    }
    scale(&mut m.limb.cylinder_mass, f);
    scale(&mut m.limb.piston_mass, f);
    scale(&mut m.limb.cylinder_com, f);
    scale(&mut m.limb.piston_com, f);
    m.name = format!(
        "{} (controller's model, {:.0} % / {:.0} %{}, seed {})",
        m.name,
        p.kinematic * 100.0,
        p.inertial * 100.0,
        if p.form == PerturbationForm::Systematic {
            " systematic"
        } else {
            ""
        },
        p.seed
    );
    m.validate().map_err(|e| e.to_string())?;
    Ok(m)
}
