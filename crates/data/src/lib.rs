//! unigesture-data: the BEAT dataset as the rest of unigesture sees it.
//!
//! - [`beat`]: take names (`{spk}_{name}_{type}_{start}_{end}`), the English speaker
//!   table, language / take type, emotion from the speech id, and the two
//!   deterministic splits (BEAT's own and the paper's 8:1:1).
//! - [`index`]: walk a folder, pair each take's `.bvh/.json/.wav/.TextGrid/.csv/.txt`,
//!   report missing parts and stray files.
//! - [`take`]: load a take's body, face and audio at the model rate, truncated to the
//!   common duration.
//! - [`textgrid`]: Praat TextGrid files (word and phone alignments), read and written.
//! - [`synth`]: a synthetic corpus in BEAT's exact layout and formats whose motion is
//!   a learnable function of its audio (the learning tests of later crates train on it).

#![forbid(unsafe_code)]

pub mod beat;
pub mod index;
pub mod synth;
pub mod take;
pub mod textgrid;

pub use beat::{Emotion, Language, Speaker, Split, SplitScheme, TakeId, TakeNameError, TakeType, SPEAKERS};
pub use index::{index_dir, Index, Part, Problem, TakeFiles};
pub use take::{load_take, Take};
pub use textgrid::{read_textgrid, TextGrid, TextGridError};

use std::path::PathBuf;

/// Everything that can go wrong in this crate; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("{path}: not a BEAT take name ({reason}); expected {{spk}}_{{name}}_{{type}}_{{start}}_{{end}}, e.g. 2_scott_0_1_1")]
    TakeName { path: PathBuf, reason: TakeNameError },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A take's motion that does not convert (for `path`, its BVH).
    #[error("{path}: {source}")]
    Motion { path: PathBuf, source: unigesture_motion::MotionError },
    /// A generated file that cannot be encoded (for `path`).
    #[error("{path}: {source}")]
    Encode { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
    #[error("{take}: no .{part} file")]
    MissingPart { take: String, part: &'static str },
    #[error(transparent)]
    Bvh(#[from] unigesture_motion::BvhError),
    #[error(transparent)]
    Face(#[from] unigesture_face::FaceError),
    #[error(transparent)]
    Audio(#[from] unigesture_audio::AudioError),
    #[error("{0}")]
    Invalid(String),
}
