//! The frame layer: `cobs_encode` / `cobs_decode_in_place`, `check_crc` and the incremental
//! `FrameDecoder` on arbitrary byte streams.
//!
//! Properties: COBS round-trips any payload, never emits `0x00`, stays within
//! `cobs_max_len`; the decoder's result at every delimiter equals an independent reference
//! (split at `0x00`; empty → nothing; longer than the buffer → `Oversize`; else reference
//! COBS decode + CRC-32/ISO-HDLC check); it never yields anything between delimiters; and
//! after arbitrary garbage and one delimiter, a valid frame is decoded intact
//! (resynchronisation).
use arbitrary::{Result, Unstructured};
use crc::{Crc, CRC_32_ISO_HDLC};
use trackletmapper_core::wire::framing::{cobs_decode_in_place, cobs_encode, cobs_max_len};
use trackletmapper_core::wire::{
    encode_frame, FrameDecoder, FrameError, RequestFrame, MAX_ENCODED, MAX_FRAME,
};

use crate::gen::request_frame;

const REF_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Reference COBS decoder (allocating, straightforward).
pub fn reference_cobs_decode(enc: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < enc.len() {
        let code = enc[i] as usize;
        if code == 0 || i + code > enc.len() {
            return None;
        }
        let block = &enc[i + 1..i + code];
        if block.contains(&0) {
            return None;
        }
        out.extend_from_slice(block);
        i += code;
        if code != 0xFF && i < enc.len() {
            out.push(0);
        }
    }
    Some(out)
}

/// What the decoder must say about one delimited chunk (`None` = nothing).
fn reference_frame(chunk: &[u8], cap: usize) -> Option<core::result::Result<Vec<u8>, FrameError>> {
    if chunk.is_empty() {
        return None;
    }
    if chunk.len() > cap {
        return Some(Err(FrameError::Oversize));
    }
    let Some(raw) = reference_cobs_decode(chunk) else {
        return Some(Err(FrameError::BadFraming));
    };
    if raw.len() < 4 {
        return Some(Err(FrameError::BadFraming));
    }
    let (body, crc) = raw.split_at(raw.len() - 4);
    if REF_CRC.checksum(body).to_le_bytes() != crc {
        return Some(Err(FrameError::BadCrc));
    }
    Some(Ok(body.to_vec()))
}

fn stream<const N: usize>(data: &[u8]) {
    let mut dec: FrameDecoder<N> = FrameDecoder::new();
    let mut chunk: Vec<u8> = Vec::new();
    for &b in data {
        let got = dec.feed(b).map(|o| o.map(<[u8]>::to_vec));
        if b != 0 {
            chunk.push(b);
            assert_eq!(
                got,
                Ok(None),
                "decoder produced something between delimiters"
            );
            continue;
        }
        let want = reference_frame(&chunk, N);
        chunk.clear();
        match (got, want) {
            (Ok(None), None) => {}
            (Ok(Some(p)), Some(Ok(q))) => assert_eq!(p, q),
            (Err(e), Some(Err(f))) => assert_eq!(e, f),
            (g, w) => panic!("decoder said {g:?}, reference {w:?}"),
        }
    }
    assert_eq!(
        dec.pending(),
        chunk.len().min(N) * usize::from(chunk.len() <= N)
    );
}

pub fn check(data: &[u8]) {
    // COBS on the raw input as a payload.
    let cap = cobs_max_len(data.len());
    let mut enc = vec![0u8; cap + 8];
    let n = cobs_encode(data, &mut enc).expect("cobs_max_len is enough");
    assert!(n <= cap, "COBS output {n} > bound {cap}");
    assert!(!enc[..n].contains(&0), "COBS emitted 0x00");
    assert!(
        enc[n..].iter().all(|&b| b == 0),
        "COBS wrote past its length"
    );
    assert_eq!(reference_cobs_decode(&enc[..n]).as_deref(), Some(data));
    let mut dec = enc[..n].to_vec();
    let m = cobs_decode_in_place(&mut dec).expect("own encoding decodes");
    assert_eq!(&dec[..m], data);
    if n > 0 {
        assert!(
            cobs_encode(data, &mut vec![0u8; n - 1]).is_err(),
            "short buffer accepted"
        );
    }
    // In-place decode of arbitrary bytes agrees with the reference.
    let mut raw = data.to_vec();
    match (cobs_decode_in_place(&mut raw), reference_cobs_decode(data)) {
        (Ok(k), Some(r)) => assert_eq!(&raw[..k], &r[..]),
        (Err(_), None) => {}
        (a, b) => panic!("cobs_decode_in_place {a:?} vs reference {b:?}"),
    }

    // The raw input as a byte stream, into decoders of several sizes.
    stream::<1>(data);
    stream::<16>(data);
    stream::<MAX_ENCODED>(data);

    let _ = resync(&mut Unstructured::new(data));
}

fn resync(u: &mut Unstructured<'_>) -> Result<()> {
    let frame = request_frame(u)?;
    let garbage_len = u.int_in_range(0usize..=600)?;
    let garbage = u.bytes(garbage_len.min(u.len()))?;
    let mut out = [0u8; MAX_FRAME];
    let n = encode_frame(&frame, &mut out).expect("fits");
    let mut dec: FrameDecoder<MAX_ENCODED> = FrameDecoder::new();
    for &b in garbage.iter().chain(core::iter::once(&0u8)) {
        let _ = dec.feed_message::<RequestFrame>(b);
    }
    let mut got = None;
    for &b in &out[..n] {
        if let Some(f) = dec
            .feed_message::<RequestFrame>(b)
            .expect("valid frame after resync")
        {
            got = Some(f);
        }
    }
    assert_eq!(got, Some(frame), "frame lost after garbage + delimiter");
    Ok(())
}
