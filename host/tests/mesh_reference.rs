//! The semantic mesh against outside references.
//!
//! - Triangulation and Taubin smoothing against `host/tests/fixtures/mesh/taubin_trimesh.json`,
//!   made by `scripts/reference/taubin_trimesh.py` (an independent Python triangulation by
//!   the same documented rule, then `trimesh.smoothing.filter_taubin(lamb=0.5, nu=0.53)` for
//!   10 and 3 iterations). Regenerate: `python scripts/reference/taubin_trimesh.py
//!   host/tests/fixtures/mesh/taubin_trimesh.json`.
//! - Our `mesh.ply` loaded by trimesh (`scripts/reference/ply_check_trimesh.py`), run with
//!   `TRACKLETMAPPER_PYTHON`, else `<workspace>/.venv/bin/python`. Without a Python that
//!   test fails rather than skips: a reference that silently does not run is no reference.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use serde::Deserialize;
use trackletmapper::mesh::{
    read_ply, taubin, triangulate, write_ply, GridFrame, MeshCell, SemanticMesh,
};
use trackletmapper_core::classes::train_id_colour;
use trackletmapper_core::grid::CellCoord;

use common::{python, workspace};

#[derive(Deserialize)]
struct Fixture {
    frame: GridFrame,
    cells: Vec<(i32, i32, f64, [f64; 4])>,
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
    isolated: Vec<usize>,
    nu: f64,
    lamb: f64,
    taubin: Vec<Run>,
}

#[derive(Deserialize)]
struct Run {
    iterations: u32,
    vertices: Vec<[f64; 3]>,
}

fn fixture() -> Fixture {
    let path = workspace().join("host/tests/fixtures/mesh/taubin_trimesh.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn cells(f: &Fixture) -> Vec<MeshCell> {
    f.cells
        .iter()
        .map(|&(x, y, height_m, p)| MeshCell {
            cell: CellCoord::new(x, y),
            height_m,
            probabilities: p.map(|v| v as f32),
        })
        .collect()
}

#[test]
fn triangulation_matches_the_reference() {
    let f = fixture();
    let mesh = triangulate(&cells(&f), &f.frame).unwrap();
    assert_eq!(mesh.positions.len(), f.vertices.len());
    for (v, (got, want)) in mesh.positions.iter().zip(&f.vertices).enumerate() {
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() <= 1e-12,
                "vertex {v}: {got:?} vs {want:?}"
            );
        }
    }
    assert_eq!(mesh.faces.len(), f.faces.len());
    assert_eq!(
        mesh.faces, f.faces,
        "faces differ (same documented order on both sides)"
    );
    // The fixture exercises both diagonals, gaps and isolated cells.
    let a_c = f
        .faces
        .windows(2)
        .filter(|w| w[0][0] == w[1][0] && w[0][2] == w[1][1])
        .count();
    assert!(a_c > 0 && a_c * 2 < f.faces.len(), "{a_c} a–c diagonals");
    assert!(!f.isolated.is_empty());
}

#[test]
fn taubin_matches_trimesh_filter_taubin() {
    let f = fixture();
    let original = triangulate(&cells(&f), &f.frame).unwrap();
    for run in &f.taubin {
        let mut mesh = original.clone();
        taubin(&mut mesh, f.lamb, -f.nu, run.iterations).unwrap();
        assert_eq!(mesh.probabilities, original.probabilities);
        assert_eq!(mesh.faces, original.faces);
        let mut worst = 0.0f64;
        for v in 0..mesh.positions.len() {
            let (got, want, before) = (mesh.positions[v], run.vertices[v], original.positions[v]);
            if f.isolated.contains(&v) {
                // Documented deviation: trimesh pulls faceless vertices to the origin.
                assert_eq!(got, before, "isolated vertex {v} moved");
                assert_ne!(want, before, "trimesh no longer moves isolated vertex {v}?");
                continue;
            }
            for k in 0..3 {
                let err = (got[k] - want[k]).abs();
                // 1e-5 relative to the coordinate, and far tighter in absolute terms.
                assert!(
                    err <= 1e-5 * want[k].abs().max(1.0) && err <= 1e-9,
                    "{} iterations, vertex {v}: {got:?} vs trimesh {want:?}",
                    run.iterations
                );
                worst = worst.max(err);
            }
        }
        // The smoothing did something measurable that the comparison has to match.
        let moved = mesh
            .positions
            .iter()
            .zip(&original.positions)
            .map(|(a, b)| (a[2] - b[2]).abs())
            .fold(0.0, f64::max);
        assert!(moved > 1e-3, "smoothing moved nothing ({moved})");
        eprintln!(
            "{} iterations: max |ours − trimesh| = {worst:.2e} m",
            run.iterations
        );
    }
}

#[test]
fn our_ply_loads_in_trimesh() {
    let f = fixture();
    let mut mesh = triangulate(&cells(&f), &f.frame).unwrap();
    taubin(&mut mesh, 0.5, -0.53, 10).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mesh.ply");
    write_ply(&path, &mesh).unwrap();
    assert_eq!(read_ply(&path).unwrap(), mesh);

    let script = workspace().join("scripts/reference/ply_check_trimesh.py");
    let out = std::process::Command::new(python("trimesh"))
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["type"], "Trimesh");
    assert_eq!(report["vertices"], mesh.positions.len());
    assert_eq!(report["faces"], mesh.faces.len());
    assert_eq!(report["vertex_dtype"], "float64");
    assert_eq!(report["argmax_matches_class"], true);
    let mut histogram = [0usize; 4];
    for v in 0..mesh.positions.len() {
        histogram[mesh.class_of(v).unwrap() as usize] += 1;
    }
    for (k, &count) in histogram.iter().enumerate() {
        assert_eq!(report["class_histogram"][k.to_string()], count, "class {k}");
        if count > 0 {
            let colour = train_id_colour(k as u8);
            let want = serde_json::json!([[colour[0], colour[1], colour[2]]]);
            assert_eq!(
                report["colours"][k.to_string()],
                want,
                "colour of class {k}"
            );
        }
    }
    for k in 0..3 {
        let sum: f64 = mesh.positions.iter().map(|p| p[k]).sum();
        let theirs = report["position_sum"][k].as_f64().unwrap();
        assert!(
            (sum - theirs).abs() <= 1e-9 * sum.abs().max(1.0),
            "axis {k}"
        );
    }
    for k in 0..4 {
        let sum: f64 = mesh.probabilities.iter().map(|p| f64::from(p[k])).sum();
        let theirs = report["probability_sums"][k].as_f64().unwrap();
        assert!((sum - theirs).abs() <= 1e-9 * sum.max(1.0), "class {k}");
    }
    let index_sum: u64 = mesh.faces.iter().flatten().map(|&i| u64::from(i)).sum();
    assert_eq!(report["face_index_sum"], index_sum);
    assert_eq!(report["first_face"], serde_json::json!(mesh.faces[0]));
}

#[test]
fn empty_mesh_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mesh.ply");
    write_ply(&path, &SemanticMesh::default()).unwrap();
    assert_eq!(read_ply(&path).unwrap(), SemanticMesh::default());
}
