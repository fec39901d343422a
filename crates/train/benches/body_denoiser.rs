//! Body denoiser speed on this CPU, beside baselines.
//!
//! Measures (burn): forward at batch 1 and 2 (paper preset, T = 144 frames + the Z token;
//! Transformer-XL with a 144-frame memory, and the rotary variant), the sampling step (XL
//! forward on conditions prepared once per chunk by `BodyDenoiser::prepare`, as the samplers
//! run it), the tiny preset's forward, and one training step at batch 32 for both presets
//! (memory pass on the previous window, q_sample, forward, Huber loss, backward, AdamW).
//! Baselines:
//! * the PyTorch twin `scripts/torch_body_twin.py` (same network, same steps: its outputs match
//!   `BodyDenoiser` on the same weights, tests/torch_twin.rs) when the Python of `$TORCH_PYTHON`
//!   (default: `python3` on `PATH`) imports torch, with torch held to the thread count burn's
//!   pool uses;
//! * in this process: burn's own `TransformerEncoder` of the same size, the XL layer in its
//!   first formulation (kept below as `reference_xl_layer`) beside the current one, and burn's
//!   `Dropout` beside [`unigesture_models::cpu::elementwise::dropout`].
//!
//! Allocator: mimalloc with freed memory kept in the process (purge delay −1), exactly as the
//! `unigesture` binary sets it up (`unigesture_io::alloc::keep_freed_memory`), so the figures
//! are what users get.
//! burn allocates and frees many large temporaries; giving them back to the kernel and faulting
//! them in again cost ~15–20% of a forward with glibc's defaults and made the paper-size training
//! step 1.6× slower with mimalloc's default purging (2026-12-14: 13.3 s vs 8.5 s).
//! (`MALLOC_*` / `MIMALLOC_*` variables reach the twin through the environment too.)
//!
//! The machine is shared: burn and torch are run in interleaved rounds (burn, torch, burn,
//! torch, …) and every figure is the minimum over rounds of the per-round minimum; the ratios
//! are burn / baseline of those minima. Per-round ratios are printed too, to show the spread.
//! Env: ROUNDS (default 3), ITERS (forward repetitions per round, default 10), TITERS
//! (training steps per round, default 2; the tiny preset runs 3×).
//! `body_profile` (same folder) runs one workload in a loop for `perf`.
//!
//! The denoiser forwards run on the CPU engine (`unigesture_models::cpu::CpuDenoiser`), as the
//! sampling pipeline runs them on the flex device, beside the same network on burn's ops
//! (`burn-ops forward …`). The "part" timings are burn's ops of single layers. The training
//! step runs on the autodiff device (burn's ops) except its memory pass, which is inference.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Instant;

use burn::nn::transformer::{TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::DropoutConfig;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::gelu;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Distribution, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::attention::{merge_heads, rel_shift, relative_encodings, split_heads, CrossLocalAttention, GlobalLayer, LayerKind};
use unigesture_models::body::{BodyCond, BodyDenoiserConfig, BodyNetwork, GlobalAttention};
use unigesture_models::cpu::elementwise::dropout;
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::diffusion::{Denoise, GaussianDiffusion};
use unigesture_train::tasks::body::{body_loss, BodyBatch, PrevWindow};

/// (median, min) in ms of `iters` runs after `warm` runs.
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

/// The XL layer as first written (inference path): one `kv` product sliced (each head split a
/// copy), `(q + v)·W_R R` as an `[H, B·Q, e]` batch then swapped back, the copying relative
/// shift, the scale applied to the `[Q, K]` position scores, the bias expanded to `[B, H, Q, K]`.
fn reference_xl_layer(layer: &GlobalLayer, x: Tensor<3>, memory: Tensor<3>, rel: &Tensor<2>) -> Tensor<3> {
    let [_, q_len, _] = x.dims();
    let keys_in = Tensor::cat(vec![memory, x.clone()], 1);
    let [_, k_len, _] = keys_in.dims();
    let inner = layer.heads * layer.head_dim;
    let q = split_heads(layer.q.forward(x.clone()), layer.heads);
    let kv = layer.kv.forward(keys_in);
    let k = split_heads(kv.clone().slice_dim(2, 0..inner), layer.heads);
    let v = split_heads(kv.slice_dim(2, inner..2 * inner), layer.heads);
    let [l, _] = rel.dims();
    let [b, h, _, e] = q.dims();
    let scale = 1.0 / (e as f64).sqrt();
    let rk = layer.r.as_ref().unwrap().forward(rel.clone()).reshape([l, h, e]).permute([1, 2, 0]);
    let u = layer.u.as_ref().unwrap().val().reshape([1, h, 1, e]);
    let vb = layer.v.as_ref().unwrap().val().reshape([1, h, 1, e]);
    let qv = (q.clone() + vb).swap_dims(0, 1).reshape([h, b * q_len, e]);
    let full = qv.matmul(rk).reshape([h, b, q_len, l]).swap_dims(0, 1);
    let bd = rel_shift(full, k_len).mul_scalar(scale).expand([b, h, q_len, k_len]);
    let options = AttentionModuleOptions { scale: Some(scale), softcap: None, is_causal: false };
    let attn = layer.o.forward(merge_heads(attention(q + u, k, v, None, Some(bd), options)));
    let hh = layer.norm1.forward(x + attn);
    let ff = layer.ff2.forward(gelu(layer.ff1.forward(hh.clone())));
    layer.norm2.forward(hh + ff)
}

/// Figures of one round: name -> min ms.
type Round = BTreeMap<String, f64>;

fn forward_cond(cfg: &BodyDenoiserConfig, b: usize, n: Distribution, device: &Device) -> (Tensor<3>, BodyCond) {
    let t = cfg.chunk_len;
    let x = Tensor::<3>::random([b, t, cfg.pose_dim], n, device);
    let cond = BodyCond::new(
        Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, device),
        one_hot(b, cfg.n_styles, device),
        Tensor::<3>::random([b, t, cfg.audio_dim], n, device),
    );
    (x, cond)
}

fn burn_round(iters: usize, titers: usize, first: bool) -> Round {
    let device = Device::flex();
    let n = Distribution::Normal(0.0, 1.0);
    let mut r = Round::new();
    let mut put = |name: String, (med, min): (f64, f64)| {
        println!("RESULT burn {name} median_ms={med:.2} min_ms={min:.2}");
        r.insert(name, min);
    };

    // In-process baseline: burn's TransformerEncoder, same size, 145 tokens.
    let enc = TransformerEncoderConfig::new(256, 1024, 8, 8).init(&device);
    for b in [1usize, 2] {
        let x = Tensor::<3>::random([b, 145, 256], n, &device);
        put(
            format!("encoder bs={b}"),
            time(2, iters, || {
                let _: f32 = enc.forward(TransformerEncoderInput::new(x.clone())).sum().into_scalar();
            }),
        );
    }

    let presets = [("", BodyDenoiserConfig::paper()), ("tiny ", BodyDenoiserConfig::tiny())];
    for (pname, base) in &presets {
        let kinds: &[GlobalAttention] =
            if pname.is_empty() { &[GlobalAttention::TransformerXl, GlobalAttention::Rotary] } else { &[GlobalAttention::TransformerXl] };
        for &kind in kinds {
            let cfg = base.clone().with_global_attention(kind);
            let model = cfg.init(&device);
            let cpu = CpuDenoiser::new(&model).expect("CPU engine on the flex device");
            let kname = if kind == GlobalAttention::TransformerXl { "xl" } else { "rotary" };
            for b in [1usize, 2] {
                let (x, cond) = forward_cond(&cfg, b, n, &device);
                let mem = cpu.memory(x.clone(), &cond);
                let cond = cond.with_memory(mem);
                let t = vec![500; b];
                put(
                    format!("{pname}forward {kname} bs={b}"),
                    time(2, iters, || {
                        let _: f32 = cpu.forward(x.clone(), &t, &cond).sum().into_scalar();
                    }),
                );
                put(
                    format!("{pname}burn-ops forward {kname} bs={b}"),
                    time(1, iters.div_ceil(2), || {
                        let _: f32 = model.forward(x.clone(), &t, &cond).x0.sum().into_scalar();
                    }),
                );
                if kind == GlobalAttention::TransformerXl {
                    let prepared = cpu.prepare(&cond);
                    put(
                        format!("{pname}sampling_step {kname} bs={b}"),
                        time(2, iters, || {
                            let _: f32 = cpu.denoise(x.clone(), &t, &prepared).sum().into_scalar();
                        }),
                    );
                }
            }
        }
    }

    // Where the forward time goes: the parts, timed alone (8 global layers per forward), and
    // the XL layer's first formulation beside the current one.
    for b in [1usize, 2] {
        let local = CrossLocalAttention::new(8, 6, 0.1);
        let h = Tensor::<3>::random([b, 144, 256], n, &device);
        put(
            format!("part cross-local bs={b}"),
            time(2, iters, || {
                let _: f32 = local.forward(h.clone()).sum().into_scalar();
            }),
        );
        let seq = Tensor::<3>::random([b, 145, 256], n, &device);
        let mem = Tensor::<3>::random([b, 144, 256], n, &device);
        let rel = relative_encodings(145, 289, 256, &device);
        let xl = GlobalLayer::new(LayerKind::TransformerXl, 256, 8, 32, 1024, 0.1, &device);
        if first {
            let d: f32 = (xl.forward(seq.clone(), Some(mem.clone()), Some(&rel)) - reference_xl_layer(&xl, seq.clone(), mem.clone(), &rel))
                .abs()
                .max()
                .into_scalar();
            println!("CHECK XL layer current vs first formulation bs={b}: max |diff| = {d:.2e}");
        }
        put(
            format!("part xl-layer bs={b}"),
            time(2, iters, || {
                let _: f32 = xl.forward(seq.clone(), Some(mem.clone()), Some(&rel)).sum().into_scalar();
            }),
        );
        put(
            format!("part xl-layer-first-formulation bs={b}"),
            time(2, iters, || {
                let _: f32 = reference_xl_layer(&xl, seq.clone(), mem.clone(), &rel).sum().into_scalar();
            }),
        );
        let cache = xl.prepare(Some(mem.clone()), &rel).unwrap();
        put(
            format!("part xl-layer-prepared bs={b}"),
            time(2, iters, || {
                let _: f32 = xl.forward_prepared(seq.clone(), &cache).sum().into_scalar();
            }),
        );
        let rot = GlobalLayer::new(LayerKind::Rotary, 256, 8, 32, 1024, 0.1, &device);
        put(
            format!("part rotary-layer bs={b}"),
            time(2, iters, || {
                let _: f32 = rot.forward(seq.clone(), None, None).sum().into_scalar();
            }),
        );
    }

    // Dropout on one attention-weight tensor of a batch-32 step ([32, 8, 145, 289]), forward and
    // backward: burn's module vs the fast mask.
    {
        let ad = device.clone().autodiff();
        let layer = DropoutConfig::new(0.1).init();
        let x = Tensor::<4>::random([32, 8, 145, 289], n, &ad).require_grad();
        put(
            "part dropout-burn bs=32".into(),
            time(1, 3, || {
                let _ = layer.forward(x.clone()).sum().backward();
            }),
        );
        put(
            "part dropout-fast bs=32".into(),
            time(1, 3, || {
                let _ = dropout(&layer, x.clone()).sum().backward();
            }),
        );
    }

    // Training step, batch 32, Transformer-XL with memory from the previous window.
    for (pname, cfg) in &presets {
        let ad = device.clone().autodiff();
        let mut model = Some(cfg.init(&ad));
        let mut opt = AdamWConfig::new().init();
        let diffusion = GaussianDiffusion::cosine(1000);
        let b = 32;
        let t = cfg.chunk_len;
        let motion = Tensor::<3>::random([b, t, cfg.pose_dim], n, &ad);
        let prev = Tensor::<3>::random([b, t, cfg.pose_dim], n, &ad);
        let batch = BodyBatch {
            seed: motion.clone().slice_dim(1, 0..cfg.n_seed),
            style: one_hot(b, cfg.n_styles, &ad),
            audio: Tensor::<3>::random([b, t, cfg.audio_dim], n, &ad),
            prev: Some(PrevWindow {
                seed: prev.clone().slice_dim(1, 0..cfg.n_seed),
                motion: prev,
                audio: Tensor::<3>::random([b, t, cfg.audio_dim], n, &ad),
            }),
            motion,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let steps = if pname.is_empty() { titers } else { 3 * titers };
        put(
            format!("{pname}train_step xl bs=32"),
            time(1, steps, || {
                let m = model.take().unwrap();
                let out = body_loss(&m, &diffusion, &batch, &mut rng);
                let grads = GradientsParams::from_grads(out.loss.backward(), &m);
                model = Some(opt.step(3e-5, m, grads));
            }),
        );
    }
    r
}

/// Runs the PyTorch twin once; `None` when it is absent or fails.
fn torch_round(python: &str, iters: usize, titers: usize, threads: usize) -> Option<Round> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/torch_body_twin.py");
    let out = Command::new(python).arg(script).arg(iters.to_string()).arg(titers.to_string()).arg(threads.to_string()).output();
    match out {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            print!("{text}");
            let mut r = Round::new();
            for line in text.lines().filter(|l| l.starts_with("RESULT torch ")) {
                // "RESULT torch forward xl bs=1 median_ms=.. min_ms=..": key is the words between.
                let words: Vec<&str> = line.split_whitespace().collect();
                let key = words[2..words.len() - 2].join(" ");
                let min: f64 = words[words.len() - 1].trim_start_matches("min_ms=").parse().unwrap_or(f64::NAN);
                r.insert(key, min);
            }
            Some(r)
        }
        Ok(out) => {
            println!("PyTorch twin failed: {}", String::from_utf8_lossy(&out.stderr));
            None
        }
        Err(e) => {
            println!("PyTorch twin not run: {e}");
            None
        }
    }
}

/// Minimum over rounds of each figure.
fn min_over(rounds: &[Round]) -> Round {
    let mut m = Round::new();
    for r in rounds {
        for (k, &v) in r {
            let e = m.entry(k.clone()).or_insert(f64::INFINITY);
            *e = e.min(v);
        }
    }
    m
}

fn main() {
    unigesture_io::alloc::keep_freed_memory();
    let rounds = env("ROUNDS", 3);
    let iters = env("ITERS", 10);
    let titers = env("TITERS", 2);
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    println!("burn threads={threads} (rayon pool; torch is set to the same), rounds={rounds}");
    let python = std::env::var("TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let have_torch = Command::new(&python).args(["-c", "import torch"]).output().is_ok_and(|o| o.status.success());
    if !have_torch {
        println!("PyTorch twin skipped: {python} cannot import torch (set TORCH_PYTHON to a Python that can)");
    }
    let (mut burn_rounds, mut torch_rounds) = (Vec::new(), Vec::new());
    for i in 0..rounds {
        println!("-- round {} of {rounds}", i + 1);
        burn_rounds.push(burn_round(iters, titers, i == 0));
        if have_torch {
            if let Some(t) = torch_round(&python, iters, titers, threads) {
                torch_rounds.push(t);
            }
        }
    }
    let burn = min_over(&burn_rounds);
    let torch = min_over(&torch_rounds);
    let get = |r: &Round, k: &str| r.get(k).copied().unwrap_or(f64::NAN);

    println!("-- summary (minimum over {rounds} rounds, ms)");
    for b in [1, 2] {
        let enc = get(&burn, &format!("encoder bs={b}"));
        for name in ["xl", "rotary"] {
            let v = get(&burn, &format!("forward {name} bs={b}"));
            println!("RATIO burn forward {name} bs={b} / burn TransformerEncoder = {:.2} ({v:.1} / {enc:.1})", v / enc);
        }
        let cur = get(&burn, &format!("part xl-layer bs={b}"));
        let old = get(&burn, &format!("part xl-layer-first-formulation bs={b}"));
        let prep = get(&burn, &format!("part xl-layer-prepared bs={b}"));
        println!(
            "PROFILE bs={b}: cross-local {:.2} ms, XL layer (mem 144) {cur:.2} ms (first formulation {old:.2} ms: ratio {:.2}; prepared for sampling {prep:.2} ms), rotary layer {:.2} ms",
            get(&burn, &format!("part cross-local bs={b}")),
            cur / old,
            get(&burn, &format!("part rotary-layer bs={b}"))
        );
    }
    let (db, df) = (get(&burn, "part dropout-burn bs=32"), get(&burn, "part dropout-fast bs=32"));
    println!("PROFILE dropout [32,8,145,289] fwd+bwd: burn Dropout {db:.1} ms, fast mask {df:.1} ms (ratio {:.2})", df / db);
    if torch.is_empty() {
        return;
    }
    let keys = [
        "forward xl bs=1",
        "forward xl bs=2",
        "forward rotary bs=1",
        "forward rotary bs=2",
        "train_step xl bs=32",
        "tiny forward xl bs=1",
        "tiny forward xl bs=2",
        "tiny train_step xl bs=32",
    ];
    for key in keys {
        let (bv, tv) = (get(&burn, key), get(&torch, key));
        let per_round: Vec<String> =
            burn_rounds.iter().zip(&torch_rounds).map(|(b, t)| format!("{:.2}", get(b, key) / get(t, key))).collect();
        println!("RATIO burn/torch {key} = {:.2} (burn {bv:.1} ms, torch {tv:.1} ms; per round {})", bv / tv, per_round.join(" "));
    }
    // The samplers run the prepared step; the twin has no step cache, so this compares the
    // sampling step as each implementation runs it.
    for (key, tkey) in [
        ("sampling_step xl bs=1", "forward xl bs=1"),
        ("sampling_step xl bs=2", "forward xl bs=2"),
        ("tiny sampling_step xl bs=1", "tiny forward xl bs=1"),
        ("tiny sampling_step xl bs=2", "tiny forward xl bs=2"),
    ] {
        let (bv, tv) = (get(&burn, key), get(&torch, tkey));
        println!(
            "RATIO burn {key} (prepared conditions) / torch {tkey} (twin, no step cache) = {:.2} (burn {bv:.1} ms, torch {tv:.1} ms)",
            bv / tv
        );
    }
}
