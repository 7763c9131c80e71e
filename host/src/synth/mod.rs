//! # The synthetic city
//!
//! A procedural, seeded city that produces complete recordings with ground truth, so the
//! whole pipeline runs on a fresh machine with no data download. One world file (TOML,
//! [`world::World`]) describes the city, the traffic, the robot, the sensors and the runs;
//! the same file and seed give byte-identical recordings.
//!
//! Design: the ground is an analytic function of the world position
//! ([`city::City::ground_at`]) that the camera, the LiDAR and the BEV ground truth all
//! evaluate, so labels, depth, LiDAR and map agree by construction (and the tests check
//! that they do through the recorded files). Objects are yawed boxes, cylinders and
//! spheres ([`scene`]). The camera ([`render`]) intersects per-pixel rays with the ground
//! analytically and with tile-binned objects; the LiDAR ([`lidar`]) does the same with
//! azimuth-binned objects. Textures ([`texture`]) are procedural and level-of-detail
//! filtered: road, crossing and sidewalk share colours across blocks and runs (asphalt
//! sidewalks exist; signalled crossings are plain asphalt between two dashed borders), so
//! only texture and context — curbs, stripes, position — tell them apart.
//!
//! Owns: the synthetic city and the recordings it writes, ground truth included. Must not:
//! be used by a stage on a recording — the pipeline treats a synthetic recording like a
//! real one.

// Comparisons are written `!(a > b)` on purpose: they also reject NaN. Renderer entry
// points take the whole scene description as separate borrowed parts.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::too_many_arguments,
    clippy::type_complexity
)]

pub mod agents;
pub mod city;
pub mod lidar;
pub mod noise;
pub mod pictures;
pub mod render;
pub mod run;
pub mod scene;
pub mod scenery;
pub mod texture;
pub mod trace;
pub mod world;

use std::path::{Path, PathBuf};

pub use run::RunSummary;
pub use world::World;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    #[error("{path}: {location}: {message}")]
    World {
        path: PathBuf,
        location: String,
        message: String,
    },
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error("internal error: {0}")]
    Internal(String),
}

/// BEV ground-truth cell size (metres).
pub const BEV_CELL_M: f64 = 0.1;

/// Number of progress ticks (camera frames + LiDAR scans) the world will produce.
pub fn total_work(world: &World) -> u64 {
    world
        .runs
        .iter()
        .map(|r| {
            let c = run::clocks(world, r);
            (c.camera.len() + c.lidar.len()) as u64
        })
        .sum()
}

/// Synthesises every run of `world` into `out/<run name>/`. Rerunning after an
/// interruption rewrites every file byte-identically and removes the killed run's temp files.
pub fn synthesize(
    world: &World,
    out: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<RunSummary>, SynthError> {
    let city = city::City::generate(&world.city, world.seed);
    let statics = scenery::generate(&city, world.seed);
    let bev = run::bev_map(&city, BEV_CELL_M);
    let mut out_runs = Vec::new();
    for r in &world.runs {
        // A killed earlier run may have left temp files; every output is rewritten anyway
        // (synthesis is deterministic), so a rerun is the resume.
        crate::fsutil::remove_stale_temps(&out.join(&r.name))?;
        out_runs.push(run::record_run(
            world,
            &city,
            &statics,
            &bev,
            r,
            &out.join(&r.name),
            tick,
        )?);
    }
    Ok(out_runs)
}

#[cfg(test)]
mod tests;
