//! `trackletmapper import kitti|bag …`: real recordings into our recording format.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use trackletmapper::import::kitti::{import_kitti, KittiImportOptions, KITTI_DEFAULT_CLASSES};

#[derive(Debug, Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    source: Source,
}

#[derive(Debug, Subcommand)]
enum Source {
    /// A KITTI raw drive (…/2011_09_26/2011_09_26_drive_0001_sync; calibration from its parent).
    Kitti(KittiArgs),
}

#[derive(Debug, Args)]
pub struct KittiArgs {
    /// The drive folder (`*_drive_NNNN_sync`).
    pub drive: PathBuf,
    /// Output recording directory (written atomically: nothing appears until it is complete).
    #[arg(long)]
    pub out: PathBuf,
    /// KITTI tracking benchmark root (with label_02/): its labels become detections/det.txt.
    #[arg(long)]
    pub tracking_labels: Option<PathBuf>,
    /// Tracking sequence number for --tracking-labels (label_02/SSSS.txt).
    #[arg(long, default_value_t = 0)]
    pub sequence: u32,
    /// KITTI type → our class, TYPE=pedestrian|vehicle,…; other types are dropped.
    #[arg(long, default_value = KITTI_DEFAULT_CLASSES)]
    pub classes: String,
    /// Vehicle width in metres (the ego footprint).
    #[arg(long, default_value_t = 1.8)]
    pub base_width: f64,
    /// Height of the OXTS IMU above the road in metres (the base frame is put on the ground).
    #[arg(long, default_value_t = trackletmapper::import::kitti::KITTI_IMU_HEIGHT_M)]
    pub imu_height: f64,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

fn bar(what: &str) -> anyhow::Result<ProgressBar> {
    Ok(ProgressBar::new(0).with_style(
        ProgressStyle::with_template(&format!(
            "import {what} {{bar:40}} {{pos}}/{{len}} [{{elapsed_precise}}<{{eta_precise}}]"
        ))
        .context("progress template")?,
    ))
}

pub fn run(args: ImportArgs) -> anyhow::Result<()> {
    match args.source {
        Source::Kitti(a) => {
            let opts = KittiImportOptions {
                tracking_labels: a.tracking_labels.clone().map(|p| (p, a.sequence)),
                classes: a.classes.clone(),
                base_width_m: a.base_width,
                imu_height_m: a.imu_height,
                force: a.force,
            };
            let bar = bar("kitti")?;
            let s = import_kitti(&a.drive, &a.out, &opts, &bar)?;
            bar.finish_and_clear();
            println!(
                "imported {} camera frames, {} LiDAR scans, {} poses, {} detections -> {}",
                s.camera_frames,
                s.lidar_scans,
                s.poses,
                s.detections,
                s.out.display()
            );
        }
    }
    Ok(())
}
