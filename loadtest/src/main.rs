//! `meshpad-loadtest`: load generator for the MeshPad gRPC API.

fn main() -> anyhow::Result<()> {
    anyhow::bail!("not built yet")
}
