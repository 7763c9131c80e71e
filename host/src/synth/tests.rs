//! Determinism and geometric consistency of synthesised recordings, checked through the
//! recorded files only (calibration, poses, depth, labels, BEV map, scans).

use std::path::Path;

use nalgebra::{Isometry3, Point3};

use super::world::{World, SMALL_WORLD};
use crate::recording::Recording;

fn small(frames: [u32; 2]) -> World {
    let mut w =
        World::parse(Path::new("worlds/small.toml"), SMALL_WORLD).expect("small world parses");
    for (r, f) in w.runs.iter_mut().zip(frames) {
        r.camera_frames = f;
    }
    w
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(dir)
                    .expect("prefix")
                    .to_string_lossy()
                    .into_owned();
                out.push((rel, std::fs::read(&p).expect("read")));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_world_and_seed_give_byte_identical_recordings() {
    let world = small([6, 3]);
    let (a, b, c) = (
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
    );
    super::synthesize(&world, a.path(), &|| {}).expect("synth a");
    // A different thread count must not change a byte.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    pool.install(|| super::synthesize(&world, b.path(), &|| {}))
        .expect("synth b");
    let fa = files(a.path());
    let fb = files(b.path());
    assert!(
        fa.len() > 30,
        "expected a full recording, got {} files",
        fa.len()
    );
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs with the same seed");
    }
    // Another seed gives another recording.
    let mut other = world.clone();
    other.seed += 1;
    super::synthesize(&other, c.path(), &|| {}).expect("synth c");
    let fc = files(c.path());
    let img = "train/camera/images/000000.png";
    let get = |f: &[(String, Vec<u8>)]| f.iter().find(|(n, _)| n == img).map(|(_, d)| d.clone());
    assert_ne!(get(&fa), get(&fc));
}

fn f32_iso(i: &Isometry3<f64>) -> Isometry3<f32> {
    i.cast::<f32>()
}

#[test]
fn lidar_depth_labels_and_bev_agree() {
    let world = small([12, 1]);
    let dir = tempfile::tempdir().expect("tmp");
    super::synthesize(&world, dir.path(), &|| {}).expect("synth");
    let rec = Recording::open(dir.path().join("train")).expect("open");
    let cam = rec.calibration.pinhole().expect("camera");
    let gt_poses = rec.gt_poses().expect("gt poses");
    let tracks = rec.gt_tracks().expect("tracks");
    let bev = rec.gt_bev().expect("bev");
    let (w, h) = (
        rec.calibration.camera.width as usize,
        rec.calibration.camera.height as usize,
    );
    // Re-centre at the first pose in f64 before going to f32, as every stage does.
    let origin = gt_poses
        .poses()
        .first()
        .map(|p| p.pose.translation.vector)
        .expect("poses");
    let recentre = |p: Isometry3<f64>| {
        let mut q = p;
        q.translation.vector -= origin;
        q
    };
    let (mut checked, mut agree) = (0usize, 0usize);
    for (li, &tl) in rec.lidar_times.iter().enumerate() {
        let Some((ci, &tc)) = rec
            .camera_times
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - tl).abs().total_cmp(&(b.1 - tl).abs()))
        else {
            continue;
        };
        if (tc - tl).abs() > 0.1 {
            continue;
        }
        let depth = rec.gt_depth(ci).expect("depth");
        let boxes: Vec<_> = tracks
            .iter()
            .filter(|d| d.frame as usize == ci + 1)
            .collect();
        let world_from_lidar =
            recentre(gt_poses.interpolate(tl).expect("pose") * rec.calibration.base_from_lidar);
        let camera_from_world =
            recentre(gt_poses.interpolate(tc).expect("pose") * rec.calibration.base_from_camera)
                .inverse();
        let camera_from_lidar = f32_iso(&(camera_from_world * world_from_lidar));
        for p in rec.scan(li).expect("scan") {
            let pc = camera_from_lidar * Point3::new(p.x, p.y, p.z);
            let Ok(ip) = cam.project_in_camera(&pc) else {
                continue;
            };
            let (u, v) = (ip.u, ip.v);
            if !(u >= 0.0 && v >= 0.0 && u < (w - 1) as f32 && v < (h - 1) as f32) {
                continue;
            }
            // Dynamic objects (and parked cars) move between the two timestamps or are
            // not part of the static scene: skip points inside any ground-truth box.
            if boxes.iter().any(|b| {
                u as f64 >= b.left - 2.0
                    && u as f64 <= b.left + b.width + 2.0
                    && v as f64 >= b.top - 2.0
                    && v as f64 <= b.top + b.height + 2.0
            }) {
                continue;
            }
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            let n = [
                depth[v0 * w + u0],
                depth[v0 * w + u0 + 1],
                depth[(v0 + 1) * w + u0],
                depth[(v0 + 1) * w + u0 + 1],
            ];
            let (lo, hi) = n
                .iter()
                .fold((f32::MAX, 0.0f32), |a, &d| (a.0.min(d), a.1.max(d)));
            // Away from depth edges: the four neighbours lie on one smooth surface.
            if lo <= 0.0 || hi / lo > 1.08 {
                continue;
            }
            // Inverse depth is bilinear across a plane in image space.
            let (fu, fv) = (u - u0 as f32, v - v0 as f32);
            let inv = |d: f32| 1.0 / d;
            let top = inv(n[0]) + (inv(n[1]) - inv(n[0])) * fu;
            let bot = inv(n[2]) + (inv(n[3]) - inv(n[2])) * fu;
            let d_gt = 1.0 / (top + (bot - top) * fv);
            checked += 1;
            if ((ip.depth - d_gt) / d_gt).abs() <= 0.02 {
                agree += 1;
            }
        }
    }
    assert!(checked > 5000, "too few LiDAR points checked: {checked}");
    let share = agree as f64 / checked as f64;
    eprintln!("LiDAR/depth agreement: {share:.4} of {checked} static points within 2 %");
    assert!(
        share >= 0.99,
        "LiDAR/depth agreement {share:.4} on {checked} points"
    );

    // Ground pixels: label from the BEV map at the unprojected depth vs the rendered label.
    let (mut ground, mut same) = (0usize, 0usize);
    for ci in 0..rec.camera_times.len() {
        let labels = rec.gt_labels(ci).expect("labels");
        let depth = rec.gt_depth(ci).expect("depth");
        let world_from_camera = gt_poses.interpolate(rec.camera_times[ci]).expect("pose")
            * rec.calibration.base_from_camera;
        for v in 0..h {
            for u in 0..w {
                let l = labels.as_raw()[v * w + u];
                let d = depth[v * w + u];
                if !(1..=3).contains(&l) || d <= 0.0 {
                    continue;
                }
                let Ok((xn, yn)) = cam.normalized(u as f32, v as f32) else {
                    continue;
                };
                let p = world_from_camera
                    * Point3::new(xn as f64 * d as f64, yn as f64 * d as f64, d as f64);
                ground += 1;
                if bev.at(p.x, p.y) == Some(l) {
                    same += 1;
                }
            }
        }
    }
    let share = same as f64 / ground as f64;
    eprintln!("BEV/label agreement: {share:.4} of {ground} ground pixels");
    assert!(ground > 100_000, "too few ground pixels: {ground}");
    assert!(
        share >= 0.99,
        "BEV/label agreement {share:.4} on {ground} ground pixels"
    );
}

#[test]
fn world_file_errors_name_the_place() {
    let e = World::parse(
        Path::new("w.toml"),
        "name = \"x\"\n[city]\nblocks_x = 2\nbloks_y = 3\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("w.toml: line 4") && e.contains("bloks_y"), "{e}");
    let e = World::parse(Path::new("w.toml"), "[camera]\nwidth = 4000\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("w.toml: field camera.width"), "{e}");
    World::parse(Path::new("default.toml"), super::world::DEFAULT_WORLD)
        .expect("default world parses");
    let e = World::parse(Path::new("w.toml"), "light = \"night\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("w.toml: line 1") && e.contains("dusk"), "{e}");
    let e = World::parse(Path::new("w.toml"), "[city]\npavings = []\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("field city.pavings"), "{e}");
}

/// The cross-city worlds (issue 17) must differ from the default world in what a new city
/// and robot change: layout, camera mount, light, paving and facades, detector.
#[test]
fn bundled_worlds_parse_and_differ_from_the_default_in_layout_camera_light_and_detector() {
    use super::world::LightPreset;
    let default = World::parse(Path::new("default.toml"), super::world::DEFAULT_WORLD)
        .expect("default world parses");
    for (name, text) in [
        (
            "worlds/suburb.toml",
            include_str!("../../../worlds/suburb.toml"),
        ),
        (
            "worlds/oldtown.toml",
            include_str!("../../../worlds/oldtown.toml"),
        ),
    ] {
        let w = World::parse(Path::new(name), text).expect(name);
        assert_ne!(w.seed, default.seed, "{name}: layout seed");
        assert_ne!(
            w.city.block_max_m, default.city.block_max_m,
            "{name}: blocks"
        );
        assert_ne!(
            w.city.plaza_share, default.city.plaza_share,
            "{name}: plazas"
        );
        assert_ne!(
            w.camera.position_m[2], default.camera.position_m[2],
            "{name}: height"
        );
        assert_ne!(
            w.camera.pitch_deg, default.camera.pitch_deg,
            "{name}: pitch"
        );
        assert_ne!(
            w.camera.hfov_deg, default.camera.hfov_deg,
            "{name}: field of view"
        );
        assert_ne!(w.light, LightPreset::Varied, "{name}: light");
        assert_ne!(w.city.pavings, default.city.pavings, "{name}: pavings");
        assert_ne!(w.city.facades, default.city.facades, "{name}: facades");
        assert_ne!(w.detector, default.detector, "{name}: detector");
    }
}

#[test]
fn light_presets_draw_the_same_numbers_and_dusk_is_darker_and_warmer() {
    use super::noise::Rng;
    use super::render::Lighting;
    use super::world::LightPreset;
    let draw = |preset| {
        let mut rng = Rng::new(42);
        let light = Lighting::random(&mut rng, preset);
        (light, rng.f64())
    };
    let (varied, next) = draw(LightPreset::Varied);
    for preset in [LightPreset::Sunny, LightPreset::Overcast, LightPreset::Dusk] {
        assert_eq!(
            draw(preset).1,
            next,
            "{preset:?} consumed other random numbers"
        );
    }
    let (dusk, _) = draw(LightPreset::Dusk);
    let (sunny, _) = draw(LightPreset::Sunny);
    assert!(
        dusk.sun[2] < 12f64.to_radians().sin() + 1e-9,
        "{:?}",
        dusk.sun
    );
    assert!(dusk.ambient[1] < sunny.ambient[1]);
    assert!(dusk.sun_colour[0] > dusk.sun_colour[2] * 2.0);
    assert_eq!(varied.seed, sunny.seed);
}

#[test]
fn texture_is_not_colour_separable_per_pixel() {
    // Asphalt sidewalks and plain asphalt crossings must exist in the layout palette, so
    // colour alone cannot separate road, crossing and sidewalk.
    let world =
        World::parse(Path::new("default.toml"), super::world::DEFAULT_WORLD).expect("default");
    let city = super::city::City::generate(&world.city, world.seed);
    let signal = city
        .crossings
        .iter()
        .filter(|c| c.kind == super::city::CrossingKind::Signal)
        .count();
    let zebra = city
        .crossings
        .iter()
        .filter(|c| c.kind == super::city::CrossingKind::Zebra)
        .count();
    assert!(signal > 0 && zebra > 0, "signal {signal} zebra {zebra}");
    assert!(city
        .blocks
        .iter()
        .any(|b| b.kind == super::city::BlockKind::Plaza));
}

/// Issue 36: every draw comes from a stream of its own. Adding a run, or changing one run's
/// traffic, leaves the city and every other run byte-identical, and within the changed run
/// the robot's route, the parked cars and the agents that were there before stay as they
/// were.
#[test]
fn runs_and_traffic_draw_from_streams_of_their_own() {
    use super::agents::FIRST_ID;
    let mut world = small([6, 3]);
    world.streams = super::world::StreamScheme::Independent;
    let mut changed = world.clone();
    let extra = super::world::RunConfig {
        name: "extra".into(),
        seed: 77,
        camera_frames: 3,
        ..Default::default()
    };
    changed.runs.push(extra);
    let eval = changed.runs.get_mut(1).expect("eval run");
    let vehicles = eval.vehicles.unwrap_or(world.traffic.vehicles);
    eval.vehicles = Some(vehicles * 3);
    eval.pedestrians = Some(world.traffic.pedestrians + 5);
    let (a, b) = (
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
    );
    super::synthesize(&world, a.path(), &|| {}).expect("synth a");
    super::synthesize(&changed, b.path(), &|| {}).expect("synth b");

    // The untouched run: every file the same.
    let (fa, fb) = (
        files(&a.path().join("train")),
        files(&b.path().join("train")),
    );
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(
            da == db,
            "train/{na} changed when another run was added or changed"
        );
    }

    // The run with more traffic: the same route, city and earlier agents.
    let (ra, rb) = (
        Recording::open(a.path().join("eval")).expect("open a"),
        Recording::open(b.path().join("eval")).expect("open b"),
    );
    let read = |p: &Path| std::fs::read(p).expect("read");
    for file in ["poses.txt", "gt/poses.txt", "gt/bev.png"] {
        assert!(
            read(&a.path().join("eval").join(file)) == read(&b.path().join("eval").join(file)),
            "eval/{file} changed with the run's traffic"
        );
    }
    let (aa, ab) = (
        ra.gt_agents().expect("agents a"),
        rb.gt_agents().expect("agents b"),
    );
    let old_ids = |id: i64| {
        let id = id as u32;
        (id >= FIRST_ID[0] && id < FIRST_ID[0] + world.traffic.pedestrians)
            || (id >= FIRST_ID[1] && id < FIRST_ID[1] + vehicles)
            || id >= FIRST_ID[2]
    };
    let kept: Vec<_> = ab.iter().filter(|s| old_ids(s.id)).collect();
    assert_eq!(
        kept.len(),
        aa.len(),
        "the run's earlier agents must all be there"
    );
    for (x, y) in aa.iter().zip(kept) {
        assert_eq!(x, y, "an agent of the run changed with more traffic");
    }
    assert!(ab.iter().any(|s| s.id as u32 >= FIRST_ID[2]), "parked cars");
    assert!(ab.len() > aa.len(), "more traffic must show in the run");
}

/// Shared-stream worlds (the first worlds, `streams = "shared"`) number all agents in one
/// sequence and take no routes to avoid.
#[test]
fn shared_streams_keep_the_first_worlds_numbering() {
    let world = small([3, 1]);
    assert_eq!(world.streams, super::world::StreamScheme::Shared);
    let city = super::city::City::generate(&world.city, world.seed);
    let run = world.runs.first().expect("run").clone();
    let traffic = super::agents::generate(&city, &world, &run, 5.0);
    let ids: Vec<u32> = traffic.agents.iter().map(|a| a.id).collect();
    let expected: Vec<u32> = (1..=ids.len() as u32).collect();
    assert_eq!(ids, expected);
    let text = "streams = \"shared\"\n[[runs]]\nname = \"a\"\n[[runs]]\nname = \"b\"\navoid_routes_of = [\"a\"]\n";
    let e = World::parse(Path::new("w.toml"), text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("field runs[1].avoid_routes_of"), "{e}");
}

/// Held-out runs keep off the routes of the runs they avoid; naming a missing run, the run
/// itself, or a run that avoids others is refused.
#[test]
fn held_out_routes_avoid_the_training_routes() {
    let world = World::parse(Path::new("default.toml"), super::world::DEFAULT_WORLD)
        .expect("default world parses");
    let city = super::city::City::generate(&world.city, world.seed);
    let mut held_out = 0;
    for run in world.runs.iter().filter(|r| !r.avoid_routes_of.is_empty()) {
        let traffic =
            super::agents::generate(&city, &world, run, super::run::duration(&world, run));
        let shared = traffic
            .stats
            .route_shared_with_avoided
            .expect("avoids runs");
        assert!(
            shared < 0.2,
            "{}: {:.0} % on avoided routes",
            run.name,
            100.0 * shared
        );
        held_out += 1;
    }
    assert_eq!(held_out, 2, "the default world has two held-out runs");
    let t = super::agents::generate(&city, &world, world.runs.first().expect("run"), 60.0).stats;
    assert!(
        (10.0..=150.0).contains(&t.pedestrians_per_sidewalk_km)
            && (1.0..=30.0).contains(&t.vehicles_per_lane_km),
        "{t:?}"
    );
    for (text, expected) in [
        ("[[runs]]\nname = \"a\"\navoid_routes_of = [\"b\"]\n", "names of runs"),
        ("[[runs]]\nname = \"a\"\navoid_routes_of = [\"a\"]\n", "other runs"),
        (
            "[[runs]]\nname = \"a\"\navoid_routes_of = [\"b\"]\n[[runs]]\nname = \"b\"\navoid_routes_of = [\"c\"]\n[[runs]]\nname = \"c\"\n",
            "other runs that avoid no routes",
        ),
    ] {
        let e = World::parse(Path::new("w.toml"), text).unwrap_err().to_string();
        assert!(e.contains(expected), "{e}");
    }
}
