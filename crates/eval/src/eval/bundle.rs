//! A model bundle as the evaluation sees it: its generator as a [`System`] and the ablation
//! label of its configuration (paper table 3). Its FGD encoder is [`crate::fgd_encoder`]'s.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

use unigesture_audio::Waveform;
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
/// the style of its speaker and the seed given. Several rows of one bundle share its
/// generator (loaded once).
pub struct GeneratorSystem {
    pub generator: Rc<Generator>,
    /// Everything but `style` and `seed`, which come from the take and the evaluation.
    pub options: GenerateOptions,
    pub label: String,
    /// Shared with the "− VQVAE" row of the same sampler ([`GeneratorSystem::ablation_of`]):
    /// a fused row leaves there the B̂, F̂ of each generation, the ablation row takes them
    /// instead of sampling the diffusion again with the same noise.
    unfused: Option<UnfusedCache>,
}

/// Take name and seed → the motion before the fusion (B̂, F̂) of a fused row's generation.
type UnfusedCache = Rc<RefCell<HashMap<(String, u64), Motion>>>;

impl GeneratorSystem {
    /// Label from the bundle's configuration ([`ablation_label`], `options.fusion = false` is
    /// the "- VQVAE" row).
    pub fn new(generator: Rc<Generator>, options: GenerateOptions) -> GeneratorSystem {
        let label = ablation_label(generator.bundle(), !options.fusion);
        GeneratorSystem { generator, options, label, unfused: None }
    }

    /// This (fused) row's "− VQVAE" ablation: the same generator and options without the
    /// fusion, scored on this row's own B̂, F̂ when this row has generated the take and seed
    /// before (as [`super::evaluate`] runs the rows in order), else generated anew (the same
    /// motion: the sampler is deterministic for a seed).
    pub fn ablation_of(&mut self) -> GeneratorSystem {
        let cache = self.unfused.get_or_insert_with(Default::default).clone();
        let mut a = GeneratorSystem::new(self.generator.clone(), GenerateOptions { fusion: false, ..self.options.clone() });
        a.unfused = Some(cache);
        a
    }
}

impl System for GeneratorSystem {
    fn label(&self) -> String {
        self.label.clone()
    }
    fn generate(&mut self, take: &EvalTake, seed: u64) -> Result<Motion, EvalError> {
        let key = (take.name.clone(), seed);
        if !self.options.fusion {
            if let Some(m) = self.unfused.as_ref().and_then(|c| c.borrow_mut().remove(&key)) {
                return Ok(m);
            }
        }
        let err = |message: String| EvalError::System { system: self.label.clone(), take: take.name.clone(), message };
        let id = format!("{}_{}", take.take.id.speaker, take.take.id.name);
        let style = style_index(self.generator.styles(), &id)
            .ok_or_else(|| err(format!("speaker {id} is not in the bundle's style table ({})", self.generator.styles().join(", "))))?;
        let keep_unfused = self.options.fusion && self.unfused.is_some();
        // BEAT labels every take's emotion (its speech id): a bundle with emotion styles gets
        // the take's, as it gets the take's speaker.
        let emotion = if self.generator.has_emotions() { take.take.id.emotion_class() } else { 0 };
        let opts = GenerateOptions { style, emotion, seed, keep_unfused, ..self.options.clone() };
        let g = self.generator.generate(&take.take.audio, &opts).map_err(|source| EvalError::SystemFailed {
            system: self.label.clone(),
            take: take.name.clone(),
            source: Box::new(source),
        })?;
        if let (Some(cache), Some((body, face))) = (&self.unfused, g.unfused) {
            cache.borrow_mut().insert(key, Motion { body, face });
        }
        Ok(Motion { body: g.body, face: g.face })
    }
}

/// The audio-sensitivity check: `inner` generates every take from *another* take's audio (the
/// next take of the same speaker, as the out-of-sync baseline pairs them, its audio repeated or
/// cut to this take's length) and is scored against this take's ground truth and onsets. A
/// model that follows the speech loses its sync scores (beat consistency, velocity CCA) here;
/// one that scores as well as with the right audio ignores the audio.
pub struct SwappedAudio<S> {
    pub inner: S,
    /// Take name → the audio it is generated from.
    donors: HashMap<String, Waveform>,
}

impl<S: System> SwappedAudio<S> {
    /// Pair every take of `takes` with the next take of its speaker; a speaker with one take
    /// has no donor (that take fails with a message naming it).
    pub fn new(inner: S, takes: &[EvalTake]) -> SwappedAudio<S> {
        let mut donors = HashMap::new();
        for (i, t) in takes.iter().enumerate() {
            if let Some(j) = crate::baselines::next_of_same_speaker(takes, i, EvalTake::speaker) {
                donors.insert(t.name.clone(), fitted(&takes[j].take.audio, &t.take.audio));
            }
        }
        SwappedAudio { inner, donors }
    }
}

/// `donor`'s samples repeated or cut to the length of `like`, resampled to its rate if needed
/// (nearest sample: the donor is only a different utterance, not a measurement).
fn fitted(donor: &Waveform, like: &Waveform) -> Waveform {
    let n = like.samples.len();
    let src = &donor.samples;
    let ratio = donor.sample_rate as f64 / like.sample_rate.max(1) as f64;
    let m = ((src.len() as f64 / ratio).floor() as usize).max(1);
    let samples = (0..n)
        .map(|i| {
            let j = ((i % m) as f64 * ratio) as usize;
            src.get(j).copied().unwrap_or(0.0)
        })
        .collect();
    Waveform::new(samples, like.sample_rate)
}

/// The label of `label`'s audio-swapped twin ([`SwappedAudio`]).
pub fn swapped_label(label: &str) -> String {
    format!("{label} (audio of another take)")
}

impl<S: System> System for SwappedAudio<S> {
    fn label(&self) -> String {
        swapped_label(&self.inner.label())
    }
    fn generate(&mut self, take: &EvalTake, seed: u64) -> Result<Motion, EvalError> {
        let Some(audio) = self.donors.get(&take.name) else {
            return Err(EvalError::System {
                system: self.label(),
                take: take.name.clone(),
                message: "its speaker has no other take in the split to take audio from".into(),
            });
        };
        let mut swapped = take.clone();
        swapped.take.audio = audio.clone();
        self.inner.generate(&swapped, seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_donor_is_repeated_or_cut_to_the_length_and_rate_of_the_take() {
        let donor = Waveform::new((0..10).map(|i| i as f32).collect(), 8_000);
        let longer = fitted(&donor, &Waveform::new(vec![0.0; 25], 8_000));
        assert_eq!(longer.samples[..12], [0., 1., 2., 3., 4., 5., 6., 7., 8., 9., 0., 1.]);
        assert_eq!(longer.samples.len(), 25);
        let shorter = fitted(&donor, &Waveform::new(vec![0.0; 4], 8_000));
        assert_eq!(shorter.samples, [0., 1., 2., 3.]);
        // the donor at twice the take's rate: every other sample
        let faster = fitted(&donor, &Waveform::new(vec![0.0; 6], 4_000));
        assert_eq!((faster.samples, faster.sample_rate), (vec![0., 2., 4., 6., 8., 0.], 4_000));
    }
}
