//! `unigesture train face|body|distill|vqvae|fgd|all|bundle|rollouts|config`: train one network
//! from a prepared cache into a run folder, distil a trained body run into a few-step student,
//! train everything and bundle it, assemble a bundle from finished runs, write a bundle's own
//! output for a cache's takes (the VQ-VAE's rollout data), or print a preset config.
//! Ctrl-C stops after the current step with a checkpoint; `--resume` continues exactly.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;
use burn::prelude::Device;
use unigesture_features::AudioFeatures;
use unigesture_models::face::N_EMOTIONS;
use unigesture_train::bundle::{assemble, BundleParts};
use unigesture_train::config::{preset_json, ConfigSource, Overrides};
use unigesture_train::tasks::{body, distill, face, fgd, vqvae, TrainReport};
use unigesture_train::trainer::RunOptions;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// The face generator (audio features + style -> 51 ARKit blendshapes).
    Face(TrainArgs),
    /// The body diffusion denoiser (Transformer-XL memory over consecutive windows).
    Body(TrainArgs),
    /// A few-step body sampler: a copy of the trained body denoiser --teacher trained so that its
    /// K-step DDIM sample (config `student_steps`, 2 by default) matches the teacher's N-step
    /// DDIM sample (`teacher_steps`) from the same noise. Bundle it with `train bundle --distilled`.
    Distill(DistillArgs),
    /// The VQ-VAE that fuses face and body.
    Vqvae(TrainArgs),
    /// The motion autoencoder of the FGD metric.
    Fgd(TrainArgs),
    /// All four in turn into OUT/{face,body,vqvae,fgd}, then the bundle OUT/bundle.
    All(TrainArgs),
    /// Assemble a model bundle from finished runs.
    Bundle(BundleArgs),
    /// Write a bundle's own output (the diffusion's B̂, the face generator's F̂; no fusion) for
    /// the training takes of a cache, as a cache of the same layout: the VQ-VAE's rollout data
    /// (its config's `data.rollouts`, see `train config vqvae`).
    Rollouts(RolloutArgs),
    /// Print a preset training config as JSON (a starting point for --config FILE).
    Config(ConfigArgs),
}

#[derive(clap::Args)]
struct ConfigArgs {
    /// face | body | distill | vqvae | fgd
    network: String,
    /// paper | tiny
    #[arg(long, default_value = "paper")]
    preset: String,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Prepared cache (`unigesture prepare`).
    #[arg(long)]
    cache: PathBuf,
    /// paper | tiny | a .json / .toml training config.
    #[arg(long, default_value = "paper")]
    config: String,
    /// Run folder (for `all`: the parent of the runs and the bundle).
    #[arg(long)]
    out: PathBuf,
    /// Epochs (clears the config's step limit unless --max-steps is given too).
    #[arg(long)]
    epochs: Option<u64>,
    /// Stop after this many optimisation steps.
    #[arg(long)]
    max_steps: Option<u64>,
    #[arg(long)]
    batch: Option<usize>,
    /// Base learning rate.
    #[arg(long)]
    lr: Option<f64>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Keep an exponential moving average of the weights with this decay (e.g. 0.999) and save
    /// it as the model (the config's `train.ema_decay`).
    #[arg(long)]
    ema_decay: Option<f64>,
    /// Face only: fine-tune this pretrained encoder end to end in front of the face generator,
    /// `wav2vec2:DIR[@LAYER]` (or hubert:/wavlm:) - the paper's setting; without it the face
    /// generator reads the cache's features. The conv feature extractor stays frozen.
    #[arg(long, value_name = "SPEC")]
    encoder: Option<String>,
    /// With --encoder: train the conv feature extractor too.
    #[arg(long, requires = "encoder")]
    train_feature_encoder: bool,
    /// VQ-VAE only: also train on this rollout cache (`train rollouts --out`), reconstructing the
    /// networks' own output beside the ground truth (sets the config's `data.rollouts`, keeping
    /// its targets and `with_ground_truth` when it has them; else both targets the rollout, with
    /// the ground truth's windows too: what the demo bundle was trained with).
    #[arg(long, value_name = "DIR")]
    rollouts: Option<PathBuf>,
    /// Face and body: condition on each take's emotion as well as its speaker (BEAT's 8 emotion
    /// classes, from the take's speech id; the model config's `n_emotions` = 8). `generate
    /// --emotion` then picks one (default neutral); `eval` gives every take its own.
    #[arg(long)]
    emotion_styles: bool,
    /// Continue from the run folder's checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    device: super::device::DeviceArg,
}

#[derive(clap::Args)]
struct DistillArgs {
    /// The trained body run folder to distil (`train body --out`); it must come from --cache.
    #[arg(long)]
    teacher: PathBuf,
    /// Teacher DDIM steps N (overrides the config's `teacher_steps`).
    #[arg(long)]
    teacher_steps: Option<usize>,
    /// Student DDIM steps K (overrides the config's `student_steps`).
    #[arg(long)]
    student_steps: Option<usize>,
    /// Audio guidance λ of the teacher's target (overrides the config's `teacher_audio_guidance`;
    /// for a teacher trained with `audio_mask_prob > 0`): the student learns the guided sample and
    /// gives it without guidance of its own, at that λ only (`train bundle` makes it the bundle's
    /// default).
    #[arg(long)]
    audio_guidance: Option<f64>,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(clap::Args)]
struct RolloutArgs {
    /// Model bundle folder whose networks make the rollouts; default: the embedded demo bundle.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The prepared cache (`unigesture prepare`) the bundle was trained on.
    #[arg(long)]
    cache: PathBuf,
    /// Folder of the rollout cache to write.
    #[arg(long)]
    out: PathBuf,
    /// Sampler of the body diffusion, as `generate`'s (ddim, ddpm, distilled); default what
    /// `generate` runs with the bundle: its distilled student when it has one, else ddim on the
    /// bundle's own DDIM steps (`train bundle --ddim-steps`; 50 without); --steps alone: ddim.
    #[arg(long, value_parser = ["ddim", "ddpm", "distilled"])]
    sampler: Option<String>,
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of take i's diffusion noise: seed + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// No per-take lines.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    device: super::device::DeviceArg,
}

#[derive(clap::Args)]
struct BundleArgs {
    #[arg(long)]
    face: PathBuf,
    #[arg(long)]
    body: PathBuf,
    #[arg(long)]
    vqvae: PathBuf,
    #[arg(long)]
    fgd: Option<PathBuf>,
    /// A distilled student of the body run (`train distill --out`), stored as body_distilled/;
    /// `generate`, `demo`, `live` and `train rollouts` then run it unless --sampler, --steps or
    /// --eta say otherwise.
    #[arg(long)]
    distilled: Option<PathBuf>,
    /// The DDIM steps `generate`, `demo` and `live` run with this bundle for `--sampler ddim`
    /// without --steps, and by default when the bundle has no student (default 50); choose it by
    /// `eval --sampler ddim-50,ddim-10,…`.
    #[arg(long)]
    ddim_steps: Option<usize>,
    /// The audio guidance scale λ `generate`, `demo` and `live` sample with by default (for a
    /// body trained with `audio_mask_prob > 0`; choose it by `eval --audio-guidance 0,0.5,1`).
    /// Default: the scale the --distilled student was trained on (`train distill
    /// --audio-guidance`), else 0.
    #[arg(long)]
    audio_guidance: Option<f64>,
    /// The output face is the face generator's F̂; the VQ-VAE reads F̂ and B̂ and gives the body
    /// (default: the paper's fused face). For a fusion whose face reconstruction is coarser than
    /// the face generator's own output: compare `eval --ablate-vqvae`'s face rows.
    #[arg(long)]
    face_from_generator: bool,
    /// Bundle folder to write.
    #[arg(long)]
    out: PathBuf,
}

/// The audio front end named by `spec` (see `unigesture_encoders::from_spec`), its pretrained
/// encoder (if any) on `device`.
pub fn audio_front_end(spec: &str, device: &Device) -> anyhow::Result<Box<dyn AudioFeatures>> {
    unigesture_encoders::from_spec_on(spec, device).with_context(|| format!("loading the audio front end {spec:?}"))
}

fn stop_flag() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    // A second Ctrl-C exits at once.
    let _ = ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            eprintln!("\ninterrupted again: exiting without waiting for the checkpoint");
            std::process::exit(130);
        }
        eprintln!("\nCtrl-C: stopping after this step and writing a checkpoint (Ctrl-C again to quit now)");
    });
    stop
}

impl TrainArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            epochs: self.epochs,
            max_steps: self.max_steps,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            checkpoint_every: self.checkpoint_every,
            ema_decay: self.ema_decay,
        }
    }

    fn options(&self, run: &Path, label: &str, stop: &Arc<AtomicBool>) -> anyhow::Result<RunOptions> {
        let mut o = RunOptions::new(run);
        o.devices = self.device.all()?;
        o.resume = self.resume;
        o.show_progress = !self.quiet;
        o.stop = stop.clone();
        o.label = label.into();
        Ok(o)
    }
}

fn write_args(run: &Path) -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let json = serde_json::json!({ "argv": args, "cwd": std::env::current_dir().ok() });
    unigesture_io::write_atomic(&run.join("args.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    Ok(())
}

fn print_report(what: &str, r: &TrainReport) {
    let f = |v: Option<f32>| v.map_or("-".to_string(), |v| format!("{v:.5}"));
    println!(
        "{what}: {} steps ({} now, {:.2} steps/s, {:.1} s){}; loss {} -> {}, valid {}; {} params; {} train / {} valid windows; run {}",
        r.steps,
        r.steps_this_run,
        r.steps_per_second(),
        r.seconds,
        if r.interrupted { ", stopped early (resume with --resume)" } else { "" },
        f(r.first_loss),
        f(r.last_loss),
        f(r.last_valid_loss),
        r.params,
        r.train_windows,
        r.valid_windows,
        r.run_dir.display()
    );
}

/// `--config` as a preset or an existing file (a missing file is named together with the presets).
fn config_source(config: &str) -> anyhow::Result<ConfigSource> {
    let src = ConfigSource::parse(config);
    if !src.is_preset() && !Path::new(config).is_file() {
        anyhow::bail!("--config {config}: no such file, and not a preset (the presets are `paper` and `tiny`)");
    }
    Ok(src)
}

fn train_one(which: &str, a: &TrainArgs, run: &Path, stop: &Arc<AtomicBool>) -> anyhow::Result<TrainReport> {
    train_one_with(which, a, None, run, stop)
}

fn train_one_with(
    which: &str,
    a: &TrainArgs,
    distill: Option<&DistillArgs>,
    run: &Path,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<TrainReport> {
    let src = config_source(&a.config)?;
    let o = a.options(run, which, stop)?;
    let ctx = || format!("training {which} from {} into {}", a.cache.display(), run.display());
    unigesture_train::run::check_new_run(run, a.resume).with_context(ctx)?;
    // The outermost folder this command creates (none when the run folder exists).
    let created = run.ancestors().take_while(|p| !p.as_os_str().is_empty() && !p.exists()).last().map(Path::to_path_buf);
    std::fs::create_dir_all(run).with_context(|| format!("creating {}", run.display()))?;
    write_args(run)?;
    let r = train_network(which, a, distill, &src, &o);
    if let (Err(_), Some(created)) = (&r, created) {
        // Refused before training started (bad cache, config, ...): leave no folder behind that
        // holds nothing but the command line.
        let only_args = std::fs::read_dir(run).map(|d| d.flatten().all(|e| e.file_name() == "args.json")).unwrap_or(false);
        if only_args {
            let _ = std::fs::remove_dir_all(created);
        }
    }
    let r = r.with_context(ctx)?;
    print_report(which, &r);
    Ok(r)
}

fn train_network(
    which: &str,
    a: &TrainArgs,
    distill: Option<&DistillArgs>,
    src: &ConfigSource,
    o: &RunOptions,
) -> anyhow::Result<TrainReport> {
    let ov = a.overrides();
    Ok(match which {
        "face" => face::train_face(
            &a.cache,
            src,
            |c| {
                ov.apply(c);
                if a.emotion_styles {
                    c.model.n_emotions = N_EMOTIONS;
                }
                if let Some(spec) = &a.encoder {
                    let mut e = face::encoder::FaceEncoderConfig::new(spec.clone());
                    e.freeze_feature_encoder = !a.train_feature_encoder;
                    c.encoder = Some(e);
                }
            },
            o,
        )?,
        "body" => body::train_body(
            &a.cache,
            src,
            |c| {
                ov.apply(c);
                if a.emotion_styles {
                    c.model.n_emotions = Some(N_EMOTIONS);
                }
            },
            o,
        )?,
        "distill" => {
            let Some(d) = distill else { anyhow::bail!("distill: no --teacher given") };
            let adjust = |c: &mut distill::DistillTrainConfig| {
                ov.apply(c);
                c.teacher_steps = d.teacher_steps.unwrap_or(c.teacher_steps);
                c.student_steps = d.student_steps.unwrap_or(c.student_steps);
                c.teacher_audio_guidance = d.audio_guidance.unwrap_or(c.teacher_audio_guidance);
            };
            distill::train_distill(&a.cache, &d.teacher, src, adjust, o)?
        }
        "vqvae" => {
            let adjust = |c: &mut vqvae::VqTrainConfig| {
                ov.apply(c);
                if let Some(dir) = &a.rollouts {
                    use vqvae::RolloutTarget::Rollout;
                    let (body_target, face_target, with_ground_truth) =
                        c.data.rollouts.as_ref().map_or((Rollout, Rollout, true), |r| (r.body_target, r.face_target, r.with_ground_truth));
                    // absolute, so that the config saved beside the run still names it from elsewhere
                    let cache = std::path::absolute(dir).unwrap_or_else(|_| dir.clone());
                    c.data.rollouts = Some(vqvae::VqRollouts { cache, body_target, face_target, with_ground_truth });
                }
            };
            let (r, usage) = vqvae::train_vqvae(&a.cache, src, adjust, o)?;
            for u in usage {
                println!(
                    "codebook {}: {}/{} codes used, perplexity {:.1}, {} dead, {} restarted",
                    u.name, u.used, u.size, u.perplexity, u.dead, u.restarts
                );
            }
            r
        }
        "fgd" => fgd::train_fgd(&a.cache, src, |c| ov.apply(c), o)?,
        _ => unreachable!("subcommand names"),
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let What::Body(a) | What::Vqvae(a) | What::Fgd(a) | What::Distill(DistillArgs { train: a, .. }) = &args.what {
        if a.encoder.is_some() {
            anyhow::bail!("--encoder fine-tunes the face generator's encoder: it applies to `train face` and `train all` only");
        }
    }
    if let What::Vqvae(a) | What::Fgd(a) | What::Distill(DistillArgs { train: a, .. }) = &args.what {
        if a.emotion_styles {
            anyhow::bail!(
                "--emotion-styles conditions the face and body networks: it applies to `train face`, `train body` and `train all` (a student takes its teacher's)"
            );
        }
    }
    if let What::Face(a) | What::Body(a) | What::Fgd(a) | What::All(a) | What::Distill(DistillArgs { train: a, .. }) = &args.what {
        if a.rollouts.is_some() {
            anyhow::bail!("--rollouts is the VQ-VAE's training data: it applies to `train vqvae` only");
        }
    }
    match args.what {
        What::Face(a) => train_one("face", &a, &a.out.clone(), &stop_flag()).map(|_| ()),
        What::Body(a) => train_one("body", &a, &a.out.clone(), &stop_flag()).map(|_| ()),
        What::Distill(d) => train_one_with("distill", &d.train, Some(&d), &d.train.out.clone(), &stop_flag()).map(|_| ()),
        What::Vqvae(a) => train_one("vqvae", &a, &a.out.clone(), &stop_flag()).map(|_| ()),
        What::Fgd(a) => train_one("fgd", &a, &a.out.clone(), &stop_flag()).map(|_| ()),
        What::All(a) => {
            let stop = stop_flag();
            for which in ["face", "body", "vqvae", "fgd"] {
                let r = train_one(which, &a, &a.out.join(which), &stop)?;
                if r.interrupted {
                    println!("stopped; run the same command with --resume to continue");
                    return Ok(());
                }
            }
            let parts = BundleParts {
                fgd: Some(a.out.join("fgd")),
                ..BundleParts::new(a.out.join("face"), a.out.join("body"), a.out.join("vqvae"))
            };
            bundle(&parts, &a.out.join("bundle"))
        }
        What::Config(c) => {
            println!("{}", preset_json(&c.network, &ConfigSource::parse(&c.preset))?);
            Ok(())
        }
        What::Bundle(b) => {
            let parts = BundleParts {
                face: b.face,
                body: b.body,
                vqvae: b.vqvae,
                fgd: b.fgd,
                distilled: b.distilled,
                ddim_steps: b.ddim_steps,
                audio_guidance: b.audio_guidance,
                fused_face: !b.face_from_generator,
            };
            bundle(&parts, &b.out)
        }
        What::Rollouts(r) => rollouts(&r),
    }
}

/// `train rollouts`: every training take's audio (the cache's waveform) through the bundle's
/// face generator and body diffusion, no fusion, written as a derived cache
/// (`unigesture_train::cache::write_derived`): body and face replaced, the rest the source's.
fn rollouts(a: &RolloutArgs) -> anyhow::Result<()> {
    use unigesture_data::Split;
    use unigesture_generate::GenerateOptions;
    use unigesture_train::arrays::Matrix;
    use unigesture_train::cache::{i16_to_sample, CacheMeta, WAVE_RATE};

    let g = super::generate::load_generator(a.model.as_ref(), &a.device)?;
    let meta = CacheMeta::read(&a.cache).with_context(|| format!("reading the cache {}", a.cache.display()))?;
    let (bd, fd) = (g.bundle().body_config.pose_dim, g.bundle().face_config.out_dim);
    if (bd, fd) != (meta.dims.body, meta.dims.face) || (g.fps() - meta.fps).abs() > 1e-9 {
        anyhow::bail!(
            "the bundle {} (body {bd}, face {fd} wide, {} fps) does not fit the cache {} (body {}, face {}, {} fps)",
            g.label,
            g.fps(),
            a.cache.display(),
            meta.dims.body,
            meta.dims.face,
            meta.fps
        );
    }
    let sampler = super::generate::sampler_choice(a.sampler.as_deref(), a.steps, None, g.default_ddim_steps(), g.default_sampler())?;
    let audio_guidance = g.default_audio_guidance();
    let names: Vec<&str> = meta.face_names.iter().map(String::as_str).collect();
    let t0 = std::time::Instant::now();
    let mut n = 0u64;
    let about = serde_json::json!({
        "what": "rollouts: the bundle's B̂ and F̂ (no fusion)", "bundle": g.label,
        "sampler": unigesture_generate::sampler_name(&sampler), "audio_guidance": audio_guidance, "seed": a.seed,
    });
    let derived = unigesture_train::cache::write_derived(&a.cache, &a.out, &[Split::Train], about, |t, arrays| {
        let key = meta
            .styles
            .get(t.style)
            .ok_or_else(|| format!("style {} is outside meta.json's style table ({} styles)", t.style, meta.styles.len()))?;
        let style = g.resolve_style(key)?;
        let emotion = match g.has_emotions() {
            false => 0,
            true => unigesture_train::dataset::take_emotion(&t.id).ok_or_else(|| {
                format!("take {:?} is not named as a BEAT take, so it has no emotion for the bundle's emotion styles", t.id)
            })?,
        };
        // the networks' own F̂ and B̂, as the fusion reads them at generation (no eyes: they are
        // added to the output face after the fusion)
        let opts = GenerateOptions {
            style,
            emotion,
            seed: a.seed + n,
            sampler,
            audio_guidance,
            fusion: false,
            eyes: false,
            ..GenerateOptions::default()
        };
        n += 1;
        let wav = unigesture_audio::Waveform::new(arrays.wave.iter().map(|&v| i16_to_sample(v)).collect(), WAVE_RATE);
        let out = g.generate(&wav, &opts)?;
        if out.frames.abs_diff(t.frames) > 2 {
            return Err(
                format!("generated {} frames for its {} (the audio's length does not fit the motion's)", out.frames, t.frames).into()
            );
        }
        // The last frame repeated (or frames dropped) to the take's exact length.
        let fit = |v: Vec<f32>, dim: usize| {
            let mut v = v;
            v.truncate(t.frames * dim);
            while v.len() < t.frames * dim {
                let last = v[v.len() - dim..].to_vec();
                v.extend(last);
            }
            Matrix::new(t.frames, dim, v)
        };
        let face = out.face.with_names(&names);
        if !a.quiet {
            println!("{}: {} frames, {:.1} s", t.id, t.frames, out.timings.total_s);
        }
        Ok((fit(out.body_features, bd), fit(face.weights, fd)))
    })
    .with_context(|| format!("writing rollouts of {} into {}", a.cache.display(), a.out.display()))?;
    let frames: usize = derived.takes.iter().map(|t| t.frames).sum();
    println!(
        "rollouts: {} training takes, {frames} frames ({:.0} s of motion) in {:.1} s; cache {}",
        derived.takes.len(),
        frames as f64 / meta.fps,
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

fn bundle(parts: &BundleParts, out: &Path) -> anyhow::Result<()> {
    let b = assemble(parts, out, &Device::flex()).with_context(|| format!("assembling the bundle {}", out.display()))?;
    println!(
        "bundle {}: face ({}{}), body ({}{}){}, vqvae{}{}; {} styles: {}",
        out.display(),
        b.meta.face.audio_features,
        if b.face_config.n_emotions > 0 { ", emotion styles" } else { "" },
        b.meta.body.audio_features,
        if b.body_config.emotions() > 0 { ", emotion styles" } else { "" },
        b.body_distilled.as_ref().map(|d| format!(", distilled body ({} steps)", d.steps)).unwrap_or_default(),
        if b.meta.fused_face == Some(false) { " (the body; the face is the face generator's)" } else { "" },
        if b.fgd.is_some() { ", fgd" } else { "" },
        b.meta.styles.len(),
        b.meta.styles.join(", ")
    );
    Ok(())
}
