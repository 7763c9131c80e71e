//! LogOddsGrid against a straightforward f64 implementation of the paper's rule, merge
//! algebra (proptest), and roll semantics against a model.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::collections::HashMap;

use proptest::prelude::*;
use trackletmapper_core::grid::{CellCoord, CellState, CellSum, GridConfig, LogOddsGrid};
use trackletmapper_core::quant;
use trackletmapper_core::testkit::SplitMix64;

const K: usize = 4;

/// The paper's rule in f64, per cell: h starts at h_0 = ln(1/(K-1)) for every class,
/// h += ln(p/(1-p)) - h_0, clamped to [h_0 + min, h_0 + max]; softmax; argmax.
struct Reference {
    h0: f64,
    lo: f64,
    hi: f64,
    cells: HashMap<CellCoord, [f64; K]>,
}

impl Reference {
    fn new(config: GridConfig) -> Self {
        let h0 = (1.0 / (K as f64 - 1.0)).ln();
        Reference {
            h0,
            lo: h0 + f64::from(config.clamp_min()) / 16.0,
            hi: h0 + f64::from(config.clamp_max()) / 16.0,
            cells: HashMap::new(),
        }
    }
    fn fuse(&mut self, cell: CellCoord, p: &[f64; K]) {
        let h0 = self.h0;
        let h = self.cells.entry(cell).or_insert([h0; K]);
        for k in 0..K {
            let l = (p[k] / (1.0 - p[k])).ln();
            h[k] = (h[k] + (l - h0)).clamp(self.lo, self.hi);
        }
    }
    fn softmax(h: &[f64; K]) -> [f64; K] {
        let m = h.iter().cloned().fold(f64::MIN, f64::max);
        let mut e = [0.0; K];
        let mut s = 0.0;
        for k in 0..K {
            e[k] = (h[k] - m).exp();
            s += e[k];
        }
        e.map(|v| v / s)
    }
    /// Argmax, ties (within 1e-9 nats) to the lowest id.
    fn argmax(h: &[f64; K]) -> usize {
        let mut best = 0;
        for k in 1..K {
            if h[k] > h[best] + 1e-9 {
                best = k;
            }
        }
        best
    }
    /// Gap between the best and the best other class.
    fn gap(h: &[f64; K]) -> f64 {
        let b = Self::argmax(h);
        let other = (0..K)
            .filter(|&k| k != b)
            .map(|k| h[k])
            .fold(f64::MIN, f64::max);
        h[b] - other
    }
}

fn random_codes(rng: &mut SplitMix64) -> [u8; K] {
    match rng.below(3) {
        0 => [0; K].map(|_| rng.below(256) as u8),
        _ => {
            // model-like: a peaked distribution, quantised
            let top = rng.below(K as u64) as usize;
            let conf = 0.3 + 0.69 * rng.unit();
            let mut p = [0.0f32; K];
            for (k, pk) in p.iter_mut().enumerate() {
                *pk = if k == top {
                    conf as f32
                } else {
                    ((1.0 - conf) / 3.0) as f32
                };
            }
            quant::quantize_distribution::<K>(&p)
        }
    }
}

#[test]
fn fusion_equals_f64_paper_rule_on_dequantised_probabilities() {
    let mut rng = SplitMix64::new(7);
    let mut cells_checked = 0usize;
    let mut worst_p = 0.0f64;
    for round in 0..20 {
        let config = [
            GridConfig::DEFAULT,
            GridConfig::new(-128, 127).unwrap(),
            GridConfig::new(-40, 60).unwrap(),
        ][round % 3];
        let origin = CellCoord::new(rng.below(200) as i32 - 100, rng.below(200) as i32 - 100);
        let mut grid: Box<LogOddsGrid<32, 24, K>> = Box::new(LogOddsGrid::new(origin, config));
        let mut reference = Reference::new(config);
        for _ in 0..20_000 {
            // A few cells outside the window too: both sides ignore them.
            let cell = CellCoord::new(
                origin.x + rng.below(34) as i32 - 1,
                origin.y + rng.below(26) as i32 - 1,
            );
            let codes = random_codes(&mut rng);
            let inside = grid.fuse(cell, &codes).is_ok();
            assert_eq!(inside, grid.contains(cell));
            if inside {
                reference.fuse(cell, &codes.map(quant::probability_f64::<K>));
            }
        }
        for (cell, state) in grid.cells() {
            match reference.cells.get(&cell) {
                None => {
                    assert_eq!(state.count, 0);
                    assert_eq!(state.class(), None);
                }
                Some(h) => {
                    cells_checked += 1;
                    assert_eq!(
                        state.class(),
                        Some(Reference::argmax(h) as u8),
                        "cell {cell:?} {h:?} {state:?}"
                    );
                    // h - h_0 equals the stored evidence exactly (up to f64 round-off).
                    for k in 0..K {
                        let d = (h[k] - reference.h0) * 16.0;
                        assert!((d - f64::from(state.evidence[k])).abs() < 1e-6);
                    }
                    let p = state.probabilities().unwrap();
                    let pr = Reference::softmax(h);
                    for k in 0..K {
                        worst_p = worst_p.max((f64::from(p[k]) - pr[k]).abs());
                    }
                    let ent: f64 = -pr
                        .iter()
                        .map(|&v| if v > 0.0 { v * v.ln() } else { 0.0 })
                        .sum::<f64>();
                    assert!((f64::from(state.entropy().unwrap()) - ent).abs() < 1e-5);
                }
            }
        }
    }
    println!("cells checked {cells_checked}, max |p - p_f64| = {worst_p:.2e}");
    assert!(worst_p < 1e-6);
    assert!(cells_checked > 10_000);
}

#[test]
fn fusion_of_raw_probabilities_is_within_the_quantisation_bound() {
    // Raw model probabilities (not on the code grid): each observation's evidence is off
    // by at most 1/32 nat, clamping is 1-Lipschitz, so after n observations every class's
    // log-odds is within n/32 of the f64 rule on the raw values.
    let mut rng = SplitMix64::new(99);
    let config = GridConfig::DEFAULT;
    let origin = CellCoord::new(-10, -10);
    let mut grid: Box<LogOddsGrid<20, 20, K>> = Box::new(LogOddsGrid::new(origin, config));
    let mut reference = Reference::new(config);
    let mut n_obs: HashMap<CellCoord, u32> = HashMap::new();
    for _ in 0..2_000 {
        let cell = CellCoord::new(
            origin.x + rng.below(20) as i32,
            origin.y + rng.below(20) as i32,
        );
        let top = rng.below(K as u64) as usize;
        let mut p = [0.0f64; K];
        let mut s = 0.0;
        for (k, pk) in p.iter_mut().enumerate() {
            *pk = rng.unit() + if k == top { 1.5 * rng.unit() } else { 0.0 } + 1e-3;
            s += *pk;
        }
        let p = p.map(|v| (v / s).clamp(2e-4, 0.998));
        let p32 = p.map(|v| v as f32);
        grid.fuse(cell, &quant::quantize_distribution::<K>(&p32))
            .unwrap();
        reference.fuse(cell, &p32.map(f64::from));
        *n_obs.entry(cell).or_default() += 1;
    }
    let (mut agree, mut near_ties) = (0, 0);
    let mut worst = 0.0f64;
    for (cell, h) in &reference.cells {
        let st = grid.cell(*cell).unwrap();
        let n = f64::from(n_obs[cell]);
        let bound = n / 32.0 + 1e-6;
        for k in 0..K {
            let d = h[k] - reference.h0;
            let err = (d - f64::from(st.evidence[k]) / 16.0).abs();
            worst = worst.max(err / n);
            assert!(err <= bound);
        }
        let pr = Reference::softmax(h);
        let p = st.probabilities().unwrap();
        let pbound = (2.0 * bound).exp() - 1.0;
        for k in 0..K {
            assert!((f64::from(p[k]) - pr[k]).abs() <= pbound + 1e-6);
        }
        if Reference::gap(h) > 2.0 * bound {
            assert_eq!(st.class(), Some(Reference::argmax(h) as u8));
            agree += 1;
        } else {
            near_ties += 1;
        }
    }
    println!("argmax equal on {agree} cells with a margin; {near_ties} cells within the bound; max error per observation {worst:.4} nat");
    assert!(agree > near_ties);
}

fn stream(seed: u64, n: usize, origin: CellCoord, w: i32, h: i32) -> Vec<(CellCoord, [u8; K])> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let c = CellCoord::new(
                origin.x + rng.below(w as u64) as i32,
                origin.y + rng.below(h as u64) as i32,
            );
            (c, random_codes(&mut rng))
        })
        .collect()
}

type G = LogOddsGrid<8, 8, K>;

fn build(config: GridConfig, origin: CellCoord, obs: &[(CellCoord, [u8; K])]) -> G {
    let mut g = G::new(origin, config);
    for (c, codes) in obs {
        g.fuse(*c, codes).unwrap();
    }
    g
}

fn state(g: &G) -> Vec<(CellCoord, [i8; K], u8)> {
    g.cells().map(|(c, s)| (c, s.evidence, s.count)).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn merge_is_commutative_and_associative_up_to_saturation(
        sa in any::<u64>(), sb in any::<u64>(), sc in any::<u64>(),
        na in 0usize..40, nb in 0usize..40, nc in 0usize..40,
        wide in any::<bool>(),
    ) {
        let config = if wide { GridConfig::new(-128, 127).unwrap() } else { GridConfig::DEFAULT };
        let o = CellCoord::new(-3, 5);
        let (a, b, c) = (
            build(config, o, &stream(sa, na, o, 8, 8)),
            build(config, o, &stream(sb, nb, o, 8, 8)),
            build(config, o, &stream(sc, nc, o, 8, 8)),
        );
        // Commutative, exactly.
        let mut ab = a.clone(); ab.merge(&b);
        let mut ba = b.clone(); ba.merge(&a);
        prop_assert_eq!(state(&ab), state(&ba));
        // Associative wherever no partial sum saturates.
        let mut ab_c = ab.clone(); ab_c.merge(&c);
        let mut bc = b.clone(); bc.merge(&c);
        let mut a_bc = a.clone(); a_bc.merge(&bc);
        let (lo, hi) = (i32::from(config.clamp_min()), i32::from(config.clamp_max()));
        let (s1, s2) = (state(&ab_c), state(&a_bc));
        for (i, (x, y)) in s1.iter().zip(s2.iter()).enumerate() {
            prop_assert_eq!(x.0, y.0);
            prop_assert_eq!(x.2, y.2); // counts never saturate here
            let (ea, eb, ec) = (state(&a)[i].1, state(&b)[i].1, state(&c)[i].1);
            for k in 0..K {
                let (va, vb, vc) = (i32::from(ea[k]), i32::from(eb[k]), i32::from(ec[k]));
                let parts = [va + vb, vb + vc, va + vb + vc];
                if parts.iter().all(|&s| (lo..=hi).contains(&s)) {
                    prop_assert_eq!(x.1[k], y.1[k]);
                    prop_assert_eq!(i32::from(x.1[k]), va + vb + vc);
                } else {
                    prop_assert!((lo..=hi).contains(&i32::from(x.1[k])));
                    prop_assert!((lo..=hi).contains(&i32::from(y.1[k])));
                }
            }
        }
    }

    #[test]
    fn merge_equals_sequential_fusion_where_nothing_clamps(sa in any::<u64>(), sb in any::<u64>(),
        na in 0usize..12, nb in 0usize..12) {
        // Shards add: fusing stream A then B into one grid equals merging grid(A) and
        // grid(B), on every cell where no clamping happened along any of the three ways.
        let config = GridConfig::new(-128, 127).unwrap();
        let o = CellCoord::new(0, 0);
        let (xa, xb) = (stream(sa, na, o, 2, 2), stream(sb, nb, o, 2, 2));
        let mut clamped = std::collections::HashSet::new();
        let mut fuse_all = |g: &mut G, xs: &[(CellCoord, [u8; K])]| {
            for (c, codes) in xs {
                let before = g.cell(*c).unwrap().evidence;
                g.fuse(*c, codes).unwrap();
                let after = g.cell(*c).unwrap().evidence;
                for k in 0..K {
                    let want = i32::from(before[k]) + i32::from(quant::evidence_of_code(codes[k]));
                    if want != i32::from(after[k]) {
                        clamped.insert(*c);
                    }
                }
            }
        };
        let mut seq = G::new(o, config);
        fuse_all(&mut seq, &xa);
        fuse_all(&mut seq, &xb);
        let mut a = G::new(o, config);
        fuse_all(&mut a, &xa);
        let mut b = G::new(o, config);
        fuse_all(&mut b, &xb);
        let mut m = a.clone();
        m.merge(&b);
        let mut compared = 0;
        for ((c, s), (_, q)) in m.cells().zip(seq.cells()) {
            let sum_fits = (0..K).all(|k| {
                let v = i32::from(a.cell(c).unwrap().evidence[k]) + i32::from(b.cell(c).unwrap().evidence[k]);
                (-128..=127).contains(&v)
            });
            if !clamped.contains(&c) && sum_fits {
                prop_assert_eq!(s, q);
                compared += 1;
            }
        }
        prop_assert!(compared > 0 || na + nb > 0);
    }

    #[test]
    fn roll_keeps_overlap_and_clears_the_rest(
        seed in any::<u64>(),
        moves in proptest::collection::vec((-12i32..12, -12i32..12), 1..8),
    ) {
        // Model: a map of global cell -> (evidence, count) restricted to the window.
        let o = CellCoord::new(5, -7);
        let mut g = G::new(o, GridConfig::DEFAULT);
        let mut model: HashMap<CellCoord, ([i8; K], u8)> = HashMap::new();
        let mut origin = o;
        let mut rng = SplitMix64::new(seed);
        for (step, (dx, dy)) in moves.iter().enumerate() {
            for (c, codes) in stream(seed ^ step as u64, 30, origin, 8, 8) {
                g.fuse(c, &codes).unwrap();
                let e = model.entry(c).or_insert(([0; K], 0));
                for k in 0..K {
                    let v = i16::from(e.0[k]) + i16::from(quant::evidence_of_code(codes[k]));
                    e.0[k] = v.clamp(-96, 96) as i8;
                }
                e.1 = e.1.saturating_add(1);
            }
            origin = CellCoord::new(origin.x + dx, origin.y + dy);
            if rng.below(2) == 0 {
                g.roll_to(origin);
            } else {
                // recenter is roll_to(centre - (W/2, H/2))
                g.recenter(CellCoord::new(origin.x + 4, origin.y + 4));
            }
            prop_assert_eq!(g.origin(), origin);
            model.retain(|c, _| c.x >= origin.x && c.y >= origin.y && c.x < origin.x + 8 && c.y < origin.y + 8);
            for (c, s) in g.cells() {
                match model.get(&c) {
                    Some((e, n)) => { prop_assert_eq!(s.evidence, *e); prop_assert_eq!(s.count, *n); }
                    None => { prop_assert_eq!(s.count, 0); prop_assert_eq!(s.evidence, [0; K]); }
                }
            }
            // Cells outside the window are refused.
            prop_assert!(g.cell(CellCoord::new(origin.x - 1, origin.y)).is_err());
            prop_assert!(g.cell(CellCoord::new(origin.x, origin.y + 8)).is_err());
        }
    }
}

/// Merges `cells` as a random binary tree over a random order (both drawn from `seed`).
fn merge_tree(cells: &[CellSum<K>], seed: u64) -> CellSum<K> {
    let mut rng = seed | 1;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut order: Vec<CellSum<K>> = cells.to_vec();
    for i in (1..order.len()).rev() {
        order.swap(i, (next() % (i as u64 + 1)) as usize);
    }
    fn reduce(xs: &[CellSum<K>], next: &mut dyn FnMut() -> u64) -> CellSum<K> {
        match xs.len() {
            0 => CellSum::default(),
            1 => xs[0],
            n => {
                let cut = 1 + (next() % (n as u64 - 1)) as usize;
                let mut a = reduce(&xs[..cut], next);
                a.merge(&reduce(&xs[cut..], next));
                a
            }
        }
    }
    reduce(&order, &mut next)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// The fleet's reduction: shards merged in any order and any tree give the same cell,
    /// bit for bit — also where the clamped grid merge would saturate part-way.
    #[test]
    fn cell_sums_merge_to_the_same_cell_in_any_order_and_grouping(
        shards in proptest::collection::vec(
            (proptest::array::uniform4(-96i8..=96), 1u8..=255, -3000i16..3000, 0u8..=255),
            1..24,
        ),
        orders in proptest::collection::vec(any::<u64>(), 4),
    ) {
        let cells: Vec<CellSum<K>> = shards
            .iter()
            .map(|&(evidence, count, z, n)| {
                CellSum::of_cell(&CellState { evidence, count }, (n > 0).then_some((z, n)))
            })
            .collect();
        let mut in_order = CellSum::default();
        for c in &cells {
            in_order.merge(c);
        }
        let config = GridConfig::DEFAULT;
        for seed in orders {
            let tree = merge_tree(&cells, seed);
            prop_assert_eq!(tree, in_order);
            prop_assert_eq!(tree.state(&config), in_order.state(&config));
            prop_assert_eq!(tree.height(), in_order.height());
        }
        // The bounds apply once, to the exact sum.
        let state = in_order.state(&config);
        for k in 0..K {
            let exact: i64 = shards.iter().map(|s| i64::from(s.0[k])).sum();
            let bounded = exact.clamp(i64::from(config.clamp_min()), i64::from(config.clamp_max()));
            prop_assert_eq!(i64::from(state.evidence[k]), bounded);
        }
        // One shard reads back unchanged.
        let one = cells[0];
        let (e, c, z, n) = shards[0];
        prop_assert_eq!(one.state(&config), CellState { evidence: e, count: c });
        prop_assert_eq!(one.height(), (n > 0).then_some((z, n)));
    }

    /// Where no partial sum clamps, the exact merge is the grid's own `d = d_a + d_b`.
    #[test]
    fn cell_sums_agree_with_the_grid_merge_where_nothing_clamps(
        sa in any::<u64>(), sb in any::<u64>(), na in 0usize..6, nb in 0usize..6,
    ) {
        let config = GridConfig::new(-128, 127).unwrap();
        let o = CellCoord::new(0, 0);
        let (a, b) = (build(config, o, &stream(sa, na, o, 8, 8)), build(config, o, &stream(sb, nb, o, 8, 8)));
        let mut merged = a.clone();
        merged.merge(&b);
        for ((c, x), (_, y)) in a.cells().zip(b.cells()) {
            let mut sum = CellSum::of_cell(&x, None);
            sum.merge(&CellSum::of_cell(&y, None));
            let fits = (0..K).all(|k| (-128..=127).contains(&(i32::from(x.evidence[k]) + i32::from(y.evidence[k]))));
            if fits && x.count as u32 + y.count as u32 <= 255 {
                prop_assert_eq!(sum.state(&config), merged.cell(c).unwrap());
            }
        }
    }
}
