//! `trackletmapper segment REC… --model MODEL.onnx [--out DIR]`: per-pixel class probabilities for
//! every camera frame, through ONNX Runtime.

use std::path::PathBuf;

use clap::Args;

use super::common::{out_per_recording, CommonArgs};

use trackletmapper::eval::truth::TruthLabels;
use trackletmapper::recording::Recording;
use trackletmapper::segment::dataset::FrameLabels;
use trackletmapper::segment::infer::{
    parse_class_map, segment_recording, SegmentOptions, Segmenter,
};

#[derive(Debug, Args)]
pub struct SegmentArgs {
    /// Recording directories (docs/FORMAT.md).
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// ONNX model: one NCHW float input with 3 channels, one N×K×h×w output.
    #[arg(long)]
    pub model: PathBuf,
    /// Model sidecar JSON (default: MODEL with .json; optional for user models).
    #[arg(long)]
    pub sidecar: Option<PathBuf>,
    /// For a model with K ≠ 4 outputs: K comma-separated train ids (0 obstacle, 1 road,
    /// 2 pedestrian, 3 crossing, 255 drop), one per output channel.
    #[arg(long)]
    pub class_map: Option<String>,
    /// Output directory (default: REC/segmentation); only with a single recording.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Frames per inference batch.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Write a colour overlay for every n-th frame (0 = none).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: usize,
    /// Segment every n-th frame only.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// `--threads` is also ONNX Runtime's intra-op thread count (0 = its default: all cores).
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(args: SegmentArgs) -> anyhow::Result<()> {
    let outs = out_per_recording(args.out.as_deref(), &args.recordings, "segmentation")?;
    // Every recording opens before the model loads: a mistyped path fails at once.
    let recs = args
        .recordings
        .iter()
        .map(Recording::open)
        .collect::<Result<Vec<_>, _>>()?;
    let class_map = args.class_map.as_deref().map(parse_class_map).transpose()?;
    let mut seg = Segmenter::load(
        &args.model,
        args.sidecar.as_deref(),
        class_map,
        args.common.threads,
    )?;
    for ((path, rec), out_dir) in args.recordings.iter().zip(&recs).zip(outs) {
        let opts = SegmentOptions {
            out_dir: out_dir.clone(),
            batch: args.batch,
            overlay_every: args.overlay_every,
            stride: args.stride,
        };
        let bar = args.common.bar(0, "segment");
        // Graded against the recording's ground truth where it has some (synthetic ones).
        let truth = TruthLabels::find(rec);
        let truth = truth.as_ref().map(|t| t as &dyn FrameLabels);
        let summary = segment_recording(rec, &mut seg, &opts, truth, &bar)?;
        bar.finish_and_clear();
        println!(
            "{}: segmented {} frames at {}×{} (model input) in {:.1} s ({:.1} frames/s) -> {}",
            path.display(),
            summary.frames,
            summary.input_size[1],
            summary.input_size[0],
            summary.seconds,
            summary.frames_per_second,
            out_dir.display()
        );
        if let Some(m) = &summary.metrics {
            println!("against ground truth: {}", m.one_line());
        }
    }
    Ok(())
}
