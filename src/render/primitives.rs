//! Unit primitives (cylinder, cone, sphere) and the conversion of a scene mesh to GPU vertices.

use crate::patient::mesh::TriMesh;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// A mesh vertex as `shaders/mesh.wgsl` reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct MeshVertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpuMesh {
    pub vertices: Vec<MeshVertex>,
    pub indices: Vec<u32>,
}

impl GpuMesh {
    fn vertex(&mut self, p: Vec3, n: Vec3) -> u32 {
        self.vertices.push(MeshVertex {
            position: p.to_array(),
            normal: n.to_array(),
        });
        self.vertices.len() as u32 - 1
    }

    /// A scene mesh, with its normals (computed where the file had none).
    pub fn from_trimesh(mesh: &TriMesh) -> Self {
        let normals = match &mesh.normals {
            Some(n) if n.len() == mesh.positions.len() => n.clone(),
            _ => {
                let mut m = mesh.clone();
                m.compute_normals();
                m.normals.unwrap_or_default()
            }
        };
        let vertices = mesh
            .positions
            .iter()
            .zip(normals.iter().chain(std::iter::repeat(&Default::default())))
            .map(|(p, n)| MeshVertex {
                position: [p.x as f32, p.y as f32, p.z as f32],
                normal: [n.x as f32, n.y as f32, n.z as f32],
            })
            .collect();
        Self {
            vertices,
            indices: mesh.triangles.iter().flatten().copied().collect(),
        }
    }
}

/// Radius 1 about the z axis, z from 0 to 1, with caps.
pub fn cylinder(segments: u32) -> GpuMesh {
    let mut m = GpuMesh::default();
    let ring = |k: u32| {
        let a = std::f32::consts::TAU * k as f32 / segments as f32;
        Vec3::new(a.cos(), a.sin(), 0.0)
    };
    for k in 0..segments {
        let (r0, r1) = (ring(k), ring(k + 1));
        let a = m.vertex(r0, r0);
        let b = m.vertex(r1, r1);
        let c = m.vertex(r1 + Vec3::Z, r1);
        let d = m.vertex(r0 + Vec3::Z, r0);
        m.indices.extend([a, b, c, a, c, d]);
        for (z, n) in [(0.0, -Vec3::Z), (1.0, Vec3::Z)] {
            let o = m.vertex(Vec3::new(0.0, 0.0, z), n);
            let p = m.vertex(r0 + Vec3::Z * z, n);
            let q = m.vertex(r1 + Vec3::Z * z, n);
            if z == 0.0 {
                m.indices.extend([o, q, p]);
            } else {
                m.indices.extend([o, p, q]);
            }
        }
    }
    m
}

/// Base radius 1 at z = 0, apex at z = 1, with a base cap.
pub fn cone(segments: u32) -> GpuMesh {
    let mut m = GpuMesh::default();
    let s = std::f32::consts::FRAC_1_SQRT_2;
    for k in 0..segments {
        let a0 = std::f32::consts::TAU * k as f32 / segments as f32;
        let a1 = std::f32::consts::TAU * (k + 1) as f32 / segments as f32;
        let r0 = Vec3::new(a0.cos(), a0.sin(), 0.0);
        let r1 = Vec3::new(a1.cos(), a1.sin(), 0.0);
        let am = 0.5 * (a0 + a1);
        let nm = Vec3::new(am.cos() * s, am.sin() * s, s);
        let p = m.vertex(r0, Vec3::new(r0.x * s, r0.y * s, s));
        let q = m.vertex(r1, Vec3::new(r1.x * s, r1.y * s, s));
        let apex = m.vertex(Vec3::Z, nm);
        m.indices.extend([p, q, apex]);
        let o = m.vertex(Vec3::ZERO, -Vec3::Z);
        let p = m.vertex(r0, -Vec3::Z);
        let q = m.vertex(r1, -Vec3::Z);
        m.indices.extend([o, q, p]);
    }
    m
}

/// Radius 1 at the origin (a UV sphere).
pub fn sphere(stacks: u32, slices: u32) -> GpuMesh {
    let mut m = GpuMesh::default();
    for i in 0..=stacks {
        let theta = std::f32::consts::PI * i as f32 / stacks as f32;
        for j in 0..=slices {
            let phi = std::f32::consts::TAU * j as f32 / slices as f32;
            let p = Vec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            m.vertex(p, p);
        }
    }
    let row = slices + 1;
    for i in 0..stacks {
        for j in 0..slices {
            let a = i * row + j;
            let b = a + row;
            m.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume by the divergence theorem: checks closure and outward winding at once.
    fn volume(m: &GpuMesh) -> f32 {
        m.indices
            .chunks(3)
            .map(|t| {
                let p = |i: u32| Vec3::from_array(m.vertices[i as usize].position);
                p(t[0]).dot(p(t[1]).cross(p(t[2]))) / 6.0
            })
            .sum()
    }

    #[test]
    fn primitives_are_closed_outward_and_of_the_right_volume() {
        let pi = std::f32::consts::PI;
        // Polygonal approximations: n/2 sin(2 pi / n) of the circle's area.
        let n = 64.0;
        let poly = n / 2.0 * (std::f32::consts::TAU / n).sin();
        assert!((volume(&cylinder(64)) - poly).abs() < 1e-4);
        assert!((volume(&cone(64)) - poly / 3.0).abs() < 1e-4);
        let v = volume(&sphere(48, 96));
        assert!((v - 4.0 / 3.0 * pi).abs() / (4.0 / 3.0 * pi) < 5e-3, "{v}");
    }
}
