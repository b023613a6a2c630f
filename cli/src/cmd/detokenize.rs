//! `meshpad detokenize`: turn a token sequence (JSON) back into a mesh file.

use std::path::PathBuf;

use anyhow::{bail, Context};
use meshpad_mesh::io::export_path;
use meshpad_mesh::ops::orient_faces;
use meshpad_mesh::tokenizer::{detokenize, LAYOUT_VERSION};

/// Arguments of `meshpad detokenize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// JSON file: the output of `meshpad tokenize --json` (`{"layout", "tokens"}`) or a bare
    /// array of token ids. Optional bos/eos are accepted.
    pub tokens: PathBuf,
    /// Output file; its extension (.glb, .gltf, .obj, .ply or .stl) picks the format.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.tokens)
        .with_context(|| format!("reading {}", args.tokens.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("parsing {}", args.tokens.display()))?;
    let list = match &value {
        serde_json::Value::Array(_) => &value,
        serde_json::Value::Object(o) => {
            if let Some(layout) = o.get("layout") {
                if layout.as_str() != Some(LAYOUT_VERSION) {
                    bail!("token layout {layout} is not {LAYOUT_VERSION:?}");
                }
            }
            o.get("tokens")
                .context("JSON object has no \"tokens\" array")?
        }
        _ => bail!("expected a JSON array of tokens or an object with \"tokens\""),
    };
    let ids: Vec<u16> = list
        .as_array()
        .context("\"tokens\" is not an array")?
        .iter()
        .enumerate()
        .map(|(k, t)| {
            t.as_u64()
                .and_then(|x| u16::try_from(x).ok())
                .with_context(|| format!("token {k} ({t}) is not an integer id"))
        })
        .collect::<anyhow::Result<_>>()?;
    let q = detokenize(&ids).context("decoding tokens")?;
    // Decoding discards winding; re-orient before writing so renderers shade it correctly.
    let mesh = orient_faces(&q.to_mesh());
    export_path(&mesh, &args.output)
        .with_context(|| format!("writing {}", args.output.display()))?;
    Ok(())
}
