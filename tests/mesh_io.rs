//! Mesh files: round trips in every format, units, normals, and the corpus of broken files.

use scolio_studio::io::mesh_io::{
    MeshFormat, Units, load_mesh, parse_mesh, write_obj, write_ply, write_stl,
};
use scolio_studio::patient::mesh::TriMesh;
use scolio_studio::patient::synthetic::{SyntheticPatient, generate};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("scolio-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn small_torso() -> TriMesh {
    let p = SyntheticPatient {
        rows: 30,
        columns: 40,
        ..SyntheticPatient::right_thoracic()
    };
    let mut m = generate(&p).surface;
    m.compute_normals();
    m
}

/// Same surface: equal area and bounds (to f32 precision) and the same number of triangles.
fn assert_same_surface(a: &TriMesh, b: &TriMesh, what: &str) {
    assert_eq!(a.triangles.len(), b.triangles.len(), "{what}");
    assert!(
        (a.area() - b.area()).abs() < 1e-6 * a.area(),
        "{what}: {} vs {}",
        a.area(),
        b.area()
    );
    let ((la, ha), (lb, hb)) = (a.bounds(), b.bounds());
    assert!((la - lb).norm() < 1e-6 && (ha - hb).norm() < 1e-6, "{what}");
    assert!(
        (a.signed_volume() - b.signed_volume()).abs() < 1e-6,
        "{what}: orientation kept"
    );
}

#[test]
fn round_trips_in_every_format() {
    let m = small_torso();
    for (name, format) in [
        ("t.ply", MeshFormat::Ply),
        ("t.obj", MeshFormat::Obj),
        ("t.stl", MeshFormat::Stl),
    ] {
        let path = tmp(name);
        match format {
            MeshFormat::Ply => write_ply(&path, &m, &["synthetic"]).unwrap(),
            MeshFormat::Obj => write_obj(&path, &m).unwrap(),
            MeshFormat::Stl => write_stl(&path, &m, 1.0).unwrap(),
        }
        let back = load_mesh(&path, None).unwrap();
        assert_eq!(back.format, format);
        assert_eq!(back.units, Units::Metres);
        assert_same_surface(&m, &back.mesh, name);
        assert_eq!(back.normals_from_file, format != MeshFormat::Stl, "{name}");
        assert!(
            back.warnings.iter().any(|w| w.contains("2 hole")),
            "{name}: {:?}",
            back.warnings
        );
    }
}

#[test]
fn millimetres_are_detected_and_can_be_overridden() {
    let m = small_torso();
    let path = tmp("mm.stl");
    write_stl(&path, &m, 1000.0).unwrap();
    let back = load_mesh(&path, None).unwrap();
    assert_eq!(
        (back.units, back.units_detected),
        (Units::Millimetres, true)
    );
    assert_same_surface(&m, &back.mesh, "mm");
    let forced = load_mesh(&path, Some(Units::Metres)).unwrap();
    assert!((forced.mesh.bounds().1 - forced.mesh.bounds().0).max() > 100.0);
}

#[test]
fn ascii_ply_and_ascii_stl_load() {
    let ply = "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255\n1 0 0 0\n1 1 0 0\n0 1 0 0\n4 0 1 2 3\n3 0 2 1\n";
    let m = parse_mesh(ply.as_bytes(), MeshFormat::Ply, Path::new("quad.ply"), None).unwrap();
    assert_eq!(
        m.mesh.triangles.len(),
        3,
        "a quad is two triangles, plus one"
    );
    let stl = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
    let m = parse_mesh(stl.as_bytes(), MeshFormat::Stl, Path::new("t.stl"), None).unwrap();
    assert_eq!((m.mesh.triangles.len(), m.mesh.positions.len()), (1, 3));
    // Computed normals point along +z for this counter-clockwise triangle.
    assert!((m.mesh.normals.unwrap()[0].z - 1.0).abs() < 1e-12);
}

#[test]
fn every_broken_file_is_refused_with_its_name_and_the_cause() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/broken");
    let expect = [
        ("truncated_binary.stl", "truncated"),
        ("huge_count_binary.stl", "claims 40000000 triangles"),
        ("nan_vertex_binary.stl", "NaN or infinite"),
        ("empty.stl", "not an STL file"),
        ("garbage.stl", "not an STL file"),
        ("ascii_unterminated.stl", "STL"),
        ("wrong_magic.ply", "magic"),
        ("nan_vertex_binary.ply", "NaN or infinite"),
        ("inf_vertex_binary.ply", "NaN or infinite"),
        ("nan_text_vertex.ply", "PLY vertices: Line 1"),
        ("inf_text_vertex.ply", "PLY vertices: Line 1"),
        ("index_out_of_range.ply", "refers to vertex 7"),
        ("negative_index.ply", "refers to vertex -1"),
        ("no_faces.ply", "no faces"),
        ("truncated.ply", "PLY"),
        ("claims_2gb.ply", "only"),
        ("two_vertex_face.ply", "at least 3"),
        ("bad_header.ply", "PLY header"),
        ("nan_vertex.obj", "NaN or infinite"),
        ("index_out_of_range.obj", "OBJ"),
        ("no_faces.obj", "no faces"),
        ("garbage.obj", "OBJ"),
    ];
    let mut seen = 0;
    for (name, cause) in expect {
        let path = dir.join(name);
        let e = load_mesh(&path, None).expect_err(name).to_string();
        assert!(e.contains(name), "{name}: {e}");
        assert!(e.contains(cause), "{name}: expected \"{cause}\" in: {e}");
        seen += 1;
    }
    let files = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|f| !f.as_ref().unwrap().path().ends_with("README.md"))
        .count();
    assert_eq!(seen, files, "every file of the corpus is checked");
    assert!(
        load_mesh(Path::new("/nonexistent/scan.ply"), None)
            .unwrap_err()
            .to_string()
            .contains("cannot read")
    );
    assert!(
        load_mesh(&dir.join("README.md"), None)
            .unwrap_err()
            .to_string()
            .contains("unknown mesh format")
    );
}

#[test]
fn holes_and_non_manifold_edges_are_warnings_and_the_mesh_loads() {
    // Three triangles sharing the edge 0-1 (non-manifold), all open (holes).
    let ply = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nelement face 3\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n3 0 1 2\n3 1 0 3\n3 0 1 4\n";
    let m = parse_mesh(ply.as_bytes(), MeshFormat::Ply, Path::new("fin.ply"), None).unwrap();
    assert_eq!(m.mesh.triangles.len(), 3);
    assert!(
        m.warnings.iter().any(|w| w.contains("1 non-manifold edge")),
        "{:?}",
        m.warnings
    );
    assert!(
        m.warnings.iter().any(|w| w.contains("hole")),
        "{:?}",
        m.warnings
    );
}
