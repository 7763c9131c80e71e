//! # Semantic mesh: the ground-surface map as a smoothed triangle mesh
//!
//! The mapping stage keeps, per observed map cell, a fused class distribution and a ground
//! height. This module turns those cells into a triangle mesh whose vertices carry the class
//! probabilities (paper §3.3: "triangulate observed cell centres, Taubin smoothing"), writes
//! it as PLY and is what the reprojection stage renders into the cameras.
//!
//! The type every part shares is [`SemanticMesh`]: world-frame vertex positions (f64,
//! metres), per-vertex class probabilities in train-id order, and triangles.

use trackletmapper_core::classes::NUM_CLASSES;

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
}
