//! # Reprojection: the map's semantic mesh rendered into every camera image → D1
//!
//! The paper's self-distillation (§3.3): the map, fused from many frames, is more
//! consistent and more complete than any single prediction; rendering it back into the
//! cameras gives dense labels to retrain on. `trackletmapper reproject REC --map MAP`
//! reads the recording's calibration and SLAM poses, the map's `mesh.ply` and the
//! annotation stage's obstacle pixels — never `gt/` — and writes a label dataset in the
//! layout of D0 (`labels/ sources/ color/ overlays/ stats.json`), so `train --labels`
//! takes it.
//!
//! * [`render`] — the CPU z-buffer rasterizer of the mesh (distortion, clipping, culling).
//! * [`stage`] — the driver: per frame (in parallel) render, put the obstacles on top,
//!   write the images; `stats.json` last.
//!
//! Owns: the D1 label dataset rendered from a map. Must not: read `gt/` (the `map_stage`
//! test runs it with `gt/` deleted).

pub mod render;
pub mod stage;
