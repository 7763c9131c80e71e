//! # Tracking metrics: CLEAR MOT, IDF1 and HOTA of a tracker's output against ground truth
//!
//! [`evaluate`] grades predicted MOT rows against ground-truth MOT rows (both
//! [`Detection`]s; all rows are treated as one class — the caller filters by class). Frames
//! are paired by the `frame` field; a frame with ground truth but no predictions counts
//! its boxes as misses, one with predictions but no ground truth its boxes as false
//! positives. `confidence`, `class` and `visibility` are not read: a reference's loader
//! filters on them, `evaluate` sees what the caller keeps.
//!
//! Every figure is defined as an outside reference computes it, to 1e-6 on the same input:
//!
//! * [`clear`] — CLEAR MOT (MOTA, MOTP, switches, fragmentations, MT/PT/ML) exactly as
//!   py-motmetrics 1.4 `compare_to_groundtruth(gt, dt, 'iou', distth=1 − iou_threshold)`
//!   and `metrics.create().compute(...)`: per frame, matches of the previous frame are kept
//!   while their IoU is still ≥ the threshold, the rest is matched by the Hungarian method on
//!   the distance 1 − IoU, and a match that differs from the object's last match is a switch.
//!   **MOTP is motmetrics' mean matched *distance* 1 − IoU** (0 is perfect), not the
//!   MOTChallenge/TrackEval similarity; `loca` below is the similarity-style figure.
//! * [`identity`] — IDF1, IDP, IDR as motmetrics: one global min-cost bipartite matching of
//!   ground-truth to predicted ids, where a pair's gain is the number of frames in which
//!   their boxes overlap with IoU ≥ the threshold.
//! * [`hota`] — HOTA, DetA, AssA, LocA as TrackEval 1.3 `metrics.HOTA.eval_sequence`,
//!   averaged over α = 0.05, 0.10, …, 0.95 as TrackEval's summary reports them; its
//!   per-frame Hungarian maximises the similarity weighted by the global alignment score.
//!
//! Both references compute IoU on `(x, y, w, h)` as given (corners `x` and `x + w`, no
//! "+1" pixel convention), so one box convention serves all three; the two IoU functions
//! below differ only in how they treat degenerate (zero-area) boxes, as the references do.
//!
//! Every matching goes through [`crate::track::assign::linear_sum_assignment`] (scipy's
//! algorithm and tie-breaking), so ties resolve as in TrackEval and in motmetrics with its
//! scipy solver (the one it picks in our venv; it would prefer `lapsolver` or `lap` if
//! installed, whose ties may resolve differently — the reference script pins `scipy`).
//! Where motmetrics forbids a pair (NaN) its scipy wrapper replaces
//! the entry by a large finite constant and drops such pairs afterwards
//! ([`assign_with_gaps`] does the same, as the constant changes which ties win).
//!
//! ## Empty inputs
//! Nothing panics and nothing is NaN. Where motmetrics would divide by zero (NaN or −∞) the
//! figure follows TrackEval's convention of a denominator clamped to ≥ 1:
//! no ground truth gives `mota = −false_positives` (TrackEval's `(TP − FP − IDSW) /
//! max(1, #gt)`; equal to motmetrics' `1 − (FN + FP + IDSW) / #gt` whenever there is ground
//! truth), `recall = precision = idf1 = idp = idr = 0` on zero denominators, and `motp = 0`
//! when nothing is matched (TrackEval's `LocA = 1` for that case, as a distance). HOTA is
//! TrackEval's own defined value: with no predictions or no ground truth, `hota = deta =
//! assa = 0` and `loca = 1`. Both inputs empty: every count 0, every ratio 0, `loca = 1`.

pub mod clear;
pub mod hota;
pub mod identity;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::recording::Detection;
use crate::track::assign::{linear_sum_assignment, CostMatrix};

/// Settings of [`evaluate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsConfig {
    /// IoU a ground-truth and a predicted box need (≥) to match in CLEAR MOT and IDF1
    /// (motmetrics' `distth = 1 − iou_threshold`). HOTA integrates over its own thresholds.
    pub iou_threshold: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig { iou_threshold: 0.5 }
    }
}

/// The figures of one evaluation. Counts are motmetrics' event counts; ratios are in
/// [0, 1] except MOTA (≤ 1, unbounded below).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackingMetrics {
    /// `1 − (misses + id_switches + false_positives) / num_gt_dets`.
    pub mota: f64,
    /// Mean distance `1 − IoU` over matched pairs (motmetrics' MOTP: 0 is perfect).
    pub motp: f64,
    /// `2 IDTP / (num_gt_dets + num_pred_dets)` after the global id matching.
    pub idf1: f64,
    /// `IDTP / (IDTP + IDFP)`.
    pub idp: f64,
    /// `IDTP / (IDTP + IDFN)`.
    pub idr: f64,
    /// Matches whose predicted id differs from the one the object last matched.
    pub id_switches: u64,
    /// Times a ground-truth track goes from tracked to missed and is tracked again later.
    pub fragmentations: u64,
    /// Matched pairs that are not switches (motmetrics `num_matches`; true positives are
    /// `matches + id_switches`).
    pub matches: u64,
    pub false_positives: u64,
    pub misses: u64,
    /// Ground-truth boxes (motmetrics `num_objects`).
    pub num_gt_dets: u64,
    /// Predicted boxes (motmetrics `num_predictions`).
    pub num_pred_dets: u64,
    /// Distinct ground-truth ids (motmetrics `num_unique_objects`).
    pub num_gt_ids: u64,
    /// Distinct predicted ids.
    pub num_pred_ids: u64,
    /// Ground-truth ids matched in ≥ 80 % of their boxes.
    pub mostly_tracked: u64,
    /// Ground-truth ids matched in 20 % to 80 % of their boxes.
    pub partially_tracked: u64,
    /// Ground-truth ids matched in < 20 % of their boxes.
    pub mostly_lost: u64,
    /// `(matches + id_switches) / num_gt_dets`.
    pub recall: f64,
    /// `(matches + id_switches) / (matches + id_switches + false_positives)`.
    pub precision: f64,
    /// Frames with a ground-truth or a predicted box.
    pub num_frames: u64,
    /// IDTP, IDFP, IDFN of the global id matching.
    pub id_true_positives: u64,
    pub id_false_positives: u64,
    pub id_false_negatives: u64,
    /// HOTA = mean over α of `sqrt(DetA_α · AssA_α)` (TrackEval).
    pub hota: f64,
    /// Detection accuracy `TP / (TP + FN + FP)`, mean over α.
    pub deta: f64,
    /// Association accuracy, mean over α.
    pub assa: f64,
    /// Mean IoU of the HOTA matches, mean over α (1 is perfect).
    pub loca: f64,
    /// Detection recall, precision; association recall, precision (TrackEval, mean over α).
    pub det_re: f64,
    pub det_pr: f64,
    pub ass_re: f64,
    pub ass_pr: f64,
}

/// One camera frame's rows, in input order (the order decides ties, as in the references,
/// which keep file order within a frame).
pub struct Frame<'a> {
    pub gt: Vec<&'a Detection>,
    pub pred: Vec<&'a Detection>,
}

/// Groups rows by `frame`, frames ascending, input order kept within a frame.
pub fn frames<'a>(gt: &'a [Detection], pred: &'a [Detection]) -> Vec<Frame<'a>> {
    let mut by_frame: BTreeMap<u32, Frame<'a>> = BTreeMap::new();
    let empty = || Frame {
        gt: Vec::new(),
        pred: Vec::new(),
    };
    for d in gt {
        by_frame.entry(d.frame).or_insert_with(empty).gt.push(d);
    }
    for d in pred {
        by_frame.entry(d.frame).or_insert_with(empty).pred.push(d);
    }
    by_frame.into_values().collect()
}

/// Grades `pred` against `gt` (see the module documentation for every definition).
pub fn evaluate(gt: &[Detection], pred: &[Detection], cfg: &MetricsConfig) -> TrackingMetrics {
    let frames = frames(gt, pred);
    // motmetrics' `distth`: pairs farther than this (1 − IoU) never match.
    let max_distance = 1.0 - cfg.iou_threshold;
    let clear = clear::accumulate(&frames, max_distance);
    let id = identity::global_matching(&clear.overlaps);
    let hota = hota::hota(&frames);

    let num_gt_dets = clear.matches + clear.switches + clear.misses;
    let num_pred_dets = clear.matches + clear.switches + clear.false_positives;
    let detected = clear.matches + clear.switches;
    let ratio = |num: f64, den: u64| if den == 0 { 0.0 } else { num / den as f64 };
    let mota = if num_gt_dets == 0 {
        // `0 − x`, not `−x`: no ground truth and no predictions give +0, not −0.
        0.0 - clear.false_positives as f64
    } else {
        1.0 - (clear.misses + clear.switches + clear.false_positives) as f64 / num_gt_dets as f64
    };
    let id_tp = num_gt_dets.saturating_sub(id.false_negatives);
    TrackingMetrics {
        mota,
        motp: ratio(clear.distance_sum, detected),
        idf1: ratio(2.0 * id_tp as f64, num_gt_dets + num_pred_dets),
        idp: ratio(id_tp as f64, id_tp + id.false_positives),
        idr: ratio(id_tp as f64, id_tp + id.false_negatives),
        id_switches: clear.switches,
        fragmentations: clear.fragmentations,
        matches: clear.matches,
        false_positives: clear.false_positives,
        misses: clear.misses,
        num_gt_dets,
        num_pred_dets,
        num_gt_ids: clear.overlaps.gt_frames.len() as u64,
        num_pred_ids: clear.overlaps.pred_frames.len() as u64,
        mostly_tracked: clear.mostly_tracked,
        partially_tracked: clear.partially_tracked,
        mostly_lost: clear.mostly_lost,
        recall: ratio(detected as f64, num_gt_dets),
        precision: ratio(detected as f64, detected + clear.false_positives),
        num_frames: frames.len() as u64,
        id_true_positives: id_tp,
        id_false_positives: id.false_positives,
        id_false_negatives: id.false_negatives,
        hota: hota.hota,
        deta: hota.deta,
        assa: hota.assa,
        loca: hota.loca,
        det_re: hota.det_re,
        det_pr: hota.det_pr,
        ass_re: hota.ass_re,
        ass_pr: hota.ass_pr,
    }
}

/// IoU as motmetrics' `distances.boxiou`: a zero intersection gives 0 (even for
/// degenerate boxes), otherwise intersection / union.
pub(crate) fn iou_motmetrics(a: &Detection, b: &Detection) -> f64 {
    let (a_max_x, a_max_y) = (a.left + a.width, a.top + a.height);
    let (b_max_x, b_max_y) = (b.left + b.width, b.top + b.height);
    let i_w = (a_max_x.min(b_max_x) - a.left.max(b.left)).max(0.0);
    let i_h = (a_max_y.min(b_max_y) - a.top.max(b.top)).max(0.0);
    let i_vol = i_w * i_h;
    let a_vol = (a_max_x - a.left).max(0.0) * (a_max_y - a.top).max(0.0);
    let b_vol = (b_max_x - b.left).max(0.0) * (b_max_y - b.top).max(0.0);
    let u_vol = a_vol + b_vol - i_vol;
    if i_vol == 0.0 {
        0.0
    } else {
        i_vol / u_vol
    }
}

/// IoU as TrackEval's `_calculate_box_ious(…, box_format='xywh')`: boxes or unions with
/// area ≤ machine epsilon overlap nothing.
pub(crate) fn iou_trackeval(a: &Detection, b: &Detection) -> f64 {
    let eps = f64::EPSILON;
    let (a_x1, a_y1) = (a.left + a.width, a.top + a.height);
    let (b_x1, b_y1) = (b.left + b.width, b.top + b.height);
    let inter_w = (a_x1.min(b_x1) - a.left.max(b.left)).max(0.0);
    let inter_h = (a_y1.min(b_y1) - a.top.max(b.top)).max(0.0);
    let mut intersection = inter_w * inter_h;
    let area_a = (a_x1 - a.left) * (a_y1 - a.top);
    let area_b = (b_x1 - b.left) * (b_y1 - b.top);
    let mut union = area_a + area_b - intersection;
    if area_a <= eps || area_b <= eps || union <= eps {
        intersection = 0.0;
    }
    if union <= eps {
        union = 1.0;
    }
    let iou = intersection / union;
    // Non-finite coordinates: such a box matches nothing (scipy would reject the NaN).
    if iou.is_finite() {
        iou
    } else {
        0.0
    }
}

/// motmetrics' `lap.linear_sum_assignment` with the scipy solver: non-finite entries are
/// forbidden pairs. They are replaced by `2 r c + 1` (`r` = min(rows, cols), `c` = largest
/// finite |entry| + 1; all zeros if no entry is finite), the full problem is solved, and
/// pairs on forbidden entries are dropped. Sorted by row.
pub(crate) fn assign_with_gaps(cost: &CostMatrix) -> Vec<(usize, usize)> {
    let (rows, cols) = (cost.rows(), cost.cols());
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    let mut largest: Option<f64> = None;
    let mut all_finite = true;
    for r in 0..rows {
        for c in 0..cols {
            let v = cost.get(r, c);
            if v.is_finite() {
                largest = Some(largest.map_or(v.abs(), |m: f64| m.max(v.abs())));
            } else {
                all_finite = false;
            }
        }
    }
    let pairs = if all_finite {
        linear_sum_assignment(cost)
    } else {
        let fill = largest.map(|m| (2 * rows.min(cols)) as f64 * (m + 1.0) + 1.0);
        let finite = CostMatrix::from_fn(rows, cols, |r, c| {
            let v = cost.get(r, c);
            match fill {
                None => 0.0,
                Some(_) if v.is_finite() => v,
                Some(big) => big,
            }
        });
        linear_sum_assignment(&finite)
    };
    pairs
        .into_iter()
        .filter(|&(r, c)| cost.get(r, c).is_finite())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(frame: u32, id: i64, left: f64, top: f64, width: f64, height: f64) -> Detection {
        Detection {
            frame,
            id,
            left,
            top,
            width,
            height,
            confidence: 1.0,
            class: 1,
            visibility: 1.0,
        }
    }

    /// Two objects side by side for `n` frames, ids 1 and 2.
    fn two_tracks(n: u32) -> Vec<Detection> {
        (1..=n)
            .flat_map(|f| {
                let x = f as f64 * 2.0;
                [
                    row(f, 1, x, 10.0, 20.0, 40.0),
                    row(f, 2, x + 100.0, 10.0, 20.0, 40.0),
                ]
            })
            .collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn perfect_tracking_scores_one() {
        let gt = two_tracks(10);
        // Other id numbers: identity is up to relabelling.
        let pred: Vec<Detection> = gt
            .iter()
            .map(|d| Detection {
                id: d.id + 40,
                ..d.clone()
            })
            .collect();
        let m = evaluate(&gt, &pred, &MetricsConfig::default());
        assert_eq!(m.mota, 1.0);
        assert_eq!(m.motp, 0.0);
        assert_eq!((m.idf1, m.idp, m.idr), (1.0, 1.0, 1.0));
        assert_eq!((m.hota, m.deta, m.assa, m.loca), (1.0, 1.0, 1.0, 1.0));
        assert_eq!(
            (m.matches, m.id_switches, m.misses, m.false_positives),
            (20, 0, 0, 0)
        );
        assert_eq!((m.num_gt_ids, m.num_pred_ids, m.mostly_tracked), (2, 2, 2));
        assert_eq!((m.fragmentations, m.mostly_lost, m.num_frames), (0, 0, 10));
    }

    #[test]
    fn all_misses() {
        let gt = two_tracks(5);
        // Predictions far away from every object.
        let pred: Vec<Detection> = gt
            .iter()
            .map(|d| Detection {
                top: d.top + 500.0,
                ..d.clone()
            })
            .collect();
        let m = evaluate(&gt, &pred, &MetricsConfig::default());
        assert_eq!((m.matches, m.misses, m.false_positives), (0, 10, 10));
        // 1 − (10 + 0 + 10) / 10.
        assert_eq!(m.mota, -1.0);
        assert_eq!(
            (m.motp, m.idf1, m.recall, m.precision),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!((m.hota, m.deta, m.assa), (0.0, 0.0, 0.0));
        assert_eq!((m.mostly_lost, m.mostly_tracked), (2, 0));

        let nothing = evaluate(&gt, &[], &MetricsConfig::default());
        assert_eq!((nothing.misses, nothing.mota, nothing.hota), (10, 0.0, 0.0));
        assert_eq!(nothing.loca, 1.0);
    }

    #[test]
    fn one_id_switch() {
        // One object over 6 frames; the tracker calls it 7 for frames 1–3 and 8 after.
        let gt: Vec<Detection> = (1..=6).map(|f| row(f, 1, 0.0, 0.0, 10.0, 10.0)).collect();
        let pred: Vec<Detection> = gt
            .iter()
            .map(|d| Detection {
                id: if d.frame <= 3 { 7 } else { 8 },
                ..d.clone()
            })
            .collect();
        let m = evaluate(&gt, &pred, &MetricsConfig::default());
        assert_eq!(
            (m.matches, m.id_switches, m.misses, m.false_positives),
            (5, 1, 0, 0)
        );
        assert!(close(m.mota, 1.0 - 1.0 / 6.0));
        // Best id pairing keeps 3 of 6 frames: IDF1 = 2·3 / (6 + 6).
        assert!(close(m.idf1, 0.5));
        assert_eq!(m.id_true_positives, 3);
        // HOTA: every α matches all 6 boxes (DetA 1); AssA = (3·3/6 + 3·3/6)/6 = 0.5.
        assert_eq!(m.deta, 1.0);
        assert!(close(m.assa, 0.5));
        assert!(close(m.hota, 0.5f64.sqrt()));
    }

    #[test]
    fn a_kept_match_beats_a_better_new_one() {
        // Frame 2: the object's previous partner (id 5, IoU 0.6) is kept although id 6
        // overlaps perfectly; id 6 is a false positive, no switch.
        let gt = vec![
            row(1, 1, 0.0, 0.0, 10.0, 10.0),
            row(2, 1, 0.0, 0.0, 10.0, 10.0),
        ];
        let pred = vec![
            row(1, 5, 0.0, 0.0, 10.0, 10.0),
            row(2, 5, 0.0, 0.0, 10.0, 6.0),
            row(2, 6, 0.0, 0.0, 10.0, 10.0),
        ];
        let m = evaluate(&gt, &pred, &MetricsConfig::default());
        assert_eq!((m.matches, m.id_switches, m.false_positives), (2, 0, 1));
        assert!(close(m.motp, (0.0 + 0.4) / 2.0));
    }

    #[test]
    fn fragmentation_counts_gaps_inside_a_track() {
        // Tracked, missed, missed, tracked, missed, tracked, missed (trailing miss: no frag).
        let gt: Vec<Detection> = (1..=7).map(|f| row(f, 1, 0.0, 0.0, 10.0, 10.0)).collect();
        let pred: Vec<Detection> = gt
            .iter()
            .filter(|d| [1, 4, 6].contains(&d.frame))
            .map(|d| Detection { id: 3, ..d.clone() })
            .collect();
        let m = evaluate(&gt, &pred, &MetricsConfig::default());
        assert_eq!((m.fragmentations, m.misses, m.matches), (2, 4, 3));
        // 3 of 7 tracked: partially tracked.
        assert_eq!(
            (m.partially_tracked, m.mostly_tracked, m.mostly_lost),
            (1, 0, 0)
        );
    }

    #[test]
    fn empty_inputs_give_defined_values() {
        let cfg = MetricsConfig::default();
        let m = evaluate(&[], &[], &cfg);
        for v in [m.mota, m.motp, m.idf1, m.idp, m.idr, m.hota, m.deta, m.assa] {
            assert_eq!(v, 0.0);
        }
        assert_eq!(m.loca, 1.0);
        assert_eq!((m.num_gt_dets, m.num_pred_dets, m.num_frames), (0, 0, 0));

        let pred = two_tracks(3);
        let fp_only = evaluate(&[], &pred, &cfg);
        assert_eq!((fp_only.false_positives, fp_only.mota), (6, -6.0));
        assert_eq!((fp_only.idf1, fp_only.hota, fp_only.loca), (0.0, 0.0, 1.0));
        assert!(serde_json::to_string(&fp_only).is_ok());
    }

    #[test]
    fn the_two_ious_agree_on_ordinary_boxes_and_on_degenerate_ones() {
        let a = row(1, 1, 0.0, 0.0, 10.0, 10.0);
        let b = row(1, 2, 5.0, 0.0, 10.0, 10.0);
        assert!(close(iou_motmetrics(&a, &b), 50.0 / 150.0));
        assert!(close(iou_trackeval(&a, &b), 50.0 / 150.0));
        let flat = row(1, 3, 0.0, 0.0, 10.0, 0.0);
        assert_eq!(iou_motmetrics(&a, &flat), 0.0);
        assert_eq!(iou_trackeval(&a, &flat), 0.0);
    }

    #[test]
    fn assign_with_gaps_drops_forbidden_pairs() {
        let nan = f64::NAN;
        // Only (0, 1) is allowed; scipy on the filled matrix still returns two pairs.
        let cost = CostMatrix::from_fn(2, 2, |r, c| if (r, c) == (0, 1) { 0.3 } else { nan });
        assert_eq!(assign_with_gaps(&cost), vec![(0, 1)]);
        let none = CostMatrix::new(2, 3, nan);
        assert!(assign_with_gaps(&none).is_empty());
    }
}
