//! Static RAM of the default coprocessor map (128 × 128 cells, 4 classes, 0.2 m cells):
//! map + costmap + smoothing scratch + planner scratch + path buffer + link buffers.
//! Run with `--nocapture` to see the table (recorded in docs/BENCHMARKS.md).

use core::mem::size_of;
use trackletmapper_core::costmap::{Costmap, SmoothScratch};
use trackletmapper_core::grid::{CellCoord, LogOddsGrid};
use trackletmapper_core::plan::{PlanScratch, DEFAULT_OPEN_CAPACITY};

const W: usize = 128;
const H: usize = 128;
const K: usize = 4;
const PATH_CELLS: usize = 512;
/// Estimate for the wire helper's link buffers (one RX frame + one TX frame of 1 KiB).
const LINK_BUFFERS: usize = 2 * 1024;

#[test]
fn default_coprocessor_static_state_fits_the_budget() {
    let rows = [
        (
            "LogOddsGrid<128,128,4> (i8 evidence + u8 counts)",
            size_of::<LogOddsGrid<W, H, K>>(),
        ),
        ("Costmap<128,128> (u8)", size_of::<Costmap<W, H>>()),
        (
            "SmoothScratch<128> (17-row u16 ring + u32 row)",
            size_of::<SmoothScratch<W>>(),
        ),
        (
            "PlanScratch<16384,2048> (u32 g + open-list slots)",
            size_of::<PlanScratch<{ W * H }, DEFAULT_OPEN_CAPACITY>>(),
        ),
        (
            "path buffer [CellCoord; 512]",
            size_of::<[CellCoord; PATH_CELLS]>(),
        ),
        ("link buffers (estimate, 2 x 1 KiB)", LINK_BUFFERS),
    ];
    let total: usize = rows.iter().map(|r| r.1).sum();
    println!("| structure | bytes | KiB |\n|---|---:|---:|");
    for (name, bytes) in rows {
        println!("| {name} | {bytes} | {:.2} |", bytes as f64 / 1024.0);
    }
    println!(
        "| **total** | **{total}** | **{:.2}** |",
        total as f64 / 1024.0
    );
    assert_eq!(size_of::<LogOddsGrid<W, H, K>>() / 1024, 80);
    assert!(total <= 256 * 1024, "hard budget exceeded: {total}");
    assert!(total <= 192 * 1024, "stretch budget exceeded: {total}");
}

/// `GridConfig` stores offsets from the default bounds (so the default grid is all zero
/// bits and a firmware `static` lands in `.bss`); the offsets must round-trip every bound.
#[test]
fn grid_config_offsets_round_trip() {
    use trackletmapper_core::grid::GridConfig;
    let grid: Box<LogOddsGrid<8, 8, K>> =
        Box::new(LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT));
    assert!(grid
        .cells()
        .all(|(_, s)| s.count == 0 && s.evidence == [0; K]));
    assert_eq!(GridConfig::DEFAULT, GridConfig::new(-96, 96).unwrap());
    assert_eq!(GridConfig::DEFAULT.clamp_min(), -96);
    assert_eq!(GridConfig::new(-128, 127).unwrap().clamp_max(), 127);
    assert_eq!(GridConfig::new(-128, 127).unwrap().clamp_min(), -128);
    assert_eq!(GridConfig::new(0, 0).unwrap().clamp_max(), 0);
    for lo in -128i8..=0 {
        for hi in 0i8..=127 {
            let c = GridConfig::new(lo, hi).unwrap();
            assert_eq!((c.clamp_min(), c.clamp_max()), (lo, hi));
        }
    }
}
