//! Optimiser, learning-rate schedule and gradient clipping, all from plain serde configs.
//!
//! Schedule (step `s` counted from 0, `W` warm-up steps, `S` total steps, base rate `η`):
//! - warm-up: `η · (s + 1) / W` for `s < W`;
//! - `constant`: `η` afterwards;
//! - `cosine`: `η_min + ½ (η − η_min)(1 + cos(π · p))`, `p = (s − W) / max(1, S − W)` clamped to
//!   [0, 1], `η_min = min_lr_ratio · η`.
//!
//! Gradient clipping is by the *global* L2 norm over all parameters (PyTorch's
//! `clip_grad_norm_`, what the reference code uses): if `‖g‖ > c`, every gradient is scaled by
//! `c / ‖g‖`. burn's built-in clipping is per parameter, hence this hand-written pass.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::TrainError;

/// Which optimiser (the paper uses Adam for the face generator and the VQ-VAE, AdamW for the body).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimKind {
    Adam,
    AdamW,
}

/// Optimiser hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub kind: OptimKind,
    pub lr: f64,
    pub beta1: f32,
    pub beta2: f32,
    #[serde(default = "default_eps")]
    pub eps: f32,
    /// L2 penalty for Adam, decoupled decay for AdamW (0 = none).
    #[serde(default)]
    pub weight_decay: f32,
    /// Global gradient-norm clip (`None` = no clipping).
    #[serde(default)]
    pub grad_clip_norm: Option<f32>,
}

fn default_eps() -> f32 {
    1e-8
}

impl OptimConfig {
    /// Adam with the given rate and betas, eps 1e-8, no decay, clip 1.0.
    pub fn adam(lr: f64, beta1: f32, beta2: f32) -> Self {
        Self { kind: OptimKind::Adam, lr, beta1, beta2, eps: 1e-8, weight_decay: 0.0, grad_clip_norm: Some(1.0) }
    }
    /// AdamW with the given rate, betas (0.9, 0.999), decay 0.01 (PyTorch's default), clip 1.0.
    pub fn adamw(lr: f64) -> Self {
        Self { kind: OptimKind::AdamW, lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01, grad_clip_norm: Some(1.0) }
    }

    /// The burn optimiser (clipping is applied separately, see [`clip_global_norm`]).
    pub fn build(&self) -> ModuleOptimizer {
        match self.kind {
            OptimKind::Adam => {
                let mut c = AdamConfig::new().with_beta_1(self.beta1).with_beta_2(self.beta2).with_epsilon(self.eps);
                if self.weight_decay > 0.0 {
                    c = c.with_weight_decay(Some(WeightDecayConfig::new(self.weight_decay)));
                }
                c.init()
            }
            OptimKind::AdamW => AdamWConfig::new()
                .with_beta_1(self.beta1)
                .with_beta_2(self.beta2)
                .with_epsilon(self.eps)
                .with_weight_decay(self.weight_decay)
                .init(),
        }
    }

    /// Checks the values; the error names `source` (the config's name) and the field `{name}.…`.
    pub fn validate(&self, source: &str, name: &str) -> Result<(), TrainError> {
        let bad = |reason: String| Err(TrainError::config(source, reason));
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("{name}.lr must be a positive number, got {}", self.lr));
        }
        for (k, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&b) {
                return bad(format!("{name}.{k} must be in [0, 1), got {b}"));
            }
        }
        if let Some(c) = self.grad_clip_norm {
            if !(c > 0.0) {
                return bad(format!("{name}.grad_clip_norm must be positive, got {c}"));
            }
        }
        Ok(())
    }
}

/// Shape of the learning rate after warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScheduleKind {
    Constant,
    Cosine,
}

/// Learning-rate schedule (see the module docs for the formula).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleConfig {
    pub kind: ScheduleKind,
    #[serde(default)]
    pub warmup_steps: u64,
    /// Final rate of the cosine as a fraction of the base rate.
    #[serde(default)]
    pub min_lr_ratio: f64,
}

impl ScheduleConfig {
    pub fn constant() -> Self {
        Self { kind: ScheduleKind::Constant, warmup_steps: 0, min_lr_ratio: 0.0 }
    }
    pub fn cosine(warmup_steps: u64, min_lr_ratio: f64) -> Self {
        Self { kind: ScheduleKind::Cosine, warmup_steps, min_lr_ratio }
    }

    /// The rate at `step` (0-based) of a run of `total_steps`, for base rate `lr`.
    pub fn lr_at(&self, lr: f64, step: u64, total_steps: u64) -> f64 {
        let w = self.warmup_steps;
        if step < w {
            return lr * (step + 1) as f64 / w as f64;
        }
        match self.kind {
            ScheduleKind::Constant => lr,
            ScheduleKind::Cosine => {
                let span = total_steps.saturating_sub(w).max(1) as f64;
                let p = ((step - w) as f64 / span).clamp(0.0, 1.0);
                let lo = self.min_lr_ratio * lr;
                lo + 0.5 * (lr - lo) * (1.0 + (std::f64::consts::PI * p).cos())
            }
        }
    }
}

struct SumSquares<'a> {
    grads: &'a GradientsParams,
    total: f64,
}

impl ModuleVisitor for SumSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s: f32 = g.square().sum().into_scalar();
            self.total += s as f64;
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleMapper for Scale<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register::<D>(param.id, g.mul_scalar(self.factor));
        }
        param
    }
}

/// The global L2 norm of `grads` over the parameters of `model`.
pub fn grad_norm<M: Module>(model: &M, grads: &GradientsParams) -> f64 {
    let mut v = SumSquares { grads, total: 0.0 };
    model.visit(&mut v);
    v.total.sqrt()
}

/// Scale `grads` so that their global norm is at most `max_norm`; returns the norm before clipping.
pub fn clip_global_norm<M: Module>(model: M, grads: &mut GradientsParams, max_norm: f32) -> (M, f64) {
    let norm = grad_norm(&model, grads);
    if norm > max_norm as f64 && norm.is_finite() {
        let mut s = Scale { grads, factor: (max_norm as f64 / (norm + 1e-6)) as f32 };
        let model = model.map(&mut s);
        return (model, norm);
    }
    (model, norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine() {
        let s = ScheduleConfig::cosine(10, 0.1);
        assert!((s.lr_at(1.0, 0, 110) - 0.1).abs() < 1e-12);
        assert!((s.lr_at(1.0, 9, 110) - 1.0).abs() < 1e-12);
        assert!((s.lr_at(1.0, 10, 110) - 1.0).abs() < 1e-12);
        assert!((s.lr_at(1.0, 60, 110) - 0.55).abs() < 1e-9);
        assert!((s.lr_at(1.0, 110, 110) - 0.1).abs() < 1e-12);
        assert!((s.lr_at(1.0, 500, 110) - 0.1).abs() < 1e-12);
        let c = ScheduleConfig::constant();
        assert_eq!(c.lr_at(3e-5, 1234, 10), 3e-5);
    }

    #[test]
    fn global_clip_scales_to_max_norm() {
        use burn::nn::{Linear, LinearConfig};
        let dev = Device::flex().autodiff();
        // Initialising draws from burn's process-global generator: hold the lock so that a
        // training run in a test beside this one stays deterministic.
        let lin: Linear = {
            let _guard = crate::trainer::backend_rng_lock();
            LinearConfig::new(4, 3).init(&dev)
        };
        let x = Tensor::<2>::ones([5, 4], &dev).mul_scalar(100.0);
        let loss = lin.forward(x).square().sum();
        let mut g = GradientsParams::from_grads(loss.backward(), &lin);
        let before = grad_norm(&lin, &g);
        assert!(before > 1.0);
        let (lin, n) = clip_global_norm(lin, &mut g, 1.0);
        assert!((n - before).abs() < 1e-6 * before);
        let after = grad_norm(&lin, &g);
        assert!((after - 1.0).abs() < 1e-3, "norm after clip {after}");
    }
}
