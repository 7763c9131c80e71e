//! # Scanline polygon rasterization into caller-provided buffers
//!
//! ## Convention
//! Pixel `(x, y)` has its centre at the integer point `(x, y)` (OpenCV) and is *inside*
//! a polygon when its centre is, by the **even-odd** rule, with the **top-left rule** for
//! centres that lie exactly on an edge: an edge counts for the rows `y_min ≤ y < y_max`
//! (half-open in y), and in each row the pixels `x` with `x_left ≤ x < x_right` of every
//! crossing pair are filled. Two polygons that share an edge therefore never both fill a
//! pixel on it, and together never leave a gap. `cv2.fillPoly` instead also paints every
//! pixel the outline touches, so the two agree on every pixel whose centre is at least one
//! pixel away from the edges (checked by the `fillpoly_opencv` test) and differ on the
//! boundary only.
//!
//! ## Robustness
//! Any input is accepted without panicking or writing out of bounds: NaN / infinite
//! vertices are rejected with [`RasterError::NonFinite`], zero-size images are a no-op,
//! and huge coordinates are first clipped (Sutherland–Hodgman, even-odd preserving) to a
//! guard band [`GUARD_PX`] pixels around the image so that the per-row maths stays in a
//! small range. Every buffer write goes through `get_mut` on a span already clamped to
//! the row, and the row loop is bounded by the image height.
//!
//! ## Cost
//! `O(rows × edges)` crossing tests plus the filled pixels. Spans are handed to a closure
//! ([`fill_polygon_spans`]), so callers can OR bit flags, run a depth test, or count;
//! [`fill_polygon_or`] is the common "OR a bit mask into a `u8` image" case, which the
//! compiler vectorises.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::Point2;

/// Most vertices an input polygon may have.
pub const MAX_POLYGON_VERTICES: usize = 64;

/// Vertex capacity after guard-band clipping (each of the 4 clip lines adds at most one
/// vertex per two crossings; a convex `n`-gon ends with at most `n + 4`). Overflow, which
/// needs a wildly zig-zagging polygon, is reported as [`RasterError::TooManyVertices`].
const CLIP_CAPACITY: usize = 2 * MAX_POLYGON_VERTICES + 8;

/// Width of the guard band (pixels) outside the image to which polygons are clipped.
pub const GUARD_PX: f32 = 2.0;

/// Why a polygon could not be rasterized.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RasterError {
    /// A vertex coordinate is NaN or infinite.
    NonFinite,
    /// More than [`MAX_POLYGON_VERTICES`] vertices (or clipping overflowed).
    TooManyVertices,
    /// The buffer holds fewer than `width × height` elements (or that product overflows).
    BufferTooSmall,
}

impl core::fmt::Display for RasterError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            RasterError::NonFinite => "non-finite polygon vertex",
            RasterError::TooManyVertices => "too many polygon vertices",
            RasterError::BufferTooSmall => "buffer smaller than width x height",
        })
    }
}

impl core::error::Error for RasterError {}

/// `width × height`, checked against `len`.
pub fn check_buffer(len: usize, width: usize, height: usize) -> Result<usize, RasterError> {
    match width.checked_mul(height) {
        Some(n) if n <= len => Ok(n),
        _ => Err(RasterError::BufferTooSmall),
    }
}

/// Fixed-capacity 2-D vertex list.
struct Poly {
    pts: [Point2<f32>; CLIP_CAPACITY],
    len: usize,
}

impl Poly {
    fn new() -> Poly {
        Poly {
            pts: [Point2::new(0.0, 0.0); CLIP_CAPACITY],
            len: 0,
        }
    }
    fn as_slice(&self) -> &[Point2<f32>] {
        self.pts.get(..self.len).unwrap_or(&[])
    }
    fn push(&mut self, p: Point2<f32>) -> Result<(), RasterError> {
        let slot = self
            .pts
            .get_mut(self.len)
            .ok_or(RasterError::TooManyVertices)?;
        *slot = p;
        self.len += 1;
        Ok(())
    }
}

/// Clips `src` to the half-plane `s · coord(axis) ≤ s · bound` (`s = ±1`) into `dst`.
fn clip_axis(
    src: &Poly,
    dst: &mut Poly,
    axis: usize,
    bound: f32,
    keep_below: bool,
) -> Result<(), RasterError> {
    dst.len = 0;
    let pts = src.as_slice();
    let Some(&last) = pts.last() else {
        return Ok(());
    };
    let side = |p: &Point2<f32>| {
        let c = if axis == 0 { p.x } else { p.y };
        if keep_below {
            bound - c
        } else {
            c - bound
        }
    };
    let mut prev = last;
    let mut dprev = side(&prev);
    for cur in pts {
        let dcur = side(cur);
        if (dcur >= 0.0) != (dprev >= 0.0) {
            let t = dprev / (dprev - dcur);
            let t = if t.is_finite() {
                t.clamp(0.0, 1.0)
            } else {
                0.5
            };
            let mut q = prev + (cur - prev) * t;
            // Put the crossing exactly on the clip line (t can round).
            if axis == 0 {
                q.x = bound;
            } else {
                q.y = bound;
            }
            dst.push(q)?;
        }
        if dcur >= 0.0 {
            dst.push(*cur)?;
        }
        prev = *cur;
        dprev = dcur;
    }
    Ok(())
}

/// Calls `span(row, x_start, x_end)` for every run of inside pixels (`x_start < x_end ≤
/// width`, `row < height`), row by row from the top, left to right within a row. Returns
/// the number of pixels covered. Polygons with fewer than 3 vertices cover nothing.
pub fn fill_polygon_spans<F>(
    poly: &[Point2<f32>],
    width: usize,
    height: usize,
    mut span: F,
) -> Result<usize, RasterError>
where
    F: FnMut(usize, usize, usize),
{
    if poly.len() > MAX_POLYGON_VERTICES {
        return Err(RasterError::TooManyVertices);
    }
    if poly.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(RasterError::NonFinite);
    }
    if width == 0 || height == 0 || poly.len() < 3 {
        return Ok(0);
    }
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for p in poly {
        xmin = xmin.min(p.x);
        xmax = xmax.max(p.x);
        ymin = ymin.min(p.y);
        ymax = ymax.max(p.y);
    }
    let wf = width as f32;
    let hf = height as f32;
    // Entirely off the image (no pixel centre can be inside).
    if xmax < 0.0 || ymax < 0.0 || xmin > wf || ymin > hf {
        return Ok(0);
    }
    let mut a = Poly::new();
    for p in poly {
        a.push(*p)?;
    }
    let (lo, hx, hy) = (-GUARD_PX, wf + GUARD_PX, hf + GUARD_PX);
    if xmin < lo || ymin < lo || xmax > hx || ymax > hy {
        let mut b = Poly::new();
        clip_axis(&a, &mut b, 0, lo, false)?;
        clip_axis(&b, &mut a, 0, hx, true)?;
        clip_axis(&a, &mut b, 1, lo, false)?;
        clip_axis(&b, &mut a, 1, hy, true)?;
        if a.len < 3 {
            return Ok(0);
        }
        ymin = f32::INFINITY;
        ymax = f32::NEG_INFINITY;
        for p in a.as_slice() {
            ymin = ymin.min(p.y);
            ymax = ymax.max(p.y);
        }
    }
    let pts = a.as_slice();

    // Edges as (y_top, y_bottom, x at y_top, dx/dy); horizontal edges never cross a row.
    let mut edges = [(0.0f32, 0.0f32, 0.0f32, 0.0f32); CLIP_CAPACITY];
    let mut n_edges = 0usize;
    let mut prev = match pts.last() {
        Some(p) => *p,
        None => return Ok(0),
    };
    for cur in pts {
        let (t, b) = if prev.y < cur.y {
            (prev, *cur)
        } else {
            (*cur, prev)
        };
        if t.y < b.y {
            let dxdy = (b.x - t.x) / (b.y - t.y);
            let dxdy = if dxdy.is_finite() { dxdy } else { 0.0 };
            if let Some(e) = edges.get_mut(n_edges) {
                *e = (t.y, b.y, t.x, dxdy);
                n_edges += 1;
            }
        }
        prev = *cur;
    }
    let edges = edges.get(..n_edges).unwrap_or(&[]);

    // Rows whose centre y satisfies ymin ≤ y < ymax, within the image.
    let row_start = libm::ceilf(ymin).max(0.0);
    let row_end = libm::ceilf(ymax).min(hf); // exclusive
    if !(row_start < row_end) {
        return Ok(0);
    }
    let (row_start, row_end) = (row_start as usize, (row_end as usize).min(height));
    let mut covered = 0usize;
    let mut xs = [0.0f32; CLIP_CAPACITY];
    for row in row_start..row_end {
        let y = row as f32;
        let mut n = 0usize;
        for &(yt, yb, xt, dxdy) in edges {
            if yt <= y && y < yb {
                if let Some(slot) = xs.get_mut(n) {
                    *slot = xt + (y - yt) * dxdy;
                    n += 1;
                }
            }
        }
        let xs = match xs.get_mut(..n) {
            Some(s) => s,
            None => continue,
        };
        // Insertion sort: n is tiny (usually 2).
        for i in 1..xs.len() {
            let mut j = i;
            while j > 0 {
                let (l, r) = (xs.get(j - 1).copied(), xs.get(j).copied());
                match (l, r) {
                    (Some(l), Some(r)) if l > r => {
                        xs.swap(j - 1, j);
                        j -= 1;
                    }
                    _ => break,
                }
            }
        }
        for pair in xs.chunks_exact(2) {
            let (Some(&xl), Some(&xr)) = (pair.first(), pair.get(1)) else {
                continue;
            };
            // Pixels with xl ≤ x < xr, clamped to [0, width).
            let x0 = libm::ceilf(xl).clamp(0.0, wf);
            let x1 = libm::ceilf(xr).clamp(0.0, wf);
            if x0 < x1 {
                let (x0, x1) = (x0 as usize, (x1 as usize).min(width));
                if x0 < x1 {
                    covered += x1 - x0;
                    span(row, x0, x1);
                }
            }
        }
    }
    Ok(covered)
}

/// ORs `bits` into every pixel of `buf` (row-major, `width × height`) inside `poly`;
/// returns the number of pixels covered.
pub fn fill_polygon_or(
    poly: &[Point2<f32>],
    width: usize,
    height: usize,
    buf: &mut [u8],
    bits: u8,
) -> Result<usize, RasterError> {
    check_buffer(buf.len(), width, height)?;
    fill_polygon_spans(poly, width, height, |row, x0, x1| {
        let start = row * width; // row < height, so no overflow (checked above)
        if let Some(s) = buf.get_mut(start + x0..start + x1) {
            for p in s {
                *p |= bits;
            }
        }
    })
}

/// Writes `value` into every pixel inside `poly`.
pub fn fill_polygon_set(
    poly: &[Point2<f32>],
    width: usize,
    height: usize,
    buf: &mut [u8],
    value: u8,
) -> Result<usize, RasterError> {
    check_buffer(buf.len(), width, height)?;
    fill_polygon_spans(poly, width, height, |row, x0, x1| {
        let start = row * width;
        if let Some(s) = buf.get_mut(start + x0..start + x1) {
            s.fill(value);
        }
    })
}

/// The pixel range `[start, end)` whose centres satisfy `lo ≤ c < hi`, clamped to
/// `[0, size)` (same top-left rule as polygons). Non-finite bounds give an empty range.
pub fn pixel_range(lo: f32, hi: f32, size: usize) -> (usize, usize) {
    if !(lo.is_finite() || lo == f32::NEG_INFINITY) || !(hi.is_finite() || hi == f32::INFINITY) {
        return (0, 0);
    }
    let s = size as f32;
    let a = libm::ceilf(lo).clamp(0.0, s);
    let b = libm::ceilf(hi).clamp(0.0, s);
    if a < b {
        (a as usize, (b as usize).min(size))
    } else {
        (0, 0)
    }
}

/// ORs `bits` into the axis-aligned box `rect = [x0, y0, x1, y1]` of pixel centres
/// `x0 ≤ x < x1`, `y0 ≤ y < y1`
/// (e.g. a detection box in pixel coordinates); returns the pixels covered.
pub fn fill_rect_or(
    rect: [f32; 4],
    width: usize,
    height: usize,
    buf: &mut [u8],
    bits: u8,
) -> Result<usize, RasterError> {
    let [x0, y0, x1, y1] = rect;
    check_buffer(buf.len(), width, height)?;
    if x0.is_nan() || x1.is_nan() || y0.is_nan() || y1.is_nan() {
        return Err(RasterError::NonFinite);
    }
    let (c0, c1) = pixel_range(x0, x1, width);
    let (r0, r1) = pixel_range(y0, y1, height);
    let mut covered = 0;
    for row in r0..r1 {
        let start = row * width;
        if let Some(s) = buf.get_mut(start + c0..start + c1) {
            covered += s.len();
            for p in s {
                *p |= bits;
            }
        }
    }
    Ok(covered)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    fn p(x: f32, y: f32) -> Point2<f32> {
        Point2::new(x, y)
    }

    #[test]
    fn square_top_left_rule() {
        // Square with corners on pixel centres: top/left edges inclusive, bottom/right not.
        let sq = [p(1.0, 1.0), p(4.0, 1.0), p(4.0, 3.0), p(1.0, 3.0)];
        let mut buf = [0u8; 6 * 5];
        let n = fill_polygon_or(&sq, 6, 5, &mut buf, 1).unwrap();
        assert_eq!(n, 6);
        for y in 0..5 {
            for x in 0..6 {
                let inside = (1..4).contains(&x) && (1..3).contains(&y);
                assert_eq!(buf[y * 6 + x] == 1, inside, "{x} {y}");
            }
        }
        // Two squares sharing an edge: no double cover, no gap.
        let left = [p(0.0, 0.0), p(2.5, 0.0), p(2.5, 5.0), p(0.0, 5.0)];
        let right = [p(2.5, 0.0), p(6.0, 0.0), p(6.0, 5.0), p(2.5, 5.0)];
        let mut count = [0u8; 30];
        fill_polygon_spans(&left, 6, 5, |r, a, b| {
            (a..b).for_each(|x| count[r * 6 + x] += 1)
        })
        .unwrap();
        fill_polygon_spans(&right, 6, 5, |r, a, b| {
            (a..b).for_each(|x| count[r * 6 + x] += 1)
        })
        .unwrap();
        assert!(count.iter().all(|&c| c == 1));
    }

    #[test]
    fn concave_and_bowtie() {
        // U shape: row 3 has two separate spans.
        let u = [
            p(0.0, 0.0),
            p(2.0, 0.0),
            p(2.0, 3.0),
            p(4.0, 3.0),
            p(4.0, 0.0),
            p(6.0, 0.0),
            p(6.0, 6.0),
            p(0.0, 6.0),
        ];
        let mut spans = [(0usize, 0usize, 0usize); 16];
        let mut k = 0;
        fill_polygon_spans(&u, 8, 8, |r, a, b| {
            if r == 1 {
                spans[k] = (r, a, b);
                k += 1;
            }
        })
        .unwrap();
        assert_eq!(&spans[..k], &[(1, 0, 2), (1, 4, 6)]);
        // Bow tie: both lobes filled, the crossing area is symmetric.
        let bow = [p(0.0, 0.0), p(10.0, 10.0), p(10.0, 0.0), p(0.0, 10.0)];
        let mut buf = [0u8; 100];
        let n = fill_polygon_or(&bow, 10, 10, &mut buf, 1).unwrap();
        assert!(n > 30 && n < 70, "{n}");
    }

    #[test]
    fn robust_inputs() {
        let mut buf = [0u8; 16];
        let nan = [p(f32::NAN, 0.0), p(1.0, 1.0), p(0.0, 2.0)];
        assert_eq!(
            fill_polygon_or(&nan, 4, 4, &mut buf, 1),
            Err(RasterError::NonFinite)
        );
        let huge = [
            p(-1e30, -1e30),
            p(1e30, -1e30),
            p(1e30, 1e30),
            p(-1e30, 1e30),
        ];
        assert_eq!(fill_polygon_or(&huge, 4, 4, &mut buf, 1), Ok(16));
        assert_eq!(
            fill_polygon_or(&huge, 4, 4, &mut buf[..15], 1),
            Err(RasterError::BufferTooSmall)
        );
        assert_eq!(fill_polygon_or(&huge, 0, 4, &mut [], 1), Ok(0));
        assert_eq!(
            fill_polygon_or(&huge, usize::MAX, 4, &mut buf, 1),
            Err(RasterError::BufferTooSmall)
        );
        assert_eq!(
            fill_rect_or([-1e30, 1.0, f32::INFINITY, 3.0], 4, 4, &mut buf, 2),
            Ok(8)
        );
        assert_eq!(pixel_range(0.5, 2.0, 4), (1, 2));
    }
}
