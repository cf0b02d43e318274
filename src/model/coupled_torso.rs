//! The torso as the thing that couples the rings (the machine's environment).
//!
//! Three torso levels (the cross-sections at T11, T7 and T4, each carried by its vertebra) and
//! the pelvis, fixed in {H}. Each moving ring k presses on level k through its pads: eq 18's
//! mass-spring-dampers, here between a point of the ring and the matching point of the level
//! (not a fixed rest point), with the pads' tissue mass lumped into the level. Between levels
//! (pelvis-T11, T11-T7, T7-T4) the spine resists the relative motion of its vertebrae as a 6-dof
//! spring-damper per segment (diagonal in {H}). So the vertebrae follow their rings through the
//! pads, and moving one ring loads its neighbours.
//!
//! Small displacements: level k's state is u_k = [translation of its vertebra; rotation vector]
//! from rest, in {H}, and its points move as q = q_e + u_t + u_r x (q_e - c_k). Gravity on the
//! torso is not modelled (the rest pose is the loaded equilibrium). docs/model.md gives the
//! values and their sources; all are parameters (`crate::io::machine_toml`).
//!
//! The torso may change over a session as the single ring's does ([`TorsoVariation`]): every
//! pad's stiffness steps or drifts (the spine's does not: the patient tenses the muscles under
//! the pads), and the breathing moves the tissue under every pad of every level by the same
//! displacement b(t) in {H}. The time is the caller's ([`CoupledTorso::time`], set by the
//! machine loop before each step).

use super::machine::RingMotion;
use super::pose::{Mat6, Pose, Vec3, Vec6};
use super::torso::{ContactElement, TorsoVariation};

/// One pad of a ring: eq 18's element, without its mass (lumped into the level).
pub type Pad = ContactElement;

/// One torso level: its vertebra (centre at rest, in {H}), its moving mass and the pads of the
/// ring that presses on it (points and directions in the ring's frame {B_k}).
#[derive(Clone, Debug, PartialEq)]
pub struct TorsoLevel {
    pub name: String,
    pub centre: Vec3,
    /// Translational mass (kg) and rotational inertia about the centre, diagonal in {H} (kg m^2).
    pub mass: f64,
    pub inertia: Vec3,
    pub pads: Vec<Pad>,
}

impl TorsoLevel {
    /// The level's inertia on [translation; rotation]: mass x3, then the inertia about x, y, z.
    pub fn inertia6(&self) -> Vec6 {
        let (m, i) = (self.mass, self.inertia);
        Vec6::new(m, m, m, i.x, i.y, i.z)
    }
}

/// One spine segment between two levels (the lower may be the pelvis): diagonal stiffness and
/// damping on [translation; rotation] of the upper level relative to the lower, in {H}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpineSegment {
    /// N/m (x, y, z), then N m/rad (about x, y, z).
    pub stiffness: Vec6,
    /// N s/m, then N m s/rad.
    pub damping: Vec6,
}

/// The coupled torso of the machine: levels T11, T7, T4 and the segments pelvis-T11, T11-T7,
/// T7-T4. `ring_rest` is each ring's pose in {H} at rest (where the pads are relaxed). Built by
/// [`CoupledTorso::new`], which also places each pad at rest in {H} once; the pads' stiffness
/// and damping, the levels' masses and the segments may be changed afterwards, their geometry
/// (points, directions, centres, rest poses) only through `new`.
#[derive(Clone, Debug, PartialEq)]
pub struct CoupledTorso {
    pub levels: [TorsoLevel; 3],
    pub segments: [SpineSegment; 3],
    pub ring_rest: [Pose; 3],
    /// How the pads change over time, and the time the torso is at (s).
    pub variation: TorsoVariation,
    pub time: f64,
    /// Each pad at rest in {H}: its push direction, its point, and the point's lever about the
    /// level's centre.
    at_rest: [[(Vec3, Vec3, Vec3); 6]; 3],
    /// Each pad's unit wrench on its level, w = [n; lever x n]: a force f along n pushes the
    /// level with f w, and the level's displacement u shortens the pad by w . u.
    on_level_unit: [[Vec6; 6]; 3],
}

/// What the torso's forces take from the rings' motion alone, pad by pad: the deflection and
/// its rate with the levels at rest (u = 0, u_dot = 0), and the pad's unit wrench on the torso
/// at O_Bk, [n; arm x n]. The levels' state enters linearly ([`CoupledTorso::forces_at`]), so
/// an integrator that evaluates one ring motion at several level states makes this once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingsAtPads {
    pads: PadMotion,
    on_torso_unit: [[Vec6; 6]; 3],
}

impl RingsAtPads {
    /// The deflections' part alone: all the levels' motion takes ([`CoupledTorso::levels_accel`]).
    pub fn pad_motion(&self) -> &PadMotion {
        &self.pads
    }
}

/// The rings' part of each pad's deflection and its rate (levels at rest), pad by pad: what
/// the levels' accelerations take from the rings ([`CoupledTorso::pad_motion`]); the wrench on
/// the rings also needs [`RingsAtPads`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PadMotion {
    delta: [[f64; 6]; 3],
    rate: [[f64; 6]; 3],
}

/// The torso's state: each level's displacement from rest and its rate (see the module).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TorsoState {
    pub u: [Vec6; 3],
    pub u_dot: [Vec6; 3],
}

/// The pads' and the spine's forces at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorsoForces {
    /// The wrench ring k exerts on the torso (at O_Bk, in {H}).
    pub on_torso: [Vec6; 3],
    /// Level accelerations u_dd.
    pub u_dd: [Vec6; 3],
    /// Power dissipated in the pads' and the spine's dampers (W).
    pub dissipation: f64,
    /// Each pad's force along its push direction (N, positive pushing into the torso), six per
    /// ring (T11, T7, T4): what the 18 force sensors read.
    pub pads: [[f64; 6]; 3],
}

/// A pad's force along its push direction (N, positive pushing): its spring, with the torso's
/// stiffness factor now, on the deflection (m) and its damper on the rate (m/s).
#[inline(always)]
fn pad_force(pad: &Pad, factor: f64, delta: f64, rate: f64) -> f64 {
    factor * pad.stiffness * delta + pad.damping * rate
}

#[inline]
fn lin(v: &Vec6) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

#[inline]
fn ang(v: &Vec6) -> Vec3 {
    Vec3::new(v[3], v[4], v[5])
}

impl CoupledTorso {
    /// The torso of these levels, segments and ring rest poses (each level must have six pads:
    /// [`CoupledTorso::validate`]).
    pub fn new(levels: [TorsoLevel; 3], segments: [SpineSegment; 3], ring_rest: [Pose; 3]) -> Self {
        let at_rest = std::array::from_fn(|k| {
            let rest = &ring_rest[k];
            std::array::from_fn(|j| match levels[k].pads.get(j) {
                Some(pad) => {
                    let point = rest.transform_point(&pad.point);
                    (
                        rest.rotation * pad.direction,
                        point,
                        point - levels[k].centre,
                    )
                }
                None => (Vec3::zeros(), Vec3::zeros(), Vec3::zeros()),
            })
        });
        let on_level_unit = std::array::from_fn(|k| {
            std::array::from_fn(|j| {
                let (n, _, lever): (Vec3, Vec3, Vec3) = at_rest[k][j];
                let m = lever.cross(&n);
                Vec6::new(n.x, n.y, n.z, m.x, m.y, m.z)
            })
        });
        Self {
            levels,
            segments,
            ring_rest,
            variation: TorsoVariation::default(),
            time: 0.0,
            at_rest,
            on_level_unit,
        }
    }

    /// The factor on every pad's stiffness now (1 for a constant torso).
    #[inline]
    fn pad_factor(&self) -> f64 {
        if self.variation.is_constant() {
            1.0
        } else {
            self.variation.stiffness_factor(self.time)
        }
    }

    /// The rings' part of every pad's deflection and rate, at the torso's time (the breathing
    /// moves the rest pose): for pad j of ring k with push direction n, rest point r and point
    /// p = o + R p_j on the ring, delta = n . (p - r - b) and rate = n . (v + omega x R p_j - b_dot).
    pub fn at_pads(&self, rings: &[RingMotion; 3]) -> RingsAtPads {
        let mut on_torso_unit = [[Vec6::zeros(); 6]; 3];
        let pads = self.pads_with(rings, |k, j, n, arm| {
            let m = arm.cross(n);
            on_torso_unit[k][j] = Vec6::new(n.x, n.y, n.z, m.x, m.y, m.z);
        });
        RingsAtPads {
            pads,
            on_torso_unit,
        }
    }

    /// [`CoupledTorso::at_pads`]'s deflections alone, for the levels' motion.
    pub fn pad_motion(&self, rings: &[RingMotion; 3]) -> PadMotion {
        self.pads_with(rings, |_, _, _, _| {})
    }

    /// The deflections, each pad's direction n and arm R p_j handed to `each` (ring k, pad j).
    #[inline(always)]
    fn pads_with(
        &self,
        rings: &[RingMotion; 3],
        mut each: impl FnMut(usize, usize, &Vec3, &Vec3),
    ) -> PadMotion {
        let mut out = PadMotion {
            delta: [[0.0; 6]; 3],
            rate: [[0.0; 6]; 3],
        };
        self.pads_each(rings, &mut |k, j, delta, rate, n, arm| {
            out.delta[k][j] = delta;
            out.rate[k][j] = rate;
            each(k, j, n, arm);
        });
        out
    }

    /// Each pad's deflection and rate with the levels at rest, its direction n and its arm
    /// R p_j, handed to `each` (ring k, pad j, delta, rate, n, arm) at the torso's time (the
    /// breathing moves the rest pose).
    #[inline(always)]
    fn pads_each(
        &self,
        rings: &[RingMotion; 3],
        each: &mut impl FnMut(usize, usize, f64, f64, &Vec3, &Vec3),
    ) {
        let (b, b_dot) = self.variation.rest_motion(self.time);
        for (k, ring) in rings.iter().enumerate() {
            let rot = ring.pose.rotation_matrix();
            let (o, v, w) = (ring.pose.position, ring.twist.linear, ring.twist.angular);
            for (j, pad) in self.levels[k].pads.iter().take(6).enumerate() {
                let (n, rest_point, _) = self.at_rest[k][j];
                let arm = rot * pad.point;
                let delta = n.dot(&(o + arm - rest_point - b));
                let rate = n.dot(&(v + w.cross(&arm) - b_dot));
                each(k, j, delta, rate, &n, &arm);
            }
        }
    }

    /// Each pad's deflection (m, positive pressing) and its rate at the levels' state.
    #[inline]
    fn pad_deflection(&self, at: &PadMotion, k: usize, j: usize, s: &TorsoState) -> (f64, f64) {
        let w = &self.on_level_unit[k][j];
        (
            at.delta[k][j] - w.dot(&s.u[k]),
            at.rate[k][j] - w.dot(&s.u_dot[k]),
        )
    }

    /// The pads' and spine's forces for the rings' motion (`rings[k]` is ring k+1's absolute
    /// motion: T11, T7, T4) and the torso's state; the levels' accelerations.
    pub fn forces(&self, rings: &[RingMotion; 3], s: &TorsoState) -> TorsoForces {
        self.forces_at(&self.at_pads(rings), s)
    }

    /// [`CoupledTorso::forces`] from the rings' part made once ([`CoupledTorso::at_pads`]).
    pub fn forces_at(&self, at: &RingsAtPads, s: &TorsoState) -> TorsoForces {
        let mut on_torso = [Vec6::zeros(); 3];
        let mut on_level = [Vec6::zeros(); 3];
        let mut dissipation = 0.0;
        let mut pads = [[0.0; 6]; 3];
        let factor = self.pad_factor();
        for k in 0..3 {
            for (j, pad) in self.levels[k].pads.iter().take(6).enumerate() {
                let (delta, rate) = self.pad_deflection(&at.pads, k, j, s);
                let f = pad_force(pad, factor, delta, rate);
                pads[k][j] = f;
                dissipation += pad.damping * rate * rate;
                on_torso[k] += at.on_torso_unit[k][j] * f;
                on_level[k] += self.on_level_unit[k][j] * f;
            }
        }
        dissipation += self.spine_on_levels(s, &mut on_level);
        TorsoForces {
            on_torso,
            u_dd: self.accelerations(&on_level),
            dissipation,
            pads,
        }
    }

    /// The wrench each ring exerts on the torso and the levels' accelerations (what an
    /// integrator of the machine with the torso takes at each stage), [`CoupledTorso::forces`]'s
    /// `on_torso` and `u_dd` in one pass over the pads, nothing kept between.
    pub fn wrench_and_accel(
        &self,
        rings: &[RingMotion; 3],
        s: &TorsoState,
    ) -> ([Vec6; 3], [Vec6; 3]) {
        let mut on_torso = [Vec6::zeros(); 3];
        let mut on_level = [Vec6::zeros(); 3];
        let factor = self.pad_factor();
        let levels = &self.levels;
        let mut each = |k: usize, j: usize, delta: f64, rate: f64, n: &Vec3, arm: &Vec3| {
            let pad = &levels[k].pads[j];
            let w = &self.on_level_unit[k][j];
            let delta = delta - w.dot(&s.u[k]);
            let rate = rate - w.dot(&s.u_dot[k]);
            let f = pad_force(pad, factor, delta, rate);
            let m = arm.cross(n) * f;
            on_torso[k] += Vec6::new(n.x * f, n.y * f, n.z * f, m.x, m.y, m.z);
            on_level[k] += w * f;
        };
        self.pads_each(rings, &mut each);
        self.spine_on_levels(s, &mut on_level);
        (on_torso, self.accelerations(&on_level))
    }

    /// [`CoupledTorso::forces_at`]'s level accelerations u_dd alone (what an integrator's
    /// stages need), from the deflections' part of the rings' motion.
    pub fn levels_accel(&self, at: &PadMotion, s: &TorsoState) -> [Vec6; 3] {
        let mut on_level = [Vec6::zeros(); 3];
        let factor = self.pad_factor();
        for (k, net) in on_level.iter_mut().enumerate() {
            for (j, pad) in self.levels[k].pads.iter().take(6).enumerate() {
                let (delta, rate) = self.pad_deflection(at, k, j, s);
                let f = pad_force(pad, factor, delta, rate);
                *net += self.on_level_unit[k][j] * f;
            }
        }
        self.spine_on_levels(s, &mut on_level);
        self.accelerations(&on_level)
    }

    /// The spine's segments' wrenches added to the levels' (segment j joins level j-1, or the
    /// hip, to level j); returns the power they dissipate.
    #[inline(always)]
    fn spine_on_levels(&self, s: &TorsoState, on_level: &mut [Vec6; 3]) -> f64 {
        let mut dissipation = 0.0;
        for (j, seg) in self.segments.iter().enumerate() {
            let (lo, lo_d) = if j == 0 {
                (Vec6::zeros(), Vec6::zeros())
            } else {
                (s.u[j - 1], s.u_dot[j - 1])
            };
            let rate = s.u_dot[j] - lo_d;
            let w = seg.stiffness.component_mul(&(s.u[j] - lo)) + seg.damping.component_mul(&rate);
            dissipation += rate.dot(&seg.damping.component_mul(&rate));
            on_level[j] -= w;
            if j > 0 {
                on_level[j - 1] += w;
            }
        }
        dissipation
    }

    /// u_dd from the net wrench on each level.
    #[inline(always)]
    fn accelerations(&self, on_level: &[Vec6; 3]) -> [Vec6; 3] {
        std::array::from_fn(|k| on_level[k].component_div(&self.levels[k].inertia6()))
    }

    /// The wrench ring k exerts on the torso (at O_Bk, in {H}, as [`TorsoForces::on_torso`]) from
    /// its six pads' forces along their push directions (what its force sensors read) with the
    /// ring at `ring` in {H}: the pads' forces are the whole of the contact.
    pub fn wrench_of_pads(&self, k: usize, ring: &Pose, pads: &[f64]) -> Vec6 {
        let mut w = Vec6::zeros();
        for (j, (pad, f)) in self.levels[k].pads.iter().zip(pads).take(6).enumerate() {
            let f = self.at_rest[k][j].0 * *f;
            let m = (ring.rotation * pad.point).cross(&f);
            w += Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        }
        w
    }

    /// Each pad's force along its push direction (N, positive pushing into the torso), six per
    /// ring (T11, T7, T4): what the 18 force sensors read ([`TorsoForces::pads`]).
    pub fn pad_forces(&self, rings: &[RingMotion; 3], s: &TorsoState) -> [[f64; 6]; 3] {
        self.forces(rings, s).pads
    }

    /// The levels' static equilibrium with the rings held still at `rings` (poses in {H}): the
    /// state where the pads' and the spine's springs balance on every level (u_dd = 0, at rest).
    /// The forces on the levels are affine in u (small displacements, see the module), so the
    /// 18 columns of their Jacobian are exact differences and one 18 x 18 solve gives u.
    /// `None` when the levels are not held (a level with no stiffness on some axis).
    pub fn equilibrium(&self, rings: &[Pose; 3]) -> Option<TorsoState> {
        use nalgebra::{SMatrix, SVector};
        let motion = |p: &Pose| RingMotion {
            pose: *p,
            twist: Default::default(),
            accel: Default::default(),
        };
        let rings = [motion(&rings[0]), motion(&rings[1]), motion(&rings[2])];
        // The net force on each level, M u_dd, as one vector of 18.
        let net = |s: &TorsoState| -> SVector<f64, 18> {
            let a = self.forces(&rings, s).u_dd;
            SVector::from_fn(|i, _| a[i / 6][i % 6] * self.levels[i / 6].inertia6()[i % 6])
        };
        let zero = TorsoState::default();
        let b = net(&zero);
        let mut a = SMatrix::<f64, 18, 18>::zeros();
        for j in 0..18 {
            let mut s = zero;
            s.u[j / 6][j % 6] = 1.0;
            a.set_column(j, &(net(&s) - b));
        }
        let u = a.lu().solve(&(-b))?;
        if !u.iter().all(|x| x.is_finite()) {
            return None;
        }
        Some(TorsoState {
            u: std::array::from_fn(|k| Vec6::from_fn(|i, _| u[6 * k + i])),
            u_dot: [Vec6::zeros(); 3],
        })
    }

    /// The torso's impedance at ring k (0-based) with the other rings held at `rings` (poses in
    /// {H}), now: the stiffness and damping of the wrench ring k exerts on the torso (at O_Bk, in
    /// {H}, on [translation; rotation vector] of the ring in {H}) at low frequency, where the
    /// levels follow quasi-statically (their inertia left out). This is what ring k's force
    /// sensors and its motion can identify: its pads in series with the levels and the spine.
    ///
    /// With the levels' net forces L_u u + L_ud u_dot + L_r x + L_rd x_dot = 0 and the ring's
    /// wrench W = W_r x + W_rd x_dot + W_u u + W_ud u_dot (each Jacobian by differences of
    /// [`CoupledTorso::forces`]: exact for u, u_dot and the twist, in which they are affine; central
    /// for the pose), the first order in s of the transfer x -> W gives, with A = L_u^-1 L_r:
    /// K = W_r - W_u A and C = W_rd - W_ud A - W_u L_u^-1 (L_rd - L_ud A).
    /// `None` when the levels are not held (see [`CoupledTorso::equilibrium`]).
    pub fn ring_impedance(&self, k: usize, rings: &[Pose; 3]) -> Option<(Mat6, Mat6)> {
        use nalgebra::SMatrix;
        let base = self.equilibrium(rings)?;
        let still = |p: &Pose| RingMotion {
            pose: *p,
            twist: Default::default(),
            accel: Default::default(),
        };
        let motion = [still(&rings[0]), still(&rings[1]), still(&rings[2])];
        // The ring's wrench and the levels' net forces (M u_dd) at a state.
        let eval = |m: &[RingMotion; 3], s: &TorsoState| -> (Vec6, SMatrix<f64, 18, 1>) {
            let f = self.forces(m, s);
            let net = SMatrix::<f64, 18, 1>::from_fn(|i, _| {
                f.u_dd[i / 6][i % 6] * self.levels[i / 6].inertia6()[i % 6]
            });
            (f.on_torso[k], net)
        };
        let (w0, l0) = eval(&motion, &base);
        let (mut l_u, mut l_ud) = (
            SMatrix::<f64, 18, 18>::zeros(),
            SMatrix::<f64, 18, 18>::zeros(),
        );
        let (mut w_u, mut w_ud) = (
            SMatrix::<f64, 6, 18>::zeros(),
            SMatrix::<f64, 6, 18>::zeros(),
        );
        for j in 0..18 {
            let mut s = base;
            s.u[j / 6][j % 6] += 1.0;
            let (w, l) = eval(&motion, &s);
            l_u.set_column(j, &(l - l0));
            w_u.set_column(j, &(w - w0));
            let mut s = base;
            s.u_dot[j / 6][j % 6] += 1.0;
            let (w, l) = eval(&motion, &s);
            l_ud.set_column(j, &(l - l0));
            w_ud.set_column(j, &(w - w0));
        }
        let (mut l_r, mut l_rd) = (
            SMatrix::<f64, 18, 6>::zeros(),
            SMatrix::<f64, 18, 6>::zeros(),
        );
        let (mut w_r, mut w_rd) = (Mat6::zeros(), Mat6::zeros());
        let h = 1e-6;
        for j in 0..6 {
            let moved = |sign: f64| {
                let mut m = motion;
                let p = &mut m[k].pose;
                let mut e = Vec3::zeros();
                e[j % 3] = sign * h;
                if j < 3 {
                    p.position += e;
                } else {
                    p.rotation = nalgebra::UnitQuaternion::from_scaled_axis(e) * p.rotation;
                }
                eval(&m, &base)
            };
            let ((wp, lp), (wm, lm)) = (moved(1.0), moved(-1.0));
            l_r.set_column(j, &((lp - lm) / (2.0 * h)));
            w_r.set_column(j, &((wp - wm) / (2.0 * h)));
            let mut m = motion;
            if j < 3 {
                m[k].twist.linear[j] = 1.0;
            } else {
                m[k].twist.angular[j - 3] = 1.0;
            }
            let (w, l) = eval(&m, &base);
            l_rd.set_column(j, &(l - l0));
            w_rd.set_column(j, &(w - w0));
        }
        let lu = l_u.lu();
        let a = lu.solve(&l_r)?;
        let stiffness = w_r - w_u * a;
        let damping = w_rd - w_ud * a - w_u * lu.solve(&(l_rd - l_ud * a))?;
        (stiffness
            .iter()
            .chain(damping.iter())
            .all(|x| x.is_finite()))
        .then_some((stiffness, damping))
    }

    /// Energy stored in the torso: the pads' and the spine's springs and the levels' motion (J).
    pub fn energy(&self, rings: &[RingMotion; 3], s: &TorsoState) -> f64 {
        let mut e = 0.0;
        let factor = self.pad_factor();
        let at = self.pad_motion(rings);
        for (k, level) in self.levels.iter().enumerate() {
            for (j, pad) in level.pads.iter().take(6).enumerate() {
                let (delta, _) = self.pad_deflection(&at, k, j, s);
                e += 0.5 * factor * pad.stiffness * delta * delta;
            }
            let ud = s.u_dot[k];
            e += 0.5 * level.mass * lin(&ud).norm_squared()
                + 0.5 * ang(&ud).dot(&level.inertia.component_mul(&ang(&ud)));
        }
        for (j, seg) in self.segments.iter().enumerate() {
            let lo = if j == 0 { Vec6::zeros() } else { s.u[j - 1] };
            let d = s.u[j] - lo;
            e += 0.5 * d.dot(&seg.stiffness.component_mul(&d));
        }
        e
    }

    /// Check every value: finite, masses and inertias > 0, stiffness and damping >= 0.
    pub fn validate(&self) -> Result<(), String> {
        for l in &self.levels {
            let positive = |x: &f64| x.is_finite() && *x > 0.0;
            if !(positive(&l.mass) && l.inertia.iter().all(positive)) {
                return Err(format!(
                    "torso level {}: mass and inertia must be > 0",
                    l.name
                ));
            }
            if l.pads.len() != 6 {
                return Err(format!(
                    "torso level {}: a ring has six pads (force sensors), found {}",
                    l.name,
                    l.pads.len()
                ));
            }
            if !l.centre.iter().all(|x| x.is_finite()) {
                return Err(format!("torso level {}: centre is not finite", l.name));
            }
        }
        for (j, s) in self.segments.iter().enumerate() {
            if !s
                .stiffness
                .iter()
                .chain(s.damping.iter())
                .all(|x| x.is_finite() && *x >= 0.0)
            {
                return Err(format!(
                    "spine segment {}: stiffness and damping must be finite and >= 0",
                    j + 1
                ));
            }
        }
        Ok(())
    }
}

/// Degrees to radians for the published bending stiffnesses (N m/deg -> N m/rad).
const PER_DEG: f64 = 180.0 / std::f64::consts::PI;

/// The spine segments pelvis-T11, T11-T7, T7-T4 from published measurements (docs/model.md,
/// "The machine's torso", gives each source). Axes of {H} = the patient frame: x anterior,
/// y left, z cranial; so [x, y, z] translation = antero-posterior shear, lateral shear, axial;
/// rotation about x = lateral bending, about y = flexion-extension, about z = axial rotation.
/// - Thoracic bending (rib cage intact): the multi-level specimens T8-T12 and T4-T8 of
///   J. Mech. Behav. Biomed. Mater. 84 (2018) 258-264 (doi 10.1016/j.jmbbm.2018.05.019), elastic
///   zone: lateral 2.87 and 8.30, flexion-extension 2.97 and 4.74, axial 2.31 and 4.51 N m/deg,
///   taken for T11-T7 and T7-T4.
/// - Lumbar bending per motion segment: flexion 3.5, lateral 4.0, axial 5.0 N m/deg (mid-range of
///   the values collected for lumbar segments with Gardner-Morse and Stokes, J. Biomech. 37 (2004)
///   205-212), seven segments L5-S1..T11-T12 in series for pelvis-T11.
/// - Translation per motion segment: axial 1000 N/mm (within Gardner-Morse and Stokes' 0.44-2.42
///   kN/mm), shear 100 N/mm (an assumed round value of their order), n segments in series (7, 4
///   and 3); Panjabi, Brand and White, J. Biomech. 9 (1976) 185-192 for the thoracic segments'
///   order of magnitude.
/// - Damping: no published value is taken; 50 N s/m and 0.1 N m s/rad per span, assumed (a
///   damping ratio of about 0.1 in the stiffest, axial, mode of a 0.54 kg level).
pub fn published_segments() -> [SpineSegment; 3] {
    let translation = |n: f64| [100e3 / n, 100e3 / n, 1000e3 / n];
    let seg = |t: [f64; 3], lateral: f64, flexion: f64, axial: f64| SpineSegment {
        stiffness: Vec6::new(
            t[0],
            t[1],
            t[2],
            lateral * PER_DEG,
            flexion * PER_DEG,
            axial * PER_DEG,
        ),
        damping: Vec6::new(50.0, 50.0, 50.0, 0.1, 0.1, 0.1),
    };
    [
        seg(translation(7.0), 4.0 / 7.0, 3.5 / 7.0, 5.0 / 7.0),
        seg(translation(4.0), 2.87, 2.97, 2.31),
        seg(translation(3.0), 8.30, 4.74, 4.51),
    ]
}
