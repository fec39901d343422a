//! DDIM (Song et al. 2021) on a respaced subsequence `τ_0 < … < τ_{S−1}` (evenly spaced over
//! `0 … T−1`, rounded; `S = T` gives every step), visited from `τ_{S−1}` down:
//! `x_prev = √ᾱ_prev·x̂0 + √(1−ᾱ_prev−σ²)·ε̂ + σ z` ([`GaussianDiffusion::ddim_coefficients`]).
//! With `S = T` and `η = 1`, `σ² = β̃_t` and the mean equals `μ̃` algebraically:
//! DDIM(η=1, all steps) is the DDPM sampler.

use burn::prelude::*;

use super::{GaussianDiffusion, Scheduler};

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

/// The DDIM sampler on a schedule.
pub struct Ddim<'a> {
    diffusion: &'a GaussianDiffusion,
    eta: f64,
    /// Visiting order (decreasing).
    taus: Vec<usize>,
}

impl<'a> Ddim<'a> {
    /// `steps` respaced steps with stochasticity `eta` (0 = deterministic).
    pub fn new(diffusion: &'a GaussianDiffusion, steps: usize, eta: f64) -> Self {
        let mut taus = respaced_timesteps(diffusion.num_steps(), steps);
        taus.reverse();
        Self { diffusion, eta, taus }
    }
}

/// One DDIM step from `t` to `t_prev` (`None`: the end); `noise = None` returns the mean.
pub fn ddim_step(
    diffusion: &GaussianDiffusion,
    x_t: Tensor<3>,
    x0: Tensor<3>,
    t: usize,
    t_prev: Option<usize>,
    eta: f64,
    noise: Option<Tensor<3>>,
) -> Tensor<3> {
    let abar = diffusion.alphas_cumprod[t];
    let (c0, ce, sigma) = diffusion.ddim_coefficients(t, t_prev, eta);
    let eps = (x_t - x0.clone().mul_scalar(abar.sqrt())).mul_scalar(1.0 / (1.0 - abar).sqrt());
    let mean = x0.mul_scalar(c0) + eps.mul_scalar(ce);
    match noise {
        Some(z) if sigma > 0.0 => mean + z.mul_scalar(sigma),
        _ => mean,
    }
}

impl Scheduler for Ddim<'_> {
    fn timesteps(&self) -> &[usize] {
        &self.taus
    }
    fn step(&self, x_t: Tensor<3>, x0: Tensor<3>, k: usize, noise: Option<Tensor<3>>) -> Tensor<3> {
        ddim_step(self.diffusion, x_t, x0, self.taus[k], self.taus.get(k + 1).copied(), self.eta, noise)
    }
}
