//! The KITTI tracking benchmark layout: `label_02/SSSS.txt` (one object per line) and
//! `calib/SSSS.txt` (`P0..P3`, `R_rect`, `Tr_velo_cam`, `Tr_imu_velo`), labels grouped
//! into tracklets.
//!
//! Label columns: `frame track_id type truncated occluded alpha left top right bottom
//! height width length x y z rotation_y [score]` (location in the rectified camera frame).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;

use super::{read_key_values, values, Result};
use crate::recording::{parse_f64_pub, RecordingError};

#[derive(Clone, Debug, PartialEq)]
pub struct TrackLabel {
    pub frame: u32,
    pub track_id: i64,
    pub kind: String,
    pub truncated: f64,
    pub occluded: i64,
    pub alpha: f64,
    /// left, top, right, bottom (pixels).
    pub bbox: [f64; 4],
    /// height, width, length (metres).
    pub dimensions: [f64; 3],
    /// x, y, z in the rectified camera frame.
    pub location: [f64; 3],
    pub rotation_y: f64,
    pub score: Option<f64>,
}

/// All labels of one track.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracklet {
    pub track_id: i64,
    pub kind: String,
    pub labels: Vec<TrackLabel>,
}

pub fn read_labels(path: &Path) -> Result<Vec<TrackLabel>> {
    let text = crate::recording::read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let lineno = n + 1;
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() {
            continue;
        }
        if f.len() != 17 && f.len() != 18 {
            return Err(RecordingError::Format { path: path.to_path_buf(), location: format!("line {lineno}"), expected: "17 or 18 fields: frame track_id type truncated occluded alpha bbox(4) dimensions(3) location(3) rotation_y [score]".into(), found: format!("{} fields", f.len()) });
        }
        let g = |k: usize| f.get(k).copied().unwrap_or("");
        let num = |k: usize, name: &str| parse_f64_pub(path, lineno, k + 1, name, g(k));
        let int = |k: usize, name: &str| -> Result<i64> {
            g(k).parse::<i64>().map_err(|_| RecordingError::Format {
                path: path.to_path_buf(),
                location: format!("line {lineno}, column {} ({name})", k + 1),
                expected: "an integer".into(),
                found: format!("{:?}", g(k)),
            })
        };
        let frame = int(0, "frame")?;
        if frame < 0 {
            return Err(RecordingError::Format {
                path: path.to_path_buf(),
                location: format!("line {lineno}, column 1 (frame)"),
                expected: "a frame number >= 0".into(),
                found: format!("{frame}"),
            });
        }
        out.push(TrackLabel {
            frame: frame as u32,
            track_id: int(1, "track_id")?,
            kind: g(2).to_string(),
            truncated: num(3, "truncated")?,
            occluded: int(4, "occluded")?,
            alpha: num(5, "alpha")?,
            bbox: [
                num(6, "left")?,
                num(7, "top")?,
                num(8, "right")?,
                num(9, "bottom")?,
            ],
            dimensions: [num(10, "height")?, num(11, "width")?, num(12, "length")?],
            location: [num(13, "x")?, num(14, "y")?, num(15, "z")?],
            rotation_y: num(16, "rotation_y")?,
            score: if f.len() == 18 {
                Some(num(17, "score")?)
            } else {
                None
            },
        });
    }
    Ok(out)
}

/// Groups labels into tracklets by track id (DontCare regions, id −1, are dropped),
/// ordered by id, each in frame order.
pub fn tracklets(labels: &[TrackLabel]) -> Vec<Tracklet> {
    let mut by_id: BTreeMap<i64, Tracklet> = BTreeMap::new();
    for l in labels
        .iter()
        .filter(|l| l.track_id >= 0 && l.kind != "DontCare")
    {
        by_id
            .entry(l.track_id)
            .or_insert_with(|| Tracklet {
                track_id: l.track_id,
                kind: l.kind.clone(),
                labels: Vec::new(),
            })
            .labels
            .push(l.clone());
    }
    let mut out: Vec<Tracklet> = by_id.into_values().collect();
    for t in &mut out {
        t.labels.sort_by_key(|l| l.frame);
    }
    out
}

/// Calibration of one tracking sequence.
#[derive(Clone, Debug)]
pub struct TrackingCalibration {
    /// Projection matrices P0..P3 (3×4, row-major).
    pub p: [[f64; 12]; 4],
    pub r_rect: [f64; 9],
    /// `cam0_from_velo` (unrectified camera 0).
    pub cam0_from_velo: Isometry3<f64>,
    pub velo_from_imu: Isometry3<f64>,
}

pub fn read_calibration(path: &Path) -> Result<TrackingCalibration> {
    let kv = read_key_values(path)?;
    let mut p = [[0.0; 12]; 4];
    for (k, slot) in p.iter_mut().enumerate() {
        let v = values(path, &kv, &format!("P{k}"), 12)?;
        slot.copy_from_slice(&v);
    }
    let mut r_rect = [0.0; 9];
    r_rect.copy_from_slice(&values(path, &kv, "R_rect", 9)?);
    let rigid12 = |key: &str| -> Result<Isometry3<f64>> {
        let v = values(path, &kv, key, 12)?;
        let g = |k: usize| v.get(k).copied().unwrap_or(0.0);
        let m = nalgebra::Matrix3::new(g(0), g(1), g(2), g(4), g(5), g(6), g(8), g(9), g(10));
        let rot = nalgebra::Rotation3::from_matrix(&m);
        if (rot.matrix() - m).abs().max() > 1e-3 {
            return Err(RecordingError::Format {
                path: path.to_path_buf(),
                location: format!("field {key}"),
                expected: "a rigid 3×4 transform".into(),
                found: "a non-orthonormal rotation".into(),
            });
        }
        Ok(Isometry3::from_parts(
            nalgebra::Translation3::new(g(3), g(7), g(11)),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        ))
    };
    Ok(TrackingCalibration {
        p,
        r_rect,
        cam0_from_velo: rigid12("Tr_velo_cam")?,
        velo_from_imu: rigid12("Tr_imu_velo")?,
    })
}

/// A sequence of the tracking benchmark: `root/label_02/SSSS.txt` + `root/calib/SSSS.txt`.
pub fn read_sequence(root: &Path, sequence: u32) -> Result<(Vec<Tracklet>, TrackingCalibration)> {
    let labels = read_labels(&root.join(format!("label_02/{sequence:04}.txt")))?;
    let calib = read_calibration(&root.join(format!("calib/{sequence:04}.txt")))?;
    Ok((tracklets(&labels), calib))
}
