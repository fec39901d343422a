//! The run folder: self-describing output of one training run.
//!
//! ```text
//! RUN/train.json     the full training config (model + windows + optimiser + schedule + loop)
//! RUN/data.json      DataInfo of the cache it trained on (feature spec, dims, fps, style table)
//! RUN/stats/         the cache's NormStats (body, face, audio)
//! RUN/config.json    the network's config  ┐ the network's own checkpoint folder format
//! RUN/model.safetensors                    ┘ (models crate), written at the end / on stop
//! RUN/losses.csv, RUN/loss.png, RUN/checkpoint/
//! RUN/args.json      the command line (written by the CLI)
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cache::{CacheMeta, CacheStats, Dims};
use crate::error::{Result, TrainError};

/// What a trained network needs to know about the data it was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataInfo {
    pub audio_features: String,
    pub fps: f64,
    pub dims: Dims,
    pub styles: Vec<String>,
    pub face_names: Vec<String>,
}

impl DataInfo {
    pub fn from_meta(m: &CacheMeta) -> Self {
        Self {
            audio_features: m.audio_features.clone(),
            fps: m.fps,
            dims: m.dims,
            styles: m.styles.clone(),
            face_names: m.face_names.clone(),
        }
    }

    pub fn read(dir: &Path) -> Result<Self> {
        let p = dir.join("data.json");
        serde_json::from_slice(&unigesture_io::read(&p)?).map_err(|e| TrainError::parse(&p, e))
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        unigesture_io::write_atomic(&dir.join("data.json"), &serde_json::to_vec_pretty(self).expect("json"))?;
        Ok(())
    }
}

/// Refuse to start a new run (`resume == false`) in a folder that already holds a checkpoint,
/// before anything in it is written: the existing run's files stay as they were.
pub fn check_new_run(run_dir: &Path, resume: bool) -> Result<()> {
    let ckpt = run_dir.join("checkpoint");
    if !resume && crate::checkpoint::exists(&ckpt) {
        return Err(TrainError::checkpoint(&ckpt, "already holds a checkpoint: pass --resume or choose a new run folder"));
    }
    Ok(())
}

/// Create (or, resuming, check) the run folder: `train.json`, `data.json`, `stats/`.
///
/// A new run in a folder with a checkpoint is refused first ([`check_new_run`]). Resuming
/// requires the same network and windows (`train.json` keys `model` and `data`) and the same
/// data; the loop settings (epochs, max steps) may change.
pub fn setup_run_dir(run_dir: &Path, train_json: &serde_json::Value, info: &DataInfo, stats: &CacheStats, resume: bool) -> Result<()> {
    check_new_run(run_dir, resume)?;
    let tp = run_dir.join("train.json");
    if resume && tp.is_file() {
        let old: serde_json::Value = serde_json::from_slice(&unigesture_io::read(&tp)?).map_err(|e| TrainError::parse(&tp, e))?;
        for key in ["task", "model", "data"] {
            if old.get(key) != train_json.get(key) {
                return Err(TrainError::checkpoint(
                    run_dir,
                    format!("cannot resume: `{key}` in train.json differs from the config given now"),
                ));
            }
        }
        let old_info = DataInfo::read(run_dir)?;
        if &old_info != info {
            return Err(TrainError::checkpoint(run_dir, "cannot resume: the cache differs from the one this run trained on"));
        }
    }
    unigesture_io::write_atomic(&tp, &serde_json::to_vec_pretty(train_json).expect("json"))?;
    info.write(run_dir)?;
    stats.write(run_dir)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use unigesture_models::stats::NormStats;

    #[test]
    fn a_new_run_in_a_folder_with_a_checkpoint_is_refused_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path();
        std::fs::create_dir_all(run.join("checkpoint")).unwrap();
        std::fs::write(run.join("checkpoint/latest.json"), b"{}").unwrap();
        std::fs::write(run.join("train.json"), b"{\"task\": \"face\"}").unwrap();
        let s = |n: usize| NormStats { mean: vec![0.0; n], std: vec![1.0; n], count: 1 };
        let stats = CacheStats { body: s(3), face: s(2), audio: s(1) };
        let info = DataInfo {
            audio_features: "mel".into(),
            fps: 30.0,
            dims: Dims { body: 3, face: 2, audio: 1 },
            styles: vec![],
            face_names: vec![],
        };
        let e = setup_run_dir(run, &serde_json::json!({"task": "body"}), &info, &stats, false).unwrap_err().to_string();
        assert!(e.contains("already holds a checkpoint: pass --resume"), "{e}");
        assert_eq!(std::fs::read(run.join("train.json")).unwrap(), b"{\"task\": \"face\"}");
        assert!(!run.join("data.json").exists() && !run.join("stats").exists());
        // A folder without a checkpoint is set up.
        std::fs::remove_dir_all(run.join("checkpoint")).unwrap();
        setup_run_dir(run, &serde_json::json!({"task": "body"}), &info, &stats, false).unwrap();
        assert!(run.join("data.json").is_file());
    }
}
