//! The messages of the host ↔ coprocessor protocol.
//!
//! Every type here is a plain `serde` type with a compile-time maximum encoded size
//! ([`MaxSize`]), so both ends can size their buffers statically. Collections are
//! `heapless::Vec`s with a fixed capacity: a frame that claims more elements than the
//! capacity fails to decode instead of overrunning anything. No floats travel on the wire:
//! coordinates are global integer cell indices, probabilities are quantised `u8`s (see
//! [`crate::quant`]), angles are milliradians, so the two ends compute bit-identical results.
//!
//! The host sends [`RequestFrame`]s (a sequence number and a [`Request`]); the coprocessor
//! answers each with exactly one [`ResponseFrame`] that acknowledges the sequence number it
//! answers (or `None` for a frame it could not read at all). `docs/WIRE.md` gives the byte
//! layout of every message.
//!
//! # Versions
//!
//! v2 added [`Request::Cells`] (a frame's observations coded by [`super::cells`]),
//! [`Response::Window`] (the receive window's state, the answer to every pipelined
//! request: see [`super::session`]), the window and chunk capacities in
//! [`Response::Hello`] and the busy-time counters of [`Response::Diagnostics`]. New
//! variants are only ever *appended*, and `Request::Hello`, `Response::Error` and
//! [`WireError::VersionMismatch`] keep their v1 layout, so a host and a coprocessor of
//! different versions still understand each other's hello and refusal: the coprocessor
//! answers a hello of another version with `VersionMismatch`, and either side reports it
//! (tested against v1's bytes in `core/tests/wire_compat.rs`).

use heapless::Vec;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

pub use super::cells::CellChunk;
use crate::classes::NUM_CLASSES;

/// Protocol version carried in [`Request::Hello`] / [`Response::Hello`]. Bumped on any
/// change of the byte layout; the coprocessor refuses a different major version.
pub const PROTOCOL_VERSION: u16 = 2;

/// Most cell observations in one [`ObservationBatch`] (keeps a frame ≲ 70 bytes; at 1.5 %
/// byte-error rate a frame of N bytes survives with probability ≈ 0.985^N).
pub const MAX_BATCH_CELLS: usize = 6;
/// Most moves in one [`PathChunk`].
pub const MAX_PATH_CHUNK: usize = 32;
/// Most cells in one [`TileReply`] (w × h of a [`TileRequest`]).
pub const MAX_TILE_CELLS: usize = 4;

/// Capability bits announced in [`Response::Hello`].
pub mod capability {
    /// Fuses [`super::Request::Observe`] batches.
    pub const FUSION: u32 = 1 << 0;
    /// Answers [`super::Request::Plan`] and [`super::Request::PathChunk`].
    pub const PLAN: u32 = 1 << 1;
    /// Answers [`super::Request::Tile`].
    pub const TILES: u32 = 1 << 2;
    /// Answers [`super::Request::Digest`].
    pub const DIGEST: u32 = 1 << 3;
    /// Fuses [`super::Request::Cells`] chunks through a receive window (v2).
    pub const CELLS: u32 = 1 << 4;
    /// Answers [`super::Request::Diagnostics`] with busy-time counters.
    pub const BUSY_TIME: u32 = 1 << 5;
}

/// Cells are the grid's global integer coordinates (`floor((x − origin) / cell_size)`,
/// computed once on the host in f64).
pub use crate::grid::CellCoord;

/// One observation of one cell in one frame: the quantised class probabilities that the
/// host averaged over the pixels falling into the cell, in train-id order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct CellObservation {
    pub cell: CellCoord,
    pub probs: [u8; NUM_CLASSES],
}

/// A bounded batch of cell observations, applied strictly in order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct ObservationBatch {
    pub cells: Vec<CellObservation, MAX_BATCH_CELLS>,
}

/// A rectangular region of global cells: `x0 ≤ x < x0 + w`, `y0 ≤ y < y0 + h`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Region {
    pub x0: i32,
    pub y0: i32,
    pub w: u16,
    pub h: u16,
}

/// Readback request for at most [`MAX_TILE_CELLS`] cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TileRequest {
    pub x0: i32,
    pub y0: i32,
    pub w: u8,
    pub h: u8,
}

/// The raw state of one map cell: the grid's evidence `h − h_0` per class (1/16 nat,
/// see [`crate::grid`]) and its saturating observation count. `None` in a [`TileReply`]
/// means "outside the window".
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct CellReadback {
    pub evidence: [i8; NUM_CLASSES],
    pub count: u8,
}

/// The cells of a [`TileRequest`], row-major (x fastest).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TileReply {
    pub x0: i32,
    pub y0: i32,
    pub w: u8,
    pub h: u8,
    pub cells: Vec<Option<CellReadback>, MAX_TILE_CELLS>,
}

/// Outcome of a plan request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum PlanStatus {
    /// A path was found; `cost` and `len` are valid.
    Found,
    /// Start or goal lies outside the map window.
    OutOfWindow,
    /// Start cell is impassable.
    StartBlocked,
    /// Goal cell is impassable.
    GoalBlocked,
    /// No path exists.
    NoPath,
    /// A path exists but is longer than the coprocessor's path buffer.
    TooLong,
    /// Any other planner failure.
    Failed,
}

/// Summary of a computed plan; the moves follow in [`PathChunk`]s.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct PlanSummary {
    /// Identifies this plan in later [`Request::PathChunk`]s (increments per plan).
    pub plan_id: u16,
    pub status: PlanStatus,
    /// Total integer step cost (see [`crate::plan`]), 0 unless `Found`.
    pub cost: u32,
    /// Number of cells on the path including start and goal, 0 unless `Found`.
    pub len: u16,
    pub start: CellCoord,
    pub goal: CellCoord,
}

/// Moves `offset .. offset + moves.len()` of a plan. Move `i` leads from path cell `i` to
/// cell `i + 1`; codes 0..8 are the 8-neighbourhood in the order of [`MOVES`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct PathChunk {
    pub plan_id: u16,
    pub offset: u16,
    pub moves: Vec<u8, MAX_PATH_CHUNK>,
}

/// The 8-neighbourhood move codes: `(dx, dy)` of code `i`.
pub const MOVES: [(i8, i8); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

/// The move code from `a` to its 8-neighbour `b`, or `None` if they are not neighbours.
pub fn move_code(a: CellCoord, b: CellCoord) -> Option<u8> {
    let dx = b.x.checked_sub(a.x)?;
    let dy = b.y.checked_sub(a.y)?;
    let mut code = 0u8;
    for (mx, my) in MOVES {
        if i32::from(mx) == dx && i32::from(my) == dy {
            return Some(code);
        }
        code = code.saturating_add(1);
    }
    None
}

/// The cell reached from `a` by move `code`, or `None` for an invalid code / overflow.
pub fn apply_move(a: CellCoord, code: u8) -> Option<CellCoord> {
    let (dx, dy) = *MOVES.get(usize::from(code))?;
    Some(CellCoord {
        x: a.x.checked_add(i32::from(dx))?,
        y: a.y.checked_add(i32::from(dy))?,
    })
}

/// Link and map statistics of the coprocessor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Stats {
    /// Frames received intact and decoded.
    pub frames_ok: u32,
    /// Frames rejected: bad COBS, bad CRC, oversize, undecodable (sum of the four after).
    pub frames_rejected: u32,
    pub rejected_crc: u32,
    pub rejected_cobs: u32,
    pub rejected_oversize: u32,
    pub rejected_undecodable: u32,
    /// Intact frames whose sequence number repeated the last one (answered from cache).
    pub duplicates: u32,
    /// Cell observations fused into the grid.
    pub cells_fused: u32,
    /// Cell observations dropped because the cell was outside the window.
    pub cells_outside: u32,
    /// Plans computed.
    pub plans: u32,
    /// Bytes waiting in the frame decoder when the stats were taken (queue depth).
    pub queue_depth: u16,
    /// Pipelined frames that arrived ahead of a lost one and waited in the window (v2).
    pub buffered: u32,
    /// Cell chunks fused (v2) and refused ([`WireError::BadChunk`]).
    pub chunks: u32,
    pub chunks_refused: u32,
}

/// Why the coprocessor could not act on a frame or request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum WireError {
    /// Frame failed its CRC check (answered with `ack: None`).
    BadCrc,
    /// Frame was not valid COBS / too short (answered with `ack: None`).
    BadFraming,
    /// Frame exceeded the decoder buffer (answered with `ack: None`).
    Oversize,
    /// CRC was good but the payload is not a valid `RequestFrame`.
    Undecodable,
    /// Hello carried an unsupported protocol version.
    VersionMismatch { supported: u16 },
    /// A request that needs a prior hello arrived first.
    NoSession,
    /// Tile too large or region invalid.
    BadRegion,
    /// Path chunk for a plan id that is not the current plan, or offset past its end.
    NoSuchPlan,
    /// Request understood but not supported by this build.
    Unsupported,
    /// A [`Request::Cells`] chunk that does not decode; nothing of it was fused (v2).
    BadChunk,
    /// A continuation chunk arrived with no frame open (v2).
    NoFrame,
}

/// Host → coprocessor requests.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Request {
    /// Opens (or re-opens) a session. Always processed, never deduplicated; resets the
    /// duplicate filter to this frame's sequence number.
    Hello { version: u16, capabilities: u32 },
    /// Re-centres the map window so that its lowest cell is `origin` (cells leaving the
    /// window are cleared). Idempotent.
    SetOrigin { origin: CellCoord },
    /// The robot's current cell and heading (milliradians); the default plan start.
    Pose { cell: CellCoord, yaw_mrad: i16 },
    /// Fuse a batch of observations, in order.
    Observe(ObservationBatch),
    /// Plan from `start` (or the last pose) to `goal` on the current costmap.
    Plan {
        start: Option<CellCoord>,
        goal: CellCoord,
    },
    /// Moves of the current plan from `offset`.
    PathChunk { plan_id: u16, offset: u16 },
    /// Raw cell states of a small tile.
    Tile(TileRequest),
    /// CRC-32 digest of the raw states of the cells of a region that lie in the window
    /// (see [`super::digest`]).
    Digest(Region),
    /// Link / map statistics.
    Stats,
    /// Clears the map (keeps the window origin) and the statistics.
    Reset,
    /// Firmware diagnostics (peak stack use measured by stack painting).
    Diagnostics,
    /// Fuse the next cells of a frame (v2, pipelined; see [`super::cells`]). Cells are
    /// relative to the window's lowest cell.
    Cells(CellChunk),
}

impl Request {
    /// Requests the host may send ahead through the receive window (v2): they only
    /// change the map and are answered by [`Response::Window`]. Every other request is
    /// sent alone, once the window is empty, and answered by its own response.
    pub fn is_pipelined(&self) -> bool {
        matches!(
            self,
            Request::SetOrigin { .. }
                | Request::Pose { .. }
                | Request::Observe(_)
                | Request::Cells(_)
        )
    }
}

/// The receive window's state: every request before `next` has been applied, and bit `i`
/// of `sack` says request `next + 1 + i` is held, waiting for `next` (selective ack).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct WindowState {
    pub next: u16,
    pub sack: u32,
}

/// Coprocessor → host responses.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Response {
    Hello {
        version: u16,
        capabilities: u32,
        /// Map window size in cells and class count.
        width: u16,
        height: u16,
        classes: u8,
        /// Longest path (cells) the coprocessor can return.
        max_path: u16,
        origin: CellCoord,
        /// Requests the host may have unacknowledged (v2).
        window: u8,
        /// Largest [`CellChunk::bits`] the coprocessor takes (v2).
        max_chunk: u16,
        /// Longest payload of a frame it holds ahead of a lost one (v2): longer ones
        /// are resent in turn.
        hold_payload: u16,
    },
    /// The request was applied (or had already been applied: a duplicate).
    Ack,
    /// Observations fused: how many were inside / outside the window.
    Observed {
        fused: u8,
        outside: u8,
    },
    Plan(PlanSummary),
    PathChunk(PathChunk),
    Tile(TileReply),
    /// Digest of a region: CRC-32, cells hashed (region ∩ window), cells observed.
    Digest {
        crc: u32,
        cells: u32,
        observed: u32,
    },
    Stats(Stats),
    /// Peak stack use so far and the stack size, in bytes (painted-stack scan), and the
    /// time spent on the map stream — receiving, framing, decoding, fusing, answering;
    /// not waiting for bytes, nor control requests such as plans — in ticks of a
    /// `tick_hz` clock, over `busy_cells` fused cells (v2; 0 Hz where the board has no
    /// clock).
    Diagnostics {
        stack_used: u32,
        stack_size: u32,
        busy_ticks: u64,
        tick_hz: u32,
        busy_cells: u32,
    },
    Error(WireError),
    /// The answer to a pipelined request (v2): the receive window after it.
    Window(WindowState),
}

/// A host → coprocessor frame payload.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct RequestFrame {
    /// Wrapping sequence number; the host increments it per new request and repeats it on
    /// a retry.
    pub seq: u16,
    pub request: Request,
}

/// A coprocessor → host frame payload.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct ResponseFrame {
    /// Sequence number of the request this answers; `None` for a frame that could not be
    /// read (a negative acknowledgement: the host retransmits at once).
    pub ack: Option<u16>,
    pub response: Response,
}
