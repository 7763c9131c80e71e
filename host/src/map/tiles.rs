//! # The global map: fixed core grids as tiles, created as the robot moves
//!
//! A city-sized map does not fit one fixed window, and the coprocessor's rolling window
//! forgets what it leaves. The host therefore keeps a sparse set of **tiles**, each the
//! core's [`SurfaceGrid`] (log-odds semantics + ground height, the code the coprocessor
//! runs) over a fixed, never-moving `TILE_CELLS × TILE_CELLS` window at a multiple of
//! the tile size in global cell coordinates. A tile is created when the first observation
//! falls into it; cell `c` lives in tile `floor(c / TILE_CELLS)`. Tiles sit in a
//! `BTreeMap`, so iteration (exports, files, merges) is in a fixed order.
//!
//! Fusion order: observations are fused in the order given (frames in time order, cells
//! in (y, x) order within a frame). Clamping makes log-odds fusion order-dependent, so a
//! map of several recordings is defined as the **exact merge** of one map per recording
//! ([`super::sums`], the core's `CellSum`: bounds applied once, to the sum), which does
//! not depend on the order or grouping: shards built on other machines merge to exactly
//! the same map. [`TiledMap::merge`] is the grid's clamped `d = d_a + d_b`.

use std::collections::BTreeMap;

use trackletmapper_core::classes::NUM_CLASSES;
use trackletmapper_core::grid::{CellCoord, CellState, GridConfig, SurfaceGrid};

use super::observe::CellSample;

/// Cells per tile side (64 × 0.2 m = 12.8 m).
pub const TILE_CELLS: usize = 64;

/// One tile: the core's semantic + height grid.
pub type Tile = SurfaceGrid<TILE_CELLS, TILE_CELLS, NUM_CLASSES>;

/// The state of one observed map cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapCell {
    pub cell: CellCoord,
    pub state: CellState<NUM_CLASSES>,
    /// Mean ground height (mm) and its sample count; `None` when no height was fused.
    pub height: Option<(i16, u8)>,
}

/// Why two maps cannot be combined.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TileError {
    #[error("cell size {theirs} m does not match this map's {ours} m")]
    CellSize { ours: f64, theirs: f64 },
    #[error("clamp bounds {theirs:?} do not match this map's {ours:?}")]
    Clamp { ours: (i8, i8), theirs: (i8, i8) },
}

/// A sparse, tiled global map (module doc).
#[derive(Clone)]
pub struct TiledMap {
    cell_size: f64,
    config: GridConfig,
    tiles: BTreeMap<(i32, i32), Box<Tile>>,
}

impl std::fmt::Debug for TiledMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TiledMap")
            .field("cell_size", &self.cell_size)
            .field("tiles", &self.tiles.len())
            .finish()
    }
}

fn tile_key(c: CellCoord) -> (i32, i32) {
    let t = TILE_CELLS as i32;
    (c.x.div_euclid(t), c.y.div_euclid(t))
}

impl TiledMap {
    pub fn new(cell_size: f64, config: GridConfig) -> TiledMap {
        TiledMap {
            cell_size,
            config,
            tiles: BTreeMap::new(),
        }
    }

    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    pub fn config(&self) -> GridConfig {
        self.config
    }

    pub fn tile_count(&self) -> usize {
        self.tiles.len()
    }

    fn tile_mut(&mut self, c: CellCoord) -> &mut Tile {
        let (tx, ty) = tile_key(c);
        let config = self.config;
        self.tiles.entry((tx, ty)).or_insert_with(|| {
            let t = TILE_CELLS as i32;
            Box::new(Tile::new(CellCoord::new(tx * t, ty * t), config))
        })
    }

    /// Fuses one cell sample (its class codes and its ground height).
    pub fn fuse(&mut self, sample: &CellSample) {
        self.fuse_codes(sample.cell, &sample.codes(), Some(sample.height_mm()));
    }

    /// Fuses one observation given as wire codes (and optionally a height sample).
    pub fn fuse_codes(
        &mut self,
        cell: CellCoord,
        codes: &[u8; NUM_CLASSES],
        height_mm: Option<i16>,
    ) {
        // The tile is chosen to contain the cell, so this cannot fail.
        let _ = self.tile_mut(cell).fuse(cell, codes, height_mm);
    }

    /// Fuses a frame's samples in order.
    pub fn fuse_all<'a>(&mut self, samples: impl IntoIterator<Item = &'a CellSample>) {
        for s in samples {
            self.fuse(s);
        }
    }

    /// Sets a cell's stored state (loading a saved map).
    pub fn restore(&mut self, cell: &MapCell) {
        let tile = self.tile_mut(cell.cell);
        let _ = tile.semantics.set_cell(cell.cell, &cell.state);
        let (z, n) = cell.height.unwrap_or((0, 0));
        let _ = tile.height.set(cell.cell, z, n);
    }

    /// Adds `other`'s evidence to this map (the core's merge, tile by tile).
    pub fn merge(&mut self, other: &TiledMap) -> Result<(), TileError> {
        if other.cell_size != self.cell_size {
            return Err(TileError::CellSize {
                ours: self.cell_size,
                theirs: other.cell_size,
            });
        }
        let (a, b) = (self.config, other.config);
        if a != b {
            return Err(TileError::Clamp {
                ours: (a.clamp_min(), a.clamp_max()),
                theirs: (b.clamp_min(), b.clamp_max()),
            });
        }
        for (key, tile) in &other.tiles {
            match self.tiles.get_mut(key) {
                Some(mine) => {
                    mine.merge(tile);
                }
                None => {
                    self.tiles.insert(*key, tile.clone());
                }
            }
        }
        Ok(())
    }

    /// The state of a cell, `None` when unobserved.
    pub fn cell(&self, c: CellCoord) -> Option<MapCell> {
        let tile = self.tiles.get(&tile_key(c))?;
        let state = tile.semantics.cell(c).ok()?;
        if state.count == 0 {
            return None;
        }
        let height = match (tile.height.height_mm(c), tile.height.count(c)) {
            (Ok(Some(z)), Ok(n)) => Some((z, n)),
            _ => None,
        };
        Some(MapCell {
            cell: c,
            state,
            height,
        })
    }

    /// Every observed cell: tiles in key order `(tx, ty)`, within a tile by (y, x).
    pub fn observed(&self) -> impl Iterator<Item = MapCell> + '_ {
        self.tiles.values().flat_map(move |tile| {
            let o = tile.semantics.origin();
            (0..TILE_CELLS as i32).flat_map(move |dy| {
                (0..TILE_CELLS as i32)
                    .filter_map(move |dx| self.cell(CellCoord::new(o.x + dx, o.y + dy)))
            })
        })
    }

    /// Number of observed cells.
    pub fn observed_count(&self) -> usize {
        self.tiles
            .values()
            .map(|t| t.semantics.observed().count())
            .sum()
    }

    /// The smallest cell window `(min, max)` (inclusive) holding every observed cell.
    pub fn bounds(&self) -> Option<(CellCoord, CellCoord)> {
        let mut b: Option<(CellCoord, CellCoord)> = None;
        for tile in self.tiles.values() {
            for (c, _) in tile.semantics.observed() {
                b = Some(match b {
                    None => (c, c),
                    Some((lo, hi)) => (
                        CellCoord::new(lo.x.min(c.x), lo.y.min(c.y)),
                        CellCoord::new(hi.x.max(c.x), hi.y.max(c.y)),
                    ),
                });
            }
        }
        b
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn sample(x: i32, y: i32, p: [f32; 4], z: f64) -> CellSample {
        CellSample {
            cell: CellCoord::new(x, y),
            probabilities: p,
            height_m: z,
            pixels: 1,
        }
    }

    #[test]
    fn tiles_are_created_on_demand_across_negative_coordinates() {
        let mut m = TiledMap::new(0.2, GridConfig::DEFAULT);
        m.fuse(&sample(-1, -1, [0.1, 0.1, 0.7, 0.1], 0.12));
        m.fuse(&sample(64, 0, [0.1, 0.7, 0.1, 0.1], -0.5));
        m.fuse(&sample(63, 0, [0.1, 0.7, 0.1, 0.1], 0.0));
        assert_eq!(m.tile_count(), 3);
        assert_eq!(m.observed_count(), 3);
        let c = m.cell(CellCoord::new(-1, -1)).unwrap();
        assert_eq!(c.state.class(), Some(2));
        assert_eq!(c.height, Some((120, 1)));
        assert_eq!(m.cell(CellCoord::new(0, 0)), None);
        assert_eq!(
            m.bounds(),
            Some((CellCoord::new(-1, -1), CellCoord::new(64, 0)))
        );
    }

    #[test]
    fn merge_of_shards_equals_the_core_merge_and_restore_round_trips() {
        let mut a = TiledMap::new(0.2, GridConfig::DEFAULT);
        let mut b = TiledMap::new(0.2, GridConfig::DEFAULT);
        for i in 0..200 {
            let p = [0.05, 0.15, 0.7, 0.1];
            a.fuse(&sample(i % 90 - 20, i / 7, p, 0.01 * i as f64));
            b.fuse(&sample(i % 50, i / 9 - 3, [0.6, 0.2, 0.1, 0.1], 0.0));
        }
        let mut ab = a.clone();
        ab.merge(&b).unwrap();
        // Cell by cell: the core's rule d = clamp(d_a + d_b), counts add.
        for c in ab.observed() {
            let ea = a.cell(c.cell).map(|x| x.state.evidence).unwrap_or([0; 4]);
            let eb = b.cell(c.cell).map(|x| x.state.evidence).unwrap_or([0; 4]);
            for k in 0..4 {
                let want = (i16::from(ea[k]) + i16::from(eb[k])).clamp(-96, 96) as i8;
                assert_eq!(c.state.evidence[k], want);
            }
        }
        let mut restored = TiledMap::new(0.2, GridConfig::DEFAULT);
        for c in ab.observed() {
            restored.restore(&c);
        }
        assert!(restored.observed().eq(ab.observed()));
        let other = TiledMap::new(0.4, GridConfig::DEFAULT);
        assert!(matches!(ab.merge(&other), Err(TileError::CellSize { .. })));
    }
}
