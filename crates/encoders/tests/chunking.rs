//! Long audio: chunked extraction against one pass, and the spec / error surface.

use std::path::{Path, PathBuf};

use unigesture_audio::Waveform;
use unigesture_encoders::{
    device, from_spec, AudioFeatures, ChunkConfig, EncoderError, Family, FeatureError, SpeechEncoder, SpeechFeatures, WhisperEncoder,
    WhisperFeatures,
};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn base_wave() -> Vec<f32> {
    let bytes = std::fs::read(fixture("waveform.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let v = st.tensor("waveform").unwrap();
    v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// `reps` varied copies of the 3-s fixture waveform (reversed, scaled), so no two windows agree.
fn long_wave(reps: usize) -> Vec<f32> {
    let w = base_wave();
    let mut out = Vec::new();
    for r in 0..reps {
        let gain = 1.0 - 0.15 * r as f32;
        if r % 2 == 0 {
            out.extend(w.iter().map(|v| v * gain));
        } else {
            out.extend(w.iter().rev().map(|v| v * gain));
        }
    }
    out
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn vals(t: burn::prelude::Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// Hidden state 0 has a receptive field of the conv stack + the 128-tap positional conv
/// (64 frames each side): with 1.4 s (70 frames) of context, 4-s windows over 12 s of audio
/// give the one-pass result; with 0.2 s of context they do not.
fn check_layer0_chunked(name: &str, family: Family) {
    let x = long_wave(4);
    let wav = Waveform::new(x.clone(), 16_000);
    let one_pass = vals(SpeechEncoder::load(&fixture(name), family, &device()).unwrap().layer_output(&x, Some(0)));
    let enc = SpeechEncoder::load(&fixture(name), family, &device()).unwrap();
    let n_frames = enc.config.frames_for_samples(x.len());
    let chunked = SpeechFeatures::new(enc, Some(0), ChunkConfig { window_s: 4.0, context_s: 1.4 }, name).unwrap();
    let m = chunked.extract_native(&wav).unwrap();
    assert_eq!((m.frames, m.dim, m.fps), (n_frames, 32, 50.0));
    let d = max_diff(&m.data, &one_pass);
    println!("{name}: layer 0, 4-s windows with 1.4-s context vs one pass over 12 s: max |diff| = {d:.2e}");
    assert!(d <= 1e-5, "{name}: chunked layer 0 differs from one pass by {d}");

    let enc = SpeechEncoder::load(&fixture(name), family, &device()).unwrap();
    let short_ctx = SpeechFeatures::new(enc, Some(0), ChunkConfig { window_s: 4.0, context_s: 0.2 }, name).unwrap();
    let d_short = max_diff(&short_ctx.extract_native(&wav).unwrap().data, &one_pass);
    println!("{name}: same with 0.2-s context (less than the receptive field): max |diff| = {d_short:.2e}");
    assert!(d_short > 1e-3, "too little context should change layer 0 ({d_short})");

    // the last layer attends over whole windows: report how far 4-s windows are from one pass
    let enc = SpeechEncoder::load(&fixture(name), family, &device()).unwrap();
    let full = vals(enc.layer_output(&x, None));
    let last = SpeechFeatures::new(enc, None, ChunkConfig { window_s: 4.0, context_s: 1.4 }, name).unwrap();
    let d_last = max_diff(&last.extract_native(&wav).unwrap().data, &full);
    println!("{name}: last layer, 4-s windows vs one pass: max |diff| = {d_last:.2e} (attention spans the window only)");
}

#[test]
fn wav2vec2_base_chunked_matches_one_pass_within_receptive_field() {
    check_layer0_chunked("wav2vec2_base", Family::Wav2Vec2);
}

#[test]
fn wavlm_large_chunked_matches_one_pass_within_receptive_field() {
    check_layer0_chunked("wavlm_large", Family::WavLm);
}

/// 66 s through 30-s Whisper windows: every output frame equals the frame of the window that
/// keeps it, computed on its own (indexing and stitching), and the frame count is ceil(n/320).
#[test]
fn whisper_windows_stitch_on_the_frame_grid() {
    let x = long_wave(22); // 66 s
    let wav = Waveform::new(x.clone(), 16_000);
    let f = WhisperFeatures::new(
        WhisperEncoder::load(&fixture("whisper_random"), &device()).unwrap(),
        None,
        ChunkConfig::whisper_default(),
        "whisper:fixture",
    )
    .unwrap();
    let m = f.extract_native(&wav).unwrap();
    let n = x.len().div_ceil(320);
    assert_eq!((m.frames, m.dim), (n, 32));
    let plan = unigesture_encoders::chunk::plan(n, 1500, 250);
    assert!(plan.len() >= 3);
    for span in &plan {
        let s0 = span.window.start * 320;
        let win = vals(f.encoder.layer_output(&x[s0..(s0 + 480_000).min(x.len())], None));
        for &t in &[span.keep.start, (span.keep.start + span.keep.end) / 2, span.keep.end - 1] {
            let j = t - span.window.start;
            let d = max_diff(&m.data[t * 32..(t + 1) * 32], &win[j * 32..(j + 1) * 32]);
            assert!(d == 0.0, "frame {t}: {d}");
        }
    }
}

#[test]
fn spec_strings_and_errors() {
    let dir = fixture("wavlm_base");
    let f = from_spec(&format!("wavlm:{}@1", dir.display())).unwrap();
    assert_eq!((f.dim(), f.native_fps()), (32, 50.0));
    assert!(f.name().starts_with("wavlm:") && f.name().ends_with("@1"));
    // aligned extraction through the trait: exactly the asked frame count
    let wav = Waveform::new(base_wave(), 16_000);
    let m = f.extract(&wav, 90).unwrap();
    assert_eq!((m.frames, m.dim), (90, 32));
    assert!((m.fps - 30.0).abs() < 1e-9);

    let mel = from_spec("mel").unwrap();
    assert_eq!(mel.name(), "mel");
    // `+cmvn`: the same front end normalised per utterance (any front end)
    let cm = from_spec("mel+cmvn").unwrap();
    assert_eq!((cm.name().as_str(), cm.dim()), ("mel+cmvn", 84));
    assert!(!cm.receptive_field().exact, "per-utterance statistics are not a local function of the audio");
    let wcm = from_spec(&format!("wavlm:{}@1+cmvn", dir.display())).unwrap();
    assert!(wcm.name().ends_with("@1+cmvn"), "{}", wcm.name());
    let mw = wcm.extract_native(&wav).unwrap();
    let c0 = mw.column(0);
    let mean = c0.iter().map(|&x| x as f64).sum::<f64>() / c0.len() as f64;
    assert!(mean.abs() < 1e-5, "normalised column mean {mean}");

    // `+ahead=S`: each frame followed by S seconds ahead in 0.1 s blocks; nests with `+cmvn`
    let ah = from_spec("mel+cmvn+ahead=0.40").unwrap();
    assert_eq!((ah.name().as_str(), ah.dim()), ("mel+cmvn+ahead=0.4", 5 * 84));
    let ahc = from_spec("mel+ahead=0.4+cmvn").unwrap();
    assert_eq!((ahc.name().as_str(), ahc.dim()), ("mel+ahead=0.4+cmvn", 5 * 84));
    let wah = from_spec(&format!("wavlm:{}@1+ahead=0.2", dir.display())).unwrap();
    assert_eq!(wah.dim(), 3 * 32);
    assert_eq!(wah.extract_native(&wav).unwrap().row(0)[..32], f.extract_native(&wav).unwrap().row(0)[..]);

    let err = |s: &str| from_spec(s).err().unwrap_or_else(|| panic!("{s} should fail"));
    assert!(matches!(err("mel+ahead=0.25"), EncoderError::BadSpec { .. }));
    assert!(matches!(err("mel+ahead="), EncoderError::BadSpec { .. }));
    assert!(matches!(err("+ahead=0.1"), EncoderError::BadSpec { .. }));
    assert!(matches!(err(&format!("wavlm:{}@3", dir.display())), EncoderError::BadSpec { .. }));
    assert!(matches!(err("conformer:/x"), EncoderError::BadSpec { .. }));
    assert!(matches!(err("wavlm"), EncoderError::BadSpec { .. }));
    assert!(matches!(err("wavlm:"), EncoderError::BadSpec { .. }));
    assert!(matches!(err("+cmvn"), EncoderError::BadSpec { .. }));
    let missing = err("wav2vec2:/no/such/folder");
    assert!(missing.to_string().contains("/no/such/folder"), "{missing}");
    // a WavLM folder asked for as HuBERT: model_type mismatch, named
    let wrong = err(&format!("hubert:{}", dir.display()));
    assert!(wrong.to_string().contains("model_type"), "{wrong}");
    // a folder without weights
    let tmp = std::env::temp_dir().join(format!("unigesture-enc-test-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::copy(dir.join("config.json"), tmp.join("config.json")).unwrap();
    let noweights = err(&format!("wavlm:{}", tmp.display()));
    assert!(noweights.to_string().contains("model.safetensors"), "{noweights}");
    // a corrupt weight file
    std::fs::write(tmp.join("model.safetensors"), b"not a safetensors file").unwrap();
    assert!(matches!(err(&format!("wavlm:{}", tmp.display())), EncoderError::Checkpoint { .. }));
    std::fs::remove_dir_all(&tmp).unwrap();

    // audio problems come back as typed FeatureErrors
    let at8k = Waveform::new(vec![0.0; 8000], 8000);
    assert!(matches!(f.extract_native(&at8k), Err(FeatureError::WrongSampleRate { got: 8000, .. })));
    let short = Waveform::new(vec![0.0; 100], 16_000);
    assert!(matches!(f.extract_native(&short), Err(FeatureError::TooShort { needed: 400, .. })));
    let mut nan = base_wave();
    nan[5] = f32::NAN;
    assert!(matches!(f.extract_native(&Waveform::new(nan, 16_000)), Err(FeatureError::NonFinite { index: 5, .. })));
}
