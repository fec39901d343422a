//! All rotation math of unigesture, in one place (everything else calls it).
//!
//! Conventions
//! - [`Mat3`] is row-major and acts on column vectors: `v' = M · v`. A joint's global
//!   rotation is `G_child = G_parent · L_child`.
//! - [`Quat`] is `[w, x, y, z]`, unit length, Hamilton product; `q` and `-q` are the same
//!   rotation. [`mat_to_quat`] returns the representative with `w ≥ 0`.
//! - Euler angles follow BVH semantics: for a joint whose rotation CHANNELS are
//!   `A B C` (e.g. `Zrotation Yrotation Xrotation` → [`EulerOrder::ZYX`]) the local
//!   rotation is `R = R_A(a) · R_B(b) · R_C(c)`, angles in **degrees**, given in channel
//!   order (`angles[0]` is about the first axis of the order, not necessarily X).
//!   `R_X(θ) = [[1,0,0],[0,c,-s],[0,s,c]]` etc. (right-handed, counter-clockwise).
//! - The continuous 6D form (Zhou et al., CVPR 2019) is the first two **columns** of the
//!   matrix, `[M00, M10, M20, M01, M11, M21]`; [`mat_from_6d`] maps any 6 numbers back to a
//!   rotation by Gram-Schmidt (b1 = a1/|a1|, b2 = normalised a2 − (b1·a2)b1, b3 = b1 × b2).
//!
//! Written by hand rather than with nalgebra: the Euler conventions of BVH (six orders,
//! degrees, angles in channel order) are the part that matters and would have to be
//! written anyway; the rest is a few lines and keeps the crate dependency-free.

/// 3×3 rotation matrix, row-major, `v' = M · v`.
pub type Mat3 = [[f64; 3]; 3];
/// Unit quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// An axis of the coordinate frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
    pub fn from_index(i: usize) -> Axis {
        match i {
            0 => Axis::X,
            1 => Axis::Y,
            _ => Axis::Z,
        }
    }
}

/// The six Tait-Bryan orders; the name lists the axes in BVH channel order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EulerOrder {
    XYZ,
    XZY,
    YXZ,
    YZX,
    ZXY,
    ZYX,
}

impl EulerOrder {
    pub const ALL: [EulerOrder; 6] = [EulerOrder::XYZ, EulerOrder::XZY, EulerOrder::YXZ, EulerOrder::YZX, EulerOrder::ZXY, EulerOrder::ZYX];

    /// Axis indices (0 = X, 1 = Y, 2 = Z) in channel order.
    pub fn axes(self) -> [usize; 3] {
        match self {
            EulerOrder::XYZ => [0, 1, 2],
            EulerOrder::XZY => [0, 2, 1],
            EulerOrder::YXZ => [1, 0, 2],
            EulerOrder::YZX => [1, 2, 0],
            EulerOrder::ZXY => [2, 0, 1],
            EulerOrder::ZYX => [2, 1, 0],
        }
    }

    /// The order whose axes are `axes` (a permutation of 0, 1, 2).
    pub fn from_axes(axes: [usize; 3]) -> Option<EulerOrder> {
        EulerOrder::ALL.into_iter().find(|o| o.axes() == axes)
    }

    /// The order of a joint's rotation channels given in file order. Fewer than three
    /// distinct axes are completed with the missing ones in X, Y, Z order (the missing
    /// angles are zero, so the product is unchanged). `None` if an axis repeats.
    pub fn from_rotation_axes(present: &[Axis]) -> Option<EulerOrder> {
        let mut axes = Vec::with_capacity(3);
        for a in present {
            if axes.contains(&a.index()) {
                return None;
            }
            axes.push(a.index());
        }
        for i in 0..3 {
            if !axes.contains(&i) {
                axes.push(i);
            }
        }
        if axes.len() != 3 {
            return None;
        }
        EulerOrder::from_axes([axes[0], axes[1], axes[2]])
    }

    /// Parse "XYZ", "zyx", … .
    pub fn parse(s: &str) -> Option<EulerOrder> {
        let b = s.as_bytes();
        if b.len() != 3 {
            return None;
        }
        let mut axes = [0usize; 3];
        for (k, c) in b.iter().enumerate() {
            axes[k] = match c.to_ascii_uppercase() {
                b'X' => 0,
                b'Y' => 1,
                b'Z' => 2,
                _ => return None,
            };
        }
        EulerOrder::from_axes(axes)
    }

    /// +1 for cyclic orders (XYZ, YZX, ZXY), −1 for the others.
    fn parity(self) -> f64 {
        match self {
            EulerOrder::XYZ | EulerOrder::YZX | EulerOrder::ZXY => 1.0,
            _ => -1.0,
        }
    }
}

impl std::fmt::Display for EulerOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = ["X", "Y", "Z"];
        let a = self.axes();
        write!(f, "{}{}{}", n[a[0]], n[a[1]], n[a[2]])
    }
}

/// Rotation by `rad` radians about axis `axis` (0 = X, 1 = Y, 2 = Z).
pub fn axis_rotation(axis: usize, rad: f64) -> Mat3 {
    let (s, c) = rad.sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// Matrix product `a · b`.
#[inline]
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

/// `M · v`.
#[inline]
pub fn mat_vec(m: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// Transpose (the inverse of a rotation).
#[inline]
pub fn transpose(m: &Mat3) -> Mat3 {
    [[m[0][0], m[1][0], m[2][0]], [m[0][1], m[1][1], m[2][1]], [m[0][2], m[1][2], m[2][2]]]
}

/// `R = R_A(a)·R_B(b)·R_C(c)` for `order = ABC`, `deg` in channel order, degrees.
pub fn euler_to_mat(order: EulerOrder, deg: [f64; 3]) -> Mat3 {
    let ax = order.axes();
    let r0 = axis_rotation(ax[0], deg[0].to_radians());
    let r1 = axis_rotation(ax[1], deg[1].to_radians());
    let r2 = axis_rotation(ax[2], deg[2].to_radians());
    mat_mul(&mat_mul(&r0, &r1), &r2)
}

/// Inverse of [`euler_to_mat`]: angles in degrees, channel order, with the middle angle in
/// [−90°, 90°] and the outer ones in (−180°, 180°]. At gimbal lock (middle angle ±90°) the
/// last angle is set to 0 and the first absorbs the combined rotation. For any rotation `M`,
/// `euler_to_mat(o, mat_to_euler(o, M)) == M` to ~1e-12 (the last angle is taken from the
/// residual `R_B(−b)·R_A(−a)·M`, so errors in the first two cannot accumulate).
pub fn mat_to_euler(order: EulerOrder, m: &Mat3) -> [f64; 3] {
    let [a, b, c] = order.axes();
    let s = order.parity();
    // For R = R_a(α) R_b(β) R_c(γ):  R[a][c] = s·sinβ,  R[a][a] = cosβ cosγ,
    // R[a][b] = −s·cosβ sinγ,  R[c][c] = cosα cosβ,  R[b][c] = −s·sinα cosβ.
    let cos_b = (m[a][a] * m[a][a] + m[a][b] * m[a][b]).sqrt();
    let beta = (s * m[a][c]).atan2(cos_b);
    let alpha = if cos_b > 1e-9 {
        (-s * m[b][c]).atan2(m[c][c])
    } else {
        // Gimbal lock: γ = 0, R = R_a(α) R_b(±90°); column b of R is R_a(α)·e_b.
        (s * m[c][b]).atan2(m[b][b])
    };
    // Residual R_c(γ) = R_b(−β) R_a(−α) M; for a rotation about c with (c, d, e) cyclic,
    // R[d][d] = cosγ and R[e][d] = sinγ.
    let res = mat_mul(&mat_mul(&axis_rotation(b, -beta), &axis_rotation(a, -alpha)), m);
    let d = (c + 1) % 3;
    let e = (c + 2) % 3;
    let gamma = res[e][d].atan2(res[d][d]);
    [alpha.to_degrees(), beta.to_degrees(), gamma.to_degrees()]
}

/// Like [`mat_to_euler`], but of the two Euler solutions `(α, β, γ)` and
/// `(α+180°, 180°−β, γ+180°)`, each shifted by multiples of 360°, returns the one closest
/// to `prev` (L1 distance). Used when writing animation so that curves do not jump.
pub fn mat_to_euler_near(order: EulerOrder, m: &Mat3, prev: [f64; 3]) -> [f64; 3] {
    let e = mat_to_euler(order, m);
    let alt = [e[0] + 180.0, 180.0 - e[1], e[2] + 180.0];
    let unwrap = |v: [f64; 3]| -> [f64; 3] {
        let mut o = v;
        for k in 0..3 {
            o[k] = v[k] - 360.0 * ((v[k] - prev[k]) / 360.0).round();
        }
        o
    };
    let a = unwrap(e);
    let b = unwrap(alt);
    let dist = |v: &[f64; 3]| (0..3).map(|k| (v[k] - prev[k]).abs()).sum::<f64>();
    if dist(&b) + 1e-9 < dist(&a) {
        b
    } else {
        a
    }
}

/// Rotation matrix → unit quaternion (Shepperd's method), `w ≥ 0`.
pub fn mat_to_quat(m: &Mat3) -> Quat {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    };
    let q = quat_normalize(q);
    if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

/// Unit quaternion → rotation matrix (the quaternion is normalised first).
pub fn quat_to_mat(q: &Quat) -> Mat3 {
    let [w, x, y, z] = quat_normalize(*q);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// Hamilton product `a ⊗ b` (the rotation `b` followed by `a`, matching `mat(a)·mat(b)`).
pub fn quat_mul(a: &Quat, b: &Quat) -> Quat {
    let [aw, ax, ay, az] = *a;
    let [bw, bx, by, bz] = *b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

/// Scale to unit length; a zero quaternion becomes the identity.
pub fn quat_normalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n < 1e-300 || !n.is_finite() {
        [1.0, 0.0, 0.0, 0.0]
    } else {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    }
}

pub fn quat_dot(a: &Quat, b: &Quat) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// Spherical linear interpolation along the shorter arc: `t = 0` gives `a`, `t = 1` gives
/// `b` (or `−b`, the same rotation). Falls back to normalised lerp when the two are within
/// ~0.06° (where slerp's `sin θ` denominator loses precision).
pub fn slerp(a: &Quat, b: &Quat, t: f64) -> Quat {
    let mut d = quat_dot(a, b);
    let mut b = *b;
    if d < 0.0 {
        d = -d;
        b = [-b[0], -b[1], -b[2], -b[3]];
    }
    if d > 1.0 - 1e-12 {
        return quat_normalize([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]), a[3] + t * (b[3] - a[3])]);
    }
    let theta = d.min(1.0).acos();
    let sin_t = theta.sin();
    let wa = ((1.0 - t) * theta).sin() / sin_t;
    let wb = (t * theta).sin() / sin_t;
    quat_normalize([wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3]])
}

/// Continuous 6D form: the first two columns, `[M00, M10, M20, M01, M11, M21]`.
pub fn mat_to_6d(m: &Mat3) -> [f64; 6] {
    [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
}

/// Any 6 numbers → rotation by Gram-Schmidt (Zhou et al.). Degenerate input (a zero or
/// non-finite first column, or parallel columns) falls back to the nearest usable axis
/// instead of producing NaN.
pub fn mat_from_6d(d: &[f64; 6]) -> Mat3 {
    let a1 = [d[0], d[1], d[2]];
    let a2 = [d[3], d[4], d[5]];
    let b1 = normalize_or(a1, [1.0, 0.0, 0.0]);
    let p = dot3(&b1, &a2);
    let mut u = [a2[0] - p * b1[0], a2[1] - p * b1[1], a2[2] - p * b1[2]];
    if !(norm3(&u) > 1e-12) {
        // a2 unusable: pick any axis orthogonal to b1.
        let helper = if b1[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let p = dot3(&b1, &helper);
        u = [helper[0] - p * b1[0], helper[1] - p * b1[1], helper[2] - p * b1[2]];
    }
    let b2 = normalize_or(u, [0.0, 1.0, 0.0]);
    let b3 = cross3(&b1, &b2);
    [[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]]
}

/// Geodesic angle between two rotations, in radians (0..π).
pub fn angle_between(a: &Mat3, b: &Mat3) -> f64 {
    let r = mat_mul(&transpose(a), b);
    let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos()
}

fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm3(a: &[f64; 3]) -> f64 {
    dot3(a, a).sqrt()
}
fn cross3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn normalize_or(v: [f64; 3], fallback: [f64; 3]) -> [f64; 3] {
    let n = norm3(&v);
    if n > 1e-12 && n.is_finite() {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        fallback
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_diff(a: &Mat3, b: &Mat3) -> f64 {
        let mut m = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                m = m.max((a[i][j] - b[i][j]).abs());
            }
        }
        m
    }

    /// Deterministic pseudo-random angles without a dependency (LCG).
    fn angles(n: usize) -> Vec<[f64; 3]> {
        let mut s: u64 = 0x9E3779B97F4A7C15;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        (0..n).map(|_| [next() * 179.0, next() * 89.0, next() * 179.0]).collect()
    }

    #[test]
    fn single_axis_matches_bvh_convention() {
        // Zrotation 90: X axis goes to Y.
        let m = euler_to_mat(EulerOrder::XYZ, [0.0, 0.0, 90.0]);
        let v = mat_vec(&m, &[1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
        // Order matters: angles are in channel order.
        let zyx = euler_to_mat(EulerOrder::ZYX, [30.0, 20.0, 10.0]);
        let manual = mat_mul(
            &mat_mul(&axis_rotation(2, 30f64.to_radians()), &axis_rotation(1, 20f64.to_radians())),
            &axis_rotation(0, 10f64.to_radians()),
        );
        assert!(max_diff(&zyx, &manual) < 1e-15);
    }

    #[test]
    fn euler_round_trip_all_orders() {
        for order in EulerOrder::ALL {
            for a in angles(500) {
                let m = euler_to_mat(order, a);
                let e = mat_to_euler(order, &m);
                for k in 0..3 {
                    assert!((e[k] - a[k]).abs() < 1e-8, "{order} {a:?} -> {e:?}");
                }
                assert!(max_diff(&euler_to_mat(order, e), &m) < 1e-12);
            }
        }
    }

    #[test]
    fn euler_round_trip_near_gimbal_lock() {
        for order in EulerOrder::ALL {
            for mid in [90.0, -90.0, 90.0 - 1e-7, -90.0 + 1e-6, 89.999, 90.0 + 1e-9] {
                for (x, z) in [(10.0, 20.0), (-170.0, 45.0), (0.0, 0.0), (33.0, -33.0)] {
                    let m = euler_to_mat(order, [x, mid, z]);
                    let e = mat_to_euler(order, &m);
                    let back = euler_to_mat(order, e);
                    assert!(max_diff(&back, &m) < 1e-10, "{order} mid {mid}: {e:?}");
                    assert!(e.iter().all(|v| v.is_finite()));
                }
            }
        }
    }

    #[test]
    fn euler_near_prefers_continuity() {
        let order = EulerOrder::XYZ;
        let prev = [179.0, 10.0, 0.0];
        let m = euler_to_mat(order, [181.0, 10.0, 0.0]);
        let e = mat_to_euler_near(order, &m, prev);
        assert!((e[0] - 181.0).abs() < 1e-9, "{e:?}");
        assert!(max_diff(&euler_to_mat(order, e), &m) < 1e-12);
    }

    #[test]
    fn quaternion_round_trip_and_product() {
        for a in angles(300) {
            let m = euler_to_mat(EulerOrder::ZXY, a);
            let q = mat_to_quat(&m);
            assert!((quat_dot(&q, &q) - 1.0).abs() < 1e-12);
            assert!(max_diff(&quat_to_mat(&q), &m) < 1e-12);
        }
        let xs = angles(50);
        for w in xs.windows(2) {
            let ma = euler_to_mat(EulerOrder::XYZ, w[0]);
            let mb = euler_to_mat(EulerOrder::YZX, w[1]);
            let qp = quat_mul(&mat_to_quat(&ma), &mat_to_quat(&mb));
            assert!(max_diff(&quat_to_mat(&qp), &mat_mul(&ma, &mb)) < 1e-12);
        }
        // 180° rotations go through the non-trace branches.
        for axis in 0..3 {
            let m = axis_rotation(axis, std::f64::consts::PI);
            assert!(max_diff(&quat_to_mat(&mat_to_quat(&m)), &m) < 1e-12);
        }
    }

    #[test]
    fn slerp_interpolates_along_the_geodesic() {
        let a = mat_to_quat(&axis_rotation(2, 0.0));
        let b = mat_to_quat(&axis_rotation(2, 1.2));
        for t in [0.0, 0.25, 0.5, 1.0] {
            let m = quat_to_mat(&slerp(&a, &b, t));
            assert!(max_diff(&m, &axis_rotation(2, 1.2 * t)) < 1e-12, "t={t}");
        }
        // Shorter arc: -b is the same rotation.
        let nb = [-b[0], -b[1], -b[2], -b[3]];
        let m = quat_to_mat(&slerp(&a, &nb, 0.5));
        assert!(max_diff(&m, &axis_rotation(2, 0.6)) < 1e-12);
        // Nearly identical inputs.
        let c = mat_to_quat(&axis_rotation(0, 1e-9));
        let m = quat_to_mat(&slerp(&a, &c, 0.5));
        assert!(max_diff(&m, &IDENTITY) < 1e-9);
    }

    #[test]
    fn six_d_round_trip_and_projection() {
        for a in angles(300) {
            let m = euler_to_mat(EulerOrder::YXZ, a);
            let d = mat_to_6d(&m);
            assert!(max_diff(&mat_from_6d(&d), &m) < 1e-12);
        }
        // A perturbed 6D vector still maps to a proper rotation.
        let m = mat_from_6d(&[2.0, 0.1, 0.0, 0.3, 3.0, 0.2]);
        let mt = mat_mul(&transpose(&m), &m);
        assert!(max_diff(&mt, &IDENTITY) < 1e-12);
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert!((det - 1.0).abs() < 1e-12);
        // Degenerate input: no NaN.
        for d in [[0.0; 6], [1.0, 0.0, 0.0, 2.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]] {
            let m = mat_from_6d(&d);
            assert!(m.iter().flatten().all(|v| v.is_finite()));
            assert!(max_diff(&mat_mul(&transpose(&m), &m), &IDENTITY) < 1e-12);
        }
    }

    #[test]
    fn order_parse_and_completion() {
        assert_eq!(EulerOrder::parse("zyx"), Some(EulerOrder::ZYX));
        assert_eq!(EulerOrder::parse("XXY"), None);
        assert_eq!(EulerOrder::from_rotation_axes(&[Axis::Z, Axis::X]), Some(EulerOrder::ZXY));
        assert_eq!(EulerOrder::from_rotation_axes(&[]), Some(EulerOrder::XYZ));
        assert_eq!(EulerOrder::from_rotation_axes(&[Axis::Y, Axis::Y]), None);
        assert_eq!(EulerOrder::YZX.to_string(), "YZX");
    }
}
