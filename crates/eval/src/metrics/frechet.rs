//! Fréchet distance between two Gaussians fitted to feature vectors (FGD when the features are
//! the FGD autoencoder's latents of real and generated motion windows, SPEC §8):
//!
//! `FD = ‖μ_r − μ_g‖² + tr(Σ_r) + tr(Σ_g) − 2 tr((Σ_r Σ_g)^½)`
//!
//! with `μ` the mean and `Σ` the sample covariance (`np.cov(x, rowvar=False)`, ddof 1), as in
//! pytorch-fid's `calculate_frechet_distance` (which takes `scipy.linalg.sqrtm(Σ_r Σ_g)`).
//!
//! Matrix square root, done the numerically safe way: only its trace is needed, and
//! `Σ_r Σ_g = Σ_r^½ (Σ_r^½ Σ_g Σ_r^½) Σ_r^{-½}` is similar to the symmetric PSD matrix
//! `M = Σ_r^½ Σ_g Σ_r^½` (also when Σ_r is singular, by continuity), so
//! `tr((Σ_r Σ_g)^½) = Σ_i √λ_i(M)`. Both square roots use symmetric eigendecompositions
//! (nalgebra `SymmetricEigen`); eigenvalues that rounding makes slightly negative (rank-deficient
//! or near-singular covariances) are clamped to 0. This is where scipy's `sqrtm` of the
//! non-symmetric product returns small imaginary parts that pytorch-fid drops (`.real`); the
//! two agree to the fixtures' 1e-4 relative on random, rank-deficient and near-singular inputs.

use nalgebra::{DMatrix, SymmetricEigen};

use super::stats::covariance;
use super::MetricError;

/// Mean and sample covariance of a set of vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    pub mean: Vec<f64>,
    pub cov: DMatrix<f64>,
}

impl Gaussian {
    /// Fit to `n × dim` row-major vectors (n ≥ 2).
    pub fn fit(x: &[f64], dim: usize) -> Result<Gaussian, MetricError> {
        if dim == 0 || !x.len().is_multiple_of(dim) {
            return Err(MetricError::Shape(format!("{} values do not make vectors of width {dim}", x.len())));
        }
        let n = x.len() / dim;
        if n < 2 {
            return Err(MetricError::TooShort(format!("a covariance needs at least 2 vectors, got {n}")));
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(MetricError::Invalid("non-finite value in the vectors".into()));
        }
        let (mean, cov) = covariance(x, dim);
        Ok(Gaussian { mean, cov })
    }
}

/// `A^½` of a symmetric PSD matrix (negative eigenvalues clamped to 0).
fn sym_sqrt(a: &DMatrix<f64>) -> DMatrix<f64> {
    let e = SymmetricEigen::new(sym(a));
    let d = DMatrix::from_diagonal(&e.eigenvalues.map(|l| l.max(0.0).sqrt()));
    &e.eigenvectors * d * e.eigenvectors.transpose()
}

fn sym(a: &DMatrix<f64>) -> DMatrix<f64> {
    (a + a.transpose()) * 0.5
}

/// `tr((A B)^½)` for symmetric PSD `A`, `B` (module docs).
pub fn trace_sqrt_product(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let ra = sym_sqrt(a);
    let m = sym(&(&ra * b * &ra));
    SymmetricEigen::new(m).eigenvalues.iter().map(|l| l.max(0.0).sqrt()).sum()
}

/// Fréchet distance between two Gaussians (module docs).
pub fn frechet_distance(r: &Gaussian, g: &Gaussian) -> Result<f64, MetricError> {
    if r.mean.len() != g.mean.len() {
        return Err(MetricError::Shape(format!("Fréchet distance: dims differ ({} vs {})", r.mean.len(), g.mean.len())));
    }
    let d2: f64 = r.mean.iter().zip(&g.mean).map(|(a, b)| (a - b) * (a - b)).sum();
    let fd = d2 + r.cov.trace() + g.cov.trace() - 2.0 * trace_sqrt_product(&r.cov, &g.cov);
    Ok(fd)
}

/// FGD from latent vectors: `real` and `gen` are `n × dim` row-major (their own n each).
pub fn frechet_from_latents(real: &[f64], gen: &[f64], dim: usize) -> Result<f64, MetricError> {
    frechet_distance(&Gaussian::fit(real, dim)?, &Gaussian::fit(gen, dim)?)
}
