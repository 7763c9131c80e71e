//! `calibration.toml`: camera intrinsics and distortion, the sensor extrinsics and the robot
//! base width. Extrinsics are `base_from_camera` (camera *optical* frame: x right, y down,
//! z forward) and `base_from_lidar`, each a translation in metres and a unit quaternion
//! `[x, y, z, w]`.

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{RecordingError, Result};

/// Version written into every calibration file; readers refuse other versions.
pub const FORMAT_VERSION: u32 = 1;

/// Pinhole intrinsics with OpenCV radial-tangential distortion `k1 k2 p1 p2 k3`.
/// Pixel centres sit at integer coordinates (OpenCV convention).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
    /// Nominal frame rate (informational; the timestamps are authoritative).
    pub rate_hz: f64,
}

impl CameraIntrinsics {
    /// Distorts normalised coordinates (OpenCV model).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    /// Projects a point in the optical frame to pixel coordinates (None behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        if p.z <= 1e-6 {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// [`Self::unproject_normalised`] of every pixel, row-major (`v` outer, `u` inner): the
    /// per-pixel viewing rays the renderer and the map's observation model precompute.
    pub fn unproject_all_pixels(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        let (w, h) = (self.width as usize, self.height as usize);
        (0..h).flat_map(move |v| (0..w).map(move |u| self.unproject_normalised(u as f64, v as f64)))
    }

    /// Undistorted normalised coordinates `(x/z, y/z)` of pixel `(u, v)`, by fixed-point
    /// iteration followed by Gauss–Newton refinement (accurate to ~1e-12 for the modest
    /// distortion of real lenses).
    pub fn unproject_normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        for _ in 0..3 {
            let (dx, dy) = self.distort(x, y);
            let (ex, ey) = (dx - xd, dy - yd);
            let h = 1e-7;
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x, y + h);
            let (j11, j21) = ((ax - dx) / h, (ay - dy) / h);
            let (j12, j22) = ((bx - dx) / h, (by - dy) / h);
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (-j21 * ex + j11 * ey) / det;
        }
        (x, y)
    }
}

/// Optional description of the rotating LiDAR (informational).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarInfo {
    pub beams: u32,
    pub rate_hz: f64,
    pub min_elevation_deg: f64,
    pub max_elevation_deg: f64,
    pub max_range_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extrinsic {
    translation: [f64; 3],
    rotation_xyzw: [f64; 4],
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    format_version: u32,
    robot_base_width_m: f64,
    camera: CameraIntrinsics,
    base_from_camera: Extrinsic,
    base_from_lidar: Extrinsic,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    lidar: Option<LidarInfo>,
}

/// The calibration of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub camera: CameraIntrinsics,
    /// Maps points in the camera optical frame into the robot base frame.
    pub base_from_camera: Isometry3<f64>,
    pub base_from_lidar: Isometry3<f64>,
    pub robot_base_width_m: f64,
    pub lidar: Option<LidarInfo>,
}

fn to_extrinsic(iso: &Isometry3<f64>) -> Extrinsic {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Extrinsic {
        translation: [t.x, t.y, t.z],
        rotation_xyzw: [q.i, q.j, q.k, q.w],
    }
}

fn from_extrinsic(path: &Path, field: &str, e: &Extrinsic) -> Result<Isometry3<f64>> {
    let bad = |what: &str, found: String| {
        RecordingError::format(
            path,
            format!("field {field}.{what}"),
            "finite numbers",
            found,
        )
    };
    if e.translation.iter().any(|v| !v.is_finite()) {
        return Err(bad("translation", format!("{:?}", e.translation)));
    }
    let [x, y, z, w] = e.rotation_xyzw;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        return Err(RecordingError::format(
            path,
            format!("field {field}.rotation_xyzw"),
            "a unit quaternion [x, y, z, w] (norm 1 within 1e-3)",
            format!("{:?} (norm {norm})", e.rotation_xyzw),
        ));
    }
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Ok(Isometry3::from_parts(
        Translation3::new(e.translation[0], e.translation[1], e.translation[2]),
        q,
    ))
}

impl Calibration {
    pub fn read(path: &Path) -> Result<Calibration> {
        let text = super::read_text(path)?;
        Self::parse(path, &text)
    }

    /// Parses calibration TOML; `path` is only used in error messages.
    pub fn parse(path: &Path, text: &str) -> Result<Calibration> {
        let file: CalibrationFile = toml::from_str(text).map_err(|e| {
            RecordingError::format(
                path,
                toml_location(text, &e),
                "a calibration TOML as described in docs/FORMAT.md",
                e.message().to_string(),
            )
        })?;
        if file.format_version != FORMAT_VERSION {
            return Err(RecordingError::format(
                path,
                "field format_version",
                format!("{FORMAT_VERSION}"),
                format!("{}", file.format_version),
            ));
        }
        let c = &file.camera;
        let positive = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(RecordingError::format(
                    path,
                    format!("field {name}"),
                    "a positive finite number",
                    format!("{v}"),
                ))
            }
        };
        positive("camera.fx", c.fx)?;
        positive("camera.fy", c.fy)?;
        positive("camera.rate_hz", c.rate_hz)?;
        positive("robot_base_width_m", file.robot_base_width_m)?;
        if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
            return Err(RecordingError::format(
                path,
                "field camera.width/camera.height",
                "an image size between 1 and 16384",
                format!("{}x{}", c.width, c.height),
            ));
        }
        for (name, v) in [("camera.cx", c.cx), ("camera.cy", c.cy)] {
            if !v.is_finite() {
                return Err(RecordingError::format(
                    path,
                    format!("field {name}"),
                    "a finite number",
                    format!("{v}"),
                ));
            }
        }
        if c.distortion.iter().any(|v| !v.is_finite()) {
            return Err(RecordingError::format(
                path,
                "field camera.distortion",
                "five finite numbers [k1, k2, p1, p2, k3]",
                format!("{:?}", c.distortion),
            ));
        }
        Ok(Calibration {
            camera: file.camera.clone(),
            base_from_camera: from_extrinsic(path, "base_from_camera", &file.base_from_camera)?,
            base_from_lidar: from_extrinsic(path, "base_from_lidar", &file.base_from_lidar)?,
            robot_base_width_m: file.robot_base_width_m,
            lidar: file.lidar,
        })
    }

    pub fn to_toml(&self) -> String {
        let file = CalibrationFile {
            format_version: FORMAT_VERSION,
            robot_base_width_m: self.robot_base_width_m,
            camera: self.camera.clone(),
            base_from_camera: to_extrinsic(&self.base_from_camera),
            base_from_lidar: to_extrinsic(&self.base_from_lidar),
            lidar: self.lidar.clone(),
        };
        // Serialising plain numbers and fixed-size arrays cannot fail.
        toml::to_string(&file).unwrap_or_default()
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        crate::fsutil::write_bytes_atomic(path, self.to_toml().as_bytes())?;
        Ok(())
    }

    /// The core's f32 camera model for these intrinsics (the one every stage projects with).
    pub fn pinhole(
        &self,
    ) -> std::result::Result<
        trackletmapper_core::camera::PinholeCamera,
        trackletmapper_core::camera::CameraError,
    > {
        let c = &self.camera;
        let d = c.distortion;
        trackletmapper_core::camera::PinholeCamera::new(
            c.fx as f32,
            c.fy as f32,
            c.cx as f32,
            c.cy as f32,
            c.width,
            c.height,
        )?
        .with_distortion(trackletmapper_core::camera::Distortion::from_opencv([
            d[0] as f32,
            d[1] as f32,
            d[2] as f32,
            d[3] as f32,
            d[4] as f32,
        ]))
    }

    /// `camera_from_lidar`, the transform that projects LiDAR points into the image.
    pub fn camera_from_lidar(&self) -> Isometry3<f64> {
        self.base_from_camera.inverse() * self.base_from_lidar
    }
}

/// "line L, column C" of a TOML parse error, or "document" when it has no span.
pub fn toml_location(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let before = text.get(..span.start).unwrap_or("");
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}")
        }
        None => "document".to_string(),
    }
}
