//! Training windows over a prepared cache.
//!
//! [`CacheDataset::open`] memory-maps every take of the cache; windows are read on demand and
//! normalised with the train-split stats (`x̃ = (x − μ)/σ`). Windows are `(take, start)` references:
//! - [`CacheDataset::windows`]`(split, len, stride)`: starts `0, stride, 2·stride, …` with
//!   `start + len ≤ frames` (face and VQ-VAE windows);
//! - [`CacheDataset::pair_windows`]`(split, n, n_seed, stride)`: consecutive pairs as the
//!   sampler chains chunks — previous window `[s, s+n)`, current `[s+h, s+h+n)`, `h = n − n_seed`
//!   (requires `s + h + n ≤ frames`); the current window's seed is its own first `n_seed`
//!   frames, which are the previous window's last `n_seed` (the body trainer's Transformer-XL
//!   memory comes from the previous window).
//! - [`CacheDataset::stack_wave`]`(windows, len)`: the 16 kHz waveform under each window, for a
//!   trainable encoder. A window of `T` frames at `fps` from frame `s` covers the samples
//!   `[a, a + L)` with `a = round(s · 16000 / fps)` and `L = round(T · 16000 / fps)` (one length
//!   for every window, so they stack; `L` is within a sample of `round((s+T)·16000/fps) − a`);
//!   samples past the take's end (at most one, at its last window) read as 0.
//!
//! The order within an epoch is the trainer's business (it permutes window indices).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use memmap2::Mmap;
use safetensors::{Dtype, SafeTensors};
use unigesture_data::Split;
use unigesture_models::face::N_EMOTIONS;
use unigesture_models::stats::NormStats;

use crate::cache::{i16_to_sample, CacheMeta, CacheStats, META_SPEC, META_TAKE, WAVE_KEY, WAVE_RATE};
use crate::error::{Result, TrainError};

/// One of the three per-frame streams of a take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Body,
    Face,
    Audio,
}

impl Stream {
    pub const ALL: [Stream; 3] = [Stream::Body, Stream::Face, Stream::Audio];
    pub fn name(self) -> &'static str {
        match self {
            Stream::Body => "body",
            Stream::Face => "face",
            Stream::Audio => "audio",
        }
    }
    fn index(self) -> usize {
        self as usize
    }
}

/// One take of the cache: its file memory-mapped, streams located (not copied).
///
/// Memory mapping keeps a full BEAT cache (hours of 453 + 51 + up to 1024 values per frame)
/// out of the process's heap: the OS pages in what the windows touch. `prepare` replaces files
/// by rename, so a mapped file is never modified in place while a trainer reads it.
#[derive(Debug, Clone)]
pub struct CachedTake {
    pub id: String,
    pub split: Split,
    pub style: usize,
    /// BEAT emotion class of the take (SPEC §2; [`take_emotion`]), `None` where its name is not
    /// a BEAT take name.
    pub emotion: Option<usize>,
    pub frames: usize,
    map: Arc<Mmap>,
    /// Byte offset and width of each stream.
    streams: [(usize, usize); 3],
    /// Byte offset and sample count of the waveform.
    wave: (usize, usize),
}

impl CachedTake {
    pub fn frames(&self) -> usize {
        self.frames
    }

    pub fn dim(&self, s: Stream) -> usize {
        self.streams[s.index()].1
    }

    /// Raw (not normalised) rows `[start, start+len)` of stream `s`, appended to `out`.
    pub fn raw_rows_into(&self, s: Stream, start: usize, len: usize, out: &mut Vec<f32>) {
        let (off, dim) = self.streams[s.index()];
        assert!(start + len <= self.frames, "rows {start}+{len} of a {}-frame take", self.frames);
        let bytes = &self.map[off + start * dim * 4..off + (start + len) * dim * 4];
        out.extend(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
    }

    /// Waveform samples at 16 kHz.
    pub fn samples(&self) -> usize {
        self.wave.1
    }

    /// Waveform samples `[start, start+len)` (in [-1, 1]) appended to `out`; samples past the
    /// end read as 0.
    pub fn wave_into(&self, start: usize, len: usize, out: &mut Vec<f32>) {
        let (off, n) = self.wave;
        let a = start.min(n);
        let b = (start + len).min(n);
        let bytes = &self.map[off + a * 2..off + b * 2];
        out.extend(bytes.chunks_exact(2).map(|c| i16_to_sample(i16::from_le_bytes([c[0], c[1]]))));
        out.resize(out.len() + (len - (b - a)), 0.0);
    }

    /// All raw rows of stream `s`.
    pub fn raw(&self, s: Stream) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.frames * self.dim(s));
        self.raw_rows_into(s, 0, self.frames, &mut v);
        v
    }
}

/// A window of `len` frames of take `take` (index into [`CacheDataset::takes`]) from `start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub take: usize,
    pub start: usize,
}

/// The prepared cache, ready to serve windows.
#[derive(Debug, Clone)]
pub struct CacheDataset {
    pub dir: PathBuf,
    pub meta: CacheMeta,
    pub stats: CacheStats,
    pub takes: Vec<CachedTake>,
}

type Located = (Arc<Mmap>, [(usize, usize); 3], (usize, usize));

fn map_take(path: &Path, id: &str, spec: &str, frames: usize, samples: usize, dims: [usize; 3]) -> Result<Located> {
    let bad = |reason: String| TrainError::Arrays { path: path.into(), reason };
    let file = File::open(path).map_err(|e| unigesture_io::IoError::new(path, e))?;
    // SAFETY: cache files are only ever replaced by rename (unigesture_io::write_atomic), never
    // written in place, so the mapped bytes do not change under us.
    let map = unsafe { Mmap::map(&file) }.map_err(|e| unigesture_io::IoError::new(path, e))?;
    let (_, header) = SafeTensors::read_metadata(&map).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let md = header.metadata().clone().unwrap_or_default();
    if md.get(META_SPEC).map(String::as_str) != Some(spec) {
        return Err(bad(format!("prepared with audio features {:?}, the cache says {spec:?}", md.get(META_SPEC))));
    }
    if md.get(META_TAKE).map(String::as_str) != Some(id) {
        return Err(bad(format!("holds take {:?}, expected {id:?}", md.get(META_TAKE))));
    }
    let st = SafeTensors::deserialize(&map).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let mut streams = [(0, 0); 3];
    for s in Stream::ALL {
        let v = st.tensor(s.name()).map_err(|_| bad(format!("no tensor named {:?}", s.name())))?;
        let want = [frames, dims[s.index()]];
        if v.dtype() != Dtype::F32 || v.shape() != want {
            return Err(bad(format!("tensor {:?} is {:?} {:?}, expected F32 {want:?}", s.name(), v.dtype(), v.shape())));
        }
        streams[s.index()] = (v.data().as_ptr() as usize - map.as_ptr() as usize, want[1]);
    }
    let w = st.tensor(WAVE_KEY).map_err(|_| bad(format!("no tensor named {WAVE_KEY:?}")))?;
    if w.dtype() != Dtype::I16 || w.shape() != [samples] {
        return Err(bad(format!("tensor {WAVE_KEY:?} is {:?} {:?}, expected I16 [{samples}]", w.dtype(), w.shape())));
    }
    let wave = (w.data().as_ptr() as usize - map.as_ptr() as usize, samples);
    drop(st);
    Ok((Arc::new(map), streams, wave))
}

/// The emotion class of a take name ([`unigesture_data::TakeId::emotion_class`]); `None` for a
/// name that is not a BEAT take name.
pub fn take_emotion(id: &str) -> Option<usize> {
    unigesture_data::TakeId::parse(id).ok().map(|t| t.emotion_class())
}

impl CacheDataset {
    /// Open the cache at `dir` (meta, stats, every take's header checked).
    pub fn open(dir: &Path) -> Result<CacheDataset> {
        Self::open_splits(dir, &Split::ALL)
    }

    /// Open only the takes of `splits` (e.g. train + val for training).
    pub fn open_splits(dir: &Path, splits: &[Split]) -> Result<CacheDataset> {
        let meta = CacheMeta::read(dir)?;
        let stats = CacheStats::read(dir)?;
        stats.check(&meta.dims, &dir.join("stats"))?;
        let dims = [meta.dims.body, meta.dims.face, meta.dims.audio];
        let mut takes = Vec::new();
        for t in meta.takes.iter().filter(|t| splits.contains(&t.split)) {
            let path = dir.join(&t.file);
            let (map, streams, wave) = map_take(&path, &t.id, &meta.audio_features, t.frames, t.samples, dims)?;
            let emotion = take_emotion(&t.id);
            takes.push(CachedTake { id: t.id.clone(), split: t.split, style: t.style, emotion, frames: t.frames, map, streams, wave });
        }
        Ok(CacheDataset { dir: dir.to_path_buf(), meta, stats, takes })
    }

    pub fn n_styles(&self) -> usize {
        self.meta.n_styles()
    }

    pub fn stats_of(&self, s: Stream) -> &NormStats {
        match s {
            Stream::Body => &self.stats.body,
            Stream::Face => &self.stats.face,
            Stream::Audio => &self.stats.audio,
        }
    }

    /// Normalised rows `[start, start+len)` of stream `s` of take `take`.
    pub fn rows(&self, take: usize, s: Stream, start: usize, len: usize) -> Vec<f32> {
        let mut v = Vec::with_capacity(len * self.takes[take].dim(s));
        self.takes[take].raw_rows_into(s, start, len, &mut v);
        self.stats_of(s).normalise(&mut v).expect("stats width checked at open");
        v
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

    /// Normalised rows `[start+offset, start+offset+len)` of stream `s` of every window,
    /// stacked `[B, len, dim]`.
    pub fn stack(&self, windows: &[Window], len: usize, offset: usize, s: Stream) -> Vec<f32> {
        let mut out = Vec::new();
        for w in windows {
            self.takes[w.take].raw_rows_into(s, w.start + offset, len, &mut out);
        }
        self.stats_of(s).normalise(&mut out).expect("stats width checked at open");
        out
    }

    /// The waveform span of a window from frame `start` of `len` frames: `(first sample,
    /// samples)` (module docs).
    pub fn wave_span(&self, start: usize, len: usize) -> (usize, usize) {
        let per_frame = WAVE_RATE as f64 / self.meta.fps;
        ((start as f64 * per_frame).round() as usize, (len as f64 * per_frame).round() as usize)
    }

    /// The waveform under every window of `len` frames, stacked `[B, L]` row-major; returns the
    /// samples and `L` (module docs).
    pub fn stack_wave(&self, windows: &[Window], len: usize) -> (Vec<f32>, usize) {
        let l = self.wave_span(0, len).1;
        let mut out = Vec::with_capacity(windows.len() * l);
        for w in windows {
            let (a, _) = self.wave_span(w.start, len);
            self.takes[w.take].wave_into(a, l, &mut out);
        }
        (out, l)
    }

    /// Style index of every window.
    pub fn styles(&self, windows: &[Window]) -> Vec<usize> {
        windows.iter().map(|w| self.takes[w.take].style).collect()
    }

    /// Emotion class of every window's take, for a network with emotions in its style code
    /// (`model.n_emotions > 0`; call [`Self::check_emotions`] first: a take without one reads
    /// as neutral here).
    pub fn emotions(&self, windows: &[Window]) -> Vec<usize> {
        windows.iter().map(|w| self.takes[w.take].emotion.unwrap_or(0)).collect()
    }

    /// For a network with `n_emotions` emotion classes in its style code: 0 (none) is always
    /// fine; otherwise it must be BEAT's 8 and every take must have an emotion class (its name is
    /// a BEAT take name), or an error naming the first that has none.
    pub fn check_emotions(&self, n_emotions: usize) -> Result<()> {
        if n_emotions == 0 {
            return Ok(());
        }
        if n_emotions != N_EMOTIONS {
            return Err(TrainError::Config {
                source_name: "model.n_emotions".into(),
                reason: format!("{n_emotions}: a style code's emotions are BEAT's {N_EMOTIONS} (or 0 for none)"),
            });
        }
        match self.takes.iter().find(|t| t.emotion.is_none()) {
            None => Ok(()),
            Some(t) => Err(TrainError::Cache {
                path: self.dir.clone(),
                reason: format!(
                    "take {:?} is not named as a BEAT take ({{spk}}_{{name}}_{{type}}_{{start}}_{{end}}), so it has no emotion class for a model with emotion styles",
                    t.id
                ),
            }),
        }
    }

    /// Number of frames of a split.
    pub fn frames(&self, split: Split) -> usize {
        self.takes.iter().filter(|t| t.split == split).map(|t| t.frames()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arrays::Matrix;
    use crate::cache::{CacheMeta, Dims, TakeArrays, TakeEntry, CACHE_VERSION};
    use std::collections::BTreeMap;

    /// A cache of one train take (frames 0..n, value = frame index in every column; waveform
    /// sample i = level i mod 1000) and identity-ish stats.
    fn cache(dir: &Path, n: usize) {
        let dims = Dims { body: 3, face: 2, audio: 1 };
        let col = |d: usize| Matrix::new(n, d, (0..n * d).map(|i| (i / d) as f32).collect());
        let samples = (n as f64 / 30.0 * 16000.0).round() as usize;
        let arrays = TakeArrays { body: col(3), face: col(2), audio: col(1), wave: (0..samples).map(|i| (i % 1000) as i16).collect() };
        let mut h = BTreeMap::new();
        h.insert(META_SPEC.to_string(), "x".to_string());
        h.insert(META_TAKE.to_string(), "1_wayne_0_9_9".to_string());
        crate::cache::write_take(&dir.join("takes/t.safetensors"), &arrays, &h).unwrap();
        let meta = CacheMeta {
            version: CACHE_VERSION,
            audio_features: "x".into(),
            fps: 30.0,
            dims,
            split_scheme: Default::default(),
            styles: vec!["1_wayne".into()],
            face_names: vec![],
            takes: vec![TakeEntry {
                id: "1_wayne_0_9_9".into(),
                speaker: 1,
                style: 0,
                split: Split::Train,
                frames: n,
                file: "takes/t.safetensors".into(),
                trimmed_frames: 0,
                samples,
            }],
            skipped: vec![],
        };
        meta.write(dir).unwrap();
        let s = |d: usize| NormStats { mean: vec![1.0; d], std: vec![2.0; d], count: n as u64 };
        CacheStats { body: s(3), face: s(2), audio: s(1) }.write(dir).unwrap();
    }

    #[test]
    fn wave_windows_follow_the_frame_mapping() {
        let dir = tempfile::tempdir().unwrap();
        cache(dir.path(), 50); // 26667 samples
        let ds = CacheDataset::open(dir.path()).unwrap();
        assert_eq!(ds.takes[0].samples(), 26_667);
        // 3 frames at 30 fps = 1600 samples; frame 7 starts at round(7 · 533.33) = 3733
        assert_eq!(ds.wave_span(7, 3), (3733, 1600));
        let w = [Window { take: 0, start: 7 }, Window { take: 0, start: 47 }];
        let (x, l) = ds.stack_wave(&w, 3);
        assert_eq!((x.len(), l), (3200, 1600));
        assert_eq!(x[0], i16_to_sample(733));
        assert_eq!(x[1599], i16_to_sample(((3733 + 1599) % 1000) as i16));
        // the last window [25067, 26667) ends exactly at the take's end; one sample further is 0
        assert_eq!(x[1600], i16_to_sample((25_067 % 1000) as i16));
        assert_eq!(x[3199], i16_to_sample((26_666 % 1000) as i16));
        let mut tail = Vec::new();
        ds.takes[0].wave_into(26_666, 3, &mut tail);
        assert_eq!(tail, vec![i16_to_sample(666), 0.0, 0.0]);
    }

    #[test]
    fn windows_pairs_and_normalisation() {
        let dir = tempfile::tempdir().unwrap();
        cache(dir.path(), 50);
        let ds = CacheDataset::open(dir.path()).unwrap();
        let w = ds.windows(Split::Train, 20, 10);
        assert_eq!(w.iter().map(|w| w.start).collect::<Vec<_>>(), vec![0, 10, 20, 30]);
        assert!(ds.windows(Split::Val, 20, 10).is_empty());
        // Pairs: previous [s, s+24), current [s+20, s+44): need s+44 <= 50.
        let p = ds.pair_windows(Split::Train, 24, 4, 3);
        assert_eq!(p.iter().map(|w| w.start).collect::<Vec<_>>(), vec![0, 3, 6]);
        // Offset rows, normalised (x - 1) / 2.
        let b = ds.stack(&p[1..2], 2, 20, Stream::Face);
        assert_eq!(b, vec![11.0, 11.0, 11.5, 11.5]);
        assert_eq!(ds.takes[0].raw(Stream::Audio)[49], 49.0);
        assert_eq!(ds.styles(&p), vec![0, 0, 0]);
    }

    #[test]
    fn emotion_classes_from_take_names() {
        assert_eq!(N_EMOTIONS, unigesture_data::Emotion::ALL.len(), "a style code's emotions are BEAT's");
        // speech ids by block (SPEC §2), conversations and ids past the blocks neutral
        let cases = [("2_scott_0_9_9", 0), ("2_scott_0_66_66", 1), ("2_scott_0_73_73", 2), ("2_scott_0_86_86", 3)];
        for (id, class) in cases.into_iter().chain([("2_scott_0_88_88", 4), ("2_scott_0_95_95", 5), ("2_scott_0_110_110", 6)]) {
            assert_eq!(take_emotion(id), Some(class), "{id}");
        }
        assert_eq!(take_emotion("2_scott_0_118_118"), Some(7));
        assert_eq!((take_emotion("2_scott_1_3_3"), take_emotion("2_scott_0_119_119")), (Some(0), Some(0)));
        assert_eq!(take_emotion("my_recording"), None);

        let dir = tempfile::tempdir().unwrap();
        cache(dir.path(), 50);
        let mut ds = CacheDataset::open(dir.path()).unwrap();
        assert_eq!(ds.emotions(&[Window { take: 0, start: 0 }]), vec![0]);
        ds.check_emotions(0).unwrap();
        ds.check_emotions(N_EMOTIONS).unwrap();
        let e = ds.check_emotions(3).unwrap_err().to_string();
        assert!(e.contains("model.n_emotions") && e.contains("BEAT's 8"), "{e}");
        ds.takes[0].emotion = None;
        ds.check_emotions(0).unwrap();
        let e = ds.check_emotions(N_EMOTIONS).unwrap_err().to_string();
        assert!(e.contains("1_wayne_0_9_9") && e.contains("not named as a BEAT take"), "{e}");
    }

    #[test]
    fn damaged_cache_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        cache(dir.path(), 10);
        let mut meta = CacheMeta::read(dir.path()).unwrap();
        meta.takes[0].frames = 11;
        meta.write(dir.path()).unwrap();
        let e = CacheDataset::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("t.safetensors") && e.contains("[11, 3]"), "{e}");
        std::fs::remove_file(dir.path().join("stats/face.json")).unwrap();
        let e = CacheDataset::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("face.json"), "{e}");
        let e = CacheDataset::open(&dir.path().join("nope")).unwrap_err().to_string();
        assert!(e.contains("not a prepared cache"), "{e}");
    }

    #[test]
    fn a_derived_cache_lines_up_with_its_source_and_bad_motion_is_named() {
        use crate::cache::write_derived;
        let dir = tempfile::tempdir().unwrap();
        let (src, out) = (dir.path().join("src"), dir.path().join("out"));
        cache(&src, 20);
        let shift = |_: &TakeEntry, a: &TakeArrays| -> std::result::Result<(Matrix, Matrix), crate::error::BoxError> {
            let mut body = a.body.clone();
            body.data.iter_mut().for_each(|v| *v += 100.0);
            Ok((body, a.face.clone()))
        };
        let meta = write_derived(&src, &out, &[Split::Train], serde_json::json!("shifted"), shift).unwrap();
        assert_eq!(meta, CacheMeta::read(&src).unwrap());
        let (a, b) = (CacheDataset::open(&src).unwrap(), CacheDataset::open(&out).unwrap());
        assert_eq!(a.stats, b.stats);
        let w = [Window { take: 0, start: 5 }];
        // the same normalisation: (x + 100 − 1) / 2 against (x − 1) / 2
        let (sb, db) = (a.stack(&w, 2, 0, Stream::Body), b.stack(&w, 2, 0, Stream::Body));
        assert!(sb.iter().zip(&db).all(|(s, d)| (d - s - 50.0).abs() < 1e-5), "{sb:?} {db:?}");
        assert_eq!(a.stack(&w, 2, 0, Stream::Face), b.stack(&w, 2, 0, Stream::Face));
        assert_eq!(a.stack_wave(&w, 2), b.stack_wave(&w, 2));
        // motion of the wrong length, a NaN, no take of the splits, the source itself: named
        let short = |_: &TakeEntry, a: &TakeArrays| -> std::result::Result<(Matrix, Matrix), crate::error::BoxError> {
            Ok((Matrix::new(19, 3, a.body.data[..57].to_vec()), a.face.clone()))
        };
        let e = write_derived(&src, &dir.path().join("e1"), &[Split::Train], serde_json::Value::Null, short).unwrap_err().to_string();
        assert!(e.contains("1_wayne_0_9_9") && e.contains("19 × 3") && e.contains("20 frames"), "{e}");
        let nan = |_: &TakeEntry, a: &TakeArrays| -> std::result::Result<(Matrix, Matrix), crate::error::BoxError> {
            let mut face = a.face.clone();
            face.data[7] = f32::NAN;
            Ok((a.body.clone(), face))
        };
        let e = write_derived(&src, &dir.path().join("e2"), &[Split::Train], serde_json::Value::Null, nan).unwrap_err().to_string();
        assert!(e.contains("1_wayne_0_9_9") && e.contains("non-finite"), "{e}");
        let e = write_derived(&src, &dir.path().join("e3"), &[Split::Test], serde_json::Value::Null, shift).unwrap_err().to_string();
        assert!(e.contains("no take"), "{e}");
        let e = write_derived(&src, &src, &[Split::Train], serde_json::Value::Null, shift).unwrap_err().to_string();
        assert!(e.contains("cannot replace its source"), "{e}");
        assert_eq!(CacheDataset::open(&src).unwrap().stack(&w, 2, 0, Stream::Body), sb, "the source is untouched");
        // a folder of other things is refused; a derived cache is replaced, and kept when the
        // new one fails
        let e = write_derived(&src, dir.path(), &[Split::Train], serde_json::Value::Null, shift).unwrap_err().to_string();
        assert!(e.contains("not a derived cache"), "{e}");
        assert!(write_derived(&src, &out, &[Split::Train], serde_json::json!("again"), nan).is_err());
        assert_eq!(CacheDataset::open(&out).unwrap().stack(&w, 2, 0, Stream::Body), db);
        write_derived(&src, &out, &[Split::Train], serde_json::json!("again"), short).unwrap_err();
        write_derived(&src, &out, &[Split::Train], serde_json::json!("same"), |_, a| Ok((a.body.clone(), a.face.clone()))).unwrap();
        assert_eq!(CacheDataset::open(&out).unwrap().stack(&w, 2, 0, Stream::Body), sb);
        // the sibling folder of a killed run (a process that is gone) is removed by the next run
        // (where /proc tells whether a process is gone)
        if std::path::Path::new("/proc/self").exists() {
            let stale = dir.path().join(format!(".out.partial-{}", u32::MAX));
            std::fs::create_dir_all(stale.join("takes")).unwrap();
            write_derived(&src, &out, &[Split::Train], serde_json::json!("same"), |_, a| Ok((a.body.clone(), a.face.clone()))).unwrap();
            assert!(!stale.exists());
        }
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
        assert!(left.iter().all(|n| !n.to_string_lossy().contains("partial")), "{left:?}");
    }
}
