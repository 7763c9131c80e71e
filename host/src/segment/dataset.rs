//! Training and evaluation frames: images and labels from recordings, at the training
//! resolution, plus the seeded augmentation.
//!
//! # Label sources (`--labels`)
//!
//! * `gt` — the dense ground-truth train ids (an upper bound; synthetic recordings only).
//! * `d0` — the sparse trajectory labels. With `--label-dir` the annotation stage's PNGs are
//!   read. Without it (the annotation stage does not exist yet) the labels are the *shape*
//!   of D0 built from ground truth: the ground-truth train id is kept only on pixels
//!   that (a) the core's footprint rasterizer ([`trackletmapper_core::footprint`]) covers
//!   with the footprint of the ego trajectory (half the robot base width, the whole run) or
//!   of an agent trajectory (pedestrian 0.25 m, vehicle 1.0 m half-width, the poses while
//!   the agent is visible in the camera), occlusion-tested against the ground-truth depth
//!   (a wall in front of a footprint keeps its own pixels), or (b) are obstacle pixels hit
//!   by a LiDAR point (3×3 patch) or inside a detection box. Only the *class* comes from
//!   ground truth; the D0 stage will resolve it from the sources instead.
//! * `ego` — like `d0` (a) for the ego trajectory only (no agents, no obstacles): the
//!   paper's "ego only" baseline.
//! * `d1` — dense map-reprojection labels; needs `--label-dir` (the reprojection stage).
//!
//! Label PNGs are 8-bit train ids, 255 = unknown, named `{frame:06}.png`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trackletmapper_core::camera::PinholeCamera;
use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES, UNKNOWN_ID};
use trackletmapper_core::footprint::{
    Annotator, DepthImage, FlagImage, FootprintError, GroundPose, Occlusion, SourceFlags,
};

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

/// One trajectory in the world frame (f64): ground positions with headings, painted with
/// `flags` and dilated by `half_width`.
#[derive(Debug)]
struct Track {
    flags: SourceFlags,
    half_width: f32,
    /// `[x, y, z, yaw]` per pose.
    poses: Vec<[f64; 4]>,
}

/// Footprints farther than this from the camera are not painted (beyond the depth range of
/// 65 m, and they would only be culled after projection).
const PAINT_RANGE_M: f64 = 80.0;

/// Agents move < 3 m between camera frames; a bigger jump is a re-entry into view, and the
/// trajectory is split there instead of bridging the gap with a footprint.
const REENTRY_GAP_M: f64 = 3.0;

/// Builds D0-shaped / ego-only labels for the frames of one recording from its ground
/// truth (see the module docs).
pub struct SparseLabeler<'r> {
    rec: &'r Recording,
    source: LabelSource,
    camera: PinholeCamera,
    tracks: Vec<Track>,
    world_from_base: crate::recording::PoseTrack,
    detections_by_frame: HashMap<u32, Vec<[f64; 4]>>,
}

impl<'r> SparseLabeler<'r> {
    pub fn new(rec: &'r Recording, source: LabelSource) -> Result<Self, SegmentError> {
        let camera = rec.calibration.pinhole().map_err(|e| {
            SegmentError::Dataset(format!(
                "{}: camera intrinsics unusable for footprints: {e:?}",
                rec.root.join(layout::CALIBRATION).display()
            ))
        })?;
        // Ground-truth poses (drift-free) match the ground-truth depth; fall back to SLAM.
        let world_from_base = if rec.path(layout::GT_POSES).is_file() {
            rec.gt_poses()?
        } else {
            rec.poses.clone()
        };
        let ego_poses = world_from_base
            .poses()
            .iter()
            .map(|p| {
                let t = p.pose.translation.vector;
                let forward = p.pose.rotation * Vector3::x();
                [t.x, t.y, t.z, forward.y.atan2(forward.x)]
            })
            .collect();
        let mut tracks = vec![Track {
            flags: SourceFlags::EGO,
            half_width: (rec.calibration.robot_base_width_m / 2.0) as f32,
            poses: ego_poses,
        }];

        let mut detections_by_frame: HashMap<u32, Vec<[f64; 4]>> = HashMap::new();
        if source == LabelSource::D0 {
            tracks.extend(agent_tracks(rec)?);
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
            camera,
            tracks,
            world_from_base,
            detections_by_frame,
        })
    }

    /// Paints every track's footprint into `flags` (one byte per pixel) with the core's
    /// annotator, occlusion-tested against the ground-truth depth (metres, ≤ 0 = none).
    /// Coordinates are taken relative to the camera position so that f32 keeps
    /// millimetres even in a city kilometres across.
    fn paint_footprints(
        &self,
        world_from_camera: &Isometry3<f64>,
        depth: &[f32],
        flags: &mut [u8],
    ) -> Result<(), SegmentError> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let fail = |what: &str, e: FootprintError| {
            SegmentError::Dataset(format!("{}: {what}: {e:?}", self.rec.root.display()))
        };
        let eye = world_from_camera.translation.vector;
        let local_from_camera = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            world_from_camera.rotation,
        );
        let camera_from_local: Isometry3<f32> = local_from_camera.inverse().cast();
        let annotator =
            Annotator::new(&self.camera, &camera_from_local).map_err(|e| fail("camera pose", e))?;
        let depth = DepthImage::new(w, h, depth).map_err(|e| fail("depth image", e))?;
        let mut image = FlagImage::new(w, h, flags).map_err(|e| fail("label image", e))?;
        let occlusion = Occlusion::default();
        let mut run: Vec<GroundPose> = Vec::new();
        for track in &self.tracks {
            run.clear();
            // Paint each maximal run of poses within range (a run of one pose paints nothing).
            for p in track.poses.iter().chain(std::iter::once(&[f64::NAN; 4])) {
                let (dx, dy, dz) = (p[0] - eye.x, p[1] - eye.y, p[2] - eye.z);
                if (dx * dx + dy * dy).sqrt() <= PAINT_RANGE_M {
                    run.push(GroundPose::new(
                        dx as f32,
                        dy as f32,
                        dz as f32,
                        p[3] as f32,
                    ));
                    continue;
                }
                if run.len() >= 2 {
                    annotator
                        .paint_track(
                            &run,
                            track.half_width,
                            track.flags,
                            &mut image,
                            Some((&depth, &occlusion)),
                        )
                        .map_err(|e| fail("footprint", e))?;
                }
                run.clear();
            }
        }
        Ok(())
    }

    /// Labels of camera frame `i` at full resolution, given its ground truth.
    pub fn labels(&self, i: usize, gt: &[u8]) -> Result<(Vec<u8>, LabelStats), SegmentError> {
        let rec = self.rec;
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let t = *rec.camera_times.get(i).ok_or_else(|| {
            SegmentError::Dataset(format!("{}: no camera frame {i}", rec.root.display()))
        })?;
        let mut out = vec![UNKNOWN_ID; w * h];
        let Some(world_from_base) = self.world_from_base.interpolate_clamped(t) else {
            return Ok((out, LabelStats::default()));
        };
        let world_from_camera: Isometry3<f64> = world_from_base * rec.calibration.base_from_camera;
        let mut flags = vec![0u8; w * h];
        self.paint_footprints(&world_from_camera, &rec.gt_depth(i)?, &mut flags)?;
        for ((slot, &f), &g) in out.iter_mut().zip(&flags).zip(gt) {
            if f != 0 {
                *slot = g;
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

/// The ground-truth agent trajectories, kept only while the agent is visible in the camera
/// (in the ground-truth tracks then), as a tracker would see them; split at re-entries.
fn agent_tracks(rec: &Recording) -> Result<Vec<Track>, SegmentError> {
    let visible: std::collections::HashSet<(i64, u32)> = if rec.path(layout::GT_TRACKS).is_file() {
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
    let mut paths: BTreeMap<i64, (i32, Vec<[f64; 4]>)> = BTreeMap::new();
    for a in rec.gt_agents()? {
        let seen =
            visible.is_empty() || frame_of_time(a.t).is_some_and(|f| visible.contains(&(a.id, f)));
        if seen {
            paths
                .entry(a.id)
                .or_insert((a.class, Vec::new()))
                .1
                .push([a.x, a.y, a.z, a.yaw]);
        }
    }
    let mut tracks = Vec::new();
    for (class, poses) in paths.into_values() {
        let (flags, half_width) = match MotClass::from_id(class) {
            Some(MotClass::Pedestrian) => (SourceFlags::PEDESTRIAN, 0.25),
            _ => (SourceFlags::VEHICLE, 1.0),
        };
        let mut piece: Vec<[f64; 4]> = Vec::new();
        for p in poses {
            if let Some(q) = piece.last() {
                if (p[0] - q[0]).hypot(p[1] - q[1]) > REENTRY_GAP_M {
                    tracks.push(Track {
                        flags,
                        half_width,
                        poses: std::mem::take(&mut piece),
                    });
                }
            }
            piece.push(p);
        }
        tracks.push(Track {
            flags,
            half_width,
            poses: piece,
        });
    }
    Ok(tracks)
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

    /// How far (on the ground plane) `p` lies outside the footprint quad between poses `a`
    /// and `b` (`[x, y, z, yaw]`, dilated by `half_width` across each pose's heading); 0 inside.
    /// Even-odd test and edge distances in f64, independent of the core's projection.
    fn quad_excess(p: &Point3<f64>, a: &[f64; 4], b: &[f64; 4], half_width: f64) -> f64 {
        let corner = |q: &[f64; 4], side: f64| {
            let (s, c) = q[3].sin_cos();
            (q[0] - side * half_width * s, q[1] + side * half_width * c)
        };
        let quad = [
            corner(a, -1.0),
            corner(b, -1.0),
            corner(b, 1.0),
            corner(a, 1.0),
        ];
        let (mut inside, mut dist) = (false, f64::INFINITY);
        for k in 0..4 {
            let ((x0, y0), (x1, y1)) = (quad[k], quad[(k + 1) % 4]);
            if (y0 > p.y) != (y1 > p.y) && p.x < x0 + (p.y - y0) / (y1 - y0) * (x1 - x0) {
                inside = !inside;
            }
            let (dx, dy) = (x1 - x0, y1 - y0);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p.x - x0) * dx + (p.y - y0) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            dist = dist.min((p.x - x0 - t * dx).hypot(p.y - y0 - t * dy));
        }
        if inside {
            0.0
        } else {
            dist
        }
    }

    /// The rasterized footprints against an independent reference: every pixel is
    /// back-projected with the ground-truth depth and tested against the footprint quads
    /// directly on the ground (no projection, clipping or rasterization involved).
    #[test]
    fn footprints_match_back_projected_ground_truth() {
        let mut world = crate::synth::world::World::parse(
            Path::new("worlds/small.toml"),
            crate::synth::world::SMALL_WORLD,
        )
        .expect("small world");
        for (r, f) in world.runs.iter_mut().zip([24, 2]) {
            r.camera_frames = f;
        }
        let dir = tempfile::tempdir().expect("tmp");
        crate::synth::synthesize(&world, dir.path(), &|| {}).expect("synth");
        let rec = Recording::open(dir.path().join("train")).expect("recording");
        let labeler = SparseLabeler::new(&rec, LabelSource::D0).expect("labeler");
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        // Every trajectory segment, hashed by the 1 m cells its buffer touches.
        let mut cells: HashMap<(i64, i64), Vec<(usize, usize)>> = HashMap::new();
        for (ti, tr) in labeler.tracks.iter().enumerate() {
            let r = tr.half_width as f64;
            for (si, s) in tr.poses.windows(2).enumerate() {
                let (x0, x1) = (s[0][0].min(s[1][0]) - r, s[0][0].max(s[1][0]) + r);
                let (y0, y1) = (s[0][1].min(s[1][1]) - r, s[0][1].max(s[1][1]) + r);
                for cx in x0.floor() as i64..=x1.floor() as i64 {
                    for cy in y0.floor() as i64..=y1.floor() as i64 {
                        cells.entry((cx, cy)).or_default().push((ti, si));
                    }
                }
            }
        }
        let (mut flagged, mut flagged_near, mut inside, mut inside_flagged) = (0, 0, 0, 0);
        let mut per_source = [0usize; 3];
        for i in 0..rec.camera_times.len() {
            let world_from_camera = labeler
                .world_from_base
                .interpolate_clamped(rec.camera_times[i])
                .expect("pose")
                * rec.calibration.base_from_camera;
            let depth = rec.gt_depth(i).expect("depth");
            let mut flags = vec![0u8; w * h];
            labeler
                .paint_footprints(&world_from_camera, &depth, &mut flags)
                .expect("paint");
            let gt = rec.gt_labels(i).expect("gt").into_raw();
            let (labels, stats) = labeler.labels(i, &gt).expect("labels");
            assert_eq!(stats.wrong, 0, "labels are ground-truth classes");
            for p in 0..w * h {
                let d = depth[p] as f64;
                if d <= 0.0 {
                    continue;
                }
                let (x, y) = cam.unproject_normalised((p % w) as f64, (p / w) as f64);
                let pw = world_from_camera * Point3::new(x * d, y * d, d);
                // How far outside the nearest footprint quad near this height (0 = inside).
                let mut excess = f64::INFINITY;
                let key = (pw.x.floor() as i64, pw.y.floor() as i64);
                for &(ti, si) in cells.get(&key).into_iter().flatten() {
                    let tr = &labeler.tracks[ti];
                    let (a, b) = (&tr.poses[si], &tr.poses[si + 1]);
                    if (pw.z - (a[2] + b[2]) / 2.0).abs() <= 0.3 {
                        excess = excess.min(quad_excess(&pw, a, b, tr.half_width as f64));
                    }
                }
                if flags[p] != 0 {
                    flagged += 1;
                    assert_eq!(labels[p], gt[p], "a footprint pixel keeps its ground truth");
                    for (k, f) in [
                        SourceFlags::EGO,
                        SourceFlags::PEDESTRIAN,
                        SourceFlags::VEHICLE,
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        per_source[k] += SourceFlags(flags[p]).intersects(f) as usize;
                    }
                    // A pixel spans a few cm on the ground here, and a quad's far edge may
                    // lie on a curb step the band test measures from below.
                    if excess <= 0.1 {
                        flagged_near += 1;
                    }
                }
                if excess == 0.0 {
                    inside += 1;
                    inside_flagged += (flags[p] != 0) as usize;
                }
            }
        }
        let precision = flagged_near as f64 / flagged.max(1) as f64;
        let recall = inside_flagged as f64 / inside.max(1) as f64;
        eprintln!(
            "footprints: {flagged} pixels painted (ego, pedestrian, vehicle: {per_source:?}), \
             {:.2} % within 0.1 m of a footprint quad; {:.2} % of {inside} pixels inside a \
             quad painted",
            100.0 * precision,
            100.0 * recall
        );
        // (The small world's one car seen in these frames stays far behind buildings.)
        assert!(
            per_source[0] > 1000 && per_source[1] > 1000,
            "ego and pedestrian footprints paint: {per_source:?}"
        );
        assert!(precision >= 0.98, "precision {precision}");
        assert!(recall >= 0.95, "recall {recall}");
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
