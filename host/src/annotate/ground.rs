//! # The LiDAR ground: one georeferenced height map per recording
//!
//! The obstacle rule (paper supplement C: "more than 0.20 m above the estimated ground")
//! and the mapping stage (back-projecting pixels onto the ground, mesh heights) both need
//! the ground height under any world `(x, y)`. One global plane cannot give it: a city's
//! ground has 12–15 cm curbs between road and sidewalk and slopes of a few per cent, so a
//! plane is off by a curb height on one side and drifts with distance. Instead, each scan
//! gives a **local height grid** that follows steps and slopes, and the grids of all scans
//! are fused into one map in the world frame.
//!
//! ## Per scan ([`scan_ground`])
//! 1. Points within [`GroundConfig::max_range_m`] of the sensor are binned into cells of
//!    the map's global lattice (cell `(i, j)` covers `x ∈ [i·s, (i+1)·s)`, same for `y`).
//! 2. Each cell's height is a **low quantile** ([`GroundConfig::low_quantile`], 0.2) of its
//!    **lowest layer** of points: those at most [`GroundConfig::ground_band_m`] (0.25 m)
//!    above the cell's second-lowest point. Not the minimum, which one noisy or multipath
//!    return would decide; not a quantile of all points, which a wall or a car side in the
//!    cell lifts far above its foot (a wall cell's points spread evenly from the foot to
//!    the top beam). Where a cell holds both ground and the foot of an object, the layer's
//!    low quantile is the ground.
//! 3. The ground region is **grown** from the robot's own cell at the base height of
//!    `world_from_base` (the robot stands on the ground) in order of path length
//!    (Dijkstra over 8-connected cells). A cell is ground when its height is within
//!    [`GroundConfig::max_step_m`] (0.20 m: a 15 cm curb passes, a car body at 0.95 m, a
//!    car roof or a wall does not) plus [`GroundConfig::max_slope`] (6 %) × distance of the
//!    ground cell it was reached from. Growth crosses cells without points for at most
//!    [`GroundConfig::max_gap_m`] — the LiDAR's blind circle (its lowest beam meets the
//!    ground ~3 m out) and shadows behind poles — keeping the last ground height as the
//!    reference. Structures are never crossed: a cell that fails the test stops growth.
//! 4. A **spike filter** drops ground cells more than [`GroundConfig::spike_tolerance_m`]
//!    from the median of the ground cells around them: the rim cells of a car (body from
//!    0.2 m) or a pedestrian's feet can pass the step test from the road beside them but
//!    stand out of their neighbourhood. The tolerance (0.15 m) is above a curb, so the
//!    corner of a sidewalk survives.
//!
//! ## Fusion and holes ([`GroundMap::estimate`])
//! Every scan's ground cells are observations `(cell, z, weight)`, weight = (points in
//! the cell, capped at 8) / (1 + (r / [`GroundConfig::weight_range_m`])²): near cells
//! have dense, precise returns and less pose-yaw lever. A cell's height is the **weighted
//! median** over all scans, so an agent that was briefly taken for ground by some scans is
//! outvoted by the scans that saw the road. Unknown cells are then filled by **bounded
//! interpolation**: linear along the row and the column between the nearest known cells
//! when both sides are known within [`GroundConfig::fill_max_gap_m`] (the space under a
//! parked car, behind a pole, between two rings of far returns); never extrapolated, so
//! building blocks and everything never seen stay unknown. The per-cell count records how
//! many scans saw the cell as ground (0 = filled by interpolation or unknown).
//!
//! The fusion is **streamed** ([`GroundFusion`]): batches of scans run in parallel (rayon)
//! and fold, in scan order, into a per-cell histogram of at most
//! [`HEIGHT_BINS_PER_CELL`] weighted heights in 1 mm steps (the precision `ground.png`
//! stores), so memory follows the area, not the run's length: an hour of passes over the
//! same streets costs no more than the first. With at most that many distinct heights a
//! cell's median is exact; above, bins merge where it moves the least weight, and the median
//! stays within 2 mm of the exact one (a test; on the default city's runs 0.01–0.05 % of the
//! label pixels change against an exact median, no precision or recall figure moves).
//!
//! ## File format (`ground.toml` + `ground.png` + `ground_count.png`)
//! Georeferenced like `gt/bev.toml`: `origin_x`/`origin_y` are the world coordinates of
//! the south-west corner, row 0 of the PNGs is the northern edge. Heights are a 16-bit
//! PNG: `z = z_offset_m + value · z_scale_m`, value 0 = unknown. The count image is 16-bit
//! (saturating). See `docs/fragments/ground.md`.
//!
//! Sensor-only: reads calibration, SLAM poses and LiDAR scans, never `gt/`.

// `!(a > b)` is written on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::path::Path;

use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::lidar::scan_in_world;
use super::AnnotateError;
use crate::recording::{raster_cell, raster_cell_centre, Recording};

/// File names inside the annotation directory.
pub const GROUND_TOML: &str = "ground.toml";
pub const GROUND_PNG: &str = "ground.png";
pub const GROUND_COUNT_PNG: &str = "ground_count.png";

/// Height quantisation of `ground.png` (1 mm) unless the height range needs a coarser one.
pub const DEFAULT_Z_SCALE_M: f64 = 0.001;

/// Parameters of the ground estimate; [`Default`] suits a 32-beam LiDAR ~1.8 m up on a
/// sidewalk robot in a city.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// Cell edge of the per-scan grids and the fused map (metres).
    pub cell_size_m: f64,
    /// Points farther than this (horizontally) from the sensor are not used: beyond ~35 m
    /// a 32-beam LiDAR has only a few rings and the pose-yaw lever grows.
    pub max_range_m: f64,
    /// Quantile of the lowest layer's `z` that stands for a cell's height (0 = minimum).
    pub low_quantile: f64,
    /// Thickness of a cell's lowest layer of points, above its second-lowest point.
    pub ground_band_m: f64,
    /// Largest height step between neighbouring ground cells (a curb, not a car body).
    pub max_step_m: f64,
    /// Additional height change allowed per metre between the cells compared (slopes).
    pub max_slope: f64,
    /// Longest run of cells without points that growth crosses (metres).
    pub max_gap_m: f64,
    /// Half-width (cells) of the spike filter's window.
    pub spike_radius_cells: usize,
    /// A ground cell further than this from its window's median is dropped (metres).
    pub spike_tolerance_m: f64,
    /// Range at which an observation's weight has halved (metres).
    pub weight_range_m: f64,
    /// Longest run of unknown cells bridged by interpolation in the fused map (metres).
    pub fill_max_gap_m: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            cell_size_m: 0.4,
            max_range_m: 35.0,
            low_quantile: 0.2,
            ground_band_m: 0.25,
            max_step_m: 0.2,
            max_slope: 0.06,
            max_gap_m: 4.0,
            spike_radius_cells: 2,
            spike_tolerance_m: 0.15,
            weight_range_m: 10.0,
            fill_max_gap_m: 5.0,
        }
    }
}

impl GroundConfig {
    fn check(&self, path: &Path) -> Result<(), AnnotateError> {
        let positive = [
            ("cell_size_m", self.cell_size_m),
            ("max_range_m", self.max_range_m),
            ("max_step_m", self.max_step_m),
            ("weight_range_m", self.weight_range_m),
            ("ground_band_m", self.ground_band_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(AnnotateError::invalid(
                    path,
                    format!("ground config {name}: expected a positive finite number, found {v}"),
                ));
            }
        }
        let non_negative = [
            ("max_slope", self.max_slope),
            ("max_gap_m", self.max_gap_m),
            ("spike_tolerance_m", self.spike_tolerance_m),
            ("fill_max_gap_m", self.fill_max_gap_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(AnnotateError::invalid(
                    path,
                    format!("ground config {name}: expected a finite number ≥ 0, found {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.low_quantile) {
            return Err(AnnotateError::invalid(
                path,
                format!(
                    "ground config low_quantile: expected a number in [0, 1], found {}",
                    self.low_quantile
                ),
            ));
        }
        if self.max_range_m / self.cell_size_m > 4096.0 {
            return Err(AnnotateError::invalid(
                path,
                "ground config: max_range_m / cell_size_m must be at most 4096",
            ));
        }
        Ok(())
    }
}

/// One scan's verdict on one cell of the global lattice: ground at height `z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundObservation {
    /// Global lattice index: the cell covers `x ∈ [ix·s, (ix+1)·s)`, `y ∈ [iy·s, (iy+1)·s)`.
    pub ix: i64,
    pub iy: i64,
    pub z: f64,
    pub weight: f64,
}

/// A Dijkstra queue entry of the region growing.
#[derive(Clone, Copy, Debug)]
struct Frontier {
    dist: f64,
    cell: usize,
    ref_z: f64,
    gap: f64,
}

impl PartialEq for Frontier {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Frontier {}
impl PartialOrd for Frontier {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Frontier {
    /// Reversed: `BinaryHeap` pops the smallest distance first (ties: lower cell index).
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .dist
            .total_cmp(&self.dist)
            .then_with(|| other.cell.cmp(&self.cell))
    }
}

/// Median of a non-empty slice (sorted in place); the lower median for even lengths.
fn median_in_place(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

/// The ground cells one scan sees (module doc, "Per scan"): `points_in_world` are the
/// scan's points, `sensor_xy` the LiDAR's position and `base_z` the height of the robot's
/// base (its wheels' contact) at the scan's time. The config must be valid.
pub fn scan_ground(
    points_in_world: &[Point3<f64>],
    sensor_xy: (f64, f64),
    base_z: f64,
    cfg: &GroundConfig,
) -> Vec<GroundObservation> {
    let s = cfg.cell_size_m;
    let half = (cfg.max_range_m / s).ceil() as i64;
    let side = (2 * half + 1) as usize;
    let ix0 = (sensor_xy.0 / s).floor() as i64 - half;
    let iy0 = (sensor_xy.1 / s).floor() as i64 - half;
    let r2 = cfg.max_range_m * cfg.max_range_m;

    // 1. Bin: (cell, z) pairs sorted by cell, then z.
    let mut binned: Vec<(u32, f64)> = points_in_world
        .iter()
        .filter_map(|p| {
            let (dx, dy) = (p.x - sensor_xy.0, p.y - sensor_xy.1);
            if !(dx * dx + dy * dy <= r2) || !p.z.is_finite() {
                return None;
            }
            let cx = (p.x / s).floor() as i64 - ix0;
            let cy = (p.y / s).floor() as i64 - iy0;
            (cx >= 0 && cy >= 0 && (cx as usize) < side && (cy as usize) < side)
                .then(|| ((cy as usize * side + cx as usize) as u32, p.z))
        })
        .collect();
    binned.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));

    // 2. Per-cell low quantile of the lowest layer, and its point count.
    let n_cells = side * side;
    let mut low = vec![f64::NAN; n_cells];
    let mut count = vec![0u32; n_cells];
    let mut start = 0;
    while start < binned.len() {
        let cell = binned[start].0;
        let end = start + binned[start..].partition_point(|b| b.0 == cell);
        let zs = &binned[start..end];
        // The second-lowest point (robust to one stray low return) opens the layer.
        let floor = zs[1.min(zs.len() - 1)].1;
        let m = zs.partition_point(|b| b.1 <= floor + cfg.ground_band_m);
        let k = (cfg.low_quantile * (m - 1) as f64).floor() as usize;
        low[cell as usize] = zs[k.min(m - 1)].1;
        count[cell as usize] = m as u32;
        start = end;
    }

    // 3. Region growing from the robot's cell.
    let mut ground = vec![f64::NAN; n_cells];
    let mut best_gap = vec![f64::INFINITY; n_cells];
    let mut heap = BinaryHeap::new();
    let seed = half as usize * side + half as usize;
    let accepts =
        |z: f64, ref_z: f64, dist: f64| (z - ref_z).abs() <= cfg.max_step_m + cfg.max_slope * dist;
    if count[seed] > 0 && accepts(low[seed], base_z, 0.0) {
        ground[seed] = low[seed];
        heap.push(Frontier {
            dist: 0.0,
            cell: seed,
            ref_z: low[seed],
            gap: 0.0,
        });
    } else {
        best_gap[seed] = 0.0;
        heap.push(Frontier {
            dist: 0.0,
            cell: seed,
            ref_z: base_z,
            gap: 0.0,
        });
    }
    const NEIGHBOURS: [(i64, i64); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];
    while let Some(f) = heap.pop() {
        let (cx, cy) = ((f.cell % side) as i64, (f.cell / side) as i64);
        for (dx, dy) in NEIGHBOURS {
            let (nx, ny) = (cx + dx, cy + dy);
            if nx < 0 || ny < 0 || nx >= side as i64 || ny >= side as i64 {
                continue;
            }
            let n = ny as usize * side + nx as usize;
            if ground[n].is_finite() {
                continue;
            }
            let step = if dx != 0 && dy != 0 {
                s * std::f64::consts::SQRT_2
            } else {
                s
            };
            if count[n] > 0 {
                if accepts(low[n], f.ref_z, f.gap + step) {
                    ground[n] = low[n];
                    heap.push(Frontier {
                        dist: f.dist + step,
                        cell: n,
                        ref_z: low[n],
                        gap: 0.0,
                    });
                }
            } else {
                let gap = f.gap + step;
                if gap <= cfg.max_gap_m && gap < best_gap[n] {
                    best_gap[n] = gap;
                    heap.push(Frontier {
                        dist: f.dist + step,
                        cell: n,
                        ref_z: f.ref_z,
                        gap,
                    });
                }
            }
        }
    }

    // 4. Spike filter and observations.
    let r = cfg.spike_radius_cells as i64;
    let mut window = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    let mut out = Vec::new();
    for cy in 0..side as i64 {
        for cx in 0..side as i64 {
            let c = cy as usize * side + cx as usize;
            let z = ground[c];
            if !z.is_finite() {
                continue;
            }
            if r > 0 {
                window.clear();
                for wy in (cy - r).max(0)..=(cy + r).min(side as i64 - 1) {
                    for wx in (cx - r).max(0)..=(cx + r).min(side as i64 - 1) {
                        let g = ground[wy as usize * side + wx as usize];
                        if g.is_finite() {
                            window.push(g);
                        }
                    }
                }
                if (z - median_in_place(&mut window)).abs() > cfg.spike_tolerance_m {
                    continue;
                }
            }
            let (ix, iy) = (ix0 + cx, iy0 + cy);
            let ddx = (ix as f64 + 0.5) * s - sensor_xy.0;
            let ddy = (iy as f64 + 0.5) * s - sensor_xy.1;
            let range2 = (ddx * ddx + ddy * ddy) / (cfg.weight_range_m * cfg.weight_range_m);
            out.push(GroundObservation {
                ix,
                iy,
                z,
                weight: f64::from(count[c].min(8)) / (1.0 + range2),
            });
        }
    }
    out
}

/// A ground height map in the world frame (module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct GroundMap {
    /// World x of the western (left) edge.
    pub origin_x: f64,
    /// World y of the southern (bottom) edge.
    pub origin_y: f64,
    pub cell_size: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major, row 0 = north; ground z in the world frame, NaN = unknown.
    pub heights: Vec<f64>,
    /// Scans that saw the cell as ground; 0 where filled by interpolation or unknown.
    pub counts: Vec<u32>,
}

/// Linear interpolation across runs of unknown cells (NaN) in one line of `heights`
/// (`start + k·stride`, `len` cells); writes `(value, span)` into `out` for each filled
/// cell, where `span` is the bridged distance in cells.
fn bracket_line(
    heights: &[f64],
    start: usize,
    len: usize,
    stride: usize,
    max_gap: usize,
    out: &mut [(f64, f64)],
) {
    let mut last: Option<(usize, f64)> = None;
    for k in 0..len {
        let i = start + k * stride;
        let v = heights[i];
        if !v.is_finite() {
            continue;
        }
        if let Some((j, a)) = last {
            let gap = k - j - 1;
            if gap > 0 && gap <= max_gap {
                let span = (k - j) as f64;
                for m in (j + 1)..k {
                    let t = (m - j) as f64 / span;
                    out[start + m * stride] = (a + (v - a) * t, span);
                }
            }
        }
        last = Some((k, v));
    }
}

/// Heights are fused in steps of 1 mm, the precision `ground.png` stores.
pub const FUSION_STEPS_PER_M: f64 = 1000.0;

/// Height bins kept per cell. A cell seen at more distinct heights than this merges the two
/// neighbouring bins whose merge moves the least weight × distance (a streaming histogram
/// in the manner of Ben-Haim & Tom-Tov, JMLR 2010, with that cost instead of the smallest
/// gap, so the bins stay fine where the weight is — around the median). With at most this
/// many distinct heights the median is exact.
pub const HEIGHT_BINS_PER_CELL: usize = 16;

/// Scans turned into observations (in parallel) before they are folded into the fusion:
/// bounds the transient memory whatever the run's length (~7,000 observations a scan, 32 B
/// each).
const SCANS_PER_BATCH: usize = 8;

/// The streamed state of the fusion: per cell seen, at most [`HEIGHT_BINS_PER_CELL`]
/// weighted heights. Its size follows the area, never the number of scans.
#[derive(Clone, Debug, Default)]
pub struct GroundFusion {
    /// `(iy, ix)` → index into `cells` (u32: 4 G cells would be 800 GB of histograms). The
    /// histograms sit in a vector of their own: a vector grows in place, a hash table's
    /// growth copies every entry.
    index: HashMap<(i64, i64), u32>,
    cells: Vec<CellHeights>,
}

/// One cell's height histogram: bins sorted by height, distinct.
#[derive(Clone, Copy, Debug)]
struct CellHeights {
    len: u8,
    bins: [HeightBin; HEIGHT_BINS_PER_CELL],
}

#[derive(Clone, Copy, Debug, Default)]
struct HeightBin {
    z_steps: i32,
    /// Observations in the bin.
    count: u32,
    /// Single precision: a bin's weight only ranks it against its neighbours.
    weight: f32,
}

// The fusion's memory is about this per cell seen (plus its index entry).
const _: () = assert!(std::mem::size_of::<CellHeights>() <= 200);

impl CellHeights {
    const EMPTY: CellHeights = CellHeights {
        len: 0,
        bins: [HeightBin {
            z_steps: 0,
            count: 0,
            weight: 0.0,
        }; HEIGHT_BINS_PER_CELL],
    };

    fn add(&mut self, new: HeightBin) {
        let len = usize::from(self.len);
        let at = match self.bins[..len].binary_search_by_key(&new.z_steps, |b| b.z_steps) {
            Ok(i) => {
                let b = &mut self.bins[i];
                b.count = b.count.saturating_add(new.count);
                b.weight += new.weight;
                return;
            }
            Err(i) => i,
        };
        if len < HEIGHT_BINS_PER_CELL {
            self.bins.copy_within(at..len, at + 1);
            self.bins[at] = new;
            self.len += 1;
            return;
        }
        // Full: K + 1 bins, sorted, then back to K by one merge.
        let mut all = [HeightBin::default(); HEIGHT_BINS_PER_CELL + 1];
        all[..at].copy_from_slice(&self.bins[..at]);
        all[at] = new;
        all[at + 1..].copy_from_slice(&self.bins[at..]);
        let cost = |j: usize| {
            let (x, y) = (all[j], all[j + 1]);
            let gap = f64::from(y.z_steps) - f64::from(x.z_steps);
            let (wx, wy) = (f64::from(x.weight), f64::from(y.weight));
            gap * wx * wy / (wx + wy).max(f64::MIN_POSITIVE)
        };
        // The first pair of least cost.
        let j = (0..HEIGHT_BINS_PER_CELL)
            .min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
            .unwrap_or(0);
        let (x, y) = (all[j], all[j + 1]);
        let (wx, wy) = (f64::from(x.weight), f64::from(y.weight));
        let z = if wx + wy > 0.0 {
            (f64::from(x.z_steps) * wx + f64::from(y.z_steps) * wy) / (wx + wy)
        } else {
            f64::from(x.z_steps)
        };
        all[j] = HeightBin {
            // Between the two merged heights, so the bins stay sorted and distinct.
            z_steps: (z.round() as i32).clamp(x.z_steps, y.z_steps),
            count: x.count.saturating_add(y.count),
            weight: x.weight + y.weight,
        };
        self.bins[..=j].copy_from_slice(&all[..=j]);
        self.bins[j + 1..].copy_from_slice(&all[j + 2..]);
    }

    /// The weighted (lower) median: the first height at which the cumulative weight reaches
    /// half the total.
    fn median_steps(&self) -> i32 {
        let bins = &self.bins[..usize::from(self.len)];
        let total: f64 = bins.iter().map(|b| f64::from(b.weight)).sum();
        let mut acc = 0.0;
        for b in bins {
            acc += f64::from(b.weight);
            if acc >= 0.5 * total {
                return b.z_steps;
            }
        }
        bins.last().map_or(0, |b| b.z_steps)
    }

    fn count(&self) -> u32 {
        self.bins[..usize::from(self.len)]
            .iter()
            .fold(0, |n, b| n.saturating_add(b.count))
    }
}

impl GroundFusion {
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Cells seen.
    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// Adds observations. The result depends on their order only where a cell holds more
    /// than [`HEIGHT_BINS_PER_CELL`] distinct heights (which bins merge).
    pub fn add(&mut self, observations: impl IntoIterator<Item = GroundObservation>) {
        for o in observations {
            let next = self.cells.len() as u32;
            let i = *self.index.entry((o.iy, o.ix)).or_insert(next);
            if i == next {
                self.cells.push(CellHeights::EMPTY);
            }
            self.cells[i as usize].add(HeightBin {
                // `as` saturates: heights beyond ±2,000 km are not ground anyway.
                z_steps: (o.z * FUSION_STEPS_PER_M).round() as i32,
                count: 1,
                weight: o.weight as f32,
            });
        }
    }

    /// The map: per cell the weighted median height and the number of observations.
    pub fn into_map(self, cell_size: f64) -> GroundMap {
        let mut keys = self.index.keys();
        let Some(&(iy0, ix0)) = keys.next() else {
            return GroundMap {
                origin_x: 0.0,
                origin_y: 0.0,
                cell_size,
                width: 0,
                height: 0,
                heights: Vec::new(),
                counts: Vec::new(),
            };
        };
        let (mut iy_min, mut iy_max, mut ix_min, mut ix_max) = (iy0, iy0, ix0, ix0);
        for &(iy, ix) in keys {
            iy_min = iy_min.min(iy);
            iy_max = iy_max.max(iy);
            ix_min = ix_min.min(ix);
            ix_max = ix_max.max(ix);
        }
        let width = (ix_max - ix_min + 1) as usize;
        let height = (iy_max - iy_min + 1) as usize;
        let mut heights = vec![f64::NAN; width * height];
        let mut counts = vec![0u32; width * height];
        for (&(iy, ix), &c) in &self.index {
            let cell = &self.cells[c as usize];
            let i = (height - 1 - (iy - iy_min) as usize) * width + (ix - ix_min) as usize;
            heights[i] = f64::from(cell.median_steps()) / FUSION_STEPS_PER_M;
            counts[i] = cell.count();
        }
        GroundMap {
            origin_x: ix_min as f64 * cell_size,
            origin_y: iy_min as f64 * cell_size,
            cell_size,
            width,
            height,
            heights,
            counts,
        }
    }
}

impl GroundMap {
    /// Estimates the ground from every LiDAR scan of `rec` (SLAM poses); `progress` is
    /// called once per scan. Scans run in parallel (rayon); the result does not depend on
    /// the number of threads.
    pub fn estimate(
        rec: &Recording,
        cfg: &GroundConfig,
        progress: &(dyn Fn() + Sync),
    ) -> Result<GroundMap, AnnotateError> {
        cfg.check(&rec.root)?;
        // Streamed: a batch of scans at a time becomes observations (in parallel) and is
        // folded into the fusion's summary, so memory follows the area, not the run's length.
        let mut fusion = GroundFusion::default();
        let scans = rec.lidar_times.len();
        for start in (0..scans).step_by(SCANS_PER_BATCH) {
            let batch = (start..scans.min(start + SCANS_PER_BATCH))
                .into_par_iter()
                .map(|s| {
                    let r = Self::scan_observations(rec, s, cfg);
                    progress();
                    r
                })
                .collect::<Result<Vec<_>, _>>()?;
            fusion.add(batch.into_iter().flatten());
        }
        if fusion.is_empty() {
            return Err(AnnotateError::invalid(
                rec.path(crate::recording::layout::LIDAR_TIMES),
                "no LiDAR scan inside the pose track saw any ground",
            ));
        }
        let mut map = fusion.into_map(cfg.cell_size_m);
        map.fill_holes(((cfg.fill_max_gap_m / cfg.cell_size_m).floor()) as usize);
        Ok(map)
    }

    /// The ground observations of scan `s` (empty when the poses do not cover it).
    pub fn scan_observations(
        rec: &Recording,
        s: usize,
        cfg: &GroundConfig,
    ) -> Result<Vec<GroundObservation>, AnnotateError> {
        let Some(&ts) = rec.lidar_times.get(s) else {
            return Ok(Vec::new());
        };
        let Some(world_from_base) = rec.world_from_base(ts) else {
            return Ok(Vec::new());
        };
        let Some(points) = scan_in_world(rec, s)? else {
            return Ok(Vec::new());
        };
        let sensor = (world_from_base * rec.calibration.base_from_lidar)
            .translation
            .vector;
        let base_z = world_from_base.translation.vector.z;
        Ok(scan_ground(&points, (sensor.x, sensor.y), base_z, cfg))
    }

    /// Fuses observations into a map: per-cell weighted median of the heights in steps of
    /// [`FUSION_STEPS_PER_M`] ([`GroundFusion`]).
    pub fn fuse(observations: Vec<GroundObservation>, cell_size: f64) -> GroundMap {
        let mut fusion = GroundFusion::default();
        fusion.add(observations);
        fusion.into_map(cell_size)
    }

    /// Fills unknown cells bracketed by known ones within `max_gap` cells along the row or
    /// the column (both: averaged, the shorter bridge weighted more). Never extrapolates.
    pub fn fill_holes(&mut self, max_gap: usize) {
        let (w, h) = (self.width, self.height);
        if max_gap == 0 || w == 0 || h == 0 {
            return;
        }
        let mut along_rows = vec![(f64::NAN, 0.0); w * h];
        let mut along_cols = vec![(f64::NAN, 0.0); w * h];
        for r in 0..h {
            bracket_line(&self.heights, r * w, w, 1, max_gap, &mut along_rows);
        }
        for c in 0..w {
            bracket_line(&self.heights, c, h, w, max_gap, &mut along_cols);
        }
        for (i, z) in self.heights.iter_mut().enumerate() {
            if z.is_finite() {
                continue;
            }
            let (a, sa) = along_rows[i];
            let (b, sb) = along_cols[i];
            *z = match (a.is_finite(), b.is_finite()) {
                (true, true) => (a / sa + b / sb) / (1.0 / sa + 1.0 / sb),
                (true, false) => a,
                (false, true) => b,
                (false, false) => f64::NAN,
            };
        }
    }

    /// `(col, row)` of the cell containing world `(x, y)`, `None` outside the map.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        raster_cell(
            (self.origin_x, self.origin_y),
            self.cell_size,
            (self.width, self.height),
            x,
            y,
        )
    }

    /// World coordinates of the centre of cell (col, row).
    pub fn cell_centre(&self, col: usize, row: usize) -> (f64, f64) {
        raster_cell_centre(
            (self.origin_x, self.origin_y),
            self.cell_size,
            self.height,
            col,
            row,
        )
    }

    /// Height of cell (col, row), `None` if unknown or outside.
    pub fn cell_height(&self, col: usize, row: usize) -> Option<f64> {
        if col >= self.width || row >= self.height {
            return None;
        }
        self.heights
            .get(row * self.width + col)
            .copied()
            .filter(|z| z.is_finite())
    }

    /// Height of the cell `(c, r_from_south)` in signed south-up indices.
    fn at_south(&self, c: i64, r_from_south: i64) -> Option<f64> {
        if c < 0 || r_from_south < 0 || c >= self.width as i64 || r_from_south >= self.height as i64
        {
            return None;
        }
        self.cell_height(c as usize, self.height - 1 - r_from_south as usize)
    }

    /// Ground height z (world frame) at (x, y): bilinear between the centres of the four
    /// surrounding cells, renormalised over those that are known; `None` when the cell
    /// containing (x, y) is unknown (or outside the map).
    pub fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        let (col, row) = self.cell_of(x, y)?;
        self.cell_height(col, row)?;
        let fx = (x - self.origin_x) / self.cell_size - 0.5;
        let fy = (y - self.origin_y) / self.cell_size - 0.5;
        let (c0, r0) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - c0, fy - r0);
        let (c0, r0) = (c0 as i64, r0 as i64);
        let mut acc = 0.0;
        let mut wsum = 0.0;
        for (dc, dr, w) in [
            (0, 0, (1.0 - tx) * (1.0 - ty)),
            (1, 0, tx * (1.0 - ty)),
            (0, 1, (1.0 - tx) * ty),
            (1, 1, tx * ty),
        ] {
            if w > 0.0 {
                if let Some(z) = self.at_south(c0 + dc, r0 + dr) {
                    acc += w * z;
                    wsum += w;
                }
            }
        }
        (wsum > 0.0).then(|| acc / wsum)
    }

    /// [`height_at`](Self::height_at), or else the height of the nearest known cell centre
    /// within `radius_m` (searched ring by ring); `None` if there is none.
    pub fn height_near(&self, x: f64, y: f64, radius_m: f64) -> Option<f64> {
        if let Some(z) = self.height_at(x, y) {
            return Some(z);
        }
        let s = self.cell_size;
        let c = ((x - self.origin_x) / s).floor() as i64;
        let r = ((y - self.origin_y) / s).floor() as i64;
        let max_ring = (radius_m / s).ceil() as i64;
        // Skip rings that cannot touch the map.
        let out_x = (-c).max(c - self.width as i64 + 1).max(0);
        let out_y = (-r).max(r - self.height as i64 + 1).max(0);
        let first = out_x.max(out_y).max(1);
        let r2 = radius_m * radius_m;
        for ring in first..=max_ring {
            let mut best: Option<(f64, f64)> = None;
            for dr in -ring..=ring {
                let edge = dr.abs() == ring;
                let dcs: &mut dyn Iterator<Item = i64> = if edge {
                    &mut (-ring..=ring)
                } else {
                    &mut [-ring, ring].into_iter()
                };
                for dc in dcs {
                    let Some(z) = self.at_south(c + dc, r + dr) else {
                        continue;
                    };
                    let cx = self.origin_x + ((c + dc) as f64 + 0.5) * s;
                    let cy = self.origin_y + ((r + dr) as f64 + 0.5) * s;
                    let d2 = (cx - x) * (cx - x) + (cy - y) * (cy - y);
                    if d2 <= r2 && best.is_none_or(|(bd, _)| d2 < bd) {
                        best = Some((d2, z));
                    }
                }
            }
            if let Some((_, z)) = best {
                return Some(z);
            }
        }
        None
    }

    /// The first known ground on the straight line from `(x, y)` towards `(to_x, to_y)`
    /// (half-cell steps, at most `max_dist_m`): its height and its distance from `(x, y)`.
    /// For a structure beyond the mapped ground, this is the ground in front of it as seen
    /// from `(to_x, to_y)`.
    pub fn height_towards(
        &self,
        x: f64,
        y: f64,
        to_x: f64,
        to_y: f64,
        max_dist_m: f64,
    ) -> Option<(f64, f64)> {
        let len = (to_x - x).hypot(to_y - y);
        if !(len.is_finite() && max_dist_m.is_finite()) {
            return None;
        }
        let step = 0.5 * self.cell_size;
        let n = (len.min(max_dist_m) / step).ceil() as usize;
        let (ux, uy) = if len > 0.0 {
            ((to_x - x) / len, (to_y - y) / len)
        } else {
            (0.0, 0.0)
        };
        (0..=n).find_map(|k| {
            let d = (k as f64 * step).min(len);
            self.height_at(x + ux * d, y + uy * d).map(|z| (z, d))
        })
    }

    /// Number of known cells.
    pub fn known_cells(&self) -> usize {
        self.heights.iter().filter(|z| z.is_finite()).count()
    }

    /// Writes `dir/ground.toml`, `dir/ground.png` and `dir/ground_count.png`, each
    /// atomically (the TOML last, so a reader never finds a TOML without its images).
    pub fn write(&self, dir: &Path) -> Result<(), AnnotateError> {
        let toml_path = dir.join(GROUND_TOML);
        let known = self.heights.iter().copied().filter(|z| z.is_finite());
        let (lo, hi) = known.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
            (lo.min(z), hi.max(z))
        });
        if self.width == 0
            || self.height == 0
            || self.heights.len() != self.width * self.height
            || self.counts.len() != self.width * self.height
            || self.width > u32::MAX as usize
            || self.height > u32::MAX as usize
        {
            return Err(AnnotateError::invalid(
                &toml_path,
                format!(
                    "ground map of {}x{} cells with {} heights and {} counts cannot be written",
                    self.width,
                    self.height,
                    self.heights.len(),
                    self.counts.len()
                ),
            ));
        }
        // value 0 = unknown, so known heights map to 1..=65535.
        let (z_offset_m, z_scale_m) = if lo.is_finite() {
            let scale = DEFAULT_Z_SCALE_M.max((hi - lo) / 65000.0);
            (lo - scale, scale)
        } else {
            (0.0, DEFAULT_Z_SCALE_M)
        };
        let values: Vec<u16> = self
            .heights
            .iter()
            .map(|&z| {
                if z.is_finite() {
                    ((z - z_offset_m) / z_scale_m).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
        let counts: Vec<u16> = self
            .counts
            .iter()
            .map(|&c| c.min(u16::MAX as u32) as u16)
            .collect();
        write_png16(&dir.join(GROUND_PNG), self.width, self.height, values)?;
        write_png16(&dir.join(GROUND_COUNT_PNG), self.width, self.height, counts)?;
        let file = GroundFile {
            frame: "world".into(),
            origin_x: self.origin_x,
            origin_y: self.origin_y,
            cell_size: self.cell_size,
            width: self.width as u32,
            height: self.height as u32,
            image: GROUND_PNG.into(),
            z_offset_m,
            z_scale_m,
            count_image: GROUND_COUNT_PNG.into(),
        };
        let text = toml::to_string(&file).map_err(|e| {
            AnnotateError::invalid(&toml_path, format!("cannot serialise ground map: {e}"))
        })?;
        let text = format!("{TOML_HEADER}{text}");
        crate::fsutil::write_bytes_atomic(&toml_path, text.as_bytes())?;
        Ok(())
    }

    /// Reads a map written by [`write`](Self::write); errors name the file and the field.
    pub fn read(dir: &Path) -> Result<GroundMap, AnnotateError> {
        let toml_path = dir.join(GROUND_TOML);
        let text = std::fs::read_to_string(&toml_path)
            .map_err(|e| crate::fsutil::PathError::new(&toml_path, e))?;
        let f: GroundFile = toml::from_str(&text).map_err(|e| {
            AnnotateError::invalid(
                &toml_path,
                format!(
                    "{}: expected frame, origin_x, origin_y, cell_size, width, height, image, \
                     z_offset_m, z_scale_m, count_image: {}",
                    crate::recording::calib_toml_location(&text, &e),
                    e.message()
                ),
            )
        })?;
        let bad = |field: &str, expected: &str, found: String| {
            AnnotateError::invalid(
                &toml_path,
                format!("field {field}: expected {expected}, found {found}"),
            )
        };
        if f.frame != "world" {
            return Err(bad("frame", "\"world\"", format!("{:?}", f.frame)));
        }
        if !(f.cell_size.is_finite() && f.cell_size > 0.0) {
            return Err(bad(
                "cell_size",
                "a positive number",
                f.cell_size.to_string(),
            ));
        }
        for (name, v) in [
            ("origin_x", f.origin_x),
            ("origin_y", f.origin_y),
            ("z_offset_m", f.z_offset_m),
        ] {
            if !v.is_finite() {
                return Err(bad(name, "a finite number", v.to_string()));
            }
        }
        if !(f.z_scale_m.is_finite() && f.z_scale_m > 0.0) {
            return Err(bad(
                "z_scale_m",
                "a positive number",
                f.z_scale_m.to_string(),
            ));
        }
        if f.width == 0 {
            return Err(bad("width", "a positive number of columns", "0".into()));
        }
        if f.height == 0 {
            return Err(bad("height", "a positive number of rows", "0".into()));
        }
        for (name, v) in [("image", &f.image), ("count_image", &f.count_image)] {
            if v.is_empty() || v.contains(['/', '\\']) || v == ".." {
                return Err(bad(name, "a file name beside the TOML", format!("{v:?}")));
            }
        }
        let values = read_png16(&dir.join(&f.image), f.width, f.height)?;
        let counts = read_png16(&dir.join(&f.count_image), f.width, f.height)?;
        Ok(GroundMap {
            origin_x: f.origin_x,
            origin_y: f.origin_y,
            cell_size: f.cell_size,
            width: f.width as usize,
            height: f.height as usize,
            heights: values
                .iter()
                .map(|&v| {
                    if v == 0 {
                        f64::NAN
                    } else {
                        f.z_offset_m + f64::from(v) * f.z_scale_m
                    }
                })
                .collect(),
            counts: counts.iter().map(|&c| u32::from(c)).collect(),
        })
    }
}

const TOML_HEADER: &str = "# LiDAR ground height map (trackletmapper annotate), world frame.\n\
# Row 0 of the images is the northern edge; origin_x/origin_y: the south-west corner.\n\
# z = z_offset_m + value * z_scale_m, value 0 = unknown (image: 16-bit grey).\n\
# count_image: 16-bit, scans that saw the cell as ground (0 = interpolated or unknown).\n";

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GroundFile {
    frame: String,
    origin_x: f64,
    origin_y: f64,
    cell_size: f64,
    width: u32,
    height: u32,
    image: String,
    z_offset_m: f64,
    z_scale_m: f64,
    count_image: String,
}

fn write_png16(
    path: &Path,
    width: usize,
    height: usize,
    values: Vec<u16>,
) -> Result<(), AnnotateError> {
    let img: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
        image::ImageBuffer::from_raw(width as u32, height as u32, values).ok_or_else(|| {
            AnnotateError::invalid(path, format!("{width}x{height} image: wrong buffer size"))
        })?;
    crate::fsutil::write_atomic(path, |w| {
        img.write_with_encoder(image::codecs::png::PngEncoder::new_with_quality(
            w,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Adaptive,
        ))
        .map_err(|e| std::io::Error::other(e.to_string()))
    })?;
    Ok(())
}

fn read_png16(path: &Path, width: u32, height: u32) -> Result<Vec<u16>, AnnotateError> {
    let bytes = std::fs::read(path).map_err(|e| crate::fsutil::PathError::new(path, e))?;
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| AnnotateError::invalid(path, format!("expected a valid PNG image: {e}")))?;
    if (img.width(), img.height()) != (width, height) {
        return Err(AnnotateError::invalid(
            path,
            format!(
                "image size: expected {width}x{height} (ground.toml width, height), found {}x{}",
                img.width(),
                img.height()
            ),
        ));
    }
    match img {
        image::DynamicImage::ImageLuma16(i) => Ok(i.into_raw()),
        other => Err(AnnotateError::invalid(
            path,
            format!(
                "PNG colour type: expected 16-bit grayscale, found {:?}",
                other.color()
            ),
        )),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    /// A synthetic scene around a sensor at the origin: road at z = 0 for x < 6,
    /// a 12 cm sidewalk for x ≥ 6, a 2 m-high, 1.6 m-wide car body from (10, −6), a wall at
    /// x = 14. Points on a dense ring pattern with 1 cm deterministic noise.
    fn scene() -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        let mut k = 0u64;
        let mut noise = || {
            k = k
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((k >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.02
        };
        let ground = |x: f64| if x >= 6.0 { 0.12 } else { 0.0 };
        let mut x = -20.0;
        while x < 14.0 {
            let mut y = -20.0;
            while y < 20.0 {
                let in_car = (9.0..11.0).contains(&x) && (-7.0..-5.0).contains(&y);
                if in_car {
                    pts.push(Point3::new(x, y, 1.5 + noise()));
                } else if x * x + y * y > 9.0 {
                    pts.push(Point3::new(x, y, ground(x) + noise()));
                }
                y += 0.15;
            }
            x += 0.15;
        }
        // The wall face, from the ground up to 6 m.
        let mut y = -20.0;
        while y < 20.0 {
            let mut z = 0.12;
            while z < 6.0 {
                pts.push(Point3::new(14.0 + noise().abs(), y, z));
                z += 0.2;
            }
            y += 0.15;
        }
        pts
    }

    #[test]
    fn scan_ground_follows_curb_rejects_car_and_wall() {
        let cfg = GroundConfig::default();
        let obs = scan_ground(&scene(), (0.0, 0.0), 0.0, &cfg);
        assert!(obs.len() > 1000, "{} ground cells", obs.len());
        let s = cfg.cell_size_m;
        let centre = |o: &GroundObservation| ((o.ix as f64 + 0.5) * s, (o.iy as f64 + 0.5) * s);
        let mut road = Vec::new();
        let mut walk = Vec::new();
        for o in &obs {
            let (x, y) = centre(o);
            assert!(
                o.z < 0.25,
                "cell at ({x}, {y}) taken for ground at z = {}",
                o.z
            );
            assert!(x < 14.4, "wall cell at ({x}, {y}) taken for ground");
            assert!(o.weight > 0.0);
            if x < 5.6 {
                road.push(o.z);
            } else if x > 6.4 {
                walk.push(o.z);
            }
        }
        let step = median_in_place(&mut walk) - median_in_place(&mut road);
        assert!((step - 0.12).abs() < 0.02, "curb step {step}");
        // The sidewalk beyond the curb is reached, also behind the car.
        assert!(obs.iter().any(|o| centre(o).0 > 12.0 && centre(o).1 < -6.0));
    }

    #[test]
    fn scan_ground_follows_a_slope_but_not_a_ramp_onto_a_roof() {
        // An 8 % slope all around: ground everywhere within range.
        let mut pts = Vec::new();
        for i in -100..100 {
            for j in -100..100 {
                let (x, y) = (i as f64 * 0.2, j as f64 * 0.2);
                if x * x + y * y > 9.0 {
                    pts.push(Point3::new(x, y, 0.08 * x));
                }
            }
        }
        let cfg = GroundConfig::default();
        let obs = scan_ground(&pts, (0.0, 0.0), 0.0, &cfg);
        let cells_with_points = {
            let mut c: Vec<(i64, i64)> = pts
                .iter()
                .map(|p| ((p.x / 0.4).floor() as i64, (p.y / 0.4).floor() as i64))
                .collect();
            c.sort_unstable();
            c.dedup();
            c.len()
        };
        assert_eq!(obs.len(), cells_with_points);
        for o in &obs {
            let x = (o.ix as f64 + 0.5) * 0.4;
            assert!((o.z - 0.08 * x).abs() < 0.04, "{o:?}");
        }
        // A robot base 1 m above the points: nothing is ground (the step exceeds the bound).
        assert!(scan_ground(&pts, (0.0, 0.0), 1.0, &cfg).is_empty());
    }

    fn small_map() -> GroundMap {
        // 4 x 3 cells, 0.5 m, origin (10, 20); heights by (col, row from south).
        let mut m = GroundMap {
            origin_x: 10.0,
            origin_y: 20.0,
            cell_size: 0.5,
            width: 4,
            height: 3,
            heights: vec![f64::NAN; 12],
            counts: vec![0; 12],
        };
        for c in 0..4 {
            for rs in 0..3 {
                let row = 2 - rs;
                m.heights[row * 4 + c] = 1.0 + 0.1 * c as f64 + 0.01 * rs as f64;
                m.counts[row * 4 + c] = (c + rs) as u32;
            }
        }
        m
    }

    #[test]
    fn height_at_is_bilinear_between_cell_centres() {
        let mut m = small_map();
        // Cell centres: x = 10.25 + 0.5 c, y = 20.25 + 0.5 rs; the field is linear.
        let f = |x: f64, y: f64| 1.0 + 0.1 * (x - 10.25) / 0.5 + 0.01 * (y - 20.25) / 0.5;
        for (x, y) in [(10.25, 20.25), (10.5, 20.5), (11.3, 20.9), (11.6, 21.2)] {
            let z = m.height_at(x, y).unwrap();
            assert!(
                (z - f(x, y)).abs() < 1e-12,
                "({x}, {y}): {z} vs {}",
                f(x, y)
            );
        }
        // Outside: none. Near the border, renormalised over the known corners.
        assert_eq!(m.height_at(9.9, 20.5), None);
        assert_eq!(m.height_at(10.5, 21.6), None);
        let z = m.height_at(10.1, 20.1).unwrap();
        assert!((z - 1.0).abs() < 1e-12);
        // An unknown cell gives none, its neighbours renormalise around it.
        let (c, r) = m.cell_of(10.75, 20.75).unwrap();
        assert_eq!((c, r), (1, 1));
        m.heights[r * 4 + c] = f64::NAN;
        assert_eq!(m.height_at(10.75, 20.75), None);
        let z = m.height_at(10.45, 20.45).unwrap();
        // Corners (0,0), (1,0), (0,1) known, bilinear weights 0.36, 0.24, 0.24 renormalised.
        let expect =
            (0.36 * f(10.25, 20.25) + 0.24 * f(10.75, 20.25) + 0.24 * f(10.25, 20.75)) / 0.84;
        assert!((z - expect).abs() < 1e-12);
        // height_near falls back to the nearest known centre.
        let z = m.height_near(10.75, 20.75, 1.0).unwrap();
        assert!(z.is_finite());
        assert_eq!(m.height_near(5.0, 5.0, 1.0), None);
        let z = m.height_near(9.8, 20.25, 0.5).unwrap();
        assert!((z - 1.0).abs() < 1e-12);
    }

    #[test]
    fn fuse_takes_the_weighted_median_and_fill_bridges_bounded_gaps() {
        let o = |ix, iy, z, weight| GroundObservation { ix, iy, z, weight };
        let obs = vec![
            o(-2, 5, 0.0, 1.0),
            o(-2, 5, 1.5, 1.0), // an agent taken for ground by one scan
            o(-2, 5, 0.02, 1.0),
            o(2, 5, 0.4, 1.0),
            o(5, 5, 1.0, 1.0),
            o(-2, 7, 3.0, 1.0),
        ];
        let mut m = GroundMap::fuse(obs.clone(), 0.5);
        assert_eq!((m.width, m.height), (8, 3));
        assert_eq!((m.origin_x, m.origin_y), (-1.0, 2.5));
        assert_eq!(m.cell_height(0, 2), Some(0.02));
        assert_eq!(m.counts[2 * 8], 3);
        let mut rev = obs;
        rev.reverse();
        // Same map whatever the order (Debug, because NaN != NaN).
        assert_eq!(format!("{:?}", GroundMap::fuse(rev, 0.5)), format!("{m:?}"));
        m.fill_holes(3);
        // Row 2 (south): cells -1..1 (3 unknown) bridged linearly 0.02 → 0.4.
        let z = m.cell_height(1, 2).unwrap();
        assert!((z - (0.02 + 0.38 * 0.25)).abs() < 1e-12, "{z}");
        assert_eq!(m.counts[2 * 8 + 1], 0);
        // Between ix 2 and 5: bridged. North of ix 5: not bracketed, never extrapolated.
        assert!((m.cell_height(5, 2).unwrap() - (0.4 + 0.6 / 3.0)).abs() < 1e-12);
        assert_eq!(m.cell_height(7, 1), None);
        // Column of ix = -2: one unknown between 0.02 and 3.0.
        assert!((m.cell_height(0, 1).unwrap() - 1.51).abs() < 1e-12);
        let mut m2 = GroundMap::fuse(vec![o(0, 0, 0.0, 1.0), o(5, 0, 1.0, 1.0)], 0.5);
        m2.fill_holes(3);
        assert_eq!(m2.known_cells(), 2, "a gap of 4 > 3 stays unknown");
    }

    /// The weighted lower median of `(z, weight)` pairs, by sorting: the reference.
    fn exact_median(mut zw: Vec<(f64, f64)>) -> f64 {
        zw.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = zw.iter().map(|p| p.1).sum();
        let mut acc = 0.0;
        for (z, w) in &zw {
            acc += w;
            if acc >= 0.5 * total {
                return *z;
            }
        }
        zw[zw.len() - 1].0
    }

    #[test]
    fn fusion_is_exact_below_the_bin_budget_and_bounded_above_it() {
        let cell = |k: i64, z: f64, weight: f64| GroundObservation {
            ix: k,
            iy: -k,
            z,
            weight,
        };
        // Few distinct heights (1 mm steps): the median is the exact one of the rounded
        // heights, and batching does not change the map.
        let few: Vec<GroundObservation> = (0..600)
            .map(|k| {
                cell(
                    k % 3,
                    0.1 + 0.001 * ((k * 7) % 11) as f64 + 0.0003,
                    1.0 + (k % 4) as f64,
                )
            })
            .collect();
        let whole = GroundMap::fuse(few.clone(), 0.4);
        let mut streamed = GroundFusion::default();
        for batch in few.chunks(41) {
            streamed.add(batch.iter().copied());
        }
        assert_eq!(streamed.cells(), 3);
        assert_eq!(
            format!("{:?}", streamed.into_map(0.4)),
            format!("{whole:?}")
        );
        assert_eq!(whole.counts.iter().sum::<u32>(), 600);
        for k in 0..3 {
            let zw = few
                .iter()
                .filter(|o| o.ix == k)
                .map(|o| ((o.z * 1000.0).round() / 1000.0, o.weight))
                .collect();
            let (col, row) = whole
                .cell_of((k as f64 + 0.5) * 0.4, (-k as f64 + 0.5) * 0.4)
                .unwrap();
            assert_eq!(whole.cell_height(col, row), Some(exact_median(zw)));
        }

        // A cell seen 20,000 times at noisy heights (sd ~2 cm) and by scans that took an
        // agent for ground (5 % at 1.5 m): the summary holds its bin budget and the median
        // stays within 2 mm of the exact one.
        let mut rng = 12345u64;
        let mut uniform = move || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut fusion = GroundFusion::default();
        let mut zw = Vec::new();
        for k in 0..20_000 {
            let z = if k % 20 == 0 {
                1.5 + 0.1 * uniform()
            } else {
                0.02 * (uniform() + uniform() + uniform() - 1.5) * 2.0
            };
            let w = 0.1 + 7.9 * uniform();
            fusion.add([cell(5, z, w)]);
            zw.push(((z * 1000.0).round() / 1000.0, w));
        }
        assert_eq!(fusion.cells(), 1);
        assert_eq!(usize::from(fusion.cells[0].len), HEIGHT_BINS_PER_CELL);
        let m = fusion.into_map(0.4);
        let got = m.heights.iter().copied().find(|z| z.is_finite()).unwrap();
        let want = exact_median(zw);
        assert!((got - want).abs() <= 0.002, "median {got} against {want}");
        assert_eq!(m.counts.iter().sum::<u32>(), 20_000);
    }

    #[test]
    fn write_read_round_trip_and_errors_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = small_map();
        m.heights[5] = f64::NAN;
        m.write(dir.path()).unwrap();
        let back = GroundMap::read(dir.path()).unwrap();
        assert_eq!(
            (
                back.origin_x,
                back.origin_y,
                back.cell_size,
                back.width,
                back.height
            ),
            (10.0, 20.0, 0.5, 4, 3)
        );
        assert_eq!(back.counts, m.counts);
        for (a, b) in m.heights.iter().zip(&back.heights) {
            assert_eq!(a.is_nan(), b.is_nan());
            if a.is_finite() {
                assert!((a - b).abs() <= 0.0005 + 1e-12, "{a} vs {b}");
            }
        }
        let toml_path = dir.path().join(GROUND_TOML);
        let text = std::fs::read_to_string(&toml_path).unwrap();
        for (from, to, field) in [
            ("cell_size = 0.5", "cell_size = -1.0", "cell_size"),
            ("frame = \"world\"", "frame = \"map\"", "frame"),
            ("width = 4", "width = 5", "ground.png"),
            ("image = \"ground.png\"", "image = \"../x.png\"", "image"),
        ] {
            assert!(text.contains(from), "{text}");
            std::fs::write(&toml_path, text.replace(from, to)).unwrap();
            let e = GroundMap::read(dir.path()).unwrap_err().to_string();
            assert!(e.contains(field), "{from} -> {to}: {e}");
        }
        std::fs::write(&toml_path, text.replace("z_scale_m", "z_scale")).unwrap();
        let e = GroundMap::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("ground.toml") && e.contains("line"), "{e}");
        std::fs::write(&toml_path, &text).unwrap();
        std::fs::write(dir.path().join(GROUND_PNG), b"not a png").unwrap();
        let e = GroundMap::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("ground.png") && e.contains("PNG"), "{e}");
    }

    #[test]
    fn config_is_checked() {
        let bad = GroundConfig {
            cell_size_m: 0.0,
            ..GroundConfig::default()
        };
        let e = bad.check(Path::new("rec")).unwrap_err().to_string();
        assert!(e.contains("cell_size_m"), "{e}");
        let bad = GroundConfig {
            low_quantile: 1.5,
            ..GroundConfig::default()
        };
        assert!(bad.check(Path::new("rec")).is_err());
    }
}
