use super::*;
use crate::attention::tests::{reference_xl_layer, with_random_norms};
use crate::attention::{CrossLocalAttention, GlobalLayer, LayerKind};
use crate::body::tests::{random_cond, test_config};
use crate::body::CondMask;
use burn::tensor::activation::softmax;
use burn::tensor::Distribution;

fn max_abs_diff<const D: usize>(a: &Tensor<D>, b: &Tensor<D>) -> f32 {
    (a.clone() - b.clone()).abs().max().into_scalar()
}

/// One XL layer on the host kernels (uncached, and prepared for the steps of a run) equals the
/// reference formulation, with and without memory, at batch 1 and 2, for rows shorter and
/// longer than the kernels' 16 lanes.
#[test]
fn host_xl_layer_matches_reference_formulation() {
    let plain = Device::flex();
    let n = Distribution::Normal(0.0, 1.0);
    let (c, heads, e) = (40usize, 5usize, 8usize);
    let layer = with_random_norms(GlobalLayer::new(LayerKind::TransformerXl, c, heads, e, 72, 0.0, &plain), &plain);
    let host = HostLayer::new(&layer).expect("host kernels on the plain flex device");
    for q_len in [13usize, 37] {
        for b in [1usize, 2] {
            for m_len in [0usize, 7] {
                let x = Tensor::<3>::random([b, q_len, c], n, &plain);
                let mem = (m_len > 0).then(|| Tensor::<3>::random([b, m_len, c], n, &plain));
                let rel = relative_encodings(q_len, m_len + q_len, c, &plain);
                let want = reference_xl_layer(&layer, x.clone(), mem.clone(), &rel);
                let at = format!("q={q_len} b={b} m={m_len}");
                let got = host.forward_uncached(&x, mem.as_ref(), &rel).expect("uncached");
                assert!(max_abs_diff(&want, &got) < 1e-5, "uncached {at}: {}", max_abs_diff(&want, &got));
                let cache = host.prepare(mem.as_ref(), &rel, b).expect("prepare");
                let prepared = host.forward(&x, &cache).expect("prepared");
                assert!(max_abs_diff(&want, &prepared) < 1e-5, "prepared {at}: {}", max_abs_diff(&want, &prepared));
            }
        }
    }
}

/// The rotary kind's layer (vanilla attention with biased projections) on the host kernels
/// equals burn's ops (plain and autodiff devices) and PyTorch's post-norm encoder layer written
/// out here.
#[test]
fn rotary_layer_host_path_matches_burn_ops() {
    let plain = Device::flex();
    let ad = Device::flex().autodiff();
    let n = Distribution::Normal(0.0, 1.0);
    let (c, heads, e) = (40usize, 5usize, 8usize);
    let layer = with_random_norms(GlobalLayer::new(LayerKind::Rotary, c, heads, e, 72, 0.0, &plain), &plain);
    let host = HostLayer::new(&layer).expect("host path on the plain flex device");
    for (b, q_len) in [(1usize, 13usize), (2, 37)] {
        let x = Tensor::<3>::random([b, q_len, c], n, &plain);
        let got = host.forward_vanilla(&x).expect("host vanilla forward");
        let got_layer = layer.forward(x.clone(), None, None);
        let q = split_heads(layer.q.forward(x.clone()), heads);
        let kv = layer.kv.forward(x.clone());
        let k = split_heads(kv.clone().slice_dim(2, 0..c), heads);
        let v = split_heads(kv.slice_dim(2, c..2 * c), heads);
        let w = softmax(q.matmul(k.swap_dims(2, 3)).mul_scalar(1.0 / (e as f64).sqrt()), 3);
        let h = layer.norm1.forward(x.clone() + layer.o.forward(merge_heads(w.matmul(v))));
        let want = layer.norm2.forward(h.clone() + layer.ff2.forward(burn::tensor::activation::gelu(layer.ff1.forward(h))));
        let got_ad = layer.clone().fork(&ad).forward(x.clone().to_device(&ad), None, None).to_device(&plain);
        for (name, t) in [("host", &got), ("layer.forward", &got_layer), ("autodiff", &got_ad)] {
            assert!(max_abs_diff(&want, t) < 1e-5, "{name} b={b} q={q_len}: {}", max_abs_diff(&want, t));
        }
    }
}

/// The cross-local attention's host kernel (visible keys only) equals the dense masked
/// product of burn's ops (plain and autodiff devices).
#[test]
fn cross_local_host_path_equals_dense_masked_product() {
    let plain = Device::flex();
    let ad = Device::flex().autodiff();
    let n = Distribution::Normal(0.0, 1.0);
    for (b, t, heads, e, window) in [(1usize, 13usize, 4usize, 8usize, 6usize), (2, 37, 2, 16, 3), (1, 5, 1, 4, 6)] {
        let att = CrossLocalAttention::new(heads, window, 0.0);
        let x = Tensor::<3>::random([b, t, heads * e], n, &plain);
        let (cos, sin) = rotary_tables(t, 0, e, &plain);
        let host = kernels::cross_local(&x, &cos, &sin, heads, window).expect("host path on the plain device");
        let dense = att.forward(x.clone().to_device(&ad)).to_device(&plain);
        assert!(max_abs_diff(&host, &dense) < 1e-5, "b={b} t={t} w={window}: {}", max_abs_diff(&host, &dense));
        assert!(max_abs_diff(&att.forward(x), &dense) < 1e-5);
    }
}

/// The CPU engine's forward, prepared forward and memory equal the network's burn ops (on the
/// plain and the autodiff device, dropout off), for both variants, with and without memory,
/// at batch 1 and 2.
#[test]
fn cpu_denoiser_equals_burn_ops() {
    let plain = Device::flex();
    let ad = Device::flex().autodiff();
    for kind in [GlobalAttention::TransformerXl, GlobalAttention::Rotary] {
        let cfg = test_config(kind).with_dropout(0.0);
        let model = cfg.init(&plain);
        let model_ad = model.clone().fork(&ad);
        let t = cfg.chunk_len;
        for b in [1usize, 2] {
            let cond = random_cond(&cfg, b, t, &plain);
            let x = Tensor::<3>::random([b, t, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &plain);
            let mem = model.memory(x.clone().flip([1]), &cond);
            // The last sample drops its audio (audio guidance's c3), the memory pass too.
            let no_audio = cond.clone().with_mask(CondMask { drop_audio: (0..b).map(|i| i + 1 == b).collect(), ..CondMask::keep_all(b) });
            let mem_no_audio = model.memory(x.clone().flip([1]), &no_audio);
            let steps = [3usize, 700];
            for c in [cond.clone(), cond.clone().with_memory(mem), no_audio.clone(), no_audio.with_memory(mem_no_audio)] {
                let want = model_ad.forward(x.clone().to_device(&ad), &steps[..b], &to_device(&c, &ad)).x0.to_device(&plain);
                let got = model.forward(x.clone(), &steps[..b], &c).x0;
                let prepared = model.forward(x.clone(), &steps[..b], &model.prepare(&c)).x0;
                assert!(max_abs_diff(&want, &got) < 1e-4, "{kind:?} b={b}: {}", max_abs_diff(&want, &got));
                assert!(max_abs_diff(&want, &prepared) < 1e-4, "{kind:?} b={b} prepared: {}", max_abs_diff(&want, &prepared));
            }
        }
    }
}

fn to_device(c: &BodyCond, device: &Device) -> BodyCond {
    let memory = c.memory.as_ref().map(|m| Memory { layers: m.layers.iter().map(|l| l.clone().to_device(device)).collect() });
    BodyCond::new(c.seed.clone().to_device(device), c.style.clone().to_device(device), c.audio.clone().to_device(device))
        .with_mask(c.mask.clone())
        .with_memory(memory)
}
