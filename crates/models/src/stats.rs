//! Per-dimension normalisation statistics (SPEC §3: "everything normalised by train-split
//! mean/std stored with the model") and the checkpoint-folder helpers every network of this
//! crate saves and loads through.
//!
//! # Normalisation
//! For a feature vector `x ∈ R^D`: `x̃_d = (x_d − μ_d) / σ_d` and back `x_d = x̃_d · σ_d + μ_d`.
//! `μ` is the mean over all frames pushed, `σ` the population standard deviation (ddof = 0,
//! numpy's `np.std` default) floored at [`STD_FLOOR`] (`σ_d = max(σ_d, 1e-4)`). The floor keeps a
//! constant channel (a joint that never moves, a blendshape that is always 0) finite: its
//! normalised value is then ~0 and a generated deviation is scaled back by at most 1e-4, so a
//! channel that never moved in the data never moves visibly in the output.
//!
//! Statistics are accumulated in `f64` with Welford's streaming update (and Chan et al.'s pairwise
//! merge for parallel accumulation), so hours of 30 fps frames can be pushed take by take without
//! holding them in memory and without the catastrophic cancellation of `Σx² − (Σx)²/n`.
//!
//! # Files
//! [`NormStats::save`] / [`NormStats::load`] pick the format by extension: `.json`
//! (`{"dim", "count", "mean": [...], "std": [...]}`) or `.safetensors` (two f32 tensors `mean`,
//! `std` of shape `[D]`, the count in the metadata). Files are written atomically.
//!
//! # Checkpoint folders ([`checkpoint`])
//! A network is saved as a folder holding `config.json` (its serde config) and
//! `model.safetensors` (burn-store safetensors of its parameters). Loading reads the config,
//! builds the network from it and applies the weights; a weight file that does not fit the
//! config (missing, extra or differently shaped tensors) is a [`checkpoint::CheckpointError`],
//! never a panic.
//!
//! API:
//! - `StatsAccumulator::new(dim)`, `.push_frame(&[f32])`, `.push_frames(&[f32])`, `.merge(&other)`,
//!   `.count()`, `.finish() -> Result<NormStats, StatsError>`
//! - `NormStats::from_frames(frames, dim)`, `.dim()`, `.normalise(&mut [f32])`,
//!   `.denormalise(&mut [f32])`, `.normalise_tensor(Tensor<N>)`, `.denormalise_tensor(Tensor<N>)`,
//!   `.save(path)`, `NormStats::load(path)`, `.to_json()`, `NormStats::from_json(text, origin)`,
//!   `NormStats::concat(&[&NormStats])` (e.g. body ⊕ face for the VQ-VAE's joint motion).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// The smallest standard deviation used for normalising (see the module docs).
pub const STD_FLOOR: f32 = 1e-4;

/// Errors of statistics computation and statistics files.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
    /// A JSON statistics file that does not parse.
    #[error("{path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    /// A safetensors statistics file that does not parse.
    #[error("{path}: {source}")]
    SafeTensors { path: PathBuf, source: safetensors::SafeTensorError },
    #[error("normalisation statistics have dimension {expected}, data has {got}")]
    Dim { expected: usize, got: usize },
    #[error("no frames were given to compute normalisation statistics from")]
    Empty,
    #[error("non-finite value {value} at frame {frame}, dimension {dim}")]
    NonFinite { frame: u64, dim: usize, value: f32 },
}

/// Streaming (Welford) accumulator of per-dimension mean and variance, in `f64`.
#[derive(Debug, Clone, PartialEq)]
pub struct StatsAccumulator {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl StatsAccumulator {
    pub fn new(dim: usize) -> Self {
        Self { count: 0, mean: vec![0.0; dim], m2: vec![0.0; dim] }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Frames pushed so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Push one frame of `dim` values. Non-finite values are refused (nothing is changed).
    pub fn push_frame(&mut self, frame: &[f32]) -> Result<(), StatsError> {
        if frame.len() != self.dim() {
            return Err(StatsError::Dim { expected: self.dim(), got: frame.len() });
        }
        if let Some((d, &v)) = frame.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(StatsError::NonFinite { frame: self.count, dim: d, value: v });
        }
        self.count += 1;
        let n = self.count as f64;
        for ((m, s), &x) in self.mean.iter_mut().zip(self.m2.iter_mut()).zip(frame) {
            let x = x as f64;
            let delta = x - *m;
            *m += delta / n;
            *s += delta * (x - *m);
        }
        Ok(())
    }

    /// Push `frames.len() / dim` frames stored row-major (`[T, dim]`).
    pub fn push_frames(&mut self, frames: &[f32]) -> Result<(), StatsError> {
        let dim = self.dim();
        if dim == 0 || !frames.len().is_multiple_of(dim) {
            return Err(StatsError::Dim { expected: dim, got: frames.len() });
        }
        for f in frames.chunks_exact(dim) {
            self.push_frame(f)?;
        }
        Ok(())
    }

    /// Merge another accumulator (Chan et al. pairwise update), as if its frames had been pushed here.
    pub fn merge(&mut self, other: &StatsAccumulator) -> Result<(), StatsError> {
        if other.dim() != self.dim() {
            return Err(StatsError::Dim { expected: self.dim(), got: other.dim() });
        }
        if other.count == 0 {
            return Ok(());
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        for d in 0..self.dim() {
            let delta = other.mean[d] - self.mean[d];
            self.mean[d] += delta * nb / n;
            self.m2[d] += other.m2[d] + delta * delta * na * nb / n;
        }
        self.count += other.count;
        Ok(())
    }

    /// Mean and floored population standard deviation.
    pub fn finish(&self) -> Result<NormStats, StatsError> {
        if self.count == 0 {
            return Err(StatsError::Empty);
        }
        let n = self.count as f64;
        Ok(NormStats {
            mean: self.mean.iter().map(|&m| m as f32).collect(),
            std: self.m2.iter().map(|&s| ((s / n).max(0.0).sqrt() as f32).max(STD_FLOOR)).collect(),
            count: self.count,
        })
    }
}

/// Per-dimension mean and (floored) standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    /// Number of frames the statistics were computed from (informative).
    #[serde(default)]
    pub count: u64,
}

#[derive(Serialize, Deserialize)]
struct StatsJson {
    dim: usize,
    #[serde(default)]
    count: u64,
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl NormStats {
    /// Statistics of row-major frames `[T, dim]`.
    pub fn from_frames(frames: &[f32], dim: usize) -> Result<Self, StatsError> {
        let mut acc = StatsAccumulator::new(dim);
        acc.push_frames(frames)?;
        acc.finish()
    }

    /// Identity statistics (mean 0, std 1) of dimension `dim`.
    pub fn identity(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], std: vec![1.0; dim], count: 0 }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Concatenate statistics along the feature axis (e.g. body ⊕ face).
    pub fn concat(parts: &[&NormStats]) -> Self {
        let mut out = NormStats { mean: vec![], std: vec![], count: 0 };
        for p in parts {
            out.mean.extend_from_slice(&p.mean);
            out.std.extend_from_slice(&p.std);
        }
        out.count = parts.iter().map(|p| p.count).min().unwrap_or(0);
        out
    }

    fn check_frames(&self, len: usize) -> Result<(), StatsError> {
        if self.dim() == 0 || !len.is_multiple_of(self.dim()) {
            return Err(StatsError::Dim { expected: self.dim(), got: len });
        }
        Ok(())
    }

    /// In place, row-major frames `[T, dim]`: `x ← (x − μ) / σ`.
    pub fn normalise(&self, frames: &mut [f32]) -> Result<(), StatsError> {
        self.check_frames(frames.len())?;
        for f in frames.chunks_exact_mut(self.dim()) {
            for ((x, m), s) in f.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
        Ok(())
    }

    /// In place, row-major frames `[T, dim]`: `x ← x · σ + μ`.
    pub fn denormalise(&self, frames: &mut [f32]) -> Result<(), StatsError> {
        self.check_frames(frames.len())?;
        for f in frames.chunks_exact_mut(self.dim()) {
            for ((x, m), s) in f.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = *x * s + m;
            }
        }
        Ok(())
    }

    fn broadcast<const N: usize>(&self, x: &Tensor<N>) -> Result<(Tensor<N>, Tensor<N>), StatsError> {
        let last = x.dims()[N - 1];
        if last != self.dim() {
            return Err(StatsError::Dim { expected: self.dim(), got: last });
        }
        let device = x.device();
        let mean = Tensor::<1>::from_floats(self.mean.as_slice(), &device).unsqueeze::<N>();
        let std = Tensor::<1>::from_floats(self.std.as_slice(), &device).unsqueeze::<N>();
        Ok((mean, std))
    }

    /// `(x − μ) / σ` over the last axis of any tensor `[..., dim]`.
    pub fn normalise_tensor<const N: usize>(&self, x: Tensor<N>) -> Result<Tensor<N>, StatsError> {
        let (mean, std) = self.broadcast(&x)?;
        Ok((x - mean) / std)
    }

    /// `x · σ + μ` over the last axis of any tensor `[..., dim]`.
    pub fn denormalise_tensor<const N: usize>(&self, x: Tensor<N>) -> Result<Tensor<N>, StatsError> {
        let (mean, std) = self.broadcast(&x)?;
        Ok(x * std + mean)
    }

    fn validate(self, origin: &Path) -> Result<Self, StatsError> {
        let bad = |msg: String| StatsError::File { path: origin.to_path_buf(), msg };
        if self.mean.len() != self.std.len() {
            return Err(bad(format!("mean has {} values but std has {}", self.mean.len(), self.std.len())));
        }
        if self.mean.is_empty() {
            return Err(bad("statistics have dimension 0".into()));
        }
        if let Some(i) = self.mean.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("mean[{i}] is not finite")));
        }
        if let Some(i) = self.std.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(bad(format!("std[{i}] = {} is not a positive finite number", self.std[i])));
        }
        Ok(self)
    }

    /// JSON text `{"dim", "count", "mean", "std"}`.
    pub fn to_json(&self) -> String {
        let j = StatsJson { dim: self.dim(), count: self.count, mean: self.mean.clone(), std: self.std.clone() };
        serde_json::to_string_pretty(&j).expect("stats serialise")
    }

    /// Parse [`NormStats::to_json`] text; `origin` names the source in errors.
    pub fn from_json(text: &str, origin: &Path) -> Result<Self, StatsError> {
        let j: StatsJson = serde_json::from_str(text).map_err(|source| StatsError::Json { path: origin.to_path_buf(), source })?;
        if j.dim != j.mean.len() {
            return Err(StatsError::File {
                path: origin.to_path_buf(),
                msg: format!("\"dim\" is {} but \"mean\" has {} values", j.dim, j.mean.len()),
            });
        }
        NormStats { mean: j.mean, std: j.std, count: j.count }.validate(origin)
    }

    /// Safetensors bytes: f32 tensors `mean`, `std` of shape `[dim]`, metadata `count`.
    pub fn to_safetensors(&self) -> Vec<u8> {
        use safetensors::tensor::{Dtype, TensorView};
        let mb: Vec<u8> = self.mean.iter().flat_map(|v| v.to_le_bytes()).collect();
        let sb: Vec<u8> = self.std.iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = vec![
            ("mean", TensorView::new(Dtype::F32, vec![self.dim()], &mb).expect("mean view")),
            ("std", TensorView::new(Dtype::F32, vec![self.dim()], &sb).expect("std view")),
        ];
        let meta: HashMap<String, String> = [("count".to_string(), self.count.to_string())].into();
        safetensors::serialize(views, &Some(meta)).expect("stats safetensors")
    }

    /// Parse [`NormStats::to_safetensors`] bytes; `origin` names the source in errors.
    pub fn from_safetensors(bytes: &[u8], origin: &Path) -> Result<Self, StatsError> {
        let bad = |msg: String| StatsError::File { path: origin.to_path_buf(), msg };
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|source| StatsError::SafeTensors { path: origin.to_path_buf(), source })?;
        let read = |name: &str| -> Result<Vec<f32>, StatsError> {
            let t = st.tensor(name).map_err(|_| bad(format!("no tensor named \"{name}\"")))?;
            if t.dtype() != safetensors::Dtype::F32 || t.shape().len() != 1 {
                return Err(bad(format!("tensor \"{name}\" must be 1-D f32, is {:?} {:?}", t.dtype(), t.shape())));
            }
            Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
        };
        let (mean, std) = (read("mean")?, read("std")?);
        let count = safetensors::SafeTensors::read_metadata(bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().as_ref().and_then(|m| m.get("count").cloned()))
            .and_then(|c| c.parse().ok())
            .unwrap_or(0);
        NormStats { mean, std, count }.validate(origin)
    }

    /// Write atomically as `.json` or `.safetensors` (by the extension of `path`).
    pub fn save(&self, path: &Path) -> Result<(), StatsError> {
        let bytes = match ext(path) {
            Some("json") => self.to_json().into_bytes(),
            Some("safetensors") => self.to_safetensors(),
            _ => return Err(StatsError::File { path: path.to_path_buf(), msg: "statistics files end in .json or .safetensors".into() }),
        };
        unigesture_io::write_atomic(path, &bytes)?;
        Ok(())
    }

    /// Read a file written by [`NormStats::save`].
    pub fn load(path: &Path) -> Result<Self, StatsError> {
        match ext(path) {
            Some("json") => Self::from_json(&unigesture_io::read_to_string(path)?, path),
            Some("safetensors") => Self::from_safetensors(&unigesture_io::read(path)?, path),
            _ => Err(StatsError::File { path: path.to_path_buf(), msg: "statistics files end in .json or .safetensors".into() }),
        }
    }
}

fn ext(path: &Path) -> Option<&str> {
    path.extension().and_then(|e| e.to_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(n: usize, dim: usize) -> Vec<f32> {
        // deterministic, non-trivial values with a large offset (tests cancellation)
        (0..n * dim).map(|i| 1000.0 + ((i * 7919 % 1013) as f32) * 0.01 * ((i % dim) as f32 + 1.0)).collect()
    }

    fn naive(frames: &[f32], dim: usize) -> (Vec<f64>, Vec<f64>) {
        let n = (frames.len() / dim) as f64;
        let mut m = vec![0.0; dim];
        for f in frames.chunks(dim) {
            for d in 0..dim {
                m[d] += f[d] as f64 / n;
            }
        }
        let mut v = vec![0.0; dim];
        for f in frames.chunks(dim) {
            for d in 0..dim {
                v[d] += (f[d] as f64 - m[d]).powi(2) / n;
            }
        }
        (m, v.iter().map(|x| x.sqrt()).collect())
    }

    #[test]
    fn welford_matches_two_pass_and_merge_matches_single_stream() {
        let dim = 5;
        let x = frames(300, dim);
        let s = NormStats::from_frames(&x, dim).unwrap();
        let (m, sd) = naive(&x, dim);
        for d in 0..dim {
            assert!((s.mean[d] as f64 - m[d]).abs() < 1e-3, "mean {d}");
            assert!((s.std[d] as f64 - sd[d]).abs() < 1e-4 * sd[d].max(1.0), "std {d}");
        }
        let mut a = StatsAccumulator::new(dim);
        let mut b = StatsAccumulator::new(dim);
        a.push_frames(&x[..100 * dim]).unwrap();
        b.push_frames(&x[100 * dim..]).unwrap();
        a.merge(&b).unwrap();
        let s2 = a.finish().unwrap();
        for d in 0..dim {
            assert!((s.mean[d] - s2.mean[d]).abs() < 1e-3);
            assert!((s.std[d] - s2.std[d]).abs() < 1e-4);
        }
        assert_eq!(s2.count, 300);
    }

    #[test]
    fn constant_channel_is_floored_and_errors_are_typed() {
        let x = vec![3.0f32, 1.0, 3.0, 2.0, 3.0, 3.0];
        let s = NormStats::from_frames(&x, 2).unwrap();
        assert_eq!(s.std[0], STD_FLOOR);
        assert!(matches!(NormStats::from_frames(&x, 4), Err(StatsError::Dim { .. })));
        assert!(matches!(NormStats::from_frames(&[], 2), Err(StatsError::Empty)));
        assert!(matches!(NormStats::from_frames(&[1.0, f32::NAN], 2), Err(StatsError::NonFinite { dim: 1, .. })));
    }

    #[test]
    fn normalise_round_trip_slices_and_tensors() {
        let dim = 4;
        let x = frames(20, dim);
        let s = NormStats::from_frames(&x, dim).unwrap();
        let mut y = x.clone();
        s.normalise(&mut y).unwrap();
        let ys = NormStats::from_frames(&y, dim).unwrap();
        for d in 0..dim {
            assert!(ys.mean[d].abs() < 1e-3 && (ys.std[d] - 1.0).abs() < 1e-3);
        }
        s.denormalise(&mut y).unwrap();
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-3);
        }
        let device = Device::flex();
        let t = Tensor::<1>::from_floats(x.as_slice(), &device).reshape([2, 10, dim]);
        let n = s.normalise_tensor(t.clone()).unwrap();
        let back: Vec<f32> = s.denormalise_tensor(n.clone()).unwrap().into_data().try_to_vec::<f32>().unwrap();
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-3);
        }
        let mut y2 = x.clone();
        s.normalise(&mut y2).unwrap();
        let nv: Vec<f32> = n.into_data().try_to_vec::<f32>().unwrap();
        for (a, b) in y2.iter().zip(&nv) {
            assert!((a - b).abs() < 1e-4, "tensor and slice normalisation agree");
        }
        let wrong = Tensor::<2>::zeros([3, dim + 1], &device);
        assert!(matches!(s.normalise_tensor(wrong), Err(StatsError::Dim { expected: 4, got: 5 })));
    }

    #[test]
    fn files_round_trip_and_bad_files_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let s = NormStats::from_frames(&frames(10, 3), 3).unwrap();
        for name in ["s.json", "s.safetensors"] {
            let p = dir.path().join(name);
            s.save(&p).unwrap();
            assert_eq!(NormStats::load(&p).unwrap(), s, "{name}");
        }
        let p = dir.path().join("bad.json");
        std::fs::write(&p, r#"{"dim":2,"mean":[0,0],"std":[1,0]}"#).unwrap();
        let e = NormStats::load(&p).unwrap_err().to_string();
        assert!(e.contains("bad.json") && e.contains("std[1]"), "{e}");
        let p = dir.path().join("bad.safetensors");
        std::fs::write(&p, b"not a safetensors file").unwrap();
        let e = NormStats::load(&p).unwrap_err();
        assert!(e.to_string().contains("bad.safetensors"), "{e}");
        let source = std::error::Error::source(&e).expect("the safetensors error is kept");
        assert!(source.downcast_ref::<safetensors::SafeTensorError>().is_some(), "{source:?}");
        let p = dir.path().join("bad2.json");
        std::fs::write(&p, "{ not json").unwrap();
        let e = NormStats::load(&p).unwrap_err();
        assert!(matches!(e, StatsError::Json { .. }) && e.to_string().contains("bad2.json"), "{e}");
        assert!(s.save(&dir.path().join("s.txt")).is_err());
        assert_eq!(NormStats::concat(&[&s, &s]).dim(), 6);
    }
}
