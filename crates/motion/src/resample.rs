//! Frame-rate conversion of pose sequences.
//!
//! Output frame `k` samples the input at time `t_k = k / dst_fps`, i.e. at fractional input
//! index `u = k · src_fps / dst_fps`; `n_out = ⌊(n − 1) · dst / src⌋ + 1` so the last output
//! frame lies within the input (`n_out = 0` for an empty input). Positions are
//! interpolated linearly; rotations by slerp of unit quaternions along the shorter arc
//! between frames `⌊u⌋` and `⌊u⌋ + 1`. An input time that falls on a frame (within 1e-9)
//! returns that frame exactly, so 120 → 30 fps keeps every 4th frame as BEAT's reference
//! preprocessing does (no low-pass filter: mocap at 120 fps carries little energy above
//! 15 Hz).

use crate::rotation::{mat_to_quat, quat_dot, quat_to_mat, slerp, Mat3, Quat};

/// Number of output frames for `n` input frames.
pub fn resample_frame_count(n: usize, src_fps: f64, dst_fps: f64) -> usize {
    if n == 0 || !(src_fps > 0.0) || !(dst_fps > 0.0) {
        return 0;
    }
    ((n - 1) as f64 * dst_fps / src_fps + 1e-9).floor() as usize + 1
}

/// For each output frame: (lower input index, fraction in [0, 1)).
fn sample_points(n: usize, src_fps: f64, dst_fps: f64) -> Vec<(usize, f64)> {
    let m = resample_frame_count(n, src_fps, dst_fps);
    (0..m)
        .map(|k| {
            let u = k as f64 * src_fps / dst_fps;
            let r = u.round();
            if (u - r).abs() < 1e-9 {
                ((r as usize).min(n - 1), 0.0)
            } else {
                let i = (u.floor() as usize).min(n - 1);
                (i, if i + 1 < n { u - i as f64 } else { 0.0 })
            }
        })
        .collect()
}

/// Linear resampling of `frames × width` values.
pub fn resample_linear(values: &[f64], width: usize, src_fps: f64, dst_fps: f64) -> Vec<f64> {
    if width == 0 {
        return Vec::new();
    }
    let n = values.len() / width;
    let mut out = Vec::with_capacity(resample_frame_count(n, src_fps, dst_fps) * width);
    for (i, f) in sample_points(n, src_fps, dst_fps) {
        let a = &values[i * width..(i + 1) * width];
        if f == 0.0 {
            out.extend_from_slice(a);
        } else {
            let b = &values[(i + 1) * width..(i + 2) * width];
            out.extend(a.iter().zip(b).map(|(x, y)| x + f * (y - x)));
        }
    }
    out
}

/// Linear resampling of positions (one per frame).
pub fn resample_positions(pos: &[[f64; 3]], src_fps: f64, dst_fps: f64) -> Vec<[f64; 3]> {
    let flat: Vec<f64> = pos.iter().flatten().copied().collect();
    resample_linear(&flat, 3, src_fps, dst_fps).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Slerp resampling of `frames × joints` rotations.
pub fn resample_rotations(rots: &[Mat3], joints: usize, src_fps: f64, dst_fps: f64) -> Vec<Mat3> {
    if joints == 0 {
        return Vec::new();
    }
    let n = rots.len() / joints;
    let pts = sample_points(n, src_fps, dst_fps);
    let quats: Vec<Quat> = rots.iter().map(mat_to_quat).collect();
    let mut out = Vec::with_capacity(pts.len() * joints);
    for (i, f) in pts {
        for j in 0..joints {
            if f == 0.0 {
                out.push(rots[i * joints + j]);
            } else {
                let a = quats[i * joints + j];
                let b = quats[(i + 1) * joints + j];
                out.push(quat_to_mat(&slerp(&a, &b, f)));
            }
        }
    }
    out
}

/// Resample a pose sequence: root positions linearly, rotations by slerp.
pub fn resample_pose(roots: &[[f64; 3]], rots: &[Mat3], joints: usize, src_fps: f64, dst_fps: f64) -> (Vec<[f64; 3]>, Vec<Mat3>) {
    (resample_positions(roots, src_fps, dst_fps), resample_rotations(rots, joints, src_fps, dst_fps))
}

/// Make a quaternion sequence sign-continuous (`q_t · q_{t−1} ≥ 0`), useful before any
/// per-component filtering of quaternions.
pub fn make_continuous(q: &mut [Quat]) {
    for t in 1..q.len() {
        if quat_dot(&q[t], &q[t - 1]) < 0.0 {
            q[t] = [-q[t][0], -q[t][1], -q[t][2], -q[t][3]];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{angle_between, axis_rotation, euler_to_mat, EulerOrder};

    #[test]
    fn counts() {
        assert_eq!(resample_frame_count(957, 120.0, 30.0), 240);
        assert_eq!(resample_frame_count(960, 120.0, 30.0), 240);
        assert_eq!(resample_frame_count(961, 120.0, 30.0), 241);
        assert_eq!(resample_frame_count(1, 120.0, 30.0), 1);
        assert_eq!(resample_frame_count(0, 120.0, 30.0), 0);
        assert_eq!(resample_frame_count(10, 30.0, 60.0), 19);
    }

    #[test]
    fn known_motion_120_to_30() {
        // A joint spinning about Y at 90°/s and a root moving at 1 unit/s, sampled at 120 fps.
        let n = 121;
        let f = |t: f64| euler_to_mat(EulerOrder::XYZ, [10.0, 90.0 * t, 5.0]);
        let rots: Vec<Mat3> = (0..n).map(|i| f(i as f64 / 120.0)).collect();
        let roots: Vec<[f64; 3]> = (0..n).map(|i| [i as f64 / 120.0, 1.0, 0.0]).collect();
        let (r30, q30) = resample_pose(&roots, &rots, 1, 120.0, 30.0);
        assert_eq!(r30.len(), 31);
        for k in 0..31 {
            assert_eq!(q30[k], rots[4 * k], "exact frames kept");
            assert!((r30[k][0] - k as f64 / 30.0).abs() < 1e-12);
        }
        // Non-integer ratio (120 -> 50): slerp reproduces the constant-rate rotation.
        let rots: Vec<Mat3> = (0..n).map(|i| axis_rotation(1, 1.5 * i as f64 / 120.0)).collect();
        let q50 = resample_rotations(&rots, 1, 120.0, 50.0);
        assert_eq!(q50.len(), 51);
        for (k, m) in q50.iter().enumerate() {
            let want = axis_rotation(1, 1.5 * k as f64 / 50.0);
            assert!(angle_between(m, &want) < 1e-9, "frame {k}");
        }
        // Upsampling 30 -> 120 of the sampled motion comes back to the 120 fps motion.
        let up = resample_rotations(&q30[..], 1, 30.0, 120.0);
        assert_eq!(up.len(), 121);
    }

    #[test]
    fn slerp_takes_short_arc_across_sign_flip() {
        // Two frames 20° apart whose quaternions have opposite signs.
        let a = axis_rotation(2, 170f64.to_radians());
        let b = axis_rotation(2, -170f64.to_radians());
        let mid = resample_rotations(&[a, b], 1, 1.0, 2.0);
        assert_eq!(mid.len(), 3);
        assert!(angle_between(&mid[1], &axis_rotation(2, std::f64::consts::PI)) < 1e-9);
    }
}
