//! Quality of a label dataset against the dense ground truth (`gt/labels`).
//!
//! Per class `c`, over every pixel of every frame:
//! * precision = labelled `c` and ground truth `c` / labelled `c` — ground truth 255
//!   (sky, no surface) counts against the label: a sky pixel called obstacle is wrong;
//! * recall = labelled `c` and ground truth `c` / ground truth `c`;
//! * share = labelled pixels / all pixels.
//!
//! With the annotation stage's `sources/` images beside the labels, the same counts are
//! split by what produced each label (ego footprint, pedestrian or vehicle tracklet, their
//! crossing, LiDAR or box obstacle, the reprojected map of D1), which says where the wrong
//! labels come from.

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES};
use trackletmapper_core::footprint::SourceFlags;

use crate::annotate::labels::BOX_OBSTACLE_BIT;
use crate::recording::Recording;
use crate::reproject::stage::MAP_BIT;
use crate::segment::dataset::{label_frame_path, read_label_png};
use crate::segment::metrics::Confusion;
use crate::segment::SegmentError;

/// What produced a label, by the source bits of the annotation stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// Only the robot's own footprint (→ pedestrian).
    Ego,
    /// A pedestrian tracklet (with or without the ego footprint) (→ pedestrian).
    PedestrianTracklet,
    /// Only vehicle tracklets (→ road).
    VehicleTracklet,
    /// A walker (ego or pedestrian) and a vehicle footprint (→ crossing).
    WalkerAndVehicle,
    /// The dense LiDAR obstacle mask (→ obstacle).
    LidarObstacle,
    /// A tracked box only (→ obstacle).
    BoxObstacle,
    /// The map's mesh, reprojected (D1: the map's class).
    Map,
}

impl Origin {
    pub const ALL: [Origin; 7] = [
        Origin::Ego,
        Origin::PedestrianTracklet,
        Origin::VehicleTracklet,
        Origin::WalkerAndVehicle,
        Origin::LidarObstacle,
        Origin::BoxObstacle,
        Origin::Map,
    ];

    /// The origin of a labelled pixel's source bits (`None`: no source bit set).
    pub fn of(bits: u8) -> Option<Origin> {
        let has = |f: SourceFlags| bits & f.0 != 0;
        let walk = has(SourceFlags::EGO) || has(SourceFlags::PEDESTRIAN);
        Some(if has(SourceFlags::OBSTACLE) {
            if bits & BOX_OBSTACLE_BIT != 0 {
                Origin::BoxObstacle
            } else {
                Origin::LidarObstacle
            }
        } else if walk && has(SourceFlags::VEHICLE) {
            Origin::WalkerAndVehicle
        } else if has(SourceFlags::VEHICLE) {
            Origin::VehicleTracklet
        } else if has(SourceFlags::PEDESTRIAN) {
            Origin::PedestrianTracklet
        } else if has(SourceFlags::EGO) {
            Origin::Ego
        } else if bits & MAP_BIT != 0 {
            Origin::Map
        } else {
            return None;
        })
    }
}

/// Precision / recall of one class.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClassQuality {
    pub class: String,
    pub labelled: u64,
    pub correct: u64,
    pub ground_truth: u64,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// Labelled pixels whose ground truth is 255 (no surface, e.g. sky).
    pub on_unknown_ground_truth: u64,
}

/// Where the labels of one origin are right and wrong.
#[derive(Clone, Debug, Serialize)]
pub struct OriginQuality {
    pub origin: Origin,
    pub pixels: u64,
    pub correct: u64,
    pub precision: Option<f64>,
    /// Ground-truth classes of its pixels (train-id order, then 255).
    pub ground_truth: [u64; NUM_CLASSES + 1],
}

/// The quality of a label dataset.
#[derive(Clone, Debug, Serialize)]
pub struct LabelQuality {
    pub frames: usize,
    pub pixels: u64,
    pub labelled: u64,
    pub share: f64,
    pub classes: Vec<ClassQuality>,
    /// Present when the dataset has `sources/` images.
    pub origins: Option<Vec<OriginQuality>>,
    /// `counts[gt][label]` over labelled pixels with known ground truth.
    pub confusion: Confusion,
}

/// Compares the label dataset `dir` (layout of `docs/FORMAT.md`) with `rec`'s ground truth.
pub fn label_quality(rec: &Recording, dir: &Path) -> Result<LabelQuality, SegmentError> {
    let cam = &rec.calibration.camera;
    let n = rec.camera_times.len();
    let sources_dir = dir.join("sources");
    let with_sources = sources_dir.is_dir();
    struct Frame {
        labels: Vec<u8>,
        gt: Vec<u8>,
        sources: Option<Vec<u8>>,
    }
    let per_frame: Vec<Result<Frame, SegmentError>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let labels = read_label_png(&label_frame_path(dir, i), cam.width, cam.height)?;
            let gt = super::truth::labels(rec, i)?.into_raw();
            let sources = if with_sources {
                Some(read_label_png(
                    &sources_dir.join(format!("{i:06}.png")),
                    cam.width,
                    cam.height,
                )?)
            } else {
                None
            };
            Ok(Frame {
                labels,
                gt,
                sources,
            })
        })
        .collect();

    let mut labelled_c = [0u64; NUM_CLASSES];
    let mut correct_c = [0u64; NUM_CLASSES];
    let mut gt_c = [0u64; NUM_CLASSES];
    let mut on_unknown = [0u64; NUM_CLASSES];
    let mut origin_px = [[0u64; NUM_CLASSES + 1]; Origin::ALL.len()];
    let mut origin_correct = [0u64; Origin::ALL.len()];
    let mut confusion = Confusion::new();
    let mut pixels = 0u64;
    for frame in per_frame {
        let f = frame?;
        pixels += f.labels.len() as u64;
        for (p, (&l, &g)) in f.labels.iter().zip(&f.gt).enumerate() {
            if let Some(c) = gt_c.get_mut(g as usize) {
                *c += 1;
            }
            let Some(lc) = labelled_c.get_mut(l as usize) else {
                continue;
            };
            *lc += 1;
            if l == g {
                correct_c[l as usize] += 1;
            }
            if (g as usize) < NUM_CLASSES {
                confusion.add(g, l);
            } else {
                on_unknown[l as usize] += 1;
            }
            if let Some(o) = f
                .sources
                .as_ref()
                .and_then(|s| s.get(p))
                .and_then(|&b| Origin::of(b))
            {
                let k = Origin::ALL.iter().position(|x| *x == o).unwrap_or(0);
                origin_px[k][(g as usize).min(NUM_CLASSES)] += 1;
                origin_correct[k] += (l == g) as u64;
            }
        }
    }
    let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
    let classes = SurfaceClass::ALL
        .iter()
        .map(|c| {
            let k = c.train_id() as usize;
            ClassQuality {
                class: c.name().to_string(),
                labelled: labelled_c[k],
                correct: correct_c[k],
                ground_truth: gt_c[k],
                precision: ratio(correct_c[k], labelled_c[k]),
                recall: ratio(correct_c[k], gt_c[k]),
                on_unknown_ground_truth: on_unknown[k],
            }
        })
        .collect();
    let origins = with_sources.then(|| {
        Origin::ALL
            .iter()
            .enumerate()
            .map(|(k, &origin)| {
                let px: u64 = origin_px[k].iter().sum();
                OriginQuality {
                    origin,
                    pixels: px,
                    correct: origin_correct[k],
                    precision: ratio(origin_correct[k], px),
                    ground_truth: origin_px[k],
                }
            })
            .collect()
    });
    let labelled: u64 = labelled_c.iter().sum();
    Ok(LabelQuality {
        frames: n,
        pixels,
        labelled,
        share: ratio(labelled, pixels).unwrap_or(0.0),
        classes,
        origins,
        confusion,
    })
}

impl LabelQuality {
    /// A Markdown table: one row per class, then one per origin.
    pub fn markdown(&self) -> String {
        let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.1}", 100.0 * v));
        let mut s = format!(
            "{} frames, {:.1} % of pixels labelled\n\n| class | labelled px | precision % | recall % | on gt-unknown px |\n|---|---:|---:|---:|---:|\n",
            self.frames,
            100.0 * self.share
        );
        for c in &self.classes {
            s += &format!(
                "| {} | {} | {} | {} | {} |\n",
                c.class,
                c.labelled,
                pct(c.precision),
                pct(c.recall),
                c.on_unknown_ground_truth
            );
        }
        if let Some(origins) = &self.origins {
            s += "\n| origin | px | precision % | gt obstacle / road / pedestrian / crossing / unknown px |\n|---|---:|---:|---|\n";
            for o in origins {
                let g = o.ground_truth;
                s += &format!(
                    "| {:?} | {} | {} | {} / {} / {} / {} / {} |\n",
                    o.origin,
                    o.pixels,
                    pct(o.precision),
                    g[0],
                    g[1],
                    g[2],
                    g[3],
                    g[4]
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_follows_the_resolution_order() {
        assert_eq!(Origin::of(0), None);
        assert_eq!(Origin::of(SourceFlags::EGO.0), Some(Origin::Ego));
        assert_eq!(
            Origin::of(SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0),
            Some(Origin::PedestrianTracklet)
        );
        assert_eq!(
            Origin::of(SourceFlags::EGO.0 | SourceFlags::VEHICLE.0),
            Some(Origin::WalkerAndVehicle)
        );
        assert_eq!(
            Origin::of(SourceFlags::VEHICLE.0),
            Some(Origin::VehicleTracklet)
        );
        assert_eq!(
            Origin::of(SourceFlags::OBSTACLE.0 | SourceFlags::VEHICLE.0),
            Some(Origin::LidarObstacle)
        );
        assert_eq!(
            Origin::of(SourceFlags::OBSTACLE.0 | BOX_OBSTACLE_BIT),
            Some(Origin::BoxObstacle)
        );
    }
}
