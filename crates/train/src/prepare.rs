//! `unigesture prepare`: BEAT folder → training cache (layout in [`crate::cache`]).
//!
//! Steps: index the folder; every take with body, face and audio is loaded at `fps`
//! (`unigesture_data::load_take`: 453-d body, 51 ARKit weights, 16 kHz audio, trimmed to the
//! common duration), its audio features are computed for exactly its frame count, and the three
//! arrays plus the 16 kHz waveform are written to `takes/{take}.safetensors`; then `meta.json`
//! and the train split's statistics (`stats/`). Guarantees:
//! - resumable: a take whose file exists and verifies (same feature spec, fps, take id, widths,
//!   equal frame counts, a waveform of `round(T / fps · 16000)` samples, and source files of
//!   the same size and modification time) is not recomputed; a file that does not verify (one
//!   written by an older version without the waveform, say) is recomputed;
//! - parallel over takes (`jobs` threads); results (meta order, stats) do not depend on `jobs`:
//!   statistics are merged in take order;
//! - a take that fails to load or featurise is reported in `meta.skipped` and the report, never
//!   fatal; a cache with no usable train take is an error.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use unigesture_data::{index_dir, load_take, Split, SplitScheme, TakeFiles};
use unigesture_features::AudioFeatures;
use unigesture_models::stats::StatsAccumulator;

use crate::arrays::Matrix;
use crate::cache::{self, CacheMeta, CacheStats, Dims, SkippedTake, TakeArrays, TakeEntry, CACHE_VERSION, WAVE_RATE};
use crate::error::{Result, TrainError};

/// What to prepare.
#[derive(Debug, Clone)]
pub struct PrepareOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub split: SplitScheme,
    pub fps: f64,
    /// Worker threads (0 = all cores).
    pub jobs: usize,
    pub show_progress: bool,
}

impl PrepareOptions {
    pub fn new(data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self { data: data.into(), out: out.into(), split: SplitScheme::Beat, fps: 30.0, jobs: 0, show_progress: false }
    }
}

/// What [`prepare`] did.
#[derive(Debug, Clone)]
pub struct PrepareReport {
    pub meta: CacheMeta,
    /// Takes computed in this run.
    pub written: usize,
    /// Takes found complete from an earlier run.
    pub reused: usize,
    /// Loader warnings (trimmed streams, tolerated file problems), each naming the file.
    pub warnings: Vec<String>,
    /// Problems of the folder index (missing parts, stray files).
    pub index_problems: Vec<String>,
    pub frames: usize,
    pub seconds: f64,
}

struct Done {
    entry: TakeEntry,
    reused: bool,
    warnings: Vec<String>,
    acc: [StatsAccumulator; 3],
}

/// The header key holding the frame rate of a take file.
const META_FPS: &str = "fps";
/// The header key holding the fingerprint of the source files.
const META_SOURCE: &str = "source";

/// The cache version, then size and modification time of the take's .bvh, .json and .wav: a
/// changed source file (or a cache written by another version) makes the cached take stale.
fn source_fingerprint(files: &TakeFiles) -> String {
    use unigesture_data::Part;
    let parts = [Part::Bvh, Part::Json, Part::Wav].iter().map(|&p| {
        let m = files.get(p).and_then(|f| std::fs::metadata(f).ok());
        let (len, mtime) = m
            .map(|m| {
                let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map(|d| d.as_nanos());
                (m.len(), t.unwrap_or(0))
            })
            .unwrap_or((0, 0));
        format!("{}:{len}:{mtime}", p.ext())
    });
    std::iter::once(format!("v{CACHE_VERSION}")).chain(parts).collect::<Vec<_>>().join(";")
}

/// What every take of one `prepare` run is processed with.
struct Extraction<'a> {
    out: &'a Path,
    spec: &'a str,
    fps: f64,
    features: &'a dyn AudioFeatures,
    dims: &'a Dims,
}

/// One take: reuse its cache file when the source and settings match, else extract and write it.
/// An error is the reason the take is skipped (printed and listed in the summary).
fn process(files: &TakeFiles, split: Split, style: usize, ex: &Extraction) -> std::result::Result<Done, String> {
    let Extraction { out, spec, fps, features, dims } = *ex;
    let id = files.id.to_string();
    let rel = format!("takes/{id}.safetensors");
    let path = out.join(&rel);
    let entry = |frames: usize, samples: usize| TakeEntry {
        id: id.clone(),
        speaker: files.id.speaker,
        style,
        split,
        frames,
        file: rel.clone(),
        trimmed_frames: 0,
        samples,
    };
    let accumulate = |a: &TakeArrays| -> std::result::Result<[StatsAccumulator; 3], String> {
        let mut acc = [StatsAccumulator::new(dims.body), StatsAccumulator::new(dims.face), StatsAccumulator::new(dims.audio)];
        if split == Split::Train {
            for (acc, m) in acc.iter_mut().zip([&a.body, &a.face, &a.audio]) {
                acc.push_frames(&m.data).map_err(|e| format!("{}: {e}", path.display()))?;
            }
        }
        Ok(acc)
    };
    let source = source_fingerprint(files);
    if path.is_file() {
        if let Ok((a, md)) = cache::read_take(&path, &id, spec, dims) {
            let header_ok = md.get(META_FPS).and_then(|v| v.parse::<f64>().ok()) == Some(fps)
                && md.get(META_SOURCE) == Some(&source)
                && a.wave.len() == wave_samples(a.body.rows, fps);
            if header_ok {
                let acc = accumulate(&a)?;
                return Ok(Done { entry: entry(a.body.rows, a.wave.len()), reused: true, warnings: vec![], acc });
            }
        }
    }
    let take = load_take(files, fps).map_err(|e| e.to_string())?;
    let t = take.frames();
    let body = take.body.to_features();
    if body.len() != t * dims.body {
        return Err(format!("{id}: body has {} values per frame, expected {}", body.len() / t.max(1), dims.body));
    }
    if take.face.width() != dims.face || take.face.frames != t {
        return Err(format!("{id}: face is {}×{}, expected {t}×{}", take.face.frames, take.face.width(), dims.face));
    }
    let feats = features.extract(&take.audio, t).map_err(|e| format!("{id}: audio features: {e}"))?;
    if feats.frames != t || feats.dim != dims.audio {
        return Err(format!("{id}: audio features are {}×{}, expected {t}×{}", feats.frames, feats.dim, dims.audio));
    }
    if let Some(i) = feats.data.iter().position(|v| !v.is_finite()) {
        return Err(format!("{id}: audio features: non-finite value at frame {}", i / dims.audio));
    }
    if take.audio.sample_rate != WAVE_RATE || take.audio.samples.len() != wave_samples(t, fps) {
        return Err(format!(
            "{id}: audio is {} samples at {} Hz, expected {} at {WAVE_RATE} Hz for {t} frames",
            take.audio.samples.len(),
            take.audio.sample_rate,
            wave_samples(t, fps)
        ));
    }
    let arrays = TakeArrays {
        body: Matrix::new(t, dims.body, body),
        face: Matrix::new(t, dims.face, take.face.weights.clone()),
        audio: Matrix::new(t, dims.audio, feats.data),
        wave: cache::wave_to_i16(&take.audio.samples),
    };
    let acc = accumulate(&arrays)?;
    let mut meta = std::collections::BTreeMap::new();
    meta.insert(cache::META_SPEC.to_string(), spec.to_string());
    meta.insert(cache::META_TAKE.to_string(), id.to_string());
    meta.insert(META_FPS.to_string(), format!("{fps}"));
    meta.insert(META_SOURCE.to_string(), source.to_string());
    cache::write_take(&path, &arrays, &meta).map_err(|e| e.to_string())?;
    Ok(Done { entry: entry(t, arrays.wave.len()), reused: false, warnings: take.warnings, acc })
}

/// Samples of `frames` frames at `fps` (how `load_take` trims the audio): `round(frames / fps · 16000)`.
pub fn wave_samples(frames: usize, fps: f64) -> usize {
    (frames as f64 / fps * WAVE_RATE as f64).round() as usize
}

/// Build (or complete) the cache `opts.out` from the dataset `opts.data` (module docs).
pub fn prepare(opts: &PrepareOptions, features: &dyn AudioFeatures) -> Result<PrepareReport> {
    let t0 = Instant::now();
    if !(opts.fps > 0.0 && opts.fps.is_finite()) {
        return Err(TrainError::config("prepare", format!("--fps {} is not a positive number", opts.fps)));
    }
    let spec = features.name();
    if let Ok(old) = CacheMeta::read(&opts.out) {
        if old.audio_features != spec || old.fps != opts.fps {
            return Err(TrainError::cache(
                &opts.out,
                format!(
                    "was prepared with audio features {:?} at {} fps; asked for {spec:?} at {} fps (use another --out)",
                    old.audio_features, old.fps, opts.fps
                ),
            ));
        }
    }
    let index = index_dir(&opts.data)?;
    let splits = index.splits(opts.split);
    let mut skipped = Vec::new();
    let mut todo: Vec<(&TakeFiles, Split)> = Vec::new();
    for (t, s) in index.takes.iter().zip(splits) {
        if t.has_motion_face_audio() {
            todo.push((t, s));
        } else {
            let missing: Vec<String> = t.missing().iter().map(|p| format!(".{}", p.ext())).collect();
            skipped.push(SkippedTake { id: t.id.to_string(), reason: format!("missing {}", missing.join(", ")) });
        }
    }
    if todo.is_empty() {
        return Err(TrainError::Data(format!("{}: no take with .bvh, .json and .wav", opts.data.display())));
    }
    let mut speakers: Vec<(u32, String)> = todo.iter().map(|(t, _)| (t.id.speaker, t.id.name.clone())).collect();
    speakers.sort();
    speakers.dedup_by_key(|s| s.0);
    let styles: Vec<String> = speakers.iter().map(|(id, name)| format!("{id}_{name}")).collect();
    let style_of = |spk: u32| speakers.iter().position(|s| s.0 == spk).expect("speaker in table");
    let dims = Dims { body: unigesture_motion::BODY_DIM, face: unigesture_face::ARKIT_51.len(), audio: features.dim() };

    let pb = if opts.show_progress { ProgressBar::new(todo.len() as u64) } else { ProgressBar::hidden() };
    pb.set_style(
        ProgressStyle::with_template("prepare [{elapsed_precise}] {wide_bar} {pos}/{len} takes {per_sec} eta {eta} {msg}")
            .expect("template"),
    );
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(opts.jobs).build().map_err(|source| TrainError::Threads { jobs: opts.jobs, source })?;
    let ex = Extraction { out: &opts.out, spec: &spec, fps: opts.fps, features, dims: &dims };
    let results: Vec<std::result::Result<Done, String>> = pool.install(|| {
        todo.par_iter()
            .map(|(files, split)| {
                let r = process(files, *split, style_of(files.id.speaker), &ex);
                pb.inc(1);
                if let Err(e) = &r {
                    pb.println(format!("skipped {}: {e}", files.id));
                }
                r
            })
            .collect()
    });
    pb.finish_and_clear();

    let mut acc = [StatsAccumulator::new(dims.body), StatsAccumulator::new(dims.face), StatsAccumulator::new(dims.audio)];
    let (mut takes, mut warnings, mut written, mut reused, mut frames) = (Vec::new(), Vec::new(), 0, 0, 0);
    for ((files, _), r) in todo.iter().zip(results) {
        match r {
            Ok(d) => {
                for (a, b) in acc.iter_mut().zip(&d.acc) {
                    a.merge(b).map_err(|e| TrainError::dataset("merging statistics", e))?;
                }
                if d.reused {
                    reused += 1
                } else {
                    written += 1
                }
                frames += d.entry.frames;
                warnings.extend(d.warnings);
                takes.push(d.entry);
            }
            Err(reason) => skipped.push(SkippedTake { id: files.id.to_string(), reason }),
        }
    }
    if !takes.iter().any(|t| t.split == Split::Train) {
        return Err(TrainError::Data(format!(
            "{}: no usable take in the train split ({} skipped: {})",
            opts.data.display(),
            skipped.len(),
            skipped.iter().map(|s| format!("{}: {}", s.id, s.reason)).collect::<Vec<_>>().join("; ")
        )));
    }
    let [b, f, a] = acc;
    let fin = |acc: StatsAccumulator, what: &str| acc.finish().map_err(|e| TrainError::dataset(format!("{what} statistics"), e));
    let stats = CacheStats { body: fin(b, "body")?, face: fin(f, "face")?, audio: fin(a, "audio")? };
    stats.write(&opts.out)?;
    let meta = CacheMeta {
        version: CACHE_VERSION,
        audio_features: spec,
        fps: opts.fps,
        dims,
        split_scheme: opts.split,
        styles,
        face_names: unigesture_face::ARKIT_51.iter().map(|s| s.to_string()).collect(),
        takes,
        skipped,
    };
    meta.write(&opts.out)?;
    Ok(PrepareReport {
        meta,
        written,
        reused,
        warnings,
        index_problems: index.problems.iter().map(|p| p.to_string()).collect(),
        frames,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
