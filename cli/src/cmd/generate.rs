//! `meshpad generate`: a mesh from a sketch PNG (or, with `--image`, a photo), in process,
//! with the shipped recipe (candidates reranked against the sketch). The sketch's `--view`
//! goes to the model with every request; `--stream` shows the faces as they come.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_mesh::Mesh;
use meshpad_pipeline::input::SketchKind;
use meshpad_pipeline::Preview;

use super::common::{self, RunArgs};
use super::stream::{self, Printer};

/// Arguments of `meshpad generate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The sketch: a PNG line drawing (dark strokes on white, any size), or with --image a
    /// photo or render (PNG or JPEG) whose edges become the strokes.
    pub sketch: PathBuf,
    /// The input is a photo or render, not a line drawing.
    #[arg(long)]
    pub image: bool,
    /// Print the leading candidate's face count on stderr as the faces are generated
    /// (GenerateStream / EditStream with --server), then how long the first faces and the
    /// result took.
    #[arg(long)]
    pub stream: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some((camera, remote)) = args.run.remote()? {
        let png = super::remote::read(&args.sketch)?;
        let mut printer = args.stream.then(Printer::start);
        let out = remote.generate(
            png,
            args.image,
            &camera,
            &args.run.gen.options(),
            printer.as_mut(),
        )?;
        if let Some(p) = &printer {
            p.done(out.mesh.faces().len());
        }
        return args.run.finish(&out);
    }
    let (camera, pipeline) = args.run.prepare()?;
    let kind = if args.image {
        SketchKind::Image
    } else {
        SketchKind::Drawing
    };
    let sketch = common::read_sketch(&args.sketch, kind, pipeline.image_size())?;
    let options = args.run.gen.options();
    let out = if args.stream {
        let preview = Preview::new(&Mesh::default(), options.frame);
        let (out, printer) = stream::in_process(preview, |cancel, on_face| {
            pipeline.generate(&sketch, camera, &options, cancel, on_face)
        });
        let out = out?;
        printer.done(out.mesh.faces().len());
        out
    } else {
        pipeline.generate(&sketch, camera, &options, &CancelToken::new(), &mut |_| {})?
    };
    args.run.finish(&out)
}
