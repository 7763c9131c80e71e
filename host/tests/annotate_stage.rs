//! The annotation stage end to end on the small synthetic world:
//!
//! * **sensor-only rule** — annotating a copy of the recording with `gt/` (and the
//!   pictures made from it) deleted gives byte-identical outputs;
//! * determinism — two runs write the same bytes;
//! * the layout of `docs/FORMAT.md` — every frame has labels, sources and colour PNGs of
//!   the camera's size, with train ids in {0, 1, 2, 3, 255}, and `stats.json` adds up;
//! * `train --labels DIR` reads the dataset back exactly.
mod common;

use std::path::Path;

use common::{copy_dir, synthesize_small_world, tree};

use trackletmapper::annotate::labels::Variant;
use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::eval::truth::TruthLabels;
use trackletmapper::recording::Recording;
use trackletmapper::segment::dataset::{load_recording, LabelDir, LoadOptions};

/// `stats.json` minus the timings and the recording's path.
fn stats_without_run_details(bytes: &[u8]) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_slice(bytes).expect("stats.json");
    let o = v.as_object_mut().expect("object");
    for k in ["timings_s", "frames_per_second", "recording"] {
        o.remove(k);
    }
    v
}

#[test]
fn annotation_reads_no_ground_truth_and_is_deterministic() {
    let dir = tempfile::tempdir().expect("tempdir");
    synthesize_small_world(&dir.path().join("data"));
    let with_gt = dir.path().join("data/train");
    let without_gt = dir.path().join("no-gt");
    copy_dir(&with_gt, &without_gt, &["gt", "pictures"]);
    assert!(!without_gt.join("gt").exists());

    let cfg = AnnotateConfig {
        variants: Variant::ALL.to_vec(),
        overlay_every: 5,
        rule: trackletmapper::annotate::traffic::Rule::Paper,
        ..AnnotateConfig::default()
    };
    let run = |rec: &Path, out: &Path| {
        let rec = Recording::open(rec).expect("recording");
        annotate(&rec, out, &cfg, &NoProgress).expect("annotate")
    };
    let stats = run(&with_gt, &dir.path().join("a"));
    run(&without_gt, &dir.path().join("b"));
    run(&with_gt, &dir.path().join("c"));
    let (mut a, mut b, mut c) = (
        tree(&dir.path().join("a")),
        tree(&dir.path().join("b")),
        tree(&dir.path().join("c")),
    );
    for v in ["d0", "ego"] {
        let k = Path::new(v).join("stats.json");
        let sa = stats_without_run_details(&a.remove(&k).expect("stats"));
        assert_eq!(sa, stats_without_run_details(&b.remove(&k).expect("stats")));
        assert_eq!(sa, stats_without_run_details(&c.remove(&k).expect("stats")));
    }
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (rel, bytes) in &a {
        assert!(
            b.get(rel) == Some(bytes),
            "{} differs without gt/",
            rel.display()
        );
        assert!(
            c.get(rel) == Some(bytes),
            "{} differs between two runs",
            rel.display()
        );
    }

    // Layout and stats.
    let rec = Recording::open(&with_gt).expect("recording");
    let cam = &rec.calibration.camera;
    let frames = rec.camera_times.len();
    for s in &stats {
        assert_eq!(s.frames, frames);
        let v = s.variant.name();
        let mut labelled = 0u64;
        for i in 0..frames {
            for kind in ["labels", "sources", "color"] {
                let p = Path::new(v).join(kind).join(format!("{i:06}.png"));
                assert!(a.contains_key(&p), "{} missing", p.display());
            }
            let img = image::open(
                dir.path()
                    .join("a")
                    .join(v)
                    .join("labels")
                    .join(format!("{i:06}.png")),
            )
            .expect("label png")
            .into_luma8();
            assert_eq!((img.width(), img.height()), (cam.width, cam.height));
            assert!(img.iter().all(|&id| id <= 3 || id == 255));
            labelled += img.iter().filter(|&&id| id != 255).count() as u64;
        }
        assert_eq!(
            labelled, s.labelled_pixels,
            "{v}: stats.json counts the PNGs"
        );
        assert_eq!(s.class_pixels.iter().sum::<u64>(), s.labelled_pixels);
        assert!(s.shares.labelled > 0.02, "{v}: something is labelled");
    }
    // Training reads the dataset as written (at the camera's resolution: no resampling).
    let opts = LoadOptions {
        size: [cam.height as usize, cam.width as usize],
        stride: 1,
    };
    let d0 = LabelDir::open(&rec, &dir.path().join("a/d0")).expect("d0 dir");
    let (samples, label_stats) =
        load_recording(&rec, &d0, None, &opts, &indicatif::ProgressBar::hidden())
            .expect("train loads d0");
    assert_eq!(samples.len(), frames);
    for (i, s) in samples.iter().enumerate() {
        let png = image::open(dir.path().join(format!("a/d0/labels/{i:06}.png")))
            .expect("label png")
            .into_luma8();
        assert_eq!(s.labels, png.into_raw(), "frame {i}");
    }
    assert_eq!(label_stats.labelled, stats[1].labelled_pixels);
    assert_eq!(label_stats.wrong, 0, "no truth given, none counted");
    // With the truth (evaluation's door to gt/), the same samples carry it and the
    // disagreement is counted; a recording without gt/ has none to give.
    let truth = TruthLabels::find(&rec).expect("synthetic recordings have gt/labels");
    let (graded, graded_stats) = load_recording(
        &rec,
        &d0,
        Some(&truth),
        &opts,
        &indicatif::ProgressBar::hidden(),
    )
    .expect("with truth");
    assert!(graded.iter().all(|s| s.truth.is_some()) && samples.iter().all(|s| s.truth.is_none()));
    assert_eq!(graded_stats.labelled, label_stats.labelled);
    assert!(graded_stats.wrong > 0 && graded_stats.wrong < graded_stats.labelled);
    let bare = Recording::open(&without_gt).expect("recording without gt/");
    assert!(TruthLabels::find(&bare).is_none());
    let err = TruthLabels::require(&bare, "WHY")
        .err()
        .expect("no gt/")
        .to_string();
    assert!(
        err.contains("gt/labels/000000.png missing") && err.contains("WHY"),
        "{err}"
    );

    let (d0, ego) = (&stats[1], &stats[0]);
    assert_eq!((ego.variant, d0.variant), (Variant::Ego, Variant::D0));
    assert!(
        d0.labelled_pixels >= ego.labelled_pixels,
        "d0 adds tracklets to ego"
    );
    assert_eq!(ego.source_pixels.pedestrian + ego.source_pixels.vehicle, 0);
}

/// The small world with more traffic and longer runs (the small world's 24 + 12 frames
/// see one parked car and no moving one).
fn synthesize_busy_small_world(dir: &Path) {
    use trackletmapper::synth::world::{World, SMALL_WORLD};
    let text = SMALL_WORLD
        .replace("vehicles = 6", "vehicles = 40")
        .replace("camera_frames = 24", "camera_frames = 60")
        .replace("camera_frames = 12", "camera_frames = 30");
    assert_ne!(text, SMALL_WORLD);
    let world = World::parse(Path::new("busy.toml"), &text).expect("busy world");
    trackletmapper::synth::synthesize(&world, dir, &|| {}).expect("synth");
}

/// `--rule area` on the two runs (one area) of a busier small world:
///
/// * **sensor-only rule** — the same outputs with `gt/` deleted from both recordings;
/// * the traffic map is written (`traffic/usage.{txt,png}`, `shard.txt`) and parses back;
/// * against the ground truth (tests may read `gt/`) its Road labels are more precise than
///   the paper rule's, its Crossing labels cover far more at > 90 % precision;
/// * a run without tracks is a counted skip, not an error.
#[test]
fn area_rule_reads_no_ground_truth_and_is_more_precise_than_the_paper_rule() {
    use trackletmapper::annotate::stage::annotate_area;
    use trackletmapper::annotate::traffic::{files, Rule, UsageGrid};
    use trackletmapper::eval::labels::label_quality;

    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    synthesize_busy_small_world(&data);
    let runs = ["train", "eval"];
    for r in runs {
        copy_dir(
            &data.join(r),
            &dir.path().join("no-gt").join(r),
            &["gt", "pictures"],
        );
    }
    let area_cfg = AnnotateConfig {
        variants: Variant::ALL.to_vec(),
        rule: Rule::Area,
        overlay_every: 5,
        ..AnnotateConfig::default()
    };
    let annotate_runs = |root: &Path, out: &str, cfg: &AnnotateConfig| {
        let recs: Vec<Recording> = runs
            .iter()
            .map(|r| Recording::open(root.join(r)).expect("recording"))
            .collect();
        let outs: Vec<_> = runs.iter().map(|r| dir.path().join(out).join(r)).collect();
        let pairs: Vec<_> = recs
            .iter()
            .zip(&outs)
            .map(|(r, o)| (r, o.as_path()))
            .collect();
        annotate_area(&pairs, cfg, &NoProgress).expect("annotate")
    };
    let stats = annotate_runs(&data, "area", &area_cfg);
    annotate_runs(&dir.path().join("no-gt"), "area-no-gt", &area_cfg);
    let without_details = |bytes: &[u8]| {
        let mut v = stats_without_run_details(bytes);
        if let Some(t) = v.get_mut("traffic").and_then(|t| t.as_object_mut()) {
            t.remove("area_recordings");
        }
        v
    };
    for r in runs {
        let mut a = tree(&dir.path().join("area").join(r));
        let mut b = tree(&dir.path().join("area-no-gt").join(r));
        for v in ["d0", "ego"] {
            let k = Path::new(v).join("stats.json");
            assert_eq!(
                without_details(&a.remove(&k).expect("stats")),
                without_details(&b.remove(&k).expect("stats"))
            );
        }
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        // The usage grids name their runs by path; the copies' paths differ.
        for (rel, bytes) in &a {
            if rel.ends_with("usage.txt") || rel.ends_with("shard.txt") {
                assert_eq!(
                    common::usage_without_members(bytes),
                    common::usage_without_members(&b[rel])
                );
                continue;
            }
            if rel.ends_with("prepared.json") {
                let t = |x: &[u8]| common::without_timings(x.to_vec());
                assert_eq!(t(bytes), t(&b[rel]));
                continue;
            }
            assert!(
                b.get(rel) == Some(bytes),
                "{r}/{} differs without gt/",
                rel.display()
            );
        }
        for f in [
            files::USAGE_TXT,
            files::SHARD_TXT,
            files::USAGE_PNG,
            files::EVIDENCE_PNG,
        ] {
            assert!(a.contains_key(Path::new(f)), "{r}: {f} missing");
        }
        let usage = UsageGrid::parse(
            Path::new(files::USAGE_TXT),
            std::str::from_utf8(&a[Path::new(files::USAGE_TXT)]).expect("utf-8"),
        )
        .expect("usage.txt parses");
        assert!(!usage.is_empty());
    }
    // Both runs carry the same area map.
    let usage = |r: &str| std::fs::read(dir.path().join("area").join(r).join(files::USAGE_TXT));
    assert_eq!(usage("train").expect("train"), usage("eval").expect("eval"));

    // In two steps, as the fleet runs it (`annotate --shard-only`, a merge of the shards in
    // the other order, `annotate --area-usage`, one recording at a time): the same bytes.
    {
        use trackletmapper::annotate::stage::{annotate_shards, label_area};
        let recs: Vec<Recording> = runs
            .iter()
            .map(|r| Recording::open(data.join(r)).expect("recording"))
            .collect();
        let outs: Vec<_> = runs
            .iter()
            .map(|r| dir.path().join("split").join(r))
            .collect();
        let mut shards = Vec::new();
        for (rec, out) in recs.iter().zip(&outs) {
            shards.extend(annotate_shards(&[(rec, out)], &area_cfg, &NoProgress).expect("shard"));
        }
        let mut area = shards[1].clone();
        area.merge(&shards[0]).expect("merge");
        for (rec, out) in recs.iter().zip(&outs).rev() {
            label_area(&[(rec, out)], &area, &area_cfg, &NoProgress).expect("label");
        }
        for r in runs {
            let mut a = tree(&dir.path().join("area").join(r));
            let mut b = tree(&dir.path().join("split").join(r));
            for v in ["d0", "ego"] {
                let k = Path::new(v).join("stats.json");
                assert_eq!(
                    stats_without_run_details(&a.remove(&k).expect("stats")),
                    stats_without_run_details(&b.remove(&k).expect("stats"))
                );
            }
            let k = Path::new("prepared.json");
            assert_eq!(
                common::without_timings(a.remove(k).expect("prepared")),
                common::without_timings(b.remove(k).expect("prepared"))
            );
            assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
            for (rel, bytes) in &a {
                assert!(
                    b[rel] == *bytes,
                    "{r}/{} differs in two steps",
                    rel.display()
                );
            }
        }
        // A run that is not one of the area's is refused.
        let mut alone = shards[0].clone();
        alone
            .merge(&UsageGrid::new(area.cell_size_m))
            .expect("merge empty");
        let err = label_area(&[(&recs[1], &outs[1])], &alone, &area_cfg, &NoProgress)
            .expect_err("not a member");
        assert!(
            err.to_string().contains("not one of the area's runs"),
            "{err}"
        );
        // A run counted twice is refused.
        let err = area.clone().merge(&shards[0]).expect_err("twice");
        assert!(err.to_string().contains("twice"), "{err}");
    }
    for s in stats.iter().flatten() {
        assert_eq!(s.rule, Rule::Area);
        let t = s.traffic.as_ref().expect("traffic stats");
        assert_eq!(t.area_recordings.len(), 2);
        assert!(t.area_cells.cells > 0 && t.area_cells.vehicle_cells + t.area_cells.both_cells > 0);
        assert!(s.labelled_pixels > 0);
    }

    // Precision against gt/: the area rule beats the paper rule on Road and Crossing.
    let paper_cfg = AnnotateConfig {
        variants: vec![Variant::D0],
        overlay_every: 0,
        rule: trackletmapper::annotate::traffic::Rule::Paper,
        ..AnnotateConfig::default()
    };
    annotate_runs(&data, "paper", &paper_cfg);
    // (precision, recall) of one class over both runs.
    let quality = |out: &str, class: usize| {
        let (mut correct, mut labelled, mut truth) = (0u64, 0u64, 0u64);
        for r in runs {
            let rec = Recording::open(data.join(r)).expect("recording");
            let q = label_quality(&rec, &dir.path().join(out).join(r).join("d0")).expect("eval");
            correct += q.classes[class].correct;
            labelled += q.classes[class].labelled;
            truth += q.classes[class].ground_truth;
        }
        (
            correct as f64 / labelled.max(1) as f64,
            correct as f64 / truth.max(1) as f64,
        )
    };
    let (paper, area) = (quality("paper", 1), quality("area", 1));
    eprintln!("road (precision, recall): paper {paper:.3?}, area {area:.3?}");
    assert!(
        area.0 > paper.0 + 0.1,
        "road precision: area {area:.3?}, paper {paper:.3?}"
    );
    let (paper, area) = (quality("paper", 3), quality("area", 3));
    eprintln!("crossing (precision, recall): paper {paper:.3?}, area {area:.3?}");
    // The region cues trade a few points of Crossing precision for its recall (measured
    // here 99.1 → 95.6 % precision, 2.8 → 26.7 % recall).
    assert!(
        area.1 > 2.0 * paper.1 && area.0 > 0.9,
        "crossing: area {area:.3?}, paper {paper:.3?}"
    );

    // A run without tracks: its ego path still counts, the skip is counted.
    let no_tracks = dir.path().join("no-tracks");
    copy_dir(&data.join("eval"), &no_tracks, &[]);
    std::fs::write(no_tracks.join("detections/det.txt"), "").expect("empty det.txt");
    let recs = [
        Recording::open(data.join("train")).expect("train"),
        Recording::open(&no_tracks).expect("no tracks"),
    ];
    let outs = [dir.path().join("nt/train"), dir.path().join("nt/eval")];
    let stats = annotate_area(
        &[(&recs[0], outs[0].as_path()), (&recs[1], outs[1].as_path())],
        &AnnotateConfig {
            overlay_every: 0,
            ..area_cfg.clone()
        },
        &NoProgress,
    )
    .expect("a run without tracks is no error");
    let t = stats[1][0].traffic.as_ref().expect("traffic");
    assert_eq!(t.recordings_without_tracklets, 1);
    assert_eq!(t.shard.pedestrian_tracks + t.shard.vehicle_tracks, 0);
    assert!(t.shard.cells > 0, "the ego path counts");

    // Recordings of different areas: the same run moved 1 km east (every pose shifted, so
    // its ego path and tracklets lie 1 km away) is refused by name.
    let moved = dir.path().join("moved");
    copy_dir(&data.join("eval"), &moved, &["gt", "pictures"]);
    let poses = std::fs::read_to_string(moved.join("poses.txt")).expect("poses");
    let shifted: String = poses
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            if !l.starts_with('#') && f.len() == 8 {
                f[1] = format!("{:.6}", f[1].parse::<f64>().expect("x") + 1000.0);
            }
            f.join(" ") + "\n"
        })
        .collect();
    std::fs::write(moved.join("poses.txt"), shifted).expect("write poses");
    let moved_rec = Recording::open(&moved).expect("moved");
    let outs = [dir.path().join("da/train"), dir.path().join("da/moved")];
    let err = annotate_area(
        &[
            (&recs[0], outs[0].as_path()),
            (&moved_rec, outs[1].as_path()),
        ],
        &AnnotateConfig {
            overlay_every: 0,
            ..area_cfg
        },
        &NoProgress,
    )
    .expect_err("different areas are refused")
    .to_string();
    assert!(
        err.contains("data/train") && err.contains("moved") && err.contains("different areas"),
        "{err}"
    );
}
