//! Target `map_files`: the files maps are merged from, which a fleet's nodes hand each
//! other — `cells.bin` (`map::store`), `sums.bin` (`map::sums`) and the usage grids of
//! `annotate --rule area` (`shard.txt`, `usage.txt`) — picked by the first byte.
//!
//! Properties: no panic; errors name the file; what parses writes back to bytes that parse
//! to the same thing (a fixed point after one round); sums read back as a map of as many
//! cells and merge with themselves; a usage grid with members refuses to merge with itself
//! (a run counted twice).

use std::path::Path;

use trackletmapper::annotate::traffic::UsageGrid;
use trackletmapper::map::store;
use trackletmapper::map::sums::MapSums;

use crate::assert_names as names;

pub fn check(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    match pick % 3 {
        0 => {
            let path = Path::new("fuzz/cells.bin");
            match store::from_bytes(path, bytes) {
                Ok(map) => {
                    let once = store::to_bytes(&map);
                    let back = store::from_bytes(path, &once).expect("its own bytes parse");
                    assert_eq!(store::to_bytes(&back), once);
                }
                Err(e) => names(e, "cells.bin"),
            }
        }
        1 => {
            let path = Path::new("fuzz/sums.bin");
            match MapSums::from_bytes(path, bytes) {
                Ok(sums) => {
                    let once = sums.to_bytes();
                    let back = MapSums::from_bytes(path, &once).expect("its own bytes parse");
                    assert_eq!(back, sums);
                    // The map it reads back as has its bounds and one cell per sum.
                    let map = sums.to_map();
                    assert_eq!(map.observed_count(), sums.len());
                    let mut twice = sums.clone();
                    twice.merge(&sums).expect("same cell size and bounds");
                    assert_eq!(twice.len(), sums.len());
                }
                Err(e) => names(e, "sums.bin"),
            }
        }
        _ => {
            let path = Path::new("fuzz/usage.txt");
            let text = String::from_utf8_lossy(bytes);
            match UsageGrid::parse(path, &text) {
                Ok(grid) => {
                    let back =
                        UsageGrid::parse(path, &grid.to_text()).expect("its own text parses");
                    assert_eq!(back, grid);
                    if !grid.members().is_empty() {
                        assert!(grid.clone().merge(&grid).is_err(), "a run counted twice");
                    }
                }
                Err(e) => names(e, "usage.txt"),
            }
        }
    }
}
