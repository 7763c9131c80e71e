//! Crash safety of `trackletmapper synth`: SIGKILL the stage at seeded random points, check
//! that no partially written file is left under its final name (every file present under
//! its final name is byte-identical to the uninterrupted run's), rerun it, and check the
//! finished output is byte-identical to an uninterrupted run.
//!
//! The world is `worlds/small.toml` cut down to a few frames so the test stays quick.
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");

fn tiny_world(dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../worlds/small.toml");
    let text = fs::read_to_string(&src).expect("worlds/small.toml");
    let text = text
        .replace("camera_frames = 24", "camera_frames = 6")
        .replace("camera_frames = 12", "camera_frames = 3");
    let p = dir.join("tiny.toml");
    fs::write(&p, text).expect("write world");
    p
}

fn synth(world: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.arg("synth")
        .arg("--world")
        .arg(world)
        .arg("--out")
        .arg(out);
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c.stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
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

struct SplitMix64(u64);
impl SplitMix64 {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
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

    let mut rng = SplitMix64(0x0C4A_5E00);
    for round in 0..3 {
        let out = dir.path().join(format!("killed-{round}"));
        // Kill points spread over the whole run (a previous kill point may be reused as
        // the starting state: kill twice in round 2).
        let kills = if round == 2 { 2 } else { 1 };
        for _ in 0..kills {
            let at = full.mul_f64(0.05 + 0.9 * rng.next_f64());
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
        // Leftover temp files from the killed process are allowed (never under a final
        // name) but must not pile up beyond one per killed writer.
        assert!(
            temps.len() <= kills * 64,
            "round {round}: {} temp files left",
            temps.len()
        );
    }
}
