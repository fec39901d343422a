//! Decoding by content.
//!
//! The container is recognised from the first bytes (symphonia's probe ignores the file name;
//! this module only compares the two to warn when they disagree, e.g. an MP3 named `.wav`).
//! Decoded samples are converted to `f32` by symphonia's sample conversion (integer PCM `x`
//! of `b` bits becomes `x / 2^(b-1)`), then mixed to mono as the arithmetic mean of the
//! channels. The native sample rate is kept; see [`crate::load_speech`] for 16 kHz.
//! Decoding is gapless: encoder delay and padding, where the stream declares them (MP3 LAME/Xing
//! headers, Ogg granule positions), are trimmed, so sample 0 is the source's sample 0
//! and audio stays in sync with motion captured alongside it.
//!
//! Strictness: a file whose header declares more sample frames than it holds is a
//! [`AudioError::Truncated`] error unless [`DecodeOptions::allow_truncated`] is set, in which
//! case what is there is returned with a warning. Packets the codec rejects mid-stream are
//! skipped and reported in one warning (count and first reason). A panic inside the
//! third-party decoder on malformed input is caught and returned as [`AudioError::Corrupt`].
//! A sample rate outside [`SAMPLE_RATES`] is refused before decoding starts: a WAV's from its
//! `fmt ` chunk before the decoder sees the file (symphonia's reader panics on 0 Hz, and 1 Hz
//! would be resampled for ever), every container's from its stream parameters.

use std::io::Cursor;
use std::path::Path;

use symphonia::core::audio::SampleBuffer;
use symphonia::core::codecs::{DecoderOptions, CODEC_TYPE_NULL};
use symphonia::core::errors::Error as SymError;
use symphonia::core::formats::FormatOptions;
use symphonia::core::io::MediaSourceStream;
use symphonia::core::meta::MetadataOptions;
use symphonia::core::probe::Hint;

use crate::{AudioError, Waveform};

/// What a decoded file held, besides its mono samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// Mono mix at the file's native sample rate.
    pub waveform: Waveform,
    /// Channels in the file (before mixing).
    pub channels: usize,
    /// Container recognised from the content: "wav", "flac", "mp3", "ogg", "aiff", "caf",
    /// "mp4", "mkv", or "unknown".
    pub container: String,
    /// Codec short name as symphonia reports it, e.g. "pcm_s16le", "pcm_f32le", "flac",
    /// "mp3", "vorbis".
    pub codec: String,
    /// Bits per sample for PCM and FLAC; `None` for lossy codecs.
    pub bits_per_sample: Option<u32>,
    /// Problems found that did not stop decoding (name/content mismatch, skipped packets, ...).
    pub warnings: Vec<String>,
}

/// The sample rates audio is recorded at (telephone speech's 4 kHz to studio's 768 kHz); a file
/// or stream declaring another is refused with [`AudioError::BadSampleRate`].
pub const SAMPLE_RATES: std::ops::RangeInclusive<u32> = 4_000..=768_000;

/// `Err(BadSampleRate)` naming `name` when `rate` is outside [`SAMPLE_RATES`].
pub fn check_sample_rate(name: &str, rate: u32) -> Result<(), AudioError> {
    if SAMPLE_RATES.contains(&rate) {
        Ok(())
    } else {
        Err(AudioError::BadSampleRate { name: name.to_string(), rate })
    }
}

/// The sample rate a RIFF/RF64 WAVE file's `fmt ` chunk declares, if the bytes hold one.
fn wav_declared_rate(b: &[u8]) -> Option<u32> {
    if b.len() < 12 || !(b.starts_with(b"RIFF") || b.starts_with(b"RF64")) || &b[8..12] != b"WAVE" {
        return None;
    }
    let mut at = 12usize;
    while at + 8 <= b.len() {
        let size = u32::from_le_bytes(b[at + 4..at + 8].try_into().ok()?) as usize;
        if &b[at..at + 4] == b"fmt " {
            let rate = b.get(at + 12..at + 16)?;
            return Some(u32::from_le_bytes(rate.try_into().ok()?));
        }
        // chunks are padded to an even size
        at = at.checked_add(8)?.checked_add(size)?.checked_add(size & 1)?;
    }
    None
}

/// Decoding options; the default is strict.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeOptions {
    /// Return what a truncated file holds (with a warning) instead of an error.
    pub allow_truncated: bool,
}

/// Decode an audio file, recognising its format by content. Errors name the file.
pub fn decode_file(path: &Path) -> Result<Decoded, AudioError> {
    decode_file_with(path, DecodeOptions::default())
}

/// [`decode_file`] with options.
pub fn decode_file_with(path: &Path, opts: DecodeOptions) -> Result<Decoded, AudioError> {
    let bytes = unigesture_io::read(path)?;
    decode_bytes_with(bytes, &path.display().to_string(), opts)
}

/// Decode in-memory audio. `source_name` is used in messages and, through its extension, to
/// warn when the name and the content disagree; it never selects the decoder.
pub fn decode_bytes(bytes: Vec<u8>, source_name: &str) -> Result<Decoded, AudioError> {
    decode_bytes_with(bytes, source_name, DecodeOptions::default())
}

/// [`decode_bytes`] with options.
pub fn decode_bytes_with(bytes: Vec<u8>, source_name: &str, opts: DecodeOptions) -> Result<Decoded, AudioError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decode_inner(bytes, source_name, opts))).unwrap_or_else(|_| {
        Err(AudioError::Corrupt { name: source_name.to_string(), reason: "the decoder failed on malformed data".into() })
    })
}

fn decode_inner(bytes: Vec<u8>, source_name: &str, opts: DecodeOptions) -> Result<Decoded, AudioError> {
    let name = source_name.to_string();
    if bytes.is_empty() {
        return Err(AudioError::Empty { name });
    }
    let container = sniff_container(&bytes).to_string();
    if let Some(rate) = wav_declared_rate(&bytes) {
        check_sample_rate(&name, rate)?;
    }
    let mut warnings = Vec::new();
    if let Some(ext_kind) = extension_kind(source_name) {
        if container != "unknown" && ext_kind != container {
            warnings.push(format!(
                "{name}: content is {} but the file name says .{}; decoded as {}",
                container.to_uppercase(),
                extension(source_name).unwrap_or_default(),
                container.to_uppercase()
            ));
        }
    }

    let mss = MediaSourceStream::new(Box::new(Cursor::new(bytes)), Default::default());
    let probed = symphonia::default::get_probe()
        .format(&Hint::new(), mss, &FormatOptions { enable_gapless: true, ..Default::default() }, &MetadataOptions::default())
        .map_err(|e| match e {
            SymError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
                AudioError::Corrupt { name: name.clone(), reason: "file ends inside its header".into() }
            }
            SymError::Unsupported(_) if container == "unknown" => {
                AudioError::Unsupported { name: name.clone(), reason: "not WAV, FLAC, MP3, OGG or another known audio format".into() }
            }
            other => classify(&name, other),
        })?;
    let mut format = probed.format;
    let track = format
        .tracks()
        .iter()
        .find(|t| t.codec_params.codec != CODEC_TYPE_NULL)
        .ok_or_else(|| AudioError::Unsupported { name: name.clone(), reason: "no audio track".into() })?
        .clone();
    let params = &track.codec_params;
    let codec = symphonia::default::get_codecs()
        .get_codec(params.codec)
        .map(|d| d.short_name.to_string())
        .unwrap_or_else(|| format!("{:?}", params.codec));
    let mut decoder = symphonia::default::get_codecs()
        .make(params, &DecoderOptions::default())
        .map_err(|e| AudioError::Unsupported { name: name.clone(), reason: format!("codec {codec}: {e}") })?;
    let declared_frames = params.n_frames;
    if let Some(rate) = params.sample_rate {
        check_sample_rate(&name, rate)?;
    }
    let mut sample_rate = params.sample_rate.unwrap_or(0);
    let mut channels = params.channels.map(|c| c.count()).unwrap_or(0);
    let bits_per_sample = params.bits_per_sample;

    let mut mono: Vec<f32> = Vec::new();
    let mut skipped = 0usize;
    let mut first_skip: Option<String> = None;
    loop {
        let packet = match format.next_packet() {
            Ok(p) => p,
            Err(SymError::IoError(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                break;
            }
            Err(SymError::ResetRequired) => {
                warnings.push(format!("{name}: stream changes parameters mid-way; decoded the first part only"));
                break;
            }
            Err(SymError::DecodeError(msg)) => {
                // A malformed container block: stop here, keeping what was decoded.
                warnings.push(format!("{name}: stopped at a malformed block: {msg}"));
                break;
            }
            Err(e) => return Err(classify(&name, e)),
        };
        if packet.track_id() != track.id {
            continue;
        }
        match decoder.decode(&packet) {
            Ok(buf) => {
                let spec = *buf.spec();
                if buf.frames() == 0 {
                    continue;
                }
                check_sample_rate(&name, spec.rate)?;
                sample_rate = spec.rate;
                let ch = spec.channels.count().max(1);
                if channels == 0 {
                    channels = ch;
                }
                let mut sb = SampleBuffer::<f32>::new(buf.capacity() as u64, spec);
                sb.copy_interleaved_ref(buf);
                let inter = sb.samples();
                let inv = 1.0 / ch as f32;
                mono.extend(inter.chunks_exact(ch).map(|f| f.iter().sum::<f32>() * inv));
            }
            Err(SymError::DecodeError(msg)) => {
                skipped += 1;
                first_skip.get_or_insert_with(|| msg.to_string());
            }
            Err(SymError::IoError(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                break;
            }
            Err(e) => return Err(classify(&name, e)),
        }
    }
    if skipped > 0 {
        warnings.push(format!("{name}: skipped {skipped} undecodable packet(s) (first: {})", first_skip.unwrap_or_default()));
    }
    if mono.is_empty() {
        if let Some(d) = declared_frames.filter(|&d| d > 0) {
            return Err(AudioError::Truncated { name, declared: d, got: 0 });
        }
        return Err(AudioError::NoSamples { name });
    }
    if sample_rate == 0 {
        return Err(AudioError::BadSampleRate { name, rate: 0 });
    }
    let got = mono.len() as u64;
    if let Some(declared) = declared_frames {
        // Lossy codecs report an estimate (and priming/padding shifts it by a frame or so):
        // only PCM-like codecs with exact counts are held to the header.
        let exact = bits_per_sample.is_some();
        if exact && got < declared {
            if opts.allow_truncated {
                warnings.push(format!("{name}: truncated: header declares {declared} sample frames, only {got} present"));
            } else {
                return Err(AudioError::Truncated { name, declared, got });
            }
        }
    }
    Ok(Decoded { waveform: Waveform::new(mono, sample_rate), channels: channels.max(1), container, codec, bits_per_sample, warnings })
}

fn classify(name: &str, e: SymError) -> AudioError {
    let name = name.to_string();
    match e {
        SymError::Unsupported(what) => AudioError::Unsupported { name, reason: what.to_string() },
        SymError::IoError(io) => AudioError::Stream { name, what: "corrupt audio: read error".into(), source: io.into() },
        SymError::DecodeError(msg) => AudioError::Corrupt { name, reason: msg.to_string() },
        SymError::LimitError(msg) => AudioError::Corrupt { name, reason: format!("limit reached: {msg}") },
        SymError::SeekError(_) => AudioError::Corrupt { name, reason: "seek failed".into() },
        SymError::ResetRequired => AudioError::Corrupt { name, reason: "decoder reset required".into() },
    }
}

/// The container named by the first bytes, as a lower-case short name.
pub fn sniff_container(b: &[u8]) -> &'static str {
    let at = |o: usize, m: &[u8]| b.len() >= o + m.len() && &b[o..o + m.len()] == m;
    if (at(0, b"RIFF") || at(0, b"RIFX") || at(0, b"RF64")) && at(8, b"WAVE") {
        "wav"
    } else if at(0, b"fLaC") {
        "flac"
    } else if at(0, b"OggS") {
        "ogg"
    } else if at(0, b"FORM") && (at(8, b"AIFF") || at(8, b"AIFC")) {
        "aiff"
    } else if at(0, b"caff") {
        "caf"
    } else if at(4, b"ftyp") {
        "mp4"
    } else if at(0, &[0x1A, 0x45, 0xDF, 0xA3]) {
        "mkv"
    } else if at(0, b"ID3") || (b.len() >= 2 && b[0] == 0xFF && (b[1] & 0xE0) == 0xE0) {
        "mp3"
    } else {
        "unknown"
    }
}

fn extension(name: &str) -> Option<String> {
    Path::new(name).extension().map(|e| e.to_string_lossy().to_lowercase())
}

fn extension_kind(name: &str) -> Option<&'static str> {
    Some(match extension(name)?.as_str() {
        "wav" | "wave" => "wav",
        "flac" => "flac",
        "mp3" => "mp3",
        "ogg" | "oga" => "ogg",
        "aif" | "aiff" | "aifc" => "aiff",
        "caf" => "caf",
        "m4a" | "mp4" => "mp4",
        "mka" | "mkv" | "webm" => "mkv",
        _ => return None,
    })
}
