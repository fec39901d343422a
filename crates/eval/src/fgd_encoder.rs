//! The trained FGD autoencoder (crates/models `fgd`, trained by `unigesture train fgd`) as a
//! [`LatentEncoder`]: the one adapter behind both `unigesture metrics --fgd` and `unigesture
//! eval`, so both report the same FGD on the same data. Positions (`frames × 3J`,
//! [`unigesture_motion::BodyMotion::root_relative_positions`]) are normalised with the
//! encoder's train-split statistics and cut into windows of its length every `stride` frames;
//! each window gives one latent vector. The metric code itself ([`crate::metrics::frechet`])
//! never sees burn.
//!
//! Coordinates that do not move in the train split (std at most [`STILL_STD`] cm, e.g. the
//! legs of a seated or synthetic corpus, whose statistics floor the std at 1e-4) enter as their
//! train mean for every sequence, real and generated alike: the encoder never saw them vary,
//! and dividing a generated sequence's 0.01 cm round-off by a 1e-4 std would feed it values of
//! ±100 and let that noise dominate the distance.
//!
//! [`FgdEncoder::load`] accepts a bundle (`DIR/bundle.json`, encoder in `DIR/fgd/` with
//! `positions.json`) or an FGD training run (`DIR/config.json`, `DIR/model.safetensors`,
//! `DIR/stats/positions.json`); [`FgdEncoder::of_bundle`] takes a loaded bundle's part.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use unigesture_models::bundle::{Bundle, FgdPart, FGD_POSITIONS};
use unigesture_models::fgd::{FgdAutoencoder, FgdConfig};
use unigesture_models::stats::NormStats;

use crate::metrics::Seq;
use crate::system::{EncodeError, LatentEncoder};

/// Train-split std (cm) at or below which a coordinate counts as still (module docs).
pub const STILL_STD: f32 = 1e-3;

/// Why an FGD encoder could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum FgdLoadError {
    #[error("{}: {message}", path.display())]
    Load { path: PathBuf, message: String },
    #[error("{}: {source}", path.display())]
    Checkpoint { path: PathBuf, source: unigesture_models::checkpoint::CheckpointError },
    #[error("{}: {source}", path.display())]
    Stats { path: PathBuf, source: unigesture_models::stats::StatsError },
}

fn err(path: &Path, e: impl std::fmt::Display) -> FgdLoadError {
    FgdLoadError::Load { path: path.to_path_buf(), message: e.to_string() }
}

pub struct FgdEncoder {
    pub model: FgdAutoencoder,
    pub config: FgdConfig,
    pub stats: NormStats,
    pub stride: usize,
    still: Vec<usize>,
    device: Device,
}

impl FgdEncoder {
    /// An encoder from its parts; `stride` 0 means a quarter window.
    pub fn new(model: FgdAutoencoder, config: FgdConfig, stats: NormStats, stride: usize, device: &Device) -> FgdEncoder {
        let stride = if stride == 0 { (config.window / 4).max(1) } else { stride };
        let still = stats.std.iter().enumerate().filter(|(_, s)| **s <= STILL_STD).map(|(i, _)| i).collect();
        FgdEncoder { model, config, stats, stride, still, device: device.clone() }
    }

    /// Load from a bundle or an FGD run folder (module docs); `stride` 0 means a quarter window.
    pub fn load(dir: &Path, stride: usize, device: &Device) -> Result<FgdEncoder, FgdLoadError> {
        let (mdir, stats_path) = if dir.join("bundle.json").is_file() || dir.join("fgd/config.json").is_file() {
            let g = dir.join("fgd");
            if !g.join("config.json").is_file() {
                return Err(err(
                    dir,
                    "this bundle has no FGD encoder (fgd/); train one with `unigesture train fgd` and rebuild the bundle",
                ));
            }
            let s = g.join(FGD_POSITIONS);
            (g, s)
        } else if dir.join("config.json").is_file() {
            (dir.to_path_buf(), dir.join("stats").join(FGD_POSITIONS))
        } else {
            return Err(err(dir, "neither a model bundle (bundle.json) nor an FGD training run (config.json + model.safetensors)"));
        };
        let (model, config) =
            FgdAutoencoder::load(&mdir, device).map_err(|source| FgdLoadError::Checkpoint { path: mdir.clone(), source })?;
        let stats = NormStats::load(&stats_path).map_err(|source| FgdLoadError::Stats { path: stats_path.clone(), source })?;
        if stats.dim() != config.input_dim() {
            return Err(err(&stats_path, format!("statistics have width {}, the encoder's input {}", stats.dim(), config.input_dim())));
        }
        Ok(FgdEncoder::new(model, config, stats, stride, device))
    }

    /// The encoder of a loaded bundle; `None` if the bundle has no FGD part.
    pub fn of_bundle(bundle: &Bundle, stride: usize, device: &Device) -> Option<FgdEncoder> {
        let FgdPart { model, config, stats } = bundle.fgd.clone()?;
        Some(FgdEncoder::new(model, config, stats, stride, device))
    }

    /// Frames per window.
    pub fn window(&self) -> usize {
        self.config.window
    }

    /// The coordinates held at their train mean (module docs).
    pub fn still_coordinates(&self) -> &[usize] {
        &self.still
    }
}

impl LatentEncoder for FgdEncoder {
    fn latent_dim(&self) -> usize {
        self.model.latent_dim()
    }
    fn encode(&self, positions: &Seq) -> Result<Vec<f64>, EncodeError> {
        if positions.dim != self.model.input_dim() {
            return Err(format!(
                "the FGD encoder expects {} values per frame, the positions have {}",
                self.model.input_dim(),
                positions.dim
            )
            .into());
        }
        let mut x: Vec<f32> = positions.data.iter().map(|&v| v as f32).collect();
        for row in x.chunks_exact_mut(positions.dim) {
            for &k in &self.still {
                row[k] = self.stats.mean[k];
            }
        }
        self.stats.normalise(&mut x)?;
        let z = self.model.encode_frames(&x, self.stride, 64, &self.device)?;
        Ok(z.into_iter().map(f64::from).collect())
    }
}
