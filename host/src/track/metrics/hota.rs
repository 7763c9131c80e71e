//! HOTA (Luiten et al., IJCV 2021) as TrackEval 1.3's `metrics.HOTA.eval_sequence`.
//!
//! Two passes over the frames:
//! 1. the global alignment score of every (gt id, predicted id) pair: the sum over frames of
//!    the pair's IoU normalised by its row and column (`sim / (Σ_row + Σ_col − sim)`),
//!    divided by `frames(gt) + frames(pred) − that sum` — a soft Jaccard index of the two
//!    tracks;
//! 2. per frame, the Hungarian method maximising `alignment × IoU`, then for each
//!    α = 0.05, 0.10, …, 0.95 the pairs with IoU ≥ α − ε are that α's true positives.
//!
//! Per α: DetA = TP / (TP + FN + FP); AssA = Σ over matched pairs of
//! `c / (frames(gt) + frames(pred) − c)` (c = the pair's TP count at α), divided by TP;
//! LocA = mean IoU of the TPs; HOTA = √(DetA · AssA). The figures returned are the means
//! over the 19 thresholds, as TrackEval's summary prints them. Like TrackEval, with no
//! predictions or no ground truth at all the result is HOTA = DetA = AssA = 0, LocA = 1;
//! every denominator is clamped to ≥ 1 (LocA's to ≥ 1e-10).
//!
//! Sums run in TrackEval's order (frame by frame); numpy's pairwise summation inside one
//! frame differs from this in the last bits only.

use std::collections::{BTreeMap, HashMap};

use super::{iou_trackeval, Frame};
use crate::track::assign::{linear_sum_assignment, CostMatrix};

/// Number of thresholds: `np.arange(0.05, 0.99, 0.05)`.
pub const NUM_ALPHAS: usize = 19;

/// The thresholds α, computed as numpy's `arange` fills them (`start + i · delta`, with
/// `delta = (start + step) − start`).
pub fn alphas() -> [f64; NUM_ALPHAS] {
    let start = 0.05f64;
    let delta = (start + 0.05) - start;
    let mut a = [0.0; NUM_ALPHAS];
    for (i, slot) in a.iter_mut().enumerate() {
        *slot = start + i as f64 * delta;
    }
    a
}

/// HOTA and its parts, each the mean over the thresholds, plus the per-α HOTA curve.
#[derive(Clone, Debug, PartialEq)]
pub struct HotaResult {
    pub hota: f64,
    pub deta: f64,
    pub assa: f64,
    pub loca: f64,
    pub det_re: f64,
    pub det_pr: f64,
    pub ass_re: f64,
    pub ass_pr: f64,
    pub hota_per_alpha: [f64; NUM_ALPHAS],
}

/// Sets `map[key] = before[key] + v` for every `(key, v)`, reading all values before
/// writing any: numpy's `a[idx] += v` with fancy indices, where a repeated index is added
/// once (the last write wins), not once per repetition.
fn fancy_add<K: std::hash::Hash + Eq + Copy>(map: &mut HashMap<K, f64>, updates: &[(K, f64)]) {
    let new: Vec<(K, f64)> = updates
        .iter()
        .map(|&(k, v)| (k, map.get(&k).copied().unwrap_or(0.0) + v))
        .collect();
    for (k, v) in new {
        map.insert(k, v);
    }
}

pub fn hota(frames: &[Frame<'_>]) -> HotaResult {
    let num_gt_dets: usize = frames.iter().map(|f| f.gt.len()).sum();
    let num_pred_dets: usize = frames.iter().map(|f| f.pred.len()).sum();
    if num_gt_dets == 0 || num_pred_dets == 0 {
        // TrackEval returns before computing the final fields: all zeros, LocA = 1.
        return HotaResult {
            hota: 0.0,
            deta: 0.0,
            assa: 0.0,
            loca: 1.0,
            det_re: 0.0,
            det_pr: 0.0,
            ass_re: 0.0,
            ass_pr: 0.0,
            hota_per_alpha: [0.0; NUM_ALPHAS],
        };
    }
    let alphas = alphas();
    let eps = f64::EPSILON;

    // Similarities per frame, row-major gt × pred.
    let similarity: Vec<CostMatrix> = frames
        .iter()
        .map(|f| {
            CostMatrix::from_fn(f.gt.len(), f.pred.len(), |i, j| {
                iou_trackeval(f.gt[i], f.pred[j])
            })
        })
        .collect();

    // Pass 1: soft co-occurrence of id pairs and per-id frame counts.
    let mut potential: HashMap<(i64, i64), f64> = HashMap::new();
    let mut gt_count: HashMap<i64, f64> = HashMap::new();
    let mut pred_count: HashMap<i64, f64> = HashMap::new();
    for (f, sim) in frames.iter().zip(&similarity) {
        let (ng, np) = (f.gt.len(), f.pred.len());
        let col_sum: Vec<f64> = (0..np)
            .map(|j| (0..ng).fold(0.0, |s, i| s + sim.get(i, j)))
            .collect();
        let row_sum: Vec<f64> = (0..ng)
            .map(|i| (0..np).fold(0.0, |s, j| s + sim.get(i, j)))
            .collect();
        let mut updates = Vec::with_capacity(ng * np);
        for (i, &row) in row_sum.iter().enumerate() {
            for (j, &col) in col_sum.iter().enumerate() {
                let s = sim.get(i, j);
                let denom = col + row - s;
                let sim_iou = if denom > eps { s / denom } else { 0.0 };
                updates.push(((f.gt[i].id, f.pred[j].id), sim_iou));
            }
        }
        fancy_add(&mut potential, &updates);
        let gt_ones: Vec<(i64, f64)> = f.gt.iter().map(|d| (d.id, 1.0)).collect();
        let pred_ones: Vec<(i64, f64)> = f.pred.iter().map(|d| (d.id, 1.0)).collect();
        fancy_add(&mut gt_count, &gt_ones);
        fancy_add(&mut pred_count, &pred_ones);
    }
    let count = |map: &HashMap<i64, f64>, id: i64| map.get(&id).copied().unwrap_or(0.0);
    let alignment = |g: i64, p: i64| -> f64 {
        let pmc = potential.get(&(g, p)).copied().unwrap_or(0.0);
        pmc / (count(&gt_count, g) + count(&pred_count, p) - pmc)
    };

    // Pass 2: per-frame matching and per-α statistics.
    let mut tp = [0.0f64; NUM_ALPHAS];
    let mut fn_ = [0.0f64; NUM_ALPHAS];
    let mut fp = [0.0f64; NUM_ALPHAS];
    let mut loc_sum = [0.0f64; NUM_ALPHAS];
    let mut matches: Vec<HashMap<(i64, i64), f64>> = vec![HashMap::new(); NUM_ALPHAS];
    for (f, sim) in frames.iter().zip(&similarity) {
        let (ng, np) = (f.gt.len(), f.pred.len());
        if ng == 0 {
            fp.iter_mut().for_each(|v| *v += np as f64);
            continue;
        }
        if np == 0 {
            fn_.iter_mut().for_each(|v| *v += ng as f64);
            continue;
        }
        let neg_score = CostMatrix::from_fn(ng, np, |i, j| {
            -(alignment(f.gt[i].id, f.pred[j].id) * sim.get(i, j))
        });
        let pairs = linear_sum_assignment(&neg_score);
        for (a, &alpha) in alphas.iter().enumerate() {
            let kept: Vec<(usize, usize)> = pairs
                .iter()
                .copied()
                .filter(|&(i, j)| sim.get(i, j) >= alpha - eps)
                .collect();
            let n = kept.len() as f64;
            tp[a] += n;
            fn_[a] += ng as f64 - n;
            fp[a] += np as f64 - n;
            if !kept.is_empty() {
                // Python's `sum(...)` over the matched similarities, then `+=`.
                loc_sum[a] += kept.iter().fold(0.0, |s, &(i, j)| s + sim.get(i, j));
                let updates: Vec<((i64, i64), f64)> = kept
                    .iter()
                    .map(|&(i, j)| ((f.gt[i].id, f.pred[j].id), 1.0))
                    .collect();
                fancy_add(&mut matches[a], &updates);
            }
        }
    }

    let mut per = PerAlpha::default();
    for a in 0..NUM_ALPHAS {
        // Sorted pair order, like numpy's row-major sum over the id matrix.
        let sorted: BTreeMap<(i64, i64), f64> = matches[a].iter().map(|(k, v)| (*k, *v)).collect();
        let (mut ass_a, mut ass_re, mut ass_pr) = (0.0, 0.0, 0.0);
        for (&(g, p), &c) in &sorted {
            let (gc, pc) = (count(&gt_count, g), count(&pred_count, p));
            ass_a += c * (c / (gc + pc - c).max(1.0));
            ass_re += c * (c / gc.max(1.0));
            ass_pr += c * (c / pc.max(1.0));
        }
        let tp_den = tp[a].max(1.0);
        per.ass_a[a] = ass_a / tp_den;
        per.ass_re[a] = ass_re / tp_den;
        per.ass_pr[a] = ass_pr / tp_den;
        per.loc_a[a] = loc_sum[a].max(1e-10) / tp[a].max(1e-10);
        per.det_re[a] = tp[a] / (tp[a] + fn_[a]).max(1.0);
        per.det_pr[a] = tp[a] / (tp[a] + fp[a]).max(1.0);
        per.det_a[a] = tp[a] / (tp[a] + fn_[a] + fp[a]).max(1.0);
        per.hota[a] = (per.det_a[a] * per.ass_a[a]).sqrt();
    }
    let mean = |v: &[f64; NUM_ALPHAS]| v.iter().sum::<f64>() / NUM_ALPHAS as f64;
    HotaResult {
        hota: mean(&per.hota),
        deta: mean(&per.det_a),
        assa: mean(&per.ass_a),
        loca: mean(&per.loc_a),
        det_re: mean(&per.det_re),
        det_pr: mean(&per.det_pr),
        ass_re: mean(&per.ass_re),
        ass_pr: mean(&per.ass_pr),
        hota_per_alpha: per.hota,
    }
}

#[derive(Default)]
struct PerAlpha {
    hota: [f64; NUM_ALPHAS],
    det_a: [f64; NUM_ALPHAS],
    ass_a: [f64; NUM_ALPHAS],
    loc_a: [f64; NUM_ALPHAS],
    det_re: [f64; NUM_ALPHAS],
    det_pr: [f64; NUM_ALPHAS],
    ass_re: [f64; NUM_ALPHAS],
    ass_pr: [f64; NUM_ALPHAS],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alphas_are_numpys_arange() {
        let a = alphas();
        assert_eq!(a[0], 0.05);
        assert!((a[18] - 0.95).abs() < 1e-12);
        assert!(a.windows(2).all(|w| w[1] > w[0]));
    }
}
