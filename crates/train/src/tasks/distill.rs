//! Few-step sampling by distillation of a trained body denoiser (SPEC §6's sampler, issue 12 §3).
//!
//! Teacher: a trained body run, frozen, on its inference view. Student: a copy of the teacher's
//! weights (same config), trained so that its `K`-step deterministic DDIM sample matches the
//! teacher's `N`-step deterministic DDIM sample from the same `x_T` under the same condition.
//! Per batch (the body task's window pairs, [`BodyTask`]):
//! * the condition as [`super::body::body_loss`] builds it: seed = the window's first `n_seed`
//!   frames, style, audio, the Transformer-XL memory from the previous window (each network its
//!   own, as in sampling), the classifier-free mask drawn per sample with the model's
//!   `cond_mask_prob` (so that guidance, eq. 5, still has both halves to mix);
//! * `x_T ~ N(0, I)`, drawn after the mask from the same rng;
//! * target `x̃0 = DDIM_N^teacher(x_T, c)` (η = 0, the mean path of [`sample`]), no gradient;
//!   with `teacher_audio_guidance` λ > 0 the teacher runs under audio guidance
//!   ([`Guided`]`::new(teacher, 1).with_audio(λ)`: `(1+λ)·D(c) − λ·D(c without audio)` at every
//!   step, each form with its own memory), so that the student learns the guided sample in its
//!   `K` plain evaluations instead of `K` on a doubled batch. A sample whose mask already drops
//!   the audio has `c = c without audio`: its target is the teacher's plain audio-free sample;
//!   one whose mask drops seed and style gets the guided unconditional sample;
//! * student `x^(K) = DDIM_K^student(x_T, c)` on `K` steps placed by `student_spacing` with
//!   η = 0, the gradient flowing through all `K` evaluations; with η = 0 the last DDIM step
//!   returns that evaluation's `x̂0` (`ᾱ_prev = 1`), so `x^(K)` is the student's final `x̂0`;
//! * `L = Huber(x^(K), x̃0) + w_v·Huber(Δx^(K), Δx̃0) + w₁·Huber(x̂0^(1), x̃0)` with `Δ` the
//!   frame-to-frame difference along time (`w_v = velocity_weight`, 0 by default: the
//!   student's error in velocity, which a plain pose loss lets through as jitter), and `x̂0^(1)`
//!   the student's first evaluation (`w₁ = first_step_weight`, 0 by default).
//!
//! The run folder has the body run format (`config.json`, `model.safetensors`, `data.json`,
//! `stats/`, `train.json` with `task = "distill"` and the teacher's `model` / `data`) and
//! `distill.json` ([`DistillInfo`]): the student's `K`, the teacher's path and `N`, and the audio
//! guidance λ its samples carry (the sampler runs such a student without guidance of its own:
//! `Generator` in unigesture-generate).

use std::path::Path;

use burn::nn::DropoutConfig;
use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_models::body::{BodyCond, BodyDenoiser, BodyNetwork, CondMask, Memory};
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::diffusion::{gaussian, sample, Ddim, GaussianDiffusion, Guided, Scheduler, Spacing};
use unigesture_models::vqvae::frame_diff;

use super::body::{huber_loss, memory_pass, BodyBatch, BodyPairBatch, BodyTask, BodyTrainConfig};
use super::TrainReport;
use crate::cache::CacheStats;
use crate::config::{read_file, ConfigSource};
use crate::dataset::CacheDataset;
use crate::error::{Result, TrainError};
use crate::optim::{OptimConfig, ScheduleConfig};
use crate::run::{setup_run_dir, DataInfo};
use crate::trainer::{self, LoopConfig, Part, RunOptions, Task};

pub use unigesture_models::bundle::{DistillInfo, DISTILL_INFO};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistillTrainConfig {
    /// `N`: DDIM steps of the teacher's target.
    pub teacher_steps: usize,
    /// `K`: DDIM steps of the student.
    pub student_steps: usize,
    /// Where the student's `K` steps lie ([`Spacing`]; the teacher's `N` are evenly respaced, as
    /// `generate --steps N` runs them). Recorded in `distill.json` for the sampler.
    #[serde(default)]
    pub student_spacing: Spacing,
    /// `w₁`: weight of the extra loss on the student's first-evaluation `x̂0`.
    #[serde(default)]
    pub first_step_weight: f64,
    /// `w_v`: weight of the loss on the frame-to-frame velocity of the student's sample.
    #[serde(default)]
    pub velocity_weight: f64,
    /// Dropout of the student's layers while it trains (`None`: the teacher's `dropout`). A
    /// setting of training only: the student's saved config is the teacher's.
    #[serde(default)]
    pub student_dropout: Option<f64>,
    /// λ: audio guidance of the teacher's target (module docs; 0: the plain teacher). Needs a
    /// teacher trained with `audio_mask_prob > 0`; recorded in `distill.json`.
    #[serde(default)]
    pub teacher_audio_guidance: f64,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    #[serde(rename = "loop")]
    pub train: LoopConfig,
}

impl DistillTrainConfig {
    /// The paper-size denoiser: N = 50, K = 2 on trailing steps (the tiny preset's measured choice,
    /// not measured at this size), AdamW 1e-5, batch 64.
    pub fn paper() -> Self {
        Self {
            teacher_steps: 50,
            student_steps: 2,
            student_spacing: Spacing::Trailing,
            first_step_weight: 0.0,
            velocity_weight: 0.0,
            student_dropout: None,
            teacher_audio_guidance: 0.0,
            optim: OptimConfig::adamw(1e-5),
            schedule: ScheduleConfig::constant(),
            train: LoopConfig::new(64, 20, 500, 8),
        }
    }

    /// The tiny denoiser on CPU: N = 50, K = 2 on trailing steps (`[999, 499]`), AdamW 1e-4,
    /// batch 16, 4000 steps (about 9 min on 2 cores; 4.5 with N = 10). Measured on the demo
    /// bundle's teacher and fusion, on voices it never heard (the test split of `synth --speakers 4
    /// --takes 12 --seconds 30 --seed 1`, 16 takes × 2 seeds), fused FGD / the diffusion's own FGD /
    /// B̂ jerk (the ground truth's 7461), against the teacher's DDIM-10 at 9.66 / 7.76 / 7631:
    ///
    /// | student (4000 steps unless said) | fused FGD | B̂ FGD | B̂ jerk |
    /// |---|---|---|---|
    /// | N = 10, linspace `[999, 0]` (the previous preset) | 13.48 | 10.92 | 12456 |
    /// | the same, 8000 steps | 13.41 | 11.94 | 12672 |
    /// | the same, `student_dropout` 0.25 | 13.15 | 13.35 | 12824 |
    /// | the same, `velocity_weight` 2 | 14.57 | 11.59 | 11153 |
    /// | N = 10, trailing | 12.21 | 10.27 | 18986 |
    /// | N = 10, trailing, `velocity_weight` 4 | 15.23 | 13.02 | 14274 |
    /// | **N = 50, trailing** | **9.95** | 9.91 | 19323 |
    /// | plain DDIM-2 of the teacher, linspace / trailing | 20.8 / 18.73 | 15.7 / 15.99 | – / 21002 |
    ///
    /// At seeds 2 and 3 the N = 50 student has fused FGD 9.36 against DDIM-10's 11.85 (velocity
    /// CCA 0.593 against 0.615; at seeds 0 and 1 0.608 against 0.623). With linspace steps the
    /// second evaluation is at `t = 0` and changes little; trailing steps give it half the noise to
    /// remove, and what it leaves is jitter (the B̂ jerk) that the fusion smooths. The student's
    /// own output stays 1.3× the teacher's FGD: two evaluations of this 32-wide network do not
    /// reach ten. The same preset against the look-ahead body of the session-14 demo bundle
    /// (`mel+ahead=0.4`, audio 32; crates/features/src/ahead.rs), the same split, FGD by that
    /// bundle's own encoder: fused / B̂ FGD 4.50 / 3.82 against that teacher's DDIM-10 7.94 / 6.86 and
    /// DDIM-50 11.53 / 7.51, B̂ jerk 20292 (DDIM-50 8292): with a teacher that follows the audio
    /// better the student beats it on FGD and stays as jittery. Earlier (the teacher of session 10,
    /// its own test split, 8 takes): at 6 seeds
    /// `first_step_weight` 1 and `student_dropout` 0 did worse.
    ///
    /// With `teacher_audio_guidance` 0.5 (`train distill --audio-guidance 0.5`; 4000 steps, 18 min
    /// beside other jobs: the teacher's steps run on two forms) against the session-18 demo body
    /// (the synchronous corpus, `mel+ahead=0.6`, 20000 steps, `audio_mask_prob` 0.15), the same
    /// protocol on that corpus's test split (mean pose FGD 101.0, BC out of sync 0.281): the
    /// student's own output FGD 1.29 against its teacher's DDIM-10 at λ = 0.5 5.03, velocity CCA
    /// 0.580 / 0.556, BC 0.323 / 0.316; fused with a VQ-VAE trained on the student's rollouts FGD
    /// 1.79, CCA 0.602, BC 0.333 (assets/demo/README.md). A student of a *plain* teacher trained with
    /// the audio dropped (session 17, a 10000-step body) did not take guidance at sampling (BC
    /// 0.25-0.26 at λ 0-1): the guidance has to be in the target.
    pub fn tiny() -> Self {
        Self {
            teacher_steps: 50,
            student_steps: 2,
            student_spacing: Spacing::Trailing,
            first_step_weight: 0.0,
            velocity_weight: 0.0,
            student_dropout: None,
            teacher_audio_guidance: 0.0,
            optim: OptimConfig::adamw(1e-4),
            schedule: ScheduleConfig::cosine(20, 0.1),
            train: LoopConfig { max_steps: Some(4000), ..LoopConfig::new(16, 20, 500, 4) },
        }
    }

    pub fn resolve(src: &ConfigSource, diffusion_steps: usize) -> Result<Self> {
        let c = match src {
            ConfigSource::Paper => Self::paper(),
            ConfigSource::Tiny => Self::tiny(),
            ConfigSource::File(p) => read_file(p)?,
        };
        c.check(&src.name(), diffusion_steps)?;
        Ok(c)
    }

    /// Steps within `1..=T`, a finite non-negative first-step weight.
    pub fn check(&self, source: &str, diffusion_steps: usize) -> Result<()> {
        for (what, s) in [("teacher_steps", self.teacher_steps), ("student_steps", self.student_steps)] {
            if s == 0 || s > diffusion_steps {
                return Err(TrainError::config(source, format!("{what} = {s}: must be 1..={diffusion_steps} (the teacher's T)")));
            }
        }
        if let Some(p) = self.student_dropout.filter(|p| !(0.0..1.0).contains(p)) {
            return Err(TrainError::config(source, format!("student_dropout = {p} must be in [0, 1)")));
        }
        for (what, w) in [
            ("first_step_weight", self.first_step_weight),
            ("velocity_weight", self.velocity_weight),
            ("teacher_audio_guidance", self.teacher_audio_guidance),
        ] {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(TrainError::config(source, format!("{what} = {w} must be ≥ 0")));
            }
        }
        Ok(())
    }
}

/// What [`distill_loss`] computed, for logging and tests.
#[derive(Clone, Debug)]
pub struct DistillLoss {
    /// Scalar loss, differentiable in the student.
    pub loss: Tensor<1>,
    /// `Huber(x^(K), x̃0)` alone (no gradient).
    pub final_loss: f32,
    pub mask: CondMask,
    /// The student's `K`-step sample `x^(K)` and the teacher's target `x̃0` (detached).
    pub student: Tensor<3>,
    pub target: Tensor<3>,
}

/// `t` on the device the teacher runs on (the plain view of an autodiff tensor).
fn plain<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    if t.device().is_autodiff() {
        t.inner()
    } else {
        t
    }
}

/// The teacher's deterministic `N`-step DDIM sample from `x_t` (plain device) under `batch`'s
/// condition with `mask`, at audio guidance `audio_guidance` (0: the plain teacher); the memory
/// is the teacher's own on the previous window (under guidance one per form, as chunked sampling
/// carries it).
pub fn teacher_sample<N: BodyNetwork + ?Sized>(
    teacher: &N,
    diffusion: &GaussianDiffusion,
    steps: usize,
    audio_guidance: f64,
    batch: &BodyBatch,
    mask: &CondMask,
    x_t: Tensor<3>,
) -> Tensor<3> {
    let guided = Guided::new(teacher, 1.0).with_audio(audio_guidance);
    let (seed, style, audio) = (plain(batch.seed.clone()), plain(batch.style.clone()), plain(batch.audio.clone()));
    let memory = batch.prev.as_ref().and_then(|p| {
        let c = BodyCond::new(plain(p.seed.clone()), style.clone(), plain(p.audio.clone())).with_mask(mask.clone());
        guided.memory(plain(p.motion.clone()), &c)
    });
    let cond = BodyCond::new(seed, style, audio).with_mask(mask.clone()).with_memory(memory);
    sample(&guided, &Ddim::new(diffusion, steps, 0.0), &cond, x_t, None)
}

/// The student's deterministic `K`-step DDIM run (steps placed by `spacing`) from `x_t` through
/// `forward` (differentiable): every evaluation's `x̂0` in visiting order and the final sample.
pub fn student_sample(
    student: &BodyDenoiser,
    diffusion: &GaussianDiffusion,
    steps: usize,
    spacing: Spacing,
    cond: &BodyCond,
    mut x: Tensor<3>,
) -> (Vec<Tensor<3>>, Tensor<3>) {
    let b = x.dims()[0];
    let ddim = Ddim::with_spacing(diffusion, steps, 0.0, spacing);
    let mut x0s = Vec::with_capacity(steps);
    for (k, &t) in ddim.timesteps().iter().enumerate() {
        let x0 = student.forward(x.clone(), &vec![t; b], cond).x0;
        x = ddim.step(x, x0.clone(), k, None);
        x0s.push(x0);
    }
    (x0s, x)
}

/// One distillation objective evaluation (module docs): draws the classifier-free mask, then
/// `x_T`, from `rng`. `teacher` runs on the plain device of `batch`'s tensors (their inner
/// device when they are autodiff); the student on `batch`'s device.
pub fn distill_loss<N: BodyNetwork + ?Sized>(
    student: &BodyDenoiser,
    teacher: &N,
    diffusion: &GaussianDiffusion,
    cfg: &DistillTrainConfig,
    batch: &BodyBatch,
    rng: &mut ChaCha8Rng,
) -> DistillLoss {
    let device = batch.motion.device();
    let dims = batch.motion.dims();
    let mask = CondMask::sample(dims[0], student.config().cond_mask_prob, student.config().audio_drop(), rng);
    let x_t = gaussian(dims, rng, &device);
    let target = teacher_sample(teacher, diffusion, cfg.teacher_steps, cfg.teacher_audio_guidance, batch, &mask, plain(x_t.clone()));
    let target = if device.is_autodiff() { Tensor::from_inner(target) } else { target };
    let memory: Option<Memory> = memory_pass(student, batch, &mask);
    let cond = BodyCond::new(batch.seed.clone(), batch.style.clone(), batch.audio.clone()).with_mask(mask.clone()).with_memory(memory);
    let (x0s, out) = student_sample(student, diffusion, cfg.student_steps, cfg.student_spacing, &cond, x_t);
    let final_term = huber_loss(out.clone(), target.clone());
    let final_loss: f32 = final_term.clone().detach().into_scalar();
    let mut loss = final_term;
    if cfg.velocity_weight > 0.0 && dims[1] > 1 {
        loss = loss + huber_loss(frame_diff(out.clone()), frame_diff(target.clone())).mul_scalar(cfg.velocity_weight);
    }
    if cfg.first_step_weight > 0.0 && x0s.len() > 1 {
        loss = loss + huber_loss(x0s[0].clone(), target.clone()).mul_scalar(cfg.first_step_weight);
    }
    DistillLoss { loss, final_loss, mask, student: out.detach(), target }
}

/// The frozen teacher: the network on the plain flex device and, there, its CPU engine.
pub struct Teacher {
    pub model: BodyDenoiser,
    cpu: Option<CpuDenoiser>,
}

impl Teacher {
    pub fn new(model: BodyDenoiser) -> Self {
        let cpu = CpuDenoiser::new(&model);
        Self { model, cpu }
    }
}

/// Distillation over the body task's window pairs.
pub struct DistillTask<'a> {
    pub body: BodyTask<'a>,
    pub cfg: &'a DistillTrainConfig,
    pub teacher: Teacher,
}

impl Task for DistillTask<'_> {
    type Model = BodyDenoiser;
    type Batch = BodyPairBatch;

    fn len(&self, part: Part) -> usize {
        self.body.len(part)
    }

    fn batch(&self, part: Part, indices: &[usize]) -> BodyPairBatch {
        self.body.batch(part, indices)
    }

    fn loss(&self, model: &BodyDenoiser, b: &BodyPairBatch, device: &Device, rng: &mut ChaCha8Rng) -> Tensor<1> {
        let batch = self.body.tensors(b, device);
        let d = &self.body.diffusion;
        match &self.teacher.cpu {
            Some(cpu) => distill_loss(model, cpu, d, self.cfg, &batch, rng).loss,
            None => distill_loss(model, &self.teacher.model, d, self.cfg, &batch, rng).loss,
        }
    }
}

/// `model` with every dropout layer at probability `p`; its config (what it saves) is unchanged.
pub fn with_dropout(mut model: BodyDenoiser, p: f64) -> BodyDenoiser {
    model.local.dropout = DropoutConfig::new(p).init();
    for layer in &mut model.layers {
        layer.dropout = DropoutConfig::new(p).init();
    }
    model
}

/// The teacher run's body config (`train.json`), checked to be a body run.
pub fn read_teacher_config(teacher: &Path) -> Result<BodyTrainConfig> {
    let p = teacher.join("train.json");
    let v: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
    let task = v.get("task").and_then(|t| t.as_str()).unwrap_or("");
    if task != "body" {
        return Err(TrainError::config(teacher.display(), format!("is a `{task}` run: the teacher must be a `body` run")));
    }
    serde_json::from_value(v).map_err(|e| TrainError::parse(&p, e))
}

/// Distil the body run `teacher` on `cache` into `opts.run_dir` (module docs).
pub fn train_distill(
    cache: &Path,
    teacher: &Path,
    cfg_src: &ConfigSource,
    adjust: impl FnOnce(&mut DistillTrainConfig),
    opts: &RunOptions,
) -> Result<TrainReport> {
    let body_cfg = read_teacher_config(teacher)?;
    let ds = CacheDataset::open_splits(cache, &[Split::Train, Split::Val])?;
    let info = DataInfo::from_meta(&ds.meta);
    if DataInfo::read(teacher)? != info || CacheStats::read(teacher)? != ds.stats {
        return Err(TrainError::config(
            teacher.display(),
            format!("the teacher was trained on other data than the cache {} (data.json or stats differ)", cache.display()),
        ));
    }
    let mut cfg = DistillTrainConfig::resolve(cfg_src, body_cfg.data.diffusion_steps)?;
    adjust(&mut cfg);
    cfg.check(&cfg_src.name(), body_cfg.data.diffusion_steps)?;
    ds.check_emotions(body_cfg.model.emotions())?;
    let (teacher_model, student) = {
        let _guard = trainer::backend_rng_lock();
        let load = |d: &Device| BodyDenoiser::load(teacher, d).map_err(|e| TrainError::record(teacher, e));
        (load(&Device::flex())?, load(&Device::flex().autodiff())?)
    };
    if teacher_model.config() != &body_cfg.model {
        return Err(TrainError::config(teacher.display(), "config.json differs from train.json's model"));
    }
    if cfg.teacher_audio_guidance != 0.0 && body_cfg.model.audio_drop() == 0.0 {
        return Err(TrainError::config(
            teacher.display(),
            format!(
                "teacher_audio_guidance {} but the teacher was trained without dropping the audio (audio_mask_prob 0): it has no audio-free prediction to guide against",
                cfg.teacher_audio_guidance
            ),
        ));
    }
    let student = match cfg.student_dropout {
        Some(p) => with_dropout(student, p),
        None => student,
    };
    let task = DistillTask { body: BodyTask::new(&ds, &body_cfg), cfg: &cfg, teacher: Teacher::new(teacher_model) };
    let mut json = serde_json::to_value(&cfg).expect("config serialises");
    json["task"] = "distill".into();
    json["model"] = serde_json::to_value(&body_cfg.model).expect("config serialises");
    json["data"] = serde_json::to_value(&body_cfg.data).expect("config serialises");
    json["teacher"] = teacher.display().to_string().into();
    setup_run_dir(&opts.run_dir, &json, &info, &ds.stats, opts.resume)?;
    let record = DistillInfo {
        student_steps: cfg.student_steps,
        student_spacing: cfg.student_spacing,
        teacher_steps: cfg.teacher_steps,
        teacher: teacher.to_path_buf(),
        audio_guidance: cfg.teacher_audio_guidance,
    };
    unigesture_io::write_atomic(&opts.run_dir.join(DISTILL_INFO), &serde_json::to_vec_pretty(&record).expect("json"))?;
    let out = trainer::train(&task, move |_| student, &cfg.optim, &cfg.schedule, &cfg.train, opts)?;
    let model = out.kept();
    model.save(&opts.run_dir).map_err(|e| TrainError::record(&opts.run_dir, e))?;
    Ok(TrainReport::new(opts.run_dir.clone(), &out, task.body.train.len(), task.body.valid.len()))
}

#[cfg(test)]
mod tests;
