//! `SpeechEncoder::save`: a saved folder loads back to the same network (what a fine-tuned
//! face encoder relies on), and a folder whose weights do not fit its config is named.

use std::path::{Path, PathBuf};

use unigesture_encoders::{device, EncoderError, Family, SpeechEncoder};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn wave() -> Vec<f32> {
    let bytes = std::fs::read(fixture("waveform.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let v = st.tensor("waveform").unwrap();
    v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).take(16_000).collect()
}

fn out(e: &SpeechEncoder, x: &[f32], layer: Option<usize>) -> Vec<f32> {
    e.layer_output(x, layer).into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn saved_encoder_reloads_to_the_same_outputs() {
    let dev = device();
    let x = wave();
    // base (group norm, post-LN) and large (layer norm, pre-LN) layouts; WavLM's extra tensors
    for (name, family) in [("wav2vec2_base", Family::Wav2Vec2), ("wav2vec2_large", Family::Wav2Vec2), ("wavlm_base", Family::WavLm)] {
        let a = SpeechEncoder::load(&fixture(name), family, &dev).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        a.save(tmp.path()).unwrap();
        for f in ["config.json", "preprocessor_config.json", "model.safetensors"] {
            assert!(tmp.path().join(f).is_file(), "{name}: {f} written");
        }
        let b = SpeechEncoder::load(tmp.path(), family, &dev).unwrap();
        assert_eq!(b.normalize, a.normalize);
        assert_eq!(b.config.hidden_size, a.config.hidden_size);
        for layer in [None, Some(1)] {
            assert_eq!(out(&a, &x, layer), out(&b, &x, layer), "{name} layer {layer:?}");
        }
    }
}

#[test]
fn saved_folder_with_a_wrong_shape_is_named() {
    let dev = device();
    let a = SpeechEncoder::load(&fixture("wav2vec2_base"), Family::Wav2Vec2, &dev).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    a.save(tmp.path()).unwrap();
    let cfg_path = tmp.path().join("config.json");
    let mut cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(&cfg_path).unwrap()).unwrap();
    cfg["intermediate_size"] = 48.into();
    std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    let e = SpeechEncoder::load(tmp.path(), Family::Wav2Vec2, &dev).unwrap_err();
    assert!(matches!(e, EncoderError::Checkpoint { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("model.safetensors") && msg.contains("intermediate_dense"), "{msg}");
    // the family is recorded: loading as another family is refused
    cfg["intermediate_size"] = 64.into();
    std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    let e = SpeechEncoder::load(tmp.path(), Family::Hubert, &dev).unwrap_err().to_string();
    assert!(e.contains("config.json") && e.contains("model_type"), "{e}");
}
