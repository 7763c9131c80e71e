//! # Importing real recordings: KITTI raw drives and ROS 2 bags → our recording format
//!
//! The pipeline's stages read only our recording directory (docs/FORMAT.md). Real data
//! arrives as a KITTI raw drive or a ROS 2 bag; the importers here translate once, so that
//! `detect`, `annotate`, `map`, `reproject` and `plan` need no special case:
//!
//! * [`kitti`] — a KITTI raw drive through the existing readers ([`crate::kitti`]), optionally
//!   with KITTI tracking labels as the detections.
//! * [`bag`] — a rosbag2 (MCAP or SQLite storage, zstd-compressed or not) or a ROS 1 bag,
//!   decoded with hand-written CDR / ROS 1 readers for the handful of message types a robot
//!   records (images, camera info, point clouds, tf, poses).
//!
//! Both write into a temporary directory beside the output and rename it into place only
//! when everything was written ([`write_recording_dir`]), so an interrupted or failed import
//! leaves nothing under the final name — the same guarantee `fsutil` gives single files.
//!
//! Owns: translation of outside formats into a recording directory. Must not: be needed
//! downstream — no stage knows where a recording came from.

pub mod bag;
pub mod kitti;

use std::path::{Path, PathBuf};

use crate::recording::RecordingWriter;

/// What can go wrong importing a recording. Every variant names the input it concerns.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error("{path}: already exists (pass --force to replace it)")]
    Exists { path: PathBuf },
    /// A malformed or unsupported input: `location` names the file / topic / message / field.
    #[error("{location}: {reason}")]
    Input { location: String, reason: String },
}

impl ImportError {
    pub(crate) fn input(location: impl Into<String>, reason: impl Into<String>) -> Self {
        ImportError::Input {
            location: location.into(),
            reason: reason.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, ImportError>;

/// What an import wrote.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ImportSummary {
    pub camera_frames: usize,
    pub lidar_scans: usize,
    pub poses: usize,
    pub detections: usize,
    pub out: PathBuf,
}

/// Writes a recording directory at `out` atomically: `write` fills a staging directory
/// beside `out` (`.tmp-import-NAME`), which is then renamed to `out`. An existing `out` is
/// an error unless `force`, in which case it is replaced.
///
/// The staging name is derived from `out`, not random, so a rerun after SIGKILL finds and
/// removes what the killed run left instead of leaving it beside the recording forever
/// (two imports into the same `out` at once are a user error either way). With `force`,
/// the old recording is moved aside (`.tmp-replaced-NAME`) before the new one takes its
/// name and removed after, so a kill at any point loses neither.
pub fn write_recording_dir<T>(
    out: &Path,
    force: bool,
    write: impl FnOnce(&RecordingWriter) -> Result<T>,
) -> Result<T> {
    use crate::fsutil::PathError;
    if out.exists() && !force {
        return Err(ImportError::Exists {
            path: out.to_path_buf(),
        });
    }
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out
        .file_name()
        .ok_or_else(|| ImportError::input(out.display().to_string(), "not a directory name"))?
        .to_string_lossy()
        .into_owned();
    let staging = parent.join(format!(".tmp-import-{name}"));
    let replaced = parent.join(format!(".tmp-replaced-{name}"));
    std::fs::create_dir_all(&parent).map_err(|e| PathError::new(&parent, e))?;
    if replaced.exists() && !out.exists() {
        // Killed between its two renames: the old recording goes back under its name.
        std::fs::rename(&replaced, out).map_err(|e| PathError::new(out, e))?;
    }
    for stale in [&staging, &replaced] {
        remove_dir_if_present(stale)?;
    }
    std::fs::create_dir(&staging).map_err(|e| PathError::new(&staging, e))?;
    let value = match write(&RecordingWriter::new(&staging)) {
        Ok(value) => value,
        Err(e) => {
            // The error is what the user needs; a failed clean-up must not hide it.
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    if out.exists() {
        std::fs::rename(out, &replaced).map_err(|e| PathError::new(out, e))?;
    }
    std::fs::rename(&staging, out).map_err(|e| PathError::new(out, e))?;
    remove_dir_if_present(&replaced)?;
    Ok(value)
}

fn remove_dir_if_present(dir: &Path) -> Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(crate::fsutil::PathError::new(dir, e).into())
        }
        _ => Ok(()),
    }
}
