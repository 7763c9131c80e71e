//! Property tests: camera, raster, footprint and obstacle code never panics and never
//! writes outside its buffers, for any input — NaN, ±inf, huge coordinates, poses behind
//! the camera, degenerate and self-intersecting quads, zero-size images.
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion};
use proptest::prelude::*;
use trackletmapper_core::camera::{clip_polygon_near, Distortion, PinholeCamera, Plane};
use trackletmapper_core::footprint::{
    ground_quad, Annotator, DepthImage, FlagImage, GroundPose, Occlusion, SourceFlags,
};
use trackletmapper_core::obstacle::{
    densify, fill_boxes, obstacles_from_points, splat_points, DensifyParams, FillMode,
    HeightFnGround, PixelBox, PlaneGround,
};
use trackletmapper_core::raster::{fill_polygon_or, fill_polygon_spans, fill_rect_or};

/// Any f32 a caller could pass, weighted towards the nasty ones.
fn wild() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -100.0f32..100.0,
        2 => -1e4f32..1e4,
        1 => any::<f32>(),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(1e30f32),
        1 => Just(-1e30f32),
        1 => Just(0.0f32),
    ]
}

fn pt2() -> impl Strategy<Value = Point2<f32>> {
    (wild(), wild()).prop_map(|(x, y)| Point2::new(x, y))
}

fn pt3() -> impl Strategy<Value = Point3<f32>> {
    (wild(), wild(), wild()).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn camera() -> impl Strategy<Value = PinholeCamera> {
    (
        50.0f32..800.0,
        50.0f32..800.0,
        1u32..96,
        1u32..72,
        prop::array::uniform5(-0.4f32..0.4),
    )
        .prop_map(|(fx, fy, w, h, d)| {
            let c = PinholeCamera::new(fx, fy, w as f32 / 2.0, h as f32 / 2.0, w, h).unwrap();
            c.with_distortion(Distortion::from_opencv([
                d[0],
                d[1],
                d[2] * 0.01,
                d[3] * 0.01,
                d[4] * 0.1,
            ]))
            .unwrap()
        })
}

fn pose() -> impl Strategy<Value = Isometry3<f32>> {
    (
        -20.0f32..20.0,
        -20.0f32..20.0,
        -3.0f32..3.0,
        -3.2f32..3.2,
        -3.2f32..3.2,
        -3.2f32..3.2,
    )
        .prop_map(|(x, y, z, r, p, yaw)| {
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_euler_angles(r, p, yaw),
            )
        })
}

fn ground_pose() -> impl Strategy<Value = GroundPose> {
    prop_oneof![
        6 => (-30.0f32..30.0, -30.0f32..30.0, -2.0f32..2.0, -7.0f32..7.0)
            .prop_map(|(x, y, z, yaw)| GroundPose::new(x, y, z, yaw)),
        1 => (wild(), wild(), wild(), wild()).prop_map(|(x, y, z, yaw)| GroundPose::new(x, y, z, yaw)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn raster_spans_stay_in_bounds(poly in prop::collection::vec(pt2(), 0..12), w in 0usize..70, h in 0usize..50) {
        let mut total = 0usize;
        let res = fill_polygon_spans(&poly, w, h, |row, x0, x1| {
            assert!(row < h && x0 < x1 && x1 <= w, "span {row} {x0}..{x1} outside {w}x{h}");
            total += x1 - x0;
        });
        if let Ok(n) = res {
            prop_assert_eq!(n, total);
            prop_assert!(n <= w * h);
        }
        // And through the buffer API, with an exact-size buffer.
        let mut buf = vec![0u8; w * h];
        let _ = fill_polygon_or(&poly, w, h, &mut buf, 1);
        prop_assert!(buf.iter().all(|&b| b <= 1));
    }

    #[test]
    fn raster_count_tracks_area_for_convex(cx in 35.0f32..65.0, cy in 35.0f32..65.0, r in 0.0f32..30.0,
                                           mut ang in prop::array::uniform4(0.0f32..core::f32::consts::TAU)) {
        ang.sort_by(f32::total_cmp);
        let poly: Vec<Point2<f32>> = ang.iter().map(|a| Point2::new(cx + r * a.cos(), cy + r * a.sin())).collect();
        // Inside a big image, the pixel count is the area up to the boundary band.
        let n = fill_polygon_or(&poly, 100, 100, &mut vec![0u8; 10_000], 1).unwrap() as f32;
        let mut area = 0.0f32;
        let mut perim = 0.0f32;
        for i in 0..4 {
            let (p, q) = (poly[i], poly[(i + 1) % 4]);
            area += p.x * q.y - q.x * p.y;
            perim += (q - p).norm();
        }
        let area = area.abs() / 2.0;
        prop_assert!((n - area).abs() <= perim + 4.0, "count {} area {} perimeter {}", n, area, perim);
    }

    #[test]
    fn raster_equals_even_odd_point_in_polygon(
        poly in prop::collection::vec((-8.0f32..56.0, -8.0f32..44.0), 3..9),
    ) {
        // Brute force in f64: a pixel centre is inside when a ray to +x crosses an odd
        // number of edges (half-open in y). Every pixel must agree except centres within
        // 1e-3 px of an edge, where f32 vs f64 rounding may legitimately differ.
        let (w, h) = (48usize, 36usize);
        let pts: Vec<Point2<f32>> = poly.iter().map(|&(x, y)| Point2::new(x, y)).collect();
        let mut buf = vec![0u8; w * h];
        fill_polygon_or(&pts, w, h, &mut buf, 1).unwrap();
        let n = pts.len();
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64, y as f64);
                let mut inside = false;
                let mut near_edge = false;
                for i in 0..n {
                    let (a, b) = (pts[i], pts[(i + 1) % n]);
                    let (ax, ay, bx, by) = (a.x as f64, a.y as f64, b.x as f64, b.y as f64);
                    let (dx, dy) = (bx - ax, by - ay);
                    let l2 = dx * dx + dy * dy;
                    let t = if l2 > 0.0 { (((px - ax) * dx + (py - ay) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    if ((px - ax - t * dx).powi(2) + (py - ay - t * dy).powi(2)).sqrt() < 1e-3 {
                        near_edge = true;
                    }
                    if (ay <= py) != (by <= py) {
                        let xc = ax + (py - ay) * dx / dy;
                        if xc > px {
                            inside = !inside;
                        }
                    }
                }
                if !near_edge {
                    prop_assert_eq!(buf[y * w + x] == 1, inside, "pixel ({}, {})", x, y);
                }
            }
        }
    }

    #[test]
    fn rect_fill_in_bounds(r in prop::array::uniform4(wild()), w in 0usize..40, h in 0usize..40) {
        let mut buf = vec![0u8; w * h];
        if let Ok(n) = fill_rect_or(r, w, h, &mut buf, 8) {
            prop_assert_eq!(n, buf.iter().filter(|&&b| b == 8).count());
        }
    }

    #[test]
    fn camera_never_panics(cam in camera(), p in pt3(), u in wild(), v in wild(), d in wild(), iso in pose()) {
        if let Ok(ip) = cam.project_in_camera(&p) {
            prop_assert!(ip.u.is_finite() && ip.v.is_finite() && ip.depth > cam.near);
        }
        let _ = cam.project(&iso, &iso.inverse(), &p);
        if let Ok(q) = cam.unproject(u, v, d) {
            prop_assert!(q.coords.iter().all(|c| c.is_finite()));
            prop_assert!((q.z - d).abs() <= 1e-6 * d.abs());
        }
        let _ = cam.pixel_to_plane(&iso, u, v, &Plane::ground(d));
        let _ = cam.pixel_index(u, v).map(|(c, r)| assert!(c < cam.width && r < cam.height));
    }

    #[test]
    fn unproject_project_round_trip(cam in camera(), fu in 0.0f32..1.0, fv in 0.0f32..1.0, d in 0.1f32..100.0) {
        let u = fu * (cam.width as f32 - 1.0);
        let v = fv * (cam.height as f32 - 1.0);
        // Inside the image undistortion converges for these moderate lenses (or says so).
        if let Ok(p) = cam.unproject(u, v, d) {
            let q = cam.project_in_camera(&p).unwrap();
            prop_assert!((q.u - u).abs() < 5e-3 && (q.v - v).abs() < 5e-3, "{} {} -> {:?}", u, v, q);
            prop_assert!((q.depth - d).abs() <= 1e-5 * d);
        }
    }

    #[test]
    fn near_clip_output_in_front(poly in prop::collection::vec(pt3(), 0..8), near in 0.01f32..2.0) {
        let mut out: heapless::Vec<Point3<f32>, 16> = heapless::Vec::new();
        if clip_polygon_near(&poly, near, &mut out).is_ok() {
            // A crossing lies on the plane up to f32 rounding of the inputs' magnitude.
            let scale = poly.iter().flat_map(|p| p.coords.iter().map(|c| c.abs())).fold(near, f32::max);
            prop_assert!(out.iter().all(|p| p.z >= near - 1e-6 * scale), "{:?}", out);
            prop_assert!(out.len() <= 2 * poly.len());
        }
    }

    #[test]
    fn footprint_never_panics(cam in camera(), iso in pose(), poses in prop::collection::vec(ground_pose(), 0..8),
                              hw in prop_oneof![0.0f32..3.0, wild()], w in 0usize..80, h in 0usize..60,
                              depth_vals in prop::collection::vec(wild(), 1..8), use_depth in any::<bool>()) {
        // A random lens may fold back inside its own image; the annotator then refuses it
        // with a typed error (UndistortDiverged) rather than painting nonsense.
        let Ok(ann) = Annotator::new(&cam, &iso) else { return Ok(()); };
        let mut buf = vec![0u8; w * h];
        let mut img = FlagImage::new(w, h, &mut buf).unwrap();
        let depth: Vec<f32> = (0..w * h).map(|i| depth_vals[i % depth_vals.len()]).collect();
        let dimg = DepthImage::new(w, h, &depth).unwrap();
        let occ = Occlusion::default();
        let d = if use_depth { Some((&dimg, &occ)) } else { None };
        let stats = ann.paint_track(&poses, hw, SourceFlags::VEHICLE, &mut img, d).unwrap();
        prop_assert_eq!(stats.quads_drawn + stats.quads_culled + stats.quads_invalid, poses.len().saturating_sub(1));
        prop_assert!(img.data().iter().all(|&b| b == 0 || b == SourceFlags::VEHICLE.bits()));
        let labelled = img.data().iter().filter(|&&b| b != 0).count();
        prop_assert!(labelled <= stats.pixels);
        for pair in poses.windows(2) {
            if let Ok(q) = ground_quad(&pair[0], &pair[1], hw) {
                let _ = ann.paint_polygon(&q, SourceFlags::EGO, &mut img, d);
            }
        }
    }

    #[test]
    fn obstacles_never_panic(cam in camera(), iso in pose(), pts in prop::collection::vec(pt3(), 0..64),
                             boxes in prop::collection::vec(prop::array::uniform4(wild()), 0..4),
                             thr in wild(), gx in 0usize..20, gy in 0usize..20, nearest in any::<bool>()) {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut depth = vec![0.0f32; w * h];
        let mut height = vec![0.0f32; w * h];
        let mut fbuf = vec![0u8; w * h];
        let mut flags = FlagImage::new(w, h, &mut fbuf).unwrap();
        let params = DensifyParams { max_gap_x: gx, max_gap_y: gy, mode: if nearest { FillMode::Nearest } else { FillMode::Linear }, max_jump_rel: 0.1 };
        let _ = obstacles_from_points(&cam, &iso, pts.iter().copied(), &PlaneGround(Plane::ground(0.0)), thr, &params, &mut depth, &mut height, &mut flags);
        let ground = HeightFnGround(|x: f32, y: f32| if x > y { Some(x * 0.01) } else { None });
        let _ = splat_points(&cam, &iso, pts.iter().copied(), &ground, &mut depth, &mut height);
        // Too-small buffers are errors, not panics.
        prop_assert!(splat_points(&cam, &iso, pts.iter().copied(), &ground, &mut depth[..w * h - 1], &mut height).is_err());
        let _ = densify(&mut depth, w, h, &params);
        prop_assert!(densify(&mut depth, w + 1, h, &params).is_err());
        let boxes: Vec<PixelBox> = boxes.iter().map(|b| PixelBox { x0: b[0], y0: b[1], x1: b[2], y1: b[3] }).collect();
        let _ = fill_boxes(&boxes, &mut flags);
        prop_assert!(flags.data().iter().all(|&b| b == 0 || b == SourceFlags::OBSTACLE.bits()));
    }
}
