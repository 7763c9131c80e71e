//! `trackletmapper classes`: the class table every label image and model uses.

use trackletmapper_core::classes::{SurfaceClass, UNKNOWN_ID};

pub fn run() -> anyhow::Result<()> {
    println!(
        "{:>8}  {:<10}  {:<13}  {:>11}",
        "train id", "class", "colour (RGB)", "loss weight"
    );
    for class in SurfaceClass::ALL {
        let [r, g, b] = class.colour();
        println!(
            "{:>8}  {:<10}  {:<13}  {:>11}",
            class.train_id(),
            class.name(),
            format!("{r}, {g}, {b}"),
            class.loss_weight()
        );
    }
    println!(
        "{UNKNOWN_ID:>8}  {:<10}  {:<13}  {:>11}",
        "unknown", "0, 0, 0", "ignored"
    );
    Ok(())
}
