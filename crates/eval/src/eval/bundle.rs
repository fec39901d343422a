//! A model bundle as the evaluation sees it: its generator as a [`System`] and the ablation
//! label of its configuration (paper table 3). Its FGD encoder is [`crate::fgd_encoder`]'s.

use unigesture_generate::{GenerateOptions, Generator};
use unigesture_models::body::GlobalAttention;
use unigesture_models::bundle::{style_index, Bundle};

use super::{EvalError, EvalTake, Motion, System};

/// The paper's table 3 label of a bundle: `"UnifiedGesture-F"` for the full model, else one
/// `"- …"` per removed module: rotary global attention → `"- long-term attention"`, separate
/// codebooks → `"- shared codebook"`, generation without the VQ-VAE (`no_vqvae`) → `"- VQVAE"`.
pub fn ablation_label(bundle: &Bundle, no_vqvae: bool) -> String {
    let mut parts = Vec::new();
    if bundle.body_config.global_attention == GlobalAttention::Rotary {
        parts.push("- long-term attention");
    }
    if !bundle.vqvae_config.shared_codebook && !no_vqvae {
        parts.push("- shared codebook");
    }
    if no_vqvae {
        parts.push("- VQVAE");
    }
    if parts.is_empty() {
        "UnifiedGesture-F".to_string()
    } else {
        parts.join(", ")
    }
}

/// A system from a closure: the model and any other generator go through the same path as the
/// baselines.
pub struct FnSystem<F> {
    pub label: String,
    pub f: F,
}

impl<F: FnMut(&EvalTake, u64) -> Result<Motion, EvalError>> System for FnSystem<F> {
    fn label(&self) -> String {
        self.label.clone()
    }
    fn generate(&mut self, take: &EvalTake, seed: u64) -> Result<Motion, EvalError> {
        (self.f)(take, seed)
    }
}

/// A trained bundle's [`Generator`] as a system: each take is generated from its audio with
/// the style of its speaker and the seed given.
pub struct GeneratorSystem {
    pub generator: Generator,
    /// Everything but `style` and `seed`, which come from the take and the evaluation.
    pub options: GenerateOptions,
    pub label: String,
}

impl GeneratorSystem {
    /// Label from the bundle's configuration ([`ablation_label`], `options.fusion = false` is
    /// the "- VQVAE" row).
    pub fn new(generator: Generator, options: GenerateOptions) -> GeneratorSystem {
        let label = ablation_label(generator.bundle(), !options.fusion);
        GeneratorSystem { generator, options, label }
    }
}

impl System for GeneratorSystem {
    fn label(&self) -> String {
        self.label.clone()
    }
    fn generate(&mut self, take: &EvalTake, seed: u64) -> Result<Motion, EvalError> {
        let err = |message: String| EvalError::System { system: self.label.clone(), take: take.name.clone(), message };
        let key = format!("{}_{}", take.take.id.speaker, take.take.id.name);
        let style = style_index(self.generator.styles(), &key)
            .ok_or_else(|| err(format!("speaker {key} is not in the bundle's style table ({})", self.generator.styles().join(", "))))?;
        let opts = GenerateOptions { style, seed, ..self.options.clone() };
        let g = self.generator.generate(&take.take.audio, &opts).map_err(|source| EvalError::SystemFailed {
            system: self.label.clone(),
            take: take.name.clone(),
            source: Box::new(source),
        })?;
        Ok(Motion { body: g.body, face: g.face })
    }
}
