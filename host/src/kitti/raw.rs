//! KITTI raw drives: calibration, OXTS poses, timestamps, velodyne scans, image_02.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::{join, read_key_values, read_timestamps, values, Result};
use crate::recording::{
    Calibration, CameraIntrinsics, LidarPoint, PoseTrack, RecordingError, StampedPose,
};

/// Earth radius used by the devkit (metres).
pub const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// One OXTS packet (the first six of its 30 fields are what the poses need).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oxts {
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

/// Reads one `oxts/data/NNNNNNNNNN.txt` (30 whitespace-separated numbers).
pub fn read_oxts(path: &Path) -> Result<Oxts> {
    let text = crate::recording::read_text(path)?;
    let fields: Vec<&str> = text.split_whitespace().collect();
    if fields.len() != 30 {
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            location: "line 1".into(),
            expected: "30 OXTS fields (lat lon alt roll pitch yaw vn ve …)".into(),
            found: format!("{} fields", fields.len()),
        });
    }
    const NAMES: [&str; 6] = ["lat", "lon", "alt", "roll", "pitch", "yaw"];
    let mut v = [0.0; 6];
    for (k, slot) in v.iter_mut().enumerate() {
        *slot = crate::recording::parse_f64_pub(
            path,
            1,
            k + 1,
            NAMES.get(k).copied().unwrap_or("?"),
            fields.get(k).copied().unwrap_or(""),
        )?;
    }
    let [lat, lon, alt, roll, pitch, yaw] = v;
    if !(-90.0..=90.0).contains(&lat) {
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            location: "line 1, column 1 (lat)".into(),
            expected: "a latitude in [-90, 90] degrees".into(),
            found: format!("{lat}"),
        });
    }
    Ok(Oxts {
        lat,
        lon,
        alt,
        roll,
        pitch,
        yaw,
    })
}

/// The devkit's `convertOxtsToPose`: georeferenced IMU poses (Mercator, scale cos(lat₀)),
/// re-centred so that the first is the identity. Returns `world_from_imu` per packet.
pub fn oxts_to_poses(packets: &[Oxts]) -> Vec<Isometry3<f64>> {
    let Some(first) = packets.first() else {
        return Vec::new();
    };
    let scale = (first.lat.to_radians()).cos();
    let pose = |o: &Oxts| -> Isometry3<f64> {
        let tx = scale * o.lon * std::f64::consts::PI * EARTH_RADIUS_M / 180.0;
        let ty =
            scale * EARTH_RADIUS_M * ((90.0 + o.lat) * std::f64::consts::PI / 360.0).tan().ln();
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), o.yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), o.pitch)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), o.roll);
        Isometry3::from_parts(
            Translation3::new(tx, ty, o.alt),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    };
    let inv0 = pose(first).inverse();
    packets.iter().map(|o| inv0 * pose(o)).collect()
}

fn rigid(path: &Path, r: &[f64], t: &[f64]) -> Result<Isometry3<f64>> {
    let m = Matrix3::from_row_slice(r);
    let rot = Rotation3::from_matrix(&m);
    if (rot.matrix() - m).abs().max() > 1e-3 {
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            location: "field R".into(),
            expected: "a rotation matrix (orthonormal within 1e-3)".into(),
            found: format!("{m:?}"),
        });
    }
    Ok(Isometry3::from_parts(
        Translation3::new(
            t.first().copied().unwrap_or(0.0),
            t.get(1).copied().unwrap_or(0.0),
            t.get(2).copied().unwrap_or(0.0),
        ),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// The calibration of a KITTI raw date folder for the left colour camera (image_02,
/// rectified as in the `_sync` drives).
#[derive(Clone, Debug)]
pub struct RawCalibration {
    /// Rectified intrinsics of camera 2 (`P_rect_02`), no distortion.
    pub camera: CameraIntrinsics,
    /// `cam2_from_velo` (rectified camera 2 optical frame).
    pub cam2_from_velo: Isometry3<f64>,
    /// `velo_from_imu`.
    pub velo_from_imu: Isometry3<f64>,
}

impl RawCalibration {
    /// Reads the three calibration files of a date folder (`2011_09_26/`).
    pub fn read(date_dir: &Path) -> Result<RawCalibration> {
        let c2c = join(date_dir, "calib_cam_to_cam.txt");
        let kv = read_key_values(&c2c)?;
        let p = values(&c2c, &kv, "P_rect_02", 12)?;
        let s = values(&c2c, &kv, "S_rect_02", 2)?;
        let r_rect = values(&c2c, &kv, "R_rect_00", 9)?;
        let v2c = join(date_dir, "calib_velo_to_cam.txt");
        let kv2 = read_key_values(&v2c)?;
        let cam0_from_velo = rigid(
            &v2c,
            &values(&v2c, &kv2, "R", 9)?,
            &values(&v2c, &kv2, "T", 3)?,
        )?;
        let i2v = join(date_dir, "calib_imu_to_velo.txt");
        let kv3 = read_key_values(&i2v)?;
        let velo_from_imu = rigid(
            &i2v,
            &values(&i2v, &kv3, "R", 9)?,
            &values(&i2v, &kv3, "T", 3)?,
        )?;
        let g = |k: usize| p.get(k).copied().unwrap_or(0.0);
        let (fx, fy) = (g(0), g(5));
        if !(fx > 0.0 && fy > 0.0) {
            return Err(RecordingError::Format {
                path: c2c,
                location: "field P_rect_02".into(),
                expected: "positive focal lengths".into(),
                found: format!("fx {fx}, fy {fy}"),
            });
        }
        let rect0 = rigid(&c2c, &r_rect, &[0.0, 0.0, 0.0])?;
        // P_rect_02 = K [I | t]: camera 2 sits at t = (P[0,3]/fx, P[1,3]/fy, P[2,3]) in rectified camera 0.
        let t2 = Isometry3::translation(g(3) / fx, g(7) / fy, g(11));
        let camera = CameraIntrinsics {
            width: s.first().copied().unwrap_or(0.0) as u32,
            height: s.get(1).copied().unwrap_or(0.0) as u32,
            fx,
            fy,
            cx: g(2),
            cy: g(6),
            distortion: [0.0; 5],
            rate_hz: 10.0,
        };
        Ok(RawCalibration {
            camera,
            cam2_from_velo: t2 * rect0 * cam0_from_velo,
            velo_from_imu,
        })
    }

    /// As a recording calibration with the IMU as the robot base.
    pub fn to_calibration(&self, base_width_m: f64) -> Calibration {
        let base_from_lidar = self.velo_from_imu.inverse();
        Calibration {
            camera: self.camera.clone(),
            base_from_camera: base_from_lidar * self.cam2_from_velo.inverse(),
            base_from_lidar,
            robot_base_width_m: base_width_m,
            lidar: None,
        }
    }
}

/// A KITTI raw drive (`…/2011_09_26/2011_09_26_drive_0001_sync/`).
#[derive(Clone, Debug)]
pub struct RawDrive {
    pub dir: PathBuf,
    pub calibration: RawCalibration,
    pub oxts_times: Vec<f64>,
    pub camera_times: Vec<f64>,
    pub velodyne_times: Vec<f64>,
    /// `world_from_imu` at each OXTS timestamp, re-centred at the first packet.
    pub poses: PoseTrack,
}

impl RawDrive {
    /// Opens a drive folder; the calibration is read from its parent (the date folder).
    pub fn open(drive_dir: impl AsRef<Path>) -> Result<RawDrive> {
        let dir = drive_dir.as_ref().to_path_buf();
        let date_dir = dir
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let calibration = RawCalibration::read(&date_dir)?;
        let oxts_times = read_timestamps(&dir.join("oxts/timestamps.txt"))?;
        let camera_times = read_timestamps(&dir.join("image_02/timestamps.txt"))?;
        let velodyne_times = read_timestamps(&dir.join("velodyne_points/timestamps.txt"))?;
        let packets: Vec<Oxts> = (0..oxts_times.len())
            .map(|i| read_oxts(&dir.join(format!("oxts/data/{i:010}.txt"))))
            .collect::<Result<_>>()?;
        let poses = oxts_to_poses(&packets);
        let t0 = oxts_times.first().copied().unwrap_or(0.0);
        let stamped: Vec<StampedPose> = oxts_times
            .iter()
            .zip(poses)
            .map(|(&t, pose)| StampedPose { t: t - t0, pose })
            .collect();
        let poses = PoseTrack::new(stamped).map_err(|m| RecordingError::Format {
            path: dir.join("oxts/timestamps.txt"),
            location: "timestamps".into(),
            expected: "strictly increasing timestamps".into(),
            found: m,
        })?;
        Ok(RawDrive {
            dir,
            calibration,
            oxts_times,
            camera_times,
            velodyne_times,
            poses,
        })
    }

    /// Seconds of the first OXTS packet (epoch); pose times are relative to it.
    pub fn t0(&self) -> f64 {
        self.oxts_times.first().copied().unwrap_or(0.0)
    }

    /// Velodyne scan `i` (KITTI float32 x, y, z, reflectance).
    pub fn velodyne(&self, i: usize) -> Result<Vec<LidarPoint>> {
        crate::recording::read_lidar_bin(
            &self.dir.join(format!("velodyne_points/data/{i:010}.bin")),
        )
    }

    /// Path of camera frame `i` of image_02.
    pub fn image_path(&self, i: usize) -> PathBuf {
        self.dir.join(format!("image_02/data/{i:010}.png"))
    }
}
