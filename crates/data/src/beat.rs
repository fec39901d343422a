//! BEAT v0.2.1 naming facts (SPEC §2) and the two deterministic splits.
//!
//! Take name: `{spk}_{name}_{type}_{start}_{end}`, e.g. `2_scott_0_1_1` = speaker 2
//! (scott), type 0 (speech), speech ids 1..=1. Type 0 = speech, 1 = conversation,
//! 2-7 = recordings in other languages (kept as [`TakeType::OtherLanguage`]).
//!
//! Emotion from the speech id (`start`) of speech takes: 0-64 neutral, 65-72
//! happiness, 73-80 anger, 81-86 sadness, 87-94 contempt, 95-102 surprise,
//! 103-110 fear, 111-118 disgust. Conversations have no emotion id (`None`).
//!
//! # Splits
//! [`SplitScheme::Beat`], BEAT's own split, per speaker by id. Our reading of SPEC §2:
//! - conversation takes (type 1): a take whose id range `start..=end` contains 1 is
//!   test, one containing 12 is val, the rest train;
//! - every other take (speech, other languages) by its `start` id: test = 1..=8 and the
//!   first id of each emotion block (65, 73, 81, 87, 95, 103, 111); val = 57..=64 and
//!   the last id of each emotion block (72, 80, 86, 94, 102, 110, 118); the rest train.
//!   (The neutral block 0-64 contributes its first eight ids to test and its last
//!   eight to val; these are the "0_1..8" and "0_57..64" of the spec.)
//!
//! [`SplitScheme::Paper`], the paper's 8:1:1, which the paper does not define further.
//! Ours: takes are grouped by speaker (so every speaker's style is seen in training);
//! inside a speaker the takes are ordered by `fnv1a64(take name)` (a fixed hash, so
//! the order does not depend on file-system order or platform), and the first
//! `max(1, round(k/10))` go to test, the next `max(1, round(k/10))` to val and the
//! rest to train when the speaker has k >= 3 takes (k < 3: all train). If the whole
//! set has >= 3 takes and test or val is still empty, the train takes with the lowest
//! hash are moved there. Result: deterministic, every split non-empty for >= 3 takes.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// One English BEAT speaker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Speaker {
    pub id: u32,
    pub name: &'static str,
}

/// The 30 English speakers of BEAT v0.2.1 (SPEC §2), by id.
pub const SPEAKERS: [Speaker; 30] = {
    const fn s(id: u32, name: &'static str) -> Speaker {
        Speaker { id, name }
    }
    [
        s(1, "wayne"),
        s(2, "scott"),
        s(3, "solomon"),
        s(4, "lawrence"),
        s(5, "stewart"),
        s(6, "carla"),
        s(7, "sophie"),
        s(8, "catherine"),
        s(9, "miranda"),
        s(10, "kieks"),
        s(11, "nidal"),
        s(12, "zhao"),
        s(13, "lu"),
        s(14, "zhang"),
        s(15, "carlos"),
        s(16, "jorge"),
        s(17, "itoi"),
        s(18, "daiki"),
        s(19, "jaime"),
        s(20, "li"),
        s(21, "ayana"),
        s(22, "luqi"),
        s(23, "hailing"),
        s(24, "kexin"),
        s(25, "goto"),
        s(26, "reamey"),
        s(27, "yingqing"),
        s(28, "tiffnay"),
        s(29, "hanieh"),
        s(30, "katya"),
    ]
};

/// The speaker with this id, if it is one of the 30 English speakers.
pub fn speaker(id: u32) -> Option<Speaker> {
    SPEAKERS.iter().copied().find(|s| s.id == id)
}

/// What kind of recording a take is (the `type` field of its name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum TakeType {
    Speech,
    Conversation,
    /// Types 2-7: recordings in another language.
    OtherLanguage(u32),
}

impl TakeType {
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Speech),
            1 => Some(Self::Conversation),
            2..=7 => Some(Self::OtherLanguage(code)),
            _ => None,
        }
    }
}

/// Language of a take: English for types 0 and 1; BEAT's type code otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Language {
    English,
    Other(u32),
}

/// The eight emotions of BEAT's speech takes, in BEAT's order (index = class id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Emotion {
    Neutral,
    Happiness,
    Anger,
    Sadness,
    Contempt,
    Surprise,
    Fear,
    Disgust,
}

/// Speech-id blocks `(first, last, emotion)` (SPEC §2).
pub const EMOTION_BLOCKS: [(u32, u32, Emotion); 8] = [
    (0, 64, Emotion::Neutral),
    (65, 72, Emotion::Happiness),
    (73, 80, Emotion::Anger),
    (81, 86, Emotion::Sadness),
    (87, 94, Emotion::Contempt),
    (95, 102, Emotion::Surprise),
    (103, 110, Emotion::Fear),
    (111, 118, Emotion::Disgust),
];

impl Emotion {
    pub const ALL: [Emotion; 8] = [
        Emotion::Neutral,
        Emotion::Happiness,
        Emotion::Anger,
        Emotion::Sadness,
        Emotion::Contempt,
        Emotion::Surprise,
        Emotion::Fear,
        Emotion::Disgust,
    ];

    /// Emotion of a speech id, `None` above 118.
    pub fn from_speech_id(id: u32) -> Option<Self> {
        EMOTION_BLOCKS.iter().find(|(a, b, _)| (*a..=*b).contains(&id)).map(|b| b.2)
    }

    /// Class index 0..8 in BEAT's order.
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            Emotion::Neutral => "neutral",
            Emotion::Happiness => "happiness",
            Emotion::Anger => "anger",
            Emotion::Sadness => "sadness",
            Emotion::Contempt => "contempt",
            Emotion::Surprise => "surprise",
            Emotion::Fear => "fear",
            Emotion::Disgust => "disgust",
        }
    }

    /// The speech-id block `(first, last)` of this emotion.
    pub fn block(self) -> (u32, u32) {
        let b = EMOTION_BLOCKS[self.index()];
        (b.0, b.1)
    }
}

impl fmt::Display for Emotion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A parsed take name.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct TakeId {
    pub speaker: u32,
    pub name: String,
    pub take_type: u32,
    pub start: u32,
    pub end: u32,
}

/// Why a string is not a BEAT take name ([`TakeId::parse`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TakeNameError {
    #[error("{0} '_'-separated fields, expected 5")]
    Fields(usize),
    #[error("{field} '{text}' is not a number")]
    NotANumber { field: &'static str, text: String },
    #[error("speaker name '{0}' is empty or not alphanumeric")]
    SpeakerName(String),
    #[error("type {0} is not one of 0-7")]
    Type(u32),
    #[error("end id {end} < start id {start}")]
    Order { start: u32, end: u32 },
}

impl TakeId {
    pub fn new(speaker: u32, name: &str, take_type: u32, start: u32, end: u32) -> Self {
        Self { speaker, name: name.to_string(), take_type, start, end }
    }

    /// Parse `{spk}_{name}_{type}_{start}_{end}`; the error says which field is wrong.
    pub fn parse(s: &str) -> Result<Self, TakeNameError> {
        let parts: Vec<&str> = s.split('_').collect();
        if parts.len() != 5 {
            return Err(TakeNameError::Fields(parts.len()));
        }
        let num = |i: usize, field: &'static str| -> Result<u32, TakeNameError> {
            parts[i].parse::<u32>().map_err(|_| TakeNameError::NotANumber { field, text: parts[i].to_string() })
        };
        let speaker = num(0, "speaker id")?;
        let name = parts[1];
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric()) {
            return Err(TakeNameError::SpeakerName(name.to_string()));
        }
        let take_type = num(2, "type")?;
        if TakeType::from_code(take_type).is_none() {
            return Err(TakeNameError::Type(take_type));
        }
        let start = num(3, "start id")?;
        let end = num(4, "end id")?;
        if end < start {
            return Err(TakeNameError::Order { start, end });
        }
        Ok(Self::new(speaker, name, take_type, start, end))
    }

    pub fn kind(&self) -> TakeType {
        TakeType::from_code(self.take_type).expect("validated by parse/new callers")
    }

    pub fn language(&self) -> Language {
        match self.take_type {
            0 | 1 => Language::English,
            t => Language::Other(t),
        }
    }

    /// The English speaker this id names, if any.
    pub fn speaker_info(&self) -> Option<Speaker> {
        speaker(self.speaker)
    }

    /// Emotion of a speech take (by `start`); `None` for conversations.
    pub fn emotion(&self) -> Option<Emotion> {
        match self.kind() {
            TakeType::Conversation => None,
            _ => Emotion::from_speech_id(self.start),
        }
    }

    /// The emotion class a style code gives this take (the networks' `n_emotions`): its
    /// [`Self::emotion`]'s index, neutral for conversations (which BEAT does not label) and for
    /// speech ids past the emotion blocks.
    pub fn emotion_class(&self) -> usize {
        self.emotion().unwrap_or(Emotion::Neutral).index()
    }

    /// BEAT's own split of this take (module doc).
    pub fn beat_split(&self) -> Split {
        if self.kind() == TakeType::Conversation {
            return if (self.start..=self.end).contains(&1) {
                Split::Test
            } else if (self.start..=self.end).contains(&12) {
                Split::Val
            } else {
                Split::Train
            };
        }
        let s = self.start;
        if (1..=8).contains(&s) || EMOTION_BLOCKS[1..].iter().any(|b| b.0 == s) {
            Split::Test
        } else if (57..=64).contains(&s) || EMOTION_BLOCKS[1..].iter().any(|b| b.1 == s) {
            Split::Val
        } else {
            Split::Train
        }
    }
}

impl fmt::Display for TakeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}_{}_{}_{}_{}", self.speaker, self.name, self.take_type, self.start, self.end)
    }
}

impl FromStr for TakeId {
    type Err = TakeNameError;
    fn from_str(s: &str) -> Result<Self, TakeNameError> {
        Self::parse(s)
    }
}

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "val" | "valid" | "validation" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            _ => Err(format!("unknown split '{s}' (train, val, test)")),
        }
    }
}

/// Which split rule to apply (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitScheme {
    /// BEAT's own per-speaker split by speech id.
    #[default]
    Beat,
    /// The paper's 8:1:1, hash-ordered per speaker.
    Paper,
}

impl FromStr for SplitScheme {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "beat" => Ok(SplitScheme::Beat),
            "paper" => Ok(SplitScheme::Paper),
            _ => Err(format!("unknown split scheme '{s}' (beat, paper)")),
        }
    }
}

impl fmt::Display for SplitScheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SplitScheme::Beat => "beat",
            SplitScheme::Paper => "paper",
        })
    }
}

/// FNV-1a, 64 bit: a fixed, platform-independent hash (hand-written: six lines, and
/// std's `DefaultHasher` is explicitly not stable across releases).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The split of each take under `scheme`, in the order given. Deterministic; the
/// result does not depend on the order of `ids` (module doc for both rules).
pub fn assign_splits(ids: &[TakeId], scheme: SplitScheme) -> Vec<Split> {
    match scheme {
        SplitScheme::Beat => ids.iter().map(TakeId::beat_split).collect(),
        SplitScheme::Paper => paper_splits(ids),
    }
}

fn paper_splits(ids: &[TakeId]) -> Vec<Split> {
    let mut out = vec![Split::Train; ids.len()];
    // (hash, name) gives a total order even for (unlikely) hash collisions.
    let key = |i: usize| (fnv1a64(ids[i].to_string().as_bytes()), ids[i].to_string());
    let mut speakers: Vec<u32> = ids.iter().map(|t| t.speaker).collect();
    speakers.sort_unstable();
    speakers.dedup();
    for spk in speakers {
        let mut idx: Vec<usize> = (0..ids.len()).filter(|&i| ids[i].speaker == spk).collect();
        let k = idx.len();
        if k < 3 {
            continue;
        }
        idx.sort_by_key(|&i| key(i));
        let n = ((k as f64 / 10.0).round() as usize).max(1);
        for (r, &i) in idx.iter().enumerate() {
            out[i] = if r < n {
                Split::Test
            } else if r < 2 * n {
                Split::Val
            } else {
                Split::Train
            };
        }
    }
    if ids.len() >= 3 {
        for want in [Split::Test, Split::Val] {
            if !out.contains(&want) {
                let mut train: Vec<usize> = (0..ids.len()).filter(|&i| out[i] == Split::Train).collect();
                train.sort_by_key(|&i| key(i));
                if let Some(&i) = train.first() {
                    out[i] = want;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_take_names() {
        let t = TakeId::parse("2_scott_0_1_1").unwrap();
        assert_eq!(t, TakeId::new(2, "scott", 0, 1, 1));
        assert_eq!(t.to_string(), "2_scott_0_1_1");
        assert_eq!(t.speaker_info().unwrap().name, "scott");
        assert_eq!(t.kind(), TakeType::Speech);
        assert_eq!(t.language(), Language::English);
        let c = TakeId::parse("30_katya_1_3_4").unwrap();
        assert_eq!(c.kind(), TakeType::Conversation);
        assert_eq!(c.emotion(), None);
        assert_eq!(TakeId::parse("12_zhao_5_10_10").unwrap().language(), Language::Other(5));
        for bad in ["2_scott_0_1", "x_scott_0_1_1", "2_scott_9_1_1", "2__0_1_1", "2_scott_0_5_4", "2_sc-ott_0_1_1"] {
            assert!(TakeId::parse(bad).is_err(), "{bad} should not parse");
        }
    }

    #[test]
    fn emotions_follow_speech_id_blocks() {
        let e = |id| Emotion::from_speech_id(id);
        assert_eq!(e(0), Some(Emotion::Neutral));
        assert_eq!(e(64), Some(Emotion::Neutral));
        assert_eq!(e(65), Some(Emotion::Happiness));
        assert_eq!(e(72), Some(Emotion::Happiness));
        assert_eq!(e(73), Some(Emotion::Anger));
        assert_eq!(e(81), Some(Emotion::Sadness));
        assert_eq!(e(86), Some(Emotion::Sadness));
        assert_eq!(e(87), Some(Emotion::Contempt));
        assert_eq!(e(95), Some(Emotion::Surprise));
        assert_eq!(e(103), Some(Emotion::Fear));
        assert_eq!(e(118), Some(Emotion::Disgust));
        assert_eq!(e(119), None);
        assert_eq!(TakeId::parse("2_scott_0_100_100").unwrap().emotion(), Some(Emotion::Surprise));
        assert_eq!(SPEAKERS.len(), 30);
        assert_eq!(speaker(28).unwrap().name, "tiffnay");
        assert!(speaker(31).is_none());
    }

    #[test]
    fn beat_split_rules() {
        let s = |t: u32, a: u32, b: u32| TakeId::new(2, "scott", t, a, b).beat_split();
        assert_eq!(s(0, 1, 1), Split::Test);
        assert_eq!(s(0, 8, 8), Split::Test);
        assert_eq!(s(0, 9, 9), Split::Train);
        assert_eq!(s(0, 56, 56), Split::Train);
        assert_eq!(s(0, 57, 57), Split::Val);
        assert_eq!(s(0, 64, 64), Split::Val);
        assert_eq!(s(0, 65, 65), Split::Test);
        assert_eq!(s(0, 66, 66), Split::Train);
        assert_eq!(s(0, 72, 72), Split::Val);
        assert_eq!(s(0, 81, 81), Split::Test);
        assert_eq!(s(0, 86, 86), Split::Val);
        assert_eq!(s(0, 111, 111), Split::Test);
        assert_eq!(s(0, 118, 118), Split::Val);
        assert_eq!(s(1, 1, 1), Split::Test);
        assert_eq!(s(1, 1, 2), Split::Test);
        assert_eq!(s(1, 12, 12), Split::Val);
        assert_eq!(s(1, 5, 6), Split::Train);
    }

    #[test]
    fn paper_split_is_deterministic_order_free_and_non_empty() {
        for n in 3..40u32 {
            let ids: Vec<TakeId> = (0..n).map(|i| TakeId::new(1 + i % 3, "x", 0, 9 + i, 9 + i)).collect();
            let a = assign_splits(&ids, SplitScheme::Paper);
            for s in Split::ALL {
                assert!(a.contains(&s), "n={n}: {s} empty");
            }
            let mut rev = ids.clone();
            rev.reverse();
            let mut b = assign_splits(&rev, SplitScheme::Paper);
            b.reverse();
            assert_eq!(a, b, "n={n}: order-dependent");
        }
        let ids: Vec<TakeId> = (0..200).map(|i| TakeId::new(2, "scott", 0, i % 119, i % 119)).collect();
        let a = assign_splits(&ids, SplitScheme::Paper);
        let test = a.iter().filter(|s| **s == Split::Test).count();
        let val = a.iter().filter(|s| **s == Split::Val).count();
        assert_eq!((test, val), (20, 20), "8:1:1");
    }
}
