//! The eyes that no audio decides: blinks and gaze, sampled from a seed.
//!
//! A face generator trained by regression learns the conditional mean of each channel, and the
//! mean of randomly timed blinks and saccades is a still, half-open stare: the timing of a
//! blink or a glance is not in the audio, so it cannot be predicted, only sampled. [`Eyes`]
//! samples it as a stochastic process over frames that reads the speech's loudness (for phrase
//! boundaries) and a seed; [`EyeChannels::apply`] writes it onto a face. Generation applies it
//! to the finished face, offline and live alike: frame `k` depends only on the seed and the
//! audio before `k / fps`, so the same seed gives the same eyes whether the audio arrived at
//! once or in pieces.
//!
//! # The rules (constants in [`EyeRules`])
//! - **Speech activity**: the RMS level of the 50 ms of audio before each frame against a
//!   noise floor that follows the quietest level down at once and up by 3 dB a second;
//!   speaking when 12 dB above the floor and above −50 dBFS.
//! - **Blinks**: spontaneous blinks as a Poisson process of 14 a minute with 0.5 s refractory
//!   time (adults blink 10–26 times a minute in conversation: Bentivoglio et al. 1997, Mov.
//!   Disord. 12(6)); a pause of 0.2 s after at least 1 s of speech adds a blink with
//!   probability 0.35 (blinks cluster at pauses and phrase ends: Cummins 2012, "Gaze and
//!   blinking in dyadic conversation", J. Eye Mov. Res.; Nakano & Kitazawa 2010). A blink closes
//!   in 70–110 ms, stays shut 0–40 ms and opens in 130–230 ms (the lid opens slower than it
//!   closes: Evinger, Manning & Sibony 1991, Invest. Ophthalmol. Vis. Sci. 32(2)), 200–380 ms in
//!   all, to a depth of 0.8–1.0.
//! - **Gaze**: fixations of log-normal length (median 1.1 s while speaking, 1.8 s otherwise;
//!   0.3–4 s), each ending in a saccade to a new target: the listener (straight ahead, jitter
//!   1.5°) with probability 0.45 while speaking and 0.7 otherwise (speakers look at their
//!   listener less than listeners do: Kendon 1967, Acta Psychol. 26; Argyle & Cook 1976),
//!   else a glance away (yaw σ 10°, pitch mean 3° down, σ 5°; at most 25° and 15°). A saccade
//!   lasts 21 ms + 2.2 ms per degree (the main sequence: Carpenter 1988), at least one frame;
//!   one of more than 15° brings a blink with probability 0.3 (gaze-evoked blinks: Evinger et
//!   al. 1994, Exp. Brain Res. 100).
//! - **Lids follow gaze**: looking down lowers the upper lid (eyeBlink + 0.35 · eyeLookDown),
//!   looking up widens it (eyeWide + 0.25 · eyeLookUp); a blink narrows the lower lid
//!   (eyeSquint + 0.15 · blink).
//!
//! The ARKit weights of a gaze are linear in the angle up to [`EYE_MAX_RAD`] at weight 1: yaw
//! towards the face's left is the left eye's eyeLookOut and the right eye's eyeLookIn; pitch
//! down is eyeLookDown of both (the signs of Live Link Face's eye rotations).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The eye rotation at an eyeLook* weight of 1 (30°).
pub const EYE_MAX_RAD: f64 = std::f64::consts::PI / 6.0;

/// The constants of the rules (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct EyeRules {
    pub blinks_per_min: f64,
    pub blink_refractory_s: f64,
    pub pause_blink_prob: f64,
    pub pause_after_speech_s: f64,
    pub pause_s: f64,
    pub fixation_median_speaking_s: f64,
    pub fixation_median_silent_s: f64,
    pub listener_prob_speaking: f64,
    pub listener_prob_silent: f64,
    pub saccade_blink_deg: f64,
    pub saccade_blink_prob: f64,
}

impl Default for EyeRules {
    fn default() -> Self {
        Self {
            blinks_per_min: 14.0,
            blink_refractory_s: 0.5,
            pause_blink_prob: 0.35,
            pause_after_speech_s: 1.0,
            pause_s: 0.2,
            fixation_median_speaking_s: 1.1,
            fixation_median_silent_s: 1.8,
            listener_prob_speaking: 0.45,
            listener_prob_silent: 0.7,
            saccade_blink_deg: 15.0,
            saccade_blink_prob: 0.3,
        }
    }
}

/// The eyes at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EyeFrame {
    /// Lid closure of the blink, 0 (open) to 1.
    pub blink: f32,
    /// Gaze yaw towards the face's left, radians.
    pub yaw: f32,
    /// Gaze pitch downwards, radians.
    pub pitch: f32,
}

#[derive(Debug, Clone)]
struct Blink {
    start: f64,
    close: f64,
    hold: f64,
    open: f64,
    depth: f64,
}

impl Blink {
    fn at(&self, t: f64) -> Option<f64> {
        let u = t - self.start;
        let smooth = |x: f64| x * x * (3.0 - 2.0 * x);
        if u < 0.0 {
            Some(0.0)
        } else if u < self.close {
            Some(self.depth * smooth(u / self.close))
        } else if u < self.close + self.hold {
            Some(self.depth)
        } else if u < self.close + self.hold + self.open {
            Some(self.depth * (1.0 - smooth((u - self.close - self.hold) / self.open)))
        } else {
            None
        }
    }
}

/// The stochastic eye process over frames at one frame rate (module doc). Feed it the speech
/// with [`Eyes::push_audio`] (16 kHz or any rate, as it arrives) and take frames in order with
/// [`Eyes::step`].
#[derive(Debug, Clone)]
pub struct Eyes {
    rules: EyeRules,
    fps: f64,
    sample_rate: f64,
    rng: ChaCha8Rng,
    frame: usize,
    /// The last 50 ms of audio: samples and the absolute index of the first.
    audio: std::collections::VecDeque<f32>,
    audio_start: usize,
    floor_db: Option<f64>,
    speech_s: f64,
    silence_s: f64,
    pause_handled: bool,
    next_blink: f64,
    last_blink: f64,
    blink: Option<Blink>,
    gaze: (f64, f64),
    saccade: Option<Saccade>,
    fixation_end: f64,
}

/// A gaze movement under way: from and to (yaw, pitch in degrees), its start and duration (s).
#[derive(Debug, Clone, Copy)]
struct Saccade {
    from: (f64, f64),
    to: (f64, f64),
    start: f64,
    duration: f64,
}

const WINDOW_S: f64 = 0.05;

impl Eyes {
    pub fn new(seed: u64, fps: f64, sample_rate: u32) -> Self {
        Self::with_rules(seed, fps, sample_rate, EyeRules::default())
    }

    pub fn with_rules(seed: u64, fps: f64, sample_rate: u32, rules: EyeRules) -> Self {
        // a stream of its own: the same seed as the diffusion noise must not draw the same numbers
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4579_6573_2062_6c6b);
        let first_blink = exp(&mut rng, 60.0 / rules.blinks_per_min);
        // the time left of the fixation the face starts in (the process as if it had been going)
        let fixation_end = rng.random::<f64>() * lognormal(&mut rng, rules.fixation_median_silent_s);
        Self {
            rules,
            fps,
            sample_rate: sample_rate as f64,
            rng,
            frame: 0,
            audio: Default::default(),
            audio_start: 0,
            floor_db: None,
            speech_s: 0.0,
            silence_s: 0.0,
            pause_handled: true,
            next_blink: first_blink,
            last_blink: f64::NEG_INFINITY,
            blink: None,
            gaze: (0.0, 0.0),
            saccade: None,
            fixation_end,
        }
    }

    /// Append speech samples (mono, at the rate given to [`Eyes::new`]).
    pub fn push_audio(&mut self, samples: &[f32]) {
        self.audio.extend(samples);
        let keep = (WINDOW_S * self.sample_rate).ceil() as usize;
        // keep what the next frame's window may still read
        let next_t = self.frame as f64 / self.fps;
        let first_needed = ((next_t - WINDOW_S) * self.sample_rate).floor().max(0.0) as usize;
        while self.audio.len() > keep && self.audio_start < first_needed {
            self.audio.pop_front();
            self.audio_start += 1;
        }
    }

    /// The level (dBFS) of the audio in the 50 ms before `t`, of what has arrived.
    fn level_db(&self, t: f64) -> f64 {
        let end = (t * self.sample_rate).round() as usize;
        let start = ((t - WINDOW_S) * self.sample_rate).round().max(0.0) as usize;
        let lo = start.max(self.audio_start) - self.audio_start;
        let hi = end.min(self.audio_start + self.audio.len()).saturating_sub(self.audio_start);
        if hi <= lo {
            return f64::NEG_INFINITY;
        }
        let ms: f64 = self.audio.range(lo..hi).map(|&s| (s as f64) * (s as f64)).sum::<f64>() / (hi - lo) as f64;
        10.0 * ms.max(1e-12).log10()
    }

    /// The next frame.
    pub fn step(&mut self) -> EyeFrame {
        let dt = 1.0 / self.fps;
        let t = self.frame as f64 * dt;
        self.frame += 1;
        let r = self.rules.clone();

        let level = self.level_db(t);
        let floor = match self.floor_db {
            Some(f) if level.is_finite() => (f + 3.0 * dt).min(level),
            Some(f) => f,
            None if level.is_finite() => level,
            None => -120.0,
        };
        self.floor_db = Some(floor);
        let speaking = level > -50.0 && level > floor + 12.0;
        if speaking {
            if self.silence_s >= r.pause_s {
                self.speech_s = 0.0;
            }
            self.speech_s += dt;
            self.silence_s = 0.0;
            self.pause_handled = false;
        } else {
            self.silence_s += dt;
        }

        // blinks: spontaneous, at a pause after speech, with a large saccade
        let mut want_blink = t >= self.next_blink;
        if !self.pause_handled && self.silence_s >= r.pause_s {
            self.pause_handled = true;
            if self.speech_s >= r.pause_after_speech_s && self.rng.random::<f64>() < r.pause_blink_prob {
                want_blink = true;
            }
        }

        // gaze: hold the fixation, or start a saccade to a new target
        if self.saccade.is_none() && t >= self.fixation_end {
            let p_listener = if speaking { r.listener_prob_speaking } else { r.listener_prob_silent };
            let deg = std::f64::consts::PI / 180.0;
            let target = if self.rng.random::<f64>() < p_listener {
                (normal(&mut self.rng) * 1.5 * deg, normal(&mut self.rng) * 1.5 * deg)
            } else {
                ((normal(&mut self.rng) * 10.0).clamp(-25.0, 25.0) * deg, (3.0 + normal(&mut self.rng) * 5.0).clamp(-15.0, 15.0) * deg)
            };
            let amp = ((target.0 - self.gaze.0).powi(2) + (target.1 - self.gaze.1).powi(2)).sqrt() / deg;
            let duration = (0.021 + 0.0022 * amp).max(dt);
            self.saccade = Some(Saccade { from: self.gaze, to: target, start: t, duration });
            if amp > r.saccade_blink_deg && self.rng.random::<f64>() < r.saccade_blink_prob {
                want_blink = true;
            }
            let median = if speaking { r.fixation_median_speaking_s } else { r.fixation_median_silent_s };
            self.fixation_end = t + duration + lognormal(&mut self.rng, median);
        }
        if let Some(Saccade { from, to, start, duration }) = self.saccade {
            let u = ((t + dt - start) / duration).min(1.0);
            self.gaze = (from.0 + u * (to.0 - from.0), from.1 + u * (to.1 - from.1));
            if u >= 1.0 {
                self.saccade = None;
            }
        }

        if want_blink && self.blink.is_none() && t - self.last_blink >= r.blink_refractory_s {
            self.blink = Some(Blink {
                start: t,
                close: self.rng.random_range(0.07..0.11),
                hold: self.rng.random_range(0.0..0.04),
                open: self.rng.random_range(0.13..0.23),
                depth: self.rng.random_range(0.8..1.0),
            });
            self.last_blink = t;
        }
        if t >= self.next_blink {
            self.next_blink = t.max(self.last_blink + r.blink_refractory_s) + exp(&mut self.rng, 60.0 / r.blinks_per_min);
        }
        let blink = match self.blink.as_ref().map(|b| b.at(t)) {
            Some(Some(v)) => v,
            Some(None) => {
                self.blink = None;
                0.0
            }
            None => 0.0,
        };
        EyeFrame { blink: blink as f32, yaw: self.gaze.0 as f32, pitch: self.gaze.1 as f32 }
    }
}

fn exp(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    -mean * (1.0 - rng.random::<f64>()).ln()
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Log-normal with the given median, σ 0.5 in log space, cut to 0.3–4 s.
fn lognormal(rng: &mut ChaCha8Rng, median: f64) -> f64 {
    (median * (0.5 * normal(rng)).exp()).clamp(0.3, 4.0)
}

/// The eye frames of `frames` frames of `samples` (mono at `sample_rate`), fed as they would
/// arrive: the same frames as any other feeding of the same audio.
pub fn eyes_for_audio(seed: u64, fps: f64, samples: &[f32], sample_rate: u32, frames: usize) -> Vec<EyeFrame> {
    let mut eyes = Eyes::new(seed, fps, sample_rate);
    let mut fed = 0;
    (0..frames)
        .map(|k| {
            let need = ((k as f64 / fps * sample_rate as f64).round() as usize).min(samples.len());
            if need > fed {
                eyes.push_audio(&samples[fed..need]);
                fed = need;
            }
            eyes.step()
        })
        .collect()
}

/// Where the eye channels are in a face's names.
#[derive(Debug, Clone)]
pub struct EyeChannels {
    blink: [Option<usize>; 2],
    squint: [Option<usize>; 2],
    wide: [Option<usize>; 2],
    /// Left eye: out, in, up, down; right eye: the same.
    look: [[Option<usize>; 4]; 2],
}

impl EyeChannels {
    pub fn new(names: &[String]) -> Self {
        let at = |n: &str| names.iter().position(|x| x.eq_ignore_ascii_case(n));
        let side = |base: &str| [at(&format!("{base}Left")), at(&format!("{base}Right"))];
        let look = |s: &str| ["Out", "In", "Up", "Down"].map(|d| at(&format!("eyeLook{d}{s}")));
        Self { blink: side("eyeBlink"), squint: side("eyeSquint"), wide: side("eyeWide"), look: [look("Left"), look("Right")] }
    }

    /// Writes `e` onto one frame's weights: the blink combined with the face's own by the
    /// larger, the gaze and the lids' coupling added to what the face has, all clamped to [0, 1].
    pub fn apply(&self, e: &EyeFrame, weights: &mut [f32]) {
        let yaw = e.yaw as f64 / EYE_MAX_RAD;
        let pitch = e.pitch as f64 / EYE_MAX_RAD;
        let down = pitch.max(0.0) as f32;
        let up = (-pitch).max(0.0) as f32;
        let add = |w: &mut [f32], k: Option<usize>, v: f32| {
            if let Some(k) = k {
                w[k] = (w[k] + v).clamp(0.0, 1.0);
            }
        };
        for (eye, look) in self.look.iter().enumerate() {
            // left eye (0): yaw to the left is outwards; right eye (1): inwards
            let (out, inw) = if eye == 0 { (yaw.max(0.0), (-yaw).max(0.0)) } else { ((-yaw).max(0.0), yaw.max(0.0)) };
            for (k, v) in look.iter().zip([out as f32, inw as f32, up, down]) {
                add(weights, *k, v);
            }
            if let Some(k) = self.blink[eye] {
                weights[k] = (weights[k].max(e.blink) + 0.35 * down).clamp(0.0, 1.0);
            }
            add(weights, self.squint[eye], 0.15 * e.blink);
            add(weights, self.wide[eye], 0.25 * up);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ARKIT_51;

    /// Speech of 2.5 s bursts and 0.6 s pauses (a tone over a faint floor), `seconds` long.
    fn speech(seconds: f64) -> Vec<f32> {
        let sr = 16_000.0;
        (0..(seconds * sr) as usize)
            .map(|i| {
                let t = i as f64 / sr;
                let on = t % 3.1 < 2.5;
                ((if on { 0.2 } else { 0.002 }) * (t * 900.0).sin()) as f32
            })
            .collect()
    }

    fn run(seed: u64, audio: &[f32]) -> Vec<EyeFrame> {
        eyes_for_audio(seed, 30.0, audio, 16_000, audio.len() * 30 / 16_000)
    }

    /// As live: the audio in pieces of `chunk` samples, each frame taken once its time has
    /// arrived and `ahead` samples more.
    fn run_live(seed: u64, audio: &[f32], chunk: usize, ahead: usize) -> Vec<EyeFrame> {
        let mut e = Eyes::new(seed, 30.0, 16_000);
        let frames = audio.len() * 30 / 16_000;
        let mut out = Vec::new();
        let mut fed = 0;
        while out.len() < frames {
            let need = ((out.len() as f64 / 30.0) * 16_000.0).round() as usize + ahead;
            while fed < need.min(audio.len()) {
                let n = chunk.min(audio.len() - fed);
                e.push_audio(&audio[fed..fed + n]);
                fed += n;
            }
            out.push(e.step());
        }
        out
    }

    fn blinks(frames: &[EyeFrame]) -> Vec<usize> {
        (1..frames.len()).filter(|&k| frames[k].blink > 0.5 && frames[k - 1].blink <= 0.5).collect()
    }

    #[test]
    fn blink_rate_shape_and_gaze_are_plausible() {
        let audio = speech(300.0);
        let f = run(1, &audio);
        let b = blinks(&f);
        let per_min = b.len() as f64 / 5.0;
        assert!((10.0..=30.0).contains(&per_min), "{per_min} blinks a minute");
        // each blink 200-380 ms: frames above 0.05 in a row
        for &k in &b {
            let lo = (0..k).rev().find(|&j| f[j].blink <= 0.05).unwrap_or(0);
            let hi = (k..f.len()).find(|&j| f[j].blink <= 0.05).unwrap_or(f.len());
            let ms = (hi - lo) as f64 / 30.0 * 1000.0;
            assert!((100.0..=420.0).contains(&ms), "blink at {k}: {ms} ms");
        }
        // gaze moves, stays in range, and mostly fixates (few frames change much)
        let yaw: Vec<f64> = f.iter().map(|e| e.yaw as f64).collect();
        let max = yaw.iter().fold(0.0f64, |m, y| m.max(y.abs()));
        assert!(max > 5f64.to_radians() && max <= 25f64.to_radians() + 1e-6, "{max}");
        let moving = (1..f.len()).filter(|&k| (f[k].yaw - f[k - 1].yaw).abs() > 1e-4).count();
        assert!(moving > 50 && moving < f.len() / 10, "{moving} moving frames of {}", f.len());
    }

    #[test]
    fn pauses_after_speech_bring_blinks() {
        let audio = speech(600.0);
        let f = run(2, &audio);
        // blinks in the first 0.5 s of pauses (0.2 s in, where the pause rule fires) against
        // the rest, per second
        let in_pause = |k: usize| {
            let t = (k as f64 / 30.0) % 3.1;
            (2.5..3.1).contains(&t)
        };
        let b = blinks(&f);
        let pause_rate = b.iter().filter(|&&k| in_pause(k)).count() as f64 / (600.0 / 3.1 * 0.6);
        let speech_rate = b.iter().filter(|&&k| !in_pause(k)).count() as f64 / (600.0 / 3.1 * 2.5);
        assert!(pause_rate > 2.0 * speech_rate, "pauses {pause_rate}/s, speech {speech_rate}/s");
    }

    #[test]
    fn the_same_seed_gives_the_same_eyes_whatever_the_audio_pieces() {
        let audio = speech(40.0);
        let once = run(7, &audio);
        assert_eq!(once, run_live(7, &audio, 333, 1200));
        assert_eq!(once, run_live(7, &audio, audio.len(), 0));
        assert_ne!(once, run(8, &audio));
    }

    #[test]
    fn apply_writes_the_gaze_by_side_and_keeps_the_stronger_blink() {
        let names: Vec<String> = ARKIT_51.iter().map(|s| s.to_string()).collect();
        let ch = EyeChannels::new(&names);
        let at = |n: &str| names.iter().position(|x| x == n).unwrap();
        let mut w = vec![0.0f32; 51];
        w[at("eyeBlinkLeft")] = 0.7;
        let half = (EYE_MAX_RAD / 2.0) as f32;
        ch.apply(&EyeFrame { blink: 0.2, yaw: half, pitch: -half }, &mut w);
        assert!((w[at("eyeLookOutLeft")] - 0.5).abs() < 1e-6 && (w[at("eyeLookInRight")] - 0.5).abs() < 1e-6);
        assert_eq!((w[at("eyeLookInLeft")], w[at("eyeLookOutRight")], w[at("eyeLookDownLeft")]), (0.0, 0.0, 0.0));
        assert!((w[at("eyeLookUpLeft")] - 0.5).abs() < 1e-6 && (w[at("eyeWideRight")] - 0.125).abs() < 1e-6);
        assert_eq!((w[at("eyeBlinkLeft")], w[at("eyeBlinkRight")]), (0.7, 0.2));
        // a face without eye channels is left as it is
        let mut other = vec![0.3f32; 2];
        EyeChannels::new(&["jawOpen".to_string(), "mouthClose".to_string()])
            .apply(&EyeFrame { blink: 1.0, yaw: 0.3, pitch: 0.2 }, &mut other);
        assert_eq!(other, vec![0.3, 0.3]);
    }
}
