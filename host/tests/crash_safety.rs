//! Crash safety of every writing stage under SIGKILL at seeded random points. For each
//! stage: no partially written file is ever left under its final name (every file present
//! after a kill is byte-identical to an uninterrupted run's), and the rerun finishes
//! byte-identical to an uninterrupted run, with no temp files left. JSON summaries are
//! compared without their timings (`seconds`, `…_per_second`, `timings_s`).
//!
//! * `synth`, killed at random times;
//! * `import bag` (a bag written by `rosbags`), killed while it stages frames and at
//!   random times;
//! * `detect`, `plan`, `eval`, `merge-maps`, killed at random times;
//! * `map`, killed after its first shard and at random times;
//! * `annotate`, `segment`, `reproject`, killed after seeded numbers of frames;
//! * `train --resume` (feature `train`): the rerun continues from the last checkpoint and
//!   exports the same ONNX model, byte for byte, as an uninterrupted run.
//!
//! The demo's own kill test is in `demo_quick.rs`. The world is `worlds/small.toml` cut
//! down to a few frames so the tests stay quick.
mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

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
/// and leftover temps: files or directories named `.tmp-*` (`fsutil`'s temp files, the
/// import's staging directory). JSON files are kept without their timings.
fn tree(root: &Path) -> (BTreeMap<PathBuf, Vec<u8>>, Vec<PathBuf>) {
    let mut files = BTreeMap::new();
    let mut temps = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).expect("under root").to_path_buf();
            // A file can vanish between listing and reading: a killed writer's temp, or
            // one that a still-running stage renames.
            let Ok(ft) = e.file_type() else { continue };
            if e.file_name().to_string_lossy().starts_with(".tmp-") {
                temps.push(rel);
            } else if ft.is_dir() {
                stack.push(p);
            } else if ft.is_file() {
                let bytes = fs::read(&p).expect("read");
                let bytes = if rel.extension().is_some_and(|x| x == "json") {
                    common::without_timings(bytes)
                } else {
                    bytes
                };
                files.insert(rel, bytes);
            }
        }
    }
    (files, temps)
}

/// When a run is killed.
#[derive(Clone, Copy, Debug)]
enum KillAt {
    /// Once the stage's progress count reaches this, plus a seeded delay of up to 3 ms.
    Progress(usize),
    /// At a seeded random point between 5 % and 95 % of the uninterrupted run's time.
    RandomTime,
}

/// The kill test of a deterministic stage: `command(out)` runs uninterrupted into
/// `root/reference` (at least `min_files` files), then runs into `root/killed` are killed
/// at each of `kills` (`progress(out)` counts what a run has written, for
/// [`KillAt::Progress`]). After every kill each file present must be the reference's,
/// byte for byte; a rerun must then reproduce the reference and leave no temp files.
/// `resume_state` names the files a stage rewrites as it goes to record what it has done
/// (`map.toml`): after a kill they may hold an earlier state, but must be whole TOML.
/// Returns the progress at each kill.
fn kill_and_rerun(
    command: impl Fn(&Path) -> Command,
    progress: impl Fn(&Path) -> usize,
    kills: &[KillAt],
    seed: u64,
    root: &Path,
    min_files: usize,
    resume_state: &[&str],
) -> Vec<usize> {
    let reference = root.join("reference");
    let t0 = Instant::now();
    let st = command(&reference).status().expect("run");
    assert!(st.success(), "the uninterrupted run failed: {st}");
    let full = t0.elapsed();
    let (want, temps) = tree(&reference);
    assert!(want.len() >= min_files, "{} files written", want.len());
    assert!(temps.is_empty(), "uninterrupted run left temps: {temps:?}");

    let mut rng = SplitMix64::new(seed);
    let out = root.join("killed");
    let mut killed_at = Vec::new();
    for &kill in kills {
        let start = Instant::now();
        let mut child = command(&out).spawn().expect("spawn");
        match kill {
            KillAt::Progress(target) => {
                while progress(&out) < target && child.try_wait().expect("wait").is_none() {
                    std::thread::sleep(Duration::from_millis(1));
                }
                std::thread::sleep(Duration::from_micros(
                    (f64::from(rng.next_f32()) * 3000.0) as u64,
                ));
            }
            KillAt::RandomTime => {
                let at = full.mul_f64(0.05 + 0.9 * f64::from(rng.next_f32()));
                std::thread::sleep(at.saturating_sub(start.elapsed()));
            }
        }
        let _ = child.kill(); // SIGKILL on Unix
        let _ = child.wait();
        killed_at.push(progress(&out));
        assert_no_partial_files(&out, &want, resume_state, &format!("{kill:?}"));
    }
    let st = command(&out).status().expect("rerun");
    assert!(st.success(), "the rerun after SIGKILL failed: {st}");
    assert_rerun_matches(&out, &want, "the rerun");
    killed_at
}

/// After a kill: every file under `out` is the uninterrupted run's, byte for byte (none
/// partially written under its final name); `resume_state` files may hold an earlier
/// state but must be whole TOML.
fn assert_no_partial_files(
    out: &Path,
    want: &BTreeMap<PathBuf, Vec<u8>>,
    resume_state: &[&str],
    what: &str,
) {
    let (got, _) = tree(out);
    for (rel, bytes) in &got {
        if resume_state.iter().any(|r| rel == Path::new(r)) {
            let text = std::str::from_utf8(bytes).expect("UTF-8");
            if let Err(e) = text.parse::<toml::Table>() {
                panic!("{what}: {} torn: {e}", rel.display());
            }
            continue;
        }
        let Some(w) = want.get(rel) else {
            panic!("{what}: {} is not an output of the stage", rel.display());
        };
        assert!(
            bytes == w,
            "{what}: {} partially written under its final name ({} of {} bytes)",
            rel.display(),
            bytes.len(),
            w.len()
        );
    }
}

/// After the rerun: the uninterrupted run's files exactly, and no temp file left.
fn assert_rerun_matches(out: &Path, want: &BTreeMap<PathBuf, Vec<u8>>, what: &str) {
    let (got, temps) = tree(out);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "{what} wrote a different set of files"
    );
    for (rel, bytes) in &got {
        assert!(
            bytes == &want[rel],
            "{what}: {} differs from the uninterrupted run's",
            rel.display()
        );
    }
    assert!(temps.is_empty(), "{what} left temps: {temps:?}");
}

fn count_files(dir: &Path) -> usize {
    fs::read_dir(dir).map_or(0, |d| d.count())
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
            assert_no_partial_files(
                &out,
                &want,
                &[],
                &format!("round {round}, SIGKILL at {at:?}"),
            );
        }
        let st = synth(&world, &out).status().expect("rerun synth");
        assert!(st.success(), "round {round}: rerun after SIGKILL failed");
        assert_rerun_matches(&out, &want, &format!("round {round}: the rerun"));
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

/// `segment` killed while writing, after seeded numbers of frames.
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
    let killed_at = kill_and_rerun(
        segment,
        |out| count_files(&out.join("probs")),
        &[
            KillAt::Progress(4),
            KillAt::Progress(11),
            KillAt::Progress(18),
        ],
        0x5E6_0001,
        dir.path(),
        3 * 24,
        &[],
    );
    eprintln!("segment killed with {killed_at:?} of 24 probability maps written");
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
        |out| count_files(&out.join("d0/labels")),
        &[
            KillAt::Progress(3),
            KillAt::Progress(9),
            KillAt::Progress(17),
        ],
        0xA77_0001,
        dir.path(),
        2 * 4 * 24,
        &[],
    );
    eprintln!("annotate killed with {killed_at:?} of 24 d0 label images written");
}

/// What the downstream stages read, made once per test binary: the small world at 24 + 6
/// frames, annotated; the map of both runs and one of each run alone; two routes planned
/// on the map.
struct Inputs {
    rec: PathBuf,
    map: PathBuf,
    run_maps: [PathBuf; 2],
    routes: [String; 2],
    plan: PathBuf,
}

fn inputs() -> &'static Inputs {
    static INPUTS: OnceLock<Inputs> = OnceLock::new();
    INPUTS.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("crash_safety_inputs");
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("mkdir");
        let world = world_with_frames(&dir, 24, 6);
        let rec = dir.join("rec");
        let ok = |mut c: Command| assert!(c.status().expect("run").success(), "{c:?}");
        ok(synth(&world, &rec));
        let mut annotate = stage("annotate");
        annotate.arg(rec.join("train")).arg(rec.join("eval"));
        ok(annotate);
        let map = |runs: &[&str], out: &Path| {
            let mut c = stage("map");
            c.args(runs.iter().map(|r| rec.join(r)))
                .args(["--labels", "annotation/d0", "--out"])
                .arg(out);
            ok(c);
        };
        let (both, train, eval) = (dir.join("map"), dir.join("map-train"), dir.join("map-eval"));
        map(&["train", "eval"], &both);
        map(&["train"], &train);
        map(&["eval"], &eval);
        let routes = two_routes(&both);
        let plan = dir.join("plan");
        ok(plan_command(&both, &routes, &plan));
        Inputs {
            rec,
            map: both,
            run_maps: [train, eval],
            routes,
            plan,
        }
    })
}

/// Two routes on `map`'s costmap between its cheapest cells farthest apart (lowest and
/// highest x + y), one each way.
fn two_routes(map: &Path) -> [String; 2] {
    use trackletmapper::plan::map_server::{read_map_server, PixelMeaning};
    let costmap =
        read_map_server(&map.join("costmap.yaml"), PixelMeaning::Auto).expect("costmap.yaml");
    // Row 0 of `costs` is the map's bottom.
    let free: Vec<(usize, usize)> = (0..costmap.costs.len())
        .filter(|&i| costmap.costs[i] < 100)
        .map(|i| (i % costmap.width, i / costmap.width))
        .collect();
    let ends = [
        free.iter().min_by_key(|(x, y)| x + y),
        free.iter().max_by_key(|(x, y)| x + y),
    ];
    let [a, b] = ends.map(|cell| {
        let &(x, y) = cell.expect("free cells");
        let (resolution, origin) = (costmap.yaml.resolution, costmap.yaml.origin);
        let mx = origin[0] + (x as f64 + 0.5) * resolution;
        let my = origin[1] + (y as f64 + 0.5) * resolution;
        format!("{mx:.3},{my:.3}")
    });
    [format!("{a}:{b}"), format!("{b}:{a}")]
}

fn plan_command(map: &Path, routes: &[String; 2], out: &Path) -> Command {
    let mut c = stage("plan");
    c.arg("--map").arg(map);
    for r in routes {
        c.args(["--route", r]);
    }
    c.arg("--out").arg(out);
    c
}

const RANDOM_TIMES: [KillAt; 4] = [KillAt::RandomTime; 4];

#[test]
fn import_bag_killed_mid_run_reruns_to_identical_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = world_with_frames(dir.path(), 24, 2);
    let rec = dir.path().join("rec");
    assert!(synth(&world, &rec).status().expect("synth").success());
    // The bag, written by the outside writer.
    let bags = dir.path().join("bags");
    let st = Command::new(common::python("rosbags, mcap, numpy, opencv"))
        .arg(common::workspace().join("scripts/reference/make_bag_formats_fixture.py"))
        .arg("--source")
        .arg(rec.join("train"))
        .arg("--out")
        .arg(&bags)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("run make_bag_formats_fixture.py");
    assert!(st.success(), "make_bag_formats_fixture.py failed");
    let bag = bags.join("mcap-zstd-chunks");
    // --force: a kill after the final rename leaves a whole recording, which the rerun
    // replaces.
    let import = |out: &Path| {
        let mut c = stage("import");
        c.arg("bag")
            .arg(&bag)
            .arg("--force")
            .arg("--out")
            .arg(out.join("rec"));
        c
    };
    let staged = |out: &Path| count_files(&out.join(".tmp-import-rec/camera"));
    let killed_at = kill_and_rerun(
        import,
        staged,
        &[
            KillAt::Progress(3),
            KillAt::Progress(12),
            KillAt::RandomTime,
            KillAt::RandomTime,
        ],
        0x1A9_0001,
        dir.path(),
        24 + 2,
        &[],
    );
    eprintln!("import killed with {killed_at:?} of 24 camera frames staged");
}

#[test]
fn detect_killed_at_random_times_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/detect/yolo_test.onnx");
    let detect = |out: &Path| {
        let mut c = stage("detect");
        c.arg(inputs.rec.join("train"))
            .arg("--model")
            .arg(&model)
            .arg("--out")
            .arg(out.join("det.txt"));
        c
    };
    kill_and_rerun(detect, |_| 0, &RANDOM_TIMES, 0xDE7_0001, dir.path(), 1, &[]);
}

#[test]
fn map_killed_mid_run_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let map = |out: &Path| {
        let mut c = stage("map");
        c.arg(inputs.rec.join("train"))
            .arg(inputs.rec.join("eval"))
            .args(["--labels", "annotation/d0", "--out"])
            .arg(out);
        c
    };
    let mut kills = vec![KillAt::Progress(1)];
    kills.extend(RANDOM_TIMES);
    kill_and_rerun(
        map,
        |out| count_files(&out.join("shards")),
        &kills,
        0x3A9_0001,
        dir.path(),
        10,
        &["map.toml"],
    );
}

#[test]
fn merge_maps_killed_at_random_times_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let merge = |out: &Path| {
        let mut c = stage("merge-maps");
        c.args(&inputs.run_maps).arg("--out").arg(out);
        c
    };
    kill_and_rerun(merge, |_| 0, &RANDOM_TIMES, 0x3E6_0001, dir.path(), 10, &[]);
}

#[test]
fn reproject_killed_mid_run_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let reproject = |out: &Path| {
        let mut c = stage("reproject");
        c.arg(inputs.rec.join("train"))
            .arg("--map")
            .arg(&inputs.map)
            .args(["--overlay-every", "1", "--threads", "1", "--out"])
            .arg(out);
        c
    };
    let killed_at = kill_and_rerun(
        reproject,
        |out| count_files(&out.join("labels")),
        &[
            KillAt::Progress(4),
            KillAt::Progress(15),
            KillAt::RandomTime,
        ],
        0x4E9_0001,
        dir.path(),
        2 * 24,
        &[],
    );
    eprintln!("reproject killed with {killed_at:?} of 24 label images written");
}

#[test]
fn plan_killed_at_random_times_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let plan = |out: &Path| plan_command(&inputs.map, &inputs.routes, out);
    kill_and_rerun(plan, |_| 0, &RANDOM_TIMES, 0x91A_0001, dir.path(), 4, &[]);
}

#[test]
fn eval_killed_at_random_times_reruns_to_identical_output() {
    let inputs = inputs();
    let dir = tempfile::tempdir().expect("tempdir");
    let eval = |out: &Path| {
        let mut c = stage("eval");
        c.arg(inputs.rec.join("eval"))
            .args([
                "--labels",
                "annotation/d0",
                "--tracks",
                "annotation/tracks.txt",
            ])
            .args(["--predictions", "annotation/d0/labels"])
            .arg("--map")
            .arg(&inputs.map)
            .arg("--routes")
            .arg(inputs.plan.join("routes.json"))
            .arg("--out")
            .arg(out);
        c
    };
    kill_and_rerun(eval, |_| 0, &RANDOM_TIMES, 0xE7A_0001, dir.path(), 4, &[]);
}
