//! CLEAR MOT events, frame by frame, as py-motmetrics 1.4's `MOTAccumulator.update`.
//!
//! Per frame (Bernardin & Stiefelhagen 2008, in motmetrics' order):
//! 1. every object whose last matched hypothesis is present again (first unmasked box with
//!    that id) and still within `max_distance` (1 − IoU) keeps it: a MATCH, even if a closer
//!    box exists;
//! 2. the remaining objects and hypotheses are matched by the Hungarian method on the
//!    distance matrix (kept rows and columns forbidden, forbidden entries filled as
//!    motmetrics' scipy wrapper fills them); a match whose hypothesis differs from the
//!    object's previous match is a SWITCH, else a MATCH;
//! 3. unmatched objects are MISSes, 4. unmatched hypotheses FPs.
//!
//! From the per-object event sequence come motmetrics' track ratios (MT ≥ 0.8, PT
//! [0.2, 0.8), ML < 0.2 of an object's boxes matched) and fragmentations (tracked → missed
//! transitions between an object's first and last tracked box). The RAW overlaps (which
//! pairs are within `max_distance` in how many frames) feed the IDF1 matching.
//!
//! Ids are compared by value; an id repeated within one frame is not rejected (motmetrics
//! accepts it, TrackEval refuses it), but such input is outside what the references are
//! tested on here.

use std::collections::{BTreeMap, HashMap, HashSet};

use super::{assign_with_gaps, iou_motmetrics, Frame};
use crate::track::assign::CostMatrix;

/// How often ids occur and overlap: motmetrics' `extract_counts_from_df_map`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlaps {
    /// Ground-truth id → number of frames it appears in.
    pub gt_frames: BTreeMap<i64, u64>,
    /// Predicted id → number of frames it appears in.
    pub pred_frames: BTreeMap<i64, u64>,
    /// (ground-truth id, predicted id) → number of box pairs within the match distance.
    pub pairs: BTreeMap<(i64, i64), u64>,
}

/// Event counts of a whole sequence.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClearCounts {
    pub matches: u64,
    pub switches: u64,
    pub false_positives: u64,
    pub misses: u64,
    /// Sum of `1 − IoU` over MATCH and SWITCH events.
    pub distance_sum: f64,
    pub mostly_tracked: u64,
    pub partially_tracked: u64,
    pub mostly_lost: u64,
    pub fragmentations: u64,
    pub overlaps: Overlaps,
}

/// Runs the accumulator over `frames` (ascending) with pairs allowed up to `max_distance`.
pub fn accumulate(frames: &[Frame<'_>], max_distance: f64) -> ClearCounts {
    let mut out = ClearCounts::default();
    // Object id → hypothesis id of its latest match (motmetrics' `m`).
    let mut last_match: HashMap<i64, i64> = HashMap::new();
    // Object id → per-event "tracked" flags in event order (MATCH/SWITCH true, MISS false).
    let mut history: BTreeMap<i64, Vec<bool>> = BTreeMap::new();

    for frame in frames {
        let (no, nh) = (frame.gt.len(), frame.pred.len());
        let oid = |i: usize| frame.gt[i].id;
        let hid = |j: usize| frame.pred[j].id;

        count_frames(&mut out.overlaps.gt_frames, frame.gt.iter().map(|d| d.id));
        count_frames(
            &mut out.overlaps.pred_frames,
            frame.pred.iter().map(|d| d.id),
        );

        // Distances, NaN where the pair is too far apart (motmetrics' `iou_matrix`).
        let mut dist = CostMatrix::from_fn(no, nh, |i, j| {
            let d = 1.0 - iou_motmetrics(frame.gt[i], frame.pred[j]);
            if d <= max_distance {
                d
            } else {
                f64::NAN
            }
        });
        for i in 0..no {
            for j in 0..nh {
                if dist.get(i, j).is_finite() {
                    *out.overlaps.pairs.entry((oid(i), hid(j))).or_insert(0) += 1;
                }
            }
        }

        let mut gt_done = vec![false; no];
        let mut pred_done = vec![false; nh];
        let mut events: Vec<(i64, bool)> = Vec::with_capacity(no);
        if no > 0 && nh > 0 {
            // 1. Keep last frame's partners that are still close enough.
            for (i, done) in gt_done.iter_mut().enumerate() {
                let Some(&previous) = last_match.get(&oid(i)) else {
                    continue;
                };
                let Some(j) = (0..nh).find(|&j| !pred_done[j] && hid(j) == previous) else {
                    continue;
                };
                let d = dist.get(i, j);
                if d.is_finite() {
                    *done = true;
                    pred_done[j] = true;
                    out.matches += 1;
                    out.distance_sum += d;
                    events.push((oid(i), true));
                }
            }
            // 2. Hungarian on the rest.
            for (i, &row_done) in gt_done.iter().enumerate() {
                for (j, &col_done) in pred_done.iter().enumerate() {
                    if row_done || col_done {
                        dist.set(i, j, f64::NAN);
                    }
                }
            }
            for (i, j) in assign_with_gaps(&dist) {
                let d = dist.get(i, j);
                let (o, h) = (oid(i), hid(j));
                let switch = last_match.get(&o).is_some_and(|&previous| previous != h);
                if switch {
                    out.switches += 1;
                } else {
                    out.matches += 1;
                }
                out.distance_sum += d;
                events.push((o, true));
                gt_done[i] = true;
                pred_done[j] = true;
                last_match.insert(o, h);
            }
        }
        // 3. Misses, 4. false positives.
        for (i, _) in gt_done.iter().enumerate().filter(|(_, done)| !**done) {
            out.misses += 1;
            events.push((oid(i), false));
        }
        out.false_positives += pred_done.iter().filter(|done| !**done).count() as u64;
        for (o, tracked) in events {
            history.entry(o).or_default().push(tracked);
        }
    }

    for flags in history.values() {
        let tracked = flags.iter().filter(|t| **t).count();
        // pandas' `tracked.div(obj_frequencies)`: the same f64 division.
        let ratio = tracked as f64 / flags.len() as f64;
        if ratio >= 0.8 {
            out.mostly_tracked += 1;
        } else if ratio >= 0.2 {
            out.partially_tracked += 1;
        } else {
            out.mostly_lost += 1;
        }
        if let (Some(first), Some(last)) = (
            flags.iter().position(|t| *t),
            flags.iter().rposition(|t| *t),
        ) {
            out.fragmentations += (first + 1..=last)
                .filter(|&k| flags[k - 1] && !flags[k])
                .count() as u64;
        }
    }
    out
}

/// Adds one frame to the frame count of every distinct id in `ids`.
fn count_frames(counts: &mut BTreeMap<i64, u64>, ids: impl Iterator<Item = i64>) {
    for id in ids.collect::<HashSet<i64>>() {
        *counts.entry(id).or_insert(0) += 1;
    }
}
