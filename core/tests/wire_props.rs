//! Property tests of the wire framing on stable: arbitrary byte streams never panic the
//! decoder or grow its buffer, every message round-trips, and a frame is recovered
//! after any garbage once a delimiter passes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::framing::{cobs_decode_in_place, cobs_encode, cobs_max_len};
use trackletmapper_core::wire::*;

fn cell() -> impl Strategy<Value = CellCoord> {
    (any::<i32>(), any::<i32>()).prop_map(|(x, y)| CellCoord::new(x, y))
}

fn request() -> impl Strategy<Value = Request> {
    let obs = (cell(), any::<[u8; 4]>()).prop_map(|(cell, probs)| CellObservation { cell, probs });
    prop_oneof![
        (any::<u16>(), any::<u32>()).prop_map(|(version, capabilities)| Request::Hello {
            version,
            capabilities
        }),
        cell().prop_map(|origin| Request::SetOrigin { origin }),
        (cell(), any::<i16>()).prop_map(|(cell, yaw_mrad)| Request::Pose { cell, yaw_mrad }),
        proptest::collection::vec(obs, 0..=MAX_BATCH_CELLS).prop_map(|v| {
            Request::Observe(ObservationBatch {
                cells: v.into_iter().collect(),
            })
        }),
        (proptest::option::of(cell()), cell())
            .prop_map(|(start, goal)| Request::Plan { start, goal }),
        (any::<u16>(), any::<u16>())
            .prop_map(|(plan_id, offset)| Request::PathChunk { plan_id, offset }),
        (any::<i32>(), any::<i32>(), any::<u8>(), any::<u8>())
            .prop_map(|(x0, y0, w, h)| Request::Tile(TileRequest { x0, y0, w, h })),
        (any::<i32>(), any::<i32>(), any::<u16>(), any::<u16>())
            .prop_map(|(x0, y0, w, h)| Request::Digest(Region { x0, y0, w, h })),
        Just(Request::Stats),
        Just(Request::Reset),
        Just(Request::Diagnostics),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn decoder_survives_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let mut dec = FrameDecoder::<MAX_ENCODED>::new();
        for b in bytes {
            let r = dec.feed_message::<RequestFrame>(b);
            prop_assert!(dec.pending() <= MAX_ENCODED);
            if b != 0 {
                prop_assert!(matches!(r, Ok(None)));
            }
        }
    }

    #[test]
    fn request_frames_round_trip_after_garbage(
        seq in any::<u16>(),
        req in request(),
        garbage in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let frame = RequestFrame { seq, request: req };
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(&frame, &mut buf).unwrap();
        prop_assert!(n <= MAX_FRAME);
        prop_assert_eq!(buf[n - 1], 0);
        prop_assert!(!buf[..n - 1].contains(&0));
        let back: RequestFrame = decode_frame(&buf[..n]).unwrap();
        prop_assert_eq!(&back, &frame);
        // Garbage, a delimiter, then the frame: the frame comes out intact.
        let mut dec = FrameDecoder::<MAX_ENCODED>::new();
        let mut got = Vec::new();
        for &b in garbage.iter().chain(core::iter::once(&0u8)).chain(buf[..n].iter()) {
            if let Ok(Some(m)) = dec.feed_message::<RequestFrame>(b) {
                got.push(m);
            }
        }
        prop_assert_eq!(got.last(), Some(&frame));
    }

    /// Outside reference: our frames are byte-identical to postcard's own flavor stack
    /// `CrcModifier<Cobs<Slice>>` (postcard → CRC-32 → COBS + 0x00), and postcard's
    /// `cobs` crate + `from_bytes_crc32` decode them.
    #[test]
    fn frames_equal_postcard_flavor_stack(seq in any::<u16>(), req in request()) {
        use postcard::ser_flavors::{crc::CrcModifier, Cobs, Slice};
        use trackletmapper_core::wire::framing::CRC32;
        let frame = RequestFrame { seq, request: req };
        let mut ours = [0u8; MAX_FRAME];
        let n = encode_frame(&frame, &mut ours).unwrap();
        let mut theirs = [0u8; MAX_FRAME + 8];
        let flavor = CrcModifier::new(Cobs::try_new(Slice::new(&mut theirs)).unwrap(), CRC32.digest());
        let t = postcard::serialize_with_flavor(&frame, flavor).unwrap();
        prop_assert_eq!(&ours[..n], &t[..]);
        let mut buf = ours;
        let k = cobs::decode_in_place(&mut buf[..n - 1]).unwrap();
        let back: RequestFrame = postcard::from_bytes_crc32(&buf[..k], CRC32.digest()).unwrap();
        prop_assert_eq!(back, frame);
    }

    #[test]
    fn cobs_round_trips(data in proptest::collection::vec(any::<u8>(), 0..700)) {
        let mut enc = vec![0u8; cobs_max_len(data.len())];
        let n = cobs_encode(&data, &mut enc).unwrap();
        prop_assert!(!enc[..n].contains(&0));
        let m = cobs_decode_in_place(&mut enc[..n]).unwrap();
        prop_assert_eq!(&enc[..m], &data[..]);
    }

    #[test]
    fn corrupted_frames_are_never_accepted(
        req in request(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..4),
    ) {
        let frame = RequestFrame { seq: 9, request: req };
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(&frame, &mut buf).unwrap();
        let mut bad = buf[..n].to_vec();
        for (i, x) in flips {
            let i = i.index(n - 1);
            bad[i] ^= x;
        }
        let mut dec = FrameDecoder::<MAX_ENCODED>::new();
        for b in bad {
            if let Ok(Some(m)) = dec.feed_message::<RequestFrame>(b) {
                // CRC-32 catches every ≤ 3-byte corruption of these short frames; a
                // corruption that only cancels out would leave the frame unchanged.
                prop_assert_eq!(&m, &frame);
            }
        }
    }
}

mod cell_coding {
    use proptest::prelude::*;
    use trackletmapper_core::wire::cells::{max_cell_bits, CellDecoder, CellEncoder};
    use trackletmapper_core::wire::MAX_CHUNK_BYTES;

    /// A frame: unique cells of a 128 × 128 window in row order, with values either smooth
    /// (a class ramp, as a segmentation gives) or arbitrary.
    fn frame() -> impl Strategy<Value = Vec<(u16, u16, [u8; 4])>> {
        (
            proptest::collection::btree_set((0u16..128, 0u16..128), 1..600),
            any::<bool>(),
            any::<[u8; 4]>(),
            proptest::collection::vec(any::<[u8; 4]>(), 600),
        )
            .prop_map(|(cells, smooth, base, noise)| {
                let mut v: Vec<(u16, u16, [u8; 4])> =
                    cells.into_iter().map(|(y, x)| (x, y, [0u8; 4])).collect();
                for (i, c) in v.iter_mut().enumerate() {
                    c.2 = if smooth {
                        let r = (c.0 / 8 + c.1 / 8) as u8;
                        [
                            base[0].wrapping_add(r),
                            base[1],
                            base[2].wrapping_sub(r),
                            base[3],
                        ]
                    } else {
                        noise[i]
                    };
                }
                v
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Any frame, cut into chunks of any size, decodes to itself, in order.
        #[test]
        fn frames_round_trip(cells in frame(), capacity in max_cell_bits(4).div_ceil(8)..=MAX_CHUNK_BYTES) {
            let mut chunks = Vec::new();
            CellEncoder::<128, 128, 4>::new()
                .encode_frame(&cells, capacity, |c| chunks.push(c))
                .unwrap();
            let mut dec = CellDecoder::<128, 128, 4>::new();
            let mut got = Vec::new();
            for c in &chunks {
                prop_assert!(c.bits.len() <= capacity);
                dec.apply(c, |x, y, codes| got.push((x as u16, y as u16, *codes))).unwrap();
            }
            prop_assert_eq!(got, cells);
        }

        /// Any bytes: the decoder either takes the chunk whole or refuses it, never panics.
        #[test]
        fn arbitrary_chunks_are_taken_whole_or_refused(
            start in any::<bool>(),
            count in 0u16..400,
            bits in proptest::collection::vec(any::<u8>(), 0..MAX_CHUNK_BYTES),
        ) {
            let chunk = trackletmapper_core::wire::CellChunk {
                start,
                cells: count,
                bits: bits.into_iter().collect(),
            };
            let mut dec = CellDecoder::<128, 128, 4>::new();
            let mut n = 0u16;
            match dec.apply(&chunk, |x, y, _| {
                assert!(x < 128 && y < 128);
                n += 1;
            }) {
                Ok(k) => prop_assert_eq!(k, n),
                Err(_) => prop_assert_eq!(n, 0),
            }
        }
    }
}
