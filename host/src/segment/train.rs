//! Training on the CPU with `burn` (flex backend + autodiff).
//!
//! Loss: the per-pixel weighted cross-entropy of the paper's supplement,
//! `L = −Σ_i α_{y_i} log p̂_{y_i}(x_i) / Σ_i α_{y_i}` over labelled pixels (PyTorch's
//! `CrossEntropyLoss(weight=α, ignore_index=255)` with mean reduction); Unknown (255) has
//! weight 0. The one-hot weight tensor is built on the host, so the graph is just
//! `log_softmax · W` summed.
//!
//! Optimiser: Adam (lr 1e-3, β = (0.9, 0.999), ε = 1e-8 as in PyTorch), learning rate
//! [`TrainConfig::learning_rate_at`] (the paper's `lr · 0.9^epoch`, or cosine annealing).
//! Deterministic: the device is seeded, the per-epoch shuffle and every augmentation draw
//! from [`SplitMix64`] streams derived from (seed, epoch, sample).
//!
//! Checkpoints: after every completed epoch `e`, `CKPT/model-e.bpk` and `CKPT/optim-e.bpk`
//! (burnpack); once `e`'s validation is in (it runs beside the next epoch's steps),
//! `CKPT/state.json` naming `e`. Each file is atomic and the state is written last, so an
//! interrupted run never pairs weights and state of different epochs. `resume` restarts
//! after the last epoch `state.json` names (an interruption costs at most two epochs) and
//! gives the same weights as an uninterrupted run.
//!
//! Schedule ([`Execution`]): the loop runs on a rayon worker, so the backend's parallel ops
//! start on the calling thread rather than being handed to the pool and waited for; the next
//! batch is prepared as a rayon task during the current step; an epoch's validation runs
//! beside the next epoch's steps (its batches concurrently), filling the time the backend's
//! single-threaded parts leave a core idle. None of it changes a number (a test compares with
//! the sequential schedule).
//! `TRACKLETMAPPER_TRAIN_PROFILE=1` prints per epoch where the time went.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::store::ModuleRecord;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::NUM_CLASSES;

use super::augment::augment;
use super::config::{SplitMix64, TrainConfig};
use super::dataset::Sample;
use super::metrics::{Confusion, MetricsReport};
use super::model::SurfaceNet;
use super::{Normalisation, SegmentError};

/// One epoch's record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    /// The learning rate of the epoch's first step.
    pub learning_rate: f64,
    pub mean_loss: f64,
    pub steps: usize,
    pub seconds: f64,
    pub validation: Option<MetricsReport>,
}

/// What `state.json` in a checkpoint holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointState {
    pub config: TrainConfig,
    pub epochs_done: usize,
    pub steps_done: usize,
    pub history: Vec<EpochRecord>,
}

/// The result of [`train`].
pub struct Trained {
    pub model: SurfaceNet,
    pub history: Vec<EpochRecord>,
    pub steps: usize,
    /// Wall-clock seconds spent in optimisation steps (this process only).
    pub train_seconds: f64,
    pub parameters: usize,
}

fn ckpt_err(path: &Path, e: impl std::fmt::Display) -> SegmentError {
    SegmentError::Checkpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The training device: flex CPU backend with autodiff.
pub fn train_device() -> Device {
    Device::flex().autodiff()
}

/// Builds the input tensor and the one-hot loss-weight tensor of a batch. Returns the sum
/// of weights (0 = nothing labelled).
fn make_batch(
    samples: &[&Sample],
    cfg: &TrainConfig,
    epoch: usize,
    indices: &[usize],
    norm: &Normalisation,
) -> (Vec<f32>, Vec<f32>, f64) {
    let [h, w] = cfg.input_size;
    let plane = h * w;
    let n = samples.len();
    let mut x = vec![0f32; n * 3 * plane];
    let mut wt = vec![0f32; n * NUM_CLASSES * plane];
    let sums: Vec<f64> = x
        .par_chunks_mut(3 * plane)
        .zip(wt.par_chunks_mut(NUM_CLASSES * plane))
        .zip(samples.par_iter().zip(indices.par_iter()))
        .map(|((xd, wd), (s, &idx))| {
            let mut rng = SplitMix64::derived(cfg.seed, epoch as u64 + 1, idx as u64);
            let (rgb, labels) = augment(s, &cfg.augment, &mut rng);
            norm.to_chw(&rgb, w, h, xd);
            let mut sum = 0f64;
            for (p, &l) in labels.iter().enumerate() {
                if let Some(&alpha) = cfg.class_weights.get(l as usize) {
                    wd[l as usize * plane + p] = alpha;
                    sum += alpha as f64;
                }
            }
            sum
        })
        .collect();
    (x, wt, sums.iter().sum())
}

/// Argmax predictions of `model` (validation mode) for `samples`, in batches.
///
/// The batches run concurrently (rayon): the backend leaves parts of each op to one thread
/// (layout copies, element-wise maps), and a second batch in flight fills the other core.
/// In validation mode every image's prediction is independent of the others, so the result
/// does not depend on the schedule.
pub fn predict_samples(
    model: &SurfaceNet,
    samples: &[Sample],
    batch: usize,
    norm: &Normalisation,
) -> Vec<Vec<u8>> {
    let device = Device::flex();
    let model = model.valid().to_device(&device);
    let per_chunk: Vec<Vec<Vec<u8>>> = samples
        .par_chunks(batch.max(1))
        .map(|chunk| predict_chunk(&model, chunk, norm, &device))
        .collect();
    per_chunk.into_iter().flatten().collect()
}

fn predict_chunk(
    model: &SurfaceNet,
    chunk: &[Sample],
    norm: &Normalisation,
    device: &Device,
) -> Vec<Vec<u8>> {
    let (h, w) = (chunk[0].height, chunk[0].width);
    let plane = h * w;
    let mut x = vec![0f32; chunk.len() * 3 * plane];
    x.par_chunks_mut(3 * plane)
        .zip(chunk.par_iter())
        .for_each(|(d, s)| norm.to_chw(&s.rgb, w, h, d));
    let input = Tensor::<4>::from_data(TensorData::new(x, [chunk.len(), 3, h, w]), device);
    let pred = model.forward(input).argmax(1);
    let data: Vec<i64> = pred
        .into_data()
        .convert::<i64>()
        .try_to_vec::<i64>()
        .unwrap_or_default();
    data.chunks(plane)
        .take(chunk.len())
        .map(|p| p.iter().map(|&v| v as u8).collect())
        .collect()
}

/// Confusion of `model` on the ground truth of `samples`.
pub fn evaluate(
    model: &SurfaceNet,
    samples: &[Sample],
    batch: usize,
    norm: &Normalisation,
) -> Confusion {
    let with_gt: Vec<Sample> = samples
        .iter()
        .filter(|s| s.truth.is_some())
        .cloned()
        .collect();
    let preds = predict_samples(model, &with_gt, batch, norm);
    let mut c = Confusion::new();
    for (s, p) in with_gt.iter().zip(preds) {
        if let Some(gt) = &s.truth {
            c.add_frame(gt, &p);
        }
    }
    c
}

/// One training run: the data, the configuration, and where to checkpoint.
#[derive(Clone, Copy)]
pub struct TrainRun<'a> {
    /// Training samples (labels).
    pub train: &'a [Sample],
    /// Validation samples (ground truth), evaluated after every epoch.
    pub val: &'a [Sample],
    pub cfg: &'a TrainConfig,
    /// With a directory, state is saved there after each epoch.
    pub checkpoint: Option<&'a Path>,
    /// Load the state saved in `checkpoint` first, if there is one.
    pub resume: bool,
    pub progress: &'a indicatif::ProgressBar,
}

impl<'a> TrainRun<'a> {
    /// A run without checkpoints.
    pub fn new(
        train: &'a [Sample],
        val: &'a [Sample],
        cfg: &'a TrainConfig,
        progress: &'a indicatif::ProgressBar,
    ) -> TrainRun<'a> {
        TrainRun {
            train,
            val,
            cfg,
            checkpoint: None,
            resume: false,
            progress,
        }
    }

    /// Checkpoints in `dir`, resuming from the state saved there if `resume`.
    pub fn with_checkpoint(self, dir: &'a Path, resume: bool) -> TrainRun<'a> {
        TrainRun {
            checkpoint: Some(dir),
            resume,
            ..self
        }
    }
}

/// Trains a model on `run.train` and validates on `run.val` after every epoch, with the
/// default [`Execution`].
pub fn train(run: &TrainRun) -> Result<Trained, SegmentError> {
    train_with(run, &Execution::default())
}

/// How [`train_with`] schedules its work; none of it changes the weights.
#[derive(Clone, Debug)]
pub struct Execution {
    /// Prepare (augment, normalise) the next batch while the current step runs, and validate
    /// an epoch while the next one's steps run.
    pub overlap: bool,
    /// Run the training loop on a rayon worker thread.
    pub in_pool: bool,
}

impl Default for Execution {
    fn default() -> Self {
        Execution {
            overlap: true,
            in_pool: true,
        }
    }
}

/// [`train`] with an explicit [`Execution`] (tests compare the schedules).
pub fn train_with(run: &TrainRun, execution: &Execution) -> Result<Trained, SegmentError> {
    if execution.in_pool {
        // On a rayon worker, each of the backend's parallel ops starts at once on this
        // thread instead of being handed to the pool and waited for.
        rayon::scope(|_| train_inner(run, execution))
    } else {
        train_inner(run, execution)
    }
}

fn train_inner(run: &TrainRun, execution: &Execution) -> Result<Trained, SegmentError> {
    let TrainRun {
        train,
        val,
        cfg,
        checkpoint,
        resume,
        progress,
    } = *run;
    if train.is_empty() {
        return Err(SegmentError::Train("no training frames".into()));
    }
    let [h, w] = cfg.input_size;
    if let Some(s) = train
        .iter()
        .chain(val)
        .find(|s| s.width != w || s.height != h)
    {
        return Err(SegmentError::Train(format!(
            "{}: sample is {}×{}, the training resolution is {w}×{h}",
            s.origin, s.width, s.height
        )));
    }
    if let Some(dir) = checkpoint {
        // Temp files of a training run killed while checkpointing.
        crate::fsutil::remove_stale_temps(dir)?;
    }
    let norm = Normalisation::default();
    let device = train_device();
    device.seed(cfg.seed);
    let mut model = SurfaceNet::new(&cfg.model, &device);
    let parameters = model.num_params();
    let mut optim = AdamConfig::new()
        .with_beta_1(cfg.beta1)
        .with_beta_2(cfg.beta2)
        .with_epsilon(1e-8)
        .init();
    let mut state = CheckpointState {
        config: cfg.clone(),
        epochs_done: 0,
        steps_done: 0,
        history: Vec::new(),
    };
    if let (Some(dir), true) = (checkpoint, resume) {
        let state_path = dir.join("state.json");
        if state_path.is_file() {
            let text =
                std::fs::read_to_string(&state_path).map_err(|e| ckpt_err(&state_path, e))?;
            let saved: CheckpointState =
                serde_json::from_str(&text).map_err(|e| ckpt_err(&state_path, e))?;
            // Stopping criteria may change between runs ("train 4 more epochs"); everything
            // that shapes the trajectory of the weights must not.
            let comparable = |c: &TrainConfig| TrainConfig {
                epochs: 0,
                max_steps: 0,
                ..c.clone()
            };
            if comparable(&saved.config) != comparable(cfg) {
                return Err(ckpt_err(
                    &state_path,
                    "was written with a different training configuration; delete the checkpoint or train with the same options",
                ));
            }
            let mpath = dir.join(format!("model-{:03}.bpk", saved.epochs_done));
            let bytes = std::fs::read(&mpath).map_err(|e| ckpt_err(&mpath, e))?;
            let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
                .map_err(|e| ckpt_err(&mpath, e))?;
            model = model
                .try_load_record(record)
                .map_err(|e| ckpt_err(&mpath, format!("{e:?}")))?;
            let opath = dir.join(format!("optim-{:03}.bpk", saved.epochs_done));
            let bytes = std::fs::read(&opath).map_err(|e| ckpt_err(&opath, e))?;
            optim = optim
                .from_bytes(Bytes::from_bytes_vec(bytes))
                .map_err(|e| ckpt_err(&opath, e))?;
            state = CheckpointState {
                config: cfg.clone(),
                ..saved
            };
        }
    }
    let steps_per_epoch = train.len().div_ceil(cfg.batch_size.max(1));
    let total_steps = if cfg.max_steps > 0 {
        cfg.max_steps.min(steps_per_epoch * cfg.epochs)
    } else {
        steps_per_epoch * cfg.epochs
    };
    progress.set_length(total_steps as u64);
    progress.set_position(state.steps_done.min(total_steps) as u64);
    let mut train_seconds = 0.0;
    let profile = std::env::var_os("TRACKLETMAPPER_TRAIN_PROFILE").is_some();
    let has_truth = val.iter().any(|s| s.truth.is_some());
    let mut steps_done = state.steps_done;
    // The last finished epoch, waiting for its validation (which runs beside the next
    // epoch's steps); it is recorded and its checkpoint completed once that is known.
    let mut pending: Option<PendingEpoch> = None;
    let validate = |p: &PendingEpoch| {
        let t0 = Instant::now();
        let report = has_truth.then(|| evaluate(&p.model, val, cfg.batch_size, &norm).report());
        (report, t0.elapsed().as_secs_f64())
    };
    for epoch in state.epochs_done..cfg.epochs {
        if cfg.max_steps > 0 && steps_done >= cfg.max_steps {
            break;
        }
        let validate_pending = || pending.as_ref().map(validate);
        let epoch_run = EpochRun {
            train,
            cfg,
            epoch,
            steps_done,
            total_steps,
            norm: &norm,
            device: &device,
            overlap: execution.overlap,
            progress,
        };
        let optim_ref = &mut optim;
        let steps = move || epoch_run.run(model, optim_ref);
        // The validation only reads the previous epoch's weights, so running it beside the
        // steps changes no number; the steps stay on this thread (the critical path).
        let (outcome, validation) = if execution.overlap {
            rayon::join(steps, validate_pending)
        } else {
            let validation = validate_pending();
            (steps(), validation)
        };
        if let (Some(p), Some(validation)) = (pending.take(), validation) {
            commit(p, validation, &mut state, checkpoint, profile, progress)?;
        }
        let (trained, done) = outcome?;
        model = trained;
        train_seconds += done.seconds;
        let learning_rate = cfg.learning_rate_at(epoch, steps_done, total_steps);
        steps_done += done.attempted;
        let finished = done.attempted == steps_per_epoch;
        let record = EpochRecord {
            epoch,
            learning_rate,
            mean_loss: done.loss_sum / done.steps.max(1) as f64,
            steps: done.steps,
            seconds: done.seconds,
            validation: None,
        };
        if let (Some(dir), true) = (checkpoint, finished) {
            // The weights now; state.json, which makes the checkpoint count, once the
            // validation is in.
            save_weights(dir, epoch + 1, &model, &optim)?;
        }
        pending = Some(PendingEpoch {
            record,
            model: model.valid(),
            steps_done,
            finished,
            profile: done.profile,
        });
        if !finished {
            // A partial epoch (max_steps) is not checkpointed: resume restarts epochs whole.
            break;
        }
    }
    if let Some(p) = pending.take() {
        let validation = validate(&p);
        commit(p, validation, &mut state, checkpoint, profile, progress)?;
    }
    Ok(Trained {
        model: model.valid(),
        history: state.history,
        steps: state.steps_done,
        train_seconds,
        parameters,
    })
}

/// A finished epoch whose validation has not run yet.
struct PendingEpoch {
    /// The epoch's record, without its validation.
    record: EpochRecord,
    /// The weights at the end of the epoch (validation mode).
    model: SurfaceNet,
    steps_done: usize,
    /// Whether the epoch ran all its steps (a `max_steps` run stops inside one).
    finished: bool,
    profile: StepProfile,
}

/// Records a finished epoch with its validation; for a whole epoch, completes its
/// checkpoint (state.json).
fn commit(
    mut p: PendingEpoch,
    (validation, validation_seconds): (Option<MetricsReport>, f64),
    state: &mut CheckpointState,
    checkpoint: Option<&Path>,
    profile: bool,
    progress: &indicatif::ProgressBar,
) -> Result<(), SegmentError> {
    if let Some(report) = &validation {
        progress.println(format!(
            "epoch {:>2}: loss {:.4}, val {}",
            p.record.epoch + 1,
            p.record.mean_loss,
            report.one_line()
        ));
    }
    p.record.validation = validation;
    p.profile.validation = validation_seconds;
    if profile {
        // Straight to stderr: a hidden bar (no terminal) drops `println`.
        let line = p.profile.line(p.record.epoch, p.record.seconds);
        progress.suspend(|| eprintln!("{line}"));
    }
    let epoch = p.record.epoch;
    state.history.push(p.record);
    state.steps_done = p.steps_done;
    if p.finished {
        state.epochs_done = epoch + 1;
        if let Some(dir) = checkpoint {
            save_state(dir, state)?;
        }
    }
    Ok(())
}

/// What one epoch's steps need.
struct EpochRun<'a> {
    train: &'a [Sample],
    cfg: &'a TrainConfig,
    epoch: usize,
    /// Steps done before this epoch.
    steps_done: usize,
    total_steps: usize,
    norm: &'a Normalisation,
    device: &'a Device,
    overlap: bool,
    progress: &'a indicatif::ProgressBar,
}

/// What one epoch's steps did.
struct EpochSteps {
    /// Steps taken, counting batches without labels (skipped, no update).
    attempted: usize,
    /// Steps that updated the weights.
    steps: usize,
    loss_sum: f64,
    seconds: f64,
    profile: StepProfile,
}

impl EpochRun<'_> {
    fn run(
        self,
        mut model: SurfaceNet,
        optim: &mut burn::optim::ModuleOptimizer,
    ) -> Result<(SurfaceNet, EpochSteps), SegmentError> {
        let EpochRun {
            train,
            cfg,
            epoch,
            steps_done,
            total_steps,
            norm,
            device,
            overlap,
            progress,
        } = self;
        let [h, w] = cfg.input_size;
        let mut order: Vec<usize> = (0..train.len()).collect();
        SplitMix64::derived(cfg.seed, epoch as u64 + 1, u64::MAX).shuffle(&mut order);
        let start = Instant::now();
        let mut done = EpochSteps {
            attempted: 0,
            steps: 0,
            loss_sum: 0.0,
            seconds: 0.0,
            profile: StepProfile::default(),
        };
        let batches: Vec<&[usize]> = order.chunks(cfg.batch_size.max(1)).collect();
        let remaining = if cfg.max_steps > 0 {
            cfg.max_steps.saturating_sub(steps_done)
        } else {
            usize::MAX
        };
        let batches = &batches[..batches.len().min(remaining)];
        let prepare = |idx: &[usize]| {
            let t0 = Instant::now();
            let batch: Vec<&Sample> = idx.iter().map(|&i| &train[i]).collect();
            let prepared = make_batch(&batch, cfg, epoch, idx, norm);
            (prepared, t0.elapsed().as_secs_f64())
        };
        let mut next = batches.first().map(|idx| prepare(idx));
        done.profile.batch_in_line += next.as_ref().map_or(0.0, |(_, s)| *s);
        for k in 0..batches.len() {
            let Some(((x, wt, wsum), batch_seconds)) = next.take() else {
                break;
            };
            done.profile.batch += batch_seconds;
            let following = batches.get(k + 1).copied();
            let mut prepared = None;
            let step = steps_done + done.attempted;
            // The next batch is prepared while this step runs (another rayon worker picks
            // it up); it depends only on (seed, epoch, indices), so the weights are the same
            // as when it is prepared afterwards.
            let outcome = rayon::in_place_scope(|scope| {
                if let (Some(idx), true) = (following, overlap) {
                    let slot = &mut prepared;
                    let prepare = &prepare;
                    scope.spawn(move |_| *slot = Some(prepare(idx)));
                }
                if wsum <= 0.0 {
                    return Ok(None);
                }
                let n = x.len() / (3 * h * w);
                let input = Tensor::<4>::from_data(TensorData::new(x, [n, 3, h, w]), device);
                let weights =
                    Tensor::<4>::from_data(TensorData::new(wt, [n, NUM_CLASSES, h, w]), device);
                let t0 = Instant::now();
                let logp = log_softmax(model.forward(input), 1);
                let loss = (logp * weights).sum().neg().div_scalar(wsum as f32);
                done.profile.forward += t0.elapsed().as_secs_f64();
                let loss_value = loss
                    .to_data()
                    .try_to_vec::<f32>()
                    .ok()
                    .and_then(|v| v.first().copied())
                    .unwrap_or(f32::NAN);
                if !loss_value.is_finite() {
                    return Err(SegmentError::Train(format!(
                        "loss became {loss_value} at epoch {epoch}, step {}",
                        step + 1
                    )));
                }
                let t0 = Instant::now();
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                done.profile.backward += t0.elapsed().as_secs_f64();
                Ok(Some((loss_value, grads)))
            });
            if !overlap {
                prepared = following.map(prepare);
                done.profile.batch_in_line += prepared.as_ref().map_or(0.0, |(_, s)| *s);
            }
            next = prepared;
            done.attempted += 1;
            progress.inc(1);
            if let Some((loss_value, grads)) = outcome? {
                let t0 = Instant::now();
                let lr = cfg.learning_rate_at(epoch, step, total_steps);
                model = optim.step(lr, model, grads);
                done.profile.optim += t0.elapsed().as_secs_f64();
                done.loss_sum += loss_value as f64;
                done.steps += 1;
                progress.set_message(format!(
                    "epoch {}/{} loss {loss_value:.4}",
                    epoch + 1,
                    cfg.epochs
                ));
            }
        }
        done.seconds = start.elapsed().as_secs_f64();
        Ok((model, done))
    }
}

/// Seconds per part of the training loop in one epoch (printed with
/// `TRACKLETMAPPER_TRAIN_PROFILE=1`; flex runs eagerly, so each span is the work itself).
#[derive(Default)]
struct StepProfile {
    /// Batch preparation, wherever it ran.
    batch: f64,
    /// The part of `batch` the steps waited for: the first batch, and every batch with
    /// `--no-overlap` (the others are prepared by another worker beside a step).
    batch_in_line: f64,
    forward: f64,
    backward: f64,
    optim: f64,
    validation: f64,
}

impl StepProfile {
    fn line(&self, epoch: usize, epoch_seconds: f64) -> String {
        let other = epoch_seconds - self.batch_in_line - self.forward - self.backward - self.optim;
        format!(
            "profile epoch {:>2}: batch {:.2} s ({:.2} s in line), forward {:.2} s, backward {:.2} s, optimiser {:.2} s, other {:.2} s (epoch {:.2} s); validation {:.2} s",
            epoch + 1,
            self.batch,
            self.batch_in_line,
            self.forward,
            self.backward,
            self.optim,
            other,
            epoch_seconds,
            self.validation
        )
    }
}

/// The first half of a checkpoint: the weights and optimiser state after `epochs_done`
/// epochs. They count once [`save_state`] names the epoch.
fn save_weights(
    dir: &Path,
    epochs_done: usize,
    model: &SurfaceNet,
    optim: &burn::optim::ModuleOptimizer,
) -> Result<(), SegmentError> {
    let mpath: PathBuf = dir.join(format!("model-{epochs_done:03}.bpk"));
    let bytes = model
        .valid()
        .into_record()
        .into_bytes()
        .map_err(|e| ckpt_err(&mpath, e))?;
    crate::fsutil::write_bytes_atomic(&mpath, &bytes)?;
    let opath = dir.join(format!("optim-{epochs_done:03}.bpk"));
    let bytes = optim.into_bytes().map_err(|e| ckpt_err(&opath, e))?;
    crate::fsutil::write_bytes_atomic(&opath, &bytes)?;
    Ok(())
}

/// The second half: `state.json`, naming the epoch whose files [`save_weights`] wrote, then
/// the previous epoch's files go.
fn save_state(dir: &Path, state: &CheckpointState) -> Result<(), SegmentError> {
    let spath = dir.join("state.json");
    let text = serde_json::to_string_pretty(state).map_err(|e| ckpt_err(&spath, e))?;
    crate::fsutil::write_bytes_atomic(&spath, text.as_bytes())?;
    if let Some(prev) = state.epochs_done.checked_sub(1) {
        for name in [
            format!("model-{prev:03}.bpk"),
            format!("optim-{prev:03}.bpk"),
        ] {
            let _ = std::fs::remove_file(dir.join(name));
        }
    }
    Ok(())
}
