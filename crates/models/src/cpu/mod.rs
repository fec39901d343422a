//! The one CPU seam: everything specific to running the networks fast on burn-flex.
//!
//! * [`CpuDenoiser`], the entry point of inference: built once from a [`BodyDenoiser`] whose
//!   weights live on the plain flex device ([`CpuDenoiser::new`] is `None` anywhere else), it
//!   implements the same interfaces as the network ([`Denoise`], [`BodyNetwork`]), so the
//!   sampling pipeline picks it once and every sampler runs it unchanged. It computes the
//!   denoiser on the tensors' own `f32` storage (read in place, no copies) with `gemm` (the
//!   matrix library burn-flex itself calls) and fused element loops; the model files
//!   ([`crate::body`], [`crate::attention`]) stay plain burn code and are its reference.
//! * [`elementwise`]: GELU and dropout, the element ops the networks call, with vectorised
//!   loops on flex and burn's ops on every other device (so a GPU never round-trips a tensor).
//!
//! # Why by hand
//! A paper-size denoiser forward at batch 1 spent most of its non-matmul time, measured with
//! `perf` on `benches/body_profile.rs`, in what burn-flex's op-by-op execution adds around the
//! products, and none of it is something a crate of the stack offers fused:
//! * its fused attention kernel copies `q`, `k`, `v` (head-split views) and the broadcast
//!   position-score bias (a strided window view) to contiguous buffers, then evaluates the
//!   softmax with scalar `expf` (~20% of the samples together);
//! * layer norm, residual adds, the bias add and GELU are separate passes over the activations,
//!   several of them single-threaded;
//! * many small parallel ops wake and park rayon's workers in turn (~10% in futex/scheduler).
//!
//! # What runs here
//! * `HostLayer` (in `kernels`): one global layer (Transformer-XL or the rotary kind's vanilla attention) in
//!   three parallel regions: (1) every projection as row blocks of single-threaded `gemm` calls
//!   (`par_matmuls`: one region, not one per product), (2) one task per `(batch, head)` doing
//!   that head's whole attention in a reused scratch buffer (content scores, position scores read
//!   at the relative-shift offset, softmax, weights × values written straight into the
//!   merged-heads output), (3) per block of rows the output projection, residual + `LN₁`, the
//!   feed-forward with bias + GELU, residual + `LN₂`.
//! * `cross_local`: the cross-local attention over each query's visible keys only.
//! * `fused_input` (the denoiser's input fusion without the concatenation) and `linear`.
//!
//! The element loops are compiled for AVX-512 / AVX2 + FMA / baseline and picked at run time
//! (`simd_kernel!`); the softmax row is written in AVX-512 intrinsics where available.
//!
//! # Math (the same as [`crate::attention::GlobalLayer`], tested against it)
//! With `x: [B, Q, C]`, memory hidden states `m: [B, M, C]` (possibly `M = 0`), keys/values over
//! `[m ; x]` (`K = M + Q`) and `R: [L, C]` the relative encodings of distances `K−1 … −Q`:
//! `S_ij = ((q_i + u)·k_j + (q_i + v)·(W_R R)_{Q−1−i+j}) / √e`, `A = softmax_j(S)·V`,
//! `h = LN₁(x + A W_o)`, `y = LN₂(h + GELU(h W₁ + b₁) W₂ + b₂)`; the rotary kind drops the
//! position term and `u`, `v`, and has biased projections. Inference only: no dropout.
//!
//! `HostLayer` reads a layer's weights in place; its cache holds `W_R R` and the memory's
//! keys/values for the steps of one sampling run ([`CpuPrepared`]). Every kernel returns `None`
//! when a tensor is not an `f32` tensor of the plain flex backend, and [`CpuDenoiser`] then
//! computes that call with the network's burn ops.

pub mod elementwise;
mod kernels;

use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::attention::{merge_heads, relative_encodings, rotary, rotary_tables, split_heads};
use crate::body::{timestep_encoding, BodyCond, BodyDenoiser, BodyDenoiserConfig, BodyNetwork, GlobalAttention, Memory};
use crate::diffusion::Denoise;
use kernels::{AudioIn, HostF32, HostLayer, HostLayerCache};

/// The body denoiser on the CPU engine (module docs). Holds a clone of the network (its tensors
/// are shared, not copied) and a view of every global layer's weights.
pub struct CpuDenoiser {
    model: BodyDenoiser,
    layers: Vec<HostLayer>,
}

/// Conditions prepared by [`CpuDenoiser`] for the steps of one sampling run: the seed/style part
/// of `Z`, the audio embedding and, per Transformer-XL layer, `W_R R` and the memory's
/// keys/values.
pub struct CpuPrepared {
    cond: BodyCond,
    z_static: Tensor<2>,
    audio: Tensor<3>,
    layers: Vec<HostLayerCache>,
    mem_len: usize,
}

impl CpuDenoiser {
    /// The engine for `model`; `None` unless its weights are `f32` tensors of the plain flex
    /// device (then use `model` itself).
    pub fn new(model: &BodyDenoiser) -> Option<Self> {
        for w in [&model.pose, &model.audio, &model.fuse, &model.out] {
            HostF32::of(w.weight.val())?;
        }
        let layers = model.layers.iter().map(HostLayer::new).collect::<Option<Vec<_>>>()?;
        Some(Self { model: model.clone(), layers })
    }

    /// `x̂0 = Denoise(x_t, t, c)` (eq. 4), as [`BodyDenoiser::forward`] computes it.
    pub fn forward(&self, x_t: Tensor<3>, t: &[usize], cond: &BodyCond) -> Tensor<3> {
        match self.trunk(x_t.clone(), t, cond, None, false) {
            Some((Some(out), _)) => out,
            _ => self.model.forward(x_t, t, cond).x0,
        }
    }

    /// The network this engine computes.
    pub fn model(&self) -> &BodyDenoiser {
        &self.model
    }

    /// The network's trunk ([`BodyDenoiser::forward`]'s) on the host kernels: the output (unless
    /// `memory_only`) and the input of every global layer. `None` if a kernel cannot read a
    /// tensor (the caller then uses burn's ops).
    #[allow(clippy::type_complexity)]
    fn trunk(
        &self,
        x_t: Tensor<3>,
        t: &[usize],
        cond: &BodyCond,
        prepared: Option<&CpuPrepared>,
        memory_only: bool,
    ) -> Option<(Option<Tensor<3>>, Vec<Tensor<3>>)> {
        let m = &self.model;
        let c = &m.config;
        let device = x_t.device();
        let [b, frames, _] = x_t.dims();
        let prepared = prepared.filter(|p| p.audio.dims()[0] == b && p.audio.dims()[1] == frames);
        // Z = concat(S, D) + T_emb, T_emb = MLP(sinusoidal(t))
        let temb = m.time_mlp2.forward(silu(m.time_mlp1.forward(timestep_encoding(t, c.latent_dim, &device))));
        let z = match prepared {
            Some(p) => p.z_static.clone(),
            None => m.z_static(cond),
        } + temb;
        // fuse(concat(Z, G, A)) without the concat, then cross-local attention.
        // A mask that drops the audio zeroes the embedding: embed first, then mask.
        let embedded;
        let audio = match prepared {
            Some(p) => AudioIn::Embedded(&p.audio),
            None if cond.mask.drops_audio() => {
                embedded = m.audio_embedding(cond);
                AudioIn::Embedded(&embedded)
            }
            None => AudioIn::Features(&cond.audio, &m.audio),
        };
        let h = kernels::fused_input(&x_t, &m.pose, audio, &m.fuse, &z)?;
        let (cos, sin) = rotary_tables(frames, 0, c.latent_dim / m.local.heads, &device);
        let h = kernels::cross_local(&h, &cos, &sin, m.local.heads, m.local.window)?;

        let mut seq = Tensor::cat(vec![z.unsqueeze_dim::<3>(1), h], 1); // [B, T+1, C]
        let q_len = frames + 1;
        let n_run = if memory_only { self.layers.len() - 1 } else { self.layers.len() };
        let mut inputs = Vec::with_capacity(self.layers.len());
        match c.global_attention {
            GlobalAttention::Rotary => {
                let (cos, sin) = rotary_tables(q_len, 0, c.head_dim, &device);
                seq = merge_heads(rotary(split_heads(seq, c.n_heads), &cos, &sin));
                for layer in &self.layers[..n_run] {
                    inputs.push(seq.clone());
                    seq = layer.forward_vanilla(&seq)?;
                }
            }
            GlobalAttention::TransformerXl => {
                let mem = cond.memory.as_ref().filter(|m| !m.is_empty());
                let m_len = mem.map(|m| m.len()).unwrap_or(0);
                let cached = prepared.filter(|p| p.layers.len() == self.layers.len() && p.mem_len == m_len);
                let rel = match cached {
                    Some(_) => None,
                    None => Some(relative_encodings(q_len, m_len + q_len, c.latent_dim, &device)),
                };
                for (l, layer) in self.layers[..n_run].iter().enumerate() {
                    inputs.push(seq.clone());
                    seq = match (cached, &rel) {
                        (Some(p), _) => layer.forward(&seq, &p.layers[l])?,
                        (None, Some(rel)) => layer.forward_uncached(&seq, mem.map(|m| &m.layers[l]), rel)?,
                        (None, None) => return None,
                    };
                }
                if memory_only {
                    inputs.push(seq.clone());
                }
            }
        }
        if memory_only {
            return Some((None, inputs));
        }
        let out = kernels::linear(&seq.slice_dim(1, 1..q_len), &m.out)?;
        Some((Some(out), inputs))
    }
}

impl Denoise for CpuDenoiser {
    type Cond = BodyCond;
    type Prepared = CpuPrepared;

    fn prepare(&self, cond: &BodyCond) -> CpuPrepared {
        let m = &self.model;
        let c = &m.config;
        let device = cond.audio.device();
        let frames = cond.audio.dims()[1];
        let mem = cond.memory.as_ref().filter(|m| !m.is_empty());
        let mem_len = mem.map(|m| m.len()).unwrap_or(0);
        let layers = match c.global_attention {
            GlobalAttention::Rotary => Vec::new(),
            GlobalAttention::TransformerXl => {
                let rel = relative_encodings(frames + 1, mem_len + frames + 1, c.latent_dim, &device);
                self.layers
                    .iter()
                    .enumerate()
                    .map(|(l, layer)| layer.prepare(mem.map(|m| &m.layers[l]), &rel, cond.batch()))
                    .collect::<Option<Vec<_>>>()
                    .unwrap_or_default()
            }
        };
        CpuPrepared { cond: cond.clone(), z_static: m.z_static(cond), audio: m.audio_embedding(cond), layers, mem_len }
    }

    fn denoise(&self, x_t: Tensor<3>, t: &[usize], p: &CpuPrepared) -> Tensor<3> {
        match self.trunk(x_t.clone(), t, &p.cond, Some(p), false) {
            Some((Some(out), _)) => out,
            _ => self.model.forward(x_t, t, &p.cond).x0,
        }
    }
}

impl BodyNetwork for CpuDenoiser {
    fn config(&self) -> &BodyDenoiserConfig {
        &self.model.config
    }

    fn memory(&self, x0: Tensor<3>, cond: &BodyCond) -> Option<Memory> {
        if self.model.config.global_attention != GlobalAttention::TransformerXl {
            return None;
        }
        let b = x0.dims()[0];
        match self.trunk(x0.clone(), &vec![0; b], cond, None, true) {
            Some((_, inputs)) => self.model.memory_from(inputs, cond.memory.as_ref()),
            None => self.model.memory(x0, cond),
        }
    }
}

#[cfg(test)]
mod tests;
