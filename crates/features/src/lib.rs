//! unigesture-features: "audio -> features at a frame rate".
//!
//! Every front end (the built-in log-mel front end here, the burn encoders in
//! `unigesture-encoders`) implements [`AudioFeatures`]. A front end produces features at its
//! own native rate ([`AudioFeatures::extract_native`]); [`AudioFeatures::extract`] then aligns
//! them to a motion frame count with [`align_to`] (linear interpolation, align-corners
//! semantics, SPEC §4).

#![forbid(unsafe_code)]

pub mod ahead;
mod align;
pub mod cache;
pub mod cmvn;
mod matrix;
pub mod mel;
pub mod stream;

pub use ahead::{Lookahead, AHEAD_SUFFIX};
pub use align::{align_taps, align_to, frames_for};
pub use cache::{read_features, write_features, FeatureCache};
pub use cmvn::{UtteranceNorm, CMVN_SUFFIX};
pub use matrix::FeatureMatrix;
pub use mel::{MelConfig, MelFeatures};
pub use stream::FeatureStream;

use unigesture_audio::Waveform;

/// Everything that can go wrong turning audio into features.
#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    /// The front end needs a given sample rate (e.g. 16 kHz) and got another.
    #[error("{extractor}: expected audio at {expected} Hz, got {got} Hz (resample first)")]
    WrongSampleRate { extractor: String, expected: u32, got: u32 },
    /// Too little audio to produce even one frame.
    #[error("{extractor}: audio too short ({samples} samples, need at least {needed})")]
    TooShort { extractor: String, samples: usize, needed: usize },
    /// A non-finite sample (NaN or infinity) at the given index.
    #[error("{extractor}: non-finite sample at index {index}")]
    NonFinite { extractor: String, index: usize },
    /// The output frame count asked for is impossible (e.g. 0 frames).
    #[error("invalid frame count {n_frames}: {reason}")]
    BadFrameCount { n_frames: usize, reason: String },
    /// Unknown or malformed front-end spec string (e.g. `"wavlm"` without a folder).
    #[error("invalid audio feature spec {spec:?}: {reason}")]
    BadSpec { spec: String, reason: String },
    /// A model backend failed (checkpoint loading, a tensor that does not read back, ...); the
    /// backend's own error, boxed because its crate (an encoder) depends on this one.
    #[error("{0}")]
    Backend(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A front end gave frames of another width than it announced.
    #[error("{extractor} gave {got} values per frame, expected {expected}")]
    BadWidth { extractor: String, got: usize, expected: usize },
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// A feature matrix that safetensors cannot serialise (for `path`).
    #[error("{path}: {source}")]
    Encode { path: std::path::PathBuf, source: safetensors::SafeTensorError },
    /// A feature file that does not parse.
    #[error("{path}: {source}")]
    File { path: std::path::PathBuf, source: cache::FeatureFileError },
}

/// Samples (at the front end's rate) that a native frame depends on, before and after its
/// centre. `exact`: no sample outside the field changes the frame, so streaming reproduces the
/// offline features exactly; otherwise the field is a window chosen to approximate them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReceptiveField {
    pub before: usize,
    pub after: usize,
    pub exact: bool,
}

/// Audio -> features at a frame rate. Implemented by every front end; chosen by name
/// (`"mel"`, `"wav2vec2:DIR"`, ...) in configs and on the command line.
pub trait AudioFeatures: Send + Sync {
    /// The spec string that selects this front end, e.g. `"mel"` or `"wavlm:/models/wavlm"`.
    /// Also part of the feature cache key, so it must change whenever the output would.
    fn name(&self) -> String;
    /// Feature dimension per frame.
    fn dim(&self) -> usize;
    /// Frames per second of [`AudioFeatures::extract_native`]'s output.
    fn native_fps(&self) -> f64;
    /// Features at the native rate. `wav` is mono; front ends that need 16 kHz return
    /// [`FeatureError::WrongSampleRate`] for anything else.
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError>;
    /// How far a native frame's value reaches into the audio around its centre (frame `t` is
    /// centred on sample `t · rate / native_fps`): what [`FeatureStream`] must have received
    /// before a frame is final, and how much audio before it must be kept. The default is an
    /// approximation for sequence-wide encoders (transformers see the whole input): 2 s before,
    /// 0.25 s after, `exact: false`.
    fn receptive_field(&self) -> ReceptiveField {
        ReceptiveField { before: 32_000, after: 4_000, exact: false }
    }
    /// Features aligned to exactly `n_frames` output frames spanning the audio, at
    /// `n_frames / duration` fps (align-corners linear interpolation, see [`align_to`]).
    fn extract(&self, wav: &Waveform, n_frames: usize) -> Result<FeatureMatrix, FeatureError> {
        if n_frames == 0 {
            return Err(FeatureError::BadFrameCount { n_frames, reason: "at least one output frame is needed".into() });
        }
        let native = self.extract_native(wav)?;
        if native.frames == 0 {
            return Err(FeatureError::TooShort { extractor: self.name(), samples: wav.samples.len(), needed: 1 });
        }
        let dur = wav.duration_s();
        let fps = if dur > 0.0 { n_frames as f64 / dur } else { native.fps };
        Ok(align_to(&native, n_frames, fps))
    }
}
