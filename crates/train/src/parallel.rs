//! One optimisation step's loss and gradients, on one device or data-parallel over several.
//!
//! Several devices follow burn's multi-device training (burn-train's `MultiDeviceLearningStrategy`
//! with `MultiDeviceOptim::OptimMainDevice`), built from the same burn primitives: the batch of
//! `B` samples is cut into contiguous shards of `B_k` samples, one per device (fewer devices
//! when `B` is smaller than the list); the model is `fork`ed to each device; each shard's loss
//! `L_k` (a mean over its samples) is scaled by `B_k / B` before `backward`, so that the sum of
//! the shards' gradients is the gradient of the whole batch's mean loss
//! `L = Σ_k (B_k / B) L_k`; burn's `GradientsParams::to_device` moves each shard's gradients
//! to the main device (the first) and its `GradientsAccumulator` sums them there, where the
//! optimiser steps once.
//!
//! The shards are queued from this thread in device order and draw from the step's generator
//! in that order, so a run stays a function of (seed, step) as on one device; GPU backends
//! execute asynchronously, so while one device computes the next shard is queued, and the loss
//! values are read back only after every shard's backward pass is queued. burn 0.22.1's
//! collective all-reduce (its DDP strategy) is implemented for CUDA (NCCL) only; this path runs
//! on every backend.
//!
//! With one device the step is exactly the one-device loop: the whole batch, no scaling.

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::*;
use rand_chacha::ChaCha8Rng;

use crate::trainer::{Part, Task};

/// The contiguous shards of `idx` over at most `devices` devices: sizes differ by at most one,
/// larger first, none empty.
pub fn shards(idx: &[usize], devices: usize) -> Vec<&[usize]> {
    let n = devices.clamp(1, idx.len().max(1));
    let (q, r) = (idx.len() / n, idx.len() % n);
    let mut out = Vec::with_capacity(n);
    let mut start = 0;
    for k in 0..n {
        let len = q + usize::from(k < r);
        out.push(&idx[start..start + len]);
        start += len;
    }
    out
}

/// The batch loss (as a host value) and its gradients on the main device `devices[0]` for
/// the training samples `idx`; `devices` are autodiff devices and `model` lives on the first.
pub fn loss_and_grads<T: Task>(
    task: &T,
    model: &T::Model,
    idx: &[usize],
    devices: &[Device],
    rng: &mut ChaCha8Rng,
) -> (f32, GradientsParams) {
    let main = &devices[0];
    if devices.len() == 1 {
        let batch = task.batch(Part::Train, idx);
        let loss = task.loss(model, &batch, main, rng);
        let lv: f32 = loss.clone().into_scalar();
        return (lv, GradientsParams::from_grads(loss.backward(), model));
    }
    let parts = shards(idx, devices.len());
    let total = idx.len() as f64;
    let mut accumulator = GradientsAccumulator::<T::Model>::new();
    let mut losses = Vec::with_capacity(parts.len());
    for (part, device) in parts.iter().zip(devices) {
        let replica = if device == main { model.clone() } else { model.clone().fork(device) };
        let batch = task.batch(Part::Train, part);
        let w = part.len() as f64 / total;
        let loss = task.loss(&replica, &batch, device, rng) * w;
        losses.push(loss.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &replica).to_device(main, &replica);
        accumulator.accumulate(model, grads);
    }
    let lv = losses.into_iter().map(|l| l.into_scalar::<f32>() as f64).sum::<f64>() as f32;
    (lv, accumulator.grads())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_batch_in_order() {
        let idx: Vec<usize> = (10..17).collect();
        let s = shards(&idx, 3);
        assert_eq!(s, vec![&idx[0..3], &idx[3..5], &idx[5..7]]);
        assert_eq!(shards(&idx, 1), vec![&idx[..]]);
        // More devices than samples: one sample each, the rest idle.
        let two = [4, 9];
        assert_eq!(shards(&two, 4), vec![&two[0..1], &two[1..2]]);
        assert_eq!(shards(&idx, 7).len(), 7);
    }
}
