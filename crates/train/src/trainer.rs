//! The training loop shared by every network: one flat loop over steps.
//!
//! Determinism contract: for a given task, config and seed the sequence of losses is a function
//! of the step alone. Step `s` belongs to epoch `s / E` (E = steps per epoch, last partial batch
//! dropped) and takes batch `s mod E` of that epoch's permutation (Fisher–Yates from
//! `mix(seed, epoch)`); its randomness (diffusion timesteps, masks, dropout through the backend's
//! generator) is reseeded from `mix(seed, s)` before the step. Resuming from a checkpoint at step
//! `n` therefore repeats exactly the steps `n..` of an uninterrupted run. The backend generator
//! is process-global, so training runs in one process are serialised by a lock.
//!
//! Devices: [`RunOptions::devices`] (the CPU by default). The model is initialised on the CPU
//! and moved to the first device, so the initial weights do not depend on the device; with
//! several devices each step is data-parallel ([`crate::parallel`]).
//!
//! Validation: at the end of each epoch, the mean loss over (up to `max_valid_batches`) batches
//! of the validation split in order, with the model in `valid()` mode and fixed seeds — the
//! weights the run keeps: the moving average of [`crate::ema`] when `ema_decay` is set.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, TrainState};
use crate::curves::{self, LossRow};
use crate::error::{Result, TrainError};
use crate::optim::{clip_global_norm, grad_norm, OptimConfig, ScheduleConfig};

/// Which split a batch is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Train,
    Valid,
}

/// What the loop needs from a network: samples, batches and a scalar loss.
pub trait Task {
    type Model: Module;
    type Batch;
    /// Number of samples (windows) of a split.
    fn len(&self, part: Part) -> usize;
    /// The samples `indices` of `part` stacked into a batch (CPU data).
    fn batch(&self, part: Part, indices: &[usize]) -> Self::Batch;
    /// The scalar loss of `batch`; tensors are created on `device` (autodiff while training).
    /// All randomness comes from `rng` or the backend generator (already seeded).
    fn loss(&self, model: &Self::Model, batch: &Self::Batch, device: &Device, rng: &mut ChaCha8Rng) -> Tensor<1>;
    /// Called after each optimiser step (e.g. the VQ-VAE's dead-code restart).
    fn after_step(&self, model: Self::Model, _step: u64, _rng: &mut ChaCha8Rng) -> Self::Model {
        model
    }
    /// State the task keeps between steps (beyond model and optimiser), saved in every
    /// checkpoint so that `--resume` continues exactly.
    fn state(&self) -> Option<serde_json::Value> {
        None
    }
    /// Restore what [`Task::state`] saved; `Err` carries the problem, the loop names the checkpoint.
    fn restore(&self, _state: &serde_json::Value) -> std::result::Result<(), serde_json::Error> {
        Ok(())
    }
}

/// Loop length, batch, checkpoint cadence and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopConfig {
    pub batch: usize,
    pub epochs: u64,
    /// Stop after this many steps even if epochs remain.
    #[serde(default)]
    pub max_steps: Option<u64>,
    #[serde(default = "default_ckpt")]
    pub checkpoint_every: u64,
    #[serde(default = "default_valid_batches")]
    pub max_valid_batches: usize,
    #[serde(default)]
    pub seed: u64,
    /// Keep an exponential moving average of the weights with this decay ([`crate::ema`]): the
    /// run's validation and its saved model are then the average's. `None`: the last iterate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ema_decay: Option<f64>,
}

impl LoopConfig {
    /// `epochs` epochs of `batch` samples (no step limit, seed 0, no moving average), a
    /// checkpoint every `checkpoint_every` steps, validation on up to `max_valid_batches` batches.
    pub fn new(batch: usize, epochs: u64, checkpoint_every: u64, max_valid_batches: usize) -> Self {
        Self { batch, epochs, max_steps: None, checkpoint_every, max_valid_batches, seed: 0, ema_decay: None }
    }
}

fn default_ckpt() -> u64 {
    500
}
fn default_valid_batches() -> usize {
    20
}

/// Everything about a run that is not the network: where, resume, progress, Ctrl-C flag.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub run_dir: PathBuf,
    pub resume: bool,
    pub show_progress: bool,
    /// Set (e.g. by a Ctrl-C handler) to stop after the current step with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Label of the progress bar.
    pub label: String,
    /// Stop (with a checkpoint, as on Ctrl-C) once this many steps are completed in total; the
    /// schedule still plans for the full run, so a later `--resume` continues it exactly.
    pub pause_at_step: Option<u64>,
    /// The devices to train on (plain or autodiff, at least one); the first holds the model and
    /// the optimiser, and validation runs there.
    pub devices: Vec<Device>,
}

impl RunOptions {
    pub fn new(run_dir: impl Into<PathBuf>) -> Self {
        Self {
            run_dir: run_dir.into(),
            resume: false,
            show_progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            label: "train".into(),
            pause_at_step: None,
            devices: vec![Device::flex()],
        }
    }
}

/// The result of [`train`].
pub struct Outcome<M> {
    /// The trained model (on the autodiff device; call `.valid()` for inference).
    pub model: M,
    /// The moving average of its weights, when the loop kept one (plain device).
    pub ema: Option<M>,
    pub history: Vec<LossRow>,
    /// Steps completed in total (including those before a resume).
    pub step: u64,
    /// The loop stopped on the stop flag before the planned end.
    pub interrupted: bool,
    /// Wall time and steps of this invocation (not counting resumed steps).
    pub seconds: f64,
    pub steps_this_run: u64,
}

impl<M: Module> Outcome<M> {
    /// The weights the run keeps, for inference: the moving average when the loop kept one,
    /// else the last iterate.
    pub fn kept(&self) -> M {
        self.ema.clone().unwrap_or_else(|| self.model.valid())
    }
}

pub use unigesture_models::backend_rng_lock;

/// SplitMix64 finaliser: decorrelates consecutive integers into seeds.
pub fn mix(a: u64, b: u64) -> u64 {
    let mut z = a.wrapping_add(b.wrapping_mul(0x9E37_79B9_7F4A_7C15)).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The sample order of `epoch` (Fisher–Yates).
pub fn epoch_permutation(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(seed, 0xE90C), epoch));
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        p.swap(i, j);
    }
    p
}

/// Steps per epoch and the effective batch for `n` samples (last partial batch dropped; a split
/// smaller than one batch gives one batch of all samples).
pub fn steps_per_epoch(n: usize, batch: usize) -> (u64, usize) {
    let b = batch.min(n).max(1);
    ((n / b).max(1) as u64, b)
}

/// Total planned steps: `max_steps` when set (continuing into further epochs as needed),
/// else `epochs × steps_per_epoch`.
pub fn total_steps(n: usize, cfg: &LoopConfig) -> u64 {
    let (spe, _) = steps_per_epoch(n, cfg.batch);
    cfg.max_steps.unwrap_or(spe * cfg.epochs)
}

fn valid_loss<T: Task>(task: &T, model: &T::Model, cfg: &LoopConfig, device: &Device) -> Option<f32> {
    let n = task.len(Part::Valid);
    if n == 0 {
        return None;
    }
    let b = cfg.batch.min(n).max(1);
    let model = model.valid();
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (k, start) in (0..n).step_by(b).take(cfg.max_valid_batches.max(1)).enumerate() {
        let idx: Vec<usize> = (start..(start + b).min(n)).collect();
        let batch = task.batch(Part::Valid, &idx);
        let s = mix(mix(cfg.seed, 0x5A11D), k as u64);
        device.seed(s);
        let mut rng = ChaCha8Rng::seed_from_u64(s);
        let l: f32 = task.loss(&model, &batch, device, &mut rng).into_scalar();
        sum += l as f64 * idx.len() as f64;
        count += idx.len();
    }
    Some((sum / count as f64) as f32)
}

/// A model built on the host, given its initial weights as a run on the host draws them, so that
/// it can move to another device. burn initialises parameters lazily, at first use (here: in the
/// first step's forward pass, after the step's seed), and `fork` retargets a parameter that is
/// still uninitialised to the new device, whose generator would then draw the weights. So the
/// first step's loss is computed once on the host, under the same seeds and batch as the loop's
/// step 0, and thrown away: every parameter now holds the value a CPU run starts from.
fn initialised_on_host<T: Task>(task: &T, model: T::Model, host: &Device, cfg: &LoopConfig, n: usize) -> T::Model {
    let b = steps_per_epoch(n, cfg.batch).1;
    let idx = &epoch_permutation(cfg.seed, 0, n)[..b];
    let s = mix(cfg.seed, 0);
    host.seed(s);
    let mut rng = ChaCha8Rng::seed_from_u64(s);
    let batch = task.batch(Part::Train, idx);
    let _ = task.loss(&model, &batch, host, &mut rng);
    model
}

/// Run (or resume) the loop; writes `checkpoint/`, `losses.csv` and `loss.png` into the run folder.
///
/// `init` builds the model on the given (autodiff) device; it is called after seeding the
/// backend with `seed`, so initial weights are deterministic too.
pub fn train<T: Task>(
    task: &T,
    init: impl FnOnce(&Device) -> T::Model,
    optim_cfg: &OptimConfig,
    schedule: &ScheduleConfig,
    cfg: &LoopConfig,
    opts: &RunOptions,
) -> Result<Outcome<T::Model>> {
    let _guard = backend_rng_lock();
    optim_cfg.validate("training config", "optim")?;
    if cfg.batch == 0 || cfg.batch > 65_536 {
        return Err(TrainError::config("training config", format!("loop.batch must be 1 to 65536, got {}", cfg.batch)));
    }
    if let Some(d) = cfg.ema_decay.filter(|d| !(0.0..1.0).contains(d)) {
        return Err(TrainError::config("training config", format!("train.ema_decay must be in [0, 1), got {d}")));
    }
    if cfg.epochs == 0 && cfg.max_steps.is_none_or(|m| m == 0) {
        return Err(TrainError::config("training config", "nothing to do: epochs and max_steps are 0"));
    }
    let n = task.len(Part::Train);
    if n == 0 {
        return Err(TrainError::config("training config", "the train split yields no windows (takes shorter than the window?)"));
    }
    if opts.devices.is_empty() {
        return Err(TrainError::config("training config", "no device to train on"));
    }
    let devices: Vec<Device> = opts.devices.iter().map(|d| d.clone().autodiff()).collect();
    let ad = devices[0].clone();
    let base = ad.clone().inner();
    let host = Device::flex().autodiff();
    let (spe, b) = steps_per_epoch(n, cfg.batch);
    let total = total_steps(n, cfg);
    let ckpt_dir = opts.run_dir.join("checkpoint");

    host.seed(cfg.seed);
    let model = init(&host);
    let model = if host == ad { model } else { initialised_on_host(task, model, &host, cfg, n).fork(&ad) };
    let optim = optim_cfg.build();
    let (mut model, mut optim, mut ema, mut state) = if opts.resume && checkpoint::exists(&ckpt_dir) {
        let loaded = checkpoint::load(&ckpt_dir)?;
        if loaded.state.seed != cfg.seed {
            return Err(TrainError::checkpoint(
                &ckpt_dir,
                format!("was trained with seed {}, asked to resume with seed {}", loaded.state.seed, cfg.seed),
            ));
        }
        let (model, optim, ema, state) = loaded.apply(model, optim, cfg.ema_decay.is_some())?;
        if let Some(task_state) = &state.task {
            task.restore(task_state).map_err(|source| TrainError::TaskState { path: ckpt_dir.clone(), source })?;
        }
        (model, optim, ema, state)
    } else {
        if checkpoint::exists(&ckpt_dir) {
            return Err(TrainError::checkpoint(&ckpt_dir, "already holds a checkpoint: pass --resume or choose a new run folder"));
        }
        // The average starts at the first step's weights (burn draws the initial ones lazily,
        // in the first forward pass: a copy taken here would draw its own).
        (model, optim, None, TrainState { step: 0, seed: cfg.seed, history: Vec::new(), task: None })
    };

    let pb = if opts.show_progress { ProgressBar::new(total) } else { ProgressBar::hidden() };
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} {per_sec} {msg}")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix(opts.label.clone());
    pb.set_position(state.step.min(total));

    let t0 = Instant::now();
    let first = state.step;
    let mut perm: Option<(u64, Vec<usize>)> = None;
    let mut interrupted = false;
    let mut last_valid: Option<f32> = state.history.iter().rev().find_map(|r| r.valid_loss);
    while state.step < total {
        let step = state.step;
        let epoch = step / spe;
        let k = (step % spe) as usize;
        if perm.as_ref().map(|p| p.0) != Some(epoch) {
            perm = Some((epoch, epoch_permutation(cfg.seed, epoch, n)));
        }
        let idx = &perm.as_ref().unwrap().1[k * b..(k + 1) * b];
        let s = mix(cfg.seed, step);
        for (j, d) in devices.iter().enumerate().rev() {
            d.seed(if j == 0 { s } else { mix(s, j as u64) });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(s);
        let (lv, mut grads) = crate::parallel::loss_and_grads(task, &model, idx, &devices, &mut rng);
        if !lv.is_finite() {
            pb.abandon();
            return Err(TrainError::Diverged { step, loss: lv });
        }
        let gn = match optim_cfg.grad_clip_norm {
            Some(c) => {
                let (m, gn) = clip_global_norm(model, &mut grads, c);
                model = m;
                gn
            }
            None => grad_norm(&model, &grads),
        };
        let lr = schedule.lr_at(optim_cfg.lr, step, total);
        model = optim.step(lr, model, grads);
        model = task.after_step(model, step, &mut rng);
        if let Some(d) = cfg.ema_decay {
            ema = Some(match ema.take() {
                Some(e) => crate::ema::update(e, &model, crate::ema::decay_at(d, step)),
                None => model.valid(),
            });
        }
        state.step += 1;
        let mut row = LossRow { step, epoch, lr, train_loss: lv, grad_norm: gn as f32, valid_loss: None };
        if state.step % spe == 0 {
            row.valid_loss = valid_loss(task, ema.as_ref().unwrap_or(&model), cfg, &base);
            last_valid = row.valid_loss.or(last_valid);
        }
        state.history.push(row);
        pb.set_position(state.step);
        pb.set_message(match last_valid {
            Some(v) => format!("loss {lv:.4} val {v:.4}"),
            None => format!("loss {lv:.4}"),
        });
        let stop = opts.stop.load(Ordering::SeqCst) || opts.pause_at_step.is_some_and(|p| state.step >= p);
        if stop || state.step % cfg.checkpoint_every.max(1) == 0 || state.step == total {
            state.task = task.state();
            checkpoint::save(&ckpt_dir, &model, ema.as_ref(), &optim, &state)?;
            write_curves(&opts.run_dir, &state.history)?;
        }
        if stop && state.step < total {
            interrupted = true;
            break;
        }
    }
    if first == state.step && state.step >= total {
        write_curves(&opts.run_dir, &state.history)?;
    }
    pb.finish();
    Ok(Outcome {
        model,
        ema,
        history: state.history,
        step: state.step,
        interrupted,
        seconds: t0.elapsed().as_secs_f64(),
        steps_this_run: state.step - first,
    })
}

fn write_curves(run_dir: &Path, rows: &[LossRow]) -> Result<()> {
    curves::write_csv(&run_dir.join("losses.csv"), rows)?;
    curves::write_png(&run_dir.join("loss.png"), rows)
}

/// Save `model` (plain or autodiff) as `path` in safetensors (no parameter ids, portable).
pub fn save_safetensors<M: Module>(model: &M, path: &Path) -> Result<()> {
    use burn::store::{ModuleSnapshot, SafetensorsStore};
    let mut store = SafetensorsStore::from_bytes(None);
    model.valid().save_into(&mut store).map_err(|e| TrainError::record(path, e))?;
    let bytes = store.get_bytes().map_err(|e| TrainError::record(path, e))?;
    unigesture_io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Load safetensors weights from `path` into `model` (built from the matching config).
pub fn load_safetensors<M: Module>(model: M, path: &Path) -> Result<M> {
    use burn::store::{ModuleSnapshot, SafetensorsStore};
    let bytes = unigesture_io::read(path)?;
    let mut model = model;
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    model.load_from(&mut store).map_err(|e| TrainError::fit(path, e))?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
    use burn::tensor::TensorData;

    /// y = sin(3x) regression with dropout: exercises the backend generator and the data order.
    #[derive(Module, Debug)]
    struct Toy {
        a: Linear,
        drop: Dropout,
        b: Linear,
    }

    impl Toy {
        fn new(device: &Device) -> Self {
            Self {
                a: LinearConfig::new(1, 32).init(device),
                drop: DropoutConfig::new(0.1).init(),
                b: LinearConfig::new(32, 1).init(device),
            }
        }
        fn forward(&self, x: Tensor<2>) -> Tensor<2> {
            self.b.forward(self.drop.forward(burn::tensor::activation::tanh(self.a.forward(x))))
        }
    }

    struct ToyTask {
        xs: Vec<f32>,
    }

    impl Task for ToyTask {
        type Model = Toy;
        type Batch = Vec<f32>;
        fn len(&self, part: Part) -> usize {
            match part {
                Part::Train => self.xs.len(),
                Part::Valid => 16,
            }
        }
        fn batch(&self, part: Part, indices: &[usize]) -> Vec<f32> {
            match part {
                Part::Train => indices.iter().map(|&i| self.xs[i]).collect(),
                Part::Valid => indices.iter().map(|&i| i as f32 / 16.0 - 0.5).collect(),
            }
        }
        fn loss(&self, model: &Toy, batch: &Vec<f32>, device: &Device, rng: &mut ChaCha8Rng) -> Tensor<1> {
            // A little input noise from `rng`: the step's own generator must be replayed too.
            let xs: Vec<f32> = batch.iter().map(|x| x + (rng.next_u32() % 100) as f32 * 1e-4).collect();
            let ys: Vec<f32> = xs.iter().map(|x| (3.0 * x).sin()).collect();
            let n = xs.len();
            let x = Tensor::<2>::from_data(TensorData::new(xs, [n, 1]), device);
            let y = Tensor::<2>::from_data(TensorData::new(ys, [n, 1]), device);
            (model.forward(x) - y).square().mean()
        }
    }

    fn task() -> ToyTask {
        ToyTask { xs: (0..64).map(|i| i as f32 / 64.0 - 0.5).collect() }
    }

    fn cfg(max_steps: u64) -> LoopConfig {
        LoopConfig { max_steps: Some(max_steps), seed: 11, ..LoopConfig::new(8, 1000, 7, 2) }
    }

    fn run(dir: &Path, max_steps: u64, resume: bool) -> Outcome<Toy> {
        run_paused(dir, max_steps, resume, None)
    }

    fn run_paused(dir: &Path, max_steps: u64, resume: bool, pause: Option<u64>) -> Outcome<Toy> {
        run_ema(dir, max_steps, resume, pause, None).unwrap()
    }

    #[test]
    fn resume_repeats_the_uninterrupted_run_exactly() {
        let d1 = tempfile::tempdir().unwrap();
        let d2 = tempfile::tempdir().unwrap();
        let full = run(d1.path(), 24, false);
        let half = run_paused(d2.path(), 24, false, Some(12));
        assert_eq!((half.step, half.interrupted), (12, true));
        let rest = run(d2.path(), 24, true);
        assert_eq!(rest.steps_this_run, 12);
        assert_eq!(rest.history.len(), 24);
        for (a, b) in full.history.iter().zip(&rest.history) {
            assert_eq!(a, b, "step {} differs after resume", a.step);
        }
        // Validation ran at each epoch end (8 steps per epoch).
        assert!(full.history[7].valid_loss.is_some() && full.history[15].valid_loss.is_some());
        assert!(full.history[8].valid_loss.is_none());
        let csv = std::fs::read_to_string(d2.path().join("losses.csv")).unwrap();
        assert_eq!(csv.lines().count(), 25);
        assert!(d2.path().join("loss.png").is_file());
    }

    fn run_ema(dir: &Path, max_steps: u64, resume: bool, pause: Option<u64>, ema: Option<f64>) -> Result<Outcome<Toy>> {
        let mut o = RunOptions::new(dir);
        o.resume = resume;
        o.pause_at_step = pause;
        let c = LoopConfig { ema_decay: ema, ..cfg(max_steps) };
        train(&task(), Toy::new, &OptimConfig::adam(1e-2, 0.9, 0.999), &ScheduleConfig::cosine(3, 0.1), &c, &o)
    }

    fn flat(m: &Toy) -> Vec<f32> {
        let mut v = m.a.weight.val().into_data().try_into_vec::<f32>().unwrap();
        v.extend(m.b.weight.val().into_data().try_into_vec::<f32>().unwrap());
        v
    }

    #[test]
    fn moving_average_is_kept_validated_and_resumed_exactly() {
        let (d1, d2, d3) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let plain = run_ema(d1.path(), 24, false, None, None).unwrap();
        let full = run_ema(d2.path(), 24, false, None, Some(0.9)).unwrap();
        // The same optimisation (the average does not feed back), another validation: the average's.
        for (a, b) in plain.history.iter().zip(&full.history) {
            assert_eq!(a.train_loss, b.train_loss, "step {}", a.step);
        }
        assert_ne!(plain.history[15].valid_loss, full.history[15].valid_loss);
        let (last, avg) = (flat(&full.model.valid()), flat(full.ema.as_ref().unwrap()));
        assert_ne!(last, avg);
        assert_eq!(flat(&full.kept()), avg);
        // Paused at 12 and resumed: the same losses and the same average, to the bit.
        let half = run_ema(d3.path(), 24, false, Some(12), Some(0.9)).unwrap();
        assert!(half.interrupted);
        let e = run_ema(d3.path(), 24, true, None, None).err().unwrap().to_string();
        assert!(e.contains("ema_decay") && e.contains("checkpoint"), "{e}");
        let rest = run_ema(d3.path(), 24, true, None, Some(0.9)).unwrap();
        assert_eq!(rest.history, full.history);
        assert_eq!(flat(&rest.kept()), avg);
        let e = run_ema(d1.path(), 24, true, None, Some(0.9)).err().unwrap().to_string();
        assert!(e.contains("no ema.bpk"), "{e}");
        let e = run_ema(tempfile::tempdir().unwrap().path(), 4, false, None, Some(1.0)).err().unwrap().to_string();
        assert!(e.contains("ema_decay"), "{e}");
    }

    #[test]
    fn loss_falls_and_fresh_run_refuses_existing_checkpoint() {
        let d = tempfile::tempdir().unwrap();
        let out = run(d.path(), 300, false);
        let first: f32 = out.history[..8].iter().map(|r| r.train_loss).sum::<f32>() / 8.0;
        let last: f32 = out.history[out.history.len() - 8..].iter().map(|r| r.train_loss).sum::<f32>() / 8.0;
        assert!(last < first / 5.0, "loss {first} -> {last}");
        let mut o = RunOptions::new(d.path());
        o.resume = false;
        let e = train(&task(), Toy::new, &OptimConfig::adam(1e-2, 0.9, 0.999), &ScheduleConfig::constant(), &cfg(5), &o)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--resume"), "{e}");
    }

    #[test]
    fn stop_flag_saves_and_resume_continues() {
        let d = tempfile::tempdir().unwrap();
        let o = RunOptions::new(d.path());
        o.stop.store(true, Ordering::SeqCst);
        let out = train(&task(), Toy::new, &OptimConfig::adam(1e-2, 0.9, 0.999), &ScheduleConfig::constant(), &cfg(20), &o).unwrap();
        assert!(out.interrupted);
        assert_eq!(out.step, 1);
        assert!(checkpoint::exists(&d.path().join("checkpoint")));
        let rest = run(d.path(), 20, true);
        assert_eq!((rest.step, rest.interrupted), (20, false));
    }

    #[test]
    fn interrupted_save_leaves_previous_checkpoint() {
        let d = tempfile::tempdir().unwrap();
        let out = run(d.path(), 7, false); // checkpoint at step 7
        let ck = d.path().join("checkpoint");
        let optim = OptimConfig::adam(1e-2, 0.9, 0.999).build();
        let st = TrainState { step: 9, seed: 11, history: out.history.clone(), task: None };
        for stop in [checkpoint::StopAfter::Model, checkpoint::StopAfter::Optimizer, checkpoint::StopAfter::State] {
            checkpoint::save_with(&ck, &out.model, None, &optim, &st, stop).unwrap();
            let l = checkpoint::load(&ck).unwrap();
            assert_eq!(l.state.step, 7, "a half-written save at {stop:?} must not replace the checkpoint");
        }
        // The next complete save cleans the leftover folder.
        checkpoint::save(&ck, &out.model, None, &optim, &st).unwrap();
        assert_eq!(checkpoint::load(&ck).unwrap().state.step, 9);
        let dirs: Vec<_> = std::fs::read_dir(&ck).unwrap().flatten().filter(|e| e.path().is_dir()).collect();
        assert_eq!(dirs.len(), 1);
        let leftovers = std::fs::read_dir(&ck).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).count();
        assert_eq!(leftovers, 0);
    }

    #[test]
    fn safetensors_roundtrip_and_mismatch() {
        let d = tempfile::tempdir().unwrap();
        let dev = Device::flex();
        // Initialising draws from burn's process-global generator: held, so that the training
        // runs of the tests beside this one stay deterministic.
        let _guard = backend_rng_lock();
        let m = Toy::new(&dev);
        let p = d.path().join("model.safetensors");
        save_safetensors(&m, &p).unwrap();
        let m2 = load_safetensors(Toy::new(&dev), &p).unwrap();
        let x = Tensor::<2>::ones([2, 1], &dev);
        let a: Vec<f32> = m.forward(x.clone()).into_data().try_into_vec::<f32>().unwrap();
        let b: Vec<f32> = m2.forward(x).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(a, b);
        #[derive(Module, Debug)]
        struct Other {
            a: Linear,
        }
        let other = Other { a: LinearConfig::new(1, 5).init(&dev) };
        let e = load_safetensors(other, &p).err().unwrap().to_string();
        assert!(e.contains("model.safetensors"), "{e}");
    }
}
