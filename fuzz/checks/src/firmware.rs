//! The firmware fed arbitrary bytes: the `Coprocessor` state machine byte by byte, and the
//! `Firmware` loop over a mock UART that delivers the same bytes in arbitrary chunk sizes.
//!
//! The input is a mix of raw garbage and well-formed request frames of every variant (so
//! the fuzzer gets past the CRC and reaches the request handlers: fusion, plans, tiles,
//! digests, resets, cell chunks; sequence numbers mostly in turn, so the receive window
//! holds frames, drains them and replays answers). Properties: nothing panics; every transmitted reply is one
//! well-formed `ResponseFrame` frame (decodes, re-encodes to the same bytes); exactly one
//! reply per non-empty frame (`frames_ok + frames_rejected` = replies since the last
//! `Reset`); map evidence stays within the profile's clamp bounds; the `Firmware` loop transmits exactly the state machine's byte
//! stream, whatever the chunking, and stops with `Closed` at end of input.
use std::convert::Infallible;

use arbitrary::{Result, Unstructured};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::profile::GRID_CONFIG;
use trackletmapper_core::wire::{decode_frame, encode_frame, ResponseFrame, MAX_FRAME};
use trackletmapper_firmware::{Coprocessor, Firmware, FirmwareError};

use crate::gen::{origin, request_frame};

/// A small coprocessor (16 × 16 map) so each run is cheap; same code as the default one.
type SmallCoproc = Coprocessor<16, 16, 256, 512, 64>;

struct MockUart<'a> {
    input: &'a [u8],
    chunks: Vec<usize>,
    next: usize,
    tx: &'a mut Vec<u8>,
}

impl embedded_io::ErrorType for MockUart<'_> {
    type Error = Infallible;
}

impl embedded_io::Read for MockUart<'_> {
    fn read(&mut self, buf: &mut [u8]) -> core::result::Result<usize, Infallible> {
        if self.input.is_empty() || buf.is_empty() {
            return Ok(0);
        }
        let want = self.chunks.get(self.next).copied().unwrap_or(buf.len());
        self.next += 1;
        let n = want.clamp(1, buf.len()).min(self.input.len());
        buf[..n].copy_from_slice(&self.input[..n]);
        self.input = &self.input[n..];
        Ok(n)
    }
}

impl embedded_io::Write for MockUart<'_> {
    fn write(&mut self, buf: &[u8]) -> core::result::Result<usize, Infallible> {
        self.tx.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> core::result::Result<(), Infallible> {
        Ok(())
    }
}

struct Pin;
impl embedded_hal::digital::ErrorType for Pin {
    type Error = Infallible;
}
impl embedded_hal::digital::OutputPin for Pin {
    fn set_low(&mut self) -> core::result::Result<(), Infallible> {
        Ok(())
    }
    fn set_high(&mut self) -> core::result::Result<(), Infallible> {
        Ok(())
    }
}
struct Delay;
impl embedded_hal::delay::DelayNs for Delay {
    fn delay_ns(&mut self, _ns: u32) {}
}

/// The input stream: garbage and valid frames interleaved.
fn build_stream(u: &mut Unstructured<'_>) -> Result<(Vec<u8>, Vec<Option<u16>>)> {
    let mut stream = Vec::new();
    let mut seqs = Vec::new();
    let parts = u.int_in_range(0usize..=24)?;
    // Sequence numbers mostly as a host numbers them (in turn, or a little ahead or behind:
    // losses, retries), so the receive window holds, drains and replays; sometimes any.
    let mut next: u16 = u.arbitrary()?;
    for _ in 0..parts {
        if u.ratio(2u8, 3u8)? {
            let mut f = request_frame(u)?;
            f.seq = match u.int_in_range(0u8..=7)? {
                0 => f.seq,
                1..=4 => {
                    next = next.wrapping_add(1);
                    next.wrapping_sub(1)
                }
                _ => next.wrapping_add(u.int_in_range(0..=40)?).wrapping_sub(4),
            };
            if matches!(f.request, trackletmapper_core::wire::Request::Hello { .. }) {
                next = f.seq.wrapping_add(1);
            }
            let mut buf = [0u8; MAX_FRAME];
            let n = encode_frame(&f, &mut buf).expect("fits");
            // Occasionally corrupt one byte of it.
            if u.ratio(1u8, 8u8)? && n > 1 {
                let i = u.int_in_range(0..=n - 2)?;
                buf[i] ^= u.int_in_range(1u8..=255)?;
            }
            stream.extend_from_slice(&buf[..n]);
            seqs.push(Some(f.seq));
        } else {
            let k = u.int_in_range(0usize..=40)?;
            stream.extend_from_slice(u.bytes(k.min(u.len()))?);
            seqs.push(None);
        }
    }
    let rest = u.int_in_range(0usize..=64)?;
    stream.extend_from_slice(u.bytes(rest.min(u.len()))?);
    Ok((stream, seqs))
}

fn split_frames(tx: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in tx.iter().enumerate() {
        if b == 0 {
            out.push(&tx[start..=i]);
            start = i + 1;
        }
    }
    assert_eq!(
        start,
        tx.len(),
        "transmitted bytes after the last delimiter"
    );
    out
}

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let o = origin(u)?;
    let (stream, _seqs) = build_stream(u)?;
    let chunks: Vec<usize> = (0..16)
        .map(|_| u.int_in_range(1usize..=80))
        .collect::<Result<_>>()?;

    // 1. The state machine, byte by byte.
    let mut cp: Box<SmallCoproc> = Box::new(Coprocessor::new(CellCoord::new(o.x, o.y)));
    let mut tx = Vec::new();
    let mut replies = 0u32;
    let mut since_reset = 0u32;
    for &b in &stream {
        if let Some(frame) = cp.on_byte(b) {
            assert_eq!(frame.last(), Some(&0), "reply without delimiter");
            assert!(!frame[..frame.len() - 1].contains(&0));
            let r: ResponseFrame = decode_frame(frame).expect("reply decodes");
            let mut again = [0u8; MAX_FRAME];
            let n = encode_frame(&r, &mut again).expect("fits");
            assert_eq!(&again[..n], frame, "reply re-encodes differently");
            tx.extend_from_slice(frame);
            replies += 1;
            // One reply per received frame; `Reset` zeroes the counters (after counting
            // its own frame), so count the replies since the last reset.
            let st = cp.stats();
            let counted = st.frames_ok.saturating_add(st.frames_rejected);
            if counted == 0 {
                since_reset = 0;
            } else {
                since_reset += 1;
                assert_eq!(counted, since_reset, "one reply per frame");
            }
        }
    }
    let (lo, hi) = (GRID_CONFIG.clamp_min(), GRID_CONFIG.clamp_max());
    for (_, c) in cp.grid().observed() {
        assert!(
            c.evidence.iter().all(|&e| e >= lo && e <= hi),
            "evidence {c:?} outside clamp"
        );
    }
    assert_eq!(split_frames(&tx).len() as u32, replies);

    // 2. The firmware loop over a mock UART, arbitrary chunking: same bytes out.
    let mut cp2: Box<SmallCoproc> = Box::new(Coprocessor::new(CellCoord::new(o.x, o.y)));
    let mut fw_tx = Vec::new();
    {
        let uart = MockUart {
            input: &stream,
            chunks,
            next: 0,
            tx: &mut fw_tx,
        };
        let mut fw = Firmware::new(uart, Pin, Delay, &mut cp2);
        let stop = loop {
            match fw.step() {
                Ok(()) => {}
                Err(e) => break e,
            }
        };
        assert!(matches!(stop, FirmwareError::Closed));
    }
    assert_eq!(fw_tx, tx, "firmware loop output depends on UART chunking");
    assert_eq!(cp2.stats(), cp.stats());
    Ok(())
}
