//! Sample-rate conversion with rubato's band-limited sinc interpolator.
//!
//! Filter (rubato `SincFixedIn`, its "high quality" settings): a windowed-sinc low-pass of
//! 256 taps, Blackman-Harris² window, cut-off at 0.95 × the lower Nyquist frequency
//! (7.6 kHz for 16 kHz output), 256× oversampled sinc table with cubic interpolation between
//! table points.
//!
//! Alignment: output sample `j` is the band-limited input at time exactly `j / to_rate`
//! (tested to a small fraction of a sample), and the output has
//! `round(n_in * to_rate / from_rate)` samples (the input's duration at the new rate).
//! rubato's `SincFixedIn` (0.16) evaluates its k-th output (from 0) at input position
//! `(k + 1)·t − 1` with `t = from/to`, which is not in general a whole number of output samples
//! away from `k·t` (its `output_delay()` does not describe this). With `t = p/q` in lowest
//! terms, prepending `P = p − 1` zeros and dropping the first `D = q − 1` outputs makes
//! output `D + j` sit at `(D + 1 + j)·t − 1 − P = j·t`, exactly. `q` is at most `to_rate`, so
//! the extra work is bounded by one second of audio.
//! The signal is zero-padded past both ends, so the first and last few milliseconds see a
//! half-filter.

use rubato::{Resampler, SincFixedIn, SincInterpolationParameters, SincInterpolationType, WindowFunction};

use crate::{AudioError, Waveform};

const CHUNK: usize = 4096;

/// The filter of the module docs (also the streaming resampler's, `crate::live`).
pub(crate) fn sinc_params() -> SincInterpolationParameters {
    SincInterpolationParameters {
        sinc_len: 256,
        f_cutoff: 0.95,
        oversampling_factor: 256,
        interpolation: SincInterpolationType::Cubic,
        window: WindowFunction::BlackmanHarris2,
    }
}

/// Resample `wav` to `to_rate` Hz (a copy when the rates already match).
pub fn resample(wav: &Waveform, to_rate: u32) -> Result<Waveform, AudioError> {
    let from = wav.sample_rate;
    let err = |reason: String| AudioError::Resample { from, to: to_rate, reason };
    let lib = |e: Box<dyn std::error::Error + Send + Sync>| AudioError::Resampler { from, to: to_rate, path: None, source: e };
    if from == 0 || to_rate == 0 {
        return Err(err("sample rates must be positive".into()));
    }
    if from == to_rate {
        return Ok(wav.clone());
    }
    let n_in = wav.samples.len();
    let ratio = to_rate as f64 / from as f64;
    let want = (n_in as f64 * ratio).round() as usize;
    if n_in == 0 {
        return Ok(Waveform::new(Vec::new(), to_rate));
    }
    let mut rs = SincFixedIn::<f32>::new(ratio, 1.0, sinc_params(), CHUNK, 1).map_err(|e| lib(e.into()))?;
    let g = gcd(from as u64, to_rate as u64);
    let (p, q) = ((from as u64 / g) as usize, (to_rate as u64 / g) as usize);
    let (pad, delay) = (p - 1, q - 1);
    let mut padded = Vec::with_capacity(pad + n_in);
    padded.resize(pad, 0.0f32);
    padded.extend_from_slice(&wav.samples);
    let x = &padded;
    let n_in = x.len();
    let mut out: Vec<f32> = Vec::with_capacity(want + delay + 2 * CHUNK);
    let mut buf = rs.output_buffer_allocate(true);
    let mut pos = 0;
    while pos + rs.input_frames_next() <= n_in {
        let need = rs.input_frames_next();
        let (_, n) = rs.process_into_buffer(&[&x[pos..pos + need]], &mut buf, None).map_err(|e| lib(e.into()))?;
        out.extend_from_slice(&buf[0][..n]);
        pos += need;
    }
    if pos < n_in {
        let (_, n) = rs.process_partial_into_buffer(Some(&[&x[pos..]]), &mut buf, None).map_err(|e| lib(e.into()))?;
        out.extend_from_slice(&buf[0][..n]);
    }
    while out.len() < want + delay {
        let (_, n) = rs.process_partial_into_buffer(None::<&[&[f32]]>, &mut buf, None).map_err(|e| lib(e.into()))?;
        if n == 0 {
            return Err(err("resampler produced no output while flushing".into()));
        }
        out.extend_from_slice(&buf[0][..n]);
    }
    out.drain(..delay);
    out.truncate(want);
    Ok(Waveform::new(out, to_rate))
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}
