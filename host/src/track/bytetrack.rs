//! TEMPORARY stub of the contract (replaced by the bytetrack branch).
use crate::recording::Detection;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ByteTrackConfig {}
#[derive(Debug, thiserror::Error)]
#[error("bad detection")]
pub struct TrackError;
pub fn track(d: &[Detection], _cfg: &ByteTrackConfig) -> Result<Vec<Detection>, TrackError> {
    Ok(d.to_vec())
}
