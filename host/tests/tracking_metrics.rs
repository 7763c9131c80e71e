//! `track::metrics::evaluate` against py-motmetrics 1.4 (CLEAR MOT, IDF1) and TrackEval 1.3
//! (HOTA) on the same files: the MOT15 TUD-Campus / TUD-Stadtmitte ground truth and
//! tracker output shipped with motmetrics, and synthetic ground truth against a seeded
//! corruption of it. Fixture and inputs: `tests/fixtures/tracking/`, made by
//! `scripts/reference/tracking_metrics.py`.
//!
//! Files are loaded as motmetrics' `io.loadtxt(fmt='mot15-2D')` loads them: X and Y shifted
//! by −1, ground-truth rows with confidence < 1 dropped, prediction rows all kept, columns
//! after the 7th ignored (MOT15 stores world coordinates there, so `recording`'s MOT reader,
//! which wants a class id in column 8, cannot read them).

use std::path::{Path, PathBuf};

use serde_json::Value;
use trackletmapper::recording::Detection;
use trackletmapper::track::metrics::{evaluate, MetricsConfig, TrackingMetrics};

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tracking")
}

/// motmetrics' `load_motchallenge` rules (see the module comment).
fn load(path: &Path, ground_truth: bool) -> Vec<Detection> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<f64> = line
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .unwrap_or_else(|e| panic!("{}:{}: {e}", path.display(), n + 1))
            })
            .collect();
        let confidence = f[6];
        if ground_truth && confidence < 1.0 {
            continue;
        }
        rows.push(Detection {
            frame: f[0] as u32,
            id: f[1] as i64,
            left: f[2] - 1.0,
            top: f[3] - 1.0,
            width: f[4],
            height: f[5],
            confidence,
            class: 1,
            visibility: 1.0,
        });
    }
    rows
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("fixture lacks number {key}"))
}

fn check_case(case: &Value) -> TrackingMetrics {
    let name = case["name"].as_str().unwrap();
    let dir = fixture_dir();
    let gt = load(&dir.join(case["gt"].as_str().unwrap()), true);
    let pred = load(&dir.join(case["pred"].as_str().unwrap()), false);
    let m = evaluate(&gt, &pred, &MetricsConfig::default());
    let mm = &case["motmetrics"];
    let te = &case["trackeval"];

    let counts: [(&str, u64, f64); 18] = [
        ("num_switches", m.id_switches, num(mm, "num_switches")),
        (
            "num_fragmentations",
            m.fragmentations,
            num(mm, "num_fragmentations"),
        ),
        ("num_matches", m.matches, num(mm, "num_matches")),
        (
            "num_false_positives",
            m.false_positives,
            num(mm, "num_false_positives"),
        ),
        ("num_misses", m.misses, num(mm, "num_misses")),
        ("num_objects", m.num_gt_dets, num(mm, "num_objects")),
        (
            "num_predictions",
            m.num_pred_dets,
            num(mm, "num_predictions"),
        ),
        (
            "num_unique_objects",
            m.num_gt_ids,
            num(mm, "num_unique_objects"),
        ),
        (
            "mostly_tracked",
            m.mostly_tracked,
            num(mm, "mostly_tracked"),
        ),
        (
            "partially_tracked",
            m.partially_tracked,
            num(mm, "partially_tracked"),
        ),
        ("mostly_lost", m.mostly_lost, num(mm, "mostly_lost")),
        ("num_frames", m.num_frames, num(mm, "num_frames")),
        ("idtp", m.id_true_positives, num(mm, "idtp")),
        ("idfp", m.id_false_positives, num(mm, "idfp")),
        ("idfn", m.id_false_negatives, num(mm, "idfn")),
        ("trackeval num_gt_ids", m.num_gt_ids, num(te, "num_gt_ids")),
        (
            "trackeval num_tracker_ids",
            m.num_pred_ids,
            num(te, "num_tracker_ids"),
        ),
        (
            "trackeval num_tracker_dets",
            m.num_pred_dets,
            num(te, "num_tracker_dets"),
        ),
    ];
    for (key, ours, reference) in counts {
        assert_eq!(ours as f64, reference, "{name}: {key}");
    }
    let ratios: [(&str, f64, f64); 15] = [
        ("mota", m.mota, num(mm, "mota")),
        ("motp", m.motp, num(mm, "motp")),
        ("idf1", m.idf1, num(mm, "idf1")),
        ("idp", m.idp, num(mm, "idp")),
        ("idr", m.idr, num(mm, "idr")),
        ("recall", m.recall, num(mm, "recall")),
        ("precision", m.precision, num(mm, "precision")),
        ("HOTA", m.hota, num(te, "HOTA")),
        ("DetA", m.deta, num(te, "DetA")),
        ("AssA", m.assa, num(te, "AssA")),
        ("LocA", m.loca, num(te, "LocA")),
        ("DetRe", m.det_re, num(te, "DetRe")),
        ("DetPr", m.det_pr, num(te, "DetPr")),
        ("AssRe", m.ass_re, num(te, "AssRe")),
        ("AssPr", m.ass_pr, num(te, "AssPr")),
    ];
    for (key, ours, reference) in ratios {
        assert!(
            (ours - reference).abs() <= 1e-6,
            "{name}: {key} = {ours}, reference {reference}"
        );
    }
    m
}

fn cases() -> Vec<Value> {
    let text = std::fs::read_to_string(fixture_dir().join("reference.json")).unwrap();
    let fixture: Value = serde_json::from_str(&text).unwrap();
    fixture["cases"].as_array().unwrap().clone()
}

fn case(name: &str) -> Value {
    cases()
        .into_iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no case {name} in the fixture"))
}

#[test]
fn tud_campus_equals_motmetrics_and_trackeval() {
    let m = check_case(&case("TUD-Campus"));
    // The figures motmetrics' own test suite expects for this sequence.
    assert!((m.mota - 0.526).abs() < 5e-4 && (m.motp - 0.277).abs() < 5e-4);
}

#[test]
fn tud_stadtmitte_equals_motmetrics_and_trackeval() {
    check_case(&case("TUD-Stadtmitte"));
}

#[test]
fn synthetic_small_world_equals_motmetrics_and_trackeval() {
    check_case(&case("synth_small_train"));
}

#[test]
fn synthetic_default_world_equals_motmetrics_and_trackeval() {
    let m = check_case(&case("synth_default_eval"));
    // The corruption must exercise what it claims to: switches, gaps, false positives.
    assert!(m.id_switches > 10 && m.fragmentations > 10 && m.false_positives > 30);
}

#[test]
fn hota_curve_equals_trackeval_at_every_alpha() {
    use trackletmapper::track::metrics::hota;
    for c in cases() {
        let dir = fixture_dir();
        let gt = load(&dir.join(c["gt"].as_str().unwrap()), true);
        let pred = load(&dir.join(c["pred"].as_str().unwrap()), false);
        let frames = trackletmapper::track::metrics::frames(&gt, &pred);
        let ours = hota::hota(&frames).hota_per_alpha;
        let reference = c["trackeval"]["HOTA_per_alpha"].as_array().unwrap();
        assert_eq!(reference.len(), ours.len());
        for (a, (o, r)) in ours.iter().zip(reference).enumerate() {
            let r = r.as_f64().unwrap();
            assert!(
                (o - r).abs() <= 1e-6,
                "{}: alpha #{a}: {o} vs {r}",
                c["name"]
            );
        }
    }
}

#[test]
fn every_fixture_case_is_tested() {
    let names: Vec<String> = cases()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "TUD-Campus",
            "TUD-Stadtmitte",
            "synth_small_train",
            "synth_default_eval"
        ]
    );
}

/// Throughput, printed not asserted: `cargo test -p trackletmapper --test tracking_metrics
/// -- --ignored --nocapture measure_evaluate`.
#[test]
#[ignore]
fn measure_evaluate() {
    let dir = fixture_dir();
    let gt = load(&dir.join("TUD-Stadtmitte/gt.txt"), true);
    let pred = load(&dir.join("TUD-Stadtmitte/test.txt"), false);
    // Ten copies one after another (frames and ids offset): a 1,790-frame sequence.
    let repeat = |rows: &[Detection]| -> Vec<Detection> {
        (0..10u32)
            .flat_map(|k| {
                rows.iter().map(move |d| Detection {
                    frame: d.frame + 179 * k,
                    id: d.id + 1000 * k as i64,
                    ..d.clone()
                })
            })
            .collect()
    };
    let (gt10, pred10) = (repeat(&gt), repeat(&pred));
    for (name, g, p, runs) in [
        ("TUD-Stadtmitte", &gt, &pred, 20),
        ("TUD-Stadtmitte x10", &gt10, &pred10, 3),
    ] {
        let start = std::time::Instant::now();
        for _ in 0..runs {
            std::hint::black_box(evaluate(g, p, &MetricsConfig::default()));
        }
        let per = start.elapsed().as_secs_f64() / runs as f64;
        eprintln!(
            "{name}: {} gt + {} predicted boxes: {:.2} ms per evaluate",
            g.len(),
            p.len(),
            per * 1e3
        );
    }
}
