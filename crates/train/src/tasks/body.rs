//! Body diffusion training (SPEC §6): consecutive window pairs (see [`crate::dataset`]); the
//! current window is `x0`, its first `N_seed` frames the seed, the previous window the
//! Transformer-XL memory source. The objective (timestep, noise and classifier-free mask draws,
//! Huber loss on x0) is [`loss::body_loss`]. Paper optimiser: AdamW lr 3e-5.

pub mod loss;

pub use loss::{body_loss, huber_loss, memory_pass, BodyBatch, BodyLoss, PrevWindow};

use std::path::Path;

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_models::body::{BodyDenoiser, BodyDenoiserConfig, GlobalAttention};
use unigesture_models::diffusion::GaussianDiffusion;
use unigesture_models::face::style_code;

use super::{tensor3, TrainReport};
use crate::config::{fit_dim, read_file, ConfigSource};
use crate::dataset::{CacheDataset, Stream, Window};
use crate::error::{Result, TrainError};
use crate::optim::{OptimConfig, ScheduleConfig};
use crate::run::{setup_run_dir, DataInfo};
use crate::trainer::{self, LoopConfig, Part, RunOptions, Task};

/// Windows and diffusion length of the body trainer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyData {
    /// Frames between training pair starts.
    pub stride: usize,
    /// Diffusion steps T.
    pub diffusion_steps: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyTrainConfig {
    pub model: BodyDenoiserConfig,
    pub data: BodyData,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    #[serde(rename = "loop")]
    pub train: LoopConfig,
}

impl BodyTrainConfig {
    /// Paper: AdamW 3e-5, batch 256, T = 1000, windows of 144 frames with 24 seed frames.
    pub fn paper() -> Self {
        Self {
            model: BodyDenoiserConfig::paper(),
            data: BodyData { stride: 10, diffusion_steps: 1000 },
            optim: OptimConfig::adamw(3e-5),
            schedule: ScheduleConfig::constant(),
            train: LoopConfig::new(256, 400, 1000, 20),
        }
    }

    /// CPU smoke preset: the tiny denoiser (24-frame chunks, 4 seed frames).
    pub fn tiny() -> Self {
        Self {
            model: BodyDenoiserConfig::tiny(),
            data: BodyData { stride: 6, diffusion_steps: 1000 },
            optim: OptimConfig::adamw(1e-3),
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
        fit_dim(&mut c.model.pose_dim, info.dims.body, "model.pose_dim", src)?;
        fit_dim(&mut c.model.audio_dim, info.dims.audio, "model.audio_dim", src)?;
        fit_dim(&mut c.model.n_styles, info.styles.len(), "model.n_styles", src)?;
        c.model.validate().map_err(|e| TrainError::config_check(src.name(), e))?;
        if c.data.stride == 0 || c.data.diffusion_steps == 0 {
            return Err(TrainError::config(src.name(), "data.stride and data.diffusion_steps must be positive"));
        }
        Ok(c)
    }

    fn uses_memory(&self) -> bool {
        self.model.global_attention == GlobalAttention::TransformerXl
    }
}

/// A body batch (CPU): previous and current windows, `[B, N, ·]` each.
pub struct BodyPairBatch {
    pub b: usize,
    pub prev_motion: Vec<f32>,
    pub prev_audio: Vec<f32>,
    pub motion: Vec<f32>,
    pub audio: Vec<f32>,
    pub style: Vec<usize>,
    /// Emotion class per window (read only by a denoiser with `n_emotions > 0`).
    pub emotion: Vec<usize>,
}

pub struct BodyTask<'a> {
    pub ds: &'a CacheDataset,
    pub cfg: &'a BodyTrainConfig,
    pub diffusion: GaussianDiffusion,
    pub train: Vec<Window>,
    pub valid: Vec<Window>,
}

impl<'a> BodyTask<'a> {
    pub fn new(ds: &'a CacheDataset, cfg: &'a BodyTrainConfig) -> Self {
        let (n, ns) = (cfg.model.chunk_len, cfg.model.n_seed);
        Self {
            ds,
            cfg,
            diffusion: GaussianDiffusion::cosine(cfg.data.diffusion_steps),
            train: ds.pair_windows(Split::Train, n, ns, cfg.data.stride),
            valid: ds.pair_windows(Split::Val, n, ns, n - ns),
        }
    }
}

impl Task for BodyTask<'_> {
    type Model = BodyDenoiser;
    type Batch = BodyPairBatch;

    fn len(&self, part: Part) -> usize {
        super::part_windows(part, &self.train, &self.valid).len()
    }

    fn batch(&self, part: Part, indices: &[usize]) -> BodyPairBatch {
        let ws = super::pick_windows(part, &self.train, &self.valid, indices);
        let (n, ns) = (self.cfg.model.chunk_len, self.cfg.model.n_seed);
        let h = n - ns;
        let mem = self.cfg.uses_memory();
        BodyPairBatch {
            b: ws.len(),
            prev_motion: if mem { self.ds.stack(&ws, n, 0, Stream::Body) } else { Vec::new() },
            prev_audio: if mem { self.ds.stack(&ws, n, 0, Stream::Audio) } else { Vec::new() },
            motion: self.ds.stack(&ws, n, h, Stream::Body),
            audio: self.ds.stack(&ws, n, h, Stream::Audio),
            style: self.ds.styles(&ws),
            emotion: self.ds.emotions(&ws),
        }
    }

    fn loss(&self, model: &BodyDenoiser, b: &BodyPairBatch, device: &Device, rng: &mut ChaCha8Rng) -> Tensor<1> {
        body_loss(model, &self.diffusion, &self.tensors(b, device), rng).loss
    }
}

impl BodyTask<'_> {
    /// The batch as tensors on `device`: the current window as `x0`, its first `n_seed` frames as
    /// the seed, and the previous window (when the model uses memory).
    pub fn tensors(&self, b: &BodyPairBatch, device: &Device) -> BodyBatch {
        let c = &self.cfg.model;
        let (n, ns, d, a) = (c.chunk_len, c.n_seed, c.pose_dim, c.audio_dim);
        let motion = tensor3(b.motion.clone(), [b.b, n, d], device);
        let prev = self.cfg.uses_memory().then(|| {
            let m = tensor3(b.prev_motion.clone(), [b.b, n, d], device);
            PrevWindow { seed: m.clone().slice_dim(1, 0..ns), motion: m, audio: tensor3(b.prev_audio.clone(), [b.b, n, a], device) }
        });
        BodyBatch {
            seed: motion.clone().slice_dim(1, 0..ns),
            motion,
            style: style_code(&b.style, &b.emotion, c.n_styles, c.emotions(), device)
                .expect("style ids come from the cache's table, emotions checked when the run starts"),
            audio: tensor3(b.audio.clone(), [b.b, n, a], device),
            prev,
        }
    }
}

/// Train the body denoiser on `cache` into `opts.run_dir`.
pub fn train_body(
    cache: &Path,
    cfg_src: &ConfigSource,
    adjust: impl FnOnce(&mut BodyTrainConfig),
    opts: &RunOptions,
) -> Result<TrainReport> {
    let ds = CacheDataset::open_splits(cache, &[Split::Train, Split::Val])?;
    let info = DataInfo::from_meta(&ds.meta);
    let mut cfg = BodyTrainConfig::resolve(cfg_src, &info)?;
    adjust(&mut cfg);
    ds.check_emotions(cfg.model.emotions())?;
    let task = BodyTask::new(&ds, &cfg);
    let mut json = serde_json::to_value(&cfg).expect("config serialises");
    json["task"] = "body".into();
    setup_run_dir(&opts.run_dir, &json, &info, &ds.stats, opts.resume)?;
    let out = trainer::train(&task, |d| cfg.model.init(d), &cfg.optim, &cfg.schedule, &cfg.train, opts)?;
    let model = out.kept();
    model.save(&opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
    Ok(TrainReport::new(opts.run_dir.clone(), &out, task.train.len(), task.valid.len()))
}
