//! Version compatibility of the wire protocol: a host or a coprocessor of protocol v1 meets
//! one of v2. The v1 frames below are the exact bytes of the v1 code (commit eadd791):
//! its host's hello, and its board's refusal of a v2 hello, captured from
//! `trackletmapper-board` of that commit. v2 keeps `Request::Hello`, `Response::Error`
//! and `WireError::VersionMismatch` at their v1 positions, so both sides read the other's
//! hello and refusal, and nothing else happens: the map stays untouched.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::*;
use trackletmapper_firmware::DefaultCoprocessor;

/// v1 host: `RequestFrame { seq: 0, request: Hello { version: 1, capabilities: 0 } }`.
const V1_HELLO: &str = "01010201055dee5f3800";
/// v1 board's answer to a v2 hello: `ack: Some(0)`, `Error(VersionMismatch { supported: 1 })`.
const V1_REFUSAL: &str = "020108090401b010f8e700";

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn feed(core: &mut DefaultCoprocessor, bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for &b in bytes {
        if let Some(f) = core.on_byte(b) {
            out.push(f.to_vec());
        }
    }
    out
}

#[test]
fn a_v1_host_is_refused_by_name_and_changes_nothing() {
    let mut core = Box::new(DefaultCoprocessor::new(CellCoord::new(0, 0)));
    let answers = feed(&mut core, &hex(V1_HELLO));
    assert_eq!(answers.len(), 1);
    let answer: ResponseFrame = decode_frame(&answers[0]).unwrap();
    assert_eq!(answer.ack, Some(0));
    assert_eq!(
        answer.response,
        Response::Error(WireError::VersionMismatch {
            supported: PROTOCOL_VERSION
        })
    );
    // In v1's layout too: ack Some(0), Response::Error = 9, VersionMismatch = 4, then 2.
    let mut raw = answers[0][..answers[0].len() - 1].to_vec();
    let n = framing::cobs_decode_in_place(&mut raw).unwrap();
    assert_eq!(&raw[..n - 4], &[1, 0, 9, 4, 2]);
    // The v1 host's next request finds no session; the map is untouched.
    let mut buf = [0u8; MAX_FRAME];
    let observe = RequestFrame {
        seq: 1,
        request: Request::Observe(ObservationBatch {
            cells: [CellObservation {
                cell: CellCoord::new(3, 3),
                probs: [255, 0, 0, 0],
            }]
            .into_iter()
            .collect(),
        }),
    };
    let n = encode_frame(&observe, &mut buf).unwrap();
    let answers = feed(&mut core, &buf[..n]);
    let answer: ResponseFrame = decode_frame(&answers[0]).unwrap();
    assert_eq!(answer.response, Response::Error(WireError::NoSession));
    assert_eq!(core.grid().observed().count(), 0);
}

#[test]
fn a_v1_boards_refusal_reads_as_a_version_mismatch() {
    let refusal: ResponseFrame = decode_frame(&hex(V1_REFUSAL)).unwrap();
    assert_eq!(refusal.ack, Some(0));
    assert_eq!(
        refusal.response,
        Response::Error(WireError::VersionMismatch { supported: 1 })
    );
    // And v2's hello is what that board read: the same layout with version 2.
    let mut buf = [0u8; MAX_FRAME];
    let hello = RequestFrame {
        seq: 0,
        request: Request::Hello {
            version: PROTOCOL_VERSION,
            capabilities: 0,
        },
    };
    let n = encode_frame(&hello, &mut buf).unwrap();
    assert_eq!(&buf[..n], &hex("01010202059ebd721300")[..]);
}
