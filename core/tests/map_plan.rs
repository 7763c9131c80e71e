//! A* optimality against `pathfinding::dijkstra` on random costmaps (up to 256 × 256).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use pathfinding::prelude::dijkstra;
use trackletmapper_core::costmap::CostView;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, PlanError, ScratchMut};
use trackletmapper_core::testkit::{self, SplitMix64};

/// A random costmap: noise, class-like blobs, or mostly uniform, with obstacles.
fn random_map(rng: &mut SplitMix64, w: usize, h: usize) -> Vec<u8> {
    let kind = rng.below(3);
    let obstacle_p = rng.unit() * 0.35;
    let mut cells = vec![0u8; w * h];
    match kind {
        0 => cells.iter_mut().for_each(|c| *c = rng.below(253) as u8),
        1 => {
            let mut seeds = vec![(0, 0, 0); 2 + (w * h) / 200];
            testkit::random_seeds(rng, w, h, &[5, 10, 150, 200, 0, 252], &mut seeds);
            testkit::fill_nearest_seed(&mut cells, w, &seeds);
        }
        _ => {
            let v = rng.below(253) as u8;
            cells.fill(v);
        }
    }
    testkit::sprinkle(rng, &mut cells, obstacle_p, |rng| {
        if rng.below(4) == 0 {
            253
        } else {
            254
        }
    });
    cells
}

fn passable(c: u8) -> bool {
    c < 253
}

fn random_passable(rng: &mut SplitMix64, cells: &[u8], w: usize, h: usize) -> (usize, usize) {
    for _ in 0..1000 {
        let (x, y) = (rng.below(w as u64) as usize, rng.below(h as u64) as usize);
        if passable(cells[y * w + x]) {
            return (x, y);
        }
    }
    (rng.below(w as u64) as usize, rng.below(h as u64) as usize)
}

#[test]
fn astar_cost_equals_dijkstra_on_1000_random_costmaps() {
    let mut rng = SplitMix64::new(0x7261_636b_6c65_7431);
    let mut found = 0usize;
    let mut unreachable = 0usize;
    let mut blocked = 0usize;
    let mut big = 0usize;
    for case in 0..1000 {
        let (w, h) = if case % 20 == 0 {
            (256, 256)
        } else {
            (1 + rng.below(256) as usize, 1 + rng.below(256) as usize)
        };
        if w * h >= 200 * 200 {
            big += 1;
        }
        let cells = random_map(&mut rng, w, h);
        let base = [1u64, 7, 30, 30, 100][rng.below(5) as usize];
        let origin = CellCoord::new(rng.below(2000) as i32 - 1000, rng.below(2000) as i32 - 1000);
        let start = random_passable(&mut rng, &cells, w, h);
        let goal = random_passable(&mut rng, &cells, w, h);
        let view = CostView::new(origin, w, h, &cells).unwrap();
        let mut g = vec![0u32; w * h];
        let mut open = vec![OpenEntry::EMPTY; 8 * w * h + 8];
        let mut path = vec![CellCoord::default(); w * h];
        let cfg = PlanConfig::new(base as u32).unwrap();
        let to_global =
            |(x, y): (usize, usize)| CellCoord::new(origin.x + x as i32, origin.y + y as i32);
        let ours = plan(
            &view,
            to_global(start),
            to_global(goal),
            &cfg,
            &mut ScratchMut::new(&mut g, &mut open),
            &mut path,
        );
        if !passable(cells[start.1 * w + start.0]) {
            assert_eq!(ours, Err(PlanError::StartBlocked));
            blocked += 1;
            continue;
        }
        if !passable(cells[goal.1 * w + goal.0]) {
            assert_eq!(ours, Err(PlanError::GoalBlocked));
            blocked += 1;
            continue;
        }
        let reference = dijkstra(
            &start,
            |&n| testkit::steps_xy(&cells, (w, h), base, n),
            |&n| n == goal,
        );
        match reference {
            None => {
                assert_eq!(ours, Err(PlanError::NoPath), "case {case}");
                unreachable += 1;
            }
            Some((_, ref_cost)) => {
                let out = ours.unwrap_or_else(|e| panic!("case {case}: {e:?}"));
                assert_eq!(u64::from(out.cost), ref_cost, "case {case} {w}x{h}");
                // The path is valid and its step costs add up to the cost.
                let p = &path[..out.len];
                assert_eq!(p[0], to_global(start));
                assert_eq!(p[out.len - 1], to_global(goal));
                let mut sum = 0u64;
                for pair in p.windows(2) {
                    let a = (
                        (pair[0].x - origin.x) as usize,
                        (pair[0].y - origin.y) as usize,
                    );
                    let b = (
                        (pair[1].x - origin.x) as usize,
                        (pair[1].y - origin.y) as usize,
                    );
                    let step = testkit::steps_xy(&cells, (w, h), base, a)
                        .find(|(n, _)| *n == b)
                        .unwrap_or_else(|| panic!("case {case}: illegal step {a:?} -> {b:?}"));
                    sum += step.1;
                }
                assert_eq!(sum, ref_cost);
                found += 1;
            }
        }
    }
    println!("found {found}, unreachable {unreachable}, blocked {blocked}, >=200x200: {big}");
    assert!(found > 700, "too few solvable cases: {found}");
    assert!(big >= 50);
}

#[test]
fn bounded_open_list_never_returns_a_wrong_cost() {
    let mut rng = SplitMix64::new(42);
    let mut full = 0;
    let mut ok = 0;
    for _ in 0..100 {
        let (w, h) = (128usize, 128usize);
        let cells = random_map(&mut rng, w, h);
        let start = random_passable(&mut rng, &cells, w, h);
        let goal = random_passable(&mut rng, &cells, w, h);
        if !passable(cells[start.1 * w + start.0]) || !passable(cells[goal.1 * w + goal.0]) {
            continue;
        }
        let view = CostView::new(CellCoord::new(0, 0), w, h, &cells).unwrap();
        let mut g = vec![0u32; w * h];
        let mut open = vec![OpenEntry::EMPTY; 200];
        let mut path = vec![CellCoord::default(); w * h];
        let s = CellCoord::new(start.0 as i32, start.1 as i32);
        let t = CellCoord::new(goal.0 as i32, goal.1 as i32);
        let r = plan(
            &view,
            s,
            t,
            &PlanConfig::DEFAULT,
            &mut ScratchMut::new(&mut g, &mut open),
            &mut path,
        );
        let reference = dijkstra(
            &start,
            |&n| testkit::steps_xy(&cells, (w, h), 30, n),
            |&n| n == goal,
        );
        match (r, reference) {
            (Err(PlanError::OpenListFull), _) => full += 1,
            (Ok(out), Some((_, c))) => {
                assert_eq!(u64::from(out.cost), c);
                assert!(out.max_open <= 200);
                ok += 1;
            }
            (Err(PlanError::NoPath), None) => {}
            (other, reference) => panic!("{other:?} vs {:?}", reference.map(|r| r.1)),
        }
    }
    assert!(full > 0 && ok > 0, "full {full} ok {ok}");
}

#[test]
fn default_coprocessor_open_list_suffices_on_128x128_maps() {
    // The firmware's open list holds DEFAULT_OPEN_CAPACITY = 2048 slots (16 KiB). On random 128 x 128 costmaps
    // with corner-to-corner queries the search must never run out of it (the ring of key blocks may fall back
    // to one heap over the slots mid-search; the answer is the same, see map_plan_queue.rs).
    let mut rng = SplitMix64::new(1234);
    let mut worst = 0u32;
    for i in 0..200 {
        let (w, h) = (128usize, 128usize);
        let mut cells = random_map(&mut rng, w, h);
        let (start, goal) = if i % 2 == 0 {
            ((0, 0), (127, 127))
        } else {
            ((0, 127), (127, 0))
        };
        cells[start.1 * w + start.0] = 5;
        cells[goal.1 * w + goal.0] = 5;
        let view = CostView::new(CellCoord::new(0, 0), w, h, &cells).unwrap();
        let mut g = vec![0u32; w * h];
        let cap: usize = std::env::var("CAP")
            .map(|v| v.parse().unwrap())
            .unwrap_or(trackletmapper_core::plan::DEFAULT_OPEN_CAPACITY);
        let mut open = vec![OpenEntry::EMPTY; cap];
        let mut path = vec![CellCoord::default(); w * h];
        let s = CellCoord::new(start.0 as i32, start.1 as i32);
        let t = CellCoord::new(goal.0 as i32, goal.1 as i32);
        match plan(
            &view,
            s,
            t,
            &PlanConfig::DEFAULT,
            &mut ScratchMut::new(&mut g, &mut open),
            &mut path,
        ) {
            Ok(out) => worst = worst.max(out.max_open),
            Err(PlanError::NoPath) => {}
            Err(e) => panic!("map {i}: {e:?}"),
        }
    }
    println!("largest open list on 128x128 maps: {worst} entries");
}
