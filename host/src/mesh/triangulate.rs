//! # Triangulation of the observed map cells
//!
//! One vertex per observed cell, at the cell centre (`grid::cell_centre_metres`) and the
//! cell's ground height; triangles from the **regular-grid rule**: every 2 × 2 block of
//! cells whose four cells are observed gives two triangles, a block with exactly three
//! observed gives one, a block with fewer gives none. Unobserved cells therefore never get
//! a triangle across them, and no triangle is ever longer than a block diagonal.
//!
//! Why not Delaunay (e.g. `spade`)? The cells lie on a lattice: every 2 × 2 block is a
//! co-circular quad, so Delaunay is degenerate there and its diagonal is an arbitrary
//! by-product of insertion order and round-off; it also triangulates the convex hull, so it
//! would bridge every unobserved gap and need an extra edge-length rule to drop those
//! triangles again; and it costs O(n log n) in a general-purpose structure. The block rule
//! is linear after one integer sort, exact, and lets us choose the diagonal on purpose.
//!
//! **Diagonal.** With the block's cells `a = (x, y)`, `b = (x+1, y)`, `c = (x+1, y+1)`,
//! `d = (x, y+1)` (counter-clockwise seen from +z), the diagonal joins the pair whose
//! heights differ less: `a–c` if `|h_a − h_c| ≤ |h_b − h_d|` (ties to `a–c`), else `b–d`.
//! At a curb corner this keeps the plateau flat and puts the step into one triangle
//! instead of folding both. Two triangles `(a, b, c), (a, c, d)` or `(a, b, d), (b, c, d)`;
//! with one cell missing, the other three in the same cyclic order. All faces are
//! counter-clockwise seen from +z (cell x grows with world x, cell y with world y).
//!
//! **Order.** Vertices are sorted by cell `(y, x)`; faces by their block's `(y, x)` (the
//! block's lower-left cell), the two of a block in the order written above. Input may be in
//! any order; a cell given twice is an error ([`MeshError::DuplicateCell`]) rather than
//! last-wins, since it means the caller's map is inconsistent. Non-finite heights or
//! probabilities are errors too. Cells at the `i32` limits simply have no neighbour past
//! the limit. Empty input gives an empty mesh.

use serde::{Deserialize, Serialize};
use trackletmapper_core::classes::NUM_CLASSES;
use trackletmapper_core::grid::{cell_centre_metres, CellCoord};

use super::{MeshError, SemanticMesh};

/// One observed map cell: where it is, its ground height and its fused class distribution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshCell {
    /// Global cell coordinate.
    pub cell: CellCoord,
    /// Ground height of the cell (world z, metres).
    pub height_m: f64,
    /// Class probabilities, train-id order.
    pub probabilities: [f32; NUM_CLASSES],
}

/// The map's metric frame: cell `(i, j)` has its centre at
/// `(origin_x + (i + 0.5) · cell_size, origin_y + (j + 0.5) · cell_size)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridFrame {
    pub origin_x: f64,
    pub origin_y: f64,
    pub cell_size: f64,
}

impl GridFrame {
    fn validate(&self) -> Result<(), MeshError> {
        for (field, value) in [("origin_x", self.origin_x), ("origin_y", self.origin_y)] {
            if !value.is_finite() {
                return Err(MeshError::BadFrame {
                    field,
                    value,
                    expected: "a finite number",
                });
            }
        }
        if !(self.cell_size.is_finite() && self.cell_size > 0.0) {
            return Err(MeshError::BadFrame {
                field: "cell_size",
                value: self.cell_size,
                expected: "a finite number > 0",
            });
        }
        Ok(())
    }
}

/// Triangulates the observed cells (see the module doc for the rule and the orders).
pub fn triangulate(cells: &[MeshCell], frame: &GridFrame) -> Result<SemanticMesh, MeshError> {
    frame.validate()?;
    // Faces index vertices as u32 (and the PLY as i32): refuse what they cannot address.
    let max = i32::MAX as usize;
    if cells.len() > max {
        return Err(MeshError::TooManyVertices {
            count: cells.len(),
            max,
        });
    }
    for c in cells {
        let (x, y) = (c.cell.x, c.cell.y);
        if !c.height_m.is_finite() {
            return Err(MeshError::NonFiniteCell {
                x,
                y,
                field: "height_m",
                value: c.height_m,
            });
        }
        if let Some(p) = c.probabilities.iter().find(|p| !p.is_finite()) {
            return Err(MeshError::NonFiniteCell {
                x,
                y,
                field: "probabilities",
                value: f64::from(*p),
            });
        }
    }

    let mut sorted: Vec<&MeshCell> = cells.iter().collect();
    // Maps usually arrive row-major already; pdqsort is linear on sorted runs.
    sorted.sort_unstable_by_key(|c| (c.cell.y, c.cell.x));
    if let Some(pair) = sorted.windows(2).find(|w| w[0].cell == w[1].cell) {
        return Err(MeshError::DuplicateCell {
            x: pair[0].cell.x,
            y: pair[0].cell.y,
        });
    }

    let mut mesh = SemanticMesh {
        positions: Vec::with_capacity(sorted.len()),
        probabilities: Vec::with_capacity(sorted.len()),
        faces: Vec::with_capacity(2 * sorted.len()),
    };
    for c in &sorted {
        mesh.positions.push([
            cell_centre_metres(c.cell.x, frame.origin_x, frame.cell_size),
            cell_centre_metres(c.cell.y, frame.origin_y, frame.cell_size),
            c.height_m,
        ]);
        mesh.probabilities.push(c.probabilities);
    }

    // Rows: maximal runs of equal y in the sorted order, as index ranges.
    let mut rows: Vec<(i32, usize, usize)> = Vec::new();
    let mut start = 0;
    for i in 1..=sorted.len() {
        if i == sorted.len() || sorted[i].cell.y != sorted[start].cell.y {
            rows.push((sorted[start].cell.y, start, i));
            start = i;
        }
    }

    let xs: Vec<i32> = sorted.iter().map(|c| c.cell.x).collect();
    let heights: Vec<f64> = sorted.iter().map(|c| c.height_m).collect();
    for (r, &(y, lo, hi)) in rows.iter().enumerate() {
        // The row above, if it is y + 1 (checked: y may be i32::MAX).
        let upper = match (rows.get(r + 1), y.checked_add(1)) {
            (Some(&(uy, ulo, uhi)), Some(y1)) if uy == y1 => Some((ulo, uhi)),
            _ => None,
        };
        let Some((ulo, uhi)) = upper else {
            continue;
        };
        let mut up = Seek::new(&xs, ulo, uhi);
        for i in lo..hi {
            let x = xs[i];
            // In a sorted row without duplicates the left/right neighbours are adjacent.
            let left = (i > lo && x.checked_sub(1) == Some(xs[i - 1])).then(|| i - 1);
            let right = (i + 1 < hi && x.checked_add(1) == Some(xs[i + 1])).then_some(i + 1);
            // A block with ≥ 3 observed cells has a or b observed: visit it from a, or
            // from b when a is missing (then a's x was not a cell, so the previous
            // cell's queries stopped at or below x − 1): upper-row queries never decrease.
            if let (Some(xm), None) = (x.checked_sub(1), left) {
                emit_block(
                    &mut mesh.faces,
                    &heights,
                    [None, Some(i), up.find(xm), up.find(x)],
                );
            }
            if let Some(xp) = x.checked_add(1) {
                let (d, c) = (up.find(x), up.find(xp));
                emit_block(&mut mesh.faces, &heights, [Some(i), right, d, c]);
            }
        }
    }
    Ok(mesh)
}

/// Lookup of x values in one sorted, duplicate-free row `xs[lo..hi]` with a cursor that
/// only moves forward: amortised O(1) per query, valid while queries never decrease.
struct Seek<'a> {
    xs: &'a [i32],
    at: usize,
    hi: usize,
}

impl<'a> Seek<'a> {
    fn new(xs: &'a [i32], lo: usize, hi: usize) -> Self {
        Seek { xs, at: lo, hi }
    }

    /// Index of `x` in the row, if present.
    fn find(&mut self, x: i32) -> Option<usize> {
        while self.at < self.hi && self.xs[self.at] < x {
            self.at += 1;
        }
        (self.at < self.hi && self.xs[self.at] == x).then_some(self.at)
    }
}

/// Emits the triangles of one block, given its cells in the order `[a, b, d, c]`
/// (lower-left, lower-right, upper-left, upper-right) as vertex indices if observed.
fn emit_block(faces: &mut Vec<[u32; 3]>, heights: &[f64], block: [Option<usize>; 4]) {
    let [a, b, d, c] = block;
    // Vertex counts were checked to fit i32, so these casts are lossless.
    let v = |i: usize| i as u32;
    match (a, b, c, d) {
        (Some(a), Some(b), Some(c), Some(d)) => {
            if (heights[a] - heights[c]).abs() <= (heights[b] - heights[d]).abs() {
                faces.push([v(a), v(b), v(c)]);
                faces.push([v(a), v(c), v(d)]);
            } else {
                faces.push([v(a), v(b), v(d)]);
                faces.push([v(b), v(c), v(d)]);
            }
        }
        (None, Some(b), Some(c), Some(d)) => faces.push([v(b), v(c), v(d)]),
        (Some(a), None, Some(c), Some(d)) => faces.push([v(a), v(c), v(d)]),
        (Some(a), Some(b), None, Some(d)) => faces.push([v(a), v(b), v(d)]),
        (Some(a), Some(b), Some(c), None) => faces.push([v(a), v(b), v(c)]),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME: GridFrame = GridFrame {
        origin_x: 10.0,
        origin_y: -4.0,
        cell_size: 0.5,
    };

    fn cell(x: i32, y: i32, h: f64) -> MeshCell {
        MeshCell {
            cell: CellCoord::new(x, y),
            height_m: h,
            probabilities: [0.1, 0.6, 0.2, 0.1],
        }
    }

    fn signed_area(mesh: &SemanticMesh, f: [u32; 3]) -> f64 {
        let [p, q, r] = f.map(|i| mesh.positions[i as usize]);
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    }

    #[test]
    fn empty_input_gives_empty_mesh() {
        let mesh = triangulate(&[], &FRAME).unwrap();
        assert_eq!(mesh, SemanticMesh::default());
    }

    #[test]
    fn three_cells_give_one_ccw_face_at_cell_centres() {
        // Missing the upper-right cell of the block at (-3, 7); input unsorted.
        let cells = [cell(-3, 8, 0.3), cell(-2, 7, 0.2), cell(-3, 7, 0.1)];
        let mesh = triangulate(&cells, &FRAME).unwrap();
        assert_eq!(
            mesh.positions,
            vec![[8.75, -0.25, 0.1], [9.25, -0.25, 0.2], [8.75, 0.25, 0.3]]
        );
        assert_eq!(mesh.faces, vec![[0, 1, 2]]);
        assert!(signed_area(&mesh, mesh.faces[0]) > 0.0);
        for missing in 0..4 {
            let mut block = vec![
                cell(0, 0, 0.0),
                cell(1, 0, 0.0),
                cell(0, 1, 0.0),
                cell(1, 1, 0.0),
            ];
            block.remove(missing);
            let mesh = triangulate(&block, &FRAME).unwrap();
            assert_eq!(mesh.faces.len(), 1, "missing {missing}");
            assert!(signed_area(&mesh, mesh.faces[0]) > 0.0, "missing {missing}");
        }
    }

    #[test]
    fn no_face_across_a_gap() {
        // Two 2×2 blocks separated by an unobserved column x = 2.
        let mut cells = Vec::new();
        for y in 0..2 {
            for x in [0, 1, 3, 4] {
                cells.push(cell(x, y, 0.0));
            }
        }
        let mesh = triangulate(&cells, &FRAME).unwrap();
        assert_eq!(mesh.faces.len(), 4);
        for f in &mesh.faces {
            let xs = f.map(|i| mesh.positions[i as usize][0]);
            let span = xs.iter().cloned().fold(f64::MIN, f64::max)
                - xs.iter().cloned().fold(f64::MAX, f64::min);
            assert!(span <= FRAME.cell_size + 1e-12, "face {f:?} spans the gap");
        }
        // Two cells only touching diagonally: no face.
        let mesh = triangulate(&[cell(0, 0, 0.0), cell(1, 1, 0.0)], &FRAME).unwrap();
        assert!(mesh.faces.is_empty());
    }

    #[test]
    fn l_shape() {
        // ###
        // #..
        // #..   (y grows upwards): blocks (0,0): a, d only → none; (0,1): a, d, c →1 face;
        //       (1,1): d, c → none.
        let cells = [
            cell(0, 0, 0.0),
            cell(0, 1, 0.0),
            cell(0, 2, 0.0),
            cell(1, 2, 0.0),
            cell(2, 2, 0.0),
        ];
        let mesh = triangulate(&cells, &FRAME).unwrap();
        // Sorted (y, x): 0:(0,0) 1:(0,1) 2:(0,2) 3:(1,2) 4:(2,2).
        assert_eq!(mesh.faces, vec![[1, 3, 2]]);
        // A fuller L: 3×3 minus the 2×2 upper-right block.
        let mut cells = Vec::new();
        for y in 0..3 {
            for x in 0..3 {
                if !(x >= 1 && y >= 1) {
                    cells.push(cell(x, y, 0.0));
                }
            }
        }
        let mesh = triangulate(&cells, &FRAME).unwrap();
        // Blocks: (0,0) has a,b,d → 1; (1,0) has a,b → 0; (0,1) has a,d → 0.
        assert_eq!(mesh.faces.len(), 1);
    }

    #[test]
    fn diagonal_follows_the_smaller_height_step() {
        // Curb corner: a low, the rest on the plateau → diagonal b–d, plateau triangle flat.
        let cells = [
            cell(0, 0, 0.0),
            cell(1, 0, 0.15),
            cell(0, 1, 0.15),
            cell(1, 1, 0.15),
        ];
        let mesh = triangulate(&cells, &FRAME).unwrap();
        // Sorted: a=0, b=1, d=2, c=3.
        assert_eq!(mesh.faces, vec![[0, 1, 2], [1, 3, 2]]);
        // Flat: ties to a–c.
        let flat = cells.map(|c| MeshCell { height_m: 0.0, ..c });
        let mesh = triangulate(&flat, &FRAME).unwrap();
        assert_eq!(mesh.faces, vec![[0, 1, 3], [0, 3, 2]]);
        for f in &mesh.faces {
            assert!(signed_area(&mesh, *f) > 0.0);
        }
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let dup = [cell(1, 1, 0.0), cell(0, 0, 0.0), cell(1, 1, 0.2)];
        assert!(matches!(
            triangulate(&dup, &FRAME),
            Err(MeshError::DuplicateCell { x: 1, y: 1 })
        ));
        assert!(matches!(
            triangulate(&[cell(0, 0, f64::NAN)], &FRAME),
            Err(MeshError::NonFiniteCell {
                field: "height_m",
                ..
            })
        ));
        let bad_frame = GridFrame {
            cell_size: 0.0,
            ..FRAME
        };
        assert!(matches!(
            triangulate(&[cell(0, 0, 0.0)], &bad_frame),
            Err(MeshError::BadFrame {
                field: "cell_size",
                ..
            })
        ));
        // Cells at the i32 limits: no overflow, blocks across the limit simply absent.
        let m = i32::MAX;
        let n = i32::MIN;
        let edge = [
            cell(m, m, 0.0),
            cell(m - 1, m, 0.0),
            cell(m, m - 1, 0.0),
            cell(m - 1, m - 1, 0.0),
            cell(n, n, 0.0),
            cell(n + 1, n, 0.0),
            cell(n, n + 1, 0.0),
        ];
        let mesh = triangulate(&edge, &FRAME).unwrap();
        assert_eq!(mesh.faces.len(), 3);
        mesh.validate().unwrap();
    }

    /// Independent implementation: every block of the bounding box, by hash lookups.
    fn brute_force(cells: &[MeshCell]) -> Vec<[u32; 3]> {
        use std::collections::HashMap;
        let mut sorted: Vec<(i32, i32, f64)> = cells
            .iter()
            .map(|c| (c.cell.y, c.cell.x, c.height_m))
            .collect();
        sorted.sort_by_key(|&(y, x, _)| (y, x));
        let index: HashMap<(i32, i32), (u32, f64)> = sorted
            .iter()
            .enumerate()
            .map(|(i, &(y, x, h))| ((x, y), (i as u32, h)))
            .collect();
        let mut faces = Vec::new();
        let (Some(&(y0, _, _)), Some(&(y1, _, _))) = (sorted.first(), sorted.last()) else {
            return faces;
        };
        let x0 = sorted.iter().map(|c| c.1).min().unwrap();
        let x1 = sorted.iter().map(|c| c.1).max().unwrap();
        for y in y0 - 1..=y1 {
            for x in x0 - 1..=x1 {
                let get = |dx, dy| index.get(&(x + dx, y + dy)).copied();
                let (a, b, c, d) = (get(0, 0), get(1, 0), get(1, 1), get(0, 1));
                match (a, b, c, d) {
                    (Some(a), Some(b), Some(c), Some(d)) => {
                        if (a.1 - c.1).abs() <= (b.1 - d.1).abs() {
                            faces.push([a.0, b.0, c.0]);
                            faces.push([a.0, c.0, d.0]);
                        } else {
                            faces.push([a.0, b.0, d.0]);
                            faces.push([b.0, c.0, d.0]);
                        }
                    }
                    (None, Some(b), Some(c), Some(d)) => faces.push([b.0, c.0, d.0]),
                    (Some(a), None, Some(c), Some(d)) => faces.push([a.0, c.0, d.0]),
                    (Some(a), Some(b), None, Some(d)) => faces.push([a.0, b.0, d.0]),
                    (Some(a), Some(b), Some(c), None) => faces.push([a.0, b.0, c.0]),
                    _ => {}
                }
            }
        }
        faces
    }

    proptest::proptest! {
        #[test]
        fn equals_brute_force_on_random_cell_sets(
            occupied in proptest::collection::vec(proptest::bool::weighted(0.7), 0..144),
            heights in proptest::collection::vec(-2i8..=2, 144),
            shift in (-1000i32..1000, -1000i32..1000),
        ) {
            let cells: Vec<MeshCell> = occupied
                .iter()
                .enumerate()
                .filter(|(_, &o)| o)
                .map(|(k, _)| {
                    let (x, y) = ((k % 12) as i32 + shift.0, (k / 12) as i32 + shift.1);
                    cell(x, y, f64::from(heights[k]) * 0.1)
                })
                .rev() // any input order
                .collect();
            let mesh = triangulate(&cells, &FRAME).unwrap();
            proptest::prop_assert_eq!(&mesh.faces, &brute_force(&cells));
            for f in &mesh.faces {
                proptest::prop_assert!(signed_area(&mesh, *f) > 0.0);
            }
        }
    }
}
