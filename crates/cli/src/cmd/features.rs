//! `unigesture features` (not built yet: owned by the issue that provides it).

#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`unigesture features` is not built yet")
}
