//! The firmware loop under arbitrary input (stable property tests): it never panics,
//! answers at most one frame per delimiter, every answer is a well-formed frame no longer
//! than `MAX_FRAME`, and valid requests hidden in garbage are still answered.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::convert::Infallible;

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{ErrorType as PinErrorType, OutputPin};
use embedded_io::{ErrorType, Read, Write};
use proptest::prelude::*;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::*;
use trackletmapper_firmware::{DefaultCoprocessor, Firmware, FirmwareError};

/// A UART fed from a byte vector in irregular chunks; collects what is written.
struct MockUart {
    input: Vec<u8>,
    at: usize,
    chunk: usize,
    output: Vec<u8>,
}

impl ErrorType for MockUart {
    type Error = Infallible;
}

impl Read for MockUart {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let n = (self.input.len() - self.at).min(buf.len()).min(self.chunk);
        buf[..n].copy_from_slice(&self.input[self.at..self.at + n]);
        self.at += n;
        self.chunk = self.chunk % 7 + 1;
        Ok(n)
    }
}

impl Write for MockUart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        self.output.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

struct Pin;
impl PinErrorType for Pin {
    type Error = Infallible;
}
impl OutputPin for Pin {
    fn set_low(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

struct NoDelay;
impl DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

/// Runs the loop over `input`; returns the decoded answers and the raw output.
fn run(core: &mut DefaultCoprocessor, input: Vec<u8>) -> (Vec<ResponseFrame>, Vec<u8>) {
    let uart = MockUart {
        input,
        at: 0,
        chunk: 3,
        output: Vec::new(),
    };
    let mut uart_ref = uart;
    {
        let mut fw = Firmware::new(&mut uart_ref, Pin, NoDelay, core);
        loop {
            match fw.step() {
                Ok(()) => {}
                Err(FirmwareError::Closed) => break,
                Err(FirmwareError::Uart(e)) => match e {},
            }
        }
    }
    let out = uart_ref.output;
    let mut frames = Vec::new();
    let mut dec = FrameDecoder::<MAX_ENCODED>::new();
    for &b in &out {
        if let Ok(Some(f)) = dec.feed_message::<ResponseFrame>(b) {
            frames.push(f);
        }
    }
    (frames, out)
}

fn frame_bytes(seq: u16, request: Request) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode_frame(&RequestFrame { seq, request }, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn hello() -> Request {
    Request::Hello {
        version: PROTOCOL_VERSION,
        capabilities: 0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn loop_survives_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let mut core = Box::new(DefaultCoprocessor::new(CellCoord::new(-64, -64)));
        let delimiters = bytes.iter().filter(|&&b| b == 0).count();
        let (frames, out) = run(&mut core, bytes);
        // At most one answer per delimiter, all intact and bounded.
        let answers = out.iter().filter(|&&b| b == 0).count();
        prop_assert!(answers <= delimiters);
        prop_assert_eq!(frames.len(), answers);
        let mut len = 0;
        for &b in &out {
            len += 1;
            if b == 0 {
                prop_assert!(len <= MAX_FRAME);
                len = 0;
            }
        }
        let s = core.stats();
        prop_assert!(usize::from(s.queue_depth) <= MAX_ENCODED);
    }

    #[test]
    fn valid_requests_in_garbage_are_answered_once(
        garbage in proptest::collection::vec(any::<u8>(), 0..200),
        cells in proptest::collection::vec((-70i32..70, -70i32..70, any::<[u8; 4]>()), 1..=MAX_BATCH_CELLS),
    ) {
        let mut core = Box::new(DefaultCoprocessor::new(CellCoord::new(-64, -64)));
        let batch = ObservationBatch {
            cells: cells
                .iter()
                .map(|&(x, y, probs)| CellObservation { cell: CellCoord::new(x, y), probs })
                .collect(),
        };
        let mut input = garbage.clone();
        input.push(0);
        input.extend(frame_bytes(1, hello()));
        input.extend(&garbage);
        input.push(0);
        input.extend(frame_bytes(2, Request::Observe(batch.clone())));
        // A retry of the same frame must not be applied again.
        input.extend(frame_bytes(2, Request::Observe(batch)));
        let (frames, _) = run(&mut core, input);
        let acks: Vec<_> = frames.iter().filter(|f| f.ack.is_some()).collect();
        prop_assert_eq!(acks.len(), 3);
        prop_assert_eq!(acks[1], acks[2]);
        let inside = cells.iter().filter(|&&(x, y, _)| (-64..64).contains(&x) && (-64..64).contains(&y)).count();
        prop_assert_eq!(core.stats().cells_fused as usize, inside);
        prop_assert_eq!(core.stats().duplicates, 1);
    }
}

#[test]
fn requests_before_hello_are_refused_and_bad_frames_are_nacked() {
    let mut core = Box::new(DefaultCoprocessor::new(CellCoord::new(0, 0)));
    let mut input = frame_bytes(5, Request::Stats);
    let mut bad = frame_bytes(6, hello());
    bad[2] ^= 0x10;
    input.extend(bad);
    input.extend(frame_bytes(7, hello()));
    input.extend(frame_bytes(
        8,
        Request::Tile(TileRequest {
            x0: 0,
            y0: 0,
            w: 3,
            h: 3,
        }),
    ));
    let (frames, _) = run(&mut core, input);
    assert_eq!(frames.len(), 4);
    assert_eq!(frames[0].response, Response::Error(WireError::NoSession));
    assert_eq!(frames[1].ack, None);
    assert!(matches!(frames[2].response, Response::Hello { .. }));
    assert_eq!(frames[3].response, Response::Error(WireError::BadRegion));
    assert_eq!(core.stats().frames_rejected, 1);
}

/// Feeds one encoded frame to the state machine and returns its answer.
fn answer(core: &mut DefaultCoprocessor, wire: &[u8]) -> Option<ResponseFrame> {
    let mut got = None;
    for &b in wire {
        if let Some(f) = core.on_byte(b) {
            got = Some(decode_frame::<ResponseFrame>(f).unwrap());
        }
    }
    got
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The receive window under any loss pattern: a host sends a camera frame's chunks
    /// (and poses) through the window, a FIFO link loses each copy with a random, seeded
    /// pattern (up to 70 %), the host resends what the window states show missing. The
    /// coprocessor's map ends equal to fusing the frame directly, and nothing is applied
    /// twice (the cell count matches).
    #[test]
    fn the_window_delivers_exactly_once_in_order_whatever_is_lost(
        cells in proptest::collection::btree_set((0u16..128, 0u16..128), 1..400),
        values in proptest::collection::vec(any::<[u8; 4]>(), 400),
        capacity in 21usize..=MAX_CHUNK_BYTES,
        loss in 0u32..70,
        seed in any::<u64>(),
    ) {
        let cells: Vec<(u16, u16, [u8; 4])> = cells
            .into_iter()
            .zip(&values)
            .map(|((y, x), v)| (x, y, *v))
            .collect();
        let origin = CellCoord::new(-64, -64);
        let mut core = Box::new(DefaultCoprocessor::new(origin));
        let mut direct = trackletmapper_core::grid::LogOddsGrid::<128, 128, 4>::new(
            origin,
            trackletmapper_core::wire::profile::GRID_CONFIG,
        );
        for &(x, y, codes) in &cells {
            direct
                .fuse(CellCoord::new(origin.x + i32::from(x), origin.y + i32::from(y)), &codes)
                .unwrap();
        }
        // The host side: requests numbered from 1 after a hello numbered 0.
        assert!(matches!(
            answer(&mut core, &frame_bytes(0, hello())).unwrap().response,
            Response::Hello { .. }
        ));
        let mut requests = vec![Request::Pose { cell: origin, yaw_mrad: 0 }];
        CellEncoder::<128, 128, 4>::new()
            .encode_frame(&cells, capacity, |c| requests.push(Request::Cells(c)))
            .unwrap();
        let frames: Vec<Vec<u8>> = requests
            .into_iter()
            .enumerate()
            .map(|(i, r)| frame_bytes(i as u16 + 1, r))
            .collect();
        // xorshift64*, seeded: the loss pattern.
        let mut state = seed | 1;
        let mut lost = move || {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 32) % 100 < u64::from(loss)
        };
        let mut applied_before = 1u16; // next expected
        let mut held = vec![false; frames.len()];
        let window = ServerSession::WINDOW;
        for _round in 0..10_000 {
            let done = usize::from(applied_before) - 1;
            if done == frames.len() {
                break;
            }
            // Send every frame of the window that is not known to be held.
            for i in done..frames.len().min(done + window) {
                if held[i] || lost() {
                    continue;
                }
                if let Some(r) = answer(&mut core, &frames[i]) {
                    if let Response::Window(w) = r.response {
                        // Answers may be lost too; a later one carries the same state.
                        if !lost() {
                            applied_before = w.next;
                            for (k, h) in held.iter_mut().enumerate() {
                                let d = (k as u16 + 1).wrapping_sub(w.next).wrapping_sub(1);
                                *h = d < 32 && w.sack & (1 << d) != 0;
                            }
                        }
                    }
                }
            }
        }
        prop_assert_eq!(usize::from(applied_before) - 1, frames.len(), "stream incomplete");
        prop_assert_eq!(core.stats().cells_fused as usize, cells.len());
        prop_assert_eq!(core.stats().chunks_refused, 0);
        let a: Vec<_> = core.grid().cells().collect();
        let b: Vec<_> = direct.cells().collect();
        prop_assert!(a == b, "map differs from direct fusion");
    }
}
