//! Real-time factor of the built-in "mel" front end on 60 s of real speech (the parity
//! fixture, 2.99 s of a LibriVox reading, repeated), single thread.
//! Baseline in the same process: the bare 512-point STFT power spectrum (realfft) of the same
//! audio, i.e. the least any log-mel front end must do.
//! Run: `cargo bench -p unigesture-features --bench features`.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use realfft::RealFftPlanner;
use unigesture_audio::Waveform;
use unigesture_features::{AudioFeatures, FeatureCache, MelFeatures};

fn time<F: FnMut()>(mut f: F) -> f64 {
    f();
    let reps = 3;
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() / reps as f64
}

fn main() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/speech.wav");
    let clip = unigesture_audio::decode_file(&p).expect("fixture").waveform;
    let mut samples = Vec::new();
    while samples.len() < 60 * 16_000 {
        samples.extend_from_slice(&clip.samples);
    }
    samples.truncate(60 * 16_000);
    let wav = Waveform::new(samples, 16_000);
    let secs = wav.duration_s();

    let t_stft = time(|| {
        let mut planner = RealFftPlanner::<f64>::new();
        let fft = planner.plan_fft_forward(512);
        let mut inp = fft.make_input_vec();
        let mut out = fft.make_output_vec();
        let mut acc = 0.0;
        for t in 0..wav.samples.len() / 160 {
            let s = t * 160;
            for (j, v) in inp.iter_mut().enumerate() {
                *v = *wav.samples.get(s + j).unwrap_or(&0.0) as f64;
            }
            fft.process(&mut inp, &mut out).unwrap();
            acc += out.iter().map(|c| c.norm_sqr()).sum::<f64>();
        }
        black_box(acc);
    });
    let fx = MelFeatures::default();
    let t_mel = time(|| {
        black_box(fx.extract_native(&wav).unwrap());
    });
    let t_align = time(|| {
        black_box(fx.extract(&wav, 1800).unwrap());
    });
    let dir = std::env::temp_dir().join(format!("unigesture-bench-cache-{}", std::process::id()));
    let cache = FeatureCache::new(&dir);
    cache.get_or_compute(&fx, &wav, 1800).unwrap();
    let t_hit = time(|| {
        black_box(cache.get_or_compute(&fx, &wav, 1800).unwrap());
    });
    let _ = std::fs::remove_dir_all(&dir);
    println!("mel front end on {secs:.0} s of speech (1 thread)");
    println!("  baseline: bare 512-pt STFT power   {:>8.0}x real time", secs / t_stft);
    println!("  mel (84-d, 100 fps, native)        {:>8.0}x real time  ({:.2}x the baseline's time)", secs / t_mel, t_mel / t_stft);
    println!("  mel + align to 30 fps              {:>8.0}x real time", secs / t_align);
    println!("  cache hit (sha256 + read)          {:>8.0}x real time  ({:.3}x the mel time)", secs / t_hit, t_hit / t_mel);
}
