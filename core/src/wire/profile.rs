//! The default coprocessor profile: map window, fusion clamp, cost table, smoothing and
//! planner parameters that the firmware runs with and that the host mirrors when it checks
//! a coprocessor's plan against its own. Both ends build their map and costmap from these
//! constants, so equal observations give bit-identical plans.

use crate::costmap::{CostTable, CostmapError, GaussianKernel};
use crate::grid::GridConfig;
use crate::plan::PlanConfig;

/// Map window width and height in cells (0.2 m cells: 25.6 m × 25.6 m).
pub const MAP_W: usize = 128;
pub const MAP_H: usize = 128;
/// Classes per cell.
pub const CLASSES: usize = crate::classes::NUM_CLASSES;
/// Cells of the window.
pub const MAP_CELLS: usize = MAP_W * MAP_H;
/// Planner heap capacity (see [`crate::plan`]).
pub const PLAN_OPEN: usize = crate::plan::DEFAULT_OPEN_CAPACITY;
/// Longest path the coprocessor returns, in cells.
pub const MAX_PATH: usize = 512;

/// Fusion clamp.
pub const GRID_CONFIG: GridConfig = GridConfig::DEFAULT;
/// Class → cost table.
pub const COST_TABLE: CostTable<CLASSES> = CostTable::SURFACE_DEFAULT;
/// Gaussian smoothing σ (cells) and truncation (σ multiples): radius 4.
pub const SMOOTH_SIGMA: f32 = 1.0;
pub const SMOOTH_TRUNCATE: f32 = 4.0;
/// A* parameters.
pub const PLAN_CONFIG: PlanConfig = PlanConfig::DEFAULT;

/// The smoothing kernel of the profile.
pub fn smoothing_kernel() -> Result<GaussianKernel, CostmapError> {
    GaussianKernel::new(SMOOTH_SIGMA, SMOOTH_TRUNCATE)
}
