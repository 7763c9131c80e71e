//! `trackletmapper export mcap REC --out FILE.mcap …`: a recording and the pipeline's
//! results as an MCAP file in Foxglove's schemas, to replay in the Foxglove app.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};

use super::common::CommonArgs;

use trackletmapper::export::mcap::{export_mcap, AnnotationSource, McapExportOptions};
use trackletmapper::recording::Recording;

#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(subcommand)]
    format: Format,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Subcommand)]
enum Format {
    /// MCAP with Foxglove's schemas: images, overlays, LiDAR, transforms, tracklets, maps, routes.
    Mcap(McapArgs),
}

const MCAP_AFTER_HELP: &str = "\
Topics (docs/FORMAT.md \"MCAP export\"): /camera/image, /camera/calibration, /lidar/points,
/tf (world -> base at every sensor time), /tf_static (base -> camera, base -> lidar), and
with their inputs /camera/labels, /camera/predictions, /tracklets, /map/ground,
/map/semantic, /routes. Times are the recording's; frames world, base, camera (optical),
lidar. Relative --annotation, --labels and --predictions directories are relative to REC.

Example:
  trackletmapper export mcap out/default/eval --labels annotation/d0 \\
      --predictions segmentation --map out/map --routes out/plan --out out/eval.mcap";

#[derive(Debug, Args)]
#[command(after_help = MCAP_AFTER_HELP)]
pub struct McapArgs {
    /// The recording directory.
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    /// Output MCAP file (written atomically: nothing has this name until it is complete).
    #[arg(long, value_name = "FILE.mcap")]
    pub out: PathBuf,
    /// Annotation directory for /tracklets and /map/ground (relative to REC; default
    /// annotation, used if present; `none` for neither).
    #[arg(long, value_name = "DIR")]
    pub annotation: Option<PathBuf>,
    /// Label dataset drawn over the frames on /camera/labels (relative to REC), e.g.
    /// annotation/d0, annotation/d1.
    #[arg(long, value_name = "DIR")]
    pub labels: Option<PathBuf>,
    /// Predicted train ids drawn over the frames on /camera/predictions (relative to REC),
    /// e.g. segmentation (the `segment` stage's output).
    #[arg(long, value_name = "DIR")]
    pub predictions: Option<PathBuf>,
    /// Map directory of `trackletmapper map` (or a cells.bin) for /map/semantic.
    #[arg(long, value_name = "MAP_DIR_OR_FILE")]
    pub map: Option<PathBuf>,
    /// routes.json of `trackletmapper plan` (or its directory) for /routes.
    #[arg(long, value_name = "ROUTES")]
    pub routes: Option<PathBuf>,
}

pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    match args.format {
        Format::Mcap(a) => run_mcap(a, args.common),
    }
}

fn run_mcap(args: McapArgs, common: CommonArgs) -> anyhow::Result<()> {
    if args.out.is_dir() {
        bail!(
            "{}: --out is a directory; give the MCAP file to write",
            args.out.display()
        );
    }
    let rec = Recording::open(&args.recording)?;
    let annotation = match &args.annotation {
        None => AnnotationSource::Auto,
        Some(d) if d.as_os_str() == "none" => AnnotationSource::Off,
        Some(d) => AnnotationSource::Dir(d.clone()),
    };
    let opts = McapExportOptions {
        annotation,
        labels: args.labels.clone(),
        predictions: args.predictions.clone(),
        map: args.map.clone(),
        routes: args.routes.clone(),
    };
    let bar = common.bar(0, "export");
    let s = export_mcap(&rec, &opts, &args.out, &bar)?;
    bar.finish_and_clear();
    for c in &s.channels {
        println!(
            "{:<22} {:<28} {:>6} messages",
            c.topic, c.schema, c.messages
        );
    }
    if s.sensor_times_without_pose > 0 {
        println!(
            "{} sensor times lie outside the pose track: no world -> base transform at them",
            s.sensor_times_without_pose
        );
    }
    println!(
        "{}: {:.3} .. {:.3} s, {:.1} MB in {:.1} s -> {}",
        args.recording.display(),
        s.first_ns as f64 / 1e9,
        s.last_ns as f64 / 1e9,
        s.bytes as f64 / 1e6,
        s.seconds,
        s.out.display()
    );
    Ok(())
}
