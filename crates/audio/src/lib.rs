//! unigesture-audio: decode WAV/FLAC/MP3/OGG by sniffing content, mix to mono, resample to
//! 16 kHz, write WAV.
//!
//! - [`decode_file`] / [`decode_bytes`]: any supported file -> mono [`Waveform`] at its native
//!   rate plus what the file held ([`Decoded`]); see [`decode`] for the rules.
//! - [`load_speech`]: decode + resample to [`SPEECH_RATE`] (16 kHz), what every speech
//!   model reads.
//! - [`resample`]: band-limited sinc resampling (rubato), filter documented in [`resample`](mod@resample).
//! - [`write_wav`]: 16/24-bit PCM WAV, atomic.
//! - [`live`]: audio that arrives over time (a file at real-time pace, raw PCM from a reader, the
//!   microphone with the `mic` feature), for `unigesture live`.

#![forbid(unsafe_code)]

pub mod decode;
mod error;
pub mod live;
pub mod resample;
mod waveform;
mod write;

use std::path::Path;

pub use decode::{
    check_sample_rate, decode_bytes, decode_bytes_with, decode_file, decode_file_with, sniff_container, DecodeOptions, Decoded,
    SAMPLE_RATES,
};
pub use error::AudioError;
pub use resample::resample;
pub use waveform::{Waveform, SPEECH_RATE};
pub use write::{encode_wav, write_wav, EncodeWavError};

/// Decode `path` (any supported format, sniffed by content), mix to mono and resample to
/// 16 kHz. The [`Decoded`] keeps the file's facts (native rate in `waveform.sample_rate`,
/// channels, codec, warnings).
pub fn load_speech(path: &Path) -> Result<(Waveform, Decoded), AudioError> {
    load_speech_with(path, DecodeOptions::default())
}

/// [`load_speech`] with decoding options.
pub fn load_speech_with(path: &Path, opts: DecodeOptions) -> Result<(Waveform, Decoded), AudioError> {
    let dec = decode_file_with(path, opts)?;
    let wav = resample(&dec.waveform, SPEECH_RATE).map_err(|e| match e {
        AudioError::Resample { from, to, reason } => AudioError::Resample { from, to, reason: format!("{}: {reason}", path.display()) },
        AudioError::Resampler { from, to, path: None, source } => {
            AudioError::Resampler { from, to, path: Some(path.to_path_buf()), source }
        }
        other => other,
    })?;
    Ok((wav, dec))
}
