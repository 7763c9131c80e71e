//! The LiDAR as a camera frame sees it.
//!
//! Camera and LiDAR run at their own rates (camera 5 Hz, LiDAR 10 Hz, phase-shifted). For
//! camera frame `i` at time `t` we take the scan nearest in time, move its points into
//! the world with the SLAM pose at the *scan's* time (`world_from_base(t_scan) ·
//! base_from_lidar`), and into the camera with the pose at the *camera's* time — so the
//! robot's own motion between the two instants is compensated; other agents' motion is
//! not (at most 50 ms of it). Projection uses the recording's f64 camera model, which
//! agrees with the core's to 1e-3 px (tested against OpenCV in the core).
//!
//! Everything here reads sensor data only: calibration, SLAM poses, LiDAR scans.

use nalgebra::{Isometry3, Point3, Vector3};

use super::AnnotateError;
use crate::recording::{layout, Recording};

/// One LiDAR return seen from a camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraLidarPoint {
    /// Pixel coordinates (pixel centres at integers), inside the image.
    pub u: f64,
    pub v: f64,
    /// Optical-frame z (metres), > 0.
    pub depth: f64,
    /// The point in the world frame.
    pub world: Point3<f64>,
}

/// The scan nearest a camera frame, projected into it.
#[derive(Clone, Debug)]
pub struct FrameLidar {
    /// Index of the scan used.
    pub scan: usize,
    /// `t_scan − t_camera` in seconds.
    pub dt: f64,
    /// The points that project inside the image (in scan order).
    pub points: Vec<CameraLidarPoint>,
    /// All points of the scan in the world frame (also those outside the image).
    pub world: Vec<Point3<f64>>,
}

/// Scans farther than this in time from the camera frame are not used for it.
pub const MAX_SCAN_OFFSET_S: f64 = 0.2;

/// `world_from_camera` (optical frame) at time `t`, from the SLAM poses; `None` outside
/// the pose track.
pub fn world_from_camera(rec: &Recording, t: f64) -> Option<Isometry3<f64>> {
    Some(rec.world_from_base(t)? * rec.calibration.base_from_camera)
}

/// Index of the time in `times` (sorted) nearest to `t`.
pub fn nearest(times: &[f64], t: f64) -> Option<usize> {
    if times.is_empty() {
        return None;
    }
    let i = times.partition_point(|&x| x < t);
    match (i.checked_sub(1), times.get(i)) {
        (Some(a), Some(&tb)) if (t - times[a]) <= (tb - t) => Some(a),
        (_, Some(_)) => Some(i),
        (Some(a), None) => Some(a),
        (None, None) => None,
    }
}

/// All points of scan `s` in the world frame, `None` when the SLAM poses do not cover the
/// scan's time.
pub fn scan_in_world(rec: &Recording, s: usize) -> Result<Option<Vec<Point3<f64>>>, AnnotateError> {
    let Some(&ts) = rec.lidar_times.get(s) else {
        return Err(AnnotateError::invalid(
            rec.path(crate::recording::layout::LIDAR_TIMES),
            format!("no scan {s}"),
        ));
    };
    let Some(world_from_base) = rec.world_from_base(ts) else {
        return Ok(None);
    };
    let world_from_lidar = world_from_base * rec.calibration.base_from_lidar;
    Ok(Some(
        rec.scan(s)?
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            .map(|p| world_from_lidar * Point3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect(),
    ))
}

/// The scan nearest camera frame `i`, projected into it; `None` when there is no scan
/// within [`MAX_SCAN_OFFSET_S`] or the SLAM poses do not cover the frame or the scan.
pub fn frame_lidar(rec: &Recording, i: usize) -> Result<Option<FrameLidar>, AnnotateError> {
    let Some(&t) = rec.camera_times.get(i) else {
        return Err(AnnotateError::invalid(
            rec.path(layout::CAMERA_TIMES),
            format!("no camera frame {i}"),
        ));
    };
    let Some(s) = nearest(&rec.lidar_times, t) else {
        return Ok(None);
    };
    let dt = rec.lidar_times[s] - t;
    if dt.abs() > MAX_SCAN_OFFSET_S {
        return Ok(None);
    }
    let Some(world_from_camera) = world_from_camera(rec, t) else {
        return Ok(None);
    };
    let Some(world) = scan_in_world(rec, s)? else {
        return Ok(None);
    };
    let camera_from_world = world_from_camera.inverse();
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as f64, cam.height as f64);
    // Rays far outside the field of view can fold back into the image through the
    // distortion polynomial; only rays within 1.5× the image's half-extent are projected.
    let max_x = 1.5 * cam.cx.max(w - cam.cx) / cam.fx;
    let max_y = 1.5 * cam.cy.max(h - cam.cy) / cam.fy;
    let points = world
        .iter()
        .filter_map(|p| {
            let pc = camera_from_world * p;
            if pc.z <= 0.0 || (pc.x / pc.z).abs() > max_x || (pc.y / pc.z).abs() > max_y {
                return None;
            }
            let (u, v) = cam.project(&Vector3::new(pc.x, pc.y, pc.z))?;
            // Pixel centres at integers: the image spans [-0.5, w - 0.5).
            ((-0.5..w - 0.5).contains(&u) && (-0.5..h - 0.5).contains(&v)).then_some(
                CameraLidarPoint {
                    u,
                    v,
                    depth: pc.z,
                    world: *p,
                },
            )
        })
        .collect();
    Ok(Some(FrameLidar {
        scan: s,
        dt,
        points,
        world,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_time() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(nearest(&t, -1.0), Some(0));
        assert_eq!(nearest(&t, 0.4), Some(0));
        assert_eq!(nearest(&t, 0.6), Some(1));
        assert_eq!(nearest(&t, 9.0), Some(2));
        assert_eq!(nearest(&[], 1.0), None);
    }
}
