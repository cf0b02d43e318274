//! A triangle mesh as scanners and CAD tools produce it, with the checks a loader needs:
//! finite coordinates, indices in range, at least one face; and the report of what is wrong but
//! loadable (holes, non-manifold edges, degenerate faces).

use crate::model::pose::Vec3;
use std::collections::HashMap;
use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex unit normals (computed by [`TriMesh::compute_normals`] where a file has none).
    pub normals: Option<Vec<Vec3>>,
}

/// Why a mesh cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub enum MeshError {
    NoFaces,
    NonFiniteVertex {
        index: usize,
    },
    IndexOutOfRange {
        face: usize,
        index: u32,
        vertices: usize,
    },
}

impl fmt::Display for MeshError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoFaces => write!(f, "the mesh has no faces"),
            Self::NonFiniteVertex { index } => {
                write!(f, "vertex {index} has a NaN or infinite coordinate")
            }
            Self::IndexOutOfRange {
                face,
                index,
                vertices,
            } => {
                write!(
                    f,
                    "face {face} refers to vertex {index}, but there are {vertices} vertices"
                )
            }
        }
    }
}

impl std::error::Error for MeshError {}

/// What is wrong with a mesh that still loads.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshReport {
    /// Edges used by one face only (the rims of holes and of an open scan).
    pub boundary_edges: usize,
    /// Closed loops of boundary edges (holes, counting the open ends of a scan).
    pub holes: usize,
    /// Edges shared by more than two faces.
    pub non_manifold_edges: usize,
    /// Faces of zero area or with a repeated vertex.
    pub degenerate_faces: usize,
}

impl MeshReport {
    /// One line per problem, for the loader's warnings.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.holes > 0 {
            w.push(format!(
                "{} hole(s) ({} boundary edges)",
                self.holes, self.boundary_edges
            ));
        }
        if self.non_manifold_edges > 0 {
            w.push(format!("{} non-manifold edge(s)", self.non_manifold_edges));
        }
        if self.degenerate_faces > 0 {
            w.push(format!("{} degenerate face(s)", self.degenerate_faces));
        }
        w
    }

    pub fn is_watertight(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0
    }
}

impl TriMesh {
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            positions,
            triangles,
            normals: None,
        }
    }

    /// The hard checks: faces exist, every coordinate is finite, every index is in range.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::NoFaces);
        }
        if let Some(index) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex { index });
        }
        let n = self.positions.len();
        for (face, t) in self.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::IndexOutOfRange {
                    face,
                    index,
                    vertices: n,
                });
            }
        }
        Ok(())
    }

    /// Edge use counts: holes, non-manifold edges, degenerate faces. Call after `validate`.
    pub fn report(&self) -> MeshReport {
        let mut uses: HashMap<(u32, u32), u32> =
            HashMap::with_capacity(self.triangles.len() * 3 / 2);
        let mut degenerate = 0;
        for t in &self.triangles {
            let [a, b, c] = *t;
            if a == b || b == c || a == c {
                degenerate += 1;
                continue;
            }
            let (pa, pb, pc) = (
                self.positions[a as usize],
                self.positions[b as usize],
                self.positions[c as usize],
            );
            if (pb - pa).cross(&(pc - pa)).norm_squared() == 0.0 {
                degenerate += 1;
            }
            for (u, v) in [(a, b), (b, c), (c, a)] {
                *uses.entry((u.min(v), u.max(v))).or_insert(0) += 1;
            }
        }
        let boundary: Vec<(u32, u32)> = uses
            .iter()
            .filter(|(_, n)| **n == 1)
            .map(|(e, _)| *e)
            .collect();
        let non_manifold = uses.values().filter(|n| **n > 2).count();
        MeshReport {
            boundary_edges: boundary.len(),
            holes: count_loops(&boundary),
            non_manifold_edges: non_manifold,
            degenerate_faces: degenerate,
        }
    }

    /// Area-weighted vertex normals (the cross products of the faces around each vertex).
    pub fn compute_normals(&mut self) {
        let mut n = vec![Vec3::zeros(); self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| i as usize);
            let f = (self.positions[b] - self.positions[a])
                .cross(&(self.positions[c] - self.positions[a]));
            for i in [a, b, c] {
                n[i] += f;
            }
        }
        for v in &mut n {
            let l = v.norm();
            *v = if l > 0.0 { *v / l } else { Vec3::z() };
        }
        self.normals = Some(n);
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        for p in &self.positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (lo, hi)
    }

    /// Signed volume by the divergence theorem (positive for a closed, outward-facing mesh).
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                0.5 * (b - a).cross(&(c - a)).norm()
            })
            .sum()
    }

    /// Scale every coordinate (units conversion).
    pub fn scale(&mut self, factor: f64) {
        for p in &mut self.positions {
            *p *= factor;
        }
    }
}

/// Number of connected loops formed by boundary edges (union-find over their vertices).
fn count_loops(edges: &[(u32, u32)]) -> usize {
    let mut parent: HashMap<u32, u32> = HashMap::new();
    fn find(parent: &mut HashMap<u32, u32>, x: u32) -> u32 {
        let p = *parent.entry(x).or_insert(x);
        if p == x {
            return x;
        }
        let r = find(parent, p);
        parent.insert(x, r);
        r
    }
    for &(a, b) in edges {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent.insert(ra, rb);
        }
    }
    let keys: Vec<u32> = parent.keys().copied().collect();
    let mut roots: Vec<u32> = keys.into_iter().map(|k| find(&mut parent, k)).collect();
    roots.sort_unstable();
    roots.dedup();
    roots.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetrahedron() -> TriMesh {
        let p = vec![Vec3::zeros(), Vec3::x(), Vec3::y(), Vec3::z()];
        TriMesh::new(p, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    }

    #[test]
    fn closed_mesh_has_no_holes_and_its_volume() {
        let t = tetrahedron();
        t.validate().unwrap();
        let r = t.report();
        assert!(r.is_watertight() && r.holes == 0, "{r:?}");
        assert!((t.signed_volume() - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn a_missing_face_is_one_hole_and_bad_meshes_are_refused() {
        let mut t = tetrahedron();
        t.triangles.pop();
        let r = t.report();
        assert_eq!((r.holes, r.boundary_edges), (1, 3));
        let mut bad = tetrahedron();
        bad.positions[2].y = f64::NAN;
        assert_eq!(bad.validate(), Err(MeshError::NonFiniteVertex { index: 2 }));
        let mut bad = tetrahedron();
        bad.triangles[1][2] = 9;
        assert!(matches!(
            bad.validate(),
            Err(MeshError::IndexOutOfRange {
                face: 1,
                index: 9,
                ..
            })
        ));
        assert_eq!(
            TriMesh::new(vec![], vec![]).validate(),
            Err(MeshError::NoFaces)
        );
    }
}
