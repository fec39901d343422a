//! A bundle whose face generator was fine-tuned with a speech encoder: it loads, generates, and
//! its face features come from the bundle's fine-tuned encoder (whole take, chunked path), not
//! from a front end built from the pretrained spec.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use unigesture_data::synth::{synth_take, write_corpus, SynthConfig, SynthRules};
use unigesture_data::TakeId;
use unigesture_encoders::{AudioFeatures, ChunkConfig, Family, SpeechEncoder, SpeechFeatures};
use unigesture_features::MelFeatures;
use unigesture_generate::{Bundle, GenerateOptions, Generator, Sampler};
use unigesture_models::face::style_one_hot;
use unigesture_train::bundle::{assemble, BundleParts};
use unigesture_train::config::ConfigSource;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::tasks::face::encoder::FaceEncoderConfig;
use unigesture_train::tasks::{body, face, vqvae};
use unigesture_train::trainer::RunOptions;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/tests/fixtures/wav2vec2_base")
}

/// Synthetic corpus → cache → face (fine-tuned encoder, a few steps) + body + VQ-VAE → bundle.
fn bundle(root: &Path) -> PathBuf {
    let data = root.join("beat");
    write_corpus(&data, &SynthConfig { speakers: 2, takes: 4, seconds: 6.0, seed: 9 }, &SynthRules::default()).unwrap();
    let cache = root.join("cache");
    prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    let d = |n: &str| root.join(n);
    let spec = format!("wav2vec2:{}", fixture().display());
    face::train_face(
        &cache,
        &ConfigSource::Tiny,
        |c| {
            c.encoder = Some(FaceEncoderConfig::new(spec));
            c.train.max_steps = Some(8);
            c.train.batch = 8;
        },
        &RunOptions::new(d("face")),
    )
    .unwrap();
    body::train_body(&cache, &ConfigSource::Tiny, |c| c.train.max_steps = Some(1), &RunOptions::new(d("body"))).unwrap();
    vqvae::train_vqvae(&cache, &ConfigSource::Tiny, |c| c.train.max_steps = Some(1), &RunOptions::new(d("vq"))).unwrap();
    let parts = BundleParts::new(d("face"), d("body"), d("vq"));
    assemble(&parts, &d("bundle"), &Device::flex()).unwrap();
    d("bundle")
}

#[test]
fn finetuned_face_encoder_bundle_generates_with_its_encoder() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = bundle(tmp.path());
    let g = Generator::load(&dir).unwrap();
    assert!(g.bundle().face_encoder.is_some());
    let wav = synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), 2.0, 4).audio;
    // the networks' face alone (no sampled eyes), to compare with the generator's own output
    let opts = GenerateOptions { sampler: Sampler::ddim(2, 0.0), fusion: false, eyes: false, ..GenerateOptions::default() };
    let out = g.generate(&wav, &opts).unwrap();
    assert_eq!((out.frames, out.face.frames, out.body.frames()), (60, 60, 60));
    assert!(out.face.weights.iter().all(|w| (0.0..=1.0).contains(w)));

    // The face stream is the generator applied to the fine-tuned encoder's features (unscaled).
    let b = g.bundle();
    let tuned = SpeechEncoder::load(&dir.join("face/encoder"), Family::Wav2Vec2, &Device::flex()).unwrap();
    let feats = SpeechFeatures::new(tuned, None, ChunkConfig::default(), "tuned").unwrap().extract(&wav, 60).unwrap();
    let dev = Device::flex();
    let x = Tensor::<3>::from_data(TensorData::new(feats.data, [1, 60, feats.dim]), &dev);
    let y = b.face.forward(x, style_one_hot(&[0], b.face_config.n_styles, &dev).unwrap());
    let mut want = y.into_data().try_into_vec::<f32>().unwrap();
    b.face_stats.denormalise(&mut want).unwrap();
    want.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
    let diff = want.iter().zip(&out.face.weights).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(diff < 1e-5, "face output differs from the fine-tuned encoder's by {diff}");

    // With the pretrained encoder swapped in, the face output changes: generation reads the
    // bundle's own (fine-tuned) weights.
    for f in ["config.json", "model.safetensors", "preprocessor_config.json"] {
        std::fs::copy(fixture().join(f), dir.join("face/encoder").join(f)).unwrap();
    }
    let pre = Generator::new(Bundle::load(&dir, &dev).unwrap()).unwrap().generate(&wav, &opts).unwrap();
    assert_ne!(pre.face.weights, out.face.weights);
    assert_eq!(pre.body_features, out.body_features, "the body keeps its own (mel) features");

    // A wrong-shape encoder checkpoint is named.
    let cfg_path = dir.join("face/encoder/config.json");
    let mut cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cfg_path).unwrap()).unwrap();
    cfg["intermediate_size"] = 40.into();
    std::fs::write(&cfg_path, serde_json::to_string(&cfg).unwrap()).unwrap();
    let e = Generator::load(&dir).err().unwrap().to_string();
    assert!(e.contains("face/encoder/model.safetensors"), "{e}");
}
