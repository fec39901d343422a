//! `unigesture demo [--out DIR] [--seed K] [--steps K]`: the no-download first run.
//!
//! Writes a speech-like sample (`DIR/demo_speech.wav`, 12 s, from the synthetic-corpus voice
//! synthesiser of `unigesture-data`: formant vowels, consonant noise, prosody; not words),
//! animates it with the demo bundle embedded in the binary (trained on the project's synthetic
//! corpus only, not on BEAT: see assets/demo/README.md), writes every output
//! (`DIR/demo_speech.{bvh,glb,npz,html}`, `_face.json`, `_arkit.csv`, `_preview.png`,
//! `_meta.json`) and prints their paths and the viewer's.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;
use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_export::{OutputOptions, PreviewKind};
use unigesture_generate::output::write_result;

use super::generate::{bundle_meta, load_generator, GenArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "unigesture-demo")]
    pub out: PathBuf,
    /// Length of the speech-like sample, seconds.
    #[arg(long, default_value_t = 12.0)]
    pub seconds: f64,
    #[command(flatten)]
    pub gen: GenArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.seconds >= 1.0 && args.seconds <= 600.0) {
        anyhow::bail!("--seconds {} must be between 1 and 600", args.seconds);
    }
    let t0 = std::time::Instant::now();
    let rules = SynthRules::default();
    // Speaker 2 ("scott") of the synthetic corpus' voices, neutral speech take; the sample
    // seed follows --seed so each seed gives another utterance.
    let take = synth_take(&rules, &TakeId::new(2, "scott", 0, 1, 1), args.seconds, args.gen.seed);
    let wav_path = args.out.join("demo_speech.wav");
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    unigesture_audio::write_wav(&wav_path, &take.audio, 16)?;
    println!("speech-like sample: {} ({:.1} s, synthesised)", wav_path.display(), take.audio.duration_s());

    let g = load_generator(None, &args.gen.device)?;
    println!("model: {} (trained on the synthetic corpus only; see assets/demo/README.md)", g.label);
    let opts = args.gen.options(&g, false)?;
    let (wav, _) = unigesture_audio::load_speech(&wav_path)?;
    let gen = g.generate(&wav, &opts)?;
    let mut meta = bundle_meta(&g);
    meta["input"] = json!({"path": wav_path.display().to_string(), "synthesised": true, "duration_s": wav.duration_s()});
    super::generate::style_meta(&mut meta, &g, &opts);
    meta["seed"] = json!(opts.seed);
    let out_opts = OutputOptions { preview: Some(PreviewKind::Png), ..OutputOptions::default() };
    let written = write_result(&args.out, "demo_speech", &gen, Some(&wav), meta, &out_opts, None)?;
    let t = &gen.timings;
    println!(
        "generated {} frames ({} chunks, {}) in {:.2} s: features {:.2}, face {:.2}, body {:.2}, fusion {:.2} s; {:.1}x real time",
        gen.frames,
        gen.n_chunks,
        unigesture_generate::sampler_name(&opts.sampler),
        t.total_s,
        t.features_s,
        t.face_s,
        t.body_s,
        t.fusion_s,
        wav.duration_s() / t.total_s.max(1e-9)
    );
    println!("wrote:");
    for p in &written {
        println!("  {}", p.display());
    }
    if let Some(v) = written.iter().find(|p| p.extension().is_some_and(|e| e == "html")) {
        println!("viewer: {} (open it in a browser; works offline)", v.display());
    }
    println!("total {:.2} s", t0.elapsed().as_secs_f64());
    Ok(())
}
