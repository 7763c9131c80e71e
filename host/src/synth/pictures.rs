//! Pictures for people: a few frames side by side with their label overlay and depth, and
//! the BEV map with the robot's trajectory.

use std::path::Path;

use image::{Rgb, RgbImage};
use trackletmapper_core::classes::train_id_colour;

use super::SynthError;
use crate::recording::{BevMap, Calibration, Recording};

/// Writes `pictures/frame_NNNNNN.png` for four frames and `pictures/bev.png`; returns the
/// paths relative to `dir`.
pub fn write(
    dir: &Path,
    calib: &Calibration,
    frames: usize,
    bev: &BevMap,
    trajectory: &[(f64, f64)],
) -> Result<(Vec<String>, String), SynthError> {
    let rec = Recording::open(dir)?;
    let (w, h) = (calib.camera.width, calib.camera.height);
    let mut names = Vec::new();
    let picks: Vec<usize> = if frames <= 4 {
        (0..frames).collect()
    } else {
        (0..4).map(|k| (k * (frames - 1)) / 3).collect()
    };
    for k in picks {
        let rgb = rec.image(k)?;
        let labels = rec.gt_labels(k)?;
        let depth = rec.gt_depth(k)?;
        let mut out = RgbImage::new(w * 3, h);
        for y in 0..h {
            for x in 0..w {
                let p = rgb.get_pixel(x, y).0;
                let l = labels.get_pixel(x, y).0[0];
                let c = train_id_colour(l);
                out.put_pixel(x, y, Rgb(p));
                let blend = |a: u8, b: u8| ((a as u16 + b as u16) / 2) as u8;
                out.put_pixel(
                    w + x,
                    y,
                    Rgb([blend(p[0], c[0]), blend(p[1], c[1]), blend(p[2], c[2])]),
                );
                let d = depth.get((y * w + x) as usize).copied().unwrap_or(0.0);
                let g = if d > 0.0 {
                    (255.0 * (1.0 - (d / 60.0).min(1.0))) as u8
                } else {
                    0
                };
                out.put_pixel(
                    2 * w + x,
                    y,
                    Rgb([g, g, (g as u16 * 3 / 4 + 40).min(255) as u8]),
                );
            }
        }
        let name = format!("pictures/frame_{k:06}.png");
        crate::recording::write_png(&dir.join(&name), &out)?;
        names.push(name);
    }
    // BEV at 4× coarser resolution, with the trajectory.
    let f = 4u32;
    let (bw, bh) = (bev.width / f, bev.height / f);
    let mut img = RgbImage::new(bw.max(1), bh.max(1));
    for r in 0..bh {
        for c in 0..bw {
            let id = bev
                .cells
                .get(((r * f + f / 2) * bev.width + c * f + f / 2) as usize)
                .copied()
                .unwrap_or(255);
            img.put_pixel(c, r, Rgb(train_id_colour(id)));
        }
    }
    for &(x, y) in trajectory {
        let c = ((x - bev.origin_x) / (bev.cell_size * f as f64)).floor();
        let r = bh as f64 - 1.0 - ((y - bev.origin_y) / (bev.cell_size * f as f64)).floor();
        if c >= 0.0 && r >= 0.0 && (c as u32) < bw && (r as u32) < bh {
            img.put_pixel(c as u32, r as u32, Rgb([20, 20, 20]));
        }
    }
    let bev_name = "pictures/bev.png".to_string();
    crate::recording::write_png(&dir.join(&bev_name), &img)?;
    Ok((names, bev_name))
}
