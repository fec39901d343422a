//! The body representation of SPEC §3.
//!
//! Per frame: the root position — x and z relative to the take's first frame, y absolute —
//! then every joint's local rotation in the continuous 6D form ([`crate::rotation::mat_to_6d`]),
//! joints in skeleton order: `3 + 6·J` values (453 for BEAT's 75 joints), at `fps` (30 in
//! the models).
//!
//! The x/z origin removed by [`BodyMotion::from_bvh`] is kept in [`BodyMotion::origin`] and
//! added back by [`BodyMotion::to_bvh`], so a take converted and written back lands where
//! it was. Motion made by a model ([`BodyMotion::from_features`]) has origin (0, 0): it
//! starts above the world origin.
//!
//! Writing back to BVH converts each rotation to Euler angles in the joint's own channel
//! order, choosing per frame the equivalent angle triple closest to the previous frame's
//! ([`crate::rotation::mat_to_euler_near`]) so curves do not jump by 360°.

use crate::bvh::Bvh;
use crate::resample::resample_pose;
use crate::rotation::{mat_from_6d, mat_to_6d, mat_to_euler_near, Mat3};
use crate::skeleton::{MotionError, Skeleton};

/// Joints of the BEAT skeleton.
pub const BEAT_JOINTS: usize = 75;
/// Body feature width for BEAT: 3 + 6 · 75.
pub const BODY_DIM: usize = 3 + 6 * BEAT_JOINTS;

/// Feature width for `joints` joints: `3 + 6·joints`.
pub const fn body_dim(joints: usize) -> usize {
    3 + 6 * joints
}

#[derive(Debug, Clone, PartialEq)]
pub struct BodyMotion {
    pub fps: f64,
    /// Per frame: x, z relative to the first frame, y absolute.
    pub root: Vec<[f64; 3]>,
    /// `frames × joints` local rotations.
    pub rotations: Vec<Mat3>,
    pub joints: usize,
    /// The (x, z) removed from the root; added back by [`BodyMotion::to_bvh`].
    pub origin: [f64; 2],
}

impl BodyMotion {
    pub fn frames(&self) -> usize {
        self.root.len()
    }

    /// Convert a BVH (any skeleton; the root is joint 0) and resample it to `target_fps`.
    pub fn from_bvh(bvh: &Bvh, target_fps: f64) -> Result<BodyMotion, MotionError> {
        if !(target_fps > 0.0 && target_fps.is_finite()) {
            return Err(MotionError::Invalid(format!("target fps {target_fps} is not positive")));
        }
        if bvh.frames == 0 || bvh.joints.is_empty() {
            return Err(MotionError::Invalid("BVH has no frames".into()));
        }
        let j = bvh.joints.len();
        let mut roots = Vec::with_capacity(bvh.frames);
        let mut rots = Vec::with_capacity(bvh.frames * j);
        for f in 0..bvh.frames {
            roots.push(bvh.position_channels(f, 0));
            rots.extend(bvh.local_rotations(f));
        }
        let (mut root, rotations) = resample_pose(&roots, &rots, j, bvh.fps(), target_fps);
        let origin = [root[0][0], root[0][2]];
        for r in &mut root {
            r[0] -= origin[0];
            r[2] -= origin[1];
        }
        Ok(BodyMotion { fps: target_fps, root, rotations, joints: j, origin })
    }

    /// `frames × (3 + 6·joints)` features, f32.
    pub fn to_features(&self) -> Vec<f32> {
        let d = body_dim(self.joints);
        let mut out = Vec::with_capacity(self.frames() * d);
        for (f, r) in self.root.iter().enumerate() {
            out.extend(r.iter().map(|v| *v as f32));
            for m in &self.rotations[f * self.joints..(f + 1) * self.joints] {
                out.extend(mat_to_6d(m).iter().map(|v| *v as f32));
            }
        }
        out
    }

    /// Inverse of [`BodyMotion::to_features`]; any 6 numbers map to a rotation
    /// (Gram-Schmidt), so model outputs are valid input. Origin is (0, 0).
    pub fn from_features(features: &[f32], frames: usize, joints: usize, fps: f64) -> Result<BodyMotion, MotionError> {
        let d = body_dim(joints);
        if features.len() != frames * d {
            return Err(MotionError::Shape {
                what: format!("body features ({frames} frames × {d})"),
                expected: frames * d,
                got: features.len(),
            });
        }
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(MotionError::Invalid(format!("fps {fps} is not positive")));
        }
        if let Some(i) = features.iter().position(|v| !v.is_finite()) {
            return Err(MotionError::Invalid(format!("body features: non-finite value at frame {}, column {}", i / d, i % d)));
        }
        let mut root = Vec::with_capacity(frames);
        let mut rotations = Vec::with_capacity(frames * joints);
        for row in features.chunks_exact(d) {
            root.push([row[0] as f64, row[1] as f64, row[2] as f64]);
            for c in row[3..].chunks_exact(6) {
                let six = [c[0] as f64, c[1] as f64, c[2] as f64, c[3] as f64, c[4] as f64, c[5] as f64];
                rotations.push(mat_from_6d(&six));
            }
        }
        Ok(BodyMotion { fps, root, rotations, joints, origin: [0.0, 0.0] })
    }

    /// A BVH with `template`'s hierarchy and this motion. The root's position channels get
    /// `root + origin`; position channels of other joints keep `template`'s first frame
    /// (zero if it has none); rotation channels get Euler angles in each joint's own order.
    pub fn to_bvh(&self, template: &Bvh) -> Result<Bvh, MotionError> {
        if template.joints.len() != self.joints {
            return Err(MotionError::Shape { what: "template joints".into(), expected: self.joints, got: template.joints.len() });
        }
        let nch = template.num_channels();
        let base: Vec<f64> = if template.frames > 0 { template.frame(0).to_vec() } else { vec![0.0; nch] };
        let orders: Vec<_> = template.joints.iter().map(|j| j.rotation_order()).collect();
        let mut prev: Vec<[f64; 3]> = vec![[0.0; 3]; self.joints];
        let mut motion = Vec::with_capacity(self.frames() * nch);
        for f in 0..self.frames() {
            let mut off = 0;
            for (ji, joint) in template.joints.iter().enumerate() {
                let m = &self.rotations[f * self.joints + ji];
                let e = mat_to_euler_near(orders[ji], m, prev[ji]);
                prev[ji] = e;
                let mut k = 0;
                for (c, ch) in joint.channels.iter().enumerate() {
                    let v = if ch.is_rotation() {
                        let v = if k < 3 { e[k] } else { 0.0 };
                        k += 1;
                        v
                    } else if ji == 0 {
                        let r = self.root[f];
                        match ch.axis().index() {
                            0 => r[0] + self.origin[0],
                            1 => r[1],
                            _ => r[2] + self.origin[1],
                        }
                    } else {
                        base[off + c]
                    };
                    motion.push(v);
                }
                off += joint.channels.len();
            }
        }
        Ok(Bvh { joints: template.joints.clone(), frame_time: 1.0 / self.fps, frames: self.frames(), motion })
    }

    /// Global joint positions, `frames × joints` (root x/z relative, as stored).
    pub fn global_positions(&self, skel: &Skeleton) -> Vec<[f64; 3]> {
        let mut out = Vec::with_capacity(self.frames() * self.joints);
        for (f, r) in self.root.iter().enumerate() {
            out.extend(skel.fk(*r, &self.rotations[f * self.joints..(f + 1) * self.joints]));
        }
        out
    }

    /// The positions every motion metric and the FGD encoder read: per frame the joints' global
    /// positions with that frame's root horizontal position (x, z) subtracted, flat
    /// `[x₀, y₀, z₀, x₁, …]`, `frames × 3·joints` (the skeleton's units, cm for BEAT).
    pub fn root_relative_positions(&self, skel: &Skeleton) -> Vec<f64> {
        let g = self.global_positions(skel);
        let j = self.joints;
        let mut out = Vec::with_capacity(g.len() * 3);
        for row in g.chunks_exact(j.max(1)) {
            let (rx, rz) = (row[0][0], row[0][2]);
            for p in row {
                out.extend_from_slice(&[p[0] - rx, p[1], p[2] - rz]);
            }
        }
        out
    }

    /// BEAT's Euler form of a joint subset (e.g. the 141-d upper body), `frames × 3·n`
    /// degrees, computed through [`BodyMotion::to_bvh`] on `template`.
    pub fn euler_subset(&self, template: &Bvh, subset: crate::skeleton::JointSubset) -> Result<Vec<f64>, MotionError> {
        subset.euler_features(&self.to_bvh(template)?)
    }

    /// Resample to another frame rate (root linear, rotations slerp).
    pub fn resample(&self, target_fps: f64) -> BodyMotion {
        let (root, rotations) = resample_pose(&self.root, &self.rotations, self.joints, self.fps, target_fps);
        BodyMotion { fps: target_fps, root, rotations, joints: self.joints, origin: self.origin }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{angle_between, euler_to_mat, EulerOrder};
    use crate::skeleton::{beat_bvh, beat_skeleton};

    /// A 120 fps BEAT-skeleton take: the standing pose with a waving arm and a walking root.
    fn synthetic_take(frames: usize) -> Bvh {
        let b = beat_bvh();
        let nch = b.num_channels();
        let arm = b.channel_offset(b.joint_index("RightArm").unwrap());
        let mut motion = Vec::with_capacity(frames * nch);
        for f in 0..frames {
            let t = f as f64 / 120.0;
            let mut row = b.frame(1).to_vec();
            row[0] += 10.0 * t;
            row[2] -= 5.0 * t;
            row[arm] += 40.0 * (2.0 * t).sin();
            row[arm + 2] += 170.0 * (1.5 * t).sin(); // crosses ±180 territory with the pose
            motion.extend(row);
        }
        Bvh { joints: b.joints.clone(), frame_time: 1.0 / 120.0, frames, motion }
    }

    #[test]
    fn features_have_beat_width() {
        let take = synthetic_take(240);
        let m = BodyMotion::from_bvh(&take, 30.0).unwrap();
        assert_eq!(m.frames(), 60);
        let f = m.to_features();
        assert_eq!(f.len(), 60 * BODY_DIM);
        assert_eq!(BODY_DIM, 453);
        // Root x, z relative to first frame; y absolute.
        assert_eq!(f[0], 0.0);
        assert_eq!(f[2], 0.0);
        assert!((f[1] as f64 - take.frame(0)[1]).abs() < 1e-4);
        assert_eq!(m.origin, [take.frame(0)[0], take.frame(0)[2]]);
    }

    #[test]
    fn bvh_round_trip_through_features() {
        let take = synthetic_take(121);
        let m = BodyMotion::from_bvh(&take, 120.0).unwrap();
        let back = BodyMotion::from_features(&m.to_features(), m.frames(), m.joints, 120.0).unwrap();
        let mut back = back;
        back.origin = m.origin;
        let out = back.to_bvh(&take).unwrap();
        assert_eq!(out.frames, take.frames);
        // Same global positions (f32 precision).
        let skel = beat_skeleton();
        for f in [0, 37, 120] {
            let a = take.global_positions(f);
            let b = out.global_positions(f);
            for (p, q) in a.iter().zip(&b) {
                for k in 0..3 {
                    assert!((p[k] - q[k]).abs() < 1e-3, "frame {f}: {p:?} vs {q:?}");
                }
            }
            // And the same local rotations.
            for j in 0..skel.num_joints() {
                assert!(angle_between(&take.local_rotation(f, j), &out.local_rotation(f, j)) < 1e-5);
            }
        }
        // Euler curves are continuous (no 360° jumps).
        for f in 1..out.frames {
            for (a, b) in out.frame(f - 1).iter().zip(out.frame(f)).skip(3) {
                assert!((a - b).abs() < 30.0, "jump {a} -> {b} at frame {f}");
            }
        }
    }

    #[test]
    fn global_positions_match_bvh_fk() {
        let take = synthetic_take(8);
        let m = BodyMotion::from_bvh(&take, 120.0).unwrap();
        let skel = beat_skeleton();
        let g = m.global_positions(&skel);
        let j = m.joints;
        for f in 0..8 {
            let want = take.global_positions(f);
            for i in 0..j {
                let p = g[f * j + i];
                let w = want[i];
                assert!((p[0] + m.origin[0] - w[0]).abs() < 1e-9);
                assert!((p[1] - w[1]).abs() < 1e-9);
                assert!((p[2] + m.origin[1] - w[2]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn upper_body_141_from_body_motion() {
        let take = synthetic_take(16);
        let m = BodyMotion::from_bvh(&take, 120.0).unwrap();
        let e = m.euler_subset(&take, crate::skeleton::JointSubset::UpperBody).unwrap();
        assert_eq!(e.len(), 16 * 141);
        let want = crate::skeleton::JointSubset::UpperBody.euler_features(&take).unwrap();
        for (a, b) in e.iter().zip(&want) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn from_features_rejects_bad_shapes() {
        assert!(BodyMotion::from_features(&[0.0; 452], 1, 75, 30.0).is_err());
        let mut f = vec![0.0f32; 453];
        f[7] = f32::NAN;
        let e = BodyMotion::from_features(&f, 1, 75, 30.0).unwrap_err();
        assert!(e.to_string().contains("column 7"), "{e}");
        // Zero 6D vectors still give valid rotations.
        let m = BodyMotion::from_features(&[0.0; 453], 1, 75, 30.0).unwrap();
        let id = euler_to_mat(EulerOrder::XYZ, [0.0; 3]);
        assert!(m.rotations.iter().all(|r| r.iter().flatten().all(|v| v.is_finite())));
        let _ = id;
        assert!(m.to_bvh(&beat_bvh()).is_ok());
        let mut small = beat_bvh();
        small.joints.truncate(3);
        assert!(m.to_bvh(&small).is_err());
    }
}
