//! Motion statistics on joint positions (`frames × 3J`, `[x₀,y₀,z₀,x₁,…]`).
//!
//! - Jerk: `(1 / ((N−3)·J)) Σ_{t,j} ‖p_{t+3,j} − 3p_{t+2,j} + 3p_{t+1,j} − p_{t,j}‖ · fps³`, the
//!   mean magnitude of the third finite difference (units per s³).
//! - L1 diversity, pairwise: the mean over all pairs of sequences (or clips) `a < b` of the mean
//!   absolute element difference `(1 / (N·D)) Σ_{t,k} |x^a_{tk} − x^b_{tk}|`, the sequences
//!   trimmed to the shortest.
//! - L1 diversity from the mean (EMAGE / TalkSHOW's `L1div` class): frames of all sequences
//!   stacked, `(1/N) Σ_t Σ_k |x_{tk} − x̄_k|` with `x̄` the mean frame.

use super::{MetricError, Seq};

/// Mean jerk magnitude × fps³ (module docs); needs 4 frames.
pub fn jerk(pos: &Seq) -> Result<f64, MetricError> {
    if !pos.dim.is_multiple_of(3) {
        return Err(MetricError::Shape(format!("joint positions need a width divisible by 3, got {}", pos.dim)));
    }
    let n = pos.frames();
    if n < 4 {
        return Err(MetricError::TooShort(format!("jerk needs at least 4 frames, got {n}")));
    }
    let j = pos.dim / 3;
    let mut s = 0.0;
    for t in 0..n - 3 {
        let (a, b, c, d) = (pos.row(t), pos.row(t + 1), pos.row(t + 2), pos.row(t + 3));
        for k in 0..j {
            let mut q = 0.0;
            for x in 0..3 {
                let i = 3 * k + x;
                let v = d[i] - 3.0 * c[i] + 3.0 * b[i] - a[i];
                q += v * v;
            }
            s += q.sqrt();
        }
    }
    Ok(s / ((n - 3) * j) as f64 * pos.fps.powi(3))
}

/// Mean pairwise L1 between sequences, trimmed to the shortest (module docs); needs 2.
pub fn l1_div_pairwise(seqs: &[Seq]) -> Result<f64, MetricError> {
    if seqs.len() < 2 {
        return Err(MetricError::TooShort(format!("pairwise L1 diversity needs 2 sequences, got {}", seqs.len())));
    }
    let d = seqs[0].dim;
    if seqs.iter().any(|s| s.dim != d) {
        return Err(MetricError::Shape("L1 diversity: widths differ".into()));
    }
    let n = seqs.iter().map(Seq::frames).min().unwrap_or(0);
    if n == 0 {
        return Err(MetricError::TooShort("L1 diversity: an empty sequence".into()));
    }
    let mut total = 0.0;
    let mut pairs = 0usize;
    for a in 0..seqs.len() {
        for b in a + 1..seqs.len() {
            let (x, y) = (&seqs[a].data[..n * d], &seqs[b].data[..n * d]);
            total += x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f64>() / (n * d) as f64;
            pairs += 1;
        }
    }
    Ok(total / pairs as f64)
}

/// EMAGE's `L1div`: mean over stacked frames of the L1 distance to the mean frame.
pub fn l1_div_from_mean(seqs: &[Seq]) -> Result<f64, MetricError> {
    let Some(first) = seqs.first() else {
        return Err(MetricError::TooShort("L1 diversity: no sequences".into()));
    };
    let d = first.dim;
    let mut x = Vec::new();
    for s in seqs {
        if s.dim != d {
            return Err(MetricError::Shape("L1 diversity: widths differ".into()));
        }
        x.extend_from_slice(&s.data);
    }
    let n = x.len() / d;
    if n == 0 {
        return Err(MetricError::TooShort("L1 diversity: no frames".into()));
    }
    let m = super::stats::col_mean(&x, d);
    let s: f64 = x.chunks_exact(d).map(|r| r.iter().zip(&m).map(|(a, b)| (a - b).abs()).sum::<f64>()).sum();
    Ok(s / n as f64)
}
