//! The model bundle: every trained network of UnifiedGesture-F in one folder, loaded by
//! generation and evaluation with one path ([`Bundle::load`]). The inference side owns the
//! format; training writes it (`unigesture_train::bundle::assemble`).
//!
//! ```text
//! BUNDLE/bundle.json          BundleMeta: fps, style table, face names, per part: feature spec + dims
//! BUNDLE/stats/body.json      body NormStats  ┐ train split, shared by the parts
//! BUNDLE/stats/face.json      face NormStats  ┘
//! BUNDLE/face/   config.json model.safetensors audio_stats.json   face generator + its features' stats
//! BUNDLE/face/encoder/  config.json preprocessor_config.json model.safetensors   (optional)
//!                                                                  its fine-tuned speech encoder
//! BUNDLE/body/   config.json model.safetensors audio_stats.json   body denoiser
//! BUNDLE/body_distilled/  config.json model.safetensors distill.json body_stats.json audio_stats.json
//!                                                                  few-step student (optional)
//! BUNDLE/vqvae/  config.json model.safetensors                    VQ-VAE fusion
//! BUNDLE/fgd/    config.json model.safetensors positions.json     FGD autoencoder (optional)
//! ```
//! The face and body parts may use different audio features (the paper: wav2vec 2.0 for the
//! face, WavLM for the body): each part records its own spec and statistics. Parts must come
//! from the same data: same fps, style table and motion statistics — the training crate's
//! `assemble` refuses anything else, naming the runs that disagree. `bundle.json` is written last, so a folder with
//! `bundle.json` is complete.
//!
//! A face run trained with an encoder (`encoder.json` in the run) brings its
//! fine-tuned encoder: `bundle.json` then has `face_encoder` (family, layer, the pretrained
//! spec it started from), the face part's `audio_features` is `"{family}:face/encoder[@L]"`
//! (relative to the bundle), its statistics are the identity (the encoder's outputs feed the
//! generator unscaled), and [`Bundle::load`] loads the encoder into [`Bundle::face_encoder`];
//! generation computes the face features with it, whole takes through the chunked
//! `SpeechFeatures` path. The body keeps its own feature spec. Without `face_encoder` a bundle
//! loads exactly as before.
//!
//! `body_distilled/` (optional) holds a distilled student of the body denoiser
//! (`unigesture train distill`): the same network config, trained so that its `K`-step
//! deterministic DDIM sample matches the body's `N`-step one; `distill.json` ([`DistillInfo`])
//! records `K` (`student_steps`), where they lie (`student_spacing`), `N`, the teacher run and
//! the audio guidance its target was sampled at (`audio_guidance`; a student with one must sit in
//! a bundle whose default `audio_guidance` is the same, so that the default sampler guides it
//! neither twice nor not at all), `body_stats.json` / `audio_stats.json` the statistics it was
//! trained with. A bundle with a student samples with it by default (`Generator::default_sampler` in unigesture-generate).
//! [`Bundle::load`] loads it into [`Bundle::body_distilled`]
//! when the folder exists and refuses a student whose config or statistics differ from the
//! body's; without the folder a bundle loads exactly as before.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::body::{BodyDenoiser, BodyDenoiserConfig};
use crate::diffusion::Spacing;
use crate::face::{FaceGenerator, FaceGeneratorConfig};
use crate::fgd::{FgdAutoencoder, FgdConfig};
use crate::stats::NormStats;
use crate::vqvae::{VqVae, VqVaeConfig};

/// Errors of loading a bundle; each names the file or part folder and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// `bundle.json` that does not parse.
    #[error("{path}: {source}")]
    Parse { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
    /// A part that is missing, does not load, or does not fit the rest of the bundle.
    #[error("bundle {path}: {reason}")]
    Part { path: PathBuf, reason: String },
    /// A network of the bundle that does not load.
    #[error("bundle part {path}: {source}")]
    Checkpoint { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
}

impl BundleError {
    fn part(path: &Path, reason: impl ToString) -> Self {
        Self::Part { path: path.to_path_buf(), reason: reason.to_string() }
    }
    fn checkpoint(path: &Path, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Checkpoint { path: path.to_path_buf(), source: Box::new(source) }
    }
}

pub type Result<T, E = BundleError> = std::result::Result<T, E>;

/// Feature widths of the data a part was trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    pub body: usize,
    pub face: usize,
    pub audio: usize,
}

/// What a run folder (`RUN/encoder.json`) and a bundle (`bundle.json`'s `face_encoder`) record
/// about the fine-tuned encoder stored next to the face generator (folder `encoder/`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaceEncoderInfo {
    /// `wav2vec2`, `hubert` or `wavlm`.
    pub family: String,
    /// Hidden state of the saved encoder fed to the generator; `None`: `last_hidden_state`.
    pub layer: Option<usize>,
    /// The pretrained spec the fine-tuning started from.
    pub pretrained: String,
    pub freeze_feature_encoder: bool,
}

/// What a distilled run (`RUN/distill.json`) and the bundle's `body_distilled/distill.json`
/// record about the student.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistillInfo {
    /// `K`: DDIM steps (η = 0) the student was trained to sample with.
    pub student_steps: usize,
    /// Where those `K` steps lie on `0 … T−1` (absent in students made before it was recorded:
    /// [`Spacing::Linspace`], what they were trained with).
    #[serde(default)]
    pub student_spacing: Spacing,
    /// `N`: DDIM steps (η = 0) of the teacher's target.
    pub teacher_steps: usize,
    /// The teacher's run folder.
    pub teacher: PathBuf,
    /// λ: the audio guidance the teacher's target was sampled at (`teacher_audio_guidance`;
    /// absent in students made before it: 0). A student with λ > 0 carries that guidance in its
    /// plain samples; it is sampled at that λ only, without guidance of its own.
    #[serde(default)]
    pub audio_guidance: f64,
}

/// The distilled student's folder in a bundle.
pub const DISTILLED_DIR: &str = "body_distilled";
/// [`DistillInfo`]'s file in a distilled run and in [`DISTILLED_DIR`].
pub const DISTILL_INFO: &str = "distill.json";

/// The bundle's distilled body student.
#[derive(Debug, Clone)]
pub struct DistilledPart {
    pub model: BodyDenoiser,
    /// `K`, the DDIM steps (η = 0) it samples with.
    pub steps: usize,
    pub info: DistillInfo,
}

/// The fine-tuned encoder's folder inside a face run / the bundle's `face/`.
pub const ENCODER_DIR: &str = "encoder";
/// The FGD encoder's input statistics inside its part folder.
pub const FGD_POSITIONS: &str = "positions.json";

pub const BUNDLE_VERSION: u32 = 1;
pub const BUNDLE_FILE: &str = "bundle.json";

/// What one part was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartInfo {
    pub audio_features: String,
    pub dims: Dims,
}

/// `bundle.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleMeta {
    pub version: u32,
    pub fps: f64,
    /// Style table: index -> speaker key `"{id}_{name}"`.
    pub styles: Vec<String>,
    pub face_names: Vec<String>,
    pub face: PartInfo,
    pub body: PartInfo,
    pub vqvae: PartInfo,
    #[serde(default)]
    pub fgd: Option<PartInfo>,
    /// Diffusion steps T the body denoiser was trained with.
    pub diffusion_steps: usize,
    /// DDIM steps that `generate`, `demo` and `live` run for DDIM without `--steps` (by default
    /// when the bundle has no distilled student; `train bundle --ddim-steps`, chosen by measuring
    /// this bundle); `None`: 50.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ddim_steps: Option<usize>,
    /// Audio guidance scale λ that `generate`, `demo` and `live` sample with when no
    /// `--audio-guidance` is given (`train bundle --audio-guidance`, chosen by measuring this
    /// bundle; needs a body trained with `audio_mask_prob > 0`); `None`: 0 (off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audio_guidance: Option<f64>,
    /// Whether the output face is the VQ-VAE's (`None` or `true`: the paper's M̂) or the face
    /// generator's F̂ (`false`: the fusion reads F̂ and B̂ and gives the body; `train bundle
    /// --face-from-generator`, chosen by measuring this bundle: a fusion whose face
    /// reconstruction is coarser than the face generator's own output only loses face detail).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fused_face: Option<bool>,
    /// The face part's fine-tuned encoder (in `face/encoder/`), if it was trained with one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub face_encoder: Option<FaceEncoderInfo>,
}

/// A part's audio front end: the spec to build it with and the statistics to normalise with.
#[derive(Debug, Clone)]
pub struct AudioPart {
    pub spec: String,
    pub stats: NormStats,
}

/// The face part's fine-tuned speech encoder and the hidden state the generator reads.
#[derive(Debug, Clone)]
pub struct FaceEncoderPart {
    pub encoder: unigesture_encoders::SpeechEncoder,
    pub layer: Option<usize>,
}

/// The FGD encoder and the statistics of its input.
#[derive(Debug, Clone)]
pub struct FgdPart {
    pub model: FgdAutoencoder,
    pub config: FgdConfig,
    pub stats: NormStats,
}

/// A loaded bundle (networks on the device given to [`Bundle::load`]).
#[derive(Debug, Clone)]
pub struct Bundle {
    pub dir: PathBuf,
    pub meta: BundleMeta,
    pub body_stats: NormStats,
    pub face_stats: NormStats,
    pub face: FaceGenerator,
    pub face_config: FaceGeneratorConfig,
    /// `spec`: for a fine-tuned encoder, `"{family}:{BUNDLE}/face/encoder[@L]"` (absolute).
    pub face_audio: AudioPart,
    /// The fine-tuned face encoder, if the bundle has one (module docs).
    pub face_encoder: Option<FaceEncoderPart>,
    pub body: BodyDenoiser,
    pub body_config: BodyDenoiserConfig,
    pub body_audio: AudioPart,
    /// The few-step student of the body denoiser, if the bundle has one (module docs).
    pub body_distilled: Option<DistilledPart>,
    pub vqvae: VqVae,
    pub vqvae_config: VqVaeConfig,
    pub fgd: Option<FgdPart>,
}

fn stats(path: &Path) -> Result<NormStats> {
    NormStats::load(path).map_err(|e| BundleError::checkpoint(path, e))
}

fn check_dim(dir: &Path, what: &str, model: usize, data: usize) -> Result<()> {
    if model != data {
        return Err(BundleError::part(dir, format!("{what}: the network has {model}, the bundle's data {data}")));
    }
    Ok(())
}

impl Bundle {
    /// Load the bundle at `dir`; every part is checked against `bundle.json`.
    pub fn load(dir: &Path, device: &Device) -> Result<Bundle> {
        // Networks are initialised (drawing random weights) before their weights are loaded.
        let _guard = crate::backend_rng_lock();
        let mp = dir.join(BUNDLE_FILE);
        if !unigesture_io::is_file(&mp) {
            return Err(BundleError::part(dir, "no bundle.json: not a model bundle (see `unigesture train bundle`)"));
        }
        let meta: BundleMeta = crate::strict::from_json(&unigesture_io::read_to_string(&mp)?)
            .map_err(|source| BundleError::Parse { path: mp.clone(), source: source.into() })?;
        if meta.version != BUNDLE_VERSION {
            return Err(BundleError::part(dir, format!("bundle version {} (this build reads {BUNDLE_VERSION})", meta.version)));
        }
        if let Some(k) = meta.ddim_steps.filter(|&k| k == 0 || k > meta.diffusion_steps) {
            return Err(BundleError::part(&mp, format!("ddim_steps {k} must be 1..={} (diffusion_steps)", meta.diffusion_steps)));
        }
        if let Some(l) = meta.audio_guidance.filter(|l| !l.is_finite()) {
            return Err(BundleError::part(&mp, format!("audio_guidance {l} is not a finite number")));
        }
        let body_stats = stats(&dir.join("stats/body.json"))?;
        let face_stats = stats(&dir.join("stats/face.json"))?;
        check_dim(dir, "body statistics width", body_stats.dim(), meta.body.dims.body)?;
        check_dim(dir, "face statistics width", face_stats.dim(), meta.face.dims.face)?;
        let ns = meta.styles.len();

        let fdir = dir.join("face");
        let (face, face_config) = FaceGenerator::load(&fdir, device).map_err(|e| BundleError::checkpoint(&fdir, e))?;
        check_dim(&fdir, "face generator audio features", face_config.audio_dim, meta.face.dims.audio)?;
        check_dim(&fdir, "face generator outputs", face_config.out_dim, meta.face.dims.face)?;
        check_dim(&fdir, "face generator styles", face_config.n_styles, ns)?;
        let mut face_audio = AudioPart { spec: meta.face.audio_features.clone(), stats: stats(&fdir.join("audio_stats.json"))? };
        check_dim(&fdir, "face audio statistics width", face_audio.stats.dim(), meta.face.dims.audio)?;
        let face_encoder = match &meta.face_encoder {
            None => None,
            Some(info) => {
                let edir = fdir.join(ENCODER_DIR);
                let family = unigesture_encoders::Family::from_name(&info.family).ok_or_else(|| {
                    BundleError::part(&mp, format!("face_encoder.family {:?} (expected wav2vec2, hubert or wavlm)", info.family))
                })?;
                let encoder =
                    unigesture_encoders::SpeechEncoder::load(&edir, family, device).map_err(|e| BundleError::checkpoint(&edir, e))?;
                check_dim(&edir, "face encoder width (hidden_size)", encoder.config.hidden_size, face_config.audio_dim)?;
                if let Some(l) = info.layer.filter(|&l| l > encoder.num_layers()) {
                    return Err(BundleError::part(
                        &mp,
                        format!("face_encoder.layer {l}: the encoder has hidden states 0..={}", encoder.num_layers()),
                    ));
                }
                face_audio.spec = encoder_spec(&info.family, &edir, info.layer);
                Some(FaceEncoderPart { encoder, layer: info.layer })
            }
        };

        let bdir = dir.join("body");
        let body = BodyDenoiser::load(&bdir, device).map_err(|e| BundleError::checkpoint(&bdir, e))?;
        let body_config = body.config().clone();
        check_dim(&bdir, "body denoiser pose width", body_config.pose_dim, meta.body.dims.body)?;
        check_dim(&bdir, "body denoiser audio features", body_config.audio_dim, meta.body.dims.audio)?;
        check_dim(&bdir, "body denoiser styles", body_config.n_styles, ns)?;
        let body_audio = AudioPart { spec: meta.body.audio_features.clone(), stats: stats(&bdir.join("audio_stats.json"))? };
        check_dim(&bdir, "body audio statistics width", body_audio.stats.dim(), meta.body.dims.audio)?;

        let ddir = dir.join(DISTILLED_DIR);
        // Present on disk, or mounted in memory (the embedded bundle, where only files are seen).
        let body_distilled = if ddir.is_dir() || unigesture_io::is_file(&ddir.join(DISTILL_INFO)) {
            Some(load_distilled(&ddir, device, &body_config, &body_stats, &body_audio.stats, meta.diffusion_steps)?)
        } else {
            None
        };
        // A student that carries audio guidance is the default sampler at that guidance only.
        if let Some(d) = body_distilled.as_ref().filter(|d| d.info.audio_guidance != 0.0) {
            let default = meta.audio_guidance.unwrap_or(0.0);
            if default != d.info.audio_guidance {
                return Err(BundleError::part(
                    &mp,
                    format!(
                        "audio_guidance {default} but the distilled student carries audio guidance {} ({}): assemble it with `train bundle --audio-guidance {}`",
                        d.info.audio_guidance,
                        ddir.join(DISTILL_INFO).display(),
                        d.info.audio_guidance
                    ),
                ));
            }
        }
        // A default audio guidance needs a body that learnt the audio-free prediction (a student's
        // config is the body's: load_distilled refuses any other).
        if let Some(l) = meta.audio_guidance.filter(|&l| l != 0.0 && body_config.audio_drop() == 0.0) {
            return Err(BundleError::part(
                &mp,
                format!("audio_guidance {l} but `{}` was trained without dropping the audio (audio_mask_prob 0)", bdir.display()),
            ));
        }

        let vdir = dir.join("vqvae");
        let (vqvae, vqvae_config) = VqVae::load(&vdir, device).map_err(|e| BundleError::checkpoint(&vdir, e))?;
        check_dim(&vdir, "VQ-VAE body width", vqvae_config.body_dim, meta.body.dims.body)?;
        check_dim(&vdir, "VQ-VAE face width", vqvae_config.face_dim, meta.face.dims.face)?;

        let fgd = match &meta.fgd {
            None => None,
            Some(_) => {
                let gdir = dir.join("fgd");
                let (model, config) = FgdAutoencoder::load(&gdir, device).map_err(|e| BundleError::checkpoint(&gdir, e))?;
                let s = stats(&gdir.join(FGD_POSITIONS))?;
                check_dim(&gdir, "FGD input statistics width", s.dim(), config.input_dim())?;
                Some(FgdPart { model, config, stats: s })
            }
        };
        Ok(Bundle {
            dir: dir.to_path_buf(),
            meta,
            body_stats,
            face_stats,
            face,
            face_config,
            face_audio,
            face_encoder,
            body,
            body_config,
            body_audio,
            body_distilled,
            vqvae,
            vqvae_config,
            fgd,
        })
    }

    /// The style index of a speaker given as `"2_scott"`, `"scott"` or `"2"`.
    pub fn style_index(&self, speaker: &str) -> Option<usize> {
        style_index(&self.meta.styles, speaker)
    }
}

/// The student in `ddir`, checked against the body part: same network config, same motion and
/// audio statistics, `1 ≤ K ≤ T`.
fn load_distilled(
    ddir: &Path,
    device: &Device,
    body_config: &BodyDenoiserConfig,
    body_stats: &NormStats,
    audio_stats: &NormStats,
    diffusion_steps: usize,
) -> Result<DistilledPart> {
    let ip = ddir.join(DISTILL_INFO);
    let info: DistillInfo = crate::strict::from_json(&unigesture_io::read_to_string(&ip)?)
        .map_err(|source| BundleError::Parse { path: ip.clone(), source: source.into() })?;
    if info.student_steps == 0 || info.student_steps > diffusion_steps {
        return Err(BundleError::part(&ip, format!("student_steps {} must be 1..={diffusion_steps}", info.student_steps)));
    }
    if !(info.audio_guidance >= 0.0 && info.audio_guidance.is_finite()) {
        return Err(BundleError::part(&ip, format!("audio_guidance {} must be a finite number ≥ 0", info.audio_guidance)));
    }
    let model = BodyDenoiser::load(ddir, device).map_err(|e| BundleError::checkpoint(ddir, e))?;
    if model.config() != body_config {
        return Err(BundleError::part(
            ddir,
            "the distilled student's network config differs from body/'s: it is not a student of this body",
        ));
    }
    if &stats(&ddir.join("body_stats.json"))? != body_stats {
        return Err(BundleError::part(ddir, "the distilled student's motion statistics differ from the bundle's: trained on other data"));
    }
    if &stats(&ddir.join("audio_stats.json"))? != audio_stats {
        return Err(BundleError::part(ddir, "the distilled student's audio statistics differ from body/'s: trained on other data"));
    }
    Ok(DistilledPart { model, steps: info.student_steps, info })
}

/// The spec string naming an encoder folder (`{family}:{dir}[@{layer}]`).
pub fn encoder_spec(family: &str, dir: &Path, layer: Option<usize>) -> String {
    format!("{family}:{}{}", dir.display(), layer.map(|l| format!("@{l}")).unwrap_or_default())
}

/// The style index of `speaker` (`"2_scott"`, `"scott"` or `"2"`) in a style table.
pub fn style_index(styles: &[String], speaker: &str) -> Option<usize> {
    let s = speaker.trim().to_ascii_lowercase();
    styles.iter().position(|k| {
        let k = k.to_ascii_lowercase();
        let (id, name) = k.split_once('_').unwrap_or((&k, ""));
        k == s || id == s || name == s
    })
}
