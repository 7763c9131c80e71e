//! A digest of map state, so the host can prove the coprocessor's map equals its own
//! without reading 16 k cells back over a slow link.
//!
//! The digest of a region is the CRC-32/ISO-HDLC ([`super::framing::CRC32`]) over the
//! cells of `region ∩ window`, row-major (y outer, x inner, increasing), each contributing
//! `K + 1` bytes: its evidence per class as two's-complement bytes, then its observation
//! count. Cells of the region outside the window are skipped (so the work is bounded by
//! the window size, whatever region is asked), and the number of cells hashed is returned
//! with the number of observed cells; two grids with the same window and the same cell
//! states give the same digest, and any difference in a single cell changes it (CRC-32
//! detects every burst of ≤ 32 bits).

use crate::grid::{CellCoord, LogOddsGrid};

use super::framing::CRC32;
use super::messages::Region;

/// Result of [`region_digest`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RegionDigest {
    pub crc: u32,
    /// Cells hashed (region ∩ window).
    pub cells: u32,
    /// Of those, cells with at least one observation.
    pub observed: u32,
}

/// The window of `grid` intersected with `region`, as `[x0, x1) × [y0, y1)` in i64.
fn clip<const W: usize, const H: usize, const K: usize>(
    grid: &LogOddsGrid<W, H, K>,
    region: &Region,
) -> (i64, i64, i64, i64) {
    let o = grid.origin();
    let wx0 = i64::from(o.x);
    let wy0 = i64::from(o.y);
    let wx1 = wx0 + W as i64;
    let wy1 = wy0 + H as i64;
    let rx0 = i64::from(region.x0);
    let ry0 = i64::from(region.y0);
    let rx1 = rx0 + i64::from(region.w);
    let ry1 = ry0 + i64::from(region.h);
    (rx0.max(wx0), rx1.min(wx1), ry0.max(wy0), ry1.min(wy1))
}

/// Digest of the cells of `region` that lie in the window of `grid`.
pub fn region_digest<const W: usize, const H: usize, const K: usize>(
    grid: &LogOddsGrid<W, H, K>,
    region: &Region,
) -> RegionDigest {
    let (x0, x1, y0, y1) = clip(grid, region);
    let mut digest = CRC32.digest();
    let mut cells = 0u32;
    let mut observed = 0u32;
    let mut y = y0;
    while y < y1 {
        let mut x = x0;
        while x < x1 {
            // x, y lie inside the window, hence inside i32.
            if let (Ok(cx), Ok(cy)) = (i32::try_from(x), i32::try_from(y)) {
                if let Ok(state) = grid.cell(CellCoord::new(cx, cy)) {
                    for e in state.evidence {
                        digest.update(&e.to_le_bytes());
                    }
                    digest.update(&[state.count]);
                    cells = cells.saturating_add(1);
                    if state.count > 0 {
                        observed = observed.saturating_add(1);
                    }
                }
            }
            x += 1;
        }
        y += 1;
    }
    RegionDigest {
        crc: digest.finalize(),
        cells,
        observed,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::grid::GridConfig;

    #[test]
    fn digest_sees_single_cell_changes_and_clips() {
        let mut a: LogOddsGrid<8, 8, 4> =
            LogOddsGrid::new(CellCoord::new(-4, -4), GridConfig::DEFAULT);
        let b = a.clone();
        let all = Region {
            x0: -100,
            y0: -100,
            w: 1000,
            h: 1000,
        };
        let da = region_digest(&a, &all);
        assert_eq!(da, region_digest(&b, &all));
        assert_eq!(da.cells, 64);
        assert_eq!(da.observed, 0);
        a.fuse(CellCoord::new(3, 3), &[128, 129, 128, 128]).unwrap();
        let da2 = region_digest(&a, &all);
        assert_ne!(da2.crc, da.crc);
        assert_eq!(da2.observed, 1);
        let part = Region {
            x0: 0,
            y0: 0,
            w: 2,
            h: 2,
        };
        assert_eq!(region_digest(&a, &part).cells, 4);
        let outside = Region {
            x0: 100,
            y0: 0,
            w: 2,
            h: 2,
        };
        assert_eq!(region_digest(&a, &outside).cells, 0);
    }
}
