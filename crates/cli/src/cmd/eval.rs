//! `unigesture eval`: generate for every take of a split with one or more model bundles and
//! score them with the paper's metrics next to the baselines; writes `report.md`,
//! `report.json` and PNG plots (see `unigesture_eval::eval`).

use std::path::PathBuf;

use anyhow::{bail, Context};
use unigesture_data::{Split, SplitScheme};
use unigesture_eval::eval::run::{run as run_eval, EvalConfig, Progress};
use unigesture_generate::DEFAULT_DDIM_STEPS;
use unigesture_models::diffusion::{Sampler, Spacing};

#[derive(clap::Args)]
pub struct Args {
    /// Model bundle folder (from `unigesture train bundle`); repeat for ablation rows (table 3).
    #[arg(long, required = true)]
    pub model: Vec<PathBuf>,
    /// BEAT-layout data folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Split to evaluate: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: Split,
    /// Split rule: beat (BEAT's own, by speech id) or paper (8:1:1).
    #[arg(long, default_value = "beat")]
    pub scheme: SplitScheme,
    /// Output folder for report.md, report.json and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// DDIM steps (respaced). Default 50.
    #[arg(long)]
    pub steps: Option<usize>,
    /// DDIM stochasticity η: 0 deterministic (default), 1 the DDPM posterior variance.
    #[arg(long)]
    pub eta: Option<f64>,
    /// Sampler: ddim (fast, --steps), ddim-K (K steps evenly respaced over 0…T−1),
    /// ddim-K-trailing (K steps ending at T−1, the first one T/K long), ddpm (all T steps, the paper) or
    /// distilled (each bundle's distilled body student, its own steps). Repeat it or give a
    /// comma list (`ddpm,ddim-50,ddim-2,distilled`) for one row per sampler and bundle. Default:
    /// ddim.
    #[arg(long, value_delimiter = ',')]
    pub sampler: Vec<String>,
    /// Seeds per take (seed, seed+1, …); FGD and diversity pool over all of them.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// First seed (also seeds the noise baseline).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Guidance scale γ of eq. 5 (1 = reference).
    #[arg(long, default_value_t = 1.0)]
    pub guidance: f64,
    /// Audio guidance scales λ (as `generate --audio-guidance`; 0 = off), comma-separated: each
    /// sampler's rows once per scale.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub audio_guidance: Vec<f64>,
    /// Also evaluate each model without the VQ-VAE fusion (the "- VQVAE" ablation rows, scored on
    /// the fused rows' own diffusion and face outputs), and the ground truth through each
    /// bundle's VQ-VAE alone (the row "GT through the VQ-VAE": the fusion's ceiling).
    #[arg(long)]
    pub ablate_vqvae: bool,
    /// Score the networks' face without the blinks and gaze `generate` samples onto it (the
    /// paper's setting; face L2 and LVD otherwise count blinks and glances that no audio decides).
    #[arg(long)]
    pub no_eyes: bool,
    /// Also evaluate every model row with each take's audio replaced by the next take of its
    /// speaker's (the audio-sensitivity check: a model that follows the speech loses its sync
    /// scores there).
    #[arg(long)]
    pub audio_swapped: bool,
    /// Evaluate at most this many takes of the split (evenly spaced).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Train-split takes the PCA of the PCA-8 CCA variant is fitted on.
    #[arg(long, default_value_t = 40)]
    pub pca_takes: usize,
    /// FGD window stride in frames (0: a quarter of the encoder's window).
    #[arg(long, default_value_t = 0)]
    pub fgd_stride: usize,
    #[command(flatten)]
    pub device: super::device::DeviceArg,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let samplers = if a.sampler.is_empty() {
        vec![super::generate::sampler_choice(None, a.steps, a.eta, DEFAULT_DDIM_STEPS, Sampler::ddim(DEFAULT_DDIM_STEPS, 0.0))?]
    } else {
        let mut v = Vec::new();
        for s in &a.sampler {
            let one = match s.strip_prefix("ddim-") {
                Some(k) => {
                    let (k, spacing) = match k.strip_suffix("-trailing") {
                        Some(k) => (k, Spacing::Trailing),
                        None => (k, Spacing::Linspace),
                    };
                    let k: usize =
                        k.parse().with_context(|| format!("--sampler {s}: ddim-K or ddim-K-trailing needs a number of steps"))?;
                    let mut one = super::generate::sampler_choice(Some("ddim"), Some(k), a.eta, k, Sampler::ddim(k, 0.0))?;
                    if let Sampler::Ddim { spacing: placed, .. } = &mut one {
                        *placed = spacing;
                    }
                    one
                }
                None if ["ddim", "ddpm", "distilled"].contains(&s.as_str()) => {
                    let steps = if s == "ddim" { a.steps } else { None };
                    let eta = if s == "ddpm" { None } else { a.eta };
                    super::generate::sampler_choice(Some(s), steps, eta, DEFAULT_DDIM_STEPS, Sampler::ddim(DEFAULT_DDIM_STEPS, 0.0))?
                }
                None => bail!("--sampler {s}: expected ddim, ddim-K, ddim-K-trailing, ddpm or distilled"),
            };
            v.push(one);
        }
        v
    };
    if !a.guidance.is_finite() {
        bail!("--guidance {} is not a number", a.guidance);
    }
    if let Some(l) = a.audio_guidance.iter().find(|l| !l.is_finite()) {
        bail!("--audio-guidance {l} is not a number");
    }
    let mut cfg = EvalConfig::new(a.model, a.data, a.out);
    cfg.split = a.split;
    cfg.scheme = a.scheme;
    cfg.samplers = samplers;
    cfg.guidance = a.guidance;
    cfg.audio_guidance = a.audio_guidance;
    cfg.seeds = a.seeds;
    cfg.seed = a.seed;
    cfg.ablate_vqvae = a.ablate_vqvae;
    cfg.eyes = !a.no_eyes;
    cfg.audio_swapped = a.audio_swapped;
    cfg.limit = a.limit;
    cfg.pca_takes = a.pca_takes;
    cfg.fgd_stride = a.fgd_stride;
    cfg.device = a.device.one("eval")?;
    let (report, files) = run_eval(&cfg, &mut |p| match p {
        Progress::Loaded { takes, skipped, pca_takes } => {
            eprintln!("{takes} takes of the {} split ({skipped} skipped); PCA fitted on {pca_takes} takes", cfg.split)
        }
        Progress::Generated { system, done, total } => eprintln!("{system}: {done}/{total} takes generated"),
    })
    .with_context(|| format!("evaluating on {}", cfg.data.display()))?;
    print!("{}", unigesture_eval::system::format_table(&report.systems.iter().map(|s| s.summary.clone()).collect::<Vec<_>>()));
    for n in &report.notes {
        eprintln!("note: {n}");
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
