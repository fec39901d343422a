//! The built-in front end (`"mel"`): log-mel, energy, f0 + voicing and onset strength at
//! 100 fps, computed to match librosa 0.11 (fixtures by `scripts/features_reference.py`).
//!
//! Input: mono 16 kHz. Frame `t` (t = 0 .. 1 + n/160) is centred on sample `160 t`; the signal
//! is zero-padded at both ends (librosa `center=True, pad_mode="constant"`). All arithmetic is
//! in f64; the output is rounded to f32. Columns ([`MEL_COLUMNS`]):
//!
//! - `0..80` log-mel in dB: `10 log10(max(1e-10, Σ_k W[m,k] |X_t[k]|²))`, with `X_t` the
//!   512-point real FFT of the frame's 400 samples times a periodic Hann window
//!   (`0.5 − 0.5 cos(2π n / 400)`, centred in the 512 FFT frame) and `W` the Slaney-style mel
//!   filterbank of librosa (`htk=False, norm="slaney"`: linear below 1 kHz, log above, triangles
//!   between 82 mel-spaced edges from 0 to 8000 Hz, each scaled by `2 / (f[m+2] − f[m])`).
//!   No global `top_db` clipping, so a frame depends only on its own samples.
//! - `80` energy in dB: `10 log10(max(1e-10, mean(x²)))` over the frame's 400 samples (no
//!   window) = librosa `amplitude_to_db(rms(frame_length=400), amin=1e-5, top_db=None)`.
//! - `81` f0 in Hz: librosa's YIN (`librosa.yin`, fmin 60 Hz, fmax 500 Hz, frame 1024,
//!   trough threshold 0.1), step by step: difference `d(k) = 2(r(0) − r(k)) − Σ_{m<k} y(m)²`
//!   for k ≥ 2 and `d(1) = 2(r(0) − r(1))` (`r` the frame's autocorrelation, via a 2048-point
//!   FFT; librosa zeroes the first cumulative-energy entry before subtracting, which drops the
//!   `y(0)²` term from `d(1)` only — kept for parity, it enters the cumulative mean), cumulative mean normalised
//!   difference `d'(τ) = d(τ) / (mean_{1≤i≤τ} d(i) + tiny)` for τ in `[32, 267]`; the first
//!   local minimum below 0.1 (else the global minimum) is refined by parabolic interpolation
//!   (shift `−b/a`, 0 when `|b| ≥ |a|`), `f0 = 16000 / (τ + shift)`. Every frame gets an f0;
//!   unvoiced frames get whatever YIN finds, so read it together with voicing.
//! - `82` voicing in [0, 1]: `1 − clamp(d'(τ*), 0, 1)` at YIN's chosen integer lag `τ*`
//!   (1 for a perfectly periodic frame; not part of librosa.yin's output, computed by the
//!   reference script with the same steps).
//! - `83` onset strength: librosa `onset_strength(S=logmel, lag=1, max_size=1, center=True,
//!   n_fft=512, hop=160)`: `mean_m max(0, L[t−1, m] − L[t−2, m])` for `t ≥ 2`, 0 before (librosa
//!   centres the flux by `1 + 512 / (2·160)` = 2 frames).
//!
//! Hand-written rather than a crate: no Rust crate reproduces librosa's exact mel filterbank,
//! YIN variant and onset centring, and parity with the reference is the requirement; the FFTs
//! are realfft's.

use std::sync::Arc;

use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use unigesture_audio::{Waveform, SPEECH_RATE};

use crate::{AudioFeatures, FeatureError, FeatureMatrix};

/// Column ranges of the `"mel"` features.
pub mod columns {
    use std::ops::Range;
    pub const LOGMEL: Range<usize> = 0..80;
    pub const ENERGY: usize = 80;
    pub const F0: usize = 81;
    pub const VOICING: usize = 82;
    pub const ONSET: usize = 83;
}

/// Names of the 84 columns, in order.
pub const MEL_COLUMNS: [&str; 5] = ["logmel_db[0..80]", "energy_db", "f0_hz", "voicing", "onset"];

/// Parameters of the front end. [`MelConfig::default`] is the one the `"mel"` spec selects
/// and the fixtures test.
#[derive(Debug, Clone, PartialEq)]
pub struct MelConfig {
    pub sample_rate: u32,
    pub n_fft: usize,
    pub win_length: usize,
    pub hop_length: usize,
    pub n_mels: usize,
    pub fmin: f64,
    pub fmax: f64,
    pub f0_min: f64,
    pub f0_max: f64,
    pub yin_frame_length: usize,
    pub trough_threshold: f64,
}

impl Default for MelConfig {
    fn default() -> Self {
        Self {
            sample_rate: SPEECH_RATE,
            n_fft: 512,
            win_length: 400,
            hop_length: 160,
            n_mels: 80,
            fmin: 0.0,
            fmax: 8000.0,
            f0_min: 60.0,
            f0_max: 500.0,
            yin_frame_length: 1024,
            trough_threshold: 0.1,
        }
    }
}

/// The built-in front end, spec name `"mel"`: 80 log-mel + energy + f0 + voicing + onset
/// = 84 dims at 100 fps (with the default config).
pub struct MelFeatures {
    cfg: MelConfig,
    window: Vec<f64>,                // n_fft long, Hann(win_length) centred
    filters: Vec<(usize, Vec<f64>)>, // per mel band: first FFT bin, weights
    fft: Arc<dyn RealToComplex<f64>>,
    yin_fft: Arc<dyn RealToComplex<f64>>,
    yin_ifft: Arc<dyn ComplexToReal<f64>>,
    min_period: usize,
    max_period: usize,
}

impl Default for MelFeatures {
    fn default() -> Self {
        Self::new(MelConfig::default()).expect("default mel config is valid")
    }
}

impl MelFeatures {
    /// A front end with the given parameters; errors if they are inconsistent.
    pub fn new(cfg: MelConfig) -> Result<Self, FeatureError> {
        let bad = |reason: String| FeatureError::BadSpec { spec: "mel".into(), reason };
        let sr = cfg.sample_rate as f64;
        if cfg.win_length == 0 || cfg.win_length > cfg.n_fft || cfg.hop_length == 0 || cfg.n_mels == 0 {
            return Err(bad(format!("need 0 < win_length <= n_fft, hop > 0, n_mels > 0: {cfg:?}")));
        }
        if !(cfg.fmin >= 0.0 && cfg.fmin < cfg.fmax && cfg.fmax <= sr / 2.0) {
            return Err(bad(format!("need 0 <= fmin < fmax <= sr/2: {cfg:?}")));
        }
        if !(cfg.f0_min > 0.0 && cfg.f0_min < cfg.f0_max && cfg.f0_max <= sr / 2.0)
            || sr / cfg.f0_min >= (cfg.yin_frame_length as f64) - 1.0
        {
            return Err(bad(format!("need 0 < f0_min < f0_max <= sr/2 and sr/f0_min < yin_frame_length - 1: {cfg:?}")));
        }
        let mut window = vec![0.0; cfg.n_fft];
        let lpad = (cfg.n_fft - cfg.win_length) / 2;
        for n in 0..cfg.win_length {
            window[lpad + n] = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * n as f64 / cfg.win_length as f64).cos();
        }
        let filters = slaney_mel_filters(sr, cfg.n_fft, cfg.n_mels, cfg.fmin, cfg.fmax);
        let mut planner = RealFftPlanner::<f64>::new();
        let fft = planner.plan_fft_forward(cfg.n_fft);
        let n_yin = 2 * cfg.yin_frame_length;
        let yin_fft = planner.plan_fft_forward(n_yin);
        let yin_ifft = planner.plan_fft_inverse(n_yin);
        let min_period = (sr / cfg.f0_max).floor() as usize;
        let max_period = ((sr / cfg.f0_min).ceil() as usize).min(cfg.yin_frame_length - 1);
        Ok(Self { cfg, window, filters, fft, yin_fft, yin_ifft, min_period, max_period })
    }

    pub fn config(&self) -> &MelConfig {
        &self.cfg
    }

    /// Frames produced for `n` samples: `1 + n / hop` (librosa, `center=True`).
    pub fn n_frames(&self, n_samples: usize) -> usize {
        1 + n_samples / self.cfg.hop_length
    }

    fn log_mel(&self, y: &[f64], t_count: usize, out: &mut [f64]) {
        let (n_fft, hop, nm) = (self.cfg.n_fft, self.cfg.hop_length, self.cfg.n_mels);
        let mut input = self.fft.make_input_vec();
        let mut spec = self.fft.make_output_vec();
        let mut scratch = self.fft.make_scratch_vec();
        let mut power = vec![0.0f64; n_fft / 2 + 1];
        for t in 0..t_count {
            let start = (t * hop) as isize - (n_fft / 2) as isize;
            for (j, v) in input.iter_mut().enumerate() {
                *v = self.window[j] * sample(y, start + j as isize);
            }
            self.fft.process_with_scratch(&mut input, &mut spec, &mut scratch).expect("fft sizes fixed");
            for (p, c) in power.iter_mut().zip(&spec) {
                *p = c.re * c.re + c.im * c.im;
            }
            for (m, (k0, w)) in self.filters.iter().enumerate() {
                let e: f64 = w.iter().zip(&power[*k0..]).map(|(a, b)| a * b).sum();
                out[t * nm + m] = 10.0 * e.max(1e-10).log10();
            }
        }
    }

    fn energy(&self, y: &[f64], t: usize) -> f64 {
        let w = self.cfg.win_length;
        let start = (t * self.cfg.hop_length) as isize - (w / 2) as isize;
        let ms = (0..w).map(|j| sample(y, start + j as isize).powi(2)).sum::<f64>() / w as f64;
        10.0 * ms.max(1e-10).log10()
    }

    /// YIN for all frames: (f0 Hz, voicing).
    fn yin(&self, y: &[f64], t_count: usize) -> Vec<(f64, f64)> {
        let fl = self.cfg.yin_frame_length;
        let (minp, maxp) = (self.min_period, self.max_period);
        let sr = self.cfg.sample_rate as f64;
        let mut input = self.yin_fft.make_input_vec();
        let mut spec = self.yin_fft.make_output_vec();
        let mut scr_f = self.yin_fft.make_scratch_vec();
        let mut scr_i = self.yin_ifft.make_scratch_vec();
        let mut acf = self.yin_ifft.make_output_vec();
        let n_pad = input.len() as f64;
        let mut frame = vec![0.0f64; fl];
        let mut d = vec![0.0f64; maxp + 1];
        let mut cmndf = vec![0.0f64; maxp - minp + 1];
        let mut out = Vec::with_capacity(t_count);
        for t in 0..t_count {
            let start = (t * self.cfg.hop_length) as isize - (fl / 2) as isize;
            for (j, v) in frame.iter_mut().enumerate() {
                *v = sample(y, start + j as isize);
            }
            input[..fl].copy_from_slice(&frame);
            input[fl..].iter_mut().for_each(|v| *v = 0.0);
            self.yin_fft.process_with_scratch(&mut input, &mut spec, &mut scr_f).expect("fft sizes fixed");
            for c in spec.iter_mut() {
                *c = realfft::num_complex::Complex::new(c.re * c.re + c.im * c.im, 0.0);
            }
            self.yin_ifft.process_with_scratch(&mut spec, &mut acf, &mut scr_i).expect("fft sizes fixed");
            let r0 = acf[0] / n_pad;
            // d(k) = 2 (r(0) - r(k)) - sum_{m<k} y(m)^2 for k >= 2, d(1) = 2 (r(0) - r(1))
            // (librosa's difference function, see the module docs)
            d[0] = 0.0;
            let mut energy = 0.0;
            for k in 1..=maxp {
                energy += frame[k - 1] * frame[k - 1];
                d[k] = 2.0 * (r0 - acf[k] / n_pad) - if k == 1 { 0.0 } else { energy };
            }
            let mut csum = 0.0;
            for k in 1..=maxp {
                csum += d[k];
                if k >= minp {
                    cmndf[k - minp] = d[k] / (csum / k as f64 + f64::MIN_POSITIVE);
                }
            }
            out.push(yin_pick(&cmndf, self.cfg.trough_threshold, minp, sr));
        }
        out
    }
}

/// librosa.yin's lag choice on one frame's `d'` (indices are lags minus `min_period`).
fn yin_pick(c: &[f64], threshold: f64, min_period: usize, sr: f64) -> (f64, f64) {
    let n = c.len();
    let trough = |i: usize| -> bool {
        if i == 0 {
            c[0] < c[1]
        } else if i == n - 1 {
            c[n - 1] < c[n - 2]
        } else {
            c[i] < c[i - 1] && c[i] <= c[i + 1]
        }
    };
    let idx = (0..n).find(|&i| trough(i) && c[i] < threshold).unwrap_or_else(|| {
        // first global minimum (np.argmin)
        let mut best = 0;
        for i in 1..n {
            if c[i] < c[best] {
                best = i;
            }
        }
        best
    });
    let shift = if idx == 0 || idx == n - 1 {
        0.0
    } else {
        let a = c[idx + 1] + c[idx - 1] - 2.0 * c[idx];
        let b = (c[idx + 1] - c[idx - 1]) / 2.0;
        if b.abs() >= a.abs() {
            0.0
        } else {
            -b / a
        }
    };
    let period = (min_period + idx) as f64 + shift;
    (sr / period, 1.0 - c[idx].clamp(0.0, 1.0))
}

#[inline]
fn sample(y: &[f64], i: isize) -> f64 {
    if i < 0 || i as usize >= y.len() {
        0.0
    } else {
        y[i as usize]
    }
}

fn hz_to_mel(f: f64) -> f64 {
    let f_sp = 200.0 / 3.0;
    let logstep = 6.4f64.ln() / 27.0;
    if f >= 1000.0 {
        1000.0 / f_sp + (f / 1000.0).ln() / logstep
    } else {
        f / f_sp
    }
}

fn mel_to_hz(m: f64) -> f64 {
    let f_sp = 200.0 / 3.0;
    let min_log_mel = 1000.0 / f_sp;
    let logstep = 6.4f64.ln() / 27.0;
    if m >= min_log_mel {
        1000.0 * (logstep * (m - min_log_mel)).exp()
    } else {
        f_sp * m
    }
}

/// librosa.filters.mel(htk=False, norm="slaney"), stored sparsely: (first bin, weights).
fn slaney_mel_filters(sr: f64, n_fft: usize, n_mels: usize, fmin: f64, fmax: f64) -> Vec<(usize, Vec<f64>)> {
    let n_bins = n_fft / 2 + 1;
    let fft_f: Vec<f64> = (0..n_bins).map(|k| k as f64 * sr / n_fft as f64).collect();
    let (m0, m1) = (hz_to_mel(fmin), hz_to_mel(fmax));
    let step = (m1 - m0) / (n_mels + 1) as f64;
    let mel_f: Vec<f64> = (0..n_mels + 2).map(|i| mel_to_hz(if i == n_mels + 1 { m1 } else { m0 + step * i as f64 })).collect();
    (0..n_mels)
        .map(|m| {
            let (lo, c, hi) = (mel_f[m], mel_f[m + 1], mel_f[m + 2]);
            let enorm = 2.0 / (hi - lo);
            let w: Vec<f64> = fft_f
                .iter()
                .map(|&f| {
                    let lower = (f - lo) / (c - lo);
                    let upper = (hi - f) / (hi - c);
                    lower.min(upper).max(0.0) * enorm
                })
                .collect();
            let first = w.iter().position(|&v| v > 0.0).unwrap_or(0);
            let last = w.iter().rposition(|&v| v > 0.0).map(|i| i + 1).unwrap_or(first);
            (first, w[first..last].to_vec())
        })
        .collect()
}

impl AudioFeatures for MelFeatures {
    fn name(&self) -> String {
        if self.cfg == MelConfig::default() {
            "mel".into()
        } else {
            format!("mel{:?}", self.cfg)
        }
    }

    fn dim(&self) -> usize {
        self.cfg.n_mels + 4
    }

    fn native_fps(&self) -> f64 {
        self.cfg.sample_rate as f64 / self.cfg.hop_length as f64
    }

    /// Exact: frame `t`'s log-mel and energy read `n_fft/2` samples either side of `hop·t`,
    /// YIN `yin_frame_length/2`, and the onset strength reads the log-mel of frames `t−1` and
    /// `t−2` (so `2·hop + n_fft/2` before).
    fn receptive_field(&self) -> crate::ReceptiveField {
        let c = &self.cfg;
        let half = (c.n_fft / 2).max(c.win_length.div_ceil(2)).max(c.yin_frame_length / 2);
        crate::ReceptiveField { before: half.max(2 * c.hop_length + c.n_fft / 2), after: half, exact: true }
    }

    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        if wav.sample_rate != self.cfg.sample_rate {
            return Err(FeatureError::WrongSampleRate { extractor: self.name(), expected: self.cfg.sample_rate, got: wav.sample_rate });
        }
        if wav.samples.is_empty() {
            return Err(FeatureError::TooShort { extractor: self.name(), samples: 0, needed: 1 });
        }
        if let Some(index) = wav.samples.iter().position(|s| !s.is_finite()) {
            return Err(FeatureError::NonFinite { extractor: self.name(), index });
        }
        let y: Vec<f64> = wav.samples.iter().map(|&s| s as f64).collect();
        let t_count = self.n_frames(y.len());
        let nm = self.cfg.n_mels;
        let dim = self.dim();
        let mut logmel = vec![0.0f64; t_count * nm];
        self.log_mel(&y, t_count, &mut logmel);
        let f0v = self.yin(&y, t_count);
        let mut data = vec![0.0f32; t_count * dim];
        for t in 0..t_count {
            let row = &mut data[t * dim..(t + 1) * dim];
            let lm = &logmel[t * nm..(t + 1) * nm];
            for m in 0..nm {
                row[m] = lm[m] as f32;
            }
            row[nm] = self.energy(&y, t) as f32;
            row[nm + 1] = f0v[t].0 as f32;
            row[nm + 2] = f0v[t].1 as f32;
            row[nm + 3] = if t >= 2 {
                let (a, b) = (&logmel[(t - 1) * nm..t * nm], &logmel[(t - 2) * nm..(t - 1) * nm]);
                (a.iter().zip(b).map(|(x, y)| (x - y).max(0.0)).sum::<f64>() / nm as f64) as f32
            } else {
                0.0
            };
        }
        Ok(FeatureMatrix::new(self.native_fps(), t_count, dim, data))
    }
}
