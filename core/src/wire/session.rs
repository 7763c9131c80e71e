//! Exactly-once, in-order delivery over a lossy link: a selective-repeat receive window.
//!
//! # Why selective repeat
//!
//! v1 was stop-and-wait: one request in flight, so a 921,600-baud link idled for every
//! acknowledgement, and a lost byte cost a whole round trip. v2 lets the host send up to
//! [`ServerSession::WINDOW`] requests before the first is acknowledged. On the noisy link
//! the coprocessor must survive (1 % flipped and 0.5 % dropped bytes, so a 40-byte frame
//! is lost about every second time), go-back-N would resend every frame behind each
//! loss, about the whole window each time; selective repeat resends only the lost frame,
//! at the cost of holding the frames that arrive after it — a few hundred bytes of
//! caller-sized static buffer here. The link is FIFO (a UART), so the host detects a loss
//! as soon as a frame sent after it is acknowledged and resends at once, with a timeout
//! only as the fallback (`host/src/coproc/client.rs`).
//!
//! # The rules
//!
//! Every request carries a wrapping `u16` sequence number; the host numbers new requests
//! consecutively and repeats the number on a retransmission. The coprocessor applies
//! request `next` and then every held request that follows it, in order — which matters:
//! log-odds clamping makes fusion order-dependent. A frame is classified by
//! `d = seq − next` (wrapping):
//!
//! * `d = 0`: apply it ([`Disposition::Apply`]);
//! * `1 ≤ d ≤ HELD` and the request is pipelined ([`Request::is_pipelined`]): hold it
//!   ([`Disposition::Hold`]);
//! * `d` "negative" (`≥ 2^15`): already applied. If it is the last control request, the
//!   host lost its answer: resend that answer, unchanged ([`Disposition::Replay`]; the
//!   caller keeps the encoded frame); otherwise just report the window
//!   ([`Disposition::Duplicate`]);
//! * anything else (too far ahead, or a control request ahead of its turn): drop it
//!   ([`Disposition::Drop`]); the host resends it in turn.
//!
//! Pipelined requests are answered by the window state ([`WindowState`]: `next` and a
//! bitmap of the held requests after it); a control request is only sent once the window
//! is empty, and answered by its own response, so one cached answer suffices.
//!
//! `Hello` is the exception: it is always applied and restarts the window at its own
//! number, so that a restarted host, whose numbers start again anywhere, cannot have its
//! first request mistaken for a duplicate.
//!
//! Nothing here allocates: the held frames live in a `HELD × HOLD_PAYLOAD` array inside
//! the session, whose `const` initial value is all zero bits, so a firmware `static` lands in
//! `.bss`.

use super::framing::MAX_PAYLOAD;
use super::messages::{Request, RequestFrame, Response, ResponseFrame, WindowState};

/// What the coprocessor should do with an intact request frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Disposition {
    /// Its turn: apply it, then the held frames that follow ([`ServerSession::advance`]).
    Apply,
    /// A pipelined request ahead of a lost one: keep it ([`ServerSession::hold`]).
    Hold,
    /// Already applied, answered by the window state.
    Duplicate,
    /// A retry of the last control request: resend the answer given then.
    Replay,
    /// Not acceptable now (too far ahead, or a control request out of turn).
    Drop,
}

/// Frames the coprocessor holds ahead of the next one it expects (a power of two, so
/// that `seq mod HELD` stays consistent when the `u16` wraps; at most 32, the bits of
/// [`WindowState::sack`]).
pub const HELD: usize = 32;
/// Longest payload a held frame may have. Holding matters on a noisy link, where the
/// host sends short chunks (`host/src/coproc/client.rs` caps them to fit); a longer frame
/// that arrives ahead of a lost one is not held and is resent in turn, as in go-back-N.
/// 32 slots of 64 bytes cost the same RAM as 8 of a full frame and let four times as
/// many short frames stay in flight.
pub const HOLD_PAYLOAD: usize = 64;

/// The coprocessor's side: the receive window and the duplicate filter.
#[derive(Debug, Clone)]
pub struct ServerSession {
    next: u16,
    /// Sequence number of the control request whose answer the caller keeps.
    cached: u16,
    cached_valid: bool,
    held: [[u8; HOLD_PAYLOAD]; HELD],
    /// Length of each held payload, 0 for an empty slot, and its sequence number.
    held_len: [u16; HELD],
    held_seq: [u16; HELD],
    duplicates: u32,
    buffered: u32,
}

impl Default for ServerSession {
    fn default() -> Self {
        Self::new()
    }
}

const _: () = assert!(HELD.is_power_of_two() && HELD <= 32);
const _: () = assert!(HOLD_PAYLOAD <= MAX_PAYLOAD);

impl ServerSession {
    /// Requests the host may have unacknowledged: the next one and the held ones.
    pub const WINDOW: usize = HELD + 1;

    pub const fn new() -> Self {
        ServerSession {
            next: 0,
            cached: 0,
            cached_valid: false,
            held: [[0; HOLD_PAYLOAD]; HELD],
            held_len: [0; HELD],
            held_seq: [0; HELD],
            duplicates: 0,
            buffered: 0,
        }
    }

    /// Retries answered without applying them again, so far.
    pub fn duplicates(&self) -> u32 {
        self.duplicates
    }

    /// Frames held ahead of a lost one, so far.
    pub fn buffered(&self) -> u32 {
        self.buffered
    }

    /// The window as the host should see it.
    pub fn state(&self) -> WindowState {
        let mut sack = 0u32;
        for i in 0..HELD {
            let seq = self.next.wrapping_add(1).wrapping_add(i as u16);
            if i < 32 && self.holds(seq) {
                sack |= 1 << i;
            }
        }
        WindowState {
            next: self.next,
            sack,
        }
    }

    fn slot(seq: u16) -> usize {
        usize::from(seq) % HELD
    }

    fn holds(&self, seq: u16) -> bool {
        let s = Self::slot(seq);
        self.held_len.get(s).is_some_and(|&n| n > 0) && self.held_seq.get(s) == Some(&seq)
    }

    /// Classifies an intact frame.
    pub fn classify(&mut self, frame: &RequestFrame) -> Disposition {
        if matches!(frame.request, Request::Hello { .. }) {
            return Disposition::Apply;
        }
        let d = frame.seq.wrapping_sub(self.next);
        if d == 0 {
            Disposition::Apply
        } else if d >= 0x8000 {
            self.duplicates = self.duplicates.saturating_add(1);
            if self.cached_valid && self.cached == frame.seq {
                Disposition::Replay
            } else {
                Disposition::Duplicate
            }
        } else if usize::from(d) <= HELD && frame.request.is_pipelined() {
            Disposition::Hold
        } else {
            Disposition::Drop
        }
    }

    /// Restarts the window after a hello numbered `seq`: the next request is `seq + 1`,
    /// and nothing is held.
    pub fn restart(&mut self, seq: u16) {
        self.next = seq.wrapping_add(1);
        self.held_len = [0; HELD];
        self.cached = seq;
        self.cached_valid = true;
    }

    /// Keeps the payload of a frame classified [`Disposition::Hold`]. Returns false (and
    /// keeps nothing) for a payload longer than [`HOLD_PAYLOAD`]: the host resends it.
    pub fn hold(&mut self, seq: u16, payload: &[u8]) -> bool {
        let s = Self::slot(seq);
        let (Some(buf), Some(len), Some(at)) = (
            self.held.get_mut(s),
            self.held_len.get_mut(s),
            self.held_seq.get_mut(s),
        ) else {
            return false;
        };
        let Some(dst) = buf.get_mut(..payload.len()) else {
            return false;
        };
        if *len > 0 && *at == seq {
            return true; // a duplicate of a held frame
        }
        dst.copy_from_slice(payload);
        *len = payload.len() as u16;
        *at = seq;
        self.buffered = self.buffered.saturating_add(1);
        true
    }

    /// Records that request `next` was applied; `control` says whether its answer is the
    /// one the caller now keeps for a replay.
    pub fn advance(&mut self, control: bool) {
        if control {
            self.cached = self.next;
            self.cached_valid = true;
        }
        self.next = self.next.wrapping_add(1);
    }

    /// The held payload of request `next`, if it is here (the slot is freed).
    pub fn take_next(&mut self) -> Option<&[u8]> {
        if !self.holds(self.next) {
            return None;
        }
        let s = Self::slot(self.next);
        let len = core::mem::replace(self.held_len.get_mut(s)?, 0);
        self.held.get(s)?.get(..usize::from(len))
    }

    /// The answer to a frame numbered `seq` (an applied control request's own response,
    /// or for everything else the window).
    pub fn answer(&self, seq: u16, response: Response) -> ResponseFrame {
        ResponseFrame {
            ack: Some(seq),
            response,
        }
    }

    /// The window-state answer to a frame numbered `seq`.
    pub fn window_answer(&self, seq: u16) -> ResponseFrame {
        self.answer(seq, Response::Window(self.state()))
    }
}

/// The host's side: sequence numbering.
#[derive(Debug, Clone, Default)]
pub struct ClientSession {
    next: u16,
}

impl ClientSession {
    pub const fn new(first_seq: u16) -> Self {
        ClientSession { next: first_seq }
    }

    /// Frames a new request with a fresh sequence number (reuse the returned frame as-is
    /// for every retry).
    pub fn frame(&mut self, request: Request) -> RequestFrame {
        let seq = self.next;
        self.next = self.next.wrapping_add(1);
        RequestFrame { seq, request }
    }

    /// True if `answer` acknowledges `sent`.
    pub fn answers(sent: &RequestFrame, answer: &ResponseFrame) -> bool {
        answer.ack == Some(sent.seq)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::grid::CellCoord;
    use crate::wire::messages::*;

    fn pose(seq: u16) -> RequestFrame {
        RequestFrame {
            seq,
            request: Request::Pose {
                cell: CellCoord::new(1, 2),
                yaw_mrad: 0,
            },
        }
    }

    fn hello(seq: u16) -> RequestFrame {
        RequestFrame {
            seq,
            request: Request::Hello {
                version: PROTOCOL_VERSION,
                capabilities: 0,
            },
        }
    }

    #[test]
    fn control_retries_are_replayed_and_pipelined_ones_acknowledged() {
        let mut s = ServerSession::new();
        assert_eq!(s.classify(&hello(u16::MAX)), Disposition::Apply);
        s.restart(u16::MAX);
        assert_eq!(s.classify(&hello(u16::MAX)), Disposition::Apply);
        let stats = RequestFrame {
            seq: 0,
            request: Request::Stats,
        };
        assert_eq!(s.classify(&stats), Disposition::Apply);
        s.advance(true);
        assert_eq!(s.classify(&stats), Disposition::Replay);
        assert_eq!(s.classify(&pose(1)), Disposition::Apply);
        s.advance(false);
        assert_eq!(s.classify(&pose(1)), Disposition::Duplicate);
        assert_eq!(s.duplicates(), 2);
        assert_eq!(s.state(), WindowState { next: 2, sack: 0 });
    }

    #[test]
    fn frames_ahead_are_held_and_drained_in_order() {
        let mut s = ServerSession::new();
        s.restart(9);
        // 10 is lost; 11 and 13 arrive.
        for seq in [11u16, 13] {
            assert_eq!(s.classify(&pose(seq)), Disposition::Hold);
            assert!(s.hold(seq, &[seq as u8]));
        }
        assert_eq!(
            s.state(),
            WindowState {
                next: 10,
                sack: 0b101
            }
        );
        // Too far ahead, or a control request out of turn: dropped.
        assert_eq!(s.classify(&pose(10 + HELD as u16 + 1)), Disposition::Drop);
        let digest = RequestFrame {
            seq: 12,
            request: Request::Stats,
        };
        assert_eq!(s.classify(&digest), Disposition::Drop);
        // 10 arrives: apply it, then 11; 12 is missing.
        assert_eq!(s.classify(&pose(10)), Disposition::Apply);
        s.advance(false);
        assert_eq!(s.take_next(), Some(&[11u8][..]));
        s.advance(false);
        assert_eq!(s.take_next(), None);
        assert_eq!(
            s.state(),
            WindowState {
                next: 12,
                sack: 0b1
            }
        );
        assert_eq!(s.buffered(), 2);
    }

    #[test]
    fn the_window_survives_the_u16_wrap() {
        let mut s = ServerSession::new();
        s.restart(u16::MAX - 2);
        let ahead = [u16::MAX, 0, 1];
        for seq in ahead {
            assert_eq!(s.classify(&pose(seq)), Disposition::Hold);
            assert!(s.hold(seq, &[1]));
        }
        assert_eq!(s.classify(&pose(u16::MAX - 1)), Disposition::Apply);
        s.advance(false);
        let mut drained = 0;
        while s.take_next().is_some() {
            s.advance(false);
            drained += 1;
        }
        assert_eq!(drained, 3);
        assert_eq!(s.state().next, 2);
    }
}
