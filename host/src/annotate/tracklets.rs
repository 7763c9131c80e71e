//! TEMPORARY stub of the contract (replaced by the tracklets branch).
use std::path::Path;

use super::AnnotateError;
use crate::recording::{Detection, MotClass, Recording};

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackletConfig {}
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackletPoint {
    pub frame: u32,
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
    pub depth_m: f64,
    pub lidar_points: u32,
}
#[derive(Clone, Debug, PartialEq)]
pub struct Tracklet3d {
    pub id: i64,
    pub class: MotClass,
    pub points: Vec<TrackletPoint>,
}
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LiftStats {}
pub fn lift_tracks(
    _rec: &Recording,
    _tracks: &[Detection],
    _ground: &(dyn Fn(f64, f64) -> Option<f64> + Sync),
    _cfg: &TrackletConfig,
    _progress: &(dyn Fn() + Sync),
) -> Result<(Vec<Tracklet3d>, LiftStats), AnnotateError> {
    Ok((Vec::new(), LiftStats {}))
}
pub fn write_tracklets(_path: &Path, _t: &[Tracklet3d]) -> Result<(), AnnotateError> {
    Ok(())
}
