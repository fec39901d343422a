use super::*;
use crate::beat::{assign_splits, Emotion, Split, SplitScheme};
use crate::index::index_dir;
use unigesture_face::ARKIT_51;

fn rms_frames(audio: &[f32], sr: f64, fps: f64, frames: usize) -> Vec<f64> {
    (0..frames)
        .map(|f| {
            let a = (f as f64 * sr / fps) as usize;
            let b = (((f + 1) as f64 * sr / fps) as usize).min(audio.len());
            if b <= a {
                return 0.0;
            }
            (audio[a..b].iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / (b - a) as f64).sqrt()
        })
        .collect()
}

fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let ma = a.iter().sum::<f64>() / n as f64;
    let mb = b.iter().sum::<f64>() / n as f64;
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt().max(1e-300)
}

fn face_channel(face: &FaceAnim, name: &str) -> Vec<f64> {
    let k = face.index_of(name).unwrap();
    (0..face.frames).map(|f| face.frame(f)[k] as f64).collect()
}

fn all_files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let idx = index_dir(dir).unwrap();
    let mut out = Vec::new();
    for t in &idx.takes {
        for p in crate::Part::ALL {
            let path = t.get(p).unwrap().to_path_buf();
            let rel = path.strip_prefix(dir).unwrap().to_path_buf();
            out.push((rel, std::fs::read(&path).unwrap()));
        }
    }
    out
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { speakers: 1, takes: 3, seconds: 3.0, seed: 7 };
    let rules = SynthRules::default();
    for (name, seed) in [("a", 7), ("b", 7), ("c", 8)] {
        write_corpus(&tmp.path().join(name), &SynthConfig { seed, ..cfg.clone() }, &rules).unwrap();
    }
    let a = all_files(&tmp.path().join("a"));
    let b = all_files(&tmp.path().join("b"));
    let c = all_files(&tmp.path().join("c"));
    assert_eq!(a.len(), 18);
    assert_eq!(a, b, "same seed must give identical files");
    for ((pa, da), (pc, dc)) in a.iter().zip(&c) {
        assert_eq!(pa, pc);
        let ext = pa.extension().unwrap().to_string_lossy();
        if ext == "bvh" || ext == "json" || ext == "wav" || ext == "TextGrid" {
            assert_ne!(da, dc, "{} identical under another seed", pa.display());
        }
    }
}

#[test]
fn synth_files_read_back_with_the_readers() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { speakers: 1, takes: 3, seconds: 3.0, seed: 1 };
    let report = write_corpus(tmp.path(), &cfg, &SynthRules::default()).unwrap();
    assert_eq!(report.files, 18);
    let idx = index_dir(tmp.path()).unwrap();
    assert!(idx.problems.is_empty(), "{:?}", idx.problems);
    assert_eq!(idx.takes.len(), 3);
    assert!(idx.takes[0].bvh.as_ref().unwrap().ends_with("1/1_wayne_0_1_1.bvh"));
    for t in &idx.takes {
        let (bvh, warn) = unigesture_motion::Bvh::read(t.bvh.as_ref().unwrap()).unwrap();
        assert!(warn.is_empty(), "{warn:?}");
        assert_eq!(bvh.joints.len(), 75);
        assert_eq!(bvh.num_channels(), 228);
        assert_eq!(bvh.fps(), 120.0);
        assert_eq!(bvh.frames, 360);
        let (face, fw) = unigesture_face::read_beat_json_checked(t.json.as_ref().unwrap()).unwrap();
        assert!(fw.is_empty(), "{fw:?}");
        assert_eq!(face.fps, 60.0);
        assert_eq!(face.frames, 180);
        assert_eq!(face.names, ARKIT_51.map(String::from).to_vec());
        let dec = unigesture_audio::decode_file(t.wav.as_ref().unwrap()).unwrap();
        assert_eq!((dec.waveform.sample_rate, dec.channels, dec.bits_per_sample), (16_000, 1, Some(16)));
        assert_eq!(dec.waveform.samples.len(), 48_000);
        let peak = dec.waveform.samples.iter().fold(0.0f32, |m, s| m.max(s.abs()));
        assert!(peak > 0.2 && peak < 1.0, "peak {peak}");
        let tg = std::fs::read_to_string(t.textgrid.as_ref().unwrap()).unwrap();
        assert!(tg.starts_with("File type = \"ooTextFile\"") && tg.contains("name = \"words\""));
        let grid = crate::read_textgrid(t.textgrid.as_ref().unwrap()).unwrap();
        assert_eq!((grid.xmin, grid.xmax), (0.0, 3.0));
        let phones = grid.phones(t.textgrid.as_ref().unwrap()).unwrap();
        assert!(phones.iter().any(|p| !p.text.is_empty()) && phones.last().unwrap().xmax == 3.0, "{phones:?}");
        let take = crate::load_take(t, 30.0).unwrap();
        assert!(take.warnings.is_empty(), "{:?}", take.warnings);
        assert_eq!(take.frames(), 90);
        assert_eq!(take.face.frames, 90);
        assert_eq!(take.audio.samples.len(), 48_000);
    }
}

#[test]
fn take_ids_make_every_split_non_empty() {
    for (s, k) in [(1, 3), (2, 6), (1, 13), (3, 4), (30, 3), (1, 30), (1, 160)] {
        let ids = take_ids(s, k);
        assert_eq!(ids.len(), s * k);
        for scheme in [SplitScheme::Beat, SplitScheme::Paper] {
            let splits = assign_splits(&ids, scheme);
            for want in Split::ALL {
                assert!(splits.contains(&want), "{s}x{k} {scheme}: {want} empty");
            }
        }
        let mut sorted = ids.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), ids.len(), "duplicate take ids");
    }
    let emotions: std::collections::HashSet<_> = take_ids(1, 15).iter().filter_map(|t| t.emotion()).collect();
    assert_eq!(emotions.len(), 8, "15 takes per speaker cover the 8 emotions");
    // beyond the first 17: neutral train takes (BEAT's ids 11..=56, then conversations)
    let more = &take_ids(1, 45)[17..];
    assert!(more.iter().all(|t| t.beat_split() == Split::Train && t.emotion().is_none_or(|e| e == Emotion::Neutral)));
}

#[test]
fn every_emotion_the_beat_split_tests_is_also_in_train() {
    for k in 1..=20 {
        let ids = take_ids(2, k);
        let splits = assign_splits(&ids, SplitScheme::Beat);
        let in_split = |want: Split| -> std::collections::HashSet<_> {
            ids.iter().zip(&splits).filter(|(_, s)| **s == want).filter_map(|(t, _)| t.emotion()).collect()
        };
        let train = in_split(Split::Train);
        for held_out in [Split::Test, Split::Val] {
            let missing: Vec<_> = in_split(held_out).difference(&train).copied().collect();
            // the 1- and 2-take corpora have only the neutral test / val takes
            assert!(k < 3 || missing.is_empty(), "{k} takes: {held_out} has emotions {missing:?} that train has not");
        }
    }
}

#[test]
fn motion_is_predictable_from_audio_and_not_without_it() {
    let rules = SynthRules::default();
    let a = synth_take(&rules, &TakeId::new(2, "scott", 0, 9, 9), 20.0, 3);
    let b = synth_take(&rules, &TakeId::new(2, "scott", 0, 10, 10), 20.0, 3);
    let rms_a = rms_frames(&a.audio.samples, 16_000.0, 60.0, a.face.frames);
    let jaw_a = face_channel(&a.face, "jawOpen");
    let jaw_b = face_channel(&b.face, "jawOpen");
    let matched = corr(&rms_a, &jaw_a);
    let shuffled = corr(&rms_a, &jaw_b);
    assert!(matched > 0.5, "audio RMS vs jawOpen correlation {matched}");
    assert!(shuffled.abs() < 0.25 && shuffled.abs() < matched / 3.0, "shuffled pairing {shuffled} vs {matched}");

    // Arms: the dominant hand's displacement from the rest pose follows a low-passed
    // loudness of the audio (zero-phase: strokes straddle their stressed syllables);
    // a mismatched take's does not.
    let hand = |t: &SynthTake| -> Vec<f64> {
        let sk = unigesture_motion::beat_skeleton();
        let name = match t.plan.manner.hand {
            plan::Handedness::Left => "LeftHand",
            _ => "RightHand",
        };
        let j = sk.joint_index(name).unwrap();
        (0..t.body.frames).step_by(2).map(|f| sk.fk(t.body.position_channels(f, 0), &t.body.local_rotations(f))[j][1]).collect()
    };
    let loud = |t: &SynthTake| -> Vec<f64> {
        let r = rms_frames(&t.audio.samples, 16_000.0, 60.0, t.body.frames / 2);
        let a = 1.0 - (-1.0f64 / 60.0 / 0.25).exp();
        let mut s = 0.0;
        let fwd: Vec<f64> = r
            .iter()
            .map(|x| {
                s += a * (x * x - s);
                s
            })
            .collect();
        s = 0.0;
        let mut out: Vec<f64> = fwd
            .iter()
            .rev()
            .map(|x| {
                s += a * (x - s);
                s
            })
            .collect();
        out.reverse();
        out
    };
    let (ha, hb, la) = (hand(&a), hand(&b), loud(&a));
    let arm_matched = corr(&la, &ha);
    let arm_shuffled = corr(&la, &hb);
    println!("jaw {matched:.3} / shuffled {shuffled:.3}; hand height {arm_matched:.3} / shuffled {arm_shuffled:.3}");
    assert!(arm_matched > 0.3, "loudness vs hand height {arm_matched}");
    assert!(arm_shuffled.abs() < arm_matched / 2.0, "shuffled {arm_shuffled} vs {arm_matched}");
}

#[test]
fn body_curves_are_smooth_and_gestures_scale_with_emotion() {
    let rules = SynthRules::default();
    let mut ranges = Vec::new();
    for (id, emo) in [(9, Emotion::Neutral), (73, Emotion::Anger), (86, Emotion::Sadness)] {
        let t = synth_take(&rules, &TakeId::new(2, "scott", 0, id, id), 12.0, 11);
        assert_eq!(t.emotion, emo);
        let mut max_geo = 0.0f64;
        let mut max_jump = 0.0f64;
        for f in 1..t.body.frames {
            let (r0, r1) = (t.body.local_rotations(f - 1), t.body.local_rotations(f));
            for (a, b) in r0.iter().zip(&r1) {
                max_geo = max_geo.max(unigesture_motion::rotation::angle_between(a, b));
            }
            for (x, y) in t.body.frame(f).iter().zip(t.body.frame(f - 1)) {
                max_jump = max_jump.max((x - y).abs());
            }
        }
        // 0.15 rad per 1/120 s = 1030 deg/s: above any arm speed the rules produce.
        assert!(max_geo < 0.15, "{emo}: geodesic step {max_geo} rad/frame");
        assert!(max_jump < 45.0, "{emo}: an Euler channel jumps {max_jump} deg in one frame");
        let sk = unigesture_motion::beat_skeleton();
        let j = sk.joint_index("RightHand").unwrap();
        let ys: Vec<f64> =
            (0..t.body.frames).step_by(4).map(|f| sk.fk(t.body.position_channels(f, 0), &t.body.local_rotations(f))[j][1]).collect();
        let (lo, hi) = ys.iter().fold((f64::MAX, f64::MIN), |(l, h), y| (l.min(*y), h.max(*y)));
        ranges.push(hi - lo);
    }
    // Same speaker: anger gestures wider than neutral, sadness narrower.
    assert!(ranges[1] > ranges[0] && ranges[0] > ranges[2], "hand height ranges {ranges:?}");
}

#[test]
fn synchronous_strokes_hold_through_the_stressed_vowel() {
    // The profile: 0 before the stroke, continuous, 1 through the hold, 0 after retraction.
    let (r, h) = (0.15, 0.3);
    assert_eq!(motion::stroke(-0.31, r, h, r), 0.0);
    assert!((motion::stroke(-0.225, r, h, r) - 0.5).abs() < 1e-12);
    for tau in [-0.15, 0.0, 0.15] {
        assert_eq!(motion::stroke(tau, r, h, r), 1.0);
    }
    assert_eq!(motion::stroke(0.31, r, h, r), 0.0);
    // Rendered: smooth, and the arm is moving before each isolated stressed vowel and still
    // (within the hold) at its start.
    let rules = SynthRules::synchronous_corpus();
    assert_eq!(rules.gesture_timing, GestureTiming::Synchronous);
    let t = synth_take(&rules, &TakeId::new(2, "scott", 0, 9, 9), 12.0, 11);
    let reactive = SynthRules { gesture_timing: GestureTiming::Reactive, ..rules.clone() };
    let reactive = synth_take(&reactive, &TakeId::new(2, "scott", 0, 9, 9), 12.0, 11);
    assert_eq!(t.face.weights, reactive.face.weights, "the face does not depend on the gesture timing");
    assert_eq!(t.audio.samples, reactive.audio.samples);
    let ry = |f: usize| t.body.local_rotations(f);
    let mut max_geo = 0.0f64;
    for f in 1..t.body.frames {
        for (a, b) in ry(f - 1).iter().zip(&ry(f)) {
            max_geo = max_geo.max(unigesture_motion::rotation::angle_between(a, b));
        }
    }
    assert!(max_geo < 0.15, "geodesic step {max_geo} rad/frame");
    let sk = unigesture_motion::beat_skeleton();
    let arm = sk.joint_index(if t.plan.manner.hand == plan::Handedness::Left { "LeftArm" } else { "RightArm" }).unwrap();
    let step = |f: usize| unigesture_motion::rotation::angle_between(&ry(f)[arm], &ry(f + 1)[arm]);
    let fps = rules.body_fps;
    let stressed: Vec<f64> = t.plan.syllables.iter().filter(|s| s.stressed).map(|s| s.vowel_start).collect();
    let mut checked = 0;
    for (i, &v) in stressed.iter().enumerate() {
        let prev = if i > 0 { v - stressed[i - 1] } else { 9.0 };
        let next = stressed.get(i + 1).map(|n| n - v).unwrap_or(9.0);
        if prev.min(next) < 1.0 || !(0.5..=11.5).contains(&v) {
            continue;
        }
        let lead = (rules.stroke_rise_s * 0.5 + rules.stroke_hold_s * 0.5) / t.plan.voice.tempo as f64;
        let at = |s: f64| step((s * fps) as usize);
        // mid-stroke (lead before the vowel) the arm moves much faster than at the vowel start
        assert!(at(v - lead) > 5.0 * at(v) + 1e-6, "stroke at {v:.2} s: {} vs {}", at(v - lead), at(v));
        checked += 1;
    }
    assert!(checked >= 1, "no isolated stressed syllable to check");
}
