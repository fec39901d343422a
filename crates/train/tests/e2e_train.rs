//! End to end on a small synthetic BEAT corpus: prepare, each trainer, resume, the bundle (with
//! and without a distilled body student).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::prelude::*;
use unigesture_data::synth::SynthConfig;
use unigesture_data::Split;
use unigesture_features::MelFeatures;
use unigesture_models::diffusion::Spacing;
use unigesture_train::bundle::{assemble, Bundle, BundleParts};
use unigesture_train::cache::CacheMeta;
use unigesture_train::config::ConfigSource;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::tasks::{body, distill, face, fgd, vqvae};
use unigesture_train::trainer::RunOptions;

mod common;

struct Corpus {
    _tmp: tempfile::TempDir,
    data: PathBuf,
    cache: PathBuf,
}

/// 2 speakers × 4 takes × 8 s, prepared once for all tests of this file.
fn corpus() -> &'static Corpus {
    static C: OnceLock<Corpus> = OnceLock::new();
    C.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let cache = common::prepared(tmp.path(), &SynthConfig { speakers: 2, takes: 4, seconds: 8.0, seed: 3 });
        Corpus { data: tmp.path().join("beat"), _tmp: tmp, cache }
    })
}

fn run_opts(dir: &Path) -> RunOptions {
    RunOptions::new(dir)
}

#[test]
fn e2e_prepare_writes_a_complete_resumable_cache() {
    let c = corpus();
    let meta = CacheMeta::read(&c.cache).unwrap();
    assert_eq!(meta.takes.len(), 8);
    assert_eq!(meta.styles, vec!["1_wayne".to_string(), "2_scott".to_string()]);
    assert_eq!((meta.dims.body, meta.dims.face, meta.dims.audio), (453, 51, 84));
    assert_eq!(meta.audio_features, "mel");
    for s in Split::ALL {
        assert!(meta.takes_of(s).count() >= 2, "split {s} has takes");
    }
    for t in &meta.takes {
        assert!((239..=240).contains(&t.frames), "{} has {} frames", t.id, t.frames);
        assert_eq!(meta.styles[t.style].split('_').next().unwrap(), t.speaker.to_string());
    }
    let stats = unigesture_train::cache::CacheStats::read(&c.cache).unwrap();
    let train_frames: usize = meta.takes_of(Split::Train).map(|t| t.frames).sum();
    assert_eq!(stats.body.count as usize, train_frames);

    // A second run reuses every take and gives the same meta and stats, whatever the thread count.
    let stats_bytes = std::fs::read(c.cache.join("stats/audio.json")).unwrap();
    let mut o = PrepareOptions::new(&c.data, &c.cache);
    o.jobs = 1;
    let r = prepare(&o, &MelFeatures::default()).unwrap();
    assert_eq!((r.written, r.reused), (0, 8));
    assert_eq!(r.meta, meta);
    assert_eq!(std::fs::read(c.cache.join("stats/audio.json")).unwrap(), stats_bytes);

    // A damaged take file is recomputed; a broken take in the corpus is skipped, not fatal.
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("beat");
    copy_dir(&c.data, &data);
    let cache = tmp.path().join("cache");
    let r = prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    assert_eq!((r.written, r.reused), (8, 0), "copied sources have new modification times");
    std::fs::write(cache.join(&meta.takes[0].file), b"truncated").unwrap();
    let bad = data.join("2/2_scott_0_9_9.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n").unwrap();
    let r = prepare(&PrepareOptions::new(&data, &cache), &MelFeatures::default()).unwrap();
    assert_eq!((r.written, r.reused), (1, 6), "the damaged file is recomputed");
    assert_eq!(r.meta.takes.len(), 7);
    assert_eq!(r.meta.skipped.len(), 1);
    assert!(r.meta.skipped[0].reason.contains("2_scott_0_9_9.bvh"), "{:?}", r.meta.skipped);

    // Another feature spec on the same cache is refused.
    let other = MelFeatures::new(unigesture_features::MelConfig { n_mels: 40, ..Default::default() }).unwrap();
    let e = prepare(&PrepareOptions::new(&data, &cache), &other).unwrap_err().to_string();
    assert!(e.contains("was prepared with audio features \"mel\""), "{e}");
}

/// A take file written by another cache version (its source fingerprint says so) is prepared
/// again, the others are reused: a cache whose features an older build computed differently
/// (version 2: group-norm speech-encoder statistics) is not read as current.
#[test]
fn e2e_prepare_redoes_takes_of_another_cache_version() {
    use unigesture_train::cache::CACHE_VERSION;
    let c = corpus();
    let meta = CacheMeta::read(&c.cache).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    copy_dir(&c.cache, &cache);
    let take = cache.join(&meta.takes[0].file);
    let bytes = std::fs::read(&take).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut md = header.metadata().clone().expect("take header");
    let source = md.get("source").expect("source fingerprint").clone();
    let current = format!("v{CACHE_VERSION};");
    assert!(source.starts_with(&current), "{source}");
    md.insert("source".into(), source.replacen(&current, "v2;", 1));
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    std::fs::write(&take, safetensors::serialize(st.tensors(), &Some(md)).unwrap()).unwrap();
    let r = prepare(&PrepareOptions::new(&c.data, &cache), &MelFeatures::default()).unwrap();
    assert_eq!((r.written, r.reused), (1, 7), "only the take of the other version is prepared again");
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &dst.join(e.file_name()));
        } else {
            std::fs::copy(&p, dst.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn e2e_face_training_loss_falls() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("face");
    // The generator at the models' test size: the tiny preset's wider one (125k parameters)
    // overfits this corpus' few takes (measured: valid 1.073 against the mean prediction's 0.960).
    let small_face = |cfg: &mut face::FaceTrainConfig| {
        cfg.use_small_generator();
        cfg.train.max_steps = Some(600);
    };
    let r = face::train_face(&c.cache, &ConfigSource::Tiny, small_face, &run_opts(&run)).unwrap();
    let (a, b) = (r.first_loss.unwrap(), r.last_loss.unwrap());
    eprintln!("face: loss {a:.4} -> {b:.4}, valid {:?}, {:.1} steps/s", r.last_valid_loss, r.steps_per_second());
    assert!(b < 0.7 * a, "face loss {a} -> {b}");
    // Better than the best audio-blind constant, the train mean (0 in normalised space).
    let ds = unigesture_train::dataset::CacheDataset::open(&c.cache).unwrap();
    let val: Vec<f32> = (0..ds.takes.len())
        .filter(|&i| ds.takes[i].split == Split::Val)
        .flat_map(|i| ds.rows(i, unigesture_train::dataset::Stream::Face, 0, ds.takes[i].frames()))
        .collect();
    let baseline = val.iter().map(|v| v * v).sum::<f32>() / val.len() as f32;
    let v = r.last_valid_loss.unwrap();
    eprintln!("face: valid {v:.4} vs mean-prediction {baseline:.4}");
    assert!(v < 0.9 * baseline, "valid loss {v} vs baseline {baseline}");
    for f in [
        "train.json",
        "data.json",
        "config.json",
        "model.safetensors",
        "losses.csv",
        "loss.png",
        "stats/face.json",
        "checkpoint/latest.json",
    ] {
        assert!(run.join(f).is_file(), "{f} in the run folder");
    }
    let (_, cfg) = unigesture_models::face::FaceGenerator::load(&run, &Device::flex()).unwrap();
    assert_eq!((cfg.audio_dim, cfg.n_styles, cfg.out_dim), (84, 2, 51));
}

#[test]
fn e2e_body_resume_repeats_the_uninterrupted_run() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let steps = |cfg: &mut body::BodyTrainConfig| {
        cfg.train.max_steps = Some(8);
        cfg.train.batch = 4;
        cfg.train.checkpoint_every = 100;
    };
    let _full = body::train_body(&c.cache, &ConfigSource::Tiny, steps, &run_opts(&tmp.path().join("a"))).unwrap();
    let mut o = run_opts(&tmp.path().join("b"));
    o.pause_at_step = Some(4);
    let half = body::train_body(&c.cache, &ConfigSource::Tiny, steps, &o).unwrap();
    assert!(half.interrupted && half.steps == 4);
    let mut o = run_opts(&tmp.path().join("b"));
    o.resume = true;
    let rest = body::train_body(&c.cache, &ConfigSource::Tiny, steps, &o).unwrap();
    assert_eq!((rest.steps, rest.steps_this_run), (8, 4));
    let a = std::fs::read_to_string(tmp.path().join("a/losses.csv")).unwrap();
    let b = std::fs::read_to_string(tmp.path().join("b/losses.csv")).unwrap();
    assert_eq!(a, b, "losses after resume equal the uninterrupted run's");
    // Resuming with another network is refused.
    let mut o = run_opts(&tmp.path().join("b"));
    o.resume = true;
    let e = body::train_body(&c.cache, &ConfigSource::Tiny, |cfg| cfg.model.n_layers = 1, &o).unwrap_err().to_string();
    assert!(e.contains("`model`"), "{e}");
}

#[test]
fn e2e_bundle_from_all_runs() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(3), &run_opts(&d("face"))).unwrap();
    body::train_body(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(3), &run_opts(&d("body"))).unwrap();
    let (vr, usage) = vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(12), &run_opts(&d("vq"))).unwrap();
    assert_eq!(vr.steps, 12);
    assert_eq!(usage.len(), 1, "one shared codebook");
    assert!(usage[0].used >= 1);
    assert!(d("vq/codebook.json").is_file());
    let fr = fgd::train_fgd(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(40), &run_opts(&d("fgd"))).unwrap();
    assert!(fr.last_loss.unwrap() < fr.first_loss.unwrap(), "FGD AE loss falls: {:?} -> {:?}", fr.first_loss, fr.last_loss);

    let dev = Device::flex();
    let parts = BundleParts { fgd: Some(d("fgd")), ..BundleParts::new(d("face"), d("body"), d("vq")) };
    let b = assemble(&parts, &d("bundle"), &dev).unwrap();
    assert_eq!(b.meta.styles.len(), 2);
    assert_eq!(b.style_index("scott"), Some(1));
    assert_eq!(b.style_index("1_wayne"), Some(0));
    assert_eq!(b.face_audio.spec, "mel");
    assert!(b.fgd.is_some());
    let again = Bundle::load(&d("bundle"), &dev).unwrap();
    assert_eq!(again.meta, b.meta);
    // The paper's fused face unless asked otherwise; then bundle.json records it.
    assert_eq!(b.meta.fused_face, None);
    let own_face = assemble(&BundleParts { fused_face: false, ..parts.clone() }, &d("bundle_f"), &dev).unwrap();
    assert_eq!(own_face.meta.fused_face, Some(false));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(d("bundle_f/bundle.json")).unwrap()).unwrap();
    assert_eq!(json["fused_face"], false);
    // A default audio guidance needs a body that learnt the audio-free prediction.
    let guided = BundleParts { audio_guidance: Some(0.5), ..parts.clone() };
    let e = assemble(&guided, &d("bad_ag"), &dev).unwrap_err().to_string();
    assert!(e.contains("audio_guidance 0.5") && e.contains("audio_mask_prob 0"), "{e}");
    body::train_body(
        &c.cache,
        &ConfigSource::Tiny,
        |cfg| {
            cfg.train.max_steps = Some(3);
            cfg.model.audio_mask_prob = Some(0.2);
        },
        &run_opts(&d("body_ag")),
    )
    .unwrap();
    let b = assemble(&BundleParts { body: d("body_ag"), ..guided }, &d("bundle_ag"), &dev).unwrap();
    assert_eq!((b.meta.audio_guidance, b.body_config.audio_drop()), (Some(0.5), 0.2));

    // Mismatches are named.
    let wrong = BundleParts { face: d("body"), ..parts.clone() };
    let e = assemble(&wrong, &d("bad"), &dev).unwrap_err().to_string();
    assert!(e.contains("is a `body` run, expected a `face` run"), "{e}");
    // A failed assembly leaves nothing behind, and an existing bundle whole.
    assert!(!d("bad").exists());
    let before = std::fs::read(d("bundle/bundle.json")).unwrap();
    // (it fails after the face and body are copied: a body run is not a student)
    assert!(assemble(&BundleParts { distilled: Some(d("body")), ..parts.clone() }, &d("bundle"), &dev).is_err());
    assert_eq!(std::fs::read(d("bundle/bundle.json")).unwrap(), before);
    Bundle::load(&d("bundle"), &dev).unwrap();
    // A face config whose style count disagrees with its weights.
    let cfg_path = d("bundle/face/config.json");
    let good_cfg = std::fs::read(&cfg_path).unwrap();
    let mut cfg: serde_json::Value = serde_json::from_slice(&good_cfg).unwrap();
    cfg["n_styles"] = 5.into();
    std::fs::write(&cfg_path, serde_json::to_string(&cfg).unwrap()).unwrap();
    let e = Bundle::load(&d("bundle"), &dev).unwrap_err().to_string();
    assert!(e.contains("bundle/face/model.safetensors") && e.contains("do not fit the config"), "{e}");
    // Restored, the bundle loads again; then only the VQ-VAE weights are missing.
    std::fs::write(&cfg_path, &good_cfg).unwrap();
    Bundle::load(&d("bundle"), &dev).unwrap();
    std::fs::remove_file(d("bundle/vqvae/model.safetensors")).unwrap();
    let Err(e) = Bundle::load(&d("bundle"), &dev).map(|_| ()) else { panic!("a bundle without vqvae/model.safetensors loaded") };
    let e = e.to_string();
    assert!(e.contains("bundle/vqvae/model.safetensors") && !e.contains("bundle/face"), "{e}");
}

#[test]
fn e2e_vqvae_resume_across_dead_code_restarts_repeats_the_uninterrupted_run() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    // Codes unused for 5 steps restart (the tiny preset waits 20): pausing at 8 of 14 puts
    // restarts on both sides of the pause.
    let steps = |cfg: &mut vqvae::VqTrainConfig| {
        cfg.model.restart_after = 5;
        cfg.train.max_steps = Some(14);
        cfg.train.batch = 4;
        cfg.train.checkpoint_every = 100;
    };
    let (_, full_usage) = vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, steps, &run_opts(&tmp.path().join("a"))).unwrap();
    let mut o = run_opts(&tmp.path().join("b"));
    o.pause_at_step = Some(8);
    let (half, _) = vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, steps, &o).unwrap();
    assert!(half.interrupted && half.steps == 8);
    let mut o = run_opts(&tmp.path().join("b"));
    o.resume = true;
    let (rest, rest_usage) = vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, steps, &o).unwrap();
    assert_eq!(rest.steps, 14);
    let a = std::fs::read_to_string(tmp.path().join("a/losses.csv")).unwrap();
    let b = std::fs::read_to_string(tmp.path().join("b/losses.csv")).unwrap();
    assert_eq!(a, b, "losses after resume equal the uninterrupted run's");
    assert_eq!(full_usage, rest_usage, "codebook monitor restored");
    let usage = |d: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join(d).join("codebook.json")).unwrap()).unwrap()
    };
    assert!(usage("a")["restarted_codes"].as_u64().unwrap() > 0, "the run restarts codes, so the test covers them");
    assert_eq!(usage("a"), usage("b"));
}

/// `train distill` writes a body-format run folder with `distill.json`; the bundle takes it as
/// `body_distilled/` (and loads as before without it); a student that is not the body's is
/// refused, naming its folder. A student of the audio-guided teacher sets the bundle's default.
#[test]
fn e2e_distill_run_and_the_bundle_with_and_without_its_student() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    face::train_face(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(2), &run_opts(&d("face"))).unwrap();
    body::train_body(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(2), &run_opts(&d("body"))).unwrap();
    vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, |cfg| cfg.train.max_steps = Some(2), &run_opts(&d("vq"))).unwrap();
    let few = |cfg: &mut distill::DistillTrainConfig| {
        cfg.train.max_steps = Some(3);
        cfg.train.batch = 4;
        cfg.teacher_steps = 4;
        cfg.student_spacing = Spacing::Trailing;
    };
    let r = distill::train_distill(&c.cache, &d("body"), &ConfigSource::Tiny, few, &run_opts(&d("student"))).unwrap();
    assert_eq!(r.steps, 3);
    for f in ["train.json", "data.json", "config.json", "model.safetensors", "stats/body.json", "stats/audio.json", "distill.json"] {
        assert!(d("student").join(f).is_file(), "{f} in the distilled run folder");
    }
    let info: distill::DistillInfo = serde_json::from_slice(&std::fs::read(d("student/distill.json")).unwrap()).unwrap();
    assert_eq!((info.student_steps, info.teacher_steps, info.teacher.as_path()), (2, 4, d("body").as_path()));
    assert_eq!(info.student_spacing, Spacing::Trailing);
    assert_eq!(info.audio_guidance, 0.0, "the plain teacher");
    // Distilling a run that is not a body run is refused.
    let e = distill::train_distill(&c.cache, &d("face"), &ConfigSource::Tiny, few, &run_opts(&d("bad"))).unwrap_err().to_string();
    assert!(e.contains("the teacher must be a `body` run"), "{e}");
    // The audio-guided teacher needs one trained with the audio dropped; its student records the
    // scale, and the bundle takes it as its default (another default is refused).
    let guided = |cfg: &mut distill::DistillTrainConfig| {
        few(cfg);
        cfg.teacher_audio_guidance = 0.5;
    };
    let e = distill::train_distill(&c.cache, &d("body"), &ConfigSource::Tiny, guided, &run_opts(&d("bad"))).unwrap_err().to_string();
    assert!(e.contains("teacher_audio_guidance 0.5") && e.contains("audio_mask_prob 0"), "{e}");
    let body_ag = |cfg: &mut body::BodyTrainConfig| {
        cfg.train.max_steps = Some(2);
        cfg.model.audio_mask_prob = Some(0.2);
    };
    body::train_body(&c.cache, &ConfigSource::Tiny, body_ag, &run_opts(&d("body_ag"))).unwrap();
    distill::train_distill(&c.cache, &d("body_ag"), &ConfigSource::Tiny, guided, &run_opts(&d("student_ag"))).unwrap();
    let info: distill::DistillInfo = serde_json::from_slice(&std::fs::read(d("student_ag/distill.json")).unwrap()).unwrap();
    assert_eq!(info.audio_guidance, 0.5);
    let dev = Device::flex();
    let parts_ag = BundleParts { distilled: Some(d("student_ag")), ..BundleParts::new(d("face"), d("body_ag"), d("vq")) };
    let b = assemble(&parts_ag, &d("bundle_ag"), &dev).unwrap();
    assert_eq!((b.meta.audio_guidance, b.body_distilled.as_ref().map(|s| s.info.audio_guidance)), (Some(0.5), Some(0.5)));
    let e = assemble(&BundleParts { audio_guidance: Some(1.0), ..parts_ag }, &d("bad_bundle_ag"), &dev).unwrap_err().to_string();
    assert!(e.contains("audio_guidance 1") && e.contains("carries audio guidance 0.5"), "{e}");

    let plain = BundleParts::new(d("face"), d("body"), d("vq"));
    let b = assemble(&plain, &d("bundle"), &dev).unwrap();
    assert!(b.body_distilled.is_none() && !d("bundle/body_distilled").exists());
    let with = BundleParts { distilled: Some(d("student")), ..plain.clone() };
    let b = assemble(&with, &d("bundle"), &dev).unwrap();
    let s = b.body_distilled.as_ref().expect("the student is loaded");
    assert_eq!((s.steps, s.info.student_spacing), (2, Spacing::Trailing));
    assert_eq!(s.model.config(), &b.body_config);
    // A distill.json from before the spacing was recorded: the students of then, evenly respaced.
    let ip = d("bundle/body_distilled/distill.json");
    let mut old: serde_json::Value = serde_json::from_slice(&std::fs::read(&ip).unwrap()).unwrap();
    old.as_object_mut().unwrap().remove("student_spacing");
    std::fs::write(&ip, serde_json::to_vec(&old).unwrap()).unwrap();
    let s = Bundle::load(&d("bundle"), &dev).unwrap().body_distilled.expect("the student is loaded");
    assert_eq!(s.info.student_spacing, Spacing::Linspace);
    // Its weights are the student's, not the body's.
    let w = |m: &unigesture_models::body::BodyDenoiser| m.out.weight.val().into_data().try_to_vec::<f32>().unwrap();
    assert_ne!(w(&s.model), w(&b.body));
    // Assembling again without it gives the plain bundle back.
    let b = assemble(&plain, &d("bundle"), &dev).unwrap();
    assert!(b.body_distilled.is_none() && !d("bundle/body_distilled").exists());
    // A body run is not a student.
    let wrong = BundleParts { distilled: Some(d("body")), ..plain.clone() };
    let e = assemble(&wrong, &d("bad_bundle"), &dev).unwrap_err().to_string();
    assert!(e.contains("is a `body` run, expected a `distill` run"), "{e}");

    // A student whose statistics or network differ from the body's is refused, naming its folder.
    assemble(&with, &d("bundle"), &dev).unwrap();
    let sp = d("bundle/body_distilled/body_stats.json");
    let good = std::fs::read(&sp).unwrap();
    let mut st: serde_json::Value = serde_json::from_slice(&good).unwrap();
    st["mean"][0] = (st["mean"][0].as_f64().unwrap() + 1.0).into();
    std::fs::write(&sp, serde_json::to_vec(&st).unwrap()).unwrap();
    let e = Bundle::load(&d("bundle"), &dev).unwrap_err().to_string();
    assert!(e.contains("bundle/body_distilled") && e.contains("motion statistics differ"), "{e}");
    std::fs::write(&sp, &good).unwrap();
    Bundle::load(&d("bundle"), &dev).unwrap();
    body::train_body(
        &c.cache,
        &ConfigSource::Tiny,
        |cfg| {
            cfg.train.max_steps = Some(1);
            cfg.model.n_layers = 1;
        },
        &run_opts(&d("other_body")),
    )
    .unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(d("other_body").join(f), d("bundle/body_distilled").join(f)).unwrap();
    }
    let e = Bundle::load(&d("bundle"), &dev).unwrap_err().to_string();
    assert!(e.contains("bundle/body_distilled") && e.contains("network config differs from body/'s"), "{e}");
}

/// The VQ-VAE's denoising option (`data.input_noise_*`) trains on noisy input: the first step's
/// loss (same seed, same weights) differs from the run without it, and stays finite.
#[test]
fn e2e_vqvae_input_noise_changes_the_training_input() {
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, noise: f32| {
        let adjust = |cfg: &mut vqvae::VqTrainConfig| {
            cfg.train.max_steps = Some(2);
            cfg.train.batch = 4;
            (cfg.data.input_noise_body, cfg.data.input_noise_face, cfg.data.input_noise_frames) = (noise, noise, 4);
        };
        vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, adjust, &run_opts(&tmp.path().join(name))).unwrap().0
    };
    let (clean, noisy) = (run("clean", 0.0), run("noisy", 0.5));
    let (a, b) = (clean.first_loss.unwrap(), noisy.first_loss.unwrap());
    assert!(a.is_finite() && b.is_finite() && a != b, "first-step loss {a} without noise, {b} with");
}

/// Rollout training (`data.rollouts`, tasks::vqvae): a rollout cache equal to the ground truth
/// with the rollouts as target and without the ground truth's windows is the plain run, window
/// for window (same losses); motion that differs from the ground truth changes the training
/// input; with the ground truth's windows too an epoch holds both.
#[test]
fn e2e_vqvae_rollouts_reach_the_training_input_and_target() {
    use unigesture_train::cache::write_derived;
    use unigesture_train::tasks::vqvae::{RolloutTarget, VqRollouts};
    let c = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let derive = |name: &str, shift: f32| {
        let out = tmp.path().join(name);
        write_derived(&c.cache, &out, &[Split::Train], serde_json::json!({ "shift": shift }), |_, a| {
            let mut body = a.body.clone();
            body.data.iter_mut().for_each(|v| *v += shift);
            Ok((body, a.face.clone()))
        })
        .unwrap();
        out
    };
    let (same, shifted) = (derive("same", 0.0), derive("shifted", 0.3));
    let run = |name: &str, r: Option<VqRollouts>| {
        let adjust = |cfg: &mut vqvae::VqTrainConfig| {
            cfg.train.max_steps = Some(2);
            cfg.train.batch = 4;
            cfg.data.rollouts = r.clone();
        };
        vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, adjust, &run_opts(&tmp.path().join(name))).unwrap().0
    };
    let ro = |cache: &Path, target, with_ground_truth| {
        Some(VqRollouts { cache: cache.to_path_buf(), body_target: target, face_target: RolloutTarget::Rollout, with_ground_truth })
    };
    let plain = run("plain", None);
    let alike = run("alike", ro(&same, RolloutTarget::Rollout, false));
    assert_eq!((alike.first_loss, alike.last_loss, alike.train_windows), (plain.first_loss, plain.last_loss, plain.train_windows));
    let moved = run("moved", ro(&shifted, RolloutTarget::GroundTruth, false));
    assert!(
        moved.first_loss.unwrap().is_finite() && moved.first_loss != plain.first_loss,
        "{:?} vs {:?}",
        moved.first_loss,
        plain.first_loss
    );
    // the target: the shifted rollout itself, not the ground truth
    let own = run("own", ro(&shifted, RolloutTarget::Rollout, false));
    assert!(own.first_loss.unwrap().is_finite() && own.first_loss != moved.first_loss, "{:?} vs {:?}", own.first_loss, moved.first_loss);
    let both = run("both", ro(&shifted, RolloutTarget::GroundTruth, true));
    assert_eq!(both.train_windows, 2 * plain.train_windows);
    // the derived cache records where it came from; a rollout cache of other statistics is refused by name
    let derived: serde_json::Value = serde_json::from_slice(&std::fs::read(shifted.join("derived.json")).unwrap()).unwrap();
    assert_eq!(derived["motion"]["shift"], 0.3f32 as f64);
    let stats = shifted.join("stats/body.json");
    let mut s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    s["mean"][0] = serde_json::json!(123.0);
    std::fs::write(&stats, serde_json::to_vec(&s).unwrap()).unwrap();
    let adjust = |cfg: &mut vqvae::VqTrainConfig| cfg.data.rollouts = ro(&shifted, RolloutTarget::Rollout, true);
    let e = vqvae::train_vqvae(&c.cache, &ConfigSource::Tiny, adjust, &run_opts(&tmp.path().join("bad"))).unwrap_err().to_string();
    assert!(e.contains("statistics") && e.contains("shifted"), "{e}");
}

#[test]
fn e2e_face_with_emotion_styles_predicts_an_emotion_it_was_told() {
    // 2 speakers × 8 takes × 8 s: per speaker train 0_9, happiness 0_66, anger 0_74, sadness
    // 0_82; val 0_57 (neutral) and 0_86 (sadness, the emotion of a train take); test 0_1, 0_73.
    // The synth's sadness raises the inner brows (0.3) and lowers the voice: from the audio alone
    // a new take's emotion is a guess; with the take's label in the style code it is known.
    let tmp = tempfile::tempdir().unwrap();
    let cache = common::prepared(tmp.path(), &SynthConfig { speakers: 2, takes: 8, seconds: 8.0, seed: 5 });
    let train = |emotions: bool, run: &str| {
        let adjust = |cfg: &mut face::FaceTrainConfig| {
            cfg.use_small_generator();
            cfg.train.max_steps = Some(1200);
            cfg.model.n_emotions = if emotions { unigesture_models::face::N_EMOTIONS } else { 0 };
        };
        face::train_face(&cache, &ConfigSource::Tiny, adjust, &run_opts(&tmp.path().join(run))).unwrap()
    };
    let (plain, emo) = (train(false, "plain"), train(true, "emo"));
    let (vp, ve) = (plain.last_valid_loss.unwrap(), emo.last_valid_loss.unwrap());
    eprintln!("face valid loss: speaker only {vp:.4}, with emotion styles {ve:.4}");
    // Measured 2026-12-24 (1200 steps each): 0.792 → 0.674 (0.85×); with corpus seeds 6 and 7
    // 0.85× and 0.89×. A generator that ignored the emotion part would score as the other.
    assert!(ve < 0.93 * vp, "valid loss with the emotion labels {ve:.4} not below 0.93× the speaker-only {vp:.4} (measured 0.85×)");
    let (_, cfg) = unigesture_models::face::FaceGenerator::load(&tmp.path().join("emo"), &Device::flex()).unwrap();
    assert_eq!((cfg.n_styles, cfg.n_emotions, cfg.style_width()), (2, 8, 10));
}
