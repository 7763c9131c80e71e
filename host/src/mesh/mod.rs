//! # Semantic mesh: the ground-surface map as a smoothed triangle mesh
//!
//! The mapping stage keeps, per observed map cell, a fused class distribution and a ground
//! height. This module turns those cells into a triangle mesh whose vertices carry the class
//! probabilities (paper §3.3: "triangulate observed cell centres, Taubin smoothing"), writes
//! it as PLY and is what the reprojection stage renders into the cameras.
//!
//! The type every part shares is [`SemanticMesh`]: world-frame vertex positions (f64,
//! metres), per-vertex class probabilities in train-id order, and triangles.
//!
//! The three steps live in their own files, each with its reasons:
//! - [`mod@triangulate`]: observed cells → mesh, regular-grid triangulation (linear, never
//!   bridges an unobserved gap);
//! - [`mod@smooth`]: Taubin λ|μ smoothing, equal to `trimesh.smoothing.filter_taubin`;
//! - [`mod@ply`]: the `mesh.ply` file (binary little endian) and its strict reader.
//!
//! Owns: the semantic mesh and `mesh.ply`. Must not: know about cameras or recordings (that
//! is `crate::reproject`).

pub mod ply;
pub mod smooth;
pub mod triangulate;

use std::path::PathBuf;

use trackletmapper_core::classes::NUM_CLASSES;

pub use ply::{read_ply, write_ply};
pub use smooth::{taubin, TaubinParams};
pub use triangulate::{triangulate, GridFrame, MeshCell};

/// A triangle mesh of the ground surface with per-vertex class probabilities.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SemanticMesh {
    /// Vertex positions in the world frame (metres).
    pub positions: Vec<[f64; 3]>,
    /// Per-vertex class probabilities, train-id order, each summing to 1.
    pub probabilities: Vec<[f32; NUM_CLASSES]>,
    /// Triangles as vertex indices, counter-clockwise seen from above (+z).
    pub faces: Vec<[u32; 3]>,
}

impl SemanticMesh {
    /// A mesh of separate triangles (vertices not shared), each all of one class (train id,
    /// probability 1): the renderer's and the exporters' test scenes.
    pub fn from_triangles(triangles: &[([[f64; 3]; 3], usize)]) -> SemanticMesh {
        let mut mesh = SemanticMesh::default();
        for (corners, class) in triangles {
            let base = mesh.positions.len() as u32;
            let mut probabilities = [0.0; NUM_CLASSES];
            if let Some(p) = probabilities.get_mut(*class) {
                *p = 1.0;
            }
            mesh.positions.extend_from_slice(corners);
            mesh.probabilities.extend([probabilities; 3]);
            mesh.faces.push([base, base + 1, base + 2]);
        }
        mesh
    }

    /// Argmax class of vertex `v` (ties to the lower train id).
    pub fn class_of(&self, v: usize) -> Option<u8> {
        let p = self.probabilities.get(v)?;
        let mut best = 0usize;
        for k in 1..NUM_CLASSES {
            if p[k] > p[best] {
                best = k;
            }
        }
        Some(best as u8)
    }

    /// Checks the invariants every consumer relies on: one probability vector per vertex
    /// and every face index naming an existing vertex.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.positions.len() != self.probabilities.len() {
            return Err(MeshError::Inconsistent {
                positions: self.positions.len(),
                probabilities: self.probabilities.len(),
            });
        }
        let vertex_count = self.positions.len();
        for (face, corners) in self.faces.iter().enumerate() {
            for &index in corners {
                if index as usize >= vertex_count {
                    return Err(MeshError::FaceIndex {
                        face,
                        index: i64::from(index),
                        vertex_count,
                    });
                }
            }
        }
        Ok(())
    }
}

/// Errors of triangulation, smoothing and the PLY file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The same map cell was given twice to the triangulation.
    #[error("cell ({x}, {y}) is given more than once; each observed cell must appear once")]
    DuplicateCell { x: i32, y: i32 },
    /// A cell's height or probabilities are NaN or infinite.
    #[error("cell ({x}, {y}): {field} is {value}, expected a finite number")]
    NonFiniteCell {
        x: i32,
        y: i32,
        field: &'static str,
        value: f64,
    },
    /// The metric frame of the map is unusable.
    #[error("grid frame: {field} is {value}, expected {expected}")]
    BadFrame {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// More vertices than a `u32` face index (or the PLY's `int`) can address.
    #[error("{count} vertices: more than the {max} a face index can address")]
    TooManyVertices { count: usize, max: usize },
    /// More faces than the smoothing's u32 edge offsets can address.
    #[error("{count} faces: more than the {max} the smoothing can handle")]
    TooManyFaces { count: usize, max: usize },
    /// A smoothing parameter is unusable.
    #[error("taubin: {field} is {value}, expected {expected}")]
    BadParameter {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// `positions` and `probabilities` differ in length.
    #[error("mesh has {positions} positions but {probabilities} probability vectors, expected one per vertex")]
    Inconsistent {
        positions: usize,
        probabilities: usize,
    },
    /// A face names a vertex that does not exist.
    #[error(
        "face {face} names vertex {index}, expected an index below the vertex count {vertex_count}"
    )]
    FaceIndex {
        face: usize,
        index: i64,
        vertex_count: usize,
    },
    /// Writing the PLY failed.
    #[error(transparent)]
    Write(#[from] crate::fsutil::PathError),
    /// Reading the PLY failed at the OS level.
    #[error("{path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The PLY is not the `mesh.ply` layout this crate writes.
    #[error("{path}: {detail}")]
    PlyFormat { path: PathBuf, detail: String },
    /// A face in the PLY names a vertex that does not exist.
    #[error("{path}: face {face} names vertex {index}, expected an index in 0..{vertex_count}")]
    PlyFaceIndex {
        path: PathBuf,
        face: usize,
        index: i64,
        vertex_count: usize,
    },
    /// The PLY ends before the data its header announces.
    #[error("{path}: truncated in {element} data: expected {expected} bytes after the header, found {found}")]
    PlyTruncated {
        path: PathBuf,
        element: &'static str,
        expected: u64,
        found: u64,
    },
}
