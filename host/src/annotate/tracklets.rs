//! # 3D tracklets: tracked boxes lifted onto the ground (paper Eq. 2)
//!
//! The paper unprojects each tracked box's centre with a depth interpolated from the LiDAR.
//! We do the same with a depth that survives what else a box contains, then drop the point
//! onto the ground and clean each track up. Per box (one camera frame, one track id):
//!
//! 1. **LiDAR support.** The scan nearest the frame ([`lidar::frame_lidar`], ego motion
//!    compensated) is projected into the image. Of the points inside the box we keep those
//!    inside its *core* — the central [`TrackletConfig::box_keep_width`] of its width, less
//!    [`TrackletConfig::box_trim_top`] / [`TrackletConfig::box_trim_bottom`] of its height
//!    — because the box's edges mostly show background beside a person's silhouette — and
//!    only those between [`TrackletConfig::min_height_above_ground_m`] and
//!    [`TrackletConfig::max_height_above_ground_m`] above the ground (`ground(x, y)`, else
//!    the robot's ground height), which removes the ground returns around the feet and
//!    canopies or façades above.
//! 2. **Robust depth: the biggest range cluster.** What is left is the agent plus
//!    background behind it and occluders in front (a pole, a parked car, another agent).
//!    The points are sorted by horizontal range from the camera and split where two
//!    neighbours are more than [`TrackletConfig::cluster_gap_m`] apart; the cluster with
//!    the most points wins (ties: the nearer). Its *median* range is the depth: a low
//!    percentile would follow an occluder, the mean would be dragged by the background, the
//!    median of the dominant cluster is neither. A *size prior* arbitrates between
//!    clusters: an uncut box `h` pixels tall suggests the range `fy · H / h`
//!    ([`ClassParams::box_height_m`], 1.9 m measured for both classes: 5–95 % of the true
//!    ratios lie in 1.64–2.46 m on the default world); each cluster's count is weighted by
//!    a log-normal of its range around that, and clusters off by more than 2× are out —
//!    this is what keeps a parked car in front of an occluded car from winning.
//!    Horizontal range rather than optical z:
//!    with the camera pitched down, optical z of a vertical surface changes with height.
//! 3. **Eq. 2 on the ground.** The ray through the box's bottom-centre pixel gives the
//!    bearing (its horizontal direction); the agent's centre lies on it at the cluster range
//!    plus [`ClassParams::centre_behind_surface_m`] (the LiDAR sees the near surface, ground
//!    truth and the footprint painter want the centre). `z` is `ground(x, y)`, else the
//!    robot's ground height at that time. `depth_m` is the median optical z of the cluster.
//! 4. **Fallback: ray meets ground.** With fewer than [`TrackletConfig::min_lidar_points`]
//!    (far or thin agents, no scan near the frame) the bottom-centre ray is intersected with
//!    the ground (three fixed-point steps: plane at the robot's ground height, then at
//!    `ground(x, y)` under the hit). Only when the box's bottom edge is visible: a box cut
//!    by the image's bottom border does not show the feet, its bottom edge is the border, and
//!    the ray would land short; a box cut at a side has its centre outside — such boxes
//!    are dropped without LiDAR support ([`LiftStats::truncated_without_lidar`]). Rays above the horizon or hitting beyond
//!    [`TrackletConfig::max_ground_ray_range_m`] (where a pixel spans metres) are dropped too.
//! 5. **Outliers per track.** In a window of ±[`TrackletConfig::outlier_window_s`] around
//!    each point a Theil–Sen line (median of pairwise slopes, speed clamped to the class's
//!    [`ClassParams::max_speed_mps`]) predicts the point; a residual above
//!    [`ClassParams::outlier_residual_m`] rejects it. Theil–Sen tolerates ~29 % outliers in
//!    the window and, unlike a windowed median, does not lag behind a moving car.
//! 6. **Smoothing.** A local least-squares line over the inliers within
//!    ±[`TrackletConfig::smooth_half_window_s`] gives each point's position and velocity
//!    (a Savitzky–Golay-like smoother that handles uneven sampling and gaps). Heading is
//!    the velocity's direction; below [`ClassParams::stationary_speed_mps`] the last
//!    heading is kept (leading stationary points take the first heading; never moving: 0).
//! 7. **Speed guarantee.** Of the smoothed points we keep the longest chain in which no
//!    step is faster than the class's max speed (dynamic programming), so the footprint
//!    painter never draws a quad across a jump ([`LiftStats::rejected_speed`]).
//!
//! Reads only calibration, LiDAR, SLAM poses and the tracks it is given — never `gt/`.
//! Work is parallel over camera frames (rayon); smoothing is per track.
//!
//! File `tracklets3d.txt` (see [`write_tracklets`]): one line per point,
//! `t frame id class x y z yaw depth_m lidar_points`, world frame.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::lidar::{self, CameraLidarPoint};
use super::AnnotateError;
use crate::recording::{layout, Detection, MotClass, Recording};

/// Per-class parameters of the lift and the track clean-up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassParams {
    /// Fastest plausible speed (m/s): clamps the outlier fit and bounds every smoothed step.
    pub max_speed_mps: f64,
    /// From the surface the sensors see (LiDAR returns, the box's bottom edge) to the
    /// agent's centre, along the viewing direction (m).
    pub centre_behind_surface_m: f64,
    /// A raw point farther than this from its window's robust line is an outlier (m).
    pub outlier_residual_m: f64,
    /// Below this smoothed speed the agent stands still and keeps its last heading (m/s).
    pub stationary_speed_mps: f64,
    /// The metric height a whole box spans, for the size prior `range ≈ fy · H / h_px`
    /// (m; the box of an agent's 3D extent: body height plus perspective of its depth).
    pub box_height_m: f64,
}

/// How boxes are lifted and tracks cleaned. [`Default`] gives the values used by
/// `trackletmapper annotate` (measured on the default world's train run, checked on eval).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackletConfig {
    /// Central share of the box width whose LiDAR points count (the sides show background).
    pub box_keep_width: f64,
    /// Share of the box height ignored at the top (head, background above shoulders).
    pub box_trim_top: f64,
    /// Share of the box height ignored at the bottom (ground in front of the feet).
    pub box_trim_bottom: f64,
    /// LiDAR points lower than this above the ground are ground returns (m).
    pub min_height_above_ground_m: f64,
    /// LiDAR points higher than this above the ground are not the agent (m).
    pub max_height_above_ground_m: f64,
    /// Neighbours (by horizontal range) farther apart than this start a new cluster (m).
    pub cluster_gap_m: f64,
    /// Spread of the size prior in log range: a cluster's point count is weighted by
    /// `exp(−ln²(r / r_prior) / 2σ²)`.
    pub size_prior_sigma: f64,
    /// Clusters nearer than `r_prior / k` or farther than `k · r_prior` are never the agent.
    pub size_prior_max_ratio: f64,
    /// Fewer agent points than this: the box is lifted by the ground-ray fallback.
    pub min_lidar_points: u32,
    /// Ground-ray hits farther than this (horizontal, m) are dropped, not trusted.
    pub max_ground_ray_range_m: f64,
    /// A box whose bottom edge is within this many pixels of the image's bottom is cut.
    pub border_margin_px: f64,
    /// Half-width of the Theil–Sen outlier window (s).
    pub outlier_window_s: f64,
    /// Half-width of the local-line smoother (s).
    pub smooth_half_window_s: f64,
    /// Tracks with fewer points than this after clean-up are dropped (one pose paints
    /// nothing).
    pub min_track_points: usize,
    pub pedestrian: ClassParams,
    pub car: ClassParams,
}

impl Default for TrackletConfig {
    fn default() -> Self {
        TrackletConfig {
            box_keep_width: 0.5,
            box_trim_top: 0.1,
            box_trim_bottom: 0.1,
            min_height_above_ground_m: 0.2,
            max_height_above_ground_m: 2.5,
            cluster_gap_m: 0.6,
            size_prior_sigma: 0.25,
            size_prior_max_ratio: 2.0,
            min_lidar_points: 3,
            max_ground_ray_range_m: 30.0,
            border_margin_px: 1.0,
            outlier_window_s: 1.0,
            smooth_half_window_s: 0.6,
            min_track_points: 2,
            pedestrian: ClassParams {
                max_speed_mps: 3.0,
                centre_behind_surface_m: 0.15,
                outlier_residual_m: 1.0,
                stationary_speed_mps: 0.3,
                box_height_m: 1.9,
            },
            car: ClassParams {
                max_speed_mps: 20.0,
                centre_behind_surface_m: 1.2,
                outlier_residual_m: 2.5,
                stationary_speed_mps: 0.5,
                box_height_m: 1.9,
            },
        }
    }
}

impl TrackletConfig {
    pub fn class(&self, class: MotClass) -> &ClassParams {
        match class {
            MotClass::Pedestrian => &self.pedestrian,
            MotClass::Car => &self.car,
        }
    }
}

/// One pose of a 3D tracklet (world frame, REP-103).
#[derive(Clone, Debug, PartialEq)]
pub struct TrackletPoint {
    /// 1-based camera frame, as in MOT files.
    pub frame: u32,
    /// Camera timestamp (s).
    pub t: f64,
    pub x: f64,
    pub y: f64,
    /// Ground height under the agent.
    pub z: f64,
    /// Heading about +z (rad), from the smoothed velocity.
    pub yaw: f64,
    /// Optical depth of the box's LiDAR cluster, or of the ground-ray hit (m).
    pub depth_m: f64,
    /// LiDAR points in the chosen cluster (0: lifted by the ground-ray fallback).
    pub lidar_points: u32,
}

/// One track lifted to 3D.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracklet3d {
    pub id: i64,
    pub class: MotClass,
    /// Strictly increasing frames.
    pub points: Vec<TrackletPoint>,
}

/// How a box was lifted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LiftSource {
    /// Range from the box's LiDAR cluster.
    Lidar,
    /// Bottom-centre ray intersected with the ground.
    GroundRay,
}

/// One box lifted to the ground, before outlier rejection and smoothing.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxLift {
    pub frame: u32,
    pub t: f64,
    pub id: i64,
    pub class: MotClass,
    pub x: f64,
    pub y: f64,
    pub depth_m: f64,
    pub lidar_points: u32,
    pub source: LiftSource,
}

/// What happened to the boxes, for `stats.json` and the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LiftStats {
    /// Rows given to [`lift_tracks`].
    pub boxes_in: usize,
    /// Rows without a track id (id < 0): not lifted.
    pub skipped_untracked: usize,
    /// Rows of a class other than pedestrian (1) or car (3): not lifted.
    pub skipped_class: usize,
    /// Rows whose frame the SLAM poses do not cover: not lifted.
    pub skipped_no_pose: usize,
    /// Lifted with the LiDAR cluster range.
    pub lifted_lidar: usize,
    /// Too few LiDAR points: lifted by intersecting the bottom-centre ray with the ground.
    pub lifted_ground_ray: usize,
    /// Too few LiDAR points and the box cut by the image's bottom or a side border (its
    /// bottom centre is not the agent's): dropped.
    pub truncated_without_lidar: usize,
    /// Too few LiDAR points and the ray misses the ground within range: dropped.
    pub no_ground_hit: usize,
    /// A second row of one track in one frame: dropped.
    pub duplicate_rows: usize,
    /// Raw points rejected by the Theil–Sen gate.
    pub rejected_outliers: usize,
    /// Smoothed points dropped so that no step exceeds the class's max speed.
    pub rejected_speed: usize,
    /// Points of tracks shorter than `min_track_points` after clean-up.
    pub dropped_short: usize,
    /// Points and tracklets written.
    pub points_out: usize,
    pub tracklets_out: usize,
    /// Camera frames processed.
    pub frames: usize,
}

/// Ground height lookup: world `(x, y)` → `z`, `None` when unknown.
pub type GroundFn<'a> = &'a (dyn Fn(f64, f64) -> Option<f64> + Sync);

/// Lifts every tracked box to 3D and cleans each track up (module doc, steps 1–7).
/// `ground(x, y)` gives the ground height in the world frame (`None` = unknown: the
/// robot's ground height, z of `world_from_base`, is used). `progress` is called once per
/// camera frame.
pub fn lift_tracks(
    rec: &Recording,
    tracks: &[Detection],
    ground: GroundFn<'_>,
    cfg: &TrackletConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<Tracklet3d>, LiftStats), AnnotateError> {
    let (lifts, mut stats) = lift_boxes(rec, tracks, ground, cfg, progress)?;
    let tracklets = smooth_tracks(rec, &lifts, ground, cfg, &mut stats);
    Ok((tracklets, stats))
}

/// Steps 1–4: every tracked box lifted to the ground, raw (ordered by frame, then input
/// order). Exposed so that the raw accuracy can be measured against the smoothed one.
pub fn lift_boxes(
    rec: &Recording,
    tracks: &[Detection],
    ground: GroundFn<'_>,
    cfg: &TrackletConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<BoxLift>, LiftStats), AnnotateError> {
    let mut stats = LiftStats {
        boxes_in: tracks.len(),
        ..LiftStats::default()
    };
    let mut by_frame: BTreeMap<u32, Vec<(&Detection, MotClass)>> = BTreeMap::new();
    for d in tracks {
        if d.id < 0 {
            stats.skipped_untracked += 1;
            continue;
        }
        let Some(class) = MotClass::from_id(d.class) else {
            stats.skipped_class += 1;
            continue;
        };
        if d.frame == 0 || d.frame as usize > rec.camera_times.len() {
            return Err(AnnotateError::invalid(
                rec.path(layout::CAMERA_TIMES),
                format!(
                    "track {} has a box in frame {}, but the recording has {} camera frames",
                    d.id,
                    d.frame,
                    rec.camera_times.len()
                ),
            ));
        }
        by_frame.entry(d.frame).or_default().push((d, class));
    }
    stats.frames = by_frame.len();
    let frames: Vec<(u32, Vec<(&Detection, MotClass)>)> = by_frame.into_iter().collect();
    let per_frame: Vec<Vec<BoxOutcome>> = frames
        .par_iter()
        .map(|(frame, boxes)| {
            let out = lift_frame(rec, *frame as usize - 1, boxes, ground, cfg);
            progress();
            out
        })
        .collect::<Result<_, _>>()?;
    let mut lifts = Vec::new();
    for outcome in per_frame.into_iter().flatten() {
        match outcome {
            BoxOutcome::Lifted(l) => {
                match l.source {
                    LiftSource::Lidar => stats.lifted_lidar += 1,
                    LiftSource::GroundRay => stats.lifted_ground_ray += 1,
                }
                lifts.push(l);
            }
            BoxOutcome::NoPose => stats.skipped_no_pose += 1,
            BoxOutcome::Truncated => stats.truncated_without_lidar += 1,
            BoxOutcome::NoGroundHit => stats.no_ground_hit += 1,
        }
    }
    Ok((lifts, stats))
}

enum BoxOutcome {
    Lifted(BoxLift),
    NoPose,
    Truncated,
    NoGroundHit,
}

/// The robot's ground height at time `t` (z of `world_from_base`).
fn robot_ground(rec: &Recording, t: f64) -> Option<f64> {
    rec.world_from_base(t).map(|p| p.translation.vector.z)
}

fn lift_frame(
    rec: &Recording,
    index: usize,
    boxes: &[(&Detection, MotClass)],
    ground: GroundFn<'_>,
    cfg: &TrackletConfig,
) -> Result<Vec<BoxOutcome>, AnnotateError> {
    let t = rec.camera_times[index];
    let (Some(world_from_camera), Some(robot_z)) =
        (lidar::world_from_camera(rec, t), robot_ground(rec, t))
    else {
        return Ok(boxes.iter().map(|_| BoxOutcome::NoPose).collect());
    };
    // No scan near the frame is not fatal: every box then takes the ground-ray fallback.
    let scan = lidar::frame_lidar(rec, index)?;
    let points: &[CameraLidarPoint] = scan.as_ref().map_or(&[], |s| s.points.as_slice());
    let ground_at = |x: f64, y: f64| ground(x, y).unwrap_or(robot_z);
    let frame = Frame {
        rec,
        t,
        world_from_camera,
        robot_z,
    };
    Ok(boxes
        .iter()
        .map(|&(d, class)| frame.lift_box(d, class, points, &ground_at, cfg))
        .collect())
}

struct Frame<'a> {
    rec: &'a Recording,
    t: f64,
    world_from_camera: Isometry3<f64>,
    robot_z: f64,
}

impl Frame<'_> {
    fn lift_box(
        &self,
        d: &Detection,
        class: MotClass,
        points: &[CameraLidarPoint],
        ground_at: &dyn Fn(f64, f64) -> f64,
        cfg: &TrackletConfig,
    ) -> BoxOutcome {
        let cam = &self.rec.calibration.camera;
        let params = cfg.class(class);
        let camera = self.world_from_camera.translation.vector;
        let (u0, u1) = (
            d.left + d.width * 0.5 * (1.0 - cfg.box_keep_width),
            d.left + d.width * 0.5 * (1.0 + cfg.box_keep_width),
        );
        let (v0, v1) = (
            d.top + d.height * cfg.box_trim_top,
            d.top + d.height * (1.0 - cfg.box_trim_bottom),
        );
        // (horizontal range, optical depth) of the agent's candidate points.
        let mut candidates: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.u >= u0 && p.u <= u1 && p.v >= v0 && p.v <= v1)
            .filter(|p| {
                let above = p.world.z - ground_at(p.world.x, p.world.y);
                above >= cfg.min_height_above_ground_m && above <= cfg.max_height_above_ground_m
            })
            .map(|p| ((p.world.x - camera.x).hypot(p.world.y - camera.y), p.depth))
            .collect();
        // The bearing: the bottom-centre pixel's ray, horizontal part.
        let (u_c, v_b) = (d.left + d.width * 0.5, d.top + d.height);
        let (xn, yn) = cam.unproject_normalised(u_c, v_b);
        let ray = self.world_from_camera.rotation * Vector3::new(xn, yn, 1.0);
        let horizontal = ray.x.hypot(ray.y);
        if horizontal < 1e-9 {
            return BoxOutcome::NoGroundHit;
        }
        let bearing = (ray.x / horizontal, ray.y / horizontal);
        let mk = |range: f64, depth_m: f64, lidar_points: u32, source| {
            let r = range + params.centre_behind_surface_m;
            BoxOutcome::Lifted(BoxLift {
                frame: d.frame,
                t: self.t,
                id: d.id,
                class,
                x: camera.x + r * bearing.0,
                y: camera.y + r * bearing.1,
                depth_m,
                lidar_points,
                source,
            })
        };
        let margin = cfg.border_margin_px;
        let (w, h) = (cam.width as f64, cam.height as f64);
        let cut_bottom = v_b >= h - 0.5 - margin;
        let cut_top = d.top <= -0.5 + margin;
        let cut_side = d.left <= -0.5 + margin || d.left + d.width >= w - 0.5 - margin;
        // The size prior needs the box's whole height; a cut box gets none.
        let prior = (!cut_bottom && !cut_top && d.height > 0.0).then(|| SizePrior {
            range: cam.fy * params.box_height_m / d.height,
            sigma: cfg.size_prior_sigma,
            max_ratio: cfg.size_prior_max_ratio,
        });
        if let Some((range, depth, n)) =
            dominant_cluster(&mut candidates, cfg.cluster_gap_m, prior.as_ref())
        {
            if n >= cfg.min_lidar_points as usize {
                return mk(range, depth, n as u32, LiftSource::Lidar);
            }
        }
        // The ground ray needs the agent's bottom centre: not there when the box is cut at
        // the bottom (feet outside) or at a side (the centre is outside).
        if cut_bottom || cut_side {
            return BoxOutcome::Truncated;
        }
        let Some(hit) = ray_ground(camera, ray, self.robot_z, ground_at) else {
            return BoxOutcome::NoGroundHit;
        };
        let range = (hit.x - camera.x).hypot(hit.y - camera.y);
        if range > cfg.max_ground_ray_range_m {
            return BoxOutcome::NoGroundHit;
        }
        let depth = (self.world_from_camera.inverse() * hit).z;
        mk(range, depth, 0, LiftSource::GroundRay)
    }
}

/// Intersects the ray `origin + s·dir` with the ground: first with the plane at `z0`, then
/// twice with the plane at the ground height under the previous hit (follows curbs).
fn ray_ground(
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    z0: f64,
    ground_at: &dyn Fn(f64, f64) -> f64,
) -> Option<Point3<f64>> {
    let mut z = z0;
    let mut hit = None;
    for _ in 0..3 {
        if dir.z >= -1e-9 {
            return None;
        }
        let s = (z - origin.z) / dir.z;
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let p = origin + s * dir;
        hit = Some(Point3::new(p.x, p.y, z));
        z = ground_at(p.x, p.y);
    }
    hit
}

/// The range a box's pixel height suggests (`fy · H / h_px`) and how much to trust it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SizePrior {
    pub range: f64,
    /// Spread in log range.
    pub sigma: f64,
    /// Clusters outside `[range / max_ratio, range · max_ratio]` are excluded.
    pub max_ratio: f64,
}

impl SizePrior {
    fn weight(&self, range: f64) -> f64 {
        let l = (range / self.range).ln();
        if l.is_nan() || l.abs() > self.max_ratio.ln() {
            return 0.0;
        }
        (-l * l / (2.0 * self.sigma * self.sigma)).exp()
    }
}

/// Sorts `points` (horizontal range, optical depth) by range, splits them at gaps wider
/// than `gap`, and returns the winning cluster's (median range, median depth, size): the
/// one with the most points — weighted by the size prior when there is one — ties to the
/// nearer. `None` when no cluster has weight.
pub fn dominant_cluster(
    points: &mut [(f64, f64)],
    gap: f64,
    prior: Option<&SizePrior>,
) -> Option<(f64, f64, usize)> {
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best: Option<(usize, usize, f64)> = None;
    let mut start = 0;
    for i in 1..=points.len() {
        if i == points.len() || points[i].0 - points[i - 1].0 > gap {
            let len = i - start;
            let score = match prior {
                Some(p) => {
                    let r = median(points[start..i].iter().map(|p| p.0).collect()).unwrap_or(0.0);
                    len as f64 * p.weight(r)
                }
                None => len as f64,
            };
            if score > 0.0 && best.is_none_or(|(_, _, s)| score > s) {
                best = Some((start, len, score));
            }
            start = i;
        }
    }
    let (start, len, _) = best?;
    let cluster = &points[start..start + len];
    let range = median(cluster.iter().map(|p| p.0).collect())?;
    let depth = median(cluster.iter().map(|p| p.1).collect())?;
    Some((range, depth, len))
}

/// Median (mean of the middle two for even lengths); `None` for no values.
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Theil–Sen line through `(t, y)`: slope = median of the pairwise slopes over pairs with
/// distinct `t`, intercept = median of `y − slope·t` (scipy's `theilslopes(method="joint")`).
/// `None` with fewer than two distinct times.
pub fn theil_sen(t: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let mut slopes = Vec::with_capacity(t.len() * t.len() / 2);
    for i in 0..t.len() {
        for j in i + 1..t.len() {
            let dt = t[j] - t[i];
            if dt != 0.0 {
                slopes.push((y[j] - y[i]) / dt);
            }
        }
    }
    let slope = median(slopes)?;
    let intercept = median(t.iter().zip(y).map(|(t, y)| y - slope * t).collect())?;
    Some((slope, intercept))
}

/// Least-squares line through `(t, y)` evaluated at `t0`: (value, slope); a single point
/// (or one distinct time) gives its mean and slope 0.
fn local_line(t: &[f64], y: &[f64], t0: f64) -> (f64, f64) {
    let n = t.len() as f64;
    let tm = t.iter().sum::<f64>() / n;
    let ym = y.iter().sum::<f64>() / n;
    let stt: f64 = t.iter().map(|t| (t - tm) * (t - tm)).sum();
    if stt < 1e-12 {
        return (ym, 0.0);
    }
    let sty: f64 = t.iter().zip(y).map(|(t, y)| (t - tm) * (y - ym)).sum();
    let slope = sty / stt;
    (ym + slope * (t0 - tm), slope)
}

/// Steps 5–7 for every track: outlier gate, smoothing, heading, speed guarantee. `z` comes
/// from `ground` at the smoothed position (else the robot's ground height at that time).
pub fn smooth_tracks(
    rec: &Recording,
    lifts: &[BoxLift],
    ground: GroundFn<'_>,
    cfg: &TrackletConfig,
    stats: &mut LiftStats,
) -> Vec<Tracklet3d> {
    let mut by_track: BTreeMap<i64, Vec<&BoxLift>> = BTreeMap::new();
    for l in lifts {
        by_track.entry(l.id).or_default().push(l);
    }
    let mut out = Vec::with_capacity(by_track.len());
    for (id, mut raw) in by_track {
        raw.sort_by_key(|l| l.frame);
        let before = raw.len();
        raw.dedup_by_key(|l| l.frame);
        stats.duplicate_rows += before - raw.len();
        // A track keeps the class of most of its boxes (ties: pedestrian, the slower).
        let cars = raw.iter().filter(|l| l.class == MotClass::Car).count();
        let class = if 2 * cars > raw.len() {
            MotClass::Car
        } else {
            MotClass::Pedestrian
        };
        let params = cfg.class(class);
        let inliers = reject_outliers(&raw, params, cfg.outlier_window_s);
        stats.rejected_outliers += raw.len() - inliers.len();
        let mut points = smooth(&inliers, params, cfg.smooth_half_window_s);
        let kept = fastest_feasible_chain(&points, params.max_speed_mps);
        stats.rejected_speed += points.len() - kept.len();
        points = kept.into_iter().map(|i| points[i].clone()).collect();
        if points.len() < cfg.min_track_points {
            stats.dropped_short += points.len();
            continue;
        }
        for p in &mut points {
            p.z = ground(p.x, p.y)
                .or_else(|| robot_ground(rec, p.t))
                .unwrap_or(0.0);
        }
        stats.points_out += points.len();
        out.push(Tracklet3d { id, class, points });
    }
    stats.tracklets_out = out.len();
    out
}

/// The raw points whose distance from their window's Theil–Sen line is within the class's
/// residual. Windows with fewer than three points cannot judge: their point is kept.
fn reject_outliers<'a>(
    raw: &[&'a BoxLift],
    params: &ClassParams,
    window_s: f64,
) -> Vec<&'a BoxLift> {
    let mut kept = Vec::with_capacity(raw.len());
    for (i, p) in raw.iter().enumerate() {
        let window: Vec<&BoxLift> = raw
            .iter()
            .filter(|q| (q.t - p.t).abs() <= window_s)
            .copied()
            .collect();
        if window.len() < 3 {
            kept.push(raw[i]);
            continue;
        }
        // Times relative to the point: the intercept is then the prediction at p.
        let t: Vec<f64> = window.iter().map(|q| q.t - p.t).collect();
        let xs: Vec<f64> = window.iter().map(|q| q.x).collect();
        let ys: Vec<f64> = window.iter().map(|q| q.y).collect();
        let (Some((vx, _)), Some((vy, _))) = (theil_sen(&t, &xs), theil_sen(&t, &ys)) else {
            kept.push(raw[i]);
            continue;
        };
        // An implausible speed is clamped to the class's max before predicting.
        let speed = vx.hypot(vy);
        let k = if speed > params.max_speed_mps {
            params.max_speed_mps / speed
        } else {
            1.0
        };
        let (vx, vy) = (vx * k, vy * k);
        let px = median(t.iter().zip(&xs).map(|(t, x)| x - vx * t).collect());
        let py = median(t.iter().zip(&ys).map(|(t, y)| y - vy * t).collect());
        let (Some(px), Some(py)) = (px, py) else {
            kept.push(raw[i]);
            continue;
        };
        if (p.x - px).hypot(p.y - py) <= params.outlier_residual_m {
            kept.push(raw[i]);
        }
    }
    kept
}

/// Local least-squares line per point over the inliers within ±`half_window_s`: position,
/// velocity, heading (module doc, step 6). `z` is filled in later.
fn smooth(inliers: &[&BoxLift], params: &ClassParams, half_window_s: f64) -> Vec<TrackletPoint> {
    let mut points: Vec<TrackletPoint> = Vec::with_capacity(inliers.len());
    let mut headings: Vec<Option<f64>> = Vec::with_capacity(inliers.len());
    for p in inliers {
        let window: Vec<&BoxLift> = inliers
            .iter()
            .filter(|q| (q.t - p.t).abs() <= half_window_s)
            .copied()
            .collect();
        let t: Vec<f64> = window.iter().map(|q| q.t).collect();
        let xs: Vec<f64> = window.iter().map(|q| q.x).collect();
        let ys: Vec<f64> = window.iter().map(|q| q.y).collect();
        let (x, vx) = local_line(&t, &xs, p.t);
        let (y, vy) = local_line(&t, &ys, p.t);
        headings.push((vx.hypot(vy) >= params.stationary_speed_mps).then(|| vy.atan2(vx)));
        points.push(TrackletPoint {
            frame: p.frame,
            t: p.t,
            x,
            y,
            z: 0.0,
            yaw: 0.0,
            depth_m: p.depth_m,
            lidar_points: p.lidar_points,
        });
    }
    let mut last = headings.iter().flatten().next().copied().unwrap_or(0.0);
    for (p, h) in points.iter_mut().zip(&headings) {
        if let Some(h) = h {
            last = *h;
        }
        p.yaw = last;
    }
    points
}

/// Indices of the longest subsequence of `points` in which every step is at most
/// `max_speed` fast (ties: the earliest end). O(n²), n = points of one track.
fn fastest_feasible_chain(points: &[TrackletPoint], max_speed: f64) -> Vec<usize> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let mut best = vec![1usize; n];
    let mut parent = vec![usize::MAX; n];
    for i in 0..n {
        for j in 0..i {
            if best[j] + 1 > best[i] && step_feasible(&points[j], &points[i], max_speed) {
                best[i] = best[j] + 1;
                parent[i] = j;
            }
        }
    }
    let mut end = 0;
    for i in 1..n {
        if best[i] > best[end] {
            end = i;
        }
    }
    let mut chain = vec![end];
    while parent[end] != usize::MAX {
        end = parent[end];
        chain.push(end);
    }
    chain.reverse();
    chain
}

/// Whether going from `a` to `b` needs at most `max_speed` (horizontal).
pub fn step_feasible(a: &TrackletPoint, b: &TrackletPoint, max_speed: f64) -> bool {
    let dt = b.t - a.t;
    dt > 0.0 && (b.x - a.x).hypot(b.y - a.y) <= max_speed * dt
}

/// Header of `tracklets3d.txt`.
pub const TRACKLETS_HEADER: &str = "\
# tracklets3d.txt: tracked agents lifted to the ground (trackletmapper annotate)
# world frame (REP-103: x forward, y left, z up at the first pose), metres, radians, seconds
# one line per point, the points of one tracklet consecutive and in increasing frame
# t frame id class x y z yaw depth_m lidar_points
";

/// Writes `tracklets3d.txt` atomically (through [`crate::fsutil`]).
pub fn write_tracklets(path: &Path, tracklets: &[Tracklet3d]) -> Result<(), AnnotateError> {
    crate::fsutil::write_bytes_atomic(path, tracklets_to_text(tracklets).as_bytes())?;
    Ok(())
}

/// The text of `tracklets3d.txt`.
pub fn tracklets_to_text(tracklets: &[Tracklet3d]) -> String {
    let mut s = String::from(TRACKLETS_HEADER);
    for tr in tracklets {
        for p in &tr.points {
            let _ = writeln!(
                s,
                "{:.6} {} {} {} {:.4} {:.4} {:.4} {:.5} {:.3} {}",
                p.t,
                p.frame,
                tr.id,
                tr.class.id(),
                p.x,
                p.y,
                p.z,
                p.yaw,
                p.depth_m,
                p.lidar_points
            );
        }
    }
    s
}

/// Reads `tracklets3d.txt`; errors name the file, the line, the column and what was expected.
pub fn read_tracklets(path: &Path) -> Result<Vec<Tracklet3d>, AnnotateError> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::fsutil::PathError::new(path, e))?;
    parse_tracklets(path, &text)
}

/// Parses the text of `tracklets3d.txt` (`path` is for the messages).
pub fn parse_tracklets(path: &Path, text: &str) -> Result<Vec<Tracklet3d>, AnnotateError> {
    const FIELDS: [&str; 10] = [
        "t",
        "frame",
        "id",
        "class",
        "x",
        "y",
        "z",
        "yaw",
        "depth_m",
        "lidar_points",
    ];
    let bad = |line: usize, col: usize, expected: &str, found: &str| {
        AnnotateError::invalid(
            path,
            format!(
                "line {line}, column {col} ({}): expected {expected}, found {found:?}",
                FIELDS[col - 1]
            ),
        )
    };
    let mut out: Vec<Tracklet3d> = Vec::new();
    let mut seen: std::collections::HashSet<i64> = std::collections::HashSet::new();
    for (lineno, line) in crate::recording::data_lines(text) {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != FIELDS.len() {
            return Err(AnnotateError::invalid(
                path,
                format!(
                    "line {lineno}: expected 10 fields ({}), found {}",
                    FIELDS.join(" "),
                    f.len()
                ),
            ));
        }
        let real = |col: usize| -> Result<f64, AnnotateError> {
            match f[col - 1].parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(bad(lineno, col, "a finite number", f[col - 1])),
            }
        };
        let frame: u32 = match f[1].parse::<u32>() {
            Ok(v) if v >= 1 => v,
            _ => return Err(bad(lineno, 2, "a 1-based frame number", f[1])),
        };
        let id: i64 = f[2]
            .parse()
            .map_err(|_| bad(lineno, 3, "an integer track id", f[2]))?;
        let class = f[3]
            .parse::<i32>()
            .ok()
            .and_then(MotClass::from_id)
            .ok_or_else(|| bad(lineno, 4, "class 1 (pedestrian) or 3 (car)", f[3]))?;
        let lidar_points: u32 = f[9]
            .parse()
            .map_err(|_| bad(lineno, 10, "a non-negative integer", f[9]))?;
        let point = TrackletPoint {
            frame,
            t: real(1)?,
            x: real(5)?,
            y: real(6)?,
            z: real(7)?,
            yaw: real(8)?,
            depth_m: real(9)?,
            lidar_points,
        };
        match out.last_mut() {
            Some(tr) if tr.id == id => {
                if tr.class != class {
                    return Err(bad(
                        lineno,
                        4,
                        &format!("class {} as on the track's earlier lines", tr.class.id()),
                        f[3],
                    ));
                }
                if tr.points.last().is_some_and(|q| q.frame >= frame) {
                    return Err(bad(
                        lineno,
                        2,
                        "a frame after the track's previous line",
                        f[1],
                    ));
                }
                tr.points.push(point);
            }
            _ => {
                if !seen.insert(id) {
                    return Err(bad(
                        lineno,
                        3,
                        "the lines of one track to be consecutive (this id appeared earlier)",
                        f[2],
                    ));
                }
                out.push(Tracklet3d {
                    id,
                    class,
                    points: vec![point],
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(frame: u32, x: f64, y: f64) -> TrackletPoint {
        TrackletPoint {
            frame,
            t: frame as f64 * 0.2,
            x,
            y,
            z: 0.12,
            yaw: 0.5,
            depth_m: 7.25,
            lidar_points: 12,
        }
    }

    fn sample() -> Vec<Tracklet3d> {
        vec![
            Tracklet3d {
                id: 7,
                class: MotClass::Pedestrian,
                points: vec![
                    point(1, 1.23456, -2.5),
                    point(2, 1.5, -2.25),
                    point(5, 2.0, -1.0),
                ],
            },
            Tracklet3d {
                id: 3,
                class: MotClass::Car,
                points: vec![TrackletPoint {
                    lidar_points: 0,
                    yaw: -3.0,
                    ..point(4, -100.0, 55.5)
                }],
            },
        ]
    }

    #[test]
    fn file_round_trip() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("annotation/tracklets3d.txt");
        let tracklets = sample();
        write_tracklets(&path, &tracklets).expect("write");
        let text = std::fs::read_to_string(&path).expect("read text");
        assert!(text.starts_with(TRACKLETS_HEADER));
        let back = read_tracklets(&path).expect("read");
        assert_eq!(back.len(), tracklets.len());
        for (a, b) in tracklets.iter().zip(&back) {
            assert_eq!(
                (a.id, a.class, a.points.len()),
                (b.id, b.class, b.points.len())
            );
            for (p, q) in a.points.iter().zip(&b.points) {
                assert_eq!((p.frame, p.lidar_points), (q.frame, q.lidar_points));
                for (u, v, tol) in [
                    (p.t, q.t, 5e-7),
                    (p.x, q.x, 5e-5),
                    (p.y, q.y, 5e-5),
                    (p.z, q.z, 5e-5),
                    (p.yaw, q.yaw, 5e-6),
                    (p.depth_m, q.depth_m, 5e-4),
                ] {
                    assert!((u - v).abs() <= tol, "{u} vs {v}");
                }
            }
        }
        // What was read writes the same bytes again.
        assert_eq!(tracklets_to_text(&back), text);
        // No temp file left beside it.
        let names: Vec<_> = std::fs::read_dir(path.parent().expect("dir"))
            .expect("ls")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn malformed_files_name_line_and_field() {
        let good = "0.2 1 7 1 1.0 2.0 0.1 0.0 5.0 3\n";
        let cases = [
            (
                "0.2 1 7 1 1.0 2.0 0.1 0.0 5.0\n",
                "line 1: expected 10 fields",
            ),
            (
                "0.2 0 7 1 1.0 2.0 0.1 0.0 5.0 3\n",
                "line 1, column 2 (frame)",
            ),
            (
                "0.2 1 7 2 1.0 2.0 0.1 0.0 5.0 3\n",
                "line 1, column 4 (class)",
            ),
            ("0.2 1 7 1 nan 2.0 0.1 0.0 5.0 3\n", "line 1, column 5 (x)"),
            (
                "0.2 1 7 1 1.0 2.0 0.1 0.0 5.0 -3\n",
                "line 1, column 10 (lidar_points)",
            ),
            ("0.2 1 x 1 1.0 2.0 0.1 0.0 5.0 3\n", "line 1, column 3 (id)"),
            // Frames must increase within a track.
            (
                "# c\n0.4 2 7 1 1 2 0 0 5 3\n0.2 1 7 1 1 2 0 0 5 3\n",
                "line 3, column 2 (frame)",
            ),
            // One track's lines are consecutive.
            (
                "0.2 1 7 1 1 2 0 0 5 3\n0.2 1 8 1 1 2 0 0 5 3\n0.4 2 7 1 1 2 0 0 5 3\n",
                "line 3, column 3 (id)",
            ),
            // One class per track.
            (
                "0.2 1 7 1 1 2 0 0 5 3\n0.4 2 7 3 1 2 0 0 5 3\n",
                "line 2, column 4 (class)",
            ),
        ];
        let path = Path::new("/rec/annotation/tracklets3d.txt");
        assert_eq!(parse_tracklets(path, good).expect("good").len(), 1);
        for (text, expected) in cases {
            let err = parse_tracklets(path, text).expect_err(text).to_string();
            assert!(
                err.starts_with("/rec/annotation/tracklets3d.txt: "),
                "{err}"
            );
            assert!(
                err.contains(expected),
                "{err:?} should contain {expected:?}"
            );
        }
        let missing = read_tracklets(Path::new("/nonexistent/tracklets3d.txt"))
            .expect_err("missing file")
            .to_string();
        assert!(
            missing.contains("/nonexistent/tracklets3d.txt"),
            "{missing}"
        );
    }

    /// Against scipy.stats.theilslopes(method="joint"):
    /// scripts/reference/theil_sen_scipy.py made the fixture.
    #[test]
    fn theil_sen_matches_scipy() {
        let text = include_str!("../../tests/fixtures/theil_sen_scipy.json");
        let fixture: serde_json::Value = serde_json::from_str(text).expect("json");
        let cases = fixture["cases"].as_array().expect("cases");
        assert_eq!(cases.len(), 40);
        let floats = |v: &serde_json::Value| -> Vec<f64> {
            v.as_array()
                .expect("array")
                .iter()
                .map(|x| x.as_f64().expect("f64"))
                .collect()
        };
        for c in cases {
            let (t, y) = (floats(&c["t"]), floats(&c["y"]));
            let (slope, intercept) = theil_sen(&t, &y).expect("a line");
            let (s, i) = (
                c["slope"].as_f64().expect("s"),
                c["intercept"].as_f64().expect("i"),
            );
            assert!((slope - s).abs() < 1e-9 * (1.0 + s.abs()), "{slope} vs {s}");
            assert!(
                (intercept - i).abs() < 1e-9 * (1.0 + i.abs()),
                "{intercept} vs {i}"
            );
        }
        assert_eq!(theil_sen(&[1.0, 1.0], &[0.0, 5.0]), None);
    }

    #[test]
    fn dominant_cluster_ignores_occluder_and_background() {
        // A pole at 4 m (3 points), the person at 8 m (6 points), a wall at 12 m (5 points).
        let mut pts: Vec<(f64, f64)> = [4.0, 4.05, 4.1]
            .iter()
            .chain(&[7.9, 8.0, 8.05, 8.1, 8.2, 8.3])
            .chain(&[12.0, 12.1, 12.2, 12.3, 12.4])
            .map(|&r| (r, r * 0.98))
            .collect();
        let (range, depth, n) = dominant_cluster(&mut pts, 0.6, None).expect("cluster");
        assert_eq!(n, 6);
        assert!((range - 8.075).abs() < 1e-12, "{range}");
        assert!((depth - 8.075 * 0.98).abs() < 1e-12, "{depth}");
        // Equal sizes: the nearer wins.
        let mut tie = vec![(5.0, 5.0), (5.1, 5.1), (9.0, 9.0), (9.1, 9.1)];
        assert_eq!(dominant_cluster(&mut tie, 0.6, None).map(|c| c.2), Some(2));
        assert!((dominant_cluster(&mut tie, 0.6, None).expect("c").0 - 5.05).abs() < 1e-12);
        assert_eq!(dominant_cluster(&mut [], 0.6, None), None);
        // A box whose height says ~12 m: the wall wins over the person; nothing near 30 m.
        let prior = SizePrior {
            range: 12.0,
            sigma: 0.25,
            max_ratio: 2.0,
        };
        let c = dominant_cluster(&mut pts, 0.6, Some(&prior)).expect("cluster");
        assert_eq!(c.2, 5);
        let far = SizePrior {
            range: 30.0,
            ..prior
        };
        assert_eq!(dominant_cluster(&mut pts, 0.6, Some(&far)), None);
    }

    #[test]
    fn feasible_chain_drops_the_jump_not_the_track() {
        // A walker at 1 m/s with one point 6 m off: only that point goes.
        let mut pts: Vec<TrackletPoint> = (1..=10).map(|f| point(f, f as f64 * 0.2, 0.0)).collect();
        pts[4].y = 6.0;
        let chain = fastest_feasible_chain(&pts, 3.0);
        assert_eq!(chain, vec![0, 1, 2, 3, 5, 6, 7, 8, 9]);
        for w in chain.windows(2) {
            assert!(step_feasible(&pts[w[0]], &pts[w[1]], 3.0));
        }
        // An outlier at the start does not take the rest with it.
        pts[4].y = 0.0;
        pts[0].x = -20.0;
        assert_eq!(
            fastest_feasible_chain(&pts, 3.0),
            (1..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn ground_ray_follows_the_curb() {
        // Camera 1 m above the road, looking 45° down along +x; the ground rises to 0.5 m
        // beyond x = 0.4, which the ray passes over: it meets the raised plane at x = 0.5.
        let ground = |x: f64, _y: f64| if x > 0.4 { 0.5 } else { 0.0 };
        let hit = ray_ground(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, -1.0),
            0.0,
            &ground,
        )
        .expect("hit");
        assert!(
            (hit.x - 0.5).abs() < 1e-12 && (hit.z - 0.5).abs() < 1e-12,
            "{hit:?}"
        );
        assert!(ray_ground(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 0.1),
            0.0,
            &ground
        )
        .is_none());
    }
}
