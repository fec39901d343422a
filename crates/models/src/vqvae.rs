//! (owned by the face/VQ-VAE helper; being written)
