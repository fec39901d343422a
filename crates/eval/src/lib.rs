//! unigesture-eval: the metrics of SPEC §8 (paper §3.1.2) and the baselines it is compared with.
//!
//! - [`metrics`]: plain f64 numerics, each formula in its module docs: Fréchet distance (FGD on
//!   encoder latents), CCA (sklearn semantics, global / per sequence / PCA-projected), LVD / L2 /
//!   velocity LVD on blendshapes, beat consistency, L1 diversity, jerk. No burn here: the FGD
//!   metric takes latent vectors produced elsewhere (the encoder lives in crates/models).
//! - [`baselines`]: the comparison sets (GT vs itself, mean pose, another take of the same
//!   speaker, time reversal, matched noise) and [`system::evaluate_system`], which runs every
//!   metric for a named system and returns a serde [`system::MetricRow`].
//! - [`align`]: loading two sets of motion files, pairing them by take name and aligning their
//!   lengths (used by `unigesture metrics`).
//! - [`lipsync`]: a face against a phone tier (bilabial closure, vowel opening and rounding
//!   AUCs, mouth closed in pauses, blinks, active channels) and the loudness-only face.
//! - [`fgd_encoder`]: the trained FGD autoencoder (burn, crates/models) behind the
//!   [`system::LatentEncoder`] trait, loaded from a bundle or an FGD training run.
//!
//! Parity with the Python references (scipy / sklearn / numpy / librosa) is tested against the
//! fixtures written by `scripts/make_metric_fixtures.py` (tests/fixtures/).

#![forbid(unsafe_code)]

pub mod align;
pub mod baselines;
pub mod eval;
pub mod fgd_encoder;
pub mod lipsync;
pub mod metrics;
pub mod system;

pub use metrics::{MetricError, Seq};
