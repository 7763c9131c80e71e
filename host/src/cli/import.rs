//! `trackletmapper import kitti|bag …`: real recordings into our recording format.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use super::common::CommonArgs;

use trackletmapper::import::bag::{choose_defaults, import_bag, Bag, BagImportOptions};
use trackletmapper::import::kitti::{import_kitti, KittiImportOptions, KITTI_DEFAULT_CLASSES};

#[derive(Debug, Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    source: Source,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Subcommand)]
enum Source {
    /// A KITTI raw drive (…/2011_09_26/2011_09_26_drive_0001_sync; calibration from its parent).
    Kitti(KittiArgs),
    /// A robot's bag: rosbag2 (MCAP or SQLite storage, zstd-compressed or not) or ROS 1 (.bag).
    Bag(BagArgs),
}

#[derive(Debug, Args)]
pub struct BagArgs {
    /// The bag: a rosbag2 directory (metadata.yaml + *.mcap or *.db3, plain or *.zstd), one
    /// .mcap / .db3 / .db3.zstd file, or a ROS 1 .bag (plain, bz2 or lz4 chunks).
    pub bag: PathBuf,
    /// Output recording directory (written atomically). Not needed with --list.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Print the topics, their types and counts, and the defaults an import would use.
    #[arg(long)]
    pub list: bool,
    /// sensor_msgs/Image or CompressedImage topic (default: the first Image topic).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// sensor_msgs/CameraInfo topic (default: the one beside the image topic).
    #[arg(long)]
    pub camera_info_topic: Option<String>,
    /// sensor_msgs/PointCloud2 topic (default: the first).
    #[arg(long)]
    pub cloud_topic: Option<String>,
    /// nav_msgs/Odometry or geometry_msgs/PoseStamped topic (default: the first Odometry).
    #[arg(long)]
    pub pose_topic: Option<String>,
    /// The robot's base frame (default: the odometry's child frame, else base_link).
    #[arg(long)]
    pub base_frame: Option<String>,
    /// Robot base width in metres (the ego footprint).
    #[arg(long, default_value_t = 0.6)]
    pub base_width: f64,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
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
            let bar = args.common.bar(0, "import");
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
        Source::Bag(a) => {
            let bag = Bag::open(&a.bag)?;
            let opts = BagImportOptions {
                image_topic: a.image_topic.clone(),
                camera_info_topic: a.camera_info_topic.clone(),
                cloud_topic: a.cloud_topic.clone(),
                pose_topic: a.pose_topic.clone(),
                base_frame: a.base_frame.clone(),
                base_width_m: Some(a.base_width),
                force: a.force,
            };
            if a.list {
                println!("{:<32} {:<36} {:>8} encoding", "topic", "type", "messages");
                for t in &bag.topics {
                    println!(
                        "{:<32} {:<36} {:>8} {}",
                        t.topic, t.msgtype, t.count, t.encoding
                    );
                }
                let d = choose_defaults(&bag, &opts)?;
                let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "(none)".into());
                println!("\ndefaults: --image-topic {} --camera-info-topic {} --cloud-topic {} --pose-topic {} --base-frame {}",
                    show(&d.image_topic), show(&d.camera_info_topic), show(&d.cloud_topic), show(&d.pose_topic), d.base_frame);
                return Ok(());
            }
            let out = a.out.clone().context("--out is required")?;
            let bar = args.common.bar(0, "import");
            let s = import_bag(&bag, &out, &opts, &bar)?;
            bar.finish_and_clear();
            println!(
                "imported {} camera frames, {} LiDAR scans, {} poses -> {}",
                s.camera_frames,
                s.lidar_scans,
                s.poses,
                s.out.display()
            );
        }
    }
    Ok(())
}
