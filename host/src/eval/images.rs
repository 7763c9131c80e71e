//! # Image IoU: predictions or label images against dense ground truth
//!
//! The paper's Table 1 metric: per-class IoU and mIoU over every pixel of the held-out
//! frames, from one confusion matrix accumulated over all frames
//! ([`crate::segment::metrics::Confusion`], the Cityscapes / mmsegmentation rule; ground
//! truth 255 is ignored, a prediction of 255 counts as a miss of the true class).
//!
//! Predictions are a model run through `ort` ([`Predictions::Model`], argmax of its
//! probabilities) or any directory of train-id PNGs ([`Predictions::Labels`]: the
//! `segment` stage's `labels/`, a label dataset such as D1, a user's predictions). Ground
//! truth is the recording's `gt/labels` or a user's Cityscapes-style `labelTrainIds`
//! directory ([`GroundTruth::Dir`], `labels/{i:06}.png` or flat, at the camera's size).
//!
//! [`write_confusion`] writes the matrix as CSV (counts; rows = ground truth, columns =
//! prediction, then "none") and as a picture (row-normalised, one square per cell, darker =
//! more) for people.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;
use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES};

use crate::recording::Recording;
use crate::segment::dataset::{label_frame_path, read_label_png};
use crate::segment::infer::Segmenter;
use crate::segment::metrics::{Confusion, MetricsReport};
use crate::segment::SegmentError;

/// What is graded.
pub enum Predictions<'a> {
    /// A directory of train-id PNGs (`labels/{i:06}.png` or flat).
    Labels(PathBuf),
    /// A model, run on every graded frame.
    Model(&'a mut Segmenter),
}

/// What it is graded against.
#[derive(Clone, Debug)]
pub enum GroundTruth {
    /// The recording's `gt/labels`.
    Recording,
    /// A user's train-id label directory.
    Dir(PathBuf),
}

/// The result over all graded frames.
#[derive(Clone, Debug, Serialize)]
pub struct ImageEval {
    pub frames: usize,
    pub metrics: MetricsReport,
    pub confusion: Confusion,
}

fn ground_truth(rec: &Recording, gt: &GroundTruth, i: usize) -> Result<Vec<u8>, SegmentError> {
    let cam = &rec.calibration.camera;
    match gt {
        GroundTruth::Recording => Ok(super::truth::labels(rec, i)?.into_raw()),
        GroundTruth::Dir(d) => read_label_png(&label_frame_path(d, i), cam.width, cam.height),
    }
}

/// Grades every `stride`-th frame of `rec`; `progress` is called once per frame.
pub fn image_iou(
    rec: &Recording,
    predictions: Predictions<'_>,
    gt: &GroundTruth,
    stride: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<ImageEval, SegmentError> {
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let frames: Vec<usize> = (0..rec.camera_times.len()).step_by(stride.max(1)).collect();
    if frames.is_empty() {
        return Err(SegmentError::Dataset(format!(
            "{}: no camera frames to evaluate",
            rec.root.display()
        )));
    }
    let mut confusion = Confusion::new();
    match predictions {
        Predictions::Labels(dir) => {
            let parts = frames
                .par_iter()
                .map(|&i| {
                    let pred = read_label_png(&label_frame_path(&dir, i), cam.width, cam.height)?;
                    let g = ground_truth(rec, gt, i)?;
                    let mut c = Confusion::new();
                    c.add_frame(&g, &pred);
                    progress();
                    Ok(c)
                })
                .collect::<Vec<Result<_, SegmentError>>>();
            // In frame order, so a bad frame is reported the same way on every run (a
            // parallel collect into `Result` returns whichever error a thread hit first).
            for c in parts {
                confusion.merge(&c?);
            }
        }
        Predictions::Model(seg) => {
            let batch = seg.batch_size(8);
            for chunk in frames.chunks(batch) {
                let images = chunk
                    .par_iter()
                    .map(|&i| rec.image(i).map(|im| im.into_raw()))
                    .collect::<Result<Vec<_>, _>>()?;
                let refs: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
                let probs = seg.predict(&refs, w, h)?;
                for (&i, p) in chunk.iter().zip(&probs) {
                    confusion.add_frame(&ground_truth(rec, gt, i)?, &p.argmax());
                    progress();
                }
            }
        }
    }
    Ok(ImageEval {
        frames: frames.len(),
        metrics: confusion.report(),
        confusion,
    })
}

/// The confusion matrix as CSV: rows = ground truth, columns = prediction, then `none`.
pub fn confusion_csv(c: &Confusion) -> String {
    let names: Vec<&str> = SurfaceClass::ALL.iter().map(|s| s.name()).collect();
    let mut out = format!("ground_truth\\prediction,{},none\n", names.join(","));
    for (k, name) in names.iter().enumerate() {
        let row: Vec<String> = c.counts[k].iter().map(u64::to_string).collect();
        out.push_str(&format!("{name},{},{}\n", row.join(","), c.missed[k]));
    }
    out
}

/// Side of one matrix cell in the picture (pixels).
const CELL_PX: usize = 48;

/// The row-normalised confusion matrix as an RGB picture: one square per (ground truth,
/// prediction) pair, white = 0 … dark blue = the whole row; a class-colour bar on the
/// left (ground truth) and on top (prediction), grey for "none".
pub fn confusion_picture(c: &Confusion) -> (usize, usize, Vec<u8>) {
    let n = NUM_CLASSES + 1;
    let (w, h) = ((n + 1) * CELL_PX, (NUM_CLASSES + 1) * CELL_PX);
    let mut rgb = vec![255u8; w * h * 3];
    let mut paint = |col: usize, row: usize, colour: [u8; 3]| {
        for y in row * CELL_PX + 1..(row + 1) * CELL_PX - 1 {
            for x in col * CELL_PX + 1..(col + 1) * CELL_PX - 1 {
                let p = (y * w + x) * 3;
                rgb[p..p + 3].copy_from_slice(&colour);
            }
        }
    };
    for (k, class) in SurfaceClass::ALL.iter().enumerate() {
        paint(0, k + 1, class.colour());
        paint(k + 1, 0, class.colour());
    }
    paint(n, 0, [128, 128, 128]);
    for g in 0..NUM_CLASSES {
        let row_total: u64 = c.counts[g].iter().sum::<u64>() + c.missed[g];
        for p in 0..n {
            let v = if p < NUM_CLASSES {
                c.counts[g][p]
            } else {
                c.missed[g]
            };
            let share = if row_total > 0 {
                v as f64 / row_total as f64
            } else {
                0.0
            };
            let shade = |full: f64| (255.0 - share * (255.0 - full)).round() as u8;
            paint(p + 1, g + 1, [shade(20.0), shade(40.0), shade(140.0)]);
        }
    }
    (w, h, rgb)
}

/// Writes `dir/confusion-NAME.csv` and `dir/confusion-NAME.png`.
pub fn write_confusion(dir: &Path, name: &str, c: &Confusion) -> Result<(), SegmentError> {
    crate::fsutil::write_bytes_atomic(
        &dir.join(format!("confusion-{name}.csv")),
        confusion_csv(c).as_bytes(),
    )?;
    let (w, h, rgb) = confusion_picture(c);
    crate::segment::infer::write_png(
        &dir.join(format!("confusion-{name}.png")),
        w,
        h,
        image::ExtendedColorType::Rgb8,
        &rgb,
    )
}

/// One Markdown table of IoU rows (percent): `| what | Obstacle | Road | Pedestrian |
/// Crossing | mIoU | frames |`.
pub fn iou_table(rows: &[(String, &ImageEval)]) -> String {
    let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.1}", 100.0 * v));
    let mut s = String::from("| predictions | Obstacle | Road | Pedestrian | Crossing | mIoU | frames |\n|---|---:|---:|---:|---:|---:|---:|\n");
    for (name, e) in rows {
        let cells: Vec<String> = e.metrics.iou.iter().map(|(_, v)| pct(*v)).collect();
        s.push_str(&format!(
            "| {name} | {} | {} | {} |\n",
            cells.join(" | "),
            pct(e.metrics.miou),
            e.frames
        ));
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn csv_rows_are_ground_truth_and_the_picture_has_its_size() {
        let mut c = Confusion::new();
        c.add_frame(&[0, 1, 1, 2, 3, 255], &[0, 1, 2, 2, 255, 1]);
        let csv = confusion_csv(&c);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "ground_truth\\prediction,obstacle,road,pedestrian,crossing,none"
        );
        assert_eq!(lines[2], "road,0,1,1,0,0");
        assert_eq!(lines[4], "crossing,0,0,0,0,1");
        let (w, h, rgb) = confusion_picture(&c);
        assert_eq!((w, h, rgb.len()), (6 * CELL_PX, 5 * CELL_PX, w * h * 3));
    }
}
