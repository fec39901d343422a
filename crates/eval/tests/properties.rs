//! Properties the metrics must have whatever the reference says.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unigesture_eval::baselines::{baseline, speaker_of, Baseline, TakeData};
use unigesture_eval::metrics::*;
use unigesture_eval::system::{evaluate_comparison, evaluate_system, format_table, EvalContext, LatentEncoder};

fn random_seq(rng: &mut ChaCha8Rng, frames: usize, dim: usize) -> Seq {
    Seq::new(30.0, dim, (0..frames * dim).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect()).unwrap()
}

/// Smooth joint motion: each coordinate a sum of two sines with random phases.
fn smooth_motion(rng: &mut ChaCha8Rng, frames: usize, joints: usize) -> Seq {
    let params: Vec<[f64; 4]> = (0..3 * joints)
        .map(|_| [rng.random::<f64>() * 2.0 + 0.3, rng.random::<f64>() * 6.0, rng.random::<f64>() * 3.0 + 1.0, rng.random::<f64>() * 6.0])
        .collect();
    let mut data = Vec::new();
    for t in 0..frames {
        let s = t as f64 / 30.0;
        for p in &params {
            data.push(10.0 * (p[0] * s + p[1]).sin() + 3.0 * (p[2] * s + p[3]).sin());
        }
    }
    Seq::new(30.0, 3 * joints, data).unwrap()
}

#[test]
fn frechet_of_identical_sets_is_zero_and_grows_with_shift() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x = random_seq(&mut rng, 200, 8);
    let fd0 = frechet_from_latents(&x.data, &x.data, 8).unwrap();
    assert!(fd0.abs() < 1e-9, "FD(x, x) = {fd0}");
    let shifted: Vec<f64> = x.data.iter().map(|v| v + 0.5).collect();
    let fd1 = frechet_from_latents(&x.data, &shifted, 8).unwrap();
    assert!((fd1 - 8.0 * 0.25).abs() < 1e-9, "a mean shift of 0.5 in 8 dims adds 2.0, got {fd1}");
    assert!(frechet_from_latents(&x.data[..8], &x.data, 8).is_err(), "one vector has no covariance");
}

#[test]
fn cca_of_a_sequence_with_itself_is_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let x = smooth_motion(&mut rng, 120, 4);
    let c = cca_first(&x.data, x.dim, &x.data, x.dim).unwrap();
    assert!((c - 1.0).abs() < 1e-9, "CCA(x, x) = {c}");
    let y = random_seq(&mut rng, 120, 12);
    let r = cca_first(&y.data, 12, &x.data, 12).unwrap();
    assert!(r < 0.9, "unrelated sequences: {r}");
    let s = cca_per_sequence(&[x.clone(), x.clone()], &[x.clone(), x]).unwrap();
    assert!((s.mean - 1.0).abs() < 1e-9 && s.std < 1e-9);
}

/// Three smoothed random walks (AR(1), 0.95) mixed into 5 joints' coordinates.
fn ar_motion(rng: &mut ChaCha8Rng, frames: usize, mix: &[f64]) -> Seq {
    let mut z = [0.0f64; 3];
    let mut data = Vec::new();
    for _ in 0..frames {
        for v in &mut z {
            *v = 0.95 * *v + rng.random::<f64>() - 0.5;
        }
        for c in 0..15 {
            data.push((0..3).map(|k| mix[c * 3 + k] * z[k]).sum());
        }
    }
    Seq::new(30.0, 15, data).unwrap()
}

#[test]
fn pca_cca_tells_sync_from_reversal() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mix: Vec<f64> = (0..3 * 15).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
    let train = ar_motion(&mut rng, 600, &mix);
    let real = ar_motion(&mut rng, 240, &mix);
    let pca = Pca::fit(&[train], 4).unwrap();
    let mut rev = Vec::new();
    for t in (0..real.frames()).rev() {
        rev.extend_from_slice(real.row(t));
    }
    let rev = Seq::new(30.0, real.dim, rev).unwrap();
    let noisy = Seq::new(30.0, real.dim, real.data.iter().map(|v| v + 0.5 * (rng.random::<f64>() - 0.5)).collect()).unwrap();
    let p = |s: &Seq| pca.project(s).unwrap();
    let sync = cca_global(&[p(&noisy)], &[p(&real)]).unwrap();
    let reversed = cca_global(&[p(&rev)], &[p(&real)]).unwrap();
    assert!(sync > 0.95 && reversed < sync - 0.1, "sync {sync}, reversed {reversed}");
}

#[test]
fn face_distances_of_identical_are_zero() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let f = random_seq(&mut rng, 40, 51);
    assert_eq!(lvd(&f, &f).unwrap(), 0.0);
    assert_eq!(face_l2(&f, &f).unwrap(), 0.0);
    assert_eq!(lvd_velocity(&f, &f).unwrap(), 0.0);
    let g = random_seq(&mut rng, 40, 51);
    assert!(lvd(&g, &f).unwrap() > 0.0 && face_l2(&g, &f).unwrap() > lvd(&g, &f).unwrap());
    assert!(lvd(&f.truncated(30), &f).is_err());
    assert!(lvd(&random_seq(&mut rng, 40, 50), &random_seq(&mut rng, 40, 50)).is_err());
}

/// Motion whose speed dips to zero at chosen times.
fn motion_with_pauses(pauses: &[f64], frames: usize) -> Seq {
    let mut data = Vec::new();
    let mut x = 0.0;
    for t in 0..frames {
        let s = t as f64 / 30.0;
        let d = pauses.iter().map(|p| (s - p).abs()).fold(f64::INFINITY, f64::min);
        x += (d * 4.0).min(1.0); // speed ∝ distance to the nearest pause
        data.extend_from_slice(&[x, 0.5 * x, 0.0]);
    }
    Seq::new(30.0, 3, data).unwrap()
}

#[test]
fn bc_of_motion_pausing_at_onsets_beats_shuffled() {
    let onsets = [0.8, 1.9, 3.1, 4.0, 5.3, 6.6, 7.5, 8.9];
    let aligned = motion_with_pauses(&onsets, 300);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let shuffled: Vec<f64> = onsets.iter().map(|_| rng.random::<f64>() * 9.5).collect();
    let other = motion_with_pauses(&shuffled, 300);
    let p = BeatParams::default();
    let bc_a = beat_consistency(&onsets, &motion_beats(&aligned, p.order).unwrap(), p.sigma_s).unwrap();
    let bc_s = beat_consistency(&onsets, &motion_beats(&other, p.order).unwrap(), p.sigma_s).unwrap();
    assert!(bc_a > 0.95 && bc_a > bc_s + 0.1, "aligned {bc_a}, shuffled {bc_s}");
    assert!(beat_consistency(&[], &[1.0], 0.3).is_err());
    assert_eq!(beat_consistency(&[1.0], &[], 0.3).unwrap(), 0.0);
}

/// The plain BC rewards jitter (every speed minimum of noise is a beat, and dense beats lie near
/// every onset); the filtered form (smoothed speed, speed threshold, σ 0.1 s) does not, and it
/// still tells aligned from shuffled pauses.
#[test]
fn filtered_bc_does_not_reward_jitter() {
    let onsets = [0.8, 1.9, 3.1, 4.0, 5.3, 6.6, 7.5, 8.9];
    let half: Vec<f64> = onsets.iter().step_by(2).cloned().collect();
    // pauses at every other onset only; speed rises linearly away from a pause (no plateau)
    let peaked = |pauses: &[f64]| {
        let mut x = 0.0;
        let data: Vec<f64> = (0..300)
            .flat_map(|t| {
                let s = t as f64 / 30.0;
                x += pauses.iter().map(|p| (s - p).abs()).fold(f64::INFINITY, f64::min) * 2.0;
                [x, 0.5 * x, 0.0]
            })
            .collect();
        Seq::new(30.0, 3, data).unwrap()
    };
    let clean = peaked(&half);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let jitter = |s: &Seq, amp: f64, rng: &mut ChaCha8Rng| {
        Seq::new(s.fps, s.dim, s.data.iter().map(|v| v + amp * (rng.random::<f64>() - 0.5)).collect()).unwrap()
    };
    let noisy = jitter(&clean, 1.5, &mut rng);
    let p = BeatParams::default();
    let raw = |m: &Seq| beat_consistency(&onsets, &motion_beats(m, p.order).unwrap(), p.sigma_s).unwrap();
    let mean_speed = |m: &Seq| {
        let v = joint_speed(m).unwrap();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let ref_speed = mean_speed(&clean);
    let filt_with = |m: &Seq, r: f64| beat_consistency(&onsets, &motion_beats_filtered(m, &p, r).unwrap(), p.filtered_sigma_s).unwrap();
    let filt = |m: &Seq| filt_with(m, ref_speed);
    let (rc, rn, fc, fn_) = (raw(&clean), raw(&noisy), filt(&clean), filt(&noisy));
    println!("plain BC clean {rc:.3} jittered {rn:.3}; filtered clean {fc:.3} jittered {fn_:.3}");
    assert!(rn > rc + 0.1, "plain BC rewards jitter: clean {rc}, jittered {rn}");
    assert!(fn_ <= fc + 0.02, "filtered BC must not: clean {fc}, jittered {fn_}");
    let aligned = peaked(&onsets);
    let shuffled: Vec<f64> = onsets.iter().map(|_| rng.random::<f64>() * 9.5).collect();
    let other = peaked(&shuffled);
    let (fa, fs) = (filt(&aligned), filt(&other));
    assert!(fa > 0.9 && fa > fs + 0.2, "aligned {fa}, shuffled {fs}");
    // a body at rest has no beats: the threshold drops the minima of a still pose's round-off
    let still = Seq::new(30.0, 3, (0..300).flat_map(|t| [1e-9 * (t % 3) as f64, 0.0, 0.0]).collect()).unwrap();
    assert!(motion_beats_filtered(&still, &p, ref_speed).unwrap().is_empty());
    // The report's beats/s: the filtered beats BC counted, per second (the reference speed is
    // the ground truth's), 0 for a body at rest.
    let take = |body: &Seq| TakeData {
        name: "t".into(),
        speaker: "1".into(),
        body: Some(body.clone()),
        face: None,
        onsets: Some(onsets.to_vec()),
    };
    let row = |pred: &Seq| evaluate_system("x", &[take(&aligned)], &[take(pred)], &EvalContext::default()).unwrap();
    let gt_speed = mean_speed(&aligned);
    let n = motion_beats_filtered(&aligned, &p, gt_speed).unwrap().len();
    assert!(n >= onsets.len() / 2, "{n} beats");
    let r = row(&aligned);
    assert_eq!(r.beat_rate, Some(n as f64 / (aligned.frames() as f64 / 30.0)));
    assert_eq!(r.bc, Some(filt_with(&aligned, gt_speed)));
    let still = Seq::new(30.0, 3, vec![0.0; aligned.frames() * 3]).unwrap();
    assert_eq!(row(&still).beat_rate, Some(0.0));
}

#[test]
fn jerk_of_linear_motion_is_zero_and_scales_with_fps_cubed() {
    let lin = Seq::new(30.0, 3, (0..20).flat_map(|t| [t as f64, 2.0 * t as f64, 5.0]).collect()).unwrap();
    assert!(jerk(&lin).unwrap().abs() < 1e-9);
    let cubic: Vec<f64> = (0..20).flat_map(|t| [(t as f64).powi(3), 0.0, 0.0]).collect();
    let a = jerk(&Seq::new(30.0, 3, cubic.clone()).unwrap()).unwrap();
    let b = jerk(&Seq::new(60.0, 3, cubic).unwrap()).unwrap();
    assert!((a - 6.0 * 27000.0).abs() < 1e-6 && (b / a - 8.0).abs() < 1e-9);
    assert!(jerk(&lin.truncated(3)).is_err());
}

#[test]
fn l1_diversity_is_zero_for_copies() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let x = random_seq(&mut rng, 20, 6);
    assert_eq!(l1_div_pairwise(&[x.clone(), x.clone()]).unwrap(), 0.0);
    let y = random_seq(&mut rng, 25, 6);
    assert!(l1_div_pairwise(&[x.clone(), y.clone()]).unwrap() > 0.1);
    assert!(l1_div_from_mean(&[x, y]).unwrap() > 0.1);
}

fn gt_takes(rng: &mut ChaCha8Rng) -> Vec<TakeData> {
    ["2_scott_0_1_1", "2_scott_0_2_2", "2_scott_0_3_3", "4_lawrence_0_1_1", "4_lawrence_0_2_2"]
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let frames = 150 + 10 * i;
            let face =
                Seq::new(30.0, 51, smooth_motion(rng, frames, 17).data.iter().map(|v| (v / 26.0 + 0.5).clamp(0.0, 1.0)).collect()).unwrap();
            TakeData {
                name: n.to_string(),
                speaker: speaker_of(n),
                body: Some(smooth_motion(rng, frames, 6)),
                face: Some(face),
                onsets: Some(vec![0.5, 1.5, 2.5, 3.5]),
            }
        })
        .collect()
}

/// An "encoder" that maps each frame to its first 4 coordinates (a latent per frame).
struct First4;
impl LatentEncoder for First4 {
    fn latent_dim(&self) -> usize {
        4
    }
    fn encode(&self, p: &Seq) -> Result<Vec<f64>, unigesture_eval::system::EncodeError> {
        Ok((0..p.frames()).flat_map(|t| p.row(t)[..4].to_vec()).collect())
    }
}

#[test]
fn baselines_order_the_metrics_as_expected() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let gt = gt_takes(&mut rng);
    assert_eq!(speaker_of("2_scott_0_1_1"), "2_scott");
    let train: Vec<Seq> = gt.iter().map(|t| t.body.clone().unwrap()).collect();
    let pca = Pca::fit(&train, 8).unwrap();
    let ctx = EvalContext { pca: Some(&pca), beat: BeatParams::default(), fgd: Some(&First4) };
    let rows: Vec<_> = Baseline::ALL.iter().map(|&b| evaluate_comparison(&baseline(b, &gt, 9).unwrap(), &ctx).unwrap()).collect();
    println!("{}", format_table(&rows));
    let (gtr, mean, other, rev, noise) = (&rows[0], &rows[1], &rows[2], &rows[3], &rows[4]);
    assert!(gtr.fgd.unwrap().abs() < 1e-9 && (gtr.cca_global.unwrap() - 1.0).abs() < 1e-9);
    assert_eq!(gtr.lvd, Some(0.0));
    assert!(mean.fgd.unwrap() > 1.0 && noise.fgd.unwrap() < mean.fgd.unwrap());
    assert!(mean.cca_global.is_none(), "mean pose has no variance: {:?}", mean.notes);
    for r in [other, rev, noise] {
        assert!(r.lvd.unwrap() > 0.01 && r.cca_pca_global.unwrap() < 0.99, "{}: {:?}", r.system, r);
    }
    assert!(noise.jerk.unwrap() > 10.0 * gtr.jerk.unwrap());
    assert_eq!(other.takes, 5);
    // the same seed gives the same noise
    assert_eq!(baseline(Baseline::Noise, &gt, 9).unwrap(), baseline(Baseline::Noise, &gt, 9).unwrap());
    assert_ne!(baseline(Baseline::Noise, &gt, 9).unwrap(), baseline(Baseline::Noise, &gt, 10).unwrap());
    // a lone speaker has no out-of-sync partner
    let lone = baseline(Baseline::OtherTake, &gt[..4], 0).unwrap();
    assert_eq!(lone.gt.len(), 3);
    assert!(lone.notes[0].contains("4_lawrence"));
    let json = serde_json::to_string(&rows[0]).unwrap();
    assert!(json.contains("\"cca_global\""));
}
