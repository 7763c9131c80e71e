//! Projection agrees with OpenCV's `cv2.projectPoints` to 1e-3 px.
//!
//! Fixture: `scripts/reference/camera_opencv.py` (several intrinsics, each with and
//! without distortion, 1,000 random points per set, through the two-transform chain of the
//! paper's Eq. 1).
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;
use trackletmapper_core::camera::{Distortion, PinholeCamera};

const FIXTURE: &str = include_str!("fixtures/camera_opencv.json");

fn f(v: &Value) -> f32 {
    v.as_f64().expect("number") as f32
}

fn iso(v: &Value) -> Isometry3<f32> {
    let q = &v["quaternion"];
    let t = &v["translation"];
    // Taken as-is (f32 values); camera::transform_point re-normalises in f64 like the script.
    let rot =
        UnitQuaternion::new_unchecked(Quaternion::new(f(&q[0]), f(&q[1]), f(&q[2]), f(&q[3])));
    Isometry3::from_parts(
        Translation3::from(Vector3::new(f(&t[0]), f(&t[1]), f(&t[2]))),
        rot,
    )
}

#[test]
fn projection_matches_opencv_project_points() {
    let fx: Value = serde_json::from_str(FIXTURE).expect("fixture parses");
    let sets = fx["sets"].as_array().expect("sets");
    assert!(sets.len() >= 6);
    let mut distorted_sets = 0;
    let mut total = 0;
    for s in sets {
        let d: Vec<f32> = s["distortion"].as_array().unwrap().iter().map(f).collect();
        let dist = Distortion::from_opencv([d[0], d[1], d[2], d[3], d[4]]);
        if !dist.is_none() {
            distorted_sets += 1;
        }
        let cam = PinholeCamera::new(
            f(&s["fx"]),
            f(&s["fy"]),
            f(&s["cx"]),
            f(&s["cy"]),
            s["width"].as_u64().unwrap() as u32,
            s["height"].as_u64().unwrap() as u32,
        )
        .unwrap()
        .with_distortion(dist)
        .unwrap();
        let camera_from_base = iso(&s["camera_from_base"]);
        let base_from_world = iso(&s["base_from_world"]);
        let pts: Vec<f32> = s["points_in_world"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        let px: Vec<f64> = s["pixels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(pts.len() / 3 >= 1000 && pts.len() / 3 == px.len() / 2);
        let mut worst = 0.0f64;
        for (p, uv) in pts.chunks_exact(3).zip(px.chunks_exact(2)) {
            let p = Point3::new(p[0], p[1], p[2]);
            let ip = cam
                .project(&camera_from_base, &base_from_world, &p)
                .unwrap();
            let err = ((ip.u as f64 - uv[0]).powi(2) + (ip.v as f64 - uv[1]).powi(2)).sqrt();
            worst = worst.max(err);
            total += 1;
        }
        println!("{}: worst |Δ| = {worst:.2e} px", s["name"]);
        assert!(
            worst <= 1e-3,
            "{}: worst error {worst} px > 1e-3",
            s["name"]
        );
    }
    assert!(distorted_sets >= 3 && total >= 6000);
}

#[test]
fn unproject_inverts_opencv_points() {
    // Round trip on the fixture's own pixels: unproject at the point's depth returns it.
    let fx: Value = serde_json::from_str(FIXTURE).unwrap();
    for s in fx["sets"].as_array().unwrap() {
        let d: Vec<f32> = s["distortion"].as_array().unwrap().iter().map(f).collect();
        let cam = PinholeCamera::new(f(&s["fx"]), f(&s["fy"]), f(&s["cx"]), f(&s["cy"]), 10, 10)
            .unwrap()
            .with_distortion(Distortion::from_opencv([d[0], d[1], d[2], d[3], d[4]]))
            .unwrap();
        let camera_from_world = iso(&s["camera_from_base"]) * iso(&s["base_from_world"]);
        let world_from_camera = camera_from_world.inverse();
        let pts: Vec<f32> = s["points_in_world"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        let mut worst = 0.0f32;
        let mut tested = 0;
        for p in pts.chunks_exact(3) {
            let p = Point3::new(p[0], p[1], p[2]);
            let pc = camera_from_world * p;
            // Only where the radial polynomial is invertible (monotonic up to the point's
            // radius); beyond the fold a pixel has two pre-images and neither side can tell.
            let r = ((pc.x / pc.z).powi(2) + (pc.y / pc.z).powi(2)).sqrt();
            let monotonic = (0..=50).all(|i| {
                let s = r * i as f32 / 50.0;
                let s2 = s * s;
                1.0 + 3.0 * d[0] * s2 + 5.0 * d[1] * s2 * s2 + 7.0 * d[4] * s2 * s2 * s2 > 0.05
            });
            if !monotonic {
                continue;
            }
            tested += 1;
            let ip = cam.project_world(&camera_from_world, &p).unwrap();
            let q = cam
                .unproject_to_world(&world_from_camera, ip.u, ip.v, ip.depth)
                .unwrap();
            // Relative to depth: a pixel's footprint grows with distance.
            worst = worst.max((q - p).norm() / ip.depth);
        }
        assert!(
            tested >= 900,
            "{}: only {tested} points in the invertible region",
            s["name"]
        );
        assert!(
            worst < 2e-5,
            "{}: worst relative round-trip error {worst}",
            s["name"]
        );
    }
}
