//! (owned by the body-diffusion helper; being written)
