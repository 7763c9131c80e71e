//! Training, checkpoint/resume and ONNX export of the surface model (feature `train`).
//! The export tests run the ONNX file through ONNX Runtime (`ORT_DYLIB_PATH` or `.ort/`)
//! and FAIL if the library is missing.
#![cfg(feature = "train")]

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

use trackletmapper::segment::config::{
    AugmentConfig, ModelConfig, SplitMix64, TrainConfig, Upsampling,
};
use trackletmapper::segment::dataset::Sample;
use trackletmapper::segment::export::export_onnx;
use trackletmapper::segment::runtime::OnnxSegmenter;
use trackletmapper::segment::train::{evaluate, train, train_with, Execution, TrainRun};
use trackletmapper::segment::Normalisation;

const W: usize = 48;
const H: usize = 32;

/// A toy street: obstacle band on top, road left / sidewalk right below, a crossing band;
/// textures are noisy so the model has to look at context. Labels are sparse (every 3rd
/// pixel) and the dense ground truth is kept for evaluation.
fn toy_samples(n: usize, seed: u64) -> Vec<Sample> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|i| {
            let split = W / 2 + rng.below(9) - 4;
            let horizon = H / 3 + rng.below(3);
            let cross = horizon + 3 + rng.below(H - horizon - 6);
            let mut rgb = vec![0u8; W * H * 3];
            let mut gt = vec![0u8; W * H];
            for y in 0..H {
                for x in 0..W {
                    let class = if y < horizon {
                        0
                    } else if y >= cross && y < cross + 3 {
                        3
                    } else if x < split {
                        1
                    } else {
                        2
                    };
                    let base: [f32; 3] = match class {
                        0 => [150.0, 90.0, 80.0],
                        1 => [100.0, 100.0, 105.0],
                        2 => [120.0, 115.0, 110.0],
                        _ => [200.0, 200.0, 200.0],
                    };
                    let noise = rng.uniform(-25.0, 25.0);
                    for c in 0..3 {
                        rgb[(y * W + x) * 3 + c] = (base[c] + noise).clamp(0.0, 255.0) as u8;
                    }
                    gt[y * W + x] = class;
                }
            }
            let labels = gt
                .iter()
                .enumerate()
                .map(|(p, &g)| if p % 3 == 0 { g } else { 255 })
                .collect();
            Sample {
                width: W,
                height: H,
                rgb,
                labels,
                truth: Some(gt),
                camera: None,
                origin: format!("toy:{i}"),
            }
        })
        .collect()
}

fn small_config() -> TrainConfig {
    TrainConfig {
        epochs: 2,
        batch_size: 4,
        input_size: [H, W],
        seed: 3,
        model: ModelConfig {
            width: 8,
            depth: 1,
            aspp_rates: vec![2],
            aspp_channels: 16,
            skip_channels: 8,
            decoder_channels: 16,
            ..ModelConfig::default()
        },
        augment: AugmentConfig::default(),
        ..TrainConfig::default()
    }
}

/// burn seeds one process-wide RNG for weight initialisation: tests that train run one at a
/// time so that a parallel test cannot draw from it between seeding and initialisation.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn quiet() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

fn burn_forward(
    model: &trackletmapper::segment::model::SurfaceNet,
    x: &[f32],
    n: usize,
) -> Vec<f32> {
    let device = Device::flex();
    let input = Tensor::<4>::from_data(TensorData::new(x.to_vec(), [n, 3, H, W]), &device);
    model
        .valid()
        .to_device(&device)
        .forward(input)
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 output")
}

#[test]
fn training_reduces_loss_and_learns_the_toy_street() {
    let _serial = serial();
    let data = toy_samples(16, 1);
    let val = toy_samples(4, 99);
    let mut cfg = small_config();
    cfg.epochs = 6;
    cfg.augment = AugmentConfig::none();
    let before = evaluate(
        &trackletmapper::segment::model::SurfaceNet::new(&cfg.model, &Device::flex()),
        &val,
        4,
        &Normalisation::default(),
    );
    let trained = train(&TrainRun::new(&data, &val, &cfg, &quiet())).expect("train");
    assert_eq!(trained.steps, 24);
    let first = trained.history.first().expect("history").mean_loss;
    let last = trained.history.last().expect("history").mean_loss;
    assert!(last < 0.7 * first, "loss {first} -> {last}");
    let after = trained
        .history
        .last()
        .and_then(|h| h.validation.clone())
        .expect("validation");
    let after_miou = after.miou.expect("miou");
    assert!(
        after_miou > before.miou().unwrap_or(0.0) + 0.1,
        "validation mIoU did not improve: {:?} -> {after_miou}",
        before.miou()
    );
}

/// Preparing the next batch during the step and driving the loop from a rayon worker are
/// schedules only: every combination gives bit-identical weights, losses and validation.
/// `max_steps` = 3 also stops inside the second epoch (2 steps per epoch), so the overlapped
/// path must not prepare (or count) a batch past the limit.
#[test]
fn overlapped_and_pooled_training_equal_sequential() {
    let _serial = serial();
    let data = toy_samples(8, 2);
    let val = toy_samples(3, 9);
    let x: Vec<f32> = toy_samples(2, 5)
        .iter()
        .flat_map(|s| {
            let mut v = vec![0f32; 3 * W * H];
            Normalisation::default().to_chw(&s.rgb, W, H, &mut v);
            v
        })
        .collect();
    for cfg in [
        small_config(),
        TrainConfig {
            max_steps: 3,
            ..small_config()
        },
    ] {
        let run = |overlap, in_pool| {
            let execution = Execution { overlap, in_pool };
            train_with(&TrainRun::new(&data, &val, &cfg, &quiet()), &execution).expect("train")
        };
        let reference = run(false, false);
        let y_ref = burn_forward(&reference.model, &x, 2);
        let losses =
            |t: &trackletmapper::segment::train::Trained| -> Vec<(f64, usize, Option<f64>)> {
                t.history
                    .iter()
                    .map(|e| {
                        (
                            e.mean_loss,
                            e.steps,
                            e.validation.as_ref().and_then(|v| v.miou),
                        )
                    })
                    .collect()
            };
        for (overlap, in_pool) in [(true, false), (false, true), (true, true)] {
            let other = run(overlap, in_pool);
            assert_eq!(other.steps, reference.steps);
            assert_eq!(
                losses(&other),
                losses(&reference),
                "overlap {overlap}, pool {in_pool}"
            );
            assert_eq!(
                burn_forward(&other.model, &x, 2),
                y_ref,
                "overlap {overlap}, pool {in_pool}: weights differ from the sequential run"
            );
        }
        // Each epoch's validation (run beside the next epoch's steps) reaches its record.
        assert!(reference.history.iter().all(|e| e.validation.is_some()));
        if cfg.max_steps == 3 {
            assert_eq!(reference.steps, 3);
            assert_eq!(reference.history.len(), 2);
        }
    }
}

#[test]
fn same_seed_same_model_and_resume_equals_uninterrupted() {
    let _serial = serial();
    let data = toy_samples(8, 2);
    let cfg = small_config();
    let a = train(&TrainRun::new(&data, &[], &cfg, &quiet())).expect("train a");
    let b = train(&TrainRun::new(&data, &[], &cfg, &quiet())).expect("train b");
    let x: Vec<f32> = toy_samples(1, 5)
        .iter()
        .flat_map(|s| {
            let mut v = vec![0f32; 3 * W * H];
            Normalisation::default().to_chw(&s.rgb, W, H, &mut v);
            v
        })
        .collect();
    let ya = burn_forward(&a.model, &x, 1);
    assert_eq!(
        ya,
        burn_forward(&b.model, &x, 1),
        "same seed must give the same weights"
    );

    // Interrupted after epoch 1 (a run with epochs = 1), then resumed with epochs = 2: the
    // same weights as the uninterrupted two-epoch run.
    let dir = tempfile::tempdir().expect("tempdir");
    let ckpt = dir.path().join("ckpt");
    let one_epoch = TrainConfig {
        epochs: 1,
        ..cfg.clone()
    };
    let val = toy_samples(2, 9);
    let first =
        train(&TrainRun::new(&data, &val, &one_epoch, &quiet()).with_checkpoint(&ckpt, false))
            .expect("epoch 1");
    assert_eq!(first.history.len(), 1);
    assert!(ckpt.join("state.json").is_file() && ckpt.join("model-001.bpk").is_file());
    let resumed = train(&TrainRun::new(&data, &val, &cfg, &quiet()).with_checkpoint(&ckpt, true))
        .expect("resume");
    assert_eq!(resumed.history.len(), 2, "history carries over");
    assert_eq!(
        resumed.history[0].validation.as_ref().map(|v| v.miou),
        first.history[0].validation.as_ref().map(|v| v.miou),
        "the checkpoint keeps epoch 1's validation"
    );
    assert!(resumed.history[1].validation.is_some());
    assert!(ckpt.join("model-002.bpk").is_file() && !ckpt.join("model-001.bpk").exists());
    let yr = burn_forward(&resumed.model, &x, 1);
    let max = ya
        .iter()
        .zip(&yr)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(
        max == 0.0,
        "resume must equal the uninterrupted run: max diff {max}"
    );

    // A checkpoint of a different configuration is refused.
    let other = TrainConfig {
        seed: 4,
        ..cfg.clone()
    };
    let err = train(&TrainRun::new(&data, &[], &other, &quiet()).with_checkpoint(&ckpt, true))
        .err()
        .expect("mismatch must be refused");
    assert!(
        err.to_string().contains("different training configuration"),
        "{err}"
    );
}

#[test]
fn exported_onnx_equals_burn_forward_on_held_out_inputs() {
    for upsampling in [Upsampling::HalfPixel, Upsampling::AlignCorners] {
        export_equals_burn_forward(upsampling);
    }
}

/// ONNX Resize must map coordinates as burn's interpolate did in training, in either mode.
fn export_equals_burn_forward(upsampling: Upsampling) {
    let _serial = serial();
    let data = toy_samples(8, 3);
    let mut cfg = small_config();
    cfg.epochs = 1;
    cfg.model.upsampling = upsampling;
    let trained = train(&TrainRun::new(&data, &[], &cfg, &quiet())).expect("train");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("m.onnx");
    let bytes = export_onnx(&trained.model, [H, W], &path).expect("export");
    std::fs::write(&path, &bytes).expect("write onnx");
    let mut ort = OnnxSegmenter::load(&path, 1)
        .expect("ort loads the export (library missing? run scripts/setup.sh)");
    assert_eq!(ort.input_hw, Some([H, W]));
    assert_eq!(ort.channels, Some(4));
    // Held-out inputs: new toy frames plus pure noise, batch 3 (the export saw batches 1, 2).
    let mut x = Vec::new();
    for s in toy_samples(2, 77) {
        let mut v = vec![0f32; 3 * W * H];
        Normalisation::default().to_chw(&s.rgb, W, H, &mut v);
        x.extend(v);
    }
    let mut rng = SplitMix64::new(11);
    x.extend((0..3 * W * H).map(|_| rng.uniform(-2.0, 2.0)));
    let want = burn_forward(&trained.model, &x, 3);
    let (shape, got) = ort.run(x, 3, H, W).expect("ort run");
    assert_eq!(shape, [3, 4, H, W]);
    let max = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(max <= 1e-4, "{upsampling}: max |onnx - burn| = {max}");
    assert!(
        want.iter().any(|v| v.abs() > 0.05),
        "outputs are not trivially zero"
    );
}

/// The exported bytes depend on the model alone, not on what the process did before: the
/// demo trains three models in one process, and burn numbers tensors process-wide.
#[test]
fn export_bytes_depend_on_the_model_alone() {
    let _serial = serial();
    let data = toy_samples(8, 3);
    let mut cfg = small_config();
    cfg.epochs = 1;
    let trained = train(&TrainRun::new(&data, &[], &cfg, &quiet())).expect("train");
    let path = Path::new("m.onnx");
    let first = export_onnx(&trained.model, [H, W], path).expect("export");
    let _other = train(&TrainRun::new(&data, &[], &cfg, &quiet())).expect("train");
    let again = export_onnx(&trained.model, [H, W], path).expect("export");
    assert!(
        first == again,
        "the same model exported after more work in the process gave other bytes"
    );
}
