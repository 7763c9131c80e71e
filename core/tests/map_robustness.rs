//! No input panics the map code: extreme coordinates, tiny and odd dimensions, arbitrary
//! costs, kernels and queries (the core's no-panic rule, checked with proptest).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use trackletmapper_core::costmap::{
    filter_in_place, CostTable, CostView, Costmap, GaussianKernel, SmoothScratch,
};
use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid, SurfaceGrid};
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, ScratchMut};
use trackletmapper_core::quant;

fn coord() -> impl Strategy<Value = i32> {
    prop_oneof![
        Just(i32::MIN),
        Just(i32::MAX),
        Just(i32::MAX - 3),
        Just(i32::MIN + 2),
        -20i32..20,
        any::<i32>()
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn grid_never_panics(ox in coord(), oy in coord(), ops in proptest::collection::vec(
        (coord(), coord(), any::<[u8; 4]>(), 0u8..4, any::<i16>()), 0..40),
        lo in any::<i8>(), hi in any::<i8>(), p in any::<f32>()) {
        let config = GridConfig::new(lo, hi).unwrap_or(GridConfig::DEFAULT);
        let mut g: SurfaceGrid<5, 3, 4> = SurfaceGrid::new(CellCoord::new(ox, oy), config);
        let mut other: LogOddsGrid<4, 6, 4> = LogOddsGrid::new(CellCoord::new(oy, ox), config);
        for (x, y, codes, op, z) in ops {
            let c = CellCoord::new(x, y);
            match op {
                0 => { let _ = g.fuse(c, &codes, Some(z)); let _ = other.fuse(c, &codes); }
                1 => g.roll_to(c),
                2 => g.recenter(c),
                _ => { g.merge(&SurfaceGrid::<5, 3, 4>::new(c, config)); g.semantics.merge(&other); }
            }
            let _ = g.semantics.probabilities(c);
            let _ = g.semantics.entropy(c);
            let _ = g.semantics.train_id_at(c);
            let _ = g.height.height_mm(c);
            for (cell, s) in g.semantics.observed() {
                prop_assert!(g.semantics.contains(cell));
                let pr = s.probabilities().unwrap();
                let sum: f32 = pr.iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-5);
            }
        }
        let q = quant::quantize::<4>(p);
        let _ = quant::probability::<4>(q);
        let mut costs: Costmap<5, 3> = Costmap::new(CellCoord::new(ox, oy));
        costs.fill_from_grid(&g.semantics, &CostTable::SURFACE_DEFAULT);
        let k = GaussianKernel::new(1.0, 4.0).unwrap();
        costs.smooth(&k, &mut SmoothScratch::new()).unwrap();
        prop_assert!(costs.as_slice().iter().all(|&c| c <= 254));
    }

    #[test]
    fn filter_and_plan_never_panic(w in 1usize..12, h in 1usize..12, seed in proptest::collection::vec(any::<u8>(), 144),
        sigma in prop_oneof![Just(0.0f32), Just(f32::NAN), Just(f32::INFINITY), 0.0f32..3.0, any::<f32>()],
        truncate in prop_oneof![Just(4.0f32), 0.0f32..10.0, any::<f32>()],
        ox in coord(), oy in coord(), sx in coord(), sy in coord(), gx in -2i32..14, gy in -2i32..14,
        base in 0u32..2_000_000, open_cap in 0usize..64, path_cap in 0usize..40) {
        let mut cells: Vec<u8> = seed[..w * h].to_vec();
        let mut ring = vec![0u16; 17 * w];
        let mut acc = vec![0u32; w];
        if let Ok(k) = GaussianKernel::new(sigma, truncate) {
            filter_in_place(&mut cells, w, h, &k, &mut ring, &mut acc, true).unwrap();
            let ok = cells.iter().zip(seed.iter()).all(|(&c, &s)| if s >= 253 { c == s } else { c <= 252 });
            prop_assert!(ok);
        }
        let origin = CellCoord::new(ox, oy);
        let past_i32 = i64::from(ox) + w as i64 - 1 > i64::from(i32::MAX)
            || i64::from(oy) + h as i64 - 1 > i64::from(i32::MAX);
        let Ok(view) = CostView::new(origin, w, h, &cells) else {
            prop_assert!(past_i32, "only windows past i32 coordinates are rejected");
            return Ok(());
        };
        prop_assert!(!past_i32, "a window past i32 coordinates must be rejected");
        let cfg = PlanConfig::new(base).unwrap_or(PlanConfig::DEFAULT);
        let mut g = vec![0u32; w * h];
        let mut open = vec![OpenEntry::EMPTY; open_cap];
        let mut path = vec![CellCoord::default(); path_cap];
        let start = if sx % 3 == 0 { CellCoord::new(sx, sy) } else { CellCoord::new(ox.wrapping_add(sx.rem_euclid(w as i32)), oy.wrapping_add(sy.rem_euclid(h as i32))) };
        let goal = CellCoord::new(ox.wrapping_add(gx), oy.wrapping_add(gy));
        if let Ok(out) = plan(&view, start, goal, &cfg, &mut ScratchMut::new(&mut g, &mut open), &mut path) {
            prop_assert_eq!(path[0], start);
            prop_assert_eq!(path[out.len - 1], goal);
        }
    }
}
