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
//!
//! # Speed (CPU, burn-flex; figures from `cargo bench -p unigesture-train --bench body_denoiser`)
//! The formulas above are computed in forms chosen for burn-flex's costs, each tested against
//! the plain form (`tests` keeps the first formulation of the XL layer as reference):
//! * The scale `1/√e` multiplies the `[Q, e]` factors, not the `[Q, K]` score matrices (a scalar
//!   op on a strided view walks it element by element).
//! * `(q + v)·W_R R` is one `[B, H]` batch of products against `W_R R` broadcast over `B`
//!   (contiguous result, no swap copies). Inference reads the relative shift as a strided
//!   window view ([`rel_shift_view`], no copy); training gathers the `K`-column windows of
//!   `W_R R` once and multiplies per query row ([`rel_scores_gathered`]), whose backward is one
//!   scatter-add instead of zero-filled `[B, H, Q, L]` slice-assigns.
//! * Keys and values are two products with column halves of the `kv` weight ([`linear_view`]),
//!   so head splits are views (parameter layout unchanged).
//! * Inference uses burn's fused attention kernel with the bias broadcast, not expanded. (On the
//!   plain flex device the sampling pipeline runs the CPU engine of [`crate::cpu`] instead of
//!   these layers: same math, tested against the formulations here.)
//! * Training: [`softmax_last`] multiplies by the reciprocal sum; dropout and GELU are
//!   [`crate::cpu::elementwise`]'s (burn's ops, with vectorised kernels on flex).
//! * Sampling: [`GlobalLayer::prepare`] computes `W_R R` and the memory's keys/values once per
//!   chunk; [`GlobalLayer::forward_prepared`] reuses them at every diffusion step.
//! * Sinusoid tables and masks are cached by shape ([`rotary_tables`], [`relative_encodings`],
//!   [`local_window_bias`]).

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::TensorData;

use crate::cpu::elementwise::{dropout, gelu};

/// Epsilon of every layer norm of the global layers (burn's default; the CPU engine reads it
/// too).
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// `(cos, sin)` tables `[1, 1, len, dim]` of the rotary embedding for positions
/// `offset .. offset + len` (half-split layout: both halves carry the same angles).
pub fn rotary_tables(len: usize, offset: usize, dim: usize, device: &Device) -> (Tensor<4>, Tensor<4>) {
    let table = cached_table(TableKey::Rotary { len, offset, dim }, || {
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
        c.extend_from_slice(&s);
        c
    });
    let (c, s) = table.split_at(len * dim);
    let cos = Tensor::<4>::from_data(TensorData::new(c.to_vec(), [1, 1, len, dim]), device);
    let sin = Tensor::<4>::from_data(TensorData::new(s.to_vec(), [1, 1, len, dim]), device);
    (cos, sin)
}

/// What a cached constant table holds (see [`cached_table`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TableKey {
    Rotary { len: usize, offset: usize, dim: usize },
    Relative { q_len: usize, k_len: usize, d: usize },
    LocalBias { t: usize, window: usize },
}

/// The constant tables (sinusoids, masks) depend only on shapes, and a forward needs the same
/// few every call; building them costs ~10⁵ `sin`/`cos`/`pow` each time (~3% of a paper-size
/// forward). This keeps the last 16 built, process-wide.
fn cached_table(key: TableKey, build: impl FnOnce() -> Vec<f32>) -> std::sync::Arc<Vec<f32>> {
    use std::sync::{Arc, Mutex};
    static CACHE: Mutex<Vec<(TableKey, Arc<Vec<f32>>)>> = Mutex::new(Vec::new());
    if let Some(hit) = CACHE.lock().ok().and_then(|c| c.iter().find(|(k, _)| *k == key).map(|(_, v)| v.clone())) {
        return hit;
    }
    let table = Arc::new(build());
    if let Ok(mut c) = CACHE.lock() {
        if c.len() >= 16 {
            c.remove(0);
        }
        c.push((key, table.clone()));
    }
    table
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

/// The keys query frame `i` sees under the causal look-back-one window rule (window `W`):
/// `j ≤ i` and `j ≥ (⌊i/W⌋ − 1)·W`.
pub fn local_window_keys(i: usize, window: usize) -> std::ops::Range<usize> {
    (i / window).saturating_sub(1) * window..i + 1
}

/// Additive mask `[1, 1, T, T]` of the causal look-back-one window rule (0 = visible,
/// −1e9 = hidden).
pub fn local_window_bias(t: usize, window: usize, device: &Device) -> Tensor<4> {
    let v = cached_table(TableKey::LocalBias { t, window }, || {
        let mut v = vec![0f32; t * t];
        for i in 0..t {
            let visible = local_window_keys(i, window);
            for j in 0..t {
                if !visible.contains(&j) {
                    v[i * t + j] = -1.0e9;
                }
            }
        }
        v
    });
    Tensor::<4>::from_data(TensorData::new(v.to_vec(), [1, 1, t, t]), device)
}

/// `softmax(q·kᵀ·scale + bias)·v` over `[B, H, ·, e]`; `bias` may broadcast over its leading
/// two dims (`[1|B, 1|H, Tq, Tk]`, any strides). Where a backward pass is recorded it is
/// written out (dropout acts on the weights; the scale multiplies `q` (`[Tq, e]`) rather than
/// the scores (`[Tq, Tk]`); [`softmax_last`]); elsewhere (inference) it calls burn's fused
/// attention kernel, which computes the same expression and reads a broadcast bias without
/// expanding it.
pub fn attend(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, bias: Option<Tensor<4>>, scale: f64, drop: &Dropout) -> Tensor<4> {
    if !q.device().is_autodiff() {
        let options = AttentionModuleOptions { scale: Some(scale), softcap: None, is_causal: false };
        return attention(q, k, v, None, bias, options);
    }
    let mut scores = q.mul_scalar(scale).matmul(k.swap_dims(2, 3));
    if let Some(bias) = bias {
        scores = scores + bias;
    }
    dropout(drop, softmax_last(scores)).matmul(v)
}

/// Softmax over the last dim as `exp(s − max)·(1/Σ exp(s − max))` (max detached). burn's
/// autodiff decomposes `softmax` into the same terms with a division by the `[…, 1]` sum;
/// multiplying by its reciprocal instead leaves the value unchanged up to rounding and saves
/// two full-size passes of the division's backward (~20% of the softmax's forward + backward).
pub fn softmax_last(scores: Tensor<4>) -> Tensor<4> {
    let max = scores.clone().detach().max_dim(3);
    let e = (scores - max).exp();
    let r = e.clone().sum_dim(3).recip();
    e * r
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
    let v = cached_table(TableKey::Relative { q_len, k_len, d }, || {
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
        v
    });
    Tensor::<2>::from_data(TensorData::new(v.to_vec(), [l, d]), device)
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
    full.reshape([b, h, q * l]).slice_dim(2, (q - 1)..(q - 1 + q * (l - 1))).reshape([b, h, q, l - 1]).slice_dim(3, 0..k_len)
}

/// [`rel_shift`] without a copy, for inference: the same elements, read as `Q` overlapping
/// windows of `K` at stride `L − 1` from flat offset `Q − 1` (burn's `unfold` is a strided
/// view). The consumer (the fused attention kernel) copies its bias once anyway, so the shift
/// costs nothing more. Not for autodiff: burn's `unfold` backward assigns one slice per window.
pub fn rel_shift_view(full: Tensor<4>, k_len: usize) -> Tensor<4> {
    let [b, h, q, l] = full.dims();
    debug_assert_eq!(l, k_len + q);
    let start = q - 1;
    let len = (q - 1) * (l - 1) + k_len;
    full.reshape([b, h, q * l]).slice_dim(2, start..start + len).unfold::<4, _>(2, k_len, l - 1)
}

/// `x·w (+ b)` for `x: [B, T, C]` and a weight that may be a strided view (a column slice):
/// one 2-D product of the `[B·T, C]` rows, which burn's matmul reads in place. (burn's
/// `linear` broadcasts the weight to rank 3 first, and that reshape copies a strided view.)
pub fn linear_view(x: Tensor<3>, w: Tensor<2>, b: Option<Tensor<1>>) -> Tensor<3> {
    let [bs, t, c] = x.dims();
    let n = w.dims()[1];
    let y = x.reshape([bs * t, c]).matmul(w);
    let y = match b {
        Some(b) => y + b.unsqueeze_dim::<2>(0),
        None => y,
    };
    y.reshape([bs, t, n])
}

/// The position scores `bd[b, h, i, j] = qv[b, h, i]·rk[h, :, Q−1−i+j]` (what
/// [`rel_shift`] extracts from `qv·rk`), for training: no `[B, H, Q, L]` product and no shift.
/// The `Q` windows of `K` columns of `rk: [1, H, e, L]` are gathered once (`[H, Q, e, K]`,
/// independent of the batch), and one `[H, Q]` batch of `[B, e] × [e, K]` products gives the
/// scores as a `[B, H, Q, K]` view. The gather's backward is one scatter-add into `rk`'s
/// gradient, where the shift's backward was two zero-fills and slice-assigns of `[B, H, Q, L]`
/// (forward + backward ~1.6× faster at batch 32).
pub fn rel_scores_gathered(qv: Tensor<4>, rk: Tensor<4>, k_len: usize) -> Tensor<4> {
    let [_, h, q, e] = qv.dims();
    let [_, _, _, l] = rk.dims();
    debug_assert_eq!(l, k_len + q);
    let idx: Vec<i64> = (0..q).flat_map(|i| (0..k_len).map(move |j| (q - 1 - i + j) as i64)).collect();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [q * k_len]), &qv.device());
    let win = rk.reshape([h * e, l]).select(1, idx).reshape([h, e, q, k_len]).permute([0, 2, 1, 3]);
    qv.permute([1, 2, 0, 3]).matmul(win).permute([2, 0, 1, 3])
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
            norm1: LayerNormConfig::new(d_model).with_epsilon(LAYER_NORM_EPS).init(device),
            ff1: LinearConfig::new(d_model, d_ff).init(device),
            ff2: LinearConfig::new(d_ff, d_model).init(device),
            norm2: LayerNormConfig::new(d_model).with_epsilon(LAYER_NORM_EPS).init(device),
            dropout: DropoutConfig::new(dropout).init(),
            heads,
            head_dim,
        }
    }

    /// `x: [B, Q, C]`; `memory: [B, M, C]` (Transformer-XL only, ignored otherwise);
    /// `rel: [Q + M + Q, C]` = [`relative_encodings`]`(Q, M + Q)` (Transformer-XL only).
    pub fn forward(&self, x: Tensor<3>, memory: Option<Tensor<3>>, rel: Option<&Tensor<2>>) -> Tensor<3> {
        let rel = rel.filter(|_| self.r.is_some());
        let attn = match rel {
            Some(rel) => {
                let k_len = x.dims()[1] + memory.as_ref().map(|m| m.dims()[1]).unwrap_or(0);
                let rk = self.project_rel(rel);
                self.xl_attention(x.clone(), XlKeys::Raw(memory), &rk, k_len)
            }
            None => self.vanilla_attention(x.clone()),
        };
        self.finish(x, attn)
    }

    /// What a Transformer-XL layer computes from its memory and the relative encodings alone,
    /// for reuse across the diffusion steps of one sampling run (see [`LayerCache`]). `None`
    /// for the rotary kind.
    pub fn prepare(&self, memory: Option<Tensor<3>>, rel: &Tensor<2>) -> Option<LayerCache> {
        self.r.as_ref()?;
        let mem_len = memory.as_ref().map(|m| m.dims()[1]).unwrap_or(0);
        let memory_kv = memory.map(|m| self.project_kv(m));
        Some(LayerCache { rk: self.project_rel(rel), memory_kv, mem_len })
    }

    /// [`Self::forward`] with the memory's keys/values and `W_R R` from [`Self::prepare`]
    /// (same `memory` and `rel`): equal to `forward(x, memory, Some(rel))` up to rounding.
    pub fn forward_prepared(&self, x: Tensor<3>, cache: &LayerCache) -> Tensor<3> {
        let k_len = x.dims()[1] + cache.mem_len;
        let attn = self.xl_attention(x.clone(), XlKeys::Cached(cache.memory_kv.as_ref()), &cache.rk, k_len);
        self.finish(x, attn)
    }

    /// Residual, norm and feed-forward after the attention.
    fn finish(&self, x: Tensor<3>, attn: Tensor<3>) -> Tensor<3> {
        let h = self.norm1.forward(x + dropout(&self.dropout, attn));
        let ff = self.ff2.forward(dropout(&self.dropout, gelu(self.ff1.forward(h.clone()))));
        self.norm2.forward(h + dropout(&self.dropout, ff))
    }

    /// `W_R R: [L, C] -> [1, H, e, L]` (a view of the product; matmuls broadcast it over B).
    fn project_rel(&self, rel: &Tensor<2>) -> Tensor<4> {
        let r = self.r.as_ref().expect("xl layer has r");
        let [l, _] = rel.dims();
        r.forward(rel.clone()).reshape([1, l, self.heads, self.head_dim]).permute([0, 2, 3, 1])
    }

    fn scale(&self) -> f64 {
        1.0 / (self.head_dim as f64).sqrt()
    }

    /// Keys and values as two products with the column halves of the `kv` weight (strided
    /// views, which burn's matmul reads in place): the outputs are contiguous, so the head split
    /// is a view, where slicing one `[B, K, 2·H·e]` product would make each head split a copy.
    fn project_kv(&self, x: Tensor<3>) -> (Tensor<4>, Tensor<4>) {
        let inner = self.heads * self.head_dim;
        let w = self.kv.weight.val();
        let b = self.kv.bias.as_ref().map(|b| b.val());
        let k = linear_view(x.clone(), w.clone().slice_dim(1, 0..inner), b.clone().map(|b| b.slice_dim(0, 0..inner)));
        let v = linear_view(x, w.slice_dim(1, inner..2 * inner), b.map(|b| b.slice_dim(0, inner..2 * inner)));
        (split_heads(k, self.heads), split_heads(v, self.heads))
    }

    fn vanilla_attention(&self, x: Tensor<3>) -> Tensor<3> {
        let q = split_heads(self.q.forward(x.clone()), self.heads);
        let (k, v) = self.project_kv(x);
        self.o.forward(merge_heads(attend(q, k, v, None, self.scale(), &self.dropout)))
    }

    fn xl_attention(&self, x: Tensor<3>, keys: XlKeys<'_>, rk: &Tensor<4>, k_len: usize) -> Tensor<3> {
        let (k, v) = match keys {
            XlKeys::Raw(Some(m)) => self.project_kv(Tensor::cat(vec![m, x.clone()], 1)),
            XlKeys::Raw(None) | XlKeys::Cached(None) => self.project_kv(x.clone()),
            XlKeys::Cached(Some((mk, mv))) => {
                let (k, v) = self.project_kv(x.clone());
                (Tensor::cat(vec![mk.clone(), k], 2), Tensor::cat(vec![mv.clone(), v], 2))
            }
        };
        let q = split_heads(self.q.forward(x), self.heads);
        let [_, h, _, e] = q.dims();
        let scale = self.scale();
        let u = self.u.as_ref().expect("xl layer has u").val().reshape([1, h, 1, e]);
        let vb = self.v.as_ref().expect("xl layer has v").val().reshape([1, h, 1, e]);
        // (q + v)·W_R R / √e for every distance: scaling the [Q, e] factor, not the [Q, L]
        // product; one [B, H] batch of [Q, e] x [e, L] products with a contiguous result,
        // which the relative shift reads.
        let qv = (q.clone() + vb).mul_scalar(scale);
        let bd = if qv.device().is_autodiff() {
            rel_scores_gathered(qv, rk.clone(), k_len)
        } else {
            rel_shift_view(qv.matmul(rk.clone()), k_len)
        };
        self.o.forward(merge_heads(attend(q + u, k, v, Some(bd), scale, &self.dropout)))
    }
}

/// Keys/values source of one Transformer-XL attention call.
#[allow(clippy::large_enum_variant)] // one short-lived value per call
enum XlKeys<'a> {
    /// Memory hidden states `[B, M, C]` (or none), projected with the segment.
    Raw(Option<Tensor<3>>),
    /// The memory's keys and values `[B, H, M, e]`, already projected (or no memory).
    Cached(Option<&'a (Tensor<4>, Tensor<4>)>),
}

/// Step-invariant part of one Transformer-XL layer for a fixed memory and segment length:
/// `W_R R` (`rk: [1, H, e, L]`) and the memory's keys and values (`[B, H, M, e]`). Built by
/// [`GlobalLayer::prepare`]; valid only for the memory and `rel` it was built from.
#[derive(Clone, Debug)]
pub struct LayerCache {
    pub rk: Tensor<4>,
    pub memory_kv: Option<(Tensor<4>, Tensor<4>)>,
    /// Memory frames the cache was built for.
    pub mem_len: usize,
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::tensor::activation::softmax;
    use burn::tensor::Distribution;

    fn max_abs_diff<const D: usize>(a: &Tensor<D>, b: &Tensor<D>) -> f32 {
        (a.clone() - b.clone()).abs().max().into_scalar()
    }

    /// The Transformer-XL attention in its first, plain formulation, kept as the reference of the
    /// faster formulation: one `kv` product sliced, `(q + v)·W_R R` as an `[H, B·Q, e]` batch,
    /// the copying relative shift, the scale applied to the score matrices, and the written-out
    /// softmax product.
    pub(crate) fn reference_xl_layer(layer: &GlobalLayer, x: Tensor<3>, memory: Option<Tensor<3>>, rel: &Tensor<2>) -> Tensor<3> {
        let [_, q_len, _] = x.dims();
        let keys_in = match memory {
            Some(m) => Tensor::cat(vec![m, x.clone()], 1),
            None => x.clone(),
        };
        let [_, k_len, _] = keys_in.dims();
        let inner = layer.heads * layer.head_dim;
        let q = split_heads(layer.q.forward(x.clone()), layer.heads);
        let kv = layer.kv.forward(keys_in);
        let k = split_heads(kv.clone().slice_dim(2, 0..inner), layer.heads);
        let v = split_heads(kv.slice_dim(2, inner..2 * inner), layer.heads);
        let [l, _] = rel.dims();
        let [b, h, _, e] = q.dims();
        let scale = 1.0 / (e as f64).sqrt();
        let rk = layer.r.as_ref().unwrap().forward(rel.clone()).reshape([l, h, e]).permute([1, 2, 0]);
        let u = layer.u.as_ref().unwrap().val().reshape([1, h, 1, e]);
        let vb = layer.v.as_ref().unwrap().val().reshape([1, h, 1, e]);
        let qv = (q.clone() + vb).swap_dims(0, 1).reshape([h, b * q_len, e]);
        let full = qv.matmul(rk).reshape([h, b, q_len, l]).swap_dims(0, 1);
        let bd = rel_shift(full, k_len).mul_scalar(scale);
        let scores = (q + u).matmul(k.swap_dims(2, 3)).mul_scalar(scale) + bd;
        let attn = layer.o.forward(merge_heads(layer.dropout.forward(softmax(scores, 3)).matmul(v)));
        let hh = layer.norm1.forward(x + layer.dropout.forward(attn));
        let ff = layer.ff2.forward(layer.dropout.forward(gelu(layer.ff1.forward(hh.clone()))));
        layer.norm2.forward(hh + layer.dropout.forward(ff))
    }

    /// `layer` with random layer-norm scales and shifts (their init, 1 and 0, would hide a
    /// mistake in how a path applies them).
    pub(crate) fn with_random_norms(mut layer: GlobalLayer, device: &Device) -> GlobalLayer {
        let n = Distribution::Normal(0.0, 1.0);
        for norm in [&mut layer.norm1, &mut layer.norm2] {
            let [d] = norm.gamma.dims();
            norm.gamma = Param::from_tensor(Tensor::<1>::random([d], Distribution::Uniform(0.5, 1.5), device));
            norm.beta = Some(Param::from_tensor(Tensor::<1>::random([d], n, device)));
        }
        layer
    }

    /// The XL layer (plain device, autodiff device, and the prepared path of sampling) equals
    /// the reference formulation, with and without memory, at batch 1 and 2.
    #[test]
    fn xl_layer_matches_reference_formulation() {
        let plain = Device::flex();
        let ad = Device::flex().autodiff();
        let n = Distribution::Normal(0.0, 1.0);
        let (c, heads, e) = (40usize, 5usize, 8usize);
        let layer = with_random_norms(GlobalLayer::new(LayerKind::TransformerXl, c, heads, e, 72, 0.0, &plain), &plain);
        for q_len in [13usize, 37] {
            for b in [1usize, 2] {
                for m_len in [0usize, 7] {
                    let x = Tensor::<3>::random([b, q_len, c], n, &plain);
                    let mem = (m_len > 0).then(|| Tensor::<3>::random([b, m_len, c], n, &plain));
                    let rel = relative_encodings(q_len, m_len + q_len, c, &plain);
                    let want = reference_xl_layer(&layer, x.clone(), mem.clone(), &rel);
                    let got = layer.forward(x.clone(), mem.clone(), Some(&rel));
                    let at = format!("q={q_len} b={b} m={m_len}");
                    assert!(max_abs_diff(&want, &got) < 1e-5, "inference {at}: {}", max_abs_diff(&want, &got));
                    let cache = layer.prepare(mem.clone(), &rel).unwrap();
                    assert_eq!(cache.mem_len, m_len);
                    let prepared = layer.forward_prepared(x.clone(), &cache);
                    assert!(max_abs_diff(&want, &prepared) < 1e-5, "prepared {at}");
                    let lad = layer.clone().fork(&ad);
                    let got_ad = lad
                        .forward(x.clone().to_device(&ad), mem.clone().map(|m| m.to_device(&ad)), Some(&rel.clone().to_device(&ad)))
                        .to_device(&plain);
                    assert!(max_abs_diff(&want, &got_ad) < 1e-5, "autodiff {at}: {}", max_abs_diff(&want, &got_ad));
                }
            }
        }
    }

    /// The gathered position scores (training) equal the shifted product, values and
    /// gradients (of `qv` and `rk`).
    #[test]
    fn rel_scores_gathered_equals_shifted_product() {
        let ad = Device::flex().autodiff();
        let (b, h, q, k, e) = (2usize, 3usize, 5usize, 9usize, 4usize);
        let n = Distribution::Normal(0.0, 1.0);
        let qv = Tensor::<4>::random([b, h, q, e], n, &ad).require_grad();
        let rk = Tensor::<4>::random([1, h, e, q + k], n, &ad).require_grad();
        let w = Tensor::<4>::random([b, h, q, k], n, &ad);
        let a = rel_shift(qv.clone().matmul(rk.clone()), k);
        let g = rel_scores_gathered(qv.clone(), rk.clone(), k);
        assert!(max_abs_diff(&a.clone().inner(), &g.clone().inner()) < 1e-5);
        let ga = (a * w.clone()).sum().backward();
        let gg = (g * w).sum().backward();
        assert!(max_abs_diff(&qv.grad(&ga).unwrap(), &qv.grad(&gg).unwrap()) < 1e-5);
        assert!(max_abs_diff(&rk.grad(&ga).unwrap(), &rk.grad(&gg).unwrap()) < 1e-5);
    }

    #[test]
    fn softmax_last_equals_softmax() {
        let ad = Device::flex().autodiff();
        let s = Tensor::<4>::random([2, 3, 4, 7], Distribution::Normal(0.0, 3.0), &ad).require_grad();
        let w = Tensor::<4>::random([2, 3, 4, 7], Distribution::Normal(0.0, 1.0), &ad);
        let a = softmax(s.clone(), 3);
        let b = softmax_last(s.clone());
        assert!(max_abs_diff(&a.clone().inner(), &b.clone().inner()) < 1e-6);
        let ga = (a * w.clone()).sum().backward();
        let gb = (b * w).sum().backward();
        assert!(max_abs_diff(&s.grad(&ga).unwrap(), &s.grad(&gb).unwrap()) < 1e-6);
    }

    #[test]
    fn rel_shift_view_equals_rel_shift() {
        let device = Device::flex();
        let (b, h, q, k) = (2usize, 3usize, 5usize, 9usize);
        let full = Tensor::<4>::random([b, h, q, q + k], Distribution::Normal(0.0, 1.0), &device);
        let a = rel_shift(full.clone(), k);
        let v = rel_shift_view(full, k);
        assert_eq!(a.dims(), v.dims());
        assert_eq!(max_abs_diff(&a, &v), 0.0);
    }

    #[test]
    fn linear_view_equals_linear_on_a_weight_slice() {
        let device = Device::flex();
        let lin = LinearConfig::new(6, 10).init(&device);
        let x = Tensor::<3>::random([2, 4, 6], Distribution::Normal(0.0, 1.0), &device);
        let full = lin.forward(x.clone());
        let w = lin.weight.val().slice_dim(1, 3..7);
        let got = linear_view(x, w, lin.bias.as_ref().map(|b| b.val().slice_dim(0, 3..7)));
        assert!(max_abs_diff(&full.slice_dim(2, 3..7), &got) < 1e-6);
    }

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
