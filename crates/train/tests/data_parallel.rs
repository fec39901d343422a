//! Data-parallel training (`RunOptions::devices` with several entries) against one device at the
//! same global batch, on the CPU: two handles of the flex device, so the batch is cut into two
//! shards whose scaled gradients burn accumulates, exactly the multi-device step's arithmetic
//! without a second device's rounding. The face generator and the FGD autoencoder draw no
//! randomness in their losses, so the two runs see the same data and must agree up to float
//! summation order. (The wgpu version of this test runs two real devices: crates/gpu-tests/tests/wgpu/train.rs.)

mod common;

use burn::prelude::Device;
use common::{assert_losses_close, corpus, losses};
use unigesture_train::config::ConfigSource;
use unigesture_train::tasks::{face, fgd};
use unigesture_train::trainer::{LoopConfig, RunOptions};

/// Measured on this machine: largest relative difference 1.9e-7 (loss) over these runs (float
/// summation order); 1e-4 leaves room for other CPUs without hiding a wrong scaling (a shard's
/// gradient counted twice or at full weight moves the gradient norm by tens of percent).
const REL: f32 = 1e-4;

fn short(l: &mut LoopConfig) {
    l.batch = 5;
    l.max_steps = Some(5);
    l.checkpoint_every = 1000;
    l.max_valid_batches = 1;
}

#[test]
fn two_shards_train_like_one_device_at_the_same_batch() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    for name in ["face", "fgd"] {
        let mut got = Vec::new();
        for devices in [vec![Device::flex()], vec![Device::flex(), Device::flex()]] {
            let run = tmp.path().join(format!("{name}-{}", devices.len()));
            let mut o = RunOptions::new(&run);
            o.devices = devices;
            match name {
                "face" => face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train), &o).map(|_| ()),
                _ => fgd::train_fgd(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train), &o).map(|_| ()),
            }
            .unwrap();
            got.push(losses(&run));
        }
        assert_losses_close(&format!("{name}, 2 shards vs 1 device"), &got[1], &got[0], REL);
        // The runs learn: the check above is not between two constant curves.
        assert!(got[0].iter().any(|l| (l.0 - got[0][0].0).abs() > 1e-3 * got[0][0].0), "{name}: loss does not move");
    }
}
