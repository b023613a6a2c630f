//! `meshpad stats` (placeholder until the mesh issue lands).

/// Arguments of `meshpad stats`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad stats` is not implemented yet")
}
