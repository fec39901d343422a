//! The metrics against the Python references (fixtures by scripts/make_metric_fixtures.py).

use serde_json::Value;
use unigesture_eval::metrics::*;

fn fixtures() -> Value {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/metrics.json");
    serde_json::from_str(&std::fs::read_to_string(p).expect("fixture file")).expect("fixture JSON")
}

fn v(x: &Value) -> Vec<f64> {
    x.as_array().expect("array").iter().map(|a| a.as_f64().expect("number")).collect()
}

fn close(name: &str, got: f64, want: f64) {
    let tol = 1e-4 * want.abs().max(1e-5);
    assert!((got - want).abs() <= tol, "{name}: got {got}, reference {want} (diff {:e})", (got - want).abs());
    println!("{name}: rel diff {:.2e}", (got - want).abs() / want.abs().max(1e-12));
}

#[test]
fn frechet_matches_pytorch_fid_formula() {
    for c in fixtures()["frechet"].as_array().unwrap() {
        let d = c["dim"].as_u64().unwrap() as usize;
        let fd = frechet_from_latents(&v(&c["real"]), &v(&c["gen"]), d).unwrap();
        let want = c["fd"].as_f64().unwrap();
        if want.abs() < 1e-10 {
            assert!(fd.abs() < 1e-9, "{}: {fd}", c["name"]);
        } else {
            close(c["name"].as_str().unwrap(), fd, want);
        }
    }
}

#[test]
fn cca_matches_sklearn() {
    for c in fixtures()["cca"].as_array().unwrap() {
        let (px, py) = (c["px"].as_u64().unwrap() as usize, c["py"].as_u64().unwrap() as usize);
        let got = cca_first(&v(&c["x"]), px, &v(&c["y"]), py).unwrap();
        let name = c["name"].as_str().unwrap();
        match c["cca"].as_f64() {
            Some(want) => close(name, got, want),
            None => assert!(got.is_nan(), "{name}: sklearn gives NaN, got {got}"),
        }
    }
}

#[test]
fn cca_after_pca_matches_sklearn() {
    for c in fixtures()["cca_pca"].as_array().unwrap() {
        let d = c["dim"].as_u64().unwrap() as usize;
        let k = c["k"].as_u64().unwrap() as usize;
        let seq = |key: &str| Seq::new(30.0, d, v(&c[key])).unwrap();
        let pca = Pca::fit(&[seq("train")], k).unwrap();
        let g = pca.project(&seq("gen")).unwrap();
        let r = pca.project(&seq("real")).unwrap();
        close("cca_pca", cca_global(std::slice::from_ref(&g), std::slice::from_ref(&r)).unwrap(), c["cca"].as_f64().unwrap());
        let (gv, rv) = (velocity(&g).unwrap(), velocity(&r).unwrap());
        assert_eq!(gv.frames(), g.frames() - 1);
        close("cca_pca velocity", cca_global(&[gv], &[rv]).unwrap(), c["cca_vel"].as_f64().unwrap());
    }
}

#[test]
fn face_metrics_match_numpy() {
    for c in fixtures()["face"].as_array().unwrap() {
        let g = Seq::new(30.0, 51, v(&c["gen"])).unwrap();
        let r = Seq::new(30.0, 51, v(&c["real"])).unwrap();
        let name = c["name"].as_str().unwrap();
        close(&format!("{name} lvd"), lvd(&g, &r).unwrap(), c["lvd"].as_f64().unwrap());
        close(&format!("{name} l2"), face_l2(&g, &r).unwrap(), c["l2"].as_f64().unwrap());
        close(&format!("{name} lvd_velocity"), lvd_velocity(&g, &r).unwrap(), c["lvd_velocity"].as_f64().unwrap());
    }
}

#[test]
fn filtered_beat_consistency_matches_scipy() {
    let cases = fixtures()["beat_filtered"].as_array().unwrap().clone();
    assert_eq!(cases.len(), 3);
    let mut dropped = 0;
    for c in &cases {
        let name = c["name"].as_str().unwrap();
        let onsets = onset_times(&v(&c["env"]), 16000.0, 160.0);
        assert_eq!(onsets, v(&c["onsets"]), "{name}: onsets");
        let pos = Seq::new(c["fps"].as_f64().unwrap(), c["dim"].as_u64().unwrap() as usize, v(&c["pos"])).unwrap();
        let p = BeatParams {
            order: c["order"].as_u64().unwrap() as usize,
            smooth_frames: c["smooth_frames"].as_f64().unwrap(),
            min_speed_rel: c["min_speed_rel"].as_f64().unwrap(),
            filtered_sigma_s: c["sigma"].as_f64().unwrap(),
            ..BeatParams::default()
        };
        let smooth = gaussian_filter1d(&joint_speed(&pos).unwrap(), p.smooth_frames);
        let want = v(&c["smooth"]);
        assert_eq!(smooth.len(), want.len());
        for (a, b) in smooth.iter().zip(&want) {
            close(&format!("{name} smoothed speed"), *a, *b);
        }
        let beats = motion_beats_filtered(&pos, &p, c["ref_speed"].as_f64().unwrap()).unwrap();
        let want_b = v(&c["beats"]);
        assert_eq!(beats.len(), want_b.len(), "{name}: beats {beats:?} vs scipy {want_b:?}");
        for (a, b) in beats.iter().zip(&want_b) {
            assert!((a - b).abs() < 1e-12, "{name}: beat {a} vs {b}");
        }
        dropped += argrelmin(&smooth, p.order).len() - beats.len();
        let bc = beat_consistency(&onsets, &beats, p.filtered_sigma_s).unwrap();
        close(&format!("{name} bc"), bc, c["bc"].as_f64().unwrap());
    }
    assert!(dropped > 0, "the speed threshold is exercised");
    // a kernel longer than the signal reflects repeatedly, as scipy does
    assert_eq!(gaussian_filter1d(&[1.0], 3.0), vec![1.0]);
}

#[test]
fn beat_consistency_matches_librosa_scipy() {
    for c in fixtures()["beat"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let env = v(&c["env"]);
        let onsets = onset_times(&env, c["sr"].as_f64().unwrap(), c["hop"].as_f64().unwrap());
        let want_on = v(&c["onsets"]);
        assert_eq!(onsets.len(), want_on.len(), "{name}: onsets {onsets:?} vs librosa {want_on:?}");
        for (a, b) in onsets.iter().zip(&want_on) {
            assert!((a - b).abs() < 1e-9, "{name}: onset {a} vs {b}");
        }
        let pos = Seq::new(c["fps"].as_f64().unwrap(), c["dim"].as_u64().unwrap() as usize, v(&c["pos"])).unwrap();
        let order = c["order"].as_u64().unwrap() as usize;
        let beats = motion_beats(&pos, order).unwrap();
        let want_b = v(&c["beats"]);
        assert_eq!(beats.len(), want_b.len(), "{name}: beats {beats:?} vs scipy {want_b:?}");
        let bc = beat_consistency(&onsets, &beats, c["sigma"].as_f64().unwrap()).unwrap();
        close(&format!("{name} bc"), bc, c["bc"].as_f64().unwrap());
        // argrelmin on scipy's own speed curve too
        let speed = v(&c["speed"]);
        let mins: Vec<f64> = argrelmin(&speed, order).into_iter().map(|i| i as f64).collect();
        assert_eq!(mins, v(&c["minima"]), "{name}: argrelmin");
    }
}

#[test]
fn jerk_and_diversity_match_numpy() {
    for c in fixtures()["motion"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let fps = c["fps"].as_f64().unwrap();
        let d = c["dim"].as_u64().unwrap() as usize;
        close(&format!("{name} jerk"), jerk(&Seq::new(fps, d, v(&c["pos"])).unwrap()).unwrap(), c["jerk"].as_f64().unwrap());
        let seqs: Vec<Seq> = c["seqs"].as_array().unwrap().iter().map(|s| Seq::new(fps, d, v(s)).unwrap()).collect();
        close(&format!("{name} l1 pairwise"), l1_div_pairwise(&seqs).unwrap(), c["l1_pairwise"].as_f64().unwrap());
        close(&format!("{name} l1 from mean"), l1_div_from_mean(&seqs).unwrap(), c["l1_from_mean"].as_f64().unwrap());
    }
}
