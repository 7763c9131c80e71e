//! The segmentation input path without the network: one camera frame resized bilinearly
//! (`resize_rgb`, OpenCV `INTER_LINEAR` semantics) to the model's input and normalised to
//! CHW floats (`Normalisation::to_chw`), and the nearest-neighbour label resize the datasets
//! use. 320×240 camera frames (the default world) to 160×120 (the default model input),
//! and a KITTI-sized 1242×375 frame to 320×240.
//!
//! Run: `cargo bench -p trackletmapper --bench resize`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};

use trackletmapper::segment::config::SplitMix64;
use trackletmapper::segment::{resize_labels, resize_rgb, Normalisation};

fn noise(len: usize, seed: u64) -> Vec<u8> {
    let mut rng = SplitMix64::new(seed);
    (0..len).map(|_| rng.below(256) as u8).collect()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("resize");
    let norm = Normalisation::default();
    for (sw, sh, dw, dh) in [(320, 240, 160, 120), (1242, 375, 320, 240)] {
        let rgb = noise(sw * sh * 3, 1);
        let labels: Vec<u8> = noise(sw * sh, 2).iter().map(|v| v % 4).collect();
        let mut chw = vec![0f32; 3 * dw * dh];
        g.bench_function(format!("rgb_to_chw_{sw}x{sh}_to_{dw}x{dh}"), |b| {
            b.iter(|| {
                let small = resize_rgb(black_box(&rgb), sw, sh, dw, dh);
                norm.to_chw(&small, dw, dh, &mut chw);
                black_box(&chw);
            })
        });
        g.bench_function(format!("labels_{sw}x{sh}_to_{dw}x{dh}"), |b| {
            b.iter(|| resize_labels(black_box(&labels), sw, sh, dw, dh))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
