//! unigesture-train: the prepared training cache, the training loops of the three networks
//! (+ the FGD encoder), checkpoints with exact resume, and the model bundle.

pub mod arrays;
pub mod error;
pub mod optim;

pub use error::{Result, TrainError};
pub mod checkpoint;
pub mod curves;
pub mod trainer;
