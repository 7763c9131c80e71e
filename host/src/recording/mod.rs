//! # Recordings: the on-disk format every stage reads
//!
//! A recording is one directory (layout and field meanings in `docs/FORMAT.md`):
//!
//! ```text
//! calibration.toml          intrinsics + distortion, base_from_camera, base_from_lidar, base width
//! poses.txt                 world_from_base (SLAM, its own rate): t x y z qx qy qz qw
//! camera/timestamps.txt     one f64 second per line; line i is camera/images/{i:06}.png
//! camera/images/000000.png  8-bit RGB
//! lidar/timestamps.txt      one f64 second per line; line i is lidar/scans/{i:06}.bin
//! lidar/scans/000000.bin    KITTI-style little-endian float32 x, y, z, intensity (lidar frame)
//! detections/det.txt        MOTChallenge det.txt; 8th column = class id (1 pedestrian, 3 car)
//! gt/…                      optional ground truth (labels, depth, tracks, agents, BEV map)
//! ```
//!
//! Sensors run at their own rates; [`PoseTrack::interpolate`] gives `world_from_base` at any
//! timestamp inside the track (translation lerp, rotation slerp), in f64. Callers re-centre
//! before handing f32 geometry to the core.
//!
//! Every reader returns [`RecordingError`], which names the file, the line or field, and what
//! was expected, so that a broken recording can be fixed by hand.
//!
//! Owns: the recording format, its readers and writer, and the `gt/` file layout. Must not:
//! interpret ground truth — reading `gt/` for a grade belongs to `crate::eval`.

// Comparisons are written `!(a > b)` on purpose: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod calib;
mod gt;
mod io;
mod mot;
mod pose;

use std::path::{Path, PathBuf};

pub use calib::{
    toml_location as calib_toml_location, Calibration, CameraIntrinsics, LidarInfo, FORMAT_VERSION,
};
pub use gt::{raster_cell, raster_cell_centre, AgentState, BevMap, DEPTH_SCALE_MM};
pub use io::{
    lidar_bin_bytes, parse_lidar_bin, parse_timestamps, read_lidar_bin, read_timestamps,
    write_png_gray8, write_png_rgb as write_png, LidarPoint,
};
pub use mot::{parse_mot, read_mot, to_text as mot_text, write_mot, Detection, MotClass};
pub use pose::{PoseTrack, StampedPose};

/// What can go wrong reading or writing a recording. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A malformed value: `location` is `line N, column C` / `field NAME` / `byte N`.
    #[error("{path}: {location}: expected {expected}, found {found}")]
    Format {
        path: PathBuf,
        location: String,
        expected: String,
        found: String,
    },
}

impl RecordingError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        RecordingError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn format(
        path: &Path,
        location: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        RecordingError::Format {
            path: path.to_path_buf(),
            location: location.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }
}

impl From<crate::fsutil::PathError> for RecordingError {
    fn from(e: crate::fsutil::PathError) -> Self {
        RecordingError::Io {
            path: e.path,
            source: e.source,
        }
    }
}

pub type Result<T> = std::result::Result<T, RecordingError>;

/// File names inside a recording directory.
pub mod layout {
    pub const CALIBRATION: &str = "calibration.toml";
    pub const POSES: &str = "poses.txt";
    pub const CAMERA_TIMES: &str = "camera/timestamps.txt";
    pub const LIDAR_TIMES: &str = "lidar/timestamps.txt";
    pub const DETECTIONS: &str = "detections/det.txt";
    pub const GT_POSES: &str = "gt/poses.txt";
    pub const GT_TRACKS: &str = "gt/tracks.txt";
    pub const GT_AGENTS: &str = "gt/agents.txt";
    pub const GT_BEV_PNG: &str = "gt/bev.png";
    pub const GT_BEV_TOML: &str = "gt/bev.toml";

    pub fn image(i: usize) -> String {
        format!("camera/images/{i:06}.png")
    }
    pub fn scan(i: usize) -> String {
        format!("lidar/scans/{i:06}.bin")
    }
    pub fn gt_label(i: usize) -> String {
        format!("gt/labels/{i:06}.png")
    }
    pub fn gt_depth(i: usize) -> String {
        format!("gt/depth/{i:06}.png")
    }
}

/// A recording opened for reading. The small files (calibration, timestamps, poses) are
/// loaded at once; images, scans and ground truth are read on demand.
#[derive(Clone, Debug)]
pub struct Recording {
    pub root: PathBuf,
    pub calibration: Calibration,
    pub camera_times: Vec<f64>,
    pub lidar_times: Vec<f64>,
    /// `world_from_base` as recorded (SLAM-like, with its drift).
    pub poses: PoseTrack,
}

impl Recording {
    /// Opens a recording directory, checking calibration, timestamps and poses.
    pub fn open(root: impl AsRef<Path>) -> Result<Recording> {
        let root = root.as_ref().to_path_buf();
        let calibration = Calibration::read(&root.join(layout::CALIBRATION))?;
        let camera_times = io::read_timestamps(&root.join(layout::CAMERA_TIMES))?;
        let lidar_times = io::read_timestamps(&root.join(layout::LIDAR_TIMES))?;
        let poses = PoseTrack::read(&root.join(layout::POSES))?;
        Ok(Recording {
            root,
            calibration,
            camera_times,
            lidar_times,
            poses,
        })
    }

    pub fn path(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }

    /// Camera frame `i` as 8-bit RGB, checked against the calibrated size.
    pub fn image(&self, i: usize) -> Result<image::RgbImage> {
        let c = &self.calibration.camera;
        io::read_rgb(&self.path(&layout::image(i)), c.width, c.height)
    }

    /// LiDAR scan `i`, points in the LiDAR frame.
    pub fn scan(&self, i: usize) -> Result<Vec<LidarPoint>> {
        io::read_lidar_bin(&self.path(&layout::scan(i)))
    }

    /// All detections (`det.txt`); frame numbers are 1-based camera frame indices.
    pub fn detections(&self) -> Result<Vec<Detection>> {
        mot::read_mot(&self.path(layout::DETECTIONS))
    }

    /// `world_from_base` at time `t` from the recorded (SLAM) poses.
    pub fn world_from_base(&self, t: f64) -> Option<nalgebra::Isometry3<f64>> {
        self.poses.interpolate(t)
    }

    /// Whether the recording carries ground truth (`gt/`).
    pub fn has_ground_truth(&self) -> bool {
        self.path(layout::GT_BEV_TOML).is_file()
    }

    /// Ground-truth train-id label image of camera frame `i` (255 = unknown).
    pub fn gt_labels(&self, i: usize) -> Result<image::GrayImage> {
        let c = &self.calibration.camera;
        io::read_gray8(&self.path(&layout::gt_label(i)), c.width, c.height)
    }

    /// Ground-truth depth of camera frame `i` in metres (optical z; 0 = no depth).
    pub fn gt_depth(&self, i: usize) -> Result<Vec<f32>> {
        let c = &self.calibration.camera;
        io::read_depth_png(&self.path(&layout::gt_depth(i)), c.width, c.height)
    }

    /// Ground-truth `world_from_base` (no drift), at a higher rate than the SLAM poses.
    pub fn gt_poses(&self) -> Result<PoseTrack> {
        PoseTrack::read(&self.path(layout::GT_POSES))
    }

    /// Ground-truth instance tracks (MOTChallenge gt format, boxes in camera frames).
    pub fn gt_tracks(&self) -> Result<Vec<Detection>> {
        mot::read_mot(&self.path(layout::GT_TRACKS))
    }

    /// Ground-truth 3D agent states in the world frame at each camera timestamp.
    pub fn gt_agents(&self) -> Result<Vec<AgentState>> {
        gt::read_agents(&self.path(layout::GT_AGENTS))
    }

    /// The ground-truth BEV surface map (world frame, train ids).
    pub fn gt_bev(&self) -> Result<BevMap> {
        BevMap::read(
            &self.path(layout::GT_BEV_TOML),
            &self.path(layout::GT_BEV_PNG),
        )
    }
}

/// Writes a recording directory. Every file goes through [`crate::fsutil`] (atomic).
#[derive(Clone, Debug)]
pub struct RecordingWriter {
    pub root: PathBuf,
}

impl RecordingWriter {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RecordingWriter { root: root.into() }
    }

    fn path(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }

    pub fn calibration(&self, calibration: &Calibration) -> Result<()> {
        calibration.write(&self.path(layout::CALIBRATION))
    }

    pub fn camera_times(&self, times: &[f64]) -> Result<()> {
        io::write_timestamps(&self.path(layout::CAMERA_TIMES), times)
    }

    pub fn lidar_times(&self, times: &[f64]) -> Result<()> {
        io::write_timestamps(&self.path(layout::LIDAR_TIMES), times)
    }

    pub fn poses(&self, poses: &PoseTrack) -> Result<()> {
        poses.write(&self.path(layout::POSES))
    }

    pub fn image(&self, i: usize, img: &image::RgbImage) -> Result<()> {
        io::write_png_rgb(&self.path(&layout::image(i)), img)
    }

    pub fn scan(&self, i: usize, points: &[LidarPoint]) -> Result<()> {
        io::write_lidar_bin(&self.path(&layout::scan(i)), points)
    }

    pub fn detections(&self, dets: &[Detection]) -> Result<()> {
        mot::write_mot(&self.path(layout::DETECTIONS), dets)
    }

    pub fn gt_labels(&self, i: usize, labels: &image::GrayImage) -> Result<()> {
        io::write_png_gray8(&self.path(&layout::gt_label(i)), labels)
    }

    /// Depth in metres; written as 16-bit PNG millimetres (0 = none or beyond 65.535 m).
    pub fn gt_depth(&self, i: usize, width: u32, height: u32, depth_m: &[f32]) -> Result<()> {
        io::write_depth_png(&self.path(&layout::gt_depth(i)), width, height, depth_m)
    }

    pub fn gt_poses(&self, poses: &PoseTrack) -> Result<()> {
        poses.write(&self.path(layout::GT_POSES))
    }

    pub fn gt_tracks(&self, tracks: &[Detection]) -> Result<()> {
        mot::write_mot(&self.path(layout::GT_TRACKS), tracks)
    }

    pub fn gt_agents(&self, agents: &[AgentState]) -> Result<()> {
        gt::write_agents(&self.path(layout::GT_AGENTS), agents)
    }

    pub fn gt_bev(&self, bev: &BevMap) -> Result<()> {
        bev.write(
            &self.path(layout::GT_BEV_TOML),
            &self.path(layout::GT_BEV_PNG),
        )
    }
}

/// The whole text of `path`; a read error names the file, text that is not UTF-8 the byte.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| RecordingError::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let found = e.as_bytes().get(at).map_or_else(
            || "the end of the file".to_string(),
            |b| format!("byte 0x{b:02x}"),
        );
        RecordingError::format(path, format!("byte {at}"), "UTF-8 text", found)
    })
}

/// The data lines of one of our text files: `(1-based line number, trimmed line)`, without
/// blank lines and `#` comments. Every text reader skips the same lines, so a comment or a
/// trailing blank line means the same in all of them.
pub(crate) fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(n, line)| (n + 1, line.trim()))
        .filter(|(_, line)| !line.is_empty() && !line.starts_with('#'))
}

/// Parses one whitespace- or comma-separated numeric field for the text readers.
pub(crate) fn parse_field<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    column: usize,
    name: &str,
    text: &str,
) -> Result<T> {
    text.trim().parse::<T>().map_err(|_| {
        RecordingError::format(
            path,
            format!("line {line}, column {column} ({name})"),
            format!("a {}", std::any::type_name::<T>()),
            format!("{text:?}"),
        )
    })
}

/// Parses a finite f64 field (for the other readers of this crate).
pub fn parse_f64_pub(
    path: &Path,
    line: usize,
    column: usize,
    name: &str,
    text: &str,
) -> Result<f64> {
    parse_f64(path, line, column, name, text)
}

/// Parses a finite f64 field.
pub(crate) fn parse_f64(
    path: &Path,
    line: usize,
    column: usize,
    name: &str,
    text: &str,
) -> Result<f64> {
    let v: f64 = parse_field(path, line, column, name, text)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(RecordingError::format(
            path,
            format!("line {line}, column {column} ({name})"),
            "a finite number",
            format!("{text:?}"),
        ))
    }
}

#[cfg(test)]
mod tests;
