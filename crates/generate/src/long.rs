//! Chunked long-sequence sampling of the body (paper §2.2.2), over any [`BodyNetwork`] (burn's
//! denoiser, or the CPU engine the pipeline picks on the flex device).
//!
//! Chunks of `N` frames start every `N − N_seed` frames. Chunk 0 is seeded with a given pose
//! window (e.g. the mean pose), chunk `i` with the last `N_seed` frames of chunk `i−1` (as
//! generated). Those `N_seed` frames overlap chunk `i`'s first frames and are blended linearly,
//! as the reference does: `out[j] = prev[j]·(n−j)/(n+1) + new[j]·(j+1)/(n+1)`, `j < n = N_seed`.
//! The Transformer-XL memory of chunk `i` is computed from chunk `i−1`'s generated motion
//! ([`BodyNetwork::memory`]; under guidance on the doubled batch, its `c2` half with seed and
//! style dropped). Audio shorter than the last chunk is padded by repeating its last frame; the
//! output is cut to the audio length. A callback receives each run of frames as soon as it is
//! final (streaming); the runs concatenate to the result. All noise comes from one
//! `ChaCha8Rng` seeded with [`LongSampleOptions::seed`], drawn chunk by chunk: `x_T`, then the
//! sampler's noise.

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_models::body::{BodyCond, BodyModelError, BodyNetwork, Memory};
use unigesture_models::diffusion::{gaussian, sample, GaussianDiffusion, Guided, Sampler, Scheduler};

/// Options of [`sample_long`].
#[derive(Clone, Debug)]
pub struct LongSampleOptions {
    pub sampler: Sampler,
    /// Guidance scale γ of eq. 5 (1 = reference).
    pub gamma: f64,
    /// Audio guidance scale λ (0 = none; needs a network trained with `audio_mask_prob > 0`).
    pub audio_guidance: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl Default for LongSampleOptions {
    fn default() -> Self {
        Self { sampler: Sampler::Ddpm, gamma: 1.0, audio_guidance: 0.0, seed: 0 }
    }
}

/// A run of final frames handed to the [`sample_long`] callback.
#[derive(Clone, Debug)]
pub struct ChunkInfo {
    /// Index of the chunk that completed these frames.
    pub chunk: usize,
    /// Number of chunks.
    pub n_chunks: usize,
    /// First frame of the run in the output sequence.
    pub start: usize,
}

/// The state one chunk hands to the next (module docs): the seed frames, the Transformer-XL
/// memory, the tail to blend and the noise stream. [`sample_long`] drives it over a whole take;
/// the live pipeline ([`crate::live`]) drives it chunk by chunk as audio arrives, with a chunk
/// length of its own (the body network takes any length).
pub struct ChunkSampler<'a, N: BodyNetwork + ?Sized> {
    model: &'a N,
    guided: Guided<'a, N>,
    scheduler: Box<dyn Scheduler + 'a>,
    rng: ChaCha8Rng,
    style: Tensor<2>,
    seed: Tensor<3>,
    memory: Option<Memory>,
    /// The last `n_seed` frames of the previous chunk, blended into the next chunk's head.
    prev_tail: Option<Tensor<3>>,
    n: usize,
    chunks: usize,
}

impl<'a, N: BodyNetwork + ?Sized> ChunkSampler<'a, N> {
    /// A sampler of chunks of `chunk_len` frames (`> n_seed`). `style: [B, S]`, `seed: [B, n_seed,
    /// D]` (chunk 0's seed). Errors name the input that does not fit the model.
    pub fn new(
        model: &'a N,
        diffusion: &'a GaussianDiffusion,
        style: Tensor<2>,
        seed: Tensor<3>,
        options: &LongSampleOptions,
        chunk_len: usize,
    ) -> Result<Self, BodyModelError> {
        let cfg = BodyNetwork::config(model);
        let b = style.dims()[0];
        let bad = |m: String| Err(BodyModelError::Input(m));
        if style.dims() != [b, cfg.style_width()] {
            return bad(format!("style has shape {:?}, expected {:?}", style.dims(), [b, cfg.style_width()]));
        }
        if seed.dims() != [b, cfg.n_seed, cfg.pose_dim] {
            return bad(format!("seed has shape {:?}, expected {:?}", seed.dims(), [b, cfg.n_seed, cfg.pose_dim]));
        }
        if chunk_len <= cfg.n_seed {
            return bad(format!("chunk length {chunk_len} must be larger than the model's {} seed frames", cfg.n_seed));
        }
        if let Sampler::Ddim { steps, eta, .. } = options.sampler {
            if steps == 0 || eta.is_nan() || eta < 0.0 {
                return bad(format!("DDIM needs steps ≥ 1 and eta ≥ 0 (got {steps}, {eta})"));
            }
        }
        if !options.gamma.is_finite() || !options.audio_guidance.is_finite() {
            return bad("guidance scale is not finite".into());
        }
        if options.audio_guidance != 0.0 && cfg.audio_drop() == 0.0 {
            return bad(format!(
                "audio guidance {} needs a body trained with the audio dropped at times (audio_mask_prob > 0); this one never saw it dropped",
                options.audio_guidance
            ));
        }
        let Some(scheduler) = options.sampler.scheduler(diffusion) else {
            return bad("the distilled sampler is a bundle's student: sample with its network and `Sampler::distilled(K, spacing)`".into());
        };
        Ok(Self {
            model,
            guided: Guided::new(model, options.gamma).with_audio(options.audio_guidance),
            scheduler,
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            style,
            seed,
            memory: None,
            prev_tail: None,
            n: chunk_len,
            chunks: 0,
        })
    }

    /// Frames per chunk.
    pub fn chunk_len(&self) -> usize {
        self.n
    }

    /// Frames between chunk starts, `N − N_seed`.
    pub fn stride(&self) -> usize {
        self.n - self.seed.dims()[1]
    }

    /// Chunks sampled so far.
    pub fn chunks(&self) -> usize {
        self.chunks
    }

    /// Sample the next chunk from its audio features `[B, N, A]` (normalised). Returns the
    /// chunk's `N` frames with the head blended into the previous chunk's tail; its first
    /// `N − N_seed` frames are final, the last `N_seed` are final only when no chunk follows
    /// (the next call blends them).
    pub fn next_chunk(&mut self, audio: Tensor<3>) -> Result<Tensor<3>, BodyModelError> {
        let cfg = BodyNetwork::config(self.model);
        let [b, frames, a_dim] = audio.dims();
        let (n, ns, d) = (self.n, cfg.n_seed, cfg.pose_dim);
        if [b, frames, a_dim] != [self.style.dims()[0], n, cfg.audio_dim] {
            return Err(BodyModelError::Input(format!(
                "chunk audio has shape {:?}, expected {:?}",
                [b, frames, a_dim],
                [self.style.dims()[0], n, cfg.audio_dim]
            )));
        }
        let device = audio.device();
        let cond = BodyCond::new(self.seed.clone(), self.style.clone(), audio).with_memory(self.memory.take());
        let x_t = gaussian([b, n, d], &mut self.rng, &device);
        let chunk = sample(&self.guided, self.scheduler.as_ref(), &cond, x_t, Some(&mut self.rng));

        // The next chunk's seed and memory come from this chunk as generated (a stacked batch
        // under guidance: each form's memory under its own mask).
        let tail = chunk.clone().slice_dim(1, n - ns..n);
        let plain = cond.with_memory(None);
        self.memory = self.guided.memory(chunk.clone(), &plain);
        self.seed = tail;

        // Blend the overlap with the previous chunk's tail.
        let body = match self.prev_tail.take() {
            None => chunk,
            Some(prev) => {
                let w_new: Vec<f32> = (0..ns).map(|j| (j + 1) as f32 / (ns + 1) as f32).collect();
                let w_new = Tensor::<3>::from_data(TensorData::new(w_new, [1, ns, 1]), &device);
                let head = chunk.clone().slice_dim(1, 0..ns);
                let blended = prev * (w_new.clone().neg() + 1.0) + head * w_new;
                Tensor::cat(vec![blended, chunk.slice_dim(1, ns..n)], 1)
            }
        };
        self.prev_tail = Some(body.clone().slice_dim(1, n - ns..n));
        self.chunks += 1;
        Ok(body)
    }
}

/// Chunked long-sequence sampling (paper §2.2.2; see the module docs for the rules).
///
/// `audio: [B, T_total, A]`, `style: [B, S]`, `seed: [B, n_seed, D]` (chunk 0's seed, e.g. the
/// normalised mean pose repeated). `on_chunk(info, frames [B, n, D])` receives final frames in
/// order. Returns `[B, T_total, D]`.
pub fn sample_long<N, F>(
    model: &N,
    diffusion: &GaussianDiffusion,
    audio: Tensor<3>,
    style: Tensor<2>,
    seed: Tensor<3>,
    options: &LongSampleOptions,
    mut on_chunk: F,
) -> Result<Tensor<3>, BodyModelError>
where
    N: BodyNetwork + ?Sized,
    F: FnMut(&ChunkInfo, Tensor<3>),
{
    let cfg = BodyNetwork::config(model).clone();
    let [b, total, a_dim] = audio.dims();
    let (n, ns) = (cfg.chunk_len, cfg.n_seed);
    if total == 0 {
        return Err(BodyModelError::Input("audio has no frames".into()));
    }
    if a_dim != cfg.audio_dim {
        return Err(BodyModelError::Input(format!("audio has {a_dim} features per frame, the model expects {}", cfg.audio_dim)));
    }
    if style.dims()[0] != b {
        return Err(BodyModelError::Input(format!("style has shape {:?}, expected {:?}", style.dims(), [b, cfg.style_width()])));
    }
    let mut sampler = ChunkSampler::new(model, diffusion, style, seed, options, n)?;
    let stride = n - ns;
    let n_chunks = if total <= n { 1 } else { (total - ns).div_ceil(stride) };
    let padded = (n_chunks - 1) * stride + n;
    let audio = if padded > total {
        let last = audio.clone().slice_dim(1, total - 1..total).repeat_dim(1, padded - total);
        Tensor::cat(vec![audio, last], 1)
    } else {
        audio
    };

    let mut pieces: Vec<Tensor<3>> = Vec::new();
    let mut emitted = 0usize;
    for i in 0..n_chunks {
        let s = i * stride;
        let body = sampler.next_chunk(audio.clone().slice_dim(1, s..s + n))?;
        // Frames final now: all but the tail (which the next chunk blends), or all at the end.
        let last = i + 1 == n_chunks;
        let keep = if last { n } else { n - ns };
        let mut run = body.slice_dim(1, 0..keep);
        let end = (s + keep).min(total);
        if end <= emitted {
            break;
        }
        if s + keep > total {
            run = run.slice_dim(1, 0..total - s);
        }
        on_chunk(&ChunkInfo { chunk: i, n_chunks, start: s }, run.clone());
        emitted = end;
        pieces.push(run);
    }
    Ok(Tensor::cat(pieces, 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamWConfig, GradientsParams};
    use burn::tensor::Distribution;
    use unigesture_models::body::{BodyDenoiser, BodyDenoiserConfig, GlobalAttention};
    use unigesture_train::tasks::body::{body_loss, BodyBatch, PrevWindow};

    fn max_abs_diff(a: &Tensor<3>, b: &Tensor<3>) -> f32 {
        (a.clone() - b.clone()).abs().max().into_scalar()
    }

    /// The tiny preset with small data dimensions (3 styles), for fast tests.
    fn test_config(kind: GlobalAttention) -> BodyDenoiserConfig {
        BodyDenoiserConfig::tiny().with_pose_dim(12).with_audio_dim(6).with_n_styles(3).with_global_attention(kind)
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

    fn frame_diffs(x: &Tensor<3>) -> Vec<f32> {
        let [_, t, _] = x.dims();
        let d = (x.clone().slice_dim(1, 1..t) - x.clone().slice_dim(1, 0..t - 1)).abs().mean_dim(2).mean_dim(0);
        d.try_into_vec_as::<f32>().unwrap()
    }

    /// Trains the tiny model (no dropout, no condition dropping) on the windows of one smooth
    /// sequence of three chunks, laid out exactly as [`sample_long`] will visit them: window `i`
    /// starts at `i·(N − N_seed)`, its seed is its own first `N_seed` frames, windows 1 and 2
    /// carry the previous window as memory source. Returns the model (plain device), the
    /// sequence `[1, L, D]`, its audio and style.
    fn train_chain(steps: usize) -> (BodyDenoiser, Tensor<3>, Tensor<3>, Tensor<2>) {
        let device = Device::flex().autodiff();
        device.seed(2);
        let cfg = test_config(GlobalAttention::TransformerXl).with_dropout(0.0).with_cond_mask_prob(0.0);
        let mut model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let stride = n - ns;
        let len = n + 2 * stride;
        let whole = smooth(1, len, cfg.pose_dim, 0, &device);
        let audio = Tensor::<3>::random([1, len, cfg.audio_dim], Distribution::Normal(0.0, 1.0), &device);
        let style = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0, 0.0], [1, 3]), &device);
        let win = |x: &Tensor<3>, i: usize| x.clone().slice_dim(1, i * stride..i * stride + n);
        let first = BodyBatch {
            motion: win(&whole, 0),
            seed: win(&whole, 0).slice_dim(1, 0..ns),
            style: style.clone(),
            audio: win(&audio, 0),
            prev: None,
        };
        let cat = |a: Tensor<3>, b: Tensor<3>| Tensor::cat(vec![a, b], 0);
        let later = BodyBatch {
            motion: cat(win(&whole, 1), win(&whole, 2)),
            seed: cat(win(&whole, 1), win(&whole, 2)).slice_dim(1, 0..ns),
            style: Tensor::cat(vec![style.clone(), style.clone()], 0),
            audio: cat(win(&audio, 1), win(&audio, 2)),
            prev: Some(PrevWindow {
                motion: cat(win(&whole, 0), win(&whole, 1)),
                seed: cat(win(&whole, 0), win(&whole, 1)).slice_dim(1, 0..ns),
                audio: cat(win(&audio, 0), win(&audio, 1)),
            }),
        };
        let mut opt = AdamWConfig::new().init();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for step in 0..steps {
            let batch = if step % 3 == 0 { &first } else { &later };
            let out = body_loss(&model, &d, batch, &mut rng);
            let grads = GradientsParams::from_grads(out.loss.backward(), &model);
            model = opt.step(2e-3, model, grads);
        }
        let plain = Device::flex();
        (model.valid(), whole.inner().to_device(&plain), audio.inner().to_device(&plain), style.inner().to_device(&plain))
    }

    /// Chunked sampling with a model that has learned the seed convention: the sequence is
    /// continuous at chunk borders (the step into each border frame is at most 1.5× the median
    /// frame-to-frame step inside chunks) and follows the training sequence.
    #[test]
    fn chunked_sampling_is_continuous_at_borders() {
        let (model, whole, audio, style) = train_chain(450);
        let cfg = model.config().clone();
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let seed = whole.clone().slice_dim(1, 0..ns);
        let opts = LongSampleOptions { sampler: Sampler::ddim(25, 0.0), seed: 4, ..LongSampleOptions::default() };
        let out = sample_long(&model, &d, audio, style, seed, &opts, |_, _| {}).unwrap();
        let err: f32 = (out.clone() - whole.clone()).abs().mean().into_scalar();
        let diffs = frame_diffs(&out);
        let stride = n - ns;
        let borders: Vec<usize> = (1..3).map(|i| i * stride - 1).collect();
        let mut inner: Vec<f32> = diffs.iter().enumerate().filter(|(i, _)| !borders.contains(i)).map(|(_, v)| *v).collect();
        inner.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let median = inner[inner.len() / 2];
        eprintln!(
            "chunked: mean |out - train| {err:.4}, median inner step {median:.4}, border steps {:?}",
            borders.iter().map(|&b| diffs[b]).collect::<Vec<_>>()
        );
        assert!(err < 0.15, "sampled sequence strays from the learned one ({err})");
        for &bi in &borders {
            assert!(diffs[bi] <= 1.5 * median, "jump {} into border frame {} vs median step {median}", diffs[bi], bi + 1);
        }
    }

    #[test]
    fn chunked_sampling_streams_and_is_deterministic() {
        let device = Device::flex();
        let cfg = test_config(GlobalAttention::TransformerXl);
        let model = cfg.init(&device);
        let d = GaussianDiffusion::cosine(1000);
        let (n, ns) = (cfg.chunk_len, cfg.n_seed);
        let total = 3 * n + 5; // not a whole number of chunks
        let audio = Tensor::<3>::random([1, total, cfg.audio_dim], Distribution::Normal(0.0, 1.0), &device);
        let style = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0, 0.0], [1, 3]), &device);
        let seed = Tensor::<3>::zeros([1, ns, cfg.pose_dim], &device);
        let opts = LongSampleOptions { sampler: Sampler::ddim(10, 0.5), gamma: 1.5, seed: 4, ..LongSampleOptions::default() };
        let mut runs: Vec<(ChunkInfo, Tensor<3>)> = Vec::new();
        let out = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &opts, |i, x| runs.push((i.clone(), x))).unwrap();
        assert_eq!(out.dims(), [1, total, cfg.pose_dim]);
        assert_eq!(runs[0].0.n_chunks, (total - ns).div_ceil(n - ns));
        // Streaming: the runs are contiguous, in order, and concatenate to the result.
        let mut next = 0;
        for (info, x) in &runs {
            assert_eq!(info.start, next);
            next += x.dims()[1];
        }
        assert_eq!(next, total);
        let cat = Tensor::cat(runs.iter().map(|r| r.1.clone()).collect(), 1);
        assert_eq!(max_abs_diff(&cat, &out), 0.0);
        // Deterministic for a seed, different for another.
        let again = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &opts, |_, _| {}).unwrap();
        assert_eq!(max_abs_diff(&again, &out), 0.0);
        let other = LongSampleOptions { seed: 5, ..opts.clone() };
        let diff = sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), &other, |_, _| {}).unwrap();
        assert!(max_abs_diff(&diff, &out) > 1e-3);
        // A sequence shorter than one chunk works too.
        let short = sample_long(&model, &d, audio.clone().slice_dim(1, 0..7), style.clone(), seed.clone(), &opts, |_, _| {}).unwrap();
        assert_eq!(short.dims(), [1, 7, cfg.pose_dim]);
        // Bad input is an error, not a panic.
        let bad = Tensor::<3>::zeros([1, total, cfg.audio_dim + 1], &device);
        assert!(sample_long(&model, &d, bad, style, seed, &opts, |_, _| {}).is_err());
    }

    #[test]
    fn audio_guidance_stacks_three_forms_across_chunks() {
        let device = Device::flex();
        let (n, ns) = (test_config(GlobalAttention::TransformerXl).chunk_len, test_config(GlobalAttention::TransformerXl).n_seed);
        let total = 3 * n;
        let audio = Tensor::<3>::random([1, total, 6], Distribution::Normal(0.0, 1.0), &device);
        let style = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 1.0, 0.0], [1, 3]), &device);
        let seed = Tensor::<3>::zeros([1, ns, 12], &device);
        let d = GaussianDiffusion::cosine(1000);
        let opts = LongSampleOptions { sampler: Sampler::ddim(4, 0.0), gamma: 1.5, audio_guidance: 2.0, seed: 1 };
        // A network that never saw the audio dropped has nothing to guide against: an error.
        let plain = test_config(GlobalAttention::TransformerXl).init(&device);
        let err = sample_long(&plain, &d, audio.clone(), style.clone(), seed.clone(), &opts, |_, _| {}).unwrap_err();
        assert!(err.to_string().contains("audio_mask_prob"), "{err}");
        // One that did: three forms per call (c1, c2, c3), the memory carried for each.
        let model = test_config(GlobalAttention::TransformerXl).with_audio_mask_prob(Some(0.2)).init(&device);
        let run = |o: &LongSampleOptions| sample_long(&model, &d, audio.clone(), style.clone(), seed.clone(), o, |_, _| {}).unwrap();
        let guided = run(&opts);
        assert_eq!(guided.dims(), [1, total, 12]);
        assert!(guided.clone().into_data().try_to_vec::<f32>().unwrap().iter().all(|v| v.is_finite()));
        assert_eq!(max_abs_diff(&guided, &run(&opts)), 0.0, "deterministic");
        let without = run(&LongSampleOptions { audio_guidance: 0.0, ..opts.clone() });
        assert!(max_abs_diff(&guided, &without) > 1e-3, "the audio term changes the sample");
        // The first chunk is the guided DDIM of eq. 5 plus the audio term, by hand.
        let chunk0 = guided.slice_dim(1, 0..n - ns);
        let cond = BodyCond::new(seed.clone(), style.clone(), audio.clone().slice_dim(1, 0..n));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x_t = gaussian([1, n, 12], &mut rng, &device);
        let scheduler = Sampler::ddim(4, 0.0).scheduler(&d).unwrap();
        let g = Guided::new(&model, 1.5).with_audio(2.0);
        let want = sample(&g, scheduler.as_ref(), &cond, x_t, Some(&mut rng)).slice_dim(1, 0..n - ns);
        assert!(max_abs_diff(&chunk0, &want) < 1e-5, "{}", max_abs_diff(&chunk0, &want));
    }
}
