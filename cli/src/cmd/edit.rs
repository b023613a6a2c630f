//! `meshpad edit`: one edit of a mesh, in process: the diff of the old and the new sketch
//! deletes what was erased and adds what was drawn; the kept faces come back exactly as given.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;
use meshpad_pipeline::Preview;

use super::common::{self, RunArgs};
use super::stream::{self, Printer};

/// Arguments of `meshpad edit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The mesh to edit (OBJ, PLY, STL, OFF, glTF or GLB).
    pub mesh: PathBuf,
    /// The sketch before the edit (normally the previous step's --sketch-out, or `meshpad
    /// sketch` of the mesh).
    #[arg(long)]
    pub old: PathBuf,
    /// The edited sketch: strokes erased from the old one and strokes drawn on it.
    #[arg(long)]
    pub new: PathBuf,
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
    let mesh = common::read_mesh(&args.mesh)?;
    if let Some((camera, remote)) = args.run.remote()? {
        let (old, new) = (
            super::remote::read(&args.old)?,
            super::remote::read(&args.new)?,
        );
        let mut printer = args.stream.then(Printer::start);
        let out = remote.edit(
            &mesh,
            &camera,
            old,
            new,
            &args.run.gen.options(),
            printer.as_mut(),
        )?;
        if let Some(p) = &printer {
            p.done(out.mesh.faces().len());
        }
        return args.run.finish(&out);
    }
    let (camera, pipeline) = args.run.prepare()?;
    let size = pipeline.image_size();
    let old = common::read_sketch(&args.old, SketchKind::Drawing, size)?.all();
    let new = common::read_sketch(&args.new, SketchKind::Drawing, size)?.all();
    let options = args.run.gen.options();
    let out = if args.stream {
        let preview = Preview::new(&mesh, options.frame);
        let (out, printer) = stream::in_process(preview, |cancel, on_face| {
            pipeline.edit(&mesh, camera, &old, &new, &options, cancel, on_face)
        });
        let out = out?;
        printer.done(out.mesh.faces().len());
        out
    } else {
        pipeline.edit(
            &mesh,
            camera,
            &old,
            &new,
            &options,
            &CancelToken::new(),
            &mut |_| {},
        )?
    };
    args.run.finish(&out)
}
