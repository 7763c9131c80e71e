//! The host-native board: the firmware loop behind a simulated UART on a TCP socket.
//!
//! A [`SimUart`] models the serial wire between the host and the coprocessor:
//!
//! * **Baud rate.** 8N1 framing, so a byte occupies the line for `10 / baud` seconds
//!   (10.85 µs at the default 921,600 baud). Bytes the host sends are delivered to the
//!   firmware no faster than that (a pump thread timestamps each byte with the moment its
//!   stop bit would arrive); bytes the firmware transmits leave no faster than that
//!   (`write` blocks until the line would have sent them, as a blocking UART driver does).
//! * **Faults**, seeded and independent per byte, in both directions: a byte is dropped
//!   with probability `drop`, otherwise one of its bits is flipped with probability `flip`,
//!   and it is duplicated with probability `dup`. Each direction has its own generator, so
//!   a run is reproducible for a given seed and traffic.
//!
//! [`serve`] accepts connections one after another on one listener and runs the same
//! [`Coprocessor`] (its map persists across connections, like a powered board).

use std::io::{self, Read as _, Write as _};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{ErrorType as PinErrorType, OutputPin};
use embedded_io::{ErrorType, Read, Write};

use crate::{DefaultCoprocessor, Firmware, FirmwareError};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::testkit::SplitMix64;

/// Default line rate.
pub const DEFAULT_BAUD: u32 = 921_600;

/// Fault rates of one direction (probabilities per byte, 0 ..= 1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    pub flip: f64,
    pub drop: f64,
    pub dup: f64,
}

impl Faults {
    pub const NONE: Faults = Faults {
        flip: 0.0,
        drop: 0.0,
        dup: 0.0,
    };
}

/// Board configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardConfig {
    /// Line rate in baud (8N1: 10 bits per byte). 0 = unthrottled.
    pub baud: u32,
    /// Faults on bytes travelling host → firmware.
    pub to_firmware: Faults,
    /// Faults on bytes travelling firmware → host.
    pub to_host: Faults,
    pub seed: u64,
    /// Window origin of the map at power-on.
    pub origin: CellCoord,
}

impl Default for BoardConfig {
    fn default() -> Self {
        BoardConfig {
            baud: DEFAULT_BAUD,
            to_firmware: Faults::NONE,
            to_host: Faults::NONE,
            seed: 1,
            origin: CellCoord::new(0, 0),
        }
    }
}

/// Counts of injected faults (both directions together).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounts {
    pub bytes: u64,
    pub flipped: u64,
    pub dropped: u64,
    pub duplicated: u64,
}

/// Applies the faults of one direction to a byte stream.
struct FaultInjector {
    faults: Faults,
    rng: SplitMix64,
    counts: Arc<Mutex<FaultCounts>>,
}

impl FaultInjector {
    fn apply(&mut self, input: &[u8], out: &mut Vec<u8>) {
        let mut c = FaultCounts::default();
        for &b in input {
            c.bytes += 1;
            if self.faults.drop > 0.0 && self.rng.unit() < self.faults.drop {
                c.dropped += 1;
                continue;
            }
            let mut b = b;
            if self.faults.flip > 0.0 && self.rng.unit() < self.faults.flip {
                b ^= 1 << (self.rng.next_u64() % 8);
                c.flipped += 1;
            }
            out.push(b);
            if self.faults.dup > 0.0 && self.rng.unit() < self.faults.dup {
                out.push(b);
                c.duplicated += 1;
            }
        }
        if let Ok(mut total) = self.counts.lock() {
            total.bytes += c.bytes;
            total.flipped += c.flipped;
            total.dropped += c.dropped;
            total.duplicated += c.duplicated;
        }
    }
}

/// Paces bytes at a baud rate: `due(n)` returns when the last of `n` more bytes would have
/// left the line.
struct Pacer {
    byte_time: Duration,
    line_free: Instant,
}

impl Pacer {
    fn new(baud: u32) -> Self {
        let byte_time = if baud == 0 {
            Duration::ZERO
        } else {
            Duration::from_nanos(10_000_000_000 / u64::from(baud))
        };
        Pacer {
            byte_time,
            line_free: Instant::now(),
        }
    }

    fn due(&mut self, n: usize) -> Instant {
        let now = Instant::now();
        let start = self.line_free.max(now);
        self.line_free = start + self.byte_time * u32::try_from(n).unwrap_or(u32::MAX);
        self.line_free
    }
}

fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        thread::sleep(t - now);
    }
}

/// The simulated UART the firmware sees (embedded-io `Read + Write`).
pub struct SimUart {
    rx: Receiver<(Instant, Vec<u8>)>,
    pending: Vec<u8>,
    pending_at: usize,
    tx: TcpStream,
    tx_pacer: Pacer,
    tx_faults: FaultInjector,
    scratch: Vec<u8>,
}

/// UART error: the TCP side failed.
#[derive(Debug)]
pub struct UartError(pub io::ErrorKind);

impl core::fmt::Display for UartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "simulated UART: {:?}", self.0)
    }
}

impl core::error::Error for UartError {}

impl embedded_io::Error for UartError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

impl ErrorType for SimUart {
    type Error = UartError;
}

impl Read for SimUart {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        while self.pending_at >= self.pending.len() {
            match self.rx.recv() {
                Ok((due, bytes)) => {
                    sleep_until(due);
                    self.pending = bytes;
                    self.pending_at = 0;
                }
                // The pump ended: the host closed the connection.
                Err(_) => return Ok(0),
            }
        }
        let avail = self.pending.get(self.pending_at..).unwrap_or(&[]);
        let n = avail.len().min(buf.len());
        if let (Some(dst), Some(src)) = (buf.get_mut(..n), avail.get(..n)) {
            dst.copy_from_slice(src);
        }
        self.pending_at += n;
        Ok(n)
    }
}

impl Write for SimUart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        let due = self.tx_pacer.due(buf.len());
        sleep_until(due);
        self.scratch.clear();
        self.tx_faults.apply(buf, &mut self.scratch);
        self.tx
            .write_all(&self.scratch)
            .map_err(|e| UartError(e.kind()))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        self.tx.flush().map_err(|e| UartError(e.kind()))
    }
}

/// Pump: socket → faults → baud pacing → firmware, in slices of at most 16 bytes so that
/// a burst is delivered progressively, as a real line would.
fn spawn_rx_pump(
    mut sock: TcpStream,
    baud: u32,
    mut faults: FaultInjector,
) -> Receiver<(Instant, Vec<u8>)> {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        let mut pacer = Pacer::new(baud);
        let mut buf = [0u8; 512];
        let mut faulty = Vec::with_capacity(1024);
        loop {
            let n = match sock.read(&mut buf) {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            faulty.clear();
            faults.apply(buf.get(..n).unwrap_or(&[]), &mut faulty);
            for slice in faulty.chunks(16) {
                let due = pacer.due(slice.len());
                if tx.send((due, slice.to_vec())).is_err() {
                    return;
                }
            }
        }
    });
    rx
}

/// An LED that remembers its state (and counts toggles).
#[derive(Debug, Default)]
pub struct SimLed {
    pub on: bool,
    pub toggles: u64,
}

impl PinErrorType for SimLed {
    type Error = core::convert::Infallible;
}

impl OutputPin for SimLed {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        if self.on {
            self.toggles += 1;
        }
        self.on = false;
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Self::Error> {
        if !self.on {
            self.toggles += 1;
        }
        self.on = true;
        Ok(())
    }
}

/// `DelayNs` by `thread::sleep`.
#[derive(Debug, Default, Clone, Copy)]
pub struct SimDelay;

impl DelayNs for SimDelay {
    fn delay_ns(&mut self, ns: u32) {
        thread::sleep(Duration::from_nanos(u64::from(ns)));
    }
}

/// What a board did over its connections.
#[derive(Debug, Clone, Copy, Default)]
pub struct BoardReport {
    pub connections: u32,
    pub faults: FaultCounts,
}

/// Runs one connection of `core` over `stream`.
pub fn serve_connection(
    stream: TcpStream,
    core: &mut DefaultCoprocessor,
    config: &BoardConfig,
    connection: u64,
    counts: &Arc<Mutex<FaultCounts>>,
) -> io::Result<()> {
    stream.set_nodelay(true)?;
    let seed = config.seed ^ connection.wrapping_mul(0xA076_1D64_78BD_642F);
    let to_fw = FaultInjector {
        faults: config.to_firmware,
        rng: SplitMix64::new(seed),
        counts: Arc::clone(counts),
    };
    let to_host = FaultInjector {
        faults: config.to_host,
        rng: SplitMix64::new(seed ^ 0x5555_5555_5555_5555),
        counts: Arc::clone(counts),
    };
    let rx = spawn_rx_pump(stream.try_clone()?, config.baud, to_fw);
    let uart = SimUart {
        rx,
        pending: Vec::new(),
        pending_at: 0,
        tx: stream,
        tx_pacer: Pacer::new(config.baud),
        tx_faults: to_host,
        scratch: Vec::with_capacity(256),
    };
    let mut fw = Firmware::new(uart, SimLed::default(), SimDelay, core);
    if connection == 0 {
        fw.blink(); // power-on
    }
    match fw.run() {
        FirmwareError::Closed => Ok(()),
        FirmwareError::Uart(e) => Err(io::Error::new(e.0, e)),
    }
}

/// A fresh default coprocessor on the heap (≈ 190 KiB; a board's "static memory").
pub fn new_coprocessor(origin: CellCoord) -> Box<DefaultCoprocessor> {
    Box::new(DefaultCoprocessor::new(origin))
}

/// Serves `connections` connections (or forever if `None`) on `listener`, one at a time,
/// with one persistent coprocessor, and returns it with a report.
pub fn serve(
    listener: TcpListener,
    config: BoardConfig,
    connections: Option<u32>,
) -> io::Result<(Box<DefaultCoprocessor>, BoardReport)> {
    let mut core = new_coprocessor(config.origin);
    let counts = Arc::new(Mutex::new(FaultCounts::default()));
    let mut report = BoardReport::default();
    while connections.is_none_or(|n| report.connections < n) {
        let (stream, _) = listener.accept()?;
        serve_connection(
            stream,
            &mut core,
            &config,
            u64::from(report.connections),
            &counts,
        )?;
        report.connections += 1;
    }
    if let Ok(c) = counts.lock() {
        report.faults = *c;
    }
    Ok((core, report))
}

/// A board running in a background thread.
pub struct BoardHandle {
    pub addr: SocketAddr,
    join: thread::JoinHandle<io::Result<(Box<DefaultCoprocessor>, BoardReport)>>,
}

impl BoardHandle {
    /// Waits for the board to finish its connections; returns its final state.
    pub fn join(self) -> io::Result<(Box<DefaultCoprocessor>, BoardReport)> {
        match self.join.join() {
            Ok(r) => r,
            Err(_) => Err(io::Error::other("board thread panicked")),
        }
    }
}

/// Starts a board on 127.0.0.1 (a free port) in a thread, serving `connections`
/// connections. The thread has an 8 MiB stack for the coprocessor's construction.
pub fn spawn(config: BoardConfig, connections: u32) -> io::Result<BoardHandle> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let addr = listener.local_addr()?;
    let join = thread::Builder::new()
        .name("board".into())
        .stack_size(8 << 20)
        .spawn(move || serve(listener, config, Some(connections)))?;
    Ok(BoardHandle { addr, join })
}

/// A fault-injecting TCP proxy in front of another board (e.g. QEMU's UART bridge): one
/// connection, bytes copied both ways through the same seeded [`Faults`] model as the
/// simulated UART (no throttling: the board behind it sets the pace).
pub struct FaultProxy {
    pub addr: SocketAddr,
    counts: Arc<Mutex<FaultCounts>>,
    join: thread::JoinHandle<()>,
}

impl FaultProxy {
    /// Starts the proxy on a free 127.0.0.1 port; it connects to `upstream` when a client
    /// connects and runs until either side closes.
    pub fn spawn(
        upstream: SocketAddr,
        to_board: Faults,
        to_host: Faults,
        seed: u64,
    ) -> io::Result<FaultProxy> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let addr = listener.local_addr()?;
        let counts = Arc::new(Mutex::new(FaultCounts::default()));
        let c = Arc::clone(&counts);
        let join = thread::spawn(move || {
            let Ok((client, _)) = listener.accept() else {
                return;
            };
            // The board may still be starting (QEMU opens its port late): retry for 10 s.
            let t0 = Instant::now();
            let board = loop {
                match TcpStream::connect(upstream) {
                    Ok(b) => break b,
                    Err(_) if t0.elapsed() < Duration::from_secs(10) => {
                        thread::sleep(Duration::from_millis(50));
                    }
                    Err(_) => return,
                }
            };
            let _ = client.set_nodelay(true);
            let _ = board.set_nodelay(true);
            let pipe = |mut from: TcpStream, mut to: TcpStream, mut inj: FaultInjector| {
                thread::spawn(move || {
                    let mut buf = [0u8; 512];
                    let mut out = Vec::with_capacity(1024);
                    loop {
                        let n = match from.read(&mut buf) {
                            Ok(0) | Err(_) => break,
                            Ok(n) => n,
                        };
                        out.clear();
                        inj.apply(buf.get(..n).unwrap_or(&[]), &mut out);
                        if to.write_all(&out).is_err() {
                            break;
                        }
                    }
                    let _ = to.shutdown(std::net::Shutdown::Both);
                })
            };
            let (Ok(c2), Ok(b2)) = (client.try_clone(), board.try_clone()) else {
                return;
            };
            let up = pipe(
                client,
                board,
                FaultInjector {
                    faults: to_board,
                    rng: SplitMix64::new(seed),
                    counts: Arc::clone(&c),
                },
            );
            let down = pipe(
                b2,
                c2,
                FaultInjector {
                    faults: to_host,
                    rng: SplitMix64::new(seed ^ 0x5555_5555_5555_5555),
                    counts: Arc::clone(&c),
                },
            );
            let _ = up.join();
            let _ = down.join();
        });
        Ok(FaultProxy { addr, counts, join })
    }

    /// Faults injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }

    /// Waits for both directions to close.
    pub fn join(self) -> FaultCounts {
        let _ = self.join.join();
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    fn inject(faults: Faults, seed: u64, input: &[u8]) -> (Vec<u8>, FaultCounts) {
        let counts = Arc::new(Mutex::new(FaultCounts::default()));
        let mut inj = FaultInjector {
            faults,
            rng: SplitMix64::new(seed),
            counts: Arc::clone(&counts),
        };
        let mut out = Vec::new();
        inj.apply(input, &mut out);
        let c = *counts.lock().unwrap();
        (out, c)
    }

    #[test]
    fn faults_follow_their_rates_and_are_seeded() {
        let input: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        let f = Faults {
            flip: 0.01,
            drop: 0.005,
            dup: 0.002,
        };
        let (out, c) = inject(f, 42, &input);
        assert_eq!(c.bytes, 200_000);
        // Binomial: mean n·p, σ = sqrt(n·p); allow 5σ.
        let near = |k: u64, p: f64| {
            let m = 200_000.0 * p;
            (k as f64 - m).abs() < 5.0 * m.sqrt()
        };
        assert!(near(c.dropped, 0.005), "{c:?}");
        assert!(near(c.flipped, 0.01 * 0.995), "{c:?}");
        assert!(near(c.duplicated, 0.002 * 0.995), "{c:?}");
        assert_eq!(out.len() as u64, c.bytes - c.dropped + c.duplicated);
        // Same seed, same faults; a flip changes exactly one bit.
        let (again, c2) = inject(f, 42, &input);
        assert_eq!((again, c2), (out, c));
        let (flipped, _) = inject(
            Faults {
                flip: 1.0,
                ..Faults::NONE
            },
            1,
            &input[..1000],
        );
        assert!(flipped
            .iter()
            .zip(&input[..1000])
            .all(|(a, b)| (a ^ b).count_ones() == 1));
        let (clean, _) = inject(Faults::NONE, 9, &input);
        assert_eq!(clean, input);
    }

    #[test]
    fn pacer_spaces_bytes_at_the_baud_rate() {
        let mut p = Pacer::new(921_600);
        // 10 bits per byte at 921,600 baud.
        assert_eq!(p.byte_time, Duration::from_nanos(10_850));
        // The line is busy for ~1 s after the first burst, so the next burst queues
        // exactly behind it.
        let first = p.due(92_160);
        let second = p.due(9_216);
        assert_eq!(
            second.duration_since(first),
            Duration::from_nanos(10_850 * 9_216)
        );
        assert_eq!(Pacer::new(0).byte_time, Duration::ZERO);
    }
}
