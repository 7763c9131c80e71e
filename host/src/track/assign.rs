//! Minimum-cost bipartite assignment (the Hungarian problem) on `f64` costs.
//!
//! [`linear_sum_assignment`] is the shortest-augmenting-path algorithm of Crouse (2016)
//! that `scipy.optimize.linear_sum_assignment` implements, written to pick the same
//! columns on ties, so matchings agree with the Python references (py-motmetrics and
//! TrackEval call scipy). [`assign_with_limit`] adds the cost limit of `lap.lapjv(…,
//! extend_cost=True, cost_limit=L)` that ByteTrack uses: a pair is matched only where that
//! beats leaving both sides unmatched.
//!
//! `pathfinding::kuhn_munkres` needs totally ordered (integer) weights; IoU costs are
//! floats, and rounding them would change which of two near-equal matchings wins.

/// A dense row-major cost matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl CostMatrix {
    /// A matrix with every entry `fill`.
    pub fn new(rows: usize, cols: usize, fill: f64) -> CostMatrix {
        CostMatrix {
            rows,
            cols,
            data: vec![fill; rows * cols],
        }
    }

    /// Builds `rows × cols` entries from `f(row, col)`.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut m = CostMatrix::new(rows, cols, 0.0);
        for r in 0..rows {
            for c in 0..cols {
                m.data[r * cols + c] = f(r, c);
            }
        }
        m
    }

    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn cols(&self) -> usize {
        self.cols
    }
    pub fn get(&self, r: usize, c: usize) -> f64 {
        self.data[r * self.cols + c]
    }
    pub fn set(&mut self, r: usize, c: usize, v: f64) {
        self.data[r * self.cols + c] = v;
    }

    fn transposed(&self) -> CostMatrix {
        CostMatrix::from_fn(self.cols, self.rows, |r, c| self.get(c, r))
    }
}

/// An optimal assignment of `min(rows, cols)` pairs `(row, col)`, sorted by row, that
/// minimises the summed cost. Entries of `+∞` are forbidden; if no full assignment avoids
/// them, the pairs found before the dead end are dropped and the result is empty, as scipy
/// raises "cost matrix is infeasible". NaN counts as `+∞`.
pub fn linear_sum_assignment(cost: &CostMatrix) -> Vec<(usize, usize)> {
    if cost.rows == 0 || cost.cols == 0 {
        return Vec::new();
    }
    // The solver needs rows ≤ cols (scipy transposes the same way).
    if cost.rows > cost.cols {
        let mut pairs: Vec<(usize, usize)> = linear_sum_assignment(&cost.transposed())
            .into_iter()
            .map(|(r, c)| (c, r))
            .collect();
        pairs.sort_unstable();
        return pairs;
    }
    let (nr, nc) = (cost.rows, cost.cols);
    let c = |i: usize, j: usize| {
        let v = cost.get(i, j);
        if v.is_nan() {
            f64::INFINITY
        } else {
            v
        }
    };
    let mut u = vec![0.0f64; nr];
    let mut v = vec![0.0f64; nc];
    let mut shortest = vec![f64::INFINITY; nc];
    let mut path = vec![usize::MAX; nc];
    let mut col4row = vec![usize::MAX; nr];
    let mut row4col = vec![usize::MAX; nc];
    let mut sr = vec![false; nr];
    let mut sc = vec![false; nc];
    let mut remaining = vec![0usize; nc];

    for cur_row in 0..nr {
        // Dijkstra-like search for the shortest augmenting path from `cur_row`.
        let mut min_val = 0.0f64;
        let mut num_remaining = nc;
        for (it, slot) in remaining.iter_mut().enumerate() {
            *slot = nc - it - 1;
        }
        sr.fill(false);
        sc.fill(false);
        shortest.fill(f64::INFINITY);
        let mut sink = usize::MAX;
        let mut i = cur_row;
        while sink == usize::MAX {
            let mut index = usize::MAX;
            let mut lowest = f64::INFINITY;
            sr[i] = true;
            for (it, &j) in remaining.iter().enumerate().take(num_remaining) {
                let r = min_val + c(i, j) - u[i] - v[j];
                if r < shortest[j] {
                    path[j] = i;
                    shortest[j] = r;
                }
                if shortest[j] < lowest || (shortest[j] == lowest && row4col[j] == usize::MAX) {
                    lowest = shortest[j];
                    index = it;
                }
            }
            min_val = lowest;
            if !min_val.is_finite() || index == usize::MAX {
                return Vec::new(); // infeasible
            }
            let j = remaining[index];
            if row4col[j] == usize::MAX {
                sink = j;
            } else {
                i = row4col[j];
            }
            sc[j] = true;
            num_remaining -= 1;
            remaining[index] = remaining[num_remaining];
        }
        // Update the dual variables.
        u[cur_row] += min_val;
        for ii in 0..nr {
            if sr[ii] && ii != cur_row {
                u[ii] += min_val - shortest[col4row[ii]];
            }
        }
        for jj in 0..nc {
            if sc[jj] {
                v[jj] -= min_val - shortest[jj];
            }
        }
        // Augment along the path.
        let mut j = sink;
        loop {
            let ii = path[j];
            row4col[j] = ii;
            std::mem::swap(&mut col4row[ii], &mut j);
            if ii == cur_row {
                break;
            }
        }
    }
    (0..nr).map(|r| (r, col4row[r])).collect()
}

/// Pairs `(row, col)` of a minimum-cost matching in which a pair costs its entry and an
/// unmatched row or column costs `limit / 2` — `lap.lapjv(cost, extend_cost=True,
/// cost_limit=limit)`. Only pairs with cost < `limit` can be matched; NaN and `+∞`
/// entries never are. Sorted by row.
pub fn assign_with_limit(cost: &CostMatrix, limit: f64) -> Vec<(usize, usize)> {
    let (nr, nc) = (cost.rows, cost.cols);
    if nr == 0 || nc == 0 {
        return Vec::new();
    }
    let n = nr + nc;
    let half = limit / 2.0;
    let ext = CostMatrix::from_fn(n, n, |r, c| match (r < nr, c < nc) {
        (true, true) => {
            let v = cost.get(r, c);
            // A forbidden pair is never better than leaving both sides unmatched.
            if v.is_finite() {
                v
            } else {
                limit + 1.0
            }
        }
        (false, false) => 0.0,
        _ => half,
    });
    linear_sum_assignment(&ext)
        .into_iter()
        .filter(|&(r, c)| r < nr && c < nc && cost.get(r, c) < limit)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(cost: &CostMatrix, pairs: &[(usize, usize)]) -> f64 {
        pairs.iter().map(|&(r, c)| cost.get(r, c)).sum()
    }

    /// Brute force over all injective maps of the smaller side into the larger.
    fn brute_force(cost: &CostMatrix) -> f64 {
        fn go(cost: &CostMatrix, r: usize, used: &mut Vec<bool>, acc: f64, best: &mut f64) {
            if r == cost.rows() {
                *best = best.min(acc);
                return;
            }
            for c in 0..cost.cols() {
                if !used[c] {
                    used[c] = true;
                    go(cost, r + 1, used, acc + cost.get(r, c), best);
                    used[c] = false;
                }
            }
        }
        let m = if cost.rows() <= cost.cols() {
            cost.clone()
        } else {
            cost.transposed()
        };
        let mut best = f64::INFINITY;
        go(&m, 0, &mut vec![false; m.cols()], 0.0, &mut best);
        best
    }

    #[test]
    fn optimal_on_random_rectangular_matrices() {
        let mut rng = crate::segment::config::SplitMix64::new(7);
        for trial in 0..300 {
            let rows = 1 + rng.below(6);
            let cols = 1 + rng.below(6);
            let cost = CostMatrix::from_fn(rows, cols, |_, _| {
                // Coarse values make ties common.
                (rng.below(5) as f64) * 0.25
            });
            let pairs = linear_sum_assignment(&cost);
            assert_eq!(pairs.len(), rows.min(cols), "trial {trial}");
            let mut seen_c: Vec<usize> = pairs.iter().map(|p| p.1).collect();
            seen_c.sort_unstable();
            seen_c.dedup();
            assert_eq!(seen_c.len(), pairs.len(), "columns are distinct");
            let got = total(&cost, &pairs);
            assert!((got - brute_force(&cost)).abs() < 1e-12, "trial {trial}");
        }
    }

    /// scipy.optimize.linear_sum_assignment([[4, 1, 3], [2, 0, 5], [3, 2, 2]]) → [1, 0, 2].
    #[test]
    fn matches_scipy_example() {
        let data = [[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]];
        let cost = CostMatrix::from_fn(3, 3, |r, c| data[r][c]);
        assert_eq!(linear_sum_assignment(&cost), vec![(0, 1), (1, 0), (2, 2)]);
    }

    #[test]
    fn infinite_entries_are_avoided_or_infeasible() {
        let inf = f64::INFINITY;
        let cost = CostMatrix::from_fn(2, 2, |r, c| [[inf, 1.0], [2.0, inf]][r][c]);
        assert_eq!(linear_sum_assignment(&cost), vec![(0, 1), (1, 0)]);
        let dead = CostMatrix::from_fn(2, 2, |r, c| [[inf, 1.0], [inf, 2.0]][r][c]);
        assert!(linear_sum_assignment(&dead).is_empty());
    }

    #[test]
    fn limit_leaves_expensive_pairs_unmatched() {
        // IoU costs (1 − IoU); ByteTrack's first association uses limit 0.8.
        let cost = CostMatrix::from_fn(2, 3, |r, c| [[0.1, 0.9, 0.95], [0.85, 0.3, 0.99]][r][c]);
        assert_eq!(assign_with_limit(&cost, 0.8), vec![(0, 0), (1, 1)]);
        assert_eq!(assign_with_limit(&cost, 0.2), vec![(0, 0)]);
        assert!(assign_with_limit(&cost, 0.05).is_empty());
        let nan = CostMatrix::from_fn(1, 1, |_, _| f64::NAN);
        assert!(assign_with_limit(&nan, 0.8).is_empty());
        assert!(assign_with_limit(&CostMatrix::new(0, 4, 0.0), 0.8).is_empty());
    }
}
