//! Ancestral DDPM (eq. 3 with `Σ = β̃_t`, "fixed small") over all `T` steps:
//! `x_{t−1} = μ̃(x̂0, x_t) + σ z`, `σ = √β̃_t`, no noise at `t = 0`.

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
