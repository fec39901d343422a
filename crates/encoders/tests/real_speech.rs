//! Group-norm ("base") checkpoints on real speech at several lengths, against `transformers`
//! (fixtures of scripts/make_encoder_fixtures.py: `real_speech.flac`, 8 s of LibriVox speech,
//! and per model `real_speech.safetensors`, hidden state 0 and `last_hidden_state` of its first
//! 1 s, 3 s and 8 s).
//!
//! The "group" norm normalises each channel of the first conv's output over the whole input,
//! so every output frame depends on every input sample, the ones past the last full encoder
//! frame included: a front end that drops or pads samples shifts every frame, by an amount
//! that shrinks with the length. Checked here through [`SpeechEncoder::hidden_states`] (one
//! pass), the `AudioFeatures` front end of a spec string (one window: what `unigesture
//! features`, `prepare` and generation use) and the same front end in short windows (the
//! norm's statistics then come from the whole file).

use std::path::{Path, PathBuf};

use unigesture_audio::Waveform;
use unigesture_encoders::{device, from_spec, AudioFeatures, ChunkConfig, Family, SpeechEncoder, SpeechFeatures};

const TOL: f32 = 1e-4;
/// (seconds, every n-th frame stored), as the fixture script writes them.
const LENGTHS: [(usize, usize); 3] = [(1, 1), (3, 1), (8, 4)];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn speech() -> Vec<f32> {
    let (wav, _) = unigesture_audio::load_speech(&fixture("real_speech.flac")).unwrap();
    assert_eq!((wav.sample_rate, wav.samples.len()), (16_000, 8 * 16_000));
    wav.samples
}

/// `{secs}s.every{step}.{key}` of a model's reference: `[frames / step, dim]` values.
fn reference(model: &str, secs: usize, step: usize, key: &str) -> Vec<f32> {
    let bytes = std::fs::read(fixture(model).join("real_speech.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let name = format!("{secs}s.every{step}.{key}");
    let v = st.tensor(&name).unwrap_or_else(|_| panic!("{model}: reference has no {name}"));
    v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// Max |got[::step] − want| over rows of `dim` values (`got` holds every frame).
fn max_diff_rows(got: &[f32], want: &[f32], dim: usize, step: usize) -> f32 {
    let frames = got.len() / dim;
    assert_eq!(want.len(), frames.div_ceil(step) * dim, "frame count");
    let mut d = 0f32;
    for (r, row) in want.chunks_exact(dim).enumerate() {
        let g = &got[r * step * dim..(r * step + 1) * dim];
        d = row.iter().zip(g).map(|(a, b)| (a - b).abs()).fold(d, f32::max);
    }
    d
}

fn vals(t: burn::prelude::Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

fn check(model: &str, family: Family) {
    let x = speech();
    let dir = fixture(model);
    let enc = SpeechEncoder::load(&dir, family, &device()).unwrap();
    assert_eq!(enc.config.feat_extract_norm, "group");
    let dim = enc.config.hidden_size;
    let mut failures = Vec::new();
    let mut record = |what: String, d: f32| {
        println!("{what}: max |diff| = {d:.2e}");
        if d > TOL {
            failures.push(format!("{what}: {d:.3e}"));
        }
    };
    for (secs, step) in LENGTHS {
        let w = &x[..secs * 16_000];
        let wav = Waveform::new(w.to_vec(), 16_000);
        let want0 = reference(model, secs, step, "hidden_states.0");
        let want_last = reference(model, secs, step, "last_hidden_state");

        let (hs, last) = enc.hidden_states(w, enc.num_layers());
        record(format!("{model} {secs} s one pass, hidden state 0"), max_diff_rows(&vals(hs[0].clone()), &want0, dim, step));
        record(format!("{model} {secs} s one pass, last"), max_diff_rows(&vals(last.unwrap()), &want_last, dim, step));

        for (suffix, want, key) in [("@0", &want0, "hidden state 0"), ("", &want_last, "last")] {
            let spec = format!("{}:{}{suffix}", family.name(), dir.display());
            let m = from_spec(&spec).unwrap().extract_native(&wav).unwrap();
            record(format!("{model} {secs} s front end, {key}"), max_diff_rows(&m.data, want, dim, step));
        }

        // 2.8-s windows with 1.3 s (65 frames) of context: hidden state 0 (conv stack + the
        // 128-tap positional conv, 64 frames each side) is the one-pass result
        if secs > 2 {
            let enc = SpeechEncoder::load(&dir, family, &device()).unwrap();
            let f = SpeechFeatures::new(enc, Some(0), ChunkConfig { window_s: 2.8, context_s: 1.3 }, model).unwrap();
            let m = f.extract_native(&wav).unwrap();
            record(format!("{model} {secs} s in 2.8-s windows, hidden state 0"), max_diff_rows(&m.data, &want0, dim, step));
        }
    }
    assert!(failures.is_empty(), "beyond {TOL}: {failures:#?}");
}

#[test]
fn wav2vec2_base_real_speech_parity() {
    check("wav2vec2_base", Family::Wav2Vec2);
}

#[test]
fn hubert_base_real_speech_parity() {
    check("hubert_base", Family::Hubert);
}

/// The face fine-tune's path (`SpeechModel::output` on a batch of windows `[B, L]`, each row
/// normalised on its own): row 0, the first second, matches transformers; row 1, the next
/// second, matches a one-pass run on its own (the norm's statistics are per row).
#[test]
fn batched_windows_match_one_pass_per_window() {
    use burn::prelude::{Tensor, TensorData};
    let x = speech();
    for (model, family) in [("wav2vec2_base", Family::Wav2Vec2), ("hubert_base", Family::Hubert)] {
        let enc = SpeechEncoder::load(&fixture(model), family, &device()).unwrap();
        let dim = enc.config.hidden_size;
        let rows: Vec<Vec<f32>> = [&x[..16_000], &x[16_000..32_000]]
            .iter()
            .map(|w| if enc.normalize { unigesture_encoders::wav2vec2::normalize(w) } else { w.to_vec() })
            .collect();
        let wave = Tensor::<2>::from_data(TensorData::new(rows.concat(), [2, 16_000]), &enc.device);
        for (layer, key) in [(Some(0), "hidden_states.0"), (None, "last_hidden_state")] {
            let out = enc.model.output(wave.clone(), layer, None).into_data().try_into_vec::<f32>().unwrap();
            let (r0, r1) = out.split_at(out.len() / 2);
            let d0 = max_diff_rows(r0, &reference(model, 1, 1, key), dim, 1);
            let alone = vals(enc.layer_output_prepared(&rows[1], layer, None));
            let d1 = max_diff_rows(r1, &alone, dim, 1);
            println!("{model} batch of two 1-s windows, {key}: row 0 vs transformers {d0:.2e}, row 1 vs alone {d1:.2e}");
            assert!(d0 <= TOL && d1 <= 1e-5, "{model} {key}: {d0} / {d1}");
        }
    }
}

/// The group norm's whole-file statistics gathered in blocks equal the one-block ones (the
/// merge of block means and centred sums of squares).
#[test]
fn group_stats_do_not_depend_on_the_block_size() {
    let x = speech();
    let enc = SpeechEncoder::load(&fixture("wav2vec2_base"), Family::Wav2Vec2, &device()).unwrap();
    let one = enc.model.group_stats(&x, usize::MAX, &enc.device).unwrap();
    for block in [1000, 7777] {
        let b = enc.model.group_stats(&x, block, &enc.device).unwrap();
        for (what, p, q) in [("mean", &one.mean, &b.mean), ("var", &one.var, &b.var)] {
            for (c, (u, v)) in p.iter().zip(q).enumerate() {
                assert!((u - v).abs() <= 1e-5 * (1.0 + u.abs()), "{what}[{c}] block {block}: {u} vs {v}");
            }
        }
    }
    let large = SpeechEncoder::load(&fixture("wav2vec2_large"), Family::Wav2Vec2, &device()).unwrap();
    assert!(large.model.group_stats(&x, 1000, &large.device).is_none(), "the layer norm keeps no statistics");
}
