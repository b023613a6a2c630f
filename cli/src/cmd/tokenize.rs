//! `meshpad tokenize`: normalise, quantize and tokenize a mesh with Adjacent Mesh Tokenization.

use std::path::PathBuf;

use anyhow::Context;
use meshpad_mesh::io::{import_path, Limits};
use meshpad_mesh::tokenizer::{tokenize, LAYOUT_VERSION};
use meshpad_mesh::QuantizedMesh;

/// Arguments of `meshpad tokenize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub input: PathBuf,
    /// Print `{"layout", "tokens", "faces", "vertices"}` as JSON (the input of `detokenize`)
    /// instead of space-separated token ids.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mesh = import_path(&args.input, &Limits::default())
        .with_context(|| format!("importing {}", args.input.display()))?;
    let q = QuantizedMesh::from_mesh(&mesh);
    let t = tokenize(&q);
    if args.json {
        let v = serde_json::json!({
            "layout": LAYOUT_VERSION,
            "tokens": t.tokens,
            "faces": q.faces().len(),
            "vertices": q.vertices().len(),
        });
        println!("{v}");
    } else {
        let words: Vec<String> = t.tokens.iter().map(u16::to_string).collect();
        println!("{}", words.join(" "));
    }
    Ok(())
}
