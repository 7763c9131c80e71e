//! Configuration of the segmentation model and of training (serialised into checkpoints
//! and the model sidecar, so a run can be reproduced and resumed).

use serde::{Deserialize, Serialize};

/// Size of the DeepLabv3+-style network (see `model` for the layer diagram).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Base width `w`: the encoder has w, 2w, 4w channels at strides 2, 4, 8.
    pub width: usize,
    /// Number of residual atrous blocks at stride 8 (dilations 2, 4, 8, 2, …).
    pub depth: usize,
    /// Dilation rates of the ASPP's 3×3 branches (beside its 1×1 and image-pooling branches).
    pub aspp_rates: Vec<usize>,
    pub aspp_channels: usize,
    /// Channels of the 1×1 projection of the stride-4 skip features.
    pub skip_channels: usize,
    pub decoder_channels: usize,
    /// How every bilinear upsampling maps output pixels to input pixels. Files written before
    /// this field existed upsampled with aligned corners.
    #[serde(default = "Upsampling::aligned_corners")]
    pub upsampling: Upsampling,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            width: 16,
            depth: 2,
            aspp_rates: vec![3, 6],
            aspp_channels: 48,
            skip_channels: 16,
            decoder_channels: 48,
            upsampling: Upsampling::HalfPixel,
        }
    }
}

/// The coordinate mapping of bilinear upsampling (ONNX Resize's
/// `coordinate_transformation_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Upsampling {
    /// Output pixel centres sit where they sit in the input image: `x_in = (x_out + ½)/s − ½`
    /// (PyTorch's `align_corners=False`, DeepLabv3+'s own). A feature stays over the pixels
    /// it was computed from.
    HalfPixel,
    /// The corner pixels of input and output coincide: `x_in = x_out · (n_in − 1)/(n_out − 1)`.
    /// At stride 8 → 1 this shifts features by up to 7 px towards the bottom-right, by an
    /// amount that depends on the position, which no convolution can undo. burn's default,
    /// and every model trained before session 17.
    AlignCorners,
}

impl Upsampling {
    /// The mapping of files written before [`ModelConfig::upsampling`] existed.
    pub fn aligned_corners() -> Self {
        Upsampling::AlignCorners
    }
}

impl std::str::FromStr for Upsampling {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "half-pixel" => Ok(Upsampling::HalfPixel),
            "align-corners" => Ok(Upsampling::AlignCorners),
            other => Err(format!(
                "expected half-pixel or align-corners, found {other:?}"
            )),
        }
    }
}

impl std::fmt::Display for Upsampling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Upsampling::HalfPixel => "half-pixel",
            Upsampling::AlignCorners => "align-corners",
        })
    }
}

/// Data augmentation, applied on the fly with a seeded RNG per (epoch, sample); what each
/// does is in [`super::augment`]. Ranges are symmetric: a draw is `U(−a, a)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Probability of a virtual camera (needs the recording's calibration).
    pub virtual_camera: f32,
    /// Virtual camera roll (degrees).
    pub roll_deg: f32,
    /// Virtual camera pitch (degrees).
    pub pitch_deg: f32,
    /// Virtual focal length: scale `1 + U(−f, f)` (field of view).
    pub focal: f32,
    /// Virtual camera height above the ground: scale `1 + U(−h, h)`.
    pub height: f32,
    /// Random crop probability; a crop keeps `U(crop_min_scale, 1)` of each side and is
    /// resized back to the training resolution.
    pub crop: f32,
    pub crop_min_scale: f32,
    /// Probability of a horizontal flip.
    pub flip: f32,
    /// Probability of a blur (one or two passes of a [1 2 1] kernel).
    pub blur: f32,
    /// Uneven light: a smooth gain field with log-gains `U(−s, s)` on a 3×3 grid. Files
    /// written before it existed were trained without it (0), whatever today's default.
    #[serde(default)]
    pub shading: f32,
    /// Exposure: gamma `exp(U(−e, e))`.
    pub exposure: f32,
    /// White balance: red and blue gains `1 + U(−w, w)`.
    pub white_balance: f32,
    /// Brightness jitter: add `U(−b, b)·255`.
    pub brightness: f32,
    /// Contrast jitter: scale around the mean by `U(1−c, 1+c)`.
    pub contrast: f32,
    /// Sensor noise: Gaussian with σ = `U(0, n)·255`.
    pub noise: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            virtual_camera: 0.7,
            roll_deg: 3.0,
            pitch_deg: 4.0,
            focal: 0.15,
            height: 0.3,
            crop: 0.5,
            crop_min_scale: 0.7,
            flip: 0.5,
            blur: 0.3,
            shading: 0.3,
            exposure: 0.35,
            white_balance: 0.12,
            brightness: 0.15,
            contrast: 0.2,
            noise: 0.03,
        }
    }
}

impl AugmentConfig {
    /// No augmentation at all.
    pub fn none() -> Self {
        AugmentConfig {
            virtual_camera: 0.0,
            roll_deg: 0.0,
            pitch_deg: 0.0,
            focal: 0.0,
            height: 0.0,
            crop: 0.0,
            crop_min_scale: 1.0,
            flip: 0.0,
            blur: 0.0,
            shading: 0.0,
            exposure: 0.0,
            white_balance: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            noise: 0.0,
        }
    }
}

/// Optimisation settings. Optimiser, schedule and class weights are the paper's; 20 epochs at
/// 160×120 fit the 10-minute budget on 2 cores (docs/BENCHMARKS.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    /// Stop after this many optimisation steps in total (0 = no limit); for smoke tests.
    pub max_steps: usize,
    pub learning_rate: f64,
    pub beta1: f32,
    pub beta2: f32,
    /// Exponential decay per epoch: `lr_e = lr · decay^e` (with [`LrSchedule::Exponential`]).
    pub lr_decay: f64,
    /// How the learning rate falls over the run. Files written before this field existed
    /// were trained with the paper's exponential decay.
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Training resolution `[height, width]` (the exported model's input size).
    pub input_size: [usize; 2],
    pub seed: u64,
    /// Cross-entropy weight per train id (Obstacle, Road, Pedestrian, Crossing).
    pub class_weights: [f32; 4],
    pub augment: AugmentConfig,
    pub model: ModelConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 20,
            batch_size: 8,
            max_steps: 0,
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            lr_decay: 0.9,
            lr_schedule: LrSchedule::Exponential,
            input_size: [120, 160],
            seed: 7,
            class_weights: [0.2, 1.0, 1.0, 5.0],
            augment: AugmentConfig::default(),
            model: ModelConfig::default(),
        }
    }
}

/// The learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// The paper's (supplement: exponential decay, rate 0.9): `lr · decay^epoch`, constant
    /// within an epoch.
    #[default]
    Exponential,
    /// Cosine annealing per step (Loshchilov & Hutter 2017, no restarts):
    /// `lr · ½ (1 + cos(π t / T))` at step `t` of `T`, reaching 0 at the last step.
    Cosine,
}

impl std::str::FromStr for LrSchedule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exponential" => Ok(LrSchedule::Exponential),
            "cosine" => Ok(LrSchedule::Cosine),
            other => Err(format!("expected exponential or cosine, found {other:?}")),
        }
    }
}

impl std::fmt::Display for LrSchedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LrSchedule::Exponential => "exponential",
            LrSchedule::Cosine => "cosine",
        })
    }
}

impl TrainConfig {
    /// The learning rate of optimisation step `step` (0-based) of `total_steps`, in `epoch`.
    pub fn learning_rate_at(&self, epoch: usize, step: usize, total_steps: usize) -> f64 {
        match self.lr_schedule {
            LrSchedule::Exponential => self.learning_rate * self.lr_decay.powi(epoch as i32),
            LrSchedule::Cosine => {
                let progress = step as f64 / total_steps.max(1) as f64;
                self.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
            }
        }
    }
}

/// How `train` weighs the classes in its cross-entropy (`--class-weights`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClassWeights {
    /// One weight per train id (Obstacle, Road, Pedestrian, Crossing).
    Fixed([f32; 4]),
    /// Median-frequency balancing (Eigen & Fergus 2015), from the training labels: see
    /// [`median_frequency_weights`].
    Balanced,
}

impl ClassWeights {
    /// The weights for a training set with `labelled[c]` pixels labelled as class `c`.
    pub fn resolve(self, labelled: &[u64; 4]) -> [f32; 4] {
        match self {
            ClassWeights::Fixed(w) => w,
            ClassWeights::Balanced => median_frequency_weights(labelled),
        }
    }
}

impl std::fmt::Display for ClassWeights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClassWeights::Fixed([o, r, p, c]) => write!(f, "{o},{r},{p},{c}"),
            ClassWeights::Balanced => f.write_str("balanced"),
        }
    }
}

impl std::str::FromStr for ClassWeights {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "balanced" {
            return Ok(ClassWeights::Balanced);
        }
        let expected = "expected `balanced` or four non-negative weights O,R,P,C (Obstacle, Road, Pedestrian, Crossing)";
        let parts: Vec<&str> = s.split(',').collect();
        let mut w = [0f32; 4];
        if parts.len() != w.len() {
            return Err(format!("{expected}, found {s:?}"));
        }
        for (slot, part) in w.iter_mut().zip(&parts) {
            *slot = match part.trim().parse::<f32>() {
                Ok(v) if v.is_finite() && v >= 0.0 => v,
                _ => return Err(format!("{expected}, found {part:?} in {s:?}")),
            };
        }
        if w.iter().all(|&v| v == 0.0) {
            return Err(format!("{expected}, found only zeros"));
        }
        Ok(ClassWeights::Fixed(w))
    }
}

/// Median-frequency balancing: `w_c = median(f) / f_c`, where `f_c` is class `c`'s share of
/// the labelled training pixels and the median runs over the classes that have labels (the
/// mean of the middle two for an even count, as numpy's). A class without labels gets 0: it
/// never appears in the loss. Sparse automatic labels need it most: footprints label a
/// class in proportion to the traffic seen, not to its area (of D0's labelled pixels 1.6 %
/// are Road, 77 % Obstacle).
pub fn median_frequency_weights(labelled: &[u64; 4]) -> [f32; 4] {
    let mut present: Vec<u64> = labelled.iter().copied().filter(|&n| n > 0).collect();
    present.sort_unstable();
    let median = match present.len() {
        0 => return [1.0; 4],
        n if n % 2 == 1 => present[n / 2] as f64,
        n => (present[n / 2 - 1] + present[n / 2]) as f64 / 2.0,
    };
    labelled.map(|n| {
        if n == 0 {
            0.0
        } else {
            (median / n as f64) as f32
        }
    })
}

/// A small deterministic RNG (SplitMix64): the same seed gives the same augmentations and
/// shuffles on every machine.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitMix64 {
    pub state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// A stream derived from a seed and two indices (epoch, sample).
    pub fn derived(seed: u64, a: u64, b: u64) -> Self {
        let mut r = SplitMix64::new(
            seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        );
        r.next_u64();
        r
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next_f32()
    }

    /// Uniform integer in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 11) as u128 * n as u128) >> 53) as usize
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_config_from_before_the_upsampling_field_reads_as_aligned_corners() {
        let old = r#"{"width":16,"depth":2,"aspp_rates":[3,6],"aspp_channels":48,
                      "skip_channels":16,"decoder_channels":48}"#;
        let config: ModelConfig = serde_json::from_str(old).expect("old config");
        assert_eq!(config.upsampling, Upsampling::AlignCorners);
        let round_trip: ModelConfig =
            serde_json::from_str(&serde_json::to_string(&ModelConfig::default()).expect("json"))
                .expect("new config");
        assert_eq!(round_trip, ModelConfig::default());
        for mode in [Upsampling::HalfPixel, Upsampling::AlignCorners] {
            assert_eq!(mode.to_string().parse::<Upsampling>(), Ok(mode));
        }
        assert!("bicubic".parse::<Upsampling>().is_err());
    }

    #[test]
    fn median_frequency_weights_match_numpy() {
        // numpy: f = n / n.sum(); np.median(f[f > 0]) / f  (the shares' scale cancels)
        let w = median_frequency_weights(&[600, 10, 300, 90]);
        let expected = [195.0 / 600.0, 195.0 / 10.0, 195.0 / 300.0, 195.0 / 90.0];
        for (a, b) in w.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{w:?}");
        }
        assert_eq!(
            median_frequency_weights(&[5, 0, 20, 0]),
            [2.5, 0.0, 0.625, 0.0]
        );
        assert_eq!(median_frequency_weights(&[0; 4]), [1.0; 4]);
    }

    #[test]
    fn class_weights_parse_or_say_what_was_expected() {
        assert_eq!(
            "balanced".parse::<ClassWeights>(),
            Ok(ClassWeights::Balanced)
        );
        assert_eq!(
            "0.2, 1,1,5".parse::<ClassWeights>(),
            Ok(ClassWeights::Fixed([0.2, 1.0, 1.0, 5.0]))
        );
        for bad in ["1,2,3", "1,2,3,x", "1,-2,3,4", "0,0,0,0", "1,2,3,inf"] {
            let err = bad.parse::<ClassWeights>().unwrap_err();
            assert!(err.contains("expected `balanced` or four"), "{bad}: {err}");
        }
    }

    #[test]
    fn exponential_schedule_is_the_papers_per_epoch_decay() {
        let cfg = TrainConfig::default();
        assert_eq!(cfg.lr_schedule, LrSchedule::Exponential);
        for (epoch, step) in [(0, 0), (0, 74), (3, 300), (19, 1499)] {
            let want = 1e-3 * 0.9f64.powi(epoch as i32);
            assert_eq!(cfg.learning_rate_at(epoch, step, 1500), want);
        }
    }

    #[test]
    fn cosine_schedule_falls_from_the_base_rate_to_zero() {
        let cfg = TrainConfig {
            lr_schedule: LrSchedule::Cosine,
            ..TrainConfig::default()
        };
        assert_eq!(cfg.learning_rate_at(0, 0, 1000), 1e-3);
        assert!((cfg.learning_rate_at(5, 500, 1000) - 0.5e-3).abs() < 1e-15);
        assert!(cfg.learning_rate_at(9, 1000, 1000).abs() < 1e-15);
        let rates: Vec<f64> = (0..=1000)
            .map(|t| cfg.learning_rate_at(0, t, 1000))
            .collect();
        assert!(rates.windows(2).all(|w| w[1] <= w[0]), "not monotone");
        // Past the end (a resumed run with more epochs) it stays at zero, never rises.
        assert!(cfg.learning_rate_at(9, 1200, 1000).abs() < 1e-15);
    }

    #[test]
    fn configs_written_before_the_schedule_field_read_as_exponential() {
        let mut json = serde_json::to_value(TrainConfig {
            lr_schedule: LrSchedule::Cosine,
            ..TrainConfig::default()
        })
        .expect("serialise");
        assert_eq!(json["lr_schedule"], "cosine");
        json.as_object_mut().expect("object").remove("lr_schedule");
        let old: TrainConfig = serde_json::from_value(json).expect("old config");
        assert_eq!(old.lr_schedule, LrSchedule::Exponential);
        assert_eq!("cosine".parse::<LrSchedule>(), Ok(LrSchedule::Cosine));
        assert!("linear".parse::<LrSchedule>().is_err());
    }

    #[test]
    fn configs_written_before_shading_existed_read_without_it() {
        let cfg = TrainConfig::default();
        assert!(cfg.augment.shading > 0.0, "on by default");
        let mut json = serde_json::to_value(&cfg).expect("serialise");
        json["augment"]
            .as_object_mut()
            .expect("object")
            .remove("shading");
        let old: TrainConfig = serde_json::from_value(json).expect("old config");
        assert_eq!(old.augment.shading, 0.0);
        assert_eq!(old.augment.blur, cfg.augment.blur);
    }
}
