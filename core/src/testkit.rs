//! Seeded generators and a reference step model shared by the tests, benches and fuzz
//! checks (feature `testkit`, off by default).
//!
//! Why here, behind a feature, and not in a crate of its own: every user already depends
//! on the core (`core/tests`, `core/benches` through a dev-dependency on itself with the
//! feature on, `fuzz/checks`, the host's benches, the simulated board's fault injection),
//! so the feature adds no crate to either workspace; it stays out of every build that does
//! not ask for it (the firmware, the no-std link check). Because `cargo build --workspace`
//! unifies features, a host build may switch it on for the whole core, so it obeys the
//! core's rules: `no_std`, no heap (the caller owns every buffer), no panics.
//!
//! - [`SplitMix64`]: the seeded generator (Steele et al. 2014) all of them used a copy of.
//!   Streams are unchanged, so every seeded test sees the same cases as before.
//! - [`random_seeds`], [`fill_nearest_seed`], [`sprinkle`]: the pieces of the random
//!   costmaps (class-like Voronoi regions, obstacles) the planner tests and benches build.
//! - [`MOVES`], [`step`], [`steps`], [`steps_xy`], [`octile`]: the planner's documented move model written out
//!   plainly (8-connected, no corner cutting, cost `L · (base + c)`), for the reference
//!   searches the planner is checked against. It shares no code with [`crate::plan`].

use crate::costmap::COST_INSCRIBED;

/// SplitMix64: a small, seeded, portable generator (Steele et al. 2014).
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub const fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// `next_u64() % n` (0 when `n` is 0); the slight modulo bias is fine for tests.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64().checked_rem(n).unwrap_or(0)
    }

    /// `below(n)` as an index.
    pub fn index(&mut self, n: usize) -> usize {
        self.below(n as u64) as usize
    }

    /// Uniform in `[0, 1)` (53 random bits).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Fills `seeds` with random Voronoi seeds `(x, y, cost)` in a `w × h` map; each draws its
/// cost from `costs` (0 when empty), then `x`, then `y`.
pub fn random_seeds(
    rng: &mut SplitMix64,
    w: usize,
    h: usize,
    costs: &[u8],
    seeds: &mut [(usize, usize, u8)],
) {
    for s in seeds.iter_mut() {
        let cost = costs.get(rng.index(costs.len())).copied().unwrap_or(0);
        *s = (rng.index(w), rng.index(h), cost);
    }
}

/// Gives every cell of the row-major map `cells` (`w` wide) the cost of its nearest seed
/// (squared Euclidean distance; ties to the earliest seed). Leaves `cells` as it is when
/// there are no seeds.
pub fn fill_nearest_seed(cells: &mut [u8], w: usize, seeds: &[(usize, usize, u8)]) {
    for (y, row) in cells.chunks_mut(w.max(1)).enumerate() {
        for (x, c) in row.iter_mut().enumerate() {
            let nearest = seeds
                .iter()
                .min_by_key(|s| s.0.abs_diff(x).pow(2) + s.1.abs_diff(y).pow(2));
            if let Some(s) = nearest {
                *c = s.2;
            }
        }
    }
}

/// Replaces each cell, with probability `p` (one `unit()` draw per cell), by
/// `obstacle(rng)`.
pub fn sprinkle(
    rng: &mut SplitMix64,
    cells: &mut [u8],
    p: f64,
    mut obstacle: impl FnMut(&mut SplitMix64) -> u8,
) {
    for c in cells.iter_mut() {
        if rng.unit() < p {
            *c = obstacle(rng);
        }
    }
}

/// The 8 moves, axis moves first.
pub const MOVES: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// Whether local `(x, y)` is on the `w × h` map and passable (cost below
/// [`COST_INSCRIBED`]).
fn passable(cells: &[u8], w: usize, h: usize, x: i64, y: i64) -> bool {
    let (Ok(x), Ok(y)) = (usize::try_from(x), usize::try_from(y)) else {
        return false;
    };
    x < w && y < h && cells.get(y * w + x).is_some_and(|&c| c < COST_INSCRIBED)
}

/// The planner's documented move model: from local `(x, y)` of the row-major `w × h` map
/// by `(dx, dy)`, the index of the cell entered and the step cost `L · (base + c)` (`L` =
/// 1000 axis, 1414 diagonal, `c` the entered cell's cost); `None` when the target is off
/// the map or impassable, or a diagonal would cut an impassable corner.
pub fn step(
    cells: &[u8],
    (w, h): (usize, usize),
    base: u64,
    (x, y): (usize, usize),
    (dx, dy): (i64, i64),
) -> Option<(usize, u64)> {
    let (x, y) = (x as i64, y as i64);
    let (nx, ny) = (x + dx, y + dy);
    let diagonal = dx != 0 && dy != 0;
    if !passable(cells, w, h, nx, ny)
        || (diagonal && !(passable(cells, w, h, nx, y) && passable(cells, w, h, x, ny)))
    {
        return None;
    }
    // Passable, so on the map: both casts are in range.
    let i = ny as usize * w + nx as usize;
    let c = cells.get(i).copied()?;
    let l = if diagonal { 1414 } else { 1000 };
    Some((i, l * (base + u64::from(c))))
}

/// Every legal [`step`] from local `(x, y)`, in the order of [`MOVES`].
pub fn steps<'a>(
    cells: &'a [u8],
    wh: (usize, usize),
    base: u64,
    at: (usize, usize),
) -> impl Iterator<Item = (usize, u64)> + 'a {
    MOVES
        .into_iter()
        .filter_map(move |m| step(cells, wh, base, at, m))
}

/// [`steps`] as local coordinates `((x, y), cost)` of the cell entered.
pub fn steps_xy<'a>(
    cells: &'a [u8],
    (w, h): (usize, usize),
    base: u64,
    at: (usize, usize),
) -> impl Iterator<Item = ((usize, usize), u64)> + 'a {
    // The entered cell's coordinates from the move, not from its index: no division per
    // step (the A* benchmark gives this to `pathfinding::astar`, so it must not be slow).
    MOVES.into_iter().filter_map(move |m| {
        let (_, cost) = step(cells, (w, h), base, at, m)?;
        let nx = (at.0 as i64 + m.0) as usize;
        let ny = (at.1 as i64 + m.1) as usize;
        Some(((nx, ny), cost))
    })
}

/// The octile distance in step-cost units for a displacement `(dx, dy)` over cells of
/// cost 0: `base · (1000 · (max − min) + 1414 · min)` (the planner's admissible bound).
pub fn octile(base: u64, dx: u64, dy: u64) -> u64 {
    let (mx, mn) = (dx.max(dy), dx.min(dy));
    base * (1000 * (mx - mn) + 1414 * mn)
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    #[test]
    fn splitmix64_matches_the_published_sequence() {
        // Seed 1234567: the first outputs of the reference C implementation.
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
        assert!((0.0..1.0).contains(&r.unit()));
        assert_eq!(r.below(0), 0);
    }

    #[test]
    fn step_follows_the_move_model() {
        // 3 × 2: an obstacle at (1, 0) blocks entering it and cutting its corner.
        let cells = [5u8, 254, 0, 10, 20, 30];
        let wh = (3, 2);
        assert_eq!(step(&cells, wh, 1, (0, 0), (1, 0)), None);
        assert_eq!(step(&cells, wh, 1, (0, 0), (1, 1)), None, "corner cut");
        assert_eq!(step(&cells, wh, 1, (0, 0), (0, 1)), Some((3, 11_000)));
        assert_eq!(step(&cells, wh, 2, (0, 1), (1, 0)), Some((4, 22_000)));
        assert_eq!(step(&cells, wh, 1, (2, 1), (1, 0)), None, "off the map");
        assert_eq!(step(&cells, wh, 1, (1, 1), (1, -1)), None, "corner (1, 0)");
        assert_eq!(octile(2, 3, 1), 2 * (2000 + 1414));
        let from_origin: std::vec::Vec<_> = steps(&cells, wh, 1, (0, 0)).collect();
        assert_eq!(from_origin, [(3, 11_000)]);
        let from_origin: std::vec::Vec<_> = steps_xy(&cells, wh, 1, (0, 0)).collect();
        assert_eq!(from_origin, [((0, 1), 11_000)]);
    }

    #[test]
    fn nearest_seed_ties_go_to_the_earliest() {
        let mut cells = [0u8; 3];
        fill_nearest_seed(&mut cells, 3, &[(0, 0, 7), (2, 0, 9)]);
        assert_eq!(cells, [7, 7, 9]);
    }
}
