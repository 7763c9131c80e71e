//! `import kitti`: a KITTI raw drive (`…/2011_09_26/2011_09_26_drive_0001_sync/`) as our
//! recording, through [`crate::kitti::raw::RawDrive`].
//!
//! * base frame: the OXTS IMU dropped to the ground (`--imu-height`, 0.93 m on KITTI's car:
//!   the Velodyne sits 1.73 m up, 0.80 m above the IMU). The pipeline's base frame stands on
//!   the ground (footprints and the ground search start at base z = 0), the IMU does not;
//!   `base_from_imu` = a pure lift by that height, the same at every time;
//! * calibration: camera 2 rectified intrinsics (no distortion), `base_from_camera` and
//!   `base_from_lidar` = `base_from_imu ·` [`RawCalibration::to_calibration`]'s;
//! * poses: the OXTS poses (devkit Mercator, re-centred at the first packet), as
//!   `world_from_base = base_from_imu · world_from_imu · imu_from_base`, so the first pose is
//!   the identity and the world's z = 0 is the ground under the start; all times are
//!   seconds since the first OXTS packet, so poses and sensors share one clock;
//!   the OXTS packets and the sensors are not synchronised (a camera frame may come a few
//!   ms after the last packet), so the track is extended at either end by at most one
//!   OXTS period, at constant velocity ([`cover_times`]), to cover every sensor stamp;
//! * images: `image_02/data/*.png` re-encoded as 8-bit RGB (checked against `S_rect_02`);
//! * scans: `velodyne_points/data/*.bin` (already our layout), checked point by point;
//! * detections: optionally the KITTI tracking labels of one sequence (`label_02/SSSS.txt`),
//!   one `det.txt` box per label (DontCare and unmapped types dropped). KITTI boxes are in
//!   pixel-centre coordinates, so a box spans `[left − 0.5, right + 0.5]` in MOT's edges.
//!
//! [`RawCalibration::to_calibration`]: crate::kitti::raw::RawCalibration::to_calibration

use std::path::{Path, PathBuf};

use super::{write_recording_dir, ImportError, ImportSummary, Result};
use crate::kitti::raw::RawDrive;
use crate::kitti::tracking::{read_labels, TrackLabel};
use crate::recording::{Detection, MotClass, PoseTrack, StampedPose};

/// KITTI's IMU height above the road: Velodyne at 1.73 m, 0.80 m above the IMU.
pub const KITTI_IMU_HEIGHT_M: f64 = 0.93;

/// The recording's calibration and poses for a drive, with the base on the ground
/// `imu_height_m` below the IMU (see the module docs).
pub fn grounded(
    drive: &RawDrive,
    base_width_m: f64,
    imu_height_m: f64,
) -> (crate::recording::Calibration, PoseTrack) {
    let base_from_imu = nalgebra::Isometry3::translation(0.0, 0.0, imu_height_m);
    let mut calibration = drive.calibration.to_calibration(base_width_m);
    calibration.base_from_camera = base_from_imu * calibration.base_from_camera;
    calibration.base_from_lidar = base_from_imu * calibration.base_from_lidar;
    let poses: Vec<StampedPose> = drive
        .poses
        .poses()
        .iter()
        .map(|p| StampedPose {
            t: p.t,
            pose: base_from_imu * p.pose * base_from_imu.inverse(),
        })
        .collect();
    let poses = PoseTrack::new(poses).unwrap_or_else(|_| drive.poses.clone());
    (calibration, poses)
}

/// How far (seconds) the pose track may be extrapolated to cover sensor stamps: one OXTS
/// period at KITTI's 10 Hz.
pub const MAX_EXTRAPOLATION_S: f64 = 0.1;

/// `poses` extended at constant velocity (translation; rotation held) so that it covers
/// `[t_min, t_max]`, by at most [`MAX_EXTRAPOLATION_S`] at either end; the original poses
/// are kept unchanged.
pub fn cover_times(poses: &PoseTrack, t_min: f64, t_max: f64) -> PoseTrack {
    let p = poses.poses();
    let (Some(first), Some(last)) = (p.first(), p.last()) else {
        return poses.clone();
    };
    let extrapolate = |a: &StampedPose, b: &StampedPose, t: f64| -> StampedPose {
        let v = (b.pose.translation.vector - a.pose.translation.vector) / (b.t - a.t);
        let mut pose = b.pose;
        pose.translation.vector += v * (t - b.t);
        StampedPose { t, pose }
    };
    let mut out: Vec<StampedPose> = p.to_vec();
    if p.len() >= 2 {
        if t_min < first.t && first.t - t_min <= MAX_EXTRAPOLATION_S {
            if let Some(second) = p.get(1) {
                out.insert(0, extrapolate(second, first, t_min));
            }
        }
        if t_max > last.t && t_max - last.t <= MAX_EXTRAPOLATION_S {
            if let Some(before) = p.get(p.len() - 2) {
                out.push(extrapolate(before, last, t_max));
            }
        }
    }
    PoseTrack::new(out).unwrap_or_else(|_| poses.clone())
}

/// Default KITTI type → our class map: pedestrians walk, cars, vans, trucks and cyclists
/// use the road. `Person_sitting`, `Tram`, `Misc` and `DontCare` are dropped.
pub const KITTI_DEFAULT_CLASSES: &str =
    "Pedestrian=pedestrian,Car=vehicle,Van=vehicle,Truck=vehicle,Cyclist=vehicle";

#[derive(Clone, Debug)]
pub struct KittiImportOptions {
    /// Tracking benchmark root (`label_02/`) and sequence number, for detections.
    pub tracking_labels: Option<(PathBuf, u32)>,
    /// `TYPE=pedestrian|vehicle,…`.
    pub classes: String,
    /// The vehicle's width, for the ego footprint (KITTI's VW Passat: 1.8 m).
    pub base_width_m: f64,
    /// Height of the IMU above the ground (metres).
    pub imu_height_m: f64,
    pub force: bool,
}

impl Default for KittiImportOptions {
    fn default() -> Self {
        KittiImportOptions {
            tracking_labels: None,
            classes: KITTI_DEFAULT_CLASSES.to_string(),
            base_width_m: 1.8,
            imu_height_m: KITTI_IMU_HEIGHT_M,
            force: false,
        }
    }
}

/// Parses `TYPE=pedestrian|vehicle,…`.
pub fn parse_type_map(text: &str) -> Result<Vec<(String, MotClass)>> {
    let mut out = Vec::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (from, to) = item.split_once('=').ok_or_else(|| {
            ImportError::input("--classes", format!("entry {item:?}: expected TYPE=TARGET"))
        })?;
        let to = match to.trim().to_ascii_lowercase().as_str() {
            "pedestrian" | "1" => MotClass::Pedestrian,
            "vehicle" | "car" | "3" => MotClass::Car,
            other => {
                return Err(ImportError::input(
                    "--classes",
                    format!("entry {item:?}: expected pedestrian or vehicle, found {other:?}"),
                ))
            }
        };
        out.push((from.trim().to_string(), to));
    }
    Ok(out)
}

/// KITTI tracking labels as `det.txt` boxes (1-based frames; confidence = the label's score
/// if it has one, else 1).
pub fn labels_to_detections(labels: &[TrackLabel], map: &[(String, MotClass)]) -> Vec<Detection> {
    let mut dets: Vec<Detection> = labels
        .iter()
        .filter_map(|l| {
            let class = map.iter().find(|(k, _)| *k == l.kind)?.1;
            let [left, top, right, bottom] = l.bbox;
            Some(Detection {
                frame: l.frame + 1,
                id: -1,
                left: left - 0.5,
                top: top - 0.5,
                width: (right - left + 1.0).max(0.0),
                height: (bottom - top + 1.0).max(0.0),
                confidence: l.score.unwrap_or(1.0),
                class: class.id(),
                visibility: -1.0,
            })
        })
        .collect();
    dets.sort_by_key(|d| d.frame);
    dets
}

/// Imports `drive_dir` into a new recording at `out`.
pub fn import_kitti(
    drive_dir: &Path,
    out: &Path,
    opts: &KittiImportOptions,
    bar: &indicatif::ProgressBar,
) -> Result<ImportSummary> {
    let drive = RawDrive::open(drive_dir)?;
    let type_map = parse_type_map(&opts.classes)?;
    let detections = match &opts.tracking_labels {
        Some((root, seq)) => {
            let labels = read_labels(&root.join(format!("label_02/{seq:04}.txt")))?;
            let frames = drive.camera_times.len() as u32;
            if let Some(l) = labels.iter().find(|l| l.frame >= frames) {
                return Err(ImportError::input(
                    root.join(format!("label_02/{seq:04}.txt")).display().to_string(),
                    format!(
                        "label of frame {} but the drive has {frames} camera frames (wrong sequence?)",
                        l.frame
                    ),
                ));
            }
            Some(labels_to_detections(&labels, &type_map))
        }
        None => None,
    };
    if !(opts.imu_height_m.is_finite() && (0.0..10.0).contains(&opts.imu_height_m)) {
        return Err(ImportError::input(
            "--imu-height",
            format!("expected metres in [0, 10), found {}", opts.imu_height_m),
        ));
    }
    let (calibration, grounded_poses) = grounded(&drive, opts.base_width_m, opts.imu_height_m);
    let t0 = drive.t0();
    let camera_times: Vec<f64> = drive.camera_times.iter().map(|t| t - t0).collect();
    let lidar_times: Vec<f64> = drive.velodyne_times.iter().map(|t| t - t0).collect();
    let (w, h) = (calibration.camera.width, calibration.camera.height);
    let stamps = camera_times.iter().chain(&lidar_times);
    let t_min = stamps.clone().copied().fold(f64::INFINITY, f64::min);
    let t_max = stamps.copied().fold(f64::NEG_INFINITY, f64::max);
    let poses = cover_times(&grounded_poses, t_min, t_max);
    bar.set_length((camera_times.len() + lidar_times.len()) as u64);
    write_recording_dir(out, opts.force, |writer| {
        writer.calibration(&calibration)?;
        writer.poses(&poses)?;
        writer.camera_times(&camera_times)?;
        writer.lidar_times(&lidar_times)?;
        for i in 0..camera_times.len() {
            let path = drive.image_path(i);
            let bytes =
                std::fs::read(&path).map_err(|e| crate::fsutil::PathError::new(&path, e))?;
            let img = image::load_from_memory(&bytes)
                .map_err(|e| {
                    ImportError::input(
                        path.display().to_string(),
                        format!("expected a PNG image: {e}"),
                    )
                })?
                .to_rgb8();
            if (img.width(), img.height()) != (w, h) {
                return Err(ImportError::input(
                    path.display().to_string(),
                    format!(
                        "expected {w}x{h} (S_rect_02), found {}x{}",
                        img.width(),
                        img.height()
                    ),
                ));
            }
            writer.image(i, &img)?;
            bar.inc(1);
        }
        for i in 0..lidar_times.len() {
            writer.scan(i, &drive.velodyne(i)?)?;
            bar.inc(1);
        }
        if let Some(d) = &detections {
            writer.detections(d)?;
        }
        let meta = format!(
            "source = \"kitti-raw\"\ndrive = {:?}\nepoch_t0 = {t0:.9}\ncamera_frames = {}\nlidar_scans = {}\ngenerator = \"trackletmapper import kitti {}\"\n",
            drive_dir.display().to_string(),
            camera_times.len(),
            lidar_times.len(),
            env!("CARGO_PKG_VERSION")
        );
        crate::fsutil::write_bytes_atomic(&writer.root.join("meta.toml"), meta.as_bytes())?;
        Ok(())
    })?;
    Ok(ImportSummary {
        camera_frames: camera_times.len(),
        lidar_scans: lidar_times.len(),
        poses: poses.len(),
        detections: detections.map_or(0, |d| d.len()),
        out: out.to_path_buf(),
    })
}
