//! Gaussian diffusion for the body generator (SPEC §6, paper §2.2, eqs. 1-6), kept apart from
//! the network like diffusers' schedulers: every sampler takes any [`Denoise`].
//!
//! # Process (x0-prediction, guided-diffusion conventions, steps `t = 0 … T−1`)
//! * Cosine schedule (Nichol & Dhariwal 2021): `ᾱ(s) = cos²((s + 0.008)/1.008 · π/2)`,
//!   `β_t = min(1 − ᾱ((t+1)/T)/ᾱ(t/T), 0.999)`, `ᾱ_t = Π_{i≤t}(1 − β_i)`, `ᾱ_{−1} = 1`.
//! * Forward (eq. 2 marginal): `q_sample: x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε`.
//! * Posterior `q(x_{t−1} | x_t, x0) = N(μ̃, β̃_t)`:
//!   `μ̃ = β_t√ᾱ_{t−1}/(1−ᾱ_t)·x0 + (1−ᾱ_{t−1})√α_t/(1−ᾱ_t)·x_t`, `β̃_t = β_t(1−ᾱ_{t−1})/(1−ᾱ_t)`.
//! * DDPM ancestral step (eq. 3 with `Σ = β̃_t`, "fixed small"): `x_{t−1} = μ̃(x̂0, x_t) + σ z`,
//!   `σ = √β̃_t`, no noise at `t = 0`.
//! * DDIM (Song et al. 2021) on a respaced subsequence `τ_0 < … < τ_{S−1}` (evenly spaced
//!   over `0 … T−1`, rounded; `S = T` gives every step): with `ε̂ = (x_t − √ᾱ_t x̂0)/√(1−ᾱ_t)`,
//!   `σ = η·√((1−ᾱ_prev)/(1−ᾱ_t))·√(1−ᾱ_t/ᾱ_prev)`,
//!   `x_prev = √ᾱ_prev·x̂0 + √(1−ᾱ_prev−σ²)·ε̂ + σ z`. With `S = T` and `η = 1`, `σ² = β̃_t` and
//!   the mean equals `μ̃` algebraically: DDIM(η=1, all steps) is the DDPM sampler.
//! * Guidance, eq. 5: `x̂0 = γ·D(x_t, t, c1=[d,s,a]) + (1−γ)·D(x_t, t, c2=[∅,∅,a])` ([`Guided`]);
//!   `γ = 1` is the reference (one network call).
//! * Loss, eq. 6: `L = mean Huber_β=1(x̂0 − x0)` (smooth L1), `t ~ U{0…T−1}` ([`body_loss`]).
//!
//! # Long sequences ([`sample_long`], paper §2.2.2)
//! Chunks of `N` frames start every `N − N_seed` frames. Chunk 0 is seeded with a given pose
//! window (e.g. the mean pose), chunk `i` with the last `N_seed` frames of chunk `i−1` (as
//! generated). Those `N_seed` frames overlap chunk `i`'s first frames and are blended linearly,
//! as the reference does: `out[j] = prev[j]·(n−j)/(n+1) + new[j]·(j+1)/(n+1)`, `j < n = N_seed`.
//! The Transformer-XL memory of chunk `i` is computed from chunk `i−1`'s generated motion
//! ([`crate::body::BodyDenoiser::memory`]). Audio shorter than the last chunk is padded by
//! repeating its last frame; the output is cut to the audio length. A callback receives each
//! run of frames as soon as it is final (streaming); the runs concatenate to the result.
//!
//! # Step-invariant work
//! Every sampler calls [`Denoise::prepare`] once per run and then `denoise` at each step with
//! its result; for the body denoiser this computes the seed/style embedding, the audio
//! embedding and the Transformer-XL layers' `W_R R` and memory keys/values once
//! ([`crate::body::BodyDenoiser::prepare`]), and [`Guided`] builds its doubled `[c1 ; c2]`
//! condition once instead of at every step.
//!
//! # Randomness
//! All noise comes from a caller's `ChaCha8Rng` through [`gaussian`] (Box–Muller, written here
//! so that the stream is a documented function of the seed, independent of backend RNGs).
//! Passing `None` as rng to a sampler follows the noise-free mean path.
//!
//! # Public API
//! [`Denoise`], [`GaussianDiffusion`] (`cosine(T)`, `q_sample`, `posterior_mean_variance`,
//! `ddpm_step`, `ddim_step`, `ddpm_sample`, `ddim_sample`, `sample`), [`Sampler`],
//! [`respaced_timesteps`], [`Guided`], [`huber_loss`], [`BodyBatch`], [`PrevWindow`],
//! [`body_loss`], [`LongSampleOptions`], [`ChunkInfo`], [`sample_long`], [`gaussian`].

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand::SeedableRng;

use crate::body::{BodyCond, BodyDenoiser, BodyModelError, CondMask, Memory};

/// A network that predicts clean data from noisy data (eq. 4).
pub trait Denoise {
    type Cond;
    /// `x̂0 = D(x_t, t, cond)`; `t` holds one step per sample, `0 … T−1`.
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &Self::Cond) -> Tensor<3>;
    /// `cond` with its step-invariant work done once, for the steps of one sampling run;
    /// `denoise` with the result equals `denoise` with `cond` (up to float rounding).
    fn prepare(&self, cond: &Self::Cond) -> Self::Cond;
}

impl Denoise for BodyDenoiser {
    type Cond = BodyCond;
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> Tensor<3> {
        self.forward(x_t, t, cond).x0
    }
    fn prepare(&self, cond: &BodyCond) -> BodyCond {
        BodyDenoiser::prepare(self, cond)
    }
}

/// Standard normal noise of `shape` from `rng` (Box–Muller on `rng`'s f64 stream).
pub fn gaussian<const D: usize>(shape: [usize; D], rng: &mut ChaCha8Rng, device: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let mut v = Vec::with_capacity(n + 1);
    while v.len() < n {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = 2.0 * std::f64::consts::PI * u2;
        v.push((r * a.cos()) as f32);
        v.push((r * a.sin()) as f32);
    }
    v.truncate(n);
    Tensor::<D>::from_data(TensorData::new(v, shape), device)
}

/// Which sampler to run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampler {
    /// Ancestral DDPM over all `T` steps.
    Ddpm,
    /// DDIM on `steps` respaced steps with stochasticity `eta` (0 = deterministic).
    Ddim { steps: usize, eta: f64 },
}

/// The diffusion schedule and its derived coefficients (f64 on the host).
#[derive(Clone, Debug)]
pub struct GaussianDiffusion {
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
}

/// `S` steps evenly spaced over `0 … T−1` (rounded), increasing; `S = T` gives `0 … T−1`.
pub fn respaced_timesteps(t_total: usize, steps: usize) -> Vec<usize> {
    let steps = steps.clamp(1, t_total);
    if steps == 1 {
        return vec![t_total - 1];
    }
    let stride = (t_total - 1) as f64 / (steps - 1) as f64;
    let mut v: Vec<usize> = (0..steps).map(|i| (i as f64 * stride).round() as usize).collect();
    v.dedup();
    v
}

impl GaussianDiffusion {
    /// Cosine schedule with `steps` steps (the paper: 1000).
    pub fn cosine(steps: usize) -> Self {
        let abar = |s: f64| ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
        let betas: Vec<f64> =
            (0..steps).map(|i| (1.0 - abar((i + 1) as f64 / steps as f64) / abar(i as f64 / steps as f64)).min(0.999)).collect();
        let mut alphas_cumprod = Vec::with_capacity(steps);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alphas_cumprod.push(acc);
        }
        Self { betas, alphas_cumprod }
    }

    pub fn num_steps(&self) -> usize {
        self.betas.len()
    }

    fn abar_prev(&self, t: usize) -> f64 {
        if t == 0 { 1.0 } else { self.alphas_cumprod[t - 1] }
    }

    /// `x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε` with one `t` per sample.
    pub fn q_sample(&self, x0: Tensor<3>, t: &[usize], noise: Tensor<3>) -> Tensor<3> {
        let device = x0.device();
        let b = t.len();
        let a: Vec<f32> = t.iter().map(|&s| self.alphas_cumprod[s].sqrt() as f32).collect();
        let s: Vec<f32> = t.iter().map(|&s| (1.0 - self.alphas_cumprod[s]).sqrt() as f32).collect();
        let a = Tensor::<3>::from_data(TensorData::new(a, [b, 1, 1]), &device);
        let s = Tensor::<3>::from_data(TensorData::new(s, [b, 1, 1]), &device);
        x0 * a + noise * s
    }

    /// Posterior coefficients at step `t`: `(c_x0, c_xt, variance)` with
    /// `μ̃ = c_x0·x0 + c_xt·x_t`, `β̃_t = variance`.
    pub fn posterior_coefficients(&self, t: usize) -> (f64, f64, f64) {
        let beta = self.betas[t];
        let abar = self.alphas_cumprod[t];
        let prev = self.abar_prev(t);
        let c0 = beta * prev.sqrt() / (1.0 - abar);
        let ct = (1.0 - prev) * (1.0 - beta).sqrt() / (1.0 - abar);
        let var = beta * (1.0 - prev) / (1.0 - abar);
        (c0, ct, var)
    }

    /// `(μ̃(x0, x_t), β̃_t)` of `q(x_{t−1} | x_t, x0)`.
    pub fn posterior_mean_variance(&self, x0: Tensor<3>, x_t: Tensor<3>, t: usize) -> (Tensor<3>, f64) {
        let (c0, ct, var) = self.posterior_coefficients(t);
        (x0.mul_scalar(c0) + x_t.mul_scalar(ct), var)
    }

    /// One DDPM step from `x_t` given `x̂0`; `noise = None` returns the mean.
    pub fn ddpm_step(&self, x_t: Tensor<3>, x0: Tensor<3>, t: usize, noise: Option<Tensor<3>>) -> Tensor<3> {
        let (mean, var) = self.posterior_mean_variance(x0, x_t, t);
        match noise {
            Some(z) if t > 0 => mean + z.mul_scalar(var.sqrt()),
            _ => mean,
        }
    }

    /// DDIM step coefficients from `t` to `t_prev` (`None` = the end, `ᾱ_prev = 1`):
    /// `(c_x0, c_eps, σ)` with `x_prev = c_x0·x̂0 + c_eps·ε̂ + σ z`.
    pub fn ddim_coefficients(&self, t: usize, t_prev: Option<usize>, eta: f64) -> (f64, f64, f64) {
        let abar = self.alphas_cumprod[t];
        let prev = t_prev.map(|p| self.alphas_cumprod[p]).unwrap_or(1.0);
        let sigma = eta * ((1.0 - prev) / (1.0 - abar)).sqrt() * (1.0 - abar / prev).max(0.0).sqrt();
        let c_eps = (1.0 - prev - sigma * sigma).max(0.0).sqrt();
        (prev.sqrt(), c_eps, sigma)
    }

    /// One DDIM step; `noise = None` returns the mean.
    pub fn ddim_step(&self, x_t: Tensor<3>, x0: Tensor<3>, t: usize, t_prev: Option<usize>, eta: f64, noise: Option<Tensor<3>>) -> Tensor<3> {
        let abar = self.alphas_cumprod[t];
        let (c0, ce, sigma) = self.ddim_coefficients(t, t_prev, eta);
        let eps = (x_t - x0.clone().mul_scalar(abar.sqrt())).mul_scalar(1.0 / (1.0 - abar).sqrt());
        let mean = x0.mul_scalar(c0) + eps.mul_scalar(ce);
        match noise {
            Some(z) if sigma > 0.0 => mean + z.mul_scalar(sigma),
            _ => mean,
        }
    }

    /// Ancestral sampling from `x_T` over all steps. `rng = None`: noise-free mean path.
    pub fn ddpm_sample<M: Denoise>(&self, model: &M, cond: &M::Cond, x_t: Tensor<3>, rng: Option<&mut ChaCha8Rng>) -> Tensor<3> {
        let steps: Vec<usize> = (0..self.num_steps()).collect();
        self.run(model, cond, x_t, &steps, None, rng)
    }

    /// DDIM on `steps` respaced steps. `rng = None`: noise-free mean path.
    pub fn ddim_sample<M: Denoise>(&self, model: &M, cond: &M::Cond, x_t: Tensor<3>, steps: usize, eta: f64, rng: Option<&mut ChaCha8Rng>) -> Tensor<3> {
        let taus = respaced_timesteps(self.num_steps(), steps);
        self.run(model, cond, x_t, &taus, Some(eta), rng)
    }

    /// Runs `sampler` from `x_T`.
    pub fn sample<M: Denoise>(&self, model: &M, cond: &M::Cond, x_t: Tensor<3>, sampler: Sampler, rng: Option<&mut ChaCha8Rng>) -> Tensor<3> {
        match sampler {
            Sampler::Ddpm => self.ddpm_sample(model, cond, x_t, rng),
            Sampler::Ddim { steps, eta } => self.ddim_sample(model, cond, x_t, steps, eta, rng),
        }
    }

    fn run<M: Denoise>(&self, model: &M, cond: &M::Cond, mut x: Tensor<3>, taus: &[usize], ddim_eta: Option<f64>, mut rng: Option<&mut ChaCha8Rng>) -> Tensor<3> {
        let device = x.device();
        let dims = x.dims();
        let b = dims[0];
        let cond = &model.prepare(cond);
        for k in (0..taus.len()).rev() {
            let t = taus[k];
            let x0 = model.denoise(x.clone(), &vec![t; b], cond);
            let noise = match rng.as_deref_mut() {
                Some(r) if k > 0 => Some(gaussian(dims, r, &device)),
                _ => None,
            };
            x = match ddim_eta {
                None => self.ddpm_step(x, x0, t, noise),
                Some(eta) => self.ddim_step(x, x0, t, (k > 0).then(|| taus[k - 1]), eta, noise),
            };
        }
        x
    }
}

/// Classifier-free guidance, eq. 5, around a [`BodyDenoiser`].
///
/// With `γ ≠ 1` one network call runs on a doubled batch `[c1 ; c2]`; the memory in the
/// condition must then be the doubled one returned by [`Guided::memory`].
pub struct Guided<'a> {
    pub model: &'a BodyDenoiser,
    pub gamma: f64,
}

impl Guided<'_> {
    fn doubled(&self) -> bool {
        self.gamma != 1.0
    }

    /// `cond` (with `c1`'s mask) extended to the batch the guided call runs: `[c1 ; c2]`
    /// when `γ ≠ 1`.
    fn expand_cond(&self, cond: &BodyCond) -> BodyCond {
        if !self.doubled() {
            return cond.clone();
        }
        let b = cond.batch();
        let uncond = cond.clone().with_memory(None).with_mask(CondMask::drop_all(b));
        cond.clone().with_memory(None).concat(&uncond).with_memory(cond.memory.clone())
    }

    /// Memory for the next segment from clean motion `x0: [B, T, D]` (doubled batch when
    /// `γ ≠ 1`: the `c2` half is computed with seed and style dropped).
    pub fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        let c = self.expand_cond(cond).with_memory(None);
        let x = if self.doubled() { Tensor::cat(vec![x0.clone(), x0], 0) } else { x0 };
        self.model.memory(x, &c)
    }
}

impl Denoise for Guided<'_> {
    type Cond = BodyCond;
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> Tensor<3> {
        if !self.doubled() {
            return self.model.denoise(x_t, t, cond);
        }
        let b = x_t.dims()[0];
        // A condition from `prepare` is already the doubled batch.
        let expanded;
        let both = if cond.batch() == 2 * b {
            cond
        } else {
            expanded = self.expand_cond(cond);
            &expanded
        };
        let tt: Vec<usize> = t.iter().chain(t.iter()).copied().collect();
        let out = self.model.denoise(Tensor::cat(vec![x_t.clone(), x_t], 0), &tt, both);
        let c1 = out.clone().slice_dim(0, 0..b);
        let c2 = out.slice_dim(0, b..2 * b);
        c1.mul_scalar(self.gamma) + c2.mul_scalar(1.0 - self.gamma) // eq. 5
    }
    /// The doubled condition `[c1 ; c2]` (when `γ ≠ 1`), prepared once.
    fn prepare(&self, cond: &BodyCond) -> BodyCond {
        self.model.prepare(&self.expand_cond(cond))
    }
}

/// Smooth L1 (Huber, β = 1), mean over all elements: `0.5 d²` for `|d| < 1`, `|d| − 0.5` else.
pub fn huber_loss<const D: usize>(pred: Tensor<D>, target: Tensor<D>) -> Tensor<1> {
    let a = (pred - target).abs();
    let q = a.clone().clamp_max(1.0);
    (q.clone().square().mul_scalar(0.5) + (a - q)).mean()
}

/// The window before a training window (Transformer-XL memory source). It must relate to the
/// current window as consecutive sampling chunks do: the current window starts `N − N_seed`
/// frames after this one's start.
#[derive(Clone, Debug)]
pub struct PrevWindow {
    /// Clean motion `[B, N, D]`.
    pub motion: Tensor<3>,
    /// Its seed `[B, n_seed, D]`.
    pub seed: Tensor<3>,
    /// Its audio `[B, N, A]`.
    pub audio: Tensor<3>,
}

/// One training batch of body windows.
///
/// Seed convention (the reference's training code, and what the sampler's overlap blend
/// assumes): `seed` = the first `n_seed` frames of `motion` itself.
#[derive(Clone, Debug)]
pub struct BodyBatch {
    /// Clean motion `x0: [B, N, D]` (normalised).
    pub motion: Tensor<3>,
    /// Seed `[B, n_seed, D]`.
    pub seed: Tensor<3>,
    /// Style one-hot `[B, S]` (shared by the previous window).
    pub style: Tensor<2>,
    /// Audio `[B, N, A]`.
    pub audio: Tensor<3>,
    /// The preceding window, when the model uses memory and the window has one.
    pub prev: Option<PrevWindow>,
}

/// What [`body_loss`] drew, for logging and tests.
#[derive(Clone, Debug)]
pub struct BodyLoss {
    /// Scalar loss (eq. 6), differentiable.
    pub loss: Tensor<1>,
    pub t: Vec<usize>,
    pub mask: CondMask,
}

/// One training objective evaluation (eq. 6): draws `t ~ U{0…T−1}`, `ε ~ N(0, I)` and the
/// classifier-free mask from `rng`; computes the memory on the previous window's clean motion
/// (`t = 0`, same mask, detached) when `batch.prev` is given; `x_t = q_sample(x0, t, ε)`;
/// returns `Huber(D(x_t, t, c), x0)`. Dropout inside the network follows burn's process-global
/// RNG (seed it with `device.seed`; it is reproducible when nothing else draws from it
/// concurrently). The memory pass runs without dropout on the plain-device view of the model.
pub fn body_loss(model: &BodyDenoiser, diffusion: &GaussianDiffusion, batch: &BodyBatch, rng: &mut ChaCha8Rng) -> BodyLoss {
    let device = batch.motion.device();
    let dims = batch.motion.dims();
    let b = dims[0];
    let t: Vec<usize> = (0..b).map(|_| rng.random_range(0..diffusion.num_steps())).collect();
    let noise = gaussian(dims, rng, &device);
    let mask = CondMask::sample(b, model.config().cond_mask_prob, rng);
    // The memory pass needs no gradient: on an autodiff device it runs on the plain-device
    // view of the model (no graph bookkeeping, fused attention) and its result comes back as
    // constants of the autodiff device.
    let memory = batch.prev.as_ref().and_then(|p| {
        if device.is_autodiff() && model.config().global_attention == crate::body::GlobalAttention::TransformerXl {
            let plain = model.valid();
            let c = BodyCond::new(p.seed.clone().inner(), batch.style.clone().inner(), p.audio.clone().inner())
                .with_mask(mask.clone());
            plain
                .memory(p.motion.clone().inner(), &c)
                .map(|m| Memory { layers: m.layers.into_iter().map(Tensor::from_inner).collect() })
        } else {
            let c = BodyCond::new(p.seed.clone(), batch.style.clone(), p.audio.clone()).with_mask(mask.clone());
            model.memory(p.motion.clone(), &c)
        }
    });
    let cond = BodyCond::new(batch.seed.clone(), batch.style.clone(), batch.audio.clone())
        .with_mask(mask.clone())
        .with_memory(memory);
    let x_t = diffusion.q_sample(batch.motion.clone(), &t, noise);
    let x0 = model.forward(x_t, &t, &cond).x0;
    BodyLoss { loss: huber_loss(x0, batch.motion.clone()), t, mask }
}

/// Options of [`sample_long`].
#[derive(Clone, Debug)]
pub struct LongSampleOptions {
    pub sampler: Sampler,
    /// Guidance scale γ of eq. 5 (1 = reference).
    pub gamma: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl Default for LongSampleOptions {
    fn default() -> Self {
        Self { sampler: Sampler::Ddpm, gamma: 1.0, seed: 0 }
    }
}

/// A run of final frames handed to the [`sample_long`] callback.
#[derive(Clone, Debug)]
pub struct ChunkInfo {
    /// Index of the chunk that completed these frames.
    pub chunk: usize,
    /// Number of chunks.
    pub n_chunks: usize,
    /// First frame of the run in the output sequence.
    pub start: usize,
}

/// Chunked long-sequence sampling (paper §2.2.2; see the module docs for the rules).
///
/// `audio: [B, T_total, A]`, `style: [B, S]`, `seed: [B, n_seed, D]` (chunk 0's seed, e.g. the
/// normalised mean pose repeated). `on_chunk(info, frames [B, n, D])` receives final frames in
/// order. Returns `[B, T_total, D]`.
pub fn sample_long<F>(
    model: &BodyDenoiser,
    diffusion: &GaussianDiffusion,
    audio: Tensor<3>,
    style: Tensor<2>,
    seed: Tensor<3>,
    options: &LongSampleOptions,
    mut on_chunk: F,
) -> Result<Tensor<3>, BodyModelError>
where
    F: FnMut(&ChunkInfo, Tensor<3>),
{
    let cfg = model.config().clone();
    let device = audio.device();
    let [b, total, a_dim] = audio.dims();
    let (n, ns, d) = (cfg.chunk_len, cfg.n_seed, cfg.pose_dim);
    let bad = |m: String| Err(BodyModelError::Input(m));
    if total == 0 {
        return bad("audio has no frames".into());
    }
    if a_dim != cfg.audio_dim {
        return bad(format!("audio has {a_dim} features per frame, the model expects {}", cfg.audio_dim));
    }
    if style.dims() != [b, cfg.n_styles] {
        return bad(format!("style has shape {:?}, expected {:?}", style.dims(), [b, cfg.n_styles]));
    }
    if seed.dims() != [b, ns, d] {
        return bad(format!("seed has shape {:?}, expected {:?}", seed.dims(), [b, ns, d]));
    }
    if let Sampler::Ddim { steps, eta } = options.sampler {
        if steps == 0 || eta.is_nan() || eta < 0.0 {
            return bad(format!("DDIM needs steps ≥ 1 and eta ≥ 0 (got {steps}, {eta})"));
        }
    }
    if !options.gamma.is_finite() {
        return bad("guidance scale is not finite".into());
    }
    let stride = n - ns;
    let n_chunks = if total <= n { 1 } else { (total - ns).div_ceil(stride) };
    let padded = (n_chunks - 1) * stride + n;
    let audio = if padded > total {
        let last = audio.clone().slice_dim(1, total - 1..total).repeat_dim(1, padded - total);
        Tensor::cat(vec![audio, last], 1)
    } else {
        audio
    };

    let guided = Guided { model, gamma: options.gamma };
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut seed = seed;
    let mut memory: Option<Memory> = None;
    let mut prev_tail: Option<Tensor<3>> = None; // last n_seed frames of the previous chunk
    let mut pieces: Vec<Tensor<3>> = Vec::new();
    let mut emitted = 0usize;
    for i in 0..n_chunks {
        let s = i * stride;
        let a = audio.clone().slice_dim(1, s..s + n);
        let cond = BodyCond::new(seed.clone(), style.clone(), a).with_memory(memory.take());
        let x_t = gaussian([b, n, d], &mut rng, &device);
        let chunk = diffusion.sample(&guided, &cond, x_t, options.sampler, Some(&mut rng));

        // Next chunk's seed and memory come from this chunk as generated.
        let tail = chunk.clone().slice_dim(1, n - ns..n);
        memory = guided.memory(chunk.clone(), &cond.with_memory(None));
        seed = tail.clone();

        // Blend the overlap with the previous chunk's tail.
        let body = match prev_tail.take() {
            None => chunk,
            Some(prev) => {
                let w_new: Vec<f32> = (0..ns).map(|j| (j + 1) as f32 / (ns + 1) as f32).collect();
                let w_new = Tensor::<3>::from_data(TensorData::new(w_new, [1, ns, 1]), &device);
                let head = chunk.clone().slice_dim(1, 0..ns);
                let blended = prev * (w_new.clone().neg() + 1.0) + head * w_new;
                Tensor::cat(vec![blended, chunk.slice_dim(1, ns..n)], 1)
            }
        };
        // Frames final now: all but the tail (which the next chunk blends), or all at the end.
        let last = i + 1 == n_chunks;
        let keep = if last { n } else { n - ns };
        let mut run = body.clone().slice_dim(1, 0..keep);
        let end = (s + keep).min(total);
        if end <= emitted {
            break;
        }
        if s + keep > total {
            run = run.slice_dim(1, 0..total - s);
        }
        on_chunk(&ChunkInfo { chunk: i, n_chunks, start: s }, run.clone());
        emitted = end;
        pieces.push(run);
        if !last {
            prev_tail = Some(body.slice_dim(1, n - ns..n));
        }
    }
    Ok(Tensor::cat(pieces, 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::tests::{random_cond, test_config};
    use crate::body::{BodyDenoiserConfig, GlobalAttention};
    use burn::optim::{AdamWConfig, GradientsParams};
    use burn::tensor::Distribution;

    fn max_abs_diff(a: &Tensor<3>, b: &Tensor<3>) -> f32 {
        (a.clone() - b.clone()).abs().max().into_scalar()
    }

    #[test]
    fn cosine_schedule_matches_closed_form() {
        let d = GaussianDiffusion::cosine(1000);
        assert_eq!(d.num_steps(), 1000);
        let f = |s: f64| ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
        for t in [0usize, 1, 10, 500, 900, 990] {
            let want = f((t + 1) as f64 / 1000.0) / f(0.0);
            assert!((d.alphas_cumprod[t] - want).abs() < 1e-9 * want.max(1e-3), "t={t}");
        }
        assert!(d.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
        assert!(d.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
        assert!(d.alphas_cumprod[999] < 1e-6 && d.alphas_cumprod[0] > 0.9999);
        assert_eq!(*d.betas.last().unwrap(), 0.999); // the clip
    }

    #[test]
    fn q_sample_and_huber() {
        let device = Device::flex();
        let d = GaussianDiffusion::cosine(1000);
        let x0 = Tensor::<3>::ones([2, 3, 4], &device);
        let eps = Tensor::<3>::ones([2, 3, 4], &device).mul_scalar(2.0);
        let xt: Vec<f32> = d.q_sample(x0, &[0, 600], eps).try_into_vec_as::<f32>().unwrap();
        let want = |t: usize| (d.alphas_cumprod[t].sqrt() + 2.0 * (1.0 - d.alphas_cumprod[t]).sqrt()) as f32;
        assert!((xt[0] - want(0)).abs() < 1e-5 && (xt[12] - want(600)).abs() < 1e-5);
        // smooth L1, β = 1: d = 0.5 -> 0.125, d = -3 -> 2.5; mean 1.3125
        let p = Tensor::<3>::from_data(TensorData::new(vec![0.5f32, -3.0], [1, 1, 2]), &device);
        let l: f32 = huber_loss(p, Tensor::<3>::zeros([1, 1, 2], &device)).into_scalar();
        assert!((l - 1.3125).abs() < 1e-6);
    }

    #[test]
    fn respacing() {
        assert_eq!(respaced_timesteps(1000, 1000), (0..1000).collect::<Vec<_>>());
        let r = respaced_timesteps(1000, 50);
        assert_eq!((r.len(), r[0], r[49]), (50, 0, 999));
        assert!(r.windows(2).all(|w| w[1] > w[0]));
        assert_eq!(respaced_timesteps(1000, 1), vec![999]);
    }

    /// DDIM(η = 1, all 1000 steps) equals DDPM: (a) per step, the DDIM update written in
    /// `(x̂0, x_t)` has exactly the posterior coefficients and `σ² = β̃_t` (f64, every t);
    /// (b) whole trajectories with a real (tiny, untrained) denoiser from the same `x_T`:
    /// noise-free mean paths agree, and with noise from identically seeded streams they agree.
    #[test]
    fn ddim_all_steps_eta_one_equals_ddpm() {
        let d = GaussianDiffusion::cosine(1000);
        for t in 0..1000 {
            let (c0, ct, var) = d.posterior_coefficients(t);
            let prev = (t > 0).then(|| t - 1);
            let (d0, de, sigma) = d.ddim_coefficients(t, prev, 1.0);
            let abar = d.alphas_cumprod[t];
            // x_prev = d0 x0 + de (x_t - √ᾱ x0)/√(1-ᾱ)
            let dx0 = d0 - de * abar.sqrt() / (1.0 - abar).sqrt();
            let dxt = de / (1.0 - abar).sqrt();
            assert!((dx0 - c0).abs() < 1e-9 && (dxt - ct).abs() < 1e-9, "t={t}: {dx0} {c0} {dxt} {ct}");
            assert!((sigma * sigma - var).abs() < 1e-12, "t={t}");
        }
        let device = Device::flex();
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        let cond = random_cond(&cfg, 1, cfg.chunk_len, &device);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let xt = gaussian([1, cfg.chunk_len, cfg.pose_dim], &mut rng, &device);
        let a = d.ddpm_sample(&model, &cond, xt.clone(), None);
        let b = d.ddim_sample(&model, &cond, xt.clone(), 1000, 1.0, None);
        let scale: f32 = a.clone().abs().max().into_scalar();
        assert!(max_abs_diff(&a, &b) < 1e-4 * scale.max(1.0), "mean paths differ by {}", max_abs_diff(&a, &b));
        let a = d.ddpm_sample(&model, &cond, xt.clone(), Some(&mut ChaCha8Rng::seed_from_u64(5)));
        let b = d.ddim_sample(&model, &cond, xt.clone(), 1000, 1.0, Some(&mut ChaCha8Rng::seed_from_u64(5)));
        assert!(max_abs_diff(&a, &b) < 1e-3 * scale.max(1.0), "noisy paths differ by {}", max_abs_diff(&a, &b));
        // And DDIM with η = 0 is a different (deterministic) sampler.
        let c = d.ddim_sample(&model, &cond, xt, 1000, 0.0, None);
        assert!(max_abs_diff(&a, &c) > 1e-3);
    }

    #[test]
    fn guidance_is_eq5() {
        let device = Device::flex();
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        let t = cfg.chunk_len;
        let cond = random_cond(&cfg, 2, t, &device);
        let x = Tensor::<3>::random([2, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
        let c1 = model.denoise(x.clone(), &[50, 50], &cond);
        let c2 = model.denoise(x.clone(), &[50, 50], &cond.clone().with_mask(CondMask::drop_all(2)));
        for gamma in [1.0, 0.0, 2.5] {
            let g = Guided { model: &model, gamma }.denoise(x.clone(), &[50, 50], &cond);
            let want = c1.clone().mul_scalar(gamma) + c2.clone().mul_scalar(1.0 - gamma);
            assert!(max_abs_diff(&g, &want) < 1e-4, "gamma {gamma}");
        }
        // The guided memory has the doubled batch and its c2 half is the dropped-condition one.
        let x0 = Tensor::<3>::random([2, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
        let m = Guided { model: &model, gamma: 2.0 }.memory(x0.clone(), &cond).unwrap();
        assert_eq!(m.layers[0].dims()[0], 4);
        let m2 = model.memory(x0, &cond.clone().with_mask(CondMask::drop_all(2))).unwrap();
        assert!(max_abs_diff(&m.layers[1].clone().slice_dim(0, 2..4), &m2.layers[1]) < 1e-5);
    }

    /// The training objective is a function of the rng seed (t, ε, masks): same seed, same loss
    /// and gradients. Dropout is off here: its masks come from burn's process-global RNG
    /// (`device.seed`), which tests running in parallel threads share.
    #[test]
    fn body_loss_is_deterministic_for_a_seed() {
        let device = Device::flex().autodiff();
        let cfg = test_config(GlobalAttention::TransformerXl).with_dropout(0.0);
        let model = cfg.init(&device);
        let d = cfg.diffusion();
        let c = random_cond(&cfg, 3, cfg.chunk_len, &device);
        let p = random_cond(&cfg, 3, cfg.chunk_len, &device);
        let batch = BodyBatch {
            motion: Tensor::<3>::random([3, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device),
            seed: c.seed,
            style: c.style,
            audio: c.audio,
            prev: Some(PrevWindow { motion: Tensor::<3>::random([3, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device), seed: p.seed, audio: p.audio }),
        };
        let run = |seed: u64| {
            let out = body_loss(&model, &d, &batch, &mut ChaCha8Rng::seed_from_u64(seed));
            let v: f32 = out.loss.clone().into_scalar();
            let g = model.out.weight.grad(&out.loss.backward()).unwrap();
            (v, g, out.t, out.mask)
        };
        let (a, ga, ta, ma) = run(3);
        let (b, gb, tb, mb) = run(3);
        assert_eq!((a, &ta, &ma), (b, &tb, &mb));
        let gd: f32 = (ga - gb).abs().max().into_scalar();
        assert_eq!(gd, 0.0);
        let (c2, _, tc, _) = run(4);
        assert!(c2 != a && tc != ta);
    }

    /// Smooth training windows: `x[f, k] = sin(0.25 (f + offset) + 0.7 k + phase_b)`.
    fn smooth(b: usize, frames: usize, dim: usize, offset: usize, device: &Device) -> Tensor<3> {
        let mut v = Vec::with_capacity(b * frames * dim);
        for i in 0..b {
            for f in 0..frames {
                for k in 0..dim {
                    v.push((0.25 * (f + offset) as f32 + 0.7 * k as f32 + 1.3 * i as f32).sin());
                }
            }
        }
        Tensor::<3>::from_data(TensorData::new(v, [b, frames, dim]), device)
    }

    /// Learning test: the tiny model (dropout and condition dropping off) overfits one batch of
    /// window pairs; the loss on a fixed evaluation draw falls at least 10×.
    #[test]
    fn overfits_one_batch() {
        let device = Device::flex().autodiff();
        device.seed(1);
        let cfg: BodyDenoiserConfig = test_config(GlobalAttention::TransformerXl).with_dropout(0.0).with_cond_mask_prob(0.0);
        let mut model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let (b, n, ns) = (4, cfg.chunk_len, cfg.n_seed);
        let stride = n - ns;
        let whole = smooth(b, n + stride, cfg.pose_dim, 0, &device);
        let audio = Tensor::<3>::random([b, n + stride, cfg.audio_dim], Distribution::Normal(0.0, 1.0), &device);
        let prev_m = whole.clone().slice_dim(1, 0..n);
        let motion = whole.slice_dim(1, stride..stride + n);
        let style_v: Vec<f32> = (0..b * 3).map(|i| if i % 3 == (i / 3) % 3 { 1.0 } else { 0.0 }).collect();
        let batch = BodyBatch {
            seed: motion.clone().slice_dim(1, 0..ns),
            style: Tensor::<2>::from_data(TensorData::new(style_v, [b, 3]), &device),
            audio: audio.clone().slice_dim(1, stride..stride + n),
            prev: Some(PrevWindow { seed: prev_m.clone().slice_dim(1, 0..ns), motion: prev_m, audio: audio.slice_dim(1, 0..n) }),
            motion,
        };
        let eval = |m: &BodyDenoiser| -> f32 {
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            (0..4).map(|_| body_loss(m, &d, &batch, &mut rng).loss.into_scalar::<f32>()).sum::<f32>() / 4.0
        };
        let before = eval(&model);
        let mut opt = AdamWConfig::new().init();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..300 {
            let out = body_loss(&model, &d, &batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &model);
            model = opt.step(2e-3, model, grads);
        }
        let after = eval(&model);
        eprintln!("overfit: loss {before:.4} -> {after:.4} ({:.1}x)", before / after);
        assert!(after * 10.0 <= before, "loss fell only from {before} to {after}");
    }

    fn frame_diffs(x: &Tensor<3>) -> Vec<f32> {
        let [_, t, _] = x.dims();
        let d = (x.clone().slice_dim(1, 1..t) - x.clone().slice_dim(1, 0..t - 1)).abs().mean_dim(2).mean_dim(0);
        d.try_into_vec_as::<f32>().unwrap()
    }

    /// Trains the tiny model (no dropout, no condition dropping) on the windows of one smooth
    /// sequence of three chunks, laid out exactly as [`sample_long`] will visit them: window `i`
    /// starts at `i·(N − N_seed)`, its seed is its own first `N_seed` frames, windows 1 and 2
    /// carry the previous window as memory source. Returns the model (plain device), the
    /// sequence `[1, L, D]`, its audio and style.
    fn train_chain(steps: usize) -> (BodyDenoiser, Tensor<3>, Tensor<3>, Tensor<2>) {
        let device = Device::flex().autodiff();
        device.seed(2);
        let cfg = test_config(GlobalAttention::TransformerXl).with_dropout(0.0).with_cond_mask_prob(0.0);
        let mut model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let stride = n - ns;
        let len = n + 2 * stride;
        let whole = smooth(1, len, cfg.pose_dim, 0, &device);
        let audio = Tensor::<3>::random([1, len, cfg.audio_dim], Distribution::Normal(0.0, 1.0), &device);
        let style = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0, 0.0], [1, 3]), &device);
        let win = |x: &Tensor<3>, i: usize| x.clone().slice_dim(1, i * stride..i * stride + n);
        let first = BodyBatch {
            motion: win(&whole, 0),
            seed: win(&whole, 0).slice_dim(1, 0..ns),
            style: style.clone(),
            audio: win(&audio, 0),
            prev: None,
        };
        let cat = |a: Tensor<3>, b: Tensor<3>| Tensor::cat(vec![a, b], 0);
        let later = BodyBatch {
            motion: cat(win(&whole, 1), win(&whole, 2)),
            seed: cat(win(&whole, 1), win(&whole, 2)).slice_dim(1, 0..ns),
            style: Tensor::cat(vec![style.clone(), style.clone()], 0),
            audio: cat(win(&audio, 1), win(&audio, 2)),
            prev: Some(PrevWindow {
                motion: cat(win(&whole, 0), win(&whole, 1)),
                seed: cat(win(&whole, 0), win(&whole, 1)).slice_dim(1, 0..ns),
                audio: cat(win(&audio, 0), win(&audio, 1)),
            }),
        };
        let mut opt = AdamWConfig::new().init();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for step in 0..steps {
            let batch = if step % 3 == 0 { &first } else { &later };
            let out = body_loss(&model, &d, batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &model);
            model = opt.step(2e-3, model, grads);
        }
        let plain = Device::flex();
        (model.valid(), whole.inner().to_device(&plain), audio.inner().to_device(&plain), style.inner().to_device(&plain))
    }

    /// Chunked sampling with a model that has learned the seed convention: the sequence is
    /// continuous at chunk borders (the step into each border frame is at most 1.5× the median
    /// frame-to-frame step inside chunks) and follows the training sequence.
    #[test]
    fn chunked_sampling_is_continuous_at_borders() {
        let (model, whole, audio, style) = train_chain(450);
        let cfg = model.config().clone();
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let seed = whole.clone().slice_dim(1, 0..ns);
        let opts = LongSampleOptions { sampler: Sampler::Ddim { steps: 25, eta: 0.0 }, gamma: 1.0, seed: 4 };
        let out = sample_long(&model, &d, audio, style, seed, &opts, |_, _| {}).unwrap();
        let err: f32 = (out.clone() - whole.clone()).abs().mean().into_scalar();
        let diffs = frame_diffs(&out);
        let stride = n - ns;
        let borders: Vec<usize> = (1..3).map(|i| i * stride - 1).collect();
        let mut inner: Vec<f32> = diffs.iter().enumerate().filter(|(i, _)| !borders.contains(i)).map(|(_, v)| *v).collect();
        inner.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let median = inner[inner.len() / 2];
        eprintln!("chunked: mean |out - train| {err:.4}, median inner step {median:.4}, border steps {:?}", borders.iter().map(|&b| diffs[b]).collect::<Vec<_>>());
        assert!(err < 0.15, "sampled sequence strays from the learned one ({err})");
        for &bi in &borders {
            assert!(diffs[bi] <= 1.5 * median, "jump {} into border frame {} vs median step {median}", diffs[bi], bi + 1);
        }
    }

    #[test]
    fn chunked_sampling_streams_and_is_deterministic() {
        let device = Device::flex();
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let total = 3 * n + 5; // not a whole number of chunks
        let audio = Tensor::<3>::random([1, total, cfg.audio_dim], Distribution::Normal(0.0, 1.0), &device);
        let style = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0, 0.0], [1, 3]), &device);
        let seed = Tensor::<3>::zeros([1, ns, cfg.pose_dim], &device);
        let opts = LongSampleOptions { sampler: Sampler::Ddim { steps: 10, eta: 0.5 }, gamma: 1.5, seed: 4 };
        let mut runs: Vec<(ChunkInfo, Tensor<3>)> = Vec::new();
        let out = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &opts, |i, x| runs.push((i.clone(), x))).unwrap();
        assert_eq!(out.dims(), [1, total, cfg.pose_dim]);
        assert_eq!(runs[0].0.n_chunks, (total - ns).div_ceil(n - ns));
        // Streaming: the runs are contiguous, in order, and concatenate to the result.
        let mut next = 0;
        for (info, x) in &runs {
            assert_eq!(info.start, next);
            next += x.dims()[1];
        }
        assert_eq!(next, total);
        let cat = Tensor::cat(runs.iter().map(|r| r.1.clone()).collect(), 1);
        assert_eq!(max_abs_diff(&cat, &out), 0.0);
        // Deterministic for a seed, different for another.
        let again = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &opts, |_, _| {}).unwrap();
        assert_eq!(max_abs_diff(&again, &out), 0.0);
        let other = LongSampleOptions { seed: 5, ..opts.clone() };
        let diff = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &other, |_, _| {}).unwrap();
        assert!(max_abs_diff(&diff, &out) > 1e-3);
        // A sequence shorter than one chunk works too.
        let short = sample_long(&model, &d, audio.clone().slice_dim(1, 0..7), style.clone(), seed.clone(), &opts, |_, _| {}).unwrap();
        assert_eq!(short.dims(), [1, 7, cfg.pose_dim]);
        // Bad input is an error, not a panic.
        let bad = Tensor::<3>::zeros([1, total, cfg.audio_dim + 1], &device);
        assert!(sample_long(&model, &d, bad, style, seed, &opts, |_, _| {}).is_err());
    }
}
