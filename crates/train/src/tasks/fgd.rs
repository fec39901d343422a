//! Training the FGD motion autoencoder (SPEC §8) on windows of global joint positions of the
//! train split.
//!
//! The input of the metric, fixed here once for real and generated motion alike
//! ([`fgd_positions`]): raw 453-d body features → forward kinematics on the BEAT skeleton →
//! per frame the 75 joint positions with the root's horizontal position (x, z) of that frame
//! subtracted (so the metric sees the body's motion, not where the speaker stands), y kept;
//! `[x₀,y₀,z₀,x₁,…]` per frame. These are normalised with statistics of the train split saved as
//! `RUN/stats/positions.json` (the encoder's input statistics, carried into the bundle).

use std::path::Path;

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_models::fgd::{FgdAutoencoder, FgdConfig};
use unigesture_models::stats::{NormStats, StatsAccumulator};
use unigesture_motion::{beat_skeleton, BodyMotion, Skeleton};

use super::{tensor3, TrainReport};
use crate::arrays::Matrix;
use crate::config::{fit_dim, read_file, ConfigSource};
use crate::dataset::{CacheDataset, Stream, Window};
use crate::error::{Result, TrainError};
use crate::optim::{OptimConfig, ScheduleConfig};
use crate::run::{setup_run_dir, DataInfo};
use crate::trainer::{self, LoopConfig, Part, RunOptions, Task};

/// The FGD input of raw body features `[frames, 3 + 6J]` (module docs): `[frames, 3J]`.
pub fn fgd_positions(body: &[f32], frames: usize, fps: f64, skel: &Skeleton) -> Result<Vec<f32>> {
    let m = BodyMotion::from_features(body, frames, skel.num_joints(), fps).map_err(|e| TrainError::dataset("FGD positions", e))?;
    Ok(m.root_relative_positions(skel).into_iter().map(|v| v as f32).collect())
}

/// The statistics file of the encoder's input inside a run / bundle part.
pub const POSITION_STATS: &str = "stats/positions.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FgdData {
    pub stride: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FgdTrainConfig {
    pub model: FgdConfig,
    pub data: FgdData,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    #[serde(rename = "loop")]
    pub train: LoopConfig,
}

impl FgdTrainConfig {
    /// GENEA-style: Adam 1e-3 (0.9, 0.999) on 34-frame windows every 10 frames.
    pub fn paper() -> Self {
        Self {
            model: FgdConfig::paper(),
            data: FgdData { stride: 10 },
            optim: OptimConfig::adam(1e-3, 0.9, 0.999),
            schedule: ScheduleConfig::constant(),
            train: LoopConfig::new(128, 50, 1000, 20),
        }
    }

    pub fn tiny() -> Self {
        Self {
            model: FgdConfig::tiny(),
            data: FgdData { stride: 6 },
            optim: OptimConfig::adam(2e-3, 0.9, 0.999),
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
        let joints = info.dims.body.saturating_sub(3) / 6;
        fit_dim(&mut c.model.n_joints, joints, "model.n_joints", src)?;
        c.model.validate().map_err(|e| TrainError::config_check(src.name(), e))?;
        if c.data.stride == 0 {
            return Err(TrainError::config(src.name(), "data.stride must be positive"));
        }
        Ok(c)
    }
}

pub struct FgdTask<'a> {
    pub cfg: &'a FgdTrainConfig,
    /// Normalised positions per take (index aligned with the dataset's takes; empty = unused).
    pub positions: Vec<Matrix>,
    pub stats: NormStats,
    pub train: Vec<Window>,
    pub valid: Vec<Window>,
}

impl<'a> FgdTask<'a> {
    /// Positions of every train / val take (FK of the denormalised body), normalised with the
    /// train split's statistics.
    pub fn new(ds: &CacheDataset, cfg: &'a FgdTrainConfig) -> Result<Self> {
        let skel = beat_skeleton();
        if skel.num_joints() != cfg.model.n_joints {
            return Err(TrainError::config(
                "fgd",
                format!("the BEAT skeleton has {} joints, the config {}", skel.num_joints(), cfg.model.n_joints),
            ));
        }
        let dim = cfg.model.input_dim();
        let mut acc = StatsAccumulator::new(dim);
        let mut positions = Vec::with_capacity(ds.takes.len());
        for t in &ds.takes {
            let raw = t.raw(Stream::Body);
            let p = fgd_positions(&raw, t.frames(), ds.meta.fps, &skel)?;
            if t.split == Split::Train {
                acc.push_frames(&p).map_err(|e| TrainError::dataset(&t.id, e))?;
            }
            positions.push(Matrix::new(t.frames(), dim, p));
        }
        let stats = acc.finish().map_err(|e| TrainError::dataset("FGD position statistics", e))?;
        for m in &mut positions {
            stats.normalise(&mut m.data).map_err(|e| TrainError::dataset("normalising FGD positions", e))?;
        }
        let w = cfg.model.window;
        let windows = |split: Split, stride: usize| {
            let mut out = Vec::new();
            for (i, t) in ds.takes.iter().enumerate().filter(|(_, t)| t.split == split) {
                let mut s = 0;
                while s + w <= t.frames() {
                    out.push(Window { take: i, start: s });
                    s += stride;
                }
            }
            out
        };
        Ok(Self { cfg, stats, train: windows(Split::Train, cfg.data.stride), valid: windows(Split::Val, w), positions })
    }
}

impl Task for FgdTask<'_> {
    type Model = FgdAutoencoder;
    type Batch = (usize, Vec<f32>);

    fn len(&self, part: Part) -> usize {
        super::part_windows(part, &self.train, &self.valid).len()
    }

    fn batch(&self, part: Part, indices: &[usize]) -> (usize, Vec<f32>) {
        let mut v = Vec::new();
        for w in super::pick_windows(part, &self.train, &self.valid, indices) {
            v.extend_from_slice(self.positions[w.take].rows_slice(w.start, self.cfg.model.window));
        }
        (indices.len(), v)
    }

    fn loss(&self, model: &FgdAutoencoder, b: &(usize, Vec<f32>), device: &Device, _rng: &mut ChaCha8Rng) -> Tensor<1> {
        let x = tensor3(b.1.clone(), [b.0, self.cfg.model.window, self.cfg.model.input_dim()], device);
        let out = model.forward(x.clone());
        FgdAutoencoder::loss(out.recon, x)
    }
}

/// Train the FGD autoencoder on `cache` into `opts.run_dir` (+ `stats/positions.json`).
pub fn train_fgd(cache: &Path, cfg_src: &ConfigSource, adjust: impl FnOnce(&mut FgdTrainConfig), opts: &RunOptions) -> Result<TrainReport> {
    let ds = CacheDataset::open_splits(cache, &[Split::Train, Split::Val])?;
    let info = DataInfo::from_meta(&ds.meta);
    let mut cfg = FgdTrainConfig::resolve(cfg_src, &info)?;
    adjust(&mut cfg);
    let task = FgdTask::new(&ds, &cfg)?;
    let mut json = serde_json::to_value(&cfg).expect("config serialises");
    json["task"] = "fgd".into();
    setup_run_dir(&opts.run_dir, &json, &info, &ds.stats, opts.resume)?;
    let sp = opts.run_dir.join(POSITION_STATS);
    task.stats.save(&sp).map_err(|e| TrainError::record(&sp, e))?;
    let out = trainer::train(&task, |d| cfg.model.init(d), &cfg.optim, &cfg.schedule, &cfg.train, opts)?;
    out.kept().save(&cfg.model, &opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
    Ok(TrainReport::new(opts.run_dir.clone(), &out, task.train.len(), task.valid.len()))
}
