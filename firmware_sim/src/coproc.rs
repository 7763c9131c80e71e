//! The coprocessor's state machine: bytes in, response frames out, no I/O.
//!
//! [`Coprocessor`] owns everything the firmware needs in one `const`-constructible value
//! (so the Cortex-M4 build places it in `.bss`/`.data`, never on the stack): the rolling
//! [`LogOddsGrid`], the costmap and its smoothing scratch, the A* scratch, the last path,
//! the frame decoder, the exactly-once session filter, the statistics and the transmit
//! buffer. [`Coprocessor::on_byte`] feeds one received byte and, when that byte completes
//! a frame, returns the encoded response frame to transmit. Every received frame gets
//! exactly one answer: intact requests are acknowledged with their sequence number —
//! pipelined ones with the receive window's state, held in order until their turn
//! (`trackletmapper_core::wire::session`), control ones with their own response (retries
//! answered from the cache, never applied twice) — and unreadable frames get a negative
//! acknowledgement (`ack: None`).
//!
//! The map / costmap / planner parameters are the core's [`profile`], which the host
//! mirrors to check the coprocessor's answers bit for bit.

use trackletmapper_core::costmap::{Costmap, SmoothScratch};
use trackletmapper_core::grid::{CellCoord, LogOddsGrid};
use trackletmapper_core::plan::{PlanError, PlanScratch};
use trackletmapper_core::wire::digest::region_digest;
use trackletmapper_core::wire::framing::encode_frame;
use trackletmapper_core::wire::profile::{self, CLASSES};
use trackletmapper_core::wire::{
    capability, decode_payload, move_code, CellChunk, CellDecoder, CellError, CellReadback,
    Disposition, FrameDecoder, FrameError, PathChunk, PlanStatus, PlanSummary, Request,
    RequestFrame, Response, ResponseFrame, ServerSession, Stats, TileReply, TileRequest, WireError,
    MAX_CHUNK_BYTES, MAX_ENCODED, MAX_FRAME, MAX_PATH_CHUNK, MAX_TILE_CELLS, PROTOCOL_VERSION,
};

/// Capabilities this firmware announces.
pub const CAPABILITIES: u32 = capability::FUSION
    | capability::PLAN
    | capability::TILES
    | capability::DIGEST
    | capability::CELLS
    | capability::BUSY_TIME;

/// The coprocessor with the default profile (128 × 128 × 4 map, 1536-entry open list,
/// 512-cell paths).
pub type DefaultCoprocessor = Coprocessor<
    { profile::MAP_W },
    { profile::MAP_H },
    { profile::MAP_CELLS },
    { profile::PLAN_OPEN },
    { profile::MAX_PATH },
>;

// The whole state is the firmware's static RAM: it must fit the 192 KiB budget
// (docs/BENCHMARKS.md, "Onboard replay, wire v2"; the Cortex-M4's `.bss` is this plus a
// few bytes).
const _: () = assert!(
    core::mem::size_of::<DefaultCoprocessor>() <= 192 * 1024,
    "the default coprocessor's state exceeds 192 KiB"
);

/// All firmware state (see the module docs). `CELLS` must be ≥ `W·H`.
pub struct Coprocessor<
    const W: usize,
    const H: usize,
    const CELLS: usize,
    const OPEN: usize,
    const PATH: usize,
> {
    grid: LogOddsGrid<W, H, CLASSES>,
    costs: Costmap<W, H>,
    smooth: SmoothScratch<W>,
    scratch: PlanScratch<CELLS, OPEN>,
    path: [CellCoord; PATH],
    /// The current plan (valid if `plan_valid`). Flags instead of `Option`s keep the
    /// initial value all zero bits, so the firmware's `static` lands in `.bss`.
    plan: PlanSummary,
    plan_valid: bool,
    next_plan_id: u16,
    pose: CellCoord,
    pose_valid: bool,
    session: ServerSession,
    cells: CellDecoder<W, H, CLASSES>,
    hello: bool,
    decoder: FrameDecoder<MAX_ENCODED>,
    stats: Stats,
    /// Negative acknowledgements are encoded here …
    tx: [u8; MAX_FRAME],
    /// … and the answer to the last applied request here, kept for replays.
    reply: [u8; MAX_FRAME],
    reply_len: usize,
    stack_probe: Option<StackProbe>,
    clock: Option<BusyClock>,
    busy_ticks: u64,
    /// A control request (plan, digest, …) was applied since the last busy-time sample:
    /// that sample is not the map stream's.
    control_applied: bool,
}

/// A board-specific measurement of stack use: `(peak bytes used, stack size)`.
pub type StackProbe = fn() -> (u32, u32);

/// A board's free-running clock, to measure the time spent handling bytes: `now()` counts
/// up at `hz` and wraps at `mask + 1` (a 24-bit SysTick: `mask = 0xFF_FFFF`).
#[derive(Clone, Copy, Debug)]
pub struct BusyClock {
    pub now: fn() -> u32,
    pub mask: u32,
    pub hz: u32,
}

/// Encodes `frame` into `tx`; `None` only if a response could not be encoded (cannot
/// happen: `tx` is `MAX_FRAME` long, the largest frame).
fn encode_into<'t>(tx: &'t mut [u8; MAX_FRAME], frame: &ResponseFrame) -> Option<&'t [u8]> {
    let n = encode_frame(frame, tx).ok()?;
    tx.get(..n)
}

impl<const W: usize, const H: usize, const CELLS: usize, const OPEN: usize, const PATH: usize>
    Coprocessor<W, H, CELLS, OPEN, PATH>
{
    /// A fresh coprocessor whose map window starts at `origin`. `const`: a `static`
    /// initialiser, no stack copy.
    pub const fn new(origin: CellCoord) -> Self {
        Coprocessor {
            grid: LogOddsGrid::new(origin, profile::GRID_CONFIG),
            costs: Costmap::new(origin),
            smooth: SmoothScratch::new(),
            scratch: PlanScratch::new(),
            path: [CellCoord::new(0, 0); PATH],
            plan: PlanSummary {
                plan_id: 0,
                status: PlanStatus::Found,
                cost: 0,
                len: 0,
                start: CellCoord::new(0, 0),
                goal: CellCoord::new(0, 0),
            },
            plan_valid: false,
            next_plan_id: 0,
            pose: CellCoord::new(0, 0),
            pose_valid: false,
            session: ServerSession::new(),
            cells: CellDecoder::new(),
            hello: false,
            decoder: FrameDecoder::new(),
            stats: Stats {
                frames_ok: 0,
                frames_rejected: 0,
                rejected_crc: 0,
                rejected_cobs: 0,
                rejected_oversize: 0,
                rejected_undecodable: 0,
                duplicates: 0,
                cells_fused: 0,
                cells_outside: 0,
                plans: 0,
                queue_depth: 0,
                buffered: 0,
                chunks: 0,
                chunks_refused: 0,
            },
            tx: [0; MAX_FRAME],
            reply: [0; MAX_FRAME],
            reply_len: 0,
            stack_probe: None,
            clock: None,
            busy_ticks: 0,
            control_applied: false,
        }
    }

    /// Installs the board's clock (busy time in [`Request::Diagnostics`]).
    pub fn set_busy_clock(&mut self, clock: BusyClock) {
        self.clock = Some(clock);
    }

    /// The board's clock reading, if it has one (see [`Self::add_busy_since`]).
    pub fn clock_now(&self) -> Option<u32> {
        self.clock.map(|c| (c.now)())
    }

    /// Adds the time since `start` (a [`Self::clock_now`] reading) to the map stream's
    /// busy time, unless a control request was applied meanwhile (a plan's search is not
    /// the stream's cost).
    pub fn add_busy_since(&mut self, start: Option<u32>) {
        if core::mem::take(&mut self.control_applied) {
            return;
        }
        if let (Some(c), Some(t0)) = (self.clock, start) {
            let dt = ((c.now)().wrapping_sub(t0)) & c.mask;
            self.busy_ticks = self.busy_ticks.saturating_add(u64::from(dt));
        }
    }

    /// Installs the board's stack measurement (answers [`Request::Diagnostics`]).
    pub fn set_stack_probe(&mut self, probe: StackProbe) {
        self.stack_probe = Some(probe);
    }

    /// The map.
    pub fn grid(&self) -> &LogOddsGrid<W, H, CLASSES> {
        &self.grid
    }

    /// Current statistics.
    pub fn stats(&self) -> Stats {
        let mut s = self.stats;
        s.duplicates = self.session.duplicates();
        s.buffered = self.session.buffered();
        s.queue_depth = u16::try_from(self.decoder.pending()).unwrap_or(u16::MAX);
        s
    }

    /// Feeds one received byte; returns the frame to transmit when it completed one.
    pub fn on_byte(&mut self, byte: u8) -> Option<&[u8]> {
        let payload = match self.decoder.feed(byte) {
            Ok(None) => return None,
            Ok(Some(payload)) => payload,
            Err(e) => return self.reject(e),
        };
        let frame: RequestFrame = match decode_payload(payload) {
            Ok(frame) => frame,
            Err(e) => return self.reject(e),
        };
        self.stats.frames_ok = self.stats.frames_ok.saturating_add(1);
        let seq = frame.seq;
        if !self.hello && !matches!(frame.request, Request::Hello { .. }) {
            // No session, so no window either.
            let out = self
                .session
                .answer(seq, Response::Error(WireError::NoSession));
            return encode_into(&mut self.tx, &out);
        }
        match self.session.classify(&frame) {
            Disposition::Replay => self.reply.get(..self.reply_len),
            Disposition::Duplicate | Disposition::Drop => {
                let out = self.session.window_answer(seq);
                encode_into(&mut self.tx, &out)
            }
            Disposition::Hold => {
                self.session.hold(seq, payload);
                let out = self.session.window_answer(seq);
                encode_into(&mut self.tx, &out)
            }
            Disposition::Apply => {
                let pipelined = frame.request.is_pipelined();
                let response = self.apply(&frame);
                if pipelined {
                    self.drain_held();
                    let out = self.session.window_answer(seq);
                    encode_into(&mut self.tx, &out)
                } else {
                    let out = self.session.answer(seq, response);
                    let n = encode_frame(&out, &mut self.reply).unwrap_or(0);
                    self.reply_len = n;
                    self.reply.get(..n)
                }
            }
        }
    }

    /// Applies the request whose turn it is and moves the window on.
    fn apply(&mut self, frame: &RequestFrame) -> Response {
        let response = self.handle(&frame.request);
        self.control_applied |= !frame.request.is_pipelined();
        if matches!(frame.request, Request::Hello { .. }) {
            self.session.restart(frame.seq);
        } else {
            self.session.advance(!frame.request.is_pipelined());
        }
        response
    }

    /// Applies the held frames that are now in turn.
    fn drain_held(&mut self) {
        while let Some(payload) = self.session.take_next() {
            match decode_payload::<RequestFrame>(payload) {
                Ok(frame) => {
                    self.apply(&frame);
                }
                // Cannot happen: only decoded frames are held.
                Err(_) => break,
            }
        }
    }

    fn reject(&mut self, e: FrameError) -> Option<&[u8]> {
        let s = &mut self.stats;
        s.frames_rejected = s.frames_rejected.saturating_add(1);
        let reason = match e {
            FrameError::BadCrc => {
                s.rejected_crc = s.rejected_crc.saturating_add(1);
                WireError::BadCrc
            }
            FrameError::Oversize => {
                s.rejected_oversize = s.rejected_oversize.saturating_add(1);
                WireError::Oversize
            }
            FrameError::Undecodable => {
                s.rejected_undecodable = s.rejected_undecodable.saturating_add(1);
                WireError::Undecodable
            }
            FrameError::BadFraming | FrameError::BufferTooSmall | FrameError::Encode => {
                s.rejected_cobs = s.rejected_cobs.saturating_add(1);
                WireError::BadFraming
            }
        };
        let out = ResponseFrame {
            ack: None,
            response: Response::Error(reason),
        };
        encode_into(&mut self.tx, &out)
    }

    /// Applies one (new) request and returns its response.
    pub fn handle(&mut self, request: &Request) -> Response {
        if let Request::Hello { version, .. } = request {
            self.cells.close();
            if *version != PROTOCOL_VERSION {
                self.hello = false;
                return Response::Error(WireError::VersionMismatch {
                    supported: PROTOCOL_VERSION,
                });
            }
            self.hello = true;
            return Response::Hello {
                version: PROTOCOL_VERSION,
                capabilities: CAPABILITIES,
                width: u16::try_from(W).unwrap_or(u16::MAX),
                height: u16::try_from(H).unwrap_or(u16::MAX),
                classes: u8::try_from(CLASSES).unwrap_or(u8::MAX),
                max_path: u16::try_from(PATH).unwrap_or(u16::MAX),
                origin: self.grid.origin(),
                window: ServerSession::WINDOW as u8,
                max_chunk: MAX_CHUNK_BYTES as u16,
                hold_payload: trackletmapper_core::wire::session::HOLD_PAYLOAD as u16,
            };
        }
        if !self.hello {
            return Response::Error(WireError::NoSession);
        }
        match request {
            Request::Hello { .. } => Response::Error(WireError::Unsupported),
            Request::SetOrigin { origin } => {
                self.cells.close();
                self.grid.roll_to(*origin);
                Response::Ack
            }
            Request::Pose { cell, .. } => {
                self.pose = *cell;
                self.pose_valid = true;
                Response::Ack
            }
            Request::Observe(batch) => {
                let (mut fused, mut outside) = (0u8, 0u8);
                for o in &batch.cells {
                    match self.grid.fuse(o.cell, &o.probs) {
                        Ok(()) => fused = fused.saturating_add(1),
                        Err(_) => outside = outside.saturating_add(1),
                    }
                }
                let s = &mut self.stats;
                s.cells_fused = s.cells_fused.saturating_add(u32::from(fused));
                s.cells_outside = s.cells_outside.saturating_add(u32::from(outside));
                Response::Observed { fused, outside }
            }
            Request::Cells(chunk) => self.fuse_chunk(chunk),
            Request::Plan { start, goal } => self.plan(*start, *goal),
            Request::PathChunk { plan_id, offset } => self.path_chunk(*plan_id, *offset),
            Request::Tile(t) => self.tile(t),
            Request::Digest(region) => {
                let d = region_digest(&self.grid, region);
                Response::Digest {
                    crc: d.crc,
                    cells: d.cells,
                    observed: d.observed,
                }
            }
            Request::Stats => Response::Stats(self.stats()),
            Request::Diagnostics => match self.stack_probe {
                Some(probe) => {
                    let (stack_used, stack_size) = probe();
                    Response::Diagnostics {
                        stack_used,
                        stack_size,
                        busy_ticks: self.busy_ticks,
                        tick_hz: self.clock.map_or(0, |c| c.hz),
                        busy_cells: self.stats.cells_fused,
                    }
                }
                None => Response::Error(WireError::Unsupported),
            },
            Request::Reset => {
                self.cells.close();
                self.busy_ticks = 0;
                self.grid.clear();
                self.plan_valid = false;
                self.pose_valid = false;
                self.stats = Stats::default();
                Response::Ack
            }
        }
    }

    /// Fuses a chunk of a frame's cells (relative to the window), whole or not at all.
    fn fuse_chunk(&mut self, chunk: &CellChunk) -> Response {
        let origin = self.grid.origin();
        let grid = &mut self.grid;
        let mut fused = 0u32;
        let outcome = self.cells.apply(chunk, |x, y, codes| {
            let cell = CellCoord::new(
                origin.x.wrapping_add(x as i32),
                origin.y.wrapping_add(y as i32),
            );
            // Inside the window by construction (the decoder checks x < W, y < H).
            if grid.fuse(cell, codes).is_ok() {
                fused += 1;
            }
        });
        let s = &mut self.stats;
        s.cells_fused = s.cells_fused.saturating_add(fused);
        match outcome {
            Ok(_) => {
                s.chunks = s.chunks.saturating_add(1);
                Response::Ack
            }
            Err(e) => {
                s.chunks_refused = s.chunks_refused.saturating_add(1);
                Response::Error(match e {
                    CellError::NoFrame => WireError::NoFrame,
                    _ => WireError::BadChunk,
                })
            }
        }
    }

    fn plan(&mut self, start: Option<CellCoord>, goal: CellCoord) -> Response {
        let plan_id = self.next_plan_id;
        self.next_plan_id = self.next_plan_id.wrapping_add(1);
        self.stats.plans = self.stats.plans.saturating_add(1);
        let start = start.or(self.pose_valid.then_some(self.pose));
        let mut summary = PlanSummary {
            plan_id,
            status: PlanStatus::Failed,
            cost: 0,
            len: 0,
            start: start.unwrap_or(goal),
            goal,
        };
        self.plan_valid = false;
        let Some(start) = start else {
            summary.status = PlanStatus::OutOfWindow;
            return Response::Plan(summary);
        };
        self.costs.fill_from_grid(&self.grid, &profile::COST_TABLE);
        let smoothed = match profile::smoothing_kernel() {
            Ok(kernel) => self.costs.smooth(&kernel, &mut self.smooth).is_ok(),
            Err(_) => false,
        };
        if !smoothed {
            return Response::Plan(summary);
        }
        let outcome = self.costs.plan(
            start,
            goal,
            &profile::PLAN_CONFIG,
            &mut self.scratch,
            &mut self.path,
        );
        summary.status = match outcome {
            Ok(o) => match u16::try_from(o.len) {
                Ok(len) => {
                    summary.cost = o.cost;
                    summary.len = len;
                    PlanStatus::Found
                }
                Err(_) => PlanStatus::TooLong,
            },
            Err(PlanError::StartOutside | PlanError::GoalOutside) => PlanStatus::OutOfWindow,
            Err(PlanError::StartBlocked) => PlanStatus::StartBlocked,
            Err(PlanError::GoalBlocked) => PlanStatus::GoalBlocked,
            Err(PlanError::NoPath) => PlanStatus::NoPath,
            Err(PlanError::PathTooLong { .. }) => PlanStatus::TooLong,
            Err(_) => PlanStatus::Failed,
        };
        if summary.status == PlanStatus::Found {
            self.plan = summary;
            self.plan_valid = true;
        }
        Response::Plan(summary)
    }

    fn path_chunk(&self, plan_id: u16, offset: u16) -> Response {
        let summary = self.plan;
        if !self.plan_valid || summary.plan_id != plan_id {
            return Response::Error(WireError::NoSuchPlan);
        }
        let len = usize::from(summary.len);
        let first = usize::from(offset);
        // Moves are numbered 0 .. len − 1.
        if first >= len.max(1) {
            return Response::Error(WireError::NoSuchPlan);
        }
        let last = first
            .saturating_add(MAX_PATH_CHUNK)
            .min(len.saturating_sub(1));
        let mut chunk = PathChunk {
            plan_id,
            offset,
            moves: heapless::Vec::new(),
        };
        for i in first..last {
            let (Some(&a), Some(&b)) = (self.path.get(i), self.path.get(i + 1)) else {
                return Response::Error(WireError::NoSuchPlan);
            };
            let Some(code) = move_code(a, b) else {
                return Response::Error(WireError::NoSuchPlan);
            };
            if chunk.moves.push(code).is_err() {
                break;
            }
        }
        Response::PathChunk(chunk)
    }

    fn tile(&self, t: &TileRequest) -> Response {
        let n = usize::from(t.w) * usize::from(t.h);
        if n == 0 || n > MAX_TILE_CELLS {
            return Response::Error(WireError::BadRegion);
        }
        let mut reply = TileReply {
            x0: t.x0,
            y0: t.y0,
            w: t.w,
            h: t.h,
            cells: heapless::Vec::new(),
        };
        for dy in 0..i32::from(t.h) {
            for dx in 0..i32::from(t.w) {
                let (Some(x), Some(y)) = (t.x0.checked_add(dx), t.y0.checked_add(dy)) else {
                    return Response::Error(WireError::BadRegion);
                };
                let state = self
                    .grid
                    .cell(CellCoord::new(x, y))
                    .ok()
                    .map(|s| CellReadback {
                        evidence: s.evidence,
                        count: s.count,
                    });
                if reply.cells.push(state).is_err() {
                    return Response::Error(WireError::BadRegion);
                }
            }
        }
        Response::Tile(reply)
    }
}
