//! `plan` against outside references.
//!
//! * `routes_equal_scipy_dijkstra_and_are_legal` — random map_server maps (all modes,
//!   negate, a TrackletMapper raw-cost export) with start/goal pairs and optimal costs from
//!   `scipy.sparse.csgraph.dijkstra` on the same costmap and integer cost model
//!   (`scripts/reference/plan_dijkstra_scipy.py`): the costmaps equal, the costs equal,
//!   every path is legal and its re-summed cost is the reported one.
//! * `map_server_reading_follows_nav2` — fixtures written by
//!   `scripts/reference/map_server_fixtures.py`, a Python transcription of nav2's
//!   `loadMapFromFile` and `StaticLayer::interpretValue` (PGM P5/P2, PNG L/LA/RGB/RGBA;
//!   trinary, scale, raw; negate; thresholds).
//! * bad inputs name the file, field or coordinate.
//! * `default_world_routes` — `#[ignore]`d: routes between poses of the default world's
//!   recording on a map, the share of path cells per ground-truth class.

use std::path::{Path, PathBuf};

use serde_json::Value;
use trackletmapper::map::export::{CostmapConfig, Raster};
use trackletmapper::map::observe::CellSample;
use trackletmapper::map::tiles::TiledMap;
use trackletmapper::plan::map_server::{read_map_server, PixelMeaning};
use trackletmapper::plan::route::{
    plan_routes, CostGrid, MapServerSettings, MapSource, PlanSettings, Planner, Route,
    RouteRequest, RouteStatus,
};
use trackletmapper_core::grid::{CellCoord, GridConfig};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/plan")
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

/// Checks that a route is a legal 8-connected path on `grid` from start to goal with no
/// impassable cell and no corner cutting, and returns its re-summed cost.
fn check_path(grid: &CostGrid, route: &Route, base: u64) -> u64 {
    let cells: Vec<CellCoord> = route
        .cells
        .iter()
        .map(|c| CellCoord::new(c[0], c[1]))
        .collect();
    assert_eq!(cells.first().map(|c| [c.x, c.y]), Some(route.start_cell));
    assert_eq!(cells.last().map(|c| [c.x, c.y]), Some(route.goal_cell));
    let passable = |c: CellCoord| grid.cost(c).is_some_and(|v| v < 253);
    let mut cost = 0u64;
    let mut length = 0.0;
    for c in &cells {
        assert!(passable(*c), "path cell {c:?} is impassable or outside");
    }
    for w in cells.windows(2) {
        let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
        assert!(
            dx.abs() <= 1 && dy.abs() <= 1 && (dx, dy) != (0, 0),
            "step {w:?}"
        );
        let diagonal = dx != 0 && dy != 0;
        if diagonal {
            assert!(
                passable(CellCoord::new(w[0].x + dx, w[0].y))
                    && passable(CellCoord::new(w[0].x, w[0].y + dy)),
                "corner cut at {w:?}"
            );
        }
        let l = if diagonal { 1414 } else { 1000 };
        cost += l * (base + u64::from(grid.cost(w[1]).expect("inside")));
        length += if diagonal {
            std::f64::consts::SQRT_2
        } else {
            1.0
        };
    }
    assert!((route.length_m - length * grid.resolution).abs() < 1e-9);
    for (c, p) in cells.iter().zip(&route.poses) {
        let (x, y) = grid.centre(*c);
        assert!((p[0] - x).abs() < 1e-9 && (p[1] - y).abs() < 1e-9);
        assert_eq!(
            grid.cell_of(p[0], p[1]),
            Some(*c),
            "a pose is its cell's centre"
        );
    }
    cost
}

fn as_u8s(v: &Value) -> Vec<u8> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_u64().expect("u8") as u8)
        .collect()
}

fn point(v: &Value) -> (f64, f64) {
    (v[0].as_f64().expect("x"), v[1].as_f64().expect("y"))
}

#[test]
fn routes_equal_scipy_dijkstra_and_are_legal() {
    let dir = fixtures().join("dijkstra");
    let cases = json(&dir.join("cases.json"));
    let settings = PlanSettings::default();
    assert_eq!(cases["base"].as_u64(), Some(u64::from(settings.base)));
    assert_eq!(
        cases["unknown_cost"].as_u64(),
        Some(u64::from(settings.map_server.unknown_cost))
    );
    let (mut compared, mut unreachable) = (0, 0);
    for m in cases["maps"].as_array().expect("maps") {
        let yaml = dir.join(m["yaml"].as_str().expect("yaml"));
        let map = read_map_server(&yaml, PixelMeaning::Auto).expect("read");
        let grid = CostGrid::from_map_server(&map, &settings.map_server).expect("grid");
        assert_eq!(
            grid.costs,
            as_u8s(&m["costs"]),
            "{}: costmap",
            yaml.display()
        );
        let mut planner = Planner::new(&grid, &settings).expect("planner");
        for r in m["routes"].as_array().expect("routes") {
            let req = RouteRequest {
                start: point(&r["start"]),
                goal: point(&r["goal"]),
            };
            let s = grid
                .endpoint("start", req.start.0, req.start.1)
                .expect("start");
            let g = grid.endpoint("goal", req.goal.0, req.goal.1).expect("goal");
            assert_eq!(
                [s.x, s.y],
                [
                    r["start_cell"][0].as_i64().unwrap() as i32,
                    r["start_cell"][1].as_i64().unwrap() as i32
                ]
            );
            assert_eq!(
                [g.x, g.y],
                [
                    r["goal_cell"][0].as_i64().unwrap() as i32,
                    r["goal_cell"][1].as_i64().unwrap() as i32
                ]
            );
            let route = planner.plan(&grid, &req, s, g).expect("plan");
            match r["cost"].as_u64() {
                None => {
                    assert_eq!(route.status, RouteStatus::NoPath, "{}: {r}", yaml.display());
                    unreachable += 1;
                }
                Some(expected) => {
                    assert_eq!(route.status, RouteStatus::Ok, "{}: {r}", yaml.display());
                    assert_eq!(route.cost, expected, "{}: {r}", yaml.display());
                    assert_eq!(
                        check_path(&grid, &route, u64::from(settings.base)),
                        route.cost
                    );
                    compared += 1;
                }
            }
        }
    }
    assert!(
        compared >= 100 && unreachable >= 3,
        "{compared} / {unreachable}"
    );
}

#[test]
fn plan_routes_writes_outputs_and_its_costmap_reads_back() {
    let dir = fixtures().join("dijkstra");
    let cases = json(&dir.join("cases.json"));
    let m = &cases["maps"][0];
    let r = &m["routes"][0];
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("plan");
    let yaml = dir.join(m["yaml"].as_str().expect("yaml"));
    let req = RouteRequest {
        start: point(&r["start"]),
        goal: point(&r["goal"]),
    };
    let report = plan_routes(
        &MapSource::MapServer(yaml),
        &[req.clone(), req],
        &PlanSettings::default(),
        &out,
    )
    .expect("plan");
    assert_eq!(report.routes.len(), 2);
    assert_eq!(Some(report.routes[0].cost), r["cost"].as_u64());
    let written = json(&out.join("routes.json"));
    assert_eq!(written["routes"][1]["cost"].as_u64(), r["cost"].as_u64());
    assert_eq!(written["routes"][0]["status"], "ok");
    assert!(image::open(out.join("routes.png")).is_ok());
    // The exported costmap is the planner's, read back as costs (auto-detected).
    let back = read_map_server(&out.join("costmap.yaml"), PixelMeaning::Auto).expect("read back");
    assert!(back.pixels_are_costs);
    assert_eq!(back.costs, as_u8s(&m["costs"]));
    assert_eq!(
        (back.width, back.height),
        (report.map.width, report.map.height)
    );
}

#[test]
fn map_server_reading_follows_nav2() {
    let dir = fixtures().join("map_server");
    let expected = json(&dir.join("expected.json"));
    let cases = expected["cases"].as_array().expect("cases");
    assert!(cases.len() >= 37);
    for c in cases {
        let yaml = dir.join(c["yaml"].as_str().expect("yaml"));
        let m = read_map_server(&yaml, PixelMeaning::Auto).expect("read");
        let what = yaml.display().to_string();
        assert_eq!(m.width as u64, c["width"].as_u64().unwrap(), "{what}");
        assert_eq!(m.height as u64, c["height"].as_u64().unwrap(), "{what}");
        assert_eq!(
            m.yaml.resolution,
            c["resolution"].as_f64().unwrap(),
            "{what}"
        );
        assert_eq!(m.yaml.origin[0], c["origin"][0].as_f64().unwrap(), "{what}");
        assert_eq!(m.yaml.origin[1], c["origin"][1].as_f64().unwrap(), "{what}");
        match c["occupancy"].as_array() {
            Some(occ) => {
                let occ: Vec<i8> = occ.iter().map(|v| v.as_i64().unwrap() as i8).collect();
                assert_eq!(m.occupancy.as_deref(), Some(&occ[..]), "{what}: occupancy");
                assert!(!m.pixels_are_costs);
            }
            None => assert!(m.pixels_are_costs, "{what}: a TrackletMapper export"),
        }
        assert_eq!(m.costs, as_u8s(&c["costs"]), "{what}: costs");
    }
    // Read as occupancy, our own export follows nav2 (values > 100 unknown).
    let ours =
        read_map_server(&dir.join("ours_costs.yaml"), PixelMeaning::Occupancy).expect("read");
    let occ = ours.occupancy.expect("occupancy");
    let raw = as_u8s(&cases.last().unwrap()["costs"]);
    for (o, r) in occ.iter().zip(&raw) {
        assert_eq!(*o, if *r <= 100 { *r as i8 } else { -1 });
    }
}

/// nav2's own test map (`nav2_map_server/test/testmap.*`, and a JPEG of it written by
/// OpenCV: `scripts/reference/nav2_testmap_fixtures.py`) reads to nav2's expected
/// OccupancyGrid (`test_constants.cpp`) from every image format; nav2's `testmap.yaml`
/// itself, with its yaw of 1 rad, is refused with the reason.
#[test]
fn nav2_testmap_loads_in_every_image_format() {
    let dir = fixtures().join("map_server/nav2");
    let expected = json(&dir.join("expected.json"));
    let cells: Vec<i8> = expected["occupancy"]
        .as_array()
        .expect("occupancy")
        .iter()
        .map(|v| v.as_i64().expect("cell") as i8)
        .collect();
    for ext in ["png", "bmp", "pgm", "jpg"] {
        let yaml = dir.join(format!("testmap_{ext}.yaml"));
        let m = read_map_server(&yaml, PixelMeaning::Auto).unwrap_or_else(|e| panic!("{ext}: {e}"));
        assert_eq!((m.width, m.height), (10, 10), "{ext}");
        assert_eq!(m.yaml.resolution, 0.1, "{ext}");
        assert_eq!(&m.yaml.origin[..2], &[2.0, 3.0], "{ext}");
        assert_eq!(
            m.occupancy.as_deref(),
            Some(&cells[..]),
            "{ext}: nav2's cells"
        );
    }
    let e = read_map_server(&dir.join("testmap.yaml"), PixelMeaning::Auto)
        .expect_err("yaw 1")
        .to_string();
    assert!(
        e.contains("testmap.yaml") && e.contains("yaw 1 rad is not supported"),
        "{e}"
    );
}

fn error_of(yaml: &str) -> String {
    let p = fixtures().join("map_server/bad").join(yaml);
    read_map_server(&p, PixelMeaning::Auto)
        .expect_err(yaml)
        .to_string()
}

#[test]
fn bad_map_server_inputs_name_file_and_field() {
    let e = error_of("yaw.yaml");
    assert!(
        e.contains("yaw.yaml") && e.contains("origin") && e.contains("yaw 0.5"),
        "{e}"
    );
    let e = error_of("nan_origin.yaml");
    assert!(
        e.contains("nan_origin.yaml") && e.contains("origin") && e.contains("NaN"),
        "{e}"
    );
    let e = error_of("no_resolution.yaml");
    assert!(
        e.contains("no_resolution.yaml") && e.contains("resolution: missing"),
        "{e}"
    );
    let e = error_of("deep.yaml");
    assert!(
        e.contains("deep.pgm") && e.contains("maxval") && e.contains("16-bit"),
        "{e}"
    );
    let e = error_of("two_origin.yaml");
    assert!(e.contains("origin") && e.contains("2 elements"), "{e}");
    let e = read_map_server(Path::new("/nonexistent/map.yaml"), PixelMeaning::Auto)
        .expect_err("missing")
        .to_string();
    assert!(e.contains("/nonexistent/map.yaml"), "{e}");
}

#[test]
fn goals_in_obstacles_or_outside_are_errors_naming_the_coordinate() {
    let dir = fixtures().join("dijkstra");
    let cases = json(&dir.join("cases.json"));
    let m = &cases["maps"][0];
    let yaml = dir.join(m["yaml"].as_str().expect("yaml"));
    let map = read_map_server(&yaml, PixelMeaning::Auto).expect("read");
    let grid = CostGrid::from_map_server(&map, &MapServerSettings::default()).expect("grid");
    let lethal = (0..grid.width * grid.height)
        .find(|&i| grid.costs[i] >= 253)
        .expect("a lethal cell");
    let (x, y) = grid.centre(CellCoord::new(
        (lethal % grid.width) as i32,
        (lethal / grid.width) as i32,
    ));
    let free = &m["routes"][0]["start"];
    let start = point(free);
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = |goal: (f64, f64)| {
        plan_routes(
            &MapSource::MapServer(yaml.clone()),
            &[RouteRequest { start, goal }],
            &PlanSettings::default(),
            &tmp.path().join("out"),
        )
        .expect_err("bad goal")
        .to_string()
    };
    let e = run((x, y));
    assert!(
        e.contains("route 1: goal")
            && e.contains(&format!("({x}, {y}) m"))
            && e.contains("obstacle"),
        "{e}"
    );
    let (x0, _, y0, _) = grid.extent();
    let e = run((x0 - 0.01, y0 + 0.01));
    assert!(
        e.contains("route 1: goal") && e.contains("outside the map"),
        "{e}"
    );
    assert!(
        !tmp.path().join("out").exists(),
        "nothing is written on a bad endpoint"
    );
}

/// A pipeline map's planning costmap equals `map`'s exported costmap on every observed
/// cell (one code path: the core's table and smoothing), unobserved cells cost the unknown cost.
#[test]
fn pipeline_costmap_matches_the_map_export() {
    let mut m = TiledMap::new(0.2, GridConfig::DEFAULT);
    let probs = [
        [0.9, 0.05, 0.03, 0.02],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for x in -10..12 {
        for y in 3..17 {
            if (x + y) % 7 == 0 {
                continue; // unobserved holes
            }
            m.fuse(&CellSample {
                cell: CellCoord::new(x, y),
                probabilities: probs[((x * 3 + y * 5).rem_euclid(4)) as usize],
                height_m: 0.0,
                pixels: 1,
            });
        }
    }
    let r = Raster::of(&m).expect("raster");
    let cfg = CostmapConfig::default();
    let exported = r.costs(&cfg).expect("costs");
    let grid = CostGrid::from_raster(&r, &cfg).expect("grid");
    let mut holes = 0;
    for row in 0..r.height {
        for col in 0..r.width {
            let cell = r.cell_at(col, row);
            let ours = grid.cost(cell).expect("inside");
            let theirs = exported[row * r.width + col];
            if theirs == 255 {
                holes += 1;
                assert!(ours <= 252, "unobserved cells are passable");
            } else {
                assert_eq!(ours, theirs, "cell {cell:?}");
            }
            let (x, y) = grid.centre(cell);
            assert_eq!(grid.cell_of(x, y), Some(cell));
        }
    }
    assert!(holes > 0);
}

/// Routes between poses of the default world's recording on its map, with the share of
/// path cells per ground-truth class (docs/BENCHMARKS.md). The map: `TRACKLETMAPPER_PLAN_MAP`
/// (e.g. a `trackletmapper map` of out/default/train with the D0 model), else the oracle
/// map built here from `gt` labels. The recording: `TRACKLETMAPPER_DEFAULT_DATA`/train
/// (default out/default/train).
/// `cargo test --release -p trackletmapper --test plan_reference -- --ignored --nocapture`
#[test]
#[ignore = "reads the default world's recording (out/default); run with --release"]
fn default_world_routes() {
    use trackletmapper::annotate::stage::NoProgress;
    use trackletmapper::map::stage::{build_map, MapConfig, PixelSource};
    use trackletmapper::recording::Recording;
    let rec_dir = std::env::var_os("TRACKLETMAPPER_DEFAULT_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../out/default")))
        .join("train");
    let tmp = tempfile::tempdir().expect("tempdir");
    let oracle = std::env::var_os("TRACKLETMAPPER_PLAN_MAP").is_none();
    let map_dir = match std::env::var_os("TRACKLETMAPPER_PLAN_MAP") {
        Some(p) => PathBuf::from(p),
        None => {
            let out = tmp.path().join("oracle");
            build_map(
                std::slice::from_ref(&rec_dir),
                &PixelSource::labels("gt"),
                &out,
                &MapConfig::default(),
                &NoProgress,
            )
            .expect("map");
            out
        }
    };
    let rec = Recording::open(&rec_dir).expect("open");
    let gt = rec.gt_bev().expect("gt bev");
    let settings = PlanSettings::default();
    let source = MapSource::Pipeline(map_dir.clone());
    let grid = CostGrid::open(&source, &settings).expect("grid");
    // The robot's poses that lie on a passable cell of the map (the first ones may be
    // behind the camera's first view).
    let on_map: Vec<(usize, (f64, f64))> = rec
        .poses
        .poses()
        .iter()
        .enumerate()
        .map(|(i, p)| (i, (p.pose.translation.x, p.pose.translation.y)))
        .filter(|(_, (x, y))| grid.endpoint("pose", *x, *y).is_ok())
        .collect();
    let k = on_map.len();
    assert!(k >= 10, "only {k} poses on the map");
    let pairs = [
        (0, k / 3),
        (0, 2 * k / 3),
        (0, k - 1),
        (k / 2, 5 * k / 6),
        (k / 6, 3 * k / 4),
    ];
    let requests: Vec<RouteRequest> = pairs
        .iter()
        .map(|&(a, b)| RouteRequest {
            start: on_map[a].1,
            goal: on_map[b].1,
        })
        .collect();
    let pairs: Vec<(usize, usize)> = pairs
        .iter()
        .map(|&(a, b)| (on_map[a].0, on_map[b].0))
        .collect();
    let report =
        plan_routes(&source, &requests, &settings, &tmp.path().join("plan")).expect("plan");
    let names = ["obstacle", "road", "pedestrian", "crossing", "unknown"];
    let mut total = [0usize; 5];
    println!(
        "map {} ({} × {})",
        map_dir.display(),
        grid.width,
        grid.height
    );
    for (r, &(a, b)) in report.routes.iter().zip(&pairs) {
        assert_eq!(r.status, RouteStatus::Ok, "{r:?}");
        let mut share = [0usize; 5];
        for (c, pose) in r.cells.iter().zip(&r.poses) {
            let cost = grid.cost(CellCoord::new(c[0], c[1])).expect("inside");
            assert!(cost < 253, "a lethal cell on the route");
            let class = gt
                .at(pose[0], pose[1])
                .map_or(4, |id| usize::from(id.min(4)));
            share[class] += 1;
            total[class] += 1;
        }
        let len = r.cells.len() as f64;
        println!(
            "poses {a}->{b}: ({:.1}, {:.1}) -> ({:.1}, {:.1}): {:.1} m, cost {}, {} expansions, {:.2} ms; gt {}",
            r.start[0], r.start[1], r.goal[0], r.goal[1], r.length_m, r.cost, r.expansions, r.seconds * 1e3,
            names.iter().zip(share).map(|(n, s)| format!("{n} {:.1} %", 100.0 * s as f64 / len)).collect::<Vec<_>>().join(", ")
        );
    }
    let sum: usize = total.iter().sum();
    println!(
        "all routes: {}",
        names
            .iter()
            .zip(total)
            .map(|(n, s)| format!("{n} {:.1} %", 100.0 * s as f64 / sum as f64))
            .collect::<Vec<_>>()
            .join(", ")
    );
    if oracle {
        // On the oracle map the paper's costs keep the routes off the road entirely
        // (measured 0.0 %; docs/BENCHMARKS.md): allow 1 %.
        assert!(
            (total[0] + total[1]) as f64 <= 0.01 * sum as f64,
            "routes on road/obstacle: {total:?}"
        );
    }
}
