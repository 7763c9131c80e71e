//! # Map files: the fused cells on disk
//!
//! A map (or a per-recording shard) is stored as its observed cells only — a sparse list
//! is independent of the in-memory tile size and small (16 bytes per cell; the default
//! world's map is ~3 MB). Layout (little endian, docs/FORMAT.md "Map directory"):
//!
//! ```text
//! magic     8 bytes  "TMCELLS1"
//! classes   u32      K (4)
//! cell_size f64      metres
//! clamp     i8, i8   evidence bounds (1/16 nat) the cells were fused with
//! count     u64      number of cell records
//! records   count × { x i32, y i32, evidence [i8; K], obs_count u8,
//!                     height_mm i16, height_count u8 }
//! ```
//!
//! Records are in [`TiledMap::observed`] order, so writing the same map twice gives the
//! same bytes. Files are written atomically.

use std::path::Path;

use trackletmapper_core::classes::NUM_CLASSES;
use trackletmapper_core::grid::{CellCoord, CellState, GridConfig};

use super::tiles::{MapCell, TiledMap};
use super::MapError;

const MAGIC: &[u8; 8] = b"TMCELLS1";
const HEADER: usize = 8 + 4 + 8 + 2 + 8;
const RECORD: usize = 4 + 4 + NUM_CLASSES + 1 + 2 + 1;

/// The bytes of `map` in the cell-file format.
pub fn to_bytes(map: &TiledMap) -> Vec<u8> {
    let cells: Vec<MapCell> = map.observed().collect();
    let mut out = Vec::with_capacity(HEADER + RECORD * cells.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(NUM_CLASSES as u32).to_le_bytes());
    out.extend_from_slice(&map.cell_size().to_le_bytes());
    out.extend_from_slice(&map.config().clamp_min().to_le_bytes());
    out.extend_from_slice(&map.config().clamp_max().to_le_bytes());
    out.extend_from_slice(&(cells.len() as u64).to_le_bytes());
    for c in &cells {
        out.extend_from_slice(&c.cell.x.to_le_bytes());
        out.extend_from_slice(&c.cell.y.to_le_bytes());
        for e in c.state.evidence {
            out.extend_from_slice(&e.to_le_bytes());
        }
        out.push(c.state.count);
        let (z, n) = c.height.unwrap_or((0, 0));
        out.extend_from_slice(&z.to_le_bytes());
        out.push(n);
    }
    out
}

/// Writes `map` to `path` atomically.
pub fn write(path: &Path, map: &TiledMap) -> Result<(), MapError> {
    crate::fsutil::write_bytes_atomic(path, &to_bytes(map))?;
    Ok(())
}

/// Reads a cell file.
pub fn read(path: &Path) -> Result<TiledMap, MapError> {
    let bytes =
        std::fs::read(path).map_err(|e| MapError::invalid(path, format!("cannot read: {e}")))?;
    from_bytes(path, &bytes)
}

fn take<const N: usize>(bytes: &[u8], at: &mut usize) -> Option<[u8; N]> {
    let s = bytes.get(*at..*at + N)?;
    *at += N;
    s.try_into().ok()
}

/// Parses the cell-file format (`path` names the file in errors).
pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<TiledMap, MapError> {
    let bad = |what: String| MapError::invalid(path, what);
    let mut at = 0usize;
    if take::<8>(bytes, &mut at).as_ref() != Some(MAGIC) {
        return Err(bad(
            "not a TrackletMapper cell file (expected magic \"TMCELLS1\")".into(),
        ));
    }
    let header = (|| {
        let k = u32::from_le_bytes(take::<4>(bytes, &mut at)?);
        let cell_size = f64::from_le_bytes(take::<8>(bytes, &mut at)?);
        let lo = i8::from_le_bytes(take::<1>(bytes, &mut at)?);
        let hi = i8::from_le_bytes(take::<1>(bytes, &mut at)?);
        let n = u64::from_le_bytes(take::<8>(bytes, &mut at)?);
        Some((k, cell_size, lo, hi, n))
    })();
    let Some((k, cell_size, lo, hi, n)) = header else {
        return Err(bad(format!(
            "header truncated ({} bytes, expected {HEADER})",
            bytes.len()
        )));
    };
    if k as usize != NUM_CLASSES {
        return Err(bad(format!(
            "field classes: expected {NUM_CLASSES}, found {k}"
        )));
    }
    if !(cell_size.is_finite() && cell_size > 0.0) {
        return Err(bad(format!(
            "field cell_size: expected a positive number, found {cell_size}"
        )));
    }
    let config = GridConfig::new(lo, hi).map_err(|_| {
        bad(format!(
            "field clamp: expected min <= 0 <= max, found {lo}, {hi}"
        ))
    })?;
    let expected = (n as u128) * RECORD as u128 + HEADER as u128;
    if expected != bytes.len() as u128 {
        return Err(bad(format!(
            "{n} cell records need {expected} bytes, the file has {}",
            bytes.len()
        )));
    }
    let mut map = TiledMap::new(cell_size, config);
    for _ in 0..n {
        let rec = take::<RECORD>(bytes, &mut at).ok_or_else(|| bad("truncated record".into()))?;
        let x = i32::from_le_bytes([rec[0], rec[1], rec[2], rec[3]]);
        let y = i32::from_le_bytes([rec[4], rec[5], rec[6], rec[7]]);
        let mut evidence = [0i8; NUM_CLASSES];
        for (e, b) in evidence.iter_mut().zip(&rec[8..8 + NUM_CLASSES]) {
            *e = *b as i8;
        }
        let r = &rec[8 + NUM_CLASSES..];
        let count = r[0];
        let z = i16::from_le_bytes([r[1], r[2]]);
        let zn = r[3];
        map.restore(&MapCell {
            cell: CellCoord::new(x, y),
            state: CellState { evidence, count },
            height: (zn > 0).then_some((z, zn)),
        });
    }
    Ok(map)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::map::observe::CellSample;

    #[test]
    fn round_trip_and_bad_files() {
        let mut m = TiledMap::new(0.2, GridConfig::new(-80, 90).unwrap());
        for i in 0..300 {
            m.fuse(&CellSample {
                cell: CellCoord::new(i % 77 - 30, i / 11 - 5),
                probabilities: [0.1, 0.2, 0.3, 0.4],
                height_m: 0.001 * i as f64,
                pixels: 3,
            });
        }
        let bytes = to_bytes(&m);
        let p = Path::new("cells.bin");
        let back = from_bytes(p, &bytes).unwrap();
        assert!(back.observed().eq(m.observed()));
        assert_eq!(to_bytes(&back), bytes);

        let e = from_bytes(p, b"NOTCELLS").unwrap_err().to_string();
        assert!(e.contains("cells.bin") && e.contains("magic"), "{e}");
        let e = from_bytes(p, &bytes[..bytes.len() - 3])
            .unwrap_err()
            .to_string();
        assert!(e.contains("need"), "{e}");
        let mut other_k = bytes.clone();
        other_k[8] = 19;
        let e = from_bytes(p, &other_k).unwrap_err().to_string();
        assert!(e.contains("classes"), "{e}");
    }
}
