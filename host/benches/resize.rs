//! The segmentation input path without the network: one camera frame resized bilinearly
//! (`resize_rgb`, OpenCV `INTER_LINEAR` semantics) to the model's input and normalised to
//! CHW floats (`Normalisation::to_chw`), and the nearest-neighbour label resize the datasets
//! use. 320×240 camera frames (the default world) to 160×120 (the default model input),
//! and a KITTI-sized 1242×375 frame to 320×240.
//!
//! After criterion's figures, a load-robust comparison: ours timed as the fastest and median
//! of `RUNS` calls, and the same work in OpenCV (`cv2.resize` + NumPy normalisation, one
//! thread) by `scripts/reference/bench_resize_opencv.py` in the same command (Python:
//! `TRACKLETMAPPER_PYTHON`, else `../.venv/bin/python`), with the ratio.
//!
//! Run: `cargo bench -p trackletmapper --bench resize`.

mod common;

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};

use trackletmapper::segment::config::SplitMix64;
use trackletmapper::segment::{resize_labels, resize_rgb, Normalisation};

fn noise(len: usize, seed: u64) -> Vec<u8> {
    let mut rng = SplitMix64::new(seed);
    (0..len).map(|_| rng.below(256) as u8).collect()
}

/// The cases: (source w, h, destination w, h).
const CASES: [(usize, usize, usize, usize); 2] = [(320, 240, 160, 120), (1242, 375, 320, 240)];
/// Calls per timing (fastest and median reported).
const RUNS: usize = 200;

/// Fastest and median seconds of `RUNS` calls.
fn timed(mut f: impl FnMut()) -> (f64, f64) {
    let mut t: Vec<f64> = (0..RUNS)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[0], t[RUNS / 2])
}

/// Ours against OpenCV on the same cases, same statistic.
fn compare_with_opencv() {
    let norm = Normalisation::default();
    let mut ours = Vec::new();
    for (sw, sh, dw, dh) in CASES {
        let rgb = noise(sw * sh * 3, 1);
        let labels: Vec<u8> = noise(sw * sh, 2).iter().map(|v| v % 4).collect();
        let mut chw = vec![0f32; 3 * dw * dh];
        let rgb_t = timed(|| {
            let small = resize_rgb(black_box(&rgb), sw, sh, dw, dh);
            norm.to_chw(&small, dw, dh, &mut chw);
            black_box(&chw);
        });
        let label_t = timed(|| {
            black_box(resize_labels(black_box(&labels), sw, sh, dw, dh));
        });
        ours.push((format!("rgb_to_chw {sw}x{sh} {dw}x{dh}"), rgb_t));
        ours.push((format!("labels {sw}x{sh} {dw}x{dh}"), label_t));
    }
    let Some(py) = common::python() else {
        println!("no python venv found (set TRACKLETMAPPER_PYTHON): no OpenCV reference");
        return;
    };
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scripts/reference/bench_resize_opencv.py");
    let mut cmd = std::process::Command::new(py);
    cmd.arg(script).arg(RUNS.to_string());
    for (sw, sh, dw, dh) in CASES {
        cmd.args([sw, sh, dw, dh].map(|v| v.to_string()));
    }
    let out = match cmd.output() {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
        Ok(o) => {
            println!(
                "OpenCV script failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            return;
        }
        Err(e) => {
            println!("could not run python: {e}");
            return;
        }
    };
    for line in out.lines() {
        // "opencv NAME SWxSH DWxDH min_s T median_s T"
        let parts: Vec<&str> = line.split_whitespace().collect();
        if parts.len() != 8 || parts[0] != "opencv" {
            continue;
        }
        let key = format!("{} {} {}", parts[1], parts[2], parts[3]);
        let (Ok(cv_min), Ok(cv_med)) = (parts[5].parse::<f64>(), parts[7].parse::<f64>()) else {
            continue;
        };
        if let Some((_, (min, med))) = ours.iter().find(|(k, _)| *k == key) {
            println!(
                "{key}: ours min {:.1} µs median {:.1} µs | OpenCV (1 thread) min {:.1} µs median {:.1} µs | OpenCV / ours: mins {:.2}x, medians {:.2}x",
                min * 1e6,
                med * 1e6,
                cv_min * 1e6,
                cv_med * 1e6,
                cv_min / min,
                cv_med / med
            );
        }
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("resize");
    let norm = Normalisation::default();
    for (sw, sh, dw, dh) in CASES {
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
    compare_with_opencv();
}

criterion_group!(benches, bench);
criterion_main!(benches);
