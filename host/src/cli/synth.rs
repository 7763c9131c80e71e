//! `trackletmapper synth --world WORLD.toml --out DIR [--seed N]`: synthesise every run of
//! a world file into `DIR/<run>/` (recording + ground truth + pictures).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use trackletmapper::synth::{self, RunSummary, World};

use super::common::CommonArgs;

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// World file (TOML). Omit to use the built-in default world (worlds/default.toml).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Output directory; each run goes to DIR/<run name>/.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the world's city seed (the runs keep their own seeds on top of it).
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn load_world(path: Option<&Path>, seed: Option<u64>) -> anyhow::Result<World> {
    let mut world = match path {
        Some(p) => World::read(p)?,
        None => World::parse(
            Path::new("worlds/default.toml (built in)"),
            synth::world::DEFAULT_WORLD,
        )?,
    };
    if let Some(s) = seed {
        world.seed = s;
    }
    Ok(world)
}

/// Synthesises with a progress bar; returns the run summaries and the wall time.
pub fn synthesize(
    world: &World,
    out: &Path,
    common: &CommonArgs,
) -> anyhow::Result<(Vec<RunSummary>, f64)> {
    let bar = common.bar(synth::total_work(world), "synth");
    bar.set_message(format!("frames + scans of {}", world.name));
    let start = Instant::now();
    let runs = synth::synthesize(world, out, &|| bar.inc(1))
        .with_context(|| format!("synthesising world {:?} into {}", world.name, out.display()))?;
    bar.finish_and_clear();
    Ok((runs, start.elapsed().as_secs_f64()))
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let world = load_world(args.world.as_deref(), args.seed)?;
    let (runs, secs) = synthesize(&world, &args.out, &args.common)?;
    for r in &runs {
        println!(
            "{:>8} ({}): {} camera frames, {} LiDAR scans ({:.1} M points), {} detections, {} GT boxes, {:.0} m driven -> {}",
            r.name,
            r.split,
            r.camera_frames,
            r.lidar_scans,
            r.lidar_points as f64 / 1e6,
            r.detections,
            r.gt_boxes,
            r.distance_m,
            args.out.join(&r.name).display()
        );
        let t = &r.traffic;
        println!(
            "{:>8}  traffic: {} pedestrians ({:.0} per km of sidewalk), {} vehicles ({:.1} per km of lane), {} parked; {:.0} % of road crossings at crossings{}",
            "",
            t.pedestrians,
            t.pedestrians_per_sidewalk_km,
            t.vehicles,
            t.vehicles_per_lane_km,
            t.parked,
            100.0 * t.road_crossings_at_crossings,
            t.route_shared_with_avoided
                .map(|s| format!("; {:.0} % of the route on routes it avoids", 100.0 * s))
                .unwrap_or_default()
        );
    }
    println!("synthesised in {secs:.1} s; pictures in <run>/pictures/");
    Ok(())
}
