//! End to end: the face generator fine-tuned with a (tiny, random-weight) wav2vec 2.0 encoder
//! on a small synthetic corpus: the loss falls, the encoder changes (its frozen conv stack does
//! not), resume is exact, and the run bundles with its encoder.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::prelude::*;
use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};
use unigesture_encoders::{Family, SpeechEncoder};
use unigesture_features::MelFeatures;
use unigesture_train::bundle::{assemble, Bundle, BundleParts};
use unigesture_train::config::ConfigSource;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::tasks::face::encoder::FaceEncoderConfig;
use unigesture_train::tasks::{body, face, vqvae};
use unigesture_train::trainer::RunOptions;

struct Corpus {
    _tmp: tempfile::TempDir,
    cache: PathBuf,
}

/// 2 speakers × 4 takes × 6 s, prepared once (mel features: the face run ignores them).
fn corpus() -> &'static Corpus {
    static C: OnceLock<Corpus> = OnceLock::new();
    C.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let data = tmp.path().join("beat");
        write_corpus(&data, &SynthConfig { speakers: 2, takes: 4, seconds: 6.0, seed: 5 }, &SynthRules::default()).unwrap();
        let cache = tmp.path().join("cache");
        let mut o = PrepareOptions::new(&data, &cache);
        o.jobs = 2;
        prepare(&o, &MelFeatures::default()).unwrap();
        Corpus { _tmp: tmp, cache }
    })
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/tests/fixtures/wav2vec2_base")
}

fn with_encoder(steps: u64) -> impl Fn(&mut face::FaceTrainConfig) {
    move |c| {
        c.encoder = Some(FaceEncoderConfig::new(format!("wav2vec2:{}", fixture().display())));
        c.train.max_steps = Some(steps);
        c.train.batch = 8;
        c.train.checkpoint_every = 1000;
    }
}

fn values(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn e2e_face_finetune_lowers_the_loss_and_changes_the_encoder() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("face");
    let r = face::train_face(&c.cache, &ConfigSource::Tiny, with_encoder(200), &RunOptions::new(&run)).unwrap();
    let (a, b) = (r.first_loss.unwrap(), r.last_loss.unwrap());
    eprintln!("face+encoder: loss {a:.4} -> {b:.4}, valid {:?}, {:.2} steps/s", r.last_valid_loss, r.steps_per_second());
    assert!(b < 0.85 * a, "loss {a} -> {b}");
    for f in [
        "config.json",
        "model.safetensors",
        "encoder.json",
        "encoder/config.json",
        "encoder/model.safetensors",
        "encoder/preprocessor_config.json",
    ] {
        assert!(run.join(f).is_file(), "{f} in the run folder");
    }
    let dev = Device::flex();
    let start = SpeechEncoder::load(&fixture(), Family::Wav2Vec2, &dev).unwrap();
    let tuned = SpeechEncoder::load(&run.join("encoder"), Family::Wav2Vec2, &dev).unwrap();
    assert!(tuned.normalize);
    let w = |e: &SpeechEncoder| values(e.model.feature_projection.projection.weight.val());
    let d: f32 = w(&start).iter().zip(w(&tuned)).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    assert!(d > 1e-4, "the projection was fine-tuned (max change {d})");
    let q = |e: &SpeechEncoder| values(e.model.encoder.layers[1].attention.q_proj.weight.val());
    assert_ne!(q(&start), q(&tuned), "the transformer was fine-tuned");
    let conv = |e: &SpeechEncoder| e.model.feature_extractor.conv_layers[3].conv.weight.val().into_data().try_into_vec::<f32>().unwrap();
    assert_eq!(conv(&start), conv(&tuned), "the frozen conv feature extractor kept its weights");
    let (_, fc) = unigesture_models::face::FaceGenerator::load(&run, &dev).unwrap();
    assert_eq!(fc.audio_dim, 32, "the generator reads the encoder's width, not the cache's 84 mel features");
}

#[test]
fn e2e_face_finetune_resume_repeats_the_uninterrupted_run() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    face::train_face(&c.cache, &ConfigSource::Tiny, with_encoder(6), &RunOptions::new(tmp.path().join("a"))).unwrap();
    let mut o = RunOptions::new(tmp.path().join("b"));
    o.pause_at_step = Some(3);
    let half = face::train_face(&c.cache, &ConfigSource::Tiny, with_encoder(6), &o).unwrap();
    assert!(half.interrupted && half.steps == 3);
    let mut o = RunOptions::new(tmp.path().join("b"));
    o.resume = true;
    let rest = face::train_face(&c.cache, &ConfigSource::Tiny, with_encoder(6), &o).unwrap();
    assert_eq!((rest.steps, rest.steps_this_run), (6, 3));
    let read = |d: &str| std::fs::read_to_string(tmp.path().join(d).join("losses.csv")).unwrap();
    assert_eq!(read("a"), read("b"), "losses after resume equal the uninterrupted run's");
    let dev = Device::flex();
    let ab = |d: &str| SpeechEncoder::load(&tmp.path().join(d).join("encoder"), Family::Wav2Vec2, &dev).unwrap();
    let (ea, eb) = (ab("a"), ab("b"));
    let w = |e: &SpeechEncoder| values(e.model.encoder.layers[0].feed_forward.intermediate_dense.weight.val());
    let p = |e: &SpeechEncoder| values(e.model.feature_projection.projection.weight.val());
    assert!(w(&ea) == w(&eb) && p(&ea) == p(&eb), "the resumed run ends with the same encoder weights");
    let bytes = |d: &str| std::fs::read(tmp.path().join(d).join("encoder/model.safetensors")).unwrap();
    assert!(bytes("a") == bytes("b"), "equal weights give equal files");
    // Resuming without the encoder (or with another one) is refused.
    let mut o = RunOptions::new(tmp.path().join("b"));
    o.resume = true;
    let e = face::train_face(&c.cache, &ConfigSource::Tiny, |c| c.train.max_steps = Some(8), &o).unwrap_err().to_string();
    assert!(e.contains("`encoder`"), "{e}");
}

#[test]
fn e2e_bundle_carries_the_finetuned_encoder() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    face::train_face(&c.cache, &ConfigSource::Tiny, with_encoder(2), &RunOptions::new(d("face"))).unwrap();
    body::train_body(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(1), &RunOptions::new(d("body"))).unwrap();
    vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(1), &RunOptions::new(d("vq"))).unwrap();
    let dev = Device::flex();
    let parts = BundleParts::new(d("face"), d("body"), d("vq"));
    let b = assemble(&parts, &d("bundle"), &dev).unwrap();
    let info = b.meta.face_encoder.clone().expect("face_encoder in bundle.json");
    assert_eq!((info.family.as_str(), info.layer, info.freeze_feature_encoder), ("wav2vec2", None, true));
    assert_eq!(b.meta.face.audio_features, "wav2vec2:face/encoder");
    assert_eq!(b.meta.face.dims.audio, 32);
    assert_eq!(b.meta.body.audio_features, "mel", "the body keeps the cache's features");
    let fe = b.face_encoder.as_ref().expect("encoder loaded");
    assert_eq!(fe.encoder.config.hidden_size, 32);
    assert!(b.face_audio.stats.mean.iter().all(|&m| m == 0.0) && b.face_audio.stats.std.iter().all(|&s| s == 1.0));
    assert_eq!(
        std::fs::read(d("bundle/face/encoder/model.safetensors")).unwrap(),
        std::fs::read(d("face/encoder/model.safetensors")).unwrap()
    );
    let again = Bundle::load(&d("bundle"), &dev).unwrap();
    assert_eq!(again.meta, b.meta);

    // An encoder whose weights do not fit its config is named.
    let cfg_path = d("bundle/face/encoder/config.json");
    let mut cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cfg_path).unwrap()).unwrap();
    cfg["hidden_size"] = 48.into();
    cfg["num_conv_pos_embedding_groups"] = 16.into();
    std::fs::write(&cfg_path, serde_json::to_string(&cfg).unwrap()).unwrap();
    let e = Bundle::load(&d("bundle"), &dev).unwrap_err().to_string();
    assert!(e.contains("face/encoder/model.safetensors"), "{e}");

    // A face run without an encoder still bundles as before (no face_encoder, cache features).
    face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(1), &RunOptions::new(d("face_mel"))).unwrap();
    let parts = BundleParts { face: d("face_mel"), ..parts };
    let b = assemble(&parts, &d("bundle"), &dev).unwrap();
    assert!(b.meta.face_encoder.is_none() && b.face_encoder.is_none());
    assert_eq!(b.meta.face.audio_features, "mel");
    assert!(!d("bundle/face/encoder").exists(), "a stale encoder folder is removed");
    let json = std::fs::read_to_string(d("bundle/bundle.json")).unwrap();
    assert!(!json.contains("face_encoder"), "{json}");
}

#[test]
fn e2e_prepare_stores_the_waveform_and_recomputes_takes_without_it() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("beat");
    write_corpus(&data, &SynthConfig { speakers: 1, takes: 3, seconds: 3.0, seed: 2 }, &SynthRules::default()).unwrap();
    let cache = tmp.path().join("cache");
    let r = prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    let n = r.meta.takes.len();
    assert!(n >= 2);
    let ds = unigesture_train::dataset::CacheDataset::open(&cache).unwrap();
    for (t, e) in ds.takes.iter().zip(&r.meta.takes) {
        assert_eq!(t.samples(), e.samples);
        assert_eq!(e.samples, (e.frames as f64 / 30.0 * 16000.0).round() as usize);
    }
    // The stored waveform is the take's audio as loaded (16-bit levels).
    let files = unigesture_data::index_dir(&data).unwrap();
    let tf = files.takes.iter().find(|t| t.id.to_string() == r.meta.takes[0].id).unwrap();
    let take = unigesture_data::load_take(tf, 30.0).unwrap();
    let mut got = Vec::new();
    ds.takes[0].wave_into(0, ds.takes[0].samples(), &mut got);
    let err = take.audio.samples.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(err <= 0.5 / 32768.0 + 1e-9, "waveform differs by {err}");
    drop(ds);

    // A take file written without the waveform (an older cache) does not verify: recomputed.
    let p = cache.join(&r.meta.takes[0].file);
    let bytes = std::fs::read(&p).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let keep: Vec<(String, safetensors::tensor::TensorView<'_>)> = st.tensors().into_iter().filter(|(k, _)| k != "wave").collect();
    let old = safetensors::serialize(keep, header.metadata()).unwrap();
    std::fs::write(&p, old).unwrap();
    let e = unigesture_train::dataset::CacheDataset::open(&cache).unwrap_err().to_string();
    assert!(e.contains(&r.meta.takes[0].file) && e.contains("wave"), "{e}");
    let r2 = prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    assert_eq!((r2.written, r2.reused), (1, n - 1));
    assert_eq!(r2.meta, r.meta);
    assert!(unigesture_train::dataset::CacheDataset::open(&cache).is_ok());
}
