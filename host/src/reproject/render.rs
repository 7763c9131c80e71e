//! # CPU mesh renderer: the semantic mesh seen from one camera pose (labels + z-buffer)
//!
//! The reprojection stage (paper Step II) renders the map's [`SemanticMesh`] into every
//! camera image; each covered pixel gets the mesh's class there. This module renders one
//! frame on one core; the stage runs many frames in parallel (one [`RenderTarget`] per
//! thread, the [`RenderMesh`] shared read-only).
//!
//! ## Data layout ([`RenderMesh`])
//! The mesh is split into square chunks of the xy plane (default [`DEFAULT_CHUNK_M`]) by
//! triangle centroid. Each chunk owns a copy of the vertices its triangles use (boundary
//! vertices are duplicated), in structure-of-arrays f32 **relative to the chunk's own
//! origin**, which is kept in f64. World coordinates may be kilometres (f32 near 1 km
//! has 60 µm steps), but per frame we compose `camera_from_world · world_from_chunk` in
//! f64 and only then round to f32: every vertex is transformed with a small local
//! coordinate and a camera-relative translation, so the f32 error stays at the µm level.
//! Each chunk has a bounding box; a frame only touches the chunks whose box intersects
//! the guard frustum and lies within range.
//!
//! ## Per frame
//! 1. **Vertices** of a visible chunk are transformed to the optical frame (x right, y
//!    down, z forward), given an *outcode* (bit set per guard plane they are outside:
//!    near plane, four side planes of a frustum slightly larger than the undistorted
//!    image, plus a "beyond range" bit) and projected with the calibration's OpenCV
//!    distortion (`k1 k2 p1 p2 k3`, the same polynomial as
//!    [`CameraIntrinsics::project`]) to pixel coordinates in 1/256 px fixed point. This
//!    loop is branch-free structure-of-arrays code the compiler vectorises.
//! 2. **Triangles**: all three outcodes share a bit → outside (or entirely beyond range)
//!    → skipped. No guard bit at all (almost every triangle) → rasterised directly.
//!    Otherwise the triangle is clipped in camera space (Sutherland–Hodgman, against only
//!    the planes it crosses), the clipped polygon projected and fanned. Clipping against
//!    the near plane keeps triangles that cross it from "exploding"; clipping against
//!    the side planes keeps vertices far outside the view out of the distortion
//!    polynomial, which folds back beyond its radius of validity.
//!    Triangles large on screen are subdivided first (see *Approximation*).
//! 3. **Rasterisation**: integer edge functions on the 1/256 px grid with the top-left
//!    fill rule (a pixel is covered when its centre — integer coordinates, OpenCV
//!    convention — is inside), so triangles sharing an edge are watertight with no
//!    double coverage. Both orientations are drawn (no back-face culling): the ground is
//!    normally seen from above, but from a camera below a slope edge or beside a curb
//!    the mesh is seen from below, and its class is the same either way.
//! 4. **Depth** is the optical z, interpolated perspective-correctly (1/z is linear in
//!    screen space); the z-buffer keeps the nearest surface.
//! 5. **Label** = argmax of the perspective-correct barycentric interpolation of the
//!    vertices' class probabilities ([`LabelMode::Interpolated`]). When the three
//!    vertices share one argmax class the interpolation's argmax is that class
//!    (a convex combination keeps the winner), so such triangles — nearly all of them —
//!    take a constant label and only triangles on class boundaries interpolate per pixel:
//!    the exact rule costs almost nothing over "nearest vertex"
//!    ([`LabelMode::NearestVertex`], kept for comparison; see the bench).
//!
//! ## Approximation
//! Edges between the distorted vertices are drawn straight, whereas the true image of a
//! straight 3-D edge is slightly curved, and depth / barycentrics are interpolated
//! (1/z-linear) on the distorted screen positions, which is exact only without
//! distortion. Both errors grow with the square of a triangle's size on screen: the
//! largest deviation of a straight edge from the curved one (measured numerically) is
//! 0.002 px for an 8 px edge and 0.009 px for a 16 px edge with the default camera
//! (k1 = −0.05, k2 = 0.01, 320×240), 0.009 / 0.035 px with the test lens (k1 = −0.1).
//! The map's 0.2 m triangles span a few pixels from the robot's camera, but a camera close
//! to the surface sees triangles spanning most of the image, so with distortion a
//! triangle whose bounding box is wider or taller than [`SUBDIVIDE_PX`] (16 px) is split at
//! its camera-space edge midpoints (projected exactly) until it is not: the error stays
//! at the 16 px figures for any view. The reference test (exact per-pixel ray casting,
//! `scripts/reference/render_trimesh.py`) measures the rest: disagreement only on
//! silhouette and class edges.
//!
//! ## Range
//! A triangle is drawn whole when any of its vertices is within
//! [`RenderOptions::max_range_m`] (Euclidean distance from the camera centre); triangles
//! entirely beyond it are skipped.

// `!(x > 0.0)` is deliberate: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Vector3};
use trackletmapper_core::classes::NUM_CLASSES;

use crate::mesh::SemanticMesh;
use crate::recording::CameraIntrinsics;

/// Label of a pixel no mesh triangle covers.
pub const NO_LABEL: u8 = 255;

/// Default chunk edge length in metres (40 × 40 cells of 0.2 m per chunk).
pub const DEFAULT_CHUNK_M: f64 = 8.0;

/// Fixed-point subpixel resolution of the rasteriser (1/256 px).
const SUBPIXEL_BITS: u32 = 8;
const SUBPIXEL: f32 = (1u32 << SUBPIXEL_BITS) as f32;
/// Projected coordinates are clamped to ±2^24 subpixel units (±65536 px) so that edge
/// function products stay far inside i64.
const FIXED_LIMIT: f32 = 16_777_216.0;
/// Largest image side accepted (the same limit as `calibration.toml`).
const MAX_IMAGE_SIDE: u32 = 16_384;

const OUT_NEAR: u8 = 1;
const OUT_LEFT: u8 = 2;
const OUT_RIGHT: u8 = 4;
const OUT_TOP: u8 = 8;
const OUT_BOTTOM: u8 = 16;
const OUT_RANGE: u8 = 32;
/// Outcode bits that require clipping (the range bit only rejects).
const CLIP_MASK: u8 = OUT_NEAR | OUT_LEFT | OUT_RIGHT | OUT_TOP | OUT_BOTTOM;

/// How a covered pixel gets its class from the triangle's three vertices.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LabelMode {
    /// Argmax of the perspective-correct barycentric interpolation of the vertices'
    /// class probabilities (the default; exact argmax of the interpolated field).
    #[default]
    Interpolated,
    /// The argmax class of the vertex with the largest perspective-correct barycentric
    /// weight (the nearest vertex).
    NearestVertex,
}

/// Per-frame rendering options.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Near plane (optical z, metres); geometry in front of it is clipped away.
    pub near_m: f64,
    /// Triangles whose vertices are all farther than this from the camera centre
    /// (metres) are not drawn; `f64::INFINITY` draws everything.
    pub max_range_m: f64,
    /// Label rule; see [`LabelMode`].
    pub label_mode: LabelMode,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            near_m: 0.1,
            max_range_m: 50.0,
            label_mode: LabelMode::Interpolated,
        }
    }
}

/// Why a frame could not be rendered (the target is then cleared: nothing drawn).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum RenderError {
    #[error("camera_from_world: expected a finite rigid transform, found {found}")]
    NonFinitePose { found: String },
    #[error("camera intrinsics, field {field}: expected {expected}, found {found}")]
    InvalidCamera {
        field: &'static str,
        expected: &'static str,
        found: String,
    },
    #[error("render options, field {field}: expected {expected}, found {found}")]
    InvalidOption {
        field: &'static str,
        expected: &'static str,
        found: String,
    },
}

/// What one [`render`] call did (for logs and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Chunks that passed frustum and range culling.
    pub chunks_drawn: usize,
    /// Triangles that reached the rasteriser (after trivial rejection).
    pub triangles_drawn: usize,
    /// Of those, triangles that had to be clipped.
    pub triangles_clipped: usize,
    /// Pixels covered by the mesh.
    pub pixels_covered: usize,
}

/// One spatial chunk: vertices (SoA, f32 relative to `origin`) and local triangles.
#[derive(Clone, Debug)]
struct Chunk {
    origin: [f64; 3],
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    class: Vec<u8>,
    probabilities: Vec<[f32; NUM_CLASSES]>,
    faces: Vec<[u32; 3]>,
    box_min: [f32; 3],
    box_max: [f32; 3],
}

/// A render-ready copy of a [`SemanticMesh`], split into spatial chunks.
#[derive(Clone, Debug, Default)]
pub struct RenderMesh {
    chunks: Vec<Chunk>,
    chunk_m: f64,
    triangles: usize,
    skipped_faces: usize,
    max_chunk_vertices: usize,
}

fn argmax(p: &[f32; NUM_CLASSES]) -> u8 {
    let mut best = 0usize;
    for k in 1..NUM_CLASSES {
        if p[k] > p[best] {
            best = k;
        }
    }
    best as u8
}

impl RenderMesh {
    /// Splits `mesh` into square chunks of `chunk_m` metres (by triangle centroid).
    /// A non-finite or non-positive `chunk_m` falls back to [`DEFAULT_CHUNK_M`].
    /// Faces with an out-of-range index, a vertex without probabilities or a non-finite
    /// position are left out and counted ([`RenderMesh::skipped_faces`]); non-finite
    /// probabilities are read as 0.
    pub fn new(mesh: &SemanticMesh, chunk_m: f64) -> RenderMesh {
        let chunk_m = if chunk_m.is_finite() && chunk_m > 0.0 {
            chunk_m
        } else {
            DEFAULT_CHUNK_M
        };
        let n = mesh.positions.len().min(mesh.probabilities.len());
        let finite: Vec<bool> = mesh.positions[..n]
            .iter()
            .map(|p| p.iter().all(|c| c.is_finite()))
            .collect();
        let mut by_chunk: BTreeMap<(i64, i64), Vec<[u32; 3]>> = BTreeMap::new();
        let mut skipped_faces = 0usize;
        for face in &mesh.faces {
            if face
                .iter()
                .any(|&i| (i as usize) >= n || !finite[i as usize])
            {
                skipped_faces += 1;
                continue;
            }
            let p = face.map(|i| mesh.positions[i as usize]);
            let cx = (p[0][0] + p[1][0] + p[2][0]) / 3.0;
            let cy = (p[0][1] + p[1][1] + p[2][1]) / 3.0;
            // Saturating casts: any finite centroid maps to some chunk.
            let key = ((cx / chunk_m).floor() as i64, (cy / chunk_m).floor() as i64);
            by_chunk.entry(key).or_default().push(*face);
        }
        let mut local_of = vec![u32::MAX; n];
        let mut chunks = Vec::with_capacity(by_chunk.len());
        let mut triangles = 0usize;
        let mut max_chunk_vertices = 0usize;
        for faces in by_chunk.into_values() {
            let mut globals: Vec<u32> = faces.iter().flatten().copied().collect();
            globals.sort_unstable();
            globals.dedup();
            for (local, &g) in globals.iter().enumerate() {
                local_of[g as usize] = local as u32;
            }
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for &g in &globals {
                let p = mesh.positions[g as usize];
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            let origin = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
            let local = |g: u32, k: usize| (mesh.positions[g as usize][k] - origin[k]) as f32;
            let x: Vec<f32> = globals.iter().map(|&g| local(g, 0)).collect();
            let y: Vec<f32> = globals.iter().map(|&g| local(g, 1)).collect();
            let z: Vec<f32> = globals.iter().map(|&g| local(g, 2)).collect();
            let probabilities: Vec<[f32; NUM_CLASSES]> = globals
                .iter()
                .map(|&g| {
                    mesh.probabilities[g as usize].map(|v| if v.is_finite() { v } else { 0.0 })
                })
                .collect();
            let class = probabilities.iter().map(argmax).collect();
            let mut box_min = [f32::INFINITY; 3];
            let mut box_max = [f32::NEG_INFINITY; 3];
            for (k, axis) in [&x, &y, &z].into_iter().enumerate() {
                for &v in axis.iter() {
                    box_min[k] = box_min[k].min(v);
                    box_max[k] = box_max[k].max(v);
                }
            }
            let faces: Vec<[u32; 3]> = faces
                .iter()
                .map(|f| f.map(|g| local_of[g as usize]))
                .collect();
            for &g in &globals {
                local_of[g as usize] = u32::MAX;
            }
            triangles += faces.len();
            max_chunk_vertices = max_chunk_vertices.max(globals.len());
            chunks.push(Chunk {
                origin,
                x,
                y,
                z,
                class,
                probabilities,
                faces,
                box_min,
                box_max,
            });
        }
        RenderMesh {
            chunks,
            chunk_m,
            triangles,
            skipped_faces,
            max_chunk_vertices,
        }
    }

    /// Number of chunks.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Chunk edge length in metres.
    pub fn chunk_m(&self) -> f64 {
        self.chunk_m
    }

    /// Triangles kept.
    pub fn triangle_count(&self) -> usize {
        self.triangles
    }

    /// Faces of the input left out (bad index, missing probabilities, non-finite position).
    pub fn skipped_faces(&self) -> usize {
        self.skipped_faces
    }
}

/// The guard frustum in undistorted normalised coordinates (`x/z`, `y/z`): a box a
/// little larger than the preimage of the image under the distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Guard {
    x_min: f32,
    x_max: f32,
    y_min: f32,
    y_max: f32,
}

/// Per-thread scratch: projected vertices of the current chunk, the cached guard.
#[derive(Clone, Debug, Default)]
struct Scratch {
    guard_for: Option<(CameraIntrinsics, Guard)>,
    cx: Vec<f32>,
    cy: Vec<f32>,
    cz: Vec<f32>,
    sx: Vec<i32>,
    sy: Vec<i32>,
    w: Vec<f32>,
    code: Vec<u8>,
}

/// Reusable output of [`render`]: per-pixel label ([`NO_LABEL`] where no mesh) and optical
/// depth (`f32::INFINITY` where no mesh), row-major `width × height`.
#[derive(Clone, Debug, Default)]
pub struct RenderTarget {
    width: u32,
    height: u32,
    pub labels: Vec<u8>,
    pub depth: Vec<f32>,
    scratch: Scratch,
}

impl RenderTarget {
    /// An empty target; [`render`] sizes it to the camera.
    pub fn new() -> RenderTarget {
        RenderTarget::default()
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Label at pixel `(u, v)` (None outside the image).
    pub fn label(&self, u: u32, v: u32) -> Option<u8> {
        if u >= self.width || v >= self.height {
            return None;
        }
        self.labels
            .get(v as usize * self.width as usize + u as usize)
            .copied()
    }

    /// Sizes the buffers to `width × height` and clears them to "no mesh".
    fn clear(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        let n = width as usize * height as usize;
        self.labels.clear();
        self.labels.resize(n, NO_LABEL);
        self.depth.clear();
        self.depth.resize(n, f32::INFINITY);
    }
}

fn validate_camera(camera: &CameraIntrinsics) -> Result<(), RenderError> {
    let bad = |field, expected, found: String| RenderError::InvalidCamera {
        field,
        expected,
        found,
    };
    if camera.width == 0
        || camera.height == 0
        || camera.width > MAX_IMAGE_SIDE
        || camera.height > MAX_IMAGE_SIDE
    {
        return Err(bad(
            "width/height",
            "an image size between 1 and 16384",
            format!("{}x{}", camera.width, camera.height),
        ));
    }
    for (field, v) in [("fx", camera.fx), ("fy", camera.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(field, "a positive finite number", format!("{v}")));
        }
    }
    for (field, v) in [("cx", camera.cx), ("cy", camera.cy)] {
        if !v.is_finite() {
            return Err(bad(field, "a finite number", format!("{v}")));
        }
    }
    if camera.distortion.iter().any(|v| !v.is_finite()) {
        return Err(bad(
            "distortion",
            "five finite numbers [k1, k2, p1, p2, k3]",
            format!("{:?}", camera.distortion),
        ));
    }
    Ok(())
}

/// The guard box: undistort the image border (pixel edges at −0.5 and size − 0.5), take
/// the bounding box, widen it by 2 px and 2 %. Refuses a lens whose polynomial does not
/// map the box monotonically (radial term decreasing before the box corner) or does not
/// round-trip the border, since then straight-edge rasterisation would be meaningless.
fn guard_for(camera: &CameraIntrinsics) -> Result<Guard, RenderError> {
    const SAMPLES: u32 = 32;
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut worst_round_trip = 0.0f64;
    for i in 0..=SAMPLES {
        let s = f64::from(i) / f64::from(SAMPLES);
        let (u, v) = (-0.5 + s * w, -0.5 + s * h);
        for (pu, pv) in [(u, -0.5), (u, h - 0.5), (-0.5, v), (w - 0.5, v)] {
            let (x, y) = camera.unproject_normalised(pu, pv);
            let (xd, yd) = camera.distort(x, y);
            let (ru, rv) = (camera.fx * xd + camera.cx, camera.fy * yd + camera.cy);
            let err = (ru - pu).hypot(rv - pv);
            worst_round_trip = if err.is_finite() {
                worst_round_trip.max(err)
            } else {
                f64::INFINITY
            };
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
    }
    let not_invertible = |found: String| RenderError::InvalidCamera {
        field: "distortion",
        expected: "a lens model that is invertible over the image",
        found,
    };
    if !(worst_round_trip < 0.01) {
        return Err(not_invertible(format!(
            "undistorting the image border does not round-trip (error {worst_round_trip:.3} px)"
        )));
    }
    let margin = |extent: f64, f: f64| 2.0 / f + 0.02 * extent;
    let mx = margin(hi[0] - lo[0], camera.fx);
    let my = margin(hi[1] - lo[1], camera.fy);
    let guard = Guard {
        x_min: (lo[0] - mx) as f32,
        x_max: (hi[0] + mx) as f32,
        y_min: (lo[1] - my) as f32,
        y_max: (hi[1] + my) as f32,
    };
    // The radial factor r·(1 + k1 r² + k2 r⁴ + k3 r⁶) must increase up to the box corner.
    let [k1, k2, _, _, k3] = camera.distortion;
    let corner = f64::from(guard.x_min.abs().max(guard.x_max.abs()))
        .hypot(f64::from(guard.y_min.abs().max(guard.y_max.abs())));
    for i in 0..=256 {
        let r = corner * f64::from(i) / 256.0;
        let r2 = r * r;
        let slope = 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3));
        if !(slope > 0.0) {
            return Err(not_invertible(format!(
                "the radial distortion folds back at r = {r:.3} inside the view (corner r = {corner:.3})"
            )));
        }
    }
    Ok(guard)
}

/// Camera constants in f32 for the inner loops.
#[derive(Clone, Copy)]
struct Lens {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    k1: f32,
    k2: f32,
    p1: f32,
    p2: f32,
    k3: f32,
    /// Any distortion coefficient non-zero (then large triangles are subdivided).
    distorted: bool,
}

/// With distortion, a triangle spanning more than this many pixels (bounding box side) is
/// split at its camera-space edge midpoints before rasterising: the straight-edge and
/// screen-space interpolation error grows with the square of the size (≈ 0.01 px at 16 px
/// for the default camera).
pub const SUBDIVIDE_PX: i64 = 16;
/// Subdivision depth limit (a triangle becomes at most 4^5 = 1024 pieces).
const SUBDIVIDE_LEVELS: u32 = 5;

impl Lens {
    #[inline(always)]
    fn needs_subdivision(&self, v: &[ScreenVertex; 3]) -> bool {
        if !self.distorted {
            return false;
        }
        let extent = |a: i64, b: i64, c: i64| a.max(b).max(c) - a.min(b).min(c);
        let limit = SUBDIVIDE_PX << SUBPIXEL_BITS;
        extent(v[0].x, v[1].x, v[2].x) > limit || extent(v[0].y, v[1].y, v[2].y) > limit
    }

    /// Pixel coordinates (fixed point) and 1/z of a camera-frame point in front of the
    /// near plane.
    #[inline(always)]
    fn project(&self, x: f32, y: f32, z: f32) -> (i32, i32, f32) {
        let iz = 1.0 / z;
        let (xn, yn) = (x * iz, y * iz);
        let r2 = xn * xn + yn * yn;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xy2 = 2.0 * xn * yn;
        let xd = xn * radial + self.p1 * xy2 + self.p2 * (r2 + 2.0 * xn * xn);
        let yd = yn * radial + self.p1 * (r2 + 2.0 * yn * yn) + self.p2 * xy2;
        let u = (self.fx * xd + self.cx) * SUBPIXEL;
        let v = (self.fy * yd + self.cy) * SUBPIXEL;
        // Round to nearest; the clamp keeps edge products in range, `as` maps NaN to 0.
        let u = (u + 0.5).floor().clamp(-FIXED_LIMIT, FIXED_LIMIT) as i32;
        let v = (v + 0.5).floor().clamp(-FIXED_LIMIT, FIXED_LIMIT) as i32;
        (u, v, iz)
    }
}

/// A projected vertex: position in 1/256 px, 1/z.
#[derive(Clone, Copy, Debug)]
struct ScreenVertex {
    x: i64,
    y: i64,
    w: f32,
}

/// Where a triangle's pixels get their label.
#[derive(Clone, Copy)]
enum Label<'a> {
    Uniform(u8),
    Mixed([&'a [f32; NUM_CLASSES]; 3]),
}

struct Frame<'a> {
    labels: &'a mut [u8],
    depth: &'a mut [f32],
    width: i64,
    height: i64,
    mode: LabelMode,
    covered: usize,
}

#[inline(always)]
fn orient(a: &ScreenVertex, b: &ScreenVertex, px: i64, py: i64) -> i64 {
    (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x)
}

/// Top-left rule for the winding `orient(a, b, c) > 0` in y-down pixel coordinates:
/// left edges go up, top edges are horizontal and go right.
#[inline(always)]
fn fill_bias(a: &ScreenVertex, b: &ScreenVertex) -> i64 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    if dy < 0 || (dy == 0 && dx > 0) {
        0
    } else {
        -1
    }
}

impl Frame<'_> {
    /// Rasterises one triangle (either orientation) with depth test.
    #[inline(always)]
    fn triangle(&mut self, v: [ScreenVertex; 3], label: Label<'_>) {
        let [a, mut b, mut c] = v;
        let mut label = label;
        let mut area = orient(&a, &b, c.x, c.y);
        if area == 0 {
            return;
        }
        if area < 0 {
            std::mem::swap(&mut b, &mut c);
            if let Label::Mixed(p) = &mut label {
                p.swap(1, 2);
            }
            area = -area;
        }
        let s = SUBPIXEL_BITS;
        let one = 1i64 << s;
        // Pixels whose centre (integer coordinates) may be inside: ceil(min), floor(max).
        let x0 = ((a.x.min(b.x).min(c.x) + one - 1) >> s).max(0);
        let x1 = (a.x.max(b.x).max(c.x) >> s).min(self.width - 1);
        let y0 = ((a.y.min(b.y).min(c.y) + one - 1) >> s).max(0);
        let y1 = (a.y.max(b.y).max(c.y) >> s).min(self.height - 1);
        if x0 > x1 || y0 > y1 {
            return;
        }
        let (px, py) = (x0 << s, y0 << s);
        // Edge functions opposite a, b, c (unnormalised barycentrics), with fill bias.
        let mut row0 = orient(&b, &c, px, py) + fill_bias(&b, &c);
        let mut row1 = orient(&c, &a, px, py) + fill_bias(&c, &a);
        let mut row2 = orient(&a, &b, px, py) + fill_bias(&a, &b);
        let (dx0, dy0) = (-(c.y - b.y) << s, (c.x - b.x) << s);
        let (dx1, dy1) = (-(a.y - c.y) << s, (a.x - c.x) << s);
        let (dx2, dy2) = (-(b.y - a.y) << s, (b.x - a.x) << s);
        let inv_area = 1.0 / area as f32;
        let (wa, wb, wc) = (a.w * inv_area, b.w * inv_area, c.w * inv_area);
        let width = self.width as usize;
        for y in y0..=y1 {
            let (mut e0, mut e1, mut e2) = (row0, row1, row2);
            let row = y as usize * width;
            for x in x0..=x1 {
                if (e0 | e1 | e2) >= 0 {
                    let (f0, f1, f2) = (e0 as f32 * wa, e1 as f32 * wb, e2 as f32 * wc);
                    let w = f0 + f1 + f2;
                    let i = row + x as usize;
                    if w * self.depth[i] > 1.0 {
                        if self.depth[i] == f32::INFINITY {
                            self.covered += 1;
                        }
                        self.depth[i] = 1.0 / w;
                        self.labels[i] = match label {
                            Label::Uniform(l) => l,
                            Label::Mixed(p) => mixed_label(self.mode, p, [f0, f1, f2]),
                        };
                    }
                }
                e0 += dx0;
                e1 += dx1;
                e2 += dx2;
            }
            row0 += dy0;
            row1 += dy1;
            row2 += dy2;
        }
    }
}

impl Frame<'_> {
    /// Draws a camera-frame triangle in front of the near plane and inside the guard:
    /// projects it and rasterises it, or splits it into four at its edge midpoints (exact
    /// camera-space points, so the pieces follow the lens) while it is large on screen.
    fn camera_triangle(
        &mut self,
        lens: &Lens,
        near: f32,
        t: [ClipVertex; 3],
        uniform: Option<u8>,
        level: u32,
    ) {
        let screen = t.map(|v| {
            // Clipped vertices satisfy z ≥ near; guard against rounding anyway.
            let (x, y, w) = lens.project(v.p[0], v.p[1], v.p[2].max(near));
            ScreenVertex {
                x: i64::from(x),
                y: i64::from(y),
                w,
            }
        });
        if level < SUBDIVIDE_LEVELS && lens.needs_subdivision(&screen) {
            let mid = |a: &ClipVertex, b: &ClipVertex| ClipVertex {
                p: std::array::from_fn(|k| 0.5 * (a.p[k] + b.p[k])),
                prob: std::array::from_fn(|k| 0.5 * (a.prob[k] + b.prob[k])),
            };
            let [a, b, c] = &t;
            let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
            for piece in [[*a, ab, ca], [ab, *b, bc], [ca, bc, *c], [ab, bc, ca]] {
                self.camera_triangle(lens, near, piece, uniform, level + 1);
            }
            return;
        }
        let label = match uniform {
            Some(l) => Label::Uniform(l),
            None => Label::Mixed([&t[0].prob, &t[1].prob, &t[2].prob]),
        };
        self.triangle(screen, label);
    }
}

/// Label from perspective-correct (unnormalised, non-negative) barycentric weights.
#[inline(never)]
fn mixed_label(mode: LabelMode, p: [&[f32; NUM_CLASSES]; 3], f: [f32; 3]) -> u8 {
    match mode {
        LabelMode::Interpolated => {
            let mut mix = [0.0f32; NUM_CLASSES];
            for (k, m) in mix.iter_mut().enumerate() {
                *m = f[0] * p[0][k] + f[1] * p[1][k] + f[2] * p[2][k];
            }
            argmax(&mix)
        }
        LabelMode::NearestVertex => {
            let i = if f[0] >= f[1] && f[0] >= f[2] {
                0
            } else if f[1] >= f[2] {
                1
            } else {
                2
            };
            argmax(p[i])
        }
    }
}

/// A camera-frame polygon vertex carrying interpolated probabilities (clipping path).
#[derive(Clone, Copy, Debug, Default)]
struct ClipVertex {
    p: [f32; 3],
    prob: [f32; NUM_CLASSES],
}

/// Signed distance-like value of `p` against guard plane `bit` (≥ 0 inside).
#[inline(always)]
fn plane_value(bit: u8, p: &[f32; 3], g: &Guard, near: f32) -> f32 {
    match bit {
        OUT_NEAR => p[2] - near,
        OUT_LEFT => p[0] - g.x_min * p[2],
        OUT_RIGHT => g.x_max * p[2] - p[0],
        OUT_TOP => p[1] - g.y_min * p[2],
        _ => g.y_max * p[2] - p[1],
    }
}

/// Convex polygon capacity: a triangle clipped by five planes has at most 8 vertices.
const CLIP_CAPACITY: usize = 9;

/// Sutherland–Hodgman clip of `poly[..n]` against one plane into `out`; returns the count.
fn clip_plane(
    poly: &[ClipVertex],
    bit: u8,
    g: &Guard,
    near: f32,
    out: &mut [ClipVertex; CLIP_CAPACITY],
) -> usize {
    let mut m = 0usize;
    let n = poly.len();
    for i in 0..n {
        let cur = &poly[i];
        let next = &poly[(i + 1) % n];
        let dc = plane_value(bit, &cur.p, g, near);
        let dn = plane_value(bit, &next.p, g, near);
        if dc >= 0.0 && m < CLIP_CAPACITY {
            out[m] = *cur;
            m += 1;
        }
        if (dc >= 0.0) != (dn >= 0.0) && m < CLIP_CAPACITY {
            let t = dc / (dc - dn);
            let mut v = ClipVertex::default();
            for k in 0..3 {
                v.p[k] = cur.p[k] + t * (next.p[k] - cur.p[k]);
            }
            for k in 0..NUM_CLASSES {
                v.prob[k] = cur.prob[k] + t * (next.prob[k] - cur.prob[k]);
            }
            out[m] = v;
            m += 1;
        }
    }
    m
}

/// Renders `mesh` seen from `camera_from_world` into `target` (sized to the camera and
/// cleared first, so after an error nothing is drawn).
pub fn render(
    mesh: &RenderMesh,
    camera: &CameraIntrinsics,
    camera_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
    target: &mut RenderTarget,
) -> Result<RenderStats, RenderError> {
    validate_camera(camera)?;
    target.clear(camera.width, camera.height);
    if !(opts.near_m.is_finite() && opts.near_m > 0.0) {
        return Err(RenderError::InvalidOption {
            field: "near_m",
            expected: "a positive finite distance",
            found: format!("{}", opts.near_m),
        });
    }
    if !(opts.max_range_m > opts.near_m) {
        return Err(RenderError::InvalidOption {
            field: "max_range_m",
            expected: "a distance beyond near_m (or infinity)",
            found: format!("{}", opts.max_range_m),
        });
    }
    let q = camera_from_world.rotation.quaternion();
    let t = camera_from_world.translation.vector;
    let norm = q.norm();
    if !(t.iter().all(|v| v.is_finite()) && norm.is_finite() && (norm - 1.0).abs() < 1e-6) {
        return Err(RenderError::NonFinitePose {
            found: format!(
                "translation {:?}, rotation xyzw {:?}",
                [t.x, t.y, t.z],
                [q.i, q.j, q.k, q.w]
            ),
        });
    }
    let guard = match &target.scratch.guard_for {
        Some((c, g)) if c == camera => *g,
        _ => {
            let g = guard_for(camera)?;
            target.scratch.guard_for = Some((camera.clone(), g));
            g
        }
    };
    let [k1, k2, p1, p2, k3] = camera.distortion.map(|v| v as f32);
    let lens = Lens {
        fx: camera.fx as f32,
        fy: camera.fy as f32,
        cx: camera.cx as f32,
        cy: camera.cy as f32,
        k1,
        k2,
        p1,
        p2,
        k3,
        distorted: camera.distortion.iter().any(|&c| c != 0.0),
    };
    let near = opts.near_m as f32;
    let range2 = if opts.max_range_m.is_finite() {
        (opts.max_range_m * opts.max_range_m) as f32
    } else {
        f32::INFINITY
    };
    let rotation = camera_from_world.rotation.to_rotation_matrix();
    let r64 = rotation.matrix();
    let r: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| r64[(i, j)] as f32));

    let scratch = &mut target.scratch;
    let cap = mesh.max_chunk_vertices;
    for buf in [
        &mut scratch.cx,
        &mut scratch.cy,
        &mut scratch.cz,
        &mut scratch.w,
    ] {
        buf.resize(cap, 0.0);
    }
    scratch.sx.resize(cap, 0);
    scratch.sy.resize(cap, 0);
    scratch.code.resize(cap, 0);
    let mut frame = Frame {
        labels: &mut target.labels,
        depth: &mut target.depth,
        width: i64::from(camera.width),
        height: i64::from(camera.height),
        mode: opts.label_mode,
        covered: 0,
    };
    let mut stats = RenderStats::default();
    let outcode = |x: f32, y: f32, z: f32| -> u8 {
        let mut c = 0u8;
        c |= u8::from(!(z >= near)) * OUT_NEAR;
        c |= u8::from(x < guard.x_min * z) * OUT_LEFT;
        c |= u8::from(x > guard.x_max * z) * OUT_RIGHT;
        c |= u8::from(y < guard.y_min * z) * OUT_TOP;
        c |= u8::from(y > guard.y_max * z) * OUT_BOTTOM;
        c |= u8::from(!(x * x + y * y + z * z <= range2)) * OUT_RANGE;
        c
    };

    for chunk in &mesh.chunks {
        // camera_from_chunk in f64, then f32: small local coordinates, camera-relative
        // translation.
        let o = Vector3::new(chunk.origin[0], chunk.origin[1], chunk.origin[2]);
        let tc = rotation * o + t;
        let tc = [tc.x as f32, tc.y as f32, tc.z as f32];
        let to_camera = |p: [f32; 3]| -> [f32; 3] {
            std::array::from_fn(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + tc[i])
        };
        // Range: distance from the camera centre to the box (in chunk coordinates).
        let centre = {
            let c = rotation.inverse() * (-(rotation * o + t));
            [c.x as f32, c.y as f32, c.z as f32]
        };
        let gap2: f32 = centre
            .iter()
            .zip(chunk.box_min.iter().zip(&chunk.box_max))
            .map(|(c, (lo, hi))| {
                let d = (lo - c).max(c - hi).max(0.0);
                d * d
            })
            .sum();
        if !(gap2 <= range2) {
            continue;
        }
        // Frustum: all eight corners outside one guard plane.
        let mut all_out = CLIP_MASK;
        for corner in 0..8u8 {
            let p = std::array::from_fn(|k| {
                if corner & (1 << k) == 0 {
                    chunk.box_min[k]
                } else {
                    chunk.box_max[k]
                }
            });
            let [x, y, z] = to_camera(p);
            all_out &= outcode(x, y, z);
        }
        if all_out & CLIP_MASK != 0 {
            continue;
        }
        stats.chunks_drawn += 1;

        // Vertex pass (branch-free; vectorises).
        let n = chunk.x.len();
        let (lx, ly, lz) = (&chunk.x[..n], &chunk.y[..n], &chunk.z[..n]);
        let (ox, oy, oz) = (
            &mut scratch.cx[..n],
            &mut scratch.cy[..n],
            &mut scratch.cz[..n],
        );
        let (sx, sy, sw, code) = (
            &mut scratch.sx[..n],
            &mut scratch.sy[..n],
            &mut scratch.w[..n],
            &mut scratch.code[..n],
        );
        for i in 0..n {
            let [x, y, z] = to_camera([lx[i], ly[i], lz[i]]);
            ox[i] = x;
            oy[i] = y;
            oz[i] = z;
            code[i] = outcode(x, y, z);
            let (u, v, w) = lens.project(x, y, z);
            sx[i] = u;
            sy[i] = v;
            sw[i] = w;
        }

        // Triangle pass.
        for face in &chunk.faces {
            let [ia, ib, ic] = face.map(|i| i as usize);
            let (ca, cb, cc) = (code[ia], code[ib], code[ic]);
            if ca & cb & cc != 0 {
                continue;
            }
            stats.triangles_drawn += 1;
            let (la, lb, lc) = (chunk.class[ia], chunk.class[ib], chunk.class[ic]);
            let uniform = la == lb && lb == lc;
            let crossed = (ca | cb | cc) & CLIP_MASK;
            if crossed == 0 {
                let vertex = |i: usize| ScreenVertex {
                    x: i64::from(sx[i]),
                    y: i64::from(sy[i]),
                    w: sw[i],
                };
                let screen = [vertex(ia), vertex(ib), vertex(ic)];
                if !lens.needs_subdivision(&screen) {
                    let label = if uniform {
                        Label::Uniform(la)
                    } else {
                        Label::Mixed([
                            &chunk.probabilities[ia],
                            &chunk.probabilities[ib],
                            &chunk.probabilities[ic],
                        ])
                    };
                    frame.triangle(screen, label);
                    continue;
                }
            } else {
                stats.triangles_clipped += 1;
            }
            // General path: clip against the planes some vertex is outside of, then draw
            // the pieces, subdivided where they are large on screen.
            let clip_vertex = |i: usize| ClipVertex {
                p: [ox[i], oy[i], oz[i]],
                prob: chunk.probabilities[i],
            };
            let mut poly = [ClipVertex::default(); CLIP_CAPACITY];
            let mut other = [ClipVertex::default(); CLIP_CAPACITY];
            poly[0] = clip_vertex(ia);
            poly[1] = clip_vertex(ib);
            poly[2] = clip_vertex(ic);
            let mut len = 3usize;
            for bit in [OUT_NEAR, OUT_LEFT, OUT_RIGHT, OUT_TOP, OUT_BOTTOM] {
                if crossed & bit == 0 || len == 0 {
                    continue;
                }
                len = clip_plane(&poly[..len], bit, &guard, near, &mut other);
                std::mem::swap(&mut poly, &mut other);
            }
            if len < 3 {
                continue;
            }
            let uniform_label = uniform.then_some(la);
            for k in 1..len - 1 {
                frame.camera_triangle(
                    &lens,
                    near,
                    [poly[0], poly[k], poly[k + 1]],
                    uniform_label,
                    0,
                );
            }
        }
    }
    stats.pixels_covered = frame.covered;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        }
    }

    fn mesh_of(triangles: &[([[f64; 3]; 3], usize)]) -> SemanticMesh {
        SemanticMesh::from_triangles(triangles)
    }

    fn draw(mesh: &SemanticMesh, pose: &Isometry3<f64>) -> (RenderTarget, RenderStats) {
        let rm = RenderMesh::new(mesh, 8.0);
        let mut target = RenderTarget::new();
        let stats = render(&rm, &camera(), pose, &RenderOptions::default(), &mut target).unwrap();
        (target, stats)
    }

    #[test]
    fn pixel_centres_follow_the_top_left_rule() {
        // A square covering pixel centres 10..=19 × 10..=19 exactly on its edges at
        // 9.5/19.5 would be ambiguous; put the edges on the centres instead: the left and
        // top edges (x = 10, y = 10) are in, right and bottom (x = 20, y = 20) are out.
        let z = 2.0;
        let to3 = |u: f64, v: f64| [(u - 31.5) / 50.0 * z, (v - 23.5) / 50.0 * z, z];
        let a = to3(10.0, 10.0);
        let b = to3(20.0, 10.0);
        let c = to3(20.0, 20.0);
        let d = to3(10.0, 20.0);
        let mesh = mesh_of(&[([a, b, c], 1), ([a, c, d], 1)]);
        let (t, stats) = draw(&mesh, &Isometry3::identity());
        assert_eq!(stats.pixels_covered, 100);
        for v in 0..48 {
            for u in 0..64 {
                let inside = (10..20).contains(&u) && (10..20).contains(&v);
                assert_eq!(t.label(u, v) == Some(1), inside, "pixel {u},{v}");
            }
        }
        let i = 15 * 64 + 15;
        assert!((t.depth[i] - 2.0).abs() < 1e-5);
    }

    #[test]
    fn range_skips_triangles_entirely_beyond_it() {
        let far = mesh_of(&[([[-5.0, -5.0, 60.0], [5.0, -5.0, 60.0], [0.0, 5.0, 60.0]], 2)]);
        let (t, _) = draw(&far, &Isometry3::identity());
        assert!(t.labels.iter().all(|&l| l == NO_LABEL));
        let near = mesh_of(&[([[-5.0, -5.0, 40.0], [5.0, -5.0, 40.0], [0.0, 5.0, 40.0]], 2)]);
        let (t, _) = draw(&near, &Isometry3::identity());
        assert!(t.labels.contains(&2));
    }

    #[test]
    fn far_from_origin_is_as_precise_as_near_it() {
        // The same scene 3 km away from the world origin renders identically.
        let tri = [[-1.0, -0.5, 3.0], [1.0, -0.4, 3.5], [0.1, 0.8, 2.5]];
        let mesh = mesh_of(&[(tri, 3)]);
        let (a, _) = draw(&mesh, &Isometry3::identity());
        let offset = [3000.0, -2000.0, 150.0];
        let moved: Vec<[f64; 3]> = tri
            .iter()
            .map(|p| [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]])
            .collect();
        let mesh = mesh_of(&[([moved[0], moved[1], moved[2]], 3)]);
        let pose = Isometry3::from_parts(
            Translation3::new(-offset[0], -offset[1], -offset[2]),
            UnitQuaternion::identity(),
        );
        let (b, _) = draw(&mesh, &pose);
        assert_eq!(a.labels, b.labels);
        for (da, db) in a.depth.iter().zip(&b.depth) {
            assert!(da == db || (da - db).abs() < 1e-5 * da);
        }
    }
}
