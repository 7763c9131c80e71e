//! A built-in, deterministic street scene observed along a robot path, for streaming to
//! the coprocessor until recordings exist.
//!
//! Ground truth (global cells of 0.2 m): a road along x (`54 ≤ y < 74`), sidewalks on
//! both sides (`42 ≤ y < 54`, `74 ≤ y < 86`), a zebra crossing across the road
//! (`60 ≤ x < 70`), buildings (obstacles) beyond the sidewalks, and a few poles and boxes
//! on the sidewalks. The robot walks east on the lower sidewalk, crosses at the zebra and
//! walks on along the upper sidewalk. Every `stride` cells of travel it "sees" the cells
//! within `radius` cells in front of it and reports, per cell, the class probabilities a
//! segmentation model would average over that cell's pixels: mostly right with seeded
//! noise, sometimes confidently wrong (so clamping and order matter). Probabilities are
//! quantised with the core's [`quant`] codes, exactly what the wire carries.

use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::quant;
use trackletmapper_core::wire::CellObservation;

/// Scenario parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenarioConfig {
    /// Cells of travel between frames.
    pub stride: usize,
    /// Observation radius in cells.
    pub radius: i32,
    /// Probability that a cell observation is confidently wrong.
    pub confusion: f64,
    pub seed: u64,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        ScenarioConfig {
            stride: 2,
            radius: 10,
            confusion: 0.08,
            seed: 7,
        }
    }
}

/// One frame: the robot's cell and heading, and its per-cell observations.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub robot: CellCoord,
    pub yaw_mrad: i16,
    pub observations: Vec<CellObservation>,
}

/// The ground-truth class of a global cell.
pub fn true_class(c: CellCoord) -> SurfaceClass {
    let (x, y) = (c.x, c.y);
    if !(36..92).contains(&y) {
        return SurfaceClass::Obstacle; // buildings
    }
    let on_lower = (42..54).contains(&y);
    let on_upper = (74..86).contains(&y);
    // Poles every 24 cells and a 3×2 box on each sidewalk, away from the crossing.
    if (on_lower || on_upper) && x % 24 == 11 && (y == 44 || y == 84) {
        return SurfaceClass::Obstacle;
    }
    if on_lower && (90..93).contains(&x) && (46..48).contains(&y) {
        return SurfaceClass::Obstacle;
    }
    if on_lower || on_upper {
        return SurfaceClass::Pedestrian;
    }
    if (54..74).contains(&y) {
        if (60..70).contains(&x) {
            return SurfaceClass::Crossing;
        }
        return SurfaceClass::Road;
    }
    // Strips between sidewalk and building: pedestrian too.
    SurfaceClass::Pedestrian
}

/// The robot's path (one cell per step): east along y = 48, north across the zebra at
/// x = 65, east along y = 80.
pub fn robot_path() -> Vec<CellCoord> {
    let mut p = Vec::new();
    for x in 5..65 {
        p.push(CellCoord::new(x, 48));
    }
    for y in 48..80 {
        p.push(CellCoord::new(65, y));
    }
    for x in 65..150 {
        p.push(CellCoord::new(x, 80));
    }
    p
}

struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Class probabilities of one noisy observation of a cell of class `truth`.
fn observe(truth: SurfaceClass, rng: &mut Rng, confusion: f64) -> [f32; NUM_CLASSES] {
    let t = if rng.uniform() < confusion {
        // Confidently wrong: another class.
        let k = 1 + (rng.next_u64() % (NUM_CLASSES as u64 - 1)) as usize;
        (truth.train_id() as usize + k) % NUM_CLASSES
    } else {
        truth.train_id() as usize
    };
    let mut p = [0f32; NUM_CLASSES];
    let peak = 0.55 + 0.4 * rng.uniform();
    let mut rest = [0f64; NUM_CLASSES];
    let mut sum = 0.0;
    for (i, r) in rest.iter_mut().enumerate() {
        if i != t {
            *r = 0.05 + rng.uniform();
            sum += *r;
        }
    }
    for (i, pi) in p.iter_mut().enumerate() {
        *pi = if i == t {
            peak as f32
        } else {
            ((1.0 - peak) * rest[i] / sum) as f32
        };
    }
    p
}

/// The frames of the scenario.
pub fn frames(config: &ScenarioConfig) -> Vec<Frame> {
    let path = robot_path();
    let mut rng = Rng(config.seed);
    let stride = config.stride.max(1);
    let r = config.radius.max(1);
    let mut out = Vec::new();
    let mut i = 0;
    while i < path.len() {
        let robot = path[i];
        let next = path.get(i + 1).copied().unwrap_or(robot);
        let prev = if i > 0 { path[i - 1] } else { robot };
        let (hx, hy) = if next != robot {
            (next.x - robot.x, next.y - robot.y)
        } else {
            (robot.x - prev.x, robot.y - prev.y)
        };
        let yaw = (hy as f64).atan2(hx as f64);
        let mut observations = Vec::new();
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy > r * r || dx * hx + dy * hy < 0 {
                    continue;
                }
                let cell = CellCoord::new(robot.x + dx, robot.y + dy);
                let p = observe(true_class(cell), &mut rng, config.confusion);
                observations.push(CellObservation {
                    cell,
                    probs: quant::quantize_distribution::<NUM_CLASSES>(&p),
                });
            }
        }
        out.push(Frame {
            robot,
            yaw_mrad: (yaw * 1000.0).round() as i16,
            observations,
        });
        i += stride;
    }
    out
}

/// Window origin policy: keep the robot within `margin` cells of the window centre;
/// returns the new origin when the window must move.
pub fn follow(
    origin: CellCoord,
    robot: CellCoord,
    w: i32,
    h: i32,
    margin: i32,
) -> Option<CellCoord> {
    let cx = origin.x + w / 2;
    let cy = origin.y + h / 2;
    if (robot.x - cx).abs() > margin || (robot.y - cy).abs() > margin {
        Some(CellCoord::new(robot.x - w / 2, robot.y - h / 2))
    } else {
        None
    }
}
