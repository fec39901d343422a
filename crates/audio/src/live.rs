//! Audio that arrives over time, for `unigesture live`: a source thread sends blocks of 16 kHz
//! mono samples, each stamped with the instant it became available (what latency is measured
//! from), over a channel.
//!
//! - [`paced_file`]: a file decoded and resampled up front (exactly as offline), then released
//!   block by block at real-time pace: block `k` at `start + (k + 1) · block`, when its last
//!   sample would have been heard. Tests and benches run the live path without a sound card.
//! - [`pcm_reader`]: raw little-endian 16-bit PCM (any rate and channel count) from a reader
//!   such as stdin, at whatever pace it comes; mixed to mono and resampled as it streams.
//! - [`microphone`] (cargo feature `mic`, cpal): the default input device, any format it offers.
//!
//! [`StreamResampler`] is the streaming counterpart of [`crate::resample`]: the same rubato
//! sinc filter on fixed 10 ms input blocks. Unlike the offline function it does not correct
//! the filter's alignment (it cannot look back before the stream started): its output lags by
//! the filter's half length, 128 input samples (3 ms at 44.1 kHz).

use std::io::Read;
use std::sync::mpsc::{sync_channel, Receiver};
use std::time::{Duration, Instant};

use rubato::{Resampler, SincFixedIn};

use crate::{AudioError, Waveform, SPEECH_RATE};

/// Samples that arrived together.
#[derive(Debug, Clone, PartialEq)]
pub struct AudioBlock {
    /// 16 kHz mono.
    pub samples: Vec<f32>,
    /// When the block's last sample was available.
    pub available_at: Instant,
}

/// The receiving end of a source; `Err` ends the stream with the source's problem (the device
/// disappeared, the reader failed), a closed channel ends it normally.
pub type AudioBlocks = Receiver<Result<AudioBlock, AudioError>>;

/// Blocks queued between a source and its consumer before the source waits (a paced source)
/// or drops audio (the microphone: a consumer that falls this far behind loses blocks, counted
/// in a warning block rather than stalling the device).
const QUEUE: usize = 256;

/// Block length of the paced and PCM sources.
pub const BLOCK: Duration = Duration::from_millis(10);

/// `wav` (any rate; resampled to 16 kHz first) released at real-time pace in [`BLOCK`]s.
/// `speed` > 1 plays faster than real time (benches); the stamps follow the release.
pub fn paced_file(wav: &Waveform, speed: f64) -> Result<AudioBlocks, AudioError> {
    let wav = crate::resample(wav, SPEECH_RATE)?;
    if !(speed > 0.0 && speed.is_finite()) {
        return Err(AudioError::Resample { from: wav.sample_rate, to: SPEECH_RATE, reason: format!("pace {speed} must be positive") });
    }
    let (tx, rx) = sync_channel(QUEUE);
    let per_block = (SPEECH_RATE as f64 * BLOCK.as_secs_f64()).round() as usize;
    std::thread::Builder::new()
        .name("paced-file".into())
        .spawn(move || {
            let start = Instant::now();
            for (k, c) in wav.samples.chunks(per_block).enumerate() {
                let due = start + BLOCK.mul_f64((k as f64 + c.len() as f64 / per_block as f64) / speed);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                if tx.send(Ok(AudioBlock { samples: c.to_vec(), available_at: Instant::now() })).is_err() {
                    return; // the consumer stopped
                }
            }
        })
        .map_err(|e| AudioError::Stream { name: "paced file".into(), what: "cannot start the file thread".into(), source: e.into() })?;
    Ok(rx)
}

/// The most interleaved channels a raw PCM stream may declare (multichannel recorders stay far below).
pub const MAX_CHANNELS: usize = 64;

/// Raw s16le PCM at `rate` Hz with `channels` interleaved channels from `reader` (e.g. stdin),
/// mixed to mono, resampled to 16 kHz, sent as it is read. `name` names the stream in errors.
pub fn pcm_reader(mut reader: impl Read + Send + 'static, rate: u32, channels: usize, name: &str) -> Result<AudioBlocks, AudioError> {
    if channels == 0 || channels > MAX_CHANNELS {
        return Err(AudioError::Unsupported { name: name.into(), reason: format!("{channels} channels (1 to {MAX_CHANNELS})") });
    }
    crate::check_sample_rate(name, rate)?;
    let mut rs = StreamResampler::new(rate, SPEECH_RATE).map_err(|_| AudioError::BadSampleRate { name: name.into(), rate })?;
    let (tx, rx) = sync_channel(QUEUE);
    let name = name.to_string();
    let bytes_per_block = (rate as f64 * BLOCK.as_secs_f64()).ceil() as usize * channels * 2;
    std::thread::Builder::new()
        .name("pcm-reader".into())
        .spawn(move || {
            let mut buf = vec![0u8; bytes_per_block];
            let mut carry: Vec<u8> = Vec::new();
            loop {
                let n = match reader.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => {
                        let _ = tx.send(Err(AudioError::Stream {
                            name: name.clone(),
                            what: "corrupt audio: read failed".into(),
                            source: e.into(),
                        }));
                        return;
                    }
                };
                carry.extend_from_slice(&buf[..n]);
                let frame = 2 * channels;
                let whole = carry.len() / frame * frame;
                let mono = mix_s16le(&carry[..whole], channels);
                carry.drain(..whole);
                match rs.push(&mono) {
                    Ok(out) if out.is_empty() => {}
                    Ok(out) => {
                        if tx.send(Ok(AudioBlock { samples: out, available_at: Instant::now() })).is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                }
            }
            if let Ok(out) = rs.flush() {
                let _ = tx.send(Ok(AudioBlock { samples: out, available_at: Instant::now() }));
            }
        })
        .map_err(|e| AudioError::Stream {
            name: "stdin".into(),
            what: "corrupt audio: cannot start the reader thread".into(),
            source: e.into(),
        })?;
    Ok(rx)
}

fn mix_s16le(bytes: &[u8], channels: usize) -> Vec<f32> {
    bytes
        .chunks_exact(2 * channels)
        .map(|f| f.chunks_exact(2).map(|s| i16::from_le_bytes([s[0], s[1]]) as f32 / 32768.0).sum::<f32>() / channels as f32)
        .collect()
}

/// Streaming sinc resampler to 16 kHz (module docs); a pass-through when the rates match.
pub struct StreamResampler {
    inner: Option<SincFixedIn<f32>>,
    pending: Vec<f32>,
    from: u32,
    to: u32,
}

impl StreamResampler {
    pub fn new(from: u32, to: u32) -> Result<Self, AudioError> {
        let err = |reason: String| AudioError::Resample { from, to, reason };
        if from == 0 || to == 0 {
            return Err(err("sample rates must be positive".into()));
        }
        let inner = if from == to {
            None
        } else {
            let chunk = (from as f64 * BLOCK.as_secs_f64()).ceil() as usize;
            Some(
                SincFixedIn::<f32>::new(to as f64 / from as f64, 1.0, crate::resample::sinc_params(), chunk, 1)
                    .map_err(|e| AudioError::Resampler { from, to, path: None, source: e.into() })?,
            )
        };
        Ok(Self { inner, pending: Vec::new(), from, to })
    }

    /// Resample what has arrived; returns the output samples that are ready.
    pub fn push(&mut self, samples: &[f32]) -> Result<Vec<f32>, AudioError> {
        let Some(rs) = self.inner.as_mut() else { return Ok(samples.to_vec()) };
        self.pending.extend_from_slice(samples);
        let mut out = Vec::new();
        let mut pos = 0;
        while self.pending.len() - pos >= rs.input_frames_next() {
            let need = rs.input_frames_next();
            let y = rs.process(&[&self.pending[pos..pos + need]], None).map_err(|e| AudioError::Resampler {
                from: self.from,
                to: self.to,
                path: None,
                source: e.into(),
            })?;
            out.extend_from_slice(&y[0]);
            pos += need;
        }
        self.pending.drain(..pos);
        Ok(out)
    }

    /// The stream ended: resample the rest (the filter's tail zero-padded).
    pub fn flush(&mut self) -> Result<Vec<f32>, AudioError> {
        let Some(rs) = self.inner.as_mut() else { return Ok(Vec::new()) };
        let rest = std::mem::take(&mut self.pending);
        let y = rs.process_partial(Some(&[&rest[..]]), None).map_err(|e| AudioError::Resampler {
            from: self.from,
            to: self.to,
            path: None,
            source: e.into(),
        })?;
        Ok(y.into_iter().next().unwrap_or_default())
    }
}

#[cfg(feature = "mic")]
pub use mic::microphone;

#[cfg(feature = "mic")]
mod mic {
    use super::*;
    use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};

    /// The default input device, mixed to mono and resampled to 16 kHz. Keep the returned
    /// [`MicStream`] alive while recording. A device error (unplugged) arrives as an `Err`
    /// block; a consumer that falls [`QUEUE`] blocks behind loses audio rather than stalling
    /// the device ([`MicStream::dropped`] counts it).
    pub fn microphone() -> Result<(MicStream, AudioBlocks), AudioError> {
        let name = "microphone".to_string();
        let unsupported = |reason: String| AudioError::Unsupported { name: name.clone(), reason };
        let host = cpal::default_host();
        let device = host.default_input_device().ok_or_else(|| unsupported("no default input device".into()))?;
        let config = device.default_input_config().map_err(|e| unsupported(format!("no input configuration: {e}")))?;
        let rate = config.sample_rate();
        let channels = config.channels() as usize;
        let (tx, rx) = sync_channel(QUEUE);
        let dropped = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let mut rs = StreamResampler::new(rate, SPEECH_RATE)?;
        let data_tx: std::sync::mpsc::SyncSender<Result<AudioBlock, AudioError>> = tx.clone();
        let dropped_cb = dropped.clone();
        let mut deliver = move |mono: Vec<f32>| {
            let out = match rs.push(&mono) {
                Ok(out) if out.is_empty() => return,
                Ok(out) => Ok(AudioBlock { samples: out, available_at: Instant::now() }),
                Err(e) => Err(e),
            };
            if let Err(std::sync::mpsc::TrySendError::Full(Ok(b))) = data_tx.try_send(out) {
                dropped_cb.fetch_add(b.samples.len(), std::sync::atomic::Ordering::Relaxed);
            }
        };
        let err_tx = tx;
        let on_error = move |e: cpal::Error| {
            let _ = err_tx.try_send(Err(AudioError::Corrupt { name: "microphone".into(), reason: e.to_string() }));
        };
        let stream = match config.sample_format() {
            cpal::SampleFormat::F32 => device.build_input_stream(
                config.into(),
                move |d: &[f32], _| deliver(d.chunks(channels).map(|f| f.iter().sum::<f32>() / channels as f32).collect()),
                on_error,
                None,
            ),
            cpal::SampleFormat::I16 => device.build_input_stream(
                config.into(),
                move |d: &[i16], _| {
                    deliver(d.chunks(channels).map(|f| f.iter().map(|&s| s as f32 / 32768.0).sum::<f32>() / channels as f32).collect())
                },
                on_error,
                None,
            ),
            other => return Err(unsupported(format!("sample format {other:?}"))),
        }
        .map_err(|e| unsupported(format!("cannot open the input stream: {e}")))?;
        stream.play().map_err(|e| unsupported(format!("cannot start recording: {e}")))?;
        Ok((MicStream { _stream: stream, dropped }, rx))
    }

    /// Keeps the device recording while alive.
    pub struct MicStream {
        _stream: cpal::Stream,
        dropped: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    }

    impl MicStream {
        /// 16 kHz samples lost because the consumer fell behind.
        pub fn dropped(&self) -> usize {
            self.dropped.load(std::sync::atomic::Ordering::Relaxed)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(rate: u32, seconds: f64, hz: f32) -> Vec<f32> {
        (0..(rate as f64 * seconds) as usize).map(|i| 0.5 * (std::f32::consts::TAU * hz * i as f32 / rate as f32).sin()).collect()
    }

    #[test]
    fn paced_file_releases_every_sample_at_real_time_pace() {
        let wav = Waveform::new(tone(16_000, 0.3, 200.0), 16_000);
        let t0 = Instant::now();
        let rx = paced_file(&wav, 1.0).unwrap();
        let blocks: Vec<AudioBlock> = rx.iter().map(|b| b.unwrap()).collect();
        let all: Vec<f32> = blocks.iter().flat_map(|b| b.samples.iter().copied()).collect();
        assert_eq!(all, wav.samples);
        assert_eq!(blocks.len(), 30);
        // Block k is not released before its last sample would have been heard.
        let mut heard = 0usize;
        for b in &blocks {
            heard += b.samples.len();
            let due = Duration::from_secs_f64(heard as f64 / 16_000.0);
            assert!(b.available_at.duration_since(t0) + Duration::from_millis(2) >= due, "released early");
        }
    }

    #[test]
    fn pcm_streams_of_any_bytes_end_cleanly() {
        // odd lengths, a half sample at the end, random bytes, any of the accepted rates and
        // channel counts: every stream ends, each block finite, nothing panics
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for case in 0..40 {
            let len = (next() % 20_000) as usize;
            let bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            let rate = [8_000u32, 11_025, 16_000, 44_100, 48_000, 96_000][case % 6];
            let channels = 1 + case % 5;
            let rx = pcm_reader(std::io::Cursor::new(bytes), rate, channels, "stdin").unwrap();
            for block in rx {
                match block {
                    Ok(b) => assert!(b.samples.iter().all(|v| v.is_finite()), "case {case}"),
                    Err(e) => assert!(e.to_string().contains("stdin"), "case {case}: {e}"),
                }
            }
        }
    }

    #[test]
    fn pcm_reader_mixes_channels_and_resamples_to_16k() {
        let left = tone(48_000, 1.0, 300.0);
        let mut bytes = Vec::new();
        for &l in &left {
            let v = (l * 32767.0) as i16;
            bytes.extend_from_slice(&v.to_le_bytes());
            bytes.extend_from_slice(&(-v).to_le_bytes()); // the right channel cancels the left...
        }
        let rx = pcm_reader(std::io::Cursor::new(bytes.clone()), 48_000, 2, "stdin").unwrap();
        let out: Vec<f32> = rx.iter().flat_map(|b| b.unwrap().samples).collect();
        assert!((out.len() as i64 - 16_000).abs() < 400, "{} samples", out.len());
        assert!(out.iter().all(|s| s.abs() < 1e-3), "opposite channels mix to silence");
        // ...and a mono stream keeps its tone at a third of the samples.
        let mono: Vec<u8> = left.iter().flat_map(|&l| ((l * 32767.0) as i16).to_le_bytes()).collect();
        let out: Vec<f32> =
            pcm_reader(std::io::Cursor::new(mono), 48_000, 1, "stdin").unwrap().iter().flat_map(|b| b.unwrap().samples).collect();
        let rms = (out[2000..14000].iter().map(|s| s * s).sum::<f32>() / 12000.0).sqrt();
        assert!((rms - 0.5 / 2f32.sqrt()).abs() < 0.01, "rms {rms}");
    }

    #[test]
    fn a_failing_reader_ends_the_stream_with_an_error() {
        struct Broken;
        impl Read for Broken {
            fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
                Err(std::io::Error::other("device gone"))
            }
        }
        let rx = pcm_reader(Broken, 16_000, 1, "stdin").unwrap();
        let e = rx.recv().unwrap().unwrap_err().to_string();
        assert!(e.contains("stdin") && e.contains("device gone"), "{e}");
        assert!(pcm_reader(Broken, 0, 1, "stdin").is_err());
    }
}
