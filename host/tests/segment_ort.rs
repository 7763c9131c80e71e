//! ONNX Runtime through `ort` equals Python onnxruntime on the same model and input.
//!
//! Fixture: `scripts/reference/ort_segment_fixture.py` (model, input and the Python
//! onnxruntime 1.32 output, committed under `tests/fixtures/segment/`). These tests need the
//! ONNX Runtime library (`ORT_DYLIB_PATH` or `.ort/`, see `scripts/setup.sh`) and FAIL if it
//! is missing.

use std::path::PathBuf;

use trackletmapper::segment::infer::Segmenter;
use trackletmapper::segment::runtime::{find_ort_library, OnnxSegmenter};
use trackletmapper::segment::SegmentError;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/segment")
        .join(name)
}

fn read_f32(name: &str) -> Vec<f32> {
    let bytes = std::fs::read(fixture(name)).expect("fixture");
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn ort_library_is_installed() {
    let lib = find_ort_library()
        .expect("ONNX Runtime library missing: run scripts/setup.sh or set ORT_DYLIB_PATH");
    assert!(lib.is_file());
}

#[test]
fn rust_ort_equals_python_onnxruntime() {
    let mut model = OnnxSegmenter::load(&fixture("model.onnx"), 1).expect("load fixture model");
    assert_eq!(model.channels, Some(5));
    assert_eq!(model.input_hw, Some([12, 16]));
    assert_eq!(model.fixed_batch, None, "batch axis is dynamic");
    let input = read_f32("input.bin");
    let want = read_f32("output.bin");
    let (shape, got) = model.run(input, 2, 12, 16).expect("inference");
    assert_eq!(shape, [2, 5, 12, 16]);
    assert_eq!(got.len(), want.len());
    let max = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(max <= 1e-5, "max |rust - python| = {max}");
    // Not trivially zero.
    assert!(want.iter().any(|v| v.abs() > 0.1));
}

#[test]
fn k_not_4_needs_a_class_map() {
    let err = Segmenter::load(&fixture("model.onnx"), None, None, 1)
        .err()
        .expect("K = 5 without class map must fail");
    let msg = err.to_string();
    assert!(matches!(err, SegmentError::ClassMap(_)), "{msg}");
    assert!(
        msg.contains("5 channels") && msg.contains("--class-map"),
        "{msg}"
    );
    let err = Segmenter::load(&fixture("model.onnx"), None, Some(vec![0, 1, 2]), 1)
        .err()
        .expect("wrong length");
    assert!(err.to_string().contains("3 entries"), "{err}");

    let mut seg = Segmenter::load(&fixture("model.onnx"), None, Some(vec![0, 1, 2, 3, 255]), 1)
        .expect("with class map");
    // 24×18 RGB frames are resized to the model's 16×12 and the probabilities back.
    let img: Vec<u8> = (0..24 * 18 * 3).map(|i| (i * 7 % 256) as u8).collect();
    let probs = seg.predict(&[&img, &img, &img], 24, 18).expect("predict");
    assert_eq!(probs.len(), 3);
    for p in &probs {
        assert_eq!((p.width, p.height, p.data.len()), (24, 18, 24 * 18 * 4));
        for px in p.data.chunks_exact(4) {
            let sum: u32 = px.iter().map(|&v| v as u32).sum();
            assert!(
                (253..=257).contains(&sum),
                "quantised probabilities sum to {sum}"
            );
        }
    }
    assert_eq!(probs[0], probs[2], "same image, same batch, same answer");
}

#[test]
fn wrong_input_channels_are_rejected() {
    let err = OnnxSegmenter::load(&fixture("bad_channels.onnx"), 1)
        .err()
        .expect("1-channel input must fail");
    let msg = err.to_string();
    assert!(
        msg.contains("3 channels") && msg.contains("bad_channels.onnx"),
        "{msg}"
    );
}

#[test]
fn not_an_onnx_file_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("junk.onnx");
    std::fs::write(&path, b"not a model").expect("write");
    let err = OnnxSegmenter::load(&path, 1).err().expect("junk must fail");
    assert!(err.to_string().contains("junk.onnx"), "{err}");
}
