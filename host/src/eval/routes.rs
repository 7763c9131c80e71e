//! # Route safety: where planned routes run on the ground truth
//!
//! The paper's planning experiment asks whether routes planned on a TrackletMapper map keep
//! off the road: this module measures, per route of `trackletmapper plan` and over all of
//! them, the share of the route's **length** that lies
//!
//! * on true **Road** (train id 1) — a crossing (3) is where a route is meant to cross the
//!   road, so it is *not* counted as road;
//! * on true **Obstacle** (0) cells;
//! * on cells the **planning map had not observed** ([`CostGrid::observed`]: a pipeline
//!   map's cells absent from `cells.bin`, a map_server map's "no information" cells — both
//!   planned on at the unknown cost), and outside the planning map;
//! * and, for completeness, on Pedestrian (2), Crossing, ground truth 255 (`unknown_truth`)
//!   and outside `gt/bev.png` (`outside_truth`).
//!
//! The class shares (road, obstacle, pedestrian, crossing, unknown_truth, outside_truth)
//! sum to 1; `unobserved` is measured independently of them; `unsafe` = road + obstacle.
//!
//! **Method.** A route is the polyline through its `poses` (the path's cell centres, so its
//! length is `routes.json`'s `length_m`). Each segment is cut into `n = ⌈L / 0.02 m⌉`
//! equal pieces ([`SAMPLE_STEP_M`], a fifth of the ground truth's 0.1 m cell); each piece
//! takes the class of the ground-truth cell and the observed flag of the planning-map cell
//! at its midpoint, and weighs its length (the midpoint rule). Each time the route crosses
//! a cell boundary at most half a piece (1 cm) goes to the wrong side. Totals are
//! length-weighted (the metres of all routes summed, then divided); routes with no path
//! (`no_path`, `failed`) are listed with length 0 and weigh nothing.
//!
//! [`render_route_safety`] draws the routes over `gt/bev.png` with the unsafe parts
//! highlighted (the colours are in its doc).
//!
//! The library function takes the observed mask as a closure over world metres, so any
//! map can supply it: `route_safety(&gt, &|x, y| grid.observed_at(x, y), &routes)` with
//! the [`CostGrid`] the routes were planned on ([`PlanReport::planning_grid`] reopens it
//! from a `routes.json`).
//!
//! [`CostGrid`]: crate::plan::route::CostGrid
//! [`CostGrid::observed`]: crate::plan::route::CostGrid::observed
//! [`PlanReport::planning_grid`]: crate::plan::route::PlanReport::planning_grid

use serde::Serialize;
use trackletmapper_core::classes::{train_id_colour, SurfaceClass};

use crate::plan::route::{Route, RouteStatus, GOAL_COLOUR, ROUTE_COLOUR, START_COLOUR};
use crate::recording::BevMap;

/// Length of one sample piece along a route, metres (module doc).
pub const SAMPLE_STEP_M: f64 = 0.02;

/// Where one route (or all routes) ran: length and shares of length (fractions, 0 … 1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RouteShares {
    /// Length of the polyline, metres.
    pub length_m: f64,
    /// On true Road (train id 1), crossings not included.
    pub road: f64,
    /// On true Obstacle (0).
    pub obstacle: f64,
    pub pedestrian: f64,
    pub crossing: f64,
    /// Inside `gt/bev.png` on a cell of train id 255.
    pub unknown_truth: f64,
    /// Outside `gt/bev.png`.
    pub outside_truth: f64,
    /// On cells the planning map had not observed (or outside it).
    pub unobserved: f64,
    /// `road + obstacle`.
    #[serde(rename = "unsafe")]
    pub unsafe_share: f64,
}

/// Metres per category, summed before the shares are taken.
#[derive(Clone, Copy, Debug, Default)]
struct Metres {
    length: f64,
    /// Obstacle, Road, Pedestrian, Crossing, unknown, outside.
    class: [f64; 6],
    unobserved: f64,
}

impl Metres {
    fn add(&mut self, o: &Metres) {
        self.length += o.length;
        for (a, b) in self.class.iter_mut().zip(o.class) {
            *a += b;
        }
        self.unobserved += o.unobserved;
    }

    fn shares(&self) -> RouteShares {
        let s = |m: f64| {
            if self.length > 0.0 {
                m / self.length
            } else {
                0.0
            }
        };
        let [obstacle, road, pedestrian, crossing, unknown, outside] = self.class;
        RouteShares {
            length_m: self.length,
            road: s(road),
            obstacle: s(obstacle),
            pedestrian: s(pedestrian),
            crossing: s(crossing),
            unknown_truth: s(unknown),
            outside_truth: s(outside),
            unobserved: s(self.unobserved),
            unsafe_share: s(road + obstacle),
        }
    }
}

/// One route's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RouteSafetyRow {
    /// 1-based, in `routes.json` order.
    pub route: usize,
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub status: RouteStatus,
    #[serde(flatten)]
    pub shares: RouteShares,
}

/// Every route's figures and the length-weighted totals (`eval.json` `routes`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RouteSafety {
    pub sample_step_m: f64,
    /// Routes with a path (status `ok`).
    pub routes_with_path: usize,
    pub routes: Vec<RouteSafetyRow>,
    /// Over all routes, length-weighted.
    pub total: RouteShares,
}

/// What the ground truth has at `(x, y)`: the index into [`Metres::class`] (the train
/// id for the four classes, 4 unknown, 5 outside the map).
fn class_at(gt: &BevMap, x: f64, y: f64) -> usize {
    match gt.at(x, y) {
        None => 5,
        Some(id) if SurfaceClass::from_train_id(id).is_some() => usize::from(id),
        Some(_) => 4,
    }
}

/// Most pieces per segment (a 200 km segment at 0.02 m): a hand-edited route cannot
/// make the sampling run for ever.
const MAX_PIECES: f64 = 1e7;

/// Calls `f(x, y, length)` for the midpoint and length of every piece of the polyline
/// `poses`, pieces at most `step` long (module doc; longer only past [`MAX_PIECES`]).
/// Non-finite segments are skipped.
fn for_each_piece(poses: &[[f64; 2]], step: f64, mut f: impl FnMut(f64, f64, f64)) {
    for w in poses.windows(2) {
        let ([x0, y0], [x1, y1]) = (w[0], w[1]);
        let len = (x1 - x0).hypot(y1 - y0);
        if !len.is_finite() || len <= 0.0 {
            continue;
        }
        let n = (len / step).ceil().clamp(1.0, MAX_PIECES);
        let piece = len / n;
        for i in 0..n as usize {
            let t = (i as f64 + 0.5) / n;
            f(x0 + t * (x1 - x0), y0 + t * (y1 - y0), piece);
        }
    }
}

fn measure(gt: &BevMap, observed: &dyn Fn(f64, f64) -> bool, poses: &[[f64; 2]]) -> Metres {
    let mut m = Metres::default();
    for_each_piece(poses, SAMPLE_STEP_M, |x, y, len| {
        m.length += len;
        if let Some(c) = m.class.get_mut(class_at(gt, x, y)) {
            *c += len;
        }
        if !observed(x, y) {
            m.unobserved += len;
        }
    });
    m
}

/// The shares of one polyline (world metres, e.g. a route's `poses`) against the ground
/// truth `gt` and the planning map's observed mask `observed(x, y)` (module doc).
pub fn polyline_safety(
    gt: &BevMap,
    observed: &dyn Fn(f64, f64) -> bool,
    poses: &[[f64; 2]],
) -> RouteShares {
    measure(gt, observed, poses).shares()
}

/// The shares of every route and over all routes (length-weighted; module doc).
pub fn route_safety(
    gt: &BevMap,
    observed: &dyn Fn(f64, f64) -> bool,
    routes: &[Route],
) -> RouteSafety {
    let mut total = Metres::default();
    let mut rows = Vec::with_capacity(routes.len());
    for (i, r) in routes.iter().enumerate() {
        let m = if r.status == RouteStatus::Ok {
            measure(gt, observed, &r.poses)
        } else {
            Metres::default()
        };
        total.add(&m);
        rows.push(RouteSafetyRow {
            route: i + 1,
            start: r.start,
            goal: r.goal,
            status: r.status,
            shares: m.shares(),
        });
    }
    RouteSafety {
        sample_step_m: SAMPLE_STEP_M,
        routes_with_path: routes
            .iter()
            .filter(|r| r.status == RouteStatus::Ok)
            .count(),
        routes: rows,
        total: total.shares(),
    }
}

fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

impl RouteSafety {
    /// One line: routes, length and the unsafe / unobserved shares of the total.
    pub fn summary(&self) -> String {
        let t = &self.total;
        format!(
            "{} of {} routes with a path, {:.1} m: {} % on road (crossings excluded), {} % on obstacles, {} % unobserved by the map, {} % outside the ground truth",
            self.routes_with_path,
            self.routes.len(),
            t.length_m,
            pct(t.road),
            pct(t.obstacle),
            pct(t.unobserved),
            pct(t.outside_truth)
        )
    }

    /// A Markdown table: one row per route and the total (percent of length).
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| route | status | length m | road % | obstacle % | unobserved % | crossing % | pedestrian % | unknown gt % | outside gt % |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        );
        let row = |name: String, status: &str, r: &RouteShares| {
            format!(
                "| {name} | {status} | {:.1} | {} | {} | {} | {} | {} | {} | {} |\n",
                r.length_m,
                pct(r.road),
                pct(r.obstacle),
                pct(r.unobserved),
                pct(r.crossing),
                pct(r.pedestrian),
                pct(r.unknown_truth),
                pct(r.outside_truth)
            )
        };
        for r in &self.routes {
            let status = match r.status {
                RouteStatus::Ok => "ok",
                RouteStatus::NoPath => "no_path",
                RouteStatus::Failed => "failed",
            };
            s.push_str(&row(
                format!(
                    "{} ({:.1}, {:.1}) → ({:.1}, {:.1})",
                    r.route, r.start[0], r.start[1], r.goal[0], r.goal[1]
                ),
                status,
                &r.shares,
            ));
        }
        s.push_str(&row("all".into(), "", &self.total));
        s
    }
}

/// Colours of [`render_route_safety`]: route parts on true road, on obstacles, on
/// unobserved cells (otherwise safe), and safe observed parts ([`ROUTE_COLOUR`]).
pub const ON_ROAD_COLOUR: [u8; 3] = [255, 0, 0];
pub const ON_OBSTACLE_COLOUR: [u8; 3] = [0, 0, 0];
pub const UNOBSERVED_COLOUR: [u8; 3] = [255, 255, 255];
/// Background of ground-truth cells of train id 255 (dark grey, not the obstacle black).
pub const UNKNOWN_TRUTH_COLOUR: [u8; 3] = [64, 64, 64];

/// Margin around the routes of the picture, metres.
const PICTURE_MARGIN_M: f64 = 5.0;

/// The routes over `gt/bev.png`, north up: the ground truth's class colours (255 dark
/// grey), cropped to the routes' bounding box plus 5 m (the whole map if no route has a
/// pose on it) and scaled ×k (k ≤ 8) to ≳ 800 px. Route parts on true road red and on
/// obstacles black, drawn thick and on top; the other parts magenta where the planning map
/// had observed the cell and white where not; starts white and goals cyan squares.
pub fn render_route_safety(
    gt: &BevMap,
    observed: &dyn Fn(f64, f64) -> bool,
    routes: &[Route],
) -> image::RgbImage {
    let (gw, gh) = (gt.width as i64, gt.height as i64);
    let s = gt.cell_size;
    // Crop in ground-truth cells: columns [c0, c1), rows [r0, r1) (row 0 = north).
    let mut lo = (f64::INFINITY, f64::INFINITY);
    let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in routes.iter().flat_map(|r| &r.poses) {
        if p[0].is_finite() && p[1].is_finite() {
            lo = (lo.0.min(p[0]), lo.1.min(p[1]));
            hi = (hi.0.max(p[0]), hi.1.max(p[1]));
        }
    }
    let clamp = |v: f64, n: i64| {
        if v.is_finite() {
            (v as i64).clamp(0, n)
        } else {
            0
        }
    };
    let mut c0 = clamp(((lo.0 - PICTURE_MARGIN_M - gt.origin_x) / s).floor(), gw);
    let mut c1 = clamp(((hi.0 + PICTURE_MARGIN_M - gt.origin_x) / s).ceil(), gw);
    let mut r0 = clamp(
        gh as f64 - ((hi.1 + PICTURE_MARGIN_M - gt.origin_y) / s).ceil(),
        gh,
    );
    let mut r1 = clamp(
        gh as f64 - ((lo.1 - PICTURE_MARGIN_M - gt.origin_y) / s).floor(),
        gh,
    );
    if c1 <= c0 || r1 <= r0 {
        (c0, c1, r0, r1) = (0, gw, 0, gh);
    }
    let (w, h) = ((c1 - c0).max(1), (r1 - r0).max(1));
    let k = (800 / w.max(h)).clamp(1, 8);
    let mut img = image::RgbImage::new((w * k) as u32, (h * k) as u32);
    for py in 0..h * k {
        for px in 0..w * k {
            let (col, row) = (c0 + px / k, r0 + py / k);
            let id = gt
                .cells
                .get((row * gw + col) as usize)
                .copied()
                .unwrap_or(255);
            let colour = if SurfaceClass::from_train_id(id).is_some() {
                train_id_colour(id)
            } else {
                UNKNOWN_TRUTH_COLOUR
            };
            img.put_pixel(px as u32, py as u32, image::Rgb(colour));
        }
    }
    // World → picture pixel.
    let left = gt.origin_x + c0 as f64 * s;
    let top = gt.origin_y + (gh - r0) as f64 * s;
    let scale = k as f64 / s;
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    let mut square = |x: f64, y: f64, radius: i64, colour: [u8; 3]| {
        let (cx, cy) = (((x - left) * scale) as i64, ((top - y) * scale) as i64);
        for py in (cy - radius)..=(cy + radius) {
            for px in (cx - radius)..=(cx + radius) {
                if px >= 0 && py >= 0 && px < iw && py < ih {
                    img.put_pixel(px as u32, py as u32, image::Rgb(colour));
                }
            }
        }
    };
    let step = (s / k as f64 / 2.0).min(SAMPLE_STEP_M);
    let thin = (k / 4).max(1);
    let thick = (k / 2).max(1) + 1;
    for unsafe_pass in [false, true] {
        for r in routes {
            for_each_piece(&r.poses, step, |x, y, _| {
                let on = match class_at(gt, x, y) {
                    0 => Some(ON_OBSTACLE_COLOUR),
                    1 => Some(ON_ROAD_COLOUR),
                    _ => None,
                };
                match (unsafe_pass, on) {
                    (true, Some(colour)) => square(x, y, thick, colour),
                    (false, None) => {
                        let colour = if observed(x, y) {
                            ROUTE_COLOUR
                        } else {
                            UNOBSERVED_COLOUR
                        };
                        square(x, y, thin, colour);
                    }
                    _ => {}
                }
            });
        }
    }
    let marker = (k + 2).max(3);
    for r in routes {
        for (p, colour) in [(r.start, START_COLOUR), (r.goal, GOAL_COLOUR)] {
            square(p[0], p[1], marker + 1, [0; 3]);
            square(p[0], p[1], marker, colour);
        }
    }
    img
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// 10 m × 4 m of 0.1 m cells: columns 0–49 (x < 5 m) road, 50–69 crossing, 70–89
    /// pedestrian, 90–99 obstacle; the top row (y ≥ 3.9 m) unknown.
    fn bev() -> BevMap {
        let (w, h) = (100u32, 40u32);
        let cells = (0..w * h)
            .map(|i| {
                let (col, row) = (i % w, i / w);
                match (row, col) {
                    (0, _) => 255,
                    (_, 0..=49) => 1,
                    (_, 50..=69) => 3,
                    (_, 70..=89) => 2,
                    _ => 0,
                }
            })
            .collect();
        BevMap {
            origin_x: 0.0,
            origin_y: 0.0,
            cell_size: 0.1,
            width: w,
            height: h,
            cells,
        }
    }

    fn all_observed(_: f64, _: f64) -> bool {
        true
    }

    fn route(poses: Vec<[f64; 2]>, status: RouteStatus) -> Route {
        Route {
            start: poses.first().copied().unwrap_or([0.0; 2]),
            goal: poses.last().copied().unwrap_or([0.0; 2]),
            start_cell: [0, 0],
            goal_cell: [0, 0],
            status,
            message: None,
            cost: 0,
            length_m: 0.0,
            expansions: 0,
            max_open: 0,
            seconds: 0.0,
            cells: Vec::new(),
            poses,
        }
    }

    /// Metres a midpoint sample can give to the wrong class per boundary crossed: half a
    /// piece (module doc).
    const TOL: f64 = SAMPLE_STEP_M / 2.0 + 1e-9;

    #[test]
    fn a_route_half_on_road_has_road_share_one_half() {
        // 3 m → 7 m at y = 2: 2 m on road, 2 m on the crossing.
        let r = polyline_safety(&bev(), &all_observed, &[[3.0, 2.0], [7.0, 2.0]]);
        assert!((r.length_m - 4.0).abs() < 1e-9, "{r:?}");
        assert!((r.road - 0.5).abs() < TOL / 4.0, "{r:?}");
        assert!((r.crossing - 0.5).abs() < TOL / 4.0, "{r:?}");
        assert_eq!(r.obstacle, 0.0);
        assert!((r.unsafe_share - r.road).abs() < 1e-12);
        assert_eq!(r.unobserved, 0.0);
    }

    #[test]
    fn a_crossing_is_not_road_and_obstacles_count() {
        // Inside the crossing only: no road.
        let r = polyline_safety(&bev(), &all_observed, &[[5.2, 0.5], [6.8, 3.5]]);
        assert_eq!(r.road, 0.0, "{r:?}");
        assert!((r.crossing - 1.0).abs() < 1e-12, "{r:?}");
        assert_eq!(r.unsafe_share, 0.0);
        // Pedestrian 8 → 9, obstacle 9 → 10 (an L: 1 m east, then 1 m north on obstacle).
        let r = polyline_safety(&bev(), &all_observed, &[[8.0, 1.0], [9.5, 1.0], [9.5, 2.0]]);
        assert!((r.length_m - 2.5).abs() < 1e-9);
        assert!((r.obstacle - 1.5 / 2.5).abs() < TOL / 2.5, "{r:?}");
        assert!((r.pedestrian - 1.0 / 2.5).abs() < TOL / 2.5, "{r:?}");
    }

    #[test]
    fn unobserved_unknown_and_outside_shares() {
        // Observed only where x < 2 m; route 1 → 5 m along y = 3.95 (the unknown top row),
        // then 1 m north out of the ground truth.
        let observed = |x: f64, _y: f64| x < 2.0;
        let r = polyline_safety(&bev(), &observed, &[[1.0, 3.95], [5.0, 3.95], [5.0, 4.95]]);
        assert!((r.length_m - 5.0).abs() < 1e-9);
        assert!((r.unobserved - 4.0 / 5.0).abs() < TOL / 5.0, "{r:?}");
        assert!((r.outside_truth - 0.95 / 5.0).abs() < TOL / 5.0, "{r:?}");
        assert!((r.unknown_truth - 4.05 / 5.0).abs() < TOL / 5.0, "{r:?}");
        let sum = r.road + r.obstacle + r.pedestrian + r.crossing + r.unknown_truth;
        assert!((sum + r.outside_truth - 1.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn totals_are_length_weighted_and_pathless_routes_weigh_nothing() {
        let routes = [
            route(vec![[1.0, 2.0], [4.0, 2.0]], RouteStatus::Ok), // 3 m road
            route(vec![[5.5, 2.0], [6.5, 2.0]], RouteStatus::Ok), // 1 m crossing
            route(Vec::new(), RouteStatus::NoPath),
        ];
        let s = route_safety(&bev(), &all_observed, &routes);
        assert_eq!(s.routes_with_path, 2);
        assert_eq!(s.routes.len(), 3);
        assert_eq!(s.routes[2].shares, RouteShares::default());
        assert!((s.routes[0].shares.road - 1.0).abs() < 1e-12);
        assert!((s.total.length_m - 4.0).abs() < 1e-9);
        assert!((s.total.road - 0.75).abs() < 1e-9, "{:?}", s.total);
        let md = s.markdown();
        assert!(md.contains("| all |  | 4.0 | 75.0 | 0.0 |"), "{md}");
        assert!(s.summary().contains("75.0 % on road"), "{}", s.summary());
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["routes"][2]["status"], "no_path");
        assert_eq!(json["total"]["unsafe"], json["total"]["road"]);
    }

    #[test]
    fn cell_paths_of_the_planner_measure_their_length() {
        // A diagonal staircase of cell centres (0.2 m cells): its polyline length is the
        // planner's length_m (straight 1 cell, diagonal √2).
        let poses: Vec<[f64; 2]> = (0..10)
            .map(|i| [0.1 + 0.2 * f64::from(i), 1.1 + 0.2 * f64::from(i / 2)])
            .collect();
        let r = polyline_safety(&bev(), &all_observed, &poses);
        let expected = 5.0 * 0.2 + 4.0 * 0.2 * std::f64::consts::SQRT_2;
        assert!((r.length_m - expected).abs() < 1e-9, "{}", r.length_m);
        assert!((r.road - 1.0).abs() < 1e-12);
    }

    /// A map_server map's "no information" cells are the unobserved ones, read back from
    /// the routes.json that `plan` wrote.
    #[test]
    fn a_map_servers_no_information_cells_are_unobserved() {
        use crate::plan::route::{plan_routes, MapSource, PlanReport, PlanSettings, RouteRequest};
        let dir = tempfile::tempdir().unwrap();
        // 2 m × 1 m of 0.1 m pixels, free but for columns 8–11 (x 0.8 … 1.2 m): unknown.
        let (w, h) = (20usize, 10usize);
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        for _ in 0..h {
            pgm.extend((0..w).map(|col| if (8..12).contains(&col) { 128u8 } else { 254 }));
        }
        std::fs::write(dir.path().join("m.pgm"), pgm).unwrap();
        let yaml = dir.path().join("m.yaml");
        std::fs::write(
            &yaml,
            "image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        )
        .unwrap();
        let out = dir.path().join("plan");
        let request = RouteRequest {
            start: (0.55, 0.55),
            goal: (1.95, 0.55),
        };
        let source = MapSource::MapServer(yaml);
        plan_routes(&source, &[request], &PlanSettings::default(), &out).unwrap();
        let path = out.join("routes.json");
        let report = PlanReport::read(&path).unwrap();
        let grid = report.planning_grid(&path, None).unwrap();
        assert!(grid.observed_at(0.55, 0.55));
        assert!(!grid.observed_at(1.0, 0.55));
        assert!(!grid.observed_at(5.0, 0.55), "outside the map");
        let gt = BevMap {
            origin_x: 0.0,
            origin_y: 0.0,
            cell_size: 0.1,
            width: 20,
            height: 10,
            cells: vec![2; 200],
        };
        let s = route_safety(&gt, &|x, y| grid.observed_at(x, y), &report.routes);
        assert!((s.total.length_m - 1.4).abs() < 1e-9, "{s:?}");
        assert!(
            (s.total.unobserved - 0.4 / 1.4).abs() < 2.0 * TOL / 1.4,
            "{s:?}"
        );
        assert_eq!(s.total.pedestrian, 1.0);

        // A file of another format is refused naming the field.
        std::fs::write(&path, r#"{"format_version": 2}"#).unwrap();
        let e = PlanReport::read(&path).unwrap_err().to_string();
        assert!(e.contains("format_version: expected 1"), "{e}");
    }

    #[test]
    fn the_picture_highlights_road_and_obstacle_parts() {
        let routes = [route(
            vec![[1.0, 2.0], [9.5, 2.0], [9.5, 3.0]],
            RouteStatus::Ok,
        )];
        let img = render_route_safety(&bev(), &all_observed, &routes);
        // The whole 10 × 4 m map (the margin is clipped), ×8.
        assert_eq!((img.width(), img.height()), (800, 320));
        let at = |x: f64, y: f64| {
            img.get_pixel((x * 80.0) as u32, ((4.0 - y) * 80.0) as u32)
                .0
        };
        assert_eq!(at(3.0, 2.0), ON_ROAD_COLOUR);
        assert_eq!(at(6.0, 2.0), ROUTE_COLOUR);
        assert_eq!(at(9.5, 2.5), ON_OBSTACLE_COLOUR);
        assert_eq!(at(3.0, 1.0), train_id_colour(1));
        assert_eq!(at(3.0, 3.95), UNKNOWN_TRUTH_COLOUR);
    }
}
