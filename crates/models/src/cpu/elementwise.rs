//! The networks' element ops whose burn-flex kernels are slow (scalar loops), each with burn's
//! semantics: on the flex device they run the vectorised host loops written here; on every
//! other device they are burn's own ops, so a GPU backend never copies a tensor to the host.
//! Measured on burn-flex (paper-size body denoiser, 2 cores): GELU and its backward ~25% of a
//! forward with burn's scalar `erf`; burn's `Dropout` mask ~15% of a training step.

use burn::nn::Dropout;
use burn::prelude::*;
use burn::tensor::activation;
use burn::tensor::TensorData;

/// Whether `device` (or the device under its autodiff) is burn-flex, where these kernels run.
pub fn on_flex(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// GELU `x·Φ(x) = ½x(1 + erf(x/√2))`: burn's `gelu` off flex; on flex a vectorisable erf, equal
/// to burn's `gelu` within `2·10⁻⁷·(1 + |x|)`. burn-flex evaluates GELU (and its backward) one element at a time through
/// a scalar `erf` (~12 ns per element here: ~25% of a paper-size forward). Hand-written because
/// no crate of the stack offers a batched erf:
/// * `erf(z)`, `z ≥ 0`: Abramowitz & Stegun 7.1.26, `1 − t(a₁ + t(a₂ + t(a₃ + t(a₄ + t a₅))))·e^{−z²}`,
///   `t = 1/(1 + p z)` (`|error| ≤ 1.5·10⁻⁷`), odd extension for `z < 0`;
/// * `e^y`, `y ≤ 0`: `2ⁿ·e^r` with `n = round(y/ln 2)` (magic-number rounding, `y ≥ −87`), `r` by a
///   two-part `ln 2` (Cody–Waite) and `e^r` by its degree-7 Taylor polynomial (`|r| ≤ ln2/2`:
///   relative error `< 10⁻⁸`).
///
/// On the autodiff device the value comes from the same host evaluation and the gradient from
/// `GELU'(x) = Φ(x) + x·φ(x)` evaluated alongside: `y = GELU(x)_const + (x − detach(x))·GELU'(x)_const`
/// (value exactly the constant, derivative exactly `GELU'`), three element passes instead of
/// burn's two scalar-erf passes.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    if !on_flex(&device) {
        return activation::gelu(x);
    }
    let shape = x.shape();
    let train = device.is_autodiff();
    let host = if train { x.clone().inner() } else { x.clone() };
    let Ok(mut v) = host.try_into_vec_as::<f32>() else {
        return activation::gelu(x);
    };
    let mut d = if train { vec![0f32; v.len()] } else { Vec::new() };
    gelu_host(&mut v, train.then_some(d.as_mut_slice()));
    let y = Tensor::<D>::from_data(TensorData::new(v, shape.clone()), &device);
    if !train {
        return y;
    }
    let dy = Tensor::<D>::from_data(TensorData::new(d, shape), &device);
    y + (x.clone() - x.detach()) * dy
}

/// In place `v ← GELU(v)`; `grad`, when given, receives `GELU'(v)` (see [`gelu`]).
/// Inlined, so that inside a `simd_kernel!` it vectorises for the CPU's widest lanes.
#[inline(always)]
pub(crate) fn gelu_slice(v: &mut [f32], grad: Option<&mut [f32]>) {
    const A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_8, -1.453_152_1, 1.061_405_4];
    const P: f32 = 0.327_591_1;
    const FRAC_1_SQRT_2: f32 = std::f32::consts::FRAC_1_SQRT_2;
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    #[inline(always)]
    fn one(x: f32) -> (f32, f32) {
        let z = (x * FRAC_1_SQRT_2).abs();
        let t = 1.0 / (1.0 + P * z);
        let e = super::kernels::exp_neg(-z * z);
        let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
        let erf = (1.0 - poly * e).copysign(x);
        let cdf = 0.5 * (1.0 + erf);
        (x * cdf, cdf + x * INV_SQRT_2PI * e)
    }
    match grad {
        None => v.iter_mut().for_each(|x| *x = one(*x).0),
        Some(g) => v.iter_mut().zip(g.iter_mut()).for_each(|(x, g)| {
            let (y, dy) = one(*x);
            *x = y;
            *g = dy;
        }),
    }
}

/// [`gelu_slice`] over rayon's threads, vectorised (`simd_kernel!`).
fn gelu_host(v: &mut [f32], grad: Option<&mut [f32]>) {
    use rayon::prelude::*;
    super::kernels::simd_kernel! {
        fn chunk_kernel(v: &mut [f32], grad: Option<&mut [f32]>) {
            gelu_slice(v, grad)
        }
    }
    let chunk = v.len().div_ceil(rayon::current_num_threads().max(1)).max(4096);
    match grad {
        None => v.par_chunks_mut(chunk).for_each(|c| chunk_kernel(c, None)),
        Some(g) => v.par_chunks_mut(chunk).zip(g.par_chunks_mut(chunk)).for_each(|(c, g)| chunk_kernel(c, Some(g))),
    }
}

/// Dropout with burn's semantics (identity off the autodiff device, when the layer is not
/// training, or for `p = 0`; else each element kept with probability `1 − p` and scaled by
/// `1/(1 − p)`). Off flex it is burn's `Dropout::forward` (mask drawn on the device). On flex
/// the mask is faster: burn's own `Dropout::forward` draws one Bernoulli sample
/// per element through its generic sampler and then multiplies twice, which took ~15% of a
/// training step. Here one 64-bit seed is drawn from burn's process-global generator (so
/// `device.seed` still fixes every mask), a ChaCha8 stream gives one `u32` per element, kept
/// iff `u < round((1 − p)·2³²)`, and the mask holds `0` or `1/(1 − p)` so that one product
/// applies it (`x·(1/(1 − p))` rounds exactly as burn's `(x·1)·(1/(1 − p))`).
pub fn dropout<const D: usize>(layer: &Dropout, x: Tensor<D>) -> Tensor<D> {
    if !layer.training.is_enabled() || !x.device().is_autodiff() || layer.prob == 0.0 {
        return x;
    }
    if !on_flex(&x.device()) {
        return layer.forward(x);
    }
    use rand::{Rng, SeedableRng};
    let device = x.device();
    let keep = 1.0 - layer.prob;
    // Three uniforms in [0, 1) from burn's generator: 3 × 24 bits of entropy for the seed.
    let draws: Vec<f32> =
        Tensor::<1>::random([3], burn::tensor::Distribution::Default, &device.clone().inner()).try_into_vec_as::<f32>().unwrap_or_default();
    let seed = draws
        .iter()
        .fold(0x9e37_79b9_7f4a_7c15u64, |h, v| (h ^ ((v * 16_777_216.0) as u64)).wrapping_mul(0x0100_0000_01b3).rotate_left(29));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let shape = x.shape();
    let n = shape.num_elements();
    let threshold = (keep * 4_294_967_296.0).round().min(u32::MAX as f64) as u64;
    let scale = (1.0 / keep) as f32;
    let mut mask = vec![0f32; n];
    let mut buf = [0u32; 1024];
    for chunk in mask.chunks_mut(1024) {
        let r = &mut buf[..chunk.len()];
        rng.fill(r);
        for (m, &u) in chunk.iter_mut().zip(r.iter()) {
            if (u as u64) < threshold {
                *m = scale;
            }
        }
    }
    x * Tensor::<D>::from_data(TensorData::new(mask, shape), &device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::DropoutConfig;

    fn max_abs_diff<const D: usize>(a: &Tensor<D>, b: &Tensor<D>) -> f32 {
        (a.clone() - b.clone()).abs().max().into_scalar()
    }

    /// The fast GELU is burn's within 2e-7·(1 + |x|), its gradient burn's within 1e-6, on a
    /// dense grid over [−12, 12] (tails included) and at the extremes.
    #[test]
    fn gelu_fast_matches_gelu_and_its_gradient() {
        let ad = Device::flex().autodiff();
        let mut xs: Vec<f32> = (0..=240_000).map(|i| -12.0 + i as f32 * 1e-4).collect();
        xs.extend([0.0, -0.0, 1e-30, -1e-30, 30.0, -30.0, 1e4, -1e4, f32::MIN_POSITIVE]);
        let n = xs.len();
        let x = Tensor::<1>::from_data(TensorData::new(xs.clone(), [n]), &ad).require_grad();
        let want = activation::gelu(x.clone());
        let got = gelu(x.clone());
        let (w, g): (Vec<f32>, Vec<f32>) =
            (want.clone().inner().try_into_vec_as::<f32>().unwrap(), got.clone().inner().try_into_vec_as::<f32>().unwrap());
        for i in 0..n {
            assert!((w[i] - g[i]).abs() <= 2e-7 * (1.0 + xs[i].abs()), "x={} gelu {} fast {}", xs[i], w[i], g[i]);
        }
        let gw: Vec<f32> = x.grad(&want.sum().backward()).unwrap().try_into_vec_as::<f32>().unwrap();
        let gg: Vec<f32> = x.grad(&got.clone().sum().backward()).unwrap().try_into_vec_as::<f32>().unwrap();
        for i in 0..n {
            assert!((gw[i] - gg[i]).abs() <= 1e-6, "x={} grad {} fast {}", xs[i], gw[i], gg[i]);
        }
        // The plain-device path gives the same values.
        let plain = Device::flex();
        let xp = Tensor::<1>::from_data(TensorData::new(xs, [n]), &plain);
        assert_eq!(max_abs_diff(&gelu(xp), &got.inner()), 0.0);
    }

    /// The fast dropout keeps each element with probability 1 − p, scales kept ones by
    /// 1/(1 − p), is the identity off the autodiff device and when disabled, and is fixed by
    /// the device seed.
    #[test]
    fn dropout_rate_scale_and_seed() {
        // The masks come from the process-global generator, which other tests draw from.
        let _rng = crate::backend_rng_lock();
        let ad = Device::flex().autodiff();
        let layer = DropoutConfig::new(0.1).init();
        let x = Tensor::<1>::ones([200_000], &ad);
        // Tests that initialise networks draw from the same generator without the lock; one that
        // draws between `seed` and `dropout` changes the mask. So the same-seed check may take a
        // few attempts; a dropout that ignored the seed would fail every one.
        let masked = |seed: u64| -> Vec<f32> {
            ad.seed(seed);
            dropout(&layer, x.clone()).try_into_vec_as::<f32>().unwrap()
        };
        let y = (0..5)
            .find_map(|_| {
                let (a, b) = (masked(5), masked(5));
                (a == b).then_some(a)
            })
            .expect("the same device seed gave different dropout masks in 5 attempts");
        let kept = y.iter().filter(|&&v| v != 0.0).count() as f64 / y.len() as f64;
        // Binomial std at n = 2e5 is 6.7e-4; 4 sigma.
        assert!((kept - 0.9).abs() < 0.003, "keep rate {kept}");
        assert!(y.iter().all(|&v| v == 0.0 || v == (1.0f64 / 0.9) as f32));
        let y3: Vec<f32> = dropout(&layer, x.clone()).try_into_vec_as::<f32>().unwrap();
        assert_ne!(y, y3);
        let plain = Device::flex();
        let xp = Tensor::<1>::ones([1000], &plain);
        assert_eq!(max_abs_diff(&dropout(&layer, xp.clone()), &xp), 0.0);
        // A gradient flows through the kept elements only, scaled.
        let xg = Tensor::<1>::ones([1000], &ad).require_grad();
        ad.seed(6);
        let out = dropout(&layer, xg.clone());
        let mask: Vec<f32> = out.clone().inner().try_into_vec_as::<f32>().unwrap();
        let g: Vec<f32> = xg.grad(&out.sum().backward()).unwrap().try_into_vec_as::<f32>().unwrap();
        assert_eq!(g, mask);
    }
}
