//! # Map exports: pictures, a georeferenced train-id raster, a ROS costmap
//!
//! Everything here is a view of a [`TiledMap`] over the raster of its observed bounds
//! (north up, row 0 = the northern edge, georeferenced like `gt/bev.toml`, so
//! `eval` compares the two cell by cell):
//!
//! * `bev.png` — class colours, unobserved black (for people);
//! * `bev_train_ids.png` + `bev.toml` — 8-bit train ids, 255 = unobserved (for tools);
//! * `entropy.png` — per-cell entropy of the fused distribution, `1 + 254·H/ln K`,
//!   0 = unobserved (bright = uncertain);
//! * `count.png` — observations per cell (saturating at 255, the core's counter);
//! * `costmap.pgm` + `costmap.yaml` — a ROS `map_server` map in `mode: raw`: each pixel is
//!   the nav2 cost of the core's costmap (class costs, then the core's Gaussian
//!   smoothing), unobserved cells 255 ("no information", which only appears in exported
//!   files; the planner itself treats unobserved cells as the unknown cost).

use std::path::Path;

use trackletmapper_core::classes::{train_id_colour, NUM_CLASSES, UNKNOWN_ID};
use trackletmapper_core::costmap::{
    smooth_in_place, CostTable, GaussianKernel, COST_NO_INFORMATION, RING_ROWS,
};
use trackletmapper_core::grid::CellCoord;

use super::tiles::{MapCell, TiledMap};
use super::MapError;
use crate::recording::BevMap;

/// File names inside a map directory.
pub mod files {
    pub const BEV_COLOUR: &str = "bev.png";
    pub const BEV_TRAIN_IDS: &str = "bev_train_ids.png";
    pub const BEV_TOML: &str = "bev.toml";
    pub const ENTROPY: &str = "entropy.png";
    pub const COUNT: &str = "count.png";
    pub const COSTMAP_PGM: &str = "costmap.pgm";
    pub const COSTMAP_YAML: &str = "costmap.yaml";
}

/// Costmap parameters of the export (the coprocessor's defaults).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostmapConfig {
    /// Cost per train id (Obstacle, Road, Pedestrian, Crossing), nav2 values ≤ 254.
    pub class_costs: [u8; NUM_CLASSES],
    /// Cost of observed-but-unknown cells (≤ 252).
    pub unknown_cost: u8,
    /// Gaussian σ in cells (0 = no smoothing) and truncation in σ.
    pub smooth_sigma_cells: f32,
    pub smooth_truncate: f32,
}

impl Default for CostmapConfig {
    fn default() -> Self {
        let t = trackletmapper_core::wire::profile::COST_TABLE;
        CostmapConfig {
            class_costs: t.class_costs(),
            unknown_cost: t.unknown_cost(),
            smooth_sigma_cells: trackletmapper_core::wire::profile::SMOOTH_SIGMA,
            smooth_truncate: trackletmapper_core::wire::profile::SMOOTH_TRUNCATE,
        }
    }
}

/// A north-up raster of the map's observed bounds.
pub struct Raster {
    /// Western edge (x) and southern edge (y), metres.
    pub origin: (f64, f64),
    pub cell_size: f64,
    pub width: usize,
    pub height: usize,
    /// Row-major, row 0 = north; `None` = unobserved.
    pub cells: Vec<Option<MapCell>>,
}

impl Raster {
    /// The raster of every observed cell (`None` for an empty map).
    pub fn of(map: &TiledMap) -> Option<Raster> {
        let (lo, hi) = map.bounds()?;
        let width = (i64::from(hi.x) - i64::from(lo.x) + 1) as usize;
        let height = (i64::from(hi.y) - i64::from(lo.y) + 1) as usize;
        let mut cells = vec![None; width * height];
        for c in map.observed() {
            let col = (c.cell.x - lo.x) as usize;
            let row = height - 1 - (c.cell.y - lo.y) as usize;
            if let Some(slot) = cells.get_mut(row * width + col) {
                *slot = Some(c);
            }
        }
        let s = map.cell_size();
        Some(Raster {
            origin: (f64::from(lo.x) * s, f64::from(lo.y) * s),
            cell_size: s,
            width,
            height,
            cells,
        })
    }

    /// The global cell at raster `(col, row)`.
    pub fn cell_at(&self, col: usize, row: usize) -> CellCoord {
        let s = self.cell_size;
        let x0 = (self.origin.0 / s).round() as i32;
        let y0 = (self.origin.1 / s).round() as i32;
        CellCoord::new(x0 + col as i32, y0 + (self.height - 1 - row) as i32)
    }

    /// Train ids (255 = unobserved) as a georeferenced [`BevMap`].
    pub fn train_ids(&self) -> BevMap {
        BevMap {
            origin_x: self.origin.0,
            origin_y: self.origin.1,
            cell_size: self.cell_size,
            width: self.width as u32,
            height: self.height as u32,
            cells: self
                .cells
                .iter()
                .map(|c| c.and_then(|c| c.state.class()).unwrap_or(UNKNOWN_ID))
                .collect(),
        }
    }

    /// The costs the planner uses: the class costs (unobserved cells take the unknown
    /// cost, the coprocessor's `Costmap::fill_from_grid` rule), then the core's smoothing.
    pub fn planning_costs(&self, cfg: &CostmapConfig) -> Result<Vec<u8>, MapError> {
        let table = CostTable::new(cfg.class_costs, cfg.unknown_cost).map_err(|e| {
            MapError::Config(format!(
                "costmap: class costs must be <= 254 and the unknown cost <= 252 ({e:?})"
            ))
        })?;
        let mut costs: Vec<u8> = self
            .cells
            .iter()
            .map(|c| table.cost_of(c.and_then(|c| c.state.class())))
            .collect();
        smooth_costs(
            &mut costs,
            self.width,
            self.height,
            cfg.smooth_sigma_cells,
            cfg.smooth_truncate,
        )?;
        Ok(costs)
    }

    /// nav2 costs of the core's costmap for export: [`Self::planning_costs`] with the
    /// unobserved cells 255 ("no information").
    pub fn costs(&self, cfg: &CostmapConfig) -> Result<Vec<u8>, MapError> {
        let mut costs = self.planning_costs(cfg)?;
        for (cost, cell) in costs.iter_mut().zip(&self.cells) {
            if cell.is_none() {
                *cost = COST_NO_INFORMATION;
            }
        }
        Ok(costs)
    }
}

/// The core's Gaussian smoothing of a row-major cost raster (blur, lethal restored,
/// passable costs ≤ 252; the filter is symmetric, so any row order): the one smoothing of
/// every host costmap, pipeline maps here and map_server maps in `plan`.
pub fn smooth_costs(
    costs: &mut [u8],
    width: usize,
    height: usize,
    sigma: f32,
    truncate: f32,
) -> Result<(), MapError> {
    let kernel = GaussianKernel::new(sigma, truncate).map_err(|e| {
        MapError::Config(format!(
            "costmap smoothing sigma {sigma}, truncate {truncate}: {e:?}"
        ))
    })?;
    let mut ring = vec![0u16; RING_ROWS * width];
    let mut acc = vec![0u32; width];
    smooth_in_place(costs, width, height, &kernel, &mut ring, &mut acc)
        .map_err(|e| MapError::Config(format!("costmap smoothing: {e:?}")))
}

fn png(
    path: &Path,
    w: usize,
    h: usize,
    colour: image::ExtendedColorType,
    data: &[u8],
) -> Result<(), MapError> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, w as u32, h as u32, colour)
        .map_err(|e| MapError::invalid(path, format!("PNG encoding: {e}")))?;
    crate::fsutil::write_bytes_atomic(path, &bytes)?;
    Ok(())
}

/// Writes every raster export of `map` into `dir` (module doc).
pub fn write_rasters(dir: &Path, map: &TiledMap, costmap: &CostmapConfig) -> Result<(), MapError> {
    let Some(r) = Raster::of(map) else {
        return Err(MapError::invalid(
            dir,
            "the map has no observed cell: nothing to export",
        ));
    };
    let ids = r.train_ids();
    let colour: Vec<u8> = ids
        .cells
        .iter()
        .flat_map(|&id| {
            if id == UNKNOWN_ID {
                [0; 3]
            } else {
                train_id_colour(id)
            }
        })
        .collect();
    png(
        &dir.join(files::BEV_COLOUR),
        r.width,
        r.height,
        image::ExtendedColorType::Rgb8,
        &colour,
    )?;
    ids.write(&dir.join(files::BEV_TOML), &dir.join(files::BEV_TRAIN_IDS))?;
    let ln_k = (NUM_CLASSES as f32).ln();
    let entropy: Vec<u8> = r
        .cells
        .iter()
        .map(|c| match c.and_then(|c| c.state.entropy()) {
            Some(h) => 1 + (254.0 * (h / ln_k).clamp(0.0, 1.0)).round() as u8,
            None => 0,
        })
        .collect();
    png(
        &dir.join(files::ENTROPY),
        r.width,
        r.height,
        image::ExtendedColorType::L8,
        &entropy,
    )?;
    let count: Vec<u8> = r
        .cells
        .iter()
        .map(|c| c.map_or(0, |c| c.state.count))
        .collect();
    png(
        &dir.join(files::COUNT),
        r.width,
        r.height,
        image::ExtendedColorType::L8,
        &count,
    )?;

    let costs = r.costs(costmap)?;
    let mut pgm = format!(
        "P5\n# TrackletMapper costmap (nav2 costs, mode raw)\n{} {}\n255\n",
        r.width, r.height
    )
    .into_bytes();
    pgm.extend_from_slice(&costs);
    crate::fsutil::write_bytes_atomic(&dir.join(files::COSTMAP_PGM), &pgm)?;
    let yaml = format!(
        "# ROS map_server map of the TrackletMapper costmap: pixel = nav2 cost (0 free ... 252,\n\
         # 253 inscribed, 254 lethal, 255 no information = never observed).\n\
         image: {}\nmode: raw\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
         occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        files::COSTMAP_PGM,
        r.cell_size,
        r.origin.0,
        r.origin.1
    );
    crate::fsutil::write_bytes_atomic(&dir.join(files::COSTMAP_YAML), yaml.as_bytes())?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::map::observe::CellSample;
    use trackletmapper_core::grid::GridConfig;

    #[test]
    fn raster_is_north_up_and_georeferenced() {
        let mut m = TiledMap::new(0.2, GridConfig::DEFAULT);
        let road = [0.0, 1.0, 0.0, 0.0];
        let ped = [0.0, 0.0, 1.0, 0.0];
        m.fuse(&CellSample {
            cell: CellCoord::new(-3, 5),
            probabilities: road,
            height_m: 0.0,
            pixels: 1,
        });
        m.fuse(&CellSample {
            cell: CellCoord::new(0, 7),
            probabilities: ped,
            height_m: 0.0,
            pixels: 1,
        });
        let r = Raster::of(&m).unwrap();
        assert_eq!((r.width, r.height), (4, 3));
        assert!((r.origin.0 + 0.6).abs() < 1e-12 && (r.origin.1 - 1.0).abs() < 1e-12);
        let ids = r.train_ids();
        // (0, 7) is the north-east corner: row 0, last column.
        assert_eq!(ids.cells[3], 2);
        assert_eq!(ids.cells[2 * 4], 1);
        assert_eq!(ids.at(-0.5, 1.1), Some(1));
        assert_eq!(ids.at(0.1, 1.5), Some(2));
        assert_eq!(r.cell_at(3, 0), CellCoord::new(0, 7));
        let costs = r.costs(&CostmapConfig::default()).unwrap();
        assert_eq!(costs[1], COST_NO_INFORMATION);
        assert!(costs[3] < costs[2 * 4], "pedestrian cheaper than road");
    }
}
