//! Map benchmarks (issue "Core II"): fusion, A*, smoothing, each against a reference
//! measured the same way. Run: `cargo bench -p trackletmapper-core --bench map`.
//!
//! (a) fusing a batch of 20,000 cell observations into a 128 × 128 × 4 grid (class
//!     updates/s) vs a straightforward f64 implementation of the paper's rule;
//! (b) A* on 512 × 512 random costmaps vs `pathfinding::astar` on the same maps and costs
//!     (identical cost asserted before timing);
//! (c) smoothing a 512 × 512 costmap vs `scipy.ndimage.gaussian_filter`, timed by
//!     `scripts/reference/bench_gaussian_scipy.py` in the same run (ratio printed);
//! (d) merging two half-overlapping 128 × 128 surface grids (map shards), no reference: a
//!     regression figure for the overlap walk.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use trackletmapper_core::costmap::{filter_in_place, smooth_in_place, CostView, GaussianKernel};
use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid, Observation, SurfaceGrid};
use trackletmapper_core::plan::{plan, OpenEntry, PlanConfig, ScratchMut};
use trackletmapper_core::quant;
use trackletmapper_core::testkit::{self, SplitMix64};

const K: usize = 4;
const BATCH: usize = 20_000;

/// The paper's rule as one would write it directly: f64 log-odds, `ln(p/(1-p)) - h0`
/// per class per observation, clamped, dense storage.
struct F64Grid {
    origin: CellCoord,
    w: usize,
    h: usize,
    h0: f64,
    lo: f64,
    hi: f64,
    cells: Vec<[f64; K]>,
    counts: Vec<u32>,
}

impl F64Grid {
    fn new(origin: CellCoord, w: usize, h: usize) -> Self {
        let h0 = (1.0f64 / 3.0).ln();
        F64Grid {
            origin,
            w,
            h,
            h0,
            lo: h0 - 6.0,
            hi: h0 + 6.0,
            cells: vec![[h0; K]; w * h],
            counts: vec![0; w * h],
        }
    }
    fn fuse(&mut self, cell: CellCoord, p: &[f64; K]) {
        let dx = cell.x - self.origin.x;
        let dy = cell.y - self.origin.y;
        if dx < 0 || dy < 0 || dx as usize >= self.w || dy as usize >= self.h {
            return;
        }
        let i = (cell.y.rem_euclid(self.h as i32) as usize) * self.w
            + cell.x.rem_euclid(self.w as i32) as usize;
        let hv = &mut self.cells[i];
        for k in 0..K {
            let l = (p[k] / (1.0 - p[k])).ln();
            hv[k] = (hv[k] + (l - self.h0)).clamp(self.lo, self.hi);
        }
        self.counts[i] += 1;
    }
}

/// Load-robust ratio: runs `a` and `b` alternately `rounds` times, returns the fastest
/// time of each (seconds). The machine is shared, so minima are the stable statistic.
fn alternate(rounds: usize, mut a: impl FnMut(), mut b: impl FnMut()) -> (f64, f64) {
    let (mut ta, mut tb) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..rounds {
        let t0 = Instant::now();
        a();
        ta = ta.min(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        b();
        tb = tb.min(t0.elapsed().as_secs_f64());
    }
    (ta, tb)
}

fn bench_fusion(c: &mut Criterion) {
    if !selected(&[
        "fusion_20k_observations/core_i8_fixed_point",
        "fusion_20k_observations/reference_f64_paper_rule",
    ]) {
        return;
    }
    let mut rng = SplitMix64::new(1);
    let origin = CellCoord::new(-64, -64);
    let mut obs = Vec::with_capacity(BATCH);
    let mut probs = Vec::with_capacity(BATCH);
    for _ in 0..BATCH {
        let cell = CellCoord::new(
            origin.x + rng.below(128) as i32,
            origin.y + rng.below(128) as i32,
        );
        let top = rng.below(K as u64) as usize;
        let conf = 0.4 + 0.55 * rng.unit();
        let p: [f64; K] = std::array::from_fn(|k| if k == top { conf } else { (1.0 - conf) / 3.0 });
        probs.push((cell, p));
        obs.push(Observation {
            cell,
            codes: quant::quantize_distribution::<K>(&p.map(|v| v as f32)),
        });
    }
    let mut group = c.benchmark_group("fusion_20k_observations");
    group.throughput(Throughput::Elements((BATCH * K) as u64)); // class updates
    group.sample_size(30);
    let mut grid: Box<LogOddsGrid<128, 128, K>> =
        Box::new(LogOddsGrid::new(origin, GridConfig::DEFAULT));
    group.bench_function("core_i8_fixed_point", |b| {
        b.iter(|| {
            let stats = grid.fuse_batch(black_box(&obs));
            black_box(stats)
        })
    });
    let mut reference = F64Grid::new(origin, 128, 128);
    group.bench_function("reference_f64_paper_rule", |b| {
        b.iter(|| {
            for (cell, p) in black_box(&probs) {
                reference.fuse(*cell, p);
            }
            black_box(reference.counts[0])
        })
    });
    group.finish();
    let (ta, tb) = alternate(
        200,
        || {
            black_box(grid.fuse_batch(black_box(&obs)));
        },
        || {
            for (cell, p) in black_box(&probs) {
                reference.fuse(*cell, p);
            }
        },
    );
    let updates = (BATCH * K) as f64;
    println!(
        "fusion 20k obs: core {:.1} us ({:.0} M class-updates/s), f64 reference {:.1} us ({:.0} M/s), ratio {:.2}x",
        ta * 1e6,
        updates / ta / 1e6,
        tb * 1e6,
        updates / tb / 1e6,
        tb / ta
    );
}

/// A 512 × 512 "city": class-like Voronoi regions (sidewalk, crossing, road, unknown),
/// obstacle blobs and specks, smoothed like the real costmap.
fn city_costmap(seed: u64, w: usize, h: usize) -> Vec<u8> {
    let mut rng = SplitMix64::new(seed);
    let mut seeds = vec![(0, 0, 0); 600];
    let costs = [5u8, 5, 10, 10, 150, 150, 150, 200, 200, 254];
    testkit::random_seeds(&mut rng, w, h, &costs, &mut seeds);
    let mut cells = vec![0u8; w * h];
    testkit::fill_nearest_seed(&mut cells, w, &seeds);
    testkit::sprinkle(&mut rng, &mut cells, 0.03, |_| 254);
    let kernel = GaussianKernel::new(1.5, 4.0).unwrap();
    let mut ring = vec![0u16; 17 * w];
    let mut acc = vec![0u32; w];
    smooth_in_place(&mut cells, w, h, &kernel, &mut ring, &mut acc).unwrap();
    cells
}

fn octile(base: u64, (x, y): (usize, usize), (gx, gy): (usize, usize)) -> u64 {
    testkit::octile(base, x.abs_diff(gx) as u64, y.abs_diff(gy) as u64)
}

/// True unless criterion's name filter (the first positional argument, if any; treated
/// as a plain substring unless it holds regex syntax) selects none of `ids`, so a
/// group's hand-timed comparison runs only with that group.
fn selected(ids: &[&str]) -> bool {
    let mut args = std::env::args().skip(1).filter(|a| !a.starts_with('-'));
    args.next().is_none_or(|f| {
        f.contains(|c: char| "^$.*+?()[]{}|\\".contains(c)) || ids.iter().any(|id| id.contains(&f))
    })
}

/// Times `a` and `b` alternately (a, b, a, b, …) `rounds` times each; returns the
/// sorted times of each (seconds).
fn alternate_all(rounds: usize, mut a: impl FnMut(), mut b: impl FnMut()) -> (Vec<f64>, Vec<f64>) {
    let (mut ta, mut tb) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
    for _ in 0..rounds {
        let t0 = Instant::now();
        a();
        ta.push(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        b();
        tb.push(t0.elapsed().as_secs_f64());
    }
    ta.sort_by(f64::total_cmp);
    tb.sort_by(f64::total_cmp);
    (ta, tb)
}

/// Median of sorted times.
fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// Alternating rounds per map in the A* comparison.
const ASTAR_ROUNDS: usize = 21;

fn bench_astar(c: &mut Criterion) {
    if !selected(&[
        "astar_512x512/core_astar",
        "astar_512x512/pathfinding_astar",
    ]) {
        return;
    }
    let (w, h) = (512usize, 512usize);
    let cfg = PlanConfig::DEFAULT;
    let base = u64::from(cfg.base());
    let mut g = vec![0u32; w * h];
    let mut open = vec![OpenEntry::EMPTY; w * h];
    let mut path = vec![CellCoord::default(); w * h];
    let queries = [
        ((3usize, 3usize), (508usize, 505usize)),
        ((2, 500), (500, 10)),
        ((10, 256), (501, 250)),
    ];
    let mut maps = Vec::new();
    let mut seed = 100u64;
    while maps.len() < queries.len() {
        let mut cells = city_costmap(seed, w, h);
        seed += 1;
        let (s, t) = queries[maps.len()];
        cells[s.1 * w + s.0] = 5;
        cells[t.1 * w + t.0] = 5;
        let view = CostView::new(CellCoord::new(0, 0), w, h, &cells).unwrap();
        let reachable = plan(
            &view,
            CellCoord::new(s.0 as i32, s.1 as i32),
            CellCoord::new(t.0 as i32, t.1 as i32),
            &cfg,
            &mut ScratchMut::new(&mut g, &mut open),
            &mut path,
        )
        .is_ok();
        if reachable {
            maps.push((cells, s, t));
        }
    }
    let ours = |cells: &[u8],
                s: (usize, usize),
                t: (usize, usize),
                g: &mut [u32],
                open: &mut [OpenEntry],
                path: &mut [CellCoord]| {
        let view = CostView::new(CellCoord::new(0, 0), w, h, cells).unwrap();
        plan(
            &view,
            CellCoord::new(s.0 as i32, s.1 as i32),
            CellCoord::new(t.0 as i32, t.1 as i32),
            &cfg,
            &mut ScratchMut::new(g, open),
            path,
        )
        .unwrap()
    };
    let reference = |cells: &[u8], s: (usize, usize), t: (usize, usize)| {
        pathfinding::prelude::astar(
            &s,
            |&n| testkit::steps_xy(cells, (w, h), base, n),
            |&n| octile(base, n, t),
            |&n| n == t,
        )
        .unwrap()
    };
    // Identical cost first.
    for (cells, s, t) in &maps {
        let out = ours(cells, *s, *t, &mut g, &mut open, &mut path);
        let r = reference(cells, *s, *t);
        assert_eq!(u64::from(out.cost), r.1);
        println!(
            "A* 512x512: cost {} (= pathfinding::astar), {} cells, {} expanded, max open {}",
            out.cost, out.len, out.expanded, out.max_open
        );
    }
    let mut group = c.benchmark_group("astar_512x512");
    group.sample_size(10);
    group.bench_function("core_astar", |b| {
        b.iter(|| {
            let mut total = 0u64;
            for (cells, s, t) in &maps {
                total += u64::from(ours(cells, *s, *t, &mut g, &mut open, &mut path).cost);
            }
            black_box(total)
        })
    });
    group.bench_function("pathfinding_astar", |b| {
        b.iter(|| {
            let mut total = 0u64;
            for (cells, s, t) in &maps {
                total += reference(cells, *s, *t).1;
            }
            black_box(total)
        })
    });
    group.finish();
    // Load-robust comparison: per map, ours and the reference alternately, min and median
    // of each and the ratios of both (the machine is shared: the minimum is the least
    // disturbed run, the median the typical one).
    let (mut sum_ours, mut sum_ref) = (0.0, 0.0);
    for (k, (cells, s, t)) in maps.iter().enumerate() {
        let (ta, tb) = alternate_all(
            ASTAR_ROUNDS,
            || {
                black_box(ours(cells, *s, *t, &mut g, &mut open, &mut path).cost);
            },
            || {
                black_box(reference(cells, *s, *t).1);
            },
        );
        let (amin, amed, bmin, bmed) = (ta[0], median(&ta), tb[0], median(&tb));
        sum_ours += amin;
        sum_ref += bmin;
        println!(
            "A* map {k} ({ASTAR_ROUNDS} alternating rounds): core min {:.2} ms median {:.2} ms | pathfinding::astar min {:.2} ms median {:.2} ms | ratio of mins {:.2}x, of medians {:.2}x",
            amin * 1e3,
            amed * 1e3,
            bmin * 1e3,
            bmed * 1e3,
            bmin / amin,
            bmed / amed
        );
    }
    println!(
        "A* 3 x 512x512 (sum of per-map minima): core {:.1} ms, pathfinding::astar {:.1} ms, ratio {:.2}x",
        sum_ours * 1e3,
        sum_ref * 1e3,
        sum_ref / sum_ours
    );
}

fn python() -> Option<std::path::PathBuf> {
    if let Ok(p) = std::env::var("TRACKLETMAPPER_PYTHON") {
        return Some(p.into());
    }
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    p.exists().then_some(p)
}

fn bench_smoothing(c: &mut Criterion) {
    if !selected(&["smoothing_512x512_sigma2_truncate4/core_q16_blur"]) {
        return;
    }
    let (w, h) = (512usize, 512usize);
    let mut rng = SplitMix64::new(5);
    let field: Vec<u8> = (0..w * h).map(|_| rng.below(256) as u8).collect();
    let kernel = GaussianKernel::new(2.0, 4.0).unwrap();
    let mut ring = vec![0u16; 17 * w];
    let mut acc = vec![0u32; w];
    let mut group = c.benchmark_group("smoothing_512x512_sigma2_truncate4");
    group.sample_size(30);
    group.bench_function("core_q16_blur", |b| {
        b.iter_batched_ref(
            || field.clone(),
            |cells| filter_in_place(cells, w, h, &kernel, &mut ring, &mut acc, false).unwrap(),
            BatchSize::SmallInput,
        )
    });
    group.finish();

    // scipy, timed by its own script the same way as ours below (fastest and median of
    // N calls on a fresh copy; the fastest is the load-robust figure on a shared machine).
    let runs = 50;
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let mut cells = field.clone();
        let t0 = Instant::now();
        filter_in_place(&mut cells, w, h, &kernel, &mut ring, &mut acc, false).unwrap();
        times.push(t0.elapsed().as_secs_f64());
        black_box(&cells);
    }
    times.sort_by(f64::total_cmp);
    let (ours_min, ours_med) = (times[0], times[runs / 2]);
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scripts/reference/bench_gaussian_scipy.py");
    let Some(py) = python() else {
        println!(
            "no python venv found (set TRACKLETMAPPER_PYTHON); core fastest {:.3} ms",
            ours_min * 1e3
        );
        return;
    };
    let out = std::process::Command::new(py)
        .arg(script)
        .args(["512", "512", "2.0", "4.0", &runs.to_string()])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            for line in String::from_utf8_lossy(&o.stdout).lines() {
                // "scipy <dtype> min_s <t> median_s <t>"
                let parts: Vec<&str> = line.split_whitespace().collect();
                if parts.len() == 6 && parts[0] == "scipy" {
                    let tmin: f64 = parts[3].parse().unwrap_or(f64::NAN);
                    let tmed: f64 = parts[5].parse().unwrap_or(f64::NAN);
                    println!(
                        "smoothing 512x512: core {:.3} ms (median {:.3}), scipy {} {:.3} ms (median {:.3}), ratio scipy/core = {:.2}x (medians {:.2}x)",
                        ours_min * 1e3,
                        ours_med * 1e3,
                        parts[1],
                        tmin * 1e3,
                        tmed * 1e3,
                        tmin / ours_min,
                        tmed / ours_med
                    );
                }
            }
        }
        Ok(o) => println!(
            "scipy script failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => println!("could not run python: {e}"),
    }
}

fn bench_merge(c: &mut Criterion) {
    if !selected(&["merge_surface_128/core"]) {
        return;
    }
    let mut rng = SplitMix64::new(3);
    let shard = |origin: CellCoord, rng: &mut SplitMix64| {
        let mut g: Box<SurfaceGrid<128, 128, K>> =
            Box::new(SurfaceGrid::new(origin, GridConfig::DEFAULT));
        for _ in 0..BATCH {
            let cell = CellCoord::new(
                origin.x + rng.below(128) as i32,
                origin.y + rng.below(128) as i32,
            );
            let top = rng.below(K as u64) as usize;
            let p: [f32; K] = std::array::from_fn(|k| if k == top { 0.7 } else { 0.1 });
            let height = (rng.below(400) as i16) - 200;
            g.fuse(cell, &quant::quantize_distribution::<K>(&p), Some(height))
                .unwrap();
        }
        g
    };
    let base = shard(CellCoord::new(0, 0), &mut rng);
    let other = shard(CellCoord::new(64, 32), &mut rng);
    let mut group = c.benchmark_group("merge_surface_128");
    group.throughput(Throughput::Elements((64 * 96) as u64)); // overlapping cells
    group.sample_size(50);
    group.bench_function("core", |b| {
        b.iter_batched_ref(
            || base.clone(),
            |g| black_box(g.merge(black_box(&other))),
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(
    benches,
    bench_fusion,
    bench_astar,
    bench_smoothing,
    bench_merge
);
criterion_main!(benches);
