//! TEMPORARY stub of the contract (replaced by the ground branch).
use super::ground::GroundMap;
use super::lidar::FrameLidar;
use super::AnnotateError;
use crate::recording::Recording;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObstacleConfig {}
pub struct FrameGeometry {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f32>,
    pub height_above_ground: Vec<f32>,
    pub obstacle: Vec<bool>,
    pub lidar_points: usize,
}
pub fn frame_geometry(
    rec: &Recording,
    lidar: &FrameLidar,
    _ground: &GroundMap,
    _cfg: &ObstacleConfig,
) -> Result<FrameGeometry, AnnotateError> {
    let (w, h) = (
        rec.calibration.camera.width as usize,
        rec.calibration.camera.height as usize,
    );
    Ok(FrameGeometry {
        width: w,
        height: h,
        depth: vec![f32::NAN; w * h],
        height_above_ground: vec![f32::NAN; w * h],
        obstacle: vec![false; w * h],
        lidar_points: lidar.points.len(),
    })
}
