//! Costmap smoothing (`costmap::filter_in_place` / `smooth_in_place`, arbitrary σ and
//! truncate) and A* (`plan::plan`, arbitrary maps, origins, endpoints, `base`, heap and
//! path capacities), against references written here.
//!
//! Smoothing: the scratch guard regions are untouched; the blur equals an `f64` separable
//! Gaussian with scipy's kernel and `reflect` boundary to within one cost unit; smoothing
//! keeps every raw ≥ 253 cell and clamps the rest to ≤ 252.
//!
//! A*: the outcome matches an independent Dijkstra (same step costs, 8-connected, no corner
//! cutting): `Ok` exactly when the goal is reachable, with **the Dijkstra cost**; the path
//! starts at the start, ends at the goal, takes legal steps whose costs sum to the reported
//! cost; start/goal outside or blocked give those errors; `OpenListFull` never happens with
//! a heap of at least one entry per cell; `CostOverflow` only when costs really approach
//! `u32::MAX`; `PathTooLong` only when the buffer is too short.
use std::cmp::Reverse;
use std::collections::BinaryHeap;

use arbitrary::{Result, Unstructured};
use trackletmapper_core::costmap::{
    filter_in_place, smooth_in_place, CostView, GaussianKernel, COST_INSCRIBED, COST_MAX_PASSABLE,
    MAX_KERNEL_RADIUS,
};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, PlanError, ScratchMut, MAX_BASE};

use trackletmapper_core::testkit::{step, steps, MOVES};

use crate::gen::{f32_in, origin};

/// Dijkstra distances (u64, `None` = unreachable) from local `start`.
pub fn dijkstra(
    cells: &[u8],
    w: usize,
    h: usize,
    start: (usize, usize),
    base: u32,
) -> Vec<Option<u64>> {
    let mut dist: Vec<Option<u64>> = vec![None; w * h];
    let mut heap = BinaryHeap::new();
    dist[start.1 * w + start.0] = Some(0);
    heap.push(Reverse((0u64, start.1 * w + start.0)));
    while let Some(Reverse((d, i))) = heap.pop() {
        if dist[i] != Some(d) {
            continue;
        }
        for (ni, step_cost) in steps(cells, (w, h), u64::from(base), (i % w, i / w)) {
            let nd = d + step_cost;
            if dist[ni].is_none_or(|o| nd < o) {
                dist[ni] = Some(nd);
                heap.push(Reverse((nd, ni)));
            }
        }
    }
    dist
}

/// `f64` reference of the blur: scipy kernel, reflect boundary, rounded.
pub fn reference_blur(cells: &[u8], w: usize, h: usize, sigma: f64, radius: usize) -> Vec<f64> {
    let mut k = vec![0.0f64; radius + 1];
    if radius == 0 || sigma == 0.0 {
        return cells.iter().map(|&c| f64::from(c)).collect();
    }
    let mut sum = 0.0;
    for (i, kv) in k.iter_mut().enumerate() {
        *kv = (-0.5 * (i * i) as f64 / (sigma * sigma)).exp();
        sum += if i == 0 { *kv } else { 2.0 * *kv };
    }
    for kv in &mut k {
        *kv /= sum;
    }
    let reflect = |i: i64, n: usize| -> usize {
        let n = n as i64;
        let p = 2 * n;
        let mut m = i.rem_euclid(p);
        if m >= n {
            m = p - 1 - m;
        }
        m as usize
    };
    let r = radius as i64;
    let mut tmp = vec![0.0f64; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut a = 0.0;
            for i in -r..=r {
                a += k[i.unsigned_abs() as usize]
                    * f64::from(cells[y * w + reflect(x as i64 + i, w)]);
            }
            tmp[y * w + x] = a;
        }
    }
    let mut out = vec![0.0f64; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut a = 0.0;
            for i in -r..=r {
                a += k[i.unsigned_abs() as usize] * tmp[reflect(y as i64 + i, h) * w + x];
            }
            out[y * w + x] = a;
        }
    }
    out
}

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let w = u.int_in_range(1usize..=20)?;
    let h = u.int_in_range(1usize..=20)?;
    let n = w * h;
    let style = u.int_in_range(0u8..=3)?;
    let mut cells = Vec::with_capacity(n);
    for _ in 0..n {
        cells.push(match style {
            0 => u.arbitrary::<u8>()?,
            1 => *u.choose(&[0u8, 5, 10, 150, 200, 254])?,
            _ => {
                if u.ratio(1u8, 5u8)? {
                    254
                } else {
                    u.int_in_range(0u8..=252)?
                }
            }
        });
    }

    // --- smoothing ---
    if u.arbitrary::<bool>()? {
        let sigma = f32_in(u, 0.0, 4.0)?;
        let truncate = f32_in(u, 0.0, 6.0)?;
        match GaussianKernel::new(sigma, truncate) {
            Err(_) => {
                let ok =
                    sigma.is_finite() && truncate.is_finite() && sigma >= 0.0 && truncate >= 0.0;
                if ok {
                    let rf = (f64::from(truncate) * f64::from(sigma) + 0.5).floor();
                    assert!(
                        rf > MAX_KERNEL_RADIUS as f64,
                        "kernel σ={sigma} t={truncate} rejected"
                    );
                }
            }
            Ok(kernel) => {
                let r = kernel.radius();
                let wsum: u32 = kernel
                    .weights()
                    .iter()
                    .enumerate()
                    .map(|(i, &v)| if i == 0 { v } else { 2 * v })
                    .sum();
                assert_eq!(wsum, 65536, "kernel weights must sum to 1.0 in Q16");
                let ring_len = (2 * r + 1) * w;
                let extra = u.int_in_range(0usize..=9)?;
                let mut ring = vec![0xBEEFu16; ring_len + extra];
                let mut acc = vec![0xDEAD_BEEFu32; w + extra];
                let raw = cells.clone();
                let restore = u.arbitrary::<bool>()?;
                let res = if restore {
                    smooth_in_place(&mut cells, w, h, &kernel, &mut ring, &mut acc)
                } else {
                    filter_in_place(&mut cells, w, h, &kernel, &mut ring, &mut acc, false)
                };
                res.expect("valid dimensions and scratch");
                assert!(
                    ring[ring_len..].iter().all(|&v| v == 0xBEEF),
                    "ring guard written"
                );
                assert!(
                    acc[w..].iter().all(|&v| v == 0xDEAD_BEEF),
                    "acc guard written"
                );
                let reference = reference_blur(&raw, w, h, f64::from(sigma), r);
                for i in 0..n {
                    if restore && raw[i] >= COST_INSCRIBED {
                        assert_eq!(cells[i], raw[i], "lethal cell not restored");
                        continue;
                    }
                    let want = reference[i];
                    let got = f64::from(cells[i]);
                    let want = if restore {
                        want.min(f64::from(COST_MAX_PASSABLE))
                    } else {
                        want
                    };
                    assert!(
                        (got - want).abs() <= 1.0,
                        "blur cell {i}: {got} vs {want} (σ={sigma}, r={r})"
                    );
                    if restore {
                        assert!(cells[i] <= COST_MAX_PASSABLE);
                    }
                }
                // Too-small scratch is an error, not a write out of bounds.
                if ring_len > 0 {
                    let mut small = vec![0u16; ring_len - 1];
                    assert!(smooth_in_place(
                        &mut cells.clone(),
                        w,
                        h,
                        &kernel,
                        &mut small,
                        &mut acc
                    )
                    .is_err());
                }
            }
        }
    }

    // --- planning ---
    let o = origin(u)?;
    // A window whose cells extend past the i32 coordinate range is refused (it once gave
    // A* paths with wrapped coordinates: tests/tests/core_regressions.rs).
    let past = i64::from(o.x) + w as i64 - 1 > i64::from(i32::MAX)
        || i64::from(o.y) + h as i64 - 1 > i64::from(i32::MAX);
    let view = match CostView::new(o, w, h, &cells) {
        Ok(v) => {
            assert!(!past, "window past i32::MAX accepted at {o:?} ({w}x{h})");
            v
        }
        Err(e) => {
            assert!(past, "valid {w}x{h} view at {o:?} refused: {e:?}");
            return Ok(());
        }
    };
    let pick = |u: &mut Unstructured<'_>| -> Result<CellCoord> {
        Ok(if u.ratio(1u8, 10u8)? {
            CellCoord::new(u.arbitrary()?, u.arbitrary()?)
        } else {
            let dx = u.int_in_range(-1i64..=w as i64)?;
            let dy = u.int_in_range(-1i64..=h as i64)?;
            CellCoord::new(
                (i64::from(o.x) + dx).clamp(i32::MIN.into(), i32::MAX.into()) as i32,
                (i64::from(o.y) + dy).clamp(i32::MIN.into(), i32::MAX.into()) as i32,
            )
        })
    };
    let start = pick(u)?;
    let goal = pick(u)?;
    let base = match u.int_in_range(0u8..=5)? {
        0 => u.arbitrary::<u32>()?,
        1 => u.int_in_range(MAX_BASE - 10..=MAX_BASE + 10)?,
        _ => u.int_in_range(1u32..=100)?,
    };
    let config = PlanConfig::new(base);
    assert_eq!(config.is_ok(), (1..=MAX_BASE).contains(&base));
    let Ok(config) = config else { return Ok(()) };
    let open_cap = if u.ratio(1u8, 4u8)? {
        u.int_in_range(1usize..=n)?
    } else {
        n + 8
    };
    let path_cap = if u.ratio(1u8, 4u8)? {
        u.int_in_range(0usize..=n)?
    } else {
        n + 1
    };
    let g_cap = if u.ratio(1u8, 16u8)? {
        u.int_in_range(0usize..=n)?
    } else {
        n + 3
    };
    let mut g = vec![7u32; g_cap];
    let mut open = vec![OpenEntry::EMPTY; open_cap];
    let mut path = vec![CellCoord::new(0x5a5a, 0x5a5a); path_cap + 2];
    let res = {
        let mut scratch = ScratchMut::new(&mut g, &mut open);
        plan(
            &view,
            start,
            goal,
            &config,
            &mut scratch,
            &mut path[..path_cap],
        )
    };
    assert!(
        path[path_cap..]
            .iter()
            .all(|c| *c == CellCoord::new(0x5a5a, 0x5a5a)),
        "path guard written"
    );

    let (Some((sx, sy)), Some((gx, gy))) = (view.local(start), view.local(goal)) else {
        let e = res.expect_err("outside endpoint accepted");
        if view.local(start).is_none() {
            assert_eq!(e, PlanError::StartOutside);
        } else {
            assert_eq!(e, PlanError::GoalOutside);
        }
        return Ok(());
    };
    if cells[sy * w + sx] >= COST_INSCRIBED {
        assert_eq!(res, Err(PlanError::StartBlocked));
        return Ok(());
    }
    if cells[gy * w + gx] >= COST_INSCRIBED {
        assert_eq!(res, Err(PlanError::GoalBlocked));
        return Ok(());
    }
    if g_cap < n {
        assert_eq!(res, Err(PlanError::ScratchTooSmall { needed: n }));
        return Ok(());
    }
    let dist = dijkstra(&cells, w, h, (sx, sy), base);
    let want = dist[gy * w + gx];
    match res {
        Ok(out) => {
            let want = want.expect("A* found a path Dijkstra says does not exist");
            assert_eq!(u64::from(out.cost), want, "A* cost != Dijkstra cost");
            assert!(out.len >= 1 && out.len <= path_cap);
            let p = &path[..out.len];
            assert_eq!(p[0], start);
            assert_eq!(p[out.len - 1], goal);
            let mut total = 0u64;
            for s in p.windows(2) {
                let (Some(a), Some(b)) = (view.local(s[0]), view.local(s[1])) else {
                    panic!(
                        "path step {:?} -> {:?} leaves the {w}x{h} map at origin {o:?}",
                        s[0], s[1]
                    );
                };
                let (dx, dy) = (b.0 as i64 - a.0 as i64, b.1 as i64 - a.1 as i64);
                assert!(MOVES.contains(&(dx, dy)), "path jumps {a:?} -> {b:?}");
                let legal = step(&cells, (w, h), u64::from(base), a, (dx, dy));
                let (_, step_cost) = legal.expect("illegal step");
                total += step_cost;
            }
            assert_eq!(total, want, "path steps do not sum to the cost");
        }
        Err(PlanError::NoPath) => assert!(want.is_none(), "A* missed a path of cost {want:?}"),
        Err(PlanError::OpenListFull) => {
            assert!(open_cap < n, "open list full with {open_cap} >= {n} cells")
        }
        Err(PlanError::PathTooLong { needed }) => {
            assert!(needed > path_cap && want.is_some());
        }
        Err(PlanError::CostOverflow) => {
            // Every tentative g is an expanded cell's distance plus one step, so it is at
            // most the largest finite distance plus the largest step; the top bit of g is
            // the closed flag, so g must stay below 2^31 - 1, and f = g + h below 2^32.
            let maxd = dist.iter().flatten().max().copied().unwrap_or(0);
            let maxh = u64::from(base) * 1414 * (w.max(h) as u64);
            let maxg = maxd + 1414 * (u64::from(base) + 255); // the dearest step
            assert!(
                maxg >= (1 << 31) - 1 || maxg + maxh >= u64::from(u32::MAX),
                "spurious CostOverflow"
            );
        }
        Err(e) => panic!("unexpected {e:?}"),
    }
    Ok(())
}
