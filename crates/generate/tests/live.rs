//! Live generation with the demo bundle: frames arrive in order, within their look-ahead of the
//! audio, independent of how the audio is cut, and with the offline chunk length the body equals
//! the offline sampler on the same (streamed) features.

use burn::prelude::*;
use burn::tensor::TensorData;
use unigesture_features::FeatureStream;
use unigesture_generate::live::{LiveFrames, LiveOptions};
use unigesture_generate::long::{sample_long, LongSampleOptions};
use unigesture_generate::{embedded, GenerateOptions, Generator, Sampler};
use unigesture_models::face::style_one_hot;

fn generator() -> Generator {
    embedded::demo_generator().expect("demo bundle")
}

/// A speech-like test signal: voiced glides with syllable-rate envelope and pauses.
fn speechy(seconds: f64) -> Vec<f32> {
    let n = (seconds * 16_000.0) as usize;
    (0..n)
        .map(|i| {
            let t = i as f32 / 16_000.0;
            let env = ((t * 4.0).sin() * 0.5 + 0.5).powi(3) * if (t * 0.7).sin() > -0.6 { 1.0 } else { 0.0 };
            let f = 110.0 + 50.0 * (t * 1.7).sin();
            env * (0.5 * (std::f32::consts::TAU * f * t).sin() + 0.15 * (std::f32::consts::TAU * 2.7 * f * t).sin())
        })
        .collect()
}

fn opts() -> LiveOptions {
    let generate = GenerateOptions { sampler: Sampler::ddim(4, 0.0), ..Default::default() };
    LiveOptions { generate, ..Default::default() }
}

/// [`opts`] with other generation options.
fn with(f: impl FnOnce(&mut GenerateOptions)) -> LiveOptions {
    let mut o = opts();
    f(&mut o.generate);
    o
}

fn run(g: &Generator, o: LiveOptions, wav: &[f32], piece: usize) -> LiveFrames {
    let mut s = g.live(o).unwrap();
    let mut all = LiveFrames::default();
    for c in wav.chunks(piece) {
        let f = s.push(c).unwrap();
        all.face.extend(f.face);
        all.body.extend(f.body);
    }
    let f = s.finish().unwrap();
    all.face.extend(f.face);
    all.body.extend(f.body);
    all
}

#[test]
fn every_frame_once_in_order_and_the_same_for_any_cut_of_the_audio() {
    let g = generator();
    let wav = speechy(3.1);
    let frames = unigesture_features::frames_for(3.1, g.fps());
    let a = run(&g, opts(), &wav, 160);
    assert_eq!(a.face.iter().map(|f| f.index).collect::<Vec<_>>(), (0..frames).collect::<Vec<_>>());
    assert_eq!(a.body.iter().map(|f| f.index).collect::<Vec<_>>(), (0..frames).collect::<Vec<_>>());
    assert!(a.face.iter().all(|f| f.weights.len() == 51 && f.weights.iter().all(|w| (0.0..=1.0).contains(w))));
    assert!(a.body.iter().all(|f| f.features.len() == 453 && f.features.iter().all(|v| v.is_finite())));
    for piece in [533, 4000] {
        let b = run(&g, opts(), &wav, piece);
        assert!(a.face == b.face, "face differs with pieces of {piece} samples");
        assert!(a.body == b.body, "body differs with pieces of {piece} samples");
    }
    // Another seed moves the body and the sampled eyes, not the rest of the face.
    let c = run(&g, with(|o| o.seed = 9), &wav, 1600);
    let names = &g.bundle().meta.face_names;
    let eyes_only = |f: &[unigesture_generate::live::LiveFace], h: &[unigesture_generate::live::LiveFace]| {
        f.iter().zip(h).all(|(x, y)| x.weights.iter().zip(&y.weights).zip(names).all(|((p, q), n)| p == q || n.starts_with("eye")))
    };
    assert!(eyes_only(&a.face, &c.face), "the seed changed the face beyond the eyes");
    assert!(a.face != c.face, "the seed did not change the eyes");
    assert!(a.body != c.body, "the seed did not change the body");
    let (a0, c0) = (run(&g, with(|o| o.eyes = false), &wav, 1600), run(&g, with(|o| (o.seed, o.eyes) = (9, false)), &wav, 1600));
    assert!(a0.face == c0.face, "without eyes the seed changed the face");
    assert!(eyes_only(&a.face, &a0.face), "the eyes changed other channels");
}

#[test]
fn frames_follow_the_audio_within_their_look_ahead() {
    let g = generator();
    let wav = speechy(4.0);
    let mut s = g.live(opts()).unwrap();
    let look = s.lookahead();
    let fps = g.fps();
    let (mut face_done, mut body_done) = (0usize, 0usize);
    for c in wav.chunks(160) {
        let f = s.push(c).unwrap();
        face_done = f.face.last().map_or(face_done, |x| x.index + 1);
        body_done = f.body.last().map_or(body_done, |x| x.index + 1);
        let heard = s.received() as f64 / 16_000.0;
        // A frame is final once `look-ahead` past its end has been heard (plus one native hop
        // of the features and the face hop's granularity).
        let slack = 0.01 + 2.0 / fps;
        if heard > 1.0 {
            assert!(face_done as f64 / fps >= heard - look.face_s - slack, "face at {face_done} after {heard:.3} s");
            let body_stride = (s.options().body_chunk.unwrap() - 4) as f64 / fps;
            assert!(body_done as f64 / fps >= heard - look.body_s - body_stride - slack, "body at {body_done} after {heard:.3} s");
        }
    }
    // the body also waits for its features' own look-ahead (the demo body's `mel+ahead=0.6`)
    let feat = |spec: &str| unigesture_encoders::from_spec(spec).unwrap().receptive_field().after as f64 / 16_000.0;
    let (face_feat, body_feat) = (feat(&g.bundle().face_audio.spec), feat(&g.bundle().body_audio.spec));
    assert!(look.face_s < 0.11 && look.body_s < 0.42 + body_feat, "{look:?}");
    let o = s.options();
    let frames = (o.body_chunk.unwrap() + o.fusion_lookahead) as f64 - o.face_lookahead as f64;
    assert!((look.body_s - look.face_s - (body_feat - face_feat) - frames / fps).abs() < 1e-9, "{look:?}");
}

#[test]
fn with_the_offline_chunk_length_the_body_is_the_offline_sampler_on_the_streamed_features() {
    let g = generator();
    let b = g.bundle();
    let wav = speechy(2.9);
    let n = b.body_config.chunk_len;
    let o = LiveOptions { body_chunk: Some(n), ..with(|o| o.fusion = false) };
    let live = run(&g, o, &wav, 700);

    // Offline: the same features (the stream's fixed grid), sample_long over the whole take.
    let front = unigesture_encoders::from_spec(&b.body_audio.spec).unwrap();
    let mut st = FeatureStream::new(front.as_ref(), 16_000, g.fps()).unwrap();
    st.push(front.as_ref(), &wav).unwrap();
    st.finish(front.as_ref()).unwrap();
    let t = st.ready();
    let mut x = st.frames(0..t).to_vec();
    b.body_audio.stats.normalise(&mut x).unwrap();
    let dev = Device::flex();
    let audio = Tensor::<3>::from_data(TensorData::new(x, [1, t, st.dim()]), &dev);
    let style = style_one_hot(&[0], b.body_config.n_styles, &dev).unwrap();
    let seed = Tensor::<3>::zeros([1, b.body_config.n_seed, b.body_config.pose_dim], &dev);
    let lopts = LongSampleOptions { sampler: Sampler::ddim(4, 0.0), ..LongSampleOptions::default() };
    let off = sample_long(
        &b.body,
        &unigesture_models::diffusion::GaussianDiffusion::cosine(b.meta.diffusion_steps),
        audio,
        style,
        seed,
        &lopts,
        |_, _| {},
    )
    .unwrap();
    let mut off = off.into_data().try_to_vec::<f32>().unwrap();
    b.body_stats.denormalise(&mut off).unwrap();
    let live: Vec<f32> = live.body.iter().flat_map(|f| f.features.iter().copied()).collect();
    assert_eq!(live.len(), off.len());
    let worst = live.iter().zip(&off).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    // The live session runs the CPU engine, this the burn network: same maths, other rounding.
    assert!(worst < 1e-3, "max |Δ| {worst}");
}

#[test]
fn bad_options_are_errors() {
    let g = generator();
    let e = g.live(LiveOptions { body_chunk: Some(4), ..opts() }).err().unwrap().to_string();
    assert!(e.contains("--body-chunk 4"), "{e}");
    let e = g.live(with(|o| o.style = 99)).err().unwrap().to_string();
    assert!(e.contains("style 99"), "{e}");
    let mut s = g.live(opts()).unwrap();
    let e = s.push(&[0.0, f32::NAN]).unwrap_err().to_string();
    assert!(e.contains("non-finite"), "{e}");
}

#[test]
fn drive_runs_a_paced_file_to_the_end_and_assembles_the_animation() {
    use std::sync::atomic::AtomicBool;
    use unigesture_generate::live::{drive, LiveEnd};
    let g = generator();
    let wav = unigesture_audio::Waveform::new(speechy(1.2), 16_000);
    let blocks = unigesture_audio::live::paced_file(&wav, 8.0).unwrap();
    let mut s = g.live(opts()).unwrap();
    let (mut face, mut body, mut lat) = (Vec::new(), Vec::new(), Vec::new());
    let end = drive(&mut s, &blocks, &AtomicBool::new(false), |f, clock| {
        let now = std::time::Instant::now();
        for x in &f.face {
            lat.push(now.duration_since(clock.frame_audio_at(x.index).expect("arrival of a frame's audio")).as_secs_f64());
        }
        face.extend(f.face);
        body.extend(f.body);
        Ok(())
    })
    .unwrap();
    assert_eq!(end, LiveEnd::Finished);
    let frames = unigesture_features::frames_for(1.2, g.fps());
    assert_eq!((face.len(), body.len()), (frames, frames));
    assert!(lat.iter().all(|l| *l >= 0.0 && *l < 5.0), "{lat:?}");
    let gen = s.assemble(&face, &body).unwrap();
    assert_eq!((gen.frames, gen.body.frames(), gen.face.frames), (frames, frames, frames));
    // A stop flag already set ends at once, still finishing what arrived (nothing here).
    let blocks = unigesture_audio::live::paced_file(&wav, 1.0).unwrap();
    let mut s = g.live(opts()).unwrap();
    assert_eq!(drive(&mut s, &blocks, &AtomicBool::new(true), |_, _| Ok(())).unwrap(), LiveEnd::Stopped);
}

#[test]
fn a_source_that_fails_ends_the_run_with_its_message_after_the_frames_it_gave() {
    use std::sync::atomic::AtomicBool;
    use unigesture_audio::live::AudioBlock;
    use unigesture_generate::live::{drive, LiveEnd};
    let g = generator();
    let (tx, rx) = std::sync::mpsc::sync_channel(16);
    for c in speechy(1.0).chunks(1600) {
        tx.send(Ok(AudioBlock { samples: c.to_vec(), available_at: std::time::Instant::now() })).unwrap();
    }
    tx.send(Err(unigesture_audio::AudioError::Corrupt { name: "microphone".into(), reason: "device unplugged".into() })).unwrap();
    let mut s = g.live(opts()).unwrap();
    let (mut face, mut body) = (0, 0);
    let end = drive(&mut s, &rx, &AtomicBool::new(false), |f, _| {
        face += f.face.len();
        body += f.body.len();
        Ok(())
    })
    .unwrap();
    match end {
        LiveEnd::SourceFailed(m) => assert!(m.contains("microphone") && m.contains("device unplugged"), "{m}"),
        other => panic!("{other:?}"),
    }
    // The audio that arrived before the failure is animated to its end.
    assert_eq!((face, body), (30, 30));
}
