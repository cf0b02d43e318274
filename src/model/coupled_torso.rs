//! The torso as the thing that couples the rings (the machine's environment).
//!
//! Three torso levels (the cross-sections at T11, T7 and T4, each carried by its vertebra) and
//! the pelvis, fixed in {H}. Each moving ring k presses on level k through its pads: eq 18's
//! mass-spring-dampers, here between a point of the ring and the matching point of the level
//! (not a fixed rest point), with the pads' tissue mass lumped into the level. A pad pushes and
//! never pulls: its force is the change from rest of a pad strapped with a preload P (the force
//! sensors are tared at rest), so it leaves the skin when that change reaches -P (P = 0: at
//! rest already). The spine is the vertebral chain T1..L5 ([`super::spine_chain`]), condensed
//! onto the three levels (Guyan): an 18 x 18 stiffness K_c, exact in statics, and a damping
//! proportional to it (beta K_c). So the vertebrae follow their rings through the pads, moving
//! one ring loads its neighbours, and every other vertebra is recovered from the levels.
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
use super::spine_chain::{NODES, SpineChain};
use super::torso::{ContactElement, TorsoVariation};
use nalgebra::SVector;

/// One pad of a ring: eq 18's element, without its mass (lumped into the level).
pub type Pad = ContactElement;

/// One torso level: its vertebra (centre at rest, in {H}), its moving mass and the pads of the
/// ring that presses on it (points and directions in the ring's frame {B_k}).
#[derive(Clone, Debug, PartialEq)]
pub struct TorsoLevel {
    pub name: String,
    /// The vertebra's centre at rest in {H} (set from the chain by [`CoupledTorso::new`]).
    pub centre: Vec3,
    /// Translational mass (kg) and rotational inertia about the centre, diagonal in {H} (kg m^2).
    pub mass: f64,
    pub inertia: Vec3,
    pub pads: Vec<Pad>,
    /// Each pad's contact area on the skin (m^2; its pressure is its force over it).
    pub pad_area_m2: Vec<f64>,
}

impl TorsoLevel {
    /// The level's inertia on [translation; rotation]: mass x3, then the inertia about x, y, z.
    pub fn inertia6(&self) -> Vec6 {
        let (m, i) = (self.mass, self.inertia);
        Vec6::new(m, m, m, i.x, i.y, i.z)
    }
}

/// The coupled torso of the machine: levels T11, T7, T4 on the vertebral chain. `ring_rest` is
/// each ring's pose in {H} at rest (where the pads carry their preload). Built by
/// [`CoupledTorso::new`], which also places each pad at rest in {H} once; the pads' stiffness
/// and damping, the levels' masses, the preload and the spine's scale and damping may be
/// changed afterwards, their geometry (points, directions, centres, rest poses) and the chain
/// only through `new`.
#[derive(Clone, Debug, PartialEq)]
pub struct CoupledTorso {
    pub levels: [TorsoLevel; 3],
    /// The vertebral chain; its driven levels are the three levels, in order.
    chain: SpineChain,
    /// A factor on the chain's stiffness (1: as the chain gives it; a sweep's torso scale).
    pub spine_scale: f64,
    /// The spine's damping as beta K_c (s): stiffness-proportional.
    pub spine_damping_s: f64,
    /// Every pad's strap preload P (N): the pad leaves the skin when its force's change from
    /// rest reaches -P. 0: compression-only from rest.
    pub strap_preload_n: f64,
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

/// The whole chain at a static equilibrium: every node's displacement (T1..L5), the levels'
/// state, and each pad's force (its change from rest, as [`TorsoForces::pads`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainEquilibrium {
    pub nodes: [Vec6; NODES],
    pub levels: TorsoState,
    pub pads: [[f64; 6]; 3],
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

/// A pad's force along its push direction (N, positive pushing; its change from rest): its
/// spring, with the torso's stiffness factor now, on the deflection (m) and its damper on the
/// rate (m/s), while the pad is on the skin: never below -`preload` (the pad then carries
/// nothing).
#[inline(always)]
fn pad_force(pad: &Pad, factor: f64, preload: f64, delta: f64, rate: f64) -> f64 {
    (factor * pad.stiffness * delta + pad.damping * rate).max(-preload)
}

/// A pad's stored energy at deflection delta (J): k delta^2 / 2 while the spring alone would
/// hold it on the skin (k delta >= -P), then the constant force -P's potential (C^1 at the
/// switch). The pad's dissipation is (f - phi'(delta)) delta_dot >= 0 in every case.
#[inline(always)]
fn pad_potential(k: f64, preload: f64, delta: f64) -> (f64, f64) {
    if k * delta >= -preload || k == 0.0 {
        (0.5 * k * delta * delta, k * delta)
    } else {
        (-preload * delta - preload * preload / (2.0 * k), -preload)
    }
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
    /// The torso of these levels, spine chain and ring rest poses (each level must have six
    /// pads: [`CoupledTorso::validate`]). Each level's centre is its vertebra's in the chain;
    /// no preload (compression-only), the spine's damping [`SPINE_DAMPING_S`].
    pub fn new(mut levels: [TorsoLevel; 3], chain: SpineChain, ring_rest: [Pose; 3]) -> Self {
        for (k, level) in levels.iter_mut().enumerate() {
            level.centre = chain.rest()[chain.driven()[k] + 1];
        }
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
            chain,
            spine_scale: 1.0,
            spine_damping_s: SPINE_DAMPING_S,
            strap_preload_n: 0.0,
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
        let preload = self.strap_preload_n;
        for k in 0..3 {
            for (j, pad) in self.levels[k].pads.iter().take(6).enumerate() {
                let (delta, rate) = self.pad_deflection(&at.pads, k, j, s);
                let f = pad_force(pad, factor, preload, delta, rate);
                pads[k][j] = f;
                dissipation += (f - pad_potential(factor * pad.stiffness, preload, delta).1) * rate;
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
            let f = pad_force(pad, factor, self.strap_preload_n, delta, rate);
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
                let f = pad_force(pad, factor, self.strap_preload_n, delta, rate);
                *net += self.on_level_unit[k][j] * f;
            }
        }
        self.spine_on_levels(s, &mut on_level);
        self.accelerations(&on_level)
    }

    /// The spine's wrenches added to the levels': -s K_c (u + beta u_dot), the condensed chain
    /// (s: [`CoupledTorso::spine_scale`]); returns the power its damping dissipates.
    #[inline(always)]
    fn spine_on_levels(&self, s: &TorsoState, on_level: &mut [Vec6; 3]) -> f64 {
        let beta = self.spine_damping_s;
        let x =
            SVector::<f64, 18>::from_fn(|i, _| s.u[i / 6][i % 6] + beta * s.u_dot[i / 6][i % 6]);
        let kc = self.chain.condensed_stiffness();
        let w = kc * x;
        for (k, net) in on_level.iter_mut().enumerate() {
            *net -= w.fixed_rows::<6>(6 * k) * self.spine_scale;
        }
        if beta == 0.0 {
            return 0.0;
        }
        let v = SVector::<f64, 18>::from_fn(|i, _| s.u_dot[i / 6][i % 6]);
        self.spine_scale * beta * v.dot(&(kc * v))
    }

    /// The vertebral chain.
    pub fn chain(&self) -> &SpineChain {
        &self.chain
    }

    /// This torso on another chain (the same driven levels), everything else kept.
    pub fn with_chain(&self, chain: SpineChain) -> Self {
        let mut t = Self::new(self.levels.clone(), chain, self.ring_rest);
        t.spine_scale = self.spine_scale;
        t.spine_damping_s = self.spine_damping_s;
        t.strap_preload_n = self.strap_preload_n;
        t.variation = self.variation;
        t.time = self.time;
        t
    }

    /// Every vertebra's centre C7..S1 in {H} at the levels' state (the chain's recovery from
    /// the levels: the interior vertebrae where the levels put them in statics).
    pub fn vertebrae(&self, s: &TorsoState) -> [Vec3; 19] {
        self.chain.centres(&self.chain.recover(&s.u))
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
    /// state where the pads' and the spine's springs balance on every level (u_dd = 0, at rest),
    /// from the whole chain's ([`CoupledTorso::chain_equilibrium`]). `None` where there is none
    /// (a stiffness that is not positive definite, or no convergence).
    pub fn equilibrium(&self, rings: &[Pose; 3]) -> Option<TorsoState> {
        self.chain_equilibrium(rings).map(|e| e.levels)
    }

    /// The whole chain's static equilibrium with the rings held still at `rings` (poses in
    /// {H}): every vertebra, the levels and the pads, each pad on the skin or not (it pushes and
    /// never pulls: module). The energy (the chain's strain and each pad's potential) is convex
    /// and piecewise quadratic in the nodes; Newton's method on it fixes the pads in contact,
    /// solves the chain with those pads, and stops when the pads in contact at the solution are
    /// the ones it assumed: that solution is then exact. A step that would change the contact
    /// set is cut back until the energy falls (so it converges). Each solve is the condensed
    /// spine's: an 18 x 18 dense solve on the levels, every other vertebra recovered from them
    /// (exact in statics, where the loads are on the levels: Guyan's condensation, docs/model.md;
    /// a third of the banded solve's time). [`CoupledTorso::banded_equilibrium`] is the same
    /// iteration through the banded solve of the whole chain (the tests' second formulation).
    pub fn chain_equilibrium(&self, rings: &[Pose; 3]) -> Option<ChainEquilibrium> {
        self.equilibrium_with(rings, |extra, load| {
            let mut a = self.chain.condensed_stiffness() * self.spine_scale;
            for (k, e) in extra.iter().enumerate() {
                let mut block = a.fixed_view_mut::<6, 6>(6 * k, 6 * k);
                block += e;
            }
            let q = SVector::<f64, 18>::from_fn(|i, _| load[i / 6][i % 6]);
            let u = a.cholesky()?.solve(&q);
            let levels = std::array::from_fn(|k| Vec6::from_fn(|i, _| u[6 * k + i]));
            Some(self.chain.recover(&levels))
        })
    }

    /// [`CoupledTorso::chain_equilibrium`] through the banded solve of the whole chain (the 102
    /// dof, block tridiagonal) instead of the condensed spine: the tests' second formulation.
    pub fn banded_equilibrium(&self, rings: &[Pose; 3]) -> Option<ChainEquilibrium> {
        self.equilibrium_with(rings, |extra, load| {
            self.chain.solve_loaded(self.spine_scale, extra, load)
        })
    }

    /// The contact-set iteration of [`CoupledTorso::chain_equilibrium`], with `solve(extra,
    /// load)` the chain's displacement under wrenches `load` on the levels with `extra` added to
    /// their stiffness.
    #[allow(clippy::needless_range_loop)]
    fn equilibrium_with(
        &self,
        rings: &[Pose; 3],
        solve: impl Fn(&[Mat6; 3], &[Vec6; 3]) -> Option<[Vec6; NODES]>,
    ) -> Option<ChainEquilibrium> {
        let still = rings.map(|pose| RingMotion {
            pose,
            twist: Default::default(),
            accel: Default::default(),
        });
        let at = self.pad_motion(&still);
        let factor = self.pad_factor();
        let preload = self.strap_preload_n;
        let driven = self.chain.driven();
        let levels_of = |nodes: &[Vec6; NODES]| driven.map(|n| nodes[n]);
        // Each pad's deflection at the levels' displacement (the rings still).
        let gaps = |u: &[Vec6; 3]| -> [[f64; 6]; 3] {
            std::array::from_fn(|k| {
                std::array::from_fn(|j| at.delta[k][j] - self.on_level_unit[k][j].dot(&u[k]))
            })
        };
        let stiffness = |k: usize, j: usize| factor * self.levels[k].pads[j].stiffness;
        let contact_at = |g: &[[f64; 6]; 3]| -> [[bool; 6]; 3] {
            std::array::from_fn(|k| std::array::from_fn(|j| stiffness(k, j) * g[k][j] >= -preload))
        };
        let energy = |nodes: &[Vec6; NODES]| -> f64 {
            let g = gaps(&levels_of(nodes));
            let pads: f64 = (0..3)
                .flat_map(|k| (0..6).map(move |j| (k, j)))
                .map(|(k, j)| pad_potential(stiffness(k, j), preload, g[k][j]).0)
                .sum();
            self.spine_scale * self.chain.energy(nodes) + pads
        };
        let mut nodes = [Vec6::zeros(); NODES];
        let mut contact = contact_at(&gaps(&levels_of(&nodes)));
        for _ in 0..MAX_CONTACT_ITERATIONS {
            let mut extra = [Mat6::zeros(); 3];
            let mut load = [Vec6::zeros(); 3];
            for k in 0..3 {
                for j in 0..6 {
                    let w = &self.on_level_unit[k][j];
                    if contact[k][j] {
                        let kp = stiffness(k, j);
                        extra[k] += w * w.transpose() * kp;
                        load[k] += w * (kp * at.delta[k][j]);
                    } else {
                        load[k] -= w * preload;
                    }
                }
            }
            let target = solve(&extra, &load)?;
            let next = contact_at(&gaps(&levels_of(&target)));
            if next == contact {
                nodes = target;
                let g = gaps(&levels_of(&nodes));
                let pads = std::array::from_fn(|k| {
                    std::array::from_fn(|j| {
                        if contact[k][j] {
                            stiffness(k, j) * g[k][j]
                        } else {
                            -preload
                        }
                    })
                });
                return Some(ChainEquilibrium {
                    nodes,
                    levels: TorsoState {
                        u: levels_of(&nodes),
                        u_dot: [Vec6::zeros(); 3],
                    },
                    pads,
                });
            }
            // The Newton step changes the contact set: cut it back until the energy falls.
            let e0 = energy(&nodes);
            let mut alpha = 1.0;
            let step = |a: f64| -> [Vec6; NODES] {
                std::array::from_fn(|n| nodes[n] + (target[n] - nodes[n]) * a)
            };
            while alpha > 1e-6 && energy(&step(alpha)) > e0 {
                alpha *= 0.5;
            }
            nodes = step(alpha);
            contact = contact_at(&gaps(&levels_of(&nodes)));
        }
        None
    }

    /// The torso's impedance at ring k (0-based) with the other rings held at `rings` (poses in
    /// {H}), now: the stiffness and damping of the wrench ring k exerts on the torso (at O_Bk, in
    /// {H}, on [translation; rotation vector] of the ring in {H}) at low frequency, where the
    /// levels follow quasi-statically (their inertia left out). This is what ring k's force
    /// sensors and its motion can identify: its pads in series with the levels and the spine.
    ///
    /// With the levels' net forces L_u u + L_ud u_dot + L_r x + L_rd x_dot = 0 and the ring's
    /// wrench W = W_r x + W_rd x_dot + W_u u + W_ud u_dot (each Jacobian by differences of
    /// [`CoupledTorso::forces`]: central, small steps; the forces are affine in u, u_dot and the
    /// twist while the pads in contact stay so), the first order in s of the transfer x -> W gives, with A = L_u^-1 L_r:
    /// K = W_r - W_u A and C = W_rd - W_ud A - W_u L_u^-1 (L_rd - L_ud A).
    /// `None` when the levels are not held (see [`CoupledTorso::equilibrium`]).
    pub fn ring_impedance(&self, k: usize, rings: &[Pose; 3]) -> Option<(Mat6, Mat6)> {
        self.ring_linearisation(k, rings)?.static_impedance()
    }

    /// [`CoupledTorso::ring_impedance`] and [`CoupledTorso::ring_dynamic_impedance`] at each of
    /// `hz` (0: not wanted, `None` there) from one linearisation of the torso at ring k.
    #[allow(clippy::type_complexity)]
    pub fn ring_impedances<const N: usize>(
        &self,
        k: usize,
        rings: &[Pose; 3],
        hz: &[f64; N],
    ) -> Option<((Mat6, Mat6), [Option<(Mat6, Mat6)>; N])> {
        let m = self.ring_linearisation(k, rings)?;
        let at = hz.map(|f| (f != 0.0).then(|| m.dynamic_impedance(f)).flatten());
        Some((m.static_impedance()?, at))
    }

    /// The torso's impedance at ring k at frequency `hz`, the other rings held at `rings`: the
    /// transfer from the ring's motion x to its wrench W at s = i w, w = 2 pi hz, with the
    /// levels' inertia M (what a ring's force reads when it moves at that frequency):
    ///
    ///   Z(s) = W_r + s W_rd + (W_u + s W_ud) (M s^2 - L_u - s L_ud)^-1 (L_r + s L_rd),
    ///
    /// with the Jacobians of [`CoupledTorso::ring_impedance`]. Returned as the dynamic stiffness
    /// Re Z and damping Im Z / w: what a fit of W = K x + C x_dot on a sinusoid of that
    /// frequency gives. At low frequency it is `ring_impedance`'s. `None` when the levels are
    /// not held or `hz` is not > 0.
    pub fn ring_dynamic_impedance(
        &self,
        k: usize,
        rings: &[Pose; 3],
        hz: f64,
    ) -> Option<(Mat6, Mat6)> {
        self.ring_linearisation(k, rings)?.dynamic_impedance(hz)
    }

    /// The torso linearised at ring k about the levels' equilibrium with the rings held at
    /// `rings`: the Jacobians of the levels' net forces (M u_dd) and of the ring's wrench on
    /// the levels' state and on the ring's motion, by central differences of
    /// [`CoupledTorso::forces`].
    fn ring_linearisation(&self, k: usize, rings: &[Pose; 3]) -> Option<RingLinearisation> {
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
        let (mut l_u, mut l_ud) = (
            SMatrix::<f64, 18, 18>::zeros(),
            SMatrix::<f64, 18, 18>::zeros(),
        );
        let (mut w_u, mut w_ud) = (
            SMatrix::<f64, 6, 18>::zeros(),
            SMatrix::<f64, 6, 18>::zeros(),
        );
        // Central differences: the forces are affine in u, u_dot and the twist only while no
        // pad leaves the skin, so the step is small.
        let d = 1e-7;
        for j in 0..18 {
            let at = |du: f64, dv: f64| {
                let mut s = base;
                s.u[j / 6][j % 6] += du;
                s.u_dot[j / 6][j % 6] += dv;
                eval(&motion, &s)
            };
            let ((wp, lp), (wm, lm)) = (at(d, 0.0), at(-d, 0.0));
            l_u.set_column(j, &((lp - lm) / (2.0 * d)));
            w_u.set_column(j, &((wp - wm) / (2.0 * d)));
            let ((wp, lp), (wm, lm)) = (at(0.0, d), at(0.0, -d));
            l_ud.set_column(j, &((lp - lm) / (2.0 * d)));
            w_ud.set_column(j, &((wp - wm) / (2.0 * d)));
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
            let twisted = |v: f64| {
                let mut m = motion;
                if j < 3 {
                    m[k].twist.linear[j] = v;
                } else {
                    m[k].twist.angular[j - 3] = v;
                }
                eval(&m, &base)
            };
            let ((wp, lp), (wm, lm)) = (twisted(d), twisted(-d));
            l_rd.set_column(j, &((lp - lm) / (2.0 * d)));
            w_rd.set_column(j, &((wp - wm) / (2.0 * d)));
        }
        let inertia = std::array::from_fn(|i| self.levels[i / 6].inertia6()[i % 6]);
        Some(RingLinearisation {
            l_u,
            l_ud,
            l_r,
            l_rd,
            w_u,
            w_ud,
            w_r,
            w_rd,
            inertia,
        })
    }

    /// Energy stored in the torso: the pads' and the spine's springs and the levels' motion (J).
    pub fn energy(&self, rings: &[RingMotion; 3], s: &TorsoState) -> f64 {
        let mut e = 0.0;
        let factor = self.pad_factor();
        let at = self.pad_motion(rings);
        for (k, level) in self.levels.iter().enumerate() {
            for (j, pad) in level.pads.iter().take(6).enumerate() {
                let (delta, _) = self.pad_deflection(&at, k, j, s);
                e += pad_potential(factor * pad.stiffness, self.strap_preload_n, delta).0;
            }
            let ud = s.u_dot[k];
            e += 0.5 * level.mass * lin(&ud).norm_squared()
                + 0.5 * ang(&ud).dot(&level.inertia.component_mul(&ang(&ud)));
        }
        let u = SVector::<f64, 18>::from_fn(|i, _| s.u[i / 6][i % 6]);
        e + 0.5 * self.spine_scale * u.dot(&(self.chain.condensed_stiffness() * u))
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
            if l.pad_area_m2.len() != l.pads.len()
                || !l.pad_area_m2.iter().all(|a| a.is_finite() && *a > 0.0)
            {
                return Err(format!(
                    "torso level {}: every pad has a contact area > 0",
                    l.name
                ));
            }
        }
        for (name, v) in [
            ("spine damping (s)", self.spine_damping_s),
            ("strap preload (N)", self.strap_preload_n),
            ("spine scale", self.spine_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        Ok(())
    }
}

impl RingLinearisation {
    /// [`CoupledTorso::ring_impedance`] of this linearisation.
    fn static_impedance(&self) -> Option<(Mat6, Mat6)> {
        let m = self;
        let lu = m.l_u.lu();
        let a = lu.solve(&m.l_r)?;
        let stiffness = m.w_r - m.w_u * a;
        let damping = m.w_rd - m.w_ud * a - m.w_u * lu.solve(&(m.l_rd - m.l_ud * a))?;
        finite_impedance(stiffness, damping)
    }

    /// [`CoupledTorso::ring_dynamic_impedance`] of this linearisation at `hz`.
    fn dynamic_impedance(&self, hz: f64) -> Option<(Mat6, Mat6)> {
        use nalgebra::{Complex, SMatrix};
        if !(hz.is_finite() && hz > 0.0) {
            return None;
        }
        let m = self;
        let w = std::f64::consts::TAU * hz;
        let s = Complex::new(0.0, w);
        let c = |x: f64| Complex::new(x, 0.0);
        let levels = SMatrix::<Complex<f64>, 18, 18>::from_fn(|r, col| {
            let mass = if r == col {
                c(m.inertia[r]) * s * s
            } else {
                c(0.0)
            };
            mass - c(m.l_u[(r, col)]) - s * c(m.l_ud[(r, col)])
        });
        let drive = SMatrix::<Complex<f64>, 18, 6>::from_fn(|r, col| {
            c(m.l_r[(r, col)]) + s * c(m.l_rd[(r, col)])
        });
        let g = levels.lu().solve(&drive)?;
        let on_ring = SMatrix::<Complex<f64>, 6, 18>::from_fn(|r, col| {
            c(m.w_u[(r, col)]) + s * c(m.w_ud[(r, col)])
        });
        let z = SMatrix::<Complex<f64>, 6, 6>::from_fn(|r, col| {
            c(m.w_r[(r, col)]) + s * c(m.w_rd[(r, col)])
        }) + on_ring * g;
        finite_impedance(z.map(|x| x.re), z.map(|x| x.im / w))
    }
}

/// A stiffness and damping where every entry is finite; `None` otherwise.
fn finite_impedance(stiffness: Mat6, damping: Mat6) -> Option<(Mat6, Mat6)> {
    (stiffness
        .iter()
        .chain(damping.iter())
        .all(|x| x.is_finite()))
    .then_some((stiffness, damping))
}

/// [`CoupledTorso::ring_linearisation`]: the levels' net forces L_u u + L_ud u_dot + L_r x +
/// L_rd x_dot and the ring's wrench W_u u + W_ud u_dot + W_r x + W_rd x_dot, and each level
/// dof's inertia (the diagonal of M).
struct RingLinearisation {
    l_u: nalgebra::SMatrix<f64, 18, 18>,
    l_ud: nalgebra::SMatrix<f64, 18, 18>,
    l_r: nalgebra::SMatrix<f64, 18, 6>,
    l_rd: nalgebra::SMatrix<f64, 18, 6>,
    w_u: nalgebra::SMatrix<f64, 6, 18>,
    w_ud: nalgebra::SMatrix<f64, 6, 18>,
    w_r: Mat6,
    w_rd: Mat6,
    inertia: [f64; 18],
}

/// The contact-set iterations [`CoupledTorso::chain_equilibrium`] allows (it takes 1 to 4).
const MAX_CONTACT_ITERATIONS: usize = 60;

/// The spine's stiffness-proportional damping by default (s): a damping ratio of about 0.25 in
/// a level's 500 rad/s modes (docs/model.md "The spine chain"; no published value is taken).
pub const SPINE_DAMPING_S: f64 = 1e-3;
