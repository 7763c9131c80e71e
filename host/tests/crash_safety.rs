//! Crash safety of the stages under SIGKILL at seeded random points:
//!
//! * `trackletmapper synth` (deterministic): no partially written file is left under its
//!   final name (every file present is byte-identical to the uninterrupted run's), and the
//!   rerun finishes byte-identical to an uninterrupted run, with no temp files left.
//! * `trackletmapper segment` (deterministic inference): the same for a run killed while it
//!   writes probabilities, labels and overlays (needs the ONNX Runtime library).
//! * `trackletmapper train --resume` (feature `train`): the rerun continues from the last
//!   checkpoint and exports the same ONNX model, byte for byte, as an uninterrupted run.
//! * `trackletmapper annotate`: the same as segment, for a run killed while it writes label
//!   images.
//!
//! The world is `worlds/small.toml` cut down to a few frames so the tests stay quick.
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use trackletmapper::segment::config::SplitMix64;

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");

fn tiny_world(dir: &Path) -> PathBuf {
    world_with_frames(dir, 6, 3)
}

/// `worlds/small.toml` with `train` / `eval` camera frames per run.
fn world_with_frames(dir: &Path, train: u32, eval: u32) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../worlds/small.toml");
    let text = fs::read_to_string(&src).expect("worlds/small.toml");
    let text = text
        .replace("camera_frames = 24", &format!("camera_frames = {train}"))
        .replace("camera_frames = 12", &format!("camera_frames = {eval}"));
    let p = dir.join(format!("small-{train}-{eval}.toml"));
    fs::write(&p, text).expect("write world");
    p
}

/// `trackletmapper SUBCOMMAND`, run from the repository root (where `.ort/` is), quiet.
fn stage(subcommand: &str) -> Command {
    let mut c = Command::new(BIN);
    c.arg(subcommand)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    c
}

fn synth(world: &Path, out: &Path) -> Command {
    let mut c = stage("synth");
    c.arg("--world").arg(world).arg("--out").arg(out);
    c
}

/// Every regular file under `root` (relative path → bytes), split into final-name files
/// and leftover temp files (`.tmp-*`, from `fsutil::write_atomic`).
fn tree(root: &Path) -> (BTreeMap<PathBuf, Vec<u8>>, Vec<PathBuf>) {
    let mut files = BTreeMap::new();
    let mut temps = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let ft = e.file_type().expect("file type");
            if ft.is_dir() {
                stack.push(p);
            } else if ft.is_file() {
                let rel = p.strip_prefix(root).expect("under root").to_path_buf();
                if e.file_name().to_string_lossy().starts_with(".tmp-") {
                    temps.push(rel);
                } else {
                    files.insert(rel, fs::read(&p).expect("read"));
                }
            }
        }
    }
    (files, temps)
}

/// The kill test of a deterministic stage: `command(out)` runs uninterrupted into
/// `root/reference` (at least `min_files` files), then runs into `root/killed` are killed
/// once `progress(out)` reaches each target (plus a seeded random delay of up to 3 ms).
/// After every kill each file present must be the reference's, byte for byte; a rerun
/// must then reproduce the reference and leave no temp files. `summaries` takes the
/// run-dependent summary files out of a tree (as JSON without timings; after a kill, one
/// present must equal the reference's). Returns the progress at each kill.
fn kill_and_rerun(
    command: impl Fn(&Path) -> Command,
    progress: impl Fn(&Path) -> usize,
    targets: &[usize],
    seed: u64,
    root: &Path,
    summaries: impl Fn(&mut BTreeMap<PathBuf, Vec<u8>>) -> Vec<Option<serde_json::Value>>,
    min_files: usize,
) -> Vec<usize> {
    let reference = root.join("reference");
    assert!(command(&reference).status().expect("run").success());
    let (mut want, _) = tree(&reference);
    let want_summaries = summaries(&mut want);
    assert!(
        want_summaries.iter().all(Option::is_some),
        "summaries written"
    );
    assert!(want.len() >= min_files, "{} files written", want.len());

    let mut rng = SplitMix64::new(seed);
    let out = root.join("killed");
    let mut killed_at = Vec::new();
    for &target in targets {
        let mut child = command(&out).spawn().expect("spawn");
        while progress(&out) < target && child.try_wait().expect("wait").is_none() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        std::thread::sleep(std::time::Duration::from_micros(
            (f64::from(rng.next_f32()) * 3000.0) as u64,
        ));
        let _ = child.kill();
        let _ = child.wait();
        killed_at.push(progress(&out));
        let (mut got, _) = tree(&out);
        for (got, want) in summaries(&mut got).iter().zip(&want_summaries) {
            if got.is_some() {
                assert_eq!(got, want, "summary after a kill");
            }
        }
        for (rel, bytes) in &got {
            assert!(
                want.get(rel) == Some(bytes),
                "{} partial or foreign after SIGKILL",
                rel.display()
            );
        }
    }
    assert!(command(&out).status().expect("rerun").success());
    let (mut got, temps) = tree(&out);
    assert_eq!(summaries(&mut got), want_summaries);
    assert!(
        got == want,
        "the rerun's outputs differ from the uninterrupted run's"
    );
    assert!(temps.is_empty(), "temp files left: {temps:?}");
    killed_at
}

#[test]
fn synth_killed_at_random_points_resumes_to_identical_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = tiny_world(dir.path());

    let reference = dir.path().join("reference");
    let t0 = Instant::now();
    let st = synth(&world, &reference).status().expect("run synth");
    assert!(st.success(), "uninterrupted synth failed");
    let full = t0.elapsed();
    let (want, temps) = tree(&reference);
    assert!(!want.is_empty(), "synth wrote nothing");
    assert!(
        temps.is_empty(),
        "uninterrupted run left temp files: {temps:?}"
    );

    let mut rng = SplitMix64::new(0x0C4A_5E00);
    for round in 0..3 {
        let out = dir.path().join(format!("killed-{round}"));
        // Kill points spread over the whole run (a previous kill point may be reused as
        // the starting state: kill twice in round 2).
        let kills = if round == 2 { 2 } else { 1 };
        for _ in 0..kills {
            let at = full.mul_f64(0.05 + 0.9 * f64::from(rng.next_f32()));
            let mut child = synth(&world, &out).spawn().expect("spawn synth");
            std::thread::sleep(at);
            let _ = child.kill(); // SIGKILL on Unix
            let _ = child.wait();
            let (got, _temps) = tree(&out);
            for (rel, bytes) in &got {
                let Some(w) = want.get(rel) else {
                    panic!("round {round}: {} is not an output of synth", rel.display());
                };
                assert!(
                    bytes == w,
                    "round {round}: {} left partially written under its final name after SIGKILL at {at:?} ({} of {} bytes)",
                    rel.display(),
                    bytes.len(),
                    w.len()
                );
            }
        }
        let st = synth(&world, &out).status().expect("rerun synth");
        assert!(st.success(), "round {round}: rerun after SIGKILL failed");
        let (got, temps) = tree(&out);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>(),
            "round {round}: the resumed run wrote a different set of files"
        );
        for (rel, bytes) in &got {
            assert!(
                bytes == &want[rel],
                "round {round}: {} differs from the uninterrupted run",
                rel.display()
            );
        }
        assert!(
            temps.is_empty(),
            "round {round}: the rerun left the killed run's temp files: {temps:?}"
        );
    }
}

/// Training killed (SIGKILL) at seeded random points and rerun with `--resume` continues
/// from its last checkpoint and exports the same model, byte for byte, as an uninterrupted
/// run; no partial model is ever left under its final name. The kill points are a seeded
/// epoch plus a random fraction of an epoch, so every kill lands mid-training.
#[cfg(feature = "train")]
#[test]
fn training_killed_at_random_points_resumes_to_identical_model() {
    const EPOCHS: u64 = 12;
    let dir = tempfile::tempdir().expect("tempdir");
    let world = tiny_world(dir.path());
    let rec = dir.path().join("rec");
    assert!(synth(&world, &rec).status().expect("synth").success());
    let train = |out: &Path| {
        let mut c = stage("train");
        c.arg(rec.join("train"))
            .arg("--val")
            .arg(rec.join("eval"))
            .args(["--labels", "oracle-d0", "--batch-size", "2", "--seed", "5"])
            .args(["--epochs", &EPOCHS.to_string()])
            .args(["--size", "32x24", "--width", "4", "--depth", "1"])
            .arg("--resume")
            .arg("--out")
            .arg(out);
        c
    };
    let epochs_done = |state: &Path| -> Option<u64> {
        let text = fs::read_to_string(state).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).expect("state.json is whole");
        v["epochs_done"].as_u64()
    };

    let reference = dir.path().join("reference/model.onnx");
    let t0 = Instant::now();
    assert!(train(&reference).status().expect("train").success());
    let per_epoch = t0.elapsed() / EPOCHS as u32;
    let want = fs::read(&reference).expect("reference model");

    let mut rng = SplitMix64::new(0x7EA1_0001);
    let out = dir.path().join("killed/model.onnx");
    let state = dir.path().join("killed/model.ckpt/state.json");
    let mut resumed_from = Vec::new();
    for target in [2, 5, 9] {
        let mut child = train(&out).spawn().expect("spawn train");
        while epochs_done(&state).unwrap_or(0) < target {
            if child.try_wait().expect("wait").is_some() {
                panic!("training finished before epoch {target} was checkpointed");
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        std::thread::sleep(per_epoch.mul_f64(f64::from(rng.next_f32())));
        let _ = child.kill();
        let _ = child.wait();
        if let Ok(bytes) = fs::read(&out) {
            assert!(
                bytes == want,
                "a partial or different model under its final name"
            );
        }
        resumed_from.push(epochs_done(&state).expect("a checkpoint"));
    }
    assert!(
        resumed_from.iter().all(|&e| e < EPOCHS),
        "kills must land mid-training: {resumed_from:?}"
    );
    assert!(train(&out).status().expect("rerun train").success());
    assert!(
        fs::read(&out).expect("model") == want,
        "the resumed training (killed after epochs {resumed_from:?}) exported a different model"
    );
    let (_, temps) = tree(&dir.path().join("killed/model.ckpt"));
    assert!(temps.is_empty(), "checkpoint temp files left: {temps:?}");
}

/// `segment` killed while writing (after a seeded number of frames) and rerun: every file
/// present after a kill is whole, the rerun's outputs equal an uninterrupted run's (the
/// timing fields of `segment.json` aside), and no temp file is left.
#[test]
fn segment_killed_mid_run_reruns_to_identical_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = world_with_frames(dir.path(), 24, 2);
    let rec = dir.path().join("rec");
    assert!(synth(&world, &rec).status().expect("synth").success());
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/segment/model.onnx");
    let segment = |out: &Path| {
        let mut c = stage("segment");
        c.arg(rec.join("train"))
            .arg("--model")
            .arg(&model)
            .args([
                "--class-map",
                "0,1,2,3,255",
                "--batch",
                "1",
                "--overlay-every",
                "1",
            ])
            .arg("--out")
            .arg(out);
        c
    };
    // segment.json minus its timing.
    let summary = |files: &mut BTreeMap<PathBuf, Vec<u8>>| {
        let bytes = files.remove(Path::new("segment.json"))?;
        let mut v: serde_json::Value = serde_json::from_slice(&bytes).expect("segment.json whole");
        let obj = v.as_object_mut().expect("object");
        obj.remove("seconds");
        obj.remove("frames_per_second");
        Some(v)
    };

    let killed_at = kill_and_rerun(
        segment,
        |out| fs::read_dir(out.join("probs")).map_or(0, |d| d.count()),
        &[4, 11, 18],
        0x5E6_0001,
        dir.path(),
        |files| vec![summary(files)],
        3 * 24,
    );
    eprintln!("segment killed with {killed_at:?} of 24 probability maps written");
}

/// `stats.json` of an annotation variant minus what legitimately differs between runs.
fn annotation_stats(
    files: &mut BTreeMap<PathBuf, Vec<u8>>,
    variant: &str,
) -> Option<serde_json::Value> {
    let bytes = files.remove(&Path::new(variant).join("stats.json"))?;
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).expect("stats.json whole");
    let obj = v.as_object_mut().expect("object");
    obj.remove("timings_s");
    obj.remove("frames_per_second");
    Some(v)
}

#[test]
fn annotate_killed_mid_run_reruns_to_identical_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = world_with_frames(dir.path(), 24, 2);
    let rec = dir.path().join("rec");
    assert!(synth(&world, &rec).status().expect("synth").success());
    let annotate = |out: &Path| {
        let mut c = stage("annotate");
        c.arg(rec.join("train"))
            .args([
                "--variant",
                "d0,ego",
                "--overlay-every",
                "1",
                "--threads",
                "1",
            ])
            .arg("--out")
            .arg(out);
        c
    };
    let killed_at = kill_and_rerun(
        annotate,
        |out| fs::read_dir(out.join("d0/labels")).map_or(0, |d| d.count()),
        &[3, 9, 17],
        0xA77_0001,
        dir.path(),
        |files| {
            ["d0", "ego"]
                .iter()
                .map(|v| annotation_stats(files, v))
                .collect()
        },
        2 * 4 * 24,
    );
    eprintln!("annotate killed with {killed_at:?} of 24 d0 label images written");
}
