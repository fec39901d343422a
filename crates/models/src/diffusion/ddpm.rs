//! Ancestral DDPM (eq. 3 with `Σ = β̃_t`, "fixed small") over all `T` steps:
//! `x_{t−1} = μ̃(x̂0, x_t) + σ z`, `σ = √β̃_t`, no noise at `t = 0` (guided-diffusion's
//! `FIXED_SMALL`, the variance MDM / DiffuseStyleGesture sample with; no clipping of `x̂0`).
//! `tests::samplers_reproduce_a_gaussian_with_the_exact_denoiser` checks it against a known
//! Gaussian's exact denoiser.
//!
//! Measured (tracker issue 12): on the embedded demo bundle of the time DDPM scored a worse FGD
//! than DDIM-10 η = 0. Not a sampler bug: the demo's tiny body denoiser (2500 steps) is lossy
//! (its `x̂0` from a nearly clean `x_t` misses by 18 % of the data variance and has 0.64× its
//! frame-to-frame motion; `cargo run -p unigesture-train --example body_by_t`), and the samplers
//! that lean on it more — fresh noise at every step (η = 1, DDPM) or many steps — lose more
//! motion: test split, 4 takes, "- VQVAE" FGD 63.0 for DDIM-10 η = 1 against 29.4 for η = 0
//! (4 seeds pooled; DDPM 70.5 and 65.7 with seeds 0 and 1). The same network trained 4× longer
//! (10k steps, now the demo bundle's): DDIM-10 4.1, DDPM 22.8 (seed 0) — better with both, and
//! still lossy.

use burn::prelude::*;

use super::{GaussianDiffusion, Scheduler};

/// The DDPM sampler on a schedule.
pub struct Ddpm<'a> {
    diffusion: &'a GaussianDiffusion,
    taus: Vec<usize>,
}

impl<'a> Ddpm<'a> {
    pub fn new(diffusion: &'a GaussianDiffusion) -> Self {
        Self { diffusion, taus: (0..diffusion.num_steps()).rev().collect() }
    }
}

/// One DDPM step from `x_t` at `t` given `x̂0`; `noise = None` returns the mean.
pub fn ddpm_step(diffusion: &GaussianDiffusion, x_t: Tensor<3>, x0: Tensor<3>, t: usize, noise: Option<Tensor<3>>) -> Tensor<3> {
    let (mean, var) = diffusion.posterior_mean_variance(x0, x_t, t);
    match noise {
        Some(z) if t > 0 => mean + z.mul_scalar(var.sqrt()),
        _ => mean,
    }
}

impl Scheduler for Ddpm<'_> {
    fn timesteps(&self) -> &[usize] {
        &self.taus
    }
    fn step(&self, x_t: Tensor<3>, x0: Tensor<3>, k: usize, noise: Option<Tensor<3>>) -> Tensor<3> {
        ddpm_step(self.diffusion, x_t, x0, self.taus[k], noise)
    }
}
