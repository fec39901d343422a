//! An exponential moving average of the weights (Polyak averaging): what a diffusion model is
//! usually sampled with, since the last iterate of SGD carries the noise of its last batches.
//!
//! After optimiser update `t` (counted from 0), `θ̄ ← d_t θ̄ + (1 − d_t) θ` with the decay warmed
//! up as `d_t = min(d, (1 + t) / (10 + t))`, so that the average forgets the initial weights in
//! the first steps instead of over `1 / (1 − d)` of them. The average lives on the loop's plain
//! (non-autodiff) device and is saved in every checkpoint, so `--resume` continues it exactly.
//!
//! Written here because burn 0.22 has no moving average of a module's weights; it is one visit of
//! the trained module's parameters and one map over the average's, matched by parameter id.
//!
//! Off by default (`train.ema_decay`, `--ema-decay`). Measured on the demo's tiny body
//! (scripts/demo_body.json before its `audio_mask_prob`, 20000 steps, the synchronous corpus, DDIM-10 on the test split of
//! another corpus seed): decay 0.999 gave valid loss 0.00726 against the last iterate's 0.00731,
//! but diffusion FGD 23.4 against 14.9 and BC 0.280 against 0.280 — no gain at this size.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;

/// The decay of update `t` (0-based) for the configured decay `d`.
pub fn decay_at(decay: f64, t: u64) -> f64 {
    decay.min((1 + t) as f64 / (10 + t) as f64)
}

/// `ema ← d ema + (1 − d) model`, for every float parameter the two share (by id); `model` may
/// live on the autodiff device, its values are read in inference mode.
pub fn update<M: Module>(ema: M, model: &M, d: f64) -> M {
    let mut cur = Collect(HashMap::new());
    model.valid().visit(&mut cur);
    ema.map(&mut Blend { cur: cur.0, d: d as f32 })
}

struct Collect(HashMap<ParamId, Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let t = p.val();
        let n = t.shape().num_elements();
        self.0.insert(p.id, t.reshape([n]));
    }
}

struct Blend {
    cur: HashMap<ParamId, Tensor<1>>,
    d: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(c) = self.cur.remove(&p.id) else { return p };
        let d = self.d;
        p.map(|e| {
            let shape = e.shape();
            e.mul_scalar(d).add(c.reshape(shape).mul_scalar(1.0 - d))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    fn weights(m: &Linear) -> Vec<f32> {
        m.weight.val().into_data().try_into_vec::<f32>().unwrap()
    }

    #[test]
    fn decay_warms_up_then_holds() {
        assert!((decay_at(0.999, 0) - 0.1).abs() < 1e-12);
        assert!((decay_at(0.999, 90) - 0.91).abs() < 1e-12);
        assert_eq!(decay_at(0.999, 1_000_000), 0.999);
    }

    #[test]
    fn update_blends_each_parameter_with_its_own() {
        let dev = Device::flex();
        let _guard = crate::trainer::backend_rng_lock();
        dev.seed(3);
        let a = LinearConfig::new(3, 2).init(&dev);
        let b = LinearConfig::new(3, 2).init(&dev);
        let (wa, wb) = (weights(&a), weights(&b));
        let ba: Vec<f32> = a.bias.as_ref().unwrap().val().into_data().try_into_vec().unwrap();
        // `b` is a different module (other ids): nothing of it may leak into `a`'s average.
        let same = update(a.clone(), &b, 0.25);
        assert_eq!(weights(&same), wa);
        // Against a copy of itself moved by +1 everywhere, the average moves by 1 − d.
        let moved = a.clone().map(&mut AddOne);
        let avg = update(a, &moved, 0.25);
        for (x, y) in weights(&avg).iter().zip(&wa) {
            assert!((x - (y + 0.75)).abs() < 1e-6, "{x} vs {y}");
        }
        let bavg: Vec<f32> = avg.bias.as_ref().unwrap().val().into_data().try_into_vec().unwrap();
        for (x, y) in bavg.iter().zip(&ba) {
            assert!((x - (y + 0.75)).abs() < 1e-6);
        }
        assert_ne!(wa, wb);
    }

    struct AddOne;
    impl ModuleMapper for AddOne {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            p.map(|t| t.add_scalar(1.0))
        }
    }
}
