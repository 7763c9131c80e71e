//! # Start / goal pairs across a map: random, far apart, reproducible
//!
//! Routes should cross the city on sidewalks the map has seen. Candidates are observed
//! Pedestrian cells whose 8 neighbours are Pedestrian too (so smoothing cannot push the
//! start or goal into an obstacle's lethal cost). Route `k` draws its start uniformly from
//! the candidates, then its goal uniformly from those at least [`FAR_SHARE`] of the way to
//! the candidate farthest from that start, with a random stream of its own (seeded by `k`):
//! the pairs are spread over the map, far apart, and depend only on the map and `k`, so a
//! rerun plans the same routes. A start that has no candidate at least [`MIN_SHARE`] of the
//! candidates' extent away is drawn again (a bounded number of times).

use trackletmapper_core::classes::SurfaceClass;

use crate::recording::BevMap;
use crate::synth::noise::{mix, Rng};

/// A goal lies at least this share of the way to the candidate farthest from the start.
pub const FAR_SHARE: f64 = 0.6;
/// Start and goal lie at least this share of the candidates' bounding-box diagonal apart.
pub const MIN_SHARE: f64 = 0.3;

/// Up to `n` distinct `(start, goal)` pairs in world metres (fewer if the map has fewer
/// than two candidate cells far enough apart).
pub fn pick_routes(map: &BevMap, n: usize) -> Vec<((f64, f64), (f64, f64))> {
    let (w, h) = (map.width as usize, map.height as usize);
    let ped = SurfaceClass::Pedestrian.train_id();
    let is_ped = |c: usize, r: usize| map.cells.get(r * w + c) == Some(&ped);
    let mut candidates = Vec::new();
    for r in 1..h.saturating_sub(1) {
        for c in 1..w.saturating_sub(1) {
            let interior = (r - 1..=r + 1).all(|rr| (c - 1..=c + 1).all(|cc| is_ped(cc, rr)));
            if interior {
                candidates.push(map.cell_centre(c as u32, r as u32));
            }
        }
    }
    let mut pairs: Vec<((f64, f64), (f64, f64))> = Vec::new();
    if candidates.len() < 2 {
        return pairs;
    }
    let (lo, hi) = candidates.iter().fold(
        ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN)),
        |(lo, hi), p| {
            (
                (lo.0.min(p.0), lo.1.min(p.1)),
                (hi.0.max(p.0), hi.1.max(p.1)),
            )
        },
    );
    let min_distance = MIN_SHARE * ((hi.0 - lo.0).powi(2) + (hi.1 - lo.1).powi(2)).sqrt();
    let distance =
        |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    for k in 0..n {
        let mut rng = Rng::new(mix(&[0x2007E5, k as u64]));
        for _attempt in 0..16 {
            let Some(&start) = candidates.get(rng.below(candidates.len())) else {
                break;
            };
            let farthest = candidates
                .iter()
                .map(|&p| distance(start, p))
                .fold(0.0, f64::max);
            let reach = (FAR_SHARE * farthest).max(min_distance);
            let far: Vec<(f64, f64)> = candidates
                .iter()
                .copied()
                .filter(|&p| distance(start, p) >= reach && distance(start, p) > 0.0)
                .collect();
            let Some(&goal) = far.get(rng.below(far.len())) else {
                continue;
            };
            if !pairs.contains(&(start, goal)) {
                pairs.push((start, goal));
                break;
            }
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 40 × 20 raster, sidewalk in columns 1..=38 of rows 1..=18, obstacle elsewhere.
    fn block() -> BevMap {
        let (w, h) = (40u32, 20u32);
        let mut cells = vec![SurfaceClass::Obstacle.train_id(); (w * h) as usize];
        for r in 1..=18 {
            for c in 1..=38 {
                cells[(r * w + c) as usize] = SurfaceClass::Pedestrian.train_id();
            }
        }
        BevMap {
            origin_x: 100.0,
            origin_y: 50.0,
            cell_size: 0.5,
            width: w,
            height: h,
            cells,
        }
    }

    #[test]
    fn pairs_are_distinct_far_apart_on_interior_sidewalk_and_reproducible() {
        let map = block();
        let pairs = pick_routes(&map, 20);
        assert_eq!(pairs.len(), 20);
        assert_eq!(
            pairs,
            pick_routes(&map, 20),
            "the same map gives the same routes"
        );
        assert_eq!(
            &pick_routes(&map, 5)[..],
            &pairs[..5],
            "route k depends on k alone"
        );
        // Interior cells: columns 2..=37, rows 2..=17, so the diagonal is 17.5 x 7.5 m.
        let diagonal = (17.5f64.powi(2) + 7.5f64.powi(2)).sqrt();
        for (i, &(s, g)) in pairs.iter().enumerate() {
            assert!(!pairs[..i].contains(&(s, g)), "pair {i} repeats");
            let d = ((s.0 - g.0).powi(2) + (s.1 - g.1).powi(2)).sqrt();
            assert!(d >= MIN_SHARE * diagonal - 1e-9, "pair {i}: {d} m apart");
            for p in [s, g] {
                assert_eq!(map.at(p.0, p.1), Some(SurfaceClass::Pedestrian.train_id()));
                assert!(p.0 > 100.0 + 1.0 && p.0 < 100.0 + 19.0, "{p:?}");
            }
        }
        let starts: std::collections::BTreeSet<_> = pairs
            .iter()
            .map(|p| (p.0 .0.to_bits(), p.0 .1.to_bits()))
            .collect();
        assert!(
            starts.len() > 10,
            "random starts, not one corner: {}",
            starts.len()
        );
    }

    #[test]
    fn no_sidewalk_no_routes() {
        let map = BevMap {
            origin_x: 0.0,
            origin_y: 0.0,
            cell_size: 1.0,
            width: 3,
            height: 3,
            cells: vec![255; 9],
        };
        assert!(pick_routes(&map, 3).is_empty());
    }
}
