//! The committed bad-input corpus: every file under `tests/bad_inputs/` is a broken input
//! (truncated, wrong column count, non-numeric or non-finite field, huge claimed size,
//! missing or unknown key, wrong magic, non-monotonic time, …) that one of the host's
//! readers must refuse with exactly the error text written for it in
//! `tests/bad_inputs/expected.toml`.
//!
//! The test walks the corpus and requires
//!
//! * every file to have an entry in `expected.toml`, and every entry a file;
//! * at least [`MIN_FILES`] files, and at least [`MIN_PER_FORMAT`] in each top-level folder;
//! * the named reader (see [`read`]) to return an error — an `Ok` or a panic (the read runs
//!   under `catch_unwind`) fails with the file's name;
//! * no single allocation above [`MAX_ALLOCATION`] while reading (a header that claims a
//!   gigantic image must fail before it allocates);
//! * the error's `Display` text to equal the expectation exactly, after replacing the
//!   placeholders `{file}` (the path the reader was given) and `{dir}` (that file's
//!   directory, for readers that open a directory).
//!
//! Every mismatch is listed at the end, expected and actual on consecutive lines.
//!
//! # Adding a case
//!
//! 1. Put the bad file in the folder of its format, named for how it is broken
//!    (`tests/bad_inputs/poses/quaternion_not_unit.txt`). Keep it small; a file that must
//!    be binary may be written with any tool, its bytes are what is committed. A reader of
//!    a directory (`map_dir`, `bag_dir`) gets a folder of its own holding just the broken
//!    file (`map_dir/incomplete/map.toml`).
//! 2. Add its entry to `tests/bad_inputs/expected.toml`, keyed by its path relative to
//!    `tests/bad_inputs/`:
//!
//!    ```toml
//!    ["poses/quaternion_not_unit.txt"]
//!    parser = "poses"
//!    error = "{file}: line 3, columns 5-8 (qx qy qz qw): expected a unit quaternion (norm 1 within 1e-3), found norm 0.5"
//!    ```
//!
//!    `parser` is one of the names matched in [`read`] (add an arm there for a new
//!    reader; prefer the reader that takes a path, so that the message names the file).
//! 3. Run `BLESS=1 cargo test -p trackletmapper-tests --test bad_input_corpus -- --nocapture`:
//!    it prints every file's actual message as a ready `expected.toml` entry (it writes
//!    nothing). Check that the message names the file, the line / field / byte and what
//!    was expected before you copy it; if it does not, improve the reader's message.
use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use trackletmapper::import::bag::Bag;
use trackletmapper::kitti::{raw, read_timestamps as read_kitti_timestamps, tracking};
use trackletmapper::mesh::read_ply;
use trackletmapper::plan::map_server::{read_image, read_yaml};
use trackletmapper::plan::route::PlanReport;
use trackletmapper::recording::{
    read_lidar_bin, read_mot, read_timestamps, Calibration, PoseTrack,
};
use trackletmapper::segment::ModelSidecar;
use trackletmapper::synth::World;

/// The corpus must hold at least this many bad files …
const MIN_FILES: usize = 60;
/// … and each top-level folder (format) at least this many.
const MIN_PER_FORMAT: usize = 3;
/// The largest single allocation a reader may make on a corpus file (all are tiny).
const MAX_ALLOCATION: usize = 64 << 20;

/// The system allocator, remembering the largest single request since the last reset.
struct Watching;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Watching {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through the methods above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Watching = Watching;

const MANIFEST: &str = "expected.toml";

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("bad_inputs")
}

/// `Err(message)` of a reader's result, `Ok(())` when it accepted the file.
fn err<T, E: Display>(r: Result<T, E>) -> Result<(), String> {
    r.map(|_| ()).map_err(|e| e.to_string())
}

/// Runs reader `parser` on `path` (the corpus file; directory readers get its directory).
fn read(parser: &str, path: &Path) -> Result<(), String> {
    let dir = path.parent().expect("a corpus file has a directory");
    match parser {
        // Recordings (docs/FORMAT.md "Recording").
        "calibration" => err(Calibration::read(path)),
        "poses" => err(PoseTrack::read(path)),
        "timestamps" => err(read_timestamps(path)),
        "mot" => err(read_mot(path)),
        "lidar_bin" => err(read_lidar_bin(path)),
        // The synthetic city's world file.
        "world" => err(World::read(path)),
        // KITTI raw and tracking.
        "kitti_oxts" => err(raw::read_oxts(path)),
        "kitti_timestamps" => err(read_kitti_timestamps(path)),
        "kitti_tracking_calib" => err(tracking::read_calibration(path)),
        "kitti_tracking_labels" => err(tracking::read_labels(path)),
        // ROS map_server maps.
        "map_server_yaml" => err(read_yaml(path)),
        "map_server_image" => err(read_image(path)),
        // Map directories: the cell file, and `map.toml` read by `read_map` on its folder.
        "map_cells" => err(trackletmapper::map::store::read(path)),
        "map_dir" => err(trackletmapper::map::stage::read_map(dir)),
        "ply" => err(read_ply(path)),
        // Bags: one storage file, or a rosbag2 directory (the case is its metadata.yaml).
        "bag" => err(Bag::open(path)),
        "bag_dir" => err(Bag::open(dir)),
        "model_sidecar" => err(ModelSidecar::read(path)),
        "tracklets" => err(trackletmapper::annotate::tracklets::read_tracklets(path)),
        "routes" => err(PlanReport::read(path)),
        other => panic!("expected.toml names an unknown parser {other:?}: add it to `read`"),
    }
}

/// Every file under `dir`, as paths relative to it with `/` separators, sorted.
fn files_under(root: &Path, dir: &Path, out: &mut BTreeSet<String>) {
    for entry in std::fs::read_dir(dir).expect("read the corpus directory") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            files_under(root, &path, out);
        } else {
            let rel = path.strip_prefix(root).expect("under the corpus");
            let parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            out.insert(parts.join("/"));
        }
    }
}

struct Case {
    parser: String,
    error: String,
}

fn manifest(root: &Path) -> BTreeMap<String, Case> {
    let text = std::fs::read_to_string(root.join(MANIFEST)).expect("read expected.toml");
    let table: toml::Table = toml::from_str(&text).expect("expected.toml is TOML");
    table
        .into_iter()
        .map(|(file, entry)| {
            let entry = entry
                .as_table()
                .unwrap_or_else(|| panic!("expected.toml: {file:?} is not a table"));
            for key in entry.keys() {
                assert!(
                    key == "parser" || key == "error",
                    "expected.toml: [{file:?}] has key {key:?}; only parser and error are read"
                );
            }
            let get = |key: &str| -> String {
                entry
                    .get(key)
                    .and_then(toml::Value::as_str)
                    .unwrap_or_else(|| panic!("expected.toml: [{file:?}] needs a string {key}"))
                    .to_string()
            };
            let case = Case {
                parser: get("parser"),
                error: get("error"),
            };
            (file, case)
        })
        .collect()
}

/// `text` as a one-line TOML string: literal (`'…'`) when it can be, else basic, escaped.
fn toml_string(text: &str) -> String {
    if !text.contains(|c: char| c == '\'' || c.is_control()) {
        return format!("'{text}'");
    }
    let mut out = String::from("\"");
    for ch in text.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => out.push_str(&format!("\\u{:04X}", u32::from(c))),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// `text` with the file's path and directory put back as placeholders.
fn placeholders(text: &str, file: &str, dir: &str) -> String {
    text.replace(file, "{file}").replace(dir, "{dir}")
}

#[test]
fn every_bad_file_gives_its_exact_error() {
    let root = corpus();
    let mut files = BTreeSet::new();
    files_under(&root, &root, &mut files);
    files.remove(MANIFEST);
    let cases = manifest(&root);
    let bless = std::env::var_os("BLESS").is_some_and(|v| v == "1");

    let without: Vec<&String> = files.iter().filter(|f| !cases.contains_key(*f)).collect();
    let orphans: Vec<&String> = cases.keys().filter(|f| !files.contains(*f)).collect();

    let mut per_format: BTreeMap<&str, usize> = BTreeMap::new();
    for f in &files {
        *per_format
            .entry(f.split('/').next().unwrap_or(f))
            .or_default() += 1;
    }

    let mut failures = Vec::new();
    for rel in &files {
        let path = root.join(rel);
        let file = path.display().to_string();
        let dir = path.parent().expect("a parent").display().to_string();
        let parser = cases.get(rel).map_or("(none)", |c| c.parser.as_str());
        if bless && !cases.contains_key(rel) {
            println!("# {rel}: no entry in expected.toml, no parser to run");
            continue;
        }
        let Some(case) = cases.get(rel) else {
            continue;
        };
        LARGEST.store(0, Ordering::Relaxed);
        let outcome = catch_unwind(AssertUnwindSafe(|| read(parser, &path)));
        let largest = LARGEST.load(Ordering::Relaxed);
        let actual = match outcome {
            Err(_) => {
                failures.push(format!("{rel}: parser {parser} panicked"));
                continue;
            }
            Ok(Ok(())) => {
                failures.push(format!("{rel}: parser {parser} accepted the bad file"));
                continue;
            }
            Ok(Err(message)) => message,
        };
        if largest > MAX_ALLOCATION {
            failures.push(format!(
                "{rel}: parser {parser} allocated {largest} bytes at once (at most {MAX_ALLOCATION})"
            ));
        }
        let shown = placeholders(&actual, &file, &dir);
        if bless {
            println!(
                "[{}]\nparser = {}\nerror = {}\n",
                toml_string(rel),
                toml_string(parser),
                toml_string(&shown)
            );
        }
        let expected = case.error.replace("{file}", &file).replace("{dir}", &dir);
        if actual != expected {
            let at = case
                .error
                .chars()
                .zip(shown.chars())
                .take_while(|(a, b)| a == b)
                .count();
            failures.push(format!(
                "{rel}: parser {parser}: the error differs from character {at} on\n  expected: {}\n  actual:   {shown}",
                case.error
            ));
        }
    }

    let mut problems = Vec::new();
    if !without.is_empty() {
        problems.push(format!(
            "files without an entry in tests/bad_inputs/{MANIFEST}: {without:?}"
        ));
    }
    if !orphans.is_empty() {
        problems.push(format!(
            "entries of tests/bad_inputs/{MANIFEST} without a file: {orphans:?}"
        ));
    }
    if files.len() < MIN_FILES {
        problems.push(format!(
            "the corpus holds {} files, expected at least {MIN_FILES}",
            files.len()
        ));
    }
    for (format, n) in &per_format {
        if *n < MIN_PER_FORMAT {
            problems.push(format!(
                "tests/bad_inputs/{format}/ holds {n} files, expected at least {MIN_PER_FORMAT}"
            ));
        }
    }
    problems.extend(failures);
    assert!(
        problems.is_empty(),
        "{} problem(s) in the bad-input corpus ({} files):\n\n{}",
        problems.len(),
        files.len(),
        problems.join("\n\n")
    );
}
