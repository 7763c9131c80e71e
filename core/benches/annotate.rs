//! Annotating one 640 × 480 frame: 50 footprint segments (ego, 2 pedestrians, 2 vehicles,
//! some of them passing behind the camera) and 5 detection boxes.
//!
//! * `annotate/raster_only` — scan-converts the already projected polygons + the boxes
//!   into a flag image: exactly the work `scripts/reference/bench_fillpoly.py` asks of
//!   `cv2.fillPoly` (the polygons are exported to the file named by
//!   `TRACKLETMAPPER_BENCH_POLYGONS`, default `<tmp>/trackletmapper_bench_polygons.json`).
//! * `annotate/full` — the whole per-frame job: ground quads from poses, 3-D frustum
//!   clipping, projection with distortion, rasterization, boxes, resolution to train ids.
//! * `annotate/full_occlusion` — the same with the LiDAR depth test per pixel.
//!
//! `scripts/bench-annotate.sh` runs this and the OpenCV script and prints the ratio.
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use trackletmapper_core::camera::{Distortion, PinholeCamera};
use trackletmapper_core::footprint::{
    ground_quad, paint_projected, resolve_train_ids, Annotator, DepthImage, FlagImage, GroundPose,
    Occlusion, ProjectedPolygon, SourceFlags,
};
use trackletmapper_core::obstacle::{fill_boxes, PixelBox};

const W: usize = 640;
const H: usize = 480;

struct Track {
    poses: Vec<GroundPose>,
    half_width: f32,
    flags: SourceFlags,
}

fn scene() -> (PinholeCamera, Isometry3<f32>, Vec<Track>, Vec<PixelBox>) {
    let cam = PinholeCamera::new(500.0, 500.0, 319.5, 239.5, W as u32, H as u32)
        .unwrap()
        .with_distortion(Distortion::from_opencv([-0.12, 0.03, 1e-4, -2e-4, 0.0]))
        .unwrap();
    // Camera 1.2 m above the ground, looking along +x, pitched 8 degrees down.
    let world_from_camera = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.2),
        UnitQuaternion::from_euler_angles(0.0, 8f32.to_radians(), 0.0)
            * UnitQuaternion::from_euler_angles(
                -core::f32::consts::FRAC_PI_2,
                0.0,
                -core::f32::consts::FRAC_PI_2,
            ),
    );
    let mut tracks = Vec::new();
    // Ego: 21 poses (20 segments) from 1 m behind the camera, curving left to 25 m.
    tracks.push(Track {
        poses: (0..21)
            .map(|i| {
                let s = -1.0 + i as f32 * 1.3;
                GroundPose::new(s, 0.002 * s * s, 0.0, (0.004 * s).atan())
            })
            .collect(),
        half_width: 0.35,
        flags: SourceFlags::EGO,
    });
    // Two pedestrians crossing (6 poses, 5 segments each).
    for (x0, dir) in [(6.0f32, 1.0f32), (9.5, -1.0)] {
        tracks.push(Track {
            poses: (0..6)
                .map(|i| {
                    GroundPose::new(
                        x0 + 0.1 * i as f32,
                        dir * (-3.0 + 1.2 * i as f32),
                        0.0,
                        dir * 1.5,
                    )
                })
                .collect(),
            half_width: 0.25,
            flags: SourceFlags::PEDESTRIAN,
        });
    }
    // Two vehicles on a road to the left (11 poses, 10 segments each), one coming from
    // behind the camera.
    for (y, x0, step) in [(3.5f32, -12.0f32, 3.5f32), (7.0, 40.0, -3.0)] {
        tracks.push(Track {
            poses: (0..11)
                .map(|i| {
                    GroundPose::new(
                        x0 + step * i as f32,
                        y,
                        0.0,
                        if step > 0.0 {
                            0.0
                        } else {
                            core::f32::consts::PI
                        },
                    )
                })
                .collect(),
            half_width: 1.0,
            flags: SourceFlags::VEHICLE,
        });
    }
    let segments: usize = tracks.iter().map(|t| t.poses.len() - 1).sum();
    assert_eq!(segments, 50);
    let boxes = vec![
        PixelBox {
            x0: 400.0,
            y0: 180.0,
            x1: 470.0,
            y1: 260.0,
        },
        PixelBox {
            x0: 100.5,
            y0: 200.25,
            x1: 180.0,
            y1: 300.0,
        },
        PixelBox {
            x0: 300.0,
            y0: 190.0,
            x1: 330.0,
            y1: 250.0,
        },
        PixelBox {
            x0: 520.0,
            y0: 150.0,
            x1: 639.0,
            y1: 280.0,
        },
        PixelBox {
            x0: 10.0,
            y0: 230.0,
            x1: 60.0,
            y1: 260.0,
        },
    ];
    (cam, world_from_camera.inverse(), tracks, boxes)
}

fn export(polys: &[(ProjectedPolygon, SourceFlags)], boxes: &[PixelBox]) {
    let path = std::env::var("TRACKLETMAPPER_BENCH_POLYGONS").unwrap_or_else(|_| {
        std::env::temp_dir()
            .join("trackletmapper_bench_polygons.json")
            .to_string_lossy()
            .into_owned()
    });
    let json = serde_json::json!({
        "width": W,
        "height": H,
        "polygons": polys.iter().map(|(p, f)| serde_json::json!({
            "bits": f.bits(),
            "vertices": p.vertices.iter().map(|v| [v.x, v.y]).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "boxes": boxes.iter().map(|b| [b.x0, b.y0, b.x1, b.y1]).collect::<Vec<_>>(),
    });
    std::fs::write(&path, json.to_string()).unwrap();
    eprintln!(
        "annotate bench: {} visible polygons + {} boxes exported to {path}",
        polys.len(),
        boxes.len()
    );
}

fn bench(c: &mut Criterion) {
    let (cam, camera_from_world, tracks, boxes) = scene();
    let ann = Annotator::new(&cam, &camera_from_world).unwrap();
    // Project once for the raster-only case and the export.
    let mut polys = Vec::new();
    for t in &tracks {
        for pair in t.poses.windows(2) {
            let q = ground_quad(&pair[0], &pair[1], t.half_width).unwrap();
            let mut p = ProjectedPolygon::default();
            if ann.project_polygon(&q, &mut p).unwrap() {
                polys.push((p, t.flags));
            }
        }
    }
    export(&polys, &boxes);
    // A depth image: a wall 14 m ahead over the left half, unknown elsewhere.
    let depth: Vec<f32> = (0..W * H)
        .map(|i| if i % W < W / 2 { 14.0 } else { f32::NAN })
        .collect();
    let dimg = DepthImage::new(W, H, &depth).unwrap();
    let occ = Occlusion::default();

    let mut flag_buf = vec![0u8; W * H];
    let mut labels = vec![0u8; W * H];
    let mut g = c.benchmark_group("annotate");
    g.bench_function("raster_only", |b| {
        b.iter(|| {
            let mut img = FlagImage::new(W, H, &mut flag_buf).unwrap();
            img.clear();
            for (p, f) in &polys {
                paint_projected(p, *f, &mut img, None).unwrap();
            }
            black_box(fill_boxes(&boxes, &mut img));
        })
    });
    // Coverage sanity (printed once): how much of the frame the polygons cover.
    {
        let img = FlagImage::new(W, H, &mut flag_buf).unwrap();
        let covered = img.data().iter().filter(|&&b| b != 0).count();
        eprintln!(
            "annotate bench: {:.1} % of the frame labelled",
            100.0 * covered as f64 / (W * H) as f64
        );
    }
    g.bench_function("project_only", |b| {
        b.iter(|| {
            let mut n = 0;
            for t in &tracks {
                for pair in t.poses.windows(2) {
                    let q = ground_quad(&pair[0], &pair[1], t.half_width).unwrap();
                    let mut p = ProjectedPolygon::default();
                    n += ann.project_polygon(&q, &mut p).unwrap() as usize;
                    black_box(&p);
                }
            }
            black_box(n)
        })
    });
    g.bench_function("resolve_only", |b| {
        b.iter(|| {
            resolve_train_ids(black_box(&flag_buf), &mut labels).unwrap();
            black_box(&labels);
        })
    });
    for (name, with_depth) in [("full", false), ("full_occlusion", true)] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut img = FlagImage::new(W, H, &mut flag_buf).unwrap();
                img.clear();
                let d = if with_depth {
                    Some((&dimg, &occ))
                } else {
                    None
                };
                for t in &tracks {
                    black_box(
                        ann.paint_track(&t.poses, t.half_width, t.flags, &mut img, d)
                            .unwrap(),
                    );
                }
                fill_boxes(&boxes, &mut img);
                resolve_train_ids(img.data(), &mut labels).unwrap();
                black_box(&labels);
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
