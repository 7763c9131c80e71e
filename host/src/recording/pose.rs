//! Timestamped `world_from_base` poses and their interpolation.
//!
//! Text format (`poses.txt`, `gt/poses.txt`): one pose per line,
//! `t x y z qx qy qz qw` separated by whitespace, `#` starts a comment line, timestamps
//! strictly increasing. Interpolation lerps the translation and slerps the rotation
//! between the two poses that bracket the query time.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::{parse_f64, RecordingError, Result};

/// One pose of a track.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    pub t: f64,
    pub pose: Isometry3<f64>,
}

/// A time-ordered sequence of poses (strictly increasing timestamps).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseTrack {
    poses: Vec<StampedPose>,
}

impl PoseTrack {
    /// Builds a track; timestamps must be finite and strictly increasing.
    pub fn new(poses: Vec<StampedPose>) -> std::result::Result<PoseTrack, String> {
        for (i, w) in poses.windows(2).enumerate() {
            if let [a, b] = w {
                if !(b.t > a.t) {
                    return Err(format!(
                        "timestamps must increase strictly: pose {} at {} follows {}",
                        i + 1,
                        b.t,
                        a.t
                    ));
                }
            }
        }
        if poses.iter().any(|p| !p.t.is_finite()) {
            return Err("timestamps must be finite".into());
        }
        Ok(PoseTrack { poses })
    }

    pub fn poses(&self) -> &[StampedPose] {
        &self.poses
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// First and last timestamp.
    pub fn time_range(&self) -> Option<(f64, f64)> {
        Some((self.poses.first()?.t, self.poses.last()?.t))
    }

    /// The pose at `t`: lerp + slerp between the bracketing poses; `None` outside the track.
    pub fn interpolate(&self, t: f64) -> Option<Isometry3<f64>> {
        let first = self.poses.first()?;
        let last = self.poses.last()?;
        if !(t >= first.t && t <= last.t) {
            return None;
        }
        let i = self.poses.partition_point(|p| p.t <= t);
        if i >= self.poses.len() {
            return Some(last.pose);
        }
        let a = self.poses.get(i.checked_sub(1)?)?;
        let b = self.poses.get(i)?;
        Some(interpolate_poses(&a.pose, &b.pose, (t - a.t) / (b.t - a.t)))
    }

    /// Like [`interpolate`](Self::interpolate) but holds the end poses outside the track.
    pub fn interpolate_clamped(&self, t: f64) -> Option<Isometry3<f64>> {
        let (t0, t1) = self.time_range()?;
        self.interpolate(t.clamp(t0, t1))
    }

    pub fn to_text(&self) -> String {
        let mut s = String::from("# t x y z qx qy qz qw  (world_from_base)\n");
        for p in &self.poses {
            let v = p.pose.translation.vector;
            let q = p.pose.rotation.quaternion();
            let _ = writeln!(
                s,
                "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
                p.t, v.x, v.y, v.z, q.i, q.j, q.k, q.w
            );
        }
        s
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        crate::fsutil::write_bytes_atomic(path, self.to_text().as_bytes())?;
        Ok(())
    }

    pub fn read(path: &Path) -> Result<PoseTrack> {
        let text = super::read_text(path)?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<PoseTrack> {
        const NAMES: [&str; 8] = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"];
        let mut poses: Vec<StampedPose> = Vec::new();
        for (lineno, line) in super::data_lines(text) {
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.len() != 8 {
                return Err(RecordingError::format(
                    path,
                    format!("line {lineno}"),
                    "8 fields: t x y z qx qy qz qw",
                    format!("{} fields", fields.len()),
                ));
            }
            let mut v = [0.0f64; 8];
            for (k, (slot, text)) in v.iter_mut().zip(&fields).enumerate() {
                *slot = parse_f64(
                    path,
                    lineno,
                    k + 1,
                    NAMES.get(k).copied().unwrap_or("?"),
                    text,
                )?;
            }
            let [t, x, y, z, qx, qy, qz, qw] = v;
            let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(RecordingError::format(
                    path,
                    format!("line {lineno}, columns 5-8 (qx qy qz qw)"),
                    "a unit quaternion (norm 1 within 1e-3)",
                    format!("norm {norm}"),
                ));
            }
            if let Some(prev) = poses.last() {
                if !(t > prev.t) {
                    return Err(RecordingError::format(
                        path,
                        format!("line {lineno}, column 1 (t)"),
                        format!("a timestamp greater than the previous one ({})", prev.t),
                        format!("{t}"),
                    ));
                }
            }
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz));
            poses.push(StampedPose {
                t,
                pose: Isometry3::from_parts(Translation3::new(x, y, z), rotation),
            });
        }
        Ok(PoseTrack { poses })
    }
}

/// Lerp of the translation and slerp of the rotation, `s` in [0, 1].
pub fn interpolate_poses(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let ta: Vector3<f64> = a.translation.vector;
    let tb: Vector3<f64> = b.translation.vector;
    let t = ta + (tb - ta) * s;
    // slerp takes the short way round; nearly identical rotations fall back to nlerp.
    let r = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-12)
        .unwrap_or_else(|| a.rotation.nlerp(&b.rotation, s));
    Isometry3::from_parts(Translation3::from(t), r)
}
