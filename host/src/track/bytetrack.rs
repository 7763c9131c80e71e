//! ByteTrack (Zhang et al., ECCV 2022): online multi-object tracking that associates
//! *every* detection box, the low-score ones included.
//!
//! Follows `BYTETracker.update` of the reference implementation
//! (`ifzhang/ByteTrack`, `yolox/tracker/byte_tracker.py`) step by step, per frame and per
//! class:
//!
//! 1. Split the frame's detections into high (`score > track_thresh`) and low
//!    (`low_thresh < score ≤ track_thresh`) ones.
//! 2. Predict every *tracked* (activated) and *lost* track one frame with the Kalman filter
//!    ([`super::kalman`]; a lost track's height velocity is zeroed first, as the reference).
//!    First association: those tracks against the high detections, cost `1 − IoU·score`
//!    (`fuse_score`), Hungarian with lapjv's cost limit `match_thresh`
//!    ([`assign_with_limit`]). A matched lost track is re-found under its old id.
//! 3. Second association: the still-unmatched *tracked* tracks against the low detections,
//!    plain `1 − IoU`, limit `second_match_thresh`. What is still unmatched becomes lost.
//!    Low detections never start a track: they only keep existing ones alive through
//!    occlusion, which is the point of ByteTrack.
//! 4. Unconfirmed tracks (born last frame, not yet activated; not predicted, as the
//!    reference) against the remaining high detections, fused cost, limit
//!    `unconfirmed_match_thresh`; a matched one is activated, an unmatched one removed.
//! 5. Births from the remaining high detections with `score ≥ new_track_thresh`; a birth
//!    is activated at once only on frame 1, otherwise it must be confirmed next frame.
//! 6. Lost tracks not updated for more than `buffer_size = ⌊frame_rate/30 · track_buffer⌋`
//!    frames are removed; then tracked/lost pairs closer than IoU distance 0.15 are
//!    de-duplicated, keeping the longer-lived one.
//!
//! The output is what the reference's `online_targets` holds: one row per activated
//! track per frame in which it was updated, with the Kalman-filtered box (after the
//! update), the matched detection's score, the class kept and visibility −1; rows of
//! area ≤ `min_box_area` are dropped (ByteTrack's demo filter). Lost and unconfirmed
//! tracks are never output.
//!
//! Deviations from the reference, all deliberate: IoU is the continuous one (the
//! reference's `cython_bbox` adds 1 pixel to widths and heights, a legacy of integer
//! pixel boxes); a score exactly equal to `track_thresh` counts as low (the reference
//! drops it from both sets); frames run from 1 to the last frame of the input so frames
//! without detections still age the tracks; ids are renumbered 1, 2, … in order of first
//! output (the reference counts ids of never-confirmed tracks too), unique across classes.
//!
//! Mahalanobis gating is not used (IoU only, as ByteTrack). Everything is deterministic:
//! no hashing order or randomness reaches the result.
//!
//! ## A moving 5 Hz camera
//! ByteTrack was tuned on 30 fps video from (mostly) static cameras; our camera runs at
//! 5 Hz on a robot that turns, so boxes jump far between frames. Options, all off in
//! [`ByteTrackConfig::default`] (which stays equal to the original code, fixture test)
//! and on in [`ByteTrackConfig::for_camera`], the annotate stage's setting:
//! * camera-motion compensation ([`track_with_camera_motion`]): BoT-SORT's idea with
//!   the image registration replaced by the SLAM rotation between frames, `H = K R K⁻¹`
//!   ([`camera_motion_homographies`]); every track's box moves by it before association;
//! * time-aware prediction (`time_aware_kalman`, [`kalman::predict_steps`]);
//! * the detection box as output, no score fusion, a looser first-association limit;
//! * offline additions: a confirmed track's birth frame (`output_birth_frame`) and its
//!   gaps filled through the camera motion ([`interpolate_gaps`], ByteTrack's own
//!   post-process for its MOT17 results).
//!
//! `track` itself stays a pure function of the detections; the camera motion comes in
//! only as one homography per frame.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Matrix2, Matrix3, Rotation3, Vector3};

use super::assign::{assign_with_limit, CostMatrix};
use super::kalman::{self, KalmanState};
use crate::recording::{CameraIntrinsics, Detection};

/// ByteTrack's parameters. The defaults are the published MOT17 ones (30 fps); set
/// `frame_rate` to the camera's rate (the synthetic camera runs at 5 Hz), which scales
/// the lost-track buffer.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ByteTrackConfig {
    /// High-score detections (first association): `score > track_thresh`.
    pub track_thresh: f64,
    /// Low-score detections (second association): `low_thresh < score ≤ track_thresh`.
    pub low_thresh: f64,
    /// Birth threshold: an unmatched high detection starts a track if `score ≥` this.
    pub new_track_thresh: f64,
    /// First association: IoU·score cost limit.
    pub match_thresh: f64,
    /// Second association (low detections): IoU cost limit.
    pub second_match_thresh: f64,
    /// Unconfirmed tracks vs remaining high detections: IoU·score cost limit.
    pub unconfirmed_match_thresh: f64,
    /// Lost-track buffer in 30 fps frames.
    pub track_buffer: u32,
    /// Camera frames per second.
    pub frame_rate: f64,
    /// Multiply IoU by the detection score in the first and third association.
    pub fuse_score: bool,
    /// Output rows with `width · height ≤ min_box_area` (px²) are dropped.
    pub min_box_area: f64,
    /// Which box an output row carries (the reference: the filtered one).
    pub box_output: BoxOutput,
    /// Predict each camera frame as `30 / frame_rate` steps of the reference's 30 fps
    /// filter ([`kalman::predict_steps`]) instead of one step (the reference).
    pub time_aware_kalman: bool,
    /// Also output a confirmed track's first (birth) frame, with its birth detection
    /// (offline: known only once the track is confirmed a frame later). The reference
    /// never outputs a birth frame except on frame 1.
    pub output_birth_frame: bool,
    /// Fill gaps of up to this many frames inside a track (a lost track re-found) with
    /// interpolated boxes, confidence 0 (no detection behind them); 0 = off, as the
    /// reference's online output. See [`interpolate_gaps`].
    pub interpolate_gaps: u32,
}

/// The box written for a track in a frame where it was updated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BoxOutput {
    /// The Kalman state after the update (ByteTrack's `STrack.tlwh`).
    Filtered,
    /// The detection the track was matched to (Roboflow `trackers` and SORT report
    /// this). The filter's aspect ratio is deliberately stiff (process noise 1e-2), so at
    /// a low frame rate the filtered box lags shape changes the detector sees.
    Detection,
}

impl Default for ByteTrackConfig {
    fn default() -> Self {
        ByteTrackConfig {
            track_thresh: 0.5,
            low_thresh: 0.1,
            new_track_thresh: 0.6,
            match_thresh: 0.8,
            second_match_thresh: 0.5,
            unconfirmed_match_thresh: 0.7,
            track_buffer: 30,
            frame_rate: 30.0,
            fuse_score: true,
            min_box_area: 10.0,
            box_output: BoxOutput::Filtered,
            time_aware_kalman: false,
            output_birth_frame: false,
            interpolate_gaps: 0,
        }
    }
}

impl ByteTrackConfig {
    /// The MOT17 defaults with the lost-track buffer scaled to `frame_rate`.
    pub fn for_frame_rate(frame_rate: f64) -> Self {
        ByteTrackConfig {
            frame_rate,
            ..ByteTrackConfig::default()
        }
    }

    /// The annotate stage's settings for a (robot) camera at `frame_rate`, meant to run
    /// with [`track_with_camera_motion`]. Chosen on the default world's *train* run
    /// (ablation in `docs/fragments/bytetrack.md`); each departs from the MOT17 values
    /// for a reason that holds for any low-rate camera, not for that run:
    /// * `box_output: Detection` — the filter's stiff aspect ratio lags shape changes
    ///   that are large between frames 0.2 s apart;
    /// * `time_aware_kalman` — a 0.2 s step is 6 of the 30 fps steps the noise was
    ///   tuned for;
    /// * `fuse_score: false`, `match_thresh: 0.9` (IoU > 0.1, the Roboflow tracker's
    ///   default) — a box moves far between frames, so a true match's IoU is often low
    ///   and scaling it by the score drops it;
    /// * `output_birth_frame`, `interpolate_gaps = buffer_size()` — annotation is
    ///   offline: a confirmed track's first detection and the gaps it bridged (at most
    ///   the lost-track buffer, ByteTrack's 1 s) are the same object.
    pub fn for_camera(frame_rate: f64) -> Self {
        let mut cfg = ByteTrackConfig {
            box_output: BoxOutput::Detection,
            time_aware_kalman: true,
            fuse_score: false,
            match_thresh: 0.9,
            output_birth_frame: true,
            ..ByteTrackConfig::for_frame_rate(frame_rate)
        };
        cfg.interpolate_gaps = cfg.buffer_size();
        cfg
    }

    /// Frames a lost track survives: `⌊frame_rate / 30 · track_buffer⌋` (reference's `int()`).
    pub fn buffer_size(&self) -> u32 {
        (self.frame_rate / 30.0 * f64::from(self.track_buffer)).floor() as u32
    }

    fn validate(&self) -> Result<(), TrackError> {
        let named = [
            ("track_thresh", self.track_thresh),
            ("low_thresh", self.low_thresh),
            ("new_track_thresh", self.new_track_thresh),
            ("match_thresh", self.match_thresh),
            ("second_match_thresh", self.second_match_thresh),
            ("unconfirmed_match_thresh", self.unconfirmed_match_thresh),
            ("min_box_area", self.min_box_area),
        ];
        for (field, value) in named {
            if !value.is_finite() {
                return Err(TrackError::Config {
                    field,
                    value,
                    expected: "a finite number",
                });
            }
        }
        if !(self.frame_rate.is_finite() && self.frame_rate > 0.0) {
            return Err(TrackError::Config {
                field: "frame_rate",
                value: self.frame_rate,
                expected: "a finite number > 0",
            });
        }
        Ok(())
    }
}

/// Why a detection list cannot be tracked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// `index` is the 0-based position in the input slice (line `index + 1` of a
    /// `det.txt` without blank or comment lines).
    #[error("detection {index} (frame {frame}): {field} = {value}, expected {expected}")]
    InvalidDetection {
        index: usize,
        frame: u32,
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// `frame` is the 1-based frame whose homography is missing or invalid.
    #[error("camera motion: homography of frame {frame}: expected {expected}")]
    CameraMotion {
        frame: usize,
        expected: &'static str,
    },
    #[error("ByteTrack config: {field} = {value}, expected {expected}")]
    Config {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
}

/// Tracks `detections` (MOT rows, any order, ids ignored) and returns MOT track rows
/// sorted by `(frame, id)`; see the module documentation for what is output.
pub fn track(
    detections: &[Detection],
    cfg: &ByteTrackConfig,
) -> Result<Vec<Detection>, TrackError> {
    track_impl(detections, cfg, None)
}

/// [`track`] with camera-motion compensation: `frame_homographies[f - 1]` maps pixels of
/// frame `f − 1` to pixels of frame `f` (entry 0, for frame 1, is not used; give the
/// identity), e.g. [`camera_motion_homographies`]. Before association in frame `f` every
/// track's predicted box (tracked, lost and unconfirmed ones) is moved by it, as BoT-SORT
/// does with its image registration ([`warp_state`]). With all identities the result is
/// that of [`track`].
pub fn track_with_camera_motion(
    detections: &[Detection],
    cfg: &ByteTrackConfig,
    frame_homographies: &[Matrix3<f64>],
) -> Result<Vec<Detection>, TrackError> {
    let last_frame = detections.iter().map(|d| d.frame).max().unwrap_or(0) as usize;
    if frame_homographies.len() < last_frame {
        return Err(TrackError::CameraMotion {
            frame: frame_homographies.len() + 1,
            expected: "one homography per frame up to the last frame with detections",
        });
    }
    if let Some(i) = frame_homographies
        .iter()
        .position(|h| !h.iter().all(|v| v.is_finite()) || h[(2, 2)] == 0.0)
    {
        return Err(TrackError::CameraMotion {
            frame: i + 1,
            expected: "a finite homography with H[2][2] ≠ 0",
        });
    }
    track_impl(detections, cfg, Some(frame_homographies))
}

/// The rotation-only homography `H = K · R · K⁻¹` that moves a pixel of the previous
/// frame to where a static point at infinity appears now, for `camera_now_from_camera_prev`
/// rotation `R` and pinhole matrix `K` (lens distortion and translation ignored: the
/// robot turns far more than it moves between two frames, and for distant objects the
/// translation's parallax is small).
pub fn rotation_homography(
    intrinsics: &CameraIntrinsics,
    camera_now_from_camera_prev: &Rotation3<f64>,
) -> Matrix3<f64> {
    let c = intrinsics;
    let k = Matrix3::new(c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0);
    let k_inv = Matrix3::new(
        1.0 / c.fx,
        0.0,
        -c.cx / c.fx,
        0.0,
        1.0 / c.fy,
        -c.cy / c.fy,
        0.0,
        0.0,
        1.0,
    );
    k * camera_now_from_camera_prev.matrix() * k_inv
}

/// One homography per camera frame for [`track_with_camera_motion`], from each frame's
/// `world_from_camera` (SLAM poses: e.g. `annotate::lidar::world_from_camera(rec,
/// camera_times[i])`, index `i` = frame `i + 1`). The first frame, and any frame whose
/// pose or the previous frame's is unknown, gets the identity.
pub fn camera_motion_homographies(
    intrinsics: &CameraIntrinsics,
    world_from_camera: &[Option<Isometry3<f64>>],
) -> Vec<Matrix3<f64>> {
    let mut out = Vec::with_capacity(world_from_camera.len());
    for i in 0..world_from_camera.len() {
        let pair = i
            .checked_sub(1)
            .and_then(|p| world_from_camera[p].zip(world_from_camera[i]));
        out.push(match pair {
            Some((prev, now)) => {
                let now_from_prev = now.rotation.inverse() * prev.rotation;
                rotation_homography(intrinsics, &now_from_prev.to_rotation_matrix())
            }
            None => Matrix3::identity(),
        });
    }
    out
}

/// Moves a filter state by homography `h`: the centre is mapped exactly; velocities and
/// the position covariance go through the Jacobian `J` of `h` at the centre (BoT-SORT's
/// GMC applies an affine's 2×2 part the same way), the height (and its velocity and
/// variance) scales by `√|det J|`; the aspect ratio is kept. `None` if `h` sends the
/// centre to infinity (the caller keeps the state).
pub fn warp_state(state: &KalmanState, h: &Matrix3<f64>) -> Option<KalmanState> {
    let (u, v, j) = map_with_jacobian(h, state.mean[0], state.mean[1])?;
    let scale = j.determinant().abs().sqrt();
    let mut a = kalman::Covariance::identity();
    for base in [0, 4] {
        a.fixed_view_mut::<2, 2>(base, base).copy_from(&j);
        a[(base + 3, base + 3)] = scale;
    }
    let mut mean = a * state.mean;
    mean[0] = u;
    mean[1] = v;
    let covariance = a * state.covariance * a.transpose();
    if mean.iter().chain(covariance.iter()).all(|v| v.is_finite()) {
        Some(KalmanState { mean, covariance })
    } else {
        None
    }
}

/// Box `(left, top, w, h)` moved by homography `h`: centre mapped, size scaled by
/// `√|det J|` ([`warp_state`]'s linearisation).
fn warp_box(tlwh: &[f64; 4], h: &Matrix3<f64>) -> Option<[f64; 4]> {
    let (cx, cy) = (tlwh[0] + tlwh[2] / 2.0, tlwh[1] + tlwh[3] / 2.0);
    let (u, v, j) = map_with_jacobian(h, cx, cy)?;
    let s = j.determinant().abs().sqrt();
    let (w, hh) = (tlwh[2] * s, tlwh[3] * s);
    Some([u - w / 2.0, v - hh / 2.0, w, hh])
}

/// `h` applied to pixel `(x, y)`, and the map's Jacobian there; `None` at infinity.
fn map_with_jacobian(h: &Matrix3<f64>, x: f64, y: f64) -> Option<(f64, f64, Matrix2<f64>)> {
    let p = h * Vector3::new(x, y, 1.0);
    if p.z.abs() < 1e-12 {
        return None;
    }
    let (u, v) = (p.x / p.z, p.y / p.z);
    let j = Matrix2::new(
        (h[(0, 0)] - u * h[(2, 0)]) / p.z,
        (h[(0, 1)] - u * h[(2, 1)]) / p.z,
        (h[(1, 0)] - v * h[(2, 0)]) / p.z,
        (h[(1, 1)] - v * h[(2, 1)]) / p.z,
    );
    Some((u, v, j))
}

/// ByteTrack's offline post-process (`tools/interpolation.py` of the reference repo,
/// used for its MOT17/MOT20 results): inside each track, a run of at most `max_gap`
/// missing frames between two output rows is filled linearly. With camera motion the
/// two end boxes are first carried into the missing frame through the homographies
/// (forward from the earlier row, backward from the later one) and then blended by
/// time, so a pan during the gap does not drag the boxes across the image. Rows get
/// confidence 0: no detection supports them.
fn interpolate_gaps(rows: &[Row], max_gap: u32, homographies: Option<&[Matrix3<f64>]>) -> Vec<Row> {
    type Seen = Vec<(u32, [f64; 4])>;
    let mut by_track: BTreeMap<(i32, u64), Seen> = BTreeMap::new();
    for &(frame, class, id, b) in rows {
        by_track
            .entry((class, id))
            .or_default()
            .push((frame, b.tlwh));
    }
    // Homography from frame `f - 1` to `f`, identity where none is given.
    let step = |f: u32| -> Matrix3<f64> {
        homographies
            .and_then(|hs| hs.get(f as usize - 1))
            .copied()
            .unwrap_or_else(Matrix3::identity)
    };
    let mut out = Vec::new();
    for ((class, id), mut seen) in by_track {
        seen.sort_by_key(|r| r.0);
        for pair in seen.windows(2) {
            let ((a, box_a), (b, box_b)) = (pair[0], pair[1]);
            if b - a < 2 || b - a - 1 > max_gap {
                continue;
            }
            // b_from[f]: frame f → frame b, built backwards.
            let mut b_from_f = Matrix3::identity();
            let mut back: Vec<Option<Matrix3<f64>>> = Vec::new();
            for f in (a + 1..b).rev() {
                b_from_f *= step(f + 1);
                back.push(b_from_f.try_inverse());
            }
            back.reverse();
            let mut f_from_a = Matrix3::identity();
            for (k, f) in (a + 1..b).enumerate() {
                f_from_a = step(f) * f_from_a;
                let (Some(fwd), Some(bwd)) = (
                    warp_box(&box_a, &f_from_a),
                    back[k].and_then(|f_from_b| warp_box(&box_b, &f_from_b)),
                ) else {
                    continue;
                };
                let tau = f64::from(f - a) / f64::from(b - a);
                let tlwh = std::array::from_fn(|i| (1.0 - tau) * fwd[i] + tau * bwd[i]);
                out.push((f, class, id, Scored { tlwh, score: 0.0 }));
            }
        }
    }
    out
}

fn track_impl(
    detections: &[Detection],
    cfg: &ByteTrackConfig,
    homographies: Option<&[Matrix3<f64>]>,
) -> Result<Vec<Detection>, TrackError> {
    cfg.validate()?;
    // Per class, per frame, the detections in input order (the reference's order).
    let mut by_class: BTreeMap<i32, BTreeMap<u32, Vec<Scored>>> = BTreeMap::new();
    for (index, d) in detections.iter().enumerate() {
        validate_detection(index, d)?;
        by_class
            .entry(d.class)
            .or_default()
            .entry(d.frame)
            .or_default()
            .push(Scored {
                tlwh: [d.left, d.top, d.width, d.height],
                score: d.confidence,
            });
    }
    let last_frame = detections.iter().map(|d| d.frame).max().unwrap_or(0);

    // (frame, class, internal id) → row; renumbered below.
    let mut rows: Vec<Row> = Vec::new();
    for (&class, frames) in &by_class {
        let mut tracker = ClassTracker::new(cfg);
        let mut frame = 1;
        while frame <= last_frame {
            let dets = frames.get(&frame).map(Vec::as_slice).unwrap_or(&[]);
            if dets.is_empty() && tracker.is_idle() {
                // Nothing alive and nothing seen: skip to the next frame with detections
                // (an idle step changes nothing but the frame counter).
                match frames.range(frame + 1..).next() {
                    Some((&next, _)) => {
                        frame = next;
                        continue;
                    }
                    None => break,
                }
            }
            let warp = homographies.and_then(|hs| hs.get(frame as usize - 1));
            let stepped = tracker.step(frame, dets, warp);
            let births = tracker.births.drain(..);
            for (f, id, b) in stepped
                .into_iter()
                .map(|(id, b)| (frame, id, b))
                .chain(births)
            {
                if b.tlwh[2] * b.tlwh[3] > cfg.min_box_area {
                    rows.push((f, class, id, b));
                }
            }
            frame += 1;
        }
    }
    if cfg.interpolate_gaps > 0 {
        let filled = interpolate_gaps(&rows, cfg.interpolate_gaps, homographies);
        rows.extend(filled);
    }
    rows.sort_by_key(|r| (r.0, r.1, r.2));
    let mut public_id: HashMap<(i32, u64), i64> = HashMap::new();
    let mut out = Vec::with_capacity(rows.len());
    for (frame, class, internal, b) in rows {
        let next = public_id.len() as i64 + 1;
        let id = *public_id.entry((class, internal)).or_insert(next);
        out.push(Detection {
            frame,
            id,
            left: b.tlwh[0],
            top: b.tlwh[1],
            width: b.tlwh[2],
            height: b.tlwh[3],
            confidence: b.score,
            class,
            visibility: -1.0,
        });
    }
    out.sort_by_key(|d| (d.frame, d.id));
    Ok(out)
}

fn validate_detection(index: usize, d: &Detection) -> Result<(), TrackError> {
    let bad = |field, value, expected| {
        Err(TrackError::InvalidDetection {
            index,
            frame: d.frame,
            field,
            value,
            expected,
        })
    };
    if d.frame == 0 {
        return bad("frame", 0.0, "a 1-based frame index ≥ 1");
    }
    for (field, value) in [
        ("bb_left", d.left),
        ("bb_top", d.top),
        ("conf", d.confidence),
    ] {
        if !value.is_finite() {
            return bad(field, value, "a finite number");
        }
    }
    if !(d.width.is_finite() && d.width >= 0.0) {
        return bad("bb_width", d.width, "a finite width ≥ 0");
    }
    // The filter's state is (cx, cy, w/h, h): a zero height has no aspect ratio.
    if !(d.height.is_finite() && d.height > 0.0) {
        return bad("bb_height", d.height, "a finite height > 0");
    }
    Ok(())
}

/// An output row before renumbering: `(frame, class, internal id, box)`.
type Row = (u32, i32, u64, Scored);

/// A detection or an output box: `(left, top, width, height)` and score.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Scored {
    tlwh: [f64; 4],
    score: f64,
}

fn tlbr(tlwh: &[f64; 4]) -> [f64; 4] {
    [tlwh[0], tlwh[1], tlwh[0] + tlwh[2], tlwh[1] + tlwh[3]]
}

/// Continuous IoU of two `(x1, y1, x2, y2)` boxes; 0 for degenerate ones.
fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// `1 − IoU` (or `1 − IoU·score` when `fuse`), tracks × detections.
fn iou_cost(tracks: &[[f64; 4]], dets: &[Scored], fuse: bool) -> CostMatrix {
    let det_tlbr: Vec<[f64; 4]> = dets.iter().map(|d| tlbr(&d.tlwh)).collect();
    CostMatrix::from_fn(tracks.len(), dets.len(), |r, c| {
        let sim = iou(&tracks[r], &det_tlbr[c]);
        if fuse {
            1.0 - sim * dets[c].score
        } else {
            1.0 - sim
        }
    })
}

/// Matched pairs, then the unmatched rows and columns, each ascending.
fn associate(cost: &CostMatrix, limit: f64) -> (Vec<(usize, usize)>, Vec<usize>, Vec<usize>) {
    let pairs = assign_with_limit(cost, limit);
    let mut row_used = vec![false; cost.rows()];
    let mut col_used = vec![false; cost.cols()];
    for &(r, c) in &pairs {
        row_used[r] = true;
        col_used[c] = true;
    }
    let unused = |used: &[bool]| (0..used.len()).filter(|&i| !used[i]).collect::<Vec<_>>();
    (pairs.clone(), unused(&row_used), unused(&col_used))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TrackState {
    Tracked,
    Lost,
    Removed,
}

#[derive(Clone, Debug)]
struct Track {
    kf: KalmanState,
    state: TrackState,
    activated: bool,
    score: f64,
    /// Last frame in which the track was updated (the reference's `frame_id`/`end_frame`).
    frame_id: u32,
    start_frame: u32,
    /// The detection of the last update.
    last_det: [f64; 4],
    /// In the reference's `removed_stracks`: see [`ClassTracker::step`]'s removal.
    ever_removed: bool,
    /// The detection that started the track (for `output_birth_frame`).
    birth: Scored,
}

impl Track {
    fn tlwh(&self) -> [f64; 4] {
        kalman::tlwh_from_state(&self.kf.mean)
    }

    /// `STrack.update` and `re_activate` (without a new id): the same correction.
    fn update(&mut self, det: &Scored, frame: u32) {
        // A refused update (non-positive-definite innovation) keeps the prediction.
        if let Some(kf) = kalman::update(&self.kf, &kalman::xyah_from_tlwh(det.tlwh)) {
            self.kf = kf;
        }
        self.state = TrackState::Tracked;
        self.activated = true;
        self.frame_id = frame;
        self.score = det.score;
        self.last_det = det.tlwh;
    }
}

/// One class's tracker state between frames (the reference's `BYTETracker`).
struct ClassTracker<'a> {
    cfg: &'a ByteTrackConfig,
    tracks: HashMap<u64, Track>,
    /// `tracked_stracks` (activated and unconfirmed), in the reference's order.
    tracked: Vec<u64>,
    /// `lost_stracks`, in the reference's order.
    lost: Vec<u64>,
    next_id: u64,
    /// Birth-frame rows of tracks confirmed in the last step (`output_birth_frame`).
    births: Vec<(u32, u64, Scored)>,
}

impl<'a> ClassTracker<'a> {
    fn new(cfg: &'a ByteTrackConfig) -> Self {
        ClassTracker {
            cfg,
            tracks: HashMap::new(),
            tracked: Vec::new(),
            lost: Vec::new(),
            next_id: 1,
            births: Vec::new(),
        }
    }

    fn is_idle(&self) -> bool {
        self.tracked.is_empty() && self.lost.is_empty()
    }

    fn boxes(&self, ids: &[u64]) -> Vec<[f64; 4]> {
        ids.iter()
            .filter_map(|id| self.tracks.get(id))
            .map(|t| tlbr(&t.tlwh()))
            .collect()
    }

    fn get_mut(&mut self, id: u64) -> Option<&mut Track> {
        self.tracks.get_mut(&id)
    }

    fn state(&self, id: u64) -> Option<TrackState> {
        self.tracks.get(&id).map(|t| t.state)
    }

    /// One `BYTETracker.update`; returns the activated tracks' `(id, box)` of this frame.
    fn step(
        &mut self,
        frame: u32,
        dets: &[Scored],
        warp: Option<&Matrix3<f64>>,
    ) -> Vec<(u64, Scored)> {
        let cfg = self.cfg;
        let high: Vec<Scored> = dets
            .iter()
            .copied()
            .filter(|d| d.score > cfg.track_thresh)
            .collect();
        let low: Vec<Scored> = dets
            .iter()
            .copied()
            .filter(|d| d.score > cfg.low_thresh && d.score <= cfg.track_thresh)
            .collect();

        let (confirmed, unconfirmed): (Vec<u64>, Vec<u64>) = self
            .tracked
            .iter()
            .partition(|id| self.tracks.get(id).is_some_and(|t| t.activated));
        let mut activated: Vec<u64> = Vec::new();
        let mut refound: Vec<u64> = Vec::new();
        let mut newly_lost: Vec<u64> = Vec::new();

        // First association: confirmed + lost tracks, predicted, vs high detections.
        let pool: Vec<u64> = confirmed.iter().chain(self.lost.iter()).copied().collect();
        let dt = if cfg.time_aware_kalman {
            30.0 / cfg.frame_rate
        } else {
            1.0
        };
        for &id in &pool {
            if let Some(t) = self.get_mut(id) {
                if t.state != TrackState::Tracked {
                    t.kf.mean[7] = 0.0;
                }
                t.kf = kalman::predict_steps(&t.kf, dt);
            }
        }
        if let Some(h) = warp {
            // The camera turned since the last frame: move every box (unconfirmed ones
            // too, which are not predicted) into this frame's pixels.
            for &id in pool.iter().chain(&unconfirmed) {
                if let Some(t) = self.get_mut(id) {
                    if let Some(kf) = warp_state(&t.kf, h) {
                        t.kf = kf;
                    }
                }
            }
        }
        let cost = iou_cost(&self.boxes(&pool), &high, cfg.fuse_score);
        let (matches, unmatched_pool, unmatched_high) = associate(&cost, cfg.match_thresh);
        for (r, c) in matches {
            let id = pool[r];
            let was_tracked = self.state(id) == Some(TrackState::Tracked);
            if let Some(t) = self.get_mut(id) {
                t.update(&high[c], frame);
            }
            if was_tracked {
                activated.push(id);
            } else {
                refound.push(id);
            }
        }

        // Second association: still-unmatched tracked tracks vs low detections.
        let remaining: Vec<u64> = unmatched_pool
            .iter()
            .map(|&i| pool[i])
            .filter(|&id| self.state(id) == Some(TrackState::Tracked))
            .collect();
        let cost = iou_cost(&self.boxes(&remaining), &low, false);
        let (matches, unmatched_remaining, _) = associate(&cost, cfg.second_match_thresh);
        for (r, c) in matches {
            let id = remaining[r];
            if let Some(t) = self.get_mut(id) {
                t.update(&low[c], frame);
            }
            activated.push(id);
        }
        for i in unmatched_remaining {
            let id = remaining[i];
            if let Some(t) = self.get_mut(id) {
                if t.state != TrackState::Lost {
                    t.state = TrackState::Lost;
                    newly_lost.push(id);
                }
            }
        }

        // Unconfirmed tracks (not predicted) vs the high detections left over.
        let left_high: Vec<Scored> = unmatched_high.iter().map(|&i| high[i]).collect();
        let cost = iou_cost(&self.boxes(&unconfirmed), &left_high, cfg.fuse_score);
        let (matches, unmatched_unconfirmed, unmatched_left) =
            associate(&cost, cfg.unconfirmed_match_thresh);
        for (r, c) in matches {
            let id = unconfirmed[r];
            if let Some(t) = self.get_mut(id) {
                t.update(&left_high[c], frame);
                if cfg.output_birth_frame {
                    let birth = (t.start_frame, id, t.birth);
                    self.births.push(birth);
                }
            }
            activated.push(id);
        }
        for i in unmatched_unconfirmed {
            if let Some(t) = self.get_mut(unconfirmed[i]) {
                t.state = TrackState::Removed;
            }
        }

        // Births.
        for i in unmatched_left {
            let det = left_high[i];
            if det.score < cfg.new_track_thresh {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            self.tracks.insert(
                id,
                Track {
                    kf: kalman::initiate(&kalman::xyah_from_tlwh(det.tlwh)),
                    state: TrackState::Tracked,
                    activated: frame == 1,
                    score: det.score,
                    frame_id: frame,
                    start_frame: frame,
                    last_det: det.tlwh,
                    ever_removed: false,
                    birth: det,
                },
            );
            activated.push(id);
        }

        // Lost tracks past the buffer. As in the reference, the removal takes effect a
        // frame late: the lists below drop only tracks removed in *earlier* frames
        // (`sub_stracks(lost, removed_stracks)` runs before this frame's removals are
        // appended), so a track removed now is still matchable next frame. The same
        // step also drops a once-removed, re-found track as soon as it is lost again.
        let buffer = cfg.buffer_size();
        let mut removed_now: Vec<u64> = Vec::new();
        for &id in &self.lost {
            if let Some(t) = self.tracks.get_mut(&id) {
                if frame.saturating_sub(t.frame_id) > buffer {
                    t.state = TrackState::Removed;
                    removed_now.push(id);
                }
            }
        }

        // New lists, in the reference's order (joint_stracks / sub_stracks).
        let mut tracked: Vec<u64> = self
            .tracked
            .iter()
            .copied()
            .filter(|&id| self.state(id) == Some(TrackState::Tracked))
            .collect();
        for id in activated.into_iter().chain(refound) {
            if !tracked.contains(&id) {
                tracked.push(id);
            }
        }
        let mut lost: Vec<u64> = self
            .lost
            .iter()
            .copied()
            .filter(|id| !tracked.contains(id))
            .chain(newly_lost)
            .filter(|id| self.tracks.get(id).is_some_and(|t| !t.ever_removed))
            .collect();
        for id in removed_now {
            if let Some(t) = self.tracks.get_mut(&id) {
                t.ever_removed = true;
            }
        }
        self.remove_duplicates(&mut tracked, &mut lost);
        self.tracked = tracked;
        self.lost = lost;
        // Forget every track in neither list (removed, or dropped as a duplicate).
        let (tracked, lost) = (&self.tracked, &self.lost);
        self.tracks
            .retain(|id, _| tracked.contains(id) || lost.contains(id));

        self.tracked
            .iter()
            .filter_map(|&id| self.tracks.get(&id).map(|t| (id, t)))
            .filter(|(_, t)| t.activated)
            .map(|(id, t)| {
                (
                    id,
                    Scored {
                        tlwh: match self.cfg.box_output {
                            BoxOutput::Filtered => t.tlwh(),
                            BoxOutput::Detection => t.last_det,
                        },
                        score: t.score,
                    },
                )
            })
            .collect()
    }

    /// `remove_duplicate_stracks`: a tracked and a lost track with IoU distance < 0.15
    /// are one object; the one tracked for fewer frames is dropped (ties drop the
    /// tracked one, as the reference).
    fn remove_duplicates(&self, tracked: &mut Vec<u64>, lost: &mut Vec<u64>) {
        let a = self.boxes(tracked);
        let b = self.boxes(lost);
        let age = |id: u64| {
            self.tracks
                .get(&id)
                .map_or(0, |t| i64::from(t.frame_id) - i64::from(t.start_frame))
        };
        let mut drop_a = vec![false; tracked.len()];
        let mut drop_b = vec![false; lost.len()];
        for (p, box_a) in a.iter().enumerate() {
            for (q, box_b) in b.iter().enumerate() {
                if 1.0 - iou(box_a, box_b) < 0.15 {
                    if age(tracked[p]) > age(lost[q]) {
                        drop_b[q] = true;
                    } else {
                        drop_a[p] = true;
                    }
                }
            }
        }
        let mut keep = drop_a.iter().map(|d| !d);
        tracked.retain(|_| keep.next().unwrap_or(true));
        let mut keep = drop_b.iter().map(|d| !d);
        lost.retain(|_| keep.next().unwrap_or(true));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(frame: u32, l: f64, t: f64, w: f64, h: f64, score: f64, class: i32) -> Detection {
        Detection {
            frame,
            id: -1,
            left: l,
            top: t,
            width: w,
            height: h,
            confidence: score,
            class,
            visibility: -1.0,
        }
    }

    fn ids_by_frame(out: &[Detection]) -> BTreeMap<u32, Vec<i64>> {
        let mut m: BTreeMap<u32, Vec<i64>> = BTreeMap::new();
        for d in out {
            m.entry(d.frame).or_default().push(d.id);
        }
        m
    }

    fn pinhole() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 320,
            height: 240,
            fx: 208.0,
            fy: 208.0,
            cx: 159.5,
            cy: 119.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        }
    }

    /// A static far object seen by a camera that yaws `yaw_per_frame` rad each frame
    /// (about its optical y axis, as a robot turning in place): per frame the
    /// `world_from_camera` pose and the object's box, projected independently of the
    /// homography code.
    fn panning_camera(
        frames: u32,
        yaw_per_frame: f64,
    ) -> (Vec<Option<Isometry3<f64>>>, Vec<Detection>) {
        let k = pinhole();
        let object = Vector3::new(12.0, 0.5, 30.0); // world = camera of frame 1
        let (half_w, half_h) = (0.4, 0.9); // metres
        let mut poses = Vec::new();
        let mut dets = Vec::new();
        for f in 1..=frames {
            let r =
                Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_per_frame * f64::from(f - 1));
            let world_from_camera = Isometry3::from_parts(Default::default(), r.into());
            poses.push(Some(world_from_camera));
            let p = world_from_camera.inverse_transform_vector(&object);
            let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            let (w, h) = (2.0 * k.fx * half_w / p.z, 2.0 * k.fy * half_h / p.z);
            dets.push(det(f, u - w / 2.0, v - h / 2.0, w, h, 0.9, 1));
        }
        (poses, dets)
    }

    #[test]
    fn rotation_homography_moves_pixels_like_the_projection() {
        let k = pinhole();
        let r = Rotation3::from_euler_angles(0.02, 0.1, -0.01);
        let h = rotation_homography(&k, &r);
        for dir in [Vector3::new(0.1, -0.2, 1.0), Vector3::new(-0.5, 0.3, 1.0)] {
            let before = (k.fx * dir.x / dir.z + k.cx, k.fy * dir.y / dir.z + k.cy);
            let q = r * dir;
            let after = (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy);
            let (u, v, _) = map_with_jacobian(&h, before.0, before.1).unwrap();
            assert!((u - after.0).abs() < 1e-9 && (v - after.1).abs() < 1e-9);
        }
        // The Jacobian against central differences.
        let (x, y) = (100.0, 80.0);
        let (_, _, j) = map_with_jacobian(&h, x, y).unwrap();
        let e = 1e-4;
        let at = |x, y| map_with_jacobian(&h, x, y).unwrap();
        let (ux, vx, _) = at(x + e, y);
        let (ux0, vx0, _) = at(x - e, y);
        let (uy, vy, _) = at(x, y + e);
        let (uy0, vy0, _) = at(x, y - e);
        let numeric = Matrix2::new(
            (ux - ux0) / (2.0 * e),
            (uy - uy0) / (2.0 * e),
            (vx - vx0) / (2.0 * e),
            (vy - vy0) / (2.0 * e),
        );
        assert!((j - numeric).abs().max() < 1e-6, "{j} vs {numeric}");
    }

    #[test]
    fn identity_homographies_change_nothing() {
        let (_, mut dets) = panning_camera(12, 0.01);
        dets.extend((1..=12).map(|f| det(f, 50.0 + 4.0 * f as f64, 60.0, 20.0, 50.0, 0.7, 3)));
        let cfg = ByteTrackConfig::for_frame_rate(5.0);
        let plain = track(&dets, &cfg).unwrap();
        let ident = vec![Matrix3::identity(); 12];
        assert_eq!(
            track_with_camera_motion(&dets, &cfg, &ident).unwrap(),
            plain
        );
        assert!(matches!(
            track_with_camera_motion(&dets, &cfg, &ident[..11]),
            Err(TrackError::CameraMotion { frame: 12, .. })
        ));
        let mut bad = ident.clone();
        bad[3][(0, 2)] = f64::NAN;
        assert!(matches!(
            track_with_camera_motion(&dets, &cfg, &bad),
            Err(TrackError::CameraMotion { frame: 4, .. })
        ));
    }

    /// A fast pan (0.15 rad ≈ 31 px per frame for a 22 px wide box: no overlap between
    /// consecutive boxes) breaks plain ByteTrack; the SLAM-rotation homographies keep the
    /// one id through it.
    #[test]
    fn camera_motion_compensation_keeps_ids_through_a_fast_pan() {
        let (poses, dets) = panning_camera(7, 0.15);
        let (a, b) = (&dets[0], &dets[1]);
        assert!(
            (b.left - a.left).abs() > a.width,
            "consecutive boxes overlap: not a fast pan"
        );
        let cfg = ByteTrackConfig::for_frame_rate(5.0);
        let plain = track(&dets, &cfg).unwrap();
        assert!(
            plain.len() < dets.len() / 2,
            "plain ByteTrack kept up: {plain:?}"
        );
        let homographies = camera_motion_homographies(&pinhole(), &poses);
        assert_eq!(homographies[0], Matrix3::identity());
        let out = track_with_camera_motion(&dets, &cfg, &homographies).unwrap();
        assert_eq!(out.len(), dets.len(), "one row per frame");
        assert!(out.iter().all(|d| d.id == 1));
        // The camera preset too.
        let out = track_with_camera_motion(&dets, &ByteTrackConfig::for_camera(5.0), &homographies)
            .unwrap();
        assert_eq!(out.len(), dets.len());
        assert!(out.iter().all(|d| d.id == 1));
    }

    #[test]
    fn gaps_are_interpolated_linearly_and_only_up_to_the_limit() {
        // 4 px/frame; frames 6..=8 (3 frames) and 13..=16 (4 frames) missing.
        let x = |f: u32| 100.0 + 4.0 * f as f64;
        let dets: Vec<Detection> = (1..=22)
            .filter(|f| !(6..=8).contains(f) && !(13..=16).contains(f))
            .map(|f| det(f, x(f), 50.0, 30.0, 60.0, 0.9, 1))
            .collect();
        let cfg = ByteTrackConfig {
            box_output: BoxOutput::Detection,
            interpolate_gaps: 3,
            ..ByteTrackConfig::for_frame_rate(5.0)
        };
        let out = track(&dets, &cfg).unwrap();
        assert!(out.iter().all(|d| d.id == 1));
        let frames: Vec<u32> = out.iter().map(|d| d.frame).collect();
        let want: Vec<u32> = (1..=22).filter(|f| !(13..=16).contains(f)).collect();
        assert_eq!(frames, want, "the 3-frame gap filled, the 4-frame one not");
        for d in out.iter().filter(|d| (6..=8).contains(&d.frame)) {
            assert!((d.left - x(d.frame)).abs() < 1e-9, "{d:?}");
            assert_eq!(
                (d.top, d.width, d.height, d.confidence),
                (50.0, 30.0, 60.0, 0.0)
            );
        }
    }

    /// During a gap the camera pans: interpolating through the homographies puts the
    /// boxes where the (static) object projects; plain linear interpolation in pixels
    /// would not, as the pan is not linear in pixels near the image edge.
    #[test]
    fn interpolation_follows_the_camera_through_a_gap() {
        let (poses, all) = panning_camera(12, 0.08);
        let dets: Vec<Detection> = all
            .iter()
            .filter(|d| !(5..=8).contains(&d.frame))
            .cloned()
            .collect();
        let cfg = ByteTrackConfig {
            interpolate_gaps: 4,
            ..ByteTrackConfig::for_camera(5.0)
        };
        let out =
            track_with_camera_motion(&dets, &cfg, &camera_motion_homographies(&pinhole(), &poses))
                .unwrap();
        assert_eq!(out.len(), 12);
        for d in out.iter().filter(|d| (5..=8).contains(&d.frame)) {
            let truth = &all[d.frame as usize - 1];
            let centre = |b: &Detection| (b.left + b.width / 2.0, b.top + b.height / 2.0);
            let (c, t) = (centre(d), centre(truth));
            assert!(
                (c.0 - t.0).abs() < 0.5 && (c.1 - t.1).abs() < 0.5,
                "{d:?} vs {truth:?}"
            );
            assert_eq!(d.confidence, 0.0);
        }
    }

    #[test]
    fn birth_frame_is_output_once_the_track_is_confirmed() {
        let dets: Vec<Detection> = (4..=8)
            .map(|f| det(f, 10.0 * f as f64, 50.0, 30.0, 60.0, 0.9, 1))
            .chain([det(1, 300.0, 50.0, 30.0, 60.0, 0.9, 1)])
            .collect();
        let published = ByteTrackConfig::for_frame_rate(5.0);
        let frames = |cfg: &ByteTrackConfig| -> Vec<u32> {
            track(&dets, cfg)
                .unwrap()
                .iter()
                .filter(|d| d.left < 200.0)
                .map(|d| d.frame)
                .collect()
        };
        assert_eq!(frames(&published), vec![5, 6, 7, 8]);
        let cfg = ByteTrackConfig {
            output_birth_frame: true,
            ..published
        };
        assert_eq!(frames(&cfg), vec![4, 5, 6, 7, 8]);
        let born = track(&dets, &cfg).unwrap();
        let first = born.iter().find(|d| d.frame == 4).unwrap();
        assert_eq!((first.left, first.confidence), (40.0, 0.9));
    }

    #[test]
    fn empty_input_gives_empty_output() {
        assert_eq!(track(&[], &ByteTrackConfig::default()).unwrap(), vec![]);
    }

    #[test]
    fn single_moving_box_keeps_one_id_through_a_gap() {
        // 5 px/frame to the right; frames 11..=13 missing (3-frame gap < buffer of 5 at 5 Hz).
        let dets: Vec<Detection> = (1..=25)
            .filter(|f| !(11..=13).contains(f))
            .map(|f| det(f, 100.0 + 5.0 * f as f64, 200.0, 40.0, 100.0, 0.9, 1))
            .collect();
        let cfg = ByteTrackConfig::for_frame_rate(5.0);
        assert_eq!(cfg.buffer_size(), 5);
        let out = track(&dets, &cfg).unwrap();
        assert_eq!(out.len(), dets.len(), "one row per detection");
        assert!(out.iter().all(|d| d.id == 1));
        let after_gap = out.iter().find(|d| d.frame == 14).unwrap();
        assert!(
            (after_gap.left - (100.0 + 5.0 * 14.0)).abs() < 2.0,
            "{after_gap:?}"
        );
        assert!(out
            .iter()
            .all(|d| d.visibility == -1.0 && d.confidence == 0.9));
    }

    #[test]
    fn a_gap_longer_than_the_buffer_starts_a_new_id() {
        let dets: Vec<Detection> = (1..=20)
            .filter(|f| !(6..=12).contains(f))
            .map(|f| det(f, 100.0, 200.0, 40.0, 100.0, 0.9, 1))
            .collect();
        let out = track(&dets, &ByteTrackConfig::for_frame_rate(5.0)).unwrap();
        let ids = ids_by_frame(&out);
        assert_eq!(ids[&5], vec![1]);
        // Frame 13 re-detects it: a new, unconfirmed track (no output), confirmed on 14.
        assert!(!ids.contains_key(&13));
        assert_eq!(ids[&14], vec![2]);
    }

    #[test]
    fn new_tracks_need_a_second_frame_except_on_frame_one() {
        let dets = vec![
            det(1, 0.0, 0.0, 50.0, 50.0, 0.9, 1),
            det(2, 0.0, 0.0, 50.0, 50.0, 0.9, 1),
            det(2, 300.0, 0.0, 50.0, 50.0, 0.9, 1),
            det(3, 0.0, 0.0, 50.0, 50.0, 0.9, 1),
            det(3, 300.0, 0.0, 50.0, 50.0, 0.9, 1),
        ];
        let ids = ids_by_frame(&track(&dets, &ByteTrackConfig::default()).unwrap());
        assert_eq!(ids[&1], vec![1]);
        assert_eq!(ids[&2], vec![1], "the frame-2 birth is unconfirmed");
        assert_eq!(ids[&3], vec![1, 2]);
    }

    #[test]
    fn two_crossing_boxes_keep_their_ids() {
        // A moves right, B moves left, same row band offset so they overlap mid-way.
        let mut dets = Vec::new();
        for f in 1..=30u32 {
            let x = 10.0 * f as f64;
            dets.push(det(f, x, 100.0, 40.0, 100.0, 0.9, 1));
            dets.push(det(f, 310.0 - x, 110.0, 40.0, 100.0, 0.8, 1));
        }
        let out = track(&dets, &ByteTrackConfig::default()).unwrap();
        let a_id = out
            .iter()
            .find(|d| d.frame == 1 && d.left < 50.0)
            .unwrap()
            .id;
        let b_id = out
            .iter()
            .find(|d| d.frame == 1 && d.left > 250.0)
            .unwrap()
            .id;
        assert_ne!(a_id, b_id);
        for d in &out {
            let expected_a = 10.0 * d.frame as f64;
            let is_a = (d.left - expected_a).abs() < 3.0;
            let is_b = (d.left - (310.0 - expected_a)).abs() < 3.0;
            assert!(is_a || is_b, "{d:?}");
            if d.frame != 15 {
                // frame 15: both at x = 150, the boxes nearly coincide.
                assert_eq!(d.id, if is_a { a_id } else { b_id }, "{d:?}");
            }
        }
        assert_eq!(out.len(), 60);
    }

    #[test]
    fn low_score_detection_continues_but_never_starts_a_track() {
        // Frames 1–5 high score, 6–10 low (0.3): the track continues on low detections.
        let mut dets: Vec<Detection> = (1..=10)
            .map(|f| {
                let s = if f <= 5 { 0.9 } else { 0.3 };
                det(f, 100.0 + 3.0 * f as f64, 100.0, 40.0, 80.0, s, 1)
            })
            .collect();
        // A separate object seen only with low scores.
        dets.extend((1..=10).map(|f| det(f, 500.0, 100.0, 40.0, 80.0, 0.45, 1)));
        let out = track(&dets, &ByteTrackConfig::default()).unwrap();
        assert!(
            out.iter().all(|d| d.left < 400.0),
            "low-only object never tracked"
        );
        assert_eq!(out.len(), 10);
        assert!(out.iter().all(|d| d.id == 1));
        assert_eq!(out.last().unwrap().confidence, 0.3);
        // At or below low_thresh a detection is ignored entirely: the track is lost.
        let mut faint = dets[..5].to_vec();
        faint.extend((6..=10).map(|f| det(f, 100.0 + 3.0 * f as f64, 100.0, 40.0, 80.0, 0.1, 1)));
        let out = track(&faint, &ByteTrackConfig::default()).unwrap();
        assert_eq!(out.iter().map(|d| d.frame).max(), Some(5));
    }

    #[test]
    fn classes_never_mix_and_ids_are_unique_across_classes() {
        let mut dets = Vec::new();
        for f in 1..=10u32 {
            // A pedestrian and a car on the very same box.
            dets.push(det(f, 100.0, 100.0, 60.0, 60.0, 0.9, 1));
            dets.push(det(f, 100.0, 100.0, 60.0, 60.0, 0.9, 3));
            dets.push(det(f, 400.0, 100.0, 60.0, 60.0, 0.9, 7));
        }
        let out = track(&dets, &ByteTrackConfig::default()).unwrap();
        assert_eq!(out.len(), 30);
        let mut class_of: HashMap<i64, i32> = HashMap::new();
        for d in &out {
            assert_eq!(*class_of.entry(d.id).or_insert(d.class), d.class, "{d:?}");
        }
        assert_eq!(class_of.len(), 3);
        assert!(class_of.keys().all(|&id| id >= 1));
        let mut frames: Vec<(u32, i64)> = out.iter().map(|d| (d.frame, d.id)).collect();
        let sorted = {
            let mut s = frames.clone();
            s.sort();
            s
        };
        assert_eq!(frames, sorted);
        frames.dedup();
        assert_eq!(frames.len(), 30);
    }

    #[test]
    fn small_boxes_are_not_output() {
        let dets: Vec<Detection> = (1..=5)
            .map(|f| det(f, 0.0, 0.0, 3.0, 3.0, 0.9, 1))
            .collect();
        assert!(track(&dets, &ByteTrackConfig::default())
            .unwrap()
            .is_empty());
    }

    #[test]
    fn deterministic() {
        let mut rng = crate::segment::config::SplitMix64::new(3);
        let mut dets = Vec::new();
        for f in 1..=40u32 {
            for k in 0..8 {
                let jitter = rng.below(7) as f64;
                let score = 0.05 + rng.below(95) as f64 / 100.0;
                dets.push(det(
                    f,
                    60.0 * k as f64 + jitter + f as f64,
                    50.0,
                    30.0,
                    70.0,
                    score,
                    1 + 2 * (k % 2),
                ));
            }
        }
        let a = track(&dets, &ByteTrackConfig::default()).unwrap();
        let b = track(&dets, &ByteTrackConfig::default()).unwrap();
        assert_eq!(a, b);
        assert!(!a.is_empty());
    }

    #[test]
    fn bad_boxes_are_errors_naming_the_row() {
        let good = det(1, 0.0, 0.0, 10.0, 10.0, 0.9, 1);
        let cfg = ByteTrackConfig::default();
        let cases = [
            (
                Detection {
                    left: f64::NAN,
                    ..good.clone()
                },
                "bb_left",
            ),
            (
                Detection {
                    top: f64::INFINITY,
                    ..good.clone()
                },
                "bb_top",
            ),
            (
                Detection {
                    width: -1.0,
                    ..good.clone()
                },
                "bb_width",
            ),
            (
                Detection {
                    height: -2.0,
                    ..good.clone()
                },
                "bb_height",
            ),
            (
                Detection {
                    height: 0.0,
                    ..good.clone()
                },
                "bb_height",
            ),
            (
                Detection {
                    confidence: f64::NAN,
                    ..good.clone()
                },
                "conf",
            ),
            (
                Detection {
                    frame: 0,
                    ..good.clone()
                },
                "frame",
            ),
        ];
        for (bad, want) in cases {
            let err = track(&[good.clone(), good.clone(), bad], &cfg).unwrap_err();
            match &err {
                TrackError::InvalidDetection { index, field, .. } => {
                    assert_eq!((*index, *field), (2, want));
                }
                other => panic!("{other:?}"),
            }
            let text = err.to_string();
            assert!(text.starts_with("detection 2 (frame "), "{text}");
            assert!(text.contains("expected"), "{text}");
        }
        let bad_cfg = ByteTrackConfig {
            frame_rate: 0.0,
            ..cfg
        };
        assert!(matches!(
            track(&[good], &bad_cfg),
            Err(TrackError::Config {
                field: "frame_rate",
                ..
            })
        ));
    }
}
