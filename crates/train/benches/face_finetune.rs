//! Cost of fine-tuning the face generator's speech encoder end to end: one training step
//! (forward, backward, Adam) of encoder + face generator on a window batch, printed as a ratio
//! to the face generator alone on cached features of the same width (the same batch, the
//! baseline measured in this process).
//!
//! `cargo bench -p unigesture-train --bench face_finetune` (STEPS=N, BASE=0 to skip the
//! wav2vec2-base-shaped network, BATCH=B for its batch).
//! - tiny: the committed random-weight test checkpoint (hidden 32, 2 layers), tiny generator,
//!   batch 8 × 1.6 s;
//! - base: wav2vec 2.0 base shapes (conv 7 × 512, hidden 768, 12 layers, 12 heads, FF 3072,
//!   random weights), the paper's generator, 4-s windows, feature extractor frozen as in
//!   training. Cost is dominated by the transformer's backward; the frozen conv stack only runs
//!   forward.

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use unigesture_encoders::wav2vec2::{SpeechConfig, SpeechModel};
use unigesture_encoders::{Family, SpeechEncoder};
use unigesture_models::face::{mse_loss, style_one_hot, FaceGeneratorConfig};
use unigesture_train::optim::OptimConfig;
use unigesture_train::tasks::face::encoder::{align_matrix, EncodedFace};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.5
        })
        .collect()
}

/// Seconds per step of encoder + generator, and of the generator alone on `[b, t, width]`.
fn measure(enc: SpeechModel, fc: &FaceGeneratorConfig, b: usize, t: usize, steps: usize) -> (f64, f64) {
    let ad = Device::flex().autodiff();
    let samples = (t as f64 / 30.0 * 16000.0).round() as usize;
    let cfg_frames = {
        let probe = Tensor::<2>::zeros([1, samples], &Device::flex());
        enc.valid().output(probe, None, None).dims()[1]
    };
    let align = Tensor::<2>::from_data(TensorData::new(align_matrix(cfg_frames, t), [t, cfg_frames]), &ad);
    let wave = Tensor::<2>::from_data(TensorData::new(noise(b * samples, 1), [b, samples]), &ad);
    let y = Tensor::<3>::from_data(TensorData::new(noise(b * t * fc.out_dim, 2), [b, t, fc.out_dim]), &ad);
    let style = style_one_hot(&(0..b).map(|i| i % fc.n_styles).collect::<Vec<_>>(), fc.n_styles, &ad).unwrap();
    let optim = OptimConfig::adam(1e-4, 0.9, 0.999);

    let mut opt = optim.build();
    let mut model = Some(EncodedFace { encoder: enc, face: fc.init(&ad) });
    let mut step = || {
        let m = model.take().unwrap();
        let loss = mse_loss(m.forward(wave.clone(), None, align.clone(), style.clone()), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        model = Some(opt.step(optim.lr, m, grads));
    };
    step(); // warm-up
    let t0 = Instant::now();
    for _ in 0..steps {
        step();
    }
    let full = t0.elapsed().as_secs_f64() / steps as f64;

    let feats = Tensor::<3>::from_data(TensorData::new(noise(b * t * fc.audio_dim, 3), [b, t, fc.audio_dim]), &ad);
    let mut opt = optim.build();
    let mut face = Some(fc.init(&ad));
    let mut step = || {
        let f = face.take().unwrap();
        let loss = mse_loss(f.forward(feats.clone(), style.clone()), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &f);
        face = Some(opt.step(optim.lr, f, grads));
    };
    step();
    let t0 = Instant::now();
    for _ in 0..steps {
        step();
    }
    (full, t0.elapsed().as_secs_f64() / steps as f64)
}

fn main() {
    unigesture_io::alloc::keep_freed_memory();
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let dev = Device::flex().autodiff();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/tests/fixtures/wav2vec2_base");
    let tiny = SpeechEncoder::load(&dir, Family::Wav2Vec2, &dev).unwrap();
    let mut fc = FaceGeneratorConfig::tiny();
    fc.audio_dim = tiny.config.hidden_size;
    let m = tiny.model;
    let m = SpeechModel { feature_extractor: m.feature_extractor.no_grad(), ..m };
    let (full, base) = measure(m, &fc, 8, 48, steps * 4);
    println!(
        "tiny encoder + tiny generator, batch 8 × 48 frames: {:.1} ms/step = {:.1}× the generator alone ({:.1} ms)",
        full * 1e3,
        full / base,
        base * 1e3
    );

    if std::env::var("BASE").map(|v| v != "0").unwrap_or(true) {
        let b: usize = std::env::var("BATCH").ok().and_then(|s| s.parse().ok()).unwrap_or(2);
        let cfg: SpeechConfig = serde_json::from_value(serde_json::json!({
            "hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12, "intermediate_size": 3072,
            "conv_dim": [512, 512, 512, 512, 512, 512, 512], "conv_kernel": [10, 3, 3, 3, 3, 2, 2],
            "conv_stride": [5, 2, 2, 2, 2, 2, 2], "conv_bias": false, "feat_extract_norm": "group",
            "num_conv_pos_embeddings": 128, "num_conv_pos_embedding_groups": 16
        }))
        .unwrap();
        let m = SpeechModel::init(&cfg, Family::Wav2Vec2, &dev);
        let m = SpeechModel { feature_extractor: m.feature_extractor.no_grad(), ..m };
        let fc = FaceGeneratorConfig::paper();
        let (full, base) = measure(m, &fc, b, 120, steps);
        println!(
            "wav2vec2-base shapes + paper generator, batch {b} × 120 frames (4 s): {:.2} s/step = {:.0}× the generator alone ({:.1} ms)",
            full,
            full / base,
            base * 1e3
        );
    }
}
