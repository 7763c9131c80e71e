//! # Ground truth: the one door to `gt/`
//!
//! The rule: a recording's ground truth (`gt/labels`, `gt/depth`, `gt/poses.txt`,
//! `gt/tracks.txt`, `gt/agents.txt`, `gt/bev.*`) is read by evaluation and by tests, and by
//! nothing else. The methods that parse those files live on
//! [`Recording`](crate::recording::Recording) next to the rest of the format (and
//! [`crate::synth`] writes them), but code outside `eval/` calls the functions here
//! instead: the `train` and `segment` commands hand [`TruthLabels`] to the segmentation
//! code (validation frames, the `gt` / `oracle-*` label sources of the ablations, the
//! stage's IoU), and the demo report's pictures show ground-truth panels. That keeps every
//! use of ground truth findable in one place (`grep -rn "truth::" host/src`) and makes it
//! plain that no method (annotation, segmentation, mapping, planning) reads it itself.
//!
//! These are thin wrappers on purpose: they read exactly what the `Recording` readers read,
//! so moving a caller here changes no figure.

use image::GrayImage;

use crate::recording::{layout, AgentState, BevMap, Detection, PoseTrack, Recording, Result};
use crate::segment::dataset::FrameLabels;
use crate::segment::SegmentError;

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

/// The dense ground-truth label images of a recording as a
/// [`FrameLabels`](crate::segment::dataset::FrameLabels): the `gt` label source of the
/// ablations, and the truth that validation frames carry.
#[derive(Clone, Copy)]
pub struct TruthLabels<'r>(&'r Recording);

impl<'r> TruthLabels<'r> {
    /// The recording's ground-truth labels, if it has them.
    pub fn find(rec: &'r Recording) -> Option<Self> {
        has_labels(rec).then_some(TruthLabels(rec))
    }

    /// The recording's ground-truth labels; otherwise an error naming the missing file and
    /// saying `why` they were needed.
    pub fn require(rec: &'r Recording, why: &str) -> std::result::Result<Self, SegmentError> {
        Self::find(rec).ok_or_else(|| {
            SegmentError::Dataset(format!(
                "{}: has no ground truth ({} missing): {why}",
                rec.root.display(),
                layout::gt_label(0),
            ))
        })
    }
}

impl FrameLabels for TruthLabels<'_> {
    fn frame_labels(&self, i: usize) -> std::result::Result<Vec<u8>, SegmentError> {
        Ok(labels(self.0, i)?.into_raw())
    }
}
