//! Lip-sync against a phone tier: does a face follow what was said, and does it live?
//!
//! The inputs are a face animation (ARKit weights, any frame rate) and the phone intervals of
//! the same audio (a TextGrid's `phones` tier: BEAT's, MFA's, or `scripts/align_phones.py`'s;
//! ARPAbet, stress digits ignored, empty or `sil`/`sp`/`spn` labels are pauses). Frame `k` of
//! the face stands at time `k / fps`; an interval's frames are those whose time lies in it
//! (the nearest frame when none does).
//!
//! With the aperture `a(t) = jawOpen(t) − mouthClose(t)` (ARKit's mouthClose closes the lips
//! of an open jaw):
//! - **bilabial closure**: the share of p / b / m whose aperture dips below half of the
//!   neighbouring vowels' — min of `a` over the phone widened by 20 ms on each side (the
//!   aligner's 10 ms frames and a 30 fps face) against the mean of the peak `a` of the nearest
//!   vowel before and after it (each within 0.6 s; one is enough). **Bilabial seal**: the same
//!   below a quarter, lips that close rather than narrow. A bilabial whose neighbouring vowels
//!   never open the mouth (peak below 0.02) counts as neither: a still mouth closes nothing.
//! - **open / close vowel AUC**: peak jawOpen over AA AE AH AO AW AY against IY IH UW UH, the
//!   Mann-Whitney probability that an open vowel's peak exceeds a close vowel's (ties ½).
//! - **rounding AUC**: peak mouthPucker + mouthFunnel over UW UH OW OY AO against IY IH EY EH
//!   AE, the same statistic.
//! - **mouth closed in pauses**: the share of frames inside pauses of at least 0.3 s (0.1 s
//!   trimmed at each end, for the closing and opening movements) whose aperture is below half
//!   the median vowel peak aperture of the same take.
//! - **blinks per minute**: excursions of (eyeBlinkLeft + eyeBlinkRight)/2 above 0.5 from below
//!   0.3 (hysteresis) that return below 0.5 within 1 s, per minute of face.
//! - **active channels**: the ARKit channels whose standard deviation over all frames exceeds
//!   0.02 (the same threshold for every system).
//!
//! The scores of several takes pool their phones (closure and AUCs over all tokens, blinks over
//! the total time, active channels over the concatenated frames), so a short take weighs by
//! what it holds.
//!
//! [`loudness_face`] is the reference a lip-sync must beat: jawOpen from the audio's loudness
//! alone, every other channel at rest.

use serde::Serialize;
use unigesture_audio::Waveform;
use unigesture_data::textgrid::{phone_label, Interval, ARPABET_VOWELS};
use unigesture_face::{FaceAnim, ARKIT_51};

const BILABIALS: [&str; 3] = ["P", "B", "M"];
const OPEN_VOWELS: [&str; 6] = ["AA", "AE", "AH", "AO", "AW", "AY"];
const CLOSE_VOWELS: [&str; 4] = ["IY", "IH", "UW", "UH"];
const ROUNDED_VOWELS: [&str; 5] = ["UW", "UH", "OW", "OY", "AO"];
const SPREAD_VOWELS: [&str; 5] = ["IY", "IH", "EY", "EH", "AE"];

/// The 20 ms a bilabial's window is widened by on each side.
const CLOSURE_SLACK_S: f64 = 0.02;
/// How far the neighbouring vowel of a bilabial may be.
const NEIGHBOUR_S: f64 = 0.6;
/// Peak aperture below which a vowel does not open the mouth.
const MIN_OPEN: f64 = 0.02;
const MIN_PAUSE_S: f64 = 0.3;
const PAUSE_TRIM_S: f64 = 0.1;
/// Standard deviation above which a channel moves.
pub const ACTIVE_STD: f64 = 0.02;

/// Why a face cannot be scored.
#[derive(Debug, thiserror::Error)]
pub enum LipSyncError {
    #[error("{take}: the face has no {name} channel")]
    MissingChannel { take: String, name: &'static str },
    #[error("{take}: the face has {frames} frames at {fps} fps")]
    Empty { take: String, frames: usize, fps: f64 },
    #[error("{take}: the face holds a non-finite weight (frame {frame}, {name})")]
    NonFinite { take: String, frame: usize, name: String },
}

/// What one take contributes to the pooled scores.
#[derive(Debug, Clone, Default)]
pub struct TakeTokens {
    /// Per bilabial: its dip over its neighbouring vowels' opening (+∞ when they do not open).
    pub bilabials: Vec<f64>,
    pub open_peaks: Vec<f64>,
    pub close_peaks: Vec<f64>,
    pub rounded_peaks: Vec<f64>,
    pub spread_peaks: Vec<f64>,
    /// (closed frames, frames) inside long pauses.
    pub pause_frames: (usize, usize),
    pub blinks: usize,
    pub seconds: f64,
    /// The face's ARKit channels, `frames × 51` (for the pooled deviations).
    arkit: Vec<f32>,
}

/// Scores over one or more takes (module doc).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LipSyncScores {
    pub takes: usize,
    pub seconds: f64,
    pub bilabials: usize,
    pub bilabial_closure: Option<f64>,
    pub bilabial_seal: Option<f64>,
    pub open_vowels: usize,
    pub close_vowels: usize,
    pub open_close_auc: Option<f64>,
    pub rounded_vowels: usize,
    pub spread_vowels: usize,
    pub rounding_auc: Option<f64>,
    pub pause_frames: usize,
    pub pause_closed: Option<f64>,
    pub blinks: usize,
    pub blinks_per_min: f64,
    /// Channels of the 51 that move (std > [`ACTIVE_STD`]).
    pub active_channels: usize,
    /// Their names, in ARKit order.
    pub active: Vec<String>,
}

struct Channels<'f> {
    face: &'f FaceAnim,
    idx: [usize; 6],
}

impl<'f> Channels<'f> {
    const NAMES: [&'static str; 6] = ["jawOpen", "mouthClose", "mouthPucker", "mouthFunnel", "eyeBlinkLeft", "eyeBlinkRight"];

    fn new(face: &'f FaceAnim, take: &str) -> Result<Self, LipSyncError> {
        let mut idx = [0; 6];
        for (k, name) in Self::NAMES.iter().enumerate() {
            idx[k] = face.index_of(name).ok_or_else(|| LipSyncError::MissingChannel { take: take.to_string(), name })?;
        }
        Ok(Self { face, idx })
    }

    fn get(&self, frame: usize, k: usize) -> f64 {
        self.face.weights[frame * self.face.width() + self.idx[k]] as f64
    }

    fn aperture(&self, f: usize) -> f64 {
        self.get(f, 0) - self.get(f, 1)
    }

    fn jaw(&self, f: usize) -> f64 {
        self.get(f, 0)
    }

    fn rounding(&self, f: usize) -> f64 {
        self.get(f, 2) + self.get(f, 3)
    }

    fn blink(&self, f: usize) -> f64 {
        0.5 * (self.get(f, 4) + self.get(f, 5))
    }

    /// Frames whose time lies in `[a, b]`, or the nearest one.
    fn frames_in(&self, a: f64, b: f64) -> std::ops::Range<usize> {
        let n = self.face.frames;
        let fps = self.face.fps;
        let lo = ((a * fps).ceil().max(0.0) as usize).min(n);
        let hi = (((b * fps).floor() + 1.0).max(0.0) as usize).min(n);
        if lo < hi {
            lo..hi
        } else {
            let c = (((a + b) * 0.5 * fps).round().max(0.0) as usize).min(n - 1);
            c..c + 1
        }
    }

    fn peak(&self, a: f64, b: f64, f: impl Fn(&Self, usize) -> f64) -> f64 {
        self.frames_in(a, b).map(|k| f(self, k)).fold(f64::NEG_INFINITY, f64::max)
    }
}

/// One take's tokens: `face` against the phone intervals `phones` of its audio.
pub fn take_tokens(take: &str, face: &FaceAnim, phones: &[Interval]) -> Result<TakeTokens, LipSyncError> {
    if face.frames == 0 || !(face.fps > 0.0) {
        return Err(LipSyncError::Empty { take: take.to_string(), frames: face.frames, fps: face.fps });
    }
    if let Some(at) = face.weights.iter().position(|w| !w.is_finite()) {
        return Err(LipSyncError::NonFinite {
            take: take.to_string(),
            frame: at / face.width(),
            name: face.names[at % face.width()].clone(),
        });
    }
    let ch = Channels::new(face, take)?;
    let labels: Vec<Option<String>> = phones.iter().map(|p| phone_label(&p.text)).collect();
    let is = |k: usize, set: &[&str]| labels[k].as_deref().is_some_and(|l| set.contains(&l));
    let mut t = TakeTokens { seconds: face.duration(), ..Default::default() };

    let vowel_peak_ap: Vec<Option<f64>> =
        (0..phones.len()).map(|k| is(k, &ARPABET_VOWELS).then(|| ch.peak(phones[k].xmin, phones[k].xmax, Channels::aperture))).collect();
    for k in 0..phones.len() {
        let p = &phones[k];
        if is(k, &BILABIALS) {
            let before = (0..k).rev().find(|&j| vowel_peak_ap[j].is_some()).filter(|&j| p.xmin - phones[j].xmax <= NEIGHBOUR_S);
            let after = (k + 1..phones.len()).find(|&j| vowel_peak_ap[j].is_some()).filter(|&j| phones[j].xmin - p.xmax <= NEIGHBOUR_S);
            let refs: Vec<f64> = [before, after].into_iter().flatten().filter_map(|j| vowel_peak_ap[j]).collect();
            if refs.is_empty() {
                continue;
            }
            let reference = refs.iter().sum::<f64>() / refs.len() as f64;
            let dip = -ch.peak(p.xmin - CLOSURE_SLACK_S, p.xmax + CLOSURE_SLACK_S, |c, f| -c.aperture(f));
            t.bilabials.push(if reference >= MIN_OPEN { dip / reference } else { f64::INFINITY });
        }
        let jaw = || ch.peak(p.xmin, p.xmax, Channels::jaw);
        let rounding = || ch.peak(p.xmin, p.xmax, Channels::rounding);
        if is(k, &OPEN_VOWELS) {
            t.open_peaks.push(jaw());
        }
        if is(k, &CLOSE_VOWELS) {
            t.close_peaks.push(jaw());
        }
        if is(k, &ROUNDED_VOWELS) {
            t.rounded_peaks.push(rounding());
        }
        if is(k, &SPREAD_VOWELS) {
            t.spread_peaks.push(rounding());
        }
    }

    let mut vowel_peaks: Vec<f64> = vowel_peak_ap.iter().flatten().copied().collect();
    if !vowel_peaks.is_empty() {
        vowel_peaks.sort_by(f64::total_cmp);
        let median = vowel_peaks[vowel_peaks.len() / 2];
        for (k, p) in phones.iter().enumerate() {
            if labels[k].is_none() && p.xmax - p.xmin >= MIN_PAUSE_S {
                for f in ch.frames_in(p.xmin + PAUSE_TRIM_S, p.xmax - PAUSE_TRIM_S) {
                    t.pause_frames.1 += 1;
                    t.pause_frames.0 += usize::from(ch.aperture(f) < 0.5 * median);
                }
            }
        }
    }

    let max_frames = face.fps.ceil() as usize;
    let (mut armed, mut above) = (true, None::<usize>);
    for f in 0..face.frames {
        let b = ch.blink(f);
        match above {
            None if armed && b > 0.5 => above = Some(f),
            Some(start) if b <= 0.5 => {
                if f - start <= max_frames {
                    t.blinks += 1;
                }
                above = None;
                armed = false;
            }
            _ => {}
        }
        if above.is_none() && b < 0.3 {
            armed = true;
        }
    }

    let cols: Vec<Option<usize>> = ARKIT_51.iter().map(|n| face.index_of(n)).collect();
    t.arkit = (0..face.frames).flat_map(|f| cols.iter().map(move |c| c.map_or(0.0, |c| face.weights[f * face.width() + c]))).collect();
    Ok(t)
}

/// Mann-Whitney AUC: P(x > y) + ½ P(x = y) over all pairs; `None` when a side is empty.
pub fn auc(pos: &[f64], neg: &[f64]) -> Option<f64> {
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut wins = 0.0;
    for &x in pos {
        for &y in neg {
            wins += if x > y {
                1.0
            } else if x == y {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(wins / (pos.len() * neg.len()) as f64)
}

/// The pooled scores of `takes` (module doc).
pub fn score(takes: &[TakeTokens]) -> LipSyncScores {
    let cat = |f: fn(&TakeTokens) -> &Vec<f64>| takes.iter().flat_map(|t| f(t).iter().copied()).collect::<Vec<f64>>();
    let bil: Vec<f64> = takes.iter().flat_map(|t| t.bilabials.iter().copied()).collect();
    let share_below = |x: f64| (!bil.is_empty()).then(|| bil.iter().filter(|&&r| r < x).count() as f64 / bil.len() as f64);
    let (open, close) = (cat(|t| &t.open_peaks), cat(|t| &t.close_peaks));
    let (rounded, spread) = (cat(|t| &t.rounded_peaks), cat(|t| &t.spread_peaks));
    let (closed, pause) = takes.iter().fold((0, 0), |(a, b), t| (a + t.pause_frames.0, b + t.pause_frames.1));
    let seconds: f64 = takes.iter().map(|t| t.seconds).sum();
    let blinks: usize = takes.iter().map(|t| t.blinks).sum();
    let w = ARKIT_51.len();
    let frames: usize = takes.iter().map(|t| t.arkit.len() / w).sum();
    let mut active = Vec::new();
    if frames > 1 {
        for (c, name) in ARKIT_51.iter().enumerate() {
            let vals = || takes.iter().flat_map(|t| t.arkit.iter().skip(c).step_by(w).map(|&v| v as f64));
            let mean = vals().sum::<f64>() / frames as f64;
            let var = vals().map(|v| (v - mean).powi(2)).sum::<f64>() / frames as f64;
            if var.sqrt() > ACTIVE_STD {
                active.push(name.to_string());
            }
        }
    }
    LipSyncScores {
        takes: takes.len(),
        seconds,
        bilabials: bil.len(),
        bilabial_closure: share_below(0.5),
        bilabial_seal: share_below(0.25),
        open_vowels: open.len(),
        close_vowels: close.len(),
        open_close_auc: auc(&open, &close),
        rounded_vowels: rounded.len(),
        spread_vowels: spread.len(),
        rounding_auc: auc(&rounded, &spread),
        pause_frames: pause,
        pause_closed: (pause > 0).then(|| closed as f64 / pause as f64),
        blinks,
        blinks_per_min: if seconds > 0.0 { blinks as f64 * 60.0 / seconds } else { 0.0 },
        active_channels: active.len(),
        active,
    }
}

/// One system's scores in a report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LipSyncRow {
    pub system: String,
    pub scores: LipSyncScores,
}

/// The report's table (markdown): a row per system.
pub fn format_table(rows: &[LipSyncRow]) -> String {
    let opt = |v: Option<f64>, n: usize| v.map_or_else(|| "–".to_string(), |v| format!("{v:.3} ({n})"));
    let mut s = String::from(
        "| system | bilabial closure (n) | bilabial seal | open/close vowel AUC (n) | rounding AUC (n) | mouth closed in pauses (frames) | blinks/min | active channels |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let c = &r.scores;
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} | {} |\n",
            r.system,
            opt(c.bilabial_closure, c.bilabials),
            c.bilabial_seal.map_or_else(|| "–".to_string(), |v| format!("{v:.3}")),
            opt(c.open_close_auc, c.open_vowels + c.close_vowels),
            opt(c.rounding_auc, c.rounded_vowels + c.spread_vowels),
            opt(c.pause_closed, c.pause_frames),
            c.blinks_per_min,
            c.active_channels
        );
    }
    s
}

/// The loudness-only face: jawOpen follows the RMS level in 25 ms windows centred on each
/// frame, `0.7 · min(1, rms / p95(rms))` with the 95th percentile over the take (so a quiet
/// and a loud recording open the jaw alike), silence (below 5 % of it) closed; every other
/// channel 0. `frames` frames at `fps`.
pub fn loudness_face(wav: &Waveform, frames: usize, fps: f64) -> FaceAnim {
    let sr = wav.sample_rate as f64;
    let half = (0.0125 * sr).round() as usize;
    let rms: Vec<f64> = (0..frames)
        .map(|f| {
            let c = (f as f64 / fps * sr).round() as usize;
            let (a, b) = (c.saturating_sub(half), (c + half).min(wav.samples.len()));
            if a >= b {
                return 0.0;
            }
            (wav.samples[a..b].iter().map(|&s| (s as f64).powi(2)).sum::<f64>() / (b - a) as f64).sqrt()
        })
        .collect();
    let mut sorted = rms.clone();
    sorted.sort_by(f64::total_cmp);
    let p95 = sorted.get(sorted.len() * 95 / 100).copied().unwrap_or(0.0).max(1e-9);
    let mut face = FaceAnim::zeros(&ARKIT_51, frames, fps);
    let jaw = face.index_of("jawOpen").unwrap_or(0);
    for (f, r) in rms.iter().enumerate() {
        let level = (r / p95).min(1.0);
        face.weights[f * ARKIT_51.len() + jaw] = if level < 0.05 { 0.0 } else { (0.7 * level) as f32 };
    }
    face
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(a: f64, b: f64, t: &str) -> Interval {
        Interval { xmin: a, xmax: b, text: t.into() }
    }

    /// "ma pi" with a pause: M 0.3-0.4, AA1 0.4-0.7, P 0.7-0.8, IY 0.8-1.0, pause 1.0-2.0.
    fn phones() -> Vec<Interval> {
        vec![iv(0.0, 0.3, ""), iv(0.3, 0.4, "M"), iv(0.4, 0.7, "AA1"), iv(0.7, 0.8, "P"), iv(0.8, 1.0, "IY0"), iv(1.0, 2.0, "sil")]
    }

    /// A face at 100 fps drawing `jaw(t)`, `close(t)`, `pucker(t)` and `blink(t)`.
    fn face(jaw: impl Fn(f64) -> f32, close: impl Fn(f64) -> f32, blink: impl Fn(f64) -> f32) -> FaceAnim {
        let mut f = FaceAnim::zeros(&ARKIT_51, 200, 100.0);
        let [j, c, bl, br] = ["jawOpen", "mouthClose", "eyeBlinkLeft", "eyeBlinkRight"].map(|n| f.index_of(n).unwrap());
        for k in 0..200 {
            let t = k as f64 / 100.0;
            f.weights[k * 51 + j] = jaw(t);
            f.weights[k * 51 + c] = close(t);
            f.weights[k * 51 + bl] = blink(t);
            f.weights[k * 51 + br] = blink(t);
        }
        f
    }

    fn vowel(t: f64) -> bool {
        (0.4..0.7).contains(&t) || (0.8..1.0).contains(&t)
    }

    #[test]
    fn a_face_that_closes_on_bilabials_scores_them_and_a_still_one_does_not() {
        let good = face(|t| if vowel(t) { 0.6 } else { 0.1 }, |_| 0.0, |_| 0.0);
        let s = score(&[take_tokens("good", &good, &phones()).unwrap()]);
        assert_eq!((s.bilabials, s.bilabial_closure, s.bilabial_seal), (2, Some(1.0), Some(1.0)));
        // lips that narrow to 0.25 / 0.6 of the vowels' opening close by the half rule, do not seal
        let narrow = face(|t| if vowel(t) { 0.6 } else { 0.25 }, |_| 0.0, |_| 0.0);
        let n = score(&[take_tokens("narrow", &narrow, &phones()).unwrap()]);
        assert_eq!((n.bilabial_closure, n.bilabial_seal), (Some(1.0), Some(0.0)));
        // open (AA) vs close (IY): equal peaks, AUC one half
        assert_eq!((s.open_vowels, s.close_vowels, s.open_close_auc), (1, 1, Some(0.5)));
        assert_eq!(s.pause_closed, Some(1.0));
        let open = face(|_| 0.6, |_| 0.0, |_| 0.0);
        let s = score(&[take_tokens("open", &open, &phones()).unwrap()]);
        assert_eq!(s.bilabial_closure, Some(0.0));
        assert_eq!(s.pause_closed, Some(0.0));
        // mouthClose alone closes the lips of an open jaw
        let sealed = face(|_| 0.6, |t| if vowel(t) { 0.0 } else { 0.55 }, |_| 0.0);
        assert_eq!(score(&[take_tokens("sealed", &sealed, &phones()).unwrap()]).bilabial_closure, Some(1.0));
        let still = face(|_| 0.0, |_| 0.0, |_| 0.0);
        let s = score(&[take_tokens("still", &still, &phones()).unwrap()]);
        assert_eq!((s.bilabial_closure, s.active_channels), (Some(0.0), 0));
    }

    #[test]
    fn vowel_aucs_rank_the_peaks() {
        let wide = face(|t| if (0.4..0.7).contains(&t) { 0.8 } else { 0.2 }, |_| 0.0, |_| 0.0);
        let s = score(&[take_tokens("w", &wide, &phones()).unwrap()]);
        assert_eq!(s.open_close_auc, Some(1.0));
        assert_eq!(auc(&[1.0, 2.0], &[1.5]), Some(0.5));
        assert_eq!(auc(&[1.0], &[]), None);
    }

    #[test]
    fn blinks_are_counted_once_with_hysteresis() {
        // two blinks (0.2 s each) and a 0.5 <-> 0.45 flutter that never reopens below 0.3
        let f = face(
            |_| 0.0,
            |_| 0.0,
            |t| {
                if (0.2..0.4).contains(&t) || (1.2..1.4).contains(&t) {
                    0.9
                } else if (1.4..1.8).contains(&t) {
                    if ((t * 100.0) as usize).is_multiple_of(2) {
                        0.55
                    } else {
                        0.45
                    }
                } else {
                    0.0
                }
            },
        );
        let s = score(&[take_tokens("b", &f, &phones()).unwrap()]);
        assert_eq!(s.blinks, 2);
        assert!((s.blinks_per_min - 60.0).abs() < 1e-9, "{}", s.blinks_per_min);
        assert_eq!(s.active, vec!["eyeBlinkLeft".to_string(), "eyeBlinkRight".to_string()]);
        // eyes closed for 1.5 s: not a blink
        let closed = face(|_| 0.0, |_| 0.0, |t| if (0.2..1.7).contains(&t) { 1.0 } else { 0.0 });
        assert_eq!(score(&[take_tokens("c", &closed, &phones()).unwrap()]).blinks, 0);
    }

    #[test]
    fn bad_faces_are_refused_by_name() {
        let mut f = face(|_| 0.0, |_| 0.0, |_| 0.0);
        f.weights[3 * 51 + 5] = f32::NAN;
        let e = take_tokens("t1", &f, &phones()).unwrap_err().to_string();
        assert!(e.contains("t1") && e.contains("frame 3"), "{e}");
        let no_jaw = FaceAnim::zeros(&["eyeBlinkLeft"], 10, 30.0);
        assert!(take_tokens("t2", &no_jaw, &phones()).unwrap_err().to_string().contains("no jawOpen"));
        let empty = FaceAnim::zeros(&ARKIT_51, 0, 30.0);
        assert!(take_tokens("t3", &empty, &phones()).is_err());
    }

    #[test]
    fn loudness_face_opens_on_sound_and_closes_in_silence() {
        let sr = 16_000;
        let samples: Vec<f32> = (0..sr * 2).map(|i| if i < sr { 0.3 * ((i as f32) * 0.05).sin() } else { 0.0 }).collect();
        let f = loudness_face(&Waveform::new(samples, sr as u32), 60, 30.0);
        let jaw = f.index_of("jawOpen").unwrap();
        assert!(f.frame(15)[jaw] > 0.5 && f.frame(45)[jaw] == 0.0);
        assert_eq!(f.weights.iter().enumerate().filter(|(i, w)| i % 51 != jaw && **w != 0.0).count(), 0);
    }
}
