//! The whole `unigesture eval` run as a library call ([`run`]), so the command line and the
//! end-to-end test take the same path: load the bundles and the split, generate, score every
//! model and baseline, write the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use serde_json::json;
use unigesture_data::{Split, SplitScheme};
use unigesture_generate::{sampler_name, GenerateOptions, Generator, Sampler};

use super::bundle::{GeneratorSystem, SwappedAudio};
use super::report::{write_report, Report};
use super::{baseline_description, evaluate, load_split, BaselineEntry, EvalError, EvalSet, ModelEntry, RunOptions};
use crate::fgd_encoder::FgdEncoder;
use crate::system::LatentEncoder;

/// Everything `unigesture eval` takes.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Model bundle folders (the first one's FGD encoder scores every system).
    pub models: Vec<PathBuf>,
    pub data: PathBuf,
    pub split: Split,
    pub scheme: SplitScheme,
    pub out: PathBuf,
    /// The samplers to evaluate every bundle with (one row each; at least one).
    pub samplers: Vec<Sampler>,
    pub guidance: f64,
    /// Seeds per take (`seed, seed + 1, …`).
    pub seeds: usize,
    pub seed: u64,
    /// Also evaluate every model without the VQ-VAE fusion (the "- VQVAE" rows).
    pub ablate_vqvae: bool,
    /// Also evaluate every model row with each take's audio replaced by another take's
    /// ([`SwappedAudio`]: the audio-sensitivity check).
    pub audio_swapped: bool,
    /// At most this many takes of the split (evenly spaced), all when `None`.
    pub limit: Option<usize>,
    /// Train-split takes the PCA of the PCA-8 CCA is fitted on (evenly spaced).
    pub pca_takes: usize,
    /// FGD window stride in frames (0: a quarter window).
    pub fgd_stride: usize,
    /// Where the networks run (generation and the FGD encoder).
    pub device: Device,
}

impl EvalConfig {
    pub fn new(models: Vec<PathBuf>, data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> EvalConfig {
        EvalConfig {
            models,
            data: data.into(),
            split: Split::Test,
            scheme: SplitScheme::Beat,
            out: out.into(),
            samplers: vec![Sampler::Ddim { steps: 50, eta: 0.0 }],
            guidance: 1.0,
            seeds: 1,
            seed: 0,
            ablate_vqvae: false,
            audio_swapped: false,
            limit: None,
            pca_takes: 40,
            fgd_stride: 0,
            device: Device::flex(),
        }
    }
}

/// What [`run`] reports as it goes.
pub enum Progress<'a> {
    Loaded { takes: usize, skipped: usize, pca_takes: usize },
    Generated { system: &'a str, done: usize, total: usize },
}

/// Run the evaluation (module docs); returns the report and the files written into `cfg.out`.
pub fn run(cfg: &EvalConfig, progress: &mut dyn FnMut(Progress)) -> Result<(Report, Vec<PathBuf>), EvalError> {
    if cfg.models.is_empty() {
        return Err(EvalError::Invalid("no model bundle given (--model DIR)".into()));
    }
    if cfg.seeds == 0 {
        return Err(EvalError::Invalid("--seeds must be at least 1".into()));
    }
    if cfg.samplers.is_empty() {
        return Err(EvalError::Invalid("no sampler given".into()));
    }
    let bundle_err = |dir: &Path, e: &dyn std::fmt::Display| EvalError::File { path: dir.to_path_buf(), message: e.to_string() };
    let mut generators = Vec::new();
    for dir in &cfg.models {
        generators.push((
            dir.clone(),
            Generator::load_on(dir, &cfg.device).map_err(|e| EvalError::Bundle { path: dir.clone(), source: Box::new(e) })?,
        ));
    }
    let fps = generators[0].1.fps();
    for (dir, g) in &generators[1..] {
        if g.fps() != fps {
            return Err(bundle_err(dir, &format!("runs at {} fps, {} at {fps} fps", g.fps(), cfg.models[0].display())));
        }
    }
    let device = cfg.device.clone();
    let fgd_from = generators.iter().find(|(_, g)| g.bundle().fgd.is_some());
    let fgd: Option<Box<dyn LatentEncoder>> = fgd_from
        .and_then(|(_, g)| FgdEncoder::of_bundle(g.bundle(), cfg.fgd_stride, &device))
        .map(|e| Box::new(e) as Box<dyn LatentEncoder>);
    let fgd_source = fgd_from.map(|(d, _)| d.display().to_string());

    let (takes, skipped) = load_split(&cfg.data, cfg.scheme, cfg.split, fps, cfg.limit)?;
    let (pca_fit, pca_note) = match load_split(&cfg.data, cfg.scheme, Split::Train, fps, Some(cfg.pca_takes.max(1))) {
        Ok((t, _)) => {
            let note = format!("{} train-split takes", t.len());
            (t.into_iter().map(|t| t.positions).collect::<Vec<_>>(), note)
        }
        Err(e) => (takes.iter().map(|t| t.positions.clone()).collect(), format!("the evaluated takes (no train split: {e})")),
    };
    progress(Progress::Loaded { takes: takes.len(), skipped: skipped.len(), pca_takes: pca_fit.len() });
    let set = EvalSet::new(takes, &pca_fit, fgd)?;

    let mut models = Vec::new();
    let several = cfg.samplers.len() > 1;
    for (dir, g) in generators {
        let variants: Vec<(Sampler, bool)> =
            cfg.samplers.iter().flat_map(|&s| if cfg.ablate_vqvae { vec![(s, true), (s, false)] } else { vec![(s, true)] }).collect();
        let mut g = Some(g);
        for (k, &(sampler, fusion)) in variants.iter().enumerate() {
            let gen = if k + 1 == variants.len() {
                g.take().expect("generator")
            } else {
                Generator::load_on(&dir, &cfg.device).map_err(|e| bundle_err(&dir, &e))?
            };
            let options = GenerateOptions { sampler, guidance: cfg.guidance, fusion, ..GenerateOptions::default() };
            let mut sys = GeneratorSystem::new(gen, options);
            if several {
                sys.label = format!("{} · {}", sys.label, sampler_name(&sampler));
            }
            let description = format!(
                "bundle `{}`, {}, guidance {}, {} seed(s) from {}{}",
                dir.display(),
                sampler_name(&sampler),
                cfg.guidance,
                cfg.seeds,
                cfg.seed,
                if fusion { "" } else { ", without the VQ-VAE fusion" }
            );
            models.push((sys, description, dir.clone()));
        }
    }
    // Two bundles with the same configuration get the same label: number them.
    let labels: Vec<String> = models.iter().map(|m| m.0.label.clone()).collect();
    for (i, m) in models.iter_mut().enumerate() {
        if labels.iter().filter(|l| **l == labels[i]).count() > 1 {
            let n = labels[..=i].iter().filter(|l| **l == labels[i]).count();
            m.0.label = format!("{} #{n}", labels[i]);
        }
    }
    let mut entries = Vec::new();
    let mut swapped = Vec::new();
    for (sys, description, dir) in models {
        if cfg.audio_swapped {
            let gen = Generator::load_on(&dir, &cfg.device).map_err(|e| bundle_err(&dir, &e))?;
            let inner = GeneratorSystem { generator: gen, options: sys.options.clone(), label: sys.label.clone() };
            swapped.push(ModelEntry {
                system: Box::new(SwappedAudio::new(inner, &set.takes)),
                description: format!(
                    "{description}; each take generated from the next take of its speaker's audio (audio-sensitivity check)"
                ),
            });
        }
        entries.push(ModelEntry { system: Box::new(sys), description });
    }
    let models: Vec<ModelEntry> = entries.into_iter().chain(swapped).collect();
    let (baselines, notes) = set.baselines(cfg.seed);
    let baselines =
        baselines.into_iter().map(|(b, comparison)| BaselineEntry { comparison, description: baseline_description(b).into() }).collect();
    let t0 = Instant::now();
    let ev = evaluate(&set, models, baselines, &RunOptions { seeds: cfg.seeds, seed0: cfg.seed }, &mut |s, i, n| {
        progress(Progress::Generated { system: s, done: i, total: n })
    })?;
    let report = Report {
        data: cfg.data.display().to_string(),
        split: cfg.split.to_string(),
        scheme: cfg.scheme.to_string(),
        fps,
        settings: json!({
            "models": cfg.models.iter().map(|m| m.display().to_string()).collect::<Vec<_>>(),
            "sampler": cfg.samplers.iter().map(sampler_name).collect::<Vec<_>>().join(","),
            "guidance": cfg.guidance,
            "seeds": cfg.seeds,
            "seed": cfg.seed,
            "ablate_vqvae": cfg.ablate_vqvae,
            "audio_swapped": cfg.audio_swapped,
            "limit": cfg.limit,
            "fgd_encoder": fgd_source,
            "fgd_stride": cfg.fgd_stride,
            "pca_fit": pca_note,
            "seconds": t0.elapsed().as_secs_f64(),
        }),
        takes: set.takes.iter().map(|t| t.name.clone()).collect(),
        skipped,
        pca_fit_takes: pca_fit.len(),
        systems: ev.systems,
        speeds: ev.speeds,
        generation_seconds: ev.generation_seconds,
        notes,
    };
    let files = write_report(&cfg.out, &report)?;
    Ok((report, files))
}
