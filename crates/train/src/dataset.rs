//! Training windows over a prepared cache.
//!
//! [`CacheDataset::open`] loads every take of the cache into memory, normalised with the
//! train-split stats (`x̃ = (x − μ)/σ`). Windows are `(take, start)` references:
//! - [`CacheDataset::windows`]`(split, len, stride)`: starts `0, stride, 2·stride, …` with
//!   `start + len ≤ frames` (face and VQ-VAE windows);
//! - [`CacheDataset::pair_windows`]`(split, n, n_seed, stride)`: consecutive pairs as the
//!   sampler chains chunks — previous window `[s, s+n)`, current `[s+h, s+h+n)`, `h = n − n_seed`
//!   (requires `s + h + n ≤ frames`); the current window's seed is its own first `n_seed`
//!   frames, which are the previous window's last `n_seed` (the body trainer's Transformer-XL
//!   memory comes from the previous window).
//! The order within an epoch is the trainer's business (it permutes window indices).

use std::path::{Path, PathBuf};

use unigesture_data::Split;

use crate::arrays::Matrix;
use crate::cache::{read_take, CacheMeta, CacheStats};
use crate::error::{Result, TrainError};

/// One take in memory, normalised.
#[derive(Debug, Clone)]
pub struct CachedTake {
    pub id: String,
    pub split: Split,
    pub style: usize,
    pub body: Matrix,
    pub face: Matrix,
    pub audio: Matrix,
}

impl CachedTake {
    pub fn frames(&self) -> usize {
        self.body.rows
    }
}

/// A window of `len` frames of take `take` (index into [`CacheDataset::takes`]) from `start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub take: usize,
    pub start: usize,
}

/// The prepared cache in memory.
#[derive(Debug, Clone)]
pub struct CacheDataset {
    pub dir: PathBuf,
    pub meta: CacheMeta,
    pub stats: CacheStats,
    pub takes: Vec<CachedTake>,
}

fn normalise(m: &mut Matrix, s: &unigesture_models::stats::NormStats, path: &Path) -> Result<()> {
    s.normalise(&mut m.data).map_err(|e| TrainError::cache(path, e))
}

impl CacheDataset {
    /// Load the cache at `dir` (meta, stats, every take; all checked).
    pub fn open(dir: &Path) -> Result<CacheDataset> {
        Self::open_splits(dir, &Split::ALL)
    }

    /// Load only the takes of `splits` (e.g. train + val for training).
    pub fn open_splits(dir: &Path, splits: &[Split]) -> Result<CacheDataset> {
        let meta = CacheMeta::read(dir)?;
        let stats = CacheStats::read(dir)?;
        stats.check(&meta.dims, &dir.join("stats"))?;
        let mut takes = Vec::new();
        for t in meta.takes.iter().filter(|t| splits.contains(&t.split)) {
            let path = dir.join(&t.file);
            let mut a = read_take(&path, &t.id, &meta.audio_features, &meta.dims)?;
            if a.body.rows != t.frames {
                return Err(TrainError::cache(&path, format!("has {} frames, meta.json says {}", a.body.rows, t.frames)));
            }
            normalise(&mut a.body, &stats.body, &path)?;
            normalise(&mut a.face, &stats.face, &path)?;
            normalise(&mut a.audio, &stats.audio, &path)?;
            takes.push(CachedTake { id: t.id.clone(), split: t.split, style: t.style, body: a.body, face: a.face, audio: a.audio });
        }
        Ok(CacheDataset { dir: dir.to_path_buf(), meta, stats, takes })
    }

    pub fn n_styles(&self) -> usize {
        self.meta.n_styles()
    }

    /// Windows of `len` frames every `stride` frames over the takes of `split`.
    pub fn windows(&self, split: Split, len: usize, stride: usize) -> Vec<Window> {
        let stride = stride.max(1);
        let mut out = Vec::new();
        for (i, t) in self.takes.iter().enumerate().filter(|(_, t)| t.split == split) {
            let mut s = 0;
            while len > 0 && s + len <= t.frames() {
                out.push(Window { take: i, start: s });
                s += stride;
            }
        }
        out
    }

    /// Consecutive window pairs (module docs); the returned start is the previous window's.
    pub fn pair_windows(&self, split: Split, n: usize, n_seed: usize, stride: usize) -> Vec<Window> {
        let h = n.saturating_sub(n_seed);
        self.windows(split, n + h, stride)
    }

    /// Rows `[start, start+len)` of a stream of every window, stacked `[B, len, dim]`.
    pub fn stack(&self, windows: &[Window], len: usize, offset: usize, pick: impl Fn(&CachedTake) -> &Matrix) -> Vec<f32> {
        let mut out = Vec::new();
        for w in windows {
            out.extend_from_slice(pick(&self.takes[w.take]).rows_slice(w.start + offset, len));
        }
        out
    }

    /// Style index of every window.
    pub fn styles(&self, windows: &[Window]) -> Vec<usize> {
        windows.iter().map(|w| self.takes[w.take].style).collect()
    }

    /// Number of frames of a split.
    pub fn frames(&self, split: Split) -> usize {
        self.takes.iter().filter(|t| t.split == split).map(|t| t.frames()).sum()
    }
}
