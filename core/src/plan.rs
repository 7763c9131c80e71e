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
//! # Memory (caller-provided, sized at compile time)
//!
//! [`PlanScratch<CELLS, OPEN>`] holds one `u32` g-cost per cell and a 4-ary min-heap of at
//! most `OPEN` entries (8 bytes: `f << 32 | cell`). No parent pointers are stored: the path is
//! recovered by walking back from the goal to any neighbour `p` with
//! `g[p] + step(p → cur) == g[cur]` — such a neighbour is on an optimal path because every
//! finite `g` is the cost of a real path, and the cell that last improved `cur` satisfies
//! it — saving a per-cell parent array. The top bit of a cell's g marks it expanded
//! (closed), so path costs must stay below 2³¹ − 1 ([`PlanError::CostOverflow`]; a
//! max-cost diagonal step is 4·10⁵, so that is > 5000 such steps). Stale heap entries (a
//! cell whose `g` improved after the push) are skipped on pop by that bit and compacted
//! away when the heap fills; if the heap is still full the search fails with
//! [`PlanError::OpenListFull`] rather than returning a
//! wrong answer. For the default coprocessor map (128 × 128) with
//! `OPEN = `[`DEFAULT_OPEN_CAPACITY`]` = 2048` this is 64 KiB + 16 KiB (random 128 × 128
//! costmaps need at most ~1000 live entries, see `core/tests/map_plan.rs`). The path goes into a caller's `&mut [CellCoord]` (start first);
//! [`PlanError::PathTooLong`] says how long it would have been.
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
/// Heap capacity recommended for the 128 × 128 coprocessor map (16 KiB).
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
    /// The open list (heap) capacity was exhausted.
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

    /// Chunk header view: the next chunk.
    #[inline(always)]
    fn next(&self) -> u32 {
        (self.0 >> 32) as u32
    }

    /// Chunk header view: entries in the chunk.
    #[inline(always)]
    fn count(&self) -> usize {
        (self.0 & 0xFFFF_FFFF) as usize
    }
}

/// Borrowed planner scratch (the host builds it from `Vec`s; firmware from a
/// [`PlanScratch`]).
pub struct ScratchMut<'a> {
    g: &'a mut [u32],
    open: &'a mut [OpenEntry],
}

impl<'a> ScratchMut<'a> {
    /// `g` needs one element per map cell; `open` is the heap capacity.
    pub fn new(g: &'a mut [u32], open: &'a mut [OpenEntry]) -> Self {
        ScratchMut { g, open }
    }
}

/// Planner scratch owned in static memory: `CELLS` g-costs and an `OPEN`-entry heap.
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
    /// Largest heap size reached.
    pub max_open: u32,
}

/// Children per node of the fallback heap (a 4-ary heap is shallower than a binary one).
const ARITY: usize = 4;
/// Slots per chunk of the radix queue: one header and 7 entries, 64 bytes (a cache line).
const CHUNK: usize = 8;
/// Entries per chunk.
const CHUNK_ENTRIES: usize = CHUNK - 1;
/// Radix buckets: bucket 0 holds `f == last`, bucket `b ≥ 1` the `f` whose highest bit
/// differing from `last` is bit `b − 1`.
const BUCKETS: usize = 33;
/// "No chunk" in a chunk link or bucket head.
const NIL: u32 = u32::MAX;

/// Radix bucket of key `f` relative to the last extracted key (`f ≥ last`).
#[inline(always)]
fn bucket_of(f: u32, last: u32) -> usize {
    (u32::BITS - (f ^ last).leading_zeros()) as usize
}

/// A chunk header: link to the next chunk of the bucket (or of the free list) and the
/// number of entries in this chunk (0 for a free chunk).
#[inline(always)]
fn header(next: u32, count: usize) -> OpenEntry {
    OpenEntry((u64::from(next) << 32) | (count as u64 & 0xFFFF_FFFF))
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

/// The open list over the caller's slots: a radix queue while it fits, then a 4-ary heap.
///
/// Radix mode (A*'s keys are monotone: every pushed `f` is ≥ the last popped one, since
/// the heuristic is consistent): 33 buckets, each a singly linked list of 8-slot chunks
/// (header + 7 entries) carved from `slots`. Push: O(1), into the head chunk of bucket
/// `bucket_of(f, last)`. Pop: LIFO from bucket 0 (`f == last`); when it is empty, the
/// lowest non-empty bucket `b` is redistributed: `last` becomes its minimum (tracked per
/// bucket on insert) and each of its entries moves to a bucket `< b`. Each entry moves at
/// most 32 times, in practice 2–4 times, over sequential memory: no sift, no compare
/// chain, far fewer branch misses than a heap.
///
/// Heap mode: if chunks run out (a push finds none free, or a redistribution of bucket
/// `b` might need more than the free ones: at most `b`), all live entries are packed
/// into a contiguous prefix of `slots` (stale ones dropped) and heapified, and the search
/// continues on the exact 4-ary heap, which needs only one slot per open cell. So a
/// capacity of one slot per map cell never runs out, as before, and a smaller one
/// fails with [`PlanError::OpenListFull`] only when the heap itself is full of live
/// entries. Both modes pop in exact `f` order, so the cost is optimal either way.
struct OpenList<'a> {
    slots: &'a mut [OpenEntry],
    /// Entries stored (live and stale).
    len: usize,
    radix: bool,
    /// Head chunk of each bucket (`NIL`: empty).
    head: [u32; BUCKETS],
    /// Smallest `f` inserted into each bucket since it was last emptied.
    min_f: [u32; BUCKETS],
    /// Bit `b` set iff bucket `b` is non-empty.
    nonempty: u64,
    /// The last extracted key.
    last: u32,
    /// Chunks that fit into `slots`.
    chunks: u32,
    /// Chunks `fresh..chunks` were never used.
    fresh: u32,
    /// Free list of released chunks (linked through their headers).
    free: u32,
    /// Free chunks (free list + never used).
    available: u32,
}

impl<'a> OpenList<'a> {
    fn new(slots: &'a mut [OpenEntry]) -> Self {
        let chunks = u32::try_from(slots.len() / CHUNK)
            .unwrap_or(NIL - 1)
            .min(NIL - 1);
        OpenList {
            slots,
            len: 0,
            radix: true,
            head: [NIL; BUCKETS],
            min_f: [u32::MAX; BUCKETS],
            nonempty: 0,
            last: 0,
            chunks,
            fresh: 0,
            free: NIL,
            available: chunks,
        }
    }

    // ---- radix mode -------------------------------------------------------------------

    #[inline(always)]
    fn alloc_chunk(&mut self) -> Option<u32> {
        if self.free != NIL {
            let c = self.free;
            let hdr = *self.slots.get(c as usize * CHUNK)?;
            self.free = hdr.next();
            self.available -= 1;
            Some(c)
        } else if self.fresh < self.chunks {
            let c = self.fresh;
            self.fresh += 1;
            self.available -= 1;
            Some(c)
        } else {
            None
        }
    }

    #[inline(always)]
    fn release_chunk(&mut self, c: u32) {
        if let Some(h) = self.slots.get_mut(c as usize * CHUNK) {
            *h = header(self.free, 0);
            self.free = c;
            self.available += 1;
        }
    }

    /// Inserts `e` into bucket `b` (`len` unchanged). False if no chunk is free.
    #[inline(always)]
    fn insert(&mut self, e: OpenEntry, b: usize) -> bool {
        let (Some(&first), Some(m)) = (self.head.get(b), self.min_f.get_mut(b)) else {
            return false;
        };
        *m = (*m).min(e.f());
        if first != NIL {
            let base = first as usize * CHUNK;
            if let Some(chunk) = self.slots.get_mut(base..base + CHUNK) {
                if let [hdr, entries @ ..] = chunk {
                    let count = hdr.count();
                    if let Some(slot) = entries.get_mut(count) {
                        *slot = e;
                        *hdr = header(hdr.next(), count + 1);
                        return true;
                    }
                }
            }
        }
        let Some(c) = self.alloc_chunk() else {
            return false;
        };
        let base = c as usize * CHUNK;
        if let Some([hdr, slot]) = self.slots.get_mut(base..base + 2) {
            *hdr = header(first, 1);
            *slot = e;
        }
        if let Some(h) = self.head.get_mut(b) {
            *h = c;
        }
        self.nonempty |= 1u64 << b;
        true
    }

    /// Pops the newest entry of bucket 0, if any.
    #[inline(always)]
    fn pop_bucket0(&mut self) -> Option<OpenEntry> {
        let first = self.head[0];
        if first == NIL {
            return None;
        }
        let base = first as usize * CHUNK;
        let Some([hdr, entries @ ..]) = self.slots.get_mut(base..base + CHUNK) else {
            self.head[0] = NIL; // unreachable: chunk indices are < slots.len() / CHUNK
            self.nonempty &= !1;
            return None;
        };
        let count = hdr.count();
        let next = hdr.next();
        let e = count.checked_sub(1).and_then(|i| entries.get(i)).copied();
        if count <= 1 {
            self.head[0] = next;
            if next == NIL {
                self.nonempty &= !1;
            }
            self.release_chunk(first);
        } else {
            *hdr = header(next, count - 1);
        }
        if e.is_some() {
            self.len -= 1;
        }
        e
    }

    /// Empties bucket `b` into the buckets below it. Needs at most `b` free chunks (the
    /// targets are empty; each ends with at most one partly filled chunk, and each source
    /// chunk is released before its entries move). False only if that failed.
    fn redistribute(&mut self, b: usize) -> bool {
        let (Some(h), Some(m)) = (self.head.get_mut(b), self.min_f.get_mut(b)) else {
            return false;
        };
        let mut c = core::mem::replace(h, NIL);
        let last = core::mem::replace(m, u32::MAX);
        self.nonempty &= !(1u64 << b);
        self.last = last;
        let mut buf = [OpenEntry::EMPTY; CHUNK_ENTRIES];
        while c != NIL {
            let base = c as usize * CHUNK;
            let Some(chunk) = self.slots.get(base..base + CHUNK) else {
                return false;
            };
            let [hdr, entries @ ..] = chunk else {
                return false;
            };
            let n = hdr.count().min(CHUNK_ENTRIES);
            let next = hdr.next();
            let (Some(src), Some(dst)) = (entries.get(..n), buf.get_mut(..n)) else {
                return false;
            };
            dst.copy_from_slice(src);
            self.release_chunk(c);
            for i in 0..n {
                let Some(&e) = buf.get(i) else { break };
                if !self.insert(e, bucket_of(e.f(), last)) {
                    return false;
                }
            }
            c = next;
        }
        true
    }

    /// Leaves radix mode: packs the live entries into `slots[..len]` and heapifies them.
    fn to_heap(&mut self, g: &[u32], target: &Target) {
        let mut w = 0usize;
        for c in 0..self.fresh as usize {
            let base = c * CHUNK;
            // Writes stay below the read position: w ≤ 7·c + i < 8·c + 1 + i.
            let Some(&hdr) = self.slots.get(base) else {
                break;
            };
            for i in 0..hdr.count().min(CHUNK_ENTRIES) {
                let Some(&e) = self.slots.get(base + 1 + i) else {
                    break;
                };
                if target.is_live(g, &e) {
                    if let Some(d) = self.slots.get_mut(w) {
                        *d = e;
                    }
                    w += 1;
                }
            }
        }
        self.radix = false;
        self.len = w;
        self.heapify();
    }

    // ---- both modes -------------------------------------------------------------------

    /// Adds `e`; compacts or changes mode when full; `OpenListFull` if even the heap of
    /// live entries has no room.
    #[inline(always)]
    fn push(&mut self, e: OpenEntry, g: &[u32], target: &Target) -> Result<(), PlanError> {
        if self.radix {
            let f = e.f();
            // f < last cannot happen with a consistent heuristic; the heap handles it anyway.
            if f >= self.last && self.insert(e, bucket_of(f, self.last)) {
                self.len += 1;
                return Ok(());
            }
            self.to_heap(g, target);
        }
        if self.heap_push(e) {
            return Ok(());
        }
        // Compact: keep only the live entry of each open cell.
        self.heap_retain(|e| target.is_live(g, e));
        if self.heap_push(e) {
            Ok(())
        } else {
            Err(PlanError::OpenListFull)
        }
    }

    /// Removes an entry of smallest `f` (stale entries included; the caller skips them).
    #[inline(always)]
    fn pop(&mut self, g: &[u32], target: &Target) -> Result<Option<OpenEntry>, PlanError> {
        while self.radix {
            if self.head[0] != NIL {
                if let Some(e) = self.pop_bucket0() {
                    return Ok(Some(e));
                }
                continue; // an empty chunk was released
            }
            if self.nonempty & !1 == 0 {
                return Ok(None);
            }
            let b = (self.nonempty & !1).trailing_zeros() as usize;
            if (self.available as usize) < b {
                self.to_heap(g, target);
                break;
            }
            if !self.redistribute(b) {
                return Err(PlanError::OpenListFull); // unreachable: b chunks were free
            }
        }
        Ok(self.heap_pop())
    }

    // ---- heap mode (4-ary min-heap on slots[..len]) -----------------------------------

    fn heap_push(&mut self, e: OpenEntry) -> bool {
        if self.len >= self.slots.len() {
            return false;
        }
        // Sift the hole up from the end, then drop the entry into it.
        let mut i = self.len;
        self.len += 1;
        while i > 0 {
            let p = (i - 1) / ARITY;
            let Some(&pe) = self.slots.get(p) else { break };
            if !e.before(&pe) {
                break;
            }
            if let Some(d) = self.slots.get_mut(i) {
                *d = pe;
            }
            i = p;
        }
        if let Some(d) = self.slots.get_mut(i) {
            *d = e;
        }
        true
    }

    /// The smallest child of node `i` (index and entry), if it has children.
    #[inline(always)]
    fn min_child(&self, i: usize, len: usize) -> Option<(usize, OpenEntry)> {
        let first = ARITY * i + 1;
        if first >= len {
            return None;
        }
        let end = (first + ARITY).min(len);
        let children = self.slots.get(first..end)?;
        let (mut m, mut me) = (first, OpenEntry(u64::MAX));
        for (j, c) in children.iter().enumerate() {
            if c.0 < me.0 {
                m = first + j;
                me = *c;
            }
        }
        Some((m, me))
    }

    /// Places `e` at hole `i` and sifts it down.
    fn sift_down_from(&mut self, mut i: usize, e: OpenEntry) {
        while let Some((m, me)) = self.min_child(i, self.len) {
            if !me.before(&e) {
                break;
            }
            if let Some(d) = self.slots.get_mut(i) {
                *d = me;
            }
            i = m;
        }
        if let Some(d) = self.slots.get_mut(i) {
            *d = e;
        }
    }

    /// Removes the minimum. Bottom-up: the hole at the root walks down along the smallest
    /// children to a leaf, then the last element is sifted up from there.
    fn heap_pop(&mut self) -> Option<OpenEntry> {
        if self.len == 0 {
            return None;
        }
        let top = self.slots.first().copied()?;
        self.len -= 1;
        let len = self.len;
        if len == 0 {
            return Some(top);
        }
        let last = self.slots.get(len).copied()?;
        let mut i = 0usize;
        while let Some((m, me)) = self.min_child(i, len) {
            if let Some(d) = self.slots.get_mut(i) {
                *d = me;
            }
            i = m;
        }
        while i > 0 {
            let p = (i - 1) / ARITY;
            let Some(&pe) = self.slots.get(p) else { break };
            if !last.before(&pe) {
                break;
            }
            if let Some(d) = self.slots.get_mut(i) {
                *d = pe;
            }
            i = p;
        }
        if let Some(d) = self.slots.get_mut(i) {
            *d = last;
        }
        Some(top)
    }

    fn heapify(&mut self) {
        for i in (0..self.len.div_ceil(ARITY)).rev() {
            if let Some(&e) = self.slots.get(i) {
                self.sift_down_from(i, e);
            }
        }
    }

    /// Drops entries for which `keep` is false and restores the heap property.
    fn heap_retain(&mut self, mut keep: impl FnMut(&OpenEntry) -> bool) {
        let mut w = 0usize;
        for r in 0..self.len {
            let Some(&e) = self.slots.get(r) else { break };
            if keep(&e) {
                if let Some(d) = self.slots.get_mut(w) {
                    *d = e;
                }
                w += 1;
            }
        }
        self.len = w;
        self.heapify();
    }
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
        self.max_open = self.max_open.max(self.open.len as u32);
        Ok(())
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
    let mut search = Search {
        g,
        open: OpenList::new(&mut *scratch.open),
        target: Target {
            config: *config,
            gx,
            gy,
            w: w as u32,
        },
        max_open: 1,
    };
    let s_idx = sy * w + sx;
    let g_idx = gy * w + gx;
    if let Some(gs) = search.g.get_mut(s_idx) {
        *gs = 0;
    }
    let h0 = search.target.h(sx, sy)?;
    search
        .open
        .push(OpenEntry::new(h0, s_idx as u32), search.g, &search.target)?;
    let mut expanded = 0u32;
    let mut found = false;
    let w32 = w as u32;
    while let Some(e) = search.open.pop(search.g, &search.target)? {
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
        // n <= u32::MAX was checked: 32-bit division is several times cheaper.
        let (x, y) = ((idx as u32 % w32) as usize, (idx as u32 / w32) as usize);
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
        if pe {
            search.relax(gcur, idx + 1, x + 1, y, ce, false)?;
        }
        if pw {
            search.relax(gcur, idx - 1, x - 1, y, cw, false)?;
        }
        if ps {
            search.relax(gcur, idx + w, x, y + 1, cs, false)?;
        }
        if pn {
            search.relax(gcur, idx - w, x, y - 1, cn, false)?;
        }
        if pe && ps {
            let i = idx + w + 1;
            search.relax(gcur, i, x + 1, y + 1, cost_at(i), true)?;
        }
        if pe && pn {
            let i = idx - w + 1;
            search.relax(gcur, i, x + 1, y - 1, cost_at(i), true)?;
        }
        if pw && ps {
            let i = idx + w - 1;
            search.relax(gcur, i, x - 1, y + 1, cost_at(i), true)?;
        }
        if pw && pn {
            let i = idx - w - 1;
            search.relax(gcur, i, x - 1, y - 1, cost_at(i), true)?;
        }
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
