//! Proof that training learns and carries to voices it has not heard: on a small synthetic
//! corpus (corpus seed 11, every take in its own voice), train tiny face, body and VQ-VAE models
//! and the FGD encoder on CPU; evaluate with `unigesture eval`'s library path the test split of
//! another corpus seed (12: the same speakers and take ids, new utterances, each speaker in a
//! voice training never heard), and check that the trained model beats the baselines where the
//! data makes it possible, and that it loses its sync when each take's audio is replaced by
//! another take's (the audio-sensitivity check).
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
use unigesture_data::synth::{synth_take, write_take, GestureTiming, SynthRules, VoiceDraw};
use unigesture_data::{Split, SplitScheme, TakeId, SPEAKERS};
use unigesture_eval::eval::run::{run, EvalConfig};
use unigesture_eval::eval::{load_split, EvalSet, SystemResult};
use unigesture_eval::fgd_encoder::FgdEncoder;
use unigesture_features::MelFeatures;
use unigesture_generate::{Generator, Sampler};
use unigesture_train::bundle::{assemble, BundleParts};
use unigesture_train::config::ConfigSource;
use unigesture_train::prepare::{prepare, PrepareOptions};
use unigesture_train::tasks::{body, distill, face, fgd, vqvae};
use unigesture_train::trainer::RunOptions;

fn row<'a>(systems: &'a [SystemResult], label: &str) -> &'a SystemResult {
    systems.iter().find(|s| s.label == label).unwrap_or_else(|| panic!("no row {label:?}"))
}

fn v(x: Option<f64>, what: &str) -> f64 {
    x.unwrap_or_else(|| panic!("{what} was not computed"))
}

const BODY_STEPS: u64 = 2000;
const DISTILL_STEPS: u64 = 600;
/// The distilled student's FGD at most this many times DDIM-10's, and its fused velocity CCA at
/// least 1/this of DDIM-10's (issue 12: few-step within 10 % of the many-step sampler).
const E2E_FEW_STEP_RATIO: f64 = 1.1;
/// The networks' face on new voices against the mean face (L2, LVD), at most this ratio.
const E2E_FACE_VS_MEAN: f64 = 0.9;
/// Fused velocity CCA above the audio-replaced run's by at least this.
const E2E_SYNC_MARGIN: f64 = 0.2;
/// VQ-VAE steps (1500 before: the ceiling FGD 8.6 instead of 14.3, the fused row FGD 21.3 /
/// face L2 0.162 instead of 24.9 / 0.179; about 30 s more in the test profile).
const VQ_STEPS: u64 = 1000;

#[test]
fn e2e_trained_model_beats_the_baselines() {
    let untrained = std::env::var("UNIGESTURE_E2E_UNTRAINED").is_ok_and(|v| v == "1");
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    // UNIGESTURE_E2E_KEEP=DIR: work in DIR and leave it (to inspect the bundle and report).
    let root = std::env::var_os("UNIGESTURE_E2E_KEEP").map(std::path::PathBuf::from).unwrap_or_else(|| tmp.path().to_path_buf());
    let d = |n: &str| root.join(n);

    // 3 speakers × 7 neutral takes × 15 s; BEAT split: per speaker 4 train (0_9..12), 1 val
    // (0_57), 2 test (0_1, 0_2). Neutral only: this test's networks condition on the speaker,
    // not the emotion (no `--emotion-styles`; crates/train/tests/e2e_train.rs tests those), and
    // BEAT's split puts each emotion's first take (e.g. anger, 0_73) in test with no other take
    // of that emotion in train, so no speaker-only model could predict its face offsets.
    // Training audio: every take in a new voice (VoiceDraw::PerTake). Evaluation: corpus seed 12,
    // one voice per speaker, none of them heard in training ("beat-new").
    let train_rules = SynthRules { voices: VoiceDraw::PerTake, ..SynthRules::default() };
    let rules = SynthRules::default();
    for spk in &SPEAKERS[..3] {
        for id in [1, 2, 57, 9, 10, 11, 12] {
            let tid = TakeId::new(spk.id, spk.name, 0, id, id);
            write_take(&d("beat").join(spk.id.to_string()), &synth_take(&train_rules, &tid, 15.0, 11), &train_rules).unwrap();
            write_take(&d("beat-new").join(spk.id.to_string()), &synth_take(&rules, &tid, 15.0, 12), &rules).unwrap();
        }
    }
    let mut po = PrepareOptions::new(d("beat"), d("cache"));
    po.jobs = 2;
    prepare(&po, &MelFeatures::default()).unwrap();
    eprintln!("corpus + prepare: {:.1} s", t0.elapsed().as_secs_f64());

    let steps = |n: u64| Some(if untrained { 1 } else { n });
    let t = Instant::now();
    // The face generator at the models' test size (2×8 attention, 16 TCN channels, 6.5k
    // parameters) rather than the tiny preset's wider one: 10 s instead of 97 s here, and on 12
    // training takes the wider one is no better (face L2 0.43× the mean face's against 0.38×).
    let small_face = |c: &mut face::FaceTrainConfig| {
        c.use_small_generator();
        c.train.max_steps = steps(2500);
    };
    let fr = face::train_face(&d("cache"), &ConfigSource::Tiny, small_face, &RunOptions::new(d("face"))).unwrap();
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
    let t = Instant::now();
    let dr = distill::train_distill(
        &d("cache"),
        &d("body"),
        &ConfigSource::Tiny,
        |c| c.train.max_steps = steps(DISTILL_STEPS),
        &RunOptions::new(d("distill")),
    )
    .unwrap();
    eprintln!("distill: {} steps, loss {:?} -> {:?}, {:.1} s", dr.steps, dr.first_loss, dr.last_loss, t.elapsed().as_secs_f64());
    let parts = BundleParts { fgd: Some(d("fgd")), distilled: Some(d("distill")), ..BundleParts::new(d("face"), d("body"), d("vq")) };
    assemble(&parts, &d("bundle"), &Device::flex()).unwrap();

    let t = Instant::now();
    let mut ec = EvalConfig::new(vec![d("bundle")], d("beat-new"), d("report"));
    ec.samplers = vec![Sampler::ddim(10, 0.0), Sampler::ddim(2, 0.0), Sampler::Distilled];
    ec.ablate_vqvae = true;
    ec.audio_swapped = true;
    // the networks' own face: the sampled blinks and glances are what no audio decides
    ec.eyes = false;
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
    assert!(md.contains("| - VQVAE · ddim-10 |") && md.contains("| - VQVAE · distilled |"), "the no-fusion ablation rows");

    let full = &row(&report.systems, "UnifiedGesture-F · ddim-10").summary;
    let m = &row(&report.systems, "- VQVAE · ddim-10").summary;
    let other = &row(&report.systems, "other take (out of sync)").summary;
    let mean = &row(&report.systems, "mean pose").summary;
    // The ceiling: the ground truth fed through the model path (with this bundle's FGD encoder)
    // scores exactly the report's "GT vs GT" row, and that row is FGD 0, CCA 1, L2 / LVD 0.
    let (takes, _) = load_split(&d("beat-new"), SplitScheme::Beat, Split::Test, 30.0, None).unwrap();
    let (train, _) = load_split(&d("beat-new"), SplitScheme::Beat, Split::Train, 30.0, Some(ec.pca_takes)).unwrap();
    let train: Vec<_> = train.into_iter().map(|t| t.positions).collect();
    let bundle = Generator::load(&d("bundle")).unwrap();
    let fgd = FgdEncoder::of_bundle(bundle.bundle(), ec.fgd_stride, &Device::flex()).expect("the bundle has an FGD encoder");
    let set = EvalSet::new(takes, &train, Some(Box::new(fgd))).unwrap();
    let (oracle, _) = common::oracle_and_gt_rows(&set);
    common::assert_ceiling(&oracle, row(&report.systems, "GT vs GT"), true);

    // Measured on 2026-12-18 (the test profile, 2 cores: the whole test 275 s, of which face
    // 18 s, body 54 s, VQ-VAE 60 s, distillation 51 s, eval 84 s (distillation 124 s since its
    // teacher runs DDIM-50, 2026-12-18, the whole test 331 s); the VQ-VAE is the tiny preset
    // of 1024 codes and λ 0.005, VqVaeConfig::tiny; with the old preset, 128 codes and λ 0.05,
    // the fused row was FGD 22.4, CCA 0.588, LVD 0.184, L2 0.243). Evaluated on corpus seed 12
    // (voices training never heard). Columns: FGD, PCA-8 velocity CCA global (metrics::cca docs), LVD,
    // face L2, BC (filtered) and BC (plain BEAT form), jerk (GT 6044):
    //
    //   row                                   FGD    PCA8v  LVD    L2     BC     BCraw  jerk
    //   UnifiedGesture-F (fused)              24.9   0.569  0.104  0.179  0.217  0.835   7413
    //   - VQVAE (F̂, B̂ direct)                25.7   0.332  0.086  0.132  0.217  0.823  10492
    //   GT through the VQ-VAE (its ceiling)   14.3   0.975  0.081  0.104  0.172  0.806   9103
    //   fused, audio of another take          24.9   0.114  0.329  0.409  0.243  0.826   7413
    //   - VQVAE, audio of another take        25.7   0.133  0.337  0.433  0.225  0.810  10492
    //   mean pose / mean face                221.0   –      0.270  0.348  0.000  0.000      0
    //   other take (out of sync)               0.0   0.277  0.349  0.457  0.185  0.777   6044
    //
    // (FGD, jerk and diversity pool over the takes, so the audio-replaced rows, a permutation of
    // the same takes' audio, score the same there by construction; the paired metrics are what
    // the audio-sensitivity check reads.) With 500 body steps (the earlier budget) the body did
    // not carry to the new voices: FGD 152 fused / 201 diffusion (0.69× / 0.91× the mean pose's;
    // on the training seed's own voices it had reached 0.29× / 0.41×).
    //
    // Untrained (UNIGESTURE_E2E_UNTRAINED=1: face, body and VQ-VAE 1 step each, FGD encoder
    // trained as above, distillation 1 step), the same run otherwise; 16 of the 21 checks below
    // fail (all but the plain BC and the jerk bound, which guard against jitter, and the three
    // few-step bounds, which compare the student with its own teacher; rerun 2026-12-18):
    //
    //   UnifiedGesture-F (fused)             222.3   0.096  0.271  0.347  0.000  0.843      9
    //   - VQVAE (F̂, B̂ direct)               109.8   0.242  0.309  0.389  0.316  0.821  10857
    //
    // What the table shows, and why the checks are these:
    // - Face: on voices it never heard, the networks' face is 0.38× the mean face's L2 (LVD 0.32×)
    //   and 0.30× the audio-replaced run's: it follows the speech, not the voice; the fused face
    //   0.51× the mean face's (0.70× with the old VQ-VAE preset).
    // - CCA: PCA-8 positions correlate by chance (slow sway, breathing and weight shifts); on
    //   velocities the out-of-sync take drops to 0.28; the fused body reaches 0.57 and falls to
    //   0.11 with another take's audio; the diffusion's own body 0.33, 0.13 with another's.
    // - BC: not asserted above out-of-sync in the filtered form. In this corpus (the synth's
    //   default, reactive gesture timing) the ground truth itself scores about as the out-of-sync
    //   take: the strokes peak 0.25 s after a stressed vowel starts, and the speed minima fall at
    //   rests before strokes and in pauses (synth_ground_truth_is_beat_consistent below: BC
    //   highest with the beats shifted by +0.25 s). The plain form is checked above the
    //   out-of-sync baseline, with the jerk bounded separately (a jittery output scores plain BC
    //   by its many speed minima). The synchronous timing puts the ground truth in sync (GT BC
    //   above out-of-sync); no tiny model learnt it within a test's budget (2026-12-14, this
    //   test's corpus: fused BC 0.18-0.22 against the out-of-sync 0.28, at 500-2000 body steps),
    //   nor the demo's 10000 steps on 88 takes (crates/data synth docs), so the test stays on the
    //   reactive corpus. With 0.4 s of audio look-ahead (`mel+ahead=0.4`, the demo body's
    //   features; crates/features/src/ahead.rs) a demo-size body follows the synchronous timing
    //   (velocity CCA 0.51 against 0.32 without it) and its BC still stays below the out-of-sync
    //   take's (0.228 against 0.246; 2026-12-18).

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
        format!("fused face L2 {l2_f:.4} not well below out-of-sync {l2_o:.4} ({:.2}×; measured 0.39×)", ratio(l2_f, l2_o)),
    );
    check(
        lvd_f < 0.65 * lvd_o,
        format!("fused LVD {lvd_f:.4} not well below out-of-sync {lvd_o:.4} ({:.2}×; measured 0.30×)", ratio(lvd_f, lvd_o)),
    );
    check(
        fgd_f < 0.3 * fgd_mean,
        format!("fused FGD {fgd_f:.2} not well below the mean pose {fgd_mean:.2} ({:.2}×; measured 0.11×)", ratio(fgd_f, fgd_mean)),
    );
    check(
        vcca_f > vcca_o + 0.1,
        format!("fused PCA-8 velocity CCA {vcca_f:.3} not above out-of-sync {vcca_o:.3} + 0.1 (measured 0.569 vs 0.277)"),
    );
    // the fusion's ceiling: the ground truth through the VQ-VAE alone reconstructs the motion
    // (the VQ-VAE of 128 codes and λ 0.05 did not: on the demo corpus its ceiling was FGD 0.18×
    // the mean pose's and face L2 0.64× the mean face's, as bad as the generated face)
    let ceil = &row(&report.systems, "GT through the VQ-VAE").summary;
    let (fgd_c, l2_c, l2_mean) = (v(ceil.fgd, "ceiling FGD"), v(ceil.face_l2, "ceiling L2"), v(mean.face_l2, "mean-face L2"));
    check(
        fgd_c < 0.15 * fgd_mean,
        format!(
            "the VQ-VAE's ceiling FGD {fgd_c:.2} not below 0.15× the mean pose's {fgd_mean:.2} ({:.3}×; measured 0.065×)",
            ratio(fgd_c, fgd_mean)
        ),
    );
    check(
        l2_c < 0.5 * l2_mean,
        format!(
            "the VQ-VAE's ceiling face L2 {l2_c:.4} not below 0.5× the mean face's {l2_mean:.4} ({:.2}×; measured 0.30×)",
            ratio(l2_c, l2_mean)
        ),
    );
    // the networks' own outputs (the "- VQVAE" row: face generator F̂, body diffusion B̂)
    let (l2, lvd) = (v(m.face_l2, "L2"), v(m.lvd, "LVD"));
    let fgd_m = v(m.fgd, "FGD");
    let (bc_raw, bc_raw_o) = (v(m.bc_raw, "plain BC"), v(other.bc_raw, "other plain BC"));
    let (jerk, jerk_gt) = (v(m.jerk, "jerk"), v(m.jerk_gt, "GT jerk"));
    check(l2 < 0.5 * l2_o, format!("face L2 {l2:.4} not well below out-of-sync {l2_o:.4} ({:.2}×; measured 0.29×)", ratio(l2, l2_o)));
    check(lvd < 0.5 * lvd_o, format!("LVD {lvd:.4} not well below out-of-sync {lvd_o:.4} ({:.2}×; measured 0.25×)", ratio(lvd, lvd_o)));
    check(
        fgd_m < 0.3 * fgd_mean,
        format!("FGD {fgd_m:.2} not well below the mean pose {fgd_mean:.2} ({:.2}×; measured 0.12×)", ratio(fgd_m, fgd_mean)),
    );
    check(bc_raw > bc_raw_o, format!("plain BC {bc_raw:.3} not above out-of-sync {bc_raw_o:.3} (measured 0.823 vs 0.777)"));
    check(jerk < 2.0 * jerk_gt, format!("jerk {jerk:.0} not within 2× the ground truth's {jerk_gt:.0} (measured 1.74×)"));
    // New voices (the evaluation corpus' speakers were never heard): the face against the mean
    // face, and the audio-sensitivity check: the same model on the same takes with each take's
    // audio replaced by another take's must lose its sync.
    let sw = &row(&report.systems, "UnifiedGesture-F · ddim-10 (audio of another take)").summary;
    let sw_m = &row(&report.systems, "- VQVAE · ddim-10 (audio of another take)").summary;
    let lvd_mean = v(mean.lvd, "mean-face LVD");
    check(
        l2 < E2E_FACE_VS_MEAN * l2_mean,
        format!("face L2 {l2:.4} not below {E2E_FACE_VS_MEAN}× the mean face's {l2_mean:.4} ({:.2}×; measured 0.38×)", ratio(l2, l2_mean)),
    );
    check(
        lvd < E2E_FACE_VS_MEAN * lvd_mean,
        format!("LVD {lvd:.4} not below {E2E_FACE_VS_MEAN}× the mean face's {lvd_mean:.4} ({:.2}×; measured 0.32×)", ratio(lvd, lvd_mean)),
    );
    check(
        l2_f < 0.85 * l2_mean,
        format!("fused face L2 {l2_f:.4} not below 0.85× the mean face's {l2_mean:.4} ({:.2}×; measured 0.51×)", ratio(l2_f, l2_mean)),
    );
    let (vcca_sw, l2_sw) = (v(sw.cca_pca_vel_global, "swapped velocity CCA"), v(sw_m.face_l2, "swapped L2"));
    let (vcca_m, vcca_sw_m) = (v(m.cca_pca_vel_global, "velocity CCA"), v(sw_m.cca_pca_vel_global, "swapped velocity CCA"));
    check(
        vcca_f > vcca_sw + E2E_SYNC_MARGIN,
        format!("fused PCA-8 velocity CCA {vcca_f:.3} not above the audio-replaced run's {vcca_sw:.3} + {E2E_SYNC_MARGIN} (measured 0.569 vs 0.114)"),
    );
    check(
        vcca_m > vcca_sw_m + 0.15,
        format!("the diffusion's PCA-8 velocity CCA {vcca_m:.3} not above the audio-replaced run's {vcca_sw_m:.3} + 0.15 (measured 0.332 vs 0.133)"),
    );
    check(
        l2 < 0.8 * l2_sw,
        format!("face L2 {l2:.4} not well below the audio-replaced run's {l2_sw:.4} ({:.2}×; measured 0.30×)", ratio(l2, l2_sw)),
    );
    // Few-step sampling: the distilled student (2 network evaluations per chunk) against its
    // teacher's DDIM-10, fused and the diffusion's own.
    let few = &row(&report.systems, "UnifiedGesture-F · distilled").summary;
    let few_m = &row(&report.systems, "- VQVAE · distilled").summary;
    let two = &row(&report.systems, "UnifiedGesture-F · ddim-2").summary;
    let two_m = &row(&report.systems, "- VQVAE · ddim-2").summary;
    let (fgd_few, fgd_few_m) = (v(few.fgd, "distilled FGD"), v(few_m.fgd, "distilled FGD, no fusion"));
    let (fgd_two, fgd_two_m) = (v(two.fgd, "DDIM-2 FGD"), v(two_m.fgd, "DDIM-2 FGD, no fusion"));
    // The tiny preset's student (2 evaluations on trailing steps against the teacher's DDIM-50,
    // 600 steps here). Measured 2026-12-18: FGD 16.0 fused / 19.6 diffusion against DDIM-10's
    // 23.5 / 25.7 (0.68× / 0.76×) and DDIM-2's 21.3 / 24.4; fused velocity CCA 0.637 against
    // DDIM-10's 0.631. Not asserted: the student's own velocity CCA (0.224 against DDIM-10's
    // 0.332, 0.67×) and jerk (29216, 4.8× the ground truth's; fused 7630): its own output is
    // jittery and follows the audio less, and the fusion makes up for both. With the previous
    // preset (DDIM-10 teacher, linspace steps [999, 0]) the student was 1.20× / 1.42× DDIM-10's
    // FGD and 29.8 / 36.5 against DDIM-2's 28.4 / 24.4.
    check(
        fgd_few < E2E_FEW_STEP_RATIO * fgd_f,
        format!(
            "distilled fused FGD {fgd_few:.2} not within {E2E_FEW_STEP_RATIO}× DDIM-10's {fgd_f:.2} ({:.2}×; measured 0.68×)",
            ratio(fgd_few, fgd_f)
        ),
    );
    check(
        fgd_few_m < E2E_FEW_STEP_RATIO * fgd_m,
        format!(
            "distilled FGD {fgd_few_m:.2} not within {E2E_FEW_STEP_RATIO}× DDIM-10's {fgd_m:.2} ({:.2}×; measured 0.76×)",
            ratio(fgd_few_m, fgd_m)
        ),
    );
    eprintln!("DDIM-2 FGD fused {fgd_two:.2}, no fusion {fgd_two_m:.2}");
    let vcca_few = v(few.cca_pca_vel_global, "distilled velocity CCA");
    check(
        vcca_few * E2E_FEW_STEP_RATIO > vcca_f,
        format!("distilled fused velocity CCA {vcca_few:.3} not within 1/{E2E_FEW_STEP_RATIO} of DDIM-10's {vcca_f:.3} (measured 0.637 vs 0.631)"),
    );
    check(
        vcca_few > vcca_sw + E2E_SYNC_MARGIN,
        format!("distilled fused velocity CCA {vcca_few:.3} not above the audio-replaced run's {vcca_sw:.3} + {E2E_SYNC_MARGIN} (measured 0.637)"),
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
    // Default (reactive) timing, measured 2026-12-23: filtered GT 0.159, out-of-sync 0.182,
    // plain 0.786 / 0.765, highest BC at a shift of +0.25 s (beats at rests and in pauses).
    let (g, o, shift) = synth_bc(&SynthRules::default());
    eprintln!("reactive: GT {g:.3}, out-of-sync {o:.3}, best shift {shift:+.2} s\n");
    // The synchronous corpus (`synth --gesture-timing synchronous`: that timing, hold 0.4 s, 45 %
    // stressed, slower speech), measured 2026-12-23: filtered GT 0.371, out-of-sync 0.244 (1.53×;
    // the synchronous timing on the default speech: 0.294 / 0.258, 1.14×), plain 0.884 / 0.858,
    // highest at −0.05 s (0.374; +0.05 s: 0.323).
    let sync = SynthRules::synchronous_corpus();
    assert_eq!(sync.gesture_timing, GestureTiming::Synchronous);
    let (g, o, shift) = synth_bc(&sync);
    assert!(g > o + 0.08 && g > 1.35 * o, "synchronous ground truth BC {g:.3} not clearly above the out-of-sync take's {o:.3}");
    assert!(shift.abs() <= 0.05, "synchronous BC peaks at a shift of {shift:+.2} s, not at 0");
}
