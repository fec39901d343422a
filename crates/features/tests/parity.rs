//! Parity of the built-in "mel" front end with librosa 0.11 on real speech.
//! Fixtures: scripts/features_reference.py (see its docstring for exactly what is computed).
//! Compared, per column group, as max |Rust − reference| over ALL frames (not only voiced):
//! log-mel dB, energy dB, f0 Hz, voicing, onset strength; each must be ≤ 1e-4.

use std::path::{Path, PathBuf};

use unigesture_features::mel::columns;
use unigesture_features::{AudioFeatures, MelFeatures};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn check(name: &str) {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture(&format!("{name}.json"))).unwrap()).unwrap();
    let frames = meta["frames"].as_u64().unwrap() as usize;
    let dim = meta["dim"].as_u64().unwrap() as usize;
    let want: Vec<f32> = std::fs::read(fixture(&format!("{name}.f32")))
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(want.len(), frames * dim);
    let dec = unigesture_audio::decode_file(&fixture(&format!("{name}.wav"))).unwrap();
    assert_eq!(dec.waveform.samples.len() as u64, meta["samples"].as_u64().unwrap());
    let fx = MelFeatures::default();
    let got = fx.extract_native(&dec.waveform).unwrap();
    assert_eq!((got.frames, got.dim, got.fps), (frames, dim, 100.0), "{name}: shape");

    let max_diff = |cols: std::ops::Range<usize>, rows: &dyn Fn(usize) -> bool| -> (f64, usize) {
        let mut worst = (0.0f64, 0usize);
        for t in (0..frames).filter(|&t| rows(t)) {
            for c in cols.clone() {
                let d = (got.data[t * dim + c] as f64 - want[t * dim + c] as f64).abs();
                if d > worst.0 {
                    worst = (d, t);
                }
            }
        }
        worst
    };
    let all = |_t: usize| true;
    let voiced = |t: usize| want[t * dim + columns::VOICING] > 0.5;
    let n_voiced = (0..frames).filter(|&t| voiced(t)).count();
    let groups = [
        ("log-mel dB", columns::LOGMEL, max_diff(columns::LOGMEL, &all)),
        ("energy dB", columns::ENERGY..columns::ENERGY + 1, max_diff(columns::ENERGY..columns::ENERGY + 1, &all)),
        ("f0 Hz (all frames)", columns::F0..columns::F0 + 1, max_diff(columns::F0..columns::F0 + 1, &all)),
        ("f0 Hz (voicing > 0.5)", columns::F0..columns::F0 + 1, max_diff(columns::F0..columns::F0 + 1, &voiced)),
        ("voicing", columns::VOICING..columns::VOICING + 1, max_diff(columns::VOICING..columns::VOICING + 1, &all)),
        ("onset", columns::ONSET..columns::ONSET + 1, max_diff(columns::ONSET..columns::ONSET + 1, &all)),
    ];
    eprintln!("{name}: {frames} frames ({n_voiced} with voicing > 0.5)");
    for (label, _, (d, t)) in &groups {
        eprintln!("  max |diff| {label:<24} {d:.3e} (frame {t})");
    }
    for (label, _, (d, t)) in &groups {
        assert!(*d <= 1e-4, "{name}: {label} differs by {d} at frame {t}");
    }
    // The features are not degenerate: speech has voiced frames with a plausible pitch and onsets.
    assert!(n_voiced >= 5, "{name}: only {n_voiced} voiced frames");
    let max_onset = (0..frames).map(|t| got.data[t * dim + columns::ONSET]).fold(0.0f32, f32::max);
    assert!(max_onset > 1.0, "{name}: onset max {max_onset}");
}

#[test]
fn mel_matches_librosa_on_real_speech() {
    check("speech");
}

#[test]
fn mel_matches_librosa_with_digital_silence_and_odd_length() {
    check("short_silence");
}
