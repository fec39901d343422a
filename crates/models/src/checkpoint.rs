//! Checkpoint folders, the one layout of every network here: `config.json` (the network's
//! config, serde) + `model.safetensors` (its tensors, burn-store names). One rule for loading:
//! every tensor of the module must be in the file with its shape, and the file must hold no
//! other tensor; a load that breaks it is an error naming the tensors.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The config file of a checkpoint folder.
pub const CONFIG_FILE: &str = "config.json";
/// The weight file of a checkpoint folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";

/// Errors of checkpoint folders; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// A config that does not (de)serialise or that its own check rejects.
    #[error("{path}: not a valid config: {source}")]
    Config { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
    /// Weights that the tensor store cannot write or read.
    #[error("{path}: weights do not fit the config: {source}")]
    Weights { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
    /// Weights that load but leave tensors missing, unused or misshapen (listed).
    #[error("{path}: weights do not fit the config: {msg}")]
    Mismatch { path: PathBuf, msg: String },
}

/// Write `dir/config.json` and `dir/model.safetensors` (atomically, folder created).
pub fn save<C: Serialize, M: Module>(dir: &Path, config: &C, module: &M) -> Result<(), CheckpointError> {
    let cfg_path = dir.join(CONFIG_FILE);
    let text = serde_json::to_string_pretty(config).map_err(|e| CheckpointError::Config { path: cfg_path.clone(), source: e.into() })?;
    let w_path = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_bytes(None);
    module.save_into(&mut store).map_err(|e| CheckpointError::Weights { path: w_path.clone(), source: e.into() })?;
    let bytes = store.get_bytes().map_err(|e| CheckpointError::Weights { path: w_path.clone(), source: e.into() })?;
    unigesture_io::write_atomic(&w_path, &bytes)?;
    unigesture_io::write_atomic(&cfg_path, text.as_bytes())?;
    Ok(())
}

/// Read `dir/config.json`.
pub fn load_config<C: DeserializeOwned + Serialize>(dir: &Path) -> Result<C, CheckpointError> {
    let path = dir.join(CONFIG_FILE);
    let text = unigesture_io::read_to_string(&path)?;
    crate::strict::from_json(&text).map_err(|e| CheckpointError::Config { path, source: e.into() })
}

/// Apply `dir/model.safetensors` to a freshly built `module`. Every tensor of the module must
/// be in the file with its shape, and the file must hold no other tensor.
pub fn load_weights<M: Module>(mut module: M, dir: &Path) -> Result<M, CheckpointError> {
    let path = dir.join(WEIGHTS_FILE);
    let bytes = unigesture_io::read(&path)?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    let res = module.load_from(&mut store).map_err(|e| CheckpointError::Weights { path: path.clone(), source: e.into() })?;
    if !res.errors.is_empty() || !res.missing.is_empty() || !res.unused.is_empty() {
        let mut msg = String::new();
        for e in &res.errors {
            msg.push_str(&format!("{e}; "));
        }
        for (m, _) in &res.missing {
            msg.push_str(&format!("missing {m}; "));
        }
        for u in &res.unused {
            msg.push_str(&format!("unexpected {u}; "));
        }
        return Err(CheckpointError::Mismatch { path, msg });
    }
    Ok(module)
}
