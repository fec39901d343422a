//! The one error type of the training crate: every variant names the file (or the part of a
//! bundle) and what was wrong with it.

use std::path::PathBuf;

use unigesture_models::stats::StatsError;

/// The typed error a variant keeps as its source when its type would make the enum name every
/// format and model crate (serde_json, toml, burn's records, a model's config check).
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Everything that can go wrong while preparing a cache, training or assembling a bundle.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// A JSON or TOML file that does not parse or does not have the expected fields.
    #[error("{path}: {source}")]
    Parse { path: PathBuf, source: BoxError },
    /// A safetensors array file that lacks / misshapes a tensor.
    #[error("{path}: {reason}")]
    Arrays { path: PathBuf, reason: String },
    /// A safetensors array file that does not parse (`what`: "not a safetensors file") or
    /// arrays that do not serialise.
    #[error("{path}: {what}: {source}")]
    SafeTensors { path: PathBuf, what: &'static str, source: safetensors::SafeTensorError },
    /// A prepared cache that is missing parts or disagrees with what is asked of it.
    #[error("cache {path}: {reason}")]
    Cache { path: PathBuf, reason: String },
    /// A training configuration that is invalid (unknown preset, impossible window, ...).
    #[error("config {source_name}: {reason}")]
    Config { source_name: String, reason: String },
    /// A model configuration or encoder spec that its own check rejects.
    #[error("config {source_name}: {source}")]
    ConfigCheck { source_name: String, source: BoxError },
    /// The worker threads of `prepare` could not be started.
    #[error("config prepare: cannot start {jobs} worker threads: {source}")]
    Threads { jobs: usize, source: rayon::ThreadPoolBuildError },
    /// The dataset as a whole is unusable (no take, no train split).
    #[error("data: {0}")]
    Data(String),
    /// The dataset index could not be built.
    #[error("data: {0}")]
    Index(#[from] unigesture_data::DataError),
    /// Statistics or positions of the dataset could not be computed (`what`: which).
    #[error("data: {what}: {source}")]
    Dataset { what: String, source: BoxError },
    /// Normalisation statistics of a cache or bundle (`what`) that do not load or save.
    #[error("{what} {path}: {source}")]
    Stats { what: &'static str, path: PathBuf, source: StatsError },
    /// A model, optimizer or checkpoint record failed to save or load.
    #[error("{path}: {source}")]
    Record { path: PathBuf, source: BoxError },
    /// A record that loads but does not fit the model.
    #[error("{path}: does not fit the model: {source}")]
    Fit { path: PathBuf, source: BoxError },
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
    pub(crate) fn parse(path: impl Into<PathBuf>, source: impl Into<BoxError>) -> Self {
        Self::Parse { path: path.into(), source: source.into() }
    }
    pub(crate) fn cache(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Cache { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn config(source_name: impl ToString, reason: impl ToString) -> Self {
        Self::Config { source_name: source_name.to_string(), reason: reason.to_string() }
    }
    pub(crate) fn config_check(source_name: impl ToString, source: impl Into<BoxError>) -> Self {
        Self::ConfigCheck { source_name: source_name.to_string(), source: source.into() }
    }
    pub(crate) fn record(path: impl Into<PathBuf>, source: impl Into<BoxError>) -> Self {
        Self::Record { path: path.into(), source: source.into() }
    }
    pub(crate) fn fit(path: impl Into<PathBuf>, source: impl Into<BoxError>) -> Self {
        Self::Fit { path: path.into(), source: source.into() }
    }
    pub(crate) fn dataset(what: impl ToString, source: impl Into<BoxError>) -> Self {
        Self::Dataset { what: what.to_string(), source: source.into() }
    }
    pub(crate) fn checkpoint(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Checkpoint { path: path.into(), reason: reason.to_string() }
    }
    pub(crate) fn bundle(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Bundle { path: path.into(), reason: reason.to_string() }
    }
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
