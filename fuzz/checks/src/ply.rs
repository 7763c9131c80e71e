//! Target `ply`: the semantic mesh reader (`mesh::ply::parse_ply`, the strict binary PLY
//! `trackletmapper map` writes).
//!
//! Properties: no panic; errors name the file; a mesh that parses has finite positions and
//! probabilities and in-range face indices, and writing it back gives a file that parses to
//! the same mesh (bit for bit).

use std::path::Path;

use trackletmapper::mesh::ply::{parse_ply, write_ply};

pub fn check(data: &[u8]) {
    let path = Path::new("fuzz/mesh.ply");
    let mesh = match parse_ply(path, data) {
        Ok(mesh) => mesh,
        Err(e) => {
            assert!(e.to_string().contains("mesh.ply"), "{e}");
            return;
        }
    };
    assert!(mesh.positions.iter().flatten().all(|v| v.is_finite()));
    assert!(mesh.probabilities.iter().flatten().all(|v| v.is_finite()));
    assert!(mesh
        .faces
        .iter()
        .flatten()
        .all(|&i| (i as usize) < mesh.positions.len()));
    let dir = tempfile::tempdir().expect("scratch");
    let out = dir.path().join("mesh.ply");
    write_ply(&out, &mesh).expect("a parsed mesh writes");
    let back = parse_ply(&out, &std::fs::read(&out).expect("read back")).expect("parses back");
    let bits = |m: &trackletmapper::mesh::SemanticMesh| {
        (
            m.positions
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            m.probabilities
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            m.faces.clone(),
        )
    };
    assert_eq!(bits(&back), bits(&mesh));
}
