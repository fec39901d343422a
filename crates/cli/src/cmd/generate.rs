//! `unigesture generate --audio FILE... --out DIR [options]`: speech → BVH, face JSON, ARKit CSV,
//! .glb, .npz, HTML viewer (+ preview, metadata) per input, with the embedded demo bundle or a
//! trained bundle (`--model DIR`). The pipeline is `unigesture_generate::Generator`.
//!
//! - Inputs: any length, sample rate, channel count and decoder format (WAV/FLAC/MP3/OGG/…);
//!   outputs are named after each file's stem (`talk.wav` → `DIR/talk.bvh`, …); two inputs with
//!   the same stem are an error. The style never comes from the file name: `--style` or style 0.
//! - Several files run in parallel (`--jobs`, default: one per core, at most one per file) under
//!   one progress bar counting animation frames.
//! - `--shard i/n` keeps inputs i, i+n, i+2n, … of the list (0-based; for job arrays).
//! - `--stream` prints every chunk (frame range, time) as soon as the sampler has made it
//!   final, appends its frames to `DIR/STEM_stream.ndjson` (see
//!   `unigesture_generate::output::StreamWriter` for the layout) and reports the time to the
//!   first chunk; the other files are written at the end, as without `--stream`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use unigesture_export::{OutputOptions, PreviewKind};
use unigesture_generate::output::{write_result, StreamWriter};
use unigesture_generate::shard::Shard;
use unigesture_generate::{GenerateOptions, Generator, Sampler};

#[derive(clap::Args, Clone)]
pub struct Args {
    /// Speech audio file(s): WAV, FLAC, MP3, OGG, … any rate and channel count.
    #[arg(long, num_args = 1.., required = true)]
    pub audio: Vec<PathBuf>,
    /// Model bundle folder (from `unigesture train bundle`); default: the embedded demo bundle
    /// (trained on the synthetic corpus only, see assets/demo/README.md).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub gen: GenArgs,
    /// Output frame rate (body and face are resampled from the model's 30 fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Animate only from this time (seconds).
    #[arg(long)]
    pub start: Option<f64>,
    /// Animate only up to this time (seconds).
    #[arg(long)]
    pub end: Option<f64>,
    /// Also write a stick-figure preview: png (contact sheet) or gif.
    #[arg(long)]
    pub preview: Option<PreviewKind>,
    /// Print and write frames chunk by chunk as they are made (DIR/STEM_stream.ndjson).
    #[arg(long)]
    pub stream: bool,
    /// Process only shard i of n of the input list (0-based: items i, i+n, …), e.g. 0/4.
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Files generated at once (default: one per CPU core, at most the number of files).
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// Generation options shared by `generate` and `demo`.
#[derive(clap::Args, Clone)]
pub struct GenArgs {
    /// Style (speaker): a speaker id, name or key of the bundle's style table (e.g. 2, scott,
    /// 2_scott), or else a table index. Default: style 0 (printed). Never taken from the file name.
    #[arg(long)]
    pub style: Option<String>,
    /// Emotion (BEAT's: neutral, happiness, anger, sadness, contempt, surprise, fear, disgust;
    /// or its index), for a bundle trained with emotion styles (`train face|body
    /// --emotion-styles`; the demo's face). Default: neutral. With a bundle whose networks take
    /// the speaker only this is an error, never silently ignored.
    #[arg(long)]
    pub emotion: Option<String>,
    /// Seed of the diffusion noise (same seed, same input, same model: identical output).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// DDIM steps (respaced; chooses ddim when --sampler is not given). Default: the bundle's own
    /// (`train bundle --ddim-steps`; the demo bundle's 10), else 50.
    #[arg(long)]
    pub steps: Option<usize>,
    /// DDIM stochasticity η: 0 deterministic (default), 1 the DDPM posterior variance.
    #[arg(long)]
    pub eta: Option<f64>,
    /// Sampler: ddim (--steps), ddpm (the paper's ancestral sampler over all T steps) or
    /// distilled (the bundle's distilled body student with its own few DDIM steps, from
    /// `train distill`; 2 network evaluations per chunk). Default: distilled when the bundle has a
    /// student (the demo bundle does: its fused output scores better than its DDIM-10, assets/demo/README.md),
    /// else ddim; --steps or --eta alone choose ddim.
    #[arg(long, value_parser = ["ddim", "ddpm", "distilled"])]
    pub sampler: Option<String>,
    /// Guidance scale γ of the paper's eq. 5 (1 = no extra unconditional pass).
    #[arg(long, default_value_t = 1.0)]
    pub guidance: f64,
    /// Audio guidance scale λ: adds λ·(prediction with the audio − prediction without it), one
    /// more network pass per step, for a body trained with `audio_mask_prob > 0` (0 = off).
    /// Default: the bundle's (`train bundle --audio-guidance`; the demo bundle's 0.5), else 0. A
    /// student distilled from the guided sampler (`train distill --audio-guidance`, the demo's)
    /// gives its scale in its plain evaluations and takes no other.
    #[arg(long)]
    pub audio_guidance: Option<f64>,
    /// The paper's "- VQVAE" ablation: output the face and body generators' results directly.
    #[arg(long)]
    pub no_fusion: bool,
    /// Leave the eyes as the face network made them: no blinks and gaze sampled from --seed
    /// (by default they are added: no audio decides them, so the network's own eyes stay still).
    #[arg(long)]
    pub no_eyes: bool,
    #[command(flatten)]
    pub device: super::device::DeviceArg,
}

/// The sampler of `--sampler`, `--steps` and `--eta` (`generate`, `demo`, `live`, `eval`,
/// `train rollouts`): with none of them, `default` (the bundle's `Generator::default_sampler`:
/// its distilled student when it has one); `--steps` / `--eta` alone choose DDIM, on
/// `default_steps` without `--steps` (the bundle's `Generator::default_ddim_steps`, or 50).
pub fn sampler_choice(
    sampler: Option<&str>,
    steps: Option<usize>,
    eta: Option<f64>,
    default_steps: usize,
    default: Sampler,
) -> anyhow::Result<Sampler> {
    if (sampler, steps, eta) == (None, None, None) {
        return Ok(default);
    }
    let sampler = sampler.unwrap_or("ddim");
    match (sampler, steps, eta) {
        ("ddpm", Some(_), _) => bail!("--steps is for the DDIM sampler; --sampler ddpm runs all of the bundle's diffusion steps"),
        ("ddpm", _, Some(_)) => bail!("--eta is for the DDIM sampler; --sampler ddpm is ancestral (the posterior variance)"),
        ("ddpm", None, None) => Ok(Sampler::Ddpm),
        ("distilled", None, None) => Ok(Sampler::Distilled),
        ("distilled", _, _) => bail!("--steps / --eta are for the DDIM sampler; --sampler distilled runs the student's own steps"),
        (_, Some(0), _) => bail!("--steps must be at least 1"),
        (_, _, Some(e)) if !(e >= 0.0 && e.is_finite()) => bail!("--eta must be a number ≥ 0 (got {e})"),
        (_, steps, eta) => Ok(Sampler::ddim(steps.unwrap_or(default_steps), eta.unwrap_or(0.0))),
    }
}

/// BEAT's name of an emotion class index.
fn emotion_name(i: usize) -> &'static str {
    unigesture_data::Emotion::ALL.get(i).map_or("?", |e| e.name())
}

/// The metadata's `style` (index, key) and, for a bundle with emotion styles, `emotion`.
pub fn style_meta(meta: &mut serde_json::Value, g: &Generator, opts: &GenerateOptions) {
    meta["style"] = json!({"index": opts.style, "key": g.styles()[opts.style]});
    if g.has_emotions() {
        meta["emotion"] = json!({"index": opts.emotion, "name": emotion_name(opts.emotion)});
    }
}

impl GenArgs {
    /// Options for `g`, printing the style (and emotion) choice.
    pub fn options(&self, g: &Generator, quiet: bool) -> anyhow::Result<GenerateOptions> {
        let emotion = match &self.emotion {
            Some(e) => g.resolve_emotion(e)?,
            None => 0,
        };
        let style = match &self.style {
            Some(s) => g.resolve_style(s)?,
            None => 0,
        };
        if !quiet {
            let how = if self.style.is_some() { "--style" } else { "default; choose with --style" };
            println!("style: {style} = {} ({how}; styles: {})", g.styles()[style], g.styles().join(", "));
            if g.has_emotions() {
                let how = if self.emotion.is_some() { "--emotion" } else { "default; choose with --emotion" };
                println!("emotion: {} ({how})", emotion_name(emotion));
            }
        }
        let sampler = sampler_choice(self.sampler.as_deref(), self.steps, self.eta, g.default_ddim_steps(), g.default_sampler())?;
        Ok(GenerateOptions {
            style,
            emotion,
            seed: self.seed,
            sampler,
            guidance: self.guidance,
            audio_guidance: self.audio_guidance.unwrap_or_else(|| g.default_audio_guidance()),
            fusion: !self.no_fusion,
            eyes: !self.no_eyes,
            ..g.default_options()
        })
    }
}

/// Load the bundle of `--model`, or the embedded demo bundle, onto `--device`.
pub fn load_generator(model: Option<&PathBuf>, device: &super::device::DeviceArg) -> anyhow::Result<Generator> {
    let dev = device.one("generation")?;
    match model {
        Some(dir) => Generator::load_on(dir, &dev).with_context(|| format!("loading model bundle {}", dir.display())),
        None => unigesture_generate::embedded::demo_generator_on(&dev).context("loading the embedded demo bundle"),
    }
}

pub fn bundle_meta(g: &Generator) -> serde_json::Value {
    let m = &g.bundle().meta;
    json!({
        "model": g.label,
        "bundle": {"fps": m.fps, "styles": m.styles, "diffusion_steps": m.diffusion_steps,
                   "face_audio_features": m.face.audio_features, "body_audio_features": m.body.audio_features,
                   "body_config": g.bundle().body_config, "face_config": g.bundle().face_config, "vqvae_config": g.bundle().vqvae_config},
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let files = match args.shard {
        Some(s) => {
            let f = s.select(&args.audio);
            println!("shard {}/{}: {} of {} inputs", s.index, s.count, f.len(), args.audio.len());
            f
        }
        None => args.audio.clone(),
    };
    if files.is_empty() {
        println!("nothing to do: this shard has no inputs");
        return Ok(());
    }
    let mut stems = std::collections::BTreeMap::new();
    for f in &files {
        let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned()).filter(|s| !s.is_empty());
        let stem = stem.with_context(|| format!("{}: no file name to name the outputs after", f.display()))?;
        if let Some(prev) = stems.insert(stem.clone(), f.clone()) {
            bail!(
                "{} and {} would both write {}/{stem}.*: rename one or run them separately",
                prev.display(),
                f.display(),
                args.out.display()
            );
        }
    }
    if let Some(fps) = args.fps {
        if !(fps > 0.0 && fps.is_finite()) {
            bail!("--fps {fps} must be a positive number");
        }
    }
    let g = load_generator(args.model.as_ref(), &args.gen.device)?;
    println!("model: {}", g.label);
    let opts = args.gen.options(&g, false)?;
    let out_opts = OutputOptions { preview: args.preview, ..OutputOptions::default() };
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).clamp(1, files.len());

    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template("generate [{elapsed_precise}] {wide_bar} {pos}/{len} frames ({msg}) eta {eta}")
            .expect("template")
            .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let n_files = files.len();
    pb.set_message(format!("0/{n_files} files"));
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n_files {
                    break;
                }
                let file = &files[i];
                if let Err(e) = one(&g, file, &args, &opts, &out_opts, &pb) {
                    // Name the input once: most errors (the decoder's) start with it already.
                    let (name, msg) = (file.display().to_string(), super::report(&e));
                    let line = if msg.starts_with(&name) { msg } else { format!("{name}: {msg}") };
                    if n_files > 1 {
                        pb.suspend(|| eprintln!("error: {line}"));
                    }
                    failures.lock().unwrap().push(line);
                }
                let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                pb.set_message(format!("{d}/{n_files} files"));
            });
        }
    });
    pb.finish_and_clear();
    let failures = failures.into_inner().unwrap();
    if !failures.is_empty() {
        bail!("{} of {n_files} inputs failed:\n  {}", failures.len(), failures.join("\n  "));
    }
    Ok(())
}

/// Print a line above the progress bar (also when the bar is hidden, e.g. output piped).
fn say(pb: &ProgressBar, line: String) {
    pb.suspend(|| println!("{line}"));
}

fn one(g: &Generator, file: &Path, args: &Args, opts: &GenerateOptions, out_opts: &OutputOptions, pb: &ProgressBar) -> anyhow::Result<()> {
    let stem = file.file_stem().unwrap().to_string_lossy().into_owned();
    let (wav, dec) = unigesture_audio::load_speech(file)?; // its errors name the file
    for w in &dec.warnings {
        // the decoder's warnings name the file
        pb.suspend(|| eprintln!("warning: {w}"));
    }
    let wav = if args.start.is_some() || args.end.is_some() { unigesture_generate::trim(&wav, args.start, args.end)? } else { wav };
    let frames = unigesture_features::frames_for(wav.duration_s(), g.fps());
    pb.inc_length(frames as u64);
    let mut writer = if args.stream {
        Some(StreamWriter::create(
            &args.out.join(format!("{stem}_stream.ndjson")),
            g.fps(),
            g.bundle().body_config.pose_dim,
            &g.bundle().meta.face_names,
        )?)
    } else {
        None
    };
    let mut werr = None;
    let gen = g.generate_streaming(&wav, opts, |c| {
        pb.inc((c.end - c.start) as u64);
        if let Some(w) = writer.as_mut() {
            say(
                pb,
                format!(
                    "{stem}: chunk {}/{} frames {}..{} ({:.2}..{:.2} s) at {:.3} s",
                    c.chunk + 1,
                    c.n_chunks,
                    c.start,
                    c.end,
                    c.start as f64 / g.fps(),
                    c.end as f64 / g.fps(),
                    c.elapsed_s
                ),
            );
            if let Err(e) = w.chunk(c) {
                werr.get_or_insert(e);
            }
        }
    })?;
    if let Some(e) = werr {
        return Err(e.into());
    }
    let stream_path = match writer {
        Some(w) => {
            say(pb, format!("{stem}: time to first chunk {:.3} s (total {:.3} s)", gen.timings.first_chunk_s, gen.timings.total_s));
            Some(w.finish(&gen)?)
        }
        None => None,
    };
    let mut meta = bundle_meta(g);
    meta["input"] = json!({
        "path": file.display().to_string(), "container": dec.container, "codec": dec.codec,
        "sample_rate": dec.waveform.sample_rate, "channels": dec.channels, "duration_s": dec.waveform.duration_s(),
        "start_s": args.start, "end_s": args.end, "animated_s": wav.duration_s(),
    });
    style_meta(&mut meta, g, opts);
    meta["seed"] = json!(opts.seed);
    let mut written = write_result(&args.out, &stem, &gen, Some(&wav), meta, out_opts, args.fps)?;
    written.extend(stream_path);
    let viewer = written.iter().find(|p| p.extension().is_some_and(|e| e == "html")).cloned();
    let rt = wav.duration_s() / gen.timings.total_s.max(1e-9);
    say(pb, format!(
        "{}: {:.2} s of audio, {} frames, {} chunks in {:.2} s ({rt:.1}x real time; features {:.2}, face {:.2}, body {:.2}, fusion {:.2} s)\n  {}{}",
        file.display(),
        wav.duration_s(),
        gen.frames,
        gen.n_chunks,
        gen.timings.total_s,
        gen.timings.features_s,
        gen.timings.face_s,
        gen.timings.body_s,
        gen.timings.fusion_s,
        written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join("\n  "),
        viewer.map(|v| format!("\n  viewer: {}", v.display())).unwrap_or_default(),
    ));
    Ok(())
}
