use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::*;

fn calib() -> Calibration {
    Calibration {
        camera: CameraIntrinsics {
            width: 320,
            height: 240,
            fx: 230.0,
            fy: 231.0,
            cx: 159.5,
            cy: 119.5,
            distortion: [-0.08, 0.01, 0.001, -0.0005, 0.0],
            rate_hz: 5.0,
        },
        base_from_camera: Isometry3::from_parts(
            Translation3::new(0.2, 0.0, 1.4),
            UnitQuaternion::from_euler_angles(-1.7, 0.0, -std::f64::consts::FRAC_PI_2),
        ),
        base_from_lidar: Isometry3::translation(0.0, 0.0, 1.8),
        robot_base_width_m: 0.6,
        lidar: Some(LidarInfo {
            beams: 32,
            rate_hz: 10.0,
            min_elevation_deg: -30.67,
            max_elevation_deg: 10.67,
            max_range_m: 80.0,
        }),
    }
}

#[test]
fn calibration_round_trips() {
    let c = calib();
    let back = Calibration::parse(Path::new("c.toml"), &c.to_toml()).expect("parse");
    assert_eq!(back.camera, c.camera);
    assert!(
        (back.base_from_camera.to_homogeneous() - c.base_from_camera.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    assert_eq!(back.lidar, c.lidar);
}

#[test]
fn calibration_errors_name_the_field() {
    let text = calib().to_toml().replace("fx = 230.0", "fx = -1.0");
    let e = Calibration::parse(Path::new("dir/calibration.toml"), &text)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dir/calibration.toml") && e.contains("camera.fx"),
        "{e}"
    );
    let text = calib().to_toml().replace("fy = 231.0", "fy = \"x\"");
    let e = Calibration::parse(Path::new("calibration.toml"), &text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("calibration.toml: line"), "{e}");
    let e = Calibration::parse(Path::new("c.toml"), "format_version = 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing field"), "{e}");
}

#[test]
fn undistortion_inverts_distortion() {
    let c = calib().camera;
    for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.6, 0.45), (0.7, 0.5)] {
        let (xd, yd) = c.distort(x, y);
        let (u, v) = (c.fx * xd + c.cx, c.fy * yd + c.cy);
        let (xu, yu) = c.unproject_normalised(u, v);
        assert!(
            (xu - x).abs() < 1e-10 && (yu - y).abs() < 1e-10,
            "{x} {y} -> {xu} {yu}"
        );
    }
}

#[test]
fn pose_interpolation_lerps_and_slerps() {
    let a = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0),
    );
    let b = Isometry3::from_parts(
        Translation3::new(2.0, -4.0, 1.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
    );
    let track = PoseTrack::new(vec![
        StampedPose { t: 10.0, pose: a },
        StampedPose { t: 11.0, pose: b },
    ])
    .expect("track");
    let m = track.interpolate(10.25).expect("inside");
    assert!((m.translation.vector - Vector3::new(0.5, -1.0, 0.25)).norm() < 1e-12);
    assert!((m.rotation.euler_angles().2 - 0.25).abs() < 1e-12);
    assert!(track.interpolate(9.9).is_none() && track.interpolate(11.1).is_none());
    assert_eq!(track.interpolate(11.0), Some(b));
    let text = track.to_text();
    let back = PoseTrack::parse(Path::new("p"), &text).expect("parse");
    let m2 = back.interpolate(10.25).expect("inside");
    assert!((m2.translation.vector - m.translation.vector).norm() < 1e-5);
}

#[test]
fn pose_errors_name_file_and_line() {
    let e = PoseTrack::parse(
        Path::new("poses.txt"),
        "# c\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("poses.txt: line 3") && e.contains("8 fields"),
        "{e}"
    );
    let e = PoseTrack::parse(Path::new("poses.txt"), "0 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 2, column 1"), "{e}");
    let e = PoseTrack::parse(Path::new("poses.txt"), "0 0 0 nan 0 0 0 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("column 4 (z)") && e.contains("finite"), "{e}");
    let e = PoseTrack::parse(Path::new("poses.txt"), "0 0 0 0 0 0 0 2\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unit quaternion"), "{e}");
}

#[test]
fn mot_round_trips_and_reports_errors() {
    let d = vec![Detection {
        frame: 3,
        id: -1,
        left: 10.5,
        top: 20.25,
        width: 30.0,
        height: 60.0,
        confidence: 0.875,
        class: 1,
        visibility: 0.5,
    }];
    let back = mot::parse_mot(Path::new("det.txt"), &mot::to_text(&d)).expect("parse");
    assert_eq!(back, d);
    // MOT17 det.txt with x,y,z = -1 columns is accepted (class read from column 8).
    let m17 = mot::parse_mot(Path::new("det.txt"), "1,-1,1,2,3,4,0.9,-1,-1,-1\n").expect("mot17");
    assert_eq!(m17[0].class, -1);
    let e = mot::parse_mot(Path::new("det.txt"), "1,-1,1,2,3\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("det.txt: line 1") && e.contains("columns"),
        "{e}"
    );
    let e = mot::parse_mot(
        Path::new("det.txt"),
        "1,-1,1,2,3,4,0.9,1\n2,-1,a,2,3,4,0.9,1\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("line 2, column 3 (bb_left)"), "{e}");
}

#[test]
fn lidar_bin_round_trips_and_rejects_truncation() {
    let pts = vec![
        LidarPoint {
            x: 1.0,
            y: -2.0,
            z: 0.5,
            intensity: 0.25,
        },
        LidarPoint {
            x: 3.0,
            y: 4.0,
            z: -1.0,
            intensity: 1.0,
        },
    ];
    let bytes = io::lidar_bin_bytes(&pts);
    assert_eq!(bytes.len(), 32);
    assert_eq!(
        io::parse_lidar_bin(Path::new("s.bin"), &bytes).expect("parse"),
        pts
    );
    let e = io::parse_lidar_bin(Path::new("s.bin"), &bytes[..30])
        .unwrap_err()
        .to_string();
    assert!(e.contains("s.bin: byte 16") && e.contains("16-byte"), "{e}");
}

#[test]
fn timestamps_must_increase() {
    assert_eq!(
        io::parse_timestamps(Path::new("t"), "0.0\n0.2\n").expect("ok"),
        vec![0.0, 0.2]
    );
    let e = io::parse_timestamps(Path::new("cam.txt"), "0.0\n0.2\n0.1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cam.txt: line 3"), "{e}");
}

#[test]
fn recording_directory_round_trips() {
    let dir = tempfile::tempdir().expect("tmp");
    let w = RecordingWriter::new(dir.path());
    let c = calib();
    w.calibration(&c).expect("calib");
    w.camera_times(&[0.0, 0.2]).expect("t");
    w.lidar_times(&[0.0, 0.1, 0.2]).expect("t");
    w.poses(
        &PoseTrack::new(vec![
            StampedPose {
                t: 0.0,
                pose: Isometry3::identity(),
            },
            StampedPose {
                t: 1.0,
                pose: Isometry3::translation(1.0, 0.0, 0.0),
            },
        ])
        .expect("track"),
    )
    .expect("poses");
    let img = image::RgbImage::from_fn(320, 240, |x, y| image::Rgb([x as u8, y as u8, 7]));
    w.image(0, &img).expect("img");
    let depth: Vec<f32> = (0..320 * 240).map(|i| (i % 5000) as f32 * 0.01).collect();
    w.gt_depth(0, 320, 240, &depth).expect("depth");
    let bev = BevMap {
        origin_x: -5.0,
        origin_y: 2.0,
        cell_size: 0.5,
        width: 4,
        height: 2,
        cells: vec![0, 1, 2, 3, 255, 1, 1, 1],
    };
    w.gt_bev(&bev).expect("bev");
    let r = Recording::open(dir.path()).expect("open");
    assert_eq!(r.camera_times.len(), 2);
    assert_eq!(r.image(0).expect("img"), img);
    let d = r.gt_depth(0).expect("depth");
    assert!(d.iter().zip(&depth).all(|(a, b)| (a - b).abs() < 6e-4));
    let b = r.gt_bev().expect("bev");
    assert_eq!(b, bev);
    assert_eq!(b.at(-4.9, 2.9), Some(0)); // north-west cell is row 0
    assert_eq!(b.at(-4.9, 2.1), Some(255));
    assert_eq!(b.at(-5.1, 2.1), None);
    // A label PNG where an RGB image is expected is refused with the file named.
    let e = r.gt_labels(0).unwrap_err().to_string();
    assert!(e.contains("gt/labels/000000.png"), "{e}");
}
