//! Static scenery placed on the city layout: buildings with facades, walls, street trees,
//! lamp posts, benches, signal poles at signalled crossings, crossing signs at zebras,
//! plaza planters. Parked cars are agents (they have ground-truth tracks).

use super::city::{BlockKind, City, CrossingKind, Rect};
use super::noise::Rng;
use super::scene::{Material, Object, Shape};
use super::world::FacadePalette;

/// `mixed`: sandstone, ochre, brick, grey, white render, sage, terracotta, dark, lilac.
const FACADE_COLOURS: [[f32; 3]; 9] = [
    [0.78, 0.74, 0.66],
    [0.70, 0.62, 0.48],
    [0.62, 0.36, 0.28],
    [0.55, 0.55, 0.56],
    [0.82, 0.80, 0.76],
    [0.66, 0.70, 0.62],
    [0.74, 0.56, 0.40],
    [0.42, 0.40, 0.40],
    [0.70, 0.66, 0.72],
];

/// `brick`: red, brown and dark clinker, with a few sandstone fronts.
const BRICK_COLOURS: [[f32; 3]; 6] = [
    [0.58, 0.30, 0.24],
    [0.50, 0.28, 0.22],
    [0.64, 0.40, 0.30],
    [0.40, 0.26, 0.22],
    [0.72, 0.62, 0.50],
    [0.55, 0.36, 0.32],
];

/// `pale`: white and light grey render, cream.
const PALE_COLOURS: [[f32; 3]; 5] = [
    [0.86, 0.85, 0.82],
    [0.80, 0.80, 0.80],
    [0.88, 0.84, 0.74],
    [0.74, 0.76, 0.78],
    [0.90, 0.88, 0.86],
];

fn jitter(rng: &mut Rng, c: [f32; 3], s: f64) -> [f32; 3] {
    let k = rng.range(1.0 - s, 1.0 + s) as f32;
    [
        (c[0] * k).min(1.0),
        (c[1] * k).min(1.0),
        (c[2] * k).min(1.0),
    ]
}

fn facade(rng: &mut Rng, palette: FacadePalette) -> Material {
    let colours: &[[f32; 3]] = match palette {
        FacadePalette::Mixed => &FACADE_COLOURS,
        FacadePalette::Brick => &BRICK_COLOURS,
        FacadePalette::Pale => &PALE_COLOURS,
    };
    let colour = *rng.pick(colours).unwrap_or(&[0.7, 0.7, 0.7]);
    Material::Facade {
        colour: jitter(rng, colour, 0.12),
        window: jitter(rng, [0.16, 0.19, 0.24], 0.3),
        floor_h: rng.range(2.9, 3.6) as f32,
        bay_w: rng.range(2.2, 3.6) as f32,
        win_frac: rng.range(0.35, 0.65) as f32,
        seed: (rng.f64() * 4e9) as u32,
    }
}

/// A side of a block rectangle facing a road: the line x = c (Axis::Y side) or y = c.
struct Side {
    vertical: bool,
    c: f64,
    from: f64,
    to: f64,
    /// +1 if the block interior lies towards increasing coordinate.
    inward: f64,
}

fn road_sides(city: &City, outer: &Rect, i: i32, j: i32) -> Vec<Side> {
    let (nx, ny) = (city.cfg.blocks_x as i32, city.cfg.blocks_y as i32);
    let mut s = Vec::new();
    if i >= 0 {
        s.push(Side {
            vertical: true,
            c: outer.x0,
            from: outer.y0,
            to: outer.y1,
            inward: 1.0,
        });
    }
    if i < nx {
        s.push(Side {
            vertical: true,
            c: outer.x1,
            from: outer.y0,
            to: outer.y1,
            inward: -1.0,
        });
    }
    if j >= 0 {
        s.push(Side {
            vertical: false,
            c: outer.y0,
            from: outer.x0,
            to: outer.x1,
            inward: 1.0,
        });
    }
    if j < ny {
        s.push(Side {
            vertical: false,
            c: outer.y1,
            from: outer.x0,
            to: outer.x1,
            inward: -1.0,
        });
    }
    s
}

fn pt(side: &Side, along: f64, inset: f64) -> (f32, f32) {
    if side.vertical {
        ((side.c + side.inward * inset) as f32, along as f32)
    } else {
        (along as f32, (side.c + side.inward * inset) as f32)
    }
}

fn tree(rng: &mut Rng, x: f32, y: f32, z: f32, out: &mut Vec<Object>) {
    let h = rng.range(2.2, 3.2) as f32;
    let r = rng.range(1.3, 2.3) as f32;
    out.push(Object::new(
        Shape::Cylinder {
            cx: x,
            cy: y,
            r: rng.range(0.11, 0.18) as f32,
            z0: z,
            z1: z + h + r * 0.5,
        },
        Material::Bark,
        0,
    ));
    let green = jitter(rng, [0.22, 0.36, 0.16], 0.25);
    out.push(Object::new(
        Shape::Sphere {
            cx: x,
            cy: y,
            cz: z + h + r * 0.8,
            r,
        },
        Material::Foliage {
            colour: green,
            seed: (rng.f64() * 4e9) as u32,
        },
        0,
    ));
}

fn lamp(x: f32, y: f32, z: f32, out: &mut Vec<Object>) {
    let lamp = Pole {
        radius: 0.07,
        top: 5.5,
        head_half: 0.25,
        head: [5.5, 5.8],
        pole_colour: [0.30, 0.31, 0.33],
        head_colour: [0.25, 0.25, 0.27],
    };
    lamp.place(x, y, z, out);
}

/// A metal pole standing at (x, y) from `z` up to `z + top`, with a square head of half width
/// `head_half` between `z + head[0]` and `z + head[1]`: street lamps and crossing signs.
struct Pole {
    radius: f32,
    top: f32,
    head_half: f32,
    head: [f32; 2],
    pole_colour: [f32; 3],
    head_colour: [f32; 3],
}

impl Pole {
    fn place(&self, x: f32, y: f32, z: f32, out: &mut Vec<Object>) {
        out.push(Object::new(
            Shape::Cylinder {
                cx: x,
                cy: y,
                r: self.radius,
                z0: z,
                z1: z + self.top,
            },
            Material::Metal {
                colour: self.pole_colour,
            },
            0,
        ));
        out.push(Object::aabox(
            x - self.head_half,
            y - self.head_half,
            x + self.head_half,
            y + self.head_half,
            z + self.head[0],
            z + self.head[1],
            Material::Metal {
                colour: self.head_colour,
            },
            0,
        ));
    }
}

fn bench(side: &Side, along: f64, inset: f64, z: f32, out: &mut Vec<Object>) {
    let (x, y) = pt(side, along, inset);
    let (hx, hy) = if side.vertical {
        (0.25, 0.8)
    } else {
        (0.8, 0.25)
    };
    out.push(Object::aabox(
        x - hx,
        y - hy,
        x + hx,
        y + hy,
        z + 0.05,
        z + 0.48,
        Material::Wood,
        0,
    ));
}

/// Builds the static scenery of a city.
pub fn generate(city: &City, seed: u64) -> Vec<Object> {
    let mut rng = Rng::new(super::noise::mix(&[seed, 0x5CE4E]));
    let mut out = Vec::new();
    let zc = city.curb_h as f32;
    let cfg = &city.cfg;

    // Crossing ends along each road edge, to keep furniture out of pedestrians' way.
    let crossing_spans: Vec<(bool, f64, f64)> = city
        .crossings
        .iter()
        .map(|c| match c.road_axis {
            super::city::Axis::Y => (false, c.rect.y0 - 1.5, c.rect.y1 + 1.5),
            super::city::Axis::X => (true, c.rect.x0 - 1.5, c.rect.x1 + 1.5),
        })
        .collect();

    for b in &city.blocks {
        let sides = road_sides(city, &b.outer, b.i, b.j);
        // Street furniture along every road-facing sidewalk.
        for side in &sides {
            let len = side.to - side.from;
            let mut along = side.from + 3.0 + rng.range(0.0, 4.0);
            while along < side.to - 3.0 {
                // Crossing spans are stored as (is_x_span, lo, hi) of the crossed road edge:
                // a side running along x meets crossings of vertical roads only at its ends,
                // so only spans measured along this side's direction matter.
                let blocked = crossing_spans
                    .iter()
                    .any(|&(x_span, lo, hi)| x_span != side.vertical && along > lo && along < hi);
                if !blocked {
                    let roll = rng.f64()
                        * (cfg.trees_per_100m + cfg.poles_per_100m + cfg.benches_per_100m);
                    let (x, y) = pt(side, along, 0.45);
                    if roll < cfg.trees_per_100m {
                        tree(&mut rng, x, y, zc, &mut out);
                    } else if roll < cfg.trees_per_100m + cfg.poles_per_100m {
                        lamp(x, y, zc, &mut out);
                    } else {
                        let sw = (b.inner.x0 - b.outer.x0)
                            .max(b.inner.y0 - b.outer.y0)
                            .max(3.0);
                        bench(side, along, sw - 0.5, zc, &mut out);
                    }
                }
                let density =
                    (cfg.trees_per_100m + cfg.poles_per_100m + cfg.benches_per_100m).max(0.1);
                along += (100.0 / density) * rng.range(0.5, 1.5);
                let _ = len;
            }
        }
        match b.kind {
            BlockKind::Plaza => {
                let (cx, cy) = b.inner.centre();
                let rad = 0.3 * (b.inner.x1 - b.inner.x0).min(b.inner.y1 - b.inner.y0);
                for k in 0..4 {
                    let a = k as f64 * std::f64::consts::FRAC_PI_2 + rng.range(-0.25, 0.25);
                    let (x, y) = ((cx + rad * a.cos()) as f32, (cy + rad * a.sin()) as f32);
                    tree(&mut rng, x, y, zc, &mut out);
                    let (bx, by) = (
                        (cx + rad * 0.6 * a.cos()) as f32,
                        (cy + rad * 0.6 * a.sin()) as f32,
                    );
                    out.push(Object::aabox(
                        bx - 0.8,
                        by - 0.25,
                        bx + 0.8,
                        by + 0.25,
                        zc + 0.05,
                        zc + 0.48,
                        Material::Wood,
                        0,
                    ));
                    let (px, py) = (
                        (cx + rad * 1.35 * a.cos()) as f32,
                        (cy + rad * 1.35 * a.sin()) as f32,
                    );
                    out.push(Object::aabox(
                        px - 1.0,
                        py - 1.0,
                        px + 1.0,
                        py + 1.0,
                        zc,
                        zc + 0.6,
                        Material::Planter,
                        0,
                    ));
                    if rng.chance(0.5) {
                        lamp(
                            (cx + rad * 0.8 * (a + 0.5).cos()) as f32,
                            (cy + rad * 0.8 * (a + 0.5).sin()) as f32,
                            zc,
                            &mut out,
                        );
                    }
                }
            }
            BlockKind::Buildings => {
                let r = &b.inner;
                let depth_max = 0.5 * (r.x1 - r.x0).min(r.y1 - r.y0);
                for side in road_sides(city, &b.outer, b.i, b.j) {
                    // Lots along the inner edge parallel to this road-facing side.
                    let (from, to, c) = if side.vertical {
                        (r.y0, r.y1, if side.inward > 0.0 { r.x0 } else { r.x1 })
                    } else {
                        (r.x0, r.x1, if side.inward > 0.0 { r.y0 } else { r.y1 })
                    };
                    let mut a = from;
                    while a < to - 0.5 {
                        let w = rng.range(8.0, 22.0).min(to - a);
                        let w = if to - (a + w) < 6.0 { to - a } else { w };
                        let depth = rng.range(10.0, 18.0).min(depth_max.max(4.0));
                        let height =
                            rng.range(cfg.building_min_height_m, cfg.building_max_height_m);
                        let (setback, with_wall) = if rng.chance(cfg.wall_share) {
                            (rng.range(5.0, 9.0), true)
                        } else {
                            (0.0, false)
                        };
                        let lot = |inset0: f64, inset1: f64| -> (f32, f32, f32, f32) {
                            let (p0, p1) = (c + side.inward * inset0, c + side.inward * inset1);
                            if side.vertical {
                                (
                                    p0.min(p1) as f32,
                                    a as f32,
                                    p0.max(p1) as f32,
                                    (a + w) as f32,
                                )
                            } else {
                                (
                                    a as f32,
                                    p0.min(p1) as f32,
                                    (a + w) as f32,
                                    p0.max(p1) as f32,
                                )
                            }
                        };
                        if with_wall {
                            let (x0, y0, x1, y1) = lot(0.0, 0.3);
                            let colour = jitter(&mut rng, [0.6, 0.58, 0.55], 0.2);
                            out.push(Object::aabox(
                                x0,
                                y0,
                                x1,
                                y1,
                                zc,
                                zc + rng.range(1.6, 2.6) as f32,
                                Material::Wall {
                                    colour,
                                    seed: (rng.f64() * 4e9) as u32,
                                },
                                0,
                            ));
                            if setback + 4.0 < depth_max {
                                let (x0, y0, x1, y1) =
                                    lot(setback, depth.max(setback + 4.0).min(depth_max));
                                out.push(Object::aabox(
                                    x0,
                                    y0,
                                    x1,
                                    y1,
                                    zc,
                                    zc + height as f32,
                                    facade(&mut rng, city.cfg.facades),
                                    0,
                                ));
                            }
                            if rng.chance(0.5) {
                                let (tx, ty) = {
                                    let (x0, y0, x1, y1) = lot(setback * 0.5, setback * 0.5);
                                    (0.5 * (x0 + x1), 0.5 * (y0 + y1))
                                };
                                tree(&mut rng, tx, ty, zc, &mut out);
                            }
                        } else {
                            let (x0, y0, x1, y1) = lot(0.0, depth);
                            out.push(Object::aabox(
                                x0,
                                y0,
                                x1,
                                y1,
                                zc,
                                zc + height as f32,
                                facade(&mut rng, city.cfg.facades),
                                0,
                            ));
                        }
                        a += w;
                    }
                }
                // A low core so that no gap between lots shows the far side of the block.
                let (cx, cy) = r.centre();
                let (hx, hy) = (0.5 * (r.x1 - r.x0) - 9.0, 0.5 * (r.y1 - r.y0) - 9.0);
                if hx > 1.0 && hy > 1.0 {
                    out.push(Object::aabox(
                        (cx - hx) as f32,
                        (cy - hy) as f32,
                        (cx + hx) as f32,
                        (cy + hy) as f32,
                        zc,
                        zc + 6.0,
                        facade(&mut rng, city.cfg.facades),
                        0,
                    ));
                }
            }
        }
    }

    // Signals at signalled crossings, signs at zebras.
    for c in &city.crossings {
        let r = &c.rect;
        let ends: [(f32, f32); 2] = match c.road_axis {
            super::city::Axis::Y => [
                ((r.x0 - 0.5) as f32, (r.y0 - 0.4) as f32),
                ((r.x1 + 0.5) as f32, (r.y1 + 0.4) as f32),
            ],
            super::city::Axis::X => [
                ((r.x0 - 0.4) as f32, (r.y0 - 0.5) as f32),
                ((r.x1 + 0.4) as f32, (r.y1 + 0.5) as f32),
            ],
        };
        for (x, y) in ends {
            match c.kind {
                CrossingKind::Signal => Pole {
                    radius: 0.06,
                    top: 3.1,
                    head_half: 0.16,
                    head: [2.2, 3.0],
                    pole_colour: [0.2, 0.2, 0.2],
                    head_colour: [0.12, 0.12, 0.12],
                }
                .place(x, y, zc, &mut out),
                CrossingKind::Zebra => Pole {
                    radius: 0.04,
                    top: 2.7,
                    head_half: 0.3,
                    head: [2.1, 2.7],
                    pole_colour: [0.55, 0.56, 0.58],
                    head_colour: [0.15, 0.3, 0.7],
                }
                .place(x, y, zc, &mut out),
            }
        }
    }
    out
}
