//! VQ-VAE fusion training (SPEC §7): windows of ground-truth body B₀ and face F₀ (normalised);
//! the target is M₀ = [B₀ ; F₀] (body columns first, as `split_motion` expects); the loss is the
//! models crate's eq. 18 ([`VqVae::loss`]). After every step the codebook monitor observes the
//! step's codes and dead codes are restarted ([`VqVae::restart_dead_codes`]); codebook usage is
//! written to `RUN/codebook.json`. Paper optimiser: Adam lr 1e-4, β (0.5, 0.98), batch 256.
//!
//! Face channel weights (`data.face_in_own_units`, on in both presets): the streams are
//! normalised per channel, so a blendshape that never moves (std at the 1e-3 level: 34 of the
//! synthetic corpus's 51, noise or a constant) weighs as much in L_rec as jawOpen (std 0.16).
//! With the flag each face channel's terms are weighted by `σ_c / mean_k σ_k` (σ the training
//! std of the raw weight, [`face_own_unit_weights`]): the face is measured in blendshape units,
//! its weights averaging 1 so the face/body balance is unchanged. Body channels weigh 1.
//!
//! Denoising (`data.input_noise_body`, `_face`; off in both presets): at generation the
//! fusion reads the networks' B̂, F̂, not the ground truth it was trained on. With the option
//! the training input is the ground truth plus noise, correlated over
//! `data.input_noise_frames` frames ([`correlated_noise`]), and the target the clean ground
//! truth, so the fusion learns to map motion near the data back onto it. Validation reads clean
//! input (the reconstruction it reports stays the fusion's ceiling). The noise comes from the
//! step's generator; with the option off nothing is drawn, so a run's random stream is the
//! one it had before the option existed.
//!
//! Rollouts (`data.rollouts`; off in both presets): the other way to train on what the fusion
//! reads at generation. `unigesture train rollouts` writes a cache derived from the training
//! cache ([`crate::cache::write_derived`]) whose body and face are the bundle's own B̂ and F̂ for
//! every training take (its diffusion and face generator on the take's audio, no fusion). With
//! the option the training windows are the rollout cache's windows, input B̂, F̂, each stream's
//! target as `data.rollouts.body_target` / `face_target` say: `ground_truth` (the take's own B₀
//! or F₀ at the same frames: the fusion learns to correct the networks' output toward the data,
//! a regression to the conditional mean, which suits the face's per-frame L2 and blurs a body
//! whose FGD rewards variety) or `rollout` (B̂ or F̂ itself: the fusion learns to reconstruct the
//! networks' output faithfully and adds its shared codebook's coherence without losing what
//! the diffusion made); with `with_ground_truth` the ground truth's own windows (B₀, F₀ in and
//! out, the paper's recipe) are trained on as well, one epoch holding both. Validation stays on
//! the ground truth (the reported reconstruction is the fusion's ceiling). The rollout cache's
//! takes must be takes of the training cache with the same frame counts, and its statistics the
//! training cache's (checked when the run starts; `train rollouts` writes it so).
//!
//! Resume: the codebook monitor (dead-code timers, usage counts) and the restart count are the
//! task's state, saved in every checkpoint (`Task::state`), so a resumed run restarts the same
//! codes at the same steps as an uninterrupted one.

use std::cell::RefCell;
use std::path::Path;

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_models::vqvae::{CodebookMonitor, CodebookReport, VqVae, VqVaeConfig, VqVaeOutput};

use super::{tensor3, TrainReport};
use crate::config::{fit_dim, read_file, ConfigSource};
use crate::dataset::{CacheDataset, Stream, Window};
use crate::error::{Result, TrainError};
use crate::optim::{OptimConfig, ScheduleConfig};
use crate::run::{setup_run_dir, DataInfo};
use crate::trainer::{self, LoopConfig, Part, RunOptions, Task};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VqData {
    /// Frames per window (a multiple of the model's `downsample`).
    pub window: usize,
    pub stride: usize,
    /// Weigh each face channel in L_rec by its training std over the mean face std, so the
    /// face is measured in its own units (blendshape weight) rather than per-channel
    /// normalised units (module docs). `false`: every normalised channel weighs 1.
    #[serde(default)]
    pub face_in_own_units: bool,
    /// Denoising (module docs): during training, Gaussian noise of this std (normalised units)
    /// is added to the encoder's body input, while the target stays the clean ground truth.
    /// 0 (the default): off, the paper's recipe.
    #[serde(default)]
    pub input_noise_body: f32,
    /// The same for the face input.
    #[serde(default)]
    pub input_noise_face: f32,
    /// Frames between the noise's knots: the noise is drawn every `input_noise_frames` frames
    /// and linearly interpolated between them, so its errors last as long as a generated
    /// motion's do. 1: white noise.
    #[serde(default = "one")]
    pub input_noise_frames: usize,
    /// Train on the networks' own output (module docs, "Rollouts"). `None`: the ground truth
    /// only, the paper's recipe.
    #[serde(default)]
    pub rollouts: Option<VqRollouts>,
}

fn one() -> usize {
    1
}

fn yes() -> bool {
    true
}

/// Rollout training data of the VQ-VAE (module docs, "Rollouts").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VqRollouts {
    /// The rollout cache (`unigesture train rollouts --out`), relative to the working directory.
    pub cache: std::path::PathBuf,
    /// What a rollout window's body is trained to come out as.
    pub body_target: RolloutTarget,
    /// What a rollout window's face is trained to come out as.
    pub face_target: RolloutTarget,
    /// Also train on the ground truth's own windows (ground truth in and out).
    #[serde(default = "yes")]
    pub with_ground_truth: bool,
}

/// The target of a rollout window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RolloutTarget {
    /// The take's ground truth at the same frames.
    GroundTruth,
    /// The rollout itself.
    Rollout,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VqTrainConfig {
    pub model: VqVaeConfig,
    pub data: VqData,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    #[serde(rename = "loop")]
    pub train: LoopConfig,
}

impl VqTrainConfig {
    /// Paper: Adam 1e-4 β (0.5, 0.98), batch 256, 200 epochs; windows of 64 frames (paper silent).
    pub fn paper() -> Self {
        Self {
            model: VqVaeConfig::paper(),
            data: VqData {
                window: 64,
                stride: 8,
                face_in_own_units: true,
                input_noise_body: 0.0,
                input_noise_face: 0.0,
                input_noise_frames: 1,
                rollouts: None,
            },
            optim: OptimConfig::adam(1e-4, 0.5, 0.98),
            schedule: ScheduleConfig::constant(),
            train: LoopConfig::new(256, 200, 1000, 20),
        }
    }

    /// The tiny preset. Denoising stays off: measured on the demo's corpus (the demo bundle with
    /// only its VQ-VAE retrained, 1500 steps; the test split of corpus seed 1, voices never heard,
    /// 16 takes × 2 seeds; mean pose FGD 131.6; the diffusion's own B̂ scores FGD 7.76 at DDIM-10
    /// and 5.58 at DDIM-50), fused body FGD at DDIM-10 / DDIM-50 and the ceiling (the ground
    /// truth through the VQ-VAE):
    ///
    /// | input noise (std, knots every) | run seed | fused FGD DDIM-10 / 50 | ceiling FGD | fused LVD (DDIM-10) |
    /// |---|---|---|---|---|
    /// | off (this preset) | 0 / 1 | 11.85 / 14.58, 11.98 / 14.30 | 1.39, 1.56 | 0.113, 0.121 |
    /// | body and face 0.2, 8 frames | 0 | – / 13.59 | 1.80 | |
    /// | body and face 0.2, white | 0 | – / 14.03 | 1.33 | |
    /// | body and face 0.5, 8 frames | 0 / 1 | 10.33 / 13.19, 11.16 / 14.45 | 1.78, 1.22 | 0.114, 0.146 |
    /// | body and face 0.5, 16 frames | 0 | 11.19 / – | 1.54 | |
    /// | body and face 1.0, 8 frames | 0 | 32.1 / – | 22.3 (collapsed) | |
    /// | body only 0.5, 8 frames | 0 / 1 | 31.0 / 25.7 (collapsed), 10.18 / 12.87 | 19.9, 1.58 | |
    ///
    /// Where it does not collapse (2 of the 8 runs with noise did: the swing between runs that
    /// 128 codes showed, `VqVaeConfig::tiny`), noise gains 0-15 % of the fused FGD, not the
    /// 1.5-2.6× the fusion loses on B̂ (fused 11.9 / 14.4 against B̂'s own 7.8 / 5.6), and noise
    /// on the face input cost the face's LVD in one of two runs. Where the loss is (a throwaway
    /// change of eval's ceiling row, DDIM-10, not kept): B̂ fused with the ground truth's face
    /// scores FGD 12.3 (so the face input is not the cause), the ground truth's body fused with
    /// F̂ 1.46 (the ceiling): the VQ-VAE loses on the generated body.
    ///
    /// Rollouts (`data.rollouts`, off here: a preset cannot name a rollout cache; the demo bundle
    /// is trained with `--rollouts`, scripts/train_demo.sh). The same corpus and test split; the
    /// rollouts are the demo bundle's own B̂, F̂ at DDIM-50 for the 208 training takes (374 s);
    /// fused body FGD and PCA-8 velocity CCA (global) at DDIM-10 / DDIM-50, face L2 at DDIM-10
    /// (mean face 0.583), the ceiling's FGD. The diffusion's own B̂: FGD 7.76 / 5.58, velocity CCA
    /// 0.589 / 0.566; the face generator's F̂: L2 0.375.
    ///
    /// | training windows (input → target, body / face) | steps | seed | fused FGD | velocity CCA | face L2 | ceiling |
    /// |---|---|---|---|---|---|---|
    /// | ground truth → itself (the paper's; this preset) | 1500 | 0 | 11.85 / 14.58 | 0.666 / 0.651 | 0.406 | 1.39 |
    /// | rollouts → ground truth / ground truth, and the ground truth | 1500 | 0 | 29.1 / 28.6 | 0.856 / 0.857 | 0.414 | 24.1 |
    /// | rollouts → ground truth / ground truth only | 1500 | 0 | 26.1 / 26.2 | 0.879 / 0.879 | 0.423 | 50.3 |
    /// | rollouts → rollout / rollout, and the ground truth | 1500 | 0 / 1 | 9.93 / 11.21, 10.86 / 12.25 | 0.711 / 0.690, 0.701 / 0.683 | 0.412, 0.408 | 2.15, 1.33 |
    /// | the same, rollouts made at DDIM-10 | 1500 | 0 | 10.30 / 11.85 | 0.645 / 0.626 | 0.400 | 1.70 |
    /// | **the same (DDIM-50 rollouts): the demo bundle** | 3000 | 0 | **9.66 / 10.50** | **0.623 / 0.599** | **0.394** | 1.92 |
    /// | rollouts → rollout / ground truth, and the ground truth | 3000 | 0 | 9.26 / 10.26 | 0.621 / 0.595 | 0.402 | 2.07 |
    /// | rollouts → rollout / rollout only | 1500 | 0 / 1 | 8.55 / 9.03, 8.97 / 8.88 | 0.599 / 0.584, 0.616 / 0.594 | 0.407, 0.405 | 2.65, 2.86 |
    /// | rollouts → rollout / ground truth only | 1500 | 0 | 9.11 / 9.63 | 0.606 / 0.589 | 0.411 | 2.73 |
    /// | the same | 3000 | 0 | 7.75 / 6.84 | 0.593 / 0.563 | 0.399 | 5.45 |
    ///
    /// A ground-truth target for generated input collapses the fusion (a regression to the mean
    /// of motions the diffusion does not follow frame by frame). Reconstructing the rollouts
    /// brings the fused FGD from 1.5-2.6× B̂'s to 1.0-2.2×, the more so the more the fusion is
    /// trained on them alone and the longer; but the velocity CCA that the fusion adds over B̂
    /// (its shared codebook couples the body to the face, which follows the audio) shrinks toward
    /// B̂'s as the fusion grows faithful. The demo bundle's choice holds FGD ≤ 0.08× the mean pose's
    /// (131.6) and velocity CCA ≥ 0.6 at DDIM-10 (0.073×, 0.623), its default sampler; at DDIM-50
    /// it misses both by a hair (0.080×, 0.599).
    pub fn tiny() -> Self {
        Self {
            model: VqVaeConfig::tiny(),
            data: VqData {
                window: 32,
                stride: 8,
                face_in_own_units: true,
                input_noise_body: 0.0,
                input_noise_face: 0.0,
                input_noise_frames: 1,
                rollouts: None,
            },
            optim: OptimConfig::adam(1e-3, 0.5, 0.98),
            schedule: ScheduleConfig::cosine(20, 0.1),
            train: LoopConfig::new(16, 20, 200, 8),
        }
    }

    pub fn resolve(src: &ConfigSource, info: &DataInfo) -> Result<Self> {
        let mut c = match src {
            ConfigSource::Paper => Self::paper(),
            ConfigSource::Tiny => Self::tiny(),
            ConfigSource::File(p) => read_file(p)?,
        };
        fit_dim(&mut c.model.body_dim, info.dims.body, "model.body_dim", src)?;
        fit_dim(&mut c.model.face_dim, info.dims.face, "model.face_dim", src)?;
        c.model.validate().map_err(|e| TrainError::config_check(src.name(), e))?;
        for (name, v) in [("body", c.data.input_noise_body), ("face", c.data.input_noise_face)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrainError::config(src.name(), format!("data.input_noise_{name} ({v}) must be finite and >= 0")));
            }
        }
        if c.data.input_noise_frames == 0 {
            return Err(TrainError::config(src.name(), "data.input_noise_frames must be at least 1 (1: white noise)"));
        }
        if c.data.window == 0 || c.data.stride == 0 || c.data.window % c.model.downsample != 0 {
            return Err(TrainError::config(
                src.name(),
                format!("data.window ({}) must be a positive multiple of model.downsample ({})", c.data.window, c.model.downsample),
            ));
        }
        Ok(c)
    }
}

/// A batch: the encoder's input and (when it differs, rollout windows) the target.
pub struct VqBatch {
    pub b: usize,
    pub body: Vec<f32>,
    pub face: Vec<f32>,
    /// Target body and face; `None`: the input is the target.
    pub target: Option<(Vec<f32>, Vec<f32>)>,
}

pub struct VqTask<'a> {
    pub ds: &'a CacheDataset,
    pub cfg: &'a VqTrainConfig,
    /// The ground truth's training windows (the epoch's first `train.len()` indices, unless
    /// rollouts replace them).
    pub train: Vec<Window>,
    pub valid: Vec<Window>,
    /// Rollout training windows and their dataset (module docs, "Rollouts").
    rollouts: Option<RolloutWindows<'a>>,
    monitor: RefCell<CodebookMonitor>,
    last: RefCell<Option<VqVaeOutput>>,
    restarted: RefCell<u64>,
    /// L_rec channel weights `[D+F]` (None: all 1).
    rec_weights: Option<Vec<f32>>,
}

/// L_rec channel weights: 1 for every body channel, `σ_c / mean_k σ_k` for face channel c
/// (σ the training std of the raw blendshape weight), so the face channels average 1.
pub fn face_own_unit_weights(body_dim: usize, face_std: &[f32]) -> Vec<f32> {
    let mean = face_std.iter().map(|&s| s as f64).sum::<f64>() / face_std.len().max(1) as f64;
    let mut w = vec![1.0f32; body_dim];
    w.extend(face_std.iter().map(|&s| if mean > 0.0 { (s as f64 / mean) as f32 } else { 1.0 }));
    w
}

struct RolloutWindows<'a> {
    ds: &'a CacheDataset,
    /// Windows of `ds`'s training takes.
    windows: Vec<Window>,
    /// `ds`'s take index → the training cache's.
    to_source: Vec<usize>,
    /// The config's `data.rollouts` (targets, whether the ground truth's windows are kept).
    spec: &'a VqRollouts,
}

/// Where a training index points: a ground-truth window or a rollout window.
enum Pick {
    Truth(Window),
    Rollout(Window),
}

impl<'a> VqTask<'a> {
    pub fn new(ds: &'a CacheDataset, cfg: &'a VqTrainConfig) -> Self {
        let w = cfg.data.window;
        Self {
            ds,
            cfg,
            train: ds.windows(Split::Train, w, cfg.data.stride),
            valid: ds.windows(Split::Val, w, w),
            rollouts: None,
            monitor: RefCell::new(CodebookMonitor::new(&cfg.model)),
            last: RefCell::new(None),
            restarted: RefCell::new(0),
            rec_weights: cfg.data.face_in_own_units.then(|| face_own_unit_weights(cfg.model.body_dim, &ds.stats_of(Stream::Face).std)),
        }
    }

    /// Train on the rollout cache `rds` as `data.rollouts` says (module docs). Errors when it is
    /// not a derived cache, its statistics differ from the training cache's, or a training take is missing from it or has
    /// another frame count.
    pub fn with_rollouts(mut self, rds: &'a CacheDataset) -> Result<Self> {
        let cfg: &'a VqTrainConfig = self.cfg;
        let Some(spec) = &cfg.data.rollouts else { return Ok(self) };
        if !rds.dir.join(crate::cache::DERIVED_FILE).is_file() {
            return Err(TrainError::cache(
                &rds.dir,
                "data.rollouts: not a derived cache (no derived.json): write the rollouts with `unigesture train rollouts`",
            ));
        }
        if rds.stats != self.ds.stats || rds.meta.dims != self.ds.meta.dims {
            return Err(TrainError::cache(
                &rds.dir,
                format!(
                    "its statistics or widths are not those of the training cache {}: derive it from that cache",
                    self.ds.dir.display()
                ),
            ));
        }
        let mut to_source = Vec::with_capacity(rds.takes.len());
        for t in &rds.takes {
            match self.ds.takes.iter().position(|s| s.id == t.id) {
                Some(i) if self.ds.takes[i].frames == t.frames => to_source.push(i),
                Some(i) => {
                    return Err(TrainError::cache(
                        &rds.dir,
                        format!("take {} has {} frames, {} in the training cache", t.id, t.frames, self.ds.takes[i].frames),
                    ))
                }
                None => {
                    return Err(TrainError::cache(
                        &rds.dir,
                        format!("take {} is not in the training cache {}", t.id, self.ds.dir.display()),
                    ))
                }
            }
        }
        let windows = rds.windows(Split::Train, self.cfg.data.window, self.cfg.data.stride);
        if windows.is_empty() {
            return Err(TrainError::cache(&rds.dir, "no training window: the rollout cache holds no training take of the window's length"));
        }
        self.rollouts = Some(RolloutWindows { ds: rds, windows, to_source, spec });
        Ok(self)
    }

    /// Ground-truth training windows in an epoch (0 when rollouts replace them).
    fn truth_len(&self) -> usize {
        match &self.rollouts {
            Some(r) if !r.spec.with_ground_truth => 0,
            _ => self.train.len(),
        }
    }

    fn pick(&self, part: Part, i: usize) -> Pick {
        match (part, &self.rollouts) {
            (Part::Valid, _) => Pick::Truth(self.valid[i]),
            (Part::Train, _) if i < self.truth_len() => Pick::Truth(self.train[i]),
            (Part::Train, Some(r)) => Pick::Rollout(r.windows[i - self.truth_len()]),
            (Part::Train, None) => unreachable!("index {i} past the training windows"),
        }
    }

    /// Codebook usage since the start of the run (restored on resume).
    pub fn codebook_report(&self) -> Vec<CodebookReport> {
        self.monitor.borrow().report()
    }
}

impl Task for VqTask<'_> {
    type Model = VqVae;
    type Batch = VqBatch;

    fn len(&self, part: Part) -> usize {
        match part {
            Part::Train => self.truth_len() + self.rollouts.as_ref().map_or(0, |r| r.windows.len()),
            Part::Valid => self.valid.len(),
        }
    }

    fn batch(&self, part: Part, indices: &[usize]) -> VqBatch {
        let t = self.cfg.data.window;
        let picks: Vec<Pick> = indices.iter().map(|&i| self.pick(part, i)).collect();
        let Some(r) = self.rollouts.as_ref().filter(|_| picks.iter().any(|p| matches!(p, Pick::Rollout(_)))) else {
            let ws: Vec<Window> = picks
                .iter()
                .map(|p| match p {
                    Pick::Truth(w) | Pick::Rollout(w) => *w,
                })
                .collect();
            return VqBatch {
                b: ws.len(),
                body: self.ds.stack(&ws, t, 0, Stream::Body),
                face: self.ds.stack(&ws, t, 0, Stream::Face),
                target: None,
            };
        };
        // One window at a time: its input from its own dataset, each stream's target as asked.
        let (mut body, mut face, mut tbody, mut tface) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for p in &picks {
            let (input, truth) = match *p {
                Pick::Truth(w) => ((self.ds, w), (self.ds, w)),
                Pick::Rollout(w) => ((r.ds, w), (self.ds, Window { take: r.to_source[w.take], start: w.start })),
            };
            let target =
                |which: RolloutTarget| if matches!(p, Pick::Rollout(_)) && which == RolloutTarget::Rollout { input } else { truth };
            let ((bds, bw), (fds, fw)) = (target(r.spec.body_target), target(r.spec.face_target));
            body.extend(input.0.stack(&[input.1], t, 0, Stream::Body));
            face.extend(input.0.stack(&[input.1], t, 0, Stream::Face));
            tbody.extend(bds.stack(&[bw], t, 0, Stream::Body));
            tface.extend(fds.stack(&[fw], t, 0, Stream::Face));
        }
        VqBatch { b: picks.len(), body, face, target: Some((tbody, tface)) }
    }

    fn loss(&self, model: &VqVae, b: &VqBatch, device: &Device, rng: &mut ChaCha8Rng) -> Tensor<1> {
        let (t, bd, fd) = (self.cfg.data.window, self.cfg.model.body_dim, self.cfg.model.face_dim);
        let body = tensor3(b.body.clone(), [b.b, t, bd], device);
        let face = tensor3(b.face.clone(), [b.b, t, fd], device);
        let target = match &b.target {
            None => Tensor::cat(vec![body.clone(), face.clone()], 2),
            Some((tb, tf)) => Tensor::cat(vec![tensor3(tb.clone(), [b.b, t, bd], device), tensor3(tf.clone(), [b.b, t, fd], device)], 2),
        };
        // Denoising: noise on the input in training only (the target above stays clean).
        let (training, k) = (device.is_autodiff(), self.cfg.data.input_noise_frames);
        let mut noisy = |x: Tensor<3>, dim: usize, std: f32| match std > 0.0 && training {
            true => x + tensor3(correlated_noise(b.b, t, dim, k, std, rng), [b.b, t, dim], device),
            false => x,
        };
        let body = noisy(body, bd, self.cfg.data.input_noise_body);
        let face = noisy(face, fd, self.cfg.data.input_noise_face);
        let out = model.forward(face, body);
        let w = self.rec_weights.as_ref().map(|w| Tensor::<1>::from_floats(w.as_slice(), device));
        let loss = model.loss_weighted(&out, target, w.as_ref(), rng).total;
        if device.is_autodiff() {
            *self.last.borrow_mut() = Some(out);
        }
        loss
    }

    fn after_step(&self, model: VqVae, _step: u64, rng: &mut ChaCha8Rng) -> VqVae {
        let Some(out) = self.last.borrow_mut().take() else { return model };
        let mut mon = self.monitor.borrow_mut();
        mon.observe(&out);
        let (model, n) = model.restart_dead_codes(&mut mon, &out, rng);
        *self.restarted.borrow_mut() += n as u64;
        model
    }

    fn state(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({ "monitor": &*self.monitor.borrow(), "restarted": *self.restarted.borrow() }))
    }

    fn restore(&self, state: &serde_json::Value) -> std::result::Result<(), serde_json::Error> {
        #[derive(Deserialize)]
        struct Saved {
            monitor: CodebookMonitor,
            restarted: u64,
        }
        let saved = Saved::deserialize(state)?;
        *self.monitor.borrow_mut() = saved.monitor;
        *self.restarted.borrow_mut() = saved.restarted;
        Ok(())
    }
}

/// Noise `[b, t, d]` of std `std` at knots every `every` frames (frame 0, `every`, …, and one past
/// the end), linearly interpolated between them: white for `every` = 1.
pub fn correlated_noise(b: usize, t: usize, d: usize, every: usize, std: f32, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let knots = t.div_ceil(every) + 1;
    let z = unigesture_models::diffusion::gaussian_vec(b * knots * d, rng);
    let mut out = Vec::with_capacity(b * t * d);
    for i in 0..b {
        for f in 0..t {
            let (k, a) = (f / every, (f % every) as f32 / every as f32);
            let (lo, hi) = (&z[(i * knots + k) * d..][..d], &z[(i * knots + k + 1) * d..][..d]);
            out.extend(lo.iter().zip(hi).map(|(l, h)| std * ((1.0 - a) * l + a * h)));
        }
    }
    out
}

/// Train the VQ-VAE on `cache` into `opts.run_dir`; also writes `codebook.json`.
pub fn train_vqvae(
    cache: &Path,
    cfg_src: &ConfigSource,
    adjust: impl FnOnce(&mut VqTrainConfig),
    opts: &RunOptions,
) -> Result<(TrainReport, Vec<CodebookReport>)> {
    let ds = CacheDataset::open_splits(cache, &[Split::Train, Split::Val])?;
    let info = DataInfo::from_meta(&ds.meta);
    let mut cfg = VqTrainConfig::resolve(cfg_src, &info)?;
    adjust(&mut cfg);
    let rds = match &cfg.data.rollouts {
        Some(r) => Some(CacheDataset::open_splits(&r.cache, &[Split::Train])?),
        None => None,
    };
    let task = match &rds {
        Some(rds) => VqTask::new(&ds, &cfg).with_rollouts(rds)?,
        None => VqTask::new(&ds, &cfg),
    };
    let mut json = serde_json::to_value(&cfg).expect("config serialises");
    json["task"] = "vqvae".into();
    setup_run_dir(&opts.run_dir, &json, &info, &ds.stats, opts.resume)?;
    let out = trainer::train(&task, |d| cfg.model.init(d), &cfg.optim, &cfg.schedule, &cfg.train, opts)?;
    out.kept().save(&cfg.model, &opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
    let report = task.codebook_report();
    let usage = serde_json::json!({
        "restarted_codes": *task.restarted.borrow(),
        "codebooks": report.iter().map(|r| serde_json::json!({
            "name": r.name, "size": r.size, "used": r.used, "perplexity": r.perplexity,
        })).collect::<Vec<_>>(),
    });
    unigesture_io::write_atomic(&opts.run_dir.join("codebook.json"), &serde_json::to_vec_pretty(&usage).expect("json"))?;
    Ok((TrainReport::new(opts.run_dir.clone(), &out, task.len(Part::Train), task.valid.len()), report))
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn correlated_noise_is_linear_between_knots_and_has_the_asked_std() {
        let (b, t, d, every, std) = (3, 20, 5, 4, 0.5);
        let n = correlated_noise(b, t, d, every, std, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(n.len(), b * t * d);
        let at = |i: usize, f: usize, c: usize| n[(i * t + f) * d + c];
        for i in 0..b {
            for c in 0..d {
                // frames 0, 4, 8, … are knots; the frames between lie on the line through them
                for k in 0..t / every - 1 {
                    let (lo, hi) = (at(i, k * every, c), at(i, (k + 1) * every, c));
                    for j in 1..every {
                        let want = lo + (hi - lo) * j as f32 / every as f32;
                        assert!((at(i, k * every + j, c) - want).abs() < 1e-5, "frame {} channel {c}", k * every + j);
                    }
                }
            }
        }
        // white noise (every = 1): std as asked, mean 0, over 40000 draws
        let w = correlated_noise(8, 1000, 5, 1, std, &mut ChaCha8Rng::seed_from_u64(2));
        let mean = w.iter().map(|&x| x as f64).sum::<f64>() / w.len() as f64;
        let sd = (w.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
        assert!(mean.abs() < 0.01 && (sd - std as f64).abs() < 0.01, "mean {mean}, std {sd}");
        // neighbouring frames: independent when white, correlated with knots 4 frames apart
        let lag1 = |v: &[f32], t: usize| {
            let (mut s, mut q) = (0.0f64, 0.0f64);
            for f in 0..v.len() / 5 - 1 {
                if (f + 1) % t != 0 {
                    s += (v[f * 5] * v[(f + 1) * 5]) as f64;
                    q += (v[f * 5] as f64).powi(2);
                }
            }
            s / q
        };
        let c = correlated_noise(8, 1000, 5, 4, std, &mut ChaCha8Rng::seed_from_u64(3));
        assert!(
            lag1(&w, 1000).abs() < 0.05 && lag1(&c, 1000) > 0.7,
            "lag-1 correlation {} white, {} every 4",
            lag1(&w, 1000),
            lag1(&c, 1000)
        );
        // the same generator state gives the same noise
        assert_eq!(n, correlated_noise(b, t, d, every, std, &mut ChaCha8Rng::seed_from_u64(1)));
    }

    #[test]
    fn a_negative_or_nan_input_noise_and_zero_noise_frames_are_refused_by_name() {
        let dims = unigesture_models::bundle::Dims { body: 453, face: 51, audio: 84 };
        let info = DataInfo { audio_features: "mel".into(), fps: 30.0, dims, styles: vec!["1_wayne".into()], face_names: vec![] };
        for (body, face, frames) in [(-0.1, 0.0, 1), (0.0, f32::NAN, 1), (0.3, 0.3, 0)] {
            let mut c = VqTrainConfig::tiny();
            c.model.body_dim = 453;
            (c.data.input_noise_body, c.data.input_noise_face, c.data.input_noise_frames) = (body, face, frames);
            // TOML, which (unlike JSON) writes NaN
            let tmp = tempfile::tempdir().unwrap();
            let p = tmp.path().join("vq.toml");
            std::fs::write(&p, toml::to_string(&c).unwrap()).unwrap();
            let e = VqTrainConfig::resolve(&ConfigSource::File(p.clone()), &info).unwrap_err().to_string();
            assert!(e.contains("data.input_noise") && e.contains("vq.toml"), "{body} {face} {frames}: {e}");
        }
        // the presets resolve with the option off, and a config without the fields reads as off
        let c = VqTrainConfig::resolve(&ConfigSource::Tiny, &info).unwrap();
        assert_eq!((c.data.input_noise_body, c.data.input_noise_face, c.data.input_noise_frames), (0.0, 0.0, 1));
        let mut j = serde_json::to_value(VqTrainConfig::tiny()).unwrap();
        j["data"].as_object_mut().unwrap().retain(|k, _| !k.starts_with("input_noise"));
        let old: VqTrainConfig = serde_json::from_value(j).unwrap();
        assert_eq!(old.data, VqTrainConfig::tiny().data);
    }
}
