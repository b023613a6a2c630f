//! `meshpad bench` (placeholder until the engine issue lands).

/// Arguments of `meshpad bench`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`meshpad bench` is not implemented yet")
}
