//! `meshpad edit`: one edit of a mesh, in process: the diff of the old and the new sketch
//! deletes what was erased and adds what was drawn; the kept faces come back exactly as given.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, GenArgs, ModelArgs};

/// Arguments of `meshpad edit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The mesh to edit (OBJ, PLY, STL, OFF, glTF or GLB).
    pub mesh: PathBuf,
    #[arg(long, allow_hyphen_values = true, help = common::VIEW_HELP)]
    pub view: String,
    /// The sketch before the edit (normally the previous step's --sketch-out, or `meshpad
    /// sketch` of the mesh).
    #[arg(long)]
    pub old: PathBuf,
    /// The edited sketch: strokes erased from the old one and strokes drawn on it.
    #[arg(long)]
    pub new: PathBuf,
    /// Output mesh (.glb, .obj, .ply or .stl).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the sketch of the result, ready to be the next edit's --old.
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

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let camera = common::view(&args.view)?;
    common::check_mesh_output(&args.output)?;
    let mesh = common::read_mesh(&args.mesh)?;
    let pipeline = args.model.pipeline()?;
    let size = pipeline.image_size();
    let old = common::read_sketch(&args.old, SketchKind::Drawing, size)?.all();
    let new = common::read_sketch(&args.new, SketchKind::Drawing, size)?.all();
    let out = pipeline.edit(
        &mesh,
        camera,
        &old,
        &new,
        &args.gen.options(),
        &CancelToken::new(),
        &mut |_| {},
    )?;
    common::finish(&out, &args.output, args.sketch_out.as_deref(), args.json)
}
