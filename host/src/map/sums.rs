//! # Exact shard sums: the map's merge, associative and commutative
//!
//! A map of several recordings is the merge of one shard per recording. The core's
//! [`CellSum`] sums the shards' evidence and height samples exactly and applies the
//! grid's bounds once, when read back, so shards reduce to the same map whatever the
//! order or the grouping — one `map` over all recordings, or per-recording maps reduced
//! by any tree of `merge-maps` on any number of machines (the fleet driver). Every map
//! directory keeps its sums (`sums.bin`) beside its cells, so a map can be merged again
//! without losing what the bounds cut off.
//!
//! File layout (little endian, docs/FORMAT.md "Map directory"):
//!
//! ```text
//! magic     8 bytes  "TMSUMS01"
//! classes   u32      K (4)
//! cell_size f64      metres
//! clamp     i8, i8   the bounds the shards were fused with (and the sum is read with)
//! count     u64      number of cell records
//! records   count × { x i32, y i32, evidence [i64; K], obs_count u64,
//!                     height_sum_mm i64, height_count u64 }
//! ```
//!
//! Records are in (y, x) order, so equal sums are equal bytes. Files are written
//! atomically.

use std::collections::BTreeMap;
use std::path::Path;

use trackletmapper_core::classes::NUM_CLASSES;
use trackletmapper_core::grid::{CellCoord, CellSum, GridConfig};

use super::tiles::{MapCell, TileError, TiledMap};
use super::MapError;

const MAGIC: &[u8; 8] = b"TMSUMS01";
const HEADER: usize = 8 + 4 + 8 + 2 + 8;
const RECORD: usize = 4 + 4 + 8 * NUM_CLASSES + 8 + 8 + 8;

/// The exact sums of a map's shards, per observed cell.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSums {
    cell_size: f64,
    config: GridConfig,
    /// Key `(y, x)`.
    cells: BTreeMap<(i32, i32), CellSum<NUM_CLASSES>>,
}

impl MapSums {
    pub fn new(cell_size: f64, config: GridConfig) -> MapSums {
        MapSums {
            cell_size,
            config,
            cells: BTreeMap::new(),
        }
    }

    /// One shard: its observed cells.
    pub fn of_shard(shard: &TiledMap) -> MapSums {
        let mut sums = MapSums::new(shard.cell_size(), shard.config());
        for c in shard.observed() {
            sums.cells
                .insert((c.cell.y, c.cell.x), CellSum::of_cell(&c.state, c.height));
        }
        sums
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Adds `other`'s shards (errors on another cell size or other bounds).
    pub fn merge(&mut self, other: &MapSums) -> Result<(), TileError> {
        if other.cell_size != self.cell_size {
            return Err(TileError::CellSize {
                ours: self.cell_size,
                theirs: other.cell_size,
            });
        }
        if other.config != self.config {
            let b = |c: GridConfig| (c.clamp_min(), c.clamp_max());
            return Err(TileError::Clamp {
                ours: b(self.config),
                theirs: b(other.config),
            });
        }
        for (k, s) in &other.cells {
            self.cells.entry(*k).or_default().merge(s);
        }
        Ok(())
    }

    /// The map the sums read back as: every cell's [`CellSum::state`] and height.
    pub fn to_map(&self) -> TiledMap {
        let mut map = TiledMap::new(self.cell_size, self.config);
        for (&(y, x), s) in &self.cells {
            map.restore(&MapCell {
                cell: CellCoord::new(x, y),
                state: s.state(&self.config),
                height: s.height(),
            });
        }
        map
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER + RECORD * self.cells.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(NUM_CLASSES as u32).to_le_bytes());
        out.extend_from_slice(&self.cell_size.to_le_bytes());
        out.extend_from_slice(&self.config.clamp_min().to_le_bytes());
        out.extend_from_slice(&self.config.clamp_max().to_le_bytes());
        out.extend_from_slice(&(self.cells.len() as u64).to_le_bytes());
        for (&(y, x), s) in &self.cells {
            out.extend_from_slice(&x.to_le_bytes());
            out.extend_from_slice(&y.to_le_bytes());
            for e in s.evidence {
                out.extend_from_slice(&e.to_le_bytes());
            }
            out.extend_from_slice(&s.count.to_le_bytes());
            out.extend_from_slice(&s.height_sum_mm.to_le_bytes());
            out.extend_from_slice(&s.height_count.to_le_bytes());
        }
        out
    }

    /// Parses the format (`path` names the file in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<MapSums, MapError> {
        let bad = |what: String| MapError::invalid(path, what);
        let word = |at: usize| -> [u8; 8] {
            let mut w = [0u8; 8];
            if let Some(s) = bytes.get(at..at + 8) {
                w.copy_from_slice(s);
            }
            w
        };
        if bytes.len() < HEADER {
            return Err(bad(format!(
                "header truncated ({} bytes, expected {HEADER})",
                bytes.len()
            )));
        }
        if &bytes[..8] != MAGIC {
            return Err(bad(
                "not a TrackletMapper sums file (expected magic \"TMSUMS01\")".into(),
            ));
        }
        let k = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if k as usize != NUM_CLASSES {
            return Err(bad(format!(
                "field classes: expected {NUM_CLASSES}, found {k}"
            )));
        }
        let cell_size = f64::from_le_bytes(word(12));
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(bad(format!(
                "field cell_size: expected a positive number, found {cell_size}"
            )));
        }
        let (lo, hi) = (bytes[20] as i8, bytes[21] as i8);
        let config = GridConfig::new(lo, hi).map_err(|_| {
            bad(format!(
                "field clamp: expected min <= 0 <= max, found {lo}, {hi}"
            ))
        })?;
        let n = u64::from_le_bytes(word(22));
        let expected = u128::from(n) * RECORD as u128 + HEADER as u128;
        if expected != bytes.len() as u128 {
            return Err(bad(format!(
                "{n} cell records need {expected} bytes, the file has {}",
                bytes.len()
            )));
        }
        let mut sums = MapSums::new(cell_size, config);
        for r in bytes[HEADER..].chunks_exact(RECORD) {
            let x = i32::from_le_bytes([r[0], r[1], r[2], r[3]]);
            let y = i32::from_le_bytes([r[4], r[5], r[6], r[7]]);
            let at = |i: usize| {
                let mut w = [0u8; 8];
                w.copy_from_slice(&r[8 + 8 * i..16 + 8 * i]);
                w
            };
            let mut s = CellSum::<NUM_CLASSES>::default();
            for (k, e) in s.evidence.iter_mut().enumerate() {
                *e = i64::from_le_bytes(at(k));
            }
            s.count = u64::from_le_bytes(at(NUM_CLASSES));
            s.height_sum_mm = i64::from_le_bytes(at(NUM_CLASSES + 1));
            s.height_count = u64::from_le_bytes(at(NUM_CLASSES + 2));
            if s.count == 0 {
                return Err(bad(format!(
                    "cell ({x}, {y}): field obs_count: expected at least 1 observation, found 0"
                )));
            }
            if sums.cells.insert((y, x), s).is_some() {
                return Err(bad(format!("cell ({x}, {y}) is listed twice")));
            }
        }
        Ok(sums)
    }

    pub fn write(&self, path: &Path) -> Result<(), MapError> {
        crate::fsutil::write_bytes_atomic(path, &self.to_bytes())?;
        Ok(())
    }

    pub fn read(path: &Path) -> Result<MapSums, MapError> {
        let bytes = std::fs::read(path)
            .map_err(|e| MapError::invalid(path, format!("cannot read: {e}")))?;
        MapSums::from_bytes(path, &bytes)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::map::observe::CellSample;

    fn shard(seed: i32) -> TiledMap {
        let mut m = TiledMap::new(0.2, GridConfig::DEFAULT);
        for i in 0..400 {
            let p = ((i * 7 + seed * 13) % 10) as f32 / 10.0;
            m.fuse(&CellSample {
                cell: CellCoord::new((i * seed) % 90 - 40, i / 9 - 20),
                probabilities: [0.9 - p * 0.8, 0.05, 0.05 + p * 0.8, 0.0],
                height_m: 0.002 * f64::from(i + seed),
                pixels: 5,
            });
        }
        m
    }

    #[test]
    fn one_shard_reads_back_unchanged_and_files_round_trip() {
        let m = shard(3);
        let sums = MapSums::of_shard(&m);
        assert!(sums.to_map().observed().eq(m.observed()));
        let p = Path::new("sums.bin");
        let bytes = sums.to_bytes();
        assert_eq!(MapSums::from_bytes(p, &bytes).unwrap(), sums);
        let e = MapSums::from_bytes(p, &bytes[..bytes.len() - 1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("sums.bin") && e.contains("need"), "{e}");
        let e = MapSums::from_bytes(p, b"TMCELLS1xxxxxxxxxxxxxxxxxxxxxx")
            .unwrap_err()
            .to_string();
        assert!(e.contains("magic"), "{e}");
    }

    #[test]
    fn shards_merge_to_the_same_bytes_in_any_order_and_grouping() {
        let shards: Vec<MapSums> = (1..=5).map(|s| MapSums::of_shard(&shard(s))).collect();
        let fold = |order: &[usize]| {
            let mut acc = MapSums::new(0.2, GridConfig::DEFAULT);
            for &i in order {
                acc.merge(&shards[i]).unwrap();
            }
            acc
        };
        let reference = fold(&[0, 1, 2, 3, 4]);
        assert_eq!(fold(&[4, 2, 0, 3, 1]).to_bytes(), reference.to_bytes());
        let (mut left, right) = (fold(&[3, 0]), fold(&[1, 4, 2]));
        left.merge(&right).unwrap();
        assert_eq!(left.to_bytes(), reference.to_bytes());
        assert_eq!(
            store_bytes(&left.to_map()),
            store_bytes(&reference.to_map())
        );
        let other = MapSums::new(0.5, GridConfig::DEFAULT);
        assert!(left.merge(&other).is_err());
    }

    fn store_bytes(m: &TiledMap) -> Vec<u8> {
        crate::map::store::to_bytes(m)
    }
}
