//! Regression tests for core bugs found by fuzzing (`fuzz/`).
use trackletmapper_core::costmap::CostView;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, PlanError, ScratchMut};

/// Found by the `plan` fuzz target: a 19 × 13 costmap at origin (2147483634, −32) extends
/// past `i32::MAX` in x. `CostView::new` accepts it, and A* returns a path whose cells wrap
/// from x = 2147483647 to x = −2147483648 (`CostView::global` uses `wrapping_add`): the path
/// leaves the map. Fixed in a5b3e61: such a window is rejected (`CostView::new` →
/// `BadDimensions`); a planner that never steps past `i32::MAX` would pass too.
#[test]
fn costmap_window_past_i32_max_never_yields_wrapped_path_cells() {
    let (w, h) = (19usize, 13usize);
    let origin = CellCoord::new(i32::MAX - 13, -32); // local x = 13 is i32::MAX
                                                     // A lethal wall across row 6 except at local x >= 15: the only way from the start to
                                                     // the goal (both inside i32) runs through the cells past i32::MAX.
    let mut cells = vec![0u8; w * h];
    for x in 0..15 {
        cells[6 * w + x] = 254;
    }
    let Ok(view) = CostView::new(origin, w, h, &cells) else {
        return; // rejecting the window is a fix
    };
    let start = CellCoord::new(i32::MAX, -32);
    let goal = CellCoord::new(i32::MAX, -20);
    let mut g = vec![0u32; w * h];
    let mut open = vec![OpenEntry::EMPTY; w * h + 8];
    let mut path = vec![CellCoord::default(); w * h];
    let mut scratch = ScratchMut::new(&mut g, &mut open);
    match plan(
        &view,
        start,
        goal,
        &PlanConfig::DEFAULT,
        &mut scratch,
        &mut path,
    ) {
        Ok(out) => {
            for c in &path[..out.len] {
                assert!(
                    view.local(*c).is_some(),
                    "path cell {c:?} is not in the map"
                );
            }
        }
        Err(PlanError::NoPath) => {} // a fix: cells past i32::MAX do not exist
        Err(e) => panic!("unexpected {e:?}"),
    }
}
