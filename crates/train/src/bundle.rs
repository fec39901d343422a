//! The model bundle: every trained network of UnifiedGesture-F in one folder, loaded by
//! generation and evaluation with one path ([`Bundle::load`]).
//!
//! ```text
//! BUNDLE/bundle.json          BundleMeta: fps, style table, face names, per part: feature spec + dims
//! BUNDLE/stats/body.json      body NormStats  ┐ train split, shared by the parts
//! BUNDLE/stats/face.json      face NormStats  ┘
//! BUNDLE/face/   config.json model.safetensors audio_stats.json   face generator + its features' stats
//! BUNDLE/face/encoder/  config.json preprocessor_config.json model.safetensors   (optional)
//!                                                                  its fine-tuned speech encoder
//! BUNDLE/body/   model.safetensors model.json audio_stats.json    body denoiser (+ diffusion.json: T)
//! BUNDLE/vqvae/  config.json model.safetensors                    VQ-VAE fusion
//! BUNDLE/fgd/    config.json model.safetensors positions.json     FGD autoencoder (optional)
//! ```
//! The face and body parts may use different audio features (the paper: wav2vec 2.0 for the
//! face, WavLM for the body): each part records its own spec and statistics. Parts must come
//! from the same data: same fps, style table and motion statistics — [`assemble`] refuses
//! anything else, naming the runs that disagree. `bundle.json` is written last, so a folder with
//! `bundle.json` is complete.
//!
//! A face run trained with an encoder (`tasks::face`, `encoder.json` in the run) brings its
//! fine-tuned encoder: `bundle.json` then has `face_encoder` (family, layer, the pretrained
//! spec it started from), the face part's `audio_features` is `"{family}:face/encoder[@L]"`
//! (relative to the bundle), its statistics are the identity (the encoder's outputs feed the
//! generator unscaled), and [`Bundle::load`] loads the encoder into [`Bundle::face_encoder`];
//! generation computes the face features with it, whole takes through the chunked
//! `SpeechFeatures` path. The body keeps its own feature spec. Without `face_encoder` a bundle
//! loads exactly as before.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};
use unigesture_models::body::{BodyDenoiser, BodyDenoiserConfig};
use unigesture_models::face::{FaceGenerator, FaceGeneratorConfig};
use unigesture_models::fgd::{FgdAutoencoder, FgdConfig};
use unigesture_models::stats::NormStats;
use unigesture_models::vqvae::{VqVae, VqVaeConfig};

use crate::cache::Dims;
use crate::error::{Result, TrainError};
use crate::run::DataInfo;
use crate::tasks::face::encoder::FaceEncoderInfo;
use crate::tasks::face::{ENCODER_DIR, ENCODER_INFO};
use crate::tasks::fgd::POSITION_STATS;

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
    pub vqvae: VqVae,
    pub vqvae_config: VqVaeConfig,
    pub fgd: Option<FgdPart>,
}

fn stats(path: &Path) -> Result<NormStats> {
    NormStats::load(path).map_err(|e| TrainError::bundle(path, e))
}

fn check_dim(dir: &Path, what: &str, model: usize, data: usize) -> Result<()> {
    if model != data {
        return Err(TrainError::bundle(dir, format!("{what}: the network has {model}, the bundle's data {data}")));
    }
    Ok(())
}

impl Bundle {
    /// Load the bundle at `dir`; every part is checked against `bundle.json`.
    pub fn load(dir: &Path, device: &Device) -> Result<Bundle> {
        // Networks are initialised (drawing random weights) before their weights are loaded.
        let _guard = crate::trainer::backend_rng_lock();
        let mp = dir.join(BUNDLE_FILE);
        if !mp.is_file() {
            return Err(TrainError::bundle(dir, "no bundle.json: not a model bundle (see `unigesture train bundle`)"));
        }
        let meta: BundleMeta = serde_json::from_slice(&unigesture_io::read(&mp)?).map_err(|e| TrainError::parse(&mp, e))?;
        if meta.version != BUNDLE_VERSION {
            return Err(TrainError::bundle(dir, format!("bundle version {} (this build reads {BUNDLE_VERSION})", meta.version)));
        }
        let body_stats = stats(&dir.join("stats/body.json"))?;
        let face_stats = stats(&dir.join("stats/face.json"))?;
        check_dim(dir, "body statistics width", body_stats.dim(), meta.body.dims.body)?;
        check_dim(dir, "face statistics width", face_stats.dim(), meta.face.dims.face)?;
        let ns = meta.styles.len();

        let fdir = dir.join("face");
        let (face, face_config) = FaceGenerator::load(&fdir, device).map_err(|e| TrainError::bundle(&fdir, e))?;
        check_dim(&fdir, "face generator audio features", face_config.audio_dim, meta.face.dims.audio)?;
        check_dim(&fdir, "face generator outputs", face_config.out_dim, meta.face.dims.face)?;
        check_dim(&fdir, "face generator styles", face_config.n_styles, ns)?;
        let mut face_audio = AudioPart { spec: meta.face.audio_features.clone(), stats: stats(&fdir.join("audio_stats.json"))? };
        check_dim(&fdir, "face audio statistics width", face_audio.stats.dim(), meta.face.dims.audio)?;
        let face_encoder = match &meta.face_encoder {
            None => None,
            Some(info) => {
                let edir = fdir.join(ENCODER_DIR);
                let family = unigesture_encoders::Family::from_name(&info.family)
                    .ok_or_else(|| TrainError::bundle(&mp, format!("face_encoder.family {:?} (expected wav2vec2, hubert or wavlm)", info.family)))?;
                let encoder = unigesture_encoders::SpeechEncoder::load(&edir, family, device).map_err(|e| TrainError::bundle(&edir, e))?;
                check_dim(&edir, "face encoder width (hidden_size)", encoder.config.hidden_size, face_config.audio_dim)?;
                if let Some(l) = info.layer.filter(|&l| l > encoder.num_layers()) {
                    return Err(TrainError::bundle(&mp, format!("face_encoder.layer {l}: the encoder has hidden states 0..={}", encoder.num_layers())));
                }
                face_audio.spec = encoder_spec(&info.family, &edir, info.layer);
                Some(FaceEncoderPart { encoder, layer: info.layer })
            }
        };

        let bdir = dir.join("body");
        let body = BodyDenoiser::load(&bdir.join("model.safetensors"), device).map_err(|e| TrainError::bundle(&bdir, e))?;
        let body_config = body.config().clone();
        check_dim(&bdir, "body denoiser pose width", body_config.pose_dim, meta.body.dims.body)?;
        check_dim(&bdir, "body denoiser audio features", body_config.audio_dim, meta.body.dims.audio)?;
        check_dim(&bdir, "body denoiser styles", body_config.n_styles, ns)?;
        let body_audio = AudioPart { spec: meta.body.audio_features.clone(), stats: stats(&bdir.join("audio_stats.json"))? };
        check_dim(&bdir, "body audio statistics width", body_audio.stats.dim(), meta.body.dims.audio)?;

        let vdir = dir.join("vqvae");
        let (vqvae, vqvae_config) = VqVae::load(&vdir, device).map_err(|e| TrainError::bundle(&vdir, e))?;
        check_dim(&vdir, "VQ-VAE body width", vqvae_config.body_dim, meta.body.dims.body)?;
        check_dim(&vdir, "VQ-VAE face width", vqvae_config.face_dim, meta.face.dims.face)?;

        let fgd = match &meta.fgd {
            None => None,
            Some(_) => {
                let gdir = dir.join("fgd");
                let (model, config) = FgdAutoencoder::load(&gdir, device).map_err(|e| TrainError::bundle(&gdir, e))?;
                let s = stats(&gdir.join("positions.json"))?;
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

/// The spec string naming an encoder folder (`{family}:{dir}[@{layer}]`).
fn encoder_spec(family: &str, dir: &Path, layer: Option<usize>) -> String {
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

/// The runs a bundle is assembled from.
#[derive(Debug, Clone)]
pub struct BundleParts {
    pub face: PathBuf,
    pub body: PathBuf,
    pub vqvae: PathBuf,
    pub fgd: Option<PathBuf>,
}

fn read_stats_of_run(run: &Path, which: &str) -> Result<NormStats> {
    stats(&run.join("stats").join(format!("{which}.json")))
}

fn copy(src: &Path, dst: &Path) -> Result<()> {
    if !src.is_file() {
        return Err(TrainError::bundle(src, "missing (is the run finished? a run writes its model at the end or on Ctrl-C)"));
    }
    unigesture_io::write_atomic(dst, &unigesture_io::read(src)?)?;
    Ok(())
}

fn task_of(run: &Path) -> Result<String> {
    let p = run.join("train.json");
    if !p.is_file() {
        return Err(TrainError::bundle(run, "no train.json: not a training run folder"));
    }
    let v: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
    Ok(v.get("task").and_then(|t| t.as_str()).unwrap_or("").to_string())
}

/// Assemble a bundle at `out` from finished runs; checks that they fit together and that every
/// network loads, then returns the loaded bundle.
pub fn assemble(parts: &BundleParts, out: &Path, device: &Device) -> Result<Bundle> {
    let mut runs = vec![("face", &parts.face), ("body", &parts.body), ("vqvae", &parts.vqvae)];
    if let Some(f) = &parts.fgd {
        runs.push(("fgd", f));
    }
    let mut infos = Vec::new();
    for (want, run) in &runs {
        let got = task_of(run)?;
        if got != *want {
            return Err(TrainError::bundle(run, format!("is a `{got}` run, expected a `{want}` run")));
        }
        infos.push(DataInfo::read(run)?);
    }
    let (fi, bi, vi) = (&infos[0], &infos[1], &infos[2]);
    for ((name, run), info) in runs.iter().zip(&infos).skip(1) {
        if info.fps != fi.fps {
            return Err(TrainError::bundle(run, format!("{name} run is at {} fps, the face run at {} fps", info.fps, fi.fps)));
        }
        if info.styles != fi.styles {
            return Err(TrainError::bundle(run, format!("{name} run's style table {:?} differs from the face run's {:?}", info.styles, fi.styles)));
        }
        if info.dims.body != fi.dims.body || info.dims.face != fi.dims.face {
            return Err(TrainError::bundle(run, format!("{name} run's motion widths differ from the face run's")));
        }
    }
    // Motion statistics must be the same data: face (face run, VQ-VAE), body (body run, VQ-VAE).
    let face_stats = read_stats_of_run(&parts.face, "face")?;
    let body_stats = read_stats_of_run(&parts.body, "body")?;
    if read_stats_of_run(&parts.vqvae, "face")? != face_stats || read_stats_of_run(&parts.vqvae, "body")? != body_stats {
        return Err(TrainError::bundle(&parts.vqvae, "its motion statistics differ from the face / body runs': trained on a different cache or split"));
    }
    let steps = {
        let p = parts.body.join("train.json");
        let v: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
        v["data"]["diffusion_steps"]
            .as_u64()
            .ok_or_else(|| TrainError::bundle(&p, "no data.diffusion_steps"))? as usize
    };

    copy(&parts.face.join("config.json"), &out.join("face/config.json"))?;
    copy(&parts.face.join("model.safetensors"), &out.join("face/model.safetensors"))?;
    let ei = parts.face.join(ENCODER_INFO);
    let face_encoder: Option<FaceEncoderInfo> = if ei.is_file() {
        let info: FaceEncoderInfo = serde_json::from_slice(&unigesture_io::read(&ei)?).map_err(|e| TrainError::parse(&ei, e))?;
        for f in ["config.json", "preprocessor_config.json", "model.safetensors"] {
            copy(&parts.face.join(ENCODER_DIR).join(f), &out.join("face").join(ENCODER_DIR).join(f))?;
        }
        Some(info)
    } else {
        let _ = std::fs::remove_dir_all(out.join("face").join(ENCODER_DIR));
        copy(&parts.face.join("stats/audio.json"), &out.join("face/audio_stats.json"))?;
        None
    };
    // The face generator's input width: the encoder's (its config.json) or the cache's.
    let face_part = match &face_encoder {
        None => PartInfo { audio_features: fi.audio_features.clone(), dims: fi.dims },
        Some(info) => {
            let cfg_path = parts.face.join("config.json");
            let fc: FaceGeneratorConfig =
                serde_json::from_slice(&unigesture_io::read(&cfg_path)?).map_err(|e| TrainError::parse(&cfg_path, e))?;
            NormStats::identity(fc.audio_dim).save(&out.join("face/audio_stats.json")).map_err(|e| TrainError::bundle(out, e))?;
            let spec = encoder_spec(&info.family, Path::new("face").join(ENCODER_DIR).as_path(), info.layer);
            PartInfo { audio_features: spec, dims: Dims { audio: fc.audio_dim, ..fi.dims } }
        }
    };
    copy(&parts.body.join("model.safetensors"), &out.join("body/model.safetensors"))?;
    copy(&parts.body.join("model.json"), &out.join("body/model.json"))?;
    copy(&parts.body.join("config.json"), &out.join("body/config.json"))?;
    copy(&parts.body.join("stats/audio.json"), &out.join("body/audio_stats.json"))?;
    copy(&parts.vqvae.join("config.json"), &out.join("vqvae/config.json"))?;
    copy(&parts.vqvae.join("model.safetensors"), &out.join("vqvae/model.safetensors"))?;
    body_stats.save(&out.join("stats/body.json")).map_err(|e| TrainError::bundle(out, e))?;
    face_stats.save(&out.join("stats/face.json")).map_err(|e| TrainError::bundle(out, e))?;
    let part = |i: &DataInfo| PartInfo { audio_features: i.audio_features.clone(), dims: i.dims };
    let fgd = match &parts.fgd {
        Some(run) => {
            copy(&run.join("config.json"), &out.join("fgd/config.json"))?;
            copy(&run.join("model.safetensors"), &out.join("fgd/model.safetensors"))?;
            copy(&run.join(POSITION_STATS), &out.join("fgd/positions.json"))?;
            Some(part(&infos[3]))
        }
        None => None,
    };
    let meta = BundleMeta {
        version: BUNDLE_VERSION,
        fps: fi.fps,
        styles: fi.styles.clone(),
        face_names: fi.face_names.clone(),
        face: face_part,
        body: part(bi),
        vqvae: part(vi),
        fgd,
        diffusion_steps: steps,
        face_encoder,
    };
    // bundle.json goes last; if a part then fails to load, it is removed again.
    unigesture_io::write_atomic(&out.join(BUNDLE_FILE), &serde_json::to_vec_pretty(&meta).expect("json"))?;
    match Bundle::load(out, device) {
        Ok(b) => Ok(b),
        Err(e) => {
            let _ = std::fs::remove_file(out.join(BUNDLE_FILE));
            Err(e)
        }
    }
}
