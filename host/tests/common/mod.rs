//! Helpers shared by the host's integration tests (`mod common;` in each test file): the
//! small synthetic world, a directory's files as a map for byte-for-byte comparisons, a
//! directory copy that can leave entries out (the sensor-only checks copy a recording
//! without `gt/`), and the Python that runs the outside references.
//!
//! Each test file compiles this module on its own and uses only some of it.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use trackletmapper::synth::world::{World, SMALL_WORLD};

/// The built-in small world (worlds/small.toml).
pub fn small_world() -> World {
    World::parse(Path::new("worlds/small.toml"), SMALL_WORLD).expect("small world")
}

/// Synthesises the small world into `dir` (runs `train` and `eval`).
pub fn synthesize_small_world(dir: &Path) {
    trackletmapper::synth::synthesize(&small_world(), dir, &|| {}).expect("synth");
}

/// Every file under `root`, relative path → bytes.
pub fn tree(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).expect("read dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).expect("under root").to_path_buf();
                files.insert(rel, fs::read(&p).expect("read"));
            }
        }
    }
    files
}

/// Copies `from` to `to` recursively, leaving out the top-level entries named in `skip`.
pub fn copy_dir(from: &Path, to: &Path, skip: &[&str]) {
    fs::create_dir_all(to).expect("mkdir");
    for e in fs::read_dir(from).expect("read dir").flatten() {
        let name = e.file_name();
        if skip.iter().any(|s| name == *s) {
            continue;
        }
        let (src, dst) = (e.path(), to.join(&name));
        if src.is_dir() {
            copy_dir(&src, &dst, &[]);
        } else {
            fs::copy(&src, &dst).expect("copy");
        }
    }
}

/// The repository root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python of the outside references: `TRACKLETMAPPER_PYTHON`, else
/// `<workspace>/.venv/bin/python`. Missing, the test fails (`needs` says with which
/// packages): a reference that silently does not run is no reference.
pub fn python(needs: &str) -> PathBuf {
    let path = match std::env::var_os("TRACKLETMAPPER_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => workspace().join(".venv/bin/python"),
    };
    assert!(
        path.exists(),
        "no Python for the outside reference at {} (set TRACKLETMAPPER_PYTHON to a python \
         with {needs}, e.g. /work/main/.venv/bin/python)",
        path.display()
    );
    path
}

/// A JSON document without the fields that describe the run rather than its outputs: wall
/// times and rates (any key naming seconds: `seconds`, `train_seconds`,
/// `frames_per_second`, …; `timings_s`; or in milli- or microseconds: `elapsed_ms`,
/// `link_ms_p95`, `rtt_us`), memory, and whether a resumable stage reused earlier work
/// (`built`). Anything that does not parse (a torn file) is kept as it is, to
/// be caught.
pub fn without_timings(bytes: Vec<u8>) -> Vec<u8> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                map.retain(|k, _| {
                    !(k.contains("second")
                        || k.ends_with("_ms")
                        || k.contains("_ms_")
                        || k.ends_with("_us")
                        || ["timings_s", "peak_rss_mib", "built"].contains(&k.as_str()))
                });
                map.values_mut().for_each(strip);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    match serde_json::from_slice::<serde_json::Value>(&bytes) {
        Ok(mut v) => {
            strip(&mut v);
            serde_json::to_vec_pretty(&v).expect("serialise")
        }
        Err(_) => bytes,
    }
}

/// A usage grid's text (`shard.txt`, `usage.txt`) without its `# member` lines, which name
/// the runs by path: for comparing the grids of recordings at different paths.
pub fn usage_without_members(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with("# member "))
        .collect();
    kept.join("\n")
}
