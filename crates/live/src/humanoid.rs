//! BEAT skeleton → Unity humanoid: which BEAT joint drives which `HumanBodyBones` bone, and
//! the conversion of BEAT's local rotations to the local rotations a humanoid receiver (a VMC
//! marionette: EVMC4U, VSeeFace, VMC4UE …) applies to its bones.
//!
//! **Rest pose.** A VMC receiver drives a humanoid whose T-pose has identity local rotations
//! (UniVRM's normalised bones: every bone's axes aligned with the avatar's). The BEAT
//! skeleton's rest pose (all rotations zero, `assets/beat_skeleton.bvh`) is itself a T-pose:
//! the arms and fingers lie along ±X (right arm to −X), the legs straight down −Y, the toes
//! along +Z, the character faces +Z (tested below). With BVH rest rotations all identity,
//! the rest global rotation `G_rest` of every joint is the identity, so the rotation relative
//! to rest `Δ = G(t)·G_rest⁻¹` is the global rotation `G(t)` and a humanoid bone's local
//! rotation is `L_bone = Δ_parent⁻¹ · Δ_bone = G(src(parent))ᵀ · G(src(bone))`, where `src` is
//! the BEAT joint whose global rotation the bone takes (`rotation_from` in the table). No
//! further correction is needed; a skeleton whose rest pose is not a T-pose would need
//! `G_rest` here.
//!
//! **Folded joints.** BEAT has joints the humanoid lacks. A bone's rotation is taken from
//! the deepest joint of its BEAT segment, so the local rotations of the joints in between
//! compose into it: `UpperChest = Spine2·Spine3`, `Neck = Neck·Neck1`, `Head = Head·HeadEnd`,
//! `Foot = Foot·ForeFoot`, `Toes = ToeBase·ToeBaseEnd`, each finger's `Distal = 3·4` (the
//! `*4` tips and `*End` joints only move an End Site). The hand's metacarpal joints
//! (`RightHandIndex`, `RightHandRing`, `RightHandPinky`, which branch off the hand, the thumb
//! hanging off `RightHandIndex`) cannot fold into the hand (three of them, one hand): they
//! compose into the proximal phalanges below them, which the formula above does by itself.
//!
//! **Handedness.** BVH is right-handed Y-up in centimetres; Unity is left-handed Y-up in
//! metres, both facing +Z. The change of basis is the mirror `M = diag(−1, 1, 1)`: a position
//! becomes `(−x, y, z)/100` and a rotation `R` becomes `M·R·M`. A rotation by θ about the
//! unit axis `a` mirrored this way is the rotation by θ about `det(M)·M·a = (a_x, −a_y, −a_z)`,
//! so the quaternion `(w, x, y, z)` becomes `(w, x, −y, −z)` (tested against `M·R·M`).
//! The BEAT right arm (−X) lands on Unity's right (+X).

use unigesture_motion::rotation::{mat_mul, mat_to_quat, transpose, IDENTITY};
use unigesture_motion::{Mat3, Quat, Skeleton};

/// BVH units per metre (BEAT is in centimetres).
pub const UNITS_PER_METER: f64 = 100.0;

/// One row of the mapping: the humanoid bone, its humanoid parent, the BEAT joint at its
/// position and the BEAT joint whose global rotation it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoneSpec {
    /// Unity `HumanBodyBones` name.
    pub bone: &'static str,
    pub parent: Option<&'static str>,
    pub joint: &'static str,
    /// `joint` or a joint below it (the folded ones in between compose into this bone).
    pub rotation_from: &'static str,
}

const fn bone(bone: &'static str, parent: Option<&'static str>, joint: &'static str, rotation_from: &'static str) -> BoneSpec {
    BoneSpec { bone, parent, joint, rotation_from }
}

/// The 52 humanoid bones driven from BEAT, parents first (Unity's optional Eye and Jaw
/// bones have no BEAT joint).
pub const HUMANOID_BONES: [BoneSpec; 52] = [
    bone("Hips", None, "Hips", "Hips"),
    bone("Spine", Some("Hips"), "Spine", "Spine"),
    bone("Chest", Some("Spine"), "Spine1", "Spine1"),
    bone("UpperChest", Some("Chest"), "Spine2", "Spine3"),
    bone("Neck", Some("UpperChest"), "Neck", "Neck1"),
    bone("Head", Some("Neck"), "Head", "HeadEnd"),
    bone("LeftShoulder", Some("UpperChest"), "LeftShoulder", "LeftShoulder"),
    bone("LeftUpperArm", Some("LeftShoulder"), "LeftArm", "LeftArm"),
    bone("LeftLowerArm", Some("LeftUpperArm"), "LeftForeArm", "LeftForeArm"),
    bone("LeftHand", Some("LeftLowerArm"), "LeftHand", "LeftHand"),
    bone("LeftThumbProximal", Some("LeftHand"), "LeftHandThumb1", "LeftHandThumb1"),
    bone("LeftThumbIntermediate", Some("LeftThumbProximal"), "LeftHandThumb2", "LeftHandThumb2"),
    bone("LeftThumbDistal", Some("LeftThumbIntermediate"), "LeftHandThumb3", "LeftHandThumb4"),
    bone("LeftIndexProximal", Some("LeftHand"), "LeftHandIndex1", "LeftHandIndex1"),
    bone("LeftIndexIntermediate", Some("LeftIndexProximal"), "LeftHandIndex2", "LeftHandIndex2"),
    bone("LeftIndexDistal", Some("LeftIndexIntermediate"), "LeftHandIndex3", "LeftHandIndex4"),
    bone("LeftMiddleProximal", Some("LeftHand"), "LeftHandMiddle1", "LeftHandMiddle1"),
    bone("LeftMiddleIntermediate", Some("LeftMiddleProximal"), "LeftHandMiddle2", "LeftHandMiddle2"),
    bone("LeftMiddleDistal", Some("LeftMiddleIntermediate"), "LeftHandMiddle3", "LeftHandMiddle4"),
    bone("LeftRingProximal", Some("LeftHand"), "LeftHandRing1", "LeftHandRing1"),
    bone("LeftRingIntermediate", Some("LeftRingProximal"), "LeftHandRing2", "LeftHandRing2"),
    bone("LeftRingDistal", Some("LeftRingIntermediate"), "LeftHandRing3", "LeftHandRing4"),
    bone("LeftLittleProximal", Some("LeftHand"), "LeftHandPinky1", "LeftHandPinky1"),
    bone("LeftLittleIntermediate", Some("LeftLittleProximal"), "LeftHandPinky2", "LeftHandPinky2"),
    bone("LeftLittleDistal", Some("LeftLittleIntermediate"), "LeftHandPinky3", "LeftHandPinky4"),
    bone("RightShoulder", Some("UpperChest"), "RightShoulder", "RightShoulder"),
    bone("RightUpperArm", Some("RightShoulder"), "RightArm", "RightArm"),
    bone("RightLowerArm", Some("RightUpperArm"), "RightForeArm", "RightForeArm"),
    bone("RightHand", Some("RightLowerArm"), "RightHand", "RightHand"),
    bone("RightThumbProximal", Some("RightHand"), "RightHandThumb1", "RightHandThumb1"),
    bone("RightThumbIntermediate", Some("RightThumbProximal"), "RightHandThumb2", "RightHandThumb2"),
    bone("RightThumbDistal", Some("RightThumbIntermediate"), "RightHandThumb3", "RightHandThumb4"),
    bone("RightIndexProximal", Some("RightHand"), "RightHandIndex1", "RightHandIndex1"),
    bone("RightIndexIntermediate", Some("RightIndexProximal"), "RightHandIndex2", "RightHandIndex2"),
    bone("RightIndexDistal", Some("RightIndexIntermediate"), "RightHandIndex3", "RightHandIndex4"),
    bone("RightMiddleProximal", Some("RightHand"), "RightHandMiddle1", "RightHandMiddle1"),
    bone("RightMiddleIntermediate", Some("RightMiddleProximal"), "RightHandMiddle2", "RightHandMiddle2"),
    bone("RightMiddleDistal", Some("RightMiddleIntermediate"), "RightHandMiddle3", "RightHandMiddle4"),
    bone("RightRingProximal", Some("RightHand"), "RightHandRing1", "RightHandRing1"),
    bone("RightRingIntermediate", Some("RightRingProximal"), "RightHandRing2", "RightHandRing2"),
    bone("RightRingDistal", Some("RightRingIntermediate"), "RightHandRing3", "RightHandRing4"),
    bone("RightLittleProximal", Some("RightHand"), "RightHandPinky1", "RightHandPinky1"),
    bone("RightLittleIntermediate", Some("RightLittleProximal"), "RightHandPinky2", "RightHandPinky2"),
    bone("RightLittleDistal", Some("RightLittleIntermediate"), "RightHandPinky3", "RightHandPinky4"),
    bone("LeftUpperLeg", Some("Hips"), "LeftUpLeg", "LeftUpLeg"),
    bone("LeftLowerLeg", Some("LeftUpperLeg"), "LeftLeg", "LeftLeg"),
    bone("LeftFoot", Some("LeftLowerLeg"), "LeftFoot", "LeftForeFoot"),
    bone("LeftToes", Some("LeftFoot"), "LeftToeBase", "LeftToeBaseEnd"),
    bone("RightUpperLeg", Some("Hips"), "RightUpLeg", "RightUpLeg"),
    bone("RightLowerLeg", Some("RightUpperLeg"), "RightLeg", "RightLeg"),
    bone("RightFoot", Some("RightLowerLeg"), "RightFoot", "RightForeFoot"),
    bone("RightToes", Some("RightFoot"), "RightToeBase", "RightToeBaseEnd"),
];

/// The mapping resolved against a skeleton's joint indices.
#[derive(Debug, Clone)]
pub struct HumanoidMap {
    bones: Vec<MappedBone>,
}

/// One humanoid bone with its BEAT joint indices.
#[derive(Debug, Clone, PartialEq)]
pub struct MappedBone {
    pub name: &'static str,
    /// Index of the humanoid parent in [`HumanoidMap::bones`].
    pub parent: Option<usize>,
    pub joint: usize,
    pub rotation_from: usize,
    /// Local position in the parent's (rest-aligned) frame, Unity metres; for the hips, the
    /// rest position of the root (frames replace it with the frame's).
    pub rest_position: [f64; 3],
}

/// One frame of the humanoid: Unity coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanPose {
    /// The hips' position, metres, absolute.
    pub hips_position: [f64; 3],
    /// Local rotation per bone (in [`HumanoidMap::bones`] order), `[w, x, y, z]`, unit, `w ≥ 0`.
    pub rotations: Vec<Quat>,
}

/// Why a skeleton does not map onto the humanoid rig ([`HumanoidMap::new`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HumanoidError {
    #[error("the skeleton has no joint '{0}' (BEAT skeleton expected)")]
    MissingJoint(&'static str),
    #[error("humanoid {bone}: joint '{rotation_from}' is not below '{joint}'")]
    NotBelow { bone: &'static str, rotation_from: &'static str, joint: &'static str },
    #[error("humanoid {bone}: parent {parent} not listed before it")]
    ParentOrder { bone: &'static str, parent: &'static str },
}

impl HumanoidMap {
    /// Resolves [`HUMANOID_BONES`] against `skel`; errors name the missing joint or the row
    /// whose rotation joint does not lie below its joint.
    pub fn new(skel: &Skeleton) -> Result<HumanoidMap, HumanoidError> {
        let find = |name: &'static str| skel.joint_index(name).ok_or(HumanoidError::MissingJoint(name));
        let rest = skel.fk([0.0; 3], &[]);
        let mut bones: Vec<MappedBone> = Vec::with_capacity(HUMANOID_BONES.len());
        for spec in HUMANOID_BONES {
            let joint = find(spec.joint)?;
            let rotation_from = find(spec.rotation_from)?;
            if !is_at_or_below(skel, rotation_from, joint) {
                return Err(HumanoidError::NotBelow { bone: spec.bone, rotation_from: spec.rotation_from, joint: spec.joint });
            }
            let parent = match spec.parent {
                None => None,
                Some(p) => Some(bones.iter().position(|b| b.name == p).ok_or(HumanoidError::ParentOrder { bone: spec.bone, parent: p })?),
            };
            let from = parent.map_or([0.0; 3], |p| rest[bones[p].joint]);
            let d = rest[joint];
            let rest_position = unity_position([d[0] - from[0], d[1] - from[1], d[2] - from[2]]);
            bones.push(MappedBone { name: spec.bone, parent, joint, rotation_from, rest_position });
        }
        Ok(HumanoidMap { bones })
    }

    pub fn bones(&self) -> &[MappedBone] {
        &self.bones
    }

    /// Index of a bone by its Unity name.
    pub fn bone_index(&self, name: &str) -> Option<usize> {
        self.bones.iter().position(|b| b.name == name)
    }

    /// The humanoid pose for global rotations `grot` and global positions `gpos` of the
    /// skeleton (from `Skeleton::fk_with_rotations`).
    pub fn pose(&self, gpos: &[[f64; 3]], grot: &[Mat3]) -> HumanPose {
        let hips = &self.bones[0];
        let rotations = self.bones.iter().map(|b| unity_quat(mat_to_quat(&self.local_bvh(b, grot)))).collect();
        HumanPose { hips_position: unity_position(gpos[hips.joint]), rotations }
    }

    /// The bone's rotation relative to rest in the BVH world frame (`Δ_bone`), e.g. the head's
    /// orientation for Live Link.
    pub fn global_bvh(&self, bone: usize, grot: &[Mat3]) -> Mat3 {
        grot[self.bones[bone].rotation_from]
    }

    /// `Δ_parent⁻¹ · Δ_bone` in BVH coordinates.
    fn local_bvh(&self, b: &MappedBone, grot: &[Mat3]) -> Mat3 {
        let parent = b.parent.map_or(IDENTITY, |p| grot[self.bones[p].rotation_from]);
        mat_mul(&transpose(&parent), &grot[b.rotation_from])
    }
}

fn is_at_or_below(skel: &Skeleton, mut j: usize, ancestor: usize) -> bool {
    loop {
        if j == ancestor {
            return true;
        }
        match skel.parents[j] {
            Some(p) => j = p,
            None => return false,
        }
    }
}

/// BVH position (right-handed, Y up, BVH units) → Unity position (left-handed, Y up, metres).
pub fn unity_position(p: [f64; 3]) -> [f64; 3] {
    [-p[0] / UNITS_PER_METER, p[1] / UNITS_PER_METER, p[2] / UNITS_PER_METER]
}

/// BVH rotation `R` as a quaternion `[w, x, y, z]` → the Unity rotation `M·R·M` (mirror in X),
/// still `[w, x, y, z]` (Unity's `Quaternion(x, y, z, w)` takes them as `(q[1], q[2], q[3], q[0])`).
pub fn unity_quat(q: Quat) -> Quat {
    [q[0], q[1], -q[2], -q[3]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use unigesture_motion::beat_skeleton;
    use unigesture_motion::rotation::{axis_rotation, quat_mul, quat_to_mat};

    fn pose_of(skel: &Skeleton, map: &HumanoidMap, local: &[Mat3]) -> HumanPose {
        let (gpos, grot) = skel.fk_with_rotations([0.0, 90.0, 0.0], local);
        map.pose(&gpos, &grot)
    }

    fn assert_quat(a: Quat, b: Quat, what: &str) {
        let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs();
        assert!(d > 1.0 - 1e-9, "{what}: {a:?} vs {b:?}");
    }

    const ID: Quat = [1.0, 0.0, 0.0, 0.0];

    #[test]
    fn beat_rest_pose_is_a_t_pose_facing_z() {
        let skel = beat_skeleton();
        let p = skel.fk([0.0; 3], &[]);
        let dir = |a: &str, b: &str| {
            let (a, b) = (p[skel.joint_index(a).unwrap()], p[skel.joint_index(b).unwrap()]);
            let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            [d[0] / n, d[1] / n, d[2] / n]
        };
        let near = |d: [f64; 3], e: [f64; 3], what: &str| assert!((0..3).all(|k| (d[k] - e[k]).abs() < 1e-3), "{what}: {d:?}");
        for (s, x) in [("Right", -1.0), ("Left", 1.0)] {
            near(dir(&format!("{s}Arm"), &format!("{s}ForeArm")), [x, 0.0, 0.0], "upper arm");
            near(dir(&format!("{s}ForeArm"), &format!("{s}Hand")), [x, 0.0, 0.0], "forearm");
            near(dir(&format!("{s}Hand"), &format!("{s}HandMiddle1")), [x, 0.0, 0.0], "hand");
            near(dir(&format!("{s}HandMiddle1"), &format!("{s}HandMiddle4")), [x, 0.0, 0.0], "middle finger");
            near(dir(&format!("{s}UpLeg"), &format!("{s}Foot")), [0.0, -1.0, 0.0], "leg");
            near(dir(&format!("{s}ToeBase"), &format!("{s}ToeBaseEnd")), [0.0, 0.0, 1.0], "toes");
        }
        assert!(dir("Hips", "Head")[1] > 0.99, "spine up");
    }

    #[test]
    fn unity_quat_is_the_x_mirror() {
        let m = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for (k, r) in
            [axis_rotation(0, 0.3), axis_rotation(1, -1.1), axis_rotation(2, 2.0), mat_mul(&axis_rotation(0, 0.7), &axis_rotation(2, -0.4))]
                .iter()
                .enumerate()
        {
            let want = mat_mul(&mat_mul(&m, r), &m);
            let got = quat_to_mat(&unity_quat(mat_to_quat(r)));
            for i in 0..3 {
                for j in 0..3 {
                    assert!((want[i][j] - got[i][j]).abs() < 1e-12, "case {k}: {got:?} vs {want:?}");
                }
            }
        }
        assert_eq!(unity_position([10.0, 90.0, -5.0]), [-0.1, 0.9, -0.05]);
    }

    #[test]
    fn rest_pose_sends_identity_and_t_pose_offsets() {
        let skel = beat_skeleton();
        let map = HumanoidMap::new(&skel).unwrap();
        assert_eq!(map.bones().len(), 52);
        let pose = pose_of(&skel, &map, &[]);
        for (b, q) in map.bones().iter().zip(&pose.rotations) {
            assert_quat(*q, ID, b.name);
        }
        assert!((pose.hips_position[1] - 0.9).abs() < 1e-12);
        // The right arm lies along Unity's +X, the left along −X.
        let ua = map.bones()[map.bone_index("RightLowerArm").unwrap()].rest_position;
        assert!((ua[0] - 0.30623638).abs() < 1e-6 && ua[1].abs() < 1e-6 && ua[2].abs() < 1e-9, "{ua:?}");
        let ua = map.bones()[map.bone_index("LeftLowerArm").unwrap()].rest_position;
        assert!((ua[0] + 0.30623638).abs() < 1e-6, "{ua:?}");
    }

    #[test]
    fn one_joint_rotation_lands_on_its_bone_with_the_mirrored_axis() {
        let skel = beat_skeleton();
        let map = HumanoidMap::new(&skel).unwrap();
        for axis in 0..3 {
            let mut local = vec![IDENTITY; skel.num_joints()];
            local[skel.joint_index("RightForeArm").unwrap()] = axis_rotation(axis, 0.5);
            let pose = pose_of(&skel, &map, &local);
            let (s, c) = (0.25f64.sin(), 0.25f64.cos());
            // Mirror in X: the axis (1,0,0) stays, (0,1,0) and (0,0,1) flip.
            let want = match axis {
                0 => [c, s, 0.0, 0.0],
                1 => [c, 0.0, -s, 0.0],
                _ => [c, 0.0, 0.0, -s],
            };
            for (b, q) in map.bones().iter().zip(&pose.rotations) {
                assert_quat(*q, if b.name == "RightLowerArm" { want } else { ID }, b.name);
            }
        }
    }

    #[test]
    fn folded_joints_compose() {
        let skel = beat_skeleton();
        let map = HumanoidMap::new(&skel).unwrap();
        let j = |n: &str| skel.joint_index(n).unwrap();
        let b = |n: &str| map.bone_index(n).unwrap();
        let mut local = vec![IDENTITY; skel.num_joints()];
        local[j("Spine2")] = axis_rotation(0, 0.1);
        local[j("Spine3")] = axis_rotation(0, 0.2);
        local[j("Neck1")] = axis_rotation(1, 0.3);
        local[j("RightHandIndex")] = axis_rotation(2, 0.4);
        local[j("LeftHandMiddle4")] = axis_rotation(2, 0.5);
        let pose = pose_of(&skel, &map, &local);
        let half = |a: f64| (a / 2.0).sin_cos();
        let (s, c) = half(0.3);
        assert_quat(pose.rotations[b("UpperChest")], [c, s, 0.0, 0.0], "UpperChest = Spine2·Spine3");
        assert_quat(pose.rotations[b("Neck")], [c, 0.0, -s, 0.0], "Neck = Neck·Neck1");
        // The index metacarpal composes into the proximal bones below it (index and thumb),
        // not into the hand.
        let (s, c) = half(0.4);
        for n in ["RightIndexProximal", "RightThumbProximal"] {
            assert_quat(pose.rotations[b(n)], [c, 0.0, 0.0, -s], n);
        }
        let (s, c) = half(0.5);
        assert_quat(pose.rotations[b("LeftMiddleDistal")], [c, 0.0, 0.0, -s], "distal = 3·4");
        let moved = ["UpperChest", "Neck", "RightIndexProximal", "RightThumbProximal", "LeftMiddleDistal"];
        for (bone, q) in map.bones().iter().zip(&pose.rotations) {
            if !moved.contains(&bone.name) {
                assert_quat(*q, ID, bone.name);
            }
        }
    }

    /// With the folded joints at rest, the humanoid's own forward kinematics (Unity
    /// coordinates, the local positions and rotations sent) puts every bone where the
    /// mirrored BEAT joint is.
    #[test]
    fn humanoid_fk_matches_mirrored_beat_positions() {
        let skel = beat_skeleton();
        let map = HumanoidMap::new(&skel).unwrap();
        let mut local = vec![IDENTITY; skel.num_joints()];
        for (k, b) in map.bones().iter().enumerate() {
            let t = k as f64;
            local[b.joint] = mat_mul(
                &axis_rotation(0, 0.3 * (t * 0.7).sin()),
                &mat_mul(&axis_rotation(1, 0.4 * (t * 1.3).cos()), &axis_rotation(2, 0.2 * t.sin())),
            );
        }
        let root = [12.0, 95.0, -7.0];
        let (gpos, grot) = skel.fk_with_rotations(root, &local);
        let pose = map.pose(&gpos, &grot);
        let mut uglob: Vec<Quat> = Vec::new();
        let mut upos: Vec<[f64; 3]> = Vec::new();
        for (k, b) in map.bones().iter().enumerate() {
            let (q, p) = match b.parent {
                None => (pose.rotations[k], pose.hips_position),
                Some(par) => {
                    let v = unigesture_motion::rotation::mat_vec(&quat_to_mat(&uglob[par]), &b.rest_position);
                    (quat_mul(&uglob[par], &pose.rotations[k]), [upos[par][0] + v[0], upos[par][1] + v[1], upos[par][2] + v[2]])
                }
            };
            let want = unity_position(gpos[b.joint]);
            assert!((0..3).all(|i| (p[i] - want[i]).abs() < 1e-9), "{}: {p:?} vs {want:?}", b.name);
            uglob.push(q);
            upos.push(p);
        }
    }
}
