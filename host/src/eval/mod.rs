//! # Evaluation: the only part of the pipeline that reads ground truth (`gt/`)
//!
//! * [`oracle`] — ground-truth-shaped labels for the named ablations (`oracle-d0`).
//! * [`labels`] — precision / recall / share of a label dataset against `gt/labels`.
pub mod labels;
pub mod oracle;
