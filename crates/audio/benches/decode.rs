//! Decode + resample speed as a multiple of real time (audio seconds per wall second).
//! Baseline in the same process: hound reading the same WAV bytes into i16 (the cost of just
//! touching the PCM), so the figures also show as ratios to that.
//! Run: `cargo bench -p unigesture-audio --bench decode`.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use unigesture_audio::*;

fn time<F: FnMut()>(mut f: F) -> f64 {
    f(); // warm up
    let reps = 3;
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() / reps as f64
}

fn main() {
    let secs = 60.0;
    let rate = 44_100u32;
    let n = (secs * rate as f64) as usize;
    let spec = hound::WavSpec { channels: 2, sample_rate: rate, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
    let mut cur = std::io::Cursor::new(Vec::new());
    {
        let mut w = hound::WavWriter::new(&mut cur, spec).unwrap();
        let mut s = 1u32;
        for i in 0..n {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let v = (0.3 * (i as f64 * 0.05).sin() * 32767.0) as i16 ^ ((s >> 28) as i16);
            w.write_sample(v).unwrap();
            w.write_sample(v).unwrap();
        }
        w.finalize().unwrap();
    }
    let bytes = cur.into_inner();

    let t_base = time(|| {
        let mut r = hound::WavReader::new(std::io::Cursor::new(&bytes)).unwrap();
        let v: Vec<i16> = r.samples::<i16>().map(|s| s.unwrap()).collect();
        black_box(v);
    });
    let t_dec = time(|| {
        black_box(decode_bytes(bytes.clone(), "bench.wav").unwrap());
    });
    let dec = decode_bytes(bytes.clone(), "bench.wav").unwrap();
    let t_res = time(|| {
        black_box(resample(&dec.waveform, SPEECH_RATE).unwrap());
    });
    let rt = |t: f64| secs / t;
    println!("60 s of 44.1 kHz stereo 16-bit WAV ({:.1} MB)", bytes.len() as f64 / 1e6);
    println!("  baseline hound i16 read        {:>9.0}x real time", rt(t_base));
    println!("  decode + mono mix (symphonia)  {:>9.0}x real time  ({:.2}x the baseline's time)", rt(t_dec), t_dec / t_base);
    println!("  resample 44.1 -> 16 kHz (sinc) {:>9.0}x real time  ({:.2}x the baseline's time)", rt(t_res), t_res / t_base);
    println!("  decode + resample              {:>9.0}x real time", secs / (t_dec + t_res));

    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for name in ["speech.flac", "speech.mp3", "speech_44k_stereo.ogg"] {
        let b = std::fs::read(fx.join(name)).unwrap();
        let d = decode_bytes(b.clone(), name).unwrap();
        let dur = d.waveform.duration_s();
        let t = time(|| {
            for _ in 0..20 {
                let d = decode_bytes(b.clone(), name).unwrap();
                black_box(resample(&d.waveform, SPEECH_RATE).unwrap());
            }
        }) / 20.0;
        println!(
            "  {name:<22} decode + resample {:>7.0}x real time ({:.2}x the baseline's time per audio second)",
            dur / t,
            (t / dur) / (t_base / secs)
        );
    }
}
