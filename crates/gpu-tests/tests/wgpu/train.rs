//! A few real training steps of each tiny network on burn's wgpu backend against the same steps
//! on the CPU (the train crate's own loop and tasks: `train_face`, `train_body`, `train_vqvae`,
//! `train_fgd` with `RunOptions::devices`), and data-parallel training over two wgpu devices
//! against one. The two runs draw the same randomness: the initial weights are drawn on the CPU
//! whatever the device (`trainer::train` initialises a model bound for another device on the host);
//! diffusion noise, timesteps and condition masks come from the host generator; dropout, whose
//! masks come from the device's own generator, is off (only the body's tiny preset has it). On
//! CI the wgpu device is Mesa's lavapipe.

use std::path::Path;

use crate::common::{assert_losses_close, corpus, losses};
use burn::prelude::Device;
use unigesture_models::body::GlobalAttention;
use unigesture_models::device::Adapter;
use unigesture_train::config::ConfigSource;
use unigesture_train::tasks::{body, face, fgd, vqvae};
use unigesture_train::trainer::{LoopConfig, RunOptions};

/// Losses within this relative difference of the CPU run's.
const REL: f32 = 1e-3;

fn opts(run: &Path, devices: Vec<Device>) -> RunOptions {
    let mut o = RunOptions::new(run);
    o.devices = devices;
    o
}

fn short(l: &mut LoopConfig, batch: usize, steps: u64) {
    l.batch = batch;
    l.max_steps = Some(steps);
    l.checkpoint_every = 1000;
    l.max_valid_batches = 1;
}

/// Runs `train` into `name/cpu` and `name/gpu` and compares the step losses.
fn compare(name: &str, train: impl Fn(&Path, Vec<Device>)) {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("cpu"), tmp.path().join("gpu"));
    train(&a, vec![Device::flex()]);
    train(&b, vec![gpu]);
    assert_losses_close(&format!("{name}, wgpu vs cpu"), &losses(&b), &losses(&a), REL);
}

#[test]
fn face_training_steps_match_cpu() {
    let c = corpus();
    compare("face", |run, d| {
        face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train, 4, 3), &opts(run, d)).unwrap();
    });
}

#[test]
fn body_training_steps_match_cpu_for_both_attention_kinds() {
    let c = corpus();
    for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
        compare(&format!("body {kind:?}"), |run, d| {
            let adjust = |cfg: &mut body::BodyTrainConfig| {
                short(&mut cfg.train, 4, 3);
                cfg.model.dropout = 0.0;
                cfg.model.global_attention = kind;
            };
            body::train_body(&c.cache, &ConfigSource::Tiny, adjust, &opts(run, d)).unwrap();
        });
    }
}

#[test]
fn vqvae_training_steps_match_cpu() {
    let c = corpus();
    compare("vq-vae", |run, d| {
        vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train, 4, 3), &opts(run, d)).unwrap();
    });
}

#[test]
fn fgd_training_steps_match_cpu() {
    let c = corpus();
    compare("fgd", |run, d| {
        fgd::train_fgd(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train, 4, 3), &opts(run, d)).unwrap();
    });
}

/// Two wgpu devices (the best adapter and the software adapter: two separate wgpu devices
/// with their own memory, one physical adapter on CI) against the first alone, same global
/// batch of 6: the face generator and the FGD autoencoder, whose losses draw no randomness.
#[test]
fn data_parallel_over_two_wgpu_devices_matches_one() {
    let (Some(best), Some(software)) = (crate::gpu(Adapter::Best), crate::gpu(Adapter::Software)) else { return };
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let two = || vec![best.clone(), software.clone()];
    for (name, one_dir, two_dir) in [("face", "f1", "f2"), ("fgd", "g1", "g2")] {
        let run = |dir: &str, devices: Vec<Device>| {
            let o = opts(&tmp.path().join(dir), devices);
            match name {
                "face" => face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train, 6, 4), &o).map(|_| ()),
                _ => fgd::train_fgd(&c.cache, &ConfigSource::Tiny, |cfg| short(&mut cfg.train, 6, 4), &o).map(|_| ()),
            }
            .unwrap()
        };
        run(one_dir, vec![best.clone()]);
        run(two_dir, two());
        let (l1, l2) = (losses(&tmp.path().join(one_dir)), losses(&tmp.path().join(two_dir)));
        assert_losses_close(&format!("{name}, 2 wgpu devices vs 1"), &l2, &l1, REL);
    }
}
