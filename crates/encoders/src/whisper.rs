//! The Whisper encoder and its log-mel front end.
//!
//! Front end (`WhisperFeatureExtractor`'s computation, written here because it is Whisper's own
//! and not the built-in mel of `unigesture-features`): the 16 kHz window is zero-padded to 30 s
//! (480 000 samples), reflect-padded by 200 samples each side, cut into 3001 frames of 400
//! samples every 160 with a periodic Hann window `w[n] = 0.5 − 0.5 cos(2πn/400)`, power
//! spectrum `|rfft|²` (201 bins), times 80 Slaney-normalised triangular mel filters on the
//! Slaney mel scale over 0–8 kHz (librosa's `filters.mel(16000, 400, 80)`), last frame dropped;
//! then `L = log10(max(M, 1e-10))`, `L = max(L, max(L) − 8)`, `(L + 4) / 4`.
//!
//! Encoder (`transformers`' `WhisperEncoder`): `GELU(conv1)` (k 3, pad 1), `GELU(conv2)` (k 3,
//! stride 2, pad 1) → 1500 frames (50 per second), plus the learned/sinusoidal position table,
//! then pre-LN layers `h = h + Attn(LN1(h)); h = h + FC2(GELU(FC1(LN2(h))))` (k_proj has no bias),
//! final LN. Hidden states as transformers 5 returns them: index 0 = after the position table,
//! `i` = output of layer `i` (no final LN), plus `last_hidden_state` = `LN(hidden_states[L])`.
//!
//! Loaded from a Hugging Face folder (`config.json` + `model.safetensors`/`pytorch_model.bin`,
//! a full `WhisperModel`/`WhisperForConditionalGeneration` or just the encoder) or from a
//! CTranslate2 `model.bin` ([`crate::ct2`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};
use realfft::{RealFftPlanner, RealToComplex};
use serde::Deserialize;

use crate::wav2vec2::{checkpoint_file, read_json};
use crate::weights::Checkpoint;
use crate::EncoderError;

pub const SAMPLE_RATE: u32 = 16_000;
pub const N_FFT: usize = 400;
pub const HOP: usize = 160;
/// Samples in one 30-s Whisper window.
pub const WINDOW_SAMPLES: usize = 480_000;
/// Mel frames in one window.
pub const MEL_FRAMES: usize = 3000;

/// Whisper's log-mel spectrogram (see the module docs), reusable across windows.
pub struct LogMel {
    n_mels: usize,
    /// Per mel band: first FFT bin and the non-zero filter weights from there.
    filters: Vec<(usize, Vec<f32>)>,
    window: Vec<f32>,
    fft: Arc<dyn RealToComplex<f32>>,
}

impl std::fmt::Debug for LogMel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LogMel({} bins)", self.n_mels)
    }
}

fn hz_to_mel_slaney(f: f64) -> f64 {
    let (f_sp, min_log_hz) = (200.0 / 3.0, 1000.0);
    let min_log_mel = min_log_hz / f_sp;
    let logstep = 6.4f64.ln() / 27.0;
    if f >= min_log_hz {
        min_log_mel + (f / min_log_hz).ln() / logstep
    } else {
        f / f_sp
    }
}

fn mel_to_hz_slaney(m: f64) -> f64 {
    let (f_sp, min_log_hz) = (200.0 / 3.0, 1000.0);
    let min_log_mel = min_log_hz / f_sp;
    let logstep = 6.4f64.ln() / 27.0;
    if m >= min_log_mel {
        min_log_hz * (logstep * (m - min_log_mel)).exp()
    } else {
        f_sp * m
    }
}

/// Slaney-normalised triangular mel filters `[n_mels][n_fft/2 + 1]` over 0..sr/2 (librosa).
pub fn mel_filters(sr: f64, n_fft: usize, n_mels: usize) -> Vec<Vec<f64>> {
    let n_bins = n_fft / 2 + 1;
    let fft_freqs: Vec<f64> = (0..n_bins).map(|i| i as f64 * sr / n_fft as f64).collect();
    let (lo, hi) = (hz_to_mel_slaney(0.0), hz_to_mel_slaney(sr / 2.0));
    let pts: Vec<f64> = (0..n_mels + 2).map(|i| mel_to_hz_slaney(lo + (hi - lo) * i as f64 / (n_mels + 1) as f64)).collect();
    (0..n_mels)
        .map(|m| {
            let enorm = 2.0 / (pts[m + 2] - pts[m]);
            fft_freqs
                .iter()
                .map(|&f| {
                    let down = (f - pts[m]) / (pts[m + 1] - pts[m]);
                    let up = (pts[m + 2] - f) / (pts[m + 2] - pts[m + 1]);
                    down.min(up).max(0.0) * enorm
                })
                .collect()
        })
        .collect()
}

impl LogMel {
    pub fn new(n_mels: usize) -> Self {
        let filters = mel_filters(SAMPLE_RATE as f64, N_FFT, n_mels)
            .into_iter()
            .map(|row| {
                let first = row.iter().position(|&v| v > 0.0).unwrap_or(0);
                let last = row.iter().rposition(|&v| v > 0.0).unwrap_or(0);
                (first, row[first..=last.max(first)].iter().map(|&v| v as f32).collect())
            })
            .collect();
        let window = (0..N_FFT).map(|n| (0.5 - 0.5 * (2.0 * std::f64::consts::PI * n as f64 / N_FFT as f64).cos()) as f32).collect();
        let fft = RealFftPlanner::<f32>::new().plan_fft_forward(N_FFT);
        Self { n_mels, filters, window, fft }
    }

    /// Log-mel `[n_mels, 3000]` (row-major) of one window of at most 30 s (zero-padded).
    pub fn compute(&self, samples: &[f32]) -> Vec<f32> {
        let n = samples.len().min(WINDOW_SAMPLES);
        let mut x = vec![0f32; WINDOW_SAMPLES];
        x[..n].copy_from_slice(&samples[..n]);
        let pad = N_FFT / 2;
        // reflect padding (numpy/torch "reflect": the edge sample is not repeated)
        let at = |i: isize| -> f32 {
            let len = WINDOW_SAMPLES as isize;
            let j = if i < 0 {
                -i
            } else if i >= len {
                2 * (len - 1) - i
            } else {
                i
            };
            x[j as usize]
        };
        let mut input = self.fft.make_input_vec();
        let mut spec = self.fft.make_output_vec();
        let mut scratch = self.fft.make_scratch_vec();
        let mut power = vec![0f32; N_FFT / 2 + 1];
        let mut out = vec![0f32; self.n_mels * MEL_FRAMES];
        for t in 0..MEL_FRAMES {
            let start = (t * HOP) as isize - pad as isize;
            for (k, (dst, w)) in input.iter_mut().zip(&self.window).enumerate() {
                *dst = at(start + k as isize) * w;
            }
            self.fft.process_with_scratch(&mut input, &mut spec, &mut scratch).expect("buffers sized by the planner");
            for (p, c) in power.iter_mut().zip(&spec) {
                *p = c.re * c.re + c.im * c.im;
            }
            for (m, (first, w)) in self.filters.iter().enumerate() {
                let e: f32 = w.iter().zip(&power[*first..]).map(|(a, b)| a * b).sum();
                out[m * MEL_FRAMES + t] = e.max(1e-10).log10();
            }
        }
        let max = out.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        for v in &mut out {
            *v = (v.max(max - 8.0) + 4.0) / 4.0;
        }
        out
    }
}

fn default_positions() -> usize {
    1500
}
fn default_mels() -> usize {
    80
}

/// The `config.json` keys of a Hugging Face Whisper model this encoder reads.
#[derive(Debug, Clone, Deserialize)]
pub struct WhisperConfig {
    pub d_model: usize,
    pub encoder_layers: usize,
    pub encoder_attention_heads: usize,
    pub encoder_ffn_dim: usize,
    #[serde(default = "default_mels")]
    pub num_mel_bins: usize,
    #[serde(default = "default_positions")]
    pub max_source_positions: usize,
    #[serde(default)]
    pub activation_function: Option<String>,
}

#[derive(Module, Debug)]
pub struct SelfAttention {
    pub q_proj: Linear,
    pub k_proj: Linear,
    pub v_proj: Linear,
    pub out_proj: Linear,
    #[module(skip)]
    pub heads: usize,
}

impl SelfAttention {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, c] = x.dims();
        let h = self.heads;
        let hd = c / h;
        let split = |y: Tensor<3>| y.reshape([b, t, h, hd]).swap_dims(1, 2);
        let q = split(self.q_proj.forward(x.clone())).mul_scalar((hd as f64).powf(-0.5));
        let k = split(self.k_proj.forward(x.clone()));
        let v = split(self.v_proj.forward(x));
        let p = softmax(q.matmul(k.swap_dims(2, 3)), 3);
        self.out_proj.forward(p.matmul(v).swap_dims(1, 2).reshape([b, t, c]))
    }
}

#[derive(Module, Debug)]
pub struct WhisperLayer {
    pub self_attn: SelfAttention,
    pub self_attn_layer_norm: LayerNorm,
    pub fc1: Linear,
    pub fc2: Linear,
    pub final_layer_norm: LayerNorm,
}

/// The encoder network; field names are the Hugging Face checkpoint's (under `model.encoder.`).
#[derive(Module, Debug)]
pub struct WhisperNet {
    pub conv1: Conv1d,
    pub conv2: Conv1d,
    pub embed_positions: Embedding,
    pub layers: Vec<WhisperLayer>,
    pub layer_norm: LayerNorm,
}

impl WhisperNet {
    pub fn init(cfg: &WhisperConfig, device: &Device) -> Self {
        let d = cfg.d_model;
        let ln = || LayerNormConfig::new(d).with_epsilon(1e-5).init(device);
        WhisperNet {
            conv1: Conv1dConfig::new(cfg.num_mel_bins, d, 3).with_padding(PaddingConfig1d::Explicit(1, 1)).init(device),
            conv2: Conv1dConfig::new(d, d, 3).with_stride(2).with_padding(PaddingConfig1d::Explicit(1, 1)).init(device),
            embed_positions: EmbeddingConfig::new(cfg.max_source_positions, d).init(device),
            layers: (0..cfg.encoder_layers)
                .map(|_| WhisperLayer {
                    self_attn: SelfAttention {
                        q_proj: LinearConfig::new(d, d).init(device),
                        k_proj: LinearConfig::new(d, d).with_bias(false).init(device),
                        v_proj: LinearConfig::new(d, d).init(device),
                        out_proj: LinearConfig::new(d, d).init(device),
                        heads: cfg.encoder_attention_heads,
                    },
                    self_attn_layer_norm: ln(),
                    fc1: LinearConfig::new(d, cfg.encoder_ffn_dim).init(device),
                    fc2: LinearConfig::new(cfg.encoder_ffn_dim, d).init(device),
                    final_layer_norm: ln(),
                })
                .collect(),
            layer_norm: ln(),
        }
    }

    /// Hidden states `0..=max_layer` of a log-mel batch `[B, n_mels, 3000]` and, when
    /// `max_layer` is the last layer, `last_hidden_state`.
    pub fn forward_hidden(&self, mel: Tensor<3>, max_layer: usize) -> (Vec<Tensor<3>>, Option<Tensor<3>>) {
        let x = gelu(self.conv1.forward(mel));
        let x = gelu(self.conv2.forward(x)).swap_dims(1, 2); // [B, T, C]
        let [_, t, _] = x.dims();
        let pos = self.embed_positions.weight.val().narrow(0, 0, t).unsqueeze_dim(0);
        let mut h = x + pos;
        let n_layers = self.layers.len();
        let max_layer = max_layer.min(n_layers);
        let mut out = Vec::with_capacity(max_layer + 1);
        for layer in self.layers.iter().take(max_layer) {
            out.push(h.clone());
            h = h.clone() + layer.self_attn.forward(layer.self_attn_layer_norm.forward(h));
            let f = layer.fc2.forward(gelu(layer.fc1.forward(layer.final_layer_norm.forward(h.clone()))));
            h = h + f;
        }
        let last = (max_layer == n_layers).then(|| self.layer_norm.forward(h.clone()));
        out.push(h);
        (out, last)
    }
}

/// A loaded Whisper encoder with its front end.
#[derive(Debug)]
pub struct WhisperEncoder {
    pub config: WhisperConfig,
    pub net: WhisperNet,
    pub mel: LogMel,
    pub device: Device,
    /// The file the weights came from.
    pub source: PathBuf,
}

impl WhisperEncoder {
    /// Load from a Hugging Face folder, a folder holding a CTranslate2 `model.bin`, or a
    /// CTranslate2 `.bin` file.
    pub fn load(path: &Path, device: &Device) -> Result<Self, EncoderError> {
        let (config, ck) = if path.is_file() {
            crate::ct2::read_whisper(path)?
        } else if path.is_dir() && path.join("model.bin").is_file() {
            crate::ct2::read_whisper(&path.join("model.bin"))?
        } else if path.is_dir() {
            let cfg_path = path.join("config.json");
            let config: WhisperConfig = read_json(&cfg_path)?;
            if let Some(a) = &config.activation_function {
                if a != "gelu" {
                    return Err(EncoderError::Config {
                        path: cfg_path,
                        reason: format!("activation_function {a:?} not supported (only \"gelu\")"),
                        source: None,
                    });
                }
            }
            let mut ck = Checkpoint::read(&checkpoint_file(path)?)?;
            ck.strip_prefix_before("encoder.conv1.weight", "Whisper")?;
            // keep only the encoder's tensors
            ck.tensors = std::mem::take(&mut ck.tensors)
                .into_iter()
                .filter_map(|(k, v)| k.strip_prefix("encoder.").map(|s| (s.to_string(), v)))
                .collect();
            (config, ck)
        } else {
            return Err(EncoderError::Config {
                path: path.to_path_buf(),
                reason: "not found (expected a Hugging Face Whisper folder or a CTranslate2 model.bin)".into(),
                source: None,
            });
        };
        if config.encoder_attention_heads == 0 || config.d_model % config.encoder_attention_heads != 0 {
            return Err(EncoderError::Config {
                path: path.to_path_buf(),
                reason: format!("d_model {} not divisible by {} heads", config.d_model, config.encoder_attention_heads),
                source: None,
            });
        }
        if config.max_source_positions * 2 != MEL_FRAMES {
            return Err(EncoderError::Config {
                path: path.to_path_buf(),
                reason: format!("max_source_positions {} (expected 1500: 30-s windows)", config.max_source_positions),
                source: None,
            });
        }
        let mut net = WhisperNet::init(&config, device);
        let source = ck.path.clone();
        ck.apply_to(&mut net)?;
        let mel = LogMel::new(config.num_mel_bins);
        Ok(Self { config, net, mel, device: device.clone(), source })
    }

    pub fn num_layers(&self) -> usize {
        self.config.encoder_layers
    }

    /// Log-mel of one ≤ 30-s window as a `[1, n_mels, 3000]` tensor.
    pub fn mel_tensor(&self, samples: &[f32]) -> Tensor<3> {
        let m = self.mel.compute(samples);
        Tensor::<3>::from_data(TensorData::new(m, [1, self.config.num_mel_bins, MEL_FRAMES]), &self.device)
    }

    /// Hidden states (all 1500 frames, `[1500, d]` each) of one ≤ 30-s window.
    pub fn hidden_states(&self, samples: &[f32], max_layer: usize) -> (Vec<Tensor<2>>, Option<Tensor<2>>) {
        let (hs, last) = self.net.forward_hidden(self.mel_tensor(samples), max_layer);
        (hs.into_iter().map(|h| h.squeeze_dim(0)).collect(), last.map(|h| h.squeeze_dim(0)))
    }

    /// One selected output `[1500, d]`: hidden state `layer`, or `last_hidden_state` for `None`.
    pub fn layer_output(&self, samples: &[f32], layer: Option<usize>) -> Tensor<2> {
        match layer {
            Some(l) => self.hidden_states(samples, l).0.pop().expect("at least one hidden state"),
            None => self.hidden_states(samples, self.num_layers()).1.expect("last layer requested"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slaney_mel_scale_round_trips_and_filters_are_triangles() {
        for f in [0.0, 300.0, 1000.0, 2500.0, 8000.0] {
            assert!((mel_to_hz_slaney(hz_to_mel_slaney(f)) - f).abs() < 1e-6);
        }
        assert!((hz_to_mel_slaney(1000.0) - 15.0).abs() < 1e-12);
        let fb = mel_filters(16000.0, 400, 80);
        assert_eq!(fb.len(), 80);
        assert!(fb.iter().all(|r| r.len() == 201 && r.iter().all(|&v| v >= 0.0)));
        // every band has support and its peak sits between its neighbours' peaks
        let peaks: Vec<usize> = fb.iter().map(|r| r.iter().enumerate().max_by(|a, b| a.1.partial_cmp(b.1).unwrap()).unwrap().0).collect();
        assert!(peaks.windows(2).all(|w| w[0] <= w[1]));
    }
}
