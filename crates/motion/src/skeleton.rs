//! The skeleton (hierarchy + offsets + per-joint Euler orders), the embedded BEAT skeleton,
//! forward kinematics and joint subsets.
//!
//! Forward kinematics, for joints stored parent-first:
//! `G_root = L_root`, `p_root = root_pos + offset_root`;
//! `G_j = G_parent(j) · L_j`, `p_j = p_parent(j) + G_parent(j) · offset_j`.
//! (Position channels of non-root joints are not part of this fixed-skeleton form; use
//! [`crate::bvh::Bvh::global_positions`] for files that animate them.)
//!
//! Upper body: BEAT's `spine_neck_141` joint list (PantoMatrix/BEAT `data_tools.py`, used by
//! its FGD/evaluation and by UnifiedGesture's BEAT configs): Spine, Neck, Neck1, then per side
//! Shoulder, Arm, ForeArm, Hand and the fingers (Middle1-3, Ring, Ring1-3, Pinky,
//! Pinky1-3, Index, Index1-3, Thumb1-3) — 47 joints × 3 Euler angles = 141 values. BEAT
//! names the joints in abbreviated form (`RArm1`); the table below spells them as the BEAT
//! BVH does (`RightForeArm`). Note BEAT's list leaves out Spine1-3 and Head, the finger tips
//! (…4) and HeadEnd; we keep it exactly for comparability.

use crate::bvh::{Bvh, Joint};
use crate::rotation::{mat_mul, mat_vec, EulerOrder, Mat3};

/// The BEAT skeleton BVH (75 joints; frame 0 all zeros = T-pose, frame 1 a standing pose).
pub const BEAT_SKELETON_BVH: &str = include_str!("../../../assets/beat_skeleton.bvh");

/// BEAT's 47 upper-body joints (`spine_neck_141`), in BEAT's order.
pub const BEAT_UPPER_BODY: [&str; 47] = [
    "Spine",
    "Neck",
    "Neck1",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "RightHandMiddle1",
    "RightHandMiddle2",
    "RightHandMiddle3",
    "RightHandRing",
    "RightHandRing1",
    "RightHandRing2",
    "RightHandRing3",
    "RightHandPinky",
    "RightHandPinky1",
    "RightHandPinky2",
    "RightHandPinky3",
    "RightHandIndex",
    "RightHandIndex1",
    "RightHandIndex2",
    "RightHandIndex3",
    "RightHandThumb1",
    "RightHandThumb2",
    "RightHandThumb3",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "LeftHandMiddle1",
    "LeftHandMiddle2",
    "LeftHandMiddle3",
    "LeftHandRing",
    "LeftHandRing1",
    "LeftHandRing2",
    "LeftHandRing3",
    "LeftHandPinky",
    "LeftHandPinky1",
    "LeftHandPinky2",
    "LeftHandPinky3",
    "LeftHandIndex",
    "LeftHandIndex1",
    "LeftHandIndex2",
    "LeftHandIndex3",
    "LeftHandThumb1",
    "LeftHandThumb2",
    "LeftHandThumb3",
];

/// Errors of skeleton-level operations (wrong sizes, missing joints).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    #[error("joint '{0}' not found in the skeleton")]
    MissingJoint(String),
    #[error("{what}: expected {expected} values, got {got}")]
    Shape { what: String, expected: usize, got: usize },
    #[error("{0}")]
    Invalid(String),
}

/// Hierarchy, offsets and Euler orders, without motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    pub offsets: Vec<[f64; 3]>,
    /// Each joint's Euler order (from its rotation channels).
    pub orders: Vec<EulerOrder>,
    pub end_sites: Vec<Option<[f64; 3]>>,
}

impl Skeleton {
    /// The skeleton of a BVH (its joints are already parent-first).
    pub fn from_bvh(b: &Bvh) -> Skeleton {
        Skeleton {
            names: b.joints.iter().map(|j| j.name.clone()).collect(),
            parents: b.joints.iter().enumerate().map(|(i, j)| j.parent.filter(|&p| p < i)).collect(),
            offsets: b.joints.iter().map(|j| j.offset).collect(),
            orders: b.joints.iter().map(Joint::rotation_order).collect(),
            end_sites: b.joints.iter().map(|j| j.end_site).collect(),
        }
    }

    pub fn num_joints(&self) -> usize {
        self.names.len()
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Global joint positions for one pose: `local` holds one rotation per joint.
    /// Extra or missing rotations are treated as identity beyond `local.len()`.
    pub fn fk(&self, root_pos: [f64; 3], local: &[Mat3]) -> Vec<[f64; 3]> {
        let (pos, _) = self.fk_with_rotations(root_pos, local);
        pos
    }

    /// Global positions and global rotations for one pose.
    pub fn fk_with_rotations(&self, root_pos: [f64; 3], local: &[Mat3]) -> (Vec<[f64; 3]>, Vec<Mat3>) {
        let n = self.num_joints();
        let mut gpos = vec![[0.0; 3]; n];
        let mut grot = vec![crate::rotation::IDENTITY; n];
        for i in 0..n {
            let l = local.get(i).copied().unwrap_or(crate::rotation::IDENTITY);
            let o = self.offsets[i];
            match self.parents[i] {
                None => {
                    gpos[i] = [root_pos[0] + o[0], root_pos[1] + o[1], root_pos[2] + o[2]];
                    grot[i] = l;
                }
                Some(p) => {
                    let v = mat_vec(&grot[p], &o);
                    gpos[i] = [gpos[p][0] + v[0], gpos[p][1] + v[1], gpos[p][2] + v[2]];
                    grot[i] = mat_mul(&grot[p], &l);
                }
            }
        }
        (gpos, grot)
    }

    /// Positions of the End Sites (in joint order, only joints that have one) for a pose
    /// whose global positions/rotations come from [`Skeleton::fk_with_rotations`].
    pub fn end_site_positions(&self, gpos: &[[f64; 3]], grot: &[Mat3]) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for i in 0..self.num_joints() {
            if let Some(e) = self.end_sites[i] {
                let v = mat_vec(&grot[i], &e);
                out.push([gpos[i][0] + v[0], gpos[i][1] + v[1], gpos[i][2] + v[2]]);
            }
        }
        out
    }

    /// FK over many frames: `roots` has one position per frame, `local` `frames × joints`
    /// rotations. Returns `frames × joints` positions, row-major.
    pub fn fk_frames(&self, roots: &[[f64; 3]], local: &[Mat3]) -> Result<Vec<[f64; 3]>, MotionError> {
        let n = self.num_joints();
        if local.len() != roots.len() * n {
            return Err(MotionError::Shape {
                what: "fk_frames rotations (frames × joints)".into(),
                expected: roots.len() * n,
                got: local.len(),
            });
        }
        let mut out = Vec::with_capacity(roots.len() * n);
        for (f, r) in roots.iter().enumerate() {
            out.extend(self.fk(*r, &local[f * n..(f + 1) * n]));
        }
        Ok(out)
    }

    /// Children of each joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.num_joints()];
        for (i, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                c[*p].push(i);
            }
        }
        c
    }
}

/// The embedded BEAT skeleton file (parsed; it is known to be valid).
pub fn beat_bvh() -> Bvh {
    let (b, _) = Bvh::parse(BEAT_SKELETON_BVH, "assets/beat_skeleton.bvh").expect("embedded assets/beat_skeleton.bvh parses");
    b
}

/// The BEAT skeleton: 75 joints, XYZ order everywhere.
pub fn beat_skeleton() -> Skeleton {
    Skeleton::from_bvh(&beat_bvh())
}

/// Which joints a representation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum JointSubset {
    /// Every joint of the skeleton.
    #[default]
    Full,
    /// BEAT's 47 upper-body joints ([`BEAT_UPPER_BODY`]).
    UpperBody,
}

impl JointSubset {
    /// Parse "full" / "upper" / "upper_body" / "spine_neck_141".
    pub fn parse(s: &str) -> Option<JointSubset> {
        match s.to_ascii_lowercase().as_str() {
            "full" | "all" => Some(JointSubset::Full),
            "upper" | "upper_body" | "upperbody" | "spine_neck_141" => Some(JointSubset::UpperBody),
            _ => None,
        }
    }

    /// Joint indices of the subset in `names` (a skeleton's joint names), in subset order.
    pub fn indices(&self, names: &[String]) -> Result<Vec<usize>, MotionError> {
        match self {
            JointSubset::Full => Ok((0..names.len()).collect()),
            JointSubset::UpperBody => BEAT_UPPER_BODY
                .iter()
                .map(|n| names.iter().position(|m| m == n).ok_or_else(|| MotionError::MissingJoint(n.to_string())))
                .collect(),
        }
    }

    /// BEAT's Euler form: for every frame, the subset's joints' rotation channel values in
    /// file order (degrees), 3 per joint → `frames × 3·n` (141 per frame for UpperBody on
    /// BEAT). Joints with fewer than three rotation channels are padded with zeros.
    pub fn euler_features(&self, bvh: &Bvh) -> Result<Vec<f64>, MotionError> {
        let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
        let idx = self.indices(&names)?;
        let offs = bvh.channel_offsets();
        let mut out = Vec::with_capacity(bvh.frames * idx.len() * 3);
        for f in 0..bvh.frames {
            let row = bvh.frame(f);
            for &j in &idx {
                let mut k = 0;
                for (c, ch) in bvh.joints[j].channels.iter().enumerate() {
                    if ch.is_rotation() && k < 3 {
                        out.push(row[offs[j] + c]);
                        k += 1;
                    }
                }
                out.extend(std::iter::repeat_n(0.0, 3 - k));
            }
        }
        Ok(out)
    }

    /// Inverse of [`JointSubset::euler_features`]: a BVH with `template`'s hierarchy where
    /// every frame starts as a copy of `template.frame(base_frame)` (BEAT's reference fills
    /// the joints outside the subset from a base frame the same way) and the subset's
    /// rotation channels come from `data` (`frames × 3·n`).
    pub fn bvh_from_euler(&self, template: &Bvh, base_frame: usize, data: &[f64], fps: f64) -> Result<Bvh, MotionError> {
        if base_frame >= template.frames {
            return Err(MotionError::Invalid(format!("base frame {base_frame} outside the template's {} frames", template.frames)));
        }
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(MotionError::Invalid(format!("fps {fps} is not positive")));
        }
        let names: Vec<String> = template.joints.iter().map(|j| j.name.clone()).collect();
        let idx = self.indices(&names)?;
        let width = idx.len() * 3;
        if width == 0 || !data.len().is_multiple_of(width) {
            return Err(MotionError::Shape { what: "Euler subset data (frames × 3·joints)".into(), expected: width, got: data.len() });
        }
        let frames = data.len() / width;
        let offs = template.channel_offsets();
        let base = template.frame(base_frame);
        let mut motion = Vec::with_capacity(frames * base.len());
        for f in 0..frames {
            let start = motion.len();
            motion.extend_from_slice(base);
            for (s, &j) in idx.iter().enumerate() {
                let mut k = 0;
                for (c, ch) in template.joints[j].channels.iter().enumerate() {
                    if ch.is_rotation() && k < 3 {
                        motion[start + offs[j] + c] = data[f * width + s * 3 + k];
                        k += 1;
                    }
                }
            }
        }
        Ok(Bvh { joints: template.joints.clone(), frame_time: 1.0 / fps, frames, motion })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beat_skeleton_shape() {
        let b = beat_bvh();
        assert_eq!(b.joints.len(), 75);
        assert_eq!(b.num_channels(), 228);
        assert_eq!(b.frames, 2);
        assert_eq!(b.fps(), 120.0);
        assert_eq!(b.joints.iter().filter(|j| j.end_site.is_some()).count(), 13);
        let s = beat_skeleton();
        assert!(s.orders.iter().all(|o| *o == EulerOrder::XYZ));
        assert_eq!(s.names[0], "Hips");
        assert_eq!(JointSubset::UpperBody.indices(&s.names).unwrap().len(), 47);
        assert!(b.frame(0).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn t_pose_arms_along_x() {
        let b = beat_bvh();
        let s = Skeleton::from_bvh(&b);
        let p = s.fk(b.position_channels(0, 0), &b.local_rotations(0));
        let j = |n: &str| p[s.joint_index(n).unwrap()];
        let (ls, lh) = (j("LeftArm"), j("LeftHand"));
        let (rs, rh) = (j("RightArm"), j("RightHand"));
        // Arms horizontal, pointing to opposite sides along X.
        let l = [lh[0] - ls[0], lh[1] - ls[1], lh[2] - ls[2]];
        let r = [rh[0] - rs[0], rh[1] - rs[1], rh[2] - rs[2]];
        assert!(l[0].abs() > 50.0 && l[1].abs() < 1e-3 && l[2].abs() < 1e-3, "{l:?}");
        assert!(r[0].abs() > 50.0 && r[1].abs() < 1e-3 && r[2].abs() < 1e-3, "{r:?}");
        assert!(l[0] * r[0] < 0.0);
        // Head above hips, feet below.
        assert!(j("Head")[1] > j("Hips")[1] + 40.0);
        assert!(j("LeftFoot")[1] < j("Hips")[1] - 60.0);
        // Matches the general BVH FK.
        let g = b.global_positions(0);
        for (a, c) in p.iter().zip(&g) {
            for k in 0..3 {
                assert!((a[k] - c[k]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn standing_pose_lowers_the_arms() {
        let b = beat_bvh();
        let s = Skeleton::from_bvh(&b);
        let p = s.fk(b.position_channels(1, 0), &b.local_rotations(1));
        let g = b.global_positions(1);
        for (a, c) in p.iter().zip(&g) {
            for k in 0..3 {
                assert!((a[k] - c[k]).abs() < 1e-9);
            }
        }
        for side in ["Left", "Right"] {
            let sh = p[s.joint_index(&format!("{side}Arm")).unwrap()];
            let elbow = p[s.joint_index(&format!("{side}ForeArm")).unwrap()];
            let hand = p[s.joint_index(&format!("{side}Hand")).unwrap()];
            // Upper arm (30.6 long) hangs: elbow well below the shoulder, hand below too.
            assert!(elbow[1] < sh[1] - 20.0, "{side} arm not lowered: {sh:?} {elbow:?}");
            assert!(hand[1] < sh[1], "{side} hand above shoulder: {sh:?} {hand:?}");
        }
        // Bone lengths are preserved by FK.
        let t = s.fk([0.0; 3], &b.local_rotations(0));
        for i in 1..s.num_joints() {
            let par = s.parents[i].unwrap();
            let d =
                |q: &Vec<[f64; 3]>| ((q[i][0] - q[par][0]).powi(2) + (q[i][1] - q[par][1]).powi(2) + (q[i][2] - q[par][2]).powi(2)).sqrt();
            assert!((d(&p) - d(&t)).abs() < 1e-9);
        }
    }

    #[test]
    fn upper_body_euler_round_trip() {
        let b = beat_bvh();
        let e = JointSubset::UpperBody.euler_features(&b).unwrap();
        assert_eq!(e.len(), 2 * 141);
        let back = JointSubset::UpperBody.bvh_from_euler(&b, 1, &e, 120.0).unwrap();
        assert_eq!(back.frames, 2);
        // Frame 1 fully reproduced (subset from data, rest from base frame 1).
        assert_eq!(back.frame(1), b.frame(1));
        // Frame 0: subset from frame 0 (zeros), the rest (legs, hips) from base frame 1.
        let hips = b.joint_index("LeftUpLeg").unwrap();
        let o = b.channel_offset(hips);
        assert_eq!(back.frame(0)[o..o + 3], b.frame(1)[o..o + 3]);
        let arm = b.joint_index("LeftArm").unwrap();
        let o = b.channel_offset(arm);
        assert!(back.frame(0)[o..o + 3].iter().all(|v| *v == 0.0));
        assert!(JointSubset::UpperBody.bvh_from_euler(&b, 1, &e[..100], 30.0).is_err());
    }
}
