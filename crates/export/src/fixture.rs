//! A synthetic clip for examples, tests and benchmarks: a 9-joint figure waving its right arm.
//!
//! It carries its own small forward kinematics in glTF quaternion order (`[x, y, z, w]`) so that
//! the writers can be exercised without a model; the pipeline's clips are built by
//! [`crate::Animation`] from unigesture-motion's skeleton and forward kinematics.

use crate::clip::{Clip, FaceCurves};

/// Quaternion helpers in glTF order `[x, y, z, w]` for this fixture only (the project's rotation
/// math lives in unigesture_motion::rotation).
pub mod quat {
    pub fn mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        let [ax, ay, az, aw] = a;
        let [bx, by, bz, bw] = b;
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    }

    /// `q · v · q*`.
    pub fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
        let [x, y, z, w] = q;
        // t = 2 (u × v); v' = v + w t + u × t
        let t = [2.0 * (y * v[2] - z * v[1]), 2.0 * (z * v[0] - x * v[2]), 2.0 * (x * v[1] - y * v[0])];
        [v[0] + w * t[0] + (y * t[2] - z * t[1]), v[1] + w * t[1] + (z * t[0] - x * t[2]), v[2] + w * t[2] + (x * t[1] - y * t[0])]
    }

    pub fn normalize(q: [f32; 4]) -> [f32; 4] {
        let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
        q.map(|x| x / n)
    }

    pub fn axis_angle(axis: [f32; 3], angle: f32) -> [f32; 4] {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let s = (angle / 2.0).sin() / n;
        [axis[0] * s, axis[1] * s, axis[2] * s, (angle / 2.0).cos()]
    }
}

/// Forward kinematics with the module's conventions.
pub fn fk(parents: &[Option<usize>], offsets: &[[f32; 3]], root: &[[f32; 3]], rot: &[[f32; 4]]) -> Vec<[f32; 3]> {
    let j = parents.len();
    let mut out = Vec::with_capacity(rot.len());
    for (f, r) in root.iter().enumerate() {
        let mut g = vec![[0.0, 0.0, 0.0, 1.0f32]; j];
        let mut p = vec![[0.0f32; 3]; j];
        for i in 0..j {
            let q = rot[f * j + i];
            match parents[i] {
                None => {
                    g[i] = q;
                    p[i] = *r;
                }
                Some(pa) => {
                    let o = quat::rotate(g[pa], offsets[i]);
                    p[i] = [p[pa][0] + o[0], p[pa][1] + o[1], p[pa][2] + o[2]];
                    g[i] = quat::mul(g[pa], q);
                }
            }
        }
        out.extend(p);
    }
    out
}

/// A 9-joint figure (cm) waving its right arm; `still` keeps every frame the same.
pub fn waving(frames: usize, still: bool) -> Clip {
    let names = ["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "RightArm", "RightForeArm", "LeftUpLeg", "RightUpLeg"];
    let parents = vec![None, Some(0), Some(1), Some(1), Some(3), Some(1), Some(5), Some(0), Some(0)];
    let offsets = vec![
        [0.0, 0.0, 0.0],
        [0.0, 40.0, 0.0],
        [0.0, 25.0, 0.0],
        [15.0, 20.0, 0.0],
        [25.0, 0.0, 0.0],
        [-15.0, 20.0, 0.0],
        [-25.0, 0.0, 0.0],
        [10.0, -45.0, 0.0],
        [-10.0, -45.0, 0.0],
    ];
    let fps = 30.0;
    let mut root = Vec::new();
    let mut rot = Vec::new();
    for f in 0..frames {
        let t = if still { 0.0 } else { f as f32 / fps };
        root.push([0.0, 95.0, 3.0 * t]);
        for i in 0..names.len() {
            let q = match i {
                5 => quat::axis_angle([0.0, 0.0, 1.0], -1.2 * (2.0 * t).sin()),
                6 => quat::axis_angle([0.0, 1.0, 0.0], 0.8 * (3.0 * t).sin()),
                2 => quat::axis_angle([0.0, 1.0, 0.0], 0.3 * t.sin()),
                _ => [0.0, 0.0, 0.0, 1.0],
            };
            rot.push(q);
        }
    }
    let positions = fk(&parents, &offsets, &root, &rot);
    // the head's End Site, 15 cm above it in its own frame
    let head_top = |pos: &[[f32; 3]], rot: &[[f32; 4]], parents: &[Option<usize>]| {
        let mut g = rot[2];
        let mut p = parents[2];
        while let Some(i) = p {
            g = quat::mul(rot[i], g);
            p = parents[i];
        }
        let o = quat::rotate(g, [0.0, 15.0, 0.0]);
        [pos[2][0] + o[0], pos[2][1] + o[1], pos[2][2] + o[2]]
    };
    let ends = (0..frames).map(|f| head_top(&positions[f * names.len()..], &rot[f * names.len()..], &parents)).collect();
    let face_names = ["jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "browInnerUp"];
    let mut w = Vec::new();
    for f in 0..frames {
        let t = if still { 0.0 } else { f as f32 / fps };
        w.extend([0.5 + 0.5 * (5.0 * t).sin(), (t * 2.0).fract(), (t * 2.0).fract(), 0.3, 0.5 * (t).sin().abs()]);
    }
    Clip {
        fps,
        joint_names: names.iter().map(|s| s.to_string()).collect(),
        parents,
        offsets,
        root_translation: root,
        rotations: rot,
        positions,
        face: Some(FaceCurves { fps, names: face_names.iter().map(|s| s.to_string()).collect(), weights: w }),
        end_site_parents: vec![2],
        end_site_positions: ends,
        units_per_meter: 100.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waving_clip_is_valid_and_moves() {
        let c = waving(60, false);
        c.validate().unwrap();
        assert_ne!(c.frame_positions(0)[6], c.frame_positions(30)[6]);
        let s = waving(60, true);
        assert_eq!(s.frame_positions(0), s.frame_positions(30));
    }

    #[test]
    fn validate_names_the_problem() {
        let mut c = waving(4, false);
        c.rotations.pop();
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("rotations"), "{e}");
        let mut c = waving(4, false);
        c.parents[2] = Some(5);
        assert!(c.validate().unwrap_err().to_string().contains("parents must come first"));
        let mut c = waving(4, false);
        c.rotations[3] = [0.0, 0.0, 0.0, 2.0];
        assert!(c.validate().unwrap_err().to_string().contains("unit quaternion"));
    }
}
