//! `unigesture metrics --gt PATH... --pred PATH... [--audio PATH...] [--fgd DIR] [--json OUT]`:
//! every metric between two sets of motion files (BVH body and/or BEAT face JSON), paired by
//! take name (file stem), resampled to 30 fps and trimmed to a common length when they differ
//! by at most `--tolerance` frames (refused otherwise); see `unigesture_eval::align`.
//!
//! The CCA-PCA columns project on a PCA fit on the ground-truth frames given here (there is no
//! train split on this command; `unigesture eval` fits it on the train split). FGD needs a
//! trained FGD encoder (`--fgd` a bundle or an FGD run). `--baselines` adds the baseline rows
//! built from the ground truth (GT vs itself, mean pose, another take of the same speaker,
//! time reversal, matched noise).

use std::path::PathBuf;

use anyhow::{bail, Context};
use burn::prelude::Device;
use unigesture_eval::align::{load_pair, pair_files};
use unigesture_eval::baselines::{baseline, Baseline};
use unigesture_eval::fgd_encoder::FgdEncoder;
use unigesture_eval::metrics::{BeatParams, Pca, Seq};
use unigesture_eval::system::{evaluate_comparison, evaluate_system, format_table, EvalContext, LatentEncoder};

#[derive(clap::Args)]
pub struct Args {
    /// Ground-truth files (.bvh and/or BEAT face .json), one take per file stem.
    #[arg(long, num_args = 1.., required = true)]
    gt: Vec<PathBuf>,
    /// Predicted files, named like the ground truth they are scored against.
    #[arg(long, num_args = 1.., required = true)]
    pred: Vec<PathBuf>,
    /// Speech audio per take (same stems), for beat consistency.
    #[arg(long, num_args = 1..)]
    audio: Vec<PathBuf>,
    /// A model bundle or an FGD training run with the FGD encoder (FGD is skipped without it).
    #[arg(long)]
    fgd: Option<PathBuf>,
    /// FGD window stride in frames (0: a quarter window).
    #[arg(long, default_value_t = 0)]
    fgd_stride: usize,
    /// Write the rows as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Largest length difference (frames at 30 fps) that is trimmed instead of refused.
    #[arg(long, default_value_t = 15)]
    tolerance: usize,
    /// Dimensions of the PCA before the low-dimensional CCA.
    #[arg(long, default_value_t = 8)]
    pca_dims: usize,
    /// Also score the baselines built from the ground truth.
    #[arg(long)]
    baselines: bool,
    /// Seed of the noise baseline.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    for (what, p) in
        a.gt.iter().map(|p| ("--gt", p)).chain(a.pred.iter().map(|p| ("--pred", p))).chain(a.audio.iter().map(|p| ("--audio", p)))
    {
        if !p.is_file() {
            bail!("{what} {}: {}", p.display(), if p.exists() { "not a file" } else { "no such file" });
        }
    }
    let (pairs, mut notes) = pair_files(&a.gt, &a.pred, &a.audio)?;
    let mut gt = Vec::new();
    let mut pred = Vec::new();
    for p in &pairs {
        let l = load_pair(p, a.tolerance, &mut notes)?;
        gt.push(l.gt);
        pred.push(l.pred);
    }
    for n in &notes {
        eprintln!("note: {n}");
    }
    let device = Device::flex();
    let enc = match &a.fgd {
        Some(dir) => {
            Some(FgdEncoder::load(dir, a.fgd_stride, &device).with_context(|| format!("loading the FGD encoder from {}", dir.display()))?)
        }
        None => {
            eprintln!("note: FGD skipped (no --fgd encoder given)");
            None
        }
    };
    let bodies: Vec<Seq> = gt.iter().filter_map(|t| t.body.clone()).collect();
    let pca = if bodies.is_empty() {
        None
    } else {
        let n: usize = bodies.iter().map(Seq::frames).sum();
        let k = a.pca_dims.min(bodies[0].dim).min(n);
        if k == 0 {
            bail!("--pca-dims must be at least 1");
        }
        Some(Pca::fit(&bodies, k).context("PCA on the ground truth")?)
    };
    let ctx = EvalContext { pca: pca.as_ref(), beat: BeatParams::default(), fgd: enc.as_ref().map(|e| e as &dyn LatentEncoder) };
    let mut rows = vec![evaluate_system("prediction", &gt, &pred, &ctx)?];
    if a.baselines {
        for b in Baseline::ALL {
            match baseline(b, &gt, a.seed) {
                Ok(c) => rows.push(evaluate_comparison(&c, &ctx)?),
                Err(e) => eprintln!("note: baseline '{}' skipped: {e}", b.name()),
            }
        }
    }
    println!("{} takes, {} frames at 30 fps", rows[0].takes, rows[0].frames);
    print!("{}", format_table(&rows));
    for r in &rows {
        for n in &r.notes {
            eprintln!("note ({}): {n}", r.system);
        }
    }
    if let Some(out) = &a.json {
        let text = serde_json::to_string_pretty(&rows)?;
        unigesture_io::write_atomic(out, text.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
