//! Face generator (SPEC §5, paper §2.1): audio features → 51 ARKit blendshape weights per frame.
//!
//! ```text
//! F_a [B,T,A] ─┐
//! E_s [B,S] ───┴─ concat at every frame (eq. 1) F'_a [B,T,A+S]
//!   (S = speakers, or speakers + BEAT's 8 emotions: [`style_code`])
//!   → linear A+S → H·d_h (8 × 64 = 512)                                  "projection"
//!   → x = LayerNorm(x + Dropout(MHA(x, x, x)))  (H heads × d_h, post-norm residual)
//!   → TCN: per layer l (dilation δ_l ∈ {1,2,4,8}):
//!       y = ReLU(conv_k,δ(Dropout(ReLU(conv_k,δ(x)))));  x = ReLU(y + R(x))
//!       (R = 1×1 conv where the channel count changes, identity otherwise)
//!   → linear C → 51                                                      F̂ [B,T,51]
//! ```
//! Loss: MSE `mean((F̂ − F)²)` ([`mse_loss`]); the paper trains with Adam lr 1e-4, β (0.9, 0.999).
//!
//! Decisions where the paper is silent:
//! - The generator takes *features*, not audio: the wav2vec 2.0 encoder (crates/encoders) sits in
//!   front and is fine-tuned end to end by the trainer when the user gives a checkpoint; otherwise
//!   the built-in features are used. `audio_dim` is the feature width.
//! - The TCN is non-causal: each dilated conv pads `δ·(k−1)/2` frames on both sides, so the
//!   output has the input's length and frame t sees `t ± Σ_l 2·δ_l·(k−1)/2` frames (±30 for the
//!   paper preset). Generation is offline and mouth shapes anticipate the sound (coarticulation),
//!   so future context helps; a causal TCN would only be needed for streaming.
//! - No positional encoding before the attention: the attention acts as sequence-wide context
//!   and stays length-agnostic (a whole take can be generated at once); the TCN supplies order.
//! - Outputs are in the normalised space of the face stats (crate `stats`); the caller
//!   denormalises and clamps to [0, 1].
//!
//! API:
//! - `FaceGeneratorConfig::{paper(), tiny()}`, `.validate()`, `.init(&device) -> FaceGenerator`
//! - `FaceGenerator::forward(&self, features [B,T,A], style [B,S]) -> [B,T,out_dim]`
//! - `FaceGenerator::forward_chunked(&self, features, style, chunk, overlap) -> [B,T,out_dim]`
//!   (long takes in overlapping windows, linear cross-fade)
//! - `FaceGenerator::check_inputs(&self, features_dims, style_dims) -> Result<(), ModelError>`
//! - `style_one_hot(ids, n_styles, &device) -> Result<Tensor<2>, ModelError>`
//! - `style_code(speakers, emotions, n_styles, n_emotions, &device) -> Result<Tensor<2>, ModelError>`
//!   (the speaker one-hot followed by the emotion one-hot, for networks with `n_emotions > 0`)
//! - `mse_loss(pred, target) -> Tensor<1>`
//! - `FaceGenerator::save(&self, dir)`, `FaceGenerator::load(dir, &device) -> (FaceGenerator, config)`

use std::path::Path;

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError};

/// Errors of model inputs and configs (shape mismatches the caller can trigger with user data).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("invalid config: {0}")]
    Config(String),
    #[error("input shape: {0}")]
    Shape(String),
}

/// Hyperparameters of the face generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceGeneratorConfig {
    /// Width of the audio features per frame (768 for wav2vec 2.0 base, 1024 large).
    pub audio_dim: usize,
    /// Number of style (speaker) classes of the one-hot code.
    pub n_styles: usize,
    /// Emotion classes whose one-hot follows the speaker's in the style code ([`style_code`]):
    /// 0 (the paper: speaker only) or BEAT's 8 ([`N_EMOTIONS`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub n_emotions: usize,
    /// Attention heads (paper 8).
    pub n_heads: usize,
    /// Width of each head (paper 64); the model width is `n_heads · head_dim`.
    pub head_dim: usize,
    /// Channels of every TCN layer (paper 64).
    pub tcn_channels: usize,
    /// Kernel size of the TCN convs (paper 3; odd).
    pub tcn_kernel: usize,
    /// One dilation per TCN layer (paper 4 layers: 1, 2, 4, 8).
    pub tcn_dilations: Vec<usize>,
    /// Output channels (51 ARKit blendshapes).
    pub out_dim: usize,
    /// Dropout after attention and inside TCN blocks (paper silent; 0.1).
    pub dropout: f64,
}

impl FaceGeneratorConfig {
    /// The paper's setting, with wav2vec 2.0 base features (768) and BEAT's 30 English speakers.
    pub fn paper() -> Self {
        Self {
            audio_dim: 768,
            n_styles: 30,
            n_emotions: 0,
            n_heads: 8,
            head_dim: 64,
            tcn_channels: 64,
            tcn_kernel: 3,
            tcn_dilations: vec![1, 2, 4, 8],
            out_dim: 51,
            dropout: 0.1,
        }
    }

    /// A small model for CPU tests.
    pub fn tiny() -> Self {
        Self {
            audio_dim: 16,
            n_styles: 4,
            n_emotions: 0,
            n_heads: 2,
            head_dim: 8,
            tcn_channels: 16,
            tcn_kernel: 3,
            tcn_dilations: vec![1, 2],
            out_dim: 51,
            dropout: 0.0,
        }
    }

    /// Model width `n_heads · head_dim`.
    pub fn d_model(&self) -> usize {
        self.n_heads * self.head_dim
    }

    /// Width of the style code: `n_styles + n_emotions`.
    pub fn style_width(&self) -> usize {
        self.n_styles + self.n_emotions
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: &str| Err(ModelError::Config(format!("face generator: {m}")));
        if self.audio_dim == 0 || self.out_dim == 0 || self.n_heads == 0 || self.head_dim == 0 {
            return bad("audio_dim, out_dim, n_heads and head_dim must be positive");
        }
        if self.tcn_channels == 0 || self.tcn_dilations.is_empty() || self.tcn_dilations.contains(&0) {
            return bad("the TCN needs positive channels and at least one positive dilation");
        }
        if self.tcn_kernel.is_multiple_of(2) {
            return bad("tcn_kernel must be odd (same-length non-causal padding)");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout must be in [0, 1)");
        }
        let sizes =
            [self.audio_dim, self.n_styles, self.n_emotions, self.n_heads, self.head_dim, self.tcn_channels, self.tcn_kernel, self.out_dim];
        if sizes.iter().chain(&self.tcn_dilations).any(|&v| v > crate::strict::MAX_WIDTH) || self.tcn_dilations.len() > 1024 {
            return bad(&format!(
                "a width, count or dilation beyond {} (no network of that size fits a machine)",
                crate::strict::MAX_WIDTH
            ));
        }
        let (d, c) = (self.d_model() as u128, self.tcn_channels as u128);
        let params = (self.audio_dim as u128 + self.style_width() as u128) * d
            + 4 * d * d
            + self.tcn_dilations.len() as u128 * 2 * self.tcn_kernel as u128 * c * d.max(c)
            + c * self.out_dim as u128;
        crate::strict::check_params(params).map_err(|m| ModelError::Config(format!("face generator: {m}")))?;
        Ok(())
    }

    /// Build the network (weights from the device's RNG: seed it with `device.seed(s)` first).
    /// Panics on an invalid config; call [`FaceGeneratorConfig::validate`] for user configs
    /// ([`FaceGenerator::load`] does).
    pub fn init(&self, device: &Device) -> FaceGenerator {
        self.validate().expect("face generator config");
        let d = self.d_model();
        let mut tcn = Vec::new();
        let mut c_in = d;
        for &dil in &self.tcn_dilations {
            tcn.push(TemporalBlock::new(c_in, self.tcn_channels, self.tcn_kernel, dil, self.dropout, device));
            c_in = self.tcn_channels;
        }
        FaceGenerator {
            input: LinearConfig::new(self.audio_dim + self.style_width(), d).init(device),
            attention: MultiHeadAttentionConfig::new(d, self.n_heads).with_dropout(self.dropout).init(device),
            attention_norm: LayerNormConfig::new(d).init(device),
            attention_dropout: DropoutConfig::new(self.dropout).init(),
            tcn,
            output: LinearConfig::new(self.tcn_channels, self.out_dim).init(device),
            audio_dim: self.audio_dim,
            style_width: self.style_width(),
        }
    }
}

/// One residual TCN block (Bai et al. 2018): two dilated convs, ReLU, dropout, residual.
#[derive(Module, Debug)]
pub struct TemporalBlock {
    pub conv1: Conv1d,
    pub conv2: Conv1d,
    /// 1×1 conv on the residual path when the channel count changes.
    pub residual: Option<Conv1d>,
    pub dropout: Dropout,
}

impl TemporalBlock {
    /// `kernel` must be odd; the output has the input's length (non-causal, see the module docs).
    pub fn new(c_in: usize, c_out: usize, kernel: usize, dilation: usize, dropout: f64, device: &Device) -> Self {
        let pad = dilation * (kernel - 1) / 2;
        let conv = |ci| {
            Conv1dConfig::new(ci, c_out, kernel).with_dilation(dilation).with_padding(PaddingConfig1d::Explicit(pad, pad)).init(device)
        };
        Self {
            conv1: conv(c_in),
            conv2: conv(c_out),
            residual: (c_in != c_out).then(|| Conv1dConfig::new(c_in, c_out, 1).init(device)),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `[B, C_in, T] → [B, C_out, T]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = self.dropout.forward(relu(self.conv1.forward(x.clone())));
        let y = self.dropout.forward(relu(self.conv2.forward(y)));
        let r = match &self.residual {
            Some(c) => c.forward(x),
            None => x,
        };
        relu(y + r)
    }
}

/// The face generator network (see the module docs for the layer order).
#[derive(Module, Debug)]
pub struct FaceGenerator {
    pub input: Linear,
    pub attention: MultiHeadAttention,
    pub attention_norm: LayerNorm,
    pub attention_dropout: Dropout,
    pub tcn: Vec<TemporalBlock>,
    pub output: Linear,
    audio_dim: usize,
    /// `n_styles + n_emotions` of the config.
    style_width: usize,
}

impl FaceGenerator {
    /// Check input shapes: features `[B, T, audio_dim]` with `T ≥ 1`, style `[B, n_styles + n_emotions]`.
    pub fn check_inputs(&self, features: [usize; 3], style: [usize; 2]) -> Result<(), ModelError> {
        let [b, t, a] = features;
        if a != self.audio_dim {
            return Err(ModelError::Shape(format!("face generator expects {}-d audio features per frame, got {a}", self.audio_dim)));
        }
        if t == 0 || b == 0 {
            return Err(ModelError::Shape("face generator got an empty batch or sequence".into()));
        }
        if style != [b, self.style_width] {
            return Err(ModelError::Shape(format!("style must be [{b}, {}] (a style code per sample), got {style:?}", self.style_width)));
        }
        Ok(())
    }

    /// `features [B,T,audio_dim]`, `style [B,n_styles + n_emotions]` ([`style_code`], or all zeros for "no style")
    /// → normalised blendshapes `[B,T,out_dim]`. Panics on shapes [`Self::check_inputs`] refuses.
    pub fn forward(&self, features: Tensor<3>, style: Tensor<2>) -> Tensor<3> {
        if let Err(e) = self.check_inputs(features.dims(), style.dims()) {
            panic!("{e}");
        }
        let [b, t, _] = features.dims();
        let style = style.unsqueeze_dim::<3>(1).expand([b, t, self.style_width]);
        let x = self.input.forward(Tensor::cat(vec![features, style], 2)); // eq. 1
        let a = self.attention.forward(MhaInput::self_attn(x.clone())).context;
        let x = self.attention_norm.forward(x + self.attention_dropout.forward(a));
        let mut h = x.swap_dims(1, 2); // [B, C, T]
        for block in &self.tcn {
            h = block.forward(h);
        }
        self.output.forward(h.swap_dims(1, 2))
    }

    /// Long sequences with bounded memory (attention is quadratic in T): run
    /// [`Self::forward`] on windows of `chunk` frames that overlap by `overlap` frames and
    /// cross-fade the overlaps linearly (frame weights rise `1/(o+1), 2/(o+1), …` into a window
    /// and fall out of it, normalised by their sum). The last window is aligned to end at T.
    /// `T ≤ chunk` is a single plain forward. Panics on `overlap ≥ chunk` or bad shapes.
    pub fn forward_chunked(&self, features: Tensor<3>, style: Tensor<2>, chunk: usize, overlap: usize) -> Tensor<3> {
        assert!(overlap < chunk, "overlap {overlap} must be smaller than chunk {chunk}");
        let [b, t, a] = features.dims();
        if t <= chunk {
            return self.forward(features, style);
        }
        let mut starts: Vec<usize> = (0..).map(|i| i * (chunk - overlap)).take_while(|&s| s + chunk < t).collect();
        starts.push(t - chunk);
        starts.dedup();
        let o_dim = self.output.weight.dims()[1];
        let mut sum = vec![0f32; b * t * o_dim];
        let mut wsum = vec![0f32; t];
        let device = features.device();
        for (ci, &s) in starts.iter().enumerate() {
            let x = features.clone().slice([0..b, s..s + chunk, 0..a]);
            let y = self.forward(x, style.clone()).into_data().try_to_vec_as::<f32>().expect("face output to host");
            for f in 0..chunk {
                let rise = if ci == 0 { 1.0 } else { ((f + 1) as f32 / (overlap + 1) as f32).min(1.0) };
                let fall = if ci + 1 == starts.len() { 1.0 } else { ((chunk - f) as f32 / (overlap + 1) as f32).min(1.0) };
                let w = rise.min(fall);
                wsum[s + f] += w;
                for bi in 0..b {
                    let dst = (bi * t + s + f) * o_dim;
                    let src = (bi * chunk + f) * o_dim;
                    for k in 0..o_dim {
                        sum[dst + k] += w * y[src + k];
                    }
                }
            }
        }
        for (f, frame) in sum.chunks_exact_mut(o_dim).enumerate() {
            let w = wsum[f % t];
            frame.iter_mut().for_each(|v| *v /= w);
        }
        Tensor::<1>::from_floats(sum.as_slice(), &device).reshape([b, t, o_dim])
    }

    /// Write `dir/config.json` + `dir/model.safetensors`.
    pub fn save(&self, config: &FaceGeneratorConfig, dir: &Path) -> Result<(), CheckpointError> {
        checkpoint::save(dir, config, self)
    }

    /// Load a folder written by [`FaceGenerator::save`].
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, FaceGeneratorConfig), CheckpointError> {
        let config: FaceGeneratorConfig = checkpoint::load_config(dir)?;
        let model = Self::load_with_config(dir, &config, device)?;
        Ok((model, config))
    }

    /// Apply the weights of `dir` to a network built from `config` (error if they do not fit).
    pub fn load_with_config(dir: &Path, config: &FaceGeneratorConfig, device: &Device) -> Result<Self, CheckpointError> {
        config.validate().map_err(|e| CheckpointError::Config { path: dir.join(checkpoint::CONFIG_FILE), source: e.into() })?;
        checkpoint::load_weights(config.init(device), dir)
    }
}

/// One-hot style codes `[ids.len(), n_styles]`; an id ≥ `n_styles` is an error.
pub fn style_one_hot(ids: &[usize], n_styles: usize, device: &Device) -> Result<Tensor<2>, ModelError> {
    let mut v = vec![0f32; ids.len() * n_styles];
    for (i, &id) in ids.iter().enumerate() {
        if id >= n_styles {
            return Err(ModelError::Shape(format!("style id {id} out of range (the model has {n_styles} styles)")));
        }
        v[i * n_styles + id] = 1.0;
    }
    Ok(Tensor::<1>::from_floats(v.as_slice(), device).reshape([ids.len(), n_styles]))
}

/// BEAT's emotion classes (SPEC §2: neutral, happiness, anger, sadness, contempt, surprise, fear,
/// disgust, in this order), the width of a style code's emotion part when a network has one.
pub const N_EMOTIONS: usize = 8;

/// Style codes `[speakers.len(), n_styles + n_emotions]`: the speaker one-hot
/// ([`style_one_hot`]), followed, for a network with `n_emotions > 0`, by the one-hot of each
/// sample's emotion class (`emotions[i]`, BEAT's class index; SPEC §2). Both parts are inputs of
/// the same linear layer, so the embedding is the sum of a speaker's and an emotion's. An id out
/// of range, or `emotions` of another length than `speakers` where the network has emotions, is
/// an error; with `n_emotions == 0` `emotions` is not read (the paper's speaker-only code).
pub fn style_code(
    speakers: &[usize],
    emotions: &[usize],
    n_styles: usize,
    n_emotions: usize,
    device: &Device,
) -> Result<Tensor<2>, ModelError> {
    if n_emotions == 0 {
        return style_one_hot(speakers, n_styles, device);
    }
    if emotions.len() != speakers.len() {
        return Err(ModelError::Shape(format!("{} emotions for {} speakers", emotions.len(), speakers.len())));
    }
    let w = n_styles + n_emotions;
    let mut v = vec![0f32; speakers.len() * w];
    for (i, (&s, &e)) in speakers.iter().zip(emotions).enumerate() {
        if s >= n_styles {
            return Err(ModelError::Shape(format!("style id {s} out of range (the model has {n_styles} styles)")));
        }
        if e >= n_emotions {
            return Err(ModelError::Shape(format!("emotion class {e} out of range (the model has {n_emotions} emotions)")));
        }
        v[i * w + s] = 1.0;
        v[i * w + n_styles + e] = 1.0;
    }
    Ok(Tensor::<1>::from_floats(v.as_slice(), device).reshape([speakers.len(), w]))
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Mean squared error over all elements.
pub fn mse_loss<const D: usize>(pred: Tensor<D>, target: Tensor<D>) -> Tensor<1> {
    (pred - target).square().mean()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::module::{ModuleVisitor, Param};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Distribution, Gradients};

    /// Paths of float parameters that got no gradient (or a non-finite / all-zero one).
    pub(crate) fn params_without_grad<M: Module>(m: &M, grads: &Gradients) -> Vec<String> {
        struct V<'a> {
            grads: &'a Gradients,
            path: Vec<String>,
            bad: Vec<String>,
        }
        impl ModuleVisitor for V<'_> {
            fn enter_module(&mut self, name: &str, _: &str) {
                self.path.push(name.to_string());
            }
            fn exit_module(&mut self, _: &str, _: &str) {
                self.path.pop();
            }
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let ok = match p.val().grad(self.grads) {
                    Some(g) => {
                        let a: f32 = g.abs().sum().into_scalar();
                        a.is_finite() && a > 0.0
                    }
                    None => false,
                };
                if !ok {
                    self.bad.push(format!("{} ({:?})", self.path.join("."), p.val().dims()));
                }
            }
        }
        let mut v = V { grads, path: vec![], bad: vec![] };
        m.visit(&mut v);
        v.bad
    }

    fn batch(cfg: &FaceGeneratorConfig, b: usize, t: usize, device: &Device) -> (Tensor<3>, Tensor<2>, Tensor<3>) {
        let x = Tensor::<3>::random([b, t, cfg.audio_dim], Distribution::Normal(0.0, 1.0), device);
        let ids: Vec<usize> = (0..b).map(|i| i % cfg.n_styles).collect();
        let s = style_one_hot(&ids, cfg.n_styles, device).unwrap();
        // a learnable target: a fixed random map of each frame's features and its neighbours
        // plus a per-style offset (what a face generator must do), not unlearnable noise
        let w = Tensor::<2>::random([cfg.audio_dim, cfg.out_dim], Distribution::Normal(0.0, 0.3), device);
        let o = Tensor::<2>::random([cfg.n_styles, cfg.out_dim], Distribution::Normal(0.0, 1.0), device);
        let h = x.clone().matmul(w.unsqueeze::<3>());
        let prev = Tensor::cat(vec![h.clone().slice([0..b, 0..1]), h.clone().slice([0..b, 0..t - 1])], 1);
        let y = (h + prev).tanh() + s.clone().matmul(o).unsqueeze_dim::<3>(1);
        (x, s, y)
    }

    #[test]
    fn shapes_and_input_errors() {
        let device = Device::flex();
        device.seed(1);
        let cfg = FaceGeneratorConfig::tiny();
        let m = cfg.init(&device);
        let (x, s, _) = batch(&cfg, 3, 17, &device);
        assert_eq!(m.forward(x, s).dims(), [3, 17, 51]);
        assert!(m.check_inputs([3, 17, 15], [3, 4]).is_err());
        assert!(m.check_inputs([3, 17, 16], [2, 4]).is_err());
        assert!(style_one_hot(&[4], 4, &device).is_err());
        let mut bad = cfg.clone();
        bad.tcn_kernel = 4;
        assert!(bad.validate().is_err());
        // the paper preset builds and runs (one short sequence)
        let p = FaceGeneratorConfig::paper().init(&device);
        let x = Tensor::<3>::zeros([1, 8, 768], &device);
        assert_eq!(p.forward(x, Tensor::zeros([1, 30], &device)).dims(), [1, 8, 51]);
    }

    #[test]
    fn chunked_forward_matches_plain_forward_where_one_window_covers() {
        let device = Device::flex();
        device.seed(4);
        let cfg = FaceGeneratorConfig::tiny();
        let m = cfg.init(&device);
        let (x, s, _) = batch(&cfg, 2, 50, &device);
        let host = |t: Tensor<3>| t.into_data().try_to_vec_as::<f32>().unwrap();
        // one window: identical to forward
        assert_eq!(host(m.forward_chunked(x.clone(), s.clone(), 64, 8)), host(m.forward(x.clone(), s.clone())));
        let y = m.forward_chunked(x.clone(), s.clone(), 20, 4);
        assert_eq!(y.dims(), [2, 50, 51]);
        // frames 0..16 are covered by the first window [0, 20) only
        let first = host(m.forward(x.clone().slice([0..2, 0..20, 0..16]), s.clone()));
        let yv = host(y);
        for bi in 0..2 {
            for f in 0..16 {
                for k in 0..51 {
                    let a = yv[(bi * 50 + f) * 51 + k];
                    let b = first[(bi * 20 + f) * 51 + k];
                    assert!((a - b).abs() < 1e-5, "sample {bi} frame {f}");
                }
            }
        }
        assert!(yv.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn every_parameter_gets_gradient_and_one_batch_overfits() {
        let device = Device::flex().autodiff();
        device.seed(2);
        let cfg = FaceGeneratorConfig::tiny();
        let mut m = cfg.init(&device);
        let (x, s, y) = batch(&cfg, 4, 24, &device);
        let loss = mse_loss(m.forward(x.clone(), s.clone()), y.clone());
        let grads = loss.backward();
        assert_eq!(params_without_grad(&m, &grads), Vec::<String>::new());
        let mut opt = AdamConfig::new().init();
        let first: f32 = loss.into_scalar();
        let mut last = first;
        for _ in 0..300 {
            let loss = mse_loss(m.forward(x.clone(), s.clone()), y.clone());
            last = loss.clone().into_scalar();
            let gp = GradientsParams::from_grads(loss.backward(), &m);
            m = opt.step(3e-3, m, gp);
        }
        assert!(last < first / 10.0, "loss {first} -> {last}");
    }

    #[test]
    fn style_code_is_the_speaker_one_hot_then_the_emotion_one_hot() {
        let device = Device::flex();
        let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        // without emotions: exactly the one-hot (the paper's code), emotions not read
        assert_eq!(v(style_code(&[1, 0], &[], 3, 0, &device).unwrap()), v(style_one_hot(&[1, 0], 3, &device).unwrap()));
        let c = style_code(&[1, 0], &[7, 0], 3, N_EMOTIONS, &device).unwrap();
        assert_eq!(c.dims(), [2, 11]);
        let mut want = vec![0f32; 22];
        (want[1], want[3 + 7], want[11], want[11 + 3]) = (1.0, 1.0, 1.0, 1.0);
        assert_eq!(v(c), want);
        let e = style_code(&[0], &[8], 3, N_EMOTIONS, &device).unwrap_err().to_string();
        assert!(e.contains("emotion class 8 out of range"), "{e}");
        assert!(style_code(&[3], &[0], 3, N_EMOTIONS, &device).is_err());
        assert!(style_code(&[0, 1], &[0], 3, N_EMOTIONS, &device).unwrap_err().to_string().contains("1 emotions for 2 speakers"));
        // a generator with emotions takes the wider code, and a config without the field reads as none
        let cfg = FaceGeneratorConfig { n_emotions: N_EMOTIONS, ..FaceGeneratorConfig::tiny() };
        let g = cfg.init(&device);
        assert!(g.check_inputs([1, 4, cfg.audio_dim], [1, cfg.n_styles]).is_err());
        let x = Tensor::<3>::zeros([1, 4, cfg.audio_dim], &device);
        let s = |e: usize| style_code(&[0], &[e], cfg.n_styles, N_EMOTIONS, &device).unwrap();
        let out = |e: usize| g.forward(x.clone(), s(e)).into_data().try_to_vec::<f32>().unwrap();
        assert_ne!(out(0), out(1), "the emotion part reaches the output");
        let mut json = serde_json::to_value(FaceGeneratorConfig::tiny()).unwrap();
        assert!(json.get("n_emotions").is_none(), "a speaker-only config is written as before");
        json["n_emotions"] = 8.into();
        assert_eq!(serde_json::from_value::<FaceGeneratorConfig>(json).unwrap().n_emotions, 8);
    }

    #[test]
    fn save_load_round_trip_and_wrong_config_is_an_error() {
        let device = Device::flex();
        device.seed(3);
        let dir = tempfile::tempdir().unwrap();
        let cfg = FaceGeneratorConfig::tiny();
        let m = cfg.init(&device);
        m.save(&cfg, dir.path()).unwrap();
        let (m2, cfg2) = FaceGenerator::load(dir.path(), &device).unwrap();
        assert_eq!(cfg2, cfg);
        let (x, s, _) = batch(&cfg, 2, 9, &device);
        let a: Vec<f32> = m.forward(x.clone(), s.clone()).into_data().try_to_vec::<f32>().unwrap();
        let b: Vec<f32> = m2.forward(x, s).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(a, b);
        let mut wrong = cfg.clone();
        wrong.tcn_channels = 12;
        let e = FaceGenerator::load_with_config(dir.path(), &wrong, &device).unwrap_err();
        assert!(e.to_string().contains("model.safetensors"), "{e}");
        let mut more = cfg.clone();
        more.tcn_dilations.push(4);
        assert!(FaceGenerator::load_with_config(dir.path(), &more, &device).is_err());
        let mut fewer = cfg;
        fewer.tcn_dilations.pop();
        assert!(FaceGenerator::load_with_config(dir.path(), &fewer, &device).is_err());
    }
}
