//! unigesture-export: a generated animation written as the files people open.
//!
//! [`write_outputs`] writes, for one result `stem` in `out_dir`: BVH on the skeleton
//! (`stem.bvh`, via unigesture-motion), BEAT face JSON (`stem_face.json`) and Live Link Face
//! ARKit CSV (`stem_arkit.csv`, via unigesture-face), glTF 2.0 binary (`stem.glb`, [`glb`]),
//! NumPy arrays (`stem.npz`, [`npz`]), a self-contained HTML viewer (`stem.html`, [`html`]),
//! optionally a PNG contact sheet or GIF (`stem_preview.png|gif`, [`preview`]) and a metadata
//! JSON (`stem_meta.json`). Every file is written atomically (unigesture-io): a failure leaves
//! no partial file.
//!
//! The writers take a [`Clip`] (plain arrays, see [`clip`] for the conventions), so they can be
//! used and tested without a model.

#![forbid(unsafe_code)]

pub mod clip;
pub mod fixture;
pub mod glb;
pub mod html;
pub mod npz;
pub mod preview;

mod pipeline;

use std::path::PathBuf;

pub use clip::{Clip, FaceCurves};
pub use glb::glb_bytes;
pub use html::{html_bytes, live_viewer_html};
pub use npz::{npz_bytes, read_npz, NpyArray, NpyData, NpyError};
pub use pipeline::{write_outputs, Animation, OutputOptions, PreviewKind};
pub use preview::{animated_gif, contact_sheet_png, PreviewOptions};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    /// The input (animation, options) is inconsistent; `what` names the input.
    #[error("{what}: {problem}")]
    Invalid { what: String, problem: String },
    /// An output that its encoder (zip, png, gif, WAV) refuses; `what` names the output.
    #[error("{what}: {source}")]
    Encode {
        what: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The face animation to write is inconsistent.
    #[error("face animation: {0}")]
    Face(#[source] unigesture_face::FaceError),
    /// A file read back (e.g. an `.npz`) is not what it should be.
    #[error("{}: {problem}", path.display())]
    Format { path: PathBuf, problem: String },
    /// A file read back whose container or one of its members does not read (`what`: which
    /// part, e.g. "not a zip archive" or a member's name).
    #[error("{}: {what}: {source}", path.display())]
    Archive {
        path: PathBuf,
        what: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Writing one output failed (the motion/face writers' own error inside).
    #[error("{}: {source}", path.display())]
    Output {
        path: PathBuf,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl ExportError {
    pub fn invalid(what: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::Invalid { what: what.into(), problem: problem.into() }
    }
    pub fn encode(what: &'static str, source: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self::Encode { what, source: source.into() }
    }
}
