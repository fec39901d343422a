//! One module per network: its training config (paper / tiny presets), its [`Task`] over the
//! cache windows and a `train_*` entry point that writes a run folder.

pub mod body;
pub mod distill;
pub mod face;
pub mod fgd;
pub mod vqvae;

use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::TensorData;

use crate::curves::LossRow;
use crate::dataset::Window;
use crate::trainer::{Outcome, Part};

/// The windows of `part`: every task keeps its training and validation windows side by side.
pub(crate) fn part_windows<'a>(part: Part, train: &'a [Window], valid: &'a [Window]) -> &'a [Window] {
    match part {
        Part::Train => train,
        Part::Valid => valid,
    }
}

/// The windows of `part` at `indices` (the loop's batch selection).
pub(crate) fn pick_windows(part: Part, train: &[Window], valid: &[Window], indices: &[usize]) -> Vec<Window> {
    let src = part_windows(part, train, valid);
    indices.iter().map(|&i| src[i]).collect()
}

/// Summary of a finished (or stopped) run.
#[derive(Debug, Clone)]
pub struct TrainReport {
    pub run_dir: PathBuf,
    /// Steps completed in total.
    pub steps: u64,
    pub steps_this_run: u64,
    pub interrupted: bool,
    pub first_loss: Option<f32>,
    pub last_loss: Option<f32>,
    pub last_valid_loss: Option<f32>,
    pub seconds: f64,
    pub params: usize,
    pub train_windows: usize,
    pub valid_windows: usize,
}

impl TrainReport {
    pub(crate) fn new<M: burn::module::Module>(run_dir: PathBuf, o: &Outcome<M>, train_windows: usize, valid_windows: usize) -> Self {
        let mean = |rows: &[LossRow]| (!rows.is_empty()).then(|| rows.iter().map(|r| r.train_loss).sum::<f32>() / rows.len() as f32);
        let k = o.history.len().min(10);
        Self {
            run_dir,
            steps: o.step,
            steps_this_run: o.steps_this_run,
            interrupted: o.interrupted,
            first_loss: mean(&o.history[..k]),
            last_loss: mean(&o.history[o.history.len() - k..]),
            last_valid_loss: o.history.iter().rev().find_map(|r| r.valid_loss),
            seconds: o.seconds,
            params: o.model.num_params(),
            train_windows,
            valid_windows,
        }
    }

    pub fn steps_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.steps_this_run as f64 / self.seconds
        } else {
            0.0
        }
    }
}

/// `[b, t, d]` tensor from row-major data.
pub(crate) fn tensor3(data: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::<3>::from_data(TensorData::new(data, shape), device)
}
