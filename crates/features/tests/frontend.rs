//! Behaviour of the trait's provided `extract`, the mel front end on synthetic signals, bad
//! input, the safetensors feature files and the on-disk cache.

use std::sync::atomic::{AtomicUsize, Ordering};

use unigesture_audio::Waveform;
use unigesture_features::cache::{read_features, write_features};
use unigesture_features::mel::columns;
use unigesture_features::*;

fn sine(f: f64, amp: f64, secs: f64) -> Waveform {
    let n = (secs * 16_000.0) as usize;
    Waveform::new((0..n).map(|i| (amp * (2.0 * std::f64::consts::PI * f * i as f64 / 16_000.0).sin()) as f32).collect(), 16_000)
}

#[test]
fn mel_on_a_sine_finds_its_pitch_band_and_level() {
    let fx = MelFeatures::default();
    assert_eq!((fx.name().as_str(), fx.dim(), fx.native_fps()), ("mel", 84, 100.0));
    let w = sine(200.0, 0.5, 1.0);
    let m = fx.extract_native(&w).unwrap();
    assert_eq!(m.frames, 101);
    for t in 10..90 {
        let r = m.row(t);
        assert!((r[columns::F0] - 200.0).abs() < 0.5, "frame {t}: f0 {}", r[columns::F0]);
        assert!(r[columns::VOICING] > 0.95, "frame {t}: voicing {}", r[columns::VOICING]);
        // RMS of a 0.5 sine = 0.354 -> -9.03 dB
        assert!((r[columns::ENERGY] + 9.03).abs() < 0.1, "frame {t}: energy {}", r[columns::ENERGY]);
        // The loudest mel band contains 200 Hz: Slaney bands are ~37 Hz apart below 1 kHz.
        let (best, _) = r[columns::LOGMEL].iter().enumerate().fold((0, f32::MIN), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
        assert!((4..=6).contains(&best), "frame {t}: loudest band {best}");
        assert!(r[columns::ONSET] < 1e-3, "steady tone has no onsets: {}", r[columns::ONSET]);
    }
    // A tone switched on mid-way gives an onset there.
    let mut s = vec![0.0f32; 8000];
    s.extend(sine(300.0, 0.5, 0.5).samples);
    let m = fx.extract_native(&Waveform::new(s, 16_000)).unwrap();
    let onset = m.column(columns::ONSET);
    let peak = onset.iter().enumerate().fold((0, 0.0f32), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
    assert!((50..=53).contains(&peak.0) && peak.1 > 10.0, "onset peak {peak:?}");
}

#[test]
fn extract_aligns_with_align_corners() {
    let fx = MelFeatures::default();
    let w = sine(150.0, 0.3, 2.0);
    let native = fx.extract_native(&w).unwrap();
    let m = fx.extract(&w, 60).unwrap();
    assert_eq!((m.frames, m.dim), (60, 84));
    assert!((m.fps - 30.0).abs() < 1e-9);
    assert_eq!(m.row(0), native.row(0));
    assert_eq!(m.row(59), native.row(native.frames - 1));
    assert_eq!(m, align_to(&native, 60, 30.0));
    assert_eq!(frames_for(w.duration_s(), 30.0), 60);
    assert!(matches!(fx.extract(&w, 0), Err(FeatureError::BadFrameCount { .. })));
}

#[test]
fn bad_input_is_a_typed_error() {
    let fx = MelFeatures::default();
    let e = fx.extract_native(&Waveform::new(vec![0.0; 1000], 44_100)).unwrap_err();
    assert!(matches!(e, FeatureError::WrongSampleRate { expected: 16_000, got: 44_100, .. }), "{e}");
    assert!(e.to_string().contains("44100"), "{e}");
    assert!(matches!(fx.extract_native(&Waveform::new(vec![], 16_000)), Err(FeatureError::TooShort { .. })));
    let e = fx.extract_native(&Waveform::new(vec![0.0, f32::NAN, 0.0], 16_000)).unwrap_err();
    assert!(matches!(e, FeatureError::NonFinite { index: 1, .. }), "{e}");
    // Very short input still works: one sample -> one frame.
    let m = fx.extract_native(&Waveform::new(vec![0.1], 16_000)).unwrap();
    assert_eq!(m.frames, 1);
    assert!(m.data.iter().all(|v| v.is_finite()));
    // Inconsistent configs are refused.
    let cfg = MelConfig { f0_min: 10.0, ..MelConfig::default() };
    assert!(matches!(MelFeatures::new(cfg), Err(FeatureError::BadSpec { .. })));
    let cfg = MelConfig { win_length: 1024, ..MelConfig::default() };
    assert!(MelFeatures::new(cfg).is_err());
}

/// Wraps a front end and counts how often it really computes.
struct Counting {
    inner: MelFeatures,
    calls: AtomicUsize,
}

impl AudioFeatures for Counting {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn native_fps(&self) -> f64 {
        self.inner.native_fps()
    }
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        self.inner.extract_native(wav)
    }
}

#[test]
fn cache_computes_once_per_content() {
    let dir = tempfile::tempdir().unwrap();
    let cache = FeatureCache::new(dir.path().join("cache"));
    let fx = Counting { inner: MelFeatures::default(), calls: AtomicUsize::new(0) };
    let w = sine(180.0, 0.4, 1.0);
    let a = cache.get_or_compute(&fx, &w, 30).unwrap();
    assert_eq!(fx.calls.load(Ordering::SeqCst), 1);
    let b = cache.get_or_compute(&fx, &w, 30).unwrap();
    assert_eq!(fx.calls.load(Ordering::SeqCst), 1, "second call must come from disk");
    assert_eq!(a, b);
    assert_eq!(cache.stats(), (1, 1));
    // A fresh cache object on the same folder also hits (the cache is on disk, not in memory).
    let cache2 = FeatureCache::new(dir.path().join("cache"));
    assert_eq!(cache2.get_or_compute(&fx, &w, 30).unwrap(), a);
    assert_eq!(fx.calls.load(Ordering::SeqCst), 1);
    // Different frame count, different samples, different rate: new entries.
    cache.get_or_compute(&fx, &w, 31).unwrap();
    let mut w2 = w.clone();
    w2.samples[100] += 1e-3;
    cache.get_or_compute(&fx, &w2, 30).unwrap();
    assert_eq!(fx.calls.load(Ordering::SeqCst), 3);
    assert_ne!(FeatureCache::key("mel", &w, 30), FeatureCache::key("mel", &Waveform::new(w.samples.clone(), 22_050), 30));
    assert_ne!(FeatureCache::key("mel", &w, 30), FeatureCache::key("wavlm:/x", &w, 30));
    // A corrupt entry is a miss and gets rewritten.
    let p = cache.path_for("mel", &w, 30);
    std::fs::write(&p, b"garbage").unwrap();
    assert_eq!(cache.get_or_compute(&fx, &w, 30).unwrap(), a);
    assert_eq!(fx.calls.load(Ordering::SeqCst), 4);
    assert_eq!(read_features(&p).unwrap().0, a);
    // No temp files left behind.
    let names: Vec<_> = std::fs::read_dir(cache.dir()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(names.iter().all(|n| n.to_string_lossy().ends_with(".safetensors")), "{names:?}");
}

#[test]
fn feature_files_round_trip_and_bad_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let m = FeatureMatrix::new(29.97, 3, 2, vec![1.0, -2.0, 3.5, 0.0, 1e-7, f32::MAX]);
    let p = dir.path().join("f.safetensors");
    write_features(&p, &m, "mel").unwrap();
    let (back, name) = read_features(&p).unwrap();
    assert_eq!((back, name.as_str()), (m, "mel"));
    std::fs::write(&p, b"\x08\0\0\0\0\0\0\0{}").unwrap();
    let e = read_features(&p).unwrap_err();
    assert!(e.to_string().contains("f.safetensors"), "{e}");
    let e = read_features(&dir.path().join("missing.safetensors")).unwrap_err();
    assert!(e.to_string().contains("missing.safetensors"), "{e}");
}
