//! The writers' outputs on the synthetic fixture clip, read back by independent programs
//! (see common/mod.rs; a test whose tool is absent follows the workspace's skip rule, crates/testkit).

mod common;

use common::*;
use unigesture_export::{fixture, glb_bytes, html_bytes, npz_bytes, NpyArray};

#[test]
fn glb_of_fixture_validates_and_reads_back() {
    let clip = fixture::waving(45, false);
    let bytes = glb_bytes(&clip).unwrap();
    let d = tmp();
    let p = d.path().join("wave.glb");
    std::fs::write(&p, &bytes).unwrap();
    assert_valid_gltf(&p);
    check_glb_reads_back(&clip, &bytes);
    if let Some(info) = assimp_info(&p) {
        assert_eq!(assimp_count(&info, "Animations"), 1, "{info}");
        assert!(info.contains("RightForeArm"), "{info}");
    }
}

#[test]
fn glb_without_face_validates() {
    let mut clip = fixture::waving(5, false);
    clip.face = None;
    let d = tmp();
    let p = d.path().join("noface.glb");
    let bytes = glb_bytes(&clip).unwrap();
    std::fs::write(&p, &bytes).unwrap();
    assert_valid_gltf(&p);
    check_glb_reads_back(&clip, &bytes);
}

#[test]
fn npz_opens_in_numpy() {
    let d = tmp();
    let p = d.path().join("a.npz");
    let pos: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
    let arrays = vec![
        ("positions".to_string(), NpyArray::f32(&[2, 4, 3], pos.clone())),
        ("fps".to_string(), NpyArray::f32(&[], vec![30.0])),
        ("parents".to_string(), NpyArray::i32(&[3], vec![-1, 0, 1])),
        ("joint_names".to_string(), NpyArray::strings(vec!["Hips".into(), "Spine".into(), "Head".into()])),
    ];
    std::fs::write(&p, npz_bytes(&arrays).unwrap()).unwrap();
    let Some(s) = numpy_summary(&p) else { return };
    assert_eq!(s["positions"]["shape"], serde_json::json!([2, 4, 3]));
    assert_eq!(s["positions"]["dtype"], "<f4");
    assert_eq!(s["positions"]["sum"].as_f64().unwrap(), pos.iter().map(|&x| x as f64).sum::<f64>());
    assert_eq!(s["fps"]["shape"], serde_json::json!([]));
    assert_eq!(s["fps"]["first"], 30.0);
    assert_eq!(s["parents"]["first"], -1);
    assert_eq!(s["joint_names"]["dtype"], "<U5");
    assert_eq!(s["joint_names"]["first"], "Hips");
}

#[test]
fn html_viewer_runs_in_headless_chromium() {
    let clip = fixture::waving(90, false);
    let samples: Vec<f32> = (0..48000).map(|i| 0.2 * (i as f32 * 0.03).sin()).collect();
    let d = tmp();
    let p = d.path().join("view.html");
    std::fs::write(&p, html_bytes(&clip, Some(&unigesture_audio::Waveform::new(samples, 16000)), "fixture").unwrap()).unwrap();
    check_html_in_chromium(&p, 0.4, 1.6, 30.0);
}

/// Playing: without audio the page follows the (virtual) wall clock; with audio it follows
/// `audio.currentTime`, whatever that advanced to.
#[test]
fn html_viewer_plays_on_the_audio_clock() {
    let Some(bin) = chromium() else { return };
    let d = tmp();
    let clip = fixture::waving(150, false);
    let silent = d.path().join("silent.html");
    std::fs::write(&silent, html_bytes(&clip, None, "no audio").unwrap()).unwrap();
    let (frame, clock) = page_status(&bin, &format!("file://{}?t=0.2&play=1", silent.display()));
    assert_eq!(clock, "wall");
    assert!(frame > 6 + 30, "3 s of virtual time from t=0.2 reached only frame {frame}");
    let voiced = d.path().join("voiced.html");
    let audio = unigesture_audio::Waveform::new((0..80000).map(|i| 0.2 * (i as f32 * 0.05).sin()).collect(), 16000);
    std::fs::write(&voiced, html_bytes(&clip, Some(&audio), "audio").unwrap()).unwrap();
    let (frame, clock) = page_status(&bin, &format!("file://{}?t=0.2&play=1", voiced.display()));
    assert_eq!(clock, "audio", "the clock follows the audio element");
    assert!(frame >= 6, "frame {frame} before the seek point");
}
