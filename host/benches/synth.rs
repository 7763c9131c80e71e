//! Synthetic-city sensor speed: camera frames per second at 320×240 and 640×480 and LiDAR
//! scans per second, single-threaded (criterion runs on the calling thread; no rayon).
//! Reference: the real sensors' rates (camera 5 Hz, LiDAR 10 Hz) — the ratio says how many
//! times faster than real time one core synthesises.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use trackletmapper::synth::agents;
use trackletmapper::synth::city::City;
use trackletmapper::synth::noise::Rng;
use trackletmapper::synth::render::{render, CameraModel, Lighting, ShadowMap};
use trackletmapper::synth::run::{calibration, robot_pose};
use trackletmapper::synth::world::{World, DEFAULT_WORLD};
use trackletmapper::synth::{lidar, scenery};

fn bench(c: &mut Criterion) {
    let world = World::parse(Path::new("default.toml"), DEFAULT_WORLD).expect("default world");
    let city = City::generate(&world.city, world.seed);
    let statics = scenery::generate(&city, world.seed);
    let run = world.runs.first().expect("a run").clone();
    let traffic = agents::generate(&city, &world, &run, 60.0);
    let light = Lighting::random(&mut Rng::new(3), world.light);
    let shadows = ShadowMap::build(&city, &statics, &light);
    let t = 20.0;
    let mut objects = statics.clone();
    for a in &traffic.agents {
        a.objects(&city, t, &mut objects);
    }
    let wfb = robot_pose(&city, &traffic, t);
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let mut wl = world.clone();
        wl.camera.width = w;
        wl.camera.height = h;
        let calib = calibration(&wl);
        let model = CameraModel::new(&calib.camera);
        let wfc = wfb * calib.base_from_camera;
        g.bench_function(format!("camera_frame_{w}x{h}"), |b| {
            b.iter(|| render(&city, &model, &objects, &shadows, &light, &wfc, 120.0, 7))
        });
    }
    let calib = calibration(&world);
    let wfl = wfb * calib.base_from_lidar;
    g.bench_function("lidar_scan_32x900", |b| {
        b.iter(|| lidar::scan(&city, &world.lidar, &objects, &wfl, 7))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
