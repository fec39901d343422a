//! The motion autoencoder behind the FGD metric (SPEC §8), GENEA / Yoon et al. style:
//! a conv encoder on windows of global joint positions → a latent vector; a conv decoder
//! reconstructs the window so the encoder can be trained without labels (`unigesture train fgd`,
//! on the train split). The metric (crates/eval) compares latent statistics of real and generated
//! windows: `FGD = ‖μ_r − μ_g‖² + tr(Σ_r + Σ_g − 2(Σ_r Σ_g)^½)`.
//!
//! ```text
//! x [N, W, 3J] → conv3 (c1) → LReLU → conv4/2 (c2) → LReLU → conv4/2 (c2) → LReLU
//!   → flatten (c2·⌊⌊W/2⌋/2⌋) → linear hidden → LReLU → linear latent            = encode(x)
//! latent → linear hidden → LReLU → linear (c2·⌈W/4⌉) → [nearest ×2 → conv3 → LReLU] × 2
//!   → conv3 (3J) → crop to W                                                  = reconstruction
//! ```
//! LReLU slope 0.2. Loss: MSE of the reconstruction ([`FgdAutoencoder::loss`]).
//!
//! Decisions:
//! - Window: 34 frames at 30 fps (≈1.13 s), the length of Yoon et al.'s (2020) FGD autoencoder
//!   that BEAT and the GENEA evaluations follow; any `W ≥ 4` works (the decoder crops).
//! - Input: per frame the global positions of all `J` joints, `[x₀,y₀,z₀, x₁,…]` (3J values),
//!   normalised by the train-split statistics saved next to the encoder (`stats::NormStats`);
//!   which joints and whether the root is made relative is the caller's choice, the same for real
//!   and generated motion. Latent 32.
//! - Sequences are cut into windows with a stride ([`windows_of`]); a sequence shorter than one
//!   window contributes none.
//!
//! API:
//! - `FgdConfig::{paper(), tiny()}`, `.validate()`, `.input_dim()`, `.init(&device) -> FgdAutoencoder`
//! - `FgdAutoencoder::encode(&self, windows [N,W,3J]) -> [N, latent]`
//! - `FgdAutoencoder::forward(&self, windows) -> FgdOutput { latent, recon }`, `::loss(recon, target)`
//! - `FgdAutoencoder::encode_frames(&self, frames, stride, batch, &device) -> Result<Vec<f32>>`
//!   (row-major `[n_windows, latent]`)
//! - `windows_of(frames, dim, window, stride) -> Result<(Vec<f32>, usize), ModelError>`
//! - `FgdAutoencoder::save(&self, &config, dir)`, `::load(dir, &device)`, `::load_with_config`

use std::path::Path;

use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError};
use crate::face::ModelError;

const SLOPE: f64 = 0.2;

/// Hyperparameters of the FGD autoencoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FgdConfig {
    /// Joints per frame (75 for the BEAT skeleton); the input has `3 · n_joints` channels.
    pub n_joints: usize,
    /// Frames per window (34 at 30 fps).
    pub window: usize,
    /// Channels of the first conv and of the two strided convs.
    pub channels: [usize; 2],
    /// Width of the hidden linear layer.
    pub hidden: usize,
    /// Width of the latent vector the metric uses.
    pub latent: usize,
}

impl FgdConfig {
    /// The metric's setting for the 75-joint BEAT skeleton.
    pub fn paper() -> Self {
        Self { n_joints: 75, window: 34, channels: [64, 128], hidden: 256, latent: 32 }
    }

    /// A small model for CPU tests.
    pub fn tiny() -> Self {
        Self { n_joints: 5, window: 18, channels: [16, 24], hidden: 32, latent: 8 }
    }

    pub fn input_dim(&self) -> usize {
        3 * self.n_joints
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        if self.n_joints == 0 || self.hidden == 0 || self.latent == 0 || self.channels.contains(&0) {
            return Err(ModelError::Config("FGD autoencoder: sizes must be positive".into()));
        }
        if self.window < 4 {
            return Err(ModelError::Config(format!("FGD autoencoder: window must be at least 4 frames, got {}", self.window)));
        }
        let sizes = [self.n_joints, self.window, self.channels[0], self.channels[1], self.hidden, self.latent];
        if sizes.iter().any(|&v| v > crate::strict::MAX_WIDTH) {
            return Err(ModelError::Config(format!(
                "FGD autoencoder: a size beyond {} (no network of that size fits a machine)",
                crate::strict::MAX_WIDTH
            )));
        }
        let [c1, c2] = self.channels.map(|c| c as u128);
        let params = self.input_dim() as u128 * c1 * 8
            + c1 * c2 * 8
            + c2 * c2 * 8
            + self.window as u128 * c2 * self.hidden as u128
            + self.hidden as u128 * self.latent as u128 * 2;
        crate::strict::check_params(params).map_err(|m| ModelError::Config(format!("FGD autoencoder: {m}")))?;
        Ok(())
    }

    /// Build the network (weights from the device's RNG: seed it with `device.seed(s)` first).
    /// Panics on an invalid config; [`FgdAutoencoder::load`] validates first.
    pub fn init(&self, device: &Device) -> FgdAutoencoder {
        self.validate().expect("FGD config");
        let [c1, c2] = self.channels;
        let d = self.input_dim();
        let conv = |ci, co, k, s| {
            let pad = if s == 1 { (k - 1) / 2 } else { 1 };
            Conv1dConfig::new(ci, co, k).with_stride(s).with_padding(PaddingConfig1d::Explicit(pad, pad)).init(device)
        };
        let enc_len = self.window / 2 / 2;
        let dec_len = self.window.div_ceil(4);
        FgdAutoencoder {
            enc_conv: vec![conv(d, c1, 3, 1), conv(c1, c2, 4, 2), conv(c2, c2, 4, 2)],
            enc_hidden: LinearConfig::new(c2 * enc_len, self.hidden).init(device),
            enc_latent: LinearConfig::new(self.hidden, self.latent).init(device),
            dec_hidden: LinearConfig::new(self.latent, self.hidden).init(device),
            dec_expand: LinearConfig::new(self.hidden, c2 * dec_len).init(device),
            dec_conv: vec![conv(c2, c1, 3, 1), conv(c1, c1, 3, 1), conv(c1, d, 3, 1)],
            window: self.window,
            input_dim: d,
            dec_channels: c2,
            dec_len,
        }
    }
}

/// Latent and reconstruction of a batch of windows.
#[derive(Debug, Clone)]
pub struct FgdOutput {
    /// `[N, latent]`
    pub latent: Tensor<2>,
    /// `[N, W, 3J]`
    pub recon: Tensor<3>,
}

/// The FGD motion autoencoder.
#[derive(Module, Debug)]
pub struct FgdAutoencoder {
    pub enc_conv: Vec<Conv1d>,
    pub enc_hidden: Linear,
    pub enc_latent: Linear,
    pub dec_hidden: Linear,
    pub dec_expand: Linear,
    pub dec_conv: Vec<Conv1d>,
    window: usize,
    input_dim: usize,
    dec_channels: usize,
    dec_len: usize,
}

impl FgdAutoencoder {
    pub fn window(&self) -> usize {
        self.window
    }

    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    pub fn latent_dim(&self) -> usize {
        self.enc_latent.weight.dims()[1]
    }

    /// Check `windows [N, W, 3J]` against the config.
    pub fn check_input(&self, dims: [usize; 3]) -> Result<(), ModelError> {
        if dims[0] == 0 || dims[1] != self.window || dims[2] != self.input_dim {
            return Err(ModelError::Shape(format!(
                "FGD autoencoder expects windows [N>0, {}, {}], got {dims:?}",
                self.window, self.input_dim
            )));
        }
        Ok(())
    }

    /// `[N, W, 3J] → [N, latent]`. Panics on shapes [`Self::check_input`] refuses.
    pub fn encode(&self, windows: Tensor<3>) -> Tensor<2> {
        if let Err(e) = self.check_input(windows.dims()) {
            panic!("{e}");
        }
        let mut h = windows.swap_dims(1, 2);
        for c in &self.enc_conv {
            h = leaky_relu(c.forward(h), SLOPE);
        }
        let h: Tensor<2> = h.flatten(1, 2);
        self.enc_latent.forward(leaky_relu(self.enc_hidden.forward(h), SLOPE))
    }

    /// `[N, latent] → [N, W, 3J]`.
    pub fn decode(&self, latent: Tensor<2>) -> Tensor<3> {
        let n = latent.dims()[0];
        let h = leaky_relu(self.dec_hidden.forward(latent), SLOPE);
        let mut h = self.dec_expand.forward(h).reshape([n, self.dec_channels, self.dec_len]);
        let last = self.dec_conv.len() - 1;
        for (i, c) in self.dec_conv.iter().enumerate() {
            if i < 2 {
                let [b, ch, l] = h.dims();
                h = h.unsqueeze_dim::<4>(3).repeat_dim(3, 2).reshape([b, ch, 2 * l]);
            }
            h = c.forward(h);
            if i < last {
                h = leaky_relu(h, SLOPE);
            }
        }
        let [b, ch, _] = h.dims();
        h.slice([0..b, 0..ch, 0..self.window]).swap_dims(1, 2)
    }

    pub fn forward(&self, windows: Tensor<3>) -> FgdOutput {
        let latent = self.encode(windows);
        let recon = self.decode(latent.clone());
        FgdOutput { latent, recon }
    }

    /// Reconstruction MSE over all elements.
    pub fn loss(recon: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
        (recon - target).square().mean()
    }

    /// Latents of every window of one (normalised) sequence, row-major `[n_windows, latent]`,
    /// encoded `batch` windows at a time (empty for a sequence shorter than one window).
    pub fn encode_frames(&self, frames: &[f32], stride: usize, batch: usize, device: &Device) -> Result<Vec<f32>, ModelError> {
        let (w, n) = windows_of(frames, self.input_dim, self.window, stride)?;
        let per = self.window * self.input_dim;
        let mut out = Vec::new();
        for chunk in w.chunks(per * batch.max(1)) {
            let m = chunk.len() / per;
            let x = Tensor::<1>::from_floats(chunk, device).reshape([m, self.window, self.input_dim]);
            out.extend(self.encode(x).into_data().try_to_vec_as::<f32>().expect("latent to host"));
        }
        debug_assert_eq!(out.len(), n * self.latent_dim());
        Ok(out)
    }

    /// Write `dir/config.json` + `dir/model.safetensors`.
    pub fn save(&self, config: &FgdConfig, dir: &Path) -> Result<(), CheckpointError> {
        checkpoint::save(dir, config, self)
    }

    /// Load a folder written by [`FgdAutoencoder::save`].
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, FgdConfig), CheckpointError> {
        let config: FgdConfig = checkpoint::load_config(dir)?;
        let model = Self::load_with_config(dir, &config, device)?;
        Ok((model, config))
    }

    /// Apply the weights of `dir` to a network built from `config` (error if they do not fit).
    pub fn load_with_config(dir: &Path, config: &FgdConfig, device: &Device) -> Result<Self, CheckpointError> {
        config.validate().map_err(|e| CheckpointError::Config { path: dir.join(checkpoint::CONFIG_FILE), source: e.into() })?;
        checkpoint::load_weights(config.init(device), dir)
    }
}

/// Cut row-major frames `[T, dim]` into windows of `window` frames starting every `stride`
/// frames (`⌊(T − W)/stride⌋ + 1` windows, none if `T < W`). Returns the windows row-major
/// `[n, window, dim]` and `n`.
pub fn windows_of(frames: &[f32], dim: usize, window: usize, stride: usize) -> Result<(Vec<f32>, usize), ModelError> {
    if dim == 0 || !frames.len().is_multiple_of(dim) {
        return Err(ModelError::Shape(format!("{} values are not whole frames of {dim}", frames.len())));
    }
    if window == 0 || stride == 0 {
        return Err(ModelError::Shape("window and stride must be positive".into()));
    }
    let t = frames.len() / dim;
    if t < window {
        return Ok((Vec::new(), 0));
    }
    let n = (t - window) / stride + 1;
    let mut out = Vec::with_capacity(n * window * dim);
    for i in 0..n {
        out.extend_from_slice(&frames[i * stride * dim..(i * stride + window) * dim]);
    }
    Ok((out, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::face::tests::params_without_grad;
    use burn::optim::{AdamConfig, GradientsParams};

    /// Smooth joint trajectories: each sample a different phase and amplitude.
    fn windows(cfg: &FgdConfig, n: usize, device: &Device) -> Tensor<3> {
        let d = cfg.input_dim();
        let mut v = Vec::new();
        for s in 0..n {
            for f in 0..cfg.window {
                for c in 0..d {
                    let a = 0.5 + 0.5 * ((s + c) % 3) as f32;
                    v.push(a * (0.2 * f as f32 + 0.9 * s as f32 + 0.4 * c as f32).sin());
                }
            }
        }
        Tensor::<1>::from_floats(v.as_slice(), device).reshape([n, cfg.window, d])
    }

    #[test]
    fn shapes_for_even_and_odd_windows() {
        let device = Device::flex();
        device.seed(1);
        for window in [18, 34, 5] {
            let cfg = FgdConfig { window, ..FgdConfig::tiny() };
            let m = cfg.init(&device);
            let out = m.forward(windows(&cfg, 3, &device));
            assert_eq!(out.latent.dims(), [3, cfg.latent]);
            assert_eq!(out.recon.dims(), [3, window, cfg.input_dim()]);
        }
        let p = FgdConfig::paper().init(&device);
        assert_eq!(p.encode(Tensor::zeros([2, 34, 225], &device)).dims(), [2, 32]);
        assert!(p.check_input([2, 33, 225]).is_err());
        assert!(FgdConfig { window: 3, ..FgdConfig::tiny() }.validate().is_err());
    }

    #[test]
    fn gradients_and_overfit() {
        let device = Device::flex().autodiff();
        device.seed(2);
        let cfg = FgdConfig::tiny();
        let mut m = cfg.init(&device);
        let x = windows(&cfg, 6, &device);
        let out = m.forward(x.clone());
        let loss = FgdAutoencoder::loss(out.recon, x.clone());
        assert_eq!(params_without_grad(&m, &loss.backward()), Vec::<String>::new());
        let mut opt = AdamConfig::new().init();
        let first: f32 = loss.into_scalar();
        let mut last = first;
        for _ in 0..300 {
            let loss = FgdAutoencoder::loss(m.forward(x.clone()).recon, x.clone());
            last = loss.clone().into_scalar();
            let gp = GradientsParams::from_grads(loss.backward(), &m);
            m = opt.step(3e-3, m, gp);
        }
        assert!(last < first / 10.0, "loss {first} -> {last}");
    }

    #[test]
    fn windows_and_sequence_encoding() {
        let (w, n) = windows_of(&(0..20).map(|v| v as f32).collect::<Vec<_>>(), 2, 4, 3).unwrap();
        // T = 10 frames of 2: windows start at frames 0, 3, 6
        assert_eq!(n, 3);
        assert_eq!(&w[8..10], &[6.0, 7.0]);
        assert_eq!(windows_of(&[0.0; 6], 2, 4, 1).unwrap().1, 0);
        assert!(windows_of(&[0.0; 5], 2, 4, 1).is_err());
        let device = Device::flex();
        device.seed(3);
        let cfg = FgdConfig::tiny();
        let m = cfg.init(&device);
        let t = 40;
        let frames: Vec<f32> = (0..t * cfg.input_dim()).map(|i| ((i % 17) as f32 * 0.3).sin()).collect();
        let lat = m.encode_frames(&frames, 5, 2, &device).unwrap();
        let n = (t - cfg.window) / 5 + 1;
        assert_eq!(lat.len(), n * cfg.latent);
        // batching does not change the result
        let lat1 = m.encode_frames(&frames, 5, 64, &device).unwrap();
        for (a, b) in lat.iter().zip(&lat1) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn save_load_and_wrong_config() {
        let device = Device::flex();
        device.seed(4);
        let dir = tempfile::tempdir().unwrap();
        let cfg = FgdConfig::tiny();
        let m = cfg.init(&device);
        m.save(&cfg, dir.path()).unwrap();
        let (m2, c2) = FgdAutoencoder::load(dir.path(), &device).unwrap();
        assert_eq!(c2, cfg);
        let x = windows(&cfg, 2, &device);
        let a: Vec<f32> = m.encode(x.clone()).into_data().try_to_vec_as::<f32>().unwrap();
        let b: Vec<f32> = m2.encode(x).into_data().try_to_vec_as::<f32>().unwrap();
        assert_eq!(a, b);
        for wrong in [FgdConfig { window: 34, ..cfg.clone() }, FgdConfig { latent: 4, ..cfg.clone() }] {
            let e = FgdAutoencoder::load_with_config(dir.path(), &wrong, &device).unwrap_err();
            assert!(e.to_string().contains("model.safetensors"), "{e}");
        }
        let w = dir.path().join("model.safetensors");
        let bytes = std::fs::read(&w).unwrap();
        std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
        let e = FgdAutoencoder::load(dir.path(), &device).unwrap_err();
        assert!(matches!(e, CheckpointError::Weights { .. }), "{e}");
        std::fs::write(dir.path().join("config.json"), "{\"n_joints\": 5}").unwrap();
        assert!(matches!(FgdAutoencoder::load(dir.path(), &device), Err(CheckpointError::Config { .. })));
    }
}
