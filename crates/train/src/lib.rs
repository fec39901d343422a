//! unigesture-train: the prepared training cache, the training loops of the three networks
//! (+ the FGD encoder), checkpoints with exact resume, and the model bundle.
//!
//! - [`cache`]: the cache layout (`meta.json`, per-take safetensors, stats) and caches derived
//!   from one with other motion ([`cache::write_derived`]: the VQ-VAE's rollouts);
//! - [`dataset`]: [`dataset::CacheDataset`] and its windows;
//! - [`trainer`]: the generic loop ([`trainer::Task`], [`trainer::train`]); [`parallel`]: its
//!   step on one device or data-parallel over several;
//! - [`tasks`]: face, body (and VQ-VAE, FGD) configs, tasks and `train_*` entry points;
//! - [`checkpoint`], [`curves`], [`optim`], [`run`]: what the loop writes and uses.

pub mod arrays;
pub mod bundle;
pub mod cache;
pub mod checkpoint;
pub mod config;
pub mod curves;
pub mod dataset;
pub mod ema;
pub mod error;
pub mod optim;
pub mod parallel;
pub mod prepare;
pub mod run;
pub mod tasks;
pub mod trainer;

pub use error::{Result, TrainError};
