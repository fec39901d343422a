//! `unigesture synth`: write a synthetic corpus in BEAT's exact layout and formats
//! (rules: `unigesture_data::synth`).

use anyhow::Context;
use std::path::PathBuf;
use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules, VoiceDraw};

#[derive(clap::Args)]
pub struct Args {
    /// Output folder (created); takes go to OUT/{speaker id}/{take}.{bvh,json,wav,TextGrid,csv,txt}.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of speakers (BEAT's English speakers 1..=N, at most 30).
    #[arg(long, default_value_t = 2)]
    pub speakers: usize,
    /// Takes per speaker (ids chosen so every split of both schemes is non-empty).
    #[arg(long, default_value_t = 6)]
    pub takes: usize,
    /// Seconds per take.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Random seed: the same seed writes identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// When arm strokes and head nods happen relative to their stressed syllable: `synchronous`
    /// (the default: stroke, then a hold centred on the stressed vowel, so that the ground truth's
    /// motion beats land on audio onsets; this corpus also speaks more slowly with more stressed
    /// syllables, so that beat consistency can read the sync: `SynthRules::synchronous_corpus` in
    /// crates/data; the demo bundle is trained on it) or `reactive` (pulses after the vowel
    /// starts: `SynthRules::default()`, the default before session 18, on which the ground truth's
    /// beat consistency is no higher than an out-of-sync take's).
    #[arg(long, value_enum, default_value_t = Timing::Synchronous)]
    pub gesture_timing: Timing,
    /// Whose voice each take is spoken in: `speaker` (one voice per speaker and seed; another
    /// seed gives the same speakers new voices) or `take` (a new voice for every take: training
    /// audio in many voices).
    #[arg(long, value_enum, default_value_t = Voices::Speaker)]
    pub voices: Voices,
    /// Build the corpus from speech with phone tiers instead of formant speech: SRC/{speaker
    /// id}/NAME.wav with NAME.TextGrid (scripts/speech_corpus.sh writes such a folder), each
    /// given a face from its phones and a body from its prosody (`unigesture_data::synth::speech`).
    #[arg(long, value_name = "SRC", conflicts_with_all = ["speakers", "takes", "seconds", "voices"])]
    pub speech: Option<PathBuf>,
    /// With --speech: the voices share N speaker slots (SRC speaker k becomes speaker
    /// (k - 1) mod N + 1), so that a model with N styles learns from every voice.
    #[arg(long, value_name = "N", requires = "speech")]
    pub fold_speakers: Option<u32>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Voices {
    Speaker,
    Take,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Timing {
    Reactive,
    Synchronous,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = SynthConfig { speakers: args.speakers, takes: args.takes, seconds: args.seconds, seed: args.seed };
    let t0 = std::time::Instant::now();
    let base = match args.gesture_timing {
        Timing::Reactive => SynthRules::default(),
        Timing::Synchronous => SynthRules::synchronous_corpus(),
    };
    let voices = match args.voices {
        Voices::Speaker => VoiceDraw::PerSpeaker,
        Voices::Take => VoiceDraw::PerTake,
    };
    let rules = SynthRules { voices, ..base };
    if let Some(src) = &args.speech {
        let report = unigesture_data::synth::speech::write_speech_corpus(src, &args.out, &rules, args.seed, args.fold_speakers)
            .with_context(|| format!("writing the corpus of {} to {}", src.display(), args.out.display()))?;
        for (path, why) in &report.skipped {
            eprintln!("skipped {}: {why}", path.display());
        }
        println!(
            "wrote {} takes ({:.1} min of speech, {} skipped) in {:.2} s to {}",
            report.takes.len(),
            report.seconds / 60.0,
            report.skipped.len(),
            t0.elapsed().as_secs_f64(),
            args.out.display()
        );
        return Ok(());
    }
    let report =
        write_corpus(&args.out, &cfg, &rules).with_context(|| format!("writing the synthetic corpus to {}", args.out.display()))?;
    println!(
        "wrote {} takes ({} speakers x {} takes x {} s, seed {}) = {} files, {:.1} MB in {:.2} s to {}",
        report.takes.len(),
        cfg.speakers,
        cfg.takes,
        cfg.seconds,
        cfg.seed,
        report.files,
        report.bytes as f64 / 1e6,
        t0.elapsed().as_secs_f64(),
        report.root.display()
    );
    Ok(())
}
