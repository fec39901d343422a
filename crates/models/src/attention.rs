//! Attention blocks of the body denoiser (SPEC §6, paper §2.2.1).
//!
//! * [`rotary`]: rotary position embedding in the half-split convention of the reference code
//!   (`local_attention.rotary`): for head dim `e`, frequencies `f_k = 10000^(-2k/e)`,
//!   `k < e/2`, angle `θ = p·f_k` for position `p`, and
//!   `rot(x) = x ⊙ cos θ + rotate_half(x) ⊙ sin θ` with `rotate_half([x1, x2]) = [−x2, x1]`
//!   (halves, not interleaved pairs).
//! * [`CrossLocalAttention`]: the reference's cross-local attention — no projections,
//!   `q = k = v = rot(x)` per head, causal windows of `W` frames where every window also sees
//!   the previous one: query frame `i` attends key frame `j` iff `j ≤ i` and
//!   `j ≥ (⌊i/W⌋ − 1)·W`. Scores are `q·k / √e`, softmax, dropout on the weights.
//!   This is the rule of lucidrains' `LocalAttention(causal, look_backward=1, look_forward=0,
//!   exact_windowsize=False)`; it is written as one dense masked product because at `T = 144`
//!   the `T×T` score matrix is smaller than the bookkeeping of bucketed windows, and it is
//!   exact for any `T` (the reference pads `T` up to a multiple of `W`; padded frames lie after
//!   every real frame, so causality already hides them).
//! * [`GlobalLayer`]: one layer of the global attention, post-norm like PyTorch's
//!   `nn.TransformerEncoderLayer` (the reference): `h = LN(x + Drop(Attn(x)))`,
//!   `y = LN(h + Drop(W2 Drop(GELU(W1 h))))`. Two attention kinds:
//!   - `Rotary` (reference, ablation "- long-term attention"): vanilla multi-head attention with
//!     biased projections; positions enter once, as rotary applied to the layer-stack input.
//!   - `TransformerXl` (paper): relative positional attention of Dai et al. 2019, eq. in §3.3:
//!     `A_ij = (q_i + u)·k_j + (q_i + v)·W_R R_{i−j}` scaled by `1/√e`, with `R` the
//!     sinusoidal encoding of the signed distance, `u`, `v` learned per head, and keys/values
//!     over `[memory ; current segment]` (memory = cached, stop-gradient hidden states of the
//!     previous segment). The attention is bidirectional inside the segment (a denoiser sees its
//!     whole window), so distances run from `−(Q−1)` to `K−1`; the `(q+v)·R` term is computed
//!     for all distances and rearranged with the "relative shift" reshape (see [`rel_shift`]).

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::TensorData;

/// `(cos, sin)` tables `[1, 1, len, dim]` of the rotary embedding for positions
/// `offset .. offset + len` (half-split layout: both halves carry the same angles).
pub fn rotary_tables(len: usize, offset: usize, dim: usize, device: &Device) -> (Tensor<4>, Tensor<4>) {
    let half = dim / 2;
    let mut c = Vec::with_capacity(len * dim);
    let mut s = Vec::with_capacity(len * dim);
    for p in 0..len {
        let pos = (p + offset) as f64;
        let mut row_c = Vec::with_capacity(dim);
        let mut row_s = Vec::with_capacity(dim);
        for k in 0..half {
            let f = 10000f64.powf(-(2.0 * k as f64) / dim as f64);
            row_c.push((pos * f).cos() as f32);
            row_s.push((pos * f).sin() as f32);
        }
        c.extend_from_slice(&row_c);
        c.extend_from_slice(&row_c);
        s.extend_from_slice(&row_s);
        s.extend_from_slice(&row_s);
    }
    let cos = Tensor::<4>::from_data(TensorData::new(c, [1, 1, len, dim]), device);
    let sin = Tensor::<4>::from_data(TensorData::new(s, [1, 1, len, dim]), device);
    (cos, sin)
}

/// Applies the rotary embedding to `x: [B, H, T, e]` with tables from [`rotary_tables`].
pub fn rotary(x: Tensor<4>, cos: &Tensor<4>, sin: &Tensor<4>) -> Tensor<4> {
    let [_, _, _, e] = x.dims();
    let half = e / 2;
    let x1 = x.clone().slice_dim(3, 0..half);
    let x2 = x.clone().slice_dim(3, half..e);
    let rotated = Tensor::cat(vec![x2.neg(), x1], 3);
    x * cos.clone() + rotated * sin.clone()
}

/// Splits `[B, T, H·e]` into heads `[B, H, T, e]`.
pub fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [b, t, c] = x.dims();
    x.reshape([b, t, heads, c / heads]).swap_dims(1, 2)
}

/// Merges heads `[B, H, T, e]` back into `[B, T, H·e]`.
pub fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, t, e] = x.dims();
    x.swap_dims(1, 2).reshape([b, t, h * e])
}

/// Additive mask `[1, 1, T, T]` of the causal look-back-one window rule (0 = visible,
/// −1e9 = hidden).
pub fn local_window_bias(t: usize, window: usize, device: &Device) -> Tensor<4> {
    let mut v = vec![0f32; t * t];
    for i in 0..t {
        let lo = ((i / window) as isize - 1).max(0) as usize * window;
        for j in 0..t {
            if j > i || j < lo {
                v[i * t + j] = -1.0e9;
            }
        }
    }
    Tensor::<4>::from_data(TensorData::new(v, [1, 1, t, t]), device)
}

/// `softmax(q·kᵀ·scale + bias)·v` over `[B, H, ·, e]`. On an autodiff device (training) it is
/// written out so that dropout can act on the weights; elsewhere (inference, where dropout is
/// the identity) it calls burn's fused attention kernel, which computes the same expression.
pub fn attend(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, bias: Option<Tensor<4>>, scale: f64, dropout: &Dropout) -> Tensor<4> {
    let [b, h, tq, _] = q.dims();
    let tk = k.dims()[2];
    if !q.device().is_autodiff() {
        let options = AttentionModuleOptions { scale: Some(scale), softcap: None, is_causal: false };
        let bias = bias.map(|x| x.expand([b, h, tq, tk]));
        return attention(q, k, v, None, bias, options);
    }
    let mut scores = q.matmul(k.swap_dims(2, 3)).mul_scalar(scale);
    if let Some(bias) = bias {
        scores = scores + bias;
    }
    dropout.forward(softmax(scores, 3)).matmul(v)
}

/// Cross-local attention (reference: q = k = v = rotary(x), no projections).
#[derive(Module, Debug)]
pub struct CrossLocalAttention {
    pub dropout: Dropout,
    pub heads: usize,
    pub window: usize,
}

impl CrossLocalAttention {
    pub fn new(heads: usize, window: usize, dropout: f64) -> Self {
        Self { dropout: DropoutConfig::new(dropout).init(), heads, window }
    }

    /// `x: [B, T, H·e] -> [B, T, H·e]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, t, c] = x.dims();
        let device = x.device();
        let e = c / self.heads;
        let (cos, sin) = rotary_tables(t, 0, e, &device);
        let xr = rotary(split_heads(x, self.heads), &cos, &sin);
        let bias = local_window_bias(t, self.window, &device);
        merge_heads(attend(xr.clone(), xr.clone(), xr, Some(bias), 1.0 / (e as f64).sqrt(), &self.dropout))
    }
}

/// Which attention a [`GlobalLayer`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerKind {
    Rotary,
    TransformerXl,
}

/// Sinusoidal encodings `[L, d]` of the signed distances `K−1, K−2, …, −Q` (Transformer-XL
/// layout `[sin(d·f) ; cos(d·f)]`, `f_k = 10000^(−2k/d)`), `L = K + Q`.
pub fn relative_encodings(q_len: usize, k_len: usize, d: usize, device: &Device) -> Tensor<2> {
    let l = k_len + q_len;
    let half = d / 2;
    let mut v = Vec::with_capacity(l * d);
    for n in 0..l {
        let dist = k_len as f64 - 1.0 - n as f64;
        for k in 0..half {
            v.push((dist * 10000f64.powf(-(2.0 * k as f64) / d as f64)).sin() as f32);
        }
        for k in 0..half {
            v.push((dist * 10000f64.powf(-(2.0 * k as f64) / d as f64)).cos() as f32);
        }
    }
    Tensor::<2>::from_data(TensorData::new(v, [l, d]), device)
}

/// Relative shift: from `full: [B, H, Q, L]` with `full[i, n] = score(i, distance K−1−n)`,
/// `L = K + Q`, returns `[B, H, Q, K]` with entry `(i, j)` = score of distance `M + i − j`
/// (query `i` sits at absolute position `M + i`, `M = K − Q`, key `j` at `j`).
/// Index algebra: the wanted element is `full[i, Q−1−i+j]`, at flat offset
/// `(Q−1) + i·(L−1) + j`; dropping the first `Q−1` flat elements and viewing rows of `L−1`
/// puts it at `(i, j)`.
pub fn rel_shift(full: Tensor<4>, k_len: usize) -> Tensor<4> {
    let [b, h, q, l] = full.dims();
    debug_assert_eq!(l, k_len + q);
    full.reshape([b, h, q * l])
        .slice_dim(2, (q - 1)..(q - 1 + q * (l - 1)))
        .reshape([b, h, q, l - 1])
        .slice_dim(3, 0..k_len)
}

/// One global-attention layer (post-norm, GELU feed-forward).
#[derive(Module, Debug)]
pub struct GlobalLayer {
    /// Query projection `C -> H·e` (bias only in the rotary/vanilla kind).
    pub q: Linear,
    /// Key and value projection `C -> 2·H·e`.
    pub kv: Linear,
    /// Output projection `H·e -> C`.
    pub o: Linear,
    /// Transformer-XL: projection of the relative encodings `C -> H·e` (no bias).
    pub r: Option<Linear>,
    /// Transformer-XL content bias `u: [H, e]`.
    pub u: Option<Param<Tensor<2>>>,
    /// Transformer-XL position bias `v: [H, e]`.
    pub v: Option<Param<Tensor<2>>>,
    pub norm1: LayerNorm,
    pub ff1: Linear,
    pub ff2: Linear,
    pub norm2: LayerNorm,
    pub dropout: Dropout,
    pub heads: usize,
    pub head_dim: usize,
}

impl GlobalLayer {
    pub fn new(kind: LayerKind, d_model: usize, heads: usize, head_dim: usize, d_ff: usize, dropout: f64, device: &Device) -> Self {
        let inner = heads * head_dim;
        let bias = kind == LayerKind::Rotary;
        let xl = kind == LayerKind::TransformerXl;
        let bias_init = Initializer::Normal { mean: 0.0, std: 0.02 };
        Self {
            q: LinearConfig::new(d_model, inner).with_bias(bias).init(device),
            kv: LinearConfig::new(d_model, 2 * inner).with_bias(bias).init(device),
            o: LinearConfig::new(inner, d_model).with_bias(bias).init(device),
            r: xl.then(|| LinearConfig::new(d_model, inner).with_bias(false).init(device)),
            u: xl.then(|| bias_init.init([heads, head_dim], device)),
            v: xl.then(|| bias_init.init([heads, head_dim], device)),
            norm1: LayerNormConfig::new(d_model).init(device),
            ff1: LinearConfig::new(d_model, d_ff).init(device),
            ff2: LinearConfig::new(d_ff, d_model).init(device),
            norm2: LayerNormConfig::new(d_model).init(device),
            dropout: DropoutConfig::new(dropout).init(),
            heads,
            head_dim,
        }
    }

    /// `x: [B, Q, C]`; `memory: [B, M, C]` (Transformer-XL only, ignored otherwise);
    /// `rel: [Q + M + Q, C]` = [`relative_encodings`]`(Q, M + Q)` (Transformer-XL only).
    pub fn forward(&self, x: Tensor<3>, memory: Option<Tensor<3>>, rel: Option<&Tensor<2>>) -> Tensor<3> {
        let attn = match (&self.r, rel) {
            (Some(r), Some(rel)) => self.xl_attention(x.clone(), memory, r, rel),
            _ => self.vanilla_attention(x.clone()),
        };
        let h = self.norm1.forward(x + self.dropout.forward(attn));
        let ff = self.ff2.forward(self.dropout.forward(gelu(self.ff1.forward(h.clone()))));
        self.norm2.forward(h + self.dropout.forward(ff))
    }

    fn scale(&self) -> f64 {
        1.0 / (self.head_dim as f64).sqrt()
    }

    fn project_kv(&self, x: Tensor<3>) -> (Tensor<4>, Tensor<4>) {
        let inner = self.heads * self.head_dim;
        let kv = self.kv.forward(x);
        let k = kv.clone().slice_dim(2, 0..inner);
        let v = kv.slice_dim(2, inner..2 * inner);
        (split_heads(k, self.heads), split_heads(v, self.heads))
    }

    fn vanilla_attention(&self, x: Tensor<3>) -> Tensor<3> {
        let q = split_heads(self.q.forward(x.clone()), self.heads);
        let (k, v) = self.project_kv(x);
        self.o.forward(merge_heads(attend(q, k, v, None, self.scale(), &self.dropout)))
    }

    fn xl_attention(&self, x: Tensor<3>, memory: Option<Tensor<3>>, r: &Linear, rel: &Tensor<2>) -> Tensor<3> {
        let [_, q_len, _] = x.dims();
        let keys_in = match memory {
            Some(m) => Tensor::cat(vec![m, x.clone()], 1),
            None => x.clone(),
        };
        let [_, k_len, _] = keys_in.dims();
        let q = split_heads(self.q.forward(x), self.heads);
        let (k, v) = self.project_kv(keys_in);
        let [l, _] = rel.dims();
        let [b, h, _, e] = q.dims();
        // W_R R: [L, H·e] -> [H, e, L]
        let rk = r.forward(rel.clone()).reshape([l, h, e]).permute([1, 2, 0]);
        let u = self.u.as_ref().expect("xl layer has u").val().reshape([1, h, 1, e]);
        let vb = self.v.as_ref().expect("xl layer has v").val().reshape([1, h, 1, e]);
        // (q + v)·W_R R for every distance, as one [H] batch of [B·Q, e] x [e, L] products
        // (no broadcast over B), then the relative shift.
        let qv = (q.clone() + vb).swap_dims(0, 1).reshape([h, b * q_len, e]);
        let full = qv.matmul(rk).reshape([h, b, q_len, l]).swap_dims(0, 1);
        let bd = rel_shift(full, k_len).mul_scalar(self.scale());
        self.o.forward(merge_heads(attend(q + u, k, v, Some(bd), self.scale(), &self.dropout)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rel_shift_places_each_distance() {
        // full[i, n] = distance K-1-n encoded as a number; after the shift entry (i, j) must
        // hold M + i - j.
        let device = Device::flex();
        let (q, k) = (3usize, 5usize);
        let l = q + k;
        let mut v = Vec::new();
        for _ in 0..q {
            for n in 0..l {
                v.push(k as f32 - 1.0 - n as f32);
            }
        }
        let full = Tensor::<4>::from_data(TensorData::new(v, [1, 1, q, l]), &device);
        let out: Vec<f32> = rel_shift(full, k).try_into_vec_as::<f32>().unwrap();
        let m = k - q;
        for i in 0..q {
            for j in 0..k {
                assert_eq!(out[i * k + j], (m + i) as f32 - j as f32, "i={i} j={j}");
            }
        }
    }

    #[test]
    fn local_window_rule() {
        let device = Device::flex();
        let b: Vec<f32> = local_window_bias(13, 3, &device).try_into_vec_as::<f32>().unwrap();
        let visible = |i: usize, j: usize| b[i * 13 + j] == 0.0;
        assert!(visible(0, 0) && !visible(0, 1));
        assert!(visible(4, 0) && visible(4, 4) && !visible(4, 5)); // window 1 sees window 0
        assert!(!visible(6, 2) && visible(6, 3) && visible(8, 3)); // window 2 sees 1 but not 0
        assert!(visible(12, 9) && !visible(12, 8));
    }

    #[test]
    fn rotary_keeps_norm_and_is_relative() {
        // Rotations keep norms, and <rot_p(a), rot_q(b)> depends only on p - q.
        let device = Device::flex();
        let a = Tensor::<4>::random([1, 1, 1, 8], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let b = Tensor::<4>::random([1, 1, 1, 8], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let dot = |p: usize, q: usize| -> f32 {
            let (cp, sp) = rotary_tables(1, p, 8, &device);
            let (cq, sq) = rotary_tables(1, q, 8, &device);
            (rotary(a.clone(), &cp, &sp) * rotary(b.clone(), &cq, &sq)).sum().into_scalar()
        };
        assert!((dot(5, 2) - dot(13, 10)).abs() < 1e-4);
        let (c, s) = rotary_tables(1, 7, 8, &device);
        let n0: f32 = a.clone().square().sum().into_scalar();
        let n1: f32 = rotary(a, &c, &s).square().sum().into_scalar();
        assert!((n0 - n1).abs() < 1e-4);
    }
}
