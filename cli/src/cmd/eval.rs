//! `meshpad eval` (placeholder until the evaluation issue lands).

/// Arguments of `meshpad eval`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad eval` is not implemented yet")
}
