//! `meshpad generate` (placeholder until the evaluation issue lands).

/// Arguments of `meshpad generate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad generate` is not implemented yet")
}
