//! The committed demo bundle (assets/demo/bundle, what `demo` and `generate` run without
//! `--model`) keeps the quality its README states, on voices it never heard: the test split of
//! the synchronous corpus of another seed (`unigesture synth --speakers 4 --takes 12 --seconds
//! 30 --seed 1`, the default timing; the bundle was trained on seed 0), scored by `unigesture
//! eval`'s library path with the bundle's default sampler (its 2-step student, at the audio
//! guidance it carries, each take's emotion label for its emotion-style face, the face
//! generator's face as its output), 2 noise seeds, the "- VQVAE" ablation and the audio-swapped run. A
//! retrained demo that loses what it learnt fails here; so does a change of generation that
//! breaks it. Margins from measurement (values in the comments), looser than the measured
//! figures by a part of their spread, not by orders of magnitude.
//!
//! On real speech: the demo's faces on the recordings of Debian's `pocketsphinx-testdata`
//! against their phone tiers (tests/fixtures/lipsync, made by scripts/align_testdata.sh), beside
//! the loudness-only face.

use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};
use unigesture_eval::eval::bundle::swapped_label;
use unigesture_eval::eval::report::paired_difference;
use unigesture_eval::eval::run::{run, EvalConfig};
use unigesture_eval::eval::SystemResult;
use unigesture_generate::{embedded, Sampler};

fn row<'a>(systems: &'a [SystemResult], label: &str) -> &'a SystemResult {
    systems
        .iter()
        .find(|s| s.label == label)
        .unwrap_or_else(|| panic!("no row {label:?}; rows: {:?}", systems.iter().map(|s| s.label.as_str()).collect::<Vec<_>>()))
}

fn v(x: Option<f64>, what: &str) -> f64 {
    x.unwrap_or_else(|| panic!("{what} was not computed"))
}

#[test]
fn the_demo_bundle_follows_new_voices_as_its_readme_says() {
    let tmp = tempfile::tempdir().unwrap();
    let (bundle, data) = (tmp.path().join("bundle"), tmp.path().join("beat"));
    embedded::write_bundle_to(&bundle).unwrap();
    let cfg = SynthConfig { speakers: 4, takes: 12, seconds: 30.0, seed: 1 };
    write_corpus(&data, &cfg, &SynthRules::synchronous_corpus()).unwrap();
    let mut ec = EvalConfig::new(vec![bundle], data, tmp.path().join("report"));
    ec.samplers = vec![Sampler::Distilled];
    ec.seeds = 2;
    ec.ablate_vqvae = true;
    ec.audio_swapped = true;
    // the networks' own face, as the figures below were measured: the corpus's blinks are a
    // Poisson process of their own, and sampled blinks and glances (on by default: face L2
    // 0.372, 0.63x the mean face's) are what no audio decides. The eyes are checked on real
    // recordings below.
    ec.eyes = false;
    let (report, _) = run(&ec, &mut |_| {}).unwrap();
    eprintln!("{}", unigesture_eval::system::format_table(&report.systems.iter().map(|s| s.summary.clone()).collect::<Vec<_>>()));
    assert_eq!(report.takes.len(), 16, "4 test takes per speaker");

    // Measured 2026-12-24 (session 19's bundle: session 18's body, student and fusion, the face
    // generator trained with emotion styles and the output face its own, `fused_face` false;
    // eval on 2 cores, 16 takes × 2 seeds; eval gives each take its emotion label):
    //
    //   row                                  FGD     PCA8v   BC      face L2  LVD
    //   UnifiedGesture-F (fused body, F̂)     1.687   0.607   0.330   0.113    0.054
    //   - VQVAE (the student's own)          1.287   0.580   0.323   0.113    0.054
    //   fused, audio of another take         1.833   0.059   0.270   0.532    0.416
    //   mean pose / mean face              101.0     –       0.000   0.593    0.325
    //   other take (out of sync)             0.0     0.125   0.281   0.887    0.437
    //
    // Paired per take, fused: BC − out of sync +0.054 ± 0.024, BC − audio swapped +0.061 ±
    // 0.019; velocity CCA − audio swapped +0.462 ± 0.023. (Session 18's bundle, its face speaker
    // only and fused: face L2 0.394, LVD 0.090; the same face of this bundle fused by the VQ-VAE:
    // 0.306, 0.102.)
    let fused = row(&report.systems, "UnifiedGesture-F");
    let own = row(&report.systems, "- VQVAE");
    let swapped = row(&report.systems, &swapped_label("UnifiedGesture-F"));
    let oos = row(&report.systems, "other take (out of sync)");
    let mean = row(&report.systems, "mean pose");
    let (f, o, m) = (&fused.summary, &own.summary, &mean.summary);
    let mean_fgd = v(m.fgd, "mean pose FGD");

    let mut checks: Vec<(bool, String)> = Vec::new();
    let mut check = |ok: bool, msg: String| checks.push((ok, msg));
    for (what, s, measured) in [("fused", f, "0.017×"), ("own", o, "0.013×")] {
        let fgd = v(s.fgd, "FGD");
        check(
            fgd <= 0.04 * mean_fgd,
            format!("{what} FGD {fgd:.2} not ≤ 0.04× the mean pose's {mean_fgd:.1} (measured {measured}; target 0.08×)"),
        );
    }
    let vcca = v(f.cca_pca_vel_global, "fused velocity CCA");
    check(vcca >= 0.57, format!("fused velocity CCA {vcca:.3} below 0.57 (measured 0.607; target 0.6)"));
    let (bc, bc_oos) = (v(f.bc, "fused BC"), v(oos.summary.bc, "out-of-sync BC"));
    check(bc > bc_oos + 0.03, format!("fused BC {bc:.3} not above out of sync {bc_oos:.3} + 0.03 (measured 0.330 vs 0.281)"));
    let paired = paired_difference(fused, oos, "bc").expect("paired BC");
    check(
        paired.0 > paired.1,
        format!("fused BC − out of sync {:+.3} ± {:.3} not beyond one error (measured +0.054 ± 0.024)", paired.0, paired.1),
    );
    let paired_sw = paired_difference(fused, swapped, "bc").expect("paired BC, swapped");
    check(
        paired_sw.0 > 2.0 * paired_sw.1,
        format!("fused BC − audio swapped {:+.3} ± {:.3} not beyond two errors (measured +0.061 ± 0.019)", paired_sw.0, paired_sw.1),
    );
    let vcca_sw = v(swapped.summary.cca_pca_vel_global, "swapped velocity CCA");
    check(
        vcca > vcca_sw + 0.4,
        format!("fused velocity CCA {vcca:.3} not above the audio-swapped {vcca_sw:.3} + 0.4 (measured 0.607 vs 0.059)"),
    );
    let (l2, l2_mean) = (v(f.face_l2, "face L2"), v(m.face_l2, "mean face L2"));
    check(l2 <= 0.35 * l2_mean, format!("face L2 {l2:.3} not ≤ 0.35× the mean face's {l2_mean:.3} (measured 0.19×; target 0.7×)"));
    let (lvd, lvd_mean) = (v(f.lvd, "LVD"), v(m.lvd, "mean face LVD"));
    check(lvd < 0.3 * lvd_mean, format!("LVD {lvd:.3} not below 0.3× the mean face's {lvd_mean:.3} (measured 0.17×)"));
    let l2_sw = v(swapped.summary.face_l2, "swapped face L2");
    check(l2 < 0.4 * l2_sw, format!("face L2 {l2:.3} not below 0.4× the audio-swapped run's {l2_sw:.3} (measured 0.21×)"));
    let failed: Vec<&String> = checks.iter().filter(|(ok, _)| !ok).map(|(_, m)| m).collect();
    assert!(
        failed.is_empty(),
        "{} of {} checks failed:\n{}",
        failed.len(),
        checks.len(),
        failed.iter().map(|m| format!("  {m}")).collect::<Vec<_>>().join("\n")
    );
}

/// The recordings of tests/fixtures/lipsync/SOURCES.md, checked against its sha256, with their
/// phone tiers: (name, audio, phones). `None` when pocketsphinx-testdata is not installed.
fn real_recordings() -> Option<Vec<(String, unigesture_audio::Waveform, Vec<unigesture_data::textgrid::Interval>)>> {
    use sha2::Digest;
    let data = std::path::Path::new("/usr/share/pocketsphinx/test/data");
    unigesture_testkit::file(data.join("librivox"), "apt-get install pocketsphinx-testdata")?;
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lipsync");
    let manifest = std::fs::read_to_string(fixtures.join("SOURCES.md")).unwrap();
    let mut out = Vec::new();
    for line in manifest.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.split('|').map(|c| c.trim().trim_matches('`')).collect();
        let (sum, file) = (cells[1], cells[2]);
        let path = data.join(file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let got = format!("{:x}", sha2::Sha256::digest(&bytes));
        assert_eq!(got, sum, "{} is not the recording its phone tier was made from", path.display());
        let (wav, _) = unigesture_audio::load_speech(&path).unwrap();
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let grid_path = fixtures.join(format!("{name}.TextGrid"));
        let grid = unigesture_data::read_textgrid(&grid_path).unwrap();
        out.push((name, wav, grid.phones(&grid_path).unwrap().to_vec()));
    }
    assert_eq!(out.len(), 10, "SOURCES.md lists the 10 recordings");
    Some(out)
}

#[test]
fn the_demo_bundle_on_real_recordings_against_their_phones() {
    use unigesture_eval::lipsync::{format_table, loudness_face, score, take_tokens, LipSyncRow};
    let Some(recs) = real_recordings() else { return };
    let g = embedded::demo_generator().unwrap();
    let mut rows = Vec::new();
    for eyes in [true, false] {
        let opts = unigesture_generate::GenerateOptions { eyes, ..g.default_options() };
        // seed k for recording k, as `unigesture lipsync` does
        let gen = |k: usize, wav| g.generate(wav, &unigesture_generate::GenerateOptions { seed: k as u64, ..opts.clone() }).unwrap().face;
        let t: Vec<_> = recs.iter().enumerate().map(|(k, (n, wav, ph))| take_tokens(n, &gen(k, wav), ph).unwrap()).collect();
        rows.push(LipSyncRow { system: format!("demo, eyes {eyes}"), scores: score(&t) });
    }
    let t: Vec<_> = recs
        .iter()
        .map(|(n, wav, ph)| take_tokens(n, &loudness_face(wav, unigesture_features::frames_for(wav.duration_s(), 30.0), 30.0), ph).unwrap())
        .collect();
    rows.push(LipSyncRow { system: "loudness only".into(), scores: score(&t) });
    eprintln!("{}", format_table(&rows));
    let (demo, no_eyes, loud) = (&rows[0].scores, &rows[1].scores, &rows[2].scores);
    assert!(
        demo.bilabials >= 30 && demo.open_vowels + demo.close_vowels >= 90 && demo.rounded_vowels + demo.spread_vowels >= 60,
        "{demo:?}"
    );

    // Measured 2026-12-25 (34.4 s, 10 recordings; seed 0, the demo's default sampler):
    //
    //   system          closure  seal   open/close AUC  rounding AUC  blinks/min  active
    //   demo, eyes      1.000    0.824  0.724           0.918         22.8        21
    //   demo, no eyes   1.000    0.824  0.724           0.918          0.0        13
    //   loudness only   0.971    0.471  0.547           0.500          0.0         1
    let mut checks = Vec::new();
    let mut check = |ok: bool, what: String| checks.push((ok, what));
    let (seal, seal_l) = (v(demo.bilabial_seal, "seal"), v(loud.bilabial_seal, "loudness seal"));
    check(seal > seal_l + 0.2, format!("bilabial seal {seal:.3} not above the loudness face's {seal_l:.3} + 0.2 (measured 0.82 vs 0.47)"));
    let (oc, oc_l) = (v(demo.open_close_auc, "open/close AUC"), v(loud.open_close_auc, "loudness open/close AUC"));
    check(oc > oc_l + 0.1, format!("open/close vowel AUC {oc:.3} not above the loudness face's {oc_l:.3} + 0.1 (measured 0.72 vs 0.55)"));
    let (ro, ro_l) = (v(demo.rounding_auc, "rounding AUC"), v(loud.rounding_auc, "loudness rounding AUC"));
    check(ro > ro_l + 0.25, format!("rounding AUC {ro:.3} not above the loudness face's {ro_l:.3} + 0.25 (measured 0.92 vs 0.50)"));
    let bpm = demo.blinks_per_min;
    check((8.0..=30.0).contains(&bpm), format!("{bpm:.1} blinks a minute, not 8-30 (measured 22.8)"));
    check(no_eyes.blinks == 0, format!("{} blinks without the sampled eyes (measured 0: the network's eyes stay still)", no_eyes.blinks));
    check(
        demo.active_channels >= no_eyes.active_channels + 6 && demo.active_channels >= 18,
        format!("{} active channels with eyes, {} without (measured 21, 13)", demo.active_channels, no_eyes.active_channels),
    );
    let failed: Vec<&String> = checks.iter().filter(|(ok, _)| !ok).map(|(_, m)| m).collect();
    assert!(failed.is_empty(), "{} checks failed:\n  {}", failed.len(), failed.iter().map(|s| s.as_str()).collect::<Vec<_>>().join("\n  "));
}
