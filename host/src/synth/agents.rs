//! Traffic and the robot: pedestrians random-walk a sidewalk graph (sidewalk mid-lines,
//! crossings, plaza diagonals; jaywalkers also take direct road crossings), vehicles
//! random-walk the street grid in right-hand lanes through intersections and crossings,
//! parked cars stand in parking strips, and the teleoperated robot follows the sidewalk
//! graph and crosses at crossings. Positions are smoothed over a short window so paths
//! round their corners the way people and cars do.

use std::collections::BTreeSet;

use super::city::{Axis, BlockKind, City};
use super::noise::{mix, Draws, Rng};
use super::scene::{Material, Object, Shape, YawedBox};
use super::world::{RunConfig, StreamScheme, World};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentKind {
    Pedestrian,
    Vehicle,
    Parked,
}

impl AgentKind {
    /// MOT class id (1 pedestrian, 3 car).
    pub fn mot_class(self) -> i32 {
        match self {
            AgentKind::Pedestrian => 1,
            AgentKind::Vehicle | AgentKind::Parked => 3,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum EdgeKind {
    Sidewalk,
    Crossing,
    Plaza,
    Jaywalk,
}

/// A polyline walked at constant speed from time `t0`.
#[derive(Clone, Debug)]
pub struct Path {
    pts: Vec<(f64, f64)>,
    cum: Vec<f64>,
    speed: f64,
    t0: f64,
    /// Lateral offset amplitude on each segment (to the right of travel).
    lateral: Vec<f64>,
    smooth_s: f64,
}

impl Path {
    fn new(pts: Vec<(f64, f64)>, lateral: Vec<f64>, speed: f64, t0: f64, smooth_s: f64) -> Path {
        let mut cum = vec![0.0];
        for w in pts.windows(2) {
            if let [a, b] = w {
                let l = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
                cum.push(cum.last().copied().unwrap_or(0.0) + l);
            }
        }
        Path {
            pts,
            cum,
            speed,
            t0,
            lateral,
            smooth_s,
        }
    }

    fn raw(&self, t: f64) -> (f64, f64, f64) {
        let s = ((t - self.t0) * self.speed).clamp(0.0, self.cum.last().copied().unwrap_or(0.0));
        let k = self
            .cum
            .partition_point(|&c| c <= s)
            .clamp(1, self.pts.len().saturating_sub(1).max(1));
        let (Some(&a), Some(&b), Some(&ca), Some(&cb)) = (
            self.pts.get(k - 1),
            self.pts.get(k),
            self.cum.get(k - 1),
            self.cum.get(k),
        ) else {
            let p = self.pts.first().copied().unwrap_or((0.0, 0.0));
            return (p.0, p.1, 0.0);
        };
        let f = if cb > ca { (s - ca) / (cb - ca) } else { 0.0 };
        (
            a.0 + (b.0 - a.0) * f,
            a.1 + (b.1 - a.1) * f,
            self.lateral.get(k - 1).copied().unwrap_or(0.0),
        )
    }

    /// Smoothed position and heading at time `t`.
    pub fn state(&self, t: f64) -> (f64, f64, f64) {
        let n = 8;
        let (mut x, mut y, mut lat) = (0.0, 0.0, 0.0);
        for k in 0..=n {
            let dt = self.smooth_s * (k as f64 / n as f64 * 2.0 - 1.0);
            let (px, py, l) = self.raw(t + dt);
            x += px;
            y += py;
            lat += l;
        }
        let m = (n + 1) as f64;
        let (x, y, lat) = (x / m, y / m, lat / m);
        let (ax, ay, _) = self.raw(t - self.smooth_s.max(0.2));
        let (bx, by, _) = self.raw(t + self.smooth_s.max(0.2));
        let mut yaw = (by - ay).atan2(bx - ax);
        if (bx - ax).abs() + (by - ay).abs() < 1e-6 {
            let (cx, cy, _) = self.raw(t + 1e6);
            let (dx, dy, _) = self.raw(t - 1e6);
            yaw = (cy - dy).atan2(cx - dx);
        }
        // Offset to the right of travel.
        (x + lat * yaw.sin(), y - lat * yaw.cos(), yaw)
    }
}

#[derive(Clone, Debug)]
pub struct Agent {
    pub id: u32,
    pub kind: AgentKind,
    pub path: Path,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub colour_a: [f32; 3],
    pub colour_b: [f32; 3],
    pub jaywalker: bool,
}

impl Agent {
    /// (x, y, z, yaw) at time t; z is the ground height under the agent.
    pub fn state(&self, city: &City, t: f64) -> (f64, f64, f64, f64) {
        let (x, y, yaw) = self.path.state(t);
        (x, y, city.height_at(x, y), yaw)
    }

    /// The agent's primitives at time t.
    pub fn objects(&self, city: &City, t: f64, out: &mut Vec<Object>) {
        let (x, y, z, yaw) = self.state(city, t);
        let (x, y, z) = (x as f32, y as f32, z as f32);
        match self.kind {
            AgentKind::Pedestrian => {
                let h = self.height as f32;
                let r = (self.width * 0.4) as f32;
                out.push(Object::new(
                    Shape::Cylinder {
                        cx: x,
                        cy: y,
                        r,
                        z0: z,
                        z1: z + h * 0.86,
                    },
                    Material::Clothes {
                        top: self.colour_a,
                        bottom: self.colour_b,
                        split_z: z + h * 0.5,
                    },
                    self.id,
                ));
                out.push(Object::new(
                    Shape::Sphere {
                        cx: x,
                        cy: y,
                        cz: z + h * 0.93,
                        r: h * 0.07,
                    },
                    Material::Skin {
                        colour: [0.72, 0.56, 0.45],
                    },
                    self.id,
                ));
            }
            AgentKind::Vehicle | AgentKind::Parked => {
                let (c, s) = ((yaw as f32).cos(), (yaw as f32).sin());
                let (hl, hw) = ((self.length * 0.5) as f32, (self.width * 0.5) as f32);
                out.push(Object::new(
                    Shape::Box(YawedBox {
                        cx: x,
                        cy: y,
                        hx: hl,
                        hy: hw,
                        z0: z + 0.2,
                        z1: z + 0.95,
                        cos: c,
                        sin: s,
                    }),
                    Material::CarPaint {
                        colour: self.colour_a,
                    },
                    self.id,
                ));
                let back = -0.15 * hl;
                out.push(Object::new(
                    Shape::Box(YawedBox {
                        cx: x + back * c,
                        cy: y + back * s,
                        hx: hl * 0.55,
                        hy: hw * 0.9,
                        z0: z + 0.95,
                        z1: z + self.height as f32,
                        cos: c,
                        sin: s,
                    }),
                    Material::Glass,
                    self.id,
                ));
            }
        }
    }
}

/// The sidewalk graph.
struct Graph {
    nodes: Vec<(f64, f64)>,
    adj: Vec<Vec<(usize, EdgeKind)>>,
}

impl Graph {
    fn node(&mut self, p: (f64, f64)) -> usize {
        if let Some(k) = self
            .nodes
            .iter()
            .position(|q| (q.0 - p.0).abs() < 1e-6 && (q.1 - p.1).abs() < 1e-6)
        {
            return k;
        }
        self.nodes.push(p);
        self.adj.push(Vec::new());
        self.nodes.len() - 1
    }
    fn edge(&mut self, a: usize, b: usize, kind: EdgeKind) {
        if a == b {
            return;
        }
        if let Some(v) = self.adj.get_mut(a) {
            v.push((b, kind));
        }
        if let Some(v) = self.adj.get_mut(b) {
            v.push((a, kind));
        }
    }
}

/// Mid-line rectangle of an interior block's sidewalk ring.
fn loop_rect(city: &City, i: i32, j: i32) -> Option<(f64, f64, f64, f64)> {
    let b = city.block_at(i, j)?;
    Some((
        0.5 * (b.outer.x0 + b.inner.x0),
        0.5 * (b.outer.y0 + b.inner.y0),
        0.5 * (b.outer.x1 + b.inner.x1),
        0.5 * (b.outer.y1 + b.inner.y1),
    ))
}

fn build_graph(city: &City, rng: &mut Rng) -> Graph {
    let mut g = Graph {
        nodes: Vec::new(),
        adj: Vec::new(),
    };
    let (nx, ny) = (city.cfg.blocks_x as i32, city.cfg.blocks_y as i32);
    // Points on each loop side: (block i, j, side 0..4 (W,E,S,N), param).
    let mut side_pts: Vec<((i32, i32, u8), f64)> = Vec::new();
    let mut links: Vec<((i32, i32, u8), (i32, i32, u8), f64, EdgeKind)> = Vec::new();
    let seg_of = |roads: &[super::city::Road], c: f64| -> i32 {
        roads.partition_point(|r| r.centre < c) as i32 - 1
    };
    for cr in &city.crossings {
        let (cx, cy) = cr.rect.centre();
        match cr.road_axis {
            Axis::Y => {
                let ri = cr.road as i32;
                let j = seg_of(city.hroads(), cy);
                links.push(((ri - 1, j, 1), (ri, j, 0), cy, EdgeKind::Crossing));
            }
            Axis::X => {
                let rj = (cr.road - city.n_vroads) as i32;
                let i = seg_of(city.vroads(), cx);
                links.push(((i, rj - 1, 3), (i, rj, 2), cx, EdgeKind::Crossing));
            }
        }
    }
    // One jaywalking line per inner road segment.
    for ri in 1..nx {
        for j in 0..ny {
            if let Some((_, y0, _, y1)) = loop_rect(city, ri - 1, j) {
                links.push((
                    (ri - 1, j, 1),
                    (ri, j, 0),
                    rng.range(y0 + 8.0, (y1 - 8.0).max(y0 + 8.0)),
                    EdgeKind::Jaywalk,
                ));
            }
        }
    }
    for rj in 1..ny {
        for i in 0..nx {
            if let Some((x0, _, x1, _)) = loop_rect(city, i, rj - 1) {
                links.push((
                    (i, rj - 1, 3),
                    (i, rj, 2),
                    rng.range(x0 + 8.0, (x1 - 8.0).max(x0 + 8.0)),
                    EdgeKind::Jaywalk,
                ));
            }
        }
    }
    let side_point = |city: &City, key: (i32, i32, u8), p: f64| -> Option<(f64, f64)> {
        let (x0, y0, x1, y1) = loop_rect(city, key.0, key.1)?;
        Some(match key.2 {
            0 => (x0, p.clamp(y0, y1)),
            1 => (x1, p.clamp(y0, y1)),
            2 => (p.clamp(x0, x1), y0),
            _ => (p.clamp(x0, x1), y1),
        })
    };
    for &(a, b, p, kind) in &links {
        if let (Some(pa), Some(pb)) = (side_point(city, a, p), side_point(city, b, p)) {
            let (na, nb) = (g.node(pa), g.node(pb));
            g.edge(na, nb, kind);
            side_pts.push((a, p));
            side_pts.push((b, p));
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            let Some((x0, y0, x1, y1)) = loop_rect(city, i, j) else {
                continue;
            };
            for side in 0u8..4 {
                let (lo, hi) = if side < 2 { (y0, y1) } else { (x0, x1) };
                let mut ps: Vec<f64> = vec![lo, hi];
                ps.extend(
                    side_pts
                        .iter()
                        .filter(|(k, _)| *k == (i, j, side))
                        .map(|(_, p)| p.clamp(lo, hi)),
                );
                ps.sort_by(|a, b| a.total_cmp(b));
                ps.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
                for w in ps.windows(2) {
                    if let ([a, b], Some(pa), Some(pb)) = (
                        w,
                        side_point(city, (i, j, side), w[0]),
                        side_point(city, (i, j, side), w[1]),
                    ) {
                        let _ = (a, b);
                        let (na, nb) = (g.node(pa), g.node(pb));
                        g.edge(na, nb, EdgeKind::Sidewalk);
                    }
                }
            }
            if city
                .block_at(i, j)
                .is_some_and(|b| b.kind == BlockKind::Plaza)
            {
                let c = g.node((0.5 * (x0 + x1), 0.5 * (y0 + y1)));
                for corner in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
                    let n = g.node(corner);
                    g.edge(c, n, EdgeKind::Plaza);
                }
            }
        }
    }
    g
}

/// A random walk on the graph of at least `length` metres; returns points and per-segment
/// edge kinds.
fn walk(
    g: &Graph,
    rng: &mut Rng,
    start: usize,
    length: f64,
    weight: impl Fn(usize, usize, EdgeKind) -> f64,
) -> Walk {
    let mut pts = vec![g.nodes.get(start).copied().unwrap_or((0.0, 0.0))];
    let mut nodes = vec![start];
    let mut kinds = Vec::new();
    let (mut cur, mut prev) = (start, usize::MAX);
    let mut total = 0.0;
    let mut guard = 0;
    while total < length && guard < 10_000 {
        guard += 1;
        let Some(edges) = g.adj.get(cur) else { break };
        let options: Vec<(usize, EdgeKind, f64)> = edges
            .iter()
            .filter(|(n, _)| *n != prev || edges.len() == 1)
            .map(|&(n, k)| (n, k, weight(cur, n, k)))
            .filter(|o| o.2 > 0.0)
            .collect();
        let sum: f64 = options.iter().map(|o| o.2).sum();
        if options.is_empty() || sum <= 0.0 {
            // Dead end for this walker: turn back.
            let Some(&(n, k)) = edges.first() else { break };
            prev = cur;
            cur = n;
            kinds.push(k);
        } else {
            let mut r = rng.f64() * sum;
            let mut pick = options
                .first()
                .map_or((cur, EdgeKind::Sidewalk), |o| (o.0, o.1));
            for o in &options {
                if r < o.2 {
                    pick = (o.0, o.1);
                    break;
                }
                r -= o.2;
            }
            prev = cur;
            cur = pick.0;
            kinds.push(pick.1);
        }
        let p = g.nodes.get(cur).copied().unwrap_or((0.0, 0.0));
        if let Some(last) = pts.last() {
            total += ((p.0 - last.0).powi(2) + (p.1 - last.1).powi(2)).sqrt();
        }
        pts.push(p);
        nodes.push(cur);
    }
    Walk { pts, nodes, kinds }
}

/// A walk on the sidewalk graph: its points, the nodes they are, and each step's edge kind.
struct Walk {
    pts: Vec<(f64, f64)>,
    nodes: Vec<usize>,
    kinds: Vec<EdgeKind>,
}

impl Walk {
    /// The undirected graph edges the walk takes.
    fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.nodes.windows(2).filter_map(|w| match w {
            [a, b] => Some(((*a).min(*b), (*a).max(*b))),
            _ => None,
        })
    }

    /// Length of the steps, in metres, split into those on `edges` and all.
    fn length_on(&self, edges: &BTreeSet<(usize, usize)>) -> (f64, f64) {
        let (mut on, mut all) = (0.0, 0.0);
        for (e, w) in self.edges().zip(self.pts.windows(2)) {
            if let [a, b] = w {
                let l = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
                all += l;
                if edges.contains(&e) {
                    on += l;
                }
            }
        }
        (on, all)
    }
}

const SHIRTS: [[f32; 3]; 10] = [
    [0.7, 0.1, 0.1],
    [0.1, 0.2, 0.6],
    [0.9, 0.9, 0.85],
    [0.15, 0.15, 0.15],
    [0.2, 0.5, 0.25],
    [0.85, 0.6, 0.1],
    [0.5, 0.3, 0.6],
    [0.4, 0.4, 0.45],
    [0.6, 0.45, 0.3],
    [0.1, 0.5, 0.6],
];
const PAINT: [[f32; 3]; 8] = [
    [0.8, 0.8, 0.82],
    [0.1, 0.1, 0.12],
    [0.55, 0.1, 0.1],
    [0.15, 0.25, 0.5],
    [0.5, 0.52, 0.55],
    [0.85, 0.85, 0.8],
    [0.2, 0.35, 0.25],
    [0.7, 0.55, 0.2],
];

/// Everything that moves (and the parked cars), plus the robot's path.
pub struct Traffic {
    pub agents: Vec<Agent>,
    pub robot: Path,
    pub stats: TrafficStats,
}

/// How busy a run's streets are, in the units traffic engineers use, to keep a world
/// within what a city centre has.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrafficStats {
    pub pedestrians: u32,
    pub vehicles: u32,
    pub parked: u32,
    /// Lane length of the street grid, both directions, intersections included.
    pub lane_km: f64,
    /// Length of the sidewalk mid-lines around the blocks.
    pub sidewalk_km: f64,
    pub vehicles_per_lane_km: f64,
    pub pedestrians_per_sidewalk_km: f64,
    /// Of the pedestrians' road crossings, the share at a crossing (the rest jaywalk).
    pub road_crossings_at_crossings: f64,
    /// Share of the robot's route on sidewalks and crossings that a run it avoids took
    /// (`None`: it avoids no run).
    pub route_shared_with_avoided: Option<f64>,
}

/// Agent ids: in independent-stream worlds each kind numbers from its own base, so more
/// vehicles never renumber a pedestrian or a parked car; shared-stream worlds number every
/// agent in one sequence, as they always did.
struct Ids {
    shared: bool,
    next: [u32; 3],
}

/// First id of each kind in independent-stream worlds (0 is "no agent" in the renderer).
pub const FIRST_ID: [u32; 3] = [1, 100_001, 200_001];

impl Ids {
    fn next(&mut self, kind: AgentKind) -> u32 {
        let k = if self.shared {
            0
        } else {
            match kind {
                AgentKind::Pedestrian => 0,
                AgentKind::Vehicle => 1,
                AgentKind::Parked => 2,
            }
        };
        let id = self.next.get(k).copied().unwrap_or(0);
        if let Some(n) = self.next.get_mut(k) {
            *n += 1;
        }
        id
    }
}

/// Pedestrians' road crossings, at crossings and away from them.
#[derive(Default)]
struct CrossingTally {
    at_crossings: u64,
    jaywalks: u64,
}

impl CrossingTally {
    fn tally(&mut self, kinds: &[EdgeKind]) {
        for k in kinds {
            match k {
                EdgeKind::Crossing => self.at_crossings += 1,
                EdgeKind::Jaywalk => self.jaywalks += 1,
                _ => {}
            }
        }
    }
}

const PEDESTRIAN_STREAM: u64 = 0xBED;
const VEHICLE_STREAM: u64 = 0xCA4;
const ROUTE_STREAM: u64 = 0x40B7;

/// A run's traffic and robot route. Independent streams (see [`World::streams`]): the
/// sidewalk graph (with its jaywalking lines) comes from the city seed, each pedestrian
/// and vehicle from its own stream of the run, the robot's route from another; shared
/// streams draw them all, in that order, from one stream of the run.
pub fn generate(city: &City, world: &World, run: &RunConfig, duration: f64) -> Traffic {
    let run_seed = mix(&[world.seed, run.seed]);
    let mut draws = match world.streams {
        StreamScheme::Shared => Draws::shared(Rng::new(mix(&[world.seed, run_seed, 0xA6E7]))),
        StreamScheme::Independent => Draws::independent(mix(&[run_seed, 0xA6E7])),
    };
    let g = if draws.is_shared() {
        build_graph(city, draws.stream(&[]))
    } else {
        build_graph(city, &mut Rng::new(mix(&[world.seed, 0x6A47])))
    };
    let tc = &world.traffic;
    let pedestrians = run.pedestrians.unwrap_or(tc.pedestrians);
    let vehicles = run.vehicles.unwrap_or(tc.vehicles);
    let mut agents = Vec::new();
    let mut ids = Ids {
        shared: draws.is_shared(),
        next: FIRST_ID,
    };
    let mut crossings = CrossingTally::default();
    let n_nodes = g.nodes.len().max(1);
    for i in 0..pedestrians {
        let rng = draws.stream(&[PEDESTRIAN_STREAM, u64::from(i)]);
        let jay = rng.chance(tc.jaywalk_share);
        let speed = rng.range(tc.pedestrian_speed_mps[0], tc.pedestrian_speed_mps[1]);
        let start = rng.below(n_nodes);
        let Walk { pts, kinds, .. } = walk(
            &g,
            rng,
            start,
            speed * (duration + 40.0) + 10.0,
            |_, _, k| match k {
                EdgeKind::Sidewalk => 1.0,
                EdgeKind::Crossing => 0.8,
                EdgeKind::Plaza => 0.7,
                EdgeKind::Jaywalk => {
                    if jay {
                        2.0
                    } else {
                        0.0
                    }
                }
            },
        );
        let off = rng.range(-0.8, 0.8);
        let lateral = kinds
            .iter()
            .map(|k| match k {
                EdgeKind::Sidewalk => off,
                EdgeKind::Crossing => off * 0.8,
                _ => off * 0.5,
            })
            .collect();
        let height = rng.range(1.55, 1.92);
        crossings.tally(&kinds);
        agents.push(Agent {
            id: ids.next(AgentKind::Pedestrian),
            kind: AgentKind::Pedestrian,
            path: Path::new(pts, lateral, speed, -rng.range(0.0, 20.0), 0.8),
            length: 0.5,
            width: 0.5,
            height,
            colour_a: *rng.pick(&SHIRTS).unwrap_or(&[0.5, 0.5, 0.5]),
            colour_b: *rng.pick(&SHIRTS[3..]).unwrap_or(&[0.2, 0.2, 0.3]),
            jaywalker: jay,
        });
    }
    // Vehicles on the intersection grid.
    let (nvx, nvy) = (city.n_vroads, city.roads.len() - city.n_vroads);
    for i in 0..vehicles {
        let rng = draws.stream(&[VEHICLE_STREAM, u64::from(i)]);
        let speed = rng.range(tc.vehicle_speed_mps[0], tc.vehicle_speed_mps[1]);
        let (mut i, mut j) = (rng.below(nvx) as i64, rng.below(nvy) as i64);
        let mut dir: (i64, i64) = (0, 0);
        let mut pts: Vec<(f64, f64)> = Vec::new();
        let mut total = 0.0;
        let need = speed * (duration + 30.0) + 50.0;
        let lane_pick = rng.f64();
        let mut guard = 0;
        while total < need && guard < 1000 {
            guard += 1;
            let mut opts: Vec<(i64, i64)> = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .into_iter()
                .filter(|&(dx, dy)| {
                    let (ni, nj) = (i + dx, j + dy);
                    ni >= 0
                        && nj >= 0
                        && (ni as usize) < nvx
                        && (nj as usize) < nvy
                        && (dx, dy) != (-dir.0, -dir.1)
                })
                .collect();
            if opts.is_empty() {
                opts.push((-dir.0, -dir.1));
            }
            // Prefer going straight.
            let d = if opts.contains(&dir) && rng.chance(0.55) {
                dir
            } else {
                *rng.pick(&opts).unwrap_or(&(1, 0))
            };
            let (ni, nj) = (i + d.0, j + d.1);
            let (Some(va), Some(ha), Some(vb), Some(hb)) = (
                city.roads.get(i as usize),
                city.roads.get(nvx + j as usize),
                city.roads.get(ni as usize),
                city.roads.get(nvx + nj as usize),
            ) else {
                break;
            };
            let road = if d.0 != 0 { ha } else { va };
            let lane = ((lane_pick * road.lanes_per_dir as f64) as u32)
                .min(road.lanes_per_dir.saturating_sub(1));
            let off = (lane as f64 + 0.5) * road.lane_w;
            let (dx, dy) = (d.0 as f64, d.1 as f64);
            let (rx, ry) = (dy, -dx);
            let (ax, ay) = (va.centre, ha.centre);
            let (bx, by) = (vb.centre, hb.centre);
            let (clear_a, clear_b) = if d.0 != 0 {
                (va.half_width + 1.0, vb.half_width + 1.0)
            } else {
                (ha.half_width + 1.0, hb.half_width + 1.0)
            };
            let p0 = (ax + dx * clear_a + rx * off, ay + dy * clear_a + ry * off);
            let p1 = (bx - dx * clear_b + rx * off, by - dy * clear_b + ry * off);
            for p in [p0, p1] {
                if let Some(l) = pts.last() {
                    total += ((p.0 - l.0).powi(2) + (p.1 - l.1).powi(2)).sqrt();
                }
                pts.push(p);
            }
            i = ni;
            j = nj;
            dir = d;
        }
        let n = pts.len().saturating_sub(1);
        agents.push(Agent {
            id: ids.next(AgentKind::Vehicle),
            kind: AgentKind::Vehicle,
            path: Path::new(pts, vec![0.0; n], speed, -rng.range(0.0, 20.0), 0.5),
            length: rng.range(3.9, 4.8),
            width: rng.range(1.7, 1.9),
            height: rng.range(1.4, 1.6),
            colour_a: *rng.pick(&PAINT).unwrap_or(&[0.5, 0.5, 0.5]),
            colour_b: [0.1, 0.1, 0.1],
            jaywalker: false,
        });
    }
    // Parked cars in parking strips (the layout seed places them: they are part of the city).
    let mut prng = Rng::new(super::noise::mix(&[world.seed, 0x9A4C]));
    for (ri, road) in city.roads.iter().enumerate() {
        if road.parking_w <= 0.0 {
            continue;
        }
        let vertical = ri < city.n_vroads;
        let (lo, hi) = if vertical {
            (city.bounds.y0, city.bounds.y1)
        } else {
            (city.bounds.x0, city.bounds.x1)
        };
        let cross_roads = if vertical {
            city.hroads()
        } else {
            city.vroads()
        };
        for side in [-1.0, 1.0] {
            let mut a = lo + 3.0;
            while a < hi - 3.0 {
                let len = prng.range(3.9, 4.8);
                let c = a + len * 0.5;
                let near_cross_road = cross_roads
                    .iter()
                    .any(|r| (c - r.centre).abs() < r.half_width + r.sidewalk_w + 4.0);
                let near_crossing = road
                    .crossings
                    .iter()
                    .filter_map(|&k| city.crossings.get(k))
                    .any(|cr| {
                        let (s0, s1) = if vertical {
                            (cr.rect.y0, cr.rect.y1)
                        } else {
                            (cr.rect.x0, cr.rect.x1)
                        };
                        c > s0 - 5.0 && c < s1 + 5.0
                    });
                let in_city = if vertical {
                    c > city.bounds.y0 + 26.0 && c < city.bounds.y1 - 26.0
                } else {
                    c > city.bounds.x0 + 26.0 && c < city.bounds.x1 - 26.0
                };
                if !near_cross_road
                    && !near_crossing
                    && in_city
                    && prng.chance(world.city.parked_per_100m * 5.5 / 100.0)
                {
                    let off = side * (road.half_width - road.parking_w * 0.5);
                    let (x, y) = if vertical {
                        (road.centre + off, c)
                    } else {
                        (c, road.centre + off)
                    };
                    let yaw_dir = if prng.chance(0.5) { 1.0 } else { -1.0 };
                    let (ex, ey) = if vertical {
                        (0.0, 0.01 * yaw_dir)
                    } else {
                        (0.01 * yaw_dir, 0.0)
                    };
                    agents.push(Agent {
                        id: ids.next(AgentKind::Parked),
                        kind: AgentKind::Parked,
                        path: Path::new(
                            vec![(x - ex, y - ey), (x + ex, y + ey)],
                            vec![0.0],
                            1e-9,
                            0.0,
                            0.0,
                        ),
                        length: len,
                        width: prng.range(1.7, 1.9),
                        height: prng.range(1.4, 1.6),
                        colour_a: *prng.pick(&PAINT).unwrap_or(&[0.5, 0.5, 0.5]),
                        colour_b: [0.1, 0.1, 0.1],
                        jaywalker: false,
                    });
                }
                a += len + prng.range(0.8, 6.0);
            }
        }
    }
    // The robot: along sidewalks, across at crossings, never jaywalking, off the routes of
    // the runs it avoids.
    let mut avoid = BTreeSet::new();
    for other in world
        .runs
        .iter()
        .filter(|o| run.avoid_routes_of.contains(&o.name))
    {
        let mut d = Draws::independent(mix(&[mix(&[world.seed, other.seed]), 0xA6E7]));
        let other_duration = super::run::duration(world, other);
        let (_, w) = robot_walk(
            &g,
            world,
            d.stream(&[ROUTE_STREAM]),
            other_duration,
            &BTreeSet::new(),
        );
        avoid.extend(w.edges());
    }
    let (robot, route) = robot_walk(&g, world, draws.stream(&[ROUTE_STREAM]), duration, &avoid);
    let parked = agents
        .iter()
        .filter(|a| a.kind == AgentKind::Parked)
        .count() as u32;
    let (lane_km, sidewalk_km) = (city.lane_km(), sidewalk_km(city));
    let stats = TrafficStats {
        pedestrians,
        vehicles,
        parked,
        lane_km,
        sidewalk_km,
        vehicles_per_lane_km: f64::from(vehicles) / lane_km.max(1e-9),
        pedestrians_per_sidewalk_km: f64::from(pedestrians) / sidewalk_km.max(1e-9),
        road_crossings_at_crossings: crossings.at_crossings as f64
            / (crossings.at_crossings + crossings.jaywalks).max(1) as f64,
        route_shared_with_avoided: (!run.avoid_routes_of.is_empty()).then(|| {
            let (on, all) = route.length_on(&avoid);
            on / all.max(1e-9)
        }),
    };
    Traffic {
        agents,
        robot,
        stats,
    }
}

/// The teleoperated robot's walk: it keeps close to the mid-line of the sidewalk, weaving a
/// little as a teleoperator would, prefers crossings, never jaywalks, and takes an edge of
/// `avoid` only where nothing else goes on (a thousandth of the weight).
fn robot_walk(
    g: &Graph,
    world: &World,
    rng: &mut Rng,
    duration: f64,
    avoid: &BTreeSet<(usize, usize)>,
) -> (Path, Walk) {
    let n_nodes = g.nodes.len().max(1);
    let free: Vec<usize> = (0..g.nodes.len())
        .filter(|n| !avoid.iter().any(|&(a, b)| a == *n || b == *n))
        .collect();
    let start = if avoid.is_empty() || free.is_empty() {
        rng.below(n_nodes)
    } else {
        free.get(rng.below(free.len())).copied().unwrap_or(0)
    };
    let w = walk(
        g,
        rng,
        start,
        world.robot.speed_mps * (duration + 10.0) + 10.0,
        |a, b, k| {
            let base = match k {
                EdgeKind::Sidewalk => 1.0,
                EdgeKind::Crossing => 1.6,
                EdgeKind::Plaza => 0.8,
                EdgeKind::Jaywalk => 0.0,
            };
            if avoid.contains(&(a.min(b), a.max(b))) {
                base * 1e-3
            } else {
                base
            }
        },
    );
    let lateral = w.kinds.iter().map(|_| rng.range(-0.3, 0.3)).collect();
    let path = Path::new(w.pts.clone(), lateral, world.robot.speed_mps, 0.0, 1.2);
    (path, w)
}

/// Length of the sidewalk rings' mid-lines, in km.
fn sidewalk_km(city: &City) -> f64 {
    let (nx, ny) = (city.cfg.blocks_x as i32, city.cfg.blocks_y as i32);
    let mut m = 0.0;
    for j in 0..ny {
        for i in 0..nx {
            if let Some((x0, y0, x1, y1)) = loop_rect(city, i, j) {
                m += 2.0 * ((x1 - x0) + (y1 - y0));
            }
        }
    }
    m / 1000.0
}
