//! # Per-frame cell observations: pixels back-projected onto the estimated ground
//!
//! The paper's mapping step (§3.3) projects every pixel's class distribution onto the
//! ground and fuses one observation per map cell per frame. This module is the one place
//! that does the projection (DESIGN.md §5a, "one code path per fact"): `map` fuses its
//! output into the global map, `coproc` streams the same observations to the coprocessor.
//!
//! Per pixel ([`observe_frame`]):
//! 1. Its viewing ray (undistorted once per calibration, [`PixelRays`]) is rotated into
//!    the world at the camera pose (SLAM poses).
//! 2. The ray is intersected with the **estimated ground surface** — the annotation
//!    stage's LiDAR ground map, not a flat world: intersect with the horizontal plane at
//!    the ground height below the camera, look the ground up at that point, re-intersect
//!    with the plane at that height, and repeat ([`ObserveConfig::ground_iterations`]
//!    times, or until the height changes by < 1 mm). On a 3 % grade the fixed point
//!    converges geometrically (factor = grade × range / camera height per step); on a
//!    curb it settles on one side of the step, which is what a 0.2 m cell can resolve.
//! 3. Skipped: rays that do not descend (above the horizon), hits farther than
//!    [`ObserveConfig::max_range_m`] (a 0.2 m cell at 20 m spans ~2 pixels: beyond that
//!    pose noise dominates), hits over ground the LiDAR never mapped (within
//!    [`ObserveConfig::ground_search_m`]), and pixels of the optional `skip` mask — the
//!    annotation stage's obstacle mask (LiDAR points > 0.2 m above the ground): such a
//!    pixel shows a car or a wall, and its ray would hit the ground *behind* it.
//!    Pixels whose own class distribution has Obstacle as its argmax are skipped too
//!    ([`ObserveConfig::keep_obstacle_pixels`] = false, the default): the map is a map
//!    of the *ground surface*, as in the paper, which keeps obstacles out of the map (the
//!    reprojection puts the annotation stage's obstacles back on top). An obstacle pixel
//!    the LiDAR mask missed — the lowest 0.2 m of a car, a pedestrian below the lowest
//!    beam — would otherwise paint "obstacle" onto the ground behind it.
//! 4. The pixels that land in one cell are averaged (class probabilities and the hit
//!    height), giving at most one [`CellSample`] per cell per frame, in (y, x) order.
//!
//! Cells are global integer coordinates of the world frame (`floor(x / cell_size)`,
//! [`cell_from_metres`]), so maps of different recordings line up without a shared origin.

// `!(a < b)` is written on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Isometry3, Vector3};
use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES};
use trackletmapper_core::grid::{cell_from_metres, CellCoord};
use trackletmapper_core::quant;

use crate::annotate::ground::GroundMap;
use crate::recording::CameraIntrinsics;

/// Parameters of [`observe_frame`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObserveConfig {
    /// Hits farther from the camera than this (horizontal distance, metres) are skipped.
    pub max_range_m: f64,
    /// Search radius for a known ground cell around a hit (metres).
    pub ground_search_m: f64,
    /// Most plane re-intersections of the ground fixed point.
    pub ground_iterations: usize,
    /// Fewest pixels a cell needs in one frame to be observed.
    pub min_pixels: u32,
    /// Also fuse pixels whose argmax class is Obstacle (module doc, step 3).
    pub keep_obstacle_pixels: bool,
}

impl Default for ObserveConfig {
    fn default() -> Self {
        ObserveConfig {
            max_range_m: 20.0,
            ground_search_m: 1.0,
            ground_iterations: 6,
            min_pixels: 1,
            keep_obstacle_pixels: false,
        }
    }
}

/// The undistorted viewing ray `(x, y, 1)` of every pixel centre, camera optical frame.
#[derive(Clone, Debug)]
pub struct PixelRays {
    pub width: usize,
    pub height: usize,
    rays: Vec<Vector3<f64>>,
}

impl PixelRays {
    pub fn new(camera: &CameraIntrinsics) -> PixelRays {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let rays = camera
            .unproject_all_pixels()
            .map(|(x, y)| Vector3::new(x, y, 1.0))
            .collect();
        PixelRays {
            width: w,
            height: h,
            rays,
        }
    }

    /// The rays, row-major.
    pub fn rays(&self) -> &[Vector3<f64>] {
        &self.rays
    }
}

/// One cell's averaged observation in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellSample {
    pub cell: CellCoord,
    /// Mean class probabilities of the pixels (train-id order, sum 1).
    pub probabilities: [f32; NUM_CLASSES],
    /// Mean ground height of the hits (world z, metres).
    pub height_m: f64,
    pub pixels: u32,
}

impl CellSample {
    /// The wire codes of the probabilities (what the grids fuse).
    pub fn codes(&self) -> [u8; NUM_CLASSES] {
        quant::quantize_distribution::<NUM_CLASSES>(&self.probabilities)
    }

    /// The height in the grids' unit (millimetres, saturating at ±32.7 m).
    pub fn height_mm(&self) -> i16 {
        (self.height_m * 1000.0)
            .round()
            .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    }
}

/// What one frame gave.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameObservations {
    /// One sample per observed cell, sorted by (y, x).
    pub cells: Vec<CellSample>,
    pub pixel_counts: PixelCounts,
}

/// Where each pixel of a frame went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PixelCounts {
    pub fused: u64,
    pub above_horizon: u64,
    pub beyond_range: u64,
    pub unmapped_ground: u64,
    pub masked: u64,
    /// Pixels whose argmax class is Obstacle (not ground).
    pub obstacle_class: u64,
    /// Pixels without any class information (unlabelled pixels of a label source).
    pub unlabelled: u64,
}

impl PixelCounts {
    pub fn add(&mut self, o: &PixelCounts) {
        self.fused += o.fused;
        self.above_horizon += o.above_horizon;
        self.beyond_range += o.beyond_range;
        self.unmapped_ground += o.unmapped_ground;
        self.masked += o.masked;
        self.obstacle_class += o.obstacle_class;
        self.unlabelled += o.unlabelled;
    }
}

/// Per-pixel class probabilities of a frame: `NUM_CLASSES` bytes per pixel, `p · 255`
/// (the segmenter's [`crate::segment::infer::Probabilities`] layout).
pub struct PixelProbabilities<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

const OBSTACLE: usize = SurfaceClass::Obstacle.train_id() as usize;

/// Accumulator of one cell (dense window around the camera).
#[derive(Clone, Copy, Default)]
struct Acc {
    sum: [u32; NUM_CLASSES],
    z: f64,
    n: u32,
}

/// Why a pixel did not reach the ground.
enum Miss {
    AboveHorizon,
    BeyondRange,
    Unmapped,
}

/// Where the ray `origin + t · dir` meets the ground surface (module doc, step 2).
fn hit_ground(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    z_start: f64,
    ground: &GroundMap,
    cfg: &ObserveConfig,
) -> Result<(f64, f64, f64), Miss> {
    if !(dir.z < -1e-9) {
        return Err(Miss::AboveHorizon);
    }
    let horizontal = dir.x.hypot(dir.y);
    let mut z = z_start;
    for _ in 0..cfg.ground_iterations.max(1) {
        let t = (z - origin.z) / dir.z;
        if !(t > 0.0) {
            return Err(Miss::AboveHorizon);
        }
        if t * horizontal > cfg.max_range_m {
            return Err(Miss::BeyondRange);
        }
        let (x, y) = (origin.x + t * dir.x, origin.y + t * dir.y);
        let zg = ground
            .height_near(x, y, cfg.ground_search_m)
            .ok_or(Miss::Unmapped)?;
        if (zg - z).abs() < 1e-3 {
            return Ok((x, y, zg));
        }
        z = zg;
    }
    let t = (z - origin.z) / dir.z;
    if !(t > 0.0) {
        return Err(Miss::AboveHorizon);
    }
    if t * horizontal > cfg.max_range_m {
        return Err(Miss::BeyondRange);
    }
    Ok((origin.x + t * dir.x, origin.y + t * dir.y, z))
}

/// Where the ray `origin + t · dir` (world frame) meets the estimated ground surface
/// (module doc, step 2): `(x, y, z)`, or `None` above the horizon, beyond
/// [`ObserveConfig::max_range_m`] or over unmapped ground. The annotation stage's area
/// rule (`annotate::traffic`) back-projects its pixels through this same function.
pub fn ground_hit(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    z_start: f64,
    ground: &GroundMap,
    cfg: &ObserveConfig,
) -> Option<(f64, f64, f64)> {
    hit_ground(origin, dir, z_start, ground, cfg).ok()
}

/// Back-projects one frame's pixels onto the ground and averages them per cell (module
/// doc). `skip[i]` marks pixels that are not ground (obstacle mask); `z_below_camera`
/// is the ground height under the camera that starts the fixed point (the ground map
/// there, or the robot's base height).
#[allow(clippy::too_many_arguments)]
pub fn observe_frame(
    rays: &PixelRays,
    world_from_camera: &Isometry3<f64>,
    z_below_camera: f64,
    ground: &GroundMap,
    probabilities: &PixelProbabilities<'_>,
    skip: Option<&[bool]>,
    cell_size: f64,
    cfg: &ObserveConfig,
) -> FrameObservations {
    let mut counts = PixelCounts::default();
    let (w, h) = (rays.width, rays.height);
    if probabilities.width != w
        || probabilities.height != h
        || probabilities.data.len() != w * h * NUM_CLASSES
        || !(cell_size > 0.0)
    {
        return FrameObservations::default();
    }
    let origin = world_from_camera.translation.vector;
    let rotation = world_from_camera.rotation;
    // Dense accumulation window centred on the camera cell: every hit is within range.
    let half = (cfg.max_range_m / cell_size).ceil().max(0.0) as i64 + 1;
    let side = (2 * half + 1) as usize;
    let (Ok(cx), Ok(cy)) = (
        cell_from_metres(origin.x, 0.0, cell_size),
        cell_from_metres(origin.y, 0.0, cell_size),
    ) else {
        return FrameObservations::default();
    };
    let (x0, y0) = (i64::from(cx) - half, i64::from(cy) - half);
    let mut window = vec![Acc::default(); side * side];
    for (i, ray) in rays.rays.iter().enumerate() {
        if skip.and_then(|m| m.get(i)).copied().unwrap_or(false) {
            counts.masked += 1;
            continue;
        }
        let p = &probabilities.data[i * NUM_CLASSES..(i + 1) * NUM_CLASSES];
        if p.iter().all(|&q| q == 0) {
            counts.unlabelled += 1;
            continue;
        }
        if !cfg.keep_obstacle_pixels && p.iter().skip(1).all(|&q| q < p[OBSTACLE]) {
            counts.obstacle_class += 1;
            continue;
        }
        let dir = rotation * ray;
        match hit_ground(&origin, &dir, z_below_camera, ground, cfg) {
            Err(Miss::AboveHorizon) => counts.above_horizon += 1,
            Err(Miss::BeyondRange) => counts.beyond_range += 1,
            Err(Miss::Unmapped) => counts.unmapped_ground += 1,
            Ok((x, y, z)) => {
                let col = (x / cell_size).floor() as i64 - x0;
                let row = (y / cell_size).floor() as i64 - y0;
                if col < 0 || row < 0 || col >= side as i64 || row >= side as i64 {
                    counts.beyond_range += 1;
                    continue;
                }
                let Some(acc) = window.get_mut(row as usize * side + col as usize) else {
                    continue;
                };
                for (s, &v) in acc.sum.iter_mut().zip(p) {
                    *s += u32::from(v);
                }
                acc.z += z;
                acc.n += 1;
                counts.fused += 1;
            }
        }
    }
    let mut cells = Vec::new();
    for (k, acc) in window.iter().enumerate() {
        if acc.n == 0 || acc.n < cfg.min_pixels {
            continue;
        }
        let total: u32 = acc.sum.iter().sum();
        let mut probabilities = [1.0 / NUM_CLASSES as f32; NUM_CLASSES];
        if total > 0 {
            for (p, &s) in probabilities.iter_mut().zip(&acc.sum) {
                *p = s as f32 / total as f32;
            }
        }
        let (row, col) = ((k / side) as i64, (k % side) as i64);
        cells.push(CellSample {
            cell: CellCoord::new((x0 + col) as i32, (y0 + row) as i32),
            probabilities,
            height_m: acc.z / f64::from(acc.n),
            pixels: acc.n,
        });
    }
    FrameObservations {
        cells,
        pixel_counts: counts,
    }
}

/// One-hot probabilities of a label image, for fusing label images such as the ground
/// truth (the oracle check) through the same code path. Unknown (255) pixels get all-zero
/// probabilities: no information, skipped by [`observe_frame`].
pub fn one_hot(labels: &[u8]) -> Vec<u8> {
    labels_over(vec![0u8; labels.len() * NUM_CLASSES], labels)
}

/// `probabilities` with every labelled pixel of `labels` replaced by its one-hot label
/// (unlabelled, 255, pixels keep theirs).
pub fn labels_over(mut probabilities: Vec<u8>, labels: &[u8]) -> Vec<u8> {
    for (px, &l) in probabilities.chunks_exact_mut(NUM_CLASSES).zip(labels) {
        if usize::from(l) < NUM_CLASSES {
            px.fill(0);
            px[usize::from(l)] = 255;
        }
    }
    probabilities
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn flat_ground(z: f64) -> GroundMap {
        let (w, h) = (200, 200);
        GroundMap {
            origin_x: -40.0,
            origin_y: -40.0,
            cell_size: 0.4,
            width: w,
            height: h,
            heights: vec![z; w * h],
            counts: vec![1; w * h],
        }
    }

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 64,
            height: 48,
            fx: 40.0,
            fy: 40.0,
            cx: 31.5,
            cy: 23.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        }
    }

    /// Camera 1.5 m above the origin looking along world +x (optical z = world x).
    fn pose() -> Isometry3<f64> {
        let r = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let rot = UnitQuaternion::from_matrix(&r);
        Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.5), rot)
    }

    #[test]
    fn pixels_land_where_an_independent_plane_intersection_puts_them() {
        let cam = camera();
        let rays = PixelRays::new(&cam);
        let ground = flat_ground(0.1);
        let probs = one_hot(&vec![2u8; 64 * 48]);
        let p = PixelProbabilities {
            width: 64,
            height: 48,
            data: &probs,
        };
        let obs = observe_frame(
            &rays,
            &pose(),
            0.0,
            &ground,
            &p,
            None,
            0.2,
            &ObserveConfig::default(),
        );
        // Bottom row centre pixel: ray (0, (47 − 23.5)/40, 1) in the optical frame.
        let t: f64 = 1.4 / ((47.0 - 23.5) / 40.0);
        let cell = CellCoord::new((t / 0.2).floor() as i32, 0);
        let hit = obs
            .cells
            .iter()
            .find(|c| c.cell == cell)
            .expect("cell observed");
        assert!((hit.height_m - 0.1).abs() < 1e-9);
        assert_eq!(hit.probabilities, [0.0, 0.0, 1.0, 0.0]);
        // The upper half looks at or above the horizon.
        assert_eq!(obs.pixel_counts.above_horizon, 64 * 24);
        assert_eq!(
            obs.pixel_counts.fused + obs.pixel_counts.beyond_range,
            64 * 24
        );
        let n: u64 = obs.cells.iter().map(|c| u64::from(c.pixels)).sum();
        assert_eq!(n, obs.pixel_counts.fused);
        // Sorted by (y, x), one sample per cell.
        assert!(obs
            .cells
            .windows(2)
            .all(|w| (w[0].cell.y, w[0].cell.x) < (w[1].cell.y, w[1].cell.x)));
    }

    #[test]
    fn a_slope_moves_the_hit_and_masked_or_unmapped_pixels_are_skipped() {
        let cam = camera();
        let rays = PixelRays::new(&cam);
        let mut ground = flat_ground(0.0);
        // 5 % grade rising along +x.
        for row in 0..ground.height {
            for col in 0..ground.width {
                let (x, _) = ground.cell_centre(col, row);
                ground.heights[row * ground.width + col] = 0.05 * x;
            }
        }
        let probs = one_hot(&vec![1u8; 64 * 48]);
        let p = PixelProbabilities {
            width: 64,
            height: 48,
            data: &probs,
        };
        let cfg = ObserveConfig::default();
        let obs = observe_frame(&rays, &pose(), 0.0, &ground, &p, None, 0.2, &cfg);
        // Bottom centre ray: z = 1.5 − s·x with s = 23.5/40 meets z = 0.05 x at x = 1.5/(s+0.05).
        let s = 23.5 / 40.0;
        let x: f64 = 1.5 / (s + 0.05);
        let hit = obs
            .cells
            .iter()
            .find(|c| c.cell == CellCoord::new((x / 0.2).floor() as i32, 0))
            .expect("cell observed");
        assert!((hit.height_m - 0.05 * x).abs() < 0.02, "{}", hit.height_m);

        let mask = vec![true; 64 * 48];
        let none = observe_frame(&rays, &pose(), 0.0, &ground, &p, Some(&mask), 0.2, &cfg);
        assert!(none.cells.is_empty());
        assert_eq!(none.pixel_counts.masked, 64 * 48);

        let mut holes = flat_ground(0.0);
        holes.heights.fill(f64::NAN);
        let none = observe_frame(&rays, &pose(), 0.0, &holes, &p, None, 0.2, &cfg);
        assert!(none.cells.is_empty());
        assert!(none.pixel_counts.unmapped_ground > 0);
    }

    #[test]
    fn mixed_pixels_average_and_quantise() {
        let s = CellSample {
            cell: CellCoord::new(0, 0),
            probabilities: [0.25, 0.25, 0.5, 0.0],
            height_m: -1.2344,
            pixels: 4,
        };
        assert_eq!(s.height_mm(), -1234);
        let codes = s.codes();
        assert!(codes[2] > codes[0] && codes[0] > codes[3]);
    }
}
