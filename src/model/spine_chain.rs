//! The spine as the thing that moves: every vertebra from T1 to L5 a node of 6 dof, S1 (the
//! pelvis) fixed, C7 carried rigidly by T1, and each motion segment a 6 x 6 stiffness between
//! neighbours (a beam-like chain, as the trunk finite-element models of scoliosis braces take
//! it: Polytechnique Montreal's, docs/model.md "The spine chain").
//!
//! Small displacements in {H} (= the patient frame {P}: x anterior, y left, z cranial): node n's
//! state is u_n = [translation; rotation vector] from rest. Segment s joins the upper vertebra
//! U = [`VERTEBRAE`][s + 1] to the lower L = [`VERTEBRAE`][s + 2]; its deformation is U's motion
//! relative to L's, measured at U's centre:
//!
//! ```text
//! d_s = [t_U - t_L - theta_L x (c_U - c_L);  theta_U - theta_L] = u_U + B_s u_L,
//! B_s = [[-I, [c_U - c_L]x], [0, -I]]
//! ```
//!
//! so a rigid motion of the pair deforms nothing, and the energy is d_s^T S_s d_s / 2 with S_s
//! the segment's symmetric positive definite stiffness. The chain's stiffness K (102 x 102) is
//! block tridiagonal (each node couples only to its neighbours); its static condensation onto
//! the driven levels (Guyan: K_c = K_dd - K_di K_ii^-1 K_id, the interior recovered as
//! u_i = -K_ii^-1 K_id u_d) is exact in statics where the loads are on the driven levels only,
//! as the pads' are. Nothing here allocates after [`SpineChain::new`] and [`SpineChain::condense`].

// Blocks index nodes and levels at once, as the formulas do.
#![allow(clippy::needless_range_loop)]

use super::block_solve::BlockTridiagonalCholesky;
use super::pose::{Mat6, Vec3, Vec6};
use nalgebra::{DMatrix, SMatrix};

/// Vertebra names from C7 to S1, top to bottom.
pub const VERTEBRAE: [&str; 19] = [
    "C7", "T1", "T2", "T3", "T4", "T5", "T6", "T7", "T8", "T9", "T10", "T11", "T12", "L1", "L2",
    "L3", "L4", "L5", "S1",
];

/// The chain's nodes: T1..L5 (node n is `VERTEBRAE[n + 1]`).
pub const NODES: usize = 17;
/// The motion segments T1-T2 .. L5-S1 (segment s: `VERTEBRAE[s + 1]` over `VERTEBRAE[s + 2]`).
pub const SEGMENTS: usize = 17;
/// The segments the true ribs stiffen: T1-T2 .. T10-T11.
pub const RIB_CAGE_SEGMENTS: std::ops::Range<usize> = 0..10;

/// The name of segment s ("T7-T8").
pub fn segment_name(s: usize) -> String {
    format!("{}-{}", VERTEBRAE[s + 1], VERTEBRAE[s + 2])
}

/// The node of a vertebra T1..L5 (`None` for C7, S1 and unknown names).
pub fn node_of(name: &str) -> Option<usize> {
    let i = VERTEBRAE.iter().position(|v| *v == name)?;
    (1..=NODES).contains(&i).then(|| i - 1)
}

/// Why a chain is refused.
#[derive(Clone, Debug, PartialEq)]
pub enum ChainError {
    /// A rest centre is not finite, or two neighbours coincide (vertebra names).
    Rest(String),
    /// Segment s's stiffness is not symmetric positive definite (its name, why).
    Segment(usize, String),
    /// A driven level that is not a node of the chain.
    Driven(String),
}

impl std::fmt::Display for ChainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Rest(m) => write!(f, "{m}"),
            Self::Segment(s, m) => write!(f, "segment {}: {m}", segment_name(*s)),
            Self::Driven(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for ChainError {}

/// The vertebral chain (immutable once built): rest centres, segment stiffnesses, the driven
/// levels, and their condensation (made once by [`SpineChain::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SpineChain {
    /// Rest centres C7..S1 in {H} (m).
    rest: [Vec3; 19],
    /// Each segment's stiffness as published (before the factors).
    base: [Mat6; SEGMENTS],
    /// The rib cage's and the in-vivo factors on bending and axial rotation ([`bending_factor`]).
    rib_cage_factor: f64,
    in_vivo_factor: f64,
    /// Each segment's stiffness on its deformation d_s with the factors (N/m, N, N m/rad; see
    /// the module).
    segments: [Mat6; SEGMENTS],
    /// The driven levels' nodes, in the rings' order (T11, T7, T4).
    driven: [usize; 3],
    /// Guyan's condensation onto the driven levels, and each node's recovery from them.
    condensed: Box<Condensed>,
    /// K's blocks ([`SpineChain::stiffness_blocks`]), assembled once: the contact iteration
    /// solves with them every step.
    blocks: Box<([Mat6; NODES], [Mat6; NODES])>,
}

/// The chain condensed onto its driven levels: the 18 x 18 stiffness the levels feel, and each
/// node's displacement as a linear map of theirs (u_n = sum_k R[n][k] u_k).
#[derive(Clone, Debug, PartialEq)]
struct Condensed {
    stiffness: SMatrix<f64, 18, 18>,
    recovery: [[Mat6; 3]; NODES],
}

/// skew(r): skew(r) v = r x v.
fn skew(r: &Vec3) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

impl SpineChain {
    /// The chain of these rest centres (C7..S1 in {H}), published segment stiffnesses (T1-T2 ..
    /// L5-S1), factors on their bending and axial rotation, and driven vertebrae (names, the
    /// rings' order), checked: finite distinct centres, every segment symmetric positive
    /// definite (else the chain leaves a vertebra unconstrained in some direction), factors
    /// > 0, the driven vertebrae nodes of the chain.
    pub fn new(
        rest: [Vec3; 19],
        base: [Mat6; SEGMENTS],
        rib_cage_factor: f64,
        in_vivo_factor: f64,
        driven: [&str; 3],
    ) -> Result<Self, ChainError> {
        for (name, f) in [("rib cage", rib_cage_factor), ("in-vivo", in_vivo_factor)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(ChainError::Rest(format!(
                    "the {name} factor must be > 0, got {f}"
                )));
            }
        }
        let segments: [Mat6; SEGMENTS] = std::array::from_fn(|s| {
            with_bending_factor(&base[s], bending_factor(s, rib_cage_factor, in_vivo_factor))
        });
        for (i, c) in rest.iter().enumerate() {
            if !c.iter().all(|x| x.is_finite()) {
                return Err(ChainError::Rest(format!(
                    "vertebra {}: its centre is not finite",
                    VERTEBRAE[i]
                )));
            }
            if i > 0 && (c - rest[i - 1]).norm() < 1e-6 {
                return Err(ChainError::Rest(format!(
                    "vertebrae {} and {} coincide",
                    VERTEBRAE[i - 1],
                    VERTEBRAE[i]
                )));
            }
        }
        for (s, k) in segments.iter().enumerate() {
            if !k.iter().all(|x| x.is_finite()) {
                return Err(ChainError::Segment(s, "stiffness is not finite".into()));
            }
            let asym = (k - k.transpose()).amax();
            if asym > 1e-9 * k.amax() {
                return Err(ChainError::Segment(
                    s,
                    format!("stiffness is not symmetric (|S - S^T| = {asym:.3e})"),
                ));
            }
            let min = k.symmetric_eigenvalues().min();
            if min <= 0.0 {
                return Err(ChainError::Segment(
                    s,
                    format!(
                        "stiffness is not positive definite (least eigenvalue {min:.3e}): the \
                         chain would leave a vertebra unconstrained"
                    ),
                ));
            }
        }
        let mut nodes = [0; 3];
        for (k, name) in driven.iter().enumerate() {
            nodes[k] = node_of(name).ok_or_else(|| {
                ChainError::Driven(format!("driven level {name} is not a vertebra T1..L5"))
            })?;
            if nodes[..k].contains(&nodes[k]) {
                return Err(ChainError::Driven(format!(
                    "driven level {name} given twice"
                )));
            }
        }
        let mut chain = Self {
            rest,
            base,
            rib_cage_factor,
            in_vivo_factor,
            segments,
            driven: nodes,
            condensed: Box::new(Condensed {
                stiffness: SMatrix::zeros(),
                recovery: [[Mat6::zeros(); 3]; NODES],
            }),
            blocks: Box::new(([Mat6::zeros(); NODES], [Mat6::zeros(); NODES])),
        };
        chain.blocks = Box::new(chain.assemble_blocks());
        chain.condensed = Box::new(chain.condense());
        Ok(chain)
    }

    pub fn rest(&self) -> &[Vec3; 19] {
        &self.rest
    }

    /// Each segment's stiffness with the factors.
    pub fn segments(&self) -> &[Mat6; SEGMENTS] {
        &self.segments
    }

    /// Each segment's stiffness as published, before the factors.
    pub fn base_segments(&self) -> &[Mat6; SEGMENTS] {
        &self.base
    }

    /// The rib cage's and the in-vivo factors.
    pub fn factors(&self) -> (f64, f64) {
        (self.rib_cage_factor, self.in_vivo_factor)
    }

    /// The driven levels' nodes (T11, T7, T4 for the machine).
    pub fn driven(&self) -> [usize; 3] {
        self.driven
    }

    /// B_s of segment s (the module): d_s = u_U + B_s u_L.
    fn lower_map(&self, s: usize) -> Mat6 {
        let r = self.rest[s + 1] - self.rest[s + 2];
        let mut b = -Mat6::identity();
        b.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&r));
        b
    }

    /// K's blocks: `diag[n]` and `off[n]` (joining node n-1 above to node n below; `off[0]`
    /// unused), K = sum_s [I; B_s^T] S_s [I, B_s] over the pairs (U, L).
    pub fn stiffness_blocks(&self) -> ([Mat6; NODES], [Mat6; NODES]) {
        *self.blocks
    }

    /// [`SpineChain::stiffness_blocks`] from the segments.
    fn assemble_blocks(&self) -> ([Mat6; NODES], [Mat6; NODES]) {
        let mut diag = [Mat6::zeros(); NODES];
        let mut off = [Mat6::zeros(); NODES];
        for s in 0..SEGMENTS {
            let k = &self.segments[s];
            let b = self.lower_map(s);
            // Upper node s, lower node s + 1 (S1, fixed, for the last segment).
            diag[s] += k;
            if s + 1 < NODES {
                diag[s + 1] += b.transpose() * k * b;
                off[s + 1] = k * b;
            }
        }
        (diag, off)
    }

    /// K whole (102 x 102), for the condensation and the tests.
    pub fn stiffness_dense(&self) -> DMatrix<f64> {
        let (diag, off) = self.stiffness_blocks();
        let mut k = DMatrix::zeros(6 * NODES, 6 * NODES);
        for n in 0..NODES {
            k.view_mut((6 * n, 6 * n), (6, 6)).copy_from(&diag[n]);
            if n > 0 {
                k.view_mut((6 * (n - 1), 6 * n), (6, 6)).copy_from(&off[n]);
                k.view_mut((6 * n, 6 * (n - 1)), (6, 6))
                    .copy_from(&off[n].transpose());
            }
        }
        k
    }

    /// Guyan's condensation (the module), by a dense solve once.
    fn condense(&self) -> Condensed {
        let k = self.stiffness_dense();
        let interior: Vec<usize> = (0..NODES).filter(|n| !self.driven.contains(n)).collect();
        let dofs = |nodes: &[usize]| -> Vec<usize> {
            nodes
                .iter()
                .flat_map(|n| (0..6).map(move |i| 6 * n + i))
                .collect()
        };
        let (d, i) = (dofs(&self.driven), dofs(&interior));
        let pick = |rows: &[usize], cols: &[usize]| {
            DMatrix::from_fn(rows.len(), cols.len(), |r, c| k[(rows[r], cols[c])])
        };
        let (k_dd, k_di, k_ii) = (pick(&d, &d), pick(&d, &i), pick(&i, &i));
        // K_ii is positive definite: every segment is, and S1 holds the chain.
        let chol = k_ii
            .cholesky()
            .expect("a chain of positive definite segments");
        let a = chol.solve(&k_di.transpose()); // K_ii^-1 K_id
        let kc = &k_dd - &k_di * &a;
        let mut recovery = [[Mat6::zeros(); 3]; NODES];
        for (k, n) in self.driven.iter().enumerate() {
            recovery[*n][k] = Mat6::identity();
        }
        for (row, n) in interior.iter().enumerate() {
            for k in 0..3 {
                recovery[*n][k] = -a.fixed_view::<6, 6>(6 * row, 6 * k).into_owned();
            }
        }
        let mut stiffness = SMatrix::<f64, 18, 18>::from_fn(|r, c| kc[(r, c)]);
        // Exactly symmetric (the product's rounding aside).
        stiffness = (stiffness + stiffness.transpose()) * 0.5;
        Condensed {
            stiffness,
            recovery,
        }
    }

    /// The condensed stiffness on the driven levels' 18 dof (T11, T7, T4; each [t; theta]).
    pub fn condensed_stiffness(&self) -> &SMatrix<f64, 18, 18> {
        &self.condensed.stiffness
    }

    /// Every node's displacement from the driven levels' (the condensation's recovery: exact
    /// in statics with the loads on the levels).
    pub fn recover(&self, levels: &[Vec6; 3]) -> [Vec6; NODES] {
        std::array::from_fn(|n| {
            let r = &self.condensed.recovery[n];
            r[0] * levels[0] + r[1] * levels[1] + r[2] * levels[2]
        })
    }

    /// The vertebrae's centres C7..S1 in {H} at these node displacements: C7 carried by T1, S1
    /// at rest.
    pub fn centres(&self, u: &[Vec6; NODES]) -> [Vec3; 19] {
        let mut out = self.rest;
        for n in 0..NODES {
            out[n + 1] += Vec3::new(u[n][0], u[n][1], u[n][2]);
        }
        let (t1, theta) = (&u[0], Vec3::new(u[0][3], u[0][4], u[0][5]));
        out[0] += Vec3::new(t1[0], t1[1], t1[2]) + theta.cross(&(self.rest[0] - self.rest[1]));
        out
    }

    /// The strain energy of the chain at node displacements u (J), segment by segment (the
    /// tests' independent formulation of K).
    pub fn energy(&self, u: &[Vec6; NODES]) -> f64 {
        (0..SEGMENTS)
            .map(|s| {
                let lower = if s + 1 < NODES {
                    u[s + 1]
                } else {
                    Vec6::zeros()
                };
                // d = [t_U - t_L - theta_L x r; theta_U - theta_L], written out.
                let r = self.rest[s + 1] - self.rest[s + 2];
                let (tu, tl) = (
                    Vec3::new(u[s][0], u[s][1], u[s][2]),
                    Vec3::new(lower[0], lower[1], lower[2]),
                );
                let (ru, rl) = (
                    Vec3::new(u[s][3], u[s][4], u[s][5]),
                    Vec3::new(lower[3], lower[4], lower[5]),
                );
                let t = tu - tl - rl.cross(&r);
                let a = ru - rl;
                let d = Vec6::new(t.x, t.y, t.z, a.x, a.y, a.z);
                0.5 * d.dot(&(self.segments[s] * d))
            })
            .sum()
    }

    /// The chain's static displacement under wrenches `on_levels` at the driven levels, its
    /// stiffness times `scale` with `extra` added to the levels' diagonal blocks (the pads in
    /// contact, k w w^T), by the banded solve of the whole chain. `None` when that stiffness is
    /// not positive definite.
    pub fn solve_loaded(
        &self,
        scale: f64,
        extra: &[Mat6; 3],
        on_levels: &[Vec6; 3],
    ) -> Option<[Vec6; NODES]> {
        let (mut diag, mut off) = self.stiffness_blocks();
        for (d, o) in diag.iter_mut().zip(off.iter_mut()) {
            *d *= scale;
            *o *= scale;
        }
        let mut q = [Vec6::zeros(); NODES];
        for k in 0..3 {
            diag[self.driven[k]] += extra[k];
            q[self.driven[k]] = on_levels[k];
        }
        let u = BlockTridiagonalCholesky::<NODES>::new(&diag, &off)?.solve(&q);
        u.iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
            .then_some(u)
    }
}

/// The factor on segment s's bending and axial rotation: the in-vivo factor, times the rib
/// cage's on T1-T2 .. T10-T11.
pub fn bending_factor(s: usize, rib_cage_factor: f64, in_vivo_factor: f64) -> f64 {
    if RIB_CAGE_SEGMENTS.contains(&s) {
        rib_cage_factor * in_vivo_factor
    } else {
        in_vivo_factor
    }
}

/// A segment's stiffness with factor f on its rotations: D K D with D = diag(1, 1, 1, sqrt f x3)
/// (the rotational block times f, the coupling times sqrt f: positive definite as K is).
pub fn with_bending_factor(k: &Mat6, f: f64) -> Mat6 {
    let d = Vec6::new(1.0, 1.0, 1.0, f.sqrt(), f.sqrt(), f.sqrt());
    Mat6::from_fn(|r, c| k[(r, c)] * d[r] * d[c])
}

/// Degrees to radians for the published bending stiffnesses (N m/deg -> N m/rad).
pub const PER_DEG: f64 = 180.0 / std::f64::consts::PI;

/// The published motion-segment stiffnesses and the factors on them (docs/model.md, "The spine
/// chain", gives each value's source); every value is a field of the torso file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpineProperties {
    /// A thoracic motion segment's diagonal stiffness (T1-T2 .. T11-T12), without the rib cage:
    /// [AP shear, lateral shear, axial (N/m); lateral bending, flexion-extension, axial
    /// rotation (N m/rad)].
    pub thoracic: [f64; 6],
    /// A lumbar motion segment's (T12-L1 .. L5-S1).
    pub lumbar: [f64; 6],
    /// The rib cage's factor on the bending and axial-rotation stiffness of T1-T2 .. T10-T11.
    pub rib_cage_factor: f64,
    /// The in-vivo factor on every segment's bending and axial-rotation stiffness: the
    /// calibration to the ring-level stiffness and the in-brace correction (docs/model.md).
    pub in_vivo_factor: f64,
}

impl SpineProperties {
    /// Every segment's published stiffness (diagonal in {H}; the factors not in).
    pub fn base_segments(&self) -> [Mat6; SEGMENTS] {
        std::array::from_fn(|s| {
            let d = if s <= 10 { self.thoracic } else { self.lumbar };
            Mat6::from_diagonal(&Vec6::from(d))
        })
    }

    /// The chain of these properties on rest centres `rest` (C7..S1 in {H}), driven at `driven`.
    pub fn chain(&self, rest: [Vec3; 19], driven: [&str; 3]) -> Result<SpineChain, ChainError> {
        SpineChain::new(
            rest,
            self.base_segments(),
            self.rib_cage_factor,
            self.in_vivo_factor,
            driven,
        )
    }

    /// The published values before calibration (`in_vivo_factor` 1; docs/model.md).
    pub fn published() -> Self {
        Self {
            // Panjabi, Brand, White 1976 (isolated thoracic segments): of the order of 100 N/mm
            // in shear, 1 kN/mm axially and 2-3 N m/deg in rotation.
            thoracic: [
                120e3,
                110e3,
                1200e3,
                2.6 * PER_DEG,
                2.3 * PER_DEG,
                2.0 * PER_DEG,
            ],
            // Gardner-Morse and Stokes 2004 (lumbar segments without preload).
            lumbar: [
                100e3,
                100e3,
                1000e3,
                4.0 * PER_DEG,
                3.5 * PER_DEG,
                5.0 * PER_DEG,
            ],
            // The intact rib cage against none (JMBBM 84 (2018) 258: 1.5-1.9 in lateral bending,
            // 1.1-2.1 in flexion, 2.3-4.2 in axial rotation).
            rib_cage_factor: 2.0,
            in_vivo_factor: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> [Vec3; 19] {
        std::array::from_fn(|i| Vec3::new(0.01 * (i as f64).sin(), 0.0, 0.5 - 0.026 * i as f64))
    }

    fn chain() -> SpineChain {
        SpineProperties::published()
            .chain(straight(), ["T11", "T7", "T4"])
            .unwrap()
    }

    fn random_u(seed: u64) -> [Vec6; NODES] {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        std::array::from_fn(|_| {
            Vec6::from_fn(|_, _| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-2
            })
        })
    }

    fn flat(u: &[Vec6; NODES]) -> nalgebra::DVector<f64> {
        nalgebra::DVector::from_fn(6 * NODES, |i, _| u[i / 6][i % 6])
    }

    /// K is the Hessian of the segment-by-segment energy (written out, not through B_s):
    /// u^T K u / 2 equals the energy at random states, and a rigid motion of the whole chain
    /// about S1 would need S1 to move, so K is positive definite.
    #[test]
    fn the_chain_stiffness_is_the_energy_hessian() {
        let c = chain();
        let k = c.stiffness_dense();
        for seed in 1..8 {
            let u = random_u(seed);
            let v = flat(&u);
            let quad = 0.5 * v.dot(&(&k * &v));
            let e = c.energy(&u);
            assert!((quad - e).abs() < 1e-10 * e.abs().max(1e-12), "{quad} {e}");
        }
        assert!(k.clone().cholesky().is_some());
        assert!(((&k - k.transpose()).amax()) < 1e-9 * k.amax());
    }

    /// A rigid motion of two neighbours deforms their segment not at all: the upper's
    /// translation t + theta x (c_U - c_L) with the lower's t and both rotating by theta.
    #[test]
    fn a_rigid_motion_of_a_segment_stores_no_energy() {
        let c = chain();
        let theta = Vec3::new(1e-3, -2e-3, 0.5e-3);
        let t = Vec3::new(1e-3, 2e-3, -1e-3);
        let mut u = [Vec6::zeros(); NODES];
        // Nodes 0 and 1 (T1, T2) move rigidly; the rest (and S1) still: only segment T2-T3 strains.
        for n in 0..2 {
            let p = t + theta.cross(&(c.rest[n + 1] - c.rest[2]));
            u[n] = Vec6::new(p.x, p.y, p.z, theta.x, theta.y, theta.z);
        }
        let e_rigid = c.energy(&u);
        // Segment T1-T2 moved rigidly: only T2-T3 strains, by T2's whole motion (T3 still).
        let d = u[1];
        let e_seg = 0.5 * d.dot(&(c.segments[1] * d));
        assert!((e_rigid - e_seg).abs() < 1e-12 * e_seg, "{e_rigid} {e_seg}");
    }

    /// The banded solve of the loaded chain is the dense solve, and the condensation is exact
    /// in statics: loads on the driven levels, the condensed stiffness gives their displacement
    /// and the recovery every other node's.
    #[test]
    fn the_condensation_is_exact_for_loads_on_the_levels() {
        let c = chain();
        let f = [
            Vec6::new(1.0, 5.0, -2.0, 0.1, 0.0, 0.2),
            Vec6::new(-3.0, 20.0, 1.0, 0.0, 0.3, -0.1),
            Vec6::new(2.0, -8.0, 0.0, -0.2, 0.1, 0.0),
        ];
        let full = c.solve_loaded(1.0, &[Mat6::zeros(); 3], &f).unwrap();
        let mut q = nalgebra::DVector::zeros(6 * NODES);
        for k in 0..3 {
            for i in 0..6 {
                q[6 * c.driven[k] + i] = f[k][i];
            }
        }
        let dense = c.stiffness_dense().lu().solve(&q).unwrap();
        assert!((flat(&full) - &dense).amax() < 1e-9 * dense.amax());
        let fc = SMatrix::<f64, 18, 1>::from_fn(|i, _| f[i / 6][i % 6]);
        let ud = c.condensed_stiffness().lu().solve(&fc).unwrap();
        let levels: [Vec6; 3] = std::array::from_fn(|k| Vec6::from_fn(|i, _| ud[6 * k + i]));
        let rec = c.recover(&levels);
        assert!((flat(&rec) - &dense).amax() < 1e-8 * dense.amax());
    }

    /// A segment that is not positive definite, or not symmetric, is refused by name.
    #[test]
    fn a_segment_that_is_not_positive_definite_is_refused() {
        let mut seg = SpineProperties::published().base_segments();
        seg[6][(3, 3)] = 0.0;
        let e = SpineChain::new(straight(), seg, 2.0, 1.0, ["T11", "T7", "T4"]).unwrap_err();
        assert!(e.to_string().contains("T7-T8") && e.to_string().contains("positive definite"));
        let mut seg = SpineProperties::published().base_segments();
        seg[2][(0, 4)] = 10.0;
        let e = SpineChain::new(straight(), seg, 2.0, 1.0, ["T11", "T7", "T4"]).unwrap_err();
        assert!(e.to_string().contains("T3-T4") && e.to_string().contains("symmetric"));
        let e = SpineProperties::published()
            .chain(straight(), ["T11", "C7", "T4"])
            .unwrap_err();
        assert!(e.to_string().contains("C7"));
    }
}
