//! Host bad-input corpus: every malformed recording file gives a clear error that names the
//! file and the line / field / byte, and none panics.
//!
//! Each case starts from a valid recording written with `RecordingWriter` (so the corpus
//! follows the format as it evolves), breaks one file the way real data breaks (truncated
//! or corrupt PNGs, a PNG that claims a gigantic size, LiDAR scans whose size is not a
//! multiple of 16 bytes or that hold NaN, NaN/inf poses, non-monotonic timestamps, missing
//! calibration keys, detection lines with the wrong column count, an empty recording; a
//! segmentation model with the wrong output or input channels, truncated, or with a corrupt
//! sidecar; recordings the annotation stage must refuse or skip), and checks the reader's
//! error text. Every read runs under `catch_unwind`, so a panic is reported as such, with
//! the case name.
use std::f64::consts::FRAC_PI_2;
use std::fs;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use trackletmapper::recording::{
    Calibration, CameraIntrinsics, Detection, LidarPoint, PoseTrack, Recording, RecordingWriter,
    StampedPose,
};

const W: u32 = 32;
const H: u32 = 24;

fn calibration() -> Calibration {
    Calibration {
        camera: CameraIntrinsics {
            width: W,
            height: H,
            fx: 30.0,
            fy: 30.0,
            cx: 15.5,
            cy: 11.5,
            distortion: [0.0; 5],
            rate_hz: 5.0,
        },
        base_from_camera: Isometry3::from_parts(
            Translation3::new(0.2, 0.0, 1.4),
            UnitQuaternion::from_euler_angles(-FRAC_PI_2, 0.0, -FRAC_PI_2),
        ),
        base_from_lidar: Isometry3::translation(0.0, 0.0, 1.8),
        robot_base_width_m: 0.6,
        lidar: None,
    }
}

/// A small valid recording: 2 camera frames, 2 scans, 3 poses, 2 detections.
fn write_valid(root: &Path) {
    let w = RecordingWriter::new(root);
    w.calibration(&calibration()).expect("calibration");
    w.camera_times(&[0.0, 0.2]).expect("camera times");
    w.lidar_times(&[0.0, 0.1]).expect("lidar times");
    let poses = PoseTrack::new(vec![
        StampedPose {
            t: 0.0,
            pose: Isometry3::identity(),
        },
        StampedPose {
            t: 0.5,
            pose: Isometry3::translation(0.5, 0.0, 0.0),
        },
        StampedPose {
            t: 1.0,
            pose: Isometry3::translation(1.0, 0.0, 0.0),
        },
    ])
    .expect("track");
    w.poses(&poses).expect("poses");
    let img = image::RgbImage::from_fn(W, H, |x, y| image::Rgb([x as u8 * 7, y as u8 * 9, 40]));
    w.image(0, &img).expect("image 0");
    w.image(1, &img).expect("image 1");
    let pts: Vec<LidarPoint> = (0..10)
        .map(|i| LidarPoint {
            x: i as f32,
            y: 1.0,
            z: -1.5,
            intensity: 0.5,
        })
        .collect();
    w.scan(0, &pts).expect("scan 0");
    w.scan(1, &pts).expect("scan 1");
    let det = |frame, id| Detection {
        frame,
        id,
        left: 3.0,
        top: 4.0,
        width: 5.0,
        height: 9.0,
        confidence: 0.9,
        class: 1,
        visibility: 1.0,
    };
    w.detections(&[det(1, -1), det(2, -1)]).expect("detections");
}

/// Runs `read` on a fresh valid recording broken by `corrupt`; the read must return an
/// error whose text contains every one of `must_name`.
fn case<T: std::fmt::Debug>(
    name: &str,
    corrupt: impl FnOnce(&Path),
    read: impl FnOnce(&Path) -> Result<T, String>,
    must_name: &[&str],
) {
    let dir = tempfile::tempdir().expect("tempdir");
    write_valid(dir.path());
    corrupt(dir.path());
    let out = catch_unwind(AssertUnwindSafe(|| read(dir.path())));
    let res = match out {
        Ok(r) => r,
        Err(_) => panic!("case {name}: the reader panicked"),
    };
    let msg = match res {
        Ok(v) => panic!("case {name}: accepted bad input, got {v:?}"),
        Err(m) => m,
    };
    for needle in must_name {
        assert!(
            msg.contains(needle),
            "case {name}: error {msg:?} does not name {needle:?}"
        );
    }
}

fn open(root: &Path) -> Result<Recording, String> {
    Recording::open(root).map_err(|e| e.to_string())
}

fn image0(root: &Path) -> Result<image::RgbImage, String> {
    open(root)?.image(0).map_err(|e| e.to_string())
}

fn scan0(root: &Path) -> Result<Vec<LidarPoint>, String> {
    open(root)?.scan(0).map_err(|e| e.to_string())
}

fn detections(root: &Path) -> Result<Vec<Detection>, String> {
    open(root)?.detections().map_err(|e| e.to_string())
}

fn edit(root: &Path, rel: &str, f: impl FnOnce(String) -> String) {
    let p = root.join(rel);
    let text = fs::read_to_string(&p).expect("read");
    fs::write(&p, f(text)).expect("write");
}

fn edit_bytes(root: &Path, rel: &str, f: impl FnOnce(Vec<u8>) -> Vec<u8>) {
    let p = root.join(rel);
    let bytes = fs::read(&p).expect("read");
    fs::write(&p, f(bytes)).expect("write");
}

/// Replaces line `n` (1-based, counting every line) of a text file.
fn replace_line(text: String, n: usize, with: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[n - 1] = with.to_string();
    lines.join("\n") + "\n"
}

/// Line number (1-based) of the `k`-th data line (skipping blanks and `#` comments).
/// Whether the TOML line `l` assigns `key`.
fn assigns(l: &str, key: &str) -> bool {
    let s = l.trim_start();
    s.starts_with(key) && s[key.len()..].trim_start().starts_with('=')
}

/// `text` with every `key = …` line replaced by `line`.
fn set_key(text: &str, key: &str, line: &str) -> String {
    text.lines()
        .map(|l| if assigns(l, key) { line } else { l })
        .collect::<Vec<_>>()
        .join("\n")
}

fn data_line(root: &Path, rel: &str, k: usize) -> usize {
    let text = fs::read_to_string(root.join(rel)).expect("read");
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim().starts_with('#'))
        .nth(k)
        .map(|(i, _)| i + 1)
        .expect("data line")
}

const IMG: &str = "camera/images/000000.png";
const SCAN: &str = "lidar/scans/000000.bin";
const POSES: &str = "poses.txt";
const CAM_T: &str = "camera/timestamps.txt";
const LIDAR_T: &str = "lidar/timestamps.txt";
const CALIB: &str = "calibration.toml";
const DET: &str = "detections/det.txt";

#[test]
fn the_valid_recording_reads() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_valid(dir.path());
    let r = Recording::open(dir.path()).expect("open");
    assert_eq!(r.camera_times.len(), 2);
    assert_eq!(r.image(0).expect("image").dimensions(), (W, H));
    assert_eq!(r.scan(1).expect("scan").len(), 10);
    assert_eq!(r.detections().expect("dets").len(), 2);
}

#[test]
fn truncated_and_corrupt_pngs() {
    for keep in [0usize, 8, 20, 33, 60] {
        case(
            &format!("png truncated to {keep} bytes"),
            |r| edit_bytes(r, IMG, |b| b[..keep.min(b.len())].to_vec()),
            image0,
            &[IMG],
        );
    }
    case(
        "png truncated in half",
        |r| edit_bytes(r, IMG, |b| b[..b.len() / 2].to_vec()),
        image0,
        &[IMG],
    );
    case(
        "png with flipped IDAT bytes",
        |r| {
            edit_bytes(r, IMG, |mut b| {
                let n = b.len();
                let end = (n / 2 + 8).min(n - 12);
                for v in &mut b[n / 2..end] {
                    *v ^= 0x5A;
                }
                b
            })
        },
        image0,
        &[IMG, "PNG"],
    );
    case(
        "not a png at all",
        |r| fs::write(r.join(IMG), b"GIF89a this is not a png").expect("w"),
        image0,
        &[IMG],
    );
    case(
        "png of the wrong size",
        |r| {
            let img = image::RgbImage::new(W + 1, H);
            img.save_with_format(r.join(IMG), image::ImageFormat::Png)
                .expect("save");
        },
        image0,
        &[IMG, "size"],
    );
    case(
        "grayscale png where RGB is expected",
        |r| {
            let img = image::GrayImage::new(W, H);
            img.save_with_format(r.join(IMG), image::ImageFormat::Png)
                .expect("save");
        },
        image0,
        &[IMG, "colour"],
    );
    case(
        "png claiming 100000 x 100000 pixels",
        |r| {
            edit_bytes(r, IMG, |mut b| {
                // IHDR: bytes 16..24 width/height, CRC over bytes 12..29 at 29..33.
                b[16..20].copy_from_slice(&100_000u32.to_be_bytes());
                b[20..24].copy_from_slice(&100_000u32.to_be_bytes());
                let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&b[12..29]);
                b[29..33].copy_from_slice(&crc.to_be_bytes());
                b
            })
        },
        image0,
        &[IMG],
    );
    case(
        "missing image",
        |r| fs::remove_file(r.join(IMG)).expect("rm"),
        image0,
        &[IMG],
    );
}

#[test]
fn lidar_scans_of_the_wrong_size_or_with_nan() {
    for cut in [1usize, 4, 15, 17] {
        case(
            &format!("scan {cut} bytes short"),
            |r| edit_bytes(r, SCAN, |b| b[..b.len() - cut].to_vec()),
            scan0,
            &[SCAN, "byte", "16"],
        );
    }
    case(
        "scan with 3 extra bytes",
        |r| {
            edit_bytes(r, SCAN, |mut b| {
                b.extend_from_slice(&[1, 2, 3]);
                b
            })
        },
        scan0,
        &[SCAN, "byte"],
    );
    case(
        "scan with a NaN coordinate",
        |r| {
            edit_bytes(r, SCAN, |mut b| {
                b[16 * 3 + 4..16 * 3 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
                b
            })
        },
        scan0,
        &[SCAN, "point 3"],
    );
    case(
        "scan with an infinite intensity",
        |r| {
            edit_bytes(r, SCAN, |mut b| {
                b[12..16].copy_from_slice(&f32::INFINITY.to_le_bytes());
                b
            })
        },
        scan0,
        &[SCAN, "point 0"],
    );
}

#[test]
fn nan_and_inf_poses() {
    for (what, bad) in [
        ("nan x", "0.5 nan 0 0 0 0 0 1"),
        ("inf y", "0.5 0 inf 0 0 0 0 1"),
        ("-inf t", "-inf 0 0 0 0 0 0 1"),
        ("nan quaternion", "0.5 0 0 0 nan 0 0 1"),
        ("non-unit quaternion", "0.5 0 0 0 0 0 0 2"),
        ("word instead of a number", "0.5 0 zero 0 0 0 0 1"),
        ("7 fields", "0.5 0 0 0 0 0 1"),
    ] {
        let mut line = 0;
        case(
            &format!("pose with {what}"),
            |r| {
                line = data_line(r, POSES, 1);
                edit(r, POSES, |t| replace_line(t, line, bad));
            },
            open,
            &[POSES, "line "],
        );
        // And the exact line number.
        let dir = tempfile::tempdir().expect("tmp");
        write_valid(dir.path());
        let l = data_line(dir.path(), POSES, 1);
        edit(dir.path(), POSES, |t| replace_line(t, l, bad));
        let e = Recording::open(dir.path()).expect_err(what).to_string();
        assert!(e.contains(&format!("line {l}")), "{what}: {e}");
    }
}

/// Replaces data line `k` of `rel` with `with` (a timestamp or a pose line).
fn break_line(rel: &'static str, k: usize, with: &'static str) -> impl FnOnce(&Path) {
    move |r| {
        let l = data_line(r, rel, k);
        edit(r, rel, |t| replace_line(t, l, with));
    }
}

#[test]
fn non_monotonic_timestamps() {
    // (what, data line, replacement, whether the error says "greater than").
    let timestamps = [
        ("going backwards", 1, "-0.5", true),
        ("repeating a timestamp", 1, "0", false),
        ("with nan", 1, "nan", false),
        ("with inf", 0, "inf", false),
    ];
    for rel in [CAM_T, LIDAR_T] {
        for (what, k, with, greater) in timestamps {
            let mut expected = vec![rel, "line "];
            if greater {
                expected.push("greater than");
            }
            case(
                &format!("{rel} {what}"),
                break_line(rel, k, with),
                open,
                &expected,
            );
        }
    }
    case(
        "poses going backwards",
        break_line(POSES, 2, "0.25 1 0 0 0 0 0 1"),
        open,
        &[POSES, "line ", "greater than"],
    );
}

#[test]
fn missing_or_bad_calibration_keys() {
    for key in [
        "fx",
        "width",
        "robot_base_width_m",
        "base_from_camera",
        "rotation_xyzw",
        "format_version",
    ] {
        case(
            &format!("calibration without {key}"),
            |r| {
                edit(r, CALIB, |t| {
                    let mut skip_table = false;
                    t.lines()
                        .filter(|l| {
                            let s = l.trim();
                            if s.starts_with('[') {
                                skip_table = s.trim_matches(|c| c == '[' || c == ']') == key;
                                return !skip_table;
                            }
                            !skip_table && !assigns(l, key)
                        })
                        .collect::<Vec<_>>()
                        .join("\n")
                })
            },
            open,
            &[CALIB, key],
        );
    }
    case(
        "calibration with fx = -1",
        |r| edit(r, CALIB, |t| set_key(&t, "fx", "fx = -1.0")),
        open,
        &[CALIB, "camera.fx"],
    );
    case(
        "calibration with nan cx",
        |r| edit(r, CALIB, |t| set_key(&t, "cx", "cx = nan")),
        open,
        &[CALIB, "camera.cx"],
    );
    case(
        "calibration that is not TOML",
        |r| fs::write(r.join(CALIB), "fx: 30\n[[[").expect("w"),
        open,
        &[CALIB, "line "],
    );
    case(
        "empty calibration",
        |r| fs::write(r.join(CALIB), "").expect("w"),
        open,
        &[CALIB],
    );
}

#[test]
fn detection_lines_with_the_wrong_column_count() {
    for (what, bad) in [
        ("7 columns", "1,-1,3,4,5,9,0.9"),
        ("11 columns", "1,-1,3,4,5,9,0.9,1,1,0,7"),
        ("1 column", "garbage"),
        ("frame 0", "0,-1,3,4,5,9,0.9,1"),
        ("nan width", "1,-1,3,4,nan,9,0.9,1"),
        ("negative height", "1,-1,3,4,5,-9,0.9,1"),
        ("text class", "1,-1,3,4,5,9,0.9,car"),
    ] {
        case(
            &format!("det.txt line with {what}"),
            |r| {
                let l = data_line(r, DET, 1);
                edit(r, DET, |t| replace_line(t, l, bad));
            },
            detections,
            &[DET, "line "],
        );
    }
}

#[test]
fn empty_recordings() {
    // An empty directory: the first file the reader needs is named.
    let dir = tempfile::tempdir().expect("tmp");
    let e = catch_unwind(|| {
        Recording::open(dir.path())
            .map(|_| ())
            .map_err(|e| e.to_string())
    })
    .expect("no panic")
    .expect_err("empty dir accepted");
    assert!(e.contains(CALIB), "{e}");
    // Empty data files: opening works (zero frames) but reading a frame names the file.
    case(
        "empty scan file reads as zero points, missing scan names the file",
        |r| {
            fs::remove_file(r.join(SCAN)).expect("rm");
        },
        scan0,
        &[SCAN],
    );
    case(
        "empty image file",
        |r| fs::write(r.join(IMG), b"").expect("w"),
        image0,
        &[IMG],
    );
    case(
        "missing det.txt",
        |r| fs::remove_file(r.join(DET)).expect("rm"),
        detections,
        &[DET],
    );
    case(
        "missing poses",
        |r| fs::remove_file(r.join(POSES)).expect("rm"),
        open,
        &[POSES],
    );
    case(
        "missing camera timestamps",
        |r| fs::remove_file(r.join(CAM_T)).expect("rm"),
        open,
        &[CAM_T],
    );
    let dir = tempfile::tempdir().expect("tmp");
    write_valid(dir.path());
    fs::write(dir.path().join(SCAN), b"").expect("w");
    assert_eq!(
        Recording::open(dir.path())
            .expect("open")
            .scan(0)
            .expect("empty scan")
            .len(),
        0
    );
}

/// A model the user brings: wrong output channel count (without a class map), wrong input
/// channels, a truncated file, a corrupt sidecar. Each error names the file and what was
/// expected. Needs the ONNX Runtime library (`scripts/setup.sh`); fails if it is missing.
#[test]
fn models_with_the_wrong_shape_or_corrupt_files() {
    use trackletmapper::segment::infer::Segmenter;
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../host/tests/fixtures/segment");
    let load = |model: &Path, class_map: Option<Vec<u8>>| {
        catch_unwind(AssertUnwindSafe(|| {
            Segmenter::load(model, None, class_map, 1)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }))
        .unwrap_or_else(|_| panic!("loading {} panicked", model.display()))
    };
    let dir = tempfile::tempdir().expect("tmp");
    // 5 output channels, no class map from its classes to ours.
    let five = dir.path().join("five.onnx");
    fs::copy(fixtures.join("model.onnx"), &five).expect("copy");
    let e = load(&five, None).expect_err("K = 5 without a class map accepted");
    assert!(
        e.contains("five.onnx") && e.contains("5 channels") && e.contains("--class-map"),
        "{e}"
    );
    let e = load(&five, Some(vec![0, 1, 2, 3, 9])).expect_err("class id 9 accepted");
    assert!(e.contains("five.onnx") && e.contains("0..=3 or 255"), "{e}");
    // 1 input channel where RGB is expected.
    let e = load(&fixtures.join("bad_channels.onnx"), None).expect_err("1-channel input");
    assert!(
        e.contains("bad_channels.onnx") && e.contains("3 channels"),
        "{e}"
    );
    // Truncated model file.
    let bytes = fs::read(fixtures.join("model.onnx")).expect("fixture");
    let cut = dir.path().join("cut.onnx");
    fs::write(&cut, &bytes[..bytes.len() / 2]).expect("w");
    let e = load(&cut, None).expect_err("truncated model accepted");
    assert!(e.contains("cut.onnx"), "{e}");
    // A sidecar that is not JSON.
    let side = dir.path().join("side.onnx");
    fs::copy(fixtures.join("model.onnx"), &side).expect("copy");
    fs::write(dir.path().join("side.json"), b"{ \"classes\": [").expect("w");
    let e = load(&side, Some(vec![0, 1, 2, 3, 3])).expect_err("corrupt sidecar accepted");
    assert!(e.contains("side.json"), "{e}");
}

/// Annotates the broken recording into `root/annotation` (both variants); the error text.
fn annotate_into(
    root: &Path,
) -> Result<Vec<trackletmapper::annotate::stage::VariantStats>, String> {
    use trackletmapper::annotate::{labels::Variant, stage};
    let rec = open(root)?;
    let cfg = stage::AnnotateConfig {
        variants: Variant::ALL.to_vec(),
        rule: trackletmapper::annotate::traffic::Rule::Paper,
        ..stage::AnnotateConfig::default()
    };
    stage::annotate(&rec, &root.join("annotation"), &cfg, &stage::NoProgress)
        .map_err(|e| e.to_string())
}

/// No temp file is left anywhere under `root` (an error leaves no partial output).
fn assert_no_temps(root: &Path, name: &str) {
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).expect("read dir").flatten() {
            let p = e.path();
            assert!(
                !e.file_name().to_string_lossy().starts_with(".tmp-"),
                "case {name}: temp file {} left",
                p.display()
            );
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
}

#[test]
fn annotation_of_broken_recordings() {
    // The valid recording annotates.
    let dir = tempfile::tempdir().expect("tempdir");
    write_valid(dir.path());
    let stats = annotate_into(dir.path()).expect("valid recording annotates");
    assert_eq!(stats.len(), 2);
    assert!(stats
        .iter()
        .all(|s| s.frames == 2 && s.frames_without_pose == 0));

    let scan1 = "lidar/scans/000001.bin";
    type Corruption = Box<dyn Fn(&Path)>;
    let broken: Vec<(&str, Corruption, Vec<&str>)> = vec![
        (
            "missing scan",
            Box::new(move |r: &Path| fs::remove_file(r.join(scan1)).expect("rm")),
            vec![scan1],
        ),
        (
            "truncated scan",
            Box::new(|r: &Path| edit_bytes(r, SCAN, |b| b[..b.len() - 5].to_vec())),
            vec![SCAN, "byte"],
        ),
        (
            "det.txt line with 5 columns",
            Box::new(|r: &Path| {
                let n = data_line(r, DET, 1);
                edit(r, DET, |t| replace_line(t, n, "2,-1,3,4,5"))
            }),
            vec![DET, "line 2"],
        ),
        (
            "det.txt NaN box",
            Box::new(|r: &Path| {
                let n = data_line(r, DET, 0);
                edit(r, DET, |t| replace_line(t, n, "1,-1,nan,4,5,9,0.9,1,1"))
            }),
            vec![DET, "line 1", "bb_left"],
        ),
        (
            "det.txt negative width",
            Box::new(|r: &Path| {
                let n = data_line(r, DET, 1);
                edit(r, DET, |t| replace_line(t, n, "2,-1,3,4,-5,9,0.9,1,1"))
            }),
            vec![DET, "line 2", "bb_width"],
        ),
        (
            "det.txt missing (d0 needs it)",
            Box::new(|r: &Path| fs::remove_file(r.join(DET)).expect("rm")),
            vec![DET, "missing"],
        ),
        (
            "recording without LiDAR",
            Box::new(|r: &Path| fs::remove_dir_all(r.join("lidar")).expect("rm")),
            vec![LIDAR_T],
        ),
    ];
    for (name, corrupt, must_name) in broken {
        case(name, &*corrupt, annotate_into, &must_name);
        let dir = tempfile::tempdir().expect("tempdir");
        write_valid(dir.path());
        corrupt(dir.path());
        let _ = annotate_into(dir.path());
        assert_no_temps(dir.path(), name);
    }

    // Documented skips: an empty det.txt means no tracks; a camera frame outside the SLAM
    // poses is written all unknown and counted.
    let dir = tempfile::tempdir().expect("tempdir");
    write_valid(dir.path());
    fs::write(dir.path().join(DET), "").expect("empty det.txt");
    let stats = annotate_into(dir.path()).expect("empty det.txt annotates");
    assert!(stats.iter().all(|s| s.tracks.tracks == 0));

    let dir = tempfile::tempdir().expect("tempdir");
    write_valid(dir.path());
    edit(dir.path(), CAM_T, |_| "0.0\n1.5\n".to_string());
    let stats = annotate_into(dir.path()).expect("frame past the poses annotates");
    assert!(stats.iter().all(|s| s.frames_without_pose == 1));
    let last = image::open(dir.path().join("annotation/d0/labels/000001.png"))
        .expect("label png")
        .into_luma8();
    assert!(
        last.iter().all(|&id| id == 255),
        "a frame without pose is all unknown"
    );
}
