//! A model bundle as the evaluation sees it: its FGD encoder as a [`LatentEncoder`], its
//! generator as a [`System`], and the ablation label of its configuration (paper table 3).

use burn::prelude::*;
use unigesture_models::body::GlobalAttention;
use unigesture_generate::{GenerateOptions, Generator};
use unigesture_train::bundle::{style_index, Bundle, FgdPart};

use super::{EvalError, EvalTake, Motion, System};
use crate::system::LatentEncoder;
use crate::metrics::Seq;

/// The bundle's FGD autoencoder: positions are normalised with its train-split statistics and
/// cut into windows of its length every `stride` frames.
///
/// Coordinates that do not move in the train split (std at most [`STILL_STD`] cm, e.g. the
/// legs of a seated or synthetic corpus, whose statistics floor the std at 1e-4) enter as their
/// train mean for every sequence, real and generated alike: the encoder never saw them vary,
/// and dividing a generated sequence's 0.01 cm round-off by a 1e-4 std would feed it values of
/// ±100 and let that noise dominate the distance.
pub struct BundleFgd {
    part: FgdPart,
    stride: usize,
    device: Device,
    still: Vec<usize>,
}

/// Train-split std (cm) at or below which a coordinate counts as still (see [`BundleFgd`]).
pub const STILL_STD: f32 = 1e-3;

impl BundleFgd {
    /// The encoder of `bundle`, windows every `stride` frames (0: a quarter window); `None` if
    /// the bundle has no FGD part.
    pub fn of(bundle: &Bundle, stride: usize, device: &Device) -> Option<BundleFgd> {
        let part = bundle.fgd.clone()?;
        let stride = if stride == 0 { (part.config.window / 4).max(1) } else { stride };
        let still = part.stats.std.iter().enumerate().filter(|(_, s)| **s <= STILL_STD).map(|(i, _)| i).collect();
        Some(BundleFgd { part, stride, device: device.clone(), still })
    }
}

impl BundleFgd {
    /// Frames per window and between window starts.
    pub fn window(&self) -> usize {
        self.part.config.window
    }
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// The coordinates held at their train mean (see [`BundleFgd`]).
    pub fn still_coordinates(&self) -> &[usize] {
        &self.still
    }
}

impl LatentEncoder for BundleFgd {
    fn latent_dim(&self) -> usize {
        self.part.model.latent_dim()
    }
    fn encode(&self, positions: &Seq) -> Result<Vec<f64>, String> {
        if positions.dim != self.part.model.input_dim() {
            return Err(format!(
                "FGD encoder expects {} values per frame, the positions have {}",
                self.part.model.input_dim(),
                positions.dim
            ));
        }
        let mut x: Vec<f32> = positions.data.iter().map(|&v| v as f32).collect();
        let d = positions.dim;
        for row in x.chunks_exact_mut(d) {
            for &k in &self.still {
                row[k] = self.part.stats.mean[k];
            }
        }
        self.part.stats.normalise(&mut x).map_err(|e| format!("FGD input statistics: {e}"))?;
        let z = self.part.model.encode_frames(&x, self.stride, 64, &self.device).map_err(|e| format!("FGD encoder: {e}"))?;
        Ok(z.into_iter().map(f64::from).collect())
    }
}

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
        let style = style_index(self.generator.styles(), &key).ok_or_else(|| {
            err(format!("speaker {key} is not in the bundle's style table ({})", self.generator.styles().join(", ")))
        })?;
        let opts = GenerateOptions { style, seed, ..self.options.clone() };
        let g = self.generator.generate(&take.take.audio, &opts).map_err(|e| err(e.to_string()))?;
        Ok(Motion { body: g.body, face: g.face })
    }
}
