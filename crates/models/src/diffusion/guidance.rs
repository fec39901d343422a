//! Classifier-free guidance. Eq. 5: `x̂0 = γ·D(x_t, t, c1) + (1−γ)·D(x_t, t, c2)` with `c2` the
//! condition's unconditional form (for the body: `[∅, ∅, a]`, seed and style dropped, audio
//! kept). `γ = 1` is the reference (one network call).
//!
//! Audio guidance (our extension, for networks trained with the audio dropped at times:
//! `audio_mask_prob > 0`): `+ λ·(D(x_t, t, c1) − D(x_t, t, c3))` with `c3 = [d, s, ∅]`, the
//! condition without its audio, which pushes the sample towards what the audio explains. Both
//! together: `x̂0 = (γ+λ)·D(c1) + (1−γ)·D(c2) − λ·D(c3)`; `λ = 0` is eq. 5 as it stands.
//!
//! Generic over any network whose condition is [`Guidable`]. One call runs on the stacked batch
//! `[c1 ; c2 ; c3]` of the forms in use ([`Guided::forms`]), built and prepared once per
//! sampling run.

use burn::prelude::*;

use super::Denoise;

/// One form of a condition in a guided batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// `c1`, everything kept.
    Conditional,
    /// `c2` of eq. 5 (for the body `[∅, ∅, a]`).
    Unconditional,
    /// `c3`: everything kept but the audio (`[d, s, ∅]`).
    WithoutAudio,
}

/// A condition with an unconditional and an audio-free form, batched beside itself.
pub trait Guidable: Clone {
    /// Samples in the batch.
    fn batch(&self) -> usize;
    /// These conditions in each of `forms`, stacked along the batch (`forms.len()` × the batch;
    /// a memory of the right size for the stack is kept, one of the batch's serves every form).
    fn stacked(&self, forms: &[Form]) -> Self;
}

/// A network under classifier-free guidance of scale `gamma` (eq. 5) and audio guidance of
/// scale `audio`.
pub struct Guided<'a, M: ?Sized> {
    pub model: &'a M,
    pub gamma: f64,
    pub audio: f64,
}

impl<'a, M: ?Sized> Guided<'a, M> {
    /// Eq. 5 alone (no audio guidance).
    pub fn new(model: &'a M, gamma: f64) -> Self {
        Self { model, gamma, audio: 0.0 }
    }

    pub fn with_audio(self, audio: f64) -> Self {
        Self { audio, ..self }
    }

    /// The forms each call evaluates, in batch order, with their weights (summing to 1).
    pub fn forms(&self) -> Vec<(Form, f64)> {
        let mut f = vec![(Form::Conditional, self.gamma + self.audio)];
        if self.gamma != 1.0 {
            f.push((Form::Unconditional, 1.0 - self.gamma));
        }
        if self.audio != 0.0 {
            f.push((Form::WithoutAudio, -self.audio));
        }
        f
    }

    /// The forms of [`Self::forms`] alone, in batch order (what [`Guidable::stacked`] takes).
    pub fn form_list(&self) -> Vec<Form> {
        self.forms().into_iter().map(|(f, _)| f).collect()
    }

    /// Whether the network runs on a stacked batch (more than `c1` alone).
    pub fn stacks(&self) -> bool {
        self.gamma != 1.0 || self.audio != 0.0
    }
}

impl<M: Denoise + ?Sized> Denoise for Guided<'_, M>
where
    M::Cond: Guidable,
{
    type Cond = M::Cond;
    type Prepared = M::Prepared;

    /// `cond`, or its stacked forms, prepared once.
    fn prepare(&self, cond: &M::Cond) -> M::Prepared {
        if self.stacks() {
            self.model.prepare(&cond.stacked(&self.form_list()))
        } else {
            self.model.prepare(cond)
        }
    }

    fn denoise(&self, x_t: Tensor<3>, t: &[usize], cond: &M::Prepared) -> Tensor<3> {
        if !self.stacks() {
            return self.model.denoise(x_t, t, cond);
        }
        let forms = self.forms();
        let k = forms.len();
        let b = x_t.dims()[0];
        let tt: Vec<usize> = (0..k).flat_map(|_| t.iter().copied()).collect();
        let out = self.model.denoise(Tensor::cat(vec![x_t; k], 0), &tt, cond);
        forms
            .iter()
            .enumerate()
            .map(|(i, &(_, w))| out.clone().slice_dim(0, i * b..(i + 1) * b).mul_scalar(w))
            .reduce(|a, c| a + c)
            .expect("at least c1")
    }
}
