//! Message decoding: arbitrary bytes as postcard `RequestFrame` / `ResponseFrame` bodies and
//! as whole wire frames (`wire::decode_frame`), plus structured messages of every variant.
//!
//! Properties: decoding never panics; whatever decodes re-encodes (postcard and frame) and
//! decodes back to the same message, and re-encoding *that* gives the same bytes
//! (decode∘encode round trip compared on bytes); every structured message round-trips
//! through `encode_frame`/`decode_frame` and the incremental `FrameDecoder`, fits
//! `MAX_FRAME`, and its frame holds no `0x00` but the final delimiter.
use arbitrary::{Result, Unstructured};
use serde::{de::DeserializeOwned, Serialize};
use trackletmapper_core::wire::{
    decode_frame, encode_frame, FrameDecoder, RequestFrame, ResponseFrame, MAX_ENCODED, MAX_FRAME,
    MAX_PAYLOAD,
};

use crate::gen::{request_frame, response_frame};

/// Body bytes → message → bytes → message → bytes: the two encodings must agree.
fn postcard_round_trip<T>(body: &[u8])
where
    T: Serialize + DeserializeOwned + PartialEq + core::fmt::Debug,
{
    let Ok(m) = postcard::from_bytes::<T>(body) else {
        return;
    };
    let mut b1 = [0u8; MAX_PAYLOAD];
    let e1 = postcard::to_slice(&m, &mut b1)
        .expect("a decoded message fits MAX_PAYLOAD")
        .to_vec();
    let m2: T = postcard::from_bytes(&e1).expect("re-encoded message decodes");
    assert_eq!(m2, m);
    let mut b2 = [0u8; MAX_PAYLOAD];
    let e2 = postcard::to_slice(&m2, &mut b2).expect("fits").to_vec();
    assert_eq!(e1, e2, "re-encoding is not stable");
}

/// A message's frame: decodes back to the message and re-encodes to the same bytes.
pub fn frame_round_trip<T>(m: &T) -> Vec<u8>
where
    T: Serialize + DeserializeOwned + PartialEq + core::fmt::Debug,
{
    let mut buf = [0u8; MAX_FRAME];
    let n = encode_frame(m, &mut buf).expect("every message fits MAX_FRAME");
    let f = buf[..n].to_vec();
    assert!(n <= MAX_FRAME && f.last() == Some(&0));
    assert!(!f[..n - 1].contains(&0), "0x00 inside a frame");
    let back: T = decode_frame(&f).expect("own frame decodes");
    assert_eq!(&back, m);
    let mut buf2 = [0u8; MAX_FRAME];
    let n2 = encode_frame(&back, &mut buf2).expect("fits");
    assert_eq!(&buf2[..n2], &f[..], "frame re-encoding differs");
    // The incremental decoder yields the same message at the delimiter, and only there.
    let mut dec: FrameDecoder<MAX_ENCODED> = FrameDecoder::new();
    for (i, &b) in f.iter().enumerate() {
        let r = dec
            .feed_message::<T>(b)
            .expect("own frame decodes incrementally");
        if i + 1 < f.len() {
            assert!(r.is_none());
        } else {
            assert_eq!(r.as_ref(), Some(m));
        }
    }
    // A one-byte-short output buffer is an error, never a partial write past the end.
    let mut short = vec![0u8; n - 1];
    assert!(encode_frame(m, &mut short).is_err());
    f
}

fn frame_bytes_round_trip<T>(data: &[u8])
where
    T: Serialize + DeserializeOwned + PartialEq + core::fmt::Debug,
{
    if let Ok(m) = decode_frame::<T>(data) {
        frame_round_trip(&m);
    }
}

pub fn check(data: &[u8]) {
    postcard_round_trip::<RequestFrame>(data);
    postcard_round_trip::<ResponseFrame>(data);
    frame_bytes_round_trip::<RequestFrame>(data);
    frame_bytes_round_trip::<ResponseFrame>(data);
    let _ = structured(&mut Unstructured::new(data));
}

fn structured(u: &mut Unstructured<'_>) -> Result<()> {
    let req = request_frame(u)?;
    frame_round_trip(&req);
    let resp = response_frame(u)?;
    frame_round_trip(&resp);
    Ok(())
}
