//! `meshpad-deletion`: serves the deletion model over gRPC.

use clap::Parser;
use meshpad_deletion::{run, Args};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (listen, common) = (args.listen, args.common.clone());
    meshpad_server::serve::main("meshpad-deletion", listen, &common, |l, d| run(args, l, d)).await
}
