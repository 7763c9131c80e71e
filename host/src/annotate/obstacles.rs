//! # Dense obstacles and dense LiDAR depth per camera frame
//!
//! Paper supplement C: "obstacle: pixels whose LiDAR point lies more than 0.20 m above the
//! estimated ground" (the detection-box part is added in `labels`). A 32-beam LiDAR gives
//! a few thousand dots per image, the paper's labels are dense, so the dots are spread
//! into dense images. Per frame ([`frame_geometry`]):
//!
//! 1. **Visibility filter.** The LiDAR sits 0.35 m above and 0.25 m behind the camera, so
//!    it sees over cars and round poles to surfaces the camera cannot see; projected, those
//!    far points land between the near object's dots and would punch "ground" holes into
//!    it. A point is dropped when another point within a small pixel window
//!    ([`ObstacleConfig::occlusion_window_px`]) is nearer by more than
//!    [`ObstacleConfig::occlusion_margin`] of its depth.
//! 2. **Height above ground.** Each point's height is `z − ground(x, y)` with the fused
//!    [`GroundMap`] (bilinear; the nearest known cell within
//!    [`ObstacleConfig::ground_search_m`] for points over unmapped cells, e.g. a facade
//!    whose foot cell was rejected as ground). Beyond the mapped ground (a facade 60 m
//!    away; the map reaches ~35 m from the path) the ground is the first known cell on the
//!    line of sight back towards the camera, raised by
//!    [`ObstacleConfig::unknown_ground_slope`] (3 %, a street's grade) × the distance from
//!    it: the highest plausible ground, so the height is a lower bound and such a point is
//!    an obstacle only if it stands out of any plausible ground. With no map at all, the
//!    robot's own ground height plays that part.
//! 3. **Splat and densify** with the core's [`obstacle`] functions (the code the
//!    coprocessor runs): nearest point per pixel, then gaps of at most
//!    [`DensifyParams::max_gap_x`] pixels along rows and [`DensifyParams::max_gap_y`]
//!    along columns are bridged (linearly, nearest across depth jumps). The bounds are a
//!    little above the dot spacing (azimuth step along rows, the 1.33° beam spacing along
//!    columns), so the sky, which returns nothing, and the image band below the lowest
//!    beam stay unknown: obstacles are never invented there. The core's `f32` maths gets
//!    coordinates relative to the camera (a city is kilometres wide; f32 near 1 km has
//!    60 µm steps, relative coordinates keep them at µm).
//! 4. **Above the top beam.** The LiDAR's highest beam is at +10.7°, the camera looks up
//!    to ~+18°: the top band of buildings has no returns. Where the *top beam* still hit a
//!    structure above the threshold, the LiDAR never saw that structure's top, so it is
//!    extended upward as a vertical surface at the same depth by
//!    [`ObstacleConfig::extend_up_m`]; where a lower beam gave the column's highest
//!    return, the beams above passed over the object's top and nothing is extended.
//!    The extension is bounded in metres, not to the image top, because a tree crown or a
//!    lamp post ends somewhere above the top beam and the sky behind must not become an
//!    obstacle.
//! 5. **Mask.** The core's [`obstacle::mark_obstacles`] at
//!    [`ObstacleConfig::height_threshold_m`] (0.20 m, the paper's).
//! 6. **Above the horizon, from the image** ([`ObstacleConfig::sky_fill`]). About a fifth
//!    of the obstacle pixels have no LiDAR depth: roofs above the top beam and facades
//!    beyond the 80 m range. A geometric argument labels them without a depth: a ray that
//!    rises more than `atan(unknown_ground_slope)` (+ [`ObstacleConfig::sky_fill_margin_deg`])
//!    above the world's horizontal never meets any plausible ground (≤ 3 % grade), and
//!    the camera stands 1.45 m above its own ground, so whatever such a ray hits stands
//!    more than 0.20 m above the ground: an obstacle — unless the ray sees the sky. The
//!    sky is told apart by colour, per frame: *certain sky* seeds are the pixels above the
//!    top beam's elevation in columns where no beam above the horizon returned anything
//!    (there a structure would have to be beyond 80 m and taller than ~16 m); in a street
//!    canyon where every column saw structure, the columns without a top-beam return are
//!    the second choice. The sky model is a box in (R, G, B, R − G, G − B) over the
//!    seeds' 1–99 % quantiles ± [`ObstacleConfig::sky_colour_margin`]; with fewer than
//!    [`ObstacleConfig::sky_min_seeds`] seeds nothing is filled. Every pixel without
//!    depth above that horizon whose colour is outside the box becomes an obstacle (the
//!    mask only: its depth and height stay unknown). What it must not do: paint the sky
//!    (sky-coloured pixels are never marked, whatever the geometry), or the ground (only
//!    rays above every plausible ground are touched, and only where the LiDAR gave no
//!    depth). A white facade inside the sky box stays unlabelled (recall, not precision).
//!    Per column, the horizon row is a binary search over the rows (~8 unprojections).
//!
//! Sensor-only: calibration, camera image, SLAM poses, LiDAR and the ground map (itself
//! from LiDAR).

// `!(a > b)` is written on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use trackletmapper_core::footprint::{FlagImage, SourceFlags};
use trackletmapper_core::obstacle::{
    self, clear_samples, densify, splat_points, DensifyParams, FillMode, HeightFnGround,
};

use super::ground::GroundMap;
use super::lidar::{world_from_camera, FrameLidar};
use super::AnnotateError;
use crate::recording::{layout, CameraIntrinsics, Recording};

/// Parameters of [`frame_geometry`]; [`Default`] suits the project's 320×240 camera
/// (fx ≈ 208 px) and a 32-beam LiDAR with 0.4–0.8° azimuth steps.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleConfig {
    /// The paper's obstacle height above the ground (0.20 m).
    pub height_threshold_m: f32,
    /// Gap bridging of the sparse depth and height images (core `densify`).
    pub densify: DensifyParams,
    /// Half-widths `(columns, rows)` of the visibility filter's window (pixels).
    pub occlusion_window_px: (usize, usize),
    /// A point is hidden when a point in its window is nearer than `(1 − margin) · depth`.
    pub occlusion_margin: f32,
    /// Search radius for the nearest known ground cell (metres).
    pub ground_search_m: f64,
    /// Slope of the highest plausible ground beyond the map (rise per metre).
    pub unknown_ground_slope: f64,
    /// Upward extension of structures that the LiDAR's top beam still hit (metres).
    pub extend_up_m: f32,
    /// Longest column gap closed between two structure samples at a similar depth (pixels).
    pub structure_gap_px: usize,
    /// Label the non-sky pixels without depth above the horizon from the camera image
    /// (module doc, step 6).
    pub sky_fill: bool,
    /// Margin above the steepest plausible ground (`atan(unknown_ground_slope)`), degrees.
    pub sky_fill_margin_deg: f64,
    /// Margin of the sky colour box beyond the seeds' 1–99 % quantiles (8-bit levels).
    pub sky_colour_margin: i16,
    /// Fewest sky seed pixels for a sky colour model; with fewer, step 6 is skipped.
    pub sky_min_seeds: usize,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        ObstacleConfig {
            height_threshold_m: obstacle::DEFAULT_OBSTACLE_HEIGHT_M,
            densify: DensifyParams {
                max_gap_x: 6,
                max_gap_y: 8,
                mode: FillMode::Linear,
                max_jump_rel: 0.1,
            },
            occlusion_window_px: (2, 4),
            occlusion_margin: 0.15,
            ground_search_m: 3.0,
            unknown_ground_slope: 0.03,
            extend_up_m: 3.0,
            structure_gap_px: 40,
            sky_fill: true,
            sky_fill_margin_deg: 0.5,
            sky_colour_margin: 8,
            sky_min_seeds: 50,
        }
    }
}

impl ObstacleConfig {
    /// [`Default`] with the pixel bounds scaled to a camera's focal length (the defaults
    /// are for fx ≈ 208 px), so a VGA camera bridges twice the pixels.
    pub fn for_focal_length(fx: f64, fy: f64) -> ObstacleConfig {
        let d = ObstacleConfig::default();
        let sx = (fx / 208.5).max(0.25);
        let sy = (fy / 208.5).max(0.25);
        let scale = |v: usize, s: f64| ((v as f64 * s).round() as usize).max(1);
        ObstacleConfig {
            densify: DensifyParams {
                max_gap_x: scale(d.densify.max_gap_x, sx),
                max_gap_y: scale(d.densify.max_gap_y, sy),
                ..d.densify
            },
            occlusion_window_px: (
                scale(d.occlusion_window_px.0, sx),
                scale(d.occlusion_window_px.1, sy),
            ),
            structure_gap_px: scale(d.structure_gap_px, sy),
            ..d
        }
    }
}

/// Per-frame dense geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameGeometry {
    pub width: usize,
    pub height: usize,
    /// Dense optical depth in metres, NaN = unknown — used by the lead as the occlusion buffer
    /// for footprints (core::footprint::DepthImage convention: NaN or ≤ 0 unknown).
    pub depth: Vec<f32>,
    /// Height above the ground of the surface seen through each pixel (NaN unknown).
    pub height_above_ground: Vec<f32>,
    /// Dense obstacle mask: structure more than the threshold above the ground.
    pub obstacle: Vec<bool>,
    /// LiDAR points that landed on the image after the visibility filter.
    pub lidar_points: usize,
    /// Pixels that step 6 marked from the image; `None` without an image or a sky model.
    pub sky_filled: Option<usize>,
}

/// Indices of the points of `depth_at` (pixel col, row, depth) that no other point within
/// the window hides (module doc, step 1).
fn visible_points(
    pixels: &[(usize, usize, f32)],
    width: usize,
    height: usize,
    window: (usize, usize),
    margin: f32,
) -> Vec<bool> {
    let mut nearest = vec![f32::INFINITY; width * height];
    for &(c, r, d) in pixels {
        let slot = &mut nearest[r * width + c];
        *slot = slot.min(d);
    }
    // Separable running minimum: rows, then columns.
    let mut rows_min = vec![f32::INFINITY; width * height];
    for r in 0..height {
        for c in 0..width {
            let lo = c.saturating_sub(window.0);
            let hi = (c + window.0).min(width - 1);
            rows_min[r * width + c] = nearest[r * width + lo..=r * width + hi]
                .iter()
                .fold(f32::INFINITY, |a, &b| a.min(b));
        }
    }
    let mut win_min = vec![f32::INFINITY; width * height];
    for c in 0..width {
        for r in 0..height {
            let lo = r.saturating_sub(window.1);
            let hi = (r + window.1).min(height - 1);
            win_min[r * width + c] = (lo..=hi)
                .map(|rr| rows_min[rr * width + c])
                .fold(f32::INFINITY, f32::min);
        }
    }
    pixels
        .iter()
        .map(|&(c, r, d)| !(win_min[r * width + c] < d * (1.0 - margin)))
        .collect()
}

/// Fills column gaps of at most [`ObstacleConfig::structure_gap_px`] pixels whose ends are
/// both structure (height above the threshold) at depths within `max_jump_rel` of each
/// other: a window or a dark panel in a facade returns nothing, the facade around it does.
/// Columns only: the sky is never below a structure within one column, while a row can
/// pass from one building through the sky to the next at a similar depth.
fn bridge_structure_columns(
    depth: &mut [f32],
    height: &mut [f32],
    w: usize,
    h: usize,
    cfg: &ObstacleConfig,
) {
    let thr = cfg.height_threshold_m;
    for c in 0..w {
        let mut last: Option<usize> = None;
        for r in 0..h {
            let i = r * w + c;
            if depth[i].is_nan() || height[i].is_nan() {
                continue;
            }
            if let Some(rl) = last {
                let j = rl * w + c;
                let gap = r - rl - 1;
                let (da, db) = (depth[j], depth[i]);
                let similar = (da - db).abs() <= cfg.densify.max_jump_rel * da.min(db);
                if gap > 0
                    && gap <= cfg.structure_gap_px
                    && height[j] > thr
                    && height[i] > thr
                    && similar
                {
                    let (ha, hb) = (height[j], height[i]);
                    for k in 1..=gap {
                        let t = k as f32 / (gap + 1) as f32;
                        depth[(rl + k) * w + c] = da + (db - da) * t;
                        height[(rl + k) * w + c] = ha + (hb - ha) * t;
                    }
                }
            }
            last = Some(r);
        }
    }
}

/// Number of rows, counted from the image top, whose pixel-centre ray in column `c` rises
/// more than `elevation` (radians) above the world's horizontal plane. The elevation falls
/// monotonically down a column (a camera rolled less than 90°, a modest distortion), so a
/// binary search over the rows needs ~8 unprojections per column.
fn rows_above_elevation(
    cam: &CameraIntrinsics,
    world_from_cam: &UnitQuaternion<f64>,
    c: usize,
    h: usize,
    elevation: f64,
) -> usize {
    let rises = |r: usize| {
        let (x, y) = cam.unproject_normalised(c as f64, r as f64);
        let ray = world_from_cam * Vector3::new(x, y, 1.0);
        ray.z.atan2(ray.x.hypot(ray.y)) > elevation
    };
    // partition_point over 0..h: the first row that does not rise above `elevation`.
    let (mut lo, mut hi) = (0usize, h);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if rises(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

/// The per-frame sky colour model of step 6: a box in (R, G, B, R − G, G − B) spanning the
/// seeds' 1–99 % quantiles widened by a margin. A box, not a mean and covariance: the sky
/// mixes clear patches (near white) and clouds (greyer), a skewed mixture that a
/// Gaussian fitted to mostly clear seeds would cut through.
#[derive(Clone, Debug, PartialEq)]
struct SkyColours {
    lo: [i16; 5],
    hi: [i16; 5],
}

fn colour_features(p: &image::Rgb<u8>) -> [i16; 5] {
    let [r, g, b] = p.0.map(i16::from);
    [r, g, b, r - g, g - b]
}

impl SkyColours {
    fn fit(seeds: &[[i16; 5]], margin: i16) -> Option<SkyColours> {
        if seeds.is_empty() {
            return None;
        }
        let mut lo = [0i16; 5];
        let mut hi = [0i16; 5];
        let mut channel: Vec<i16> = Vec::with_capacity(seeds.len());
        for k in 0..5 {
            channel.clear();
            channel.extend(seeds.iter().map(|f| f[k]));
            let n = channel.len();
            let (a, b) = ((n - 1) / 100, (n - 1) - (n - 1) / 100);
            lo[k] = *channel.select_nth_unstable(a).1 - margin;
            hi[k] = *channel.select_nth_unstable(b).1 + margin;
        }
        Some(SkyColours { lo, hi })
    }

    fn contains(&self, f: &[i16; 5]) -> bool {
        (0..5).all(|k| self.lo[k] <= f[k] && f[k] <= self.hi[k])
    }
}

/// Step 6 of the module doc: marks as obstacle every pixel without depth whose ray rises
/// above the steepest plausible ground and whose colour is not the frame's sky. Returns
/// the number of pixels marked, or `None` when the frame has too few sky seeds.
#[allow(clippy::too_many_arguments)]
fn fill_above_horizon(
    cam: &CameraIntrinsics,
    world_from_cam: &UnitQuaternion<f64>,
    image: &image::RgbImage,
    depth: &[f32],
    top_beam_elevation: f64,
    top_beam_columns: &[bool],
    w: usize,
    h: usize,
    obstacle: &mut [bool],
    cfg: &ObstacleConfig,
) -> Option<usize> {
    let min_elevation = cfg.unknown_ground_slope.atan() + cfg.sky_fill_margin_deg.to_radians();
    let above_ground: Vec<usize> = (0..w)
        .map(|c| rows_above_elevation(cam, world_from_cam, c, h, min_elevation))
        .collect();
    let above_top_beam: Vec<usize> = (0..w)
        .map(|c| rows_above_elevation(cam, world_from_cam, c, h, top_beam_elevation))
        .collect();
    // Certain sky: above the top beam's elevation in columns where no beam above the
    // horizon returned anything (widened by a few pixels): whatever is there lies beyond
    // the LiDAR's range *and* above +10.7°, i.e. would stand more than ~16 m tall 80 m
    // away. Where every column saw structure (a street canyon), the columns where only the
    // top beam returned nothing are the second choice: there a glazed facade top (glass
    // returns nothing) can slip into the seeds and widen the sky box.
    let widen = 3;
    let seeds_avoiding = |avoid: &dyn Fn(usize) -> bool| {
        let mut hit = vec![false; w];
        for c in (0..w).filter(|&c| avoid(c)) {
            for s in &mut hit[c.saturating_sub(widen)..(c + widen + 1).min(w)] {
                *s = true;
            }
        }
        let mut seeds = Vec::new();
        for c in (0..w).filter(|&c| !hit[c]) {
            for r in (0..above_top_beam[c]).filter(|&r| depth[r * w + c].is_nan()) {
                seeds.push(colour_features(image.get_pixel(c as u32, r as u32)));
            }
        }
        seeds
    };
    let mut seeds = seeds_avoiding(&|c| (0..above_ground[c]).any(|r| !depth[r * w + c].is_nan()));
    if seeds.len() < cfg.sky_min_seeds {
        seeds = seeds_avoiding(&|c| top_beam_columns[c]);
    }
    if seeds.len() < cfg.sky_min_seeds {
        return None;
    }
    let sky = SkyColours::fit(&seeds, cfg.sky_colour_margin)?;
    let mut marked = 0;
    for (c, &rows) in above_ground.iter().enumerate() {
        for r in 0..rows {
            let i = r * w + c;
            if obstacle[i] || !depth[i].is_nan() {
                continue;
            }
            if !sky.contains(&colour_features(image.get_pixel(c as u32, r as u32))) {
                obstacle[i] = true;
                marked += 1;
            }
        }
    }
    Some(marked)
}

/// The dense depth, height-above-ground and obstacle images of the camera frame that
/// `lidar` was projected into (module doc). `image` is that frame's camera image
/// (`rec.image(i)`); without it step 6 is skipped.
pub fn frame_geometry(
    rec: &Recording,
    lidar: &FrameLidar,
    ground: &GroundMap,
    image: Option<&image::RgbImage>,
    cfg: &ObstacleConfig,
) -> Result<FrameGeometry, AnnotateError> {
    let calib_path = || rec.path(layout::CALIBRATION);
    let cam = rec
        .calibration
        .pinhole()
        .map_err(|e| AnnotateError::invalid(calib_path(), format!("camera: {e}")))?;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let Some(&t_scan) = rec.lidar_times.get(lidar.scan) else {
        return Err(AnnotateError::invalid(
            rec.path(layout::LIDAR_TIMES),
            format!("no scan {}", lidar.scan),
        ));
    };
    let t_cam = t_scan - lidar.dt;
    let (Some(world_from_cam), Some(world_from_base_scan), Some(world_from_base_cam)) = (
        world_from_camera(rec, t_cam),
        rec.world_from_base(t_scan),
        rec.world_from_base(t_cam),
    ) else {
        return Err(AnnotateError::invalid(
            rec.path(layout::POSES),
            format!("poses do not cover the camera time {t_cam} and scan time {t_scan}"),
        ));
    };

    // 1. Visibility filter in pixel space.
    let pixels: Vec<(usize, usize, f32)> = lidar
        .points
        .iter()
        .map(|p| {
            let c = (p.u.round().max(0.0) as usize).min(w - 1);
            let r = (p.v.round().max(0.0) as usize).min(h - 1);
            (c, r, p.depth as f32)
        })
        .collect();
    let visible = visible_points(&pixels, w, h, cfg.occlusion_window_px, cfg.occlusion_margin);

    // 2. Ground under each point, relative to the camera.
    let origin = world_from_cam.translation.vector;
    let base_z = world_from_base_cam.translation.vector.z;
    let ground_rel = |x: f32, y: f32| -> Option<f32> {
        let (wx, wy) = (f64::from(x) + origin.x, f64::from(y) + origin.y);
        let slope = cfg.unknown_ground_slope;
        let z = ground
            .height_near(wx, wy, cfg.ground_search_m)
            .or_else(|| {
                ground
                    .height_towards(wx, wy, origin.x, origin.y, f64::INFINITY)
                    .map(|(z, d)| z + slope * d)
            })
            .unwrap_or_else(|| base_z + slope * f64::from(x).hypot(f64::from(y)));
        Some((z - origin.z) as f32)
    };
    let camera_from_world_rel = Isometry3::from_parts(
        Translation3::identity(),
        world_from_cam.rotation.inverse().cast::<f32>(),
    );
    let rel = |p: &Point3<f64>| {
        Point3::new(
            (p.x - origin.x) as f32,
            (p.y - origin.y) as f32,
            (p.z - origin.z) as f32,
        )
    };

    // 3. Splat the visible points, densify.
    let mut depth = vec![f32::NAN; w * h];
    let mut height = vec![f32::NAN; w * h];
    clear_samples(&mut depth);
    clear_samples(&mut height);
    let visible_world = lidar
        .points
        .iter()
        .zip(&visible)
        .filter(|(_, &v)| v)
        .map(|(p, _)| rel(&p.world));
    let stats = splat_points(
        &cam,
        &camera_from_world_rel,
        visible_world,
        &HeightFnGround(ground_rel),
        &mut depth,
        &mut height,
    )
    .map_err(|e| AnnotateError::invalid(calib_path(), format!("splatting LiDAR points: {e:?}")))?;
    // Rows, columns, then rows again: near an oblique wall the beams trace steep curves,
    // so single rows hold isolated dots and the first row pass bridges nothing there; the
    // column pass fills along the beams' columns and the last row pass closes the
    // one-pixel columns between them.
    let rows_only = DensifyParams {
        max_gap_y: 0,
        ..cfg.densify
    };
    for img in [&mut height, &mut depth] {
        for params in [&cfg.densify, &rows_only] {
            densify(img, w, h, params)
                .map_err(|e| AnnotateError::invalid(calib_path(), format!("densify: {e:?}")))?;
        }
    }

    // 4. Close holes in structures (glass, dark paint), then extend what the top beam hit.
    bridge_structure_columns(&mut depth, &mut height, w, h, cfg);

    let lidar_from_world = (world_from_base_scan * rec.calibration.base_from_lidar).inverse();
    let elevation = |p: &Point3<f64>| {
        let q = lidar_from_world * p;
        q.z.atan2(q.x.hypot(q.y))
    };
    let (top_el, spacing) = match &rec.calibration.lidar {
        Some(l) if l.beams > 1 => (
            l.max_elevation_deg.to_radians(),
            (l.max_elevation_deg - l.min_elevation_deg).to_radians() / f64::from(l.beams - 1),
        ),
        _ => (
            lidar
                .world
                .iter()
                .map(elevation)
                .fold(f64::NEG_INFINITY, f64::max),
            1f64.to_radians(),
        ),
    };
    // Columns where the top beam returned anything (step 6's sky seeds avoid them).
    let mut top_beam_columns = vec![false; w];
    for (p, px) in lidar.points.iter().zip(&pixels) {
        if elevation(&p.world) >= top_el - 0.5 * spacing {
            top_beam_columns[px.0] = true;
        }
    }
    if cfg.extend_up_m > 0.0 {
        // Per column: the highest top-beam obstacle return (row, depth, height).
        let mut top: Vec<(f32, f32, f32)> = vec![(f32::NAN, f32::NAN, f32::NAN); w];
        for ((p, px), &vis) in lidar.points.iter().zip(&pixels).zip(&visible) {
            if !vis || elevation(&p.world) < top_el - 0.5 * spacing {
                continue;
            }
            let q = rel(&p.world);
            let Some(g) = ground_rel(q.x, q.y) else {
                continue;
            };
            let hh = q.z - g;
            if !(hh > cfg.height_threshold_m) {
                continue;
            }
            let slot = &mut top[px.0];
            if !(slot.0 <= p.v as f32) {
                *slot = (p.v as f32, px.2, hh);
            }
        }
        // Bridge columns between top-beam returns like the row pass does.
        let mut rows: Vec<f32> = top.iter().map(|t| t.0).collect();
        let mut depths: Vec<f32> = top.iter().map(|t| t.1).collect();
        let mut heights: Vec<f32> = top.iter().map(|t| t.2).collect();
        let nearest = DensifyParams {
            max_gap_y: 0,
            mode: FillMode::Nearest,
            ..cfg.densify
        };
        for line in [&mut rows, &mut depths, &mut heights] {
            densify(line, w, 1, &nearest)
                .map_err(|e| AnnotateError::invalid(calib_path(), format!("densify: {e:?}")))?;
        }
        let fy = f64::from(cam.fy) as f32;
        for c in 0..w {
            let (v, d, hh) = (rows[c], depths[c], heights[c]);
            if !(v.is_finite() && d > 0.0) {
                continue;
            }
            // A vertical surface at depth d rises fy / d pixels per metre.
            let rows_up = (cfg.extend_up_m * fy / d).ceil() as i64;
            let start = v.round() as i64;
            for k in 0..=rows_up {
                let r = start - k;
                if r < 0 {
                    break;
                }
                let i = r as usize * w + c;
                if depth[i].is_nan() {
                    depth[i] = d;
                    height[i] = hh + k as f32 * d / fy;
                }
            }
        }
    }

    // 5. The obstacle mask, with the core's threshold test.
    let mut flags = vec![0u8; w * h];
    let mut flag_image = FlagImage::new(w, h, &mut flags)
        .map_err(|e| AnnotateError::invalid(calib_path(), format!("flag image: {e:?}")))?;
    obstacle::mark_obstacles(&height, cfg.height_threshold_m, &mut flag_image)
        .map_err(|e| AnnotateError::invalid(calib_path(), format!("obstacle mask: {e:?}")))?;
    let mut obstacle: Vec<bool> = flags
        .iter()
        .map(|&f| f & SourceFlags::OBSTACLE.0 != 0)
        .collect();

    // 6. Above the horizon, what is not sky is an obstacle.
    let mut sky_filled = None;
    if let (true, Some(img)) = (cfg.sky_fill, image) {
        if (img.width() as usize, img.height() as usize) != (w, h) {
            return Err(AnnotateError::invalid(
                calib_path(),
                format!(
                    "camera image of {}x{} pixels for a {w}x{h} camera",
                    img.width(),
                    img.height()
                ),
            ));
        }
        sky_filled = fill_above_horizon(
            &rec.calibration.camera,
            &world_from_cam.rotation,
            img,
            &depth,
            top_el,
            &top_beam_columns,
            w,
            h,
            &mut obstacle,
            cfg,
        );
    }
    Ok(FrameGeometry {
        width: w,
        height: h,
        depth,
        height_above_ground: height,
        obstacle,
        lidar_points: stats.on_image,
        sky_filled,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn visibility_filter_drops_points_behind_a_near_surface() {
        // A near surface (2 m) at columns 4..8 and far ground (20 m) dots interleaved.
        let mut px = Vec::new();
        for r in (0..20).step_by(2) {
            for c in 0..12 {
                if (4..8).contains(&c) {
                    px.push((c, r, 2.0));
                }
            }
        }
        px.push((5, 1, 20.0)); // between near dots: hidden
        px.push((11, 1, 20.0)); // 3 columns from the near edge: visible
        px.push((9, 10, 2.1)); // beside the surface at a similar depth: visible
        let vis = visible_points(&px, 12, 20, (2, 2), 0.15);
        let n = vis.len();
        assert_eq!(&vis[n - 3..], &[false, true, true]);
        assert!(vis[..n - 3].iter().all(|&v| v));
    }

    fn level_camera() -> (CameraIntrinsics, UnitQuaternion<f64>) {
        let cam = CameraIntrinsics {
            width: 320,
            height: 240,
            fx: 200.0,
            fy: 200.0,
            cx: 159.5,
            cy: 119.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        };
        // Optical frame (x right, y down, z forward) looking along world +x, level.
        let m = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let r = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix(&m));
        (cam, r)
    }

    #[test]
    fn rows_above_an_elevation_follow_the_pinhole_geometry() {
        let (cam, r) = level_camera();
        // A level camera: pixel (u, v) looks along (x, y, 1) with x = (u − cx) / fx,
        // y = (v − cy) / fy, rising atan(−y / √(1 + x²)); row 119.5 is the horizon.
        assert_eq!(rows_above_elevation(&cam, &r, 0, 240, 0.0), 120);
        let x = (37.0 - 159.5) / 200.0f64;
        let rise = 200.0 * 10f64.to_radians().tan() * (1.0 + x * x).sqrt();
        let expect = (119.5 - rise).ceil() as usize;
        assert_eq!(expect, 79);
        assert_eq!(
            rows_above_elevation(&cam, &r, 37, 240, 10f64.to_radians()),
            expect
        );
        // Pitched up by 5°: the horizon moves down by fy·tan 5° ≈ 17.5 rows.
        let up = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -5f64.to_radians()) * r;
        assert_eq!(rows_above_elevation(&cam, &up, 160, 240, 0.0), 120 + 18 - 1);
    }

    #[test]
    fn sky_box_spans_the_seeds_and_rejects_facades() {
        let clear = image::Rgb([250u8, 252, 255]);
        let cloud = image::Rgb([214u8, 216, 220]);
        let mut seeds: Vec<[i16; 5]> = (0..900).map(|_| colour_features(&clear)).collect();
        seeds.extend((0..100).map(|_| colour_features(&cloud)));
        let sky = SkyColours::fit(&seeds, 8).unwrap();
        assert!(sky.contains(&colour_features(&clear)));
        assert!(sky.contains(&colour_features(&cloud)));
        assert!(sky.contains(&colour_features(&image::Rgb([230, 233, 236]))));
        // A cream facade (R > B by far more than the sky's spread) and a grey window.
        assert!(!sky.contains(&colour_features(&image::Rgb([235, 222, 190]))));
        assert!(!sky.contains(&colour_features(&image::Rgb([120, 122, 126]))));
        assert_eq!(SkyColours::fit(&[], 8), None);
    }

    #[test]
    fn fill_marks_structure_above_the_horizon_and_never_the_sky() {
        let (cam, r) = level_camera();
        let (w, h) = (320usize, 240usize);
        // Sky everywhere; a dark building (no depth: beyond range) in columns 100..140
        // from the horizon up to row 90 (below the top beam's +10.67°, row 81); LiDAR
        // depth in columns 200..220, rows 90..119.
        let mut img = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb([240, 244, 250]));
        for c in 100..140 {
            for v in 90..h as u32 {
                img.put_pixel(c, v, image::Rgb([90, 80, 70]));
            }
        }
        let mut depth = vec![f32::NAN; w * h];
        for c in 200..220 {
            for row in 90..120 {
                depth[row * w + c] = 20.0;
            }
        }
        let mut obstacle = vec![false; w * h];
        let cfg = ObstacleConfig::default();
        let top_beam = vec![false; w];
        let marked = fill_above_horizon(
            &cam,
            &r,
            &img,
            &depth,
            10.67f64.to_radians(),
            &top_beam,
            w,
            h,
            &mut obstacle,
            &cfg,
        )
        .unwrap();
        // The plausible ground's horizon: 0.03 rise per metre plus the 0.5° margin.
        let min_elevation = 0.03f64.atan() + 0.5f64.to_radians();
        let horizon = |c: usize| {
            let x = (c as f64 - 159.5) / 200.0;
            (119.5 - 200.0 * min_elevation.tan() * (1.0 + x * x).sqrt()).ceil() as usize
        };
        assert_eq!(marked, (100..140).map(|c| horizon(c) - 90).sum::<usize>());
        for row in 0..h {
            for c in 0..w {
                let expect = (100..140).contains(&c) && (90..horizon(c)).contains(&row);
                assert_eq!(obstacle[row * w + c], expect, "pixel ({c}, {row})");
            }
        }
        // No certain sky (every column's top is building): no model, nothing marked.
        let dark = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb([90, 80, 70]));
        let mut depth_top = vec![f32::NAN; w * h];
        for c in 0..w {
            depth_top[100 * w + c] = 30.0;
        }
        let mut none = vec![false; w * h];
        let all_hit = vec![true; w];
        let got = fill_above_horizon(
            &cam,
            &r,
            &dark,
            &depth_top,
            10.67f64.to_radians(),
            &all_hit,
            w,
            h,
            &mut none,
            &cfg,
        );
        assert_eq!(got, None);
        assert!(none.iter().all(|&o| !o));
    }

    #[test]
    fn config_scales_with_the_focal_length() {
        let c = ObstacleConfig::for_focal_length(417.0, 417.0);
        assert_eq!(c.densify.max_gap_x, 12);
        assert_eq!(c.densify.max_gap_y, 16);
        assert_eq!(c.occlusion_window_px, (4, 8));
        assert_eq!(
            ObstacleConfig::for_focal_length(208.5, 208.5),
            ObstacleConfig::default()
        );
    }
}
