//! `trackletmapper annotate REC… [--out DIR | --dir-name NAME] [--variant ego|d0] [--rule
//! paper|area]`: the paper's Step I — tracks, 3D tracklets, ground and the sparse label
//! datasets, from sensor data only. `--rule area` treats the recordings as runs of one area
//! and labels them from their shared traffic map (`annotate::traffic`).

use std::path::PathBuf;

use super::common::{out_per_recording, read_config, CommonArgs};

use trackletmapper::annotate::labels::Variant;
use trackletmapper::annotate::stage::{annotate_area, AnnotateConfig, DEFAULT_DIR};
use trackletmapper::annotate::traffic::Rule;
use trackletmapper::recording::Recording;

#[derive(Debug, clap::Args)]
pub struct AnnotateArgs {
    /// Recording directories (docs/FORMAT.md).
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// Output directory (default: REC/annotation); only with a single recording.
    #[arg(long, conflicts_with = "dir_name")]
    pub out: Option<PathBuf>,
    /// Name of the output directory inside each recording (default: annotation), e.g. to
    /// keep the labels of both rules side by side.
    #[arg(long)]
    pub dir_name: Option<String>,
    /// How footprints become labels: paper (the paper's image-space rule, per recording)
    /// or area (the recordings are runs of one area: every run's ego path and tracklets
    /// make one world-space traffic map, and each ground pixel is classed by who passed
    /// its cell; writes traffic/usage.{txt,png}). Default: the config's `rule`, else area.
    #[arg(long)]
    pub rule: Option<Rule>,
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
    let outs = out_per_recording(
        args.out.as_deref(),
        &args.recordings,
        args.dir_name.as_deref().unwrap_or(DEFAULT_DIR),
    )?;
    let mut cfg: AnnotateConfig = read_config(args.config.as_deref())?;
    cfg.variants = args.variant.clone();
    cfg.variants.dedup();
    cfg.overlay_every = args.overlay_every;
    if let Some(rule) = args.rule {
        cfg.rule = rule;
    }
    if args.no_occlusion {
        cfg.labels.occlusion_test = false;
    }
    let recordings = args
        .recordings
        .iter()
        .map(Recording::open)
        .collect::<Result<Vec<_>, _>>()?;
    // One area under --rule area (all recordings together), else one recording at a time.
    let groups: Vec<Vec<usize>> = match cfg.rule {
        Rule::Area => vec![(0..recordings.len()).collect()],
        Rule::Paper => (0..recordings.len()).map(|i| vec![i]).collect(),
    };
    for group in groups {
        let runs: Vec<_> = group
            .iter()
            .map(|&i| (&recordings[i], outs[i].as_path()))
            .collect();
        let bar = args.common.bar(0, "annotate");
        let all = annotate_area(&runs, &cfg, &bar)?;
        bar.finish_and_clear();
        for (&i, stats) in group.iter().zip(&all) {
            let (path, out) = (&args.recordings[i], &outs[i]);
            for s in stats {
                println!(
                    "{} {} ({} rule): {} frames, {:.1} % of pixels labelled (obstacle {:.1}, road {:.1}, pedestrian {:.1}, crossing {:.1}), {} tracks, {:.1} frames/s -> {}",
                    path.display(),
                    s.variant,
                    s.rule,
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
    }
    Ok(())
}
