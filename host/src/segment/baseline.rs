//! The pixel-colour baseline: a per-pixel classifier on RGB alone (no spatial context).
//!
//! A colour histogram per class over RGB quantised to 32 levels per channel (32³ bins),
//! counted from labelled pixels; a pixel is assigned the class with the most counts in its
//! bin (the maximum-a-posteriori class under the empirical joint distribution), falling back
//! to 16 and then 8 levels for bins never seen in training. If the synthetic textures made
//! road, sidewalk and crossing separable by colour, this would score close to the CNN; the
//! segmentation issue requires the CNN to beat it by at least 15 mIoU points.

use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::NUM_CLASSES;

use super::dataset::Sample;
use super::metrics::Confusion;

const LEVELS: [u32; 3] = [32, 16, 8];

/// The fitted colour classifier.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ColourBaseline {
    /// Per quantisation level: `bins³ × K` counts.
    tables: Vec<Vec<u32>>,
}

fn bin(px: &[u8], levels: u32) -> usize {
    let q = |v: u8| (v as u32 * levels / 256) as usize;
    let l = levels as usize;
    (q(px[0]) * l + q(px[1])) * l + q(px[2])
}

impl ColourBaseline {
    /// Fits on the labelled pixels of `samples`; `use_gt` takes the dense ground truth
    /// instead of the training labels.
    pub fn fit(samples: &[Sample], use_gt: bool) -> ColourBaseline {
        let mut tables: Vec<Vec<u32>> = LEVELS
            .iter()
            .map(|&l| vec![0u32; (l * l * l) as usize * NUM_CLASSES])
            .collect();
        for s in samples {
            let labels = if use_gt {
                s.truth.as_deref()
            } else {
                Some(s.labels.as_slice())
            };
            let Some(labels) = labels else { continue };
            for (px, &l) in s.rgb.chunks_exact(3).zip(labels) {
                if (l as usize) < NUM_CLASSES {
                    for (t, &lv) in tables.iter_mut().zip(LEVELS.iter()) {
                        t[bin(px, lv) * NUM_CLASSES + l as usize] += 1;
                    }
                }
            }
        }
        ColourBaseline { tables }
    }

    /// The class of one RGB pixel (0 if nothing at all was seen).
    pub fn classify(&self, px: &[u8]) -> u8 {
        for (t, &lv) in self.tables.iter().zip(LEVELS.iter()) {
            let b = bin(px, lv) * NUM_CLASSES;
            let counts = &t[b..b + NUM_CLASSES];
            if counts.iter().any(|&c| c > 0) {
                let mut best = 0;
                for k in 1..NUM_CLASSES {
                    if counts[k] > counts[best] {
                        best = k;
                    }
                }
                return best as u8;
            }
        }
        0
    }

    /// Confusion against the ground truth of `samples`.
    pub fn evaluate(&self, samples: &[Sample]) -> Confusion {
        let mut c = Confusion::new();
        for s in samples {
            if let Some(gt) = &s.truth {
                for (px, &g) in s.rgb.chunks_exact(3).zip(gt) {
                    c.add(g, self.classify(px));
                }
            }
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_colours_are_learnt_and_unseen_bins_fall_back() {
        let rgb = vec![250, 10, 10, 10, 250, 10, 10, 10, 250, 200, 200, 200];
        let s = Sample {
            width: 4,
            height: 1,
            rgb: rgb.clone(),
            labels: vec![0, 1, 2, 3],
            truth: Some(vec![0, 1, 2, 3]),
            camera: None,
            origin: "t".into(),
        };
        let b = ColourBaseline::fit(std::slice::from_ref(&s), false);
        assert_eq!(b.evaluate(&[s]).miou(), Some(1.0));
        // A near colour in a bin unseen at 32 levels but seen at 16 or 8.
        assert_eq!(b.classify(&[235, 20, 20]), 0);
    }
}
