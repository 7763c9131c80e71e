//! # Exports of a recording and the stages' results for other tools
//!
//! `trackletmapper export FORMAT …` turns a recording and whatever the pipeline made of it
//! (annotation, labels, predictions, maps, routes) into a file another tool opens. Today one
//! format: [`mcap`] — an MCAP file in Foxglove's published schemas, for the Foxglove app
//! (issue 35).
//!
//! Owns: the mapping from our files to the exported messages, and the exported file's
//! layout (docs/FORMAT.md "MCAP export"). Must not: compute anything new — every message is
//! a view of a file a stage wrote (or of the recording); an export adds no labels, poses or
//! map cells of its own, so what a viewer shows is what the pipeline produced.

pub mod mcap;

use std::path::PathBuf;

/// What can go wrong exporting. Every variant names the file (or the directory) concerned.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Annotate(#[from] crate::annotate::AnnotateError),
    #[error(transparent)]
    Map(#[from] crate::map::MapError),
    #[error(transparent)]
    Plan(#[from] crate::plan::PlanError),
    #[error(transparent)]
    Segment(#[from] crate::segment::SegmentError),
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    /// Input that cannot be exported (`path` names the file or directory).
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    /// The MCAP writer failed (`path` is the file being written).
    #[error("{path}: writing MCAP: {reason}")]
    Write { path: PathBuf, reason: String },
}

impl ExportError {
    pub fn invalid(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        ExportError::Invalid {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
