//! # Annotation: the paper's Step I, from what the robot recorded to the sparse labels D0
//!
//! `trackletmapper annotate REC` reads only sensor data (calibration, images, LiDAR scans,
//! SLAM poses, `det.txt`) — never `gt/` — and writes, under `REC/annotation/` by default:
//!
//! ```text
//! tracks.txt              ByteTrack tracks, MOTChallenge (crate::track::bytetrack)
//! tracklets3d.txt         tracks lifted to 3D on the ground, world frame ([`tracklets`])
//! ground.toml, ground.png the LiDAR ground height map, georeferenced ([`ground`]),
//!   ground_count.png        and the scans that saw each cell as ground
//! d0/ ego/                one label dataset per variant ([`labels`]):
//!   labels/000000.png       8-bit train ids, 255 = unknown (Cityscapes labelTrainIds)
//!   sources/000000.png      which source labelled each pixel (bits, docs/FORMAT.md)
//!   color/000000.png        the same in class colours
//!   overlays/000000.png     camera image blended with the colours
//!   stats.json              labelled share per class and source, skips, timings
//! traffic/                only with --rule area ([`traffic`]):
//!   usage.txt, usage.png    the area's merged usage grid (text; picture, one pixel a cell)
//!   shard.txt               this recording's own usage grid (same text format)
//! ```
//!
//! The pieces, each one module:
//! * [`lidar`] — the LiDAR scan nearest a camera frame, moved through the world to the
//!   camera pose and projected into the image (shared by ground, obstacles and tracklets).
//! * [`ground`] — a ground height map from all LiDAR scans that follows curbs and slopes.
//! * [`obstacles`] — dense obstacle masks and a dense LiDAR depth image per camera frame.
//! * [`tracklets`] — 3D tracklets (paper Eq. 2): robust LiDAR depth per tracked box, the
//!   box's bottom centre dropped onto the ground, outliers rejected, smoothed per track.
//! * [`labels`] — footprints of the ego path and the tracklets painted with the core's
//!   annotator (occlusion-tested against the LiDAR depth), obstacles on top.
//! * [`traffic`] — the area traffic map (`--rule area`, issue #36): every run's ego path
//!   and tracklets fused into a world-space usage grid (walker / vehicle passes per cell),
//!   merged over the runs of an area; each ground pixel is labelled from its cell.
//! * [`stage`] — runs them in order over a recording and writes the outputs atomically.
//!
//! Owns: the sparse label datasets (D0, ego) and the LiDAR ground map, from sensor data.
//! Must not: read `gt/` (the `annotate_stage` test runs it with `gt/` deleted), or train
//! and map (those stages read its outputs from disk).

pub mod ground;
pub mod labels;
pub mod lidar;
pub mod obstacles;
pub mod stage;
pub mod tracklets;
pub mod traffic;

use std::path::PathBuf;

/// What can go wrong in the annotation stage. Every variant names the file or recording.
#[derive(Debug, thiserror::Error)]
pub enum AnnotateError {
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    /// Input that cannot be annotated (`path` names the file or recording).
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

impl AnnotateError {
    pub fn invalid(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        AnnotateError::Invalid {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
