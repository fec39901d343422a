//! The in-memory waveform every other crate consumes.

/// The sample rate every speech model in unigesture reads (Hz).
pub const SPEECH_RATE: u32 = 16_000;

/// Mono audio: `samples` in [-1, 1] (nominal; decoders do not clip), at `sample_rate` Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct Waveform {
    pub samples: Vec<f32>,
    pub sample_rate: u32,
}

impl Waveform {
    pub fn new(samples: Vec<f32>, sample_rate: u32) -> Self {
        Self { samples, sample_rate }
    }

    /// Duration in seconds (`samples.len() / sample_rate`; 0 for a zero rate).
    pub fn duration_s(&self) -> f64 {
        if self.sample_rate == 0 {
            0.0
        } else {
            self.samples.len() as f64 / self.sample_rate as f64
        }
    }
}
