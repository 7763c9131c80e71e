//! The v2 cell coding (`core/src/wire/cells.rs`): the host's encoder and the coprocessor's
//! decoder.
//!
//! Two halves per input:
//! 1. **Round trip.** Arbitrary unique cells of a 128 × 128 window in row order, arbitrary
//!    codes, any chunk capacity: the encoder's chunks fit the capacity, the first opens
//!    the frame, and decoding them in order gives back exactly the cells and codes.
//! 2. **Arbitrary chunks** (start flags, counts, bits) fed in sequence to one decoder,
//!    mixed with the valid chunks of (1): no panic; every chunk is taken whole or refused
//!    whole (the cells handed out equal the count returned, or none on an error); every
//!    cell handed out lies inside the window.
use arbitrary::{Result, Unstructured};
use trackletmapper_core::wire::cells::max_cell_bits;
use trackletmapper_core::wire::{CellChunk, CellDecoder, CellEncoder, MAX_CHUNK_BYTES};

const W: usize = 128;

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn cells(u: &mut Unstructured<'_>) -> Result<Vec<(u16, u16, [u8; 4])>> {
    let mut out = Vec::new();
    let (mut x, mut y) = (u.int_in_range(0u16..=127)?, u.int_in_range(0u16..=127)?);
    for _ in 0..u.int_in_range(1..=400)? {
        if x > 127 || y > 127 {
            break;
        }
        out.push((x, y, u.arbitrary()?));
        match u.int_in_range(0u8..=7)? {
            0 => {
                y += u.int_in_range(1..=4)?;
                x = u.int_in_range(0..=127)?;
            }
            1 => x += u.int_in_range(2..=20)?,
            _ => x += 1,
        }
    }
    Ok(out)
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    // 1. Round trip.
    let frame = cells(u)?;
    let capacity = u.int_in_range(max_cell_bits(4).div_ceil(8)..=MAX_CHUNK_BYTES)?;
    let mut chunks = Vec::new();
    CellEncoder::<W, W, 4>::new()
        .encode_frame(&frame, capacity, |c| chunks.push(c))
        .expect("sorted, unique cells inside the window encode");
    assert!(chunks.iter().all(|c| c.bits.len() <= capacity));
    assert!(chunks.first().is_some_and(|c| c.start));
    assert!(chunks.iter().skip(1).all(|c| !c.start));
    let mut dec = CellDecoder::<W, W, 4>::new();
    let mut back = Vec::new();
    for c in &chunks {
        let n = dec
            .apply(c, |x, y, codes| back.push((x as u16, y as u16, *codes)))
            .expect("the encoder's chunks decode");
        assert_eq!(usize::from(n), usize::from(c.cells));
    }
    assert_eq!(back, frame, "round trip");

    // 2. Arbitrary chunks, interleaved with valid ones.
    let mut dec = CellDecoder::<W, W, 4>::new();
    for _ in 0..u.int_in_range(0..=12)? {
        let chunk = if u.ratio(1u8, 3u8)? && !chunks.is_empty() {
            chunks[u.choose_index(chunks.len())?].clone()
        } else {
            let mut bits = heapless::Vec::new();
            for _ in 0..u.int_in_range(0..=MAX_CHUNK_BYTES)? {
                let _ = bits.push(u.arbitrary()?);
            }
            CellChunk {
                start: u.arbitrary()?,
                cells: u.int_in_range(0..=600)?,
                bits,
            }
        };
        let mut handed = 0u16;
        match dec.apply(&chunk, |x, y, _| {
            assert!(x < W && y < W, "cell ({x}, {y}) outside the window");
            handed += 1;
        }) {
            Ok(n) => assert_eq!(n, handed, "cells handed out ≠ count"),
            Err(_) => assert_eq!(handed, 0, "a refused chunk fused cells"),
        }
    }
    Ok(())
}
