//! `trackletmapper eval --routes` end to end on the small synthetic world: `plan` on a
//! pipeline map directory, then `eval` of its routes.json against `gt/bev.png`.
//!
//! The map is written here from the ground truth itself (each 0.2 m cell fused once with
//! the class at its centre) with a 2 m band of cells left unobserved across the whole map,
//! so the test needs no annotation, model or training, and the unobserved share has an
//! independent answer: a path step between two cell centres runs half in each cell.
//! Routes edited into a copy of routes.json give known class shares: a line along a run
//! of true road is all road, a line along a run of crossing none.
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use trackletmapper::map::observe::CellSample;
use trackletmapper::map::stage::{files, Manifest, MapConfig, FORMAT_VERSION};
use trackletmapper::map::tiles::TiledMap;
use trackletmapper::recording::{BevMap, Recording};
use trackletmapper_core::grid::{CellCoord, GridConfig};

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");
const CELL: f64 = 0.2;

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("run trackletmapper")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Whether global map cell x lies in the unobserved band.
fn in_band(x: i32, band: (i32, i32)) -> bool {
    x >= band.0 && x < band.1
}

/// A pipeline map directory of the ground truth at 0.2 m, cells with x in `band`
/// unobserved (module doc).
fn write_truth_map(gt: &BevMap, dir: &Path, band: (i32, i32)) {
    let mut m = TiledMap::new(CELL, GridConfig::DEFAULT);
    let x0 = (gt.origin_x / CELL).ceil() as i32;
    let y0 = (gt.origin_y / CELL).ceil() as i32;
    let x1 = ((gt.origin_x + f64::from(gt.width) * gt.cell_size) / CELL).floor() as i32;
    let y1 = ((gt.origin_y + f64::from(gt.height) * gt.cell_size) / CELL).floor() as i32;
    for x in x0..x1 {
        if in_band(x, band) {
            continue;
        }
        for y in y0..y1 {
            let (cx, cy) = ((f64::from(x) + 0.5) * CELL, (f64::from(y) + 0.5) * CELL);
            let Some(id) = gt.at(cx, cy).filter(|&id| id < 4) else {
                continue;
            };
            let mut probabilities = [0.0f32; 4];
            probabilities[usize::from(id)] = 1.0;
            m.fuse(&CellSample {
                cell: CellCoord::new(x, y),
                probabilities,
                height_m: 0.0,
                pixels: 1,
            });
        }
    }
    std::fs::create_dir_all(dir).expect("mkdir");
    trackletmapper::map::store::write(&dir.join(files::CELLS), &m).expect("cells.bin");
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        cell_size_m: CELL,
        clamp: MapConfig::default().clamp,
        source: "labels:gt (test)".into(),
        recordings: Vec::new(),
        complete: true,
    };
    std::fs::write(
        dir.join(files::MANIFEST),
        toml::to_string(&manifest).expect("toml"),
    )
    .expect("manifest");
}

/// The centre of the pedestrian cell (of the map's 0.2 m cells, away from the band and
/// with pedestrian all around) nearest to `(x, y)`.
fn pedestrian_near(gt: &BevMap, (x, y): (f64, f64), band: (i32, i32)) -> (f64, f64) {
    let mut best: Option<(f64, (f64, f64))> = None;
    for cx in -2000..2000 {
        let px = (f64::from(cx) + 0.5) * CELL;
        if (px - x).abs() > 30.0 || (cx - band.0).abs() < 10 || (cx - band.1).abs() < 10 {
            continue;
        }
        for cy in -2000..2000 {
            let py = (f64::from(cy) + 0.5) * CELL;
            if (py - y).abs() > 30.0 {
                continue;
            }
            let all_ped = (-3..=3).all(|i| {
                (-3..=3).all(|j| gt.at(px + 0.2 * f64::from(i), py + 0.2 * f64::from(j)) == Some(2))
            });
            let d = (px - x).hypot(py - y);
            if all_ped && best.is_none_or(|(b, _)| d < b) {
                best = Some((d, (px, py)));
            }
        }
    }
    best.expect("a pedestrian cell").1
}

/// A horizontal line (y, x from, x to) of ≥ `min_m` metres whose ground-truth row is all
/// `id`, with 0.3 m kept from either end of the run.
fn run_of(gt: &BevMap, id: u8, min_m: f64) -> (f64, f64, f64) {
    let w = gt.width as usize;
    for row in (0..gt.height as usize).step_by(7) {
        let cells = &gt.cells[row * w..(row + 1) * w];
        let mut col = 0;
        while col < w {
            if cells[col] != id {
                col += 1;
                continue;
            }
            let start = col;
            while col < w && cells[col] == id {
                col += 1;
            }
            let len = (col - start) as f64 * gt.cell_size;
            // The rows above and below must agree, so the line cannot slip off the run.
            let rows_agree = row > 0
                && row + 1 < gt.height as usize
                && [row - 1, row + 1].iter().all(|&r| {
                    gt.cells[r * w + start..r * w + col]
                        .iter()
                        .all(|&c| c == id)
                });
            if len >= min_m && rows_agree {
                let (x0, y) = gt.cell_centre(start as u32, row as u32);
                let x1 = x0 + (col - start - 1) as f64 * gt.cell_size;
                return (y, x0 + 0.3, x1 - 0.3);
            }
        }
    }
    panic!("no run of train id {id} of {min_m} m");
}

#[test]
fn eval_grades_planned_routes_against_the_ground_truth() {
    let tmp = tempfile::tempdir().expect("tempdir");
    common::synthesize_small_world(tmp.path());
    let rec_dir = tmp.path().join("train");
    let gt = Recording::open(&rec_dir)
        .expect("open")
        .gt_bev()
        .expect("gt bev");
    let (w_m, h_m) = (
        f64::from(gt.width) * gt.cell_size,
        f64::from(gt.height) * gt.cell_size,
    );
    let mid_x = gt.origin_x + 0.5 * w_m;
    let band_x = (mid_x / CELL).floor() as i32;
    let band = (band_x, band_x + 10); // 2 m wide
    let map_dir = tmp.path().join("map");
    write_truth_map(&gt, &map_dir, band);

    // Plan west to east across the band, pedestrian cell to pedestrian cell.
    let start = pedestrian_near(
        &gt,
        (gt.origin_x + 0.2 * w_m, gt.origin_y + 0.3 * h_m),
        band,
    );
    let goal = pedestrian_near(
        &gt,
        (gt.origin_x + 0.8 * w_m, gt.origin_y + 0.7 * h_m),
        band,
    );
    let plan_dir = tmp.path().join("plan");
    ok(&run(&[
        "plan",
        "--map",
        s(&map_dir),
        "--start",
        &format!("{},{}", start.0, start.1),
        "--goal",
        &format!("{},{}", goal.0, goal.1),
        "--out",
        s(&plan_dir),
        "--quiet",
    ]));
    let routes_json = plan_dir.join("routes.json");
    let planned = json(&routes_json);
    let route = &planned["routes"][0];
    assert_eq!(route["status"], "ok", "{route}");

    // A copy with two routes of known shares added: along true road, along a crossing.
    let road = run_of(&gt, 1, 3.0);
    let crossing = run_of(&gt, 3, 1.5);
    let mut edited = planned.clone();
    let line = |(y, x0, x1): (f64, f64, f64)| {
        let mut r = route.clone();
        r["start"] = serde_json::json!([x0, y]);
        r["goal"] = serde_json::json!([x1, y]);
        r["poses"] = serde_json::json!([[x0, y], [x1, y]]);
        r
    };
    let routes = edited["routes"].as_array_mut().expect("routes");
    routes.push(line(road));
    routes.push(line(crossing));
    let edited_json = plan_dir.join("edited.json");
    std::fs::write(&edited_json, edited.to_string()).expect("write");

    // Not "eval": that is the small world's second recording.
    let eval_dir = tmp.path().join("graded");
    let stdout = ok(&run(&[
        "eval",
        s(&rec_dir),
        "--routes",
        s(&routes_json),
        s(&edited_json),
        "--out",
        s(&eval_dir),
        "--quiet",
    ]));
    assert!(
        stdout.contains(&format!(
            "routes {}: 1 of 1 routes with a path",
            routes_json.display()
        )),
        "{stdout}"
    );
    let report = json(&eval_dir.join("eval.json"));
    let graded = &report["routes"][s(&routes_json)];
    assert_eq!(graded["map"], s(&map_dir));
    let r = &graded["routes"][0];
    println!("planned route: {r}");

    // The length is the planner's.
    assert!(
        (f(&r["length_m"]) - f(&route["length_m"])).abs() < 1e-6,
        "{r}"
    );
    // The class shares cover the route; the small world's BEV covers its map.
    let sum: f64 = [
        "road",
        "obstacle",
        "pedestrian",
        "crossing",
        "unknown_truth",
        "outside_truth",
    ]
    .iter()
    .map(|k| f(&r[*k]))
    .sum();
    assert!((sum - 1.0).abs() < 1e-9, "{r}");
    assert_eq!(f(&r["outside_truth"]), 0.0);
    assert!((f(&r["unsafe"]) - f(&r["road"]) - f(&r["obstacle"])).abs() < 1e-12);
    // Planned on a map of the truth itself, the route keeps off road and obstacles
    // (measured 0.0 % and 0.0 %, 12.9 % on crossings, 143 m); within a cell of a class
    // boundary the 0.2 m map and the 0.1 m truth may disagree, hence the margin.
    assert!(f(&r["road"]) <= 0.02, "{r}");
    assert!(f(&r["obstacle"]) <= 0.01, "{r}");
    assert!(
        f(&r["crossing"]) > 0.0,
        "a route across the city uses a crossing: {r}"
    );

    // Unobserved: half of each step's length lies in either end's cell.
    let cells: Vec<(i32, i32)> = route["cells"]
        .as_array()
        .expect("cells")
        .iter()
        .map(|c| {
            (
                c[0].as_i64().expect("x") as i32,
                c[1].as_i64().expect("y") as i32,
            )
        })
        .collect();
    let mut unobserved_m = 0.0;
    let mut boundaries = 0;
    for p in cells.windows(2) {
        let (a, b) = (p[0], p[1]);
        let step = if a.0 != b.0 && a.1 != b.1 {
            CELL * std::f64::consts::SQRT_2
        } else {
            CELL
        };
        for c in [a, b] {
            if in_band(c.0, band) {
                unobserved_m += step / 2.0;
            }
        }
        boundaries += usize::from(in_band(a.0, band) != in_band(b.0, band));
    }
    assert!(unobserved_m >= 2.0, "the route crosses the 2 m band");
    let expected = unobserved_m / f(&route["length_m"]);
    let tol = (0.01 * boundaries as f64 + 1e-9) / f(&route["length_m"]);
    assert!(
        (f(&r["unobserved"]) - expected).abs() <= tol,
        "unobserved {} expected {expected} ± {tol}",
        r["unobserved"]
    );

    // The routes of known shares.
    let both = &report["routes"][s(&edited_json)];
    let on_road = &both["routes"][1];
    let on_crossing = &both["routes"][2];
    assert!((f(&on_road["road"]) - 1.0).abs() < 1e-9, "{on_road}");
    assert!((f(&on_road["unsafe"]) - 1.0).abs() < 1e-9, "{on_road}");
    assert_eq!(f(&on_crossing["road"]), 0.0, "{on_crossing}");
    assert!((f(&on_crossing["crossing"]) - 1.0).abs() < 1e-9);
    let (l0, l1, l2) = (
        f(&both["routes"][0]["length_m"]),
        f(&on_road["length_m"]),
        f(&on_crossing["length_m"]),
    );
    let total_road = f(&both["total"]["road"]);
    let expected = (f(&r["road"]) * l0 + l1) / (l0 + l1 + l2);
    assert!(
        (total_road - expected).abs() < 1e-9,
        "length-weighted total"
    );

    // The Markdown report and the pictures.
    let md = std::fs::read_to_string(eval_dir.join("eval.md")).expect("eval.md");
    assert!(md.contains("## routes "), "{md}");
    assert!(md.contains("| all |"), "{md}");
    for name in [&graded["picture"], &both["picture"]] {
        let name = name.as_str().expect("picture name");
        let img = image::open(eval_dir.join(name)).expect("picture").to_rgb8();
        assert!(img.width() >= 400 && img.height() >= 100, "{name}");
    }
    let img = image::open(eval_dir.join(both["picture"].as_str().expect("name")))
        .expect("picture")
        .to_rgb8();
    assert!(
        img.pixels().any(|p| p.0 == [255, 0, 0]),
        "the route along the road is highlighted"
    );

    // routes.json's map moved: an error naming map.source, and --routes-map finds it.
    let moved = tmp.path().join("map-moved");
    std::fs::rename(&map_dir, &moved).expect("move");
    let o = run(&["eval", s(&rec_dir), "--routes", s(&routes_json)]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("map.source") && err.contains("does not exist"),
        "{err}"
    );
    let again = ok(&run(&[
        "eval",
        s(&rec_dir),
        "--routes",
        s(&routes_json),
        "--routes-map",
        s(&moved),
    ]));
    assert!(again.contains("1 of 1 routes with a path"), "{again}");
    // A map of another size is refused.
    let other: PathBuf = tmp.path().join("other");
    write_truth_map(
        &BevMap {
            width: gt.width / 2,
            height: gt.height / 2,
            cells: gt.cells[..(gt.width / 2 * gt.height / 2) as usize].to_vec(),
            ..gt.clone()
        },
        &other,
        band,
    );
    let o = run(&[
        "eval",
        s(&rec_dir),
        "--routes",
        s(&routes_json),
        "--routes-map",
        s(&other),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("is not the map these routes were planned on"),
        "{err}"
    );
}
