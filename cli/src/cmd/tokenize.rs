//! `meshpad tokenize` (placeholder until the mesh issue lands).

/// Arguments of `meshpad tokenize`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad tokenize` is not implemented yet")
}
