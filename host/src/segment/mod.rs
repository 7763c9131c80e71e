//! # Segmentation: train, export and run the ground-surface model
//!
//! The paper trains DeepLabv3+ on sparse trajectory labels (D0) and retrains on dense map
//! reprojections (D1). This module does both on a CPU, in minutes, and runs any ONNX
//! segmentation model through ONNX Runtime:
//!
//! * [`dataset`] — frames of recordings with their labels (`d0`, `d1`, `ego`, or ground
//!   truth), resized to the training resolution.
//! * [`augment`] — the seeded training augmentation: a virtual camera (roll, pitch, focal
//!   length, height), crop, flip, blur, uneven light, exposure, white balance, brightness,
//!   contrast, noise.
//! * [`model`] (feature `train`) — a DeepLabv3+-style network in `burn`: a strided encoder
//!   whose last stage keeps output stride 8 with atrous (dilated) residual blocks, a light
//!   ASPP (1×1, dilated 3×3 branches, image pooling), and a decoder that upsamples ×2 and
//!   fuses the stride-4 skip features before the final ×4 bilinear upsampling.
//! * [`train`] (feature `train`) — weighted cross-entropy (Obstacle 0.2, Road 1,
//!   Pedestrian 1, Crossing 5, Unknown ignored), Adam (1e-3, β = (0.9, 0.999)),
//!   exponential decay 0.9 per epoch (or cosine annealing), checkpoints + resume, per-epoch
//!   validation mIoU, and ONNX export with a JSON sidecar ([`ModelSidecar`]).
//! * [`runtime`] — ONNX Runtime library discovery and a checked session wrapper.
//! * [`infer`] — the `segment` stage: batched inference over a recording, rayon pre- and
//!   post-processing, probabilities as RGBA PNGs (one u8 channel per class) and colour
//!   overlays.
//! * [`baseline`] — the per-pixel RGB colour classifier the CNN must beat.
//! * [`metrics`] — confusion matrix, IoU, mIoU.
//!
//! Pixel convention everywhere: images are RGB8 row-major; model input is NCHW float,
//! `(rgb / 255 − mean) / std` per channel with the sidecar's mean/std; logits are in
//! train-id order (0 Obstacle, 1 Road, 2 Pedestrian, 3 Crossing).
//!
//! Owns: the model — datasets, training, export, ONNX inference. Must not: make labels (it
//! reads label directories other stages wrote) or read `gt/`: ground truth (validation
//! frames, the `gt` / `oracle-*` ablations, the `segment` stage's IoU) comes in as a
//! [`dataset::FrameLabels`] that the caller takes from `crate::eval`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub mod augment;
pub mod baseline;
pub mod config;
pub mod dataset;
pub mod infer;
pub mod metrics;
pub mod runtime;

#[cfg(feature = "train")]
pub mod export;
#[cfg(feature = "train")]
pub mod model;
#[cfg(feature = "train")]
pub mod train;

pub use metrics::{Confusion, MetricsReport};

/// Errors of the segmentation stages. Every variant names the file or the value at fault.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error("ONNX Runtime: {0}")]
    OrtLibrary(String),
    #[error("model {path}: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Sidecar { path: PathBuf, reason: String },
    #[error("shape mismatch: {0}")]
    Shape(String),
    #[error("class map: {0}")]
    ClassMap(String),
    #[error("dataset: {0}")]
    Dataset(String),
    #[error("training: {0}")]
    Train(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
}

/// Per-channel input normalisation: `x = (rgb / 255 − mean) / std`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for Normalisation {
    /// ImageNet statistics, the usual choice for DeepLab-style models.
    fn default() -> Self {
        Normalisation {
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        }
    }
}

impl Normalisation {
    /// Writes `rgb` (row-major RGB8, `w×h`) as CHW floats into `out` (`3·w·h`).
    pub fn to_chw(&self, rgb: &[u8], w: usize, h: usize, out: &mut [f32]) {
        let plane = w * h;
        let scale = [
            1.0 / (255.0 * self.std[0]),
            1.0 / (255.0 * self.std[1]),
            1.0 / (255.0 * self.std[2]),
        ];
        let offset = [
            self.mean[0] / self.std[0],
            self.mean[1] / self.std[1],
            self.mean[2] / self.std[2],
        ];
        // One plane at a time: a plain loop per channel, no per-sample bounds check.
        for (c, dst) in out.chunks_mut(plane.max(1)).take(3).enumerate() {
            for (slot, px) in dst.iter_mut().zip(rgb.chunks_exact(3).take(plane)) {
                *slot = px[c] as f32 * scale[c] - offset[c];
            }
        }
    }
}

/// The JSON file beside every model (`MODEL.json` for `MODEL.onnx`): what the model expects
/// and what it was trained on. User models may come with a hand-written one; only
/// `input_size`, `normalisation` and (when the output has ≠ 4 channels) `class_map` are
/// needed for inference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelSidecar {
    /// `[height, width]` of the model input.
    pub input_size: [usize; 2],
    #[serde(default)]
    pub normalisation: Normalisation,
    /// Channel order of the input tensor (always `"RGB"` for ours).
    #[serde(default = "default_channel_order")]
    pub channel_order: String,
    /// Names of the output channels, in order (ours: obstacle, road, pedestrian, crossing).
    #[serde(default)]
    pub classes: Vec<String>,
    /// For a model whose K output channels are not ours: `class_map[k]` = our train id for
    /// output channel k (0..=3), or 255 to drop that channel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_map: Option<Vec<u8>>,
    /// Whether the outputs are logits (softmax applied at inference) or probabilities.
    #[serde(default = "default_true")]
    pub outputs_are_logits: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub architecture: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameters: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<serde_json::Value>,
}

fn default_channel_order() -> String {
    "RGB".to_string()
}

fn default_true() -> bool {
    true
}

impl ModelSidecar {
    /// The sidecar path of a model: `x.onnx` → `x.json`.
    pub fn path_for(model: &std::path::Path) -> PathBuf {
        model.with_extension("json")
    }

    pub fn read(path: &std::path::Path) -> Result<ModelSidecar, SegmentError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SegmentError::Io(crate::fsutil::PathError::new(path, e)))?;
        let sidecar: ModelSidecar =
            serde_json::from_str(&text).map_err(|e| SegmentError::Sidecar {
                path: path.to_path_buf(),
                reason: format!("line {}, column {}: {e}", e.line(), e.column()),
            })?;
        if sidecar.channel_order != "RGB" && sidecar.channel_order != "BGR" {
            return Err(SegmentError::Sidecar {
                path: path.to_path_buf(),
                reason: format!(
                    "field channel_order: expected \"RGB\" or \"BGR\", found {:?}",
                    sidecar.channel_order
                ),
            });
        }
        if sidecar.input_size[0] == 0 || sidecar.input_size[1] == 0 {
            return Err(SegmentError::Sidecar {
                path: path.to_path_buf(),
                reason: format!(
                    "field input_size: expected positive [height, width], found {:?}",
                    sidecar.input_size
                ),
            });
        }
        Ok(sidecar)
    }

    pub fn write(&self, path: &std::path::Path) -> Result<(), SegmentError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| SegmentError::Sidecar {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        crate::fsutil::write_bytes_atomic(path, text.as_bytes())?;
        Ok(())
    }
}

/// Resizes an RGB8 image bilinearly (half-pixel centres, as OpenCV `INTER_LINEAR`).
pub fn resize_rgb(src: &[u8], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<u8> {
    if sw == dw && sh == dh {
        return src.to_vec();
    }
    let mut out = vec![0u8; dw * dh * 3];
    resize_bilinear(
        [sw, sh],
        [dw, dh],
        3,
        |i| src[i] as f32,
        |i, v| out[i] = round_to_u8(v),
    );
    out
}

/// `v.round().clamp(0.0, 255.0) as u8` without the `roundf` call the baseline x86-64 target
/// makes for `round` (no SSE4.1): the same value for every `f32`, NaN included (→ 0). The
/// fraction `v − trunc(v)` of a float is exact, so comparing it with 0.5 rounds half away
/// from zero exactly as `round` does.
#[inline]
pub(crate) fn round_to_u8(v: f32) -> u8 {
    let t = v as u32; // truncates; negatives and NaN saturate to 0
    let up = u32::from(v - t as f32 >= 0.5);
    (t.min(255) + up).min(255) as u8
}

/// Bilinear resampling of an interleaved `channels`-channel `sw×sh` image to `dw×dh`
/// (half-pixel centres, as OpenCV `INTER_LINEAR`): `store(dst_index, value)` receives every
/// output sample, interpolated from `sample(src_index)`.
pub(crate) fn resize_bilinear(
    [sw, sh]: [usize; 2],
    [dw, dh]: [usize; 2],
    channels: usize,
    sample: impl Fn(usize) -> f32,
    mut store: impl FnMut(usize, f32),
) {
    let sx = sw as f32 / dw as f32;
    let sy = sh as f32 / dh as f32;
    // The column taps are the same for every row: computed once (same arithmetic, so the
    // same values as computing them per pixel).
    let columns: Vec<(usize, usize, f32)> = (0..dw)
        .map(|x| {
            let fx = ((x as f32 + 0.5) * sx - 0.5).max(0.0);
            let x0 = (fx as usize).min(sw - 1);
            (x0, (x0 + 1).min(sw - 1), fx - x0 as f32)
        })
        .collect();
    for y in 0..dh {
        let fy = ((y as f32 + 0.5) * sy - 0.5).max(0.0);
        let y0 = (fy as usize).min(sh - 1);
        let y1 = (y0 + 1).min(sh - 1);
        let ty = fy - y0 as f32;
        let (row0, row1) = (y0 * sw * channels, y1 * sw * channels);
        for (x, &(x0, x1, tx)) in columns.iter().enumerate() {
            let (a, b) = (x0 * channels, x1 * channels);
            for c in 0..channels {
                let top = sample(row0 + a + c) * (1.0 - tx) + sample(row0 + b + c) * tx;
                let bot = sample(row1 + a + c) * (1.0 - tx) + sample(row1 + b + c) * tx;
                store((y * dw + x) * channels + c, top * (1.0 - ty) + bot * ty);
            }
        }
    }
}

/// Resizes a label image by nearest neighbour (pixel-centre sampling).
pub fn resize_labels(src: &[u8], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<u8> {
    if sw == dw && sh == dh {
        return src.to_vec();
    }
    let columns: Vec<usize> = (0..dw)
        .map(|x| (((x as f32 + 0.5) * sw as f32 / dw as f32) as usize).min(sw - 1))
        .collect();
    let mut out = Vec::with_capacity(dw * dh);
    for y in 0..dh {
        let sy = (((y as f32 + 0.5) * sh as f32 / dh as f32) as usize).min(sh - 1);
        let row = &src[sy * sw..(sy + 1) * sw];
        out.extend(columns.iter().map(|&sx| row[sx]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(v: &serde_json::Value) -> Vec<f64> {
        v.as_array()
            .expect("array")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect()
    }

    fn size(v: &serde_json::Value) -> [usize; 2] {
        let s = numbers(v);
        [s[0] as usize, s[1] as usize]
    }

    #[test]
    fn round_to_u8_equals_round_and_clamp() {
        let edges = [
            0.0f32,
            -0.0,
            0.5,
            0.499_999_97,
            -0.499_999_97,
            -0.5,
            1.5,
            2.5,
            254.5,
            254.499_98,
            255.0,
            255.4,
            255.5,
            256.0,
            1e10,
            -1e10,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::MIN_POSITIVE,
            4_294_967_296.0,
        ];
        // Every 4099th bit pattern too: all signs, exponents and fractions.
        let sweep = (0..u32::MAX / 4099).map(|k| f32::from_bits(k * 4099));
        for v in edges.into_iter().chain(sweep) {
            assert_eq!(round_to_u8(v), v.round().clamp(0.0, 255.0) as u8, "{v:e}");
        }
    }

    /// Against `cv2.resize(INTER_LINEAR)` (fixture: `scripts/reference/resize_opencv.py`).
    /// OpenCV interpolates u8 images in 11-bit fixed point, so RGB may differ by one level.
    #[test]
    fn bilinear_resize_equals_opencv_inter_linear() {
        let f: serde_json::Value = serde_json::from_str(include_str!(
            "../../tests/fixtures/segment/resize_opencv.json"
        ))
        .expect("fixture");
        let [sw, sh] = size(&f["rgb_size"]);
        let src: Vec<u8> = numbers(&f["rgb"]).iter().map(|&v| v as u8).collect();
        for case in f["rgb_cases"].as_array().expect("cases") {
            let [dw, dh] = size(&case["size"]);
            let got = resize_rgb(&src, sw, sh, dw, dh);
            let want = numbers(&case["rgb"]);
            assert_eq!(got.len(), want.len());
            let worst = got
                .iter()
                .zip(&want)
                .map(|(&g, &w)| (g as f64 - w).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1.0, "{dw}×{dh}: max |rust − OpenCV| = {worst}");
        }
        let [pw, ph] = size(&f["probs_size"]);
        let probs: Vec<f32> = numbers(&f["probs"]).iter().map(|&v| v as f32).collect();
        for case in f["probs_cases"].as_array().expect("cases") {
            let [dw, dh] = size(&case["size"]);
            let want = numbers(&case["probs"]);
            let mut got = vec![0f32; dw * dh * 4];
            resize_bilinear([pw, ph], [dw, dh], 4, |i| probs[i], |i, v| got[i] = v);
            let worst = got
                .iter()
                .zip(&want)
                .map(|(&g, &w)| (g as f64 - w).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-5, "{dw}×{dh}: max |rust − OpenCV| = {worst}");
        }
    }
}
