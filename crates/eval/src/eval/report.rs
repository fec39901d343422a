//! `report.md`, `report.json` and the plots of an evaluation.
//!
//! `report.md` lays the numbers out like the paper's tables: table 1 (body: global CCA,
//! per-sequence CCA, FGD), table 2 (face: LVD, L2), table 3 (ablations: LVD, L2, FGD, global CCA;
//! only when several models are evaluated), each with the baseline rows under the models, then
//! the metrics the paper does not report (CCA on PCA-8 positions and velocities, velocity LVD,
//! BC filtered and plain, L1div, jerk), the sync checks (each model's BC and PCA-8 velocity
//! CCA against the out-of-sync baseline and against its own audio-swapped run, as per-take
//! paired differences with their standard error: whether a gap is beyond the spread between
//! takes) and the plots. `report.json` holds the same rows with every per-take score.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::bundle::swapped_label;
use super::plot;
use super::{EvalError, Kind, SystemResult};
use crate::baselines::Baseline;

/// Velocity samples of one system for the histogram plot.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedSamples {
    pub label: String,
    #[serde(skip)]
    pub speeds: Vec<f64>,
    /// Mean and 95th percentile of `speeds` (cm/s).
    pub mean: f64,
    pub p95: f64,
}

impl SpeedSamples {
    pub fn new(label: &str, speeds: Vec<f64>) -> SpeedSamples {
        let mut v: Vec<f64> = speeds.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let mean = if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
        let p95 = if v.is_empty() { f64::NAN } else { v[((v.len() - 1) as f64 * 0.95) as usize] };
        SpeedSamples { label: label.into(), speeds, mean, p95 }
    }
}

/// Everything an evaluation reports.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub data: String,
    pub split: String,
    pub scheme: String,
    pub fps: f64,
    /// Generation settings (`--steps`, `--seeds`, `--guidance`, …) as given.
    pub settings: serde_json::Value,
    pub takes: Vec<String>,
    /// Takes of the split that could not be loaded, with the reason.
    pub skipped: Vec<String>,
    /// Train-split takes the PCA was fitted on.
    pub pca_fit_takes: usize,
    pub systems: Vec<SystemResult>,
    /// Ground truth first, then the models.
    pub speeds: Vec<SpeedSamples>,
    /// Wall-clock seconds of generation per model label.
    pub generation_seconds: Vec<(String, f64)>,
    /// What the report leaves out and why (a baseline that cannot be built from the split).
    pub notes: Vec<String>,
}

fn f(v: Option<f64>, digits: usize) -> String {
    match v {
        // Round-off below the last digit (e.g. FGD −8e−12 of GT vs GT) prints as 0.
        Some(x) if x.is_finite() && x.abs() < 0.5 * 10f64.powi(-(digits as i32)) => format!("{:.digits$}", 0.0),
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "–".into(),
    }
}

fn ms(m: Option<f64>, sd: Option<f64>, digits: usize) -> String {
    match (m, sd) {
        (Some(m), Some(sd)) => format!("{m:.digits$} ± {sd:.digits$}"),
        _ => "–".into(),
    }
}

fn table(out: &mut String, header: &[&str], rows: &[Vec<String>]) {
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(out, "|{}", header.iter().map(|_| "---|").collect::<String>());
    for r in rows {
        let _ = writeln!(out, "| {} |", r.join(" | "));
    }
    out.push('\n');
}

/// The per-take metrics that get a bar chart: `(key, title)`.
const PER_TAKE: [(&str, &str); 5] = [("face_l2", "face L2 ↓"), ("lvd", "LVD ↓"), ("cca", "CCA"), ("cca_pca", "CCA (PCA-8)"), ("bc", "BC")];

fn per_take_values(s: &SystemResult, key: &str) -> Vec<f64> {
    s.takes
        .iter()
        .map(|t| {
            let r = &t.row;
            match key {
                "face_l2" => r.face_l2,
                "lvd" => r.lvd,
                "cca" => r.cca_global,
                "cca_pca" => r.cca_pca_global,
                "cca_pca_vel" => r.cca_pca_vel_global,
                "bc" => r.bc,
                _ => None,
            }
            .unwrap_or(f64::NAN)
        })
        .collect()
}

/// The per-take paired difference `a − b` of the per-take metric `key` (see
/// [`per_take_values`]) over the takes both systems scored: `(mean, standard error of the mean,
/// takes)`; `None` with fewer than two such takes.
pub fn paired_difference(a: &SystemResult, b: &SystemResult, key: &str) -> Option<(f64, f64, usize)> {
    let bv: std::collections::HashMap<&str, f64> =
        b.takes.iter().map(|t| t.take.as_str()).zip(per_take_values(b, key)).filter(|(_, v)| v.is_finite()).collect();
    let d: Vec<f64> = a
        .takes
        .iter()
        .zip(per_take_values(a, key))
        .filter_map(|(t, v)| bv.get(t.take.as_str()).map(|w| v - w))
        .filter(|d| d.is_finite())
        .collect();
    let n = d.len();
    if n < 2 {
        return None;
    }
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((mean, (var / n as f64).sqrt(), n))
}

/// `mean ± se (n takes)`, or `–`.
fn pm(d: Option<(f64, f64, usize)>) -> String {
    match d {
        Some((m, se, n)) => format!("{m:+.3} ± {se:.3} ({n})"),
        None => "–".into(),
    }
}

/// The markdown report.
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let models: Vec<&SystemResult> = r.systems.iter().filter(|x| x.kind == Kind::Model).collect();
    let _ = writeln!(s, "# Evaluation on the {} split ({} scheme)\n", r.split, r.scheme);
    let _ = writeln!(
        s,
        "Data `{}`: {} takes at {} fps, {} frames scored per system ({} sequences). Settings: `{}`.\n",
        r.data,
        r.takes.len(),
        r.fps,
        r.systems.first().map(|x| x.summary.frames).unwrap_or(0),
        r.systems.first().map(|x| x.summary.takes).unwrap_or(0),
        r.settings
    );
    if !r.skipped.is_empty() {
        let _ = writeln!(s, "Skipped takes ({}): {}\n", r.skipped.len(), r.skipped.join("; "));
    }
    let _ = writeln!(
        s,
        "Rows: the models, then the baselines (ground truth against itself = the ceiling; the mean \
         pose, another take of the same speaker (realistic but out of sync), the time-reversed \
         ground truth and random noise). ↓ lower is better; CCA and BC higher is better. The \
         other-take set is a permutation of the ground-truth takes, so its FGD is 0 by \
         construction: that row tests synchrony (CCA, LVD, L2, BC), not realism.\n"
    );

    let _ = writeln!(s, "## Table 1: body (test set)\n");
    let rows: Vec<Vec<String>> = r
        .systems
        .iter()
        .map(|x| {
            vec![x.label.clone(), f(x.summary.cca_global, 3), ms(x.summary.cca_seq_mean, x.summary.cca_seq_std, 2), f(x.summary.fgd, 3)]
        })
        .collect();
    table(&mut s, &["Model", "Global CCA", "Per-sequence CCA", "FGD ↓"], &rows);

    let _ = writeln!(s, "## Table 2: face (test set)\n");
    let rows: Vec<Vec<String>> = r.systems.iter().map(|x| vec![x.label.clone(), f(x.summary.lvd, 5), f(x.summary.face_l2, 5)]).collect();
    table(&mut s, &["Model", "LVD ↓", "L2 ↓"], &rows);

    if models.len() > 1 {
        let _ = writeln!(s, "## Table 3: ablations\n");
        let rows: Vec<Vec<String>> = models
            .iter()
            .map(|x| vec![x.label.clone(), f(x.summary.lvd, 5), f(x.summary.face_l2, 5), f(x.summary.fgd, 3), f(x.summary.cca_global, 3)])
            .collect();
        table(&mut s, &["Setting", "LVD ↓", "L2 ↓", "FGD ↓", "Global CCA ↑"], &rows);
    }

    let _ = writeln!(s, "## Further metrics\n");
    let _ = writeln!(
        s,
        "CCA on all 225 joint coordinates saturates near 1 for any realistic motion of the same \
         speaker; the PCA-8 columns project both sides on 8 principal components fitted on {} \
         train takes first, so they separate synchronised from unsynchronised motion; the PCA-8 \
         velocity columns correlate the first differences of those projections, so slow posture, \
         sway and weight shifts (few effective samples per take) cannot correlate by chance. \
         BC takes motion beats from the speed smoothed with a Gaussian of 5 frames, keeps those \
         above 0.1 × the ground truth's mean speed and uses σ = 0.1 s; BC (plain) is the BEAT form \
         (every speed minimum, σ = 0.3 s), which rewards jitter.\n",
        r.pca_fit_takes
    );
    let rows: Vec<Vec<String>> = r
        .systems
        .iter()
        .map(|x| {
            vec![
                x.label.clone(),
                f(x.summary.cca_pca_global, 3),
                ms(x.summary.cca_pca_seq_mean, x.summary.cca_pca_seq_std, 3),
                f(x.summary.cca_pca_vel_global, 3),
                ms(x.summary.cca_pca_vel_seq_mean, x.summary.cca_pca_vel_seq_std, 3),
                f(x.summary.lvd_velocity, 5),
                f(x.summary.bc, 3),
                f(x.summary.bc_raw, 3),
                f(x.summary.beat_rate, 2),
                f(x.summary.l1div_from_mean, 3),
                f(x.summary.l1div_pairwise, 3),
                f(x.summary.jerk, 0),
            ]
        })
        .collect();
    table(
        &mut s,
        &[
            "Model",
            "Global CCA (PCA-8)",
            "Per-seq. CCA (PCA-8)",
            "Global CCA (PCA-8 velocity)",
            "Per-seq. CCA (PCA-8 velocity)",
            "Velocity LVD ↓",
            "BC",
            "BC (plain)",
            "Motion beats/s",
            "L1div (from mean)",
            "L1div (pairwise)",
            "Jerk (cm/s³)",
        ],
        &rows,
    );

    let oos = r.systems.iter().find(|x| x.label == Baseline::OtherTake.name());
    let checked: Vec<&SystemResult> = models.iter().copied().filter(|m| !m.label.ends_with(&swapped_label(""))).collect();
    if let (Some(oos), false) = (oos, checked.is_empty()) {
        let _ = writeln!(s, "## Sync checks (paired per take)\n");
        let _ = writeln!(
            s,
            "Each model's per-take BC and PCA-8 velocity CCA minus the same take's score of the \
             out-of-sync baseline and of the model's own run on another take's audio (with \
             `--audio-swapped`): mean ± standard error over the takes (their number). A model that \
             follows the speech is above both by more than the error.\n"
        );
        let rows: Vec<Vec<String>> = checked
            .iter()
            .map(|m| {
                let swapped = r.systems.iter().find(|x| x.label == swapped_label(&m.label));
                vec![
                    m.label.clone(),
                    pm(paired_difference(m, oos, "bc")),
                    pm(swapped.and_then(|w| paired_difference(m, w, "bc"))),
                    pm(paired_difference(m, oos, "cca_pca_vel")),
                    pm(swapped.and_then(|w| paired_difference(m, w, "cca_pca_vel"))),
                ]
            })
            .collect();
        table(
            &mut s,
            &["Model", "BC − out of sync", "BC − audio swapped", "Velocity CCA − out of sync", "Velocity CCA − audio swapped"],
            &rows,
        );
    }

    let _ = writeln!(s, "## Systems\n");
    for (i, x) in r.systems.iter().enumerate() {
        let _ = writeln!(s, "- **{}** ({}; {} in the plots): {}", x.label, kind_name(x.kind), plot::colour_name(i), x.description);
    }
    for (label, secs) in &r.generation_seconds {
        let _ = writeln!(s, "- generation time of {label}: {secs:.1} s");
    }
    s.push('\n');

    let _ = writeln!(s, "## Plots\n");
    for (key, what) in PER_TAKE {
        let series: Vec<Vec<f64>> = r.systems.iter().map(|x| per_take_values(x, key)).collect();
        let (lo, hi) = plot::bar_range(&series);
        let _ = writeln!(
            s,
            "![{what}](per_take_{key}.png)\n\n{what} per take (takes in the order of `report.json`, one bar per system in the colours above; y from {lo:.4} to {hi:.4}).\n"
        );
    }
    let edges = plot::hist_edges(&r.speeds.iter().map(|x| x.speeds.clone()).collect::<Vec<_>>(), HIST_BINS);
    let names: Vec<String> = r.speeds.iter().enumerate().map(|(i, x)| format!("{} = {}", x.label, plot::colour_name(i))).collect();
    let _ = writeln!(
        s,
        "![velocity histograms](velocity_hist.png)\n\nMean joint speed per frame (cm/s), fraction of frames in {HIST_BINS} bins from {:.1} to {:.1} (the last bin holds everything above): {}.\n",
        edges[0],
        edges[HIST_BINS],
        names.join(", ")
    );
    let notes: usize = r.notes.len() + r.systems.iter().map(|x| x.summary.notes.len()).sum::<usize>();
    if notes > 0 {
        let _ = writeln!(s, "## Notes\n");
        for n in &r.notes {
            let _ = writeln!(s, "- {n}");
        }
        for x in &r.systems {
            for n in x.summary.notes.iter().take(20) {
                let _ = writeln!(s, "- {}: {n}", x.label);
            }
            if x.summary.notes.len() > 20 {
                let _ = writeln!(s, "- {}: … {} more in report.json", x.label, x.summary.notes.len() - 20);
            }
        }
    }
    s
}

const HIST_BINS: usize = 40;

fn kind_name(k: Kind) -> &'static str {
    match k {
        Kind::Model => "model",
        Kind::Baseline => "baseline",
    }
}

/// Write `report.md`, `report.json` and the PNGs into `dir`; returns the files written.
pub fn write_report(dir: &Path, r: &Report) -> Result<Vec<PathBuf>, EvalError> {
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<(), EvalError> {
        let p = dir.join(name);
        unigesture_io::write_atomic(&p, bytes)?;
        written.push(p);
        Ok(())
    };
    for (key, _) in PER_TAKE {
        let series: Vec<Vec<f64>> = r.systems.iter().map(|x| per_take_values(x, key)).collect();
        put(&format!("per_take_{key}.png"), &plot::bar_chart(&series))?;
    }
    let speeds: Vec<Vec<f64>> = r.speeds.iter().map(|x| x.speeds.clone()).collect();
    let edges = plot::hist_edges(&speeds, HIST_BINS);
    put("velocity_hist.png", &plot::hist_chart(&speeds, &edges))?;
    let json = serde_json::to_vec_pretty(r).map_err(EvalError::Report)?;
    put("report.json", &json)?;
    put("report.md", markdown(r).as_bytes())?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::TakeScores;
    use crate::system::MetricRow;

    fn system(label: &str, kind: Kind, bc: &[(&str, f64)]) -> SystemResult {
        let row = |v: Option<f64>| -> MetricRow {
            serde_json::from_value(serde_json::json!({"system": label, "takes": 1, "frames": 30, "notes": [], "bc": v})).unwrap()
        };
        SystemResult {
            label: label.into(),
            kind,
            description: String::new(),
            summary: row(None),
            takes: bc.iter().map(|&(t, v)| TakeScores { take: t.into(), seeds: 1, row: row(Some(v)) }).collect(),
        }
    }

    #[test]
    fn paired_differences_match_takes_by_name() {
        // a − b per take: +0.1, +0.3 on the shared takes `x`, `y` (b's order differs; `z` only in a).
        let a = system("m", Kind::Model, &[("x", 0.5), ("y", 0.6), ("z", 9.0)]);
        let b = system("o", Kind::Baseline, &[("y", 0.3), ("x", 0.4)]);
        let (mean, se, n) = paired_difference(&a, &b, "bc").unwrap();
        assert_eq!(n, 2);
        assert!((mean - 0.2).abs() < 1e-12, "{mean}");
        // sd of {0.1, 0.3} = 0.1414; se = sd / √2 = 0.1.
        assert!((se - 0.1).abs() < 1e-12, "{se}");
        assert!(paired_difference(&a, &system("one", Kind::Baseline, &[("x", 0.0)]), "bc").is_none(), "one shared take: no error estimate");
    }

    #[test]
    fn the_sync_table_pairs_each_model_with_its_swapped_run() {
        let takes = ["t1", "t2", "t3"];
        let with = |label: &str, kind, v: [f64; 3]| system(label, kind, &takes.iter().copied().zip(v).collect::<Vec<_>>());
        let model = with("M", Kind::Model, [0.40, 0.42, 0.38]);
        let swapped = with(&swapped_label("M"), Kind::Model, [0.30, 0.30, 0.30]);
        let oos = with(Baseline::OtherTake.name(), Kind::Baseline, [0.35, 0.35, 0.35]);
        let r = Report {
            data: "d".into(),
            split: "test".into(),
            scheme: "beat".into(),
            fps: 30.0,
            settings: serde_json::json!({}),
            takes: takes.iter().map(|t| t.to_string()).collect(),
            skipped: Vec::new(),
            pca_fit_takes: 0,
            systems: vec![model, swapped, oos],
            speeds: Vec::new(),
            generation_seconds: Vec::new(),
            notes: Vec::new(),
        };
        let md = markdown(&r);
        let table = md.split("## Sync checks (paired per take)").nth(1).expect("a sync table").split("## Systems").next().unwrap();
        let rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| M |") || l.contains("(audio of another take) |")).collect();
        assert_eq!(rows.len(), 1, "the swapped run is not a row of its own:\n{table}");
        // BC − out of sync: +0.05 ± 0.012 (3); − audio swapped: +0.1 ± 0.012 (3).
        assert!(rows[0].contains("+0.050 ± 0.012 (3)") && rows[0].contains("+0.100 ± 0.012 (3)"), "{}", rows[0]);
    }
}
