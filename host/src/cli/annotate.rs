//! `trackletmapper annotate REC… [--out DIR | --dir-name NAME] [--variant ego|d0] [--rule
//! paper|area]`: the paper's Step I — tracks, 3D tracklets, ground and the sparse label
//! datasets, from sensor data only. `--rule area` treats the recordings as runs of one area
//! and labels them from their shared traffic map (`annotate::traffic`).

use std::path::PathBuf;

use super::common::{out_per_recording, read_config, CommonArgs};

use trackletmapper::annotate::labels::Variant;
use trackletmapper::annotate::stage::{
    annotate_area, annotate_shards, label_area, AnnotateConfig, DEFAULT_DIR,
};
use trackletmapper::annotate::traffic::{merge_area, Rule, UsageGrid};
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
    /// `--rule area` in two steps, for recordings annotated on different machines: the
    /// first step only — tracks, ground, 3D tracklets and the run's usage shard
    /// (traffic/shard.txt), each recording alone. Merge the shards with `merge-traffic`,
    /// then label with --area-usage.
    #[arg(long, conflicts_with_all = ["area_usage", "rule"])]
    pub shard_only: bool,
    /// `--rule area`, second step: label the recordings (each through --shard-only) from
    /// the area's usage grid FILE (`merge-traffic` of every run's shard). The labels are
    /// those one `annotate` over all the area's runs writes.
    #[arg(long, value_name = "FILE", conflicts_with = "rule")]
    pub area_usage: Option<PathBuf>,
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
    if args.shard_only || args.area_usage.is_some() {
        cfg.rule = Rule::Area;
    }
    let recordings = args
        .recordings
        .iter()
        .map(Recording::open)
        .collect::<Result<Vec<_>, _>>()?;
    let runs: Vec<_> = recordings
        .iter()
        .zip(&outs)
        .map(|(r, o)| (r, o.as_path()))
        .collect();
    if args.shard_only {
        let bar = args.common.bar(0, "annotate --shard-only");
        let shards = annotate_shards(&runs, &cfg, &bar)?;
        bar.finish_and_clear();
        for ((path, out), shard) in args.recordings.iter().zip(&outs).zip(&shards) {
            println!(
                "{}: usage shard of {} cells -> {}",
                path.display(),
                shard.len(),
                out.join(trackletmapper::annotate::traffic::files::SHARD_TXT)
                    .display()
            );
        }
        return Ok(());
    }
    if let Some(file) = &args.area_usage {
        let text = std::fs::read_to_string(file).map_err(|e| {
            anyhow::anyhow!("{}: cannot read the area's usage grid: {e}", file.display())
        })?;
        let area = UsageGrid::parse(file, &text)?;
        let bar = args.common.bar(0, "annotate --area-usage");
        let all = label_area(&runs, &area, &cfg, &bar)?;
        bar.finish_and_clear();
        for (i, stats) in all.iter().enumerate() {
            print_stats(&args.recordings[i], &outs[i], stats);
        }
        return Ok(());
    }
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
            print_stats(&args.recordings[i], &outs[i], stats);
        }
    }
    Ok(())
}

fn print_stats(
    path: &std::path::Path,
    out: &std::path::Path,
    stats: &[trackletmapper::annotate::stage::VariantStats],
) {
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

#[derive(Debug, clap::Args)]
pub struct MergeTrafficArgs {
    /// Usage grids: runs' `traffic/shard.txt` or earlier merges. The merge is associative
    /// and commutative, so any grouping and order give the same bytes; a run may be
    /// counted once only.
    #[arg(required = true, value_name = "USAGE")]
    pub inputs: Vec<PathBuf>,
    /// Output usage grid (text; written atomically, with OUT.png beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// The annotate configuration (its `traffic` table: cell size, max_area_gap_m).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run_merge_traffic(args: MergeTrafficArgs) -> anyhow::Result<()> {
    let cfg: AnnotateConfig = read_config(args.config.as_deref())?;
    let grids = args
        .inputs
        .iter()
        .map(|path| {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
            Ok(UsageGrid::parse(path, &text)?)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let named: Vec<_> = args
        .inputs
        .iter()
        .map(PathBuf::as_path)
        .zip(&grids)
        .collect();
    let area = merge_area(&named, cfg.traffic.cell_size_m, cfg.traffic.max_area_gap_m)?;
    trackletmapper::fsutil::write_bytes_atomic(&args.out, area.to_text().as_bytes())?;
    trackletmapper::recording::write_png(
        &args.out.with_extension("png"),
        &area.image(&cfg.traffic),
    )?;
    println!(
        "merged {} usage grids of {} runs: {} cells -> {}",
        grids.len(),
        area.members().len(),
        area.len(),
        args.out.display()
    );
    Ok(())
}
