//! The baseline comparison sets, built from ground truth so every metric can be read
//! between its floor and its ceiling:
//!
//! - [`Baseline::GroundTruth`]: the ground truth against itself (the ceiling: FGD 0, CCA 1, LVD 0);
//! - [`Baseline::MeanPose`]: every frame is the mean frame of all ground-truth frames (body and
//!   face separately): no motion at all;
//! - [`Baseline::OtherTake`]: the ground truth of a different take of the same speaker,
//!   realistic but out of sync; for the `k`-th take of a speaker (in input order) the
//!   `(k+1)`-th, cyclically; both trimmed to their common length. A speaker with one take has no
//!   partner: the take is left out of this set, with a note;
//! - [`Baseline::Reversed`]: the ground truth played backwards (right statistics, wrong timing);
//! - [`Baseline::Noise`]: Gaussian noise with each column's mean and std over all
//!   ground-truth frames, from a ChaCha8 generator seeded with `seed` (Box–Muller on its
//!   uniform f64s), so the same seed gives the same set.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::metrics::stats::{col_mean, col_std};
use crate::metrics::{MetricError, Seq};

/// One take: body joint positions (`frames × 3J`) and/or face weights (`frames × 51`) at the
/// same fps, and the audio onsets (seconds) when known.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeData {
    pub name: String,
    pub speaker: String,
    pub body: Option<Seq>,
    pub face: Option<Seq>,
    pub onsets: Option<Vec<f64>>,
}

impl TakeData {
    /// Frames (the shorter of body and face when both are present).
    pub fn frames(&self) -> usize {
        match (&self.body, &self.face) {
            (Some(b), Some(f)) => b.frames().min(f.frames()),
            (Some(b), None) => b.frames(),
            (None, Some(f)) => f.frames(),
            (None, None) => 0,
        }
    }
    /// The first `n` frames of body and face (onsets kept).
    pub fn truncated(&self, n: usize) -> TakeData {
        TakeData {
            name: self.name.clone(),
            speaker: self.speaker.clone(),
            body: self.body.as_ref().map(|s| s.truncated(n)),
            face: self.face.as_ref().map(|s| s.truncated(n)),
            onsets: self.onsets.clone(),
        }
    }
}

/// The speaker of a BEAT take name `<id>_<name>_<type>_<start>_<end>` (`2_scott_0_1_1` →
/// `2_scott`); other names are their own speaker.
pub fn speaker_of(take: &str) -> String {
    let parts: Vec<&str> = take.split('_').collect();
    if parts.len() >= 5 && parts[0].parse::<u32>().is_ok() {
        format!("{}_{}", parts[0], parts[1])
    } else {
        take.to_string()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Baseline {
    GroundTruth,
    MeanPose,
    OtherTake,
    Reversed,
    Noise,
}

impl Baseline {
    pub const ALL: [Baseline; 5] = [Baseline::GroundTruth, Baseline::MeanPose, Baseline::OtherTake, Baseline::Reversed, Baseline::Noise];
    /// The row name in report tables.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::GroundTruth => "GT vs GT",
            Baseline::MeanPose => "mean pose",
            Baseline::OtherTake => "other take (out of sync)",
            Baseline::Reversed => "time-reversed GT",
            Baseline::Noise => "matched noise",
        }
    }
}

/// The take the out-of-sync pairing gives take `i`: the next take of the same speaker (`speaker`
/// of each take), wrapping round; `None` when the speaker has no other take.
pub fn next_of_same_speaker<T, K: PartialEq>(takes: &[T], i: usize, speaker: impl Fn(&T) -> K) -> Option<usize> {
    let key = speaker(&takes[i]);
    let same: Vec<usize> = (0..takes.len()).filter(|&j| speaker(&takes[j]) == key).collect();
    if same.len() < 2 {
        return None;
    }
    let k = same.iter().position(|&j| j == i).unwrap_or(0);
    Some(same[(k + 1) % same.len()])
}

/// A comparison set: `pred[i]` is scored against `gt[i]` (same lengths).
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub system: String,
    pub gt: Vec<TakeData>,
    pub pred: Vec<TakeData>,
    pub notes: Vec<String>,
}

fn map_seqs(t: &TakeData, f: &mut dyn FnMut(&Seq, bool) -> Seq) -> TakeData {
    TakeData {
        name: t.name.clone(),
        speaker: t.speaker.clone(),
        body: t.body.as_ref().map(|s| f(s, true)),
        face: t.face.as_ref().map(|s| f(s, false)),
        onsets: t.onsets.clone(),
    }
}

/// Column mean and std over all frames of one stream (body or face) of `gt`.
fn stream_stats(gt: &[TakeData], body: bool) -> Option<(Vec<f64>, Vec<f64>)> {
    let seqs: Vec<&Seq> = gt.iter().filter_map(|t| if body { t.body.as_ref() } else { t.face.as_ref() }).collect();
    let d = seqs.first()?.dim;
    let all: Vec<f64> = seqs.iter().filter(|s| s.dim == d).flat_map(|s| s.data.iter().copied()).collect();
    if all.is_empty() {
        return None;
    }
    Some((col_mean(&all, d), col_std(&all, d, 0)))
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Build one baseline set from the ground truth (module docs).
pub fn baseline(kind: Baseline, gt: &[TakeData], seed: u64) -> Result<Comparison, MetricError> {
    if gt.is_empty() {
        return Err(MetricError::TooShort("baselines need at least one ground-truth take".into()));
    }
    let mut notes = Vec::new();
    let mut gt_out = gt.to_vec();
    let pred: Vec<TakeData> = match kind {
        Baseline::GroundTruth => gt.to_vec(),
        Baseline::Reversed => gt
            .iter()
            .map(|t| {
                map_seqs(t, &mut |s, _| {
                    let mut data = Vec::with_capacity(s.data.len());
                    for i in (0..s.frames()).rev() {
                        data.extend_from_slice(s.row(i));
                    }
                    Seq { fps: s.fps, dim: s.dim, data }
                })
            })
            .collect(),
        Baseline::MeanPose => {
            let (bm, fm) = (stream_stats(gt, true), stream_stats(gt, false));
            gt.iter()
                .map(|t| {
                    map_seqs(t, &mut |s, body| {
                        let m = if body { &bm } else { &fm }.as_ref().map(|x| x.0.clone()).unwrap_or_else(|| vec![0.0; s.dim]);
                        let data = if m.len() == s.dim { m.repeat(s.frames()) } else { vec![0.0; s.data.len()] };
                        Seq { fps: s.fps, dim: s.dim, data }
                    })
                })
                .collect()
        }
        Baseline::Noise => {
            let (bm, fm) = (stream_stats(gt, true), stream_stats(gt, false));
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            gt.iter()
                .map(|t| {
                    map_seqs(t, &mut |s, body| {
                        let st = if body { &bm } else { &fm };
                        let mut data = Vec::with_capacity(s.data.len());
                        for _ in 0..s.frames() {
                            for k in 0..s.dim {
                                let (m, sd) = match st {
                                    Some((m, sd)) if m.len() == s.dim => (m[k], sd[k]),
                                    _ => (0.0, 1.0),
                                };
                                data.push(m + sd * gaussian(&mut rng));
                            }
                        }
                        Seq { fps: s.fps, dim: s.dim, data }
                    })
                })
                .collect()
        }
        Baseline::OtherTake => {
            let mut gts = Vec::new();
            let mut preds = Vec::new();
            for (i, t) in gt.iter().enumerate() {
                let Some(j) = next_of_same_speaker(gt, i, |t| t.speaker.clone()) else {
                    notes.push(format!("{}: speaker {} has no other take; left out of the out-of-sync baseline", t.name, t.speaker));
                    continue;
                };
                let other = &gt[j];
                let n = t.frames().min(other.frames());
                gts.push(t.truncated(n));
                let mut p = other.truncated(n);
                p.name = t.name.clone();
                p.onsets = t.onsets.clone();
                preds.push(p);
            }
            if gts.is_empty() {
                return Err(MetricError::TooShort("out-of-sync baseline: no speaker has two takes".into()));
            }
            gt_out = gts;
            preds
        }
    };
    Ok(Comparison { system: kind.name().to_string(), gt: gt_out, pred, notes })
}
