//! Whole-pipeline speed: seconds of animation per second of compute (audio → features → face →
//! body diffusion → VQ-VAE fusion → BodyMotion/FaceAnim; export excluded, it is timed in the
//! metadata of every `unigesture generate` run) on a 60 s speech-like input, and peak memory
//! (VmHWM) for a 10-minute input.
//!
//! Configurations:
//! - `paper`: SPEC sizes (face 8×64 attention + TCN; body denoiser 256 wide, 8 layers,
//!   chunks of 144 with 24 seed frames; VQ-VAE 512 channels, 512 codes) with RANDOM weights:
//!   speed does not depend on the weights. Audio features: the built-in mel front end (the
//!   paper's WavLM/wav2vec 2.0 checkpoints cannot be downloaded here; their cost is the
//!   encoders crate's bench).
//! - `tiny`: the committed demo bundle (trained, tiny presets).
//!
//! Samplers: DDIM 10 / 25 / 50 measured. DDPM 1000 is EXTRAPOLATED (the paper config would take
//! many minutes per run): a DDPM step costs one network call like a DDIM step, so
//! `t(DDPM) = t_fixed + 1000 · t_step` with `t_step = (t_body(50) − t_body(10)) / 40` and
//! `t_fixed` the DDIM-10 run's features + face + fusion + (body − 10 · t_step). Set
//! `BENCH_DDPM=1` to run the tiny DDPM for real on 10 s (it prints the measured figure too).
//! Ratios are to the DDIM-10 run of the same configuration, measured in this process.
//!
//! Peak memory: `cargo bench -p unigesture-generate --bench pipeline` re-runs itself as a child
//! process (`--peak CONFIG`) on 600 s of audio with DDIM 10 and reads `VmHWM` from
//! `/proc/self/status` at the end. `BENCH_QUICK=1` skips the paper config's 60 s runs and
//! the peak-memory children (smoke check).

use std::time::Instant;

use unigesture_audio::Waveform;
use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_generate::{embedded, random_bundle, Bundle, GenerateOptions, Generated, Generator, Sampler};
use unigesture_models::body::BodyDenoiserConfig;
use unigesture_models::face::FaceGeneratorConfig;
use unigesture_models::vqvae::VqVaeConfig;

fn speech(seconds: f64) -> Waveform {
    synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), seconds, 11).audio
}

fn paper() -> Generator {
    let b = random_bundle("mel", FaceGeneratorConfig::paper(), BodyDenoiserConfig::paper(), VqVaeConfig::paper(), 30, 1000)
        .expect("paper bundle");
    Generator::new(b).expect("generator")
}

fn tiny() -> Generator {
    let dir = std::env::temp_dir().join(format!("unigesture-bench-demo-{}", &embedded::digest()[..16]));
    embedded::write_bundle_to(&dir).expect("write demo bundle");
    Generator::new(Bundle::load(&dir, &burn::prelude::Device::flex()).expect("load demo bundle")).expect("generator")
}

fn run(g: &Generator, wav: &Waveform, sampler: Sampler) -> Generated {
    g.generate(wav, &GenerateOptions { sampler, ..GenerateOptions::default() }).expect("generate")
}

fn vm_hwm_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let l = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    l.split_whitespace().nth(1)?.parse().ok()
}

fn bench_config(name: &str, g: &Generator, wav: &Waveform) {
    let secs = wav.duration_s();
    println!(
        "\n== {name}: {:.0} s input, {} diffusion steps, chunk {} / seed {}",
        secs,
        g.bundle().meta.diffusion_steps,
        g.bundle().body_config.chunk_len,
        g.bundle().body_config.n_seed
    );
    let mut rows = Vec::new();
    for steps in [10usize, 25, 50] {
        let t0 = Instant::now();
        let r = run(g, wav, Sampler::ddim(steps, 0.0));
        let wall = t0.elapsed().as_secs_f64();
        let t = &r.timings;
        println!(
            "  ddim-{steps:<4} {wall:8.2} s  {:8.2} s anim / s compute   (features {:.2}, face {:.2}, body {:.2}, fusion {:.2}; first chunk {:.2} s; {} chunks)",
            secs / wall,
            t.features_s,
            t.face_s,
            t.body_s,
            t.fusion_s,
            t.first_chunk_s,
            r.n_chunks
        );
        rows.push((steps, wall, r.timings.clone()));
    }
    let (_, w10, t10) = &rows[0];
    let (_, _, t50) = &rows[2];
    let step = (t50.body_s - t10.body_s) / 40.0;
    let fixed = w10 - 10.0 * step;
    let steps_t = g.bundle().meta.diffusion_steps as f64;
    let ddpm = fixed + steps_t * step;
    println!("  ddpm-{:<4} {ddpm:8.2} s  {:8.3} s anim / s compute   (EXTRAPOLATED: fixed {fixed:.2} s + {steps_t} × {:.4} s per step over all chunks)", steps_t as usize, secs / ddpm, step);
    println!("  ratios of compute time to ddim-10 (same process):");
    for (steps, wall, _) in &rows {
        println!("    ddim-{steps:<4} {:6.2}x", wall / w10);
    }
    println!("    ddpm-{:<4} {:6.2}x (extrapolated)", steps_t as usize, ddpm / w10);
}

fn peak(config: &str) {
    let g = if config == "paper" { paper() } else { tiny() };
    let before = vm_hwm_kib().unwrap_or(0);
    let wav = speech(600.0);
    let t0 = Instant::now();
    let r = run(&g, &wav, Sampler::ddim(10, 0.0));
    let wall = t0.elapsed().as_secs_f64();
    let after = vm_hwm_kib().unwrap_or(0);
    println!(
        "  peak {config}: 600 s input, ddim-10, {} frames, {} chunks in {wall:.1} s ({:.2} s anim / s): VmHWM {:.1} MiB (after loading the model: {:.1} MiB)",
        r.frames,
        r.n_chunks,
        600.0 / wall,
        after as f64 / 1024.0,
        before as f64 / 1024.0
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--peak") {
        peak(args.get(i + 1).map(String::as_str).unwrap_or("tiny"));
        return;
    }
    let quick = std::env::var("BENCH_QUICK").is_ok_and(|v| v == "1");
    println!("unigesture-generate pipeline bench (2-core CPU shared with other jobs: figures are noisy; ratios are within one process)");
    let wav = speech(60.0);
    bench_config("tiny (committed demo bundle, trained)", &tiny(), &wav);
    if std::env::var("BENCH_DDPM").is_ok_and(|v| v == "1") {
        let g = tiny();
        let w10 = speech(10.0);
        let t0 = Instant::now();
        let _ = run(&g, &w10, Sampler::Ddpm);
        let wall = t0.elapsed().as_secs_f64();
        println!("  tiny ddpm-{} MEASURED on 10 s: {wall:.2} s ({:.3} s anim / s)", g.bundle().meta.diffusion_steps, 10.0 / wall);
    }
    if !quick {
        bench_config("paper (random weights)", &paper(), &wav);
        let exe = std::env::current_exe().expect("exe");
        for config in ["tiny", "paper"] {
            match std::process::Command::new(&exe).args(["--peak", config]).status() {
                Ok(s) if s.success() => {}
                other => println!("  peak {config}: child failed: {other:?}"),
            }
        }
    }
}
