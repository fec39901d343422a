//! The noise schedule and its closed forms (x0-prediction, guided-diffusion conventions,
//! steps `t = 0 … T−1`), on the host in f64:
//! * Cosine schedule (Nichol & Dhariwal 2021): `ᾱ(s) = cos²((s + 0.008)/1.008 · π/2)`,
//!   `β_t = min(1 − ᾱ((t+1)/T)/ᾱ(t/T), 0.999)`, `ᾱ_t = Π_{i≤t}(1 − β_i)`, `ᾱ_{−1} = 1`.
//! * Forward (eq. 2 marginal): `q_sample: x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε`.
//! * Posterior `q(x_{t−1} | x_t, x0) = N(μ̃, β̃_t)`:
//!   `μ̃ = β_t√ᾱ_{t−1}/(1−ᾱ_t)·x0 + (1−ᾱ_{t−1})√α_t/(1−ᾱ_t)·x_t`, `β̃_t = β_t(1−ᾱ_{t−1})/(1−ᾱ_t)`.
//! * DDIM coefficients (Song et al. 2021) from `t` to `t_prev`: with
//!   `ε̂ = (x_t − √ᾱ_t x̂0)/√(1−ᾱ_t)`, `σ = η·√((1−ᾱ_prev)/(1−ᾱ_t))·√(1−ᾱ_t/ᾱ_prev)`,
//!   `x_prev = √ᾱ_prev·x̂0 + √(1−ᾱ_prev−σ²)·ε̂ + σ z`.

use burn::prelude::*;
use burn::tensor::TensorData;

/// The diffusion schedule and its derived coefficients (f64 on the host).
#[derive(Clone, Debug)]
pub struct GaussianDiffusion {
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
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

    /// `ᾱ_{t−1}` (1 at `t = 0`).
    pub fn abar_prev(&self, t: usize) -> f64 {
        if t == 0 {
            1.0
        } else {
            self.alphas_cumprod[t - 1]
        }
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

    /// DDIM step coefficients from `t` to `t_prev` (`None` = the end, `ᾱ_prev = 1`):
    /// `(c_x0, c_eps, σ)` with `x_prev = c_x0·x̂0 + c_eps·ε̂ + σ z`.
    pub fn ddim_coefficients(&self, t: usize, t_prev: Option<usize>, eta: f64) -> (f64, f64, f64) {
        let abar = self.alphas_cumprod[t];
        let prev = t_prev.map(|p| self.alphas_cumprod[p]).unwrap_or(1.0);
        let sigma = eta * ((1.0 - prev) / (1.0 - abar)).sqrt() * (1.0 - abar / prev).max(0.0).sqrt();
        let c_eps = (1.0 - prev - sigma * sigma).max(0.0).sqrt();
        (prev.sqrt(), c_eps, sigma)
    }
}
