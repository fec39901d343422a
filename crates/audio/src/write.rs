//! WAV output (hound), written atomically through `unigesture_io`.
//!
//! Samples are quantised as `clamp(round(x * 2^(b-1)), -2^(b-1), 2^(b-1) - 1)` for `b` = 16
//! or 24 bits (the inverse of the decoder's `x / 2^(b-1)`, so decode(write(x)) is within half
//! a step of `x` inside [-1, 1)); non-finite samples become 0. Mono PCM at the waveform's rate.

use std::io::Cursor;
use std::path::Path;

use crate::{AudioError, Waveform};

/// Why a waveform cannot be encoded as WAV ([`encode_wav`]).
#[derive(Debug, thiserror::Error)]
pub enum EncodeWavError {
    #[error("{0}-bit PCM not supported (16 or 24)")]
    Bits(u16),
    #[error("sample rate 0")]
    ZeroRate,
    /// The WAV writer failed.
    #[error("{0}")]
    Hound(#[from] hound::Error),
}

/// Encode `wav` as a mono PCM WAV file in memory (`bits` = 16 or 24).
pub fn encode_wav(wav: &Waveform, bits: u16) -> Result<Vec<u8>, EncodeWavError> {
    if bits != 16 && bits != 24 {
        return Err(EncodeWavError::Bits(bits));
    }
    if wav.sample_rate == 0 {
        return Err(EncodeWavError::ZeroRate);
    }
    let spec = hound::WavSpec { channels: 1, sample_rate: wav.sample_rate, bits_per_sample: bits, sample_format: hound::SampleFormat::Int };
    let mut cur = Cursor::new(Vec::with_capacity(wav.samples.len() * bits as usize / 8 + 64));
    {
        let mut w = hound::WavWriter::new(&mut cur, spec)?;
        let full = (1i64 << (bits - 1)) as f64;
        for &s in &wav.samples {
            let s = if s.is_finite() { s as f64 } else { 0.0 };
            let q = (s * full).round().clamp(-full, full - 1.0) as i32;
            w.write_sample(q)?;
        }
        w.finalize()?;
    }
    Ok(cur.into_inner())
}

/// Write `wav` to `path` as mono PCM WAV (`bits` = 16 or 24), atomically.
pub fn write_wav(path: &Path, wav: &Waveform, bits: u16) -> Result<(), AudioError> {
    let bytes = encode_wav(wav, bits).map_err(|source| AudioError::Write { path: path.to_path_buf(), source })?;
    unigesture_io::write_atomic(path, &bytes)?;
    Ok(())
}
