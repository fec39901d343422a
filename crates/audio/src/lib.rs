//! unigesture-audio: decode WAV/FLAC/MP3/OGG by sniffing content, mix to mono, resample to
//! 16 kHz, write WAV.

mod waveform;

pub use waveform::{Waveform, SPEECH_RATE};
