//! `import bag` against an outside writer and reader: the fixture bag was written by
//! `rosbags` (`scripts/reference/make_bag_fixture.py`: little- and big-endian CDR, rgb8 /
//! bgr8 / mono8 / padded rows, PNG CompressedImage, PointCloud2 with an odd point step and
//! field order, a tf chain) and `rosbags`' own decoding is in `expected.json`
//! (`scripts/reference/read_bag_rosbags.py`). The imported recording must equal it, replay
//! through `annotate`, and bad input must fail naming topic / message / field with nothing
//! left under the output name.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;
use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::import::bag::{import_bag, Bag, BagImportOptions};
use trackletmapper::map::stage::{build_map, MapConfig, ModelSource, PixelSource};
use trackletmapper::recording::Recording;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bag")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).expect("json"))
        .expect("json")
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn iso(v: &Value) -> Isometry3<f64> {
    let t = &v["translation"];
    let q = &v["rotation_xyzw"];
    Isometry3::from_parts(
        Translation3::new(f(&t[0]), f(&t[1]), f(&t[2])),
        UnitQuaternion::from_quaternion(Quaternion::new(f(&q[3]), f(&q[0]), f(&q[1]), f(&q[2]))),
    )
}

fn close(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) -> bool {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max() < tol
}

fn bar() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

fn import(opts: &BagImportOptions) -> (tempfile::TempDir, PathBuf, Result<Recording, String>) {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("rec");
    let bag = Bag::open(&fixtures().join("city")).expect("open bag");
    let r = import_bag(&bag, &out, opts, &bar())
        .map_err(|e| e.to_string())
        .map(|_| Recording::open(&out).expect("reads back"));
    (tmp, out, r)
}

#[test]
fn imported_bag_equals_rosbags_decoding() {
    let exp = expected();
    let (tmp, _out, rec) = import(&BagImportOptions::default());
    let rec = rec.expect("import");
    let odom = exp["odom"].as_array().expect("odom");
    let t0 = f(&odom[0]["t"]);

    // Camera intrinsics from CameraInfo.
    let info = &exp["camera_info"];
    let cam = &rec.calibration.camera;
    assert_eq!(
        (cam.width as u64, cam.height as u64),
        (
            info["width"].as_u64().expect("w"),
            info["height"].as_u64().expect("h")
        )
    );
    let k = &info["k"];
    assert_eq!(
        [cam.fx, cam.fy, cam.cx, cam.cy],
        [f(&k[0]), f(&k[4]), f(&k[2]), f(&k[5])]
    );
    for i in 0..5 {
        assert_eq!(cam.distortion[i], f(&info["d"][i]));
    }

    // Images: every encoding, both endiannesses, padded rows.
    let images = exp["images"].as_array().expect("images");
    assert_eq!(rec.camera_times.len(), images.len());
    for (i, img) in images.iter().enumerate() {
        assert!((rec.camera_times[i] - (f(&img["t"]) - t0)).abs() < 1e-6);
        let want: Vec<u8> = img["rgb"]
            .as_array()
            .expect("rgb")
            .iter()
            .map(|v| v.as_u64().expect("u8") as u8)
            .collect();
        assert_eq!(
            rec.image(i).expect("image").as_raw(),
            &want,
            "image {i} ({})",
            img["encoding"]
        );
    }

    // Clouds: odd layout, big-endian scan, NaN point dropped.
    let clouds = exp["clouds"].as_array().expect("clouds");
    assert_eq!(rec.lidar_times.len(), clouds.len());
    for (i, c) in clouds.iter().enumerate() {
        assert!((rec.lidar_times[i] - (f(&c["t"]) - t0)).abs() < 1e-6);
        let ours = rec.scan(i).expect("scan");
        let theirs = c["points"].as_array().expect("points");
        assert_eq!(ours.len(), theirs.len(), "scan {i}");
        for (p, q) in ours.iter().zip(theirs) {
            assert_eq!(
                [p.x, p.y, p.z, p.intensity],
                [0, 1, 2, 3].map(|k| f(&q[k]) as f32)
            );
        }
    }
    assert_eq!(
        rec.scan(0).expect("scan").len(),
        299,
        "the NaN point is dropped"
    );

    // Extrinsics: the tf chains base_link → camera_link → camera_optical and base_link → lidar_link.
    let tf: Vec<&Value> = exp["tf_static"].as_array().expect("tf").iter().collect();
    let edge = |child: &str| iso(tf.iter().find(|t| t["child"] == child).expect("edge"));
    let base_from_optical = edge("camera_link") * edge("camera_optical");
    assert!(close(
        &rec.calibration.base_from_camera,
        &base_from_optical,
        1e-12
    ));
    assert!(close(
        &rec.calibration.base_from_lidar,
        &edge("lidar_link"),
        1e-12
    ));
    // The optical frame: its z (forward) is the base's x turned 0.2 rad down about y.
    let z = rec.calibration.base_from_camera.rotation * nalgebra::Vector3::z();
    assert!(
        (z.x - 0.2f64.cos()).abs() < 1e-9 && (z.z + 0.2f64.sin()).abs() < 1e-9,
        "{z:?}"
    );

    // Poses from /odom (mixed endianness), 6-decimal metres in poses.txt.
    assert_eq!(rec.poses.len(), odom.len());
    for (p, o) in rec.poses.poses().iter().zip(odom) {
        assert!((p.t - (f(&o["t"]) - t0)).abs() < 1e-6);
        assert!(close(&p.pose, &iso(o), 2e-6));
    }

    // The imported bag replays through detect (the test YOLO model) and annotate.
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/detect/yolo_test.onnx");
    let mut det = trackletmapper::detect::YoloDetector::load(&model, [640, 640], 1).expect("model");
    trackletmapper::detect::detect_recording(&rec, &mut det, &Default::default(), &bar())
        .expect("detect");
    assert!(!rec.detections().expect("det.txt").is_empty());
    let stats = annotate(
        &rec,
        &rec.root.join(trackletmapper::annotate::stage::DEFAULT_DIR),
        &AnnotateConfig {
            rule: trackletmapper::annotate::traffic::Rule::Paper,
            ..AnnotateConfig::default()
        },
        &NoProgress,
    )
    .expect("annotate");
    assert_eq!(stats[0].frames, images.len());

    // … and through map, with the 16×12 segmentation fixture model (tests/fixtures/segment).
    let source = PixelSource::model(ModelSource {
        model: Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/segment/model.onnx"),
        sidecar: None,
        class_map: Some(vec![0, 1, 2, 3, 255]),
        threads: 1,
    });
    let summary = build_map(
        std::slice::from_ref(&rec.root),
        &source,
        &tmp.path().join("map"),
        &MapConfig::default(),
        &NoProgress,
    )
    .expect("map");
    assert!(summary.cells > 0, "the bag's frames observed no map cell");
}

#[test]
fn compressed_images_and_pose_stamped_topics() {
    let exp = expected();
    let (_tmp, _out, rec) = import(&BagImportOptions {
        image_topic: Some("/camera/compressed".into()),
        pose_topic: Some("/pose".into()),
        ..BagImportOptions::default()
    });
    let rec = rec.expect("import");
    let compressed = exp["compressed"].as_array().expect("compressed");
    assert_eq!(rec.camera_times.len(), compressed.len());
    for (i, c) in compressed.iter().enumerate() {
        let want: Vec<u8> = c["rgb"]
            .as_array()
            .expect("rgb")
            .iter()
            .map(|v| v.as_u64().expect("u8") as u8)
            .collect();
        assert_eq!(rec.image(i).expect("image").as_raw(), &want);
    }
    let pose = exp["pose"].as_array().expect("pose");
    assert_eq!(rec.poses.len(), pose.len());
    for (p, o) in rec.poses.poses().iter().zip(pose) {
        assert!(close(&p.pose, &iso(o), 2e-6));
    }
}

#[test]
fn bad_input_names_topic_message_and_field_and_leaves_nothing() {
    let cases: Vec<(BagImportOptions, Vec<&str>)> = vec![
        (
            BagImportOptions {
                image_topic: Some("/camera/yuv".into()),
                ..Default::default()
            },
            vec!["topic /camera/yuv, message 0", "field encoding", "yuv422"],
        ),
        (
            BagImportOptions {
                cloud_topic: Some("/points_noxyz".into()),
                ..Default::default()
            },
            vec!["topic /points_noxyz, message 0", "no \"z\" field"],
        ),
        (
            BagImportOptions {
                image_topic: Some("/camera/missing".into()),
                ..Default::default()
            },
            vec![
                "topic /camera/missing",
                "no such topic",
                "/camera/image_raw",
            ],
        ),
        (
            BagImportOptions {
                base_frame: Some("chassis".into()),
                pose_topic: Some("/pose".into()),
                ..Default::default()
            },
            vec!["no tf between chassis and camera_optical", "base_link"],
        ),
        (
            BagImportOptions {
                cloud_topic: Some("/odom".into()),
                ..Default::default()
            },
            vec![
                "topic /odom",
                "expected sensor_msgs/msg/PointCloud2, found nav_msgs/msg/Odometry",
            ],
        ),
    ];
    for (opts, needles) in cases {
        let (_tmp, out, r) = import(&opts);
        let e = r.expect_err("refused");
        for n in needles {
            assert!(e.contains(n), "{n:?} not in: {e}");
        }
        assert!(!out.exists(), "a failed import left {}", out.display());
        let left: Vec<_> = std::fs::read_dir(out.parent().expect("parent"))
            .expect("dir")
            .collect();
        assert!(left.is_empty(), "temp dirs left behind: {left:?}");
    }

    // A truncated bag: the file and the failure are named.
    let tmp = tempfile::tempdir().expect("tmp");
    let bytes = std::fs::read(fixtures().join("city/city.mcap")).expect("mcap");
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let e = Bag::open(&cut).err().expect("truncated").to_string();
    assert!(
        e.contains("cut.mcap") && e.contains("truncated or corrupt MCAP"),
        "{e}"
    );
    let e = Bag::open(tmp.path()).err().expect("no mcap").to_string();
    assert!(e.contains("cut.mcap") || e.contains("truncated"), "{e}");
}
