//! unigesture-encoders: pretrained speech encoders in burn behind [`AudioFeatures`].
//!
//! - [`wav2vec2`]: wav2vec 2.0, HuBERT and WavLM (base and large layouts, any layer's hidden
//!   states), from a Hugging Face folder (`config.json` + `model.safetensors` or
//!   `pytorch_model.bin`).
//! - [`whisper`]: the Whisper encoder (tiny/base/...), from a Hugging Face folder or a
//!   CTranslate2 `model.bin`, with Whisper's own log-mel front end.
//! - [`chunk`]: long audio in overlapping windows with bounded memory.
//! - [`from_spec`]: the front end named by a spec string, the one entry point configs and the
//!   command line use ([`split_spec`] parses `KIND:PATH[@LAYER]`).
//! - Training: [`wav2vec2::SpeechModel`] is a burn `Module` whose [`wav2vec2::SpeechModel::output`]
//!   is differentiable on an autodiff device (the face generator's fine-tuning in
//!   `unigesture-train`), and [`SpeechEncoder::save`] writes a folder that
//!   [`SpeechEncoder::load`] (and so the spec `wav2vec2:DIR`) reads back bit for bit.
//!
//! Numerical parity with `transformers` / `ctranslate2` is checked by the tests in `tests/`
//! against fixtures written by `scripts/make_encoder_fixtures.py`.

#![forbid(unsafe_code)]

pub mod chunk;
pub mod ct2;
pub mod front;
pub mod wav2vec2;
pub mod weights;
pub mod whisper;

use std::path::PathBuf;

pub use chunk::ChunkConfig;
pub use front::{SpeechFeatures, WhisperFeatures};
pub use unigesture_features::{AudioFeatures, FeatureError, FeatureMatrix};
pub use wav2vec2::{Family, SpeechEncoder};
pub use whisper::WhisperEncoder;

/// Everything that can go wrong loading or running an encoder.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// A config file is missing, unreadable or describes something unsupported; `source`: the
    /// reader's or parser's error when one failed (named after `reason` in the message).
    #[error("{path}: {reason}{}", colon(source))]
    Config { path: PathBuf, reason: String, source: Option<BoxError> },
    /// A weight file is missing, unreadable, or does not fit the network; `source` as for `Config`.
    #[error("{path}: {reason}{}", colon(source))]
    Checkpoint { path: PathBuf, reason: String, source: Option<BoxError> },
    /// The spec string is malformed.
    #[error("invalid encoder spec {spec:?}: {reason}")]
    BadSpec { spec: String, reason: String },
    /// Feature extraction failed (the built-in front end, bad audio).
    #[error(transparent)]
    Features(#[from] FeatureError),
}

/// The error a `Config` or `Checkpoint` error keeps as its source.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn colon(source: &Option<BoxError>) -> String {
    source.as_ref().map(|s| format!(": {s}")).unwrap_or_default()
}

impl From<EncoderError> for FeatureError {
    fn from(e: EncoderError) -> Self {
        match e {
            EncoderError::Features(f) => f,
            EncoderError::BadSpec { spec, reason } => FeatureError::BadSpec { spec, reason },
            other => FeatureError::Backend(Box::new(other)),
        }
    }
}

/// The default burn device of the encoders (flex CPU backend); [`from_spec_on`] takes any.
pub fn device() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}

/// The front end named by `spec`:
/// - `mel`: the built-in log-mel front end of `unigesture-features` (no download);
/// - `wav2vec2:DIR[@LAYER]`, `hubert:DIR[@LAYER]`, `wavlm:DIR[@LAYER]`: a Hugging Face folder,
///   hidden state `LAYER` (0 = encoder input, default = the last layer);
/// - `whisper:DIR[@LAYER]` (Hugging Face folder, or a folder with a CTranslate2 `model.bin`) or
///   `whisper:FILE.bin[@LAYER]` (CTranslate2 file).
///
/// The `@LAYER` suffix is read only when what follows the last `@` is a number, so folders
/// with `@` in their names still work. Any of them followed by `+cmvn` (e.g. `mel+cmvn`): its
/// features normalised per utterance (`unigesture_features::cmvn`); by `+ahead=S` (e.g.
/// `mel+ahead=0.4`): each frame followed by the means of the next S seconds in blocks of 0.1 s
/// (`unigesture_features::ahead`). The suffixes nest (`mel+cmvn+ahead=0.4`).
pub fn from_spec(spec: &str) -> Result<Box<dyn AudioFeatures>, EncoderError> {
    from_spec_on(spec, &device())
}

/// [`from_spec`] with the pretrained encoders on `dev` (the `mel` front end is host code).
pub fn from_spec_on(spec: &str, dev: &burn::prelude::Device) -> Result<Box<dyn AudioFeatures>, EncoderError> {
    let spec_trim = spec.trim();
    if let Some(inner) = spec_trim.strip_suffix(unigesture_features::CMVN_SUFFIX) {
        return Ok(Box::new(unigesture_features::UtteranceNorm::new(from_spec_on(inner, dev)?)));
    }
    // the last suffix is the outermost wrapper: `+cmvn` ends the spec, else `+ahead=S` is last
    if let Some((inner, secs)) = spec_trim.rsplit_once(unigesture_features::AHEAD_SUFFIX) {
        return match unigesture_features::Lookahead::parse(from_spec_on(inner, dev)?, secs) {
            Ok(f) => Ok(Box::new(f)),
            Err(FeatureError::BadSpec { spec, reason }) => Err(EncoderError::BadSpec { spec, reason }),
            Err(e) => Err(e.into()),
        };
    }
    if spec_trim == "mel" {
        return Ok(Box::new(unigesture_features::MelFeatures::default()));
    }
    let (kind, path, layer) = split_spec(spec)?;
    match kind {
        "whisper" => {
            let enc = WhisperEncoder::load(&path, dev)?;
            Ok(Box::new(WhisperFeatures::new(enc, layer, ChunkConfig::whisper_default(), spec_trim)?))
        }
        other => {
            let family = Family::from_name(other).expect("split_spec accepts only known kinds");
            let enc = SpeechEncoder::load(&path, family, dev)?;
            Ok(Box::new(SpeechFeatures::new(enc, layer, ChunkConfig::default(), spec_trim)?))
        }
    }
}

/// `KIND:PATH[@LAYER]` split into its parts (see [`from_spec`]; `mel` has none and is an
/// error here). `KIND` is one of `wav2vec2`, `hubert`, `wavlm`, `whisper`.
pub fn split_spec(spec: &str) -> Result<(&str, PathBuf, Option<usize>), EncoderError> {
    let bad = |reason: &str| EncoderError::BadSpec { spec: spec.to_string(), reason: reason.to_string() };
    let (kind, rest) =
        spec.trim().split_once(':').ok_or_else(|| bad("expected mel, wav2vec2:DIR, hubert:DIR, wavlm:DIR or whisper:DIR|FILE.bin"))?;
    let (path, layer) = match rest.rsplit_once('@') {
        Some((p, l)) if !l.is_empty() && l.chars().all(|c| c.is_ascii_digit()) => {
            (p, Some(l.parse::<usize>().map_err(|_| bad("layer index too large"))?))
        }
        _ => (rest, None),
    };
    if path.is_empty() {
        return Err(bad("missing the model path after ':'"));
    }
    if kind != "whisper" && Family::from_name(kind).is_none() {
        return Err(bad(&format!("unknown encoder {kind:?} (expected wav2vec2, hubert, wavlm or whisper)")));
    }
    Ok((kind, PathBuf::from(path), layer))
}
