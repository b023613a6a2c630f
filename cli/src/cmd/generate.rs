//! `meshpad generate`: a mesh from a sketch PNG (or, with `--image`, a photo), in process,
//! with the shipped recipe (candidates reranked against the sketch). The sketch's `--view`
//! goes to the model with every request.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, RunArgs};

/// Arguments of `meshpad generate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The sketch: a PNG line drawing (dark strokes on white, any size), or with --image a
    /// photo or render (PNG or JPEG) whose edges become the strokes.
    pub sketch: PathBuf,
    /// The input is a photo or render, not a line drawing.
    #[arg(long)]
    pub image: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some((camera, remote)) = args.run.remote()? {
        let png = super::remote::read(&args.sketch)?;
        let out = remote.generate(png, args.image, &camera, &args.run.gen.options())?;
        return args.run.finish(&out);
    }
    let (camera, pipeline) = args.run.prepare()?;
    let kind = if args.image {
        SketchKind::Image
    } else {
        SketchKind::Drawing
    };
    let sketch = common::read_sketch(&args.sketch, kind, pipeline.image_size())?;
    let out = pipeline.generate(
        &sketch,
        camera,
        &args.run.gen.options(),
        &CancelToken::new(),
        &mut |_| {},
    )?;
    args.run.finish(&out)
}
