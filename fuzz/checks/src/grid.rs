//! `LogOddsGrid` fuse / fuse_batch / roll_to / recenter / merge / set_config with
//! arbitrary cells, codes and window moves (origins up to the edges of `i32`), against a
//! reference model (a map from global cell to evidence and count).
//!
//! Properties after every operation: every cell of the window holds exactly the model's
//! state (unobserved = zero evidence, count 0); cells outside the window are rejected;
//! evidence stays within the clamp bounds in force at its last update; `observed()` lists
//! exactly the model's observed cells; probabilities are finite and sum to 1, entropy lies
//! in `[0, ln K]`, the class is the argmax (ties to the lowest id); `merge` returns the
//! number of observed cells of the other grid inside both windows.
use std::collections::BTreeMap;

use arbitrary::{Result, Unstructured};
use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid, Observation};
use trackletmapper_core::quant::evidence_of_code;

use crate::gen::{cell_near, origin};

const W: usize = 5;
const H: usize = 4;
const W2: usize = 3;
const H2: usize = 6;
const K: usize = 3;

type Cell = ([i8; K], u8);

/// The reference: sparse state of observed cells + the window.
#[derive(Clone, Debug)]
struct Model {
    origin: CellCoord,
    w: usize,
    h: usize,
    config: GridConfig,
    cells: BTreeMap<(i32, i32), Cell>,
}

fn in_window(o: CellCoord, w: usize, h: usize, c: CellCoord) -> bool {
    let dx = i64::from(c.x) - i64::from(o.x);
    let dy = i64::from(c.y) - i64::from(o.y);
    (0..w as i64).contains(&dx) && (0..h as i64).contains(&dy)
}

fn clamp(cfg: GridConfig, v: i16) -> i8 {
    v.clamp(i16::from(cfg.clamp_min()), i16::from(cfg.clamp_max())) as i8
}

impl Model {
    fn fuse(&mut self, c: CellCoord, codes: &[u8; K]) -> bool {
        if !in_window(self.origin, self.w, self.h, c) {
            return false;
        }
        let e = self.cells.entry((c.x, c.y)).or_insert(([0; K], 0));
        for (d, &code) in e.0.iter_mut().zip(codes) {
            *d = clamp(
                self.config,
                i16::from(*d) + i16::from(evidence_of_code(code)),
            );
        }
        e.1 = e.1.saturating_add(1);
        true
    }
    fn roll_to(&mut self, o: CellCoord) {
        self.origin = o;
        let (w, h) = (self.w, self.h);
        self.cells
            .retain(|&(x, y), _| in_window(o, w, h, CellCoord::new(x, y)));
    }
    fn merge(&mut self, other: &Model) -> usize {
        let mut merged = 0;
        for (&(x, y), &(od, on)) in &other.cells {
            let c = CellCoord::new(x, y);
            if on == 0 || !in_window(self.origin, self.w, self.h, c) {
                continue;
            }
            let cfg = self.config;
            let e = self.cells.entry((x, y)).or_insert(([0; K], 0));
            for (d, &o) in e.0.iter_mut().zip(&od) {
                *d = clamp(cfg, i16::from(*d) + i16::from(o));
            }
            e.1 = e.1.saturating_add(on);
            merged += 1;
        }
        merged
    }
}

fn window_cells(o: CellCoord, w: usize, h: usize) -> impl Iterator<Item = CellCoord> {
    (0..h as i64).flat_map(move |dy| {
        (0..w as i64).filter_map(move |dx| {
            Some(CellCoord::new(
                i32::try_from(i64::from(o.x) + dx).ok()?,
                i32::try_from(i64::from(o.y) + dy).ok()?,
            ))
        })
    })
}

fn compare<const GW: usize, const GH: usize>(g: &LogOddsGrid<GW, GH, K>, m: &Model) {
    assert_eq!(g.origin(), m.origin);
    for c in window_cells(m.origin, GW, GH) {
        let st = g.cell(c).expect("window cell must be addressable");
        let want = m.cells.get(&(c.x, c.y)).copied().unwrap_or(([0; K], 0));
        assert_eq!((st.evidence, st.count), want, "cell {c:?}");
        if st.count == 0 {
            assert_eq!(st.class(), None);
            assert!(st.probabilities().is_none());
        } else {
            let p = st.probabilities().expect("observed");
            let s: f32 = p.iter().sum();
            assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0), "{p:?}");
            assert!((s - 1.0).abs() < 1e-4, "probabilities sum {s}");
            let e = st.entropy().expect("observed");
            assert!(
                e.is_finite() && e >= -1e-5 && e <= (K as f32).ln() + 1e-4,
                "entropy {e}"
            );
            let mut best = 0usize;
            for k in 1..K {
                if st.evidence[k] > st.evidence[best] {
                    best = k;
                }
            }
            assert_eq!(st.class(), Some(best as u8));
        }
    }
    // Just outside the window (where representable).
    let o = m.origin;
    for c in [
        (i64::from(o.x) - 1, i64::from(o.y)),
        (i64::from(o.x) + GW as i64, i64::from(o.y)),
        (i64::from(o.x), i64::from(o.y) - 1),
        (i64::from(o.x), i64::from(o.y) + GH as i64),
    ] {
        if let (Ok(x), Ok(y)) = (i32::try_from(c.0), i32::try_from(c.1)) {
            assert!(
                g.cell(CellCoord::new(x, y)).is_err(),
                "outside cell accepted"
            );
        }
    }
    let observed: Vec<(i32, i32)> = g.observed().map(|(c, _)| (c.x, c.y)).collect();
    let mut want: Vec<(i32, i32)> = m
        .cells
        .iter()
        .filter(|(_, v)| v.1 > 0)
        .map(|(k, _)| *k)
        .collect();
    let mut got = observed.clone();
    got.sort();
    want.sort();
    assert_eq!(got, want, "observed() disagrees with the model");
}

fn config(u: &mut Unstructured<'_>) -> Result<GridConfig> {
    let lo: i8 = u.arbitrary()?;
    let hi: i8 = u.arbitrary()?;
    Ok(match GridConfig::new(lo, hi) {
        Ok(c) => {
            assert!(lo <= 0 && hi >= 0);
            c
        }
        Err(_) => {
            assert!(lo > 0 || hi < 0);
            GridConfig::DEFAULT
        }
    })
}

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let cfg = config(u)?;
    let o = origin(u)?;
    let mut g: LogOddsGrid<W, H, K> = LogOddsGrid::new(o, cfg);
    let mut m = Model {
        origin: o,
        w: W,
        h: H,
        config: cfg,
        cells: BTreeMap::new(),
    };
    let o2 = origin(u)?;
    let mut g2: LogOddsGrid<W2, H2, K> = LogOddsGrid::new(o2, GridConfig::DEFAULT);
    let mut m2 = Model {
        origin: o2,
        w: W2,
        h: H2,
        config: GridConfig::DEFAULT,
        cells: BTreeMap::new(),
    };
    let ops = u.int_in_range(0usize..=64)?;
    for _ in 0..ops {
        match u.int_in_range(0u8..=9)? {
            0..=3 => {
                let c = cell_near(u, m.origin, 8)?;
                let codes: [u8; K] = u.arbitrary()?;
                let r = g.fuse(c, &codes);
                assert_eq!(r.is_ok(), m.fuse(c, &codes), "fuse acceptance of {c:?}");
            }
            4 => {
                let n = u.int_in_range(0usize..=8)?;
                let mut obs = Vec::with_capacity(n);
                for _ in 0..n {
                    obs.push(Observation {
                        cell: cell_near(u, m.origin, 6)?,
                        codes: u.arbitrary()?,
                    });
                }
                let st = g.fuse_batch(&obs);
                let applied = obs.iter().filter(|o| m.fuse(o.cell, &o.codes)).count();
                assert_eq!((st.applied, st.outside), (applied, n - applied));
            }
            5 => {
                let no = if u.ratio(1u8, 4u8)? {
                    origin(u)?
                } else {
                    cell_near(u, m.origin, 7)?
                };
                g.roll_to(no);
                m.roll_to(no);
            }
            6 => {
                let c = cell_near(u, m.origin, 9)?;
                g.recenter(c);
                let no = CellCoord::new(
                    (i64::from(c.x) - (W / 2) as i64).clamp(i32::MIN.into(), i32::MAX.into())
                        as i32,
                    (i64::from(c.y) - (H / 2) as i64).clamp(i32::MIN.into(), i32::MAX.into())
                        as i32,
                );
                assert_eq!(
                    g.origin(),
                    no,
                    "recenter({c:?}): origin = centre - (W/2, H/2), saturating"
                );
                m.roll_to(no);
            }
            7 => {
                // Build up the other shard, then merge it.
                let c = cell_near(u, m2.origin, 6)?;
                let codes: [u8; K] = u.arbitrary()?;
                assert_eq!(g2.fuse(c, &codes).is_ok(), m2.fuse(c, &codes));
                if u.ratio(1u8, 3u8)? {
                    let no = cell_near(u, m.origin, 4)?;
                    g2.roll_to(no);
                    m2.roll_to(no);
                }
            }
            8 => {
                let n = g.merge(&g2);
                assert_eq!(n, m.merge(&m2), "merge count");
            }
            _ => {
                let c = config(u)?;
                g.set_config(c);
                m.config = c;
            }
        }
        compare(&g, &m);
        compare(&g2, &m2);
    }
    Ok(())
}
