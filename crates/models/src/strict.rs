//! Configs read strictly: a key the config type does not have is an error naming the key (its
//! path inside the file) and the closest key the type does have, never a silent default.
//!
//! serde's `deny_unknown_fields` cannot be used throughout (it does not combine with
//! `#[serde(flatten)]` and names no suggestion), so the file is deserialised through
//! `serde_ignored`, which reports every key the type ignored; the known keys at that place are
//! read back from the deserialised value itself.
//!
//! The bounds on a network config's sizes ([`MAX_WIDTH`], [`MAX_PARAMS`]) live here too: every
//! part's `validate` checks them before anything is allocated.

use serde::de::DeserializeOwned;
use serde::Serialize;

/// The largest width, length or count a network config may name (checked before a network is
/// built, so that a corrupt or mistyped config is refused instead of allocating terabytes).
pub const MAX_WIDTH: usize = 1 << 16;

/// The most parameters a network config may imply: 2^31 (8 GiB of f32).
pub const MAX_PARAMS: u128 = 1 << 31;

/// `Err` naming the count when `params` (a config's estimate of its weights) exceeds [`MAX_PARAMS`].
pub fn check_params(params: u128) -> Result<(), String> {
    if params > MAX_PARAMS {
        Err(format!("the config's sizes make about {params} parameters, beyond {MAX_PARAMS} (8 GiB of f32)"))
    } else {
        Ok(())
    }
}

/// Why a config could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StrictError {
    /// Not valid JSON / TOML, or a value of the wrong type.
    #[error("{0}")]
    Parse(Box<dyn std::error::Error + Send + Sync>),
    /// Keys the config type does not have.
    #[error("{}", unknown_message(.0))]
    UnknownKeys(Vec<UnknownKey>),
}

/// One key the config type does not have.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownKey {
    /// Its path in the file, e.g. `model.audio_mask_probb`.
    pub path: String,
    /// The closest key the type has at that place, if one is close.
    pub closest: Option<String>,
}

fn unknown_message(keys: &[UnknownKey]) -> String {
    let one = |k: &UnknownKey| match &k.closest {
        Some(c) => format!("unknown key `{}` (did you mean `{c}`?)", k.path),
        None => format!("unknown key `{}`", k.path),
    };
    keys.iter().map(one).collect::<Vec<_>>().join("; ")
}

/// The known key closest to `key` among `known`, if it is within a third of its length (at
/// least 2 edits).
pub fn closest<'a>(key: &str, known: impl IntoIterator<Item = &'a str>) -> Option<String> {
    let limit = (key.chars().count() / 3).max(2);
    known.into_iter().map(|k| (levenshtein(key, k), k)).filter(|(d, _)| *d <= limit).min().map(|(_, k)| k.to_string())
}

/// Edit distance (insertions, deletions, substitutions) between two strings, by characters.
fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// `path` ("a.b.c") of a key in `value`'s tree: the keys beside it.
fn keys_beside(value: &serde_json::Value, path: &str) -> Vec<String> {
    let mut parts: Vec<&str> = path.split('.').collect();
    parts.pop();
    let mut at = value;
    for p in parts {
        at = match at {
            serde_json::Value::Object(m) => match m.get(p) {
                Some(v) => v,
                None => return Vec::new(),
            },
            serde_json::Value::Array(a) => match p.parse::<usize>().ok().and_then(|i| a.get(i)) {
                Some(v) => v,
                None => return Vec::new(),
            },
            _ => return Vec::new(),
        };
    }
    match at {
        serde_json::Value::Object(m) => m.keys().cloned().collect(),
        _ => Vec::new(),
    }
}

fn check<C: Serialize>(config: C, ignored: Vec<String>) -> Result<C, StrictError> {
    if ignored.is_empty() {
        return Ok(config);
    }
    let tree = serde_json::to_value(&config).unwrap_or(serde_json::Value::Null);
    let keys = ignored
        .into_iter()
        .map(|path| {
            let last = path.rsplit('.').next().unwrap_or(&path).to_string();
            let known = keys_beside(&tree, &path);
            UnknownKey { closest: closest(&last, known.iter().map(String::as_str)), path }
        })
        .collect();
    Err(StrictError::UnknownKeys(keys))
}

/// Deserialise JSON text, refusing unknown keys (module doc).
pub fn from_json<C: DeserializeOwned + Serialize>(text: &str) -> Result<C, StrictError> {
    let mut ignored = Vec::new();
    let de = &mut serde_json::Deserializer::from_str(text);
    let config: C = serde_ignored::deserialize(&mut *de, |p| ignored.push(p.to_string())).map_err(|e| StrictError::Parse(e.into()))?;
    // trailing characters after the value are an error, as in `serde_json::from_str`
    de.end().map_err(|e| StrictError::Parse(e.into()))?;
    check(config, ignored)
}

/// Deserialise TOML text, refusing unknown keys (module doc).
pub fn from_toml<C: DeserializeOwned + Serialize>(text: &str) -> Result<C, StrictError> {
    let mut ignored = Vec::new();
    let de = toml::Deserializer::new(text);
    let config: C = serde_ignored::deserialize(de, |p| ignored.push(p.to_string())).map_err(|e| StrictError::Parse(e.into()))?;
    check(config, ignored)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Inner {
        audio_mask_prob: f32,
        #[serde(default)]
        dropout: f32,
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Outer {
        model: Inner,
        #[serde(default)]
        steps: Option<usize>,
    }

    #[test]
    fn unknown_keys_are_named_with_the_closest_known_one() {
        let ok: Outer = from_json(r#"{"model": {"audio_mask_prob": 0.5}, "steps": 3}"#).unwrap();
        assert_eq!(ok, Outer { model: Inner { audio_mask_prob: 0.5, dropout: 0.0 }, steps: Some(3) });
        let e = from_json::<Outer>(r#"{"model": {"audio_mask_probb": 0.5, "audio_mask_prob": 0.1}, "stepz": 3}"#).unwrap_err();
        let StrictError::UnknownKeys(keys) = &e else { panic!("{e}") };
        assert_eq!(
            keys,
            &[
                UnknownKey { path: "model.audio_mask_probb".into(), closest: Some("audio_mask_prob".into()) },
                UnknownKey { path: "stepz".into(), closest: Some("steps".into()) },
            ]
        );
        assert_eq!(
            e.to_string(),
            "unknown key `model.audio_mask_probb` (did you mean `audio_mask_prob`?); unknown key `stepz` (did you mean `steps`?)"
        );
        // nothing close: no suggestion
        let e = from_json::<Outer>(r#"{"model": {"audio_mask_prob": 0.5}, "learning_rate": 3}"#).unwrap_err();
        assert_eq!(e.to_string(), "unknown key `learning_rate`");
        // TOML alike; wrong types and bad syntax are parse errors
        let e = from_toml::<Outer>("steps = 3\n[model]\naudio_mask_prob = 0.5\ndropuot = 0.1\n").unwrap_err();
        assert_eq!(e.to_string(), "unknown key `model.dropuot` (did you mean `dropout`?)");
        assert!(matches!(from_json::<Outer>(r#"{"model": {"audio_mask_prob": "high"}}"#), Err(StrictError::Parse(_))));
        assert!(matches!(from_json::<Outer>(r#"{"model": {"audio_mask_prob": 0.5}} x"#), Err(StrictError::Parse(_))));
    }
}
