//! Exactly-once delivery over a lossy link: stop-and-wait with sequence numbers.
//!
//! The host has at most one request in flight. It numbers each new request with the next
//! wrapping `u16` and repeats the same number when it retransmits (after a timeout, a
//! negative acknowledgement or a corrupted answer). The coprocessor remembers the sequence
//! number of the last request it *applied* (here) and the encoded answer it gave (its own
//! buffer): a frame carrying that number again is a retry whose earlier answer was lost,
//! so it resends that answer and does not apply the request a second time. Because the host only moves on after an intact
//! answer, the coprocessor only ever sees the current number or the next one, so one
//! remembered number suffices and requests are applied strictly in order — which matters:
//! log-odds clamping makes fusion order-dependent.
//!
//! `Hello` is the exception: it is always applied (it only resets this filter and reports
//! the configuration) so that a restarted host, whose numbers start again anywhere, cannot
//! have its first request mistaken for a duplicate.

use super::messages::{Request, RequestFrame, Response, ResponseFrame};

/// What the coprocessor should do with an intact request frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Disposition {
    /// New request: apply it, answer, and record it with [`ServerSession::complete`].
    Apply,
    /// Retry of the last applied request: resend the answer given then, unchanged (the
    /// coprocessor keeps the encoded frame), and do not apply it again.
    Replay,
}

/// The coprocessor's side: the duplicate filter. It holds only the last applied sequence
/// number (the caller caches the encoded answer), so its `const` initial value is all
/// zero bits and a firmware `static` lands in `.bss`.
#[derive(Debug, Clone, Default)]
pub struct ServerSession {
    last: Option<u16>,
    duplicates: u32,
}

impl ServerSession {
    pub const fn new() -> Self {
        ServerSession {
            last: None,
            duplicates: 0,
        }
    }

    /// Retries answered from the cache so far.
    pub fn duplicates(&self) -> u32 {
        self.duplicates
    }

    /// Classifies an intact frame.
    pub fn classify(&mut self, frame: &RequestFrame) -> Disposition {
        if matches!(frame.request, Request::Hello { .. }) {
            return Disposition::Apply;
        }
        if self.last == Some(frame.seq) {
            self.duplicates = self.duplicates.saturating_add(1);
            Disposition::Replay
        } else {
            Disposition::Apply
        }
    }

    /// Records that request `seq` was applied and answered with `response`; returns the
    /// frame to send (and to keep for a replay).
    pub fn complete(&mut self, seq: u16, response: Response) -> ResponseFrame {
        self.last = Some(seq);
        ResponseFrame {
            ack: Some(seq),
            response,
        }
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
    use crate::wire::messages::*;

    #[test]
    fn retries_are_applied_once() {
        let mut s = ServerSession::new();
        let mut c = ClientSession::new(u16::MAX);
        let f = c.frame(Request::Stats);
        assert_eq!(s.classify(&f), Disposition::Apply);
        let r = s.complete(f.seq, Response::Ack);
        assert!(ClientSession::answers(&f, &r));
        assert_eq!(s.classify(&f), Disposition::Replay);
        assert_eq!(s.duplicates(), 1);
        let g = c.frame(Request::Stats);
        assert_eq!(g.seq, 0);
        assert_eq!(s.classify(&g), Disposition::Apply);
        let hello = RequestFrame {
            seq: 0,
            request: Request::Hello {
                version: PROTOCOL_VERSION,
                capabilities: 0,
            },
        };
        s.complete(0, Response::Ack);
        assert_eq!(s.classify(&hello), Disposition::Apply);
    }
}
