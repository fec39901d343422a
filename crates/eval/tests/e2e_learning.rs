//! Proof that training learns (issue 6): on a small synthetic corpus, train tiny face, body and
//! VQ-VAE models and the FGD encoder on CPU, evaluate the test split with `unigesture eval`'s
//! library path, and check that the trained model beats the baselines where the data makes it
//! possible.
//!
//! The synthetic corpus (crates/data `synth`) drives jaw, lips and brows from the audio
//! envelope and arm strokes / head nods from stressed syllables, so a model that hears the
//! audio can beat "another take of the same speaker" (realistic, out of sync) on face L2 / LVD,
//! and any model that moves like the data beats the mean pose on FGD.
//!
//! Margins are set from measurement (values in the comment at the assertions). Setting
//! `UNIGESTURE_E2E_UNTRAINED=1` trains face, body and VQ-VAE for a single step (FGD encoder as
//! usual) and runs the same assertions: they must fail then (recorded below too).

use std::time::Instant;

use burn::prelude::*;
use unigesture_data::synth::{synth_take, write_take, SynthRules};
use unigesture_data::{TakeId, SPEAKERS};
use unigesture_eval::eval::run::{run, EvalConfig};
use unigesture_eval::eval::SystemResult;
use unigesture_features::MelFeatures;
use unigesture_generate::Sampler;
use unigesture_train::bundle::{assemble, BundleParts};
use unigesture_train::config::ConfigSource;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::tasks::{body, face, fgd, vqvae};
use unigesture_train::trainer::RunOptions;

fn row<'a>(systems: &'a [SystemResult], label: &str) -> &'a SystemResult {
    systems.iter().find(|s| s.label == label).unwrap_or_else(|| panic!("no row {label:?}"))
}

fn v(x: Option<f64>, what: &str) -> f64 {
    x.unwrap_or_else(|| panic!("{what} was not computed"))
}

#[test]
fn e2e_trained_model_beats_the_baselines() {
    let untrained = std::env::var("UNIGESTURE_E2E_UNTRAINED").is_ok_and(|v| v == "1");
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    // UNIGESTURE_E2E_KEEP=DIR: work in DIR and leave it (to inspect the bundle and report).
    let root = std::env::var_os("UNIGESTURE_E2E_KEEP").map(std::path::PathBuf::from).unwrap_or_else(|| tmp.path().to_path_buf());
    let d = |n: &str| root.join(n);

    // 3 speakers × 7 neutral takes × 15 s; BEAT split: per speaker 4 train (0_9..12), 1 val
    // (0_57), 2 test (0_1, 0_2). Neutral only: the bundles condition on the speaker, not the
    // emotion, and BEAT's split puts each emotion's first take (e.g. anger, 0_73) in test with
    // no other take of that emotion in train, so no model could predict its face offsets.
    let rules = SynthRules::default();
    for spk in &SPEAKERS[..3] {
        for id in [1, 2, 57, 9, 10, 11, 12] {
            let take = synth_take(&rules, &TakeId::new(spk.id, spk.name, 0, id, id), 15.0, 11);
            write_take(&d("beat").join(spk.id.to_string()), &take, &rules).unwrap();
        }
    }
    let mut po = PrepareOptions::new(d("beat"), d("cache"));
    po.jobs = 2;
    prepare(&po, &MelFeatures::default()).unwrap();
    eprintln!("corpus + prepare: {:.1} s", t0.elapsed().as_secs_f64());

    let steps = |n: u64| Some(if untrained { 1 } else { n });
    let t = Instant::now();
    let fr = face::train_face(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = steps(2500), &RunOptions::new(d("face"))).unwrap();
    eprintln!("face: {} steps, loss {:?} -> {:?}, valid {:?}, {:.1} s", fr.steps, fr.first_loss, fr.last_loss, fr.last_valid_loss, t.elapsed().as_secs_f64());
    let t = Instant::now();
    let br = body::train_body(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = steps(500), &RunOptions::new(d("body"))).unwrap();
    eprintln!("body: {} steps, loss {:?} -> {:?}, valid {:?}, {:.1} s", br.steps, br.first_loss, br.last_loss, br.last_valid_loss, t.elapsed().as_secs_f64());
    let t = Instant::now();
    let (vr, _) = vqvae::train_vqvae(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = steps(1500), &RunOptions::new(d("vq"))).unwrap();
    eprintln!("vqvae: {} steps, loss {:?} -> {:?}, {:.1} s", vr.steps, vr.first_loss, vr.last_loss, t.elapsed().as_secs_f64());
    let t = Instant::now();
    let gr = fgd::train_fgd(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = Some(300), &RunOptions::new(d("fgd"))).unwrap();
    eprintln!("fgd: {} steps, loss {:?} -> {:?}, {:.1} s", gr.steps, gr.first_loss, gr.last_loss, t.elapsed().as_secs_f64());
    let parts = BundleParts { face: d("face"), body: d("body"), vqvae: d("vq"), fgd: Some(d("fgd")) };
    assemble(&parts, &d("bundle"), &Device::flex()).unwrap();

    let t = Instant::now();
    let mut ec = EvalConfig::new(vec![d("bundle")], d("beat"), d("report"));
    ec.sampler = Sampler::Ddim { steps: 10, eta: 0.0 };
    ec.ablate_vqvae = true;
    let (report, files) = run(&ec, &mut |_| {}).unwrap();
    eprintln!("eval: {:.1} s; total {:.1} s", t.elapsed().as_secs_f64(), t0.elapsed().as_secs_f64());
    eprintln!(
        "{}",
        unigesture_eval::system::format_table(&report.systems.iter().map(|s| s.summary.clone()).collect::<Vec<_>>())
    );
    for f in ["report.md", "report.json", "velocity_hist.png", "per_take_face_l2.png"] {
        assert!(d("report").join(f).is_file(), "{f} written");
    }
    assert_eq!(files.len(), 8);
    assert_eq!(report.takes.len(), 6, "2 test takes per speaker");
    let md = std::fs::read_to_string(d("report/report.md")).unwrap();
    assert!(md.contains("## Table 1: body") && md.contains("## Table 2: face") && md.contains("## Table 3: ablations"), "{md}");
    assert!(md.contains("| - VQVAE |"), "the no-fusion ablation row");

    let full = &row(&report.systems, "UnifiedGesture-F").summary;
    let m = &row(&report.systems, "- VQVAE").summary;
    let other = &row(&report.systems, "other take (out of sync)").summary;
    let mean = &row(&report.systems, "mean pose").summary;
    let gt = &row(&report.systems, "GT vs GT").summary;
    assert!(v(gt.fgd, "GT FGD").abs() < 1e-6 && v(gt.face_l2, "GT L2") == 0.0, "the ceiling is exact");

    // Measured on 2026-12-13 (dev profile, 2 shared cores; the whole test 187-242 s):
    //
    //   row                       FGD    CCA    CCA-PCA8  LVD     L2      BC     jerk
    //   UnifiedGesture-F (fused)  240.2  0.944  0.644     0.2861  0.3700  0.708   707
    //   - VQVAE (F̂, B̂ direct)    133.9  0.956  0.809     0.0756  0.1369  0.861  5084
    //   mean pose                 322.1  –      –         0.2878  0.3726  0.000     0
    //   other take (out of sync)    0.0  0.938  0.821     0.3820  0.4934  0.760  3920
    //   time-reversed GT            0.3  0.918  0.823     0.3633  0.4934  0.769  3920
    //   matched noise             300.6  0.535  0.114     0.4166  0.5621  0.865  6.1e5
    //
    // Untrained (UNIGESTURE_E2E_UNTRAINED=1: face, body and VQ-VAE 1 step each, FGD encoder
    // trained as above), the same run otherwise:
    //
    //   UnifiedGesture-F (fused)  313.9  0.651  0.144     0.2872  0.3693  0.348    52
    //   - VQVAE (F̂, B̂ direct)    190.6  0.958  0.761     0.3238  0.4095  0.825  10211
    //
    // So global CCA (225 coordinates, saturated) and BC (which rewards jitter: noise scores
    // highest) cannot tell an untrained body from a trained one, and neither can a loose FGD
    // margin (the untrained diffusion output is near the mean pose plus noise). The assertions
    // below are the ones that separate the two: face L2 / LVD at half the out-of-sync
    // baseline (untrained 0.83× / 0.85×), FGD at half the mean pose's (untrained 0.59×, fused
    // 0.97×), and BC above the out-of-sync baseline only together with a jerk within 1.6× of
    // the ground truth's (untrained 2.6×).
    //
    // The claims are asserted on the networks' own outputs (the "- VQVAE" row: face generator
    // F̂ and body diffusion B̂): the tiny VQ-VAE, after 1500 steps, already brings the body's
    // FGD below the mean pose's but still smooths the face to about the mean face (its L2
    // 0.370 vs the mean pose's 0.373) and damps the motion (jerk 707 vs 3920).
    let (l2, l2_o) = (v(m.face_l2, "L2"), v(other.face_l2, "other L2"));
    let (lvd, lvd_o) = (v(m.lvd, "LVD"), v(other.lvd, "other LVD"));
    let (fgd_m, fgd_mean) = (v(m.fgd, "FGD"), v(mean.fgd, "mean-pose FGD"));
    let (cca, cca_o) = (v(m.cca_global, "CCA"), v(other.cca_global, "other CCA"));
    let (bc, bc_o) = (v(m.bc, "BC"), v(other.bc, "other BC"));
    let (jerk, jerk_gt) = (v(m.jerk, "jerk"), v(m.jerk_gt, "GT jerk"));
    let fgd_full = v(full.fgd, "fused FGD");
    eprintln!(
        "face L2 {l2:.4} vs {l2_o:.4}; LVD {lvd:.4} vs {lvd_o:.4}; FGD {fgd_m:.3} (fused {fgd_full:.3}) vs mean pose {fgd_mean:.3}; \
         CCA {cca:.4} vs {cca_o:.4}; BC {bc:.3} vs {bc_o:.3}; jerk {jerk:.0} vs GT {jerk_gt:.0}"
    );
    assert!(l2 < 0.5 * l2_o, "face L2 {l2} not well below the out-of-sync baseline {l2_o} (measured 0.28×)");
    assert!(lvd < 0.5 * lvd_o, "LVD {lvd} not well below the out-of-sync baseline {lvd_o} (measured 0.20×)");
    assert!(fgd_m < 0.5 * fgd_mean, "FGD {fgd_m} not well below the mean pose {fgd_mean} (measured 0.42×)");
    assert!(fgd_full < 0.9 * fgd_mean, "fused FGD {fgd_full} not below the mean pose {fgd_mean} (measured 0.75×)");
    assert!(bc > bc_o && jerk < 1.6 * jerk_gt, "BC {bc} vs out-of-sync {bc_o} with jerk {jerk} vs GT {jerk_gt} (measured 0.861 vs 0.760, 1.3×)");
    // Not asserted: CCA. Global CCA is above the out-of-sync baseline (0.956 vs 0.938) but so
    // is the untrained model's (0.958); on PCA-8 the trained model stays below it (0.809 vs
    // 0.821): with this budget the body's timing is not learnt well enough to show in the
    // correlation.
}
