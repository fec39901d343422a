//! A body-denoiser training step and sampling step on every backend this build has, beside the
//! CPU (flex) figures of the same run.
//!
//! `cargo bench -p unigesture-train --bench backends` measures the CPU; add
//! `--features unigesture-models/wgpu` (or `/cuda`, `/vulkan`, `/metal`) for that backend too.
//! `DEVICES=cpu,wgpu:cpu` picks the devices instead (each one alone, not data-parallel).
//!
//! - training step: the train crate's own step (`parallel::loss_and_grads` on the body task's
//!   batch: memory pass, q_sample, forward, Huber loss, backward), global-norm clipping and an
//!   AdamW step, on the autodiff device; batch BATCH (default 8), tiny and paper presets;
//! - sampling step: one denoiser call on conditions prepared once per chunk
//!   (`prepare`, as the samplers run it), batch 1, on the plain device, on the network the
//!   sampling pipeline runs there (the CPU engine `unigesture_models::cpu::CpuDenoiser` on flex).
//!
//! On the CPU the step is also timed as a bare loop (loss, backward, optimiser, nothing else,
//! the one-device loop before the step moved behind `loss_and_grads`): the ratio shows the
//! device seam costs the CPU nothing. Each figure is the minimum over ITERS runs (default 5
//! for tiny, 2 for paper) after one warm-up run; GPU warm-up includes compiling the kernels.
//! Software Vulkan (lavapipe) runs the GPU kernels on the CPU and is no guide to GPU speed.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::TensorData;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};
use unigesture_data::Split;
use unigesture_features::MelFeatures;
use unigesture_models::body::{BodyCond, BodyNetwork};
use unigesture_models::cpu::CpuDenoiser;
use unigesture_models::device::{Adapter, Backend, DeviceList, DeviceSpec};
use unigesture_train::config::ConfigSource;
use unigesture_train::dataset::CacheDataset;
use unigesture_train::optim::clip_global_norm;
use unigesture_train::parallel::loss_and_grads;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::run::DataInfo;
use unigesture_train::tasks::body::{BodyTask, BodyTrainConfig};
use unigesture_train::trainer::{Part, Task};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// Minimum ms over `iters` runs after one warm-up run; also the warm-up's ms.
fn time<F: FnMut()>(iters: usize, mut f: F) -> (f64, f64) {
    let t0 = Instant::now();
    f();
    let warm = t0.elapsed().as_secs_f64() * 1e3;
    let best = (0..iters.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min);
    (best, warm)
}

fn devices() -> Vec<DeviceSpec> {
    if let Ok(list) = std::env::var("DEVICES") {
        let l: DeviceList = list.parse().unwrap_or_else(|e| panic!("DEVICES: {e}"));
        let mut specs = vec![DeviceSpec::Cpu];
        specs.extend(l.specs().iter().filter(|s| **s != DeviceSpec::Cpu));
        return specs;
    }
    Backend::built()
        .into_iter()
        .map(|b| match b {
            Backend::Cpu => DeviceSpec::Cpu,
            Backend::Cuda => DeviceSpec::Cuda(0),
            Backend::Wgpu => DeviceSpec::Wgpu(Adapter::Best),
            Backend::Vulkan => DeviceSpec::Vulkan(Adapter::Best),
            Backend::Metal => DeviceSpec::Metal(Adapter::Best),
        })
        .collect()
}

struct Row {
    device: String,
    train: (f64, f64),
    sample: (f64, f64),
}

fn train_step(task: &BodyTask, cfg: &BodyTrainConfig, dev: &Device, batch: usize, iters: usize) -> (f64, f64) {
    let ad = dev.clone().autodiff();
    let host = Device::flex().autodiff();
    host.seed(1);
    let model = cfg.model.init(&host);
    let mut model = Some(if host == ad { model } else { model.fork(&ad) });
    let mut optim = cfg.optim.build();
    let n = task.len(Part::Train);
    let mut s = 0usize;
    let devices = [ad.clone()];
    time(iters, || {
        let idx: Vec<usize> = (0..batch).map(|i| (s * batch + i) % n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(s as u64);
        ad.seed(s as u64);
        let m = model.take().unwrap();
        let (lv, mut grads) = loss_and_grads(task, &m, &idx, &devices, &mut rng);
        assert!(lv.is_finite());
        let (m, _) = clip_global_norm(m, &mut grads, 1.0);
        let m = optim.step(cfg.optim.lr, m, grads);
        // Wait for the device: the step's parameters exist only once its kernels have run.
        dev.sync().expect("device sync");
        model = Some(m);
        s += 1;
    })
}

fn bare_step(task: &BodyTask, cfg: &BodyTrainConfig, batch: usize, iters: usize) -> (f64, f64) {
    let ad = Device::flex().autodiff();
    ad.seed(1);
    let mut model = Some(cfg.model.init(&ad));
    let mut optim = cfg.optim.build();
    let n = task.len(Part::Train);
    let mut s = 0usize;
    time(iters, || {
        let idx: Vec<usize> = (0..batch).map(|i| (s * batch + i) % n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(s as u64);
        ad.seed(s as u64);
        let m = model.take().unwrap();
        let b = task.batch(Part::Train, &idx);
        let loss = task.loss(&m, &b, &ad, &mut rng);
        let lv: f32 = loss.clone().into_scalar();
        assert!(lv.is_finite());
        let mut grads = GradientsParams::from_grads(loss.backward(), &m);
        let (m, _) = clip_global_norm(m, &mut grads, 1.0);
        model = Some(optim.step(cfg.optim.lr, m, grads));
        s += 1;
    })
}

fn sampling_step(cfg: &BodyTrainConfig, dev: &Device, iters: usize) -> (f64, f64) {
    let c = &cfg.model;
    let cpu = Device::flex();
    cpu.seed(2);
    let model = c.init(&cpu).to_device(dev);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut rnd = |shape: [usize; 3]| {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::<3>::from_data(TensorData::new(v, shape), dev)
    };
    let t = c.chunk_len;
    let x = rnd([1, t, c.pose_dim]);
    let prev = rnd([1, t, c.pose_dim]);
    let style = unigesture_models::face::style_one_hot(&[0], c.n_styles, dev).unwrap();
    let cond = BodyCond::new(rnd([1, c.n_seed, c.pose_dim]), style, rnd([1, t, c.audio_dim]));
    // The network the sampling pipeline runs: the CPU engine on flex, burn's ops elsewhere.
    match CpuDenoiser::new(&model) {
        Some(engine) => sampling_loop(&engine, x, prev, cond, iters),
        None => sampling_loop(&model, x, prev, cond, iters),
    }
}

fn sampling_loop<N: BodyNetwork>(net: &N, x: Tensor<3>, prev: Tensor<3>, cond: BodyCond, iters: usize) -> (f64, f64) {
    let mem = net.memory(prev, &cond);
    let prepared = net.prepare(&cond.with_memory(mem));
    time(iters, || {
        let _: f32 = net.denoise(x.clone(), &[500], &prepared).sum().into_scalar();
    })
}

fn main() {
    unigesture_io::alloc::keep_freed_memory();
    let batch = env("BATCH", 8);
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("beat");
    write_corpus(&data, &SynthConfig { speakers: 2, takes: 2, seconds: 12.0, seed: 1 }, &SynthRules::default()).unwrap();
    let cache = tmp.path().join("cache");
    prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    let ds = CacheDataset::open_splits(&cache, &[Split::Train, Split::Val]).unwrap();
    let info = DataInfo::from_meta(&ds.meta);
    let specs = devices();
    println!("backends built: {}", Backend::built().iter().map(|b| b.name()).collect::<Vec<_>>().join(", "));

    for preset in [ConfigSource::Tiny, ConfigSource::Paper] {
        let p = preset.name();
        let iters = env("ITERS", if preset == ConfigSource::Tiny { 5 } else { 2 });
        let cfg = BodyTrainConfig::resolve(&preset, &info).unwrap();
        let task = BodyTask::new(&ds, &cfg);
        let mut rows: Vec<Row> = Vec::new();
        for spec in &specs {
            let dev = match spec.open() {
                Ok(d) => d,
                Err(e) => {
                    println!("{spec}: skipped ({e})");
                    continue;
                }
            };
            let train = train_step(&task, &cfg, &dev, batch, iters);
            let sample = sampling_step(&cfg, &dev, iters * 4);
            rows.push(Row { device: spec.to_string(), train, sample });
        }
        let cpu = rows.iter().find(|r| r.device == "cpu").map(|r| (r.train.0, r.sample.0)).expect("cpu row");
        println!("body {p}, training step at batch {batch} / sampling step at batch 1 (min ms, warm-up ms, time relative to cpu):");
        for r in &rows {
            println!(
                "  {:14} train {:9.1} ms (warm-up {:9.1}) x{:7.2}   sample {:8.2} ms (warm-up {:9.1}) x{:7.2}",
                r.device,
                r.train.0,
                r.train.1,
                r.train.0 / cpu.0,
                r.sample.0,
                r.sample.1,
                r.sample.0 / cpu.1
            );
        }
        let bare = bare_step(&task, &cfg, batch, iters);
        println!("  cpu bare loop  train {:9.1} ms; train-crate step / bare loop = {:.3}", bare.0, cpu.0 / bare.0);
    }
}
