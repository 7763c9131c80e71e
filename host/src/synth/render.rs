//! The CPU camera. Per pixel: a ray from a precomputed lookup table of undistorted
//! directions (so lens distortion costs nothing), intersected with the ground analytically
//! (two planes and the curb faces, [`super::trace`]) and with the objects listed for the
//! pixel's 16×16 tile (objects are binned by their bounding box in normalised image
//! coordinates, so each pixel tests only what can cover it; nearest hit wins — a
//! z-buffer per pixel). Shading: Lambert sun + sky ambient, static shadows from a
//! per-run BEV shadow raster, distance haze, vignetting, exposure and sensor noise.
//! Outputs RGB, train-id labels, optical-z depth and instance ids.

use nalgebra::{Isometry3, Vector3};

use super::city::City;
use super::noise::{hash01, value_noise, Rng};
use super::scene::{Footprint, Object, V3};
use super::texture::{ground_albedo, object_albedo, Rgb};
use super::trace::{trace_ground, trace_objects};
use super::world::LightPreset;
use crate::recording::CameraIntrinsics;

const TILE: usize = 16;

/// Lighting of one run.
#[derive(Clone, Debug)]
pub struct Lighting {
    /// Unit vector towards the sun (world).
    pub sun: [f64; 3],
    pub sun_colour: Rgb,
    pub ambient: Rgb,
    pub sky_horizon: Rgb,
    pub sky_zenith: Rgb,
    pub exposure: f32,
    pub haze_m: f32,
    pub noise: f32,
    pub seed: u32,
}

impl Lighting {
    /// The light of one run under `preset`. Every preset draws the same random numbers in
    /// the same order, so a world's other random choices do not depend on its light.
    pub fn random(rng: &mut Rng, preset: LightPreset) -> Lighting {
        let mut elev = rng.range(18.0f64, 62.0).to_radians();
        let az = rng.range(0.0, std::f64::consts::TAU);
        let drawn_overcast = rng.chance(0.3);
        let warm = rng.range(-1.0, 1.0) as f32;
        let sun_draw = rng.f64();
        let amb_draw = rng.f64();
        let overcast = match preset {
            LightPreset::Varied => drawn_overcast,
            LightPreset::Overcast => true,
            LightPreset::Sunny | LightPreset::Dusk => false,
        };
        let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t) as f32;
        let (sun_k, amb_k) = if overcast {
            (lerp(0.15, 0.3, sun_draw), lerp(0.75, 0.95, amb_draw))
        } else {
            (lerp(0.75, 1.0, sun_draw), lerp(0.35, 0.5, amb_draw))
        };
        let mut light = Lighting {
            sun: [0.0; 3],
            sun_colour: [
                sun_k * (1.0 + 0.08 * warm),
                sun_k,
                sun_k * (1.0 - 0.1 * warm),
            ],
            ambient: [amb_k * 0.95, amb_k, amb_k * 1.08],
            sky_horizon: if overcast {
                [0.78, 0.79, 0.8]
            } else {
                [0.75, 0.82, 0.9]
            },
            sky_zenith: if overcast {
                [0.62, 0.64, 0.67]
            } else {
                [0.32, 0.5, 0.82]
            },
            exposure: rng.range(0.85, 1.25) as f32,
            haze_m: rng.range(250.0, 600.0) as f32,
            noise: rng.range(0.006, 0.02) as f32,
            seed: (rng.f64() * 4e9) as u32,
        };
        if preset == LightPreset::Dusk {
            // Sun 4-12 degrees up, orange; a dim blue sky; the camera's gain up, so more
            // sensor noise and a shorter haze.
            elev = (4.0 + 8.0 * sun_draw).to_radians();
            let k = lerp(0.55, 0.8, sun_draw);
            light.sun_colour = [k * 1.25, k * 0.78, k * 0.45];
            let a = lerp(0.26, 0.36, amb_draw);
            light.ambient = [a * 0.85, a * 0.9, a * 1.2];
            light.sky_horizon = [0.62, 0.42, 0.32];
            light.sky_zenith = [0.12, 0.16, 0.3];
            light.exposure *= 1.8;
            light.noise = light.noise * 1.5 + 0.01;
            light.haze_m *= 0.6;
        }
        light.sun = [elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin()];
        light
    }
}

/// A soft shadow mask over the city, for the static objects and one sun direction.
pub struct ShadowMap {
    x0: f64,
    y0: f64,
    cell: f64,
    w: usize,
    h: usize,
    mask: Vec<u8>,
}

fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

impl ShadowMap {
    pub fn build(city: &City, objects: &[Object], light: &Lighting) -> ShadowMap {
        let cell = 0.1;
        let b = city.bounds;
        let w = ((b.x1 - b.x0) / cell).ceil() as usize + 1;
        let h = ((b.y1 - b.y0) / cell).ceil() as usize + 1;
        let mut mask = vec![0u8; w * h];
        let s = light.sun;
        let (ox, oy) = (-s[0] / s[2].max(0.05), -s[1] / s[2].max(0.05));
        for obj in objects {
            let Footprint {
                ring,
                z0,
                z1,
                floating,
            } = obj.shape.footprint();
            let mut pts = Vec::with_capacity(ring.len() * 2);
            for &(x, y) in &ring {
                let hb = if floating { z0 } else { 0.0 };
                pts.push((x + ox * hb, y + oy * hb));
                pts.push((x + ox * z1, y + oy * z1));
            }
            let hull = convex_hull(pts);
            if hull.len() < 3 {
                continue;
            }
            let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for &(x, y) in &hull {
                minx = minx.min(x);
                miny = miny.min(y);
                maxx = maxx.max(x);
                maxy = maxy.max(y);
            }
            let c0 = (((minx - b.x0) / cell).floor().max(0.0) as usize).min(w);
            let c1 = (((maxx - b.x0) / cell).ceil().max(0.0) as usize).min(w);
            let r0 = (((miny - b.y0) / cell).floor().max(0.0) as usize).min(h);
            let r1 = (((maxy - b.y0) / cell).ceil().max(0.0) as usize).min(h);
            let shade = if matches!(obj.material, super::scene::Material::Foliage { .. }) {
                170u8
            } else {
                255u8
            };
            for r in r0..r1 {
                let y = b.y0 + (r as f64 + 0.5) * cell;
                for c in c0..c1 {
                    let x = b.x0 + (c as f64 + 0.5) * cell;
                    let inside = hull
                        .iter()
                        .zip(hull.iter().cycle().skip(1))
                        .all(|(a, bb)| (bb.0 - a.0) * (y - a.1) - (bb.1 - a.1) * (x - a.0) >= 0.0);
                    if inside {
                        if let Some(m) = mask.get_mut(r * w + c) {
                            *m = (*m).max(shade);
                        }
                    }
                }
            }
        }
        ShadowMap {
            x0: b.x0,
            y0: b.y0,
            cell,
            w,
            h,
            mask,
        }
    }

    /// Shadow amount in [0, 1] at (x, y), bilinear.
    pub fn at(&self, x: f64, y: f64) -> f32 {
        let fx = (x - self.x0) / self.cell - 0.5;
        let fy = (y - self.y0) / self.cell - 0.5;
        if !(fx >= 0.0 && fy >= 0.0) {
            return 0.0;
        }
        let (c, r) = (fx.floor() as usize, fy.floor() as usize);
        if c + 1 >= self.w || r + 1 >= self.h {
            return 0.0;
        }
        let (tx, ty) = ((fx - c as f64) as f32, (fy - r as f64) as f32);
        let g = |cc: usize, rr: usize| {
            self.mask.get(rr * self.w + cc).copied().unwrap_or(0) as f32 / 255.0
        };
        let a = g(c, r) + (g(c + 1, r) - g(c, r)) * tx;
        let bb = g(c, r + 1) + (g(c + 1, r + 1) - g(c, r + 1)) * tx;
        a + (bb - a) * ty
    }
}

/// Per-resolution camera set-up: the undistorted direction of every pixel and each tile's
/// bounds in normalised coordinates.
pub struct CameraModel {
    pub intr: CameraIntrinsics,
    dirs: Vec<(f32, f32)>,
    tiles_x: usize,
    tiles_y: usize,
    tile_bounds: Vec<[f32; 4]>,
}

impl CameraModel {
    pub fn new(intr: &CameraIntrinsics) -> CameraModel {
        let (w, h) = (intr.width as usize, intr.height as usize);
        let dirs: Vec<(f32, f32)> = intr
            .unproject_all_pixels()
            .map(|(x, y)| (x as f32, y as f32))
            .collect();
        let tiles_x = w.div_ceil(TILE);
        let tiles_y = h.div_ceil(TILE);
        let mut tile_bounds = Vec::with_capacity(tiles_x * tiles_y);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
                for v in ty * TILE..((ty + 1) * TILE).min(h) {
                    for u in tx * TILE..((tx + 1) * TILE).min(w) {
                        if let Some(&(x, y)) = dirs.get(v * w + u) {
                            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
                        }
                    }
                }
                // Half a pixel of margin for rays between pixel centres.
                let m = 1.0 / intr.fx as f32;
                tile_bounds.push([b[0] - m, b[1] - m, b[2] + m, b[3] + m]);
            }
        }
        CameraModel {
            intr: intr.clone(),
            dirs,
            tiles_x,
            tiles_y,
            tile_bounds,
        }
    }
}

/// One rendered frame.
pub struct Frame {
    pub rgb: Vec<u8>,
    pub labels: Vec<u8>,
    pub depth: Vec<f32>,
    pub instance: Vec<u32>,
}

/// Renders `objects` and the city ground from `world_from_camera` (optical frame).
pub fn render(
    city: &City,
    model: &CameraModel,
    objects: &[Object],
    shadows: &ShadowMap,
    light: &Lighting,
    world_from_camera: &Isometry3<f64>,
    max_range: f32,
    frame_seed: u32,
) -> Frame {
    let (w, h) = (model.intr.width as usize, model.intr.height as usize);
    let rot = world_from_camera.rotation.to_rotation_matrix();
    let rm = rot.matrix();
    let o64 = world_from_camera.translation.vector;
    let camera_from_world = world_from_camera.inverse();
    // Bin objects into tiles.
    let mut tile_lists: Vec<Vec<u32>> = vec![Vec::new(); model.tiles_x * model.tiles_y];
    for (k, obj) in objects.iter().enumerate() {
        let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        let mut behind = 0;
        let mut straddle = false;
        for c in obj.corners() {
            let p = camera_from_world * nalgebra::Point3::new(c.x as f64, c.y as f64, c.z as f64);
            if p.z < 0.05 {
                behind += 1;
                straddle = true;
                continue;
            }
            let (x, y) = ((p.x / p.z) as f32, (p.y / p.z) as f32);
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
        if behind == 8 {
            continue;
        }
        if straddle {
            b = [f32::MIN, f32::MIN, f32::MAX, f32::MAX];
        }
        for (t, tb) in model.tile_bounds.iter().enumerate() {
            if b[0] <= tb[2] && b[2] >= tb[0] && b[1] <= tb[3] && b[3] >= tb[1] {
                if let Some(l) = tile_lists.get_mut(t) {
                    l.push(k as u32);
                }
            }
        }
    }
    let mut frame = Frame {
        rgb: vec![0; w * h * 3],
        labels: vec![255; w * h],
        depth: vec![0.0; w * h],
        instance: vec![0; w * h],
    };
    let o = V3::new(o64.x as f32, o64.y as f32, o64.z as f32);
    let o3 = [o64.x, o64.y, o64.z];
    let sun = light.sun;
    let sun_v = V3::new(sun[0] as f32, sun[1] as f32, sun[2] as f32);
    let fx = model.intr.fx as f32;
    let (cx, cy) = (model.intr.cx as f32, model.intr.cy as f32);
    let diag2 = cx * cx + cy * cy;
    for v in 0..h {
        for u in 0..w {
            let idx = v * w + u;
            let Some(&(xn, yn)) = model.dirs.get(idx) else {
                continue;
            };
            let dc = Vector3::new(xn as f64, yn as f64, 1.0);
            let dw = rm * dc;
            let d = V3::new(dw.x as f32, dw.y as f32, dw.z as f32);
            let dlen = d.norm();
            let tile = (v / TILE) * model.tiles_x + u / TILE;
            let ground = trace_ground(city, o3, [dw.x, dw.y, dw.z], max_range as f64);
            let t_ground = ground.map_or(max_range, |g| g.t as f32);
            let obj_hit = tile_lists
                .get(tile)
                .and_then(|l| trace_objects(objects, l, &o, &d, t_ground));
            let (colour, label, depth, inst): (Rgb, u8, f32, u32) =
                if let Some((hit, obj)) = obj_hit {
                    let fp = hit.t * dlen / fx;
                    let alb = object_albedo(obj, &hit, fp);
                    let n = hit.normal;
                    let ndl = n.dot(&sun_v).max(0.0);
                    let sky = 0.75 + 0.25 * n.z;
                    let lit = [
                        alb[0] * (light.ambient[0] * sky + light.sun_colour[0] * ndl),
                        alb[1] * (light.ambient[1] * sky + light.sun_colour[1] * ndl),
                        alb[2] * (light.ambient[2] * sky + light.sun_colour[2] * ndl),
                    ];
                    (lit, 0, hit.t, obj.instance)
                } else if let Some(g) = ground {
                    let t = g.t as f32;
                    let fp = t * dlen / fx / (d.z.abs() / dlen).max(0.05);
                    let alb = ground_albedo(city, &g.ground, g.x, g.y, fp, g.face.is_some());
                    let ndl = match g.face {
                        Some((nx, ny)) => (nx as f32 * sun_v.x + ny as f32 * sun_v.y).max(0.0),
                        None => sun_v.z * (1.0 - shadows.at(g.x, g.y)),
                    };
                    let lit = [
                        alb[0] * (light.ambient[0] + light.sun_colour[0] * ndl),
                        alb[1] * (light.ambient[1] + light.sun_colour[1] * ndl),
                        alb[2] * (light.ambient[2] + light.sun_colour[2] * ndl),
                    ];
                    (lit, g.ground.train_id(), t, 0)
                } else {
                    let el = (d.z / dlen).clamp(-1.0, 1.0);
                    let k = el.max(0.0).sqrt();
                    let base = [
                        light.sky_horizon[0] + (light.sky_zenith[0] - light.sky_horizon[0]) * k,
                        light.sky_horizon[1] + (light.sky_zenith[1] - light.sky_horizon[1]) * k,
                        light.sky_horizon[2] + (light.sky_zenith[2] - light.sky_horizon[2]) * k,
                    ];
                    let cl = if d.z > 0.0 {
                        let (px, py) = (d.x / d.z, d.y / d.z);
                        value_noise(px * 1.5, py * 1.5, light.seed) * 0.6
                            + value_noise(px * 4.0, py * 4.0, light.seed ^ 1) * 0.4
                    } else {
                        0.0
                    };
                    let cloud = ((cl - 0.45) * 2.5).clamp(0.0, 1.0);
                    let c = [
                        base[0] + (0.92 - base[0]) * cloud,
                        base[1] + (0.92 - base[1]) * cloud,
                        base[2] + (0.93 - base[2]) * cloud,
                    ];
                    ([c[0] * 1.25, c[1] * 1.25, c[2] * 1.25], 255, 0.0, 0)
                };
            let haze = if depth > 0.0 {
                1.0 - (-(depth * dlen) / light.haze_m).exp()
            } else {
                0.0
            };
            let (du, dv) = (u as f32 - cx, v as f32 - cy);
            let vig = 1.0 - 0.22 * (du * du + dv * dv) / diag2;
            let n = (hash01(idx as i32, 17, frame_seed)
                + hash01(idx as i32, 29, frame_seed)
                + hash01(idx as i32, 43, frame_seed)
                - 1.5)
                * 2.0
                * light.noise;
            let e = light.exposure * vig;
            for ch in 0..3 {
                let hz = light.sky_horizon.get(ch).copied().unwrap_or(0.8);
                let c = colour.get(ch).copied().unwrap_or(0.0);
                let c = (c + (hz - c) * haze) * e + n;
                if let Some(px) = frame.rgb.get_mut(idx * 3 + ch) {
                    *px = (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                }
            }
            if let Some(l) = frame.labels.get_mut(idx) {
                *l = label;
            }
            if let Some(z) = frame.depth.get_mut(idx) {
                *z = depth;
            }
            if let Some(i) = frame.instance.get_mut(idx) {
                *i = inst;
            }
        }
    }
    frame
}

/// Pixels covered by `obj` alone inside `rect` (u0, v0, u1, v1): the unoccluded silhouette,
/// for the visibility ratio of ground-truth boxes.
pub fn silhouette_pixels(
    model: &CameraModel,
    objs: &[&Object],
    world_from_camera: &Isometry3<f64>,
    rect: (usize, usize, usize, usize),
) -> usize {
    let w = model.intr.width as usize;
    let rm = world_from_camera.rotation.to_rotation_matrix();
    let o64 = world_from_camera.translation.vector;
    let o = V3::new(o64.x as f32, o64.y as f32, o64.z as f32);
    let mut n = 0;
    for v in rect.1..rect.3 {
        for u in rect.0..rect.2 {
            let Some(&(xn, yn)) = model.dirs.get(v * w + u) else {
                continue;
            };
            let dw = rm.matrix() * Vector3::new(xn as f64, yn as f64, 1.0);
            let d = V3::new(dw.x as f32, dw.y as f32, dw.z as f32);
            if objs
                .iter()
                .any(|obj| obj.intersect(&o, &d, 1e-3, f32::MAX).is_some())
            {
                n += 1;
            }
        }
    }
    n
}
