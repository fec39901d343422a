//! `--device`, shared by every command that runs a network (see `unigesture_models::device`).

use burn::prelude::Device;
use unigesture_models::device::{Backend, DeviceList};

fn help() -> String {
    let built: Vec<&str> = Backend::built().iter().map(|b| b.name()).collect();
    format!(
        "Where the networks run: cpu, cuda[:N], wgpu[:N|:integrated|:cpu], vulkan[:…], metal; a comma list \
         (cuda:0,cuda:1) trains data-parallel. This binary has: {}",
        built.join(", ")
    )
}

#[derive(clap::Args, Clone, Debug)]
pub struct DeviceArg {
    #[arg(long, value_name = "DEVICE", default_value = "cpu", help = help())]
    pub device: DeviceList,
}

impl DeviceArg {
    /// The one device of a command that runs on one, opened and checked.
    pub fn one(&self, what: &str) -> anyhow::Result<Device> {
        Ok(self.device.single(what)?.open()?)
    }

    /// Every device of the list, opened and checked, the main one first.
    pub fn all(&self) -> anyhow::Result<Vec<Device>> {
        Ok(self.device.open()?)
    }
}
