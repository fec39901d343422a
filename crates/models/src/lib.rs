//! The networks of UnifiedGesture-F (SPEC §5-7) in burn, their configs and the diffusion
//! machinery. Nothing here knows about files of the field (BVH, JSON, WAV): inputs are tensors;
//! the files it reads and writes are its own (checkpoint folders, statistics, the bundle).

pub mod attention;
pub mod body;
pub mod bundle;
pub mod checkpoint;
pub mod cpu;
pub mod device;
pub mod diffusion;
pub mod face;
pub mod fgd;
pub mod stats;
pub mod strict;
pub mod vqvae;

use std::sync::{Mutex, MutexGuard};

static BACKEND_RNG_LOCK: Mutex<()> = Mutex::new(());

/// Hold this while drawing from the backend's process-global generator (a training run, or
/// initialising networks before loading weights), so that a training run in another thread of
/// the same process sees only its own draws and stays deterministic.
pub fn backend_rng_lock() -> MutexGuard<'static, ()> {
    BACKEND_RNG_LOCK.lock().unwrap_or_else(|p| p.into_inner())
}
