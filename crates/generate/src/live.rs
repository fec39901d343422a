//! Live generation (`unigesture live`): speech pushed in pieces as it arrives, face and body
//! frames handed out as soon as they are final. The same networks and bundle as
//! [`Generator::generate`]; what changes is how far each part may look ahead.
//!
//! # Parts and their look-ahead
//! ```text
//! audio pieces ─► FeatureStream (per part: exact for "mel", 32 ms look-ahead)
//!   face: every `face_hop` frames, the face generator on the window
//!         [e − face_context, e + face_lookahead) → frames [face_next, e) final     F̂
//!         (with `eyes`, the blinks and gaze of offline generation, frame for frame)
//!   body: whenever N_live frames of features past the chunk start exist, ChunkSampler (seed
//!         frames and Transformer-XL memory carried, as offline) → N_live − N_seed frames final B̂
//!   fusion: the VQ-VAE on [b − fusion_context − run, b) of (F̂, B̂) as each body run is final,
//!         the last `fusion_lookahead` frames held back and cross-faded with the next window;
//!         its body part is the body sent (its face part is not: the face goes out earlier, F̂)
//! ```
//! - **Features** need `ReceptiveField::after` samples past a frame (mel: YIN's half frame,
//!   32 ms) and are exact for `mel` (features::stream).
//! - **Face**: the generator is non-causal (sequence-wide attention inside its window and a
//!   TCN that sees ±6 frames for the tiny preset, ±30 for the paper's). Offline it sees all of
//!   that; live it sees `face_lookahead` future frames (default 2 = 67 ms) and `face_context`
//!   past ones (default 60). Fewer future frames = lower latency and a face that anticipates the
//!   sound less; the cost against offline (README, Live) was measured with `unigesture live
//!   --out` and `unigesture metrics` against the same takes' ground truth.
//! - **Body**: a chunk is sampled from its own audio, so its first frame waits for the whole
//!   chunk to be heard: look-ahead `N_live` frames. Offline chunks are the bundle's
//!   `chunk_len` (24 = 0.8 s for the demo, 144 for the paper's) — too long for a 0.5 s budget,
//!   so live chunks default to `N_seed + 6` frames (the network takes any length; the seed
//!   frames and memory carry over exactly as offline). `body_chunk = chunk_len` reproduces the
//!   offline sampler on the streamed features (tested: < 1e-3, the CPU engine against burn's ops).
//! - **Fusion**: the VQ-VAE is a non-causal convolution network; live it sees `fusion_context`
//!   past frames and `fusion_lookahead` future ones (default 2): each window's last frames are
//!   held back and cross-faded with the next window, since fusing each run on its own made the
//!   output jump at run boundaries (jerk 4.5× offline's on 8 synthetic takes; 1.9× with the fade).
//!
//! Randomness: one noise stream seeded by `seed`, drawn chunk by chunk as offline; the same
//! audio, cut into any pieces, gives the same frames (tested).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use burn::prelude::*;
use burn::tensor::TensorData;
use unigesture_audio::live::AudioBlocks;
use unigesture_face::eyes::{EyeChannels, Eyes};
use unigesture_face::FaceAnim;
use unigesture_features::{AudioFeatures, FeatureStream};
use unigesture_models::body::{BodyDenoiser, BodyModelError};
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::vqvae::split_motion;
use unigesture_motion::BodyMotion;

use crate::long::{ChunkSampler, LongSampleOptions};
use crate::BodyNet;
use crate::{stage, to_vec, GenerateError, GenerateOptions, Generated, Generator, Result, Timings, SPEECH_RATE};

/// Options of a live session.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Style, seed, sampler, guidance and fusion as offline (`fusion: false`: body frames are B̂,
    /// the "− VQVAE" ablation); its face window fields are offline's only (live uses the ones
    /// below).
    pub generate: GenerateOptions,
    /// Future feature frames the face generator sees past the last frame it makes final.
    pub face_lookahead: usize,
    /// Past frames in each face window.
    pub face_context: usize,
    /// Face frames made final per face call (≥ 1).
    pub face_hop: usize,
    /// Body chunk length `N_live` (> the bundle's `n_seed`); `None`: `n_seed + 6`.
    pub body_chunk: Option<usize>,
    /// Past frames the fusion network sees with each body run.
    pub fusion_context: usize,
    /// Fused frames held back per run and cross-faded with the next run's window (latency:
    /// each is 1/fps on the body).
    pub fusion_lookahead: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            generate: GenerateOptions::default(),
            face_lookahead: 2,
            face_context: 60,
            face_hop: 1,
            body_chunk: None,
            fusion_context: 32,
            fusion_lookahead: 2,
        }
    }
}

/// One final face frame: denormalised weights clamped to [0, 1], the bundle's face names.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveFace {
    pub index: usize,
    pub weights: Vec<f32>,
}

/// One final body frame: denormalised features (root xyz + 6D per joint).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveBody {
    pub index: usize,
    pub features: Vec<f32>,
}

/// The frames a [`LiveSession::push`] or [`LiveSession::finish`] made final, in frame order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveFrames {
    pub face: Vec<LiveFace>,
    pub body: Vec<LiveBody>,
}

/// How much audio past a frame each part needs before the frame is final (seconds), the
/// floor of its latency before any computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LookAhead {
    pub face_s: f64,
    pub body_s: f64,
}

/// Frames `start..` of a `dim`-wide sequence, the older ones dropped as they stop being needed.
#[derive(Debug, Clone)]
struct History {
    start: usize,
    dim: usize,
    data: Vec<f32>,
}

impl History {
    fn new(dim: usize) -> Self {
        Self { start: 0, dim, data: Vec::new() }
    }
    fn end(&self) -> usize {
        self.start + self.data.len() / self.dim
    }
    fn range(&self, from: usize, to: usize) -> &[f32] {
        &self.data[(from - self.start) * self.dim..(to - self.start) * self.dim]
    }
    fn forget_before(&mut self, frame: usize) {
        let frame = frame.min(self.end());
        if frame > self.start {
            self.data.drain(..(frame - self.start) * self.dim);
            self.start = frame;
        }
    }
}

/// The body sampler on the engine the generator picked (the CPU engine on flex).
enum BodySampler<'g> {
    Cpu(ChunkSampler<'g, CpuDenoiser>),
    Burn(ChunkSampler<'g, BodyDenoiser>),
}

impl BodySampler<'_> {
    fn next_chunk(&mut self, audio: Tensor<3>) -> std::result::Result<Tensor<3>, BodyModelError> {
        match self {
            BodySampler::Cpu(s) => s.next_chunk(audio),
            BodySampler::Burn(s) => s.next_chunk(audio),
        }
    }
}

/// A live session over a [`Generator`] (module docs). Push 16 kHz mono samples as they arrive.
pub struct LiveSession<'g> {
    g: &'g Generator,
    opts: LiveOptions,
    face_stream: FeatureStream,
    /// `None`: the body reads the face's stream (same front end).
    body_stream: Option<FeatureStream>,
    style_f: Tensor<2>,
    body: BodySampler<'g>,
    n_live: usize,
    n_seed: usize,
    face_next: usize,
    /// F̂ (normalised), kept for the fusion window.
    face_hat: History,
    /// The eyes' process (`GenerateOptions::eyes`), stepped once per face frame made final.
    eyes: Option<(EyeChannels, Eyes)>,
    /// Start of the next body chunk = the first body frame not yet final.
    body_next: usize,
    /// The last chunk sampled (blended), its start: its tail is final when no chunk follows.
    last_chunk: Option<(usize, Vec<f32>)>,
    /// B̂ (normalised) of the final body frames.
    body_hat: History,
    /// Ends of the body runs made final and not yet handed out, in order.
    body_runs: VecDeque<usize>,
    /// First body frame not yet fused (fusion waits for F̂ of its window).
    fused_next: usize,
    /// First body frame not yet handed out (`fused_next` minus the held-back frames).
    body_out: usize,
    /// The held-back frames of the last fusion window: first frame, fused values (normalised).
    fusion_tail: Option<(usize, Vec<f32>)>,
}

impl Generator {
    /// Start a live session (module [`crate::live`]).
    pub fn live(&self, opts: LiveOptions) -> Result<LiveSession<'_>> {
        let b = &self.bundle;
        self.check(&opts.generate)?;
        let n_seed = b.body_config.n_seed;
        let n_live = opts.body_chunk.unwrap_or(n_seed + 6);
        if n_live <= n_seed {
            return Err(GenerateError::Option(format!("--body-chunk {n_live}: must be larger than the bundle's {n_seed} seed frames")));
        }
        if opts.face_hop == 0 || opts.face_context == 0 {
            return Err(GenerateError::Option("face hop and face context must be at least one frame".into()));
        }
        let stream = |f: &dyn AudioFeatures| FeatureStream::new(f, SPEECH_RATE, self.fps()).map_err(|e| stage("audio features", e));
        let face_stream = stream(self.face_front.as_ref())?;
        let body_stream = match &self.body_front {
            None => None,
            Some(f) => Some(stream(f.as_ref())?),
        };
        let dev = &self.device;
        let (style_f, style_b) = self.style_codes(&opts.generate)?;
        let seed = Tensor::<3>::zeros([1, n_seed, b.body_config.pose_dim], dev); // normalised mean pose
        let o = &opts.generate;
        let (net, sampler, audio_guidance) = self.body_network(o.sampler, o.audio_guidance)?;
        let lopts = LongSampleOptions { sampler, gamma: o.guidance, audio_guidance, seed: o.seed };
        let eyes = o.eyes.then(|| (EyeChannels::new(&b.meta.face_names), Eyes::new(o.seed, self.fps(), SPEECH_RATE)));
        let body = match net {
            BodyNet::Cpu(cpu) => ChunkSampler::new(cpu, &self.diffusion, style_b, seed, &lopts, n_live).map(BodySampler::Cpu),
            BodyNet::Burn(model) => ChunkSampler::new(model, &self.diffusion, style_b, seed, &lopts, n_live).map(BodySampler::Burn),
        }
        .map_err(|e| stage("body diffusion", e))?;
        Ok(LiveSession {
            g: self,
            opts,
            face_stream,
            body_stream,
            style_f,
            body,
            n_live,
            n_seed,
            face_next: 0,
            face_hat: History::new(b.face_config.out_dim),
            eyes,
            body_next: 0,
            last_chunk: None,
            body_hat: History::new(b.body_config.pose_dim),
            body_runs: Default::default(),
            fused_next: 0,
            body_out: 0,
            fusion_tail: None,
        })
    }
}

impl<'g> LiveSession<'g> {
    /// The options the session runs with (`body_chunk` resolved).
    pub fn options(&self) -> LiveOptions {
        LiveOptions { body_chunk: Some(self.n_live), ..self.opts.clone() }
    }

    /// Each part's look-ahead (module docs).
    pub fn lookahead(&self) -> LookAhead {
        let fps = self.g.fps();
        let feat = |s: &FeatureStream| s.receptive_field().after as f64 / SPEECH_RATE as f64;
        let face_feat = feat(&self.face_stream);
        let body_feat = self.body_stream.as_ref().map_or(face_feat, feat);
        let fusion = if self.opts.generate.fusion { self.opts.fusion_lookahead } else { 0 };
        LookAhead { face_s: face_feat + self.opts.face_lookahead as f64 / fps, body_s: body_feat + (self.n_live + fusion) as f64 / fps }
    }

    /// Samples received so far.
    pub fn received(&self) -> usize {
        self.face_stream.received()
    }

    /// Append 16 kHz mono samples; returns the frames that became final.
    pub fn push(&mut self, samples: &[f32]) -> Result<LiveFrames> {
        let g = self.g;
        self.face_stream.push(g.face_front.as_ref(), samples).map_err(|e| stage("audio features", e))?;
        if let (Some(s), Some(f)) = (self.body_stream.as_mut(), g.body_front.as_ref()) {
            s.push(f.as_ref(), samples).map_err(|e| stage("audio features", e))?;
        }
        if let Some((_, eyes)) = self.eyes.as_mut() {
            eyes.push_audio(samples);
        }
        self.step(false)
    }

    /// The audio has ended: every remaining frame (`frames_for(duration, fps)` in all).
    pub fn finish(&mut self) -> Result<LiveFrames> {
        let g = self.g;
        self.face_stream.finish(g.face_front.as_ref()).map_err(|e| stage("audio features", e))?;
        if let (Some(s), Some(f)) = (self.body_stream.as_mut(), g.body_front.as_ref()) {
            s.finish(f.as_ref()).map_err(|e| stage("audio features", e))?;
        }
        self.step(true)
    }

    fn body_stream(&self) -> &FeatureStream {
        self.body_stream.as_ref().unwrap_or(&self.face_stream)
    }

    fn step(&mut self, finished: bool) -> Result<LiveFrames> {
        let mut out = LiveFrames::default();
        self.face_step(finished, &mut out)?;
        self.body_step(finished)?;
        self.fusion_step(finished, &mut out)?;
        // Features no part will read again.
        let face_keep = self.face_next.saturating_sub(self.opts.face_context);
        if self.body_stream.is_some() {
            self.face_stream.forget_before(face_keep);
            let body_next = self.body_next;
            if let Some(s) = self.body_stream.as_mut() {
                s.forget_before(body_next);
            }
        } else {
            self.face_stream.forget_before(face_keep.min(self.body_next));
        }
        Ok(out)
    }

    /// Normalised features of `from..to` as `[1, to − from, A]`, the last frame repeated up to `len`.
    fn features(&self, body: bool, from: usize, to: usize, len: usize) -> Result<Tensor<3>> {
        let (stream, part) =
            if body { (self.body_stream(), &self.g.bundle.body_audio) } else { (&self.face_stream, &self.g.bundle.face_audio) };
        let dim = stream.dim();
        let mut data = stream.frames(from..to).to_vec();
        let last = data[data.len() - dim..].to_vec();
        for _ in to - from..len {
            data.extend_from_slice(&last);
        }
        part.stats.normalise(&mut data).map_err(|e| stage("audio features", e))?;
        Ok(Tensor::<3>::from_data(TensorData::new(data, [1, len, dim]), &self.g.device))
    }

    /// Face frames in hops of `face_hop`: hop `[f, e)` runs the generator on the window
    /// `[e − face_context, e + face_lookahead)` (cut at the audio's end), a fixed schedule, so
    /// the frames do not depend on how the audio was cut into pieces.
    fn face_step(&mut self, finished: bool, out: &mut LiveFrames) -> Result<()> {
        let b = &self.g.bundle;
        let fd = b.face_config.out_dim;
        let (hop, look, ctx) = (self.opts.face_hop, self.opts.face_lookahead, self.opts.face_context);
        loop {
            let ready = self.face_stream.ready();
            let f = self.face_next;
            let e = if finished { (f + hop).min(ready) } else { f + hop };
            if e <= f || (!finished && e + look > ready) {
                return Ok(());
            }
            let (w0, w1) = (e.saturating_sub(ctx), (e + look).min(ready));
            let y = to_vec(b.face.forward(self.features(false, w0, w1, w1 - w0)?, self.style_f.clone()))?;
            let hat = &y[(f - w0) * fd..(e - w0) * fd];
            self.face_hat.data.extend_from_slice(hat);
            let mut w = hat.to_vec();
            b.face_stats.denormalise(&mut w).map_err(|e| stage("face", e))?;
            for (k, frame) in w.chunks_exact(fd).enumerate() {
                let mut weights: Vec<f32> = frame.iter().map(|v| v.clamp(0.0, 1.0)).collect();
                if let Some((channels, eyes)) = self.eyes.as_mut() {
                    channels.apply(&eyes.step(), &mut weights);
                }
                out.face.push(LiveFace { index: f + k, weights });
            }
            self.face_next = e;
        }
    }

    fn body_step(&mut self, finished: bool) -> Result<()> {
        let (n, ns) = (self.n_live, self.n_seed);
        let stride = n - ns;
        let pd = self.g.bundle.body_config.pose_dim;
        loop {
            let ready = self.body_stream().ready();
            let s = self.body_next;
            if !finished && ready < s + n {
                return Ok(());
            }
            if finished && s >= ready {
                return Ok(());
            }
            // As offline: a chunk exists while its start plus the seed frames is inside the
            // audio; otherwise the previous chunk's tail is final as it is.
            if finished && s > 0 && s + ns >= ready {
                let (start, chunk) = self.last_chunk.take().expect("a chunk precedes any later start");
                let from = (s - start) * pd;
                self.body_hat.data.extend_from_slice(&chunk[from..from + (ready - s) * pd]);
                self.body_next = ready;
                self.body_runs.push_back(ready);
                return Ok(());
            }
            let to = (s + n).min(ready);
            let audio = self.features(true, s, to, n)?;
            let chunk = self.body.next_chunk(audio).map_err(|e| stage("body diffusion", e))?;
            let chunk = to_vec(chunk)?;
            let last = finished && s + n >= ready;
            let keep = if last { ready - s } else { stride };
            self.body_hat.data.extend_from_slice(&chunk[..keep * pd]);
            self.body_next = s + keep;
            self.body_runs.push_back(s + keep);
            self.last_chunk = Some((s, chunk));
        }
    }

    /// Body runs in the order the sampler made them final, each fused in its own call (window
    /// `[run start − fusion_context, run end)`) once F̂ covers it: again a fixed schedule. The
    /// last `fusion_lookahead` frames of a window are held back and cross-faded with the next
    /// window's values for them (which see further ahead), so the output does not jump where
    /// one window hands over to the next; the end of the audio releases them.
    fn fusion_step(&mut self, finished: bool, out: &mut LiveFrames) -> Result<()> {
        let b = &self.g.bundle;
        let (pd, fd) = (b.body_config.pose_dim, b.face_config.out_dim);
        let ds = b.vqvae_config.downsample.max(1);
        while let Some(&end) = self.body_runs.front() {
            if self.opts.generate.fusion && self.face_hat.end() < end {
                return Ok(());
            }
            self.body_runs.pop_front();
            let last = finished && self.body_runs.is_empty() && self.body_next >= self.body_stream().ready();
            let from = self.fused_next;
            let (body, release) = if self.opts.generate.fusion {
                let w0 = self.fusion_tail.as_ref().map_or(from, |t| t.0).saturating_sub(self.opts.fusion_context);
                let w0 = (w0 - w0 % ds).max(self.body_hat.start).max(self.face_hat.start);
                let t = end - w0;
                let dev = &self.g.device;
                let face = Tensor::<3>::from_data(TensorData::new(self.face_hat.range(w0, end).to_vec(), [1, t, fd]), dev);
                let body = Tensor::<3>::from_data(TensorData::new(self.body_hat.range(w0, end).to_vec(), [1, t, pd]), dev);
                let (fused, _) = split_motion(b.vqvae.fuse(face, body), pd);
                let fused = to_vec(fused)?;
                // Frames [start, end) of this window; the held-back ones fade in from the last.
                let start = self.fusion_tail.as_ref().map_or(from, |t| t.0);
                let mut v = fused[(start - w0) * pd..].to_vec();
                if let Some((_, prev)) = self.fusion_tail.take() {
                    let k = prev.len() / pd;
                    for j in 0..k {
                        let w = (j + 1) as f32 / (k + 1) as f32;
                        for (x, p) in v[j * pd..(j + 1) * pd].iter_mut().zip(&prev[j * pd..(j + 1) * pd]) {
                            *x = (1.0 - w) * p + w * *x;
                        }
                    }
                }
                let hold = if last { 0 } else { self.opts.fusion_lookahead.min(end - start) };
                let release = end - hold;
                if hold > 0 {
                    self.fusion_tail = Some((release, v[(release - start) * pd..].to_vec()));
                }
                v.truncate((release - start) * pd);
                (v, (start, release))
            } else {
                (self.body_hat.range(from, end).to_vec(), (from, end))
            };
            let mut body = body;
            b.body_stats.denormalise(&mut body).map_err(|e| stage("body", e))?;
            for (k, frame) in body.chunks_exact(pd).enumerate() {
                out.body.push(LiveBody { index: release.0 + k, features: frame.to_vec() });
            }
            self.fused_next = end;
            self.body_out = release.1;
            // Keep what the next window reads (a multiple of the downsampling below it).
            let keep = release.1.saturating_sub(self.opts.fusion_context + ds);
            self.face_hat.forget_before(keep);
            self.body_hat.forget_before(keep);
        }
        Ok(())
    }

    /// The animation of the frames handed out so far (as `generate` would return it, for
    /// writing files): the frames both parts have, `face` and `body` as collected in order.
    pub fn assemble(&self, face: &[LiveFace], body: &[LiveBody]) -> Result<Generated> {
        let b = &self.g.bundle;
        let frames = face.len().min(body.len());
        if frames == 0 {
            return Err(GenerateError::Audio { what: "live input".into(), problem: "no frame was generated".into() });
        }
        if face.iter().zip(body).take(frames).enumerate().any(|(i, (f, x))| f.index != i || x.index != i) {
            return Err(stage("live", "frames are not the session's, in order from 0"));
        }
        let fps = self.g.fps();
        let pd = b.body_config.pose_dim;
        let body_features: Vec<f32> = body[..frames].iter().flat_map(|x| x.features.iter().copied()).collect();
        let motion = BodyMotion::from_features(&body_features, frames, (pd - 3) / 6, fps).map_err(|e| stage("body motion", e))?;
        let weights = face[..frames].iter().flat_map(|f| f.weights.iter().copied()).collect();
        let face = FaceAnim { fps, names: b.meta.face_names.clone(), weights, frames };
        let options = self.opts.generate.clone();
        let n_chunks = frames.div_ceil(self.n_live - self.n_seed);
        Ok(Generated { body: motion, face, body_features, frames, fps, n_chunks, options, timings: Timings::default(), unfused: None })
    }
}

/// When the received samples arrived, to measure each frame's latency: frame `f` covers the
/// audio from sample `ceil(f · 16000 / fps)`, and its latency runs from the arrival of that
/// first sample (the worst case over the samples it covers) to when it is sent.
#[derive(Debug, Clone)]
pub struct ArrivalClock {
    fps: f64,
    /// (samples received in all after a block, when that block arrived), in order.
    marks: VecDeque<(usize, Instant)>,
}

impl ArrivalClock {
    pub fn new(fps: f64) -> Self {
        Self { fps, marks: VecDeque::new() }
    }

    /// A block arrived `at`, bringing the total received to `received`.
    pub fn record(&mut self, received: usize, at: Instant) {
        self.marks.push_back((received, at));
    }

    /// When the first sample of frame `f` arrived (`None`: not yet, or forgotten).
    pub fn frame_audio_at(&self, f: usize) -> Option<Instant> {
        let first = (f as f64 * SPEECH_RATE as f64 / self.fps).ceil() as usize;
        self.marks.iter().find(|(end, _)| *end > first).map(|(_, at)| *at)
    }

    /// Drop the arrivals older than frame `f`'s audio.
    pub fn forget_before_frame(&mut self, f: usize) {
        let first = (f as f64 * SPEECH_RATE as f64 / self.fps).ceil() as usize;
        while self.marks.len() > 1 && self.marks[0].0 <= first {
            self.marks.pop_front();
        }
    }
}

/// How a [`drive`] ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveEnd {
    /// The source ended (end of file or stream).
    Finished,
    /// `stop` was set (Ctrl-C).
    Stopped,
    /// The source failed (a device that disappeared, a reader error): the message.
    SourceFailed(String),
}

/// What [`drive`]'s consumer may fail with (kept as the source of [`GenerateError::Emit`]).
pub type EmitError = Box<dyn std::error::Error + Send + Sync>;

/// Run `session` over `blocks` until the source ends, fails or `stop` is set; then finish the
/// session (the remaining frames of what arrived). `emit` gets every batch of final frames with
/// the arrival clock (for latency) right after they are made; an error from it stops the run.
pub fn drive(
    session: &mut LiveSession,
    blocks: &AudioBlocks,
    stop: &AtomicBool,
    mut emit: impl FnMut(LiveFrames, &ArrivalClock) -> std::result::Result<(), EmitError>,
) -> Result<LiveEnd> {
    let mut clock = ArrivalClock::new(session.g.fps());
    let end = loop {
        if stop.load(Ordering::Relaxed) {
            break LiveEnd::Stopped;
        }
        match blocks.recv_timeout(Duration::from_millis(50)) {
            Ok(Ok(block)) => {
                clock.record(session.received() + block.samples.len(), block.available_at);
                let out = session.push(&block.samples)?;
                emit(out, &clock).map_err(GenerateError::Emit)?;
                // Arrivals the frames still to come may need.
                clock.forget_before_frame(session.face_next.min(session.body_out));
            }
            Ok(Err(e)) => break LiveEnd::SourceFailed(e.to_string()),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break LiveEnd::Finished,
        }
    };
    if session.received() > 0 {
        let out = session.finish()?;
        emit(out, &clock).map_err(GenerateError::Emit)?;
    }
    Ok(end)
}
