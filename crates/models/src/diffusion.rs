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
}

impl Denoise for BodyDenoiser {
    type Cond = BodyCond;
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> Tensor<3> {
        self.forward(x_t, t, cond).x0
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
        let uncond = BodyCond { mask: CondMask::drop_all(b), memory: None, ..cond.clone() };
        let mut both = BodyCond { memory: None, ..cond.clone() }.concat(&uncond);
        both.memory = cond.memory.clone();
        both
    }

    /// Memory for the next segment from clean motion `x0: [B, T, D]` (doubled batch when
    /// `γ ≠ 1`: the `c2` half is computed with seed and style dropped).
    pub fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        let c = BodyCond { memory: None, ..self.expand_cond(cond) };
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
        let both = self.expand_cond(cond);
        let tt: Vec<usize> = t.iter().chain(t.iter()).copied().collect();
        let out = self.model.denoise(Tensor::cat(vec![x_t.clone(), x_t], 0), &tt, &both);
        let c1 = out.clone().slice_dim(0, 0..b);
        let c2 = out.slice_dim(0, b..2 * b);
        c1.mul_scalar(self.gamma) + c2.mul_scalar(1.0 - self.gamma) // eq. 5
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
/// returns `Huber(D(x_t, t, c), x0)`. Dropout inside the network follows the device RNG (seed it
/// with `device.seed`).
pub fn body_loss(model: &BodyDenoiser, diffusion: &GaussianDiffusion, batch: &BodyBatch, rng: &mut ChaCha8Rng) -> BodyLoss {
    let device = batch.motion.device();
    let dims = batch.motion.dims();
    let b = dims[0];
    let t: Vec<usize> = (0..b).map(|_| rng.random_range(0..diffusion.num_steps())).collect();
    let noise = gaussian(dims, rng, &device);
    let mask = CondMask::sample(b, model.config().cond_mask_prob, rng);
    let memory = batch.prev.as_ref().and_then(|p| {
        let c = BodyCond::new(p.seed.clone(), batch.style.clone(), p.audio.clone()).with_mask(mask.clone());
        model.memory(p.motion.clone(), &c)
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
        if steps == 0 || !(eta >= 0.0) {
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
        memory = guided.memory(chunk.clone(), &BodyCond { memory: None, ..cond });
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
