//! `meshpad add` and `meshpad delete`: one addition or deletion with a stroke split the caller
//! made (black strokes kept, red strokes the edit), in process.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, GenArgs, ModelArgs};

/// Arguments of `meshpad add` and `meshpad delete`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub mesh: PathBuf,
    /// The sketch: black strokes are kept, red strokes are new (add) or erased (delete).
    pub sketch: PathBuf,
    #[arg(long, allow_hyphen_values = true, help = common::VIEW_HELP)]
    pub view: String,
    /// Output mesh (.glb, .obj, .ply or .stl).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the sketch of the result.
    #[arg(long)]
    pub sketch_out: Option<PathBuf>,
    /// Print stats and per-stage timings as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub gen: GenArgs,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Which of the two.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Red strokes are new.
    Add,
    /// Red strokes are erased.
    Delete,
}

/// Runs `meshpad add` or `meshpad delete`.
pub fn run(args: Args, kind: Kind) -> anyhow::Result<()> {
    let camera = common::view(&args.view)?;
    common::check_mesh_output(&args.output)?;
    let mesh = common::read_mesh(&args.mesh)?;
    let pipeline = args.model.pipeline()?;
    let strokes = common::read_sketch(&args.sketch, SketchKind::Drawing, pipeline.image_size())?;
    let cancel = CancelToken::new();
    let options = args.gen.options();
    let out = match kind {
        Kind::Add => pipeline.add(&mesh, camera, &strokes, &options, &cancel, &mut |_| {})?,
        Kind::Delete => pipeline.delete(&mesh, camera, &strokes, &options, &cancel)?,
    };
    common::finish(&out, &args.output, args.sketch_out.as_deref(), args.json)
}
