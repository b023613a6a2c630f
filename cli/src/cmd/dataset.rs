//! `meshpad dataset` (placeholder until the dataset issue lands).

/// Arguments of `meshpad dataset`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad dataset` is not implemented yet")
}
