//! The trained FGD autoencoder (crates/models `fgd`, trained by `unigesture train fgd`) as a
//! [`LatentEncoder`]: positions (`frames × 3J`, the form of [`crate::align::positions_of`])
//! are normalised with the encoder's train-split statistics and cut into windows of its length
//! every `stride` frames; each window gives one latent vector. The metric code itself
//! ([`crate::metrics::frechet`]) never sees burn.
//!
//! [`FgdEncoder::load`] accepts a bundle (`DIR/bundle.json`, encoder in `DIR/fgd/` with
//! `positions.json`) or an FGD training run (`DIR/config.json`, `DIR/model.safetensors`,
//! `DIR/stats/positions.json`).

use std::path::{Path, PathBuf};

use burn::prelude::*;
use unigesture_models::fgd::{FgdAutoencoder, FgdConfig};
use unigesture_models::stats::NormStats;

use crate::metrics::Seq;
use crate::system::LatentEncoder;

/// Why an FGD encoder could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum FgdLoadError {
    #[error("{}: {message}", path.display())]
    Load { path: PathBuf, message: String },
}

fn err(path: &Path, e: impl std::fmt::Display) -> FgdLoadError {
    FgdLoadError::Load { path: path.to_path_buf(), message: e.to_string() }
}

pub struct FgdEncoder {
    pub model: FgdAutoencoder,
    pub config: FgdConfig,
    pub stats: NormStats,
    pub stride: usize,
    device: Device,
}

impl FgdEncoder {
    /// Load from a bundle or an FGD run folder (module docs); `stride` 0 means a quarter window.
    pub fn load(dir: &Path, stride: usize, device: &Device) -> Result<FgdEncoder, FgdLoadError> {
        let (mdir, stats_path) = if dir.join("bundle.json").is_file() || dir.join("fgd/config.json").is_file() {
            let g = dir.join("fgd");
            if !g.join("config.json").is_file() {
                return Err(err(dir, "this bundle has no FGD encoder (fgd/); train one with `unigesture train fgd` and rebuild the bundle"));
            }
            let s = g.join("positions.json");
            (g, s)
        } else if dir.join("config.json").is_file() {
            (dir.to_path_buf(), dir.join("stats/positions.json"))
        } else {
            return Err(err(dir, "neither a model bundle (bundle.json) nor an FGD training run (config.json + model.safetensors)"));
        };
        let (model, config) = FgdAutoencoder::load(&mdir, device).map_err(|e| err(&mdir, e))?;
        let stats = NormStats::load(&stats_path).map_err(|e| err(&stats_path, e))?;
        if stats.dim() != config.input_dim() {
            return Err(err(&stats_path, format!("statistics have width {}, the encoder's input {}", stats.dim(), config.input_dim())));
        }
        let stride = if stride == 0 { (config.window / 4).max(1) } else { stride };
        Ok(FgdEncoder { model, config, stats, stride, device: device.clone() })
    }

    pub fn window(&self) -> usize {
        self.config.window
    }
}

impl LatentEncoder for FgdEncoder {
    fn latent_dim(&self) -> usize {
        self.model.latent_dim()
    }
    fn encode(&self, positions: &Seq) -> Result<Vec<f64>, String> {
        if positions.dim != self.model.input_dim() {
            return Err(format!("the FGD encoder expects {} values per frame, the positions have {}", self.model.input_dim(), positions.dim));
        }
        let mut x: Vec<f32> = positions.data.iter().map(|&v| v as f32).collect();
        self.stats.normalise(&mut x).map_err(|e| format!("FGD input statistics: {e}"))?;
        let z = self.model.encode_frames(&x, self.stride, 64, &self.device).map_err(|e| format!("FGD encoder: {e}"))?;
        Ok(z.into_iter().map(f64::from).collect())
    }
}
