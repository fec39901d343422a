//! VQ-VAE motion fusion (SPEC §7, paper §2.2.3): face F₀ `[B,T,51]` and body B₀ `[B,T,D]` →
//! two conv encoders → a shared codebook → a joint decoder → full motion M̂₀ `[B,T,D+51]`
//! (columns `0..D` body, `D..D+51` face: [`split_motion`]).
//!
//! ```text
//! z_f = E_f(F₀), z_b = E_b(B₀)                     [B, T/d_vq, C'']            eq. 7, 8
//!   E: conv3 C → ReLU → log2(d_vq) × (conv4 stride 2 → res blocks) → conv3 C''
//! z_q = argmin_{u ∈ U} ‖z − u‖₂ per position, straight-through z + sg[z_q − z]  eq. 9, 10
//! M̂₀ = D_vq(z_qf, z_qb)                                                          eq. 11
//!   D: concat channels (2C'') → conv3 C → log2(d_vq) × (res blocks → nearest ×2 → conv3)
//!      → conv3 → ReLU → conv3 (D+51)
//! res block (dilation δ): x + conv1(ReLU(conv3_δ(ReLU(x)))), δ = 1, 3, 9, …
//! ```
//! Loss (eq. 18) `L = L_rec + L_vq_f + L_vq_b + L_con`, in [`VqVae::loss`]:
//! - `L_rec = ‖M̂−M‖₁ + α₁‖ΔM̂−ΔM‖₁ + α₂‖Δ²M̂−Δ²M‖₁` (eq. 12); Δ is the first difference along
//!   time; each ‖·‖₁ is the mean absolute error over all elements (PyTorch `l1_loss`).
//!   `rec_loss = SmoothL1 { β }` replaces `|e|` by PyTorch's `smooth_l1_loss` (`e²/2β` below β,
//!   `|e| − β/2` above), the default of T2M-GPT's motion VQ-VAE. Why the tiny preset uses it
//!   (β = 1): a channel that sits exactly at one value most of the time (a blendshape at 0 between
//!   lip rounds or blinks) has its L1-optimal constant at that value, and every frame near it
//!   pushes back with a full ±1 gradient, so under L1 the network never starts to encode it. On
//!   the synthetic corpus the tiny VQ-VAE, even without quantisation and with 4× the width,
//!   kept mouthPucker, mouthFunnel, mouthClose, mouthStretch and the blinks at that constant
//!   (error/variance 1.0-1.3 from 400 to 2000 steps); smooth L1 learned them (0.02-0.04 without
//!   quantisation, 800 steps). The paper preset keeps L1.
//! - `L_vq = ‖sg[z]−z_q‖² + β‖z−sg[z_q]‖²` per stream (eq. 13, 14), each term the mean squared
//!   error over all elements (PyTorch `mse_loss`, as VQ-VAE implementations do); the first term
//!   trains the codebook, the second (commitment, β_f = β_b = 0.1) the encoder.
//! - `L_con = λ_pos·L⁺ + λ_neg·L⁻` (eq. 15-17) on the quantized (straight-through) features:
//!   `L⁺ = mean_j ‖z_qf[b_j,l_j] − z_qb[b_j,l_j]‖²` over `N_pos` positions (b, l) drawn
//!   uniformly with replacement; `L⁻ = mean_j max(0, m − ‖z_qf[b_j,l_j] − z_qb[b'_j,l_j]‖)²`
//!   over `N_neg` draws with `b'_j ≠ b_j` drawn uniformly among the other samples of the batch
//!   (same temporal position). Norms are Euclidean over the channel axis (sum, not mean), as the
//!   equations write them; `‖·‖` is computed as `sqrt(·+1e-8)` so a zero distance (both streams
//!   on one code) has a finite gradient. With a batch of one sample `L⁻ = 0`. The draws come
//!   from the caller's RNG, so the loss is deterministic for a seed.
//!
//! Codebooks: `shared_codebook = true` quantizes both streams with one codebook U (the paper);
//! `false` gives each stream its own ("− shared codebook", table 3). `use_vq = false` removes
//! quantization (a plain autoencoder, no codebook, L_vq = 0). The paper's "− VQVAE" row uses no
//! fusion network at all (F̂ and B̂ are concatenated): that is the generation pipeline's switch,
//! not this network's. Codes are initialised `U(−1/K, 1/K)` (K = codebook size).
//!
//! Dead-code restart ([`CodebookMonitor`], [`VqVae::restart_dead_codes`]): a code that no
//! position of any batch selected during the last `restart_after` observed steps is replaced by
//! a random encoder output of the current batch (from the stream(s) that use that codebook), and
//! counted. The monitor also reports usage and perplexity `exp(−Σ p_k ln p_k)` (`p_k` = share of
//! positions on code k since the last [`CodebookMonitor::reset_counts`]).
//!
//! Sequence lengths: training windows must have `T` divisible by `d_vq` ([`VqVae::forward`]);
//! [`VqVae::fuse`] accepts any `T ≥ 1` (it repeats the last frame up to a multiple and crops).
//!
//! API:
//! - `VqVaeConfig::{paper(), tiny()}`, `.validate()`, `.init(&device) -> VqVae`, `.motion_dim()`
//! - `VqVae::forward(&self, face [B,T,F], body [B,T,D]) -> VqVaeOutput`
//! - `VqVae::loss(&self, &VqVaeOutput, target [B,T,D+F], &mut impl Rng) -> VqVaeLoss`;
//!   `VqVae::loss_weighted(.., Some(&w [D+F]), ..)` weighs each channel inside L_rec
//!   (`VqVaeLoss::breakdown() -> LossBreakdown` with f32 values for logging)
//! - `VqVae::fuse(&self, face, body) -> [B,T,D+F]` (inference, any T), `split_motion(m, D)`
//! - `CodebookMonitor::new(&config)`, `.observe(&out)`, `.report() -> Vec<CodebookReport>`,
//!   `.reset_counts()`; `VqVae::restart_dead_codes(self, &mut monitor, &out, &mut rng) -> (VqVae, usize)`
//! - `VqVae::save(&self, &config, dir)`, `VqVae::load(dir, &device)`, `VqVae::load_with_config`

use std::path::Path;

use burn::module::Param;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::PaddingConfig1d;
use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::{Distribution, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError};
use crate::face::ModelError;

/// Hyperparameters of the VQ-VAE and its loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VqVaeConfig {
    /// Face channels per frame (51 ARKit weights).
    pub face_dim: usize,
    /// Body channels per frame (453 for the 6D representation).
    pub body_dim: usize,
    /// Hidden channels of encoders and decoder (paper 512).
    pub channels: usize,
    /// Temporal downsampling d_vq (paper 2; a power of two).
    pub downsample: usize,
    /// Residual blocks per resolution stage (paper silent; 2).
    pub res_blocks: usize,
    /// Number of codes K (paper 512).
    pub codebook_size: usize,
    /// Code width C'' (paper 512).
    pub code_dim: usize,
    /// Commitment weights β_f, β_b (paper 0.1).
    pub beta_face: f64,
    pub beta_body: f64,
    /// Velocity and acceleration weights α₁, α₂ of L_rec (paper 1).
    pub alpha_vel: f64,
    pub alpha_acc: f64,
    /// Contrastive weights λ_pos, λ_neg (paper 0.5).
    pub lambda_pos: f64,
    pub lambda_neg: f64,
    /// Margin m of L⁻ (default 1.0).
    pub margin: f64,
    /// Pairs drawn for L⁺ and L⁻ (paper 1024 each).
    pub n_pos: usize,
    pub n_neg: usize,
    /// One codebook for both streams (paper) or one each (ablation "− shared codebook").
    pub shared_codebook: bool,
    /// Quantize at all (false: plain autoencoder ablation).
    pub use_vq: bool,
    /// Dead-code restart: codes unused for this many observed steps are re-initialised (0: off).
    pub restart_after: usize,
    /// Norm of the three L_rec terms: the paper's L1 (default) or smooth L1 (module docs).
    #[serde(default)]
    pub rec_loss: RecLoss,
}

/// The elementwise penalty inside L_rec's three terms (eq. 12).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecLoss {
    /// `|e|` (the paper; PyTorch `l1_loss`).
    #[default]
    L1,
    /// `e²/(2β)` for `|e| < β`, else `|e| − β/2` (PyTorch `smooth_l1_loss`, as T2M-GPT's motion
    /// VQ-VAE uses by default).
    SmoothL1 { beta: f64 },
}

impl VqVaeConfig {
    /// The paper's setting (SPEC §7) for the 453-d body representation.
    pub fn paper() -> Self {
        Self {
            face_dim: 51,
            body_dim: 453,
            channels: 512,
            downsample: 2,
            res_blocks: 2,
            codebook_size: 512,
            code_dim: 512,
            beta_face: 0.1,
            beta_body: 0.1,
            alpha_vel: 1.0,
            alpha_acc: 1.0,
            lambda_pos: 0.5,
            lambda_neg: 0.5,
            margin: 1.0,
            n_pos: 1024,
            n_neg: 1024,
            shared_codebook: true,
            use_vq: true,
            restart_after: 100,
            rec_loss: RecLoss::L1,
        }
    }

    /// A small model for CPU tests. Width 64, 1024 codes of 32 dims: with 32 channels and 32
    /// codes of 16 dims (the first tiny preset) the fused face of the e2e test stayed at the mean
    /// face. Smooth L1 in L_rec (module docs). Dead codes restart after 20 unused steps (5
    /// restarted some code almost every step).
    ///
    /// Codebook size and λ_pos = λ_neg = 0.005 (the paper: 512 codes, λ 0.5), from the fusion's
    /// ceiling, the ground truth through the VQ-VAE alone (`eval --ablate-vqvae`, row "GT
    /// through the VQ-VAE"), on the demo's corpus (4 speakers × 60 takes, 1500 steps; test split
    /// of corpus seed 1, voices never heard; mean pose FGD 131.6, mean face L2 0.583; the
    /// fused row with the demo's diffusion at DDIM-10, whose own output scores FGD 7.8):
    ///
    /// | codes | λ | ceiling FGD | ceiling face L2 | fused FGD | fused face L2 |
    /// |---|---|---|---|---|---|
    /// | 128 | 0.05 (the old preset) | 23.5 | 0.372 | 34.2 | 0.468 |
    /// | 512 × 64 dims | 0.05 | | | 34.1 | 0.465 |
    /// | 128, no quantisation | 0.05 | | | 31.6 | 0.453 |
    /// | 128 | 0 | 22.4 | 0.289 | 31.4 | 0.417 |
    /// | 128 | 0.005 | 1.6 | 0.306 | 11.2 | 0.416 |
    /// | 1024 | 0 (seeds 0, 1) | 1.26 / 1.30 | 0.265 / 0.259 | 12.3 / 11.4 | 0.401 / 0.397 |
    /// | **1024** | **0.005** | **1.39** | **0.291** | **11.9** | **0.406** |
    /// | 2 × 512 (separate) | 0 | 1.15 | 0.281 | 11.4 | 0.404 |
    /// | none (a plain autoencoder) | 0 | 0.39 | 0.092 | 10.8 | 0.358 |
    ///
    /// L⁺ pulls the face and body codes of a position together; at λ 0.05 it erases what only
    /// one stream carries (the ceiling as bad as with λ 0 and 128 codes, where quantisation
    /// alone loses it and single runs swing between 1.6 and 22); with 1024 codes the ceiling is
    /// 17× better at λ 0 (two seeds) and at 0.005. λ 0.005 keeps the paper's term at a weight
    /// that does not erase. A wider model (128 channels, 2 residual blocks) or 6000 steps did not
    /// help the old preset (validation loss 0.103 / 0.112 against 0.089). Earlier (the e2e
    /// corpus, 128 codes, 1500-2000 steps) λ 0.5 / 0.05 / 0 gave the fused face L2 0.297 /
    /// 0.271 / 0.185 (out of sync 0.493) and the PCA-8 velocity CCA 0.50 / 0.64 / 0.42 (out of
    /// sync 0.43): some pull helped the body's timing there; not re-measured at 1024 codes.
    pub fn tiny() -> Self {
        Self {
            face_dim: 51,
            body_dim: 12,
            channels: 64,
            downsample: 2,
            res_blocks: 1,
            codebook_size: 1024,
            code_dim: 32,
            n_pos: 64,
            n_neg: 64,
            restart_after: 20,
            rec_loss: RecLoss::SmoothL1 { beta: 1.0 },
            lambda_pos: 0.005,
            lambda_neg: 0.005,
            ..Self::paper()
        }
    }

    /// Channels of the fused motion: `body_dim + face_dim`.
    pub fn motion_dim(&self) -> usize {
        self.body_dim + self.face_dim
    }

    fn stages(&self) -> usize {
        self.downsample.trailing_zeros() as usize
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: &str| Err(ModelError::Config(format!("VQ-VAE: {m}")));
        if self.face_dim == 0 || self.body_dim == 0 || self.channels == 0 || self.code_dim == 0 {
            return bad("face_dim, body_dim, channels and code_dim must be positive");
        }
        if !self.downsample.is_power_of_two() {
            return bad("downsample must be a power of two (1, 2, 4, ...)");
        }
        if self.use_vq && self.codebook_size == 0 {
            return bad("codebook_size must be positive");
        }
        let w = [self.beta_face, self.beta_body, self.alpha_vel, self.alpha_acc, self.lambda_pos, self.lambda_neg, self.margin];
        if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return bad("loss weights and margin must be finite and non-negative");
        }
        if let RecLoss::SmoothL1 { beta } = self.rec_loss {
            if !(beta.is_finite() && beta > 0.0) {
                return bad("smooth L1 beta must be finite and positive");
            }
        }
        let sizes = [self.face_dim, self.body_dim, self.channels, self.downsample, self.res_blocks, self.code_dim, self.n_pos, self.n_neg];
        if sizes.iter().any(|&v| v > crate::strict::MAX_WIDTH) || self.codebook_size > 1 << 20 {
            return bad(&format!(
                "a width or count beyond {} (codebook_size beyond 2^20): no network of that size fits a machine",
                crate::strict::MAX_WIDTH
            ));
        }
        let c = self.channels as u128;
        let params = (self.face_dim as u128 + self.body_dim as u128) * c * 8
            + (self.res_blocks as u128 + 2) * 16 * c * c
            + 2 * self.codebook_size as u128 * self.code_dim as u128;
        crate::strict::check_params(params).map_err(|m| ModelError::Config(format!("VQ-VAE: {m}")))?;
        Ok(())
    }

    /// Build the network (weights from the device's RNG: seed it with `device.seed(s)` first).
    /// Panics on an invalid config; [`VqVae::load`] validates first.
    pub fn init(&self, device: &Device) -> VqVae {
        self.validate().expect("VQ-VAE config");
        let n_books = match (self.use_vq, self.shared_codebook) {
            (false, _) => 0,
            (true, true) => 1,
            (true, false) => 2,
        };
        let k = self.codebook_size as f64;
        VqVae {
            encoder_face: Encoder::new(self, self.face_dim, device),
            encoder_body: Encoder::new(self, self.body_dim, device),
            codebooks: (0..n_books)
                .map(|_| Codebook {
                    codes: Param::from_tensor(Tensor::random(
                        [self.codebook_size, self.code_dim],
                        Distribution::Uniform(-1.0 / k, 1.0 / k),
                        device,
                    )),
                })
                .collect(),
            decoder: Decoder::new(self, device),
            body_dim: self.body_dim,
            face_dim: self.face_dim,
            downsample: self.downsample,
            beta_face: self.beta_face,
            beta_body: self.beta_body,
            alpha_vel: self.alpha_vel,
            alpha_acc: self.alpha_acc,
            lambda_pos: self.lambda_pos,
            lambda_neg: self.lambda_neg,
            margin: self.margin,
            n_pos: self.n_pos,
            n_neg: self.n_neg,
            rec_beta: match self.rec_loss {
                RecLoss::L1 => 0.0,
                RecLoss::SmoothL1 { beta } => beta,
            },
        }
    }
}

fn conv(c_in: usize, c_out: usize, k: usize, stride: usize, dilation: usize, device: &Device) -> Conv1d {
    let pad = if stride == 1 { dilation * (k - 1) / 2 } else { (k - stride) / 2 };
    Conv1dConfig::new(c_in, c_out, k)
        .with_stride(stride)
        .with_dilation(dilation)
        .with_padding(PaddingConfig1d::Explicit(pad, pad))
        .init(device)
}

/// `x + conv1(ReLU(conv3_δ(ReLU(x))))` on `[B, C, L]`.
#[derive(Module, Debug)]
pub struct ResBlock {
    pub conv1: Conv1d,
    pub conv2: Conv1d,
}

impl ResBlock {
    fn new(c: usize, dilation: usize, device: &Device) -> Self {
        Self { conv1: conv(c, c, 3, 1, dilation, device), conv2: conv(c, c, 1, 1, 1, device) }
    }
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x.clone() + self.conv2.forward(relu(self.conv1.forward(relu(x))))
    }
}

/// One downsampling stage of an encoder: strided conv, then residual blocks.
#[derive(Module, Debug)]
pub struct DownStage {
    pub down: Conv1d,
    pub blocks: Vec<ResBlock>,
}

/// E_f / E_b: `[B, T, in] → [B, T/d_vq, code_dim]`.
#[derive(Module, Debug)]
pub struct Encoder {
    pub conv_in: Conv1d,
    pub stages: Vec<DownStage>,
    pub conv_out: Conv1d,
}

impl Encoder {
    fn new(cfg: &VqVaeConfig, c_in: usize, device: &Device) -> Self {
        let c = cfg.channels;
        Self {
            conv_in: conv(c_in, c, 3, 1, 1, device),
            stages: (0..cfg.stages())
                .map(|_| DownStage {
                    down: conv(c, c, 4, 2, 1, device),
                    blocks: (0..cfg.res_blocks).map(|i| ResBlock::new(c, 3usize.pow(i as u32), device)).collect(),
                })
                .collect(),
            conv_out: conv(c, cfg.code_dim, 3, 1, 1, device),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let mut h = relu(self.conv_in.forward(x.swap_dims(1, 2)));
        for s in &self.stages {
            h = s.down.forward(h);
            for b in &s.blocks {
                h = b.forward(h);
            }
        }
        self.conv_out.forward(h).swap_dims(1, 2)
    }
}

/// One upsampling stage of the decoder: residual blocks, nearest ×2, conv.
#[derive(Module, Debug)]
pub struct UpStage {
    pub blocks: Vec<ResBlock>,
    pub conv: Conv1d,
}

/// D_vq: `([B,L,C''], [B,L,C'']) → [B, L·d_vq, D+F]`.
#[derive(Module, Debug)]
pub struct Decoder {
    pub conv_in: Conv1d,
    pub stages: Vec<UpStage>,
    pub conv_mid: Conv1d,
    pub conv_out: Conv1d,
}

impl Decoder {
    fn new(cfg: &VqVaeConfig, device: &Device) -> Self {
        let c = cfg.channels;
        Self {
            conv_in: conv(2 * cfg.code_dim, c, 3, 1, 1, device),
            stages: (0..cfg.stages())
                .map(|_| UpStage {
                    blocks: (0..cfg.res_blocks).rev().map(|i| ResBlock::new(c, 3usize.pow(i as u32), device)).collect(),
                    conv: conv(c, c, 3, 1, 1, device),
                })
                .collect(),
            conv_mid: conv(c, c, 3, 1, 1, device),
            conv_out: conv(c, cfg.motion_dim(), 3, 1, 1, device),
        }
    }

    pub fn forward(&self, zq_face: Tensor<3>, zq_body: Tensor<3>) -> Tensor<3> {
        let mut h = relu(self.conv_in.forward(Tensor::cat(vec![zq_face, zq_body], 2).swap_dims(1, 2)));
        for s in &self.stages {
            for b in &s.blocks {
                h = b.forward(h);
            }
            let [b, c, l] = h.dims();
            // nearest-neighbour ×2 along time
            h = h.unsqueeze_dim::<4>(3).repeat_dim(3, 2).reshape([b, c, 2 * l]);
            h = relu(s.conv.forward(h));
        }
        self.conv_out.forward(relu(self.conv_mid.forward(h))).swap_dims(1, 2)
    }
}

/// A codebook U: `codes [K, C'']`.
#[derive(Module, Debug)]
pub struct Codebook {
    pub codes: Param<Tensor<2>>,
}

/// Codebook and commitment terms of one stream (eq. 13/14 before weighting).
#[derive(Debug, Clone)]
pub struct VqTerms {
    /// `mse(sg[z], z_q)` (trains the codebook).
    pub codebook: Tensor<1>,
    /// `mse(z, sg[z_q])` (trains the encoder, weighted by β).
    pub commitment: Tensor<1>,
}

struct Quantized {
    st: Tensor<3>,
    codes: Tensor<2, Int>,
    terms: VqTerms,
}

impl Codebook {
    /// Nearest code by Euclidean distance for every position of `z [B, L, C'']` (eq. 9, 10).
    fn quantize(&self, z: Tensor<3>) -> Quantized {
        let [b, l, c] = z.dims();
        let flat = z.clone().reshape([b * l, c]);
        let u = self.codes.val();
        let zd = flat.clone().detach();
        let ud = u.clone().detach();
        // ‖z‖² − 2 z·u + ‖u‖²
        let dist = zd.clone().square().sum_dim(1) - zd.matmul(ud.clone().transpose()).mul_scalar(2.0) + ud.square().sum_dim(1).transpose();
        let idx = dist.argmin(1).reshape([b * l]);
        let zq = u.select(0, idx.clone()).reshape([b, l, c]);
        let terms = VqTerms {
            codebook: (zq.clone() - z.clone().detach()).square().mean(),
            commitment: (z.clone() - zq.clone().detach()).square().mean(),
        };
        Quantized { st: z.clone() + (zq - z).detach(), codes: idx.reshape([b, l]), terms }
    }
}

/// Everything the forward pass computes (the loss, the monitor and the restart read it).
#[derive(Debug, Clone)]
pub struct VqVaeOutput {
    /// M̂₀ `[B, T, D+F]` (body columns first).
    pub motion: Tensor<3>,
    /// Encoder outputs z_f, z_b `[B, T/d_vq, C'']`.
    pub z_face: Tensor<3>,
    pub z_body: Tensor<3>,
    /// Quantized features (straight-through; equal to z when `use_vq = false`).
    pub zq_face: Tensor<3>,
    pub zq_body: Tensor<3>,
    /// Chosen code per position `[B, T/d_vq]` (None without VQ).
    pub codes_face: Option<Tensor<2, Int>>,
    pub codes_body: Option<Tensor<2, Int>>,
    pub vq_face: Option<VqTerms>,
    pub vq_body: Option<VqTerms>,
}

/// The weighted loss (eq. 18) and its parts (each already weighted as it enters the total).
#[derive(Debug, Clone)]
pub struct VqVaeLoss {
    pub total: Tensor<1>,
    /// ‖M̂−M‖₁
    pub rec_pos: Tensor<1>,
    /// α₁‖ΔM̂−ΔM‖₁
    pub rec_vel: Tensor<1>,
    /// α₂‖Δ²M̂−Δ²M‖₁
    pub rec_acc: Tensor<1>,
    /// L_vq_f, L_vq_b (codebook + β·commitment)
    pub vq_face: Tensor<1>,
    pub vq_body: Tensor<1>,
    /// λ_pos·L⁺, λ_neg·L⁻
    pub con_pos: Tensor<1>,
    pub con_neg: Tensor<1>,
}

/// Host copies of the loss terms, for logs and CSV curves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossBreakdown {
    pub total: f32,
    pub rec_pos: f32,
    pub rec_vel: f32,
    pub rec_acc: f32,
    pub vq_face: f32,
    pub vq_body: f32,
    pub con_pos: f32,
    pub con_neg: f32,
}

impl VqVaeLoss {
    pub fn breakdown(&self) -> LossBreakdown {
        let f = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        LossBreakdown {
            total: f(&self.total),
            rec_pos: f(&self.rec_pos),
            rec_vel: f(&self.rec_vel),
            rec_acc: f(&self.rec_acc),
            vq_face: f(&self.vq_face),
            vq_body: f(&self.vq_body),
            con_pos: f(&self.con_pos),
            con_neg: f(&self.con_neg),
        }
    }
}

/// The VQ-VAE fusion network.
#[derive(Module, Debug)]
pub struct VqVae {
    pub encoder_face: Encoder,
    pub encoder_body: Encoder,
    /// 0 (no VQ), 1 (shared) or 2 (face, body) codebooks.
    pub codebooks: Vec<Codebook>,
    pub decoder: Decoder,
    body_dim: usize,
    face_dim: usize,
    downsample: usize,
    beta_face: f64,
    beta_body: f64,
    alpha_vel: f64,
    alpha_acc: f64,
    lambda_pos: f64,
    lambda_neg: f64,
    margin: f64,
    n_pos: usize,
    n_neg: usize,
    /// β of smooth L1 in L_rec; 0 for the plain L1 ([`RecLoss`]).
    rec_beta: f64,
}

/// `x[:, 1:] − x[:, :−1]` of `[B, T, C]` motion: its velocity per frame.
pub fn frame_diff(x: Tensor<3>) -> Tensor<3> {
    let [b, t, c] = x.dims();
    x.clone().slice([0..b, 1..t, 0..c]) - x.slice([0..b, 0..t - 1, 0..c])
}

/// `(body [B,T,D], face [B,T,F])` from fused motion `[B,T,D+F]` (body columns first).
pub fn split_motion(motion: Tensor<3>, body_dim: usize) -> (Tensor<3>, Tensor<3>) {
    let [b, t, c] = motion.dims();
    (motion.clone().slice([0..b, 0..t, 0..body_dim]), motion.slice([0..b, 0..t, body_dim..c]))
}

impl VqVae {
    /// Check `face [B,T,F]`, `body [B,T,D]`; `need_multiple`: T must be divisible by d_vq.
    pub fn check_inputs(&self, face: [usize; 3], body: [usize; 3], need_multiple: bool) -> Result<(), ModelError> {
        if face[2] != self.face_dim || body[2] != self.body_dim {
            return Err(ModelError::Shape(format!(
                "VQ-VAE expects face [B,T,{}] and body [B,T,{}], got {face:?} and {body:?}",
                self.face_dim, self.body_dim
            )));
        }
        if face[..2] != body[..2] || face[0] == 0 || face[1] == 0 {
            return Err(ModelError::Shape(format!("face {face:?} and body {body:?} must share a non-empty batch and length")));
        }
        if need_multiple && !face[1].is_multiple_of(self.downsample) {
            return Err(ModelError::Shape(format!(
                "sequence length {} is not a multiple of the downsampling {}",
                face[1], self.downsample
            )));
        }
        Ok(())
    }

    /// Training forward pass. `T` must be divisible by d_vq (panics otherwise, see
    /// [`Self::check_inputs`]; [`Self::fuse`] handles any length).
    pub fn forward(&self, face: Tensor<3>, body: Tensor<3>) -> VqVaeOutput {
        if let Err(e) = self.check_inputs(face.dims(), body.dims(), true) {
            panic!("{e}");
        }
        let z_face = self.encoder_face.forward(face);
        let z_body = self.encoder_body.forward(body);
        let (qf, qb) = match self.codebooks.len() {
            0 => (None, None),
            1 => (Some(self.codebooks[0].quantize(z_face.clone())), Some(self.codebooks[0].quantize(z_body.clone()))),
            _ => (Some(self.codebooks[0].quantize(z_face.clone())), Some(self.codebooks[1].quantize(z_body.clone()))),
        };
        let unpack = |q: Option<Quantized>, z: &Tensor<3>| match q {
            Some(q) => (q.st, Some(q.codes), Some(q.terms)),
            None => (z.clone(), None, None),
        };
        let (zq_face, codes_face, vq_face) = unpack(qf, &z_face);
        let (zq_body, codes_body, vq_body) = unpack(qb, &z_body);
        let motion = self.decoder.forward(zq_face.clone(), zq_body.clone());
        VqVaeOutput { motion, z_face, z_body, zq_face, zq_body, codes_face, codes_body, vq_face, vq_body }
    }

    /// Inference: fused motion `[B,T,D+F]` for any `T ≥ 1` (the last frame is repeated up to a
    /// multiple of d_vq, the output cropped back to T). Panics on mismatched shapes.
    pub fn fuse(&self, face: Tensor<3>, body: Tensor<3>) -> Tensor<3> {
        if let Err(e) = self.check_inputs(face.dims(), body.dims(), false) {
            panic!("{e}");
        }
        let [b, t, _] = face.dims();
        let pad = (self.downsample - t % self.downsample) % self.downsample;
        let extend = |x: Tensor<3>| {
            if pad == 0 {
                return x;
            }
            let c = x.dims()[2];
            let last = x.clone().slice([0..b, t - 1..t, 0..c]).repeat_dim(1, pad);
            Tensor::cat(vec![x, last], 1)
        };
        let m = self.forward(extend(face), extend(body)).motion;
        let c = m.dims()[2];
        m.slice([0..b, 0..t, 0..c])
    }

    /// The training loss (eq. 18) against the normalised target `M₀ = [body ‖ face]`.
    pub fn loss<R: Rng + ?Sized>(&self, out: &VqVaeOutput, target: Tensor<3>, rng: &mut R) -> VqVaeLoss {
        self.loss_weighted(out, target, None, rng)
    }

    /// [`Self::loss`] with per-channel weights `w [D+F]` inside every ‖·‖₁ of L_rec:
    /// `mean_{b,t,c} w_c·|M̂−M|` (and likewise for Δ, Δ²); `None` or all-ones weights give
    /// exactly [`Self::loss`]. The trainer uses them to measure the face in its own units
    /// (module docs of `unigesture_train::tasks::vqvae`).
    pub fn loss_weighted<R: Rng + ?Sized>(
        &self,
        out: &VqVaeOutput,
        target: Tensor<3>,
        weights: Option<&Tensor<1>>,
        rng: &mut R,
    ) -> VqVaeLoss {
        assert_eq!(out.motion.dims(), target.dims(), "VQ-VAE target shape");
        let device = target.device();
        let zero = || Tensor::<1>::zeros([1], &device);
        let w = weights.map(|w| {
            assert_eq!(w.dims(), [target.dims()[2]], "VQ-VAE loss weights: one per channel");
            w.clone().reshape([1, 1, target.dims()[2]])
        });
        let beta = self.rec_beta;
        let l1w = |a: Tensor<3>, b: Tensor<3>| {
            let e = match beta > 0.0 {
                false => (a - b).abs(),
                true => {
                    let e = (a - b).abs();
                    let small = e.clone().lower_elem(beta);
                    let quad = e.clone().square().div_scalar(2.0 * beta);
                    quad.mask_where(small.bool_not(), e.sub_scalar(beta / 2.0))
                }
            };
            match &w {
                Some(w) => (e * w.clone()).mean(),
                None => e.mean(),
            }
        };
        let pred = out.motion.clone();
        let rec_pos = l1w(pred.clone(), target.clone());
        let t = target.dims()[1];
        let rec_vel = if t > 1 { l1w(frame_diff(pred.clone()), frame_diff(target.clone())).mul_scalar(self.alpha_vel) } else { zero() };
        let rec_acc =
            if t > 2 { l1w(frame_diff(frame_diff(pred)), frame_diff(frame_diff(target))).mul_scalar(self.alpha_acc) } else { zero() };
        let vq = |terms: &Option<VqTerms>, beta: f64| match terms {
            Some(v) => v.codebook.clone() + v.commitment.clone().mul_scalar(beta),
            None => zero(),
        };
        let vq_face = vq(&out.vq_face, self.beta_face);
        let vq_body = vq(&out.vq_body, self.beta_body);
        let (con_pos, con_neg) = self.contrastive(&out.zq_face, &out.zq_body, rng);
        let total =
            rec_pos.clone() + rec_vel.clone() + rec_acc.clone() + vq_face.clone() + vq_body.clone() + con_pos.clone() + con_neg.clone();
        VqVaeLoss { total, rec_pos, rec_vel, rec_acc, vq_face, vq_body, con_pos, con_neg }
    }

    /// `(λ_pos·L⁺, λ_neg·L⁻)` (eq. 15-17, pair draws in the module docs).
    fn contrastive<R: Rng + ?Sized>(&self, zf: &Tensor<3>, zb: &Tensor<3>, rng: &mut R) -> (Tensor<1>, Tensor<1>) {
        let [b, l, c] = zf.dims();
        let device = zf.device();
        let zf = zf.clone().reshape([b * l, c]);
        let zb = zb.clone().reshape([b * l, c]);
        let ints = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), &device);
        let pos = if self.n_pos > 0 && self.lambda_pos > 0.0 {
            let i: Vec<i64> = (0..self.n_pos).map(|_| rng.random_range(0..b * l) as i64).collect();
            let i = ints(i);
            let d2 = (zf.clone().select(0, i.clone()) - zb.clone().select(0, i)).square().sum_dim(1);
            d2.mean().mul_scalar(self.lambda_pos)
        } else {
            Tensor::zeros([1], &device)
        };
        let neg = if b > 1 && self.n_neg > 0 && self.lambda_neg > 0.0 {
            let mut i = Vec::with_capacity(self.n_neg);
            let mut k = Vec::with_capacity(self.n_neg);
            for _ in 0..self.n_neg {
                let (s, p) = (rng.random_range(0..b), rng.random_range(0..l));
                let other = (s + 1 + rng.random_range(0..b - 1)) % b;
                i.push((s * l + p) as i64);
                k.push((other * l + p) as i64);
            }
            let d2 = (zf.select(0, ints(i)) - zb.select(0, ints(k))).square().sum_dim(1);
            let hinge = relu(d2.add_scalar(1e-8).sqrt().neg().add_scalar(self.margin));
            hinge.square().mean().mul_scalar(self.lambda_neg)
        } else {
            Tensor::zeros([1], &device)
        };
        (pos, neg)
    }

    /// Re-initialise codes unused for `restart_after` observed steps with random encoder outputs
    /// of `out` (see the module docs). Call after [`CodebookMonitor::observe`] on the same `out`.
    /// Returns the model and the number of codes restarted this call.
    pub fn restart_dead_codes<R: Rng + ?Sized>(mut self, monitor: &mut CodebookMonitor, out: &VqVaeOutput, rng: &mut R) -> (Self, usize) {
        if monitor.restart_after == 0 || self.codebooks.is_empty() {
            return (self, 0);
        }
        let host = |z: &Tensor<3>| -> (Vec<f32>, usize) {
            let [_, _, c] = z.dims();
            (z.clone().detach().into_data().try_to_vec_as::<f32>().expect("encoder output to host"), c)
        };
        let (face, c) = host(&out.z_face);
        let (body, _) = host(&out.z_body);
        let mut total = 0;
        let n_books = self.codebooks.len();
        for (bi, book) in self.codebooks.iter_mut().enumerate() {
            let dead = monitor.dead_codes(bi);
            if dead.is_empty() {
                continue;
            }
            let mut pool: Vec<&[f32]> = Vec::new();
            if n_books == 1 || bi == 0 {
                pool.extend(face.chunks_exact(c));
            }
            if n_books == 1 || bi == 1 {
                pool.extend(body.chunks_exact(c));
            }
            let codes = book.codes.val();
            let [k, _] = codes.dims();
            let device = codes.device();
            let mut data = codes.detach().into_data().try_to_vec_as::<f32>().expect("codebook to host");
            for &code in &dead {
                let src = pool[rng.random_range(0..pool.len())];
                data[code * c..(code + 1) * c].copy_from_slice(src);
            }
            let fresh = Tensor::<2>::from_data(TensorData::new(data, [k, c]), &device);
            let p = std::mem::replace(&mut book.codes, Param::from_tensor(Tensor::zeros([1, 1], &device)));
            book.codes = p.map(|old| {
                let req = old.is_require_grad();
                fresh.set_require_grad(req)
            });
            monitor.revived(bi, &dead);
            total += dead.len();
        }
        (self, total)
    }

    /// Write `dir/config.json` + `dir/model.safetensors`.
    pub fn save(&self, config: &VqVaeConfig, dir: &Path) -> Result<(), CheckpointError> {
        checkpoint::save(dir, config, self)
    }

    /// Load a folder written by [`VqVae::save`].
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, VqVaeConfig), CheckpointError> {
        let config: VqVaeConfig = checkpoint::load_config(dir)?;
        let model = Self::load_with_config(dir, &config, device)?;
        Ok((model, config))
    }

    /// Apply the weights of `dir` to a network built from `config` (error if they do not fit).
    pub fn load_with_config(dir: &Path, config: &VqVaeConfig, device: &Device) -> Result<Self, CheckpointError> {
        config.validate().map_err(|e| CheckpointError::Config { path: dir.join(checkpoint::CONFIG_FILE), source: e.into() })?;
        checkpoint::load_weights(config.init(device), dir)
    }
}

/// Usage of one codebook.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodebookReport {
    /// "shared", "face" or "body".
    pub name: String,
    pub size: usize,
    /// Codes selected at least once since the last reset of the counts.
    pub used: usize,
    /// `exp(−Σ p ln p)` over those selections (1 = one code, `size` = uniform).
    pub perplexity: f64,
    /// Codes currently unused for at least `restart_after` observed steps.
    pub dead: usize,
    /// Codes restarted since the monitor was created.
    pub restarts: u64,
}

/// Host-side bookkeeping of code usage for reports and dead-code restart. Serde, so a trainer
/// can store it with a checkpoint and resume with the same restart timers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodebookMonitor {
    names: Vec<String>,
    size: usize,
    restart_after: usize,
    step: u64,
    counts: Vec<Vec<u64>>,
    last_used: Vec<Vec<u64>>,
    restarts: Vec<u64>,
}

impl CodebookMonitor {
    pub fn new(config: &VqVaeConfig) -> Self {
        let names: Vec<String> = match (config.use_vq, config.shared_codebook) {
            (false, _) => vec![],
            (true, true) => vec!["shared".into()],
            (true, false) => vec!["face".into(), "body".into()],
        };
        let n = names.len();
        let k = config.codebook_size;
        Self {
            names,
            size: k,
            restart_after: config.restart_after,
            step: 0,
            counts: vec![vec![0; k]; n],
            last_used: vec![vec![0; k]; n],
            restarts: vec![0; n],
        }
    }

    /// Steps observed so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Count the codes chosen in one training step.
    pub fn observe(&mut self, out: &VqVaeOutput) {
        self.step += 1;
        let ids = |t: &Option<Tensor<2, Int>>| -> Vec<usize> {
            t.as_ref()
                .map(|t| t.clone().into_data().try_to_vec_as::<i64>().expect("codes to host"))
                .unwrap_or_default()
                .into_iter()
                .map(|i| i as usize)
                .collect()
        };
        let (f, b) = (ids(&out.codes_face), ids(&out.codes_body));
        let streams: Vec<(usize, Vec<usize>)> = match self.names.len() {
            0 => vec![],
            1 => vec![(0, f), (0, b)],
            _ => vec![(0, f), (1, b)],
        };
        for (book, ids) in streams {
            for i in ids {
                self.counts[book][i] += 1;
                self.last_used[book][i] = self.step;
            }
        }
    }

    /// Codes of codebook `book` unused for at least `restart_after` observed steps.
    pub fn dead_codes(&self, book: usize) -> Vec<usize> {
        if self.restart_after == 0 || self.step < self.restart_after as u64 {
            return vec![];
        }
        let limit = self.step - self.restart_after as u64;
        (0..self.size).filter(|&k| self.last_used[book][k] <= limit).collect()
    }

    fn revived(&mut self, book: usize, codes: &[usize]) {
        for &k in codes {
            self.last_used[book][k] = self.step;
        }
        self.restarts[book] += codes.len() as u64;
    }

    /// Forget the usage counts (e.g. at each epoch); restart timers and totals are kept.
    pub fn reset_counts(&mut self) {
        for c in &mut self.counts {
            c.iter_mut().for_each(|v| *v = 0);
        }
    }

    /// One report per codebook (empty without VQ).
    pub fn report(&self) -> Vec<CodebookReport> {
        (0..self.names.len())
            .map(|b| {
                let total: u64 = self.counts[b].iter().sum();
                let entropy: f64 = self.counts[b]
                    .iter()
                    .filter(|&&c| c > 0)
                    .map(|&c| {
                        let p = c as f64 / total as f64;
                        -p * p.ln()
                    })
                    .sum();
                CodebookReport {
                    name: self.names[b].clone(),
                    size: self.size,
                    used: self.counts[b].iter().filter(|&&c| c > 0).count(),
                    perplexity: if total > 0 { entropy.exp() } else { 0.0 },
                    dead: self.dead_codes(b).len(),
                    restarts: self.restarts[b],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::face::tests::params_without_grad;
    use burn::optim::{AdamConfig, GradientsParams};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Smooth, structured motion: sums of sinusoids with per-sample phases.
    fn motion(cfg: &VqVaeConfig, b: usize, t: usize, device: &Device) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
        let d = cfg.motion_dim();
        let mut v = Vec::with_capacity(b * t * d);
        for s in 0..b {
            for f in 0..t {
                for c in 0..d {
                    let w = 0.1 + 0.05 * (c % 7) as f32;
                    let ph = s as f32 * 1.3 + c as f32 * 0.7;
                    v.push((w * f as f32 + ph).sin() * (1.0 + 0.1 * (c % 3) as f32));
                }
            }
        }
        let m = Tensor::<1>::from_floats(v.as_slice(), device).reshape([b, t, d]);
        let (body, face) = split_motion(m.clone(), cfg.body_dim);
        (face, body, m)
    }

    #[test]
    fn shapes_for_every_variant() {
        let device = Device::flex();
        device.seed(1);
        for (shared, vq, books) in [(true, true, 1), (false, true, 2), (true, false, 0)] {
            let cfg = VqVaeConfig { shared_codebook: shared, use_vq: vq, ..VqVaeConfig::tiny() };
            let m = cfg.init(&device);
            assert_eq!(m.codebooks.len(), books);
            let (f, b, _) = motion(&cfg, 3, 16, &device);
            let out = m.forward(f.clone(), b.clone());
            assert_eq!(out.motion.dims(), [3, 16, cfg.motion_dim()]);
            assert_eq!(out.z_face.dims(), [3, 8, cfg.code_dim]);
            assert_eq!(out.codes_face.as_ref().map(|c| c.dims()), vq.then_some([3, 8]));
            // fuse handles an odd length
            let f7 = f.slice([0..3, 0..7, 0..cfg.face_dim]);
            let b7 = b.slice([0..3, 0..7, 0..cfg.body_dim]);
            assert_eq!(m.fuse(f7, b7).dims(), [3, 7, cfg.motion_dim()]);
        }
        let m = VqVaeConfig::tiny().init(&device);
        assert!(m.check_inputs([2, 15, 51], [2, 15, 12], true).is_err());
        assert!(m.check_inputs([2, 16, 50], [2, 16, 12], true).is_err());
        let mut bad = VqVaeConfig::tiny();
        bad.downsample = 3;
        assert!(bad.validate().is_err());
        // the paper preset builds and runs on a short window
        let p = VqVaeConfig::paper().init(&device);
        let out = p.forward(Tensor::zeros([1, 8, 51], &device), Tensor::zeros([1, 8, 453], &device));
        assert_eq!(out.motion.dims(), [1, 8, 504]);
        assert_eq!(out.zq_face.dims(), [1, 4, 512]);
        assert_eq!(p.codebooks[0].codes.dims(), [512, 512]);
    }

    #[test]
    fn quantization_picks_the_nearest_code() {
        let device = Device::flex();
        device.seed(2);
        let cfg = VqVaeConfig::tiny();
        let m = cfg.init(&device);
        let (f, b, _) = motion(&cfg, 2, 16, &device);
        let out = m.forward(f, b);
        let z: Vec<f32> = out.z_face.clone().into_data().try_to_vec_as::<f32>().unwrap();
        let u: Vec<f32> = m.codebooks[0].codes.val().into_data().try_to_vec_as::<f32>().unwrap();
        let ids: Vec<i64> = out.codes_face.unwrap().into_data().try_to_vec_as::<i64>().unwrap();
        let c = cfg.code_dim;
        for (p, &id) in ids.iter().enumerate() {
            let zp = &z[p * c..(p + 1) * c];
            let d = |k: usize| -> f32 { zp.iter().zip(&u[k * c..(k + 1) * c]).map(|(a, b)| (a - b).powi(2)).sum() };
            let best = (0..cfg.codebook_size).min_by(|&a, &b| d(a).partial_cmp(&d(b)).unwrap()).unwrap();
            assert!(d(id as usize) <= d(best) + 1e-5, "position {p}: code {id}, nearest {best}");
        }
        // the straight-through output equals the chosen codes in value
        let zq: Vec<f32> = out.zq_face.into_data().try_to_vec_as::<f32>().unwrap();
        for (p, &id) in ids.iter().enumerate() {
            for j in 0..c {
                assert!((zq[p * c + j] - u[id as usize * c + j]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn every_parameter_gets_gradient_including_the_codebooks() {
        let device = Device::flex().autodiff();
        device.seed(3);
        for shared in [true, false] {
            let cfg = VqVaeConfig { shared_codebook: shared, ..VqVaeConfig::tiny() };
            let m = cfg.init(&device);
            let (f, b, target) = motion(&cfg, 3, 16, &device);
            let out = m.forward(f, b);
            let loss = m.loss(&out, target, &mut ChaCha8Rng::seed_from_u64(0));
            let grads = loss.total.backward();
            assert_eq!(params_without_grad(&m, &grads), Vec::<String>::new(), "shared={shared}");
        }
    }

    #[test]
    fn loss_terms_follow_the_equations() {
        let device = Device::flex();
        device.seed(4);
        let cfg = VqVaeConfig { rec_loss: RecLoss::L1, ..VqVaeConfig::tiny() };
        let m = cfg.init(&device);
        let (f, b, target) = motion(&cfg, 2, 16, &device);
        let out = m.forward(f, b);
        let l = m.loss(&out, target.clone(), &mut ChaCha8Rng::seed_from_u64(7)).breakdown();
        let p: Vec<f32> = out.motion.clone().into_data().try_to_vec_as::<f32>().unwrap();
        let g: Vec<f32> = target.into_data().try_to_vec_as::<f32>().unwrap();
        let rec: f32 = p.iter().zip(&g).map(|(a, b)| (a - b).abs()).sum::<f32>() / p.len() as f32;
        assert!((l.rec_pos - rec).abs() < 1e-5);
        let sum = l.rec_pos + l.rec_vel + l.rec_acc + l.vq_face + l.vq_body + l.con_pos + l.con_neg;
        assert!((l.total - sum).abs() < 1e-4 * sum.abs().max(1.0));
        assert!(l.con_neg >= 0.0 && l.con_pos >= 0.0 && l.vq_face > 0.0);
        // same seed, same loss; the pair draws depend on the seed
        let again = m.loss(&out, out.motion.clone(), &mut ChaCha8Rng::seed_from_u64(7)).breakdown();
        let again2 = m.loss(&out, out.motion.clone(), &mut ChaCha8Rng::seed_from_u64(7)).breakdown();
        assert_eq!(again, again2);
        assert_eq!(again.rec_pos, 0.0);
    }

    #[test]
    fn weighted_and_smooth_l1_reconstruction_terms() {
        let device = Device::flex();
        device.seed(10);
        let beta = 0.5;
        let cfg = VqVaeConfig { rec_loss: RecLoss::SmoothL1 { beta }, ..VqVaeConfig::tiny() };
        let m = cfg.init(&device);
        let plain = VqVaeConfig { rec_loss: RecLoss::L1, ..VqVaeConfig::tiny() }.init(&device);
        let (f, b, target) = motion(&cfg, 2, 16, &device);
        let out = m.forward(f, b);
        let d = cfg.motion_dim();
        let w: Vec<f32> = (0..d).map(|c| 0.25 + (c % 5) as f32 * 0.4).collect();
        let wt = Tensor::<1>::from_floats(w.as_slice(), &device);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let l = m.loss_weighted(&out, target.clone(), Some(&wt), &mut rng).breakdown();
        let p: Vec<f32> = out.motion.clone().into_data().try_to_vec_as::<f32>().unwrap();
        let g: Vec<f32> = target.clone().into_data().try_to_vec_as::<f32>().unwrap();
        let huber = |e: f64| if e.abs() < beta { e * e / (2.0 * beta) } else { e.abs() - beta / 2.0 };
        let want: f64 =
            p.iter().zip(&g).enumerate().map(|(i, (a, b))| w[i % d] as f64 * huber((a - b) as f64)).sum::<f64>() / p.len() as f64;
        assert!((l.rec_pos as f64 - want).abs() < 1e-5 * want.max(1.0), "{} vs {want}", l.rec_pos);
        assert!(
            p.iter().zip(&g).any(|(a, b)| ((a - b) as f64).abs() < beta) && p.iter().zip(&g).any(|(a, b)| ((a - b) as f64).abs() > beta),
            "both branches"
        );
        // unit weights and L1 give exactly the unweighted paper loss
        let ones = Tensor::<1>::ones([d], &device);
        let out2 = plain.forward(split_motion(target.clone(), cfg.body_dim).1, split_motion(target.clone(), cfg.body_dim).0);
        let a = plain.loss(&out2, target.clone(), &mut ChaCha8Rng::seed_from_u64(4)).breakdown();
        let b1 = plain.loss_weighted(&out2, target, Some(&ones), &mut ChaCha8Rng::seed_from_u64(4)).breakdown();
        assert!((a.rec_pos - b1.rec_pos).abs() < 1e-6 && (a.rec_vel - b1.rec_vel).abs() < 1e-6 && (a.rec_acc - b1.rec_acc).abs() < 1e-6);
        let bad = VqVaeConfig { rec_loss: RecLoss::SmoothL1 { beta: 0.0 }, ..VqVaeConfig::tiny() };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn contrastive_terms_match_a_host_computation_of_eq_16_17() {
        let device = Device::flex();
        device.seed(9);
        // without VQ z_q = z is continuous, and a wide margin keeps every hinge active
        let cfg = VqVaeConfig { use_vq: false, margin: 3.0, n_pos: 40, n_neg: 40, ..VqVaeConfig::tiny() };
        let m = cfg.init(&device);
        let (f, b, target) = motion(&cfg, 3, 16, &device);
        let out = m.forward(f, b);
        let l = m.loss(&out, target, &mut ChaCha8Rng::seed_from_u64(11)).breakdown();
        let zf: Vec<f32> = out.zq_face.into_data().try_to_vec_as::<f32>().unwrap();
        let zb: Vec<f32> = out.zq_body.into_data().try_to_vec_as::<f32>().unwrap();
        let (bs, len, c) = (3, 8, cfg.code_dim);
        let d2 = |i: usize, k: usize| -> f64 { (0..c).map(|j| (zf[i * c + j] as f64 - zb[k * c + j] as f64).powi(2)).sum() };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut lp = 0.0;
        for _ in 0..cfg.n_pos {
            let i = rng.random_range(0..bs * len);
            lp += d2(i, i);
        }
        let mut ln = 0.0;
        for _ in 0..cfg.n_neg {
            let (s, p) = (rng.random_range(0..bs), rng.random_range(0..len));
            let o = (s + 1 + rng.random_range(0..bs - 1)) % bs;
            assert_ne!(o, s);
            ln += (cfg.margin - d2(s * len + p, o * len + p).sqrt()).max(0.0).powi(2);
        }
        let lp = cfg.lambda_pos * lp / cfg.n_pos as f64;
        let ln = cfg.lambda_neg * ln / cfg.n_neg as f64;
        assert!(ln > 0.0);
        assert!((l.con_pos as f64 - lp).abs() < 1e-4 * lp.max(1.0), "{} vs {lp}", l.con_pos);
        assert!((l.con_neg as f64 - ln).abs() < 1e-4 * ln.max(1.0), "{} vs {ln}", l.con_neg);
        assert_eq!((l.vq_face, l.vq_body), (0.0, 0.0));
    }

    #[test]
    fn one_batch_overfits() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let cfg = VqVaeConfig::tiny();
        let mut m = cfg.init(&device);
        let (f, b, target) = motion(&cfg, 4, 16, &device);
        let mut opt = AdamConfig::new().with_beta_1(0.5).with_beta_2(0.98).init();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut mon = CodebookMonitor::new(&cfg);
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..500 {
            let out = m.forward(f.clone(), b.clone());
            let loss = m.loss(&out, target.clone(), &mut rng);
            let rec = loss.rec_pos.clone().into_scalar::<f32>();
            first.get_or_insert(rec);
            last = rec;
            mon.observe(&out);
            let gp = GradientsParams::from_grads(loss.total.backward(), &m);
            m = opt.step(2e-3, m, gp);
            m = m.restart_dead_codes(&mut mon, &out, &mut rng).0;
        }
        let first = first.unwrap();
        assert!(last < first / 10.0, "reconstruction L1 {first} -> {last}");
        let r = &mon.report()[0];
        assert!(r.used > 1 && r.perplexity > 1.0, "{r:?}");
        assert!(r.restarts > 0, "the near-zero initial codebook needs restarts: {r:?}");
        // restarted codebooks stay trainable parameters
        let out = m.forward(f, b);
        let grads = m.loss(&out, target, &mut rng).total.backward();
        assert_eq!(params_without_grad(&m, &grads), Vec::<String>::new());
        let json = serde_json::to_string(&mon).unwrap();
        assert_eq!(serde_json::from_str::<CodebookMonitor>(&json).unwrap(), mon);
    }

    #[test]
    fn dead_codes_are_restarted_and_reported() {
        let device = Device::flex();
        device.seed(6);
        let cfg = VqVaeConfig { restart_after: 2, ..VqVaeConfig::tiny() };
        let mut m = cfg.init(&device);
        let (f, b, _) = motion(&cfg, 2, 16, &device);
        let mut mon = CodebookMonitor::new(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let out = m.forward(f.clone(), b.clone());
        mon.observe(&out);
        let before = mon.report()[0].clone();
        // the tiny initial codebook sits near 0: a few codes take every position
        assert!(before.used < cfg.codebook_size, "{before:?}");
        assert_eq!(before.dead, 0, "no code is dead before restart_after steps");
        let (m2, n0) = m.restart_dead_codes(&mut mon, &out, &mut rng);
        assert_eq!(n0, 0);
        m = m2;
        let out = m.forward(f.clone(), b.clone());
        mon.observe(&out);
        let dead = mon.report()[0].dead;
        assert!(dead > 0);
        let (m2, n) = m.restart_dead_codes(&mut mon, &out, &mut rng);
        assert_eq!(n, dead);
        m = m2;
        // revived codes are encoder outputs: more codes are chosen now
        mon.reset_counts();
        let out = m.forward(f, b);
        mon.observe(&out);
        let after = mon.report()[0].clone();
        assert!(after.used > before.used, "{before:?} -> {after:?}");
        assert_eq!(after.restarts, n as u64);
        assert_eq!(after.dead, 0);
    }

    #[test]
    fn separate_codebooks_are_independent() {
        let device = Device::flex();
        device.seed(7);
        let cfg = VqVaeConfig { shared_codebook: false, ..VqVaeConfig::tiny() };
        let m = cfg.init(&device);
        let mut mon = CodebookMonitor::new(&cfg);
        let (f, b, _) = motion(&cfg, 2, 16, &device);
        mon.observe(&m.forward(f, b));
        let r = mon.report();
        assert_eq!(r.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(), ["face", "body"]);
        let u0: Vec<f32> = m.codebooks[0].codes.val().into_data().try_to_vec_as::<f32>().unwrap();
        let u1: Vec<f32> = m.codebooks[1].codes.val().into_data().try_to_vec_as::<f32>().unwrap();
        assert_ne!(u0, u1);
        let none = VqVaeConfig { use_vq: false, ..VqVaeConfig::tiny() };
        assert!(CodebookMonitor::new(&none).report().is_empty());
    }

    #[test]
    fn save_load_and_wrong_config() {
        let device = Device::flex();
        device.seed(8);
        let dir = tempfile::tempdir().unwrap();
        let cfg = VqVaeConfig::tiny();
        let m = cfg.init(&device);
        m.save(&cfg, dir.path()).unwrap();
        let (m2, c2) = VqVae::load(dir.path(), &device).unwrap();
        assert_eq!(c2, cfg);
        let (f, b, _) = motion(&cfg, 1, 8, &device);
        let a: Vec<f32> = m.fuse(f.clone(), b.clone()).into_data().try_to_vec_as::<f32>().unwrap();
        let a2: Vec<f32> = m2.fuse(f, b).into_data().try_to_vec_as::<f32>().unwrap();
        assert_eq!(a, a2);
        for wrong in [
            VqVaeConfig { shared_codebook: false, ..cfg.clone() },
            VqVaeConfig { use_vq: false, ..cfg.clone() },
            VqVaeConfig { code_dim: 8, ..cfg.clone() },
            VqVaeConfig { body_dim: 13, ..cfg.clone() },
        ] {
            assert!(VqVae::load_with_config(dir.path(), &wrong, &device).is_err(), "{wrong:?}");
        }
    }
}
