//! End to end: `trackletmapper demo --quick` into a temporary directory, then the report
//! is checked against the run's own outputs, recomputed here through the library (not
//! against hard-coded numbers): every linked picture exists and decodes, D1's labelled
//! share is what `label_quality` computes on `annotation/d1`, Table 1 is what
//! `image_iou` gives each model, the routes are at least as long as the straight line
//! and lie on the map's cells, the replay agrees. Then the resume contract: a second run
//! skips every stage and gives the same figures; a stage whose marker is deleted is
//! redone, and so is everything after it. Last, crash safety: the demo killed (SIGKILL)
//! mid-training, mid-map, mid-eval and mid-replay, then rerun, ends with every output
//! byte-identical to the uninterrupted run's (timings aside).
//!
//! Needs training (`--features trackletmapper/train`) and ONNX Runtime (`ORT_DYLIB_PATH`
//! or `.ort/`); takes about a minute in release, a few in the test profile.
#![cfg(feature = "train")]

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use trackletmapper::demo::html::image_links;
use trackletmapper::eval::images::{image_iou, GroundTruth, Predictions};
use trackletmapper::eval::labels::label_quality;
use trackletmapper::recording::Recording;
use trackletmapper::segment::config::ClassWeights;
use trackletmapper::segment::infer::Segmenter;

fn demo_command(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_trackletmapper"));
    // The workspace root, so `.ort/` is found as it is for the CLI.
    c.current_dir(common::workspace())
        .args(["demo", "--quick", "--threads", "2", "--out"])
        .arg(out);
    c
}

fn demo(out: &Path) -> String {
    let o = demo_command(out).output().expect("run the demo");
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

fn report(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// report.json without what legitimately changes between runs (which stages ran now).
fn figures_only(mut v: Value) -> Value {
    if let Some(stages) = v.get_mut("stages").and_then(Value::as_array_mut) {
        for s in stages {
            s.as_object_mut().unwrap().remove("skipped_this_run");
        }
    }
    v
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

/// For IoUs recomputed through ONNX Runtime here: a pixel whose argmax flips with another
/// thread split moves an IoU by ~1e-6; a wrong model or column moves it by far more.
fn near(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-4
}

#[test]
fn quick_demo_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    demo(&out);
    let r = report(&out);

    // Report files, and every picture they link exists and decodes.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let links = image_links(&md);
    assert!(links.len() >= 5, "pictures linked: {links:?}");
    assert_eq!(
        links,
        image_links(&html),
        "report.md and report.html link the same pictures"
    );
    for l in &links {
        let p = out.join(l);
        let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(img.width() > 0 && img.height() > 0);
    }
    for section in [
        "Table 1",
        "Table H",
        "Tracking",
        "Routes",
        "Onboard replay",
        "Stage times",
    ] {
        assert!(md.contains(section), "section {section} missing");
    }

    // The sparse-label models weigh their classes by their own labels' shares (median
    // frequency), D1 by the fixed default.
    for (model, rule) in [("ego", "balanced"), ("d0", "balanced"), ("d1", "0.2,1,1,5")] {
        let sidecar: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("models/{model}.json"))).unwrap(),
        )
        .unwrap();
        let training = &sidecar["training"];
        assert_eq!(training["class_weights"], rule, "{model}");
        let per_class: Vec<u64> = training["label_stats"]["per_class"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_u64().unwrap())
            .collect();
        let expected = rule
            .parse::<ClassWeights>()
            .unwrap()
            .resolve(&per_class.try_into().unwrap());
        let used: Vec<f32> = training["config"]["class_weights"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(used, expected, "{model}");
    }

    // Table 1: three rows, each equal to the model graded here on the held-out run.
    let eval = Recording::open(out.join("data/eval")).unwrap();
    let table1 = r["table1"].as_array().unwrap();
    assert_eq!(
        table1
            .iter()
            .map(|m| m["model"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["ego", "d0", "d1"]
    );
    for row in table1 {
        let model = out.join(format!("models/{}.onnx", row["model"].as_str().unwrap()));
        let mut seg = Segmenter::load(&model, None, None, 0).unwrap();
        let e = image_iou(
            &eval,
            Predictions::Model(&mut seg),
            &GroundTruth::Recording,
            1,
            &|| {},
        )
        .unwrap();
        let miou = f(&row["miou"]);
        assert!((0.0..=1.0).contains(&miou));
        assert!(
            near(miou, e.metrics.miou.unwrap()),
            "{model:?}: {miou} vs {:?}",
            e.metrics.miou
        );
        for (k, iou) in row["iou"].as_array().unwrap().iter().enumerate() {
            if let Some(v) = iou.as_f64() {
                assert!((0.0..=1.0).contains(&v));
                assert!(near(v, e.metrics.iou[k].1.unwrap()));
            }
        }
    }

    // Labelled shares: D1's is what label_quality computes on annotation/d1 (and D1
    // labels more pixels than D0, which labels at least as many as ego).
    let train = Recording::open(out.join("data/train")).unwrap();
    let labels = r["labels"].as_array().unwrap();
    let shares: Vec<f64> = labels.iter().map(|l| f(&l["share"])).collect();
    for (l, name) in labels.iter().zip(["ego", "d0", "d1"]) {
        assert_eq!(l["labels"], name);
        let q = label_quality(&train, &out.join("data/train/annotation").join(name)).unwrap();
        assert!(
            close(f(&l["share"]), q.share),
            "{name}: {} vs {}",
            l["share"],
            q.share
        );
    }
    assert!(
        shares[0] <= shares[1] && shares[1] < shares[2],
        "{shares:?}"
    );

    // Table H: fractions, both maps, cells compared.
    let maps = r["table_h"].as_array().unwrap();
    assert_eq!(maps.len(), 2);
    for m in maps {
        assert!(m["compared_cells"].as_u64().unwrap() > 0);
        for key in ["iou", "precision", "recall"] {
            for v in m[key].as_array().unwrap() {
                assert!((0.0..=1.0).contains(&f(v)), "{key} {v}");
            }
        }
    }

    // Routes: found, at least the straight line, and the same as routes.json.
    let routes = r["routes"].as_array().unwrap();
    assert!(!routes.is_empty());
    let plan: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan/routes.json")).unwrap())
            .unwrap();
    for (row, planned) in routes.iter().zip(plan["routes"].as_array().unwrap()) {
        assert_eq!(row["status"], "ok");
        let (s, g) = (&row["start"], &row["goal"]);
        let straight = ((f(&g[0]) - f(&s[0])).powi(2) + (f(&g[1]) - f(&s[1])).powi(2)).sqrt();
        assert!(straight > 0.0);
        // One cell of slack: the path runs between cell centres, the request between points.
        let cell = f(&plan["map"]["resolution"]);
        assert!(f(&row["length_m"]) + 2.0 * cell >= straight, "{row}");
        assert!(close(f(&row["length_m"]), f(&planned["length_m"])));
    }

    // Replay: agreed with the host, and the frames asked for.
    let replay = &r["replay"];
    assert_eq!(replay["all_equal"], true, "{replay}");
    assert_eq!(replay["digest_coproc"], replay["digest_host"]);
    assert!(replay["frames"].as_u64().unwrap() > 0);
    assert!(replay["bytes_sent"].as_u64().unwrap() > 0);

    // Stages: all twelve, markers on disk, times and memory positive.
    let stages = r["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 12);
    for s in stages {
        assert_eq!(s["skipped_this_run"], false);
        assert!(f(&s["seconds"]) >= 0.0 && f(&s["peak_rss_mib"]) > 0.0);
        let name = s["name"].as_str().unwrap();
        assert!(out.join(format!("stages/{name}.json")).is_file(), "{name}");
    }
    assert!(!r["goals"].as_array().unwrap().is_empty());

    // A second run skips every stage and gives the same figures.
    let first = figures_only(r.clone());
    let log = demo(&out);
    let again = report(&out);
    for s in again["stages"].as_array().unwrap() {
        assert_eq!(s["skipped_this_run"], true, "{}\n{log}", s["name"]);
    }
    assert_eq!(figures_only(again), first);

    // A deleted marker: that stage and the ones after it run again.
    std::fs::remove_file(out.join("stages/replay.json")).unwrap();
    demo(&out);
    let third = report(&out);
    let ran: Vec<&str> = third["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["skipped_this_run"] == false)
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(ran, ["replay", "pictures"]);
    assert_eq!(third["table1"], first["table1"]);
    assert_eq!(
        third["replay"]["digest_coproc"],
        first["replay"]["digest_coproc"]
    );

    // Killed and resumed, at the same path (outputs name their inputs' paths).
    let reference = tmp.path().join("reference");
    std::fs::rename(&out, &reference).unwrap();
    killed_demo_resumes_to_identical_outputs(&reference, &out);
}

/// The demo's outputs (relative path → bytes) without what describes a run rather than
/// its results: the stage markers and the report (times, memory; the report's figures are
/// compared on their own), JSON timings, and the training checkpoints (a resumed
/// training's state; the models exported from them are compared).
fn demo_outputs(out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = common::tree(out);
    files.retain(|rel, _| {
        !rel.starts_with("stages")
            && !["report.md", "report.html", "report.json"]
                .iter()
                .any(|r| rel == Path::new(r))
            && !rel.iter().any(|c| c.to_string_lossy().ends_with(".ckpt"))
    });
    for (rel, bytes) in files.iter_mut() {
        if rel.extension().is_some_and(|x| x == "json") {
            *bytes = common::without_timings(std::mem::take(bytes));
        }
        if rel == Path::new("replay/replay.json") {
            *bytes = without_link_traffic(std::mem::take(bytes));
        }
    }
    files
}

/// A replay report without its link traffic, which depends on timing as much as a
/// duration does: a retransmission timer that fires early repeats a frame, which the
/// board answers as a duplicate. What the link delivers — map, digests, plans — is
/// compared.
fn without_link_traffic(bytes: Vec<u8>) -> Vec<u8> {
    const TRAFFIC: [&str; 9] = [
        "link",
        // The chunk length follows the measured loss, which counts first copies answered.
        "chunks",
        "bytes_sent",
        "bytes_received",
        "retransmissions",
        "wire_bytes_mean",
        "coproc_frames_ok",
        "coproc_frames_rejected",
        "coproc_duplicates",
    ];
    fn strip(v: &mut Value) {
        match v {
            Value::Object(map) => {
                map.retain(|k, _| !TRAFFIC.contains(&k.as_str()));
                map.values_mut().for_each(strip);
            }
            Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: Value = serde_json::from_slice(&bytes).unwrap();
    strip(&mut v);
    serde_json::to_vec_pretty(&v).unwrap()
}

/// report.json's figures: the tables, labels, routes and replay (no stage times, goals
/// with measured times and memory, or build time).
fn report_figures(out: &Path) -> Value {
    let r = report(out);
    let keep = [
        "table1", "table_h", "labels", "tracking", "routes", "replay",
    ];
    let figures: serde_json::Map<String, Value> = r
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| keep.contains(&k.as_str()))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let bytes = serde_json::to_vec(&Value::Object(figures)).unwrap();
    serde_json::from_slice(&without_link_traffic(common::without_timings(bytes))).unwrap()
}

/// Kills the demo once each of `kills` holds (a stage's marker written, then a seeded
/// share of the next stage's time), checks that nothing under a final name is torn, then
/// reruns it to the end: every output must be the uninterrupted run's in `reference`.
fn killed_demo_resumes_to_identical_outputs(reference: &Path, out: &Path) {
    let want = demo_outputs(reference);
    let stage_seconds = |name: &str| -> f64 {
        let m: Value = serde_json::from_str(
            &std::fs::read_to_string(reference.join(format!("stages/{name}.json"))).unwrap(),
        )
        .unwrap();
        f(&m["seconds"])
    };
    // (marker that must exist, the stage that is then running)
    let kills = [
        ("annotate", "train-ego"),
        ("train-d0", "map-d0"),
        ("train-d1", "eval"),
        ("plan", "replay"),
    ];
    let mut rng = trackletmapper::segment::config::SplitMix64::new(0xDE30_0001);
    for (done, running) in kills {
        let delay = stage_seconds(running) * f64::from(0.1 + 0.8 * rng.next_f32());
        let mut child = demo_command(out)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let marker = out.join(format!("stages/{done}.json"));
        while !marker.exists() {
            assert!(
                child.try_wait().unwrap().is_none(),
                "the demo ended before {done}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_secs_f64(delay));
        let _ = child.kill();
        let _ = child.wait();
        for (rel, bytes) in demo_outputs(out) {
            let temp = rel.iter().any(|c| c.to_string_lossy().starts_with(".tmp-"));
            // A map's manifest records the shards fused so far: it may hold an earlier
            // state, but must be whole.
            if rel.file_name().is_some_and(|n| n == "map.toml") {
                let text = String::from_utf8(bytes).unwrap();
                if let Err(e) = text.parse::<toml::Table>() {
                    panic!("killed in {running}: {} torn: {e}", rel.display());
                }
                continue;
            }
            assert!(
                temp || want.get(&rel) == Some(&bytes),
                "killed {delay:.1} s into {running}: {} is torn or foreign",
                rel.display()
            );
        }
    }
    demo(out);
    let got = demo_outputs(out);
    let mut differ: Vec<_> = want
        .keys()
        .chain(got.keys())
        .filter(|k| want.get(*k) != got.get(*k))
        .collect();
    differ.dedup();
    for rel in &differ {
        // The first differing lines of a text file, for whoever has to find out why.
        let lines = |files: &BTreeMap<PathBuf, Vec<u8>>| {
            let text = files
                .get(*rel)
                .map(|b| String::from_utf8_lossy(b).into_owned());
            text.unwrap_or_default()
                .lines()
                .map(str::to_string)
                .collect::<Vec<_>>()
        };
        let (a, b) = (lines(&want), lines(&got));
        let changed: Vec<_> = a.iter().zip(&b).filter(|(x, y)| x != y).take(8).collect();
        eprintln!("{}: {changed:?}", rel.display());
    }
    assert!(
        differ.is_empty(),
        "the resumed demo's outputs differ from the uninterrupted run's: {differ:?}"
    );
    assert_eq!(report_figures(out), report_figures(reference));
}
