//! # Evaluation: the only part of the pipeline that reads ground truth (`gt/`)
//!
//! * [`truth`] — the one door to `gt/`: every ground-truth read outside tests goes through
//!   it (the rule and why are in its docs).
//! * [`oracle`] — ground-truth-shaped labels for the named ablations (`oracle-d0`).
//! * [`bev`] — a fused map's classes against `gt/bev.png` (the paper's Table H).
//! * [`images`] — image IoU and confusion matrices of predictions or label images.
//! * [`labels`] — precision / recall / share of a label dataset against `gt/labels`.
//! * [`routes`] — route safety: the share of planned routes' length on true road (outside
//!   crossings), on obstacles and on cells the planning map had not observed.
//!
//! Owns: every comparison with ground truth, and `truth`, the one door to `gt/`. Must not:
//! give a pipeline stage ground truth to make labels, maps or models — only `eval`, the
//! demo's report, training's validation figure, the named `oracle-*` ablations and tests
//! read through it.
pub mod bev;
pub mod images;
pub mod labels;
pub mod oracle;
pub mod routes;
pub mod truth;
