//! `trackletmapper detect REC… --model DET.onnx`: a YOLOv8 / YOLO11 ONNX detector over
//! every camera frame, written as `detections/det.txt` for `annotate`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::common::{out_per_recording, CommonArgs};

use trackletmapper::detect::{
    detect_recording, ClassMap, DetectOptions, PostprocessOptions, YoloDetector, COCO_DEFAULT,
};
use trackletmapper::recording::{layout, Recording};

#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Recording directories (docs/FORMAT.md).
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// ONNX detector with the YOLOv8/YOLO11 layout: input N×3×H×W RGB in [0, 1]
    /// (letterboxed), output N×(4+C)×A (cx, cy, w, h, class scores).
    #[arg(long)]
    pub model: PathBuf,
    /// Keep boxes whose best class score is above this.
    #[arg(long, default_value_t = 0.25)]
    pub score: f64,
    /// Class-wise NMS: drop a box overlapping a better one of its class by more than this IoU.
    #[arg(long, default_value_t = 0.45)]
    pub iou: f64,
    /// At most this many boxes per frame.
    #[arg(long, default_value_t = 300)]
    pub max_det: usize,
    /// Model class → our class (pedestrian / vehicle), MODEL_CLASS=TARGET,…; unlisted
    /// classes are dropped. Default: COCO person → pedestrian; car, motorcycle, bus, truck → vehicle.
    #[arg(long, default_value = COCO_DEFAULT)]
    pub classes: String,
    /// Model input size WxH for models whose input size is dynamic.
    #[arg(long, default_value = "640x640")]
    pub imgsz: String,
    /// Frames per inference batch (ignored by models with a fixed batch size).
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Output file (default REC/detections/det.txt); only with a single recording.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// `--threads` is also ONNX Runtime's intra-op thread count (0 = its default: all cores).
    #[command(flatten)]
    pub common: CommonArgs,
}

fn parse_size(text: &str) -> anyhow::Result<[usize; 2]> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .with_context(|| format!("--imgsz: expected WxH, found {text:?}"))?;
    let w: usize = w
        .trim()
        .parse()
        .with_context(|| format!("--imgsz width {w:?}"))?;
    let h: usize = h
        .trim()
        .parse()
        .with_context(|| format!("--imgsz height {h:?}"))?;
    anyhow::ensure!(
        w > 0 && h > 0,
        "--imgsz: expected a positive size, found {text:?}"
    );
    Ok([w, h])
}

pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (0.0..1.0).contains(&args.score),
        "--score: expected a value in [0, 1), found {}",
        args.score
    );
    anyhow::ensure!(
        args.iou > 0.0 && args.iou <= 1.0,
        "--iou: expected a value in (0, 1], found {}",
        args.iou
    );
    let outs = out_per_recording(args.out.as_deref(), &args.recordings, layout::DETECTIONS)?;
    // Every recording opens before the model loads: a mistyped path fails at once.
    let recs = args
        .recordings
        .iter()
        .map(Recording::open)
        .collect::<Result<Vec<_>, _>>()?;
    let mut detector =
        YoloDetector::load(&args.model, parse_size(&args.imgsz)?, args.common.threads)?;
    let mut opts = DetectOptions {
        post: PostprocessOptions {
            score_threshold: args.score,
            iou_threshold: args.iou,
            max_det: args.max_det,
            class_map: ClassMap::parse(&args.classes)?,
        },
        batch: args.batch,
        out: None,
    };
    for ((path, rec), out) in args.recordings.iter().zip(&recs).zip(outs) {
        opts.out = Some(out);
        let bar = args.common.bar(0, "detect");
        let summary = detect_recording(rec, &mut detector, &opts, &bar)?;
        bar.finish_and_clear();
        println!(
            "{}: detected {} boxes ({} pedestrian, {} vehicle) in {} frames at {}×{} in {:.1} s ({:.1} frames/s) -> {}",
            path.display(),
            summary.detections,
            summary.pedestrians,
            summary.vehicles,
            summary.frames,
            detector.input_wh[0],
            detector.input_wh[1],
            summary.seconds,
            summary.frames_per_second,
            summary.out.display()
        );
    }
    Ok(())
}
