//! `meshpad import` (placeholder until the mesh issue lands).

/// Arguments of `meshpad import`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad import` is not implemented yet")
}
