//! `meshpad sketch` (placeholder until the sketch issue lands).

/// Arguments of `meshpad sketch`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad sketch` is not implemented yet")
}
