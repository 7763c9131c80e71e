//! The `segment` stage: run an ONNX model over every camera frame of a recording.
//!
//! Batches of frames go through ONNX Runtime; decoding, resizing and normalisation before,
//! and softmax, class mapping, resizing and PNG encoding after, run on rayon. Outputs (in
//! the stage's output directory, each written atomically):
//!
//! * `probs/{frame:06}.png` — RGBA8 at the camera resolution: channel k is
//!   `round(255 · p_k)` for train id k (R Obstacle, G Road, B Pedestrian, A Crossing).
//!   Lossless PNG, 4 bytes per pixel before compression; consumers renormalise
//!   (`p_k = v_k / Σ v`). Documented in `docs/FORMAT.md`.
//! * `labels/{frame:06}.png` — 8-bit argmax train ids.
//! * `overlays/{frame:06}.png` — the camera image blended 50 % with the class colours
//!   (every `overlay_every`-th frame).
//! * `segment.json` — model, class map, frame count, timing and, when the caller passes the
//!   recording's ground truth (evaluation's [`crate::eval::truth::TruthLabels`]), the
//!   confusion matrix and per-class IoU.
//!
//! Any model with one NCHW float input (3 channels) and one N×K×h×w float output works;
//! when K ≠ 4 a class map (`class_map[k]` = our train id or 255 to drop channel k) must come
//! from the sidecar or the command line.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use trackletmapper_core::classes::{train_id_colour, NUM_CLASSES, UNKNOWN_ID};

use super::dataset::FrameLabels;
use super::metrics::{Confusion, MetricsReport};
use super::runtime::OnnxSegmenter;
use super::{resize_rgb, ModelSidecar, Normalisation, SegmentError};
use crate::recording::Recording;

/// A model ready for inference: the session plus how to feed it and read it.
pub struct Segmenter {
    pub onnx: OnnxSegmenter,
    /// `[height, width]` fed to the model.
    pub input_size: Option<[usize; 2]>,
    pub normalisation: Normalisation,
    pub bgr: bool,
    pub logits: bool,
    /// Output channel → our train id (255 = drop). Length K once known.
    pub class_map: Option<Vec<u8>>,
    pub model_path: PathBuf,
}

/// Per-pixel class probabilities of one frame, quantised: 4 bytes per pixel (train-id order).
#[derive(Clone, Debug, PartialEq)]
pub struct Probabilities {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Probabilities {
    /// Argmax train id per pixel.
    pub fn argmax(&self) -> Vec<u8> {
        self.data
            .chunks_exact(NUM_CLASSES)
            .map(|p| {
                let mut best = 0;
                for k in 1..NUM_CLASSES {
                    if p[k] > p[best] {
                        best = k;
                    }
                }
                best as u8
            })
            .collect()
    }
}

/// Parses `--class-map 0,1,255,2`.
pub fn parse_class_map(text: &str) -> Result<Vec<u8>, SegmentError> {
    text.split(',')
        .enumerate()
        .map(|(i, t)| {
            let v: u8 = t.trim().parse().map_err(|_| {
                SegmentError::ClassMap(format!(
                    "entry {i}: expected a train id 0..=3 or 255, found {t:?}"
                ))
            })?;
            if (v as usize) < NUM_CLASSES || v == UNKNOWN_ID {
                Ok(v)
            } else {
                Err(SegmentError::ClassMap(format!(
                    "entry {i}: expected a train id 0..=3 or 255, found {v}"
                )))
            }
        })
        .collect()
}

impl Segmenter {
    /// Loads `model` and its sidecar (`model.json` if `sidecar` is None and it exists).
    /// `class_map` overrides the sidecar's.
    pub fn load(
        model: &Path,
        sidecar: Option<&Path>,
        class_map: Option<Vec<u8>>,
        threads: usize,
    ) -> Result<Segmenter, SegmentError> {
        let onnx = OnnxSegmenter::load(model, threads)?;
        let sidecar_path = sidecar
            .map(Path::to_path_buf)
            .unwrap_or_else(|| ModelSidecar::path_for(model));
        let sidecar = if sidecar_path.is_file() {
            Some(ModelSidecar::read(&sidecar_path)?)
        } else if sidecar.is_some() {
            return Err(SegmentError::Sidecar {
                path: sidecar_path,
                reason: "file not found".into(),
            });
        } else {
            None
        };
        let input_size = match (onnx.input_hw, &sidecar) {
            (Some(m), Some(s)) if m != s.input_size => {
                return Err(SegmentError::Model {
                    path: model.to_path_buf(),
                    reason: format!(
                        "input is fixed at {}×{} (H×W) but the sidecar {} says {}×{}",
                        m[0],
                        m[1],
                        sidecar_path.display(),
                        s.input_size[0],
                        s.input_size[1]
                    ),
                })
            }
            (Some(m), _) => Some(m),
            (None, Some(s)) => Some(s.input_size),
            (None, None) => None,
        };
        let class_map = class_map.or_else(|| sidecar.as_ref().and_then(|s| s.class_map.clone()));
        let seg = Segmenter {
            input_size,
            normalisation: sidecar
                .as_ref()
                .map(|s| s.normalisation)
                .unwrap_or_default(),
            bgr: sidecar.as_ref().is_some_and(|s| s.channel_order == "BGR"),
            logits: sidecar.as_ref().is_none_or(|s| s.outputs_are_logits),
            class_map,
            model_path: model.to_path_buf(),
            onnx,
        };
        if let Some(k) = seg.onnx.channels {
            seg.check_channels(k)?;
        }
        Ok(seg)
    }

    fn check_channels(&self, k: usize) -> Result<(), SegmentError> {
        match &self.class_map {
            Some(map) if map.len() != k => Err(SegmentError::ClassMap(format!(
                "model {} outputs {k} channels but the class map has {} entries",
                self.model_path.display(),
                map.len()
            ))),
            Some(map) if map.iter().any(|&c| c as usize >= NUM_CLASSES && c != UNKNOWN_ID) => {
                Err(SegmentError::ClassMap(format!(
                    "class map for {}: expected train ids 0..=3 or 255, found {map:?}",
                    self.model_path.display()
                )))
            }
            Some(map) if map.iter().all(|&c| c == UNKNOWN_ID) => Err(SegmentError::ClassMap(
                "the class map drops every channel".into(),
            )),
            None if k != NUM_CLASSES => Err(SegmentError::ClassMap(format!(
                "model {} outputs {k} channels, not our {NUM_CLASSES} (obstacle, road, pedestrian, crossing): give a class map (--class-map with {k} comma-separated train ids, 255 = drop, or \"class_map\" in the sidecar)",
                self.model_path.display()
            ))),
            _ => Ok(()),
        }
    }

    /// The model input size for an image of `w×h`.
    pub fn input_hw(&self, w: usize, h: usize) -> [usize; 2] {
        self.input_size.unwrap_or([h, w])
    }

    /// Largest batch the model accepts (`want` unless the model fixes the batch size).
    pub fn batch_size(&self, want: usize) -> usize {
        self.onnx.fixed_batch.unwrap_or(want.max(1))
    }

    /// Predicts a batch of RGB8 images (all the same size `w×h`); probabilities come back at
    /// that size.
    pub fn predict(
        &mut self,
        images: &[&[u8]],
        w: usize,
        h: usize,
    ) -> Result<Vec<Probabilities>, SegmentError> {
        let n = images.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        let [ih, iw] = self.input_hw(w, h);
        let plane = 3 * ih * iw;
        let mut input = vec![0f32; n * plane];
        let norm = self.normalisation;
        let bgr = self.bgr;
        input
            .par_chunks_mut(plane)
            .zip(images.par_iter())
            .for_each(|(dst, img)| {
                let mut rgb = resize_rgb(img, w, h, iw, ih);
                if bgr {
                    for px in rgb.chunks_exact_mut(3) {
                        px.swap(0, 2);
                    }
                }
                norm.to_chw(&rgb, iw, ih, dst);
            });
        let ([_, k, oh, ow], out) = self.onnx.run(input, n, ih, iw)?;
        self.check_channels(k)?;
        let map: Vec<u8> = self
            .class_map
            .clone()
            .unwrap_or_else(|| (0..k as u8).collect());
        let logits = self.logits;
        let per = k * oh * ow;
        Ok(out
            .par_chunks(per)
            .map(|o| postprocess(o, k, oh, ow, &map, logits, w, h))
            .collect())
    }
}

/// Softmax (if logits) over K channels, class mapping to our 4 classes, bilinear resize of
/// the probabilities to `w×h`, quantisation to u8.
#[allow(clippy::too_many_arguments)]
fn postprocess(
    out: &[f32],
    k: usize,
    oh: usize,
    ow: usize,
    map: &[u8],
    logits: bool,
    w: usize,
    h: usize,
) -> Probabilities {
    let plane = oh * ow;
    // Probabilities in our classes at the output resolution, pixel-major.
    let mut probs = vec![0f32; plane * NUM_CLASSES];
    for p in 0..plane {
        let mut max = f32::NEG_INFINITY;
        for c in 0..k {
            max = max.max(out[c * plane + p]);
        }
        let mut acc = [0f32; NUM_CLASSES];
        let mut total = 0f32;
        for (c, &ours) in map.iter().enumerate().take(k) {
            let v = out[c * plane + p];
            let e = if logits { (v - max).exp() } else { v.max(0.0) };
            if let Some(a) = acc.get_mut(ours as usize) {
                *a += e;
                total += e;
            }
        }
        let dst = &mut probs[p * NUM_CLASSES..(p + 1) * NUM_CLASSES];
        if total > 0.0 && total.is_finite() {
            for (d, a) in dst.iter_mut().zip(acc) {
                *d = a / total;
            }
        } else {
            dst.fill(1.0 / NUM_CLASSES as f32);
        }
    }
    let mut data = vec![0u8; w * h * NUM_CLASSES];
    super::resize_bilinear(
        [ow, oh],
        [w, h],
        NUM_CLASSES,
        |i| probs[i],
        |i, v| data[i] = (v * 255.0).round().clamp(0.0, 255.0) as u8,
    );
    Probabilities {
        width: w,
        height: h,
        data,
    }
}

/// Options of the `segment` stage.
#[derive(Clone, Debug)]
pub struct SegmentOptions {
    pub out_dir: PathBuf,
    pub batch: usize,
    /// Write an overlay for every n-th frame (0 = none).
    pub overlay_every: usize,
    /// Use every n-th frame (1 = all).
    pub stride: usize,
}

/// What `segment.json` records.
#[derive(Clone, Debug, Serialize)]
pub struct SegmentSummary {
    pub recording: PathBuf,
    pub model: PathBuf,
    pub frames: usize,
    pub input_size: [usize; 2],
    pub class_map: Option<Vec<u8>>,
    pub seconds: f64,
    pub frames_per_second: f64,
    pub confusion: Option<Confusion>,
    pub metrics: Option<MetricsReport>,
}

/// Runs `seg` over the camera frames of `rec`.
pub fn segment_recording(
    rec: &Recording,
    seg: &mut Segmenter,
    opts: &SegmentOptions,
    truth: Option<&dyn FrameLabels>,
    progress: &indicatif::ProgressBar,
) -> Result<SegmentSummary, SegmentError> {
    // A killed earlier run's temp files; every output is rewritten (inference is
    // deterministic), so rerunning is resuming.
    crate::fsutil::remove_stale_temps(&opts.out_dir)?;
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let frames: Vec<usize> = (0..rec.camera_times.len())
        .step_by(opts.stride.max(1))
        .collect();
    let batch = seg.batch_size(opts.batch);
    let mut confusion = truth.map(|_| Confusion::new());
    progress.set_length(frames.len() as u64);
    let start = Instant::now();
    for chunk in frames.chunks(batch) {
        let images: Vec<Vec<u8>> = chunk
            .par_iter()
            .map(|&i| rec.image(i).map(|im| im.into_raw()))
            .collect::<Result<_, _>>()?;
        let refs: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
        let probs = seg.predict(&refs, w, h)?;
        let results: Vec<Result<Option<Confusion>, SegmentError>> = chunk
            .par_iter()
            .zip(probs.par_iter())
            .zip(images.par_iter())
            .map(|((&i, p), rgb)| {
                let labels = p.argmax();
                write_png(
                    &opts.out_dir.join(format!("probs/{i:06}.png")),
                    w,
                    h,
                    image::ExtendedColorType::Rgba8,
                    &p.data,
                )?;
                write_png(
                    &opts.out_dir.join(format!("labels/{i:06}.png")),
                    w,
                    h,
                    image::ExtendedColorType::L8,
                    &labels,
                )?;
                if opts.overlay_every > 0 && i % opts.overlay_every == 0 {
                    let overlay = overlay(rgb, &labels);
                    write_png(
                        &opts.out_dir.join(format!("overlays/{i:06}.png")),
                        w,
                        h,
                        image::ExtendedColorType::Rgb8,
                        &overlay,
                    )?;
                }
                truth
                    .map(|t| {
                        let mut c = Confusion::new();
                        c.add_frame(&t.frame_labels(i)?, &labels);
                        Ok(c)
                    })
                    .transpose()
            })
            .collect();
        for r in results {
            if let (Some(total), Some(c)) = (confusion.as_mut(), r?) {
                total.merge(&c);
            }
        }
        progress.inc(chunk.len() as u64);
    }
    let seconds = start.elapsed().as_secs_f64();
    let summary = SegmentSummary {
        recording: rec.root.clone(),
        model: seg.model_path.clone(),
        frames: frames.len(),
        input_size: seg.input_hw(w, h),
        class_map: seg.class_map.clone(),
        seconds,
        frames_per_second: frames.len() as f64 / seconds.max(1e-9),
        metrics: confusion.as_ref().map(Confusion::report),
        confusion,
    };
    let json =
        serde_json::to_string_pretty(&summary).map_err(|e| SegmentError::Dataset(e.to_string()))?;
    crate::fsutil::write_bytes_atomic(&opts.out_dir.join("segment.json"), json.as_bytes())?;
    Ok(summary)
}

/// 50 % blend of the image with the class colours (unknown stays the image).
pub fn overlay(rgb: &[u8], labels: &[u8]) -> Vec<u8> {
    let mut out = rgb.to_vec();
    for (px, &l) in out.chunks_exact_mut(3).zip(labels) {
        if l == UNKNOWN_ID {
            continue;
        }
        let c = train_id_colour(l);
        for (v, cc) in px.iter_mut().zip(c) {
            *v = ((*v as u16 + cc as u16) / 2) as u8;
        }
    }
    out
}

/// Encodes a PNG atomically.
pub fn write_png(
    path: &Path,
    w: usize,
    h: usize,
    color: image::ExtendedColorType,
    data: &[u8],
) -> Result<(), SegmentError> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, w as u32, h as u32, color)
        .map_err(|e| SegmentError::Dataset(format!("{}: PNG encoding: {e}", path.display())))?;
    crate::fsutil::write_bytes_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_map_parsing() {
        assert_eq!(parse_class_map("0, 1,255,3").unwrap(), vec![0, 1, 255, 3]);
        assert!(parse_class_map("0,4").is_err());
        assert!(parse_class_map("x").is_err());
    }

    #[test]
    fn postprocess_softmax_and_mapping() {
        // K = 3 channels on a 1×2 output: channel 0 -> road, 1 -> road, 2 -> dropped.
        let out = [0.0f32, 5.0, 0.0, 0.0, 1.0, 9.0];
        let p = postprocess(&out, 3, 1, 2, &[1, 1, 255], true, 2, 1);
        // Everything that is kept maps to road.
        assert_eq!(&p.data[0..4], &[0, 255, 0, 0]);
        let out4 = [2.0f32, 0.0, 0.0, 0.0];
        let p = postprocess(&out4, 4, 1, 1, &[0, 1, 2, 3], true, 1, 1);
        let e = 2f32.exp();
        let want = (e / (e + 3.0) * 255.0).round() as u8;
        assert_eq!(p.data[0], want);
        assert_eq!(p.argmax(), vec![0]);
    }
}
