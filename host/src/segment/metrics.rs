//! Segmentation metrics: a K×K confusion matrix over labelled pixels (255 = ignore) and the
//! per-class intersection-over-union derived from it, as in the Cityscapes / mmsegmentation
//! evaluation: `IoU_k = TP_k / (TP_k + FP_k + FN_k)`, accumulated over all pixels of all
//! frames (not averaged per frame), and mIoU the mean over classes that occur in either the
//! ground truth or the prediction (a class absent from both has no defined IoU).

use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES, UNKNOWN_ID};

/// Confusion counts: `counts[gt][pred]`, plus `missed[gt]` for predictions that are no
/// class at all (e.g. 255 from a model that abstains).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    pub counts: [[u64; NUM_CLASSES]; NUM_CLASSES],
    pub missed: [u64; NUM_CLASSES],
}

impl Confusion {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one pixel. Ground truth outside `0..K` (255 = unknown) is ignored; a prediction
    /// outside `0..K` counts as wrong for every class (a false negative of the GT class).
    #[inline]
    pub fn add(&mut self, gt: u8, pred: u8) {
        let g = gt as usize;
        if g >= NUM_CLASSES {
            return;
        }
        if let (Some(row), Some(missed)) = (self.counts.get_mut(g), self.missed.get_mut(g)) {
            match row.get_mut(pred as usize) {
                Some(cell) => *cell += 1,
                None => *missed += 1,
            }
        }
    }

    /// Adds every pixel of a frame (equal lengths; extra pixels of the longer slice are
    /// ignored).
    pub fn add_frame(&mut self, gt: &[u8], pred: &[u8]) {
        for (&g, &p) in gt.iter().zip(pred) {
            self.add(g, p);
        }
    }

    /// Adds another confusion matrix (shards of a parallel evaluation).
    pub fn merge(&mut self, other: &Confusion) {
        for (row, orow) in self.counts.iter_mut().zip(other.counts.iter()) {
            for (c, o) in row.iter_mut().zip(orow.iter()) {
                *c += o;
            }
        }
        for (m, o) in self.missed.iter_mut().zip(other.missed.iter()) {
            *m += o;
        }
    }

    /// Number of labelled (non-ignored) pixels counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum::<u64>() + self.missed.iter().sum::<u64>()
    }

    /// IoU per class in train-id order; `None` where the class occurs neither in the ground
    /// truth nor in the prediction.
    pub fn iou(&self) -> [Option<f64>; NUM_CLASSES] {
        let mut out = [None; NUM_CLASSES];
        for (k, slot) in out.iter_mut().enumerate() {
            let tp = self.counts[k][k];
            let fn_ = self.counts[k].iter().sum::<u64>() - tp + self.missed[k];
            let fp = (0..NUM_CLASSES).map(|g| self.counts[g][k]).sum::<u64>() - tp;
            let union = tp + fp + fn_;
            if union > 0 {
                *slot = Some(tp as f64 / union as f64);
            }
        }
        out
    }

    /// Mean IoU over the classes with a defined IoU; `None` if there is none.
    pub fn miou(&self) -> Option<f64> {
        let defined: Vec<f64> = self.iou().iter().flatten().copied().collect();
        if defined.is_empty() {
            None
        } else {
            Some(defined.iter().sum::<f64>() / defined.len() as f64)
        }
    }

    /// Pixel accuracy over labelled pixels.
    pub fn accuracy(&self) -> Option<f64> {
        let total = self.total();
        if total == 0 {
            return None;
        }
        let tp: u64 = (0..NUM_CLASSES).map(|k| self.counts[k][k]).sum();
        Some(tp as f64 / total as f64)
    }

    /// A serialisable summary (per-class IoU by name, mIoU, accuracy, pixel count).
    pub fn report(&self) -> MetricsReport {
        let iou = self.iou();
        MetricsReport {
            iou: SurfaceClass::ALL
                .iter()
                .map(|c| (c.name().to_string(), iou[c.train_id() as usize]))
                .collect(),
            miou: self.miou(),
            accuracy: self.accuracy(),
            pixels: self.total(),
        }
    }
}

/// What `Confusion::report` returns; stored in model sidecars and evaluation JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsReport {
    /// IoU per class name (`null` where undefined), in train-id order.
    pub iou: Vec<(String, Option<f64>)>,
    pub miou: Option<f64>,
    pub accuracy: Option<f64>,
    pub pixels: u64,
}

impl MetricsReport {
    /// One line for logs: `mIoU 71.2 | obstacle 90.1 road 60.2 ...` (percent).
    pub fn one_line(&self) -> String {
        let pct = |v: Option<f64>| v.map_or("  -  ".to_string(), |v| format!("{:5.1}", v * 100.0));
        let mut s = format!("mIoU {}", pct(self.miou));
        for (name, v) in &self.iou {
            s.push_str(&format!(" | {name} {}", pct(*v)));
        }
        s
    }
}

/// Is `id` a train id that counts (not unknown)?
pub fn is_labelled(id: u8) -> bool {
    id != UNKNOWN_ID && (id as usize) < NUM_CLASSES
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_prediction_is_one() {
        let gt = [0u8, 1, 2, 3, 255, 2];
        let mut c = Confusion::new();
        c.add_frame(&gt, &gt.map(|g| if g == 255 { 0 } else { g }));
        assert_eq!(c.total(), 5);
        assert_eq!(c.iou(), [Some(1.0); 4]);
        assert_eq!(c.miou(), Some(1.0));
    }

    #[test]
    fn hand_computed_iou() {
        // gt:   0 0 1 1 2 255
        // pred: 0 1 1 1 1 3
        let gt = [0u8, 0, 1, 1, 2, 255];
        let pred = [0u8, 1, 1, 1, 1, 3];
        let mut c = Confusion::new();
        c.add_frame(&gt, &pred);
        let iou = c.iou();
        // class 0: tp 1, fn 1, fp 0 -> 1/2
        assert_eq!(iou[0], Some(0.5));
        // class 1: tp 2, fp 2 (gt0->1, gt2->1), fn 0 -> 2/4
        assert_eq!(iou[1], Some(0.5));
        // class 2: tp 0, fn 1 -> 0
        assert_eq!(iou[2], Some(0.0));
        // class 3: only predicted on an ignored pixel -> undefined
        assert_eq!(iou[3], None);
        assert!((c.miou().unwrap() - (0.5 + 0.5 + 0.0) / 3.0).abs() < 1e-12);
        assert!((c.accuracy().unwrap() - 3.0 / 5.0).abs() < 1e-12);
    }

    #[test]
    fn invalid_prediction_is_a_miss_and_merge_adds() {
        let mut a = Confusion::new();
        a.add(1, 9);
        assert_eq!(a.iou()[1], Some(0.0));
        let mut b = Confusion::new();
        b.add(1, 1);
        a.merge(&b);
        assert_eq!(a.iou()[1], Some(0.5));
        assert_eq!(a.total(), 2);
    }

    #[test]
    fn matches_numpy_style_reference() {
        // Reference: the standard fast-hist formula, np.bincount(K*gt+pred), on a
        // pseudo-random frame; computed independently here with a HashMap.
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 24) as u8
        };
        let n = 5000;
        let gt: Vec<u8> = (0..n)
            .map(|_| {
                let v = next() % 5;
                if v == 4 {
                    255
                } else {
                    v
                }
            })
            .collect();
        let pred: Vec<u8> = (0..n).map(|_| next() % 4).collect();
        let mut hist = std::collections::HashMap::new();
        for (&g, &p) in gt.iter().zip(&pred) {
            if g < 4 {
                *hist.entry((g, p)).or_insert(0u64) += 1;
            }
        }
        let mut c = Confusion::new();
        c.add_frame(&gt, &pred);
        for k in 0..4u8 {
            let tp = *hist.get(&(k, k)).unwrap_or(&0) as f64;
            let row: u64 = (0..4u8).map(|p| *hist.get(&(k, p)).unwrap_or(&0)).sum();
            let col: u64 = (0..4u8).map(|g| *hist.get(&(g, k)).unwrap_or(&0)).sum();
            let want = tp / (row as f64 + col as f64 - tp);
            assert!((c.iou()[k as usize].unwrap() - want).abs() < 1e-12);
        }
    }
}
