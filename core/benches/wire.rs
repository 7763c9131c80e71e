//! Frame encode / decode cost of the wire protocol, against postcard's own flavor stack
//! (`CrcModifier<Cobs<Slice>>`, byte-identical frames) and the `cobs` crate +
//! `postcard::from_bytes_crc32` for decoding, measured the same way.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use postcard::ser_flavors::{crc::CrcModifier, Cobs, Slice};
use std::hint::black_box;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::framing::CRC32;
use trackletmapper_core::wire::*;

fn batch() -> RequestFrame {
    let cells = (0..MAX_BATCH_CELLS as i32)
        .map(|i| CellObservation {
            cell: CellCoord::new(1000 + i, -2000 - 3 * i),
            probs: [200, 90, 17, 128],
        })
        .collect();
    RequestFrame {
        seq: 4242,
        request: Request::Observe(ObservationBatch { cells }),
    }
}

fn reference_encode(msg: &RequestFrame, buf: &mut [u8]) -> usize {
    let flavor = CrcModifier::new(Cobs::try_new(Slice::new(buf)).unwrap(), CRC32.digest());
    postcard::serialize_with_flavor(msg, flavor).unwrap().len()
}

fn bench(c: &mut Criterion) {
    let msg = batch();
    let mut ours = [0u8; MAX_FRAME];
    let n = encode_frame(&msg, &mut ours).unwrap();
    let mut theirs = [0u8; MAX_FRAME];
    let m = reference_encode(&msg, &mut theirs);
    assert_eq!(&ours[..n], &theirs[..m], "frames must be byte-identical");

    let mut g = c.benchmark_group("wire");
    g.throughput(Throughput::Bytes(n as u64));
    g.bench_function(
        format!("encode_frame observe x{MAX_BATCH_CELLS} ({n} B)"),
        |b| {
            let mut buf = [0u8; MAX_FRAME];
            b.iter(|| encode_frame(black_box(&msg), &mut buf).unwrap())
        },
    );
    g.bench_function("reference encode postcard CrcModifier<Cobs<Slice>>", |b| {
        let mut buf = [0u8; MAX_FRAME];
        b.iter(|| reference_encode(black_box(&msg), &mut buf))
    });
    g.bench_function("FrameDecoder byte-at-a-time + decode", |b| {
        let mut dec = FrameDecoder::<MAX_ENCODED>::new();
        b.iter(|| {
            let mut out = None;
            for &byte in black_box(&ours[..n]) {
                if let Ok(Some(f)) = dec.feed_message::<RequestFrame>(byte) {
                    out = Some(f);
                }
            }
            out.unwrap()
        })
    });
    g.bench_function(
        "reference decode cobs::decode_in_place + from_bytes_crc32",
        |b| {
            b.iter(|| {
                let mut buf = [0u8; MAX_FRAME];
                buf[..n - 1].copy_from_slice(black_box(&ours[..n - 1]));
                let k = cobs::decode_in_place(&mut buf[..n - 1]).unwrap();
                postcard::from_bytes_crc32::<RequestFrame>(&buf[..k], CRC32.digest()).unwrap()
            })
        },
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
