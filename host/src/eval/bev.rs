//! # BEV map quality: a fused map against the ground-truth surface map
//!
//! The paper's supplementary Table H: per class IoU, precision and recall of the
//! aggregated map against an annotated BEV map. Each **observed** map cell is compared
//! with the ground truth's majority class over the cell's area (sampled on a
//! [`SUBSAMPLES`]² lattice inside the cell; the ground truth is finer, 0.1 m, and not
//! aligned to the map's cells, so a centre sample would call a cell whose centre lies
//! 1 cm past a class boundary wrong although most of it is right). A tie counts the map's
//! class as right if it is among the tied classes. Unobserved map cells are left
//! out, as the paper notes its maps are incomplete — recall here is "of the observed
//! area", and `coverage` says how much of the ground truth's ground the map observed.
//! Cells whose centre is outside the ground truth or unknown there are skipped.

use serde::Serialize;
use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES, UNKNOWN_ID};

use crate::recording::BevMap;

/// Ground-truth samples per map cell side (module doc).
pub const SUBSAMPLES: usize = 4;

/// Per-class scores (fractions, not percent).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ClassScores {
    pub iou: f64,
    pub precision: f64,
    pub recall: f64,
    /// Map cells predicted as this class.
    pub predicted: u64,
    /// Ground-truth cells of this class among the observed ones.
    pub actual: u64,
}

/// The whole comparison.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BevQuality {
    /// Train-id order: Obstacle, Road, Pedestrian, Crossing.
    pub classes: [ClassScores; NUM_CLASSES],
    /// Observed map cells compared.
    pub compared_cells: u64,
    /// Share of compared cells whose class equals the ground truth.
    pub agreement: f64,
    /// Confusion counts `[ground truth][map]`.
    pub confusion: [[u64; NUM_CLASSES]; NUM_CLASSES],
}

/// Compares the train ids of a map (255 = unobserved) with the ground truth.
pub fn bev_quality(map: &BevMap, gt: &BevMap) -> BevQuality {
    let mut confusion = [[0u64; NUM_CLASSES]; NUM_CLASSES];
    for row in 0..map.height {
        for col in 0..map.width {
            let Some(&m) = map.cells.get((row * map.width + col) as usize) else {
                continue;
            };
            if m == UNKNOWN_ID || usize::from(m) >= NUM_CLASSES {
                continue;
            }
            let (cx, cy) = map.cell_centre(col, row);
            let mut votes = [0u32; NUM_CLASSES];
            let n = SUBSAMPLES as f64;
            for i in 0..SUBSAMPLES {
                for j in 0..SUBSAMPLES {
                    let dx = ((i as f64 + 0.5) / n - 0.5) * map.cell_size;
                    let dy = ((j as f64 + 0.5) / n - 0.5) * map.cell_size;
                    if let Some(v) = gt
                        .at(cx + dx, cy + dy)
                        .and_then(|g| votes.get_mut(usize::from(g)))
                    {
                        *v += 1;
                    }
                }
            }
            let best = votes.iter().copied().max().unwrap_or(0);
            if best == 0 {
                continue;
            }
            let m = usize::from(m);
            let g = if votes[m] == best {
                m
            } else {
                votes.iter().position(|&v| v == best).unwrap_or(0)
            };
            confusion[g][m] += 1;
        }
    }
    let total: u64 = confusion.iter().flatten().sum();
    let diag: u64 = (0..NUM_CLASSES).map(|k| confusion[k][k]).sum();
    let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let mut classes = [ClassScores::default(); NUM_CLASSES];
    for (k, c) in classes.iter_mut().enumerate() {
        let tp = confusion[k][k];
        let predicted: u64 = (0..NUM_CLASSES).map(|g| confusion[g][k]).sum();
        let actual: u64 = confusion[k].iter().sum();
        *c = ClassScores {
            iou: ratio(tp, predicted + actual - tp),
            precision: ratio(tp, predicted),
            recall: ratio(tp, actual),
            predicted,
            actual,
        };
    }
    BevQuality {
        classes,
        compared_cells: total,
        agreement: ratio(diag, total),
        confusion,
    }
}

/// The paper's Table H layout (Road, Pedestrian, Crossing; percent) as Markdown rows.
pub fn table_h(name: &str, q: &BevQuality) -> String {
    let cls = [
        SurfaceClass::Road,
        SurfaceClass::Pedestrian,
        SurfaceClass::Crossing,
    ];
    let row = |metric: &str, f: &dyn Fn(&ClassScores) -> f64| {
        let cells: Vec<String> = cls
            .iter()
            .map(|c| format!("{:.1}", 100.0 * f(&q.classes[usize::from(c.train_id())])))
            .collect();
        format!("| {name} | {metric} | {} |", cells.join(" | "))
    };
    [
        "| map | metric | Road | Pedestrian | Crossing |".to_string(),
        "|---|---|---:|---:|---:|".to_string(),
        row("IoU", &|s| s.iou),
        row("Precision", &|s| s.precision),
        row("Recall", &|s| s.recall),
    ]
    .join("\n")
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn counts_against_a_finer_ground_truth() {
        // Ground truth: 0.1 m cells, left half road, right half pedestrian.
        let gt = BevMap {
            origin_x: 0.0,
            origin_y: 0.0,
            cell_size: 0.1,
            width: 8,
            height: 4,
            cells: (0..32).map(|i| if i % 8 < 4 { 1 } else { 2 }).collect(),
        };
        // Map: 0.2 m cells, 4 × 2; one pedestrian cell wrongly road, one unobserved.
        let map = BevMap {
            origin_x: 0.0,
            origin_y: 0.0,
            cell_size: 0.2,
            width: 4,
            height: 2,
            cells: vec![1, 1, 2, 1, 1, 1, 2, 255],
        };
        let q = bev_quality(&map, &gt);
        assert_eq!(q.compared_cells, 7);
        assert_eq!(q.confusion[1][1], 4);
        assert_eq!(q.confusion[2][2], 2);
        assert_eq!(q.confusion[2][1], 1);
        let road = q.classes[1];
        assert!((road.precision - 0.8).abs() < 1e-12);
        assert!((road.recall - 1.0).abs() < 1e-12);
        assert!((q.classes[2].recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((q.agreement - 6.0 / 7.0).abs() < 1e-12);
        assert!(table_h("m", &q).contains("| m | Precision | 80.0 | 100.0 | 0.0 |"));
    }
}
