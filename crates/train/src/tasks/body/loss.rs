//! The body denoiser's training objective (eq. 6, paper §2.2): `L = mean Huber_β=1(x̂0 − x0)`
//! (smooth L1) with `t ~ U{0…T−1}`, `ε ~ N(0, I)`, `x_t = q_sample(x0, t, ε)`, the
//! classifier-free mask drawn per sample, and the Transformer-XL memory computed on the
//! previous window's clean motion.

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::body::{BodyCond, BodyDenoiser, BodyNetwork, CondMask, GlobalAttention, Memory};
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::diffusion::{gaussian, GaussianDiffusion};

/// Smooth L1 (Huber, β = 1), mean over all elements: `0.5 d²` for `|d| < 1`, `|d| − 0.5` else.
pub fn huber_loss<const D: usize>(pred: Tensor<D>, target: Tensor<D>) -> Tensor<1> {
    let a = (pred - target).abs();
    let q = a.clone().clamp_max(1.0);
    (q.clone().square().mul_scalar(0.5) + (a - q)).mean()
}

/// The window before a training window (Transformer-XL memory source). It must relate to the
/// current window as consecutive sampling chunks do: the current window starts `N − N_seed`
/// frames after this one's start.
#[derive(Clone, Debug)]
pub struct PrevWindow {
    /// Clean motion `[B, N, D]`.
    pub motion: Tensor<3>,
    /// Its seed `[B, n_seed, D]`.
    pub seed: Tensor<3>,
    /// Its audio `[B, N, A]`.
    pub audio: Tensor<3>,
}

/// One training batch of body windows.
///
/// Seed convention (the reference's training code, and what the sampler's overlap blend
/// assumes): `seed` = the first `n_seed` frames of `motion` itself.
#[derive(Clone, Debug)]
pub struct BodyBatch {
    /// Clean motion `x0: [B, N, D]` (normalised).
    pub motion: Tensor<3>,
    /// Seed `[B, n_seed, D]`.
    pub seed: Tensor<3>,
    /// Style one-hot `[B, S]` (shared by the previous window).
    pub style: Tensor<2>,
    /// Audio `[B, N, A]`.
    pub audio: Tensor<3>,
    /// The preceding window, when the model uses memory and the window has one.
    pub prev: Option<PrevWindow>,
}

/// What [`body_loss`] drew, for logging and tests.
#[derive(Clone, Debug)]
pub struct BodyLoss {
    /// Scalar loss (eq. 6), differentiable.
    pub loss: Tensor<1>,
    pub t: Vec<usize>,
    pub mask: CondMask,
}

/// One training objective evaluation (eq. 6): draws `t ~ U{0…T−1}`, `ε ~ N(0, I)` and the
/// classifier-free mask from `rng`; computes the memory on the previous window's clean motion
/// (`t = 0`, same mask, detached) when `batch.prev` is given; `x_t = q_sample(x0, t, ε)`;
/// returns `Huber(D(x_t, t, c), x0)`. Dropout inside the network follows burn's process-global
/// RNG (seed it with `device.seed`; it is reproducible when nothing else draws from it
/// concurrently). The memory pass runs without dropout on the plain-device view of the model.
pub fn body_loss(model: &BodyDenoiser, diffusion: &GaussianDiffusion, batch: &BodyBatch, rng: &mut ChaCha8Rng) -> BodyLoss {
    let device = batch.motion.device();
    let dims = batch.motion.dims();
    let b = dims[0];
    let t: Vec<usize> = (0..b).map(|_| rng.random_range(0..diffusion.num_steps())).collect();
    let noise = gaussian(dims, rng, &device);
    let mask = CondMask::sample(b, model.config().cond_mask_prob, model.config().audio_drop(), rng);
    let memory = memory_pass(model, batch, &mask);
    let cond = BodyCond::new(batch.seed.clone(), batch.style.clone(), batch.audio.clone()).with_mask(mask.clone()).with_memory(memory);
    let x_t = diffusion.q_sample(batch.motion.clone(), &t, noise);
    let x0 = model.forward(x_t, &t, &cond).x0;
    BodyLoss { loss: huber_loss(x0, batch.motion.clone()), t, mask }
}

/// The Transformer-XL memory of `batch` (its previous window's clean motion at `t = 0`, under
/// `mask`), detached; `None` without a previous window or for the rotary variant. The pass
/// needs no gradient: on an autodiff device it runs on the inference view of the model
/// (`valid()`: no graph bookkeeping, no dropout; on flex the CPU engine) and its result comes
/// back as constants of the autodiff device.
pub fn memory_pass(model: &BodyDenoiser, batch: &BodyBatch, mask: &CondMask) -> Option<Memory> {
    let device = batch.motion.device();
    batch.prev.as_ref().and_then(|p| {
        if device.is_autodiff() && model.config().global_attention == GlobalAttention::TransformerXl {
            let plain = model.valid();
            let c = BodyCond::new(p.seed.clone().inner(), batch.style.clone().inner(), p.audio.clone().inner()).with_mask(mask.clone());
            let x0 = p.motion.clone().inner();
            let m = match CpuDenoiser::new(&plain) {
                Some(cpu) => cpu.memory(x0, &c),
                None => plain.memory(x0, &c),
            };
            m.map(|m| Memory { layers: m.layers.into_iter().map(Tensor::from_inner).collect() })
        } else {
            let c = BodyCond::new(p.seed.clone(), batch.style.clone(), p.audio.clone()).with_mask(mask.clone());
            model.memory(p.motion.clone(), &c)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamWConfig, GradientsParams};
    use burn::tensor::{Distribution, TensorData};
    use rand::SeedableRng;
    use unigesture_models::body::BodyDenoiserConfig;

    /// The tiny preset with small data dimensions (3 styles), for fast tests.
    fn test_config(kind: GlobalAttention) -> BodyDenoiserConfig {
        BodyDenoiserConfig::tiny().with_pose_dim(12).with_audio_dim(6).with_n_styles(3).with_global_attention(kind)
    }

    fn random_cond(cfg: &BodyDenoiserConfig, b: usize, t: usize, device: &Device) -> BodyCond {
        let n = Distribution::Normal(0.0, 1.0);
        let style_v: Vec<f32> =
            (0..b * cfg.n_styles).map(|i| if i % cfg.n_styles == (i / cfg.n_styles) % cfg.n_styles { 1.0 } else { 0.0 }).collect();
        BodyCond::new(
            Tensor::<3>::random([b, cfg.n_seed, cfg.pose_dim], n, device),
            Tensor::<2>::from_data(TensorData::new(style_v, [b, cfg.n_styles]), device),
            Tensor::<3>::random([b, t, cfg.audio_dim], n, device),
        )
    }

    #[test]
    fn huber_is_smooth_l1() {
        let device = Device::flex();
        // smooth L1, β = 1: d = 0.5 -> 0.125, d = -3 -> 2.5; mean 1.3125
        let p = Tensor::<3>::from_data(TensorData::new(vec![0.5f32, -3.0], [1, 1, 2]), &device);
        let l: f32 = huber_loss(p, Tensor::<3>::zeros([1, 1, 2], &device)).into_scalar();
        assert!((l - 1.3125).abs() < 1e-6);
    }

    /// The training objective is a function of the rng seed (t, ε, masks): same seed, same loss
    /// and gradients. Dropout is off here: its masks come from burn's process-global RNG
    /// (`device.seed`), which tests running in parallel threads share.
    #[test]
    fn body_loss_is_deterministic_for_a_seed() {
        let device = Device::flex().autodiff();
        let cfg = test_config(GlobalAttention::TransformerXl).with_dropout(0.0);
        let model = cfg.init(&device);
        let d = cfg.diffusion();
        let c = random_cond(&cfg, 3, cfg.chunk_len, &device);
        let p = random_cond(&cfg, 3, cfg.chunk_len, &device);
        let batch = BodyBatch {
            motion: Tensor::<3>::random([3, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device),
            seed: c.seed,
            style: c.style,
            audio: c.audio,
            prev: Some(PrevWindow {
                motion: Tensor::<3>::random([3, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device),
                seed: p.seed,
                audio: p.audio,
            }),
        };
        let run = |seed: u64| {
            let out = body_loss(&model, &d, &batch, &mut ChaCha8Rng::seed_from_u64(seed));
            let v: f32 = out.loss.clone().into_scalar();
            let g = model.out.weight.grad(&out.loss.backward()).unwrap();
            (v, g, out.t, out.mask)
        };
        let (a, ga, ta, ma) = run(3);
        let (b, gb, tb, mb) = run(3);
        assert_eq!((a, &ta, &ma), (b, &tb, &mb));
        let gd: f32 = (ga - gb).abs().max().into_scalar();
        assert_eq!(gd, 0.0);
        let (c2, _, tc, _) = run(4);
        assert!(c2 != a && tc != ta);
    }

    /// Smooth training windows: `x[f, k] = sin(0.25 (f + offset) + 0.7 k + phase_b)`.
    fn smooth(b: usize, frames: usize, dim: usize, offset: usize, device: &Device) -> Tensor<3> {
        let mut v = Vec::with_capacity(b * frames * dim);
        for i in 0..b {
            for f in 0..frames {
                for k in 0..dim {
                    v.push((0.25 * (f + offset) as f32 + 0.7 * k as f32 + 1.3 * i as f32).sin());
                }
            }
        }
        Tensor::<3>::from_data(TensorData::new(v, [b, frames, dim]), device)
    }

    /// A batch of `b` window pairs (smooth motion, random audio, one style each) with the
    /// previous window as memory source.
    fn pair_batch(cfg: &BodyDenoiserConfig, b: usize, device: &Device) -> BodyBatch {
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let stride = n - ns;
        let whole = smooth(b, n + stride, cfg.pose_dim, 0, device);
        let audio = Tensor::<3>::random([b, n + stride, cfg.audio_dim], Distribution::Normal(0.0, 1.0), device);
        let prev_m = whole.clone().slice_dim(1, 0..n);
        let motion = whole.slice_dim(1, stride..stride + n);
        let style_v: Vec<f32> = (0..b * 3).map(|i| if i % 3 == (i / 3) % 3 { 1.0 } else { 0.0 }).collect();
        BodyBatch {
            seed: motion.clone().slice_dim(1, 0..ns),
            style: Tensor::<2>::from_data(TensorData::new(style_v, [b, 3]), device),
            audio: audio.clone().slice_dim(1, stride..stride + n),
            prev: Some(PrevWindow { seed: prev_m.clone().slice_dim(1, 0..ns), motion: prev_m, audio: audio.slice_dim(1, 0..n) }),
            motion,
        }
    }

    /// `audio_mask_prob` drops the audio of about that share of the training samples (and the
    /// loss of a sample without audio does not depend on it); unset or 0 drops none and leaves
    /// the random stream as it was (the same steps and seed/style masks).
    #[test]
    fn audio_is_dropped_at_the_configured_rate() {
        let device = Device::flex();
        let base = test_config(GlobalAttention::TransformerXl).with_dropout(0.0);
        let d = GaussianDiffusion::cosine(1000);
        let batch = pair_batch(&base, 8, &device);
        let draws = |cfg: &BodyDenoiserConfig| {
            let model = cfg.init(&device);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            (0..25).map(|_| body_loss(&model, &d, &batch, &mut rng)).collect::<Vec<_>>()
        };
        let unset = draws(&base);
        let zero = draws(&base.clone().with_audio_mask_prob(Some(0.0)));
        for (a, b) in unset.iter().zip(&zero) {
            assert_eq!((&a.t, &a.mask), (&b.t, &b.mask));
            assert!(a.mask.drop_audio.iter().all(|&x| !x));
        }
        let half = draws(&base.clone().with_audio_mask_prob(Some(0.5)));
        let dropped = half.iter().flat_map(|l| &l.mask.drop_audio).filter(|&&x| x).count();
        // 200 samples at p = 0.5: std 7; 5 sigma.
        assert!((65..=135).contains(&dropped), "{dropped} of 200 samples dropped their audio");
        // The audio draws come after the step, noise and seed/style draws of the same call.
        let (a, b) = (&unset[0], &half[0]);
        assert_eq!((&a.t, &a.mask.drop_seed, &a.mask.drop_style), (&b.t, &b.mask.drop_seed, &b.mask.drop_style));
        // All audio dropped: other audio gives the same loss.
        let all = base.clone().with_audio_mask_prob(Some(0.999_999));
        let model = all.init(&device);
        let other = BodyBatch { audio: batch.audio.clone().flip([1]), prev: batch.prev.clone(), ..batch.clone() };
        let loss = |b: &BodyBatch| body_loss(&model, &d, b, &mut ChaCha8Rng::seed_from_u64(5)).loss.into_scalar::<f32>();
        let (l1, l2) = (loss(&batch), loss(&other));
        assert!((l1 - l2).abs() <= 1e-6 * l1.abs().max(1.0), "{l1} vs {l2}");
    }

    /// Learning test: the tiny model (dropout and condition dropping off) overfits one batch of
    /// window pairs; the loss on a fixed evaluation draw falls at least 10×.
    #[test]
    fn overfits_one_batch() {
        let device = Device::flex().autodiff();
        device.seed(1);
        let cfg: BodyDenoiserConfig = test_config(GlobalAttention::TransformerXl).with_dropout(0.0).with_cond_mask_prob(0.0);
        let mut model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let batch = pair_batch(&cfg, 4, &device);
        let eval = |m: &BodyDenoiser| -> f32 {
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            (0..4).map(|_| body_loss(m, &d, &batch, &mut rng).loss.into_scalar::<f32>()).sum::<f32>() / 4.0
        };
        let before = eval(&model);
        let mut opt = AdamWConfig::new().init();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..300 {
            let out = body_loss(&model, &d, &batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &model);
            model = opt.step(2e-3, model, grads);
        }
        let after = eval(&model);
        eprintln!("overfit: loss {before:.4} -> {after:.4} ({:.1}x)", before / after);
        assert!(after * 10.0 <= before, "loss fell only from {before} to {after}");
    }
}
