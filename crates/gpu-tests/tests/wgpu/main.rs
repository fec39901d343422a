//! burn's wgpu backend against the CPU: [`forward`] (every network), [`train`] (training steps,
//! data-parallel), [`generate`] (a short clip with the demo bundle). One test binary, so the
//! kernels the device compiles (seconds each on a software adapter) are shared by the tests.
//! Built only with the crate's `wgpu` feature.
#![cfg(feature = "wgpu")]

#[path = "../../../train/tests/common/mod.rs"]
mod common;
mod forward;
mod generate;
mod train;

use burn::prelude::Device;
use unigesture_models::device::{Adapter, DeviceSpec};

/// The wgpu device `adapter`, or `None` after the skip rule's SKIP line when none opens. Sets
/// once, before any test opens a device, what a software adapter needs (see .ci/run): a writable
/// `XDG_RUNTIME_DIR` for Mesa, and no autotuning (each candidate kernel takes seconds to compile
/// there).
pub fn gpu(adapter: Adapter) -> Option<Device> {
    static ENV: std::sync::Once = std::sync::Once::new();
    ENV.call_once(|| {
        if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
            let d = std::env::temp_dir().join("unigesture-xdg");
            std::fs::create_dir_all(&d).unwrap();
            std::env::set_var("XDG_RUNTIME_DIR", d);
        }
        if std::env::var_os("CUBECL_AUTOTUNE_LEVEL").is_none() {
            std::env::set_var("CUBECL_AUTOTUNE_LEVEL", "0");
        }
    });
    match DeviceSpec::Wgpu(adapter).open() {
        Ok(d) => Some(d),
        Err(e) => {
            unigesture_testkit::missing(format!("no wgpu adapter: {e} (Debian: apt-get install mesa-vulkan-drivers)"));
            None
        }
    }
}
