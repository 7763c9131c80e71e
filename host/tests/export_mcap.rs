//! `trackletmapper export mcap` end to end on the small synthetic world's 12-frame `eval`
//! run, annotated (tracklets, ground map, D0 and ego labels), mapped from its D0 labels and
//! planned on:
//!
//! * **read back in Rust** with the `mcap` crate's own reader (not the foxglove SDK's
//!   writer): channels, schema names, message counts, and every log time equal to the
//!   recording's own times; images, clouds and transforms decode (foxglove's prost types)
//!   to the recording's bytes and poses;
//! * **read by an outside reader**, `scripts/reference/read_export_mcap.py` (the `mcap`
//!   PyPI package and Foxglove's published protobuf definitions, `foxglove-schemas-protobuf`):
//!   it checks each schema against the published one and decodes every message; its JSON
//!   must be what the recording says, and the pictures it draws of one label overlay and of
//!   the semantic-map grid must be our overlay and the map's own `bev.png`, pixel for pixel;
//! * **atomic**: a failed export (a label frame missing) leaves neither a file nor a temp
//!   file, and an earlier export under the name stays as it was;
//! * the **CLI** prints one line per channel; a bad input is one error line naming it.
//!
//! The Python is `TRACKLETMAPPER_PYTHON`, else `<workspace>/.venv/bin/python` (with the
//! packages of scripts/requirements-ref.txt); without it the test fails, it never skips.
mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use foxglove::Decode;
use serde_json::Value;

use trackletmapper::annotate::labels::Variant;
use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::annotate::tracklets::read_tracklets;
use trackletmapper::export::mcap::{
    export_mcap, log_time_ns, topics, AnnotationSource, McapExportOptions, McapExportSummary,
};
use trackletmapper::map::export::Raster;
use trackletmapper::map::stage::{build_map, read_map, MapConfig, PixelSource};
use trackletmapper::plan::route::{plan_routes, MapSource, PlanSettings, RouteRequest};
use trackletmapper::recording::{layout, Recording};
use trackletmapper::segment::dataset::read_label_png;
use trackletmapper::segment::infer::overlay;

use common::{python, workspace};

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");

struct Fixture {
    _dir: tempfile::TempDir,
    rec: PathBuf,
    map: PathBuf,
    plan: PathBuf,
    mcap: PathBuf,
    summary: McapExportSummary,
}

fn options() -> McapExportOptions {
    McapExportOptions {
        annotation: AnnotationSource::Auto,
        labels: Some("annotation/d0".into()),
        predictions: Some("annotation/ego".into()),
        map: None,
        routes: None,
    }
}

/// The eval run synthesised, annotated, mapped, planned on and exported, once.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut world = common::small_world();
        world.runs.retain(|r| r.name == "eval");
        trackletmapper::synth::synthesize(&world, dir.path(), &|| {}).expect("synth");
        let rec_dir = dir.path().join("eval");
        let rec = Recording::open(&rec_dir).expect("open");
        let cfg = AnnotateConfig {
            variants: Variant::ALL.to_vec(),
            overlay_every: 0,
            rule: trackletmapper::annotate::traffic::Rule::Paper,
            ..AnnotateConfig::default()
        };
        annotate(&rec, &rec.root.join("annotation"), &cfg, &NoProgress).expect("annotate");

        let map = dir.path().join("map");
        build_map(
            std::slice::from_ref(&rec_dir),
            &PixelSource::labels("annotation/d0"),
            &map,
            &MapConfig::default(),
            &NoProgress,
        )
        .expect("map");
        // A route between the first and the last Pedestrian cell of the map.
        let (_, tiles) = read_map(&map).expect("read map");
        let raster = Raster::of(&tiles).expect("observed cells");
        let centres: Vec<(f64, f64)> = (0..raster.height)
            .flat_map(|row| (0..raster.width).map(move |col| (col, row)))
            .filter(|&(col, row)| {
                raster.cells[row * raster.width + col].and_then(|c| c.state.class()) == Some(2)
            })
            .map(|(col, row)| {
                let c = raster.cell_at(col, row);
                (
                    (f64::from(c.x) + 0.5) * raster.cell_size,
                    (f64::from(c.y) + 0.5) * raster.cell_size,
                )
            })
            .collect();
        let plan = dir.path().join("plan");
        plan_routes(
            &MapSource::Pipeline(map.clone()),
            &[RouteRequest {
                start: centres[0],
                goal: *centres.last().expect("pedestrian cells"),
            }],
            &PlanSettings::default(),
            &plan,
        )
        .expect("plan");

        let mcap = dir.path().join("out/eval.mcap");
        let opts = McapExportOptions {
            map: Some(map.clone()),
            routes: Some(plan.clone()),
            ..options()
        };
        let summary =
            export_mcap(&rec, &opts, &mcap, &indicatif::ProgressBar::hidden()).expect("export");
        Fixture {
            _dir: dir,
            rec: rec_dir,
            map,
            plan,
            mcap,
            summary,
        }
    })
}

fn ns(times: &[f64]) -> Vec<u64> {
    times
        .iter()
        .map(|&t| {
            let n = log_time_ns(t).expect("time");
            // The exact nanoseconds are within a rounding of the plain product.
            assert!((n as f64 - t * 1e9).abs() <= 1.0, "{t} s -> {n} ns");
            n
        })
        .collect()
}

/// What every channel must hold: schema name and log times (sorted).
fn expected(rec: &Recording) -> BTreeMap<&'static str, (&'static str, Vec<u64>)> {
    let camera = ns(&rec.camera_times);
    let lidar = ns(&rec.lidar_times);
    let t0 = *camera.iter().chain(&lidar).min().expect("times");
    let t0 = t0.min(log_time_ns(rec.poses.poses()[0].t).expect("pose time"));
    let mut tf: Vec<u64> = rec
        .camera_times
        .iter()
        .chain(&rec.lidar_times)
        .filter(|&&t| rec.world_from_base(t).is_some())
        .map(|&t| log_time_ns(t).expect("time"))
        .collect();
    tf.sort_unstable();
    let once = vec![t0];
    BTreeMap::from([
        (
            topics::CAMERA_IMAGE,
            ("foxglove.CompressedImage", camera.clone()),
        ),
        (
            topics::CAMERA_LABELS,
            ("foxglove.CompressedImage", camera.clone()),
        ),
        (
            topics::CAMERA_PREDICTIONS,
            ("foxglove.CompressedImage", camera.clone()),
        ),
        (
            topics::CAMERA_CALIBRATION,
            ("foxglove.CameraCalibration", camera.clone()),
        ),
        (topics::TRACKLETS, ("foxglove.SceneUpdate", camera)),
        (topics::LIDAR_POINTS, ("foxglove.PointCloud", lidar)),
        (topics::TF, ("foxglove.FrameTransforms", tf)),
        (
            topics::TF_STATIC,
            ("foxglove.FrameTransforms", once.clone()),
        ),
        (topics::GROUND_MAP, ("foxglove.Grid", once.clone())),
        (topics::SEMANTIC_MAP, ("foxglove.Grid", once.clone())),
        (topics::ROUTES, ("foxglove.SceneUpdate", once)),
    ])
}

#[test]
fn the_mcap_crate_reads_back_every_channel_at_the_recording_times() {
    let f = fixture();
    let rec = Recording::open(&f.rec).expect("open");
    let bytes = std::fs::read(&f.mcap).expect("read mcap");
    let mut got: BTreeMap<String, (String, String, Vec<u64>)> = BTreeMap::new();
    let mut images = Vec::new();
    let mut clouds = Vec::new();
    let mut poses = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("message");
        let schema = m.channel.schema.as_ref().expect("schema");
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(m.channel.message_encoding, "protobuf");
        assert_eq!(m.publish_time, m.log_time);
        let e = got.entry(m.channel.topic.clone()).or_insert((
            schema.name.clone(),
            m.channel.message_encoding.clone(),
            Vec::new(),
        ));
        e.2.push(m.log_time);
        match m.channel.topic.as_str() {
            topics::CAMERA_IMAGE => images
                .push(foxglove::messages::CompressedImage::decode(&m.data[..]).expect("image")),
            topics::LIDAR_POINTS => {
                clouds.push(foxglove::messages::PointCloud::decode(&m.data[..]).expect("cloud"))
            }
            topics::TF => poses.push((
                m.log_time,
                foxglove::messages::FrameTransforms::decode(&m.data[..]).expect("tf"),
            )),
            _ => {}
        }
    }
    let want = expected(&rec);
    assert_eq!(
        got.keys().map(String::as_str).collect::<Vec<_>>(),
        want.keys().copied().collect::<Vec<_>>()
    );
    for (topic, (schema, times)) in &want {
        let (s, _, t) = &got[*topic];
        let mut t = t.clone();
        t.sort_unstable();
        assert_eq!(s, schema, "{topic}");
        assert_eq!(&t, times, "{topic}: log times");
    }
    // The summary counts what was written.
    for c in &f.summary.channels {
        assert_eq!(c.messages as usize, got[&c.topic].2.len(), "{}", c.topic);
        assert_eq!(c.schema, got[&c.topic].0);
    }
    assert_eq!(f.summary.channels.len(), want.len());

    // Camera messages are the recording's PNG files; clouds its scans; /tf its poses.
    assert_eq!(images.len(), rec.camera_times.len());
    for (i, img) in images.iter().enumerate() {
        let png = std::fs::read(rec.path(&layout::image(i))).expect("png");
        assert_eq!(img.data.as_ref(), &png[..], "frame {i}");
        assert_eq!(
            (img.format.as_str(), img.frame_id.as_str()),
            ("png", "camera")
        );
    }
    for (j, cloud) in clouds.iter().enumerate() {
        let bin = std::fs::read(rec.path(&layout::scan(j))).expect("scan");
        assert_eq!(cloud.data.as_ref(), &bin[..], "scan {j}");
        assert_eq!((cloud.point_stride, cloud.frame_id.as_str()), (16, "lidar"));
    }
    for (log_time, tf) in &poses {
        let t = rec
            .camera_times
            .iter()
            .chain(&rec.lidar_times)
            .copied()
            .find(|&t| log_time_ns(t) == Some(*log_time))
            .expect("a sensor time");
        let want = rec.world_from_base(t).expect("pose");
        let [tr] = &tf.transforms[..] else {
            panic!("one transform per /tf message")
        };
        assert_eq!(
            (tr.parent_frame_id.as_str(), tr.child_frame_id.as_str()),
            ("world", "base")
        );
        let p = tr.translation.as_ref().expect("translation");
        let v = want.translation.vector;
        assert!(
            (p.x - v.x).abs() < 1e-12 && (p.y - v.y).abs() < 1e-12 && (p.z - v.z).abs() < 1e-12
        );
        let q = tr.rotation.as_ref().expect("rotation");
        let w = want.rotation.quaternion();
        assert!((q.x - w.i).abs() < 1e-12 && (q.w - w.w).abs() < 1e-12);
    }
}

fn read_back(mcap: &Path, picture: &Path, topic: &str, index: usize) -> Value {
    let out = Command::new(python(
        "the packages of scripts/requirements-ref.txt: mcap, foxglove-schemas-protobuf, opencv",
    ))
    .arg(workspace().join("scripts/reference/read_export_mcap.py"))
    .arg(mcap)
    .arg("--picture")
    .arg(picture)
    .args([
        "--picture-topic",
        topic,
        "--picture-index",
        &index.to_string(),
    ])
    .output()
    .expect("run the Python reader");
    assert!(
        out.status.success(),
        "read_export_mcap.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

fn u64s(v: &Value) -> Vec<u64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_u64().expect("u64"))
        .collect()
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_str().expect("string").to_string())
        .collect()
}

fn decode_png(path: &Path) -> image::RgbImage {
    image::open(path).expect("picture").into_rgb8()
}

#[test]
fn the_python_mcap_reader_decodes_every_message_with_the_published_schemas() {
    let f = fixture();
    let rec = Recording::open(&f.rec).expect("open");
    let tmp = tempfile::tempdir().expect("tempdir");
    let picture = tmp.path().join("labels.png");
    let frame = 5;
    let v = read_back(&f.mcap, &picture, topics::CAMERA_LABELS, frame);

    let want = expected(&rec);
    let channels = v["channels"].as_object().expect("channels");
    assert_eq!(
        channels.keys().map(String::as_str).collect::<Vec<_>>(),
        want.keys().copied().collect::<Vec<_>>()
    );
    for (topic, (schema, times)) in &want {
        let c = &channels[*topic];
        assert_eq!(c["schema"], *schema, "{topic}");
        assert_eq!(c["schema_encoding"], "protobuf");
        assert_eq!(c["message_encoding"], "protobuf");
        assert_eq!(c["count"].as_u64(), Some(times.len() as u64), "{topic}");
        let mut t = u64s(&c["log_times"]);
        t.sort_unstable();
        assert_eq!(&t, times, "{topic}: log times");
        assert_eq!(c["first_log_time"].as_u64(), times.first().copied());
        assert_eq!(c["last_log_time"].as_u64(), times.last().copied());
    }
    assert_eq!(
        strings(&v["schemas_checked"]),
        [
            "foxglove.CameraCalibration",
            "foxglove.CompressedImage",
            "foxglove.FrameTransforms",
            "foxglove.Grid",
            "foxglove.PointCloud",
            "foxglove.SceneUpdate"
        ]
    );
    assert_eq!(
        v["metadata"]["trackletmapper"]["recording"],
        f.rec.display().to_string()
    );

    // Frames, transforms, payload details.
    let frames = |t: &str| strings(&channels[t]["frame_ids"]);
    for t in [
        topics::CAMERA_IMAGE,
        topics::CAMERA_LABELS,
        topics::CAMERA_CALIBRATION,
    ] {
        assert_eq!(frames(t), ["camera"], "{t}");
    }
    assert_eq!(frames(topics::LIDAR_POINTS), ["lidar"]);
    for t in [
        topics::TRACKLETS,
        topics::GROUND_MAP,
        topics::SEMANTIC_MAP,
        topics::ROUTES,
    ] {
        assert_eq!(frames(t), ["world"], "{t}");
    }
    assert_eq!(
        strings(&channels[topics::TF]["transforms"]),
        ["world->base"]
    );
    assert_eq!(
        strings(&channels[topics::TF_STATIC]["transforms"]),
        ["base->camera", "base->lidar"]
    );
    let c = &rec.calibration.camera;
    assert_eq!(
        channels[topics::CAMERA_IMAGE]["sizes"],
        serde_json::json!([[c.width, c.height]])
    );
    let cal = &channels[topics::CAMERA_CALIBRATION]["calibration"];
    assert_eq!(cal["model"], "plumb_bob");
    assert_eq!(cal["k"][0].as_f64(), Some(c.fx));
    assert_eq!(cal["k"][2].as_f64(), Some(c.cx));
    assert_eq!(cal["d"][0].as_f64(), Some(c.distortion[0]));
    let points: Vec<u64> = (0..rec.lidar_times.len())
        .map(|j| rec.scan(j).expect("scan").len() as u64)
        .collect();
    assert_eq!(u64s(&channels[topics::LIDAR_POINTS]["points"]), points);

    // One entity per track seen in each frame.
    let tracks = read_tracklets(&f.rec.join("annotation/tracklets3d.txt")).expect("tracklets");
    let per_frame: Vec<Vec<String>> = (1..=rec.camera_times.len() as u32)
        .map(|frame| {
            let ids: BTreeSet<String> = tracks
                .iter()
                .filter(|t| t.points.iter().any(|p| p.frame == frame))
                .map(|t| format!("track-{}", t.id))
                .collect();
            ids.into_iter().collect()
        })
        .collect();
    assert!(
        per_frame.iter().any(|ids| !ids.is_empty()),
        "no tracklets to show"
    );
    let got: Vec<Vec<String>> = channels[topics::TRACKLETS]["entities"]
        .as_array()
        .expect("entities")
        .iter()
        .map(strings)
        .collect();
    assert_eq!(got, per_frame);
    assert_eq!(
        channels[topics::ROUTES]["entities"],
        serde_json::json!([["route-1"]])
    );

    // The grids have the georeferencing of the files they show.
    let bev: toml::Value =
        toml::from_str(&std::fs::read_to_string(f.map.join("bev.toml")).expect("bev.toml"))
            .expect("toml");
    let g = &channels[topics::SEMANTIC_MAP]["grid"];
    assert_eq!(g["columns"].as_i64(), bev["width"].as_integer());
    assert_eq!(g["rows"].as_i64(), bev["height"].as_integer());
    assert!((g["origin"][0].as_f64().unwrap() - bev["origin_x"].as_float().unwrap()).abs() < 1e-9);
    assert!((g["origin"][1].as_f64().unwrap() - bev["origin_y"].as_float().unwrap()).abs() < 1e-9);
    assert_eq!(
        strings(&g["fields"]),
        [
            "red",
            "green",
            "blue",
            "alpha",
            "class",
            "elevation",
            "probability"
        ]
    );
    let ground: toml::Value = toml::from_str(
        &std::fs::read_to_string(f.rec.join("annotation/ground.toml")).expect("ground.toml"),
    )
    .expect("toml");
    let g = &channels[topics::GROUND_MAP]["grid"];
    assert_eq!(g["columns"].as_i64(), ground["width"].as_integer());
    assert_eq!(g["rows"].as_i64(), ground["height"].as_integer());
    assert_eq!(g["cell_size"][0].as_f64(), ground["cell_size"].as_float());
    assert_eq!(strings(&g["fields"]), ["elevation", "count"]);

    // The picture of one decoded label overlay is the frame blended with its D0 labels.
    assert_eq!(v["picture"]["topic"], topics::CAMERA_LABELS);
    let img = rec.image(frame).expect("frame");
    let ids = read_label_png(
        &f.rec.join(format!("annotation/d0/labels/{frame:06}.png")),
        c.width,
        c.height,
    )
    .expect("labels");
    assert_ne!(
        ids.iter().filter(|&&l| l != 255).count(),
        0,
        "frame {frame} has no labels"
    );
    assert_eq!(decode_png(&picture).into_raw(), overlay(img.as_raw(), &ids));

    // The picture of the decoded semantic grid is the map's own bev.png (north up).
    let grid_picture = tmp.path().join("grid.png");
    read_back(&f.mcap, &grid_picture, topics::SEMANTIC_MAP, 0);
    let drawn = decode_png(&grid_picture);
    let bev = decode_png(&f.map.join("bev.png"));
    let k = (800 / bev.width().max(bev.height())).clamp(1, 8);
    assert_eq!(
        (drawn.width(), drawn.height()),
        (bev.width() * k, bev.height() * k)
    );
    for (x, y, p) in bev.enumerate_pixels() {
        assert_eq!(drawn.get_pixel(x * k, y * k), p, "bev.png pixel ({x}, {y})");
    }
}

fn temps(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("read dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".tmp-"))
        .collect()
}

#[test]
fn a_failed_export_leaves_no_file_and_keeps_the_previous_one() {
    let f = fixture();
    let tmp = tempfile::tempdir().expect("tempdir");
    // A copy of the recording whose D0 labels lack one frame.
    let rec_dir = tmp.path().join("rec");
    common::copy_dir(&f.rec, &rec_dir, &[]);
    let missing = rec_dir.join("annotation/d0/labels/000007.png");
    std::fs::remove_file(&missing).expect("remove a label frame");
    let rec = Recording::open(&rec_dir).expect("open");
    let out = tmp.path().join("eval.mcap");
    let e = export_mcap(&rec, &options(), &out, &indicatif::ProgressBar::hidden())
        .expect_err("a label frame is missing");
    assert!(e.to_string().contains("000007.png"), "{e}");
    assert!(!out.exists());
    assert_eq!(temps(tmp.path()), Vec::<String>::new());

    // Over an earlier export: it stays as it was.
    std::fs::write(&out, b"earlier").expect("write");
    export_mcap(&rec, &options(), &out, &indicatif::ProgressBar::hidden()).expect_err("missing");
    assert_eq!(std::fs::read(&out).expect("read"), b"earlier");
    assert_eq!(temps(tmp.path()), Vec::<String>::new());

    // Without the labels it exports, and replaces the earlier file.
    let opts = McapExportOptions {
        labels: None,
        ..options()
    };
    let s = export_mcap(&rec, &opts, &out, &indicatif::ProgressBar::hidden()).expect("export");
    assert!(s.channels.iter().all(|c| c.topic != topics::CAMERA_LABELS));
    assert_eq!(std::fs::metadata(&out).expect("stat").len(), s.bytes);
}

#[test]
fn the_cli_lists_the_channels_and_names_a_bad_input() {
    let f = fixture();
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("cli.mcap");
    let run = |extra: &[&str]| {
        Command::new(BIN)
            .args(["export", "mcap"])
            .arg(&f.rec)
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--threads", "2"])
            .args(extra)
            .env_remove("RUST_BACKTRACE")
            .output()
            .expect("run trackletmapper")
    };
    let o = run(&[
        "--map",
        f.map.to_str().expect("utf-8"),
        "--routes",
        f.plan.join("routes.json").to_str().expect("utf-8"),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for topic in [
        topics::CAMERA_IMAGE,
        topics::LIDAR_POINTS,
        topics::TF,
        topics::TRACKLETS,
        topics::SEMANTIC_MAP,
        topics::ROUTES,
    ] {
        assert!(stdout.contains(topic), "{topic} missing from:\n{stdout}");
    }
    assert!(!stdout.contains(topics::CAMERA_LABELS), "{stdout}");
    assert!(out.is_file());

    let o = run(&["--labels", "no/such/labels"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("no/such/labels") && stderr.contains("--labels"),
        "{stderr}"
    );
}
