//! `unigesture eval`: generate for every take of a split, score every system (the models and the
//! baselines) with the same code, and write `report.md`, `report.json` and PNG plots.
//!
//! A *system* maps a take to motion ([`System`]: take, seed → body + face); the models
//! ([`bundle`]) and any closure ([`bundle::FnSystem`]) are systems. Each system's output is
//! turned into a [`Prediction`] (the metric forms of [`take`]) and scored by [`score`], the one
//! path the baselines take too (they are built directly as predictions from the ground truth).
//!
//! What is computed, per system (formulas in [`crate::metrics`]):
//! - per (take, seed) sequence: face L2 (eq. 20), LVD (eq. 19), velocity LVD, CCA and CCA after
//!   PCA-8 (positions and velocities), BC (audio onsets vs. motion speed minima; filtered and
//!   plain forms, [`crate::metrics::beat`]), jerk; per take the mean over seeds;
//! - over all sequences: FGD (Fréchet distance between the FGD encoder's latents of all
//!   ground-truth windows and all generated windows), global CCA (all frames concatenated) and
//!   per-sequence CCA mean ± std (population std over sequences), both on the 225 joint
//!   coordinates and on their projection to 8 principal components fitted on the train split,
//!   L1 diversity (EMAGE's `L1div`: mean L1 distance of every frame to the mean frame), and the
//!   means of the per-sequence metrics.
//!
//! Frame counts: a prediction longer than its take is cut to the take; a shorter one (by at
//! most [`MAX_SHORT_FRAMES`]) cuts the ground truth to its length; more is an error naming the
//! system and the take.

pub mod bundle;
pub mod plot;
pub mod report;
pub mod run;
pub mod take;

use std::path::PathBuf;

use serde::Serialize;
use unigesture_face::FaceAnim;
use unigesture_motion::{beat_skeleton, BodyMotion, Skeleton};

use crate::baselines::{baseline, speaker_of, Baseline, Comparison, TakeData};
use crate::metrics::{self, MetricError, Pca, Seq};
use crate::system::{evaluate_comparison, evaluate_system, EvalContext, LatentEncoder, MetricRow};
pub use take::{body_positions, eval_take, face_seq, load_split, EvalTake};

/// How many frames a prediction may be shorter than its take (generators that work in chunks
/// or downsample may drop a frame or two at the end).
pub const MAX_SHORT_FRAMES: usize = 4;

/// Everything that can go wrong in an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Data(#[from] unigesture_data::DataError),
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("metric: {0}")]
    Metric(#[from] MetricError),
    #[error("{system} on {take}: {message}")]
    System { system: String, take: String, message: String },
    /// A system that failed on a take (generating, or its motion in the metric forms).
    #[error("{system} on {take}: {source}")]
    SystemFailed { system: String, take: String, source: Box<dyn std::error::Error + Send + Sync> },
    /// A model bundle that does not load.
    #[error("{}: {source}", path.display())]
    Bundle { path: PathBuf, source: Box<unigesture_generate::GenerateError> },
    /// Audio features (`what`: which quantity) that could not be computed.
    #[error("{what}: {source}")]
    Features { what: &'static str, source: unigesture_features::FeatureError },
    /// The report that does not serialise.
    #[error("report.json: {0}")]
    Report(#[source] serde_json::Error),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
}

/// What a system produces for one take.
#[derive(Debug, Clone)]
pub struct Motion {
    pub body: BodyMotion,
    pub face: FaceAnim,
}

/// A system under evaluation: take (its audio, speaker, length) and seed → motion.
pub trait System {
    /// The row label in the tables.
    fn label(&self) -> String;
    fn generate(&mut self, take: &EvalTake, seed: u64) -> Result<Motion, EvalError>;
}

/// Motion in the metric forms: body positions `frames × 225` and face weights `frames × 51`.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub positions: Seq,
    pub face: Seq,
}

impl Prediction {
    /// The metric forms of `m` (see [`take`]).
    pub fn of_motion(m: &Motion, skel: &Skeleton) -> Result<Prediction, EvalError> {
        Ok(Prediction { positions: body_positions(&m.body, skel)?, face: face_seq(&m.face, &unigesture_face::ARKIT_51)? })
    }
}

/// What kind of row a system is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Model,
    Baseline,
}

/// One take's scores for one system ([`crate::system::MetricRow`] over that take's seeds;
/// FGD is left out per take: a take has too few windows for a covariance).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TakeScores {
    pub take: String,
    pub seeds: usize,
    pub row: MetricRow,
}

/// One row of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SystemResult {
    pub label: String,
    pub kind: Kind,
    /// What the row is (the model folder and its settings, or how the baseline is built).
    pub description: String,
    /// Every metric over all takes (and seeds).
    pub summary: MetricRow,
    pub takes: Vec<TakeScores>,
}

/// What every system is scored against: the takes (ground truth as [`TakeData`] with audio
/// onsets), the PCA fitted on the train split and the FGD encoder.
pub struct EvalSet {
    pub takes: Vec<EvalTake>,
    pub gt: Vec<TakeData>,
    pub pca: Pca,
    pub fgd: Option<Box<dyn LatentEncoder>>,
    pub beat: metrics::BeatParams,
    pub skeleton: Skeleton,
}

/// Principal components kept for the PCA variant of CCA.
pub const PCA_DIMS: usize = 8;

/// Audio onset times (s) of a take: the `"mel"` front end's onset-strength column at its native
/// 100 fps, peak-picked as librosa's `onset_detect` ([`metrics::onset_times`]).
pub fn audio_onsets(audio: &unigesture_audio::Waveform) -> Result<Vec<f64>, EvalError> {
    use unigesture_features::AudioFeatures;
    let mel = unigesture_features::MelFeatures::default();
    let m = mel.extract_native(audio).map_err(|source| EvalError::Features { what: "onset strength", source })?;
    // The onset strength is the front end's last column (crates/features `mel` docs).
    let env: Vec<f64> = m.column(m.dim - 1).into_iter().map(f64::from).collect();
    let hop = audio.sample_rate as f64 / m.fps;
    Ok(metrics::onset_times(&env, audio.sample_rate as f64, hop))
}

impl EvalSet {
    /// The set for `takes`; `train_positions` (ground-truth positions of train-split takes) fit
    /// the PCA.
    pub fn new(takes: Vec<EvalTake>, train_positions: &[Seq], fgd: Option<Box<dyn LatentEncoder>>) -> Result<EvalSet, EvalError> {
        if takes.is_empty() {
            return Err(EvalError::Invalid("no takes to evaluate".into()));
        }
        let pca = Pca::fit(train_positions, PCA_DIMS)?;
        let mut gt = Vec::with_capacity(takes.len());
        for t in &takes {
            gt.push(TakeData {
                name: t.name.clone(),
                speaker: speaker_of(&t.name),
                body: Some(t.positions.clone()),
                face: Some(t.face.clone()),
                onsets: Some(audio_onsets(&t.take.audio)?),
            });
        }
        Ok(EvalSet { takes, gt, pca, fgd, beat: metrics::BeatParams::default(), skeleton: beat_skeleton() })
    }

    fn context(&self, with_fgd: bool) -> EvalContext<'_> {
        EvalContext { pca: Some(&self.pca), beat: self.beat, fgd: if with_fgd { self.fgd.as_deref() } else { None } }
    }

    /// A model's predictions `preds[take][seed]` as a comparison set: each (take, seed) pair is
    /// one sequence, the ground truth repeated per seed; lengths aligned (module docs).
    pub fn comparison(&self, label: &str, preds: &[Vec<Prediction>]) -> Result<Comparison, EvalError> {
        if preds.len() != self.takes.len() {
            return Err(EvalError::Invalid(format!("{label}: {} prediction sets for {} takes", preds.len(), self.takes.len())));
        }
        let (mut gt, mut pred) = (Vec::new(), Vec::new());
        for ((t, g), ps) in self.takes.iter().zip(&self.gt).zip(preds) {
            if ps.is_empty() {
                return Err(EvalError::System { system: label.into(), take: t.name.clone(), message: "no prediction".into() });
            }
            for p in ps {
                let n = t.frames();
                let m = p.positions.frames().min(p.face.frames());
                if m + MAX_SHORT_FRAMES < n {
                    return Err(EvalError::System {
                        system: label.into(),
                        take: t.name.clone(),
                        message: format!("produced {m} frames for a take of {n} (at most {MAX_SHORT_FRAMES} fewer are accepted)"),
                    });
                }
                let k = n.min(m);
                gt.push(g.truncated(k));
                pred.push(TakeData {
                    name: t.name.clone(),
                    speaker: g.speaker.clone(),
                    body: Some(p.positions.truncated(k)),
                    face: Some(p.face.truncated(k)),
                    onsets: g.onsets.clone(),
                });
            }
        }
        Ok(Comparison { system: label.into(), gt, pred, notes: Vec::new() })
    }

    /// Score a comparison set: the one path of models and baselines alike. The summary is
    /// [`evaluate_comparison`] over every pair; the per-take rows group the pairs by take name.
    pub fn score(&self, c: &Comparison, kind: Kind, description: &str) -> Result<SystemResult, EvalError> {
        let summary = evaluate_comparison(c, &self.context(true))?;
        let mut takes = Vec::new();
        for t in &self.takes {
            let idx: Vec<usize> = (0..c.gt.len()).filter(|&i| c.gt[i].name == t.name).collect();
            if idx.is_empty() {
                continue;
            }
            let gt: Vec<TakeData> = idx.iter().map(|&i| c.gt[i].clone()).collect();
            let pred: Vec<TakeData> = idx.iter().map(|&i| c.pred[i].clone()).collect();
            let row = evaluate_system(&c.system, &gt, &pred, &self.context(false))?;
            takes.push(TakeScores { take: t.name.clone(), seeds: idx.len(), row });
        }
        Ok(SystemResult { label: c.system.clone(), kind, description: description.into(), summary, takes })
    }

    /// The baselines of [`Baseline::ALL`] that can be built from this set's ground truth (noise
    /// from `seed`), in that order with their kinds, and one note for each that cannot (the
    /// out-of-sync set of a split where no speaker has two takes): its row is left out of the
    /// report, which says why (`Report::notes`).
    pub fn baselines(&self, seed: u64) -> (Vec<(Baseline, Comparison)>, Vec<String>) {
        let (mut built, mut notes) = (Vec::new(), Vec::new());
        for k in Baseline::ALL {
            match baseline(k, &self.gt, seed) {
                Ok(c) => built.push((k, c)),
                Err(e) => notes.push(format!("baseline \"{}\" left out: {e}", k.name())),
            }
        }
        (built, notes)
    }
}

/// Options of [`run_system`].
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Seeds per take: `seed0, seed0 + 1, …`.
    pub seeds: usize,
    pub seed0: u64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { seeds: 1, seed0: 0 }
    }
}

/// Generate with `sys` for every take and seed (`progress(take index, takes)` after each take).
pub fn generate_all(
    set: &EvalSet,
    sys: &mut dyn System,
    opts: &RunOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<Vec<Prediction>>, EvalError> {
    let label = sys.label();
    let mut out = Vec::with_capacity(set.takes.len());
    for (i, t) in set.takes.iter().enumerate() {
        let mut ps = Vec::with_capacity(opts.seeds.max(1));
        for s in 0..opts.seeds.max(1) as u64 {
            let m = sys.generate(t, opts.seed0 + s)?;
            let p = Prediction::of_motion(&m, &set.skeleton).map_err(|e| EvalError::SystemFailed {
                system: label.clone(),
                take: t.name.clone(),
                source: Box::new(e),
            })?;
            ps.push(p);
        }
        out.push(ps);
        progress(i + 1, set.takes.len());
    }
    Ok(out)
}

/// Per-frame speed `(1/J) Σ_j ‖p_{t+1,j} − p_{t,j}‖ · fps` (units per second) of positions:
/// the samples of the velocity histograms.
pub fn frame_speeds(p: &Seq) -> Vec<f64> {
    let j = p.dim / 3;
    (0..p.frames().saturating_sub(1))
        .map(|t| {
            let (a, b) = (p.row(t), p.row(t + 1));
            let s: f64 = (0..j)
                .map(|k| {
                    ((b[3 * k] - a[3 * k]).powi(2) + (b[3 * k + 1] - a[3 * k + 1]).powi(2) + (b[3 * k + 2] - a[3 * k + 2]).powi(2)).sqrt()
                })
                .sum();
            s / j.max(1) as f64 * p.fps
        })
        .collect()
}

/// A model to evaluate and how the report describes it.
pub struct ModelEntry {
    pub system: Box<dyn System>,
    pub description: String,
}

/// A baseline comparison set and how the report describes it.
pub struct BaselineEntry {
    pub comparison: Comparison,
    pub description: String,
}

/// How each of [`Baseline::ALL`] is built (for the report).
pub fn baseline_description(b: Baseline) -> &'static str {
    match b {
        Baseline::GroundTruth => "the ground truth scored against itself (the ceiling)",
        Baseline::MeanPose => "every frame the mean frame of all ground-truth frames of the split (no motion)",
        Baseline::OtherTake => "the ground truth of the next take of the same speaker: realistic motion, out of sync",
        Baseline::Reversed => "the ground truth played backwards: right statistics, wrong timing",
        Baseline::Noise => "Gaussian noise with each channel's mean and std over the split's ground truth",
    }
}

/// The scored rows (models first, then baselines), the velocity samples (ground truth, then
/// each model) and the generation time per model.
pub struct Evaluated {
    pub systems: Vec<SystemResult>,
    pub speeds: Vec<report::SpeedSamples>,
    pub generation_seconds: Vec<(String, f64)>,
}

/// Generate with every model, then score models and baselines by the one path ([`score`]).
/// `progress(label, done, total)` is called after each take of each model.
pub fn evaluate(
    set: &EvalSet,
    models: Vec<ModelEntry>,
    baselines: Vec<BaselineEntry>,
    opts: &RunOptions,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<Evaluated, EvalError> {
    let mut systems = Vec::new();
    let gt_speeds: Vec<f64> = set.takes.iter().flat_map(|t| frame_speeds(&t.positions)).collect();
    let mut speeds = vec![report::SpeedSamples::new("ground truth", gt_speeds)];
    let mut generation_seconds = Vec::new();
    for mut m in models {
        let label = m.system.label();
        let t0 = std::time::Instant::now();
        let preds = generate_all(set, m.system.as_mut(), opts, &mut |i, n| progress(&label, i, n))?;
        generation_seconds.push((label.clone(), t0.elapsed().as_secs_f64()));
        speeds.push(report::SpeedSamples::new(&label, preds.iter().flatten().flat_map(|p| frame_speeds(&p.positions)).collect()));
        systems.push(set.score(&set.comparison(&label, &preds)?, Kind::Model, &m.description)?);
    }
    for b in baselines {
        systems.push(set.score(&b.comparison, Kind::Baseline, &b.description)?);
    }
    Ok(Evaluated { systems, speeds, generation_seconds })
}
