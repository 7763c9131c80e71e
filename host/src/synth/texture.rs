//! Procedural surface appearance: asphalt with grain, blotches, repair patches and tyre
//! polish; lane markings, stop lines, zebra stripes and signal-crossing borders with worn
//! paint; paving stones with joints and per-stone variation; curb granite; facades with
//! floors and windows; foliage, clothes, car paint. All are functions of the world
//! position (and the pixel footprint, for level of detail), so every frame of a run sees
//! the same street.

use super::city::{Axis, City, CrossingKind, Ground, Paving, Road, CURB_W};
use super::noise::{fbm, hash01, value_noise};
use super::scene::{Hit, Material, Object};

pub type Rgb = [f32; 3];

fn scale(c: Rgb, k: f32) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

const PAINT: Rgb = [0.86, 0.86, 0.83];

fn asphalt(road: &Road, x: f32, y: f32, fp: f32) -> Rgb {
    let s = road.seed;
    let g = road.grey;
    let grain = fbm(x, y, 0.5, 4, fp, s) - 0.5;
    let blotch = fbm(x, y, 7.0, 2, fp, s ^ 0x55) - 0.5;
    let patch = value_noise(x / 11.0, y / 11.0, s ^ 0x77);
    let mut k = 1.0 + grain * 0.35 + blotch * (0.25 + 0.2 * road.wear);
    if patch > 0.74 - 0.06 * road.wear {
        k *= 0.82;
    }
    let tint = road.tint * 0.025;
    scale([g * (1.0 + tint), g, g * (1.0 - tint)], k)
}

/// Paint wear: 1 = fresh, 0 = gone.
fn wear(x: f32, y: f32, fp: f32, seed: u32, amount: f32) -> f32 {
    let n = fbm(x, y, 0.6, 3, fp, seed ^ 0xBEEF);
    ((n - amount * 0.6) * 4.0).clamp(0.25, 1.0)
}

/// Paint coverage of a line of half-width `hw` at offset `d`, antialiased by footprint.
fn line(d: f32, hw: f32, fp: f32) -> f32 {
    let e = (fp * 0.5).max(0.005);
    ((hw - d.abs()) / e * 0.5 + 0.5).clamp(0.0, 1.0)
}

fn dashes(a: f32, on: f32, period: f32, fp: f32) -> f32 {
    let f = a.rem_euclid(period);
    let e = (fp / period).max(1e-3);
    let cov = ((on - f) / (e * period) * 0.5 + 0.5).clamp(0.0, 1.0)
        * ((f) / (e * period) * 2.0).clamp(0.0, 1.0);
    if fp > period * 0.5 {
        on / period
    } else {
        cov
    }
}

fn road_colour(city: &City, road_idx: usize, x: f64, y: f64, fp: f32) -> Rgb {
    let Some(road) = city.roads.get(road_idx) else {
        return [0.3, 0.3, 0.3];
    };
    let (xf, yf) = (x as f32, y as f32);
    let mut c = asphalt(road, xf, yf, fp);
    let (cross, along) = match road.axis {
        Axis::Y => ((x - road.centre) as f32, yf),
        Axis::X => ((y - road.centre) as f32, xf),
    };
    // Tyre polish in the wheel tracks.
    let lane_w = road.lane_w as f32;
    let in_lane = (cross.abs() / lane_w).fract();
    let track = line(
        (in_lane - 0.25).abs().min((in_lane - 0.75).abs()) * lane_w,
        0.35,
        fp.max(0.3),
    );
    if (cross.abs()) < road.lanes_per_dir as f32 * lane_w {
        c = scale(c, 1.0 - 0.06 * track);
    }
    // No markings across the approach to a crossing, stop lines before signalled ones.
    let mut paint = 0.0f32;
    let mut suppress = false;
    for &k in &road.crossings {
        if let Some(cr) = city.crossings.get(k) {
            let (lo, hi) = match road.axis {
                Axis::Y => (cr.rect.y0 as f32, cr.rect.y1 as f32),
                Axis::X => (cr.rect.x0 as f32, cr.rect.x1 as f32),
            };
            if along > lo - 2.0 && along < hi + 2.0 {
                suppress = true;
            }
            if cr.kind == CrossingKind::Signal && road.parking_w <= 0.0 {
                let d = (along - (lo - 1.2)).abs().min((along - (hi + 1.2)).abs());
                paint = paint.max(line(d, 0.2, fp));
            }
        }
    }
    if !suppress {
        let lanes = road.lanes_per_dir as f32;
        if lanes <= 1.0 {
            paint = paint.max(line(cross, 0.06, fp) * dashes(along, 3.0, 9.0, fp));
        } else {
            paint = paint.max(line(cross.abs() - 0.1, 0.06, fp));
            paint = paint.max(line(cross.abs() - lane_w, 0.06, fp) * dashes(along, 3.0, 9.0, fp));
        }
        if road.parking_w > 0.0 {
            paint = paint
                .max(line(cross.abs() - lanes * lane_w, 0.06, fp) * dashes(along, 1.0, 2.0, fp));
        } else {
            paint = paint.max(line(
                cross.abs() - (road.half_width as f32 - 0.35),
                0.06,
                fp,
            ));
        }
    }
    let w = wear(xf, yf, fp, road.seed, road.wear);
    mix(c, PAINT, paint * w)
}

fn crossing_colour(city: &City, k: usize, x: f64, y: f64, fp: f32) -> Rgb {
    let Some(cr) = city.crossings.get(k) else {
        return [0.3, 0.3, 0.3];
    };
    let Some(road) = city.roads.get(cr.road) else {
        return [0.3, 0.3, 0.3];
    };
    let (xf, yf) = (x as f32, y as f32);
    let c = asphalt(road, xf, yf, fp);
    // `across`: coordinate across the road (walking direction); `along`: along the road.
    let on_x = (xf, cr.rect.x0 as f32, cr.rect.x1 as f32);
    let on_y = (yf, cr.rect.y0 as f32, cr.rect.y1 as f32);
    let ((across, lo, hi), (along, alo, ahi)) = match cr.road_axis {
        Axis::Y => (on_x, on_y),
        Axis::X => (on_y, on_x),
    };
    let paint = match cr.kind {
        CrossingKind::Zebra => {
            let inside = line(across - 0.5 * (lo + hi), 0.5 * (hi - lo) - 0.4, fp);
            let u = across - lo - 0.4;
            let stripe = if fp > 0.5 {
                0.5
            } else {
                line((u.rem_euclid(1.0)) - 0.25, 0.25, fp)
            };
            let ends = line(along - 0.5 * (alo + ahi), 0.5 * (ahi - alo) - 0.15, fp);
            inside * stripe * ends
        }
        CrossingKind::Signal => {
            let d = (along - alo - 0.2).abs().min((along - ahi + 0.2).abs());
            line(d, 0.12, fp) * dashes(across, 0.5, 1.0, fp)
        }
    };
    let w = wear(xf, yf, fp, road.seed ^ 0x1234, road.wear);
    mix(c, PAINT, paint * w)
}

fn paving(p: &Paving, x: f32, y: f32, fp: f32) -> Rgb {
    let base = p.colour;
    let grain = fbm(x, y, 0.3, 3, fp, p.seed) - 0.5;
    if p.stone[0] <= 0.0 {
        let blotch = fbm(x, y, 5.0, 2, fp, p.seed ^ 9) - 0.5;
        return scale(base, 1.0 + grain * 0.35 + blotch * 0.3);
    }
    let (sx, sy) = (p.stone[0], p.stone[1]);
    let row = (y / sy).floor();
    let shift = if p.staggered && (row as i32).rem_euclid(2) == 1 {
        0.5 * sx
    } else {
        0.0
    };
    let col = ((x + shift) / sx).floor();
    let fx = (x + shift) / sx - col;
    let fy = y / sy - row;
    let jw = 0.008f32;
    let dx = fx.min(1.0 - fx) * sx;
    let dy = fy.min(1.0 - fy) * sy;
    let joint_frac = (2.0 * jw / sx + 2.0 * jw / sy).min(0.8);
    let joint_col = scale(base, p.joint);
    let stone_k = 1.0 + p.variation * (hash01(col as i32, row as i32, p.seed) - 0.5) * 2.0;
    let stone = scale(base, stone_k * (1.0 + grain * 0.25));
    // Level of detail: far away, stones and joints blend into their mean.
    let lod = ((fp / sx.min(sy)) * 2.0 - 0.5).clamp(0.0, 1.0);
    let e = fp.max(0.002);
    let j = (((jw - dx.min(dy)) / e) * 0.5 + 0.5).clamp(0.0, 1.0);
    let near = mix(stone, joint_col, j);
    let far = mix(scale(base, 1.0 + grain * 0.25), joint_col, joint_frac);
    mix(near, far, lod)
}

/// Albedo of the ground at (x, y) seen with a pixel footprint of `fp` metres.
pub fn ground_albedo(city: &City, g: &Ground, x: f64, y: f64, fp: f32, face: bool) -> Rgb {
    let (xf, yf) = (x as f32, y as f32);
    match *g {
        Ground::Road {
            road: Some(r),
            cross_road: None,
        } => road_colour(city, r, x, y, fp),
        Ground::Road { road, cross_road } => {
            let r = road.or(cross_road).unwrap_or(0);
            city.roads
                .get(r)
                .map_or([0.3, 0.3, 0.3], |rd| asphalt(rd, xf, yf, fp))
        }
        Ground::Crossing { crossing } => crossing_colour(city, crossing, x, y, fp),
        Ground::Sidewalk { block } => city
            .blocks
            .get(block)
            .map_or([0.5, 0.5, 0.5], |b| paving(&b.sidewalk, xf, yf, fp)),
        Ground::Plaza { block } => city
            .blocks
            .get(block)
            .map_or([0.5, 0.5, 0.5], |b| paving(&b.plaza, xf, yf, fp)),
        Ground::Curb { .. } => {
            let n = fbm(xf, yf, 0.08, 3, fp, 0xC0B) - 0.5;
            let seam = if fp < 0.2 {
                line((xf + yf).rem_euclid(1.0) - 0.5, 0.005, fp)
            } else {
                0.0
            };
            let k = if face { 0.8 } else { 1.0 };
            let _ = CURB_W;
            scale(
                mix([0.62, 0.62, 0.6], [0.3, 0.3, 0.3], seam),
                k * (1.0 + n * 0.3),
            )
        }
        Ground::Yard { .. } => {
            let n = fbm(xf, yf, 0.4, 3, fp, 0x9A) - 0.5;
            let m = value_noise(xf / 3.0, yf / 3.0, 0x9B);
            scale(
                mix([0.45, 0.40, 0.32], [0.30, 0.38, 0.22], m),
                1.0 + n * 0.4,
            )
        }
    }
}

/// Ground reflectivity for the LiDAR.
pub fn ground_reflectivity(city: &City, g: &Ground, x: f64, y: f64) -> f32 {
    let c = ground_albedo(city, g, x, y, 0.05, false);
    0.05 + 0.6 * (c[0] + c[1] + c[2]) / 3.0
}

/// Albedo of an object at a hit, seen with footprint `fp`.
pub fn object_albedo(obj: &Object, hit: &Hit, fp: f32) -> Rgb {
    let l = hit.local;
    match obj.material {
        Material::Facade {
            colour,
            window,
            floor_h,
            bay_w,
            win_frac,
            seed,
        } => {
            if hit.normal.z > 0.5 {
                return [0.35, 0.33, 0.32];
            }
            let u = if hit.normal.x.abs() > 0.5 { l.y } else { l.x };
            let v = l.z - obj.lo.z;
            let floor = (v / floor_h).floor();
            let fv = v / floor_h - floor;
            let bay = (u / bay_w).floor();
            let fu = u / bay_w - bay;
            let grain = 1.0 + 0.1 * (value_noise(u * 2.0, v * 2.0, seed) - 0.5);
            let wall = scale(colour, grain);
            let (v0, v1, w) = if floor < 1.0 {
                (0.12, 0.8, win_frac.max(0.7))
            } else {
                (0.3, 0.78, win_frac)
            };
            let win_cov = line(fu - 0.5, 0.5 * w, fp / bay_w)
                * line(fv - 0.5 * (v0 + v1), 0.5 * (v1 - v0), fp / floor_h);
            let lit = hash01(bay as i32, floor as i32, seed);
            let glass = scale(window, 0.7 + 0.6 * lit + 0.3 * fv);
            // Cornice line at every floor.
            let cornice = line(fv, 0.03, fp / floor_h) * 0.15;
            if fp > bay_w * 0.5 {
                return mix(wall, glass, 0.5 * w * 0.5);
            }
            scale(mix(wall, glass, win_cov), 1.0 - cornice)
        }
        Material::Wall { colour, seed } => {
            let n = fbm(l.x + l.y, l.z, 0.5, 3, fp, seed) - 0.5;
            scale(colour, 1.0 + 0.3 * n)
        }
        Material::Metal { colour } => colour,
        Material::Bark => [0.3, 0.22, 0.15],
        Material::Foliage { colour, seed } => {
            let n = value_noise(l.x * 2.5 + l.z * 1.7, l.y * 2.5 - l.z * 1.3, seed);
            scale(colour, 0.6 + 0.8 * n)
        }
        Material::Wood => [0.45, 0.32, 0.2],
        Material::CarPaint { colour } => colour,
        Material::Glass => [0.08, 0.1, 0.13],
        Material::Clothes {
            top,
            bottom,
            split_z,
        } => {
            if l.z > split_z {
                top
            } else {
                bottom
            }
        }
        Material::Skin { colour } => colour,
        Material::Planter => [0.5, 0.48, 0.45],
    }
}
