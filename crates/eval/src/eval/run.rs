//! The whole `unigesture eval` run as a library call ([`run`]), so the command line and the
//! end-to-end test take the same path: load the bundles and the split, generate, score every
//! model and baseline, write the report.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use burn::prelude::*;
use serde_json::json;
use unigesture_data::{Split, SplitScheme};
use unigesture_generate::{sampler_name, GenerateOptions, Generator, Sampler};

use super::bundle::{FnSystem, GeneratorSystem, SwappedAudio};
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
    /// Audio guidance scales λ (`GenerateOptions::audio_guidance`): every sampler's rows once
    /// per scale (at least one; `[0]` = off). A bundle's distilled student that carries audio
    /// guidance (`train distill --audio-guidance`) gets its rows at that scale alone.
    pub audio_guidance: Vec<f64>,
    /// Seeds per take (`seed, seed + 1, …`).
    pub seeds: usize,
    pub seed: u64,
    /// Also evaluate every model without the VQ-VAE fusion (the "- VQVAE" rows, on the fused
    /// rows' own B̂, F̂) and the ground truth through each bundle's VQ-VAE (its ceiling).
    pub ablate_vqvae: bool,
    /// Blinks and gaze sampled onto the face (`GenerateOptions::eyes`, what `generate` does);
    /// `false`: the networks' face alone (the paper's setting: face L2 and LVD then score no
    /// blink or glance that the audio does not decide).
    pub eyes: bool,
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
            samplers: vec![Sampler::ddim(50, 0.0)],
            guidance: 1.0,
            audio_guidance: vec![0.0],
            seeds: 1,
            seed: 0,
            ablate_vqvae: false,
            eyes: true,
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

/// The (sampler, audio guidance) pairs of a bundle's rows: every sampler at every scale of
/// `scales`, except the distilled student when it carries audio guidance (`carried` ≠ 0): it
/// samples at that scale alone, so its rows are at it.
fn sampler_scales(samplers: &[Sampler], scales: &[f64], carried: f64) -> Vec<(Sampler, f64)> {
    samplers
        .iter()
        .flat_map(|&s| {
            let at: Vec<f64> = if matches!(s, Sampler::Distilled) && carried != 0.0 { vec![carried] } else { scales.to_vec() };
            at.into_iter().map(move |a| (s, a))
        })
        .collect()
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
    if cfg.audio_guidance.is_empty() {
        return Err(EvalError::Invalid("no audio guidance scale given (0 = off)".into()));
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

    // Rows: per bundle and sampler the fused model, then (with `ablate_vqvae`) its "- VQVAE"
    // row, scored on the same generation's B̂, F̂ (GeneratorSystem::ablation_of); the same
    // again with each take's audio replaced (`audio_swapped`) after all of them. One generator
    // per bundle serves all its rows.
    let mut models = Vec::new();
    let mut ceilings = Vec::new();
    let several = cfg.samplers.len() > 1;
    let several_audio = cfg.audio_guidance.len() > 1;
    for (dir, g) in generators {
        let g = Rc::new(g);
        // The fused row and (with the ablation) its "- VQVAE" twin of one sampler.
        let rows = |options: &GenerateOptions| {
            let mut fused = GeneratorSystem::new(g.clone(), options.clone());
            let ablated = cfg.ablate_vqvae.then(|| fused.ablation_of());
            std::iter::once(fused).chain(ablated).collect::<Vec<_>>()
        };
        for (sampler, audio_guidance) in sampler_scales(&cfg.samplers, &cfg.audio_guidance, g.distilled_audio_guidance()) {
            // the bundle's face output (`fused_face`) with the sampler and scales of the row
            let options = GenerateOptions { sampler, guidance: cfg.guidance, audio_guidance, eyes: cfg.eyes, ..g.default_options() };
            let swapped: Vec<Option<GeneratorSystem>> =
                if cfg.audio_swapped { rows(&options).into_iter().map(Some).collect() } else { Vec::new() };
            let mut swapped = swapped.into_iter();
            for mut sys in rows(&options) {
                if several {
                    sys.label = format!("{} · {}", sys.label, sampler_name(&sampler));
                }
                if several_audio {
                    sys.label = format!("{} · audio guidance {audio_guidance}", sys.label);
                }
                models.push((sys, swapped.next().flatten(), dir.clone()));
            }
        }
        if cfg.ablate_vqvae {
            ceilings.push((g, dir));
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
    let description = |dir: &Path, sys: &GeneratorSystem| {
        format!(
            "bundle `{}`, {}, guidance {}{}, {} seed(s) from {}{}{}",
            dir.display(),
            sampler_name(&sys.options.sampler),
            cfg.guidance,
            if sys.options.audio_guidance == 0.0 { String::new() } else { format!(", audio guidance {}", sys.options.audio_guidance) },
            cfg.seeds,
            cfg.seed,
            if sys.options.fusion { "" } else { ", without the VQ-VAE fusion (B̂, F̂ of the fused row's generation)" },
            if sys.options.eyes { ", blinks and gaze sampled from the seed" } else { ", the networks' eyes (no sampled blinks or gaze)" }
        )
    };
    // With `audio_swapped`: the same rows again (their own fused/ablation pairs), after all rows.
    let mut swapped: Vec<ModelEntry> = Vec::new();
    for (sys, sw, dir) in &mut models {
        if let Some(mut s) = sw.take() {
            s.label = sys.label.clone();
            swapped.push(ModelEntry {
                description: format!(
                    "{}; each take generated from the next take of its speaker's audio (audio-sensitivity check)",
                    description(dir, sys)
                ),
                system: Box::new(SwappedAudio::new(s, &set.takes)),
            });
        }
    }
    let entries: Vec<ModelEntry> =
        models.into_iter().map(|(sys, _, dir)| ModelEntry { description: description(&dir, &sys), system: Box::new(sys) }).collect();
    // With the ablation: the ground truth through each bundle's VQ-VAE alone, the fused rows'
    // ceiling (what the fusion's reconstruction loses on motion it was trained to reconstruct).
    let n_ceilings = ceilings.len();
    let ceilings = ceilings.into_iter().enumerate().map(|(i, (g, dir))| {
        let label = if n_ceilings > 1 { format!("GT through the VQ-VAE #{}", i + 1) } else { "GT through the VQ-VAE".to_string() };
        let name = label.clone();
        // The ground truth does not depend on the seed: fused once per take.
        let mut done: HashMap<String, super::Motion> = HashMap::new();
        let system = FnSystem {
            label,
            f: move |t: &super::EvalTake, _seed: u64| {
                if let Some(m) = done.get(&t.name) {
                    return Ok(m.clone());
                }
                let (body, face) = g.fuse_motion(&t.take.body, &t.take.face).map_err(|e| EvalError::SystemFailed {
                    system: name.clone(),
                    take: t.name.clone(),
                    source: Box::new(e),
                })?;
                let m = super::Motion { body, face };
                done.insert(t.name.clone(), m.clone());
                Ok(m)
            },
        };
        ModelEntry {
            description: format!(
                "the ground truth's body and face through the VQ-VAE of bundle `{}` alone (no generation): the fused rows' ceiling",
                dir.display()
            ),
            system: Box::new(system),
        }
    });
    let models: Vec<ModelEntry> = entries.into_iter().chain(ceilings).chain(swapped).collect();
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
            "audio_guidance": cfg.audio_guidance,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_student_that_carries_audio_guidance_gets_rows_at_its_scale_only() {
        let samplers = [Sampler::ddim(10, 0.0), Sampler::Distilled];
        let ddim10 = Sampler::ddim(10, 0.0);
        assert_eq!(sampler_scales(&samplers, &[0.0, 1.0], 0.5), vec![(ddim10, 0.0), (ddim10, 1.0), (Sampler::Distilled, 0.5)]);
        assert_eq!(
            sampler_scales(&samplers, &[0.0, 1.0], 0.0),
            vec![(ddim10, 0.0), (ddim10, 1.0), (Sampler::Distilled, 0.0), (Sampler::Distilled, 1.0)]
        );
    }
}
