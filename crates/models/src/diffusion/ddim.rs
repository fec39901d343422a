//! DDIM (Song et al. 2021) on a respaced subsequence `τ_0 < … < τ_{S−1}` of `0 … T−1` ([`Spacing`]),
//! visited from `τ_{S−1}` down:
//! `x_prev = √ᾱ_prev·x̂0 + √(1−ᾱ_prev−σ²)·ε̂ + σ z` ([`GaussianDiffusion::ddim_coefficients`]).
//! With `S = T` and `η = 1`, `σ² = β̃_t` and the mean equals `μ̃` algebraically:
//! DDIM(η=1, all steps) is the DDPM sampler.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::{GaussianDiffusion, Scheduler};

/// How `S` DDIM steps are placed on `0 … T−1`. Both give `0 … T−1` at `S = T` and `[T−1]` at
/// `S = 1`; they differ at few steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Spacing {
    /// Evenly over `0 … T−1`, both ends included (rounded): [`respaced_timesteps`]. The last visit
    /// is `t = 0`, where `x_t` is all but clean, so at `S = 2` (`[999, 0]` of 1000) the sample is
    /// one evaluation from pure noise and a near-identity second one.
    #[default]
    Linspace,
    /// Evenly ending at `T−1`, the first step `T/S` long: `τ_i = round((i+1)·T/S) − 1` (the
    /// "trailing" spacing of Lin et al. 2024, "Common diffusion noise schedules and sample steps
    /// are flawed"). At `S = 2` of 1000: `[999, 499]`, so the second evaluation denoises from
    /// half-way.
    Trailing,
}

impl Spacing {
    /// `steps` timesteps of `0 … t_total−1`, increasing, without repeats (`steps` clamped to
    /// `1 ..= t_total`).
    pub fn timesteps(self, t_total: usize, steps: usize) -> Vec<usize> {
        match self {
            Spacing::Linspace => respaced_timesteps(t_total, steps),
            Spacing::Trailing => {
                // stride ≥ 1, so the rounded points are ≥ 1 and strictly increasing.
                let steps = steps.clamp(1, t_total);
                let stride = t_total as f64 / steps as f64;
                (1..=steps).map(|i| (i as f64 * stride).round() as usize - 1).collect()
            }
        }
    }
}

/// `S` steps evenly spaced over `0 … T−1` (rounded), increasing; `S = T` gives `0 … T−1`
/// ([`Spacing::Linspace`]).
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
    /// `steps` respaced steps ([`Spacing::Linspace`]) with stochasticity `eta` (0 = deterministic).
    pub fn new(diffusion: &'a GaussianDiffusion, steps: usize, eta: f64) -> Self {
        Self::with_spacing(diffusion, steps, eta, Spacing::Linspace)
    }

    /// `steps` steps placed by `spacing`, stochasticity `eta`.
    pub fn with_spacing(diffusion: &'a GaussianDiffusion, steps: usize, eta: f64, spacing: Spacing) -> Self {
        let mut taus = spacing.timesteps(diffusion.num_steps(), steps);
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
