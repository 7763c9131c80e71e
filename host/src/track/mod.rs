//! # Tracking: detections → tracklets, and the metrics that grade them
//!
//! * [`bytetrack`] — ByteTrack (Zhang et al., ECCV 2022): a constant-velocity Kalman filter
//!   on `(cx, cy, aspect, h)` per track and two-stage association (high-score detections
//!   first, then low-score ones against the still-unmatched tracks) with the Hungarian
//!   method on IoU cost, run per class. Input and output are MOTChallenge rows
//!   ([`crate::recording::Detection`]); output ids are ≥ 1 and unique across classes.
//! * [`metrics`] — CLEAR MOT (MOTA, MOTP, ID switches), IDF1 and HOTA, computed by our own
//!   code and tested against `py-motmetrics` and TrackEval. Used by `annotate` (to report
//!   how well the tracker did where ground truth exists) and by `eval`.
//!
//! * [`assign`] — the f64 Hungarian solver both use (scipy's algorithm and tie-breaking).
//!
//! Neither module reads a recording: both work on in-memory MOT rows, so the same code
//! grades our tracker, a user's tracker output, or KITTI tracking labels.
//!
//! Owns: the tracker and the tracking metrics on in-memory MOT rows. Must not: read files
//! or `gt/` directly.

pub mod assign;
pub mod bytetrack;
pub mod kalman;
pub mod metrics;
