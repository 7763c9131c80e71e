//! The planner's open list (a ring of key blocks over an exact 4-ary heap, falling back to
//! one heap over all slots) against independent references:
//!
//! - `pathfinding::dijkstra` for the cost;
//! - a textbook lazy-deletion A* on `std::collections::BinaryHeap` ordered by `(f, cell)`
//!   for the *expansion count*: the ring must pop in exactly that order, so both expand the
//!   same cells — on maps with many equal costs (uniform, cost 0, `base` 1: many ties in
//!   `f`) and with large costs (`base` up to 10⁶, where the checked slow path runs);
//! - the same query with every open-list capacity from 0 to 8 slots per cell: either
//!   `OpenListFull` (only below one slot per cell) or exactly the same cost, path and
//!   expansion count — whichever mode (split, unsplit mid-search, heap only) ran.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use pathfinding::prelude::{dijkstra, dijkstra_all};
use trackletmapper_core::costmap::CostView;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, PlanError, ScratchMut, MAX_BASE};
use trackletmapper_core::testkit::{self, SplitMix64};

fn passable(c: u8) -> bool {
    c < 253
}

/// Maps of several kinds, tie-heavy ones included.
fn random_map(rng: &mut SplitMix64, w: usize, h: usize) -> Vec<u8> {
    let mut cells = vec![0u8; w * h];
    match rng.below(5) {
        0 => cells.iter_mut().for_each(|c| *c = rng.below(253) as u8),
        1 => cells.fill(0),
        2 => {
            let v = rng.below(253) as u8;
            cells.fill(v);
        }
        3 => cells
            .iter_mut()
            .for_each(|c| *c = [0u8, 5, 10][rng.below(3) as usize]),
        _ => {
            let mut seeds = vec![(0, 0, 0); 2 + (w * h) / 150];
            testkit::random_seeds(rng, w, h, &[5, 10, 150, 200, 0, 252], &mut seeds);
            testkit::fill_nearest_seed(&mut cells, w, &seeds);
        }
    }
    let obstacle_p = rng.unit() * 0.3;
    testkit::sprinkle(rng, &mut cells, obstacle_p, |_| 254);
    cells
}

/// Same moves, same rule (no corner cutting), same costs as the planner (u64).
fn successors(cells: &[u8], w: usize, h: usize, base: u64, i: usize) -> Vec<(usize, u64)> {
    testkit::steps(cells, (w, h), base, (i % w, i / w)).collect()
}

fn octile(base: u64, w: usize, i: usize, goal: usize) -> u64 {
    let (dx, dy) = ((i % w).abs_diff(goal % w), (i / w).abs_diff(goal / w));
    testkit::octile(base, dx as u64, dy as u64)
}

/// Textbook A* with lazy deletion on a binary heap ordered by `(f, cell)`: (cost, cells
/// expanded before the goal was popped).
fn reference_astar(
    cells: &[u8],
    w: usize,
    h: usize,
    base: u64,
    start: usize,
    goal: usize,
) -> Option<(u64, u32)> {
    let mut g = vec![u64::MAX; w * h];
    let mut closed = vec![false; w * h];
    let mut heap = BinaryHeap::new();
    g[start] = 0;
    heap.push(Reverse((octile(base, w, start, goal), start)));
    let mut expanded = 0u32;
    while let Some(Reverse((_, i))) = heap.pop() {
        if closed[i] {
            continue;
        }
        closed[i] = true;
        if i == goal {
            return Some((g[i], expanded));
        }
        expanded += 1;
        for (j, step) in successors(cells, w, h, base, i) {
            let ng = g[i] + step;
            if !closed[j] && ng < g[j] {
                g[j] = ng;
                heap.push(Reverse((ng + octile(base, w, j, goal), j)));
            }
        }
    }
    None
}

fn random_passable(rng: &mut SplitMix64, cells: &[u8]) -> usize {
    for _ in 0..1000 {
        let i = rng.below(cells.len() as u64) as usize;
        if passable(cells[i]) {
            return i;
        }
    }
    0
}

struct Run {
    result: Result<(u32, u32, Vec<CellCoord>), PlanError>,
    max_open: u32,
}

fn run(cells: &[u8], w: usize, h: usize, base: u32, s: usize, t: usize, open_cap: usize) -> Run {
    let view = CostView::new(CellCoord::new(0, 0), w, h, cells).unwrap();
    let mut g = vec![0u32; w * h];
    let mut open = vec![OpenEntry::EMPTY; open_cap];
    let mut path = vec![CellCoord::default(); w * h];
    let at = |i: usize| CellCoord::new((i % w) as i32, (i / w) as i32);
    let r = plan(
        &view,
        at(s),
        at(t),
        &PlanConfig::new(base).unwrap(),
        &mut ScratchMut::new(&mut g, &mut open),
        &mut path,
    );
    Run {
        max_open: r.as_ref().map(|o| o.max_open).unwrap_or(0),
        result: r.map(|o| (o.cost, o.expanded, path[..o.len].to_vec())),
    }
}

#[test]
fn pops_in_exact_f_then_cell_order_with_ties_and_large_costs() {
    let mut rng = SplitMix64::new(0x5155_4555_4521);
    let (mut solved, mut tie_maps, mut large) = (0, 0, 0);
    for case in 0..400 {
        let (w, h) = (1 + rng.below(96) as usize, 1 + rng.below(96) as usize);
        let cells = random_map(&mut rng, w, h);
        let base = [1u64, 1, 7, 30, 30, 1000, 100_000, u64::from(MAX_BASE)][rng.below(8) as usize];
        let (s, t) = (
            random_passable(&mut rng, &cells),
            random_passable(&mut rng, &cells),
        );
        if !passable(cells[s]) || !passable(cells[t]) {
            continue;
        }
        let ours = run(&cells, w, h, base as u32, s, t, w * h + 8).result;
        let dijkstra_cost =
            dijkstra(&s, |&i| successors(&cells, w, h, base, i), |&i| i == t).map(|(_, c)| c);
        let reference = reference_astar(&cells, w, h, base, s, t);
        assert_eq!(
            reference.map(|r| r.0),
            dijkstra_cost,
            "case {case}: reference"
        );
        match (ours, reference) {
            (Ok((cost, expanded, _)), Some((ref_cost, ref_expanded))) => {
                assert_eq!(u64::from(cost), ref_cost, "case {case} {w}x{h} base {base}");
                assert_eq!(expanded, ref_expanded, "case {case}: pop order differs");
                solved += 1;
                tie_maps += usize::from(cells.iter().all(|&c| c == cells[0] || c == 254));
                large += usize::from(base >= 1000);
            }
            (Err(PlanError::NoPath), None) => {}
            // Costs near 2^31 are refused, never wrong (the top bit of g is the closed flag,
            // f = g + h must fit u32): only if some reachable cell's distance plus one
            // step, or plus the largest h, gets there.
            (Err(PlanError::CostOverflow), _) => {
                let maxd = dijkstra_all(&s, |&i| successors(&cells, w, h, base, i))
                    .values()
                    .map(|v| v.1)
                    .max()
                    .unwrap_or(0);
                let maxh = base * 1414 * (w.max(h) as u64);
                assert!(
                    maxd + 1414 * (base + 255) >= (1 << 31) - 1 || maxd + maxh >= 1 << 32,
                    "case {case}: spurious CostOverflow"
                );
            }
            (other, r) => panic!("case {case}: {other:?} vs reference {r:?}"),
        }
    }
    println!("solved {solved}, uniform-cost {tie_maps}, base >= 1000: {large}");
    assert!(solved > 250 && tie_maps > 20 && large > 40);
}

#[test]
fn every_open_capacity_gives_the_same_search_or_open_list_full() {
    let mut rng = SplitMix64::new(77);
    let (w, h) = (48usize, 48usize);
    let n = w * h;
    let mut full = 0;
    for case in 0..40 {
        let cells = random_map(&mut rng, w, h);
        let (s, t) = (
            random_passable(&mut rng, &cells),
            random_passable(&mut rng, &cells),
        );
        if !passable(cells[s]) || !passable(cells[t]) {
            continue;
        }
        let base = [1u32, 30, 30, 500][case % 4];
        let big = run(&cells, w, h, base, s, t, 8 * n);
        // 512 = 8 regions of 64 slots: below it the open list is one heap from the start.
        for cap in [
            0,
            1,
            7,
            8,
            63,
            64,
            200,
            511,
            512,
            513,
            1000,
            1500,
            n - 1,
            n,
            n + 8,
        ] {
            let r = run(&cells, w, h, base, s, t, cap);
            match (&r.result, &big.result) {
                (Err(PlanError::OpenListFull), _) => {
                    assert!(cap < n, "case {case}: full with {cap} >= {n} slots");
                    full += 1;
                }
                (a, b) => {
                    assert_eq!(a, b, "case {case}: capacity {cap}");
                    assert!(r.max_open as usize <= cap.max(1));
                }
            }
        }
    }
    assert!(full > 0);
}

#[test]
fn start_equal_to_goal_and_tiny_maps() {
    for (w, h) in [(1usize, 1usize), (1, 2), (2, 1), (3, 3)] {
        let cells = vec![0u8; w * h];
        for cap in [1usize, 8, 600] {
            let r = run(&cells, w, h, 30, 0, 0, cap).result.unwrap();
            assert_eq!((r.0, r.1, r.2.len()), (0, 0, 1));
            let t = w * h - 1;
            let r = run(&cells, w, h, 30, 0, t, cap);
            let want = reference_astar(&cells, w, h, 30, 0, t).unwrap();
            match r.result {
                Ok((cost, expanded, _)) => assert_eq!((u64::from(cost), expanded), want),
                Err(e) => assert!(e == PlanError::OpenListFull && cap < w * h, "{e:?}"),
            }
        }
    }
    // No slots at all: the start cannot even be queued.
    assert_eq!(
        run(&[0u8; 4], 2, 2, 30, 0, 3, 0).result,
        Err(PlanError::OpenListFull)
    );
}
