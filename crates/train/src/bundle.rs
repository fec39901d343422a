//! Assembling a model bundle (the format: [`unigesture_models::bundle`]) from finished
//! training runs: [`assemble`] checks that the runs fit together (same fps, style table and
//! motion statistics), copies their networks and statistics into the bundle's layout in a new
//! folder, loads the result to prove it complete and only then moves it into place.

use std::path::{Path, PathBuf};

use burn::prelude::*;
pub use unigesture_models::bundle::Bundle;
use unigesture_models::bundle::{
    encoder_spec, BundleMeta, Dims, DistillInfo, FaceEncoderInfo, PartInfo, BUNDLE_FILE, BUNDLE_VERSION, DISTILLED_DIR, DISTILL_INFO,
    ENCODER_DIR, FGD_POSITIONS,
};
use unigesture_models::face::FaceGeneratorConfig;
use unigesture_models::stats::NormStats;

use crate::error::{Result, TrainError};
use crate::run::DataInfo;
use crate::tasks::face::ENCODER_INFO;
use crate::tasks::fgd::POSITION_STATS;

fn stats(path: &Path) -> Result<NormStats> {
    NormStats::load(path).map_err(|source| TrainError::Stats { what: "bundle", path: path.into(), source })
}

/// The runs a bundle is assembled from.
#[derive(Debug, Clone)]
pub struct BundleParts {
    pub face: PathBuf,
    pub body: PathBuf,
    pub vqvae: PathBuf,
    pub fgd: Option<PathBuf>,
    /// A distilled student of `body` (`train distill`), stored as `body_distilled/`.
    pub distilled: Option<PathBuf>,
    /// The bundle's default DDIM steps (`BundleMeta::ddim_steps`; `None`: 50).
    pub ddim_steps: Option<usize>,
    /// The bundle's default audio guidance (`BundleMeta::audio_guidance`; `None`: the audio
    /// guidance `distilled` carries, else off).
    pub audio_guidance: Option<f64>,
    /// `false`: the output face is the face generator's F̂, the fusion gives the body
    /// (`BundleMeta::fused_face`; `true`: the paper's fused face, as `None` writes it).
    pub fused_face: bool,
}

impl BundleParts {
    /// The three networks a bundle needs; no FGD encoder, student or sampling defaults.
    pub fn new(face: impl Into<PathBuf>, body: impl Into<PathBuf>, vqvae: impl Into<PathBuf>) -> Self {
        Self {
            face: face.into(),
            body: body.into(),
            vqvae: vqvae.into(),
            fgd: None,
            distilled: None,
            ddim_steps: None,
            audio_guidance: None,
            fused_face: true,
        }
    }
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
/// network loads, then returns the loaded bundle. The bundle is written to a new folder beside
/// `out` and renamed into place once it loads ([`unigesture_io::AtomicDir`]): a bundle already
/// at `out` stays whole until then, and whole if anything fails.
pub fn assemble(parts: &BundleParts, out: &Path, device: &Device) -> Result<Bundle> {
    let dir = unigesture_io::AtomicDir::create(out)?;
    write_bundle(parts, dir.path(), device)?;
    dir.commit()?;
    Ok(Bundle::load(out, device)?)
}

/// The bundle's files in the empty folder `out`, checked by loading them.
fn write_bundle(parts: &BundleParts, out: &Path, device: &Device) -> Result<()> {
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
            return Err(TrainError::bundle(
                run,
                format!("{name} run's style table {:?} differs from the face run's {:?}", info.styles, fi.styles),
            ));
        }
        if info.dims.body != fi.dims.body || info.dims.face != fi.dims.face {
            return Err(TrainError::bundle(run, format!("{name} run's motion widths differ from the face run's")));
        }
    }
    // Motion statistics must be the same data: face (face run, VQ-VAE), body (body run, VQ-VAE).
    let face_stats = read_stats_of_run(&parts.face, "face")?;
    let body_stats = read_stats_of_run(&parts.body, "body")?;
    if read_stats_of_run(&parts.vqvae, "face")? != face_stats || read_stats_of_run(&parts.vqvae, "body")? != body_stats {
        return Err(TrainError::bundle(
            &parts.vqvae,
            "its motion statistics differ from the face / body runs': trained on a different cache or split",
        ));
    }
    let steps = {
        let p = parts.body.join("train.json");
        let v: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
        v["data"]["diffusion_steps"].as_u64().ok_or_else(|| TrainError::bundle(&p, "no data.diffusion_steps"))? as usize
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
            NormStats::identity(fc.audio_dim).save(&out.join("face/audio_stats.json")).map_err(|source| TrainError::Stats {
                what: "bundle",
                path: out.into(),
                source,
            })?;
            let spec = encoder_spec(&info.family, Path::new("face").join(ENCODER_DIR).as_path(), info.layer);
            PartInfo { audio_features: spec, dims: Dims { audio: fc.audio_dim, ..fi.dims } }
        }
    };
    copy(&parts.body.join("model.safetensors"), &out.join("body/model.safetensors"))?;
    copy(&parts.body.join("config.json"), &out.join("body/config.json"))?;
    copy(&parts.body.join("stats/audio.json"), &out.join("body/audio_stats.json"))?;
    let ddir = out.join(DISTILLED_DIR);
    let mut audio_guidance = parts.audio_guidance;
    if let Some(run) = &parts.distilled {
        let got = task_of(run)?;
        if got != "distill" {
            return Err(TrainError::bundle(run, format!("is a `{got}` run, expected a `distill` run")));
        }
        let same_audio = read_stats_of_run(run, "audio")? == read_stats_of_run(&parts.body, "audio")?;
        if DataInfo::read(run)? != *bi || read_stats_of_run(run, "body")? != body_stats || !same_audio {
            return Err(TrainError::bundle(run, "the distilled run's data or statistics differ from the body run's: not its student"));
        }
        // A student that carries audio guidance sets the bundle's default to it (unless one is
        // given: Bundle::load refuses one that differs).
        let ip = run.join(DISTILL_INFO);
        let info: DistillInfo = serde_json::from_slice(&unigesture_io::read(&ip)?).map_err(|e| TrainError::parse(&ip, e))?;
        if audio_guidance.is_none() && info.audio_guidance != 0.0 {
            audio_guidance = Some(info.audio_guidance);
        }
        for f in ["config.json", "model.safetensors", DISTILL_INFO] {
            copy(&run.join(f), &ddir.join(f))?;
        }
        copy(&run.join("stats/body.json"), &ddir.join("body_stats.json"))?;
        copy(&run.join("stats/audio.json"), &ddir.join("audio_stats.json"))?;
    }
    copy(&parts.vqvae.join("config.json"), &out.join("vqvae/config.json"))?;
    copy(&parts.vqvae.join("model.safetensors"), &out.join("vqvae/model.safetensors"))?;
    body_stats.save(&out.join("stats/body.json")).map_err(|source| TrainError::Stats { what: "bundle", path: out.into(), source })?;
    face_stats.save(&out.join("stats/face.json")).map_err(|source| TrainError::Stats { what: "bundle", path: out.into(), source })?;
    let part = |i: &DataInfo| PartInfo { audio_features: i.audio_features.clone(), dims: i.dims };
    let fgd = match &parts.fgd {
        Some(run) => {
            copy(&run.join("config.json"), &out.join("fgd/config.json"))?;
            copy(&run.join("model.safetensors"), &out.join("fgd/model.safetensors"))?;
            copy(&run.join(POSITION_STATS), &out.join("fgd").join(FGD_POSITIONS))?;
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
        ddim_steps: parts.ddim_steps,
        audio_guidance,
        fused_face: (!parts.fused_face).then_some(false),
        face_encoder,
    };
    unigesture_io::write_atomic(&out.join(BUNDLE_FILE), &serde_json::to_vec_pretty(&meta).expect("json"))?;
    Bundle::load(out, device)?;
    Ok(())
}
