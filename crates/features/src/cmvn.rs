//! Per-utterance feature normalisation (spec suffix `+cmvn`, e.g. `"mel+cmvn"`): every column of
//! a front end's native features shifted to mean 0 and scaled to standard deviation 1 over the
//! whole utterance, `y[t, d] = (x[t, d] − μ_d) / max(σ_d, σ_min)` with `μ_d`, `σ_d` the mean and
//! (population) standard deviation of column `d` over the utterance's frames.
//!
//! What it removes is what a speaker's voice and a recording add to every frame alike: the
//! loudness level (energy, the log-mel bands' offset), the mean spectral envelope (the vocal
//! tract's long-term average, the microphone), the pitch register (f0); what is left is how
//! each frame differs from the rest of the utterance, which is what the face and gestures follow.
//!
//! Streaming ([`crate::FeatureStream`]) cannot see the whole utterance: its frames are computed
//! from the audio of the receptive field around them (10 s before, the inner front end's
//! look-ahead after), so live features are normalised over the last 10 s instead, not exactly
//! the offline ones (`exact: false`). Written here: a mean and a standard deviation per column.

use unigesture_audio::Waveform;

use crate::{AudioFeatures, FeatureError, FeatureMatrix, ReceptiveField};

/// The spec suffix that selects per-utterance normalisation.
pub const CMVN_SUFFIX: &str = "+cmvn";

/// Columns whose standard deviation is below this are only centred (a constant column is 0).
pub const SIGMA_MIN: f64 = 1e-3;

/// Seconds of audio before a frame that streaming normalises over.
pub const STREAM_CONTEXT_S: f64 = 10.0;

/// `inner`'s features, normalised per utterance (module docs).
pub struct UtteranceNorm {
    inner: Box<dyn AudioFeatures>,
}

impl UtteranceNorm {
    pub fn new(inner: Box<dyn AudioFeatures>) -> Self {
        Self { inner }
    }
}

/// Normalise every column of `m` in place over its frames (module docs).
pub fn normalise_columns(m: &mut FeatureMatrix) {
    if m.frames == 0 {
        return;
    }
    let n = m.frames as f64;
    for d in 0..m.dim {
        let mean = (0..m.frames).map(|t| m.data[t * m.dim + d] as f64).sum::<f64>() / n;
        let var = (0..m.frames).map(|t| (m.data[t * m.dim + d] as f64 - mean).powi(2)).sum::<f64>() / n;
        let scale = 1.0 / var.sqrt().max(SIGMA_MIN);
        for t in 0..m.frames {
            let x = &mut m.data[t * m.dim + d];
            *x = ((*x as f64 - mean) * scale) as f32;
        }
    }
}

impl AudioFeatures for UtteranceNorm {
    fn name(&self) -> String {
        format!("{}{CMVN_SUFFIX}", self.inner.name())
    }
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn native_fps(&self) -> f64 {
        self.inner.native_fps()
    }
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        let mut m = self.inner.extract_native(wav)?;
        normalise_columns(&mut m);
        Ok(m)
    }
    fn receptive_field(&self) -> ReceptiveField {
        let inner = self.inner.receptive_field();
        let rate = unigesture_audio::SPEECH_RATE as f64;
        ReceptiveField { before: inner.before.max((STREAM_CONTEXT_S * rate) as usize), after: inner.after, exact: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MelFeatures;

    /// A 4 Hz syllable rhythm on a harmonic tone plus broadband noise (so that every mel band
    /// has energy above the front end's 1e-10 floor), times `gain`.
    fn tone(f0: f64, gain: f32, seconds: f64) -> Waveform {
        let n = (seconds * 16_000.0) as usize;
        let mut lcg = 12345u64;
        let s = (0..n)
            .map(|i| {
                let t = i as f64 / 16_000.0;
                lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let noise = ((lcg >> 40) as f64 / (1u64 << 24) as f64 - 0.5) as f32;
                let env = (0.6 - 0.4 * (2.0 * std::f64::consts::PI * 4.0 * t).cos()) as f32;
                let harm: f32 = (1..6).map(|h| ((2.0 * std::f64::consts::PI * f0 * h as f64 * t).sin() / h as f64) as f32).sum();
                gain * env * (harm + 0.2 * noise)
            })
            .collect();
        Waveform::new(s, 16_000)
    }

    #[test]
    fn columns_have_zero_mean_and_unit_std() {
        let f = UtteranceNorm::new(Box::new(MelFeatures::default()));
        assert_eq!(f.name(), "mel+cmvn");
        let m = f.extract_native(&tone(150.0, 0.3, 2.0)).unwrap();
        for d in [0, 20, 79, 80, 83] {
            let c = m.column(d);
            let mean = c.iter().map(|&x| x as f64).sum::<f64>() / c.len() as f64;
            let sd = (c.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / c.len() as f64).sqrt();
            assert!(mean.abs() < 1e-4, "column {d}: mean {mean}");
            assert!((sd - 1.0).abs() < 1e-3, "column {d}: std {sd}");
        }
    }

    /// The point of it: a louder recording of the same sound gives the same features (the mel
    /// bands and energy shift by a constant number of dB, which the per-utterance mean removes),
    /// where the plain front end's features differ by that offset.
    #[test]
    fn loudness_is_removed() {
        let plain = MelFeatures::default();
        let norm = UtteranceNorm::new(Box::new(MelFeatures::default()));
        let (quiet, loud) = (tone(150.0, 0.1, 2.0), tone(150.0, 0.4, 2.0));
        let diff = |a: &FeatureMatrix, b: &FeatureMatrix, cols: std::ops::Range<usize>| {
            let mut s = 0.0f64;
            for t in 0..a.frames {
                for d in cols.clone() {
                    s += (a.data[t * a.dim + d] - b.data[t * b.dim + d]).abs() as f64;
                }
            }
            s / (a.frames * cols.len()) as f64
        };
        let (pq, pl) = (plain.extract_native(&quiet).unwrap(), plain.extract_native(&loud).unwrap());
        let (nq, nl) = (norm.extract_native(&quiet).unwrap(), norm.extract_native(&loud).unwrap());
        let (dp, dn) = (diff(&pq, &pl, 0..81), diff(&nq, &nl, 0..81));
        eprintln!("log-mel + energy: plain |Δ| {dp:.3} dB, normalised |Δ| {dn:.5}");
        assert!((dp - 12.04).abs() < 0.1, "the plain features differ by the 12.04 dB gain, not {dp}");
        assert!(dn < 1e-3, "normalised features of the same sound at another level differ by {dn}");
    }

    #[test]
    fn constant_columns_become_zero() {
        let mut m = FeatureMatrix::new(100.0, 3, 2, vec![5.0, 1.0, 5.0, 2.0, 5.0, 3.0]);
        normalise_columns(&mut m);
        assert_eq!(m.column(0), vec![0.0; 3]);
        let c = m.column(1);
        assert!((c[0] + 1.2247449).abs() < 1e-6 && c[1].abs() < 1e-7 && (c[2] - 1.2247449).abs() < 1e-6, "{c:?}");
    }
}
