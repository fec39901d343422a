//! `unigesture prepare`: a BEAT folder → a training cache (per-take body / face / audio-feature
//! arrays, meta.json with splits and the style table, train-split statistics). Resumable: run it
//! again to complete an interrupted cache; parallel over takes.

use std::path::PathBuf;

use anyhow::Context;
use unigesture_data::{Split, SplitScheme};
use unigesture_train::prepare::{prepare, PrepareOptions};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset folder (BEAT layout, e.g. the output of `unigesture synth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Cache folder to write (or complete).
    #[arg(long)]
    pub out: PathBuf,
    /// Audio features: mel | wav2vec2:DIR | hubert:DIR | wavlm:DIR | whisper:DIR (optionally @LAYER).
    #[arg(long, default_value = "mel")]
    pub audio_features: String,
    /// Split rule: beat (BEAT's own) or paper (8:1:1).
    #[arg(long, default_value = "beat")]
    pub split: String,
    /// Motion frame rate.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub device: super::device::DeviceArg,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let split: SplitScheme = args.split.parse().map_err(anyhow::Error::msg)?;
    let features = crate::cmd::train::audio_front_end(&args.audio_features, &args.device.one("prepare")?)?;
    let mut o = PrepareOptions::new(&args.data, &args.out);
    o.split = split;
    o.fps = args.fps;
    o.jobs = args.jobs;
    o.show_progress = !args.quiet;
    let r = prepare(&o, features.as_ref()).with_context(|| format!("preparing {} into {}", args.data.display(), args.out.display()))?;
    for p in &r.index_problems {
        eprintln!("index: {p}");
    }
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    for s in &r.meta.skipped {
        eprintln!("skipped {}: {}", s.id, s.reason);
    }
    let m = &r.meta;
    let count = |s: Split| m.takes_of(s).count();
    let hours = r.frames as f64 / m.fps / 3600.0;
    println!(
        "cache {}: {} takes ({} computed, {} reused, {} skipped), {:.2} h at {} fps; train/val/test {}/{}/{} takes ({} split); \
         features {} ({}-d); {} styles; {:.1} s",
        args.out.display(),
        m.takes.len(),
        r.written,
        r.reused,
        m.skipped.len(),
        hours,
        m.fps,
        count(Split::Train),
        count(Split::Val),
        count(Split::Test),
        m.split_scheme,
        m.audio_features,
        m.dims.audio,
        m.styles.len(),
        r.seconds
    );
    Ok(())
}
