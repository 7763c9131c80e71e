//! TEMPORARY stub of the contract (replaced by the ground branch).
use std::path::Path;

use super::AnnotateError;
use crate::recording::Recording;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundConfig {}
pub struct GroundMap {}
impl GroundMap {
    pub fn estimate(
        _rec: &Recording,
        _cfg: &GroundConfig,
        _progress: &(dyn Fn() + Sync),
    ) -> Result<GroundMap, AnnotateError> {
        Ok(GroundMap {})
    }
    pub fn height_at(&self, _x: f64, _y: f64) -> Option<f64> {
        None
    }
    pub fn write(&self, _dir: &Path) -> Result<(), AnnotateError> {
        Ok(())
    }
}
