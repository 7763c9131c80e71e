//! The v2 coding of one camera frame's cell observations ([`CellChunk`]s).
//!
//! A frame's observations are the cells of the camera's ground footprint that fall inside
//! the coprocessor's window, each with one evidence value per class. v1 sent every cell as
//! a global `(x, y)` varint pair and four raw codes, about 12 bytes a cell once framed and
//! acknowledged. v2 codes what the frame really holds, chosen from byte counts measured
//! on the default world's held-out runs (`docs/WIRE.md`, "Why this coding"):
//!
//! * **Cells sorted by row, positions relative to the window.** Within one frame every
//!   cell appears once, and fusion of distinct cells commutes, so the host may send them in
//!   row-major order (y, then x) without changing the map. A cell is then mostly "the next
//!   one in the row": one bit. Otherwise a 0 bit, the row step `dy` (Exp-Golomb), and the
//!   gap to the previous cell (same row, Exp-Golomb) or the column (new row,
//!   `ceil(log2 W)` bits). Measured: 0.18 bytes a cell.
//! * **Evidence predicted from the neighbours already sent.** The segmentation is smooth
//!   in space, so each class's evidence is predicted from the cells to the left (`a`),
//!   above (`b`) and above-left (`c`) by LOCO-I's median edge detector (`median(a, b,
//!   a + b − c)`; `a`, else `b`, else 0 where neighbours are missing), and only the
//!   residual travels, wrapped to `i8`.
//! * **Adaptive Rice codes.** Each class keeps LOCO-I's running sum of residual magnitudes
//!   `A` over a count `N` (halved at 64, reset per frame); the Rice parameter is the
//!   smallest `k` with `N·2^k ≥ A`, so no code table travels. A residual whose quotient
//!   reaches [`RICE_ESCAPE`] is sent as 16 ones and its 8-bit zig-zag value. Measured:
//!   2.2 bytes a cell, against 4 raw bytes.
//!
//! The coding state (previous position, one row of values, Rice statistics) runs across
//! the chunks of a frame, so a frame may be cut at any cell; chunks are therefore applied
//! strictly in order (the window layer guarantees it), and a chunk with `start` set opens
//! a new frame and resets the state.
//!
//! [`CellDecoder::apply`] validates a whole chunk before it changes anything: a first pass
//! parses every code (positions inside the window and strictly increasing, the cell count
//! reached, only zero padding after it), the second decodes and hands the cells out. So a
//! chunk is applied whole or not at all, whatever its bytes. The decoder's state is one
//! row of the window (`W·(K+2)` bytes) and needs no other buffer.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use postcard::experimental::max_size::MaxSize;

/// Most coded bytes in one [`CellChunk`].
pub const MAX_CHUNK_BYTES: usize = 240;

/// A Rice quotient at or above this is escaped (16 ones, then 8 bits of the zig-zag value).
pub const RICE_ESCAPE: u32 = 16;
/// Largest Rice parameter.
const RICE_MAX_K: u32 = 7;
/// The running statistics halve when the count reaches this.
const RICE_RESET: u32 = 64;
/// Longest Exp-Golomb prefix accepted (values < 2^16).
const EG_MAX_PREFIX: u32 = 16;
/// Largest coded size of one cell in bits: position (1 + Exp-Golomb dy + the column or
/// the gap) plus `K` escaped residuals.
pub const fn max_cell_bits(k: usize) -> usize {
    1 + 2 * (EG_MAX_PREFIX as usize + 1) + 2 * (EG_MAX_PREFIX as usize + 1) + k * 24
}

/// Consecutive cells of one frame, coded as in the module docs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct CellChunk {
    /// Opens a frame: the coding state starts afresh.
    pub start: bool,
    /// Cells in this chunk (≥ 1).
    pub cells: u16,
    /// The codes, most significant bit first, zero-padded to a byte.
    pub bits: Vec<u8, MAX_CHUNK_BYTES>,
}

/// Why a chunk was refused (nothing of it was applied).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellError {
    /// The codes end before `cells` cells were read, or a code is malformed.
    Truncated,
    /// A cell lies outside the window or does not follow the previous one in row order.
    BadPosition,
    /// Bits other than zero padding follow the last cell, or `cells` is 0.
    BadLength,
    /// A chunk without `start` arrived while no frame was open.
    NoFrame,
    /// The encoder's chunk buffer is smaller than one cell (host side only).
    ChunkTooSmall,
}

impl core::fmt::Display for CellError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            CellError::Truncated => "cell chunk ends inside a code",
            CellError::BadPosition => "cell outside the window or out of row order",
            CellError::BadLength => "cell chunk has a wrong cell count or trailing bits",
            CellError::NoFrame => "continuation chunk without an open frame",
            CellError::ChunkTooSmall => "chunk capacity smaller than one cell",
        })
    }
}

impl core::error::Error for CellError {}

/// LOCO-I's running residual statistics, per class.
#[derive(Clone, Copy, Debug)]
struct Rice<const K: usize> {
    sum: [u32; K],
    count: u32,
}

impl<const K: usize> Rice<K> {
    const fn new() -> Self {
        Rice {
            sum: [4; K],
            count: 1,
        }
    }

    fn parameter(&self, class: usize) -> u32 {
        let a = self.sum.get(class).copied().unwrap_or(0);
        let mut k = 0;
        while k < RICE_MAX_K && (self.count << k) < a {
            k += 1;
        }
        k
    }

    fn update(&mut self, residuals: &[i8; K]) {
        for (s, r) in self.sum.iter_mut().zip(residuals) {
            *s = s.saturating_add(u32::from(r.unsigned_abs()));
        }
        self.count += 1;
        if self.count >= RICE_RESET {
            self.count /= 2;
            for s in &mut self.sum {
                *s = (*s / 2).max(1);
            }
        }
    }
}

const fn zigzag(r: i8) -> u8 {
    ((r as u8) << 1) ^ ((r >> 7) as u8)
}

const fn unzigzag(z: u8) -> i8 {
    ((z >> 1) as i8) ^ -((z & 1) as i8)
}

/// Bits needed for a column `0 .. W`.
const fn column_bits(w: usize) -> u32 {
    let mut b = 0;
    while (1usize << b) < w {
        b += 1;
    }
    b
}

/// Position of the previous cell; a frame starts "before column 0 of row 0".
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Position {
    x: i32,
    y: i32,
}

const FRAME_START: Position = Position { x: -1, y: 0 };

/// LOCO-I's median edge detector.
fn med(a: i8, b: i8, c: i8) -> i8 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    if c >= hi {
        lo
    } else if c <= lo {
        hi
    } else {
        // c strictly between a and b: a + b − c lies between them too.
        (i16::from(a) + i16::from(b) - i16::from(c)) as i8
    }
}

/// One row of already-coded values, per column, tagged with their row (the prediction
/// context). `saved` keeps the value a column held before the current row overwrote it,
/// which is the next cell's above-left neighbour. A tag is `y + 1`, so that 0 means
/// "nothing" and the `const` initial value is all zero bits (a firmware `static` stays
/// in `.bss`).
#[derive(Clone, Debug)]
struct RowContext<const W: usize, const K: usize> {
    values: [[i8; K]; W],
    rows: [u16; W],
    saved: [i8; K],
    saved_row: u16,
}

/// Row tag of a column that holds nothing.
const NO_ROW: u16 = 0;

/// The tag of row `y` (`y < H ≤ u16::MAX`).
fn tag(y: u16) -> u16 {
    y.saturating_add(1)
}

impl<const W: usize, const K: usize> RowContext<W, K> {
    const fn new() -> Self {
        RowContext {
            values: [[0; K]; W],
            rows: [NO_ROW; W],
            saved: [0; K],
            saved_row: NO_ROW,
        }
    }

    fn reset(&mut self) {
        self.rows = [NO_ROW; W];
        self.saved_row = NO_ROW;
    }

    /// The prediction of every class at `(x, y)` (inside the window).
    fn predict(&self, x: usize, y: u16) -> [i8; K] {
        // The tag of row y − 1 is y; row 0 has no row above.
        let is_up = |t: Option<&u16>| y > 0 && t == Some(&y);
        let left = x.checked_sub(1);
        let a = left.filter(|&l| self.rows.get(l) == Some(&tag(y)));
        let b = is_up(self.rows.get(x)).then_some(x);
        // Above-left: overwritten by the left neighbour if there is one.
        let c = match (a, left) {
            (Some(_), _) => is_up(Some(&self.saved_row)).then_some(&self.saved),
            (None, Some(l)) => is_up(self.rows.get(l))
                .then(|| self.values.get(l))
                .flatten(),
            (None, None) => None,
        };
        let a = a.and_then(|l| self.values.get(l));
        let b = b.and_then(|x| self.values.get(x));
        let mut p = [0i8; K];
        for (k, pk) in p.iter_mut().enumerate() {
            let get = |v: Option<&[i8; K]>| v.and_then(|v| v.get(k).copied());
            *pk = match (get(a), get(b), get(c)) {
                (Some(a), Some(b), Some(c)) => med(a, b, c),
                (Some(a), _, _) => a,
                (None, Some(b), _) => b,
                (None, None, _) => 0,
            };
        }
        p
    }

    fn store(&mut self, x: usize, y: u16, values: &[i8; K]) {
        if let (Some(slot), Some(row)) = (self.values.get_mut(x), self.rows.get_mut(x)) {
            self.saved = *slot;
            self.saved_row = *row;
            *slot = *values;
            *row = tag(y);
        }
    }
}

/// Most significant bit first writer over a fixed buffer.
struct BitWriter<'b> {
    buf: &'b mut [u8],
    bit: usize,
}

impl BitWriter<'_> {
    fn capacity_bits(&self) -> usize {
        self.buf.len() * 8
    }

    fn put(&mut self, value: u32, n: u32) {
        for i in (0..n).rev() {
            if let Some(byte) = self.buf.get_mut(self.bit / 8) {
                let mask = 0x80u8 >> (self.bit % 8);
                if (value >> i) & 1 == 1 {
                    *byte |= mask;
                } else {
                    *byte &= !mask;
                }
            }
            self.bit += 1;
        }
    }
}

/// Most significant bit first reader.
struct BitReader<'b> {
    buf: &'b [u8],
    bit: usize,
}

impl BitReader<'_> {
    fn bit(&mut self) -> Result<u32, CellError> {
        let byte = self.buf.get(self.bit / 8).ok_or(CellError::Truncated)?;
        let b = (byte >> (7 - self.bit % 8)) & 1;
        self.bit += 1;
        Ok(u32::from(b))
    }

    fn bits(&mut self, n: u32) -> Result<u32, CellError> {
        let mut v = 0;
        for _ in 0..n {
            v = (v << 1) | self.bit()?;
        }
        Ok(v)
    }

    fn exp_golomb(&mut self) -> Result<u32, CellError> {
        let mut zeros = 0;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > EG_MAX_PREFIX {
                return Err(CellError::Truncated);
            }
        }
        let tail = self.bits(zeros)?;
        Ok(((1u32 << zeros) | tail) - 1)
    }

    fn rice(&mut self, k: u32) -> Result<u8, CellError> {
        let mut q = 0;
        while self.bit()? == 1 {
            q += 1;
            if q == RICE_ESCAPE {
                return Ok(self.bits(8)? as u8);
            }
        }
        let z = (q << k) | self.bits(k)?;
        u8::try_from(z).map_err(|_| CellError::Truncated)
    }

    /// True if only zero padding (< 8 bits) is left.
    fn at_padding(&self) -> bool {
        let total = self.buf.len() * 8;
        if total < self.bit || total - self.bit >= 8 {
            return false;
        }
        match self.buf.last() {
            Some(last) if self.bit < total => last & (0xFFu8 >> (self.bit % 8)) == 0,
            _ => true,
        }
    }
}

/// Exp-Golomb code of `v` (order 0) as `(bits, length)`; `v < 2^16`.
fn exp_golomb_code(v: u32) -> (u32, u32) {
    let v1 = v + 1;
    let len = 32 - v1.leading_zeros();
    (v1, 2 * len - 1)
}

/// The decoder state the two passes share: position and Rice statistics.
#[derive(Clone, Copy, Debug)]
struct Cursor<const K: usize> {
    pos: Position,
    rice: Rice<K>,
}

impl<const K: usize> Cursor<K> {
    const fn new() -> Self {
        Cursor {
            pos: FRAME_START,
            rice: Rice::new(),
        }
    }

    /// Reads one cell's position and residuals, checks the position, advances.
    fn read<const W: usize, const H: usize>(
        &mut self,
        r: &mut BitReader<'_>,
    ) -> Result<(Position, [i8; K]), CellError> {
        let next = if r.bit()? == 1 {
            Position {
                x: self.pos.x + 1,
                y: self.pos.y,
            }
        } else {
            let dy = r.exp_golomb()?;
            if dy == 0 {
                let gap = r.exp_golomb()?;
                Position {
                    x: self.pos.x.saturating_add(2).saturating_add(gap as i32),
                    y: self.pos.y,
                }
            } else {
                Position {
                    x: r.bits(column_bits(W))? as i32,
                    y: self.pos.y.saturating_add(dy as i32),
                }
            }
        };
        let inside = (0..W as i32).contains(&next.x) && (0..H as i32).contains(&next.y);
        if !inside {
            return Err(CellError::BadPosition);
        }
        let mut residuals = [0i8; K];
        for (k, res) in residuals.iter_mut().enumerate() {
            *res = unzigzag(r.rice(self.rice.parameter(k))?);
        }
        self.rice.update(&residuals);
        self.pos = next;
        Ok((next, residuals))
    }
}

/// The coprocessor's side: decodes chunks in order and hands out `(x, y, codes)` with
/// `x, y` relative to the window's lowest cell.
#[derive(Clone, Debug)]
pub struct CellDecoder<const W: usize, const H: usize, const K: usize> {
    cursor: Cursor<K>,
    rows: RowContext<W, K>,
    open: bool,
}

impl<const W: usize, const H: usize, const K: usize> Default for CellDecoder<W, H, K> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const W: usize, const H: usize, const K: usize> CellDecoder<W, H, K> {
    pub const fn new() -> Self {
        CellDecoder {
            // Unused until a chunk opens a frame; all zero bits keep a `static` in `.bss`.
            cursor: Cursor {
                pos: Position { x: 0, y: 0 },
                rice: Rice {
                    sum: [0; K],
                    count: 0,
                },
            },
            rows: RowContext::new(),
            open: false,
        }
    }

    /// Ends the open frame (the window moved, or the session restarted).
    pub fn close(&mut self) {
        self.open = false;
    }

    /// Validates `chunk`, then calls `fuse(x, y, codes)` for each of its cells in order.
    /// Returns the number of cells; on an error nothing was fused and the state is as
    /// before (a refused continuation chunk leaves the frame open).
    pub fn apply(
        &mut self,
        chunk: &CellChunk,
        mut fuse: impl FnMut(usize, usize, &[u8; K]),
    ) -> Result<u16, CellError> {
        if chunk.cells == 0 {
            return Err(CellError::BadLength);
        }
        if !chunk.start && !self.open {
            return Err(CellError::NoFrame);
        }
        let start = if chunk.start {
            Cursor::new()
        } else {
            self.cursor
        };
        // Pass 1: parse everything, change nothing.
        let mut probe = start;
        let mut r = BitReader {
            buf: &chunk.bits,
            bit: 0,
        };
        for _ in 0..chunk.cells {
            probe.read::<W, H>(&mut r)?;
        }
        if !r.at_padding() {
            return Err(CellError::BadLength);
        }
        // Pass 2: decode against the row context and fuse.
        if chunk.start {
            self.rows.reset();
        }
        self.cursor = start;
        let mut r = BitReader {
            buf: &chunk.bits,
            bit: 0,
        };
        for _ in 0..chunk.cells {
            let (p, residuals) = self.cursor.read::<W, H>(&mut r)?;
            let (x, y) = (p.x as usize, p.y as u16);
            let prediction = self.rows.predict(x, y);
            let mut values = [0i8; K];
            let mut codes = [0u8; K];
            for k in 0..K {
                if let (Some(v), Some(c), Some(&pk), Some(&rk)) = (
                    values.get_mut(k),
                    codes.get_mut(k),
                    prediction.get(k),
                    residuals.get(k),
                ) {
                    *v = pk.wrapping_add(rk);
                    *c = crate::quant::code_of_evidence(*v);
                }
            }
            self.rows.store(x, y, &values);
            fuse(x, p.y as usize, &codes);
        }
        self.open = true;
        Ok(chunk.cells)
    }
}

/// The host's side: codes one frame's cells (sorted, unique, inside the window) into
/// chunks of at most `capacity` bytes.
#[derive(Clone, Debug)]
pub struct CellEncoder<const W: usize, const H: usize, const K: usize> {
    cursor: Cursor<K>,
    rows: RowContext<W, K>,
}

impl<const W: usize, const H: usize, const K: usize> Default for CellEncoder<W, H, K> {
    fn default() -> Self {
        Self::new()
    }
}

/// The codes of one cell: up to `3 + 2K` pieces of `(bits, length)`.
struct CellCode<const K: usize> {
    pieces: [(u32, u32); 12],
    n: usize,
    bits: usize,
}

impl<const K: usize> CellCode<K> {
    fn push(&mut self, value: u32, len: u32) {
        if let Some(p) = self.pieces.get_mut(self.n) {
            *p = (value, len);
            self.n += 1;
            self.bits += len as usize;
        }
    }
}

impl<const W: usize, const H: usize, const K: usize> CellEncoder<W, H, K> {
    pub const fn new() -> Self {
        CellEncoder {
            cursor: Cursor::new(),
            rows: RowContext::new(),
        }
    }

    /// Codes `cells` — `(x, y, codes)` relative to the window, strictly increasing in
    /// `(y, x)` — into chunks of at most `capacity` (≤ [`MAX_CHUNK_BYTES`]) bytes, handing
    /// each to `emit`. The first chunk opens the frame.
    pub fn encode_frame(
        &mut self,
        cells: &[(u16, u16, [u8; K])],
        capacity: usize,
        mut emit: impl FnMut(CellChunk),
    ) -> Result<(), CellError> {
        const { assert!(3 + 2 * K <= 12, "CellCode holds 3 + 2K pieces") };
        let capacity = capacity.min(MAX_CHUNK_BYTES);
        if capacity * 8 < max_cell_bits(K) {
            return Err(CellError::ChunkTooSmall);
        }
        self.cursor = Cursor::new();
        self.rows.reset();
        let mut buf = [0u8; MAX_CHUNK_BYTES];
        let mut w = BitWriter {
            buf: buf.get_mut(..capacity).ok_or(CellError::ChunkTooSmall)?,
            bit: 0,
        };
        let mut in_chunk: u16 = 0;
        let mut start = true;
        for &(x, y, codes) in cells {
            let code = self.code(i32::from(x), i32::from(y), &codes)?;
            if w.bit + code.bits > w.capacity_bits() || in_chunk == u16::MAX {
                emit(chunk_of(start, in_chunk, w.buf, w.bit)?);
                start = false;
                in_chunk = 0;
                w.bit = 0;
            }
            for &(v, n) in code.pieces.get(..code.n).unwrap_or(&[]) {
                w.put(v, n);
            }
            in_chunk += 1;
        }
        if in_chunk > 0 {
            emit(chunk_of(start, in_chunk, w.buf, w.bit)?);
        }
        Ok(())
    }

    /// Codes one cell and advances the state.
    fn code(&mut self, x: i32, y: i32, codes: &[u8; K]) -> Result<CellCode<K>, CellError> {
        let pos = self.cursor.pos;
        let inside = (0..W as i32).contains(&x) && (0..H as i32).contains(&y);
        let after = y > pos.y || (y == pos.y && x > pos.x);
        if !inside || !after {
            return Err(CellError::BadPosition);
        }
        let mut out = CellCode {
            pieces: [(0, 0); 12],
            n: 0,
            bits: 0,
        };
        if y == pos.y && x == pos.x + 1 {
            out.push(1, 1);
        } else {
            out.push(0, 1);
            let dy = (y - pos.y) as u32;
            let (v, n) = exp_golomb_code(dy);
            out.push(v, n);
            if dy == 0 {
                let (v, n) = exp_golomb_code((x - pos.x - 2) as u32);
                out.push(v, n);
            } else {
                out.push(x as u32, column_bits(W));
            }
        }
        let (ux, uy) = (x as usize, y as u16);
        let prediction = self.rows.predict(ux, uy);
        let mut values = [0i8; K];
        let mut residuals = [0i8; K];
        for k in 0..K {
            if let (Some(v), Some(r), Some(&c), Some(&p)) = (
                values.get_mut(k),
                residuals.get_mut(k),
                codes.get(k),
                prediction.get(k),
            ) {
                *v = crate::quant::evidence_of_code(c);
                *r = v.wrapping_sub(p);
                let z = u32::from(zigzag(*r));
                let kk = self.cursor.rice.parameter(k);
                let q = z >> kk;
                if q < RICE_ESCAPE {
                    // q ones, a zero, then the k low bits.
                    out.push(((1u32 << q) - 1) << 1, q + 1);
                    out.push(z & ((1 << kk) - 1), kk);
                } else {
                    out.push((1 << RICE_ESCAPE) - 1, RICE_ESCAPE);
                    out.push(z, 8);
                }
            }
        }
        self.cursor.rice.update(&residuals);
        self.cursor.pos = Position { x, y };
        self.rows.store(ux, uy, &values);
        Ok(out)
    }
}

fn chunk_of(start: bool, cells: u16, buf: &[u8], bits: usize) -> Result<CellChunk, CellError> {
    let used = bits.div_ceil(8);
    let mut bytes = buf
        .get(..used)
        .ok_or(CellError::ChunkTooSmall)?
        .iter()
        .copied();
    let mut out: Vec<u8, MAX_CHUNK_BYTES> = Vec::new();
    for (i, b) in bytes.by_ref().enumerate() {
        // Zero the padding of the last byte (the buffer is reused between chunks).
        let b = if i + 1 == used && !bits.is_multiple_of(8) {
            b & (0xFFu8 << (8 - bits % 8))
        } else {
            b
        };
        out.push(b).map_err(|_| CellError::ChunkTooSmall)?;
    }
    Ok(CellChunk {
        start,
        cells,
        bits: out,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec::Vec as StdVec;

    type Enc = CellEncoder<16, 8, 4>;
    type Dec = CellDecoder<16, 8, 4>;

    fn decode_all(chunks: &[CellChunk]) -> StdVec<(u16, u16, [u8; 4])> {
        let mut dec = Dec::new();
        let mut out = StdVec::new();
        for c in chunks {
            dec.apply(c, |x, y, codes| out.push((x as u16, y as u16, *codes)))
                .unwrap();
        }
        out
    }

    #[test]
    fn zigzag_round_trips() {
        for r in i8::MIN..=i8::MAX {
            assert_eq!(unzigzag(zigzag(r)), r);
        }
        assert_eq!(zigzag(0), 0);
        assert_eq!(zigzag(-1), 1);
        assert_eq!(zigzag(1), 2);
    }

    #[test]
    fn a_frame_round_trips_in_small_chunks() {
        let mut cells = StdVec::new();
        for y in [0u16, 1, 2, 5, 7] {
            for x in [0u16, 1, 2, 3, 6, 7, 15] {
                let v = (x * 17 + y * 31) as u8;
                cells.push((x, y, [v, 255 - v, 128, if x % 2 == 0 { 0 } else { 255 }]));
            }
        }
        for capacity in [max_cell_bits(4).div_ceil(8), 32, 64, MAX_CHUNK_BYTES] {
            let mut chunks = StdVec::new();
            Enc::new()
                .encode_frame(&cells, capacity, |c| chunks.push(c))
                .unwrap();
            assert!(chunks[0].start && chunks[1..].iter().all(|c| !c.start));
            assert!(chunks.iter().all(|c| c.bits.len() <= capacity));
            assert_eq!(decode_all(&chunks), cells, "capacity {capacity}");
        }
    }

    #[test]
    fn bad_chunks_change_nothing() {
        let cells = [(3u16, 0u16, [1u8, 2, 3, 4]), (4, 0, [5, 6, 7, 8])];
        let mut chunks = StdVec::new();
        Enc::new()
            .encode_frame(&cells, 64, |c| chunks.push(c))
            .unwrap();
        let good = chunks[0].clone();
        let mut dec = Dec::new();
        let mut fused = 0;
        let mut too_many = good.clone();
        too_many.cells += 1;
        assert_eq!(
            dec.apply(&too_many, |_, _, _| fused += 1),
            Err(CellError::Truncated)
        );
        let mut trailing = good.clone();
        trailing.bits.push(0x80).unwrap();
        assert_eq!(
            dec.apply(&trailing, |_, _, _| fused += 1),
            Err(CellError::BadLength)
        );
        let mut cont = good.clone();
        cont.start = false;
        assert_eq!(
            dec.apply(&cont, |_, _, _| fused += 1),
            Err(CellError::NoFrame)
        );
        assert_eq!(fused, 0);
        assert_eq!(dec.apply(&good, |_, _, _| fused += 1), Ok(2));
        assert_eq!(fused, 2);
    }

    #[test]
    fn the_encoder_refuses_unsorted_or_outside_cells() {
        let mut sink = |_| {};
        let enc = &mut Enc::new();
        let a = [0u8; 4];
        assert_eq!(
            enc.encode_frame(&[(2, 0, a), (1, 0, a)], 64, &mut sink),
            Err(CellError::BadPosition)
        );
        assert_eq!(
            enc.encode_frame(&[(2, 0, a), (2, 0, a)], 64, &mut sink),
            Err(CellError::BadPosition)
        );
        assert_eq!(
            enc.encode_frame(&[(16, 0, a)], 64, &mut sink),
            Err(CellError::BadPosition)
        );
        assert_eq!(
            enc.encode_frame(&[(0, 0, a)], 4, &mut sink),
            Err(CellError::ChunkTooSmall)
        );
    }
}
