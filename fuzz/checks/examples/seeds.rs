//! Writes the initial seed corpora under `fuzz/corpus/<target>/` (run once; the fuzzers
//! then grow them). `cargo run --manifest-path fuzz/Cargo.toml -p trackletmapper-fuzz-checks --example seeds`
use std::fs;
use std::path::Path;

use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::{
    encode_frame, Request, RequestFrame, Response, ResponseFrame, MAX_FRAME, PROTOCOL_VERSION,
};
use trackletmapper_fuzz_checks::smoke::SplitMix64;

fn frame<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut b = [0u8; MAX_FRAME];
    let n = encode_frame(m, &mut b).expect("fits");
    b[..n].to_vec()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../corpus");
    let mut rng = SplitMix64::new(42);
    for (name, _) in trackletmapper_fuzz_checks::TARGETS {
        let dir = root.join(name);
        fs::create_dir_all(&dir).expect("mkdir");
        for (i, len) in [0usize, 8, 32, 128, 512].into_iter().enumerate() {
            let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            fs::write(dir.join(format!("random-{i}")), bytes).expect("write");
        }
    }
    let hello = RequestFrame {
        seq: 1,
        request: Request::Hello {
            version: PROTOCOL_VERSION,
            capabilities: 0xF,
        },
    };
    let plan = RequestFrame {
        seq: 2,
        request: Request::Plan {
            start: Some(CellCoord::new(0, 0)),
            goal: CellCoord::new(5, 3),
        },
    };
    let ack = ResponseFrame {
        ack: Some(1),
        response: Response::Ack,
    };
    for name in ["wire_frame", "wire_message"] {
        let dir = root.join(name);
        fs::write(dir.join("hello-frame"), frame(&hello)).expect("write");
        fs::write(dir.join("plan-frame"), frame(&plan)).expect("write");
        fs::write(dir.join("ack-frame"), frame(&ack)).expect("write");
        let mut two = frame(&hello);
        two.extend_from_slice(&[0x13, 0x37, 0, 0]);
        two.extend(frame(&plan));
        fs::write(dir.join("garbage-between"), two).expect("write");
    }
    let mut fw = frame(&hello);
    fw.extend(frame(&plan));
    fs::write(root.join("firmware").join("hello-plan-stream"), fw).expect("write");
}
