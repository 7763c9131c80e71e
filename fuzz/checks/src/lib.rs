//! # Fuzz properties for the TrackletMapper core and the host's file parsers
//!
//! Every module exposes `check(data: &[u8])`, which builds an input from the raw bytes with
//! [`arbitrary::Unstructured`], runs a core entry point that takes outside data, and
//! **panics when a property fails** (not only on a crash): writes stay inside the caller's
//! buffer, only valid bits are set, grid state equals a reference model, A* cost equals a
//! Dijkstra reference, decode∘encode round-trips (comparing re-encoded bytes, so NaN-like
//! pitfalls cannot hide), the firmware's every reply is a well-formed frame.
//!
//! The same functions run under libFuzzer (`fuzz/fuzz_targets/*`, nightly or
//! `RUSTC_BOOTSTRAP=1`) and under stable `cargo test` ([`smoke`]: the committed seed corpus
//! plus a bounded number of pseudo-random inputs), so CI catches a regression without a
//! nightly toolchain.
#![forbid(unsafe_code)]

// The core's targets.
pub mod firmware;
pub mod footprint;
pub mod gen;
pub mod grid;
pub mod plan;
pub mod raster;
pub mod wire_cells;
pub mod wire_frame;
pub mod wire_message;
// The host's parsers of outside files (issue 31).
pub mod bag_file;
pub mod bag_message;
pub mod detect;
pub mod kitti;
pub mod map_files;
pub mod map_server;
pub mod ply;
pub mod recording_text;

/// The property every reader's error keeps: it names the file it was reading.
pub(crate) fn assert_names(e: impl std::fmt::Display, file: &str) {
    let e = e.to_string();
    assert!(e.contains(file), "an error names {file}: {e}");
}

/// A property check over raw fuzzer bytes (panics on a violation).
pub type Check = fn(&[u8]);

/// Every target: name and check function.
pub const TARGETS: [(&str, Check); 16] = [
    ("raster", raster::check),
    ("footprint", footprint::check),
    ("grid", grid::check),
    ("plan", plan::check),
    ("wire_frame", wire_frame::check),
    ("wire_message", wire_message::check),
    ("wire_cells", wire_cells::check),
    ("firmware", firmware::check),
    ("bag_message", bag_message::check),
    ("bag_file", bag_file::check),
    ("map_server", map_server::check),
    ("ply", ply::check),
    ("recording_text", recording_text::check),
    ("kitti", kitti::check),
    ("detect", detect::check),
    ("map_files", map_files::check),
];

/// Stable-toolchain smoke runner over the committed corpora and random inputs.
pub mod smoke {
    use std::path::{Path, PathBuf};

    /// `fuzz/corpus/<target>` of this checkout.
    pub fn corpus_dir(target: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("corpus")
            .join(target)
    }

    /// Runs `check` on every file of the target's corpus; returns how many ran.
    pub fn run_corpus(target: &str, check: fn(&[u8])) -> usize {
        let dir = corpus_dir(target);
        let mut files: Vec<PathBuf> = match std::fs::read_dir(&dir) {
            Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).collect(),
            Err(e) => panic!("corpus {} unreadable: {e}", dir.display()),
        };
        files.sort();
        for f in &files {
            let data = std::fs::read(f)
                .unwrap_or_else(|e| panic!("corpus file {} unreadable: {e}", f.display()));
            check(&data);
        }
        files.len()
    }

    /// The seeded generator of the core's `testkit` (shared with its tests and benches).
    pub use trackletmapper_core::testkit::SplitMix64;

    /// Runs `check` on `cases` random byte strings (lengths 0..=max_len), seeded.
    pub fn run_random(check: fn(&[u8]), seed: u64, cases: usize, max_len: usize) {
        let mut rng = SplitMix64::new(seed);
        let mut buf = Vec::with_capacity(max_len);
        for _ in 0..cases {
            let len = (rng.next_u64() as usize) % (max_len + 1);
            buf.clear();
            while buf.len() < len {
                buf.extend_from_slice(&rng.next_u64().to_le_bytes());
            }
            buf.truncate(len);
            check(&buf);
        }
    }
}
