//! `meshpad generate`: a mesh from a sketch PNG (or, with `--image`, a photo), in process,
//! with the shipped recipe (candidates reranked against the sketch). The sketch's `--view`
//! goes to the model with every request.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, GenArgs, ModelArgs};

/// Arguments of `meshpad generate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The sketch: a PNG line drawing (dark strokes on white, any size), or with --image a
    /// photo or render (PNG or JPEG) whose edges become the strokes.
    pub sketch: PathBuf,
    /// Output mesh (.glb, .obj, .ply or .stl).
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long, allow_hyphen_values = true, help = common::VIEW_HELP)]
    pub view: String,
    /// The input is a photo or render, not a line drawing.
    #[arg(long)]
    pub image: bool,
    /// Also write the sketch of the result (the next edit's old sketch).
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
    let pipeline = args.model.pipeline()?;
    let kind = if args.image {
        SketchKind::Image
    } else {
        SketchKind::Drawing
    };
    let sketch = common::read_sketch(&args.sketch, kind, pipeline.image_size())?;
    let out = pipeline.generate(
        &sketch,
        camera,
        &args.gen.options(),
        &CancelToken::new(),
        &mut |_| {},
    )?;
    common::finish(&out, &args.output, args.sketch_out.as_deref(), args.json)
}
