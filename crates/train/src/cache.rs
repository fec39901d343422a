//! The prepared training cache: what `unigesture prepare` writes and every trainer reads.
//!
//! ```text
//! CACHE/meta.json                 CacheMeta: feature spec, dims, fps, split per take, style table
//! CACHE/takes/{take}.safetensors  "body" [T,453], "face" [T,51], "audio" [T,A]  (raw f32, 30 fps)
//!                                 "wave" [N] i16: the take's 16 kHz mono waveform
//! CACHE/stats/{body,face,audio}.json   NormStats of the train split (models::stats)
//! ```
//! All three per-frame arrays of a take have the same number of frames `T` (the parts are
//! trimmed to the shortest); the audio features are aligned to the motion frames by the front
//! end (align-corners interpolation). Arrays are stored raw; [`crate::dataset::CacheDataset`]
//! normalises them with the stats when it loads them.
//!
//! The waveform (what a trainable encoder in front of the face generator reads, see
//! `tasks::face`) is the take's audio as loaded, trimmed to the common duration:
//! `N = round(T / fps · 16000)` samples, stored as 16-bit integers `round(32768 · x)` (clamped to
//! the i16 range) and read back as `v / 32768`, which is lossless for 16-bit PCM sources and
//! within 2⁻¹⁶ otherwise; half the size of f32 (a cache of mel features grows about 4×, one of
//! 1024-d features about 1.3×).

use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use unigesture_data::{Split, SplitScheme};
use unigesture_models::stats::NormStats;

use crate::arrays::Matrix;
use crate::error::{Result, TrainError};

/// Bumped when the layout changes.
/// 2: takes hold their waveform (`wave`); a version-1 cache is prepared again.
/// 3: speech-encoder features of "group"-norm (base) checkpoints are those of the whole take
/// (version 2 left the samples past the last full encoder frame out of the norm's statistics);
/// every take of an older cache is prepared again (the version is part of each take's source
/// fingerprint).
pub const CACHE_VERSION: u32 = 3;
pub const META_FILE: &str = "meta.json";

/// Feature widths of the cache.
pub use unigesture_models::bundle::Dims;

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
    /// Waveform samples at [`WAVE_RATE`] (the `wave` array).
    #[serde(default)]
    pub samples: usize,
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
        let meta: CacheMeta = serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))?;
        if meta.version != CACHE_VERSION {
            return Err(TrainError::cache(
                dir,
                format!("cache version {} (this build reads {CACHE_VERSION}); prepare it again", meta.version),
            ));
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
        let load = |p: &Path| NormStats::load(p).map_err(|source| TrainError::Stats { what: "cache", path: p.into(), source });
        Ok(CacheStats { body: load(&b)?, face: load(&f)?, audio: load(&a)? })
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        let [b, f, a] = Self::paths(dir);
        for (p, s) in [(b, &self.body), (f, &self.face), (a, &self.audio)] {
            s.save(&p).map_err(|source| TrainError::Stats { what: "cache", path: p.clone(), source })?;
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
    /// The waveform at [`WAVE_RATE`], as stored (i16 levels, see the module docs).
    pub wave: Vec<i16>,
}

/// Header metadata keys of a take file.
pub const META_SPEC: &str = "audio_features";
pub const META_TAKE: &str = "take";
/// Name of the waveform array and its sample rate.
pub const WAVE_KEY: &str = "wave";
pub const WAVE_RATE: u32 = 16_000;

/// Samples `[-1, 1]` → stored levels `round(32768 · x)`, clamped to the i16 range.
pub fn wave_to_i16(x: &[f32]) -> Vec<i16> {
    x.iter().map(|&v| (v * 32768.0).round().clamp(-32768.0, 32767.0) as i16).collect()
}

/// Stored level → sample (`v / 32768`).
pub fn i16_to_sample(v: i16) -> f32 {
    v as f32 / 32768.0
}

/// Write one take file: the three matrices as 2-D F32, the waveform as 1-D I16, and the
/// header `metadata` (feature spec, take id, and what `prepare` adds).
pub fn write_take(path: &Path, a: &TakeArrays, metadata: &std::collections::BTreeMap<String, String>) -> Result<()> {
    use safetensors::tensor::TensorView;
    let f32_bytes = |m: &Matrix| m.data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
    let mats = [("body", &a.body), ("face", &a.face), ("audio", &a.audio)];
    let bytes: Vec<(&str, Vec<u8>, Vec<usize>, safetensors::Dtype)> = mats
        .iter()
        .map(|(k, m)| (*k, f32_bytes(m), vec![m.rows, m.cols], safetensors::Dtype::F32))
        .chain(std::iter::once((
            WAVE_KEY,
            a.wave.iter().flat_map(|v| v.to_le_bytes()).collect(),
            vec![a.wave.len()],
            safetensors::Dtype::I16,
        )))
        .collect();
    let views: Vec<(String, TensorView<'_>)> =
        bytes.iter().map(|(k, b, s, d)| (k.to_string(), TensorView::new(*d, s.clone(), b).expect("shape matches bytes"))).collect();
    let meta: std::collections::HashMap<String, String> = metadata.clone().into_iter().collect();
    let out = safetensors::serialize(views, &Some(meta)).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "cannot serialise",
        source,
    })?;
    unigesture_io::write_atomic(path, &out)?;
    Ok(())
}

/// Name of the file a derived cache ([`write_derived`]) records its origin in.
pub const DERIVED_FILE: &str = "derived.json";

/// Write a cache derived from the cache at `src` into `out`: the takes of `splits`, each with its
/// body and face replaced by what `motion` returns for it (raw, `frames × dims.body` and
/// `frames × dims.face`, e.g. a model's own output for the take: the rollouts the VQ-VAE fusion
/// can train on, `tasks::vqvae`), its audio features and waveform kept. The meta (style table,
/// splits, frame counts) and the normalisation stats are the source's, so a window of the
/// derived cache normalises exactly as the same window of the source and the two line up take
/// by take, frame by frame. `about` (what made the motion) is written to `out/derived.json`
/// together with the source's path. The cache is written into a sibling folder and renamed onto
/// `out` when complete, so an error leaves an earlier derived cache at `out` as it was (the
/// sibling folder of a killed run is removed by the next); an `out` that holds anything but a
/// derived cache is refused. A take's error names it.
pub fn write_derived(
    src: &Path,
    out: &Path,
    splits: &[Split],
    about: serde_json::Value,
    mut motion: impl FnMut(&TakeEntry, &TakeArrays) -> std::result::Result<(Matrix, Matrix), crate::error::BoxError>,
) -> Result<CacheMeta> {
    let meta = CacheMeta::read(src)?;
    let stats = CacheStats::read(src)?;
    if out == src || (out.exists() && out.canonicalize().ok() == src.canonicalize().ok()) {
        return Err(TrainError::cache(out, "a derived cache cannot replace its source"));
    }
    let is_empty = |d: &Path| std::fs::read_dir(d).map(|mut e| e.next().is_none()).unwrap_or(false);
    if out.exists() && !out.join(DERIVED_FILE).is_file() && !is_empty(out) {
        return Err(TrainError::cache(out, "exists and is not a derived cache: choose a new folder"));
    }
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "derived".into());
    let tmp = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    remove_stale_partials(out, &name);
    let r = derive_into(src, &meta, &stats, &tmp, splits, about, &mut motion).and_then(|derived| {
        if out.exists() {
            std::fs::remove_dir_all(out).map_err(|e| unigesture_io::IoError::new(out, e))?;
        }
        std::fs::rename(&tmp, out).map_err(|e| unigesture_io::IoError::new(out, e))?;
        Ok(derived)
    });
    if r.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    r
}

/// Remove the `.{name}.partial-PID` folders beside `out` of runs that were killed (their process
/// is gone; Linux's /proc tells; elsewhere nothing is removed).
fn remove_stale_partials(out: &Path, name: &str) {
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let prefix = format!(".{name}.partial-");
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let pid = file.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok());
        if pid.is_some_and(|p| p != std::process::id() && Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{p}")).exists()) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

fn derive_into(
    src: &Path,
    meta: &CacheMeta,
    stats: &CacheStats,
    out: &Path,
    splits: &[Split],
    about: serde_json::Value,
    motion: &mut impl FnMut(&TakeEntry, &TakeArrays) -> std::result::Result<(Matrix, Matrix), crate::error::BoxError>,
) -> Result<CacheMeta> {
    let mut derived = CacheMeta { takes: Vec::new(), ..meta.clone() };
    for t in meta.takes.iter().filter(|t| splits.contains(&t.split)) {
        let path = src.join(&t.file);
        let (arrays, md) = read_take(&path, &t.id, &meta.audio_features, &meta.dims)?;
        let (body, face) =
            motion(t, &arrays).map_err(|source| TrainError::Dataset { what: format!("take {} ({})", t.id, path.display()), source })?;
        let want = |m: &Matrix, cols: usize, what: &str| match (m.rows, m.cols) {
            (r, c) if r == t.frames && c == cols => Ok(()),
            (r, c) => Err(TrainError::Dataset {
                what: format!("take {} ({})", t.id, path.display()),
                source: format!("derived {what} is {r} × {c}, the take has {} frames × {cols}", t.frames).into(),
            }),
        };
        want(&body, meta.dims.body, "body")?;
        want(&face, meta.dims.face, "face")?;
        if let Some(i) = body.data.iter().chain(&face.data).position(|v| !v.is_finite()) {
            return Err(TrainError::Dataset {
                what: format!("take {} ({})", t.id, path.display()),
                source: format!("derived motion has a non-finite value (value {i})").into(),
            });
        }
        let file = out.join(&t.file);
        if let Some(dir) = file.parent() {
            std::fs::create_dir_all(dir).map_err(|e| unigesture_io::IoError::new(dir, e))?;
        }
        write_take(&file, &TakeArrays { body, face, ..arrays }, &md)?;
        derived.takes.push(t.clone());
    }
    if derived.takes.is_empty() {
        return Err(TrainError::cache(src, format!("no take in the splits {splits:?} to derive from")));
    }
    std::fs::create_dir_all(out.join("stats")).map_err(|e| unigesture_io::IoError::new(out, e))?;
    stats.write(out)?;
    let origin = serde_json::json!({ "source": src.display().to_string(), "splits": splits, "motion": about });
    unigesture_io::write_atomic(&out.join(DERIVED_FILE), &serde_json::to_vec_pretty(&origin).expect("json"))?;
    derived.write(out)?;
    Ok(derived)
}

/// Read one take file and check it: the feature spec, the take id, the widths, that all
/// three matrices have the same frame count and that the waveform is there. Returns the
/// arrays and the header metadata.
pub fn read_take(path: &Path, take_id: &str, spec: &str, dims: &Dims) -> Result<(TakeArrays, BTreeMap<String, String>)> {
    let bytes = unigesture_io::read(path)?;
    let bad = |reason: String| TrainError::Arrays { path: path.into(), reason };
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let md: BTreeMap<String, String> = header.metadata().clone().unwrap_or_default().into_iter().collect();
    match md.get(META_SPEC) {
        Some(s) if s == spec => {}
        Some(s) => return Err(bad(format!("prepared with audio features {s:?}, expected {spec:?}"))),
        None => return Err(bad("no audio-feature spec in the header".into())),
    }
    if md.get(META_TAKE).map(String::as_str) != Some(take_id) {
        return Err(bad(format!("holds take {:?}, expected {take_id:?}", md.get(META_TAKE))));
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let matrix = |name: &str, cols: usize| -> Result<Matrix> {
        let v = st.tensor(name).map_err(|_| bad(format!("no tensor named {name:?}")))?;
        match (v.dtype(), v.shape()) {
            (Dtype::F32, [r, c]) if *c == cols => {
                let data = v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
                Ok(Matrix::new(*r, *c, data))
            }
            (d, s) => Err(bad(format!("tensor {name:?} is {d:?} {s:?}, expected F32 [frames, {cols}]"))),
        }
    };
    let body = matrix("body", dims.body)?;
    let face = matrix("face", dims.face)?;
    let audio = matrix("audio", dims.audio)?;
    if body.rows != face.rows || body.rows != audio.rows || body.rows == 0 {
        return Err(bad(format!("frame counts differ or are zero: body {}, face {}, audio {}", body.rows, face.rows, audio.rows)));
    }
    let w = st.tensor(WAVE_KEY).map_err(|_| bad(format!("no tensor named {WAVE_KEY:?} (prepared by an older version)")))?;
    if w.dtype() != Dtype::I16 || w.shape().len() != 1 || w.shape()[0] == 0 {
        return Err(bad(format!("tensor {WAVE_KEY:?} is {:?} {:?}, expected I16 [samples]", w.dtype(), w.shape())));
    }
    let wave = w.data().chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]])).collect();
    Ok((TakeArrays { body, face, audio, wave }, md))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_corrupt_take_file_keeps_the_safetensors_error_as_the_source() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("take.safetensors");
        std::fs::write(&p, b"not a safetensors file at all").unwrap();
        let e = read_take(&p, "take", "mel", &Dims { body: 3, face: 2, audio: 1 }).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("take.safetensors") && msg.contains("not a safetensors file"), "{msg}");
        let source = std::error::Error::source(&e).expect("the safetensors error is kept");
        assert!(source.downcast_ref::<safetensors::SafeTensorError>().is_some(), "{source:?}");
    }
}
