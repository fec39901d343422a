//! Parity with `transformers` on the random-weight fixtures of scripts/make_encoder_fixtures.py:
//! every hidden state must match to max |diff| <= 1e-4.

use std::path::{Path, PathBuf};

use unigesture_encoders::{device, Family, SpeechEncoder};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// (name, shape, values) of every tensor in a reference safetensors file.
fn reference(dir: &Path) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let file = if dir.ends_with("fixtures") { "waveform.safetensors" } else { "reference.safetensors" };
    let bytes = std::fs::read(dir.join(file)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(name, view)| {
            let vals = match view.dtype() {
                safetensors::Dtype::F32 => view
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                safetensors::Dtype::I16 => {
                    view.data().chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]]) as f32).collect()
                }
                d => panic!("unexpected dtype {d:?}"),
            };
            (name, view.shape().to_vec(), vals)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn get<'a>(r: &'a [(String, Vec<usize>, Vec<f32>)], name: &str) -> &'a (String, Vec<usize>, Vec<f32>) {
    r.iter().find(|t| t.0 == name).unwrap_or_else(|| panic!("reference has no {name}"))
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn check_speech(name: &str, family: Family) {
    let dir = fixture(name);
    let r = reference(&dir);
    let w = reference(&fixture(""));
    let wave = &get(&w, "waveform").2;
    let enc = SpeechEncoder::load(&dir, family, &device()).unwrap();
    let (mut hs, last) = enc.hidden_states(wave, enc.num_layers());
    assert_eq!(hs.len(), enc.num_layers() + 1);
    hs.push(last.expect("last_hidden_state"));
    for (i, h) in hs.iter().enumerate() {
        let key = if i <= enc.num_layers() { format!("hidden_states.{i}") } else { "last_hidden_state".into() };
        let (_, shape, want) = get(&r, &key);
        assert_eq!(h.dims().to_vec(), *shape, "{name} layer {i} shape");
        let got = h.clone().into_data().try_into_vec::<f32>().unwrap();
        let d = max_diff(&got, want);
        let scale = want.iter().map(|v| v.abs()).fold(0.0, f32::max);
        println!("{name} {key}: max |diff| = {d:.2e} (max |ref| {scale:.2})");
        assert!(d <= 1e-4, "{name} layer {i}: max |diff| {d} > 1e-4");
    }
}

#[test]
fn wav2vec2_base_parity() {
    check_speech("wav2vec2_base", Family::Wav2Vec2);
}
#[test]
fn wav2vec2_large_parity() {
    check_speech("wav2vec2_large", Family::Wav2Vec2);
}
#[test]
fn hubert_base_parity_from_pytorch_bin() {
    check_speech("hubert_base", Family::Hubert);
}
#[test]
fn hubert_large_parity() {
    check_speech("hubert_large", Family::Hubert);
}
#[test]
fn wavlm_base_parity() {
    check_speech("wavlm_base", Family::WavLm);
}
#[test]
fn wavlm_large_parity() {
    check_speech("wavlm_large", Family::WavLm);
}
