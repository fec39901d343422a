//! unigesture-generate: speech audio → full-body + face animation with a trained
//! UnifiedGesture-F bundle (SPEC §1, §6 sampling, §7 fusion, §9 outputs).
//!
//! # Pipeline ([`Generator::generate`])
//! ```text
//! Waveform (any rate; resampled to 16 kHz mono)
//!  ─► T = frames_for(duration, fps)                      fps = the bundle's (30)
//!  ─► per part: AudioFeatures::extract(wav, T), (x − μ)/σ with that part's audio stats
//!     (face: the bundle's fine-tuned encoder when it has one, see below)
//!  ─► face generator (forward_chunked, windows of 300 frames, 30 overlap)  → F̂ [1,T,51]
//!  ─► body diffusion, sample_long: chunks of N frames, chunk 0 seeded by the mean pose
//!     (zeros in normalised space), chunk i by chunk i−1's last N_seed frames, Transformer-XL
//!     memory carried, γ guidance (eq. 5), DDPM over all T steps or DDIM on K respaced steps
//!     (η = 0), noise from ChaCha8(seed)                                     → B̂ [1,T,D]
//!  ─► VQ-VAE fusion M̂ = D_vq(q(E_f F̂), q(E_b B̂)), split → (B, F)       (skipped by
//!     `fusion = false`: the paper's "− VQVAE" ablation uses B̂, F̂ directly; with
//!     `fused_face = false`, the bundle's choice where set, the output face is F̂ and M̂ gives
//!     the body)
//!  ─► denormalise with the bundle's motion stats; face weights clamped to [0, 1]
//!  ─► blinks and gaze sampled from the seed and the audio's pauses added to the face
//!     (`eyes`, unigesture_face::eyes; the streamed F̂ gets the same)
//!  ─► BodyMotion (6D → rotations, Gram-Schmidt) + FaceAnim, at the bundle's fps
//! ```
//! Everything runs without autodiff on the device the bundle was loaded on ([`Generator::load_on`];
//! the flex CPU backend by default), so dropout is inactive and the only randomness is the
//! diffusion noise and the eyes' process, both drawn on the host: the same bundle, audio, options, seed and device give
//! bit-identical output, and another device the same output up to its floating-point rounding.
//!
//! # Streaming ([`Generator::generate_streaming`])
//! The callback receives each run of body frames as soon as the diffusion sampler has made it
//! final (chunk order, contiguous, concatenating to `0..T`), denormalised, together with the face
//! generator's frames of the same range and the time since the call started. Streamed frames are
//! the diffusion / face-generator outputs B̂, F̂: the VQ-VAE fusion is a non-causal convolution
//! network over the whole sequence, so the fused result exists only at the end (it is what
//! [`Generated`] holds and the files contain). With `fusion = false` streamed frames equal the
//! final ones exactly.
//!
//! # Fine-tuned face encoder
//! A bundle whose face generator was trained with an encoder (`Bundle::face_encoder`) computes
//! the face features with that fine-tuned encoder, not a front end built from a spec: the
//! whole take goes through `unigesture_encoders::SpeechFeatures` (30-s windows with 3 s of
//! context, waveform normalised over the whole take when the checkpoint asks, a group norm's
//! statistics taken over the whole take), hidden state `layer`, aligned to the T frames. The
//! bundle's face statistics for it are the identity. The body keeps its own feature spec.
//!
//! # Other modules
//! - [`embedded`]: the demo bundle compiled into the binary ([`embedded::demo_bundle_dir`]).
//! - [`shard`]: `--shard i/n` list splitting.
//! - [`output`]: writing a [`Generated`] through `unigesture-export` with timings in the metadata,
//!   and the NDJSON frame stream of `--stream`.

#![forbid(unsafe_code)]

pub mod embedded;
pub mod live;
pub mod long;
pub mod output;
pub mod shard;

use std::path::PathBuf;
// web_time: std::time on native, the browser clock on wasm32 (where std::time::Instant panics).
use web_time::Instant;

use burn::prelude::*;
use burn::tensor::TensorData;
use long::{sample_long, LongSampleOptions};
use serde::Serialize;
use unigesture_audio::Waveform;
use unigesture_face::eyes::{eyes_for_audio, EyeChannels, EyeFrame};
use unigesture_face::FaceAnim;
use unigesture_features::AudioFeatures;
pub use unigesture_models::bundle::Bundle;
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::diffusion::GaussianDiffusion;
pub use unigesture_models::diffusion::{Sampler, Spacing};
use unigesture_models::face::style_code;
use unigesture_models::vqvae::split_motion;
use unigesture_motion::BodyMotion;

/// DDIM steps of a bundle that names none ([`Generator::default_ddim_steps`]).
pub const DEFAULT_DDIM_STEPS: usize = 50;

/// Sample rate every front end reads.
pub const SPEECH_RATE: u32 = 16_000;

/// Everything that can go wrong generating.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// The bundle cannot be used (missing part, unknown feature spec, inconsistent widths).
    #[error("model bundle {}: {problem}", dir.display())]
    Bundle { dir: PathBuf, problem: String },
    /// The bundle names an audio front end or encoder that cannot be built.
    #[error("model bundle {}: {what}: {source}", dir.display())]
    Encoder { dir: PathBuf, what: String, source: unigesture_encoders::EncoderError },
    /// A user option is invalid (style, emotion, steps, guidance, fps, trim range, shard).
    #[error("{0}")]
    Option(String),
    /// The audio cannot be animated (empty, too short, trimmed away).
    #[error("{what}: {problem}")]
    Audio { what: String, problem: String },
    /// A stage failed on valid input (feature extraction, a network, the motion conversion).
    #[error("{stage}: {source}")]
    Stage { stage: &'static str, source: Box<dyn std::error::Error + Send + Sync> },
    /// The metadata file just written does not parse back.
    #[error("metadata: {}: {source}", path.display())]
    Metadata { path: PathBuf, source: serde_json::Error },
    /// The consumer of live frames failed (`live::drive`'s `emit`, e.g. a sink).
    #[error("sending frames: {0}")]
    Emit(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error(transparent)]
    BundleLoad(#[from] unigesture_models::bundle::BundleError),
    #[error(transparent)]
    Export(#[from] unigesture_export::ExportError),
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
}

type Result<T> = std::result::Result<T, GenerateError>;

/// A stage's failure, keeping its error as the source (a message the stage composes itself
/// becomes a plain string error).
fn stage(stage: &'static str, e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> GenerateError {
    GenerateError::Stage { stage, source: e.into() }
}

/// Options of one generation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateOptions {
    /// Style (speaker) index into the bundle's style table.
    pub style: usize,
    /// Emotion class (BEAT's order, `unigesture_data::Emotion::index`; 0 = neutral) for the
    /// networks of a bundle trained with emotion styles ([`Generator::has_emotions`]); must be 0
    /// for any other bundle (which has no emotion to take).
    #[serde(skip_serializing_if = "is_zero_usize")]
    pub emotion: usize,
    /// Seed of the diffusion noise stream.
    pub seed: u64,
    /// DDPM (all T steps, the paper) or DDIM on K respaced steps.
    #[serde(serialize_with = "ser_sampler")]
    pub sampler: Sampler,
    /// Guidance scale γ of eq. 5 (1 = reference, one network call per step).
    pub guidance: f64,
    /// Audio guidance scale λ (0 = none; one more network call per step otherwise): needs a
    /// body trained with `audio_mask_prob > 0` (see `unigesture_models::diffusion::guidance`).
    #[serde(skip_serializing_if = "is_zero")]
    pub audio_guidance: f64,
    /// `false`: the "− VQVAE" ablation (F̂, B̂ are the output; no fusion network).
    pub fusion: bool,
    /// With `fusion`: the output face is the fusion's (`true`, the paper's M̂) or the face
    /// generator's F̂ (`false`: the fusion gives the body only). The bundle's choice is
    /// [`Generator::default_options`]'s (`BundleMeta::fused_face`).
    #[serde(skip_serializing_if = "is_true")]
    pub fused_face: bool,
    /// Blinks and gaze sampled from `seed` added to the output face
    /// ([`unigesture_face::eyes`]: no audio decides them, so the face generator's regression
    /// leaves the eyes still); `false`: the networks' face alone.
    pub eyes: bool,
    /// Face generator window and overlap, frames.
    pub face_chunk: usize,
    pub face_overlap: usize,
    /// With `fusion`: also return B̂, F̂ as they were before the fusion ([`Generated::unfused`]),
    /// so that one run gives both the fused output and the "− VQVAE" ablation's (the same
    /// diffusion noise, one sampling). Not part of the metadata.
    #[serde(skip)]
    pub keep_unfused: bool,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_zero_usize(v: &usize) -> bool {
    *v == 0
}

fn is_true(v: &bool) -> bool {
    *v
}

fn ser_sampler<S: serde::Serializer>(s: &Sampler, ser: S) -> std::result::Result<S::Ok, S::Error> {
    ser.serialize_str(&sampler_name(s))
}

/// `"ddpm"` or `"ddim-K"` (with `-trailing` for [`Spacing::Trailing`] and `-eta-E` when η ≠ 0).
pub fn sampler_name(s: &Sampler) -> String {
    match s {
        Sampler::Ddpm => "ddpm".into(),
        Sampler::Ddim { steps, eta, spacing } => {
            let spacing = match spacing {
                Spacing::Linspace => "",
                Spacing::Trailing => "-trailing",
            };
            if *eta == 0.0 {
                format!("ddim-{steps}{spacing}")
            } else {
                format!("ddim-{steps}{spacing}-eta-{eta}")
            }
        }
        Sampler::Distilled => "distilled".into(),
    }
}

impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            style: 0,
            emotion: 0,
            seed: 0,
            sampler: Sampler::ddim(DEFAULT_DDIM_STEPS, 0.0),
            guidance: 1.0,
            audio_guidance: 0.0,
            fusion: true,
            fused_face: true,
            eyes: true,
            face_chunk: 300,
            face_overlap: 30,
            keep_unfused: false,
        }
    }
}

/// Seconds per stage (wall clock), written into the metadata JSON.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timings {
    pub features_s: f64,
    pub face_s: f64,
    pub body_s: f64,
    pub fusion_s: f64,
    /// Filled in by [`output::write_result`].
    pub export_s: f64,
    /// From the start of generation to the first streamed chunk (features + face + chunk 0).
    pub first_chunk_s: f64,
    /// Generation total (without export).
    pub total_s: f64,
}

/// One run of final frames from [`Generator::generate_streaming`].
#[derive(Debug, Clone)]
pub struct StreamChunk {
    pub chunk: usize,
    pub n_chunks: usize,
    /// Frame range `start..end` in the output sequence (at the bundle's fps).
    pub start: usize,
    pub end: usize,
    /// Denormalised body features `(end − start) × D` (root xyz + 6D per joint), B̂.
    pub body: Vec<f32>,
    /// Denormalised, clamped face weights `(end − start) × 51`, F̂.
    pub face: Vec<f32>,
    /// Seconds since the generation call started.
    pub elapsed_s: f64,
}

/// A generated animation.
#[derive(Debug, Clone)]
pub struct Generated {
    pub body: BodyMotion,
    pub face: FaceAnim,
    /// Final denormalised body features, `frames × D`.
    pub body_features: Vec<f32>,
    pub frames: usize,
    pub fps: f64,
    pub n_chunks: usize,
    pub options: GenerateOptions,
    pub timings: Timings,
    /// The diffusion's B̂ and the face generator's F̂ of this run as motion, before the fusion:
    /// with `fusion` and `keep_unfused` (else `None`).
    pub unfused: Option<(BodyMotion, FaceAnim)>,
}

/// A body network of the bundle as the samplers run it.
pub(crate) enum BodyNet<'g> {
    Cpu(&'g CpuDenoiser),
    Burn(&'g unigesture_models::body::BodyDenoiser),
}

/// The inference pipeline around a loaded bundle (module docs).
pub struct Generator {
    bundle: Bundle,
    face_front: Box<dyn AudioFeatures>,
    /// `None`: the body uses the face's front end (same spec), features computed once.
    body_front: Option<Box<dyn AudioFeatures>>,
    diffusion: GaussianDiffusion,
    /// The body denoiser on the CPU engine, when the bundle lives on the flex device.
    cpu_body: Option<CpuDenoiser>,
    /// The distilled student on the CPU engine (same condition as `cpu_body`).
    cpu_distilled: Option<CpuDenoiser>,
    device: Device,
    /// Where the bundle came from (for the metadata), e.g. its folder or "embedded demo".
    pub label: String,
}

fn front(bundle: &Bundle, spec: &str, device: &Device) -> Result<Box<dyn AudioFeatures>> {
    unigesture_encoders::from_spec_on(spec, device).map_err(|source| GenerateError::Encoder {
        dir: bundle.dir.clone(),
        what: format!("audio features {spec:?}"),
        source,
    })
}

impl Generator {
    /// A generator for `bundle` (loaded on the flex CPU device).
    pub fn new(bundle: Bundle) -> Result<Self> {
        Self::new_on(bundle, &Device::flex())
    }

    /// A generator for `bundle`, loaded on `device` (`Bundle::load(dir, device)`); pretrained
    /// feature encoders named by the bundle run there too.
    pub fn new_on(bundle: Bundle, device: &Device) -> Result<Self> {
        let face_front: Box<dyn AudioFeatures> = match &bundle.face_encoder {
            None => front(&bundle, &bundle.face_audio.spec, device)?,
            Some(fe) => Box::new(
                unigesture_encoders::SpeechFeatures::new(
                    fe.encoder.clone(),
                    fe.layer,
                    unigesture_encoders::ChunkConfig::default(),
                    &bundle.face_audio.spec,
                )
                .map_err(|source| GenerateError::Encoder {
                    dir: bundle.dir.clone(),
                    what: "face encoder".into(),
                    source,
                })?,
            ),
        };
        let body_front =
            if bundle.body_audio.spec == bundle.face_audio.spec { None } else { Some(front(&bundle, &bundle.body_audio.spec, device)?) };
        for (part, f, want) in [
            ("face", &face_front, bundle.face_config.audio_dim),
            ("body", body_front.as_ref().unwrap_or(&face_front), bundle.body_config.audio_dim),
        ] {
            if f.dim() != want {
                return Err(GenerateError::Bundle {
                    dir: bundle.dir.clone(),
                    problem: format!("{part} audio features {:?} give {} values per frame, the network expects {want}", f.name(), f.dim()),
                });
            }
        }
        let diffusion = GaussianDiffusion::cosine(bundle.meta.diffusion_steps);
        let label = bundle.dir.display().to_string();
        // The CPU engine exists only when the bundle's weights are on the flex device.
        let cpu_body = CpuDenoiser::new(&bundle.body);
        let cpu_distilled = bundle.body_distilled.as_ref().and_then(|d| CpuDenoiser::new(&d.model));
        Ok(Self { bundle, face_front, body_front, diffusion, cpu_body, cpu_distilled, device: device.clone(), label })
    }

    /// Load the bundle folder `dir` and build a generator (flex CPU device).
    pub fn load(dir: &std::path::Path) -> Result<Self> {
        Self::load_on(dir, &Device::flex())
    }

    /// Load the bundle folder `dir` onto `device` and build a generator there.
    pub fn load_on(dir: &std::path::Path, device: &Device) -> Result<Self> {
        Self::new_on(Bundle::load(dir, device)?, device)
    }

    /// The device the networks run on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn bundle(&self) -> &Bundle {
        &self.bundle
    }

    pub fn fps(&self) -> f64 {
        self.bundle.meta.fps
    }

    /// The style table, index → `"{id}_{name}"`.
    pub fn styles(&self) -> &[String] {
        &self.bundle.meta.styles
    }

    /// A style given as an index (`"0"` … when no speaker has that id), a speaker id, a name, or
    /// `"{id}_{name}"`. Unknown styles are an error listing the table. Lookup order: the
    /// table's id/name/key ([`unigesture_models::bundle::style_index`]); then a plain index.
    pub fn resolve_style(&self, s: &str) -> Result<usize> {
        let styles = self.styles();
        if let Some(i) = unigesture_models::bundle::style_index(styles, s) {
            return Ok(i);
        }
        if let Ok(i) = s.trim().parse::<usize>() {
            if i < styles.len() {
                return Ok(i);
            }
        }
        Err(GenerateError::Option(format!(
            "unknown style {s:?}: this bundle's styles are {} (give an index 0..{}, a speaker id or a name)",
            styles.iter().enumerate().map(|(i, k)| format!("{i}={k}")).collect::<Vec<_>>().join(", "),
            styles.len().saturating_sub(1)
        )))
    }

    /// Whether a network of the bundle takes an emotion in its style code (trained with
    /// `train face|body --emotion-styles`): then [`GenerateOptions::emotion`] picks it.
    pub fn has_emotions(&self) -> bool {
        self.bundle.face_config.n_emotions > 0 || self.bundle.body_config.emotions() > 0
    }

    /// `--emotion`: BEAT's emotion name (`neutral`, `happiness`, `anger`, `sadness`, `contempt`,
    /// `surprise`, `fear`, `disgust`) or its class index, for a bundle with emotion styles
    /// ([`Self::has_emotions`]). For a bundle whose networks condition on the speaker only (the
    /// paper's one-hot s) any emotion is an error, never silently ignored.
    pub fn resolve_emotion(&self, emotion: &str) -> Result<usize> {
        if !self.has_emotions() {
            return Err(GenerateError::Option(format!(
                "--emotion {emotion:?}: this bundle has no emotion-conditioned style table (its styles are speakers only: {}); \
                 drop --emotion, or use a bundle trained with emotion styles (`train face|body --emotion-styles`)",
                self.styles().join(", ")
            )));
        }
        let key = emotion.trim().to_ascii_lowercase();
        let all = unigesture_data::Emotion::ALL;
        all.iter().find(|e| e.name() == key).map(|e| e.index()).or_else(|| key.parse::<usize>().ok().filter(|&i| i < all.len())).ok_or_else(
            || {
                GenerateError::Option(format!(
                    "unknown emotion {emotion:?}: the emotions are {}",
                    all.iter().map(|e| format!("{}={}", e.index(), e.name())).collect::<Vec<_>>().join(", ")
                ))
            },
        )
    }

    /// The style codes of the face generator and the body denoiser for `opts` (speaker, and the
    /// emotion for a network that takes one: `unigesture_models::face::style_code`).
    fn style_codes(&self, opts: &GenerateOptions) -> Result<(Tensor<2>, Tensor<2>)> {
        let (b, dev) = (&self.bundle, &self.device);
        let (s, e) = ([opts.style], [opts.emotion]);
        let (fc, bc) = (&b.face_config, &b.body_config);
        let face = style_code(&s, &e, fc.n_styles, fc.n_emotions, dev).map_err(|e| stage("face generator", e))?;
        let body = style_code(&s, &e, bc.n_styles, bc.emotions(), dev).map_err(|e| stage("body diffusion", e))?;
        Ok((face, body))
    }

    /// DDIM steps to run when none are asked for: the bundle's own choice
    /// ([`unigesture_models::bundle::BundleMeta::ddim_steps`]), else [`DEFAULT_DDIM_STEPS`].
    pub fn default_ddim_steps(&self) -> usize {
        self.bundle.meta.ddim_steps.unwrap_or(DEFAULT_DDIM_STEPS)
    }

    /// The audio guidance to sample with when none is asked for: the bundle's own choice
    /// ([`unigesture_models::bundle::BundleMeta::audio_guidance`]), else 0 (off).
    pub fn default_audio_guidance(&self) -> f64 {
        self.bundle.meta.audio_guidance.unwrap_or(0.0)
    }

    /// [`GenerateOptions::default`] with this bundle's own sampler, audio guidance and face
    /// output ([`Self::default_sampler`], [`Self::default_audio_guidance`], `fused_face`): what `generate` runs
    /// without options. (`GenerateOptions::default()` alone is DDIM-50 without audio guidance,
    /// whatever the bundle; a student that carries audio guidance refuses it.)
    pub fn default_options(&self) -> GenerateOptions {
        GenerateOptions {
            sampler: self.default_sampler(),
            audio_guidance: self.default_audio_guidance(),
            fused_face: self.bundle.meta.fused_face.unwrap_or(true),
            ..GenerateOptions::default()
        }
    }

    /// The sampler to run when the user names none: the bundle's distilled student when it has
    /// one (its few evaluations per chunk are what makes the bundle fast; the demo's fused output
    /// scores better than its DDIM-10, assets/demo/README.md), else DDIM on [`Self::default_ddim_steps`].
    pub fn default_sampler(&self) -> Sampler {
        if self.has_distilled() {
            Sampler::Distilled
        } else {
            Sampler::ddim(self.default_ddim_steps(), 0.0)
        }
    }

    /// Whether the bundle has a distilled body student ([`Sampler::Distilled`] runs it).
    pub fn has_distilled(&self) -> bool {
        self.bundle.body_distilled.is_some()
    }

    /// The audio guidance the bundle's distilled student carries in its samples
    /// ([`unigesture_models::bundle::DistillInfo::audio_guidance`]; 0 without a student or for one
    /// distilled from the plain teacher).
    pub fn distilled_audio_guidance(&self) -> f64 {
        self.bundle.body_distilled.as_ref().map_or(0.0, |d| d.info.audio_guidance)
    }

    /// The body network `sampler` runs at audio guidance `audio_guidance`, the scheduler choice
    /// and the audio guidance it runs with: [`Sampler::Distilled`] is the bundle's student with
    /// its `K`-step DDIM (η = 0), every other sampler the body denoiser; on the flex device their
    /// CPU engine. A student that carries audio guidance λ gives samples at that λ alone, run
    /// without guidance of its own; any other λ is refused.
    pub(crate) fn body_network(&self, sampler: Sampler, audio_guidance: f64) -> Result<(BodyNet<'_>, Sampler, f64)> {
        match sampler {
            Sampler::Distilled => {
                let d = self.bundle.body_distilled.as_ref().ok_or_else(|| GenerateError::Bundle {
                    dir: self.bundle.dir.clone(),
                    problem: "--sampler distilled: this bundle has no distilled body student (body_distilled/: \
                              `unigesture train distill`, then `train bundle --distilled RUN`)"
                        .into(),
                })?;
                let net = match &self.cpu_distilled {
                    Some(cpu) => BodyNet::Cpu(cpu),
                    None => BodyNet::Burn(&d.model),
                };
                let carried = d.info.audio_guidance;
                let own = if carried == 0.0 {
                    audio_guidance
                } else if carried == audio_guidance {
                    0.0
                } else {
                    return Err(GenerateError::Option(format!(
                        "--audio-guidance {audio_guidance}: this bundle's distilled student was trained on audio guidance {carried} \
                         (body_distilled/distill.json) and samples at that scale only; use --audio-guidance {carried}, \
                         or --sampler ddim for another scale"
                    )));
                };
                Ok((net, Sampler::distilled(d.steps, d.info.student_spacing), own))
            }
            s => Ok((
                match &self.cpu_body {
                    Some(cpu) => BodyNet::Cpu(cpu),
                    None => BodyNet::Burn(&self.bundle.body),
                },
                s,
                audio_guidance,
            )),
        }
    }

    fn check(&self, opts: &GenerateOptions) -> Result<()> {
        let (_, _, audio_guidance) = self.body_network(opts.sampler, opts.audio_guidance)?;
        let ns = self.styles().len();
        if opts.style >= ns {
            return Err(GenerateError::Option(format!("style {} out of range: this bundle has {ns} styles", opts.style)));
        }
        if opts.emotion != 0 && !self.has_emotions() {
            return Err(GenerateError::Option(format!(
                "emotion {} asked of a bundle without emotion styles (its networks condition on the speaker only)",
                opts.emotion
            )));
        }
        if opts.emotion >= unigesture_data::Emotion::ALL.len() {
            return Err(GenerateError::Option(format!(
                "emotion {} out of range: BEAT has {} emotions",
                opts.emotion,
                unigesture_data::Emotion::ALL.len()
            )));
        }
        if let Sampler::Ddim { steps, eta, .. } = opts.sampler {
            let t = self.diffusion.num_steps();
            if steps == 0 || steps > t {
                return Err(GenerateError::Option(format!("--steps {steps}: must be 1..={t} (the bundle's diffusion steps)")));
            }
            if !(eta >= 0.0 && eta.is_finite()) {
                return Err(GenerateError::Option(format!("DDIM eta {eta} must be ≥ 0")));
            }
        }
        if !opts.guidance.is_finite() {
            return Err(GenerateError::Option(format!("--guidance {} is not a finite number", opts.guidance)));
        }
        if !opts.audio_guidance.is_finite() {
            return Err(GenerateError::Option(format!("--audio-guidance {} is not a finite number", opts.audio_guidance)));
        }
        // (the sampler's own guidance: a student that carries it runs without; the student's
        // config is the body's)
        if audio_guidance != 0.0 && self.bundle.body_config.audio_drop() == 0.0 {
            return Err(GenerateError::Option(format!(
                "--audio-guidance {audio_guidance}: this bundle's body was trained without dropping the audio (audio_mask_prob 0), so it has no audio-free prediction to guide against"
            )));
        }
        if opts.face_overlap >= opts.face_chunk {
            return Err(GenerateError::Option("face window overlap must be smaller than the window".into()));
        }
        Ok(())
    }

    /// The VQ-VAE fusion alone on given motion (e.g. the ground truth: the fusion's ceiling,
    /// what its reconstruction loses): normalised with the bundle's statistics, fused,
    /// denormalised (the face clamped to 0..1), as in [`Self::generate`]'s step 4. `face` is
    /// taken in the bundle's channel order (by name; a missing shape is 0), `body` must have the
    /// bundle's joints, both `frames` long.
    pub fn fuse_motion(&self, body: &BodyMotion, face: &FaceAnim) -> Result<(BodyMotion, FaceAnim)> {
        let b = &self.bundle;
        let (bd, fd) = (b.body_config.pose_dim, b.face_config.out_dim);
        let frames = body.frames();
        let reordered;
        let face = if face.names == b.meta.face_names {
            face
        } else {
            reordered = face.with_names(&b.meta.face_names.iter().map(String::as_str).collect::<Vec<_>>());
            &reordered
        };
        let mut body_v = body.to_features();
        if body_v.len() != frames * bd || face.frames != frames || face.weights.len() != frames * fd {
            return Err(GenerateError::Option(format!(
                "fusion input: body {frames} frames × {} (the bundle's {bd}), face {} frames × {} (the bundle's {fd})",
                body_v.len() / frames.max(1),
                face.frames,
                face.weights.len() / face.frames.max(1)
            )));
        }
        let mut face_v = face.weights.clone();
        b.body_stats.normalise(&mut body_v).map_err(|e| stage("body", e))?;
        b.face_stats.normalise(&mut face_v).map_err(|e| stage("face", e))?;
        let dev = &self.device;
        let body_t = Tensor::<3>::from_data(TensorData::new(body_v, [1, frames, bd]), dev);
        let face_t = Tensor::<3>::from_data(TensorData::new(face_v, [1, frames, fd]), dev);
        let (body_t, face_t) = split_motion(b.vqvae.fuse(face_t, body_t), bd);
        let (mut body_v, mut face_v) = (to_vec(body_t)?, to_vec(face_t)?);
        b.body_stats.denormalise(&mut body_v).map_err(|e| stage("body", e))?;
        b.face_stats.denormalise(&mut face_v).map_err(|e| stage("face", e))?;
        clamp01(&mut face_v);
        let body = BodyMotion::from_features(&body_v, frames, (bd - 3) / 6, body.fps).map_err(|e| stage("body motion", e))?;
        Ok((body, FaceAnim { fps: face.fps, names: b.meta.face_names.clone(), weights: face_v, frames }))
    }

    /// [`Self::generate_streaming`] without a callback.
    pub fn generate(&self, wav: &Waveform, opts: &GenerateOptions) -> Result<Generated> {
        self.generate_streaming(wav, opts, |_| {})
    }

    /// Generate for `wav` (mono, any rate), calling `on_chunk` for every run of final frames
    /// (module docs, "Streaming").
    pub fn generate_streaming(&self, wav: &Waveform, opts: &GenerateOptions, mut on_chunk: impl FnMut(&StreamChunk)) -> Result<Generated> {
        self.check(opts)?;
        let t0 = Instant::now();
        let mut timings = Timings::default();
        let wav16;
        let wav = if wav.sample_rate == SPEECH_RATE {
            wav
        } else {
            wav16 = unigesture_audio::resample::resample(wav, SPEECH_RATE).map_err(|e| stage("resampling", e))?;
            &wav16
        };
        let fps = self.fps();
        let frames = unigesture_features::frames_for(wav.duration_s(), fps);
        if frames == 0 {
            return Err(GenerateError::Audio {
                what: "audio".into(),
                problem: format!("{:.3} s is shorter than one frame at {fps} fps", wav.duration_s()),
            });
        }
        let b = &self.bundle;
        let dev = &self.device;
        let (bd, fd) = (b.body_config.pose_dim, b.face_config.out_dim);

        // 1. features (normalised per part)
        let norm = |m: unigesture_features::FeatureMatrix, part: &unigesture_models::bundle::AudioPart, what| -> Result<Tensor<3>> {
            let mut data = m.data;
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(stage("audio features", format!("non-finite value at frame {}", i / m.dim.max(1))));
            }
            part.stats.normalise(&mut data).map_err(|e| stage(what, e))?;
            Ok(Tensor::<3>::from_data(TensorData::new(data, [1, m.frames, m.dim]), dev))
        };
        let face_m = self.face_front.extract(wav, frames).map_err(|e| stage("audio features", e))?;
        let body_m = match &self.body_front {
            None => face_m.clone(),
            Some(f) => f.extract(wav, frames).map_err(|e| stage("audio features", e))?,
        };
        let face_audio = norm(face_m, &b.face_audio, "face audio features")?;
        let body_audio = norm(body_m, &b.body_audio, "body audio features")?;
        timings.features_s = t0.elapsed().as_secs_f64();

        // 2. face generator
        let t1 = Instant::now();
        let (style_f, style_b) = self.style_codes(opts)?;
        b.face
            .check_inputs([1, frames, b.face_config.audio_dim], [1, b.face_config.style_width()])
            .map_err(|e| stage("face generator", e))?;
        let face_hat = b.face.forward_chunked(face_audio, style_f, opts.face_chunk, opts.face_overlap);
        let face_hat_host = to_vec(face_hat.clone())?;
        let mut face_stream = face_hat_host.clone();
        b.face_stats.denormalise(&mut face_stream).map_err(|e| stage("face", e))?;
        clamp01(&mut face_stream);
        let eyes = opts
            .eyes
            .then(|| (EyeChannels::new(&b.meta.face_names), eyes_for_audio(opts.seed, fps, &wav.samples, wav.sample_rate, frames)));
        if let Some((channels, frames)) = &eyes {
            add_eyes(channels, frames, &mut face_stream, fd);
        }
        timings.face_s = t1.elapsed().as_secs_f64();

        // 3. body diffusion, chunked
        let t2 = Instant::now();
        let seed = Tensor::<3>::zeros([1, b.body_config.n_seed, bd], dev); // normalised mean pose
        let (net, sampler, audio_guidance) = self.body_network(opts.sampler, opts.audio_guidance)?;
        let lopts = LongSampleOptions { sampler, gamma: opts.guidance, audio_guidance, seed: opts.seed };
        let mut n_chunks = 1;
        let mut first_chunk: Option<f64> = None;
        let mut stream_err: Option<GenerateError> = None;
        let on_run = |info: &long::ChunkInfo, run: Tensor<3>| {
            n_chunks = info.n_chunks;
            if stream_err.is_some() {
                return;
            }
            let n = run.dims()[1];
            let mut body = match to_vec(run) {
                Ok(v) => v,
                Err(e) => {
                    stream_err = Some(e);
                    return;
                }
            };
            if let Err(e) = b.body_stats.denormalise(&mut body) {
                stream_err = Some(stage("body", e));
                return;
            }
            let (start, end) = (info.start, info.start + n);
            let elapsed_s = t0.elapsed().as_secs_f64();
            first_chunk.get_or_insert(elapsed_s);
            let face = face_stream[start * fd..end * fd].to_vec();
            on_chunk(&StreamChunk { chunk: info.chunk, n_chunks: info.n_chunks, start, end, body, face, elapsed_s });
        };
        // The body network: the CPU engine on the flex device, burn's ops elsewhere.
        let body_hat = match net {
            BodyNet::Cpu(cpu) => sample_long(cpu, &self.diffusion, body_audio, style_b, seed, &lopts, on_run),
            BodyNet::Burn(model) => sample_long(model, &self.diffusion, body_audio, style_b, seed, &lopts, on_run),
        }
        .map_err(|e| stage("body diffusion", e))?;
        if let Some(e) = stream_err {
            return Err(e);
        }
        timings.body_s = t2.elapsed().as_secs_f64();
        timings.first_chunk_s = first_chunk.unwrap_or(timings.body_s);

        // 4. fusion (or the "− VQVAE" ablation)
        let t3 = Instant::now();
        let mut unfused = None;
        let (mut body_v, mut face_v) = if opts.fusion {
            if opts.keep_unfused {
                let mut body = to_vec(body_hat.clone())?;
                b.body_stats.denormalise(&mut body).map_err(|e| stage("body", e))?;
                let body = BodyMotion::from_features(&body, frames, (bd - 3) / 6, fps).map_err(|e| stage("body motion", e))?;
                let face = FaceAnim { fps, names: b.meta.face_names.clone(), weights: face_stream.clone(), frames };
                unfused = Some((body, face));
            }
            let m = b.vqvae.fuse(face_hat, body_hat);
            let (body, face) = split_motion(m, bd);
            (to_vec(body)?, if opts.fused_face { to_vec(face)? } else { face_hat_host })
        } else {
            (to_vec(body_hat)?, face_hat_host)
        };
        b.body_stats.denormalise(&mut body_v).map_err(|e| stage("body", e))?;
        b.face_stats.denormalise(&mut face_v).map_err(|e| stage("face", e))?;
        clamp01(&mut face_v);
        if let Some((channels, frames)) = &eyes {
            add_eyes(channels, frames, &mut face_v, fd);
        }
        timings.fusion_s = t3.elapsed().as_secs_f64();

        if body_v.len() != frames * bd || face_v.len() != frames * fd {
            return Err(stage("fusion", format!("output has {} / {} values, expected {frames} frames", body_v.len(), face_v.len())));
        }
        let joints = (bd - 3) / 6;
        let body = BodyMotion::from_features(&body_v, frames, joints, fps).map_err(|e| stage("body motion", e))?;
        let face = FaceAnim { fps, names: b.meta.face_names.clone(), weights: face_v, frames };
        timings.total_s = t0.elapsed().as_secs_f64();
        Ok(Generated { body, face, body_features: body_v, frames, fps, n_chunks, options: opts.clone(), timings, unfused })
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().map_err(|e| stage("tensor to host", e))
}

/// `eyes[k]` onto frame `k` of `face` (`width` weights a frame).
fn add_eyes(channels: &EyeChannels, eyes: &[EyeFrame], face: &mut [f32], width: usize) {
    for (e, frame) in eyes.iter().zip(face.chunks_exact_mut(width)) {
        channels.apply(e, frame);
    }
}

fn clamp01(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
}

/// Keep `start..end` seconds of `wav` (`end = None`: to the end). Errors name the range.
pub fn trim(wav: &Waveform, start: Option<f64>, end: Option<f64>) -> Result<Waveform> {
    let dur = wav.duration_s();
    let s = start.unwrap_or(0.0);
    let e = end.unwrap_or(dur);
    if !(s >= 0.0 && s.is_finite() && e.is_finite()) {
        return Err(GenerateError::Option(format!("--start {s} / --end {e}: must be finite, start ≥ 0")));
    }
    if s >= dur {
        return Err(GenerateError::Option(format!("--start {s} s is past the end of the audio ({dur:.3} s)")));
    }
    if e <= s {
        return Err(GenerateError::Option(format!("--end {e} s must be after --start {s} s")));
    }
    let rate = wav.sample_rate as f64;
    let a = ((s * rate).round() as usize).min(wav.samples.len());
    let b = ((e.min(dur) * rate).round() as usize).min(wav.samples.len());
    Ok(Waveform::new(wav.samples[a..b].to_vec(), wav.sample_rate))
}

/// A bundle with freshly initialised (random) networks of the given configurations, identity
/// statistics, `n_styles` styles named `"{i}_style{i}"` and the ARKit face names: for speed
/// benchmarks and shape tests, never for results. Audio widths come from `spec`'s front end.
/// The networks are on the flex CPU device ([`random_bundle_on`] takes one).
pub fn random_bundle(
    spec: &str,
    face: unigesture_models::face::FaceGeneratorConfig,
    body: unigesture_models::body::BodyDenoiserConfig,
    vqvae: unigesture_models::vqvae::VqVaeConfig,
    n_styles: usize,
    diffusion_steps: usize,
) -> Result<Bundle> {
    random_bundle_on(spec, face, body, vqvae, n_styles, diffusion_steps, &Device::flex())
}

/// [`random_bundle`] with the networks initialised on `dev`.
pub fn random_bundle_on(
    spec: &str,
    mut face: unigesture_models::face::FaceGeneratorConfig,
    body: unigesture_models::body::BodyDenoiserConfig,
    vqvae: unigesture_models::vqvae::VqVaeConfig,
    n_styles: usize,
    diffusion_steps: usize,
    dev: &Device,
) -> Result<Bundle> {
    use unigesture_models::bundle::{AudioPart, BundleMeta, PartInfo, BUNDLE_VERSION};
    use unigesture_models::stats::NormStats;
    let dir = PathBuf::from(format!("random:{spec}"));
    let fe = unigesture_encoders::from_spec_on(spec, dev).map_err(|source| GenerateError::Encoder {
        dir: dir.clone(),
        what: format!("audio features {spec:?}"),
        source,
    })?;
    let a = fe.dim();
    face.audio_dim = a;
    face.n_styles = n_styles;
    let body = body.with_audio_dim(a).with_n_styles(n_styles);
    let dims = unigesture_models::bundle::Dims { body: body.pose_dim, face: face.out_dim, audio: a };
    let part = || PartInfo { audio_features: spec.to_string(), dims };
    let meta = BundleMeta {
        version: BUNDLE_VERSION,
        fps: 30.0,
        styles: (0..n_styles).map(|i| format!("{i}_style{i}")).collect(),
        face_names: unigesture_face::ARKIT_51.iter().map(|s| s.to_string()).collect(),
        face: part(),
        body: part(),
        vqvae: part(),
        fgd: None,
        diffusion_steps,
        ddim_steps: None,
        audio_guidance: None,
        fused_face: None,
        face_encoder: None,
    };
    Ok(Bundle {
        dir,
        meta,
        body_stats: NormStats::identity(body.pose_dim),
        face_stats: NormStats::identity(face.out_dim),
        face: face.init(dev),
        face_config: face.clone(),
        face_audio: AudioPart { spec: spec.to_string(), stats: NormStats::identity(a) },
        face_encoder: None,
        body: body.init(dev),
        body_config: body.clone(),
        body_audio: AudioPart { spec: spec.to_string(), stats: NormStats::identity(a) },
        body_distilled: None,
        vqvae: vqvae.init(dev),
        vqvae_config: vqvae,
        fgd: None,
    })
}
