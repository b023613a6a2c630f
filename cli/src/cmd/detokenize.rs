//! `meshpad detokenize` (placeholder until the mesh issue lands).

/// Arguments of `meshpad detokenize`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad detokenize` is not implemented yet")
}
