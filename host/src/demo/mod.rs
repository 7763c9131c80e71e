//! # The demo: the whole pipeline on the built-in city, with a report
//!
//! `trackletmapper demo` (driver in `src/cli/demo.rs`) runs every stage in the paper's
//! order on a synthetic world and ends with `report.md`, `report.html` and `report.json`.
//! The library side holds what is not a stage of its own:
//!
//! - [`config`]: the default and `--quick` configurations (world, training length, replay
//!   frames, routes);
//! - [`stages`]: the stage runner — completion markers `OUT/stages/<name>.json` (config key,
//!   wall time, peak RSS) so a rerun skips what is complete and redoes from the first stage
//!   that is not;
//! - [`routes`]: start / goal pairs picked from a map, deterministically;
//! - [`replay`]: the host-native coprocessor board on a loopback thread and a replay of the
//!   first frames of a recording through it;
//! - [`pictures`]: side-by-side sample frames, the BEV beside its ground truth, a shaded
//!   top-down render of the mesh;
//! - [`report`]: the figures (`report.json`), the Markdown report and its HTML twin, written
//!   by our own small Markdown subset writer (no template engine or Markdown crate).
//!
//! The stages themselves are the CLI subcommands (the binary's `cli` module builds their
//! argument lists), so the demo runs exactly what a user would type — the report lists
//! each stage's command for running it on one's own recording.
//!
//! Owns: the demo's configuration, stage markers, report and pictures. Must not: do a
//! stage's work itself — each stage is the CLI subcommand a user would run — or read `gt/`
//! except through `crate::eval`.

pub mod config;
pub mod html;
pub mod pictures;
pub mod replay;
pub mod report;
pub mod routes;
pub mod stages;

/// Errors of the demo's own steps (the stages bring their own).
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("{path}: {what}")]
    File { path: String, what: String },
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error("{0}")]
    Other(String),
}

impl DemoError {
    pub fn file(path: &std::path::Path, what: impl std::fmt::Display) -> DemoError {
        DemoError::File {
            path: path.display().to_string(),
            what: what.to_string(),
        }
    }
}
