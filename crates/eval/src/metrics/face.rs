//! Face metrics on ARKit blendshape weights (`frames × 51`, [`unigesture_face::ARKIT_51`] order).
//!
//! - LVD, paper eq. 19: `LVD = (1/N) Σ_i ‖y_i − ŷ_i‖₂` with `y_i`, `ŷ_i` the real and generated
//!   lip features of frame `i`: here the mouth and jaw blendshapes
//!   ([`unigesture_face::mouth_indices`]: the 27 `mouth*` / `jaw*` shapes).
//! - Face L2, paper eq. 20: `‖x_i − y_i‖₂ = √Σ_k (x_ik − y_ik)²` over all 51 weights of a
//!   frame, averaged over frames ("mean L2 distance").
//! - Velocity LVD (TalkSHOW / EMAGE's lip velocity difference): the mean absolute difference of
//!   the frame-to-frame velocities, `(1 / ((N−1)·K)) Σ_{i,k} |(y_{i+1,k} − y_{ik}) − (ŷ_{i+1,k} − ŷ_{ik})|`
//!   over the K mouth/jaw shapes (EMAGE applies `L1Loss` to the frame differences of face
//!   vertices; we have blendshapes, not a mesh, so this is on the weights, per frame, not × fps).

use super::{check_pair, MetricError, Seq};

fn check_face(what: &str, gen: &Seq, real: &Seq) -> Result<(), MetricError> {
    check_pair(what, gen, real)?;
    if gen.dim != unigesture_face::ARKIT_51.len() {
        return Err(MetricError::Shape(format!("{what}: expected 51 ARKit weights per frame, got {}", gen.dim)));
    }
    if gen.frames() == 0 {
        return Err(MetricError::TooShort(format!("{what}: no frames")));
    }
    Ok(())
}

fn mean_row_distance(gen: &Seq, real: &Seq, cols: &[usize]) -> f64 {
    let n = gen.frames();
    let mut s = 0.0;
    for t in 0..n {
        let (a, b) = (gen.row(t), real.row(t));
        s += cols.iter().map(|&k| (a[k] - b[k]) * (a[k] - b[k])).sum::<f64>().sqrt();
    }
    s / n as f64
}

/// Eq. 19 on the mouth/jaw shapes (module docs).
pub fn lvd(gen: &Seq, real: &Seq) -> Result<f64, MetricError> {
    check_face("LVD", gen, real)?;
    Ok(mean_row_distance(gen, real, &unigesture_face::mouth_indices()))
}

/// Eq. 20 on all 51 shapes, mean over frames (module docs).
pub fn face_l2(gen: &Seq, real: &Seq) -> Result<f64, MetricError> {
    check_face("face L2", gen, real)?;
    let all: Vec<usize> = (0..gen.dim).collect();
    Ok(mean_row_distance(gen, real, &all))
}

/// Velocity-difference LVD on the mouth/jaw shapes (module docs); needs 2 frames.
pub fn lvd_velocity(gen: &Seq, real: &Seq) -> Result<f64, MetricError> {
    check_face("velocity LVD", gen, real)?;
    let n = gen.frames();
    if n < 2 {
        return Err(MetricError::TooShort("velocity LVD needs at least 2 frames".into()));
    }
    let cols = unigesture_face::mouth_indices();
    let mut s = 0.0;
    for t in 0..n - 1 {
        let (g0, g1, r0, r1) = (gen.row(t), gen.row(t + 1), real.row(t), real.row(t + 1));
        for &k in &cols {
            s += ((g1[k] - g0[k]) - (r1[k] - r0[k])).abs();
        }
    }
    Ok(s / ((n - 1) * cols.len()) as f64)
}
