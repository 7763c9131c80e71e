//! Training and evaluation frames: images and labels from recordings, at the training
//! resolution, plus the seeded augmentation.
//!
//! # Label sources (`--labels`)
//!
//! * `gt` — the dense ground-truth train ids (an upper bound; synthetic recordings only).
//! * `d0` — the sparse trajectory labels. With `--label-dir` the annotation stage's PNGs are
//!   read. Without it (the annotation stage does not exist yet) the labels are the *shape*
//!   of D0 built from ground truth: the ground-truth train id is kept only on pixels
//!   that (a) see the ground inside the footprint of the ego trajectory (half the robot base
//!   width) or of an agent trajectory (pedestrian 0.25 m, vehicle 1.0 m half-width) while
//!   the agent is visible in the camera, or (b) are obstacle pixels hit by a LiDAR point
//!   (3×3 patch) or inside a detection box. Footprint membership is decided by
//!   back-projecting each pixel with the ground-truth depth to the world and testing it
//!   against the buffered trajectories ("capsules") within 0.3 m of their height — the
//!   inverse of rasterising the footprint quads, and occlusion-aware (a wall in front of
//!   a footprint keeps its own pixels).
//! * `ego` — like `d0` (a) for the ego trajectory only (no agents, no obstacles): the
//!   paper's "ego only" baseline.
//! * `d1` — dense map-reprojection labels; needs `--label-dir` (the reprojection stage).
//!
//! Label PNGs are 8-bit train ids, 255 = unknown, named `{frame:06}.png`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES, UNKNOWN_ID};

use super::config::{AugmentConfig, SplitMix64};
use super::{resize_labels, resize_rgb, SegmentError};
use crate::recording::{layout, MotClass, Recording};

/// Which labels a model is trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelSource {
    Gt,
    D0,
    D1,
    Ego,
}

impl std::str::FromStr for LabelSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "gt" => Ok(LabelSource::Gt),
            "d0" => Ok(LabelSource::D0),
            "d1" => Ok(LabelSource::D1),
            "ego" => Ok(LabelSource::Ego),
            other => Err(format!("expected one of d0, d1, ego, gt, found {other:?}")),
        }
    }
}

impl std::fmt::Display for LabelSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LabelSource::Gt => "gt",
            LabelSource::D0 => "d0",
            LabelSource::D1 => "d1",
            LabelSource::Ego => "ego",
        })
    }
}

/// One frame at the training resolution.
#[derive(Clone, Debug)]
pub struct Sample {
    pub width: usize,
    pub height: usize,
    /// RGB8 row-major.
    pub rgb: Vec<u8>,
    /// Training labels (train ids, 255 = unknown).
    pub labels: Vec<u8>,
    /// Dense ground truth for evaluation, when the recording has it.
    pub gt: Option<Vec<u8>>,
    /// `recording-dir:frame` for messages.
    pub origin: String,
}

/// Counts of labelled pixels (at full image resolution), to report label density.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelStats {
    pub pixels: u64,
    pub labelled: u64,
    pub per_class: [u64; NUM_CLASSES],
    /// Labelled pixels whose label differs from the ground truth (0 for GT-derived labels).
    pub wrong: u64,
}

impl LabelStats {
    pub fn add(&mut self, o: &LabelStats) {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        self.wrong += o.wrong;
        for (a, b) in self.per_class.iter_mut().zip(o.per_class) {
            *a += b;
        }
    }
    pub fn share(&self) -> f64 {
        if self.pixels == 0 {
            0.0
        } else {
            self.labelled as f64 / self.pixels as f64
        }
    }
}

/// Buffered line segments ("capsules") on the XY plane with a height, hashed into a grid.
#[derive(Debug, Default)]
struct Capsules {
    segments: Vec<([f64; 3], [f64; 3], f64)>,
    grid: HashMap<(i64, i64), Vec<u32>>,
}

const CAPSULE_CELL: f64 = 2.0;
const GROUND_TOLERANCE_M: f64 = 0.3;

impl Capsules {
    fn push(&mut self, a: [f64; 3], b: [f64; 3], radius: f64) {
        let idx = self.segments.len() as u32;
        self.segments.push((a, b, radius));
        let x0 = ((a[0].min(b[0]) - radius) / CAPSULE_CELL).floor() as i64;
        let x1 = ((a[0].max(b[0]) + radius) / CAPSULE_CELL).floor() as i64;
        let y0 = ((a[1].min(b[1]) - radius) / CAPSULE_CELL).floor() as i64;
        let y1 = ((a[1].max(b[1]) + radius) / CAPSULE_CELL).floor() as i64;
        for cx in x0..=x1 {
            for cy in y0..=y1 {
                self.grid.entry((cx, cy)).or_default().push(idx);
            }
        }
    }

    /// A polyline through `points`, split where consecutive points are more than `max_gap`
    /// apart (an agent that left and re-entered view).
    fn push_path(&mut self, points: &[[f64; 3]], radius: f64, max_gap: f64) {
        if points.len() == 1 {
            self.push(points[0], points[0], radius);
        }
        for w in points.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            if d <= max_gap {
                self.push(w[0], w[1], radius);
            }
        }
    }

    fn covers(&self, p: &Point3<f64>) -> bool {
        let key = (
            (p.x / CAPSULE_CELL).floor() as i64,
            (p.y / CAPSULE_CELL).floor() as i64,
        );
        let Some(list) = self.grid.get(&key) else {
            return false;
        };
        list.iter().any(|&i| {
            let (a, b, r) = self.segments[i as usize];
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let s = if len2 > 0.0 {
                (((p.x - a[0]) * dx + (p.y - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (qx, qy, qz) = (a[0] + s * dx, a[1] + s * dy, a[2] + s * (b[2] - a[2]));
            let d2 = (p.x - qx).powi(2) + (p.y - qy).powi(2);
            d2 <= r * r && (p.z - qz).abs() <= GROUND_TOLERANCE_M
        })
    }
}

/// Builds D0-shaped / ego-only labels for the frames of one recording from its ground
/// truth (see the module docs).
pub struct SparseLabeler<'r> {
    rec: &'r Recording,
    source: LabelSource,
    /// Normalised undistorted ray `(x/z, y/z)` per pixel.
    rays: Vec<(f64, f64)>,
    ego: Capsules,
    agents: Capsules,
    world_from_base: crate::recording::PoseTrack,
    detections_by_frame: HashMap<u32, Vec<[f64; 4]>>,
}

impl<'r> SparseLabeler<'r> {
    pub fn new(rec: &'r Recording, source: LabelSource) -> Result<Self, SegmentError> {
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let rays = (0..w * h)
            .into_par_iter()
            .map(|i| cam.unproject_normalised((i % w) as f64, (i / w) as f64))
            .collect();
        // Ground-truth poses (drift-free) match the ground-truth depth; fall back to SLAM.
        let world_from_base = if rec.path(layout::GT_POSES).is_file() {
            rec.gt_poses()?
        } else {
            rec.poses.clone()
        };
        let mut ego = Capsules::default();
        let ego_points: Vec<[f64; 3]> = world_from_base
            .poses()
            .iter()
            .map(|p| {
                let t = p.pose.translation.vector;
                [t.x, t.y, t.z]
            })
            .collect();
        ego.push_path(
            &ego_points,
            rec.calibration.robot_base_width_m / 2.0,
            f64::INFINITY,
        );

        let mut agents = Capsules::default();
        let mut detections_by_frame: HashMap<u32, Vec<[f64; 4]>> = HashMap::new();
        if source == LabelSource::D0 {
            // Agents count only while visible (they are in the ground-truth tracks then), as a
            // tracker would see them.
            let visible: std::collections::HashSet<(i64, u32)> =
                if rec.path(layout::GT_TRACKS).is_file() {
                    rec.gt_tracks()?.iter().map(|d| (d.id, d.frame)).collect()
                } else {
                    Default::default()
                };
            let frame_of_time = |t: f64| -> Option<u32> {
                let times = &rec.camera_times;
                let i = times.partition_point(|&c| c < t - 1e-6);
                times
                    .get(i)
                    .filter(|&&c| (c - t).abs() < 1e-3)
                    .map(|_| i as u32 + 1)
            };
            let mut paths: HashMap<i64, (i32, Vec<[f64; 3]>)> = HashMap::new();
            for a in rec.gt_agents()? {
                let seen = visible.is_empty()
                    || frame_of_time(a.t).is_some_and(|f| visible.contains(&(a.id, f)));
                if seen {
                    paths
                        .entry(a.id)
                        .or_insert((a.class, Vec::new()))
                        .1
                        .push([a.x, a.y, a.z]);
                }
            }
            let mut ids: Vec<_> = paths.keys().copied().collect();
            ids.sort_unstable();
            for id in ids {
                let (class, pts) = &paths[&id];
                let radius = match MotClass::from_id(*class) {
                    Some(MotClass::Pedestrian) => 0.25,
                    _ => 1.0,
                };
                // Agents move < 3 m between camera frames; a bigger jump is a re-entry.
                agents.push_path(pts, radius, 3.0);
            }
            if rec.path(layout::DETECTIONS).is_file() {
                for d in rec.detections()? {
                    detections_by_frame.entry(d.frame).or_default().push([
                        d.left,
                        d.top,
                        d.left + d.width,
                        d.top + d.height,
                    ]);
                }
            }
        }
        Ok(SparseLabeler {
            rec,
            source,
            rays,
            ego,
            agents,
            world_from_base,
            detections_by_frame,
        })
    }

    /// Labels of camera frame `i` at full resolution, given its ground truth.
    pub fn labels(&self, i: usize, gt: &[u8]) -> Result<(Vec<u8>, LabelStats), SegmentError> {
        let rec = self.rec;
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let t = *rec.camera_times.get(i).ok_or_else(|| {
            SegmentError::Dataset(format!("{}: no camera frame {i}", rec.root.display()))
        })?;
        let depth = rec.gt_depth(i)?;
        let mut out = vec![UNKNOWN_ID; w * h];
        let Some(world_from_base) = self.world_from_base.interpolate_clamped(t) else {
            return Ok((out, LabelStats::default()));
        };
        let world_from_camera: Isometry3<f64> = world_from_base * rec.calibration.base_from_camera;
        for (p, slot) in out.iter_mut().enumerate() {
            let d = depth[p] as f64;
            if d <= 0.0 {
                continue;
            }
            let (x, y) = self.rays[p];
            let pw = world_from_camera * Point3::new(x * d, y * d, d);
            if self.ego.covers(&pw) || (self.source == LabelSource::D0 && self.agents.covers(&pw)) {
                *slot = gt[p];
            }
        }
        if self.source == LabelSource::D0 {
            let obstacle = SurfaceClass::Obstacle.train_id();
            let mark = |u: i64, v: i64, out: &mut [u8]| {
                if u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h {
                    let p = v as usize * w + u as usize;
                    if gt[p] == obstacle {
                        out[p] = obstacle;
                    }
                }
            };
            // LiDAR: the scan nearest in time, moved through the world to this camera pose.
            if let Some(s) = nearest(&rec.lidar_times, t) {
                let ts = rec.lidar_times[s];
                if let Some(wfb_scan) = self.world_from_base.interpolate_clamped(ts) {
                    let camera_from_lidar =
                        world_from_camera.inverse() * wfb_scan * rec.calibration.base_from_lidar;
                    for pt in rec.scan(s)? {
                        let pc =
                            camera_from_lidar * Point3::new(pt.x as f64, pt.y as f64, pt.z as f64);
                        if let Some((u, v)) = cam.project(&Vector3::new(pc.x, pc.y, pc.z)) {
                            // Points far outside the image (grazing rays) would not fit i64.
                            if !(-2.0..w as f64 + 2.0).contains(&u)
                                || !(-2.0..h as f64 + 2.0).contains(&v)
                            {
                                continue;
                            }
                            let (u, v) = (u.round() as i64, v.round() as i64);
                            for dv in -1..=1 {
                                for du in -1..=1 {
                                    mark(u + du, v + dv, &mut out);
                                }
                            }
                        }
                    }
                }
            }
            if let Some(boxes) = self.detections_by_frame.get(&(i as u32 + 1)) {
                for b in boxes {
                    let (u0, v0) = (b[0].floor().max(0.0) as i64, b[1].floor().max(0.0) as i64);
                    let (u1, v1) = (
                        b[2].ceil().min(w as f64) as i64,
                        b[3].ceil().min(h as f64) as i64,
                    );
                    for v in v0..v1 {
                        for u in u0..u1 {
                            mark(u, v, &mut out);
                        }
                    }
                }
            }
        }
        let stats = label_stats(&out, Some(gt));
        Ok((out, stats))
    }
}

fn nearest(times: &[f64], t: f64) -> Option<usize> {
    if times.is_empty() {
        return None;
    }
    let i = times.partition_point(|&x| x < t);
    match (i.checked_sub(1), times.get(i)) {
        (Some(a), Some(&tb)) if (t - times[a]) <= (tb - t) => Some(a),
        (_, Some(_)) => Some(i),
        (Some(a), None) => Some(a),
        (None, None) => None,
    }
}

/// Counts labelled pixels; with ground truth also those that disagree with it.
pub fn label_stats(labels: &[u8], gt: Option<&[u8]>) -> LabelStats {
    let mut s = LabelStats {
        pixels: labels.len() as u64,
        ..Default::default()
    };
    for (p, &l) in labels.iter().enumerate() {
        if let Some(c) = s.per_class.get_mut(l as usize) {
            *c += 1;
            s.labelled += 1;
            if gt.is_some_and(|g| g.get(p).is_some_and(|&g| g != l)) {
                s.wrong += 1;
            }
        }
    }
    s
}

/// Reads a train-id label PNG of the given size.
pub fn read_label_png(path: &Path, width: u32, height: u32) -> Result<Vec<u8>, SegmentError> {
    let img = image::open(path)
        .map_err(|e| {
            SegmentError::Dataset(format!("{}: not a readable label PNG: {e}", path.display()))
        })?
        .into_luma8();
    if img.width() != width || img.height() != height {
        return Err(SegmentError::Dataset(format!(
            "{}: expected a {width}×{height} label image, found {}×{}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    Ok(img.into_raw())
}

/// Where and how to load training frames.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    pub source: LabelSource,
    /// Directory of `{frame:06}.png` label images (the annotation / reprojection stage output)
    /// relative to each recording, or absolute.
    pub label_dir: Option<PathBuf>,
    /// `[height, width]` of the returned samples.
    pub size: [usize; 2],
    /// Use every n-th frame (1 = all).
    pub stride: usize,
}

/// Loads every (`stride`-th) camera frame of `rec` with its labels, in parallel. Returns the
/// samples and the label statistics at full resolution.
pub fn load_recording(
    rec: &Recording,
    opts: &LoadOptions,
    progress: &indicatif::ProgressBar,
) -> Result<(Vec<Sample>, LabelStats), SegmentError> {
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let has_gt = rec.path(&layout::gt_label(0)).is_file();
    let label_dir = opts.label_dir.as_ref().map(|d| {
        if d.is_absolute() {
            d.clone()
        } else {
            rec.root.join(d)
        }
    });
    if label_dir.is_none() {
        match opts.source {
            LabelSource::D1 => {
                return Err(SegmentError::Dataset(format!(
                    "{}: --labels d1 needs --label-dir (the map reprojection stage's label PNGs)",
                    rec.root.display()
                )))
            }
            _ if !has_gt => {
                return Err(SegmentError::Dataset(format!(
                    "{}: has no ground truth ({} missing), so --labels {} needs --label-dir with the annotation stage's PNGs",
                    rec.root.display(),
                    layout::gt_label(0),
                    opts.source
                )))
            }
            _ => {}
        }
    }
    let labeler = match (&label_dir, opts.source) {
        (None, LabelSource::D0 | LabelSource::Ego) => Some(SparseLabeler::new(rec, opts.source)?),
        _ => None,
    };
    let frames: Vec<usize> = (0..rec.camera_times.len())
        .step_by(opts.stride.max(1))
        .collect();
    let [th, tw] = opts.size;
    let results: Vec<Result<(Sample, LabelStats), SegmentError>> = frames
        .par_iter()
        .map(|&i| {
            let rgb = rec.image(i)?.into_raw();
            let gt = if has_gt {
                Some(rec.gt_labels(i)?.into_raw())
            } else {
                None
            };
            let (labels, stats) = match (&label_dir, &labeler, &gt) {
                (Some(dir), _, _) => {
                    let l =
                        read_label_png(&dir.join(format!("{i:06}.png")), cam.width, cam.height)?;
                    let s = label_stats(&l, gt.as_deref());
                    (l, s)
                }
                (None, Some(lab), Some(g)) => lab.labels(i, g)?,
                (None, _, Some(g)) => (g.clone(), label_stats(g, None)),
                (None, _, None) => {
                    return Err(SegmentError::Dataset(format!(
                        "{}: frame {i} has no labels",
                        rec.root.display()
                    )))
                }
            };
            progress.inc(1);
            Ok((
                Sample {
                    width: tw,
                    height: th,
                    rgb: resize_rgb(&rgb, w, h, tw, th),
                    labels: resize_labels(&labels, w, h, tw, th),
                    gt: gt.map(|g| resize_labels(&g, w, h, tw, th)),
                    origin: format!("{}:{i}", rec.root.display()),
                },
                stats,
            ))
        })
        .collect();
    let mut samples = Vec::with_capacity(results.len());
    let mut stats = LabelStats::default();
    for r in results {
        let (s, st) = r?;
        stats.add(&st);
        samples.push(s);
    }
    Ok((samples, stats))
}

/// One augmented copy of `s` (same size): crop + resize, horizontal flip, brightness and
/// contrast jitter; labels follow the geometry (nearest neighbour).
pub fn augment(s: &Sample, cfg: &AugmentConfig, rng: &mut SplitMix64) -> (Vec<u8>, Vec<u8>) {
    let (w, h) = (s.width, s.height);
    let mut rgb = s.rgb.clone();
    let mut labels = s.labels.clone();
    if cfg.crop > 0.0 && rng.next_f32() < cfg.crop {
        let scale = rng.uniform(cfg.crop_min_scale.clamp(0.1, 1.0), 1.0);
        let cw = ((w as f32 * scale).round() as usize).clamp(1, w);
        let ch = ((h as f32 * scale).round() as usize).clamp(1, h);
        let x0 = rng.below(w - cw + 1);
        let y0 = rng.below(h - ch + 1);
        let mut crgb = Vec::with_capacity(cw * ch * 3);
        let mut clab = Vec::with_capacity(cw * ch);
        for y in y0..y0 + ch {
            crgb.extend_from_slice(&rgb[(y * w + x0) * 3..(y * w + x0 + cw) * 3]);
            clab.extend_from_slice(&labels[y * w + x0..y * w + x0 + cw]);
        }
        rgb = resize_rgb(&crgb, cw, ch, w, h);
        labels = resize_labels(&clab, cw, ch, w, h);
    }
    if cfg.flip > 0.0 && rng.next_f32() < cfg.flip {
        for y in 0..h {
            labels[y * w..(y + 1) * w].reverse();
            let row = &mut rgb[y * w * 3..(y + 1) * w * 3];
            for x in 0..w / 2 {
                for c in 0..3 {
                    row.swap(x * 3 + c, (w - 1 - x) * 3 + c);
                }
            }
        }
    }
    let b = if cfg.brightness > 0.0 {
        rng.uniform(-cfg.brightness, cfg.brightness) * 255.0
    } else {
        0.0
    };
    let k = if cfg.contrast > 0.0 {
        rng.uniform(1.0 - cfg.contrast, 1.0 + cfg.contrast)
    } else {
        1.0
    };
    if b != 0.0 || k != 1.0 {
        let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() as f32 / rgb.len().max(1) as f32;
        for v in rgb.iter_mut() {
            *v = ((*v as f32 - mean) * k + mean + b)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    (rgb, labels)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: usize, h: usize) -> Sample {
        Sample {
            width: w,
            height: h,
            rgb: (0..w * h * 3).map(|i| (i % 251) as u8).collect(),
            labels: (0..w * h).map(|i| (i % w < w / 2) as u8).collect(),
            gt: None,
            origin: "test".into(),
        }
    }

    #[test]
    fn flip_moves_pixels_and_labels_together() {
        let s = sample(8, 3);
        let cfg = AugmentConfig {
            flip: 1.0,
            ..AugmentConfig::none()
        };
        let (rgb, lab) = augment(&s, &cfg, &mut SplitMix64::new(1));
        for y in 0..3 {
            for x in 0..8 {
                assert_eq!(lab[y * 8 + x], s.labels[y * 8 + 7 - x]);
                assert_eq!(
                    rgb[(y * 8 + x) * 3..(y * 8 + x) * 3 + 3],
                    s.rgb[(y * 8 + 7 - x) * 3..(y * 8 + 7 - x) * 3 + 3]
                );
            }
        }
    }

    #[test]
    fn augmentation_is_deterministic_and_keeps_label_values() {
        let s = sample(32, 24);
        let cfg = AugmentConfig {
            crop: 1.0,
            ..AugmentConfig::default()
        };
        let a = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 2));
        let b = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 2));
        assert_eq!(a, b);
        let c = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 3));
        assert_ne!(a, c);
        assert!(a.1.iter().all(|&l| l <= 1));
        assert_eq!(a.0.len(), s.rgb.len());
    }

    #[test]
    fn capsules_cover_buffered_segments_only_near_ground() {
        let mut c = Capsules::default();
        c.push_path(&[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], 0.5, f64::INFINITY);
        assert!(c.covers(&Point3::new(5.0, 0.4, 0.0)));
        assert!(c.covers(&Point3::new(10.3, 0.0, 0.1)));
        assert!(!c.covers(&Point3::new(5.0, 0.6, 0.0)));
        assert!(
            !c.covers(&Point3::new(5.0, 0.0, 1.0)),
            "a wall above the footprint is not ground"
        );
        assert!(!c.covers(&Point3::new(-3.0, 0.0, 0.0)));
    }

    #[test]
    fn nearest_time() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(nearest(&t, -1.0), Some(0));
        assert_eq!(nearest(&t, 0.4), Some(0));
        assert_eq!(nearest(&t, 0.6), Some(1));
        assert_eq!(nearest(&t, 9.0), Some(2));
        assert_eq!(nearest(&[], 1.0), None);
    }
}
