//! `import kitti` on the committed KITTI-layout fixture (`scripts/reference/make_kitti_fixture.py`):
//! the written recording reads back with the recording reader and equals what the KITTI
//! reader (`kitti::raw::RawDrive`, `kitti::tracking::read_labels`) gives; `annotate` runs
//! on it; broken input leaves nothing under the output name.

mod common;

use std::path::{Path, PathBuf};

use common::copy_dir;
use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::import::kitti::{
    grounded, import_kitti, KittiImportOptions, KITTI_IMU_HEIGHT_M,
};
use trackletmapper::import::ImportError;
use trackletmapper::kitti::raw::RawDrive;
use trackletmapper::kitti::tracking::read_labels;
use trackletmapper::recording::Recording;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/kitti")
}

fn drive_dir() -> PathBuf {
    fixture().join("2011_09_26/2011_09_26_drive_0001_sync")
}

fn opts() -> KittiImportOptions {
    KittiImportOptions {
        tracking_labels: Some((fixture().join("tracking"), 0)),
        ..KittiImportOptions::default()
    }
}

fn bar() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

#[test]
fn imported_drive_equals_the_kitti_reader() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("rec");
    let summary = import_kitti(&drive_dir(), &out, &opts(), &bar()).expect("import");
    assert_eq!((summary.camera_frames, summary.lidar_scans), (4, 4));
    let drive = RawDrive::open(drive_dir()).expect("reader");
    let rec = Recording::open(&out).expect("recording reads back");

    let (want, want_poses) = grounded(&drive, 1.8, KITTI_IMU_HEIGHT_M);
    // The grounded base: the IMU lifted by its height, the first pose the identity.
    let lift = nalgebra::Isometry3::translation(0.0, 0.0, KITTI_IMU_HEIGHT_M);
    let raw = drive.calibration.to_calibration(1.8);
    assert!(
        ((lift * raw.base_from_lidar).to_homogeneous() - want.base_from_lidar.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    assert!((want.base_from_lidar.translation.z - (0.93 + 0.7997231)).abs() < 0.01);
    let got = &rec.calibration;
    assert_eq!(got.camera, want.camera);
    for (a, b) in [
        (&got.base_from_camera, &want.base_from_camera),
        (&got.base_from_lidar, &want.base_from_lidar),
    ] {
        assert!((a.to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-9);
    }

    let t0 = drive.t0();
    assert_eq!(rec.camera_times.len(), drive.camera_times.len());
    for (a, b) in rec.camera_times.iter().zip(&drive.camera_times) {
        assert!((a - (b - t0)).abs() < 1e-6, "camera time {a} vs {}", b - t0);
    }
    for (a, b) in rec.lidar_times.iter().zip(&drive.velodyne_times) {
        assert!((a - (b - t0)).abs() < 1e-6, "lidar time {a} vs {}", b - t0);
    }
    // Every OXTS pose is in poses.txt unchanged (6-decimal metres, 9-decimal quaternions),
    // and the extrapolated ends cover every sensor stamp.
    assert_eq!(want_poses.len(), drive.poses.len());
    for (g, r) in want_poses.poses().iter().zip(drive.poses.poses()) {
        let expect = lift * r.pose * lift.inverse();
        assert!(
            (g.pose.to_homogeneous() - expect.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
    }
    for p in want_poses.poses() {
        let q = rec.world_from_base(p.t).expect("pose inside the track");
        assert!((q.to_homogeneous() - p.pose.to_homogeneous()).abs().max() < 2e-6);
    }
    assert_eq!(rec.poses.len(), drive.poses.len() + 2);
    for &t in rec.camera_times.iter().chain(&rec.lidar_times) {
        assert!(
            rec.world_from_base(t).is_some(),
            "no pose at sensor time {t}"
        );
    }

    for i in 0..4 {
        let theirs = image::open(drive.image_path(i)).expect("png").to_rgb8();
        assert_eq!(rec.image(i).expect("image"), theirs, "image {i}");
        assert_eq!(
            rec.scan(i).expect("scan"),
            drive.velodyne(i).expect("velodyne"),
            "scan {i}"
        );
    }

    // Tracking labels: Car and Pedestrian kept; DontCare and Tram dropped.
    let labels = read_labels(&fixture().join("tracking/label_02/0000.txt")).expect("labels");
    let dets = rec.detections().expect("det.txt");
    assert_eq!(dets.len(), 8);
    for (d, l) in dets.iter().zip(
        labels
            .iter()
            .filter(|l| l.kind == "Car" || l.kind == "Pedestrian"),
    ) {
        assert_eq!(d.frame, l.frame + 1);
        assert_eq!(d.class, if l.kind == "Car" { 3 } else { 1 });
        assert!((d.left - (l.bbox[0] - 0.5)).abs() < 1e-9);
        assert!((d.top - (l.bbox[1] - 0.5)).abs() < 1e-9);
        assert!((d.width - (l.bbox[2] - l.bbox[0] + 1.0)).abs() < 1e-9);
        assert!((d.height - (l.bbox[3] - l.bbox[1] + 1.0)).abs() < 1e-9);
    }

    // An existing output is not overwritten without --force.
    let e = import_kitti(&drive_dir(), &out, &opts(), &bar()).expect_err("exists");
    assert!(matches!(e, ImportError::Exists { .. }), "{e}");
    let forced = KittiImportOptions {
        force: true,
        ..opts()
    };
    import_kitti(&drive_dir(), &out, &forced, &bar()).expect("forced");

    // annotate runs on the imported drive, from sensor data only.
    let ann = tmp.path().join("annotation");
    // The paper's rule: one KITTI drive is no area of many runs.
    let cfg = AnnotateConfig {
        rule: trackletmapper::annotate::traffic::Rule::Paper,
        ..AnnotateConfig::default()
    };
    let stats = annotate(&rec, &ann, &cfg, &NoProgress).expect("annotate");
    assert!(!stats.is_empty());
    assert_eq!(stats[0].frames, 4);
}

#[test]
fn broken_drives_fail_naming_the_file_and_leave_nothing() {
    let tmp = tempfile::tempdir().expect("tmp");
    copy_dir(&fixture(), &tmp.path().join("kitti"), &[]);
    let drive = tmp
        .path()
        .join("kitti/2011_09_26/2011_09_26_drive_0001_sync");
    let out = tmp.path().join("out/rec");
    let scan = drive.join("velodyne_points/data/0000000002.bin");
    let bytes = std::fs::read(&scan).expect("scan");
    std::fs::write(&scan, &bytes[..bytes.len() - 6]).expect("truncate");
    let e = import_kitti(&drive, &out, &KittiImportOptions::default(), &bar())
        .expect_err("truncated scan")
        .to_string();
    assert!(
        e.contains("0000000002.bin") && e.contains("16-byte points"),
        "{e}"
    );
    assert!(!out.exists(), "a failed import left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path().join("out"))
        .expect("out dir")
        .collect();
    assert!(leftovers.is_empty(), "temp dirs left: {leftovers:?}");
    std::fs::write(&scan, &bytes).expect("restore");

    std::fs::write(drive.join("image_02/data/0000000001.png"), b"not a png").expect("w");
    let e = import_kitti(&drive, &out, &KittiImportOptions::default(), &bar())
        .expect_err("bad png")
        .to_string();
    assert!(e.contains("0000000001.png") && e.contains("PNG"), "{e}");
    assert!(!out.exists());

    // Labels of a longer sequence than the drive: the wrong sequence, named.
    let labels = tmp.path().join("kitti/tracking/label_02/0000.txt");
    std::fs::write(
        &labels,
        "9 0 Car 0 0 -1.79 500.0 150.0 620.0 240.0 1.5 1.6 3.9 0.5 1.6 12.0 -1.57\n",
    )
    .expect("w");
    let e = import_kitti(
        &drive,
        &out,
        &KittiImportOptions {
            tracking_labels: Some((tmp.path().join("kitti/tracking"), 0)),
            ..KittiImportOptions::default()
        },
        &bar(),
    )
    .expect_err("label beyond the drive")
    .to_string();
    assert!(
        e.contains("label_02/0000.txt") && e.contains("frame 9"),
        "{e}"
    );
}
