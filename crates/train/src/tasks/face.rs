//! Face generator training (SPEC §5): windows of `T` frames → features `[B,T,A]` + style
//! one-hot → predicted normalised blendshapes; loss MSE against the normalised targets.
//! Paper optimiser: Adam lr 1e-4, β (0.9, 0.999).
//!
//! Two settings:
//! - without an `encoder` section: the features are the cache's `audio` stream (the front end
//!   `prepare` ran), normalised with the cache's statistics; the run folder holds the
//!   generator (`config.json`, `model.safetensors`);
//! - with `encoder = { spec = "wav2vec2:DIR", layer, freeze_feature_encoder }` (CLI
//!   `--encoder`): the pretrained encoder reads each window's waveform and is fine-tuned end to
//!   end with the generator ([`encoder`] has the model, the time mapping and what is frozen);
//!   `model.audio_dim` is the encoder's width. The run folder also holds the fine-tuned encoder
//!   (`encoder/`: `config.json`, `preprocessor_config.json`, `model.safetensors`, loadable by
//!   `SpeechEncoder::load` and as the spec `wav2vec2:RUN/encoder`) and `encoder.json`
//!   ([`encoder::FaceEncoderInfo`]); `train bundle` carries both into the bundle.

use std::path::Path;

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_models::face::{mse_loss, style_code, FaceGenerator, FaceGeneratorConfig};

pub mod encoder;

use super::{tensor3, TrainReport};
use crate::config::{fit_dim, read_file, ConfigSource};
use crate::dataset::{CacheDataset, Stream, Window};
use crate::error::{Result, TrainError};
use crate::optim::{OptimConfig, ScheduleConfig};
use crate::run::{setup_run_dir, DataInfo};
use crate::trainer::{self, LoopConfig, Part, RunOptions, Task};

/// Windows of the face generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaceData {
    /// Frames per training window.
    pub window: usize,
    /// Frames between training window starts (validation windows do not overlap).
    pub stride: usize,
}

/// Everything that defines a face training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaceTrainConfig {
    pub model: FaceGeneratorConfig,
    pub data: FaceData,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    #[serde(rename = "loop")]
    pub train: LoopConfig,
    /// A trainable encoder in front of the generator (module docs); `None`: cache features.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder: Option<encoder::FaceEncoderConfig>,
}

impl FaceTrainConfig {
    /// Paper: Adam 1e-4 (0.9, 0.999); window 4 s (120 frames) every 1 s (paper silent).
    pub fn paper() -> Self {
        Self {
            model: FaceGeneratorConfig::paper(),
            data: FaceData { window: 120, stride: 30 },
            optim: OptimConfig::adam(1e-4, 0.9, 0.999),
            schedule: ScheduleConfig::constant(),
            train: LoopConfig::new(64, 100, 1000, 50),
            encoder: None,
        }
    }

    /// CPU preset: 1.6 s windows, a higher rate to learn in minutes, and a generator wider than
    /// the models' test size ([`FaceGeneratorConfig::tiny`]: 2×8 attention, 16 TCN channels,
    /// 6.5k parameters): 4×16 attention and 64 channels over dilations 1, 2, 4, 8 (125k). Measured
    /// on voices training never heard (issue 12; test split of another corpus seed, 4 speakers ×
    /// 60 takes, one voice per take, 3000 steps): L2 0.644× the mean face's against 0.698× for
    /// the 6.5k-parameter generator; on 12 takes per speaker the wider one overfits (1.13× against
    /// 0.87×).
    pub fn tiny() -> Self {
        Self {
            model: FaceGeneratorConfig {
                n_heads: 4,
                head_dim: 16,
                tcn_channels: 64,
                tcn_dilations: vec![1, 2, 4, 8],
                ..FaceGeneratorConfig::tiny()
            },
            data: FaceData { window: 48, stride: 8 },
            optim: OptimConfig::adam(2e-3, 0.9, 0.999),
            schedule: ScheduleConfig::cosine(20, 0.1),
            train: LoopConfig::new(16, 20, 200, 8),
            encoder: None,
        }
    }

    /// The generator's size set to the models' test size ([`FaceGeneratorConfig::tiny`]: attention
    /// heads and width, TCN channels and dilations), the data widths kept: for corpora of a few
    /// takes, which the tiny preset's wider generator overfits.
    pub fn use_small_generator(&mut self) {
        let small = FaceGeneratorConfig::tiny();
        let m = &mut self.model;
        (m.n_heads, m.head_dim, m.tcn_channels, m.tcn_dilations) = (small.n_heads, small.head_dim, small.tcn_channels, small.tcn_dilations);
    }

    /// The config named by `src`, fitted to the cache's widths (`model.audio_dim`: only
    /// without an encoder; [`train_face`] fits it to the encoder's width).
    pub fn resolve(src: &ConfigSource, info: &DataInfo) -> Result<Self> {
        let mut c = match src {
            ConfigSource::Paper => Self::paper(),
            ConfigSource::Tiny => Self::tiny(),
            ConfigSource::File(p) => read_file(p)?,
        };
        if c.encoder.is_none() {
            fit_dim(&mut c.model.audio_dim, info.dims.audio, "model.audio_dim", src)?;
        }
        fit_dim(&mut c.model.n_styles, info.styles.len(), "model.n_styles", src)?;
        fit_dim(&mut c.model.out_dim, info.dims.face, "model.out_dim", src)?;
        c.model.validate().map_err(|e| TrainError::config_check(src.name(), e))?;
        if c.data.window == 0 || c.data.stride == 0 {
            return Err(TrainError::config(src.name(), "data.window and data.stride must be positive"));
        }
        Ok(c)
    }
}

/// A face batch (CPU).
pub struct FaceBatch {
    pub shape: [usize; 3],
    pub audio: Vec<f32>,
    pub face: Vec<f32>,
    pub style: Vec<usize>,
    /// Emotion class per window (read only by a generator with `n_emotions > 0`).
    pub emotion: Vec<usize>,
}

/// The face generator over cache windows.
pub struct FaceTask<'a> {
    pub ds: &'a CacheDataset,
    pub cfg: &'a FaceTrainConfig,
    pub train: Vec<Window>,
    pub valid: Vec<Window>,
}

impl<'a> FaceTask<'a> {
    pub fn new(ds: &'a CacheDataset, cfg: &'a FaceTrainConfig) -> Self {
        let w = cfg.data.window;
        Self { ds, cfg, train: ds.windows(Split::Train, w, cfg.data.stride), valid: ds.windows(Split::Val, w, w) }
    }
}

impl Task for FaceTask<'_> {
    type Model = FaceGenerator;
    type Batch = FaceBatch;

    fn len(&self, part: Part) -> usize {
        super::part_windows(part, &self.train, &self.valid).len()
    }

    fn batch(&self, part: Part, indices: &[usize]) -> FaceBatch {
        let ws = super::pick_windows(part, &self.train, &self.valid, indices);
        let t = self.cfg.data.window;
        FaceBatch {
            shape: [ws.len(), t, self.ds.meta.dims.audio],
            audio: self.ds.stack(&ws, t, 0, Stream::Audio),
            face: self.ds.stack(&ws, t, 0, Stream::Face),
            style: self.ds.styles(&ws),
            emotion: self.ds.emotions(&ws),
        }
    }

    fn loss(&self, model: &FaceGenerator, b: &FaceBatch, device: &Device, _rng: &mut ChaCha8Rng) -> Tensor<1> {
        let [n, t, a] = b.shape;
        let x = tensor3(b.audio.clone(), [n, t, a], device);
        let y = tensor3(b.face.clone(), [n, t, self.ds.meta.dims.face], device);
        let m = &self.cfg.model;
        let s = style_code(&b.style, &b.emotion, m.n_styles, m.n_emotions, device)
            .expect("style ids come from the cache's table, emotions checked when the run starts");
        mse_loss(model.forward(x, s), y)
    }
}

/// The run folder's record of the fine-tuned encoder (`encoder.json`) and its folder.
pub const ENCODER_INFO: &str = "encoder.json";
pub use unigesture_models::bundle::ENCODER_DIR;

/// Train the face generator (with the encoder of `cfg.encoder`, if any) on `cache` into
/// `opts.run_dir` (module docs).
pub fn train_face(
    cache: &Path,
    cfg_src: &ConfigSource,
    adjust: impl FnOnce(&mut FaceTrainConfig),
    opts: &RunOptions,
) -> Result<TrainReport> {
    let ds = CacheDataset::open_splits(cache, &[Split::Train, Split::Val])?;
    let info = DataInfo::from_meta(&ds.meta);
    let mut cfg = FaceTrainConfig::resolve(cfg_src, &info)?;
    adjust(&mut cfg);
    ds.check_emotions(cfg.model.n_emotions)?;
    let pretrained = match &cfg.encoder {
        None => None,
        Some(e) => {
            let (enc, layer) = encoder::load_pretrained(e, &Device::flex().autodiff())?;
            let width = enc.config.hidden_size;
            if cfg_src.is_preset() {
                cfg.model.audio_dim = width;
            } else if cfg.model.audio_dim != width {
                return Err(TrainError::config(
                    cfg_src.name(),
                    format!("model.audio_dim is {} in the config but the encoder {} gives {width}", cfg.model.audio_dim, e.spec),
                ));
            }
            Some((enc, layer))
        }
    };
    let mut json = serde_json::to_value(&cfg).expect("config serialises");
    json["task"] = "face".into();
    let tp = opts.run_dir.join("train.json");
    if opts.resume && tp.is_file() {
        let old: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&tp)?).map_err(|e| TrainError::parse(&tp, e))?;
        if old.get("encoder") != json.get("encoder") {
            return Err(TrainError::checkpoint(&opts.run_dir, "cannot resume: `encoder` in train.json differs from the config given now"));
        }
    }
    setup_run_dir(&opts.run_dir, &json, &info, &ds.stats, opts.resume)?;
    let Some((enc, layer)) = pretrained else {
        let task = FaceTask::new(&ds, &cfg);
        let out = trainer::train(&task, |d| cfg.model.init(d), &cfg.optim, &cfg.schedule, &cfg.train, opts)?;
        out.kept().save(&cfg.model, &opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
        return Ok(TrainReport::new(opts.run_dir.clone(), &out, task.train.len(), task.valid.len()));
    };
    let task = encoder::EncodedFaceTask::new(&ds, &cfg, &enc, layer)?;
    let start = enc.model.clone();
    let out = trainer::train(
        &task,
        |d| encoder::EncodedFace { encoder: start, face: cfg.model.init(d) },
        &cfg.optim,
        &cfg.schedule,
        &cfg.train,
        opts,
    )?;
    let m = out.kept();
    m.face.save(&cfg.model, &opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
    let device = opts.devices.first().cloned().unwrap_or_else(Device::flex).inner();
    let tuned = unigesture_encoders::SpeechEncoder { model: m.encoder, device, ..enc };
    let edir = opts.run_dir.join(ENCODER_DIR);
    tuned.save(&edir).map_err(|e| TrainError::record(&edir, e))?;
    let e = cfg.encoder.as_ref().expect("encoder config");
    let rec = encoder::FaceEncoderInfo {
        family: tuned.family.name().to_string(),
        layer,
        pretrained: e.spec.clone(),
        freeze_feature_encoder: e.freeze_feature_encoder,
    };
    unigesture_io::write_atomic(&opts.run_dir.join(ENCODER_INFO), &serde_json::to_vec_pretty(&rec).expect("json"))?;
    Ok(TrainReport::new(opts.run_dir.clone(), &out, task.train.len(), task.valid.len()))
}
