//! Every metric for one named system against the ground truth, as one serde row, so a report
//! table can list systems (models and [`crate::baselines`]) side by side.
//!
//! Pooling over takes (`pred[i]` is scored against `gt[i]`, equal lengths, see [`crate::align`]):
//! - FGD: latents of all windows of all takes, real vs generated (needs a [`LatentEncoder`]);
//! - CCA global: all frames concatenated; per sequence: mean ± std over takes; the same two on
//!   the PCA projection when a [`Pca`] is given (fit on the train split);
//! - LVD, face L2: mean over all frames of all takes (eq. 19 / 20 average over frames);
//!   velocity LVD: over all frame differences inside takes (weights `n − 1`);
//! - BC: pooled over all audio onsets of all takes (takes without onsets are skipped);
//! - jerk: over all third differences inside takes (weights `n − 3`), for the prediction and,
//!   for reference, the ground truth;
//! - L1 diversity of the predictions: pairwise between takes and EMAGE's from-the-mean form.
//!
//! A metric that cannot be computed (no face stream, too few frames, ...) is `None` with a note.

use serde::{Deserialize, Serialize};

use crate::baselines::{Comparison, TakeData};
use crate::metrics::{self, BeatParams, MetricError, Pca, Seq};

/// Why a [`LatentEncoder`] could not encode (the implementor's own error inside).
pub type EncodeError = Box<dyn std::error::Error + Send + Sync>;

/// Something that maps body positions (`frames × 3J`) to latent vectors (`n_windows × dim`,
/// row-major), e.g. the FGD autoencoder's encoder.
pub trait LatentEncoder {
    fn latent_dim(&self) -> usize;
    fn encode(&self, positions: &Seq) -> Result<Vec<f64>, EncodeError>;
}

/// What [`evaluate_system`] needs besides the sequences.
#[derive(Default)]
pub struct EvalContext<'a> {
    pub pca: Option<&'a Pca>,
    pub beat: BeatParams,
    pub fgd: Option<&'a dyn LatentEncoder>,
}

/// One table row (`None`: not computable, see `notes`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRow {
    pub system: String,
    pub takes: usize,
    pub frames: usize,
    pub fgd: Option<f64>,
    pub cca_global: Option<f64>,
    pub cca_seq_mean: Option<f64>,
    pub cca_seq_std: Option<f64>,
    pub cca_pca_global: Option<f64>,
    pub cca_pca_seq_mean: Option<f64>,
    pub cca_pca_seq_std: Option<f64>,
    /// CCA of the velocities (first differences) of the PCA projection (metrics::cca docs).
    #[serde(default)]
    pub cca_pca_vel_global: Option<f64>,
    #[serde(default)]
    pub cca_pca_vel_seq_mean: Option<f64>,
    #[serde(default)]
    pub cca_pca_vel_seq_std: Option<f64>,
    pub lvd: Option<f64>,
    pub face_l2: Option<f64>,
    pub lvd_velocity: Option<f64>,
    /// BC with filtered motion beats (smoothed speed, speed threshold, σ 0.1 s; metrics::beat).
    pub bc: Option<f64>,
    /// BC in the plain BEAT form (every speed minimum, σ 0.3 s).
    #[serde(default)]
    pub bc_raw: Option<f64>,
    /// Filtered motion beats per second (the beats [`Self::bc`] counts): BC's chance level rises
    /// with it, so a BC is read beside the density of beats that produced it.
    #[serde(default)]
    pub beat_rate: Option<f64>,
    pub jerk: Option<f64>,
    pub jerk_gt: Option<f64>,
    pub l1div_pairwise: Option<f64>,
    pub l1div_from_mean: Option<f64>,
    pub notes: Vec<String>,
}

fn keep(r: Result<f64, MetricError>, what: &str, notes: &mut Vec<String>) -> Option<f64> {
    match r {
        Ok(v) if v.is_finite() => Some(v),
        Ok(v) => {
            notes.push(format!("{what}: {v} (a side has no variance)"));
            None
        }
        Err(e) => {
            notes.push(format!("{what}: {e}"));
            None
        }
    }
}

fn concat(seqs: &[&Seq]) -> Result<Seq, MetricError> {
    let first = seqs.first().ok_or_else(|| MetricError::TooShort("no sequences".into()))?;
    let mut data = Vec::new();
    for s in seqs {
        if s.dim != first.dim {
            return Err(MetricError::Shape(format!("widths differ ({} vs {})", s.dim, first.dim)));
        }
        data.extend_from_slice(&s.data);
    }
    Seq::new(first.fps, first.dim, data)
}

/// Weighted mean of per-take values (weights = counts).
fn pooled(vals: Vec<Result<(f64, usize), MetricError>>) -> Result<f64, MetricError> {
    let (mut s, mut w) = (0.0, 0usize);
    for v in vals {
        let (x, n) = v?;
        s += x * n as f64;
        w += n;
    }
    if w == 0 {
        return Err(MetricError::TooShort("no frames to pool".into()));
    }
    Ok(s / w as f64)
}

/// Every metric for `system` (module docs). `gt` and `pred` are paired by index.
pub fn evaluate_system(system: &str, gt: &[TakeData], pred: &[TakeData], ctx: &EvalContext) -> Result<MetricRow, MetricError> {
    if gt.len() != pred.len() || gt.is_empty() {
        return Err(MetricError::Shape(format!("{system}: {} ground-truth vs {} predicted takes", gt.len(), pred.len())));
    }
    for (g, p) in gt.iter().zip(pred) {
        if g.frames() != p.frames() {
            return Err(MetricError::Shape(format!(
                "{system}: take {} has {} GT vs {} predicted frames; align first",
                g.name,
                g.frames(),
                p.frames()
            )));
        }
    }
    let mut notes = Vec::new();
    let bodies: Vec<(&Seq, &Seq)> = gt.iter().zip(pred).filter_map(|(g, p)| Some((g.body.as_ref()?, p.body.as_ref()?))).collect();
    let faces: Vec<(&Seq, &Seq)> = gt.iter().zip(pred).filter_map(|(g, p)| Some((g.face.as_ref()?, p.face.as_ref()?))).collect();
    let mut row = MetricRow {
        system: system.to_string(),
        takes: gt.len(),
        frames: gt.iter().map(TakeData::frames).sum(),
        fgd: None,
        cca_global: None,
        cca_seq_mean: None,
        cca_seq_std: None,
        cca_pca_global: None,
        cca_pca_seq_mean: None,
        cca_pca_seq_std: None,
        cca_pca_vel_global: None,
        cca_pca_vel_seq_mean: None,
        cca_pca_vel_seq_std: None,
        lvd: None,
        face_l2: None,
        lvd_velocity: None,
        bc: None,
        bc_raw: None,
        beat_rate: None,
        jerk: None,
        jerk_gt: None,
        l1div_pairwise: None,
        l1div_from_mean: None,
        notes: Vec::new(),
    };
    if bodies.is_empty() {
        notes.push("no body motion in both sets: body metrics skipped".into());
    } else {
        let real: Vec<Seq> = bodies.iter().map(|b| b.0.clone()).collect();
        let gen: Vec<Seq> = bodies.iter().map(|b| b.1.clone()).collect();
        match ctx.fgd {
            Some(enc) => {
                let lat = |s: &[Seq]| -> Result<Vec<f64>, MetricError> {
                    let mut out = Vec::new();
                    for q in s {
                        out.extend(enc.encode(q).map_err(|e| MetricError::Encoder(metrics::EncoderFailure(e.into())))?);
                    }
                    Ok(out)
                };
                row.fgd =
                    keep(lat(&real).and_then(|r| metrics::frechet_from_latents(&r, &lat(&gen)?, enc.latent_dim())), "FGD", &mut notes);
            }
            None => notes.push("FGD: no encoder given".into()),
        }
        // A constant prediction (mean pose) has no canonical correlation; sklearn would divide
        // rounding residues by a tiny std and return noise, so it is reported as undefined.
        let constant = |s: &Seq| (1..s.frames()).all(|t| s.row(t) == s.row(0));
        if gen.iter().all(constant) || real.iter().all(constant) {
            notes.push("CCA: a side is constant over time (undefined)".into());
        } else {
            row.cca_global = keep(metrics::cca_global(&gen, &real), "global CCA", &mut notes);
            match metrics::cca_per_sequence(&gen, &real) {
                Ok(s) if s.mean.is_finite() => {
                    row.cca_seq_mean = Some(s.mean);
                    row.cca_seq_std = Some(s.std);
                }
                Ok(_) => notes.push("per-sequence CCA: NaN for a take (no variance)".into()),
                Err(e) => notes.push(format!("per-sequence CCA: {e}")),
            }
            if let Some(pca) = ctx.pca {
                let proj = |s: &[Seq]| s.iter().map(|q| pca.project(q)).collect::<Result<Vec<_>, _>>();
                match (proj(&gen), proj(&real)) {
                    (Ok(g), Ok(r)) => {
                        row.cca_pca_global = keep(metrics::cca_global(&g, &r), "global CCA (PCA)", &mut notes);
                        match metrics::cca_per_sequence(&g, &r) {
                            Ok(s) if s.mean.is_finite() => {
                                row.cca_pca_seq_mean = Some(s.mean);
                                row.cca_pca_seq_std = Some(s.std);
                            }
                            Ok(_) => notes.push("per-sequence CCA (PCA): NaN for a take".into()),
                            Err(e) => notes.push(format!("per-sequence CCA (PCA): {e}")),
                        }
                        let vel = |s: &[Seq]| s.iter().map(metrics::velocity).collect::<Result<Vec<_>, _>>();
                        match (vel(&g), vel(&r)) {
                            (Ok(gv), Ok(rv)) => {
                                row.cca_pca_vel_global = keep(metrics::cca_global(&gv, &rv), "global CCA (PCA velocity)", &mut notes);
                                match metrics::cca_per_sequence(&gv, &rv) {
                                    Ok(s) if s.mean.is_finite() => {
                                        row.cca_pca_vel_seq_mean = Some(s.mean);
                                        row.cca_pca_vel_seq_std = Some(s.std);
                                    }
                                    Ok(_) => notes.push("per-sequence CCA (PCA velocity): NaN for a take".into()),
                                    Err(e) => notes.push(format!("per-sequence CCA (PCA velocity): {e}")),
                                }
                            }
                            (Err(e), _) | (_, Err(e)) => notes.push(format!("CCA (PCA velocity): {e}")),
                        }
                    }
                    (Err(e), _) | (_, Err(e)) => notes.push(format!("CCA (PCA): {e}")),
                }
            }
        }
        let jerk_of = |s: &[Seq]| pooled(s.iter().map(|q| metrics::jerk(q).map(|j| (j, q.frames() - 3))).collect());
        row.jerk = keep(jerk_of(&gen), "jerk", &mut notes);
        row.jerk_gt = keep(jerk_of(&real), "jerk (GT)", &mut notes);
        row.l1div_pairwise = keep(metrics::l1_div_pairwise(&gen), "L1div (pairwise)", &mut notes);
        row.l1div_from_mean = keep(metrics::l1_div_from_mean(&gen), "L1div (from mean)", &mut notes);
        // reference speed of the filtered BC: the ground truth's mean joint speed
        let (mut vs, mut vn) = (0.0, 0usize);
        for g in gt.iter().filter_map(|g| g.body.as_ref()) {
            if let Ok(v) = metrics::joint_speed(g) {
                vs += v.iter().sum::<f64>();
                vn += v.len();
            }
        }
        let ref_speed = if vn > 0 { vs / vn as f64 } else { 0.0 };
        let (mut bc_parts, mut raw_parts) = (Vec::new(), Vec::new());
        let (mut n_beats, mut seconds) = (0usize, 0.0);
        for (g, p) in gt.iter().zip(pred) {
            if let (Some(on), Some(b)) = (&g.onsets, &p.body) {
                if !on.is_empty() {
                    raw_parts.push(
                        metrics::motion_beats(b, ctx.beat.order)
                            .and_then(|m| metrics::beat_consistency(on, &m, ctx.beat.sigma_s))
                            .map(|v| (v, on.len())),
                    );
                    let beats = metrics::motion_beats_filtered(b, &ctx.beat, ref_speed);
                    if let Ok(m) = &beats {
                        n_beats += m.len();
                        seconds += b.frames() as f64 / b.fps;
                    }
                    bc_parts.push(beats.and_then(|m| metrics::beat_consistency(on, &m, ctx.beat.filtered_sigma_s)).map(|v| (v, on.len())));
                }
            }
        }
        if seconds > 0.0 {
            row.beat_rate = Some(n_beats as f64 / seconds);
        }
        if bc_parts.is_empty() {
            notes.push("BC: no audio onsets given".into());
        } else {
            row.bc = keep(pooled(bc_parts), "BC", &mut notes);
            row.bc_raw = keep(pooled(raw_parts), "BC (plain)", &mut notes);
        }
    }
    if faces.is_empty() {
        notes.push("no face in both sets: face metrics skipped".into());
    } else {
        let real: Vec<&Seq> = faces.iter().map(|f| f.0).collect();
        let gen: Vec<&Seq> = faces.iter().map(|f| f.1).collect();
        let both = concat(&gen).and_then(|g| Ok((g, concat(&real)?)));
        match both {
            Ok((g, r)) => {
                row.lvd = keep(metrics::lvd(&g, &r), "LVD", &mut notes);
                row.face_l2 = keep(metrics::face_l2(&g, &r), "face L2", &mut notes);
            }
            Err(e) => notes.push(format!("face: {e}")),
        }
        row.lvd_velocity = keep(
            pooled(faces.iter().map(|(r, g)| metrics::lvd_velocity(g, r).map(|v| (v, g.frames() - 1))).collect()),
            "velocity LVD",
            &mut notes,
        );
    }
    row.notes = notes;
    Ok(row)
}

/// [`evaluate_system`] on a [`Comparison`] (a baseline set), notes of the set kept.
pub fn evaluate_comparison(c: &Comparison, ctx: &EvalContext) -> Result<MetricRow, MetricError> {
    let mut row = evaluate_system(&c.system, &c.gt, &c.pred, ctx)?;
    row.notes.splice(0..0, c.notes.iter().cloned());
    Ok(row)
}

fn cell(v: Option<f64>) -> String {
    match v {
        Some(x) if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) => format!("{x:.3e}"),
        Some(x) => format!("{x:.4}"),
        None => "-".into(),
    }
}

fn pm(m: Option<f64>, s: Option<f64>) -> String {
    match (m, s) {
        (Some(m), Some(s)) => format!("{m:.3}±{s:.3}"),
        _ => "-".into(),
    }
}

/// A plain-text table of rows, one system per line (columns with no value in any row dropped).
pub fn format_table(rows: &[MetricRow]) -> String {
    type Col = (&'static str, fn(&MetricRow) -> String);
    let cols: [Col; 17] = [
        ("FGD", |r| cell(r.fgd)),
        ("CCA", |r| cell(r.cca_global)),
        ("CCA/seq", |r| pm(r.cca_seq_mean, r.cca_seq_std)),
        ("CCA-PCA", |r| cell(r.cca_pca_global)),
        ("CCA-PCA/seq", |r| pm(r.cca_pca_seq_mean, r.cca_pca_seq_std)),
        ("CCA-PCAv", |r| cell(r.cca_pca_vel_global)),
        ("CCA-PCAv/seq", |r| pm(r.cca_pca_vel_seq_mean, r.cca_pca_vel_seq_std)),
        ("LVD", |r| cell(r.lvd)),
        ("L2", |r| cell(r.face_l2)),
        ("velLVD", |r| cell(r.lvd_velocity)),
        ("BC", |r| cell(r.bc)),
        ("BC(raw)", |r| cell(r.bc_raw)),
        ("beats/s", |r| cell(r.beat_rate)),
        ("jerk", |r| cell(r.jerk)),
        ("jerk(GT)", |r| cell(r.jerk_gt)),
        ("L1div", |r| cell(r.l1div_pairwise)),
        ("L1div(mean)", |r| cell(r.l1div_from_mean)),
    ];
    let used: Vec<&Col> = cols.iter().filter(|(_, f)| rows.iter().any(|r| f(r) != "-")).collect();
    let mut grid: Vec<Vec<String>> = vec![std::iter::once("system".to_string()).chain(used.iter().map(|c| c.0.to_string())).collect()];
    for r in rows {
        grid.push(std::iter::once(r.system.clone()).chain(used.iter().map(|c| (c.1)(r))).collect());
    }
    let w: Vec<usize> = (0..grid[0].len()).map(|k| grid.iter().map(|g| g[k].chars().count()).max().unwrap_or(0)).collect();
    let mut out = String::new();
    for (i, g) in grid.iter().enumerate() {
        let line: Vec<String> =
            g.iter().enumerate().map(|(k, c)| if k == 0 { format!("{c:<w$}", w = w[k]) } else { format!("{c:>w$}", w = w[k]) }).collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
        if i == 0 {
            out.push_str(&"-".repeat(w.iter().sum::<usize>() + 2 * (w.len() - 1)));
            out.push('\n');
        }
    }
    out
}
