//! `meshpad chamfer`: Chamfer distance between two mesh files (x1e-3, unit-cube normalised).

use std::path::PathBuf;

use anyhow::Context;
use meshpad_mesh::io::{import_path, Limits};
use meshpad_mesh::metrics::{chamfer_1e3, chamfer_points_1e3};

/// Arguments of `meshpad chamfer`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// First mesh.
    pub a: PathBuf,
    /// Second mesh.
    pub b: PathBuf,
    /// Surface samples per mesh.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Sampling seed (the result is reproducible for a given seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Measure samples to the other mesh's samples (point clouds) instead of to its surface;
    /// this estimator has a sampling floor (see the metrics docs).
    #[arg(long)]
    pub points: bool,
    /// Print `{"chamfer_1e3": ...}` instead of the bare number.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let limits = Limits::default();
    let a =
        import_path(&args.a, &limits).with_context(|| format!("importing {}", args.a.display()))?;
    let b =
        import_path(&args.b, &limits).with_context(|| format!("importing {}", args.b.display()))?;
    let metric = if args.points {
        chamfer_points_1e3
    } else {
        chamfer_1e3
    };
    let d = metric(&a, &b, args.samples, args.seed).context("computing the Chamfer distance")?;
    if args.json {
        println!("{}", serde_json::json!({ "chamfer_1e3": d }));
    } else {
        println!("{d}");
    }
    Ok(())
}
