//! `unigesture features` with group-norm ("base") speech encoders against `transformers` on real
//! speech at 1 s, 3 s and 8 s: the encoders' fixtures (crates/encoders/tests/fixtures, written
//! by scripts/make_encoder_fixtures.py): `real_speech.flac` (8 s of LibriVox speech) and per
//! model `real_speech.safetensors` (hidden state 0 and `last_hidden_state` of the first 1 s,
//! 3 s and 8 s, every frame for 1 and 3 s, every 4th for 8 s).
//!
//! The 8-s case reads the FLAC itself; the shorter ones are 16-bit WAV files of its first
//! samples, written here (16-bit PCM in both: the same samples reach the encoder).

use std::path::{Path, PathBuf};
use std::process::Command;

const TOL: f32 = 1e-4;
/// (seconds, every n-th frame stored), as the fixture script writes them.
const LENGTHS: [(usize, usize); 3] = [(1, 1), (3, 1), (8, 4)];

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/tests/fixtures")
}

/// A fresh folder under the system temp dir (removed on drop).
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("unigesture-cli-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A mono 16-bit PCM WAV file of `samples` at 16 kHz.
fn write_wav(path: &Path, samples: &[i16]) {
    let data = (samples.len() * 2) as u32;
    let mut b = Vec::with_capacity(44 + data as usize);
    b.extend_from_slice(b"RIFF");
    b.extend_from_slice(&(36 + data).to_le_bytes());
    b.extend_from_slice(b"WAVEfmt ");
    b.extend_from_slice(&16u32.to_le_bytes());
    b.extend_from_slice(&1u16.to_le_bytes()); // PCM
    b.extend_from_slice(&1u16.to_le_bytes()); // mono
    b.extend_from_slice(&16_000u32.to_le_bytes());
    b.extend_from_slice(&32_000u32.to_le_bytes()); // bytes per second
    b.extend_from_slice(&2u16.to_le_bytes()); // block align
    b.extend_from_slice(&16u16.to_le_bytes()); // bits per sample
    b.extend_from_slice(b"data");
    b.extend_from_slice(&data.to_le_bytes());
    for s in samples {
        b.extend_from_slice(&s.to_le_bytes());
    }
    std::fs::write(path, b).unwrap();
}

fn reference(model: &str, secs: usize, step: usize, key: &str) -> Vec<f32> {
    let bytes = std::fs::read(fixtures().join(model).join("real_speech.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let name = format!("{secs}s.every{step}.{key}");
    let v = st.tensor(&name).unwrap_or_else(|_| panic!("{model}: reference has no {name}"));
    v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn features(audio: &Path, spec: &str, out: &Path) -> unigesture_features::FeatureMatrix {
    let o = Command::new(env!("CARGO_BIN_EXE_unigesture"))
        .arg("features")
        .arg(audio)
        .args(["--encoder", spec, "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "unigesture features {spec}: {}", String::from_utf8_lossy(&o.stderr));
    unigesture_features::read_features(out).unwrap().0
}

fn check(model: &str, kind: &str) {
    let tmp = TempDir::new(model);
    let flac = fixtures().join("real_speech.flac");
    let (wav, _) = unigesture_audio::load_speech(&flac).unwrap();
    assert!(wav.samples.iter().all(|v| (v * 32768.0).fract() == 0.0), "16-bit samples decode to k / 32768");
    let pcm: Vec<i16> = wav.samples.iter().map(|v| (v * 32768.0) as i16).collect();
    let dir = fixtures().join(model);
    let mut failures = Vec::new();
    for (secs, step) in LENGTHS {
        let audio = if secs * 16_000 == pcm.len() {
            flac.clone()
        } else {
            let p = tmp.0.join(format!("speech_{secs}s.wav"));
            write_wav(&p, &pcm[..secs * 16_000]);
            p
        };
        for (suffix, key) in [("@0", "hidden_states.0"), ("", "last_hidden_state")] {
            let m = features(&audio, &format!("{kind}:{}{suffix}", dir.display()), &tmp.0.join("f.safetensors"));
            let want = reference(model, secs, step, key);
            assert_eq!((m.fps, m.dim, m.frames.div_ceil(step) * m.dim), (50.0, 32, want.len()), "{model} {secs} s {key}");
            let mut d = 0f32;
            for (r, row) in want.chunks_exact(m.dim).enumerate() {
                d = row.iter().zip(m.row(r * step)).map(|(a, b)| (a - b).abs()).fold(d, f32::max);
            }
            println!("{model} {secs} s ({}) {key}: max |diff| = {d:.2e}", audio.file_name().unwrap().to_string_lossy());
            if d > TOL {
                failures.push(format!("{secs} s {key}: {d:.3e}"));
            }
        }
    }
    assert!(failures.is_empty(), "{model} beyond {TOL}: {failures:#?}");
}

#[test]
fn features_wav2vec2_base_matches_transformers_on_real_speech() {
    check("wav2vec2_base", "wav2vec2");
}

#[test]
fn features_hubert_base_matches_transformers_on_real_speech() {
    check("hubert_base", "hubert");
}
