use super::*;
use crate::body::tests::{random_cond, test_config};
use crate::body::{CondMask, GlobalAttention};
use burn::tensor::Distribution;
use rand::SeedableRng;

fn max_abs_diff(a: &Tensor<3>, b: &Tensor<3>) -> f32 {
    (a.clone() - b.clone()).abs().max().into_scalar()
}

#[test]
fn cosine_schedule_matches_closed_form() {
    let d = GaussianDiffusion::cosine(1000);
    assert_eq!(d.num_steps(), 1000);
    let f = |s: f64| ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
    for t in [0usize, 1, 10, 500, 900, 990] {
        let want = f((t + 1) as f64 / 1000.0) / f(0.0);
        assert!((d.alphas_cumprod[t] - want).abs() < 1e-9 * want.max(1e-3), "t={t}");
    }
    assert!(d.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
    assert!(d.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
    assert!(d.alphas_cumprod[999] < 1e-6 && d.alphas_cumprod[0] > 0.9999);
    assert_eq!(*d.betas.last().unwrap(), 0.999); // the clip
}

#[test]
fn q_sample_closed_form() {
    let device = Device::flex();
    let d = GaussianDiffusion::cosine(1000);
    let x0 = Tensor::<3>::ones([2, 3, 4], &device);
    let eps = Tensor::<3>::ones([2, 3, 4], &device).mul_scalar(2.0);
    let xt: Vec<f32> = d.q_sample(x0, &[0, 600], eps).try_into_vec_as::<f32>().unwrap();
    let want = |t: usize| (d.alphas_cumprod[t].sqrt() + 2.0 * (1.0 - d.alphas_cumprod[t]).sqrt()) as f32;
    assert!((xt[0] - want(0)).abs() < 1e-5 && (xt[12] - want(600)).abs() < 1e-5);
}

#[test]
fn respacing() {
    assert_eq!(respaced_timesteps(1000, 1000), (0..1000).collect::<Vec<_>>());
    let r = respaced_timesteps(1000, 50);
    assert_eq!((r.len(), r[0], r[49]), (50, 0, 999));
    assert!(r.windows(2).all(|w| w[1] > w[0]));
    assert_eq!(respaced_timesteps(1000, 1), vec![999]);
}

/// Trailing spacing ends at T−1 with equal steps of T/S: `[499, 999]` at S = 2 (linspace puts
/// the second visit at t = 0), `[99, 199, …, 999]` at 10; every step at S = T; one step at S = 1.
#[test]
fn trailing_spacing() {
    let tr = |s| Spacing::Trailing.timesteps(1000, s);
    assert_eq!(tr(2), vec![499, 999]);
    assert_eq!(Spacing::Linspace.timesteps(1000, 2), vec![0, 999]);
    assert_eq!(tr(10), (1..=10).map(|i| 100 * i - 1).collect::<Vec<_>>());
    assert_eq!(tr(1000), (0..1000).collect::<Vec<_>>());
    assert_eq!((tr(1), tr(0)), (vec![999], vec![999]));
    let r = Spacing::Trailing.timesteps(7, 3);
    assert!(r.windows(2).all(|w| w[1] > w[0]) && r.last() == Some(&6), "{r:?}");
    let visits = Ddim::with_spacing(&GaussianDiffusion::cosine(1000), 2, 0.0, Spacing::Trailing).timesteps().to_vec();
    assert_eq!(visits, vec![999, 499], "visited from T−1 down");
}

/// DDIM(η = 1, all 1000 steps) equals DDPM: (a) per step, the DDIM update written in
/// `(x̂0, x_t)` has exactly the posterior coefficients and `σ² = β̃_t` (f64, every t);
/// (b) whole trajectories with a real (tiny, untrained) denoiser from the same `x_T`:
/// noise-free mean paths agree, and with noise from identically seeded streams they agree.
#[test]
fn ddim_all_steps_eta_one_equals_ddpm() {
    let d = GaussianDiffusion::cosine(1000);
    for t in 0..1000 {
        let (c0, ct, var) = d.posterior_coefficients(t);
        let prev = (t > 0).then(|| t - 1);
        let (d0, de, sigma) = d.ddim_coefficients(t, prev, 1.0);
        let abar = d.alphas_cumprod[t];
        // x_prev = d0 x0 + de (x_t - √ᾱ x0)/√(1-ᾱ)
        let dx0 = d0 - de * abar.sqrt() / (1.0 - abar).sqrt();
        let dxt = de / (1.0 - abar).sqrt();
        assert!((dx0 - c0).abs() < 1e-9 && (dxt - ct).abs() < 1e-9, "t={t}: {dx0} {c0} {dxt} {ct}");
        assert!((sigma * sigma - var).abs() < 1e-12, "t={t}");
    }
    let device = Device::flex();
    let cfg = test_config(GlobalAttention::TransformerXl);
    let model = cfg.init(&device);
    let cond = random_cond(&cfg, 1, cfg.chunk_len, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let xt = gaussian([1, cfg.chunk_len, cfg.pose_dim], &mut rng, &device);
    let (ddpm, ddim) = (Ddpm::new(&d), Ddim::new(&d, 1000, 1.0));
    let a = sample(&model, &ddpm, &cond, xt.clone(), None);
    let b = sample(&model, &ddim, &cond, xt.clone(), None);
    let scale: f32 = a.clone().abs().max().into_scalar();
    assert!(max_abs_diff(&a, &b) < 1e-4 * scale.max(1.0), "mean paths differ by {}", max_abs_diff(&a, &b));
    let a = sample(&model, &ddpm, &cond, xt.clone(), Some(&mut ChaCha8Rng::seed_from_u64(5)));
    let b = sample(&model, &ddim, &cond, xt.clone(), Some(&mut ChaCha8Rng::seed_from_u64(5)));
    assert!(max_abs_diff(&a, &b) < 1e-3 * scale.max(1.0), "noisy paths differ by {}", max_abs_diff(&a, &b));
    // And DDIM with η = 0 is a different (deterministic) sampler.
    let c = sample(&model, &Ddim::new(&d, 1000, 0.0), &cond, xt, None);
    assert!(max_abs_diff(&a, &c) > 1e-3);
}

#[test]
fn guidance_is_eq5() {
    let device = Device::flex();
    let cfg = test_config(GlobalAttention::TransformerXl);
    let model = cfg.init(&device);
    let t = cfg.chunk_len;
    let cond = random_cond(&cfg, 2, t, &device);
    let x = Tensor::<3>::random([2, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
    let c1 = model.denoise(x.clone(), &[50, 50], &model.prepare(&cond));
    let c2 = model.denoise(x.clone(), &[50, 50], &cond.clone().with_mask(CondMask::drop_all(2)));
    for gamma in [1.0, 0.0, 2.5] {
        let g = Guided::new(&model, gamma);
        let out = g.denoise(x.clone(), &[50, 50], &g.prepare(&cond));
        let want = c1.clone().mul_scalar(gamma) + c2.clone().mul_scalar(1.0 - gamma);
        assert!(max_abs_diff(&out, &want) < 1e-4, "gamma {gamma}");
    }
    // The doubled condition's c2 half drops seed and style, nothing else.
    let both = cond.stacked(&[Form::Conditional, Form::Unconditional]);
    assert_eq!(both.batch(), 4);
    assert_eq!(both.mask, CondMask::keep_all(2).concat(&CondMask::drop_all(2)));
}

#[test]
fn audio_guidance_adds_the_audio_difference() {
    let device = Device::flex();
    let cfg = test_config(GlobalAttention::TransformerXl).with_audio_mask_prob(Some(0.1));
    let model = cfg.init(&device);
    let t = cfg.chunk_len;
    let cond = random_cond(&cfg, 2, t, &device);
    let x = Tensor::<3>::random([2, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
    let at = |mask: CondMask| model.denoise(x.clone(), &[50, 50], &cond.clone().with_mask(mask));
    let c1 = at(CondMask::keep_all(2));
    let c2 = at(CondMask::drop_all(2));
    let c3 = at(CondMask { drop_audio: vec![true; 2], ..CondMask::keep_all(2) });
    assert!(max_abs_diff(&c1, &c3) > 1e-3, "dropping the audio changes the output");
    for (gamma, lambda) in [(1.0, 2.0), (1.5, 1.0), (0.0, -0.5)] {
        let g = Guided::new(&model, gamma).with_audio(lambda);
        assert_eq!(g.forms().len(), if gamma == 1.0 { 2 } else { 3 });
        let out = g.denoise(x.clone(), &[50, 50], &g.prepare(&cond));
        let want = c1.clone().mul_scalar(gamma + lambda) + c2.clone().mul_scalar(1.0 - gamma) - c3.clone().mul_scalar(lambda);
        assert!(max_abs_diff(&out, &want) < 1e-4, "gamma {gamma} lambda {lambda}: {}", max_abs_diff(&out, &want));
    }
    // c3 keeps c1's seed and style and drops the audio only.
    let three = cond.stacked(&[Form::Conditional, Form::Unconditional, Form::WithoutAudio]);
    assert_eq!(three.batch(), 6);
    let c3_mask = CondMask { drop_audio: vec![true; 2], ..CondMask::keep_all(2) };
    assert_eq!(three.mask, CondMask::keep_all(2).concat(&CondMask::drop_all(2)).concat(&c3_mask));
}

/// The exact `x0`-predictor for data `x0 ~ N(m_k, s_k²)`, independent per feature `k` (the last
/// axis): `E[x0 | x_t] = m + √ᾱ_t s²/(ᾱ_t s² + 1 − ᾱ_t)·(x_t − √ᾱ_t m)`. With it, a correct
/// sampler's output must follow the data distribution, so the schedulers are checked without a
/// trained network.
struct GaussianOracle<'a> {
    diffusion: &'a GaussianDiffusion,
    mean: Vec<f64>,
    std: Vec<f64>,
}

impl Denoise for GaussianOracle<'_> {
    type Cond = ();
    type Prepared = ();
    fn prepare(&self, _: &()) {}
    fn denoise(&self, x_t: Tensor<3>, t: &[usize], _: &()) -> Tensor<3> {
        let dims = x_t.dims();
        let [_, frames, d] = dims;
        let device = x_t.device();
        let v: Vec<f32> = x_t.try_into_vec_as::<f32>().unwrap();
        let out: Vec<f32> = v
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let (b, k) = (i / (frames * d), i % d);
                let abar = self.diffusion.alphas_cumprod[t[b]];
                let (m, s2) = (self.mean[k], self.std[k] * self.std[k]);
                let gain = abar.sqrt() * s2 / (abar * s2 + 1.0 - abar);
                (m + gain * (x as f64 - abar.sqrt() * m)) as f32
            })
            .collect();
        Tensor::<3>::from_data(TensorData::new(out, dims), &device)
    }
}

/// Per-feature sample mean and standard deviation of `x: [B, N, D]`.
fn feature_moments(x: &Tensor<3>) -> (Vec<f64>, Vec<f64>) {
    let d = x.dims()[2];
    let v: Vec<f32> = x.clone().try_into_vec_as::<f32>().unwrap();
    let n = (v.len() / d) as f64;
    let mut mean = vec![0.0; d];
    for (i, &x) in v.iter().enumerate() {
        mean[i % d] += x as f64 / n;
    }
    let mut var = vec![0.0; d];
    for (i, &x) in v.iter().enumerate() {
        var[i % d] += (x as f64 - mean[i % d]).powi(2) / (n - 1.0);
    }
    (mean, var.into_iter().map(f64::sqrt).collect())
}

/// With the exact denoiser of a known Gaussian, ancestral DDPM over all T = 1000 steps and
/// DDIM with many steps (η = 0) reproduce the data's mean and standard deviation
/// (8192 draws per feature: the tolerances are about 5 standard errors). DDIM-2 (steps 999 and
/// 0) cannot: its first step is the network's `x̂0` at `t = 999`, where `x_T` carries no
/// information, so the output collapses onto the mean (std ≪ s) even with a perfect denoiser.
/// Few-step DDIM trades sample variance for speed; DDPM is the faithful sampler.
#[test]
fn samplers_reproduce_a_gaussian_with_the_exact_denoiser() {
    let device = Device::flex();
    let d = GaussianDiffusion::cosine(1000);
    let oracle = GaussianOracle { diffusion: &d, mean: vec![1.5, -0.5, 0.0], std: vec![0.3, 2.0, 1.0] };
    let dims = [2, 4096, 3];
    let run = |s: &dyn Scheduler, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x_t = gaussian(dims, &mut rng, &device);
        feature_moments(&sample(&oracle, s, &(), x_t, Some(&mut rng)))
    };
    let faithful: Vec<(&str, Box<dyn Scheduler>)> = vec![
        ("ddpm", Box::new(Ddpm::new(&d))),
        ("ddim-1000 eta 0", Box::new(Ddim::new(&d, 1000, 0.0))),
        ("ddim-50 eta 0", Box::new(Ddim::new(&d, 50, 0.0))),
    ];
    for (name, s) in &faithful {
        let (mean, std) = run(s.as_ref(), 3);
        eprintln!("{name}: mean {mean:.4?} std {std:.4?}");
        for k in 0..3 {
            let (m, sd) = (oracle.mean[k], oracle.std[k]);
            assert!((mean[k] - m).abs() < 5.0 * sd / 8192f64.sqrt(), "{name}: feature {k} mean {} vs {m}", mean[k]);
            assert!((std[k] / sd - 1.0).abs() < 0.04, "{name}: feature {k} std {} vs {sd}", std[k]);
        }
    }
    // Ancestral steps on a coarse grid lose variance: the true reverse step from `t` to `s` has
    // variance `σ² + c_x0²·Var(x0 | x_t)`, the sampler puts `x̂0 = E[x0 | x_t]` and keeps only
    // `σ²`; the loss is second order in the step size (none at 1000 steps, above), ~5-10 % of
    // the std at 50 steps.
    let (_, std) = run(&Ddim::new(&d, 50, 1.0), 3);
    eprintln!("ddim-50 eta 1: std {std:.4?}");
    for (k, (s, want)) in std.iter().zip(&oracle.std).enumerate() {
        let r = s / want;
        assert!(r > 0.85 && r < 1.0, "ddim-50 eta 1: feature {k} std ratio {r}");
    }
    let (mean, std) = run(&Ddim::new(&d, 2, 0.0), 3);
    eprintln!("ddim-2 eta 0: mean {mean:.4?} std {std:.4?}");
    for k in 0..3 {
        assert!((mean[k] - oracle.mean[k]).abs() < 0.05 && std[k] < 0.1 * oracle.std[k], "ddim-2: feature {k}");
    }
}
