//! `raster::fill_polygon_or` / `fill_polygon_spans` / `fill_rect_or` on arbitrary
//! polygons (NaN, huge, too many vertices) and image sizes.
//!
//! Properties: the bytes after `width × height` (a guard region) are untouched; every
//! pixel holds 0 or exactly the OR-ed bits; the returned count equals the pixels set and
//! the sum of the spans; spans lie inside the image, row by row, left to right, disjoint;
//! errors exactly for > `MAX_POLYGON_VERTICES` or non-finite vertices; and, for moderate
//! coordinates, every pixel whose centre is not within a small distance of an edge agrees
//! with an independent `f64` even-odd point-in-polygon test using the same half-open rule.
use arbitrary::{Result, Unstructured};
use nalgebra::Point2;
use trackletmapper_core::raster::{
    fill_polygon_or, fill_polygon_spans, fill_rect_or, pixel_range, RasterError,
    MAX_POLYGON_VERTICES,
};

use crate::gen::f32_in;

const GUARD: usize = 37;
const GUARD_BYTE: u8 = 0xA5;

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

/// Reference: even-odd with half-open crossings (`y_min ≤ y < y_max`, `x_c ≤ x`).
pub fn reference_inside(poly: &[Point2<f32>], px: f64, py: f64) -> bool {
    let n = poly.len();
    let mut inside = false;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let (ax, ay, bx, by) = (a.x as f64, a.y as f64, b.x as f64, b.y as f64);
        let (ylo, yhi) = if ay < by { (ay, by) } else { (by, ay) };
        if ylo <= py && py < yhi {
            let xc = ax + (py - ay) * (bx - ax) / (by - ay);
            if xc <= px {
                inside = !inside;
            }
        }
    }
    inside
}

/// Distance from `(px, py)` to the closest edge of `poly`.
pub fn edge_distance(poly: &[Point2<f32>], px: f64, py: f64) -> f64 {
    let n = poly.len();
    let mut best = f64::INFINITY;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let (ax, ay, bx, by) = (a.x as f64, a.y as f64, b.x as f64, b.y as f64);
        let (dx, dy) = (bx - ax, by - ay);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((px - ax) * dx + (py - ay) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (qx, qy) = (ax + t * dx - px, ay + t * dy - py);
        best = best.min((qx * qx + qy * qy).sqrt());
        // A vertex exactly on the row: the half-open rule decides; f32 and f64 agree on
        // it only if the vertex y is the same number, which it is (both exact), so no skip.
    }
    best
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let width = u.int_in_range(0usize..=48)?;
    let height = u.int_in_range(0usize..=48)?;
    let n = u.int_in_range(0usize..=MAX_POLYGON_VERTICES + 3)?;
    let (span_lo, span_hi) = match u.int_in_range(0u8..=3)? {
        0 => (-1e6f32, 1e6f32),
        1 => (-1e4f32, 1e4f32),
        _ => (-8.0f32, width.max(height) as f32 + 8.0),
    };
    let mut poly = Vec::with_capacity(n);
    for _ in 0..n {
        let x = f32_in(u, span_lo, span_hi)?;
        let y = f32_in(u, span_lo, span_hi)?;
        poly.push(Point2::new(x, y));
    }
    let bits = *u.choose(&[1u8, 2, 4, 8, 3, 5, 6, 9, 15])?;
    let n_px = width * height;
    let mut buf = vec![0u8; n_px + GUARD];
    buf[n_px..].fill(GUARD_BYTE);

    let res = fill_polygon_or(&poly, width, height, &mut buf, bits);
    assert!(
        buf[n_px..].iter().all(|&b| b == GUARD_BYTE),
        "write outside the {width}x{height} image"
    );
    assert!(
        buf[..n_px].iter().all(|&b| b == 0 || b == bits),
        "stray bits"
    );
    let set = buf[..n_px].iter().filter(|&&b| b != 0).count();
    let finite = poly.iter().all(|p| p.x.is_finite() && p.y.is_finite());
    match res {
        Err(RasterError::TooManyVertices) => assert!(n > MAX_POLYGON_VERTICES),
        Err(RasterError::NonFinite) => assert!(!finite && n <= MAX_POLYGON_VERTICES),
        Err(RasterError::BufferTooSmall) => panic!("buffer is large enough"),
        Ok(covered) => {
            assert!(n <= MAX_POLYGON_VERTICES && finite);
            assert_eq!(covered, set, "returned count != pixels set");
            if n < 3 {
                assert_eq!(covered, 0);
            }
        }
    }

    // Spans: inside the image, ordered, disjoint, summing to the count.
    let mut spans: Vec<(usize, usize, usize)> = Vec::new();
    let sres = fill_polygon_spans(&poly, width, height, |r, a, b| spans.push((r, a, b)));
    if let Ok(total) = sres {
        let mut sum = 0;
        for (i, &(r, a, b)) in spans.iter().enumerate() {
            assert!(
                r < height && a < b && b <= width,
                "span {r} {a}..{b} outside"
            );
            if i > 0 {
                let (pr, _, pb) = spans[i - 1];
                assert!(
                    r > pr || (r == pr && a >= pb),
                    "spans out of order / overlapping"
                );
            }
            sum += b - a;
        }
        assert_eq!(sum, total);
        assert_eq!(total, set, "spans and OR fill disagree");
    }

    // Reference point-in-polygon on moderate inputs.
    if res.is_ok() && n >= 3 {
        let m = poly
            .iter()
            .fold(0.0f32, |m, p| m.max(p.x.abs()).max(p.y.abs()));
        if m <= 1e4 {
            let eps = 2e-3 + f64::from(m) * 2e-6;
            for y in 0..height {
                for x in 0..width {
                    let (px, py) = (x as f64, y as f64);
                    if edge_distance(&poly, px, py) < eps {
                        continue;
                    }
                    let want = reference_inside(&poly, px, py);
                    let got = buf[y * width + x] != 0;
                    assert_eq!(got, want, "pixel ({x}, {y}) of {poly:?}");
                }
            }
        }
    }

    // Axis-aligned boxes.
    let rect = [
        f32_in(u, span_lo, span_hi)?,
        f32_in(u, span_lo, span_hi)?,
        f32_in(u, span_lo, span_hi)?,
        f32_in(u, span_lo, span_hi)?,
    ];
    let mut buf = vec![0u8; n_px + GUARD];
    buf[n_px..].fill(GUARD_BYTE);
    let r = fill_rect_or(rect, width, height, &mut buf, bits);
    assert!(
        buf[n_px..].iter().all(|&b| b == GUARD_BYTE),
        "box wrote outside"
    );
    let set = buf[..n_px].iter().filter(|&&b| b != 0).count();
    match r {
        Err(RasterError::NonFinite) => assert!(rect.iter().any(|v| v.is_nan())),
        Err(e) => panic!("unexpected {e:?}"),
        Ok(covered) => {
            assert_eq!(covered, set);
            let (c0, c1) = pixel_range(rect[0], rect[2], width);
            let (r0, r1) = pixel_range(rect[1], rect[3], height);
            assert!(c0 <= c1 && c1 <= width && r0 <= r1 && r1 <= height);
            for y in 0..height {
                for x in 0..width {
                    let inside = (c0..c1).contains(&x) && (r0..r1).contains(&y);
                    assert_eq!(buf[y * width + x] != 0, inside);
                    // Reference: centre in [lo, hi) for finite bounds.
                    if rect.iter().all(|v| v.is_finite()) {
                        let want = rect[0] <= x as f32
                            && (x as f32) < rect[2]
                            && rect[1] <= y as f32
                            && (y as f32) < rect[3];
                        assert_eq!(inside, want, "box pixel ({x}, {y}) of {rect:?}");
                    }
                }
            }
        }
    }
    Ok(())
}
