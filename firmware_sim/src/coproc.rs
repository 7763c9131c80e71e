//! The coprocessor's state machine: bytes in, response frames out, no I/O.
//!
//! [`Coprocessor`] owns everything the firmware needs in one `const`-constructible value
//! (so the Cortex-M4 build places it in `.bss`/`.data`, never on the stack): the rolling
//! [`LogOddsGrid`], the costmap and its smoothing scratch, the A* scratch, the last path,
//! the frame decoder, the exactly-once session filter, the statistics and the transmit
//! buffer. [`Coprocessor::on_byte`] feeds one received byte and, when that byte completes
//! a frame, returns the encoded response frame to transmit. Every received frame gets
//! exactly one answer: intact requests are acknowledged with their sequence number
//! (retries answered from the session cache, never applied twice), unreadable frames get
//! a negative acknowledgement (`ack: None`) so the host retransmits at once.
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
    capability, move_code, CellReadback, Disposition, FrameDecoder, FrameError, PathChunk,
    PlanStatus, PlanSummary, Request, RequestFrame, Response, ResponseFrame, ServerSession, Stats,
    TileReply, TileRequest, WireError, MAX_ENCODED, MAX_FRAME, MAX_PATH_CHUNK, MAX_TILE_CELLS,
    PROTOCOL_VERSION,
};

/// Capabilities this firmware announces.
pub const CAPABILITIES: u32 =
    capability::FUSION | capability::PLAN | capability::TILES | capability::DIGEST;

/// The coprocessor with the default profile (128 × 128 × 4 map, 1536-entry open list,
/// 512-cell paths).
pub type DefaultCoprocessor = Coprocessor<
    { profile::MAP_W },
    { profile::MAP_H },
    { profile::MAP_CELLS },
    { profile::PLAN_OPEN },
    { profile::MAX_PATH },
>;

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
    hello: bool,
    decoder: FrameDecoder<MAX_ENCODED>,
    stats: Stats,
    /// Negative acknowledgements are encoded here …
    tx: [u8; MAX_FRAME],
    /// … and the answer to the last applied request here, kept for replays.
    reply: [u8; MAX_FRAME],
    reply_len: usize,
    stack_probe: Option<StackProbe>,
}

/// A board-specific measurement of stack use: `(peak bytes used, stack size)`.
pub type StackProbe = fn() -> (u32, u32);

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
            },
            tx: [0; MAX_FRAME],
            reply: [0; MAX_FRAME],
            reply_len: 0,
            stack_probe: None,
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
        s.queue_depth = u16::try_from(self.decoder.pending()).unwrap_or(u16::MAX);
        s
    }

    /// Feeds one received byte; returns the frame to transmit when it completed one.
    pub fn on_byte(&mut self, byte: u8) -> Option<&[u8]> {
        let frame = match self.decoder.feed_message::<RequestFrame>(byte) {
            Ok(None) => return None,
            Ok(Some(frame)) => frame,
            Err(e) => return self.reject(e),
        };
        self.stats.frames_ok = self.stats.frames_ok.saturating_add(1);
        let seq = frame.seq;
        match self.session.classify(&frame) {
            Disposition::Replay => self.reply.get(..self.reply_len),
            Disposition::Apply => {
                let response = self.handle(&frame.request);
                let out = self.session.complete(seq, response);
                let n = encode_frame(&out, &mut self.reply).unwrap_or(0);
                self.reply_len = n;
                self.reply.get(..n)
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
            };
        }
        if !self.hello {
            return Response::Error(WireError::NoSession);
        }
        match request {
            Request::Hello { .. } => Response::Error(WireError::Unsupported),
            Request::SetOrigin { origin } => {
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
                    }
                }
                None => Response::Error(WireError::Unsupported),
            },
            Request::Reset => {
                self.grid.clear();
                self.plan_valid = false;
                self.pose_valid = false;
                self.stats = Stats::default();
                Response::Ack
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
