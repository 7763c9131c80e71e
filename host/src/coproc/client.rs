//! Client side of the coprocessor link: stop-and-wait requests with retries.
//!
//! [`CoprocClient::request`] frames a request with the next sequence number
//! ([`ClientSession`]), sends it preceded by a `0x00` (which flushes any partial frame a
//! lost delimiter left in the coprocessor's decoder), and waits for the response that
//! acknowledges that number. It retransmits the *same* frame when the coprocessor answers
//! with a negative acknowledgement (it could not read our frame), when the answer arrives
//! corrupted, or after a timeout (the frame or its delimiter was lost). The coprocessor
//! answers a retransmission of a request it already applied from its cache, so every
//! request is applied exactly once. Stale answers (to an earlier copy) are ignored.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use trackletmapper_core::wire::{
    encode_frame, ClientSession, FrameDecoder, Request, Response, ResponseFrame, WireError,
    MAX_ENCODED, MAX_FRAME,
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
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            timeout: Duration::from_millis(60),
            plan_timeout: Duration::from_secs(3),
            max_attempts: 200,
            connect_timeout: Duration::from_secs(10),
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
    }
}

enum Rx {
    Frame(ResponseFrame),
    Rejected,
    Timeout,
}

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
        })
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
            let now = Instant::now();
            if now >= deadline {
                return Ok(Rx::Timeout);
            }
            let wait = (deadline - now).max(Duration::from_micros(100));
            self.stream
                .set_read_timeout(Some(wait))
                .map_err(|e| self.io(e))?;
            let mut buf = [0u8; 2048];
            match self.stream.read(&mut buf) {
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

    /// Sends `request` until the coprocessor acknowledges it; returns its response.
    /// A `Response::Error` is returned as is (see [`Self::call`] for the checked form).
    pub fn request(&mut self, request: Request) -> Result<Response, CoprocError> {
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
            self.stream.write_all(wire).map_err(|e| self.io(e))?;
            self.stats.frames_sent += 1;
            self.stats.bytes_sent += wire.len() as u64;
            let deadline = Instant::now() + timeout;
            loop {
                match self.next_frame(deadline)? {
                    Rx::Frame(f) if ClientSession::answers(&frame, &f) => {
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
