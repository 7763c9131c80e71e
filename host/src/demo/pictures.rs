//! # The report's pictures
//!
//! Small side-by-side PNGs composed with the `image` crate (no fonts: the report's caption
//! says what each panel is):
//!
//! - [`prediction_strip`]: one held-out frame as camera | ground truth | each model's
//!   prediction, class colours (unknown black);
//! - [`label_strip`]: one training frame as camera | D0 overlay | D1 overlay | ground truth
//!   overlay, from the datasets' own overlays;
//! - [`bev_strip`]: the ground-truth BEV map beside each model's fused map;
//! - [`render_mesh`]: the semantic mesh seen from straight above, each triangle in its
//!   argmax class colour shaded by its slope (Lambert, light from the north-west and
//!   above), nearer-to-the-sky surfaces on top — a hill-shade that shows both the classes
//!   and the relief (kerbs, ramps) the mesh carries.
//!
//! Ground truth is read through [`crate::eval::truth`], like every ground-truth read.

use std::path::Path;

use image::{GenericImage, RgbImage};
use trackletmapper_core::classes::{train_id_colour, UNKNOWN_ID};

use super::DemoError;
use crate::eval::truth;
use crate::mesh::SemanticMesh;
use crate::recording::{BevMap, Recording};
use crate::segment::infer::{overlay, Segmenter};

/// Gap between panels, pixels (white).
const GAP: u32 = 4;

/// Panels side by side, in order, on white; all must have the height of the first.
pub fn hstack(panels: &[RgbImage]) -> Result<RgbImage, DemoError> {
    let h = panels.first().map_or(0, |p| p.height());
    let w: u32 = panels.iter().map(|p| p.width()).sum::<u32>()
        + GAP * (panels.len().saturating_sub(1) as u32);
    let mut out = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut x = 0;
    for p in panels {
        if p.height() != h {
            return Err(DemoError::Other(format!(
                "panels of different heights ({} and {h})",
                p.height()
            )));
        }
        out.copy_from(p, x, 0)
            .map_err(|e| DemoError::Other(format!("composing panels: {e}")))?;
        x += p.width() + GAP;
    }
    Ok(out)
}

/// Train ids as class colours (unknown black).
pub fn colourise(ids: &[u8], w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::new(w, h);
    for (px, &id) in img.pixels_mut().zip(ids) {
        px.0 = if id == UNKNOWN_ID {
            [0, 0, 0]
        } else {
            train_id_colour(id)
        };
    }
    img
}

fn read_rgb(path: &Path) -> Result<RgbImage, DemoError> {
    Ok(image::open(path)
        .map_err(|e| DemoError::file(path, format!("cannot read the picture: {e}")))?
        .to_rgb8())
}

/// Writes a PNG atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), DemoError> {
    crate::segment::infer::write_png(
        path,
        img.width() as usize,
        img.height() as usize,
        image::ExtendedColorType::Rgb8,
        img.as_raw(),
    )
    .map_err(|e| DemoError::file(path, e))
}

/// Camera | ground truth | one panel per model, for frame `i` of `rec`.
pub fn prediction_strip(
    rec: &Recording,
    models: &mut [Segmenter],
    i: usize,
) -> Result<RgbImage, DemoError> {
    let image = rec.image(i).map_err(|e| DemoError::Other(e.to_string()))?;
    let (w, h) = image.dimensions();
    let gt = truth::labels(rec, i).map_err(|e| DemoError::Other(e.to_string()))?;
    let mut panels = vec![image.clone(), colourise(gt.as_raw(), w, h)];
    for m in models.iter_mut() {
        let probs = m
            .predict(&[image.as_raw().as_slice()], w as usize, h as usize)
            .map_err(|e| DemoError::Other(e.to_string()))?;
        let Some(p) = probs.first() else {
            return Err(DemoError::Other(format!(
                "{}: no output for frame {i}",
                m.model_path.display()
            )));
        };
        panels.push(colourise(&p.argmax(), w, h));
    }
    hstack(&panels)
}

/// Camera | D0 overlay | D1 overlay | ground-truth overlay of frame `i` (the datasets'
/// overlays: `REC/annotation/{d0,d1}/overlays/{i:06}.png`).
pub fn label_strip(rec: &Recording, i: usize) -> Result<RgbImage, DemoError> {
    let image = rec.image(i).map_err(|e| DemoError::Other(e.to_string()))?;
    let gt = truth::labels(rec, i).map_err(|e| DemoError::Other(e.to_string()))?;
    let (w, h) = image.dimensions();
    let gt_overlay = RgbImage::from_raw(w, h, overlay(image.as_raw(), gt.as_raw()))
        .ok_or_else(|| DemoError::Other("ground-truth overlay size".into()))?;
    let d0 = read_rgb(&rec.root.join(format!("annotation/d0/overlays/{i:06}.png")))?;
    let d1 = read_rgb(&rec.root.join(format!("annotation/d1/overlays/{i:06}.png")))?;
    hstack(&[image, d0, d1, gt_overlay])
}

/// Ground-truth BEV | one panel per map, all on the ground-truth raster of `rec`, north up,
/// cut to what the maps observed (plus a margin), each panel at most `max_px` wide.
pub fn bev_strip(rec: &Recording, maps: &[BevMap], max_px: u32) -> Result<RgbImage, DemoError> {
    let gt = truth::bev(rec).map_err(|e| DemoError::Other(e.to_string()))?;
    let layers: Vec<Vec<u8>> = maps.iter().map(|m| on_raster_of(m, &gt)).collect();
    let refs: Vec<&[u8]> = layers.iter().map(Vec::as_slice).collect();
    let margin = (gt.width.max(gt.height) / 40).max(4);
    let bbox = observed_box(&refs, gt.width, gt.height, margin);
    let mut panels = vec![crop_and_scale(
        &colourise(&gt.cells, gt.width, gt.height),
        bbox,
        max_px,
    )];
    for ids in &layers {
        panels.push(crop_and_scale(
            &colourise(ids, gt.width, gt.height),
            bbox,
            max_px,
        ));
    }
    hstack(&panels)
}

/// Resamples `map` onto the raster of `gt` (unobserved / outside: 255).
fn on_raster_of(map: &BevMap, gt: &BevMap) -> Vec<u8> {
    let mut ids = Vec::with_capacity(gt.cells.len());
    for row in 0..gt.height {
        for col in 0..gt.width {
            let (x, y) = gt.cell_centre(col, row);
            ids.push(map.at(x, y).unwrap_or(255));
        }
    }
    ids
}

/// Frames that have both a D0 and a D1 overlay, ascending.
pub fn overlay_frames(rec: &Recording) -> Vec<usize> {
    let d1 = rec.root.join("annotation/d1/overlays");
    (0..rec.camera_times.len())
        .filter(|i| {
            d1.join(format!("{i:06}.png")).exists()
                && rec
                    .root
                    .join(format!("annotation/d0/overlays/{i:06}.png"))
                    .exists()
        })
        .collect()
}

/// `n` frame indices spread evenly over `0..count` (first and last included when n ≥ 2).
pub fn spread(count: usize, n: usize) -> Vec<usize> {
    if count == 0 || n == 0 {
        return Vec::new();
    }
    if n == 1 || count == 1 {
        return vec![count / 2];
    }
    let mut v: Vec<usize> = (0..n).map(|k| k * (count - 1) / (n - 1)).collect();
    v.dedup();
    v
}

/// The bounding box `(x, y, w, h)` of the cells that are not 255 in any of `layers`
/// (row-major rasters of `width` columns), grown by `margin` cells and clipped; the whole
/// raster if none is set.
pub fn observed_box(
    layers: &[&[u8]],
    width: u32,
    height: u32,
    margin: u32,
) -> (u32, u32, u32, u32) {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
    for layer in layers {
        for (k, &id) in layer.iter().enumerate() {
            if id != UNKNOWN_ID {
                let (x, y) = ((k as u32) % width.max(1), (k as u32) / width.max(1));
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    if x0 > x1 || y0 > y1 {
        return (0, 0, width, height);
    }
    let (x0, y0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
    let (x1, y1) = ((x1 + margin).min(width - 1), (y1 + margin).min(height - 1));
    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

/// `img` cut to `bbox` and scaled (nearest neighbour, classes stay crisp) so its longer
/// side is `side` pixels.
pub fn crop_and_scale(img: &RgbImage, bbox: (u32, u32, u32, u32), side: u32) -> RgbImage {
    let (x, y, w, h) = bbox;
    let cut = image::imageops::crop_imm(img, x, y, w, h).to_image();
    let k = f64::from(side) / f64::from(w.max(h).max(1));
    let (nw, nh) = (
        ((f64::from(w) * k).round() as u32).max(1),
        ((f64::from(h) * k).round() as u32).max(1),
    );
    image::imageops::resize(&cut, nw, nh, image::imageops::FilterType::Nearest)
}

/// Top-down shaded render of `mesh`, at most `max_side` pixels on the longer side.
pub fn render_mesh(mesh: &SemanticMesh, max_side: u32) -> RgbImage {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &mesh.positions {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    if mesh.positions.is_empty() || x1 <= x0 || y1 <= y0 {
        return RgbImage::from_pixel(16, 16, image::Rgb([255, 255, 255]));
    }
    let scale = f64::from(max_side.max(16)) / (x1 - x0).max(y1 - y0);
    let w = ((x1 - x0) * scale).ceil().max(1.0) as u32;
    let h = ((y1 - y0) * scale).ceil().max(1.0) as u32;
    let mut img = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut top = vec![f64::MIN; (w * h) as usize];
    // Light from the north-west, 45° up (world frame: x east, y north, z up).
    let light = {
        let l = [-1.0f64, 1.0, std::f64::consts::SQRT_2];
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        [l[0] / n, l[1] / n, l[2] / n]
    };
    let to_px = |p: &[f64; 3]| ((p[0] - x0) * scale, (y1 - p[1]) * scale);
    for face in &mesh.faces {
        let Some(v) = face
            .iter()
            .map(|&i| mesh.positions.get(i as usize))
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let (a, b, c) = (v[0], v[1], v[2]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len <= 0.0 {
            continue;
        }
        let sign = if n[2] < 0.0 { -1.0 } else { 1.0 };
        let shade =
            (sign * (n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / len).clamp(0.0, 1.0);
        let shade = 0.35 + 0.65 * shade;
        // Majority class of the three corners (first corner's on a three-way tie).
        let ids: Vec<u8> = face
            .iter()
            .map(|&i| mesh.class_of(i as usize).unwrap_or(UNKNOWN_ID))
            .collect();
        let id = if ids[1] == ids[2] { ids[1] } else { ids[0] };
        let base = if id == UNKNOWN_ID {
            [160, 160, 160]
        } else {
            train_id_colour(id)
        };
        let colour = base.map(|c| (f64::from(c) * shade).round().clamp(0.0, 255.0) as u8);
        let z = (a[2] + b[2] + c[2]) / 3.0;
        let (pa, pb, pc) = (to_px(a), to_px(b), to_px(c));
        let min_x = pa.0.min(pb.0).min(pc.0).floor().max(0.0) as u32;
        let max_x = (pa.0.max(pb.0).max(pc.0).ceil() as u32).min(w - 1);
        let min_y = pa.1.min(pb.1).min(pc.1).floor().max(0.0) as u32;
        let max_y = (pa.1.max(pb.1).max(pc.1).ceil() as u32).min(h - 1);
        let edge = |p: (f64, f64), q: (f64, f64), r: (f64, f64)| {
            (q.0 - p.0) * (r.1 - p.1) - (q.1 - p.1) * (r.0 - p.0)
        };
        let area = edge(pa, pb, pc);
        if area == 0.0 {
            continue;
        }
        for py in min_y..=max_y {
            for px in min_x..=max_x {
                let q = (f64::from(px) + 0.5, f64::from(py) + 0.5);
                let (w0, w1, w2) = (edge(pb, pc, q), edge(pc, pa, q), edge(pa, pb, q));
                let inside = if area > 0.0 {
                    w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0
                } else {
                    w0 <= 0.0 && w1 <= 0.0 && w2 <= 0.0
                };
                let k = (py * w + px) as usize;
                if inside && z > top[k] {
                    top[k] = z;
                    img.put_pixel(px, py, image::Rgb(colour));
                }
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observed_box_grows_and_clips() {
        let mut a = vec![UNKNOWN_ID; 10 * 8];
        a[3 * 10 + 4] = 1;
        let mut b = vec![UNKNOWN_ID; 10 * 8];
        b[5 * 10 + 6] = 2;
        assert_eq!(observed_box(&[&a, &b], 10, 8, 1), (3, 2, 5, 5));
        assert_eq!(observed_box(&[&a, &b], 10, 8, 9), (0, 0, 10, 8));
        let none = vec![UNKNOWN_ID; 80];
        assert_eq!(observed_box(&[&none], 10, 8, 1), (0, 0, 10, 8));
    }

    #[test]
    fn spread_covers_both_ends() {
        assert_eq!(spread(12, 3), vec![0, 5, 11]);
        assert_eq!(spread(5, 1), vec![2]);
        assert_eq!(spread(2, 5), vec![0, 1]);
        assert!(spread(0, 3).is_empty());
    }

    #[test]
    fn a_flat_square_renders_in_its_class_colour() {
        // Two triangles covering [0, 10]², all vertices Road: every pixel Road, shaded
        // by the flat normal (cos 45° toward the light).
        let mut p = [0.0f32; 4];
        p[1] = 1.0;
        let mesh = SemanticMesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [10.0, 0.0, 0.0],
                [10.0, 10.0, 0.0],
                [0.0, 10.0, 0.0],
            ],
            probabilities: vec![p; 4],
            faces: vec![[0, 1, 2], [0, 2, 3]],
        };
        let img = render_mesh(&mesh, 20);
        assert_eq!(img.dimensions(), (20, 20));
        let shade = 0.35 + 0.65 * std::f64::consts::FRAC_1_SQRT_2;
        let expect = train_id_colour(1).map(|c| (f64::from(c) * shade).round() as u8);
        for px in img.pixels() {
            assert_eq!(px.0, expect);
        }
    }

    #[test]
    fn hstack_puts_panels_side_by_side() {
        let a = RgbImage::from_pixel(3, 2, image::Rgb([1, 2, 3]));
        let b = RgbImage::from_pixel(5, 2, image::Rgb([9, 9, 9]));
        let s = hstack(&[a, b]).unwrap();
        assert_eq!(s.dimensions(), (3 + GAP + 5, 2));
        assert_eq!(s.get_pixel(0, 0).0, [1, 2, 3]);
        assert_eq!(s.get_pixel(3, 1).0, [255, 255, 255]);
        assert_eq!(s.get_pixel(3 + GAP, 0).0, [9, 9, 9]);
    }
}
