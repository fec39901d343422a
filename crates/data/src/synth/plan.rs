//! The utterance plan: every random choice of a synthetic take, made once, here.
//! Audio ([`super::voice`]) and motion ([`super::motion`]) are both rendered from it.

use super::rng::Rng;
use super::SynthRules;
use crate::beat::Emotion;

/// Vowels with their formants (Hz, adult male; scaled by the voice's formant factor)
/// and how far each opens the jaw / rounds / spreads the lips.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vowel {
    A,
    E,
    I,
    O,
    U,
}

impl Vowel {
    pub const ALL: [Vowel; 5] = [Vowel::A, Vowel::E, Vowel::I, Vowel::O, Vowel::U];
    /// F1, F2, F3 in Hz (Peterson & Barney-like averages).
    pub fn formants(self) -> [f32; 3] {
        match self {
            Vowel::A => [730.0, 1090.0, 2440.0],
            Vowel::E => [530.0, 1840.0, 2480.0],
            Vowel::I => [270.0, 2290.0, 3010.0],
            Vowel::O => [570.0, 840.0, 2410.0],
            Vowel::U => [300.0, 870.0, 2240.0],
        }
    }
    /// Jaw opening 0..1 (follows F1).
    pub fn openness(self) -> f32 {
        match self {
            Vowel::A => 1.0,
            Vowel::E => 0.65,
            Vowel::I => 0.35,
            Vowel::O => 0.75,
            Vowel::U => 0.4,
        }
    }
    /// (funnel, pucker, stretch) lip shapes 0..1.
    pub fn lips(self) -> (f32, f32, f32) {
        match self {
            Vowel::A => (0.0, 0.0, 0.1),
            Vowel::E => (0.0, 0.0, 0.35),
            Vowel::I => (0.0, 0.0, 0.6),
            Vowel::O => (0.55, 0.2, 0.0),
            Vowel::U => (0.3, 0.65, 0.0),
        }
    }
    pub fn letter(self) -> char {
        ['a', 'e', 'i', 'o', 'u'][self as usize]
    }
    /// The ARPAbet vowel of the formants (Peterson & Barney's ɑ ɛ i ɔ u), as BEAT's aligner
    /// labels phones.
    pub fn arpabet(self) -> &'static str {
        ["AA", "EH", "IY", "AO", "UW"][self as usize]
    }
}

/// Syllable onsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Consonant {
    None,
    /// Lip closure then a burst (p), mouthClose.
    P,
    /// Tongue closure then a burst (t, k).
    T,
    K,
    /// Fricatives: band noise (s high, sh mid, f broad).
    S,
    Sh,
    F,
    /// Nasals: low voiced murmur (m with lip closure).
    M,
    N,
}

impl Consonant {
    pub const ALL: [Consonant; 9] =
        [Consonant::None, Consonant::P, Consonant::T, Consonant::K, Consonant::S, Consonant::Sh, Consonant::F, Consonant::M, Consonant::N];
    pub fn letters(self) -> &'static str {
        match self {
            Consonant::None => "",
            Consonant::P => "p",
            Consonant::T => "t",
            Consonant::K => "k",
            Consonant::S => "s",
            Consonant::Sh => "sh",
            Consonant::F => "f",
            Consonant::M => "m",
            Consonant::N => "n",
        }
    }
    /// Closes the lips (drives mouthClose).
    pub fn labial(self) -> bool {
        matches!(self, Consonant::P | Consonant::M)
    }
}

/// One syllable: consonant `[onset, vowel_start)`, vowel `[vowel_start, vowel_end)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Syllable {
    pub consonant: Consonant,
    pub vowel: Vowel,
    pub onset: f64,
    pub vowel_start: f64,
    pub vowel_end: f64,
    pub stressed: bool,
    /// Linear amplitude of the vowel (stress and emotion included).
    pub gain: f32,
    /// f0 at the vowel's start and end, Hz (phrase declination and stress included).
    pub f0: [f32; 2],
    pub phrase: usize,
    pub word: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Word {
    pub text: String,
    pub start: f64,
    pub end: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phrase {
    pub start: f64,
    pub end: f64,
}

/// How a voice sounds: drawn from the corpus seed and the speaker id (or the take id, under
/// [`super::VoiceDraw::PerTake`]), so another corpus seed gives the same speakers new voices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voice {
    /// Mean f0 at phrase start, Hz.
    pub f0: f32,
    /// Relative f0 rise of a stressed syllable.
    pub f0_range: f32,
    /// Formant scaling (vocal tract length: < 1 longer, > 1 shorter).
    pub formant_scale: f32,
    /// Speech rate multiplier (> 1 faster); also speeds up gestures.
    pub tempo: f32,
}

/// How a speaker moves: drawn from the speaker id alone, the same under every corpus seed (a
/// speaker is one person; the style conditioning of the models names them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Manner {
    pub hand: Handedness,
    /// Arm stroke and head nod amplitude multipliers.
    pub arm_amp: f32,
    pub nod_amp: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handedness {
    Right,
    Left,
    Both,
}

impl Voice {
    pub fn draw(rng: &mut Rng) -> Voice {
        let female = rng.uniform() < 0.5;
        let (f0, fs) =
            if female { (rng.range(175.0, 235.0), rng.range(1.08, 1.18)) } else { (rng.range(95.0, 135.0), rng.range(0.92, 1.02)) };
        Voice { f0: f0 as f32, f0_range: rng.range(0.1, 0.3) as f32, formant_scale: fs as f32, tempo: rng.range(0.85, 1.2) as f32 }
    }
}

impl Manner {
    pub fn draw(rng: &mut Rng) -> Manner {
        let h = rng.uniform();
        let hand = if h < 0.5 {
            Handedness::Right
        } else if h < 0.8 {
            Handedness::Left
        } else {
            Handedness::Both
        };
        Manner { hand, arm_amp: rng.range(0.6, 1.4) as f32, nod_amp: rng.range(0.5, 1.5) as f32 }
    }
}

/// How an emotion changes voice and motion (multipliers unless said otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmotionStyle {
    pub loudness: f32,
    pub f0: f32,
    pub f0_range: f32,
    pub tempo: f32,
    pub gesture: f32,
    /// Face offsets 0..1: smile (both sides; contempt: left only), inner-brow raise,
    /// brow lowering, nose sneer.
    pub smile: f32,
    pub brow_up: f32,
    pub brow_down: f32,
    pub sneer: f32,
}

impl EmotionStyle {
    pub fn of(e: Emotion) -> EmotionStyle {
        let s = |loudness, f0, f0_range, tempo, gesture, smile, brow_up, brow_down, sneer| EmotionStyle {
            loudness,
            f0,
            f0_range,
            tempo,
            gesture,
            smile,
            brow_up,
            brow_down,
            sneer,
        };
        match e {
            Emotion::Neutral => s(1.0, 1.0, 1.0, 1.0, 1.0, 0.05, 0.0, 0.0, 0.0),
            Emotion::Happiness => s(1.15, 1.1, 1.3, 1.05, 1.2, 0.55, 0.1, 0.0, 0.0),
            Emotion::Anger => s(1.35, 1.05, 1.2, 1.1, 1.5, 0.0, 0.0, 0.5, 0.1),
            Emotion::Sadness => s(0.7, 0.92, 0.6, 0.85, 0.5, 0.0, 0.3, 0.0, 0.0),
            Emotion::Contempt => s(0.95, 0.98, 0.8, 0.95, 0.8, 0.35, 0.0, 0.15, 0.05),
            Emotion::Surprise => s(1.2, 1.2, 1.5, 1.05, 1.3, 0.1, 0.5, 0.0, 0.0),
            Emotion::Fear => s(0.9, 1.15, 1.1, 1.15, 0.8, 0.0, 0.4, 0.1, 0.0),
            Emotion::Disgust => s(1.0, 0.95, 0.9, 0.95, 0.9, 0.0, 0.0, 0.3, 0.45),
        }
    }
}

/// Everything a take is rendered from.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub seconds: f64,
    pub emotion: Emotion,
    pub voice: Voice,
    pub manner: Manner,
    pub style: EmotionStyle,
    pub syllables: Vec<Syllable>,
    pub words: Vec<Word>,
    pub phrases: Vec<Phrase>,
}

impl Plan {
    /// Draw phrases of syllables until `seconds` is filled (the last phrase ends
    /// before `seconds - rules.tail_s`).
    pub fn draw(rules: &SynthRules, voice: Voice, manner: Manner, emotion: Emotion, seconds: f64, rng: &mut Rng) -> Plan {
        let style = EmotionStyle::of(emotion);
        let rate = (voice.tempo * style.tempo) as f64;
        let mut t = rng.range(rules.lead_s.0, rules.lead_s.1);
        let end_limit = seconds - rules.tail_s;
        let mut syllables = Vec::new();
        let mut words = Vec::new();
        let mut phrases = Vec::new();
        'phrases: loop {
            let n = rng.int(rules.phrase_syllables.0, rules.phrase_syllables.1);
            let phrase_start = t;
            let f0_start = voice.f0 * style.f0 * rng.range(0.95, 1.08) as f32;
            let mut phrase_syl = Vec::new();
            let mut word_len = 0;
            let mut word_text = String::new();
            let mut word_start = t;
            for k in 0..n {
                let stressed = rng.uniform() < rules.stress_prob || (k == 0 && n >= 4 && rng.uniform() < 0.5);
                let len_mul = if stressed { rules.stress_length } else { 1.0 } / rate;
                let consonant = Consonant::ALL[rng.int(0, Consonant::ALL.len() - 1)];
                let vowel = Vowel::ALL[rng.int(0, Vowel::ALL.len() - 1)];
                let c_len = if consonant == Consonant::None { 0.0 } else { rng.range(rules.consonant_s.0, rules.consonant_s.1) * len_mul };
                let v_len = rng.range(rules.vowel_s.0, rules.vowel_s.1) * len_mul;
                if t + c_len + v_len > end_limit {
                    if !phrase_syl.is_empty() {
                        if word_len > 0 {
                            words.push(Word { text: word_text.clone(), start: word_start, end: t });
                        }
                        phrases.push(Phrase { start: phrase_start, end: t });
                        syllables.append(&mut phrase_syl);
                    }
                    break 'phrases;
                }
                let progress = k as f32 / n.max(2) as f32;
                let decl = 1.0 - rules.declination * progress;
                let bump = if stressed { 1.0 + voice.f0_range * style.f0_range } else { 1.0 };
                let f0a = f0_start * decl * bump;
                let f0b = f0_start
                    * (1.0 - rules.declination * (k as f32 + 1.0) / n.max(2) as f32)
                    * if stressed { 1.0 + 0.4 * voice.f0_range * style.f0_range } else { 1.0 };
                let gain = style.loudness * if stressed { rules.stress_gain } else { 1.0 } * rng.range(0.85, 1.15) as f32;
                if word_len == 0 {
                    word_start = t;
                    word_text.clear();
                }
                word_text.push_str(consonant.letters());
                word_text.push(vowel.letter());
                phrase_syl.push(Syllable {
                    consonant,
                    vowel,
                    onset: t,
                    vowel_start: t + c_len,
                    vowel_end: t + c_len + v_len,
                    stressed,
                    gain,
                    f0: [f0a, f0b],
                    phrase: phrases.len(),
                    word: words.len(),
                });
                t += c_len + v_len;
                word_len += 1;
                let last = k + 1 == n;
                if last || (word_len >= 1 && rng.uniform() < rules.word_break_prob) || word_len >= 3 {
                    words.push(Word { text: word_text.clone(), start: word_start, end: t });
                    word_len = 0;
                    if !last {
                        t += rng.range(0.0, 0.04) / rate;
                    }
                }
            }
            phrases.push(Phrase { start: phrase_start, end: t });
            syllables.append(&mut phrase_syl);
            t += rng.range(rules.pause_s.0, rules.pause_s.1) / rate;
            if t >= end_limit {
                break;
            }
        }
        Plan { seconds, emotion, voice, manner, style, syllables, words, phrases }
    }
}

impl Syllable {
    /// Vowel amplitude envelope at time `t` (s): 0 before `vowel_start`, a raised-cosine
    /// attack of `rules.attack_s`, flat `gain` until `vowel_end`, raised-cosine release of
    /// `rules.release_s`. The audio's vowel amplitude and the jaw target both use it.
    pub fn envelope(&self, t: f64, rules: &SynthRules) -> f32 {
        if t < self.vowel_start || t >= self.vowel_end + rules.release_s {
            return 0.0;
        }
        let shape = if t < self.vowel_start + rules.attack_s {
            0.5 - 0.5 * (std::f64::consts::PI * (t - self.vowel_start) / rules.attack_s).cos()
        } else if t < self.vowel_end {
            1.0
        } else {
            0.5 + 0.5 * (std::f64::consts::PI * (t - self.vowel_end) / rules.release_s).cos()
        };
        self.gain * shape as f32
    }
}
