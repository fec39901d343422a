//! Generation from the committed demo bundle (assets/demo/bundle, embedded in the crate):
//! every output written and readable, determinism, streaming order/continuity, style and
//! emotion resolution, shard splitting, other sample rates / channel counts, trimming.

use std::path::Path;
use std::sync::OnceLock;

use unigesture_audio::Waveform;
use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_export::{OutputOptions, PreviewKind};
use unigesture_generate::output::{write_result, StreamWriter};
use unigesture_generate::shard::Shard;
use unigesture_generate::{embedded, trim, Bundle, GenerateOptions, Generator, Sampler, Spacing};

fn generator() -> &'static Generator {
    static G: OnceLock<Generator> = OnceLock::new();
    G.get_or_init(|| {
        assert!(embedded::available(), "the demo bundle assets/demo/bundle must be committed");
        let dir = tempfile::tempdir().unwrap().keep();
        embedded::write_bundle_to(&dir).unwrap();
        Generator::new(Bundle::load(&dir, &burn::prelude::Device::flex()).unwrap()).unwrap()
    })
}

fn speech(seconds: f64, seed: u64) -> Waveform {
    synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), seconds, seed).audio
}

fn fast(seed: u64) -> GenerateOptions {
    GenerateOptions { seed, sampler: Sampler::ddim(5, 0.0), ..GenerateOptions::default() }
}

#[test]
fn writes_every_output_and_they_read_back() {
    let g = generator();
    let wav = speech(3.0, 1);
    let gen = g.generate(&wav, &fast(0)).unwrap();
    assert_eq!(gen.frames, 90);
    assert_eq!(gen.body.frames(), 90);
    assert_eq!(gen.face.frames, 90);
    assert!(gen.face.weights.iter().all(|w| (0.0..=1.0).contains(w)));
    let dir = tempfile::tempdir().unwrap();
    let opts = OutputOptions { preview: Some(PreviewKind::Png), ..OutputOptions::default() };
    let written = write_result(dir.path(), "talk", &gen, Some(&wav), serde_json::json!({"model": "demo"}), &opts, Some(60.0)).unwrap();
    for suffix in [".bvh", "_face.json", "_arkit.csv", ".glb", ".npz", ".html", "_preview.png", "_meta.json"] {
        let p = dir.path().join(format!("talk{suffix}"));
        assert!(written.contains(&p), "{suffix} not reported");
        assert!(std::fs::metadata(&p).unwrap().len() > 0, "{suffix} empty");
    }
    // --fps 60: the files are resampled (3 s → 180 frames)
    let (bvh, _) = unigesture_motion::Bvh::read(dir.path().join("talk.bvh")).unwrap();
    assert_eq!(bvh.joints.len(), 75);
    assert!((bvh.frames as i64 - 180).abs() <= 1, "{} frames", bvh.frames);
    let face = unigesture_face::read_beat_json(dir.path().join("talk_face.json")).unwrap();
    assert_eq!(face.width(), 51);
    let glb = std::fs::read(dir.path().join("talk.glb")).unwrap();
    assert_eq!(&glb[0..4], b"glTF");
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("talk_meta.json")).unwrap()).unwrap();
    assert_eq!(meta["model"], "demo");
    let t = &meta["generation"]["timings"];
    for k in ["features_s", "face_s", "body_s", "fusion_s", "export_s", "total_s"] {
        assert!(t[k].as_f64().unwrap() > 0.0, "{k} = {}", t[k]);
    }
    assert_eq!(meta["generation"]["sampler"], "ddim-5");
    assert_eq!(meta["generation"]["frames"], 90);
}

#[test]
fn same_seed_same_output_other_seed_differs() {
    let g = generator();
    let wav = speech(2.0, 2);
    let a = g.generate(&wav, &fast(7)).unwrap();
    let b = g.generate(&wav, &fast(7)).unwrap();
    let c = g.generate(&wav, &fast(8)).unwrap();
    assert_eq!(a.body_features, b.body_features);
    assert_eq!(a.face.weights, b.face.weights);
    assert_ne!(a.body_features, c.body_features);
    // the face generator is not stochastic: before fusion only the body and the sampled eyes
    // depend on the seed
    let mut o = fast(7);
    o.fusion = false;
    let d = g.generate(&wav, &o).unwrap();
    let mut o2 = fast(8);
    o2.fusion = false;
    let e = g.generate(&wav, &o2).unwrap();
    assert_ne!(d.body_features, e.body_features);
    let eye = |k: usize| d.face.names[k % d.face.width()].starts_with("eye");
    let moved: Vec<usize> = (0..d.face.weights.len()).filter(|&k| d.face.weights[k] != e.face.weights[k]).collect();
    assert!(!moved.is_empty() && moved.iter().all(|&k| eye(k)), "another seed moved {} weights, not all of the eyes", moved.len());
    let (d0, e0) = (
        g.generate(&wav, &GenerateOptions { eyes: false, ..o }).unwrap(),
        g.generate(&wav, &GenerateOptions { eyes: false, ..o2 }).unwrap(),
    );
    assert_eq!(d0.face.weights, e0.face.weights);
    assert!((0..d.face.weights.len()).all(|k| eye(k) || d.face.weights[k] == d0.face.weights[k]), "the eyes moved other channels");
    // fusion changes the result (the "- VQVAE" ablation is a different output)
    assert_ne!(a.body_features, d.body_features);
}

#[test]
fn streaming_chunks_are_ordered_contiguous_and_equal_the_result_without_fusion() {
    let g = generator();
    let wav = speech(4.0, 3);
    let mut o = fast(1);
    o.fusion = false;
    let mut chunks = Vec::new();
    let gen = g.generate_streaming(&wav, &o, |c| chunks.push(c.clone())).unwrap();
    let d = g.bundle().body_config.pose_dim;
    assert!(chunks.len() > 1, "4 s must take several chunks of the tiny model");
    assert_eq!(chunks.len(), gen.n_chunks);
    let mut next = 0;
    let mut body = Vec::new();
    let mut face = Vec::new();
    let mut last_t = 0.0;
    for (i, c) in chunks.iter().enumerate() {
        assert_eq!(c.chunk, i);
        assert_eq!(c.start, next, "chunk {i} starts at {} not {next}", c.start);
        assert!(c.end > c.start);
        assert_eq!(c.body.len(), (c.end - c.start) * d);
        assert_eq!(c.face.len(), (c.end - c.start) * 51);
        assert!(c.elapsed_s >= last_t);
        last_t = c.elapsed_s;
        next = c.end;
        body.extend_from_slice(&c.body);
        face.extend_from_slice(&c.face);
    }
    assert_eq!(next, gen.frames);
    assert_eq!(body, gen.body_features);
    assert_eq!(face, gen.face.weights);
    assert!(gen.timings.first_chunk_s <= gen.timings.total_s);

    // the NDJSON writer: header, one line per chunk, end
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s_stream.ndjson");
    let mut w = StreamWriter::create(&p, 30.0, d, &g.bundle().meta.face_names).unwrap();
    for c in &chunks {
        w.chunk(c).unwrap();
    }
    w.finish(&gen).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), chunks.len() + 2);
    assert_eq!(lines[0]["type"], "header");
    assert_eq!(lines[1]["body"].as_array().unwrap().len(), chunks[0].end - chunks[0].start);
    assert_eq!(lines.last().unwrap()["frames"], gen.frames);
}

#[test]
fn keep_unfused_gives_the_run_without_fusion_and_fuse_motion_is_its_fusion() {
    let g = generator();
    let wav = speech(3.0, 4);
    let mut o = fast(2);
    let plain = g.generate(&wav, &o).unwrap();
    assert!(plain.unfused.is_none(), "kept only when asked");
    o.keep_unfused = true;
    let kept = g.generate(&wav, &o).unwrap();
    assert_eq!(kept.body_features, plain.body_features, "keeping B̂, F̂ does not change the fused output");
    let (body, face) = kept.unfused.clone().expect("kept");
    o.keep_unfused = false;
    o.fusion = false;
    let without = g.generate(&wav, &o).unwrap();
    assert_eq!(body, without.body, "B̂ of the fused run = the run without fusion (same seed)");
    assert_eq!(face.weights, without.face.weights);
    assert_ne!(kept.face.weights, face.weights, "the fusion changes the face");
    // the face generator's face with the fused body (`fused_face` false)
    let own_face = g.generate(&wav, &GenerateOptions { fusion: true, fused_face: false, ..o }).unwrap();
    assert_eq!(own_face.body_features, plain.body_features, "the fusion's body");
    assert_eq!(own_face.face.weights, without.face.weights, "the face generator's face");

    // the fusion alone on given motion: same frames and channels, deterministic, not the
    // identity, and the face read by name (the channels in another order give the same result)
    let (fb, ff) = g.fuse_motion(&body, &face).unwrap();
    assert_eq!((fb.frames(), fb.joints, ff.frames, ff.weights.len()), (body.frames(), body.joints, face.frames, face.weights.len()));
    assert_eq!(ff.names, g.bundle().meta.face_names);
    let again = g.fuse_motion(&body, &face).unwrap();
    assert_eq!((again.0.to_features(), &again.1.weights), (fb.to_features(), &ff.weights), "deterministic");
    assert_ne!(ff.weights, face.weights, "the fusion changes the face");
    let mut names: Vec<&str> = face.names.iter().map(String::as_str).collect();
    names.reverse();
    let reversed = face.with_names(&names);
    assert_eq!(g.fuse_motion(&body, &reversed).unwrap().1.weights, ff.weights, "channels taken by name");
    let mut short = face.clone();
    short.frames -= 1;
    short.weights.truncate(short.frames * 51);
    let e = g.fuse_motion(&body, &short).unwrap_err().to_string();
    assert!(e.contains("fusion input") && e.contains("frames"), "{e}");
}

/// A bundle of random networks (tiny configs, mel features, 2 styles) whose face and body take
/// `face_emotions` / `body_emotions` emotion classes in their style codes.
fn random_generator(face_emotions: usize, body_emotions: usize) -> Generator {
    use unigesture_models::{body::BodyDenoiserConfig, face::FaceGeneratorConfig, vqvae::VqVaeConfig};
    let face = FaceGeneratorConfig { n_emotions: face_emotions, ..FaceGeneratorConfig::tiny() };
    let body = BodyDenoiserConfig::tiny().with_pose_dim(453).with_n_emotions(Some(body_emotions));
    let vq = VqVaeConfig::tiny();
    Generator::new(unigesture_generate::random_bundle("mel", face, body, vq, 2, 50).unwrap()).unwrap()
}

#[test]
fn emotions_by_name_and_index_only_for_a_bundle_with_emotion_styles() {
    let wav = speech(1.0, 4);
    let opts = |emotion: usize| GenerateOptions { emotion, fusion: false, ..fast(0) };
    // speaker-only networks (the paper's style code): any emotion is refused, never ignored
    let plain = random_generator(0, 0);
    assert!(!plain.has_emotions());
    let e = plain.resolve_emotion("happiness").unwrap_err().to_string();
    assert!(e.contains("no emotion-conditioned style table") && e.contains("--emotion-styles"), "{e}");
    let e = plain.generate(&wav, &opts(1)).unwrap_err().to_string();
    assert!(e.contains("without emotion styles"), "{e}");
    assert!(plain.generate(&wav, &opts(0)).is_ok());

    // a face with BEAT's 8 emotions after the speaker one-hot
    let g = random_generator(8, 0);
    assert!(g.has_emotions());
    for (i, name) in ["neutral", "happiness", "anger", "sadness", "contempt", "surprise", "fear", "disgust"].iter().enumerate() {
        assert_eq!(g.resolve_emotion(name).unwrap(), i);
        assert_eq!(g.resolve_emotion(&name.to_uppercase()).unwrap(), i);
        assert_eq!(g.resolve_emotion(&i.to_string()).unwrap(), i);
    }
    let e = g.resolve_emotion("joy").unwrap_err().to_string();
    assert!(e.contains("unknown emotion") && e.contains("1=happiness") && e.contains("7=disgust"), "{e}");
    assert!(g.resolve_emotion("8").is_err());
    let e = g.generate(&wav, &opts(8)).unwrap_err().to_string();
    assert!(e.contains("emotion 8 out of range"), "{e}");
    // the emotion reaches the face, which takes it, and not the body, which does not
    let (neutral, happy) = (g.generate(&wav, &opts(0)).unwrap(), g.generate(&wav, &opts(1)).unwrap());
    assert_ne!(neutral.face.weights, happy.face.weights, "the emotion changes the face");
    assert_eq!(neutral.body_features, happy.body_features, "the body takes no emotion: the same noise gives the same body");
    assert_eq!(g.generate(&wav, &opts(1)).unwrap().face.weights, happy.face.weights, "deterministic");
    // a body with emotions: the emotion reaches the diffusion (chunked sampling takes the wider code)
    let g = random_generator(0, 8);
    assert!(g.has_emotions());
    let (neutral, happy) = (g.generate(&wav, &opts(0)).unwrap(), g.generate(&wav, &opts(1)).unwrap());
    assert_ne!(neutral.body_features, happy.body_features, "the emotion changes the body");
    assert_eq!(neutral.face.weights, happy.face.weights, "the face takes no emotion");
}

#[test]
fn styles_by_index_id_name_and_errors() {
    let g = generator();
    let styles = g.styles().to_vec();
    assert!(styles.len() >= 2);
    for (i, key) in styles.iter().enumerate() {
        let (id, name) = key.split_once('_').unwrap();
        assert_eq!(g.resolve_style(key).unwrap(), i);
        assert_eq!(g.resolve_style(name).unwrap(), i);
        assert_eq!(g.resolve_style(&name.to_uppercase()).unwrap(), i);
        assert_eq!(g.resolve_style(id).unwrap(), i);
    }
    let e = g.resolve_style("nobody").unwrap_err().to_string();
    assert!(e.contains("unknown style") && e.contains(&styles[0]), "{e}");
    assert!(g.resolve_style("99").is_err());
    // styles change the output; an out-of-range index is an error
    let wav = speech(1.5, 4);
    let a = g.generate(&wav, &GenerateOptions { style: 0, ..fast(0) }).unwrap();
    let b = g.generate(&wav, &GenerateOptions { style: 1, ..fast(0) }).unwrap();
    assert_ne!(a.face.weights, b.face.weights);
    assert!(g.generate(&wav, &GenerateOptions { style: styles.len(), ..fast(0) }).is_err());
    assert!(g.generate(&wav, &GenerateOptions { sampler: Sampler::ddim(0, 0.0), ..fast(0) }).is_err());
    assert!(g.generate(&wav, &GenerateOptions { guidance: f64::NAN, ..fast(0) }).is_err());
}

#[test]
fn shard_split_is_disjoint_and_covers() {
    let items: Vec<usize> = (0..10).collect();
    let mut all = Vec::new();
    for i in 0..3 {
        let s: Shard = format!("{i}/3").parse().unwrap();
        let part = s.select(&items);
        assert!(part.len() == 3 || part.len() == 4);
        assert_eq!(part[0], i);
        assert!(part.windows(2).all(|w| w[1] - w[0] == 3));
        all.extend(part);
    }
    all.sort();
    assert_eq!(all, items);
    assert_eq!("0/1".parse::<Shard>().unwrap().select(&items), items);
    assert!("4/5".parse::<Shard>().unwrap().select(&[1, 2]).is_empty());
    for bad in ["3/3", "1/0", "a/2", "1", "-1/2", "1/2/3"] {
        let e = bad.parse::<Shard>().unwrap_err().to_string();
        assert!(e.contains("--shard"), "{bad}: {e}");
    }
}

fn write_wav(path: &Path, rate: u32, channels: u16, seconds: f64, src: &Waveform) {
    let spec = hound::WavSpec { channels, sample_rate: rate, bits_per_sample: 16, sample_format: hound::SampleFormat::Int };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    let n = (seconds * rate as f64) as usize;
    for i in 0..n {
        // nearest source sample (16 kHz) at this time; right channel attenuated
        let s = src.samples[((i as f64 * src.sample_rate as f64 / rate as f64) as usize).min(src.samples.len() - 1)];
        for ch in 0..channels {
            let v = if ch == 0 { s } else { 0.5 * s };
            w.write_sample((v.clamp(-1.0, 1.0) * 32767.0) as i16).unwrap();
        }
    }
    w.finalize().unwrap();
}

#[test]
fn stereo_24k_input_works() {
    let g = generator();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stereo24k.wav");
    write_wav(&p, 24_000, 2, 2.0, &speech(2.0, 5));
    let (wav, dec) = unigesture_audio::load_speech(&p).unwrap();
    assert_eq!(dec.channels, 2);
    assert_eq!(dec.waveform.sample_rate, 24_000);
    let gen = g.generate(&wav, &fast(0)).unwrap();
    assert_eq!(gen.frames, 60);
    // a 24 kHz waveform handed in directly is resampled by the generator
    let gen2 = g.generate(&dec.waveform, &fast(0)).unwrap();
    assert_eq!(gen2.frames, 60);
    assert!(gen2.body_features.iter().all(|v| v.is_finite()));
}

#[test]
fn trimming_start_end() {
    let g = generator();
    let wav = speech(4.0, 6);
    let t = trim(&wav, Some(1.0), Some(2.5)).unwrap();
    assert!((t.duration_s() - 1.5).abs() < 1e-6);
    assert_eq!(t.samples[..], wav.samples[16_000..40_000]);
    assert_eq!(g.generate(&t, &fast(0)).unwrap().frames, 45);
    let t = trim(&wav, Some(3.0), None).unwrap();
    assert!((t.duration_s() - 1.0).abs() < 1e-6);
    let t = trim(&wav, None, Some(10.0)).unwrap(); // end past the audio: to the end
    assert_eq!(t.samples.len(), wav.samples.len());
    assert!(trim(&wav, Some(2.0), Some(1.0)).unwrap_err().to_string().contains("after --start"));
    assert!(trim(&wav, Some(5.0), None).unwrap_err().to_string().contains("past the end"));
    assert!(trim(&wav, Some(-1.0), None).is_err());
    // too short for one frame
    let tiny = Waveform::new(vec![0.0; 100], 16_000);
    assert!(g.generate(&tiny, &fast(0)).unwrap_err().to_string().contains("shorter than one frame"));
}

#[test]
fn a_stage_failure_keeps_its_error_as_the_source() {
    let g = generator();
    let mut wav = speech(1.0, 0);
    wav.samples[100] = f32::NAN;
    let e = g.generate(&wav, &fast(0)).unwrap_err();
    assert!(matches!(e, unigesture_generate::GenerateError::Stage { stage: "audio features", .. }), "{e}");
    let source = std::error::Error::source(&e).expect("the stage's error is kept");
    assert!(source.downcast_ref::<unigesture_features::FeatureError>().is_some(), "{source:?}");
    assert!(e.to_string().starts_with("audio features: "), "{e}");
    assert!(e.to_string().contains("non-finite"), "{e}");
}

/// `Sampler::Distilled` runs the bundle's student with its own K deterministic DDIM steps: a
/// student with the body's weights gives exactly DDIM-K on the body, a student with other
/// weights another motion; a bundle without a student is an error naming the bundle.
#[test]
fn the_distilled_sampler_runs_the_student_and_needs_one() {
    use unigesture_models::bundle::{DistillInfo, DistilledPart};
    let base = generator().bundle().clone();
    let wav = speech(2.0, 4);
    let opts = |sampler| GenerateOptions { seed: 1, sampler, ..GenerateOptions::default() };
    let student_at = |model, student_spacing| DistilledPart {
        model,
        steps: 2,
        info: DistillInfo { student_steps: 2, student_spacing, teacher_steps: 50, teacher: "t".into(), audio_guidance: 0.0 },
    };
    let student = |model| student_at(model, Spacing::Linspace);

    let none = Generator::new(Bundle { body_distilled: None, ..base.clone() }).unwrap();
    assert!(!none.has_distilled());
    let e = none.generate(&wav, &opts(Sampler::Distilled)).unwrap_err().to_string();
    assert!(e.contains(&base.dir.display().to_string()) && e.contains("no distilled body student"), "{e}");

    let same = Generator::new(Bundle { body_distilled: Some(student(base.body.clone())), ..base.clone() }).unwrap();
    assert!(same.has_distilled());
    let d = same.generate(&wav, &opts(Sampler::Distilled)).unwrap();
    let ddim2 = same.generate(&wav, &opts(Sampler::ddim(2, 0.0))).unwrap();
    assert_eq!(d.body_features, ddim2.body_features);
    let ddim3 = same.generate(&wav, &opts(Sampler::ddim(3, 0.0))).unwrap();
    assert_ne!(d.body_features, ddim3.body_features);
    // A student trained on trailing steps samples on them (distill.json's `student_spacing`).
    let trailing =
        Generator::new(Bundle { body_distilled: Some(student_at(base.body.clone(), Spacing::Trailing)), ..base.clone() }).unwrap();
    let dt = trailing.generate(&wav, &opts(Sampler::Distilled)).unwrap();
    let ddim2t = same.generate(&wav, &opts(Sampler::Ddim { steps: 2, eta: 0.0, spacing: Spacing::Trailing })).unwrap();
    assert_eq!(dt.body_features, ddim2t.body_features);
    assert_ne!(dt.body_features, ddim2.body_features);

    // A student distilled from the audio-guided teacher carries that guidance: at its scale it
    // runs plain (DDIM-2 of its weights, no audio-free form needed: the body here is configured
    // as one that never dropped its audio, as the paper's), at any other scale it is refused,
    // naming the scale it has.
    let mut carrying = student(base.body.clone());
    carrying.info.audio_guidance = 0.5;
    let mut never_dropped = base.clone();
    never_dropped.body_config.audio_mask_prob = None;
    let guided = Generator::new(Bundle { body_distilled: Some(carrying), ..never_dropped }).unwrap();
    assert_eq!(guided.distilled_audio_guidance(), 0.5);
    let at = |audio_guidance| GenerateOptions { audio_guidance, ..opts(Sampler::Distilled) };
    assert_eq!(guided.generate(&wav, &at(0.5)).unwrap().body_features, ddim2.body_features);
    for other in [0.0, 1.0] {
        let e = guided.generate(&wav, &at(other)).unwrap_err().to_string();
        assert!(e.contains(&format!("--audio-guidance {other}")) && e.contains("trained on audio guidance 0.5"), "{e}");
    }
    // The teacher itself cannot be guided: that body never saw its audio dropped.
    let e = guided.generate(&wav, &GenerateOptions { audio_guidance: 0.5, ..opts(Sampler::ddim(2, 0.0)) }).unwrap_err().to_string();
    assert!(e.contains("--audio-guidance 0.5") && e.contains("trained without dropping the audio"), "{e}");

    let other = base.body_config.init(&burn::prelude::Device::flex());
    let g = Generator::new(Bundle { body_distilled: Some(student(other)), ..base }).unwrap();
    let o = g.generate(&wav, &opts(Sampler::Distilled)).unwrap();
    assert_ne!(o.body_features, ddim2.body_features);
    assert_eq!(unigesture_generate::sampler_name(&Sampler::Distilled), "distilled");
    assert_eq!(unigesture_generate::sampler_name(&Sampler::Ddim { steps: 2, eta: 0.0, spacing: Spacing::Trailing }), "ddim-2-trailing");
}

#[test]
fn mutated_bundle_files_never_panic_and_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bundle");
    embedded::write_bundle_to(&dir).unwrap();
    let n = unigesture_testkit::fuzz::cases(24);
    for (k, part) in
        ["bundle.json", "face/config.json", "body/config.json", "vqvae/config.json", "stats/face.json", "body/model.safetensors"]
            .into_iter()
            .enumerate()
    {
        let path = dir.join(part);
        let valid = std::fs::read(&path).unwrap();
        let (ok, bad) = unigesture_testkit::fuzz::never_panics(&valid, 10 + k as u64, n, |bytes| {
            std::fs::write(&path, bytes).unwrap();
            match Bundle::load(&dir, &burn::prelude::Device::flex()) {
                Ok(_) => true,
                Err(e) => {
                    let msg = e.to_string();
                    assert!(msg.contains(part) || msg.contains(dir.to_str().unwrap()), "{part}: {msg}");
                    false
                }
            }
        });
        std::fs::write(&path, &valid).unwrap();
        eprintln!("{part}: {n} mutated files, {ok} loaded, {bad} refused");
        assert!(bad > 0, "{part}: every mutation loaded");
    }
    Bundle::load(&dir, &burn::prelude::Device::flex()).unwrap();
    // a width of billions is refused before anything is allocated, naming the field
    let cfg = dir.join("body/config.json");
    let good = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, good.replace("\"ff_dim\": 64", "\"ff_dim\": 4000000000")).unwrap();
    let e = Bundle::load(&dir, &burn::prelude::Device::flex()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("body/config.json") && e.contains("ff_dim 4000000000"), "{e}");
}
