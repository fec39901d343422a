//! Features on disk: a safetensors file format and a content-addressed cache.
//!
//! File format ([`write_features`] / [`read_features`]): one tensor `"features"`, F32,
//! shape `[frames, dim]`, row-major; metadata `fps` (decimal), `extractor` (spec string),
//! `format` = `"unigesture-features/1"`. Written atomically.
//!
//! Cache ([`FeatureCache`]): `DIR/<key>.safetensors` with `key` = hex SHA-256 of
//! `"unigesture-features-cache/1\0"`, the extractor name (u64 LE length + UTF-8), the sample
//! rate (u32 LE), `n_frames` (u64 LE), the sample count (u64 LE) and the samples as f32 LE
//! bytes. So a changed waveform, extractor, or frame count is a different entry; since
//! [`AudioFeatures::name`] includes a checkpoint's folder, replacing a checkpoint's weights
//! in place is NOT detected (clear the cache). An entry that cannot be read back or has the
//! wrong shape/extractor is treated as a miss and overwritten.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use sha2::{Digest, Sha256};
use unigesture_audio::Waveform;

use crate::{AudioFeatures, FeatureError, FeatureMatrix};

const FORMAT: &str = "unigesture-features/1";

/// Serialise `m` (see the module docs for the layout).
pub fn encode_features(m: &FeatureMatrix, extractor: &str) -> Result<Vec<u8>, safetensors::SafeTensorError> {
    let bytes: Vec<u8> = m.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    let view = TensorView::new(Dtype::F32, vec![m.frames, m.dim], &bytes)?;
    let meta: HashMap<String, String> = [
        ("fps".to_string(), format!("{}", m.fps)),
        ("extractor".to_string(), extractor.to_string()),
        ("format".to_string(), FORMAT.to_string()),
    ]
    .into_iter()
    .collect();
    safetensors::serialize([("features", view)], &Some(meta))
}

/// Why bytes are not a feature file ([`decode_features`]).
#[derive(Debug, thiserror::Error)]
pub enum FeatureFileError {
    #[error("not a safetensors file: {0}")]
    NotSafetensors(#[from] safetensors::SafeTensorError),
    #[error("no tensor named \"features\"")]
    NoFeatures,
    #[error("\"features\" is {dtype:?} {shape:?}, expected F32 [frames, dim]")]
    Layout { dtype: Dtype, shape: Vec<usize> },
    #[error("metadata lacks \"fps\"")]
    NoFps,
    #[error("metadata \"fps\" is {0:?}, not a number")]
    BadFps(String),
}

/// Parse what [`encode_features`] wrote: the matrix and the extractor name.
pub fn decode_features(bytes: &[u8]) -> Result<(FeatureMatrix, String), FeatureFileError> {
    let (_, meta) = SafeTensors::read_metadata(bytes)?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(bytes)?;
    let t = st.tensor("features").map_err(|_| FeatureFileError::NoFeatures)?;
    if t.dtype() != Dtype::F32 || t.shape().len() != 2 {
        return Err(FeatureFileError::Layout { dtype: t.dtype(), shape: t.shape().to_vec() });
    }
    let (frames, dim) = (t.shape()[0], t.shape()[1]);
    let data: Vec<f32> = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let fps = meta.get("fps").ok_or(FeatureFileError::NoFps)?;
    let fps: f64 = fps.parse().map_err(|_| FeatureFileError::BadFps(fps.clone()))?;
    let extractor = meta.get("extractor").cloned().unwrap_or_default();
    Ok((FeatureMatrix::new(fps, frames, dim, data), extractor))
}

/// Write `m` to `path` as safetensors (atomically).
pub fn write_features(path: &Path, m: &FeatureMatrix, extractor: &str) -> Result<(), FeatureError> {
    let bytes = encode_features(m, extractor).map_err(|source| FeatureError::Encode { path: path.to_path_buf(), source })?;
    unigesture_io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Read a file written by [`write_features`]: the matrix and the extractor name.
pub fn read_features(path: &Path) -> Result<(FeatureMatrix, String), FeatureError> {
    let bytes = unigesture_io::read(path)?;
    decode_features(&bytes).map_err(|source| FeatureError::File { path: path.to_path_buf(), source })
}

/// Content-addressed on-disk cache of extracted features (see the module docs).
pub struct FeatureCache {
    dir: PathBuf,
    hits: AtomicUsize,
    misses: AtomicUsize,
}

impl FeatureCache {
    /// A cache in `dir` (created on first write).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into(), hits: AtomicUsize::new(0), misses: AtomicUsize::new(0) }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The cache key (hex SHA-256) of this request.
    pub fn key(extractor: &str, wav: &Waveform, n_frames: usize) -> String {
        let mut h = Sha256::new();
        h.update(b"unigesture-features-cache/1\0");
        h.update((extractor.len() as u64).to_le_bytes());
        h.update(extractor.as_bytes());
        h.update(wav.sample_rate.to_le_bytes());
        h.update((n_frames as u64).to_le_bytes());
        h.update((wav.samples.len() as u64).to_le_bytes());
        let mut buf = Vec::with_capacity(4 * 4096);
        for chunk in wav.samples.chunks(4096) {
            buf.clear();
            buf.extend(chunk.iter().flat_map(|s| s.to_le_bytes()));
            h.update(&buf);
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Where the entry for this request lives.
    pub fn path_for(&self, extractor: &str, wav: &Waveform, n_frames: usize) -> PathBuf {
        self.dir.join(format!("{}.safetensors", Self::key(extractor, wav, n_frames)))
    }

    /// `fx.extract(wav, n_frames)`, from the cache when present, else computed and stored.
    pub fn get_or_compute(&self, fx: &dyn AudioFeatures, wav: &Waveform, n_frames: usize) -> Result<FeatureMatrix, FeatureError> {
        let name = fx.name();
        let path = self.path_for(&name, wav, n_frames);
        if let Ok(bytes) = std::fs::read(&path) {
            if let Ok((m, ext)) = decode_features(&bytes) {
                if ext == name && m.frames == n_frames && m.dim == fx.dim() {
                    self.hits.fetch_add(1, Ordering::Relaxed);
                    return Ok(m);
                }
            }
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        let m = fx.extract(wav, n_frames)?;
        write_features(&path, &m, &name)?;
        Ok(m)
    }

    /// (hits, misses) since this cache object was made.
    pub fn stats(&self) -> (usize, usize) {
        (self.hits.load(Ordering::Relaxed), self.misses.load(Ordering::Relaxed))
    }
}
