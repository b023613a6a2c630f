//! `meshpad import`: read any supported mesh file, normalise it, write it as GLB, glTF or OBJ.

use std::path::PathBuf;

use anyhow::{bail, Context};
use meshpad_mesh::io::{export_path_with, ExportOptions};

/// Arguments of `meshpad import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub input: PathBuf,
    /// Output file; its extension (.glb, .gltf or .obj) picks the format.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Add texture coordinates from a chart atlas.
    #[arg(long)]
    pub uv: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    if !["glb", "gltf", "obj"].contains(&ext.as_str()) {
        bail!(
            "output {} must end in .glb, .gltf or .obj",
            args.output.display()
        );
    }
    // Refuses files with no face, or whose faces all collapse on the models' grid.
    let mesh = super::common::read_mesh(&args.input)?;
    export_path_with(
        &mesh.normalized(),
        &args.output,
        &ExportOptions { uv: args.uv },
    )
    .with_context(|| format!("writing {}", args.output.display()))?;
    Ok(())
}
