//! `meshpad-addition`: serves the addition model over gRPC.

use clap::Parser;
use meshpad_addition::{run, Args};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (listen, common) = (args.listen, args.common.clone());
    meshpad_server::serve::main("meshpad-addition", listen, &common, |l, d| run(args, l, d)).await
}
