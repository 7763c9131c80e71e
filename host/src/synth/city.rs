//! The city layout: a grid of roads (lanes, markings, parking strips), raised sidewalks
//! with curbs, zebra and signalled crossings at intersection arms and mid-block, plazas,
//! and building blocks. The ground is an analytic function [`City::ground_at`] of the
//! world position — the renderer, the LiDAR and the BEV ground truth all evaluate this
//! one function, which is what makes the three agree.
//!
//! Coordinates: world x east, y north, z up; roads run along x ("horizontal", constant
//! y) or along y ("vertical", constant x). An outer ring of building blocks closes the
//! city off so every camera ray ends on something.

use super::noise::Rng;
use super::world::{CityConfig, PavingKind};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Runs along x (constant y).
    X,
    /// Runs along y (constant x).
    Y,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }
    pub fn centre(&self) -> (f64, f64) {
        (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))
    }
}

#[derive(Clone, Debug)]
pub struct Road {
    pub axis: Axis,
    /// The constant coordinate of the centre line (y for Axis::X, x for Axis::Y).
    pub centre: f64,
    pub lanes_per_dir: u32,
    pub lane_w: f64,
    /// Width of the parking strip on each side (0 = none).
    pub parking_w: f64,
    pub half_width: f64,
    /// Sidewalk width on both sides of this road.
    pub sidewalk_w: f64,
    /// Asphalt look: base grey, warm/cool tint, wear.
    pub grey: f32,
    pub tint: f32,
    pub wear: f32,
    pub seed: u32,
    /// Indices into [`City::crossings`] on this road.
    pub crossings: Vec<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CrossingKind {
    Zebra,
    Signal,
}

#[derive(Clone, Debug)]
pub struct Crossing {
    pub rect: Rect,
    pub kind: CrossingKind,
    /// Axis of the road it crosses (pedestrians walk across it).
    pub road_axis: Axis,
    pub road: usize,
    pub midblock: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    Buildings,
    Plaza,
}

/// Paving of a sidewalk or plaza.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Paving {
    /// Stone size along x and y (metres); 0 = seamless (asphalt or concrete pour).
    pub stone: [f32; 2],
    /// Stagger every other row by half a stone.
    pub staggered: bool,
    /// Base colour (linear-ish RGB in [0, 1]).
    pub colour: [f32; 3],
    /// Per-stone brightness variation.
    pub variation: f32,
    pub joint: f32,
    pub seed: u32,
}

#[derive(Clone, Debug)]
pub struct Block {
    /// Grid index; −1 and `blocks_*` are the closing outer ring.
    pub i: i32,
    pub j: i32,
    pub kind: BlockKind,
    /// Area inside the sidewalks.
    pub inner: Rect,
    /// Area including the sidewalks (up to the road edges).
    pub outer: Rect,
    pub sidewalk: Paving,
    pub plaza: Paving,
    pub interior: bool,
}

/// What lies on the ground at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ground {
    /// On road `road` (both set inside an intersection).
    Road {
        road: Option<usize>,
        cross_road: Option<usize>,
    },
    Crossing {
        crossing: usize,
    },
    Sidewalk {
        block: usize,
    },
    Curb {
        block: usize,
    },
    Plaza {
        block: usize,
    },
    /// Unpaved ground inside a building block (yards behind walls): not traversable.
    Yard {
        block: usize,
    },
}

impl Ground {
    /// Train id of the surface (DESIGN.md §3).
    pub fn train_id(&self) -> u8 {
        match self {
            Ground::Road { .. } => 1,
            Ground::Crossing { .. } => 3,
            Ground::Sidewalk { .. } | Ground::Curb { .. } | Ground::Plaza { .. } => 2,
            Ground::Yard { .. } => 0,
        }
    }
    pub fn raised(&self) -> bool {
        !matches!(self, Ground::Road { .. } | Ground::Crossing { .. })
    }
}

/// Width of the curb stone strip at the sidewalk edge.
pub const CURB_W: f64 = 0.18;

#[derive(Clone, Debug)]
pub struct City {
    pub cfg: CityConfig,
    /// Vertical roads (Axis::Y) sorted by x, then horizontal roads (Axis::X) sorted by y.
    pub roads: Vec<Road>,
    pub n_vroads: usize,
    pub crossings: Vec<Crossing>,
    /// Row-major over (i, j) from (−1, −1) to (blocks_x, blocks_y).
    pub blocks: Vec<Block>,
    pub bounds: Rect,
    pub curb_h: f64,
}

fn sidewalk_palette(rng: &mut Rng, kinds: &[PavingKind], asphalt_grey: f32) -> Paving {
    let seed = (rng.f64() * 4e9) as u32;
    let kind = rng.pick(kinds).copied().unwrap_or(PavingKind::Slabs);
    // Stone size, staggered, base colour, colour jitter, per-stone variation, joint share.
    let (stone, staggered, base, spread, variation, joint) = match kind {
        PavingKind::Asphalt => {
            // As dark as a road: only context tells it apart.
            return Paving {
                stone: [0.0, 0.0],
                staggered: false,
                colour: [asphalt_grey * 1.02, asphalt_grey * 1.0, asphalt_grey * 0.98],
                variation: 0.0,
                joint: 1.0,
                seed,
            };
        }
        PavingKind::Slabs => ([0.4, 0.4], false, [0.52, 0.51, 0.49], 0.3, 0.06, 0.5),
        PavingKind::Setts => ([0.12, 0.12], true, [0.42, 0.42, 0.43], 0.3, 0.12, 0.55),
        PavingKind::Clinker => ([0.2, 0.1], true, [0.50, 0.36, 0.31], 0.25, 0.1, 0.6),
        PavingKind::Beige => ([0.6, 0.3], true, [0.60, 0.56, 0.49], 0.2, 0.05, 0.6),
        PavingKind::Charcoal => ([0.3, 0.3], false, [0.33, 0.33, 0.34], 0.3, 0.08, 0.7),
        PavingKind::Granite => ([0.9, 0.45], true, [0.66, 0.65, 0.63], 0.15, 0.07, 0.4),
        PavingKind::Concrete => ([1.5, 1.5], false, [0.47, 0.46, 0.44], 0.3, 0.03, 0.75),
    };
    // A brightness jitter of ±spread/2 on the base colour.
    let k = 1.0 + spread * (rng.f64() as f32 - 0.5);
    Paving {
        stone,
        staggered,
        colour: [base[0] * k, base[1] * k, base[2] * k],
        variation,
        joint,
        seed,
    }
}

impl City {
    pub fn generate(cfg: &CityConfig, seed: u64) -> City {
        let mut rng = Rng::new(super::noise::mix(&[seed, 0xC17]));
        let nx = cfg.blocks_x as usize;
        let ny = cfg.blocks_y as usize;
        let make_road = |rng: &mut Rng, axis: Axis| -> Road {
            let lanes = if rng.chance(cfg.four_lane_share) {
                2
            } else {
                1
            };
            let parking_w = if rng.chance(cfg.parking_share) {
                2.2
            } else {
                0.0
            };
            let half_width = lanes as f64 * cfg.lane_width_m + parking_w;
            Road {
                axis,
                centre: 0.0,
                lanes_per_dir: lanes,
                lane_w: cfg.lane_width_m,
                parking_w,
                half_width,
                sidewalk_w: rng.range(cfg.sidewalk_min_m, cfg.sidewalk_max_m),
                grey: rng.range(cfg.asphalt_grey[0], cfg.asphalt_grey[1]) as f32,
                tint: rng.range(-1.0, 1.0) as f32,
                wear: rng.range(0.0, 1.0) as f32,
                seed: (rng.f64() * 4e9) as u32,
                crossings: Vec::new(),
            }
        };
        let mut vroads: Vec<Road> = (0..=nx).map(|_| make_road(&mut rng, Axis::Y)).collect();
        let mut hroads: Vec<Road> = (0..=ny).map(|_| make_road(&mut rng, Axis::X)).collect();
        let ring = 25.0;
        let place = |rng: &mut Rng, roads: &mut [Road]| {
            let mut c = 0.0;
            let n = roads.len();
            for k in 0..n {
                if k > 0 {
                    let (prev_hw, prev_sw) = roads
                        .get(k - 1)
                        .map_or((0.0, 0.0), |r| (r.half_width, r.sidewalk_w));
                    let (hw, sw) = roads
                        .get(k)
                        .map_or((0.0, 0.0), |r| (r.half_width, r.sidewalk_w));
                    c += prev_hw + prev_sw + rng.range(cfg.block_min_m, cfg.block_max_m) + sw + hw;
                }
                if let Some(r) = roads.get_mut(k) {
                    r.centre = c;
                }
            }
        };
        place(&mut rng, &mut vroads);
        place(&mut rng, &mut hroads);
        let edge = |roads: &[Road], first: bool| -> f64 {
            if first {
                roads
                    .first()
                    .map_or(0.0, |r| r.centre - r.half_width - r.sidewalk_w - ring)
            } else {
                roads
                    .last()
                    .map_or(0.0, |r| r.centre + r.half_width + r.sidewalk_w + ring)
            }
        };
        let bounds = Rect {
            x0: edge(&vroads, true),
            x1: edge(&vroads, false),
            y0: edge(&hroads, true),
            y1: edge(&hroads, false),
        };
        let n_vroads = vroads.len();
        let mut roads = vroads;
        roads.extend(hroads);

        // Blocks, including the outer ring.
        let mut blocks = Vec::new();
        for j in -1..=(ny as i32) {
            for i in -1..=(nx as i32) {
                let v = |k: i32| {
                    usize::try_from(k)
                        .ok()
                        .filter(|&k| k < n_vroads)
                        .and_then(|k| roads.get(k))
                };
                let h = |k: i32| {
                    usize::try_from(k)
                        .ok()
                        .filter(|&k| k <= ny)
                        .and_then(|k| roads.get(n_vroads + k))
                };
                let (ox0, ix0) = match v(i) {
                    Some(r) => (
                        r.centre + r.half_width,
                        r.centre + r.half_width + r.sidewalk_w,
                    ),
                    None => (bounds.x0, bounds.x0),
                };
                let (ox1, ix1) = match v(i + 1) {
                    Some(r) => (
                        r.centre - r.half_width,
                        r.centre - r.half_width - r.sidewalk_w,
                    ),
                    None => (bounds.x1, bounds.x1),
                };
                let (oy0, iy0) = match h(j) {
                    Some(r) => (
                        r.centre + r.half_width,
                        r.centre + r.half_width + r.sidewalk_w,
                    ),
                    None => (bounds.y0, bounds.y0),
                };
                let (oy1, iy1) = match h(j + 1) {
                    Some(r) => (
                        r.centre - r.half_width,
                        r.centre - r.half_width - r.sidewalk_w,
                    ),
                    None => (bounds.y1, bounds.y1),
                };
                let interior = i >= 0 && j >= 0 && i < nx as i32 && j < ny as i32;
                let kind = if interior && rng.chance(cfg.plaza_share) {
                    BlockKind::Plaza
                } else {
                    BlockKind::Buildings
                };
                let asphalt_grey = roads.first().map_or(0.35, |r| r.grey);
                let sidewalk = sidewalk_palette(&mut rng, &cfg.pavings, asphalt_grey);
                let mut plaza = sidewalk_palette(&mut rng, &cfg.pavings, asphalt_grey);
                if plaza.stone[0] == 0.0 {
                    plaza.stone = [0.8, 0.8];
                    plaza.joint = 0.6;
                    plaza.variation = 0.08;
                }
                blocks.push(Block {
                    i,
                    j,
                    kind,
                    inner: Rect {
                        x0: ix0,
                        y0: iy0,
                        x1: ix1,
                        y1: iy1,
                    },
                    outer: Rect {
                        x0: ox0,
                        y0: oy0,
                        x1: ox1,
                        y1: oy1,
                    },
                    sidewalk,
                    plaza,
                    interior,
                });
            }
        }

        // Crossings on road segments between two interior blocks.
        let mut crossings: Vec<Crossing> = Vec::new();
        let cw = cfg.crossing_width_m;
        for ri in 0..roads.len() {
            let (axis, inner_road, n_seg) = if ri < n_vroads {
                (Axis::Y, ri > 0 && ri < nx, ny)
            } else {
                (Axis::X, ri - n_vroads > 0 && ri - n_vroads < ny, nx)
            };
            if !inner_road {
                continue;
            }
            let Some(road) = roads.get(ri) else { continue };
            let (c, hw) = (road.centre, road.half_width);
            let perp: Vec<(f64, f64)> = if axis == Axis::Y {
                roads
                    .iter()
                    .skip(n_vroads)
                    .map(|r| (r.centre, r.half_width + r.sidewalk_w * 0.5))
                    .collect()
            } else {
                roads
                    .iter()
                    .take(n_vroads)
                    .map(|r| (r.centre, r.half_width + r.sidewalk_w * 0.5))
                    .collect()
            };
            for seg in 0..n_seg {
                let (Some(&(a_c, a_off)), Some(&(b_c, b_off))) = (perp.get(seg), perp.get(seg + 1))
                else {
                    continue;
                };
                // Arms at both ends of the segment, aligned with the cross street's sidewalk.
                let mut centres: Vec<(f64, bool)> = Vec::new();
                for along in [a_c + a_off, b_c - b_off] {
                    centres.push((along, false));
                }
                if rng.chance(cfg.midblock_share) {
                    let lo = a_c + a_off + 10.0;
                    let hi = b_c - b_off - 10.0;
                    if hi > lo {
                        centres.push((rng.range(lo, hi), true));
                    }
                }
                for (along, midblock) in centres {
                    let kind = if rng.chance(cfg.zebra_share) {
                        Some(CrossingKind::Zebra)
                    } else if rng.chance(cfg.signal_share) || midblock {
                        Some(CrossingKind::Signal)
                    } else {
                        None
                    };
                    let Some(kind) = kind else { continue };
                    let rect = if axis == Axis::Y {
                        Rect {
                            x0: c - hw,
                            x1: c + hw,
                            y0: along - cw * 0.5,
                            y1: along + cw * 0.5,
                        }
                    } else {
                        Rect {
                            x0: along - cw * 0.5,
                            x1: along + cw * 0.5,
                            y0: c - hw,
                            y1: c + hw,
                        }
                    };
                    crossings.push(Crossing {
                        rect,
                        kind,
                        road_axis: axis,
                        road: ri,
                        midblock,
                    });
                }
            }
        }
        for (k, cr) in crossings.iter().enumerate() {
            if let Some(r) = roads.get_mut(cr.road) {
                r.crossings.push(k);
            }
        }
        City {
            cfg: cfg.clone(),
            roads,
            n_vroads,
            crossings,
            blocks,
            bounds,
            curb_h: cfg.curb_height_m,
        }
    }

    /// Lane length (km, both directions, intersections included) of the street grid the
    /// vehicles drive: each road from the first cross road's centre line to the last's.
    pub fn lane_km(&self) -> f64 {
        let span = |roads: &[Road]| match (roads.first(), roads.last()) {
            (Some(a), Some(b)) => b.centre - a.centre,
            _ => 0.0,
        };
        let (v, h) = (self.vroads(), self.hroads());
        let lanes = |roads: &[Road]| -> f64 {
            roads.iter().map(|r| 2.0 * f64::from(r.lanes_per_dir)).sum()
        };
        (lanes(v) * span(h) + lanes(h) * span(v)) / 1000.0
    }

    pub fn vroads(&self) -> &[Road] {
        self.roads.get(..self.n_vroads).unwrap_or(&[])
    }
    pub fn hroads(&self) -> &[Road] {
        self.roads.get(self.n_vroads..).unwrap_or(&[])
    }

    /// Index of the road of `roads` (sorted by centre) whose band contains `c`.
    fn band(roads: &[Road], c: f64) -> Option<usize> {
        let k = roads.partition_point(|r| r.centre < c);
        for cand in [k.wrapping_sub(1), k] {
            if let Some(r) = roads.get(cand) {
                if (c - r.centre).abs() <= r.half_width {
                    return Some(cand);
                }
            }
        }
        None
    }

    /// Block grid index (i, j) for a point that is not on a road.
    fn block_index(&self, x: f64, y: f64) -> Option<usize> {
        let i = self.vroads().partition_point(|r| r.centre < x) as i64 - 1;
        let j = self.hroads().partition_point(|r| r.centre < y) as i64 - 1;
        let w = self.cfg.blocks_x as i64 + 2;
        let idx = (j + 1) * w + (i + 1);
        usize::try_from(idx).ok()
    }

    /// The ground at world (x, y).
    pub fn ground_at(&self, x: f64, y: f64) -> Ground {
        let v = Self::band(self.vroads(), x);
        let h = Self::band(self.hroads(), y).map(|k| k + self.n_vroads);
        if v.is_some() || h.is_some() {
            for road in [v, h].into_iter().flatten() {
                if let Some(r) = self.roads.get(road) {
                    for &ci in &r.crossings {
                        if let Some(cr) = self.crossings.get(ci) {
                            if cr.rect.contains(x, y) && !(v.is_some() && h.is_some()) {
                                return Ground::Crossing { crossing: ci };
                            }
                        }
                    }
                }
            }
            return match (v, h) {
                (Some(a), Some(b)) => Ground::Road {
                    road: Some(a),
                    cross_road: Some(b),
                },
                (Some(a), None) => Ground::Road {
                    road: Some(a),
                    cross_road: None,
                },
                (None, b) => Ground::Road {
                    road: b,
                    cross_road: None,
                },
            };
        }
        let Some(bi) = self.block_index(x, y) else {
            return Ground::Yard { block: 0 };
        };
        let Some(b) = self.blocks.get(bi) else {
            return Ground::Yard { block: 0 };
        };
        if b.inner.contains(x, y) {
            return match b.kind {
                BlockKind::Plaza => Ground::Plaza { block: bi },
                BlockKind::Buildings => Ground::Yard { block: bi },
            };
        }
        let o = &b.outer;
        let near_curb = (x - o.x0 < CURB_W && b.i >= 0)
            || (o.x1 - x < CURB_W && b.i < self.cfg.blocks_x as i32)
            || (y - o.y0 < CURB_W && b.j >= 0)
            || (o.y1 - y < CURB_W && b.j < self.cfg.blocks_y as i32);
        if near_curb {
            Ground::Curb { block: bi }
        } else {
            Ground::Sidewalk { block: bi }
        }
    }

    /// Ground surface height at (x, y): curb height on raised surfaces, 0 on the carriageway.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        if self.ground_at(x, y).raised() {
            self.curb_h
        } else {
            0.0
        }
    }

    pub fn block_at(&self, i: i32, j: i32) -> Option<&Block> {
        let w = self.cfg.blocks_x as i32 + 2;
        usize::try_from((j + 1) * w + (i + 1))
            .ok()
            .and_then(|k| self.blocks.get(k))
    }
}
