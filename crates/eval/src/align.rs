//! Two sets of motion files → paired, aligned takes (what `unigesture metrics` scores).
//!
//! - Files: `.bvh` (body) and `.json` (BEAT face JSON); a take's name is the file stem
//!   (`2_scott_0_1_1.bvh`, `2_scott_0_1_1.json`), and a ground-truth take is paired with the
//!   predicted take of the same name. Audio files (`--audio`, any format crates/audio decodes)
//!   pair by stem too and give the take's onsets for BC.
//! - Body: read, resampled to 30 fps (`BodyMotion::from_bvh`: root linear, rotations slerp),
//!   forward kinematics on the BEAT skeleton when the file has BEAT's joints (else its own); per frame every joint's global position with
//!   that frame's root x/z subtracted, y kept (`[x₀,y₀,z₀,x₁,…]`, the FGD encoder's input form).
//!   GT and prediction must have the same joint count.
//! - Face: read, resampled to 30 fps (`FaceAnim::resample`), reordered to ARKit-51 (missing
//!   shapes 0, with a note).
//! - Lengths: all streams of a pair (GT body, GT face, predicted body, predicted face) are trimmed
//!   to the shortest with a note when the longest exceeds the shortest by at most `tolerance`
//!   frames; a larger difference is refused with an error naming both files.
//! - A prediction without ground truth is an error; ground truth without a prediction is left
//!   out with a note.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use unigesture_face::{read_beat_json, ARKIT_51};
use unigesture_features::{mel::columns::ONSET, AudioFeatures, MelFeatures};
use unigesture_motion::{beat_skeleton, BodyMotion, Bvh, Skeleton};

use crate::baselines::{speaker_of, TakeData};
use crate::metrics::{onset_times, Seq};

/// The frame rate everything is aligned to.
pub const EVAL_FPS: f64 = 30.0;

/// Why two sets of files cannot be scored.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A file that does not read or convert (its reader's error as the source).
    #[error("{}: {source}", path.display())]
    Read { path: PathBuf, source: Box<dyn std::error::Error + Send + Sync> },
    #[error("{}: unknown file type (expected .bvh for body or .json for BEAT face)", .0.display())]
    UnknownKind(PathBuf),
    #[error("two {kind} files for take '{take}': {} and {}", a.display(), b.display())]
    Duplicate { kind: &'static str, take: String, a: PathBuf, b: PathBuf },
    #[error("prediction {} has no ground truth named '{take}' (pairing is by file stem)", path.display())]
    NoGroundTruth { take: String, path: PathBuf },
    #[error("nothing to compare: no take has both ground truth and a prediction")]
    NoPairs,
    #[error("take '{take}': {} has {a} frames but {} has {b} at 30 fps; they differ by {} frames, more than the tolerance of {tolerance} (check that these files are the same take)", fa.display(), fb.display(), a.abs_diff(*b))]
    Length { take: String, fa: PathBuf, a: usize, fb: PathBuf, b: usize, tolerance: usize },
    #[error("take '{take}': {} has {a} joints, {} has {b}", fa.display(), fb.display())]
    Joints { take: String, fa: PathBuf, a: usize, fb: PathBuf, b: usize },
}

fn file_err(path: &Path, e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> AlignError {
    AlignError::Read { path: path.to_path_buf(), source: e.into() }
}

/// The files of one take on one side.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TakeFiles {
    pub body: Option<PathBuf>,
    pub face: Option<PathBuf>,
}

/// A take's name: the file stem.
pub fn take_name(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Group files by take name and kind (extension, case-insensitive).
pub fn group_files(paths: &[PathBuf]) -> Result<BTreeMap<String, TakeFiles>, AlignError> {
    let mut out: BTreeMap<String, TakeFiles> = BTreeMap::new();
    for p in paths {
        let ext = p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        let take = take_name(p);
        let entry = out.entry(take.clone()).or_default();
        let (slot, kind) = match ext.as_str() {
            "bvh" => (&mut entry.body, "body"),
            "json" => (&mut entry.face, "face"),
            _ => return Err(AlignError::UnknownKind(p.clone())),
        };
        if let Some(prev) = slot {
            return Err(AlignError::Duplicate { kind, take, a: prev.clone(), b: p.clone() });
        }
        *slot = Some(p.clone());
    }
    Ok(out)
}

/// A paired take: the GT files and the predicted files.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedTake {
    pub name: String,
    pub gt: TakeFiles,
    pub pred: TakeFiles,
    pub audio: Option<PathBuf>,
}

/// Pair GT and predicted files by take name (module docs). Returns the pairs and notes.
pub fn pair_files(gt: &[PathBuf], pred: &[PathBuf], audio: &[PathBuf]) -> Result<(Vec<PairedTake>, Vec<String>), AlignError> {
    let g = group_files(gt)?;
    let p = group_files(pred)?;
    let mut a: BTreeMap<String, PathBuf> = BTreeMap::new();
    for f in audio {
        if let Some(prev) = a.insert(take_name(f), f.clone()) {
            return Err(AlignError::Duplicate { kind: "audio", take: take_name(f), a: prev, b: f.clone() });
        }
    }
    let mut notes = Vec::new();
    let mut pairs = Vec::new();
    for (name, pf) in &p {
        let Some(gf) = g.get(name) else {
            let path = pf.body.clone().or_else(|| pf.face.clone()).unwrap_or_default();
            return Err(AlignError::NoGroundTruth { take: name.clone(), path });
        };
        let mut gt_files = gf.clone();
        let mut pred_files = pf.clone();
        if gt_files.body.is_some() != pred_files.body.is_some() {
            notes.push(format!("{name}: body only on one side; body metrics skip this take"));
            gt_files.body = None;
            pred_files.body = None;
        }
        if gt_files.face.is_some() != pred_files.face.is_some() {
            notes.push(format!("{name}: face only on one side; face metrics skip this take"));
            gt_files.face = None;
            pred_files.face = None;
        }
        if gt_files.body.is_none() && gt_files.face.is_none() {
            notes.push(format!("{name}: no stream on both sides; left out"));
            continue;
        }
        pairs.push(PairedTake { name: name.clone(), gt: gt_files, pred: pred_files, audio: a.get(name).cloned() });
    }
    for name in g.keys().filter(|n| !p.contains_key(*n)) {
        notes.push(format!("{name}: ground truth without a prediction; left out"));
    }
    for name in a.keys().filter(|n| !p.contains_key(*n)) {
        notes.push(format!("{name}: audio without a prediction; ignored"));
    }
    if pairs.is_empty() {
        return Err(AlignError::NoPairs);
    }
    Ok((pairs, notes))
}

/// Body positions (module docs) of a BVH motion: `frames × 3J` at its fps.
pub fn positions_of(body: &BodyMotion, skel: &Skeleton) -> Seq {
    Seq { fps: body.fps, dim: 3 * body.joints, data: body.root_relative_positions(skel) }
}

/// Read a BVH → 30 fps positions and the joint count.
pub fn load_body(path: &Path) -> Result<(Seq, BodyMotion, Skeleton), AlignError> {
    let (bvh, _warnings) = Bvh::read(path).map_err(|e| file_err(path, e))?;
    let body = BodyMotion::from_bvh(&bvh, EVAL_FPS).map_err(|e| file_err(path, e))?;
    let own = Skeleton::from_bvh(&bvh);
    let beat = beat_skeleton();
    // BEAT files are measured on the one BEAT skeleton (the FGD encoder's training form).
    let skel = if own.names == beat.names { beat } else { own };
    Ok((positions_of(&body, &skel), body, skel))
}

/// Read a BEAT face JSON → 30 fps ARKit-51 weights, and a note if shapes were missing.
pub fn load_face(path: &Path) -> Result<(Seq, Option<String>), AlignError> {
    let f = read_beat_json(path).map_err(|e| file_err(path, e))?;
    let missing: Vec<&str> = ARKIT_51.iter().copied().filter(|n| f.index_of(n).is_none()).collect();
    let f = f.resample(EVAL_FPS).with_names(&ARKIT_51);
    if f.frames == 0 {
        return Err(AlignError::File { path: path.to_path_buf(), message: "no frames".into() });
    }
    let note = (!missing.is_empty())
        .then(|| format!("{}: {} ARKit shapes missing, taken as 0 ({})", path.display(), missing.len(), missing.join(", ")));
    let seq = Seq::new(EVAL_FPS, 51, f.weights.iter().map(|&w| w as f64).collect()).map_err(|e| file_err(path, e))?;
    Ok((seq, note))
}

/// Audio onsets (seconds) of a speech file: the `"mel"` front end's onset envelope peak-picked
/// as librosa's `onset_detect` ([`onset_times`]).
pub fn audio_onsets(path: &Path) -> Result<Vec<f64>, AlignError> {
    let (wav, _) = unigesture_audio::load_speech(path).map_err(|e| file_err(path, e))?;
    let mel = MelFeatures::default();
    let m = mel.extract_native(&wav).map_err(|e| file_err(path, e))?;
    let env: Vec<f64> = m.column(ONSET).into_iter().map(f64::from).collect();
    let cfg = mel.config();
    Ok(onset_times(&env, cfg.sample_rate as f64, cfg.hop_length as f64))
}

/// Trim the streams of one pair to a common length (module docs). `lens` names each stream's
/// file and frame count; returns the common length and a note when trimming happened.
pub fn common_length(take: &str, lens: &[(&Path, usize)], tolerance: usize) -> Result<(usize, Option<String>), AlignError> {
    let (Some(min), Some(max)) = (lens.iter().min_by_key(|l| l.1), lens.iter().max_by_key(|l| l.1)) else {
        return Err(AlignError::NoPairs);
    };
    if max.1 - min.1 > tolerance {
        return Err(AlignError::Length {
            take: take.to_string(),
            fa: max.0.to_path_buf(),
            a: max.1,
            fb: min.0.to_path_buf(),
            b: min.1,
            tolerance,
        });
    }
    let note = (max.1 != min.1).then(|| {
        format!("{take}: lengths {} frames; trimmed to {}", lens.iter().map(|l| l.1.to_string()).collect::<Vec<_>>().join(" / "), min.1)
    });
    Ok((min.1, note))
}

/// A loaded, aligned pair (GT, prediction) and the GT body motion / skeleton (for encoders
/// that need the raw motion).
#[derive(Debug, Clone)]
pub struct LoadedPair {
    pub gt: TakeData,
    pub pred: TakeData,
    pub gt_body: Option<(BodyMotion, Skeleton)>,
    pub pred_body: Option<(BodyMotion, Skeleton)>,
}

/// Load one paired take, resample to 30 fps and trim to a common length (module docs).
pub fn load_pair(p: &PairedTake, tolerance: usize, notes: &mut Vec<String>) -> Result<LoadedPair, AlignError> {
    let mut lens: Vec<(&Path, usize)> = Vec::new();
    let mut gb = None;
    let mut pb = None;
    if let (Some(gp), Some(pp)) = (&p.gt.body, &p.pred.body) {
        let g = load_body(gp)?;
        let q = load_body(pp)?;
        if g.1.joints != q.1.joints {
            return Err(AlignError::Joints { take: p.name.clone(), fa: gp.clone(), a: g.1.joints, fb: pp.clone(), b: q.1.joints });
        }
        lens.push((gp, g.0.frames()));
        lens.push((pp, q.0.frames()));
        gb = Some(g);
        pb = Some(q);
    }
    let mut gf = None;
    let mut pf = None;
    if let (Some(gp), Some(pp)) = (&p.gt.face, &p.pred.face) {
        let (g, n1) = load_face(gp)?;
        let (q, n2) = load_face(pp)?;
        notes.extend(n1.into_iter().chain(n2));
        lens.push((gp, g.frames()));
        lens.push((pp, q.frames()));
        gf = Some(g);
        pf = Some(q);
    }
    let (n, note) = common_length(&p.name, &lens, tolerance)?;
    notes.extend(note);
    let onsets = match &p.audio {
        Some(a) => Some(audio_onsets(a)?),
        None => None,
    };
    let speaker = speaker_of(&p.name);
    let make = |body: Option<&Seq>, face: Option<&Seq>| TakeData {
        name: p.name.clone(),
        speaker: speaker.clone(),
        body: body.map(|s| s.truncated(n)),
        face: face.map(|s| s.truncated(n)),
        onsets: onsets.clone(),
    };
    Ok(LoadedPair {
        gt: make(gb.as_ref().map(|g| &g.0), gf.as_ref()),
        pred: make(pb.as_ref().map(|g| &g.0), pf.as_ref()),
        gt_body: gb.map(|g| (g.1, g.2)),
        pred_body: pb.map(|g| (g.1, g.2)),
    })
}
