//! unigesture-web: the inference path for the browser — the embedded demo bundle on burn's CPU
//! backend (`flex`) compiled to `wasm32-unknown-unknown` with SIMD128 (.cargo/config.toml), behind
//! a small wasm-bindgen API.
//!
//! `scripts/build_web.sh` writes the site (site/index.html + site/worker.js: decoding in the
//! page, generation in a Web Worker with per-chunk progress, the HTML viewer of the result in
//! an iframe with its audio, downloads). `tests/browser.rs` runs it in headless Chromium from a
//! loopback server (the BVH behind the page's download link equals native `generate` to the
//! file's precision); `benches/browser.rs` measures it beside the native library.
//!
//! - [`Animator::new`]: the demo bundle read from memory (`unigesture_io::memory`: no file
//!   system in a browser tab), the same `Bundle::load` as everywhere.
//! - [`Animator::animate`]: mono samples at any rate (the page decodes the file with the
//!   browser's own decoders) → the same `Generator::generate` as the native binary → the BVH
//!   text, the BEAT face JSON and the ARKit CSV, as the native files would hold them.
//! - `steps` 0 runs the bundle's own sampler ([`Animator::default_sampler`]: the demo bundle's
//!   distilled 2-step student, as `unigesture generate` without `--steps`); `steps` K ≥ 1 runs
//!   DDIM on K steps.

#![forbid(unsafe_code)]

use burn::prelude::Device;
use unigesture_audio::Waveform;
use unigesture_generate::{embedded, GenerateOptions, Generated, Generator, Sampler};
use wasm_bindgen::prelude::*;

/// The generator around the embedded demo bundle.
#[wasm_bindgen]
pub struct Animator {
    g: Generator,
}

/// What [`Animator::animate`] made: the files' contents.
#[wasm_bindgen(getter_with_clone)]
pub struct Animation {
    pub frames: usize,
    pub fps: f64,
    pub bvh: String,
    pub face_json: String,
    pub arkit_csv: String,
    /// The self-contained viewer page (the audio embedded), as `generate` writes `STEM.html`.
    pub viewer_html: String,
    /// glTF 2.0 binary.
    pub glb: Vec<u8>,
}

fn js(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// The files of `gen` (for `audio`), as `unigesture generate` writes them: BVH, face JSON,
/// ARKit CSV, viewer page, glb.
pub fn files(gen: &Generated, audio: &Waveform, title: &str) -> Result<[Vec<u8>; 5], String> {
    let template = unigesture_motion::beat_bvh();
    let bvh = gen.body.to_bvh(&template).map_err(|e| e.to_string())?.to_bvh_string();
    let face_json = unigesture_face::beat_json_string(&gen.face).map_err(|e| e.to_string())?;
    let skel = unigesture_motion::Skeleton::from_bvh(&template);
    let anim = unigesture_export::Animation {
        template: &template,
        body: &gen.body,
        face: Some(&gen.face),
        audio: Some(audio),
        meta: serde_json::Value::Null,
    };
    let head = anim.head_rotations(&skel).filter(|h| h.len() == gen.face.frames);
    let arkit_csv = unigesture_face::arkit_csv_string(&gen.face, head.as_deref()).map_err(|e| e.to_string())?;
    let clip = anim.to_clip(unigesture_export::OutputOptions::default().units_per_meter).map_err(|e| e.to_string())?;
    let html = unigesture_export::html_bytes(&clip, Some(audio), title).map_err(|e| e.to_string())?;
    let glb = unigesture_export::glb_bytes(&clip).map_err(|e| e.to_string())?;
    Ok([bvh.into_bytes(), face_json.into_bytes(), arkit_csv.into_bytes(), html, glb])
}

/// The sampler the page's `steps` asks for: 0 the bundle's own ([`Generator::default_sampler`]),
/// K ≥ 1 DDIM on K steps (η = 0). The browser bench runs its native side through it as well.
pub fn sampler_for_steps(g: &Generator, steps: usize) -> Sampler {
    if steps == 0 {
        g.default_sampler()
    } else {
        Sampler::ddim(steps, 0.0)
    }
}

#[wasm_bindgen]
impl Animator {
    /// Load the embedded demo bundle.
    #[wasm_bindgen(constructor)]
    pub fn new() -> Result<Animator, JsError> {
        let dev = Device::flex();
        let bundle = embedded::demo_bundle_in_memory(&dev).map_err(js)?;
        let mut g = Generator::new_on(bundle, &dev).map_err(js)?;
        g.label = "embedded demo bundle".into();
        Ok(Animator { g })
    }

    /// The sampler that `steps` 0 runs (the bundle's default, `unigesture generate`'s without
    /// `--steps`), by its `--sampler` name: `distilled` for the demo bundle.
    pub fn default_sampler(&self) -> String {
        unigesture_generate::sampler_name(&self.g.default_sampler())
    }

    /// The style table (speaker keys).
    pub fn styles(&self) -> Vec<String> {
        self.g.styles().to_vec()
    }

    /// Animate an audio file's bytes (WAV, FLAC, MP3, OGG/Vorbis: decoded by the same code as
    /// the native binary, so the result equals `unigesture generate` on that file). A format
    /// this decoder does not know fails with a message starting `unsupported:`; the page then
    /// decodes it with the browser's own decoders and calls [`Animator::animate`].
    pub fn animate_file(
        &self,
        bytes: Vec<u8>,
        name: &str,
        style: &str,
        seed: u64,
        steps: usize,
        progress: Option<js_sys::Function>,
    ) -> Result<Animation, JsError> {
        let d = match unigesture_audio::decode_bytes(bytes, name) {
            Ok(d) => d,
            Err(e @ (unigesture_audio::AudioError::Unsupported { .. } | unigesture_audio::AudioError::Empty { .. })) => {
                return Err(js(format!("unsupported: {e}")))
            }
            Err(e) => return Err(js(e)),
        };
        self.animate(d.waveform.samples, d.waveform.sample_rate, style, seed, steps, progress)
    }

    /// Animate `samples` (mono, `rate` Hz) with style `style` (an index, id or name), noise
    /// seed `seed` and `steps` DDIM steps (0: the bundle's own sampler, [`Self::default_sampler`]),
    /// at the bundle's own audio guidance ([`Generator::default_options`]).
    /// `progress(done, total)` (optional) is called with the body frames made so far after every
    /// diffusion chunk.
    pub fn animate(
        &self,
        samples: Vec<f32>,
        rate: u32,
        style: &str,
        seed: u64,
        steps: usize,
        progress: Option<js_sys::Function>,
    ) -> Result<Animation, JsError> {
        if rate == 0 {
            return Err(js("sample rate 0"));
        }
        let style = self.g.resolve_style(style).map_err(js)?;
        let opts = GenerateOptions { style, seed, sampler: sampler_for_steps(&self.g, steps), ..self.g.default_options() };
        let wav = Waveform::new(samples, rate);
        let total = unigesture_features::frames_for(wav.duration_s(), self.g.fps()) as u32;
        let gen = self
            .g
            .generate_streaming(&wav, &opts, |c| {
                if let Some(f) = &progress {
                    let _ = f.call2(&JsValue::NULL, &JsValue::from(c.end as u32), &JsValue::from(total));
                }
            })
            .map_err(js)?;
        let wav16 = unigesture_audio::resample(&wav, unigesture_generate::SPEECH_RATE).map_err(js)?;
        let [bvh, face_json, arkit_csv, html, glb] = files(&gen, &wav16, "unigesture").map_err(js)?;
        let text = |b: Vec<u8>| String::from_utf8(b).map_err(js);
        Ok(Animation {
            frames: gen.frames,
            fps: gen.fps,
            bvh: text(bvh)?,
            face_json: text(face_json)?,
            arkit_csv: text(arkit_csv)?,
            viewer_html: text(html)?,
            glb,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn speechy(seconds: f64, rate: u32) -> Vec<f32> {
        (0..(seconds * rate as f64) as usize)
            .map(|i| {
                let t = i as f32 / rate as f32;
                ((t * 4.0).sin() * 0.5 + 0.5).powi(3) * (std::f32::consts::TAU * (120.0 + 40.0 * (t * 1.7).sin()) * t).sin()
            })
            .collect()
    }

    #[test]
    fn the_in_memory_demo_bundle_animates_as_the_native_generator_does() {
        let a = Animator::new().map_err(|_| "animator").unwrap();
        let out = a.animate(speechy(2.0, 44_100), 44_100, "0", 3, 2, None).map_err(|_| "animate").unwrap();
        assert_eq!((out.frames, out.fps), (60, 30.0));
        // The native path: the bundle written to its cache folder and loaded from disk.
        let native = embedded::demo_generator().unwrap();
        let opts = GenerateOptions { seed: 3, sampler: Sampler::ddim(2, 0.0), ..native.default_options() };
        let gen = native.generate(&Waveform::new(speechy(2.0, 44_100), 44_100), &opts).unwrap();
        let wav16 = unigesture_audio::resample(&Waveform::new(speechy(2.0, 44_100), 44_100), 16_000).unwrap();
        let [bvh, face_json, csv, html, glb] = files(&gen, &wav16, "unigesture").unwrap();
        assert!(
            out.bvh.as_bytes() == bvh && out.face_json.as_bytes() == face_json && out.arkit_csv.as_bytes() == csv,
            "in-memory and on-disk bundles differ"
        );
        assert!(out.viewer_html.as_bytes() == html && out.glb == glb);
        assert!(out.viewer_html.contains("data:audio/wav;base64,") && out.glb.starts_with(b"glTF"));
        let (parsed, _) = unigesture_motion::Bvh::parse(&out.bvh, "web.bvh").unwrap();
        assert_eq!(parsed.frames, 60);
    }

    #[test]
    fn steps_zero_runs_the_bundles_own_sampler() {
        let a = Animator::new().map_err(|_| "animator").unwrap();
        let native = embedded::demo_generator().unwrap();
        assert!(native.has_distilled(), "the demo bundle has its student");
        assert_eq!(a.default_sampler(), "distilled");
        let audio = || Waveform::new(speechy(2.0, 16_000), 16_000);
        let out = a.animate(speechy(2.0, 16_000), 16_000, "0", 5, 0, None).map_err(|_| "animate").unwrap();
        let bvh_of = |sampler| {
            let opts = GenerateOptions { seed: 5, sampler, ..native.default_options() };
            let gen = native.generate(&audio(), &opts).unwrap();
            files(&gen, &audio(), "unigesture").unwrap()[0].clone()
        };
        assert!(out.bvh.as_bytes() == bvh_of(Sampler::Distilled), "steps 0 is not the student");
        assert!(out.bvh.as_bytes() != bvh_of(Sampler::ddim(2, 0.0)), "the student's motion equals DDIM-2's");
    }
}
