//! `trackletmapper reproject REC… --map MAP`: the map's semantic mesh rendered into every
//! camera frame, obstacles on top — the dense label dataset D1 (the layout of D0).

use std::path::PathBuf;

use super::common::{out_per_recording, CommonArgs};

use trackletmapper::recording::Recording;
use trackletmapper::reproject::stage::{reproject, ReprojectConfig, DEFAULT_DIR};

#[derive(Debug, clap::Args)]
pub struct ReprojectArgs {
    /// Recording directories (annotated: the obstacles come from annotation/d0).
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// Map directory written by `trackletmapper map`.
    #[arg(long)]
    pub map: PathBuf,
    /// Output directory (default: REC/annotation/d1); only with a single recording.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Label dataset whose obstacle pixels go on top, relative to the recording
    /// (`none` = the map's classes only).
    #[arg(long, default_value = "annotation/d0")]
    pub obstacles_from: String,
    /// Mesh farther than this from the camera is not drawn (metres).
    #[arg(long, default_value_t = 50.0)]
    pub max_range: f64,
    /// Write a colour overlay for every n-th frame (0 = none).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: usize,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(args: ReprojectArgs) -> anyhow::Result<()> {
    let outs = out_per_recording(args.out.as_deref(), &args.recordings, DEFAULT_DIR)?;
    let cfg = ReprojectConfig {
        max_range_m: args.max_range,
        obstacles_from: (args.obstacles_from != "none")
            .then(|| PathBuf::from(&args.obstacles_from)),
        overlay_every: args.overlay_every,
        ..ReprojectConfig::default()
    };
    for (path, out) in args.recordings.iter().zip(outs) {
        let rec = Recording::open(path)?;
        let bar = args.common.bar(0, "reproject");
        let s = reproject(&rec, &args.map, &out, &cfg, &bar)?;
        bar.finish_and_clear();
        println!(
            "{}: {} frames, {:.1} % of pixels labelled ({:.1} % by the map), {:.0} frames/s -> {}",
            path.display(),
            s.frames,
            100.0 * s.labelled_share,
            100.0 * s.map_pixels as f64 / s.pixels.max(1) as f64,
            s.frames_per_second,
            out.display()
        );
    }
    Ok(())
}
