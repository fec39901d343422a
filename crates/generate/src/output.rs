//! Writing results: [`write_result`] (every file of `unigesture-export`, timings in the
//! metadata) and [`StreamWriter`] (the NDJSON frame stream of `--stream`).

use std::io::Write;
use std::path::{Path, PathBuf};
// web_time: std::time on native, the browser clock on wasm32 (where std::time::Instant panics).
use web_time::Instant;

use serde_json::{json, Value};
use unigesture_audio::Waveform;
use unigesture_export::{write_outputs, Animation, OutputOptions};

use crate::{sampler_name, GenerateError, Generated, StreamChunk};

/// Write `gen` as `out_dir/stem.*` (BVH on the BEAT skeleton, face JSON, ARKit CSV, .glb,
/// .npz, .html viewer with `audio`, optional preview, `stem_meta.json`). `out_fps`: resample the
/// body (pose interpolation) and face (the face crate's resampler) to this rate first.
/// `meta` (an object) is copied into the metadata next to a `generation` block with the
/// options, frame counts and [`crate::Timings`]; `timings.export_s` is the time of this call.
pub fn write_result(
    out_dir: &Path,
    stem: &str,
    gen: &Generated,
    audio: Option<&Waveform>,
    meta: Value,
    opts: &OutputOptions,
    out_fps: Option<f64>,
) -> Result<Vec<PathBuf>, GenerateError> {
    let t0 = Instant::now();
    let (body, face) = match out_fps {
        Some(f) if !(f > 0.0 && f.is_finite()) => return Err(GenerateError::Option(format!("--fps {f} must be a positive number"))),
        Some(f) if (f - gen.fps).abs() > 1e-9 => (gen.body.resample(f), gen.face.resample(f)),
        _ => (gen.body.clone(), gen.face.clone()),
    };
    let template = unigesture_motion::beat_bvh();
    if template.joints.len() != body.joints {
        return Err(GenerateError::Option(format!(
            "the bundle's body has {} joints; the BVH/glTF writers need the {}-joint BEAT skeleton",
            body.joints,
            template.joints.len()
        )));
    }
    let mut timings = gen.timings.clone();
    let generation = |timings: &crate::Timings| {
        json!({
            "options": gen.options,
            "sampler": sampler_name(&gen.options.sampler),
            "model_fps": gen.fps,
            "output_fps": body.fps,
            "frames": gen.frames,
            "output_frames": body.frames(),
            "chunks": gen.n_chunks,
            "timings": timings,
        })
    };
    let mut doc = match meta {
        Value::Object(m) => m,
        Value::Null => Default::default(),
        other => [("meta".to_string(), other)].into_iter().collect(),
    };
    doc.insert("generation".into(), generation(&timings));
    let anim = Animation { template: &template, body: &body, face: Some(&face), audio, meta: Value::Object(doc.clone()) };
    std::fs::create_dir_all(out_dir).map_err(|e| unigesture_io::IoError::new(out_dir, e))?;
    let written = write_outputs(out_dir, stem, &anim, opts)?;
    timings.export_s = t0.elapsed().as_secs_f64();
    // The export time is known only now: patch it into the metadata file written above.
    if let Some(p) = written.iter().find(|p| p.to_string_lossy().ends_with("_meta.json")) {
        let mut v: Value =
            serde_json::from_slice(&unigesture_io::read(p)?).map_err(|source| GenerateError::Metadata { path: p.clone(), source })?;
        v["generation"] = generation(&timings);
        unigesture_io::write_atomic(p, serde_json::to_string_pretty(&v).expect("json").as_bytes())?;
    }
    Ok(written)
}

/// `--stream` output: `stem_stream.ndjson`, one JSON object per line, flushed as each chunk
/// arrives so that another process can follow it (`tail -f`):
/// ```text
/// {"type":"header","fps":30,"body_dim":453,"face_names":[…],"body_layout":"root xyz + 6D per joint (BEAT order), denormalised"}
/// {"type":"chunk","chunk":0,"n_chunks":4,"start":0,"end":120,"elapsed_s":0.41,"body":[[…453…],…],"face":[[…51…],…]}
/// …
/// {"type":"end","frames":480,"first_chunk_s":0.41,"total_s":1.2}
/// ```
/// Streamed frames are B̂ / F̂ before VQ-VAE fusion (see the crate docs); the final files hold
/// the fused result. This file is deliberately not written atomically: being readable while it
/// grows is its purpose; the `end` line marks it complete.
pub struct StreamWriter {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    body_dim: usize,
    face_dim: usize,
}

impl StreamWriter {
    pub fn create(path: &Path, fps: f64, body_dim: usize, face_names: &[String]) -> Result<Self, GenerateError> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| unigesture_io::IoError::new(parent, e))?;
        }
        let f = std::fs::File::create(path).map_err(|e| unigesture_io::IoError::new(path, e))?;
        let mut w = Self { file: std::io::BufWriter::new(f), path: path.to_path_buf(), body_dim, face_dim: face_names.len() };
        w.line(&json!({"type": "header", "fps": fps, "body_dim": body_dim, "face_names": face_names,
            "body_layout": "root xyz + 6D per joint (BEAT order), denormalised"}))?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn line(&mut self, v: &Value) -> Result<(), GenerateError> {
        let io = |e| GenerateError::Io(unigesture_io::IoError::new(&self.path, e));
        serde_json::to_writer(&mut self.file, v).map_err(|e| io(e.into()))?;
        self.file.write_all(b"\n").map_err(io)?;
        self.file.flush().map_err(io)
    }

    /// Append one chunk's frames.
    pub fn chunk(&mut self, c: &StreamChunk) -> Result<(), GenerateError> {
        let rows = |v: &[f32], d: usize| -> Vec<Vec<f32>> { v.chunks(d.max(1)).map(|r| r.to_vec()).collect() };
        let v = json!({"type": "chunk", "chunk": c.chunk, "n_chunks": c.n_chunks, "start": c.start, "end": c.end,
            "elapsed_s": c.elapsed_s, "body": rows(&c.body, self.body_dim), "face": rows(&c.face, self.face_dim)});
        self.line(&v)
    }

    /// The closing line.
    pub fn finish(mut self, gen: &Generated) -> Result<PathBuf, GenerateError> {
        self.line(
            &json!({"type": "end", "frames": gen.frames, "first_chunk_s": gen.timings.first_chunk_s, "total_s": gen.timings.total_s}),
        )?;
        Ok(self.path)
    }
}
