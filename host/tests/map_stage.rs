//! The mapping and reprojection stages end to end on the small synthetic world:
//!
//! * **sensor-only rule** — `map` (through the ONNX model) and `reproject` on a copy of
//!   the recording with `gt/` deleted write byte-identical outputs;
//! * the **oracle** check — fusing the ground-truth label images reproduces the
//!   ground-truth BEV map, which isolates back-projection and fusion from any model;
//! * **shards** — maps built separately merge to exactly the map of one run;
//! * **resume** — an interrupted run restarts at the recording it was working on and
//!   ends with the same bytes;
//! * D1 has the layout of D0 and `train --labels` reads it;
//! * **bad input** — wrong class count, another cell size, poses outside the map, an
//!   empty recording, a recording that was never annotated: clear errors.
mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use common::{copy_dir, synthesize_small_world, tree};
use std::sync::OnceLock;

use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::eval::bev::{bev_quality, BevQuality};
use trackletmapper::map::export::files as exports;
use trackletmapper::map::stage::{
    build_map, files, merge_maps, read_map, MapConfig, ModelSource, PixelSource,
};
use trackletmapper::recording::{BevMap, Recording};
use trackletmapper::reproject::stage::{reproject, ReprojectConfig, MAP_BIT};
use trackletmapper::segment::dataset::{load_recording, LabelDir, LoadOptions};

/// The small world, synthesised and annotated once for every test in this file.
fn world() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        synthesize_small_world(dir.path());
        for run in ["train", "eval"] {
            let rec = Recording::open(dir.path().join(run)).expect("open");
            let cfg = AnnotateConfig {
                overlay_every: 0,
                rule: trackletmapper::annotate::traffic::Rule::Paper,
                ..AnnotateConfig::default()
            };
            annotate(&rec, &rec.root.join("annotation"), &cfg, &NoProgress).expect("annotate");
        }
        dir
    })
    .path()
}

fn fixture_model() -> PixelSource {
    PixelSource::model(ModelSource {
        model: PathBuf::from("tests/fixtures/segment/model.onnx"),
        sidecar: None,
        class_map: Some(vec![0, 1, 2, 3, 255]),
        threads: 1,
    })
}

fn d0_labels() -> PixelSource {
    PixelSource::labels("annotation/d0")
}

/// The map's data files (not the manifest or `map.json`, which name paths and times).
fn map_data(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut t = tree(dir);
    t.retain(|p, _| {
        let name = p.to_string_lossy();
        name != files::MANIFEST && name != files::SUMMARY && !name.starts_with(files::SHARDS)
    });
    assert!(t.contains_key(Path::new(files::MESH)), "{:?}", t.keys());
    t
}

#[test]
fn map_and_reproject_read_no_ground_truth() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let with_gt = world().join("train");
    let without_gt = tmp.path().join("no-gt");
    copy_dir(&with_gt, &without_gt, &["gt", "pictures"]);
    let cfg = MapConfig::default();
    let (a, b) = (tmp.path().join("map-a"), tmp.path().join("map-b"));
    let sa = build_map(
        std::slice::from_ref(&with_gt),
        &fixture_model(),
        &a,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    build_map(
        std::slice::from_ref(&without_gt),
        &fixture_model(),
        &b,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    assert!(sa.cells > 100 && sa.mesh_faces > 100, "{} cells", sa.cells);
    assert_eq!(map_data(&a), map_data(&b));

    let rcfg = ReprojectConfig {
        overlay_every: 4,
        ..ReprojectConfig::default()
    };
    let (da, db) = (tmp.path().join("d1-a"), tmp.path().join("d1-b"));
    let rec_a = Recording::open(&with_gt).expect("open");
    let rec_b = Recording::open(&without_gt).expect("open");
    let st = reproject(&rec_a, &a, &da, &rcfg, &NoProgress).expect("reproject");
    reproject(&rec_b, &a, &db, &rcfg, &NoProgress).expect("reproject");
    let (mut ta, mut tb) = (tree(&da), tree(&db));
    ta.remove(Path::new("stats.json"));
    tb.remove(Path::new("stats.json"));
    assert_eq!(ta, tb);

    // The layout of D0: one labels / sources / colour PNG per frame; train reads it back.
    let frames = rec_a.camera_times.len();
    for kind in ["labels", "sources", "color"] {
        assert_eq!(
            fs::read_dir(da.join(kind)).expect("dir").count(),
            frames,
            "{kind}"
        );
    }
    assert!(st.map_pixels > 0 && st.labelled_pixels >= st.map_pixels.min(st.labelled_pixels));
    let cam = &rec_a.calibration.camera;
    let (samples, _) = load_recording(
        &rec_a,
        &LabelDir::open(&rec_a, &da).expect("D1 dir"),
        None,
        &LoadOptions {
            size: [cam.height as usize, cam.width as usize],
            stride: 1,
        },
        &indicatif::ProgressBar::hidden(),
    )
    .expect("train loader reads D1");
    assert_eq!(samples.len(), frames);
    // Sources say which pixels came from the map; obstacles never carry the map bit.
    let first = image::open(da.join("sources/000000.png"))
        .expect("png")
        .into_luma8();
    let labels = image::open(da.join("labels/000000.png"))
        .expect("png")
        .into_luma8();
    for (s, l) in first.as_raw().iter().zip(labels.as_raw()) {
        if s & MAP_BIT != 0 {
            assert!(*l <= 3);
        }
        if *l == 255 {
            assert_eq!(*s, 0);
        }
    }
}

/// The oracle ablation: `rec`'s ground-truth label images fused into a map at `out`; its
/// cell count and its agreement with `gt/bev.png`.
fn oracle_fusion(rec: &Path, out: &Path) -> (usize, BevQuality) {
    let s = build_map(
        &[rec.to_path_buf()],
        &PixelSource::labels("gt"),
        out,
        &MapConfig::default(),
        &NoProgress,
    )
    .expect("map");
    let ids = BevMap::read(
        &out.join(exports::BEV_TOML),
        &out.join(exports::BEV_TRAIN_IDS),
    )
    .expect("bev");
    let gt = Recording::open(rec)
        .expect("open")
        .gt_bev()
        .expect("gt bev");
    (s.cells, bev_quality(&ids, &gt))
}

#[test]
fn fusing_ground_truth_labels_reproduces_the_ground_truth_map() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = world().join("train");
    let out = tmp.path().join("oracle");
    let (cells, q) = oracle_fusion(&rec, &out);
    assert!(
        q.compared_cells as f64 > 0.9 * cells as f64,
        "{} of {cells}",
        q.compared_cells
    );
    // Measured 98.0 % on this small world (24 frames, many cells seen once and at class
    // boundaries); 99.1 % on the default world (docs/BENCHMARKS.md).
    assert!(q.agreement >= 0.97, "agreement {:.4}", q.agreement);
}

#[test]
fn shards_merge_to_the_map_of_one_run_and_an_interrupted_run_resumes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (train, eval) = (world().join("train"), world().join("eval"));
    let cfg = MapConfig::default();
    let one = tmp.path().join("one-run");
    let s = build_map(
        &[train.clone(), eval.clone()],
        &d0_labels(),
        &one,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    assert!(s.recordings.iter().all(|r| r.built));
    let (a, b) = (tmp.path().join("shard-a"), tmp.path().join("shard-b"));
    build_map(
        std::slice::from_ref(&train),
        &d0_labels(),
        &a,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    build_map(
        std::slice::from_ref(&eval),
        &d0_labels(),
        &b,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    let merged = tmp.path().join("merged");
    merge_maps(&[a.clone(), b.clone()], &merged, &cfg).expect("merge");
    assert_eq!(map_data(&merged), map_data(&one));
    // In the other order, and through one more level of a tree: the same map (the exact
    // merge of `map::sums`; the core's proptest covers saturating shards).
    let reversed = tmp.path().join("merged-ba");
    merge_maps(&[b.clone(), a.clone()], &reversed, &cfg).expect("merge");
    assert_eq!(map_data(&reversed), map_data(&one));
    let level2 = tmp.path().join("merged-2");
    merge_maps(std::slice::from_ref(&reversed), &level2, &cfg).expect("merge");
    assert_eq!(map_data(&level2), map_data(&one));
    assert_eq!(
        fs::read(level2.join(files::SUMS)).expect("sums"),
        fs::read(one.join(files::SUMS)).expect("sums")
    );
    // The shards really differ (else the test proves nothing).
    assert_ne!(map_data(&a), map_data(&one));

    // Interrupted after the first recording: its shard is there, the rest is not.
    let want = map_data(&one);
    fs::remove_file(one.join(files::CELLS)).expect("rm");
    fs::remove_file(one.join("shards/001-eval.bin")).expect("rm");
    let manifest = one.join(files::MANIFEST);
    let text = fs::read_to_string(&manifest).expect("manifest");
    fs::write(
        &manifest,
        text.replace("complete = true", "complete = false"),
    )
    .expect("write");
    assert!(
        read_map(&one).is_err(),
        "an incomplete map is not taken for a finished one"
    );
    let s = build_map(
        &[train.clone(), eval.clone()],
        &d0_labels(),
        &one,
        &cfg,
        &NoProgress,
    )
    .expect("resume");
    assert_eq!(
        s.recordings.iter().map(|r| r.built).collect::<Vec<_>>(),
        [false, true]
    );
    assert_eq!(map_data(&one), want);
    read_map(&one).expect("complete again");
}

#[test]
fn bad_inputs_get_clear_errors() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let train = world().join("train");
    let cfg = MapConfig::default();
    // The error of a map build that must fail.
    let map_error = |recordings: &[PathBuf], source: &PixelSource, out: &Path, cfg: &MapConfig| {
        build_map(recordings, source, out, cfg, &NoProgress)
            .expect_err("a bad input")
            .to_string()
    };
    let reproject_error = |rec: &Recording, map: &Path| {
        let cfg = ReprojectConfig::default();
        reproject(rec, map, &tmp.path().join("d1"), &cfg, &NoProgress)
            .expect_err("a bad input")
            .to_string()
    };

    // A model with K ≠ 4 outputs and no class map.
    let five = PixelSource::model(ModelSource {
        model: PathBuf::from("tests/fixtures/segment/model.onnx"),
        sidecar: None,
        class_map: None,
        threads: 1,
    });
    let e = map_error(
        std::slice::from_ref(&train),
        &five,
        &tmp.path().join("m5"),
        &cfg,
    );
    assert!(e.contains("5 channels") && e.contains("class map"), "{e}");

    // A map directory of another cell size, for map and for merge.
    let map = tmp.path().join("map");
    build_map(
        std::slice::from_ref(&train),
        &d0_labels(),
        &map,
        &cfg,
        &NoProgress,
    )
    .expect("map");
    let coarse = MapConfig {
        cell_size_m: 0.4,
        ..MapConfig::default()
    };
    let e = map_error(std::slice::from_ref(&train), &d0_labels(), &map, &coarse);
    assert!(e.contains("cell size 0.2") && e.contains("0.4"), "{e}");
    let e = merge_maps(std::slice::from_ref(&map), &tmp.path().join("m"), &coarse)
        .expect_err("cell size")
        .to_string();
    assert!(e.contains("cell size"), "{e}");

    // Poses outside the map.
    let far = tmp.path().join("far");
    copy_dir(&train, &far, &["gt", "pictures"]);
    let poses = fs::read_to_string(far.join("poses.txt")).expect("poses");
    let shifted: String = poses
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            if !l.starts_with('#') && f.len() == 8 {
                f[1] = format!("{}", f[1].parse::<f64>().expect("x") + 5000.0);
            }
            f.join(" ") + "\n"
        })
        .collect();
    fs::write(far.join("poses.txt"), shifted).expect("write");
    let rec = Recording::open(&far).expect("open");
    let e = reproject_error(&rec, &map);
    assert!(e.contains("not visible from any camera pose"), "{e}");
    assert!(
        !tmp.path().join("d1").exists(),
        "refused before writing anything"
    );
    let e = reproject_error(&rec, &tmp.path().join("nope"));
    assert!(e.contains("mesh.ply"), "{e}");

    // A recording that was never annotated (no ground map).
    let bare = tmp.path().join("bare");
    copy_dir(&train, &bare, &["annotation"]);
    let e = map_error(&[bare], &d0_labels(), &tmp.path().join("mb"), &cfg);
    assert!(e.contains("trackletmapper annotate"), "{e}");

    // An empty recording: no camera frames.
    let empty = tmp.path().join("empty");
    copy_dir(&train, &empty, &["gt", "pictures"]);
    fs::write(empty.join("camera/timestamps.txt"), "").expect("write");
    let e = match Recording::open(&empty) {
        Err(e) => e.to_string(),
        Ok(_) => map_error(
            std::slice::from_ref(&empty),
            &d0_labels(),
            &tmp.path().join("me"),
            &cfg,
        ),
    };
    assert!(
        e.contains("timestamps") || e.contains("no camera frames"),
        "{e}"
    );
}

/// The oracle figure on the default world (≥ 99 % of observed cells agree with
/// `gt/bev.png`; docs/BENCHMARKS.md): `trackletmapper synth --world worlds/default-v1.toml
/// --out out/default && trackletmapper annotate out/default/train`, then
/// `cargo test --release -p trackletmapper --test map_stage -- --ignored --nocapture`.
#[test]
#[ignore = "reads the default world's recordings (out/default, annotated); run with --release"]
fn default_world_oracle_fusion_agrees_on_99_percent_of_cells() {
    let rec = std::env::var_os("TRACKLETMAPPER_DEFAULT_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../out/default")))
        .join("train");
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("oracle");
    let (_, q) = oracle_fusion(&rec, &out);
    println!(
        "{} cells compared, {:.2} % agree",
        q.compared_cells,
        100.0 * q.agreement
    );
    assert!(q.agreement >= 0.99, "agreement {:.4}", q.agreement);
}
