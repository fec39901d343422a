//! Training configs: one serde struct per network, with `paper` and `tiny` presets, read from a
//! JSON or TOML file or named by preset (`--config paper|tiny|FILE`).
//!
//! Data widths (audio features, styles, pose and face dims) come from the cache: a preset takes
//! them from it; a config file that names different ones is refused with both values.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{Result, TrainError};

/// Where a config comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigSource {
    Paper,
    Tiny,
    File(std::path::PathBuf),
}

impl ConfigSource {
    /// `"paper"`, `"tiny"` or a path.
    pub fn parse(s: &str) -> Self {
        match s {
            "paper" => Self::Paper,
            "tiny" => Self::Tiny,
            p => Self::File(p.into()),
        }
    }

    pub fn is_preset(&self) -> bool {
        !matches!(self, Self::File(_))
    }

    pub fn name(&self) -> String {
        match self {
            Self::Paper => "paper".into(),
            Self::Tiny => "tiny".into(),
            Self::File(p) => p.display().to_string(),
        }
    }
}

/// Read a config file (`.json` or `.toml`).
pub fn read_file<C: DeserializeOwned>(path: &Path) -> Result<C> {
    let text = unigesture_io::read_to_string(path)?;
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => toml::from_str(&text).map_err(|e| TrainError::parse(path, e)),
        Some("json") => serde_json::from_str(&text).map_err(|e| TrainError::parse(path, e)),
        _ => Err(TrainError::config(path.display(), "config files end in .json or .toml (or use the presets `paper`, `tiny`)")),
    }
}

/// Set a data width from the cache (preset) or check it (file).
pub(crate) fn fit_dim(field: &mut usize, cache: usize, what: &str, src: &ConfigSource) -> Result<()> {
    if src.is_preset() {
        *field = cache;
        Ok(())
    } else if *field != cache {
        Err(TrainError::config(src.name(), format!("{what} is {field} in the config but {cache} in the cache")))
    } else {
        Ok(())
    }
}

/// Command-line overrides of a training config (`--epochs`, `--max-steps`, `--batch`, `--lr`,
/// `--seed`, `--checkpoint-every`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    pub epochs: Option<u64>,
    pub max_steps: Option<u64>,
    pub batch: Option<usize>,
    pub lr: Option<f64>,
    pub seed: Option<u64>,
    pub checkpoint_every: Option<u64>,
}

/// The parts of every network's training config the overrides touch.
pub trait TrainConfigParts {
    fn loop_mut(&mut self) -> &mut crate::trainer::LoopConfig;
    fn optim_mut(&mut self) -> &mut crate::optim::OptimConfig;
}

impl Overrides {
    /// Apply to `c`. `--epochs` without `--max-steps` clears a preset's step limit.
    pub fn apply<C: TrainConfigParts>(&self, c: &mut C) {
        let l = c.loop_mut();
        if let Some(e) = self.epochs {
            l.epochs = e;
            if self.max_steps.is_none() {
                l.max_steps = None;
            }
        }
        if let Some(m) = self.max_steps {
            l.max_steps = Some(m);
        }
        if let Some(b) = self.batch {
            l.batch = b;
        }
        if let Some(s) = self.seed {
            l.seed = s;
        }
        if let Some(k) = self.checkpoint_every {
            l.checkpoint_every = k;
        }
        if let Some(lr) = self.lr {
            c.optim_mut().lr = lr;
        }
    }
}

macro_rules! parts {
    ($($t:ty),*) => {$(
        impl TrainConfigParts for $t {
            fn loop_mut(&mut self) -> &mut crate::trainer::LoopConfig { &mut self.train }
            fn optim_mut(&mut self) -> &mut crate::optim::OptimConfig { &mut self.optim }
        }
    )*};
}
parts!(
    crate::tasks::face::FaceTrainConfig,
    crate::tasks::body::BodyTrainConfig,
    crate::tasks::vqvae::VqTrainConfig,
    crate::tasks::fgd::FgdTrainConfig
);
