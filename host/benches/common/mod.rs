//! Shared by the host benches (`mod common;` in each).

use std::path::{Path, PathBuf};

/// The Python that runs the reference scripts beside a bench: `$TRACKLETMAPPER_PYTHON`,
/// else the workspace's `.venv/bin/python` (made by `scripts/setup.sh`), if it exists.
pub fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("TRACKLETMAPPER_PYTHON") {
        return Some(p.into());
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    p.exists().then_some(p)
}
