//! `meshpad edit`: one edit of a mesh, in process: the diff of the old and the new sketch
//! deletes what was erased and adds what was drawn; the kept faces come back exactly as given.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, RunArgs};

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
        let out = remote.edit(&mesh, &camera, old, new, &args.run.gen.options())?;
        return args.run.finish(&out);
    }
    let (camera, pipeline) = args.run.prepare()?;
    let size = pipeline.image_size();
    let old = common::read_sketch(&args.old, SketchKind::Drawing, size)?.all();
    let new = common::read_sketch(&args.new, SketchKind::Drawing, size)?.all();
    let out = pipeline.edit(
        &mesh,
        camera,
        &old,
        &new,
        &args.run.gen.options(),
        &CancelToken::new(),
        &mut |_| {},
    )?;
    args.run.finish(&out)
}
