//! # Route planning on a map: the paper's planning experiment
//!
//! `trackletmapper plan (--map MAP | --map-server MAP.yaml) --start x,y --goal x,y … --out DIR`
//! turns a map into a costmap, plans each requested route with the core's A*
//! ([`trackletmapper_core::plan::plan`], the coprocessor's planner, on a
//! [`CostView`](trackletmapper_core::costmap::CostView) over host `Vec`s) and writes:
//!
//! ```text
//! routes.json     every route: cells, poses (cell centres, metres), length, cost, expansions, status
//! routes.png      the routes over the map (BEV colours, or the costmap in grey), start/goal marked
//! costmap.pgm/.yaml   the costmap the planner used, as a map_server map (mode raw, pixel = cost)
//! ```
//!
//! Two map sources ([`route::CostGrid`]):
//!
//! * a pipeline map directory (`trackletmapper map`): each cell's fused class → the
//!   paper's class costs (a [`CostTable`](trackletmapper_core::costmap::CostTable):
//!   Obstacle lethal, Road high, Pedestrian and Crossing low), unobserved cells the
//!   unknown cost (expensive but passable, DESIGN.md §3), then the core's Gaussian
//!   smoothing — the same code path as the coprocessor's costmap, so the costs equal
//!   `map`'s exported `costmap.pgm` on every observed cell;
//! * any ROS `map_server` map ([`map_server`]): nav2's own conversion rules, "no
//!   information" → the unknown cost, optional smoothing (off by default: such a map
//!   already is a costmap).
//!
//! Cells with cost ≥ 253 are impassable; the cost model is the core's (`L · (base +
//! cost)`, no corner cutting; see `core/src/plan.rs`). Endpoints are checked before any
//! planning: a start or goal outside the map or on an impassable cell is an error naming
//! the coordinate and why, and nothing is written. An unreachable goal is not an error of
//! the input: the route gets `status: "no_path"` and the CLI exits non-zero after writing.
//!
//! Owns: costmaps from maps, routes and their pictures. Must not: search or smooth its own
//! way — A* and the smoothing are the core's, the coprocessor's code.

pub mod map_server;
pub mod route;

use std::path::PathBuf;

/// What can go wrong while planning. Every variant names the file, field or coordinate.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Map(#[from] crate::map::MapError),
    #[error(transparent)]
    Io(#[from] crate::fsutil::PathError),
    /// A map_server YAML or image that cannot be read (`field` names the key or part).
    #[error("{path}: {field}: {reason}")]
    MapServer {
        path: PathBuf,
        field: String,
        reason: String,
    },
    /// A start or goal that cannot be planned from or to.
    #[error("{what} ({x}, {y}) m: {reason}")]
    Endpoint {
        what: String,
        x: f64,
        y: f64,
        reason: String,
    },
    /// A planning setting out of range.
    #[error("plan configuration: {0}")]
    Config(String),
    /// A `routes.json` that cannot be read, or whose map is not the one it records
    /// (`field` names the key).
    #[error("{path}: {field}: {reason}")]
    Routes {
        path: PathBuf,
        field: String,
        reason: String,
    },
}
