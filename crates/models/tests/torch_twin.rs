//! The PyTorch twin of the body denoiser (scripts/torch_body_twin.py, the baseline of the
//! speed ratios printed by `cargo bench -p unigesture-train --bench body_denoiser`) computes
//! the same network: the same weights loaded into `BodyDenoiser` give the twin's outputs to
//! 1e-4, for both global-attention kinds, through burn's ops and through the CPU engine.
//!
//! Fixture (tests/fixtures/torch_twin, written by `python3 scripts/torch_body_twin.py
//! parity-fixture crates/models/tests/fixtures/torch_twin`): per kind a small config (widths 16,
//! 2 heads × 8, 2 layers, FF 32, local window 5 over 12 frames, memory of 8 frames, dropout 0)
//! with random weights as a `BodyDenoiser` checkpoint folder (`{kind}/`), and
//! `{kind}_io.safetensors`: inputs (batch 2, timesteps 0 and 537, sample 0 without its seed,
//! sample 1 without its style) and the twin's outputs: `x0` (no memory) and, for
//! Transformer-XL, the memory of a previous segment (clean motion at t = 0, same masks) and
//! `x0_with_memory`.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::TensorData;
use unigesture_models::body::{BodyCond, BodyDenoiser, BodyNetwork, CondMask, GlobalAttention};
use unigesture_models::cpu::CpuDenoiser;

const TOL: f32 = 1e-4;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/torch_twin")
}

struct Io {
    bytes: Vec<u8>,
}

impl Io {
    fn read(kind: &str) -> Io {
        Io { bytes: std::fs::read(dir().join(format!("{kind}_io.safetensors"))).unwrap() }
    }

    fn raw(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let st = safetensors::SafeTensors::deserialize(&self.bytes).unwrap();
        let v = st.tensor(name).unwrap_or_else(|_| panic!("fixture has no {name}"));
        let vals = match v.dtype() {
            safetensors::Dtype::F32 => v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            safetensors::Dtype::I64 => v.data().chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
            d => panic!("{name}: unexpected dtype {d:?}"),
        };
        (v.shape().to_vec(), vals)
    }

    fn t2(&self, name: &str, device: &Device) -> Tensor<2> {
        let (s, v) = self.raw(name);
        Tensor::<2>::from_data(TensorData::new(v, [s[0], s[1]]), device)
    }

    fn t3(&self, name: &str, device: &Device) -> Tensor<3> {
        let (s, v) = self.raw(name);
        Tensor::<3>::from_data(TensorData::new(v, [s[0], s[1], s[2]]), device)
    }

    fn steps(&self) -> Vec<usize> {
        self.raw("t").1.iter().map(|&v| v as usize).collect()
    }

    /// The twin's keep factors (1 keep, 0 drop) as a mask.
    fn mask(&self) -> CondMask {
        let drop = |name: &str| self.raw(name).1.iter().map(|&k| k == 0.0).collect();
        let (drop_seed, drop_style): (Vec<bool>, Vec<bool>) = (drop("keep_seed"), drop("keep_style"));
        CondMask { drop_audio: vec![false; drop_seed.len()], drop_seed, drop_style }
    }
}

fn max_diff(got: Tensor<3>, want: &[f32]) -> f32 {
    let got = got.into_data().try_into_vec::<f32>().unwrap();
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
}

/// The fixture's checkpoint folder `{kind}/`, loaded as `BodyDenoiser::load` loads any.
fn model(kind: &str, device: &Device) -> BodyDenoiser {
    BodyDenoiser::load(&dir().join(kind), device).unwrap_or_else(|e| panic!("{kind}: {e}"))
}

/// The Transformer-XL fixture through one engine: the forward without memory, the memory of the
/// previous segment, and the forward with it.
fn check_transformer_xl<N: BodyNetwork>(engine: &str, net: &N, io: &Io, device: &Device) {
    let mask = io.mask();
    assert_eq!(mask, CondMask { drop_seed: vec![true, false], drop_style: vec![false, true], drop_audio: vec![false, false] });
    let cond = BodyCond::new(io.t3("seed", device), io.t2("style", device), io.t3("audio", device)).with_mask(mask.clone());
    let x_t = io.t3("x_t", device);
    let t = io.steps();

    let d = max_diff(net.denoise(x_t.clone(), &t, &net.prepare(&cond)), &io.raw("x0").1);
    println!("{engine}, Transformer-XL forward, no memory: max |diff| = {d:.2e}");
    assert!(d <= TOL, "{engine}: forward without memory: {d}");

    // memory of the previous segment: its clean motion at t = 0, its seed and audio, same style
    // and masks
    let prev = BodyCond::new(io.t3("prev_seed", device), io.t2("style", device), io.t3("prev_audio", device)).with_mask(mask);
    let mem = net.memory(io.t3("prev_x0", device), &prev).expect("Transformer-XL has memory");
    assert_eq!(mem.layers.len(), 2);
    for (l, layer) in mem.layers.iter().enumerate() {
        let (shape, want) = io.raw(&format!("memory.{l}"));
        assert_eq!(layer.dims().to_vec(), shape, "memory {l} shape");
        let d = max_diff(layer.clone(), &want);
        println!("{engine}, Transformer-XL memory, layer {l}: max |diff| = {d:.2e}");
        assert!(d <= TOL, "{engine}: memory layer {l}: {d}");
    }

    let with_mem = cond.with_memory(Some(mem));
    let d = max_diff(net.denoise(x_t, &t, &net.prepare(&with_mem)), &io.raw("x0_with_memory").1);
    println!("{engine}, Transformer-XL forward with memory: max |diff| = {d:.2e}");
    assert!(d <= TOL, "{engine}: forward with memory: {d}");
}

fn check_rotary<N: BodyNetwork>(engine: &str, net: &N, io: &Io, device: &Device) {
    let cond = BodyCond::new(io.t3("seed", device), io.t2("style", device), io.t3("audio", device)).with_mask(io.mask());
    let d = max_diff(net.denoise(io.t3("x_t", device), &io.steps(), &net.prepare(&cond)), &io.raw("x0").1);
    println!("{engine}, rotary forward: max |diff| = {d:.2e}");
    assert!(d <= TOL, "{engine}: rotary forward: {d}");
}

/// burn's ops and the CPU engine that inference runs on the flex device.
#[test]
fn transformer_xl_matches_the_torch_twin() {
    let device = Device::flex();
    let m = model("transformer_xl", &device);
    assert_eq!((m.config.global_attention, m.config.mem_len, m.config.chunk_len), (GlobalAttention::TransformerXl, 8, 12));
    let io = Io::read("transformer_xl");
    check_transformer_xl("burn ops", &m, &io, &device);
    check_transformer_xl("CPU engine", &CpuDenoiser::new(&m).expect("f32 weights on flex"), &io, &device);
}

#[test]
fn rotary_matches_the_torch_twin() {
    let device = Device::flex();
    let m = model("rotary", &device);
    assert_eq!(m.config.global_attention, GlobalAttention::Rotary);
    let io = Io::read("rotary");
    check_rotary("burn ops", &m, &io, &device);
    check_rotary("CPU engine", &CpuDenoiser::new(&m).expect("f32 weights on flex"), &io, &device);
}

/// The same network on the autodiff device (training's path) gives the twin's outputs too (the
/// fixture's configs have dropout 0).
#[test]
fn training_device_path_matches_the_torch_twin() {
    let device = Device::flex().autodiff();
    let xl = model("transformer_xl", &device);
    assert_eq!(xl.config.dropout, 0.0);
    check_transformer_xl("autodiff", &xl, &Io::read("transformer_xl"), &device);
    let rotary = model("rotary", &device);
    assert_eq!(rotary.config.dropout, 0.0);
    check_rotary("autodiff", &rotary, &Io::read("rotary"), &device);
}
