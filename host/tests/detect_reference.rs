//! The detector against outside references (fixtures: `scripts/reference/make_yolo_test_model.py`
//! and `scripts/reference/yolo_postprocess_numpy.py`):
//! * decode + class-wise NMS = the NumPy reference on the same outputs (same kept boxes in
//!   the same order, boxes within 1e-4 px, scores within 1e-9);
//! * the letterbox = cv2 (Ultralytics arithmetic; resize within 1 grey level);
//! * our ONNX Runtime output = Python onnxruntime's on the same image;
//! * `detect_recording` writes the reference boxes into `det.txt`;
//! * models of the wrong layout are refused with the model named.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde_json::Value;
use trackletmapper::detect::{
    decode_nms, detect_recording, ClassMap, DetectOptions, Letterbox, PostprocessOptions,
    YoloDetector,
};
use trackletmapper::recording::{Calibration, CameraIntrinsics, Recording, RecordingWriter};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/detect")
}

fn reference() -> Value {
    let text = std::fs::read_to_string(fixtures().join("reference.json")).expect("reference.json");
    serde_json::from_str(&text).expect("json")
}

fn read_f32(name: &str) -> Vec<f32> {
    std::fs::read(fixtures().join(name))
        .expect("output bin")
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn rgb(name: &str) -> image::RgbImage {
    image::open(fixtures().join(name)).expect("png").to_rgb8()
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn case_options(reference: &Value, case: &Value) -> PostprocessOptions {
    let p = case.get("params").unwrap_or(&reference["params"]);
    PostprocessOptions {
        score_threshold: f(&p["score"]),
        iou_threshold: f(&p["iou"]),
        max_det: p["max_det"].as_u64().expect("max_det") as usize,
        class_map: ClassMap::coco(),
    }
}

/// Our boxes for one case's output, compared with the reference's kept set.
fn check_case(case: &Value, opts: &PostprocessOptions, output: &[f32]) {
    let name = case["name"].as_str().expect("name");
    let shape = case["shape"].as_array().expect("shape");
    let (channels, anchors) = (
        shape[0].as_u64().expect("c") as usize,
        shape[1].as_u64().expect("a") as usize,
    );
    let size = case["size"].as_array().expect("size");
    let src = [
        size[0].as_u64().expect("w") as usize,
        size[1].as_u64().expect("h") as usize,
    ];
    let lb = if name.starts_with("dense") {
        // The dense case is post-processing only, with the fixture's own letterbox.
        Letterbox {
            src,
            dst: [640, 640],
            inner: [640, 480],
            ratio: f(&case["ratio"]),
            pad: [0, 80],
        }
    } else {
        Letterbox::new(src, [640, 640])
    };
    assert!(
        (lb.ratio - f(&case["ratio"])).abs() < 1e-12,
        "{name}: ratio"
    );
    let pad = case["pad"].as_array().expect("pad");
    assert_eq!(
        lb.pad,
        [
            pad[0].as_u64().expect("l") as usize,
            pad[1].as_u64().expect("t") as usize
        ],
        "{name}: pad"
    );
    let ours = decode_nms(output, channels - 4, anchors, opts);
    let theirs = case["detections"].as_array().expect("detections");
    assert!(!theirs.is_empty(), "{name}: the fixture must keep boxes");
    let our_anchors: Vec<usize> = ours.iter().map(|b| b.anchor).collect();
    let their_anchors: Vec<usize> = theirs
        .iter()
        .map(|d| d["anchor"].as_u64().expect("anchor") as usize)
        .collect();
    assert_eq!(our_anchors, their_anchors, "{name}: kept set and order");
    for (o, t) in ours.iter().zip(theirs) {
        assert_eq!(o.model_class as u64, t["model_class"].as_u64().expect("mc"));
        assert_eq!(o.class.id() as i64, t["class"].as_i64().expect("class"));
        assert!((o.score - f(&t["score"])).abs() < 1e-9, "{name}: score");
        let img = lb.to_image(&o.xyxy);
        for k in 0..4 {
            assert!(
                (o.xyxy[k] - f(&t["letterbox_xyxy"][k])).abs() < 1e-4,
                "{name}: letterbox box"
            );
            assert!(
                (img[k] - f(&t["image_xyxy"][k])).abs() < 1e-4,
                "{name}: image box {img:?} vs {}",
                t["image_xyxy"]
            );
        }
    }
}

#[test]
fn decode_and_nms_equal_the_numpy_reference() {
    let reference = reference();
    let cases = reference["cases"].as_array().expect("cases");
    assert!(cases.len() >= 5);
    for case in cases {
        let output = read_f32(case["output"].as_str().expect("output"));
        check_case(case, &case_options(&reference, case), &output);
    }
}

#[test]
fn letterbox_equals_opencv() {
    let src = rgb("resize.png");
    let lb = Letterbox::new([500, 375], [640, 640]);
    assert_eq!(lb.inner, [640, 480]);
    let ours = lb.apply(src.as_raw());
    let theirs = rgb("resize_letterbox.png");
    let worst = ours
        .iter()
        .zip(theirs.as_raw())
        .map(|(&a, &b)| (a as i32 - b as i32).abs())
        .max()
        .expect("pixels");
    assert!(
        worst <= 1,
        "letterbox differs from cv2 by {worst} grey levels"
    );
    // Padding only: exact.
    let src = rgb("pad_only.png");
    let lb = Letterbox::new([640, 480], [640, 640]);
    let out = lb.apply(src.as_raw());
    assert_eq!(&out[..640 * 80 * 3], &vec![114u8; 640 * 80 * 3][..]);
    assert_eq!(&out[640 * 80 * 3..640 * 560 * 3], src.as_raw().as_slice());
}

fn detector() -> YoloDetector {
    YoloDetector::load(&fixtures().join("yolo_test.onnx"), [640, 640], 1).expect("load test model")
}

#[test]
fn ort_output_equals_python_onnxruntime() {
    let mut det = detector();
    assert_eq!(det.input_wh, [640, 640]);
    assert_eq!(
        (det.classes, det.anchors, det.fixed_batch),
        (Some(80), Some(100), None)
    );
    let mut input = Vec::new();
    for (name, size) in [("pad_only.png", [640, 480]), ("resize.png", [500, 375])] {
        Letterbox::new(size, [640, 640]).tensor_into(rgb(name).as_raw(), &mut input);
    }
    let (classes, anchors, out) = det.run(input, 2).expect("run");
    assert_eq!((classes, anchors), (80, 100));
    let reference = reference();
    // Pad-only: the same input tensor, so the same numbers up to float summation order.
    // Resize: our bilinear resize may differ from cv2's by one grey level in places, which
    // the test model amplifies (gain 8, box scale 200 px): boxes within 0.1 px, scores 1e-3.
    for (k, (bin, box_tol, score_tol)) in [
        ("pad_only_output.bin", 1e-3f32, 1e-5f32),
        ("resize_output.bin", 0.1, 1e-3),
    ]
    .into_iter()
    .enumerate()
    {
        let theirs = read_f32(bin);
        let ours = &out[k * 8400..(k + 1) * 8400];
        let worst = |range: std::ops::Range<usize>| {
            ours[range.clone()]
                .iter()
                .zip(&theirs[range])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max)
        };
        let (boxes, scores) = (worst(0..400), worst(400..8400));
        assert!(
            boxes <= box_tol,
            "{bin}: boxes: max |ours - onnxruntime| = {boxes}"
        );
        assert!(
            scores <= score_tol,
            "{bin}: scores: max |ours - onnxruntime| = {scores}"
        );
    }
    // The pad-only image letterboxes exactly as cv2, so the full pipeline keeps the same boxes.
    let case = &reference["cases"][0];
    assert_eq!(case["name"], "pad_only");
    check_case(case, &case_options(&reference, case), &out[..8400]);
}

#[test]
fn detect_recording_writes_the_reference_boxes() {
    let dir = tempfile::tempdir().expect("tmp");
    let root = dir.path().join("rec");
    let w = RecordingWriter::new(&root);
    w.calibration(&Calibration {
        camera: CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        },
        base_from_camera: Isometry3::identity(),
        base_from_lidar: Isometry3::identity(),
        robot_base_width_m: 0.6,
        lidar: None,
    })
    .expect("calib");
    let img = rgb("pad_only.png");
    let times: Vec<f64> = (0..3).map(|i| i as f64 * 0.2).collect();
    for i in 0..3 {
        w.image(i, &img).expect("image");
    }
    w.camera_times(&times).expect("times");
    w.lidar_times(&times).expect("times");
    std::fs::write(root.join("poses.txt"), "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n").expect("poses");
    let rec = Recording::open(&root).expect("open");
    let mut det = detector();
    let opts = DetectOptions {
        batch: 2,
        ..DetectOptions::default()
    };
    let summary =
        detect_recording(&rec, &mut det, &opts, &indicatif::ProgressBar::hidden()).expect("detect");
    let reference = reference();
    // Boxes that the reference clips to zero area (inside the padding) are not objects.
    let theirs: Vec<&Value> = reference["cases"][0]["detections"]
        .as_array()
        .expect("dets")
        .iter()
        .filter(|d| {
            let b = &d["image_xyxy"];
            f(&b[2]) > f(&b[0]) && f(&b[3]) > f(&b[1])
        })
        .collect();
    assert!(
        theirs.len() >= 5,
        "the fixture keeps {} boxes inside the image",
        theirs.len()
    );
    assert_eq!(summary.frames, 3);
    assert_eq!(summary.detections, 3 * theirs.len());
    let written = rec.detections().expect("det.txt");
    for frame in 1..=3u32 {
        let ours: Vec<_> = written.iter().filter(|d| d.frame == frame).collect();
        assert_eq!(ours.len(), theirs.len());
        for (o, t) in ours.iter().zip(&theirs) {
            let b = &t["image_xyxy"];
            // MOT boxes: top-left at −0.5 on the image border, 2 decimals in the file.
            assert!((o.left - (f(&b[0]) - 0.5)).abs() <= 0.006);
            assert!((o.top - (f(&b[1]) - 0.5)).abs() <= 0.006);
            assert!((o.width - (f(&b[2]) - f(&b[0]))).abs() <= 0.011);
            assert!((o.height - (f(&b[3]) - f(&b[1]))).abs() <= 0.011);
            assert_eq!(o.class as i64, t["class"].as_i64().expect("class"));
            assert_eq!(o.id, -1);
        }
    }
    // A class map naming a class the model does not have is refused before any work.
    let opts = DetectOptions {
        post: PostprocessOptions {
            class_map: ClassMap::parse("0=pedestrian,90=vehicle").expect("map"),
            ..PostprocessOptions::default()
        },
        ..DetectOptions::default()
    };
    let e = detect_recording(&rec, &mut det, &opts, &indicatif::ProgressBar::hidden())
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("yolo_test.onnx") && e.contains("class 90"),
        "{e}"
    );
}

#[test]
fn models_of_other_layouts_are_refused() {
    for (file, needle) in [
        ("yolo_bad_transposed.onnx", "transposed"),
        ("yolo_bad_rank4.onnx", "N×(4+C)×A"),
    ] {
        let e = YoloDetector::load(&fixtures().join(file), [640, 640], 1)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains(file) && e.contains(needle), "{e}");
    }
    let e = YoloDetector::load(&fixtures().join("reference.json"), [640, 640], 1)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("reference.json") && e.contains("not a loadable ONNX model"),
        "{e}"
    );
}
