//! The face generator fine-tuned end to end with a pretrained speech encoder in front (the
//! paper's setting: wav2vec 2.0, pretrained, fine-tuned; HuBERT and WavLM share the code).
//!
//! ```text
//! window waveform x [B, L]   L = round(T · 16000 / fps) samples (dataset docs)
//!  → (x − mean) / √(var + 1e-7) per window, when the checkpoint's preprocessor asks (`normalize`)
//!  → SpeechModel (conv feature extractor → projection → transformer), hidden state `layer`
//!    (default: last_hidden_state)                                  H [B, T₅₀, C], 50 fps
//!  → A · H with the fixed [T, T₅₀] matrix A of align-corners linear interpolation
//!    (A[i, ⌊pᵢ⌋] = 1 − wᵢ, A[i, ⌊pᵢ⌋+1] = wᵢ, pᵢ = i·(T₅₀−1)/(T−1): `align_to`'s mapping)
//!                                                                  F_a [B, T, C]
//!  → FaceGenerator (style one-hot, attention, TCN)                  F̂ [B, T, 51]
//! ```
//! Loss MSE against the normalised face targets, as without an encoder. All of it runs on the
//! autodiff device: the gradient flows through the interpolation into the transformer, the
//! projection and (unless frozen) the conv feature extractor.
//!
//! What is fine-tuned: every encoder parameter except, with `freeze_feature_encoder` (the
//! default, Hugging Face's `freeze_feature_encoder()` as FaceFormer uses it), the 7 conv layers
//! of the feature extractor and their norm, which keep the pretrained weights (their parameters
//! do not require gradients, so the backward pass stops at their output). With `layer = l`
//! below the last layer, layers past `l` are dropped from the network (they would receive no
//! gradient) and the saved encoder has `l` layers. No dropout, LayerDrop or SpecAugment
//! masking is applied inside the encoder (the burn network has none).
//!
//! Feature scaling: the generator's input is the encoder's hidden state as is, not normalised
//! by cache statistics (the encoder's outputs are LayerNormed already); a bundle records
//! identity statistics for the face features.
//!
//! Group norm (base checkpoints, `feat_extract_norm = "group"`: one group per channel over
//! time): in training each window is normalised with its own statistics, exactly what the
//! network does on a 4-s crop; in generation the chunked whole-take path
//! (`unigesture_encoders::SpeechFeatures`) uses the whole take's statistics (accumulated in
//! blocks) and normalises the waveform over the whole take. Windows are aligned to their own
//! `T` frames, a whole take to its own `T`: the two mappings differ by at most a third of an
//! encoder frame (7 ms) at the end of a window.

use burn::module::Module;
use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unigesture_data::Split;
use unigesture_encoders::wav2vec2::{normalize, SpeechModel};
use unigesture_encoders::{Family, SpeechEncoder};
use unigesture_models::face::{mse_loss, style_code, FaceGenerator};

use super::super::tensor3;
use super::FaceTrainConfig;
use crate::dataset::{CacheDataset, Stream, Window};
use crate::error::{Result, TrainError};
use crate::trainer::{Part, Task};

/// The `encoder` section of a face training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceEncoderConfig {
    /// `wav2vec2:DIR`, `hubert:DIR` or `wavlm:DIR` (a Hugging Face folder; `@LAYER` allowed):
    /// the pretrained starting point.
    pub spec: String,
    /// Hidden state fed to the generator (0 = encoder input); `None`: `last_hidden_state`.
    #[serde(default)]
    pub layer: Option<usize>,
    /// Keep the conv feature extractor at its pretrained weights.
    #[serde(default = "yes")]
    pub freeze_feature_encoder: bool,
}

fn yes() -> bool {
    true
}

impl FaceEncoderConfig {
    pub fn new(spec: impl Into<String>) -> Self {
        Self { spec: spec.into(), layer: None, freeze_feature_encoder: true }
    }
}

pub use unigesture_models::bundle::FaceEncoderInfo;

/// The pretrained encoder of `cfg`, ready to train: loaded on `device`, truncated to `layer`,
/// the feature extractor frozen if asked. Returns it with its (possibly truncated) config and
/// the effective layer.
pub fn load_pretrained(cfg: &FaceEncoderConfig, device: &Device) -> Result<(SpeechEncoder, Option<usize>)> {
    let src = format!("encoder {}", cfg.spec);
    let (kind, path, spec_layer) = unigesture_encoders::split_spec(&cfg.spec).map_err(|e| TrainError::config_check(&src, e))?;
    let family = Family::from_name(kind)
        .ok_or_else(|| TrainError::config(&src, format!("{kind} cannot be fine-tuned here (wav2vec2, hubert or wavlm)")))?;
    let layer = match (cfg.layer, spec_layer) {
        (Some(a), Some(b)) if a != b => {
            return Err(TrainError::config(&src, format!("layer {a} in the config but @{b} in the spec")));
        }
        (a, b) => a.or(b),
    };
    let mut enc = {
        // Networks are initialised (drawing random weights) before their weights are loaded.
        let _guard = crate::trainer::backend_rng_lock();
        SpeechEncoder::load(&path, family, device).map_err(|e| TrainError::config_check(&src, e))?
    };
    let n = enc.num_layers();
    if let Some(l) = layer {
        if l > n {
            return Err(TrainError::config(&src, format!("layer {l} does not exist (hidden states 0..={n})")));
        }
        if l < n {
            enc.model.encoder.layers.truncate(l);
            enc.config.num_hidden_layers = l;
        }
    }
    if cfg.freeze_feature_encoder {
        let m = enc.model;
        enc.model = SpeechModel { feature_extractor: m.feature_extractor.no_grad(), ..m };
    }
    Ok((enc, layer))
}

/// `[n_out, n_in]` row-major matrix of align-corners linear interpolation, the mapping of
/// `unigesture_features::align_to` (module docs): `A · X` equals `align_to(X, n_out)`.
pub fn align_matrix(n_in: usize, n_out: usize) -> Vec<f32> {
    let mut a = vec![0f32; n_out * n_in];
    if n_in == 0 {
        return a;
    }
    for (i, (i0, i1, w)) in unigesture_features::align_taps(n_in, n_out).enumerate() {
        a[i * n_in + i0] += 1.0 - w;
        a[i * n_in + i1] += w;
    }
    a
}

/// Encoder + face generator, trained together.
#[derive(Module, Debug)]
pub struct EncodedFace {
    pub encoder: SpeechModel,
    pub face: FaceGenerator,
}

impl EncodedFace {
    /// `wave [B, L]` (already normalised when the checkpoint asks), `align [T, T₅₀]`
    /// ([`align_matrix`]), `style [B, S]` → normalised blendshapes `[B, T, out]`.
    pub fn forward(&self, wave: Tensor<2>, layer: Option<usize>, align: Tensor<2>, style: Tensor<2>) -> Tensor<3> {
        let h = self.encoder.output(wave, layer, None); // [B, T50, C]
        let [b, t50, _] = h.dims();
        let [t, n_in] = align.dims();
        assert_eq!(n_in, t50, "alignment matrix reads {n_in} encoder frames, the encoder gave {t50}");
        let feats = align.unsqueeze_dim::<3>(0).expand([b, t, t50]).matmul(h);
        self.face.forward(feats, style)
    }
}

/// A batch: waveforms `[B, L]` (normalised per window if asked), targets, styles.
pub struct EncodedFaceBatch {
    pub n: usize,
    pub wave: Vec<f32>,
    pub face: Vec<f32>,
    pub style: Vec<usize>,
    /// Emotion class per window (read only by a generator with `n_emotions > 0`).
    pub emotion: Vec<usize>,
}

/// The fine-tuning task over cache windows.
pub struct EncodedFaceTask<'a> {
    pub ds: &'a CacheDataset,
    pub cfg: &'a FaceTrainConfig,
    pub train: Vec<Window>,
    pub valid: Vec<Window>,
    pub layer: Option<usize>,
    pub normalize: bool,
    /// Samples per window and encoder frames they give.
    pub samples: usize,
    pub enc_frames: usize,
    align: Vec<f32>,
}

impl<'a> EncodedFaceTask<'a> {
    pub fn new(ds: &'a CacheDataset, cfg: &'a FaceTrainConfig, enc: &SpeechEncoder, layer: Option<usize>) -> Result<Self> {
        let w = cfg.data.window;
        let samples = ds.wave_span(0, w).1;
        let enc_frames = enc.config.frames_for_samples(samples);
        if enc_frames == 0 {
            let (rf, _) = enc.config.receptive_field_and_hop();
            return Err(TrainError::config(
                "face training config",
                format!("data.window {w} frames = {samples} samples is shorter than the encoder's receptive field ({rf} samples)"),
            ));
        }
        Ok(Self {
            ds,
            cfg,
            train: ds.windows(Split::Train, w, cfg.data.stride),
            valid: ds.windows(Split::Val, w, w),
            layer,
            normalize: enc.normalize,
            samples,
            enc_frames,
            align: align_matrix(enc_frames, w),
        })
    }
}

impl Task for EncodedFaceTask<'_> {
    type Model = EncodedFace;
    type Batch = EncodedFaceBatch;

    fn len(&self, part: Part) -> usize {
        super::super::part_windows(part, &self.train, &self.valid).len()
    }

    fn batch(&self, part: Part, indices: &[usize]) -> EncodedFaceBatch {
        let ws = super::super::pick_windows(part, &self.train, &self.valid, indices);
        let t = self.cfg.data.window;
        let (mut wave, l) = self.ds.stack_wave(&ws, t);
        if self.normalize {
            for row in wave.chunks_exact_mut(l) {
                let n = normalize(row);
                row.copy_from_slice(&n);
            }
        }
        EncodedFaceBatch {
            n: ws.len(),
            wave,
            face: self.ds.stack(&ws, t, 0, Stream::Face),
            style: self.ds.styles(&ws),
            emotion: self.ds.emotions(&ws),
        }
    }

    fn loss(&self, model: &EncodedFace, b: &EncodedFaceBatch, device: &Device, _rng: &mut ChaCha8Rng) -> Tensor<1> {
        let t = self.cfg.data.window;
        let wave = Tensor::<2>::from_data(TensorData::new(b.wave.clone(), [b.n, self.samples]), device);
        let align = Tensor::<2>::from_data(TensorData::new(self.align.clone(), [t, self.enc_frames]), device);
        let y = tensor3(b.face.clone(), [b.n, t, self.ds.meta.dims.face], device);
        let m = &self.cfg.model;
        let s = style_code(&b.style, &b.emotion, m.n_styles, m.n_emotions, device)
            .expect("style ids come from the cache's table, emotions checked when the run starts");
        mse_loss(model.forward(wave, self.layer, align, s), y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::{ModuleVisitor, Param};
    use burn::optim::GradientsParams;
    use unigesture_features::{align_to, FeatureMatrix};
    use unigesture_models::face::{style_one_hot, FaceGeneratorConfig};

    pub(crate) fn fixture() -> String {
        format!("wav2vec2:{}/../encoders/tests/fixtures/wav2vec2_base", env!("CARGO_MANIFEST_DIR"))
    }

    /// (parameter path, has a gradient, gradient non-zero) for every float parameter.
    struct Grads<'a> {
        grads: &'a GradientsParams,
        path: Vec<String>,
        out: Vec<(String, bool, bool)>,
    }

    impl ModuleVisitor for Grads<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let g = self.grads.get::<D>(p.id);
            let nz = g.map(|g| g.abs().sum().into_scalar::<f32>() > 0.0).unwrap_or(false);
            self.out.push((self.path.join("."), self.grads.get::<D>(p.id).is_some(), nz));
        }
    }

    fn grads_of(freeze: bool) -> Vec<(String, bool, bool)> {
        let ad = Device::flex().autodiff();
        let mut cfg = FaceEncoderConfig::new(fixture());
        cfg.freeze_feature_encoder = freeze;
        let (enc, layer) = load_pretrained(&cfg, &ad).unwrap();
        let mut fc = FaceGeneratorConfig::tiny();
        fc.audio_dim = enc.config.hidden_size;
        // Initialising and the forward (dropout) draw from burn's process-global generator: held
        // from here on, so that a training run in a test beside this one stays deterministic.
        let _guard = crate::trainer::backend_rng_lock();
        let model = EncodedFace { encoder: enc.model, face: fc.init(&ad) };
        let (n, t) = (2, 30);
        let samples = 16_000;
        let t50 = enc.config.frames_for_samples(samples);
        let wave: Vec<f32> = (0..n * samples).map(|i| ((i as f32) * 0.013).sin() * 0.3 + ((i * 7919) % 97) as f32 * 1e-3).collect();
        let wave = Tensor::<2>::from_data(TensorData::new(wave, [n, samples]), &ad);
        let align = Tensor::<2>::from_data(TensorData::new(align_matrix(t50, t), [t, t50]), &ad);
        let style = style_one_hot(&[0, 3], fc.n_styles, &ad).unwrap();
        let y = model.forward(wave, layer, align, style);
        assert_eq!(y.dims(), [n, t, 51]);
        let grads = GradientsParams::from_grads(y.square().mean().backward(), &model);
        let mut v = Grads { grads: &grads, path: vec![], out: vec![] };
        model.visit(&mut v);
        v.out
    }

    #[test]
    fn unfrozen_encoder_parameters_get_gradients_frozen_ones_do_not() {
        let all = grads_of(true);
        let enc: Vec<_> = all.iter().filter(|p| p.0.starts_with("encoder.")).collect();
        assert!(enc.len() > 20, "{} encoder parameters", enc.len());
        let mut frozen = 0;
        for (path, has, nz) in &all {
            if path.starts_with("encoder.feature_extractor.") {
                frozen += 1;
                assert!(!has, "{path} is frozen but got a gradient");
            } else {
                assert!(*has && *nz, "{path} got no (or an all-zero) gradient");
            }
        }
        // 7 conv weights + the group norm's gamma and beta (no conv biases in this checkpoint)
        assert_eq!(frozen, 9);
        // without freezing, the conv stack trains too
        for (path, has, nz) in grads_of(false) {
            assert!(has && nz, "{path} got no gradient with freeze_feature_encoder = false");
        }
    }

    #[test]
    fn encoder_section_reads_from_toml_with_defaults_and_widths_come_from_the_encoder() {
        let mut c = FaceTrainConfig::tiny();
        c.model.audio_dim = 999; // neither the cache's 84 nor the encoder's 32: fitted later
        let text = format!("{}\n[encoder]\nspec = \"{}@1\"\n", toml::to_string(&c).unwrap(), fixture());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("face.toml");
        std::fs::write(&p, text).unwrap();
        let info = crate::run::DataInfo {
            audio_features: "mel".into(),
            fps: 30.0,
            dims: crate::cache::Dims { body: 453, face: 51, audio: 84 },
            styles: vec!["1_a".into(), "2_b".into(), "3_c".into(), "4_d".into()],
            face_names: vec![],
        };
        let r = FaceTrainConfig::resolve(&crate::config::ConfigSource::File(p), &info).unwrap();
        let e = r.encoder.clone().unwrap();
        assert!(e.freeze_feature_encoder && e.layer.is_none());
        assert_eq!(r.model.audio_dim, 999, "not fitted to the cache's features when an encoder is set");
        let (enc, layer) = load_pretrained(&e, &Device::flex()).unwrap();
        assert_eq!((layer, enc.num_layers(), enc.model.encoder.layers.len()), (Some(1), 1, 1), "truncated to the layer used");
        let mut bad = e.clone();
        bad.layer = Some(2);
        let msg = load_pretrained(&bad, &Device::flex()).unwrap_err().to_string();
        assert!(msg.contains("layer 2 in the config but @1 in the spec"), "{msg}");
        let mut bad = FaceEncoderConfig::new(fixture());
        bad.layer = Some(3);
        let msg = load_pretrained(&bad, &Device::flex()).unwrap_err().to_string();
        assert!(msg.contains("layer 3 does not exist"), "{msg}");
    }

    #[test]
    fn align_matrix_is_align_to() {
        for &(n_in, n_out) in &[(199usize, 120usize), (7, 7), (5, 13), (13, 5), (1, 4), (6, 1)] {
            let dim = 3;
            let x: Vec<f32> = (0..n_in * dim).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
            let want = align_to(&FeatureMatrix::new(50.0, n_in, dim, x.clone()), n_out, 30.0);
            let a = align_matrix(n_in, n_out);
            for i in 0..n_out {
                for d in 0..dim {
                    let y: f32 = (0..n_in).map(|j| a[i * n_in + j] * x[j * dim + d]).sum();
                    assert!((y - want.row(i)[d]).abs() < 1e-5, "{n_in}->{n_out} [{i},{d}] {y} vs {}", want.row(i)[d]);
                }
            }
        }
    }
}
