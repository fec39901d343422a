//! Profiling driver (not a figure-printing bench): runs one workload in a loop so that
//! `perf record` can attribute the time. `PROFILE=fwd1|fwd2|train8` (default fwd1), `N` repetitions.
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::body::{BodyCond, BodyDenoiserConfig};
use unigesture_models::diffusion::{body_loss, BodyBatch, GaussianDiffusion, PrevWindow};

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
    let mode = std::env::var("PROFILE").unwrap_or_else(|_| "fwd1".into());
    let reps: usize = std::env::var("N").ok().and_then(|s| s.parse().ok()).unwrap_or(50);
    let device = Device::flex();
    let n = Distribution::Normal(0.0, 1.0);
    let cfg = BodyDenoiserConfig::paper();
    if let Some(b) = mode.strip_prefix("fwd") {
        let b: usize = b.parse().unwrap();
        let model = cfg.init(&device);
        let x = Tensor::<3>::random([b, 144, cfg.pose_dim], n, &device);
        let cond = BodyCond::new(
            Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, &device),
            one_hot(b, cfg.n_styles, &device),
            Tensor::<3>::random([b, 144, cfg.audio_dim], n, &device),
        );
        let mem = model.memory(x.clone(), &cond);
        let cond = cond.with_memory(mem);
        let t0 = std::time::Instant::now();
        let c0 = cpu_ms();
        for _ in 0..reps {
            let _: f32 = model.forward(x.clone(), &[500; 8][..b], &cond).x0.sum().into_scalar();
        }
        println!("{mode}: {:.2} ms/iter wall, {:.2} ms/iter cpu", t0.elapsed().as_secs_f64() * 1e3 / reps as f64, (cpu_ms() - c0) / reps as f64);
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
        for _ in 0..reps {
            let m = model.take().unwrap();
            let out = body_loss(&m, &diffusion, &batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &m);
            model = Some(opt.step(3e-5, m, grads));
        }
        println!("{mode}: {:.1} ms/iter wall, {:.1} ms/iter cpu", t0.elapsed().as_secs_f64() * 1e3 / reps as f64, (cpu_ms() - c0) / reps as f64);
    }
}
