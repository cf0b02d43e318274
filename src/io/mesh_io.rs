//! Surface scans and meshes as scanners and CAD tools write them: STL (binary and ASCII,
//! stl_io), OBJ (tobj), PLY (ASCII and binary, ply-rs-bw). Every failure names the file and what
//! is wrong; holes and non-manifold edges are warnings and the mesh still loads; a header that
//! claims more data than the file holds is refused before anything is allocated for it.

use super::FileError;
use crate::model::pose::Vec3;
use crate::patient::mesh::TriMesh;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Ply, Property, PropertyAccess, PropertyDef,
    PropertyType, ScalarType,
};
use std::io::{BufReader, Cursor, Seek};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Stl,
    Obj,
    Ply,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Units {
    Metres,
    Millimetres,
}

impl Units {
    pub fn to_metres(self) -> f64 {
        match self {
            Self::Metres => 1.0,
            Self::Millimetres => 1e-3,
        }
    }
}

/// A mesh in metres, with what the loader found.
#[derive(Clone, Debug)]
pub struct LoadedMesh {
    pub mesh: TriMesh,
    pub format: MeshFormat,
    /// The units the file was read in (detected, or the override).
    pub units: Units,
    pub units_detected: bool,
    /// Whether normals came from the file (false: computed).
    pub normals_from_file: bool,
    pub warnings: Vec<String>,
}

fn err(path: &Path, message: impl Into<String>) -> FileError {
    FileError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        message: message.into(),
    }
}

/// The first line of a parser's message (ply-rs reports the offending text on further lines).
fn first_line(e: impl std::fmt::Display) -> String {
    e.to_string()
        .lines()
        .next()
        .unwrap_or_default()
        .trim_end_matches('.')
        .to_string()
}

/// Largest extent at which a torso scan is taken to be in metres; above it, millimetres.
const METRES_IF_SMALLER_THAN: f64 = 5.0;

pub fn format_of(path: &Path) -> Result<MeshFormat, FileError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("stl") => Ok(MeshFormat::Stl),
        Some("obj") => Ok(MeshFormat::Obj),
        Some("ply") => Ok(MeshFormat::Ply),
        _ => Err(err(
            path,
            "unknown mesh format: expected a .stl, .obj or .ply file",
        )),
    }
}

/// Load a mesh file; `units` overrides the detection (a largest extent over 5 means mm).
pub fn load_mesh(path: &Path, units: Option<Units>) -> Result<LoadedMesh, FileError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    parse_mesh(&bytes, format_of(path)?, path, units)
}

/// Parse mesh bytes of a known format; `path` names the source in messages.
pub fn parse_mesh(
    bytes: &[u8],
    format: MeshFormat,
    path: &Path,
    units: Option<Units>,
) -> Result<LoadedMesh, FileError> {
    let (mut mesh, normals_from_file) = match format {
        MeshFormat::Stl => (read_stl(bytes, path)?, false),
        MeshFormat::Obj => read_obj(bytes, path)?,
        MeshFormat::Ply => read_ply(bytes, path)?,
    };
    mesh.validate().map_err(|e| err(path, e.to_string()))?;
    let (lo, hi) = mesh.bounds();
    let extent = (hi - lo).max();
    let (units, units_detected) = match units {
        Some(u) => (u, false),
        None if extent > METRES_IF_SMALLER_THAN => (Units::Millimetres, true),
        None => (Units::Metres, true),
    };
    mesh.scale(units.to_metres());
    if !normals_from_file {
        mesh.compute_normals();
    }
    let warnings = mesh.report().warnings();
    Ok(LoadedMesh {
        mesh,
        format,
        units,
        units_detected,
        normals_from_file,
        warnings,
    })
}

fn read_stl(bytes: &[u8], path: &Path) -> Result<TriMesh, FileError> {
    let ascii = bytes.len() >= 5 && &bytes[..5] == b"solid";
    // Binary STL: 80-byte header, u32 count, 50 bytes per triangle. A binary file may also start
    // with "solid"; the exact size decides.
    let binary_size = |n: u64| 84 + 50 * n;
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as u64;
        // Not ASCII: it must be binary, and of the exact size its count implies.
        if !ascii && binary_size(n) != bytes.len() as u64 {
            return Err(err(
                path,
                format!(
                    "binary STL claims {n} triangles ({} bytes) but the file has {} bytes (truncated or not an STL file)",
                    binary_size(n),
                    bytes.len()
                ),
            ));
        }
    } else if !ascii {
        return Err(err(
            path,
            format!(
                "not an STL file: {} bytes, shorter than a binary STL header",
                bytes.len()
            ),
        ));
    }
    let mut cursor = Cursor::new(bytes);
    let m = stl_io::read_stl(&mut cursor).map_err(|e| err(path, format!("STL: {e}")))?;
    let positions = m
        .vertices
        .iter()
        .map(|v| Vec3::new(v.0[0] as f64, v.0[1] as f64, v.0[2] as f64))
        .collect();
    let triangles = m
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok(TriMesh::new(positions, triangles))
}

fn read_obj(bytes: &[u8], path: &Path) -> Result<(TriMesh, bool), FileError> {
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ..Default::default()
    };
    let mut reader = BufReader::new(Cursor::new(bytes));
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| err(path, format!("OBJ: {e}")))?;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut triangles = Vec::new();
    let mut all_normals = true;
    for m in &models {
        let base = positions.len() as u32;
        let mesh = &m.mesh;
        for p in mesh.positions.chunks_exact(3) {
            positions.push(Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        }
        if mesh.normals.len() == mesh.positions.len() && !mesh.normals.is_empty() {
            normals.extend(
                mesh.normals
                    .chunks_exact(3)
                    .map(|n| Vec3::new(n[0] as f64, n[1] as f64, n[2] as f64)),
            );
        } else {
            all_normals = false;
        }
        for t in mesh.indices.chunks_exact(3) {
            triangles.push([t[0] + base, t[1] + base, t[2] + base]);
        }
    }
    let mut mesh = TriMesh::new(positions, triangles);
    if all_normals && !normals.is_empty() {
        mesh.normals = Some(normals);
    }
    let from_file = mesh.normals.is_some();
    Ok((mesh, from_file))
}

/// A PLY vertex as the project reads it: position and, where present, normal.
struct PlyVertex {
    p: [f64; 3],
    n: [f64; 3],
    has_normal: bool,
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self {
            p: [f64::NAN; 3],
            n: [0.0; 3],
            has_normal: false,
        }
    }
    fn set_property(&mut self, key: &str, property: Property) {
        let Some(v) = scalar(&property) else { return };
        match key {
            "x" => self.p[0] = v,
            "y" => self.p[1] = v,
            "z" => self.p[2] = v,
            "nx" => (self.n[0], self.has_normal) = (v, true),
            "ny" => self.n[1] = v,
            "nz" => self.n[2] = v,
            _ => {} // colours, confidence, ...: not needed
        }
    }
}

/// A PLY face: its vertex indices (i64 so that a negative index is seen, not wrapped).
struct PlyFace(Vec<i64>);

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        Self(Vec::new())
    }
    fn set_property(&mut self, key: &str, property: Property) {
        if key != "vertex_indices" && key != "vertex_index" {
            return;
        }
        self.0 = match property {
            Property::ListChar(v) => v.into_iter().map(i64::from).collect(),
            Property::ListUChar(v) => v.into_iter().map(i64::from).collect(),
            Property::ListShort(v) => v.into_iter().map(i64::from).collect(),
            Property::ListUShort(v) => v.into_iter().map(i64::from).collect(),
            Property::ListInt(v) => v.into_iter().map(i64::from).collect(),
            Property::ListUInt(v) => v.into_iter().map(i64::from).collect(),
            _ => return,
        };
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// The fewest payload bytes an element can take: binary, its scalars plus one list count per
/// list; ASCII, one digit and a separator per property.
fn min_element_bytes(e: &ElementDef, encoding: &Encoding) -> u64 {
    e.properties
        .iter()
        .map(|(_, p)| match (encoding, &p.data_type) {
            (Encoding::Ascii, _) => 2,
            (_, PropertyType::Scalar(s)) => scalar_size(s),
            (_, PropertyType::List(count, _)) => scalar_size(count),
        })
        .sum::<u64>()
        .max(1)
}

fn read_ply(bytes: &[u8], path: &Path) -> Result<(TriMesh, bool), FileError> {
    if bytes.len() < 4 || &bytes[..3] != b"ply" || !(bytes[3] == b'\n' || bytes[3] == b'\r') {
        return Err(err(
            path,
            "not a PLY file: it must start with the magic line \"ply\"",
        ));
    }
    let mut reader = BufReader::new(Cursor::new(bytes));
    let vertex_parser = Parser::<PlyVertex>::new();
    let face_parser = Parser::<PlyFace>::new();
    let header = vertex_parser
        .read_header(&mut reader)
        .map_err(|e| err(path, format!("PLY header: {}", first_line(e))))?;
    let start = reader
        .stream_position()
        .map_err(|e| err(path, e.to_string()))?;
    let remaining = bytes.len() as u64 - start;
    let mut needed: u64 = 0;
    for (_, e) in &header.elements {
        needed = needed.saturating_add(
            (e.count as u64).saturating_mul(min_element_bytes(e, &header.encoding)),
        );
    }
    if needed > remaining {
        return Err(err(
            path,
            format!(
                "PLY header claims at least {needed} bytes of data, but only {remaining} bytes follow it (truncated, or a false count)"
            ),
        ));
    }
    let (mut vertices, mut faces) = (Vec::new(), Vec::new());
    for (_, e) in &header.elements {
        match e.name.as_str() {
            "vertex" => {
                vertices = vertex_parser
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|x| err(path, format!("PLY vertices: {}", first_line(x))))?
            }
            "face" => {
                faces = face_parser
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|x| err(path, format!("PLY faces: {}", first_line(x))))?
            }
            _ => {
                // Skip other elements (edges, materials) by reading them generically.
                Parser::<DefaultElement>::new()
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|x| err(path, format!("PLY element {}: {}", e.name, first_line(x))))?;
            }
        }
    }
    let n = vertices.len() as i64;
    let positions: Vec<Vec3> = vertices.iter().map(|v| Vec3::from(v.p)).collect();
    let mut triangles = Vec::with_capacity(faces.len());
    for (k, f) in faces.iter().enumerate() {
        if f.0.len() < 3 {
            return Err(err(
                path,
                format!(
                    "PLY face {k} has {} vertices; a face needs at least 3",
                    f.0.len()
                ),
            ));
        }
        if let Some(bad) = f.0.iter().find(|&&i| i < 0 || i >= n) {
            return Err(err(
                path,
                format!("PLY face {k} refers to vertex {bad}, but there are {n} vertices"),
            ));
        }
        // Polygons as triangle fans.
        for j in 1..f.0.len() - 1 {
            triangles.push([f.0[0] as u32, f.0[j] as u32, f.0[j + 1] as u32]);
        }
    }
    let has_normals = !vertices.is_empty() && vertices.iter().all(|v| v.has_normal);
    let mut mesh = TriMesh::new(positions, triangles);
    if has_normals {
        mesh.normals = Some(vertices.iter().map(|v| Vec3::from(v.n)).collect());
    }
    Ok((mesh, has_normals))
}

/// Write a binary little-endian PLY (float positions and normals, int indices). `comment`
/// lines go into the header (e.g. "synthetic").
pub fn write_ply(path: &Path, mesh: &TriMesh, comments: &[&str]) -> Result<(), FileError> {
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    ply.header
        .comments
        .extend(comments.iter().map(|c| c.to_string()));
    let mut vertex = ElementDef::new("vertex".to_string());
    let names = ["x", "y", "z", "nx", "ny", "nz"];
    let with_normals = mesh.normals.is_some();
    for name in &names[..if with_normals { 6 } else { 3 }] {
        vertex.properties.add(PropertyDef::new(
            name.to_string(),
            PropertyType::Scalar(ScalarType::Float),
        ));
    }
    ply.header.elements.add(vertex);
    let mut face = ElementDef::new("face".to_string());
    face.properties.add(PropertyDef::new(
        "vertex_indices".to_string(),
        PropertyType::List(ScalarType::UChar, ScalarType::Int),
    ));
    ply.header.elements.add(face);
    let vertices = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut e = DefaultElement::new();
            for k in 0..3 {
                e.insert(names[k].to_string(), Property::Float(p[k] as f32));
            }
            if let Some(n) = &mesh.normals {
                for k in 0..3 {
                    e.insert(names[3 + k].to_string(), Property::Float(n[i][k] as f32));
                }
            }
            e
        })
        .collect();
    ply.payload.insert("vertex".to_string(), vertices);
    let faces = mesh
        .triangles
        .iter()
        .map(|t| {
            let mut e = DefaultElement::new();
            e.insert(
                "vertex_indices".to_string(),
                Property::ListInt(t.iter().map(|&i| i as i32).collect()),
            );
            e
        })
        .collect();
    ply.payload.insert("face".to_string(), faces);
    let mut file = std::io::BufWriter::new(
        std::fs::File::create(path).map_err(|e| err(path, format!("cannot write: {e}")))?,
    );
    ply_rs_bw::writer::Writer::new()
        .write_ply(&mut file, &mut ply)
        .map_err(|e| err(path, format!("cannot write: {e}")))?;
    Ok(())
}

/// Write a binary STL; `scale` converts from metres (1000 for a slicer's millimetres).
pub fn write_stl(path: &Path, mesh: &TriMesh, scale: f64) -> Result<(), FileError> {
    let to = |p: &Vec3| {
        stl_io::Vector::new([
            (p.x * scale) as f32,
            (p.y * scale) as f32,
            (p.z * scale) as f32,
        ])
    };
    let triangles: Vec<stl_io::Triangle> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let n = (b - a).cross(&(c - a));
            let n = if n.norm() > 0.0 {
                n / n.norm()
            } else {
                Vec3::zeros()
            };
            stl_io::Triangle {
                normal: to(&(n / scale)),
                vertices: [to(&a), to(&b), to(&c)],
            }
        })
        .collect();
    let mut file = std::io::BufWriter::new(
        std::fs::File::create(path).map_err(|e| err(path, format!("cannot write: {e}")))?,
    );
    stl_io::write_stl(&mut file, triangles.iter())
        .map_err(|e| err(path, format!("cannot write: {e}")))
}

/// Write a Wavefront OBJ (positions, normals, faces).
pub fn write_obj(path: &Path, mesh: &TriMesh) -> Result<(), FileError> {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(mesh.positions.len() * 40 + mesh.triangles.len() * 30);
    s.push_str("# scolio-studio\n");
    for p in &mesh.positions {
        let _ = writeln!(s, "v {:.9} {:.9} {:.9}", p.x, p.y, p.z);
    }
    if let Some(n) = &mesh.normals {
        for v in n {
            let _ = writeln!(s, "vn {:.6} {:.6} {:.6}", v.x, v.y, v.z);
        }
    }
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        if mesh.normals.is_some() {
            let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
        } else {
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    std::fs::write(path, s).map_err(|e| err(path, format!("cannot write: {e}")))
}
