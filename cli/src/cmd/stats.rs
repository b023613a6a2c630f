//! `meshpad stats`: topology statistics of a mesh file.

use std::path::PathBuf;

use anyhow::Context;
use meshpad_mesh::io::{import_path, Limits};
use meshpad_mesh::metrics::topology;

/// Arguments of `meshpad stats`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub input: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mesh = import_path(&args.input, &Limits::default())
        .with_context(|| format!("importing {}", args.input.display()))?;
    let s = topology(&mesh);
    if args.json {
        let v = serde_json::json!({
            "faces": s.faces,
            "vertices": s.vertices,
            "components": s.components,
            "non_manifold_edges_pct": s.non_manifold_edges_pct,
            "self_intersections": s.self_intersections,
        });
        println!("{v}");
    } else {
        println!("faces               {}", s.faces);
        println!("vertices            {}", s.vertices);
        println!("components          {}", s.components);
        println!("non-manifold edges  {:.3}%", s.non_manifold_edges_pct);
        println!("self-intersections  {}", s.self_intersections);
    }
    Ok(())
}
