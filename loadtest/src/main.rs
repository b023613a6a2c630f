//! `meshpad-loadtest`: a load generator for the MeshPad gRPC API (`meshpad.v1.Orchestrator`).
//!
//! Owns the command line ([`args`]), the loopback-only check of the target ([`target`]), the
//! fixtures and the requests it sends ([`requests`]: Generate from the bundled sketches, Edit
//! erasing the top of a generated chair's sketch, RenderSketch of that chair in varied views),
//! sending them closed-loop or open-loop ([`runner`]) and the report of throughput, latency
//! percentiles and status counts as a table or JSON ([`report`]). It does not own the API
//! (`meshpad-api`), connection handling (`meshpad-server`'s client channels), or any server:
//! it only sends load to one already running on this machine, and never to another host.
//!
//! Exit codes: 0 when the run completed (failed requests are counted in the report), 2 for
//! bad arguments or a target that does not resolve to loopback addresses only, 1 when the
//! target cannot be reached or the fixtures cannot be built through it.

#![forbid(unsafe_code)]

mod args;
mod report;
mod requests;
mod runner;
mod target;

use std::process::ExitCode;
use std::time::Instant;

use clap::Parser as _;
use meshpad_api::pb::orchestrator_client::OrchestratorClient;

use args::Args;
use target::Target;

/// Largest message a client sends or accepts.
const MAX_MESSAGE: usize = 64 << 20;

fn main() -> ExitCode {
    let args = Args::parse();
    let target = match Target::resolve(&args.target) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("meshpad-loadtest: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(&args, &target) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("meshpad-loadtest: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(args: &Args, target: &Target) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let url = target.reachable().await?;
        let tls = if target.tls {
            let t = meshpad_server::client::tls_with_identity(
                args.tls_ca.as_deref(),
                args.auth.identity(),
            )?
            .unwrap_or_else(|| tonic::transport::ClientTlsConfig::new().with_enabled_roots());
            // The checked address is dialled; the certificate is verified for the name given.
            Some(t.domain_name(target.host.clone()))
        } else {
            None
        };
        let credentials = args.auth.credentials(args.priority)?;
        let clients: Vec<runner::Client> = (0..args.concurrency)
            .map(|_| {
                let channel = meshpad_server::client::single(&url, tls.as_ref())?;
                Ok(
                    OrchestratorClient::new(meshpad_server::client::with_credentials(
                        channel,
                        credentials.clone(),
                    ))
                    .max_decoding_message_size(MAX_MESSAGE)
                    .max_encoding_message_size(MAX_MESSAGE),
                )
            })
            .collect::<anyhow::Result<_>>()?;

        let t = Instant::now();
        let fixtures = requests::Fixtures::build(&mut clients[0].clone(), args).await?;
        eprintln!(
            "meshpad-loadtest: fixtures built through {url} in {:.1} s (a chair of {} faces); \
             {}{}, concurrency {}",
            t.elapsed().as_secs_f64(),
            fixtures.mesh.indices.len() / 3,
            args.mode(),
            args.rate
                .map(|r| format!(" at {r} req/s"))
                .unwrap_or_default(),
            args.concurrency,
        );
        let workload = requests::Workload::new(fixtures, args);
        let outcome = runner::run(args, workload, &clients).await;

        let info = report::RunInfo {
            mode: args.mode(),
            concurrency: args.concurrency,
            rate: args.rate,
            target: url,
            duration: outcome.duration,
            interrupted: outcome.interrupted,
        };
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&report::json(&outcome.recorder, &info))?
            );
        } else {
            println!("{}", report::table(&outcome.recorder, &info));
        }
        Ok(())
    })
}
