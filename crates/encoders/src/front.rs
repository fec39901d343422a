//! The encoders as [`AudioFeatures`] front ends (chunked, see [`crate::chunk`]).

use unigesture_audio::Waveform;
use unigesture_features::{AudioFeatures, FeatureError, FeatureMatrix};

use crate::chunk::{plan, ChunkConfig};
use crate::wav2vec2::{normalize, SpeechEncoder};
use crate::whisper::{WhisperEncoder, SAMPLE_RATE, WINDOW_SAMPLES};
use crate::EncoderError;

fn check_audio(name: &str, wav: &Waveform) -> Result<(), FeatureError> {
    if wav.sample_rate != SAMPLE_RATE {
        return Err(FeatureError::WrongSampleRate { extractor: name.into(), expected: SAMPLE_RATE, got: wav.sample_rate });
    }
    if let Some(index) = wav.samples.iter().position(|v| !v.is_finite()) {
        return Err(FeatureError::NonFinite { extractor: name.into(), index });
    }
    Ok(())
}

fn check_layer(spec: &str, layer: Option<usize>, n_layers: usize) -> Result<(), EncoderError> {
    match layer {
        Some(l) if l > n_layers => Err(EncoderError::BadSpec {
            spec: spec.into(),
            reason: format!("layer {l} does not exist (the model has hidden states 0..={n_layers})"),
        }),
        _ => Ok(()),
    }
}

fn name_with_chunk(spec: &str, chunk: ChunkConfig, default: ChunkConfig) -> String {
    if chunk == default {
        spec.to_string()
    } else {
        format!("{spec}#window={}s,context={}s", chunk.window_s, chunk.context_s)
    }
}

/// wav2vec 2.0 / HuBERT / WavLM features: hidden state `layer` (`None`: `last_hidden_state`),
/// 50 frames per second with the standard conv stack.
#[derive(Debug)]
pub struct SpeechFeatures {
    pub encoder: SpeechEncoder,
    pub layer: Option<usize>,
    pub chunk: ChunkConfig,
    spec: String,
}

impl SpeechFeatures {
    pub fn new(encoder: SpeechEncoder, layer: Option<usize>, chunk: ChunkConfig, spec: &str) -> Result<Self, EncoderError> {
        check_layer(spec, layer, encoder.num_layers())?;
        let (_, hop) = encoder.config.receptive_field_and_hop();
        if chunk.frames(SAMPLE_RATE as f64 / hop as f64).is_none() {
            return Err(EncoderError::BadSpec {
                spec: spec.into(),
                reason: format!("chunk window {} s must exceed twice the context {} s", chunk.window_s, chunk.context_s),
            });
        }
        Ok(Self { encoder, layer, chunk, spec: spec.to_string() })
    }
}

impl AudioFeatures for SpeechFeatures {
    fn name(&self) -> String {
        name_with_chunk(&self.spec, self.chunk, ChunkConfig::default())
    }
    fn dim(&self) -> usize {
        self.encoder.config.hidden_size
    }
    fn native_fps(&self) -> f64 {
        SAMPLE_RATE as f64 / self.encoder.config.receptive_field_and_hop().1 as f64
    }
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        check_audio(&self.name(), wav)?;
        let cfg = &self.encoder.config;
        let (rf, hop) = cfg.receptive_field_and_hop();
        let n = cfg.frames_for_samples(wav.samples.len());
        if n == 0 {
            return Err(FeatureError::TooShort { extractor: self.name(), samples: wav.samples.len(), needed: rf });
        }
        // normalise over the whole file once (what a single pass would see)
        let x: std::borrow::Cow<[f32]> =
            if self.encoder.normalize { normalize(&wav.samples).into() } else { wav.samples.as_slice().into() };
        let (w, c) = self.chunk.frames(self.native_fps()).expect("checked in new");
        let spans = plan(n, w, c);
        // "group" norm: statistics of the whole file, as one pass would use (20-s blocks)
        let stats = if spans.len() > 1 { self.encoder.model.group_stats(&x, 64_000, &self.encoder.device) } else { None };
        let dim = self.dim();
        let mut out = FeatureMatrix::zeros(self.native_fps(), n, dim);
        for span in spans {
            let s0 = hop * span.window.start;
            // The window that ends at the file's end runs to its last sample: the samples past
            // the last full frame give no output frame but are part of the first conv's
            // output, which the "group" norm's statistics span (a single window then sees
            // exactly the input of one pass).
            let s1 = if span.window.end == n { x.len() } else { hop * (span.window.end - 1) + rf };
            let h = self.encoder.layer_output_prepared(&x[s0..s1], self.layer, stats.as_ref());
            let vals = h.into_data().try_into_vec::<f32>().map_err(|e| FeatureError::Backend(Box::new(e)))?;
            debug_assert_eq!(vals.len(), span.window.len() * dim);
            let off = span.keep.start - span.window.start;
            out.data[span.keep.start * dim..span.keep.end * dim].copy_from_slice(&vals[off * dim..(off + span.keep.len()) * dim]);
        }
        Ok(out)
    }
}

/// Whisper encoder features: hidden state `layer` (`None`: `last_hidden_state`), 50 per second.
#[derive(Debug)]
pub struct WhisperFeatures {
    pub encoder: WhisperEncoder,
    pub layer: Option<usize>,
    pub chunk: ChunkConfig,
    spec: String,
}

/// Samples per Whisper encoder frame (mel hop 160 × conv stride 2).
pub const WHISPER_HOP: usize = 320;

impl WhisperFeatures {
    /// `chunk.window_s` must be 30 (Whisper's window); the context is free.
    pub fn new(encoder: WhisperEncoder, layer: Option<usize>, chunk: ChunkConfig, spec: &str) -> Result<Self, EncoderError> {
        check_layer(spec, layer, encoder.num_layers())?;
        if chunk.window_s != 30.0 || chunk.frames(50.0).is_none() {
            return Err(EncoderError::BadSpec {
                spec: spec.into(),
                reason: format!("Whisper needs 30-s windows with context < 15 s (got {} s / {} s)", chunk.window_s, chunk.context_s),
            });
        }
        Ok(Self { encoder, layer, chunk, spec: spec.to_string() })
    }
}

impl AudioFeatures for WhisperFeatures {
    fn name(&self) -> String {
        name_with_chunk(&self.spec, self.chunk, ChunkConfig::whisper_default())
    }
    fn dim(&self) -> usize {
        self.encoder.config.d_model
    }
    fn native_fps(&self) -> f64 {
        (SAMPLE_RATE as usize / WHISPER_HOP) as f64
    }
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        check_audio(&self.name(), wav)?;
        let len = wav.samples.len();
        // frame j is centred on sample 320 j
        let n = len.div_ceil(WHISPER_HOP);
        if n == 0 {
            return Err(FeatureError::TooShort { extractor: self.name(), samples: 0, needed: 1 });
        }
        let (w, c) = self.chunk.frames(self.native_fps()).expect("checked in new");
        let dim = self.dim();
        let mut out = FeatureMatrix::zeros(self.native_fps(), n, dim);
        for span in plan(n, w, c) {
            let s0 = WHISPER_HOP * span.window.start;
            let s1 = (s0 + WINDOW_SAMPLES).min(len);
            let h = self.encoder.layer_output(&wav.samples[s0..s1], self.layer);
            let vals = h.into_data().try_into_vec::<f32>().map_err(|e| FeatureError::Backend(Box::new(e)))?;
            let off = span.keep.start - span.window.start;
            out.data[span.keep.start * dim..span.keep.end * dim].copy_from_slice(&vals[off * dim..(off + span.keep.len()) * dim]);
        }
        Ok(out)
    }
}
