//! `trackletmapper annotate REC… [--out DIR] [--variant ego|d0]`: the paper's Step I —
//! tracks, 3D tracklets, ground and the sparse label datasets, from sensor data only.

use std::path::PathBuf;

use super::common::{out_per_recording, read_config, CommonArgs};

use trackletmapper::annotate::labels::Variant;
use trackletmapper::annotate::stage::{annotate, AnnotateConfig, DEFAULT_DIR};
use trackletmapper::recording::Recording;

#[derive(Debug, clap::Args)]
pub struct AnnotateArgs {
    /// Recording directories (docs/FORMAT.md).
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// Output directory (default: REC/annotation); only with a single recording.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Label variants to write: d0 (ego + tracklets + obstacles) and/or ego (ego +
    /// obstacles, the paper's "Ego" baseline). Repeat or comma-separate.
    #[arg(long, value_delimiter = ',', default_value = "d0")]
    pub variant: Vec<Variant>,
    /// Configuration overrides as a TOML file (tables bytetrack, ground, obstacles,
    /// tracklets, labels; every key optional, defaults in docs/FORMAT.md).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Paint footprints without the LiDAR occlusion test (ablation).
    #[arg(long)]
    pub no_occlusion: bool,
    /// Write a colour overlay for every n-th frame (0 = none).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: usize,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(args: AnnotateArgs) -> anyhow::Result<()> {
    let outs = out_per_recording(args.out.as_deref(), &args.recordings, DEFAULT_DIR)?;
    let mut cfg: AnnotateConfig = read_config(args.config.as_deref())?;
    cfg.variants = args.variant.clone();
    cfg.variants.dedup();
    cfg.overlay_every = args.overlay_every;
    if args.no_occlusion {
        cfg.labels.occlusion_test = false;
    }
    for (path, out) in args.recordings.iter().zip(outs) {
        let rec = Recording::open(path)?;
        let bar = args.common.bar(0, "annotate");
        let stats = annotate(&rec, &out, &cfg, &bar)?;
        bar.finish_and_clear();
        for s in &stats {
            println!(
                "{} {}: {} frames, {:.1} % of pixels labelled (obstacle {:.1}, road {:.1}, pedestrian {:.1}, crossing {:.1}), {} tracks, {:.1} frames/s -> {}",
                path.display(),
                s.variant,
                s.frames,
                100.0 * s.shares.labelled,
                100.0 * s.shares.obstacle,
                100.0 * s.shares.road,
                100.0 * s.shares.pedestrian,
                100.0 * s.shares.crossing,
                s.tracks.tracks,
                s.frames_per_second,
                out.join(s.variant.name()).display()
            );
        }
    }
    Ok(())
}
