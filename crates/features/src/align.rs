//! Frame-rate alignment (SPEC §4) and the one frame-count rule.

use crate::FeatureMatrix;

/// Number of frames at `fps` for `duration_s` seconds of audio: `floor(duration_s * fps + 1e-6)`.
///
/// Floor, so a frame never starts past the end of the audio; the `1e-6` absorbs float error
/// (`2.0 s * 30 fps` is 60 even if the product comes out as 59.9999999). Negative or non-finite
/// input gives 0. Every crate that converts a duration to a frame count calls this.
pub fn frames_for(duration_s: f64, fps: f64) -> usize {
    let x = duration_s * fps + 1e-6;
    if x.is_finite() && x > 0.0 {
        x.floor() as usize
    } else {
        0
    }
}

/// The taps of [`align_to`]: for each output frame `i` in order, `(i0, i1, w)` with
/// `y_i = (1 − w)·x[i0] + w·x[i1]`. `n_in` must be positive. The one place the align-corners
/// mapping is written (the face encoder's training-time interpolation matrix uses it too).
pub fn align_taps(n_in: usize, n_out: usize) -> impl Iterator<Item = (usize, usize, f32)> {
    assert!(n_in > 0, "align_taps needs at least one input frame");
    let scale = if n_out > 1 { (n_in - 1) as f64 / (n_out - 1) as f64 } else { 0.0 };
    (0..n_out).map(move |i| {
        let p = i as f64 * scale;
        let i0 = (p.floor() as usize).min(n_in - 1);
        let i1 = (i0 + 1).min(n_in - 1);
        (i0, i1, (p - i0 as f64) as f32)
    })
}

/// Resample `m` to `n_out` frames by linear interpolation with align-corners semantics, the
/// behaviour of PyTorch `F.interpolate(x, size=n_out, mode="linear", align_corners=True)`:
///
/// output frame `i` reads source position `p_i = i * (n_in - 1) / (n_out - 1)` (and `p_0 = 0`
/// when `n_out == 1`), so the first and last output frames equal the first and last input frames
/// exactly; `y_i = (1 - w) * x[floor(p_i)] + w * x[floor(p_i) + 1]` with `w = p_i - floor(p_i)`.
/// `n_in == 1` repeats the single frame; `n_in == 0` gives zeros (callers check for empty
/// input first, see [`crate::AudioFeatures::extract`]). The result carries `out_fps`.
pub fn align_to(m: &FeatureMatrix, n_out: usize, out_fps: f64) -> FeatureMatrix {
    let dim = m.dim;
    let n_in = m.frames;
    let mut out = FeatureMatrix::zeros(out_fps, n_out, dim);
    if n_in == 0 || n_out == 0 {
        return out;
    }
    for (i, (i0, i1, w)) in align_taps(n_in, n_out).enumerate() {
        let (a, b) = (m.row(i0), m.row(i1));
        let dst = out.row_mut(i);
        for d in 0..dim {
            dst[d] = a[d] + w * (b[d] - a[d]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_for_rule() {
        assert_eq!(frames_for(2.0, 30.0), 60);
        assert_eq!(frames_for(0.1 * 3.0, 10.0), 3); // 0.30000000000000004 * 10
        assert_eq!(frames_for(2.0 - 1e-3, 30.0), 59);
        assert_eq!(frames_for(-1.0, 30.0), 0);
        assert_eq!(frames_for(f64::NAN, 30.0), 0);
    }

    #[test]
    fn align_corners_matches_torch() {
        // torch.nn.functional.interpolate(torch.tensor([[[0.,1.,4.,9.]]]), size=7,
        //   mode="linear", align_corners=True) -> [0, .5, 1, 2.5, 4, 6.5, 9]
        let m = FeatureMatrix::new(4.0, 4, 1, vec![0.0, 1.0, 4.0, 9.0]);
        let a = align_to(&m, 7, 7.0);
        assert_eq!(a.data, vec![0.0, 0.5, 1.0, 2.5, 4.0, 6.5, 9.0]);
        // downsampling 4 -> 3: positions 0, 1.5, 3
        let d = align_to(&m, 3, 3.0);
        assert_eq!(d.data, vec![0.0, 2.5, 9.0]);
        // first and last rows exact, per dim
        let m2 = FeatureMatrix::new(50.0, 5, 2, (0..10).map(|x| x as f32 * 1.3).collect());
        let a2 = align_to(&m2, 13, 30.0);
        assert_eq!(a2.row(0), m2.row(0));
        assert_eq!(a2.row(12), m2.row(4));
        assert_eq!(a2.fps, 30.0);
        // single output frame reads frame 0; single input frame repeats
        assert_eq!(align_to(&m, 1, 1.0).data, vec![0.0]);
        let one = FeatureMatrix::new(1.0, 1, 2, vec![3.0, -1.0]);
        assert_eq!(align_to(&one, 3, 3.0).data, vec![3.0, -1.0, 3.0, -1.0, 3.0, -1.0]);
    }
}
