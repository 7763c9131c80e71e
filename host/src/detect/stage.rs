//! The `detect` stage: every camera frame of a recording through a [`YoloDetector`], in
//! batches, into `detections/det.txt` (written once, atomically, at the end). Boxes that
//! clip to zero area in the image (entirely inside the letterbox padding) are dropped.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

use super::{decode_nms, to_detection, DetectError, Letterbox, PostprocessOptions, YoloDetector};
use crate::recording::{layout, Detection, Recording};

#[derive(Clone, Debug)]
pub struct DetectOptions {
    pub post: PostprocessOptions,
    /// Frames per inference batch (a model with a fixed batch size overrides it).
    pub batch: usize,
    /// Output file (default `RECORDING/detections/det.txt`).
    pub out: Option<PathBuf>,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            post: PostprocessOptions::default(),
            batch: 8,
            out: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DetectSummary {
    pub frames: usize,
    pub detections: usize,
    pub pedestrians: usize,
    pub vehicles: usize,
    pub seconds: f64,
    pub frames_per_second: f64,
    pub out: PathBuf,
}

/// Detects objects in every camera frame of `rec` and writes `det.txt`.
pub fn detect_recording(
    rec: &Recording,
    detector: &mut YoloDetector,
    opts: &DetectOptions,
    bar: &indicatif::ProgressBar,
) -> Result<DetectSummary, DetectError> {
    if let Some(c) = detector.classes {
        if opts.post.class_map.max_class() >= c {
            return Err(DetectError::Model {
                path: detector.path.clone(),
                reason: format!(
                    "the class map names class {} but the model has {c} classes",
                    opts.post.class_map.max_class()
                ),
            });
        }
    }
    let batch = detector.fixed_batch.unwrap_or(opts.batch.max(1));
    let frames = rec.camera_times.len();
    let cam = &rec.calibration.camera;
    let letterbox = Letterbox::new([cam.width as usize, cam.height as usize], detector.input_wh);
    let plane = 3 * detector.input_wh[0] * detector.input_wh[1];
    bar.set_length(frames as u64);
    let start = Instant::now();
    let mut dets: Vec<Detection> = Vec::new();
    for first in (0..frames).step_by(batch) {
        let ids: Vec<usize> = (first..(first + batch).min(frames)).collect();
        let tensors: Vec<Vec<f32>> = ids
            .par_iter()
            .map(|&i| {
                let img = rec.image(i)?;
                let mut t = Vec::with_capacity(plane);
                letterbox.tensor_into(img.as_raw(), &mut t);
                Ok(t)
            })
            .collect::<Result<_, DetectError>>()?;
        // A fixed-batch model gets its last batch padded with grey frames.
        let n = if detector.fixed_batch.is_some() {
            batch
        } else {
            ids.len()
        };
        let mut input = Vec::with_capacity(n * plane);
        for t in &tensors {
            input.extend_from_slice(t);
        }
        input.resize(n * plane, f32::from(super::PAD_VALUE) / 255.0);
        let (classes, anchors, out) = detector.run(input, n)?;
        let per_image = (4 + classes) * anchors;
        for (k, &i) in ids.iter().enumerate() {
            let slice = out.get(k * per_image..(k + 1) * per_image).unwrap_or(&[]);
            for b in decode_nms(slice, classes, anchors, &opts.post) {
                let xyxy = letterbox.to_image(&b.xyxy);
                // A box entirely in the letterbox padding clips to nothing: not an object.
                if xyxy[2] > xyxy[0] && xyxy[3] > xyxy[1] {
                    dets.push(to_detection(i as u32 + 1, &xyxy, &b));
                }
            }
        }
        bar.inc(ids.len() as u64);
    }
    let seconds = start.elapsed().as_secs_f64();
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| rec.path(layout::DETECTIONS));
    crate::fsutil::remove_stale_temps_of(&out)?;
    crate::recording::write_mot(&out, &dets)?;
    let pedestrians = dets.iter().filter(|d| d.class == 1).count();
    Ok(DetectSummary {
        frames,
        detections: dets.len(),
        pedestrians,
        vehicles: dets.len() - pedestrians,
        seconds,
        frames_per_second: frames as f64 / seconds.max(1e-9),
        out,
    })
}
