//! Training and evaluation frames: images and labels from recordings, at the training
//! resolution, with the camera each was taken with (for [`super::augment`]).
//!
//! # Labels
//!
//! A training label set is a **directory** in the layout of `docs/FORMAT.md` ([`LabelDir`]):
//! the annotation stage's `annotation/d0` or `annotation/ego`, the reprojection stage's D1,
//! or a user's Cityscapes-style `labelTrainIds` images. A relative path is taken relative to
//! each recording (so one argument serves several recordings). Inside it, frame `i` is
//! `labels/{i:06}.png` or, for a flat directory, `{i:06}.png`: 8-bit train ids, 255 =
//! unknown.
//!
//! This module reads only label directories. Any other labels — the `train` command's
//! ground-truth ablations — and the dense truth that validation frames carry come in as a
//! [`FrameLabels`] that `crate::eval` provides and the caller passes in, so nothing here
//! reads `gt/`.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::NUM_CLASSES;

use super::augment::SampleCamera;
use super::{resize_labels, resize_rgb, SegmentError};
use crate::recording::Recording;

/// The label PNG of frame `i` in a label directory `dir` (already resolved against the
/// recording): `dir/labels/{i:06}.png`, or `dir/{i:06}.png` in a flat directory.
pub fn label_frame_path(dir: &Path, i: usize) -> PathBuf {
    let nested = dir.join("labels");
    if nested.is_dir() {
        nested.join(format!("{i:06}.png"))
    } else {
        dir.join(format!("{i:06}.png"))
    }
}

/// One frame at the training resolution.
#[derive(Clone, Debug)]
pub struct Sample {
    pub width: usize,
    pub height: usize,
    /// RGB8 row-major.
    pub rgb: Vec<u8>,
    /// Training labels (train ids, 255 = unknown).
    pub labels: Vec<u8>,
    /// Dense truth to grade against, when the caller passed one in.
    pub truth: Option<Vec<u8>>,
    /// The camera at this resolution, for the virtual-camera augmentation.
    pub camera: Option<SampleCamera>,
    /// `recording-dir:frame` for messages.
    pub origin: String,
}

/// Counts of labelled pixels (at full image resolution), to report label density.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelStats {
    pub pixels: u64,
    pub labelled: u64,
    pub per_class: [u64; NUM_CLASSES],
    /// Labelled pixels whose label differs from the truth they were loaded with.
    pub wrong: u64,
}

impl LabelStats {
    pub fn add(&mut self, o: &LabelStats) {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        self.wrong += o.wrong;
        for (a, b) in self.per_class.iter_mut().zip(o.per_class) {
            *a += b;
        }
    }
    pub fn share(&self) -> f64 {
        if self.pixels == 0 {
            0.0
        } else {
            self.labelled as f64 / self.pixels as f64
        }
    }
}

/// Counts labelled pixels; with a truth also those that disagree with it.
pub fn label_stats(labels: &[u8], truth: Option<&[u8]>) -> LabelStats {
    let mut s = LabelStats {
        pixels: labels.len() as u64,
        ..Default::default()
    };
    for (p, &l) in labels.iter().enumerate() {
        if let Some(c) = s.per_class.get_mut(l as usize) {
            *c += 1;
            s.labelled += 1;
            if truth.is_some_and(|t| t.get(p).is_some_and(|&t| t != l)) {
                s.wrong += 1;
            }
        }
    }
    s
}

/// Reads a train-id label PNG of the given size.
pub fn read_label_png(path: &Path, width: u32, height: u32) -> Result<Vec<u8>, SegmentError> {
    let img = image::open(path)
        .map_err(|e| {
            SegmentError::Dataset(format!("{}: not a readable label PNG: {e}", path.display()))
        })?
        .into_luma8();
    if img.width() != width || img.height() != height {
        return Err(SegmentError::Dataset(format!(
            "{}: expected a {width}×{height} label image, found {}×{}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    Ok(img.into_raw())
}

/// The labels of a recording's camera frames: train ids at the camera's resolution,
/// 255 = unknown.
pub trait FrameLabels: Sync {
    fn frame_labels(&self, i: usize) -> Result<Vec<u8>, SegmentError>;
}

/// A label dataset directory (`docs/FORMAT.md`) for one recording.
#[derive(Clone, Debug)]
pub struct LabelDir {
    dir: PathBuf,
    width: u32,
    height: u32,
}

impl LabelDir {
    /// `dir`, relative to the recording unless absolute; an error if it does not exist.
    pub fn open(rec: &Recording, dir: &Path) -> Result<Self, SegmentError> {
        let dir = if dir.is_absolute() {
            dir.to_path_buf()
        } else {
            rec.root.join(dir)
        };
        if !dir.is_dir() {
            return Err(SegmentError::Dataset(format!(
                "{}: no such label directory (--labels takes a label dataset such as annotation/d0, written by `trackletmapper annotate`, relative to each recording; or gt, oracle-d0, oracle-d0-paper, oracle-ego)",
                dir.display()
            )));
        }
        let cam = &rec.calibration.camera;
        Ok(LabelDir {
            dir,
            width: cam.width,
            height: cam.height,
        })
    }
}

impl FrameLabels for LabelDir {
    fn frame_labels(&self, i: usize) -> Result<Vec<u8>, SegmentError> {
        read_label_png(&label_frame_path(&self.dir, i), self.width, self.height)
    }
}

/// Which frames to load, at what size.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// `[height, width]` of the returned samples.
    pub size: [usize; 2],
    /// Use every n-th frame (1 = all).
    pub stride: usize,
}

/// Loads every (`stride`-th) camera frame of `rec` with its `labels`, in parallel; with
/// `truth` (evaluation's dense ground truth), each sample also carries it and the
/// statistics count the labels that disagree with it. Returns the samples and the label
/// statistics at full resolution.
pub fn load_recording(
    rec: &Recording,
    labels: &dyn FrameLabels,
    truth: Option<&dyn FrameLabels>,
    opts: &LoadOptions,
    progress: &indicatif::ProgressBar,
) -> Result<(Vec<Sample>, LabelStats), SegmentError> {
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let frames: Vec<usize> = (0..rec.camera_times.len())
        .step_by(opts.stride.max(1))
        .collect();
    let [th, tw] = opts.size;
    let camera = SampleCamera::from_calibration(&rec.calibration, tw, th);
    let results: Vec<Result<(Sample, LabelStats), SegmentError>> = frames
        .par_iter()
        .map(|&i| {
            let rgb = rec.image(i)?.into_raw();
            let frame_truth = truth.map(|t| t.frame_labels(i)).transpose()?;
            let l = labels.frame_labels(i)?;
            let stats = label_stats(&l, frame_truth.as_deref());
            progress.inc(1);
            Ok((
                Sample {
                    width: tw,
                    height: th,
                    rgb: resize_rgb(&rgb, w, h, tw, th),
                    labels: resize_labels(&l, w, h, tw, th),
                    truth: frame_truth.map(|t| resize_labels(&t, w, h, tw, th)),
                    camera,
                    origin: format!("{}:{i}", rec.root.display()),
                },
                stats,
            ))
        })
        .collect();
    let mut samples = Vec::with_capacity(results.len());
    let mut stats = LabelStats::default();
    for r in results {
        let (s, st) = r?;
        stats.add(&st);
        samples.push(s);
    }
    Ok((samples, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_frames_resolve_in_flat_and_nested_directories() {
        let dir = tempfile::tempdir().expect("tmp");
        // A flat directory of PNGs (a user's labelTrainIds) ...
        assert_eq!(
            label_frame_path(dir.path(), 7),
            dir.path().join("000007.png")
        );
        // ... or our layout with labels/.
        std::fs::create_dir(dir.path().join("labels")).expect("mkdir");
        assert_eq!(
            label_frame_path(dir.path(), 7),
            dir.path().join("labels/000007.png")
        );
    }
}
