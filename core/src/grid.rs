//! Rolling fixed-size log-odds map of surface classes (the paper's §3.3 belief update).
//!
//! # Model
//!
//! Every map cell holds, per class `k`, the paper's log-odds belief `h_k`. The update is
//! `h_{t+1} = h_t + (l_t − h_0)` with `l = ln(p/(1−p))` and `h_0 = ln(1/(K−1))` the
//! log-odds of the uniform prior; afterwards `softmax(h)` gives class probabilities and
//! the argmax the class. We store the *evidence* `d = h − h_0` (0 for a fresh cell), so
//! the update is `d += l − h_0`, and we clamp `d` to a configurable interval
//! `[clamp_min, clamp_max]` after every step, as OctoMap clamps occupancy log-odds, so a
//! cell that has seen the same class many times can still change its mind. Softmax and
//! argmax are invariant to the common shift `h_0`, so they are computed on `d` directly.
//! Clamping makes the result order-dependent: observations are applied strictly in the
//! order given.
//!
//! # Fixed point and memory
//!
//! `d` is an `i8` in units of 1/16 nat ([`crate::quant::LOGODDS_SCALE`]), range ±7.94 nats
//! (probabilities up to 1 − 3·10⁻⁴ against a uniform rest). Observations arrive as the
//! wire codes of [`crate::quant`], which are evidence values in exactly these units, so an
//! update is `K` saturating integer additions with **no rounding**: the fixed-point map
//! equals the `f64` evaluation of the paper's rule on the dequantised probabilities up to
//! `f64` round-off (tested), and host and firmware agree bit for bit. The only precision
//! loss is the quantisation of each observation to the nearest 1/16 nat (≤ 1/32 nat).
//! `i8` rather than `i16` halves the dominant RAM term: the default coprocessor map
//! (128 × 128 cells, 4 classes) is 64 KiB of evidence plus 16 KiB of `u8` observation
//! counts (saturating at 255), which is what lets map + costmap + planner fit the 192 KiB
//! stretch budget (see `docs/BENCHMARKS.md`).
//!
//! # Window and addressing
//!
//! Cells are addressed by **global** integer coordinates ([`CellCoord`], `i32`) everywhere,
//! the wire included. A grid covers the window `[origin.x, origin.x + W) × [origin.y,
//! origin.y + H)`. Storage is a ring buffer: global cell `(x, y)` lives in slot
//! `(x mod W, y mod H)` (Euclidean modulo), so moving the window ([`LogOddsGrid::roll_to`],
//! [`LogOddsGrid::recenter`]) never moves memory; it only clears the slots of the cells
//! that leave (they become the slots of the cells that enter). Conversion from metres is
//! `floor((x − origin) / cell_size)` ([`cell_from_metres`]), done once, on the host, in `f64`;
//! it is correct for negative coordinates (−0.1 m with 0.2 m cells is cell −1).
//!
//! # Merge
//!
//! Two grids combine as `h = h_0 + (h_a − h_0) + (h_b − h_0)`, i.e. `d = d_a + d_b`
//! (saturating, then clamped), counts add (saturating), over the cells both windows hold
//! ([`LogOddsGrid::merge`]). Merge is commutative, and associative whenever no
//! intermediate sum saturates (tested), so maps can be built in shards and reduced.
//!
//! # Ground height
//!
//! [`HeightGrid`] is a separate, optional layer (running mean of `i16` millimetres per cell
//! with its own saturating count) with the same window and ring addressing; the host keeps
//! one beside each semantic tile to build a non-planar mesh ([`SurfaceGrid`] bundles both),
//! the coprocessor leaves it out.
//!
//! # Usage
//!
//! ```
//! use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid};
//! use trackletmapper_core::quant;
//!
//! // In firmware: `static MAP: Mutex<RefCell<LogOddsGrid<128, 128, 4>>> = ...(LogOddsGrid::new(..))`.
//! let mut map: LogOddsGrid<16, 16, 4> =
//!     LogOddsGrid::new(CellCoord::new(-8, -8), GridConfig::DEFAULT);
//! let cell = CellCoord::new(-3, 2);
//! let codes = quant::quantize_distribution::<4>(&[0.05, 0.1, 0.8, 0.05]);
//! map.fuse(cell, &codes).unwrap();
//! assert_eq!(map.class_at(cell), Ok(Some(2)));       // pedestrian
//! assert_eq!(map.class_at(CellCoord::new(0, 0)), Ok(None)); // unobserved = unknown
//! map.recenter(CellCoord::new(100, 100));               // the robot moved far: all cleared
//! assert!(map.class_at(cell).is_err());
//! ```

use crate::classes::UNKNOWN_ID;
use crate::quant::{evidence_of_code, LOGODDS_SCALE};

/// A global map cell (integer coordinates; x forward/east, y left/north of the map origin).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
    postcard::experimental::max_size::MaxSize,
)]
pub struct CellCoord {
    pub x: i32,
    pub y: i32,
}

impl CellCoord {
    pub const fn new(x: i32, y: i32) -> Self {
        CellCoord { x, y }
    }
}

/// Errors of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridError {
    /// The cell is not inside the grid's current window.
    OutsideWindow,
    /// Clamp bounds must satisfy `clamp_min <= 0 <= clamp_max`.
    InvalidClamp,
    /// A metric conversion got a non-finite value or a non-positive cell size.
    InvalidMetric,
    /// A metric conversion fell outside the `i32` cell range.
    CoordinateOutOfRange,
}

impl core::fmt::Display for GridError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = match self {
            GridError::OutsideWindow => "cell is outside the grid window",
            GridError::InvalidClamp => "clamp bounds must satisfy clamp_min <= 0 <= clamp_max",
            GridError::InvalidMetric => "non-finite coordinate or non-positive cell size",
            GridError::CoordinateOutOfRange => "coordinate is outside the i32 cell range",
        };
        f.write_str(s)
    }
}

impl core::error::Error for GridError {}

/// Float → cell conversion: `floor((x − origin) / cell_size)` in `f64` (host side, done
/// once per point). Correct for negative values; errors on non-finite input, a
/// non-positive cell size, or a result outside `i32`.
pub fn cell_from_metres(x: f64, origin: f64, cell_size: f64) -> Result<i32, GridError> {
    if !x.is_finite() || !origin.is_finite() || !cell_size.is_finite() || cell_size <= 0.0 {
        return Err(GridError::InvalidMetric);
    }
    let c = libm::floor((x - origin) / cell_size);
    if !(c >= f64::from(i32::MIN) && c <= f64::from(i32::MAX)) {
        return Err(GridError::CoordinateOutOfRange);
    }
    Ok(c as i32)
}

/// The metric centre of cell `c` along one axis: `origin + (c + 0.5) · cell_size`.
pub fn cell_centre_metres(c: i32, origin: f64, cell_size: f64) -> f64 {
    origin + (f64::from(c) + 0.5) * cell_size
}

/// Clamp bounds of the accumulated evidence `d = h − h_0`, in 1/16-nat units.
///
/// Stored as offsets from the default bounds so that [`GridConfig::DEFAULT`] — and hence a
/// `LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT)` — is all zero bits: a
/// `static` grid then lands in `.bss` rather than costing its size in flash (`.data`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridConfig {
    /// `clamp_min − DEFAULT_MIN` (in −32 ..= 96).
    min_offset: i8,
    /// `clamp_max − DEFAULT_MAX` (in −96 ..= 31).
    max_offset: i8,
}

const DEFAULT_MIN: i8 = -96;
const DEFAULT_MAX: i8 = 96;

impl GridConfig {
    /// Default: `d ∈ [−6, +6]` nats (±96 units). One confident observation (p ≈ 0.95,
    /// ≈ +4 nats) nearly saturates a class, and two contradicting confident observations
    /// flip a saturated cell.
    pub const DEFAULT: GridConfig = GridConfig {
        min_offset: 0,
        max_offset: 0,
    };

    /// Bounds in 1/16-nat units; requires `clamp_min <= 0 <= clamp_max`.
    pub const fn new(clamp_min: i8, clamp_max: i8) -> Result<Self, GridError> {
        if clamp_min > 0 || clamp_max < 0 {
            return Err(GridError::InvalidClamp);
        }
        // −128 ..= 0 minus −96 is −32 ..= 96; 0 ..= 127 minus 96 is −96 ..= 31: no overflow.
        Ok(GridConfig {
            min_offset: clamp_min.wrapping_sub(DEFAULT_MIN),
            max_offset: clamp_max.wrapping_sub(DEFAULT_MAX),
        })
    }

    pub const fn clamp_min(&self) -> i8 {
        self.min_offset.wrapping_add(DEFAULT_MIN)
    }

    pub const fn clamp_max(&self) -> i8 {
        self.max_offset.wrapping_add(DEFAULT_MAX)
    }

    #[inline]
    fn clamp(&self, v: i16) -> i8 {
        // clamp_min <= 0 <= clamp_max is an invariant, and both are i8.
        let c = v
            .max(i16::from(self.clamp_min()))
            .min(i16::from(self.clamp_max()));
        c as i8
    }
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig::DEFAULT
    }
}

/// One observation: a global cell and the wire codes of its `K` class probabilities.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Observation<const K: usize> {
    pub cell: CellCoord,
    pub codes: [u8; K],
}

/// What [`LogOddsGrid::fuse_batch`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FuseStats {
    /// Observations applied.
    pub applied: usize,
    /// Observations skipped because their cell is outside the window.
    pub outside: usize,
}

/// The stored state of one cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellState<const K: usize> {
    /// `h − h_0` per class, 1/16-nat units.
    pub evidence: [i8; K],
    /// Number of observations fused (saturating at 255); 0 = unobserved.
    pub count: u8,
}

impl<const K: usize> CellState<K> {
    /// Argmax class (ties to the lowest id), `None` when unobserved.
    pub fn class(&self) -> Option<u8> {
        if self.count == 0 {
            return None;
        }
        Some(argmax(&self.evidence))
    }

    /// Softmax of the beliefs, `None` when unobserved.
    pub fn probabilities(&self) -> Option<[f32; K]> {
        if self.count == 0 {
            return None;
        }
        Some(softmax(&self.evidence).0)
    }

    /// Entropy of the class distribution in nats, `None` when unobserved.
    pub fn entropy(&self) -> Option<f32> {
        if self.count == 0 {
            return None;
        }
        Some(softmax(&self.evidence).1)
    }
}

/// The exact sum of several shards' evidence for one cell: the map merge that is
/// associative and commutative, so shards reduce to the same cell whatever the grouping
/// (a tree of merges on many machines) or the order.
///
/// [`LogOddsGrid::merge`] clamps every partial sum to the grid's bounds, which is what a
/// rolling window on the coprocessor needs but makes `(a + b) + c` differ from
/// `a + (b + c)` wherever a partial sum saturates; and a height mean whose count
/// saturates at 255 weights shards by their order. Here every shard's clamped evidence
/// and its height samples (mean × count) are summed in 64-bit integers — exact below
/// 2⁶³, i.e. for any number of shards of `i8` evidence a filesystem can hold — and the
/// bounds are applied once, when the sum is read back as a [`CellState`]
/// ([`state`](Self::state)). A single shard reads back unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellSum<const K: usize> {
    /// Σ `evidence` of the shards, per class (1/16 nat).
    pub evidence: [i64; K],
    /// Σ observation counts.
    pub count: u64,
    /// Σ mean × count of the shards' ground heights (mm).
    pub height_sum_mm: i64,
    /// Σ height sample counts.
    pub height_count: u64,
}

impl<const K: usize> Default for CellSum<K> {
    fn default() -> Self {
        CellSum {
            evidence: [0; K],
            count: 0,
            height_sum_mm: 0,
            height_count: 0,
        }
    }
}

impl<const K: usize> CellSum<K> {
    /// One shard's cell: its state and its height (mean mm, sample count).
    pub fn of_cell(state: &CellState<K>, height: Option<(i16, u8)>) -> Self {
        let mut evidence = [0i64; K];
        for (s, &e) in evidence.iter_mut().zip(state.evidence.iter()) {
            *s = i64::from(e);
        }
        let (z, n) = height.unwrap_or((0, 0));
        CellSum {
            evidence,
            count: u64::from(state.count),
            height_sum_mm: i64::from(z) * i64::from(n),
            height_count: u64::from(n),
        }
    }

    /// Adds `other` (saturating, never reached below 2⁶³: see the type's doc).
    pub fn merge(&mut self, other: &CellSum<K>) {
        for (a, &b) in self.evidence.iter_mut().zip(other.evidence.iter()) {
            *a = a.saturating_add(b);
        }
        self.count = self.count.saturating_add(other.count);
        self.height_sum_mm = self.height_sum_mm.saturating_add(other.height_sum_mm);
        self.height_count = self.height_count.saturating_add(other.height_count);
    }

    /// The cell as the grid stores it: evidence clamped to `config`'s bounds, the count
    /// saturated at 255.
    pub fn state(&self, config: &GridConfig) -> CellState<K> {
        let (lo, hi) = (i64::from(config.clamp_min()), i64::from(config.clamp_max()));
        let mut evidence = [0i8; K];
        for (e, &s) in evidence.iter_mut().zip(self.evidence.iter()) {
            // In i8 by the clamp: clamp_min and clamp_max are i8.
            *e = i8::try_from(s.clamp(lo, hi)).unwrap_or(0);
        }
        CellState {
            evidence,
            count: u8::try_from(self.count).unwrap_or(u8::MAX),
        }
    }

    /// The mean ground height (mm, rounded half away from zero) and the sample count
    /// saturated at 255; `None` without height samples.
    pub fn height(&self) -> Option<(i16, u8)> {
        if self.height_count == 0 {
            return None;
        }
        let n = i128::from(self.height_count);
        let s = i128::from(self.height_sum_mm);
        let mean = if s >= 0 {
            (s + n / 2) / n
        } else {
            (s - n / 2) / n
        };
        let mean = i16::try_from(mean.clamp(i128::from(i16::MIN), i128::from(i16::MAX))).ok()?;
        Some((mean, u8::try_from(self.height_count).unwrap_or(u8::MAX)))
    }
}

/// `EXP_NEG[j] = e^{−j/16}`, built at compile time.
const EXP_NEG: [f32; 256] = {
    let mut t = [0.0f32; 256];
    let mut j = 0usize;
    while j < 256 {
        t[j] = crate::quant::const_exp(-(j as f64) / (LOGODDS_SCALE as f64)) as f32;
        j += 1;
    }
    t
};

fn argmax<const K: usize>(d: &[i8; K]) -> u8 {
    let mut best = 0usize;
    let mut best_v = i8::MIN;
    for (k, &v) in d.iter().enumerate() {
        if k == 0 || v > best_v {
            best = k;
            best_v = v;
        }
    }
    best.min(usize::from(u8::MAX)) as u8
}

/// Softmax (f32, table exponentials, deterministic) and entropy in nats.
fn softmax<const K: usize>(d: &[i8; K]) -> ([f32; K], f32) {
    let m = d.iter().copied().max().unwrap_or(0);
    let mut w = [0.0f32; K];
    let mut s = 0.0f32;
    let mut sj = [0u8; K];
    for ((wk, jk), &dk) in w.iter_mut().zip(sj.iter_mut()).zip(d.iter()) {
        // 0 <= m - dk <= 255
        let j = (i16::from(m) - i16::from(dk)) as u8;
        *jk = j;
        *wk = EXP_NEG[usize::from(j)];
        s += *wk;
    }
    // s >= 1 (the max term is e^0).
    let mut ent = 0.0f32;
    for (wk, &jk) in w.iter_mut().zip(sj.iter()) {
        *wk /= s;
        ent += *wk * (f32::from(jk) / LOGODDS_SCALE as f32);
    }
    // H = −Σ p ln p = ln s + Σ p_k (m − d_k)/16
    let ent = libm::logf(s) + ent;
    (w, ent)
}

/// Which part of a ring window to clear when it moves.
enum RollPlan {
    Nothing,
    All,
    /// Global x range `[x0, x0 + nx)` and global y range `[y0, y0 + ny)` leave.
    Strips {
        x0: i64,
        nx: usize,
        y0: i64,
        ny: usize,
    },
}

fn roll_plan(old: CellCoord, new: CellCoord, w: usize, h: usize) -> RollPlan {
    let dx = i64::from(new.x) - i64::from(old.x);
    let dy = i64::from(new.y) - i64::from(old.y);
    if dx == 0 && dy == 0 {
        return RollPlan::Nothing;
    }
    let (wi, hi) = (w as i64, h as i64);
    if dx.abs() >= wi || dy.abs() >= hi {
        return RollPlan::All;
    }
    // Leaving columns: moving right, [old.x, new.x); moving left, [new.x + W, old.x + W).
    let x0 = if dx > 0 {
        i64::from(old.x)
    } else {
        i64::from(new.x) + wi
    };
    let y0 = if dy > 0 {
        i64::from(old.y)
    } else {
        i64::from(new.y) + hi
    };
    RollPlan::Strips {
        x0,
        nx: dx.unsigned_abs() as usize,
        y0,
        ny: dy.unsigned_abs() as usize,
    }
}

#[inline]
fn in_window(origin: CellCoord, w: usize, h: usize, cell: CellCoord) -> bool {
    let dx = i64::from(cell.x) - i64::from(origin.x);
    let dy = i64::from(cell.y) - i64::from(origin.y);
    dx >= 0 && dy >= 0 && dx < w as i64 && dy < h as i64
}

#[inline]
fn ring_slot(v: i64, n: usize) -> usize {
    // n >= 1 for every real grid; rem_euclid(1) is 0.
    v.rem_euclid((n as i64).max(1)) as usize
}

/// Window origin that centres the window on `centre` (saturating at the `i32` range).
fn centred_origin(centre: CellCoord, w: usize, h: usize) -> CellCoord {
    let hx = i32::try_from(w / 2).unwrap_or(i32::MAX);
    let hy = i32::try_from(h / 2).unwrap_or(i32::MAX);
    CellCoord::new(centre.x.saturating_sub(hx), centre.y.saturating_sub(hy))
}

/// One stretch of cells that two ring windows both hold, within one global row: the
/// slots are contiguous in **both** grids (`a_cols` in row `a_row` of the first,
/// `b_cols` in row `b_row` of the second, equal lengths), so a merge can zip two plain
/// row slices.
#[derive(Clone, Debug, PartialEq, Eq)]
struct SharedRun {
    a_row: usize,
    a_cols: core::ops::Range<usize>,
    b_row: usize,
    b_cols: core::ops::Range<usize>,
}

impl SharedRun {
    /// This run's slots in a layer (`H` rows of `W` slots) of the first grid.
    #[inline]
    fn in_a<'g, T, const W: usize>(&self, layer: &'g mut [[T; W]]) -> Option<&'g mut [T]> {
        layer.get_mut(self.a_row)?.get_mut(self.a_cols.clone())
    }

    /// This run's slots in a layer of the second grid.
    #[inline]
    fn in_b<'g, T, const W: usize>(&self, layer: &'g [[T; W]]) -> Option<&'g [T]> {
        layer.get(self.b_row)?.get(self.b_cols.clone())
    }
}

/// The one overlap walk behind every grid's `merge`: the cells two windows both hold, as
/// [`SharedRun`]s, row by row (global `y` ascending, then global `x` ascending).
///
/// Why runs, not cells: the overlap's global x range maps onto each ring as at most two
/// contiguous slot ranges (it wraps at most once, being no wider than either window), so
/// the row splits into at most three runs contiguous in both. The ring arithmetic
/// (`rem_euclid`) is then paid per run instead of per cell, and each grid's merge keeps a
/// tight slice loop the compiler can vectorise. Measured in `merge_surface_128`: a
/// per-cell callback walk was 25–55 % slower than the per-cell loops this replaced, and a
/// per-cell closure shared by both merges inside these runs about 2× slower, so each
/// merge keeps its own slice loop over the runs ([`SharedRun::in_a`], [`SharedRun::in_b`]).
struct SharedRuns {
    /// `(first slot in a, first slot in b, length)` of each run of a row.
    cols: [(usize, usize, usize); 3],
    n_cols: usize,
    next_col: usize,
    y: i64,
    y1: i64,
    a_h: usize,
    b_h: usize,
}

impl SharedRuns {
    /// The overlap of an `a_w × a_h` window at `a` and a `b_w × b_h` window at `b`.
    #[inline]
    fn new(
        a: CellCoord,
        (a_w, a_h): (usize, usize),
        b: CellCoord,
        (b_w, b_h): (usize, usize),
    ) -> Self {
        let x0 = i64::from(a.x).max(i64::from(b.x));
        let y0 = i64::from(a.y).max(i64::from(b.y));
        let x1 = (i64::from(a.x) + a_w as i64).min(i64::from(b.x) + b_w as i64);
        let y1 = (i64::from(a.y) + a_h as i64).min(i64::from(b.y) + b_h as i64);
        let mut cols = [(0, 0, 0); 3];
        let mut n_cols = 0;
        // x1 − x0 <= min(a_w, b_w), so each ring wraps at most once: at most 3 runs.
        let mut left = usize::try_from(x1 - x0).unwrap_or(0);
        let (mut sa, mut sb) = (ring_slot(x0, a_w), ring_slot(x0, b_w));
        for run in cols.iter_mut() {
            if left == 0 {
                break;
            }
            let len = left.min(a_w - sa).min(b_w - sb);
            *run = (sa, sb, len);
            n_cols += 1;
            left -= len;
            sa = if sa + len == a_w { 0 } else { sa + len };
            sb = if sb + len == b_w { 0 } else { sb + len };
        }
        SharedRuns {
            cols,
            n_cols,
            next_col: 0,
            // No column in common: no row has a run.
            y: if n_cols == 0 { y1 } else { y0 },
            y1,
            a_h,
            b_h,
        }
    }
}

impl Iterator for SharedRuns {
    type Item = SharedRun;

    #[inline]
    fn next(&mut self) -> Option<SharedRun> {
        if self.next_col == self.n_cols {
            self.next_col = 0;
            self.y += 1;
        }
        if self.y >= self.y1 {
            return None;
        }
        let (sa, sb, len) = self.cols.get(self.next_col).copied()?;
        self.next_col += 1;
        Some(SharedRun {
            a_row: ring_slot(self.y, self.a_h),
            a_cols: sa..sa + len,
            b_row: ring_slot(self.y, self.b_h),
            b_cols: sb..sb + len,
        })
    }
}

/// A `W × H` rolling window of `K`-class log-odds cells (see the module docs).
#[derive(Clone)]
pub struct LogOddsGrid<const W: usize, const H: usize, const K: usize> {
    origin: CellCoord,
    config: GridConfig,
    evidence: [[[i8; K]; W]; H],
    counts: [[u8; W]; H],
}

impl<const W: usize, const H: usize, const K: usize> LogOddsGrid<W, H, K> {
    const VALID: () = assert!(
        W >= 1 && H >= 1 && K >= 2 && K <= 255,
        "grid needs W, H >= 1 and 2 <= K <= 255"
    );

    /// An empty grid whose window starts at `origin`. `const`, so it can initialise a
    /// `static` (no stack copy of the map on the microcontroller).
    pub const fn new(origin: CellCoord, config: GridConfig) -> Self {
        let () = Self::VALID;
        LogOddsGrid {
            origin,
            config,
            evidence: [[[0; K]; W]; H],
            counts: [[0; W]; H],
        }
    }

    pub const fn origin(&self) -> CellCoord {
        self.origin
    }

    pub const fn config(&self) -> GridConfig {
        self.config
    }

    /// Changes the clamp bounds (existing cells are clamped lazily, on their next update).
    pub fn set_config(&mut self, config: GridConfig) {
        self.config = config;
    }

    pub const fn width(&self) -> usize {
        W
    }

    pub const fn height(&self) -> usize {
        H
    }

    /// Whether `cell` is inside the current window.
    pub fn contains(&self, cell: CellCoord) -> bool {
        in_window(self.origin, W, H, cell)
    }

    #[inline]
    fn slot(&self, cell: CellCoord) -> Option<(usize, usize)> {
        if !self.contains(cell) {
            return None;
        }
        Some((
            ring_slot(i64::from(cell.x), W),
            ring_slot(i64::from(cell.y), H),
        ))
    }

    /// Fuses one observation (wire codes, one per class) into `cell`.
    pub fn fuse(&mut self, cell: CellCoord, codes: &[u8; K]) -> Result<(), GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        let config = self.config;
        if let Some(d) = self.evidence.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            for (dk, &c) in d.iter_mut().zip(codes.iter()) {
                *dk = config.clamp(i16::from(*dk) + i16::from(evidence_of_code(c)));
            }
        }
        if let Some(n) = self.counts.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            *n = n.saturating_add(1);
        }
        Ok(())
    }

    /// Fuses a batch in order, skipping (and counting) observations outside the window.
    pub fn fuse_batch(&mut self, observations: &[Observation<K>]) -> FuseStats {
        let mut stats = FuseStats::default();
        for o in observations {
            match self.fuse(o.cell, &o.codes) {
                Ok(()) => stats.applied += 1,
                Err(_) => stats.outside += 1,
            }
        }
        stats
    }

    /// The stored state of a cell.
    pub fn cell(&self, cell: CellCoord) -> Result<CellState<K>, GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        let evidence = self
            .evidence
            .get(sy)
            .and_then(|r| r.get(sx))
            .copied()
            .unwrap_or([0; K]);
        let count = self
            .counts
            .get(sy)
            .and_then(|r| r.get(sx))
            .copied()
            .unwrap_or(0);
        Ok(CellState { evidence, count })
    }

    /// Overwrites the stored state of a cell (restoring a saved map): the evidence is
    /// clamped to this grid's bounds, so a restored grid obeys the same invariant as a
    /// fused one. A count of 0 makes the cell unobserved (its evidence is then zeroed).
    pub fn set_cell(&mut self, cell: CellCoord, state: &CellState<K>) -> Result<(), GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        let config = self.config;
        if let Some(d) = self.evidence.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            for (dk, &v) in d.iter_mut().zip(state.evidence.iter()) {
                *dk = if state.count == 0 {
                    0
                } else {
                    config.clamp(i16::from(v))
                };
            }
        }
        if let Some(n) = self.counts.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            *n = state.count;
        }
        Ok(())
    }

    /// Number of observations fused into the cell (saturating at 255).
    pub fn count(&self, cell: CellCoord) -> Result<u8, GridError> {
        Ok(self.cell(cell)?.count)
    }

    /// Argmax class id (ties to the lowest id); `Ok(None)` = unobserved (unknown).
    pub fn class_at(&self, cell: CellCoord) -> Result<Option<u8>, GridError> {
        Ok(self.cell(cell)?.class())
    }

    /// Train id for export: the argmax class, or [`UNKNOWN_ID`] when unobserved or outside.
    pub fn train_id_at(&self, cell: CellCoord) -> u8 {
        match self.class_at(cell) {
            Ok(Some(c)) => c,
            _ => UNKNOWN_ID,
        }
    }

    /// Softmax class probabilities; `Ok(None)` = unobserved.
    pub fn probabilities(&self, cell: CellCoord) -> Result<Option<[f32; K]>, GridError> {
        Ok(self.cell(cell)?.probabilities())
    }

    /// Entropy (nats) of the class distribution; `Ok(None)` = unobserved.
    pub fn entropy(&self, cell: CellCoord) -> Result<Option<f32>, GridError> {
        Ok(self.cell(cell)?.entropy())
    }

    /// Clears every cell (the window stays).
    pub fn clear(&mut self) {
        for row in self.evidence.iter_mut() {
            for c in row.iter_mut() {
                *c = [0; K];
            }
        }
        for row in self.counts.iter_mut() {
            for c in row.iter_mut() {
                *c = 0;
            }
        }
    }

    fn clear_slot_column(&mut self, sx: usize) {
        for (row, crow) in self.evidence.iter_mut().zip(self.counts.iter_mut()) {
            if let Some(c) = row.get_mut(sx) {
                *c = [0; K];
            }
            if let Some(c) = crow.get_mut(sx) {
                *c = 0;
            }
        }
    }

    fn clear_slot_row(&mut self, sy: usize) {
        if let Some(row) = self.evidence.get_mut(sy) {
            for c in row.iter_mut() {
                *c = [0; K];
            }
        }
        if let Some(row) = self.counts.get_mut(sy) {
            for c in row.iter_mut() {
                *c = 0;
            }
        }
    }

    /// Moves the window so that it starts at `new_origin`. Cells that stay keep their
    /// state (no memory moves); cells that leave are cleared.
    pub fn roll_to(&mut self, new_origin: CellCoord) {
        match roll_plan(self.origin, new_origin, W, H) {
            RollPlan::Nothing => {}
            RollPlan::All => self.clear(),
            RollPlan::Strips { x0, nx, y0, ny } => {
                for i in 0..nx {
                    self.clear_slot_column(ring_slot(x0 + i as i64, W));
                }
                for j in 0..ny {
                    self.clear_slot_row(ring_slot(y0 + j as i64, H));
                }
            }
        }
        self.origin = new_origin;
    }

    /// Moves the window so that `centre` is its centre cell (`origin = centre − (W/2, H/2)`).
    pub fn recenter(&mut self, centre: CellCoord) {
        self.roll_to(centred_origin(centre, W, H));
    }

    /// Adds the evidence of `other` (log-odds shards: `d = d_a + d_b`, saturating and
    /// clamped to this grid's bounds; counts add, saturating) on the cells both windows
    /// hold. Returns the number of cells of `other` with observations that were merged.
    pub fn merge<const W2: usize, const H2: usize>(
        &mut self,
        other: &LogOddsGrid<W2, H2, K>,
    ) -> usize {
        let config = self.config;
        let mut merged = 0usize;
        for run in SharedRuns::new(self.origin, (W, H), other.origin, (W2, H2)) {
            let (Some(evidence), Some(counts), Some(other_evidence), Some(other_counts)) = (
                run.in_a(&mut self.evidence),
                run.in_a(&mut self.counts),
                run.in_b(&other.evidence),
                run.in_b(&other.counts),
            ) else {
                continue;
            };
            let cells = evidence.iter_mut().zip(counts.iter_mut());
            let other_cells = other_evidence.iter().zip(other_counts.iter());
            for ((d, n), (od, &on)) in cells.zip(other_cells) {
                if on == 0 {
                    continue;
                }
                for (dk, &ok) in d.iter_mut().zip(od.iter()) {
                    *dk = config.clamp(i16::from(*dk) + i16::from(ok));
                }
                *n = n.saturating_add(on);
                merged += 1;
            }
        }
        merged
    }

    /// Every cell of the window in row-major global order (`y` outer, `x` inner).
    pub fn cells(&self) -> impl Iterator<Item = (CellCoord, CellState<K>)> + '_ {
        let origin = self.origin;
        (0..H).flat_map(move |ly| {
            (0..W).filter_map(move |lx| {
                let x = i64::from(origin.x) + lx as i64;
                let y = i64::from(origin.y) + ly as i64;
                let cell = CellCoord::new(i32::try_from(x).ok()?, i32::try_from(y).ok()?);
                Some((cell, self.cell(cell).ok()?))
            })
        })
    }

    /// Observed cells only.
    pub fn observed(&self) -> impl Iterator<Item = (CellCoord, CellState<K>)> + '_ {
        self.cells().filter(|(_, s)| s.count > 0)
    }
}

/// Optional per-cell ground height: running mean of `i16` millimetres, with its own count
/// (saturating at 255; beyond that the mean becomes an exponential average with weight
/// 1/255). Same window and ring addressing as [`LogOddsGrid`].
#[derive(Clone)]
pub struct HeightGrid<const W: usize, const H: usize> {
    origin: CellCoord,
    mean_mm: [[i16; W]; H],
    counts: [[u8; W]; H],
}

/// Integer division rounding to nearest (halves away from zero); `n > 0`.
fn div_round(a: i32, n: i32) -> i32 {
    let n = n.max(1);
    if a >= 0 {
        (a + n / 2) / n
    } else {
        -((-a + n / 2) / n)
    }
}

impl<const W: usize, const H: usize> HeightGrid<W, H> {
    pub const fn new(origin: CellCoord) -> Self {
        HeightGrid {
            origin,
            mean_mm: [[0; W]; H],
            counts: [[0; W]; H],
        }
    }

    pub const fn origin(&self) -> CellCoord {
        self.origin
    }

    pub fn contains(&self, cell: CellCoord) -> bool {
        in_window(self.origin, W, H, cell)
    }

    fn slot(&self, cell: CellCoord) -> Option<(usize, usize)> {
        if !self.contains(cell) {
            return None;
        }
        Some((
            ring_slot(i64::from(cell.x), W),
            ring_slot(i64::from(cell.y), H),
        ))
    }

    /// Adds one height sample (mm) to the cell's running mean.
    pub fn add(&mut self, cell: CellCoord, height_mm: i16) -> Result<(), GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        let n = self.counts.get_mut(sy).and_then(|r| r.get_mut(sx));
        let m = self.mean_mm.get_mut(sy).and_then(|r| r.get_mut(sx));
        if let (Some(n), Some(m)) = (n, m) {
            *n = n.saturating_add(1);
            let diff = i32::from(height_mm) - i32::from(*m);
            let next = i32::from(*m) + div_round(diff, i32::from(*n));
            *m = next.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16;
        }
        Ok(())
    }

    /// Mean height (mm); `Ok(None)` when no sample was added.
    pub fn height_mm(&self, cell: CellCoord) -> Result<Option<i16>, GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        let n = self
            .counts
            .get(sy)
            .and_then(|r| r.get(sx))
            .copied()
            .unwrap_or(0);
        if n == 0 {
            return Ok(None);
        }
        Ok(self.mean_mm.get(sy).and_then(|r| r.get(sx)).copied())
    }

    /// Overwrites a cell's mean height and sample count (restoring a saved map);
    /// a count of 0 makes the cell unknown.
    pub fn set(&mut self, cell: CellCoord, height_mm: i16, count: u8) -> Result<(), GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        if let Some(m) = self.mean_mm.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            *m = if count == 0 { 0 } else { height_mm };
        }
        if let Some(n) = self.counts.get_mut(sy).and_then(|r| r.get_mut(sx)) {
            *n = count;
        }
        Ok(())
    }

    /// Number of samples in the cell (saturating at 255).
    pub fn count(&self, cell: CellCoord) -> Result<u8, GridError> {
        let (sx, sy) = self.slot(cell).ok_or(GridError::OutsideWindow)?;
        Ok(self
            .counts
            .get(sy)
            .and_then(|r| r.get(sx))
            .copied()
            .unwrap_or(0))
    }

    pub fn clear(&mut self) {
        for row in self.mean_mm.iter_mut() {
            row.fill(0);
        }
        for row in self.counts.iter_mut() {
            row.fill(0);
        }
    }

    /// Same semantics as [`LogOddsGrid::roll_to`].
    pub fn roll_to(&mut self, new_origin: CellCoord) {
        match roll_plan(self.origin, new_origin, W, H) {
            RollPlan::Nothing => {}
            RollPlan::All => self.clear(),
            RollPlan::Strips { x0, nx, y0, ny } => {
                for i in 0..nx {
                    let sx = ring_slot(x0 + i as i64, W);
                    for (m, n) in self.mean_mm.iter_mut().zip(self.counts.iter_mut()) {
                        if let Some(v) = m.get_mut(sx) {
                            *v = 0;
                        }
                        if let Some(v) = n.get_mut(sx) {
                            *v = 0;
                        }
                    }
                }
                for j in 0..ny {
                    let sy = ring_slot(y0 + j as i64, H);
                    if let Some(r) = self.mean_mm.get_mut(sy) {
                        r.fill(0);
                    }
                    if let Some(r) = self.counts.get_mut(sy) {
                        r.fill(0);
                    }
                }
            }
        }
        self.origin = new_origin;
    }

    pub fn recenter(&mut self, centre: CellCoord) {
        self.roll_to(centred_origin(centre, W, H));
    }

    /// Count-weighted mean of both layers on the overlap (counts add, saturating).
    pub fn merge<const W2: usize, const H2: usize>(&mut self, other: &HeightGrid<W2, H2>) -> usize {
        let mut merged = 0usize;
        for run in SharedRuns::new(self.origin, (W, H), other.origin, (W2, H2)) {
            let (Some(means), Some(counts), Some(other_means), Some(other_counts)) = (
                run.in_a(&mut self.mean_mm),
                run.in_a(&mut self.counts),
                run.in_b(&other.mean_mm),
                run.in_b(&other.counts),
            ) else {
                continue;
            };
            let cells = means.iter_mut().zip(counts.iter_mut());
            let other_cells = other_means.iter().zip(other_counts.iter());
            for ((m, n), (&om, &on)) in cells.zip(other_cells) {
                if on == 0 {
                    continue;
                }
                let (na, nb) = (i32::from(*n), i32::from(on));
                let sum = i32::from(*m) * na + i32::from(om) * nb;
                let mean = div_round(sum, na + nb);
                *m = mean.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16;
                *n = n.saturating_add(on);
                merged += 1;
            }
        }
        merged
    }
}

/// A semantic grid plus its ground-height layer, moved together (the host's map tile).
#[derive(Clone)]
pub struct SurfaceGrid<const W: usize, const H: usize, const K: usize> {
    pub semantics: LogOddsGrid<W, H, K>,
    pub height: HeightGrid<W, H>,
}

impl<const W: usize, const H: usize, const K: usize> SurfaceGrid<W, H, K> {
    pub const fn new(origin: CellCoord, config: GridConfig) -> Self {
        SurfaceGrid {
            semantics: LogOddsGrid::new(origin, config),
            height: HeightGrid::new(origin),
        }
    }

    /// Fuses the class codes and, if given, a ground-height sample.
    pub fn fuse(
        &mut self,
        cell: CellCoord,
        codes: &[u8; K],
        height_mm: Option<i16>,
    ) -> Result<(), GridError> {
        self.semantics.fuse(cell, codes)?;
        if let Some(z) = height_mm {
            self.height.add(cell, z)?;
        }
        Ok(())
    }

    pub fn roll_to(&mut self, new_origin: CellCoord) {
        self.semantics.roll_to(new_origin);
        self.height.roll_to(new_origin);
    }

    pub fn recenter(&mut self, centre: CellCoord) {
        self.semantics.recenter(centre);
        self.height.recenter(centre);
    }

    pub fn merge<const W2: usize, const H2: usize>(
        &mut self,
        other: &SurfaceGrid<W2, H2, K>,
    ) -> usize {
        self.height.merge(&other.height);
        self.semantics.merge(&other.semantics)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    extern crate std;

    use super::*;

    #[test]
    fn metric_conversion_floors_negative_values() {
        assert_eq!(cell_from_metres(-0.1, 0.0, 0.2), Ok(-1));
        assert_eq!(cell_from_metres(-0.2, 0.0, 0.2), Ok(-1));
        assert_eq!(cell_from_metres(0.0, 0.0, 0.2), Ok(0));
        assert_eq!(cell_from_metres(0.39, 0.0, 0.2), Ok(1));
        assert_eq!(cell_from_metres(5.0, 10.0, 1.0), Ok(-5));
        assert_eq!(
            cell_from_metres(f64::NAN, 0.0, 1.0),
            Err(GridError::InvalidMetric)
        );
        assert_eq!(
            cell_from_metres(1.0, 0.0, 0.0),
            Err(GridError::InvalidMetric)
        );
        assert_eq!(
            cell_from_metres(1e12, 0.0, 1.0),
            Err(GridError::CoordinateOutOfRange)
        );
        assert!((cell_centre_metres(-1, 0.0, 0.2) + 0.1).abs() < 1e-12);
    }

    /// A global cell and its ring slots in the first and the second window.
    type VisitedCell = ((i64, i64), (usize, usize), (usize, usize));

    /// The cells the runs of [`SharedRuns`] cover, as `(global cell, slot in a, slot in b)`.
    fn run_cells(
        a: CellCoord,
        a_size: (usize, usize),
        b: CellCoord,
        b_size: (usize, usize),
    ) -> std::vec::Vec<VisitedCell> {
        let mut cells = std::vec::Vec::new();
        let x0 = i64::from(a.x).max(i64::from(b.x));
        let y0 = i64::from(a.y).max(i64::from(b.y));
        let (mut last_y, mut x) = (None, x0);
        for run in SharedRuns::new(a, a_size, b, b_size) {
            assert_eq!(run.a_cols.len(), run.b_cols.len());
            assert!(run.a_cols.end <= a_size.0 && run.b_cols.end <= b_size.0);
            assert!(!run.a_cols.is_empty(), "no empty runs");
            // Rows ascend; a new row starts again at the overlap's first column.
            let y = last_y.map_or(y0, |ly| if x == x0 { ly + 1 } else { ly });
            for (sa, sb) in run.a_cols.clone().zip(run.b_cols.clone()) {
                cells.push(((x, y), (sa, run.a_row), (sb, run.b_row)));
                x += 1;
            }
            let x1 = (i64::from(a.x) + a_size.0 as i64).min(i64::from(b.x) + b_size.0 as i64);
            if x == x1 {
                x = x0;
            }
            last_y = Some(y);
        }
        cells
    }

    /// The same cells, one by one, as the per-cell walk `merge` used before.
    fn brute_cells(
        a: CellCoord,
        (aw, ah): (usize, usize),
        b: CellCoord,
        (bw, bh): (usize, usize),
    ) -> std::vec::Vec<VisitedCell> {
        let mut cells = std::vec::Vec::new();
        let x0 = i64::from(a.x).max(i64::from(b.x));
        let y0 = i64::from(a.y).max(i64::from(b.y));
        let x1 = (i64::from(a.x) + aw as i64).min(i64::from(b.x) + bw as i64);
        let y1 = (i64::from(a.y) + ah as i64).min(i64::from(b.y) + bh as i64);
        for y in y0..y1 {
            for x in x0..x1 {
                let sa = (ring_slot(x, aw), ring_slot(y, ah));
                let sb = (ring_slot(x, bw), ring_slot(y, bh));
                cells.push(((x, y), sa, sb));
            }
        }
        cells
    }

    proptest::proptest! {
        #[test]
        fn shared_runs_cover_the_overlap_cell_for_cell(
            ax in -20i32..20, ay in -20i32..20, bx in -20i32..20, by in -20i32..20,
            aw in 1usize..9, ah in 1usize..9, bw in 1usize..9, bh in 1usize..9,
            far in proptest::bool::ANY,
        ) {
            // `far` moves both windows to the edge of the i32 range.
            let shift = if far { i32::MAX - 40 } else { 0 };
            let a = CellCoord::new(ax.saturating_add(shift), ay.saturating_sub(shift));
            let b = CellCoord::new(bx.saturating_add(shift), by.saturating_sub(shift));
            proptest::prop_assert_eq!(
                run_cells(a, (aw, ah), b, (bw, bh)),
                brute_cells(a, (aw, ah), b, (bw, bh))
            );
        }
    }

    #[test]
    fn shared_runs_split_a_row_where_either_ring_wraps() {
        // a: 8 wide at x = 3 (slots 3..8 then 0..3); b: 5 wide at x = 6 (slot 1 first).
        // Overlap x = 6..11: a slots 6,7,0,1,2; b slots 1,2,3,4,0 → runs 6..8|1..3,
        // 0..2|3..5, 2..3|0..1.
        let runs: std::vec::Vec<_> =
            SharedRuns::new(CellCoord::new(3, 0), (8, 1), CellCoord::new(6, 0), (5, 1))
                .map(|r| (r.a_cols, r.b_cols))
                .collect();
        assert_eq!(runs, [(6..8, 1..3), (0..2, 3..5), (2..3, 0..1)]);
        assert_eq!(
            SharedRuns::new(CellCoord::new(0, 0), (4, 4), CellCoord::new(4, 0), (4, 4)).count(),
            0,
            "touching windows share nothing"
        );
    }

    #[test]
    fn merge_of_rolled_grids_of_other_sizes_matches_cell_by_cell() {
        let codes = |i: usize| {
            let top = i % 4;
            let p: [f32; 4] = core::array::from_fn(|k| if k == top { 0.7 } else { 0.1 });
            crate::quant::quantize_distribution::<4>(&p)
        };
        let mut a: SurfaceGrid<7, 5, 4> =
            SurfaceGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
        let mut b: SurfaceGrid<4, 6, 4> =
            SurfaceGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
        // Roll both so that each ring wraps inside the overlap, at a different place:
        // overlap x = 2..6 is a's slots 2..6 but b's slots 2, 3, 0, 1; y = 3..7 is a's
        // rows 3, 4, 0, 1 and b's rows 3..7.
        a.roll_to(CellCoord::new(1, 2));
        b.roll_to(CellCoord::new(2, 3));
        for i in 0..60usize {
            let c = CellCoord::new(1 + (i * 5 % 9) as i32, 2 + (i * 3 % 8) as i32);
            let _ = a.fuse(c, &codes(i), Some(i as i16 * 7));
            let _ = b.fuse(c, &codes(i + 1), Some(-(i as i16)));
        }
        let before = a.clone();
        let merged = a.merge(&b);
        let mut want_merged = 0;
        for (c, s) in before.semantics.cells() {
            let Ok(o) = b.semantics.cell(c) else {
                assert_eq!(a.semantics.cell(c), Ok(s), "outside b: unchanged");
                continue;
            };
            want_merged += usize::from(o.count > 0);
            let mut want = s;
            if o.count > 0 {
                for k in 0..4 {
                    want.evidence[k] = GridConfig::DEFAULT
                        .clamp(i16::from(s.evidence[k]) + i16::from(o.evidence[k]));
                }
                want.count = s.count.saturating_add(o.count);
            }
            assert_eq!(a.semantics.cell(c), Ok(want), "{c:?}");
            let (na, nb) = (before.height.count(c).unwrap(), b.height.count(c).unwrap());
            if nb > 0 {
                let (ma, mb) = (
                    before.height.height_mm(c).unwrap().unwrap_or(0),
                    b.height.height_mm(c).unwrap().unwrap(),
                );
                let sum = i32::from(ma) * i32::from(na) + i32::from(mb) * i32::from(nb);
                let mean = div_round(sum, i32::from(na) + i32::from(nb)) as i16;
                assert_eq!(a.height.height_mm(c), Ok(Some(mean)), "{c:?}");
            }
        }
        assert!(want_merged > 0);
        assert_eq!(merged, want_merged);
    }

    #[test]
    fn argmax_ties_break_to_lowest_id() {
        assert_eq!(argmax(&[3i8, 5, 5, 1]), 1);
        assert_eq!(argmax(&[0i8, 0, 0, 0]), 0);
        assert_eq!(argmax(&[-128i8, -128, -127, -128]), 2);
    }

    #[test]
    fn softmax_and_entropy() {
        let (p, h) = softmax(&[0i8, 0, 0, 0]);
        for pk in p {
            assert!((pk - 0.25).abs() < 1e-6);
        }
        assert!((h - libm::logf(4.0)).abs() < 1e-5);
        let (p, h) = softmax(&[127i8, -128, -128, -128]);
        assert!(p[0] > 0.99999);
        assert!(h < 1e-4);
    }

    #[test]
    fn clamping_lets_a_cell_change_its_mind() {
        let mut g: LogOddsGrid<4, 4, 4> =
            LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
        let c = CellCoord::new(1, 1);
        let road = crate::quant::quantize_distribution::<4>(&[0.02, 0.94, 0.02, 0.02]);
        let ped = crate::quant::quantize_distribution::<4>(&[0.02, 0.02, 0.94, 0.02]);
        for _ in 0..50 {
            g.fuse(c, &road).unwrap();
        }
        assert_eq!(g.class_at(c), Ok(Some(1)));
        g.fuse(c, &ped).unwrap();
        g.fuse(c, &ped).unwrap();
        g.fuse(c, &ped).unwrap();
        assert_eq!(g.class_at(c), Ok(Some(2)));
        assert_eq!(g.count(c), Ok(53));
        let s = g.cell(c).unwrap();
        assert!(s.evidence.iter().all(|&d| (-96..=96).contains(&d)));
    }

    #[test]
    fn height_running_mean() {
        let mut h: HeightGrid<4, 4> = HeightGrid::new(CellCoord::new(-2, -2));
        let c = CellCoord::new(-1, 1);
        assert_eq!(h.height_mm(c), Ok(None));
        for z in [100i16, 200, 300] {
            h.add(c, z).unwrap();
        }
        assert_eq!(h.height_mm(c), Ok(Some(200)));
        assert_eq!(
            h.add(CellCoord::new(2, 0), 5),
            Err(GridError::OutsideWindow)
        );
    }

    #[test]
    fn set_cell_restores_what_cell_reads() {
        let mut a: SurfaceGrid<8, 8, 4> =
            SurfaceGrid::new(CellCoord::new(-4, -4), GridConfig::DEFAULT);
        let codes = crate::quant::quantize_distribution::<4>(&[0.1, 0.2, 0.6, 0.1]);
        for (i, c) in [CellCoord::new(-3, 2), CellCoord::new(1, -4)]
            .into_iter()
            .enumerate()
        {
            for _ in 0..=i {
                a.fuse(c, &codes, Some(120 + i as i16)).unwrap();
            }
        }
        let mut b: SurfaceGrid<8, 8, 4> =
            SurfaceGrid::new(CellCoord::new(-4, -4), GridConfig::DEFAULT);
        for (c, s) in a.semantics.observed() {
            b.semantics.set_cell(c, &s).unwrap();
            let z = a.height.height_mm(c).unwrap().unwrap();
            b.height.set(c, z, a.height.count(c).unwrap()).unwrap();
        }
        for (c, s) in a.semantics.cells() {
            assert_eq!(b.semantics.cell(c), Ok(s));
            assert_eq!(b.height.height_mm(c), a.height.height_mm(c));
        }
        // Out-of-bounds evidence is clamped; count 0 clears.
        let c = CellCoord::new(0, 0);
        b.semantics
            .set_cell(
                c,
                &CellState {
                    evidence: [127, -128, 0, 5],
                    count: 3,
                },
            )
            .unwrap();
        assert_eq!(b.semantics.cell(c).unwrap().evidence, [96, -96, 0, 5]);
        b.semantics
            .set_cell(
                c,
                &CellState {
                    evidence: [9; 4],
                    count: 0,
                },
            )
            .unwrap();
        assert_eq!(
            b.semantics.cell(c).unwrap(),
            CellState {
                evidence: [0; 4],
                count: 0
            }
        );
        assert_eq!(
            b.semantics.set_cell(
                CellCoord::new(9, 0),
                &CellState {
                    evidence: [0; 4],
                    count: 1
                }
            ),
            Err(GridError::OutsideWindow)
        );
    }
}
