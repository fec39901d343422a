//! The one error type of the training crate: every variant names the file (or the part of a
//! bundle) and what was wrong with it.

use std::path::PathBuf;

/// Everything that can go wrong while preparing a cache, training or assembling a bundle.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// A JSON or TOML file that does not parse or does not have the expected fields.
    #[error("{path}: {reason}")]
    Parse { path: PathBuf, reason: String },
    /// A safetensors array file that is unreadable or lacks / misshapes a tensor.
    #[error("{path}: {reason}")]
    Arrays { path: PathBuf, reason: String },
    /// A prepared cache that is missing parts or disagrees with what is asked of it.
    #[error("cache {path}: {reason}")]
    Cache { path: PathBuf, reason: String },
    /// A training configuration that is invalid (unknown preset, impossible window, ...).
    #[error("config {source_name}: {reason}")]
    Config { source_name: String, reason: String },
    /// Loading the dataset (index or a take) failed.
    #[error("data: {0}")]
    Data(String),
    /// Audio features could not be computed.
    #[error("features: {0}")]
    Features(String),
    /// A model, optimizer or checkpoint record failed to save or load.
    #[error("{path}: {reason}")]
    Record { path: PathBuf, reason: String },
    /// A checkpoint folder that is missing or inconsistent.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    /// A checkpoint whose task state (beyond model and optimiser) does not read back.
    #[error("checkpoint {path}: task state: {source}")]
    TaskState { path: PathBuf, source: serde_json::Error },
    /// A model bundle with a missing or mismatched part.
    #[error("bundle {path}: {reason}")]
    Bundle { path: PathBuf, reason: String },
    /// An assembled bundle that does not load.
    #[error(transparent)]
    BundleLoad(#[from] unigesture_models::bundle::BundleError),
    /// The loss became NaN or infinite.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged { step: u64, loss: f32 },
}

impl TrainError {
    pub(crate) fn parse(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Parse { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn cache(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Cache { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn config(source_name: impl ToString, reason: impl ToString) -> Self {
        Self::Config { source_name: source_name.to_string(), reason: reason.to_string() }
    }
    pub(crate) fn record(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Record { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn checkpoint(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Checkpoint { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn bundle(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Bundle { path: path.into(), reason: reason.to_string() }
    }
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
