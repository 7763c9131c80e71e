//! Frames: `postcard(message) ‖ crc32_le(postcard(message))`, COBS-encoded, `0x00`-terminated.
//!
//! * **CRC-32** is CRC-32/ISO-HDLC (the zlib / Ethernet CRC, check value `0xCBF43926`) over
//!   the postcard bytes, appended little-endian.
//! * **COBS** (Cheshire & Baker 1999) removes every `0x00` from the frame so that `0x00`
//!   can delimit frames: a receiver that lost sync (dropped bytes, a flipped delimiter,
//!   garbage on the line) is back in sync at the next `0x00`.
//!
//! [`FrameDecoder`] is incremental: it takes bytes as they arrive and keeps at most `N`
//! encoded bytes of the current frame in a fixed array. At each delimiter it decodes the
//! COBS in place, checks the CRC and hands out the payload; a frame longer than `N` is
//! dropped (its bytes are skipped up to the next delimiter) and reported once as
//! [`FrameError::Oversize`]. Empty frames (two delimiters in a row, e.g. a duplicated
//! `0x00`) are skipped silently: the encoder never produces them.
//!
//! Every function here is total: any byte stream yields frames or typed errors, never a
//! panic, and no buffer grows beyond its const-generic size.

use crc::{Crc, CRC_32_ISO_HDLC};
use postcard::experimental::max_size::MaxSize;
use serde::{de::DeserializeOwned, Serialize};

use super::messages::{RequestFrame, ResponseFrame};

/// The frame CRC: CRC-32/ISO-HDLC (zlib), table-driven, the table in flash.
pub static CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Bytes of the CRC trailer.
pub const CRC_LEN: usize = 4;

/// Worst-case COBS-encoded length of `n` bytes (without the delimiter).
pub const fn cobs_max_len(n: usize) -> usize {
    n + n / 254 + 1
}

const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

/// Largest postcard payload of either direction.
pub const MAX_PAYLOAD: usize = max(
    RequestFrame::POSTCARD_MAX_SIZE,
    ResponseFrame::POSTCARD_MAX_SIZE,
);
/// Largest payload + CRC.
pub const MAX_RAW: usize = MAX_PAYLOAD + CRC_LEN;
/// Largest COBS-encoded frame, without the delimiter: the decoder buffer size.
pub const MAX_ENCODED: usize = cobs_max_len(MAX_RAW);
/// Largest frame on the wire, delimiter included: the encoder buffer size.
pub const MAX_FRAME: usize = MAX_ENCODED + 1;

// The largest frame is a full cell chunk. The host sizes its chunks to the link (at 1.5 %
// byte errors a frame of N bytes survives with probability ≈ 0.985^N, so a noisy link
// gets short chunks); this bounds the buffers both ends keep. Checked at compile time.
const _: () = assert!(MAX_FRAME <= 300, "a wire frame may exceed 300 bytes");

/// Typed failures of framing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// The frame exceeded the decoder's buffer and was dropped.
    Oversize,
    /// The bytes between two delimiters are not valid COBS (or shorter than a CRC).
    BadFraming,
    /// The CRC did not match.
    BadCrc,
    /// The CRC matched but postcard could not decode the payload as the expected type.
    Undecodable,
    /// The output buffer is too small for the encoded frame.
    BufferTooSmall,
    /// postcard could not serialise the message (cannot happen for our types when the
    /// buffer is `MAX_FRAME` long).
    Encode,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = match self {
            FrameError::Oversize => "frame longer than the decoder buffer",
            FrameError::BadFraming => "invalid COBS framing",
            FrameError::BadCrc => "CRC-32 mismatch",
            FrameError::Undecodable => "payload does not decode as the expected message",
            FrameError::BufferTooSmall => "output buffer too small for the frame",
            FrameError::Encode => "message could not be serialised",
        };
        f.write_str(s)
    }
}

impl core::error::Error for FrameError {}

/// COBS-encodes `src` into `dst` (no delimiter). Returns the encoded length.
pub fn cobs_encode(src: &[u8], dst: &mut [u8]) -> Result<usize, FrameError> {
    // `code_at` is the index of the pending code byte; `code` counts the bytes it covers + 1.
    let mut code_at = 0usize;
    let mut out = 1usize;
    let mut code: u8 = 1;
    if dst.is_empty() {
        return Err(FrameError::BufferTooSmall);
    }
    let last = src.len().saturating_sub(1);
    for (i, &b) in src.iter().enumerate() {
        if b == 0 {
            *dst.get_mut(code_at).ok_or(FrameError::BufferTooSmall)? = code;
            code_at = out;
            out = out.checked_add(1).ok_or(FrameError::BufferTooSmall)?;
            code = 1;
        } else {
            *dst.get_mut(out).ok_or(FrameError::BufferTooSmall)? = b;
            out = out.checked_add(1).ok_or(FrameError::BufferTooSmall)?;
            code = code.wrapping_add(1);
            // A full block (254 data bytes) ends without an implied zero; open the next
            // block only if more input follows (canonical COBS).
            if code == 0xFF && i < last {
                *dst.get_mut(code_at).ok_or(FrameError::BufferTooSmall)? = code;
                code_at = out;
                out = out.checked_add(1).ok_or(FrameError::BufferTooSmall)?;
                code = 1;
            }
        }
    }
    *dst.get_mut(code_at).ok_or(FrameError::BufferTooSmall)? = code;
    Ok(out)
}

/// Decodes COBS in place (the encoded bytes, no delimiter). Returns the decoded length.
pub fn cobs_decode_in_place(buf: &mut [u8]) -> Result<usize, FrameError> {
    let len = buf.len();
    let mut read = 0usize;
    let mut write = 0usize;
    while read < len {
        let code = *buf.get(read).ok_or(FrameError::BadFraming)?;
        if code == 0 {
            return Err(FrameError::BadFraming);
        }
        read += 1;
        let run = usize::from(code) - 1;
        let end = read.checked_add(run).ok_or(FrameError::BadFraming)?;
        if end > len {
            return Err(FrameError::BadFraming);
        }
        for i in read..end {
            let b = *buf.get(i).ok_or(FrameError::BadFraming)?;
            if b == 0 {
                return Err(FrameError::BadFraming);
            }
            *buf.get_mut(write).ok_or(FrameError::BadFraming)? = b;
            write += 1;
        }
        read = end;
        if code != 0xFF && read < len {
            *buf.get_mut(write).ok_or(FrameError::BadFraming)? = 0;
            write += 1;
        }
    }
    Ok(write)
}

/// Encodes `msg` as one complete frame (delimiter included) into `out`; returns its length.
pub fn encode_frame<T: Serialize>(msg: &T, out: &mut [u8]) -> Result<usize, FrameError> {
    let mut raw = [0u8; MAX_RAW];
    let body_len = match postcard::to_slice(msg, &mut raw) {
        Ok(used) => used.len(),
        Err(postcard::Error::SerializeBufferFull) => return Err(FrameError::BufferTooSmall),
        Err(_) => return Err(FrameError::Encode),
    };
    let body = raw.get(..body_len).ok_or(FrameError::Encode)?;
    let crc = CRC32.checksum(body).to_le_bytes();
    let end = body_len.checked_add(CRC_LEN).ok_or(FrameError::Encode)?;
    raw.get_mut(body_len..end)
        .ok_or(FrameError::BufferTooSmall)?
        .copy_from_slice(&crc);
    let src = raw.get(..end).ok_or(FrameError::Encode)?;
    let n = cobs_encode(src, out)?;
    *out.get_mut(n).ok_or(FrameError::BufferTooSmall)? = 0;
    Ok(n + 1)
}

/// Checks the CRC of a COBS-decoded frame and returns the postcard payload.
pub fn check_crc(raw: &[u8]) -> Result<&[u8], FrameError> {
    let body_len = raw
        .len()
        .checked_sub(CRC_LEN)
        .ok_or(FrameError::BadFraming)?;
    let (body, tail) = raw
        .split_at_checked(body_len)
        .ok_or(FrameError::BadFraming)?;
    let mut crc = [0u8; CRC_LEN];
    crc.copy_from_slice(tail.get(..CRC_LEN).ok_or(FrameError::BadFraming)?);
    if CRC32.checksum(body) != u32::from_le_bytes(crc) {
        return Err(FrameError::BadCrc);
    }
    Ok(body)
}

/// Decodes one complete frame given as its encoded bytes (delimiter optional) in a
/// scratch copy. Convenient for tests and one-shot use; streams use [`FrameDecoder`].
pub fn decode_frame<T: DeserializeOwned>(encoded: &[u8]) -> Result<T, FrameError> {
    let encoded = match encoded.split_last() {
        Some((0, rest)) => rest,
        _ => encoded,
    };
    let mut buf = [0u8; MAX_ENCODED];
    let dst = buf.get_mut(..encoded.len()).ok_or(FrameError::Oversize)?;
    dst.copy_from_slice(encoded);
    let n = cobs_decode_in_place(dst)?;
    let raw = dst.get(..n).ok_or(FrameError::BadFraming)?;
    let body = check_crc(raw)?;
    postcard::from_bytes(body).map_err(|_| FrameError::Undecodable)
}

/// Decodes a frame's payload (the postcard bytes [`FrameDecoder::feed`] hands out).
pub fn decode_payload<T: DeserializeOwned>(payload: &[u8]) -> Result<T, FrameError> {
    postcard::from_bytes(payload).map_err(|_| FrameError::Undecodable)
}

/// Incremental frame decoder over a fixed `N`-byte buffer.
#[derive(Clone)]
pub struct FrameDecoder<const N: usize> {
    buf: [u8; N],
    len: usize,
    overflow: bool,
}

impl<const N: usize> Default for FrameDecoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameDecoder<N> {
    pub const fn new() -> Self {
        FrameDecoder {
            buf: [0; N],
            len: 0,
            overflow: false,
        }
    }

    /// Bytes of the current (unfinished) frame held so far.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops any partial frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Feeds one byte. Returns `Ok(Some(payload))` when a delimiter completes an intact
    /// frame (the postcard bytes, CRC stripped), `Ok(None)` while a frame is in progress
    /// (or for an empty frame), and `Err` when a delimiter completes a bad frame.
    pub fn feed(&mut self, byte: u8) -> Result<Option<&[u8]>, FrameError> {
        if byte != 0 {
            if self.overflow {
                return Ok(None);
            }
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => {
                    self.overflow = true;
                    self.len = 0;
                }
            }
            return Ok(None);
        }
        // Delimiter: finish the frame, whatever it was.
        let len = core::mem::replace(&mut self.len, 0);
        if core::mem::replace(&mut self.overflow, false) {
            return Err(FrameError::Oversize);
        }
        if len == 0 {
            return Ok(None);
        }
        let frame = self.buf.get_mut(..len).ok_or(FrameError::Oversize)?;
        let n = cobs_decode_in_place(frame)?;
        let raw = frame.get(..n).ok_or(FrameError::BadFraming)?;
        check_crc(raw).map(Some)
    }

    /// Feeds one byte and decodes a completed frame as `T`.
    pub fn feed_message<T: DeserializeOwned>(&mut self, byte: u8) -> Result<Option<T>, FrameError> {
        match self.feed(byte)? {
            None => Ok(None),
            Some(payload) => decode_payload(payload).map(Some),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    extern crate std;
    use super::*;
    use crate::wire::messages::*;
    use std::{vec, vec::Vec};

    fn cobs_round_trip(data: &[u8]) {
        let mut enc = [0u8; 1200];
        let n = cobs_encode(data, &mut enc).unwrap();
        assert!(n <= cobs_max_len(data.len()));
        assert!(!enc[..n].contains(&0));
        let mut dec = enc;
        let m = cobs_decode_in_place(&mut dec[..n]).unwrap();
        assert_eq!(&dec[..m], data);
    }

    #[test]
    fn cobs_known_vectors() {
        // Wikipedia's COBS examples.
        let cases: &[(&[u8], &[u8])] = &[
            (&[0x00], &[0x01, 0x01]),
            (&[0x00, 0x00], &[0x01, 0x01, 0x01]),
            (&[0x00, 0x11, 0x00], &[0x01, 0x02, 0x11, 0x01]),
            (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]),
            (&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]),
            (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]),
        ];
        for (src, want) in cases {
            let mut out = [0u8; 16];
            let n = cobs_encode(src, &mut out).unwrap();
            assert_eq!(&out[..n], *want, "encode {src:02x?}");
            cobs_round_trip(src);
        }
        let mut out = [0u8; 300];
        let run: Vec<u8> = (1..=254u8).collect();
        let n = cobs_encode(&run, &mut out).unwrap();
        assert_eq!(n, 255);
        assert_eq!(out[0], 0xFF);
        let long: Vec<u8> = (1..=255u8).collect();
        cobs_round_trip(&long);
        let mut long0 = long.clone();
        long0.insert(0, 0);
        cobs_round_trip(&long0);
        cobs_round_trip(&[]);
        cobs_round_trip(&[1u8; 254]);
        cobs_round_trip(&[1u8; 508]);
    }

    #[test]
    fn message_round_trip() {
        let msg = RequestFrame {
            seq: 7,
            request: Request::Plan {
                start: Some(CellCoord::new(-3, 0)),
                goal: CellCoord::new(1000, -1000),
            },
        };
        let mut f = [0u8; MAX_FRAME];
        let n = encode_frame(&msg, &mut f).unwrap();
        assert_eq!(f[n - 1], 0);
        assert!(!f[..n - 1].contains(&0));
        let back: RequestFrame = decode_frame(&f[..n]).unwrap();
        assert_eq!(back, msg);
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(CRC32.checksum(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn decoder_resyncs_after_garbage() {
        let msg = ResponseFrame {
            ack: Some(3),
            response: Response::Ack,
        };
        let mut f = [0u8; MAX_FRAME];
        let n = encode_frame(&msg, &mut f).unwrap();
        let mut dec = FrameDecoder::<MAX_ENCODED>::new();
        let mut stream: Vec<u8> = vec![1, 2, 3, 0];
        stream.extend_from_slice(&f[..n]);
        stream.extend_from_slice(&[0xFF; 300]);
        stream.push(0);
        stream.extend_from_slice(&f[..n]);
        let mut got = Vec::new();
        let mut errs = Vec::new();
        for b in stream {
            match dec.feed_message::<ResponseFrame>(b) {
                Ok(Some(m)) => got.push(m),
                Ok(None) => {}
                Err(e) => errs.push(e),
            }
        }
        assert_eq!(got, vec![msg.clone(), msg]);
        assert_eq!(errs.len(), 2);
        assert_eq!(errs[1], FrameError::Oversize);
    }

    #[test]
    fn every_single_bit_flip_is_detected() {
        let msg = RequestFrame {
            seq: 0xBEEF,
            request: Request::Pose {
                cell: CellCoord::new(12, -7),
                yaw_mrad: -1234,
            },
        };
        let mut f = [0u8; MAX_FRAME];
        let n = encode_frame(&msg, &mut f).unwrap();
        for i in 0..n - 1 {
            for bit in 0..8 {
                let mut g = f;
                g[i] ^= 1 << bit;
                let mut dec = FrameDecoder::<MAX_ENCODED>::new();
                let mut ok = Vec::new();
                for &b in &g[..n] {
                    if let Ok(Some(m)) = dec.feed_message::<RequestFrame>(b) {
                        ok.push(m);
                    }
                }
                assert!(ok.is_empty(), "flip {i}:{bit} went undetected");
            }
        }
    }
}
