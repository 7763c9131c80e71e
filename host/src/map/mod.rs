//! # Mapping: the paper's Step II, a global ground-surface map from a model's predictions
//!
//! `trackletmapper map REC... --model M.onnx --out MAP` runs the model on every camera
//! frame, back-projects each pixel's class probabilities onto the annotation stage's
//! LiDAR ground surface, averages the pixels per cell and frame, and fuses one
//! observation per cell per frame into a tiled map of the core's log-odds grids with a
//! ground-height layer. It reads the recordings' sensors, the annotation stage's ground
//! map and the model — never `gt/`. Output directory (docs/FORMAT.md "Map directory"):
//!
//! ```text
//! map.toml                 manifest: cell size, clamp, the recordings fused (resume keys)
//! shards/NNN-NAME.bin      one fused map per recording (resume: finished ones are reused)
//! cells.bin                the merged map, every observed cell ([`store`])
//! bev.png                  class colours, unobserved black          ([`export`])
//! bev_train_ids.png, bev.toml   train ids + georeferencing (like gt/bev.toml)
//! entropy.png, count.png   per-cell entropy and observation count
//! costmap.pgm, costmap.yaml     ROS map_server map (mode raw, nav2 costs)
//! mesh.ply                 the smoothed semantic mesh (crate::mesh)
//! map.json                 what was fused, pixel accounting, timings
//! ```
//!
//! The pieces: [`observe`] (pixels → per-frame cell samples, shared with `coproc`),
//! [`tiles`] (the tiled map of core grids), [`store`] (cell files), [`export`] (rasters
//! and the costmap), [`stage`] (the driver: resume, shards, merge, exports).
//!
//! Owns: the fused map directory and its exports. Must not: read `gt/` (the `map_stage`
//! test runs it with `gt/` deleted), or fuse its own way — back-projection and fusion are
//! the core's (`LogOddsGrid`), shared with `coproc`.

pub mod export;
pub mod observe;
pub mod stage;
pub mod store;
pub mod sums;
pub mod tiles;

use std::path::PathBuf;

/// What can go wrong while mapping. Every variant names the file or what was expected.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Annotate(#[from] crate::annotate::AnnotateError),
    #[error(transparent)]
    Segment(#[from] crate::segment::SegmentError),
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error(transparent)]
    Tiles(#[from] tiles::TileError),
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// Input that cannot be mapped (`path` names the file or directory).
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    /// A configuration value out of range.
    #[error("map configuration: {0}")]
    Config(String),
}

impl MapError {
    pub fn invalid(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        MapError::Invalid {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
