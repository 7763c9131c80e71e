//! Reprojection renderer speed (issue 12): frames/s at 320×240 and 640×480 on one core,
//! against exact ray casting (trimesh + Embree) of the same mesh and poses, timed by
//! `scripts/reference/bench_render_trimesh.py` in the same run (ratio printed).
//!
//! Run: `cargo bench -p trackletmapper --bench reproject` (the Python reference runs when
//! `TRACKLETMAPPER_PYTHON` or `../.venv/bin/python` exists).
//!
//! Mesh: a 100 m × 60 m grid of 0.2 m cells (150,801 vertices, 300,000 triangles, like the
//! default world's map mesh), gentle heights, class stripes (terrain, sidewalk, road with
//! zebra crossings), 0.7 / 0.1 probabilities. Poses: 16 robot poses 12 m around the centre
//! with the default calibration's camera (1.45 m above the ground, pitched as in
//! `calibration.toml`, k1 = −0.05, k2 = 0.01), facing along, across and out of the map.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use trackletmapper::mesh::SemanticMesh;
use trackletmapper::recording::CameraIntrinsics;
use trackletmapper::reproject::render::{
    render, LabelMode, RenderMesh, RenderOptions, RenderTarget, DEFAULT_CHUNK_M, NO_LABEL,
};

const CELL_M: f64 = 0.2;
const NX: usize = 500;
const NY: usize = 300;
const ORIGIN: [f64; 2] = [20.0, 10.0];

fn height(x: f64, y: f64) -> f64 {
    0.3 * (x / 9.0).sin() + 0.25 * (y / 7.0).cos() + 0.05 * (x / 1.3 + y / 1.7).sin()
}

/// Class of a ground point: 15 m bands of terrain (2 m), sidewalk (3 m), road (7 m),
/// sidewalk (3 m); zebra crossings (0.5 m stripes) across the road every 20 m.
fn class(x: f64, y: f64) -> usize {
    let b = y.rem_euclid(15.0);
    if b < 2.0 {
        3
    } else if !(5.0..12.0).contains(&b) {
        1
    } else if x.rem_euclid(20.0) < 4.0 && (b - 5.0).rem_euclid(1.0) < 0.5 {
        2
    } else {
        0
    }
}

fn synthetic_mesh() -> SemanticMesh {
    let mut m = SemanticMesh::default();
    for j in 0..=NY {
        for i in 0..=NX {
            let (x, y) = (i as f64 * CELL_M, j as f64 * CELL_M);
            m.positions
                .push([ORIGIN[0] + x, ORIGIN[1] + y, height(x, y)]);
            let mut p = [0.1f32; 4];
            p[class(x, y)] = 0.7;
            m.probabilities.push(p);
        }
    }
    let row = NX as u32 + 1;
    for j in 0..NY as u32 {
        for i in 0..NX as u32 {
            let v = j * row + i;
            m.faces.push([v, v + 1, v + row + 1]);
            m.faces.push([v, v + row + 1, v + row]);
        }
    }
    m
}

/// The default world's camera (`out/default/train/calibration.toml`), scaled to `scale`.
fn camera(scale: u32) -> CameraIntrinsics {
    let s = f64::from(scale);
    CameraIntrinsics {
        width: 320 * scale,
        height: 240 * scale,
        fx: 208.5160596545929 * s,
        fy: 208.5160596545929 * s,
        cx: 160.0 * s - 0.5,
        cy: 120.0 * s - 0.5,
        distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
        rate_hz: 5.0,
    }
}

fn poses() -> Vec<Isometry3<f64>> {
    // base_from_camera of the default calibration.
    let base_from_camera = Isometry3::from_parts(
        Translation3::new(0.25, 0.0, 1.45),
        UnitQuaternion::from_quaternion(Quaternion::new(
            0.44499671605030994,
            -0.5495251793179634,
            0.5495251793179634,
            -0.44499671605030994,
        )),
    );
    let centre = [ORIGIN[0] + 50.0, ORIGIN[1] + 30.0];
    (0..16)
        .map(|k| {
            let theta = f64::from(k) * std::f64::consts::TAU / 16.0;
            let (x, y) = (
                centre[0] + 12.0 * theta.cos(),
                centre[1] + 12.0 * theta.sin(),
            );
            let yaw = theta
                + std::f64::consts::FRAC_PI_2
                + [0.0, 0.8, -0.8, std::f64::consts::PI][k as usize % 4];
            let world_from_base = Isometry3::from_parts(
                Translation3::new(x, y, height(x - ORIGIN[0], y - ORIGIN[1])),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
            (world_from_base * base_from_camera).inverse()
        })
        .collect()
}

fn options(max_range_m: f64, label_mode: LabelMode) -> RenderOptions {
    RenderOptions {
        max_range_m,
        label_mode,
        ..RenderOptions::default()
    }
}

/// Mean over poses of the fastest of `repeats` renders, and the median of all (seconds).
fn time_frames(
    mesh: &RenderMesh,
    cam: &CameraIntrinsics,
    poses: &[Isometry3<f64>],
    opts: &RenderOptions,
    repeats: usize,
) -> (f64, f64) {
    let mut target = RenderTarget::new();
    let mut fastest = Vec::new();
    let mut all = Vec::new();
    for pose in poses {
        let mut best = f64::INFINITY;
        for _ in 0..repeats {
            let t0 = Instant::now();
            black_box(render(mesh, cam, pose, opts, &mut target).unwrap());
            let dt = t0.elapsed().as_secs_f64();
            best = best.min(dt);
            all.push(dt);
        }
        fastest.push(best);
    }
    all.sort_by(f64::total_cmp);
    (
        fastest.iter().sum::<f64>() / fastest.len() as f64,
        all[all.len() / 2],
    )
}

fn write_scene(
    dir: &Path,
    mesh: &SemanticMesh,
    cams: &[CameraIntrinsics],
    poses: &[Isometry3<f64>],
) {
    let bytes = |it: &mut dyn Iterator<Item = [u8; 8]>| it.flatten().collect::<Vec<u8>>();
    let pos: Vec<u8> = bytes(&mut mesh.positions.iter().flatten().map(|v| v.to_le_bytes()));
    std::fs::write(dir.join("mesh_positions.f64"), pos).unwrap();
    let prob: Vec<u8> = mesh
        .probabilities
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(dir.join("mesh_probabilities.f32"), prob).unwrap();
    let faces: Vec<u8> = mesh
        .faces
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(dir.join("mesh_faces.u32"), faces).unwrap();
    let poses: Vec<serde_json::Value> = poses
        .iter()
        .map(|p| {
            let q = p.rotation.quaternion();
            let t = p.translation.vector;
            serde_json::json!({
                "rotation_xyzw": [q.i, q.j, q.k, q.w],
                "translation": [t.x, t.y, t.z],
            })
        })
        .collect();
    let scene = serde_json::json!({
        "near_m": RenderOptions::default().near_m,
        "cameras": cams,
        "poses": poses,
    });
    std::fs::write(dir.join("scene.json"), scene.to_string()).unwrap();
}

fn bench_render(c: &mut Criterion) {
    let semantic = synthetic_mesh();
    let t0 = Instant::now();
    let mesh = RenderMesh::new(&semantic, DEFAULT_CHUNK_M);
    println!(
        "mesh: {} vertices, {} triangles, {} chunks of {} m, RenderMesh::new {:.1} ms",
        semantic.positions.len(),
        mesh.triangle_count(),
        mesh.chunk_count(),
        mesh.chunk_m(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    let poses = poses();
    let cams = [camera(1), camera(2)];
    let configs = [
        (0usize, 50.0, LabelMode::Interpolated),
        (0, 50.0, LabelMode::NearestVertex),
        (0, f64::INFINITY, LabelMode::Interpolated),
        (1, 50.0, LabelMode::Interpolated),
        (1, f64::INFINITY, LabelMode::Interpolated),
    ];
    let mut target = RenderTarget::new();
    {
        let stats = render(
            &mesh,
            &cams[0],
            &poses[0],
            &options(50.0, LabelMode::Interpolated),
            &mut target,
        )
        .unwrap();
        println!("pose 0 at 320x240, 50 m: {stats:?}");
    }
    let mut group = c.benchmark_group("reproject_16_frames");
    group.sample_size(10);
    group.throughput(Throughput::Elements(poses.len() as u64));
    for &(ci, range, mode) in &configs {
        let cam = &cams[ci];
        let opts = options(range, mode);
        group.bench_function(
            format!("{}x{}_range_{range}_{mode:?}", cam.width, cam.height),
            |b| {
                b.iter(|| {
                    for pose in &poses {
                        black_box(render(&mesh, cam, pose, &opts, &mut target).unwrap());
                    }
                })
            },
        );
    }
    group.finish();

    // Own timing (fastest per pose), then the reference in the same run.
    let mut ours = Vec::new();
    for &(ci, range, mode) in &configs {
        let (fastest, median) = time_frames(&mesh, &cams[ci], &poses, &options(range, mode), 10);
        println!(
            "renderer {}x{} range {range} m {mode:?}: {:.0} frames/s (mean fastest {:.3} ms, median {:.3} ms)",
            cams[ci].width,
            cams[ci].height,
            1.0 / fastest,
            fastest * 1e3,
            median * 1e3
        );
        ours.push(((ci, range, mode), fastest));
    }
    let Some(py) = common::python() else {
        println!("no python venv found (set TRACKLETMAPPER_PYTHON): no reference timing");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), &semantic, &cams, &poses);
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/reference/bench_render_trimesh.py");
    let out = std::process::Command::new(py)
        .arg(script)
        .arg(dir.path())
        .arg("2")
        .output();
    let out = match out {
        Ok(o) if o.status.success() => o,
        Ok(o) => {
            println!(
                "reference script failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            return;
        }
        Err(e) => {
            println!("could not run python: {e}");
            return;
        }
    };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        // "reference WxH embree B frames N mean_fastest_s T median_s T"
        let parts: Vec<&str> = line.split_whitespace().collect();
        if parts.len() != 10 || parts[0] != "reference" {
            continue;
        }
        let tref: f64 = parts[7].parse().unwrap_or(f64::NAN);
        let ci = if parts[1] == "320x240" { 0 } else { 1 };
        let mine = ours
            .iter()
            .find(|((c, r, m), _)| *c == ci && r.is_infinite() && *m == LabelMode::Interpolated)
            .map_or(f64::NAN, |(_, t)| *t);
        println!(
            "{}: renderer (all ranges) {:.0} frames/s, trimesh ray casting (embree {}) {:.1} frames/s, ratio {:.0}x",
            parts[1],
            1.0 / mine,
            parts[3],
            1.0 / tref,
            tref / mine
        );
    }
    // Agreement with the reference at 320×240 (a sanity check on this mesh and lens).
    let (mut px, mut cover_same, mut both, mut class_same) = (0usize, 0usize, 0usize, 0usize);
    let opts = options(f64::INFINITY, LabelMode::Interpolated);
    for (i, pose) in poses.iter().enumerate() {
        let Ok(reference) = std::fs::read(dir.path().join(format!("ref_{i}.u8"))) else {
            continue;
        };
        render(&mesh, &cams[0], pose, &opts, &mut target).unwrap();
        for (a, b) in target.labels.iter().zip(&reference) {
            px += 1;
            cover_same += usize::from((*a != NO_LABEL) == (*b != NO_LABEL));
            if *a != NO_LABEL && *b != NO_LABEL {
                both += 1;
                class_same += usize::from(a == b);
            }
        }
    }
    println!(
        "agreement with the reference at 320x240 over {} frames: coverage {:.5}, class {:.5}",
        poses.len(),
        cover_same as f64 / px as f64,
        class_same as f64 / both as f64
    );
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
