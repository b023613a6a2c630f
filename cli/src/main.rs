//! The `meshpad` command: local tools over the mesh core, sketches, corpus, engine and evaluation.
//!
//! Every subcommand lives in its own module under `cmd/` with a clap `Args` struct and a
//! `run(args) -> anyhow::Result<()>`. Exit codes: 0 on success; 2 with a one-line message on
//! stderr for bad input (a local error or the server's INVALID_ARGUMENT); 3 when the server is
//! unreachable, overloaded or past the deadline; 1 for other server errors. Clap's own usage
//! errors also exit 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Interactive sketch-conditioned creation and editing of artist-style triangle meshes.
#[derive(Debug, Parser)]
#[command(name = "meshpad", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Import a mesh file (OBJ, PLY, STL, OFF, glTF, GLB), normalise it and write GLB, glTF or OBJ.
    Import(cmd::import::Args),
    /// Print topology statistics of a mesh.
    Stats(cmd::stats::Args),
    /// Tokenize a mesh with Adjacent Mesh Tokenization.
    Tokenize(cmd::tokenize::Args),
    /// Turn a token sequence (JSON) back into a mesh.
    Detokenize(cmd::detokenize::Args),
    /// Chamfer distance between two meshes (x1e-3, unit-cube normalised).
    Chamfer(cmd::chamfer::Args),
    /// Render the sketch (edge map) of a mesh from a camera view.
    Sketch(cmd::sketch::Args),
    /// Render a shaded preview of a mesh from a camera view, as a PNG.
    Render(cmd::render::Args),
    /// Write procedural editing-sample training shards.
    Dataset(cmd::dataset::Args),
    /// Benchmark the engine (tokens/s, prefill, deletion), optionally against the PyTorch reference.
    Bench(cmd::bench::Args),
    /// Evaluate the shipped models on the held-out test split.
    Eval(cmd::eval::Args),
    /// Generate candidate pools on the training split, each candidate scored against the truth.
    Pool(cmd::pool::Args),
    /// Turn candidate pools into training shards whose targets are the best candidates.
    PoolDataset(cmd::pool_dataset::Args),
    /// Build a library of meshes (from a folder, or the shipped one from the training corpus) or list one.
    Library(cmd::library::Args),
    /// Generate a mesh from a sketch PNG (or a photo) with the shipped models.
    Generate(cmd::generate::Args),
    /// Edit a mesh: erased strokes delete, drawn strokes add; the rest is kept exactly.
    Edit(cmd::edit::Args),
    /// Add to a mesh with an explicit sketch (black kept strokes, red new strokes).
    Add(cmd::split::Args),
    /// Delete from a mesh with an explicit sketch (black remaining strokes, red erased strokes).
    Delete(cmd::split::Args),
    /// Apply a manifest of edit steps in order.
    Sequence(cmd::sequence::Args),
    /// Apply a JSONL manifest of edit sequences through an orchestrator, one shard per process.
    Batch(cmd::batch::Args),
    /// Run the three services (addition, deletion, orchestrator) on loopback for development.
    Serve(cmd::serve::ServeArgs),
    /// Exit 0 when an orchestrator and the model services behind it serve.
    Health(cmd::serve::HealthArgs),
    /// Start the services and run a scripted generate, erase, draw sequence through gRPC.
    Demo(cmd::serve::DemoArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Import(a) => cmd::import::run(a),
        Command::Stats(a) => cmd::stats::run(a),
        Command::Tokenize(a) => cmd::tokenize::run(a),
        Command::Detokenize(a) => cmd::detokenize::run(a),
        Command::Chamfer(a) => cmd::chamfer::run(a),
        Command::Sketch(a) => cmd::sketch::run(a),
        Command::Render(a) => cmd::render::run(a),
        Command::Dataset(a) => cmd::dataset::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Pool(a) => cmd::pool::run(a),
        Command::PoolDataset(a) => cmd::pool_dataset::run(a),
        Command::Library(a) => cmd::library::run(a),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Edit(a) => cmd::edit::run(a),
        Command::Add(a) => cmd::split::run(a, cmd::split::Kind::Add),
        Command::Delete(a) => cmd::split::run(a, cmd::split::Kind::Delete),
        Command::Sequence(a) => cmd::sequence::run(a),
        Command::Batch(a) => cmd::batch::run(a),
        Command::Serve(a) => cmd::serve::serve(a),
        Command::Health(a) => cmd::serve::health(a),
        Command::Demo(a) => cmd::serve::demo(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // One line: the chain of causes joined, never a backtrace.
            eprintln!("meshpad: {}", format!("{err:#}").replace('\n', " "));
            ExitCode::from(cmd::remote::exit_code(&err))
        }
    }
}
