//! The LiDAR ground map and the dense obstacle masks against ground truth.
//!
//! The pipeline code reads only sensor data; these tests compare it with what it must not
//! read: the synthetic city's analytic ground (`City::height_at`, regenerated from the
//! world file and its seed — an independent computation, not the recording), the BEV map
//! (`gt/bev.png`) to know which cells are road, sidewalk or crossing, the true poses for
//! the driven area, and `gt/labels` (0 = obstacle) for the masks.
//!
//! `small_world_*` synthesises `worlds/small.toml` into a temp dir (seconds) and asserts
//! bounds a little below the measured figures. The `#[ignore]`d `default_world_figures`
//! reads `out/default` (`trackletmapper synth --world worlds/default-v1.toml --out out/default`;
//! or `$TRACKLETMAPPER_DEFAULT_DATA`) and prints the figures
//! reported in `docs/fragments/ground.md`:
//!
//! ```text
//! cargo test --release -p trackletmapper --test annotate_ground -- --ignored --nocapture
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use trackletmapper::annotate::ground::{GroundConfig, GroundMap};
use trackletmapper::annotate::lidar::frame_lidar;
use trackletmapper::annotate::obstacles::{frame_geometry, ObstacleConfig};
use trackletmapper::recording::{layout, BevMap, Recording};
use trackletmapper::synth::city::City;
use trackletmapper::synth::world::{World, DEFAULT_WORLD, SMALL_WORLD};

/// Ground height errors over the driven area.
#[derive(Debug)]
struct GroundEval {
    /// Ground samples (BEV road / sidewalk / crossing, 0.2 m apart) within the radius.
    samples: usize,
    /// Share of them where the map has a height.
    coverage: f64,
    median_abs_m: f64,
    p95_abs_m: f64,
    /// Samples at least 0.6 m from a curb edge only.
    median_abs_off_curb_m: f64,
    p95_abs_off_curb_m: f64,
    /// Median map height on sidewalks minus on roads (off-curb samples).
    curb_step_m: f64,
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn eval_ground(rec: &Recording, map: &GroundMap, city: &City, radius_m: f64) -> GroundEval {
    let bev = BevMap::read(
        &rec.path(layout::GT_BEV_TOML),
        &rec.path(layout::GT_BEV_PNG),
    )
    .expect("gt bev");
    let gt_poses = rec.gt_poses().expect("gt poses");
    // BEV pixels (every second: 0.2 m) within radius_m of the true path.
    let (w, h) = (bev.width as usize, bev.height as usize);
    let mut near = vec![false; w * h];
    let mut last: Option<(f64, f64)> = None;
    let s = bev.cell_size;
    let rr = (radius_m / s).ceil() as i64;
    for p in gt_poses.poses() {
        let (x, y) = (p.pose.translation.x, p.pose.translation.y);
        if last.is_some_and(|(lx, ly)| (lx - x).hypot(ly - y) < 0.5) {
            continue;
        }
        last = Some((x, y));
        let c = ((x - bev.origin_x) / s).floor() as i64;
        let r = (h as i64 - 1) - ((y - bev.origin_y) / s).floor() as i64;
        for dr in (-rr..=rr).step_by(2) {
            for dc in (-rr..=rr).step_by(2) {
                let (cc, rw) = (c + dc, r + dr);
                if ((dc * dc + dr * dr) as f64) * s * s > radius_m * radius_m
                    || cc < 0
                    || rw < 0
                    || cc >= w as i64
                    || rw >= h as i64
                {
                    continue;
                }
                // Align to even pixels so overlapping discs pick the same samples.
                let (cc, rw) = ((cc & !1) as usize, (rw & !1) as usize);
                near[rw * w + cc] = true;
            }
        }
    }
    let (mut errs, mut errs_off, mut road, mut walk) = (vec![], vec![], vec![], vec![]);
    let mut samples = 0;
    for row in 0..h {
        for col in 0..w {
            let class = bev.cells[row * w + col];
            if !near[row * w + col] || !(1..=3).contains(&class) {
                continue;
            }
            samples += 1;
            let (x, y) = bev.cell_centre(col as u32, row as u32);
            let Some(z) = map.height_at(x, y) else {
                continue;
            };
            let truth = city.height_at(x, y);
            let e = (z - truth).abs();
            errs.push(e);
            let off_curb = [(-0.6, 0.0), (0.6, 0.0), (0.0, -0.6), (0.0, 0.6)]
                .iter()
                .all(|(dx, dy)| city.height_at(x + dx, y + dy) == truth);
            if off_curb {
                errs_off.push(e);
                if class == 1 {
                    road.push(z);
                } else if class == 2 && truth > 0.0 {
                    walk.push(z);
                }
            }
        }
    }
    let covered = errs.len();
    GroundEval {
        samples,
        coverage: covered as f64 / samples.max(1) as f64,
        median_abs_m: quantile(&mut errs, 0.5),
        p95_abs_m: quantile(&mut errs, 0.95),
        median_abs_off_curb_m: quantile(&mut errs_off, 0.5),
        p95_abs_off_curb_m: quantile(&mut errs_off, 0.95),
        curb_step_m: quantile(&mut walk, 0.5) - quantile(&mut road, 0.5),
    }
}

/// Per-pixel confusion of the LiDAR obstacle mask against `gt/labels == 0`.
#[derive(Debug, Default)]
struct ObstacleEval {
    frames: usize,
    tp: u64,
    /// Marked obstacle where the truth is ground (1, 2, 3) / unknown (255, the sky).
    fp_ground: u64,
    fp_sky: u64,
    /// Obstacle pixels missed where the dense depth is unknown / known.
    fn_no_depth: u64,
    fn_with_depth: u64,
    /// Seconds in frame_lidar and frame_geometry (single thread).
    lidar_s: f64,
    geometry_s: f64,
    /// Frames where step 6 found too few sky seeds.
    without_sky_model: u64,
}

impl ObstacleEval {
    fn precision(&self) -> f64 {
        self.tp as f64 / (self.tp + self.fp_ground + self.fp_sky).max(1) as f64
    }
    fn recall(&self) -> f64 {
        self.tp as f64 / (self.tp + self.fn_no_depth + self.fn_with_depth).max(1) as f64
    }
    fn report(&self, name: &str) -> String {
        let px = (self.tp + self.fp_ground + self.fp_sky + self.fn_no_depth + self.fn_with_depth)
            .max(1) as f64;
        format!(
            "{name}: {} frames, obstacle precision {:.1} %, recall {:.1} % \
             (FP on ground {:.2} %, FP in sky {:.2} %, FN without depth {:.2} %, FN with depth \
             {:.2} % of the pixels counted); frame_lidar {:.1} ms/frame, frame_geometry {:.1} \
             ms/frame; {} frames without a sky model",
            self.frames,
            100.0 * self.precision(),
            100.0 * self.recall(),
            100.0 * self.fp_ground as f64 / px,
            100.0 * self.fp_sky as f64 / px,
            100.0 * self.fn_no_depth as f64 / px,
            100.0 * self.fn_with_depth as f64 / px,
            1e3 * self.lidar_s / self.frames.max(1) as f64,
            1e3 * self.geometry_s / self.frames.max(1) as f64,
            self.without_sky_model,
        )
    }
}

fn eval_obstacles(
    rec: &Recording,
    map: &GroundMap,
    cfg: &ObstacleConfig,
    frames: impl Iterator<Item = usize>,
) -> ObstacleEval {
    let mut ev = ObstacleEval::default();
    for i in frames {
        let t0 = Instant::now();
        let Some(lidar) = frame_lidar(rec, i).expect("frame lidar") else {
            continue;
        };
        ev.lidar_s += t0.elapsed().as_secs_f64();
        let image = rec.image(i).expect("camera image");
        let t1 = Instant::now();
        let g = frame_geometry(rec, &lidar, map, Some(&image), cfg).expect("frame geometry");
        ev.geometry_s += t1.elapsed().as_secs_f64();
        ev.frames += 1;
        ev.without_sky_model += u64::from(cfg.sky_fill && g.sky_filled.is_none());
        let labels = rec.gt_labels(i).expect("gt labels");
        assert_eq!(labels.as_raw().len(), g.obstacle.len());
        for ((&l, &o), &d) in labels.as_raw().iter().zip(&g.obstacle).zip(&g.depth) {
            match (l == 0, o) {
                (true, true) => ev.tp += 1,
                (false, true) if l == 255 => ev.fp_sky += 1,
                (false, true) => ev.fp_ground += 1,
                (true, false) if d.is_nan() => ev.fn_no_depth += 1,
                (true, false) => ev.fn_with_depth += 1,
                (false, false) => {}
            }
        }
    }
    ev
}

fn city_of(world_toml: &str) -> (World, City) {
    let world = World::parse(Path::new("world.toml"), world_toml).expect("world parses");
    let city = City::generate(&world.city, world.seed);
    (world, city)
}

#[test]
fn small_world_ground_follows_curbs_and_obstacles_are_dense() {
    let (world, city) = city_of(SMALL_WORLD);
    let dir = tempfile::tempdir().unwrap();
    trackletmapper::synth::synthesize(&world, dir.path(), &|| {}).expect("synth small world");

    let rec = Recording::open(dir.path().join("train")).unwrap();
    let ticks = std::sync::atomic::AtomicUsize::new(0);
    let map = GroundMap::estimate(&rec, &GroundConfig::default(), &|| {
        ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(ticks.into_inner(), rec.lidar_times.len());
    let ev = eval_ground(&rec, &map, &city, 10.0);
    println!("small train ground: {ev:?}");
    // Measured (2026-12-15): 9141 samples, coverage 100 %, median 2.2 mm, p95 17 mm
    // (5.6 mm away from curbs), curb step 0.1206 m for a 0.12 m curb.
    assert!(ev.samples > 5_000, "{ev:?}");
    assert!(ev.coverage > 0.95, "coverage {ev:?}");
    assert!(ev.median_abs_m < 0.01, "median {ev:?}");
    assert!(ev.p95_abs_m < 0.05, "p95 {ev:?}");
    assert!(ev.median_abs_off_curb_m < 0.01, "median off curb {ev:?}");
    assert!(ev.p95_abs_off_curb_m < 0.02, "p95 off curb {ev:?}");
    // Not one plane: the sidewalks stand a curb above the roads.
    let curb = world.city.curb_height_m;
    assert!(
        (ev.curb_step_m - curb).abs() < 0.02,
        "curb step {} vs {curb}: {ev:?}",
        ev.curb_step_m
    );

    // Write and read back: the same map to the millimetre.
    let out = dir.path().join("annotation");
    map.write(&out).unwrap();
    let back = GroundMap::read(&out).unwrap();
    assert_eq!((back.width, back.height), (map.width, map.height));
    assert!(map
        .heights
        .iter()
        .zip(&back.heights)
        .all(|(a, b)| (a.is_nan() && b.is_nan()) || (a - b).abs() <= 5e-4 + 1e-9));

    // Obstacles on both runs, each with its own ground map.
    let cfg =
        ObstacleConfig::for_focal_length(rec.calibration.camera.fx, rec.calibration.camera.fy);
    let train = eval_obstacles(&rec, &map, &cfg, 0..rec.camera_times.len());
    println!("{}", train.report("small train"));
    let eval_rec = Recording::open(dir.path().join("eval")).unwrap();
    let eval_map = GroundMap::estimate(&eval_rec, &GroundConfig::default(), &|| {}).unwrap();
    let eval = eval_obstacles(&eval_rec, &eval_map, &cfg, 0..eval_rec.camera_times.len());
    println!("{}", eval.report("small eval"));
    // Measured (2026-12-15): train 99.9 % / 93.0 %, eval 99.6 % / 84.1 % (precision /
    // recall); without step 6 (the image above the horizon) eval recall was 79.0 %.
    for (name, e, min_recall) in [("train", &train, 0.88), ("eval", &eval, 0.81)] {
        assert!(e.frames > 5, "{name}: {e:?}");
        assert!(e.precision() > 0.97, "{name} precision: {}", e.report(name));
        assert!(e.recall() > min_recall, "{name} recall: {}", e.report(name));
    }
}

fn default_data() -> PathBuf {
    std::env::var_os("TRACKLETMAPPER_DEFAULT_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../out/default")))
}

#[test]
#[ignore = "reads the default world's recordings (out/default); run with --release"]
fn default_world_figures() {
    let (_, city) = city_of(DEFAULT_WORLD);
    let cfg = GroundConfig::default();
    for run in ["train", "eval"] {
        let rec = Recording::open(default_data().join(run)).unwrap();
        let t0 = Instant::now();
        let map = GroundMap::estimate(&rec, &cfg, &|| {}).unwrap();
        let wall = t0.elapsed().as_secs_f64();
        // Single-thread cost per scan, on a sample of scans.
        let sample: Vec<usize> = (0..rec.lidar_times.len()).step_by(20).collect();
        let t1 = Instant::now();
        for &s in &sample {
            GroundMap::scan_observations(&rec, s, &cfg).unwrap();
        }
        let per_scan = t1.elapsed().as_secs_f64() / sample.len() as f64;
        println!(
            "{run}: GroundMap::estimate {} scans in {wall:.2} s wall ({} threads), {:.2} ms/scan \
             single-thread (read + transform + grid); map {}x{} cells, {} known",
            rec.lidar_times.len(),
            rayon::current_num_threads(),
            1e3 * per_scan,
            map.width,
            map.height,
            map.known_cells()
        );
        for radius in [10.0, 20.0] {
            let ev = eval_ground(&rec, &map, &city, radius);
            println!("{run}: ground within {radius} m of the path: {ev:?}");
        }
        let step = if run == "train" { 6 } else { 2 };
        let ocfg =
            ObstacleConfig::for_focal_length(rec.calibration.camera.fx, rec.calibration.camera.fy);
        let ev = eval_obstacles(&rec, &map, &ocfg, (0..rec.camera_times.len()).step_by(step));
        println!("{}", ev.report(&format!("{run} (every {step}th frame)")));
    }
}

/// The obstacle figures of one default-world run, for measuring a change:
/// `TRACKLETMAPPER_OBST_RUN` (train), `TRACKLETMAPPER_OBST_STEP` (every 3rd frame) and
/// `TRACKLETMAPPER_OBST_CFG` (TOML overriding [`ObstacleConfig`] fields, e.g.
/// `sky_fill = false`).
#[test]
#[ignore = "reads the default world's recordings (out/default); run with --release"]
fn default_world_obstacles() {
    let var = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_string());
    let run = var("TRACKLETMAPPER_OBST_RUN", "train");
    let step: usize = var("TRACKLETMAPPER_OBST_STEP", "3").parse().unwrap();
    let rec = Recording::open(default_data().join(&run)).unwrap();
    let map = GroundMap::estimate(&rec, &GroundConfig::default(), &|| {}).unwrap();
    let base =
        ObstacleConfig::for_focal_length(rec.calibration.camera.fx, rec.calibration.camera.fy);
    let mut table: toml::Table = toml::from_str(&toml::to_string(&base).unwrap()).unwrap();
    let overrides: toml::Table = toml::from_str(&var("TRACKLETMAPPER_OBST_CFG", "")).unwrap();
    table.extend(overrides);
    let cfg: ObstacleConfig = table.try_into().unwrap();
    let ev = eval_obstacles(&rec, &map, &cfg, (0..rec.camera_times.len()).step_by(step));
    println!("{}", ev.report(&format!("{run} (every {step}th frame)")));
}
