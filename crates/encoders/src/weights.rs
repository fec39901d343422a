//! Reading checkpoints into burn modules.
//!
//! A checkpoint is read into a [`Checkpoint`]: every tensor by its checkpoint name, converted to
//! f32 (checkpoints come as f32, f16 or bf16; the encoders compute in f32). The module structs of
//! this crate carry the checkpoint's own tensor names (`encoder.layers.0.attention.q_proj.weight`
//! is the field path `encoder.layers[0].attention.q_proj.weight`), so loading is burn-store's
//! `ModuleSnapshot::apply` with its `PyTorchToBurnAdapter` (which transposes `Linear` weights
//! and renames norm `weight`/`bias` to `gamma`/`beta`); no name table. Three things burn cannot
//! express are done here on the raw tensors before applying:
//! - a name prefix (`wav2vec2.`, `model.encoder.` ...) of task-head checkpoints is stripped;
//! - weight normalisation (`weight_g`/`weight_v`, or torch's newer
//!   `parametrizations.weight.original0/1`) is folded into the plain `weight` it stands for,
//!   `w = g · v / ‖v‖` with the norm over every axis where `g` has size 1;
//! - CTranslate2's Whisper `model.bin` (its own binary format and names) is read by
//!   [`crate::ct2`], which produces a `Checkpoint` with Hugging Face names.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::store::burn_pack::Tensor as PackTensor;
use burn::store::{ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
use burn::tensor::{Bytes, DType};

use crate::EncoderError;

/// One f32 tensor: shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl RawTensor {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Self { shape, data }
    }
}

/// All tensors of a checkpoint by name, plus the file they came from (for error messages).
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub path: PathBuf,
    pub tensors: BTreeMap<String, RawTensor>,
}

fn to_f32(path: &Path, name: &str, dtype: DType, bytes: &[u8]) -> Result<Vec<f32>, EncoderError> {
    let bad = |why: String| EncoderError::Checkpoint { path: path.to_path_buf(), reason: why, source: None };
    Ok(match dtype {
        DType::F32 => bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        DType::F64 => bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
        DType::F16 => bytes.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        DType::BF16 => bytes.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        other => return Err(bad(format!("tensor {name}: unsupported dtype {other:?} (expected a float type)"))),
    })
}

impl Checkpoint {
    /// Read `model.safetensors` or `pytorch_model.bin` (PyTorch pickle, via burn-store's reader).
    pub fn read(path: &Path) -> Result<Self, EncoderError> {
        if !path.is_file() {
            return Err(EncoderError::Checkpoint { path: path.to_path_buf(), reason: "file not found".into(), source: None });
        }
        let is_pickle = path.extension().is_some_and(|e| e == "bin" || e == "pt" || e == "pth");
        let tensors: BTreeMap<String, PackTensor> = if is_pickle {
            let mut store = PytorchStore::from_file(path);
            store.get_all_tensors().cloned().map_err(|e| EncoderError::Checkpoint {
                path: path.to_path_buf(),
                reason: "not a readable PyTorch checkpoint".into(),
                source: Some(e.into()),
            })?
        } else {
            let mut store = SafetensorsStore::from_file(path);
            store.get_all_tensors().cloned().map_err(|e| EncoderError::Checkpoint {
                path: path.to_path_buf(),
                reason: "not a readable safetensors file".into(),
                source: Some(e.into()),
            })?
        };
        let mut out = BTreeMap::new();
        for (name, t) in tensors {
            let dtype = t.dtype;
            let shape: Vec<usize> = t.shape.iter().copied().collect();
            let bytes = t.into_bytes().map_err(|e| EncoderError::Checkpoint {
                path: path.to_path_buf(),
                reason: format!("tensor {name}"),
                source: Some(e.into()),
            })?;
            // Non-float tensors (step counters, masks) are not parameters of these encoders.
            if !dtype.is_float() {
                continue;
            }
            let data = to_f32(path, &name, dtype, &bytes)?;
            if data.len() != shape.iter().product::<usize>() {
                return Err(EncoderError::Checkpoint {
                    path: path.to_path_buf(),
                    reason: format!("tensor {name}: {} values for shape {shape:?}", data.len()),
                    source: None,
                });
            }
            out.insert(name, RawTensor::new(shape, data));
        }
        Ok(Self { path: path.to_path_buf(), tensors: out })
    }

    /// Keep only the tensors under the prefix that precedes `marker` (e.g. marker
    /// `feature_extractor.conv_layers.0.conv.weight` finds prefix `wav2vec2.` in a CTC
    /// checkpoint) and strip that prefix. Errors when no tensor ends with `marker`.
    pub fn strip_prefix_before(&mut self, marker: &str, what: &str) -> Result<(), EncoderError> {
        let prefix = self
            .tensors
            .keys()
            .filter(|k| k.ends_with(marker))
            .min_by_key(|k| k.len())
            .map(|k| k[..k.len() - marker.len()].to_string())
            .ok_or_else(|| EncoderError::Checkpoint {
                path: self.path.clone(),
                reason: format!("no tensor named *{marker}: not a {what} checkpoint"),
                source: None,
            })?;
        if prefix.is_empty() {
            return Ok(());
        }
        let old = std::mem::take(&mut self.tensors);
        self.tensors = old.into_iter().filter_map(|(k, v)| k.strip_prefix(&prefix).map(|s| (s.to_string(), v))).collect();
        Ok(())
    }

    /// Fold weight normalisation into plain `weight` tensors (see the module docs).
    pub fn fold_weight_norm(&mut self) -> Result<(), EncoderError> {
        let pairs = [(".weight_g", ".weight_v"), (".parametrizations.weight.original0", ".parametrizations.weight.original1")];
        for (gs, vs) in pairs {
            let bases: Vec<String> = self.tensors.keys().filter_map(|k| k.strip_suffix(gs).map(str::to_string)).collect();
            for base in bases {
                let g = self.tensors.remove(&format!("{base}{gs}")).unwrap();
                let v = self.tensors.remove(&format!("{base}{vs}")).ok_or_else(|| EncoderError::Checkpoint {
                    path: self.path.clone(),
                    reason: format!("{base}{gs} has no matching {base}{vs}"),
                    source: None,
                })?;
                let w = weight_norm(&g, &v).map_err(|reason| EncoderError::Checkpoint {
                    path: self.path.clone(),
                    reason: format!("{base}: {reason}"),
                    source: None,
                })?;
                self.tensors.insert(format!("{base}.weight"), w);
            }
        }
        Ok(())
    }

    pub fn get(&self, name: &str) -> Option<&RawTensor> {
        self.tensors.get(name)
    }

    /// Apply every tensor to `module` (names = field paths). Every parameter of the module must
    /// be present with the right shape; checkpoint tensors the module has no use for (task
    /// heads, quantizers, `masked_spec_embed`) are ignored.
    /// Consumes the checkpoint so that the weights are moved, not copied (a large model's
    /// weights exist twice at most while loading).
    pub fn apply_to<M: ModuleSnapshot>(self, module: &mut M) -> Result<(), EncoderError> {
        let tensors: Vec<PackTensor> =
            self.tensors.into_iter().map(|(name, t)| PackTensor::new(name, DType::F32, t.shape, None, Bytes::from_elems(t.data))).collect();
        let result = module.apply(tensors, None, Some(Box::new(PyTorchToBurnAdapter)), true);
        if !result.errors.is_empty() || !result.missing.is_empty() {
            let mut reason = String::new();
            for (name, why) in result.missing.iter().take(8) {
                reason.push_str(&format!("missing tensor {name} ({why}); "));
            }
            for e in result.errors.iter().take(8) {
                reason.push_str(&format!("{e}; "));
            }
            return Err(EncoderError::Checkpoint { path: self.path.clone(), reason, source: None });
        }
        Ok(())
    }
}

/// `w = g · v / ‖v‖`, the norm taken over every axis where `g` has extent 1 (torch's
/// `weight_norm(dim=d)` keeps axis `d`).
fn weight_norm(g: &RawTensor, v: &RawTensor) -> Result<RawTensor, String> {
    if g.shape.len() != v.shape.len() {
        return Err(format!("weight_g shape {:?} vs weight_v shape {:?}", g.shape, v.shape));
    }
    let kept: Vec<bool> = g.shape.iter().zip(&v.shape).map(|(a, b)| *a == *b && *a != 1).collect();
    for (i, (&a, &b)) in g.shape.iter().zip(&v.shape).enumerate() {
        if a != 1 && a != b {
            return Err(format!("weight_g shape {:?} does not broadcast to {:?} (axis {i})", g.shape, v.shape));
        }
    }
    let rank = v.shape.len();
    let mut strides = vec![1usize; rank];
    for i in (0..rank.saturating_sub(1)).rev() {
        strides[i] = strides[i + 1] * v.shape[i + 1];
    }
    // index into g for a flat index of v
    let g_index = |flat: usize| {
        let mut gi = 0;
        let mut gstride = 1;
        for ax in (0..rank).rev() {
            let c = (flat / strides[ax]) % v.shape[ax];
            if kept[ax] {
                gi += c * gstride;
                gstride *= v.shape[ax];
            }
        }
        gi
    };
    let mut sq = vec![0f64; g.data.len()];
    for (i, x) in v.data.iter().enumerate() {
        sq[g_index(i)] += (*x as f64) * (*x as f64);
    }
    let w: Vec<f32> = v
        .data
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let gi = g_index(i);
            (g.data[gi] as f64 * *x as f64 / sq[gi].sqrt()) as f32
        })
        .collect();
    Ok(RawTensor::new(v.shape.clone(), w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_norm_over_leading_axes() {
        // v: [2, 1, 2] with g kept on the last axis (torch weight_norm(dim=2)).
        let v = RawTensor::new(vec![2, 1, 2], vec![3.0, 1.0, 4.0, 1.0]);
        let g = RawTensor::new(vec![1, 1, 2], vec![10.0, 2.0]);
        let w = weight_norm(&g, &v).unwrap();
        // column 0: (3, 4) / 5 * 10; column 1: (1, 1) / sqrt 2 * 2
        let s = 2f32.sqrt();
        let want = [6.0, 2.0 / s, 8.0, 2.0 / s];
        for (a, b) in w.data.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        let bad = RawTensor::new(vec![1, 1, 3], vec![1.0; 3]);
        assert!(weight_norm(&bad, &v).is_err());
    }

    #[test]
    fn task_head_prefix_is_stripped_and_old_weight_norm_names_fold() {
        let t = |n: usize| RawTensor::new(vec![n], vec![1.0; n]);
        let mut ck = Checkpoint { path: "x.safetensors".into(), tensors: BTreeMap::new() };
        ck.tensors.insert("wav2vec2.feature_extractor.conv_layers.0.conv.weight".into(), t(2));
        ck.tensors.insert("wav2vec2.encoder.pos_conv_embed.conv.weight_g".into(), RawTensor::new(vec![1, 1, 2], vec![2.0, 2.0]));
        ck.tensors.insert("wav2vec2.encoder.pos_conv_embed.conv.weight_v".into(), RawTensor::new(vec![1, 1, 2], vec![3.0, -4.0]));
        ck.tensors.insert("lm_head.weight".into(), t(3));
        ck.strip_prefix_before("feature_extractor.conv_layers.0.conv.weight", "wav2vec2").unwrap();
        ck.fold_weight_norm().unwrap();
        let keys: Vec<&str> = ck.tensors.keys().map(|k| k.as_str()).collect();
        assert_eq!(keys, ["encoder.pos_conv_embed.conv.weight", "feature_extractor.conv_layers.0.conv.weight"]);
        assert_eq!(ck.get("encoder.pos_conv_embed.conv.weight").unwrap().data, vec![2.0, -2.0]);
        let err = ck.strip_prefix_before("encoder.conv1.weight", "Whisper").unwrap_err();
        assert!(err.to_string().contains("not a Whisper checkpoint"), "{err}");
    }
}
