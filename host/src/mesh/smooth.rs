//! # Taubin λ|μ smoothing of the mesh
//!
//! The paper smooths the triangulated map with Taubin's filter (shrink with λ > 0, then
//! inflate with μ < −λ, alternately), which removes the height noise of single cells
//! without the shrinking of plain Laplacian smoothing. We reproduce
//! `trimesh.smoothing.filter_taubin(mesh, lamb=λ, nu=−μ, iterations=N)` (trimesh 5.2.5)
//! exactly, so the Python ecosystem is the reference (`tests/mesh_reference.rs`):
//!
//! - iteration `k = 0, 1, …`: `Δ = L·V − V`, then `V += λ·Δ` for even `k`, `V += μ·Δ` for
//!   odd `k` (trimesh writes `V -= nu·Δ`, so its `nu` is our `−μ`); all three coordinates
//!   move, as in trimesh;
//! - `L` is trimesh's `laplacian_calculation(mesh, equal_weight=True)`: the equal-weight
//!   average over the vertex's neighbours in `graph.edges_to_coo(mesh.edges)`, where
//!   `mesh.edges` are the **directed** face edges `a→b, b→c, c→a`. Inside the mesh every edge
//!   appears in both directions; on the boundary only in the one that keeps the face on its
//!   left, so a boundary vertex averages over its interior neighbours and the *next*
//!   boundary vertex only. That is trimesh's behaviour, kept deliberately.
//!
//! Two cases where trimesh misbehaves and we do not (neither arises from a well-formed
//! [`triangulate`](super::triangulate()) output except the first):
//! - a vertex in no face (an observed cell without an observed 2 × 2 neighbourhood): trimesh
//!   gives it an empty row, so it is pulled towards the world origin (and a trailing one
//!   makes the operator too small to apply at all); we leave it where it is;
//! - a directed edge repeated by several faces (non-manifold input): trimesh counts it in
//!   the degree but only once in the average, so the row no longer sums to 1; we average
//!   over the distinct neighbours.
//!
//! The operator is built once as CSR (row offsets + neighbour indices, `1/degree` per row),
//! then each iteration is one pass over it into a second buffer: O(iterations · edges),
//! no allocation inside the loop, vertices in parallel chunks (rayon; every vertex reads
//! only the previous iteration, so the result is the same for any thread count).
//! Probabilities and faces are untouched.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{MeshError, SemanticMesh};

/// Taubin parameters: `lambda > 0` shrinks, `mu < -lambda` inflates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaubinParams {
    pub lambda: f64,
    pub mu: f64,
    pub iterations: u32,
}

impl Default for TaubinParams {
    /// λ 0.5, μ −0.53 (trimesh `lamb=0.5, nu=0.53`), 10 iterations.
    fn default() -> Self {
        TaubinParams {
            lambda: 0.5,
            mu: -0.53,
            iterations: 10,
        }
    }
}

impl TaubinParams {
    /// Smooths `mesh` in place with these parameters (see [`taubin`]).
    pub fn apply(&self, mesh: &mut SemanticMesh) -> Result<(), MeshError> {
        taubin(mesh, self.lambda, self.mu, self.iterations)
    }
}

/// The neighbour graph as compressed sparse rows.
struct Neighbours {
    /// `offsets[v]..offsets[v + 1]` indexes `targets` for vertex v.
    offsets: Vec<u32>,
    targets: Vec<u32>,
}

impl Neighbours {
    /// Distinct out-neighbours over the directed face edges (trimesh's `mesh.edges`).
    /// Faces must have been validated against `vertex_count`, and `3 · faces ≤ u32::MAX`.
    fn from_faces(vertex_count: usize, faces: &[[u32; 3]]) -> Self {
        let mut degree = vec![0u32; vertex_count + 1];
        for f in faces {
            for &v in f {
                degree[v as usize + 1] += 1;
            }
        }
        // Prefix sums: the caller checked 3 · faces ≤ u32::MAX, so they fit.
        for v in 0..vertex_count {
            degree[v + 1] += degree[v];
        }
        let mut offsets = degree;
        let mut fill = offsets.clone();
        let mut targets = vec![0u32; faces.len() * 3];
        for &[a, b, c] in faces {
            for (from, to) in [(a, b), (b, c), (c, a)] {
                let slot = &mut fill[from as usize];
                targets[*slot as usize] = to;
                *slot += 1;
            }
        }
        // Drop repeated neighbours within each row (rows are tiny: sort in place), and
        // compact.
        let mut write = 0usize;
        for v in 0..vertex_count {
            let (lo, hi) = (offsets[v] as usize, offsets[v + 1] as usize);
            let row_start = write;
            targets[lo..hi].sort_unstable();
            for k in lo..hi {
                let t = targets[k];
                if write == row_start || targets[write - 1] != t {
                    targets[write] = t;
                    write += 1;
                }
            }
            offsets[v] = row_start as u32;
        }
        offsets[vertex_count] = write as u32;
        targets.truncate(write);
        Neighbours { offsets, targets }
    }
}

/// Vertices per parallel task: large enough to amortise scheduling, small enough to balance.
const CHUNK: usize = 8192;

/// One Laplacian step for vertex `v`: `p + step · (mean of neighbours − p)`, with the
/// neighbour mean accumulated as `Σ (1/d) · q` in neighbour-index order, as scipy's sparse
/// product does (so results equal trimesh's to the last bit on our meshes).
#[inline]
fn smoothed_vertex(
    source: &[[f64; 3]],
    graph: &Neighbours,
    weight: f64,
    v: usize,
    step: f64,
) -> [f64; 3] {
    let (lo, hi) = (graph.offsets[v] as usize, graph.offsets[v + 1] as usize);
    let p = source[v];
    if lo == hi {
        return p; // in no face: stays put (module doc)
    }
    let mut sum = [0.0f64; 3];
    for &t in &graph.targets[lo..hi] {
        let q = source[t as usize];
        sum[0] += weight * q[0];
        sum[1] += weight * q[1];
        sum[2] += weight * q[2];
    }
    [
        p[0] + step * (sum[0] - p[0]),
        p[1] + step * (sum[1] - p[1]),
        p[2] + step * (sum[2] - p[2]),
    ]
}

/// Taubin smoothing, in place: `iterations` alternating steps `λ, μ, λ, …` (module doc).
/// Errors if the mesh is inconsistent (see [`SemanticMesh::validate`]) or too large for
/// u32 edge offsets; non-finite parameters are refused as well.
pub fn taubin(
    mesh: &mut SemanticMesh,
    lambda: f64,
    mu: f64,
    iterations: u32,
) -> Result<(), MeshError> {
    mesh.validate()?;
    for (field, value) in [("lambda", lambda), ("mu", mu)] {
        if !value.is_finite() {
            return Err(MeshError::BadParameter {
                field,
                value,
                expected: "a finite number",
            });
        }
    }
    let max_faces = u32::MAX as usize / 3;
    if mesh.faces.len() > max_faces {
        return Err(MeshError::TooManyFaces {
            count: mesh.faces.len(),
            max: max_faces,
        });
    }
    if iterations == 0 || mesh.faces.is_empty() {
        return Ok(());
    }
    let n = mesh.positions.len();
    let graph = Neighbours::from_faces(n, &mesh.faces);
    let inverse_degree: Vec<f64> = (0..n)
        .map(|v| {
            let d = graph.offsets[v + 1] - graph.offsets[v];
            if d == 0 {
                0.0
            } else {
                1.0 / f64::from(d)
            }
        })
        .collect();

    let mut current = std::mem::take(&mut mesh.positions);
    let mut next = current.clone();
    for k in 0..iterations {
        let step = if k % 2 == 0 { lambda } else { mu };
        let source = &current;
        // Each vertex reads only `source`, so chunks run in parallel and the result does not
        // depend on the thread count.
        next.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(chunk, out)| {
                let first = chunk * CHUNK;
                for (i, slot) in out.iter_mut().enumerate() {
                    let v = first + i;
                    *slot = smoothed_vertex(source, &graph, inverse_degree[v], v, step);
                }
            });
        std::mem::swap(&mut current, &mut next);
    }
    mesh.positions = current;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mesh(positions: Vec<[f64; 3]>, faces: Vec<[u32; 3]>) -> SemanticMesh {
        SemanticMesh {
            probabilities: vec![[0.25; 4]; positions.len()],
            positions,
            faces,
        }
    }

    /// The values trimesh 5.2.5 prints for this mesh with `filter_taubin(m, lamb=0.5,
    /// nu=0.53, iterations=3)` (vertex 4 excluded: trimesh pulls that faceless vertex to
    /// the origin, we keep it).
    #[test]
    fn matches_trimesh_on_a_hand_mesh() {
        let mut m = mesh(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 1.0],
                [0.0, 1.0, 2.0],
                [1.0, 1.0, 0.5],
                [5.0, 5.0, 5.0],
                [2.0, 0.0, 0.0],
            ],
            vec![[0, 1, 3], [0, 3, 2], [1, 5, 3]],
        );
        let probabilities = m.probabilities.clone();
        taubin(&mut m, 0.5, -0.53, 3).unwrap();
        let expected = [
            [0.64083333, 0.29895833, 0.47604167],
            [1.33229167, 0.35041667, 0.54041667],
            [-0.00395833, 0.38604167, 0.7703125],
            [0.57715278, 0.56256944, 0.7690625],
            [5.0, 5.0, 5.0],
            [1.32625, 0.6275, 0.38958333],
        ];
        for (got, want) in m.positions.iter().zip(expected) {
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 1e-7, "{got:?} vs {want:?}");
            }
        }
        assert_eq!(m.probabilities, probabilities);
    }

    #[test]
    fn repeated_directed_edges_count_once() {
        let positions = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [1.0, 1.0, 2.0]];
        let mut once = mesh(positions.clone(), vec![[0, 1, 2]]);
        let mut twice = mesh(positions, vec![[0, 1, 2], [1, 2, 0]]);
        taubin(&mut once, 0.5, -0.53, 4).unwrap();
        taubin(&mut twice, 0.5, -0.53, 4).unwrap();
        assert_eq!(once.positions, twice.positions);
    }

    #[test]
    fn bad_meshes_and_parameters_are_errors() {
        let mut m = mesh(vec![[0.0; 3]; 2], vec![[0, 1, 2]]);
        assert!(matches!(
            taubin(&mut m, 0.5, -0.53, 1),
            Err(MeshError::FaceIndex { index: 2, .. })
        ));
        let mut m = mesh(vec![[0.0; 3]; 3], vec![[0, 1, 2]]);
        assert!(matches!(
            taubin(&mut m, f64::NAN, -0.53, 1),
            Err(MeshError::BadParameter {
                field: "lambda",
                ..
            })
        ));
        let mut empty = SemanticMesh::default();
        taubin(&mut empty, 0.5, -0.53, 10).unwrap();
        assert_eq!(empty, SemanticMesh::default());
    }

    #[test]
    fn params_default_and_serde() {
        let p: TaubinParams = toml::from_str("iterations = 4").unwrap();
        assert_eq!(
            p,
            TaubinParams {
                iterations: 4,
                ..TaubinParams::default()
            }
        );
        assert_eq!(TaubinParams::default().mu, -0.53);
    }
}
