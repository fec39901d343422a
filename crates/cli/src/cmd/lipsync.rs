//! `unigesture lipsync --audio PATH... [--phones DIR] [--model DIR|demo]... [--faces DIR]...
//! [--out DIR]`: scores faces against the phone tier of each recording's TextGrid (bilabial
//! closure, open/close vowel AUC, rounding AUC, mouth closed in pauses, blinks per minute,
//! active channels; `unigesture_eval::lipsync` defines each), for every model given (what
//! `generate` runs with it: its default sampler and guidance; recording k at `--seed` + k, so
//! the sampled eyes of short recordings do not all start alike), for face JSON files
//! written earlier (`--faces`), and for the loudness-only face, in one table.
//!
//! Each recording `X.wav` (or any audio format) is paired with `X.TextGrid` in `--phones`, or
//! beside it. The phone tier is the one named `phones` (BEAT, MFA) or `phone`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use unigesture_data::textgrid::Interval;
use unigesture_eval::lipsync::{format_table, loudness_face, score, take_tokens, LipSyncRow, TakeTokens};
use unigesture_generate::GenerateOptions;

use super::generate::load_generator;

#[derive(clap::Args)]
pub struct Args {
    /// Speech recordings: audio files, or folders whose audio files are all taken.
    #[arg(long, num_args = 1.., required = true)]
    audio: Vec<PathBuf>,
    /// Folder of the TextGrids (STEM.TextGrid for each recording STEM.wav); default: beside
    /// each recording.
    #[arg(long)]
    phones: Option<PathBuf>,
    /// Model bundles to score (`demo`: the embedded demo bundle). Default: the demo bundle.
    #[arg(long)]
    model: Vec<String>,
    /// Folders of face JSON files made earlier (STEM.json, e.g. by `unigesture generate`), each
    /// scored as a system of its own.
    #[arg(long)]
    faces: Vec<PathBuf>,
    /// Seed of the first recording's generation (its diffusion noise and eyes); the k-th
    /// recording (in the order listed) takes seed + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also score each model without its sampled eyes (`generate --no-eyes`).
    #[arg(long)]
    ablate_eyes: bool,
    /// Write report.md and report.json here.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    device: super::device::DeviceArg,
}

const AUDIO_EXT: [&str; 5] = ["wav", "flac", "mp3", "ogg", "m4a"];

/// The recordings named by `--audio`, folders expanded (sorted), each with its TextGrid.
fn recordings(a: &Args) -> anyhow::Result<Vec<(PathBuf, PathBuf)>> {
    let mut files = Vec::new();
    for p in &a.audio {
        if p.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("--audio {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().and_then(|e| e.to_str()).is_some_and(|e| AUDIO_EXT.contains(&e.to_ascii_lowercase().as_str())))
                .collect();
            if inside.is_empty() {
                bail!("--audio {}: no audio files ({}) in the folder", p.display(), AUDIO_EXT.join(", "));
            }
            inside.sort();
            files.extend(inside);
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            bail!("--audio {}: no such file or folder", p.display());
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    files
        .into_iter()
        .map(|wav| {
            let stem = stem(&wav)?;
            if !seen.insert(stem.clone()) {
                bail!("{}: a second recording named {stem:?} (TextGrids are found by name)", wav.display());
            }
            let dir = a.phones.clone().unwrap_or_else(|| wav.parent().map(Path::to_path_buf).unwrap_or_default());
            let grid = dir.join(format!("{stem}.TextGrid"));
            if !grid.is_file() {
                bail!("{}: no phone alignment {} (--phones names the folder of the TextGrids)", wav.display(), grid.display());
            }
            Ok((wav, grid))
        })
        .collect()
}

fn stem(p: &Path) -> anyhow::Result<String> {
    p.file_stem().and_then(|s| s.to_str()).map(str::to_string).with_context(|| format!("{}: no usable file name", p.display()))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let recs = recordings(&a)?;
    let mut takes = Vec::new();
    for (wav_path, grid_path) in &recs {
        let (wav, _) = unigesture_audio::load_speech(wav_path)?;
        let grid = unigesture_data::read_textgrid(grid_path)?;
        let phones = grid.phones(grid_path)?.to_vec();
        takes.push((stem(wav_path)?, wav, phones));
    }
    let seconds: f64 = takes.iter().map(|(_, w, _)| w.duration_s()).sum();
    println!("{} recordings, {seconds:.1} s", takes.len());

    let mut rows = Vec::new();
    let tokens = |name: &str, face: &unigesture_face::FaceAnim, phones: &[Interval]| -> anyhow::Result<TakeTokens> {
        take_tokens(name, face, phones).with_context(|| format!("scoring {name}"))
    };
    let models = if a.model.is_empty() && a.faces.is_empty() { vec!["demo".to_string()] } else { a.model.clone() };
    for m in &models {
        let g = if m == "demo" { load_generator(None, &a.device)? } else { load_generator(Some(&PathBuf::from(m)), &a.device)? };
        let base = GenerateOptions { seed: a.seed, ..g.default_options() };
        let variants: Vec<(String, GenerateOptions)> = std::iter::once((g.label.clone(), base.clone()))
            .chain(a.ablate_eyes.then(|| (format!("{} (no eyes)", g.label), GenerateOptions { eyes: false, ..base.clone() })))
            .collect();
        for (label, opts) in variants {
            let mut t = Vec::new();
            for (k, (name, wav, phones)) in takes.iter().enumerate() {
                let opts = GenerateOptions { seed: a.seed + k as u64, ..opts.clone() };
                let out = g.generate(wav, &opts).with_context(|| format!("{label}: generating {name}"))?;
                t.push(tokens(name, &out.face, phones)?);
            }
            rows.push(LipSyncRow { system: label, scores: score(&t) });
        }
    }
    for dir in &a.faces {
        let mut t = Vec::new();
        for (name, _, phones) in &takes {
            let path = dir.join(format!("{name}.json"));
            let face = unigesture_face::read_beat_json(&path)?;
            t.push(tokens(name, &face, phones)?);
        }
        rows.push(LipSyncRow { system: format!("faces {}", dir.display()), scores: score(&t) });
    }
    let mut t = Vec::new();
    for (name, wav, phones) in &takes {
        let frames = unigesture_features::frames_for(wav.duration_s(), 30.0);
        t.push(tokens(name, &loudness_face(wav, frames, 30.0), phones)?);
    }
    rows.push(LipSyncRow { system: "loudness only".into(), scores: score(&t) });

    let table = format_table(&rows);
    print!("{table}");
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("--out {}", out.display()))?;
        let list: Vec<String> = recs.iter().map(|(w, g)| format!("- `{}` with `{}`", w.display(), g.display())).collect();
        let md = format!(
            "# Lip-sync against phone tiers\n\n{} recordings, {seconds:.1} s; models run as `generate` runs them (seed {} + the recording's index). \
             Definitions: unigesture_eval::lipsync.\n\n{table}\n## Recordings\n{}\n",
            takes.len(),
            a.seed,
            list.join("\n")
        );
        unigesture_io::write_atomic(&out.join("report.md"), md.as_bytes())?;
        let json = serde_json::to_string_pretty(&serde_json::json!({ "seed": a.seed, "seconds": seconds, "rows": rows }))?;
        unigesture_io::write_atomic(&out.join("report.json"), json.as_bytes())?;
        println!("wrote {}", out.join("report.md").display());
    }
    Ok(())
}
