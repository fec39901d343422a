//! `generate` of a short clip with the committed demo bundle on burn's wgpu backend against the
//! CPU: same audio, options and seed (the diffusion noise is drawn on the host), so the outputs
//! differ only by the devices' floating-point rounding, carried through the DDIM steps, the
//! VQ-VAE fusion and the denormalisation. On CI the wgpu device is Mesa's lavapipe.

use burn::prelude::Device;
use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_generate::{embedded, GenerateOptions, Sampler};
use unigesture_models::device::Adapter;

/// max |a − b| relative to max |b|.
fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-6);
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn generate_on_wgpu_matches_cpu() {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let wav = synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), 2.5, 4).audio;
    let opts = GenerateOptions { seed: 3, sampler: Sampler::ddim(8, 0.0), ..GenerateOptions::default() };
    let cpu_g = embedded::demo_generator_on(&Device::flex()).unwrap();
    let gpu_g = embedded::demo_generator_on(&gpu).unwrap();
    assert_eq!(gpu_g.device(), &gpu);
    let want = cpu_g.generate(&wav, &opts).unwrap();
    let got = gpu_g.generate(&wav, &opts).unwrap();
    assert_eq!((got.frames, got.n_chunks), (want.frames, want.n_chunks));
    assert_eq!(got.frames, 75);
    let body = rel_diff(&got.body_features, &want.body_features);
    let face = rel_diff(&got.face.weights, &want.face.weights);
    println!("generate 2.5 s, DDIM 8 steps, {} chunks: body relative {body:.3e}, face relative {face:.3e}", want.n_chunks);
    assert!(body <= 1e-3, "body features: relative difference {body:e}");
    assert!(face <= 1e-3, "face weights: relative difference {face:e}");
    // The same clip without fusion: the diffusion sampler's own output.
    let raw = GenerateOptions { fusion: false, ..opts };
    let (g, w) = (gpu_g.generate(&wav, &raw).unwrap(), cpu_g.generate(&wav, &raw).unwrap());
    let body = rel_diff(&g.body_features, &w.body_features);
    println!("without fusion: body relative {body:.3e}");
    assert!(body <= 1e-3, "unfused body features: relative difference {body:e}");
}
