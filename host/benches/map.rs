//! Mapping speed, single-threaded: back-projection of one 320×240 frame onto the LiDAR
//! ground map and its per-cell averaging (`observe_frame`, pixels/s), and the log-odds
//! fusion of that frame's cell samples into the tiled map (`TiledMap::fuse_all`, cells/s).
//! The ground map is the default world's size (0.4 m cells, 160 m × 120 m) with a 2 %
//! grade; the camera is the default calibration's, 1.45 m above the ground. There is no
//! outside implementation of this exact computation to compare with; the stage's own
//! throughput on the default world is in `map.json` (docs/BENCHMARKS.md).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use trackletmapper::annotate::ground::GroundMap;
use trackletmapper::map::observe::{observe_frame, ObserveConfig, PixelProbabilities, PixelRays};
use trackletmapper::map::tiles::TiledMap;
use trackletmapper::synth::run::calibration;
use trackletmapper::synth::world::{World, DEFAULT_WORLD};
use trackletmapper_core::grid::GridConfig;

fn bench(c: &mut Criterion) {
    let world = World::parse(Path::new("default.toml"), DEFAULT_WORLD).expect("default world");
    let calib = calibration(&world);
    let (w, h) = (calib.camera.width as usize, calib.camera.height as usize);
    let (gw, gh) = (400, 300);
    let mut ground = GroundMap {
        origin_x: -80.0,
        origin_y: -60.0,
        cell_size: 0.4,
        width: gw,
        height: gh,
        heights: vec![0.0; gw * gh],
        counts: vec![1; gw * gh],
    };
    for row in 0..gh {
        for col in 0..gw {
            let (x, _) = ground.cell_centre(col, row);
            ground.heights[row * gw + col] = 0.02 * x;
        }
    }
    let world_from_base = Isometry3::from_parts(
        Translation3::new(3.0, 1.0, 0.06),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    );
    let world_from_camera = world_from_base * calib.base_from_camera;
    let rays = PixelRays::new(&calib.camera);
    // A deterministic mix of class distributions.
    let probs: Vec<u8> = (0..w * h)
        .flat_map(|i| match (i / 7) % 3 {
            0 => [10, 200, 30, 15],
            1 => [5, 40, 190, 20],
            _ => [20, 60, 60, 115],
        })
        .collect();
    let p = PixelProbabilities {
        width: w,
        height: h,
        data: &probs,
    };
    let cfg = ObserveConfig::default();
    let frame = observe_frame(
        &rays,
        &world_from_camera,
        0.06,
        &ground,
        &p,
        None,
        0.2,
        &cfg,
    );
    println!(
        "frame: {} pixels fused, {} cells",
        frame.pixel_counts.fused,
        frame.cells.len()
    );

    let mut g = c.benchmark_group("map");
    g.sample_size(20);
    g.throughput(Throughput::Elements((w * h) as u64));
    g.bench_function("observe_frame_320x240", |b| {
        b.iter(|| {
            observe_frame(
                &rays,
                &world_from_camera,
                0.06,
                &ground,
                &p,
                None,
                0.2,
                &cfg,
            )
        })
    });
    g.throughput(Throughput::Elements(frame.cells.len() as u64));
    let mut map = TiledMap::new(0.2, GridConfig::DEFAULT);
    g.bench_function("fuse_frame_cells", |b| {
        b.iter(|| map.fuse_all(&frame.cells))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
