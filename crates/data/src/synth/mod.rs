//! A synthetic corpus in BEAT v0.2.1's exact layout and formats, whose motion is a
//! causal, learnable function of its audio plus noise.
//!
//! Two sources of audio: formant speech rendered from a plan (this module, [`voice`]), or
//! recorded or synthesised speech with phone tiers ([`speech`], `unigesture synth --speech`),
//! whose face comes from its phones ([`visemes`]) and whose body from its prosody.
//!
//! Layout: `OUT/{spk}/{take}.bvh|.json|.wav|.TextGrid|.csv|.txt` (BEAT's folders per
//! speaker id, e.g. `OUT/2/2_scott_0_1_1.bvh`). Formats: BVH on the embedded BEAT
//! skeleton at 120 fps; face JSON at 60 fps with the 51 ARKit names; 16 kHz 16-bit mono
//! WAV; Praat TextGrid with `words` and `phones` interval tiers; emotion `.csv`
//! (`name,start_time,end_time,duration,score` without header, one row per take: the
//! emotion name, 0, duration, duration, BEAT class index); semantic `.txt`
//! (tab-separated `name start_time end_time duration score keywords`, one `beat` row per
//! arm stroke (module doc end): score = stroke amplitude, keywords = the word).
//!
//! Take ids ([`take_ids`]) cycle through speech ids and conversations chosen so that
//! every split of both schemes is non-empty from 1 speaker × 3 takes on, the emotions are
//! covered from 15 takes per speaker on, and every emotion with a take in BEAT's test or val
//! split also has one in its train split (BEAT's own split puts each emotion block's first
//! take in test and its last in val: a corpus of only those would test emotions training never
//! heard). BEAT data keeps BEAT's split; this is the synthetic corpus' choice of takes.
//!
//! # The rules (all constants in [`SynthRules`], all randomness in [`plan::Plan`], the
//! [`plan::Voice`] and the per-speaker [`plan::Manner`], ChaCha8 seeded by `(seed, take)`)
//!
//! Speakers: a speaker's manner (dominant hand, arm and nod amplitude) depends on the speaker id
//! alone, so every corpus seed has the same four people; the voice (f0, formant scale, tempo) is
//! drawn from the corpus seed and the speaker ([`VoiceDraw::PerSpeaker`], the default: another
//! seed gives the same speakers new voices and new utterances) or from the seed and the take
//! ([`VoiceDraw::PerTake`]: every take a new voice, an augmentation for training).
//!
//! Speech ([`voice`]): phrases of 3-9 syllables separated by 0.25-0.7 s pauses;
//! syllable = optional consonant (p t k s sh f m n; 40-90 ms) + vowel (a e i o u; 90-180
//! ms, formants F1-F3 scaled per speaker); 30 % of syllables stressed (×1.8 louder, ×1.4
//! longer, f0 bump `1 + f0_range`); f0 declines by 20 % across a phrase; per speaker
//! f0 (95-135 or 175-235 Hz), formant scale, tempo 0.85-1.2; emotion scales loudness,
//! f0, f0 range, tempo ([`plan::EmotionStyle`]).
//!
//! Face (60 fps, one-pole filtered towards targets, 30 ms jaw / 40 ms lips):
//! - `jawOpen = 0.35 · Σ envelope·openness(vowel)`; `mouthLowerDown* = 0.4·jaw`,
//!   `mouthUpperUp* = 0.12·jaw`; envelope = the vowel amplitude envelope of the audio;
//! - `mouthClose = 0.7` during p/m closures; `mouthFunnel` (o, u), `mouthPucker` (u, o),
//!   `mouthStretch*` (i, e) by vowel shape;
//! - `mouthSmile*` = emotion smile (happiness 0.55, contempt left side only) +
//!   happiness 0.15·envelope; `cheekSquint* = smile/2`; `browDown*`, `noseSneer*` by emotion;
//! - `browInnerUp`, `browOuterUp*` = emotion offset + 0.45 · Σ stressed pulses (tp 120 ms);
//! - blinks: Poisson 0.3 Hz (0.4 s refractory), 150 ms triangle; Gaussian noise
//!   low-passed at 0.25 s, σ 0.01, all weights clamped to [0, 1].
//!
//! Body (120 fps, standing pose of the embedded skeleton's frame 1, rotations added in
//! the parent frame):
//! - arm strokes: `stroke = 1.5·tanh(Σ stressed g(t − vowel start) / 1.5)`, each term
//!   weighted by the syllable's loudness; shoulder flexion / abduction, elbow and wrist
//!   rotations ([`GestureAxes`]) times speaker amplitude (0.6-1.4) × emotion gesture scale
//!   (capped at 1.6); dominant hand per speaker (right 50 %, left 30 %, both 20 %; off hand
//!   0.3). The profile `g` depends on [`GestureTiming`]:
//!   - `Reactive` (`SynthRules::default()`'s; `unigesture synth` writes the synchronous
//!     corpus unless `--gesture-timing reactive`): the causal pulse `g(τ) = h(τ)` with tp `0.25 s / tempo`,
//!     `h(τ) = (τ/tp)²·e^(2(1−τ/tp))` ([`motion::pulse`]): the hand peaks 0.25 s after the
//!     vowel starts, between syllable onsets. Its beat consistency is below chance: the
//!     ground truth's speed minima fall at rests before strokes and in pauses (e2e corpus,
//!     filtered BC: GT 0.171, another take of the speaker 0.200; crates/eval e2e_learning);
//!   - `Synchronous`: McNeill's (1992) gesture phases timed by the phonological synchrony
//!     rule (the stroke precedes or ends at the stressed syllable, never follows it):
//!     raised-cosine stroke over `0.15 s / tempo`, post-stroke hold of `0.3 s / tempo`
//!     centred on the stressed vowel's start, raised-cosine retraction over
//!     `0.15 s / tempo` ([`motion::stroke`]). The kinematic apex (speed minimum, the motion
//!     beat) lands on the syllable's audio onset (librosa's onset detector fires at the
//!     vowel start, median +14 ms) and the arm starts moving `0.3 s / tempo` before the
//!     vowel. A shorter hold does not survive the speed smoothing of the filtered BC (σ 5
//!     frames at 30 fps; hold 0.2 s: GT 0.233 vs 0.215). Same corpus: GT 0.306 vs 0.257,
//!     BC highest within ±0.05 s of zero shift. The corpus that `synth` writes by default ([`SynthRules::synchronous_corpus`]) also holds 0.4 s, stresses 45 %
//!     of the syllables and speaks slower, so that BC, an average over audio onsets, reads the
//!     sync (GT 0.371 vs 0.244 out of sync; its doc has the table);
//! - head nods (Head, Neck pitch) on stressed syllables: the same timing, reactive tp
//!   `0.15 s / tempo`, synchronous stroke 0.1 s and hold 0.2 s (÷ tempo);
//! - slow sway (Spine roll 1.5°, 0.15 Hz), breathing (Spine1 pitch 0.6°, 0.25 Hz);
//! - weight shifts: at each phrase end the side flips with p = 0.6; Hips x moves
//!   3 cm towards it and tilts 1.5° (one-pole, 0.8 s), Spine counter-tilts;
//! - noise: low-passed (0.4 s) Gaussian rotations, σ 0.6°, on spine, neck, head, arms.
//!
//! Face drives are causal (a pulse starts at its syllable, filters run forward in time), so
//! are reactive strokes and nods; synchronous ones anticipate their syllable by the stroke
//! plus half the hold, as speakers do, so a model needs the audio a few tenths of a second
//! ahead (the generators see whole windows). A model that hears the audio can time jaw, lips, brows, strokes and nods; one
//! that does not can learn only the pose, the emotion offsets and the rhythm statistics.
//!
//! Semantic `.txt` `beat` rows span each stroke: reactive from the vowel start for 2 tp,
//! synchronous from stroke start to retraction end.

pub mod motion;
pub mod plan;
mod rng;
pub mod speech;
pub mod visemes;
pub mod voice;

use crate::beat::{fnv1a64, Emotion, TakeId, SPEAKERS};
use crate::textgrid::{Interval, TextGrid, Tier};
use crate::DataError;
use plan::{Manner, Plan, Voice};
use rng::Rng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use unigesture_audio::Waveform;
use unigesture_face::FaceAnim;
use unigesture_motion::Bvh;

/// Axis (0 X, 1 Y, 2 Z of the parent's global frame) and degrees at stroke 1 for the
/// right and the left arm. The defaults were chosen by forward kinematics on the BEAT
/// standing pose (+Y up, +Z forward): flexion moves each hand forward and up, abduction
/// outward and up, the elbow lifts the forearm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GestureAxes {
    pub shoulder_flex: (usize, f64, f64),
    pub shoulder_abd: (usize, f64, f64),
    pub elbow: (usize, f64, f64),
    pub wrist: (usize, f64, f64),
}

/// Whose voice a take is spoken in (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VoiceDraw {
    /// One voice per speaker and corpus seed (the default: a speaker sounds the same in every
    /// take; another seed gives the same speakers new voices).
    PerSpeaker,
    /// A new voice for every take (seeded by the corpus seed and the take id): training audio
    /// in many voices, for models that must follow voices they have not heard.
    PerTake,
}

/// When arm strokes and head nods happen relative to their stressed syllable (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GestureTiming {
    /// Causal pulses triggered at the stressed vowel's start (the default corpus).
    Reactive,
    /// Phonological synchrony: stroke, post-stroke hold centred on the vowel's start, retraction.
    Synchronous,
}

/// Every constant of the synthesiser (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthRules {
    pub sample_rate: u32,
    pub body_fps: f64,
    pub face_fps: f64,
    pub lead_s: (f64, f64),
    pub tail_s: f64,
    pub phrase_syllables: (usize, usize),
    pub pause_s: (f64, f64),
    pub consonant_s: (f64, f64),
    pub vowel_s: (f64, f64),
    pub word_break_prob: f64,
    pub stress_prob: f64,
    pub stress_length: f64,
    pub stress_gain: f32,
    pub declination: f32,
    pub attack_s: f64,
    pub release_s: f64,
    pub jaw_gain: f32,
    pub jaw_tau_s: f64,
    pub lips_tau_s: f64,
    pub brow_gain: f32,
    pub brow_tp_s: f64,
    pub blink_rate_hz: f64,
    pub blink_refractory_s: f64,
    pub blink_s: f64,
    pub face_noise: f32,
    pub gesture: GestureAxes,
    pub off_hand: f64,
    /// Cap on speaker amplitude × emotion gesture scale.
    pub max_gesture: f64,
    /// When strokes and nods happen relative to their stressed syllable (module doc).
    pub gesture_timing: GestureTiming,
    /// One voice per speaker or one per take (module doc).
    pub voices: VoiceDraw,
    /// Reactive timing: peak time of the stroke / nod pulse after the vowel starts (tempo 1).
    pub stroke_tp_s: f64,
    pub nod_tp_s: f64,
    /// Synchronous timing: stroke (and retraction) duration and post-stroke hold (tempo 1).
    pub stroke_rise_s: f64,
    pub stroke_hold_s: f64,
    pub stroke_sat: f64,
    pub nod_deg: f64,
    /// Synchronous timing, head nod: the same profile, shorter.
    pub nod_rise_s: f64,
    pub nod_hold_s: f64,
    pub sway_deg: f64,
    pub sway_hz: f64,
    pub breath_deg: f64,
    pub breath_hz: f64,
    pub shift_cm: f64,
    pub shift_tilt_deg: f64,
    pub shift_tau_s: f64,
    pub shift_prob: f64,
    pub body_noise_deg: f64,
}

impl Default for SynthRules {
    fn default() -> Self {
        SynthRules {
            sample_rate: 16_000,
            body_fps: 120.0,
            face_fps: 60.0,
            lead_s: (0.2, 0.6),
            tail_s: 0.3,
            phrase_syllables: (3, 9),
            pause_s: (0.25, 0.7),
            consonant_s: (0.04, 0.09),
            vowel_s: (0.09, 0.18),
            word_break_prob: 0.5,
            stress_prob: 0.3,
            stress_length: 1.4,
            stress_gain: 1.8,
            declination: 0.2,
            attack_s: 0.015,
            release_s: 0.03,
            jaw_gain: 0.35,
            jaw_tau_s: 0.03,
            lips_tau_s: 0.04,
            brow_gain: 0.45,
            brow_tp_s: 0.12,
            blink_rate_hz: 0.3,
            blink_refractory_s: 0.4,
            blink_s: 0.15,
            face_noise: 0.01,
            gesture: GestureAxes {
                shoulder_flex: (0, -30.0, -30.0),
                shoulder_abd: (2, 12.0, 12.0),
                elbow: (2, 35.0, 35.0),
                wrist: (2, 12.0, -12.0),
            },
            off_hand: 0.3,
            max_gesture: 1.6,
            gesture_timing: GestureTiming::Reactive,
            voices: VoiceDraw::PerSpeaker,
            stroke_tp_s: 0.25,
            nod_tp_s: 0.15,
            stroke_rise_s: 0.15,
            stroke_hold_s: 0.3,
            stroke_sat: 1.5,
            nod_deg: 6.0,
            nod_rise_s: 0.1,
            nod_hold_s: 0.2,
            sway_deg: 1.5,
            sway_hz: 0.15,
            breath_deg: 0.6,
            breath_hz: 0.25,
            shift_cm: 3.0,
            shift_tilt_deg: 1.5,
            shift_tau_s: 0.8,
            shift_prob: 0.6,
            body_noise_deg: 0.6,
        }
    }
}

impl SynthRules {
    /// The corpus whose sync the beat consistency can read (what `unigesture synth` writes by
    /// default; `SynthRules::default()` is the reactive base the library's tests build on): [`GestureTiming::Synchronous`], a post-stroke hold of 0.4 s, 45 % of the
    /// syllables stressed, and slower speech (vowels 0.135-0.27 s, pauses 0.5-1.2 s).
    ///
    /// BC averages over audio onsets, and librosa's detector fires ~1.5 times per syllable
    /// (consonant and vowel): with the default speech 4.4 onsets/s against 1.0 stressed
    /// syllables/s, most onsets have no stroke, so chance (beats of another take) stays close to
    /// the ground truth. Measured (crates/eval e2e_learning `synth_ground_truth_is_beat_consistent`'s
    /// takes, filtered BC, GT / another take of the speaker, onsets/s, motion beats/s):
    ///
    /// | rules | GT | out of sync | ratio | onsets/s | beats/s |
    /// |---|---|---|---|---|---|
    /// | synchronous timing, default speech | 0.294 | 0.258 | 1.14 | 4.41 | 0.95 |
    /// | + hold 0.4 s | 0.297 | 0.252 | 1.18 | 4.41 | 0.93 |
    /// | + 45 % stressed (hold 0.3) | 0.326 | 0.282 | 1.16 | 4.30 | 1.07 |
    /// | + vowels × 1.5 (hold 0.3) | 0.304 | 0.233 | 1.31 | 3.55 | 0.89 |
    /// | + vowels × 1.5, hold 0.4 | 0.328 | 0.237 | 1.38 | 3.55 | 0.90 |
    /// | + vowels × 1.5, pauses 0.5-1.2 s, 45 % stressed | 0.341 | 0.242 | 1.41 | 3.09 | 0.93 |
    /// | **these rules** (that + hold 0.4 s) | **0.371** | **0.244** | **1.53** | 3.09 | 0.94 |
    /// | these with hold 0.5 s | 0.337 | 0.230 | 1.46 | 3.09 | 0.90 |
    /// | reactive timing, default speech | 0.159 | 0.182 | 0.87 | 4.41 | 0.73 |
    pub fn synchronous_corpus() -> Self {
        SynthRules {
            gesture_timing: GestureTiming::Synchronous,
            stroke_hold_s: 0.4,
            stress_prob: 0.45,
            vowel_s: (0.135, 0.27),
            pause_s: (0.5, 1.2),
            ..SynthRules::default()
        }
    }
}

/// What `unigesture synth` asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Speakers 1..=speakers of BEAT's table (1-30).
    pub speakers: usize,
    /// Takes per speaker.
    pub takes: usize,
    /// Seconds per take.
    pub seconds: f64,
    pub seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig { speakers: 2, takes: 6, seconds: 20.0, seed: 0 }
    }
}

/// `(type, start id)` of a speaker's k-th take (module doc): the first three cover BEAT test /
/// val / train, then the emotions, each emotion that has a test or val take paired with a train
/// take of the same emotion, then conversations, then more train ids.
fn take_slot(k: usize) -> (u32, u32) {
    // BEAT's split (crates/data beat.rs) puts the first id of each emotion block in test and
    // the last in val; a corpus with only those would test emotions that training never heard.
    const FIRST: [(u32, u32); 17] = [
        (0, 1),   // test
        (0, 57),  // val
        (0, 9),   // train
        (0, 66),  // happiness, train
        (0, 74),  // anger, train
        (0, 73),  // anger, test
        (0, 82),  // sadness, train
        (0, 86),  // sadness, val
        (0, 96),  // surprise, train
        (0, 95),  // surprise, test
        (0, 88),  // contempt, train
        (1, 1),   // conversation, test
        (0, 104), // fear, train
        (0, 110), // fear, val
        (0, 112), // disgust, train
        (0, 10),  // train
        (1, 12),  // conversation, val
    ];
    if k < FIRST.len() {
        return FIRST[k];
    }
    // Further train ids, avoiding those used above: speech 11..=56, then conversations 2..=11.
    // Neutral, not emotional speech in BEAT's share: measured (issue 12, 4 speakers × 60 takes,
    // one voice per take, the face on new voices) the face's L2 was 0.644× the mean face's with
    // these and 0.693× with the emotion blocks' other train ids interleaved (a new voice's emotion
    // is guessed from its loudness and pitch, wrongly on some neutral takes).
    let j = k - FIRST.len();
    if j < 46 {
        (0, 11 + j as u32)
    } else if j < 56 {
        (1, 2 + (j - 46) as u32)
    } else {
        // Beyond BEAT's id space: 119.. have no emotion (train, neutral style).
        (0, 119 + (j - 56) as u32)
    }
}

/// The take ids of a synthetic corpus, speaker-major.
pub fn take_ids(speakers: usize, takes: usize) -> Vec<TakeId> {
    let mut out = Vec::with_capacity(speakers * takes);
    for s in SPEAKERS.iter().take(speakers) {
        for k in 0..takes {
            let (ty, id) = take_slot(k);
            out.push(TakeId::new(s.id, s.name, ty, id, id));
        }
    }
    out
}

/// One synthetic take in memory.
#[derive(Debug, Clone)]
pub struct SynthTake {
    pub id: TakeId,
    pub emotion: Emotion,
    pub plan: Plan,
    pub audio: Waveform,
    pub body: Bvh,
    pub face: FaceAnim,
    /// The take's word and phone alignment when it comes from elsewhere (a speech corpus's
    /// aligner, [`speech`]); `None`: the plan's own ([`textgrid`]).
    pub alignment: Option<TextGrid>,
}

/// The voice of speaker `speaker` under corpus seed `seed`.
pub fn speaker_voice(seed: u64, speaker: u32) -> Voice {
    Voice::draw(&mut Rng::new(seed ^ 0x5eed_5a1c_e000_0000, speaker as u64))
}

/// The voice of take `id` under [`VoiceDraw::PerTake`].
pub fn take_voice(seed: u64, id: &TakeId) -> Voice {
    Voice::draw(&mut Rng::new(seed ^ 0x5eed_5a1c_e000_0000 ^ fnv1a64(id.to_string().as_bytes()), 1 << 32))
}

/// How speaker `speaker` moves: the same under every corpus seed.
pub fn speaker_manner(speaker: u32) -> Manner {
    Manner::draw(&mut Rng::new(0x6d61_6e6e_6572, speaker as u64))
}

/// Render one take (deterministic in `(rules, id, seconds, seed)`).
pub fn synth_take(rules: &SynthRules, id: &TakeId, seconds: f64, seed: u64) -> SynthTake {
    let emotion = id.emotion().unwrap_or(Emotion::Neutral);
    let voice = match rules.voices {
        VoiceDraw::PerSpeaker => speaker_voice(seed, id.speaker),
        VoiceDraw::PerTake => take_voice(seed, id),
    };
    let take_seed = seed.wrapping_add(fnv1a64(id.to_string().as_bytes()));
    let plan = Plan::draw(rules, voice, speaker_manner(id.speaker), emotion, seconds, &mut Rng::new(take_seed, 1));
    let samples = voice::render(&plan, rules, &mut Rng::new(take_seed, 2));
    let face = motion::render_face(&plan, rules, &mut Rng::new(take_seed, 3));
    let body = motion::render_body(&plan, rules, &mut Rng::new(take_seed, 4));
    SynthTake { id: id.clone(), emotion, plan, audio: Waveform::new(samples, rules.sample_rate), body, face, alignment: None }
}

/// Praat long-format TextGrid with `words` and `phones` tiers (pauses are empty intervals;
/// phones in ARPAbet, as BEAT's).
pub fn textgrid(plan: &Plan) -> String {
    let words: Vec<(f64, f64, String)> = plan.words.iter().map(|w| (w.start, w.end, w.text.clone())).collect();
    let mut phones = Vec::new();
    for s in &plan.syllables {
        if s.vowel_start > s.onset {
            phones.push((s.onset, s.vowel_start, s.consonant.letters().to_uppercase()));
        }
        phones.push((s.vowel_start, s.vowel_end, s.vowel.arpabet().to_string()));
    }
    let end = (plan.seconds * 1000.0).round() / 1000.0;
    let tier = |name: &str, iv: &[(f64, f64, String)]| {
        let intervals = fill_gaps(iv, plan.seconds).into_iter().map(|(xmin, xmax, text)| Interval { xmin, xmax, text }).collect();
        Tier::intervals(name, 0.0, end, intervals)
    };
    TextGrid { xmin: 0.0, xmax: end, tiers: vec![tier("words", &words), tier("phones", &phones)] }.to_long_string()
}

/// Intervals covering `[0, end]`: the labelled ones (rounded to ms) with empty ones between.
fn fill_gaps(iv: &[(f64, f64, String)], end: f64) -> Vec<(f64, f64, String)> {
    let r = |x: f64| (x * 1000.0).round() / 1000.0;
    let mut out = Vec::new();
    let mut t = 0.0;
    for (a, b, text) in iv {
        let (a, b) = (r(*a).max(t), r(*b));
        if b <= a {
            continue;
        }
        if a > t {
            out.push((t, a, String::new()));
        }
        out.push((a, b, text.clone()));
        t = b;
    }
    if r(end) > t {
        out.push((t, r(end), String::new()));
    }
    out
}

/// BEAT emotion `.csv` (module doc).
pub fn emotion_csv(plan: &Plan) -> String {
    format!("{},0.0,{:.3},{:.3},{}\n", plan.emotion.name(), plan.seconds, plan.seconds, plan.emotion.index())
}

/// BEAT semantic `.txt` (module doc): one `beat` row per stressed syllable.
pub fn semantic_txt(plan: &Plan, rules: &SynthRules) -> String {
    let mut s = String::new();
    let tempo = plan.voice.tempo as f64;
    let (before, after) = match rules.gesture_timing {
        GestureTiming::Reactive => (0.0, 2.0 * rules.stroke_tp_s / tempo),
        GestureTiming::Synchronous => {
            let half = (rules.stroke_rise_s + 0.5 * rules.stroke_hold_s) / tempo;
            (half, half)
        }
    };
    for syl in plan.syllables.iter().filter(|s| s.stressed) {
        let start = (syl.vowel_start - before).max(0.0);
        let end = (syl.vowel_start + after).min(plan.seconds);
        let score = ((syl.gain / rules.stress_gain) * plan.manner.arm_amp * plan.style.gesture).min(1.0);
        let word = plan.words.get(syl.word).map(|w| w.text.as_str()).unwrap_or("");
        let _ = writeln!(s, "beat\t{start:.3}\t{end:.3}\t{:.3}\t{score:.3}\t{word}", end - start);
    }
    s
}

/// What [`write_corpus`] wrote.
#[derive(Debug, Clone)]
pub struct SynthReport {
    pub root: PathBuf,
    pub takes: Vec<TakeId>,
    pub files: usize,
    pub bytes: u64,
}

/// Write one take's six files under `dir` (BEAT names).
pub fn write_take(dir: &Path, take: &SynthTake, rules: &SynthRules) -> Result<u64, DataError> {
    let name = take.id.to_string();
    let p = |ext: &str| dir.join(format!("{name}.{ext}"));
    let fmt = |path: PathBuf, e: Box<dyn std::error::Error + Send + Sync>| DataError::Encode { path, source: e };
    let bvh = take.body.to_bvh_string();
    let json = unigesture_face::beat_json_string(&take.face).map_err(|e| fmt(p("json"), e.into()))?;
    let wav = unigesture_audio::encode_wav(&take.audio, 16).map_err(|e| fmt(p("wav"), e.into()))?;
    let texts = [
        ("bvh", bvh.into_bytes()),
        ("json", json.into_bytes()),
        ("wav", wav),
        ("TextGrid", take.alignment.as_ref().map_or_else(|| textgrid(&take.plan), TextGrid::to_long_string).into_bytes()),
        ("csv", emotion_csv(&take.plan).into_bytes()),
        ("txt", semantic_txt(&take.plan, rules).into_bytes()),
    ];
    let mut bytes = 0;
    for (ext, data) in &texts {
        unigesture_io::write_atomic(&p(ext), data)?;
        bytes += data.len() as u64;
    }
    Ok(bytes)
}

/// Write a whole corpus (module doc). Takes are rendered one at a time.
pub fn write_corpus(out: &Path, cfg: &SynthConfig, rules: &SynthRules) -> Result<SynthReport, DataError> {
    if cfg.speakers == 0 || cfg.speakers > SPEAKERS.len() {
        return Err(DataError::Invalid(format!("--speakers {} must be 1..=30 (BEAT's English speakers)", cfg.speakers)));
    }
    if cfg.takes == 0 {
        return Err(DataError::Invalid("--takes must be at least 1".into()));
    }
    if !(cfg.seconds >= 2.0 && cfg.seconds <= 3600.0) {
        return Err(DataError::Invalid(format!("--seconds {} must be in 2..=3600", cfg.seconds)));
    }
    let ids = take_ids(cfg.speakers, cfg.takes);
    let mut bytes = 0;
    for id in &ids {
        let take = synth_take(rules, id, cfg.seconds, cfg.seed);
        bytes += write_take(&out.join(id.speaker.to_string()), &take, rules)?;
    }
    Ok(SynthReport { root: out.to_path_buf(), files: ids.len() * 6, takes: ids, bytes })
}

#[cfg(test)]
mod tests;
