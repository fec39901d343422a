//! The animation every writer in this crate consumes, as plain arrays.
//!
//! A [`Clip`] is independent of how the motion was produced: [`crate::Animation`] builds one
//! from the motion/face crates' types, tests build one by hand. Conventions (those of BVH and
//! glTF alike):
//! - joints are listed parents first (`parents[j] < j`, the root has `None`);
//! - rotations are unit quaternions `[x, y, z, w]` acting on column vectors; a joint's global
//!   rotation is `G_j = G_parent(j) · R_j` and its global position is
//!   `p_j = p_parent(j) + G_parent(j) · offset_j` for non-root joints, `p_root = root_translation`;
//! - lengths are in skeleton units (`units_per_meter` of them make a metre: 100 for BEAT's cm);
//! - per-frame arrays are flat, frame-major: element `(f, j)` is at `f * joints + j`.

use crate::ExportError;

/// Face animation as named blendshape weights (usually 0..1), frame-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceCurves {
    pub fps: f32,
    pub names: Vec<String>,
    /// `frames × names.len()` weights.
    pub weights: Vec<f32>,
}

impl FaceCurves {
    pub fn frames(&self) -> usize {
        if self.names.is_empty() {
            0
        } else {
            self.weights.len() / self.names.len()
        }
    }

    /// The weights of one frame.
    pub fn frame(&self, f: usize) -> &[f32] {
        let k = self.names.len();
        &self.weights[f * k..(f + 1) * k]
    }
}

/// Skeleton + body motion (+ optional face) in plain arrays; see the module docs for conventions.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub fps: f32,
    pub joint_names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    /// Rest translation of each joint relative to its parent (skeleton units).
    pub offsets: Vec<[f32; 3]>,
    /// Root position per frame (skeleton units), `frames` entries.
    pub root_translation: Vec<[f32; 3]>,
    /// Local rotations, `frames × joints` unit quaternions `[x, y, z, w]`.
    pub rotations: Vec<[f32; 4]>,
    /// Global joint positions, `frames × joints` (skeleton units).
    pub positions: Vec<[f32; 3]>,
    pub face: Option<FaceCurves>,
    /// Joints that carry a BVH End Site (drawn as a last bone by the viewer and previews).
    pub end_site_parents: Vec<usize>,
    /// Global End Site positions, `frames × end_site_parents.len()` (skeleton units).
    pub end_site_positions: Vec<[f32; 3]>,
    /// Skeleton units per metre (100 for centimetres).
    pub units_per_meter: f32,
}

impl Clip {
    pub fn joints(&self) -> usize {
        self.joint_names.len()
    }

    pub fn frames(&self) -> usize {
        self.root_translation.len()
    }

    pub fn duration_s(&self) -> f32 {
        self.frames() as f32 / self.fps
    }

    /// Global positions of frame `f`.
    pub fn frame_positions(&self, f: usize) -> &[[f32; 3]] {
        let j = self.joints();
        &self.positions[f * j..(f + 1) * j]
    }

    /// End Site positions of frame `f`.
    pub fn frame_end_sites(&self, f: usize) -> &[[f32; 3]] {
        let e = self.end_site_parents.len();
        &self.end_site_positions[f * e..(f + 1) * e]
    }

    /// Check every invariant the writers rely on; the error says which array is wrong and how.
    pub fn validate(&self) -> Result<(), ExportError> {
        let bad = |problem: String| Err(ExportError::invalid("animation", problem));
        let j = self.joints();
        let f = self.frames();
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad(format!("fps must be positive, got {}", self.fps));
        }
        if !(self.units_per_meter.is_finite() && self.units_per_meter > 0.0) {
            return bad(format!("units_per_meter must be positive, got {}", self.units_per_meter));
        }
        if j == 0 {
            return bad("the skeleton has no joints".into());
        }
        if f == 0 {
            return bad("the motion has no frames".into());
        }
        if self.parents.len() != j || self.offsets.len() != j {
            return bad(format!("{j} joint names but {} parents and {} offsets", self.parents.len(), self.offsets.len()));
        }
        for (i, p) in self.parents.iter().enumerate() {
            match (i, p) {
                (0, None) => {}
                (0, Some(_)) => return bad("joint 0 must be the root (no parent)".into()),
                (_, None) => return bad(format!("joint {i} ({}) has no parent but is not joint 0", self.joint_names[i])),
                (_, Some(p)) if *p >= i => {
                    return bad(format!("joint {i} ({}) has parent {p}: parents must come first", self.joint_names[i]))
                }
                _ => {}
            }
        }
        if self.rotations.len() != f * j {
            return bad(format!("{f} frames × {j} joints needs {} rotations, got {}", f * j, self.rotations.len()));
        }
        if self.positions.len() != f * j {
            return bad(format!("{f} frames × {j} joints needs {} positions, got {}", f * j, self.positions.len()));
        }
        let finite3 = |v: &[[f32; 3]]| v.iter().flatten().all(|x| x.is_finite());
        if !finite3(&self.offsets) || !finite3(&self.root_translation) || !finite3(&self.positions) {
            return bad("offsets, root translations or positions contain NaN or infinity".into());
        }
        for (i, q) in self.rotations.iter().enumerate() {
            let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
            if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
                return bad(format!("rotation of frame {} joint {} is not a unit quaternion (norm {n})", i / j, i % j));
            }
        }
        let ne = self.end_site_parents.len();
        if self.end_site_positions.len() != f * ne || self.end_site_parents.iter().any(|&p| p >= j) {
            return bad(format!("{ne} end sites (parents < {j}) need {} positions, got {}", f * ne, self.end_site_positions.len()));
        }
        if !finite3(&self.end_site_positions) {
            return bad("end site positions contain NaN or infinity".into());
        }
        if let Some(face) = &self.face {
            if !(face.fps.is_finite() && face.fps > 0.0) {
                return bad(format!("face fps must be positive, got {}", face.fps));
            }
            let k = face.names.len();
            if k == 0 || face.weights.len() % k != 0 || face.weights.is_empty() {
                return bad(format!("face has {k} channels and {} weights (not a whole number of frames)", face.weights.len()));
            }
            if !face.weights.iter().all(|x| x.is_finite()) {
                return bad("face weights contain NaN or infinity".into());
            }
        }
        Ok(())
    }
}
