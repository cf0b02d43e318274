//! The torso as the platform's environment, eq 18:
//! F_e = K_e (chi - chi_e) + C_e (chi_d - chi_e_d) + M_e (chi_dd - chi_e_dd),
//! built from one-dimensional mass-spring-dampers at contact points on the moving ring.
//!
//! Each element j sits at a point c_j of the ring (given in {B}) and acts along a direction n_j
//! that is fixed in {A} at the rest pose chi_e (n_j = R_e n_j^B). Its deflection is
//! delta_j = n_j . (P_j - P_j,e) with P_j = p + R c_j, and the ring pushes the torso with
//! f_j = (k_j delta_j + c_j delta_j_dot + m_j delta_j_dd) n_j at P_j. The tissue rests
//! (chi_e_d = chi_e_dd = 0). Two forms ship as files (`crate::io::torso_toml`):
//! - assets/torso/sagittal.toml: the single equivalent spring of the paper's section 5.1 at O_B
//!   along the ring's x axis at rest (k 3866.5 N/m, c 100 N s/m, m 0.27 kg);
//! - assets/torso/six_pads.toml: six elements where the force sensors touch the torso.
//!
//! The torso may change over a session ([`TorsoVariation`], the paper's open problem): its
//! stiffness steps (the patient tenses) or drifts, and its rest pose moves with the breathing of
//! the ribcage. The time is the caller's ([`Torso::time`], set by the plant each step).

use super::pose::{Accel, Mat6, Pose, Twist, Vec3, Vec6};

/// One mass-spring-damper of tissue under a force-sensor pad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactElement {
    /// c_j, the contact point in {B} (m).
    pub point: Vec3,
    /// n_j^B, unit direction in {B} at rest along which the ring pushes the torso.
    pub direction: Vec3,
    /// k_j (N/m).
    pub stiffness: f64,
    /// c_j (N s/m).
    pub damping: f64,
    /// m_j, tissue mass moving with the pad (kg).
    pub mass: f64,
}

/// The torso model: a set of contact elements and the rest pose chi_e (the platform's pose at
/// the start of a run), how it changes over time, and the time it is at.
#[derive(Clone, Debug, PartialEq)]
pub struct Torso {
    pub elements: Vec<ContactElement>,
    pub rest: Pose,
    pub variation: TorsoVariation,
    /// The time the torso is at (s), for its variation; 0 for a constant torso.
    pub time: f64,
}

/// The patient tenses: every stiffness rises by `fraction` (0.5: +50 %) from `at_s`, over
/// `rise_s` (a half-cosine ramp, so the force stays smooth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessStep {
    pub at_s: f64,
    pub fraction: f64,
    pub rise_s: f64,
}

/// The breathing of the ribcage: the rest pose's position moves by
/// `amplitude_m sin(2 pi frequency_hz t)` along the unit `direction` (in {A}).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Breathing {
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    pub direction: Vec3,
}

/// How a torso changes over time; the default is a constant torso.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TorsoVariation {
    pub step: Option<StiffnessStep>,
    /// Every stiffness changes by this fraction per minute (a slow drift; linear).
    pub drift_per_min: f64,
    pub breathing: Option<Breathing>,
}

impl TorsoVariation {
    /// The factor on every stiffness at time t.
    pub fn stiffness_factor(&self, t: f64) -> f64 {
        let mut f = 1.0 + self.drift_per_min * t / 60.0;
        if let Some(s) = &self.step {
            let u = if s.rise_s <= 0.0 {
                f64::from(u8::from(t >= s.at_s))
            } else {
                ((t - s.at_s) / s.rise_s).clamp(0.0, 1.0)
            };
            f *= 1.0 + s.fraction * 0.5 * (1.0 - (std::f64::consts::PI * u).cos());
        }
        f.max(0.0)
    }

    /// The rest pose's displacement and its velocity at time t (breathing).
    pub fn rest_motion(&self, t: f64) -> (Vec3, Vec3) {
        match &self.breathing {
            Some(b) => {
                let w = 2.0 * std::f64::consts::PI * b.frequency_hz;
                (
                    b.direction * (b.amplitude_m * (w * t).sin()),
                    b.direction * (b.amplitude_m * w * (w * t).cos()),
                )
            }
            None => (Vec3::zeros(), Vec3::zeros()),
        }
    }

    pub fn is_constant(&self) -> bool {
        *self == Self::default()
    }
}

/// An environment's wrench split as F_e = M_e chi_dd + f (for the torso,
/// M_e = sum m_j w_j w_j^T, w_j = [n_j; (R c_j) x n_j]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvironmentTerms {
    pub mass: Mat6,
    pub force: Vec6,
}

struct ElementKinematics {
    w: Vec6,
    delta: f64,
    rate: f64,
    bias: f64,
}

/// Per-element state, for the scene and the sensor models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementState {
    pub deflection: f64,
    pub rate: f64,
    /// Force magnitude along n_j (N), positive pushing into the torso.
    pub force: f64,
}

impl Torso {
    /// No environment (free motion).
    pub fn none(rest: Pose) -> Self {
        Self::new(Vec::new(), rest)
    }

    /// A constant torso of `elements` at `rest`.
    pub fn new(elements: Vec<ContactElement>, rest: Pose) -> Self {
        Self {
            elements,
            rest,
            variation: TorsoVariation::default(),
            time: 0.0,
        }
    }

    /// Each element's stiffness now (its own times the variation's factor).
    #[inline]
    fn stiffness_of(&self, e: &ContactElement) -> f64 {
        if self.variation.is_constant() {
            e.stiffness
        } else {
            e.stiffness * self.variation.stiffness_factor(self.time)
        }
    }

    /// Deflection, rate and force of element j at a state (acceleration term included).
    pub fn element_state(
        &self,
        j: usize,
        pose: &Pose,
        twist: &Twist,
        accel: &Accel,
    ) -> ElementState {
        let e = &self.elements[j];
        let k = self.kinematics(e, pose, twist);
        let delta_dd = k.w.dot(&accel.to_vector()) + k.bias;
        ElementState {
            deflection: k.delta,
            rate: k.rate,
            force: self.stiffness_of(e) * k.delta + e.damping * k.rate + e.mass * delta_dd,
        }
    }

    /// Element j's unit wrench w, deflection, rate, and the velocity part of its acceleration:
    /// delta_dd = w . chi_dd + bias, bias = n . (omega x (omega x R c_j)). A breathing rest
    /// pose b(t) moves the rest point: delta = n . (P - P_e - b), rate less n . b_dot (its
    /// acceleration, (2 pi f)^2 b, a few mm/s^2 on grams of tissue, is left out).
    #[inline]
    fn kinematics(&self, e: &ContactElement, pose: &Pose, twist: &Twist) -> ElementKinematics {
        let n = self.rest.rotation * e.direction;
        let arm = pose.rotation * e.point;
        let (b, b_dot) = self.variation.rest_motion(self.time);
        let rest_point = self.rest.transform_point(&e.point) + b;
        let delta = n.dot(&(pose.position + arm - rest_point));
        let m = arm.cross(&n);
        let w = Vec6::new(n.x, n.y, n.z, m.x, m.y, m.z);
        ElementKinematics {
            w,
            delta,
            rate: w.dot(&twist.to_vector()) - n.dot(&b_dot),
            bias: n.dot(&twist.angular.cross(&twist.angular.cross(&arm))),
        }
    }

    /// The torso's stiffness and damping per axis at the rest pose, now: the diagonals of
    /// sum k_j w_j w_j^T and sum c_j w_j w_j^T (what a per-axis identification estimates; the
    /// off-diagonal coupling it leaves out is zero for pads in the ring's plane).
    pub fn axis_impedance(&self) -> (Vec6, Vec6) {
        let (mut k, mut c) = (Vec6::zeros(), Vec6::zeros());
        let rest = Twist::default();
        let at_rest = Self {
            variation: TorsoVariation::default(),
            ..self.clone()
        };
        for e in &self.elements {
            let w = at_rest.kinematics(e, &self.rest, &rest).w;
            k += w.component_mul(&w) * self.stiffness_of(e);
            c += w.component_mul(&w) * e.damping;
        }
        (k, c)
    }

    /// Eq 18 split into M_e chi_dd + f at a pose and twist.
    pub fn split(&self, pose: &Pose, twist: &Twist) -> EnvironmentTerms {
        let mut mass = Mat6::zeros();
        let mut force = Vec6::zeros();
        for e in &self.elements {
            let k = self.kinematics(e, pose, twist);
            force += k.w * (self.stiffness_of(e) * k.delta + e.damping * k.rate + e.mass * k.bias);
            mass += k.w * k.w.transpose() * e.mass;
        }
        EnvironmentTerms { mass, force }
    }

    /// F_e (eq 18): the wrench the platform exerts on the torso, at O_B, in {A}.
    pub fn wrench(&self, pose: &Pose, twist: &Twist, accel: &Accel) -> Vec6 {
        let t = self.split(pose, twist);
        t.mass * accel.to_vector() + t.force
    }

    /// Elastic energy stored in the tissue springs (J).
    pub fn potential_energy(&self, pose: &Pose) -> f64 {
        self.elements
            .iter()
            .map(|e| {
                0.5 * self.stiffness_of(e)
                    * self.kinematics(e, pose, &Twist::default()).delta.powi(2)
            })
            .sum()
    }

    /// Kinetic energy of the tissue masses (J), 0.5 m_j delta_j_dot^2.
    pub fn kinetic_energy(&self, pose: &Pose, twist: &Twist) -> f64 {
        self.elements
            .iter()
            .map(|e| 0.5 * e.mass * self.kinematics(e, pose, twist).rate.powi(2))
            .sum()
    }
}

/// Anything the platform pushes on: its wrench F_e (at O_B, in {A}) as M_e chi_dd + f.
pub trait Environment {
    fn terms(&self, pose: &Pose, twist: &Twist) -> EnvironmentTerms;
}

impl Environment for Torso {
    fn terms(&self, pose: &Pose, twist: &Twist) -> EnvironmentTerms {
        self.split(pose, twist)
    }
}
