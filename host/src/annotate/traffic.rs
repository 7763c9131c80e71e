//! # The area traffic map: who passes where, over every run of an area (issue #36)
//!
//! The paper labels a frame from the footprints seen around it: the robot's own path is
//! Pedestrian, a vehicle's Road, and Crossing only where two strips meet in the image. So
//! the ego path over a crossing is called Pedestrian and a vehicle path over one Road.
//! This module aggregates instead, in **world space**, over every recording of one area
//! (recordings that share a world frame, such as the synthetic runs `train` and `eval`):
//!
//! 1. **Usage grid** ([`UsageGrid`]). Square cells of [`TrafficConfig::cell_size_m`] with
//!    global integer coordinates (`floor(x / cell_size)`, as the core's grids), each holding
//!    [`CellUsage`]: passes of the robot (ego), of pedestrians and of moving vehicles, and
//!    the first and last time anything passed. A *pass* is one track over one cell: every
//!    track (the robot's path of one run is one track) counts at most once per cell, however
//!    many frames it spends there. Footprints are the paper's: pedestrians 0.25 m, vehicles
//!    1.0 m, the robot half its base width on each side of the path; quads between
//!    consecutive poses (corners offset along each pose's heading normal) are rasterized
//!    into cells with the core's polygon rasterizer ([`fill_polygon_spans`]: a cell is inside
//!    when its centre is). Vehicles whose track moves less than
//!    [`TrafficConfig::min_vehicle_travel_m`] are parked, not traffic: they count as
//!    parked passes over a disc of the vehicle footprint's half-width around their median
//!    position, vehicle evidence (a parking strip is carriageway: Road) only with
//!    [`TrafficConfig::parked_vehicles`].
//! 2. **Shards and merge.** Each run makes its own grid ([`run_shard`]); grids merge by
//!    summing counts (saturating) and taking the min / max of times ([`UsageGrid::merge`]),
//!    which is associative and commutative, and cells are kept sorted, so shards from any
//!    number of machines reduce to the same bytes in any order.
//! 3. **Labels** ([`AreaLabeller`]). Every ground pixel of a frame — not a LiDAR obstacle,
//!    its ray meeting the LiDAR ground map ([`crate::map::observe::ground_hit`], the map's
//!    own back-projection) within [`TrafficConfig::max_range_m`], and not hidden behind a
//!    nearer LiDAR surface (the footprint occlusion test) — looks up its cell: walkers
//!    (ego + pedestrians) with at least [`TrafficConfig::min_walker_passes`] passes set the
//!    walker source bits, vehicles with at least [`TrafficConfig::min_vehicle_passes`] the
//!    vehicle bit. The core's resolution then makes it Crossing (both), Road (vehicles only)
//!    or Pedestrian (walkers only), whatever the time or run; obstacles stay on top as in
//!    the paper's rule; a cell with no evidence leaves the pixel unknown (255).
//! 4. **Region cues** ([`Evidence`]): cells both walked and driven are nearly all crossing
//!    but cover little of it, so driven-only cells within [`TrafficConfig::crossing_grow_m`]
//!    of one are Crossing too, and a walker-only cell whose LiDAR ground lies at road level
//!    (below the curb: within [`TrafficConfig::road_level_m`] of the driven cells' median
//!    ground around it) is a walker on the carriageway: Crossing. Footprints cover a strip
//!    of each lane, curbs bound the carriageway: LiDAR ground reached from the driven cells
//!    without climbing a curb is Road, and Crossing near crossing evidence and along the
//!    line a walker's strip draws across the road ([`carriageway_regions`]). Each cue is
//!    switchable; `traffic/evidence.png` shows what they give.
//!
//! Outputs (`docs/FORMAT.md` "Annotation"): `traffic/usage.txt` (the merged grid of the
//! area, text), `traffic/shard.txt` (this run's own grid, same format),
//! `traffic/usage.png` (one pixel per cell, north up: walker-only cells in the Pedestrian
//! colour, vehicle-only in the Road colour, both in the Crossing colour, none black) and
//! `traffic/evidence.png` (the class each cell labels this run with, after the cues).
//!
//! Owns: the usage grid, its text and picture, the area rule's per-pixel lookup. Must not:
//! read `gt/`.

// `!(a < b)` is written on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::{hash_map::Entry, BTreeMap, HashMap, VecDeque};
use std::path::Path;

use nalgebra::{Isometry3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::SurfaceClass;
use trackletmapper_core::footprint::SourceFlags;
use trackletmapper_core::raster::fill_polygon_spans;

use super::ground::GroundMap;
use super::tracklets::Tracklet3d;
use super::AnnotateError;
use crate::map::observe::{ground_hit, ObserveConfig, PixelRays};
use crate::recording::{layout, MotClass, Recording};

/// Output file names, relative to the annotation directory.
pub mod files {
    pub const DIR: &str = "traffic";
    pub const USAGE_TXT: &str = "traffic/usage.txt";
    pub const SHARD_TXT: &str = "traffic/shard.txt";
    pub const USAGE_PNG: &str = "traffic/usage.png";
    pub const EVIDENCE_PNG: &str = "traffic/evidence.png";
}

/// How per-frame labels are made from the footprints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rule {
    /// The paper's image-space rule: footprints around the frame's time, painted into the
    /// image; walker ∩ vehicle strips are Crossing. Selectable by name, so the paper's
    /// Table 1 is still reproduced.
    Paper,
    /// The area traffic map: every ground pixel classed by who passed its world cell in
    /// any run of the area (module doc). The default: the best measured (docs/BENCHMARKS.md
    /// "Area traffic map (issue 36)": on the default world's eight runs Road precision 91.0
    /// against the paper rule's 80.0, Pedestrian 96.8 against 89.0, Crossing recall 19.6
    /// against 1.4; the D0 model 67.9 held-out mIoU against 61.2).
    #[default]
    Area,
}

impl Rule {
    pub fn name(self) -> &'static str {
        match self {
            Rule::Paper => "paper",
            Rule::Area => "area",
        }
    }
}

impl std::str::FromStr for Rule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Rule::Paper),
            "area" => Ok(Rule::Area),
            other => Err(format!("expected paper or area, found {other:?}")),
        }
    }
}

impl std::fmt::Display for Rule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Parameters of the usage grid and of the area rule (table `[traffic]` of the annotate
/// config TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrafficConfig {
    /// Cell edge (metres).
    pub cell_size_m: f64,
    /// Fewest walker passes (ego + pedestrians) that make a cell walked.
    pub min_walker_passes: u32,
    /// Fewest vehicle passes that make a cell driven.
    pub min_vehicle_passes: u32,
    /// Vehicle tracks whose points span less than this (bounding-box diagonal, metres)
    /// are parked cars, not traffic.
    pub min_vehicle_travel_m: f64,
    /// The parked-vehicle cue: a parked car's ground is carriageway (a parking strip), so
    /// its footprint is vehicle evidence: Road. Off by default: on the default world it
    /// labels pavement Crossing (docs/BENCHMARKS.md "Carriageway regions"); the passes are
    /// counted either way.
    pub parked_vehicles: bool,
    /// Recordings annotated together must pass within this distance of one another (their
    /// usage extents, metres), else they are refused as recordings of different areas.
    pub max_area_gap_m: f64,
    /// Vehicle-only cells within this distance (metres) of a cell both walked and driven
    /// are Crossing too: a walker crosses a road on a band a few metres wide, its own
    /// footprint covers a strip of it (0 = off).
    pub crossing_grow_m: f64,
    /// The carriageway cue ([`Evidence::new`]): a walker-only cell whose LiDAR ground lies
    /// less than this above the driven cells' around it is Crossing (metres; 0 = off).
    pub road_level_m: f64,
    /// Radius of the driven cells that give the road level (metres) ...
    pub road_level_radius_m: f64,
    /// ... and how many of them it needs.
    pub road_level_min_cells: usize,
    /// The carriageway region cue ([`Evidence::new`]): LiDAR ground without evidence that
    /// is reached from a driven cell within this distance (metres, along the ground)
    /// without climbing a curb is Road — Crossing within [`Self::crossing_region_m`] of
    /// crossing evidence (0 = off).
    pub road_region_m: f64,
    /// Region cells this close to a cell of crossing evidence are Crossing (metres).
    pub crossing_region_m: f64,
    /// A crossing spans the carriageway: a line of crossing evidence (a walker's strip
    /// across the road) is extended along itself, inside the region, up to this far past
    /// its ends (metres; 0 = off) ...
    pub crossing_span_m: f64,
    /// ... as a band this wide to each side of the line (metres): half a crossing.
    pub crossing_band_m: f64,
    /// Largest height step between neighbouring ground cells of one carriageway region
    /// (metres): a curb is a larger one.
    pub curb_step_m: f64,
    /// Ground pixels farther than this from the camera (horizontal, metres) stay unknown.
    pub max_range_m: f64,
    /// Search radius for a known LiDAR ground cell around a pixel's hit (metres).
    pub ground_search_m: f64,
    /// Most re-intersections of a pixel's ray with the ground map.
    pub ground_iterations: usize,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        TrafficConfig {
            cell_size_m: 0.2,
            min_walker_passes: 1,
            min_vehicle_passes: 1,
            min_vehicle_travel_m: 3.0,
            parked_vehicles: false,
            max_area_gap_m: 100.0,
            crossing_grow_m: 1.5,
            road_level_m: 0.04,
            road_level_radius_m: 6.0,
            road_level_min_cells: 5,
            road_region_m: 4.0,
            crossing_region_m: 1.5,
            crossing_span_m: 12.0,
            crossing_band_m: 1.75,
            curb_step_m: 0.05,
            max_range_m: 40.0,
            ground_search_m: 0.5,
            ground_iterations: 4,
        }
    }
}

/// What passed over one cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellUsage {
    /// Passes of the robot (one per run whose path covers the cell).
    pub ego: u32,
    /// Passes of pedestrian tracks.
    pub pedestrian: u32,
    /// Passes of moving vehicle tracks.
    pub vehicle: u32,
    /// Passes of parked vehicle tracks.
    pub parked: u32,
    /// Earliest and latest time of a footprint over the cell (recording clock, seconds).
    pub first_s: f64,
    pub last_s: f64,
}

impl CellUsage {
    /// Walker passes: ego + pedestrians.
    pub fn walkers(&self) -> u32 {
        self.ego.saturating_add(self.pedestrian)
    }

    /// Sums counts and widens the time span (associative, commutative).
    pub fn merge(&mut self, o: &CellUsage) {
        self.ego = self.ego.saturating_add(o.ego);
        self.pedestrian = self.pedestrian.saturating_add(o.pedestrian);
        self.vehicle = self.vehicle.saturating_add(o.vehicle);
        self.parked = self.parked.saturating_add(o.parked);
        self.first_s = self.first_s.min(o.first_s);
        self.last_s = self.last_s.max(o.last_s);
    }

    /// The source bits this cell's evidence sets (0: not enough evidence).
    pub fn flags(&self, cfg: &TrafficConfig) -> u8 {
        let mut f = 0;
        if self.walkers() >= cfg.min_walker_passes.max(1) {
            if self.ego > 0 {
                f |= SourceFlags::EGO.0;
            }
            if self.pedestrian > 0 {
                f |= SourceFlags::PEDESTRIAN.0;
            }
        }
        let parked = if cfg.parked_vehicles { self.parked } else { 0 };
        if self.vehicle.saturating_add(parked) >= cfg.min_vehicle_passes.max(1) {
            f |= SourceFlags::VEHICLE.0;
        }
        f
    }
}

/// First line of `usage.txt` (v2 added the parked column).
const HEADER: &str = "# trackletmapper usage grid v2";
/// Prefix of a member line (v2 files before members had none).
const MEMBER: &str = "# member ";

/// Who passed a track: selects the counter of [`CellUsage`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Agent {
    Ego,
    Pedestrian,
    Vehicle,
}

/// A pose of a path: time, world position on the ground, heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPose {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

/// Cells with their usage, sorted by (y, x) (module doc, step 1).
#[derive(Clone, Debug, PartialEq)]
pub struct UsageGrid {
    pub cell_size_m: f64,
    /// Key `(y, x)`: global cell coordinates.
    cells: BTreeMap<(i32, i32), CellUsage>,
    /// The runs whose shards this grid sums, sorted by path: a shard has one, the area's
    /// grid all of them (a merge unites them, so the labelling step of any run knows the
    /// whole area without seeing the other runs).
    members: Vec<AreaMember>,
}

/// One run counted in a usage grid.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct AreaMember {
    pub recording: std::path::PathBuf,
    /// Its 3D tracklets (0: only its ego path counts).
    pub tracklets: usize,
}

/// Counts over a grid's cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct UsageSummary {
    pub cells: usize,
    /// Cells with walker evidence only, vehicle evidence only, both (at the thresholds).
    pub walker_cells: usize,
    pub vehicle_cells: usize,
    pub both_cells: usize,
}

impl UsageGrid {
    pub fn new(cell_size_m: f64) -> UsageGrid {
        UsageGrid {
            cell_size_m,
            cells: BTreeMap::new(),
            members: Vec::new(),
        }
    }

    /// The runs this grid sums, sorted by path.
    pub fn members(&self) -> &[AreaMember] {
        &self.members
    }

    /// Whether `recording` is one of [`members`](Self::members) (paths compared as given,
    /// then canonicalised, so `./a` and `/abs/a` name one run).
    pub fn has_member(&self, recording: &Path) -> bool {
        let canonical = |p: &Path| std::fs::canonicalize(p).ok();
        self.members.iter().any(|m| {
            m.recording == recording
                || canonical(&m.recording).is_some_and(|c| Some(c) == canonical(recording))
        })
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The usage of global cell `(x, y)`.
    pub fn get(&self, x: i32, y: i32) -> Option<&CellUsage> {
        self.cells.get(&(y, x))
    }

    /// The usage of the cell holding world point `(x, y)` (metres).
    pub fn at(&self, x: f64, y: f64) -> Option<&CellUsage> {
        let c = |v: f64| {
            let k = (v / self.cell_size_m).floor();
            (k.is_finite() && k.abs() < i32::MAX as f64).then_some(k as i32)
        };
        self.get(c(x)?, c(y)?)
    }

    /// Cells `((x, y), usage)` in (y, x) order.
    pub fn iter(&self) -> impl Iterator<Item = ((i32, i32), &CellUsage)> {
        self.cells.iter().map(|(&(y, x), u)| ((x, y), u))
    }

    /// Adds one use of cell `(x, y)`.
    pub fn add_cell(&mut self, x: i32, y: i32, usage: CellUsage) {
        self.cells
            .entry((y, x))
            .and_modify(|u| u.merge(&usage))
            .or_insert(usage);
    }

    /// Merges `other` into `self`: counts summed, times widened, members united. Errors on
    /// different cell sizes and on a run counted in both (its passes would count twice).
    /// Associative and commutative, so any tree of merges gives the same grid.
    pub fn merge(&mut self, other: &UsageGrid) -> Result<(), AnnotateError> {
        if self.cell_size_m.to_bits() != other.cell_size_m.to_bits() {
            return Err(AnnotateError::invalid(
                files::USAGE_TXT,
                format!(
                    "cannot merge usage grids of {} m and {} m cells",
                    self.cell_size_m, other.cell_size_m
                ),
            ));
        }
        if let Some(m) = other
            .members
            .iter()
            .find(|m| self.members.iter().any(|s| s.recording == m.recording))
        {
            return Err(AnnotateError::invalid(
                &m.recording,
                "--rule area: the recording's shard is in the merge twice (its passes would count twice)",
            ));
        }
        for (&k, u) in &other.cells {
            self.cells.entry(k).and_modify(|v| v.merge(u)).or_insert(*u);
        }
        self.members.extend(other.members.iter().cloned());
        self.members.sort();
        Ok(())
    }

    /// Inclusive cell extent `(x0, y0, x1, y1)`; `None` when empty.
    pub fn extent(&self) -> Option<(i32, i32, i32, i32)> {
        let (&(y0, _), _) = self.cells.first_key_value()?;
        let (&(y1, _), _) = self.cells.last_key_value()?;
        let x0 = self.cells.keys().map(|k| k.1).min()?;
        let x1 = self.cells.keys().map(|k| k.1).max()?;
        Some((x0, y0, x1, y1))
    }

    /// Whether the extents of `self` and `other`, each widened by `margin_m`, intersect
    /// (runs of one area pass near each other; runs of different areas do not).
    pub fn near(&self, other: &UsageGrid, margin_m: f64) -> bool {
        let (Some(a), Some(b)) = (self.extent(), other.extent()) else {
            return false;
        };
        let m = (margin_m.max(0.0) / self.cell_size_m)
            .ceil()
            .min(f64::from(i32::MAX / 4)) as i64;
        let (a, b) = (
            [a.0, a.1, a.2, a.3].map(i64::from),
            [b.0, b.1, b.2, b.3].map(i64::from),
        );
        a[0] - m <= b[2] + m && b[0] - m <= a[2] + m && a[1] - m <= b[3] + m && b[1] - m <= a[3] + m
    }

    pub fn summary(&self, cfg: &TrafficConfig) -> UsageSummary {
        let mut s = UsageSummary {
            cells: self.len(),
            ..UsageSummary::default()
        };
        for u in self.cells.values() {
            let f = u.flags(cfg);
            let walk = f & (SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0) != 0;
            let drive = f & SourceFlags::VEHICLE.0 != 0;
            match (walk, drive) {
                (true, true) => s.both_cells += 1,
                (true, false) => s.walker_cells += 1,
                (false, true) => s.vehicle_cells += 1,
                (false, false) => {}
            }
        }
        s
    }

    /// Adds one track: its footprint (quads between consecutive poses, `half_width_m` on
    /// each side) counts once per covered cell for `agent`.
    pub fn add_track(&mut self, agent: Agent, half_width_m: f64, poses: &[PathPose]) {
        let s = self.cell_size_m;
        if !(s > 0.0) || !(half_width_m > 0.0) {
            return;
        }
        // Cell -> (first, last) time of this track over it.
        let mut covered: BTreeMap<(i32, i32), (f64, f64)> = BTreeMap::new();
        for pair in poses.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let corner = |p: &PathPose, side: f64| {
                let (sn, cs) = p.yaw.sin_cos();
                (
                    p.x - side * half_width_m * sn,
                    p.y + side * half_width_m * cs,
                )
            };
            let quad = [
                corner(a, 1.0),
                corner(b, 1.0),
                corner(b, -1.0),
                corner(a, -1.0),
            ];
            if quad.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())) {
                continue;
            }
            // The quad's cell window; cell (i, j) has its centre at pixel (i − i0, j − j0).
            let lo =
                |f: fn(&(f64, f64)) -> f64| quad.iter().map(f).fold(f64::INFINITY, f64::min) / s;
            let hi = |f: fn(&(f64, f64)) -> f64| {
                quad.iter().map(f).fold(f64::NEG_INFINITY, f64::max) / s
            };
            let (fx0, fy0, fx1, fy1) = (lo(|p| p.0), lo(|p| p.1), hi(|p| p.0), hi(|p| p.1));
            let limit = f64::from(i32::MAX / 2);
            if [fx0, fy0, fx1, fy1].iter().any(|v| v.abs() > limit) {
                continue;
            }
            let (i0, j0) = (fx0.floor() as i32 - 1, fy0.floor() as i32 - 1);
            let (w, h) = (
                (fx1.ceil() as i32 - i0 + 2) as usize,
                (fy1.ceil() as i32 - j0 + 2) as usize,
            );
            // A jump of hundreds of metres between two poses is not a footprint.
            if w.saturating_mul(h) > 4_000_000 {
                continue;
            }
            let poly: Vec<Point2<f32>> = quad
                .iter()
                .map(|&(x, y)| {
                    Point2::new(
                        (x / s - 0.5 - f64::from(i0)) as f32,
                        (y / s - 0.5 - f64::from(j0)) as f32,
                    )
                })
                .collect();
            let (t0, t1) = (a.t.min(b.t), a.t.max(b.t));
            // Cannot fail: 4 finite vertices.
            let _ = fill_polygon_spans(&poly, w, h, |row, xs, xe| {
                let y = j0 + row as i32;
                for col in xs..xe {
                    covered
                        .entry((y, i0 + col as i32))
                        .and_modify(|(f, l)| {
                            *f = f.min(t0);
                            *l = l.max(t1);
                        })
                        .or_insert((t0, t1));
                }
            });
        }
        for ((y, x), (first_s, last_s)) in covered {
            let one = |a: Agent| u32::from(agent == a);
            self.add_cell(
                x,
                y,
                CellUsage {
                    ego: one(Agent::Ego),
                    pedestrian: one(Agent::Pedestrian),
                    vehicle: one(Agent::Vehicle),
                    parked: 0,
                    first_s,
                    last_s,
                },
            );
        }
    }

    /// Adds one parked vehicle: one parked pass over every cell whose centre lies within
    /// `radius_m` of the track's median position.
    pub fn add_parked(&mut self, track: &Tracklet3d, radius_m: f64) {
        let s = self.cell_size_m;
        let median = |f: fn(&super::tracklets::TrackletPoint) -> f64| {
            let mut v: Vec<f64> = track
                .points
                .iter()
                .map(f)
                .filter(|v| v.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        };
        let (Some(x), Some(y)) = (median(|p| p.x), median(|p| p.y)) else {
            return;
        };
        let limit = f64::from(i32::MAX / 2);
        if !(s > 0.0 && radius_m > 0.0 && radius_m < 100.0)
            || x.abs() / s > limit
            || y.abs() / s > limit
        {
            return;
        }
        let first_s = track
            .points
            .iter()
            .map(|p| p.t)
            .fold(f64::INFINITY, f64::min);
        let last_s = track
            .points
            .iter()
            .map(|p| p.t)
            .fold(f64::NEG_INFINITY, f64::max);
        if !(first_s.is_finite() && last_s.is_finite()) {
            return;
        }
        let r = (radius_m / s).ceil() as i32 + 1;
        let (cx, cy) = ((x / s).floor() as i32, (y / s).floor() as i32);
        for j in cy - r..=cy + r {
            for i in cx - r..=cx + r {
                let (px, py) = cell_centre((i, j), s);
                if (px - x).hypot(py - y) <= radius_m {
                    self.add_cell(
                        i,
                        j,
                        CellUsage {
                            ego: 0,
                            pedestrian: 0,
                            vehicle: 0,
                            parked: 1,
                            first_s,
                            last_s,
                        },
                    );
                }
            }
        }
    }

    /// The text form (`docs/FORMAT.md` "Annotation"): a header, one `# member TRACKLETS
    /// PATH` line per run, then one line per cell in (y, x) order: `x y ego pedestrian
    /// vehicle parked first_s last_s`.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = format!("{HEADER}\n# cell_size_m {}\n", self.cell_size_m);
        for m in &self.members {
            let _ = writeln!(s, "{MEMBER}{} {}", m.tracklets, m.recording.display());
        }
        s.push_str("# x y ego pedestrian vehicle parked first_s last_s\n");
        for ((x, y), u) in self.iter() {
            let _ = writeln!(
                s,
                "{x} {y} {} {} {} {} {} {}",
                u.ego, u.pedestrian, u.vehicle, u.parked, u.first_s, u.last_s
            );
        }
        s
    }

    /// Parses [`to_text`](Self::to_text); errors name `path` and the line.
    pub fn parse(path: &Path, text: &str) -> Result<UsageGrid, AnnotateError> {
        let mut lines = text.lines().enumerate();
        let bad =
            |n: usize, why: &str| AnnotateError::invalid(path, format!("line {}: {why}", n + 1));
        match lines.next() {
            Some((_, HEADER)) => {}
            _ => return Err(bad(0, &format!("expected '{HEADER}'"))),
        }
        let cell_size_m = match lines.next() {
            Some((n, l)) => l
                .strip_prefix("# cell_size_m ")
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| *v > 0.0)
                .ok_or_else(|| bad(n, "expected '# cell_size_m SIZE' with SIZE > 0"))?,
            None => return Err(bad(1, "missing cell_size_m")),
        };
        let mut grid = UsageGrid::new(cell_size_m);
        for (n, line) in lines {
            if let Some(member) = line.strip_prefix(MEMBER) {
                let (count, recording) = member
                    .split_once(' ')
                    .and_then(|(c, r)| Some((c.parse::<usize>().ok()?, r)))
                    .filter(|(_, r)| !r.is_empty())
                    .ok_or_else(|| bad(n, "expected '# member TRACKLETS PATH'"))?;
                grid.members.push(AreaMember {
                    recording: recording.into(),
                    tracklets: count,
                });
                continue;
            }
            if line.starts_with('#') || line.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() != 8 {
                return Err(bad(
                    n,
                    "expected 8 fields: x y ego pedestrian vehicle parked first_s last_s",
                ));
            }
            let int = |i: usize, what: &str| {
                f[i].parse::<i32>().map_err(|_| {
                    bad(
                        n,
                        &format!("field {what}: expected an integer, found {:?}", f[i]),
                    )
                })
            };
            let count = |i: usize, what: &str| {
                f[i].parse::<u32>().map_err(|_| {
                    bad(
                        n,
                        &format!("field {what}: expected a count, found {:?}", f[i]),
                    )
                })
            };
            let time = |i: usize, what: &str| {
                f[i].parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        bad(
                            n,
                            &format!("field {what}: expected seconds, found {:?}", f[i]),
                        )
                    })
            };
            grid.add_cell(
                int(0, "x")?,
                int(1, "y")?,
                CellUsage {
                    ego: count(2, "ego")?,
                    pedestrian: count(3, "pedestrian")?,
                    vehicle: count(4, "vehicle")?,
                    parked: count(5, "parked")?,
                    first_s: time(6, "first_s")?,
                    last_s: time(7, "last_s")?,
                },
            );
        }
        grid.members.sort();
        Ok(grid)
    }

    /// One pixel per cell over the grid's extent, north up: walkers only Pedestrian
    /// colour, vehicles only Road colour, both Crossing colour, no evidence black.
    pub fn image(&self, cfg: &TrafficConfig) -> image::RgbImage {
        class_image(self.extent(), self.iter().map(|(k, u)| (k, u.flags(cfg))))
    }

    /// Writes `dir/traffic/usage.txt` and `usage.png` atomically.
    pub fn write_area(&self, dir: &Path, cfg: &TrafficConfig) -> Result<(), AnnotateError> {
        crate::fsutil::write_bytes_atomic(&dir.join(files::USAGE_TXT), self.to_text().as_bytes())?;
        crate::recording::write_png(&dir.join(files::USAGE_PNG), &self.image(cfg))?;
        Ok(())
    }
}

/// One pixel per cell of the inclusive cell extent `(x0, y0, x1, y1)`, north up, in the
/// colour of the class its source bits resolve to (the core's resolution); cells without
/// a class, or outside the extent, stay black.
fn class_image(
    extent: Option<(i32, i32, i32, i32)>,
    cells: impl Iterator<Item = ((i32, i32), u8)>,
) -> image::RgbImage {
    let Some((x0, y0, x1, y1)) = extent else {
        return image::RgbImage::new(1, 1);
    };
    let (w, h) = ((x1 - x0 + 1) as u32, (y1 - y0 + 1) as u32);
    let mut img = image::RgbImage::new(w, h);
    for ((x, y), f) in cells {
        let id = trackletmapper_core::footprint::resolve_train_id(f);
        let inside = (x0..=x1).contains(&x) && (y0..=y1).contains(&y);
        if let (true, Some(class)) = (inside, SurfaceClass::from_train_id(id)) {
            img.put_pixel((x - x0) as u32, (y1 - y) as u32, image::Rgb(class.colour()));
        }
    }
    img
}

/// What building a run's shard counted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ShardStats {
    pub ego_poses: usize,
    pub pedestrian_tracks: usize,
    pub vehicle_tracks: usize,
    /// Vehicle tracks skipped as parked ([`TrafficConfig::min_vehicle_travel_m`]).
    pub parked_vehicle_tracks: usize,
    pub cells: usize,
}

/// One run's usage grid from its SLAM ego path and its 3D tracklets (module doc, step 1).
/// `ego` is the robot's path ([`super::labels::ego_path`]); tracklets are split where
/// consecutive points lie more than `max_gap_s` apart, as the painter does.
pub fn run_shard(
    rec: &Recording,
    ego: &[PathPose],
    tracklets: &[Tracklet3d],
    pedestrian_half_width_m: f64,
    vehicle_half_width_m: f64,
    max_gap_s: f64,
    cfg: &TrafficConfig,
) -> Result<(UsageGrid, ShardStats), AnnotateError> {
    if !(cfg.cell_size_m > 0.0 && cfg.cell_size_m.is_finite()) {
        return Err(AnnotateError::invalid(
            "annotate config",
            format!(
                "field traffic.cell_size_m: expected a positive size in metres, found {}",
                cfg.cell_size_m
            ),
        ));
    }
    let width_m = rec.calibration.robot_base_width_m;
    if !(width_m > 0.0 && width_m.is_finite()) {
        return Err(AnnotateError::invalid(
            rec.path(layout::CALIBRATION),
            format!(
                "field robot_base_width_m: expected a positive width in metres, found {width_m}"
            ),
        ));
    }
    let mut grid = UsageGrid::new(cfg.cell_size_m);
    grid.members.push(AreaMember {
        recording: rec.root.clone(),
        tracklets: tracklets.len(),
    });
    let mut stats = ShardStats {
        ego_poses: ego.len(),
        ..ShardStats::default()
    };
    grid.add_track(Agent::Ego, width_m / 2.0, ego);
    for tr in tracklets {
        let (agent, half_width) = match tr.class {
            MotClass::Pedestrian => (Agent::Pedestrian, pedestrian_half_width_m),
            MotClass::Car => (Agent::Vehicle, vehicle_half_width_m),
        };
        if agent == Agent::Vehicle {
            let span = |f: fn(&super::tracklets::TrackletPoint) -> f64| {
                let lo = tr.points.iter().map(f).fold(f64::INFINITY, f64::min);
                let hi = tr.points.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
                hi - lo
            };
            let travel = span(|p| p.x).hypot(span(|p| p.y));
            if !(travel >= cfg.min_vehicle_travel_m) {
                stats.parked_vehicle_tracks += 1;
                if cfg.parked_vehicles {
                    grid.add_parked(tr, half_width);
                }
                continue;
            }
            stats.vehicle_tracks += 1;
        } else {
            stats.pedestrian_tracks += 1;
        }
        // One track, one pass per cell: the pieces (split at gaps) share one footprint.
        let mut track = UsageGrid::new(cfg.cell_size_m);
        let mut piece: Vec<PathPose> = Vec::new();
        for p in tr.points.iter().map(Some).chain(std::iter::once(None)) {
            let gap = match (p, piece.last()) {
                (Some(p), Some(q)) => p.t - q.t > max_gap_s,
                (None, _) => true,
                _ => false,
            };
            if gap {
                track.add_track(agent, half_width, &piece);
                piece.clear();
            }
            if let Some(p) = p {
                piece.push(PathPose {
                    t: p.t,
                    x: p.x,
                    y: p.y,
                    yaw: p.yaw,
                });
            }
        }
        for ((x, y), u) in track.iter() {
            let mut once = *u;
            once.ego = once.ego.min(1);
            once.pedestrian = once.pedestrian.min(1);
            once.vehicle = once.vehicle.min(1);
            grid.add_cell(x, y, once);
        }
    }
    stats.cells = grid.len();
    Ok((grid, stats))
}

/// Merges the shards of every run of an area; errors name the recording whose shard is
/// empty, or whose usage extent lies farther than `max_gap_m` from every other one's
/// (recordings of different areas).
pub fn merge_area(
    shards: &[(&Path, &UsageGrid)],
    cell_size_m: f64,
    max_gap_m: f64,
) -> Result<UsageGrid, AnnotateError> {
    let mut area = UsageGrid::new(cell_size_m);
    if let Some((rec, _)) = shards.iter().find(|(_, s)| s.is_empty()) {
        return Err(AnnotateError::invalid(
            rec,
            "--rule area: the recording has no usage (no ego path, no tracklets)",
        ));
    }
    for (i, (rec, shard)) in shards.iter().enumerate() {
        if shards.len() > 1 {
            let others = shards
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .any(|(_, (_, o))| o.near(shard, max_gap_m / 2.0));
            if !others {
                return Err(AnnotateError::invalid(
                    rec,
                    format!(
                        "--rule area: its paths pass nowhere within {max_gap_m} m of those of {} (traffic.max_area_gap_m) — recordings of different areas (world frames) cannot share a traffic map; annotate them separately",
                        shards
                            .iter()
                            .enumerate()
                            .filter(|(j, _)| *j != i)
                            .map(|(_, (p, _))| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        area.merge(shard)?;
    }
    if area.is_empty() {
        return Err(AnnotateError::invalid(
            "annotate",
            "--rule area: the usage grid is empty",
        ));
    }
    Ok(area)
}

/// The source bits the area rule labels each cell with: [`CellUsage::flags`] at the
/// thresholds, then crossings grown ([`TrafficConfig::crossing_grow_m`]).
#[derive(Clone, Debug, Default)]
pub struct Evidence {
    cell_size_m: f64,
    bits: HashMap<(i32, i32), u8>,
    /// Vehicle-only cells made Crossing by the growth.
    pub grown_cells: usize,
    /// Walker-only cells made Crossing by the carriageway cue.
    pub road_level_cells: usize,
    /// Cells without evidence made Road, and Crossing, by the carriageway region cue.
    pub road_region_cells: usize,
    pub crossing_region_cells: usize,
}

impl Evidence {
    /// The evidence of `grid`; `ego_only` counts the robot's passes alone (the `ego`
    /// variant), which leaves nothing to grow.
    ///
    /// With `ground` (the LiDAR ground map) and [`TrafficConfig::road_level_m`] > 0, the
    /// carriageway cue runs too: a walker-only cell whose ground lies less than
    /// `road_level_m` above the median ground of the driven cells within
    /// [`TrafficConfig::road_level_radius_m`] is on the carriageway, below the curb — a
    /// walker there crosses the road: Crossing (its vehicle bit is set).
    ///
    /// With `ground` and [`TrafficConfig::road_region_m`] > 0, the carriageway region cue
    /// runs last ([`carriageway_regions`]): the footprints cover a 2 m strip of each lane,
    /// the curbs bound the whole carriageway, so ground without evidence that the driven
    /// cells reach without climbing a curb is Road (Crossing near crossing evidence).
    pub fn new(
        grid: &UsageGrid,
        cfg: &TrafficConfig,
        ego_only: bool,
        ground: Option<&GroundMap>,
    ) -> Evidence {
        let mut bits: HashMap<(i32, i32), u8> = grid
            .iter()
            .map(|(k, u)| {
                let u = if ego_only {
                    CellUsage {
                        pedestrian: 0,
                        vehicle: 0,
                        parked: 0,
                        ..*u
                    }
                } else {
                    *u
                };
                (k, u.flags(cfg))
            })
            .filter(|(_, f)| *f != 0)
            .collect();
        let both = |f: u8| f & WALK != 0 && f & DRIVE != 0;
        let mut seeds: Vec<(i32, i32)> = bits
            .iter()
            .filter(|(_, &f)| both(f))
            .map(|(&k, _)| k)
            .collect();
        seeds.sort_unstable();
        let k = (cfg.crossing_grow_m.max(0.0) / grid.cell_size_m)
            .floor()
            .min(1000.0) as i32;
        let mut grown = 0;
        for (x, y) in seeds {
            for dy in -k..=k {
                for dx in -k..=k {
                    if dx * dx + dy * dy > k * k {
                        continue;
                    }
                    let key = (x.saturating_add(dx), y.saturating_add(dy));
                    if let Some(f) = bits.get_mut(&key) {
                        if *f & DRIVE != 0 && *f & WALK == 0 {
                            *f |= SourceFlags::PEDESTRIAN.0;
                            grown += 1;
                        }
                    }
                }
            }
        }
        // Both ground cues read the driven-only cells' heights; the first turns walker-only
        // cells into crossings only, so the driven-only set is the same for the second.
        let ground = ground.filter(|_| !ego_only);
        let driven = ground
            .filter(|_| cfg.road_level_m > 0.0 || cfg.road_region_m > 0.0)
            .map(|g| DrivenHeights::new(&bits, g, grid.cell_size_m, cfg.road_level_radius_m));
        let road_level_cells = match (ground, &driven) {
            (Some(g), Some(d)) if cfg.road_level_m > 0.0 => {
                road_level_crossings(&mut bits, g, d, grid.cell_size_m, cfg)
            }
            _ => 0,
        };
        let (road_region_cells, crossing_region_cells) = match (ground, &driven) {
            (Some(g), Some(d)) if cfg.road_region_m > 0.0 => {
                carriageway_regions(&mut bits, g, d, grid.cell_size_m, cfg)
            }
            _ => (0, 0),
        };
        Evidence {
            cell_size_m: grid.cell_size_m,
            bits,
            grown_cells: grown,
            road_level_cells,
            road_region_cells,
            crossing_region_cells,
        }
    }

    /// One pixel per cell over `grid`'s extent (so it lies over `usage.png`), north up, in
    /// the colour of the class the cell labels after every cue; no evidence black.
    pub fn image(&self, grid: &UsageGrid) -> image::RgbImage {
        class_image(grid.extent(), self.bits.iter().map(|(&k, &f)| (k, f)))
    }

    /// The bits of the cell holding world point `(x, y)` (0: no evidence).
    pub fn at(&self, x: f64, y: f64) -> u8 {
        let c = |v: f64| {
            let k = (v / self.cell_size_m).floor();
            (k.is_finite() && k.abs() < f64::from(i32::MAX)).then_some(k as i32)
        };
        match (c(x), c(y)) {
            (Some(cx), Some(cy)) => self.bits.get(&(cx, cy)).copied().unwrap_or(0),
            _ => 0,
        }
    }
}

const WALK: u8 = SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0;
const DRIVE: u8 = SourceFlags::VEHICLE.0;

/// World centre of usage cell `(x, y)`.
fn cell_centre((x, y): (i32, i32), cell_size_m: f64) -> (f64, f64) {
    (
        (f64::from(x) + 0.5) * cell_size_m,
        (f64::from(y) + 0.5) * cell_size_m,
    )
}

/// Tile -> (x, y, ground z) of its driven-only cells.
type Tiles = HashMap<(i64, i64), Vec<(f64, f64, f64)>>;

/// The LiDAR ground heights of the driven-only cells, binned into square tiles, so the
/// road level around a point is a median over a few tiles.
struct DrivenHeights {
    tile_m: f64,
    tiles: Tiles,
}

impl DrivenHeights {
    fn new(
        bits: &HashMap<(i32, i32), u8>,
        ground: &GroundMap,
        cell_size_m: f64,
        tile_m: f64,
    ) -> DrivenHeights {
        let mut d = DrivenHeights {
            tile_m: tile_m.max(cell_size_m),
            tiles: HashMap::new(),
        };
        for (&k, &f) in bits {
            if f & DRIVE != 0 && f & WALK == 0 {
                let (x, y) = cell_centre(k, cell_size_m);
                if let Some(z) = ground.height_at(x, y) {
                    d.tiles.entry(d.tile(x, y)).or_default().push((x, y, z));
                }
            }
        }
        d
    }

    fn tile(&self, x: f64, y: f64) -> (i64, i64) {
        (
            (x / self.tile_m).floor() as i64,
            (y / self.tile_m).floor() as i64,
        )
    }

    /// Heights of the driven cells in the 3 × 3 tiles around `(x, y)` that `keep` accepts.
    fn around(&self, x: f64, y: f64, keep: impl Fn(f64, f64) -> bool) -> Vec<f64> {
        let (tx, ty) = self.tile(x, y);
        let mut near = Vec::new();
        for dy in -1..=1 {
            for dx in -1..=1 {
                if let Some(v) = self.tiles.get(&(tx + dx, ty + dy)) {
                    near.extend(v.iter().filter(|p| keep(p.0, p.1)).map(|p| p.2));
                }
            }
        }
        near
    }

    /// The `q`-quantile (0 = lowest, 0.5 = median) of `heights` when there are at least
    /// `min` of them.
    fn quantile(mut heights: Vec<f64>, q: f64, min: usize) -> Option<f64> {
        if heights.len() < min.max(1) {
            return None;
        }
        heights.sort_by(f64::total_cmp);
        let k = ((heights.len() as f64 * q.clamp(0.0, 1.0)) as usize).min(heights.len() - 1);
        Some(heights[k])
    }
}

/// The carriageway cue of [`Evidence::new`]; returns the cells it made Crossing.
fn road_level_crossings(
    bits: &mut HashMap<(i32, i32), u8>,
    ground: &GroundMap,
    driven: &DrivenHeights,
    cell_size_m: f64,
    cfg: &TrafficConfig,
) -> usize {
    let mut walkers: Vec<(i32, i32)> = bits
        .iter()
        .filter(|(_, &f)| f & WALK != 0 && f & DRIVE == 0)
        .map(|(&k, _)| k)
        .collect();
    walkers.sort_unstable();
    let r2 = cfg.road_level_radius_m * cfg.road_level_radius_m;
    let mut made = 0;
    for k in walkers {
        let (x, y) = cell_centre(k, cell_size_m);
        let Some(z) = ground.height_at(x, y) else {
            continue;
        };
        let near = driven.around(x, y, |vx, vy| (vx - x).powi(2) + (vy - y).powi(2) <= r2);
        let Some(road) = DrivenHeights::quantile(near, 0.5, cfg.road_level_min_cells) else {
            continue;
        };
        if z - road < cfg.road_level_m {
            if let Some(f) = bits.get_mut(&k) {
                *f |= DRIVE;
                made += 1;
            }
        }
    }
    made
}

/// The carriageway region cue of [`Evidence::new`]; returns the usage cells it made Road
/// and Crossing.
///
/// It works on the cells of the LiDAR ground map, observed ones only (interpolation would
/// smooth a curb into a ramp):
/// 1. *Seeds*: cells holding a driven usage cell whose ground lies at road level —
///    less than [`TrafficConfig::road_level_m`] above the lower quartile of the driven
///    cells in the tiles around it (the road is the lowest surface there, and a quartile
///    holds while up to three quarters of them are not road) — so a vehicle footprint that
///    spills over the curb seeds nothing.
/// 2. *Spread*: breadth first to 4-neighbours whose height differs by at most
///    [`TrafficConfig::curb_step_m`], up to [`TrafficConfig::road_region_m`] from the
///    nearest seed. Distances of a breadth-first search do not depend on the seeds' order.
/// 3. *Curb edge*: a reached cell next to (8-neighbourhood) one higher by more than a curb
///    step straddles the curb and is dropped.
/// 4. Usage cells without evidence whose centres lie in what remains become Road, or
///    Crossing within [`TrafficConfig::crossing_region_m`] of a cell of crossing evidence
///    (walked and driven): a crossing band spans the carriageway.
fn carriageway_regions(
    bits: &mut HashMap<(i32, i32), u8>,
    ground: &GroundMap,
    driven: &DrivenHeights,
    cell_size_m: f64,
    cfg: &TrafficConfig,
) -> (usize, usize) {
    let (w, h, g) = (ground.width, ground.height, ground.cell_size);
    if w == 0 || h == 0 || !(g > 0.0) || ground.heights.len() != w * h {
        return (0, 0);
    }
    let height = |i: usize| {
        ground
            .heights
            .get(i)
            .copied()
            .filter(|z| z.is_finite() && ground.counts.get(i).is_some_and(|&c| c > 0))
    };
    let index = |x: f64, y: f64| ground.cell_of(x, y).map(|(c, r)| r * w + c);
    // 1. Seeds at road level, and the cells near crossing evidence.
    let mut level: HashMap<(i64, i64), Option<f64>> = HashMap::new();
    let mut dist = vec![u32::MAX; w * h];
    let mut queue = VecDeque::new();
    let mut near_crossing = vec![false; w * h];
    let mut crossing_seed = vec![false; w * h];
    let grow = (cfg.crossing_region_m.max(0.0) / g).floor().min(1000.0) as i64;
    let mut keys: Vec<((i32, i32), u8)> = bits.iter().map(|(&k, &f)| (k, f)).collect();
    keys.sort_unstable();
    for (k, f) in keys {
        if f & DRIVE == 0 {
            continue;
        }
        let (x, y) = cell_centre(k, cell_size_m);
        let Some(i) = index(x, y) else {
            continue;
        };
        if f & WALK != 0 {
            crossing_seed[i] = true;
            let (c, r) = ((i % w) as i64, (i / w) as i64);
            for dr in -grow..=grow {
                for dc in -grow..=grow {
                    let (nc, nr) = (c + dc, r + dr);
                    if dc * dc + dr * dr <= grow * grow
                        && nc >= 0
                        && nr >= 0
                        && nc < w as i64
                        && nr < h as i64
                    {
                        near_crossing[nr as usize * w + nc as usize] = true;
                    }
                }
            }
        }
        let Some(z) = height(i) else {
            continue;
        };
        let road = *level.entry(driven.tile(x, y)).or_insert_with(|| {
            DrivenHeights::quantile(
                driven.around(x, y, |_, _| true),
                0.25,
                cfg.road_level_min_cells,
            )
        });
        if dist[i] != 0 && road.is_some_and(|road| z - road < cfg.road_level_m) {
            dist[i] = 0;
            queue.push_back(i);
        }
    }
    // 2. Spread without climbing a curb.
    let limit = (cfg.road_region_m / g).floor().min(f64::from(u32::MAX - 1)) as u32;
    while let Some(i) = queue.pop_front() {
        let (d, Some(z)) = (dist[i], height(i)) else {
            continue;
        };
        if d >= limit {
            continue;
        }
        for n in grid_neighbours(i, (w, h), &SIDES) {
            if dist[n] == u32::MAX && height(n).is_some_and(|zn| (zn - z).abs() <= cfg.curb_step_m)
            {
                dist[n] = d + 1;
                queue.push_back(n);
            }
        }
    }
    // 3. Drop the curb edge.
    let region: Vec<bool> = (0..w * h)
        .map(|i| {
            height(i).filter(|_| dist[i] != u32::MAX).is_some_and(|z| {
                !grid_neighbours(i, (w, h), &AROUND)
                    .any(|n| height(n).is_some_and(|zn| zn - z > cfg.curb_step_m))
            })
        })
        .collect();
    // 4. Crossing bands across the carriageway, then the usage cells without evidence.
    if cfg.crossing_span_m > 0.0 {
        span_crossings(&crossing_seed, &region, (w, h), g, cfg, &mut near_crossing);
    }
    let (mut road, mut crossing) = (0, 0);
    let first = |v: f64| ((v - g / 2.0) / cell_size_m - 0.5).ceil();
    for i in (0..w * h).filter(|&i| region[i]) {
        let (cx, cy) = ground.cell_centre(i % w, i / w);
        let (x0, y0, x1, y1) = (first(cx), first(cy), first(cx + g), first(cy + g));
        if ![x0, y0, x1, y1]
            .iter()
            .all(|v| v.abs() < f64::from(i32::MAX / 2))
        {
            continue;
        }
        let flag = if near_crossing[i] {
            DRIVE | SourceFlags::PEDESTRIAN.0
        } else {
            DRIVE
        };
        for uy in y0 as i32..y1 as i32 {
            for ux in x0 as i32..x1 as i32 {
                if let Entry::Vacant(e) = bits.entry((ux, uy)) {
                    e.insert(flag);
                    if near_crossing[i] {
                        crossing += 1;
                    } else {
                        road += 1;
                    }
                }
            }
        }
    }
    (road, crossing)
}

/// The 4- and the 8-neighbourhood of a grid cell, as (column, row) steps.
const SIDES: [(i64, i64); 4] = [(0, -1), (-1, 0), (1, 0), (0, 1)];
const AROUND: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// The indices of the neighbours (`steps`) of cell `i` inside a row-major `w × h` grid.
fn grid_neighbours(
    i: usize,
    (w, h): (usize, usize),
    steps: &[(i64, i64)],
) -> impl Iterator<Item = usize> + '_ {
    let (c, r) = ((i % w.max(1)) as i64, (i / w.max(1)) as i64);
    steps.iter().filter_map(move |&(dc, dr)| {
        let (nc, nr) = (c + dc, r + dr);
        (nc >= 0 && nr >= 0 && nc < w as i64 && nr < h as i64)
            .then_some(nr as usize * w + nc as usize)
    })
}

/// Extends each line of crossing evidence along itself across the carriageway (step 4 of
/// [`carriageway_regions`]): a walker tracked over part of a crossing leaves a strip that
/// covers part of the band, and the band runs from curb to curb.
///
/// The seed cells (ground cells of crossing evidence) form 8-connected components; one
/// whose cells spread like a line (principal axes' variance ratio ≥ 9, length ≥ 2 m) is
/// marked, `crossing_band_m` to each side of its axis, from end to end and then outward
/// past each end until the region stops (the curb) or `crossing_span_m` is reached.
fn span_crossings(
    seed: &[bool],
    region: &[bool],
    (w, h): (usize, usize),
    g: f64,
    cfg: &TrafficConfig,
    near: &mut [bool],
) {
    let mut seen = vec![false; w * h];
    let half = cfg.crossing_band_m.max(0.0) / g;
    let reach = cfg.crossing_span_m / g;
    let cell = |x: f64, y: f64| {
        let (c, r) = (x.round(), y.round());
        (c >= 0.0 && r >= 0.0 && c < w as f64 && r < h as f64)
            .then_some(r as usize * w + c as usize)
    };
    for start in 0..w * h {
        if !seed[start] || seen[start] {
            continue;
        }
        // The component, breadth first.
        let mut cells = vec![start];
        seen[start] = true;
        let mut k = 0;
        while let Some(&i) = cells.get(k) {
            k += 1;
            for n in grid_neighbours(i, (w, h), &AROUND) {
                if seed[n] && !seen[n] {
                    seen[n] = true;
                    cells.push(n);
                }
            }
        }
        // Its principal axis.
        let n = cells.len() as f64;
        let pts = || cells.iter().map(|&i| ((i % w) as f64, (i / w) as f64));
        let (mx, my) = pts().fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let (sxx, sxy, syy) = pts().fold((0.0, 0.0, 0.0), |a, (x, y)| {
            let (dx, dy) = (x - mx, y - my);
            (a.0 + dx * dx / n, a.1 + dx * dy / n, a.2 + dy * dy / n)
        });
        let mean = (sxx + syy) / 2.0;
        let root = (((sxx - syy) / 2.0).powi(2) + sxy * sxy).sqrt();
        let (major, minor) = (mean + root, (mean - root).max(1e-9));
        let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let (ux, uy) = (theta.cos(), theta.sin());
        let along = |(x, y): (f64, f64)| (x - mx) * ux + (y - my) * uy;
        let t0 = pts().map(along).fold(f64::INFINITY, f64::min);
        let t1 = pts().map(along).fold(f64::NEG_INFINITY, f64::max);
        if major < 9.0 * minor || (t1 - t0) * g < 2.0 {
            continue;
        }
        // March each offset line: end to end, then outward while in the region.
        let at = |t: f64, o: f64| cell(mx + t * ux - o * uy, my + t * uy + o * ux);
        let steps = (2.0 * half).ceil() as i64;
        for s in -steps..=steps {
            let o = s as f64 * 0.5;
            if o.abs() > half {
                continue;
            }
            let mut t = t0;
            while t <= t1 {
                if let Some(i) = at(t, o).filter(|&i| region[i]) {
                    near[i] = true;
                }
                t += 0.5;
            }
            for (from, dir) in [(t0, -1.0), (t1, 1.0)] {
                let mut d = 0.5;
                while d <= reach {
                    match at(from + dir * d, o).filter(|&i| region[i]) {
                        Some(i) => near[i] = true,
                        None => break,
                    }
                    d += 0.5;
                }
            }
        }
    }
}

/// Per-frame lookup of the area rule (module doc, step 3).
pub struct AreaLabeller {
    rays: PixelRays,
    observe: ObserveConfig,
}

/// One frame's area-rule footprint flags.
pub struct AreaFlags {
    pub flags: Vec<u8>,
    /// Ground pixels hidden by a nearer LiDAR surface.
    pub occluded: u64,
    /// Ground pixels whose cell has no evidence.
    pub no_evidence: u64,
}

impl AreaLabeller {
    pub fn new(rec: &Recording, cfg: &TrafficConfig) -> AreaLabeller {
        AreaLabeller {
            rays: PixelRays::new(&rec.calibration.camera),
            observe: ObserveConfig {
                max_range_m: cfg.max_range_m,
                ground_search_m: cfg.ground_search_m,
                ground_iterations: cfg.ground_iterations,
                ..ObserveConfig::default()
            },
        }
    }

    /// The walker / vehicle source bits of every ground pixel of a frame; `obstacle`
    /// pixels are skipped, `depth` (LiDAR optical depth, NaN = unknown) hides ground behind
    /// nearer surfaces by the footprint occlusion rule `(absolute_m, relative)` when
    /// `occlusion` is given.
    #[allow(clippy::too_many_arguments)]
    pub fn frame_flags(
        &self,
        evidence: &Evidence,
        ground: &GroundMap,
        world_from_camera: &Isometry3<f64>,
        z_below_camera: f64,
        obstacle: &[bool],
        depth: &[f32],
        occlusion: Option<(f32, f32)>,
    ) -> AreaFlags {
        let n = self.rays.width * self.rays.height;
        let mut out = AreaFlags {
            flags: vec![0u8; n],
            occluded: 0,
            no_evidence: 0,
        };
        let origin = world_from_camera.translation.vector;
        let rotation = world_from_camera.rotation;
        let axis = rotation * Vector3::z();
        for (i, (ray, f)) in self.rays.rays().iter().zip(&mut out.flags).enumerate() {
            if obstacle.get(i).copied().unwrap_or(false) {
                continue;
            }
            let dir = rotation * ray;
            let Some((x, y, z)) = ground_hit(&origin, &dir, z_below_camera, ground, &self.observe)
            else {
                continue;
            };
            if let (Some((abs, rel)), Some(&d)) = (occlusion, depth.get(i)) {
                let hit_depth = (Vector3::new(x, y, z) - origin).dot(&axis) as f32;
                if d.is_finite() && hit_depth > d * (1.0 + rel) + abs {
                    out.occluded += 1;
                    continue;
                }
            }
            let bits = evidence.at(x, y);
            if bits == 0 {
                out.no_evidence += 1;
            }
            *f = bits;
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    fn straight(x0: f64, y0: f64, x1: f64, y1: f64, t0: f64) -> Vec<PathPose> {
        let yaw = (y1 - y0).atan2(x1 - x0);
        (0..=20)
            .map(|k| {
                let s = k as f64 / 20.0;
                PathPose {
                    t: t0 + s * 10.0,
                    x: x0 + s * (x1 - x0),
                    y: y0 + s * (y1 - y0),
                    yaw,
                }
            })
            .collect()
    }

    /// A small deterministic generator (xorshift), so the test needs no crate.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn f(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * (self.next() % 1_000_000) as f64 / 1_000_000.0
        }
    }

    fn shards(n: usize) -> Vec<UsageGrid> {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        (0..n)
            .map(|k| {
                let mut g = UsageGrid::new(0.2);
                for j in 0..6 {
                    let agent = [Agent::Ego, Agent::Pedestrian, Agent::Vehicle][j % 3];
                    let hw = [0.3, 0.25, 1.0][j % 3];
                    let (x0, y0) = (rng.f(-20.0, 20.0), rng.f(-20.0, 20.0));
                    let (x1, y1) = (rng.f(-20.0, 20.0), rng.f(-20.0, 20.0));
                    g.add_track(
                        agent,
                        hw,
                        &straight(x0, y0, x1, y1, rng.f(0.0, 100.0) + k as f64),
                    );
                }
                g
            })
            .collect()
    }

    #[test]
    fn shards_merge_to_the_same_bytes_in_any_order() {
        let shards = shards(7);
        let mut reference = UsageGrid::new(0.2);
        for s in &shards {
            reference.merge(s).unwrap();
        }
        let bytes = reference.to_text();
        assert!(reference.len() > 1000);
        let mut rng = Rng(12345);
        for _ in 0..20 {
            // A random order, and a random tree of partial merges (machines, then racks).
            let mut order: Vec<usize> = (0..shards.len()).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, (rng.next() % (i as u64 + 1)) as usize);
            }
            let mut partial: Vec<UsageGrid> = order.iter().map(|&i| shards[i].clone()).collect();
            while partial.len() > 1 {
                let i = (rng.next() % partial.len() as u64) as usize;
                let a = partial.swap_remove(i);
                let j = (rng.next() % partial.len() as u64) as usize;
                partial[j].merge(&a).unwrap();
            }
            assert_eq!(partial[0].to_text(), bytes);
        }
        // The text form round-trips.
        let back = UsageGrid::parse(Path::new("usage.txt"), &bytes).unwrap();
        assert_eq!(back, reference);
        // Different cell sizes do not merge.
        assert!(reference.merge(&UsageGrid::new(0.5)).is_err());
    }

    #[test]
    fn a_track_counts_once_per_cell_and_footprints_have_their_width() {
        let mut g = UsageGrid::new(0.2);
        // Forth and back along the same line: still one pass.
        let mut there_and_back = straight(0.0, 0.0, 10.0, 0.0, 0.0);
        there_and_back.extend(
            straight(10.0, 0.0, 0.0, 0.0, 10.0)
                .into_iter()
                .map(|mut p| {
                    p.yaw = 0.0;
                    p
                }),
        );
        g.add_track(Agent::Vehicle, 1.0, &there_and_back);
        assert!(g.iter().all(|(_, u)| u.vehicle == 1 && u.walkers() == 0));
        // 2 m wide: cells whose centres lie in |y| < 1 → 10 rows (y = -5..=4).
        let rows: BTreeSet<i32> = g.iter().map(|((_, y), _)| y).collect();
        assert_eq!(rows, (-5..=4).collect());
        let u = g.get(25, 0).unwrap();
        assert!(u.first_s < 10.0 && u.last_s > 10.0, "{u:?}");

        // A walker across it: both where they meet.
        g.add_track(Agent::Pedestrian, 0.25, &straight(5.0, -5.0, 5.0, 5.0, 0.0));
        let cfg = TrafficConfig::default();
        let s = g.summary(&cfg);
        assert!(
            s.both_cells > 0 && s.walker_cells > 0 && s.vehicle_cells > 0,
            "{s:?}"
        );
        let both = g.at(5.05, 0.05).unwrap();
        assert_eq!(
            both.flags(&cfg),
            SourceFlags::PEDESTRIAN.0 | SourceFlags::VEHICLE.0
        );
        // Thresholds: two vehicle passes required → the cell is walker-only.
        let strict = TrafficConfig {
            min_vehicle_passes: 2,
            ..cfg
        };
        assert_eq!(both.flags(&strict), SourceFlags::PEDESTRIAN.0);
    }

    #[test]
    fn parked_vehicles_mark_their_footprint_road_when_the_cue_is_on() {
        use super::super::tracklets::TrackletPoint;
        // A car standing at (3, 4) for 30 frames, its position jittering by 10 cm.
        let points = (0..30)
            .map(|k| TrackletPoint {
                frame: k + 1,
                t: f64::from(k) * 0.2,
                x: 3.0 + 0.1 * (f64::from(k) * 1.3).sin(),
                y: 4.0 + 0.1 * (f64::from(k) * 0.7).cos(),
                z: 0.0,
                yaw: 0.0,
                depth_m: 8.0,
                lidar_points: 40,
            })
            .collect();
        let car = Tracklet3d {
            id: 7,
            class: MotClass::Car,
            points,
        };
        let mut g = UsageGrid::new(0.2);
        g.add_parked(&car, 1.0);
        let cells = g.len();
        // A disc of radius 1 m: about π m² of 0.04 m² cells, each counted once.
        assert!((70..=90).contains(&cells), "{cells} cells");
        let centre = g.at(3.05, 4.05).expect("the centre is covered");
        assert_eq!((centre.parked, centre.vehicle, centre.first_s), (1, 0, 0.0));
        assert!(g.at(4.3, 4.05).is_none() && g.at(3.05, 5.3).is_none());
        let on = TrafficConfig {
            parked_vehicles: true,
            ..TrafficConfig::default()
        };
        assert_eq!(centre.flags(&on), SourceFlags::VEHICLE.0);
        assert_eq!(centre.flags(&TrafficConfig::default()), 0, "the cue is off");
        // The parked column round-trips through the text form.
        let again = UsageGrid::parse(Path::new("usage.txt"), &g.to_text()).expect("parses");
        assert_eq!(again, g);
    }

    #[test]
    fn areas_without_overlap_or_usage_are_refused_by_name() {
        let mut a = UsageGrid::new(0.2);
        a.add_track(Agent::Ego, 0.3, &straight(0.0, 0.0, 10.0, 0.0, 0.0));
        let mut b = UsageGrid::new(0.2);
        b.add_track(Agent::Ego, 0.3, &straight(5.0, -3.0, 5.0, 3.0, 0.0));
        let mut far = UsageGrid::new(0.2);
        far.add_track(Agent::Ego, 0.3, &straight(500.0, 0.0, 510.0, 0.0, 0.0));
        let (pa, pb, pf) = (Path::new("runA"), Path::new("runB"), Path::new("runFar"));
        assert!(merge_area(&[(pa, &a), (pb, &b)], 0.2, 100.0).is_ok());
        let err = merge_area(&[(pa, &a), (pf, &far), (pb, &b)], 0.2, 100.0)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.starts_with("runFar:") && err.contains("different areas"),
            "{err}"
        );
        let empty = UsageGrid::new(0.2);
        let err = merge_area(&[(pa, &a), (pb, &empty)], 0.2, 100.0)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.starts_with("runB:") && err.contains("no usage"),
            "{err}"
        );
    }

    /// LiDAR ground of 80 m × 40 m around the origin: a road along x (|y| < 4 m, ground 0)
    /// between sidewalks 0.15 m higher.
    fn road_between_sidewalks() -> GroundMap {
        let (w, h) = (200, 100);
        let mut ground = GroundMap {
            origin_x: -40.0,
            origin_y: -20.0,
            cell_size: 0.4,
            width: w,
            height: h,
            heights: vec![0.0; w * h],
            counts: vec![1; w * h],
        };
        for row in 0..h {
            for col in 0..w {
                let (_, y) = ground.cell_centre(col, row);
                if y.abs() > 4.0 {
                    ground.heights[row * w + col] = 0.15;
                }
            }
        }
        ground
    }

    #[test]
    fn carriageway_regions_fill_the_road_up_to_the_curb() {
        let cfg = TrafficConfig::default();
        let mut g = UsageGrid::new(0.2);
        for lane in [-2.0, 2.0] {
            g.add_track(Agent::Vehicle, 1.0, &straight(-20.0, lane, 20.0, lane, 0.0));
        }
        // A car tracked on the sidewalk (a tracking error), the robot crossing at x = 0 and
        // a pedestrian tracked over the middle 3 m of a crossing at x = -5.
        g.add_track(Agent::Vehicle, 1.0, &straight(-20.0, 5.5, -12.0, 5.5, 0.0));
        g.add_track(Agent::Ego, 0.3, &straight(0.0, -6.0, 0.0, 6.0, 0.0));
        g.add_track(
            Agent::Pedestrian,
            0.25,
            &straight(-5.0, -1.5, -5.0, 1.5, 0.0),
        );
        let ground = road_between_sidewalks();
        let class = |e: &Evidence, x: f64, y: f64| {
            SurfaceClass::from_train_id(trackletmapper_core::footprint::resolve_train_id(
                e.at(x, y),
            ))
        };
        let off = Evidence::new(
            &g,
            &TrafficConfig {
                road_region_m: 0.0,
                ..cfg.clone()
            },
            false,
            Some(&ground),
        );
        assert_eq!((off.road_region_cells, off.crossing_region_cells), (0, 0));
        assert_eq!(off.at(10.05, 0.05), 0, "between the lanes: no footprint");
        let e = Evidence::new(&g, &cfg, false, Some(&ground));
        assert!(e.road_region_cells > 0 && e.crossing_region_cells > 0);
        // Between the lanes and out to the curb: Road; next to the crossing: Crossing.
        for y in [0.05, 3.3, -3.3] {
            assert_eq!(class(&e, 10.05, y), Some(SurfaceClass::Road), "y = {y}");
        }
        assert_eq!(class(&e, 0.9, 0.05), Some(SurfaceClass::Crossing));
        // The pedestrian's strip spans the carriageway, curb to curb, half a crossing to
        // each side; without the span only its surroundings are Crossing (the growth into
        // driven cells off, so only the span can reach the curb).
        let no_grow = TrafficConfig {
            crossing_grow_m: 0.0,
            ..cfg.clone()
        };
        let span = Evidence::new(&g, &no_grow, false, Some(&ground));
        for (x, y) in [(-5.05, 3.3), (-5.05, -3.3), (-4.05, 3.3), (-6.05, -3.3)] {
            assert_eq!(
                class(&span, x, y),
                Some(SurfaceClass::Crossing),
                "({x}, {y})"
            );
        }
        assert_eq!(class(&span, -8.05, 3.3), Some(SurfaceClass::Road));
        let no_span = Evidence::new(
            &g,
            &TrafficConfig {
                crossing_span_m: 0.0,
                ..no_grow
            },
            false,
            Some(&ground),
        );
        assert_eq!(class(&no_span, -5.05, 3.3), Some(SurfaceClass::Road));
        assert_eq!(class(&no_span, -5.05, 0.05), Some(SurfaceClass::Crossing));
        // Not the cells straddling the curb, not the sidewalk, not around the car tracked
        // on it, not farther than road_region_m from the traffic.
        for (x, y) in [(10.05, 3.85), (10.05, 4.5), (-16.05, 6.9), (-21.5, 5.5)] {
            assert_eq!(e.at(x, y), 0, "({x}, {y})");
        }
        assert_eq!(e.at(30.05, 0.05), 0);
        assert_eq!(class(&e, 23.05, 0.05), Some(SurfaceClass::Road));
        // Evidence wins: the robot's own cells and the footprints keep their classes.
        assert_eq!(class(&e, 10.05, 2.05), Some(SurfaceClass::Road));
        assert_eq!(off.at(0.05, 0.05), e.at(0.05, 0.05));
    }

    #[test]
    fn crossings_grow_into_driven_cells_and_walkers_below_the_curb_cross() {
        // A road along x (|y| < 4 m, ground 0), sidewalk above y = 4 m (ground 0.15 m).
        let cfg = TrafficConfig::default();
        let mut g = UsageGrid::new(0.2);
        for lane in [-2.0, 2.0] {
            g.add_track(Agent::Vehicle, 1.0, &straight(-20.0, lane, 20.0, lane, 0.0));
        }
        // The robot crosses the road at x = 0 and walks the sidewalk; a pedestrian crosses
        // at x = 10 where no vehicle footprint reaches (between the lanes).
        g.add_track(Agent::Ego, 0.3, &straight(0.0, -6.0, 0.0, 6.0, 0.0));
        g.add_track(Agent::Ego, 0.3, &straight(0.0, 6.0, 15.0, 6.0, 10.0));
        g.add_track(
            Agent::Pedestrian,
            0.25,
            &straight(10.0, -0.5, 10.0, 0.5, 0.0),
        );
        let ground = road_between_sidewalks();
        let crossing = |e: &Evidence, x: f64, y: f64| {
            trackletmapper_core::footprint::resolve_train_id(e.at(x, y))
                == SurfaceClass::Crossing.train_id()
        };
        let plain = Evidence::new(
            &g,
            &TrafficConfig {
                crossing_grow_m: 0.0,
                road_level_m: 0.0,
                ..cfg.clone()
            },
            false,
            Some(&ground),
        );
        assert!(crossing(&plain, 0.05, 2.05) && !crossing(&plain, 1.05, 2.05));
        assert!(!crossing(&plain, 10.05, 0.05));
        let e = Evidence::new(&g, &cfg, false, Some(&ground));
        assert!(e.grown_cells > 0 && e.road_level_cells > 0);
        // Grown 1.5 m along the lanes around the robot's crossing, not farther.
        assert!(crossing(&e, 1.05, 2.05) && !crossing(&e, 3.05, 2.05));
        // The pedestrian between the lanes walks at road level: Crossing; the robot on the
        // sidewalk stays Pedestrian.
        assert!(crossing(&e, 10.05, 0.05));
        assert_eq!(
            trackletmapper_core::footprint::resolve_train_id(e.at(8.05, 6.05)),
            SurfaceClass::Pedestrian.train_id()
        );
        // The ego variant counts the robot alone: Pedestrian everywhere it went.
        let ego = Evidence::new(&g, &cfg, true, Some(&ground));
        assert_eq!(
            trackletmapper_core::footprint::resolve_train_id(ego.at(0.05, 2.05)),
            SurfaceClass::Pedestrian.train_id()
        );
    }
}
