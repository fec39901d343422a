//! The ceiling check shared by tests/ceiling.rs and tests/e2e_learning.rs: a system that outputs
//! each take's own ground truth, run through the path every model takes
//! ([`System`] → `generate_all` → `Prediction::of_motion` → `EvalSet::comparison` → `score`),
//! must score exactly what the "GT vs GT" row reports, and that row must be the ceiling.

use unigesture_eval::baselines::{baseline, Baseline};
use unigesture_eval::eval::bundle::FnSystem;
use unigesture_eval::eval::{evaluate, BaselineEntry, EvalSet, Kind, ModelEntry, Motion, RunOptions, SystemResult};
use unigesture_eval::system::MetricRow;

pub const ORACLE: &str = "ground truth as a model";

/// The oracle's row (scored as a model, one seed per take) and the "GT vs GT" baseline row.
pub fn oracle_and_gt_rows(set: &EvalSet) -> (SystemResult, SystemResult) {
    let oracle = FnSystem {
        label: ORACLE.to_string(),
        f: |t: &unigesture_eval::eval::EvalTake, _seed: u64| Ok(Motion { body: t.take.body.clone(), face: t.take.face.clone() }),
    };
    let models = vec![ModelEntry { system: Box::new(oracle), description: "each take's own ground truth".into() }];
    let gt = baseline(Baseline::GroundTruth, &set.gt, 0).unwrap();
    let baselines = vec![BaselineEntry { comparison: gt, description: "GT vs GT".into() }];
    let ev = evaluate(set, models, baselines, &RunOptions::default(), &mut |_, _, _| {}).unwrap();
    let mut rows = ev.systems.into_iter();
    let (o, g) = (rows.next().unwrap(), rows.next().unwrap());
    assert_eq!((o.label.as_str(), o.kind, g.label.as_str(), g.kind), (ORACLE, Kind::Model, "GT vs GT", Kind::Baseline));
    (o, g)
}

/// Every metric of a row, by name.
pub fn metrics(r: &MetricRow) -> Vec<(&'static str, Option<f64>)> {
    vec![
        ("fgd", r.fgd),
        ("cca_global", r.cca_global),
        ("cca_seq_mean", r.cca_seq_mean),
        ("cca_pca_global", r.cca_pca_global),
        ("cca_pca_seq_mean", r.cca_pca_seq_mean),
        ("cca_pca_vel_global", r.cca_pca_vel_global),
        ("cca_pca_vel_seq_mean", r.cca_pca_vel_seq_mean),
        ("lvd", r.lvd),
        ("face_l2", r.face_l2),
        ("lvd_velocity", r.lvd_velocity),
        ("bc", r.bc),
        ("bc_raw", r.bc_raw),
        ("beat_rate", r.beat_rate),
        ("jerk", r.jerk),
        ("jerk_gt", r.jerk_gt),
        ("l1div_pairwise", r.l1div_pairwise),
        ("l1div_from_mean", r.l1div_from_mean),
    ]
}

/// The oracle scores the same as the "GT vs GT" row in every metric, and those values are the
/// ceiling: FGD 0, every CCA 1, face L2 / LVD / velocity LVD 0, the jerk of the ground truth.
/// `with_fgd`: whether the set has an FGD encoder (then FGD must be computed).
pub fn assert_ceiling(oracle: &SystemResult, gt: &SystemResult, with_fgd: bool) {
    let (o, g) = (&oracle.summary, &gt.summary);
    for ((name, a), (_, b)) in metrics(o).into_iter().zip(metrics(g)) {
        match (a, b) {
            // FGD's matrix square root leaves round-off of order 1e-9 that depends on the order
            // of the windows; every other metric agrees to 1e-9 relative.
            (Some(a), Some(b)) => {
                let tol = if name == "fgd" { 1e-6 } else { 1e-9 * b.abs().max(1.0) };
                assert!((a - b).abs() <= tol, "{name}: oracle {a} vs GT-vs-GT {b}")
            }
            (None, None) => {}
            _ => panic!("{name}: oracle {a:?} vs GT-vs-GT {b:?} (notes: {:?} / {:?})", o.notes, g.notes),
        }
    }
    let need = |x: Option<f64>, what: &str| x.unwrap_or_else(|| panic!("{what} not computed: {:?}", o.notes));
    if with_fgd {
        assert!(need(o.fgd, "FGD").abs() < 1e-6, "FGD {:?}", o.fgd);
    }
    for (what, v) in [("CCA", o.cca_global), ("PCA CCA", o.cca_pca_global), ("PCA velocity CCA", o.cca_pca_vel_global)] {
        assert!((need(v, what) - 1.0).abs() < 1e-9, "{what} {v:?}");
    }
    for (what, v) in [("face L2", o.face_l2), ("LVD", o.lvd), ("velocity LVD", o.lvd_velocity)] {
        assert_eq!(need(v, what), 0.0, "{what}");
    }
    assert_eq!(need(o.jerk, "jerk"), need(o.jerk_gt, "GT jerk"));
    assert_eq!(o.frames, g.frames);
    assert_eq!(oracle.takes.len(), gt.takes.len());
    for (a, b) in oracle.takes.iter().zip(&gt.takes) {
        assert_eq!(a.take, b.take);
        assert_eq!(a.row.face_l2, Some(0.0), "{}", a.take);
    }
}
