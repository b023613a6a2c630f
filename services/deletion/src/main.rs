//! `meshpad-deletion`: serves the deletion model over gRPC.

use clap::Parser;
use meshpad_deletion::{run, Args};
use meshpad_server::{metrics, telemetry, Drain};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    telemetry::init("meshpad-deletion", args.common.log_format);
    if let Some(addr) = args.common.metrics_listen {
        metrics::install(addr)?;
    }
    let listener = tokio::net::TcpListener::bind(args.listen).await?;
    let drain = Drain::on_signal(args.common.drain_grace());
    run(args, listener, drain).await
}
