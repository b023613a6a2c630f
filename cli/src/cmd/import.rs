//! `meshpad import`: read any supported mesh file, normalise it, write GLB or OBJ.

use std::path::PathBuf;

use anyhow::{bail, Context};
use meshpad_mesh::io::export_path;

/// Arguments of `meshpad import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub input: PathBuf,
    /// Output file; its extension (.glb or .obj) picks the format.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    if ext != "glb" && ext != "obj" {
        bail!("output {} must end in .glb or .obj", args.output.display());
    }
    // Refuses files with no face, or whose faces all collapse on the models' grid.
    let mesh = super::common::read_mesh(&args.input)?;
    export_path(&mesh.normalized(), &args.output)
        .with_context(|| format!("writing {}", args.output.display()))?;
    Ok(())
}
