//! Speech-like audio from a [`Plan`]: a formant synthesiser (source-filter model).
//!
//! Hand-written because no crate in our stack synthesises speech, and the rules must
//! be exactly the ones the motion is derived from.
//!
//! - Source: an impulse train at f0 (linear f0 ramp per vowel, ±1 % jitter), through
//!   two one-pole low-passes (pole 0.95, about -12 dB/octave glottal tilt), plus 2 %
//!   aspiration noise; the output is differentiated once (lip radiation, +6 dB/octave).
//! - Vowels: the source through three cascaded Klatt resonators at F1, F2, F3 of the
//!   vowel times the speaker's formant scale, bandwidths 80 / 110 / 160 Hz;
//!   `y[n] = A x[n] + B y[n-1] + C y[n-2]`, `C = -exp(-2π bw/fs)`,
//!   `B = 2 exp(-π bw/fs) cos(2π f/fs)`, `A = 1 - B - C` (unity gain at DC).
//!   Amplitude = [`Syllable::envelope`].
//! - Consonants: fricatives are white noise through one resonator (s 5.5 kHz, sh
//!   2.7 kHz, f 4 kHz broad) under a raised-cosine envelope; plosives are 70 % silence
//!   (closure) then a 20 ms decaying noise burst (p low, t high, k mid); nasals a voiced
//!   murmur through a 250 Hz resonator.
//! - Levels: each component is rendered raw, then scaled to a fixed RMS relative to a
//!   vowel's (fricatives 0.35 s/sh, 0.2 f; bursts 0.6; nasals 0.3), times the syllable
//!   gain; so loudness is set by the plan, not by the resonators' peak gains.
//! - The take is scaled so its peak is `0.9 · min(1, loudness / 1.35)` (emotion
//!   loudness survives across takes, nothing clips).

use super::plan::{Consonant, Plan, Syllable};
use super::rng::Rng;
use super::SynthRules;
use std::f64::consts::PI;

/// RMS of a sustained unstressed vowel before the take's peak normalisation; every
/// component is scaled relative to it (fricatives 0.35 / 0.2, bursts 0.6, nasals 0.3).
const VOWEL_RMS: f32 = 0.1;

struct Resonator {
    a: f32,
    b: f32,
    c: f32,
    y1: f32,
    y2: f32,
}

impl Resonator {
    fn new(freq: f32, bw: f32, fs: f32) -> Resonator {
        let f = freq.min(0.45 * fs);
        let c = -(-2.0 * PI * bw as f64 / fs as f64).exp();
        let b = 2.0 * (-PI * bw as f64 / fs as f64).exp() * (2.0 * PI * f as f64 / fs as f64).cos();
        Resonator { a: (1.0 - b - c) as f32, b: b as f32, c: c as f32, y1: 0.0, y2: 0.0 }
    }
    #[inline]
    fn tick(&mut self, x: f32) -> f32 {
        let y = self.a * x + self.b * self.y1 + self.c * self.y2;
        self.y2 = self.y1;
        self.y1 = y;
        y
    }
}

/// Glottal pulse train with tilt; `f0` may change every sample.
struct Glottis {
    phase: f64,
    lp1: f32,
    lp2: f32,
    prev: f32,
}

impl Glottis {
    fn new() -> Glottis {
        Glottis { phase: 0.0, lp1: 0.0, lp2: 0.0, prev: 0.0 }
    }
    #[inline]
    fn tick(&mut self, f0: f64, fs: f64, noise: f32) -> f32 {
        self.phase += f0 / fs;
        let mut x = 0.0;
        if self.phase >= 1.0 {
            self.phase -= 1.0;
            x = 1.0;
        }
        self.lp1 = 0.95 * self.lp1 + x;
        self.lp2 = 0.95 * self.lp2 + self.lp1;
        let src = self.lp2 * 0.05 + 0.02 * noise;
        let out = src - self.prev;
        self.prev = src;
        out
    }
}

/// Render the plan's audio at `rules.sample_rate`.
pub fn render(plan: &Plan, rules: &SynthRules, rng: &mut Rng) -> Vec<f32> {
    let fs = rules.sample_rate as f64;
    let n = (plan.seconds * fs).round() as usize;
    let mut out = vec![0.0f32; n];
    for syl in &plan.syllables {
        render_consonant(syl, plan, rules, rng, &mut out);
        render_vowel(syl, plan, rules, rng, &mut out);
    }
    for s in out.iter_mut() {
        *s += 2e-4 * rng.normal() as f32;
    }
    let peak = out.iter().fold(0.0f32, |m, s| m.max(s.abs()));
    if peak > 0.0 {
        let target = 0.9 * (plan.style.loudness / 1.35).min(1.0);
        let g = target / peak;
        for s in out.iter_mut() {
            *s *= g;
        }
    }
    out
}

fn render_vowel(syl: &Syllable, plan: &Plan, rules: &SynthRules, rng: &mut Rng, out: &mut [f32]) {
    let fs = rules.sample_rate as f64;
    let k = plan.voice.formant_scale;
    let fm = syl.vowel.formants();
    let mut res = [
        Resonator::new(fm[0] * k, 80.0, fs as f32),
        Resonator::new(fm[1] * k, 110.0, fs as f32),
        Resonator::new(fm[2] * k, 160.0, fs as f32),
    ];
    let mut g = Glottis::new();
    let i0 = (syl.vowel_start * fs).floor() as usize;
    let i1 = (((syl.vowel_end + rules.release_s) * fs).ceil() as usize).min(out.len());
    let dur = (syl.vowel_end - syl.vowel_start).max(1e-3);
    let mut jitter = 1.0;
    let mut raw = Vec::with_capacity(i1.saturating_sub(i0));
    for i in i0..i1 {
        let t = i as f64 / fs;
        let u = ((t - syl.vowel_start) / dur).clamp(0.0, 1.0);
        if i % 160 == 0 {
            jitter = 1.0 + 0.01 * rng.normal();
        }
        let f0 = (syl.f0[0] as f64 * (1.0 - u) + syl.f0[1] as f64 * u) * jitter;
        let mut x = g.tick(f0, fs, rng.normal() as f32);
        for r in res.iter_mut() {
            x = r.tick(x);
        }
        raw.push(x);
    }
    let scale = VOWEL_RMS / rms(&raw);
    for (k, x) in raw.iter().enumerate() {
        let i = i0 + k;
        out[i] += scale * x * syl.envelope(i as f64 / fs, rules);
    }
}

/// Root mean square (floored so that silence does not divide by zero).
fn rms(x: &[f32]) -> f32 {
    let n = x.len().max(1) as f64;
    ((x.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / n).sqrt() as f32).max(1e-9)
}

fn render_consonant(syl: &Syllable, plan: &Plan, rules: &SynthRules, rng: &mut Rng, out: &mut [f32]) {
    let fs = rules.sample_rate as f64;
    let i0 = (syl.onset * fs).floor() as usize;
    let i1 = ((syl.vowel_start * fs).ceil() as usize).min(out.len());
    if i1 <= i0 {
        return;
    }
    let len = (i1 - i0) as f64;
    let gain = syl.gain;
    match syl.consonant {
        Consonant::None => {}
        Consonant::S | Consonant::Sh | Consonant::F => {
            let (f, bw, amp) = match syl.consonant {
                Consonant::S => (5500.0, 2000.0, 0.35),
                Consonant::Sh => (2700.0, 1000.0, 0.35),
                _ => (4000.0, 4000.0, 0.2),
            };
            let mut r = Resonator::new(f, bw, fs as f32);
            let raw: Vec<f32> = (i0..i1).map(|_| r.tick(rng.normal() as f32)).collect();
            let scale = amp * VOWEL_RMS / rms(&raw);
            for (j, o) in out[i0..i1].iter_mut().enumerate() {
                let e = 0.5 - 0.5 * (2.0 * PI * j as f64 / len).cos();
                *o += scale * gain * e as f32 * raw[j];
            }
        }
        Consonant::P | Consonant::T | Consonant::K => {
            let (f, bw) = match syl.consonant {
                Consonant::P => (900.0, 1500.0),
                Consonant::T => (4000.0, 2000.0),
                _ => (2000.0, 1000.0),
            };
            let mut r = Resonator::new(f, bw, fs as f32);
            let burst = i0 + (0.7 * len) as usize;
            let raw: Vec<f32> = (burst..i1).map(|_| r.tick(rng.normal() as f32)).collect();
            let scale = 0.6 * VOWEL_RMS / rms(&raw);
            for (j, o) in out[burst..i1].iter_mut().enumerate() {
                let e = (-(j as f64) / (0.005 * fs)).exp();
                *o += scale * gain * e as f32 * raw[j];
            }
        }
        Consonant::M | Consonant::N => {
            let mut g = Glottis::new();
            let k = plan.voice.formant_scale;
            let mut r1 = Resonator::new(250.0 * k, 100.0, fs as f32);
            let mut r2 = Resonator::new(2500.0 * k, 300.0, fs as f32);
            let raw: Vec<f32> = (i0..i1)
                .map(|_| {
                    let x = g.tick(syl.f0[0] as f64, fs, rng.normal() as f32);
                    r1.tick(x) + 0.1 * r2.tick(x)
                })
                .collect();
            let scale = 0.3 * VOWEL_RMS / rms(&raw);
            for (j, o) in out[i0..i1].iter_mut().enumerate() {
                let e = (0.5 - 0.5 * (PI * j as f64 / len * 2.0).cos()).max(0.0).sqrt();
                *o += scale * gain * e as f32 * raw[j];
            }
        }
    }
}
