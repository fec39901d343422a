//! The takes an evaluation runs on, with the ground truth in the forms the metrics read.
//!
//! Body positions (the input of CCA, FGD, BC, L1div and jerk) are those the FGD encoder is
//! trained on, [`BodyMotion::root_relative_positions`]: forward kinematics on the BEAT
//! skeleton, per frame the 75 joints' global positions with the root's horizontal position of
//! that frame subtracted, `[x₀,y₀,z₀,x₁,…]` (225 values, centimetres). Face: the 51 ARKit
//! weights in BEAT's order.

use std::path::Path;

use unigesture_data::{index_dir, load_take, Split, SplitScheme, Take, TakeFiles};
use unigesture_face::FaceAnim;
use unigesture_motion::{beat_skeleton, BodyMotion, Skeleton};

use super::EvalError;
use crate::metrics::Seq;

/// One take of the evaluated split.
#[derive(Debug, Clone)]
pub struct EvalTake {
    /// Take name, e.g. `2_scott_0_1_1`.
    pub name: String,
    pub take: Take,
    /// Ground-truth body positions (module docs), `frames × 225`.
    pub positions: Seq,
    /// Ground-truth face weights, `frames × 51`.
    pub face: Seq,
}

impl EvalTake {
    pub fn speaker(&self) -> u32 {
        self.take.id.speaker
    }
    pub fn frames(&self) -> usize {
        self.positions.frames()
    }
}

/// The metric's body positions of `body` (module docs).
pub fn body_positions(body: &BodyMotion, skel: &Skeleton) -> Result<Seq, EvalError> {
    if body.joints != skel.num_joints() {
        return Err(EvalError::Invalid(format!("body motion has {} joints, the BEAT skeleton {}", body.joints, skel.num_joints())));
    }
    Ok(Seq::new(body.fps, 3 * skel.num_joints(), body.root_relative_positions(skel))?)
}

/// The face weights of `face` as a metric sequence, reordered to `names` (missing shapes 0).
pub fn face_seq(face: &FaceAnim, names: &[&str]) -> Result<Seq, EvalError> {
    let f = if face.names.iter().map(String::as_str).eq(names.iter().copied()) { face.clone() } else { face.with_names(names) };
    Ok(Seq::new(f.fps, names.len(), f.weights.iter().map(|&w| w as f64).collect())?)
}

/// A loaded take in the metric's forms.
pub fn eval_take(take: Take, skel: &Skeleton) -> Result<EvalTake, EvalError> {
    let positions = body_positions(&take.body, skel)?;
    let face = face_seq(&take.face, &unigesture_face::ARKIT_51)?;
    let n = positions.frames().min(face.frames());
    Ok(EvalTake { name: take.id.to_string(), positions: positions.truncated(n), face: face.truncated(n), take })
}

/// The takes of `split` under `scheme` in the BEAT folder `data` (sorted by name), at `fps`.
/// `limit` keeps at most that many, evenly spaced over the sorted list (all when `None`).
/// Takes that fail to load are returned in the second list with the reason (file named).
pub fn load_split(
    data: &Path,
    scheme: SplitScheme,
    split: Split,
    fps: f64,
    limit: Option<usize>,
) -> Result<(Vec<EvalTake>, Vec<String>), EvalError> {
    let index = index_dir(data)?;
    let files: Vec<&TakeFiles> = index.usable(scheme, split);
    if files.is_empty() {
        return Err(EvalError::Invalid(format!(
            "{}: no take of the {split} split (scheme {scheme}) has body, face and audio ({} takes indexed)",
            data.display(),
            index.takes.len()
        )));
    }
    let picked: Vec<&TakeFiles> = match limit {
        Some(k) if k < files.len() => (0..k).map(|i| files[i * files.len() / k]).collect(),
        _ => files,
    };
    let skel = beat_skeleton();
    let mut takes = Vec::new();
    let mut failed = Vec::new();
    for f in picked {
        match load_take(f, fps).map_err(EvalError::from).and_then(|t| eval_take(t, &skel)) {
            Ok(t) if t.frames() > 0 => takes.push(t),
            Ok(t) => failed.push(format!("{}: no frames", t.name)),
            Err(e) => failed.push(format!("{}: {e}", f.id)),
        }
    }
    if takes.is_empty() {
        return Err(EvalError::Invalid(format!("{}: no take of the {split} split could be loaded: {}", data.display(), failed.join("; "))));
    }
    Ok((takes, failed))
}
