//! Proof that training learns: on a small synthetic corpus, train tiny face, body and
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

mod common;

use std::time::Instant;

use burn::prelude::*;
use unigesture_data::synth::{synth_take, write_take, GestureTiming, SynthRules};
use unigesture_data::{Split, SplitScheme, TakeId, SPEAKERS};
use unigesture_eval::eval::run::{run, EvalConfig};
use unigesture_eval::eval::{load_split, EvalSet, SystemResult};
use unigesture_eval::fgd_encoder::FgdEncoder;
use unigesture_features::MelFeatures;
use unigesture_generate::{Generator, Sampler};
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

const BODY_STEPS: u64 = 500;
const VQ_STEPS: u64 = 1500;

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
    eprintln!(
        "face: {} steps, loss {:?} -> {:?}, valid {:?}, {:.1} s",
        fr.steps,
        fr.first_loss,
        fr.last_loss,
        fr.last_valid_loss,
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let br =
        body::train_body(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = steps(BODY_STEPS), &RunOptions::new(d("body"))).unwrap();
    eprintln!(
        "body: {} steps, loss {:?} -> {:?}, valid {:?}, {:.1} s",
        br.steps,
        br.first_loss,
        br.last_loss,
        br.last_valid_loss,
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let (vr, books) =
        vqvae::train_vqvae(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = steps(VQ_STEPS), &RunOptions::new(d("vq"))).unwrap();
    eprintln!(
        "vqvae: {} steps, loss {:?} -> {:?}, {:.1} s; codebook {books:?}",
        vr.steps,
        vr.first_loss,
        vr.last_loss,
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let gr = fgd::train_fgd(&d("cache"), &ConfigSource::Tiny, |c| c.train.max_steps = Some(300), &RunOptions::new(d("fgd"))).unwrap();
    eprintln!("fgd: {} steps, loss {:?} -> {:?}, {:.1} s", gr.steps, gr.first_loss, gr.last_loss, t.elapsed().as_secs_f64());
    let parts = BundleParts { face: d("face"), body: d("body"), vqvae: d("vq"), fgd: Some(d("fgd")), distilled: None };
    assemble(&parts, &d("bundle"), &Device::flex()).unwrap();

    let t = Instant::now();
    let mut ec = EvalConfig::new(vec![d("bundle")], d("beat"), d("report"));
    ec.samplers = vec![Sampler::Ddim { steps: 10, eta: 0.0 }];
    ec.ablate_vqvae = true;
    let (report, files) = run(&ec, &mut |_| {}).unwrap();
    eprintln!("eval: {:.1} s; total {:.1} s", t.elapsed().as_secs_f64(), t0.elapsed().as_secs_f64());
    eprintln!("{}", unigesture_eval::system::format_table(&report.systems.iter().map(|s| s.summary.clone()).collect::<Vec<_>>()));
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
    // The ceiling: the ground truth fed through the model path (with this bundle's FGD encoder)
    // scores exactly the report's "GT vs GT" row, and that row is FGD 0, CCA 1, L2 / LVD 0.
    let (takes, _) = load_split(&d("beat"), SplitScheme::Beat, Split::Test, 30.0, None).unwrap();
    let (train, _) = load_split(&d("beat"), SplitScheme::Beat, Split::Train, 30.0, Some(ec.pca_takes)).unwrap();
    let train: Vec<_> = train.into_iter().map(|t| t.positions).collect();
    let bundle = Generator::load(&d("bundle")).unwrap();
    let fgd = FgdEncoder::of_bundle(bundle.bundle(), ec.fgd_stride, &Device::flex()).expect("the bundle has an FGD encoder");
    let set = EvalSet::new(takes, &train, Some(Box::new(fgd))).unwrap();
    let (oracle, _) = common::oracle_and_gt_rows(&set);
    common::assert_ceiling(&oracle, row(&report.systems, "GT vs GT"), true);

    // Measured on 2026-12-14 (dev profile, 2 cores shared with other builds; the whole test
    // 156-181 s, of which VQ-VAE 88-95 s, eval 33-40 s). Columns: FGD, global CCA on the 225 joint
    // coordinates (the paper's), PCA-8 CCA global and per sequence, PCA-8 velocity CCA global
    // and per sequence (metrics::cca docs), LVD, face L2, BC (filtered: smoothed speed, speed
    // threshold, σ 0.1 s) and BC (plain BEAT form, σ 0.3 s), jerk (GT 3920):
    //
    //   row                       FGD    CCA    PCA8   /seq   PCA8v  /seq   LVD    L2     BC     BCraw  jerk
    //   UnifiedGesture-F (fused)   94.3  0.957  0.681  0.834  0.640  0.692  0.198  0.270  0.214  0.828   5749
    //   - VQVAE (F̂, B̂ direct)    132.1  0.955  0.807  0.776  0.230  0.370  0.076  0.137  0.126  0.863   4981
    //   GT vs GT                    0.0  1.000  1.000  1.000  1.000  1.000  0.000  0.000  0.183  0.777   3920
    //   mean pose                 322.1  –      –      –      –      –      0.288  0.373  0.000  0.000      0
    //   other take (out of sync)    0.0  0.938  0.821  0.967  0.431  0.607  0.382  0.493  0.227  0.760   3920
    //   time-reversed GT            0.3  0.918  0.823  0.944  0.432  0.634  0.363  0.493  0.219  0.769   3920
    //   matched noise             300.6  0.535  0.114  0.244  0.049  0.186  0.417  0.562  0.250  0.865  6.1e5
    //
    // Untrained (UNIGESTURE_E2E_UNTRAINED=1: face, body and VQ-VAE 1 step each, FGD encoder
    // trained as above), the same run otherwise; every check below fails (8 of 8):
    //
    //   UnifiedGesture-F (fused)  315.2  0.662  0.310  0.433  0.098  0.227  0.286  0.367  0.000  0.833     27
    //   - VQVAE (F̂, B̂ direct)    190.5  0.959  0.761  0.683  0.247  0.324  0.324  0.410  0.305  0.825  10209
    //
    // Before the VQ-VAE fix (tiny preset 32 channels, 32 codes × 16, L1, λ_con 0.5; 2026-12-13)
    // the fused row was FGD 240.2, LVD 0.286, L2 0.370 (the mean face's 0.373), jerk 707: the L1
    // reconstruction kept the sparse blendshapes (lip rounding, closure, blinks) at their most
    // frequent value and L_con erased what only the face carries (models vqvae docs). Codebook:
    // before 32/32 codes used, perplexity 28.0 over training, 45 % of positions with the face
    // and body streams on the same code; now 128/128, perplexity 113, 9 % on the same code.
    //
    // What the table shows, and why the checks are these:
    // - Face: the fused face is well below the out-of-sync baseline (0.55× L2, 0.52× LVD;
    //   untrained 0.74× / 0.75×), the networks' own face more so (0.28× / 0.20×).
    // - FGD: fused 0.29× the mean pose's (untrained 0.98×), the diffusion's own 0.41× (0.59×).
    // - CCA: the paper's global CCA saturates (untrained 0.96, out-of-sync 0.94) and PCA-8
    //   positions correlate by chance (out-of-sync 0.82 global, 0.97 per sequence: sway,
    //   breathing and weight shifts are slow, so a 15-s take has few effective samples). On
    //   velocities of the same projection the out-of-sync take drops to 0.43 and noise to 0.05;
    //   the fused body reaches 0.64 (untrained 0.10). The diffusion's own body does not (0.23,
    //   untrained 0.25): with 500 steps its timing is not learnt; the fused body's is, from
    //   the face stream through the joint decoder. So the CCA check is on the fused row.
    // - BC: not asserted above out-of-sync. In this corpus (the synth's default, reactive
    //   gesture timing) the ground truth itself scores below the out-of-sync take (filtered
    //   0.183 vs 0.227; plain 0.777 vs 0.760 is within noise): the strokes peak 0.25 s after a
    //   stressed vowel starts, and the speed minima fall at rests before strokes and in pauses
    //   (synth_ground_truth_is_beat_consistent below: BC highest with the beats shifted by
    //   +0.25 s). A model that learnt the data's timing exactly could not pass such a check.
    //   The filtered form no longer rewards jitter (tests/properties.rs) but noise still scores
    //   0.25 > GT 0.18 here. The plain form is kept in the check it had: above the out-of-sync
    //   baseline only together with a jerk within 1.6× the ground truth's.
    //   With `GestureTiming::Synchronous` (stroke, post-stroke hold centred on the stressed
    //   vowel, retraction; synth module doc) the ground truth is in sync (this eval, 2026-12-14:
    //   filtered BC GT 0.331, out-of-sync 0.277, reversed 0.261, noise 0.251; plain 0.890 /
    //   0.872 / 0.881 / 0.865), but within this test's budget no model learns that timing:
    //     body / VQ steps   fused BC  - VQVAE BC  fused PCA8v (out-of-sync 0.344)  total
    //     500 / 1500          0.202     0.076       0.358                             190 s
    //     2000 / 1500         0.222     0.125       0.361                             249 s
    //     500 / 2500          0.176     0.076       0.399                             250 s
    //   and the fused velocity-CCA check fails there (the strokes lead the face by 0.3 s, so
    //   the fused body no longer inherits its timing from the face stream). So this test
    //   stays on the reactive corpus and BC stays unasserted.

    // Every check, evaluated before any assertion so a failing run reports all of them.
    let mut checks: Vec<(bool, String)> = Vec::new();
    let mut check = |ok: bool, msg: String| checks.push((ok, msg));
    let ratio = |a: f64, b: f64| a / b;
    // the fused output (UnifiedGesture-F)
    let (l2_f, l2_o) = (v(full.face_l2, "fused L2"), v(other.face_l2, "other L2"));
    let (lvd_f, lvd_o) = (v(full.lvd, "fused LVD"), v(other.lvd, "other LVD"));
    let (fgd_f, fgd_mean) = (v(full.fgd, "fused FGD"), v(mean.fgd, "mean-pose FGD"));
    let (vcca_f, vcca_o) = (v(full.cca_pca_vel_global, "fused velocity CCA"), v(other.cca_pca_vel_global, "other velocity CCA"));
    check(
        l2_f < 0.65 * l2_o,
        format!("fused face L2 {l2_f:.4} not well below out-of-sync {l2_o:.4} ({:.2}×; measured 0.55×)", ratio(l2_f, l2_o)),
    );
    check(
        lvd_f < 0.65 * lvd_o,
        format!("fused LVD {lvd_f:.4} not well below out-of-sync {lvd_o:.4} ({:.2}×; measured 0.52×)", ratio(lvd_f, lvd_o)),
    );
    check(
        fgd_f < 0.5 * fgd_mean,
        format!("fused FGD {fgd_f:.2} not well below the mean pose {fgd_mean:.2} ({:.2}×; measured 0.29×)", ratio(fgd_f, fgd_mean)),
    );
    check(
        vcca_f > vcca_o + 0.1,
        format!("fused PCA-8 velocity CCA {vcca_f:.3} not above out-of-sync {vcca_o:.3} + 0.1 (measured 0.640 vs 0.431)"),
    );
    // the networks' own outputs (the "- VQVAE" row: face generator F̂, body diffusion B̂)
    let (l2, lvd) = (v(m.face_l2, "L2"), v(m.lvd, "LVD"));
    let fgd_m = v(m.fgd, "FGD");
    let (bc_raw, bc_raw_o) = (v(m.bc_raw, "plain BC"), v(other.bc_raw, "other plain BC"));
    let (jerk, jerk_gt) = (v(m.jerk, "jerk"), v(m.jerk_gt, "GT jerk"));
    check(l2 < 0.5 * l2_o, format!("face L2 {l2:.4} not well below out-of-sync {l2_o:.4} ({:.2}×; measured 0.28×)", ratio(l2, l2_o)));
    check(lvd < 0.5 * lvd_o, format!("LVD {lvd:.4} not well below out-of-sync {lvd_o:.4} ({:.2}×; measured 0.20×)", ratio(lvd, lvd_o)));
    check(
        fgd_m < 0.5 * fgd_mean,
        format!("FGD {fgd_m:.2} not well below the mean pose {fgd_mean:.2} ({:.2}×; measured 0.41×)", ratio(fgd_m, fgd_mean)),
    );
    check(
        bc_raw > bc_raw_o && jerk < 1.6 * jerk_gt,
        format!(
            "plain BC {bc_raw:.3} vs out-of-sync {bc_raw_o:.3} with jerk {jerk:.0} vs GT {jerk_gt:.0} (measured 0.863 vs 0.760, 1.27×)"
        ),
    );
    for (ok, msg) in &checks {
        eprintln!("{} {msg}", if *ok { "ok  " } else { "FAIL" });
    }
    let failed: Vec<&String> = checks.iter().filter(|c| !c.0).map(|c| &c.1).collect();
    assert!(failed.is_empty(), "{} of {} checks failed: {failed:#?}", failed.len(), checks.len());
}

/// The synthetic corpus's own beat consistency (the e2e corpus: 3 speakers × 7 neutral takes ×
/// 15 s, seed 11): ground truth against its audio, against another take of the same speaker,
/// and with its motion beats shifted in time; plus where audio onsets and motion beats fall
/// relative to the stressed vowels. Prints a table, asserts that the ground truth is in sync
/// (BC highest near zero shift and above the out-of-sync take). A few seconds.
/// Returns (GT BC, out-of-sync BC, the shift of the motion beats with the highest BC), filtered.
fn synth_bc(rules: &SynthRules) -> (f64, f64, f64) {
    use unigesture_eval::align::{audio_onsets, load_body};
    use unigesture_eval::metrics::{beat_consistency, joint_speed, motion_beats, motion_beats_filtered, BeatParams};
    eprintln!("gesture timing {:?}", rules.gesture_timing);
    let tmp = tempfile::tempdir().unwrap();
    let p = BeatParams::default();
    let ids = [1, 2, 57, 9, 10, 11, 12];
    // per speaker, per take: (onsets, filtered beats, plain beats, stressed vowel starts)
    type Beats = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);
    let mut takes: Vec<Vec<Beats>> = Vec::new();
    let mut loaded = Vec::new();
    for spk in &SPEAKERS[..3] {
        for id in ids {
            let tid = TakeId::new(spk.id, spk.name, 0, id, id);
            let take = synth_take(rules, &tid, 15.0, 11);
            let dir = tmp.path().join(spk.id.to_string());
            write_take(&dir, &take, rules).unwrap();
            let (pos, _, _) = load_body(&dir.join(format!("{tid}.bvh"))).unwrap();
            let on = audio_onsets(&dir.join(format!("{tid}.wav"))).unwrap();
            let stressed: Vec<f64> = take.plan.syllables.iter().filter(|s| s.stressed).map(|s| s.vowel_start).collect();
            let all: Vec<(f64, f64)> = take.plan.syllables.iter().map(|s| (s.onset, s.vowel_start)).collect();
            loaded.push((spk.id, pos, on, stressed, all));
        }
    }
    let (mut vs, mut vn) = (0.0, 0usize);
    for l in &loaded {
        let v = joint_speed(&l.1).unwrap();
        vs += v.iter().sum::<f64>();
        vn += v.len();
    }
    let ref_speed = vs / vn as f64;
    for chunk in loaded.chunks(ids.len()) {
        takes.push(
            chunk
                .iter()
                .map(|l| {
                    (l.2.clone(), motion_beats_filtered(&l.1, &p, ref_speed).unwrap(), motion_beats(&l.1, p.order).unwrap(), l.3.clone())
                })
                .collect(),
        );
    }
    let nearest = |x: f64, set: &[f64]| set.iter().map(|m| m - x).fold(f64::INFINITY, |a, b| if b.abs() < a.abs() { b } else { a });
    // onsets relative to each syllable's consonant onset and vowel start
    let (mut d_on, mut d_vs) = (Vec::new(), Vec::new());
    for l in &loaded {
        for &(o, v) in &l.4 {
            if o < v {
                d_on.push(nearest(o, &l.2));
                d_vs.push(nearest(v, &l.2));
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let within = |v: &[f64], w: f64| v.iter().filter(|d| d.abs() <= w).count() as f64 / v.len() as f64;
    eprintln!(
        "syllables with a consonant: nearest onset − consonant start median {:.3} s (within 20 ms {:.2}), − vowel start median {:.3} s (within 20 ms {:.2})",
        median(&mut d_on.clone()),
        within(&d_on, 0.02),
        median(&mut d_vs.clone()),
        within(&d_vs, 0.02)
    );
    let mut d_beat: Vec<f64> = Vec::new();
    for t in takes.iter().flatten() {
        for &v in &t.3 {
            d_beat.push(nearest(v, &t.1));
        }
    }
    let mut b_near = Vec::new();
    for t in takes.iter().flatten() {
        for &b in &t.1 {
            b_near.push(nearest(b, &t.3));
        }
    }
    eprintln!("filtered motion beat → nearest stressed vowel start: within 50 ms {:.2}", within(&b_near, 0.05));
    let mut iso = 0usize;
    for t in takes.iter().flatten() {
        for (i, &v) in t.3.iter().enumerate() {
            let prev = if i > 0 { v - t.3[i - 1] } else { 9.0 };
            let next = t.3.get(i + 1).map(|n| n - v).unwrap_or(9.0);
            if prev.min(next) > 0.5 {
                iso += 1;
            }
        }
    }
    eprintln!("stressed vowels {} of which isolated (±0.5 s) {iso}", d_beat.len());
    eprintln!(
        "stressed vowel start → nearest filtered motion beat: median {:.3} s, within 50 ms {:.2}",
        median(&mut d_beat.clone()),
        within(&d_beat, 0.05)
    );
    let secs = 15.0 * loaded.len() as f64;
    let (n_on, n_b): (usize, usize) = takes.iter().flatten().fold((0, 0), |(a, b), t| (a + t.0.len(), b + t.1.len()));
    eprintln!("onsets {:.2}/s, filtered motion beats {:.2}/s", n_on as f64 / secs, n_b as f64 / secs);
    // pooled BC (weighted by onset count, as the eval pools takes)
    let pooled = |f: &dyn Fn(usize, usize) -> (Vec<f64>, Vec<f64>, f64)| {
        let (mut s, mut n) = (0.0, 0usize);
        for (si, spk) in takes.iter().enumerate() {
            for k in 0..spk.len() {
                let (on, beats, sigma) = f(si, k);
                s += beat_consistency(&on, &beats, sigma).unwrap() * on.len() as f64;
                n += on.len();
            }
        }
        s / n as f64
    };
    let gt = |raw: bool| {
        pooled(&|s, k| {
            let t = &takes[s][k];
            if raw {
                (t.0.clone(), t.2.clone(), p.sigma_s)
            } else {
                (t.0.clone(), t.1.clone(), p.filtered_sigma_s)
            }
        })
    };
    let other = |raw: bool| {
        pooled(&|s, k| {
            let (t, o) = (&takes[s][k], &takes[s][(k + 1) % takes[s].len()]);
            if raw {
                (t.0.clone(), o.2.clone(), p.sigma_s)
            } else {
                (t.0.clone(), o.1.clone(), p.filtered_sigma_s)
            }
        })
    };
    let shifted = |dt: f64, raw: bool| {
        pooled(&|s, k| {
            let t = &takes[s][k];
            let b = if raw { &t.2 } else { &t.1 };
            (t.0.clone(), b.iter().map(|x| x + dt).collect(), if raw { p.sigma_s } else { p.filtered_sigma_s })
        })
    };
    let (g, g_raw, o, o_raw) = (gt(false), gt(true), other(false), other(true));
    eprintln!("BC filtered / plain: GT {g:.3} / {g_raw:.3}, other take {o:.3} / {o_raw:.3}");
    let mut best = (0.0, f64::MIN);
    for i in -8..=8 {
        let dt = i as f64 * 0.05;
        let (a, b) = (shifted(dt, false), shifted(dt, true));
        if a > best.1 {
            best = (dt, a);
        }
        eprintln!("  motion beats shifted {dt:+.2} s: BC {a:.3} / {b:.3}");
    }
    (g, o, best.0)
}

#[test]
fn synth_ground_truth_is_beat_consistent() {
    // Default (reactive) timing, measured 2026-12-14: filtered GT 0.171, out-of-sync 0.200,
    // plain 0.777 / 0.753, highest BC at a shift of +0.25 s (beats at rests and in pauses).
    let (g, o, shift) = synth_bc(&SynthRules::default());
    eprintln!("reactive: GT {g:.3}, out-of-sync {o:.3}, best shift {shift:+.2} s\n");
    // Synchronous timing, measured 2026-12-14: filtered GT 0.306, out-of-sync 0.257, plain
    // 0.883 / 0.864, highest BC at −0.05 s (0.313; 0 s: 0.306, ±0.15 s: 0.268 / 0.202).
    let sync = SynthRules { gesture_timing: GestureTiming::Synchronous, ..SynthRules::default() };
    let (g, o, shift) = synth_bc(&sync);
    assert!(g > o + 0.03 && g > 1.1 * o, "synchronous ground truth BC {g:.3} not above the out-of-sync take's {o:.3}");
    assert!(shift.abs() <= 0.05, "synchronous BC peaks at a shift of {shift:+.2} s, not at 0");
}
