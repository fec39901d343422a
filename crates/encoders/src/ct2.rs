//! CTranslate2 `model.bin` (Whisper) reader.
//!
//! Written by hand because no Rust crate reads the format. Layout (ctranslate2's
//! `ModelSpec._serialize`, all little-endian): `u32` binary version, string spec name, `u32`
//! spec revision, `u32` variable count, then per variable: string name, `u8` rank, `u32 × rank`
//! dims, `u8` dtype id (0 f32, 1 i8, 2 i16, 3 i32, 4 f16, 5 bf16), `u32` byte count, the bytes;
//! then `u32` alias count and (alias, target) string pairs. A string is `u16` length (including
//! a trailing NUL) + UTF-8 bytes + NUL.
//!
//! The encoder's variables map to the Hugging Face names of [`crate::whisper::WhisperNet`]:
//! `encoder/conv{1,2}/*` → `conv{1,2}.*`, `position_encodings/encodings` →
//! `embed_positions.weight`, per layer `self_attention/layer_norm` → `self_attn_layer_norm`,
//! `self_attention/linear_0` (fused `[q; k; v]`) → `q_proj`/`k_proj`/`v_proj`
//! (the key bias is dropped: adding a constant to every key adds the same `q·b` to all of a
//! query's scores, which softmax cancels, and Hugging Face's `k_proj` has none),
//! `self_attention/linear_1` → `out_proj`, `ffn/layer_norm` → `final_layer_norm`,
//! `ffn/linear_{0,1}` → `fc{1,2}`, `layer_norm` → `layer_norm`; `gamma`/`beta` → `weight`/`bias`.
//! Quantized (int8/int16) weights are rejected with a clear error.

use std::collections::BTreeMap;
use std::path::Path;

use crate::weights::{Checkpoint, RawTensor};
use crate::whisper::WhisperConfig;
use crate::EncoderError;

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn err(&self, what: &str) -> EncoderError {
        EncoderError::Checkpoint {
            path: self.path.to_path_buf(),
            reason: format!("CTranslate2 model.bin: {what} at byte {}", self.pos),
            source: None,
        }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], EncoderError> {
        if self.pos + n > self.bytes.len() {
            return Err(self.err("unexpected end of file"));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, EncoderError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, EncoderError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, EncoderError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn string(&mut self) -> Result<String, EncoderError> {
        let n = self.u16()? as usize;
        if n == 0 {
            return Err(self.err("zero-length string"));
        }
        let b = self.take(n)?;
        let s = &b[..n - 1];
        String::from_utf8(s.to_vec()).map_err(|_| self.err("string is not UTF-8"))
    }
}

/// One raw CTranslate2 variable.
struct Var {
    dims: Vec<usize>,
    dtype: u8,
    data: Vec<u8>,
}

fn read_vars(path: &Path) -> Result<(String, BTreeMap<String, Var>), EncoderError> {
    let bytes = std::fs::read(path).map_err(|e| EncoderError::Checkpoint {
        path: path.to_path_buf(),
        reason: "cannot read".into(),
        source: Some(e.into()),
    })?;
    let mut r = Reader { bytes: &bytes, pos: 0, path };
    let version = r.u32()?;
    if !(3..=6).contains(&version) {
        return Err(r.err(&format!("unsupported binary version {version} (expected 3..=6)")));
    }
    let spec = r.string()?;
    let _revision = r.u32()?;
    let n = r.u32()? as usize;
    let mut vars = BTreeMap::new();
    for _ in 0..n {
        let name = r.string()?;
        let rank = r.u8()? as usize;
        let mut dims = Vec::with_capacity(rank);
        for _ in 0..rank {
            dims.push(r.u32()? as usize);
        }
        let dtype = r.u8()?;
        let nbytes = r.u32()? as usize;
        let data = r.take(nbytes)?.to_vec();
        vars.insert(name, Var { dims, dtype, data });
    }
    Ok((spec, vars))
}

fn to_f32(path: &Path, name: &str, v: &Var) -> Result<RawTensor, EncoderError> {
    let bad = |reason: String| EncoderError::Checkpoint { path: path.to_path_buf(), reason, source: None };
    let n: usize = v.dims.iter().product();
    let data: Vec<f32> = match v.dtype {
        0 => v.data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        4 => v.data.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        5 => v.data.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        1 | 2 => {
            return Err(bad(format!(
                "{name}: quantized weights (CTranslate2 dtype id {}) are not supported; convert with --quantization float32 or float16",
                v.dtype
            )))
        }
        d => return Err(bad(format!("{name}: unexpected dtype id {d} for a weight"))),
    };
    if data.len() != n {
        return Err(bad(format!("{name}: {} values for dims {:?}", data.len(), v.dims)));
    }
    Ok(RawTensor::new(v.dims.clone(), data))
}

/// Read the encoder of a CTranslate2 Whisper `model.bin`: its config (from the tensor shapes
/// and `encoder/num_heads`) and its tensors under Hugging Face names.
pub fn read_whisper(path: &Path) -> Result<(WhisperConfig, Checkpoint), EncoderError> {
    let (spec, vars) = read_vars(path)?;
    let bad = |reason: String| EncoderError::Checkpoint { path: path.to_path_buf(), reason, source: None };
    if spec != "WhisperSpec" {
        return Err(bad(format!("CTranslate2 model of type {spec:?}, expected WhisperSpec")));
    }
    let get = |name: &str| -> Result<RawTensor, EncoderError> {
        let v = vars.get(name).ok_or_else(|| bad(format!("missing variable {name}")))?;
        to_f32(path, name, v)
    };
    let heads = match vars.get("encoder/num_heads") {
        Some(v) if v.dtype == 2 && v.data.len() == 2 => i16::from_le_bytes([v.data[0], v.data[1]]) as usize,
        Some(v) if v.dtype == 3 && v.data.len() == 4 => i32::from_le_bytes([v.data[0], v.data[1], v.data[2], v.data[3]]) as usize,
        _ => return Err(bad("missing or malformed encoder/num_heads".into())),
    };
    let conv1 = get("encoder/conv1/weight")?;
    if conv1.shape.len() != 3 {
        return Err(bad(format!("encoder/conv1/weight has dims {:?}", conv1.shape)));
    }
    let (d, n_mels) = (conv1.shape[0], conv1.shape[1]);
    let mut layers = 0;
    while vars.contains_key(&format!("encoder/layer_{layers}/ffn/linear_0/weight")) {
        layers += 1;
    }
    let pos = get("encoder/position_encodings/encodings")?;
    let ffn = get("encoder/layer_0/ffn/linear_0/weight")?.shape[0];
    let config = WhisperConfig {
        d_model: d,
        encoder_layers: layers,
        encoder_attention_heads: heads,
        encoder_ffn_dim: ffn,
        num_mel_bins: n_mels,
        max_source_positions: pos.shape[0],
        activation_function: Some("gelu".into()),
    };
    let mut t = BTreeMap::new();
    t.insert("conv1.weight".to_string(), conv1);
    t.insert("conv1.bias".into(), get("encoder/conv1/bias")?);
    t.insert("conv2.weight".into(), get("encoder/conv2/weight")?);
    t.insert("conv2.bias".into(), get("encoder/conv2/bias")?);
    t.insert("embed_positions.weight".into(), pos);
    let ln = |t: &mut BTreeMap<String, RawTensor>, src: &str, dst: &str| -> Result<(), EncoderError> {
        t.insert(format!("{dst}.weight"), get(&format!("{src}/gamma"))?);
        t.insert(format!("{dst}.bias"), get(&format!("{src}/beta"))?);
        Ok(())
    };
    let lin = |t: &mut BTreeMap<String, RawTensor>, src: &str, dst: &str| -> Result<(), EncoderError> {
        t.insert(format!("{dst}.weight"), get(&format!("{src}/weight"))?);
        t.insert(format!("{dst}.bias"), get(&format!("{src}/bias"))?);
        Ok(())
    };
    ln(&mut t, "encoder/layer_norm", "layer_norm")?;
    for i in 0..layers {
        let (s, h) = (format!("encoder/layer_{i}"), format!("layers.{i}"));
        ln(&mut t, &format!("{s}/self_attention/layer_norm"), &format!("{h}.self_attn_layer_norm"))?;
        ln(&mut t, &format!("{s}/ffn/layer_norm"), &format!("{h}.final_layer_norm"))?;
        lin(&mut t, &format!("{s}/self_attention/linear_1"), &format!("{h}.self_attn.out_proj"))?;
        lin(&mut t, &format!("{s}/ffn/linear_0"), &format!("{h}.fc1"))?;
        lin(&mut t, &format!("{s}/ffn/linear_1"), &format!("{h}.fc2"))?;
        let w = get(&format!("{s}/self_attention/linear_0/weight"))?;
        let b = get(&format!("{s}/self_attention/linear_0/bias"))?;
        if w.shape != [3 * d, d] || b.shape != [3 * d] {
            return Err(bad(format!("{s}/self_attention/linear_0: dims {:?} (expected fused [3·{d}, {d}])", w.shape)));
        }
        for (j, name) in ["q_proj", "k_proj", "v_proj"].iter().enumerate() {
            let rows = w.data[j * d * d..(j + 1) * d * d].to_vec();
            t.insert(format!("{h}.self_attn.{name}.weight"), RawTensor::new(vec![d, d], rows));
            if *name != "k_proj" {
                let bias = b.data[j * d..(j + 1) * d].to_vec();
                t.insert(format!("{h}.self_attn.{name}.bias"), RawTensor::new(vec![d], bias));
            }
        }
    }
    Ok((config, Checkpoint { path: path.to_path_buf(), tensors: t }))
}
