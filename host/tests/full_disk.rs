//! A full disk (ENOSPC) during a stage's writes: the stage fails with an error that names
//! the file it could not write and says the device is full, and nothing written earlier is
//! lost or torn (every earlier output is byte-identical afterwards, no temp file is left).
//!
//! The disk is a real one: a tiny tmpfs mounted in a private mount namespace
//! (`unshare -m`, root), holding an annotated recording with little room to spare, on
//! which `annotate` is rerun with a second label variant and an overlay for every frame.
//! Where the machine does not allow the namespace the test fails; it does not skip.
mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");

fn run_ok(mut c: Command) {
    let o = c.output().expect("run");
    assert!(
        o.status.success(),
        "{c:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every file under `root`, relative path → bytes.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    common::tree(root)
}

/// Bytes the files take on a tmpfs (whole pages).
fn pages(files: &BTreeMap<PathBuf, Vec<u8>>) -> usize {
    files.values().map(|b| b.len().div_ceil(4096) * 4096).sum()
}

#[test]
fn annotate_on_a_full_disk_fails_clearly_and_keeps_earlier_outputs() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The small world's training run, annotated once (d0) beforehand.
    let world = common::workspace().join("worlds/small.toml");
    let text = fs::read_to_string(&world).expect("small.toml");
    let world = dir.path().join("world.toml");
    fs::write(
        &world,
        text.replace("camera_frames = 12", "camera_frames = 2"),
    )
    .expect("world");
    let synth_out = dir.path().join("synth");
    let mut synth = Command::new(BIN);
    synth
        .args(["synth", "--quiet", "--world"])
        .arg(&world)
        .arg("--out")
        .arg(&synth_out);
    run_ok(synth);
    let rec = synth_out.join("train");
    let mut annotate = Command::new(BIN);
    annotate
        .args(["annotate", "--quiet", "--variant", "d0"])
        .arg(&rec);
    run_ok(annotate);
    let before = files(&rec);

    // A tmpfs with the recording and 256 KiB to spare; the second variant with an overlay
    // per frame needs far more. The tmpfs exists only inside the namespace, so the script
    // copies what is left on it back out, whatever the stage did.
    let disk = dir.path().join("disk");
    let after = dir.path().join("after");
    fs::create_dir_all(&disk).expect("mkdir");
    let size_kib = (pages(&before) + 64 * 4096 + 256 * 1024) / 1024;
    let script = format!(
        "set -e; mount -t tmpfs -o size={size_kib}k tmpfs \"$1\"; cp -a \"$2\" \"$1/rec\"; \
         set +e; \"$4\" annotate --quiet --variant d0,ego --overlay-every 1 \"$1/rec\"; \
         rc=$?; cp -a \"$1/rec\" \"$3\"; exit $rc"
    );
    let o = Command::new("unshare")
        .args(["-m", "sh", "-c", &script, "sh"])
        .args([&disk, &rec, &after, Path::new(BIN)])
        .current_dir(common::workspace())
        .output()
        .expect("unshare (util-linux) runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        after.is_dir(),
        "the tmpfs could not be set up (unshare -m and mount need root): {stderr}"
    );
    assert!(!o.status.success(), "annotate succeeded on a full disk");
    // The error names a file of the new variant and the cause.
    let line = stderr
        .lines()
        .find(|l| l.contains("No space left on device"))
        .unwrap_or_else(|| panic!("no ENOSPC error in: {stderr}"));
    assert!(
        line.contains("/rec/annotation/"),
        "the error does not name the file: {line}"
    );
    eprintln!("annotate on a full disk: {line}");

    // Everything of before is still there, byte for byte; nothing is left half-written.
    // The failed run rewrites the first step's files, whole, before the labels: they may
    // differ only in their timings (`prepared.json`) and in the recording's path, which
    // the usage grids name (`# member` lines) and which moved to the tmpfs.
    let now = files(&after);
    for (rel, bytes) in &before {
        let same = match now.get(rel) {
            Some(n) if rel.extension().is_some_and(|e| e == "json") => {
                common::without_timings(n.clone()) == common::without_timings(bytes.clone())
            }
            Some(n)
                if rel.starts_with("annotation/traffic")
                    && rel.extension().is_some_and(|e| e == "txt") =>
            {
                common::usage_without_members(n) == common::usage_without_members(bytes)
            }
            n => n == Some(bytes),
        };
        assert!(same, "{} lost or changed by the failed run", rel.display());
    }
    let temps: Vec<_> = now
        .keys()
        .filter(|p| p.iter().any(|c| c.to_string_lossy().starts_with(".tmp-")))
        .collect();
    assert!(temps.is_empty(), "temp files left: {temps:?}");
    let new: Vec<_> = now.keys().filter(|p| !before.contains_key(*p)).collect();
    assert!(
        new.iter().all(|p| p.starts_with("annotation")),
        "unexpected new files: {new:?}"
    );
}
