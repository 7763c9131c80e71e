//! # Start / goal pairs across a map, picked deterministically
//!
//! Routes should cross the city on sidewalks the map has seen. Candidates are observed
//! Pedestrian cells whose 8 neighbours are Pedestrian too (so smoothing cannot push the
//! start or goal into an obstacle's lethal cost). For route `k` of `n`, the direction
//! `θ = k·π/n` is taken and the candidates with the smallest and largest projection onto it
//! become start and goal: the pairs span the map along different axes. Ties go to the
//! lower cell index, so the choice depends only on the map.

use trackletmapper_core::classes::SurfaceClass;

use crate::recording::BevMap;

/// Up to `n` distinct `(start, goal)` pairs in world metres (fewer if the map has fewer
/// than two candidate cells or directions give the same pair).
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
    for k in 0..n {
        let theta = k as f64 * std::f64::consts::PI / n.max(1) as f64;
        let (dx, dy) = (theta.cos(), theta.sin());
        let proj = |p: &(f64, f64)| p.0 * dx + p.1 * dy;
        let (mut lo, mut hi) = (candidates[0], candidates[0]);
        for p in &candidates {
            if proj(p) < proj(&lo) {
                lo = *p;
            }
            if proj(p) > proj(&hi) {
                hi = *p;
            }
        }
        if lo != hi && !pairs.contains(&(lo, hi)) {
            pairs.push((lo, hi));
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_extreme_interior_sidewalk_cells() {
        // 10 × 6 raster, sidewalk block in columns 1..=8 of rows 1..=4, obstacle elsewhere.
        let (w, h) = (10u32, 6u32);
        let mut cells = vec![SurfaceClass::Obstacle.train_id(); (w * h) as usize];
        for r in 1..=4 {
            for c in 1..=8 {
                cells[(r * w + c) as usize] = SurfaceClass::Pedestrian.train_id();
            }
        }
        let map = BevMap {
            origin_x: 100.0,
            origin_y: 50.0,
            cell_size: 0.5,
            width: w,
            height: h,
            cells,
        };
        let pairs = pick_routes(&map, 2);
        // Interior cells: columns 2..=7, rows 2..=3. θ = 0: west-most to east-most.
        let ((sx, _), (gx, _)) = pairs[0];
        assert_eq!(sx, 100.0 + 2.5 * 0.5);
        assert_eq!(gx, 100.0 + 7.5 * 0.5);
        // θ = π/2: south-most (row 3) to north-most (row 2).
        let ((_, sy), (_, gy)) = pairs[1];
        assert_eq!(sy, 50.0 + (6.0 - 3.0 - 0.5) * 0.5);
        assert_eq!(gy, 50.0 + (6.0 - 2.0 - 0.5) * 0.5);
        for (s, g) in pairs {
            assert_eq!(map.at(s.0, s.1), Some(SurfaceClass::Pedestrian.train_id()));
            assert_eq!(map.at(g.0, g.1), Some(SurfaceClass::Pedestrian.train_id()));
        }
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
