//! # trackletmapper (host)
//!
//! The std side of TrackletMapper: every pipeline stage as a library module, driven by the
//! `trackletmapper` binary (`src/main.rs`, `src/cli/`). Stages talk through files on disk:
//! each reads the previous stage's outputs and writes its own atomically ([`fsutil`]), so
//! an interrupted run loses nothing and can be resumed.
//!
//! Geometry that must agree bit for bit with the onboard coprocessor (projection,
//! footprints, log-odds fusion, costmap, A*) lives in [`trackletmapper_core`]; this crate
//! re-centres georeferenced data in f64 before handing f32 to it.

pub mod annotate;
pub mod coproc;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod export;
pub mod fsutil;
pub mod import;
pub mod kitti;
pub mod map;
pub mod mesh;
pub mod plan;
pub mod recording;
pub mod reproject;
pub mod segment;
pub mod synth;
pub mod track;
