//! Ground truth beside a synthetic recording: 3D agent states and the BEV surface map.
//!
//! `gt/agents.txt`: `t id class x y z yaw length width height` per line (world frame, the
//! box centre at ground level, yaw about +z, class as in MOT: 1 pedestrian, 3 car).
//!
//! `gt/bev.png` + `gt/bev.toml`: an 8-bit PNG of train ids (255 = unknown) and its
//! georeferencing. Column `c`, row `r` covers world x ∈ [origin_x + c·s, origin_x + (c+1)·s)
//! and y ∈ [origin_y + (H−1−r)·s, origin_y + (H−r)·s): row 0 is the northern (largest y)
//! edge, so the PNG shows the map with +x to the right and +y up.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::calib::toml_location;
use super::{parse_f64, parse_field, RecordingError, Result};

/// Depth PNG scale: stored value = metres × 1000.
pub const DEPTH_SCALE_MM: f32 = 1000.0;

/// One agent (pedestrian or vehicle) at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentState {
    pub t: f64,
    pub id: i64,
    pub class: i32,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

pub fn write_agents(path: &Path, agents: &[AgentState]) -> Result<()> {
    let mut s = String::from("# t id class x y z yaw length width height  (world frame)\n");
    for a in agents {
        let _ = writeln!(
            s,
            "{:.6} {} {} {:.4} {:.4} {:.4} {:.5} {:.3} {:.3} {:.3}",
            a.t, a.id, a.class, a.x, a.y, a.z, a.yaw, a.length, a.width, a.height
        );
    }
    crate::fsutil::write_bytes_atomic(path, s.as_bytes())?;
    Ok(())
}

pub fn read_agents(path: &Path) -> Result<Vec<AgentState>> {
    let text = super::read_text(path)?;
    let mut out = Vec::new();
    for (lineno, line) in super::data_lines(&text) {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 10 {
            return Err(RecordingError::format(
                path,
                format!("line {lineno}"),
                "10 fields: t id class x y z yaw length width height",
                format!("{} fields", f.len()),
            ));
        }
        let g = |k: usize| f.get(k).copied().unwrap_or("");
        out.push(AgentState {
            t: parse_f64(path, lineno, 1, "t", g(0))?,
            id: parse_field(path, lineno, 2, "id", g(1))?,
            class: parse_field(path, lineno, 3, "class", g(2))?,
            x: parse_f64(path, lineno, 4, "x", g(3))?,
            y: parse_f64(path, lineno, 5, "y", g(4))?,
            z: parse_f64(path, lineno, 6, "z", g(5))?,
            yaw: parse_f64(path, lineno, 7, "yaw", g(6))?,
            length: parse_f64(path, lineno, 8, "length", g(7))?,
            width: parse_f64(path, lineno, 9, "width", g(8))?,
            height: parse_f64(path, lineno, 10, "height", g(9))?,
        });
    }
    Ok(out)
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BevFile {
    frame: String,
    origin_x: f64,
    origin_y: f64,
    cell_size: f64,
    width: u32,
    height: u32,
    image: String,
}

/// `(col, row)` of the cell containing world `(x, y)` in a north-up raster of
/// `width × height` cells whose south-west corner is `origin` (the layout of `bev.toml`,
/// row 0 = north); `None` outside (or for NaN).
pub fn raster_cell(
    (origin_x, origin_y): (f64, f64),
    cell_size: f64,
    (width, height): (usize, usize),
    x: f64,
    y: f64,
) -> Option<(usize, usize)> {
    let c = ((x - origin_x) / cell_size).floor();
    let r_from_south = ((y - origin_y) / cell_size).floor();
    if !(c >= 0.0 && r_from_south >= 0.0 && c < width as f64 && r_from_south < height as f64) {
        return None;
    }
    Some((c as usize, height - 1 - r_from_south as usize))
}

/// World coordinates of the centre of cell `(col, row)` of such a raster.
pub fn raster_cell_centre(
    (origin_x, origin_y): (f64, f64),
    cell_size: f64,
    height: usize,
    col: usize,
    row: usize,
) -> (f64, f64) {
    (
        origin_x + (col as f64 + 0.5) * cell_size,
        origin_y + ((height - 1 - row) as f64 + 0.5) * cell_size,
    )
}

/// A georeferenced raster of train ids in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct BevMap {
    /// World x of the western (left) edge.
    pub origin_x: f64,
    /// World y of the southern (bottom) edge.
    pub origin_y: f64,
    pub cell_size: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major, row 0 = north.
    pub cells: Vec<u8>,
}

impl BevMap {
    /// The train id at world `(x, y)`, or `None` outside the raster.
    pub fn at(&self, x: f64, y: f64) -> Option<u8> {
        let (w, h) = (self.width as usize, self.height as usize);
        let (c, row) = raster_cell((self.origin_x, self.origin_y), self.cell_size, (w, h), x, y)?;
        self.cells.get(row * w + c).copied()
    }

    /// World coordinates of the centre of cell (col, row).
    pub fn cell_centre(&self, col: u32, row: u32) -> (f64, f64) {
        raster_cell_centre(
            (self.origin_x, self.origin_y),
            self.cell_size,
            self.height as usize,
            col as usize,
            row as usize,
        )
    }

    pub fn write(&self, toml_path: &Path, png_path: &Path) -> Result<()> {
        let file = BevFile {
            frame: "world".into(),
            origin_x: self.origin_x,
            origin_y: self.origin_y,
            cell_size: self.cell_size,
            width: self.width,
            height: self.height,
            image: png_path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        };
        let text = toml::to_string(&file).unwrap_or_default();
        let img = image::GrayImage::from_raw(self.width, self.height, self.cells.clone())
            .ok_or_else(|| {
                RecordingError::format(
                    png_path,
                    "cells",
                    format!("{} cells", self.width as usize * self.height as usize),
                    format!("{}", self.cells.len()),
                )
            })?;
        super::io::write_png_gray8(png_path, &img)?;
        crate::fsutil::write_bytes_atomic(toml_path, text.as_bytes())?;
        Ok(())
    }

    pub fn read(toml_path: &Path, png_path: &Path) -> Result<BevMap> {
        let text =
            std::fs::read_to_string(toml_path).map_err(|e| RecordingError::io(toml_path, e))?;
        let f: BevFile = toml::from_str(&text).map_err(|e| {
            RecordingError::format(
                toml_path,
                toml_location(&text, &e),
                "frame, origin_x, origin_y, cell_size, width, height, image",
                e.message().to_string(),
            )
        })?;
        if !(f.cell_size.is_finite() && f.cell_size > 0.0) {
            return Err(RecordingError::format(
                toml_path,
                "field cell_size",
                "a positive number",
                format!("{}", f.cell_size),
            ));
        }
        if !(f.origin_x.is_finite() && f.origin_y.is_finite()) {
            return Err(RecordingError::format(
                toml_path,
                "field origin_x/origin_y",
                "finite numbers",
                format!("{}, {}", f.origin_x, f.origin_y),
            ));
        }
        if f.frame != "world" {
            return Err(RecordingError::format(
                toml_path,
                "field frame",
                "\"world\"",
                format!("{:?}", f.frame),
            ));
        }
        let img = super::io::read_gray8(png_path, f.width, f.height)?;
        Ok(BevMap {
            origin_x: f.origin_x,
            origin_y: f.origin_y,
            cell_size: f.cell_size,
            width: f.width,
            height: f.height,
            cells: img.into_raw(),
        })
    }
}
