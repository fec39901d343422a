//! The body denoiser of UnifiedGesture-F (SPEC §6, paper §2.2.1, eq. 4):
//! `x̂0 = Denoise(x_t, t, c)`, `c = [seed d, style s, audio a]`.
//!
//! # Network (B batch, T frames, D pose dim, widths of the paper preset)
//! ```text
//! t ─► sinusoidal(256) ─► Linear 256 ─► SiLU ─► Linear 256 ───────────────┐ T_emb
//! s [B,S] ─► Linear 64 (× keep_style) ─┐  (S = speakers [+ emotions])        │
//! d [B,n_seed·D] (× keep_seed) ─► Linear 192 ─┴─ concat ─► + T_emb = Z [B,256]
//! x_t [B,T,D] ─► Linear 256 = G ; a [B,T,A] ─► Linear 64 = A
//! concat(Z repeated, G, A) [B,T,576] ─► Linear 256 ─► cross-local attention (8×32, window 6)
//! ─► prepend Z as token [B,T+1,256] ─► global attention × 8 ─► drop token ─► Linear D = x̂0
//! ```
//! Classifier-free masking (reference `mask_cond`): a dropped style zeroes the style
//! *embedding* (after its linear layer); a dropped seed zeroes the seed *input* (before its
//! linear layer, so its bias stays). Masks are explicit inputs ([`CondMask`]); training draws
//! them with [`CondMask::sample`] (each of seed and style with probability `cond_mask_prob`,
//! independently); `c2 = [∅, ∅, a]` of eq. 5 is [`CondMask::drop_all`]. The paper and the
//! reference never drop the audio (`audio_mask_prob = 0`, the default). With
//! `audio_mask_prob > 0` (our extension) training also zeroes the audio *embedding* `A` (after
//! its linear layer, like the style) with that probability, so that the network learns
//! `D(x_t, t, [d, s, ∅])` as well and sampling can guide on the audio
//! ([`crate::diffusion::guidance`], `c3 = [d, s, ∅]`).
//!
//! Global attention: [`GlobalAttention::TransformerXl`] (paper; relative encodings, `u`/`v`
//! biases, segment memory) or [`GlobalAttention::Rotary`] (reference code = ablation
//! "- long-term attention": rotary applied once to the token sequence, vanilla post-norm encoder).
//! See [`crate::attention`] for the formulas.
//!
//! # Memory (Transformer-XL segment recurrence)
//! [`Memory`] holds, per global layer `l`, the input of layer `l` for the last `mem_len` frames
//! of the previous segment (the Z token excluded), detached. It is computed by
//! [`BodyDenoiser::memory`] on the previous segment's *clean* motion at `t = 0` with that
//! segment's conditions and the same [`CondMask`] as the current call, and fed to the next
//! call through [`BodyCond::memory`]. Training computes it without dropout (the plain-device
//! view of the model), exactly as sampling does. In the keys/values the memory precedes the current
//! segment `[Z, frame 0, …]`; query `i` of the current segment sits at position `M + i`.
//! The rotary variant ignores memory and [`BodyDenoiser::memory`] returns `None` for it.
//!
//! # Public API
//! * [`BodyDenoiserConfig`] (`paper()`, `tiny()`, burn `Config` + serde, `validate()`),
//!   `init(&device)`, `diffusion()` (its [`crate::diffusion::GaussianDiffusion`]).
//! * [`BodyDenoiser::forward`]`(x_t [B,T,D], t: &[usize], &BodyCond) -> BodyOutput { x0, memory }`.
//! * [`BodyDenoiser::memory`]`(x0_clean, &BodyCond) -> Option<Memory>`.
//! * [`BodyDenoiser::prepare`]`(&BodyCond) -> BodyCond`: the same conditions with their
//!   step-invariant work done (for the steps of one sampling run; `forward` gives the same
//!   output with either, up to rounding; `with_mask`, `with_memory`, `concat` and
//!   `without_cache` drop it). [`BodyCond::is_prepared`].
//! * [`BodyDenoiser::save`]`(dir)` / [`BodyDenoiser::load`]`(dir, &device)`: a checkpoint
//!   folder ([`crate::checkpoint`]: `config.json` + `model.safetensors`, written atomically).
//! * [`BodyCond`], [`CondMask`] (`keep_all`, `drop_all`, `sample`), [`Memory`].
//!
//! The diffusion process, samplers and guidance are in [`crate::diffusion`]; the training
//! objective is the training crate's.

use std::path::Path;

use crate::checkpoint::{self, CheckpointError};
use std::sync::Arc;

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;
use burn::tensor::TensorData;
use rand::Rng;

use crate::attention::{
    merge_heads, relative_encodings, rotary, rotary_tables, split_heads, CrossLocalAttention, GlobalLayer, LayerCache, LayerKind,
};

/// Errors of building, saving and loading a body denoiser.
#[derive(Debug, thiserror::Error)]
pub enum BodyModelError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("invalid body denoiser config: {0}")]
    Invalid(String),
    #[error("body denoiser input: {0}")]
    Input(String),
}

/// The global attention of the denoiser.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum GlobalAttention {
    /// Paper: Transformer-XL relative attention with segment memory.
    TransformerXl,
    /// Reference code (ablation "- long-term attention"): rotary + vanilla encoder.
    Rotary,
}

/// Every hyperparameter of the body denoiser. Defaults are the paper preset.
#[derive(Config, Debug, PartialEq)]
pub struct BodyDenoiserConfig {
    /// Pose features per frame (3 root + 75 × 6D = 453).
    #[config(default = 453)]
    pub pose_dim: usize,
    /// Audio features per frame (WavLM-Large: 1024).
    #[config(default = 1024)]
    pub audio_dim: usize,
    /// Number of styles (speakers) of the one-hot.
    #[config(default = 30)]
    pub n_styles: usize,
    /// Emotion classes whose one-hot follows the speaker's in the style code
    /// (`face::style_code`): `None` or 0 (the paper: speaker only) or BEAT's 8. An `Option` so
    /// that configs written before it read as `None` (burn's `Config` gives a missing field no
    /// default); read it with [`Self::emotions`].
    pub n_emotions: Option<usize>,
    /// Seed frames `N_seed`.
    #[config(default = 24)]
    pub n_seed: usize,
    /// Frames per chunk `N` (training window and sampling chunk).
    #[config(default = 144)]
    pub chunk_len: usize,
    /// Model width.
    #[config(default = 256)]
    pub latent_dim: usize,
    /// Style embedding width (the seed gets `latent_dim − style_dim`).
    #[config(default = 64)]
    pub style_dim: usize,
    /// Audio embedding width.
    #[config(default = 64)]
    pub audio_latent_dim: usize,
    #[config(default = 8)]
    pub n_heads: usize,
    #[config(default = 32)]
    pub head_dim: usize,
    /// Global attention layers.
    #[config(default = 8)]
    pub n_layers: usize,
    #[config(default = 1024)]
    pub ff_dim: usize,
    #[config(default = 0.1)]
    pub dropout: f64,
    /// Cross-local attention window (frames).
    #[config(default = 6)]
    pub local_window: usize,
    #[config(default = "GlobalAttention::TransformerXl")]
    pub global_attention: GlobalAttention,
    /// Transformer-XL memory length (frames of the previous segment kept).
    #[config(default = 144)]
    pub mem_len: usize,
    /// Classifier-free training: probability of dropping seed, and (independently) style.
    #[config(default = 0.1)]
    pub cond_mask_prob: f64,
    /// Probability of dropping the audio embedding in training (independently of seed and
    /// style), for audio guidance. `None` or 0 (paper, reference): the audio is never dropped.
    /// An `Option` so that configs written before the field existed read as 0 (burn's `Config`
    /// takes no serde attributes; a missing `Option` field reads as `None`). Read it with
    /// [`Self::audio_drop`].
    pub audio_mask_prob: Option<f64>,
    /// Diffusion steps `T` of the cosine schedule the network is trained on.
    #[config(default = 1000)]
    pub diffusion_steps: usize,
}

impl BodyDenoiserConfig {
    /// Emotion classes of the style code (`n_emotions`, `None` = 0).
    pub fn emotions(&self) -> usize {
        self.n_emotions.unwrap_or(0)
    }

    /// Width of the style code: `n_styles + n_emotions`.
    pub fn style_width(&self) -> usize {
        self.n_styles + self.emotions()
    }

    /// The paper's setting (SPEC §6).
    pub fn paper() -> Self {
        Self::new()
    }

    /// A small network with the same structure for CPU tests and smoke runs: data dimensions as
    /// the paper, widths 32 (4 heads × 8), 2 layers, FF 64, chunks of 24 frames with 4 seed frames.
    pub fn tiny() -> Self {
        Self::new()
            .with_n_seed(4)
            .with_chunk_len(24)
            .with_latent_dim(32)
            .with_style_dim(8)
            .with_audio_latent_dim(8)
            .with_n_heads(4)
            .with_head_dim(8)
            .with_n_layers(2)
            .with_ff_dim(64)
            .with_mem_len(24)
    }

    /// The probability of dropping the audio in training (`audio_mask_prob`, 0 when unset).
    pub fn audio_drop(&self) -> f64 {
        self.audio_mask_prob.unwrap_or(0.0)
    }

    /// The diffusion process this network belongs to (cosine schedule, `diffusion_steps`).
    pub fn diffusion(&self) -> crate::diffusion::GaussianDiffusion {
        crate::diffusion::GaussianDiffusion::cosine(self.diffusion_steps)
    }

    /// Checks the widths fit together.
    pub fn validate(&self) -> Result<(), BodyModelError> {
        let bad = |m: String| Err(BodyModelError::Invalid(m));
        if self.n_heads.checked_mul(self.head_dim) != Some(self.latent_dim) {
            return bad(format!("n_heads {} × head_dim {} != latent_dim {}", self.n_heads, self.head_dim, self.latent_dim));
        }
        if !self.head_dim.is_multiple_of(2) || !self.latent_dim.is_multiple_of(2) {
            return bad("head_dim and latent_dim must be even (rotary and sinusoidal encodings)".into());
        }
        if self.style_dim >= self.latent_dim {
            return bad(format!("style_dim {} must be below latent_dim {}", self.style_dim, self.latent_dim));
        }
        if self.pose_dim == 0 || self.audio_dim == 0 || self.n_styles == 0 || self.n_layers == 0 {
            return bad("pose_dim, audio_dim, n_styles and n_layers must be positive".into());
        }
        if self.n_seed == 0 || self.n_seed >= self.chunk_len {
            return bad(format!("n_seed {} must be in 1..chunk_len ({})", self.n_seed, self.chunk_len));
        }
        if self.diffusion_steps < 2 {
            return bad("diffusion_steps must be at least 2".into());
        }
        if self.local_window == 0 {
            return bad("local_window must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) || !(0.0..=1.0).contains(&self.cond_mask_prob) || !(0.0..1.0).contains(&self.audio_drop()) {
            return bad("dropout must be in [0, 1), cond_mask_prob in [0, 1] and audio_mask_prob in [0, 1)".into());
        }
        // Sizes a network on one machine can hold, checked before anything is allocated (a
        // config file that names a width of billions is refused, not attempted).
        let widths = [
            ("pose_dim", self.pose_dim),
            ("audio_dim", self.audio_dim),
            ("latent_dim", self.latent_dim),
            ("style_dim", self.style_dim),
            ("audio_latent_dim", self.audio_latent_dim),
            ("head_dim", self.head_dim),
            ("ff_dim", self.ff_dim),
            ("n_styles", self.n_styles),
            ("chunk_len", self.chunk_len),
            ("mem_len", self.mem_len),
            ("local_window", self.local_window),
        ];
        for (name, v) in widths {
            if v > crate::strict::MAX_WIDTH {
                return bad(format!("{name} {v} is beyond {} (no network of that size fits a machine)", crate::strict::MAX_WIDTH));
            }
        }
        if self.chunk_len + self.mem_len > 8192 {
            return bad(format!(
                "chunk_len {} + mem_len {} beyond 8192 frames (the attention's masks are that squared)",
                self.chunk_len, self.mem_len
            ));
        }
        if self.n_heads > 1024 || self.n_layers > 1024 || self.diffusion_steps > 1_000_000 {
            return bad(format!(
                "n_heads {}, n_layers {} or diffusion_steps {} beyond 1024, 1024 and 1000000",
                self.n_heads, self.n_layers, self.diffusion_steps
            ));
        }
        let (c, f) = (self.latent_dim as u128, self.ff_dim as u128);
        let params = (self.pose_dim as u128 + self.audio_dim as u128 + self.n_styles as u128) * c
            + self.audio_dim as u128 * self.audio_latent_dim as u128
            + self.n_layers as u128 * (4 * c * c + 2 * c * f);
        crate::strict::check_params(params).map_err(BodyModelError::Invalid)?;
        Ok(())
    }

    /// Builds the network (panics on an invalid config: call [`Self::validate`] first on
    /// user-supplied configs; [`BodyDenoiser::load`] does).
    pub fn init(&self, device: &Device) -> BodyDenoiser {
        if let Err(e) = self.validate() {
            panic!("{e}");
        }
        let c = self.latent_dim;
        let kind = match self.global_attention {
            GlobalAttention::TransformerXl => LayerKind::TransformerXl,
            GlobalAttention::Rotary => LayerKind::Rotary,
        };
        let model = BodyDenoiser {
            time_mlp1: LinearConfig::new(c, c).init(device),
            time_mlp2: LinearConfig::new(c, c).init(device),
            style: LinearConfig::new(self.style_width(), self.style_dim).init(device),
            seed: LinearConfig::new(self.n_seed * self.pose_dim, c - self.style_dim).init(device),
            pose: LinearConfig::new(self.pose_dim, c).init(device),
            audio: LinearConfig::new(self.audio_dim, self.audio_latent_dim).init(device),
            fuse: LinearConfig::new(2 * c + self.audio_latent_dim, c).init(device),
            local: CrossLocalAttention::new(self.n_heads, self.local_window, self.dropout),
            layers: (0..self.n_layers)
                .map(|_| GlobalLayer::new(kind, c, self.n_heads, self.head_dim, self.ff_dim, self.dropout, device))
                .collect(),
            out: LinearConfig::new(c, self.pose_dim).init(device),
            config: self.clone(),
        };
        // burn initialises parameters lazily, at first use; a copy made before that (e.g.
        // `valid()` for the memory pass) would draw its own weights. Materialise them now so the
        // weights are fixed by the device seed at `init` time.
        model.visit(&mut Materialize);
        model
    }
}

struct Materialize;

impl burn::module::ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Which samples of a batch drop their seed / style / audio (classifier-free guidance).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CondMask {
    pub drop_seed: Vec<bool>,
    pub drop_style: Vec<bool>,
    pub drop_audio: Vec<bool>,
}

impl CondMask {
    /// Every condition kept (`c1 = [d, s, a]`).
    pub fn keep_all(batch: usize) -> Self {
        Self { drop_seed: vec![false; batch], drop_style: vec![false; batch], drop_audio: vec![false; batch] }
    }

    /// Seed and style dropped (`c2 = [∅, ∅, a]`).
    pub fn drop_all(batch: usize) -> Self {
        Self { drop_seed: vec![true; batch], drop_style: vec![true; batch], drop_audio: vec![false; batch] }
    }

    /// Training draw: each sample drops its seed with probability `p` and, independently, its
    /// style with probability `p` (two Bernoulli draws per sample, seed first); then, only when
    /// `p_audio > 0`, each sample drops its audio with probability `p_audio` (a third draw per
    /// sample after the first two; with `p_audio = 0` the random stream is that of the
    /// two-draw mask).
    pub fn sample<R: Rng>(batch: usize, p: f64, p_audio: f64, rng: &mut R) -> Self {
        let mut m = Self::keep_all(batch);
        for i in 0..batch {
            m.drop_seed[i] = rng.random_bool(p);
            m.drop_style[i] = rng.random_bool(p);
        }
        if p_audio > 0.0 {
            for d in &mut m.drop_audio {
                *d = rng.random_bool(p_audio);
            }
        }
        m
    }

    pub fn batch(&self) -> usize {
        self.drop_seed.len()
    }

    /// Whether any sample drops its audio.
    pub fn drops_audio(&self) -> bool {
        self.drop_audio.iter().any(|&d| d)
    }

    /// Whether the three lists have the same length.
    fn is_consistent(&self) -> bool {
        self.drop_style.len() == self.drop_seed.len() && self.drop_audio.len() == self.drop_seed.len()
    }

    /// Samples of `self` followed by those of `other`.
    pub fn concat(&self, other: &Self) -> Self {
        let mut m = self.clone();
        m.drop_seed.extend_from_slice(&other.drop_seed);
        m.drop_style.extend_from_slice(&other.drop_style);
        m.drop_audio.extend_from_slice(&other.drop_audio);
        m
    }

    fn keep_tensor(drop: &[bool], device: &Device) -> Tensor<2> {
        let v: Vec<f32> = drop.iter().map(|&d| if d { 0.0 } else { 1.0 }).collect();
        Tensor::<2>::from_data(TensorData::new(v, [drop.len(), 1]), device)
    }
}

/// Transformer-XL memory: per global layer, `[B, M, latent]` detached hidden states.
#[derive(Clone, Debug)]
pub struct Memory {
    pub layers: Vec<Tensor<3>>,
}

impl Memory {
    /// Frames held (`M`).
    pub fn len(&self) -> usize {
        self.layers.first().map(|t| t.dims()[1]).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Samples of `self` followed by those of `other` (batch concat).
    pub fn concat(&self, other: &Self) -> Self {
        Self { layers: self.layers.iter().zip(&other.layers).map(|(a, b)| Tensor::cat(vec![a.clone(), b.clone()], 0)).collect() }
    }
}

/// Conditions of one denoiser call.
#[derive(Clone, Debug)]
pub struct BodyCond {
    /// Seed pose `d`: `[B, n_seed, D]`.
    pub seed: Tensor<3>,
    /// Style code `s` (`face::style_code`): `[B, n_styles + n_emotions]`.
    pub style: Tensor<2>,
    /// Audio features `a`: `[B, T, audio_dim]`, aligned with the frames.
    pub audio: Tensor<3>,
    /// Which samples drop seed / style.
    pub mask: CondMask,
    /// Transformer-XL memory of the previous segment (ignored by the rotary variant).
    pub memory: Option<Memory>,
    /// Step-invariant work of [`BodyDenoiser::prepare`] for exactly these conditions; cleared
    /// by every builder method that changes them.
    pub(crate) cache: Option<Arc<StepCache>>,
}

/// What [`BodyDenoiser::forward`] computes from the conditions alone, kept across the diffusion
/// steps of one sampling run: the seed/style part of `Z` (before `+ T_emb`), the audio
/// embedding, and per Transformer-XL layer `W_R R` and the memory's keys/values.
#[derive(Clone, Debug)]
pub(crate) struct StepCache {
    z_static: Tensor<2>,
    audio: Tensor<3>,
    layers: Vec<LayerCache>,
}

impl BodyCond {
    /// Conditions with everything kept and no memory.
    pub fn new(seed: Tensor<3>, style: Tensor<2>, audio: Tensor<3>) -> Self {
        let b = seed.dims()[0];
        Self { seed, style, audio, mask: CondMask::keep_all(b), memory: None, cache: None }
    }

    pub fn with_mask(mut self, mask: CondMask) -> Self {
        self.mask = mask;
        self.cache = None;
        self
    }

    pub fn with_memory(mut self, memory: Option<Memory>) -> Self {
        self.memory = memory;
        self.cache = None;
        self
    }

    /// These conditions without the step cache of [`BodyDenoiser::prepare`] (for callers that
    /// edit the public fields).
    pub fn without_cache(mut self) -> Self {
        self.cache = None;
        self
    }

    /// Whether [`BodyDenoiser::prepare`] filled the step cache.
    pub fn is_prepared(&self) -> bool {
        self.cache.is_some()
    }

    pub fn batch(&self) -> usize {
        self.seed.dims()[0]
    }

    /// Samples of `self` followed by those of `other` (memories concatenated when both have one).
    pub fn concat(&self, other: &Self) -> Self {
        Self {
            seed: Tensor::cat(vec![self.seed.clone(), other.seed.clone()], 0),
            style: Tensor::cat(vec![self.style.clone(), other.style.clone()], 0),
            audio: Tensor::cat(vec![self.audio.clone(), other.audio.clone()], 0),
            mask: self.mask.concat(&other.mask),
            memory: match (&self.memory, &other.memory) {
                (Some(a), Some(b)) => Some(a.concat(b)),
                _ => None,
            },
            cache: None,
        }
    }
}

impl crate::diffusion::Guidable for BodyCond {
    fn batch(&self) -> usize {
        BodyCond::batch(self)
    }

    /// The forms stacked: `c1` as is, `c2 = [∅, ∅, a]` (eq. 5), `c3 = [d, s, ∅]`. The memory is
    /// kept as it is when it already holds every form (`k·B` samples, as chunked sampling
    /// computes it); a `B`-sample memory serves every form.
    fn stacked(&self, forms: &[crate::diffusion::Form]) -> Self {
        use crate::diffusion::Form;
        let b = self.batch();
        let k = forms.len();
        let memory = self.memory.clone().map(|m| {
            if k > 1 && m.layers.first().is_some_and(|l| l.dims()[0] == b) {
                Memory { layers: m.layers.iter().map(|l| Tensor::cat(vec![l.clone(); k], 0)).collect() }
            } else {
                m
            }
        });
        let plain = self.clone().with_memory(None);
        let form = |f: &Form| {
            let mask = match f {
                Form::Conditional => self.mask.clone(),
                Form::Unconditional => CondMask::drop_all(b),
                Form::WithoutAudio => CondMask { drop_audio: vec![true; b], ..self.mask.clone() },
            };
            plain.clone().with_mask(mask)
        };
        let Some((first, rest)) = forms.split_first() else {
            return self.clone();
        };
        rest.iter().fold(form(first), |acc, f| acc.concat(&form(f))).with_memory(memory)
    }
}

/// What chunked sampling needs of a body network: denoising under [`BodyCond`] and the
/// Transformer-XL segment memory. Implemented by [`BodyDenoiser`] (burn's ops, any device) and
/// by the CPU engine [`crate::cpu::CpuDenoiser`] (the flex device's fast path).
pub trait BodyNetwork: crate::diffusion::Denoise<Cond = BodyCond> {
    fn config(&self) -> &BodyDenoiserConfig;
    /// See [`BodyDenoiser::memory`].
    fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory>;
}

impl<M: BodyNetwork + ?Sized> crate::diffusion::Guided<'_, M> {
    /// The Transformer-XL memory of `x0` under `cond` for every form this guidance evaluates
    /// (stacked in [`crate::diffusion::Guided::form_list`]'s order, each form's memory under its
    /// own mask), or the plain memory when it evaluates `c1` alone: what the next segment's guided
    /// call needs (chunked sampling, the distillation teacher).
    pub fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        use crate::diffusion::Guidable;
        if self.stacks() {
            let forms = self.form_list();
            self.model.memory(Tensor::cat(vec![x0; forms.len()], 0), &cond.stacked(&forms))
        } else {
            self.model.memory(x0, cond)
        }
    }
}

impl crate::diffusion::Denoise for BodyDenoiser {
    type Cond = BodyCond;
    type Prepared = BodyCond;
    fn prepare(&self, cond: &BodyCond) -> BodyCond {
        BodyDenoiser::prepare(self, cond)
    }
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> Tensor<3> {
        self.forward(x_t, t, cond).x0
    }
}

impl BodyNetwork for BodyDenoiser {
    fn config(&self) -> &BodyDenoiserConfig {
        &self.config
    }
    fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        BodyDenoiser::memory(self, x0, cond)
    }
}

/// Output of [`BodyDenoiser::forward`].
#[derive(Clone, Debug)]
pub struct BodyOutput {
    /// `x̂0: [B, T, D]`.
    pub x0: Tensor<3>,
    /// The hidden states of this call as memory for a next segment (Transformer-XL only,
    /// detached). Meaningful as memory only when `x_t` was clean motion at `t = 0`; see
    /// [`BodyDenoiser::memory`].
    pub memory: Option<Memory>,
}

/// The body denoiser network. Built by [`BodyDenoiserConfig::init`].
#[derive(Module, Debug)]
pub struct BodyDenoiser {
    pub time_mlp1: Linear,
    pub time_mlp2: Linear,
    pub style: Linear,
    pub seed: Linear,
    pub pose: Linear,
    pub audio: Linear,
    pub fuse: Linear,
    pub local: CrossLocalAttention,
    pub layers: Vec<GlobalLayer>,
    pub out: Linear,
    #[module(skip)]
    pub config: BodyDenoiserConfig,
}

/// Sinusoidal timestep encoding of the reference (`PositionalEncoding.pe[t]`, interleaved):
/// `pe[t, 2k] = sin(t·10000^(−2k/d))`, `pe[t, 2k+1] = cos(t·10000^(−2k/d))`.
pub fn timestep_encoding(t: &[usize], d: usize, device: &Device) -> Tensor<2> {
    let mut v = Vec::with_capacity(t.len() * d);
    for &step in t {
        for k in 0..d / 2 {
            let a = step as f64 * (-(2.0 * k as f64) * (10000f64).ln() / d as f64).exp();
            v.push(a.sin() as f32);
            v.push(a.cos() as f32);
        }
    }
    Tensor::<2>::from_data(TensorData::new(v, [t.len(), d]), device)
}

impl BodyDenoiser {
    pub fn config(&self) -> &BodyDenoiserConfig {
        &self.config
    }

    /// Checks the shapes of a call against the config (for data coming from users or files).
    pub fn check_inputs(&self, x_t: &Tensor<3>, t: &[usize], cond: &BodyCond) -> Result<(), BodyModelError> {
        let c = &self.config;
        let [b, frames, d] = x_t.dims();
        let err = |m: String| Err(BodyModelError::Input(m));
        if d != c.pose_dim {
            return err(format!("x_t has {d} features per frame, the model expects {}", c.pose_dim));
        }
        if t.len() != b {
            return err(format!("{} timesteps for a batch of {b}", t.len()));
        }
        if cond.seed.dims() != [b, c.n_seed, c.pose_dim] {
            return err(format!("seed has shape {:?}, expected {:?}", cond.seed.dims(), [b, c.n_seed, c.pose_dim]));
        }
        if cond.style.dims() != [b, c.style_width()] {
            return err(format!("style has shape {:?}, expected {:?}", cond.style.dims(), [b, c.style_width()]));
        }
        if cond.audio.dims() != [b, frames, c.audio_dim] {
            return err(format!("audio has shape {:?}, expected {:?}", cond.audio.dims(), [b, frames, c.audio_dim]));
        }
        if cond.mask.batch() != b || !cond.mask.is_consistent() {
            return err(format!("condition mask for {} samples, batch is {b}", cond.mask.batch()));
        }
        if let Some(m) = &cond.memory {
            if m.layers.len() != c.n_layers || m.layers.iter().any(|l| l.dims()[0] != b || l.dims()[2] != c.latent_dim) {
                return err("memory does not match the model (layers, batch or width)".into());
            }
        }
        Ok(())
    }

    /// `x̂0 = Denoise(x_t, t, c)` (eq. 4). `x_t: [B, T, D]`, `t`: one diffusion step per sample
    /// (0-based, `0..1000`). Returns `x̂0` and this call's memory (see [`BodyOutput::memory`]).
    pub fn forward(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> BodyOutput {
        let (out, inputs) = self.trunk(x_t, t, cond, false);
        let x0 = out.expect("full trunk gives an output");
        BodyOutput { x0, memory: self.memory_from(inputs, cond.memory.as_ref()) }
    }

    /// Memory for the next segment, computed on this segment's clean motion `x0: [B, T, D]` at
    /// `t = 0` with `cond` (its own seed/style/audio, the mask of the next call, and normally
    /// no memory). Detached. `None` for the rotary variant.
    pub fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        if self.config.global_attention != GlobalAttention::TransformerXl {
            return None;
        }
        let b = x0.dims()[0];
        let (_, inputs) = self.trunk(x0, &vec![0; b], cond, true);
        self.memory_from(inputs, cond.memory.as_ref())
    }

    /// `cond` with the work that does not depend on `x_t` or `t` done once (for the steps of
    /// one sampling run): the seed/style part of `Z`, the audio embedding and, per
    /// Transformer-XL layer, `W_R R` and the memory's keys/values. `forward` with the result
    /// equals `forward` with `cond` up to float rounding. Inference only (the cache holds
    /// tensors of `cond`'s device and is not meant for a backward pass).
    pub fn prepare(&self, cond: &BodyCond) -> BodyCond {
        let c = &self.config;
        let device = cond.audio.device();
        let [_, frames, _] = cond.audio.dims();
        let layers = match c.global_attention {
            GlobalAttention::Rotary => Vec::new(),
            GlobalAttention::TransformerXl => {
                let mem = cond.memory.as_ref().filter(|m| !m.is_empty());
                let m_len = mem.map(|m| m.len()).unwrap_or(0);
                let rel = relative_encodings(frames + 1, m_len + frames + 1, c.latent_dim, &device);
                self.layers
                    .iter()
                    .enumerate()
                    .map(|(l, layer)| layer.prepare(mem.map(|m| m.layers[l].clone()), &rel).expect("xl layer"))
                    .collect()
            }
        };
        let cache = StepCache { z_static: self.z_static(cond), audio: self.audio_embedding(cond), layers };
        BodyCond { cache: Some(Arc::new(cache)), ..cond.clone() }
    }

    /// `concat(S, D)` of the denoiser (before `+ T_emb`), with the classifier-free masks.
    pub(crate) fn z_static(&self, cond: &BodyCond) -> Tensor<2> {
        let c = &self.config;
        let device = cond.seed.device();
        let b = cond.batch();
        let keep_style = CondMask::keep_tensor(&cond.mask.drop_style, &device);
        let keep_seed = CondMask::keep_tensor(&cond.mask.drop_seed, &device);
        let s = self.style.forward(cond.style.clone()) * keep_style;
        let d = self.seed.forward(cond.seed.clone().reshape([b, c.n_seed * c.pose_dim]) * keep_seed);
        Tensor::cat(vec![s, d], 1)
    }

    /// The audio embedding `A = Linear(a)`, zeroed for the samples whose mask drops the audio.
    pub(crate) fn audio_embedding(&self, cond: &BodyCond) -> Tensor<3> {
        let a = self.audio.forward(cond.audio.clone());
        if !cond.mask.drops_audio() {
            return a;
        }
        let keep = CondMask::keep_tensor(&cond.mask.drop_audio, &cond.audio.device());
        a * keep.unsqueeze_dim::<3>(2)
    }

    pub(crate) fn memory_from(&self, inputs: Vec<Tensor<3>>, old: Option<&Memory>) -> Option<Memory> {
        if self.config.global_attention != GlobalAttention::TransformerXl {
            return None;
        }
        let m = self.config.mem_len;
        let layers = inputs
            .into_iter()
            .enumerate()
            .map(|(l, h)| {
                let [_, q, _] = h.dims();
                let frames = h.slice_dim(1, 1..q); // drop the Z token
                let all = match old {
                    Some(o) if !o.is_empty() => Tensor::cat(vec![o.layers[l].clone(), frames], 1),
                    _ => frames,
                };
                let n = all.dims()[1];
                all.slice_dim(1, n.saturating_sub(m)..n).detach()
            })
            .collect();
        Some(Memory { layers })
    }

    /// Runs the network; returns the output (unless `memory_only`) and the input of every
    /// global layer (the last one is skipped when `memory_only`).
    fn trunk(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond, memory_only: bool) -> (Option<Tensor<3>>, Vec<Tensor<3>>) {
        let c = &self.config;
        let device = x_t.device();
        let [b, frames, _] = x_t.dims();

        // A step cache from `prepare` is used when it fits this call (same frames and batch).
        let cache = cond.cache.as_deref().filter(|k| k.audio.dims()[0] == b && k.audio.dims()[1] == frames);
        // T_emb = MLP(sinusoidal(t))
        let temb = self.time_mlp2.forward(silu(self.time_mlp1.forward(timestep_encoding(t, c.latent_dim, &device))));
        // S (masked after the linear) and D (seed masked before the linear), reference mask_cond.
        let z = match cache {
            Some(k) => k.z_static.clone(),
            None => self.z_static(cond),
        } + temb; // [B, C]

        // fuse(concat(Z, G, A))
        let g = self.pose.forward(x_t);
        let a = match cache {
            Some(k) => k.audio.clone(),
            None => self.audio_embedding(cond),
        };
        let zt = z.clone().unsqueeze_dim::<3>(1).expand([b, frames, c.latent_dim]);
        let h = self.fuse.forward(Tensor::cat(vec![zt, g, a], 2));
        let h = self.local.forward(h);

        let mut seq = Tensor::cat(vec![z.unsqueeze_dim::<3>(1), h], 1); // [B, T+1, C]
        let q_len = frames + 1;
        let mut inputs = Vec::with_capacity(self.layers.len());
        let n_run = if memory_only { self.layers.len() - 1 } else { self.layers.len() };
        match c.global_attention {
            GlobalAttention::Rotary => {
                let (cos, sin) = rotary_tables(q_len, 0, c.head_dim, &device);
                seq = merge_heads(rotary(split_heads(seq, c.n_heads), &cos, &sin));
                for layer in &self.layers[..n_run] {
                    inputs.push(seq.clone());
                    seq = layer.forward(seq, None, None);
                }
            }
            GlobalAttention::TransformerXl => {
                let mem = cond.memory.as_ref().filter(|m| !m.is_empty());
                let m_len = mem.map(|m| m.len()).unwrap_or(0);
                let prepared = cache.filter(|k| k.layers.len() == self.layers.len() && k.layers[0].mem_len == m_len);
                let rel = match prepared {
                    Some(_) => None,
                    None => Some(relative_encodings(q_len, m_len + q_len, c.latent_dim, &device)),
                };
                for (l, layer) in self.layers[..n_run].iter().enumerate() {
                    inputs.push(seq.clone());
                    seq = match prepared {
                        Some(k) => layer.forward_prepared(seq, &k.layers[l]),
                        None => layer.forward(seq, mem.map(|m| m.layers[l].clone()), rel.as_ref()),
                    };
                }
                if memory_only {
                    inputs.push(seq.clone());
                }
            }
        }
        if memory_only {
            return (None, inputs);
        }
        let out = self.out.forward(seq.slice_dim(1, 1..q_len));
        (Some(out), inputs)
    }

    /// Writes the checkpoint folder `dir` ([`crate::checkpoint`]: `config.json` +
    /// `model.safetensors`).
    pub fn save(&self, dir: &Path) -> Result<(), BodyModelError> {
        Ok(checkpoint::save(dir, &self.config, self)?)
    }

    /// Loads a checkpoint folder written by [`Self::save`]: the config (validated), then every
    /// weight (a missing, misshapen or unexpected tensor is an error naming it).
    pub fn load(dir: &Path, device: &Device) -> Result<Self, BodyModelError> {
        let config: BodyDenoiserConfig = checkpoint::load_config(dir)?;
        config.validate().map_err(|e| CheckpointError::Config { path: dir.join(checkpoint::CONFIG_FILE), source: e.into() })?;
        Ok(checkpoint::load_weights(config.init(device), dir)?)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::module::{ModuleVisitor, Param, ParamId};
    use burn::optim::GradientsParams;
    use burn::tensor::Distribution;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The tiny preset with small data dimensions, for fast tests.
    pub(crate) fn test_config(kind: GlobalAttention) -> BodyDenoiserConfig {
        BodyDenoiserConfig::tiny().with_pose_dim(12).with_audio_dim(6).with_n_styles(3).with_global_attention(kind)
    }

    pub(crate) fn random_cond(cfg: &BodyDenoiserConfig, b: usize, t: usize, device: &Device) -> BodyCond {
        let n = Distribution::Normal(0.0, 1.0);
        let style_v: Vec<f32> =
            (0..b * cfg.n_styles).map(|i| if i % cfg.n_styles == (i / cfg.n_styles) % cfg.n_styles { 1.0 } else { 0.0 }).collect();
        BodyCond::new(
            Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, device),
            Tensor::<2>::from_data(TensorData::new(style_v, [b, cfg.n_styles]), device),
            Tensor::<3>::random([b, t, cfg.audio_dim], n, device),
        )
    }

    fn max_abs_diff(a: &Tensor<3>, b: &Tensor<3>) -> f32 {
        (a.clone() - b.clone()).abs().max().into_scalar()
    }

    #[test]
    fn shapes_and_memory_layout() {
        let device = Device::flex();
        for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
            let cfg = test_config(kind);
            let model = cfg.init(&device);
            let (b, t) = (2, cfg.chunk_len);
            let cond = random_cond(&cfg, b, t, &device);
            let x = Tensor::<3>::random([b, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
            model.check_inputs(&x, &[5, 900], &cond).unwrap();
            let out = model.forward(x.clone(), &[5, 900], &cond);
            assert_eq!(out.x0.dims(), [b, t, cfg.pose_dim]);
            // Frames need not be a multiple of the window.
            let cond13 = random_cond(&cfg, b, 13, &device);
            let x13 = Tensor::<3>::random([b, 13, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
            assert_eq!(model.forward(x13, &[1, 2], &cond13).x0.dims(), [b, 13, cfg.pose_dim]);
            match kind {
                GlobalAttention::TransformerXl => {
                    let mem = model.memory(x.clone(), &cond).expect("xl memory");
                    assert_eq!(mem.layers.len(), cfg.n_layers);
                    for l in &mem.layers {
                        assert_eq!(l.dims(), [b, cfg.mem_len.min(t), cfg.latent_dim]);
                    }
                    // memory() equals the memory a full t = 0 forward reports.
                    let full = model.forward(x.clone(), &[0, 0], &cond).memory.unwrap();
                    for (a, f) in mem.layers.iter().zip(&full.layers) {
                        assert!(max_abs_diff(a, f) < 1e-6);
                    }
                    // With memory the shapes stay.
                    let with = cond.clone().with_memory(Some(mem));
                    assert_eq!(model.forward(x, &[5, 900], &with).x0.dims(), [b, t, cfg.pose_dim]);
                }
                GlobalAttention::Rotary => assert!(model.memory(x, &cond).is_none()),
            }
            // Wrong shapes are reported, not panicked on.
            let bad = Tensor::<3>::zeros([b, t, cfg.pose_dim + 1], &device);
            assert!(matches!(model.check_inputs(&bad, &[0, 0], &cond), Err(BodyModelError::Input(_))));
        }
    }

    #[test]
    fn xl_memory_changes_output_and_rotary_ignores_it() {
        let device = Device::flex();
        for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
            let cfg = test_config(kind);
            let model = cfg.init(&device);
            let t = cfg.chunk_len;
            let cond = random_cond(&cfg, 1, t, &device);
            let x = Tensor::<3>::random([1, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
            let prev = Tensor::<3>::random([1, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
            let xl_cfg = test_config(GlobalAttention::TransformerXl);
            let xl = xl_cfg.init(&device);
            // A memory of the right shape (from the XL model for the rotary case).
            let mem = if kind == GlobalAttention::TransformerXl { model.memory(prev, &cond) } else { xl.memory(prev, &cond) };
            let a = model.forward(x.clone(), &[300], &cond).x0;
            let b = model.forward(x.clone(), &[300], &cond.clone().with_memory(mem)).x0;
            let d = max_abs_diff(&a, &b);
            match kind {
                GlobalAttention::TransformerXl => assert!(d > 1e-3, "memory had no effect ({d})"),
                GlobalAttention::Rotary => assert_eq!(d, 0.0),
            }
        }
    }

    /// The step cache of `prepare` (sampling) gives the forward of the plain conditions, for
    /// both variants, with and without memory, and is dropped when the conditions change.
    #[test]
    fn prepared_conditions_give_the_same_output() {
        let device = Device::flex();
        for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
            let cfg = test_config(kind);
            let model = cfg.init(&device);
            let t = cfg.chunk_len;
            let cond = random_cond(&cfg, 2, t, &device);
            let x = Tensor::<3>::random([2, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
            let mem = model.memory(x.clone().flip([1]), &cond);
            for c in [cond.clone(), cond.clone().with_memory(mem)] {
                let p = model.prepare(&c);
                assert!(p.is_prepared() && !c.is_prepared());
                for step in [[0usize, 999], [17, 400]] {
                    let a = model.forward(x.clone(), &step, &c).x0;
                    let b = model.forward(x.clone(), &step, &p).x0;
                    assert!(max_abs_diff(&a, &b) < 1e-5, "{kind:?}: {}", max_abs_diff(&a, &b));
                }
                assert!(!p.clone().with_mask(CondMask::drop_all(2)).is_prepared());
                assert!(!p.clone().with_memory(None).is_prepared());
                assert!(!p.concat(&c).is_prepared());
            }
        }
    }

    #[test]
    fn masks_remove_the_dropped_condition() {
        let device = Device::flex();
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        let t = cfg.chunk_len;
        let x = Tensor::<3>::random([1, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
        let c1 = random_cond(&cfg, 1, t, &device);
        let mut c2 = random_cond(&cfg, 1, t, &device);
        c2.audio = c1.audio.clone();
        c2.style = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 0.0, 1.0], [1, 3]), &device);
        let f = |c: &BodyCond, m: CondMask| model.forward(x.clone(), &[10], &c.clone().with_mask(m)).x0;
        // Different seed and style: outputs differ when kept, agree when both are dropped.
        assert!(max_abs_diff(&f(&c1, CondMask::keep_all(1)), &f(&c2, CondMask::keep_all(1))) > 1e-3);
        assert!(max_abs_diff(&f(&c1, CondMask::drop_all(1)), &f(&c2, CondMask::drop_all(1))) < 1e-6);
        // Only the seed dropped: a different seed with the same style changes nothing.
        let c3 = BodyCond { seed: c2.seed.clone(), ..c1.clone() };
        let seed_only = CondMask { drop_seed: vec![true], ..CondMask::keep_all(1) };
        assert!(max_abs_diff(&f(&c1, seed_only.clone()), &f(&c3, seed_only)) < 1e-6);
        assert!(max_abs_diff(&f(&c1, CondMask::keep_all(1)), &f(&c3, CondMask::keep_all(1))) > 1e-3);
        // Only the audio dropped: other audio changes nothing, and the output is not c1's.
        let c4 = BodyCond { audio: random_cond(&cfg, 1, t, &device).audio, ..c1.clone() };
        let no_audio = CondMask { drop_audio: vec![true], ..CondMask::keep_all(1) };
        assert!(max_abs_diff(&f(&c1, no_audio.clone()), &f(&c4, no_audio.clone())) < 1e-6);
        assert!(max_abs_diff(&f(&c1, CondMask::keep_all(1)), &f(&c4, CondMask::keep_all(1))) > 1e-3);
        assert!(max_abs_diff(&f(&c1, no_audio.clone()), &f(&c1, CondMask::keep_all(1))) > 1e-3);
        // The prepared path (step cache) masks the same way.
        let prepared = model.prepare(&c4.clone().with_mask(no_audio.clone()));
        assert!(max_abs_diff(&model.forward(x.clone(), &[10], &prepared).x0, &f(&c1, no_audio)) < 1e-5);
    }

    #[test]
    fn masking_rate_is_about_the_configured_probability() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 200_000;
        let m = CondMask::sample(n, 0.1, 0.0, &mut rng);
        let seed = m.drop_seed.iter().filter(|&&d| d).count() as f64 / n as f64;
        let style = m.drop_style.iter().filter(|&&d| d).count() as f64 / n as f64;
        let both = m.drop_seed.iter().zip(&m.drop_style).filter(|(a, b)| **a && **b).count() as f64 / n as f64;
        // Binomial std at n = 2e5 is 6.7e-4; 4 sigma bounds.
        assert!((seed - 0.1).abs() < 0.003, "seed rate {seed}");
        assert!((style - 0.1).abs() < 0.003, "style rate {style}");
        assert!((both - 0.01).abs() < 0.001, "joint rate {both} (independence)");
        assert!(m.drop_audio.iter().all(|&d| !d), "audio_mask_prob 0 never drops the audio");
        // With an audio probability: the same seed/style draws, then the audio's (rate 0.2).
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let a = CondMask::sample(n, 0.1, 0.2, &mut rng);
        assert_eq!((&a.drop_seed, &a.drop_style), (&m.drop_seed, &m.drop_style));
        let audio = a.drop_audio.iter().filter(|&&d| d).count() as f64 / n as f64;
        assert!((audio - 0.2).abs() < 0.004, "audio rate {audio}");
        // And the default config asks for 0.1.
        assert_eq!(BodyDenoiserConfig::paper().cond_mask_prob, 0.1);
    }

    struct Ids(Vec<(ParamId, usize)>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push((param.id, D));
        }
    }

    #[test]
    fn every_parameter_receives_gradient() {
        let device = Device::flex().autodiff();
        device.seed(3);
        for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
            let cfg = test_config(kind);
            let model = cfg.init(&device);
            let (b, t) = (3, cfg.chunk_len);
            let n = Distribution::Normal(0.0, 1.0);
            let prev = random_cond(&cfg, b, t, &device);
            let memory = model.memory(Tensor::<3>::random([b, t, cfg.pose_dim], n, &device), &prev);
            let cond = random_cond(&cfg, b, t, &device).with_memory(memory);
            let x0 = Tensor::<3>::random([b, t, cfg.pose_dim], n, &device);
            let x_t = Tensor::<3>::random([b, t, cfg.pose_dim], n, &device);
            let loss = (model.forward(x_t, &[10, 500, 999], &cond).x0 - x0).abs().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            let mut ids = Ids(Vec::new());
            model.visit(&mut ids);
            assert!(ids.0.len() > 20);
            for (id, rank) in ids.0 {
                let norm: f32 = match rank {
                    1 => grads.get::<1>(id).map(|g| g.abs().sum().into_scalar()),
                    2 => grads.get::<2>(id).map(|g| g.abs().sum().into_scalar()),
                    _ => unreachable!(),
                }
                .unwrap_or_else(|| panic!("{kind:?}: parameter {id} got no gradient"));
                assert!(norm > 0.0 && norm.is_finite(), "{kind:?}: parameter {id} gradient {norm}");
            }
        }
    }

    #[test]
    fn save_load_roundtrip() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("body");
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        model.save(&path).unwrap();
        assert!(path.join("config.json").exists());
        let back = BodyDenoiser::load(&path, &device).unwrap();
        assert_eq!(back.config(), &cfg);
        let cond = random_cond(&cfg, 1, cfg.chunk_len, &device);
        let x = Tensor::<3>::random([1, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
        assert_eq!(max_abs_diff(&model.forward(x.clone(), &[7], &cond).x0, &back.forward(x, &[7], &cond).x0), 0.0);
        // A config of another shape does not silently load these weights.
        let other = test_config(GlobalAttention::TransformerXl).with_pose_dim(13);
        std::fs::write(path.join("config.json"), serde_json::to_string(&other).unwrap()).unwrap();
        let err = BodyDenoiser::load(&path, &device).unwrap_err();
        assert!(err.to_string().contains("model.safetensors"), "{err}");
        std::fs::write(path.join("config.json"), "{ not json").unwrap();
        let err = BodyDenoiser::load(&path, &device).unwrap_err();
        assert!(err.to_string().contains("config.json"), "{err}");
    }

    #[test]
    fn presets_are_valid() {
        BodyDenoiserConfig::paper().validate().unwrap();
        BodyDenoiserConfig::tiny().validate().unwrap();
        assert!(BodyDenoiserConfig::paper().with_head_dim(16).validate().is_err());
        let p = BodyDenoiserConfig::paper();
        assert_eq!((p.latent_dim, p.n_heads, p.head_dim, p.n_layers, p.ff_dim, p.local_window), (256, 8, 32, 8, 1024, 6));
        assert_eq!((p.n_seed, p.chunk_len, p.pose_dim, p.style_dim, p.audio_latent_dim), (24, 144, 453, 64, 64));
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<BodyDenoiserConfig>(&json).unwrap(), p);
        // A config written before the emotion styles (no `n_emotions`) reads as speaker only.
        let mut old = serde_json::to_value(&p).unwrap();
        old.as_object_mut().unwrap().remove("n_emotions");
        let old: BodyDenoiserConfig = serde_json::from_value(old).unwrap();
        assert_eq!((old.emotions(), old.style_width()), (0, 30));
        let e = p.with_n_emotions(Some(8));
        assert_eq!((e.emotions(), e.style_width()), (8, 38));
        assert_eq!(e.init(&Device::flex()).style.weight.dims(), [38, e.style_dim], "the style layer takes the wider code");
    }
}
