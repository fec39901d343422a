//! A corpus in BEAT's layout from speech with phone tiers (`unigesture synth --speech SRC`):
//! recorded or synthesised voices (scripts/speech_corpus.sh) with their aligner's TextGrids,
//! given face and body targets by rule.
//!
//! Input: `SRC/{speaker id}/{name}.wav` with `SRC/{speaker id}/{name}.TextGrid` (a `phones`
//! tier in ARPAbet; `words` used when present), speaker ids 1..=30 (BEAT's English speakers,
//! whose style slots the networks learn). Each speaker's recordings, sorted by name, become its
//! takes `{spk}_{name}_0_{id}_{id}` on neutral speech ids, a tenth in BEAT's test split, a tenth
//! in its val split ([`speech_id`]: ids the formant corpus never uses, so both can be trained on
//! together), so no take is named with an emotion its voice
//! does not act; folded onto fewer speaker slots ([`write_speech_corpus`]'s `fold`), the voices
//! share them. A recording whose TextGrid is missing, unreadable or holds a label that is not
//! ARPAbet is skipped and reported, never guessed.
//!
//! Per take: the audio (16 kHz mono), the TextGrid as given, the face from the phones
//! ([`super::visemes`]) and the body from the prosody ([`plan_from_phones`]: a syllable per vowel,
//! its loudness from the audio, pitch accents on the loudest vowels of each phrase, phrases
//! between pauses of 150 ms or more, rendered by the corpus's body rules, [`super::motion`]),
//! the emotion `.csv` (neutral) and the semantic `.txt` of its strokes.

use std::path::{Path, PathBuf};

use super::motion::render_body;
use super::plan::{Consonant, EmotionStyle, Phrase, Plan, Syllable, Voice, Vowel, Word};
use super::rng::Rng;
use super::visemes::{face_from_phones, vowel_loudness};
use super::{speaker_manner, write_take, SynthRules, SynthTake};
use crate::beat::{fnv1a64, Emotion, TakeId, SPEAKERS};
use crate::textgrid::{phone_label, read_textgrid, Interval, TextGrid};
use crate::DataError;

/// A pause at least this long ends a phrase.
const PHRASE_PAUSE_S: f64 = 0.15;

/// The label the body reads: [`phone_label`], "" for a pause.
fn label_of(text: &str) -> String {
    phone_label(text).unwrap_or_default()
}

fn nearest_vowel(label: &str) -> Vowel {
    match label {
        "AA" | "AE" | "AH" | "AW" | "AY" => Vowel::A,
        "EH" | "EY" | "ER" => Vowel::E,
        "IH" | "IY" => Vowel::I,
        "AO" | "OW" | "OY" => Vowel::O,
        _ => Vowel::U,
    }
}

fn nearest_consonant(label: &str) -> Consonant {
    match label {
        "P" | "B" => Consonant::P,
        "M" => Consonant::M,
        "T" | "D" | "TH" | "DH" | "L" | "R" => Consonant::T,
        "K" | "G" | "NG" | "HH" | "W" | "Y" => Consonant::K,
        "S" | "Z" => Consonant::S,
        "SH" | "ZH" | "CH" | "JH" => Consonant::Sh,
        "F" | "V" => Consonant::F,
        "N" => Consonant::N,
        _ => Consonant::None,
    }
}

/// The plan the body rules read, from a phone tier and its audio (module doc).
pub fn plan_from_phones(
    phones: &[Interval],
    words: Option<&[Interval]>,
    wav: &unigesture_audio::Waveform,
    speaker: u32,
    rules: &SynthRules,
) -> Plan {
    let seconds = wav.duration_s();
    let loud = vowel_loudness(phones, wav);
    let labels: Vec<String> = phones.iter().map(|p| label_of(&p.text)).collect();
    let rules_gain = rules.stress_gain;
    // phrases: between pauses of PHRASE_PAUSE_S
    let mut phrases: Vec<Phrase> = Vec::new();
    let mut open: Option<f64> = None;
    for (p, l) in phones.iter().zip(&labels) {
        if l.is_empty() {
            if p.xmax - p.xmin >= PHRASE_PAUSE_S {
                if let Some(s) = open.take() {
                    phrases.push(Phrase { start: s, end: p.xmin });
                }
            }
        } else if open.is_none() {
            open = Some(p.xmin);
        }
    }
    if let Some(s) = open {
        phrases.push(Phrase { start: s, end: phones.last().map_or(seconds, |p| p.xmax) });
    }
    let phrase_of = |t: f64| phrases.iter().position(|ph| t < ph.end).unwrap_or(phrases.len().saturating_sub(1));
    let word_list: Vec<Word> = match words {
        Some(w) => w
            .iter()
            .filter(|w| !w.text.trim().is_empty())
            .map(|w| Word { text: w.text.trim().to_string(), start: w.xmin, end: w.xmax })
            .collect(),
        None => phrases.iter().map(|p| Word { text: String::new(), start: p.start, end: p.end }).collect(),
    };
    let word_of = |t: f64| word_list.iter().position(|w| t < w.end).unwrap_or(word_list.len().saturating_sub(1));
    // pitch accents: the loudest vowel of each phrase and those within 3 dB of it
    let mut top = vec![0.0f64; phrases.len().max(1)];
    for (k, p) in phones.iter().enumerate() {
        if let Some(l) = loud[k] {
            let ph = phrase_of(p.xmin);
            top[ph] = top[ph].max(l);
        }
    }
    let mut syllables = Vec::new();
    let mut onset: Option<(f64, Consonant)> = None;
    for (k, p) in phones.iter().enumerate() {
        let l = &labels[k];
        match loud[k] {
            Some(level) => {
                let ph = phrase_of(p.xmin);
                let stressed = level >= 0.708 * top[ph];
                let (on, consonant) = onset.take().unwrap_or((p.xmin, Consonant::None));
                let gain = level as f32 * if stressed { rules_gain } else { 1.0 };
                syllables.push(Syllable {
                    consonant,
                    vowel: nearest_vowel(l),
                    onset: on,
                    vowel_start: p.xmin,
                    vowel_end: p.xmax,
                    stressed,
                    gain,
                    f0: [0.0; 2],
                    phrase: ph,
                    word: word_of(p.xmin),
                });
            }
            None if l.is_empty() => onset = None,
            None => {
                onset.get_or_insert((p.xmin, nearest_consonant(l)));
            }
        }
    }
    let voice = Voice { f0: 0.0, f0_range: 0.0, formant_scale: 1.0, tempo: 1.0 };
    Plan {
        seconds,
        emotion: Emotion::Neutral,
        voice,
        manner: speaker_manner(speaker),
        style: EmotionStyle::of(Emotion::Neutral),
        syllables,
        words: word_list,
        phrases,
    }
}

/// The speech id of a speaker's k-th take (module doc): the first of every ten in BEAT's test
/// split (ids 2..=8), the sixth in its val split (58..=64), while those last; the rest train ids
/// from 119 on (past the emotion blocks: neutral). None of them is an id the formant corpus's
/// takes use up to 73 takes a speaker ([`super::take_ids`]; beyond, it takes 119 on too), so the
/// two corpora can share speaker folders.
fn speech_id(k: usize) -> u32 {
    const HELD_BLOCKS: usize = 7;
    let (block, r) = (k / 10, k % 10);
    if block < HELD_BLOCKS && r == 0 {
        return 2 + block as u32;
    }
    if block < HELD_BLOCKS && r == 5 {
        return 58 + block as u32;
    }
    // the takes before k that went to test or val
    let held = 2 * block.min(HELD_BLOCKS) + if block < HELD_BLOCKS { usize::from(r > 0) + usize::from(r > 5) } else { 0 };
    119 + (k - held) as u32
}

/// What [`write_speech_corpus`] did.
#[derive(Debug, Clone, Default)]
pub struct SpeechCorpusReport {
    pub takes: Vec<TakeId>,
    pub seconds: f64,
    /// Recordings left out, each with why.
    pub skipped: Vec<(PathBuf, String)>,
}

/// One recording as a take (module doc).
pub fn speech_take(
    id: &TakeId,
    wav_path: &Path,
    grid: &TextGrid,
    grid_path: &Path,
    rules: &SynthRules,
    seed: u64,
) -> Result<SynthTake, DataError> {
    let (wav, _) = unigesture_audio::load_speech(wav_path)?;
    let phones = grid.phones(grid_path).map_err(|e| DataError::Format { path: grid_path.to_path_buf(), message: e.to_string() })?;
    let words = grid.tier("words").and_then(|t| t.as_intervals());
    let take_seed = seed.wrapping_add(fnv1a64(id.to_string().as_bytes()));
    let frames = (wav.duration_s() * rules.face_fps).round() as usize;
    let face = face_from_phones(phones, &wav, rules.face_fps, frames, take_seed)
        .map_err(|e| DataError::Format { path: grid_path.to_path_buf(), message: e.to_string() })?;
    let plan = plan_from_phones(phones, words, &wav, id.speaker, rules);
    let body = render_body(&plan, rules, &mut Rng::new(take_seed, 4));
    Ok(SynthTake { id: id.clone(), emotion: Emotion::Neutral, plan, audio: wav, body, face, alignment: Some(grid.clone()) })
}

/// Every recording of `src` as a take under `out` (module doc). With `fold = Some(n)` the
/// voices share `n` speaker slots: SRC speaker k's recordings go to speaker `(k − 1) mod n + 1`,
/// each slot's takes in the order (recording name, SRC speaker), so that every voice of a slot
/// reads its first recording before any reads its second (the first takes are BEAT's test and
/// val ids: they then hold several voices). A model with `n` style slots can learn from all the
/// voices, as from a corpus whose every take is in a new voice.
pub fn write_speech_corpus(
    src: &Path,
    out: &Path,
    rules: &SynthRules,
    seed: u64,
    fold: Option<u32>,
) -> Result<SpeechCorpusReport, DataError> {
    let list = |dir: &Path| -> Result<Vec<PathBuf>, DataError> {
        let rd = std::fs::read_dir(dir).map_err(|e| DataError::Io(unigesture_io::IoError::new(dir, e)))?;
        let mut v: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        v.sort();
        Ok(v)
    };
    if fold.is_some_and(|n| n == 0 || n as usize > SPEAKERS.len()) {
        return Err(DataError::Invalid(format!(
            "speaker slots to fold the voices onto: 1..={}, not {}",
            SPEAKERS.len(),
            fold.unwrap_or(0)
        )));
    }
    // (slot, recording name, SRC speaker id, wav)
    let mut recordings: Vec<(u32, String, u32, PathBuf)> = Vec::new();
    for spk_dir in list(src)?.into_iter().filter(|p| p.is_dir()) {
        let name = spk_dir.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        let Some(id) = name.parse::<u32>().ok().filter(|id| SPEAKERS.iter().any(|s| s.id == *id)) else {
            return Err(DataError::Invalid(format!(
                "{}: speaker folders are BEAT's English speaker ids 1..=30, not {name:?}",
                spk_dir.display()
            )));
        };
        let slot = fold.map_or(id, |n| (id - 1) % n + 1);
        for wav in list(&spk_dir)?.into_iter().filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav"))) {
            let stem = wav.file_stem().and_then(|n| n.to_str()).unwrap_or_default().to_string();
            recordings.push((slot, stem, id, wav));
        }
    }
    recordings.sort();
    let mut report = SpeechCorpusReport::default();
    let mut next = vec![0usize; SPEAKERS.len() + 1];
    for (slot, _, _, wav) in recordings {
        let speaker = SPEAKERS.iter().find(|s| s.id == slot).expect("slots are speaker ids");
        let k = &mut next[slot as usize];
        let grid_path = wav.with_extension("TextGrid");
        let grid = match read_textgrid(&grid_path) {
            Ok(g) => g,
            Err(e) => {
                report.skipped.push((wav.clone(), e.to_string()));
                continue;
            }
        };
        let id = TakeId::new(speaker.id, speaker.name, 0, speech_id(*k), speech_id(*k));
        match speech_take(&id, &wav, &grid, &grid_path, rules, seed) {
            Ok(take) => {
                write_take(&out.join(speaker.id.to_string()), &take, rules)?;
                report.seconds += take.audio.duration_s();
                report.takes.push(id);
                *k += 1;
            }
            Err(e @ (DataError::Format { .. } | DataError::Audio(_))) => report.skipped.push((wav.clone(), e.to_string())),
            Err(e) => return Err(e),
        }
    }
    if report.takes.is_empty() {
        return Err(DataError::Invalid(format!(
            "{}: no recording with a usable phone tier (SRC/{{speaker id}}/NAME.wav + NAME.TextGrid)",
            src.display()
        )));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::textgrid::Tier;

    #[test]
    fn a_speech_corpus_is_written_in_beats_layout_and_bad_recordings_are_reported() {
        let tmp = tempfile::tempdir().unwrap();
        let (src, out) = (tmp.path().join("src"), tmp.path().join("out"));
        std::fs::create_dir_all(src.join("2")).unwrap();
        // two recordings of a synthetic take's audio with an ARPAbet phone tier, one without a
        // TextGrid, one with a label that is not a phone
        let take = super::super::synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), 4.0, 3);
        let wav = unigesture_audio::encode_wav(&take.audio, 16).unwrap();
        let grid = crate::textgrid::parse_textgrid(super::super::textgrid(&take.plan).as_bytes(), Path::new("g")).unwrap();
        for n in ["a", "b", "c", "d"] {
            std::fs::write(src.join(format!("2/{n}.wav")), &wav).unwrap();
        }
        std::fs::write(src.join("2/a.TextGrid"), grid.to_long_string()).unwrap();
        std::fs::write(src.join("2/b.TextGrid"), grid.to_long_string()).unwrap();
        let mut bad = grid.clone();
        if let crate::textgrid::TierItems::Intervals(iv) = &mut bad.tiers[1].items {
            iv.iter_mut().find(|i| !i.text.is_empty()).unwrap().text = "XQ".into();
        }
        std::fs::write(src.join("2/d.TextGrid"), bad.to_long_string()).unwrap();
        let r = write_speech_corpus(&src, &out, &SynthRules::synchronous_corpus(), 0, None).unwrap();
        let names: Vec<String> = r.takes.iter().map(|t| t.to_string()).collect();
        assert_eq!(names, ["2_scott_0_2_2", "2_scott_0_119_119"]);
        assert_eq!(r.skipped.len(), 2, "{:?}", r.skipped);
        assert!(r.skipped[0].0.ends_with("c.wav") && r.skipped[1].1.contains("\"XQ\""), "{:?}", r.skipped);
        let idx = crate::index_dir(&out).unwrap();
        assert_eq!(idx.takes.len(), 2);
        let files = &idx.takes[0];
        let t = crate::load_take(files, 30.0).unwrap();
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
        assert_eq!((t.frames(), t.face.frames), (120, 120));
        // the TextGrid is the recording's, the face moves its mouth and eyes
        let back = read_textgrid(files.textgrid.as_ref().unwrap()).unwrap();
        assert_eq!(back.tiers.len(), grid.tiers.len());
        assert_eq!(back.tiers.iter().map(|t: &Tier| t.name.as_str()).collect::<Vec<_>>(), ["words", "phones"]);
        let jaw = t.face.index_of("jawOpen").unwrap();
        let jaws: Vec<f32> = (0..t.face.frames).map(|f| t.face.frame(f)[jaw]).collect();
        assert!(jaws.iter().cloned().fold(0.0, f32::max) > 0.3);
        // folded onto two slots: SRC speakers 2 and 4 share slot 2, first recordings first
        let (src2, out2) = (tmp.path().join("src2"), tmp.path().join("out2"));
        for (spk, n) in [(2, "a"), (4, "a"), (2, "b")] {
            std::fs::create_dir_all(src2.join(format!("{spk}"))).unwrap();
            std::fs::write(src2.join(format!("{spk}/{n}.wav")), &wav).unwrap();
            std::fs::write(src2.join(format!("{spk}/{n}.TextGrid")), grid.to_long_string()).unwrap();
        }
        let r = write_speech_corpus(&src2, &out2, &SynthRules::default(), 0, Some(2)).unwrap();
        let names: Vec<String> = r.takes.iter().map(|t| t.to_string()).collect();
        assert_eq!(names, ["2_scott_0_2_2", "2_scott_0_119_119", "2_scott_0_120_120"]);
        assert!(write_speech_corpus(&src2, &out2, &SynthRules::default(), 0, Some(0)).is_err());
        // a tenth of the takes in test, a tenth in val, no id twice, none of the formant corpus's
        let ids: Vec<u32> = (0..100).map(speech_id).collect();
        let split = |id: u32| TakeId::new(2, "scott", 0, id, id).beat_split();
        assert_eq!(ids[..12], [2, 119, 120, 121, 122, 58, 123, 124, 125, 126, 3, 127]);
        assert_eq!(ids.iter().filter(|&&i| split(i) == crate::Split::Test).count(), 7);
        assert_eq!(ids.iter().filter(|&&i| split(i) == crate::Split::Val).count(), 7);
        assert_eq!(ids.iter().collect::<std::collections::BTreeSet<_>>().len(), 100);
        let formant: Vec<u32> = super::super::take_ids(1, 73).iter().filter(|t| t.take_type == 0).map(|t| t.start).collect();
        assert!(ids.iter().all(|i| !formant.contains(i)));
        // speaker folders must be BEAT ids
        std::fs::create_dir_all(src.join("x")).unwrap();
        assert!(write_speech_corpus(&src, &out, &SynthRules::default(), 0, None).unwrap_err().to_string().contains("\"x\""));
    }
}
