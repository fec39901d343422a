//! The networks of UnifiedGesture-F (SPEC §5-7) in burn, their configs and the diffusion
//! machinery. Nothing here knows about files of the field (BVH, JSON, WAV): inputs are tensors.

pub mod attention;
pub mod body;
pub mod device;
pub mod diffusion;
pub mod face;
pub mod fgd;
pub mod host;
pub mod stats;
pub mod vqvae;
