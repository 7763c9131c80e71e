//! Segmentation throughput at 320×240 on the CPU (feature `train`, which the export needs):
//!
//! * `segment/ort_predict_320x240_b8` — the default model (random weights: speed does not
//!   depend on them) exported to ONNX at 240×320 and run through [`Segmenter::predict`]
//!   (resize + normalise, ONNX Runtime, softmax + resize + quantise) on batches of 8 frames.
//! * `segment/ort_run_320x240_b8` — the ONNX Runtime call alone, the part the reference
//!   measures: `scripts/reference/ort_bench.py` times Python onnxruntime on the same model
//!   file (written to `target/segment-bench-320x240.onnx`) and input the same way.
//! * `segment/train_step_320x240_b4` and `segment/train_step_160x120_b8` — one Adam step
//!   (forward, weighted CE, backward, update) with burn's flex backend.
//!
//! Run: `cargo bench -p trackletmapper --features train --bench segment`.

use criterion::{criterion_group, criterion_main, Criterion};

use trackletmapper::segment::config::{ModelConfig, SplitMix64, TrainConfig};
use trackletmapper::segment::dataset::Sample;
use trackletmapper::segment::export::export_onnx;
use trackletmapper::segment::infer::Segmenter;
use trackletmapper::segment::model::SurfaceNet;
use trackletmapper::segment::train::{train, TrainRun};

fn frames(n: usize, w: usize, h: usize) -> Vec<Vec<u8>> {
    let mut rng = SplitMix64::new(1);
    (0..n)
        .map(|_| (0..w * h * 3).map(|_| rng.below(256) as u8).collect())
        .collect()
}

fn bench(c: &mut Criterion) {
    let (w, h) = (320, 240);
    let device = burn::tensor::Device::flex();
    let model = SurfaceNet::new(&ModelConfig::default(), &device);
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../target/segment-bench-320x240.onnx");
    let onnx = export_onnx(&model, [h, w], &path).expect("export");
    std::fs::write(&path, onnx).expect("write bench model");
    let mut seg =
        Segmenter::load(&path, None, None, 0).expect("load (ONNX Runtime library missing?)");
    let imgs = frames(8, w, h);
    let refs: Vec<&[u8]> = imgs.iter().map(Vec::as_slice).collect();
    let mut group = c.benchmark_group("segment");
    group.sample_size(10);
    group.bench_function("ort_predict_320x240_b8", |b| {
        b.iter(|| seg.predict(&refs, w, h).expect("predict"))
    });
    let input: Vec<f32> = {
        let mut rng = SplitMix64::new(2);
        (0..8 * 3 * w * h).map(|_| rng.uniform(-2.0, 2.0)).collect()
    };
    group.bench_function("ort_run_320x240_b8", |b| {
        b.iter(|| seg.onnx.run(input.clone(), 8, h, w).expect("run"))
    });
    for (size, batch) in [([240usize, 320usize], 4usize), ([120, 160], 8)] {
        let [th, tw] = size;
        let samples: Vec<Sample> = frames(batch, tw, th)
            .into_iter()
            .enumerate()
            .map(|(i, rgb)| Sample {
                width: tw,
                height: th,
                rgb,
                labels: (0..tw * th).map(|p| ((p / tw) * 4 / th) as u8).collect(),
                truth: None,
                camera: None,
                origin: format!("bench:{i}"),
            })
            .collect();
        let cfg = TrainConfig {
            epochs: 1,
            batch_size: batch,
            max_steps: 1,
            input_size: size,
            ..TrainConfig::default()
        };
        group.bench_function(format!("train_step_{tw}x{th}_b{batch}"), |b| {
            b.iter(|| {
                train(&TrainRun::new(
                    &samples,
                    &[],
                    &cfg,
                    &indicatif::ProgressBar::hidden(),
                ))
                .expect("step")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
