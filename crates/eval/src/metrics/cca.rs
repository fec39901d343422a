//! First canonical correlation with scikit-learn's `CCA(n_components=1, scale=True)` semantics:
//! `cca.fit(X, Y); xs, ys = cca.transform(X, Y); np.corrcoef(xs[:, 0], ys[:, 0])[0, 1]`,
//! with `X` the generated and `Y` the real sequence (frames × features).
//!
//! sklearn's algorithm (`_pls.py`, CCA = `_PLS(deflation_mode="canonical", mode="B",
//! algorithm="nipals", max_iter=500, tol=1e-6)`), reproduced step by step:
//! 1. centre each column, divide by its std (ddof 1; a std of exactly 0 becomes 1), in numpy's
//!    order of operations ([`super::stats`]), so constant columns become exact zeros;
//! 2. columns of `Y` whose entries are all below `10 ε` are zeroed; `y_score` starts as the first
//!    column of `Y` with an entry above `ε` (none: sklearn warns "y residual is constant" and
//!    fits nothing, so the correlation is NaN, returned as NaN here);
//! 3. power method, mode B: `x_w = X⁺ y_score`, `x_w /= ‖x_w‖ + ε`, `x_score = X x_w`,
//!    `y_w = Y⁺ x_score`, `y_w /= ‖y_w‖ + ε`, `y_score = Y y_w / (y_w·y_w + ε)`, until
//!    `‖x_w − x_w_old‖² < 1e-6` or `Y` has one column, at most 500 rounds. `X⁺` is sklearn's
//!    `_pinv2_old`: SVD, singular values `≤ max(s) · 1e6 · ε` dropped;
//! 4. scores `X x_w`, `Y y_w`; the rotations `w (pᵀw)⁻¹` are `w` itself (the loading satisfies
//!    `pᵀw = 1` exactly in exact arithmetic, and only the sign could matter for the
//!    correlation), and the sign flip of `_svd_flip_1d` applies to both sides;
//! 5. Pearson correlation of the two score vectors.
//!
//! The iteration runs in the bases of the two thin SVDs (`X = U_x S_x V_xᵀ`,
//! `Y = U_y S_y V_yᵀ`, `M = U_xᵀ U_y`), so each round costs `O(r_x r_y + p r_x + q r_y)` instead of
//! `O(n (p + q))`; the iterates are the same vectors as sklearn's.
//! When features outnumber frames `X⁺` projects onto all of `X`'s column space and the
//! correlation tends to 1, as in sklearn (on 225 joint coordinates CCA saturates for
//! short takes; use the PCA-projected variant, [`Pca`], to tell sync from no sync).
//!
//! Velocity variant ([`velocity`], the `cca_pca_vel_*` columns): the same CCA on the first
//! differences `x_{t+1} − x_t` of the PCA-projected sequences (per take, so no difference spans
//! two takes). Positions of co-speech motion are dominated by slow components (posture, sway,
//! weight shifts) that have few effective samples per take, so two unrelated takes reach
//! canonical correlations near 1 by chance (on the synthetic corpus an out-of-sync take of the
//! same speaker scores 0.97 per sequence on PCA-8 positions); differencing whitens them and
//! leaves the movements whose timing the audio drives. The paper-style position CCA stays
//! reported beside it.
//!
//! Hand-written (not a crate): no Rust crate reproduces sklearn's NIPALS CCA.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::stats::{col_mean, col_std, mean_std, pearson};
use super::{MetricError, Seq};

const EPS: f64 = f64::EPSILON;
const MAX_ITER: usize = 500;
const TOL: f64 = 1e-6;

/// Centre and scale in place (sklearn `_center_scale_xy`, scale=True).
fn center_scale(x: &mut [f64], d: usize) {
    let m = col_mean(x, d);
    for r in x.chunks_exact_mut(d) {
        for (v, mu) in r.iter_mut().zip(&m) {
            *v -= mu;
        }
    }
    let mut s = col_std(x, d, 1);
    for v in &mut s {
        if *v == 0.0 {
            *v = 1.0;
        }
    }
    for r in x.chunks_exact_mut(d) {
        for (v, sd) in r.iter_mut().zip(&s) {
            *v /= sd;
        }
    }
}

/// Thin SVD truncated like sklearn's `_pinv2_old`: (U_r, s_r, V_r). A tall `x` (more rows than
/// columns) is first factored `X = QR` (Householder), and the SVD runs on the small `R`:
/// `U = Q U_R`, the same singular values and right vectors (LAPACK's route for tall matrices).
/// nalgebra's SVD of the tall matrix itself applies every Givens rotation to all `n` rows of
/// `U`: on 16 takes × 900 frames × 225 coordinates that took most of `eval`'s time.
fn truncated_svd(x: &DMatrix<f64>) -> (DMatrix<f64>, Vec<f64>, DMatrix<f64>) {
    let (q, svd) = if x.nrows() > x.ncols() {
        let (q, r) = x.clone().qr().unpack();
        (Some(q), r.svd(true, true))
    } else {
        (None, x.clone().svd(true, true))
    };
    let u = svd.u.expect("u requested");
    let u = match q {
        Some(q) => q * u,
        None => u,
    };
    let vt = svd.v_t.expect("v requested");
    let s = svd.singular_values;
    let smax = s.iter().cloned().fold(0.0, f64::max);
    let cond = smax * 1e6 * EPS;
    let keep: Vec<usize> = (0..s.len()).filter(|&i| s[i] > cond).collect();
    let ur = DMatrix::from_fn(u.nrows(), keep.len(), |i, k| u[(i, keep[k])]);
    let vr = DMatrix::from_fn(vt.ncols(), keep.len(), |j, k| vt[(keep[k], j)]);
    (ur, keep.iter().map(|&i| s[i]).collect(), vr)
}

fn to_matrix(x: &[f64], d: usize) -> DMatrix<f64> {
    DMatrix::from_row_slice(x.len() / d, d, x)
}

fn normalize(v: &mut DVector<f64>) {
    let n = v.dot(v).sqrt() + EPS;
    *v /= n;
}

/// First canonical correlation of `x` (generated, `n × px`) and `y` (real, `n × py`), both
/// row-major with the same number of rows (module docs). NaN when a side has no variance.
pub fn cca_first(x: &[f64], px: usize, y: &[f64], py: usize) -> Result<f64, MetricError> {
    if px == 0 || py == 0 || !x.len().is_multiple_of(px) || !y.len().is_multiple_of(py) {
        return Err(MetricError::Shape("CCA: data does not divide into rows".into()));
    }
    let n = x.len() / px;
    if y.len() / py != n {
        return Err(MetricError::Shape(format!("CCA: {} rows vs {} rows", n, y.len() / py)));
    }
    if n < 2 {
        return Err(MetricError::TooShort(format!("CCA needs at least 2 frames, got {n}")));
    }
    if x.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(MetricError::Invalid("CCA: non-finite value".into()));
    }
    let mut xs = x.to_vec();
    let mut ys = y.to_vec();
    center_scale(&mut xs, px);
    center_scale(&mut ys, py);
    for j in 0..py {
        if (0..n).all(|i| ys[i * py + j].abs() < 10.0 * EPS) {
            for i in 0..n {
                ys[i * py + j] = 0.0;
            }
        }
    }
    let xm = to_matrix(&xs, px);
    let ym = to_matrix(&ys, py);
    let Some(j0) = (0..py).find(|&j| (0..n).any(|i| ys[i * py + j].abs() > EPS)) else {
        return Ok(f64::NAN); // sklearn: "y residual is constant", nothing fitted
    };
    let (ux, sx, vx) = truncated_svd(&xm);
    let (uy, sy, vy) = truncated_svd(&ym);
    let m = ux.transpose() * &uy; // r_x × r_y
                                  // a = U_xᵀ y_score
    let mut a = ux.transpose() * ym.column(j0);
    let mut x_w_old: Option<DVector<f64>> = None;
    let mut x_w = DVector::zeros(px);
    let mut y_w = DVector::zeros(py);
    for _ in 0..MAX_ITER {
        // x_w = V_x S_x⁻¹ U_xᵀ y_score
        let t = DVector::from_iterator(sx.len(), a.iter().zip(&sx).map(|(v, s)| v / s));
        x_w = &vx * t;
        normalize(&mut x_w);
        // x_score = U_x c, c = S_x V_xᵀ x_w
        let c = DVector::from_iterator(sx.len(), (vx.transpose() * &x_w).iter().zip(&sx).map(|(v, s)| v * s));
        // y_w = V_y S_y⁻¹ U_yᵀ x_score = V_y S_y⁻¹ Mᵀ c
        let mtc = m.transpose() * &c;
        let t = DVector::from_iterator(sy.len(), mtc.iter().zip(&sy).map(|(v, s)| v / s));
        y_w = &vy * t;
        normalize(&mut y_w);
        // y_score = Y y_w / (y_w·y_w + ε) = U_y b
        let yy = y_w.dot(&y_w) + EPS;
        let b = DVector::from_iterator(sy.len(), (vy.transpose() * &y_w).iter().zip(&sy).map(|(v, s)| v * s / yy));
        a = &m * b;
        let done = match &x_w_old {
            Some(o) => {
                let d = &x_w - o;
                d.dot(&d) < TOL
            }
            None => false, // sklearn's first comparison is against the scalar 100
        };
        if done || py == 1 {
            break;
        }
        x_w_old = Some(x_w.clone());
    }
    let xsc = &xm * &x_w;
    let ysc = &ym * &y_w;
    Ok(pearson(xsc.as_slice(), ysc.as_slice()))
}

/// CCA with all frames of all sequence pairs concatenated (`gen[i]` against `real[i]`).
pub fn cca_global(gen: &[Seq], real: &[Seq]) -> Result<f64, MetricError> {
    let (x, px, y, py) = concat_pairs(gen, real)?;
    cca_first(&x, px, &y, py)
}

fn concat_pairs(gen: &[Seq], real: &[Seq]) -> Result<(Vec<f64>, usize, Vec<f64>, usize), MetricError> {
    if gen.len() != real.len() || gen.is_empty() {
        return Err(MetricError::Shape(format!("CCA: {} generated vs {} real sequences", gen.len(), real.len())));
    }
    let (px, py) = (gen[0].dim, real[0].dim);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for (i, (g, r)) in gen.iter().zip(real).enumerate() {
        if g.dim != px || r.dim != py || g.frames() != r.frames() {
            return Err(MetricError::Shape(format!(
                "CCA: pair {i} has {}×{} generated vs {}×{} real (first pair {px} / {py} wide)",
                g.frames(),
                g.dim,
                r.frames(),
                r.dim
            )));
        }
        x.extend_from_slice(&g.data);
        y.extend_from_slice(&r.data);
    }
    Ok((x, px, y, py))
}

/// First differences along time, `frames − 1` rows (errors on fewer than 2 frames).
pub fn velocity(s: &Seq) -> Result<Seq, MetricError> {
    if s.frames() < 2 {
        return Err(MetricError::TooShort(format!("velocity needs at least 2 frames, got {}", s.frames())));
    }
    let d = s.dim;
    let data: Vec<f64> = s.data[d..].iter().zip(&s.data[..s.data.len() - d]).map(|(b, a)| b - a).collect();
    Seq::new(s.fps, d, data)
}

/// Per-sequence CCA: one value per pair, with their mean and population std (`np.std`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CcaSummary {
    pub values: Vec<f64>,
    pub mean: f64,
    pub std: f64,
}

/// CCA of each pair `gen[i]` / `real[i]` (module docs), mean ± std over the pairs.
pub fn cca_per_sequence(gen: &[Seq], real: &[Seq]) -> Result<CcaSummary, MetricError> {
    concat_pairs(gen, real)?;
    let values = gen.iter().zip(real).map(|(g, r)| cca_first(&g.data, g.dim, &r.data, r.dim)).collect::<Result<Vec<_>, _>>()?;
    let (mean, std) = mean_std(&values);
    Ok(CcaSummary { values, mean, std })
}

/// PCA to `k` dims (sklearn `PCA(n_components=k)` subspace: the top-`k` eigenvectors of the
/// sample covariance of the fitting frames), used to project both sides before CCA so the
/// correlation does not saturate. CCA is invariant to invertible linear maps of
/// either side, so only the subspace matters (not the components' signs or order).
#[derive(Debug, Clone, PartialEq)]
pub struct Pca {
    pub mean: Vec<f64>,
    /// `k × dim` row-major, rows by decreasing variance.
    pub components: Vec<f64>,
    pub k: usize,
}

impl Pca {
    /// Fit on the frames of `train` (all sequences concatenated, the same width).
    pub fn fit(train: &[Seq], k: usize) -> Result<Pca, MetricError> {
        let Some(first) = train.first() else {
            return Err(MetricError::TooShort("PCA: no fitting sequences".into()));
        };
        let d = first.dim;
        let mut x = Vec::new();
        for s in train {
            if s.dim != d {
                return Err(MetricError::Shape(format!("PCA: widths differ ({} vs {d})", s.dim)));
            }
            x.extend_from_slice(&s.data);
        }
        let n = x.len() / d;
        if k == 0 || k > d.min(n) {
            return Err(MetricError::Invalid(format!("PCA: k = {k} must be in 1..={} ({n} frames × {d})", d.min(n))));
        }
        let (mean, cov) = super::stats::covariance(&x, d);
        let e = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
        let mut components = Vec::with_capacity(k * d);
        for &i in order.iter().take(k) {
            components.extend(e.eigenvectors.column(i).iter());
        }
        Ok(Pca { mean, components, k })
    }

    /// `(x − mean) Vᵀ`: `frames × k`.
    pub fn project(&self, s: &Seq) -> Result<Seq, MetricError> {
        let d = self.mean.len();
        if s.dim != d {
            return Err(MetricError::Shape(format!("PCA fitted on width {d}, got {}", s.dim)));
        }
        let mut out = Vec::with_capacity(s.frames() * self.k);
        let mut c = vec![0.0; d];
        for t in 0..s.frames() {
            for (j, (v, m)) in s.row(t).iter().zip(&self.mean).enumerate() {
                c[j] = v - m;
            }
            for comp in self.components.chunks_exact(d) {
                out.push(comp.iter().zip(&c).map(|(a, b)| a * b).sum());
            }
        }
        Seq::new(s.fps, self.k, out)
    }
}
