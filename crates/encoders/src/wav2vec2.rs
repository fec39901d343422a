//! wav2vec 2.0, HuBERT and WavLM: one model, three checkpoint families.
//!
//! The three share the network of `transformers`' `Wav2Vec2Model` / `HubertModel` /
//! `WavLMModel`, read here from the same `config.json` keys:
//! 1. Feature extractor: 7 (`conv_dim`/`conv_kernel`/`conv_stride`) 1-D convolutions on the raw
//!    16 kHz waveform, GELU after each. `feat_extract_norm = "group"` (base models):
//!    GroupNorm with one group per channel after the first conv only; `"layer"` (large):
//!    LayerNorm over channels after every conv. `conv_bias` toggles the conv biases.
//!    With the standard kernels and strides, frame `j` reads samples `[320 j, 320 j + 400)`
//!    (50 frames per second).
//! 2. Feature projection: LayerNorm over `conv_dim[-1]` (HuBERT: only if
//!    `feat_proj_layer_norm`), then Linear to `hidden_size`.
//! 3. Positional conv embedding: `x + GELU(conv(x))` with a grouped conv of
//!    `num_conv_pos_embeddings` taps (weight-normalised in the checkpoint, folded at load),
//!    zero padding `K/2` each side and the last output frame dropped when `K` is even.
//! 4. Encoder, `do_stable_layer_norm = false` (base, post-LN): `h = LN(x + pos)`, then per layer
//!    `h = LN1(h + Attn(h)); h = LN2(h + FF(h))`. `true` (large, pre-LN):
//!    `h = x + pos`, per layer `h = h + Attn(LN1(h)); h = h + FF(LN2(h))`, final LN after the
//!    last layer.
//! 5. Attention: multi-head scaled dot product, `softmax(q kᵀ / √d_h + bias) v`. WavLM adds a
//!    gated relative position bias: layer 0 owns `rel_attn_embed` (`num_buckets` × heads) and
//!    computes `B[h, i, j] = E[bucket(j − i), h]` (T5-style log buckets, half per direction,
//!    exact below `num_buckets / 4`, log-spaced up to `max_bucket_distance`); every layer gates
//!    it per query: with `x_h` the layer input split per head, `(a, b) = σ(sum over 4 of
//!    Linear_8(x_h))`, `gate = a · (b · c_h − 1) + 2` (`c` = `gru_rel_pos_const`), bias =
//!    `gate[h, i] · B[h, i, j]`.
//!
//! Outputs follow transformers 5's `output_hidden_states=True`: `L + 1` tensors, index 0 = the
//! encoder input (after the LN in post-LN models), index `i` = the output of layer `i`; and
//! `last_hidden_state`, which for pre-LN models is `LN(hidden_states[L])` (older transformers
//! returned that as `hidden_states[L]` itself) and otherwise equals `hidden_states[L]`. Input normalisation (`do_normalize` of
//! `preprocessor_config.json`: `(x − mean) / √(var + 1e-7)`) is applied when the folder asks.

use std::path::Path;

use burn::module::Param;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Embedding, EmbeddingConfig, GroupNorm, GroupNormConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::{gelu, sigmoid, softmax};
use serde::{Deserialize, Serialize};

use crate::weights::Checkpoint;
use crate::EncoderError;

/// Which checkpoint family (they differ only in the attention and in naming defaults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    Wav2Vec2,
    Hubert,
    WavLm,
}

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::Wav2Vec2 => "wav2vec2",
            Family::Hubert => "hubert",
            Family::WavLm => "wavlm",
        }
    }

    /// The family named `wav2vec2`, `hubert` or `wavlm` (the spec prefixes).
    pub fn from_name(name: &str) -> Option<Family> {
        match name {
            "wav2vec2" => Some(Family::Wav2Vec2),
            "hubert" => Some(Family::Hubert),
            "wavlm" => Some(Family::WavLm),
            _ => None,
        }
    }
}

fn default_true() -> bool {
    true
}
fn default_eps() -> f64 {
    1e-5
}
fn default_gelu() -> String {
    "gelu".into()
}
fn default_buckets() -> usize {
    320
}
fn default_max_distance() -> usize {
    800
}

/// The `config.json` keys this network reads (others are ignored); [`SpeechEncoder::save`]
/// writes exactly these.
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct SpeechConfig {
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    pub conv_dim: Vec<usize>,
    pub conv_kernel: Vec<usize>,
    pub conv_stride: Vec<usize>,
    #[serde(default)]
    pub conv_bias: bool,
    pub feat_extract_norm: String,
    #[serde(default = "default_gelu")]
    pub feat_extract_activation: String,
    #[serde(default = "default_gelu")]
    pub hidden_act: String,
    pub num_conv_pos_embeddings: usize,
    pub num_conv_pos_embedding_groups: usize,
    #[serde(default)]
    pub do_stable_layer_norm: bool,
    #[serde(default = "default_eps")]
    pub layer_norm_eps: f64,
    #[serde(default = "default_true")]
    pub feat_proj_layer_norm: bool,
    #[serde(default)]
    pub conv_pos_batch_norm: bool,
    #[serde(default = "default_buckets")]
    pub num_buckets: usize,
    #[serde(default = "default_max_distance")]
    pub max_bucket_distance: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_type: Option<String>,
}

impl SpeechConfig {
    pub fn validate(&self, path: &Path) -> Result<(), EncoderError> {
        let bad = |reason: String| EncoderError::Config { path: path.to_path_buf(), reason, source: None };
        let n = self.conv_dim.len();
        if n == 0 || self.conv_kernel.len() != n || self.conv_stride.len() != n {
            return Err(bad(format!(
                "conv_dim/conv_kernel/conv_stride must have the same non-zero length (got {}, {}, {})",
                n,
                self.conv_kernel.len(),
                self.conv_stride.len()
            )));
        }
        if self.conv_kernel.iter().chain(&self.conv_stride).any(|&k| k == 0) {
            return Err(bad("conv kernels and strides must be positive".into()));
        }
        if self.num_attention_heads == 0 || !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(bad(format!("hidden_size {} not divisible by num_attention_heads {}", self.hidden_size, self.num_attention_heads)));
        }
        if self.num_conv_pos_embedding_groups == 0 || !self.hidden_size.is_multiple_of(self.num_conv_pos_embedding_groups) {
            return Err(bad("hidden_size not divisible by num_conv_pos_embedding_groups".into()));
        }
        if self.feat_extract_norm != "group" && self.feat_extract_norm != "layer" {
            return Err(bad(format!("feat_extract_norm {:?} (expected \"group\" or \"layer\")", self.feat_extract_norm)));
        }
        for act in [&self.feat_extract_activation, &self.hidden_act] {
            if act != "gelu" {
                return Err(bad(format!("activation {act:?} not supported (only \"gelu\")")));
            }
        }
        if self.conv_pos_batch_norm {
            return Err(bad("conv_pos_batch_norm is not supported".into()));
        }
        Ok(())
    }

    /// Samples of receptive field and hop of the conv feature extractor.
    pub fn receptive_field_and_hop(&self) -> (usize, usize) {
        let mut rf = 1;
        let mut hop = 1;
        for (k, s) in self.conv_kernel.iter().zip(&self.conv_stride) {
            rf += (k - 1) * hop;
            hop *= s;
        }
        (rf, hop)
    }

    /// Output frames for `n` input samples (0 when shorter than one receptive field).
    pub fn frames_for_samples(&self, n: usize) -> usize {
        let mut len = n;
        for (k, s) in self.conv_kernel.iter().zip(&self.conv_stride) {
            if len < *k {
                return 0;
            }
            len = (len - k) / s + 1;
        }
        len
    }
}

#[derive(Module, Debug)]
pub enum FeatNorm {
    Group(GroupNorm),
    Layer(LayerNorm),
}

#[derive(Module, Debug)]
pub struct ConvLayer {
    pub conv: Conv1d,
    pub layer_norm: Option<FeatNorm>,
}

/// Per-channel mean and (biased) variance over time of the first conv's output, for the
/// "group" feature-extractor norm (one group per channel: its statistics span the whole input).
#[derive(Debug, Clone)]
pub struct GroupStats {
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
}

impl ConvLayer {
    fn forward(&self, x: Tensor<3>, stats: Option<&GroupStats>) -> Tensor<3> {
        let x = self.conv.forward(x);
        let x = match &self.layer_norm {
            None => x,
            Some(FeatNorm::Group(g)) => match stats {
                None => g.forward(x),
                Some(st) => {
                    // the same affine normalisation with statistics given from outside
                    let dev = x.device();
                    let c = st.mean.len();
                    let mean = Tensor::<1>::from_data(TensorData::new(st.mean.clone(), [c]), &dev).reshape([1, c, 1]);
                    let inv: Vec<f32> = st.var.iter().map(|v| 1.0 / (*v as f64 + g.epsilon).sqrt() as f32).collect();
                    let inv = Tensor::<1>::from_data(TensorData::new(inv, [c]), &dev).reshape([1, c, 1]);
                    let mut y = (x - mean) * inv;
                    if let Some(gamma) = &g.gamma {
                        y = y * gamma.val().reshape([1, c, 1]);
                    }
                    if let Some(beta) = &g.beta {
                        y = y + beta.val().reshape([1, c, 1]);
                    }
                    y
                }
            },
            Some(FeatNorm::Layer(l)) => l.forward(x.swap_dims(1, 2)).swap_dims(1, 2),
        };
        gelu(x)
    }
}

#[derive(Module, Debug)]
pub struct FeatureExtractor {
    pub conv_layers: Vec<ConvLayer>,
}

#[derive(Module, Debug)]
pub struct FeatureProjection {
    pub layer_norm: Option<LayerNorm>,
    pub projection: Linear,
}

#[derive(Module, Debug)]
pub struct PosConv {
    pub conv: Conv1d,
    #[module(skip)]
    pub kernel: usize,
}

impl PosConv {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        // x: [B, T, C]
        let [_, t, _] = x.dims();
        let y = self.conv.forward(x.swap_dims(1, 2));
        let y = if self.kernel.is_multiple_of(2) { y.narrow(2, 0, t) } else { y };
        gelu(y).swap_dims(1, 2)
    }
}

#[derive(Module, Debug)]
pub struct Attention {
    pub q_proj: Linear,
    pub k_proj: Linear,
    pub v_proj: Linear,
    pub out_proj: Linear,
    /// WavLM only (every layer).
    pub gru_rel_pos_const: Option<Param<Tensor<4>>>,
    pub gru_rel_pos_linear: Option<Linear>,
    /// WavLM layer 0 only.
    pub rel_attn_embed: Option<Embedding>,
    #[module(skip)]
    pub heads: usize,
    #[module(skip)]
    pub num_buckets: usize,
    #[module(skip)]
    pub max_distance: usize,
}

/// T5/WavLM relative position bucket of `rel = key − query` (see the module docs).
pub fn relative_bucket(rel: i64, num_buckets: usize, max_distance: usize) -> usize {
    let nb = (num_buckets / 2) as i64;
    let mut bucket = if rel > 0 { nb } else { 0 };
    let r = rel.abs();
    let max_exact = nb / 2;
    if r < max_exact {
        bucket += r;
    } else {
        // float32 as in the reference: log(r / max_exact) / log(max_distance / max_exact) * (nb - max_exact)
        // (the reference divides an f32 tensor by a Python double: the divisor rounds to f32)
        let denom = (max_distance as f64 / max_exact as f64).ln() as f32;
        let v = ((r as f32 / max_exact as f32).ln() / denom) * (nb - max_exact) as f32;
        let large = ((max_exact as f32 + v) as i64).min(nb - 1);
        bucket += large;
    }
    bucket as usize
}

impl Attention {
    /// Relative position bias `[1, H, T, T]` (WavLM layer 0).
    fn compute_bias(&self, emb: &Embedding, t: usize, device: &Device) -> Tensor<4> {
        let mut ids = Vec::with_capacity(t * t);
        for i in 0..t {
            for j in 0..t {
                ids.push(relative_bucket(j as i64 - i as i64, self.num_buckets, self.max_distance) as i64);
            }
        }
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [t, t]), device);
        // [T, T, H] -> [H, T, T]
        let v = emb.forward(ids).permute([2, 0, 1]);
        v.unsqueeze_dim(0)
    }

    /// `x`: [B, T, C]. `bias`: shared ungated relative bias from layer 0 (WavLM).
    fn forward(&self, x: Tensor<3>, bias: &mut Option<Tensor<4>>) -> Tensor<3> {
        let [b, t, c] = x.dims();
        let h = self.heads;
        let hd = c / h;
        let split = |y: Tensor<3>| y.reshape([b, t, h, hd]).swap_dims(1, 2); // [B, H, T, hd]
        let q = split(self.q_proj.forward(x.clone())).mul_scalar((hd as f64).powf(-0.5));
        let k = split(self.k_proj.forward(x.clone()));
        let v = split(self.v_proj.forward(x.clone()));
        let mut scores = q.matmul(k.swap_dims(2, 3)); // [B, H, T, T]
        if let (Some(lin), Some(cst)) = (&self.gru_rel_pos_linear, &self.gru_rel_pos_const) {
            if bias.is_none() {
                let emb = self.rel_attn_embed.as_ref().expect("checked at load: layer 0 has rel_attn_embed");
                *bias = Some(self.compute_bias(emb, t, &x.device()));
            }
            let pb = bias.as_ref().unwrap().clone();
            let xh = split(x); // [B, H, T, hd]
            let proj = lin.forward(xh).reshape([b, h, t, 2, 4]).sum_dim(4).reshape([b, h, t, 2]);
            let g = sigmoid(proj);
            let ga = g.clone().narrow(3, 0, 1);
            let gb = g.narrow(3, 1, 1);
            let gate = ga * (gb * cst.val() - 1.0) + 2.0; // [B, H, T, 1]
            scores = scores + gate * pb;
        }
        let p = softmax(scores, 3);
        let o = p.matmul(v).swap_dims(1, 2).reshape([b, t, c]);
        self.out_proj.forward(o)
    }
}

#[derive(Module, Debug)]
pub struct FeedForward {
    pub intermediate_dense: Linear,
    pub output_dense: Linear,
}

impl FeedForward {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.output_dense.forward(gelu(self.intermediate_dense.forward(x)))
    }
}

#[derive(Module, Debug)]
pub struct EncoderLayer {
    pub attention: Attention,
    pub layer_norm: LayerNorm,
    pub feed_forward: FeedForward,
    pub final_layer_norm: LayerNorm,
}

#[derive(Module, Debug)]
pub struct Encoder {
    pub pos_conv_embed: PosConv,
    pub layer_norm: LayerNorm,
    pub layers: Vec<EncoderLayer>,
    #[module(skip)]
    pub stable_layer_norm: bool,
}

/// The whole network; field names are the checkpoint's tensor names.
#[derive(Module, Debug)]
pub struct SpeechModel {
    pub feature_extractor: FeatureExtractor,
    pub feature_projection: FeatureProjection,
    pub encoder: Encoder,
}

impl SpeechModel {
    /// Random-initialised network of `cfg`'s shape (weights are then applied from a checkpoint).
    pub fn init(cfg: &SpeechConfig, family: Family, device: &Device) -> Self {
        let eps = cfg.layer_norm_eps;
        let mut conv_layers = Vec::new();
        let mut cin = 1;
        for i in 0..cfg.conv_dim.len() {
            let cout = cfg.conv_dim[i];
            let conv =
                Conv1dConfig::new(cin, cout, cfg.conv_kernel[i]).with_stride(cfg.conv_stride[i]).with_bias(cfg.conv_bias).init(device);
            let layer_norm = match (cfg.feat_extract_norm.as_str(), i) {
                ("group", 0) => Some(FeatNorm::Group(GroupNormConfig::new(cout, cout).with_epsilon(1e-5).init(device))),
                ("layer", _) => Some(FeatNorm::Layer(LayerNormConfig::new(cout).with_epsilon(eps).init(device))),
                _ => None,
            };
            conv_layers.push(ConvLayer { conv, layer_norm });
            cin = cout;
        }
        let c_last = *cfg.conv_dim.last().unwrap();
        let d = cfg.hidden_size;
        let proj_ln = family != Family::Hubert || cfg.feat_proj_layer_norm;
        let feature_projection = FeatureProjection {
            layer_norm: proj_ln.then(|| LayerNormConfig::new(c_last).with_epsilon(eps).init(device)),
            projection: LinearConfig::new(c_last, d).init(device),
        };
        let k = cfg.num_conv_pos_embeddings;
        let pos_conv_embed = PosConv {
            conv: Conv1dConfig::new(d, d, k)
                .with_groups(cfg.num_conv_pos_embedding_groups)
                .with_padding(PaddingConfig1d::Explicit(k / 2, k / 2))
                .init(device),
            kernel: k,
        };
        let h = cfg.num_attention_heads;
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| {
                let wavlm = family == Family::WavLm;
                EncoderLayer {
                    attention: Attention {
                        q_proj: LinearConfig::new(d, d).init(device),
                        k_proj: LinearConfig::new(d, d).init(device),
                        v_proj: LinearConfig::new(d, d).init(device),
                        out_proj: LinearConfig::new(d, d).init(device),
                        gru_rel_pos_const: wavlm.then(|| Param::from_tensor(Tensor::ones([1, h, 1, 1], device))),
                        gru_rel_pos_linear: wavlm.then(|| LinearConfig::new(d / h, 8).init(device)),
                        rel_attn_embed: (wavlm && i == 0).then(|| EmbeddingConfig::new(cfg.num_buckets, h).init(device)),
                        heads: h,
                        num_buckets: cfg.num_buckets,
                        max_distance: cfg.max_bucket_distance,
                    },
                    layer_norm: LayerNormConfig::new(d).with_epsilon(eps).init(device),
                    feed_forward: FeedForward {
                        intermediate_dense: LinearConfig::new(d, cfg.intermediate_size).init(device),
                        output_dense: LinearConfig::new(cfg.intermediate_size, d).init(device),
                    },
                    final_layer_norm: LayerNormConfig::new(d).with_epsilon(eps).init(device),
                }
            })
            .collect();
        SpeechModel {
            feature_extractor: FeatureExtractor { conv_layers },
            feature_projection,
            encoder: Encoder {
                pos_conv_embed,
                layer_norm: LayerNormConfig::new(d).with_epsilon(eps).init(device),
                layers,
                stable_layer_norm: cfg.do_stable_layer_norm,
            },
        }
    }

    /// Conv features `[B, T, C_last]` of a waveform batch `[B, N]`; `stats` replaces the
    /// group norm's own statistics (see [`Self::group_stats`]).
    pub fn extract_features(&self, wav: Tensor<2>, stats: Option<&GroupStats>) -> Tensor<3> {
        let mut x = wav.unsqueeze_dim(1); // [B, 1, N]
        for l in &self.feature_extractor.conv_layers {
            x = l.forward(x, stats);
        }
        x.swap_dims(1, 2)
    }

    /// For a "group"-norm feature extractor: the norm's statistics over the whole of `x`
    /// (one mono waveform: every output frame of the first conv, including those of samples
    /// past the last full encoder frame), accumulated in blocks of `block` conv frames so that
    /// memory stays bounded; `None` for the "layer" norm (which is local in time). Each block
    /// gives its mean and centred sum of squares (two passes, as the norm itself computes
    /// them); blocks are merged in f64 by the pairwise update of Chan et al.
    /// (`M₂ = M₂ᵃ + M₂ᵇ + δ² nₐ n_b / (nₐ + n_b)`, `δ` the difference of the block means).
    pub fn group_stats(&self, x: &[f32], block: usize, device: &Device) -> Option<GroupStats> {
        let first = self.feature_extractor.conv_layers.first()?;
        if !matches!(first.layer_norm, Some(FeatNorm::Group(_))) {
            return None;
        }
        let [c, _, k] = first.conv.weight.dims();
        let s = first.conv.stride;
        if x.len() < k {
            return None;
        }
        let n = (x.len() - k) / s + 1;
        let (mut count, mut mean, mut m2) = (0f64, vec![0f64; c], vec![0f64; c]);
        let mut a = 0;
        while a < n {
            let b = a.saturating_add(block.max(1)).min(n);
            let seg = x[s * a..s * (b - 1) + k].to_vec();
            let len = seg.len();
            let t = Tensor::<3>::from_data(TensorData::new(seg, [1, 1, len]), device);
            let y = first.conv.forward(t); // [1, C, b - a]
            let mb = y.clone().mean_dim(2); // [1, C, 1]
            let m2b = (y - mb.clone()).square().sum_dim(2);
            let mb = mb.into_data().try_into_vec::<f32>().ok()?;
            let m2b = m2b.into_data().try_into_vec::<f32>().ok()?;
            let nb = (b - a) as f64;
            let total = count + nb;
            for ch in 0..c {
                let delta = mb[ch] as f64 - mean[ch];
                mean[ch] += delta * nb / total;
                m2[ch] += m2b[ch] as f64 + delta * delta * count * nb / total;
            }
            count = total;
            a = b;
        }
        Some(GroupStats { mean: mean.iter().map(|&m| m as f32).collect(), var: m2.iter().map(|&q| (q / count) as f32).collect() })
    }

    /// One selected output `[B, T, hidden]` of a waveform batch `[B, N]`: hidden state `layer`,
    /// or `last_hidden_state` for `None` (layers past the one asked for are not computed).
    /// Differentiable on an autodiff device (what fine-tuning calls).
    pub fn output(&self, wav: Tensor<2>, layer: Option<usize>, stats: Option<&GroupStats>) -> Tensor<3> {
        match layer {
            Some(l) => self.forward_hidden(wav, l, stats).0.pop().expect("at least one hidden state"),
            None => {
                let n = self.encoder.layers.len();
                self.forward_hidden(wav, n, stats).1.expect("last layer requested")
            }
        }
    }

    /// Hidden states `0..=max_layer` (see the module docs) of a waveform batch `[B, N]`;
    /// layers past `max_layer` are not computed. When `max_layer` is the last layer, the
    /// encoder's `last_hidden_state` comes too (for pre-LN models: the final LN applied).
    pub fn forward_hidden(&self, wav: Tensor<2>, max_layer: usize, stats: Option<&GroupStats>) -> (Vec<Tensor<3>>, Option<Tensor<3>>) {
        let feats = self.extract_features(wav, stats);
        let feats = match &self.feature_projection.layer_norm {
            Some(ln) => ln.forward(feats),
            None => feats,
        };
        let x = self.feature_projection.projection.forward(feats);
        let enc = &self.encoder;
        let mut h = x.clone() + enc.pos_conv_embed.forward(x);
        let n_layers = enc.layers.len();
        let max_layer = max_layer.min(n_layers);
        let mut out = Vec::with_capacity(max_layer + 1);
        let mut bias = None;
        if !enc.stable_layer_norm {
            h = enc.layer_norm.forward(h);
        }
        for layer in enc.layers.iter().take(max_layer) {
            out.push(h.clone());
            if enc.stable_layer_norm {
                let a = layer.attention.forward(layer.layer_norm.forward(h.clone()), &mut bias);
                h = h + a;
                h = h.clone() + layer.feed_forward.forward(layer.final_layer_norm.forward(h));
            } else {
                let a = layer.attention.forward(h.clone(), &mut bias);
                h = layer.layer_norm.forward(h + a);
                h = layer.final_layer_norm.forward(h.clone() + layer.feed_forward.forward(h));
            }
        }
        let last = (max_layer == n_layers).then(|| if enc.stable_layer_norm { enc.layer_norm.forward(h.clone()) } else { h.clone() });
        out.push(h);
        (out, last)
    }
}

/// A loaded wav2vec2/HuBERT/WavLM checkpoint folder.
#[derive(Debug, Clone)]
pub struct SpeechEncoder {
    pub family: Family,
    pub config: SpeechConfig,
    pub model: SpeechModel,
    /// `do_normalize` of `preprocessor_config.json` (false when the file is absent).
    pub normalize: bool,
    pub device: Device,
}

#[derive(Deserialize)]
struct Preprocessor {
    #[serde(default)]
    do_normalize: bool,
}

/// Read and parse `dir/name` as JSON.
pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, EncoderError> {
    let text = std::fs::read_to_string(path).map_err(|e| EncoderError::Config {
        path: path.to_path_buf(),
        reason: "cannot read".into(),
        source: Some(e.into()),
    })?;
    serde_json::from_str(&text).map_err(|e| EncoderError::Config {
        path: path.to_path_buf(),
        reason: "not a valid config".into(),
        source: Some(e.into()),
    })
}

/// `model.safetensors`, else `pytorch_model.bin`, in `dir`.
pub(crate) fn checkpoint_file(dir: &Path) -> Result<std::path::PathBuf, EncoderError> {
    for name in ["model.safetensors", "pytorch_model.bin"] {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(EncoderError::Checkpoint {
        path: dir.to_path_buf(),
        reason: "no model.safetensors or pytorch_model.bin in this folder".into(),
        source: None,
    })
}

impl SpeechEncoder {
    /// Load a Hugging Face folder: `config.json` + `model.safetensors` or `pytorch_model.bin`
    /// (+ optional `preprocessor_config.json`).
    pub fn load(dir: &Path, family: Family, device: &Device) -> Result<Self, EncoderError> {
        if !dir.is_dir() {
            return Err(EncoderError::Config { path: dir.to_path_buf(), reason: "not a folder".into(), source: None });
        }
        let cfg_path = dir.join("config.json");
        let config: SpeechConfig = read_json(&cfg_path)?;
        config.validate(&cfg_path)?;
        if let Some(mt) = &config.model_type {
            let want = match family {
                Family::Wav2Vec2 => "wav2vec2",
                Family::Hubert => "hubert",
                Family::WavLm => "wavlm",
            };
            if mt != want {
                return Err(EncoderError::Config {
                    path: cfg_path,
                    reason: format!("model_type {mt:?} but asked for {want}"),
                    source: None,
                });
            }
        }
        let pre = dir.join("preprocessor_config.json");
        let normalize = if pre.is_file() { read_json::<Preprocessor>(&pre)?.do_normalize } else { false };
        let mut ck = Checkpoint::read(&checkpoint_file(dir)?)?;
        ck.strip_prefix_before("feature_extractor.conv_layers.0.conv.weight", family.name())?;
        ck.fold_weight_norm()?;
        let mut model = SpeechModel::init(&config, family, device);
        ck.apply_to(&mut model)?;
        Ok(Self { family, config, model, normalize, device: device.clone() })
    }

    pub fn num_layers(&self) -> usize {
        self.config.num_hidden_layers
    }

    /// Hidden states `0..=max_layer` for one mono 16 kHz waveform, each `[T, hidden]`, and
    /// `last_hidden_state` when `max_layer` is the last layer (see the module docs).
    pub fn hidden_states(&self, samples: &[f32], max_layer: usize) -> (Vec<Tensor<2>>, Option<Tensor<2>>) {
        let x = if self.normalize { normalize(samples) } else { samples.to_vec() };
        self.hidden_states_prepared(&x, max_layer, None)
    }

    /// [`Self::hidden_states`] of samples already normalised (when the model asks for it),
    /// with the group norm's statistics optionally given (see [`SpeechModel::group_stats`]).
    pub fn hidden_states_prepared(&self, x: &[f32], max_layer: usize, stats: Option<&GroupStats>) -> (Vec<Tensor<2>>, Option<Tensor<2>>) {
        let n = x.len();
        let x = x.to_vec();
        let wav = Tensor::<2>::from_data(TensorData::new(x, [1, n]), &self.device);
        let (hs, last) = self.model.forward_hidden(wav, max_layer, stats);
        (hs.into_iter().map(|h| h.squeeze_dim(0)).collect(), last.map(|h| h.squeeze_dim(0)))
    }

    /// One selected output `[T, hidden]`: hidden state `layer`, or `last_hidden_state` for `None`.
    pub fn layer_output(&self, samples: &[f32], layer: Option<usize>) -> Tensor<2> {
        let x = if self.normalize { normalize(samples) } else { samples.to_vec() };
        self.layer_output_prepared(&x, layer, None)
    }

    /// [`Self::layer_output`] of samples already normalised (when the model asks for it).
    pub fn layer_output_prepared(&self, x: &[f32], layer: Option<usize>, stats: Option<&GroupStats>) -> Tensor<2> {
        match layer {
            Some(l) => self.hidden_states_prepared(x, l, stats).0.pop().expect("at least one hidden state"),
            None => self.hidden_states_prepared(x, self.num_layers(), stats).1.expect("last layer requested"),
        }
    }

    /// Write this encoder (e.g. after fine-tuning) as a folder that [`Self::load`] reads back
    /// bit for bit: `config.json` (the keys of [`SpeechConfig`], `model_type` = the family),
    /// `preprocessor_config.json` (`do_normalize`) and `model.safetensors` (f32, the
    /// checkpoint's tensor names through burn-store's `BurnToPyTorchAdapter`; the positional
    /// conv is stored as its folded plain `weight`, not as a weight-norm pair). Each file is
    /// written atomically; the weights go last.
    pub fn save(&self, dir: &Path) -> Result<(), EncoderError> {
        use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};
        let ck_path = dir.join("model.safetensors");
        let ck_err =
            |reason: &str, e: crate::BoxError| EncoderError::Checkpoint { path: ck_path.clone(), reason: reason.into(), source: Some(e) };
        let mut store = SafetensorsStore::from_bytes(None).with_to_adapter(BurnToPyTorchAdapter).skip_enum_variants(true);
        self.model.valid().save_into(&mut store).map_err(|e| ck_err("cannot serialise the weights", e.into()))?;
        let weights = store.get_bytes().map_err(|e| ck_err("cannot serialise the weights", e.into()))?;
        // Re-serialised in name order so that equal weights give equal files (the store's
        // header order is not fixed).
        let weights = {
            let st = safetensors::SafeTensors::deserialize(&weights).map_err(|e| ck_err("cannot re-read the weights", e.into()))?;
            let mut views = st.tensors();
            views.sort_by(|a, b| a.0.cmp(&b.0));
            safetensors::serialize(views, &None).map_err(|e| ck_err("cannot serialise the weights", e.into()))?
        };
        let mut config = self.config.clone();
        config.model_type = Some(self.family.name().to_string());
        let pre = serde_json::json!({
            "do_normalize": self.normalize,
            "feature_extractor_type": "Wav2Vec2FeatureExtractor",
            "feature_size": 1,
            "padding_value": 0.0,
            "return_attention_mask": false,
            "sampling_rate": crate::whisper::SAMPLE_RATE,
        });
        let write = |name: &str, bytes: &[u8]| {
            let p = dir.join(name);
            unigesture_io::write_atomic(&p, bytes).map_err(|e| EncoderError::Checkpoint {
                path: p.clone(),
                reason: "cannot write".into(),
                source: Some(e.into()),
            })
        };
        write("config.json", &serde_json::to_vec_pretty(&config).expect("config serialises"))?;
        write("preprocessor_config.json", &serde_json::to_vec_pretty(&pre).expect("json"))?;
        write("model.safetensors", &weights)
    }
}

/// `(x − mean) / √(var + 1e-7)` (Wav2Vec2FeatureExtractor's zero-mean unit-variance).
pub fn normalize(x: &[f32]) -> Vec<f32> {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    let s = (var + 1e-7).sqrt();
    x.iter().map(|&v| ((v as f64 - mean) / s) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_match_reference_formula() {
        // Values from transformers' WavLMAttention._relative_positions_bucket with 320 / 800.
        assert_eq!(relative_bucket(0, 320, 800), 0);
        assert_eq!(relative_bucket(-1, 320, 800), 1);
        assert_eq!(relative_bucket(1, 320, 800), 161);
        assert_eq!(relative_bucket(-79, 320, 800), 79);
        assert_eq!(relative_bucket(-80, 320, 800), 80);
        assert_eq!(relative_bucket(5000, 320, 800), 319);
        assert_eq!(relative_bucket(-5000, 320, 800), 159);
        assert_eq!(relative_bucket(100, 320, 800), 247);
        assert_eq!(relative_bucket(-300, 320, 800), 125);
    }
}
