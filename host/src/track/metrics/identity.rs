//! The global id matching behind IDF1, IDP and IDR (Ristani et al. 2016), as py-motmetrics
//! 1.4's `id_global_assignment`.
//!
//! Each ground-truth id is matched to at most one predicted id for the whole sequence, so
//! as to minimise IDFP + IDFN. motmetrics builds the `(n_gt + n_pred)²` matrix with a
//! "no partner" slot for every id: pairing ground truth `o` with prediction `h` costs
//! `(frames(h) − overlap) + (frames(o) − overlap)`, leaving `o` alone costs `frames(o)`,
//! leaving `h` alone `frames(h)`, and all other cross entries are forbidden. The optimum's
//! IDFN and IDFP are read off the chosen entries. (The optimal total fixes
//! Σ overlap, so IDFN and IDFP do not depend on how ties are broken.)

use super::assign_with_gaps;
use super::clear::Overlaps;
use crate::track::assign::CostMatrix;

/// IDFP and IDFN of the optimal matching (IDTP is `num_gt_dets − IDFN`, as motmetrics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IdCounts {
    pub false_positives: u64,
    pub false_negatives: u64,
}

pub fn global_matching(overlaps: &Overlaps) -> IdCounts {
    // Sorted ids, as motmetrics' `sorted(ocs.keys())`.
    let gt: Vec<(i64, u64)> = overlaps.gt_frames.iter().map(|(&k, &v)| (k, v)).collect();
    let pred: Vec<(i64, u64)> = overlaps.pred_frames.iter().map(|(&k, &v)| (k, v)).collect();
    let (no, nh) = (gt.len(), pred.len());
    if no + nh == 0 {
        return IdCounts::default();
    }
    let overlap = |r: usize, c: usize| -> u64 {
        overlaps
            .pairs
            .get(&(gt[r].0, pred[c].0))
            .copied()
            .unwrap_or(0)
    };
    // (fp, fn) of entry (r, c); `None` = forbidden (NaN in motmetrics).
    let entry = |r: usize, c: usize| -> Option<(u64, u64)> {
        match (r < no, c < nh) {
            (true, true) => {
                let ex = overlap(r, c);
                Some((pred[c].1.saturating_sub(ex), gt[r].1.saturating_sub(ex)))
            }
            (true, false) => (c - nh == r).then_some((0, gt[r].1)),
            (false, true) => (r - no == c).then_some((pred[c].1, 0)),
            (false, false) => Some((0, 0)),
        }
    };
    let n = no + nh;
    let cost = CostMatrix::from_fn(n, n, |r, c| match entry(r, c) {
        Some((fp, fn_)) => (fp + fn_) as f64,
        None => f64::NAN,
    });
    let mut out = IdCounts::default();
    for (r, c) in assign_with_gaps(&cost) {
        if let Some((fp, fn_)) = entry(r, c) {
            out.false_positives += fp;
            out.false_negatives += fn_;
        }
    }
    out
}
