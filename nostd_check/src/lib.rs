//! A `#![no_std]` artifact with no global allocator that links the core. See Cargo.toml.
//! Each module of the core is referenced here so its code is really linked.
#![no_std]

use trackletmapper_core::classes::SurfaceClass;

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Keeps a use of every core module alive in the link.
#[no_mangle]
pub extern "C" fn trackletmapper_nostd_check(train_id: u8) -> u32 {
    let mut acc = 0u32;
    if let Some(class) = SurfaceClass::from_train_id(train_id) {
        acc = acc.wrapping_add(u32::from(class.colour()[0]));
    }
    acc
}

/// Links the map path of the core: quantise, fuse, roll, costmap + smoothing, A*.
#[no_mangle]
pub extern "C" fn nostd_check_map(x: i32, y: i32, code: u8) -> u32 {
    use trackletmapper_core::costmap::{CostTable, Costmap, GaussianKernel, SmoothScratch};
    use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid};
    use trackletmapper_core::plan::{PlanConfig, PlanScratch};
    use trackletmapper_core::quant;

    let mut grid: LogOddsGrid<16, 16, 4> =
        LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
    let cell = CellCoord::new(x, y);
    let codes = [code, quant::quantize::<4>(0.5), quant::CODE_NEUTRAL, 7];
    let _ = grid.fuse(cell, &codes);
    let mut acc = grid.entropy(cell).ok().flatten().map_or(0, |e| e.to_bits());
    grid.recenter(CellCoord::new(x / 2, y / 2));
    let mut costs: Costmap<16, 16> = Costmap::new(grid.origin());
    costs.fill_from_grid(&grid, &CostTable::SURFACE_DEFAULT);
    let mut smooth = SmoothScratch::<16>::new();
    let kernel = GaussianKernel::new(2.0, 4.0).unwrap_or(GaussianKernel::IDENTITY);
    let _ = costs.smooth(&kernel, &mut smooth);
    let mut scratch: PlanScratch<256, 256> = PlanScratch::new();
    let mut path = [CellCoord::default(); 64];
    match costs.plan(grid.origin(), cell, &PlanConfig::DEFAULT, &mut scratch, &mut path) {
        Ok(out) => acc = acc.wrapping_add(out.cost),
        Err(_) => acc = acc.wrapping_add(1),
    }
    acc
}
