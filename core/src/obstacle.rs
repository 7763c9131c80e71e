//! # Obstacle labels from LiDAR heights and detection boxes
//!
//! Paper §3.1 and supplement C: a pixel is an obstacle when the LiDAR point seen through it
//! lies more than [`DEFAULT_OBSTACLE_HEIGHT_M`] (0.20 m) above the ground, and every pixel
//! inside a detected object's box is an obstacle too.
//!
//! The ground is whatever implements [`GroundModel`]: a plane ([`PlaneGround`]) or a
//! height callback ([`HeightFnGround`], e.g. a terrain grid the host estimated from LiDAR).
//!
//! A 32-beam LiDAR leaves sparse dots in a camera image, while the paper's obstacle labels
//! are dense. The pipeline is therefore:
//! 1. [`splat_points`]: project every point (world frame) and keep, per pixel, the nearest
//!    point's depth and height above ground in two caller-provided `f32` images (NaN = no
//!    sample). The depth image doubles as the occlusion buffer of
//!    [`crate::footprint`].
//! 2. [`densify`]: fill the gaps between samples in place, two separable passes (rows,
//!    then columns), each bridging at most `max_gap` missing pixels, either with the
//!    nearest sample or by linear interpolation (falling back to nearest across a depth
//!    discontinuity larger than `max_jump_rel`). Gaps wider than the bound stay unknown,
//!    so sky and unobserved regions are not invented. `O(width × height)`, no scratch.
//! 3. [`mark_obstacles`]: OR [`SourceFlags::OBSTACLE`] into every pixel whose height is
//!    above the threshold; [`fill_boxes`] does the same for detection boxes.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Isometry3, Point3};

use crate::camera::{CameraError, PinholeCamera, Plane};
use crate::footprint::{FlagImage, FootprintError, SourceFlags};
use crate::raster::{self, RasterError};

/// The paper's obstacle threshold: 20 cm above the ground.
pub const DEFAULT_OBSTACLE_HEIGHT_M: f32 = 0.20;

/// Height of a point above the ground; `None` where the ground is unknown.
pub trait GroundModel {
    fn height_above(&self, p_in_world: &Point3<f32>) -> Option<f32>;
}

/// A planar ground; heights are signed distances along the plane normal (make it point
/// up, as [`Plane::ground`] does).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneGround(pub Plane);

impl GroundModel for PlaneGround {
    fn height_above(&self, p_in_world: &Point3<f32>) -> Option<f32> {
        self.0.signed_distance(p_in_world).ok()
    }
}

/// A ground given as `z = f(x, y)` in the world frame (`None` = unknown there).
#[derive(Clone, Copy, Debug)]
pub struct HeightFnGround<F>(pub F);

impl<F> GroundModel for HeightFnGround<F>
where
    F: Fn(f32, f32) -> Option<f32>,
{
    fn height_above(&self, p_in_world: &Point3<f32>) -> Option<f32> {
        let g = (self.0)(p_in_world.x, p_in_world.y)?;
        let h = p_in_world.z - g;
        if h.is_finite() {
            Some(h)
        } else {
            None
        }
    }
}

/// What [`splat_points`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SplatStats {
    /// Points that landed on the image.
    pub on_image: usize,
    /// Points behind the near plane, off the image or non-finite.
    pub rejected: usize,
    /// Points on the image whose ground height is unknown (depth kept, height NaN).
    pub no_ground: usize,
}

/// Fills a sample image with NaN ("no sample").
pub fn clear_samples(buf: &mut [f32]) {
    buf.fill(f32::NAN);
}

/// Projects `points_in_world` and keeps, per pixel, the nearest point's optical depth in
/// `depth` and its height above `ground` in `height` (both `width × height` of the camera,
/// pre-filled with NaN by [`clear_samples`]; existing samples are kept when nearer).
pub fn splat_points<I, G>(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f32>,
    points_in_world: I,
    ground: &G,
    depth: &mut [f32],
    height: &mut [f32],
) -> Result<SplatStats, FootprintError>
where
    I: IntoIterator<Item = Point3<f32>>,
    G: GroundModel + ?Sized,
{
    let w = camera.width as usize;
    let h = camera.height as usize;
    raster::check_buffer(depth.len(), w, h)?;
    raster::check_buffer(height.len(), w, h)?;
    let mut stats = SplatStats::default();
    for p in points_in_world {
        let ip = match camera.project_world(camera_from_world, &p) {
            Ok(ip) => ip,
            Err(_) => {
                stats.rejected += 1;
                continue;
            }
        };
        let Some((col, row)) = camera.pixel_index(ip.u, ip.v) else {
            stats.rejected += 1;
            continue;
        };
        let idx = row as usize * w + col as usize;
        let (Some(d), Some(hh)) = (depth.get_mut(idx), height.get_mut(idx)) else {
            stats.rejected += 1;
            continue;
        };
        stats.on_image += 1;
        if !(*d <= ip.depth) {
            *d = ip.depth;
            *hh = match ground.height_above(&p) {
                Some(v) => v,
                None => {
                    stats.no_ground += 1;
                    f32::NAN
                }
            };
        }
    }
    Ok(stats)
}

/// How [`densify`] fills a gap.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FillMode {
    /// Copy the nearer of the two neighbouring samples (ties: the left / upper one).
    Nearest,
    /// Interpolate linearly between them (nearest across a jump > `max_jump_rel`).
    Linear,
}

/// Parameters of [`densify`] (serde: so host configuration files can set them).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DensifyParams {
    /// Longest run of missing pixels bridged within a row.
    pub max_gap_x: usize,
    /// Longest run of missing pixels bridged within a column (after the row pass).
    pub max_gap_y: usize,
    pub mode: FillMode,
    /// Linear mode only: when `|a - b| > max_jump_rel · min(|a|, |b|)` use nearest.
    pub max_jump_rel: f32,
}

impl Default for DensifyParams {
    /// Suited to a 32-beam LiDAR in a VGA image: dots ~2–4 px apart along a beam, beams
    /// ~10–15 px apart.
    fn default() -> Self {
        DensifyParams {
            max_gap_x: 6,
            max_gap_y: 16,
            mode: FillMode::Linear,
            max_jump_rel: 0.1,
        }
    }
}

/// Fills one line (a row, or a column through `stride`) in place.
fn densify_line(
    buf: &mut [f32],
    start: usize,
    len: usize,
    stride: usize,
    max_gap: usize,
    params: &DensifyParams,
) {
    let at = |i: usize| start + i * stride;
    let mut last: Option<(usize, f32)> = None;
    for i in 0..len {
        let Some(&v) = buf.get(at(i)) else {
            return;
        };
        if v.is_nan() {
            continue;
        }
        if let Some((j, a)) = last {
            let gap = i - j - 1;
            if gap > 0 && gap <= max_gap {
                let b = v;
                let jump =
                    libm::fabsf(a - b) > params.max_jump_rel * libm::fabsf(a).min(libm::fabsf(b));
                let linear = params.mode == FillMode::Linear && !jump;
                let span = (i - j) as f32;
                for k in (j + 1)..i {
                    let fill = if linear {
                        let t = (k - j) as f32 / span;
                        a + (b - a) * t
                    } else if k - j <= i - k {
                        a
                    } else {
                        b
                    };
                    if let Some(slot) = buf.get_mut(at(k)) {
                        *slot = fill;
                    }
                }
            }
        }
        last = Some((i, v));
    }
}

/// Densifies a sparse sample image (NaN = missing) in place; see the module doc.
pub fn densify(
    buf: &mut [f32],
    width: usize,
    height: usize,
    params: &DensifyParams,
) -> Result<(), RasterError> {
    raster::check_buffer(buf.len(), width, height)?;
    if params.max_gap_x > 0 {
        for row in 0..height {
            densify_line(buf, row * width, width, 1, params.max_gap_x, params);
        }
    }
    if params.max_gap_y > 0 {
        for col in 0..width {
            densify_line(buf, col, height, width, params.max_gap_y, params);
        }
    }
    Ok(())
}

/// ORs [`SourceFlags::OBSTACLE`] into every pixel whose height sample is above
/// `threshold_m`; returns how many.
pub fn mark_obstacles(
    heights: &[f32],
    threshold_m: f32,
    flags: &mut FlagImage<'_>,
) -> Result<usize, FootprintError> {
    if heights.len() < flags.data().len() {
        return Err(FootprintError::Raster(RasterError::BufferTooSmall));
    }
    if threshold_m.is_nan() {
        return Err(FootprintError::InvalidInput);
    }
    let mut n = 0;
    for (f, &h) in flags.data_mut().iter_mut().zip(heights) {
        if h > threshold_m {
            *f |= SourceFlags::OBSTACLE.0;
            n += 1;
        }
    }
    Ok(n)
}

/// A detection box in pixel coordinates: pixel centres `x0 ≤ x < x1`, `y0 ≤ y < y1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

/// ORs [`SourceFlags::OBSTACLE`] into all pixels of every box; returns pixels covered.
/// Boxes with NaN corners are skipped.
pub fn fill_boxes(boxes: &[PixelBox], flags: &mut FlagImage<'_>) -> usize {
    boxes
        .iter()
        .filter_map(|b| {
            flags
                .fill_box(b.x0, b.y0, b.x1, b.y1, SourceFlags::OBSTACLE)
                .ok()
        })
        .sum()
}

/// Convenience for the common case: splat, densify the heights and mark obstacles.
/// `depth` and `height` are scratch images of the camera's size (their densified content
/// is left for the caller, e.g. as the occlusion depth buffer).
#[allow(clippy::too_many_arguments)]
pub fn obstacles_from_points<I, G>(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f32>,
    points_in_world: I,
    ground: &G,
    threshold_m: f32,
    params: &DensifyParams,
    depth: &mut [f32],
    height: &mut [f32],
    flags: &mut FlagImage<'_>,
) -> Result<usize, FootprintError>
where
    I: IntoIterator<Item = Point3<f32>>,
    G: GroundModel + ?Sized,
{
    let (w, h) = (camera.width as usize, camera.height as usize);
    if flags.width() != w || flags.height() != h {
        return Err(FootprintError::Camera(CameraError::InvalidIntrinsics));
    }
    raster::check_buffer(depth.len(), w, h)?;
    raster::check_buffer(height.len(), w, h)?;
    clear_samples(depth);
    clear_samples(height);
    splat_points(
        camera,
        camera_from_world,
        points_in_world,
        ground,
        depth,
        height,
    )?;
    densify(height, w, h, params)?;
    densify(depth, w, h, params)?;
    mark_obstacles(height, threshold_m, flags)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn ground_models() {
        let plane = PlaneGround(Plane::ground(0.5));
        assert!((plane.height_above(&Point3::new(3.0, 1.0, 0.8)).unwrap() - 0.3).abs() < 1e-6);
        let tilted = PlaneGround(Plane {
            normal: nalgebra::Vector3::new(0.0, 0.0, 2.0),
            offset: 2.0,
        });
        assert!((tilted.height_above(&Point3::new(0.0, 0.0, 3.0)).unwrap() - 2.0).abs() < 1e-6);
        let f = HeightFnGround(|x: f32, _y: f32| if x >= 0.0 { Some(0.1 * x) } else { None });
        assert!((f.height_above(&Point3::new(2.0, 0.0, 1.0)).unwrap() - 0.8).abs() < 1e-6);
        assert_eq!(f.height_above(&Point3::new(-1.0, 0.0, 1.0)), None);
    }

    #[test]
    fn densify_rows_and_columns() {
        let n = f32::NAN;
        #[rustfmt::skip]
        let mut buf = [
            1.0, n, n, 4.0, n, n, n, n, n, 9.0,
            n, n, n, n, n, n, n, n, n, n,
            3.0, n, n, 6.0, n, n, n, n, n, n,
        ];
        let p = DensifyParams {
            max_gap_x: 3,
            max_gap_y: 1,
            mode: FillMode::Linear,
            max_jump_rel: 10.0,
        };
        densify(&mut buf, 10, 3, &p).unwrap();
        assert_eq!(&buf[0..4], &[1.0, 2.0, 3.0, 4.0]);
        // Gap of 5 > 3 stays unknown.
        assert!(buf[5].is_nan());
        assert_eq!(&buf[20..24], &[3.0, 4.0, 5.0, 6.0]);
        // Column pass: middle row interpolated between rows 0 and 2.
        assert_eq!(&buf[10..14], &[2.0, 3.0, 4.0, 5.0]);
        assert!(buf[19].is_nan());
        // Nearest mode, and linear falling back to nearest across a jump.
        let mut line = [1.0, n, n, n, 10.0];
        densify(
            &mut line,
            5,
            1,
            &DensifyParams {
                mode: FillMode::Nearest,
                ..p
            },
        )
        .unwrap();
        assert_eq!(line, [1.0, 1.0, 1.0, 10.0, 10.0]);
        let mut line = [1.0, n, n, n, 10.0];
        densify(
            &mut line,
            5,
            1,
            &DensifyParams {
                max_gap_x: 3,
                max_jump_rel: 0.5,
                ..p
            },
        )
        .unwrap();
        assert_eq!(line, [1.0, 1.0, 1.0, 10.0, 10.0]);
        assert!(densify(&mut line, 6, 1, &p).is_err());
    }

    #[test]
    fn obstacle_pipeline() {
        let cam = PinholeCamera::new(100.0, 100.0, 31.5, 23.5, 64, 48).unwrap();
        let world_from_camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_euler_angles(
                -core::f32::consts::FRAC_PI_2,
                0.0,
                -core::f32::consts::FRAC_PI_2,
            ),
        );
        let camera_from_world = world_from_camera.inverse();
        // A wall at x = 5 (points 0..2 m high) and ground points in front of it.
        let mut pts = [Point3::origin(); 400];
        for (i, p) in pts.iter_mut().enumerate() {
            let a = (i % 20) as f32 / 20.0;
            let b = (i / 20) as f32 / 20.0;
            *p = if i < 200 {
                Point3::new(5.0, -1.0 + 2.0 * a, 2.0 * b * 2.0)
            } else {
                Point3::new(1.5 + 3.0 * b, -1.0 + 2.0 * a, 0.0)
            };
        }
        let mut depth = [0.0f32; 64 * 48];
        let mut height = [0.0f32; 64 * 48];
        let mut fbuf = [0u8; 64 * 48];
        let mut flags = FlagImage::new(64, 48, &mut fbuf).unwrap();
        let n = obstacles_from_points(
            &cam,
            &camera_from_world,
            pts.iter().copied(),
            &PlaneGround(Plane::ground(0.0)),
            DEFAULT_OBSTACLE_HEIGHT_M,
            &DensifyParams::default(),
            &mut depth,
            &mut height,
            &mut flags,
        )
        .unwrap();
        assert!(n > 0);
        // Centre of the image at v = 23.5 looks horizontally at the wall 1 m up: obstacle.
        assert_eq!(flags.get(32, 22), Some(SourceFlags::OBSTACLE));
        assert!((depth[22 * 64 + 32] - 5.0).abs() < 1e-3);
        // Lower rows see the ground: no obstacle.
        assert_eq!(flags.get(32, 46), Some(SourceFlags::NONE));
        // Boxes.
        let covered = fill_boxes(
            &[
                PixelBox {
                    x0: 0.0,
                    y0: 0.0,
                    x1: 2.0,
                    y1: 2.0,
                },
                PixelBox {
                    x0: f32::NAN,
                    y0: 0.0,
                    x1: 2.0,
                    y1: 2.0,
                },
            ],
            &mut flags,
        );
        assert_eq!(covered, 4);
        assert_eq!(flags.get(1, 1), Some(SourceFlags::OBSTACLE));
    }
}
