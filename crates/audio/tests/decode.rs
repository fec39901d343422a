//! Decoding, mixing, resampling and writing, on generated WAVs, committed compressed fixtures
//! (see tests/fixtures/make_fixtures.py) and real speech from Debian's pocketsphinx-testdata.

use std::path::{Path, PathBuf};

use unigesture_audio::*;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn wav_bytes(spec: hound::WavSpec, frames: &[Vec<f64>]) -> Vec<u8> {
    let mut cur = std::io::Cursor::new(Vec::new());
    {
        let mut w = hound::WavWriter::new(&mut cur, spec).unwrap();
        for f in frames {
            for &s in f {
                match (spec.sample_format, spec.bits_per_sample) {
                    (hound::SampleFormat::Float, _) => w.write_sample(s as f32).unwrap(),
                    (hound::SampleFormat::Int, b) => w.write_sample((s * (1i64 << (b - 1)) as f64).round() as i32).unwrap(),
                }
            }
        }
        w.finalize().unwrap();
    }
    cur.into_inner()
}

/// Frames of a test signal: channel c is a sine of a different frequency, quantisable exactly.
fn signal(n: usize, channels: usize, rate: u32) -> Vec<Vec<f64>> {
    (0..n)
        .map(|i| {
            (0..channels)
                .map(|c| {
                    let t = i as f64 / rate as f64;
                    let v = 0.4 * (2.0 * std::f64::consts::PI * (220.0 * (c + 1) as f64) * t).sin();
                    (v * 4096.0).round() / 4096.0 // exact in every format tested
                })
                .collect()
        })
        .collect()
}

#[test]
fn wav_pcm_and_float_mono_and_stereo() {
    for &(bits, fmt, codec) in &[
        (16u16, hound::SampleFormat::Int, "pcm_s16le"),
        (24, hound::SampleFormat::Int, "pcm_s24le"),
        (32, hound::SampleFormat::Int, "pcm_s32le"),
        (32, hound::SampleFormat::Float, "pcm_f32le"),
    ] {
        for channels in [1u16, 2] {
            let rate = 22_050;
            let frames = signal(2000, channels as usize, rate);
            let spec = hound::WavSpec { channels, sample_rate: rate, bits_per_sample: bits, sample_format: fmt };
            let d = decode_bytes(wav_bytes(spec, &frames), "t.wav").unwrap();
            let what = format!("{bits}-bit {fmt:?} x{channels}");
            assert_eq!(d.container, "wav", "{what}");
            assert_eq!(d.codec, codec, "{what}");
            assert_eq!(d.channels, channels as usize, "{what}");
            assert_eq!(d.bits_per_sample, Some(bits as u32), "{what}");
            assert_eq!(d.waveform.sample_rate, rate, "{what}");
            assert!(d.warnings.is_empty(), "{what}: {:?}", d.warnings);
            assert_eq!(d.waveform.samples.len(), 2000, "{what}");
            for (i, f) in frames.iter().enumerate() {
                let want = f.iter().sum::<f64>() / f.len() as f64;
                let got = d.waveform.samples[i] as f64;
                assert!((got - want).abs() < 1e-6, "{what} sample {i}: {got} vs {want}");
            }
            assert!((d.waveform.duration_s() - 2000.0 / rate as f64).abs() < 1e-12);
        }
    }
}

fn read_ref() -> Waveform {
    let d = decode_file(&fixture("speech_16k.wav")).unwrap();
    assert_eq!((d.waveform.sample_rate, d.channels, d.waveform.samples.len()), (16_000, 1, 16_000));
    d.waveform
}

/// Max normalised cross-correlation of `r[start..end]` against `b[start+lag..end+lag]` over
/// lags in ±max_lag.
fn best_correlation(r: &[f32], start: usize, end: usize, b: &[f32], max_lag: usize) -> (f64, isize) {
    let a = &r[start..end];
    let mut best = (f64::MIN, 0isize);
    for lag in -(max_lag as isize)..=max_lag as isize {
        let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
        for (i, &x) in a.iter().enumerate() {
            let j = (start + i) as isize + lag;
            if j < 0 || j as usize >= b.len() {
                continue;
            }
            let y = b[j as usize] as f64;
            ab += x as f64 * y;
            aa += (x as f64).powi(2);
            bb += y * y;
        }
        let c = ab / (aa * bb).sqrt().max(1e-30);
        if c > best.0 {
            best = (c, lag);
        }
    }
    best
}

#[test]
fn flac_is_lossless() {
    let r = read_ref();
    let d = decode_file(&fixture("speech.flac")).unwrap();
    assert_eq!((d.container.as_str(), d.codec.as_str()), ("flac", "flac"));
    assert_eq!(d.bits_per_sample, Some(16));
    assert_eq!(d.waveform, r);
}

#[test]
fn mp3_decodes_and_resembles_the_source() {
    let r = read_ref();
    let d = decode_file(&fixture("speech.mp3")).unwrap();
    assert_eq!((d.container.as_str(), d.codec.as_str(), d.bits_per_sample), ("mp3", "mp3", None));
    assert_eq!(d.waveform.sample_rate, 16_000);
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);
    // Gapless decoding removes the encoder delay and padding (LAME header): 1 s in, 1 s out.
    assert!((d.waveform.duration_s() - 1.0).abs() < 0.005, "duration {}", d.waveform.duration_s());
    let (c, lag) = best_correlation(&r.samples, 2000, 14000, &d.waveform.samples, 2400);
    assert!(c > 0.9 && lag.abs() <= 2, "correlation {c} at lag {lag} (encoder delay not removed?)");
}

#[test]
fn mp3_named_wav_decodes_with_a_warning() {
    let d = decode_file(&fixture("speech_is_mp3.wav")).unwrap();
    assert_eq!(d.container, "mp3");
    assert_eq!(d.codec, "mp3");
    assert_eq!(d.warnings.len(), 1, "{:?}", d.warnings);
    let w = &d.warnings[0];
    assert!(w.contains("speech_is_mp3.wav") && w.contains("MP3") && w.contains(".wav"), "{w}");
    let m = decode_file(&fixture("speech.mp3")).unwrap();
    assert_eq!(d.waveform, m.waveform);
}

#[test]
fn ogg_vorbis_stereo_44k_loads_as_16k_speech() {
    let r = read_ref();
    let d = decode_file(&fixture("speech_44k_stereo.ogg")).unwrap();
    assert_eq!((d.container.as_str(), d.codec.as_str(), d.channels), ("ogg", "vorbis", 2));
    assert_eq!(d.waveform.sample_rate, 44_100);
    let (w, d2) = load_speech(&fixture("speech_44k_stereo.ogg")).unwrap();
    assert_eq!(d2.channels, 2);
    assert_eq!(w.sample_rate, SPEECH_RATE);
    assert!((w.duration_s() - 1.0).abs() < 0.005, "duration {}", w.duration_s());
    let (c, lag) = best_correlation(&r.samples, 2000, 14000, &w.samples, 800);
    assert!(c > 0.9 && lag.abs() <= 2, "correlation {c} at lag {lag} (encoder delay not removed?)");
}

#[test]
fn bad_input_gives_errors_naming_the_file() {
    let good = std::fs::read(fixture("speech_16k.wav")).unwrap();
    // Data chunk cut in half.
    let e = decode_bytes(good[..good.len() / 2].to_vec(), "cut.wav").unwrap_err();
    assert!(matches!(e, AudioError::Truncated { declared: 16000, .. }), "{e}");
    assert!(e.to_string().contains("cut.wav") && e.to_string().contains("truncated"), "{e}");
    let lenient = decode_bytes_with(good[..good.len() / 2].to_vec(), "cut.wav", DecodeOptions { allow_truncated: true }).unwrap();
    assert!((7900..=8000).contains(&lenient.waveform.samples.len()), "{}", lenient.waveform.samples.len());
    assert!(lenient.warnings.iter().any(|w| w.contains("truncated")), "{:?}", lenient.warnings);
    // Cut inside the header.
    let e = decode_bytes(good[..20].to_vec(), "head.wav").unwrap_err();
    assert!(e.to_string().contains("head.wav"), "{e}");
    // Empty, unsupported, zero-length.
    let e = decode_bytes(Vec::new(), "empty.wav").unwrap_err();
    assert!(matches!(e, AudioError::Empty { .. }) && e.to_string().contains("empty.wav"), "{e}");
    let e = decode_bytes(b"this is not audio at all, just some text".to_vec(), "notes.wav").unwrap_err();
    assert!(matches!(e, AudioError::Unsupported { .. }) && e.to_string().contains("notes.wav"), "{e}");
    let spec = hound::WavSpec { channels: 1, sample_rate: 16000, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
    let e = decode_bytes(wav_bytes(spec, &[]), "zero.wav").unwrap_err();
    assert!(e.to_string().contains("zero.wav"), "{e}");
    // Truncated MP3 and random garbage with an MP3-like first byte: no panic.
    let mp3 = std::fs::read(fixture("speech.mp3")).unwrap();
    for cut in [10, 200, mp3.len() / 2] {
        let _ = decode_bytes(mp3[..cut].to_vec(), "cut.mp3");
    }
    let mut garbage = vec![0xFFu8, 0xFB];
    garbage.extend((0..5000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8));
    let _ = decode_bytes(garbage, "garbage.mp3");
    // Truncated FLAC (STREAMINFO declares the frame count).
    let flac = std::fs::read(fixture("speech.flac")).unwrap();
    let e = decode_bytes(flac[..flac.len() / 2].to_vec(), "cut.flac").unwrap_err();
    assert!(matches!(e, AudioError::Truncated { declared: 16000, .. }) && e.to_string().contains("cut.flac"), "{e}");
    // Corrupted bytes in every fixture: an Ok or a typed error, never a panic.
    let mut rng = 0x2545F4914F6CDD1Du64;
    for name in ["speech_16k.wav", "speech.flac", "speech.mp3", "speech_44k_stereo.ogg"] {
        let orig = std::fs::read(fixture(name)).unwrap();
        for _ in 0..40 {
            let mut b = orig.clone();
            for _ in 0..8 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let i = (rng % b.len() as u64) as usize;
                b[i] = (rng >> 32) as u8;
            }
            if let Err(e) = decode_bytes(b, name) {
                assert!(e.to_string().contains(name), "{e}");
            }
        }
    }
    // A missing file.
    let e = decode_file(Path::new("/nonexistent/dir/take.wav")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/dir/take.wav"), "{e}");
}

#[test]
fn sample_rates_no_audio_uses_are_refused_before_decoding() {
    let good = std::fs::read(fixture("speech_16k.wav")).unwrap();
    // the fmt chunk's sample rate (offset 24 in this file) and byte rate (28) rewritten
    let fmt = good.windows(4).position(|w| w == b"fmt ").unwrap();
    for rate in [0u32, 1, 3_999, 768_001, 4_000_000_000] {
        let mut b = good.clone();
        b[fmt + 12..fmt + 16].copy_from_slice(&rate.to_le_bytes());
        b[fmt + 16..fmt + 20].copy_from_slice(&rate.wrapping_mul(2).to_le_bytes());
        let t0 = std::time::Instant::now();
        let e = decode_bytes(b, "rate.wav").unwrap_err();
        assert!(matches!(e, AudioError::BadSampleRate { rate: r, .. } if r == rate), "{rate} Hz: {e}");
        let msg = e.to_string();
        assert!(msg.contains("rate.wav") && msg.contains(&format!("{rate} Hz")) && msg.contains("4000 to 768000 Hz"), "{msg}");
        assert!(t0.elapsed() < std::time::Duration::from_secs(5), "{rate} Hz took {:?}", t0.elapsed());
    }
    // the edges of the range decode
    for rate in [4_000u32, 768_000] {
        let spec = hound::WavSpec { channels: 1, sample_rate: rate, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
        let d = decode_bytes(wav_bytes(spec, &signal(400, 1, rate)), "edge.wav").unwrap();
        assert_eq!(d.waveform.sample_rate, rate);
    }
    // raw PCM streams: the rate and the channel count are bounded before anything is read
    for (rate, ch) in [(0u32, 1usize), (1, 1), (4_000_000_000, 1), (16_000, 0), (16_000, 1 << 20)] {
        let e = unigesture_audio::live::pcm_reader(std::io::empty(), rate, ch, "stdin").unwrap_err();
        assert!(e.to_string().contains("stdin"), "{e}");
    }
}

/// Least-squares fit of `a sin + b cos` at frequency `f`; returns (amplitude, residual RMS).
fn sine_fit(x: &[f32], rate: u32, f: f64, offset: usize) -> (f64, f64) {
    let (mut ss, mut cc, mut sc, mut xs, mut xc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let w = |i: usize| 2.0 * std::f64::consts::PI * f * (i + offset) as f64 / rate as f64;
    for (i, &v) in x.iter().enumerate() {
        let (s, c) = w(i).sin_cos();
        ss += s * s;
        cc += c * c;
        sc += s * c;
        xs += v as f64 * s;
        xc += v as f64 * c;
    }
    let det = ss * cc - sc * sc;
    let a = (xs * cc - xc * sc) / det;
    let b = (xc * ss - xs * sc) / det;
    let res: f64 = x
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let (s, c) = w(i).sin_cos();
            (v as f64 - a * s - b * c).powi(2)
        })
        .sum::<f64>()
        / x.len() as f64;
    ((a * a + b * b).sqrt(), res.sqrt())
}

#[test]
fn resampling_preserves_frequency_and_amplitude() {
    for from in [8_000u32, 22_050, 24_000, 44_100, 48_000] {
        for f in [440.0, 3000.0_f64.min(from as f64 * 0.45)] {
            let n = from as usize; // 1 s
            let x: Vec<f32> = (0..n).map(|i| (0.5 * (2.0 * std::f64::consts::PI * f * i as f64 / from as f64).sin()) as f32).collect();
            let y = resample(&Waveform::new(x, from), SPEECH_RATE).unwrap();
            assert_eq!(y.sample_rate, 16_000);
            assert_eq!(y.samples.len(), 16_000, "{from} Hz: length");
            // Away from the zero-padded edges, the output is the same sine (amplitude and
            // frequency from a free-phase fit) at the same phase (direct comparison: output
            // sample j is the input at time j / 16000 s, no delay).
            let mid = &y.samples[1000..15000];
            let (amp, res) = sine_fit(mid, 16_000, f, 1000);
            assert!((amp - 0.5).abs() < 0.005, "{from} Hz, {f} Hz: amplitude {amp}");
            assert!(res < 2e-3, "{from} Hz, {f} Hz: residual {res}");
            let max_err = mid
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let t = (i + 1000) as f64 / 16_000.0;
                    (v as f64 - 0.5 * (2.0 * std::f64::consts::PI * f * t).sin()).abs()
                })
                .fold(0.0, f64::max);
            assert!(max_err < 5e-3, "{from} Hz, {f} Hz: max error vs the time-aligned sine {max_err}");
        }
        // A tone above the new Nyquist (10 kHz) must be filtered, not folded to 6 kHz.
        if from > 20_000 {
            let x: Vec<f32> =
                (0..from as usize).map(|i| (0.5 * (2.0 * std::f64::consts::PI * 10_000.0 * i as f64 / from as f64).sin()) as f32).collect();
            let y = resample(&Waveform::new(x, from), SPEECH_RATE).unwrap();
            let rms = (y.samples[1000..15000].iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / 14000.0).sqrt();
            assert!(rms < 0.5 / 2f64.sqrt() * 0.01, "{from} Hz: 10 kHz tone leaks at RMS {rms} (> -40 dB)");
        }
    }
    // Same rate is a copy; zero rates are errors.
    let w = Waveform::new(vec![0.1, 0.2], 16_000);
    assert_eq!(resample(&w, 16_000).unwrap(), w);
    assert!(resample(&Waveform::new(vec![0.1], 0), 16_000).is_err());
}

#[test]
fn write_wav_round_trips_16_and_24_bit() {
    let dir = tempfile::tempdir().unwrap();
    let x: Vec<f32> = (0..1234).map(|i| (i as f32 * 0.01).sin() * 0.9).collect();
    let w = Waveform::new(x, 16_000);
    for (bits, tol) in [(16u16, 0.5 / 32768.0), (24, 0.5 / 8388608.0)] {
        let p = dir.path().join(format!("out{bits}.wav"));
        write_wav(&p, &w, bits).unwrap();
        let d = decode_file(&p).unwrap();
        assert_eq!(d.bits_per_sample, Some(bits as u32));
        assert_eq!(d.waveform.samples.len(), w.samples.len());
        for (a, b) in d.waveform.samples.iter().zip(&w.samples) {
            assert!((a - b).abs() <= tol as f32, "{bits}-bit: {a} vs {b}");
        }
    }
    let e = write_wav(&dir.path().join("x.wav"), &w, 8).unwrap_err();
    assert!(e.to_string().contains("x.wav"), "{e}");
    assert!(!dir.path().join("x.wav").exists());
}

#[test]
fn real_speech_from_pocketsphinx_testdata() {
    let Some(p) = unigesture_testkit::file(
        "/usr/share/pocketsphinx/test/data/librivox/sense_and_sensibility_01_austen_64kb-0870.wav",
        "apt-get install pocketsphinx-testdata",
    ) else {
        return;
    };
    let p = p.as_path();
    let (w, d) = load_speech(p).unwrap();
    assert_eq!((d.container.as_str(), d.codec.as_str(), d.channels), ("wav", "pcm_s16le", 1));
    assert_eq!(w.sample_rate, 16_000);
    let mut r = hound::WavReader::open(p).unwrap();
    let want: Vec<f32> = r.samples::<i16>().map(|s| s.unwrap() as f32 / 32768.0).collect();
    assert_eq!(w.samples, want, "16 kHz input passes through unchanged");
    assert!((w.duration_s() - 7.1).abs() < 0.05, "{}", w.duration_s());
    // Resampling it to 44.1 kHz and back is nearly transparent for speech.
    let up = resample(&w, 44_100).unwrap();
    let back = resample(&up, 16_000).unwrap();
    assert_eq!(back.samples.len(), w.samples.len());
    let err: f64 =
        back.samples.iter().zip(&w.samples).skip(800).take(w.samples.len() - 1600).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
    let sig: f64 = w.samples.iter().skip(800).take(w.samples.len() - 1600).map(|a| (*a as f64).powi(2)).sum();
    let snr = 10.0 * (sig / err).log10();
    let (c, lag) = best_correlation(&w.samples, 800, w.samples.len() - 800, &back.samples, 400);
    eprintln!("round trip: SNR {snr:.1} dB, best correlation {c} at lag {lag}");
    assert!(snr > 30.0, "round-trip SNR {snr:.1} dB");
}
