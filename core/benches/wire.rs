//! Frame encode / decode cost of the wire protocol, against postcard's own flavor stack
//! (`CrcModifier<Cobs<Slice>>`, byte-identical frames) and the `cobs` crate +
//! `postcard::from_bytes_crc32` for decoding, measured the same way; and the v2 cell
//! coding of one camera frame against v1's (the same cells as 6-cell `Observe` frames),
//! per frame, coding and framing both.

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

/// A camera frame's footprint: a 60-row trapezoid of cells inside the 128 × 128 window
/// (1,440 cells, about the default world's 1,373), evidence varying smoothly with a little
/// noise, as a segmentation gives.
fn frame_cells() -> Vec<(u16, u16, [u8; 4])> {
    let mut noise = trackletmapper_core::testkit::SplitMix64::new(7);
    let mut cells = Vec::new();
    for y in 30u16..90 {
        let half = 4 + (y - 30) / 3;
        for x in 64 - half..64 + half {
            let road = (x as i32 - 64).unsigned_abs() < 6;
            let jitter = (noise.next_u64() % 9) as u8;
            let (hi, lo) = (200 + jitter, 40 + jitter);
            let codes = if road {
                [lo, hi, lo, lo]
            } else {
                [lo, lo, hi, lo]
            };
            cells.push((x, y, codes));
        }
    }
    cells
}

fn v1_frames(cells: &[(u16, u16, [u8; 4])]) -> Vec<Vec<u8>> {
    cells
        .chunks(MAX_BATCH_CELLS)
        .enumerate()
        .map(|(i, batch)| {
            let msg = RequestFrame {
                seq: i as u16,
                request: Request::Observe(ObservationBatch {
                    cells: batch
                        .iter()
                        .map(|&(x, y, probs)| CellObservation {
                            cell: CellCoord::new(1000 + i32::from(x), -2000 + i32::from(y)),
                            probs,
                        })
                        .collect(),
                }),
            };
            let mut buf = [0u8; MAX_FRAME];
            let n = encode_frame(&msg, &mut buf).unwrap();
            buf[..n].to_vec()
        })
        .collect()
}

fn v2_frames(cells: &[(u16, u16, [u8; 4])]) -> Vec<Vec<u8>> {
    let mut frames = Vec::new();
    let mut seq = 0u16;
    CellEncoder::<128, 128, 4>::new()
        .encode_frame(cells, MAX_CHUNK_BYTES, |chunk| {
            let msg = RequestFrame {
                seq,
                request: Request::Cells(chunk),
            };
            seq += 1;
            let mut buf = [0u8; MAX_FRAME];
            let n = encode_frame(&msg, &mut buf).unwrap();
            frames.push(buf[..n].to_vec());
        })
        .unwrap();
    frames
}

fn bench_cells(c: &mut Criterion) {
    let cells = frame_cells();
    let v1 = v1_frames(&cells);
    let v2 = v2_frames(&cells);
    let bytes = |f: &[Vec<u8>]| f.iter().map(Vec::len).sum::<usize>();
    let mut g = c.benchmark_group("wire_cells");
    g.throughput(Throughput::Elements(cells.len() as u64));
    g.bench_function(
        format!(
            "v1 encode: {} cells as {} Observe frames ({} B)",
            cells.len(),
            v1.len(),
            bytes(&v1)
        ),
        |b| b.iter(|| v1_frames(black_box(&cells))),
    );
    g.bench_function(
        format!("v2 encode: as {} Cells frames ({} B)", v2.len(), bytes(&v2)),
        |b| b.iter(|| v2_frames(black_box(&cells))),
    );
    g.bench_function("v1 decode: frames → cells", |b| {
        b.iter(|| {
            let mut n = 0;
            for f in black_box(&v1) {
                if let Request::Observe(batch) = decode_frame::<RequestFrame>(f).unwrap().request {
                    n += batch.cells.len();
                }
            }
            n
        })
    });
    g.bench_function("v2 decode: frames → cells", |b| {
        b.iter(|| {
            let mut dec = CellDecoder::<128, 128, 4>::new();
            let mut n = 0;
            for f in black_box(&v2) {
                if let Request::Cells(chunk) = decode_frame::<RequestFrame>(f).unwrap().request {
                    dec.apply(&chunk, |_, _, _| n += 1).unwrap();
                }
            }
            n
        })
    });
    g.finish();
}

criterion_group!(benches, bench, bench_cells);
criterion_main!(benches);
