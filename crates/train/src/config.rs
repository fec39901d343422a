//! Training configs: one serde struct per network, with `paper` and `tiny` presets, read from a
//! JSON or TOML file or named by preset (`--config paper|tiny|FILE`).
//!
//! Data widths (audio features, styles, pose and face dims) come from the cache: a preset takes
//! them from it; a config file that names different ones is refused with both values.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;
use unigesture_models::strict;

use crate::error::{Result, TrainError};

/// Where a config comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigSource {
    Paper,
    Tiny,
    File(std::path::PathBuf),
}

impl ConfigSource {
    /// `"paper"`, `"tiny"` or a path.
    pub fn parse(s: &str) -> Self {
        match s {
            "paper" => Self::Paper,
            "tiny" => Self::Tiny,
            p => Self::File(p.into()),
        }
    }

    pub fn is_preset(&self) -> bool {
        !matches!(self, Self::File(_))
    }

    pub fn name(&self) -> String {
        match self {
            Self::Paper => "paper".into(),
            Self::Tiny => "tiny".into(),
            Self::File(p) => p.display().to_string(),
        }
    }
}

/// Read a config file (`.json` or `.toml`).
/// A key the config does not have is an error naming it and the closest one it has
/// ([`unigesture_models::strict`]).
pub fn read_file<C: DeserializeOwned + Serialize>(path: &Path) -> Result<C> {
    let text = unigesture_io::read_to_string(path)?;
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => strict::from_toml(&text).map_err(|e| TrainError::parse(path, e)),
        Some("json") => strict::from_json(&text).map_err(|e| TrainError::parse(path, e)),
        _ => Err(TrainError::config(path.display(), "config files end in .json or .toml (or use the presets `paper`, `tiny`)")),
    }
}

/// Set a data width from the cache (a preset, or 0 in a file: "the cache's") or check it (a
/// file's other values).
pub(crate) fn fit_dim(field: &mut usize, cache: usize, what: &str, src: &ConfigSource) -> Result<()> {
    if src.is_preset() || *field == 0 {
        *field = cache;
        Ok(())
    } else if *field != cache {
        Err(TrainError::config(src.name(), format!("{what} is {field} in the config but {cache} in the cache")))
    } else {
        Ok(())
    }
}

/// Command-line overrides of a training config (`--epochs`, `--max-steps`, `--batch`, `--lr`,
/// `--seed`, `--checkpoint-every`, `--ema-decay`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    pub epochs: Option<u64>,
    pub max_steps: Option<u64>,
    pub batch: Option<usize>,
    pub lr: Option<f64>,
    pub seed: Option<u64>,
    pub checkpoint_every: Option<u64>,
    pub ema_decay: Option<f64>,
}

/// The parts of every network's training config the overrides touch.
pub trait TrainConfigParts {
    fn loop_mut(&mut self) -> &mut crate::trainer::LoopConfig;
    fn optim_mut(&mut self) -> &mut crate::optim::OptimConfig;
}

impl Overrides {
    /// Apply to `c`. `--epochs` without `--max-steps` clears a preset's step limit.
    pub fn apply<C: TrainConfigParts>(&self, c: &mut C) {
        let l = c.loop_mut();
        if let Some(e) = self.epochs {
            l.epochs = e;
            if self.max_steps.is_none() {
                l.max_steps = None;
            }
        }
        if let Some(m) = self.max_steps {
            l.max_steps = Some(m);
        }
        if let Some(b) = self.batch {
            l.batch = b;
        }
        if let Some(s) = self.seed {
            l.seed = s;
        }
        if let Some(k) = self.checkpoint_every {
            l.checkpoint_every = k;
        }
        if let Some(d) = self.ema_decay {
            l.ema_decay = Some(d);
        }
        if let Some(lr) = self.lr {
            c.optim_mut().lr = lr;
        }
    }
}

macro_rules! parts {
    ($($t:ty),*) => {$(
        impl TrainConfigParts for $t {
            fn loop_mut(&mut self) -> &mut crate::trainer::LoopConfig { &mut self.train }
            fn optim_mut(&mut self) -> &mut crate::optim::OptimConfig { &mut self.optim }
        }
    )*};
}
parts!(
    crate::tasks::face::FaceTrainConfig,
    crate::tasks::body::BodyTrainConfig,
    crate::tasks::distill::DistillTrainConfig,
    crate::tasks::vqvae::VqTrainConfig,
    crate::tasks::fgd::FgdTrainConfig
);

/// The preset `src` (paper or tiny) of network `task` (face, body, vqvae, fgd) as pretty JSON, a
/// starting point for a config file. Data widths are placeholders filled from the cache.
pub fn preset_json(task: &str, src: &ConfigSource) -> Result<String> {
    use crate::tasks::{
        body::BodyTrainConfig, distill::DistillTrainConfig, face::FaceTrainConfig, fgd::FgdTrainConfig, vqvae::VqTrainConfig,
    };
    let paper = match src {
        ConfigSource::Paper => true,
        ConfigSource::Tiny => false,
        ConfigSource::File(p) => return Err(TrainError::config(p.display(), "presets are `paper` and `tiny`")),
    };
    let v = match (task, paper) {
        ("face", true) => serde_json::to_value(FaceTrainConfig::paper()),
        ("face", false) => serde_json::to_value(FaceTrainConfig::tiny()),
        ("body", true) => serde_json::to_value(BodyTrainConfig::paper()),
        ("body", false) => serde_json::to_value(BodyTrainConfig::tiny()),
        ("distill", true) => serde_json::to_value(DistillTrainConfig::paper()),
        ("distill", false) => serde_json::to_value(DistillTrainConfig::tiny()),
        ("vqvae", true) => serde_json::to_value(VqTrainConfig::paper()),
        ("vqvae", false) => serde_json::to_value(VqTrainConfig::tiny()),
        ("fgd", true) => serde_json::to_value(FgdTrainConfig::paper()),
        ("fgd", false) => serde_json::to_value(FgdTrainConfig::tiny()),
        (other, _) => return Err(TrainError::config(other, "networks are face, body, distill, vqvae, fgd")),
    }
    .expect("configs serialise");
    Ok(serde_json::to_string_pretty(&v).expect("json"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cache::Dims;
    use crate::run::DataInfo;
    use crate::tasks::face::FaceTrainConfig;
    use crate::tasks::vqvae::VqTrainConfig;

    fn info() -> DataInfo {
        DataInfo {
            audio_features: "mel".into(),
            fps: 30.0,
            dims: Dims { body: 453, face: 51, audio: 84 },
            styles: vec!["1_wayne".into(), "2_scott".into()],
            face_names: vec![],
        }
    }

    #[test]
    fn presets_fit_the_cache_and_files_are_checked() {
        let c = FaceTrainConfig::resolve(&ConfigSource::Tiny, &info()).unwrap();
        assert_eq!((c.model.audio_dim, c.model.n_styles, c.model.out_dim), (84, 2, 51));
        let dir = tempfile::tempdir().unwrap();
        // A JSON file written from the preset (with the cache's widths) loads as is.
        let json = dir.path().join("face.json");
        std::fs::write(&json, serde_json::to_string(&c).unwrap()).unwrap();
        let f = FaceTrainConfig::resolve(&ConfigSource::File(json.clone()), &info()).unwrap();
        assert_eq!(f, c);
        // The same as TOML.
        let toml_path = dir.path().join("face.toml");
        std::fs::write(&toml_path, toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(FaceTrainConfig::resolve(&ConfigSource::File(toml_path), &info()).unwrap(), c);
        // The untouched preset has the paper's 768-d wav2vec features: refused for a mel cache.
        std::fs::write(&json, preset_json("face", &ConfigSource::Paper).unwrap()).unwrap();
        let e = FaceTrainConfig::resolve(&ConfigSource::File(json.clone()), &info()).unwrap_err().to_string();
        assert!(e.contains("model.audio_dim is 768 in the config but 84 in the cache"), "{e}");
        // A width of 0 in a file is the cache's (one file for caches of any widths).
        let mut zero = c.clone();
        (zero.model.audio_dim, zero.model.n_styles, zero.model.out_dim) = (0, 0, 0);
        std::fs::write(&json, serde_json::to_string(&zero).unwrap()).unwrap();
        assert_eq!(FaceTrainConfig::resolve(&ConfigSource::File(json.clone()), &info()).unwrap(), c);
        std::fs::write(&json, "{\"model\": 3}").unwrap();
        let e = FaceTrainConfig::resolve(&ConfigSource::File(json.clone()), &info()).unwrap_err().to_string();
        assert!(e.contains("face.json"), "{e}");
        let e = FaceTrainConfig::resolve(&ConfigSource::File(dir.path().join("x.yaml")), &info()).unwrap_err().to_string();
        assert!(e.contains("x.yaml"), "{e}");
    }

    #[test]
    fn every_preset_reads_back_and_a_misspelt_key_is_refused() {
        use crate::tasks::{body::BodyTrainConfig, distill::DistillTrainConfig, fgd::FgdTrainConfig};
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.json");
        for preset in [ConfigSource::Paper, ConfigSource::Tiny] {
            for task in ["face", "body", "distill", "vqvae", "fgd"] {
                std::fs::write(&p, preset_json(task, &preset).unwrap()).unwrap();
                let r = match task {
                    "face" => read_file::<FaceTrainConfig>(&p).map(|_| ()),
                    "body" => read_file::<BodyTrainConfig>(&p).map(|_| ()),
                    "distill" => read_file::<DistillTrainConfig>(&p).map(|_| ()),
                    "vqvae" => read_file::<VqTrainConfig>(&p).map(|_| ()),
                    _ => read_file::<FgdTrainConfig>(&p).map(|_| ()),
                };
                r.unwrap_or_else(|e| panic!("{task} {}: {e}", preset.name()));
            }
        }
        // the body's audio_mask_prob misspelt, and a key at the top: both named, with the file
        let json = preset_json("body", &ConfigSource::Tiny).unwrap().replace("\"audio_mask_prob\"", "\"audio_mask_probb\"");
        let json = json.replacen('{', "{\"shedule\": 1, ", 1);
        std::fs::write(&p, json).unwrap();
        let e = read_file::<BodyTrainConfig>(&p).unwrap_err().to_string();
        assert!(e.contains("c.json"), "{e}");
        assert!(e.contains("unknown key `model.audio_mask_probb` (did you mean `audio_mask_prob`?)"), "{e}");
        assert!(e.contains("unknown key `shedule` (did you mean `schedule`?)"), "{e}");
        let toml_path = dir.path().join("c.toml");
        std::fs::write(&toml_path, toml::to_string(&FgdTrainConfig::tiny()).unwrap().replace("[loop]", "[loop]\nbacth = 3")).unwrap();
        let e = read_file::<FgdTrainConfig>(&toml_path).unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("unknown key `loop.bacth` (did you mean `batch`?)"), "{e}");
    }

    #[test]
    fn mutated_training_configs_never_panic_and_errors_name_the_file() {
        use crate::tasks::body::BodyTrainConfig;
        let dir = tempfile::tempdir().unwrap();
        let n = unigesture_testkit::fuzz::cases(200);
        for (k, (name, text)) in [
            ("body.json", serde_json::to_string_pretty(&BodyTrainConfig::resolve(&ConfigSource::Tiny, &info()).unwrap()).unwrap()),
            ("face.toml", toml::to_string(&FaceTrainConfig::resolve(&ConfigSource::Tiny, &info()).unwrap()).unwrap()),
        ]
        .into_iter()
        .enumerate()
        {
            let p = dir.path().join(name);
            std::fs::write(&p, &text).unwrap();
            if k == 0 {
                BodyTrainConfig::resolve(&ConfigSource::File(p.clone()), &info()).unwrap();
            } else {
                FaceTrainConfig::resolve(&ConfigSource::File(p.clone()), &info()).unwrap();
            }
            let (ok, bad) = unigesture_testkit::fuzz::never_panics(text.as_bytes(), 20 + k as u64, n, |bytes| {
                std::fs::write(&p, bytes).unwrap();
                let r = if k == 0 {
                    BodyTrainConfig::resolve(&ConfigSource::File(p.clone()), &info()).map(|_| ())
                } else {
                    FaceTrainConfig::resolve(&ConfigSource::File(p.clone()), &info()).map(|_| ())
                };
                match r {
                    Ok(()) => true,
                    Err(e) => {
                        assert!(e.to_string().contains(name), "{e}");
                        false
                    }
                }
            });
            eprintln!("{name}: {n} mutated files, {ok} accepted, {bad} refused");
            assert!(bad > 0);
        }
    }

    #[test]
    fn vq_window_must_fit_the_downsampling() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = VqTrainConfig::resolve(&ConfigSource::Tiny, &info()).unwrap();
        c.data.window = 33;
        let p = dir.path().join("vq.json");
        std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
        let e = VqTrainConfig::resolve(&ConfigSource::File(p), &info()).unwrap_err().to_string();
        assert!(e.contains("multiple of model.downsample"), "{e}");
    }

    #[test]
    fn overrides_replace_loop_and_rate() {
        let mut c = FaceTrainConfig::tiny();
        c.train.max_steps = Some(10);
        Overrides { epochs: Some(3), lr: Some(0.5), batch: Some(7), ..Default::default() }.apply(&mut c);
        assert_eq!((c.train.epochs, c.train.max_steps, c.train.batch, c.optim.lr), (3, None, 7, 0.5));
        Overrides { max_steps: Some(4), seed: Some(9), ema_decay: Some(0.99), ..Default::default() }.apply(&mut c);
        assert_eq!((c.train.max_steps, c.train.seed, c.train.ema_decay), (Some(4), 9, Some(0.99)));
        for t in ["face", "body", "vqvae", "fgd"] {
            for p in [ConfigSource::Paper, ConfigSource::Tiny] {
                assert!(preset_json(t, &p).unwrap().contains("\"optim\""));
            }
        }
    }
}
