//! Classifier-free guidance, eq. 5: `x̂0 = γ·D(x_t, t, c1) + (1−γ)·D(x_t, t, c2)` with `c2` the
//! condition's unconditional form (for the body: `[∅, ∅, a]`, seed and style dropped, audio
//! kept). Generic over any network whose condition is [`Guidable`]; `γ = 1` is the reference
//! (one network call). With `γ ≠ 1` one call runs on the doubled batch `[c1 ; c2]`, built and
//! prepared once per sampling run.

use burn::prelude::*;

use super::Denoise;

/// A condition with an unconditional form, batched beside itself.
pub trait Guidable: Clone {
    /// Samples in the batch.
    fn batch(&self) -> usize;
    /// `[c1 ; c2]`: these conditions followed by their unconditional form (twice the batch).
    fn with_unconditional(&self) -> Self;
}

/// A network under classifier-free guidance of scale `gamma` (eq. 5).
pub struct Guided<'a, M: ?Sized> {
    pub model: &'a M,
    pub gamma: f64,
}

impl<'a, M: ?Sized> Guided<'a, M> {
    pub fn new(model: &'a M, gamma: f64) -> Self {
        Self { model, gamma }
    }

    /// Whether the network runs on the doubled batch `[c1 ; c2]` (`γ ≠ 1`).
    pub fn doubled(&self) -> bool {
        self.gamma != 1.0
    }
}

impl<M: Denoise + ?Sized> Denoise for Guided<'_, M>
where
    M::Cond: Guidable,
{
    type Cond = M::Cond;
    type Prepared = M::Prepared;

    /// `cond`, or `[c1 ; c2]` when `γ ≠ 1`, prepared once.
    fn prepare(&self, cond: &M::Cond) -> M::Prepared {
        if self.doubled() {
            self.model.prepare(&cond.with_unconditional())
        } else {
            self.model.prepare(cond)
        }
    }

    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &M::Prepared) -> Tensor<3> {
        if !self.doubled() {
            return self.model.denoise(x_t, t, cond);
        }
        let b = x_t.dims()[0];
        let tt: Vec<usize> = t.iter().chain(t.iter()).copied().collect();
        let out = self.model.denoise(Tensor::cat(vec![x_t.clone(), x_t], 0), &tt, cond);
        let c1 = out.clone().slice_dim(0, 0..b);
        let c2 = out.slice_dim(0, b..2 * b);
        c1.mul_scalar(self.gamma) + c2.mul_scalar(1.0 - self.gamma) // eq. 5
    }
}
