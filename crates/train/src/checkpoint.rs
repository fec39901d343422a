//! Checkpoints: model + optimiser state + training state, written so that a crash at any point
//! leaves the previous checkpoint loadable.
//!
//! Layout under `RUN/checkpoint/`:
//! - `step-00000123/model.bpk` (burnpack, keeps parameter ids so the optimiser state matches),
//!   `optimizer.bpk`, `state.json` (step, seed, loss history) — each written atomically — and
//!   `ema.bpk`, the moving average of the weights, when the run keeps one;
//! - `latest.json` = `{"dir": "step-00000123", "step": 123}`, replaced atomically *after* the
//!   three files are complete. A checkpoint exists exactly when `latest.json` names it; folders it
//!   does not name are leftovers of an interrupted save and are removed by the next save.
//!
//! Randomness needs no stored generator state: every random draw of step `s` comes from
//! generators seeded by `(seed, s)` (see `trainer`), so `step` is the RNG state.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{ModuleOptimizer, OptimizerRecord};
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::curves::LossRow;
use crate::error::{Result, TrainError};

/// Where the loop stands: enough, with the model and optimiser, to continue exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimisation steps completed.
    pub step: u64,
    pub seed: u64,
    pub history: Vec<LossRow>,
    /// The task's own state (e.g. the VQ-VAE's codebook monitor), see `Task::state`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<serde_json::Value>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Latest {
    dir: String,
    step: u64,
}

fn latest_path(ckpt_dir: &Path) -> PathBuf {
    ckpt_dir.join("latest.json")
}

/// Whether `ckpt_dir` holds a complete checkpoint.
pub fn exists(ckpt_dir: &Path) -> bool {
    latest_path(ckpt_dir).is_file()
}

/// Test hook: how far [`save_with`] gets before it stops (simulating a crash).
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopAfter {
    Nothing,
    Model,
    Optimizer,
    State,
}

/// Save a checkpoint of `model`, `optim` and `state` into `ckpt_dir`.
pub fn save<M: Module>(ckpt_dir: &Path, model: &M, ema: Option<&M>, optim: &ModuleOptimizer, state: &TrainState) -> Result<()> {
    save_with(ckpt_dir, model, ema, optim, state, StopAfter::Nothing)
}

#[doc(hidden)]
pub fn save_with<M: Module>(
    ckpt_dir: &Path,
    model: &M,
    ema: Option<&M>,
    optim: &ModuleOptimizer,
    state: &TrainState,
    stop: StopAfter,
) -> Result<()> {
    let name = format!("step-{:08}", state.step);
    let dir = ckpt_dir.join(&name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| unigesture_io::IoError::new(&dir, e))?;
    }
    let model_path = dir.join("model.bpk");
    let bytes = model.clone().into_record().into_bytes().map_err(|e| TrainError::record(&model_path, e))?;
    unigesture_io::write_atomic(&model_path, &bytes)?;
    if let Some(ema) = ema {
        let ema_path = dir.join("ema.bpk");
        let bytes = ema.clone().into_record().into_bytes().map_err(|e| TrainError::record(&ema_path, e))?;
        unigesture_io::write_atomic(&ema_path, &bytes)?;
    }
    if stop == StopAfter::Model {
        return Ok(());
    }
    let opt_path = dir.join("optimizer.bpk");
    let bytes = optim.to_record().into_bytes().map_err(|e| TrainError::record(&opt_path, e))?;
    unigesture_io::write_atomic(&opt_path, &bytes)?;
    if stop == StopAfter::Optimizer {
        return Ok(());
    }
    let state_path = dir.join("state.json");
    let json = serde_json::to_vec(state).expect("state serialises");
    unigesture_io::write_atomic(&state_path, &json)?;
    if stop == StopAfter::State {
        return Ok(());
    }
    let latest = serde_json::to_vec_pretty(&Latest { dir: name.clone(), step: state.step }).expect("json");
    unigesture_io::write_atomic(&latest_path(ckpt_dir), &latest)?;
    // Remove every other step folder (older checkpoints and leftovers of interrupted saves).
    if let Ok(rd) = std::fs::read_dir(ckpt_dir) {
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("step-") && n != name && e.path().is_dir() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    Ok(())
}

/// A loaded checkpoint: apply it with [`Loaded::apply`].
pub struct Loaded {
    pub state: TrainState,
    model: ModuleRecord,
    ema: Option<ModuleRecord>,
    optim: OptimizerRecord,
    dir: PathBuf,
}

/// Read the checkpoint `latest.json` names.
pub fn load(ckpt_dir: &Path) -> Result<Loaded> {
    let lp = latest_path(ckpt_dir);
    if !lp.is_file() {
        return Err(TrainError::checkpoint(ckpt_dir, "no latest.json: nothing to resume from"));
    }
    let latest: Latest = serde_json::from_slice(&unigesture_io::read(&lp)?).map_err(|e| TrainError::parse(&lp, e))?;
    let dir = ckpt_dir.join(&latest.dir);
    let state_path = dir.join("state.json");
    let state: TrainState = serde_json::from_slice(&unigesture_io::read(&state_path)?).map_err(|e| TrainError::parse(&state_path, e))?;
    if state.step != latest.step {
        return Err(TrainError::checkpoint(&dir, format!("state.json is at step {}, latest.json says {}", state.step, latest.step)));
    }
    let mp = dir.join("model.bpk");
    let model = ModuleRecord::from_bytes(Bytes::from_bytes_vec(unigesture_io::read(&mp)?)).map_err(|e| TrainError::record(&mp, e))?;
    let op = dir.join("optimizer.bpk");
    let optim = OptimizerRecord::from_bytes(Bytes::from_bytes_vec(unigesture_io::read(&op)?)).map_err(|e| TrainError::record(&op, e))?;
    let ep = dir.join("ema.bpk");
    let ema = match ep.is_file() {
        true => Some(ModuleRecord::from_bytes(Bytes::from_bytes_vec(unigesture_io::read(&ep)?)).map_err(|e| TrainError::record(&ep, e))?),
        false => None,
    };
    Ok(Loaded { state, model, ema, optim, dir })
}

impl Loaded {
    /// Load the weights into `model` (built from the same config), the moments into `optim` and,
    /// when the run keeps a moving average (`ema`), the average (on `model`'s plain device).
    pub fn apply<M: Module>(self, model: M, optim: ModuleOptimizer, ema: bool) -> Result<(M, ModuleOptimizer, Option<M>, TrainState)> {
        let path = self.dir.join("model.bpk");
        let model = model.try_load_record(self.model).map_err(|e| TrainError::fit(&path, e))?;
        let optim = optim.load_record(self.optim);
        let ema_path = self.dir.join("ema.bpk");
        let ema = match (ema, self.ema) {
            (true, Some(r)) => Some(model.valid().try_load_record(r).map_err(|e| TrainError::fit(&ema_path, e))?),
            (false, None) => None,
            (true, None) => {
                return Err(TrainError::checkpoint(
                    &self.dir,
                    "has no ema.bpk but the config sets train.ema_decay: resume with the config the run was started with",
                ));
            }
            (false, Some(_)) => {
                return Err(TrainError::checkpoint(&self.dir, "holds a moving average (ema.bpk) but the config sets no train.ema_decay: resume with the config the run was started with"));
            }
        };
        Ok((model, optim, ema, self.state))
    }
}
