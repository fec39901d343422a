//! Test-only crate: `tests/wgpu/` runs every network's forward pass, a few training steps of
//! each tiny network (and data-parallel training over two devices) and `generate` on burn's wgpu
//! backend, each against the CPU. On a machine without a GPU, Mesa's software Vulkan driver
//! (Debian `mesa-vulkan-drivers`, lavapipe) runs them for real; where no wgpu adapter opens, the
//! tests follow the workspace's skip rule (`unigesture-testkit`: SKIP, or fail under `CI=true`).
//!
//! Built with `cargo test -p unigesture-gpu-tests --features wgpu --profile gpu-test` (the
//! profile: Cargo.toml); without the feature the tests compile to nothing. `.ci/run` runs them on
//! lavapipe.
#![forbid(unsafe_code)]
