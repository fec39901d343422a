//! `unigesture features AUDIO --encoder SPEC [--fps F] --out FILE.safetensors`
//!
//! Decodes the audio (any supported format, mono, 16 kHz), runs the front end named by
//! `--encoder` (`mel`, `wav2vec2:DIR[@LAYER]`, `hubert:DIR[@LAYER]`, `wavlm:DIR[@LAYER]`,
//! `whisper:DIR|FILE.bin[@LAYER]`) and writes one safetensors file in the format of
//! `unigesture_features::write_features` (tensor `features` `[frames, dim]` f32, metadata
//! `fps`, `extractor`), readable back with `read_features`.
//! With `--fps`, the features are aligned to `floor(duration · fps)` frames (linear
//! interpolation, align-corners); without it they stay at the encoder's native rate.

use std::path::PathBuf;

use anyhow::{bail, Context};
use unigesture_features::{frames_for, write_features, AudioFeatures};

#[derive(clap::Args)]
pub struct Args {
    /// Speech audio file (WAV, FLAC, MP3, OGG; any rate, mixed to mono, resampled to 16 kHz).
    pub audio: PathBuf,
    /// Front end: mel | wav2vec2:DIR[@LAYER] | hubert:DIR[@LAYER] | wavlm:DIR[@LAYER] | whisper:DIR|FILE.bin[@LAYER]
    #[arg(long, default_value = "mel")]
    pub encoder: String,
    /// Output frame rate (e.g. 30 for motion); default: the encoder's native rate.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Output file (.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub device: super::device::DeviceArg,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(fps) = args.fps {
        if !(fps.is_finite() && fps > 0.0) {
            bail!("--fps must be a positive number, got {fps}");
        }
    }
    let (wav, _decoded) = unigesture_audio::load_speech(&args.audio).with_context(|| format!("reading audio {}", args.audio.display()))?;
    let front: Box<dyn AudioFeatures> = unigesture_encoders::from_spec_on(&args.encoder, &args.device.one("features")?)
        .with_context(|| format!("loading encoder {:?}", args.encoder))?;
    let t0 = std::time::Instant::now();
    let m = match args.fps {
        Some(fps) => {
            let n = frames_for(wav.duration_s(), fps);
            if n == 0 {
                bail!("{}: audio too short for one frame at {fps} fps", args.audio.display());
            }
            front.extract(&wav, n)
        }
        None => front.extract_native(&wav),
    }
    .with_context(|| format!("computing {} features of {}", front.name(), args.audio.display()))?;
    let secs = t0.elapsed().as_secs_f64();

    write_features(&args.out, &m, &front.name())?;
    println!(
        "{}: {} frames x {} dims at {:.3} fps ({}) in {:.2} s (real-time factor {:.3}) -> {}",
        args.audio.display(),
        m.frames,
        m.dim,
        m.fps,
        front.name(),
        secs,
        secs / wav.duration_s().max(1e-9),
        args.out.display()
    );
    Ok(())
}
