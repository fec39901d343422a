//! The one error type of this crate; every variant names the file (or stream) concerned.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum AudioError {
    /// The file could not be read or written.
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// Zero bytes.
    #[error("{name}: empty file (0 bytes)")]
    Empty { name: String },
    /// Not a container/codec this crate decodes (WAV, FLAC, MP3, OGG/Vorbis, and what else
    /// symphonia's default registry knows).
    #[error("{name}: unsupported or unrecognised audio: {reason}")]
    Unsupported { name: String, reason: String },
    /// The stream is malformed in a way decoding cannot get past (e.g. a header cut short).
    #[error("{name}: corrupt audio: {reason}")]
    Corrupt { name: String, reason: String },
    /// The header declares more sample frames than the file holds.
    #[error("{name}: truncated: header declares {declared} sample frames, only {got} present")]
    Truncated { name: String, declared: u64, got: u64 },
    /// The stream decodes to no samples at all.
    #[error("{name}: no audio samples (zero-length stream)")]
    NoSamples { name: String },
    /// A sample rate outside [`crate::SAMPLE_RATES`] (checked before any decoding) or one the
    /// resampler cannot handle.
    #[error("{name}: sample rate {rate} Hz: audio is recorded at {} to {} Hz", crate::SAMPLE_RATES.start(), crate::SAMPLE_RATES.end())]
    BadSampleRate { name: String, rate: u32 },
    /// The resampler refused its parameters or failed.
    #[error("resampling {from} Hz -> {to} Hz: {reason}")]
    Resample { from: u32, to: u32, reason: String },
    /// The resampler library failed (`path`: the file, when known).
    #[error("resampling {from} Hz -> {to} Hz: {}{source}", path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default())]
    Resampler { from: u32, to: u32, path: Option<PathBuf>, source: Box<dyn std::error::Error + Send + Sync> },
    /// A stream that fails underneath (a read, a codec, a thread): `what` says which step.
    #[error("{name}: {what}: {source}")]
    Stream { name: String, what: String, source: Box<dyn std::error::Error + Send + Sync> },
    /// WAV writing failed or was asked for an unsupported format.
    #[error("{path}: cannot write WAV: {source}")]
    Write { path: PathBuf, source: crate::write::EncodeWavError },
}
