//! `meshpad sequence`: a manifest of edit steps applied in order, in process; each step's
//! mesh, sketch and summary are written to the output directory as it finishes.

use std::path::PathBuf;

use anyhow::Context as _;
use meshpad_engine::CancelToken;
use meshpad_pipeline::manifest::Manifest;

use super::common::{self, ModelArgs};

/// Arguments of `meshpad sequence`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The manifest (JSON: an optional start "mesh", a default "view", "steps"; see the
    /// pipeline crate's manifest module). Paths in it are relative to its directory.
    pub manifest: PathBuf,
    /// Output directory: step-NN.EXT, step-NN-sketch.png and summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Mesh format of the steps' files (glb, obj, ply or stl).
    #[arg(long, default_value = "glb")]
    pub format: String,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.manifest)
        .with_context(|| format!("reading {}", args.manifest.display()))?;
    let manifest = Manifest::parse(&text)?;
    common::check_mesh_output(&PathBuf::from(format!("x.{}", args.format)))?;
    let pipeline = args.model.pipeline()?;
    let base = args.manifest.parent().unwrap_or(std::path::Path::new("."));
    let seq = manifest.load(base, pipeline.image_size())?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut written = Vec::new();
    let mut failure = None;
    let result = pipeline.sequence(&seq.mesh, &seq.steps, &CancelToken::new(), &mut |i, out| {
        let mesh = args.out.join(format!("step-{i:02}.{}", args.format));
        let sketch = args.out.join(format!("step-{i:02}-sketch.png"));
        let r = common::write_mesh(&out.mesh, &mesh)
            .and_then(|()| common::write_atomic(&sketch, &out.sketch_png()));
        if let Err(e) = r {
            failure.get_or_insert(e);
        }
        println!(
            "step {i}: {} faces ({} removed, {} added), {:.0} ms",
            out.stats.faces,
            out.stats.faces_removed,
            out.stats.faces_added,
            out.timings.total_ms()
        );
        written.push(serde_json::json!({
            "step": i,
            "mesh": mesh.file_name().map(|n| n.to_string_lossy().into_owned()),
            "sketch": sketch.file_name().map(|n| n.to_string_lossy().into_owned()),
            "removed_faces": out.removed_faces.len(),
            "stats": out.stats,
            "timings_ms": out.timings.stages,
        }));
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let summary = serde_json::json!({ "steps": written });
    common::write_atomic(
        &args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    result.map_err(|(i, e)| anyhow::Error::new(e).context(format!("step {i}")))?;
    Ok(())
}
