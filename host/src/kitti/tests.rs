//! Fixtures written in exactly KITTI's layout (values from the 2011_09_26 calibration: the
//! committed `host/tests/fixtures/kitti` files).

use std::fs;
use std::path::Path;

use nalgebra::Point3;

use super::raw::{oxts_to_poses, Oxts, RawDrive, EARTH_RADIUS_M};
use super::tracking::{read_sequence, tracklets};
use super::*;

// The calibration text is the committed fixture `scripts/reference/make_kitti_fixture.py`
// writes (KITTI's own 2011_09_26 files), so the two cannot drift apart.
const CAM_TO_CAM: &str = include_str!("../../tests/fixtures/kitti/2011_09_26/calib_cam_to_cam.txt");
const VELO_TO_CAM: &str =
    include_str!("../../tests/fixtures/kitti/2011_09_26/calib_velo_to_cam.txt");
const IMU_TO_VELO: &str =
    include_str!("../../tests/fixtures/kitti/2011_09_26/calib_imu_to_velo.txt");

fn oxts_line(lat: f64, lon: f64, alt: f64, yaw: f64) -> String {
    let mut v = vec![lat, lon, alt, 0.0, 0.0, yaw];
    v.extend(std::iter::repeat_n(0.0, 19));
    v.extend([4.0, 10.0, 4.0, 4.0, 4.0]);
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(" ")
        + "\n"
}

fn write_drive(root: &Path, oxts: &[(f64, f64, f64, f64)]) -> std::path::PathBuf {
    let date = root.join("2011_09_26");
    let drive = date.join("2011_09_26_drive_0001_sync");
    for d in ["oxts/data", "image_02/data", "velodyne_points/data"] {
        fs::create_dir_all(drive.join(d)).expect("mkdir");
    }
    fs::write(date.join("calib_cam_to_cam.txt"), CAM_TO_CAM).expect("w");
    fs::write(date.join("calib_velo_to_cam.txt"), VELO_TO_CAM).expect("w");
    fs::write(date.join("calib_imu_to_velo.txt"), IMU_TO_VELO).expect("w");
    let mut ts = String::new();
    for (i, o) in oxts.iter().enumerate() {
        fs::write(
            drive.join(format!("oxts/data/{i:010}.txt")),
            oxts_line(o.0, o.1, o.2, o.3),
        )
        .expect("w");
        ts += &format!(
            "2011-09-26 13:02:{:02}.{:09}\n",
            25 + i / 10,
            964_389_445u64 + (i % 10) as u64 * 10_000_000
        );
    }
    for d in ["oxts", "image_02", "velodyne_points"] {
        fs::write(drive.join(format!("{d}/timestamps.txt")), &ts).expect("w");
    }
    let pts: Vec<u8> = [10.0f32, 0.0, 0.0, 0.5, 5.0, 2.0, -1.0, 0.1]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    fs::write(drive.join("velodyne_points/data/0000000000.bin"), pts).expect("w");
    drive
}

#[test]
fn timestamps_parse_to_epoch_seconds() {
    let t = parse_timestamp(Path::new("t.txt"), 1, "2011-09-26 13:02:25.964389445").expect("parse");
    // `date -u -d "2011-09-26 13:02:25" +%s` = 1317042145
    assert!((t - 1_317_042_145.964_389_4).abs() < 1e-5, "{t}");
    let e = parse_timestamp(Path::new("oxts/timestamps.txt"), 7, "2011-13-26 13:02:25.1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("oxts/timestamps.txt: line 7"), "{e}");
}

#[test]
fn oxts_poses_follow_the_devkit() {
    let lat0: f64 = 49.011;
    let packets = [
        Oxts {
            lat: lat0,
            lon: 8.42,
            alt: 112.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        },
        Oxts {
            lat: lat0 + 1e-4,
            lon: 8.42,
            alt: 112.5,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.3,
        },
        Oxts {
            lat: lat0,
            lon: 8.42 + 1e-4,
            alt: 112.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        },
    ];
    let poses = oxts_to_poses(&packets);
    assert!(
        (poses[0].to_homogeneous() - nalgebra::Matrix4::identity())
            .abs()
            .max()
            < 1e-9
    );
    // North by 1e-4 degrees: the scaled Mercator y grows by ~R·Δφ (scale cos φ₀ cancels sec φ).
    let north = poses[1].translation.vector;
    assert!(
        (north.y - EARTH_RADIUS_M * 1e-4f64.to_radians()).abs() < 2e-3,
        "{north:?}"
    );
    assert!(north.x.abs() < 1e-6 && (north.z - 0.5).abs() < 1e-9);
    assert!((poses[1].rotation.euler_angles().2 - 0.3).abs() < 1e-12);
    // East by 1e-4 degrees: x = cos φ₀ · R · Δλ.
    let east = poses[2].translation.vector;
    assert!(
        (east.x - lat0.to_radians().cos() * EARTH_RADIUS_M * 1e-4f64.to_radians()).abs() < 1e-6,
        "{east:?}"
    );
}

#[test]
fn raw_drive_reads_calibration_poses_and_scans() {
    let dir = tempfile::tempdir().expect("tmp");
    let drive = write_drive(
        dir.path(),
        &[
            (49.011, 8.42, 112.0, 0.1),
            (49.01101, 8.42001, 112.0, 0.12),
            (49.01102, 8.42002, 112.1, 0.14),
        ],
    );
    let d = RawDrive::open(&drive).expect("open");
    assert_eq!(d.camera_times.len(), 3);
    assert_eq!(d.calibration.camera.width, 1242);
    assert!((d.calibration.camera.fx - 721.5377).abs() < 1e-9);
    let p = d.poses.interpolate(0.01).expect("pose in range");
    assert!(p.translation.vector.norm() > 0.1);
    let scan = d.velodyne(0).expect("scan");
    assert_eq!(scan.len(), 2);
    // A point 10 m ahead of the Velodyne is ~9.73 m in front of camera 2 (the cameras sit
    // 0.27 m ahead of it), near the image centre.
    let c = d.calibration.cam2_from_velo * Point3::new(10.0, 0.0, 0.0);
    assert!((c.z - 9.73).abs() < 0.01, "{c:?}");
    let (u, _) = d.calibration.camera.project(&c.coords).expect("in front");
    assert!((u - 609.6).abs() < 30.0, "{u}");
    // Base (IMU) frame round trip.
    let calib = d.calibration.to_calibration(0.6);
    let via_base =
        calib.base_from_camera.inverse() * calib.base_from_lidar * Point3::new(10.0, 0.0, 0.0);
    assert!((via_base - c).norm() < 1e-9);
    // Malformed OXTS: the file and what was expected are named.
    fs::write(drive.join("oxts/data/0000000001.txt"), "49.0 8.4 nope\n").expect("w");
    let e = RawDrive::open(&drive).unwrap_err().to_string();
    assert!(
        e.contains("0000000001.txt") && e.contains("30 OXTS fields"),
        "{e}"
    );
    fs::write(
        drive.join("oxts/data/0000000001.txt"),
        oxts_line(49.0, 8.4, 1.0, 0.0).replace("8.4", "x"),
    )
    .expect("w");
    let e = RawDrive::open(&drive).unwrap_err().to_string();
    assert!(e.contains("column 2 (lon)"), "{e}");
    fs::write(
        dir.path().join("2011_09_26/calib_velo_to_cam.txt"),
        "R: 1 0 0\n",
    )
    .expect("w");
    let e = RawDrive::open(&drive).unwrap_err().to_string();
    assert!(
        e.contains("calib_velo_to_cam.txt: line 1 (R)") && e.contains("9 finite numbers"),
        "{e}"
    );
}

#[test]
fn tracking_labels_become_tracklets() {
    let dir = tempfile::tempdir().expect("tmp");
    fs::create_dir_all(dir.path().join("label_02")).expect("mkdir");
    fs::create_dir_all(dir.path().join("calib")).expect("mkdir");
    let labels = "0 0 Car 0 0 -1.793451 296.744956 161.752147 455.226042 292.372804 2.000000 1.823255 4.433886 -4.552284 1.858523 13.410495 -2.115488
0 -1 DontCare -1 -1 -10.000000 219.310000 188.490000 245.500000 218.560000 -1000.000000 -1000.000000 -1000.000000 -10.000000 -1.000000 -1.000000 -1.000000
1 0 Car 0 0 -1.796862 294.898777 156.024256 452.199718 284.621269 2.000000 1.823255 4.433886 -4.650955 1.766774 13.581085 -2.121565
1 1 Pedestrian 0 0 -0.5 600.0 150.0 640.0 260.0 1.8 0.6 0.9 1.0 1.6 15.0 -0.4
";
    fs::write(dir.path().join("label_02/0003.txt"), labels).expect("w");
    let calib = "P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R_rect 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_cam 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_velo 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
";
    fs::write(dir.path().join("calib/0003.txt"), calib).expect("w");
    let (tracks, cal) = read_sequence(dir.path(), 3).expect("sequence");
    assert_eq!(tracks.len(), 2);
    assert_eq!(tracks[0].kind, "Car");
    assert_eq!(tracks[0].labels.len(), 2);
    assert_eq!(tracks[0].labels[1].frame, 1);
    assert!((tracks[0].labels[0].location[2] - 13.410495).abs() < 1e-12);
    assert_eq!(tracks[1].kind, "Pedestrian");
    assert!((cal.p[2][3] - 44.85728).abs() < 1e-9);
    assert!((cal.cam0_from_velo.translation.z + 0.2717806).abs() < 1e-12);
    assert!(tracklets(&[]).is_empty());
    fs::write(dir.path().join("label_02/0004.txt"), "0 0 Car 0 0\n").expect("w");
    fs::write(dir.path().join("calib/0004.txt"), calib).expect("w");
    let e = read_sequence(dir.path(), 4).unwrap_err().to_string();
    assert!(
        e.contains("label_02/0004.txt: line 1") && e.contains("17 or 18 fields"),
        "{e}"
    );
}
