//! Column statistics in numpy's order of operations (`X.mean(axis=0)` on a C-ordered array
//! adds the rows one after another; `X.std(axis=0, ddof)` centres with that mean, squares, adds
//! the rows and divides by `n − ddof`), so constant columns come out exactly as in numpy.

/// Column means of a row-major `n × d` matrix (rows added sequentially, then divided by n).
pub fn col_mean(x: &[f64], d: usize) -> Vec<f64> {
    let n = x.len() / d;
    let mut m = vec![0.0; d];
    for r in x.chunks_exact(d) {
        for (a, v) in m.iter_mut().zip(r) {
            *a += v;
        }
    }
    for a in &mut m {
        *a /= n as f64;
    }
    m
}

/// Column standard deviations with `ddof` (numpy `std(axis=0, ddof)`).
pub fn col_std(x: &[f64], d: usize, ddof: usize) -> Vec<f64> {
    let n = x.len() / d;
    let m = col_mean(x, d);
    let mut s = vec![0.0; d];
    for r in x.chunks_exact(d) {
        for j in 0..d {
            let c = r[j] - m[j];
            s[j] += c * c;
        }
    }
    s.iter().map(|v| (v / (n as f64 - ddof as f64)).sqrt()).collect()
}

/// Sample covariance (`np.cov(x, rowvar=False)`, ddof 1) as a symmetric nalgebra matrix.
pub fn covariance(x: &[f64], d: usize) -> (Vec<f64>, nalgebra::DMatrix<f64>) {
    let n = x.len() / d;
    let m = col_mean(x, d);
    let mut c = nalgebra::DMatrix::<f64>::zeros(d, d);
    let mut row = vec![0.0; d];
    for r in x.chunks_exact(d) {
        for j in 0..d {
            row[j] = r[j] - m[j];
        }
        for i in 0..d {
            let ri = row[i];
            if ri == 0.0 {
                continue;
            }
            for j in i..d {
                c[(i, j)] += ri * row[j];
            }
        }
    }
    let f = (n as f64 - 1.0).max(1.0);
    for i in 0..d {
        for j in i..d {
            let v = c[(i, j)] / f;
            c[(i, j)] = v;
            c[(j, i)] = v;
        }
    }
    (m, c)
}

/// Pearson correlation (`np.corrcoef(a, b)[0, 1]`); NaN when either has no variance.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    let r = sab / (saa.sqrt() * sbb.sqrt());
    if r.is_finite() {
        r.clamp(-1.0, 1.0)
    } else {
        f64::NAN
    }
}

/// Mean and population standard deviation (`np.mean`, `np.std`, ddof 0).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt();
    (m, s)
}
