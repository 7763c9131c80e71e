//! A* route planning on a costmap: 8-connected, integer costs, bounded memory.
//!
//! # Cost model
//!
//! A step into cell `c` costs `L · (base + cost[c])`, `L` = [`STEP_STRAIGHT`] (1000) or
//! [`STEP_DIAGONAL`] (1414, ≈ 1000·√2), in `u32`. Cells with cost ≥ 253 (inscribed,
//! lethal) are impassable, and a diagonal step is not allowed past an impassable
//! orthogonal neighbour (no corner cutting). `base` ([`PlanConfig`], default
//! [`DEFAULT_BASE`] = 30) is the price of distance itself; with the default cost table a
//! road step costs (30+150)/(30+5) ≈ 5× a sidewalk step, an unknown one ≈ 6.6×. Integer
//! costs make A* and any reference (the tests use `pathfinding::dijkstra`) agree exactly.
//!
//! # Search
//!
//! Heuristic: octile distance scaled by `base`, `base · (1000·(max−min) + 1414·min)` of
//! `|dx|, |dy|`. Every step costs at least `L · base`, so it is admissible, and it is
//! consistent (a move changes the octile distance by at most its own `L`), so each cell
//! is expanded at most once and the returned cost is optimal.
//!
//! Expansion: when no step from the cell can overflow (g below `UNSEEN` minus the largest
//! step) and every `h` on the map is below 2³¹ (checked once), the eight neighbours are
//! tested without checked arithmetic and without branches — one signed compare of a
//! neighbour's g covers both "closed" (top bit set: negative) and "not better" — into a
//! bit mask, and only the improved ones are then updated and pushed (whether a neighbour
//! improves is unpredictable; eight such branches cost more than the tests); otherwise
//! every step is checked, out of line. On 64-bit targets
//! the cell index is split into (x, y) by a multiplication (Lemire's exact `fastdiv`), not
//! a division.
//!
//! # Memory (caller-provided, sized at compile time)
//!
//! [`PlanScratch<CELLS, OPEN>`] holds one `u32` g-cost per cell and `OPEN` open-list slots
//! of 8 bytes ([`OpenEntry`]: `f << 32 | cell`). No parent pointers are stored: the path is
//! recovered by walking back from the goal to any neighbour `p` with
//! `g[p] + step(p → cur) == g[cur]` — such a neighbour is on an optimal path because every
//! finite `g` is the cost of a real path, and the cell that last improved `cur` satisfies
//! it — saving a per-cell parent array. The top bit of a cell's g marks it expanded
//! (closed), so path costs must stay below 2³¹ − 1 ([`PlanError::CostOverflow`]; a
//! max-cost diagonal step is 4·10⁵, so that is > 5000 such steps). For the default
//! coprocessor map (128 × 128) with `OPEN = `[`DEFAULT_OPEN_CAPACITY`]` = 2048` this is
//! 64 KiB + 16 KiB. The path goes into a caller's `&mut [CellCoord]` (start first);
//! [`PlanError::PathTooLong`] says how long it would have been.
//!
//! # Open list: a ring of sorted key blocks
//!
//! The heuristic is consistent, so the popped `f` never decreases and a pushed `f` is at
//! most `spread = 1414·(2·base + 255)` (one step plus the heuristic's drop over it) above
//! the popped one. The open slots are cut into `ring` equal regions (`ring` ≤ 256, a power
//! of two, ≥ 64 slots each), one per bucket of a ring of key *blocks* `2^shift` wide, with
//! `2^shift ≥ spread / (ring − 2)` so every push lands less than `ring` blocks ahead and the
//! ring never wraps onto itself:
//!
//! - an entry of a later block is appended, unordered, to its bucket `(f >> shift) % ring`:
//!   one store (almost every push: a step raises `f` by at least `1000 · cost`, and with
//!   the default `base` a block is 2048 wide);
//! - when the current block is used up, the next non-empty bucket becomes the current
//!   block: entries of cells already expanded (their `g` improved after the push, and the
//!   newer entry, of an earlier block, was expanded) are dropped — this removes almost all
//!   stale entries before they are popped, and loads the g lines of the others together
//!   instead of one cache miss per pop — and the rest is sorted on `(f, cell)` (a block
//!   holds ~15 entries on the 512 × 512 benchmark maps: a small sorting network);
//! - pops take the current block's entries in order (a cursor); the rare push into the
//!   current block is an insertion into its sorted rest.
//!
//! So entries come out in exactly the order of one heap on `(f, cell)`: the same
//! expansions, path, cost and `expanded` count as a textbook binary-heap A*. If a region
//! fills up (or the slots are too few to split: < 8 · 64), all live entries are packed into
//! one 4-ary heap over all the slots and the search goes on with it (stale entries are
//! compacted away when it fills); only if that heap is full of live entries does the
//! search fail with [`PlanError::OpenListFull`] rather than return a wrong answer. One slot
//! per map cell therefore always suffices, and random 128 × 128 costmaps need at most
//! ~1400 (see `core/tests/map_plan.rs`).
//!
//! Ties in `f` are broken by the lower cell index (deterministic).
//!
//! # Usage
//!
//! ```
//! use trackletmapper_core::costmap::Costmap;
//! use trackletmapper_core::grid::CellCoord;
//! use trackletmapper_core::plan::{PlanConfig, PlanScratch};
//!
//! // Firmware: `static SCRATCH: ... = PlanScratch::new();`
//! let costs: Costmap<16, 16> = Costmap::filled(CellCoord::new(-8, -8), 5);
//! let mut scratch: PlanScratch<256, 256> = PlanScratch::new();
//! let mut path = [CellCoord::default(); 64];
//! let out = costs
//!     .plan(CellCoord::new(-8, -8), CellCoord::new(7, -8), &PlanConfig::DEFAULT, &mut scratch, &mut path)
//!     .unwrap();
//! assert_eq!(out.len, 16);
//! assert_eq!(out.cost, 15 * 1000 * (30 + 5));
//! assert_eq!(path[15], CellCoord::new(7, -8));
//! ```

use crate::costmap::{CostView, Costmap, COST_INSCRIBED};
use crate::grid::CellCoord;

/// Length factor of an axis-aligned step.
pub const STEP_STRAIGHT: u32 = 1000;
/// Length factor of a diagonal step (≈ 1000·√2).
pub const STEP_DIAGONAL: u32 = 1414;
/// Default price of distance, added to every cell cost.
pub const DEFAULT_BASE: u32 = 30;
/// Open-list capacity recommended for the 128 × 128 coprocessor map (16 KiB).
pub const DEFAULT_OPEN_CAPACITY: usize = 2048;
/// Largest accepted `base` (keeps a single step within `u32`).
pub const MAX_BASE: u32 = 1_000_000;

/// g-cost of a cell not reached yet (real costs stay below it).
const UNSEEN: u32 = 0x7FFF_FFFF;
/// Flag bit of an expanded (closed) cell in the g array.
const CLOSED: u32 = 0x8000_0000;

/// Planner configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanConfig {
    base: u32,
}

impl PlanConfig {
    pub const DEFAULT: PlanConfig = PlanConfig { base: DEFAULT_BASE };

    /// `1 <= base <= MAX_BASE`.
    pub const fn new(base: u32) -> Result<Self, PlanError> {
        if base == 0 || base > MAX_BASE {
            return Err(PlanError::InvalidConfig);
        }
        Ok(PlanConfig { base })
    }

    pub const fn base(&self) -> u32 {
        self.base
    }

    /// Cost of stepping into a cell of cost `cost` (`diagonal` selects L = 1414).
    pub const fn step_cost(&self, cost: u8, diagonal: bool) -> u32 {
        let l = if diagonal {
            STEP_DIAGONAL
        } else {
            STEP_STRAIGHT
        };
        l * (self.base + cost as u32)
    }

    /// The admissible, consistent heuristic between two local cells.
    pub fn heuristic(&self, dx: u32, dy: u32) -> u64 {
        let (mx, mn) = if dx > dy { (dx, dy) } else { (dy, dx) };
        u64::from(self.base)
            * (u64::from(STEP_STRAIGHT) * u64::from(mx - mn)
                + u64::from(STEP_DIAGONAL) * u64::from(mn))
    }
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig::DEFAULT
    }
}

/// Planner errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanError {
    /// `base` out of range.
    InvalidConfig,
    StartOutside,
    GoalOutside,
    /// The start cell is impassable (cost ≥ 253).
    StartBlocked,
    /// The goal cell is impassable (cost ≥ 253).
    GoalBlocked,
    /// The goal is not reachable.
    NoPath,
    /// The path has `needed` cells, more than the output buffer holds.
    PathTooLong {
        needed: usize,
    },
    /// The g-cost scratch has fewer cells than the map.
    ScratchTooSmall {
        needed: usize,
    },
    /// The open list's capacity was exhausted (by live entries).
    OpenListFull,
    /// A path cost reached 2³¹ − 1 (the top bit of a g-cost marks expanded cells).
    CostOverflow,
}

impl core::fmt::Display for PlanError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlanError::InvalidConfig => write!(f, "base must be in 1..={MAX_BASE}"),
            PlanError::StartOutside => f.write_str("start is outside the costmap"),
            PlanError::GoalOutside => f.write_str("goal is outside the costmap"),
            PlanError::StartBlocked => f.write_str("start cell is impassable"),
            PlanError::GoalBlocked => f.write_str("goal cell is impassable"),
            PlanError::NoPath => f.write_str("no path from start to goal"),
            PlanError::PathTooLong { needed } => {
                write!(f, "path of {needed} cells does not fit the output buffer")
            }
            PlanError::ScratchTooSmall { needed } => {
                write!(f, "planner scratch too small: {needed} cells needed")
            }
            PlanError::OpenListFull => f.write_str("planner open list is full"),
            PlanError::CostOverflow => f.write_str("path cost exceeds 2^31 - 2"),
        }
    }
}

impl core::error::Error for PlanError {}

/// One open-list entry: `f << 32 | cell index` (8 bytes; ordered by f, then index).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenEntry(u64);

impl OpenEntry {
    pub const EMPTY: OpenEntry = OpenEntry(0);

    #[inline]
    fn new(f: u32, idx: u32) -> Self {
        OpenEntry((u64::from(f) << 32) | u64::from(idx))
    }

    #[inline]
    fn f(&self) -> u32 {
        (self.0 >> 32) as u32
    }

    #[inline]
    fn idx(&self) -> usize {
        (self.0 & 0xFFFF_FFFF) as usize
    }

    #[inline]
    fn before(&self, other: &OpenEntry) -> bool {
        self.0 < other.0
    }
}

/// Borrowed planner scratch (the host builds it from `Vec`s; firmware from a
/// [`PlanScratch`]).
pub struct ScratchMut<'a> {
    g: &'a mut [u32],
    open: &'a mut [OpenEntry],
}

impl<'a> ScratchMut<'a> {
    /// `g` needs one element per map cell; `open` is the open list's capacity.
    pub fn new(g: &'a mut [u32], open: &'a mut [OpenEntry]) -> Self {
        ScratchMut { g, open }
    }
}

/// Planner scratch owned in static memory: `CELLS` g-costs and `OPEN` open-list slots.
#[derive(Clone)]
pub struct PlanScratch<const CELLS: usize, const OPEN: usize> {
    g: [u32; CELLS],
    open: [OpenEntry; OPEN],
}

impl<const CELLS: usize, const OPEN: usize> PlanScratch<CELLS, OPEN> {
    /// All zero bits (a `static` lands in `.bss`); `plan` initialises what it uses.
    pub const fn new() -> Self {
        PlanScratch {
            g: [0; CELLS],
            open: [OpenEntry::EMPTY; OPEN],
        }
    }

    pub fn as_mut(&mut self) -> ScratchMut<'_> {
        ScratchMut {
            g: &mut self.g,
            open: &mut self.open,
        }
    }
}

impl<const CELLS: usize, const OPEN: usize> Default for PlanScratch<CELLS, OPEN> {
    fn default() -> Self {
        Self::new()
    }
}

/// Result of a successful plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanOutcome {
    /// Total cost (sum of step costs).
    pub cost: u32,
    /// Cells in the path (start and goal included), written to `path[..len]`.
    pub len: usize,
    /// Cells expanded.
    pub expanded: u32,
    /// Largest number of open-list entries held (live and stale).
    pub max_open: u32,
}

/// Children per node of the heaps (a 4-ary heap is shallower than a binary one).
const ARITY: usize = 4;
/// Most ring buckets (their counts live on the stack: 1 KiB).
const MAX_RING: usize = 256;
/// Fewest ring buckets worth splitting for.
const MIN_RING: usize = 8;
/// Smallest bucket region (slots).
const MIN_REGION: usize = 64;

/// Block size (`2^shift`) for a ring of `ring` buckets: a pushed `f` exceeds the popped
/// one by at most one step plus the heuristic's drop over it,
/// `spread = 1414·(base + 255) + 1414·base` (consistency), so with
/// `2^shift ≥ spread / (ring − 2)` every push lands less than `ring` blocks ahead of the
/// current one and the ring never wraps onto itself.
fn block_shift(base: u32, ring: usize) -> u32 {
    let spread = u64::from(STEP_DIAGONAL) * (2 * u64::from(base) + 255);
    let per = spread.div_ceil(ring.saturating_sub(2).max(1) as u64).max(1);
    (u64::BITS - (per - 1).leading_zeros()).min(31)
}

/// The goal side of the search: heuristic and the liveness test of open entries.
#[derive(Clone, Copy)]
struct Target {
    config: PlanConfig,
    gx: usize,
    gy: usize,
    w: u32,
}

impl Target {
    #[inline(always)]
    fn h(&self, x: usize, y: usize) -> Result<u32, PlanError> {
        let dx = x.abs_diff(self.gx) as u32;
        let dy = y.abs_diff(self.gy) as u32;
        u32::try_from(self.config.heuristic(dx, dy)).map_err(|_| PlanError::CostOverflow)
    }

    /// True if `e` is the current entry of an open cell (its `f` is the cell's `g + h`);
    /// false for a stale entry (the cell was closed or its `g` improved since the push).
    fn is_live(&self, g: &[u32], e: &OpenEntry) -> bool {
        let i = e.idx() as u32;
        let w = self.w.max(1);
        let Ok(h) = self.h((i % w) as usize, (i / w) as usize) else {
            return false;
        };
        match g.get(e.idx()) {
            Some(&gi) if gi & CLOSED == 0 => gi.checked_add(h) == Some(e.f()),
            _ => false,
        }
    }
}

/// The open list over the caller's slots. While split (see the module docs) the slots
/// are `ring` equal regions, one per bucket of a ring of key blocks (`2^shift` wide):
/// the current block's region is sorted on `(f, cell)` (every entry with
/// `f >> shift <= block`; `head` of them popped), the regions of blocks
/// `block + 1 .. block + ring` are unordered arrays in bucket `(f >> shift) % ring`.
/// Unsplit: one 4-ary heap over all slots.
struct OpenList<'a> {
    slots: &'a mut [OpenEntry],
    /// Near heap + far ring (true), or one heap over all slots (false).
    split: bool,
    /// Key block size `2^shift`.
    shift: u32,
    /// The current block.
    block: u32,
    /// Ring buckets (a power of two ≤ `MAX_RING`), `region` slots each.
    ring: usize,
    region: usize,
    /// Entries in each bucket region (unsplit: `count[0]` is the heap's size).
    count: [u32; MAX_RING],
    /// Split: entries of the current block already popped, at the front of its sorted
    /// region (the rest, `head .. count`, is in ascending order).
    head: u32,
    /// Entries stored (live and stale).
    len: usize,
}

impl<'a> OpenList<'a> {
    /// An empty open list whose first entry will have key `first_f`.
    fn new(slots: &'a mut [OpenEntry], base: u32, first_f: u32) -> Self {
        // Counts are u32: use at most u32::MAX slots.
        let usable = slots.len().min(u32::MAX as usize);
        let slots = match slots.get_mut(..usable) {
            Some(s) => s,
            None => &mut [],
        };
        let mut ring = MAX_RING;
        while ring >= MIN_RING && ring * MIN_REGION > slots.len() {
            ring /= 2;
        }
        let split = ring >= MIN_RING;
        let ring = if split { ring } else { 1 };
        let shift = block_shift(base, ring);
        OpenList {
            region: slots.len() / ring,
            slots,
            split,
            shift,
            block: first_f >> shift,
            ring,
            count: [0; MAX_RING],
            head: 0,
            len: 0,
        }
    }

    /// Entries stored (live and stale).
    #[inline(always)]
    fn len(&self) -> usize {
        self.len
    }

    /// Bucket of the current block.
    #[inline(always)]
    fn current(&self) -> usize {
        self.block as usize & (self.ring - 1)
    }

    /// The heap region of bucket `b` and its size.
    #[inline(always)]
    fn heap_of(&mut self, b: usize) -> Option<(&mut [OpenEntry], &mut u32)> {
        let start = b * self.region;
        let region = self.slots.get_mut(start..start + self.region)?;
        Some((region, self.count.get_mut(b)?))
    }

    /// Leaves the split: packs the live entries into `slots[..]` (region by region;
    /// writes stay below the reads) and makes one heap of them over all slots.
    #[inline(never)]
    fn unsplit(&mut self, g: &[u32], target: &Target) {
        let mut w = 0usize;
        let cur = self.current();
        for b in 0..self.ring {
            let start = b * self.region;
            let n = self.count.get(b).copied().unwrap_or(0) as usize;
            let first = if b == cur { self.head as usize } else { 0 };
            for r in start + first..start + n {
                let Some(&e) = self.slots.get(r) else { break };
                if target.is_live(g, &e) {
                    if let Some(d) = self.slots.get_mut(w) {
                        *d = e;
                    }
                    w += 1;
                }
            }
        }
        self.split = false;
        self.ring = 1;
        self.region = self.slots.len();
        self.block = 0;
        self.count = [0; MAX_RING];
        self.count[0] = w as u32;
        self.head = 0;
        self.len = w;
        if let Some((heap, _)) = self.heap_of(0) {
            heapify(heap, w);
        }
    }

    /// Adds `e`; leaves the split or compacts when full; `OpenListFull` if even one heap
    /// of live entries over all slots has no room.
    #[inline(always)]
    fn push(&mut self, e: OpenEntry, g: &[u32], target: &Target) -> Result<(), PlanError> {
        // Inline: the common case, an entry for a later block whose region has room.
        if self.split {
            let j = e.f() >> self.shift;
            let ahead = j.wrapping_sub(self.block) as usize;
            if j > self.block && ahead < self.ring {
                let b = j as usize & (self.ring - 1);
                if let Some(n) = self.count.get_mut(b) {
                    if (*n as usize) < self.region {
                        if let Some(d) = self.slots.get_mut(b * self.region + *n as usize) {
                            *d = e;
                            *n += 1;
                            self.len += 1;
                            return Ok(());
                        }
                    }
                }
            }
        }
        self.push_rest(e, g, target)
    }

    /// [`Self::push`] out of line: into the current block, or leaving the split.
    #[inline(never)]
    fn push_rest(&mut self, e: OpenEntry, g: &[u32], target: &Target) -> Result<(), PlanError> {
        if self.split {
            let j = e.f() >> self.shift;
            if j > self.block {
                let ahead = (j - self.block) as usize;
                let b = j as usize & (self.ring - 1);
                let start = b * self.region;
                if let Some(n) = self.count.get_mut(b) {
                    if ahead < self.ring && (*n as usize) < self.region {
                        if let Some(d) = self.slots.get_mut(start + *n as usize) {
                            *d = e;
                            *n += 1;
                            self.len += 1;
                            return Ok(());
                        }
                    }
                }
            } else {
                let cur = self.current();
                let start = cur * self.region;
                let region = self.slots.get_mut(start..start + self.region);
                let n = self.count.get_mut(cur);
                if let (Some(region), Some(n)) = (region, n) {
                    if sorted_insert(region, &mut self.head, n, e) {
                        self.len += 1;
                        return Ok(());
                    }
                }
            }
            self.unsplit(g, target);
        }
        if let Some((heap, n)) = self.heap_of(0) {
            if heap_push(heap, n, e) {
                self.len += 1;
                return Ok(());
            }
        }
        // Compact: keep only the live entry of each open cell.
        let mut pushed = false;
        if let Some((heap, n)) = self.heap_of(0) {
            heap_retain(heap, n, |e| target.is_live(g, e));
            pushed = heap_push(heap, n, e);
        }
        self.len = self.count[0] as usize;
        if pushed {
            Ok(())
        } else {
            Err(PlanError::OpenListFull)
        }
    }

    /// How many blocks ahead of the current one the next non-empty bucket is (≥ 1), if
    /// any is.
    #[inline(always)]
    fn blocks_to_next(&self) -> Option<usize> {
        if self.len == 0 {
            return None;
        }
        let cur = self.current();
        (1..self.ring).find(|k| {
            self.count
                .get((cur + k) & (self.ring - 1))
                .is_some_and(|&n| n != 0)
        })
    }

    /// Removes the entry of smallest `(f, cell)` (stale entries included; the caller
    /// skips them).
    #[inline(always)]
    fn pop(&mut self, g: &[u32]) -> Option<OpenEntry> {
        if !self.split {
            let (heap, n) = self.heap_of(0)?;
            let e = heap_pop(heap, n)?;
            self.len = self.len.saturating_sub(1);
            return Some(e);
        }
        // Each advance moves to an occupied bucket: this ends.
        loop {
            let cur = self.current();
            let n = self.count.get_mut(cur)?;
            if self.head < *n {
                let e = *self.slots.get(cur * self.region + self.head as usize)?;
                self.head += 1;
                self.len = self.len.saturating_sub(1);
                return Some(e);
            }
            *n = 0;
            self.head = 0;
            self.advance(g)?;
        }
    }

    /// Moves to the next non-empty block (`None`: there is none) and sorts its region.
    /// Entries of cells expanded meanwhile are dropped first (each was improved after its
    /// push and expanded from the newer entry of an earlier block): less to sort, and the
    /// g lines of the others are loaded here together, instead of one cache miss per pop.
    #[inline(never)]
    fn advance(&mut self, g: &[u32]) -> Option<()> {
        let ahead = self.blocks_to_next()?;
        self.block = self.block.wrapping_add(ahead as u32);
        let cur = self.current();
        let (heap, n) = self.heap_of(cur)?;
        let mut kept = 0usize;
        for r in 0..*n as usize {
            let Some(&e) = heap.get(r) else { break };
            // Branch-free: whether an entry is stale is unpredictable. `kept ≤ r`, so
            // the store only overwrites an entry already read.
            let live = g.get(e.idx()).is_some_and(|&v| v & CLOSED == 0);
            if let Some(d) = heap.get_mut(kept) {
                *d = e;
            }
            kept += usize::from(live);
        }
        let dropped = (*n as usize).saturating_sub(kept);
        *n = kept as u32;
        if let Some(live) = heap.get_mut(..kept) {
            live.sort_unstable_by_key(|e| e.0);
        }
        self.len = self.len.saturating_sub(dropped);
        Some(())
    }
}

/// Inserts `e` into the ascending `region[*head .. *n]`, first moving that run to the
/// front if the region is full; false if it is full of unpopped entries.
#[inline(always)]
fn sorted_insert(region: &mut [OpenEntry], head: &mut u32, n: &mut u32, e: OpenEntry) -> bool {
    if *n as usize >= region.len() {
        if *head == 0 {
            return false;
        }
        region.copy_within(*head as usize..*n as usize, 0);
        *n -= *head;
        *head = 0;
    }
    // Shift the larger entries up by one from the end (a push into the current block is
    // rare and lands near its end: its f is at least the popped one's).
    let mut i = *n as usize;
    while i > *head as usize {
        let Some(&p) = region.get(i - 1) else { break };
        if !e.before(&p) {
            break;
        }
        if let Some(d) = region.get_mut(i) {
            *d = p;
        }
        i -= 1;
    }
    if let Some(d) = region.get_mut(i) {
        *d = e;
    }
    *n += 1;
    true
}

// ---- 4-ary min-heaps on `heap[..*len]` ------------------------------------------------

#[inline(always)]
fn heap_push(heap: &mut [OpenEntry], len: &mut u32, e: OpenEntry) -> bool {
    let n = *len as usize;
    if n >= heap.len() {
        return false;
    }
    // Sift the hole up from the end, then drop the entry into it.
    let mut i = n;
    *len += 1;
    while i > 0 {
        let p = (i - 1) / ARITY;
        let Some(&pe) = heap.get(p) else { break };
        if !e.before(&pe) {
            break;
        }
        if let Some(d) = heap.get_mut(i) {
            *d = pe;
        }
        i = p;
    }
    if let Some(d) = heap.get_mut(i) {
        *d = e;
    }
    true
}

/// The smallest child of node `i` (index and entry), if it has children in `heap[..len]`.
#[inline(always)]
fn min_child(heap: &[OpenEntry], i: usize, len: usize) -> Option<(usize, OpenEntry)> {
    let first = ARITY * i + 1;
    if first >= len {
        return None;
    }
    let end = (first + ARITY).min(len);
    let children = heap.get(first..end)?;
    let (mut m, mut me) = (first, OpenEntry(u64::MAX));
    for (j, c) in children.iter().enumerate() {
        if c.0 < me.0 {
            m = first + j;
            me = *c;
        }
    }
    Some((m, me))
}

/// Places `e` at hole `i` of `heap[..len]` and sifts it down.
fn sift_down_from(heap: &mut [OpenEntry], len: usize, mut i: usize, e: OpenEntry) {
    while let Some((m, me)) = min_child(heap, i, len) {
        if !me.before(&e) {
            break;
        }
        if let Some(d) = heap.get_mut(i) {
            *d = me;
        }
        i = m;
    }
    if let Some(d) = heap.get_mut(i) {
        *d = e;
    }
}

/// Removes the minimum. Bottom-up: the hole at the root walks down along the smallest
/// children to a leaf, then the last element is sifted up from there (fewer comparisons
/// than the classic sift-down: the last element belongs near the bottom).
#[inline(always)]
fn heap_pop(heap: &mut [OpenEntry], len: &mut u32) -> Option<OpenEntry> {
    if *len == 0 {
        return None;
    }
    let top = heap.first().copied()?;
    *len -= 1;
    let n = *len as usize;
    if n == 0 {
        return Some(top);
    }
    let last = heap.get(n).copied()?;
    let mut i = 0usize;
    while let Some((m, me)) = min_child(heap, i, n) {
        if let Some(d) = heap.get_mut(i) {
            *d = me;
        }
        i = m;
    }
    while i > 0 {
        let p = (i - 1) / ARITY;
        let Some(&pe) = heap.get(p) else { break };
        if !last.before(&pe) {
            break;
        }
        if let Some(d) = heap.get_mut(i) {
            *d = pe;
        }
        i = p;
    }
    if let Some(d) = heap.get_mut(i) {
        *d = last;
    }
    Some(top)
}

fn heapify(heap: &mut [OpenEntry], len: usize) {
    for i in (0..len.div_ceil(ARITY)).rev() {
        if let Some(&e) = heap.get(i) {
            sift_down_from(heap, len, i, e);
        }
    }
}

/// Drops entries for which `keep` is false and restores the heap property.
fn heap_retain(heap: &mut [OpenEntry], len: &mut u32, mut keep: impl FnMut(&OpenEntry) -> bool) {
    let mut w = 0usize;
    for r in 0..*len as usize {
        let Some(&e) = heap.get(r) else { break };
        if keep(&e) {
            if let Some(d) = heap.get_mut(w) {
                *d = e;
            }
            w += 1;
        }
    }
    *len = w as u32;
    heapify(heap, w);
}

/// The 8 moves: (dx, dy, diagonal).
const MOVES: [(i8, i8, bool); 8] = [
    (1, 0, false),
    (-1, 0, false),
    (0, 1, false),
    (0, -1, false),
    (1, 1, true),
    (1, -1, true),
    (-1, 1, true),
    (-1, -1, true),
];

#[inline]
fn passable(cost: u8) -> bool {
    cost < COST_INSCRIBED
}

/// The neighbour of local (x, y) along a move, if the move is legal (inside, passable,
/// no corner cutting).
#[inline]
fn neighbour(
    cells: &[u8],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    mv: (i8, i8, bool),
) -> Option<(usize, usize, u8)> {
    let nx = x.checked_add_signed(isize::from(mv.0))?;
    let ny = y.checked_add_signed(isize::from(mv.1))?;
    if nx >= width || ny >= height {
        return None;
    }
    let c = *cells.get(ny * width + nx)?;
    if !passable(c) {
        return None;
    }
    if mv.2 {
        let a = *cells.get(y * width + nx)?;
        let b = *cells.get(ny * width + x)?;
        if !passable(a) || !passable(b) {
            return None;
        }
    }
    Some((nx, ny, c))
}

/// The mutable state of one search.
struct Search<'g, 'h> {
    g: &'g mut [u32],
    open: OpenList<'h>,
    target: Target,
    max_open: u32,
}

impl Search<'_, '_> {
    /// Relaxes the legal moves out of cell `idx` = (x, y) with every step checked for
    /// overflow (the rare case; out of line to keep the fast loop's registers free).
    /// `straight` holds the costs east, west, south, north (`u8::MAX` off the map).
    #[inline(never)]
    fn expand_checked(
        &mut self,
        cells: &[u8],
        w: usize,
        idx: usize,
        (x, y): (usize, usize),
        gcur: u32,
        straight: [u8; 4],
    ) -> Result<(), PlanError> {
        let [ce, cw, cs, cn] = straight;
        let (pe, pw, ps, pn) = (passable(ce), passable(cw), passable(cs), passable(cn));
        let cost_at = |i: usize| cells.get(i).copied().unwrap_or(u8::MAX);
        if pe {
            self.relax(gcur, idx + 1, x + 1, y, ce, false)?;
        }
        if pw {
            self.relax(gcur, idx - 1, x - 1, y, cw, false)?;
        }
        if ps {
            self.relax(gcur, idx + w, x, y + 1, cs, false)?;
        }
        if pn {
            self.relax(gcur, idx - w, x, y - 1, cn, false)?;
        }
        if pe && ps {
            let i = idx + w + 1;
            self.relax(gcur, i, x + 1, y + 1, cost_at(i), true)?;
        }
        if pe && pn {
            let i = idx - w + 1;
            self.relax(gcur, i, x + 1, y - 1, cost_at(i), true)?;
        }
        if pw && ps {
            let i = idx + w - 1;
            self.relax(gcur, i, x - 1, y + 1, cost_at(i), true)?;
        }
        if pw && pn {
            let i = idx - w - 1;
            self.relax(gcur, i, x - 1, y - 1, cost_at(i), true)?;
        }
        Ok(())
    }

    /// Relaxes the step from a cell with cost-so-far `gcur` into cell `ni` = (nx, ny).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn relax(
        &mut self,
        gcur: u32,
        ni: usize,
        nx: usize,
        ny: usize,
        c: u8,
        diagonal: bool,
    ) -> Result<(), PlanError> {
        if !passable(c) {
            return Ok(());
        }
        let Some(slot) = self.g.get_mut(ni) else {
            return Ok(());
        };
        let gn = *slot;
        if gn & CLOSED != 0 {
            return Ok(());
        }
        let ng = gcur.saturating_add(self.target.config.step_cost(c, diagonal));
        if ng >= UNSEEN {
            return Err(PlanError::CostOverflow);
        }
        if ng >= gn {
            return Ok(());
        }
        *slot = ng;
        let f = ng
            .checked_add(self.target.h(nx, ny)?)
            .ok_or(PlanError::CostOverflow)?;
        self.open
            .push(OpenEntry::new(f, ni as u32), self.g, &self.target)?;
        self.max_open = self.max_open.max(self.open.len() as u32);
        Ok(())
    }
}

/// Splits a cell index into (x, y) without a division on 64-bit targets (Lemire's
/// `fastdiv`: `⌊n·M / 2^64⌋` with `M = ⌊(2^64 − 1) / w⌋ + 1` is exact for every 32-bit `n`);
/// 32-bit targets (Cortex-M4 has a hardware divider) divide.
#[derive(Clone, Copy)]
struct RowSplit {
    w: u32,
    #[cfg(target_pointer_width = "64")]
    magic: u64,
}

impl RowSplit {
    /// `w ≤ u32::MAX` (the caller checked `w · h ≤ u32::MAX`).
    fn new(w: usize) -> Self {
        let w = (w as u32).max(1);
        RowSplit {
            w,
            #[cfg(target_pointer_width = "64")]
            magic: (u64::MAX / u64::from(w)).wrapping_add(1),
        }
    }

    #[inline(always)]
    fn split(&self, i: u32) -> (usize, usize) {
        #[cfg(target_pointer_width = "64")]
        let y = if self.w == 1 {
            i
        } else {
            ((u128::from(self.magic) * u128::from(i)) >> 64) as u32
        };
        #[cfg(not(target_pointer_width = "64"))]
        let y = i / self.w;
        ((i - y * self.w) as usize, y as usize)
    }
}

/// Precomputed step terms for expansions that cannot overflow: `None` if some `h` on the
/// map reaches 2³¹ (then every step is checked).
#[derive(Clone, Copy)]
struct FastSteps {
    /// `L · base` of a straight and a diagonal step.
    straight_base: u32,
    diagonal_base: u32,
    base: u32,
    gx: usize,
    gy: usize,
    /// Below this g no step (≤ 1414 · (base + 252)) reaches `UNSEEN`.
    g_limit: u32,
}

impl FastSteps {
    fn new(config: &PlanConfig, w: usize, h: usize, gx: usize, gy: usize) -> Option<Self> {
        let far_x = gx.max(w.saturating_sub(1) - gx) as u32;
        let far_y = gy.max(h.saturating_sub(1) - gy) as u32;
        if config.heuristic(far_x, far_y) >= 1 << 31 {
            return None;
        }
        let base = config.base;
        Some(FastSteps {
            straight_base: STEP_STRAIGHT * base,
            diagonal_base: STEP_DIAGONAL * base,
            base,
            gx,
            gy,
            g_limit: UNSEEN.checked_sub(STEP_DIAGONAL * (base + u32::from(COST_INSCRIBED)))?,
        })
    }

    /// The heuristic in `u32` (every value on the map is < 2³¹, see `new`).
    #[inline(always)]
    fn h(&self, x: usize, y: usize) -> u32 {
        let dx = x.abs_diff(self.gx) as u32;
        let dy = y.abs_diff(self.gy) as u32;
        let (mx, mn) = if dx > dy { (dx, dy) } else { (dy, dx) };
        self.base * (STEP_STRAIGHT * mx + (STEP_DIAGONAL - STEP_STRAIGHT) * mn)
    }
}

/// Plans an optimal path from `start` to `goal` (global cells) on `map`.
pub fn plan(
    map: &CostView<'_>,
    start: CellCoord,
    goal: CellCoord,
    config: &PlanConfig,
    scratch: &mut ScratchMut<'_>,
    path: &mut [CellCoord],
) -> Result<PlanOutcome, PlanError> {
    let (w, h) = (map.width(), map.height());
    let cells = map.cells();
    let n = w * h; // CostView guarantees w·h == cells.len()
    let (sx, sy) = map.local(start).ok_or(PlanError::StartOutside)?;
    let (gx, gy) = map.local(goal).ok_or(PlanError::GoalOutside)?;
    if config.base == 0 || config.base > MAX_BASE {
        return Err(PlanError::InvalidConfig);
    }
    if !cells.get(sy * w + sx).copied().is_some_and(passable) {
        return Err(PlanError::StartBlocked);
    }
    if !cells.get(gy * w + gx).copied().is_some_and(passable) {
        return Err(PlanError::GoalBlocked);
    }
    if n > u32::MAX as usize {
        return Err(PlanError::ScratchTooSmall { needed: n });
    }
    let g = scratch
        .g
        .get_mut(..n)
        .ok_or(PlanError::ScratchTooSmall { needed: n })?;
    g.fill(UNSEEN);
    let s_idx = sy * w + sx;
    let g_idx = gy * w + gx;
    let target = Target {
        config: *config,
        gx,
        gy,
        w: w as u32,
    };
    let h0 = target.h(sx, sy)?;
    let mut search = Search {
        g,
        open: OpenList::new(&mut *scratch.open, config.base, h0),
        target,
        max_open: 1,
    };
    if let Some(gs) = search.g.get_mut(s_idx) {
        *gs = 0;
    }
    search
        .open
        .push(OpenEntry::new(h0, s_idx as u32), search.g, &search.target)?;
    let mut expanded = 0u32;
    let mut found = false;
    let rows = RowSplit::new(w);
    let fast = FastSteps::new(config, w, h, gx, gy);
    while let Some(e) = search.open.pop(search.g) {
        let idx = e.idx();
        let Some(gslot) = search.g.get_mut(idx) else {
            continue;
        };
        let gcur = *gslot;
        if gcur & CLOSED != 0 {
            continue; // stale: this cell was expanded with a smaller g already
        }
        *gslot = gcur | CLOSED;
        if idx == g_idx {
            found = true;
            break;
        }
        expanded = expanded.saturating_add(1);
        let (x, y) = rows.split(idx as u32);
        let has_w = x > 0;
        let has_e = x + 1 < w;
        let has_n = y > 0;
        let has_s = y + 1 < h;
        let cost_at = |i: usize| cells.get(i).copied().unwrap_or(u8::MAX);
        let ce = if has_e { cost_at(idx + 1) } else { u8::MAX };
        let cw = if has_w { cost_at(idx - 1) } else { u8::MAX };
        let cs = if has_s { cost_at(idx + w) } else { u8::MAX };
        let cn = if has_n { cost_at(idx - w) } else { u8::MAX };
        let (pe, pw, ps, pn) = (passable(ce), passable(cw), passable(cs), passable(cn));
        if let Some(fast) = fast.filter(|f| gcur < f.g_limit) {
            // No step from here can overflow and every f fits. All eight neighbours are
            // tested first, branch-free (one signed compare covers "closed" — top bit
            // set: negative — and "not better"), into a bit mask; then only the improved
            // ones are updated and pushed: one loop instead of eight unpredictable
            // branches.
            let (sb, db) = (fast.straight_base, fast.diagonal_base);
            let legal_straight = [pe, pw, ps, pn];
            let mut mask = 0u32;
            let mut next = [(0usize, 0u32); 8];
            for (k, (&(dx, dy, diagonal), n)) in MOVES.iter().zip(next.iter_mut()).enumerate() {
                // Off the map (or wrapped into the next row) only where `legal` is false.
                let ni = idx.wrapping_add_signed(isize::from(dx) + isize::from(dy) * w as isize);
                let c = cost_at(ni);
                let legal = if diagonal {
                    let e_or_w = if dx > 0 { pe } else { pw };
                    let s_or_n = if dy > 0 { ps } else { pn };
                    e_or_w & s_or_n & passable(c)
                } else {
                    legal_straight.get(k).copied().unwrap_or(false)
                };
                let ng = if diagonal {
                    gcur + db + STEP_DIAGONAL * u32::from(c)
                } else {
                    gcur + sb + STEP_STRAIGHT * u32::from(c)
                };
                let old = search.g.get(ni).copied().unwrap_or(0);
                let better = legal & ((old as i32) > (ng as i32));
                mask |= u32::from(better) << k;
                *n = (ni, ng);
            }
            while mask != 0 {
                let k = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let (Some(&(ni, ng)), Some(&(dx, dy, _))) = (next.get(k), MOVES.get(k)) else {
                    break;
                };
                if let Some(slot) = search.g.get_mut(ni) {
                    *slot = ng;
                }
                let nx = x.wrapping_add_signed(isize::from(dx));
                let ny = y.wrapping_add_signed(isize::from(dy));
                let f = ng + fast.h(nx, ny);
                search
                    .open
                    .push(OpenEntry::new(f, ni as u32), search.g, &search.target)?;
            }
            search.max_open = search.max_open.max(search.open.len() as u32);
            continue;
        }
        search.expand_checked(cells, w, idx, (x, y), gcur, [ce, cw, cs, cn])?;
    }
    let max_open = search.max_open;
    let g = search.g;
    if !found {
        return Err(PlanError::NoPath);
    }
    let gval = |i: usize| -> Option<u32> {
        let v = g.get(i).copied()? & !CLOSED;
        (v != UNSEEN).then_some(v)
    };
    let total = gval(g_idx).ok_or(PlanError::NoPath)?;

    // Walk back from the goal along g-equalities, writing goal → start.
    let mut len = 0usize;
    let (mut x, mut y) = (gx, gy);
    loop {
        if let Some(p) = path.get_mut(len) {
            *p = map.global(x, y);
        }
        len += 1;
        if (x, y) == (sx, sy) {
            break;
        }
        if len > n {
            return Err(PlanError::NoPath); // unreachable: g strictly decreases
        }
        let gcur = gval(y * w + x).ok_or(PlanError::NoPath)?;
        let c = cells.get(y * w + x).copied().unwrap_or(u8::MAX);
        let mut prev = None;
        for mv in MOVES {
            let Some((px, py, _)) = neighbour(cells, w, h, x, y, mv) else {
                continue;
            };
            if let Some(gp) = gval(py * w + px) {
                if gp.checked_add(config.step_cost(c, mv.2)) == Some(gcur) {
                    prev = Some((px, py));
                    break;
                }
            }
        }
        match prev {
            Some((px, py)) => (x, y) = (px, py),
            None => return Err(PlanError::NoPath), // unreachable, see the module docs
        }
    }
    if len > path.len() {
        return Err(PlanError::PathTooLong { needed: len });
    }
    if let Some(p) = path.get_mut(..len) {
        p.reverse();
    }
    Ok(PlanOutcome {
        cost: total,
        len,
        expanded,
        max_open,
    })
}

impl<const W: usize, const H: usize> Costmap<W, H> {
    /// Plans on this costmap with static scratch (`CELLS` ≥ `W·H`).
    pub fn plan<const CELLS: usize, const OPEN: usize>(
        &self,
        start: CellCoord,
        goal: CellCoord,
        config: &PlanConfig,
        scratch: &mut PlanScratch<CELLS, OPEN>,
        path: &mut [CellCoord],
    ) -> Result<PlanOutcome, PlanError> {
        let view = self
            .view()
            .map_err(|_| PlanError::ScratchTooSmall { needed: W * H })?;
        plan(&view, start, goal, config, &mut scratch.as_mut(), path)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_diagonal_costs() {
        let cells = [0u8; 25];
        let view = CostView::new(CellCoord::new(0, 0), 5, 5, &cells).unwrap();
        let mut g = [0u32; 25];
        let mut open = [OpenEntry::EMPTY; 64];
        let mut path = [CellCoord::default(); 8];
        let cfg = PlanConfig::new(1).unwrap();
        let out = plan(
            &view,
            CellCoord::new(0, 0),
            CellCoord::new(4, 4),
            &cfg,
            &mut ScratchMut::new(&mut g, &mut open),
            &mut path,
        )
        .unwrap();
        assert_eq!(out.cost, 4 * 1414);
        assert_eq!(out.len, 5);
        assert_eq!(path[0], CellCoord::new(0, 0));
        assert_eq!(path[4], CellCoord::new(4, 4));
    }

    #[test]
    fn no_corner_cutting_and_errors() {
        // 3x3, obstacles at (1,0) and (0,1): (0,0) is sealed off diagonally.
        let mut cells = [0u8; 9];
        cells[1] = 254;
        cells[3] = 254;
        let view = CostView::new(CellCoord::new(10, 10), 3, 3, &cells).unwrap();
        let mut g = [0u32; 9];
        let mut open = [OpenEntry::EMPTY; 16];
        let mut path = [CellCoord::default(); 9];
        let cfg = PlanConfig::DEFAULT;
        let mut s = ScratchMut::new(&mut g, &mut open);
        let r = plan(
            &view,
            CellCoord::new(10, 10),
            CellCoord::new(12, 12),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::NoPath));
        let r = plan(
            &view,
            CellCoord::new(11, 10),
            CellCoord::new(12, 12),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::StartBlocked));
        let r = plan(
            &view,
            CellCoord::new(12, 12),
            CellCoord::new(10, 11),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::GoalBlocked));
        let r = plan(
            &view,
            CellCoord::new(9, 10),
            CellCoord::new(12, 12),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::StartOutside));
        let r = plan(
            &view,
            CellCoord::new(12, 12),
            CellCoord::new(13, 12),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::GoalOutside));
        let r = plan(
            &view,
            CellCoord::new(12, 12),
            CellCoord::new(12, 12),
            &cfg,
            &mut s,
            &mut path,
        );
        assert_eq!(r.map(|o| (o.cost, o.len)), Ok((0, 1)));
        let mut short = [CellCoord::default(); 2];
        let r = plan(
            &view,
            CellCoord::new(12, 10),
            CellCoord::new(10, 12),
            &cfg,
            &mut s,
            &mut short,
        );
        assert_eq!(r, Err(PlanError::PathTooLong { needed: 4 }));
        let mut g2 = [0u32; 4];
        let mut s2 = ScratchMut::new(&mut g2, &mut open);
        let r = plan(
            &view,
            CellCoord::new(12, 10),
            CellCoord::new(10, 12),
            &cfg,
            &mut s2,
            &mut path,
        );
        assert_eq!(r, Err(PlanError::ScratchTooSmall { needed: 9 }));
        assert_eq!(PlanConfig::new(0), Err(PlanError::InvalidConfig));
    }
}
