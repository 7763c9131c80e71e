//! The host's own copy of the coprocessor's computation, made with the core and the
//! coprocessor profile ([`trackletmapper_core::wire::profile`]): same observations in the
//! same order → same map, same costmap, same A* path and cost, bit for bit. The client
//! checks every plan reply and the map digest against it.

use trackletmapper_core::costmap::{Costmap, SmoothScratch};
use trackletmapper_core::grid::{CellCoord, LogOddsGrid};
use trackletmapper_core::plan::{PlanError, PlanScratch};
use trackletmapper_core::wire::digest::{region_digest, RegionDigest};
use trackletmapper_core::wire::profile::{
    self, CLASSES, MAP_CELLS, MAP_H, MAP_W, MAX_PATH, PLAN_OPEN,
};
use trackletmapper_core::wire::{CellObservation, PlanStatus, Region};

/// A plan computed on the host.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostPlan {
    pub status: PlanStatus,
    pub cost: u32,
    pub path: Vec<CellCoord>,
}

/// Map, costmap and planner with the coprocessor's profile (heap-allocated).
pub struct Mirror {
    grid: Box<LogOddsGrid<MAP_W, MAP_H, CLASSES>>,
    costs: Box<Costmap<MAP_W, MAP_H>>,
    smooth: Box<SmoothScratch<MAP_W>>,
    scratch: Box<PlanScratch<MAP_CELLS, PLAN_OPEN>>,
}

impl Mirror {
    pub fn new(origin: CellCoord) -> Self {
        Mirror {
            grid: Box::new(LogOddsGrid::new(origin, profile::GRID_CONFIG)),
            costs: Box::new(Costmap::new(origin)),
            smooth: Box::new(SmoothScratch::new()),
            scratch: Box::new(PlanScratch::new()),
        }
    }

    pub fn grid(&self) -> &LogOddsGrid<MAP_W, MAP_H, CLASSES> {
        &self.grid
    }

    pub fn set_origin(&mut self, origin: CellCoord) {
        self.grid.roll_to(origin);
    }

    /// Fuses observations in order; returns (fused, outside).
    pub fn observe(&mut self, cells: &[CellObservation]) -> (u32, u32) {
        let (mut fused, mut outside) = (0, 0);
        for o in cells {
            match self.grid.fuse(o.cell, &o.probs) {
                Ok(()) => fused += 1,
                Err(_) => outside += 1,
            }
        }
        (fused, outside)
    }

    pub fn digest(&self, region: &Region) -> RegionDigest {
        region_digest(&self.grid, region)
    }

    /// The whole current window as a region.
    pub fn window(&self) -> Region {
        let o = self.grid.origin();
        Region {
            x0: o.x,
            y0: o.y,
            w: MAP_W as u16,
            h: MAP_H as u16,
        }
    }

    /// Plans exactly as the firmware does: class costs → smoothing → A*.
    pub fn plan(&mut self, start: CellCoord, goal: CellCoord) -> HostPlan {
        self.costs.fill_from_grid(&self.grid, &profile::COST_TABLE);
        let failed = HostPlan {
            status: PlanStatus::Failed,
            cost: 0,
            path: Vec::new(),
        };
        let Ok(kernel) = profile::smoothing_kernel() else {
            return failed;
        };
        if self.costs.smooth(&kernel, &mut self.smooth).is_err() {
            return failed;
        }
        let mut path = vec![CellCoord::default(); MAX_PATH];
        match self.costs.plan(
            start,
            goal,
            &profile::PLAN_CONFIG,
            &mut self.scratch,
            &mut path,
        ) {
            Ok(o) => {
                path.truncate(o.len);
                HostPlan {
                    status: PlanStatus::Found,
                    cost: o.cost,
                    path,
                }
            }
            Err(e) => HostPlan {
                status: match e {
                    PlanError::StartOutside | PlanError::GoalOutside => PlanStatus::OutOfWindow,
                    PlanError::StartBlocked => PlanStatus::StartBlocked,
                    PlanError::GoalBlocked => PlanStatus::GoalBlocked,
                    PlanError::NoPath => PlanStatus::NoPath,
                    PlanError::PathTooLong { .. } => PlanStatus::TooLong,
                    _ => PlanStatus::Failed,
                },
                cost: 0,
                path: Vec::new(),
            },
        }
    }
}
