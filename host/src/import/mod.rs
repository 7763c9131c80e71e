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

/// Writes a recording directory at `out` atomically: `write` fills a temporary directory
/// beside `out` (`.tmp-import-*`, removed on failure), which is then renamed to `out`. An
/// existing `out` is an error unless `force`, in which case it is replaced.
pub fn write_recording_dir<T>(
    out: &Path,
    force: bool,
    write: impl FnOnce(&RecordingWriter) -> Result<T>,
) -> Result<T> {
    if out.exists() && !force {
        return Err(ImportError::Exists {
            path: out.to_path_buf(),
        });
    }
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| crate::fsutil::PathError::new(&parent, e))?;
    let tmp = tempfile::Builder::new()
        .prefix(".tmp-import-")
        .tempdir_in(&parent)
        .map_err(|e| crate::fsutil::PathError::new(&parent, e))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o755))
            .map_err(|e| crate::fsutil::PathError::new(tmp.path(), e))?;
    }
    let value = write(&RecordingWriter::new(tmp.path()))?;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| crate::fsutil::PathError::new(out, e))?;
    }
    let kept = tmp.keep();
    std::fs::rename(&kept, out).map_err(|e| crate::fsutil::PathError::new(out, e))?;
    Ok(value)
}
