//! # Object detection: YOLOv8 / YOLO11 ONNX exports → `detections/det.txt`
//!
//! Real recordings arrive without detections; this stage runs any Ultralytics-style
//! detector export through ONNX Runtime (the same `ort` runtime as the segmenter, see
//! [`crate::segment::runtime`]) and writes the MOTChallenge `det.txt` that `annotate` reads.
//!
//! The model contract is read from the model itself ([`model::YoloDetector::load`]): one
//! input `N×3×H×W` float32 (RGB in [0, 1], letterboxed; `H×W` fixed by the model or given
//! by `--imgsz` when dynamic) and one output `N×(4+C)×A` float32 with, per anchor, the box
//! centre x, centre y, width, height in input pixels and `C` class scores (already
//! sigmoid-ed, as Ultralytics exports them). Any other layout — the transposed `N×A×(4+C)`,
//! several outputs, non-float tensors — is refused with an error naming the model and the
//! shape found.
//!
//! Post-processing is written as plain functions over slices so that it can be compared
//! number for number with the NumPy reference (`scripts/reference/yolo_postprocess_numpy.py`):
//! [`Letterbox`] (Ultralytics' `LetterBox`: scale to fit, centre, pad with 114), [`decode_nms`]
//! (best class per anchor, score threshold, greedy NMS per *mapped* class, at most `max_det`
//! boxes) and [`Letterbox::to_image`] (undo the letterbox, clip). NMS runs per mapped class
//! rather than per COCO class because COCO's car / truck / bus often fire on the same
//! object, and two "vehicle" boxes on one car would become two tracks.
//!
//! Owns: detector inference and its post-processing into `det.txt`. Must not: track or
//! filter by time (that is `crate::track`), or depend on a model's class list beyond the
//! COCO → surface mapping.

pub mod model;
pub mod stage;

use std::path::PathBuf;

use crate::recording::MotClass;

pub use model::YoloDetector;
pub use stage::{detect_recording, DetectOptions, DetectSummary};

/// What can go wrong loading a detector or running it over a recording.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    /// The model does not have the YOLO detection I/O signature.
    #[error("model {path}: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("class map {text:?}: {reason}")]
    ClassMap { text: String, reason: String },
    #[error("option {name}: expected {expected}, found {found}")]
    Option {
        name: &'static str,
        expected: String,
        found: String,
    },
}

impl From<crate::segment::SegmentError> for DetectError {
    fn from(e: crate::segment::SegmentError) -> Self {
        DetectError::Runtime(e.to_string())
    }
}

/// Which model classes become which of our detection classes (MOT numbering: 1 pedestrian,
/// 3 vehicle); model classes not listed are dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClassMap {
    /// `targets[model_class]`, `None` = drop.
    targets: Vec<Option<MotClass>>,
}

/// The default mapping for COCO-trained models: person (0) → pedestrian; car (2),
/// motorcycle (3), bus (5), truck (7) → vehicle.
pub const COCO_DEFAULT: &str = "0=pedestrian,2=vehicle,3=vehicle,5=vehicle,7=vehicle";

impl ClassMap {
    /// Parses `MODEL_CLASS=TARGET,…` where TARGET is `pedestrian`, `vehicle` (or `car`), or
    /// the MOT id `1` / `3`.
    pub fn parse(text: &str) -> Result<ClassMap, DetectError> {
        let bad = |reason: String| DetectError::ClassMap {
            text: text.to_string(),
            reason,
        };
        let mut targets: Vec<Option<MotClass>> = Vec::new();
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (from, to) = item
                .split_once('=')
                .ok_or_else(|| bad(format!("entry {item:?}: expected MODEL_CLASS=TARGET")))?;
            let from: usize = from.trim().parse().map_err(|_| {
                bad(format!(
                    "entry {item:?}: expected a model class index, found {from:?}"
                ))
            })?;
            let to = match to.trim().to_ascii_lowercase().as_str() {
                "pedestrian" | "person" | "1" => MotClass::Pedestrian,
                "vehicle" | "car" | "3" => MotClass::Car,
                other => {
                    return Err(bad(format!(
                        "entry {item:?}: expected pedestrian or vehicle, found {other:?}"
                    )))
                }
            };
            if from >= 4096 {
                return Err(bad(format!("entry {item:?}: class index {from} too large")));
            }
            if targets.len() <= from {
                targets.resize(from + 1, None);
            }
            if targets.get(from).copied().flatten().is_some() {
                return Err(bad(format!("class {from} is mapped twice")));
            }
            if let Some(slot) = targets.get_mut(from) {
                *slot = Some(to);
            }
        }
        if targets.iter().all(Option::is_none) {
            return Err(bad("no class is mapped".into()));
        }
        Ok(ClassMap { targets })
    }

    /// [`COCO_DEFAULT`].
    pub fn coco() -> ClassMap {
        let mut targets = vec![None; 8];
        for (i, c) in [
            (0, MotClass::Pedestrian),
            (2, MotClass::Car),
            (3, MotClass::Car),
            (5, MotClass::Car),
            (7, MotClass::Car),
        ] {
            if let Some(slot) = targets.get_mut(i) {
                *slot = Some(c);
            }
        }
        ClassMap { targets }
    }

    pub fn target(&self, model_class: usize) -> Option<MotClass> {
        self.targets.get(model_class).copied().flatten()
    }

    /// The largest model class index the map names (must be < C of the model).
    pub fn max_class(&self) -> usize {
        self.targets.len().saturating_sub(1)
    }
}

/// Thresholds of the post-processing (Ultralytics' defaults for `predict` are 0.25 / 0.7;
/// 0.45 is the classic YOLOv5 IoU and keeps fewer duplicates for tracking).
#[derive(Clone, Debug, PartialEq)]
pub struct PostprocessOptions {
    /// Keep boxes whose best class score is strictly above this.
    pub score_threshold: f64,
    /// Suppress a box whose IoU with a kept box of the same class is strictly above this.
    pub iou_threshold: f64,
    /// At most this many boxes per image.
    pub max_det: usize,
    pub class_map: ClassMap,
}

impl Default for PostprocessOptions {
    fn default() -> Self {
        PostprocessOptions {
            score_threshold: 0.25,
            iou_threshold: 0.45,
            max_det: 300,
            class_map: ClassMap::coco(),
        }
    }
}

/// One kept box in letterbox (model input) pixels, edges at integer coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct RawBox {
    pub anchor: usize,
    pub model_class: usize,
    pub class: MotClass,
    pub score: f64,
    /// x1, y1, x2, y2.
    pub xyxy: [f64; 4],
}

/// Intersection over union of two x1y1x2y2 boxes (0 when the union is empty).
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Decodes one image's output (`(4 + classes) × anchors`, row-major, as the model writes it)
/// and runs class-wise greedy NMS. Boxes are in letterbox pixels, highest score first.
pub fn decode_nms(
    output: &[f32],
    classes: usize,
    anchors: usize,
    opts: &PostprocessOptions,
) -> Vec<RawBox> {
    let at = |channel: usize, anchor: usize| -> f64 {
        output
            .get(channel * anchors + anchor)
            .copied()
            .map_or(f64::NAN, f64::from)
    };
    let mut candidates: Vec<RawBox> = Vec::new();
    for a in 0..anchors {
        // Best class, the first on ties (as NumPy's argmax).
        let mut best = (0usize, f64::NEG_INFINITY);
        for c in 0..classes {
            let s = at(4 + c, a);
            if s > best.1 {
                best = (c, s);
            }
        }
        let (model_class, score) = best;
        // NaN scores never compare greater, so they are dropped here too.
        if score.partial_cmp(&opts.score_threshold) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let Some(class) = opts.class_map.target(model_class) else {
            continue;
        };
        let (cx, cy, w, h) = (at(0, a), at(1, a), at(2, a), at(3, a));
        let xyxy = [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0];
        if xyxy.iter().any(|v| !v.is_finite()) {
            continue;
        }
        candidates.push(RawBox {
            anchor: a,
            model_class,
            class,
            score,
            xyxy,
        });
    }
    // Stable sort: equal scores keep anchor order, as the reference does.
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<RawBox> = Vec::new();
    for cand in candidates {
        if kept.len() >= opts.max_det {
            break;
        }
        let suppressed = kept
            .iter()
            .any(|k| k.class == cand.class && iou(&k.xyxy, &cand.xyxy) > opts.iou_threshold);
        if !suppressed {
            kept.push(cand);
        }
    }
    kept
}

/// Ultralytics' `LetterBox(auto=False, scaleup=True, center=True)`: scale the image by
/// `ratio` to fit the model input, centre it, pad with grey 114.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Letterbox {
    pub src: [usize; 2],
    pub dst: [usize; 2],
    /// Scaled image size `[w, h]` inside the padding.
    pub inner: [usize; 2],
    pub ratio: f64,
    /// Left and top padding in pixels.
    pub pad: [usize; 2],
}

/// The padding value of Ultralytics' letterbox.
pub const PAD_VALUE: u8 = 114;

/// Python's `round` (ties to even), which the reference uses for the scaled size.
fn round_py(v: f64) -> f64 {
    v.round_ties_even()
}

impl Letterbox {
    /// For an image of `[w, h]` into a model input of `[w, h]`.
    pub fn new(src: [usize; 2], dst: [usize; 2]) -> Letterbox {
        let [sw, sh] = src.map(|v| v.max(1) as f64);
        let [dw, dh] = dst.map(|v| v as f64);
        let ratio = (dh / sh).min(dw / sw);
        let inner = [round_py(sw * ratio) as usize, round_py(sh * ratio) as usize];
        let pad_w = (dw - inner[0] as f64) / 2.0;
        let pad_h = (dh - inner[1] as f64) / 2.0;
        Letterbox {
            src,
            dst,
            inner,
            ratio,
            pad: [
                round_py(pad_w - 0.1).max(0.0) as usize,
                round_py(pad_h - 0.1).max(0.0) as usize,
            ],
        }
    }

    /// The letterboxed RGB8 image (`dst` sized, interleaved).
    pub fn apply(&self, rgb: &[u8]) -> Vec<u8> {
        let [sw, sh] = self.src;
        let [iw, ih] = self.inner;
        let [dw, dh] = self.dst;
        let inner = crate::segment::resize_rgb(rgb, sw, sh, iw, ih);
        let mut out = vec![PAD_VALUE; dw * dh * 3];
        let [left, top] = self.pad;
        for y in 0..ih.min(dh.saturating_sub(top)) {
            let row_len = iw.min(dw.saturating_sub(left)) * 3;
            let src_row = inner.get(y * iw * 3..y * iw * 3 + row_len);
            let dst_start = ((y + top) * dw + left) * 3;
            if let (Some(s), Some(d)) = (src_row, out.get_mut(dst_start..dst_start + row_len)) {
                d.copy_from_slice(s);
            }
        }
        out
    }

    /// Appends the letterboxed image as CHW float32 in [0, 1] (the model input).
    pub fn tensor_into(&self, rgb: &[u8], out: &mut Vec<f32>) {
        let lb = self.apply(rgb);
        let plane = self.dst[0] * self.dst[1];
        for c in 0..3 {
            out.extend((0..plane).map(|i| lb.get(i * 3 + c).map_or(0.0, |&v| v as f32 / 255.0)));
        }
    }

    /// A letterbox-pixel box back in image pixels (edges at integers), clipped to the image.
    pub fn to_image(&self, xyxy: &[f64; 4]) -> [f64; 4] {
        let [left, top] = self.pad.map(|v| v as f64);
        let [w, h] = self.src.map(|v| v as f64);
        let x = |v: f64| ((v - left) / self.ratio).clamp(0.0, w);
        let y = |v: f64| ((v - top) / self.ratio).clamp(0.0, h);
        [x(xyxy[0]), y(xyxy[1]), x(xyxy[2]), y(xyxy[3])]
    }
}

/// A kept box as a `det.txt` line: MOT boxes have their top-left at pixel-edge coordinates
/// with −0.5 at the image border (docs/FORMAT.md), YOLO's edges sit at 0.
pub fn to_detection(frame: u32, image_xyxy: &[f64; 4], b: &RawBox) -> crate::recording::Detection {
    crate::recording::Detection {
        frame,
        id: -1,
        left: image_xyxy[0] - 0.5,
        top: image_xyxy[1] - 0.5,
        width: (image_xyxy[2] - image_xyxy[0]).max(0.0),
        height: (image_xyxy[3] - image_xyxy[1]).max(0.0),
        confidence: b.score,
        class: b.class.id(),
        visibility: -1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_map_parses_and_refuses() {
        let m = ClassMap::parse(COCO_DEFAULT).expect("default");
        assert_eq!(m, ClassMap::coco());
        assert_eq!(m.target(0), Some(MotClass::Pedestrian));
        assert_eq!(m.target(1), None);
        assert_eq!(m.target(7), Some(MotClass::Car));
        assert_eq!(m.target(80), None);
        let e = ClassMap::parse("0=pedestrian,2=boat")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("2=boat") && e.contains("pedestrian or vehicle"),
            "{e}"
        );
        assert!(ClassMap::parse("0=1,0=3").is_err());
        assert!(ClassMap::parse("x=1").is_err());
        assert!(ClassMap::parse("").is_err());
    }

    #[test]
    fn letterbox_matches_ultralytics_arithmetic() {
        // 1242×375 (KITTI) into 640×640: ratio 640/1242, inner 640×193, pad top 223.
        let lb = Letterbox::new([1242, 375], [640, 640]);
        assert_eq!(lb.inner, [640, 193]);
        assert_eq!(lb.pad, [0, 223]);
        let b = lb.to_image(&[0.0, 223.0, 640.0, 416.0]);
        // 193 letterbox rows are 193 / (640/1242) = 374.540625 image rows (375·r = 193.24
        // was rounded down), so a box over the whole inner image ends just short of 375.
        assert!(
            (b[2] - 1242.0).abs() < 1e-9 && (b[3] - 374.540625).abs() < 1e-9,
            "{b:?}"
        );
        assert_eq!(b[1], 0.0);
    }

    #[test]
    fn nms_suppresses_within_a_class_only() {
        // Three anchors, 2 classes (0 → pedestrian, 1 → vehicle); anchors 0 and 1 overlap.
        let classes = 2;
        let anchors = 3;
        #[rustfmt::skip]
        let out: Vec<f32> = vec![
            10.0, 11.0, 10.0, // cx
            10.0, 10.0, 10.0, // cy
            10.0, 10.0, 10.0, // w
            10.0, 10.0, 10.0, // h
            0.9, 0.8, 0.1,    // class 0
            0.0, 0.0, 0.7,    // class 1
        ];
        let opts = PostprocessOptions {
            class_map: ClassMap::parse("0=pedestrian,1=vehicle").expect("map"),
            ..PostprocessOptions::default()
        };
        let kept = decode_nms(&out, classes, anchors, &opts);
        let ids: Vec<usize> = kept.iter().map(|k| k.anchor).collect();
        assert_eq!(ids, vec![0, 2]);
        assert_eq!(kept[1].class, MotClass::Car);
    }
}
