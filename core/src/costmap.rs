//! Costmap: surface classes → nav2 costs, then Gaussian smoothing (the paper's planning
//! supplement: "we smooth the produced costmap with a Gaussian filter to encourage the
//! search algorithm to follow pathways that are centered within a given corridor").
//!
//! # Cost values (nav2 convention)
//!
//! `0` free … [`COST_MAX_PASSABLE`] (252) passable at a price, [`COST_INSCRIBED`] (253),
//! [`COST_LETHAL`] (254); 255 ("no information") is never produced here — it only appears
//! in exported `map_server` files. A [`CostTable`] maps each class and "unknown /
//! unobserved" to a cost; unknown must be ≤ 252 so the planner may cross unmapped space at
//! a price, as the paper does. Defaults ([`CostTable::SURFACE_DEFAULT`]): Obstacle 254,
//! Road 150, Pedestrian 5, Crossing 10, unknown 200.
//!
//! # Smoothing
//!
//! [`smooth_in_place`]: separable Gaussian blur of the raw costs, then lethal/inscribed
//! cells (raw ≥ 253) are restored and everything else is clamped to ≤ 252. The blur
//! matches `scipy.ndimage.gaussian_filter(x.astype(float), sigma, mode="reflect",
//! truncate=t)` followed by rounding, to within one cost unit (tested against a committed
//! fixture, `scripts/reference/gaussian_scipy.py`): same kernel (radius
//! `int(truncate·σ + 0.5)`, weights `exp(−x²/2σ²)` normalised), same boundary mode
//! (`reflect`, `d c b a | a b c d`). The radius is at most [`MAX_KERNEL_RADIUS`].
//!
//! Arithmetic is integer after the kernel is built, so host and Cortex-M4 agree bit for
//! bit: the kernel ([`GaussianKernel::new`], `f64` via `libm`, a pure software library)
//! is rounded to Q16 weights whose sum is exactly 65536; the horizontal pass keeps Q7
//! fractions (`u16`, ≤ 32640, so a symmetric pair still fits `u16`), the vertical pass
//! accumulates `u16 × u16` products in `u32` (bounded by 65536 · 32640 + 2²² < 2³²) and
//! rounds once. The 16-bit multiplies vectorise on every target. Error budget versus the
//! float filter: < 0.05 from weight and Q7 rounding plus 0.5 from the final rounding.
//!
//! Memory: the blur runs in place with a ring of `2r+1` horizontally blurred rows
//! (`u16`) and one `u32` accumulator row — [`SmoothScratch<W>`] is
//! `(2·MAX_KERNEL_RADIUS+1)·W·2 + 4·W` bytes (4.75 KiB for W = 128) instead of a second
//! full map.
//!
//! # Usage
//!
//! ```
//! use trackletmapper_core::costmap::{CostTable, Costmap, GaussianKernel, SmoothScratch};
//! use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid};
//!
//! let grid: LogOddsGrid<32, 32, 4> = LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
//! // Firmware: `static COSTS: ... = Costmap::new(CellCoord::new(0, 0));` etc.
//! let mut costs: Costmap<32, 32> = Costmap::new(CellCoord::new(0, 0));
//! let mut scratch: SmoothScratch<32> = SmoothScratch::new();
//! costs.fill_from_grid(&grid, &CostTable::SURFACE_DEFAULT);
//! let kernel = GaussianKernel::new(2.0, 4.0).unwrap();
//! costs.smooth(&kernel, &mut scratch).unwrap();
//! assert_eq!(costs.get(CellCoord::new(3, 3)), Some(200)); // unobserved → unknown cost
//! ```

use crate::grid::{CellCoord, LogOddsGrid};

/// Free space.
pub const COST_FREE: u8 = 0;
/// Highest cost the planner may cross.
pub const COST_MAX_PASSABLE: u8 = 252;
/// nav2 "inscribed inflated obstacle" (impassable for the planner).
pub const COST_INSCRIBED: u8 = 253;
/// nav2 "lethal obstacle".
pub const COST_LETHAL: u8 = 254;
/// nav2 "no information"; only in exported map_server files, never in a [`Costmap`].
pub const COST_NO_INFORMATION: u8 = 255;

/// Largest Gaussian kernel radius (cells) the smoother supports.
pub const MAX_KERNEL_RADIUS: usize = 8;
/// Rows of the smoothing ring buffer (`2 · MAX_KERNEL_RADIUS + 1`).
pub const RING_ROWS: usize = 2 * MAX_KERNEL_RADIUS + 1;

/// Q16 fixed point: kernel weights sum to exactly this.
const WEIGHT_ONE: u32 = 1 << 16;

/// Errors of costmap construction and smoothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CostmapError {
    /// A class cost above 254, or an unknown cost above 252.
    InvalidCost,
    /// σ or truncate not finite and positive (σ = 0 is allowed: identity).
    InvalidKernel,
    /// `int(truncate·σ + 0.5)` exceeds [`MAX_KERNEL_RADIUS`].
    KernelTooWide { radius: usize },
    /// Buffer length does not match `width × height`, a dimension is 0, or the window
    /// extends past `i32` cell coordinates.
    BadDimensions,
    /// A scratch buffer is shorter than required.
    ScratchTooSmall { needed: usize },
}

impl core::fmt::Display for CostmapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CostmapError::InvalidCost => {
                f.write_str("class costs must be <= 254 and the unknown cost <= 252")
            }
            CostmapError::InvalidKernel => {
                f.write_str("sigma and truncate must be finite and non-negative")
            }
            CostmapError::KernelTooWide { radius } => write!(
                f,
                "kernel radius {radius} exceeds the maximum {MAX_KERNEL_RADIUS}"
            ),
            CostmapError::BadDimensions => f.write_str(
                "window empty, not width x height cells, or extending past i32 cell coordinates",
            ),
            CostmapError::ScratchTooSmall { needed } => {
                write!(f, "scratch buffer too small: {needed} elements needed")
            }
        }
    }
}

impl core::error::Error for CostmapError {}

/// Class → cost table for `K` classes plus unknown / unobserved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CostTable<const K: usize> {
    class_costs: [u8; K],
    unknown: u8,
}

impl CostTable<4> {
    /// Obstacle 254 (lethal), Road 150, Pedestrian 5, Crossing 10, unknown/unobserved 200.
    /// With the planner's default `base` of 30 a road step costs 180/35 ≈ 5× a sidewalk step.
    pub const SURFACE_DEFAULT: CostTable<4> = CostTable {
        class_costs: [COST_LETHAL, 150, 5, 10],
        unknown: 200,
    };
}

impl<const K: usize> CostTable<K> {
    /// `class_costs[k]` ≤ 254 for each train id `k`, `unknown` ≤ 252.
    pub const fn new(class_costs: [u8; K], unknown: u8) -> Result<Self, CostmapError> {
        let mut k = 0;
        while k < K {
            if class_costs[k] > COST_LETHAL {
                return Err(CostmapError::InvalidCost);
            }
            k += 1;
        }
        if unknown > COST_MAX_PASSABLE {
            return Err(CostmapError::InvalidCost);
        }
        Ok(CostTable {
            class_costs,
            unknown,
        })
    }

    /// Cost of a class id; `None` (unknown / unobserved) and ids ≥ K give the unknown cost.
    pub fn cost_of(&self, class: Option<u8>) -> u8 {
        match class {
            Some(c) => self
                .class_costs
                .get(usize::from(c))
                .copied()
                .unwrap_or(self.unknown),
            None => self.unknown,
        }
    }

    pub const fn class_costs(&self) -> [u8; K] {
        self.class_costs
    }

    pub const fn unknown_cost(&self) -> u8 {
        self.unknown
    }
}

/// A symmetric 1-D Gaussian kernel in Q16 (centre weight first), radius ≤ 8.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GaussianKernel {
    radius: usize,
    /// `weights[i]` for offset ±i; `weights[0] + 2·Σ_{i≥1} weights[i] == 65536`.
    weights: [u32; MAX_KERNEL_RADIUS + 1],
}

impl GaussianKernel {
    /// The identity (σ = 0).
    pub const IDENTITY: GaussianKernel = GaussianKernel {
        radius: 0,
        weights: {
            let mut w = [0u32; MAX_KERNEL_RADIUS + 1];
            w[0] = WEIGHT_ONE;
            w
        },
    };

    /// scipy's kernel: radius `int(truncate·σ + 0.5)`, weights `exp(−i²/(2σ²))`
    /// normalised, rounded to Q16 with the centre weight taking the rounding remainder.
    pub fn new(sigma: f32, truncate: f32) -> Result<Self, CostmapError> {
        if !sigma.is_finite() || !truncate.is_finite() || sigma < 0.0 || truncate < 0.0 {
            return Err(CostmapError::InvalidKernel);
        }
        let (s, t) = (f64::from(sigma), f64::from(truncate));
        let rf = libm::floor(t * s + 0.5);
        if rf > MAX_KERNEL_RADIUS as f64 {
            return Err(CostmapError::KernelTooWide {
                radius: if rf < 1e9 { rf as usize } else { usize::MAX },
            });
        }
        let radius = rf as usize;
        if radius == 0 || s == 0.0 {
            return Ok(GaussianKernel::IDENTITY);
        }
        let mut phi = [0.0f64; MAX_KERNEL_RADIUS + 1];
        let mut sum = 0.0f64;
        for (i, p) in phi.iter_mut().enumerate().take(radius + 1) {
            let x = i as f64;
            *p = libm::exp(-0.5 * x * x / (s * s));
            sum += if i == 0 { *p } else { 2.0 * *p };
        }
        let mut weights = [0u32; MAX_KERNEL_RADIUS + 1];
        let mut side = 0u32;
        for (w, p) in weights.iter_mut().zip(phi.iter()).skip(1).take(radius) {
            *w = libm::round(*p / sum * f64::from(WEIGHT_ONE)) as u32;
            side = side.saturating_add(*w);
        }
        if side == 0 {
            // σ so small that every off-centre weight rounds to 0: the identity.
            return Ok(GaussianKernel::IDENTITY);
        }
        // The centre weight is the largest, so this never underflows for a real Gaussian,
        // and it is < 65536 (fits the u16 weights the filter multiplies with).
        let centre = WEIGHT_ONE.saturating_sub(side.saturating_mul(2));
        if let Some(w0) = weights.get_mut(0) {
            *w0 = centre;
        }
        if centre.saturating_add(side.saturating_mul(2)) != WEIGHT_ONE {
            return Err(CostmapError::InvalidKernel);
        }
        Ok(GaussianKernel { radius, weights })
    }

    pub const fn radius(&self) -> usize {
        self.radius
    }

    /// Q16 weights for offsets 0..=radius.
    pub fn weights(&self) -> &[u32] {
        self.weights.get(..=self.radius).unwrap_or(&[])
    }
}

/// scipy `reflect` boundary: `d c b a | a b c d | d c b a`, period `2n`.
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    let ni = n as isize;
    // Fast path: at most one reflection (every index a kernel of radius < n touches).
    if (0..ni).contains(&i) {
        return i as usize;
    }
    if (-ni..0).contains(&i) {
        return (-i - 1) as usize;
    }
    if (ni..2 * ni).contains(&i) {
        return (2 * ni - 1 - i) as usize;
    }
    let n2 = (2 * n) as isize;
    let m = i.rem_euclid(n2.max(1)) as usize;
    if m >= n {
        2 * n - 1 - m
    } else {
        m
    }
}

/// Horizontal pass of one row: `out[x] = round_Q7(Σ w·row[reflect(x+i)])` (Q7 result,
/// ≤ 32640). `w` are the Q16 weights as `u16` (radius ≥ 1, so every weight < 65536);
/// `acc` (≥ `row.len()` elements) is scratch. The interior runs as whole-row slice
/// operations, one per tap pair, written as 16 × 16 → 32-bit multiplies so that they
/// vectorise even on baseline x86-64 (SSE2 `pmullw/pmulhuw`); the ≤ r border cells on
/// each side go through the reflect function.
fn blur_row(row: &[u8], out: &mut [u16], acc: &mut [u32], w: &[u16]) {
    let n = row.len();
    let r = w.len().saturating_sub(1);
    let tap = |x: usize| -> u32 {
        let mut sum = 0u32;
        for (i, &wi) in w.iter().enumerate() {
            let a = row
                .get(reflect(x as isize + i as isize, n))
                .copied()
                .unwrap_or(0);
            if i == 0 {
                sum += u32::from(wi) * u32::from(a);
            } else {
                let b = row
                    .get(reflect(x as isize - i as isize, n))
                    .copied()
                    .unwrap_or(0);
                sum += u32::from(wi) * u32::from(u16::from(a) + u16::from(b));
            }
        }
        sum
    };
    let (Some(acc), Some(out)) = (acc.get_mut(..n), out.get_mut(..n)) else {
        return;
    };
    if n > 2 * r {
        let w0 = w.first().copied().unwrap_or(0);
        let inner = n - 2 * r;
        if let (Some(a), Some(c)) = (acc.get_mut(r..r + inner), row.get(r..r + inner)) {
            for (a, &c) in a.iter_mut().zip(c.iter()) {
                *a = u32::from(w0) * u32::from(u16::from(c));
            }
        }
        for (i, &wi) in w.iter().enumerate().skip(1) {
            let (Some(a), Some(p), Some(m)) = (
                acc.get_mut(r..r + inner),
                row.get(r + i..r + i + inner),
                row.get(r - i..r - i + inner),
            ) else {
                continue;
            };
            for ((a, &p), &m) in a.iter_mut().zip(p.iter()).zip(m.iter()) {
                *a += u32::from(wi) * u32::from(u16::from(p) + u16::from(m));
            }
        }
        for x in (0..r).chain(n - r..n) {
            if let Some(a) = acc.get_mut(x) {
                *a = tap(x);
            }
        }
    } else {
        for (x, a) in acc.iter_mut().enumerate() {
            *a = tap(x);
        }
    }
    // Σw·v ≤ 65536·255, so the Q7 value is ≤ 32640 and a pair of them fits u16.
    for (o, &a) in out.iter_mut().zip(acc.iter()) {
        *o = ((a + 256) >> 9) as u16;
    }
}

/// Blurs (`restore == false`) or smooths (`restore == true`: blur, restore raw ≥ 253, clamp
/// the rest to ≤ 252) a row-major `width × height` cost buffer in place.
/// `ring` needs `(2r+1)·width` elements, `acc` needs `width`.
pub fn filter_in_place(
    cells: &mut [u8],
    width: usize,
    height: usize,
    kernel: &GaussianKernel,
    ring: &mut [u16],
    acc: &mut [u32],
    restore: bool,
) -> Result<(), CostmapError> {
    if width == 0 || height == 0 || width.checked_mul(height) != Some(cells.len()) {
        return Err(CostmapError::BadDimensions);
    }
    let r = kernel.radius;
    let rows = 2 * r + 1;
    let ring_len = rows * width;
    if ring.len() < ring_len {
        return Err(CostmapError::ScratchTooSmall { needed: ring_len });
    }
    if acc.len() < width {
        return Err(CostmapError::ScratchTooSmall { needed: width });
    }
    let ring = ring.get_mut(..ring_len).unwrap_or(&mut []);
    let acc = acc.get_mut(..width).unwrap_or(&mut []);
    if r == 0 {
        // Identity kernel: the blur is exact, only restore/clamp remains.
        if restore {
            for c in cells.iter_mut() {
                if *c < COST_INSCRIBED {
                    *c = (*c).min(COST_MAX_PASSABLE);
                }
            }
        }
        return Ok(());
    }
    // Q16 weights as u16 (radius >= 1 guarantees each < 65536).
    let mut w16 = [0u16; MAX_KERNEL_RADIUS + 1];
    for (d, &s) in w16.iter_mut().zip(kernel.weights.iter()) {
        *d = s.min(u32::from(u16::MAX)) as u16;
    }
    let w = w16.get(..=r).unwrap_or(&[]);
    let mut loaded = 0usize; // next source row to blur horizontally into the ring
    for y in 0..height {
        let need = (y + r).min(height - 1);
        while loaded <= need {
            let src = cells
                .get(loaded * width..(loaded + 1) * width)
                .unwrap_or(&[]);
            let slot = (loaded % rows) * width;
            if let Some(dst) = ring.get_mut(slot..slot + width) {
                blur_row(src, dst, acc, w);
            }
            loaded += 1;
        }
        // Vertical pass for output row y, tap pairs ±i together (symmetric kernel).
        let ring_row = |i: isize| -> &[u16] {
            let s = reflect(y as isize + i, height);
            let slot = (s % rows) * width;
            ring.get(slot..slot + width).unwrap_or(&[])
        };
        let w0 = w.first().copied().unwrap_or(0);
        for (a, &v) in acc.iter_mut().zip(ring_row(0).iter()) {
            // 1 << 22: rounding of the final >> 23 (Q7 · Q16 = Q23)
            *a = (1 << 22) + u32::from(w0) * u32::from(v);
        }
        for (i, &wi) in w.iter().enumerate().skip(1) {
            let (p, m) = (ring_row(i as isize), ring_row(-(i as isize)));
            for ((a, &vp), &vm) in acc.iter_mut().zip(p.iter()).zip(m.iter()) {
                // vp + vm ≤ 2·32640 fits u16; Σ ≤ 65536·32640 + 2²² < 2³².
                *a += u32::from(wi) * u32::from(vp + vm);
            }
        }
        if let Some(out) = cells.get_mut(y * width..(y + 1) * width) {
            for (o, &a) in out.iter_mut().zip(acc.iter()) {
                let blurred = (a >> 23).min(255) as u8;
                *o = if !restore {
                    blurred
                } else if *o >= COST_INSCRIBED {
                    *o
                } else {
                    blurred.min(COST_MAX_PASSABLE)
                };
            }
        }
    }
    Ok(())
}

/// Smooths a row-major cost buffer in place: blur, restore lethal, clamp to ≤ 252.
pub fn smooth_in_place(
    cells: &mut [u8],
    width: usize,
    height: usize,
    kernel: &GaussianKernel,
    ring: &mut [u16],
    acc: &mut [u32],
) -> Result<(), CostmapError> {
    filter_in_place(cells, width, height, kernel, ring, acc, true)
}

/// A borrowed row-major costmap with its global origin (what the planner reads).
#[derive(Clone, Copy, Debug)]
pub struct CostView<'a> {
    origin: CellCoord,
    width: usize,
    height: usize,
    cells: &'a [u8],
}

impl<'a> CostView<'a> {
    /// `cells.len()` must equal `width × height` (both ≥ 1), and every cell of the window
    /// must have a global coordinate in `i32` (a window past `i32::MAX` would wrap).
    pub fn new(
        origin: CellCoord,
        width: usize,
        height: usize,
        cells: &'a [u8],
    ) -> Result<Self, CostmapError> {
        if width == 0
            || height == 0
            || width > i32::MAX as usize
            || height > i32::MAX as usize
            || width.checked_mul(height) != Some(cells.len())
            || i64::from(origin.x) + (width as i64 - 1) > i64::from(i32::MAX)
            || i64::from(origin.y) + (height as i64 - 1) > i64::from(i32::MAX)
        {
            return Err(CostmapError::BadDimensions);
        }
        Ok(CostView {
            origin,
            width,
            height,
            cells,
        })
    }

    pub const fn origin(&self) -> CellCoord {
        self.origin
    }
    pub const fn width(&self) -> usize {
        self.width
    }
    pub const fn height(&self) -> usize {
        self.height
    }
    pub const fn cells(&self) -> &'a [u8] {
        self.cells
    }

    /// Local (x, y) of a global cell, if inside.
    pub fn local(&self, cell: CellCoord) -> Option<(usize, usize)> {
        let dx = i64::from(cell.x) - i64::from(self.origin.x);
        let dy = i64::from(cell.y) - i64::from(self.origin.y);
        if dx < 0 || dy < 0 || dx >= self.width as i64 || dy >= self.height as i64 {
            return None;
        }
        Some((dx as usize, dy as usize))
    }

    /// Global cell of a local (x, y); in range for every local cell of the window, which
    /// `new` guarantees fits in `i32`.
    pub fn global(&self, x: usize, y: usize) -> CellCoord {
        CellCoord::new(
            self.origin.x.wrapping_add(x as i32),
            self.origin.y.wrapping_add(y as i32),
        )
    }

    pub fn get(&self, cell: CellCoord) -> Option<u8> {
        let (x, y) = self.local(cell)?;
        self.cells.get(y * self.width + x).copied()
    }
}

/// Scratch for [`Costmap::smooth`] on a map `W` cells wide (ring of 17 rows + accumulator).
#[derive(Clone)]
pub struct SmoothScratch<const W: usize> {
    ring: [[u16; W]; RING_ROWS],
    acc: [u32; W],
}

impl<const W: usize> SmoothScratch<W> {
    pub const fn new() -> Self {
        SmoothScratch {
            ring: [[0; W]; RING_ROWS],
            acc: [0; W],
        }
    }
}

impl<const W: usize> Default for SmoothScratch<W> {
    fn default() -> Self {
        Self::new()
    }
}

/// A `W × H` costmap in window-local row-major order, with the global cell of its (0, 0).
#[derive(Clone)]
pub struct Costmap<const W: usize, const H: usize> {
    origin: CellCoord,
    cells: [[u8; W]; H],
}

impl<const W: usize, const H: usize> Costmap<W, H> {
    /// All cells free. `const`, for `static` placement.
    pub const fn new(origin: CellCoord) -> Self {
        Self::filled(origin, COST_FREE)
    }

    pub const fn filled(origin: CellCoord, cost: u8) -> Self {
        Costmap {
            origin,
            cells: [[cost; W]; H],
        }
    }

    pub const fn origin(&self) -> CellCoord {
        self.origin
    }

    pub fn set_origin(&mut self, origin: CellCoord) {
        self.origin = origin;
    }

    /// Raw costs of the grid's window: the class (argmax) of each cell through `table`,
    /// unobserved cells at the unknown cost. Takes over the grid's origin.
    pub fn fill_from_grid<const K: usize>(
        &mut self,
        grid: &LogOddsGrid<W, H, K>,
        table: &CostTable<K>,
    ) {
        self.origin = grid.origin();
        for (ly, row) in self.cells.iter_mut().enumerate() {
            for (lx, c) in row.iter_mut().enumerate() {
                let cell = CellCoord::new(
                    self.origin.x.wrapping_add(lx as i32),
                    self.origin.y.wrapping_add(ly as i32),
                );
                let class = grid.class_at(cell).ok().flatten();
                *c = table.cost_of(class);
            }
        }
    }

    /// Blur, restore lethal, clamp others to ≤ 252.
    pub fn smooth(
        &mut self,
        kernel: &GaussianKernel,
        scratch: &mut SmoothScratch<W>,
    ) -> Result<(), CostmapError> {
        smooth_in_place(
            self.cells.as_flattened_mut(),
            W,
            H,
            kernel,
            scratch.ring.as_flattened_mut(),
            &mut scratch.acc,
        )
    }

    /// Cost of a global cell, `None` outside.
    pub fn get(&self, cell: CellCoord) -> Option<u8> {
        self.view().ok()?.get(cell)
    }

    /// Sets the cost of a global cell; returns false outside.
    pub fn set(&mut self, cell: CellCoord, cost: u8) -> bool {
        let dx = i64::from(cell.x) - i64::from(self.origin.x);
        let dy = i64::from(cell.y) - i64::from(self.origin.y);
        if dx < 0 || dy < 0 || dx >= W as i64 || dy >= H as i64 {
            return false;
        }
        match self
            .cells
            .get_mut(dy as usize)
            .and_then(|r| r.get_mut(dx as usize))
        {
            Some(c) => {
                *c = cost;
                true
            }
            None => false,
        }
    }

    /// Row-major costs (`W × H`).
    pub fn as_slice(&self) -> &[u8] {
        self.cells.as_flattened()
    }

    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        self.cells.as_flattened_mut()
    }

    /// The borrowed view the planner takes.
    pub fn view(&self) -> Result<CostView<'_>, CostmapError> {
        CostView::new(self.origin, W, H, self.cells.as_flattened())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn kernel_weights_sum_to_one_and_match_scipy_radius() {
        for (sigma, truncate, radius) in [(1.0f32, 4.0f32, 4usize), (2.0, 4.0, 8), (1.5, 3.0, 5)] {
            let k = GaussianKernel::new(sigma, truncate).unwrap();
            assert_eq!(k.radius(), radius);
            let w = k.weights();
            let total: u32 = w[0] + 2 * w[1..].iter().sum::<u32>();
            assert_eq!(total, 65536);
            assert!(w.windows(2).all(|p| p[0] >= p[1]));
        }
        assert_eq!(
            GaussianKernel::new(2.5, 4.0),
            Err(CostmapError::KernelTooWide { radius: 10 })
        );
        assert_eq!(GaussianKernel::new(0.0, 4.0), Ok(GaussianKernel::IDENTITY));
        assert!(GaussianKernel::new(f32::NAN, 4.0).is_err());
    }

    #[test]
    fn identity_and_constant_fields_are_preserved() {
        let mut cells = [7u8; 35];
        cells[3] = 254;
        let mut ring = [0u16; 17 * 7];
        let mut acc = [0u32; 7];
        let before = cells;
        filter_in_place(
            &mut cells,
            7,
            5,
            &GaussianKernel::IDENTITY,
            &mut ring,
            &mut acc,
            false,
        )
        .unwrap();
        assert_eq!(cells, before);
        let mut flat = [123u8; 35];
        let k = GaussianKernel::new(2.0, 4.0).unwrap();
        filter_in_place(&mut flat, 7, 5, &k, &mut ring, &mut acc, false).unwrap();
        assert!(flat.iter().all(|&v| v == 123));
    }

    #[test]
    fn smoothing_restores_lethal_and_clamps() {
        let mut cells = [0u8; 100];
        for c in cells.iter_mut().take(50) {
            *c = 254;
        }
        let k = GaussianKernel::new(1.0, 4.0).unwrap();
        let mut ring = [0u16; 17 * 10];
        let mut acc = [0u32; 10];
        smooth_in_place(&mut cells, 10, 10, &k, &mut ring, &mut acc).unwrap();
        assert!(cells[..50].iter().all(|&v| v == 254));
        assert!(cells[50..].iter().all(|&v| v <= 252));
        assert!(cells[50] > 50 && cells[99] < 5);
        assert_eq!(
            smooth_in_place(&mut cells, 10, 9, &k, &mut ring, &mut acc),
            Err(CostmapError::BadDimensions)
        );
        assert_eq!(
            smooth_in_place(&mut cells, 10, 10, &k, &mut ring[..10], &mut acc),
            Err(CostmapError::ScratchTooSmall { needed: 90 })
        );
    }

    #[test]
    fn cost_table_validation() {
        assert!(CostTable::new([0u8, 1, 2, 254], 252).is_ok());
        assert_eq!(
            CostTable::new([0u8, 1], 253),
            Err(CostmapError::InvalidCost)
        );
        assert_eq!(
            CostTable::new([255u8, 1], 3),
            Err(CostmapError::InvalidCost)
        );
        let t = CostTable::SURFACE_DEFAULT;
        assert_eq!(t.cost_of(Some(0)), 254);
        assert_eq!(t.cost_of(None), 200);
        assert_eq!(t.cost_of(Some(9)), 200);
    }
}
