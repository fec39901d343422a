//! Gaussian diffusion for the body generator (SPEC §6, paper §2.2, eqs. 1-6), laid out like
//! diffusers' schedulers: the noise schedule ([`schedule`]) and the samplers ([`ddpm`],
//! [`ddim`]) are functions of timesteps and tensors and never see a network; [`sample`] runs
//! any [`Scheduler`] against any [`Denoise`]; classifier-free guidance ([`guidance`]) wraps any
//! network whose condition has an unconditional form. Adding a sampler means adding a file
//! with a [`Scheduler`] (and, for the CLI, a [`Sampler`] variant).
//!
//! The body's training objective (eq. 6) lives with its training task (`unigesture-train`),
//! long-sequence chunking with the generation pipeline (`unigesture-generate`).
//!
//! # Step-invariant work
//! [`sample`] calls [`Denoise::prepare`] once per run and then [`Denoise::denoise`] at each
//! step with its result; for the body denoiser this computes the seed/style embedding, the
//! audio embedding and the Transformer-XL layers' `W_R R` and memory keys/values once, and
//! [`guidance::Guided`] builds its doubled `[c1 ; c2]` condition once instead of at every step.
//!
//! # Randomness
//! All noise comes from a caller's `ChaCha8Rng` through [`gaussian`] (Box–Muller, written here
//! so that the stream is a documented function of the seed, independent of backend RNGs).
//! [`sample`] draws one noise tensor before every step but the last; passing `None` as rng
//! follows the noise-free mean path.

pub mod ddim;
pub mod ddpm;
pub mod guidance;
pub mod schedule;

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub use ddim::{respaced_timesteps, Ddim, Spacing};
pub use ddpm::Ddpm;
pub use guidance::{Form, Guidable, Guided};
pub use schedule::GaussianDiffusion;

/// A network that predicts clean data from noisy data (eq. 4).
pub trait Denoise {
    /// The conditions of one call.
    type Cond;
    /// The conditions with their step-invariant work done, for the steps of one sampling run.
    type Prepared;
    /// `cond` prepared once per sampling run.
    fn prepare(&self, cond: &Self::Cond) -> Self::Prepared;
    /// `x̂0 = D(x_t, t, c)`; `t` holds one step per sample, `0 … T−1`.
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &Self::Prepared) -> Tensor<3>;
}

/// A sampler: the timesteps it visits and its update rule, on tensors only.
pub trait Scheduler {
    /// The timesteps to visit, in visiting order (decreasing), each in `0 … T−1`.
    fn timesteps(&self) -> &[usize];
    /// The sample after visit `k` (of [`Self::timesteps`]) from `x_t` and the network's `x̂0`;
    /// `noise` is given for every visit but the last (or never, on the mean path).
    fn step(&self, x_t: Tensor<3>, x0: Tensor<3>, k: usize, noise: Option<Tensor<3>>) -> Tensor<3>;
}

/// Which sampler to run (the user-facing choice; [`Sampler::scheduler`] builds it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampler {
    /// Ancestral DDPM over all `T` steps.
    Ddpm,
    /// DDIM on `steps` steps placed by `spacing`, stochasticity `eta` (0 = deterministic).
    Ddim { steps: usize, eta: f64, spacing: Spacing },
    /// A bundle's distilled body student (`body_distilled/`) with its own `K` deterministic DDIM
    /// steps: the network and `K` come from the bundle, so this choice has no scheduler of its own
    /// until [`Sampler::distilled`] resolves it.
    Distilled,
}

impl Sampler {
    /// DDIM on `steps` evenly respaced steps ([`Spacing::Linspace`]).
    pub fn ddim(steps: usize, eta: f64) -> Self {
        Sampler::Ddim { steps, eta, spacing: Spacing::Linspace }
    }

    /// What the distilled student runs: DDIM on its `student_steps`, placed as it was trained,
    /// with η = 0.
    pub fn distilled(student_steps: usize, spacing: Spacing) -> Self {
        Sampler::Ddim { steps: student_steps, eta: 0.0, spacing }
    }

    /// The scheduler of this choice on `diffusion`'s schedule; `None` for [`Sampler::Distilled`]
    /// (resolve it first with [`Sampler::distilled`]).
    pub fn scheduler<'a>(&self, diffusion: &'a GaussianDiffusion) -> Option<Box<dyn Scheduler + 'a>> {
        match *self {
            Sampler::Ddpm => Some(Box::new(Ddpm::new(diffusion))),
            Sampler::Ddim { steps, eta, spacing } => Some(Box::new(Ddim::with_spacing(diffusion, steps, eta, spacing))),
            Sampler::Distilled => None,
        }
    }

    /// Network evaluations per sampling run; `None` for the unresolved [`Sampler::Distilled`].
    pub fn evaluations(&self, diffusion: &GaussianDiffusion) -> Option<usize> {
        self.scheduler(diffusion).map(|s| s.timesteps().len())
    }
}

/// Standard normal noise of `shape` from `rng` (Box–Muller on `rng`'s f64 stream).
pub fn gaussian<const D: usize>(shape: [usize; D], rng: &mut ChaCha8Rng, device: &Device) -> Tensor<D> {
    Tensor::<D>::from_data(TensorData::new(gaussian_vec(shape.iter().product(), rng), shape), device)
}

/// `n` standard normal draws from `rng`, the stream [`gaussian`] uses.
pub fn gaussian_vec(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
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
    v
}

/// Runs `scheduler` from `x_T` with `model` under `cond`. `rng = None`: noise-free mean path.
pub fn sample<M: Denoise + ?Sized, S: Scheduler + ?Sized>(
    model: &M,
    scheduler: &S,
    cond: &M::Cond,
    mut x: Tensor<3>,
    mut rng: Option<&mut ChaCha8Rng>,
) -> Tensor<3> {
    let device = x.device();
    let dims = x.dims();
    let b = dims[0];
    let cond = model.prepare(cond);
    let taus = scheduler.timesteps();
    for (k, &t) in taus.iter().enumerate() {
        let x0 = model.denoise(x.clone(), &vec![t; b], &cond);
        let noise = match rng.as_deref_mut() {
            Some(r) if k + 1 < taus.len() => Some(gaussian(dims, r, &device)),
            _ => None,
        };
        x = scheduler.step(x, x0, k, noise);
    }
    x
}

#[cfg(test)]
mod tests;
