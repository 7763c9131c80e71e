//! Scanline fill agrees with OpenCV's `cv2.fillPoly` away from the edges.
//!
//! Fixture: `scripts/reference/fillpoly_opencv.py` (random convex, concave and
//! self-intersecting quads, fractional vertices, partly outside a 48 × 40 image). The core
//! fills a pixel when its centre is inside (even-odd, top-left rule); `cv2.fillPoly` also
//! paints every pixel its outline touches. So every pixel whose centre is at least 1 px
//! from all edges must agree (1.5 px for fractional vertices, whose outline OpenCV draws
//! between endpoints rounded to whole pixels); boundary pixels are counted and reported.
use nalgebra::Point2;
use serde_json::Value;
use trackletmapper_core::raster::fill_polygon_set;

const FIXTURE: &str = include_str!("fixtures/fillpoly_opencv.json");

fn dist_to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a.0 + t * dx, a.1 + t * dy);
    ((p.0 - cx).powi(2) + (p.1 - cy).powi(2)).sqrt()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn fill_matches_opencv_fillpoly_away_from_edges() {
    let fx: Value = serde_json::from_str(FIXTURE).unwrap();
    let w = fx["width"].as_u64().unwrap() as usize;
    let h = fx["height"].as_u64().unwrap() as usize;
    let mut compared = std::collections::BTreeMap::<String, (usize, usize, usize)>::new();
    for (ci, case) in fx["cases"].as_array().unwrap().iter().enumerate() {
        let shift = case["shift"].as_u64().unwrap();
        let kind = format!("{} shift={shift}", case["kind"].as_str().unwrap());
        // OpenCV rounds the outline's endpoints to whole pixels when shift > 0.
        let margin = if shift == 0 { 1.0 } else { 1.5 };
        let q: Vec<f64> = case["quad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let poly: Vec<Point2<f32>> = q
            .chunks_exact(2)
            .map(|c| Point2::new(c[0] as f32, c[1] as f32))
            .collect();
        let bits = unhex(case["mask"].as_str().unwrap());
        let mut ours = vec![0u8; w * h];
        fill_polygon_set(&poly, w, h, &mut ours, 1).unwrap();
        let entry = compared.entry(kind.clone()).or_default();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let cv = (bits[i / 8] >> (7 - i % 8)) & 1;
                let p = (x as f64, y as f64);
                let d = (0..4)
                    .map(|k| {
                        dist_to_segment(
                            p,
                            (q[2 * k], q[2 * k + 1]),
                            (q[(2 * k + 2) % 8], q[(2 * k + 3) % 8]),
                        )
                    })
                    .fold(f64::INFINITY, f64::min);
                if d >= margin {
                    entry.0 += 1;
                    assert_eq!(
                        ours[i], cv,
                        "case {ci} ({kind}) pixel ({x}, {y}), {d:.2} px from the edges"
                    );
                } else {
                    entry.1 += 1;
                    if ours[i] != cv {
                        entry.2 += 1;
                    }
                }
            }
        }
    }
    for (kind, (far, near, near_diff)) in &compared {
        println!("{kind}: {far} pixels beyond the margin agree; {near_diff} of {near} pixels near the edges differ");
    }
    for kind in [
        "convex shift=0",
        "concave shift=0",
        "convex shift=4",
        "concave shift=4",
        "selfint shift=0",
    ] {
        assert!(compared[kind].0 > 10_000, "{kind}: too few pixels compared");
    }
}
