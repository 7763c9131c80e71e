//! The ONNX Runtime session of a YOLO detector: contract check at load, batched runs.
//!
//! The layout is read from the model's declared shapes, so a wrong export fails at load,
//! before a recording is touched: input rank 4 with 3 channels on axis 1; output rank 3
//! `N×(4+C)×A`. The transposed `N×A×(4+C)` (what some exporters write) is recognised
//! when both axes are static and refused with a hint, because guessing would silently read
//! boxes as scores. Dynamic axes are resolved from the first output actually produced.

use std::path::{Path, PathBuf};

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{Tensor, TensorElementType, ValueType};

use super::DetectError;

/// A loaded detector.
pub struct YoloDetector {
    session: Session,
    input_name: String,
    output_name: String,
    /// Model input `[width, height]` (from the model, or the `imgsz` asked for if dynamic).
    pub input_wh: [usize; 2],
    /// Number of class scores C, if the model declares it.
    pub classes: Option<usize>,
    /// Number of anchors A, if the model declares it.
    pub anchors: Option<usize>,
    /// Fixed batch size, if the model declares one.
    pub fixed_batch: Option<usize>,
    pub path: PathBuf,
}

fn dim(shape: &[i64], i: usize) -> Option<usize> {
    shape
        .get(i)
        .and_then(|&d| usize::try_from(d).ok())
        .filter(|&d| d > 0)
}

fn model_err(path: &Path, reason: impl Into<String>) -> DetectError {
    DetectError::Model {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn tensor_shape(
    path: &Path,
    what: &str,
    name: &str,
    v: &ValueType,
) -> Result<Vec<i64>, DetectError> {
    match v {
        ValueType::Tensor { ty, shape, .. } if *ty == TensorElementType::Float32 => {
            Ok(shape.to_vec())
        }
        other => Err(model_err(
            path,
            format!("{what} '{name}' must be a float32 tensor, found {other:?}"),
        )),
    }
}

impl YoloDetector {
    /// Loads `path`; `imgsz` = `[w, h]` used when the model's H/W are dynamic; `threads` =
    /// intra-op threads (0 = ONNX Runtime's default).
    pub fn load(path: &Path, imgsz: [usize; 2], threads: usize) -> Result<Self, DetectError> {
        let env = crate::segment::runtime::environment()?;
        let bytes = std::fs::read(path).map_err(|e| crate::fsutil::PathError::new(path, e))?;
        let err = |what: &str, e: &dyn std::fmt::Display| model_err(path, format!("{what}: {e}"));
        let mut builder = Session::builder(env).map_err(|e| err("session builder", &e))?;
        builder = builder
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| err("optimisation level", &e))?;
        if threads > 0 {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| err("intra threads", &e))?;
        }
        let session = builder
            .commit_from_memory(&bytes)
            .map_err(|e| err("not a loadable ONNX model", &e))?;
        let (input_name, in_shape) = match session.inputs() {
            [only] => (
                only.name().to_string(),
                tensor_shape(path, "input", only.name(), only.dtype())?,
            ),
            more => {
                return Err(model_err(
                    path,
                    format!(
                        "expected exactly 1 input (N×3×H×W RGB image), found {}",
                        more.len()
                    ),
                ))
            }
        };
        let (output_name, out_shape) = match session.outputs() {
            [only] => (
                only.name().to_string(),
                tensor_shape(path, "output", only.name(), only.dtype())?,
            ),
            more => {
                return Err(model_err(
                    path,
                    format!(
                        "expected exactly 1 output (N×(4+C)×A boxes and class scores, a YOLOv8/YOLO11 detection export), found {}",
                        more.len()
                    ),
                ))
            }
        };
        if in_shape.len() != 4 || (in_shape[1] >= 0 && in_shape[1] != 3) {
            return Err(model_err(
                path,
                format!("input '{input_name}' must be N×3×H×W (RGB), found shape {in_shape:?}"),
            ));
        }
        if out_shape.len() != 3 {
            return Err(model_err(
                path,
                format!(
                    "output '{output_name}' must be N×(4+C)×A (YOLOv8/YOLO11 detection), found shape {out_shape:?}"
                ),
            ));
        }
        let (channels, anchors) = (dim(&out_shape, 1), dim(&out_shape, 2));
        if let Some(ch) = channels {
            if ch < 5 {
                return Err(model_err(
                    path,
                    format!("output '{output_name}' axis 1 must be 4 box values + at least 1 class score, found shape {out_shape:?}"),
                ));
            }
            if anchors.is_some_and(|a| a < ch) {
                return Err(model_err(
                    path,
                    format!("output '{output_name}' has shape {out_shape:?}, which looks like N×A×(4+C) (transposed); export with the default Ultralytics layout N×(4+C)×A"),
                ));
            }
        }
        let input_wh = match (dim(&in_shape, 3), dim(&in_shape, 2)) {
            (Some(w), Some(h)) => [w, h],
            _ => imgsz,
        };
        Ok(YoloDetector {
            session,
            input_name,
            output_name,
            input_wh,
            classes: channels.map(|c| c - 4),
            anchors,
            fixed_batch: dim(&in_shape, 0),
            path: path.to_path_buf(),
        })
    }

    /// Runs one batch of `n` letterboxed CHW images; returns `(classes, anchors, data)` with
    /// data `n × (4 + classes) × anchors`.
    pub fn run(
        &mut self,
        input: Vec<f32>,
        n: usize,
    ) -> Result<(usize, usize, Vec<f32>), DetectError> {
        let [w, h] = self.input_wh;
        let path = self.path.clone();
        if input.len() != n * 3 * h * w {
            return Err(model_err(
                &path,
                format!(
                    "input buffer has {} floats, expected {n}×3×{h}×{w}",
                    input.len()
                ),
            ));
        }
        let tensor = Tensor::from_array(([n, 3, h, w], input))
            .map_err(|e| model_err(&path, format!("input tensor: {e}")))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| model_err(&path, format!("inference: {e}")))?;
        let value = outputs
            .get(self.output_name.as_str())
            .ok_or_else(|| model_err(&path, format!("output '{}' missing", self.output_name)))?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| model_err(&path, format!("output: {e}")))?;
        let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        match dims.as_slice() {
            &[on, ch, a] if on == n && ch >= 5 && a >= ch => Ok((ch - 4, a, data.to_vec())),
            _ => Err(model_err(
                &path,
                format!(
                    "output '{}' must be {n}×(4+C)×A, got shape {dims:?}",
                    self.output_name
                ),
            )),
        }
    }
}
