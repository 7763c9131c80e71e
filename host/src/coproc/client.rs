//! Client side of the coprocessor link: a selective-repeat send window for the map's
//! stream, stop-and-wait for everything else.
//!
//! * [`CoprocClient::send`] pipelines a request that only changes the map
//!   ([`Request::is_pipelined`]): it is framed with the next sequence number
//!   ([`ClientSession`]) and sent at once while fewer than the coprocessor's window are
//!   unacknowledged. The coprocessor answers each such frame with its window state (next
//!   request expected, held requests after it: `trackletmapper_core::wire::session`). A
//!   frame is resent when an answer to a frame sent *after* it shows it missing — the
//!   link is FIFO, so it was lost — and otherwise after a retransmission timeout (the
//!   smoothed round trip plus four deviations, RFC 6298, Karn's rule for the samples).
//! * [`CoprocClient::request`] first waits until the window is empty
//!   ([`CoprocClient::flush`]), then sends the request preceded by a `0x00` (which flushes
//!   any partial frame a lost delimiter left in the coprocessor's decoder) and waits for
//!   the answer that acknowledges its number. It retransmits the *same* frame on a
//!   negative acknowledgement, a corrupted answer or a timeout; the coprocessor answers
//!   a retransmission of a request it already applied from its cache, so every request is
//!   applied exactly once. Stale answers (to an earlier copy) are ignored.
//! * [`CoprocClient::chunk_capacity`] sizes cell chunks to the link: from the measured
//!   share of lost frames it estimates the byte error rate and picks the chunk length that
//!   carries the most payload per byte on the wire (long chunks on a clean link, short
//!   ones on a noisy one).

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use trackletmapper_core::wire::{
    encode_frame, ClientSession, FrameDecoder, Request, Response, ResponseFrame, WindowState,
    WireError, MAX_CHUNK_BYTES, MAX_ENCODED, MAX_FRAME, PROTOCOL_VERSION,
};

/// Link errors.
#[derive(Debug, thiserror::Error)]
pub enum CoprocError {
    #[error("connecting to coprocessor at {addr}: {source}")]
    Connect { addr: String, source: io::Error },
    #[error("coprocessor link {addr}: {source}")]
    Io { addr: String, source: io::Error },
    #[error("coprocessor at {addr} did not answer {request} after {attempts} attempts")]
    NoAnswer {
        addr: String,
        request: &'static str,
        attempts: u32,
    },
    #[error(
        "coprocessor at {addr} speaks wire protocol v{board}, this host v{host}: update the {}",
        if board < host { "coprocessor firmware" } else { "host" }
    )]
    Version { addr: String, host: u16, board: u16 },
    #[error("coprocessor rejected {request}: {error:?}")]
    Remote {
        request: &'static str,
        error: WireError,
    },
    #[error("coprocessor answered {request} with an unexpected {got}")]
    Unexpected {
        request: &'static str,
        got: &'static str,
    },
    #[error("frame encoding failed: {0}")]
    Encode(trackletmapper_core::wire::FrameError),
    /// The frames to stream could not be produced (a recording or model problem).
    #[error("{0}")]
    Source(String),
}

/// Retry policy.
#[derive(Clone, Copy, Debug)]
pub struct LinkConfig {
    /// How long to wait for an answer before retransmitting.
    pub timeout: Duration,
    /// Timeout for plan requests (the coprocessor computes before it answers).
    pub plan_timeout: Duration,
    /// Attempts per request before giving up.
    pub max_attempts: u32,
    /// How long `connect` keeps retrying a refused connection (QEMU starting up).
    pub connect_timeout: Duration,
    /// The serial line's rate in baud (8N1), if known: the retransmission timer of
    /// pipelined frames then follows the line (when each frame's answer is due) instead
    /// of the measured round trip.
    pub baud: Option<u32>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            timeout: Duration::from_millis(60),
            plan_timeout: Duration::from_secs(3),
            max_attempts: 200,
            connect_timeout: Duration::from_secs(10),
            baud: None,
        }
    }
}

/// Counters of one client connection.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Requests completed.
    pub requests: u64,
    /// Frames sent, retransmissions included.
    pub frames_sent: u64,
    pub retransmissions: u64,
    /// Retransmissions caused by a timeout / a NAK / a corrupted answer.
    pub timeouts: u64,
    pub naks: u64,
    pub rx_rejected: u64,
    /// Intact answers to an earlier copy (ignored).
    pub stale: u64,
    pub bytes_sent: u64,
    pub bytes_received: u64,
    /// Pipelined frames resent because a later frame's answer showed them missing.
    pub fast_retransmissions: u64,
    /// The cell chunk capacity last chosen, bytes.
    pub chunk_capacity: u64,
}

/// Short name of a request, for errors and logs.
pub fn request_name(r: &Request) -> &'static str {
    match r {
        Request::Hello { .. } => "hello",
        Request::SetOrigin { .. } => "set-origin",
        Request::Pose { .. } => "pose",
        Request::Observe(_) => "observe",
        Request::Plan { .. } => "plan",
        Request::PathChunk { .. } => "path-chunk",
        Request::Tile(_) => "tile",
        Request::Digest(_) => "digest",
        Request::Stats => "stats",
        Request::Reset => "reset",
        Request::Diagnostics => "diagnostics",
        Request::Cells(_) => "cells",
    }
}

/// Short name of a response.
pub fn response_name(r: &Response) -> &'static str {
    match r {
        Response::Hello { .. } => "hello",
        Response::Ack => "ack",
        Response::Observed { .. } => "observed",
        Response::Plan(_) => "plan",
        Response::PathChunk(_) => "path-chunk",
        Response::Tile(_) => "tile",
        Response::Digest { .. } => "digest",
        Response::Stats(_) => "stats",
        Response::Diagnostics { .. } => "diagnostics",
        Response::Error(_) => "error",
        Response::Window(_) => "window",
    }
}

enum Rx {
    Frame(ResponseFrame),
    Rejected,
    Timeout,
}

/// A pipelined frame not yet known to be applied.
struct InFlight {
    seq: u16,
    wire: Vec<u8>,
    /// Transmission number (a counter over every frame sent) of its last copy, and of
    /// the earliest copy that may still be answered (earlier ones are proven lost): an
    /// answer to another frame whose `answerable_tx` is later than this frame's `last_tx`
    /// shows this frame's copies lost if it was neither applied nor held (the link is
    /// FIFO).
    last_tx: u64,
    answerable_tx: u64,
    sent_at: Instant,
    /// When the line will have carried its answer, on a line of known rate (see
    /// [`LinkConfig::baud`]); it is overdue an allowance later.
    line_due: Option<Instant>,
    attempts: u32,
    /// Held by the coprocessor (selectively acknowledged): never resent.
    held: bool,
}

/// What the coprocessor announced in its hello.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoardLimits {
    pub window: usize,
    pub max_chunk: usize,
    /// Longest payload it holds ahead of a lost frame.
    pub hold_payload: usize,
}

/// Bytes a cell chunk's frame adds to its codes: the leading `0x00`, sequence number,
/// tags, the chunk's header, CRC, COBS and delimiter.
const CHUNK_OVERHEAD: f64 = 15.0;
/// Bytes of the longest answer to a pipelined frame (a window state), for its due time.
const ANSWER_BYTES: u32 = 24;

/// What the client assumes of a new link until it has measured it: as if 5 % of 64-byte
/// frames were lost, so the first chunks are short enough to cross a noisy link and be
/// held; on a clean link the estimate falls under [`CLEAN_LOSS`] after about 200 frames
/// and chunks grow to the coprocessor's maximum. (A long chunk already sent cannot be cut
/// again: the coding state runs across a frame's chunks.)
const PRIOR_LOSS: f64 = 0.05;
const PRIOR_LOSS_FRAME_BYTES: f64 = 64.0;
/// Below this share of lost frames the link counts as clean.
const CLEAN_LOSS: f64 = 1e-3;

/// Bytes of a cell chunk's payload besides its codes: sequence number, request tag, the
/// chunk's `start`, `cells` and length.
const CHUNK_HEADER: usize = 9;
/// The smallest chunk the encoder takes (one cell of the worst case).
const MIN_CHUNK: usize = trackletmapper_core::wire::cells::max_cell_bits(4).div_ceil(8);

/// A connection to a coprocessor (host-native board or QEMU) over TCP.
pub struct CoprocClient {
    stream: TcpStream,
    addr: String,
    decoder: FrameDecoder<MAX_ENCODED>,
    session: ClientSession,
    config: LinkConfig,
    stats: LinkStats,
    rx: Vec<u8>,
    rx_at: usize,
    /// Round-trip time of the last completed request (first send to answer).
    pub last_rtt: Duration,
    limits: BoardLimits,
    in_flight: VecDeque<InFlight>,
    tx_count: u64,
    /// The retransmission timer's start: the last answer, or the send into an empty window,
    /// and its backoff factor (doubled per timeout, 1 after an answer).
    timer: Instant,
    backoff: u32,
    /// Window answers received.
    answers: u64,
    /// When the line will have carried everything sent so far (a known baud rate only),
    /// and how late answers came beyond that lately (see [`Self::allowance`]).
    line_free: Instant,
    lateness: Duration,
    /// Smoothed round trip and its deviation of pipelined frames (RFC 6298).
    srtt: Option<(Duration, Duration)>,
    /// Exponentially weighted share of pipelined transmissions that were lost, and the
    /// mean length of the frames it was measured on.
    loss: f64,
    loss_frame_bytes: f64,
}

impl CoprocClient {
    /// Connects (retrying refused connections for `config.connect_timeout`).
    pub fn connect<A: ToSocketAddrs + std::fmt::Display>(
        addr: A,
        config: LinkConfig,
    ) -> Result<Self, CoprocError> {
        let name = addr.to_string();
        let start = Instant::now();
        let stream = loop {
            match TcpStream::connect(&addr) {
                Ok(s) => break s,
                Err(e) if start.elapsed() < config.connect_timeout => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(source) => return Err(CoprocError::Connect { addr: name, source }),
            }
        };
        stream.set_nodelay(true).map_err(|source| CoprocError::Io {
            addr: name.clone(),
            source,
        })?;
        // Sequence numbers start at 0: the hello that opens every session resets the
        // coprocessor's duplicate filter, so a restarted host cannot collide with its
        // predecessor, and a replay's bytes on the wire (postcard varints) do not depend
        // on the clock.
        Ok(CoprocClient {
            stream,
            addr: name,
            decoder: FrameDecoder::new(),
            session: ClientSession::new(0),
            config,
            stats: LinkStats::default(),
            rx: Vec::with_capacity(4096),
            rx_at: 0,
            last_rtt: Duration::ZERO,
            limits: BoardLimits {
                window: 1,
                max_chunk: MIN_CHUNK,
                hold_payload: 0,
            },
            in_flight: VecDeque::new(),
            tx_count: 0,
            timer: Instant::now(),
            backoff: 1,
            answers: 0,
            line_free: Instant::now(),
            lateness: Duration::ZERO,
            srtt: None,
            loss: PRIOR_LOSS,
            loss_frame_bytes: PRIOR_LOSS_FRAME_BYTES,
        })
    }

    /// Opens the session: a hello of this host's protocol version. Returns the
    /// coprocessor's answer; a coprocessor of another version is a
    /// [`CoprocError::Version`], never a session.
    pub fn hello(&mut self) -> Result<Response, CoprocError> {
        self.in_flight.clear();
        let r = self.request(Request::Hello {
            version: PROTOCOL_VERSION,
            capabilities: 0,
        })?;
        match r {
            Response::Hello {
                version,
                window,
                max_chunk,
                hold_payload,
                ..
            } if version == PROTOCOL_VERSION => {
                self.limits = BoardLimits {
                    window: usize::from(window).max(1),
                    max_chunk: usize::from(max_chunk).clamp(MIN_CHUNK, MAX_CHUNK_BYTES),
                    hold_payload: usize::from(hold_payload),
                };
                Ok(r)
            }
            Response::Hello { version, .. }
            | Response::Error(WireError::VersionMismatch { supported: version }) => {
                Err(CoprocError::Version {
                    addr: self.addr.clone(),
                    host: PROTOCOL_VERSION,
                    board: version,
                })
            }
            Response::Error(error) => Err(CoprocError::Remote {
                request: "hello",
                error,
            }),
            r => Err(CoprocError::Unexpected {
                request: "hello",
                got: response_name(&r),
            }),
        }
    }

    /// What the coprocessor announced.
    pub fn limits(&self) -> BoardLimits {
        self.limits
    }

    /// The cell chunk length (codes, bytes) that carries the most payload per byte on
    /// this link: with a byte error rate `ε` a frame of `n` bytes arrives with probability
    /// `(1 − ε)^n`, so a chunk of `P` bytes plus overhead `o` delivers
    /// `P / (P + o) · (1 − ε)^(P + o)` of the line, largest at
    /// `P = (√(o² + 4o/λ) − o) / 2`, `λ = −ln(1 − ε)`. Where frames get lost at all
    /// (more than one in a thousand), chunks also stay short enough for the coprocessor
    /// to hold them ahead of a lost one.
    pub fn chunk_capacity(&self) -> usize {
        let mut max = self.limits.max_chunk;
        if self.loss <= CLEAN_LOSS || self.loss_frame_bytes <= 0.0 {
            return max;
        }
        let holdable = self.limits.hold_payload.saturating_sub(CHUNK_HEADER);
        if holdable >= MIN_CHUNK {
            max = max.min(holdable);
        }
        let arrive = (1.0 - self.loss.min(0.99)).powf(1.0 / self.loss_frame_bytes);
        let lambda = -arrive.ln();
        let o = CHUNK_OVERHEAD;
        let p = ((o * o + 4.0 * o / lambda).sqrt() - o) / 2.0;
        (p.round() as usize).clamp(MIN_CHUNK, max)
    }

    pub fn peer(&self) -> Option<SocketAddr> {
        self.stream.peer_addr().ok()
    }

    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    fn io(&self, source: io::Error) -> CoprocError {
        CoprocError::Io {
            addr: self.addr.clone(),
            source,
        }
    }

    /// Next received frame, or a rejected frame, or a timeout at `deadline`.
    fn next_frame(&mut self, deadline: Instant) -> Result<Rx, CoprocError> {
        loop {
            while self.rx_at < self.rx.len() {
                let b = self.rx[self.rx_at];
                self.rx_at += 1;
                match self.decoder.feed_message::<ResponseFrame>(b) {
                    Ok(None) => {}
                    Ok(Some(f)) => return Ok(Rx::Frame(f)),
                    Err(_) => return Ok(Rx::Rejected),
                }
            }
            self.rx.clear();
            self.rx_at = 0;
            // Past the deadline, still take what has already arrived (answers that came
            // while the host was busy are not late), without waiting.
            let now = Instant::now();
            let poll = now >= deadline;
            if poll {
                self.stream.set_nonblocking(true).map_err(|e| self.io(e))?;
            } else {
                let wait = (deadline - now).max(Duration::from_micros(100));
                self.stream
                    .set_read_timeout(Some(wait))
                    .map_err(|e| self.io(e))?;
            }
            let mut buf = [0u8; 2048];
            let read = self.stream.read(&mut buf);
            if poll {
                self.stream.set_nonblocking(false).map_err(|e| self.io(e))?;
            }
            match read {
                Ok(0) => {
                    return Err(self.io(io::Error::new(
                        io::ErrorKind::UnexpectedEof,
                        "coprocessor closed the connection",
                    )))
                }
                Ok(n) => {
                    self.stats.bytes_received += n as u64;
                    self.rx.extend_from_slice(&buf[..n]);
                }
                Err(e)
                    if e.kind() == io::ErrorKind::WouldBlock
                        || e.kind() == io::ErrorKind::TimedOut =>
                {
                    return Ok(Rx::Timeout)
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io(e)),
            }
        }
    }

    /// When the line will have carried the answer to `bytes` sent now, on a line of known
    /// rate: behind what is still on the line, plus an answer's bytes. The answer is
    /// overdue [`Self::allowance`] later.
    ///
    /// The allowance covers the coprocessor's own delays (and, for the host-native board,
    /// its threads' scheduling): 2 ms, or twice the latest answers' lateness beyond the
    /// line's time, whichever is more (a maximum that decays by 1/32 per answer).
    fn answer_due(&mut self, bytes: usize) -> Option<Instant> {
        let baud = self.config.baud.filter(|&b| b > 0)?;
        let byte_time = Duration::from_nanos(10_000_000_000 / u64::from(baud));
        let now = Instant::now();
        let free = self.line_free.max(now) + byte_time * bytes as u32;
        self.line_free = free;
        Some(free + byte_time * ANSWER_BYTES)
    }

    fn allowance(&self) -> Duration {
        const ALLOWANCE: Duration = Duration::from_millis(2);
        ALLOWANCE.max(2 * self.lateness)
    }

    fn transmit(&mut self, wire: &[u8]) -> Result<u64, CoprocError> {
        self.stream.write_all(wire).map_err(|e| self.io(e))?;
        self.stats.frames_sent += 1;
        self.stats.bytes_sent += wire.len() as u64;
        self.tx_count += 1;
        Ok(self.tx_count)
    }

    /// The retransmission timeout of pipelined frames.
    fn rto(&self) -> Duration {
        match self.srtt {
            None => self.config.timeout,
            Some((srtt, var)) => {
                (srtt + 4 * var).clamp(Duration::from_millis(5), 4 * self.config.timeout)
            }
        }
    }

    /// Sends a pipelined request (see the module docs): returns once it is on the wire,
    /// waiting only while the coprocessor's window is full.
    pub fn send(&mut self, request: Request) -> Result<(), CoprocError> {
        if !request.is_pipelined() {
            return self.request(request).map(drop);
        }
        while self.in_flight.len() >= self.limits.window {
            self.pump()?;
        }
        let frame = self.session.frame(request);
        let mut bytes = vec![0u8; MAX_FRAME];
        let n = encode_frame(&frame, &mut bytes).map_err(CoprocError::Encode)?;
        bytes.truncate(n);
        let tx = self.transmit(&bytes)?;
        if self.in_flight.is_empty() {
            self.timer = Instant::now();
        }
        let line_due = self.answer_due(bytes.len());
        self.in_flight.push_back(InFlight {
            seq: frame.seq,
            wire: bytes,
            last_tx: tx,
            answerable_tx: tx,
            sent_at: Instant::now(),
            line_due,
            attempts: 1,
            held: false,
        });
        // Take whatever answers are already here, without waiting.
        self.pump_until(Instant::now())
    }

    /// Waits until every pipelined request has been applied.
    pub fn flush(&mut self) -> Result<(), CoprocError> {
        while !self.in_flight.is_empty() {
            self.pump()?;
        }
        Ok(())
    }

    /// Processes answers until the retransmission timer expires, then resends the oldest
    /// frame not known to be held and doubles the timeout (RFC 6298, 5.4–5.7). The timer
    /// restarts with every answer (5.3): frames queued behind others on the line wait for
    /// those, so only a silent link means loss — loss amid traffic is found by the answers
    /// themselves ([`Self::on_window`]).
    ///
    /// On a line of known rate each frame is instead overdue when its answer is due
    /// behind the bytes sent before it ([`LinkConfig::baud`]) and nothing was heard for an
    /// allowance; every overdue frame is resent. That matters on a noisy line, where a
    /// window stalls on a lost retransmission that no later frame can reveal. A timeout
    /// proves nothing (the answer may be late), so the frames sent after the resent copy
    /// are not taken for lost on its account.
    fn pump(&mut self) -> Result<(), CoprocError> {
        // Overdue: the line should have carried the answer, and nothing was heard for an
        // allowance (a lagging coprocessor still answers earlier frames meanwhile).
        let allowance = self.allowance();
        let due = self
            .in_flight
            .iter()
            .filter(|f| !f.held)
            .filter_map(|f| f.line_due)
            .min()
            .map(|d| d.max(self.timer) + allowance);
        let deadline = due.unwrap_or(self.timer + self.rto() * self.backoff);
        let answers = self.answers;
        self.pump_until(deadline)?;
        let now = Instant::now();
        // Answered, or woken early by a negative acknowledgement: not a timeout.
        if self.answers != answers || now < deadline {
            return Ok(());
        }
        let overdue: Vec<usize> = (0..self.in_flight.len())
            .filter(|&i| {
                let f = &self.in_flight[i];
                !f.held
                    && f.line_due
                        .is_none_or(|d| d.max(self.timer) + allowance <= now)
            })
            // Without a line model only the oldest: the others may just be queued.
            .take(if due.is_some() { usize::MAX } else { 1 })
            .collect();
        if overdue.is_empty() {
            return Ok(());
        }
        self.stats.timeouts += 1;
        for i in overdue {
            self.retransmit(i, false)?;
        }
        self.backoff = (self.backoff * 2).min(64);
        self.timer = Instant::now();
        Ok(())
    }

    /// Resends frame `i`; `proven` says its earlier copies are known to be lost (a later
    /// frame's answer showed it missing), rather than just late (a timeout).
    fn retransmit(&mut self, i: usize, proven: bool) -> Result<(), CoprocError> {
        let (wire, attempts) = {
            let f = &self.in_flight[i];
            (f.wire.clone(), f.attempts)
        };
        if attempts >= self.config.max_attempts {
            return Err(CoprocError::NoAnswer {
                addr: self.addr.clone(),
                request: "pipelined",
                attempts,
            });
        }
        let tx = self.transmit(&wire)?;
        self.stats.retransmissions += 1;
        let line_due = self.answer_due(wire.len());
        let f = &mut self.in_flight[i];
        f.last_tx = tx;
        if proven {
            f.answerable_tx = tx;
        }
        f.line_due = line_due;
        f.sent_at = Instant::now();
        f.attempts += 1;
        Ok(())
    }

    /// Updates the loss estimate behind [`Self::chunk_capacity`].
    fn note_loss(&mut self, lost: bool, bytes: usize) {
        const GAIN: f64 = 0.02;
        self.loss += GAIN * (f64::from(u8::from(lost)) - self.loss);
        self.loss_frame_bytes += GAIN * (bytes as f64 - self.loss_frame_bytes);
        self.stats.chunk_capacity = self.chunk_capacity() as u64;
    }

    /// Processes the answers already received, waiting until `deadline` for the first
    /// one if there is none.
    fn pump_until(&mut self, deadline: Instant) -> Result<(), CoprocError> {
        let mut deadline = deadline;
        loop {
            let frame = self.next_frame(deadline)?;
            // After the first answer, take only what has arrived already.
            deadline = Instant::now();
            match frame {
                Rx::Timeout => return Ok(()),
                Rx::Rejected => self.stats.rx_rejected += 1,
                Rx::Frame(f) => match (f.ack, f.response) {
                    (Some(seq), Response::Window(state)) => self.on_window(seq, state)?,
                    (None, _) => self.stats.naks += 1,
                    _ => self.stats.stale += 1,
                },
            }
        }
    }

    /// An answer to pipelined frame `seq` with the window after it.
    fn on_window(&mut self, seq: u16, state: WindowState) -> Result<(), CoprocError> {
        let now = Instant::now();
        self.timer = now;
        self.backoff = 1;
        self.answers += 1;
        // The answer is to a copy no earlier than the first one not proven lost.
        let answered = self.in_flight.iter().find(|f| f.seq == seq).map(|f| {
            let first = f.attempts == 1;
            (
                f.answerable_tx,
                first.then(|| now - f.sent_at),
                f.line_due.filter(|_| first),
            )
        });
        if let Some((_, Some(rtt), due)) = answered {
            self.sample_rtt(rtt);
            if let Some(line_due) = due {
                let late = now.saturating_duration_since(line_due);
                self.lateness = late.max(self.lateness - self.lateness / 32);
            }
        }
        let evidence = answered.map(|(answerable_tx, _, _)| answerable_tx);
        let before_next = |s: u16| state.next.wrapping_sub(s).wrapping_sub(1) < 0x8000;
        while let Some(f) = self.in_flight.front() {
            if !before_next(f.seq) {
                break;
            }
            let bytes = f.wire.len();
            if f.attempts == 1 {
                self.note_loss(false, bytes);
            }
            self.in_flight.pop_front();
            self.stats.requests += 1;
        }
        for f in &mut self.in_flight {
            let i = f.seq.wrapping_sub(state.next).wrapping_sub(1);
            if i < 32 && state.sack & (1 << i) != 0 {
                f.held = true;
            }
        }
        let Some(evidence) = evidence else {
            return Ok(());
        };
        // Lost: unheld frames whose last copy went out before the answered one. (A frame
        // too long to hold that arrived ahead of a lost one is among them once an answer
        // to a later copy arrives, e.g. the lost frame's own.)
        let lost: Vec<usize> = (0..self.in_flight.len())
            .filter(|&i| {
                let f = &self.in_flight[i];
                !f.held && f.last_tx < evidence
            })
            .collect();
        for i in lost {
            // Proven lost, unlike a timeout (which may only be a slow coprocessor).
            self.stats.fast_retransmissions += 1;
            let bytes = self.in_flight[i].wire.len();
            self.note_loss(true, bytes);
            self.retransmit(i, true)?;
        }
        Ok(())
    }

    fn sample_rtt(&mut self, rtt: Duration) {
        self.srtt = Some(match self.srtt {
            None => (rtt, rtt / 2),
            Some((srtt, var)) => {
                let err = rtt.abs_diff(srtt);
                (srtt * 7 / 8 + rtt / 8, var * 3 / 4 + err / 4)
            }
        });
    }

    /// Sends `request` until the coprocessor acknowledges it; returns its response.
    /// Pipelined requests sent before it are applied first. A `Response::Error` is
    /// returned as is (see [`Self::call`] for the checked form).
    pub fn request(&mut self, request: Request) -> Result<Response, CoprocError> {
        if request.is_pipelined() {
            // Answered by the window state alone: applied once the window is empty.
            self.send(request)?;
            self.flush()?;
            return Ok(Response::Ack);
        }
        self.flush()?;
        let name = request_name(&request);
        let timeout = if matches!(request, Request::Plan { .. }) {
            self.config.plan_timeout
        } else {
            self.config.timeout
        };
        let frame = self.session.frame(request);
        let mut bytes = [0u8; MAX_FRAME + 1];
        let n = encode_frame(&frame, &mut bytes[1..]).map_err(CoprocError::Encode)?;
        let wire = &bytes[..n + 1];
        let start = Instant::now();
        for attempt in 0..self.config.max_attempts {
            if attempt > 0 {
                self.stats.retransmissions += 1;
            }
            self.transmit(wire)?;
            let deadline = Instant::now() + timeout;
            loop {
                match self.next_frame(deadline)? {
                    Rx::Frame(f)
                        if ClientSession::answers(&frame, &f)
                            && !matches!(f.response, Response::Window(_)) =>
                    {
                        self.stats.requests += 1;
                        self.last_rtt = start.elapsed();
                        return Ok(f.response);
                    }
                    Rx::Frame(f) if f.ack.is_none() => {
                        self.stats.naks += 1;
                        break;
                    }
                    Rx::Frame(_) => self.stats.stale += 1,
                    Rx::Rejected => {
                        self.stats.rx_rejected += 1;
                        break;
                    }
                    Rx::Timeout => {
                        self.stats.timeouts += 1;
                        break;
                    }
                }
            }
        }
        Err(CoprocError::NoAnswer {
            addr: self.addr.clone(),
            request: name,
            attempts: self.config.max_attempts,
        })
    }

    /// Like [`Self::request`], but turns `Response::Error` into [`CoprocError::Remote`].
    pub fn call(&mut self, request: Request) -> Result<Response, CoprocError> {
        let name = request_name(&request);
        match self.request(request)? {
            Response::Error(error) => Err(CoprocError::Remote {
                request: name,
                error,
            }),
            r => Ok(r),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    /// The v1 board's answer to a v2 hello (captured from `trackletmapper-board` of commit
    /// eadd791; see `firmware_sim/tests/wire_compat.rs`).
    const V1_REFUSAL: [u8; 11] = [
        0x02, 0x01, 0x08, 0x09, 0x04, 0x01, 0xb0, 0x10, 0xf8, 0xe7, 0x00,
    ];

    #[test]
    fn a_v1_coprocessor_is_refused_with_its_version() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let board = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut buf = [0u8; 64];
            let _ = s.read(&mut buf).unwrap();
            s.write_all(&V1_REFUSAL).unwrap();
            let _ = s.read(&mut buf);
        });
        let mut client = CoprocClient::connect(addr, LinkConfig::default()).unwrap();
        let err = client.hello().unwrap_err();
        assert!(
            matches!(
                err,
                CoprocError::Version {
                    host: 2,
                    board: 1,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("update the coprocessor firmware"));
        drop(client);
        board.join().unwrap();
    }

    #[test]
    fn chunks_shrink_on_a_lossy_link() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let mut client =
            CoprocClient::connect(listener.local_addr().unwrap(), LinkConfig::default()).unwrap();
        client.limits = BoardLimits {
            window: 33,
            max_chunk: MAX_CHUNK_BYTES,
            hold_payload: 64,
        };
        // A new link: chunks the coprocessor can hold, until the link proves clean.
        assert_eq!(client.chunk_capacity(), 64 - CHUNK_HEADER);
        client.loss = 0.0;
        assert_eq!(client.chunk_capacity(), MAX_CHUNK_BYTES);
        // 42 % of 36-byte frames lost: a byte error rate of 1.5 %, optimum ≈ 25 bytes.
        client.loss = 0.42;
        client.loss_frame_bytes = 36.0;
        let p = client.chunk_capacity();
        assert!((MIN_CHUNK..=30).contains(&p), "{p}");
        // Rare losses: as long as the coprocessor can still hold the chunks.
        client.loss = 0.002;
        assert_eq!(client.chunk_capacity(), 64 - CHUNK_HEADER);
    }
}
