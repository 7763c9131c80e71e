//! Argument parsing and dispatch. Each stage's arguments and driver live in their own
//! file here; the stage's logic lives in the library.
//!
//! Owns: argument parsing, thread pools, progress bars and the one-line error of each
//! stage. Must not: hold stage logic — a stage's work is a library call, so tests and
//! `demo` run the same code.

use clap::{Parser, Subcommand};

mod annotate;
mod classes;
mod common;
mod coproc;
mod demo;
mod detect;
mod eval;
mod export;
mod import;
mod map;
mod plan;
#[cfg(test)]
mod readme_commands;
mod reproject;
mod segment;
mod synth;
mod train;

/// Ground-surface labelling from traffic-participant trajectories (TrackletMapper).
///
/// Every stage reads the previous stage's outputs from disk and writes its own atomically,
/// so an interrupted run can simply be started again.
#[derive(Debug, Parser)]
#[command(name = "trackletmapper", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// In pipeline order (DESIGN.md §5a), then the helpers.
#[derive(Debug, Subcommand)]
enum Command {
    /// Synthesise recordings (camera, LiDAR, poses, detections, ground truth) of a world file.
    Synth(synth::SynthArgs),
    /// Import a KITTI raw drive or a ROS 2 bag (MCAP) as a recording.
    Import(import::ImportArgs),
    /// Detect pedestrians and vehicles with a YOLOv8/YOLO11 ONNX model: detections/det.txt.
    Detect(detect::DetectArgs),
    /// Track detections, lift them to 3D and write the sparse label datasets (D0, ego).
    Annotate(annotate::AnnotateArgs),
    /// Merge usage shards of one area's runs (`annotate --shard-only`) into its usage grid.
    MergeTraffic(annotate::MergeTrafficArgs),
    /// Train the surface segmentation model (CPU, burn) and export MODEL.onnx + MODEL.json.
    Train(train::TrainArgs),
    /// Fuse a model's predictions into a global ground map: BEV pictures, costmap, mesh.
    Map(map::MapArgs),
    /// Merge map directories built separately (shards) into one map.
    MergeMaps(map::MergeMapsArgs),
    /// Render a map's semantic mesh into every camera frame: the dense labels D1.
    Reproject(reproject::ReprojectArgs),
    /// Run an ONNX segmentation model over a recording: probabilities, labels, overlays.
    Segment(segment::SegmentArgs),
    /// Grade stage outputs against ground truth: image IoU, labels, tracks, maps.
    Eval(eval::EvalArgs),
    /// Plan routes on a map (pipeline map or ROS map_server YAML) with the core's A*.
    Plan(plan::PlanArgs),
    /// Export a recording and its results for other tools: MCAP in Foxglove's schemas.
    Export(export::ExportArgs),
    /// Stream observations to a map coprocessor (board or QEMU), request plans, check them.
    Coproc(coproc::CoprocArgs),
    /// Run the whole pipeline on the built-in synthetic city: report.md, report.html.
    Demo(demo::DemoArgs),
    /// Print the surface classes: train ids, colours, loss weights.
    Classes,
}

impl Command {
    /// The shared options of a stage (`classes` has none).
    fn common(&self) -> common::CommonArgs {
        match self {
            Command::Synth(a) => a.common,
            Command::Import(a) => a.common,
            Command::Detect(a) => a.common,
            Command::Annotate(a) => a.common,
            Command::MergeTraffic(a) => a.common,
            Command::Train(a) => a.common,
            Command::Map(a) => a.common,
            Command::MergeMaps(a) => a.common,
            Command::Reproject(a) => a.common,
            Command::Segment(a) => a.common,
            Command::Eval(a) => a.common,
            Command::Plan(a) => a.common,
            Command::Export(a) => a.common,
            Command::Coproc(a) => a.common,
            Command::Demo(a) => a.common,
            Command::Classes => common::CommonArgs::default(),
        }
    }
}

impl Cli {
    /// Runs the stage on a pool of its `--threads` workers.
    pub fn run(self) -> anyhow::Result<()> {
        let common = self.command.common();
        common.install(move || self.command.dispatch())
    }
}

impl Command {
    fn dispatch(self) -> anyhow::Result<()> {
        match self {
            Command::Classes => classes::run(),
            Command::Import(args) => import::run(args),
            Command::Detect(args) => detect::run(args),
            Command::Annotate(args) => annotate::run(args),
            Command::MergeTraffic(args) => annotate::run_merge_traffic(args),
            Command::Coproc(args) => coproc::run(args),
            Command::Train(args) => train::run(args),
            Command::Segment(args) => segment::run(args),
            Command::Map(args) => map::run(args),
            Command::MergeMaps(args) => map::run_merge(args),
            Command::Reproject(args) => reproject::run(args),
            Command::Synth(args) => synth::run(args),
            Command::Eval(args) => eval::run(args),
            Command::Plan(args) => plan::run(args),
            Command::Export(args) => export::run(args),
            Command::Demo(args) => demo::run(args),
        }
    }
}
