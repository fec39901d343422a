//! Diagnostics of a bundle's body denoiser on a prepared cache's test windows, to see where a
//! sampler's output goes wrong (tracker issue 12, "few-step sampling"):
//!
//! 1. per timestep `t`: the mean squared error of the network's `x̂0 = D(x_t, t, c)` against the
//!    clean window, beside the error of the trivial estimate `x_t/√ᾱ_t` (which costs
//!    `(1 − ᾱ_t)/ᾱ_t` per value) and of predicting the mean pose (0 in normalised units), and
//!    the frame-to-frame motion of `x̂0` relative to the clean window's, and how much `x̂0` moves
//!    when `x_t` is made from another window's motion under the same conditions (0: the network
//!    ignores its noisy input at that `t`);
//! 2. single chunks sampled with each sampler under the windows' own conditions (seed = their
//!    first frames, Transformer-XL memory from the clean previous window, as in training): error
//!    against the clean window, per-value standard deviation and frame-to-frame motion relative
//!    to the clean windows'. No chunk chaining, no fusion: the sampler and the network only.
//!
//! ```sh
//! unigesture prepare --data BEAT_DIR --out CACHE --audio-features mel --split beat --fps 30
//! cargo run --release -p unigesture-train --example body_by_t -- BUNDLE CACHE [WINDOWS]
//! ```

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_data::Split;
use unigesture_models::body::{BodyCond, BodyNetwork};
use unigesture_models::bundle::Bundle;
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::diffusion::{gaussian, sample, GaussianDiffusion, Sampler};
use unigesture_models::face::style_one_hot;
use unigesture_train::dataset::{CacheDataset, Stream};

fn scalar(x: Tensor<1>) -> f64 {
    let v: f32 = x.into_scalar();
    v as f64
}

fn mean_sq(a: &Tensor<3>, b: &Tensor<3>) -> f64 {
    scalar((a.clone() - b.clone()).square().mean())
}

/// Mean absolute frame-to-frame difference.
fn motion(x: &Tensor<3>) -> f64 {
    let t = x.dims()[1];
    scalar((x.clone().slice_dim(1, 1..t) - x.clone().slice_dim(1, 0..t - 1)).abs().mean())
}

/// Mean over values of the standard deviation across windows and frames.
fn spread(x: &Tensor<3>) -> f64 {
    let [b, t, d] = x.dims();
    let flat = x.clone().reshape([b * t, d]);
    let mean = flat.clone().mean_dim(0);
    scalar((flat - mean).square().mean_dim(0).sqrt().mean())
}

fn run<N: BodyNetwork>(net: &N, bundle: &Bundle, ds: &CacheDataset, max_windows: usize) -> Result<(), String> {
    let device = Device::flex();
    let cfg = bundle.body_config.clone();
    let (n, ns, d, a) = (cfg.chunk_len, cfg.n_seed, cfg.pose_dim, cfg.audio_dim);
    let h = n - ns;
    let all = ds.pair_windows(Split::Test, n, ns, h);
    let step = all.len().div_ceil(max_windows).max(1);
    let ws: Vec<_> = all.iter().step_by(step).copied().collect();
    let b = ws.len();
    let t3 = |v: Vec<f32>, dim: usize| Tensor::<3>::from_data(TensorData::new(v, [b, n, dim]), &device);
    let prev = t3(ds.stack(&ws, n, 0, Stream::Body), d);
    let prev_audio = t3(ds.stack(&ws, n, 0, Stream::Audio), a);
    let x0 = t3(ds.stack(&ws, n, h, Stream::Body), d);
    let audio = t3(ds.stack(&ws, n, h, Stream::Audio), a);
    let style = style_one_hot(&ds.styles(&ws), cfg.n_styles, &device)
        .map_err(|e| format!("the cache's styles do not fit the bundle's {} styles: {e}", cfg.n_styles))?;
    let memory = net.memory(prev.clone(), &BodyCond::new(prev.clone().slice_dim(1, 0..ns), style.clone(), prev_audio));
    let cond = BodyCond::new(x0.clone().slice_dim(1, 0..ns), style, audio).with_memory(memory);
    let diffusion = GaussianDiffusion::cosine(bundle.meta.diffusion_steps);
    println!("{b} test windows of {n} frames ({ns} seed frames), T = {}", diffusion.num_steps());
    let (gt_motion, gt_spread) = (motion(&x0), spread(&x0));
    println!("clean windows: frame-to-frame motion {gt_motion:.4}, spread {gt_spread:.4} (normalised units)");

    println!("\n1. x̂0 = D(q_sample(x0, t), t, c) per t (mean over 4 noise draws)");
    println!("{:>5} {:>10} {:>12} {:>10} {:>10} {:>12} {:>12}", "t", "ᾱ_t", "mse D", "mse x_t/√ᾱ", "mse mean", "motion/GT", "msd other x");
    let other = Tensor::cat(vec![x0.clone().slice_dim(0, 1..b), x0.clone().slice_dim(0, 0..1)], 0);
    let prepared = net.prepare(&cond);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for t in [0usize, 1, 2, 5, 10, 20, 50, 100, 150, 200, 300, 400, 500, 600, 700, 800, 900, 950, 999] {
        let abar = diffusion.alphas_cumprod[t];
        let (mut m_d, mut m_triv, mut mo, mut sens) = (0.0, 0.0, 0.0, 0.0);
        let draws = 4;
        for _ in 0..draws {
            let eps = gaussian([b, n, d], &mut rng, &device);
            let x_t = diffusion.q_sample(x0.clone(), &vec![t; b], eps.clone());
            let pred = net.denoise(x_t.clone(), &vec![t; b], &prepared);
            let x_other = diffusion.q_sample(other.clone(), &vec![t; b], eps);
            sens += mean_sq(&net.denoise(x_other, &vec![t; b], &prepared), &pred) / draws as f64;
            m_d += mean_sq(&pred, &x0) / draws as f64;
            m_triv += mean_sq(&x_t.mul_scalar(1.0 / abar.sqrt()), &x0) / draws as f64;
            mo += motion(&pred) / gt_motion / draws as f64;
        }
        let m_mean = scalar(x0.clone().square().mean());
        println!("{t:>5} {abar:>10.3e} {m_d:>12.4e} {m_triv:>10.3e} {m_mean:>10.4} {mo:>12.3} {sens:>12.4e}");
    }

    println!("\n2. one chunk per window, sampled under its own conditions (seed 7)");
    println!("{:>16} {:>10} {:>12} {:>10}", "sampler", "mse vs GT", "spread/GT", "motion/GT");
    let samplers = [
        ("ddpm", Sampler::Ddpm),
        ("ddim-1000 η=0", Sampler::ddim(1000, 0.0)),
        ("ddim-200 η=1", Sampler::ddim(200, 1.0)),
        ("ddim-50 η=1", Sampler::ddim(50, 1.0)),
        ("ddim-50 η=0", Sampler::ddim(50, 0.0)),
        ("ddim-10 η=0", Sampler::ddim(10, 0.0)),
        ("ddim-2 η=0", Sampler::ddim(2, 0.0)),
    ];
    for (name, s) in samplers {
        let Some(scheduler) = s.scheduler(&diffusion) else { continue };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x_t = gaussian([b, n, d], &mut rng, &device);
        let out = sample(net, scheduler.as_ref(), &cond, x_t, Some(&mut rng));
        println!("{name:>16} {:>10.4} {:>12.3} {:>10.3}", mean_sq(&out, &x0), spread(&out) / gt_spread, motion(&out) / gt_motion);
    }
    Ok(())
}

fn main() {
    if let Err(e) = body_by_t() {
        eprintln!("body_by_t: {e}");
        std::process::exit(1);
    }
}

fn body_by_t() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: body_by_t BUNDLE CACHE [WINDOWS]".into());
    }
    let device = Device::flex();
    let bundle = Bundle::load(Path::new(&args[1]), &device).map_err(|e| e.to_string())?;
    let ds = CacheDataset::open(Path::new(&args[2])).map_err(|e| e.to_string())?;
    let max_windows = match args.get(3) {
        Some(w) => w.parse().map_err(|_| format!("WINDOWS must be a number, got {w:?}"))?,
        None => 64,
    };
    let (cs, bs) = (ds.stats_of(Stream::Body), &bundle.body_stats);
    let diff = cs.mean.iter().zip(&bs.mean).chain(cs.std.iter().zip(&bs.std)).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    println!("cache vs bundle body stats: max |difference| {diff:.2e}");
    match CpuDenoiser::new(&bundle.body) {
        Some(cpu) => run(&cpu, &bundle, &ds, max_windows),
        None => run(&bundle.body, &bundle, &ds, max_windows),
    }
}
