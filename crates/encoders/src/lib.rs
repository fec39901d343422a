pub mod wav2vec2;
pub mod weights;
use std::path::PathBuf;
pub use wav2vec2::{Family, SpeechEncoder};
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    #[error("{path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
}
pub fn device() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}
