//! # Trajectory footprints → per-pixel source flags → train ids
//!
//! The annotation of dataset D0 (paper §3.1, supplement B): every trajectory — the robot's
//! own (ego) and each tracked pedestrian or vehicle — is a sequence of ground poses.
//! Adjacent poses `(p_i, p_{i+1})`, dilated laterally by a half-width `b/2`, span a ground
//! quad ([`ground_quad`]). Each quad is clipped in 3-D to a guard frustum around the image
//! (near plane included) *before* projection, projected with the full distortion model,
//! and scan-converted ([`crate::raster`], pixel centre inside, top-left
//! rule) into a caller-provided `width × height` image of [`SourceFlags`] bits. Several
//! sources OR into the same pixel; [`resolve_train_id`] turns the bits into a train id with
//! the priority obstacle > crossing (pedestrian ∩ vehicle, ego counting as pedestrian) >
//! road > pedestrian > unknown (255).
//!
//! ## Curved edges (beyond the paper)
//! With lens distortion a straight ground edge projects to a curve; projecting only the
//! corners (what `cv2.projectPoints` + `cv2.fillPoly` do) cuts chords across it, several
//! pixels off for a wide-angle lens. Edges are therefore subdivided in 3-D, recursively
//! at the midpoint, while the projected midpoint lies more than
//! [`DEFAULT_CURVE_TOLERANCE_PX`] beside its chord (at most 2^[`MAX_SUBDIVISION_DEPTH`]
//! pieces per edge, bounded by [`PROJECTED_CAPACITY`]). [`Annotator::with_curve_tolerance`]
//! `(f32::INFINITY)` restores the paper's straight chords.
//!
//! ## Occlusion (beyond the paper)
//! The paper paints trajectories through walls. With an optional LiDAR depth image
//! ([`DepthImage`], optical z, NaN or ≤ 0 = unknown) a pixel of a quad is labelled only if
//! the quad's depth there is not behind the measured surface by more than the
//! [`Occlusion`] tolerance. The quad's depth is interpolated perspective-correctly: its
//! inverse depth is an affine function of the pixel position (exact for a planar quad and
//! a pinhole camera), fitted by least squares to the projected vertices, so it needs no
//! per-pixel undistortion.
//!
//! ## Host usage (one frame)
//! ```ignore
//! let annotator = Annotator::new(&camera, &camera_from_world)?;
//! let mut flags = FlagImage::new(w, h, &mut flag_buf)?;
//! flags.clear();
//! annotator.paint_track(&ego_poses, robot_half_width, SourceFlags::EGO, &mut flags, None)?;
//! annotator.paint_track(&ped_poses, 0.25, SourceFlags::PEDESTRIAN, &mut flags, Some((&depth, &Occlusion::default())))?;
//! // obstacles: crate::obstacle::{mark_obstacles, fill_boxes}
//! resolve_train_ids(flags.data(), &mut label_buf)?;
//! ```
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use core::ops::{BitAnd, BitOr, BitOrAssign};

use heapless::Vec as HVec;
use nalgebra::{Isometry3, Point2, Point3, Vector3};

use crate::camera::{clip_polygon_planes, transform_point, CameraError, ClipPlane, PinholeCamera};
use crate::classes::{SurfaceClass, UNKNOWN_ID};
use crate::raster::{self, RasterError};

/// Vertex capacity of a quad clipped by the 5 frustum planes (a convex quad ends with at
/// most 9 vertices; a bow-tie a few more).
pub const QUAD_CLIP_CAPACITY: usize = 24;

/// Vertex capacity of a projected polygon, curved edges included
/// ([`crate::raster::MAX_POLYGON_VERTICES`]).
pub const PROJECTED_CAPACITY: usize = raster::MAX_POLYGON_VERTICES;

/// Default [`Annotator::with_curve_tolerance`]: with lens distortion a straight ground
/// edge projects to a curve; edges are subdivided until the projected midpoint of every
/// piece lies within this many pixels of its chord.
pub const DEFAULT_CURVE_TOLERANCE_PX: f32 = 0.25;

/// At most `2^MAX_SUBDIVISION_DEPTH` pieces per edge.
pub const MAX_SUBDIVISION_DEPTH: u32 = 4;

/// Which kinds of evidence cover a pixel (bit flags in a `u8`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct SourceFlags(pub u8);

impl SourceFlags {
    pub const NONE: SourceFlags = SourceFlags(0);
    /// The robot's own trajectory (counts as pedestrian).
    pub const EGO: SourceFlags = SourceFlags(1);
    pub const PEDESTRIAN: SourceFlags = SourceFlags(2);
    pub const VEHICLE: SourceFlags = SourceFlags(4);
    pub const OBSTACLE: SourceFlags = SourceFlags(8);
    /// All defined bits.
    pub const ALL: SourceFlags = SourceFlags(15);

    pub const fn bits(self) -> u8 {
        self.0
    }
    pub const fn contains(self, other: SourceFlags) -> bool {
        self.0 & other.0 == other.0
    }
    pub const fn intersects(self, other: SourceFlags) -> bool {
        self.0 & other.0 != 0
    }
    pub const fn union(self, other: SourceFlags) -> SourceFlags {
        SourceFlags(self.0 | other.0)
    }
}

impl BitOr for SourceFlags {
    type Output = SourceFlags;
    fn bitor(self, rhs: SourceFlags) -> SourceFlags {
        SourceFlags(self.0 | rhs.0)
    }
}

impl BitOrAssign for SourceFlags {
    fn bitor_assign(&mut self, rhs: SourceFlags) {
        self.0 |= rhs.0;
    }
}

impl BitAnd for SourceFlags {
    type Output = SourceFlags;
    fn bitand(self, rhs: SourceFlags) -> SourceFlags {
        SourceFlags(self.0 & rhs.0)
    }
}

/// Train id of a flag combination: obstacle > crossing > road > pedestrian > unknown.
pub const fn resolve_train_id(flags: u8) -> u8 {
    let f = SourceFlags(flags);
    let walk = f.intersects(SourceFlags(SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0));
    let drive = f.intersects(SourceFlags::VEHICLE);
    if f.intersects(SourceFlags::OBSTACLE) {
        SurfaceClass::Obstacle.train_id()
    } else if walk && drive {
        SurfaceClass::Crossing.train_id()
    } else if drive {
        SurfaceClass::Road.train_id()
    } else if walk {
        SurfaceClass::Pedestrian.train_id()
    } else {
        UNKNOWN_ID
    }
}

const fn build_lut() -> [u8; 256] {
    let mut lut = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        lut[i] = resolve_train_id(i as u8);
        i += 1;
    }
    lut
}

/// [`resolve_train_id`] for every byte value.
pub static RESOLVE_LUT: [u8; 256] = build_lut();

/// Branch-free [`resolve_train_id`] (the compiler vectorises it over a slice; a table
/// lookup per byte does not vectorise and was 4× slower).
#[inline(always)]
fn resolve_branchless(f: u8) -> u8 {
    let walk = ((f & (SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0)) != 0) as u8;
    let drive = (f >> 2) & 1;
    let obstacle = (f >> 3) & 1;
    // (walk, drive) -> 2·walk + drive: (1,0) pedestrian 2, (0,1) road 1, (1,1) crossing 3.
    let base = 2 * walk + drive;
    // base 0 -> 255 (unknown); obstacle -> 0.
    let id = base | ((base == 0) as u8).wrapping_neg();
    id & obstacle.wrapping_sub(1)
}

/// Resolves a flag image into train ids (`out.len() == flags.len()`).
pub fn resolve_train_ids(flags: &[u8], out: &mut [u8]) -> Result<(), FootprintError> {
    if flags.len() != out.len() {
        return Err(FootprintError::Raster(RasterError::BufferTooSmall));
    }
    for (o, f) in out.iter_mut().zip(flags) {
        *o = resolve_branchless(*f);
    }
    Ok(())
}

/// Resolves a flag image into train ids in place.
pub fn resolve_in_place(buf: &mut [u8]) {
    for b in buf {
        *b = resolve_branchless(*b);
    }
}

/// Why annotation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FootprintError {
    Camera(CameraError),
    Raster(RasterError),
    /// A pose or half-width is NaN or infinite, or the half-width is negative.
    InvalidInput,
    /// The depth image's size differs from the flag image's.
    DepthSizeMismatch,
}

impl From<CameraError> for FootprintError {
    fn from(e: CameraError) -> Self {
        FootprintError::Camera(e)
    }
}

impl From<RasterError> for FootprintError {
    fn from(e: RasterError) -> Self {
        FootprintError::Raster(e)
    }
}

impl core::fmt::Display for FootprintError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FootprintError::Camera(e) => write!(f, "camera: {e}"),
            FootprintError::Raster(e) => write!(f, "raster: {e}"),
            FootprintError::InvalidInput => f.write_str("non-finite pose or invalid half-width"),
            FootprintError::DepthSizeMismatch => {
                f.write_str("depth image size differs from label image")
            }
        }
    }
}

impl core::error::Error for FootprintError {}

/// A pose on the ground: position in the (local) world frame and heading (yaw about world
/// z, 0 = facing +x). The footprint extends `half_width` to its left (+y of the pose)
/// and right.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundPose {
    pub position: Point3<f32>,
    pub yaw: f32,
}

impl GroundPose {
    pub fn new(x: f32, y: f32, z: f32, yaw: f32) -> GroundPose {
        GroundPose {
            position: Point3::new(x, y, z),
            yaw,
        }
    }

    /// Position and heading (the x axis projected on the ground) of `world_from_object`.
    /// The caller is responsible for putting the position on the ground (e.g. the base
    /// frame of a robot, the foot point of a tracked person).
    pub fn from_isometry(world_from_object: &Isometry3<f32>) -> GroundPose {
        let fwd = world_from_object.rotation * Vector3::new(1.0, 0.0, 0.0);
        GroundPose {
            position: Point3::from(world_from_object.translation.vector),
            yaw: libm::atan2f(fwd.y, fwd.x),
        }
    }

    /// Unit vector to the left of the heading, in the ground plane.
    pub fn left(&self) -> Vector3<f32> {
        Vector3::new(-libm::sinf(self.yaw), libm::cosf(self.yaw), 0.0)
    }

    fn is_finite(&self) -> bool {
        self.position.coords.iter().all(|c| c.is_finite()) && self.yaw.is_finite()
    }
}

/// Ground poses for a track known only by positions (e.g. the foot points of a tracked
/// person): the heading at each point is the direction from its previous to its next
/// neighbour (one-sided at the ends); where they coincide the last heading is kept (0 at
/// the start). Writes `min(positions.len(), out.len())` poses and returns that count.
pub fn poses_from_positions(positions: &[Point3<f32>], out: &mut [GroundPose]) -> usize {
    let n = positions.len().min(out.len());
    let mut yaw = 0.0f32;
    for (i, slot) in out.iter_mut().enumerate().take(n) {
        let prev = positions.get(i.saturating_sub(1));
        let next = positions.get((i + 1).min(n.saturating_sub(1)));
        let Some(here) = positions.get(i) else {
            break;
        };
        if let (Some(a), Some(b)) = (prev, next) {
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            if dx * dx + dy * dy > 1e-12 {
                let y = libm::atan2f(dy, dx);
                if y.is_finite() {
                    yaw = y;
                }
            }
        }
        *slot = GroundPose {
            position: *here,
            yaw,
        };
    }
    n
}

/// The ground quad between two adjacent poses, dilated by `half_width`:
/// `[a_right, b_right, b_left, a_left]` (a closed loop, counter-clockwise seen from above
/// for a forward step).
pub fn ground_quad(
    a: &GroundPose,
    b: &GroundPose,
    half_width: f32,
) -> Result<[Point3<f32>; 4], FootprintError> {
    if !(a.is_finite() && b.is_finite() && half_width.is_finite() && half_width >= 0.0) {
        return Err(FootprintError::InvalidInput);
    }
    let la = a.left() * half_width;
    let lb = b.left() * half_width;
    let q = [
        a.position - la,
        b.position - lb,
        b.position + lb,
        a.position + la,
    ];
    if q.iter().all(|p| p.coords.iter().all(|c| c.is_finite())) {
        Ok(q)
    } else {
        Err(FootprintError::InvalidInput)
    }
}

/// A `width × height` row-major image of [`SourceFlags`] bits over a caller's buffer.
#[derive(Debug)]
pub struct FlagImage<'a> {
    width: usize,
    height: usize,
    data: &'a mut [u8],
}

impl<'a> FlagImage<'a> {
    /// Wraps `data`, which must hold at least `width × height` bytes (the rest is unused).
    pub fn new(
        width: usize,
        height: usize,
        data: &'a mut [u8],
    ) -> Result<FlagImage<'a>, FootprintError> {
        let n = raster::check_buffer(data.len(), width, height)?;
        let data = data.get_mut(..n).ok_or(RasterError::BufferTooSmall)?;
        Ok(FlagImage {
            width,
            height,
            data,
        })
    }
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn data(&self) -> &[u8] {
        self.data
    }
    pub fn data_mut(&mut self) -> &mut [u8] {
        self.data
    }
    /// Sets every pixel to no flags.
    pub fn clear(&mut self) {
        self.data.fill(0);
    }
    /// Flags of pixel `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> Option<SourceFlags> {
        if x >= self.width {
            return None;
        }
        self.data
            .get(y.checked_mul(self.width)?.checked_add(x)?)
            .map(|&b| SourceFlags(b))
    }
    /// ORs `flags` into pixel `(x, y)`; false when outside.
    pub fn set(&mut self, x: usize, y: usize, flags: SourceFlags) -> bool {
        if x >= self.width {
            return false;
        }
        let Some(i) = y.checked_mul(self.width).and_then(|r| r.checked_add(x)) else {
            return false;
        };
        match self.data.get_mut(i) {
            Some(b) => {
                *b |= flags.0;
                true
            }
            None => false,
        }
    }
    /// ORs `flags` into the pixel box with centres `x0 ≤ x < x1`, `y0 ≤ y < y1`
    /// (a detection box); returns the pixels covered.
    pub fn fill_box(
        &mut self,
        x0: f32,
        y0: f32,
        x1: f32,
        y1: f32,
        flags: SourceFlags,
    ) -> Result<usize, FootprintError> {
        Ok(raster::fill_rect_or(
            [x0, y0, x1, y1],
            self.width,
            self.height,
            self.data,
            flags.0,
        )?)
    }
    /// ORs `flags` into the pixels inside an image polygon (see [`crate::raster`]).
    pub fn fill_polygon(
        &mut self,
        poly: &[Point2<f32>],
        flags: SourceFlags,
    ) -> Result<usize, FootprintError> {
        Ok(raster::fill_polygon_or(
            poly,
            self.width,
            self.height,
            self.data,
            flags.0,
        )?)
    }
}

/// A `width × height` row-major depth image (optical z, metres; NaN or ≤ 0 = unknown).
#[derive(Clone, Copy, Debug)]
pub struct DepthImage<'a> {
    width: usize,
    height: usize,
    data: &'a [f32],
}

impl<'a> DepthImage<'a> {
    pub fn new(
        width: usize,
        height: usize,
        data: &'a [f32],
    ) -> Result<DepthImage<'a>, FootprintError> {
        let n = raster::check_buffer(data.len(), width, height)?;
        let data = data.get(..n).ok_or(RasterError::BufferTooSmall)?;
        Ok(DepthImage {
            width,
            height,
            data,
        })
    }
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn data(&self) -> &[f32] {
        self.data
    }
}

/// How far behind a measured surface a footprint may lie and still be labelled:
/// `z_quad ≤ z_measured · (1 + relative) + absolute_m`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occlusion {
    pub absolute_m: f32,
    pub relative: f32,
}

impl Default for Occlusion {
    fn default() -> Self {
        Occlusion {
            absolute_m: 0.3,
            relative: 0.05,
        }
    }
}

/// A clipped quad in the image: pixel polygon and inverse depth at each vertex.
#[derive(Clone, Debug, Default)]
pub struct ProjectedPolygon {
    pub vertices: HVec<Point2<f32>, PROJECTED_CAPACITY>,
    pub inv_depth: HVec<f32, PROJECTED_CAPACITY>,
}

impl ProjectedPolygon {
    /// Least-squares affine fit `1/z ≈ a·u + b·v + c`, as `(a, b, c)`.
    pub fn inverse_depth_plane(&self) -> (f32, f32, f32) {
        let n = self.vertices.len().min(self.inv_depth.len());
        if n == 0 {
            return (0.0, 0.0, 0.0);
        }
        let nf = n as f32;
        let (mut su, mut sv, mut sw) = (0.0f32, 0.0f32, 0.0f32);
        for (p, w) in self.vertices.iter().zip(self.inv_depth.iter()) {
            su += p.x;
            sv += p.y;
            sw += *w;
        }
        let (mu, mv, mw) = (su / nf, sv / nf, sw / nf);
        let (mut suu, mut suv, mut svv, mut suw, mut svw) =
            (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for (p, w) in self.vertices.iter().zip(self.inv_depth.iter()) {
            let (du, dv, dw) = (p.x - mu, p.y - mv, *w - mw);
            suu += du * du;
            suv += du * dv;
            svv += dv * dv;
            suw += du * dw;
            svw += dv * dw;
        }
        let det = suu * svv - suv * suv;
        let (a, b) = if libm::fabsf(det) > 1e-12 * (suu * svv).max(1e-30) {
            ((svv * suw - suv * svw) / det, (suu * svw - suv * suw) / det)
        } else {
            (0.0, 0.0)
        };
        let c = mw - a * mu - b * mv;
        if a.is_finite() && b.is_finite() && c.is_finite() {
            (a, b, c)
        } else {
            (0.0, 0.0, mw)
        }
    }
}

/// What painting one quad did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QuadOutcome {
    /// Some of it is in front of the camera and was rasterized.
    Drawn { pixels: usize, occluded: usize },
    /// Entirely outside the guard frustum (behind the camera or off to the side).
    Culled,
}

/// Totals of [`Annotator::paint_track`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PaintStats {
    pub quads_drawn: usize,
    pub quads_culled: usize,
    /// Quads skipped because of non-finite input or clipping overflow.
    pub quads_invalid: usize,
    /// Pixels labelled (a pixel covered twice counts twice).
    pub pixels: usize,
    /// Pixels not labelled because a nearer surface hides them.
    pub occluded: usize,
}

/// Projects and paints footprints for one camera frame.
#[derive(Clone, Copy, Debug)]
pub struct Annotator {
    camera: PinholeCamera,
    camera_from_world: Isometry3<f32>,
    frustum: [ClipPlane; 5],
    curve_tolerance_px: f32,
}

impl Annotator {
    pub fn new(
        camera: &PinholeCamera,
        camera_from_world: &Isometry3<f32>,
    ) -> Result<Annotator, FootprintError> {
        camera.validate()?;
        let ok = camera_from_world
            .translation
            .vector
            .iter()
            .all(|c| c.is_finite())
            && camera_from_world
                .rotation
                .coords
                .iter()
                .all(|c| c.is_finite());
        if !ok {
            return Err(FootprintError::InvalidInput);
        }
        Ok(Annotator {
            camera: *camera,
            camera_from_world: *camera_from_world,
            frustum: camera.guard_frustum()?,
            curve_tolerance_px: DEFAULT_CURVE_TOLERANCE_PX,
        })
    }

    /// How closely projected edges follow the true (distorted) curve of a straight ground
    /// edge, in pixels (default [`DEFAULT_CURVE_TOLERANCE_PX`]). `f32::INFINITY` projects
    /// the vertices only and joins them straight, as `cv2.projectPoints` + `cv2.fillPoly`
    /// do (the paper's way). Without distortion edges stay straight either way.
    pub fn with_curve_tolerance(mut self, px: f32) -> Annotator {
        self.curve_tolerance_px = if px.is_nan() {
            f32::INFINITY
        } else {
            px.max(0.01)
        };
        self
    }

    /// Emits the projected points strictly between `a` and `b` (camera frame) where the
    /// curve leaves the chord by more than the tolerance; stops early rather than overflow
    /// (`reserve` slots are kept free for the polygon's remaining vertices).
    #[allow(clippy::too_many_arguments)]
    fn subdivide(
        &self,
        a: &Point3<f32>,
        pa: Point2<f32>,
        b: &Point3<f32>,
        pb: Point2<f32>,
        depth: u32,
        reserve: usize,
        out: &mut ProjectedPolygon,
    ) {
        if depth == 0 || out.vertices.len() + reserve + 1 > PROJECTED_CAPACITY {
            return;
        }
        let m = Point3::from((a.coords + b.coords) * 0.5);
        let Ok(ip) = self.camera.project_in_camera(&m) else {
            return;
        };
        let pm = ip.pixel();
        // Distance of the projected midpoint from the chord's line (perspective moves it
        // along the line even without distortion; only the sideways part is curvature).
        let ab = pb - pa;
        let am = pm - pa;
        let len2 = ab.norm_squared();
        let dev2 = if len2 > 1e-12 {
            let c = ab.x * am.y - ab.y * am.x;
            c * c / len2
        } else {
            am.norm_squared()
        };
        if !(dev2 > self.curve_tolerance_px * self.curve_tolerance_px) {
            return;
        }
        self.subdivide(a, pa, &m, pm, depth - 1, reserve, out);
        if out.vertices.len() + reserve + 1 > PROJECTED_CAPACITY {
            return;
        }
        if out.vertices.push(pm).is_err() || out.inv_depth.push(1.0 / ip.depth).is_err() {
            return;
        }
        self.subdivide(&m, pm, b, pb, depth - 1, reserve, out);
    }

    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    pub fn camera_from_world(&self) -> &Isometry3<f32> {
        &self.camera_from_world
    }

    /// Clips a world-frame polygon (up to 8 vertices) to the guard frustum and projects
    /// it into `out`. Returns `Ok(false)` when nothing is left.
    pub fn project_polygon(
        &self,
        poly_in_world: &[Point3<f32>],
        out: &mut ProjectedPolygon,
    ) -> Result<bool, FootprintError> {
        out.vertices.clear();
        out.inv_depth.clear();
        let mut in_cam: HVec<Point3<f32>, 8> = HVec::new();
        for p in poly_in_world {
            in_cam
                .push(transform_point(&self.camera_from_world, p))
                .map_err(|_| CameraError::CapacityExceeded)?;
        }
        let mut clipped: HVec<Point3<f32>, QUAD_CLIP_CAPACITY> = HVec::new();
        let mut scratch: HVec<Point3<f32>, QUAD_CLIP_CAPACITY> = HVec::new();
        clip_polygon_planes(&in_cam, &self.frustum, &mut clipped, &mut scratch)?;
        if clipped.len() < 3 {
            return Ok(false);
        }
        // Points exactly on the near plane are inside the clip but not projectable
        // (z > near is strict): nudge them in by a hair.
        let near_in = self.camera.near * (1.0 + 1e-5) + 1e-7;
        let mut base: HVec<(Point3<f32>, Point2<f32>, f32), QUAD_CLIP_CAPACITY> = HVec::new();
        for p in &clipped {
            let mut q = *p;
            if q.z < near_in {
                q.z = near_in;
            }
            let ip = self.camera.project_in_camera(&q)?;
            base.push((q, ip.pixel(), 1.0 / ip.depth))
                .map_err(|_| CameraError::CapacityExceeded)?;
        }
        let curved = !self.camera.distortion.is_none() && self.curve_tolerance_px.is_finite();
        let n = base.len();
        for (i, &(q, px, inv)) in base.iter().enumerate() {
            out.vertices
                .push(px)
                .map_err(|_| CameraError::CapacityExceeded)?;
            out.inv_depth
                .push(inv)
                .map_err(|_| CameraError::CapacityExceeded)?;
            if curved {
                if let Some(&(q2, px2, _)) = base.get((i + 1) % n) {
                    let reserve = n - i - 1;
                    self.subdivide(&q, px, &q2, px2, MAX_SUBDIVISION_DEPTH, reserve, out);
                }
            }
        }
        Ok(true)
    }

    /// Paints one world-frame polygon (a ground quad) with `flags`, optionally testing
    /// against a depth image.
    pub fn paint_polygon(
        &self,
        poly_in_world: &[Point3<f32>],
        flags: SourceFlags,
        image: &mut FlagImage<'_>,
        depth: Option<(&DepthImage<'_>, &Occlusion)>,
    ) -> Result<QuadOutcome, FootprintError> {
        let mut proj = ProjectedPolygon::default();
        if !self.project_polygon(poly_in_world, &mut proj)? {
            return Ok(QuadOutcome::Culled);
        }
        paint_projected(&proj, flags, image, depth)
    }

    /// Paints the footprint of a trajectory: the quads between adjacent `poses`, dilated
    /// by `half_width`. Quads with invalid input are skipped and counted.
    pub fn paint_track(
        &self,
        poses: &[GroundPose],
        half_width: f32,
        flags: SourceFlags,
        image: &mut FlagImage<'_>,
        depth: Option<(&DepthImage<'_>, &Occlusion)>,
    ) -> Result<PaintStats, FootprintError> {
        if let Some((d, _)) = depth {
            if d.width != image.width || d.height != image.height {
                return Err(FootprintError::DepthSizeMismatch);
            }
        }
        let mut stats = PaintStats::default();
        for pair in poses.windows(2) {
            let (Some(a), Some(b)) = (pair.first(), pair.get(1)) else {
                continue;
            };
            let quad = match ground_quad(a, b, half_width) {
                Ok(q) => q,
                Err(_) => {
                    stats.quads_invalid += 1;
                    continue;
                }
            };
            match self.paint_polygon(&quad, flags, image, depth) {
                Ok(QuadOutcome::Drawn { pixels, occluded }) => {
                    stats.quads_drawn += 1;
                    stats.pixels += pixels;
                    stats.occluded += occluded;
                }
                Ok(QuadOutcome::Culled) => stats.quads_culled += 1,
                Err(FootprintError::DepthSizeMismatch) => {
                    return Err(FootprintError::DepthSizeMismatch)
                }
                Err(_) => stats.quads_invalid += 1,
            }
        }
        Ok(stats)
    }
}

/// Rasterizes an already projected polygon into `image` (with the optional depth test).
pub fn paint_projected(
    proj: &ProjectedPolygon,
    flags: SourceFlags,
    image: &mut FlagImage<'_>,
    depth: Option<(&DepthImage<'_>, &Occlusion)>,
) -> Result<QuadOutcome, FootprintError> {
    let (w, h) = (image.width, image.height);
    match depth {
        None => {
            let pixels = raster::fill_polygon_or(&proj.vertices, w, h, image.data, flags.0)?;
            Ok(QuadOutcome::Drawn {
                pixels,
                occluded: 0,
            })
        }
        Some((d, occ)) => {
            if d.width != w || d.height != h {
                return Err(FootprintError::DepthSizeMismatch);
            }
            let (a, b, c) = proj.inverse_depth_plane();
            let data = &mut *image.data;
            let depth = d.data;
            let (rel, abs) = (1.0 + occ.relative, occ.absolute_m);
            let mut covered_labelled = 0usize;
            let covered = raster::fill_polygon_spans(&proj.vertices, w, h, |row, x0, x1| {
                let start = row * w;
                let (Some(dst), Some(zs)) = (
                    data.get_mut(start + x0..start + x1),
                    depth.get(start + x0..start + x1),
                ) else {
                    return;
                };
                let inv0 = a * x0 as f32 + b * row as f32 + c;
                let mut labelled = 0u32;
                // Branch-free so that it vectorises.
                // (i32 → f32 converts in SIMD on x86; usize → f32 does not.)
                // Both slices are the same span, so n == len and no index below can fail
                // (the compiler drops the bounds checks and vectorises).
                let n = dst.len().min(zs.len());
                let (dst, zs) = (&mut dst[..n], &zs[..n]);
                for i in 0..n {
                    let (px, zm) = (&mut dst[i], zs[i]);
                    let inv = inv0 + a * (i as i32) as f32;
                    // Unknown depth (NaN, ≤ 0): nothing is known to hide the footprint.
                    let visible = !(zm > 0.0) | (inv * (zm * rel + abs) >= 1.0);
                    *px |= flags.0 & (visible as u8).wrapping_neg();
                    labelled += visible as u32;
                }
                covered_labelled += labelled as usize;
            })?;
            Ok(QuadOutcome::Drawn {
                pixels: covered_labelled,
                occluded: covered.saturating_sub(covered_labelled),
            })
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn label_priority() {
        let e = SourceFlags::EGO;
        let p = SourceFlags::PEDESTRIAN;
        let v = SourceFlags::VEHICLE;
        let o = SourceFlags::OBSTACLE;
        assert_eq!(resolve_train_id(0), 255);
        assert_eq!(resolve_train_id(e.0), 2);
        assert_eq!(resolve_train_id(p.0), 2);
        assert_eq!(resolve_train_id((e | p).0), 2);
        assert_eq!(resolve_train_id(v.0), 1);
        assert_eq!(resolve_train_id((p | v).0), 3);
        assert_eq!(resolve_train_id((e | v).0), 3);
        assert_eq!(resolve_train_id((e | p | v).0), 3);
        for bits in 0..=255u8 {
            if bits & o.0 != 0 {
                assert_eq!(resolve_train_id(bits), 0);
            }
            assert_eq!(RESOLVE_LUT[bits as usize], resolve_train_id(bits));
            assert_eq!(resolve_branchless(bits), resolve_train_id(bits));
        }
        // Unknown high bits are ignored.
        assert_eq!(resolve_train_id(0xF0), 255);
        let flags = [0u8, 1, 4, 6, 9];
        let mut out = [0u8; 5];
        resolve_train_ids(&flags, &mut out).unwrap();
        assert_eq!(out, [255, 2, 1, 3, 0]);
        assert!(resolve_train_ids(&flags, &mut out[..4]).is_err());
    }

    pub(crate) fn forward_camera() -> (PinholeCamera, Isometry3<f32>) {
        let cam = PinholeCamera::new(400.0, 400.0, 319.5, 239.5, 640, 480).unwrap();
        let world_from_camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.5),
            UnitQuaternion::from_euler_angles(
                -core::f32::consts::FRAC_PI_2,
                0.0,
                -core::f32::consts::FRAC_PI_2,
            ),
        );
        (cam, world_from_camera.inverse())
    }

    #[test]
    fn quad_geometry() {
        let a = GroundPose::new(1.0, 0.0, 0.0, 0.0);
        let b = GroundPose::new(3.0, 0.0, 0.0, 0.0);
        let q = ground_quad(&a, &b, 0.5).unwrap();
        assert_eq!(q[0], Point3::new(1.0, -0.5, 0.0));
        assert_eq!(q[2], Point3::new(3.0, 0.5, 0.0));
        assert!(ground_quad(&a, &b, -1.0).is_err());
        assert!(ground_quad(&GroundPose::new(f32::NAN, 0.0, 0.0, 0.0), &b, 1.0).is_err());
        let iso = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        let g = GroundPose::from_isometry(&iso);
        assert!((g.yaw - 0.3).abs() < 1e-6 && g.position.y == 2.0);
        // Headings from positions: an L-shaped path.
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        let mut out = [GroundPose::new(0.0, 0.0, 0.0, 9.0); 3];
        assert_eq!(poses_from_positions(&pts, &mut out), 3);
        assert!(out[0].yaw.abs() < 1e-6 && out[1].yaw.abs() < 1e-6);
        assert!(out[2].yaw.abs() < 1e-6); // prev (1,0) == next (1,0) within the 3 written
        let mut out4 = [GroundPose::new(0.0, 0.0, 0.0, 9.0); 4];
        poses_from_positions(&pts, &mut out4);
        assert!((out4[2].yaw - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((out4[3].yaw - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(poses_from_positions(&[], &mut out4), 0);
    }

    #[test]
    fn track_through_camera_is_clipped() {
        let (cam, camera_from_world) = forward_camera();
        let ann = Annotator::new(&cam, &camera_from_world).unwrap();
        let mut buf = [0u8; 640 * 480];
        let mut img = FlagImage::new(640, 480, &mut buf).unwrap();
        // A straight path from behind the camera to 20 m ahead.
        let poses: [GroundPose; 5] =
            core::array::from_fn(|i| GroundPose::new(-5.0 + 6.0 * i as f32, 0.0, 0.0, 0.0));
        let stats = ann
            .paint_track(&poses, 0.5, SourceFlags::EGO, &mut img, None)
            .unwrap();
        assert_eq!(stats.quads_invalid, 0);
        assert!(stats.quads_drawn >= 3, "{stats:?}");
        // The ground 6 m ahead, on the centre line: v = 239.5 + 400 * 1.5 / 6 = 339.5.
        assert_eq!(img.get(320, 340), Some(SourceFlags::EGO));
        // 0.5 m half-width at 6 m: ±33 px; a pixel 60 px to the side is not covered.
        assert_eq!(img.get(380, 340), Some(SourceFlags::NONE));
        // Above the horizon nothing.
        assert!(img.data()[..640 * 239].iter().all(|&b| b == 0));
        // The very bottom row (ground ~1.6 m ahead at 1.5 m height) is covered.
        assert_eq!(img.get(320, 479), Some(SourceFlags::EGO));
    }

    #[test]
    fn distorted_edges_follow_the_curve() {
        use crate::camera::Distortion;
        // A strong (KITTI-like) barrel lens; a 10 m wide quad across the view from 4 to 6 m.
        let (_, camera_from_world) = forward_camera();
        let cam = PinholeCamera::new(600.0, 600.0, 319.5, 239.5, 640, 480)
            .unwrap()
            .with_distortion(Distortion::from_opencv([-0.37, 0.2, 0.0, 0.0, -0.07]))
            .unwrap();
        let quad = ground_quad(
            &GroundPose::new(4.0, 0.0, 0.0, 0.0),
            &GroundPose::new(6.0, 0.0, 0.0, 0.0),
            5.0,
        )
        .unwrap();
        // quad[1] -> quad[2]: the far lateral edge, x = 6 from y = -5 to y = +5.
        let worst = |tol: f32| -> (f32, usize) {
            let ann = Annotator::new(&cam, &camera_from_world)
                .unwrap()
                .with_curve_tolerance(tol);
            let mut proj = ProjectedPolygon::default();
            assert!(ann.project_polygon(&quad, &mut proj).unwrap());
            let v = &proj.vertices;
            let mut worst = 0.0f32;
            for k in 0..=200 {
                let t = k as f32 / 200.0;
                let p = quad[1] + (quad[2] - quad[1]) * t;
                let Ok(ip) = cam.project_world(&camera_from_world, &p) else {
                    continue;
                };
                if !cam.contains(ip.u, ip.v) {
                    continue;
                }
                let q = ip.pixel();
                let d = (0..v.len())
                    .map(|i| {
                        let (a, b) = (v[i], v[(i + 1) % v.len()]);
                        let ab = b - a;
                        let s = ((q - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
                        (q - (a + ab * s)).norm()
                    })
                    .fold(f32::INFINITY, f32::min);
                worst = worst.max(d);
            }
            (worst, v.len())
        };
        let (straight, n_straight) = worst(f32::INFINITY);
        let (curved, n_curved) = worst(DEFAULT_CURVE_TOLERANCE_PX);
        assert!(
            straight > 2.0,
            "straight chords should miss the curve: {straight}"
        );
        assert!(
            curved <= DEFAULT_CURVE_TOLERANCE_PX + 0.05,
            "{curved} px ({n_curved} vertices)"
        );
        assert!(n_curved > n_straight);
    }

    #[test]
    fn occlusion_hides_footprint_behind_wall() {
        let (cam, camera_from_world) = forward_camera();
        let ann = Annotator::new(&cam, &camera_from_world).unwrap();
        let mut buf = [0u8; 640 * 480];
        let mut img = FlagImage::new(640, 480, &mut buf).unwrap();
        // A wall 8 m ahead covering the lower image half except an unknown strip.
        let mut depth = [8.0f32; 640 * 480];
        for row in 0..480 {
            depth[row * 640 + 300] = f32::NAN;
        }
        let dimg = DepthImage::new(640, 480, &depth).unwrap();
        let poses = [
            GroundPose::new(2.0, 0.0, 0.0, 0.0),
            GroundPose::new(20.0, 0.0, 0.0, 0.0),
        ];
        let stats = ann
            .paint_track(
                &poses,
                3.0,
                SourceFlags::PEDESTRIAN,
                &mut img,
                Some((
                    &dimg,
                    &Occlusion {
                        absolute_m: 0.1,
                        relative: 0.0,
                    },
                )),
            )
            .unwrap();
        assert!(stats.occluded > 0 && stats.pixels > 0);
        // Ground at 6 m (v = 339.5) is in front of the wall: labelled.
        assert_eq!(img.get(320, 340), Some(SourceFlags::PEDESTRIAN));
        // Ground at 12 m (v = 239.5 + 50 = 289.5) lies behind the wall: not labelled.
        assert_eq!(img.get(320, 290), Some(SourceFlags::NONE));
        // ... except where the depth is unknown.
        assert_eq!(img.get(300, 290), Some(SourceFlags::PEDESTRIAN));
        // The boundary sits at 8.1 m: v = 239.5 + 600 / 8.1 = 313.6.
        assert_eq!(img.get(320, 315), Some(SourceFlags::PEDESTRIAN));
        assert_eq!(img.get(320, 312), Some(SourceFlags::NONE));
        // Size mismatch is an error.
        let small = DepthImage::new(10, 10, &depth).unwrap();
        assert_eq!(
            ann.paint_track(
                &poses,
                1.0,
                SourceFlags::EGO,
                &mut img,
                Some((&small, &Occlusion::default()))
            ),
            Err(FootprintError::DepthSizeMismatch)
        );
    }
}
