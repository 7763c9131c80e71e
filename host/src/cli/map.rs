//! `trackletmapper map REC… --model M.onnx --out MAP`: the paper's Step II — fuse a model's
//! predictions of every frame into one global ground map, its pictures, costmap and mesh.

use std::path::PathBuf;

use super::common::{read_config, CommonArgs};

use trackletmapper::map::stage::{build_map, merge_maps, MapConfig, ModelSource, PixelSource};
use trackletmapper::segment::infer::parse_class_map;

#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// Recording directories, each annotated (`trackletmapper annotate`) for its ground map.
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// ONNX segmentation model (with its MODEL.json sidecar if it has one).
    #[arg(long, required_unless_present = "labels")]
    pub model: Option<PathBuf>,
    /// Model sidecar JSON (default: MODEL with .json).
    #[arg(long)]
    pub sidecar: Option<PathBuf>,
    /// For a model with K ≠ 4 outputs: K comma-separated train ids (255 drop).
    #[arg(long)]
    pub class_map: Option<String>,
    /// Fuse label images (a label dataset relative to each recording, e.g. annotation/d0;
    /// `gt` is the oracle ablation that isolates fusion from the model). With --model, a
    /// labelled pixel takes its label instead of the model's prediction.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Map directory (created; a rerun resumes it).
    #[arg(long)]
    pub out: PathBuf,
    /// Map cell size in metres (overrides the config file).
    #[arg(long)]
    pub cell_size: Option<f64>,
    /// Configuration overrides as a TOML file (docs/FORMAT.md "Map directory").
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(args: MapArgs) -> anyhow::Result<()> {
    let mut cfg: MapConfig = read_config(args.config.as_deref())?;
    if let Some(s) = args.cell_size {
        cfg.cell_size_m = s;
    }
    let source = PixelSource {
        model: match &args.model {
            Some(model) => Some(ModelSource {
                model: model.clone(),
                sidecar: args.sidecar.clone(),
                class_map: args.class_map.as_deref().map(parse_class_map).transpose()?,
                threads: args.common.threads,
            }),
            None => None,
        },
        labels: args.labels.clone(),
    };
    let bar = args.common.bar(0, "map");
    let s = build_map(&args.recordings, &source, &args.out, &cfg, &bar)?;
    bar.finish_and_clear();
    for r in &s.recordings {
        if r.built {
            println!(
                "{}: {} frames, {} pixels fused, {} cell observations, {} cells",
                r.recording.display(),
                r.counts.frames,
                r.counts.pixels.fused,
                r.counts.observations,
                r.cells
            );
        } else {
            println!(
                "{}: reused its shard ({} cells)",
                r.recording.display(),
                r.cells
            );
        }
    }
    println!(
        "map: {} cells in {} tiles, mesh {} vertices / {} faces, {:.1} s ({:.2} M fused pixels/s) -> {}",
        s.cells,
        s.tiles,
        s.mesh_vertices,
        s.mesh_faces,
        s.seconds,
        s.fused_pixels_per_second / 1e6,
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct MergeMapsArgs {
    /// Finished map directories (`trackletmapper map`); the merge is exact, so their order
    /// and grouping do not change the result.
    #[arg(required = true, value_name = "MAP")]
    pub maps: Vec<PathBuf>,
    /// Output map directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Configuration (cell size, clamp, costmap, mesh) as for `map --config`; the cell
    /// size and clamp must be those the inputs were built with.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run_merge(args: MergeMapsArgs) -> anyhow::Result<()> {
    let cfg: MapConfig = read_config(args.config.as_deref())?;
    let s = merge_maps(&args.maps, &args.out, &cfg)?;
    println!(
        "merged {} maps: {} cells, mesh {} vertices / {} faces -> {}",
        args.maps.len(),
        s.cells,
        s.mesh_vertices,
        s.mesh_faces,
        args.out.display()
    );
    Ok(())
}
