//! End to end against the paper's OpenCV way: ground quads between poses, projected with
//! `cv2.projectPoints`, filled with `cv2.fillPoly`, source bits resolved to train ids.
//!
//! Fixture: `scripts/reference/footprint_opencv.py` (120 random quads of ego / pedestrian /
//! vehicle tracks, all four corners on the image, mild distortion). Every pixel at least
//! 1.5 px from all polygon edges must carry the same train id (OpenCV paints the outline
//! too and rounds its endpoints to whole pixels; see `fillpoly_opencv.rs`).
use nalgebra::{Isometry3, Point2, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;
use trackletmapper_core::camera::{Distortion, PinholeCamera};
use trackletmapper_core::footprint::{
    ground_quad, resolve_train_ids, Annotator, FlagImage, GroundPose, QuadOutcome, SourceFlags,
};

const FIXTURE: &str = include_str!("fixtures/footprint_opencv.json");

fn f(v: &Value) -> f32 {
    v.as_f64().unwrap() as f32
}

fn dist_to_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

#[test]
fn footprint_labels_match_opencv_pipeline() {
    let fx: Value = serde_json::from_str(FIXTURE).unwrap();
    let c = &fx["camera"];
    let d: Vec<f32> = c["distortion"].as_array().unwrap().iter().map(f).collect();
    let (w, h) = (
        c["width"].as_u64().unwrap() as usize,
        c["height"].as_u64().unwrap() as usize,
    );
    let cam = PinholeCamera::new(
        f(&c["fx"]),
        f(&c["fy"]),
        f(&c["cx"]),
        f(&c["cy"]),
        w as u32,
        h as u32,
    )
    .unwrap()
    .with_distortion(Distortion::from_opencv([d[0], d[1], d[2], d[3], d[4]]))
    .unwrap();
    let q = &fx["camera_from_world"]["quaternion"];
    let t = &fx["camera_from_world"]["translation"];
    let camera_from_world = Isometry3::from_parts(
        Translation3::from(Vector3::new(f(&t[0]), f(&t[1]), f(&t[2]))),
        UnitQuaternion::new_unchecked(Quaternion::new(f(&q[0]), f(&q[1]), f(&q[2]), f(&q[3]))),
    );
    // Vertices joined by straight edges, as cv2.projectPoints + cv2.fillPoly do.
    let ann = Annotator::new(&cam, &camera_from_world)
        .unwrap()
        .with_curve_tolerance(f32::INFINITY);
    let mut buf = vec![0u8; w * h];
    let mut img = FlagImage::new(w, h, &mut buf).unwrap();
    for quad in fx["quads"].as_array().unwrap() {
        let pose = |v: &Value| GroundPose::new(f(&v[0]), f(&v[1]), f(&v[2]), f(&v[3]));
        let corners =
            ground_quad(&pose(&quad["a"]), &pose(&quad["b"]), f(&quad["half_width"])).unwrap();
        let bits = SourceFlags(quad["bits"].as_u64().unwrap() as u8);
        let out = ann.paint_polygon(&corners, bits, &mut img, None).unwrap();
        // All corners are on the image, so nothing is culled (a small far quad may still
        // contain no pixel centre).
        assert!(matches!(out, QuadOutcome::Drawn { .. }), "{out:?}");
    }
    let mut labels = vec![0u8; w * h];
    resolve_train_ids(img.data(), &mut labels).unwrap();

    let hex = fx["labels"].as_str().unwrap();
    let want: Vec<u8> = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect();
    let polys: Vec<Vec<Point2<f64>>> = fx["projected"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let v: Vec<f64> = p
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            v.chunks_exact(2).map(|c| Point2::new(c[0], c[1])).collect()
        })
        .collect();
    let (mut compared, mut per_class) = (0usize, [0usize; 4]);
    for y in 0..h {
        for x in 0..w {
            let p = Point2::new(x as f64, y as f64);
            let near_edge = polys.iter().any(|poly| {
                (0..poly.len())
                    .any(|i| dist_to_segment(p, poly[i], poly[(i + 1) % poly.len()]) < 1.5)
            });
            if near_edge {
                continue;
            }
            let i = y * w + x;
            assert_eq!(labels[i], want[i], "pixel ({x}, {y})");
            compared += 1;
            if let Some(n) = per_class.get_mut(labels[i] as usize) {
                *n += 1;
            }
        }
    }
    println!("{compared} pixels compared; road/pedestrian/crossing: {per_class:?}");
    // All three footprint classes are exercised, not just "unknown" agreeing.
    assert!(
        per_class[1] > 300 && per_class[2] > 200 && per_class[3] > 100,
        "{per_class:?}"
    );
}
