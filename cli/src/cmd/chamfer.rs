//! `meshpad chamfer` (placeholder until the mesh issue lands).

/// Arguments of `meshpad chamfer`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad chamfer` is not implemented yet")
}
