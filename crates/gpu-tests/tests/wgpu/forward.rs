//! Every network's forward pass on burn's wgpu backend against the CPU (flex) result, same
//! weights, same inputs: max |wgpu − cpu| ≤ 1e-3 · max |cpu| per output. On CI the wgpu device
//! is Mesa's lavapipe (Vulkan on the CPU), so this runs the real WGSL kernels; the CPU side is
//! burn's own ops on flex.

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unigesture_models::body::{BodyCond, BodyDenoiserConfig, CondMask, GlobalAttention};
use unigesture_models::device::Adapter;
use unigesture_models::face::{style_one_hot, FaceGeneratorConfig};
use unigesture_models::fgd::FgdConfig;
use unigesture_models::vqvae::VqVaeConfig;

const REL: f32 = 1e-3;

fn normal(shape: [usize; 3], rng: &mut ChaCha8Rng, device: &Device) -> Tensor<3> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0) * 1.7).collect();
    Tensor::<3>::from_data(TensorData::new(v, shape), device)
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// Relative max-norm difference of `got` against `want`, asserted ≤ REL; printed for the record.
fn close<const D: usize>(what: &str, got: Tensor<D>, want: Tensor<D>) {
    assert_eq!(got.dims(), want.dims(), "{what}: shapes");
    let (g, w) = (host(got), host(want));
    let scale = w.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-6);
    let diff = g.iter().zip(&w).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(g.iter().all(|x| x.is_finite()), "{what}: non-finite wgpu output");
    println!("{what}: max |wgpu - cpu| = {diff:.3e}, relative {:.3e}", diff / scale);
    assert!(diff <= REL * scale, "{what}: max |wgpu - cpu| = {diff:e} > {REL} x {scale:e}");
}

#[test]
fn face_generator_forward_matches_cpu() {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let cpu = Device::flex();
    let cfg = FaceGeneratorConfig { audio_dim: 16, n_styles: 3, ..FaceGeneratorConfig::tiny() };
    cpu.seed(1);
    let m = cfg.init(&cpu);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x = normal([2, 40, 16], &mut rng, &cpu);
    let s = style_one_hot(&[0, 2], 3, &cpu).unwrap();
    let want = m.forward(x.clone(), s.clone());
    let got = m.clone().to_device(&gpu).forward(x.clone().to_device(&gpu), s.clone().to_device(&gpu));
    close("face generator", got.to_device(&cpu), want);
    // The chunked form generation uses (windows with cross-faded overlaps).
    let want = m.forward_chunked(x.clone(), s.clone(), 16, 4);
    let got = m.to_device(&gpu).forward_chunked(x.to_device(&gpu), s.to_device(&gpu), 16, 4);
    close("face generator, chunked", got.to_device(&cpu), want);
}

#[test]
fn body_denoiser_forward_matches_cpu_for_both_attention_kinds() {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let cpu = Device::flex();
    for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
        let cfg = BodyDenoiserConfig::tiny().with_pose_dim(12).with_audio_dim(6).with_n_styles(3).with_global_attention(kind);
        cpu.seed(2);
        let m = cfg.init(&cpu);
        let mg = m.clone().to_device(&gpu);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (b, t) = (2, cfg.chunk_len);
        let seed = normal([b, cfg.n_seed, cfg.pose_dim], &mut rng, &cpu);
        let audio = normal([b, t, cfg.audio_dim], &mut rng, &cpu);
        let prev = normal([b, t, cfg.pose_dim], &mut rng, &cpu);
        let x = normal([b, t, cfg.pose_dim], &mut rng, &cpu);
        let style = style_one_hot(&[1, 2], 3, &cpu).unwrap();
        // One sample conditioned, one with the condition dropped (classifier-free guidance).
        let mask = CondMask::sample(b, 0.5, 0.5, &mut ChaCha8Rng::seed_from_u64(7));
        let cond = |d: &Device| {
            BodyCond::new(seed.clone().to_device(d), style.clone().to_device(d), audio.clone().to_device(d)).with_mask(mask.clone())
        };
        let (cc, cg) = (cond(&cpu), cond(&gpu));
        let (mem_c, mem_g) = (m.memory(prev.clone(), &cc), mg.memory(prev.to_device(&gpu), &cg));
        assert_eq!(mem_c.is_some(), kind == GlobalAttention::TransformerXl);
        if let (Some(a), Some(g)) = (&mem_c, &mem_g) {
            for (i, (a, g)) in a.layers.iter().zip(&g.layers).enumerate() {
                close(&format!("body {kind:?} memory layer {i}"), g.clone().to_device(&cpu), a.clone());
            }
        }
        let (cc, cg) = (cc.with_memory(mem_c), cg.with_memory(mem_g));
        let ts = [3, 870];
        let want = m.forward(x.clone(), &ts, &cc).x0;
        let got = mg.forward(x.to_device(&gpu), &ts, &cg).x0;
        close(&format!("body {kind:?} x0"), got.to_device(&cpu), want);
    }
}

#[test]
fn vqvae_forward_matches_cpu() {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let cpu = Device::flex();
    let cfg = VqVaeConfig::tiny();
    cpu.seed(3);
    let m = cfg.init(&cpu);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let f = normal([2, 16, cfg.face_dim], &mut rng, &cpu);
    let b = normal([2, 16, cfg.body_dim], &mut rng, &cpu);
    let want = m.forward(f.clone(), b.clone());
    let got = m.clone().to_device(&gpu).forward(f.clone().to_device(&gpu), b.clone().to_device(&gpu));
    if let (Some(cw), Some(cg)) = (&want.codes_face, &got.codes_face) {
        let codes = |c: &Tensor<2, Int>| c.clone().into_data().iter::<i64>().collect::<Vec<_>>();
        let (cw, cg) = (codes(cw), codes(cg));
        assert_eq!(cw, cg, "face codes differ");
    }
    close("vq-vae z_face", got.z_face.to_device(&cpu), want.z_face);
    close("vq-vae z_body", got.z_body.to_device(&cpu), want.z_body);
    close("vq-vae motion", got.motion.to_device(&cpu), want.motion);
    // Fusion on an odd length (generation's path).
    let want = m.fuse(f.clone().slice_dim(1, 0..11), b.clone().slice_dim(1, 0..11));
    let got = m.to_device(&gpu).fuse(f.slice_dim(1, 0..11).to_device(&gpu), b.slice_dim(1, 0..11).to_device(&gpu));
    close("vq-vae fuse", got.to_device(&cpu), want);
}

#[test]
fn fgd_autoencoder_forward_matches_cpu() {
    let Some(gpu) = crate::gpu(Adapter::Best) else { return };
    let cpu = Device::flex();
    let cfg = FgdConfig::tiny();
    cpu.seed(4);
    let m = cfg.init(&cpu);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let x = normal([3, m.window(), m.input_dim()], &mut rng, &cpu);
    let want = m.forward(x.clone());
    let got = m.to_device(&gpu).forward(x.to_device(&gpu));
    close("fgd latent", got.latent.to_device(&cpu), want.latent);
    close("fgd reconstruction", got.recon.to_device(&cpu), want.recon);
}
