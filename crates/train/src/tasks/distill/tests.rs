use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Distribution, TensorData};
use rand::SeedableRng;
use unigesture_models::body::{BodyDenoiserConfig, GlobalAttention};

use super::*;
use crate::tasks::body::PrevWindow;

/// The tiny preset with small data dimensions (3 styles), no dropout, for fast tests.
fn test_config() -> BodyDenoiserConfig {
    BodyDenoiserConfig::tiny()
        .with_pose_dim(12)
        .with_audio_dim(6)
        .with_n_styles(3)
        .with_global_attention(GlobalAttention::TransformerXl)
        .with_dropout(0.0)
}

fn steps(teacher: usize, student: usize, w1: f64) -> DistillTrainConfig {
    DistillTrainConfig { teacher_steps: teacher, student_steps: student, first_step_weight: w1, ..DistillTrainConfig::tiny() }
}

/// Smooth window pairs `x[f, k] = sin(0.25 f + 0.7 k + 1.3 b)` with random audio and a previous
/// window `N − N_seed` frames earlier.
fn batch(cfg: &BodyDenoiserConfig, b: usize, device: &Device) -> BodyBatch {
    let (n, ns, d) = (cfg.chunk_len, cfg.n_seed, cfg.pose_dim);
    let stride = n - ns;
    let mut v = Vec::with_capacity(b * (n + stride) * d);
    for i in 0..b {
        for f in 0..n + stride {
            for k in 0..d {
                v.push((0.25 * f as f32 + 0.7 * k as f32 + 1.3 * i as f32).sin());
            }
        }
    }
    let whole = Tensor::<3>::from_data(TensorData::new(v, [b, n + stride, d]), device);
    let audio = Tensor::<3>::random([b, n + stride, cfg.audio_dim], Distribution::Normal(0.0, 1.0), device);
    let prev_m = whole.clone().slice_dim(1, 0..n);
    let motion = whole.slice_dim(1, stride..stride + n);
    let style_v: Vec<f32> = (0..b * 3).map(|i| if i % 3 == (i / 3) % 3 { 1.0 } else { 0.0 }).collect();
    BodyBatch {
        seed: motion.clone().slice_dim(1, 0..ns),
        style: Tensor::<2>::from_data(TensorData::new(style_v, [b, 3]), device),
        audio: audio.clone().slice_dim(1, stride..stride + n),
        prev: Some(PrevWindow { seed: prev_m.clone().slice_dim(1, 0..ns), motion: prev_m, audio: audio.slice_dim(1, 0..n) }),
        motion,
    }
}

/// The objective is a function of the rng seed (mask, `x_T`): same seed, same loss, gradients
/// and target; another seed, another draw.
#[test]
fn distill_loss_is_deterministic_for_a_seed() {
    let device = Device::flex().autodiff();
    let cfg = test_config();
    let student = cfg.init(&device);
    let teacher = Teacher::new(cfg.init(&Device::flex()));
    let cpu = teacher.cpu.as_ref().expect("flex weights give the CPU engine");
    let d = GaussianDiffusion::cosine(1000);
    let b = batch(&cfg, 3, &device);
    let c = steps(10, 2, 0.5);
    let run = |seed: u64| {
        let out = distill_loss(&student, cpu, &d, &c, &b, &mut ChaCha8Rng::seed_from_u64(seed));
        let v: f32 = out.loss.clone().into_scalar();
        let g = student.out.weight.grad(&out.loss.backward()).unwrap();
        (v, g, out.mask, out.target)
    };
    let (a, ga, ma, ta) = run(3);
    let (a2, ga2, ma2, ta2) = run(3);
    assert_eq!((a, &ma), (a2, &ma2));
    assert_eq!((ga - ga2).abs().max().into_scalar::<f32>(), 0.0);
    assert_eq!((ta.clone() - ta2).abs().max().into_scalar::<f32>(), 0.0);
    let (c4, _, _, t4) = run(4);
    assert!(c4 != a);
    assert!((ta - t4).abs().max().into_scalar::<f32>() > 1e-3);
}

/// A student that is the teacher, sampling with the teacher's own steps, matches it: the loss is
/// float rounding (CPU engine against burn's ops). With fewer student steps, or as many placed
/// otherwise (the presets' trailing steps), it is not.
#[test]
fn a_student_equal_to_the_teacher_with_k_equal_n_has_zero_loss() {
    let device = Device::flex().autodiff();
    let cfg = test_config();
    let student = cfg.init(&device);
    let teacher = Teacher::new(student.valid());
    let cpu = teacher.cpu.as_ref().expect("flex weights give the CPU engine");
    let d = GaussianDiffusion::cosine(1000);
    let b = batch(&cfg, 4, &device);
    // The teacher's steps are evenly respaced; the student's the same only with that spacing.
    let linspace = |c: DistillTrainConfig| DistillTrainConfig { student_spacing: Spacing::Linspace, ..c };
    let same = distill_loss(&student, cpu, &d, &linspace(steps(4, 4, 0.0)), &b, &mut ChaCha8Rng::seed_from_u64(1));
    let trailing = distill_loss(&student, cpu, &d, &steps(4, 4, 0.0), &b, &mut ChaCha8Rng::seed_from_u64(1));
    let fewer = distill_loss(&student, cpu, &d, &linspace(steps(4, 1, 0.0)), &b, &mut ChaCha8Rng::seed_from_u64(1));
    let (l_same, l_trailing, l_fewer): (f32, f32, f32) = (same.loss.into_scalar(), trailing.loss.into_scalar(), fewer.loss.into_scalar());
    eprintln!("K = N: {l_same:.3e}; K = N on trailing steps: {l_trailing:.3e}; K = 1, N = 4: {l_fewer:.3e}");
    assert!(l_same < 1e-9, "K = N loss {l_same}");
    assert!(l_trailing > 1e-4, "K = N on other steps: loss {l_trailing}");
    assert!(l_fewer > 1e-4, "K < N loss {l_fewer}");
}

/// Learning test: the student (initialised as the teacher, a random network) trained 200 steps
/// on one batch brings its 2-step sample closer to the teacher's 10-step sample on a fixed
/// evaluation draw: measured 0.0057 -> 0.0002 (38×); asserted 10×.
#[test]
fn distillation_brings_the_few_step_sample_to_the_teacher() {
    let device = Device::flex().autodiff();
    device.seed(2);
    let cfg = test_config().with_cond_mask_prob(0.0);
    let mut student = cfg.init(&device);
    let teacher = Teacher::new(student.valid());
    let cpu = teacher.cpu.as_ref().expect("flex weights give the CPU engine");
    let d = GaussianDiffusion::cosine(1000);
    let b = batch(&cfg, 4, &device);
    let c = steps(10, 2, 0.0);
    let eval = |m: &BodyDenoiser| -> f32 {
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        (0..4).map(|_| distill_loss(m, cpu, &d, &c, &b, &mut rng).final_loss).sum::<f32>() / 4.0
    };
    let before = eval(&student);
    let mut opt = AdamWConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for _ in 0..200 {
        let out = distill_loss(&student, cpu, &d, &c, &b, &mut rng);
        let grads = GradientsParams::from_grads(out.loss.backward(), &student);
        student = opt.step(1e-3, student, grads);
    }
    let after = eval(&student);
    eprintln!("distill: 2-step vs 10-step Huber {before:.4} -> {after:.4} ({:.1}x)", before / after);
    assert!(after * 10.0 <= before, "loss fell only from {before} to {after}");
}

/// `velocity_weight`: the loss grows by exactly `w_v · Huber(Δx^(K), Δx̃0)` of the returned
/// sample and target (the same draw), and a student whose sample is the target plus a constant
/// offset (the same velocity) pays nothing for it in that term.
#[test]
fn the_velocity_term_is_the_huber_loss_of_frame_differences() {
    let device = Device::flex();
    let cfg = test_config();
    let student = cfg.init(&device);
    let teacher = Teacher::new(cfg.init(&device));
    let cpu = teacher.cpu.as_ref().expect("flex weights give the CPU engine");
    let d = GaussianDiffusion::cosine(1000);
    let b = batch(&cfg, 3, &device);
    let run = |w: f64| {
        let c = DistillTrainConfig { velocity_weight: w, ..steps(10, 2, 0.0) };
        distill_loss(&student, cpu, &d, &c, &b, &mut ChaCha8Rng::seed_from_u64(5))
    };
    let (plain, with_v) = (run(0.0), run(2.0));
    let vel = huber_loss(frame_diff(plain.student.clone()), frame_diff(plain.target.clone())).into_scalar::<f32>();
    let (l0, l2): (f32, f32) = (plain.loss.into_scalar(), with_v.loss.into_scalar());
    assert!(vel > 1e-4, "a random student's velocity differs from the teacher's ({vel})");
    assert!((l2 - l0 - 2.0 * vel).abs() <= 1e-6 * l2.max(1.0), "loss {l0} -> {l2}, velocity term {vel}");
    let shifted = plain.target.clone().add_scalar(0.3);
    assert!(huber_loss(frame_diff(shifted), frame_diff(plain.target)).into_scalar::<f32>() < 1e-12);
    let e = DistillTrainConfig { velocity_weight: f64::NAN, ..steps(10, 2, 0.0) }.check("tiny", 1000).unwrap_err().to_string();
    assert!(e.contains("velocity_weight"), "{e}");
}

#[test]
fn steps_outside_the_schedule_are_refused() {
    let e = steps(0, 2, 0.0).check("tiny", 1000).unwrap_err().to_string();
    assert!(e.contains("teacher_steps = 0"), "{e}");
    let e = steps(50, 1001, 0.0).check("tiny", 1000).unwrap_err().to_string();
    assert!(e.contains("student_steps = 1001") && e.contains("1..=1000"), "{e}");
    let e = steps(50, 2, -1.0).check("tiny", 1000).unwrap_err().to_string();
    assert!(e.contains("first_step_weight"), "{e}");
    steps(1000, 1, 0.0).check("tiny", 1000).unwrap();
}

/// `student_dropout`: a network built with dropout 0.5 gives another output on every training
/// forward pass; with its dropout set to 0 the pass is deterministic and equals the inference
/// view, and the config it saves is unchanged.
#[test]
fn with_dropout_sets_the_layers_and_keeps_the_config() {
    let device = Device::flex().autodiff();
    let cfg = test_config().with_dropout(0.5);
    let model = cfg.init(&device);
    let b = batch(&cfg, 2, &device);
    let cond = BodyCond::new(b.seed.clone(), b.style.clone(), b.audio.clone());
    let x = Tensor::<3>::random([2, cfg.chunk_len, cfg.pose_dim], Distribution::Normal(0.0, 1.0), &device);
    let run = |m: &BodyDenoiser| m.forward(x.clone(), &[500, 500], &cond).x0;
    let diff = |a: Tensor<3>, b: Tensor<3>| (a - b).abs().max().into_scalar::<f32>();
    assert!(diff(run(&model), run(&model)) > 1e-4, "dropout 0.5 draws masks");
    let off = with_dropout(model.clone(), 0.0);
    assert_eq!(diff(run(&off), run(&off)), 0.0);
    let plain = off.valid().forward(x.clone().inner(), &[500, 500], &BodyCond::new(b.seed.inner(), b.style.inner(), b.audio.inner())).x0;
    assert!(diff(run(&off), Tensor::from_inner(plain)) < 1e-5);
    assert_eq!(off.config(), &cfg);
}

/// `teacher_audio_guidance`: the teacher's target is its audio-guided sample. Samples whose
/// condition keeps the audio get another target than the plain teacher's; samples whose mask
/// already drops the audio have `c = c without audio`, so their guided target is the plain one
/// (float rounding). λ = 0 is the plain teacher exactly.
#[test]
fn an_audio_guided_teacher_changes_the_targets_that_keep_their_audio() {
    let cfg = test_config().with_audio_mask_prob(Some(0.3));
    let device = Device::flex();
    device.seed(5);
    let teacher = Teacher::new(cfg.init(&device));
    let cpu = teacher.cpu.as_ref().expect("flex weights give the CPU engine");
    let d = GaussianDiffusion::cosine(1000);
    let b = batch(&cfg, 4, &device);
    let mask = CondMask {
        drop_seed: vec![false, true, false, false],
        drop_style: vec![false, true, false, true],
        drop_audio: vec![false, false, true, true],
    };
    let x_t = gaussian(b.motion.dims(), &mut ChaCha8Rng::seed_from_u64(3), &device);
    let target = |l: f64| teacher_sample(cpu, &d, 4, l, &b, &mask, x_t.clone());
    let (plain, zero, guided) = (target(0.0), target(0.0), target(1.5));
    assert_eq!((plain.clone() - zero).abs().max().into_scalar::<f32>(), 0.0);
    for i in 0..4 {
        let diff: f32 = (plain.clone().slice_dim(0, i..i + 1) - guided.clone().slice_dim(0, i..i + 1)).abs().max().into_scalar();
        eprintln!("sample {i} (drops audio: {}): guided − plain max |Δ| {diff:.2e}", mask.drop_audio[i]);
        if mask.drop_audio[i] {
            assert!(diff < 1e-4, "sample {i} drops its audio, yet its guided target moved by {diff}");
        } else {
            assert!(diff > 1e-2, "sample {i} keeps its audio, yet guidance moved its target by only {diff}");
        }
    }
}

/// A guided teacher must have learnt the audio-free prediction; guidance must be finite, ≥ 0.
#[test]
fn teacher_audio_guidance_is_checked() {
    for bad in [-0.5, f64::NAN, f64::INFINITY] {
        let c = DistillTrainConfig { teacher_audio_guidance: bad, ..DistillTrainConfig::tiny() };
        let e = c.check("test", 1000).unwrap_err().to_string();
        assert!(e.contains("teacher_audio_guidance"), "{e}");
    }
    assert!(DistillTrainConfig { teacher_audio_guidance: 0.5, ..DistillTrainConfig::tiny() }.check("test", 1000).is_ok());
}
