//! `trackletmapper demo [--out DIR]`: the whole pipeline on the built-in synthetic city.
//! For now: synthesise the default world (train + held-out eval runs), write the pictures
//! and a Markdown report; later stages append their sections.

use std::fmt::Write as _;
use std::path::PathBuf;

use trackletmapper_core::classes::SurfaceClass;

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// World file; the built-in default world if omitted.
    #[arg(long)]
    pub world: Option<PathBuf>,
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let world = super::synth::load_world(args.world.as_deref(), None)?;
    let data = args.out.join("data");
    println!(
        "1/1 synthesising the {} world into {}",
        world.name,
        data.display()
    );
    let (runs, secs) = super::synth::synthesize(&world, &data)?;
    let mut md = String::new();
    let _ = writeln!(md, "# TrackletMapper demo report\n");
    let _ = writeln!(
        md,
        "## Synthetic city `{}` (seed {})\n",
        world.name, world.seed
    );
    let _ = writeln!(md, "Synthesised in {secs:.1} s. Camera {}x{} at {} Hz, {}-beam LiDAR at {} Hz, SLAM poses at {} Hz.\n", world.camera.width, world.camera.height, world.camera.rate_hz, world.lidar.beams, world.lidar.rate_hz, world.slam.rate_hz);
    let _ = writeln!(md, "| run | split | camera frames | LiDAR scans | LiDAR points | detections | GT boxes | path (m) |");
    let _ = writeln!(md, "|---|---|---:|---:|---:|---:|---:|---:|");
    for r in &runs {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            r.name,
            r.split,
            r.camera_frames,
            r.lidar_scans,
            r.lidar_points,
            r.detections,
            r.gt_boxes,
            r.distance_m
        );
    }
    let _ = writeln!(md, "\nGround-truth pixel shares:\n");
    let _ = writeln!(
        md,
        "| run | {} | unknown (sky) |",
        SurfaceClass::ALL
            .iter()
            .map(|c| c.name())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|");
    for r in &runs {
        let s: Vec<String> = r
            .class_share
            .iter()
            .map(|v| format!("{:.1} %", v * 100.0))
            .collect();
        let _ = writeln!(md, "| {} | {} |", r.name, s.join(" | "));
    }
    for r in &runs {
        let _ = writeln!(md, "\n### Run `{}`\n", r.name);
        let _ = writeln!(
            md,
            "BEV ground-truth map with the robot's path (dark):\n\n![bev](data/{}/{})\n",
            r.name, r.bev_picture
        );
        let _ = writeln!(md, "Frames (camera | ground-truth labels | depth):\n");
        for p in &r.pictures {
            let _ = writeln!(md, "![frame](data/{}/{})\n", r.name, p);
        }
    }
    let report = args.out.join("report.md");
    trackletmapper::fsutil::write_bytes_atomic(&report, md.as_bytes())?;
    println!("report: {}", report.display());
    Ok(())
}
