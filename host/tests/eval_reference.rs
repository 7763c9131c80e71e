//! Image IoU (`eval::images`) against a NumPy confusion-matrix reference on the same PNGs
//! (`host/tests/fixtures/eval/`, made by `scripts/reference/iou_numpy.py`): counts
//! exactly, IoU / mIoU / accuracy to 1e-12, and the CSV written from the same matrix.
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use trackletmapper::eval::images::{confusion_csv, image_iou, GroundTruth, Predictions};
use trackletmapper::recording::{Calibration, CameraIntrinsics, PoseTrack, Recording, StampedPose};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/eval")
}

/// A recording of three 40×30 frames (only its size and frame count matter here).
fn recording() -> Recording {
    let camera = CameraIntrinsics {
        width: 40,
        height: 30,
        fx: 30.0,
        fy: 30.0,
        cx: 19.5,
        cy: 14.5,
        distortion: [0.0; 5],
        rate_hz: 5.0,
    };
    let pose = |t: f64| StampedPose {
        t,
        pose: Isometry3::identity(),
    };
    Recording {
        root: fixture(),
        calibration: Calibration {
            camera,
            base_from_camera: Isometry3::identity(),
            base_from_lidar: Isometry3::identity(),
            robot_base_width_m: 0.6,
            lidar: None,
        },
        camera_times: vec![0.0, 0.2, 0.4],
        lidar_times: Vec::new(),
        poses: PoseTrack::new(vec![pose(0.0), pose(1.0)]).expect("poses"),
    }
}

#[test]
fn image_iou_equals_numpy() {
    let reference: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixture().join("reference.json")).expect("read"))
            .expect("json");
    let e = image_iou(
        &recording(),
        Predictions::Labels(fixture().join("pred")),
        &GroundTruth::Dir(fixture().join("gt")),
        1,
        &|| {},
    )
    .expect("eval");
    assert_eq!(e.frames, 3);
    for (g, row) in reference["counts"]
        .as_array()
        .expect("counts")
        .iter()
        .enumerate()
    {
        for (p, v) in row.as_array().expect("row").iter().enumerate() {
            assert_eq!(
                e.confusion.counts[g][p],
                v.as_u64().expect("count"),
                "[{g}][{p}]"
            );
        }
        assert_eq!(
            e.confusion.missed[g],
            reference["missed"][g].as_u64().expect("missed")
        );
    }
    for (k, (_, iou)) in e.metrics.iou.iter().enumerate() {
        let want = reference["iou"][k].as_f64().expect("iou");
        assert!((iou.expect("defined") - want).abs() < 1e-12, "class {k}");
    }
    let miou = reference["miou"].as_f64().expect("miou");
    assert!((e.metrics.miou.expect("miou") - miou).abs() < 1e-12);
    let acc = reference["accuracy"].as_f64().expect("accuracy");
    assert!((e.metrics.accuracy.expect("accuracy") - acc).abs() < 1e-12);
    // The CSV holds the same counts.
    let csv = confusion_csv(&e.confusion);
    let road: Vec<u64> = csv
        .lines()
        .nth(2)
        .expect("road row")
        .split(',')
        .skip(1)
        .map(|v| v.parse().expect("count"))
        .collect();
    assert_eq!(road[..4], e.confusion.counts[1]);
    assert_eq!(road[4], e.confusion.missed[1]);
}

#[test]
fn a_missing_prediction_frame_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::copy(
        fixture().join("pred/000000.png"),
        tmp.path().join("000000.png"),
    )
    .expect("copy");
    let e = image_iou(
        &recording(),
        Predictions::Labels(tmp.path().to_path_buf()),
        &GroundTruth::Dir(fixture().join("gt")),
        1,
        &|| {},
    )
    .expect_err("frames 1 and 2 are missing")
    .to_string();
    assert!(e.contains("000001.png"), "{e}");
}
