//! Beat consistency (BC, Li et al. 2021 / BEAT's "beat alignment"): how close motion beats
//! (local minima of joint speed) fall to audio onsets.
//!
//! `BC = (1 / |B_a|) Σ_{a ∈ B_a} exp(−min_{m ∈ B_m} (a − m)² / (2σ²))`
//!
//! with `B_a` the audio onset times and `B_m` the motion beat times, both in seconds, and σ in
//! seconds (default 0.3 s, BEAT / EMAGE's `alignment(0.3, 7)`), summed over audio beats as BEAT
//! does. No audio onsets: BC is undefined (error); no motion beats: 0.
//!
//! - Motion speed: `v_t = (1/J) Σ_j ‖p_{t+1,j} − p_{t,j}‖ · fps` for `t = 0 .. n−2`, placed at
//!   time `(t + ½) / fps` (the midpoint of the difference). Motion beats: strict local minima of
//!   `v` within `order` frames on each side ([`argrelmin`], scipy
//!   `argrelextrema(v, np.less, order, mode="clip")`: the first and last values never qualify).
//! - Filtered motion beats ([`motion_beats_filtered`], the `bc` column of reports; the plain
//!   form above is kept as `bc_raw`): without them BC rewards jitter, since every speed
//!   minimum of noise counts as a beat and a dense set of beats lies near every onset (noise
//!   scored above ground truth). Two published steps remove that:
//!   1. the speed curve is smoothed with a Gaussian of σ = `smooth_frames` frames before the
//!      minima are taken (Bailando / HA2G's `gaussian_filter(kinetic_vel, 5)`; scipy
//!      `gaussian_filter1d(v, σ, mode="reflect", truncate=4.0)`: radius `⌊4σ + ½⌋`, weights
//!      `e^{−k²/2σ²}` normalised to sum 1, the curve reflected about its end samples
//!      (`… v₁ v₀ | v₀ v₁ …`));
//!   2. a minimum counts only where the (smoothed) speed exceeds `min_speed_rel` × a reference
//!      speed (EMAGE's BC: speed divided by the mean training speed must exceed 0.10, so a
//!      joint at rest does not produce beats); the reference is the mean speed of the
//!      ground-truth set the system is scored against.
//!   3. the formula's σ is 0.1 s (Bailando's `exp(−d²/(2·9))` in frames is σ = 3 frames,
//!      0.1 s at 30 fps; SAiD's default σ = 0.1 s).
//! - Audio onsets: librosa 0.11's `onset_detect` on an onset-strength envelope (the `"mel"`
//!   front end's onset column, 100 fps: `onset_strength(S=logmel)`, see crates/features):
//!   the envelope is shifted to minimum 0 and divided by (max + tiny), then
//!   `peak_pick(pre_max = 0.03 sr // hop, post_max = 1, pre_avg = 0.10 sr // hop,
//!   post_avg = 0.10 sr // hop + 1, wait = 0.03 sr // hop, delta = 0.07)` ([`peak_pick`],
//!   librosa's `__peak_pick` step by step, including its float32 `delta`), frames → seconds by
//!   `frame · hop / sr`.

use super::{MetricError, Seq};

/// librosa `peak_pick` parameters (in frames).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakPick {
    pub pre_max: usize,
    pub post_max: usize,
    pub pre_avg: usize,
    pub post_avg: usize,
    pub delta: f64,
    pub wait: usize,
}

impl PeakPick {
    /// The defaults of `librosa.onset.onset_detect` for a sample rate and hop.
    pub fn onset_defaults(sr: f64, hop: f64) -> PeakPick {
        let f = |s: f64| (s * sr).div_euclid(hop) as usize;
        PeakPick { pre_max: f(0.03), post_max: f(0.0) + 1, pre_avg: f(0.10), post_avg: f(0.10) + 1, delta: 0.07, wait: f(0.03) }
    }
}

fn max_of(x: &[f64]) -> f64 {
    x.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
}
fn mean_of(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// librosa's peak picker (frame indices of the peaks of `x`).
pub fn peak_pick(x: &[f64], p: &PeakPick) -> Vec<usize> {
    let n_all = x.len();
    let mut peaks = Vec::new();
    if n_all == 0 {
        return peaks;
    }
    let delta = p.delta as f32 as f64; // librosa's numba signature takes delta as float32
    let post_max = p.post_max.max(1);
    let post_avg = p.post_avg.max(1);
    let first = x[0] >= max_of(&x[..post_max.min(n_all)]) && x[0] >= mean_of(&x[..post_avg.min(n_all)]) + delta;
    let mut n = if first {
        peaks.push(0);
        p.wait + 1
    } else {
        1
    };
    while n < n_all {
        let maxn = max_of(&x[n.saturating_sub(p.pre_max)..(n + post_max).min(n_all)]);
        if x[n] != maxn {
            n += 1;
            continue;
        }
        let avgn = mean_of(&x[n.saturating_sub(p.pre_avg)..(n + post_avg).min(n_all)]);
        if x[n] < avgn + delta {
            n += 1;
            continue;
        }
        peaks.push(n);
        n += p.wait + 1;
    }
    peaks
}

/// Onset times in seconds from an onset-strength envelope at `sr / hop` frames per second
/// (librosa `onset_detect(onset_envelope=env, sr, hop_length, units="time")`, module docs).
pub fn onset_times(env: &[f64], sr: f64, hop: f64) -> Vec<f64> {
    if env.is_empty() || env.iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let mn = env.iter().cloned().fold(f64::INFINITY, f64::min);
    let mut e: Vec<f64> = env.iter().map(|v| v - mn).collect();
    let mx = max_of(&e) + f64::MIN_POSITIVE;
    for v in &mut e {
        *v /= mx;
    }
    if !e.iter().any(|&v| v != 0.0) {
        return Vec::new();
    }
    peak_pick(&e, &PeakPick::onset_defaults(sr, hop)).into_iter().map(|f| f as f64 * hop / sr).collect()
}

/// Indices of strict local minima within `order` neighbours on each side, neighbours clipped
/// to the ends (scipy `argrelextrema(v, np.less, order=order, mode="clip")`).
pub fn argrelmin(v: &[f64], order: usize) -> Vec<usize> {
    let n = v.len();
    let mut out = Vec::new();
    if n == 0 {
        return out;
    }
    for i in 0..n {
        let ok = (1..=order.max(1)).all(|k| {
            let lo = i.saturating_sub(k);
            let hi = (i + k).min(n - 1);
            v[i] < v[lo] && v[i] < v[hi]
        });
        if ok {
            out.push(i);
        }
    }
    out
}

/// Parameters of [`beat_consistency`] and the motion beats (module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BeatParams {
    /// σ of the Gaussian of the BC formula, seconds (plain form).
    pub sigma_s: f64,
    /// Neighbours on each side a speed minimum must beat.
    pub order: usize,
    /// Filtered form: Gaussian σ (frames) that smooths the speed curve.
    pub smooth_frames: f64,
    /// Filtered form: a beat's speed must exceed this × the reference speed.
    pub min_speed_rel: f64,
    /// Filtered form: σ of the BC formula, seconds.
    pub filtered_sigma_s: f64,
}

impl Default for BeatParams {
    /// Plain: BEAT / EMAGE `(σ 0.3 s, order 7)`; filtered: speed smoothed with σ 5 frames,
    /// beats above 0.10 × the reference speed, σ 0.1 s (module docs).
    fn default() -> Self {
        BeatParams { sigma_s: 0.3, order: 7, smooth_frames: 5.0, min_speed_rel: 0.1, filtered_sigma_s: 0.1 }
    }
}

/// Mean joint speed per frame difference, `v_t = (1/J) Σ_j ‖p_{t+1,j} − p_{t,j}‖ · fps`
/// (`n − 1` values, module docs).
pub fn joint_speed(pos: &Seq) -> Result<Vec<f64>, MetricError> {
    if !pos.dim.is_multiple_of(3) {
        return Err(MetricError::Shape(format!("joint positions need a width divisible by 3, got {}", pos.dim)));
    }
    let n = pos.frames();
    let j = pos.dim / 3;
    let mut v = Vec::with_capacity(n.saturating_sub(1));
    for t in 0..n.saturating_sub(1) {
        let (a, b) = (pos.row(t), pos.row(t + 1));
        let mut s = 0.0;
        for k in 0..j {
            let d = [b[3 * k] - a[3 * k], b[3 * k + 1] - a[3 * k + 1], b[3 * k + 2] - a[3 * k + 2]];
            s += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        }
        v.push(s / j as f64 * pos.fps);
    }
    Ok(v)
}

/// scipy `gaussian_filter1d(x, sigma, mode="reflect", truncate=4.0)` (module docs); `sigma ≤ 0`
/// returns `x` unchanged.
pub fn gaussian_filter1d(x: &[f64], sigma: f64) -> Vec<f64> {
    let n = x.len();
    if sigma <= 0.0 || n == 0 {
        return x.to_vec();
    }
    let r = (4.0 * sigma + 0.5) as isize;
    let w: Vec<f64> = (-r..=r).map(|k| (-0.5 * (k * k) as f64 / (sigma * sigma)).exp()).collect();
    let sum: f64 = w.iter().sum();
    // half-sample symmetric reflection, repeated for kernels longer than the signal
    let at = |i: isize| -> f64 {
        let p = 2 * n as isize;
        let mut m = i.rem_euclid(p);
        if m >= n as isize {
            m = p - 1 - m;
        }
        x[m as usize]
    };
    (0..n as isize).map(|i| (-r..=r).zip(&w).map(|(k, wk)| wk * at(i + k)).sum::<f64>() / sum).collect()
}

/// Filtered motion beat times (seconds): minima of the smoothed speed whose speed exceeds
/// `p.min_speed_rel × ref_speed` (module docs). `ref_speed`: the ground truth's mean speed.
pub fn motion_beats_filtered(pos: &Seq, p: &BeatParams, ref_speed: f64) -> Result<Vec<f64>, MetricError> {
    let v = gaussian_filter1d(&joint_speed(pos)?, p.smooth_frames);
    let floor = p.min_speed_rel * ref_speed;
    Ok(argrelmin(&v, p.order).into_iter().filter(|&t| v[t] > floor).map(|t| (t as f64 + 0.5) / pos.fps).collect())
}

/// Motion beat times (seconds) of joint positions `frames × 3J` (module docs).
pub fn motion_beats(pos: &Seq, order: usize) -> Result<Vec<f64>, MetricError> {
    let v = joint_speed(pos)?;
    Ok(argrelmin(&v, order).into_iter().map(|t| (t as f64 + 0.5) / pos.fps).collect())
}

/// BC of audio onsets (seconds) against motion beats (seconds) (module docs).
pub fn beat_consistency(onsets: &[f64], beats: &[f64], sigma_s: f64) -> Result<f64, MetricError> {
    if onsets.is_empty() {
        return Err(MetricError::TooShort("beat consistency: the audio has no onsets".into()));
    }
    if sigma_s.is_nan() || sigma_s <= 0.0 {
        return Err(MetricError::Invalid(format!("beat consistency: sigma {sigma_s} is not positive")));
    }
    if beats.is_empty() {
        return Ok(0.0);
    }
    let s: f64 = onsets
        .iter()
        .map(|a| {
            let d = beats.iter().map(|m| (a - m).abs()).fold(f64::INFINITY, f64::min);
            (-(d * d) / (2.0 * sigma_s * sigma_s)).exp()
        })
        .sum();
    Ok(s / onsets.len() as f64)
}
