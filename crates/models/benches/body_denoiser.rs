//! Body denoiser speed (paper preset) on this CPU, beside baselines.
//!
//! Measures: forward at batch 1 and 2 (T = 144 frames + the Z token; Transformer-XL with a
//! 144-frame memory, and the rotary variant), and one training step at batch 32 (memory pass on
//! the previous window, q_sample, forward, Huber loss, backward, AdamW).
//! Baselines: burn's own `TransformerEncoder` of the same size (8 layers, 256, 8 heads, FF 1024,
//! post-norm) on the same 145-token sequence, in this process; and the PyTorch twin
//! `scripts/torch_body_twin.py` when `/work/venv-torch/bin/python` (or `$TORCH_PYTHON`) exists,
//! run right after the burn measurements. Figures are medians and minima (the minimum is the steadier figure on a shared machine); ratios
//! are burn / baseline.
//! Env: ITERS (forward repetitions, default 10), TITERS (training steps, default 2).

use std::process::Command;
use std::time::Instant;

use burn::nn::transformer::{TransformerEncoderConfig, TransformerEncoderInput};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::attention::{relative_encodings, CrossLocalAttention, GlobalLayer, LayerKind};
use unigesture_models::body::{BodyCond, BodyDenoiserConfig, GlobalAttention};
use unigesture_models::diffusion::{body_loss, BodyBatch, GaussianDiffusion, PrevWindow};

fn time<F: FnMut()>(warm: usize, iters: usize, mut f: F) -> (f64, f64) {
    for _ in 0..warm {
        f();
    }
    let mut ts: Vec<f64> = (0..iters)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (ts[ts.len() / 2], ts[0])
}

fn one_hot(b: usize, s: usize, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..b * s).map(|i| if i % s == (i / s) % s { 1.0 } else { 0.0 }).collect();
    Tensor::<2>::from_data(TensorData::new(v, [b, s]), device)
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    let iters = env("ITERS", 10);
    let titers = env("TITERS", 2);
    let device = Device::flex();
    let n = Distribution::Normal(0.0, 1.0);
    // (name, median ms, min ms)
    let mut results: Vec<(String, f64, f64)> = Vec::new();

    // In-process baseline: burn's TransformerEncoder, same size, 145 tokens.
    let enc = TransformerEncoderConfig::new(256, 1024, 8, 8).init(&device);
    for b in [1usize, 2] {
        let x = Tensor::<3>::random([b, 145, 256], n, &device);
        let (med, min) = time(2, iters, || {
            let _: f32 = enc.forward(TransformerEncoderInput::new(x.clone())).sum().into_scalar();
        });
        println!("RESULT burn baseline-encoder bs={b} median_ms={med:.2} min_ms={min:.2}");
        results.push((format!("encoder bs={b}"), med, min));
    }

    for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
        let cfg = BodyDenoiserConfig::paper().with_global_attention(kind);
        let model = cfg.init(&device);
        for b in [1usize, 2] {
            let x = Tensor::<3>::random([b, 144, cfg.pose_dim], n, &device);
            let cond = BodyCond::new(
                Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, &device),
                one_hot(b, cfg.n_styles, &device),
                Tensor::<3>::random([b, 144, cfg.audio_dim], n, &device),
            );
            let mem = model.memory(x.clone(), &cond);
            let cond = cond.with_memory(mem);
            let t = vec![500; b];
            let (med, min) = time(2, iters, || {
                let _: f32 = model.forward(x.clone(), &t, &cond).x0.sum().into_scalar();
            });
            let name = match kind {
                GlobalAttention::TransformerXl => "xl",
                GlobalAttention::Rotary => "rotary",
            };
            println!("RESULT burn forward {name} bs={b} median_ms={med:.2} min_ms={min:.2}");
            results.push((format!("forward {name} bs={b}"), med, min));
        }
    }

    // Where the forward time goes: the parts, timed alone (8 global layers per forward).
    for b in [1usize, 2] {
        let local = CrossLocalAttention::new(8, 6, 0.1);
        let h = Tensor::<3>::random([b, 144, 256], n, &device);
        let (ml, _) = time(2, iters, || {
            let _: f32 = local.forward(h.clone()).sum().into_scalar();
        });
        let seq = Tensor::<3>::random([b, 145, 256], n, &device);
        let mem = Tensor::<3>::random([b, 144, 256], n, &device);
        let rel = relative_encodings(145, 289, 256, &device);
        let xl = GlobalLayer::new(LayerKind::TransformerXl, 256, 8, 32, 1024, 0.1, &device);
        let (mx, _) = time(2, iters, || {
            let _: f32 = xl.forward(seq.clone(), Some(mem.clone()), Some(&rel)).sum().into_scalar();
        });
        let rot = GlobalLayer::new(LayerKind::Rotary, 256, 8, 32, 1024, 0.1, &device);
        let (mr, _) = time(2, iters, || {
            let _: f32 = rot.forward(seq.clone(), None, None).sum().into_scalar();
        });
        println!("PROFILE bs={b}: cross-local {ml:.2} ms, one XL layer (mem 144) {mx:.2} ms, one rotary layer {mr:.2} ms");
    }

    // Training step, batch 32, Transformer-XL with memory from the previous window.
    {
        let ad = device.clone().autodiff();
        let cfg = BodyDenoiserConfig::paper();
        let mut model = Some(cfg.init(&ad));
        let mut opt = AdamWConfig::new().init();
        let diffusion = GaussianDiffusion::cosine(1000);
        let b = 32;
        let motion = Tensor::<3>::random([b, 144, cfg.pose_dim], n, &ad);
        let prev = Tensor::<3>::random([b, 144, cfg.pose_dim], n, &ad);
        let batch = BodyBatch {
            seed: motion.clone().slice_dim(1, 0..cfg.n_seed),
            style: one_hot(b, cfg.n_styles, &ad),
            audio: Tensor::<3>::random([b, 144, cfg.audio_dim], n, &ad),
            prev: Some(PrevWindow {
                seed: prev.clone().slice_dim(1, 0..cfg.n_seed),
                motion: prev,
                audio: Tensor::<3>::random([b, 144, cfg.audio_dim], n, &ad),
            }),
            motion,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (med, min) = time(1, titers, || {
            let m = model.take().unwrap();
            let out = body_loss(&m, &diffusion, &batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &m);
            model = Some(opt.step(3e-5, m, grads));
        });
        println!("RESULT burn train_step xl bs=32 median_ms={med:.1} min_ms={min:.1}");
        results.push(("train_step xl bs=32".into(), med, min));
    }

    // Ratios to the in-process baseline.
    for b in [1, 2] {
        let base = results.iter().find(|r| r.0 == format!("encoder bs={b}")).unwrap().clone();
        for name in ["xl", "rotary"] {
            let v = results.iter().find(|r| r.0 == format!("forward {name} bs={b}")).unwrap();
            println!("RATIO burn forward {name} bs={b} / burn TransformerEncoder = {:.2} (median), {:.2} (min)", v.1 / base.1, v.2 / base.2);
        }
    }

    // PyTorch twin on the same machine, right after.
    let python = std::env::var("TORCH_PYTHON").unwrap_or_else(|_| "/work/venv-torch/bin/python".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/torch_body_twin.py");
    if !std::path::Path::new(&python).exists() {
        println!("PyTorch twin skipped: {python} not found (set TORCH_PYTHON)");
        return;
    }
    match Command::new(&python).arg(script).arg(iters.to_string()).arg(titers.to_string()).output() {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            print!("{text}");
            for line in text.lines().filter(|l| l.starts_with("RESULT torch ")) {
                // "RESULT torch forward xl bs=1 median_ms=..": key is the words between.
                let words: Vec<&str> = line.split_whitespace().collect();
                let key = words[2..words.len() - 2].join(" ");
                let med: f64 = words[words.len() - 2].trim_start_matches("median_ms=").parse().unwrap_or(f64::NAN);
                let min: f64 = words[words.len() - 1].trim_start_matches("min_ms=").parse().unwrap_or(f64::NAN);
                if let Some(r) = results.iter().find(|r| r.0 == key) {
                    println!(
                        "RATIO burn/torch {key} = {:.2} median (burn {:.1} ms, torch {:.1} ms), {:.2} min (burn {:.1}, torch {:.1})",
                        r.1 / med, r.1, med, r.2 / min, r.2, min
                    );
                }
            }
        }
        Ok(out) => println!("PyTorch twin failed: {}", String::from_utf8_lossy(&out.stderr)),
        Err(e) => println!("PyTorch twin not run: {e}"),
    }
}
