//! Profiling driver (not a figure-printing bench): runs one workload in a loop so that
//! `perf record` can attribute the time. `PROFILE=fwd1|fwd2|train8` (default fwd1), `N` repetitions.
//! mimalloc with freed memory kept (`unigesture_io::alloc`), like the `unigesture` binary.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::body::{BodyCond, BodyDenoiserConfig};
use unigesture_models::diffusion::GaussianDiffusion;
use unigesture_train::tasks::body::{body_loss, BodyBatch, PrevWindow};

fn one_hot(b: usize, s: usize, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..b * s).map(|i| if i % s == (i / s) % s { 1.0 } else { 0.0 }).collect();
    Tensor::<2>::from_data(TensorData::new(v, [b, s]), device)
}

/// CPU time of this process so far (ms), from /proc/self/stat (utime + stime, in clock ticks
/// of 10 ms): steadier than wall time on a loaded machine when RAYON_NUM_THREADS=1.
fn cpu_ms() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0) + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    ticks * 10.0
}

fn main() {
    unigesture_io::alloc::keep_freed_memory();
    let mode = std::env::var("PROFILE").unwrap_or_else(|_| "fwd1".into());
    let reps: usize = std::env::var("N").ok().and_then(|s| s.parse().ok()).unwrap_or(50);
    let device = Device::flex();
    let n = Distribution::Normal(0.0, 1.0);
    let cfg = BodyDenoiserConfig::paper();
    if let Some(b) = mode.strip_prefix("fwd") {
        let b: usize = b.parse().unwrap();
        let model = unigesture_models::cpu::CpuDenoiser::new(&cfg.init(&device)).expect("CPU engine on the flex device");
        let x = Tensor::<3>::random([b, 144, cfg.pose_dim], n, &device);
        let cond = BodyCond::new(
            Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, &device),
            one_hot(b, cfg.n_styles, &device),
            Tensor::<3>::random([b, 144, cfg.audio_dim], n, &device),
        );
        let mem = unigesture_models::body::BodyNetwork::memory(&model, x.clone(), &cond);
        let cond = cond.with_memory(mem);
        let t0 = std::time::Instant::now();
        let c0 = cpu_ms();
        for _ in 0..reps {
            let _: f32 = model.forward(x.clone(), &[500; 8][..b], &cond).sum().into_scalar();
        }
        println!(
            "{mode}: {:.2} ms/iter wall, {:.2} ms/iter cpu",
            t0.elapsed().as_secs_f64() * 1e3 / reps as f64,
            (cpu_ms() - c0) / reps as f64
        );
    } else if let Some(b) = mode.strip_prefix("gelu") {
        let b: usize = b.parse().unwrap();
        let x = Tensor::<3>::random([b, 145, 1024], n, &device);
        for _ in 0..3 {
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                let _: f32 = burn::tensor::activation::gelu(x.clone()).sum().into_scalar();
            }
            let a = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                let _: f32 = unigesture_models::cpu::elementwise::gelu(x.clone()).sum().into_scalar();
            }
            let c = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
            println!("{mode}: burn gelu {a:.3} ms, cpu gelu {c:.3} ms");
        }
    } else if let Some(b) = mode.strip_prefix("layer") {
        // The plain-device XL layer alone (paper sizes, memory 144), for perf.
        use unigesture_models::attention::{relative_encodings, GlobalLayer, LayerKind};
        let b: usize = b.parse().unwrap();
        let layer = GlobalLayer::new(LayerKind::TransformerXl, 256, 8, 32, 1024, 0.1, &device);
        let x = Tensor::<3>::random([b, 145, 256], n, &device);
        let mem = Tensor::<3>::random([b, 144, 256], n, &device);
        let rel = relative_encodings(145, 289, 256, &device);
        let t0 = std::time::Instant::now();
        for _ in 0..reps {
            let _: f32 = layer.forward(x.clone(), Some(mem.clone()), Some(&rel)).sum().into_scalar();
        }
        println!("{mode}: {:.2} ms/iter", t0.elapsed().as_secs_f64() * 1e3 / reps as f64);
    } else if let Some(b) = mode.strip_prefix("parts") {
        // Autodiff forward + backward of pieces of one XL layer at batch b.
        use unigesture_models::attention::{rel_shift, relative_encodings, GlobalLayer, LayerKind};
        let _ = rel_shift;
        let b: usize = b.parse().unwrap();
        let ad = device.autodiff();
        let (h, q, k, e) = (8usize, 145usize, 289usize, 32usize);
        let l = q + k;
        let time = |name: &str, f: &mut dyn FnMut()| {
            f();
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                f();
            }
            println!("{name}: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3 / reps as f64);
        };
        let qv = Tensor::<4>::random([b, h, q, e], n, &ad).require_grad();
        let rk = Tensor::<4>::random([1, h, e, l], n, &ad).require_grad();
        time("bd path (matmul + rel_shift) fwd+bwd", &mut || {
            let _ = rel_shift(qv.clone().matmul(rk.clone()), k).sum().backward();
        });
        time("bd gathered fwd+bwd", &mut || {
            let _ = unigesture_models::attention::rel_scores_gathered(qv.clone(), rk.clone(), k).sum().backward();
        });
        let s0 = Tensor::<4>::random([b, h, q, k], n, &ad).require_grad();
        time("softmax fwd+bwd", &mut || {
            let _ = burn::tensor::activation::softmax(s0.clone(), 3).sum().backward();
        });
        time("softmax (exp * 1/sum) fwd+bwd", &mut || {
            let m = s0.clone().detach().max_dim(3);
            let ex = (s0.clone() - m).exp();
            let r = ex.clone().sum_dim(3).recip();
            let _ = (ex * r).sum().backward();
        });
        let kk = Tensor::<4>::random([b, h, k, e], n, &ad).require_grad();
        time("scores matmul fwd+bwd", &mut || {
            let _ = qv.clone().matmul(kk.clone().swap_dims(2, 3)).sum().backward();
        });
        let layer = GlobalLayer::new(LayerKind::TransformerXl, 256, 8, 32, 1024, 0.1, &ad);
        let x = Tensor::<3>::random([b, q, 256], n, &ad).require_grad();
        let mem = Tensor::<3>::random([b, k - q, 256], n, &ad);
        let rel = relative_encodings(q, k, 256, &ad);
        time("xl layer fwd+bwd", &mut || {
            let _ = layer.forward(x.clone(), Some(mem.clone()), Some(&rel)).sum().backward();
        });
        let plain_layer = layer.valid();
        let xp = x.clone().inner();
        let memp = mem.clone().inner();
        let relp = rel.clone().inner();
        time("xl layer plain fwd", &mut || {
            let _: f32 = plain_layer.forward(xp.clone(), Some(memp.clone()), Some(&relp)).sum().into_scalar();
        });
    } else if let Some(b) = mode.strip_prefix("train") {
        let b: usize = b.parse().unwrap();
        let ad = device.autodiff();
        let mut model = Some(cfg.init(&ad));
        let mut opt = AdamWConfig::new().init();
        let diffusion = GaussianDiffusion::cosine(1000);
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
        let t0 = std::time::Instant::now();
        let c0 = cpu_ms();
        let (mut tf, mut tb, mut to) = (0.0, 0.0, 0.0);
        for _ in 0..reps {
            let m = model.take().unwrap();
            let t = std::time::Instant::now();
            let out = body_loss(&m, &diffusion, &batch, &mut rng);
            let _: f32 = out.loss.clone().inner().into_scalar();
            tf += t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let g = out.loss.backward();
            tb += t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let grads = GradientsParams::from_grads(g, &m);
            model = Some(opt.step(3e-5, m, grads));
            to += t.elapsed().as_secs_f64();
        }
        let k = 1e3 / reps as f64;
        println!("{mode}: forward (incl. memory pass) {:.1} ms, backward {:.1} ms, optimizer {:.1} ms", tf * k, tb * k, to * k);
        println!(
            "{mode}: {:.1} ms/iter wall, {:.1} ms/iter cpu",
            t0.elapsed().as_secs_f64() * 1e3 / reps as f64,
            (cpu_ms() - c0) / reps as f64
        );
    }
}
