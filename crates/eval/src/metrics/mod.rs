//! The metrics. Every function takes row-major `frames × dim` data ([`Seq`] or flat slices
//! with an explicit width) in f64 and returns a typed error for impossible shapes.

pub mod beat;
pub mod cca;
pub mod face;
pub mod frechet;
pub mod motion;
pub mod stats;

pub use beat::{
    argrelmin, beat_consistency, gaussian_filter1d, joint_speed, motion_beats, motion_beats_filtered, onset_times, peak_pick, BeatParams,
    PeakPick,
};
pub use cca::{cca_first, cca_global, cca_per_sequence, velocity, CcaSummary, Pca};
pub use face::{face_l2, lvd, lvd_velocity};
pub use frechet::{frechet_distance, frechet_from_latents, Gaussian};
pub use motion::{jerk, l1_div_from_mean, l1_div_pairwise};

/// A sequence of frames: `frames × dim` values, row-major, at `fps`.
#[derive(Debug, Clone, PartialEq)]
pub struct Seq {
    pub fps: f64,
    pub dim: usize,
    pub data: Vec<f64>,
}

impl Seq {
    /// A sequence from row-major data; errors if `data.len()` is not a multiple of `dim`.
    pub fn new(fps: f64, dim: usize, data: Vec<f64>) -> Result<Seq, MetricError> {
        if dim == 0 || !data.len().is_multiple_of(dim) {
            return Err(MetricError::Shape(format!("{} values do not make rows of width {dim}", data.len())));
        }
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(MetricError::Invalid(format!("fps {fps} is not positive")));
        }
        Ok(Seq { fps, dim, data })
    }
    pub fn frames(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    pub fn row(&self, t: usize) -> &[f64] {
        &self.data[t * self.dim..(t + 1) * self.dim]
    }
    /// The first `frames` frames.
    pub fn truncated(&self, frames: usize) -> Seq {
        let n = frames.min(self.frames());
        Seq { fps: self.fps, dim: self.dim, data: self.data[..n * self.dim].to_vec() }
    }
    /// The columns `cols` (in that order).
    pub fn select(&self, cols: &[usize]) -> Seq {
        let mut data = Vec::with_capacity(self.frames() * cols.len());
        for t in 0..self.frames() {
            let r = self.row(t);
            data.extend(cols.iter().map(|&c| r[c]));
        }
        Seq { fps: self.fps, dim: cols.len(), data }
    }
}

/// Why a metric cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricError {
    #[error("shape: {0}")]
    Shape(String),
    #[error("too little data: {0}")]
    TooShort(String),
    #[error("{0}")]
    Invalid(String),
    /// The latent encoder (FGD) failed.
    #[error("latent encoder: {0}")]
    Encoder(EncoderFailure),
}

/// A [`crate::system::LatentEncoder`]'s error, shared so that [`MetricError`] stays `Clone`; two
/// are equal when they are the same failure.
#[derive(Debug, Clone)]
pub struct EncoderFailure(pub std::sync::Arc<dyn std::error::Error + Send + Sync>);

impl std::fmt::Display for EncoderFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for EncoderFailure {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl PartialEq for EncoderFailure {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

pub(crate) fn check_pair(what: &str, a: &Seq, b: &Seq) -> Result<(), MetricError> {
    if a.dim != b.dim {
        return Err(MetricError::Shape(format!("{what}: widths differ ({} vs {})", a.dim, b.dim)));
    }
    if a.frames() != b.frames() {
        return Err(MetricError::Shape(format!("{what}: frame counts differ ({} vs {}); align first", a.frames(), b.frames())));
    }
    Ok(())
}
