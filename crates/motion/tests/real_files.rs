//! Real files: the BEAT skeleton and the CMU / Boxing BVHs of Debian's `assimp-testmodels`
//! (ZYX and ZXY orders), checked against an independent reference (PyPI `bvh` parser +
//! scipy rotations, `scripts/motion_fixtures.py` → `tests/fixtures/reference_fk.json`).
//! Absent files follow the workspace's skip rule (crates/testkit: SKIP, or a failure under CI).

use unigesture_motion::bvh::{Bvh, BvhWarningKind};
use unigesture_motion::skeleton::{Skeleton, BEAT_SKELETON_BVH};
use unigesture_motion::BodyMotion;

fn reference() -> Vec<serde_json::Value> {
    let text = include_str!("fixtures/reference_fk.json");
    serde_json::from_str(text).expect("fixture parses")
}

fn load(entry: &serde_json::Value) -> Option<(Bvh, Vec<unigesture_motion::BvhWarning>)> {
    let label = entry["label"].as_str().unwrap();
    if label == "assets/beat_skeleton.bvh" {
        return Some(Bvh::parse(BEAT_SKELETON_BVH, label).unwrap());
    }
    let path = unigesture_testkit::file(entry["path"].as_str().unwrap(), "apt-get install assimp-testmodels")?;
    Some(Bvh::read(&path).unwrap_or_else(|e| panic!("{label}: {e}")))
}

#[test]
fn matches_independent_parser_and_fk() {
    let mut checked = 0;
    for entry in reference() {
        let label = entry["label"].as_str().unwrap();
        let Some((bvh, warnings)) = load(&entry) else { continue };
        let names: Vec<&str> = entry["names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert_eq!(bvh.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>(), names, "{label}");
        for (i, j) in bvh.joints.iter().enumerate() {
            assert_eq!(j.parent, entry["parents"][i].as_u64().map(|p| p as usize), "{label} {}", j.name);
            let ch: Vec<&str> = entry["channels"][i].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
            assert_eq!(j.channels.iter().map(|c| c.name()).collect::<Vec<_>>(), ch);
            for k in 0..3 {
                assert_eq!(j.offset[k], entry["offsets"][i][k].as_f64().unwrap());
            }
        }
        let rows = entry["rows"].as_u64().unwrap() as usize;
        let declared = entry["declared_frames"].as_u64().unwrap() as usize;
        assert_eq!(bvh.frames, rows, "{label}: rows present");
        if rows != declared {
            assert!(
                warnings.iter().any(|w| w.kind == BvhWarningKind::FrameCountMismatch { declared, found: rows }),
                "{label}: {warnings:?}"
            );
            eprintln!("{label}: {}", warnings[0]);
        } else {
            assert!(warnings.is_empty(), "{label}: {warnings:?}");
        }
        assert!((bvh.frame_time - entry["frame_time"].as_f64().unwrap()).abs() < 1e-12);
        let skel = Skeleton::from_bvh(&bvh);
        for (frame, want) in entry["frames"].as_object().unwrap() {
            let f: usize = frame.parse().unwrap();
            let general = bvh.global_positions(f);
            let fast = skel.fk(bvh.position_channels(f, 0), &bvh.local_rotations(f));
            for (i, w) in want.as_array().unwrap().iter().enumerate() {
                for k in 0..3 {
                    let w = w[k].as_f64().unwrap();
                    assert!((general[i][k] - w).abs() < 1e-9, "{label} frame {f} joint {i}: {:?} vs {w}", general[i]);
                    assert!((fast[i][k] - w).abs() < 1e-9, "{label} frame {f} joint {i} (Skeleton::fk)");
                }
            }
        }
        checked += 1;
    }
    assert!(checked >= 1);
}

#[test]
fn write_read_round_trip_on_real_files() {
    for entry in reference() {
        let label = entry["label"].as_str().unwrap();
        let Some((a, _)) = load(&entry) else { continue };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bvh");
        a.write(&p).unwrap();
        let (b, w) = Bvh::read(&p).unwrap();
        assert!(w.is_empty(), "{label}: {w:?}");
        assert_eq!(b.frames, a.frames);
        assert_eq!(b.fps(), a.fps());
        for (ja, jb) in a.joints.iter().zip(&b.joints) {
            assert_eq!(ja.name, jb.name);
            assert_eq!(ja.parent, jb.parent);
            assert_eq!(ja.channels, jb.channels);
            assert_eq!(ja.end_site.is_some(), jb.end_site.is_some());
            for k in 0..3 {
                assert!((ja.offset[k] - jb.offset[k]).abs() <= 5e-7);
            }
        }
        let worst = a.motion.iter().zip(&b.motion).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(worst <= 5.0000001e-7, "{label}: worst {worst}");
        // Writing what was read back gives the same bytes.
        assert_eq!(b.to_bvh_string(), a.to_bvh_string(), "{label}");
    }
}

#[test]
fn beat_skeleton_text_reproduced() {
    let (a, _) = Bvh::parse(BEAT_SKELETON_BVH, "beat").unwrap();
    let out = a.to_bvh_string();
    let norm = |s: &str| -> Vec<String> {
        s.lines().map(|l| l.trim_end().to_string()).filter(|l| !l.is_empty() && !l.starts_with("Frame Time")).collect()
    };
    let (x, y) = (norm(BEAT_SKELETON_BVH), norm(&out));
    assert_eq!(x.len(), y.len());
    // Hierarchy and header lines are identical text; frame rows equal as numbers (the
    // asset's last value is printed "-0.00000", ours "-0.000000").
    let motion = x.iter().position(|l| l == "MOTION").unwrap();
    for (i, (l, m)) in x.iter().zip(&y).enumerate() {
        if i <= motion + 1 {
            assert_eq!(l, m, "line {}", i + 1);
        } else {
            let p = |s: &str| s.split_whitespace().map(|t| t.parse::<f64>().unwrap()).collect::<Vec<_>>();
            assert_eq!(p(l), p(m), "row {}", i + 1);
        }
    }
}

#[test]
fn cmu_zyx_through_the_body_representation() {
    let Some(path) = unigesture_testkit::file("/usr/share/assimp/models/BVH/01_01.bvh", "apt-get install assimp-testmodels") else {
        return;
    };
    let (take, _) = Bvh::read(&path).unwrap();
    assert_eq!(take.fps(), 120.0);
    let m = BodyMotion::from_bvh(&take, 30.0).unwrap();
    assert_eq!(m.frames(), (take.frames - 1) / 4 + 1);
    let feats = m.to_features();
    let mut back = BodyMotion::from_features(&feats, m.frames(), m.joints, 30.0).unwrap();
    back.origin = m.origin;
    let out = back.to_bvh(&take).unwrap();
    assert_eq!(out.fps(), 30.0);
    for k in [0usize, 10, 300, m.frames() - 1] {
        let a = take.global_positions(4 * k);
        let b = out.global_positions(k);
        for (p, q) in a.iter().zip(&b) {
            for d in 0..3 {
                assert!((p[d] - q[d]).abs() < 1e-3, "frame {k}: {p:?} vs {q:?}");
            }
        }
    }
}
