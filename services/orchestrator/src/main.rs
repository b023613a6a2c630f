//! `meshpad-orchestrator`: the public MeshPad gRPC API over the model services.

use clap::Parser;
use meshpad_orchestrator::{run, Args};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (listen, common) = (args.listen, args.common.clone());
    meshpad_server::serve::main("meshpad-orchestrator", listen, &common, |l, d| {
        run(args, l, d)
    })
    .await
}
