//! The prepared training cache: what `unigesture prepare` writes and every trainer reads.
//!
//! ```text
//! CACHE/meta.json                 CacheMeta: feature spec, dims, fps, split per take, style table
//! CACHE/takes/{take}.safetensors  "body" [T,453], "face" [T,51], "audio" [T,A]  (raw, 30 fps)
//! CACHE/stats/{body,face,audio}.json   NormStats of the train split (models::stats)
//! ```
//! All three arrays of a take have the same number of frames `T` (the parts are trimmed to the
//! shortest); the audio features are aligned to the motion frames by the front end
//! (align-corners interpolation). Arrays are stored raw; [`crate::dataset::CacheDataset`]
//! normalises them with the stats when it loads them.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unigesture_data::{Split, SplitScheme};
use unigesture_models::stats::NormStats;

use crate::arrays::{self, Matrix};
use crate::error::{Result, TrainError};

/// Bumped when the layout changes.
pub const CACHE_VERSION: u32 = 1;
pub const META_FILE: &str = "meta.json";

/// Feature widths of the cache.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    pub body: usize,
    pub face: usize,
    pub audio: usize,
}

/// One take of the cache.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakeEntry {
    pub id: String,
    pub speaker: u32,
    /// Index into [`CacheMeta::styles`].
    pub style: usize,
    pub split: Split,
    pub frames: usize,
    /// Relative to the cache folder.
    pub file: String,
    /// Frames dropped to make body, face and audio the same length (longest minus shortest).
    #[serde(default)]
    pub trimmed_frames: usize,
}

/// A take that could not be prepared, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedTake {
    pub id: String,
    pub reason: String,
}

/// `meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheMeta {
    pub version: u32,
    /// The `AudioFeatures` spec string (e.g. `"mel"`).
    pub audio_features: String,
    pub fps: f64,
    pub dims: Dims,
    pub split_scheme: SplitScheme,
    /// Style table: index -> speaker key `"{id}_{name}"` (sorted by speaker id).
    pub styles: Vec<String>,
    /// The 51 ARKit names in the face arrays' column order.
    pub face_names: Vec<String>,
    pub takes: Vec<TakeEntry>,
    #[serde(default)]
    pub skipped: Vec<SkippedTake>,
}

impl CacheMeta {
    pub fn read(dir: &Path) -> Result<CacheMeta> {
        let p = dir.join(META_FILE);
        if !p.is_file() {
            return Err(TrainError::cache(dir, "no meta.json: not a prepared cache (run `unigesture prepare`)"));
        }
        let meta: CacheMeta =
            serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
        if meta.version != CACHE_VERSION {
            return Err(TrainError::cache(dir, format!("cache version {} (this build reads {CACHE_VERSION}); prepare it again", meta.version)));
        }
        Ok(meta)
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).expect("meta serialises");
        unigesture_io::write_atomic(&dir.join(META_FILE), &json)?;
        Ok(())
    }

    pub fn n_styles(&self) -> usize {
        self.styles.len()
    }

    pub fn takes_of(&self, split: Split) -> impl Iterator<Item = &TakeEntry> {
        self.takes.iter().filter(move |t| t.split == split)
    }
}

/// Normalisation statistics of the three streams.
#[derive(Debug, Clone, PartialEq)]
pub struct CacheStats {
    pub body: NormStats,
    pub face: NormStats,
    pub audio: NormStats,
}

impl CacheStats {
    pub fn paths(dir: &Path) -> [PathBuf; 3] {
        let s = dir.join("stats");
        [s.join("body.json"), s.join("face.json"), s.join("audio.json")]
    }

    pub fn read(dir: &Path) -> Result<CacheStats> {
        let [b, f, a] = Self::paths(dir);
        let load = |p: &Path| NormStats::load(p).map_err(|e| TrainError::cache(p, e));
        Ok(CacheStats { body: load(&b)?, face: load(&f)?, audio: load(&a)? })
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        let [b, f, a] = Self::paths(dir);
        for (p, s) in [(b, &self.body), (f, &self.face), (a, &self.audio)] {
            s.save(&p).map_err(|e| TrainError::cache(&p, e))?;
        }
        Ok(())
    }

    /// Check the widths against `dims`.
    pub fn check(&self, dims: &Dims, origin: &Path) -> Result<()> {
        for (name, s, d) in [("body", &self.body, dims.body), ("face", &self.face, dims.face), ("audio", &self.audio, dims.audio)] {
            if s.dim() != d {
                return Err(TrainError::cache(origin, format!("{name} stats have {} dims, the cache has {d}", s.dim())));
            }
        }
        Ok(())
    }
}

/// The raw arrays of one take.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeArrays {
    pub body: Matrix,
    pub face: Matrix,
    pub audio: Matrix,
}

/// Header metadata keys of a take file.
pub const META_SPEC: &str = "audio_features";
pub const META_TAKE: &str = "take";

/// Read one take file and check it: the feature spec, the take id, the widths and that all
/// three arrays have the same frame count.
pub fn read_take(path: &Path, take_id: &str, spec: &str, dims: &Dims) -> Result<TakeArrays> {
    let mut f = arrays::read(path)?;
    let bad = |reason: String| TrainError::Arrays { path: path.into(), reason };
    match f.metadata.get(META_SPEC) {
        Some(s) if s == spec => {}
        Some(s) => return Err(bad(format!("prepared with audio features {s:?}, expected {spec:?}"))),
        None => return Err(bad("no audio-feature spec in the header".into())),
    }
    if f.metadata.get(META_TAKE).map(String::as_str) != Some(take_id) {
        return Err(bad(format!("holds take {:?}, expected {take_id:?}", f.metadata.get(META_TAKE))));
    }
    let body = f.take(path, "body", dims.body)?;
    let face = f.take(path, "face", dims.face)?;
    let audio = f.take(path, "audio", dims.audio)?;
    if body.rows != face.rows || body.rows != audio.rows || body.rows == 0 {
        return Err(bad(format!("frame counts differ or are zero: body {}, face {}, audio {}", body.rows, face.rows, audio.rows)));
    }
    Ok(TakeArrays { body, face, audio })
}
