//! `trackletmapper reproject REC… --map MAP`: the map's semantic mesh rendered into every
//! camera frame, obstacles on top — the dense label dataset D1 (the layout of D0).

use std::path::PathBuf;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use trackletmapper::recording::Recording;
use trackletmapper::reproject::stage::{reproject, ReprojectConfig, DEFAULT_DIR};

#[derive(Debug, clap::Args)]
pub struct ReprojectArgs {
    /// Recording directories (annotated: the obstacles come from annotation/d0).
    #[arg(required = true)]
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
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

pub fn run(args: ReprojectArgs) -> anyhow::Result<()> {
    if args.out.is_some() && args.recordings.len() > 1 {
        bail!("--out takes one recording; without it each recording gets REC/{DEFAULT_DIR}");
    }
    let cfg = ReprojectConfig {
        max_range_m: args.max_range,
        obstacles_from: (args.obstacles_from != "none")
            .then(|| PathBuf::from(&args.obstacles_from)),
        overlay_every: args.overlay_every,
        ..ReprojectConfig::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .context("thread pool")?;
    for path in &args.recordings {
        let rec = Recording::open(path)?;
        let out = args.out.clone().unwrap_or_else(|| path.join(DEFAULT_DIR));
        let bar = ProgressBar::new(0).with_style(
            ProgressStyle::with_template(
                "{msg} {bar:40} {pos}/{len} [{elapsed_precise}<{eta_precise}]",
            )
            .context("progress template")?,
        );
        let s = pool.install(|| reproject(&rec, &args.map, &out, &cfg, &bar))?;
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
