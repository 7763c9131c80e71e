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
