//! # Ground truth: the one door to `gt/`
//!
//! The rule: a recording's ground truth (`gt/labels`, `gt/depth`, `gt/poses.txt`,
//! `gt/tracks.txt`, `gt/agents.txt`, `gt/bev.*`) is read by evaluation and by tests, and by
//! nothing else. The methods that parse those files live on
//! [`Recording`](crate::recording::Recording) next to the rest of the format (and
//! [`crate::synth`] writes them), but library code outside `eval/` calls the functions here
//! instead: the validation IoU during training, the `gt` / `oracle-*` label sources of the
//! ablations, and the ground-truth panels of the demo report's pictures. That keeps every
//! use of ground truth findable in one place (`grep -rn "truth::" host/src`) and makes it
//! plain that no method (annotation, mapping, planning) sees it.
//!
//! These are thin wrappers on purpose: they read exactly what the `Recording` readers read,
//! so moving a caller here changes no figure.

use image::GrayImage;

use crate::recording::{layout, AgentState, BevMap, Detection, PoseTrack, Recording, Result};

/// Whether the recording has dense ground-truth label images (`gt/labels/000000.png`).
/// Synthetic recordings do; imported ones (KITTI, bags) do not.
pub fn has_labels(rec: &Recording) -> bool {
    rec.path(&layout::gt_label(0)).is_file()
}

/// Whether the recording carries the ground-truth BEV map (and so the rest of `gt/`).
pub fn has_bev(rec: &Recording) -> bool {
    rec.has_ground_truth()
}

/// Ground-truth train-id label image of camera frame `i` (255 = unknown).
pub fn labels(rec: &Recording, i: usize) -> Result<GrayImage> {
    rec.gt_labels(i)
}

/// Ground-truth depth of camera frame `i`, metres (optical z; 0 = no depth).
pub fn depth(rec: &Recording, i: usize) -> Result<Vec<f32>> {
    rec.gt_depth(i)
}

/// Ground-truth `world_from_base` track (no drift).
pub fn poses(rec: &Recording) -> Result<PoseTrack> {
    rec.gt_poses()
}

/// Ground-truth instance tracks (MOTChallenge gt format, boxes in camera frames).
pub fn tracks(rec: &Recording) -> Result<Vec<Detection>> {
    rec.gt_tracks()
}

/// Ground-truth 3D agent states (world frame) at each camera timestamp.
pub fn agents(rec: &Recording) -> Result<Vec<AgentState>> {
    rec.gt_agents()
}

/// The ground-truth BEV surface map (world frame, train ids).
pub fn bev(rec: &Recording) -> Result<BevMap> {
    rec.gt_bev()
}
