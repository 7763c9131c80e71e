//! `trackletmapper train RECORDING… --labels annotation/d0 --out MODEL.onnx`: train the surface
//! model on the CPU (burn), export it to ONNX with a JSON sidecar.

use std::path::PathBuf;

use clap::Args;

use trackletmapper::segment::config::{
    AugmentConfig, ClassWeights, LrSchedule, ModelConfig, TrainConfig, Upsampling,
};

use super::common::CommonArgs;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Training recordings.
    #[arg(required = true, value_name = "REC")]
    pub recordings: Vec<PathBuf>,
    /// Held-out recordings with ground truth for per-epoch validation (default: the last
    /// 10 % of the frames of each training recording).
    #[arg(long, num_args = 1..)]
    pub val: Vec<PathBuf>,
    /// Labels: a label dataset directory, relative to each recording (annotation/d0 and
    /// annotation/ego from `trackletmapper annotate`, D1 from reprojection, or a user's
    /// labelTrainIds PNGs named {frame:06}.png); or gt (dense ground truth) or the
    /// ablations oracle-d0 / oracle-ego (D0-shaped labels with ground-truth classes) and
    /// oracle-d0-paper (the same footprints classed by the paper's rule).
    #[arg(long, default_value = "annotation/d0")]
    pub labels: String,
    /// Output model; MODEL.json (sidecar) is written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs (the default trains in about 5 min on 2 cores at 160×120; held-out mIoU on the
    /// default world 68–69 % with oracle-d0 labels, see docs/BENCHMARKS.md).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    #[arg(long, default_value_t = 8)]
    pub batch_size: usize,
    /// Stop after this many steps (0 = no limit).
    #[arg(long, default_value_t = 0)]
    pub max_steps: usize,
    /// Training (and model input) resolution WIDTHxHEIGHT.
    #[arg(long, default_value = "160x120")]
    pub size: String,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Adam's learning rate at the first step (the paper's 1e-3).
    #[arg(long, default_value_t = TrainConfig::default().learning_rate)]
    pub lr: f64,
    /// Learning-rate schedule: exponential (the paper's, 0.9 per epoch) or cosine.
    #[arg(long, default_value_t = TrainConfig::default().lr_schedule)]
    pub lr_schedule: LrSchedule,
    /// Cross-entropy weight per class: O,R,P,C (Obstacle, Road, Pedestrian, Crossing), or
    /// `balanced` (median-frequency balancing over the training recordings' labels, as
    /// counted in the sidecar's `label_stats`: each class weighted by the median class share
    /// over its own share of the labelled pixels).
    #[arg(long, default_value_t = ClassWeights::Fixed(TrainConfig::default().class_weights))]
    pub class_weights: ClassWeights,
    /// Model base width (channels at stride 2).
    #[arg(long, default_value_t = 16)]
    pub width: usize,
    /// Atrous residual blocks at stride 8.
    #[arg(long, default_value_t = 2)]
    pub depth: usize,
    /// Bilinear upsampling's coordinate mapping: half-pixel (pixel centres line up) or
    /// align-corners (every model before session 17).
    #[arg(long, default_value_t = ModelConfig::default().upsampling)]
    pub upsampling: Upsampling,
    /// Use every n-th camera frame.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Disable all augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Augmentation; defaults are `AugmentConfig::default()` (segment/config.rs), what each
    /// does is in segment/augment.rs. Probability of a virtual camera (roll, pitch, focal
    /// length and height drawn from the ranges below).
    #[arg(long, default_value_t = AugmentConfig::default().virtual_camera)]
    pub virtual_camera: f32,
    /// Virtual camera roll range (degrees, ±).
    #[arg(long, default_value_t = AugmentConfig::default().roll_deg)]
    pub roll: f32,
    /// Virtual camera pitch range (degrees, ±).
    #[arg(long, default_value_t = AugmentConfig::default().pitch_deg)]
    pub pitch: f32,
    /// Virtual focal-length range (fraction, ±).
    #[arg(long, default_value_t = AugmentConfig::default().focal)]
    pub focal: f32,
    /// Virtual camera height range (fraction, ±).
    #[arg(long, default_value_t = AugmentConfig::default().height)]
    pub height: f32,
    /// Random-crop probability.
    #[arg(long, default_value_t = AugmentConfig::default().crop)]
    pub crop: f32,
    /// Smallest crop side as a fraction of the image.
    #[arg(long, default_value_t = AugmentConfig::default().crop_min_scale)]
    pub crop_min: f32,
    /// Horizontal flip probability.
    #[arg(long, default_value_t = AugmentConfig::default().flip)]
    pub flip: f32,
    /// Blur probability.
    #[arg(long, default_value_t = AugmentConfig::default().blur)]
    pub blur: f32,
    /// Exposure range: gamma exp(±e).
    #[arg(long, default_value_t = AugmentConfig::default().exposure)]
    pub exposure: f32,
    /// Uneven-light range: a smooth gain field with gains exp(±s) on a 3×3 grid.
    #[arg(long, default_value_t = AugmentConfig::default().shading)]
    pub shading: f32,
    /// White-balance range: red and blue gains 1 ± w.
    #[arg(long, default_value_t = AugmentConfig::default().white_balance)]
    pub white_balance: f32,
    /// Brightness jitter (fraction of full scale).
    #[arg(long, default_value_t = AugmentConfig::default().brightness)]
    pub brightness: f32,
    /// Contrast jitter (fraction).
    #[arg(long, default_value_t = AugmentConfig::default().contrast)]
    pub contrast: f32,
    /// Largest sensor-noise σ (fraction of full scale).
    #[arg(long, default_value_t = AugmentConfig::default().noise)]
    pub noise: f32,
    /// Checkpoint directory (default: MODEL.ckpt beside the output).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Resume from the checkpoint if one exists.
    #[arg(long)]
    pub resume: bool,
    /// Prepare each batch only after the previous step, and validate each epoch before the
    /// next one starts (the weights are the same; for timing comparisons).
    #[arg(long, hide = true)]
    pub no_overlap: bool,
    /// Drive training from the main thread instead of a rayon worker (same weights; for
    /// timing comparisons).
    #[arg(long, hide = true)]
    pub no_pool: bool,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[cfg(not(feature = "train"))]
pub fn run(_args: TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this trackletmapper was built without training support; rebuild with `cargo build --release -p trackletmapper --features train`"
    )
}

#[cfg(feature = "train")]
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    imp::run(args)
}

#[cfg(feature = "train")]
mod imp {
    use super::{AugmentConfig, TrainArgs};
    use anyhow::{bail, Context};
    use std::path::PathBuf;

    use serde_json::json;

    use trackletmapper::eval::oracle::{OracleLabeler, OracleVariant};
    use trackletmapper::eval::truth::TruthLabels;
    use trackletmapper::recording::Recording;
    use trackletmapper::segment::baseline::ColourBaseline;
    use trackletmapper::segment::config::{ClassWeights, ModelConfig, TrainConfig};
    use trackletmapper::segment::dataset::{
        load_recording, FrameLabels, LabelDir, LabelStats, LoadOptions, Sample,
    };
    use trackletmapper::segment::export::{export_onnx, sidecar_for, write_model};
    use trackletmapper::segment::train::{train_with, Execution, TrainRun};

    /// What `--labels` names: a label directory (segment's [`LabelDir`]), or one of the
    /// ground-truth ablations that `eval` provides.
    #[derive(Clone, Debug, PartialEq, Eq)]
    pub enum LabelSource {
        /// A label dataset directory (relative paths: relative to each recording).
        Dir(PathBuf),
        /// Dense ground truth.
        Gt,
        /// Ablation: D0-shaped labels from ground-truth footprints (oracle-d0, oracle-d0-paper,
        /// oracle-ego).
        Oracle(OracleVariant),
    }

    impl std::str::FromStr for LabelSource {
        type Err = String;
        fn from_str(s: &str) -> Result<Self, String> {
            if let Some(v) = OracleVariant::ALL.into_iter().find(|v| v.name() == s) {
                return Ok(LabelSource::Oracle(v));
            }
            Ok(match s {
                "gt" => LabelSource::Gt,
                "" => {
                    let oracles: Vec<&str> = OracleVariant::ALL.iter().map(|v| v.name()).collect();
                    return Err(format!(
                        "expected a label directory, gt or one of {}",
                        oracles.join(", ")
                    ));
                }
                dir => LabelSource::Dir(PathBuf::from(dir)),
            })
        }
    }

    impl std::fmt::Display for LabelSource {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            match self {
                LabelSource::Dir(d) => write!(f, "{}", d.display()),
                LabelSource::Gt => f.write_str("gt"),
                LabelSource::Oracle(v) => f.write_str(v.name()),
            }
        }
    }

    fn parse_size(s: &str) -> anyhow::Result<[usize; 2]> {
        let (w, h) = s
            .split_once(['x', 'X'])
            .with_context(|| format!("--size: expected WIDTHxHEIGHT, found {s:?}"))?;
        let w: usize = w
            .trim()
            .parse()
            .with_context(|| format!("--size width {w:?}"))?;
        let h: usize = h
            .trim()
            .parse()
            .with_context(|| format!("--size height {h:?}"))?;
        if w < 8 || h < 8 {
            bail!("--size: width and height must be at least 8, found {w}x{h}");
        }
        Ok([h, w])
    }

    pub fn run(args: TrainArgs) -> anyhow::Result<()> {
        let source: LabelSource = args
            .labels
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--labels: {e}"))?;
        let size = parse_size(&args.size)?;
        if !(args.lr.is_finite() && args.lr > 0.0) {
            bail!("--lr: expected a positive learning rate, found {}", args.lr);
        }
        let augment = if args.no_augment {
            AugmentConfig::none()
        } else {
            AugmentConfig {
                virtual_camera: args.virtual_camera,
                roll_deg: args.roll,
                pitch_deg: args.pitch,
                focal: args.focal,
                height: args.height,
                crop: args.crop,
                crop_min_scale: args.crop_min,
                flip: args.flip,
                blur: args.blur,
                exposure: args.exposure,
                white_balance: args.white_balance,
                shading: args.shading,
                brightness: args.brightness,
                contrast: args.contrast,
                noise: args.noise,
            }
        };
        let mut cfg = TrainConfig {
            epochs: args.epochs,
            batch_size: args.batch_size,
            max_steps: args.max_steps,
            input_size: size,
            seed: args.seed,
            learning_rate: args.lr,
            lr_schedule: args.lr_schedule,
            augment,
            model: ModelConfig {
                width: args.width,
                depth: args.depth,
                upsampling: args.upsampling,
                ..ModelConfig::default()
            },
            ..TrainConfig::default()
        };
        let opts = LoadOptions {
            size,
            stride: args.stride,
        };
        let mut train_set: Vec<Sample> = Vec::new();
        let mut val_set: Vec<Sample> = Vec::new();
        let mut stats = LabelStats::default();
        for path in &args.recordings {
            let rec = Recording::open(path)?;
            let b = args.common.bar(
                rec.camera_times.len().div_ceil(args.stride.max(1)) as u64,
                "labels",
            );
            b.set_message(path.display().to_string());
            let labels: Box<dyn FrameLabels + '_> = match &source {
                LabelSource::Dir(d) => Box::new(LabelDir::open(&rec, d)?),
                LabelSource::Gt => Box::new(TruthLabels::require(
                    &rec,
                    "--labels gt trains on it; pass a label directory such as annotation/d0",
                )?),
                LabelSource::Oracle(v) => Box::new(OracleLabeler::require(&rec, *v)?),
            };
            // Ground truth, where the recording has it, only grades: the labels' agreement
            // with it, the held-out split without --val, the colour baseline.
            let truth = TruthLabels::find(&rec);
            let (mut samples, st) = load_recording(
                &rec,
                labels.as_ref(),
                truth.as_ref().map(|t| t as &dyn FrameLabels),
                &opts,
                &b,
            )?;
            b.finish_and_clear();
            stats.add(&st);
            if args.val.is_empty() {
                let keep = samples.len() - samples.len() / 10;
                val_set.extend(samples.split_off(keep));
            }
            train_set.extend(samples);
        }
        for path in &args.val {
            let rec = Recording::open(path)?;
            let b = args.common.bar(
                rec.camera_times.len().div_ceil(args.stride.max(1)) as u64,
                "val",
            );
            b.set_message(path.display().to_string());
            let truth = TruthLabels::require(
                &rec,
                "--val grades against dense ground-truth labels; leave it out to hold out the last tenth of the training frames",
            )?;
            let (samples, _) = load_recording(&rec, &truth, Some(&truth), &opts, &b)?;
            b.finish_and_clear();
            val_set.extend(samples);
        }
        println!(
            "{} training frames ({} labels: {:.1} % of pixels labelled, {:.2} % of those disagree with ground truth), {} held-out frames",
            train_set.len(),
            source,
            stats.share() * 100.0,
            if stats.labelled > 0 { stats.wrong as f64 * 100.0 / stats.labelled as f64 } else { 0.0 },
            val_set.len()
        );
        cfg.class_weights = args.class_weights.resolve(&stats.per_class);
        if args.class_weights == ClassWeights::Balanced {
            let [o, r, p, c] = cfg.class_weights;
            println!(
                "class weights (median-frequency balanced): obstacle {o:.3}, road {r:.3}, pedestrian {p:.3}, crossing {c:.3}"
            );
        }

        let ckpt = args
            .checkpoint
            .clone()
            .unwrap_or_else(|| args.out.with_extension("ckpt"));
        let b = args.common.bar(0, "train");
        let start = std::time::Instant::now();
        let execution = Execution {
            overlap: !args.no_overlap,
            in_pool: !args.no_pool,
        };
        let run = TrainRun::new(&train_set, &val_set, &cfg, &b).with_checkpoint(&ckpt, args.resume);
        let trained = train_with(&run, &execution)?;
        b.finish_and_clear();
        let wall = start.elapsed().as_secs_f64();

        let onnx = export_onnx(&trained.model, size, &args.out)?;
        let final_val = trained.history.last().and_then(|h| h.validation.clone());
        let baseline = if val_set.iter().any(|s| s.truth.is_some()) {
            let sparse = ColourBaseline::fit(&train_set, false)
                .evaluate(&val_set)
                .report();
            let dense = ColourBaseline::fit(&train_set, true)
                .evaluate(&val_set)
                .report();
            println!("colour baseline (same labels): {}", sparse.one_line());
            println!("colour baseline (dense GT):    {}", dense.one_line());
            Some(json!({ "fit_on_training_labels": sparse, "fit_on_dense_ground_truth": dense }))
        } else {
            None
        };
        let mut sidecar = sidecar_for(size, trained.parameters);
        sidecar.architecture = Some(json!({ "name": "deeplabv3plus-lite", "config": cfg.model }));
        sidecar.training = Some(json!({
            "recordings": args.recordings,
            "validation_recordings": args.val,
            "labels": source.to_string(),
            "class_weights": args.class_weights.to_string(),
            "label_stats": stats,
            "frames": train_set.len(),
            "validation_frames": val_set.len(),
            "config": cfg,
            "steps": trained.steps,
            "train_seconds": trained.train_seconds,
            "steps_per_second": trained.history.iter().map(|h| h.steps).sum::<usize>() as f64 / trained.train_seconds.max(1e-9),
            "wall_seconds": wall,
            "history": trained.history,
        }));
        sidecar.metrics = Some(json!({ "validation": final_val, "colour_baseline": baseline }));
        write_model(&args.out, &onnx, &sidecar)?;
        println!(
            "trained {} steps in {:.1} s ({} parameters) -> {} (+ sidecar {})",
            trained.steps,
            trained.train_seconds,
            trained.parameters,
            args.out.display(),
            trackletmapper::segment::ModelSidecar::path_for(&args.out).display()
        );
        if let Some(v) = final_val {
            println!("held-out: {}", v.one_line());
        }
        Ok(())
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn label_sources_parse() {
            assert_eq!("gt".parse::<LabelSource>(), Ok(LabelSource::Gt));
            for v in OracleVariant::ALL {
                assert_eq!(v.name().parse::<LabelSource>(), Ok(LabelSource::Oracle(v)));
                assert_eq!(LabelSource::Oracle(v).to_string(), v.name());
            }
            assert_eq!(
                "annotation/d0".parse::<LabelSource>(),
                Ok(LabelSource::Dir(PathBuf::from("annotation/d0")))
            );
            assert!("".parse::<LabelSource>().is_err());
        }
    }
}
