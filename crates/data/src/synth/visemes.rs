//! A face from a phone tier: the face targets of a speech corpus whose audio is real or neural
//! speech with phone timings (`unigesture synth --speech`, [`super::speech`]).
//!
//! # Mouth: targets and dominance (coarticulation)
//! Every ARPAbet phone has a target over the mouth's ARKit channels ([`target`]) and a
//! dominance per channel group (jaw; lip closure: mouthClose, mouthPress, mouthRoll*; rounding:
//! mouthPucker, mouthFunnel; spreading and the rest). The face at time t is, per channel, the
//! dominance-weighted mean of the targets of the phones around t (Cohen & Massaro 1993,
//! "Modeling coarticulation in synthetic visual speech"): a phone's dominance is its strength
//! inside its own interval and decays as `exp(−d / τ)` with the distance d outside it, τ = 70 ms
//! after a vowel or pause and 90 ms before it (anticipation is longer than carry-over), 35 and
//! 45 ms for a consonant, 70 and 120 ms for every phone's rounding (lip rounding starts over the consonants before a rounded vowel: Benguerel &
//! Cowan 1974, Phonetica 30). Pauses are phones of the rest pose with their own dominance, so the
//! mouth closes in silences and not inside words.
//! - Strengths: vowels 1; p b m 6 on the closure group and 2 on the jaw (the lips must meet: a
//!   bilabial is never coarticulated away), f v 4 on the closure group (lower lip to the upper teeth);
//!   w r sh zh ch jh 1.5 on rounding; t d n l s z th dh k g ng hh y 0.3–0.6 (their lips and jaw
//!   take the neighbouring vowels' shape: the rounded /k/ of "coo").
//! - Targets, from the visemes of the ARKit reference shapes: p b m seal the lips (mouthClose is
//!   blended as the share of the jaw's opening the lips close, 1 for p b m and ½ for f v, and
//!   set to that share × jawOpen: the aperture jawOpen − mouthClose closes whatever the jaw's
//!   coarticulation does) and press or roll them (p most
//!   pressed, m most rolled); f v roll the lower lip in under the raised upper lip; th dh open the
//!   jaw a little; s z nearly close the teeth with spread lips; sh zh ch jh protrude the lips
//!   (funnel); w and the rounded vowels (uw uh ow ao oy) pucker and funnel; iy ih ey eh ae spread
//!   and smile slightly; the open vowels (aa ae ah ao aw ay) open the jaw most. Diphthongs (aw ay
//!   ey ow oy) move from their first to their second vowel's target over their interval.
//! - Jaw opening scales with the vowel's loudness, 0.7 + 0.6 × its RMS over the loudest vowel's
//!   (louder speech opens wider); a 25 ms one-pole smooths the result in both directions.
//!
//! # The face beyond the mouth
//! - Eyes: blinks and gaze from [`unigesture_face::eyes`] (the process generation samples; here
//!   on the take's seed), so the corpus's eyes move as generation's do.
//! - Brows: browInnerUp and browOuterUp* rise on pitch accents (the loudest vowel of each
//!   phrase, and the vowels within 3 dB of it: 0.25 × loudness, rising over 120 ms, decaying
//!   over 350 ms): brow raises mark prosodic prominence (Cavé et al. 1996, ICSLP; Krahmer &
//!   Swerts 2007, J. Mem. Lang. 57).
//! - Affect: a per-take smile (mouthSmile* 0.02–0.25, cheekSquint* half of it, mouthDimple* a
//!   quarter) drifting slowly (σ 0.05, 3 s), so that smiles vary between and within takes.
//! - Small movements a capture records: mouthShrugLower and mouthShrugUpper with the lip press
//!   (the chin rises when the lips press), jawForward on sibilants, cheekPuff on the release of
//!   p and b, mouthLeft/mouthRight an asymmetry of the take (±0.05), and low-passed noise
//!   (σ 0.01, 250 ms) on every channel, weights clamped to [0, 1].

use super::rng::Rng;
use crate::textgrid::{phone_label, Interval, ARPABET_VOWELS};
use unigesture_audio::Waveform;
use unigesture_face::eyes::{eyes_for_audio, EyeChannels};
use unigesture_face::{FaceAnim, ARKIT_51};

/// Channel groups with a dominance of their own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Group {
    Jaw,
    Closure,
    Rounding,
    Other,
}

fn group(channel: &str) -> Group {
    match channel {
        "jawOpen" | "mouthLowerDownLeft" | "mouthLowerDownRight" | "mouthUpperUpLeft" | "mouthUpperUpRight" | "jawForward" => Group::Jaw,
        "mouthClose" | "mouthPressLeft" | "mouthPressRight" | "mouthRollLower" | "mouthRollUpper" | "mouthShrugLower"
        | "mouthShrugUpper" => Group::Closure,
        "mouthPucker" | "mouthFunnel" => Group::Rounding,
        _ => Group::Other,
    }
}

/// The mouth channels the phones drive (the rest of the face is set elsewhere).
const MOUTH: [&str; 20] = [
    "jawOpen",
    "jawForward",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthDimpleLeft",
];

/// (channel, weight) of a phone's target; channels not named are 0. `None` for an unknown
/// label. Left and right are set alike (a `*` suffix: both sides).
pub fn target(phone: &str) -> Option<Vec<(&'static str, f32)>> {
    let t: &[(&'static str, f32)] = match phone {
        "" => &[("jawOpen", 0.02)],
        "AA" => &[("jawOpen", 0.55), ("mouthLowerDown*", 0.25), ("mouthUpperUp*", 0.05), ("mouthStretch*", 0.08)],
        "AE" => &[("jawOpen", 0.45), ("mouthStretch*", 0.3), ("mouthLowerDown*", 0.2), ("mouthUpperUp*", 0.1), ("mouthSmile*", 0.08)],
        "AH" => &[("jawOpen", 0.38), ("mouthLowerDown*", 0.15)],
        "AO" => &[("jawOpen", 0.45), ("mouthFunnel", 0.35), ("mouthPucker", 0.15), ("mouthLowerDown*", 0.1)],
        "EH" => &[("jawOpen", 0.32), ("mouthStretch*", 0.3), ("mouthLowerDown*", 0.15), ("mouthSmile*", 0.05)],
        "ER" => &[("jawOpen", 0.2), ("mouthFunnel", 0.3), ("mouthPucker", 0.25)],
        "IH" => &[("jawOpen", 0.2), ("mouthStretch*", 0.35), ("mouthSmile*", 0.1)],
        "IY" => &[("jawOpen", 0.12), ("mouthStretch*", 0.5), ("mouthSmile*", 0.18), ("mouthDimple*", 0.1)],
        "UH" => &[("jawOpen", 0.2), ("mouthFunnel", 0.3), ("mouthPucker", 0.35)],
        "UW" => &[("jawOpen", 0.12), ("mouthPucker", 0.7), ("mouthFunnel", 0.4)],
        "P" => &[
            ("jawOpen", 0.06),
            ("mouthClose", 0.06),
            ("mouthPress*", 0.5),
            ("mouthRollLower", 0.15),
            ("mouthRollUpper", 0.1),
            ("mouthShrugLower", 0.25),
        ],
        "B" => &[
            ("jawOpen", 0.06),
            ("mouthClose", 0.06),
            ("mouthPress*", 0.35),
            ("mouthRollLower", 0.15),
            ("mouthRollUpper", 0.1),
            ("mouthShrugLower", 0.15),
        ],
        "M" => &[
            ("jawOpen", 0.05),
            ("mouthClose", 0.05),
            ("mouthPress*", 0.25),
            ("mouthRollLower", 0.25),
            ("mouthRollUpper", 0.2),
            ("mouthShrugUpper", 0.1),
        ],
        "F" | "V" => &[("jawOpen", 0.1), ("mouthRollLower", 0.55), ("mouthUpperUp*", 0.25), ("mouthShrugUpper", 0.1)],
        "TH" | "DH" => &[("jawOpen", 0.15), ("mouthLowerDown*", 0.1)],
        "T" | "D" | "N" | "L" => &[("jawOpen", 0.15), ("mouthStretch*", 0.1)],
        "S" | "Z" => &[
            ("jawOpen", 0.07),
            ("jawForward", 0.15),
            ("mouthStretch*", 0.3),
            ("mouthSmile*", 0.08),
            ("mouthUpperUp*", 0.1),
            ("mouthLowerDown*", 0.1),
        ],
        "SH" | "ZH" | "CH" | "JH" => &[
            ("jawOpen", 0.12),
            ("jawForward", 0.2),
            ("mouthFunnel", 0.45),
            ("mouthPucker", 0.3),
            ("mouthUpperUp*", 0.15),
            ("mouthLowerDown*", 0.15),
        ],
        "K" | "G" | "NG" => &[("jawOpen", 0.2)],
        "HH" => &[("jawOpen", 0.25)],
        "W" => &[("jawOpen", 0.08), ("mouthPucker", 0.8), ("mouthFunnel", 0.4)],
        "R" => &[("jawOpen", 0.12), ("mouthPucker", 0.35), ("mouthFunnel", 0.25)],
        "Y" => &[("jawOpen", 0.1), ("mouthStretch*", 0.4), ("mouthSmile*", 0.15)],
        _ => return None,
    };
    Some(
        t.iter()
            .flat_map(|&(c, w)| match c.strip_suffix('*') {
                Some(base) => vec![(side(base, "Left"), w), (side(base, "Right"), w)],
                None => vec![(c, w)],
            })
            .collect(),
    )
}

fn side(base: &str, s: &str) -> &'static str {
    ARKIT_51.iter().find(|n| n.strip_prefix(base) == Some(s)).copied().expect("an ARKit channel with Left/Right")
}

/// A diphthong's two vowels.
fn diphthong(phone: &str) -> Option<(&'static str, &'static str)> {
    match phone {
        "AW" => Some(("AA", "UW")),
        "AY" => Some(("AA", "IY")),
        "EY" => Some(("EH", "IY")),
        "OW" => Some(("AO", "UW")),
        "OY" => Some(("AO", "IY")),
        _ => None,
    }
}

/// Dominance strength of a phone for a channel group (module doc).
fn strength(phone: &str, g: Group) -> f64 {
    match (phone, g) {
        ("", _) => 0.8,
        ("P" | "B" | "M", Group::Closure) => 6.0,
        ("P" | "B" | "M", Group::Jaw) => 2.0,
        ("P" | "B" | "M", _) => 0.6,
        ("F" | "V", Group::Closure) => 4.0,
        ("F" | "V", _) => 0.6,
        ("W" | "R" | "SH" | "ZH" | "CH" | "JH", Group::Rounding) => 1.5,
        ("W" | "R" | "SH" | "ZH" | "CH" | "JH", _) => 0.6,
        ("S" | "Z" | "TH" | "DH", _) => 0.5,
        ("T" | "D" | "N" | "L" | "K" | "G" | "NG" | "HH" | "Y", _) => 0.3,
        _ => 1.0,
    }
}

/// Decay time of a phone's dominance outside its interval, after it and before it (module doc):
/// consonants let go faster than vowels, rounding is anticipated longest.
fn decay(phone: &str, g: Group) -> (f64, f64) {
    let vowel = ARPABET_VOWELS.contains(&phone) || phone.is_empty();
    match (vowel, g) {
        (_, Group::Rounding) => (0.07, 0.12),
        (true, _) => (0.07, 0.09),
        (false, _) => (0.035, 0.045),
    }
}

/// Why a phone tier cannot drive a face.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("phone {index} {label:?} ({start:.3}-{end:.3} s) is not an ARPAbet phone")]
pub struct UnknownPhone {
    pub index: usize,
    pub label: String,
    pub start: f64,
    pub end: f64,
}

/// One phone as the face reads it: its label (upper case, no stress digit; "" for a pause),
/// interval and the target of each mouth channel at its start and end (they differ for a
/// diphthong).
struct Seg {
    label: String,
    start: f64,
    end: f64,
    from: Vec<f32>,
    to: Vec<f32>,
}

/// The label the face reads: [`phone_label`], "" for a pause.
fn label_of(text: &str) -> String {
    phone_label(text).unwrap_or_default()
}

fn rms(wav: &Waveform, a: f64, b: f64) -> f64 {
    let sr = wav.sample_rate as f64;
    let (i, j) = (((a * sr) as usize).min(wav.samples.len()), ((b * sr) as usize).min(wav.samples.len()));
    if j <= i {
        return 0.0;
    }
    (wav.samples[i..j].iter().map(|&s| (s as f64).powi(2)).sum::<f64>() / (j - i) as f64).sqrt()
}

/// The vowels' loudness over the take's loudest vowel (1 for the loudest), by phone index.
pub fn vowel_loudness(phones: &[Interval], wav: &Waveform) -> Vec<Option<f64>> {
    let r: Vec<Option<f64>> =
        phones.iter().map(|p| ARPABET_VOWELS.contains(&label_of(&p.text).as_str()).then(|| rms(wav, p.xmin, p.xmax))).collect();
    let max = r.iter().flatten().fold(0.0f64, |m, &v| m.max(v)).max(1e-9);
    r.into_iter().map(|v| v.map(|v| v / max)).collect()
}

/// The face of a take (module doc): `frames` frames at `fps` of the 51 ARKit channels.
pub fn face_from_phones(phones: &[Interval], wav: &Waveform, fps: f64, frames: usize, seed: u64) -> Result<FaceAnim, UnknownPhone> {
    let loud = vowel_loudness(phones, wav);
    let mouth: Vec<usize> = MOUTH.iter().map(|n| ARKIT_51.iter().position(|a| a == n).expect("ARKit")).collect();
    let vec_of = |label: &str, jaw_gain: f32| -> Vec<f32> {
        let mut v = vec![0.0f32; MOUTH.len()];
        for (c, w) in target(label).unwrap_or_default() {
            if let Some(k) = MOUTH.iter().position(|m| *m == c) {
                v[k] = w;
            }
        }
        v[0] *= jaw_gain;
        // mouthClose is blended as the share of the jaw's opening the lips seal, and becomes
        // seal × jawOpen below: the lips meet whatever the jaw does around them
        v[2] = match label {
            "P" | "B" | "M" => 1.0,
            "F" | "V" => 0.5,
            _ => 0.0,
        };
        v
    };
    let mut segs = Vec::with_capacity(phones.len());
    for (index, p) in phones.iter().enumerate() {
        let label = label_of(&p.text);
        let gain = loud[index].map_or(1.0, |l| (0.7 + 0.6 * l) as f32);
        let (from, to) = match diphthong(&label) {
            Some((a, b)) => (vec_of(a, gain), vec_of(b, gain)),
            None if target(&label).is_some() => (vec_of(&label, gain), vec_of(&label, gain)),
            None => return Err(UnknownPhone { index, label, start: p.xmin, end: p.xmax }),
        };
        segs.push(Seg { label, start: p.xmin, end: p.xmax, from, to });
    }
    let groups: Vec<Group> = MOUTH.iter().map(|c| group(c)).collect();

    let mut rng = Rng::new(seed, 11);
    let mut face = FaceAnim::zeros(&ARKIT_51, frames, fps);
    let w = ARKIT_51.len();
    let idx = |n: &str| ARKIT_51.iter().position(|a| *a == n).expect("ARKit");
    let dt = 1.0 / fps;
    let a_smooth = (1.0 - (-dt / 0.025f64).exp()) as f32;
    let mut state = vec![0.0f32; MOUTH.len()];
    // dominance-weighted mouth, forward-smoothed, then smoothed backward below
    let mut lo = 0usize;
    for f in 0..frames {
        let t = f as f64 * dt;
        while lo < segs.len() && segs[lo].end < t - 0.6 {
            lo += 1;
        }
        let mut num = vec![0.0f64; MOUTH.len()];
        let mut den = vec![0.0f64; MOUTH.len()];
        for s in segs[lo..].iter().take_while(|s| s.start <= t + 0.6) {
            let u = if s.end > s.start { ((t - s.start) / (s.end - s.start)).clamp(0.0, 1.0) as f32 } else { 0.5 };
            for k in 0..MOUTH.len() {
                let (after, before) = decay(&s.label, groups[k]);
                let tau = if t > s.end { after } else { before };
                let d = if t < s.start { s.start - t } else { (t - s.end).max(0.0) };
                let dom = strength(&s.label, groups[k]) * (-d / tau).exp();
                num[k] += dom * (s.from[k] + u * (s.to[k] - s.from[k])) as f64;
                den[k] += dom;
            }
        }
        let row = &mut face.weights[f * w..(f + 1) * w];
        for k in 0..MOUTH.len() {
            let target = if den[k] > 0.0 {
                (num[k] / den[k]) as f32
            } else if k == 0 {
                0.02
            } else {
                0.0
            };
            state[k] += a_smooth * (target - state[k]);
            row[mouth[k]] = state[k];
        }
    }
    // backward pass of the same one-pole: zero phase overall
    for &c in &mouth {
        let mut s = face.weights[(frames.saturating_sub(1)) * w + c];
        for f in (0..frames).rev() {
            let v = &mut face.weights[f * w + c];
            s += a_smooth * (*v - s);
            *v = s;
        }
    }
    let (jaw_at, close_at) = (mouth[0], mouth[2]);
    for f in 0..frames {
        let row = &mut face.weights[f * w..(f + 1) * w];
        row[close_at] = row[close_at].clamp(0.0, 1.0) * row[jaw_at];
    }
    // mirror the one-sided channels of the table
    for (l, r) in [("mouthDimpleLeft", "mouthDimpleRight")] {
        let (l, r) = (idx(l), idx(r));
        for f in 0..frames {
            face.weights[f * w + r] = face.weights[f * w + l];
        }
    }

    // brows on pitch accents: the loudest vowel of each phrase and those within 3 dB of it
    let mut accents: Vec<(f64, f64)> = Vec::new();
    let mut phrase: Vec<usize> = Vec::new();
    let flush = |phrase: &mut Vec<usize>, accents: &mut Vec<(f64, f64)>| {
        let top = phrase.iter().filter_map(|&k| loud[k]).fold(0.0f64, f64::max);
        for &k in phrase.iter() {
            if let Some(l) = loud[k] {
                if l >= top * 0.708 {
                    accents.push((phones[k].xmin, l));
                }
            }
        }
        phrase.clear();
    };
    for (k, s) in segs.iter().enumerate() {
        if s.label.is_empty() && s.end - s.start >= 0.15 {
            flush(&mut phrase, &mut accents);
        } else if loud[k].is_some() {
            phrase.push(k);
        }
    }
    flush(&mut phrase, &mut accents);
    let [inner, outer_l, outer_r] = ["browInnerUp", "browOuterUpLeft", "browOuterUpRight"].map(idx);
    for f in 0..frames {
        let t = f as f64 * dt;
        let b: f64 = accents
            .iter()
            .map(|&(t0, l)| {
                let x = t - t0 + 0.12;
                if x < 0.0 {
                    0.0
                } else if x < 0.12 {
                    0.25 * l * (x / 0.12)
                } else {
                    0.25 * l * (-(x - 0.12) / 0.35).exp()
                }
            })
            .sum();
        let row = &mut face.weights[f * w..(f + 1) * w];
        row[inner] += b.min(0.6) as f32;
        row[outer_l] += (0.8 * b).min(0.5) as f32;
        row[outer_r] += (0.8 * b).min(0.5) as f32;
    }

    // affect, asymmetry, puffs, noise
    let smile0 = rng.range(0.02, 0.25);
    let asym = rng.range(-0.05, 0.05) as f32;
    let a_drift = (1.0 - (-dt / 3.0f64).exp()) as f32;
    let a_noise = (1.0 - (-dt / 0.25f64).exp()) as f32;
    let mut drift = 0.0f32;
    let mut noise = vec![0.0f32; w];
    let [sm_l, sm_r, ch_l, ch_r, dim_l, dim_r, ml, mr, puff] = [
        "mouthSmileLeft",
        "mouthSmileRight",
        "cheekSquintLeft",
        "cheekSquintRight",
        "mouthDimpleLeft",
        "mouthDimpleRight",
        "mouthLeft",
        "mouthRight",
        "cheekPuff",
    ]
    .map(idx);
    let releases: Vec<f64> = segs.iter().filter(|s| s.label == "P" || s.label == "B").map(|s| s.end).collect();
    for f in 0..frames {
        let t = f as f64 * dt;
        drift += a_drift * (0.05 * (2.0 / a_drift).sqrt() * rng.normal() as f32 - drift);
        let smile = (smile0 as f32 + drift).max(0.0);
        let row = &mut face.weights[f * w..(f + 1) * w];
        row[sm_l] += smile;
        row[sm_r] += smile;
        row[ch_l] += 0.5 * smile;
        row[ch_r] += 0.5 * smile;
        row[dim_l] += 0.25 * smile;
        row[dim_r] += 0.25 * smile;
        if asym > 0.0 {
            row[ml] += asym;
        } else {
            row[mr] -= asym;
        }
        row[puff] += releases.iter().map(|&r| if (0.0..0.08).contains(&(t - r)) { 0.12 } else { 0.0 }).fold(0.0, f32::max);
        for (k, n) in noise.iter_mut().enumerate() {
            *n += a_noise * (rng.normal() as f32 * 0.01 * (2.0 / a_noise).sqrt() - *n);
            row[k] += *n;
        }
    }

    // eyes as generation samples them
    let eyes = eyes_for_audio(seed, fps, &wav.samples, wav.sample_rate, frames);
    let channels = EyeChannels::new(&face.names);
    for (f, e) in eyes.iter().enumerate() {
        channels.apply(e, &mut face.weights[f * w..(f + 1) * w]);
    }
    for v in face.weights.iter_mut() {
        *v = v.clamp(0.0, 1.0);
    }
    Ok(face)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(a: f64, b: f64, t: &str) -> Interval {
        Interval { xmin: a, xmax: b, text: t.into() }
    }

    /// "pa ... mi wu" at 60 fps over a tone.
    fn take() -> (Vec<Interval>, Waveform, usize) {
        let phones = vec![
            iv(0.0, 0.3, ""),
            iv(0.3, 0.38, "P"),
            iv(0.38, 0.6, "AA1"),
            iv(0.6, 1.2, "sil"),
            iv(1.2, 1.3, "M"),
            iv(1.3, 1.5, "IY1"),
            iv(1.5, 1.58, "W"),
            iv(1.58, 1.8, "UW0"),
            iv(1.8, 2.4, ""),
        ];
        let wav = Waveform::new((0..38_400).map(|i| 0.2 * (i as f32 * 0.07).sin()).collect(), 16_000);
        (phones, wav, 144)
    }

    #[test]
    fn lips_seal_on_bilabials_open_on_open_vowels_round_on_rounded_ones() {
        let (phones, wav, n) = take();
        let f = face_from_phones(&phones, &wav, 60.0, n, 1).unwrap();
        let ch = |name: &str, t: f64| f.frame((t * 60.0) as usize)[f.index_of(name).unwrap()];
        let aperture = |t: f64| ch("jawOpen", t) - ch("mouthClose", t);
        assert!(aperture(0.34) < 0.25 * aperture(0.5), "p {} vs aa {}", aperture(0.34), aperture(0.5));
        assert!(aperture(1.25) < 0.25 * aperture(1.4).max(aperture(1.7)), "m {} vs iy {}", aperture(1.25), aperture(1.4));
        assert!(ch("mouthPressLeft", 0.34) > 0.2 && ch("mouthRollLower", 1.25) > 0.1);
        assert!(ch("jawOpen", 0.5) > 2.0 * ch("jawOpen", 1.4), "aa opens more than iy");
        assert!(ch("mouthPucker", 1.7) > ch("mouthPucker", 1.33) + 0.3, "uw rounds, iy does not");
        // anticipatory rounding: /w/ already rounds before the /uw/ starts
        assert!(ch("mouthPucker", 1.53) > 0.3);
        // the mouth rests in the pause
        assert!(ch("jawOpen", 0.9) < 0.1, "{}", ch("jawOpen", 0.9));
        // blinks happen (seeded), weights in range, deterministic
        assert!(f.weights.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(f, face_from_phones(&phones, &wav, 60.0, n, 1).unwrap());
        assert_ne!(f, face_from_phones(&phones, &wav, 60.0, n, 2).unwrap());
    }

    #[test]
    fn every_arpabet_phone_has_a_target_and_unknown_ones_are_named() {
        for p in [
            "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH", "IH", "IY", "JH", "K", "L", "M",
            "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH", "UH", "UW", "V", "W", "Y", "Z", "ZH",
        ] {
            assert!(target(p).is_some() || diphthong(p).is_some(), "{p}");
        }
        let (mut phones, wav, n) = take();
        phones[2].text = "QX".into();
        let e = face_from_phones(&phones, &wav, 60.0, n, 1).unwrap_err();
        assert_eq!((e.index, e.label.as_str()), (2, "QX"));
    }
}
