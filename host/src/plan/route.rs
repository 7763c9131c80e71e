//! # Costmaps from maps, routes through the core's A*, and the plan outputs
//!
//! [`CostGrid`] is the one grid the planner sees, whatever the map source: nav2 costs
//! (≤ 254: "no information" has already become the unknown cost) stored row-major with
//! row 0 = south, exactly the order of the core's [`CostView`] (local y grows with global
//! y), plus a background picture. Its cells are addressed like the source addresses them:
//! a pipeline map's global cells (`floor(x / cell_size)`, the coordinates of `cells.bin`),
//! or a map_server map's `OccupancyGrid` indices (column, row from the bottom), so the
//! `cells` of `routes.json` can be looked up in the map they came from.
//!
//! [`Planner`] owns the scratch the core wants — one `u32` g-cost per cell, an open list
//! and a path buffer, all as large as the map (8 + 8 + 8 bytes per cell), so the core's
//! bounded-memory A* can never run out of room on the host (after compaction the open list
//! holds at most one live entry per cell, and a path visits each cell at most once).
//!
//! [`plan_routes`] is the stage: check every endpoint first (outside the map, or on a
//! cell of cost ≥ 253, is an error naming the coordinate and the cell's cost), plan each
//! route, then write `routes.json`, `routes.png` and the map_server costmap
//! (docs/FORMAT.md "Plan outputs").

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::ImageEncoder as _;
use serde::{Deserialize, Serialize};
use trackletmapper_core::classes::{train_id_colour, UNKNOWN_ID};
use trackletmapper_core::costmap::{
    CostView, COST_INSCRIBED, COST_LETHAL, COST_MAX_PASSABLE, COST_NO_INFORMATION,
};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::plan::{
    plan as core_plan, OpenEntry, PlanConfig as CorePlanConfig, PlanError as CorePlanError,
    ScratchMut, DEFAULT_BASE, MAX_BASE,
};

use super::map_server::{read_map_server, write_cost_map, CostLayer, MapServerMap, PixelMeaning};
use super::PlanError;
use crate::map::export::{CostmapConfig, Raster};

/// Format version of `routes.json`.
pub const FORMAT_VERSION: u32 = 1;

/// File names of the plan outputs.
pub mod files {
    pub const ROUTES: &str = "routes.json";
    pub const PICTURE: &str = "routes.png";
    /// Base name of `costmap.pgm` + `costmap.yaml`.
    pub const COSTMAP: &str = "costmap";
}

/// Settings of a map_server source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapServerSettings {
    /// `auto` (costs for TrackletMapper's raw exports, else occupancy), `occupancy`, `costs`.
    pub pixels: PixelMeaning,
    /// Cost of "no information" cells (occupancy −1), ≤ 252.
    pub unknown_cost: u8,
    /// Gaussian σ in cells (0 = none, the default) and truncation in σ.
    pub smooth_sigma_cells: f32,
    pub smooth_truncate: f32,
}

impl Default for MapServerSettings {
    fn default() -> Self {
        let c = CostmapConfig::default();
        MapServerSettings {
            pixels: PixelMeaning::Auto,
            unknown_cost: c.unknown_cost,
            smooth_sigma_cells: 0.0,
            smooth_truncate: c.smooth_truncate,
        }
    }
}

/// Everything `plan` can be told (`--config` TOML; docs/FORMAT.md "Plan outputs").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanSettings {
    /// Price of distance added to every cell cost (the core's `base`).
    pub base: u32,
    /// Class costs, unknown cost and smoothing for pipeline maps (as `map --config`).
    pub costmap: CostmapConfig,
    pub map_server: MapServerSettings,
}

impl Default for PlanSettings {
    fn default() -> Self {
        PlanSettings {
            base: DEFAULT_BASE,
            costmap: CostmapConfig::default(),
            map_server: MapServerSettings::default(),
        }
    }
}

impl PlanSettings {
    fn core(&self) -> Result<CorePlanConfig, PlanError> {
        CorePlanConfig::new(self.base).map_err(|_| {
            PlanError::Config(format!(
                "base: expected 1..={MAX_BASE}, found {}",
                self.base
            ))
        })
    }
}

/// Where the map comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum MapSource {
    /// A `trackletmapper map` directory.
    Pipeline(PathBuf),
    /// A map_server YAML.
    MapServer(PathBuf),
}

/// How a grid addresses its cells (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellFrame {
    /// Global map cells, `floor(x / cell_size)`.
    Pipeline,
    /// `OccupancyGrid` indices, `floor((x − origin_x) / resolution)`.
    MapServer,
}

/// The costmap the planner works on (module doc).
#[derive(Clone, Debug)]
pub struct CostGrid {
    pub frame: CellFrame,
    /// Metres of the south-west corner of local cell (0, 0).
    pub origin: (f64, f64),
    pub resolution: f64,
    /// The cell coordinate of local cell (0, 0).
    pub first_cell: CellCoord,
    pub width: usize,
    pub height: usize,
    /// Row-major, row 0 = south; every value ≤ 254.
    pub costs: Vec<u8>,
    /// Picture background, row 0 = south.
    pub background: Vec<[u8; 3]>,
    /// Pipeline maps: the train id per cell (255 unobserved/unknown), row 0 = south.
    pub train_ids: Option<Vec<u8>>,
    /// Whether the source had information on a cell, row 0 = south: a pipeline map's
    /// observed cells (`cells.bin` has them), a map_server map's cells other than "no
    /// information". The other cells are planned on at the unknown cost.
    pub observed: Vec<bool>,
}

fn unknown_cost_checked(cost: u8, field: &str) -> Result<u8, PlanError> {
    if cost > COST_MAX_PASSABLE {
        return Err(PlanError::Config(format!(
            "{field}: expected <= {COST_MAX_PASSABLE} (unknown space must stay passable), found {cost}"
        )));
    }
    Ok(cost)
}

/// Flips a north-first raster to south-first (or back).
fn flip_rows<T: Copy>(data: &[T], w: usize, h: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(data.len());
    for row in (0..h).rev() {
        out.extend_from_slice(data.get(row * w..(row + 1) * w).unwrap_or(&[]));
    }
    out
}

impl CostGrid {
    /// The costmap of a pipeline map directory (module doc of [`super`]).
    pub fn from_pipeline_map(dir: &Path, cfg: &CostmapConfig) -> Result<CostGrid, PlanError> {
        let (_, map) = crate::map::stage::read_map(dir)?;
        let raster = Raster::of(&map).ok_or_else(|| {
            crate::map::MapError::invalid(dir, "the map has no observed cell: nothing to plan on")
        })?;
        Self::from_raster(&raster, cfg)
    }

    /// The costmap of a map's raster: class costs, unobserved = unknown cost, smoothing.
    pub fn from_raster(r: &Raster, cfg: &CostmapConfig) -> Result<CostGrid, PlanError> {
        let (w, h) = (r.width, r.height);
        let ids: Vec<u8> = r
            .cells
            .iter()
            .map(|c| c.and_then(|c| c.state.class()).unwrap_or(UNKNOWN_ID))
            .collect();
        let costs = r.planning_costs(cfg)?;
        let background: Vec<[u8; 3]> = ids
            .iter()
            .map(|&id| {
                if id == UNKNOWN_ID {
                    [0; 3]
                } else {
                    train_id_colour(id)
                }
            })
            .collect();
        Ok(CostGrid {
            frame: CellFrame::Pipeline,
            origin: r.origin,
            resolution: r.cell_size,
            first_cell: r.cell_at(0, h.saturating_sub(1)),
            width: w,
            height: h,
            costs: flip_rows(&costs, w, h),
            background: flip_rows(&background, w, h),
            train_ids: Some(flip_rows(&ids, w, h)),
            observed: flip_rows(
                &r.cells.iter().map(Option::is_some).collect::<Vec<bool>>(),
                w,
                h,
            ),
        })
    }

    /// The costmap of a map_server map: "no information" → the unknown cost, optional smoothing.
    pub fn from_map_server(m: &MapServerMap, s: &MapServerSettings) -> Result<CostGrid, PlanError> {
        let unknown = unknown_cost_checked(s.unknown_cost, "map_server.unknown_cost")?;
        let (w, h) = (m.width, m.height);
        let background: Vec<[u8; 3]> = m
            .costs
            .iter()
            .map(|&c| {
                if c == COST_NO_INFORMATION {
                    [96, 112, 140]
                } else {
                    let g = 255 - c;
                    [g, g, g]
                }
            })
            .collect();
        let mut costs: Vec<u8> = m
            .costs
            .iter()
            .map(|&c| if c == COST_NO_INFORMATION { unknown } else { c })
            .collect();
        if s.smooth_sigma_cells > 0.0 {
            crate::map::export::smooth_costs(
                &mut costs,
                w,
                h,
                s.smooth_sigma_cells,
                s.smooth_truncate,
            )?;
        }
        Ok(CostGrid {
            frame: CellFrame::MapServer,
            origin: (m.yaml.origin[0], m.yaml.origin[1]),
            resolution: m.yaml.resolution,
            first_cell: CellCoord::new(0, 0),
            width: w,
            height: h,
            observed: m.costs.iter().map(|&c| c != COST_NO_INFORMATION).collect(),
            costs,
            background,
            train_ids: None,
        })
    }

    /// Reads a map source with `settings`.
    pub fn open(source: &MapSource, settings: &PlanSettings) -> Result<CostGrid, PlanError> {
        match source {
            MapSource::Pipeline(dir) => {
                unknown_cost_checked(settings.costmap.unknown_cost, "costmap.unknown_cost")?;
                Self::from_pipeline_map(dir, &settings.costmap)
            }
            MapSource::MapServer(yaml) => {
                let m = read_map_server(yaml, settings.map_server.pixels)?;
                Self::from_map_server(&m, &settings.map_server)
            }
        }
    }

    /// The core's view of the costs.
    pub fn view(&self) -> Result<CostView<'_>, PlanError> {
        CostView::new(self.first_cell, self.width, self.height, &self.costs).map_err(|e| {
            PlanError::Config(format!("a {} × {} map: {e:?}", self.width, self.height))
        })
    }

    /// The cell containing `(x, y)` metres (it may lie outside the grid).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<CellCoord> {
        let (fx, fy) = match self.frame {
            CellFrame::Pipeline => ((x / self.resolution).floor(), (y / self.resolution).floor()),
            CellFrame::MapServer => (
                ((x - self.origin.0) / self.resolution).floor(),
                ((y - self.origin.1) / self.resolution).floor(),
            ),
        };
        let ok = |v: f64| v.is_finite() && v >= f64::from(i32::MIN) && v <= f64::from(i32::MAX);
        (ok(fx) && ok(fy)).then(|| CellCoord::new(fx as i32, fy as i32))
    }

    /// Local (x, y) of a cell, if inside.
    pub fn local(&self, c: CellCoord) -> Option<(usize, usize)> {
        let dx = i64::from(c.x) - i64::from(self.first_cell.x);
        let dy = i64::from(c.y) - i64::from(self.first_cell.y);
        (dx >= 0 && dy >= 0 && (dx as usize) < self.width && (dy as usize) < self.height)
            .then_some((dx as usize, dy as usize))
    }

    /// The planner's cost of a cell.
    pub fn cost(&self, c: CellCoord) -> Option<u8> {
        let (x, y) = self.local(c)?;
        self.costs.get(y * self.width + x).copied()
    }

    /// Whether the source had information on the cell containing `(x, y)` metres
    /// ([`CostGrid::observed`]); `false` outside the grid.
    pub fn observed_at(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y)
            .and_then(|c| self.local(c))
            .and_then(|(lx, ly)| self.observed.get(ly * self.width + lx).copied())
            .unwrap_or(false)
    }

    /// Metres of a cell's centre.
    pub fn centre(&self, c: CellCoord) -> (f64, f64) {
        match self.frame {
            CellFrame::Pipeline => (
                (f64::from(c.x) + 0.5) * self.resolution,
                (f64::from(c.y) + 0.5) * self.resolution,
            ),
            CellFrame::MapServer => (
                self.origin.0 + (f64::from(c.x) + 0.5) * self.resolution,
                self.origin.1 + (f64::from(c.y) + 0.5) * self.resolution,
            ),
        }
    }

    /// The map's extent in metres: (x_min, x_max, y_min, y_max).
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        (
            self.origin.0,
            self.origin.0 + self.width as f64 * self.resolution,
            self.origin.1,
            self.origin.1 + self.height as f64 * self.resolution,
        )
    }

    /// The cell of an endpoint, checked: inside the map and passable.
    pub fn endpoint(&self, what: &str, x: f64, y: f64) -> Result<CellCoord, PlanError> {
        let err = |reason: String| PlanError::Endpoint {
            what: what.to_string(),
            x,
            y,
            reason,
        };
        if !(x.is_finite() && y.is_finite()) {
            return Err(err("not a finite coordinate".into()));
        }
        let (x0, x1, y0, y1) = self.extent();
        let outside = || {
            err(format!(
                "outside the map (x {x0:.3} .. {x1:.3} m, y {y0:.3} .. {y1:.3} m)"
            ))
        };
        let cell = self.cell_of(x, y).ok_or_else(outside)?;
        let cost = self.cost(cell).ok_or_else(outside)?;
        if cost >= COST_INSCRIBED {
            let kind = if cost >= COST_LETHAL {
                "lethal"
            } else {
                "inscribed"
            };
            return Err(err(format!(
                "in an obstacle: cell ({}, {}) has cost {cost} ({kind}, impassable)",
                cell.x, cell.y
            )));
        }
        Ok(cell)
    }
}

/// One route to plan.
#[derive(Clone, Debug, PartialEq)]
pub struct RouteRequest {
    pub start: (f64, f64),
    pub goal: (f64, f64),
}

/// How a route ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteStatus {
    Ok,
    /// The goal is not reachable from the start.
    NoPath,
    /// The planner refused (a path cost past 2³¹, …): see `message`.
    Failed,
}

/// A planned route (`routes.json`, docs/FORMAT.md "Plan outputs").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Route {
    /// Requested start and goal, metres.
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub start_cell: [i32; 2],
    pub goal_cell: [i32; 2],
    pub status: RouteStatus,
    pub message: Option<String>,
    /// Sum of step costs `L · (base + cost)` (core/src/plan.rs); 0 unless ok.
    pub cost: u64,
    /// Length of the cell path, metres (straight steps one cell, diagonal √2 cells).
    pub length_m: f64,
    /// Cells the A* expanded.
    pub expansions: u32,
    pub max_open: u32,
    /// Time of the A* call alone.
    pub seconds: f64,
    /// The path, start first.
    pub cells: Vec<[i32; 2]>,
    /// Cell centres of the path, metres.
    pub poses: Vec<[f64; 2]>,
}

/// Host scratch for the core's A*, sized to the map (module doc).
pub struct Planner {
    config: CorePlanConfig,
    g: Vec<u32>,
    open: Vec<OpenEntry>,
    path: Vec<CellCoord>,
}

impl Planner {
    pub fn new(grid: &CostGrid, settings: &PlanSettings) -> Result<Planner, PlanError> {
        let n = grid.width * grid.height;
        Ok(Planner {
            config: settings.core()?,
            g: vec![0; n],
            open: vec![OpenEntry::EMPTY; n.max(1)],
            path: vec![CellCoord::default(); n.max(1)],
        })
    }

    /// Plans one route; the endpoints must come from [`CostGrid::endpoint`].
    pub fn plan(
        &mut self,
        grid: &CostGrid,
        req: &RouteRequest,
        start: CellCoord,
        goal: CellCoord,
    ) -> Result<Route, PlanError> {
        let view = grid.view()?;
        let mut scratch = ScratchMut::new(&mut self.g, &mut self.open);
        let t = Instant::now();
        let result = core_plan(
            &view,
            start,
            goal,
            &self.config,
            &mut scratch,
            &mut self.path,
        );
        let seconds = t.elapsed().as_secs_f64();
        let mut route = Route {
            start: [req.start.0, req.start.1],
            goal: [req.goal.0, req.goal.1],
            start_cell: [start.x, start.y],
            goal_cell: [goal.x, goal.y],
            status: RouteStatus::Ok,
            message: None,
            cost: 0,
            length_m: 0.0,
            expansions: 0,
            max_open: 0,
            seconds,
            cells: Vec::new(),
            poses: Vec::new(),
        };
        match result {
            Ok(out) => {
                let path = self.path.get(..out.len).unwrap_or(&[]);
                route.cost = u64::from(out.cost);
                route.expansions = out.expanded;
                route.max_open = out.max_open;
                route.cells = path.iter().map(|c| [c.x, c.y]).collect();
                route.poses = path
                    .iter()
                    .map(|&c| {
                        let (x, y) = grid.centre(c);
                        [x, y]
                    })
                    .collect();
                route.length_m = path
                    .windows(2)
                    .map(|p| {
                        let diagonal = p[0].x != p[1].x && p[0].y != p[1].y;
                        if diagonal {
                            grid.resolution * std::f64::consts::SQRT_2
                        } else {
                            grid.resolution
                        }
                    })
                    .sum();
            }
            Err(CorePlanError::NoPath) => {
                route.status = RouteStatus::NoPath;
                route.message = Some("the goal is not reachable from the start".into());
            }
            Err(e) => {
                route.status = RouteStatus::Failed;
                route.message = Some(e.to_string());
            }
        }
        Ok(route)
    }
}

/// The map a plan ran on (`routes.json` `map`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    pub source: PathBuf,
    pub kind: CellFrame,
    pub resolution: f64,
    /// South-west corner of the grid, metres.
    pub origin: [f64; 2],
    pub width: usize,
    pub height: usize,
    /// The cell coordinate of the south-west cell.
    pub first_cell: [i32; 2],
}

/// `routes.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    pub format_version: u32,
    pub map: MapInfo,
    pub settings: PlanSettings,
    /// The costmap the planner used (map_server YAML, relative to the output directory).
    pub costmap: String,
    pub picture: String,
    pub routes: Vec<Route>,
}

impl PlanReport {
    /// Reads a `routes.json` written by [`plan_routes`] (`format_version` 1).
    pub fn read(path: &Path) -> Result<PlanReport, PlanError> {
        let err = |field: &str, reason: String| PlanError::Routes {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let text =
            std::fs::read_to_string(path).map_err(|e| err("file", format!("cannot read: {e}")))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            err(
                &format!("line {} column {}", e.line(), e.column()),
                format!("not JSON: {e}"),
            )
        })?;
        let version = v.get("format_version").and_then(serde_json::Value::as_u64);
        if version != Some(u64::from(FORMAT_VERSION)) {
            return Err(err(
                "format_version",
                format!(
                    "expected {FORMAT_VERSION} (a routes.json of `trackletmapper plan`), found {}",
                    v.get("format_version")
                        .map_or("nothing".to_string(), |x| x.to_string())
                ),
            ));
        }
        serde_json::from_value(v).map_err(|e| {
            err(
                "routes.json",
                format!("expected the layout of docs/FORMAT.md \"Plan outputs\": {e}"),
            )
        })
    }

    /// The costmap these routes were planned on: `map.source` — or `map_override`, a map
    /// of the same kind — opened with the recorded `settings`, and checked to have the
    /// recorded geometry (`map.resolution`, `origin`, `width`, `height`, `first_cell`), so
    /// a map rebuilt or moved since is an error, not a silently different mask. A relative
    /// `map.source` is as `plan` was given it: relative to the directory it ran in.
    /// `path` is the `routes.json` (for errors).
    pub fn planning_grid(
        &self,
        path: &Path,
        map_override: Option<&Path>,
    ) -> Result<CostGrid, PlanError> {
        let err = |field: &str, reason: String| PlanError::Routes {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let dir = map_override.unwrap_or(&self.map.source).to_path_buf();
        let field = if map_override.is_some() {
            "the map given instead of map.source"
        } else {
            "map.source"
        };
        if !dir.exists() {
            return Err(err(
                field,
                format!(
                    "{} does not exist (a relative map.source is relative to the directory `plan` ran in; give the map explicitly)",
                    dir.display()
                ),
            ));
        }
        let source = match self.map.kind {
            CellFrame::Pipeline => MapSource::Pipeline(dir.clone()),
            CellFrame::MapServer => MapSource::MapServer(dir.clone()),
        };
        let grid = CostGrid::open(&source, &self.settings)?;
        let m = &self.map;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let same = grid.frame == m.kind
            && grid.width == m.width
            && grid.height == m.height
            && [grid.first_cell.x, grid.first_cell.y] == m.first_cell
            && close(grid.resolution, m.resolution)
            && close(grid.origin.0, m.origin[0])
            && close(grid.origin.1, m.origin[1]);
        if !same {
            return Err(err(
                field,
                format!(
                    "{} is not the map these routes were planned on: it is {} × {} cells of {} m from ({}, {}) m (first cell {:?}), routes.json records {} × {} cells of {} m from ({}, {}) m (first cell {:?})",
                    dir.display(),
                    grid.width,
                    grid.height,
                    grid.resolution,
                    grid.origin.0,
                    grid.origin.1,
                    [grid.first_cell.x, grid.first_cell.y],
                    m.width,
                    m.height,
                    m.resolution,
                    m.origin[0],
                    m.origin[1],
                    m.first_cell
                ),
            ));
        }
        Ok(grid)
    }
}

/// Route colour and start / goal marker colours of the picture.
pub const ROUTE_COLOUR: [u8; 3] = [255, 0, 255];
pub const START_COLOUR: [u8; 3] = [255, 255, 255];
pub const GOAL_COLOUR: [u8; 3] = [0, 255, 255];

/// The routes over the grid's background, north up, scaled to ≥ ~800 px (at most 8×).
pub fn render(grid: &CostGrid, routes: &[Route]) -> image::RgbImage {
    let (w, h) = (grid.width, grid.height);
    let k = (800 / w.max(h).max(1)).clamp(1, 8) as u32;
    let mut img = image::RgbImage::new(w as u32 * k, h as u32 * k);
    let mut paint = |c: [i32; 2], colour: [u8; 3], radius: i64| {
        let Some((x, y)) = grid.local(CellCoord::new(c[0], c[1])) else {
            return;
        };
        let (row, col) = ((h - 1 - y) as i64, x as i64);
        let (k64, r) = (i64::from(k), radius);
        for py in (row * k64 - r)..((row + 1) * k64 + r) {
            for px in (col * k64 - r)..((col + 1) * k64 + r) {
                if px >= 0 && py >= 0 && px < img.width() as i64 && py < img.height() as i64 {
                    img.put_pixel(px as u32, py as u32, image::Rgb(colour));
                }
            }
        }
    };
    for y in 0..h {
        for x in 0..w {
            let colour = grid.background.get(y * w + x).copied().unwrap_or([0; 3]);
            let c = grid.first_cell;
            paint([c.x + x as i32, c.y + y as i32], colour, 0);
        }
    }
    let marker = (w.max(h) as i64 * i64::from(k) / 200).max(2);
    let route_radius = i64::from(k == 1);
    for r in routes {
        for c in &r.cells {
            paint(*c, ROUTE_COLOUR, route_radius);
        }
    }
    for r in routes {
        paint(r.start_cell, [0; 3], marker + 1);
        paint(r.start_cell, START_COLOUR, marker);
        paint(r.goal_cell, [0; 3], marker + 1);
        paint(r.goal_cell, GOAL_COLOUR, marker);
    }
    img
}

/// The stage: plans `requests` on `source` and writes the outputs into `out` (module doc).
pub fn plan_routes(
    source: &MapSource,
    requests: &[RouteRequest],
    settings: &PlanSettings,
    out: &Path,
) -> Result<PlanReport, PlanError> {
    if requests.is_empty() {
        return Err(PlanError::Config(
            "no route requested: give --start x,y --goal x,y or --route x0,y0:x1,y1".into(),
        ));
    }
    let grid = CostGrid::open(source, settings)?;
    let mut ends = Vec::with_capacity(requests.len());
    for (i, r) in requests.iter().enumerate() {
        let s = grid.endpoint(&format!("route {}: start", i + 1), r.start.0, r.start.1)?;
        let g = grid.endpoint(&format!("route {}: goal", i + 1), r.goal.0, r.goal.1)?;
        ends.push((s, g));
    }
    let mut planner = Planner::new(&grid, settings)?;
    let mut routes = Vec::with_capacity(requests.len());
    for (r, &(s, g)) in requests.iter().zip(&ends) {
        routes.push(planner.plan(&grid, r, s, g)?);
    }
    std::fs::create_dir_all(out).map_err(|e| crate::fsutil::PathError::new(out, e))?;
    crate::fsutil::remove_stale_temps(out)?;
    write_cost_map(
        out,
        files::COSTMAP,
        &CostLayer {
            costs: &grid.costs,
            width: grid.width,
            height: grid.height,
            resolution: grid.resolution,
            origin: grid.origin,
        },
        "The costs `trackletmapper plan` planned on (unknown space already at its cost).",
    )?;
    let picture = render(&grid, &routes);
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            picture.as_raw(),
            picture.width(),
            picture.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| PlanError::Config(format!("{}: PNG encoding: {e}", files::PICTURE)))?;
    crate::fsutil::write_bytes_atomic(&out.join(files::PICTURE), &png)?;
    let source_path = match source {
        MapSource::Pipeline(p) | MapSource::MapServer(p) => p.clone(),
    };
    let report = PlanReport {
        format_version: FORMAT_VERSION,
        map: MapInfo {
            source: source_path,
            kind: grid.frame,
            resolution: grid.resolution,
            origin: [grid.origin.0, grid.origin.1],
            width: grid.width,
            height: grid.height,
            first_cell: [grid.first_cell.x, grid.first_cell.y],
        },
        settings: settings.clone(),
        costmap: format!("{}.yaml", files::COSTMAP),
        picture: files::PICTURE.to_string(),
        routes,
    };
    let json = serde_json::to_vec_pretty(&report)
        .map_err(|e| PlanError::Config(format!("{}: {e}", files::ROUTES)))?;
    crate::fsutil::write_bytes_atomic(&out.join(files::ROUTES), &json)?;
    Ok(report)
}
