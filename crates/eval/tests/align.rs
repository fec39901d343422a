//! Pairing and alignment of two sets of motion files (what `unigesture metrics` runs).

use std::path::{Path, PathBuf};

use unigesture_eval::align::{common_length, load_pair, pair_files, AlignError};
use unigesture_eval::system::{evaluate_system, EvalContext};
use unigesture_face::{write_beat_json, FaceAnim, ARKIT_51};
use unigesture_motion::{beat_bvh, Bvh};

/// A BEAT-skeleton take of `seconds` at `fps`, the right arm waving with `phase`.
fn write_bvh(path: &Path, seconds: f64, fps: f64, phase: f64) {
    let b = beat_bvh();
    let arm = b.channel_offset(b.joint_index("RightArm").unwrap());
    let frames = (seconds * fps).round() as usize;
    let mut motion = Vec::new();
    for f in 0..frames {
        let t = f as f64 / fps;
        let mut row = b.frame(0).to_vec();
        row[arm] += 30.0 * (3.0 * t + phase).sin();
        row[arm + 1] += 20.0 * (1.7 * t + phase).sin();
        motion.extend(row);
    }
    Bvh { joints: b.joints.clone(), frame_time: 1.0 / fps, frames, motion }.write(path).unwrap();
}

fn write_face(path: &Path, seconds: f64, fps: f64, phase: f64) {
    let frames = (seconds * fps).round() as usize;
    let mut a = FaceAnim::zeros(&ARKIT_51, frames, fps);
    let jaw = a.index_of("jawOpen").unwrap();
    for f in 0..frames {
        a.weights[f * 51 + jaw] = (0.5 + 0.4 * (6.0 * f as f64 / fps + phase).sin()) as f32;
    }
    write_beat_json(path, &a).unwrap();
}

fn p(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

#[test]
fn pairs_by_stem_and_reports_what_is_left_out() {
    let d = tempfile::tempdir().unwrap();
    let (g, q) = (d.path().join("gt"), d.path().join("pred"));
    std::fs::create_dir_all(&g).unwrap();
    std::fs::create_dir_all(&q).unwrap();
    let gt = vec![p(&g, "2_scott_0_1_1.bvh"), p(&g, "2_scott_0_1_1.json"), p(&g, "2_scott_0_2_2.bvh")];
    let pred = vec![p(&q, "2_scott_0_1_1.bvh"), p(&q, "2_scott_0_1_1.json")];
    let (pairs, notes) = pair_files(&gt, &pred, &[]).unwrap();
    assert_eq!(pairs.len(), 1);
    assert_eq!(pairs[0].name, "2_scott_0_1_1");
    assert_eq!(pairs[0].gt.face.as_deref(), Some(gt[1].as_path()));
    assert!(notes.iter().any(|n| n.contains("2_scott_0_2_2") && n.contains("without a prediction")), "{notes:?}");

    let e = pair_files(&gt, &[p(&q, "9_x_0_1_1.bvh")], &[]).unwrap_err();
    assert!(matches!(e, AlignError::NoGroundTruth { .. }) && e.to_string().contains("9_x_0_1_1"), "{e}");
    let e = pair_files(&[p(&g, "a.bvh"), p(&d.path().join("other"), "a.bvh")], &pred, &[]).unwrap_err();
    assert!(matches!(e, AlignError::Duplicate { .. }) && e.to_string().contains("other"), "{e}");
    let e = pair_files(&[p(&g, "a.fbx")], &pred, &[]).unwrap_err();
    assert!(matches!(e, AlignError::UnknownKind(_)), "{e}");
    // body on one side only: the body stream is dropped with a note
    let (pairs, notes) = pair_files(&[p(&g, "t.bvh"), p(&g, "t.json")], &[p(&q, "t.json")], &[]).unwrap();
    assert!(pairs[0].gt.body.is_none() && pairs[0].gt.face.is_some());
    assert!(notes.iter().any(|n| n.contains("body only on one side")));
}

#[test]
fn common_length_trims_within_tolerance_and_refuses_beyond() {
    let (a, b) = (Path::new("gt/a.bvh"), Path::new("pred/a.bvh"));
    assert_eq!(common_length("a", &[(a, 60), (b, 60)], 5).unwrap(), (60, None));
    let (n, note) = common_length("a", &[(a, 60), (b, 64)], 5).unwrap();
    assert_eq!(n, 60);
    assert!(note.unwrap().contains("trimmed to 60"));
    let e = common_length("a", &[(a, 60), (b, 90)], 5).unwrap_err().to_string();
    assert!(e.contains("gt/a.bvh") && e.contains("pred/a.bvh") && e.contains("30 frames"), "{e}");
}

#[test]
fn loads_resamples_and_scores_real_files() {
    let d = tempfile::tempdir().unwrap();
    let (g, q) = (d.path().join("gt"), d.path().join("pred"));
    std::fs::create_dir_all(&g).unwrap();
    std::fs::create_dir_all(&q).unwrap();
    // GT at 120 fps (BEAT's capture rate) and 60 fps face; prediction at 30 fps, 0.1 s longer.
    write_bvh(&p(&g, "1_wayne_0_1_1.bvh"), 3.0, 120.0, 0.0);
    write_face(&p(&g, "1_wayne_0_1_1.json"), 3.0, 60.0, 0.0);
    write_bvh(&p(&q, "1_wayne_0_1_1.bvh"), 3.1, 30.0, 0.0);
    write_face(&p(&q, "1_wayne_0_1_1.json"), 3.1, 30.0, 0.0);
    let gt = vec![p(&g, "1_wayne_0_1_1.bvh"), p(&g, "1_wayne_0_1_1.json")];
    let pred = vec![p(&q, "1_wayne_0_1_1.bvh"), p(&q, "1_wayne_0_1_1.json")];
    let (pairs, _) = pair_files(&gt, &pred, &[]).unwrap();
    let mut notes = Vec::new();
    let l = load_pair(&pairs[0], 15, &mut notes).unwrap();
    assert!(notes.iter().any(|n| n.contains("trimmed to 90")), "{notes:?}");
    let (gb, pb) = (l.gt.body.as_ref().unwrap(), l.pred.body.as_ref().unwrap());
    assert_eq!((gb.frames(), pb.frames(), gb.dim, gb.fps), (90, 90, 225, 30.0));
    assert_eq!(l.gt.face.as_ref().unwrap().frames(), 90);
    assert_eq!(l.gt.speaker, "1_wayne");
    // the same motion sampled at two rates: near-identical after alignment
    let row = evaluate_system("same", std::slice::from_ref(&l.gt), std::slice::from_ref(&l.pred), &EvalContext::default()).unwrap();
    // (the face crate's 60 → 30 fps conversion shifts by up to half a 60 fps frame: LVD ≈ 0.0125 here)
    assert!(row.lvd.unwrap() < 0.03 && row.cca_global.unwrap() > 0.999, "{row:?}");

    // a prediction 2 s longer is refused, naming both files
    write_bvh(&p(&q, "1_wayne_0_1_1.bvh"), 5.0, 30.0, 0.0);
    let e = load_pair(&pairs[0], 15, &mut notes).unwrap_err().to_string();
    assert!(e.contains("gt/1_wayne_0_1_1.bvh") && e.contains("pred/1_wayne_0_1_1.bvh"), "{e}");
    // unreadable file: error names it
    std::fs::write(p(&q, "1_wayne_0_1_1.bvh"), "HIERARCHY\nnonsense").unwrap();
    let e = load_pair(&pairs[0], 15, &mut notes).unwrap_err().to_string();
    assert!(e.contains("pred/1_wayne_0_1_1.bvh"), "{e}");
}
