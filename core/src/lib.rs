//! # trackletmapper-core
//!
//! The part of TrackletMapper that runs both on the onboard map coprocessor (a Cortex-M
//! microcontroller) and inside the host pipeline, so that both compute bit-identical
//! results. It is `#![no_std]` with no `alloc`: every buffer is caller-provided or sized
//! by a const generic, every fallible call returns `Result`, and no input may panic.
//!
//! Conventions (see `DESIGN.md` §3): frames follow REP-103 (world/base x forward, y left,
//! z up; camera optical frame x right, y down, z forward); transforms are named for what
//! they map (`camera_from_world`); pixel centres sit at integer coordinates (OpenCV).
//!
//! Floating-point maths goes through [`libm`] explicitly: with `std` somewhere in the
//! host's dependency graph, `x.sqrt()` would silently resolve to std on the host and to a
//! different implementation on the target.
#![no_std]
#![deny(unsafe_code)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod camera;
pub mod classes;
pub mod costmap;
pub mod footprint;
pub mod grid;
pub mod obstacle;
pub mod plan;
pub mod quant;
pub mod raster;
#[cfg(feature = "testkit")]
pub mod testkit;
pub mod wire;
