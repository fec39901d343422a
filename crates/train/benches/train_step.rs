//! Training-step cost of each network through the full loop (`trainer::train`: batching,
//! global-norm clipping, schedule, loss history, checkpoints), printed as a ratio to a bare loop
//! measured in the same process (the same task's batches, loss, backward and optimiser step,
//! nothing else). Also the absolute step time of the tiny and paper presets on this CPU.
//!
//! `cargo bench -p unigesture-train --bench train_step` (STEPS=N to change the count).
//! The full loop also runs the per-epoch validation, the VQ-VAE's codebook monitor and dead-code
//! restart, and writes one checkpoint at the end: with few steps those dominate the ratio.

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};
use unigesture_data::Split;
use unigesture_features::MelFeatures;
use unigesture_train::config::ConfigSource;
use unigesture_train::dataset::CacheDataset;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::run::DataInfo;
use unigesture_train::tasks::{body, face, vqvae};
use unigesture_train::trainer::{self, Part, RunOptions, Task};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn bare<T: Task>(task: &T, model: T::Model, optim: &unigesture_train::optim::OptimConfig, batch: usize, steps: usize) -> f64 {
    let dev = Device::flex().autodiff();
    let mut opt = optim.build();
    let mut model = model;
    let n = task.len(Part::Train);
    let b = batch.min(n);
    let t0 = Instant::now();
    for s in 0..steps {
        let idx: Vec<usize> = (0..b).map(|i| (s * b + i) % n).collect();
        let batch = task.batch(Part::Train, &idx);
        let mut rng = ChaCha8Rng::seed_from_u64(s as u64);
        let loss = task.loss(&model, &batch, &dev, &mut rng);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = opt.step(optim.lr, model, grads);
    }
    t0.elapsed().as_secs_f64() / steps as f64
}

fn main() {
    unigesture_io::alloc::keep_freed_memory();
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(40);
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("beat");
    write_corpus(&data, &SynthConfig { speakers: 2, takes: 4, seconds: 12.0, seed: 1 }, &SynthRules::default()).unwrap();
    let cache = tmp.path().join("cache");
    let t0 = Instant::now();
    let r = prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    println!(
        "prepare: {} takes, {} frames in {:.2} s ({:.0}x real time)",
        r.meta.takes.len(),
        r.frames,
        r.seconds,
        r.frames as f64 / 30.0 / t0.elapsed().as_secs_f64()
    );
    let ds = CacheDataset::open_splits(&cache, &[Split::Train, Split::Val]).unwrap();
    let info = DataInfo::from_meta(&ds.meta);
    let ad = Device::flex().autodiff();
    let run = |name: &str| {
        let mut o = RunOptions::new(tmp.path().join(format!("run-{name}")));
        o.resume = false;
        o
    };

    for preset in [ConfigSource::Tiny, ConfigSource::Paper] {
        let p = preset.name();
        let s = if preset == ConfigSource::Tiny { steps } else { 3.max(steps / 10) };
        let batch = if preset == ConfigSource::Tiny { 16 } else { 4 };

        let mut c = face::FaceTrainConfig::resolve(&preset, &info).unwrap();
        c.train.max_steps = Some(s as u64);
        c.train.batch = batch;
        c.train.checkpoint_every = s as u64;
        let task = face::FaceTask::new(&ds, &c);
        let base = bare(&task, c.model.init(&ad), &c.optim, batch, s);
        let t1 = Instant::now();
        trainer::train(&task, |d| c.model.init(d), &c.optim, &c.schedule, &c.train, &run(&format!("face-{p}"))).unwrap();
        let full = t1.elapsed().as_secs_f64() / s as f64;
        println!(
            "face  {p:5} batch {batch:3}: bare {:8.2} ms/step, full loop {:8.2} ms/step, ratio {:.3}",
            base * 1e3,
            full * 1e3,
            full / base
        );

        let mut c = body::BodyTrainConfig::resolve(&preset, &info).unwrap();
        c.train.max_steps = Some(s as u64);
        c.train.batch = batch;
        c.train.checkpoint_every = s as u64;
        let task = body::BodyTask::new(&ds, &c);
        let base = bare(&task, c.model.init(&ad), &c.optim, batch, s);
        let t1 = Instant::now();
        trainer::train(&task, |d| c.model.init(d), &c.optim, &c.schedule, &c.train, &run(&format!("body-{p}"))).unwrap();
        let full = t1.elapsed().as_secs_f64() / s as f64;
        println!(
            "body  {p:5} batch {batch:3}: bare {:8.2} ms/step, full loop {:8.2} ms/step, ratio {:.3}",
            base * 1e3,
            full * 1e3,
            full / base
        );

        let mut c = vqvae::VqTrainConfig::resolve(&preset, &info).unwrap();
        c.train.max_steps = Some(s as u64);
        c.train.batch = batch;
        c.train.checkpoint_every = s as u64;
        let task = vqvae::VqTask::new(&ds, &c);
        let base = bare(&task, c.model.init(&ad), &c.optim, batch, s);
        let t1 = Instant::now();
        trainer::train(&task, |d| c.model.init(d), &c.optim, &c.schedule, &c.train, &run(&format!("vq-{p}"))).unwrap();
        let full = t1.elapsed().as_secs_f64() / s as f64;
        println!(
            "vqvae {p:5} batch {batch:3}: bare {:8.2} ms/step, full loop {:8.2} ms/step, ratio {:.3}",
            base * 1e3,
            full * 1e3,
            full / base
        );
    }
}
