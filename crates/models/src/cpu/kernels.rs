//! The CPU engine's kernels (module docs of [`super`]): burn-flex tensors' `f32` storage read
//! in place, `gemm` row blocks, fused element loops. Every function returns `None` when a
//! tensor is not an `f32` tensor of the plain flex backend, and its caller then uses burn's ops.

use std::cell::RefCell;

use burn::backend::Flex;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::{DType, TensorData};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::attention::{local_window_keys, GlobalLayer, LAYER_NORM_EPS};

/// A contiguous `f32` flex tensor whose storage is read in place.
pub(crate) struct HostF32 {
    t: FlexTensor,
}

impl HostF32 {
    /// `None` unless `t` is an `f32` tensor of the (non-autodiff) flex backend. A strided view
    /// is made contiguous (one copy).
    pub fn of<const D: usize>(t: Tensor<D>) -> Option<Self> {
        let t = t.try_into_primitive::<Flex>().ok()?;
        if t.dtype() != DType::F32 {
            return None;
        }
        let t = if t.layout().is_contiguous() { t } else { t.to_contiguous() };
        Some(Self { t })
    }

    pub fn slice(&self) -> &[f32] {
        let start = self.t.layout().start_offset();
        let n = self.t.layout().num_elements();
        &self.t.storage::<f32>()[start..start + n]
    }

    fn dims(&self) -> &[usize] {
        self.t.layout().shape()
    }
}

/// A [`Linear`]'s weight `[in, out]` and bias, read in place.
struct HostLinear {
    w: HostF32,
    b: Option<HostF32>,
}

impl HostLinear {
    fn of(l: &Linear) -> Option<Self> {
        Some(Self { w: HostF32::of(l.weight.val())?, b: optional(&l.bias)? })
    }

    /// `(in, out)`.
    fn dims(&self) -> (usize, usize) {
        (self.w.dims()[0], self.w.dims()[1])
    }

    fn bias(&self) -> Option<&[f32]> {
        self.b.as_ref().map(|b| b.slice())
    }

    /// The product `out = a W + b` as a job of [`par_matmuls`] (`a`: rows of `in` columns).
    fn job<'a>(&'a self, a: &'a [f32], out: &'a mut [f32]) -> MatJob<'a> {
        let (k, n) = self.dims();
        MatJob { a, k, b: self.w.slice(), bias: self.bias(), n, out }
    }

    /// `out = a W + b` on this thread.
    fn rows(&self, a: &[f32], out: &mut [f32]) {
        let (k, n) = self.dims();
        gemm_rows(a, k, self.w.slice(), n, out);
        if let Some(b) = self.bias() {
            add_rows(out, b);
        }
    }
}

/// A [`burn::nn::LayerNorm`]'s `(γ, β)`, read in place.
struct HostNorm {
    gamma: HostF32,
    beta: Option<HostF32>,
}

impl HostNorm {
    fn of(n: &burn::nn::LayerNorm) -> Option<Self> {
        Some(Self { gamma: HostF32::of(n.gamma.val())?, beta: optional(&n.beta)? })
    }

    /// Row by row (`c` columns): `y ← LN(y + residual (+ bias))`.
    fn add_norm(&self, y: &mut [f32], residual: &[f32], bias: Option<&[f32]>, c: usize) {
        add_norm_chunk(y, residual, bias, self.gamma.slice(), self.beta.as_ref().map(|b| b.slice()), c);
    }
}

/// An optional parameter read in place: `Some(None)` when absent, `None` when present but not
/// readable on the host.
fn optional(p: &Option<burn::module::Param<Tensor<1>>>) -> Option<Option<HostF32>> {
    match p {
        Some(p) => Some(Some(HostF32::of(p.val())?)),
        None => Some(None),
    }
}

/// The weights of one [`GlobalLayer`] (either kind), borrowed from its parameters.
pub(crate) struct HostLayer {
    heads: usize,
    head_dim: usize,
    q: HostLinear,
    kv: HostLinear,
    o: HostLinear,
    /// Transformer-XL: `W_R` (no bias), `u`, `v`; `None` for the rotary (vanilla attention) kind.
    xl: Option<(HostLinear, HostF32, HostF32)>,
    ln1: HostNorm,
    ff1: HostLinear,
    ff2: HostLinear,
    ln2: HostNorm,
}

/// What `HostLayer::prepare` computes once per sampling chunk: `W_R R` (`[L, C]`) and the
/// memory's keys/values (`[B, M, 2C]`, keys in the first `C` columns).
#[derive(Clone, Debug)]
pub struct HostLayerCache {
    rk: Vec<f32>,
    rel_len: usize,
    memory_kv: Vec<f32>,
    batch: usize,
    mem_len: usize,
}

impl HostLayerCache {
    /// What the attention sees of this cache.
    fn context(&self) -> Context<'_> {
        Context { memory_kv: &self.memory_kv, mem_len: self.mem_len, rk: Some((&self.rk, self.rel_len)) }
    }

    /// Whether this cache fits a segment of `batch` × `q_len` frames.
    fn fits(&self, batch: usize, q_len: usize) -> bool {
        (self.mem_len == 0 || self.batch == batch) && self.rel_len == self.mem_len + 2 * q_len
    }
}

/// What the attention of one call sees besides the segment's own queries, keys and values.
struct Context<'a> {
    /// Memory keys/values `[B, M, 2C]` (empty when `M = 0`).
    memory_kv: &'a [f32],
    mem_len: usize,
    /// Transformer-XL: `W_R R` `[L, C]` and `L`.
    rk: Option<(&'a [f32], usize)>,
}

impl HostLayer {
    /// `None` off the flex backend (or for a layer whose parts do not fit together).
    pub fn new(layer: &GlobalLayer) -> Option<Self> {
        let xl = match (&layer.r, &layer.u, &layer.v) {
            (Some(r), Some(u), Some(v)) => Some((HostLinear::of(r)?, HostF32::of(u.val())?, HostF32::of(v.val())?)),
            (None, None, None) => None,
            _ => return None,
        };
        Some(Self {
            heads: layer.heads,
            head_dim: layer.head_dim,
            q: HostLinear::of(&layer.q)?,
            kv: HostLinear::of(&layer.kv)?,
            o: HostLinear::of(&layer.o)?,
            xl,
            ln1: HostNorm::of(&layer.norm1)?,
            ff1: HostLinear::of(&layer.ff1)?,
            ff2: HostLinear::of(&layer.ff2)?,
            ln2: HostNorm::of(&layer.norm2)?,
        })
    }

    fn d_model(&self) -> usize {
        self.ff1.dims().0
    }

    fn inner(&self) -> usize {
        self.heads * self.head_dim
    }

    /// Transformer-XL: `W_R R` for `rel: [L, C]` and the keys/values of `memory: [B, M, C]`
    /// (one parallel region).
    pub fn prepare(&self, memory: Option<&Tensor<3>>, rel: &Tensor<2>, batch: usize) -> Option<HostLayerCache> {
        let (cache, _) = self.project(None, memory, rel, batch)?;
        Some(cache)
    }

    /// Transformer-XL: the layer's output for `x: [B, Q, C]` with the keys/values and `W_R R`
    /// of `cache`.
    pub fn forward(&self, x: &Tensor<3>, cache: &HostLayerCache) -> Option<Tensor<3>> {
        let [b, q_len, c] = x.dims();
        if c != self.d_model() || !cache.fits(b, q_len) || self.xl.is_none() {
            return None;
        }
        let xh = HostF32::of(x.clone())?;
        let (q, kv) = self.project_segment(xh.slice());
        Some(self.finish(xh.slice(), &q, &kv, &cache.context(), [b, q_len, c], &x.device()))
    }

    /// Transformer-XL: [`Self::prepare`] then [`Self::forward`], with every projection of the
    /// two in one parallel region.
    pub fn forward_uncached(&self, x: &Tensor<3>, memory: Option<&Tensor<3>>, rel: &Tensor<2>) -> Option<Tensor<3>> {
        let [b, q_len, c] = x.dims();
        if c != self.d_model() {
            return None;
        }
        let xh = HostF32::of(x.clone())?;
        let (cache, (q, kv)) = self.project(Some(xh.slice()), memory, rel, b)?;
        if !cache.fits(b, q_len) {
            return None;
        }
        Some(self.finish(xh.slice(), &q, &kv, &cache.context(), [b, q_len, c], &x.device()))
    }

    /// Rotary kind: vanilla multi-head self-attention over the segment (positions entered
    /// before the layer stack).
    pub fn forward_vanilla(&self, x: &Tensor<3>) -> Option<Tensor<3>> {
        let [b, q_len, c] = x.dims();
        if c != self.d_model() || self.xl.is_some() {
            return None;
        }
        let xh = HostF32::of(x.clone())?;
        let (q, kv) = self.project_segment(xh.slice());
        let ctx = Context { memory_kv: &[], mem_len: 0, rk: None };
        Some(self.finish(xh.slice(), &q, &kv, &ctx, [b, q_len, c], &x.device()))
    }

    /// The segment's queries `[B·Q, C]` and keys/values `[B·Q, 2C]` (one parallel region).
    fn project_segment(&self, x: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let (mut q, mut kv) = self.segment_buffers(x);
        par_matmuls(self.segment_jobs(x, &mut q, &mut kv).into());
        (q, kv)
    }

    fn segment_buffers(&self, x: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let rows = x.len() / self.d_model();
        (vec![0f32; rows * self.inner()], vec![0f32; rows * 2 * self.inner()])
    }

    fn segment_jobs<'a>(&'a self, x: &'a [f32], q: &'a mut [f32], kv: &'a mut [f32]) -> [MatJob<'a>; 2] {
        [self.q.job(x, q), self.kv.job(x, kv)]
    }

    /// `W_R R`, the memory's keys/values and (given `x`) the segment's queries and keys/values,
    /// all in one parallel region.
    #[allow(clippy::type_complexity)]
    fn project(
        &self,
        x: Option<&[f32]>,
        memory: Option<&Tensor<3>>,
        rel: &Tensor<2>,
        batch: usize,
    ) -> Option<(HostLayerCache, (Vec<f32>, Vec<f32>))> {
        let (c, inner) = (self.d_model(), self.inner());
        let r = &self.xl.as_ref()?.0;
        let rel = HostF32::of(rel.clone())?;
        let rel_len = rel.dims()[0];
        let mem = match memory {
            Some(m) => {
                let [mb, len, mc] = m.dims();
                if mc != c || mb != batch {
                    return None;
                }
                Some((HostF32::of(m.clone())?, len))
            }
            None => None,
        };
        let mem_len = mem.as_ref().map(|m| m.1).unwrap_or(0);
        let mut rk = vec![0f32; rel_len * inner];
        let mut memory_kv = vec![0f32; batch * mem_len * 2 * inner];
        let (mut q, mut kv) = self.segment_buffers(x.unwrap_or(&[]));
        let mut jobs = vec![r.job(rel.slice(), &mut rk)];
        if let Some((m, _)) = &mem {
            jobs.push(self.kv.job(m.slice(), &mut memory_kv));
        }
        if let Some(x) = x {
            jobs.extend(self.segment_jobs(x, &mut q, &mut kv));
        }
        par_matmuls(jobs);
        Some((HostLayerCache { rk, rel_len, memory_kv, batch, mem_len }, (q, kv)))
    }

    /// From the projections on: attention (one task per head), then per block of rows the
    /// output projection, `LN₁`, the feed-forward and `LN₂` (one task per block).
    fn finish(&self, x: &[f32], q: &[f32], kv: &[f32], ctx: &Context<'_>, dims: [usize; 3], device: &Device) -> Tensor<3> {
        let [b, q_len, c] = dims;
        let (inner, ff) = (self.inner(), self.ff1.dims().1);
        let attn = self.attention(q, kv, ctx, b, q_len);
        let rows = b * q_len;
        let block = row_block(rows);
        let mut y = vec![0f32; rows * c];
        y.par_chunks_mut(block * c).enumerate().for_each(|(i, y)| {
            let n = y.len() / c;
            let (x, attn) = (&x[i * block * c..][..n * c], &attn[i * block * inner..][..n * inner]);
            // h = LN₁(x + A W_o (+ b_o))
            let mut h = vec![0f32; n * c];
            gemm_rows(attn, inner, self.o.w.slice(), c, &mut h);
            self.ln1.add_norm(&mut h, x, self.o.bias(), c);
            // y = LN₂(h + GELU(h W₁ + b₁) W₂ + b₂)
            let mut f = vec![0f32; n * ff];
            gemm_rows(&h, c, self.ff1.w.slice(), ff, &mut f);
            bias_gelu_chunk(&mut f, self.ff1.bias(), ff);
            gemm_rows(&f, ff, self.ff2.w.slice(), c, y);
            self.ln2.add_norm(y, &h, self.ff2.bias(), c);
        });
        Tensor::<3>::from_data(TensorData::new(y, [b, q_len, c]), device)
    }

    /// Multi-head attention, `[B·Q, H·e]` (heads merged), one task per `(b, h)`: keys/values
    /// over `[memory ; segment]`, plus the relative position scores for Transformer-XL.
    fn attention(&self, q: &[f32], kv_x: &[f32], ctx: &Context<'_>, b: usize, q_len: usize) -> Vec<f32> {
        let (heads, e, inner) = (self.heads, self.head_dim, self.inner());
        let m_len = ctx.mem_len;
        let k_len = m_len + q_len;
        let l_len = ctx.rk.map(|(_, l)| l).unwrap_or(0);
        debug_assert!(ctx.rk.is_none() || l_len == k_len + q_len);
        let scale = 1.0 / (e as f32).sqrt();
        let biases = self.xl.as_ref().map(|(_, u, v)| (u.slice(), v.slice()));
        let mut out = vec![0f32; b * q_len * inner];
        let out_ptr = SendPtr(out.as_mut_ptr());
        (0..b * heads).into_par_iter().for_each(|task| {
            let (bi, hi) = (task / heads, task % heads);
            SCRATCH.with(|cell| {
                let mut buf = cell.borrow_mut();
                let need = 2 * q_len * e + q_len * k_len + q_len * l_len;
                if buf.len() < need {
                    buf.resize(need, 0.0);
                }
                let (qu, rest) = buf.split_at_mut(q_len * e);
                let (qv, rest) = rest.split_at_mut(q_len * e);
                let (s, rest) = rest.split_at_mut(q_len * k_len);
                let f = &mut rest[..q_len * l_len];
                // (q + u)/√e and (q + v)/√e of this head (q/√e without the XL biases).
                for i in 0..q_len {
                    let qrow = &q[(bi * q_len + i) * inner + hi * e..][..e];
                    match biases {
                        Some((u, v)) => {
                            let (ub, vb) = (&u[hi * e..][..e], &v[hi * e..][..e]);
                            for d in 0..e {
                                qu[i * e + d] = (qrow[d] + ub[d]) * scale;
                                qv[i * e + d] = (qrow[d] + vb[d]) * scale;
                            }
                        }
                        None => {
                            for d in 0..e {
                                qu[i * e + d] = qrow[d] * scale;
                            }
                        }
                    }
                }
                let kv_stride = 2 * inner as isize;
                let mem_k = (m_len > 0).then(|| ctx.memory_kv[bi * m_len * 2 * inner + hi * e..].as_ptr());
                let x_k = kv_x[bi * q_len * 2 * inner + hi * e..].as_ptr();
                // SAFETY (every gemm call below): the pointers address the slices above with
                // the given strides, every index lies inside them (m ≤ Q rows, n ≤ K columns,
                // k ≤ e), and `dst` is this task's own scratch or its own column block of `out`.
                unsafe {
                    // Content scores against memory keys (columns 0..M) and segment keys.
                    if let Some(mk) = mem_k {
                        gemm_f32(q_len, m_len, e, s.as_mut_ptr(), k_len as isize, false, qu.as_ptr(), e as isize, 1, mk, 1, kv_stride);
                    }
                    gemm_f32(
                        q_len,
                        q_len,
                        e,
                        s.as_mut_ptr().add(m_len),
                        k_len as isize,
                        false,
                        qu.as_ptr(),
                        e as isize,
                        1,
                        x_k,
                        1,
                        kv_stride,
                    );
                    // Position scores for every distance: f[i, n] = qv_i · (W_R R)_n.
                    if let Some((rk, _)) = ctx.rk {
                        gemm_f32(
                            q_len,
                            l_len,
                            e,
                            f.as_mut_ptr(),
                            l_len as isize,
                            false,
                            qv.as_ptr(),
                            e as isize,
                            1,
                            rk[hi * e..].as_ptr(),
                            1,
                            inner as isize,
                        );
                    }
                }
                softmax_rows(s, k_len, ctx.rk.map(|_| (&f[..], l_len)));
                // SAFETY: the offset of row 0 of batch `bi`, head `hi`'s columns, inside `out`
                // (`B·Q·inner` elements).
                let dst = unsafe { out_ptr.get().add(bi * q_len * inner + hi * e) };
                // SAFETY: weights × values into this task's own column block of `out` (rows of
                // batch `bi`, columns `hi·e ..`), operands as for the score products above.
                unsafe {
                    if let Some(mk) = mem_k {
                        gemm_f32(q_len, e, m_len, dst, inner as isize, false, s.as_ptr(), k_len as isize, 1, mk.add(inner), kv_stride, 1);
                    }
                    gemm_f32(
                        q_len,
                        e,
                        q_len,
                        dst,
                        inner as isize,
                        m_len > 0,
                        s.as_ptr().add(m_len),
                        k_len as isize,
                        1,
                        x_k.add(inner),
                        kv_stride,
                        1,
                    );
                }
            });
        });
        out
    }
}

/// The audio input of [`fused_input`]: features and the audio linear, or the embedding already
/// computed (a prepared step cache).
pub(crate) enum AudioIn<'a> {
    Features(&'a Tensor<3>, &'a Linear),
    Embedded(&'a Tensor<3>),
}

/// The denoiser's input fusion `fuse(concat(Z, x_t W_p + b_p, A))`, `A = a W_a + b_a`, for
/// `x_t: [B, T, D]`, `z: [B, C]`, without the concatenation: with the fuse weight's row blocks
/// `W_f = [W_z ; W_g ; W_a']`, `h = G W_g + A W_a' + (Z W_z + b_f)`, the last term once per
/// sample. Every product of a block of rows in one task (one parallel region).
pub(crate) fn fused_input(x_t: &Tensor<3>, pose: &Linear, audio: AudioIn<'_>, fuse: &Linear, z: &Tensor<2>) -> Option<Tensor<3>> {
    let [b, t, d] = x_t.dims();
    let [zb, zc] = z.dims();
    let (pose, fuse) = (HostLinear::of(pose)?, HostLinear::of(fuse)?);
    let ((wp_in, c), (fuse_in, fuse_out)) = (pose.dims(), fuse.dims());
    // The audio rows and, for raw features, the audio linear.
    let (aud, audio_lin) = match &audio {
        AudioIn::Features(f, lin) => (HostF32::of((*f).clone())?, Some(HostLinear::of(lin)?)),
        AudioIn::Embedded(e) => (HostF32::of((*e).clone())?, None),
    };
    let a_in = aud.dims()[2];
    let a_dim = audio_lin.as_ref().map(|l| l.dims().1).unwrap_or(a_in);
    if wp_in != d || zb != b || zc != c || fuse_out != c || fuse_in != 2 * c + a_dim || aud.dims()[..2] != [b, t] {
        return None;
    }
    if audio_lin.as_ref().is_some_and(|l| l.dims().0 != a_in) {
        return None;
    }
    let (xh, zh) = (HostF32::of(x_t.clone())?, HostF32::of(z.clone())?);
    let wf = fuse.w.slice();
    let (wf_z, wf_g, wf_a) = (&wf[..c * c], &wf[c * c..2 * c * c], &wf[2 * c * c..]);
    // Z W_z + b_f, one row per sample.
    let mut zrow = vec![0f32; b * c];
    gemm_rows(zh.slice(), c, wf_z, c, &mut zrow);
    if let Some(bf) = fuse.bias() {
        add_rows(&mut zrow, bf);
    }
    let rows = b * t;
    let block = row_block(rows);
    let (x, aud) = (xh.slice(), aud.slice());
    let mut h = vec![0f32; rows * c];
    h.par_chunks_mut(block * c).enumerate().for_each(|(i, h)| {
        let (r0, n) = (i * block, h.len() / c);
        let mut g = vec![0f32; n * c];
        pose.rows(&x[r0 * d..][..n * d], &mut g);
        gemm_rows(&g, c, wf_g, c, h);
        let a_rows = &aud[r0 * a_in..][..n * a_in];
        match &audio_lin {
            Some(lin) => {
                let mut a = vec![0f32; n * a_dim];
                lin.rows(a_rows, &mut a);
                gemm_rows_into(&a, a_dim, wf_a, c, h, true);
            }
            None => gemm_rows_into(a_rows, a_dim, wf_a, c, h, true),
        }
        for (k, row) in h.chunks_exact_mut(c).enumerate() {
            let sample = (r0 + k) / t;
            add_rows(row, &zrow[sample * c..][..c]);
        }
    });
    Some(Tensor::<3>::from_data(TensorData::new(h, [b, t, c]), &x_t.device()))
}

/// `x W (+ b)` for `x: [B, T, K]` (one parallel region of row blocks).
pub(crate) fn linear(x: &Tensor<3>, lin: &Linear) -> Option<Tensor<3>> {
    let [b, t, k] = x.dims();
    let lin = HostLinear::of(lin)?;
    let (w_in, n) = lin.dims();
    if w_in != k {
        return None;
    }
    let xh = HostF32::of(x.clone())?;
    let mut out = vec![0f32; b * t * n];
    par_matmuls(vec![lin.job(xh.slice(), &mut out)]);
    Some(Tensor::<3>::from_data(TensorData::new(out, [b, t, n]), &x.device()))
}

/// Cross-local attention ([`crate::attention::CrossLocalAttention`]) of `x: [B, T, H·e]`:
/// `q = k = v = rot(x)` per head, each query attending only the keys of
/// [`local_window_keys`] (at most `2W`), one task per `(b, h)`. The dense masked form of the
/// autodiff path adds −10⁹ to the hidden scores, whose weights are then exactly 0; this sums
/// over the visible keys alone. `cos`, `sin`: [`crate::attention::rotary_tables`]`(T, 0, e)`.
pub(crate) fn cross_local(x: &Tensor<3>, cos: &Tensor<4>, sin: &Tensor<4>, heads: usize, window: usize) -> Option<Tensor<3>> {
    let [b, t, c] = x.dims();
    let e = c / heads.max(1);
    if heads == 0 || heads * e != c || !e.is_multiple_of(2) || window == 0 {
        return None;
    }
    let (xh, cos, sin) = (HostF32::of(x.clone())?, HostF32::of(cos.clone())?, HostF32::of(sin.clone())?);
    let (xs, cos, sin) = (xh.slice(), cos.slice(), sin.slice());
    if cos.len() != t * e || sin.len() != t * e {
        return None;
    }
    let scale = 1.0 / (e as f32).sqrt();
    let half = e / 2;
    let mut out = vec![0f32; b * t * c];
    let out_ptr = SendPtr(out.as_mut_ptr());
    (0..b * heads).into_par_iter().for_each(|task| {
        let (bi, hi) = (task / heads, task % heads);
        // rot(x) of this head, [T, e].
        let mut xr = vec![0f32; t * e];
        for i in 0..t {
            let row = &xs[(bi * t + i) * c + hi * e..][..e];
            let (cr, sr) = (&cos[i * e..][..e], &sin[i * e..][..e]);
            for d in 0..e {
                let rot = if d < half { -row[d + half] } else { row[d - half] };
                xr[i * e + d] = row[d] * cr[d] + rot * sr[d];
            }
        }
        let mut w = vec![0f32; 2 * window];
        for i in 0..t {
            let keys = local_window_keys(i, window);
            let qi = &xr[i * e..][..e];
            let w = &mut w[..keys.len()];
            for (wj, j) in w.iter_mut().zip(keys.clone()) {
                *wj = qi.iter().zip(&xr[j * e..][..e]).map(|(a, b)| a * b).sum::<f32>() * scale;
            }
            let max = w.iter().fold(f32::NEG_INFINITY, |m, &x| if x > m { x } else { m });
            let mut sum = 0.0;
            for wj in w.iter_mut() {
                *wj = exp_neg(*wj - max);
                sum += *wj;
            }
            let r = 1.0 / sum;
            // SAFETY: row i of batch bi, columns hi·e .. (hi+1)·e: this task's own block of `out`.
            let dst = unsafe { std::slice::from_raw_parts_mut(out_ptr.get().add((bi * t + i) * c + hi * e), e) };
            for (wj, j) in w.iter().zip(keys) {
                let wj = wj * r;
                for (o, v) in dst.iter_mut().zip(&xr[j * e..][..e]) {
                    *o += wj * v;
                }
            }
        }
    });
    Some(Tensor::<3>::from_data(TensorData::new(out, [b, t, c]), &x.device()))
}

thread_local! {
    /// Per-thread scratch of the attention tasks (scores, position scores, scaled queries),
    /// kept between calls so that no task allocates or zero-fills ~0.4 MB.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// A raw pointer that tasks writing disjoint parts of one buffer may share.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: a `SendPtr` only carries the address of a buffer that outlives the parallel region it
// is shared in; each task writes a disjoint part of it (stated at every dereference), so moving
// or sharing the address between threads creates no data race.
unsafe impl Send for SendPtr {}
// SAFETY: as for `Send`: shared references give only the address, and writes through it are to
// disjoint parts.
unsafe impl Sync for SendPtr {}
impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// `dst[m×n] (+)= lhs[m×k] · rhs[k×n]` with row-major `dst` (row stride `dst_rs`) and
/// arbitrary strides for `lhs`/`rhs` (row, column), single-threaded.
///
/// # Safety
/// For every `i < m`, `j < n`, `p < k`: `dst + i·dst_rs + j` must be valid for reads and writes,
/// `lhs + i·lhs_rs + p·lhs_cs` and `rhs + p·rhs_rs + j·rhs_cs` valid for reads, and no other
/// thread may access the `dst` elements during the call.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_f32(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: isize,
    accumulate: bool,
    lhs: *const f32,
    lhs_rs: isize,
    lhs_cs: isize,
    rhs: *const f32,
    rhs_rs: isize,
    rhs_cs: isize,
) {
    // SAFETY: the caller upholds this function's contract (# Safety), which is gemm's.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs,
            accumulate,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// One product `out[m×n] = a[m×k] · b[k×n] (+ bias)` (row-major, contiguous; `m = out.len() / n`).
struct MatJob<'a> {
    a: &'a [f32],
    k: usize,
    b: &'a [f32],
    /// Added to every row of the product.
    bias: Option<&'a [f32]>,
    n: usize,
    out: &'a mut [f32],
}

/// Rows per task when `rows` rows are split over rayon's threads: two blocks per thread (some
/// slack for a thread that starts late), at least 8 rows.
fn row_block(rows: usize) -> usize {
    rows.div_ceil(2 * rayon::current_num_threads().max(1)).max(8)
}

/// Every job's product, all in one parallel region: each job's rows are split into blocks
/// ([`row_block`]) and every block is one single-threaded `gemm`. Splitting rows (not
/// columns) means no task packs another's share of `a`, and one region instead of one per
/// product saves the wake-up of the workers per product (~10% of a forward in the scheduler
/// when each product and element pass was its own region).
fn par_matmuls(jobs: Vec<MatJob<'_>>) {
    let mut tasks: Vec<MatJob<'_>> = Vec::new();
    for MatJob { a, k, b, bias, n, out } in jobs {
        let block = row_block(out.len() / n.max(1));
        for (i, out) in out.chunks_mut(block * n).enumerate() {
            tasks.push(MatJob { a: &a[i * block * k..], k, b, bias, n, out });
        }
    }
    tasks.into_par_iter().for_each(|MatJob { a, k, b, bias, n, out }| {
        gemm_rows(a, k, b, n, out);
        if let Some(bias) = bias {
            add_rows(out, bias);
        }
    });
}

/// `out[m×n] = a[m×k] · b[k×n]` on this thread, `m = out.len() / n` (row-major, contiguous).
fn gemm_rows(a: &[f32], k: usize, b: &[f32], n: usize, out: &mut [f32]) {
    gemm_rows_into(a, k, b, n, out, false)
}

/// [`gemm_rows`], adding to `out` when `accumulate`.
fn gemm_rows_into(a: &[f32], k: usize, b: &[f32], n: usize, out: &mut [f32], accumulate: bool) {
    let m = out.len() / n.max(1);
    assert!(a.len() >= m * k && b.len() >= k * n, "host matmul: operands too short");
    // SAFETY: `a`, `b` and `out` hold at least m·k, k·n and m·n elements (checked above),
    // addressed row-major with the strides given.
    unsafe { gemm_f32(m, n, k, out.as_mut_ptr(), n as isize, accumulate, a.as_ptr(), k as isize, 1, b.as_ptr(), n as isize, 1) }
}

/// Defines a function whose body is compiled three times — for AVX-512, for AVX2 + FMA and
/// for the baseline x86-64 target (SSE2) the binary is built for — and picks the widest the CPU
/// has at run time (`is_x86_feature_detected!`, a cached flag). The body's element loops then
/// vectorise 16 (8) lanes wide; helpers it calls must be `#[inline(always)]` to be compiled
/// with it. (A closure passed into a `#[target_feature]` function is not inlined into it, so
/// this is a macro over whole functions.)
macro_rules! simd_kernel {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn imp($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                fn v4($($arg: $ty),*) {
                    imp($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn v3($($arg: $ty),*) {
                    imp($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features just detected.
                    return unsafe { v4($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: as above.
                    return unsafe { v3($($arg),*) };
                }
            }
            imp($($arg),*)
        }
    };
}
pub(crate) use simd_kernel;

const LANES: usize = 16;

#[inline(always)]
fn add_assign(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += *s;
    }
}

/// Sum with `LANES` partial sums (vectorisable; a plain fold is not, float addition being
/// ordered).
#[inline(always)]
fn lane_sum(v: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let chunks = v.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        for l in 0..LANES {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + tail.iter().sum::<f32>()
}

/// `row ← softmax(row + add)` as `exp(s − max) · (1/Σ)`, in `LANES`-wide blocks; the last,
/// partial block goes through a padded copy so that it runs vectorised too (a row of `K = 289`
/// would otherwise leave 33 elements to a scalar loop: half the time of the row).
#[inline(always)]
fn add_softmax_in_place(row: &mut [f32], add: Option<&[f32]>) {
    let n = row.len();
    let full = n - n % LANES;
    let mut pad = [f32::NEG_INFINITY; LANES];
    pad[..n - full].copy_from_slice(&row[full..]);
    let mut mx = [f32::NEG_INFINITY; LANES];
    match add {
        Some(add) => {
            for (p, a) in pad.iter_mut().zip(&add[full..n]) {
                *p += *a;
            }
            for (c, a) in row[..full].chunks_exact_mut(LANES).zip(add.chunks_exact(LANES)) {
                for l in 0..LANES {
                    c[l] += a[l];
                    mx[l] = if c[l] > mx[l] { c[l] } else { mx[l] };
                }
            }
        }
        None => {
            for c in row[..full].chunks_exact(LANES) {
                for l in 0..LANES {
                    mx[l] = if c[l] > mx[l] { c[l] } else { mx[l] };
                }
            }
        }
    }
    let max = mx.iter().chain(&pad).fold(f32::NEG_INFINITY, |m, &x| if x > m { x } else { m });
    let mut acc = [0f32; LANES];
    for c in row[..full].chunks_exact_mut(LANES) {
        for l in 0..LANES {
            c[l] = exp_neg(c[l] - max);
            acc[l] += c[l];
        }
    }
    for (l, p) in pad.iter_mut().enumerate() {
        // Padding lanes are −∞: their exp is ~e⁻⁸⁷ (see exp_neg), kept out of the sum.
        *p = exp_neg(*p - max);
        if l < n - full {
            acc[l] += *p;
        }
    }
    let r = 1.0 / acc.iter().sum::<f32>();
    for c in row[..full].chunks_exact_mut(LANES) {
        for x in c {
            *x *= r;
        }
    }
    for (x, p) in row[full..].iter_mut().zip(pad) {
        *x = p * r;
    }
}

/// `eʸ` for `y ≤ 0` (below −87 it returns `e⁻⁸⁷`, which is 0 next to the softmax's maximum
/// term 1): `2ⁿ·eʳ` with `n = round(y/ln 2)` (magic-number rounding), `r` by a two-part `ln 2`
/// (Cody–Waite) and `eʳ` by its degree-7 Taylor polynomial (`|r| ≤ ln2/2`: relative error
/// `< 10⁻⁸`). Branch-free, so loops over it vectorise.
#[inline(always)]
pub(crate) fn exp_neg(y: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2²³: adding it rounds to an integer
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let y = if y > -87.0 { y } else { -87.0 };
    let k = y * LOG2E + MAGIC;
    let n = k - MAGIC;
    let r = (y - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let ni = (k.to_bits() as i32).wrapping_sub(0x4B40_0000);
    p * f32::from_bits(((ni + 127) as u32) << 23)
}

/// Every row `i` of `K` columns: `s_i ← softmax(s_i)`, or with `shift = (f, L)` (Transformer-XL)
/// `s_i ← softmax(s_i + f_i[Q−1−i .. Q−1−i+K])`, `f` of rows of `L`: the relative shift (distance
/// `M + i − j` sits at column `Q − 1 − i + j` of `f`), `Q` the number of rows.
fn softmax_rows(s: &mut [f32], k_len: usize, shift: Option<(&[f32], usize)>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        let q_len = s.len() / k_len;
        for (i, row) in s.chunks_exact_mut(k_len).enumerate() {
            // SAFETY: the CPU has AVX-512F (detected above).
            unsafe { avx512::add_softmax(row, shifted_row(shift, q_len, k_len, i)) }
        }
        return;
    }
    simd_kernel! {
        fn rows(s: &mut [f32], k_len: usize, shift: Option<(&[f32], usize)>) {
            let q_len = s.len() / k_len;
            for (i, row) in s.chunks_exact_mut(k_len).enumerate() {
                add_softmax_in_place(row, shifted_row(shift, q_len, k_len, i));
            }
        }
    }
    rows(s, k_len, shift)
}

/// The `K` position scores row `i` of [`softmax_rows`] adds: `f_i[Q−1−i .. Q−1−i+K]`.
#[inline(always)]
fn shifted_row(shift: Option<(&[f32], usize)>, q_len: usize, k_len: usize, i: usize) -> Option<&[f32]> {
    shift.map(|(f, l_len)| &f[i * l_len + q_len - 1 - i..][..k_len])
}

/// The softmax row in AVX-512 intrinsics. Written out because the auto-vectorised
/// [`add_softmax_in_place`] ran at ~1.5 ns per element (LLVM vectorised it partly across blocks,
/// with gathers): this is the same arithmetic (no fused multiply-adds, so each `exp` rounds as
/// [`exp_neg`] does), with the row's last partial block under a mask.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// `row ← softmax(row + add)`.
    #[target_feature(enable = "avx512f")]
    pub(super) fn add_softmax(row: &mut [f32], add: Option<&[f32]>) {
        let n = row.len();
        let full = n - n % 16;
        let tail_mask = ((1u32 << (n - full)) - 1) as __mmask16;
        if let Some(a) = add {
            assert!(a.len() >= n, "softmax row: bias shorter than the row");
        }
        let p = row.as_mut_ptr();
        let neg = _mm512_set1_ps(f32::NEG_INFINITY);
        // SAFETY (all loads and stores): offsets below `full` address whole 16-lane blocks of
        // `row` (and of `add`, at least as long); the tail is masked to its `n − full` lanes.
        unsafe {
            let mut mx = neg;
            let mut i = 0;
            while i < full {
                let mut x = _mm512_loadu_ps(p.add(i));
                if let Some(a) = add {
                    x = _mm512_add_ps(x, _mm512_loadu_ps(a.as_ptr().add(i)));
                    _mm512_storeu_ps(p.add(i), x);
                }
                mx = _mm512_max_ps(mx, x);
                i += 16;
            }
            let mut tail = _mm512_mask_loadu_ps(neg, tail_mask, p.add(full));
            if let Some(a) = add {
                tail = _mm512_add_ps(tail, _mm512_maskz_loadu_ps(tail_mask, a.as_ptr().add(full)));
            }
            mx = _mm512_max_ps(mx, tail);
            let m = _mm512_set1_ps(_mm512_reduce_max_ps(mx));
            let mut acc = _mm512_setzero_ps();
            i = 0;
            while i < full {
                let e = exp_neg(_mm512_sub_ps(_mm512_loadu_ps(p.add(i)), m));
                _mm512_storeu_ps(p.add(i), e);
                acc = _mm512_add_ps(acc, e);
                i += 16;
            }
            let te = _mm512_maskz_mov_ps(tail_mask, exp_neg(_mm512_sub_ps(tail, m)));
            acc = _mm512_add_ps(acc, te);
            let r = _mm512_set1_ps(1.0 / _mm512_reduce_add_ps(acc));
            i = 0;
            while i < full {
                _mm512_storeu_ps(p.add(i), _mm512_mul_ps(_mm512_loadu_ps(p.add(i)), r));
                i += 16;
            }
            _mm512_mask_storeu_ps(p.add(full), tail_mask, _mm512_mul_ps(te, r));
        }
    }

    /// [`super::exp_neg`] on 16 lanes, operation for operation.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn exp_neg(y: __m512) -> __m512 {
        let c = _mm512_set1_ps;
        let y = _mm512_max_ps(y, c(-87.0));
        let k = _mm512_add_ps(_mm512_mul_ps(y, c(std::f32::consts::LOG2_E)), c(12_582_912.0));
        let n = _mm512_sub_ps(k, c(12_582_912.0));
        let r = _mm512_sub_ps(_mm512_sub_ps(y, _mm512_mul_ps(n, c(0.693_145_75))), _mm512_mul_ps(n, c(1.428_606_8e-6)));
        let mut p = c(1.0 / 5040.0);
        for coef in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm512_add_ps(c(coef), _mm512_mul_ps(r, p));
        }
        let ni = _mm512_sub_epi32(_mm512_castps_si512(k), _mm512_set1_epi32(0x4B40_0000));
        let scale = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(ni, _mm512_set1_epi32(127))));
        _mm512_mul_ps(p, scale)
    }
}

simd_kernel! {
    /// `y_i ← y_i + bias` for every row of `bias.len()` columns.
    fn add_rows(y: &mut [f32], bias: &[f32]) {
        for row in y.chunks_exact_mut(bias.len()) {
            add_assign(row, bias);
        }
    }
}

simd_kernel! {
    /// Row by row (`c` columns): `y ← LN(y + residual (+ bias))` with `(γ, β)`, as burn's
    /// layer norm (biased variance, [`LAYER_NORM_EPS`]).
    fn add_norm_chunk(y: &mut [f32], residual: &[f32], bias: Option<&[f32]>, gamma: &[f32], beta: Option<&[f32]>, c: usize) {
        for (row, res) in y.chunks_exact_mut(c).zip(residual.chunks_exact(c)) {
            add_assign(row, res);
            if let Some(b) = bias {
                add_assign(row, b);
            }
            let mean = lane_sum(row) / c as f32;
            let mut sq = [0f32; LANES];
            for x in row.iter_mut() {
                *x -= mean;
            }
            let chunks = row.chunks_exact(LANES);
            let tail: f32 = chunks.remainder().iter().map(|x| x * x).sum();
            for ch in chunks {
                for l in 0..LANES {
                    sq[l] += ch[l] * ch[l];
                }
            }
            let var = (sq.iter().sum::<f32>() + tail) / c as f32;
            let inv = 1.0 / (var + LAYER_NORM_EPS as f32).sqrt();
            match beta {
                Some(beta) => {
                    for ((x, g), b) in row.iter_mut().zip(gamma).zip(beta) {
                        *x = *x * inv * g + b;
                    }
                }
                None => {
                    for (x, g) in row.iter_mut().zip(gamma) {
                        *x = *x * inv * g;
                    }
                }
            }
        }
    }
}

simd_kernel! {
    /// Row by row (`c` columns): `y ← GELU(y + bias)` ([`super::elementwise::gelu`]'s
    /// evaluation).
    fn bias_gelu_chunk(y: &mut [f32], bias: Option<&[f32]>, c: usize) {
        for row in y.chunks_exact_mut(c) {
            if let Some(b) = bias {
                add_assign(row, b);
            }
            super::elementwise::gelu_slice(row, None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_softmax(row: &[f32], add: Option<&[f32]>) -> Vec<f64> {
        let v: Vec<f64> = row.iter().enumerate().map(|(j, &x)| x as f64 + add.map(|a| a[j] as f64).unwrap_or(0.0)).collect();
        let m = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = v.iter().map(|x| (x - m).exp()).collect();
        let s: f64 = e.iter().sum();
        e.iter().map(|x| x / s).collect()
    }

    /// Both softmax rows (the auto-vectorised one every CPU has and the AVX-512 one) equal a
    /// double-precision softmax, for rows shorter than, equal to and longer than 16 lanes.
    #[test]
    fn softmax_rows_match_double_precision() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in [1usize, 5, 15, 16, 17, 33, 64, 289] {
            let row: Vec<f32> = (0..n).map(|_| rng.random_range(-30.0f32..30.0)).collect();
            let add: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0f32..5.0)).collect();
            for a in [None, Some(add.as_slice())] {
                let want = reference_softmax(&row, a);
                let mut got = row.clone();
                add_softmax_in_place(&mut got, a);
                let mut rows: Vec<(&str, Vec<f32>)> = vec![("auto-vectorised", got)];
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx512f") {
                    let mut v = row.clone();
                    // SAFETY: feature detected.
                    unsafe { avx512::add_softmax(&mut v, a) };
                    rows.push(("avx512", v));
                }
                for (name, got) in rows {
                    for (g, w) in got.iter().zip(&want) {
                        assert!((*g as f64 - w).abs() < 1e-6 * (1.0 + w), "{name} n={n}: {g} vs {w}");
                    }
                }
            }
        }
    }

    /// `exp_neg` against `f64::exp` over its domain (relative error below 2·10⁻⁷ down to −80).
    #[test]
    fn exp_neg_is_accurate() {
        for i in 0..=8000 {
            let y = -(i as f32) * 0.01;
            let (got, want) = (exp_neg(y) as f64, (y as f64).exp());
            assert!((got - want).abs() <= 2e-7 * want, "exp({y}) = {got}, want {want}");
        }
    }
}
