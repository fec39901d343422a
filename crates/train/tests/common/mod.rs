//! What the training tests share: a small prepared corpus and the loss history of a run folder.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};
use unigesture_features::MelFeatures;
use unigesture_train::prepare::{prepare, PrepareOptions};

pub struct Corpus {
    _tmp: tempfile::TempDir,
    pub cache: PathBuf,
}

/// 2 speakers × 3 takes × 6 s, prepared once per test binary.
pub fn corpus() -> &'static Corpus {
    static C: OnceLock<Corpus> = OnceLock::new();
    C.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let cache = prepared(tmp.path(), &SynthConfig { speakers: 2, takes: 3, seconds: 6.0, seed: 5 });
        Corpus { _tmp: tmp, cache }
    })
}

/// The synthetic corpus of `cfg` (default rules) written to `dir/beat` and prepared with the mel
/// front end into `dir/cache`, which is returned.
pub fn prepared(dir: &Path, cfg: &SynthConfig) -> PathBuf {
    let data = dir.join("beat");
    write_corpus(&data, cfg, &SynthRules::default()).unwrap();
    let cache = dir.join("cache");
    let mut o = PrepareOptions::new(&data, &cache);
    o.jobs = 2;
    prepare(&o, &MelFeatures::default()).unwrap();
    cache
}

/// `(train_loss, grad_norm)` per step from a run folder's `losses.csv`.
pub fn losses(run: &Path) -> Vec<(f32, f32)> {
    let text = std::fs::read_to_string(run.join("losses.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[3].parse().unwrap(), f[4].parse().unwrap())
        })
        .collect()
}

/// Every step's loss and gradient norm (before clipping) of `got` within `rel` (relative) of
/// `want`'s; returns the largest relative difference, printed for the record. The gradient
/// norm checks the gradients' scale, which Adam's normalised update would hide from the losses.
pub fn assert_losses_close(what: &str, got: &[(f32, f32)], want: &[(f32, f32)], rel: f32) -> f32 {
    assert_eq!(got.len(), want.len(), "{what}: step counts");
    assert!(!want.is_empty(), "{what}: no steps");
    let mut worst = 0.0f32;
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        for (name, a, b) in [("loss", g.0, w.0), ("gradient norm", g.1, w.1)] {
            assert!(a.is_finite(), "{what}: step {i} {name} {a}");
            let d = (a - b).abs() / b.abs().max(1e-6);
            worst = worst.max(d);
            assert!(d <= rel, "{what}: step {i} {name} {a} vs {b} (relative {d:e} > {rel})");
        }
    }
    println!(
        "{what}: {} steps, losses {:?}, largest relative difference (loss, gradient norm) {worst:.3e}",
        want.len(),
        want.iter().map(|w| w.0).collect::<Vec<_>>()
    );
    worst
}
