//! # Camera geometry: pinhole projection with OpenCV radial-tangential distortion
//!
//! This module is the single definition of "where does a 3-D point land in the image" for
//! the whole project: the synthetic recordings, the host annotation stage and the
//! coprocessor all call it, so they agree to the last bit (all maths is `f32` through
//! [`libm`], never `std`).
//!
//! ## Model
//! [`PinholeCamera`] holds `fx, fy, cx, cy, width, height` and the OpenCV / KITTI
//! "plumb bob" distortion `k1 k2 p1 p2 k3` ([`Distortion`], all zero = none). With a point
//! in the camera *optical* frame (x right, y down, z forward), `x' = x/z`, `y' = y/z`,
//! `r² = x'² + y'²`:
//!
//! ```text
//! x'' = x'(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x'y' + p2 (r² + 2x'²)
//! y'' = y'(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y'²) + 2 p2 x'y'
//! u = fx x'' + cx,   v = fy y'' + cy
//! ```
//!
//! exactly as `cv2.projectPoints` (checked against it to 1e-3 px by the
//! `camera_opencv` test). Pixel centres sit at integer coordinates (OpenCV): pixel
//! `(0, 0)` covers `[-0.5, 0.5)²`. Depth is the optical `z`, not the ray length.
//!
//! ## Frames
//! Transforms are `nalgebra::Isometry3<f32>` named for what they map. The paper's Eq. 1,
//! `u = K · T^B_C · T^W_B · p`, is [`PinholeCamera::project`]`(camera_from_base,
//! base_from_world, p_in_world)`; Eq. 2 (back-projection with a depth `d`) is
//! [`PinholeCamera::unproject`] / [`PinholeCamera::unproject_to_world`]. Rigid transforms
//! of points are applied in f64 ([`transform_point`]) and rounded once: inputs and outputs
//! are f32, but a point far from the world origin and near the camera keeps its precision.
//!
//! ## Failure model
//! Nothing here panics. Points at or behind the near plane ([`PinholeCamera::near`],
//! default [`DEFAULT_NEAR_M`]) and any NaN / infinity in or out give a typed
//! [`CameraError`]. Undistortion uses the fixed-point iteration of
//! `cv2.undistortPoints` with a bounded iteration count ([`UNDISTORT_MAX_ITERATIONS`])
//! and reports [`CameraError::UndistortDiverged`] when the result does not re-distort to
//! the input (outside the region where the lens polynomial is invertible).
//!
//! ## Clipping
//! A straight 3-D edge that crosses the near plane has no meaningful projection, and with
//! distortion a vertex far outside the field of view projects to garbage (the polynomial
//! folds back). Polygons are therefore clipped in 3-D *before* projection: against the
//! near plane ([`clip_polygon_near`]) or against a guard frustum a little larger than the
//! image ([`PinholeCamera::guard_frustum`], [`clip_polygon_planes`]). Output goes into a
//! caller-sized `heapless::Vec` (Sutherland–Hodgman; one plane adds at most one vertex per
//! pair of crossings, so `2 n` always suffices for an `n`-gon and `n + 1` for a convex one).

// `!(x > 0.0)` is deliberate throughout: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use heapless::Vec as HVec;
use nalgebra::{Isometry3, Point2, Point3, Vector3};

/// Default near-plane distance (optical z) in metres.
pub const DEFAULT_NEAR_M: f32 = 0.05;

/// Bound on the fixed-point undistortion iterations (`cv2.undistortPoints` uses 5 by
/// default; more gives sub-1e-4 px round trips with strong distortion).
pub const UNDISTORT_MAX_ITERATIONS: u32 = 40;

/// Undistortion is accepted when re-distorting the result lands within this distance of
/// the input, in normalised image units (1e-5 ≈ 0.005 px at fx = 500).
pub const UNDISTORT_TOLERANCE: f32 = 1e-5;

/// Relative margin of [`PinholeCamera::guard_frustum`] around the image.
pub const GUARD_MARGIN: f32 = 0.1;

/// Why a geometric operation has no answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraError {
    /// An input or an intermediate value was NaN or infinite.
    NonFinite,
    /// The point lies at or behind the near plane (optical z ≤ near).
    BehindNearPlane,
    /// Intrinsics are not usable (fx or fy not finite and positive, zero image size,
    /// near plane not finite and positive).
    InvalidIntrinsics,
    /// The depth passed to `unproject` is not finite and positive.
    InvalidDepth,
    /// Fixed-point undistortion did not converge (pixel outside the invertible region).
    UndistortDiverged,
    /// The ray is parallel to the plane or meets it behind its origin.
    NoIntersection,
    /// A caller-provided output buffer is too small.
    CapacityExceeded,
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = match self {
            CameraError::NonFinite => "non-finite value",
            CameraError::BehindNearPlane => "point at or behind the near plane",
            CameraError::InvalidIntrinsics => "invalid camera intrinsics",
            CameraError::InvalidDepth => "depth must be finite and positive",
            CameraError::UndistortDiverged => "undistortion did not converge",
            CameraError::NoIntersection => "ray does not intersect the plane in front",
            CameraError::CapacityExceeded => "output buffer too small",
        };
        f.write_str(s)
    }
}

impl core::error::Error for CameraError {}

/// OpenCV / KITTI radial-tangential ("plumb bob") distortion coefficients.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    pub k1: f32,
    pub k2: f32,
    pub p1: f32,
    pub p2: f32,
    pub k3: f32,
}

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// From OpenCV's coefficient order `[k1, k2, p1, p2, k3]`.
    pub const fn from_opencv(d: [f32; 5]) -> Distortion {
        Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        }
    }

    /// In OpenCV's order `[k1, k2, p1, p2, k3]`.
    pub const fn to_opencv(&self) -> [f32; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// True when all coefficients are zero.
    pub fn is_none(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    fn is_finite(&self) -> bool {
        self.to_opencv().iter().all(|c| c.is_finite())
    }

    /// Distorts normalised coordinates `(x', y')` into `(x'', y'')`.
    #[inline]
    pub fn distort(&self, x: f32, y: f32) -> (f32, f32) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xy2 = 2.0 * x * y;
        let xd = x * radial + self.p1 * xy2 + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + self.p2 * xy2;
        (xd, yd)
    }

    /// Inverts [`Distortion::distort`]: a few steps of the fixed-point iteration of
    /// `cv2.undistortPoints` (robust start), then Newton steps on the 2×2 Jacobian
    /// (quadratic convergence where the lens is strong); at most
    /// [`UNDISTORT_MAX_ITERATIONS`] steps in all.
    pub fn undistort(&self, xd: f32, yd: f32) -> Result<(f32, f32), CameraError> {
        if !(xd.is_finite() && yd.is_finite()) {
            return Err(CameraError::NonFinite);
        }
        if self.is_none() {
            return Ok((xd, yd));
        }
        const FIXED_POINT_STEPS: u32 = 8;
        let (mut x, mut y) = (xd, yd);
        let tol2 = UNDISTORT_TOLERANCE * UNDISTORT_TOLERANCE;
        for _ in 0..FIXED_POINT_STEPS {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            if !(radial > 0.0) || !radial.is_finite() {
                return Err(CameraError::UndistortDiverged);
            }
            let xy2 = 2.0 * x * y;
            let dx = self.p1 * xy2 + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + self.p2 * xy2;
            x = (xd - dx) / radial;
            y = (yd - dy) / radial;
            if !(x.is_finite() && y.is_finite()) {
                return Err(CameraError::UndistortDiverged);
            }
        }
        let mut err2 = f32::INFINITY;
        for _ in FIXED_POINT_STEPS..UNDISTORT_MAX_ITERATIONS {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let drad = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            err2 = ex * ex + ey * ey;
            if !err2.is_finite() {
                return Err(CameraError::UndistortDiverged);
            }
            if err2 <= tol2 * 1e-4 {
                break;
            }
            let j11 = radial + 2.0 * x * x * drad + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j12 = 2.0 * x * y * drad + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j22 = radial + 2.0 * y * y * drad + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j11 * j22 - j12 * j12;
            if !(libm::fabsf(det) > 1e-12) || !det.is_finite() {
                break;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (j11 * ey - j12 * ex) / det;
            if !(x.is_finite() && y.is_finite()) {
                return Err(CameraError::UndistortDiverged);
            }
            err2 = f32::INFINITY;
        }
        if !err2.is_finite() {
            let (rx, ry) = self.distort(x, y);
            err2 = (rx - xd) * (rx - xd) + (ry - yd) * (ry - yd);
        }
        if err2 <= tol2 {
            Ok((x, y))
        } else {
            Err(CameraError::UndistortDiverged)
        }
    }
}

/// A point projected into the image: pixel coordinates (OpenCV convention, centres at
/// integers) and its depth (optical z, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImagePoint {
    pub u: f32,
    pub v: f32,
    pub depth: f32,
}

impl ImagePoint {
    /// The pixel coordinates as a point.
    pub fn pixel(&self) -> Point2<f32> {
        Point2::new(self.u, self.v)
    }
}

/// A plane `normal · p = offset` (the normal need not be unit length; `signed_distance`
/// divides by its norm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub normal: Vector3<f32>,
    pub offset: f32,
}

impl Plane {
    /// The horizontal ground plane `z = height` of the world frame (REP-103: z up), normal
    /// pointing up.
    pub fn ground(height: f32) -> Plane {
        Plane {
            normal: Vector3::new(0.0, 0.0, 1.0),
            offset: height,
        }
    }

    /// The plane through `point` with `normal`.
    pub fn from_point_normal(point: &Point3<f32>, normal: &Vector3<f32>) -> Plane {
        Plane {
            normal: *normal,
            offset: normal.dot(&point.coords),
        }
    }

    /// Signed distance of `p` along the normal (positive on the side the normal points to).
    pub fn signed_distance(&self, p: &Point3<f32>) -> Result<f32, CameraError> {
        let n = libm::sqrtf(self.normal.dot(&self.normal));
        let d = (self.normal.dot(&p.coords) - self.offset) / n;
        if d.is_finite() {
            Ok(d)
        } else {
            Err(CameraError::NonFinite)
        }
    }

    /// This plane expressed in another frame: `b_from_a` maps points of the plane's
    /// current frame `a` into `b`.
    pub fn transformed(&self, b_from_a: &Isometry3<f32>) -> Plane {
        let normal = b_from_a.rotation * self.normal;
        Plane {
            normal,
            offset: self.offset + normal.dot(&b_from_a.translation.vector),
        }
    }
}

/// Intersects the ray `origin + t · direction`, `t > 0`, with `plane`; returns the point
/// and `t`. The direction need not be unit length.
pub fn intersect_ray_plane(
    origin: &Point3<f32>,
    direction: &Vector3<f32>,
    plane: &Plane,
) -> Result<(Point3<f32>, f32), CameraError> {
    let denom = plane.normal.dot(direction);
    let num = plane.offset - plane.normal.dot(&origin.coords);
    if !(denom.is_finite() && num.is_finite()) {
        return Err(CameraError::NonFinite);
    }
    let scale = libm::sqrtf(plane.normal.dot(&plane.normal) * direction.dot(direction));
    if !(libm::fabsf(denom) > 1e-9 * scale) {
        return Err(CameraError::NoIntersection);
    }
    let t = num / denom;
    if !t.is_finite() {
        return Err(CameraError::NonFinite);
    }
    if !(t > 0.0) {
        return Err(CameraError::NoIntersection);
    }
    let p = origin + direction * t;
    if p.coords.iter().all(|c| c.is_finite()) {
        Ok((p, t))
    } else {
        Err(CameraError::NonFinite)
    }
}

/// A half-space `normal · p + offset ≥ 0` used for clipping (inside = non-negative).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipPlane {
    pub normal: Vector3<f32>,
    pub offset: f32,
}

impl ClipPlane {
    /// The near half-space `z ≥ near` of the optical frame.
    pub fn near(near: f32) -> ClipPlane {
        ClipPlane {
            normal: Vector3::new(0.0, 0.0, 1.0),
            offset: -near,
        }
    }

    #[inline]
    pub fn eval(&self, p: &Point3<f32>) -> f32 {
        self.normal.dot(&p.coords) + self.offset
    }
}

/// Clips the segment `a–b` to the half-space; `None` when nothing is inside (or a value
/// is not finite).
pub fn clip_segment_plane(
    a: &Point3<f32>,
    b: &Point3<f32>,
    plane: &ClipPlane,
) -> Option<(Point3<f32>, Point3<f32>)> {
    let da = plane.eval(a);
    let db = plane.eval(b);
    if !(da.is_finite() && db.is_finite()) {
        return None;
    }
    match (da >= 0.0, db >= 0.0) {
        (true, true) => Some((*a, *b)),
        (false, false) => None,
        (true, false) => Some((*a, lerp_at(a, b, da, db))),
        (false, true) => Some((lerp_at(a, b, da, db), *b)),
    }
}

/// Clips the segment `a–b` (camera optical frame) to `z ≥ near`.
pub fn clip_segment_near(
    a: &Point3<f32>,
    b: &Point3<f32>,
    near: f32,
) -> Option<(Point3<f32>, Point3<f32>)> {
    clip_segment_plane(a, b, &ClipPlane::near(near))
}

/// The point where the segment crosses the plane, given signed values of different sign.
/// Interpolates from the endpoint nearer the plane, so a far-away (huge) endpoint does not
/// swamp the result.
#[inline]
fn lerp_at(a: &Point3<f32>, b: &Point3<f32>, da: f32, db: f32) -> Point3<f32> {
    let (from, to, df, dt) = if libm::fabsf(da) <= libm::fabsf(db) {
        (a, b, da, db)
    } else {
        (b, a, db, da)
    };
    let t = df / (df - dt);
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let p = from + (to - from) * t;
    if p.coords.iter().all(|c| c.is_finite()) {
        p
    } else {
        *from
    }
}

/// Sutherland–Hodgman clip of a closed polygon against one half-space, into `out`
/// (cleared first). An `n`-gon needs at most `2n` output slots (`n + 1` when convex).
/// Non-finite vertices give [`CameraError::NonFinite`]. A fully outside polygon yields an
/// empty `out` and `Ok`.
pub fn clip_polygon_plane<const N: usize>(
    poly: &[Point3<f32>],
    plane: &ClipPlane,
    out: &mut HVec<Point3<f32>, N>,
) -> Result<(), CameraError> {
    out.clear();
    let n = poly.len();
    if n == 0 {
        return Ok(());
    }
    let mut prev = match poly.last() {
        Some(p) => *p,
        None => return Ok(()),
    };
    let mut dprev = plane.eval(&prev);
    if !dprev.is_finite() {
        return Err(CameraError::NonFinite);
    }
    for cur in poly {
        let dcur = plane.eval(cur);
        if !dcur.is_finite() {
            out.clear();
            return Err(CameraError::NonFinite);
        }
        let cur_in = dcur >= 0.0;
        let prev_in = dprev >= 0.0;
        if cur_in != prev_in {
            out.push(lerp_at(&prev, cur, dprev, dcur))
                .map_err(|_| CameraError::CapacityExceeded)?;
        }
        if cur_in {
            out.push(*cur).map_err(|_| CameraError::CapacityExceeded)?;
        }
        prev = *cur;
        dprev = dcur;
    }
    Ok(())
}

/// Clips a closed polygon in the camera optical frame to `z ≥ near`.
pub fn clip_polygon_near<const N: usize>(
    poly: &[Point3<f32>],
    near: f32,
    out: &mut HVec<Point3<f32>, N>,
) -> Result<(), CameraError> {
    clip_polygon_plane(poly, &ClipPlane::near(near), out)
}

/// Clips a closed polygon against every half-space in `planes` in turn, using `scratch`
/// as the ping-pong buffer; the result is in `out`.
pub fn clip_polygon_planes<const N: usize>(
    poly: &[Point3<f32>],
    planes: &[ClipPlane],
    out: &mut HVec<Point3<f32>, N>,
    scratch: &mut HVec<Point3<f32>, N>,
) -> Result<(), CameraError> {
    out.clear();
    scratch.clear();
    for p in poly {
        out.push(*p).map_err(|_| CameraError::CapacityExceeded)?;
    }
    for plane in planes {
        if out.is_empty() {
            break;
        }
        clip_polygon_plane(out.as_slice(), plane, scratch)?;
        core::mem::swap(out, scratch);
    }
    Ok(())
}

/// `a_from_b * p_in_b`, computed in f64 and rounded once to f32.
///
/// A world point tens of metres from the origin but close to the camera would otherwise
/// lose most of its f32 precision in the cancellation `R p + t` (0.01 px at 0.3 m depth
/// with 60 m coordinates). The quaternion is re-normalised in f64 first, so the rotation
/// is exactly the one its four f32 numbers describe. IEEE f64 is deterministic, so host and
/// target still agree bit for bit (soft-float on a Cortex-M4: a few hundred cycles).
pub fn transform_point(a_from_b: &Isometry3<f32>, p_in_b: &Point3<f32>) -> Point3<f32> {
    let r = transform_point_f64(
        a_from_b,
        [p_in_b.x as f64, p_in_b.y as f64, p_in_b.z as f64],
    );
    Point3::new(r[0] as f32, r[1] as f32, r[2] as f32)
}
/// `a_from_b * b_from_c * p_in_c` without rounding the intermediate point to f32.
pub fn transform_point_chain(
    a_from_b: &Isometry3<f32>,
    b_from_c: &Isometry3<f32>,
    p_in_c: &Point3<f32>,
) -> Point3<f32> {
    // Compose in f64 by applying both rotations to the f64 point.
    let p = transform_point_f64(
        b_from_c,
        [p_in_c.x as f64, p_in_c.y as f64, p_in_c.z as f64],
    );
    let r = transform_point_f64(a_from_b, p);
    Point3::new(r[0] as f32, r[1] as f32, r[2] as f32)
}

fn transform_point_f64(a_from_b: &Isometry3<f32>, v: [f64; 3]) -> [f64; 3] {
    let q = a_from_b.rotation.quaternion();
    let (mut w, mut x, mut y, mut z) = (q.w as f64, q.i as f64, q.j as f64, q.k as f64);
    let n = libm::sqrt(w * w + x * x + y * y + z * z);
    if n > 0.0 && n.is_finite() {
        w /= n;
        x /= n;
        y /= n;
        z /= n;
    }
    let [vx, vy, vz] = v;
    let tx = 2.0 * (y * vz - z * vy);
    let ty = 2.0 * (z * vx - x * vz);
    let tz = 2.0 * (x * vy - y * vx);
    let t = &a_from_b.translation.vector;
    [
        vx + w * tx + (y * tz - z * ty) + t.x as f64,
        vy + w * ty + (z * tx - x * tz) + t.y as f64,
        vz + w * tz + (x * ty - y * tx) + t.z as f64,
    ]
}

/// Pinhole camera with OpenCV radial-tangential distortion (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    pub distortion: Distortion,
    /// Near-plane distance (optical z, metres): points with `z ≤ near` do not project.
    pub near: f32,
}

impl PinholeCamera {
    /// An undistorted camera with the default near plane; checks the intrinsics.
    pub fn new(
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        width: u32,
        height: u32,
    ) -> Result<PinholeCamera, CameraError> {
        let cam = PinholeCamera {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
            distortion: Distortion::NONE,
            near: DEFAULT_NEAR_M,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The same camera with distortion coefficients.
    pub fn with_distortion(mut self, distortion: Distortion) -> Result<PinholeCamera, CameraError> {
        self.distortion = distortion;
        self.validate()?;
        Ok(self)
    }

    /// The same camera with another near plane.
    pub fn with_near(mut self, near: f32) -> Result<PinholeCamera, CameraError> {
        self.near = near;
        self.validate()?;
        Ok(self)
    }

    /// Checks that the intrinsics are usable (fields are public, so a hand-built camera
    /// may not be). Every operation works on any values without panicking; an invalid
    /// camera just yields errors or meaningless numbers.
    pub fn validate(&self) -> Result<(), CameraError> {
        let ok = self.fx.is_finite()
            && self.fx > 0.0
            && self.fy.is_finite()
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.width > 0
            && self.height > 0
            && self.near.is_finite()
            && self.near > 0.0
            && self.distortion.is_finite();
        if ok {
            Ok(())
        } else {
            Err(CameraError::InvalidIntrinsics)
        }
    }

    /// The intrinsic matrix K as rows `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn k_matrix(&self) -> [[f32; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Projects a point in the camera optical frame.
    #[inline]
    pub fn project_in_camera(&self, p_in_camera: &Point3<f32>) -> Result<ImagePoint, CameraError> {
        let (x, y, z) = (p_in_camera.x, p_in_camera.y, p_in_camera.z);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(CameraError::NonFinite);
        }
        if !(z > self.near) {
            return Err(CameraError::BehindNearPlane);
        }
        let (xd, yd) = self.distortion.distort(x / z, y / z);
        let u = self.fx * xd + self.cx;
        let v = self.fy * yd + self.cy;
        if u.is_finite() && v.is_finite() {
            Ok(ImagePoint { u, v, depth: z })
        } else {
            Err(CameraError::NonFinite)
        }
    }

    /// Paper Eq. 1: `u = K · camera_from_base · base_from_world · p_in_world`.
    pub fn project(
        &self,
        camera_from_base: &Isometry3<f32>,
        base_from_world: &Isometry3<f32>,
        p_in_world: &Point3<f32>,
    ) -> Result<ImagePoint, CameraError> {
        self.project_in_camera(&transform_point_chain(
            camera_from_base,
            base_from_world,
            p_in_world,
        ))
    }

    /// Projects a world point with a precomposed `camera_from_world`.
    #[inline]
    pub fn project_world(
        &self,
        camera_from_world: &Isometry3<f32>,
        p_in_world: &Point3<f32>,
    ) -> Result<ImagePoint, CameraError> {
        self.project_in_camera(&transform_point(camera_from_world, p_in_world))
    }

    /// Normalised undistorted coordinates `(x/z, y/z)` of pixel `(u, v)`.
    pub fn normalized(&self, u: f32, v: f32) -> Result<(f32, f32), CameraError> {
        if !(u.is_finite() && v.is_finite()) {
            return Err(CameraError::NonFinite);
        }
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        if !(xd.is_finite() && yd.is_finite()) {
            return Err(CameraError::InvalidIntrinsics);
        }
        self.distortion.undistort(xd, yd)
    }

    /// The viewing ray of pixel `(u, v)` in the optical frame, scaled to `z = 1`.
    pub fn ray(&self, u: f32, v: f32) -> Result<Vector3<f32>, CameraError> {
        let (x, y) = self.normalized(u, v)?;
        Ok(Vector3::new(x, y, 1.0))
    }

    /// Paper Eq. 2 in the camera frame: the point at optical depth `depth` behind pixel
    /// `(u, v)` (`d · K⁻¹ · u`, after undistortion).
    pub fn unproject(&self, u: f32, v: f32, depth: f32) -> Result<Point3<f32>, CameraError> {
        if !(depth.is_finite() && depth > 0.0) {
            return Err(CameraError::InvalidDepth);
        }
        let r = self.ray(u, v)?;
        let p = Point3::new(r.x * depth, r.y * depth, depth);
        if p.coords.iter().all(|c| c.is_finite()) {
            Ok(p)
        } else {
            Err(CameraError::NonFinite)
        }
    }

    /// Paper Eq. 2: `x = world_from_base · base_from_camera · d · K⁻¹ · u`, with
    /// `world_from_camera = world_from_base · base_from_camera` precomposed.
    pub fn unproject_to_world(
        &self,
        world_from_camera: &Isometry3<f32>,
        u: f32,
        v: f32,
        depth: f32,
    ) -> Result<Point3<f32>, CameraError> {
        let p = transform_point(world_from_camera, &self.unproject(u, v, depth)?);
        if p.coords.iter().all(|c| c.is_finite()) {
            Ok(p)
        } else {
            Err(CameraError::NonFinite)
        }
    }

    /// Where the viewing ray of pixel `(u, v)` meets `plane_in_world` (e.g.
    /// [`Plane::ground`]) in front of the camera; returns the world point and its depth.
    pub fn pixel_to_plane(
        &self,
        world_from_camera: &Isometry3<f32>,
        u: f32,
        v: f32,
        plane_in_world: &Plane,
    ) -> Result<(Point3<f32>, f32), CameraError> {
        let ray_in_camera = self.ray(u, v)?;
        let origin = Point3::from(world_from_camera.translation.vector);
        let dir = world_from_camera.rotation * ray_in_camera;
        // t scales a z = 1 ray, so t is the optical depth.
        intersect_ray_plane(&origin, &dir, plane_in_world)
    }

    /// True when `(u, v)` lies on the image: `-0.5 ≤ u < width - 0.5` and likewise `v`.
    pub fn contains(&self, u: f32, v: f32) -> bool {
        u >= -0.5 && v >= -0.5 && u < self.width as f32 - 0.5 && v < self.height as f32 - 0.5
    }

    /// The integer pixel `(col, row)` whose area contains `(u, v)`, if on the image.
    pub fn pixel_index(&self, u: f32, v: f32) -> Option<(u32, u32)> {
        if !self.contains(u, v) {
            return None;
        }
        let col = libm::floorf(u + 0.5);
        let row = libm::floorf(v + 0.5);
        // contains() bounds both to [0, size).
        let (col, row) = (col as u32, row as u32);
        if col < self.width && row < self.height {
            Some((col, row))
        } else {
            None
        }
    }

    /// Bounds `[x_min, x_max, y_min, y_max]` of the normalised undistorted coordinates
    /// seen by the image (sampled along its border), widened by `margin` of their span.
    pub fn normalized_bounds(&self, margin: f32) -> Result<[f32; 4], CameraError> {
        self.validate()?;
        let w = self.width as f32 - 0.5;
        let h = self.height as f32 - 0.5;
        let mut b = [
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        const STEPS: u32 = 16;
        for i in 0..=STEPS {
            let s = i as f32 / STEPS as f32;
            let pts = [
                (-0.5 + s * (w + 0.5), -0.5),
                (-0.5 + s * (w + 0.5), h),
                (-0.5, -0.5 + s * (h + 0.5)),
                (w, -0.5 + s * (h + 0.5)),
            ];
            for (u, v) in pts {
                let (x, y) = self.normalized(u, v)?;
                b[0] = b[0].min(x);
                b[1] = b[1].max(x);
                b[2] = b[2].min(y);
                b[3] = b[3].max(y);
            }
        }
        let mx = (b[1] - b[0]) * margin;
        let my = (b[3] - b[2]) * margin;
        Ok([b[0] - mx, b[1] + mx, b[2] - my, b[3] + my])
    }

    /// The near plane and four side planes of a frustum slightly larger than the image
    /// ([`GUARD_MARGIN`]), in the optical frame. Clip 3-D polygons to it before
    /// projecting: everything inside projects sensibly even with strong distortion.
    pub fn guard_frustum(&self) -> Result<[ClipPlane; 5], CameraError> {
        let [x0, x1, y0, y1] = self.normalized_bounds(GUARD_MARGIN)?;
        Ok([
            ClipPlane::near(self.near),
            // x - x0 z ≥ 0
            ClipPlane {
                normal: Vector3::new(1.0, 0.0, -x0),
                offset: 0.0,
            },
            // x1 z - x ≥ 0
            ClipPlane {
                normal: Vector3::new(-1.0, 0.0, x1),
                offset: 0.0,
            },
            ClipPlane {
                normal: Vector3::new(0.0, 1.0, -y0),
                offset: 0.0,
            },
            ClipPlane {
                normal: Vector3::new(0.0, -1.0, y1),
                offset: 0.0,
            },
        ])
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn cam() -> PinholeCamera {
        PinholeCamera::new(500.0, 510.0, 320.0, 240.0, 640, 480)
            .unwrap()
            .with_distortion(Distortion::from_opencv([-0.28, 0.07, 1e-3, -5e-4, 0.0]))
            .unwrap()
    }

    #[test]
    fn unproject_project_round_trip() {
        let c = cam();
        for i in 0..40 {
            for j in 0..30 {
                let u = i as f32 * 16.0;
                let v = j as f32 * 16.0;
                let d = 0.5 + (i + j) as f32 * 0.3;
                let p = c.unproject(u, v, d).unwrap();
                assert!((p.z - d).abs() < 1e-5);
                let q = c.project_in_camera(&p).unwrap();
                assert!((q.u - u).abs() < 2e-3, "{u} {v} -> {q:?}");
                assert!((q.v - v).abs() < 2e-3, "{u} {v} -> {q:?}");
            }
        }
    }

    #[test]
    fn world_round_trip_and_eq1_composition() {
        let c = cam();
        let base_from_world = Isometry3::from_parts(
            Translation3::new(-3.0, 1.0, 0.2),
            UnitQuaternion::from_euler_angles(0.01, -0.02, 0.7),
        );
        // Optical frame looking forward from a base frame (x fwd, y left, z up).
        let camera_from_base = Isometry3::from_parts(
            Translation3::new(0.0, 1.2, 0.1),
            UnitQuaternion::from_euler_angles(
                -core::f32::consts::FRAC_PI_2,
                0.0,
                -core::f32::consts::FRAC_PI_2,
            ),
        );
        let camera_from_world = camera_from_base * base_from_world;
        let world_from_camera = camera_from_world.inverse();
        let p = c
            .unproject_to_world(&world_from_camera, 100.0, 300.0, 4.0)
            .unwrap();
        let q = c.project(&camera_from_base, &base_from_world, &p).unwrap();
        assert!(
            (q.u - 100.0).abs() < 2e-3 && (q.v - 300.0).abs() < 2e-3,
            "{q:?}"
        );
        assert!((q.depth - 4.0).abs() < 1e-4);
    }

    #[test]
    fn behind_and_nonfinite() {
        let c = cam();
        assert_eq!(
            c.project_in_camera(&Point3::new(0.0, 0.0, 0.0)),
            Err(CameraError::BehindNearPlane)
        );
        assert_eq!(
            c.project_in_camera(&Point3::new(0.0, 0.0, -5.0)),
            Err(CameraError::BehindNearPlane)
        );
        assert_eq!(
            c.project_in_camera(&Point3::new(f32::NAN, 0.0, 5.0)),
            Err(CameraError::NonFinite)
        );
        assert_eq!(c.unproject(10.0, 10.0, 0.0), Err(CameraError::InvalidDepth));
        assert_eq!(
            c.unproject(f32::INFINITY, 10.0, 1.0),
            Err(CameraError::NonFinite)
        );
        assert_eq!(
            PinholeCamera::new(0.0, 1.0, 0.0, 0.0, 10, 10),
            Err(CameraError::InvalidIntrinsics)
        );
    }

    #[test]
    fn ground_intersection() {
        let c = PinholeCamera::new(400.0, 400.0, 320.0, 240.0, 640, 480).unwrap();
        // Camera 1.5 m above ground, looking along world +x.
        let world_from_camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.5),
            UnitQuaternion::from_euler_angles(
                -core::f32::consts::FRAC_PI_2,
                0.0,
                -core::f32::consts::FRAC_PI_2,
            ),
        );
        // Pixel below the centre by 100 px: ray slope 0.25 down, hits ground at x = 6.
        let (p, depth) = c
            .pixel_to_plane(&world_from_camera, 320.0, 340.0, &Plane::ground(0.0))
            .unwrap();
        assert!(
            (p.x - 6.0).abs() < 1e-4 && p.y.abs() < 1e-4 && p.z.abs() < 1e-4,
            "{p:?}"
        );
        assert!((depth - 6.0).abs() < 1e-4);
        // Above the horizon: no intersection in front.
        assert_eq!(
            c.pixel_to_plane(&world_from_camera, 320.0, 100.0, &Plane::ground(0.0)),
            Err(CameraError::NoIntersection)
        );
        // Round trip through the projection.
        let q = c.project_world(&world_from_camera.inverse(), &p).unwrap();
        assert!((q.u - 320.0).abs() < 1e-3 && (q.v - 340.0).abs() < 1e-3);
        // A general plane, expressed in the camera frame by `transformed`.
        let plane_c = Plane::ground(0.0).transformed(&world_from_camera.inverse());
        let r = c.ray(320.0, 340.0).unwrap();
        let (pc, t) = intersect_ray_plane(&Point3::origin(), &r, &plane_c).unwrap();
        assert!((t - 6.0).abs() < 1e-4 && (pc.z - 6.0).abs() < 1e-4);
    }

    #[test]
    fn near_plane_clipping() {
        let a = Point3::new(0.0, 0.0, -1.0);
        let b = Point3::new(0.0, 1.0, 3.0);
        let (ca, cb) = clip_segment_near(&a, &b, 1.0).unwrap();
        assert!((ca.z - 1.0).abs() < 1e-6 && (ca.y - 0.5).abs() < 1e-6);
        assert_eq!(cb, b);
        assert!(clip_segment_near(&a, &Point3::new(1.0, 0.0, 0.5), 1.0).is_none());
        assert_eq!(clip_segment_near(&b, &b, 1.0), Some((b, b)));

        // A square straddling z = 1: half of it survives, as a quad.
        let sq = [
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 2.0),
            Point3::new(-1.0, 0.0, 2.0),
        ];
        let mut out: HVec<Point3<f32>, 8> = HVec::new();
        clip_polygon_near(&sq, 1.0, &mut out).unwrap();
        assert_eq!(out.len(), 4);
        assert!(out.iter().all(|p| p.z >= 1.0 - 1e-6));
        let area: f32 = (0..out.len())
            .map(|i| {
                let p = out[i];
                let q = out[(i + 1) % out.len()];
                p.x * q.z - q.x * p.z
            })
            .sum::<f32>()
            .abs()
            / 2.0;
        assert!((area - 2.0).abs() < 1e-5);
        // A triangle with one vertex behind becomes a quad; all behind becomes empty.
        let tri = [
            Point3::new(0.0, 0.0, -1.0),
            Point3::new(1.0, 0.0, 2.0),
            Point3::new(-1.0, 0.0, 2.0),
        ];
        clip_polygon_near(&tri, 1.0, &mut out).unwrap();
        assert_eq!(out.len(), 4);
        clip_polygon_near(&tri, 5.0, &mut out).unwrap();
        assert!(out.is_empty());
        // Too small an output buffer is an error, not a panic.
        let mut tiny: HVec<Point3<f32>, 3> = HVec::new();
        assert_eq!(
            clip_polygon_near(&tri, 1.0, &mut tiny),
            Err(CameraError::CapacityExceeded)
        );
        // Non-finite vertex.
        let bad = [Point3::new(f32::NAN, 0.0, 2.0), b];
        assert_eq!(
            clip_polygon_near(&bad, 1.0, &mut out),
            Err(CameraError::NonFinite)
        );
    }

    #[test]
    fn guard_frustum_contains_image() {
        let c = cam();
        let planes = c.guard_frustum().unwrap();
        for (u, v) in [
            (0.0, 0.0),
            (639.0, 0.0),
            (0.0, 479.0),
            (639.0, 479.0),
            (320.0, 240.0),
        ] {
            let p = c.unproject(u, v, 3.0).unwrap();
            assert!(planes.iter().all(|pl| pl.eval(&p) > 0.0), "{u} {v}");
        }
        let far_side = Point3::new(30.0, 0.0, 1.0);
        assert!(planes.iter().any(|pl| pl.eval(&far_side) < 0.0));
    }
}
