//! Detector throughput at 640×640 (the YOLO default input), beside Python onnxruntime:
//!
//! * `detect/frame_path_640_b8` — letterbox (identity at 640×640, then /255 and NCHW),
//!   ONNX Runtime, decode + class-wise NMS for a batch of 8 random RGB8 frames, with the
//!   test model `host/tests/fixtures/detect/yolo_test.onnx` (YOLOv8 I/O signature).
//! * `detect/ort_run_640_b8` — the ONNX Runtime call alone.
//!
//! At the end the bench runs `scripts/reference/bench_detect_ort.py` (Python onnxruntime +
//! the NumPy post-processing, same model, same batch) so both figures come from one command:
//! `cargo bench -p trackletmapper --bench detect`.

mod common;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

use trackletmapper::detect::{decode_nms, Letterbox, PostprocessOptions, YoloDetector};

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("tests/fixtures/detect/yolo_test.onnx");
    let mut det =
        YoloDetector::load(&model, [640, 640], 0).expect("load (ONNX Runtime library missing?)");
    let mut state = 1u64;
    let frames: Vec<Vec<u8>> = (0..8)
        .map(|_| {
            (0..640 * 640 * 3)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 56) as u8
                })
                .collect()
        })
        .collect();
    let lb = Letterbox::new([640, 640], [640, 640]);
    let opts = PostprocessOptions::default();
    let mut group = c.benchmark_group("detect");
    group.sample_size(20);
    group.bench_function("frame_path_640_b8", |b| {
        b.iter(|| {
            let mut input = Vec::with_capacity(8 * 3 * 640 * 640);
            for f in &frames {
                lb.tensor_into(f, &mut input);
            }
            let (classes, anchors, out) = det.run(input, 8).expect("run");
            let per = (4 + classes) * anchors;
            (0..8)
                .map(|k| decode_nms(&out[k * per..(k + 1) * per], classes, anchors, &opts).len())
                .sum::<usize>()
        })
    });
    let mut input = Vec::with_capacity(8 * 3 * 640 * 640);
    for f in &frames {
        lb.tensor_into(f, &mut input);
    }
    group.bench_function("ort_run_640_b8", |b| {
        // The 39 MB input is copied outside the timed part (`run` takes it by value).
        b.iter_batched(
            || input.clone(),
            |x| det.run(x, 8).expect("run"),
            BatchSize::LargeInput,
        )
    });
    group.finish();
    let python = common::python().unwrap_or_else(|| "python3".into());
    match std::process::Command::new(&python)
        .arg(root.join("../scripts/reference/bench_detect_ort.py"))
        .arg(&model)
        .current_dir(root.join(".."))
        .output()
    {
        Ok(out) => {
            print!("{}", String::from_utf8_lossy(&out.stdout));
            eprint!("{}", String::from_utf8_lossy(&out.stderr));
        }
        Err(e) => eprintln!("reference not run ({}: {e})", python.display()),
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
